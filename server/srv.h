/* srv.h — blushd's internals, shared by the files of server/ (library
 * `srv`); main.c only needs srv_config and srv_run.
 *
 * Threads
 *   The libuv loop thread owns every handle, connection, rig, stream,
 *   product and frame, and every reference count here (plain ints: no other
 *   thread touches them). Job threads (jobs.h: lanes, jobs as {work, done,
 *   cancelled}) take jobs from a queue, evaluate and encode over immutable rig_subject data with the
 *   project's worker pool, and hand the finished job back through a queue
 *   drained by a uv_async callback. A job carries ids, never pointers to
 *   loop-thread objects; the one pointer it holds, `subject`, is immutable
 *   and kept alive by a reference the loop took for the job.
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
 *         offer: write idle? -> send (uv_write: 42-byte head + shared image)
 *                otherwise   -> pending (one slot, latest wins)
 */
#ifndef BLUSH_SRV_H
#define BLUSH_SRV_H

#include <pthread.h>
#include <stdatomic.h>
#include <stdint.h>
#include <uv.h>

#include "deadline.h"
#include "emotion.h"
#include "encode.h"
#include "jobs.h"
#include "latency.h"
#include "net.h"
#include "srv_limits.h"
#include "subjects.h"
#include "tokens.h"
#include "rig.h"
#include "wire.h"

/* ------------------------------------------------------------------ */
/* Configuration and entry point                                       */

typedef struct srv_config {
    const char *subjects_dir;
    const char *listen;      /* HOST:PORT or unix:PATH; NULL = 127.0.0.1:7421 */
    const char *tokens_path; /* NULL: loopback only, any token is an operator */
    const char *metrics;     /* HOST:PORT or NULL */
    const char *name;        /* server_name in WELCOME; NULL = "blushd" */
    const char *port_file;   /* if set, the bound TCP port is written there */
    const char *http;        /* --http HOST:PORT: web client and WebSocket, or NULL */
    const char *web_root;    /* --web-root DIR; NULL = the source tree's client/web */
    const char *http_port_file;    /* the bound --http port is written there */
    const char *metrics_port_file; /* the bound --metrics port is written there */
    /* 1.1 (livelink.c, emotion.c) */
    const char *livelink;       /* --livelink HOST:PORT (UDP), or NULL: off */
    const char *livelink_rig;   /* --livelink-rig SUBJECT/INSTANCE */
    const char *livelink_allow; /* --livelink-allow LIST; NULL = loopback only */
    const char *livelink_port_file; /* the bound UDP port is written there */
    const char *emotion_map;    /* --emotion-map FILE; NULL = the built-in table */
    int emotion_tau_ms;         /* --emotion-tau-ms; 0 = 50 */
    srv_limits limits;
} srv_config;

/* Return codes of srv_run beyond 0: bad configuration (exit 2) or a failure
 * at run time (exit 1). */
enum { SRV_EUSAGE = -2, SRV_EFAIL = -1 };

/* Loads subjects, listens and serves until SIGTERM/SIGINT. Returns 0 after
 * a clean shutdown. */
int srv_run(const srv_config *cfg, char *err, size_t errlen);




/* ------------------------------------------------------------------ */
/* Objects of the loop thread                                          */

typedef struct srv_subject {
    int refs;
    rig_subject *s; /* immutable once here */
    struct srv_server *srv;
    /* The render thread has seen it: it must forget it (on that thread)
     * before the memory is freed, so a later subject at the same address
     * never hits a stale GPU copy. */
    int rendered;
} srv_subject;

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
    uint64_t sent_version;
    int sent_any;
    srv_product *waiting; /* product being computed for this stream */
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
} srv_rig;

typedef struct srv_handle {
    uint32_t id;
    srv_rig *rig;
} srv_handle;

enum { SRV_CONN_HANDSHAKE, SRV_CONN_READY, SRV_CONN_CLOSING };

/* A connection that came in on --http (http.c): one HTTP request, then
 * either a response and a close (static files, errors) or the WebSocket
 * upgrade, after which its frames carry v1 messages. Bytes are read into
 * `raw`; the payload of each complete binary message is copied into the
 * connection's rbuf, where the v1 code reads it exactly as from TCP.
 *
 *     accept --> HTTP --GET file--> response --> close
 *                  |--GET /ws, valid--> 101 --> WebSocket (v1 HANDSHAKE, READY, ...)
 *                  +--bad request, timeout--> 4xx / close
 */
typedef struct srv_ws {
    int upgraded;          /* the 101 is queued: input is WebSocket frames */
    int responded;         /* an HTTP response is queued: input is dropped */
    ws_reader rd;
    int in_message;        /* part of a v1 message sits at the end of rbuf */
    int close_sent;
    int close_code;        /* for our close frame; 0 means 1000 */
    char close_reason[96];
    uint8_t *raw;
    size_t rawlen, rawcap;
} srv_ws;

typedef struct srv_conn {
    union {
        uv_handle_t handle;
        uv_stream_t stream;
        uv_tcp_t tcp;
        uv_pipe_t pipe;
    } h;
    uv_timer_t timer;      /* handshake, idle, then linger */
    uv_shutdown_t shutdown_req;
    struct srv_server *srv;
    struct srv_conn *next, *prev;
    uint64_t id;
    int state;
    int role;
    int closes_pending;    /* handles whose close callback is due */
    int reading, paused;
    int busy;              /* an upload is outstanding: requests wait */
    int closed;            /* uv_close issued */
    struct srv_upload_job *upload_job; /* made by the handler, given the buffer by the reader */
    int shutting;          /* uv_shutdown issued */
    char name[WIRE_NAME_MAX + 1];
    char peer[96];
    uint8_t *rbuf;
    size_t rlen, rcap;
    size_t reply_queued;   /* reply bytes in uv's queue */
    int lowat;             /* TCP_NOTSENT_LOWAT in force, 0 if not set (server.c) */
    uint32_t next_handle, next_stream;
    srv_handle *handles;
    int nhandles, caphandles;
    srv_stream **streams;
    int nstreams, capstreams;
    uint64_t last_activity;
    srv_ws *ws;            /* NULL for --listen connections */
} srv_conn;

/* ------------------------------------------------------------------ */
/* Job types (the queue is jobs.h; each type's work and done live with    */
/* its owner)                                                            */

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
} srv_frame_job;
void srv_frame_work(srv_job *job, srv_worker *w);

/* A subject the renderer has seen, to be forgotten on the GL lane and then
 * freed there (rigs.c srv_subject_release). */
typedef struct srv_forget_job {
    srv_job job;
    rig_subject *subject;       /* owned */
} srv_forget_job;
void srv_forget_work(srv_job *job, srv_worker *w);

/* UPLOAD_NEUTRAL: transfer and store (session.c). The handler makes it;
 * the reader (server.c) hands it the read buffer holding the pixels. */
typedef struct srv_upload_job {
    srv_job job;                /* ctx: the srv_server */
    uint64_t id;
    const rig_subject *subject; /* the source, kept alive by the loop */
    uint8_t *buf;               /* the payload buffer (owned) */
    const uint8_t *raw;         /* where the pixels start in it */
    const uint8_t *melanin_raw; /* extension: the character's melanin, or NULL */
    int width, height;
    uint64_t conn_id;
    uint32_t req_id;
    char name[WIRE_NAME_MAX + 1];
    char path[4096];
    int rc, code;
    char err[RIG_ERRMSG_MAX + 64];
    rig_subject *made;
} srv_upload_job;
void srv_upload_job_free(srv_upload_job *j);


/* ------------------------------------------------------------------ */
/* Metrics (metrics.c)                                                 */

#define SRV_HIST_BUCKETS 12
/* Reasons a Live Link datagram is dropped: the parser's (wire.h
 * WIRE_LL_ERR_MAP, indices 0..6) then the receiver's own. */
enum { SRV_LL_REORDERED = WIRE_LL_NERR, SRV_LL_FORBIDDEN, SRV_LL_PARTIAL, SRV_LL_NREASONS };
const char *srv_ll_reason_label(int i);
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
    uint64_t states_sent;
    srv_latency lat;            /* per-stage frame latency (latency.h) */
} srv_metrics;

extern const double srv_hist_bounds[SRV_HIST_BUCKETS];
void srv_metrics_eval(srv_metrics *m, double seconds);
int srv_metrics_start(struct srv_server *srv, const char *hostport, char *err, size_t errlen);
void srv_metrics_close(struct srv_server *srv);

/* ------------------------------------------------------------------ */
/* The server                                                          */

typedef struct srv_server {
    uv_loop_t *loop;
    srv_config cfg;
    srv_limits lim;
    char name[WIRE_NAME_MAX + 1];
    int is_pipe;
    union {
        uv_handle_t handle;
        uv_stream_t stream;
        uv_tcp_t tcp;
        uv_pipe_t pipe;
    } listener;
    int listening;
    uv_tcp_t metrics_listener;
    int metrics_on;
    uv_tcp_t http_listener;
    int http_on;
    /* The web client's files, read once at start-up (the loop never
     * touches the disk): only these exact paths are ever served. */
    struct srv_web_file { char path[256]; const char *type; uint8_t *data; size_t len; } *web;
    int nweb;
    uv_signal_t sig_hup, sig_term, sig_int;
    srv_jobs jobs;
    /* Subjects: a sorted registry; rigs keep their own references, so a
     * reload never pulls data from under a stream. */
    srv_subject **subjects;
    int nsubjects;
    srv_tokens tokens;
    int have_tokens;
    srv_rig *shared;
    srv_conn *conns;
    int nconns;
    int uploads;
    int reloading;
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
    struct srv_http_conn *mconns;
    int nmconns;
    uint64_t metrics_refused, fd_refused;
    long nofile;          /* soft RLIMIT_NOFILE at start */
    uv_timer_t drain_timer;
    int drain_on;
    srv_deadlines deadlines; /* the streams' max_fps gates (deadline.h) */
} srv_server;

/* rigs.c */
srv_subject *srv_subject_find(srv_server *srv, const char *name, size_t len);
void srv_subject_release(srv_subject *s);
void srv_subjects_replace(srv_server *srv, rig_subject **loaded, int n);
void srv_subject_add(srv_server *srv, rig_subject *s);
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


/* livelink.c: the Live Link Face receiver (--livelink) */
int srv_livelink_start(srv_server *srv, char *err, size_t errlen);
void srv_livelink_close(srv_server *srv);

/* server.c */
/* Encodes and queues a reply. Returns 0 or -1 (connection closing). */
int srv_conn_send(srv_conn *c, const wire_msg *m);
int srv_conn_send_error(srv_conn *c, uint32_t id, int code, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));
/* Queues one frame for a stream (head built now, image shared). */
int srv_conn_send_frame(srv_conn *c, srv_stream *st, srv_frame *f);
/* Flushes what is queued, then closes (flush=1), or closes now. */
void srv_conn_close(srv_conn *c, int flush, const char *why);
srv_conn *srv_conn_find(srv_server *srv, uint64_t id);
void srv_conn_resume(srv_conn *c);
/* HELLO accepted: idle timer from now on. */
void srv_conn_ready(srv_conn *c);
/* The accept callback of every client listener (--listen and --http). */
void srv_on_connection(uv_stream_t *server, int status);
/* Parses and handles the complete v1 messages in c->rbuf. */
void srv_conn_process(srv_conn *c);
/* Queues bytes as they are (HTTP responses, WebSocket control frames);
 * takes ownership of the malloc'd buf on every path. Returns 0 or -1. */
int srv_conn_write_raw(srv_conn *c, uint8_t *buf, size_t n);

/* http.c */
/* Reads the web client's files and listens on --http. */
int srv_http_start(srv_server *srv, char *err, size_t errlen);
void srv_http_close(srv_server *srv);
void srv_web_free(srv_server *srv);
srv_ws *srv_ws_new(void);
void srv_ws_free(srv_ws *ws);
/* Read buffer of an --http connection (its raw bytes). */
void srv_ws_alloc(srv_conn *c, uv_buf_t *buf);
/* Handles what has been read: the HTTP request, then WebSocket frames,
 * handing each complete v1 message to srv_conn_process. */
void srv_ws_input(srv_conn *c);
/* Queues a WebSocket close frame once (before a flushing close); its
 * reason is the one set on c->ws, else why. */
void srv_ws_send_close(srv_conn *c, const char *why);
/* An HTTP error response for a connection refused at accept. */
void srv_http_refuse(srv_conn *c, int status, const char *why);

/* session.c */
/* Handles one decoded message. Returns 1 when it took the read buffer
 * (uploads), 0 otherwise. */
int srv_session_handle(srv_conn *c, const wire_msg *m, int decode_rc);
void srv_stream_free_all(srv_conn *c);

#endif
