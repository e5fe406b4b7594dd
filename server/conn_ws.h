/* conn_ws.h — the WebSocket transport of the conn layer (conn_ws.c): v1
 * messages in binary WebSocket frames (RFC 6455, decoded by the codec of
 * wire.h), on a connection whose HTTP upgrade the web layer (http.c) has
 * answered. Each complete binary message must be exactly one v1 message;
 * its payload is copied into the connection's rbuf, where conn.c reads it
 * exactly as from TCP. Pings are answered, our close frame echoes the
 * peer's code or says why we close. Everything here runs on the loop
 * thread. */
#ifndef BLUSH_SRV_CONN_WS_H
#define BLUSH_SRV_CONN_WS_H

#include <stddef.h>
#include <stdint.h>

#include "conn.h"
#include "wire.h"

/* One connection's bytes from accept on, for HTTP and then WebSocket: the
 * bytes behind the request head are already frames, so the two share the
 * raw buffer. `web` and `responded` are the web layer's (http.c), only
 * declared here. */
typedef struct srv_ws {
    struct srv_web *web;
    int upgraded;          /* the 101 is queued: input is WebSocket frames */
    int responded;         /* an HTTP response is queued: input is dropped */
    ws_reader rd;
    int in_message;        /* part of a v1 message sits at the end of rbuf */
    int close_sent;
    int close_code;        /* for our close frame; 0 means 1000 */
    char close_reason[96];
    uint8_t *raw;
    size_t rawlen, rawcap;
} srv_ws;

/* Gives c its srv_ws (raw buffer empty, not upgraded). Returns 0 or -1
 * (out of memory). The transport that reads the HTTP head owns it until
 * srv_ws_upgrade. */
int srv_ws_attach(srv_conn *c);
/* Frees c's srv_ws (a transport's free). */
void srv_ws_free(srv_conn *c);
/* raw grew by n read bytes (a transport's received). */
void srv_ws_received(srv_conn *c, size_t n);
/* The 101 for a request head of head_len bytes is queued: those bytes are
 * dropped, c's transport becomes the WebSocket one and what follows in raw
 * is read as frames (call its input next). */
void srv_ws_upgrade(srv_conn *c, size_t head_len);
/* The frame head in front of each v1 message (a transport's
 * message_head). */
size_t srv_ws_message_head(srv_conn *c, uint8_t *head, uint64_t len);

extern const srv_transport srv_ws_transport;

#endif
