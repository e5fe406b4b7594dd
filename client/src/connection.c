/* One connection attempt: a TCP or pipe handle made for it, connected,
 * written to, and closed when it fails (then reconnect.c decides what
 * follows). Reading is frames.c's. */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "client_internal.h"

static void on_write(uv_write_t *req, int status);

/* Encodes m and queues it on the current connection. */
int bc_send_msg(blush_client *c, const wire_msg *m)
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
        bc_conn_fail(c, BLUSH_CLIENT_EIO, "write: %s", uv_strerror(rc));
        return BLUSH_CLIENT_ECLOSED;
    }
    return 0;
}

static void on_write(uv_write_t *req, int status)
{
    wreq *w = (wreq *)req;
    conn *cn = w->cn;
    free(w);
    if (status < 0 && !cn->dead) bc_conn_fail(cn->c, BLUSH_CLIENT_EIO, "write: %s", uv_strerror(status));
}

void bc_emit(blush_client *c, blush_client_event ev, const blush_client_error *e)
{
    if (c->cfg.on_event) c->cfg.on_event(c, ev, e, c->cfg.user);
}

void bc_conn_close(blush_client *c)
{
    conn *cn = c->cn;
    if (!cn) return;
    c->cn = NULL;
    cn->dead = 1;
    if (!uv_is_closing(&cn->h.handle)) uv_close(&cn->h.handle, bc_on_conn_closed);
}

/* The current connection failed: report, forget it, retry or stop. */
void bc_conn_fail(blush_client *c, int code, const char *fmt, ...)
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
    bc_conn_close(c);
    if (c->cfg.reconnect < 0) {
        bc_stop_for_good(c, &e);
        return;
    }
    bc_reset_after_disconnect(c, &e);
    if (c->stopping) return;
    bc_emit(c, BLUSH_CLIENT_EV_DISCONNECTED, &e);
    if (c->stopping || c->state == ST_STOPPED) return;
    bc_schedule_retry(c);
}

static void on_connect(uv_connect_t *req, int status)
{
    conn *cn = req->data;
    blush_client *c = cn->c;
    if (cn->dead) return;
    if (status < 0) {
        bc_conn_fail(c, BLUSH_CLIENT_ECONNECT, "connect to %s%s%d: %s", c->host, c->is_pipe ? "" : ":",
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
    int rc = uv_read_start(&cn->h.stream, bc_on_alloc, bc_on_read);
    if (rc < 0) {
        bc_conn_fail(c, BLUSH_CLIENT_EIO, "read start: %s", uv_strerror(rc));
        return;
    }
    if (c->paused) uv_read_stop(&cn->h.stream);
    bc_send_hello(c);
}

void bc_start_connect(blush_client *c)
{
    if (c->stopping || c->state == ST_STOPPED) return;
    conn *cn = calloc(1, sizeof *cn);
    if (!cn) {
        bc_schedule_retry(c);
        return;
    }
    cn->c = c;
    int rc = c->is_pipe ? uv_pipe_init(c->loop, &cn->h.pipe, 0) : uv_tcp_init(c->loop, &cn->h.tcp);
    if (rc < 0) {
        free(cn);
        bc_schedule_retry(c);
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
        if (rc < 0) bc_conn_fail(c, BLUSH_CLIENT_ECONNECT, "connect to %s:%d: %s", c->host, c->cfg.port,
                              uv_strerror(rc));
    }
}

void bc_on_conn_closed(uv_handle_t *h)
{
    conn *cn = h->data;
    blush_client *c = cn->c;
    free(cn);
    c->freed_handles_pending--;
    bc_maybe_free(c);
}
