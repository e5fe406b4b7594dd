/* bus.h — the bus layer (bus.c): one stage across many blushd replicas on
 * NATS JetStream (--bus). Every accepted state of a shared instance goes
 * into the stage's key-value bucket, one key per instance; every replica
 * watches the bucket and applies what it holds in revision order, so a
 * state, its seq and its frames are the same everywhere. A second bucket,
 * whose entries expire, holds each replica's holders of each instance
 * (presence), and announcements of stored subjects travel in the first.
 * docs/SERVER.md "Shared instances on a bus" has the rules.
 *
 * Threads
 *   libnats runs the connection on its own threads (not through its libuv
 *   adapter: that keeps polling a socket libnats has closed while it
 *   reconnects, and a descriptor of ours that reuses the number then gets
 *   the adapter's events; seen here as a stalled stream under ASan). The
 *   loop only publishes states (js_PublishAsync, no wait). The
 *   bus thread connects and does what waits for a reply (buckets, presence,
 *   announcements); each bucket's subscription is made on a thread of its
 *   own and delivers on libnats' thread.
 *   They hand what they learn to the loop through one queue and a uv_async;
 *   everything that touches a rig, a subject or the mirror of the buckets
 *   runs on the loop thread. */
#ifndef BLUSH_SRV_BUS_H
#define BLUSH_SRV_BUS_H

#include <stddef.h>

#include "busmsg.h"
#include "streams.h"

/* Starts the bus when srv->cfg.bus is set (otherwise does nothing and
 * returns 0): the connection is tried in the background, so a bus that is
 * down at start-up is no failure. Returns SRV_EUSAGE for a bad URL or
 * stage name (err says which), else 0. */
int srv_bus_start(srv_server *srv, char *err, size_t errlen);
/* Shutdown, on the loop thread: the threads end, the connection closes and
 * every handle of the bus is closed (the loop can then end). */
void srv_bus_close(srv_server *srv);
/* After the loop has ended: frees what is left. */
void srv_bus_free(srv_server *srv);

/* Whether the stage is joined: connected, buckets there, and the state
 * bucket's current values read (/readyz). 1 without --bus. */
int srv_bus_ready(const srv_server *srv);
/* Holders of rig's instance on the other replicas (fresh presence keys). */
int srv_bus_remote_holders(const srv_server *srv, const srv_rig *rig);
/* A subject file was stored (an upload) or is gone: the other replicas
 * load or drop it from the shared subjects folder. */
void srv_bus_subject_changed(srv_server *srv, const char *name, int op);
/* The bus's lines of /metrics (malloc'd; NULL without --bus or out of
 * memory). */
char *srv_bus_metrics_text(const srv_server *srv);

#endif
