/* conn.h — the conn layer: one client connection's bytes. Reading and
 * v1 framing, writes with completion callbacks, backpressure, timeouts and
 * closing, for every transport behind one small ops table (plain TCP or a
 * Unix socket here in conn.c; WebSocket in conn_ws.c; the HTTP ones of the
 * web layer, http.c, until an upgrade). What the messages mean is not known here: every complete v1
 * message goes up through the owner's events (srv_conn_events), and so does
 * the news that a connection is closing or gone.
 *
 * Connection states
 *
 *     accept --> HANDSHAKE --HELLO ok--> READY --BYE/error/EOF--> CLOSING
 *                   |  timeout, bad HELLO                           |
 *                   +-----------------------------> CLOSING --> (flush) --> closed
 *
 * Everything here runs on the loop thread.
 */
#ifndef BLUSH_SRV_CONN_H
#define BLUSH_SRV_CONN_H

#include <stddef.h>
#include <stdint.h>
#include <uv.h>

#include "counters.h"
#include "net.h"
#include "srv_limits.h"
#include "wire.h"

enum { SRV_CONN_HANDSHAKE, SRV_CONN_READY, SRV_CONN_CLOSING };

typedef struct srv_conn srv_conn;

/* Why a connection is refused at accept; each transport words its own
 * answer (a v1 ERROR, or an HTTP 503). */
enum { SRV_REFUSE_DESCRIPTORS, SRV_REFUSE_CONNECTIONS };

/* A transport: how bytes become v1 messages and back. */
typedef struct srv_transport {
    /* Read buffer for the next read (uv's alloc callback). */
    void (*alloc)(srv_conn *c, uv_buf_t *buf);
    /* n bytes arrived in the buffer alloc gave. */
    void (*received)(srv_conn *c, size_t n);
    /* Handles what has been read (also on resume). */
    void (*input)(srv_conn *c);
    /* Writes the head put in front of each v1 message of len bytes into
     * head (at most SRV_TRANSPORT_HEAD_MAX bytes); returns its length. NULL:
     * messages go out as they are. */
    size_t (*message_head)(srv_conn *c, uint8_t *head, uint64_t len);
    /* Before a flushing close: a last word of the transport's own, or NULL. */
    void (*closing)(srv_conn *c, const char *why);
    /* The handshake timer fired: returns 1 when the transport dealt with it
     * (closed the connection), 0 to leave it to the v1 rule. */
    int (*timeout)(srv_conn *c);
    /* Refuses the connection at accept (SRV_REFUSE_*), then closes it. */
    void (*refuse)(srv_conn *c, int reason);
    /* The server is going down: the close that follows says so. */
    void (*going_away)(srv_conn *c);
    /* Frees the transport's state (on the last close callback). */
    void (*free)(srv_conn *c);
    /* After our FIN, read and drop until the peer's (a lingering close). */
    int linger;
    /* A flushing close keeps the timer that runs (else: --linger from the
     * close on). */
    int keep_timer;
    int quiet;         /* closes are not logged (--metrics: a scrape is not news) */
    const char *label; /* in the accept log line: "" or " (http)" */
} srv_transport;

#define SRV_TRANSPORT_HEAD_MAX 16 /* a WebSocket frame head (WS_HEAD_MAX) */

/* What the owner (session, streams, server) is told. */
typedef struct srv_conn_events {
    /* One decoded v1 message (decode_rc 0 or a negative WIRE_E* code).
     * Returns 1 when the handler wants the read buffer the message sits in
     * (an upload's pixels): it gets it through take_buffer. */
    int (*message)(srv_conn *c, const wire_msg *m, int decode_rc);
    /* The read buffer asked for; NULL when no fresh one could be made for
     * the bytes that follow (the owner must answer and drop its claim). */
    void (*take_buffer)(srv_conn *c, uint8_t *buf);
    /* The connection is closing: nothing more goes out but what is queued,
     * so streams and the like are let go now. Can come more than once. */
    void (*closing)(srv_conn *c);
    /* The last close callback: the owner frees its parts and unlinks c;
     * conn.c frees c itself right after. */
    void (*freed)(srv_conn *c);
} srv_conn_events;

struct srv_ws;
struct srv_server;
struct srv_handle;
struct srv_stream;
struct srv_upload_job;

struct srv_conn {
    union {
        uv_handle_t handle;
        uv_stream_t stream;
        uv_tcp_t tcp;
        uv_pipe_t pipe;
    } h;
    uv_timer_t timer;      /* handshake, idle, then linger */
    uv_shutdown_t shutdown_req;
    const srv_transport *ops;
    const srv_conn_events *ev;
    const srv_limits *lim;
    srv_metrics *metrics;
    uint64_t id;
    int state;
    int closes_pending;    /* handles whose close callback is due */
    int reading, paused;
    int busy;              /* the owner holds input (an upload is stored) */
    int closed;            /* uv_close issued */
    int shutting;          /* uv_shutdown issued */
    char name[WIRE_NAME_MAX + 1]; /* the client's, once HELLO named it (logs) */
    char peer[96];
    uint8_t *rbuf;         /* v1 bytes not yet handled */
    size_t rlen, rcap;
    size_t reply_queued;   /* reply bytes in uv's queue */
    int lowat;             /* TCP_NOTSENT_LOWAT in force, 0 if not set (frame_send.c fit_lowat) */
    uint64_t last_activity;
    struct srv_ws *ws;     /* the web transport's state; NULL on --listen */

    /* The owner's parts: conn.c never reads them. The server keeps its
     * connections on a list; the session's handles and streams live here. */
    struct srv_server *srv;
    srv_conn *next, *prev;
    int role;
    struct srv_upload_job *upload_job; /* made by the handler, given the buffer by take_buffer */
    uint32_t next_handle, next_stream;
    struct srv_handle *handles;
    int nhandles, caphandles;
    struct srv_stream **streams;
    int nstreams, capstreams;
};

extern const srv_transport srv_tcp_transport;

/* Initialises c's handle (a pipe when pipe is set, else TCP) and timer
 * on loop; c->ops must be set. Returns 0 or a uv error (then nothing
 * needs closing). The caller links c where its freed event finds it and
 * calls uv_accept. */
int srv_conn_init(srv_conn *c, uv_loop_t *loop, int pipe);
/* A connection made and uv_accept'ed: starts the handshake timer and
 * reading. */
void srv_conn_start(srv_conn *c);
/* (Re)starts the connection's timer: ms from now the transport's timeout,
 * then the v1 rule (handshake, idle) decide. */
void srv_conn_arm(srv_conn *c, int ms);
void srv_conn_start_reading(srv_conn *c);
/* Encodes and queues a reply. Returns 0 or -1 (connection closing). */
int srv_conn_send(srv_conn *c, const wire_msg *m);
int srv_conn_send_error(srv_conn *c, uint32_t id, int code, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));
/* Queues bytes as they are (HTTP responses, WebSocket control frames);
 * takes ownership of the malloc'd buf on every path. Returns 0 or -1. */
int srv_conn_write_raw(srv_conn *c, uint8_t *buf, size_t n);

/* A write whose completion its maker hears of: embed it first in your own
 * struct; done runs once uv has written or failed it (status 0 or a uv
 * error), also when the connection has closed meanwhile. */
typedef struct srv_write srv_write;
typedef void (*srv_write_done)(srv_write *w, int status);
struct srv_write {
    uv_write_t req;
    srv_conn *conn;
    int kind;
    size_t bytes;
    uint8_t *buf;          /* replies: owned */
    srv_write_done done;
    uint8_t thead[SRV_TRANSPORT_HEAD_MAX];
};
/* Queues one v1 message made of n (at most 3) buffers, which must live
 * until done: not counted in the reply backlog (frames). Returns 0, or -1
 * when nothing was queued (done is not called; the connection is closed). */
int srv_conn_write(srv_conn *c, srv_write *w, const uv_buf_t *bufs, int n, srv_write_done done);

/* Flushes what is queued, then closes (flush=1), or closes now. */
void srv_conn_close(srv_conn *c, int flush, const char *why);
/* Closes now, without a flush. */
void srv_conn_hard_close(srv_conn *c);
/* The owner let go of its hold (busy, paused): input goes on. */
void srv_conn_resume(srv_conn *c);
/* HELLO accepted: idle timer from now on. */
void srv_conn_ready(srv_conn *c);
/* Parses and hands up the complete v1 messages in c->rbuf. */
void srv_conn_process(srv_conn *c);

/* Backpressure and read buffers, one rule for every transport. */
/* Replies back up past --reply-backlog: stop reading (paused) until half
 * of them are out. Returns 1 when the connection is held. */
int srv_conn_hold_for_replies(srv_conn *c);
void srv_conn_stop_reading(srv_conn *c);
/* How much room the next read gets: a read chunk, or the rest of a
 * message whose total length (head included) is known; total is 0 unless
 * that length has been checked against the limit, so only a checked
 * length ever sizes a buffer. */
size_t srv_conn_read_want(size_t have, uint64_t total);
/* Room for want more bytes after len in *buf (cap grows exactly); the
 * uv buffer for the read, or an empty one when memory ran out (libuv then
 * reports UV_ENOBUFS and the connection closes). */
uv_buf_t srv_conn_read_buf(uint8_t **buf, size_t len, size_t *cap, size_t want);

#endif
