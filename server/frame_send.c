/* A frame's write (send layer, above streams): the 42-byte head built now,
 * the image shared with every other stream that sends it. The conn layer
 * tells the write's completion back here; only this layer knows it was a
 * frame of a stream, which it finds again by id (the stream may be gone by
 * then) and tells the streams layer below. The rigs reach this file only
 * through the srv_server.send_frame pointer the server sets. */
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <stdlib.h>
#include <sys/socket.h>

#include "frame_send.h"

typedef struct frame_write {
    srv_write w; /* first: the conn layer hands it back */
    srv_frame *frame;
    uint32_t stream_id;
    uint64_t t_first;  /* handed to the conn layer's write (latency.h) */
    uint8_t head[WIRE_FRAME_HEAD];
} frame_write;

static void frame_written(srv_write *base, int status)
{
    frame_write *fw = (frame_write *)base;
    srv_conn *c = base->conn;
    if (status == 0) {
        const srv_frame *f = fw->frame;
        srv_frame_times tm = { f->t_state, f->t_queued, f->t_eval0, f->t_eval1, f->t_ready };
        c->srv->metrics.frames_sent++;
        srv_latency_frame(&c->srv->metrics.lat, &tm, fw->t_first, srv_now_ns());
    }
    srv_frame_release(fw->frame);
    if (!c->closed && c->state == SRV_CONN_READY) {
        for (int i = 0; i < c->nstreams; i++)
            if (c->streams[i]->id == fw->stream_id) { srv_stream_write_done(c->srv, c->streams[i]); break; }
    }
    free(fw);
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

int srv_frame_send(srv_conn *c, srv_stream *st, srv_frame *f)
{
    if (c->closed || c->shutting) return -1;
    fit_lowat(c, WIRE_FRAME_HEAD + f->len);
    frame_write *fw = calloc(1, sizeof *fw);
    if (!fw) return -1;
    /* The seq is the latest one the rig received when the frame still
     * shows its current state (PROTOCOL.md: later frames report the latest
     * seq), else the one it was made for. */
    uint32_t seq = f->seq;
    if (st->rig && st->rig->version == f->version) seq = srv_rig_state_seq(st->rig);
    wire_frame fr = { st->id, seq, f->t_state, f->t_ready, f->content, f->encoding,
                      f->width, f->height, NULL, f->len };
    if (wire_frame_head(&fr, fw->head) < 0) { free(fw); return -1; }
    fw->frame = f;
    fw->stream_id = st->id;
    f->refs++;
    uv_buf_t b[2] = { uv_buf_init((char *)fw->head, WIRE_FRAME_HEAD), uv_buf_init((char *)f->data, (unsigned)f->len) };
    /* The write is tried at once when nothing else is queued: what is
     * still queued after it tells whether the kernel took any byte now. */
    size_t q0 = uv_stream_get_write_queue_size(&c->h.stream);
    fw->t_first = srv_now_ns();
    if (srv_conn_write(c, &fw->w, b, f->len ? 2 : 1, frame_written) != 0) {
        srv_frame_release(f);
        free(fw);
        return -1;
    }
    if (uv_stream_get_write_queue_size(&c->h.stream) >= q0 + WIRE_FRAME_HEAD + f->len) c->srv->metrics.lat.writes_blocked++;
    return 0;
}
