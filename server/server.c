/* blushd's loop: listeners, connections (read, parse, write, close),
 * timers, signals, reload and shutdown. Everything here runs on the loop
 * thread; see srv.h for the threading rules.
 *
 * Connection states
 *
 *     accept --> HANDSHAKE --HELLO ok--> READY --BYE/error/EOF--> CLOSING
 *                   |  timeout, bad HELLO                           |
 *                   +-----------------------------> CLOSING --> (flush) --> closed
 */
#include <arpa/inet.h>
#include <errno.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include "srv.h"


/* ------------------------------------------------------------------ */
/* Writes                                                              */

/* W_RAW: bytes that go out as they are (HTTP, WebSocket control frames);
 * accounted like replies. */
enum { W_REPLY, W_FRAME, W_RAW };

typedef struct srv_write {
    uv_write_t req;
    srv_conn *conn;
    int kind;
    size_t bytes;
    uint8_t *buf;
    srv_frame *frame;
    uint32_t stream_id;
    uint64_t t_first;      /* frames: handed to uv_write (latency.h) */
    uint8_t head[WIRE_FRAME_HEAD];
    uint8_t ws_head[WS_HEAD_MAX]; /* a WebSocket connection's frame head */
} srv_write;

static void hard_close(srv_conn *c);

static void check_output_cap(srv_conn *c)
{
    size_t q = uv_stream_get_write_queue_size(&c->h.stream);
    if (q > c->srv->lim.output_cap && !c->closed) {
        srv_log("conn %llu: %zu bytes queued, over the output cap; disconnecting",
                (unsigned long long)c->id, q);
        hard_close(c);
    }
}

static void on_write(uv_write_t *req, int status)
{
    srv_write *w = (srv_write *)req;
    srv_conn *c = w->conn;
    srv_server *srv = c->srv;
    if (w->kind == W_REPLY || w->kind == W_RAW) {
        c->reply_queued -= w->bytes;
        free(w->buf);
        if (status == 0) srv->metrics.bytes_sent += w->bytes;
        if (c->paused && c->reply_queued <= srv->lim.reply_backlog / 2) srv_conn_resume(c);
    } else {
        if (status == 0) {
            srv->metrics.frames_sent++;
            srv->metrics.bytes_sent += w->bytes;
            c->last_activity = srv_now_ns();
            const srv_frame *f = w->frame;
            srv_frame_times tm = { f->t_state, f->t_queued, f->t_eval0, f->t_eval1, f->t_ready };
            srv_latency_frame(&srv->metrics.lat, &tm, w->t_first, c->last_activity);
        }
        srv_frame_release(w->frame);
        if (!c->closed && c->state == SRV_CONN_READY) {
            for (int i = 0; i < c->nstreams; i++)
                if (c->streams[i]->id == w->stream_id) { srv_stream_write_done(srv, c->streams[i]); break; }
        }
    }
    free(w);
}

static int queue_write(srv_conn *c, srv_write *w, uv_buf_t *bufs, int n)
{
    uv_buf_t all[4];
    if (c->ws && w->kind != W_RAW) {
        /* One v1 message, one binary WebSocket message: the head goes in
         * front, the message's own buffers (a shared image) stay as they are. */
        uint64_t total = 0;
        for (int i = 0; i < n; i++) total += bufs[i].len;
        size_t hl = ws_frame_head_write(w->ws_head, WS_OP_BINARY, 1, total, NULL);
        all[0] = uv_buf_init((char *)w->ws_head, (unsigned)hl);
        for (int i = 0; i < n && i < 3; i++) all[i + 1] = bufs[i];
        bufs = all;
        n++;
    }
    int rc = uv_write(&w->req, &c->h.stream, bufs, (unsigned)n, on_write);
    if (rc != 0) return rc;
    check_output_cap(c);
    return 0;
}

int srv_conn_send(srv_conn *c, const wire_msg *m)
{
    if (c->closed || c->shutting) return -1;
    srv_write *w = calloc(1, sizeof *w);
    if (!w) return -1;
    size_t n;
    int rc = wire_encode_alloc(m, &w->buf, &n);
    if (rc < 0) {
        srv_log("conn %llu: cannot encode %s: %s", (unsigned long long)c->id, wire_type_name(m->type), wire_strerror(rc));
        free(w);
        return -1;
    }
    w->conn = c;
    w->kind = W_REPLY;
    w->bytes = n;
    uv_buf_t b = uv_buf_init((char *)w->buf, (unsigned)n);
    c->reply_queued += n;
    if (queue_write(c, w, &b, 1) != 0) {
        c->reply_queued -= n;
        free(w->buf);
        free(w);
        hard_close(c);
        return -1;
    }
    return 0;
}

int srv_conn_write_raw(srv_conn *c, uint8_t *buf, size_t n)
{
    srv_write *w = c->closed || c->shutting ? NULL : calloc(1, sizeof *w);
    if (!w) { free(buf); return -1; }
    w->conn = c;
    w->kind = W_RAW;
    w->bytes = n;
    w->buf = buf;
    uv_buf_t b = uv_buf_init((char *)buf, (unsigned)n);
    c->reply_queued += n;
    if (queue_write(c, w, &b, 1) != 0) {
        c->reply_queued -= n;
        free(buf);
        free(w);
        hard_close(c);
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
    if (code > 0 && code < WIRE_ERROR_COUNT) c->srv->metrics.errors[code]++;
    wire_msg m = { .type = WIRE_ERROR, .id = id };
    m.u.error.code = (uint16_t)code;
    m.u.error.message = wire_cstr(msg);
    return srv_conn_send(c, &m);
}

/* A frame larger than the connection's low-water mark would go out in
 * pieces of the mark's size, one wake-up each (issue 16: 200 viewers of
 * 128 KiB frames spent most of the write stage there). The mark rises to
 * the frame's own size, bounded by --notsent-lowat-frame, so the kernel
 * still holds about one frame of stale bytes at most (PROTOCOL.md). */
static void fit_lowat(srv_conn *c, size_t bytes)
{
#ifdef TCP_NOTSENT_LOWAT
    int cap = c->srv->lim.notsent_lowat_frame;
    if (!c->lowat || (size_t)c->lowat >= bytes || c->lowat >= cap) return;
    int v = bytes < (size_t)cap ? (int)bytes : cap;
    uv_os_fd_t fd;
    if (uv_fileno(&c->h.handle, &fd) == 0 && setsockopt(fd, IPPROTO_TCP, TCP_NOTSENT_LOWAT, &v, sizeof v) == 0)
        c->lowat = v;
#else
    (void)c;
    (void)bytes;
#endif
}

int srv_conn_send_frame(srv_conn *c, srv_stream *st, srv_frame *f)
{
    if (c->closed || c->shutting) return -1;
    fit_lowat(c, WIRE_FRAME_HEAD + f->len);
    srv_write *w = calloc(1, sizeof *w);
    if (!w) return -1;
    /* The seq is the latest one the rig received when the frame still
     * shows its current state (PROTOCOL.md: later frames report the latest
     * seq), else the one it was made for. */
    uint32_t seq = f->seq;
    if (st->rig && st->rig->version == f->version) seq = srv_rig_state_seq(st->rig);
    wire_frame fr = { st->id, seq, f->t_state, f->t_ready, f->content, f->encoding,
                      f->width, f->height, NULL, f->len };
    if (wire_frame_head(&fr, w->head) < 0) { free(w); return -1; }
    w->conn = c;
    w->kind = W_FRAME;
    w->frame = f;
    w->stream_id = st->id;
    w->bytes = WIRE_FRAME_HEAD + f->len;
    f->refs++;
    uv_buf_t b[2] = { uv_buf_init((char *)w->head, WIRE_FRAME_HEAD), uv_buf_init((char *)f->data, (unsigned)f->len) };
    /* uv_write writes at once when its queue is empty: what is still
     * queued after it tells whether the kernel took any byte now. */
    size_t q0 = uv_stream_get_write_queue_size(&c->h.stream);
    w->t_first = srv_now_ns();
    int qrc = queue_write(c, w, b, f->len ? 2 : 1);
    if (qrc == 0 && uv_stream_get_write_queue_size(&c->h.stream) >= q0 + w->bytes) c->srv->metrics.lat.writes_blocked++;
    if (qrc != 0) {
        srv_frame_release(f);
        free(w);
        hard_close(c);
        return -1;
    }
    return 0;
}

/* ------------------------------------------------------------------ */
/* Closing                                                             */

static void maybe_finish_shutdown(srv_server *srv);

static void on_conn_closed(uv_handle_t *h)
{
    srv_conn *c = h->data;
    if (--c->closes_pending > 0) return;
    srv_server *srv = c->srv;
    if (c->prev) c->prev->next = c->next;
    else srv->conns = c->next;
    if (c->next) c->next->prev = c->prev;
    srv->nconns--;
    if (c->upload_job) srv_upload_job_free(c->upload_job);
    srv_ws_free(c->ws);
    free(c->rbuf);
    free(c->handles);
    free(c->streams);
    free(c);
    maybe_finish_shutdown(srv);
}

static void hard_close(srv_conn *c)
{
    if (c->closed) return;
    c->closed = 1;
    c->state = SRV_CONN_CLOSING;
    srv_stream_free_all(c);
    c->closes_pending = 2;
    uv_close(&c->h.handle, on_conn_closed);
    uv_close((uv_handle_t *)&c->timer, on_conn_closed);
}

/* Lingering close for --http connections: after our FIN, read and drop
 * until the peer's FIN (or the linger timer), so that closing a socket with
 * unread bytes (a browser's close frame, a request body) does not reset
 * the connection before the peer has read our last response. */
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
    if (nread < 0) hard_close(s->data);
}

static void on_shutdown(uv_shutdown_t *req, int status)
{
    srv_conn *c = req->data;
    if (status == 0 && c->ws && !c->closed && uv_read_start(&c->h.stream, on_drain_alloc, on_drain_read) == 0) {
        c->reading = 1;
        return;
    }
    hard_close(c);
}

static void on_linger(uv_timer_t *t) { hard_close(t->data); }

void srv_conn_close(srv_conn *c, int flush, const char *why)
{
    if (c->closed) return;
    if (c->state != SRV_CONN_CLOSING)
        srv_log("conn %llu%s%s: closing (%s)", (unsigned long long)c->id, c->name[0] ? " " : "", c->name, why);
    c->state = SRV_CONN_CLOSING;
    if (c->reading) { uv_read_stop(&c->h.stream); c->reading = 0; }
    /* Pending frames are dropped; queued replies still go out. */
    srv_stream_free_all(c);
    if (flush && c->ws) srv_ws_send_close(c, why);
    if (!flush || c->shutting) {
        if (!flush) hard_close(c);
        return;
    }
    c->shutting = 1;
    c->shutdown_req.data = c;
    if (uv_shutdown(&c->shutdown_req, &c->h.stream, on_shutdown) != 0) {
        hard_close(c);
        return;
    }
    /* A peer that never reads cannot hold the connection open. */
    uv_timer_stop(&c->timer);
    uv_timer_start(&c->timer, on_linger, (uint64_t)c->srv->lim.linger_ms, 0);
}

srv_conn *srv_conn_find(srv_server *srv, uint64_t id)
{
    for (srv_conn *c = srv->conns; c; c = c->next)
        if (c->id == id) return c;
    return NULL;
}

/* ------------------------------------------------------------------ */
/* Reading                                                             */


static void on_alloc(uv_handle_t *h, size_t suggested, uv_buf_t *buf)
{
    (void)suggested;
    srv_conn *c = h->data;
    if (c->ws) { srv_ws_alloc(c, buf); return; }
    size_t want = SRV_READ_CHUNK;
    wire_header hd;
    if (wire_header_read(c->rbuf, c->rlen, &hd)) {
        uint32_t limit = c->state == SRV_CONN_HANDSHAKE ? WIRE_HANDSHAKE_MAX_PAYLOAD : c->srv->lim.max_payload;
        /* Only a length already checked against the limit sizes a buffer. */
        if (hd.length <= limit) {
            size_t total = WIRE_HEADER_SIZE + (size_t)hd.length;
            if (total > c->rlen && total - c->rlen > want) want = total - c->rlen;
        }
    }
    if (c->rcap - c->rlen < want) {
        size_t nc = c->rlen + want;
        uint8_t *nb = realloc(c->rbuf, nc);
        if (!nb) { *buf = uv_buf_init(NULL, 0); return; }
        c->rbuf = nb;
        c->rcap = nc;
    }
    *buf = uv_buf_init((char *)c->rbuf + c->rlen, (unsigned)(c->rcap - c->rlen));
}

static void process(srv_conn *c);

static void on_read(uv_stream_t *s, ssize_t nread, const uv_buf_t *buf)
{
    (void)buf;
    srv_conn *c = s->data;
    if (nread < 0) {
        srv_conn_close(c, 0, nread == UV_EOF ? "peer closed" : uv_strerror((int)nread));
        return;
    }
    if (nread == 0) return;
    if (c->ws) c->ws->rawlen += (size_t)nread;
    else c->rlen += (size_t)nread;
    c->srv->metrics.bytes_received += (uint64_t)nread;
    c->last_activity = srv_now_ns();
    if (c->ws) srv_ws_input(c);
    else process(c);
}

static void start_reading(srv_conn *c)
{
    if (c->reading || c->closed || c->state == SRV_CONN_CLOSING) return;
    if (uv_read_start(&c->h.stream, on_alloc, on_read) == 0) c->reading = 1;
}

void srv_conn_resume(srv_conn *c)
{
    c->paused = 0;
    if (c->closed || c->state == SRV_CONN_CLOSING) return;
    if (c->ws) srv_ws_input(c);
    else process(c);
    if (!c->paused && !c->busy) start_reading(c);
}

void srv_conn_process(srv_conn *c) { process(c); }

static void process(srv_conn *c)
{
    srv_server *srv = c->srv;
    size_t off = 0;
    while (!c->closed && c->state != SRV_CONN_CLOSING && !c->busy) {
        if (c->reply_queued > srv->lim.reply_backlog) {
            /* The client is not reading its replies: stop reading its
             * requests until it catches up. */
            c->paused = 1;
            if (c->reading) { uv_read_stop(&c->h.stream); c->reading = 0; }
            break;
        }
        uint32_t limit = c->state == SRV_CONN_HANDSHAKE ? WIRE_HANDSHAKE_MAX_PAYLOAD : srv->lim.max_payload;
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
        srv->metrics.messages_received++;
        int took = srv_session_handle(c, &m, rc < 0 ? rc : 0);
        if (took && c->upload_job) {
            /* The upload keeps the whole read buffer (its pixels are in
             * it); what follows the message moves to a fresh one. */
            size_t rest = c->rlen - off - used;
            size_t cap = rest > SRV_READ_CHUNK ? rest : SRV_READ_CHUNK;
            uint8_t *nb = malloc(cap);
            if (!nb) {
                srv_conn_send_error(c, m.id, WIRE_CODE_INTERNAL, "out of memory");
                srv_upload_job_free(c->upload_job);
                c->upload_job = NULL;
                c->busy = 0;
                off += used;
                continue;
            }
            memcpy(nb, c->rbuf + off + used, rest);
            srv_upload_job *j = c->upload_job;
            c->upload_job = NULL;
            j->buf = c->rbuf;
            c->rbuf = nb;
            c->rlen = rest;
            c->rcap = cap;
            off = 0;
            srv_jobs_submit(&srv->jobs, &j->job);
            continue;
        }
        off += used;
    }
    if (c->closed) return;
    if (off) {
        memmove(c->rbuf, c->rbuf + off, c->rlen - off);
        c->rlen -= off;
    }
    /* Requests wait while an upload is stored; so does reading. */
    if (c->busy && c->reading) { uv_read_stop(&c->h.stream); c->reading = 0; }
}

/* ------------------------------------------------------------------ */
/* Timers                                                              */

static void on_conn_timer(uv_timer_t *t)
{
    srv_conn *c = t->data;
    srv_server *srv = c->srv;
    if (c->ws && !c->ws->upgraded) {
        /* Still HTTP: nothing to say in v1, and a half request gets no answer. */
        srv_conn_close(c, 0, "no complete HTTP request in time");
        return;
    }
    if (c->state == SRV_CONN_HANDSHAKE) {
        srv_conn_send_error(c, 0, WIRE_CODE_LIMIT, "no HELLO within %d ms", srv->lim.handshake_timeout_ms);
        srv_conn_close(c, 1, "handshake timeout");
        return;
    }
    if (c->state != SRV_CONN_READY) return;
    uint64_t idle_ns = (uint64_t)srv->lim.idle_timeout_ms * 1000000ull;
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
    uv_timer_start(&c->timer, on_conn_timer, (uint64_t)c->srv->lim.idle_timeout_ms, 0);
}

/* ------------------------------------------------------------------ */
/* Accepting                                                           */

static void set_socket_options(srv_server *srv, srv_conn *c)
{
    if (srv->is_pipe && !c->ws) return;
    uv_tcp_nodelay(&c->h.tcp, 1);
    uv_os_fd_t fd;
    if (uv_fileno(&c->h.handle, &fd) != 0) return;
    int v = srv->lim.notsent_lowat;
#ifdef TCP_NOTSENT_LOWAT
    if (setsockopt(fd, IPPROTO_TCP, TCP_NOTSENT_LOWAT, &v, sizeof v) == 0) { c->lowat = v; return; }
#endif
    /* Without TCP_NOTSENT_LOWAT a small send buffer bounds stale bytes. */
    v *= 4;
    setsockopt(fd, SOL_SOCKET, SO_SNDBUF, &v, sizeof v);
}

static void peer_name(srv_conn *c)
{
    snprintf(c->peer, sizeof c->peer, "local");
    if (c->srv->is_pipe && !c->ws) return;
    struct sockaddr_storage ss;
    int len = sizeof ss;
    if (uv_tcp_getpeername(&c->h.tcp, (struct sockaddr *)&ss, &len) != 0) return;
    char ip[48];
    if (ss.ss_family == AF_INET) {
        struct sockaddr_in *a = (struct sockaddr_in *)&ss;
        uv_ip4_name(a, ip, sizeof ip);
        snprintf(c->peer, sizeof c->peer, "%s:%d", ip, ntohs(a->sin_port));
    } else if (ss.ss_family == AF_INET6) {
        struct sockaddr_in6 *a = (struct sockaddr_in6 *)&ss;
        uv_ip6_name(a, ip, sizeof ip);
        snprintf(c->peer, sizeof c->peer, "[%s]:%d", ip, ntohs(a->sin6_port));
    }
}

void srv_on_connection(uv_stream_t *server, int status)
{
    srv_server *srv = server->data;
    if (status < 0) {
        /* libuv has already accepted and closed the connection it could not
         * keep (EMFILE); the descriptor reserve below makes this rare. */
        srv->fd_refused++;
        srv_log("accept: %s (%llu refused for descriptors so far)", uv_strerror(status),
                (unsigned long long)srv->fd_refused);
        return;
    }
    srv_conn *c = calloc(1, sizeof *c);
    if (!c) return;
    c->srv = srv;
    c->id = ++srv->next_conn_id;
    c->state = SRV_CONN_HANDSHAKE;
    c->next_handle = 1;
    c->next_stream = 1;
    int web = server == (uv_stream_t *)&srv->http_listener;
    if (web && !(c->ws = srv_ws_new())) { free(c); return; }
    int rc = srv->is_pipe && !web ? uv_pipe_init(srv->loop, &c->h.pipe, 0) : uv_tcp_init(srv->loop, &c->h.tcp);
    if (rc != 0) { srv_ws_free(c->ws); free(c); return; }
    c->h.handle.data = c;
    uv_timer_init(srv->loop, &c->timer);
    c->timer.data = c;
    c->next = srv->conns;
    if (srv->conns) srv->conns->prev = c;
    srv->conns = c;
    srv->nconns++;
    if (uv_accept(server, &c->h.stream) != 0) {
        hard_close(c);
        return;
    }
    srv->metrics.connections_total++;
    peer_name(c);
    set_socket_options(srv, c);
    if (srv->shutting_down) { hard_close(c); return; }
    uv_os_fd_t fd = -1;
    uv_fileno(&c->h.handle, &fd);
    /* Descriptors are allocated lowest first, so this one's number is how
     * many are open: past nofile - fd_reserve the peer is refused with
     * bytes it can read while the reserve still lets us log and answer. */
    if (srv->nofile > 0 && (long)fd >= srv->nofile - srv->lim.fd_reserve) {
        srv->fd_refused++;
        srv_log("conn %llu from %s: refused, fd %d is within the reserve of %d descriptors below the limit %ld",
                (unsigned long long)c->id, c->peer, (int)fd, srv->lim.fd_reserve, srv->nofile);
        if (c->ws) { srv_http_refuse(c, 503, "server short of file descriptors"); return; }
        srv_conn_send_error(c, 0, WIRE_CODE_LIMIT, "server short of file descriptors; retry later");
        c->state = SRV_CONN_CLOSING;
        srv_conn_close(c, 1, "descriptor reserve");
        return;
    }
    if (srv->nconns > srv->lim.max_connections) {
        srv_log("conn %llu from %s: refused, %d connections is the limit", (unsigned long long)c->id,
                c->peer, srv->lim.max_connections);
        if (c->ws) { srv_http_refuse(c, 503, "too many connections"); return; }
        srv_conn_send_error(c, 0, WIRE_CODE_LIMIT, "too many connections (limit %d)", srv->lim.max_connections);
        c->state = SRV_CONN_CLOSING;
        srv_conn_close(c, 1, "connection limit");
        return;
    }
    srv_log("conn %llu: accepted from %s%s", (unsigned long long)c->id, c->peer, c->ws ? " (http)" : "");
    uv_timer_start(&c->timer, on_conn_timer, (uint64_t)srv->lim.handshake_timeout_ms, 0);
    start_reading(c);
}

/* ------------------------------------------------------------------ */
/* Addresses                                                           */


static int start_listener(srv_server *srv, char *err, size_t errlen)
{
    const char *l = srv->cfg.listen ? srv->cfg.listen : "127.0.0.1:7421";
    int rc;
    if (!strncmp(l, "unix:", 5)) {
        srv->is_pipe = 1;
        const char *path = l + 5;
        if (!*path) { snprintf(err, errlen, "--listen %s: empty socket path", l); return SRV_EUSAGE; }
        uv_pipe_init(srv->loop, &srv->listener.pipe, 0);
        srv->listener.handle.data = srv;
        unlink(path); /* a stale socket from an earlier run */
        rc = uv_pipe_bind(&srv->listener.pipe, path);
    } else {
        struct sockaddr_storage ss;
        int loop = 0;
        if (srv_parse_hostport(l, &ss, &loop) < 0) {
            snprintf(err, errlen, "--listen %s: expected HOST:PORT (IPv4, [IPv6] or localhost) or unix:PATH", l);
            return SRV_EUSAGE;
        }
        if (!loop && !srv->have_tokens) {
            snprintf(err, errlen, "--listen %s: without --tokens the server listens on loopback only", l);
            return SRV_EUSAGE;
        }
        uv_tcp_init(srv->loop, &srv->listener.tcp);
        srv->listener.handle.data = srv;
        rc = uv_tcp_bind(&srv->listener.tcp, (struct sockaddr *)&ss, 0);
    }
    if (rc == 0) rc = uv_listen(&srv->listener.stream, SRV_LISTEN_BACKLOG, srv_on_connection);
    srv->listening = 1;
    if (rc != 0) {
        snprintf(err, errlen, "cannot listen on %s: %s", l, uv_strerror(rc));
        return SRV_EFAIL;
    }
    int port = srv->is_pipe ? 0 : srv_bound_port(&srv->listener.tcp);
    if (srv->cfg.port_file && srv_write_port_file(srv->cfg.port_file, port, err, errlen) < 0) return SRV_EFAIL;
    if (srv->is_pipe) srv_log("listening on %s", l);
    else srv_log("listening on port %d (%s)", port, l);
    return 0;
}



/* ------------------------------------------------------------------ */
/* Signals, reload, shutdown                                           */

static void noop_close(uv_handle_t *h) { (void)h; }

static void maybe_finish_shutdown(srv_server *srv)
{
    if (!srv->shutting_down || srv->nconns > 0 || srv->shutting_down == 2) return;
    srv->shutting_down = 2;
    if (srv->drain_on) { srv->drain_on = 0; uv_close((uv_handle_t *)&srv->drain_timer, noop_close); }
    /* Jobs still running finish (an upload stays durable); then nothing is
     * left on the loop and uv_run returns. */
    srv_jobs_stop(&srv->jobs);
    srv_deadlines_close(&srv->deadlines);
    uv_close((uv_handle_t *)&srv->jobs.async, noop_close);
    uv_close((uv_handle_t *)&srv->sig_hup, noop_close);
    uv_close((uv_handle_t *)&srv->sig_term, noop_close);
    uv_close((uv_handle_t *)&srv->sig_int, noop_close);
}

/* The drain is bounded: whatever has not flushed by now is closed hard. */
static void on_drain_timer(uv_timer_t *t)
{
    srv_server *srv = t->data;
    srv_log("shutdown: %d connections still open after %d ms; closing them", srv->nconns,
            srv->lim.shutdown_drain_ms);
    for (srv_conn *c = srv->conns, *n; c; c = n) {
        n = c->next;
        hard_close(c);
    }
}

static void begin_shutdown(srv_server *srv, const char *why)
{
    if (srv->shutting_down) return;
    srv->shutting_down = 1;
    srv_log("shutting down (%s)", why);
    if (srv->listening) { uv_close(&srv->listener.handle, noop_close); srv->listening = 0; }
    srv_metrics_close(srv);
    srv_http_close(srv);
    srv_livelink_close(srv);
    if (uv_timer_init(srv->loop, &srv->drain_timer) == 0) {
        srv->drain_on = 1;
        srv->drain_timer.data = srv;
        uv_timer_start(&srv->drain_timer, on_drain_timer, (uint64_t)srv->lim.shutdown_drain_ms, 0);
    }
    for (srv_conn *c = srv->conns, *n; c; c = n) {
        n = c->next;
        if (c->ws) c->ws->close_code = WS_CLOSE_GOING_AWAY;
        srv_conn_close(c, 1, "server shutting down");
    }
    maybe_finish_shutdown(srv);
}

/* SIGHUP: the subjects folder (and the tokens file) read again on a job
 * thread; the loop swaps the results in. */
typedef struct reload_job {
    srv_job job;                /* ctx: the srv_server */
    char dir[4096];
    char tokens_path[4096];     /* "" without --tokens */
    int stale_s;
    int rc, tokens_rc;
    char err[RIG_ERRMSG_MAX + 64];
    rig_subject **loaded;
    int nloaded;
    srv_tokens tokens;
} reload_job;

static void reload_free(reload_job *j)
{
    if (j->loaded) {
        for (int i = 0; i < j->nloaded; i++) rig_subject_free(j->loaded[i]);
        free(j->loaded);
    }
    srv_tokens_free(&j->tokens);
    free(j);
}

static void reload_work(srv_job *job, srv_worker *w)
{
    (void)w;
    reload_job *j = (reload_job *)job;
    j->rc = srv_load_subjects(j->dir, j->stale_s, &j->loaded, &j->nloaded, j->err, sizeof j->err);
    if (j->tokens_path[0]) j->tokens_rc = srv_tokens_load(j->tokens_path, &j->tokens, j->err, sizeof j->err);
}

static void reload_done(srv_job *base)
{
    reload_job *job = (reload_job *)base;
    srv_server *srv = job->job.ctx;
    srv->reloading = 0;
    if (job->rc < 0 || atomic_load(&base->cancel)) {
        srv_log("reload failed: %s; keeping %d subjects", job->err, srv->nsubjects);
    } else {
        srv_subjects_replace(srv, job->loaded, job->nloaded);
        free(job->loaded);
        job->loaded = NULL;
        job->nloaded = 0;
        srv_log("reloaded %d subjects", srv->nsubjects);
        if (job->tokens_path[0]) {
            if (job->tokens_rc == 0) {
                srv_tokens_free(&srv->tokens);
                srv->tokens = job->tokens;
                memset(&job->tokens, 0, sizeof job->tokens);
                srv_log("reloaded %d tokens", srv->tokens.n);
            } else {
                srv_log("tokens not reloaded: %s", job->err);
            }
        }
    }
    reload_free(job);
}

static void reload_cancelled(srv_job *base, const char *why)
{
    reload_job *job = (reload_job *)base;
    job->rc = -1;
    snprintf(job->err, sizeof job->err, "%s", why);
    reload_done(base);
}

static void on_signal(uv_signal_t *s, int signum)
{
    srv_server *srv = s->data;
    if (signum == SIGHUP) {
        if (srv->reloading || srv->shutting_down) return;
        reload_job *j = calloc(1, sizeof *j);
        if (!j) return;
        srv_job_init(&j->job, SRV_LANE_CPU, reload_work, reload_done, reload_cancelled, srv);
        snprintf(j->dir, sizeof j->dir, "%s", srv->cfg.subjects_dir);
        j->stale_s = srv->lim.stale_upload_s;
        if (srv->cfg.tokens_path) snprintf(j->tokens_path, sizeof j->tokens_path, "%s", srv->cfg.tokens_path);
        srv->reloading = 1;
        srv_log("SIGHUP: reloading subjects");
        srv_jobs_submit(&srv->jobs, &j->job);
        return;
    }
    begin_shutdown(srv, signum == SIGTERM ? "SIGTERM" : "SIGINT");
}

/* ------------------------------------------------------------------ */
/* Entry point                                                         */

/* Without --tokens only loopback is allowed, for --http as for --listen
 * (the listeners themselves check again; this only moves the refusal
 * first). A bad address is left to the listener's own message. */
static int check_addresses(const srv_server *srv, char *err, size_t errlen)
{
    if (srv->have_tokens) return 0;
    const char *l = srv->cfg.listen ? srv->cfg.listen : "127.0.0.1:7421";
    struct sockaddr_storage ss;
    int loop = 1;
    if (strncmp(l, "unix:", 5) && srv_parse_hostport(l, &ss, &loop) == 0 && !loop) {
        snprintf(err, errlen, "--listen %s: without --tokens the server listens on loopback only", l);
        return SRV_EUSAGE;
    }
    loop = 1;
    if (srv->cfg.http && srv_parse_hostport(srv->cfg.http, &ss, &loop) == 0 && !loop) {
        snprintf(err, errlen, "--http %s: without --tokens the server listens on loopback only", srv->cfg.http);
        return SRV_EUSAGE;
    }
    return 0;
}

int srv_run(const srv_config *cfg, char *err, size_t errlen)
{
    srv_server *srv = calloc(1, sizeof *srv);
    if (!srv) { snprintf(err, errlen, "out of memory"); return SRV_EFAIL; }
    int rc = SRV_EFAIL;
    srv->cfg = *cfg;
    srv->lim = cfg->limits;
    snprintf(srv->name, sizeof srv->name, "%s", cfg->name ? cfg->name : "blushd");
    if (!wire_name_valid(wire_cstr(srv->name))) {
        snprintf(err, errlen, "--name %s: expected [A-Za-z0-9_.-]{1,63}", srv->name);
        free(srv);
        return SRV_EUSAGE;
    }
    uv_loop_t loop;
    if (uv_loop_init(&loop) != 0) { snprintf(err, errlen, "uv_loop_init failed"); free(srv); return SRV_EFAIL; }
    srv->loop = &loop;
    /* The renderer is always built; a host without GL finds out on the
     * first rendered frame (the GL lane then refuses content 3). */
    srv->has_renderer = 1;
    struct rlimit rl;
    srv->nofile = getrlimit(RLIMIT_NOFILE, &rl) == 0 && rl.rlim_cur != RLIM_INFINITY ? (long)rl.rlim_cur : 0;

    if (cfg->tokens_path) {
        if (srv_tokens_load(cfg->tokens_path, &srv->tokens, err, errlen) < 0) goto fail_tokens;
        srv->have_tokens = 1;
    }
    /* Every address is checked before any listener starts: a refusal must
     * come before the log says "listening" on another one. */
    if (check_addresses(srv, err, errlen) < 0) {
        rc = SRV_EUSAGE;
        goto fail_subjects;
    }
    rig_subject **loaded;
    int n;
    if (srv_load_subjects(cfg->subjects_dir, srv->lim.stale_upload_s, &loaded, &n, err, errlen) < 0) goto fail_subjects;
    srv_subjects_replace(srv, loaded, n);
    free(loaded);
    srv_log("%d subjects from %s", srv->nsubjects, cfg->subjects_dir);

    /* 1.1: the curve -> emotion table, read before anything can send curves. */
    srv->emotions = calloc(1, sizeof *srv->emotions);
    if (!srv->emotions) { snprintf(err, errlen, "out of memory"); goto fail_emotions; }
    if (cfg->emotion_map) {
        if (srv_emotion_map_load(cfg->emotion_map, srv->emotions, err, errlen) < 0) { rc = SRV_EUSAGE; goto fail_emotions; }
    } else {
        srv_emotion_map_default(srv->emotions);
    }
    if (cfg->emotion_tau_ms > 0) srv->emotions->tau_s = cfg->emotion_tau_ms * 1e-3;

    if (srv_jobs_start(&srv->jobs, &loop, srv->lim.eval_threads, srv->lim.pool_threads, err, errlen) < 0) goto fail_jobs;
    rc = start_listener(srv, err, errlen);
    if (rc < 0) goto fail_listen;
    if (cfg->metrics && (rc = srv_metrics_start(srv, cfg->metrics, err, errlen)) < 0) goto fail_listen;
    if (cfg->http && (rc = srv_http_start(srv, err, errlen)) < 0) goto fail_listen;
    if ((rc = srv_livelink_start(srv, err, errlen)) < 0) goto fail_listen;

    uv_signal_init(&loop, &srv->sig_hup);
    uv_signal_init(&loop, &srv->sig_term);
    uv_signal_init(&loop, &srv->sig_int);
    srv->sig_hup.data = srv->sig_term.data = srv->sig_int.data = srv;
    uv_signal_start(&srv->sig_hup, on_signal, SIGHUP);
    uv_signal_start(&srv->sig_term, on_signal, SIGTERM);
    uv_signal_start(&srv->sig_int, on_signal, SIGINT);

    uv_run(&loop, UV_RUN_DEFAULT);
    rc = 0;
    srv_log("stopped");
    goto done;

fail_listen:
    if (srv->listening) uv_close(&srv->listener.handle, noop_close);
    srv_metrics_close(srv);
    srv_http_close(srv);
    srv_livelink_close(srv);
    srv_jobs_stop(&srv->jobs);
    uv_close((uv_handle_t *)&srv->jobs.async, noop_close);
    uv_run(&loop, UV_RUN_DEFAULT);
    goto done;
fail_jobs:
    if (srv_jobs_started(&srv->jobs)) srv_jobs_stop(&srv->jobs);
    uv_run(&loop, UV_RUN_DEFAULT);
done:
fail_emotions:
    free(srv->emotions);
    srv_subjects_replace(srv, NULL, 0);
fail_subjects:
    srv_tokens_free(&srv->tokens);
fail_tokens:
    free(srv->subjects);
    free(srv->inflight);
    srv_web_free(srv);
    uv_loop_close(&loop);
    free(srv);
    return rc;
}
