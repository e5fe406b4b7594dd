/* Reading: the read buffer, messages reassembled from what the socket
 * gives, FRAME images dropped in the kernel under discard_payload, and
 * the dispatch of every whole message. */
#include <errno.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>

#include "client_internal.h"

/* discard_payload on TCP: drops the skipped frame's image bytes that the
 * kernel holds, without copying them (tcp(7): MSG_TRUNC discards). Runs in
 * the alloc callback, i.e. just before libuv's own read of the readable
 * socket, so libuv then reads what follows the image. EAGAIN leaves skip
 * for the next readable event; EOF is left for libuv's read to report; any
 * other error is kept for bc_on_read (an error is reported once by the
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
        if (hd.length > c->cfg.max_message) need = c->rlen + 1; /* bc_on_read refuses it */
        else if (hd.type == WIRE_FRAME && hd.length >= WIRE_FRAME_FIXED) need = WIRE_FRAME_HEAD;
        else need = WIRE_HEADER_SIZE + (size_t)hd.length;
    }
    return need > c->rlen ? need - c->rlen : WIRE_FRAME_HEAD;
}

void bc_on_alloc(uv_handle_t *h, size_t suggested, uv_buf_t *buf)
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

void bc_on_read(uv_stream_t *st, ssize_t nread, const uv_buf_t *buf)
{
    (void)buf;
    conn *cn = st->data;
    blush_client *c = cn->c;
    if (cn->dead) return;
    if (c->skip_err) {
        int e = c->skip_err;
        c->skip_err = 0;
        bc_conn_fail(c, BLUSH_CLIENT_EIO, "read (dropping a frame's image): %s", strerror(e));
        return;
    }
    /* The alloc callback may have dropped the last of a skipped image:
     * that frame comes before anything this read brought. */
    if (deliver_pending(c, cn) < 0) return;
    if (nread < 0) {
        if (nread == UV_EOF && bc_http_answer(c, 1)) return;
        if (nread == UV_EOF) bc_conn_fail(c, BLUSH_CLIENT_ECLOSED, "server closed the connection");
        else bc_conn_fail(c, BLUSH_CLIENT_EIO, "read: %s", uv_strerror((int)nread));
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
    if (bc_http_answer(c, 0)) return;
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
                bc_conn_fail(c, BLUSH_CLIENT_EPROTOCOL, "server sent a malformed FRAME message: %s", wire_strerror(rc));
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
                bc_conn_fail(c, BLUSH_CLIENT_EPROTOCOL, "server sent a %s message of %u bytes, over the %u allowed",
                          wire_type_name(m.type), (unsigned)m.length, (unsigned)c->cfg.max_message);
                return;
            }
            if (rc == WIRE_ETYPE) {
                /* New message types are a compatible extension: skip. */
                off += used;
                continue;
            }
            bc_conn_fail(c, BLUSH_CLIENT_EPROTOCOL, "server sent a malformed %s message: %s",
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

static void handle_msg(blush_client *c, const wire_msg *m)
{
    if (c->state == ST_HANDSHAKE) {
        bc_handshake_msg(c, m);
        return;
    }
    switch (m->type) {
    case WIRE_FRAME:
        bc_on_frame_msg(c, m);
        break;
    case WIRE_STATE:
        bc_on_state_msg(c, m);
        break;
    case WIRE_OPENED:
    case WIRE_SUBSCRIBED:
    case WIRE_SUBJECTS:
    case WIRE_PONG:
    case WIRE_OK:
    case WIRE_ERROR:
        bc_on_reply(c, m);
        break;
    default:
        /* Client-to-server types or a second WELCOME: not for us. */
        bc_conn_fail(c, BLUSH_CLIENT_EPROTOCOL, "unexpected %s from the server", wire_type_name(m->type));
        break;
    }
}
