/* streams.h — the streams layer: rigs (on the subjects of subjects.h),
 * products, frames and the streams that want them (rigs.c: scheduling
 * and the product cache; frame_work.c: the frame job's work; frame_send.c:
 * a frame's write), with their leaves encode.h and emotion.h. It also
 * defines srv_server, the loop's shared state: this is the lowest layer
 * that reads it (conn and web only keep an opaque pointer, and get what
 * they need through their own structs: srv_conn's lim and metrics,
 * srv_web).
 *
 * Threads
 *   The libuv loop thread owns every handle, connection, rig, stream,
 *   product and frame, and every reference count here (plain ints: no other
 *   thread touches them). Job threads (jobs.h: lanes, jobs as {work, done,
 *   cancelled}) take jobs from a queue, evaluate and encode over immutable
 *   rig_subject data with the project's worker pool, and hand the finished
 *   job back through a queue drained by a uv_async callback. A job carries
 *   ids, never pointers to loop-thread objects; the one pointer it holds,
 *   `subject`, is immutable and kept alive by a reference the loop took for
 *   the job.
 *
 * Frame flow (per stream)
 *
 *     state change / timer / write done
 *            |
 *         kick: up to date? -> nothing.  too soon (max_fps)? -> timer.
 *            |
 *     product for (rig, version, content, encoding, size, quality):
 *         cached frame  -> offer          (identical requests share it)
 *         computing     -> wait on it
 *         none          -> new job        (nothing computed unless asked)
 *            |
 *         offer: write idle? -> send (srv_conn_write: 42-byte head + shared image)
 *                otherwise   -> pending (one slot, latest wins)
 */
#ifndef BLUSH_SRV_STREAMS_H
#define BLUSH_SRV_STREAMS_H

#include <stdatomic.h>
#include <stdint.h>
#include <uv.h>

#include "conn.h"
#include "counters.h"
#include "deadline.h"
#include "emotion.h"
#include "encode.h"
#include "jobs.h"
#include "net.h"
#include "srv_limits.h"
#include "subjects.h"
#include "tokens.h"
#include "web.h"
#include "rig.h"
#include "wire.h"

/* ------------------------------------------------------------------ */
/* Objects of the loop thread                                          */

/* An encoded frame: immutable, shared by every stream that wants it,
 * released when the last write callback or slot lets go. */
typedef struct srv_frame {
    int refs;
    uint64_t version;   /* of the rig state it shows */
    uint32_t seq;       /* seq of that state when it was made */
    uint64_t t_state, t_ready;
    uint64_t t_queued, t_eval0, t_eval1; /* stage stamps (latency.h) */
    uint8_t content, encoding;
    uint16_t width, height;
    uint8_t *data;
    size_t len;
} srv_frame;

struct srv_rig;
struct srv_conn;
struct srv_server;

/* One computation of a frame for a key; lives in its rig's list. */
typedef struct srv_product {
    struct srv_product *next;
    uint64_t job_id;     /* while computing */
    uint64_t version;
    uint32_t seq;        /* the rig's seq and t_state when it was asked for */
    uint64_t t_state;
    uint8_t content, encoding, quality;
    uint16_t width, height;
    float camera[3];     /* yaw, pitch, distance: part of the key for rendered frames */
    srv_frame *frame;    /* NULL while computing or after a failure */
    int computing;
    int rendered;        /* a rendered frame's GL step is done; it is being encoded */
    srv_job *job;        /* while queued or running: for cancellation only */
    uint64_t used;       /* srv->cache_tick when a stream last took it (LRU) */
} srv_product;

typedef struct srv_stream {
    uint32_t id;
    uint32_t handle;
    struct srv_conn *conn;
    struct srv_rig *rig;
    struct srv_stream *rnext, *rprev; /* the rig's streams */
    uint8_t content, encoding, quality;
    uint16_t width, height, fps;
    float camera[3];      /* yaw°, pitch°, distance m (0 = fit); zero unless rendered */
    uint64_t interval_ns;
    uint64_t last_send;   /* ns, when the last frame was handed to the socket */
    uint64_t tat_ns;      /* ns, the max_fps gate's theoretical send time (rigs.c next_slot) */
    srv_deadline dl;      /* the max_fps gate's wake-up (deadline.h) */
    uint64_t fresh_until; /* ns: waiting for the next state's frame until then (rigs.c wait_for_fresh) */
    uint64_t kick_time;   /* ns, when this stream last asked for a frame to be computed */
    uint64_t lead_ns;     /* smoothed time from asking to having the frame (prefetch lead) */
    uint64_t last_wait_ns; /* that time for the last frame alone */
    uint64_t sent_version;
    int sent_any;
    srv_product *waiting; /* product being computed for this stream */
    /* A rendered stream slower than its rate: the next state's product,
     * started while `waiting` is still being encoded (rigs.c prefetch). */
    srv_product *prefetch;
    uint64_t prefetch_time;
    srv_frame *pending;   /* the one unsent frame */
    int inflight;         /* a frame write of this stream is not done */
    int dead;             /* unsubscribed; freed when the timer closes */
    uv_timer_t timer;     /* closed to free the stream (its gate is dl) */
} srv_stream;

typedef struct srv_rig {
    int refs;             /* handles holding it */
    uint64_t id;
    srv_subject *subj;
    char instance[WIRE_NAME_MAX + 1]; /* "" for a private rig */
    float weights[RIG_MAX_BASES];     /* per subject basis, as set */
    float global_scale;
    uint32_t seq;
    uint64_t version;     /* bumped by every effective state change */
    uint64_t t_state;
    uint64_t state_period_ns; /* smoothed time between changes (rigs.c note_change) */
    srv_product *products;
    size_t cache_bytes;   /* of the products' frames (product_cache_rig) */
    srv_stream *streams;
    struct srv_rig *next; /* shared instances list */
    /* 1.1: the face-tracking curves (SET_CURVES, Live Link) and the emotion
     * weights derived from them (emotion.c), smoothed; see srv_rig_applied. */
    int has_curves;
    float curves[WIRE_NCURVES];
    uint32_t curves_seq;
    uint64_t t_curves;    /* ns, when the curves last arrived */
    float derived[RIG_MAX_BASES];
    /* 1.2: the timecode of the curves (a Live Link packet's frame time, ns):
     * livelink.c sets pending_timecode before srv_rig_set_curves, which
     * moves it here; curves from anywhere else have none. */
    int has_timecode, has_pending_timecode;
    uint64_t timecode_ns, pending_timecode_ns;
    /* --bus (bus.c): a shared rig's place in the stage's bucket. */
    uint64_t bus_rev;     /* bucket revision of the state applied; 0 none */
    uint64_t bus_pending; /* pub number of our own state not yet seen back */
    int bus_dirty;        /* changed while the bus was away: republish */
} srv_rig;

typedef struct srv_handle {
    uint32_t id;
    srv_rig *rig;
} srv_handle;

/* ------------------------------------------------------------------ */
/* Job types of this layer (the queue is jobs.h)                       */

/* A frame: evaluation (+ albedo) and encoding on the CPU lane, or a
 * rendering on the GL lane (content 3). Made and completed by rigs.c; its
 * work is srv_frame_work (frame_work.c). */
typedef struct srv_frame_job {
    srv_job job;                /* ctx: the srv_server */
    uint64_t id;                /* the product's job_id */
    const rig_subject *subject; /* kept alive by the loop's reference */
    rig_state state;
    uint8_t content, encoding, quality;
    int width, height;
    float camera[3];            /* rendered frames: yaw°, pitch°, distance m */
    int has_curves;             /* rendered frames: curves drive the geometry */
    float curves[WIRE_NCURVES];
    /* results */
    int rc;                     /* 0 or a negative RIG_E* code */
    int code;                   /* wire code on failure */
    char err[RIG_ERRMSG_MAX + 64];
    uint8_t *data;
    size_t len;
    uint64_t t_ready;
    uint64_t t_queued, t_eval0, t_eval1; /* stage stamps (latency.h) */
    double seconds;             /* evaluation (or rendering) + encoding */
    /* Rendered frames go in two steps (docs/SERVER.md "Rendered frames"):
     * the GL lane renders and reads back into rgb and sets `rendered`; the
     * loop then queues the same job on the CPU lane, which encodes, so the
     * GL lane is free for the next frame meanwhile. */
    int pipeline;               /* set by the loop: encode on the CPU lane */
    int rendered;               /* the GL step is done, rgb holds the pixels */
    int gl_ran;                 /* the GL pipeline ran (0: the renderer's frame cache) */
    int encoded;                /* the encode step ran */
    int noted;                  /* the loop has counted the GL step in the metrics */
    int msaa;                   /* --render-msaa; 0: the render thread's choice */
    uint8_t *rgb;               /* rendered pixels awaiting the encode step */
    double render_s, readback_s, encode_s;
} srv_frame_job;
void srv_frame_work(srv_job *job, srv_worker *w);

/* The work of the subjects layer's srv_forget_job (subjects.h): the GL
 * lane's renderer forgets the subject, then frees it (frame_work.c, where
 * the render thread's state is). */
void srv_forget_work(srv_job *job, srv_worker *w);

/* ------------------------------------------------------------------ */
/* The loop's shared state                                             */

struct srv_livelink;
struct srv_bus;

/* --bus: what this layer tells the one above (bus.c) about shared rigs,
 * through pointers so no arrow points up; all NULL without --bus. held:
 * a handle opened it (is_new: just made, neutral); released: a handle let
 * go (refs already counted down; at 0 it is freed right after); changed:
 * an accepted SET_STATE or SET_CURVES (Live Link too) of this replica. */
typedef struct srv_rig_events {
    void (*held)(struct srv_server *srv, srv_rig *rig, int is_new);
    void (*released)(struct srv_server *srv, srv_rig *rig);
    void (*changed)(struct srv_server *srv, srv_rig *rig);
} srv_rig_events;

/* How a stream's frame goes out: queues f on c for st and returns 0, or -1
 * when it cannot (st keeps its pending frame). The rigs are given one
 * (srv_server.send_frame) by whoever starts the server: frame_send.c's
 * srv_frame_send, the layer above, which tells the write's completion back
 * down as srv_stream_write_done. */
typedef int (*srv_frame_sender)(struct srv_conn *c, srv_stream *st, srv_frame *f);

typedef struct srv_server {
    uv_loop_t *loop;
    srv_config cfg;
    srv_limits lim;
    char name[WIRE_NAME_MAX + 1];
    srv_web web;          /* --http and --metrics (web.h) */
    srv_jobs jobs;
    srv_subjects reg;     /* the subject registry (subjects.h) */
    srv_tokens tokens;
    int have_tokens;
    srv_rig *shared;
    srv_conn *conns;
    int nconns;
    int uploads;
    int shutting_down;
    uint64_t next_conn_id, next_rig_id, next_job_id;
    /* In-flight frame products by job id (small: at most one per stream). */
    struct srv_inflight { uint64_t job_id; srv_rig *rig; srv_subject *subj; } *inflight;
    int ninflight, capinflight;
    srv_metrics metrics;
    int has_renderer;
    struct srv_emotion_map *emotions; /* curve -> emotion table (emotion.c) */
    struct srv_livelink *livelink;    /* the UDP receiver, or NULL */
    /* The product cache across rigs (product_cache_max), for /metrics. */
    size_t cache_bytes;
    int nproducts;
    uint64_t cache_tick, cache_evictions;
    /* --metrics connections (metrics.c) and the descriptor budget. */
    srv_conn *mconns;
    int nmconns;
    uint64_t metrics_refused, fd_refused;
    uint64_t metrics_evicted; /* idle ones closed at the cap (metrics.c) */
    long nofile;          /* soft RLIMIT_NOFILE at start */
    double start_time;    /* the process's start, Unix seconds (metrics.c) */
    srv_deadlines deadlines; /* the streams' max_fps gates (deadline.h) */
    struct srv_bus *bus;     /* --bus (bus.c), or NULL */
    srv_rig_events rig_events;
    srv_frame_sender send_frame; /* NULL: frames are computed, never sent */
} srv_server;

/* rigs.c */
srv_rig *srv_rig_open(srv_server *srv, srv_subject *subj, const char *instance);
void srv_rig_release(srv_server *srv, srv_rig *rig);
/* Applies a validated state; returns 1 when it changed the rig. */
int srv_rig_set(srv_server *srv, srv_rig *rig, const float *weights, float g, uint32_t seq);
void srv_stream_attach(srv_stream *st, srv_rig *rig);
void srv_stream_detach(srv_server *srv, srv_stream *st);
void srv_stream_kick(srv_server *srv, srv_stream *st);
int srv_stream_timer_init(srv_server *srv, srv_stream *st);
/* The write of one of st's frames completed. */
void srv_stream_write_done(srv_server *srv, srv_stream *st);
void srv_frame_release(srv_frame *f);

/* 1.1 (rigs.c): replaces the curve set (has 0: none) and re-derives the
 * emotion weights; returns 1 when the rig changed. */
int srv_rig_set_curves(srv_server *srv, srv_rig *rig, const float *curves, int has, uint32_t seq);
/* The weights the rig applies, per subject basis, before the model's
 * normalisation: the operator's plus the derived ones (emotion.c rule). */
void srv_rig_applied(const srv_rig *rig, float *w);
/* The seq STATE reports: the larger of SET_STATE's and SET_CURVES'. */
uint32_t srv_rig_state_seq(const srv_rig *rig);
/* --bus (rigs.c): sets the whole applied state another replica published
 * (operator weights, derived weights, curves, both seqs) exactly as it
 * came, without the curve filter; returns 1 when the rig changed. */
int srv_rig_set_applied(srv_server *srv, srv_rig *rig, const float *weights, const float *derived, float g,
                        uint32_t seq, int has_curves, const float *curves, uint32_t curves_seq);

#endif
