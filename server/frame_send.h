/* frame_send.h — the send layer: a stream's frame written to its
 * connection (frame_send.c), above the streams layer it serves. The rigs
 * never call it by name: the server hands srv_frame_send to them as
 * srv_server.send_frame (streams.h srv_frame_sender). */
#ifndef BLUSH_SRV_FRAME_SEND_H
#define BLUSH_SRV_FRAME_SEND_H

#include "streams.h"

/* Queues one frame for a stream: the 42-byte head built now, the image
 * shared with every other stream sending it. Returns 0, or -1 when the
 * connection is closing or memory is short. The write's completion comes
 * back as srv_stream_write_done. An srv_frame_sender. */
int srv_frame_send(srv_conn *c, srv_stream *st, srv_frame *f);

#endif
