/* web.h — the web layer (http.c): --http HOST:PORT, the web client's
 * static files and the WebSocket upgrade of the v1 protocol on one port
 * (docs/WEB.md), and the --metrics listener. A connection that came in on
 * --http is a conn (conn.h) whose transport is this layer's HTTP one: one
 * request, then either a response and a close (static files, errors) or
 * the 101, after which its transport is the conn layer's WebSocket one
 * (conn_ws.h) and its frames carry v1 messages. Bytes are read into the
 * srv_ws `raw` buffer both transports share.
 *
 *     accept --> HTTP --GET file--> response --> close
 *                  |--GET /ws, valid--> 101 --> WebSocket (v1 HANDSHAKE, READY, ...)
 *                  +--bad request, timeout--> 4xx / close
 */
#ifndef BLUSH_SRV_WEB_H
#define BLUSH_SRV_WEB_H

#include <stddef.h>
#include <stdint.h>
#include <uv.h>

#include "conn.h"
#include "conn_ws.h"
#include "counters.h"
#include "srv_limits.h"
#include "subjects.h"
#include "tokens.h"
#include "wire.h"

/* The render assets (assets.c, docs/WEB.md "Assets"): what the page
 * fetches once to draw the face itself, each at /assets/<hash>/<name>. */
#define SRV_ASSETS_MAX 32
#define SRV_ASSET_SUBJECTS 8
typedef struct srv_asset {
    char name[48];
    char hash[17];  /* first 16 hex digits of the SHA-1 of data */
    char path[96];  /* /assets/<hash>/<name> */
    const char *type;
    uint8_t *data;
    size_t len;
} srv_asset;
typedef struct srv_asset_subject {
    srv_subject *ref; /* a reference held while cached: the address stays this subject's */
    uint64_t used;
    srv_asset asset;
} srv_asset_subject;
/* Where the static set stands: made by a job after the listeners are up
 * (the mesh export takes most of a second, seconds under a sanitizer, and
 * the loop never waits for it). */
enum { SRV_ASSETS_OFF, SRV_ASSETS_PREPARING, SRV_ASSETS_READY, SRV_ASSETS_FAILED };
struct srv_jobs;
typedef struct srv_assets {
    srv_asset items[SRV_ASSETS_MAX];
    int n, nstatic;
    int state;       /* SRV_ASSETS_* */
    char why[256];   /* SRV_ASSETS_FAILED: the reason */
    srv_asset_subject subj[SRV_ASSET_SUBJECTS];
    /* Subjects whose asset a job is making (a reference held by each). */
    srv_subject *building[SRV_ASSET_SUBJECTS];
    int nbuilding;
    uint64_t clock;
    struct srv_jobs *jobs;
} srv_assets;
/* Queues the job that makes the static set (the shader files, face.bin
 * from rnd_renderer_export_mesh, shapes.bin, lut.bin and the mesh's glTF
 * files) on js's CPU lane; until it is done the state is PREPARING and
 * requests are answered 503 with Retry-After. Loop thread. */
void srv_assets_start(srv_assets *as, struct srv_jobs *js);
/* Frees what is made; the job queue must have stopped first (its
 * callbacks hold the subjects' references until they run). */
void srv_assets_free(srv_assets *as);
/* The asset at that exact path (static or a cached subject's), or NULL. */
const srv_asset *srv_assets_find(srv_assets *as, const char *path, size_t len);
/* The manifest JSON (malloc'd) naming the current URLs, ss's subject.bin
 * among them (ss may be NULL). NULL with *retry set: not ready yet (the
 * static set is being made, or ss's asset: a job is queued for it on the
 * first ask, and its result cached); NULL with *retry 0: err says why. */
char *srv_assets_manifest(srv_assets *as, srv_subject *ss, size_t *len, int *retry, char *err, size_t errlen);

/* The web client's files, read once at start-up (the loop never touches
 * the disk): only these exact paths are ever served. */
typedef struct srv_web_file {
    char path[256];
    const char *type;
    uint8_t *data;
    size_t len;
} srv_web_file;

/* The --metrics listener's two answers, made by the server layer
 * (metrics.c): the text of GET /metrics (malloc'd, NULL when memory ran
 * out) and whether GET /healthz is 200 (0: shutting down, 503). */
typedef struct srv_web_probe {
    char *(*text)(void *ctx, size_t *len);
    int (*healthy)(void *ctx);
    /* GET /readyz: 200 when this replica can serve its stage (--bus
     * joined), 503 otherwise; NULL: as healthy. */
    int (*ready)(void *ctx);
    void *ctx;
} srv_web_probe;

typedef struct srv_web {
    uv_loop_t *loop;
    const srv_limits *lim;
    srv_metrics *metrics;
    srv_web_file *files;
    int nfiles;
    uv_tcp_t listener;
    int on;
    /* --metrics: a second listener of the same HTTP code, serving only
     * /metrics and /healthz. Its traffic is not client traffic: its
     * connections count into `uncounted`, which nothing prints. */
    uv_tcp_t mlistener;
    int mon;
    srv_web_probe probe;
    srv_metrics uncounted;
    /* The protocol listener's port ("7421", or "unix:PATH"), set by the
     * server layer once it listens: the answer to a protocol client that
     * was given the web port by mistake. */
    char protocol_port[280];
    /* The render assets, with the token table and the subject registry
     * they are checked and made against (set by the server before
     * srv_web_start; tokens NULL: no tokens file, loopback only). */
    srv_assets assets; /* assets.state OFF: --render-assets off, or no --http */
    const srv_tokens *tokens;
    srv_subjects *subjects;
} srv_web;

/* Reads the web client's files and listens on --http hostport; accepted
 * connections go to on_connection with the listener's data set to data
 * (the server makes the conn and hands it to srv_web_attach). Without
 * tokens only a loopback address is allowed. */
int srv_web_start(srv_web *w, const char *hostport, const char *web_root, const char *port_file, int have_tokens,
                  uv_connection_cb on_connection, void *data, char *err, size_t errlen);
void srv_web_close(srv_web *w);
void srv_web_free(srv_web *w);
/* Makes c, accepted on w's listener, an HTTP connection. Returns 0 or -1
 * (out of memory). */
int srv_web_attach(srv_web *w, srv_conn *c);

/* --metrics hostport: listens (backlog --metrics-listen-backlog) and writes
 * the bound port to port_file; accepted connections go to on_connection. */
int srv_web_metrics_start(srv_web *w, const char *hostport, const char *port_file, uv_connection_cb on_connection,
                          void *data, char *err, size_t errlen);
void srv_web_metrics_close(srv_web *w);
/* Makes c, accepted on the --metrics listener, a connection of it: one
 * request head of at most --metrics-head-max bytes, one answer from probe,
 * a close; the connection's timer (--metrics-timeout, from accept) bounds
 * all of it. Returns 0 or -1 (out of memory). */
int srv_web_attach_metrics(srv_web *w, srv_conn *c);

#endif
