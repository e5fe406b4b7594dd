/* counters.h — the loop's counters for /metrics (net layer: every layer
 * above bumps them, none of them needs more than this struct). They are
 * plain integers: only the loop thread touches them. The text format that
 * reads them is metrics.c's (server layer); what a counter is called and
 * how it is bumped is here and in counters.c, so a lower layer that counts
 * (rigs.c's eval histogram, the Live Link receiver's drop reasons) never
 * calls up into the printer, and the printer never calls the receiver. */
#ifndef BLUSH_SRV_COUNTERS_H
#define BLUSH_SRV_COUNTERS_H

#include <stdint.h>

#include "latency.h"
#include "wire.h"

#define SRV_HIST_BUCKETS 12
/* Reasons a Live Link datagram is dropped: the parser's (wire.h
 * WIRE_LL_ERR_MAP, indices 0..6) then the ones the receiver (livelink.c)
 * registers here, X(NAME, label on /metrics), after them. */
#define SRV_LL_REASON_MAP(X)     \
    X(REORDERED, "reordered")    \
    X(FORBIDDEN, "forbidden")    \
    X(PARTIAL, "partial")        \
    X(SUBJECT, "subject")
enum {
    SRV_LL__PARSER_LAST = WIRE_LL_NERR - 1,
#define SRV__LL_REASON_ENUM(name, label) SRV_LL_##name,
    SRV_LL_REASON_MAP(SRV__LL_REASON_ENUM)
#undef SRV__LL_REASON_ENUM
    SRV_LL_NREASONS
};
/* The label of reason i (counters.c), "unknown" out of range. */
const char *srv_ll_reason_label(int i);
/* Live Link sources counted by address: a stage has a few phones; past
 * this many, the rest are summed under source="other" so a scan of
 * spoofed addresses cannot grow /metrics without bound. */
#define SRV_LL_SOURCES 16
typedef struct srv_ll_source {
    char addr[48];              /* numeric, without the port (a phone's port changes) */
    uint64_t applied, dropped;
} srv_ll_source;
typedef struct srv_ll_unknown {
    char name[64];              /* the subject name, [A-Za-z0-9_.-] kept, others '_' */
    uint64_t count;
} srv_ll_unknown;
typedef struct srv_metrics {
    uint64_t connections_total;
    uint64_t frames_sent, frames_dropped, frames_computed;
    uint64_t bytes_sent, bytes_received;
    uint64_t messages_received;
    uint64_t http_requests, ws_upgrades;
    uint64_t errors[WIRE_ERROR_COUNT]; /* by wire code */
    uint64_t eval_count;
    double eval_sum;
    uint64_t eval_buckets[SRV_HIST_BUCKETS];
    /* Live Link datagrams (livelink.c): applied, and dropped by reason. */
    uint64_t ll_applied;
    uint64_t ll_dropped[SRV_LL_NREASONS];
    /* Curve values of applied datagrams not applied as sent (llcurves.h). */
    uint64_t ll_clamped_range, ll_clamped_nonfinite;
    uint64_t states_sent;
    /* Rendered frames (content 3): GL pipeline runs, frames the renderer's
     * own cache answered, and where each frame's time went. */
    uint64_t frames_rendered, render_reused, render_prefetched;
    uint64_t render_count, encode_count;
    double render_sum, readback_sum, encode_sum;
    double render_max, readback_max, encode_max;
    srv_latency lat;            /* per-stage frame latency (latency.h) */
    /* Subjects on disk and uploads (server.c, session.c). */
    uint64_t uploads_ok, uploads_failed;
    uint64_t reloads_ok, reloads_failed;
    uint64_t subjects_skipped;  /* unreadable subject files, at start-up and reloads */
    uint64_t subjects_kept;     /* of those, ones whose loaded version went on serving */
    uint64_t uploads_unlike_skin; /* accepted with the "does not look like skin" warning */
    /* Live Link datagrams by source (livelink.c); [SRV_LL_SOURCES] is "other". */
    srv_ll_source ll_sources[SRV_LL_SOURCES + 1];
    int ll_nsources;
    /* Live Link subject names no --livelink-rig maps (and no catch-all):
     * counted, not applied; [SRV_LL_SOURCES] is "other". */
    srv_ll_unknown ll_unknown[SRV_LL_SOURCES + 1];
    int ll_nunknown;
} srv_metrics;

/* counters.c: the eval histogram's bucket bounds, and one evaluation's
 * seconds counted into it. */
extern const double srv_hist_bounds[SRV_HIST_BUCKETS];
void srv_metrics_eval(srv_metrics *m, double seconds);

#endif
