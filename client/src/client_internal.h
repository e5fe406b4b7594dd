/* client_internal.h: what the files of the client library (client/src/)
 * share and nothing outside it sees. The library is one module with one
 * public header (blush_client.h); inside, one file for each job of a
 * connection:
 *
 *   client.c     - create, destroy, configuration, the accessors; the
 *                  helpers every file uses (grow_ptrs, check_usable).
 *   requests.c   - the request queue (replies matched by id), the one-shot
 *                  requests (LIST, PING, UPLOAD_NEUTRAL) and on_reply, the
 *                  dispatch of every reply to its request.
 *   rigs.c       - OPEN, CLOSE, SET_STATE, SET_CURVES, CALIBRATE: rigs and
 *                  their last state, re-sent on every OPENED.
 *   streams.c    - SUBSCRIBE and UNSUBSCRIBE, and FRAME and STATE handed
 *                  to the application's callbacks.
 *   frames.c     - reading: the read buffer, message reassembly, the
 *                  in-kernel drop of FRAME images (discard_payload), and
 *                  the dispatch of every message read.
 *   handshake.c  - HELLO, WELCOME or its refusal, the handshake timeout, an
 *                  HTTP answer where WELCOME was due.
 *   clock.c      - the clock estimate from PING/PONG.
 *   reconnect.c  - backoff, the reset after a lost connection, the
 *                  restore on the next READY, stopping for good.
 *   connection.c - one connection attempt: connect, write, fail, close.
 *
 * They are not layers: libuv's callbacks run the other way (a failed
 * write in connection.c schedules reconnect.c's retry, a READY restores
 * rigs), so the files share this one header and the functions one file
 * offers the others are declared here, grouped by the file that defines
 * them, with the prefix bc_ (the library is linked into programs whose
 * own names must not meet these). Everything else is static to its file.
 *
 * Objects
 *   client  - what the application holds; lives until destroy.
 *   conn    - one connection attempt (a TCP or pipe handle). A new one is made
 *             for every attempt because a libuv handle cannot be reused
 *             before its close callback; writes in flight on a dead conn
 *             finish (cancelled) before that callback, so a write request
 *             may always look at its conn.
 *   rig     - the application's rig id -> subject/instance, last state, and
 *             the server's handle on the current connection (0 if none).
 *   stream  - the application's stream id -> params, and the server's
 *             stream id on the current connection (0 if none).
 *   req     - a request waiting for its reply on the current connection.
 *
 * Memory of a client is freed only once every libuv handle it owns has run
 * its close callback, so callbacks that destroy the client from inside a
 * read are safe: the read loop checks `stopping` after every message.
 * Every function here is called on the loop's thread. */
#ifndef BLUSH_CLIENT_INTERNAL_H
#define BLUSH_CLIENT_INTERNAL_H

#include <stddef.h>
#include <stdint.h>
#include <sys/socket.h>
#include <uv.h>

#include "blush_client.h"
#include "wire.h"

enum { ST_BACKOFF, ST_CONNECTING, ST_HANDSHAKE, ST_READY, ST_STOPPED };
enum { OBJ_NONE, OBJ_SENT, OBJ_LIVE };

/* A read asks for at least this much room: one syscall moves up to 256 KiB
 * of frame data, which keeps the read count low at hundreds of streams. */
#define READ_CHUNK (256u << 10)
/* Samples kept for the clock estimate: the best of the last 8 pings. */
#define SYNC_SAMPLES 8
/* PINGs sent on each READY to get a clock estimate quickly. */
#define SYNC_BURST 4
/* A connection that stayed READY this long resets the backoff. */
#define BACKOFF_RESET_MS 1000
/* discard_payload: one MSG_TRUNC recv drops at most this much (the largest
 * message allowed is 256 MiB by default; a socket buffer holds far less). */
#define DISCARD_MAX (16u << 20)
/* discard_payload: the read buffer never shrinks below this, so the small
 * header-sized reads do not realloc on every message. */
#define DISCARD_MIN_CAP 4096u

typedef struct conn {
    union {
        uv_handle_t handle;
        uv_stream_t stream;
        uv_tcp_t tcp;
        uv_pipe_t pipe;
    } h;
    uv_connect_t creq;
    uv_shutdown_t sreq;
    struct blush_client *c;
    int dead; /* no longer the client's current connection */
} conn;

typedef struct wreq {
    uv_write_t req;
    conn *cn;
    size_t len;
    uint8_t data[];
} wreq;

typedef struct bc_rig {
    uint32_t id;
    uint32_t server;
    int st; /* OBJ_* */
    char subject[BLUSH_CLIENT_SUBJECT_MAX], instance[BLUSH_CLIENT_SUBJECT_MAX];
    blush_client_open_cb open_cb;
    void *open_user;
    int reported;
    int dead; /* re-open refused: no longer restored */
    int closing;
    blush_client_done_cb close_cb;
    void *close_user;
    blush_client_rig_info info;
    uint32_t seq;
    int has_state;
    int state_unsent; /* last state not yet sent on this connection */
    blush_client_done_cb state_cb;
    void *state_user;
    blush_client_state last;
    /* 1.1: the last curves, re-sent after a reconnect like the state. */
    int has_curves, curves_unsent;
    blush_client_done_cb curves_cb;
    void *curves_user;
    blush_client_curves curves;
} bc_rig;

typedef struct bc_stream {
    uint32_t id, rig, server;
    int st;
    blush_client_sub_params params, in_force;
    blush_client_sub_cb cb;
    void *user;
    int reported, dead, gone;
    blush_client_done_cb unsub_cb;
    void *unsub_user;
} bc_stream;

/* An upload waiting for READY keeps its own copy of the pixels (the caller's
 * buffer may be gone by then). Sent uploads keep nothing: the message is
 * encoded into its write request. */
typedef struct bc_upload {
    char subject[BLUSH_CLIENT_SUBJECT_MAX], source[BLUSH_CLIENT_SUBJECT_MAX];
    int width, height;
    int ext, replace, has_melanin; /* ext: send the extension's flags byte */
    float pixels[];                /* hemoglobin, then melanin when has_melanin */
} bc_upload;

typedef struct bc_req {
    struct bc_req *next;
    uint32_t id;
    uint16_t type;
    uint32_t obj;
    uint64_t t_send;
    int internal;
    void (*cb)(void);
    void *user;
    bc_upload *upload; /* deferred UPLOAD_NEUTRAL only */
} bc_req;

struct blush_client {
    uv_loop_t *loop;
    blush_client_config cfg;
    char host[256], token[256], name[64];
    char token_hint[64]; /* config's token_hint, for an AUTH refusal of the default token */
    int token_defaulted; /* no token in the config: "blush" was sent */
    int is_pipe;
    struct sockaddr_storage addr;
    int state;
    int stopping, freed_handles_pending;
    uv_timer_t timer;      /* backoff and handshake */
    uv_timer_t sync_timer; /* periodic clock sync */
    conn *cn;
    int attempts;          /* consecutive failures since a lasting READY */
    uint64_t ready_at;
    uint64_t rng;
    uint32_t next_id;      /* request ids */
    blush_client_welcome welcome;
    blush_client_stats stats;
    int ever_ready;
    int paused;

    uint8_t *rbuf;
    size_t rlen, rcap;
    /* discard_payload on TCP (kdiscard): image bytes of the current FRAME
     * still in the socket, to drop before the next message; an errno that
     * a dropping recv met, reported by the next read callback. While skip
     * is non-zero rlen is 0: the frame's head was consumed already. */
    int kdiscard;
    uint64_t skip;
    int skip_err;
    /* The FRAME whose image is being skipped: reported once its last byte
     * has left the socket, as a normal read would (t_recv, order). */
    int has_pending;
    wire_msg pending;

    bc_rig **rigs;       /* index id-1 */
    uint32_t nrigs, caprigs;
    bc_stream **streams; /* index id-1 */
    uint32_t nstreams, capstreams;
    bc_stream *last_hit;

    bc_req *head, *tail;   /* in flight on the current connection */
    bc_req *dhead, *dtail; /* one-shots waiting for READY */

    int64_t offset[SYNC_SAMPLES];
    uint64_t rtt[SYNC_SAMPLES];
    int nsamples, sample_pos;
    int64_t best_offset;
    uint64_t best_rtt;
    int synced;
};

/* client.c */
int bc_grow_ptrs(void ***arr, uint32_t *cap, uint32_t need);
int bc_check_usable(blush_client *c, blush_client_error *err);
void bc_maybe_free(blush_client *c);

/* requests.c */
bc_req *bc_req_push(blush_client *c, uint16_t type, uint32_t obj);
void bc_req_drop(blush_client *c, bc_req *q);
void bc_req_free(bc_req *q);
void bc_complete_oneshot(blush_client *c, bc_req *q, int status, const blush_client_error *e);
void bc_fill_remote(blush_client_error *e, const wire_msg *m, const char *what);
int bc_send_handle_req(blush_client *c, uint16_t type, uint32_t server, uint32_t obj, void (*cb)(void), void *user);
int bc_send_ping(blush_client *c, int internal, blush_client_pong_cb cb, void *user);
int bc_send_list(blush_client *c, blush_client_list_cb cb, void *user);
int bc_send_upload(blush_client *c, const blush_client_upload_params *p, int ext, blush_client_done_cb cb, void *user);
int bc_upload_fits(blush_client *c, const blush_client_upload_params *p, int ext, blush_client_error *err);
void bc_upload_params_of(const bc_upload *u, blush_client_upload_params *p);
void bc_on_reply(blush_client *c, const wire_msg *m);

/* rigs.c */
bc_rig *bc_rig_get(blush_client *c, uint32_t id);
void bc_rig_free(blush_client *c, bc_rig *r);
int bc_send_open(blush_client *c, bc_rig *r);
void bc_on_opened(blush_client *c, bc_req *q, const wire_msg *m);

/* streams.c */
bc_stream *bc_stream_get(blush_client *c, uint32_t id);
void bc_stream_free(blush_client *c, bc_stream *s);
int bc_send_subscribe(blush_client *c, bc_stream *s, bc_rig *r);
void bc_on_subscribed(blush_client *c, bc_req *q, const wire_msg *m);
void bc_on_frame_msg(blush_client *c, const wire_msg *m);
void bc_on_state_msg(blush_client *c, const wire_msg *m);

/* frames.c */
void bc_on_alloc(uv_handle_t *h, size_t suggested, uv_buf_t *buf);
void bc_on_read(uv_stream_t *st, ssize_t nread, const uv_buf_t *buf);

/* handshake.c */
int bc_send_hello(blush_client *c);
void bc_handshake_msg(blush_client *c, const wire_msg *m);
int bc_http_answer(blush_client *c, int eof);

/* clock.c */
void bc_clock_sample(blush_client *c, uint64_t t_send, uint64_t t_recv, uint64_t server_time, uint64_t *rtt_out,
                     int64_t *off_out);
void bc_on_sync_timer(uv_timer_t *t);

/* reconnect.c */
void bc_schedule_retry(blush_client *c);
void bc_reset_after_disconnect(blush_client *c, const blush_client_error *why);
void bc_stop_for_good(blush_client *c, const blush_client_error *e);
void bc_on_ready(blush_client *c);

/* connection.c */
void bc_start_connect(blush_client *c);
int bc_send_msg(blush_client *c, const wire_msg *m);
void bc_conn_fail(blush_client *c, int code, const char *fmt, ...) __attribute__((format(printf, 3, 4)));
void bc_conn_close(blush_client *c);
void bc_on_conn_closed(uv_handle_t *h);
void bc_emit(blush_client *c, blush_client_event ev, const blush_client_error *e);

#endif
