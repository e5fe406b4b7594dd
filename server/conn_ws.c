/* The WebSocket transport (conn_ws.h): frames in, one v1 message per
 * binary message up to srv_conn_process, pings answered, close frames both
 * ways. The HTTP upgrade that leads here is the web layer's (http.c). */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "conn_ws.h"

int srv_ws_attach(srv_conn *c)
{
    srv_ws *ws = calloc(1, sizeof *ws);
    if (!ws) return -1;
    ws_reader_init(&ws->rd);
    c->ws = ws;
    return 0;
}

void srv_ws_free(srv_conn *c)
{
    srv_ws *ws = c->ws;
    c->ws = NULL;
    if (!ws) return;
    free(ws->raw);
    free(ws);
}

/* ------------------------------------------------------------------ */
/* Frames                                                              */

/* Reads up to the end of the frame being received when its head is there
 * and within the limit (srv_conn_read_want's rule). */
static void ws_alloc(srv_conn *c, uv_buf_t *buf)
{
    srv_ws *ws = c->ws;
    ws_frame f;
    uint64_t limit = WIRE_HEADER_SIZE + (uint64_t)(c->state == SRV_CONN_HANDSHAKE ? WIRE_HANDSHAKE_MAX_PAYLOAD
                                                                                   : c->lim->max_payload);
    uint64_t total = 0;
    if (ws_frame_head_parse(ws->raw, ws->rawlen, &f) == 1 && f.length <= limit) total = f.head_len + f.length;
    *buf = srv_conn_read_buf(&ws->raw, ws->rawlen, &ws->rawcap, srv_conn_read_want(ws->rawlen, total));
}

static int raw_frame(srv_conn *c, int opcode, const uint8_t *payload, size_t n)
{
    uint8_t *out = malloc(WS_HEAD_MAX + n);
    if (!out) return -1;
    size_t h = ws_frame_head_write(out, opcode, 1, n, NULL);
    if (n) memcpy(out + h, payload, n);
    return srv_conn_write_raw(c, out, h + n);
}

static void ws_send_close(srv_conn *c, const char *why)
{
    srv_ws *ws = c->ws;
    if (!ws || ws->close_sent || c->closed || c->shutting) return;
    ws->close_sent = 1;
    uint8_t pl[WS_CONTROL_MAX];
    size_t n = ws_close_payload(pl, ws->close_code ? ws->close_code : WS_CLOSE_NORMAL,
                                ws->close_reason[0] ? ws->close_reason : why);
    raw_frame(c, WS_OP_CLOSE, pl, n);
}

static void ws_close(srv_conn *c, int code, const char *why)
{
    c->ws->close_code = code;
    snprintf(c->ws->close_reason, sizeof c->ws->close_reason, "%s", why);
    srv_conn_close(c, 1, why);
}

/* The id of the v1 message being assembled, when its header is there. */
static uint32_t partial_id(srv_conn *c)
{
    wire_header h;
    return wire_header_read(c->rbuf, c->rlen, &h) ? h.id : 0;
}

static int append(srv_conn *c, const uint8_t *p, size_t n)
{
    if (c->rcap - c->rlen < n) {
        size_t nc = c->rcap ? c->rcap : 4096;
        while (nc - c->rlen < n) nc *= 2;
        uint8_t *nb = realloc(c->rbuf, nc);
        if (!nb) return -1;
        c->rbuf = nb;
        c->rcap = nc;
    }
    memcpy(c->rbuf + c->rlen, p, n);
    c->rlen += n;
    return 0;
}

/* A complete WebSocket message sits in rbuf: it must be exactly one v1
 * message. A declared length over the limit is left to the v1 code (LIMIT,
 * as over TCP); any other mismatch is MALFORMED. Returns 0 when rbuf may go
 * to srv_conn_process. */
static int check_one_message(srv_conn *c, uint32_t limit)
{
    wire_header h;
    if (!wire_header_read(c->rbuf, c->rlen, &h)) {
        srv_conn_send_error(c, 0, WIRE_CODE_MALFORMED, "a WebSocket message of %zu bytes is shorter than a v1 header",
                            c->rlen);
        ws_close(c, WS_CLOSE_PROTOCOL, "not a v1 message");
        return -1;
    }
    if (h.length > limit) return 0;
    if ((size_t)h.length + WIRE_HEADER_SIZE != c->rlen) {
        srv_conn_send_error(c, h.id, WIRE_CODE_MALFORMED,
                            "a WebSocket message must hold exactly one v1 message: %zu bytes, the header says %zu",
                            c->rlen, (size_t)h.length + WIRE_HEADER_SIZE);
        ws_close(c, WS_CLOSE_PROTOCOL, "one v1 message per WebSocket message");
        return -1;
    }
    return 0;
}

static void ws_frames(srv_conn *c)
{
    srv_ws *ws = c->ws;
    size_t off = 0;
    while (!c->closed && c->state != SRV_CONN_CLOSING) {
        if (c->rlen && !ws->in_message) {
            /* One whole v1 message: the session handles it now, so the
             * next frame is judged with the state it leaves (the limit
             * before and after WELCOME). */
            srv_conn_process(c);
            if (c->rlen) break; /* waiting: reply backlog or an upload */
            continue;
        }
        /* Pings answered but pongs not read: held, as for v1. */
        if (c->busy || c->paused || srv_conn_hold_for_replies(c)) break;
        uint32_t limit = c->state == SRV_CONN_HANDSHAKE ? WIRE_HANDSHAKE_MAX_PAYLOAD : c->lim->max_payload;
        ws_event ev;
        size_t used;
        int rc = ws_read(&ws->rd, ws->raw + off, ws->rawlen - off, WIRE_HEADER_SIZE + (uint64_t)limit, &ev, &used);
        if (rc == 0) break;
        if (rc < 0) {
            if (rc == WS_ELIMIT) {
                srv_conn_send_error(c, partial_id(c), WIRE_CODE_LIMIT,
                                    "a WebSocket message over %u bytes is over the limit (a v1 payload of %u)",
                                    limit + WIRE_HEADER_SIZE, limit);
                ws_close(c, WS_CLOSE_TOO_BIG, "message too big");
            } else if (rc == WS_EUNSUPPORTED) {
                ws_close(c, ev.close_code, "v1 messages travel in binary frames");
            } else {
                char why[96];
                snprintf(why, sizeof why, "%s", ws_strerror(rc));
                ws_close(c, ev.close_code, why);
            }
            break;
        }
        off += used;
        if (ev.kind == WS_EV_DATA) {
            if (append(c, ev.payload, ev.len) < 0) {
                srv_conn_send_error(c, partial_id(c), WIRE_CODE_INTERNAL, "out of memory");
                ws_close(c, WS_CLOSE_INTERNAL, "out of memory");
                break;
            }
            ws->in_message = !ev.last;
            if (ev.last && check_one_message(c, limit) < 0) break;
        } else if (ev.kind == WS_EV_PING) {
            raw_frame(c, WS_OP_PONG, ev.payload, ev.len);
        } else if (ev.kind == WS_EV_CLOSE) {
            /* Echo the peer's code (section 5.5.1), then close. */
            ws->close_code = ev.close_code == WS_CLOSE_NO_STATUS ? WS_CLOSE_NORMAL : ev.close_code;
            ws->close_reason[0] = 0;
            srv_conn_close(c, 1, "WebSocket closed by the peer");
            break;
        }
        /* Pongs need nothing: this server sends no pings. */
    }
    if (c->closed) return;
    if (off) {
        memmove(ws->raw, ws->raw + off, ws->rawlen - off);
        ws->rawlen -= off;
    }
    /* A large message's buffer is not kept for the connection's life. */
    if (ws->rawlen == 0 && ws->rawcap > 4 * SRV_READ_CHUNK) {
        free(ws->raw);
        ws->raw = NULL;
        ws->rawcap = 0;
    }
    if (c->busy || c->paused) srv_conn_stop_reading(c);
}

static void ws_input(srv_conn *c)
{
    if (c->state == SRV_CONN_CLOSING) {
        c->ws->rawlen = 0; /* after the close, input is dropped */
        return;
    }
    ws_frames(c);
}

void srv_ws_received(srv_conn *c, size_t n) { c->ws->rawlen += n; }

size_t srv_ws_message_head(srv_conn *c, uint8_t *head, uint64_t len)
{
    (void)c;
    _Static_assert(WS_HEAD_MAX <= SRV_TRANSPORT_HEAD_MAX, "a WebSocket frame head fits the transport's head");
    return ws_frame_head_write(head, WS_OP_BINARY, 1, len, NULL);
}

static void ws_going_away(srv_conn *c) { c->ws->close_code = WS_CLOSE_GOING_AWAY; }

void srv_ws_upgrade(srv_conn *c, size_t head_len)
{
    srv_ws *ws = c->ws;
    ws->upgraded = 1;
    c->ops = &srv_ws_transport;
    /* Bytes behind the head are already frames. */
    memmove(ws->raw, ws->raw + head_len, ws->rawlen - head_len);
    ws->rawlen -= head_len;
}

/* No refuse: a connection is refused at accept, before any upgrade (its
 * transport then is the web layer's). No timeout: the handshake timer of
 * an upgraded connection is the v1 rule's. */
const srv_transport srv_ws_transport = {
    .alloc = ws_alloc,
    .received = srv_ws_received,
    .input = ws_input,
    .message_head = srv_ws_message_head,
    .closing = ws_send_close,
    .going_away = ws_going_away,
    .free = srv_ws_free,
    .linger = 1,
    .label = " (http)",
};

