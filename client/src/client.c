/* The client connection: libuv I/O, the handshake, request/reply matching,
 * frame delivery, and reconnect with restore of rigs, streams and states.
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
 * read are safe: the read loop checks `stopping` after every message. */
#include <errno.h>
#include <netdb.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <uv.h>

#include "blush_client.h"
#include "wire.h"

_Static_assert(BLUSH_CLIENT_ERROR_COUNT == WIRE_ERROR_COUNT, "blush_client.h and wire.h count error codes alike");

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

static void req_free(bc_req *q)
{
    if (!q) return;
    free(q->upload);
    free(q);
}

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

uint64_t blush_client_now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000ull + (uint64_t)ts.tv_nsec;
}

/* ------------------------------------------------------------------ */
/* Small helpers                                                        */

static uint32_t rand_u32(blush_client *c)
{
    /* xorshift64*: jitter only needs to decorrelate clients. */
    c->rng ^= c->rng >> 12;
    c->rng ^= c->rng << 25;
    c->rng ^= c->rng >> 27;
    return (uint32_t)((c->rng * 2685821657736338717ull) >> 32);
}

static bc_rig *rig_get(blush_client *c, uint32_t id)
{
    if (id == 0 || id > c->nrigs) return NULL;
    return c->rigs[id - 1];
}

static bc_stream *stream_get(blush_client *c, uint32_t id)
{
    if (id == 0 || id > c->nstreams) return NULL;
    return c->streams[id - 1];
}

static bc_stream *stream_by_server(blush_client *c, uint32_t server)
{
    if (c->last_hit && c->last_hit->server == server && c->last_hit->st == OBJ_LIVE) return c->last_hit;
    for (uint32_t i = 0; i < c->nstreams; i++) {
        bc_stream *s = c->streams[i];
        if (s && s->server == server && s->st == OBJ_LIVE) {
            c->last_hit = s;
            return s;
        }
    }
    return NULL;
}

static void rig_free(blush_client *c, bc_rig *r)
{
    c->rigs[r->id - 1] = NULL;
    free(r);
}

static void stream_free(blush_client *c, bc_stream *s)
{
    if (c->last_hit == s) c->last_hit = NULL;
    c->streams[s->id - 1] = NULL;
    free(s);
}

static int grow_ptrs(void ***arr, uint32_t *cap, uint32_t need)
{
    if (need <= *cap) return 0;
    uint32_t nc = *cap ? *cap * 2 : 8;
    while (nc < need) nc *= 2;
    void **p = realloc(*arr, sizeof(void *) * nc);
    if (!p) return -1;
    *arr = p;
    *cap = nc;
    return 0;
}

static void fill_remote(blush_client_error *e, const wire_msg *m, const char *what)
{
    char text[WIRE_ERRMSG_MAX + 1];
    if (wire_str_copy(text, sizeof text, m->u.error.message) < 0) snprintf(text, sizeof text, "(unreadable)");
    blush_client_error_set(e, BLUSH_CLIENT_EREMOTE, "%s: %s (%s)", what, text,
                           blush_client_remote_name(m->u.error.code));
    e->remote = m->u.error.code;
}

/* ------------------------------------------------------------------ */
/* Writing                                                              */

static void on_write(uv_write_t *req, int status);
static void conn_fail(blush_client *c, int code, const char *fmt, ...) __attribute__((format(printf, 3, 4)));

/* Encodes m and queues it on the current connection. */
static int send_msg(blush_client *c, const wire_msg *m)
{
    if (!c->cn || c->cn->dead) return BLUSH_CLIENT_ECLOSED;
    size_t len = 0;
    int rc = wire_encode(m, NULL, 0, &len);
    if (rc < 0 && rc != WIRE_ENOSPACE) return BLUSH_CLIENT_EINVAL;
    wreq *w = malloc(sizeof *w + len);
    if (!w) return BLUSH_CLIENT_ENOMEM;
    if (wire_encode(m, w->data, len, &w->len) < 0) {
        free(w);
        return BLUSH_CLIENT_EINVAL;
    }
    w->cn = c->cn;
    uv_buf_t b = uv_buf_init((char *)w->data, (unsigned)w->len);
    rc = uv_write(&w->req, &c->cn->h.stream, &b, 1, on_write);
    if (rc < 0) {
        free(w);
        conn_fail(c, BLUSH_CLIENT_EIO, "write: %s", uv_strerror(rc));
        return BLUSH_CLIENT_ECLOSED;
    }
    return 0;
}

static void on_write(uv_write_t *req, int status)
{
    wreq *w = (wreq *)req;
    conn *cn = w->cn;
    free(w);
    if (status < 0 && !cn->dead) conn_fail(cn->c, BLUSH_CLIENT_EIO, "write: %s", uv_strerror(status));
}

static bc_req *req_push(blush_client *c, uint16_t type, uint32_t obj)
{
    bc_req *q = calloc(1, sizeof *q);
    if (!q) return NULL;
    q->id = ++c->next_id;
    if (q->id == 0) q->id = ++c->next_id;
    q->type = type;
    q->obj = obj;
    if (c->tail) c->tail->next = q;
    else c->head = q;
    c->tail = q;
    return q;
}

/* Removes and returns the request with this id (usually the head: replies
 * come in request order). */
static bc_req *req_take(blush_client *c, uint32_t id)
{
    bc_req *prev = NULL;
    for (bc_req *q = c->head; q; prev = q, q = q->next) {
        if (q->id != id) continue;
        if (prev) prev->next = q->next;
        else c->head = q->next;
        if (c->tail == q) c->tail = prev;
        q->next = NULL;
        return q;
    }
    return NULL;
}

/* Drops a request whose send failed. */
static void req_drop(blush_client *c, bc_req *q)
{
    bc_req *t = req_take(c, q->id);
    free(t);
}

static int send_open(blush_client *c, bc_rig *r)
{
    bc_req *q = req_push(c, WIRE_OPEN, r->id);
    if (!q) return BLUSH_CLIENT_ENOMEM;
    wire_msg m = { .type = WIRE_OPEN, .id = q->id };
    m.u.open.subject = wire_cstr(r->subject);
    m.u.open.instance = wire_cstr(r->instance);
    int rc = send_msg(c, &m);
    if (rc < 0) { req_drop(c, q); return rc; }
    r->st = OBJ_SENT;
    return 0;
}

static int send_state(blush_client *c, bc_rig *r, blush_client_done_cb cb, void *user)
{
    wire_msg m = { .type = WIRE_SET_STATE };
    bc_req *q = NULL;
    if (cb) {
        q = req_push(c, WIRE_SET_STATE, r->id);
        if (!q) return BLUSH_CLIENT_ENOMEM;
        q->cb = (void (*)(void))cb;
        q->user = user;
        m.id = q->id;
        m.flags = WIRE_FLAG_ACK;
    } else {
        m.id = ++c->next_id;
    }
    m.u.set_state.handle = r->server;
    m.u.set_state.seq = r->seq;
    m.u.set_state.global_scale = r->last.global_scale;
    m.u.set_state.n = (uint16_t)r->last.n;
    for (int i = 0; i < r->last.n; i++) {
        m.u.set_state.w[i].basis = wire_cstr(r->last.names[i]);
        m.u.set_state.w[i].weight = r->last.weights[i];
    }
    int rc = send_msg(c, &m);
    if (rc < 0) {
        if (q) req_drop(c, q);
        return rc;
    }
    r->state_unsent = 0;
    c->stats.states_sent++;
    return 0;
}

static int send_curves(blush_client *c, bc_rig *r, blush_client_done_cb cb, void *user)
{
    wire_msg m = { .type = WIRE_SET_CURVES };
    bc_req *q = NULL;
    if (cb) {
        q = req_push(c, WIRE_SET_CURVES, r->id);
        if (!q) return BLUSH_CLIENT_ENOMEM;
        q->cb = (void (*)(void))cb;
        q->user = user;
        m.id = q->id;
        m.flags = WIRE_FLAG_ACK;
    } else {
        m.id = ++c->next_id;
    }
    m.u.set_curves.handle = r->server;
    m.u.set_curves.seq = r->seq;
    m.u.set_curves.n = (uint16_t)r->curves.n;
    for (int i = 0; i < r->curves.n; i++) {
        m.u.set_curves.c[i].name = wire_cstr(r->curves.names[i]);
        m.u.set_curves.c[i].value = r->curves.values[i];
    }
    int rc = send_msg(c, &m);
    if (rc < 0) {
        if (q) req_drop(c, q);
        return rc;
    }
    r->curves_unsent = 0;
    return 0;
}

static int send_subscribe(blush_client *c, bc_stream *s, bc_rig *r)
{
    bc_req *q = req_push(c, WIRE_SUBSCRIBE, s->id);
    if (!q) return BLUSH_CLIENT_ENOMEM;
    wire_msg m = { .type = WIRE_SUBSCRIBE, .id = q->id };
    m.u.subscribe.handle = r->server;
    m.u.subscribe.content = (uint8_t)s->params.content;
    m.u.subscribe.encoding = (uint8_t)s->params.encoding;
    m.u.subscribe.width = (uint16_t)s->params.width;
    m.u.subscribe.height = (uint16_t)s->params.height;
    m.u.subscribe.max_fps = (uint16_t)s->params.max_fps;
    m.u.subscribe.quality = (uint8_t)s->params.quality;
    m.u.subscribe.has_camera = s->params.has_camera;
    m.u.subscribe.yaw_deg = s->params.yaw_deg;
    m.u.subscribe.pitch_deg = s->params.pitch_deg;
    m.u.subscribe.distance = s->params.distance;
    int rc = send_msg(c, &m);
    if (rc < 0) { req_drop(c, q); return rc; }
    s->st = OBJ_SENT;
    return 0;
}

static int send_handle_req(blush_client *c, uint16_t type, uint32_t server, uint32_t obj,
                           void (*cb)(void), void *user)
{
    bc_req *q = req_push(c, type, obj);
    if (!q) return BLUSH_CLIENT_ENOMEM;
    q->cb = cb;
    q->user = user;
    wire_msg m = { .type = type, .id = q->id };
    m.u.close.handle = server; /* CLOSE and UNSUBSCRIBE share the layout */
    int rc = send_msg(c, &m);
    if (rc < 0) req_drop(c, q);
    return rc;
}

static int send_ping(blush_client *c, int internal, blush_client_pong_cb cb, void *user)
{
    bc_req *q = req_push(c, WIRE_PING, 0);
    if (!q) return BLUSH_CLIENT_ENOMEM;
    q->internal = internal;
    q->cb = (void (*)(void))cb;
    q->user = user;
    q->t_send = blush_client_now();
    wire_msg m = { .type = WIRE_PING, .id = q->id };
    m.u.ping.client_time = q->t_send;
    int rc = send_msg(c, &m);
    if (rc < 0) req_drop(c, q);
    return rc;
}

static int send_list(blush_client *c, blush_client_list_cb cb, void *user)
{
    bc_req *q = req_push(c, WIRE_LIST, 0);
    if (!q) return BLUSH_CLIENT_ENOMEM;
    q->cb = (void (*)(void))cb;
    q->user = user;
    wire_msg m = { .type = WIRE_LIST, .id = q->id };
    int rc = send_msg(c, &m);
    if (rc < 0) req_drop(c, q);
    return rc;
}

/* ext: the extension's flags byte goes out (blush_client_upload_ex). */
static int send_upload(blush_client *c, const blush_client_upload_params *p, int ext, blush_client_done_cb cb,
                       void *user)
{
    bc_req *q = req_push(c, WIRE_UPLOAD_NEUTRAL, 0);
    if (!q) return BLUSH_CLIENT_ENOMEM;
    q->cb = (void (*)(void))cb;
    q->user = user;
    wire_msg m = { .type = WIRE_UPLOAD_NEUTRAL, .id = q->id };
    m.u.upload.new_subject = wire_cstr(p->new_subject);
    m.u.upload.source_subject = wire_cstr(p->source);
    m.u.upload.width = (uint16_t)p->width;
    m.u.upload.height = (uint16_t)p->height;
    m.u.upload.pixels = p->pixels;
    if (ext) {
        m.u.upload.has_flags = 1;
        m.u.upload.flags = (uint8_t)((p->replace ? WIRE_UPLOAD_REPLACE : 0) | (p->melanin ? WIRE_UPLOAD_MELANIN : 0));
        m.u.upload.melanin = p->melanin;
    }
    int rc = send_msg(c, &m);
    if (rc < 0) req_drop(c, q);
    return rc;
}

uint64_t blush_client_upload_payload_size(const char *new_subject, const char *source, int width, int height)
{
    if (!new_subject || !source || width < 1 || width > 65535 || height < 1 || height > 65535) return 0;
    /* str, str, u16 width, u16 height, width*height f32 (PROTOCOL.md). */
    return 2 + (uint64_t)strlen(new_subject) + 2 + (uint64_t)strlen(source) + 4 +
           (uint64_t)width * (uint64_t)height * 4;
}

uint64_t blush_client_upload_ex_payload_size(const blush_client_upload_params *p)
{
    uint64_t n = p ? blush_client_upload_payload_size(p->new_subject, p->source, p->width, p->height) : 0;
    if (!n) return 0;
    /* The flags byte, then the melanin map when there is one. */
    return n + 1 + (p->melanin ? (uint64_t)p->width * (uint64_t)p->height * 4 : 0);
}

static uint64_t upload_size(const blush_client_upload_params *p, int ext)
{
    return ext ? blush_client_upload_ex_payload_size(p)
               : blush_client_upload_payload_size(p->new_subject, p->source, p->width, p->height);
}

/* The message must fit the server's max_payload, or the server would
 * answer LIMIT and close the connection without reading it. */
static int upload_fits(blush_client *c, const blush_client_upload_params *p, int ext, blush_client_error *err)
{
    uint64_t n = upload_size(p, ext);
    if (n > c->welcome.max_payload)
        return blush_client_error_set(err, BLUSH_CLIENT_ERANGE,
                                      "upload %s: a %dx%d map%s makes a %llu-byte message, over the server's "
                                      "max_payload of %u bytes (blushd --max-payload raises it)",
                                      p->new_subject, p->width, p->height, p->melanin ? " with melanin" : "",
                                      (unsigned long long)n, (unsigned)c->welcome.max_payload);
    return 0;
}

static void upload_params_of(const bc_upload *u, blush_client_upload_params *p)
{
    size_t npx = (size_t)u->width * (size_t)u->height;
    *p = (blush_client_upload_params){ u->subject, u->source, u->width, u->height, u->pixels,
                                       u->has_melanin ? u->pixels + npx : NULL, u->replace };
}

/* ------------------------------------------------------------------ */
/* Completing requests                                                  */

static void complete_oneshot(blush_client *c, bc_req *q, int status, const blush_client_error *e)
{
    if (q->internal || !q->cb) return;
    switch (q->type) {
    case WIRE_LIST:
        ((blush_client_list_cb)q->cb)(c, status, e, NULL, 0, q->user);
        break;
    case WIRE_PING:
        ((blush_client_pong_cb)q->cb)(c, status, e, 0, 0, q->user);
        break;
    default:
        ((blush_client_done_cb)q->cb)(c, status, e, q->user);
        break;
    }
}

/* Fails what a lost connection leaves behind, and forgets the server's
 * ids. Rigs and streams stay: the next READY restores them. */
static void reset_after_disconnect(blush_client *c, const blush_client_error *why)
{
    blush_client_error e;
    bc_req *q = c->head;
    c->head = c->tail = NULL;
    while (q) {
        bc_req *next = q->next;
        if (q->type == WIRE_CLOSE || q->type == WIRE_UNSUBSCRIBE) {
            /* The object died with the connection: what was asked is done. */
            if (q->type == WIRE_CLOSE) {
                bc_rig *r = rig_get(c, q->obj);
                if (r) rig_free(c, r);
            } else {
                bc_stream *s = stream_get(c, q->obj);
                if (s) stream_free(c, s);
            }
            complete_oneshot(c, q, 0, NULL);
        } else if (q->type == WIRE_LIST || q->type == WIRE_PING || q->type == WIRE_SET_STATE ||
                   q->type == WIRE_UPLOAD_NEUTRAL || q->type == WIRE_CALIBRATE) {
            blush_client_error_set(&e, BLUSH_CLIENT_ECLOSED, "%s", why ? why->msg : "connection closed");
            complete_oneshot(c, q, BLUSH_CLIENT_ECLOSED, &e);
        }
        free(q);
        if (c->stopping) {
            /* The callback destroyed the client; the rest needs no answer. */
            for (q = next; q; q = next) { next = q->next; free(q); }
            return;
        }
        q = next;
    }
    for (uint32_t i = 0; i < c->nrigs; i++) {
        bc_rig *r = c->rigs[i];
        if (!r) continue;
        r->server = 0;
        r->st = OBJ_NONE;
        if (r->has_state) r->state_unsent = 1;
        if (r->has_curves) r->curves_unsent = 1;
    }
    for (uint32_t i = 0; i < c->nstreams; i++) {
        bc_stream *s = c->streams[i];
        if (!s) continue;
        if (s->gone) {
            /* Unsubscribed while its SUBSCRIBE was under way: not restored. */
            blush_client_done_cb cb = s->unsub_cb;
            void *u = s->unsub_user;
            stream_free(c, s);
            if (cb) cb(c, 0, NULL, u);
            if (c->stopping) return;
            continue;
        }
        s->server = 0;
        s->st = OBJ_NONE;
    }
    c->last_hit = NULL;
}

/* ------------------------------------------------------------------ */
/* Connection lifecycle                                                 */

static void start_connect(blush_client *c);
static void on_conn_closed(uv_handle_t *h);
static void maybe_free(blush_client *c);

static void emit(blush_client *c, blush_client_event ev, const blush_client_error *e)
{
    if (c->cfg.on_event) c->cfg.on_event(c, ev, e, c->cfg.user);
}

static void conn_close(blush_client *c)
{
    conn *cn = c->cn;
    if (!cn) return;
    c->cn = NULL;
    cn->dead = 1;
    if (!uv_is_closing(&cn->h.handle)) uv_close(&cn->h.handle, on_conn_closed);
}

static void on_backoff(uv_timer_t *t) { start_connect(t->data); }

static void schedule_retry(blush_client *c)
{
    uint64_t base = (uint64_t)c->cfg.backoff_ms, cap = (uint64_t)c->cfg.backoff_cap_ms;
    uint64_t d = base;
    for (int i = 0; i < c->attempts && d < cap; i++) d *= 2;
    if (d > cap) d = cap;
    /* Equal jitter: half fixed, half random, so a crowd of clients that
     * lost one server does not come back in lockstep. */
    d = d / 2 + (d / 2 + 1) * (rand_u32(c) % 1000) / 1000;
    if (c->attempts < 62) c->attempts++;
    c->state = ST_BACKOFF;
    uv_timer_stop(&c->timer);
    uv_timer_start(&c->timer, on_backoff, d, 0);
}

static void stop_for_good(blush_client *c, const blush_client_error *e)
{
    c->state = ST_STOPPED;
    uv_timer_stop(&c->timer);
    uv_timer_stop(&c->sync_timer);
    conn_close(c);
    reset_after_disconnect(c, e);
    if (c->stopping) return;
    /* Everything still waiting would wait forever: fail it. */
    blush_client_error se;
    blush_client_error_set(&se, BLUSH_CLIENT_ESTOPPED, "%s", e ? e->msg : "client stopped");
    bc_req *q = c->dhead;
    c->dhead = c->dtail = NULL;
    while (q) {
        bc_req *next = q->next;
        if (!c->stopping) complete_oneshot(c, q, BLUSH_CLIENT_ESTOPPED, &se);
        req_free(q);
        q = next;
    }
    for (uint32_t i = 0; i < c->nrigs && !c->stopping; i++) {
        bc_rig *r = c->rigs[i];
        if (!r) continue;
        if (!r->reported && r->open_cb) {
            r->reported = 1;
            r->open_cb(c, BLUSH_CLIENT_ESTOPPED, &se, r->id, NULL, r->open_user);
        }
    }
    for (uint32_t i = 0; i < c->nstreams && !c->stopping; i++) {
        bc_stream *s = c->streams[i];
        if (!s) continue;
        if (!s->reported && s->cb) {
            s->reported = 1;
            s->cb(c, BLUSH_CLIENT_ESTOPPED, &se, s->id, NULL, s->user);
        }
    }
    if (!c->stopping) emit(c, BLUSH_CLIENT_EV_STOPPED, e);
}

/* The current connection failed: report, forget it, retry or stop. */
static void conn_fail(blush_client *c, int code, const char *fmt, ...)
{
    if (c->state == ST_STOPPED || c->stopping) return;
    blush_client_error e;
    va_list ap;
    va_start(ap, fmt);
    e.code = code;
    e.remote = 0;
    vsnprintf(e.msg, sizeof e.msg, fmt, ap);
    va_end(ap);
    int was_ready = c->state == ST_READY;
    if (was_ready && blush_client_now() - c->ready_at > (uint64_t)BACKOFF_RESET_MS * 1000000ull)
        c->attempts = 0;
    uv_timer_stop(&c->sync_timer);
    conn_close(c);
    if (c->cfg.reconnect < 0) {
        stop_for_good(c, &e);
        return;
    }
    reset_after_disconnect(c, &e);
    if (c->stopping) return;
    emit(c, BLUSH_CLIENT_EV_DISCONNECTED, &e);
    if (c->stopping || c->state == ST_STOPPED) return;
    schedule_retry(c);
}

static void on_handshake_timeout(uv_timer_t *t)
{
    blush_client *c = t->data;
    conn_fail(c, BLUSH_CLIENT_ETIMEOUT, "no WELCOME within %d ms", c->cfg.handshake_ms);
}

/* discard_payload on TCP: drops the skipped frame's image bytes that the
 * kernel holds, without copying them (tcp(7): MSG_TRUNC discards). Runs in
 * the alloc callback, i.e. just before libuv's own read of the readable
 * socket, so libuv then reads what follows the image. EAGAIN leaves skip
 * for the next readable event; EOF is left for libuv's read to report; any
 * other error is kept for on_read (an error is reported once by the
 * kernel, so libuv's read would not see it). */
static void discard_skip(blush_client *c, conn *cn)
{
    uv_os_fd_t fd;
    if (uv_fileno(&cn->h.handle, &fd) < 0) return;
    while (c->skip > 0) {
        size_t n = c->skip > DISCARD_MAX ? DISCARD_MAX : (size_t)c->skip;
        ssize_t k = recv(fd, NULL, n, MSG_TRUNC | MSG_DONTWAIT);
        if (k > 0) {
            c->skip -= (uint64_t)k;
            c->stats.payload_bytes_discarded += (uint64_t)k;
            if ((size_t)k < n) return; /* the socket is empty for now */
            continue;
        }
        if (k < 0 && errno == EINTR) continue;
        if (k < 0 && errno != EAGAIN && errno != EWOULDBLOCK) c->skip_err = errno;
        return;
    }
}

/* discard_payload on TCP: how many bytes the next read may take. A read
 * must stop at the end of a FRAME's fixed fields, or it would copy the
 * image: so before a header is known it takes a FRAME head's worth, a
 * FRAME's head to its end, any other message to its end. Bytes read while
 * an image is still being skipped (they arrived between the drop and the
 * read) are image bytes: a small read. */
static size_t discard_want(const blush_client *c)
{
    if (c->skip > 0) return c->skip < DISCARD_MIN_CAP ? (size_t)c->skip : DISCARD_MIN_CAP;
    size_t need = WIRE_FRAME_HEAD;
    wire_header hd;
    if (wire_header_read(c->rbuf, c->rlen, &hd)) {
        if (hd.length > c->cfg.max_message) need = c->rlen + 1; /* on_read refuses it */
        else if (hd.type == WIRE_FRAME && hd.length >= WIRE_FRAME_FIXED) need = WIRE_FRAME_HEAD;
        else need = WIRE_HEADER_SIZE + (size_t)hd.length;
    }
    return need > c->rlen ? need - c->rlen : WIRE_FRAME_HEAD;
}

static void on_alloc(uv_handle_t *h, size_t suggested, uv_buf_t *buf)
{
    (void)suggested;
    conn *cn = h->data;
    blush_client *c = cn->c;
    size_t want = READ_CHUNK, limit = 0;
    if (c->kdiscard) {
        if (c->skip > 0 && !cn->dead) discard_skip(c, cn);
        want = limit = discard_want(c);
        if (want < DISCARD_MIN_CAP) want = DISCARD_MIN_CAP;
    } else {
        /* When a large message is under way, make room for all of it so
         * the kernel can hand it over in as few reads as possible. */
        wire_header hd;
        if (wire_header_read(c->rbuf, c->rlen, &hd) && hd.length <= c->cfg.max_message) {
            size_t total = WIRE_HEADER_SIZE + (size_t)hd.length;
            if (total > c->rlen && total - c->rlen > want) want = total - c->rlen;
        }
    }
    if (c->rcap - c->rlen < want) {
        size_t nc = c->rlen + want;
        uint8_t *p = realloc(c->rbuf, nc);
        if (!p) {
            buf->base = NULL;
            buf->len = 0; /* libuv reports UV_ENOBUFS */
            return;
        }
        c->rbuf = p;
        c->rcap = nc;
    }
    buf->base = (char *)c->rbuf + c->rlen;
    buf->len = c->rcap - c->rlen;
    if (limit && buf->len > limit) buf->len = limit;
}

/* discard_payload on TCP: buf[0..len) starts with a FRAME whose header and
 * fixed fields are there but whose image is not all there. Decodes the
 * fixed fields (the codec reads a payload cut to them) into m, with data
 * NULL and data_len the image's declared size. Returns 1, 0 when buf is no
 * such frame, or a negative wire code for a malformed one. */
static int frame_head_partial(const uint8_t *buf, size_t len, wire_msg *m)
{
    wire_header hd;
    if (len < WIRE_FRAME_HEAD || !wire_header_read(buf, len, &hd)) return 0;
    if (hd.type != WIRE_FRAME || hd.length < WIRE_FRAME_FIXED || WIRE_HEADER_SIZE + (size_t)hd.length <= len) return 0;
    wire_header cut = hd;
    cut.length = WIRE_FRAME_FIXED;
    int rc = wire_decode(&cut, buf + WIRE_HEADER_SIZE, m);
    if (rc < 0) return rc;
    m->length = hd.length;
    m->u.frame.data = NULL;
    m->u.frame.data_len = (size_t)hd.length - WIRE_FRAME_FIXED;
    return 1;
}

static void handle_msg(blush_client *c, const wire_msg *m);

/* Reports the pending FRAME once its image is all dropped. Returns -1 when
 * its callback ended this connection or the client (stop reading). */
static int deliver_pending(blush_client *c, conn *cn)
{
    if (!c->has_pending || c->skip > 0) return 0;
    c->has_pending = 0;
    handle_msg(c, &c->pending);
    return cn->dead || c->stopping ? -1 : 0;
}

/* An HTTP answer where WELCOME was due: the address is a web port.
 * blushd's --http answers a HELLO at once with a 400 whose text names the
 * protocol port; other HTTP servers say something else or nothing. Waits
 * for that short answer to end (EOF, or its text arrived). Returns 0 (not
 * HTTP), 1 (wait for more) or 2 (reported; the client is stopped: another
 * try would reach the same port). */
static int http_answer(blush_client *c, int eof)
{
    if (c->state != ST_HANDSHAKE || c->rlen < 5 || memcmp(c->rbuf, "HTTP/", 5) != 0) return 0;
    static const char key[] = "the protocol port is ";
    char text[1024];
    size_t n = c->rlen < sizeof text - 1 ? c->rlen : sizeof text - 1;
    for (size_t i = 0; i < n; i++) text[i] = c->rbuf[i] && c->rbuf[i] < 0x7f ? (char)c->rbuf[i] : '?';
    text[n] = 0;
    const char *hint = strstr(text, key);
    const char *hint_end = hint ? strchr(hint, '\n') : NULL;
    if (!hint_end && !eof && n < sizeof text - 1) return 1;
    char where[300];
    snprintf(where, sizeof where, "%s:%d", c->host, c->cfg.port);
    blush_client_error e;
    if (hint && hint_end) {
        const char *p = hint + sizeof key - 1;
        int len = (int)(hint_end - p);
        long port = strtol(p, NULL, 10);
        if (port > 0 && port < 65536 && !c->is_pipe)
            blush_client_error_set(&e, BLUSH_CLIENT_EPROTOCOL,
                                   "%s answered in HTTP: this is blushd's web port; the protocol port is %ld "
                                   "(--connect %s:%ld)", where, port, c->host, port);
        else
            blush_client_error_set(&e, BLUSH_CLIENT_EPROTOCOL,
                                   "%s answered in HTTP: this is blushd's web port; the protocol port is %.*s", where,
                                   len, p);
    } else {
        const char *eol = strpbrk(text, "\r\n");
        int len = eol ? (int)(eol - text) : (int)n;
        blush_client_error_set(&e, BLUSH_CLIENT_EPROTOCOL,
                               "%s answered in HTTP (\"%.*s\"), not blushd's protocol: a web port (blushd's --http or "
                               "--metrics, or another server); blushd logs its protocol port at start (\"listening on "
                               "port ...\") and writes it to its --port-file", where, len > 80 ? 80 : len, text);
    }
    stop_for_good(c, &e);
    return 2;
}

static void on_read(uv_stream_t *st, ssize_t nread, const uv_buf_t *buf)
{
    (void)buf;
    conn *cn = st->data;
    blush_client *c = cn->c;
    if (cn->dead) return;
    if (c->skip_err) {
        int e = c->skip_err;
        c->skip_err = 0;
        conn_fail(c, BLUSH_CLIENT_EIO, "read (dropping a frame's image): %s", strerror(e));
        return;
    }
    /* The alloc callback may have dropped the last of a skipped image:
     * that frame comes before anything this read brought. */
    if (deliver_pending(c, cn) < 0) return;
    if (nread < 0) {
        if (nread == UV_EOF && http_answer(c, 1)) return;
        if (nread == UV_EOF) conn_fail(c, BLUSH_CLIENT_ECLOSED, "server closed the connection");
        else conn_fail(c, BLUSH_CLIENT_EIO, "read: %s", uv_strerror((int)nread));
        return;
    }
    size_t got = (size_t)nread;
    if (c->skip > 0 && got > 0) {
        /* The first bytes are the rest of a skipped image (rlen is 0). */
        size_t k = c->skip < got ? (size_t)c->skip : got;
        memmove(c->rbuf + c->rlen, c->rbuf + c->rlen + k, got - k);
        got -= k;
        c->skip -= k;
        c->rlen += got;
        if (deliver_pending(c, cn) < 0) return;
        got = 0;
    }
    c->rlen += got;
    if (http_answer(c, 0)) return;
    size_t off = 0;
    while (!cn->dead && !c->stopping && off < c->rlen) {
        wire_msg m;
        size_t used = 0;
        int rc = wire_parse(c->rbuf + off, c->rlen - off, c->cfg.max_message, &m, &used);
        if (rc == 0 && c->kdiscard) {
            /* A FRAME whose image is still to come: keep its fields,
             * drop the image in the kernel (discard_skip) instead of
             * reading it, report it when the last byte is gone. */
            rc = frame_head_partial(c->rbuf + off, c->rlen - off, &m);
            if (rc < 0) {
                conn_fail(c, BLUSH_CLIENT_EPROTOCOL, "server sent a malformed FRAME message: %s", wire_strerror(rc));
                return;
            }
            if (rc == 1) {
                c->skip = WIRE_HEADER_SIZE + (uint64_t)m.length - (c->rlen - off);
                off = c->rlen;
                c->pending = m;
                c->has_pending = 1;
            }
            break;
        }
        if (rc == 0) break;
        if (rc < 0) {
            if (used == 0) {
                conn_fail(c, BLUSH_CLIENT_EPROTOCOL, "server sent a %s message of %u bytes, over the %u allowed",
                          wire_type_name(m.type), (unsigned)m.length, (unsigned)c->cfg.max_message);
                return;
            }
            if (rc == WIRE_ETYPE) {
                /* New message types are a compatible extension: skip. */
                off += used;
                continue;
            }
            conn_fail(c, BLUSH_CLIENT_EPROTOCOL, "server sent a malformed %s message: %s",
                      wire_type_name(m.type), wire_strerror(rc));
            return;
        }
        off += used;
        handle_msg(c, &m);
    }
    if (cn->dead || c->stopping) return;
    if (off) {
        memmove(c->rbuf, c->rbuf + off, c->rlen - off);
        c->rlen -= off;
    }
    /* Give back memory a single huge frame left behind. */
    if (c->rlen == 0 && c->rcap > 4 * READ_CHUNK) {
        free(c->rbuf);
        c->rbuf = NULL;
        c->rcap = 0;
    }
}

static void on_connect(uv_connect_t *req, int status)
{
    conn *cn = req->data;
    blush_client *c = cn->c;
    if (cn->dead) return;
    if (status < 0) {
        conn_fail(c, BLUSH_CLIENT_ECONNECT, "connect to %s%s%d: %s", c->host, c->is_pipe ? "" : ":",
                  c->is_pipe ? 0 : c->cfg.port, uv_strerror(status));
        return;
    }
    if (!c->is_pipe) {
        uv_tcp_nodelay(&cn->h.tcp, 1);
        if (c->cfg.recv_buffer > 0) {
            int v = c->cfg.recv_buffer;
            uv_recv_buffer_size(&cn->h.handle, &v);
        }
    }
    c->rlen = 0;
    c->skip = 0;
    c->skip_err = 0;
    c->has_pending = 0;
    c->state = ST_HANDSHAKE;
    int rc = uv_read_start(&cn->h.stream, on_alloc, on_read);
    if (rc < 0) {
        conn_fail(c, BLUSH_CLIENT_EIO, "read start: %s", uv_strerror(rc));
        return;
    }
    if (c->paused) uv_read_stop(&cn->h.stream);
    wire_msg m = { .type = WIRE_HELLO, .id = ++c->next_id };
    memcpy(m.u.hello.magic, WIRE_MAGIC, 4);
    m.u.hello.major = WIRE_MAJOR;
    m.u.hello.minor = WIRE_MINOR;
    m.u.hello.token = wire_cstr(c->token);
    m.u.hello.client_name = wire_cstr(c->name);
    if (send_msg(c, &m) < 0) return;
    uv_timer_stop(&c->timer);
    uv_timer_start(&c->timer, on_handshake_timeout, (uint64_t)c->cfg.handshake_ms, 0);
}

static void start_connect(blush_client *c)
{
    if (c->stopping || c->state == ST_STOPPED) return;
    conn *cn = calloc(1, sizeof *cn);
    if (!cn) {
        schedule_retry(c);
        return;
    }
    cn->c = c;
    int rc = c->is_pipe ? uv_pipe_init(c->loop, &cn->h.pipe, 0) : uv_tcp_init(c->loop, &cn->h.tcp);
    if (rc < 0) {
        free(cn);
        schedule_retry(c);
        return;
    }
    cn->h.handle.data = cn;
    cn->creq.data = cn;
    c->freed_handles_pending++;
    c->cn = cn;
    c->state = ST_CONNECTING;
    if (c->is_pipe) {
        uv_pipe_connect(&cn->creq, &cn->h.pipe, c->host, on_connect);
    } else {
        rc = uv_tcp_connect(&cn->creq, &cn->h.tcp, (const struct sockaddr *)&c->addr, on_connect);
        if (rc < 0) conn_fail(c, BLUSH_CLIENT_ECONNECT, "connect to %s:%d: %s", c->host, c->cfg.port,
                              uv_strerror(rc));
    }
}

static void on_conn_closed(uv_handle_t *h)
{
    conn *cn = h->data;
    blush_client *c = cn->c;
    free(cn);
    c->freed_handles_pending--;
    maybe_free(c);
}

/* ------------------------------------------------------------------ */
/* Clock                                                                */

static void clock_sample(blush_client *c, uint64_t t_send, uint64_t t_recv, uint64_t server_time,
                         uint64_t *rtt_out, int64_t *off_out)
{
    uint64_t rtt = t_recv - t_send;
    /* The server read its clock somewhere inside the round trip; the
     * midpoint is the estimate with the smallest worst-case error. */
    int64_t off = (int64_t)(server_time - (t_send + rtt / 2));
    *rtt_out = rtt;
    *off_out = off;
    c->offset[c->sample_pos] = off;
    c->rtt[c->sample_pos] = rtt;
    c->sample_pos = (c->sample_pos + 1) % SYNC_SAMPLES;
    if (c->nsamples < SYNC_SAMPLES) c->nsamples++;
    int best = 0;
    for (int i = 1; i < c->nsamples; i++)
        if (c->rtt[i] < c->rtt[best]) best = i;
    c->best_offset = c->offset[best];
    c->best_rtt = c->rtt[best];
    c->synced = 1;
}

static void on_sync_timer(uv_timer_t *t)
{
    blush_client *c = t->data;
    if (c->state == ST_READY) send_ping(c, 1, NULL, NULL);
}

int blush_client_clock(const blush_client *c, int64_t *offset_ns, uint64_t *rtt_ns)
{
    if (offset_ns) *offset_ns = 0;
    if (rtt_ns) *rtt_ns = 0;
    if (!c->synced) return BLUSH_CLIENT_ENOTFOUND;
    if (offset_ns) *offset_ns = c->best_offset;
    if (rtt_ns) *rtt_ns = c->best_rtt;
    return 0;
}

/* ------------------------------------------------------------------ */
/* Incoming messages                                                    */

static void on_ready(blush_client *c)
{
    uv_timer_stop(&c->timer);
    c->state = ST_READY;
    c->ready_at = blush_client_now();
    if (c->ever_ready) c->stats.reconnects++;
    c->ever_ready = 1;
    bc_req *q = c->dhead;
    c->dhead = c->dtail = NULL;
    while (q) {
        bc_req *next = q->next;
        if (q->type == WIRE_LIST) send_list(c, (blush_client_list_cb)q->cb, q->user);
        else if (q->type == WIRE_PING) send_ping(c, 0, (blush_client_pong_cb)q->cb, q->user);
        else if (q->type == WIRE_UPLOAD_NEUTRAL) {
            bc_upload *u = q->upload;
            blush_client_error e;
            blush_client_upload_params p;
            upload_params_of(u, &p);
            if (upload_fits(c, &p, u->ext, &e) < 0) complete_oneshot(c, q, e.code, &e);
            else send_upload(c, &p, u->ext, (blush_client_done_cb)q->cb, q->user);
        }
        req_free(q);
        q = next;
        if (c->stopping) {
            /* A callback destroyed the client: the rest needs no answer. */
            while (q) { next = q->next; req_free(q); q = next; }
            return;
        }
    }
    /* Restore: every rig is re-opened; its state and streams follow its
     * OPENED (they need the new server handle). */
    for (uint32_t i = 0; i < c->nrigs; i++) {
        bc_rig *r = c->rigs[i];
        if (!r || r->dead) continue;
        if (r->closing) {
            /* Closed while disconnected: nothing to restore. */
            blush_client_done_cb cb = r->close_cb;
            void *u = r->close_user;
            rig_free(c, r);
            if (cb) cb(c, 0, NULL, u);
            if (c->stopping) return;
            continue;
        }
        if (send_open(c, r) < 0) return;
    }
    if (c->cfg.sync_ms >= 0) {
        for (int i = 0; i < SYNC_BURST; i++) send_ping(c, 1, NULL, NULL);
        uv_timer_start(&c->sync_timer, on_sync_timer, (uint64_t)c->cfg.sync_ms, (uint64_t)c->cfg.sync_ms);
    }
    emit(c, BLUSH_CLIENT_EV_READY, NULL);
}

static void on_opened(blush_client *c, bc_req *q, const wire_msg *m)
{
    bc_rig *r = rig_get(c, q->obj);
    if (!r) return;
    if (m->type == WIRE_ERROR) {
        blush_client_error e;
        char what[160];
        snprintf(what, sizeof what, "open %s/%s", r->subject, r->instance);
        fill_remote(&e, m, what);
        /* The rig and its streams die: the server will not have them. */
        for (uint32_t i = 0; i < c->nstreams && !c->stopping; i++) {
            bc_stream *s = c->streams[i];
            if (!s || s->rig != r->id) continue;
            int rep = s->reported;
            blush_client_sub_cb cb = s->cb;
            void *u = s->user;
            stream_free(c, s);
            if (!rep && cb) cb(c, e.code, &e, i + 1, NULL, u);
        }
        if (c->stopping) return;
        if (r->closing) {
            blush_client_done_cb ccb = r->close_cb;
            void *cu = r->close_user;
            rig_free(c, r);
            if (ccb) ccb(c, 0, NULL, cu);
            return;
        }
        if (!r->reported) {
            blush_client_open_cb cb = r->open_cb;
            void *u = r->open_user;
            uint32_t id = r->id;
            blush_client_done_cb scb = r->state_cb, ccb2 = r->curves_cb;
            void *su = r->state_user, *cu2 = r->curves_user;
            rig_free(c, r);
            if (scb) scb(c, e.code, &e, su);
            if (!c->stopping && ccb2) ccb2(c, e.code, &e, cu2);
            if (!c->stopping && cb) cb(c, e.code, &e, id, NULL, u);
        } else {
            r->dead = 1;
            r->st = OBJ_NONE;
            emit(c, BLUSH_CLIENT_EV_RESTORE_FAILED, &e);
        }
        return;
    }
    if (m->type != WIRE_OPENED) {
        conn_fail(c, BLUSH_CLIENT_EPROTOCOL, "OPEN answered by %s", wire_type_name(m->type));
        return;
    }
    const wire_opened *o = &m->u.opened;
    r->server = o->handle;
    r->st = OBJ_LIVE;
    blush_client_rig_info *info = &r->info;
    memset(info, 0, sizeof *info);
    wire_str_copy(info->name, sizeof info->name, o->subject);
    info->width = o->width;
    info->height = o->height;
    for (int i = 0; i < o->nb && i < BLUSH_CLIENT_MAX_BASES; i++)
        if (wire_str_copy(info->bases[info->nbases], BLUSH_CLIENT_NAME_MAX, o->bases[i]) >= 0) info->nbases++;
    info->holders = o->has_holders ? o->holders : 0;
    if (r->closing) {
        send_handle_req(c, WIRE_CLOSE, r->server, r->id, (void (*)(void))r->close_cb, r->close_user);
        r->close_cb = NULL;
        return;
    }
    if (r->has_state && r->state_unsent) {
        blush_client_done_cb cb = r->state_cb;
        void *u = r->state_user;
        r->state_cb = NULL;
        if (send_state(c, r, cb, u) < 0) return;
    }
    if (r->has_curves && r->curves_unsent) {
        blush_client_done_cb cb = r->curves_cb;
        void *u = r->curves_user;
        r->curves_cb = NULL;
        if (send_curves(c, r, cb, u) < 0) return;
    }
    for (uint32_t i = 0; i < c->nstreams; i++) {
        bc_stream *s = c->streams[i];
        if (s && s->rig == r->id && !s->dead && s->st == OBJ_NONE)
            if (send_subscribe(c, s, r) < 0) return;
    }
    if (!r->reported) {
        r->reported = 1;
        if (r->open_cb) r->open_cb(c, 0, NULL, r->id, info, r->open_user);
    }
}

static void on_subscribed(blush_client *c, bc_req *q, const wire_msg *m)
{
    bc_stream *s = stream_get(c, q->obj);
    if (!s) return;
    if (m->type == WIRE_ERROR) {
        blush_client_error e;
        fill_remote(&e, m, "subscribe");
        if (!s->reported) {
            blush_client_sub_cb cb = s->cb;
            void *u = s->user;
            uint32_t id = s->id;
            blush_client_done_cb ucb = s->gone ? s->unsub_cb : NULL;
            void *uu = s->unsub_user;
            stream_free(c, s);
            if (ucb) ucb(c, 0, NULL, uu);
            if (!c->stopping && cb) cb(c, e.code, &e, id, NULL, u);
        } else {
            s->dead = 1;
            s->st = OBJ_NONE;
            emit(c, BLUSH_CLIENT_EV_RESTORE_FAILED, &e);
        }
        return;
    }
    if (m->type != WIRE_SUBSCRIBED) {
        conn_fail(c, BLUSH_CLIENT_EPROTOCOL, "SUBSCRIBE answered by %s", wire_type_name(m->type));
        return;
    }
    s->server = m->u.subscribed.stream;
    s->st = OBJ_LIVE;
    s->in_force = s->params;
    s->in_force.content = m->u.subscribed.content;
    s->in_force.encoding = m->u.subscribed.encoding;
    s->in_force.width = m->u.subscribed.width;
    s->in_force.height = m->u.subscribed.height;
    s->in_force.max_fps = m->u.subscribed.max_fps;
    if (s->gone) {
        bc_rig *r = rig_get(c, s->rig);
        if (r && !r->closing) {
            send_handle_req(c, WIRE_UNSUBSCRIBE, s->server, s->id, (void (*)(void))s->unsub_cb, s->unsub_user);
            s->unsub_cb = NULL;
        } else {
            /* Its rig's CLOSE (already sent) ends it on the server. */
            blush_client_done_cb cb = s->unsub_cb;
            void *u = s->unsub_user;
            stream_free(c, s);
            if (cb) cb(c, 0, NULL, u);
        }
        return;
    }
    if (!s->reported) {
        s->reported = 1;
        if (s->cb) s->cb(c, 0, NULL, s->id, &s->in_force, s->user);
    }
}

static void on_reply(blush_client *c, const wire_msg *m)
{
    bc_req *q = req_take(c, m->id);
    if (m->type == WIRE_ERROR && m->u.error.code < WIRE_ERROR_COUNT) c->stats.errors_by_code[m->u.error.code]++;
    if (!q) return; /* e.g. the refusal of a SET_STATE sent without ACK */
    blush_client_error e;
    int err = m->type == WIRE_ERROR;
    if (err) fill_remote(&e, m, wire_type_name(q->type));
    switch (q->type) {
    case WIRE_OPEN:
        on_opened(c, q, m);
        break;
    case WIRE_SUBSCRIBE:
        on_subscribed(c, q, m);
        break;
    case WIRE_CLOSE: {
        bc_rig *r = rig_get(c, q->obj);
        if (r) rig_free(c, r);
        if (err) complete_oneshot(c, q, e.code, &e);
        else complete_oneshot(c, q, 0, NULL);
        break;
    }
    case WIRE_UNSUBSCRIBE: {
        bc_stream *s = stream_get(c, q->obj);
        if (s) stream_free(c, s);
        if (err) complete_oneshot(c, q, e.code, &e);
        else complete_oneshot(c, q, 0, NULL);
        break;
    }
    case WIRE_UPLOAD_NEUTRAL:
    case WIRE_CALIBRATE:
        if (err) complete_oneshot(c, q, e.code, &e);
        else if (m->type == WIRE_OK) complete_oneshot(c, q, 0, NULL);
        else conn_fail(c, BLUSH_CLIENT_EPROTOCOL, "%s answered by %s", wire_type_name(q->type), wire_type_name(m->type));
        break;
    case WIRE_SET_STATE:
    case WIRE_SET_CURVES:
        if (err) complete_oneshot(c, q, e.code, &e);
        else if (m->type == WIRE_OK) complete_oneshot(c, q, 0, NULL);
        else conn_fail(c, BLUSH_CLIENT_EPROTOCOL, "%s answered by %s", wire_type_name(q->type), wire_type_name(m->type));
        break;
    case WIRE_PING:
        if (m->type == WIRE_PONG) {
            uint64_t now = blush_client_now(), rtt;
            int64_t off;
            if (m->u.pong.client_time != q->t_send) {
                conn_fail(c, BLUSH_CLIENT_EPROTOCOL, "PONG echoed another client_time");
                break;
            }
            clock_sample(c, q->t_send, now, m->u.pong.server_time, &rtt, &off);
            if (!q->internal && q->cb) ((blush_client_pong_cb)q->cb)(c, 0, NULL, rtt, off, q->user);
        } else if (err) {
            complete_oneshot(c, q, e.code, &e);
        } else {
            conn_fail(c, BLUSH_CLIENT_EPROTOCOL, "PING answered by %s", wire_type_name(m->type));
        }
        break;
    case WIRE_LIST:
        if (m->type == WIRE_SUBJECTS) {
            int n = m->u.subjects.n;
            blush_client_subject *list = calloc(n ? (size_t)n : 1, sizeof *list);
            if (!list) {
                blush_client_error_set(&e, BLUSH_CLIENT_ENOMEM, "LIST: out of memory");
                complete_oneshot(c, q, e.code, &e);
                break;
            }
            wire_subjects_iter it;
            wire_subject_info si;
            int k = 0;
            wire_subjects_iter_init(&it, &m->u.subjects);
            while (k < n && wire_subjects_next(&it, &si) == 1) {
                blush_client_subject *d = &list[k++];
                wire_str_copy(d->name, sizeof d->name, si.name);
                d->width = si.width;
                d->height = si.height;
                for (int j = 0; j < si.nb && j < BLUSH_CLIENT_MAX_BASES; j++)
                    if (wire_str_copy(d->bases[d->nbases], BLUSH_CLIENT_NAME_MAX, si.bases[j]) >= 0) d->nbases++;
            }
            if (q->cb) ((blush_client_list_cb)q->cb)(c, 0, NULL, list, k, q->user);
            free(list);
        } else if (err) {
            complete_oneshot(c, q, e.code, &e);
        } else {
            conn_fail(c, BLUSH_CLIENT_EPROTOCOL, "LIST answered by %s", wire_type_name(m->type));
        }
        break;
    default:
        break;
    }
    free(q);
}

static void on_frame_msg(blush_client *c, const wire_msg *m)
{
    const wire_frame *fr = &m->u.frame;
    bc_stream *s = stream_by_server(c, fr->stream);
    /* A frame of a stream we unsubscribed (or never had) is ignored: the
     * server may have sent it before our UNSUBSCRIBE arrived. */
    if (!s || s->gone || s->dead) return;
    c->stats.frames++;
    c->stats.frame_bytes += fr->data_len;
    if (!c->cfg.on_frame) return;
    blush_client_frame f;
    f.stream = s->id;
    f.rig = s->rig;
    f.state_seq = fr->state_seq;
    f.t_state = fr->t_state;
    f.t_ready = fr->t_ready;
    f.t_recv = blush_client_now();
    f.clock_synced = c->synced;
    f.t_recv_server = (int64_t)f.t_recv + (c->synced ? c->best_offset : 0);
    f.content = fr->content;
    f.encoding = fr->encoding;
    f.width = fr->width;
    f.height = fr->height;
    f.data = c->cfg.discard_payload ? NULL : fr->data;
    f.size = fr->data_len;
    c->cfg.on_frame(c, &f, c->cfg.user);
}

static void on_state_msg(blush_client *c, const wire_msg *m)
{
    const wire_state_msg *sm = &m->u.state;
    bc_stream *s = stream_by_server(c, sm->stream);
    if (!s || s->gone || s->dead || !c->cfg.on_state) return;
    /* Large (two fixed arrays): one per client would do, but a callback may
     * re-enter; it lives on the heap for the call. */
    blush_client_state_msg *o = calloc(1, sizeof *o);
    if (!o) return;
    o->stream = s->id;
    o->rig = s->rig;
    o->state_seq = sm->state_seq;
    o->t_state = sm->t_state;
    o->t_recv = blush_client_now();
    o->t_recv_server = (int64_t)o->t_recv + (c->synced ? c->best_offset : 0);
    o->applied.global_scale = sm->global_scale;
    o->has_timecode = sm->has_timecode;
    o->timecode_ns = sm->timecode_ns;
    for (int i = 0; i < sm->n && o->applied.n < BLUSH_CLIENT_MAX_BASES; i++)
        if (wire_str_copy(o->applied.names[o->applied.n], BLUSH_CLIENT_NAME_MAX, sm->w[i].basis) >= 0)
            o->applied.weights[o->applied.n++] = sm->w[i].weight;
    for (int i = 0; i < sm->m && o->curves.n < BLUSH_CLIENT_MAX_CURVES; i++)
        if (wire_str_copy(o->curves.names[o->curves.n], BLUSH_CLIENT_NAME_MAX, sm->c[i].name) >= 0)
            o->curves.values[o->curves.n++] = sm->c[i].value;
    c->cfg.on_state(c, o, c->cfg.user);
    free(o);
}

static void handle_msg(blush_client *c, const wire_msg *m)
{
    if (c->state == ST_HANDSHAKE) {
        if (m->type == WIRE_WELCOME) {
            const wire_welcome *w = &m->u.welcome;
            if (w->major != WIRE_MAJOR) {
                blush_client_error e;
                blush_client_error_set(&e, BLUSH_CLIENT_EPROTOCOL, "server speaks protocol %u, not %d",
                                       w->major, WIRE_MAJOR);
                stop_for_good(c, &e);
                return;
            }
            memset(&c->welcome, 0, sizeof c->welcome);
            c->welcome.major = w->major;
            c->welcome.minor = w->minor;
            wire_str_copy(c->welcome.server_name, sizeof c->welcome.server_name, w->server_name);
            c->welcome.role = w->role;
            c->welcome.max_payload = w->max_payload;
            c->welcome.max_width = w->max_width;
            c->welcome.max_height = w->max_height;
            c->welcome.max_fps = w->max_fps;
            on_ready(c);
            return;
        }
        if (m->type == WIRE_ERROR) {
            blush_client_error e;
            fill_remote(&e, m, "HELLO");
            if (m->u.error.code < WIRE_ERROR_COUNT) c->stats.errors_by_code[m->u.error.code]++;
            if (m->u.error.code == WIRE_CODE_AUTH && c->token_defaulted)
                /* Nobody chose a token, so "unknown token" would mislead:
                 * the server has a tokens file and wants one. */
                blush_client_error_set(&e, BLUSH_CLIENT_EREMOTE, "this server needs a token (%s)", c->token_hint);
            e.remote = m->u.error.code;
            if (m->u.error.code == WIRE_CODE_AUTH || m->u.error.code == WIRE_CODE_VERSION) {
                /* Retrying cannot fix a bad token or version. */
                stop_for_good(c, &e);
            } else {
                conn_fail(c, BLUSH_CLIENT_EREMOTE, "%s", e.msg);
            }
            return;
        }
        conn_fail(c, BLUSH_CLIENT_EPROTOCOL, "server sent %s before WELCOME", wire_type_name(m->type));
        return;
    }
    switch (m->type) {
    case WIRE_FRAME:
        on_frame_msg(c, m);
        break;
    case WIRE_STATE:
        on_state_msg(c, m);
        break;
    case WIRE_OPENED:
    case WIRE_SUBSCRIBED:
    case WIRE_SUBJECTS:
    case WIRE_PONG:
    case WIRE_OK:
    case WIRE_ERROR:
        on_reply(c, m);
        break;
    default:
        /* Client-to-server types or a second WELCOME: not for us. */
        conn_fail(c, BLUSH_CLIENT_EPROTOCOL, "unexpected %s from the server", wire_type_name(m->type));
        break;
    }
}

/* ------------------------------------------------------------------ */
/* Public API                                                           */

static int resolve(blush_client *c, blush_client_error *err)
{
    if (!strncmp(c->host, "unix:", 5)) {
        memmove(c->host, c->host + 5, strlen(c->host + 5) + 1);
        if (!c->host[0]) return blush_client_error_set(err, BLUSH_CLIENT_EINVAL, "empty unix socket path");
        c->is_pipe = 1;
        return 0;
    }
    const char *h = strcmp(c->host, "localhost") ? c->host : "127.0.0.1";
    if (uv_ip4_addr(h, c->cfg.port, (struct sockaddr_in *)&c->addr) == 0) return 0;
    if (uv_ip6_addr(h, c->cfg.port, (struct sockaddr_in6 *)&c->addr) == 0) return 0;
    /* A name: resolved once, here, before the loop runs (creation is
     * setup; the loop itself never blocks on DNS). */
    struct addrinfo hints = { .ai_socktype = SOCK_STREAM }, *res = NULL;
    int rc = getaddrinfo(c->host, NULL, &hints, &res);
    if (rc != 0 || !res)
        return blush_client_error_set(err, BLUSH_CLIENT_ECONNECT, "cannot resolve \"%s\": %s", c->host,
                                      gai_strerror(rc));
    memcpy(&c->addr, res->ai_addr, res->ai_addrlen);
    if (res->ai_family == AF_INET) ((struct sockaddr_in *)&c->addr)->sin_port = htons((uint16_t)c->cfg.port);
    else ((struct sockaddr_in6 *)&c->addr)->sin6_port = htons((uint16_t)c->cfg.port);
    freeaddrinfo(res);
    return 0;
}

static int copy_cfg_str(char *dst, size_t cap, const char *src, const char *def, const char *what,
                        blush_client_error *err)
{
    if (!src) src = def;
    size_t n = strlen(src);
    if (n >= cap) return blush_client_error_set(err, BLUSH_CLIENT_EINVAL, "%s is longer than %zu bytes", what, cap - 1);
    memcpy(dst, src, n + 1);
    return 0;
}

int blush_client_create(uv_loop_t *loop, const blush_client_config *cfg, blush_client **out,
                        blush_client_error *err)
{
    *out = NULL;
    if (!loop || !cfg) return blush_client_error_set(err, BLUSH_CLIENT_EINVAL, "no loop or config");
    blush_client *c = calloc(1, sizeof *c);
    if (!c) return blush_client_error_set(err, BLUSH_CLIENT_ENOMEM, "out of memory");
    c->loop = loop;
    c->cfg = *cfg;
    if (!c->cfg.port) c->cfg.port = WIRE_DEFAULT_PORT;
    if (!c->cfg.backoff_ms) c->cfg.backoff_ms = BLUSH_CLIENT_DEFAULT_BACKOFF_MS;
    if (!c->cfg.backoff_cap_ms) c->cfg.backoff_cap_ms = BLUSH_CLIENT_DEFAULT_BACKOFF_CAP_MS;
    if (!c->cfg.handshake_ms) c->cfg.handshake_ms = BLUSH_CLIENT_DEFAULT_HANDSHAKE_MS;
    if (!c->cfg.sync_ms) c->cfg.sync_ms = BLUSH_CLIENT_DEFAULT_SYNC_MS;
    if (!c->cfg.max_message) c->cfg.max_message = BLUSH_CLIENT_DEFAULT_MAX_MESSAGE;
    int rc;
    if ((rc = copy_cfg_str(c->host, sizeof c->host, cfg->host, "127.0.0.1", "host", err)) < 0 ||
        (rc = copy_cfg_str(c->token, sizeof c->token, cfg->token, "blush", "token", err)) < 0 ||
        (rc = copy_cfg_str(c->name, sizeof c->name, cfg->name, "blush-client", "client name", err)) < 0 ||
        (rc = copy_cfg_str(c->token_hint, sizeof c->token_hint, cfg->token_hint, "blush_client_config.token",
                           "token hint", err)) < 0)
        goto fail;
    c->token_defaulted = !cfg->token;
    if (c->cfg.port < 1 || c->cfg.port > 65535 || c->cfg.backoff_ms < 1 || c->cfg.backoff_cap_ms < c->cfg.backoff_ms ||
        c->cfg.handshake_ms < 1 || c->cfg.max_message < 64) {
        rc = blush_client_error_set(err, BLUSH_CLIENT_EINVAL, "invalid client configuration");
        goto fail;
    }
    if (!c->token[0] || !wire_name_valid(wire_cstr(c->name))) {
        rc = blush_client_error_set(err, BLUSH_CLIENT_EINVAL, "token empty or client name \"%s\" not [A-Za-z0-9_.-]{1,63}",
                                    c->name);
        goto fail;
    }
    if ((rc = resolve(c, err)) < 0) goto fail;
    c->kdiscard = c->cfg.discard_payload && !c->is_pipe;
    c->rng = blush_client_now() ^ (uint64_t)(uintptr_t)c ^ 0x9e3779b97f4a7c15ull;
    if (!c->rng) c->rng = 1;
    uv_timer_init(loop, &c->timer);
    uv_timer_init(loop, &c->sync_timer);
    c->timer.data = c;
    c->sync_timer.data = c;
    c->freed_handles_pending = 2;
    *out = c;
    start_connect(c);
    return 0;
fail:
    free(c);
    return rc;
}

static void free_all(blush_client *c)
{
    for (uint32_t i = 0; i < c->nrigs; i++) free(c->rigs[i]);
    for (uint32_t i = 0; i < c->nstreams; i++) free(c->streams[i]);
    free(c->rigs);
    free(c->streams);
    bc_req *q = c->head;
    while (q) { bc_req *n = q->next; free(q); q = n; }
    q = c->dhead;
    while (q) { bc_req *n = q->next; req_free(q); q = n; }
    free(c->rbuf);
    free(c);
}

static void maybe_free(blush_client *c)
{
    if (c->stopping && c->freed_handles_pending == 0) free_all(c);
}

static void on_timer_closed(uv_handle_t *h)
{
    blush_client *c = h->data;
    c->freed_handles_pending--;
    maybe_free(c);
}

static void on_bye_shutdown(uv_shutdown_t *req, int status)
{
    (void)status;
    conn *cn = req->data;
    if (!uv_is_closing(&cn->h.handle)) uv_close(&cn->h.handle, on_conn_closed);
}

void blush_client_destroy(blush_client *c)
{
    if (!c || c->stopping) return;
    c->stopping = 1;
    conn *cn = c->cn;
    /* A server that stopped reading would hold a shutdown forever. */
    if (cn && c->state == ST_READY && uv_stream_get_write_queue_size(&cn->h.stream) < 65536) {
        /* BYE, then a shutdown that completes once it is written: the close
         * must not cancel the BYE still in the write queue. */
        wire_msg m = { .type = WIRE_BYE, .id = ++c->next_id };
        send_msg(c, &m);
        uv_read_stop(&cn->h.stream);
        c->cn = NULL;
        cn->dead = 1;
        cn->sreq.data = cn;
        if (uv_shutdown(&cn->sreq, &cn->h.stream, on_bye_shutdown) < 0) uv_close(&cn->h.handle, on_conn_closed);
    } else {
        conn_close(c);
    }
    uv_close((uv_handle_t *)&c->timer, on_timer_closed);
    uv_close((uv_handle_t *)&c->sync_timer, on_timer_closed);
}

int blush_client_ready(const blush_client *c) { return c->state == ST_READY; }

const blush_client_welcome *blush_client_welcome_info(const blush_client *c) { return &c->welcome; }

const blush_client_stats *blush_client_get_stats(const blush_client *c) { return &c->stats; }

static int check_usable(blush_client *c, blush_client_error *err)
{
    if (c->stopping || c->state == ST_STOPPED)
        return blush_client_error_set(err, BLUSH_CLIENT_ESTOPPED, "client stopped");
    return 0;
}

int blush_client_pause_reading(blush_client *c, int paused)
{
    if (check_usable(c, NULL) < 0) return BLUSH_CLIENT_ESTOPPED;
    c->paused = paused ? 1 : 0;
    if (c->cn && !c->cn->dead && c->state >= ST_HANDSHAKE) {
        if (paused) uv_read_stop(&c->cn->h.stream);
        else uv_read_start(&c->cn->h.stream, on_alloc, on_read);
    }
    return 0;
}

static bc_req *defer_push(blush_client *c, uint16_t type, void (*cb)(void), void *user)
{
    bc_req *q = calloc(1, sizeof *q);
    if (!q) return NULL;
    q->type = type;
    q->cb = cb;
    q->user = user;
    if (c->dtail) c->dtail->next = q;
    else c->dhead = q;
    c->dtail = q;
    return q;
}

int blush_client_list(blush_client *c, blush_client_list_cb cb, void *user)
{
    int rc = check_usable(c, NULL);
    if (rc < 0) return rc;
    if (c->state == ST_READY) return send_list(c, cb, user);
    return defer_push(c, WIRE_LIST, (void (*)(void))cb, user) ? 0 : BLUSH_CLIENT_ENOMEM;
}

int blush_client_ping(blush_client *c, blush_client_pong_cb cb, void *user)
{
    int rc = check_usable(c, NULL);
    if (rc < 0) return rc;
    if (c->state == ST_READY) return send_ping(c, 0, cb, user);
    return defer_push(c, WIRE_PING, (void (*)(void))cb, user) ? 0 : BLUSH_CLIENT_ENOMEM;
}

int blush_client_calibrate(blush_client *c, uint32_t id, int action, float seconds, blush_client_done_cb cb,
                           void *user)
{
    int rc = check_usable(c, NULL);
    if (rc < 0) return rc;
    bc_rig *r = rig_get(c, id);
    if (!r || r->closing || r->dead) return BLUSH_CLIENT_ENOTFOUND;
    if (action < 0 || action > 255 || !(seconds >= 0.0f && seconds <= 1e6f)) return BLUSH_CLIENT_EINVAL;
    /* Not kept for a reconnect: a pose taken later is another pose. */
    if (r->st != OBJ_LIVE || c->state != ST_READY) return BLUSH_CLIENT_ECLOSED;
    bc_req *q = req_push(c, WIRE_CALIBRATE, r->id);
    if (!q) return BLUSH_CLIENT_ENOMEM;
    q->cb = (void (*)(void))cb;
    q->user = user;
    wire_msg m = { .type = WIRE_CALIBRATE, .id = q->id };
    m.u.calibrate.handle = r->server;
    m.u.calibrate.action = (uint8_t)action;
    m.u.calibrate.seconds = seconds;
    rc = send_msg(c, &m);
    if (rc < 0) req_drop(c, q);
    return rc < 0 ? rc : 0;
}

int blush_client_open(blush_client *c, const char *subject, const char *instance, blush_client_open_cb cb,
                      void *user, uint32_t *rig)
{
    if (rig) *rig = 0;
    int rc = check_usable(c, NULL);
    if (rc < 0) return rc;
    if (!instance) instance = "";
    if (!subject || !wire_name_valid(wire_cstr(subject)) || (instance[0] && !wire_name_valid(wire_cstr(instance))))
        return BLUSH_CLIENT_EINVAL;
    if (grow_ptrs((void ***)&c->rigs, &c->caprigs, c->nrigs + 1) < 0) return BLUSH_CLIENT_ENOMEM;
    bc_rig *r = calloc(1, sizeof *r);
    if (!r) return BLUSH_CLIENT_ENOMEM;
    r->id = c->nrigs + 1;
    snprintf(r->subject, sizeof r->subject, "%s", subject);
    snprintf(r->instance, sizeof r->instance, "%s", instance);
    r->open_cb = cb;
    r->open_user = user;
    blush_client_state_init(&r->last);
    c->rigs[c->nrigs++] = r;
    if (rig) *rig = r->id;
    if (c->state == ST_READY) send_open(c, r);
    return (int)r->id;
}

int blush_client_close_rig(blush_client *c, uint32_t id, blush_client_done_cb cb, void *user)
{
    int rc = check_usable(c, NULL);
    if (rc < 0) return rc;
    bc_rig *r = rig_get(c, id);
    if (!r || r->closing) return BLUSH_CLIENT_ENOTFOUND;
    r->closing = 1;
    /* Its streams end with it: no frame of them is delivered from now on. */
    for (uint32_t i = 0; i < c->nstreams; i++) {
        bc_stream *s = c->streams[i];
        if (s && s->rig == id) {
            s->gone = 1;
            if (s->st != OBJ_SENT) stream_free(c, s);
        }
    }
    if (r->state_cb) {
        blush_client_error e;
        blush_client_error_set(&e, BLUSH_CLIENT_ESUPERSEDED, "rig closed before its state was sent");
        blush_client_done_cb scb = r->state_cb;
        r->state_cb = NULL;
        scb(c, e.code, &e, r->state_user);
    }
    if (r->st == OBJ_LIVE) {
        rc = send_handle_req(c, WIRE_CLOSE, r->server, r->id, (void (*)(void))cb, user);
        if (rc < 0) return rc;
    } else if (r->st == OBJ_SENT) {
        /* The OPEN is under way: its OPENED sends the CLOSE. */
        r->close_cb = cb;
        r->close_user = user;
    } else {
        rig_free(c, r);
        if (cb) cb(c, 0, NULL, user);
    }
    return 0;
}

int blush_client_set_state(blush_client *c, uint32_t id, const blush_client_state *st, blush_client_done_cb cb,
                           void *user)
{
    int rc = check_usable(c, NULL);
    if (rc < 0) return rc;
    bc_rig *r = rig_get(c, id);
    if (!r || r->closing || r->dead) return BLUSH_CLIENT_ENOTFOUND;
    if (!st || st->n < 0 || st->n > BLUSH_CLIENT_MAX_BASES) return BLUSH_CLIENT_EINVAL;
    if (r->state_cb) {
        blush_client_error e;
        blush_client_error_set(&e, BLUSH_CLIENT_ESUPERSEDED, "a newer state replaced it before it was sent");
        blush_client_done_cb scb = r->state_cb;
        r->state_cb = NULL;
        scb(c, e.code, &e, r->state_user);
        if (c->stopping) return BLUSH_CLIENT_ESTOPPED;
    }
    r->seq++;
    if (r->seq == 0) r->seq = 1; /* 0 is the initial state's seq */
    r->last = *st;
    r->has_state = 1;
    r->state_unsent = 1;
    if (r->st == OBJ_LIVE && c->state == ST_READY) {
        rc = send_state(c, r, cb, user);
        if (rc == BLUSH_CLIENT_ECLOSED) {
            /* A closed connection keeps the state (and its ack) for the restore. */
            r->state_cb = cb;
            r->state_user = user;
        } else if (rc < 0) {
            return rc;
        }
    } else {
        r->state_cb = cb;
        r->state_user = user;
    }
    return (int)(r->seq & 0x7fffffff);
}

int blush_client_set_curves(blush_client *c, uint32_t id, const blush_client_curves *cv, blush_client_done_cb cb,
                            void *user)
{
    int rc = check_usable(c, NULL);
    if (rc < 0) return rc;
    bc_rig *r = rig_get(c, id);
    if (!r || r->closing || r->dead) return BLUSH_CLIENT_ENOTFOUND;
    if (!cv || cv->n < 0 || cv->n > BLUSH_CLIENT_MAX_CURVES) return BLUSH_CLIENT_EINVAL;
    if (r->curves_cb) {
        blush_client_error e;
        blush_client_error_set(&e, BLUSH_CLIENT_ESUPERSEDED, "newer curves replaced them before they were sent");
        blush_client_done_cb scb = r->curves_cb;
        r->curves_cb = NULL;
        scb(c, e.code, &e, r->curves_user);
        if (c->stopping) return BLUSH_CLIENT_ESTOPPED;
    }
    r->seq++;
    if (r->seq == 0) r->seq = 1;
    r->curves = *cv;
    r->has_curves = 1;
    r->curves_unsent = 1;
    if (r->st == OBJ_LIVE && c->state == ST_READY) {
        rc = send_curves(c, r, cb, user);
        if (rc == BLUSH_CLIENT_ECLOSED) {
            r->curves_cb = cb;
            r->curves_user = user;
        } else if (rc < 0) {
            return rc;
        }
    } else {
        r->curves_cb = cb;
        r->curves_user = user;
    }
    return (int)(r->seq & 0x7fffffff);
}

int blush_client_subscribe(blush_client *c, uint32_t rig, const blush_client_sub_params *p, blush_client_sub_cb cb,
                           void *user, uint32_t *stream)
{
    if (stream) *stream = 0;
    int rc = check_usable(c, NULL);
    if (rc < 0) return rc;
    bc_rig *r = rig_get(c, rig);
    if (!r || r->closing || r->dead) return BLUSH_CLIENT_ENOTFOUND;
    if (!p || p->width < 0 || p->width > 65535 || p->height < 0 || p->height > 65535 || p->max_fps < 0 ||
        p->max_fps > 65535 || p->quality < 0 || p->quality > 255 || p->content < 0 || p->content > 255 ||
        p->encoding < 0 || p->encoding > 255)
        return BLUSH_CLIENT_EINVAL;
    if (grow_ptrs((void ***)&c->streams, &c->capstreams, c->nstreams + 1) < 0) return BLUSH_CLIENT_ENOMEM;
    bc_stream *s = calloc(1, sizeof *s);
    if (!s) return BLUSH_CLIENT_ENOMEM;
    s->id = c->nstreams + 1;
    s->rig = rig;
    s->params = *p;
    s->cb = cb;
    s->user = user;
    c->streams[c->nstreams++] = s;
    if (stream) *stream = s->id;
    if (r->st == OBJ_LIVE && c->state == ST_READY) send_subscribe(c, s, r);
    return (int)s->id;
}

int blush_client_unsubscribe(blush_client *c, uint32_t id, blush_client_done_cb cb, void *user)
{
    int rc = check_usable(c, NULL);
    if (rc < 0) return rc;
    bc_stream *s = stream_get(c, id);
    if (!s || s->gone) return BLUSH_CLIENT_ENOTFOUND;
    s->gone = 1;
    if (s->st == OBJ_LIVE) {
        return send_handle_req(c, WIRE_UNSUBSCRIBE, s->server, s->id, (void (*)(void))cb, user);
    } else if (s->st == OBJ_SENT) {
        s->unsub_cb = cb;
        s->unsub_user = user;
    } else {
        stream_free(c, s);
        if (cb) cb(c, 0, NULL, user);
    }
    return 0;
}

static int upload_common(blush_client *c, const blush_client_upload_params *p, int ext, blush_client_done_cb cb,
                         void *user, blush_client_error *err)
{
    const char *new_subject = p->new_subject, *source = p->source;
    int width = p->width, height = p->height;
    const float *pixels = p->pixels;
    int rc = check_usable(c, err);
    if (rc < 0) return rc;
    if (!new_subject || !wire_name_valid(wire_cstr(new_subject)))
        return blush_client_error_set(err, BLUSH_CLIENT_EINVAL, "upload: new subject name \"%s\" is not [A-Za-z0-9_.-]{1,63}",
                                      new_subject ? new_subject : "(null)");
    if (!source || !wire_name_valid(wire_cstr(source)))
        return blush_client_error_set(err, BLUSH_CLIENT_EINVAL, "upload: source subject name \"%s\" is not [A-Za-z0-9_.-]{1,63}",
                                      source ? source : "(null)");
    if (width < 1 || width > 65535 || height < 1 || height > 65535)
        return blush_client_error_set(err, BLUSH_CLIENT_ERANGE,
                                      "upload %s: map size %dx%d does not fit the protocol's u16 width and height",
                                      new_subject, width, height);
    if (!pixels) return blush_client_error_set(err, BLUSH_CLIENT_EINVAL, "upload %s: no pixels", new_subject);
    if (c->state == ST_READY) {
        if ((rc = upload_fits(c, p, ext, err)) < 0) return rc;
        rc = send_upload(c, p, ext, cb, user);
        if (rc < 0) return blush_client_error_set(err, rc, "upload %s: %s", new_subject, blush_client_strerror(rc));
        return 0;
    }
    size_t npx = (size_t)width * (size_t)height;
    size_t nmaps = p->melanin ? 2 : 1;
    bc_upload *u = malloc(sizeof *u + nmaps * npx * sizeof(float));
    if (!u) return blush_client_error_set(err, BLUSH_CLIENT_ENOMEM, "upload %s: out of memory for %zu pixels", new_subject, npx);
    snprintf(u->subject, sizeof u->subject, "%s", new_subject);
    snprintf(u->source, sizeof u->source, "%s", source);
    u->width = width;
    u->height = height;
    u->ext = ext;
    u->replace = p->replace;
    u->has_melanin = p->melanin != NULL;
    memcpy(u->pixels, pixels, npx * sizeof(float));
    if (p->melanin) memcpy(u->pixels + npx, p->melanin, npx * sizeof(float));
    bc_req *q = defer_push(c, WIRE_UPLOAD_NEUTRAL, (void (*)(void))cb, user);
    if (!q) {
        free(u);
        return blush_client_error_set(err, BLUSH_CLIENT_ENOMEM, "upload %s: out of memory", new_subject);
    }
    q->upload = u;
    return 0;
}

int blush_client_upload(blush_client *c, const char *new_subject, const char *source, int width, int height,
                        const float *pixels, blush_client_done_cb cb, void *user, blush_client_error *err)
{
    /* The 1.0 message: no flags byte, so the server replaces as it always did. */
    blush_client_upload_params p = { new_subject, source, width, height, pixels, NULL, 1 };
    return upload_common(c, &p, 0, cb, user, err);
}

int blush_client_upload_ex(blush_client *c, const blush_client_upload_params *p, blush_client_done_cb cb,
                           void *user, blush_client_error *err)
{
    if (!p) return blush_client_error_set(err, BLUSH_CLIENT_EINVAL, "upload: no parameters");
    return upload_common(c, p, 1, cb, user, err);
}
