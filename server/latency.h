/* latency.h — where a frame's time goes (issue 16): the stage timestamps
 * of one frame, per-stage histograms for /metrics, and the deadline
 * scheduler that keeps max_fps exact (sub-millisecond, deadline.c).
 *
 * Stages of one sent frame, all on the server's monotonic clock
 * (srv_now_ns, the clock of t_state, t_ready and PONG):
 *
 *   t_state --schedule--> t_queued --queue--> t_eval0 --eval--> t_eval1
 *     --encode--> t_ready --hold--> t_first --write--> t_last
 *
 *   schedule  state received -> frame job queued (a stream starts its
 *             frame one lead before its slot, so this holds the max_fps gate)
 *   queue     job queued -> a job thread starts it
 *   eval      evaluation (and albedo), or rendering
 *   encode    encoding (t_ready, the FRAME's own field)
 *   hold      ready -> handed to the socket (slot not open yet, the last
 *             write of the stream not done)
 *   write     handed to the socket -> the kernel took the last byte
 *   total     t_state -> t_last
 *
 * t_first is the time the frame was handed to uv_write, which writes at
 * once when nothing else is queued; whether the kernel took bytes at once
 * is counted apart (writes_blocked). Every stage is observed once per FRAME
 * written, so a shared product counts once for each stream it went to:
 * each histogram's count equals blush_frames_sent_total.
 *
 * Loop thread only (plain counters, like the rest of srv_metrics). */
#ifndef BLUSH_SRV_LATENCY_H
#define BLUSH_SRV_LATENCY_H

#include <stddef.h>
#include <stdint.h>

#define SRV_LAT_STAGE_MAP(X) \
    X(SCHEDULE, "schedule")   \
    X(QUEUE, "queue")         \
    X(EVAL, "eval")           \
    X(ENCODE, "encode")       \
    X(HOLD, "hold")           \
    X(WRITE, "write")         \
    X(TOTAL, "total")

enum {
#define X(e, s) SRV_LAT_##e,
    SRV_LAT_STAGE_MAP(X)
#undef X
    SRV_LAT_NSTAGES
};

/* Bucket bounds in seconds: 0.1 ms steps where frames live (below 5 ms),
 * then the frame periods that matter (16.7 ms at 60 Hz, 33.3 ms at 30),
 * up to 1 s; +Inf is the count. */
#define SRV_LAT_NBUCKETS 30
extern const double srv_lat_bounds[SRV_LAT_NBUCKETS];
const char *srv_lat_stage_name(int stage);

/* A frame's timestamps up to t_ready (0: not known, e.g. a failed stamp). */
typedef struct srv_frame_times {
    uint64_t t_state, t_queued, t_eval0, t_eval1, t_ready;
} srv_frame_times;

typedef struct srv_latency {
    uint64_t count[SRV_LAT_NSTAGES];
    double sum[SRV_LAT_NSTAGES];
    uint64_t bucket[SRV_LAT_NSTAGES][SRV_LAT_NBUCKETS]; /* per bucket, not cumulative */
    uint64_t writes_blocked; /* frames whose first write found the socket full or busy */
} srv_latency;

/* Records one written frame: every stage once. A stage whose stamps are
 * missing or out of order is recorded as 0 s, so the counts stay equal. */
void srv_latency_frame(srv_latency *l, const srv_frame_times *t, uint64_t t_first, uint64_t t_last);

/* Prometheus text of the histograms (blush_frame_stage_seconds{stage=...})
 * and the blocked-write counter, snprintf-style: writes at most cap bytes
 * (NUL included) and returns the length the whole text needs. */
size_t srv_latency_text(const srv_latency *l, char *buf, size_t cap);

#endif
