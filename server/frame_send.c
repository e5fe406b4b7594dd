/* A frame's write (streams layer): the 42-byte head built now, the image
 * shared with every other stream that sends it. The conn layer tells the
 * write's completion back here; only this layer knows it was a frame of a
 * stream, which it finds again by id (the stream may be gone by then). */
#include <stdlib.h>

#include "streams.h"

typedef struct frame_write {
    srv_write w; /* first: the conn layer hands it back */
    srv_frame *frame;
    uint32_t stream_id;
    uint8_t head[WIRE_FRAME_HEAD];
} frame_write;

static void frame_written(srv_write *base, int status)
{
    frame_write *fw = (frame_write *)base;
    srv_conn *c = base->conn;
    if (status == 0) c->srv->metrics.frames_sent++;
    srv_frame_release(fw->frame);
    if (!c->closed && c->state == SRV_CONN_READY) {
        for (int i = 0; i < c->nstreams; i++)
            if (c->streams[i]->id == fw->stream_id) { srv_stream_write_done(c->srv, c->streams[i]); break; }
    }
    free(fw);
}

int srv_conn_send_frame(srv_conn *c, srv_stream *st, srv_frame *f)
{
    if (c->closed || c->shutting) return -1;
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
    if (srv_conn_write(c, &fw->w, b, f->len ? 2 : 1, frame_written) != 0) {
        srv_frame_release(f);
        free(fw);
        return -1;
    }
    return 0;
}
