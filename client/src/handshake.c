/* The handshake: HELLO on connect, then WELCOME (READY) or a refusal
 * within handshake_ms; an HTTP answer where WELCOME was due is a web
 * port, named as such. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "client_internal.h"

static void on_handshake_timeout(uv_timer_t *t)
{
    blush_client *c = t->data;
    bc_conn_fail(c, BLUSH_CLIENT_ETIMEOUT, "no WELCOME within %d ms", c->cfg.handshake_ms);
}

/* An HTTP answer where WELCOME was due: the address is a web port.
 * blushd's --http answers a HELLO at once with a 400 whose text names the
 * protocol port; other HTTP servers say something else or nothing. Waits
 * for that short answer to end (EOF, or its text arrived). Returns 0 (not
 * HTTP), 1 (wait for more) or 2 (reported; the client is stopped: another
 * try would reach the same port). */
int bc_http_answer(blush_client *c, int eof)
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
    bc_stop_for_good(c, &e);
    return 2;
}

/* HELLO, and WELCOME is due within handshake_ms. */
int bc_send_hello(blush_client *c)
{
    wire_msg m = { .type = WIRE_HELLO, .id = ++c->next_id };
    memcpy(m.u.hello.magic, WIRE_MAGIC, 4);
    m.u.hello.major = WIRE_MAJOR;
    m.u.hello.minor = WIRE_MINOR;
    m.u.hello.token = wire_cstr(c->token);
    m.u.hello.client_name = wire_cstr(c->name);
    int rc = bc_send_msg(c, &m);
    if (rc < 0) return rc;
    uv_timer_stop(&c->timer);
    uv_timer_start(&c->timer, on_handshake_timeout, (uint64_t)c->cfg.handshake_ms, 0);
    return 0;
}

/* A message while the handshake is under way: WELCOME, a refusal of the
 * HELLO, or a protocol violation. */
void bc_handshake_msg(blush_client *c, const wire_msg *m)
{
    if (m->type == WIRE_WELCOME) {
        const wire_welcome *w = &m->u.welcome;
        if (w->major != WIRE_MAJOR) {
            blush_client_error e;
            blush_client_error_set(&e, BLUSH_CLIENT_EPROTOCOL, "server speaks protocol %u, not %d",
                                   w->major, WIRE_MAJOR);
            bc_stop_for_good(c, &e);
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
        bc_on_ready(c);
        return;
    }
    if (m->type == WIRE_ERROR) {
        blush_client_error e;
        bc_fill_remote(&e, m, "HELLO");
        if (m->u.error.code < WIRE_ERROR_COUNT) c->stats.errors_by_code[m->u.error.code]++;
        if (m->u.error.code == WIRE_CODE_AUTH && c->token_defaulted)
            /* Nobody chose a token, so "unknown token" would mislead:
             * the server has a tokens file and wants one. */
            blush_client_error_set(&e, BLUSH_CLIENT_EREMOTE, "this server needs a token (%s)", c->token_hint);
        e.remote = m->u.error.code;
        if (m->u.error.code == WIRE_CODE_AUTH || m->u.error.code == WIRE_CODE_VERSION) {
            /* Retrying cannot fix a bad token or version. */
            bc_stop_for_good(c, &e);
        } else {
            bc_conn_fail(c, BLUSH_CLIENT_EREMOTE, "%s", e.msg);
        }
        return;
    }
    bc_conn_fail(c, BLUSH_CLIENT_EPROTOCOL, "server sent %s before WELCOME", wire_type_name(m->type));
}
