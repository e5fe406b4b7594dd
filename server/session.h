/* session.h — the session layer: what a client's v1 messages mean
 * (session.c: HELLO, handles, state, subscriptions, uploads; the upload
 * job) and the other input, Live Link datagrams (livelink.c). The conn
 * layer calls up into it only through the srv_conn_events the server sets
 * from the functions below. */
#ifndef BLUSH_SRV_SESSION_H
#define BLUSH_SRV_SESSION_H

#include <stddef.h>
#include <stdint.h>

#include "bus.h"
#include "conn.h"
#include "jobs.h"
#include "streams.h"
#include "rig.h"
#include "wire.h"

/* UPLOAD_NEUTRAL: transfer and store (session.c). The handler makes it;
 * the conn layer hands it the read buffer (take_buffer) holding the pixels. */
typedef struct srv_upload_job {
    srv_job job;                /* ctx: the srv_server */
    uint64_t id;
    const rig_subject *subject; /* the source, kept alive by the loop */
    uint8_t *buf;               /* the payload buffer (owned) */
    const uint8_t *raw;         /* where the pixels start in it */
    const uint8_t *melanin_raw; /* extension: the character's melanin, or NULL */
    int width, height;
    uint64_t conn_id;
    uint32_t req_id;
    char name[WIRE_NAME_MAX + 1];
    char path[4096];
    int rc, code;
    char err[RIG_ERRMSG_MAX + 64];
    rig_subject *made;
    int unlike_skin;            /* rig_neutral_unlike_skin: warn, store anyway */
    double edge_share;
} srv_upload_job;
void srv_upload_job_free(srv_upload_job *j);

/* session.c: the conn events (conn.h srv_conn_events). */
/* Handles one decoded message. Returns 1 when it wants the read buffer
 * (uploads), 0 otherwise. */
int srv_session_handle(srv_conn *c, const wire_msg *m, int decode_rc);
/* The read buffer an upload asked for (NULL: out of memory). */
void srv_session_take_buffer(srv_conn *c, uint8_t *buf);
/* Closing: the connection's streams go (pending frames are dropped). */
void srv_stream_free_all(srv_conn *c);
/* Gone: frees the session's parts of c (handles, streams, an upload job
 * that never got its buffer). */
void srv_session_free(srv_conn *c);
srv_conn *srv_conn_find(srv_server *srv, uint64_t id);

/* livelink.c: the Live Link Face receiver (--livelink) */
int srv_livelink_start(srv_server *srv, char *err, size_t errlen);
/* The --livelink options checked without binding (before any listener). */
int srv_livelink_check(srv_server *srv, char *err, size_t errlen);
void srv_livelink_close(srv_server *srv);
/* A --curve-map reread on SIGHUP (server.c's reload job) takes over from
 * the next datagram. */
/* CALIBRATE on a rig: 0, or a wire code with why filled (not a
 * --livelink-rig, no curves in the window, a bad action or window). */
int srv_livelink_calibrate(srv_server *srv, srv_rig *rig, int action, float seconds, char *why, size_t whylen);
struct srv_curve_map;
void srv_livelink_set_curve_map(srv_server *srv, const struct srv_curve_map *map);

#endif
