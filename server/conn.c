/* The conn layer (conn.h): reads, v1 framing, writes, backpressure,
 * timeouts and closing of one client connection, and the plain transport
 * (TCP or a Unix socket). The owner's events are the only way up. Runs on
 * the loop thread. */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "conn.h"

/* ------------------------------------------------------------------ */
/* Writes                                                              */

/* W_RAW: bytes that go out as they are (HTTP, WebSocket control frames);
 * accounted like replies. W_MESSAGE: srv_conn_write's, the maker is told. */
enum { W_REPLY, W_MESSAGE, W_RAW };

static void check_output_cap(srv_conn *c)
{
    size_t q = uv_stream_get_write_queue_size(&c->h.stream);
    if (q > c->lim->output_cap && !c->closed) {
        srv_log("conn %llu: %zu bytes queued, over the output cap; disconnecting",
                (unsigned long long)c->id, q);
        srv_conn_hard_close(c);
    }
}

static void on_linger(uv_timer_t *t);

static void on_write(uv_write_t *req, int status)
{
    srv_write *w = (srv_write *)req;
    srv_conn *c = w->conn;
    if (status == 0) c->metrics->bytes_sent += w->bytes;
    if (w->kind == W_MESSAGE) {
        if (status == 0) c->last_activity = srv_now_ns();
        w->done(w, status);
        return;
    }
    c->reply_queued -= w->bytes;
    free(w->buf);
    free(w);
    /* A closing connection that still drains a large reply (a render
     * asset goes out in pieces) lingers from its last progress: a slow
     * reader keeps it, one that stopped reading still loses it. */
    if (status == 0 && c->shutting && !c->closed && !c->ops->keep_timer) {
        uv_timer_stop(&c->timer);
        uv_timer_start(&c->timer, on_linger, (uint64_t)c->lim->linger_ms, 0);
    }
    if (c->paused && c->reply_queued <= c->lim->reply_backlog / 2) srv_conn_resume(c);
}

static int queue_write(srv_conn *c, srv_write *w, const uv_buf_t *bufs, int n)
{
    uv_buf_t all[4];
    if (c->ops->message_head && w->kind != W_RAW) {
        /* One v1 message, one transport message: the head goes in front,
         * the message's own buffers (a shared image) stay as they are. */
        uint64_t total = 0;
        for (int i = 0; i < n; i++) total += bufs[i].len;
        size_t hl = c->ops->message_head(c, w->thead, total);
        all[0] = uv_buf_init((char *)w->thead, (unsigned)hl);
        for (int i = 0; i < n && i < 3; i++) all[i + 1] = bufs[i];
        bufs = all;
        n = (n < 3 ? n : 3) + 1;
    }
    int rc = uv_write(&w->req, &c->h.stream, bufs, (unsigned)n, on_write);
    if (rc != 0) return rc;
    check_output_cap(c);
    return 0;
}

/* Replies and raw bytes: w->buf is owned and counted in reply_queued. */
static int queue_owned(srv_conn *c, srv_write *w, uint8_t *buf, size_t n, int kind)
{
    w->conn = c;
    w->kind = kind;
    w->bytes = n;
    w->buf = buf;
    uv_buf_t b = uv_buf_init((char *)buf, (unsigned)n);
    c->reply_queued += n;
    if (queue_write(c, w, &b, 1) != 0) {
        c->reply_queued -= n;
        free(buf);
        free(w);
        srv_conn_hard_close(c);
        return -1;
    }
    return 0;
}

int srv_conn_send(srv_conn *c, const wire_msg *m)
{
    if (c->closed || c->shutting) return -1;
    srv_write *w = calloc(1, sizeof *w);
    if (!w) return -1;
    uint8_t *buf;
    size_t n;
    int rc = wire_encode_alloc(m, &buf, &n);
    if (rc < 0) {
        srv_log("conn %llu: cannot encode %s: %s", (unsigned long long)c->id, wire_type_name(m->type), wire_strerror(rc));
        free(w);
        return -1;
    }
    return queue_owned(c, w, buf, n, W_REPLY);
}

int srv_conn_write_raw(srv_conn *c, uint8_t *buf, size_t n)
{
    srv_write *w = c->closed || c->shutting ? NULL : calloc(1, sizeof *w);
    if (!w) { free(buf); return -1; }
    return queue_owned(c, w, buf, n, W_RAW);
}

int srv_conn_write(srv_conn *c, srv_write *w, const uv_buf_t *bufs, int n, srv_write_done done)
{
    if (c->closed || c->shutting) return -1;
    w->conn = c;
    w->kind = W_MESSAGE;
    w->done = done;
    w->bytes = 0;
    for (int i = 0; i < n; i++) w->bytes += bufs[i].len;
    if (queue_write(c, w, bufs, n) != 0) {
        srv_conn_hard_close(c);
        return -1;
    }
    return 0;
}

int srv_conn_send_error(srv_conn *c, uint32_t id, int code, const char *fmt, ...)
{
    char msg[WIRE_ERRMSG_MAX + 1];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    if (code > 0 && code < WIRE_ERROR_COUNT) c->metrics->errors[code]++;
    wire_msg m = { .type = WIRE_ERROR, .id = id };
    m.u.error.code = (uint16_t)code;
    m.u.error.message = wire_cstr(msg);
    return srv_conn_send(c, &m);
}

/* ------------------------------------------------------------------ */
/* Closing                                                             */

static void on_conn_closed(uv_handle_t *h)
{
    srv_conn *c = h->data;
    if (--c->closes_pending > 0) return;
    if (c->ops->free) c->ops->free(c);
    free(c->rbuf);
    c->ev->freed(c);
    free(c);
}

void srv_conn_hard_close(srv_conn *c)
{
    if (c->closed) return;
    c->closed = 1;
    c->state = SRV_CONN_CLOSING;
    c->ev->closing(c);
    c->closes_pending = 2;
    uv_close(&c->h.handle, on_conn_closed);
    uv_close((uv_handle_t *)&c->timer, on_conn_closed);
}

/* Lingering close (transports that ask for it: --http): after our FIN,
 * read and drop until the peer's FIN (or the linger timer), so that
 * closing a socket with unread bytes (a browser's close frame, a request
 * body) does not reset the connection before the peer has read our last
 * response. */
static void on_drain_alloc(uv_handle_t *h, size_t suggested, uv_buf_t *buf)
{
    (void)h;
    (void)suggested;
    static char sink[16384]; /* loop thread only; the bytes are dropped */
    *buf = uv_buf_init(sink, sizeof sink);
}

static void on_drain_read(uv_stream_t *s, ssize_t nread, const uv_buf_t *buf)
{
    (void)buf;
    if (nread < 0) srv_conn_hard_close(s->data);
}

static void on_shutdown(uv_shutdown_t *req, int status)
{
    srv_conn *c = req->data;
    if (status == 0 && c->ops->linger && !c->closed &&
        uv_read_start(&c->h.stream, on_drain_alloc, on_drain_read) == 0) {
        c->reading = 1;
        return;
    }
    srv_conn_hard_close(c);
}

static void on_linger(uv_timer_t *t) { srv_conn_hard_close(t->data); }

void srv_conn_close(srv_conn *c, int flush, const char *why)
{
    if (c->closed) return;
    if (c->state != SRV_CONN_CLOSING && !c->ops->quiet)
        srv_log("conn %llu%s%s: closing (%s)", (unsigned long long)c->id, c->name[0] ? " " : "", c->name, why);
    c->state = SRV_CONN_CLOSING;
    srv_conn_stop_reading(c);
    /* Pending frames are dropped; queued replies still go out. */
    c->ev->closing(c);
    if (flush && c->ops->closing) c->ops->closing(c, why);
    if (!flush || c->shutting) {
        if (!flush) srv_conn_hard_close(c);
        return;
    }
    c->shutting = 1;
    c->shutdown_req.data = c;
    if (uv_shutdown(&c->shutdown_req, &c->h.stream, on_shutdown) != 0) {
        srv_conn_hard_close(c);
        return;
    }
    /* A peer that never reads cannot hold the connection open. */
    if (c->ops->keep_timer) return;
    uv_timer_stop(&c->timer);
    uv_timer_start(&c->timer, on_linger, (uint64_t)c->lim->linger_ms, 0);
}

/* ------------------------------------------------------------------ */
/* Reading                                                             */

size_t srv_conn_read_want(size_t have, uint64_t total)
{
    size_t want = SRV_READ_CHUNK;
    if (total > have && total - have > want) want = (size_t)(total - have);
    return want;
}

uv_buf_t srv_conn_read_buf(uint8_t **buf, size_t len, size_t *cap, size_t want)
{
    if (*cap - len < want) {
        size_t nc = len + want;
        uint8_t *nb = realloc(*buf, nc);
        if (!nb) return uv_buf_init(NULL, 0);
        *buf = nb;
        *cap = nc;
    }
    return uv_buf_init((char *)*buf + len, (unsigned)(*cap - len));
}

int srv_conn_hold_for_replies(srv_conn *c)
{
    if (c->reply_queued <= c->lim->reply_backlog) return 0;
    c->paused = 1;
    srv_conn_stop_reading(c);
    return 1;
}

void srv_conn_stop_reading(srv_conn *c)
{
    if (c->reading) { uv_read_stop(&c->h.stream); c->reading = 0; }
}

static void on_alloc(uv_handle_t *h, size_t suggested, uv_buf_t *buf)
{
    (void)suggested;
    srv_conn *c = h->data;
    c->ops->alloc(c, buf);
}

static void on_read(uv_stream_t *s, ssize_t nread, const uv_buf_t *buf)
{
    (void)buf;
    srv_conn *c = s->data;
    if (nread < 0) {
        srv_conn_close(c, 0, nread == UV_EOF ? "peer closed" : uv_strerror((int)nread));
        return;
    }
    if (nread == 0) return;
    c->ops->received(c, (size_t)nread);
    c->metrics->bytes_received += (uint64_t)nread;
    c->last_activity = srv_now_ns();
    c->ops->input(c);
}

void srv_conn_start_reading(srv_conn *c)
{
    if (c->reading || c->closed || c->state == SRV_CONN_CLOSING) return;
    if (uv_read_start(&c->h.stream, on_alloc, on_read) == 0) c->reading = 1;
}

void srv_conn_resume(srv_conn *c)
{
    c->paused = 0;
    if (c->closed || c->state == SRV_CONN_CLOSING) return;
    c->ops->input(c);
    if (!c->paused && !c->busy) srv_conn_start_reading(c);
}

void srv_conn_process(srv_conn *c)
{
    size_t off = 0;
    while (!c->closed && c->state != SRV_CONN_CLOSING && !c->busy) {
        /* A client that is not reading its replies: no more of its
         * requests until it catches up. */
        if (srv_conn_hold_for_replies(c)) break;
        uint32_t limit = c->state == SRV_CONN_HANDSHAKE ? WIRE_HANDSHAKE_MAX_PAYLOAD : c->lim->max_payload;
        wire_msg m;
        size_t used;
        int rc = wire_parse(c->rbuf + off, c->rlen - off, limit, &m, &used);
        if (rc == 0) break;
        if (rc == WIRE_ELIMIT && used == 0) {
            srv_conn_send_error(c, m.id, WIRE_CODE_LIMIT, "payload of %u bytes is over the limit of %u",
                                m.length, limit);
            srv_conn_close(c, 1, "payload over the limit");
            break;
        }
        c->metrics->messages_received++;
        int took = c->ev->message(c, &m, rc < 0 ? rc : 0);
        if (took) {
            /* The handler keeps the whole read buffer (an upload's pixels
             * are in it); what follows the message moves to a fresh one. */
            size_t rest = c->rlen - off - used;
            size_t cap = rest > SRV_READ_CHUNK ? rest : SRV_READ_CHUNK;
            uint8_t *nb = malloc(cap);
            if (!nb) {
                c->ev->take_buffer(c, NULL);
                off += used;
                continue;
            }
            memcpy(nb, c->rbuf + off + used, rest);
            uint8_t *old = c->rbuf;
            c->rbuf = nb;
            c->rlen = rest;
            c->rcap = cap;
            off = 0;
            c->ev->take_buffer(c, old);
            continue;
        }
        off += used;
    }
    if (c->closed) return;
    if (off) {
        memmove(c->rbuf, c->rbuf + off, c->rlen - off);
        c->rlen -= off;
    }
    /* Requests wait while the owner holds input; so does reading. */
    if (c->busy) srv_conn_stop_reading(c);
}

/* ------------------------------------------------------------------ */
/* Timers                                                              */

static void on_conn_timer(uv_timer_t *t)
{
    srv_conn *c = t->data;
    if (c->ops->timeout && c->ops->timeout(c)) return;
    if (c->state == SRV_CONN_HANDSHAKE) {
        srv_conn_send_error(c, 0, WIRE_CODE_LIMIT, "no HELLO within %d ms", c->lim->handshake_timeout_ms);
        srv_conn_close(c, 1, "handshake timeout");
        return;
    }
    if (c->state != SRV_CONN_READY) return;
    uint64_t idle_ns = (uint64_t)c->lim->idle_timeout_ms * 1000000ull;
    uint64_t now = srv_now_ns();
    if (now - c->last_activity >= idle_ns && !c->busy) {
        srv_conn_close(c, 1, "idle timeout");
        return;
    }
    uint64_t left = idle_ns - (now - c->last_activity);
    uv_timer_start(&c->timer, on_conn_timer, left / 1000000ull + 1, 0);
}

void srv_conn_ready(srv_conn *c)
{
    c->state = SRV_CONN_READY;
    c->last_activity = srv_now_ns();
    uv_timer_stop(&c->timer);
    uv_timer_start(&c->timer, on_conn_timer, (uint64_t)c->lim->idle_timeout_ms, 0);
}

int srv_conn_init(srv_conn *c, uv_loop_t *loop, int pipe)
{
    int rc = pipe ? uv_pipe_init(loop, &c->h.pipe, 0) : uv_tcp_init(loop, &c->h.tcp);
    if (rc != 0) return rc;
    c->h.handle.data = c;
    uv_timer_init(loop, &c->timer);
    c->timer.data = c;
    return 0;
}

void srv_conn_arm(srv_conn *c, int ms)
{
    uv_timer_stop(&c->timer);
    uv_timer_start(&c->timer, on_conn_timer, (uint64_t)ms, 0);
}

void srv_conn_start(srv_conn *c)
{
    srv_conn_arm(c, c->lim->handshake_timeout_ms);
    srv_conn_start_reading(c);
}

/* ------------------------------------------------------------------ */
/* The plain transport: v1 bytes as they are                           */

static void tcp_alloc(srv_conn *c, uv_buf_t *buf)
{
    wire_header hd;
    uint64_t total = 0;
    if (wire_header_read(c->rbuf, c->rlen, &hd)) {
        uint32_t limit = c->state == SRV_CONN_HANDSHAKE ? WIRE_HANDSHAKE_MAX_PAYLOAD : c->lim->max_payload;
        if (hd.length <= limit) total = WIRE_HEADER_SIZE + (uint64_t)hd.length;
    }
    *buf = srv_conn_read_buf(&c->rbuf, c->rlen, &c->rcap, srv_conn_read_want(c->rlen, total));
}

static void tcp_received(srv_conn *c, size_t n) { c->rlen += n; }

static void tcp_refuse(srv_conn *c, int reason)
{
    if (reason == SRV_REFUSE_DESCRIPTORS)
        srv_conn_send_error(c, 0, WIRE_CODE_LIMIT, "server short of file descriptors; retry later");
    else
        srv_conn_send_error(c, 0, WIRE_CODE_LIMIT, "too many connections (limit %d)", c->lim->max_connections);
    c->state = SRV_CONN_CLOSING;
    srv_conn_close(c, 1, reason == SRV_REFUSE_DESCRIPTORS ? "descriptor reserve" : "connection limit");
}

const srv_transport srv_tcp_transport = {
    .alloc = tcp_alloc,
    .received = tcp_received,
    .input = srv_conn_process,
    .refuse = tcp_refuse,
    .label = "",
};
