/* --http HOST:PORT: the web client's static files and the WebSocket
 * upgrade of the v1 protocol on one port (docs/WEB.md), and the --metrics
 * listener's /metrics and /healthz. Requests are parsed by the codec of
 * wire.h (protocol/src/ws.c); after a valid GET /ws the connection's
 * transport becomes the conn layer's WebSocket one (conn_ws.c), which hands
 * each complete v1 message to the same code as TCP (srv_conn_process), so
 * authentication, roles, limits and every reply are the same on both.
 * Everything here runs on the loop thread. */
#include <ctype.h>
#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>
#include <unistd.h>

#include "conn_ws.h"
#include "web.h"
#include "rig.h"


static const srv_transport web_transport;

int srv_web_attach(srv_web *w, srv_conn *c)
{
    if (srv_ws_attach(c) < 0) return -1;
    c->ws->web = w;
    c->ops = &web_transport;
    return 0;
}

/* ------------------------------------------------------------------ */
/* Static files                                                        */

static const char *content_type(const char *name)
{
    static const struct { const char *ext, *type; } types[] = {
        { ".html", "text/html; charset=utf-8" },
        { ".js", "text/javascript; charset=utf-8" },
        { ".mjs", "text/javascript; charset=utf-8" },
        { ".css", "text/css; charset=utf-8" },
        { ".json", "application/json" },
        { ".png", "image/png" },
        { ".svg", "image/svg+xml" },
        { ".ico", "image/x-icon" },
        { ".txt", "text/plain; charset=utf-8" },
    };
    const char *dot = strrchr(name, '.');
    if (!dot) return NULL;
    for (size_t i = 0; i < sizeof types / sizeof types[0]; i++)
        if (!strcmp(dot, types[i].ext)) return types[i].type;
    return NULL;
}

/* [A-Za-z0-9_.-]+, not starting with a dot: no hidden files, and no name
 * that needs escaping in a URL. */
static int web_name_ok(const char *n)
{
    if (!n[0] || n[0] == '.') return 0;
    for (const char *p = n; *p; p++)
        if (!((*p >= 'a' && *p <= 'z') || (*p >= 'A' && *p <= 'Z') || (*p >= '0' && *p <= '9') || *p == '_' ||
              *p == '.' || *p == '-'))
            return 0;
    return 1;
}

static int web_add(srv_web *w, const char *full, const char *rel, size_t size, size_t *total, char *err,
                   size_t errlen)
{
    const char *type = content_type(rel);
    if (!type) return 0;
    if (size > w->lim->web_file_max) {
        srv_log("web: %s is %zu bytes, over --web-file-max %zu; not served", full, size, w->lim->web_file_max);
        return 0;
    }
    if (*total + size > w->lim->web_total_max || w->nfiles >= SRV_WEB_FILES_MAX) {
        snprintf(err, errlen, "%s: over --web-total-max (%zu bytes) or %d files", full, w->lim->web_total_max,
                 SRV_WEB_FILES_MAX);
        return SRV_EFAIL;
    }
    if (strlen(rel) + 1 >= sizeof w->files[0].path) return 0;
    uint8_t *data = malloc(size ? size : 1);
    int fd = open(full, O_RDONLY | O_NOFOLLOW | O_CLOEXEC);
    size_t got = 0;
    while (data && fd >= 0 && got < size) {
        ssize_t k = read(fd, data + got, size - got);
        if (k <= 0) break;
        got += (size_t)k;
    }
    if (fd >= 0) close(fd);
    if (!data || got != size) {
        free(data);
        snprintf(err, errlen, "%s: cannot read (%s)", full, strerror(errno ? errno : EIO));
        return SRV_EFAIL;
    }
    srv_web_file *f = &w->files[w->nfiles++];
    snprintf(f->path, sizeof f->path, "/%s", rel);
    f->type = type;
    f->data = data;
    f->len = size;
    *total += size;
    return 0;
}

static int web_scan(srv_web *w, const char *dir, const char *rel, int depth, size_t *total, char *err,
                    size_t errlen)
{
    DIR *d = opendir(dir);
    if (!d) {
        snprintf(err, errlen, "%s: %s", dir, strerror(errno));
        return SRV_EFAIL;
    }
    int rc = 0;
    struct dirent *e;
    while (rc == 0 && (e = readdir(d))) {
        if (!web_name_ok(e->d_name)) continue;
        char full[4096], sub[256];
        if (snprintf(full, sizeof full, "%s/%s", dir, e->d_name) >= (int)sizeof full) continue;
        if (snprintf(sub, sizeof sub, "%s%s%s", rel, rel[0] ? "/" : "", e->d_name) >= (int)sizeof sub) continue;
        struct stat st;
        /* lstat: a symbolic link could lead out of the web root. */
        if (lstat(full, &st) != 0) continue;
        if (S_ISDIR(st.st_mode) && depth < SRV_WEB_DEPTH_MAX) rc = web_scan(w, full, sub, depth + 1, total, err, errlen);
        else if (S_ISREG(st.st_mode)) rc = web_add(w, full, sub, (size_t)st.st_size, total, err, errlen);
    }
    closedir(d);
    return rc;
}

void srv_web_free(srv_web *w)
{
    for (int i = 0; i < w->nfiles; i++) free(w->files[i].data);
    free(w->files);
    w->files = NULL;
    w->nfiles = 0;
}

static const srv_web_file *web_find(srv_web *w, const char *path, size_t len)
{
    if (len == 1 && path[0] == '/') {
        path = "/index.html";
        len = strlen(path);
    }
    for (int i = 0; i < w->nfiles; i++)
        if (strlen(w->files[i].path) == len && !memcmp(w->files[i].path, path, len)) return &w->files[i];
    return NULL;
}

/* ------------------------------------------------------------------ */
/* Listener                                                            */

int srv_web_start(srv_web *w, const char *hostport, const char *web_root, const char *port_file, int have_tokens,
                  uv_connection_cb on_connection, void *data, char *err, size_t errlen)
{
    const char *hp = hostport;
    struct sockaddr_storage ss;
    int loop = 0;
    if (srv_parse_hostport(hp, &ss, &loop) < 0) {
        snprintf(err, errlen, "--http %s: expected HOST:PORT (IPv4, [IPv6] or localhost)", hp);
        return SRV_EUSAGE;
    }
    if (!loop && !have_tokens) {
        snprintf(err, errlen, "--http %s: without --tokens the server listens on loopback only", hp);
        return SRV_EUSAGE;
    }
    char def[4096];
    /* An installed tree has the viewer in <data>/web; a build tree uses
     * the source's client/web (docs/FILES.md "Data files"). */
    snprintf(def, sizeof def, "%s/web/index.html", rig_data_dir());
    if (access(def, R_OK) == 0) snprintf(def, sizeof def, "%s/web", rig_data_dir());
    else snprintf(def, sizeof def, "%s/client/web", BLUSH_SOURCE_DIR);
    const char *root = web_root ? web_root : def;
    struct stat st;
    if (stat(root, &st) == 0 && S_ISDIR(st.st_mode)) {
        w->files = calloc(SRV_WEB_FILES_MAX, sizeof *w->files);
        if (!w->files) { snprintf(err, errlen, "out of memory"); return SRV_EFAIL; }
        size_t total = 0;
        if (web_scan(w, root, "", 0, &total, err, errlen) < 0) return SRV_EFAIL;
        srv_log("web client: %d files (%zu bytes) from %s", w->nfiles, total, root);
    } else if (web_root) {
        snprintf(err, errlen, "--web-root %s: not a folder", root);
        return SRV_EUSAGE;
    } else {
        /* An installed server may have no source tree: WebSocket only. */
        srv_log("web client: %s not found; serving the WebSocket endpoint only", root);
    }
    uv_tcp_init(w->loop, &w->listener);
    w->listener.data = data;
    w->on = 1;
    int rc = uv_tcp_bind(&w->listener, (struct sockaddr *)&ss, 0);
    if (rc == 0) rc = uv_listen((uv_stream_t *)&w->listener, SRV_LISTEN_BACKLOG, on_connection);
    if (rc != 0) {
        snprintf(err, errlen, "cannot serve http on %s: %s", hp, uv_strerror(rc));
        return SRV_EFAIL;
    }
    int port = srv_bound_port(&w->listener);
    if (port_file && srv_write_port_file(port_file, port, err, errlen) < 0)
        return SRV_EFAIL;
    char host[256];
    snprintf(host, sizeof host, "%s", hp);
    char *colon = strrchr(host, ':');
    if (colon) *colon = 0;
    srv_log("viewer on http://%s:%d/ (WebSocket ws://%s:%d/ws)", host, port, host, port);
    return 0;
}

static void noop_close(uv_handle_t *h) { (void)h; }

void srv_web_close(srv_web *w)
{
    if (!w->on) return;
    w->on = 0;
    uv_close((uv_handle_t *)&w->listener, noop_close);
}

/* ------------------------------------------------------------------ */
/* HTTP responses                                                      */

static const char *status_text(int status)
{
    switch (status) {
    case 101: return "Switching Protocols";
    case 200: return "OK";
    case 304: return "Not Modified";
    case 401: return "Unauthorized";
    case 400: return "Bad Request";
    case 404: return "Not Found";
    case 405: return "Method Not Allowed";
    case 426: return "Upgrade Required";
    case 431: return "Request Header Fields Too Large";
    case 503: return "Service Unavailable";
    }
    return "Error";
}

/* Queues a whole response (head, then body unless HEAD) and closes after
 * it: one request per connection keeps this state machine small, and a
 * page load is a handful of files. */
static void respond(srv_conn *c, int status, const char *type, const uint8_t *body, size_t blen, int head_only,
                    const char *extra)
{
    srv_ws *ws = c->ws;
    ws->responded = 1;
    char head[1024];
    int hl = snprintf(head, sizeof head,
                      "HTTP/1.1 %d %s\r\n"
                      "Content-Type: %s\r\n"
                      "Content-Length: %zu\r\n"
                      "%s"
                      "X-Content-Type-Options: nosniff\r\n"
                      "Referrer-Policy: no-referrer\r\n"
                      "Content-Security-Policy: default-src 'self'; img-src 'self' blob: data:; "
                      "connect-src 'self'; object-src 'none'; base-uri 'none'; frame-ancestors 'none'\r\n"
                      "%s"
                      "Connection: close\r\n\r\n",
                      status, status_text(status), type, blen,
                      extra && strstr(extra, "Cache-Control:") ? "" : "Cache-Control: no-cache\r\n", extra ? extra : "");
    if (hl < 0 || hl >= (int)sizeof head) { srv_conn_close(c, 0, "HTTP response too long"); return; }
    /* Large bodies (render assets) go in pieces, so each completed write
     * shows progress to the closing connection's linger timer. */
    const size_t piece = 256 * 1024;
    size_t first = head_only ? 0 : (blen < piece ? blen : piece);
    uint8_t *out = malloc((size_t)hl + first);
    if (!out) { srv_conn_close(c, 0, "out of memory"); return; }
    memcpy(out, head, (size_t)hl);
    if (first) memcpy(out + hl, body, first);
    if (srv_conn_write_raw(c, out, (size_t)hl + first) < 0) return;
    for (size_t at = first; !head_only && at < blen; at += piece) {
        size_t k = blen - at < piece ? blen - at : piece;
        uint8_t *b = malloc(k);
        if (!b) { srv_conn_close(c, 0, "out of memory"); return; }
        memcpy(b, body + at, k);
        if (srv_conn_write_raw(c, b, k) < 0) return;
    }
    srv_conn_close(c, 1, "HTTP response sent");
}

static void respond_text(srv_conn *c, int status, int head_only, const char *extra, const char *fmt, ...)
    __attribute__((format(printf, 5, 6)));
static void respond_text(srv_conn *c, int status, int head_only, const char *extra, const char *fmt, ...)
{
    char body[512];
    va_list ap;
    va_start(ap, fmt);
    int n = vsnprintf(body, sizeof body - 1, fmt, ap);
    va_end(ap);
    if (n < 0) n = 0;
    if (n > (int)sizeof body - 2) n = (int)sizeof body - 2;
    body[n++] = '\n';
    respond(c, status, "text/plain; charset=utf-8", (const uint8_t *)body, (size_t)n, head_only, extra);
}

static void web_refuse(srv_conn *c, int reason)
{
    respond_text(c, 503, 0, NULL, "%s",
                 reason == SRV_REFUSE_DESCRIPTORS ? "server short of file descriptors" : "too many connections");
}

/* GET /assets/...: the render assets (assets.c). The same tokens as the
 * WebSocket's HELLO, as "Authorization: Bearer TOKEN" (never in the URL:
 * URLs end up in logs and histories); without a tokens file (loopback
 * only) any request is let in, as any HELLO is. */
static void assets_request(srv_conn *c, const ws_http_request *rq, const char *path, size_t plen, int is_head,
                           const char *shown)
{
    srv_web *w = c->ws->web;
    if (w->tokens) {
        const ws_view *h = ws_http_header_get(rq, "Authorization");
        int role = 0;
        if (h && h->len > 7 && !strncasecmp(h->ptr, "Bearer ", 7))
            role = srv_tokens_lookup(w->tokens, (const uint8_t *)h->ptr + 7, h->len - 7, NULL, 0);
        if (!role) {
            srv_log("conn %llu: GET %s: 401 (%s)", (unsigned long long)c->id, shown,
                    h ? "unknown token" : "no Authorization header");
            respond_text(c, 401, is_head, "WWW-Authenticate: Bearer realm=\"blush\"\r\n",
                         "assets need \"Authorization: Bearer TOKEN\" with a token of the server's tokens file");
            return;
        }
    }
    if (w->assets.state == SRV_ASSETS_OFF || w->assets.state == SRV_ASSETS_FAILED) {
        respond_text(c, 404, is_head, NULL, "this server has no render assets%s%s",
                     w->assets.state == SRV_ASSETS_FAILED ? ": " : "", w->assets.why);
        return;
    }
    /* Made by a job after the listeners are up: until then a 503 the page
     * retries (docs/WEB.md "Assets"); the loop never waits for them. */
    if (w->assets.state == SRV_ASSETS_PREPARING) {
        srv_log("conn %llu: GET %s: 503 (render assets being prepared)", (unsigned long long)c->id, shown);
        respond_text(c, 503, is_head, "Retry-After: 1\r\n", "the render assets are being prepared; try again shortly");
        return;
    }
    if (plen == 21 && !memcmp(path, "/assets/manifest.json", 21)) {
        /* ?subject=NAME: the query's one parameter. */
        const char *q = rq->target.ptr + plen, *end = rq->target.ptr + rq->target.len;
        srv_subject *ss = NULL;
        if (q < end && *q == '?' && (size_t)(end - q) > 9 && !memcmp(q, "?subject=", 9)) {
            const char *nm = q + 9;
            size_t nl = 0;
            while (nm + nl < end && nm[nl] != '&' && nm[nl] != '#') nl++;
            ss = w->subjects ? srv_subject_find(w->subjects, nm, nl) : NULL;
            if (!ss) {
                srv_log("conn %llu: GET %s: 404 (no such subject)", (unsigned long long)c->id, shown);
                respond_text(c, 404, is_head, NULL, "no subject \"%.*s\"", (int)(nl < 64 ? nl : 64), nm);
                return;
            }
        }
        char err[256];
        size_t ml = 0;
        int retry = 0;
        char *m = srv_assets_manifest(&w->assets, ss, &ml, &retry, err, sizeof err);
        if (!m) {
            srv_log("conn %llu: GET %s: 503 (%s)", (unsigned long long)c->id, shown, err);
            respond_text(c, 503, is_head, retry ? "Retry-After: 1\r\n" : NULL, "%s", err);
            return;
        }
        respond(c, 200, "application/json", (const uint8_t *)m, ml, is_head, "Cache-Control: no-store\r\n");
        free(m);
        return;
    }
    const srv_asset *a = srv_assets_find(&w->assets, path, plen);
    if (!a) {
        srv_log("conn %llu: GET %s: 404", (unsigned long long)c->id, shown);
        respond_text(c, 404, is_head, NULL, "not among the served assets");
        return;
    }
    char extra[160];
    snprintf(extra, sizeof extra, "Cache-Control: private, max-age=31536000, immutable\r\nETag: \"%s\"\r\n", a->hash);
    const ws_view *inm = ws_http_header_get(rq, "If-None-Match");
    if (inm && inm->len == 18 && inm->ptr[0] == '"' && !memcmp(inm->ptr + 1, a->hash, 16)) {
        respond(c, 304, a->type, NULL, 0, 1, extra);
        return;
    }
    srv_log("conn %llu: GET %s: 200 (%zu bytes)", (unsigned long long)c->id, shown, a->len);
    respond(c, 200, a->type, a->data, a->len, is_head, extra);
}

/* Handles one complete request head of n bytes. */
static void http_request(srv_conn *c, const ws_http_request *rq, int n)
{
    srv_ws *ws = c->ws;
    srv_web *w = ws->web;
    c->metrics->http_requests++;
    /* The path without the query: queries are never logged (nothing
     * secret belongs there, but a careless link might put a token in). */
    size_t plen = 0;
    while (plen < rq->target.len && rq->target.ptr[plen] != '?' && rq->target.ptr[plen] != '#') plen++;
    const char *path = rq->target.ptr;
    char shown[128];
    snprintf(shown, sizeof shown, "%.*s", (int)(plen < 100 ? plen : 100), path);
    int is_get = rq->method.len == 3 && !memcmp(rq->method.ptr, "GET", 3);
    int is_head = rq->method.len == 4 && !memcmp(rq->method.ptr, "HEAD", 4);
    if (plen == 3 && !memcmp(path, "/ws", 3)) {
        if (!ws_http_header_get(rq, "Upgrade")) {
            srv_log("conn %llu: %.*s %s: 426 (not an upgrade)", (unsigned long long)c->id, (int)rq->method.len,
                    rq->method.ptr, shown);
            respond_text(c, 426, is_head, "Upgrade: websocket\r\nSec-WebSocket-Version: 13\r\n",
                         "this is the WebSocket endpoint of the Blush v1 protocol");
            return;
        }
        char accept[WS_ACCEPT_LEN + 1];
        const char *why;
        int st = ws_handshake_check(rq, accept, &why);
        if (st != 101) {
            srv_log("conn %llu: GET /ws: %d (%s)", (unsigned long long)c->id, st, why);
            respond_text(c, st, 0, st == 426 ? "Sec-WebSocket-Version: 13\r\n" : NULL, "%s", why);
            return;
        }
        /* A subprotocol is optional; a client that offers blush.v1 gets it
         * confirmed, as RFC 6455 requires for an offered one. */
        int proto = ws_http_has_token(rq, "Sec-WebSocket-Protocol", "blush.v1");
        char resp[512];
        int rl = snprintf(resp, sizeof resp,
                          "HTTP/1.1 101 Switching Protocols\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                          "Sec-WebSocket-Accept: %s\r\n%s\r\n",
                          accept, proto ? "Sec-WebSocket-Protocol: blush.v1\r\n" : "");
        uint8_t *out = malloc((size_t)rl);
        if (!out) { srv_conn_close(c, 0, "out of memory"); return; }
        memcpy(out, resp, (size_t)rl);
        if (srv_conn_write_raw(c, out, (size_t)rl) < 0) return;
        srv_ws_upgrade(c, (size_t)n);
        c->metrics->ws_upgrades++;
        srv_log("conn %llu: WebSocket from %s", (unsigned long long)c->id, c->peer);
        return;
    }
    if (!is_get && !is_head) {
        srv_log("conn %llu: %.*s %s: 405", (unsigned long long)c->id, (int)(rq->method.len < 16 ? rq->method.len : 16),
                rq->method.ptr, shown);
        respond_text(c, 405, 0, "Allow: GET, HEAD\r\n", "only GET and HEAD");
        return;
    }
    if (plen >= 8 && !memcmp(path, "/assets/", 8)) {
        assets_request(c, rq, path, plen, is_head, shown);
        return;
    }
    const srv_web_file *f = plen && path[0] == '/' ? web_find(w, path, plen) : NULL;
    if (!f) {
        srv_log("conn %llu: %s %s: 404", (unsigned long long)c->id, is_head ? "HEAD" : "GET", shown);
        respond_text(c, 404, is_head, NULL, w->nfiles ? "not found" : "no web client is installed on this server");
        return;
    }
    srv_log("conn %llu: %s %s: 200 (%zu bytes)", (unsigned long long)c->id, is_head ? "HEAD" : "GET", shown, f->len);
    respond(c, 200, f->type, f->data, f->len, is_head, NULL);
}

/* 1 while the bytes can still be an HTTP request line: empty lines, then
 * a method (RFC 9110 token characters) up to a space. A protocol HELLO
 * fails within its first bytes (a u32 length, its high bytes 0). */
static int may_be_http(const uint8_t *p, size_t n)
{
    size_t i = 0;
    while (i < n && (p[i] == '\r' || p[i] == '\n')) i++;
    for (size_t k = 0; i < n && k < 32; i++, k++) {
        if (p[i] == ' ') return k > 0;
        if (!(p[i] < 0x7f && p[i] > ' ' && (isalnum(p[i]) || strchr("!#$%&'*+-.^_`|~", p[i])))) return 0;
    }
    return i < n ? 0 : 1; /* a method over 32 characters is no method */
}

static void http_input(srv_conn *c)
{
    srv_ws *ws = c->ws;
    if (!may_be_http(ws->raw, ws->rawlen)) {
        /* A protocol client sent to the web port by mistake: name the
         * right port now rather than wait out the request timeout. */
        const srv_web *w = ws->web;
        srv_log("conn %llu: not HTTP (a protocol client on the web port?): 400", (unsigned long long)c->id);
        respond_text(c, 400, 0, NULL, "this is blushd's web port; the protocol port is %s",
                     w->protocol_port[0] ? w->protocol_port : "not known here (see blushd's log or --port-file)");
        return;
    }
    ws_http_request rq;
    int n = ws_http_parse((const char *)ws->raw, ws->rawlen, (size_t)c->lim->http_head_max, &rq);
    if (n == 0) return;
    if (n < 0) {
        int st = n == WS_ELIMIT ? 431 : 400;
        srv_log("conn %llu: bad HTTP request: %d (%s)", (unsigned long long)c->id, st, ws_strerror(n));
        respond_text(c, st, 0, NULL, "%s", ws_strerror(n));
        return;
    }
    http_request(c, &rq, n);
}

/* The transport until the upgrade: the request head is read into the raw
 * buffer the WebSocket transport takes over (conn_ws.h). */
static void http_alloc(srv_conn *c, uv_buf_t *buf)
{
    srv_ws *ws = c->ws;
    /* A request head never needs more than the limit (plus one byte to
     * tell "too long" from "exactly full"). */
    size_t lim = (size_t)c->lim->http_head_max + 1;
    size_t want = ws->rawlen < lim ? lim - ws->rawlen : 1;
    *buf = srv_conn_read_buf(&ws->raw, ws->rawlen, &ws->rawcap, want);
}

static void web_input(srv_conn *c)
{
    srv_ws *ws = c->ws;
    if (ws->responded || c->state == SRV_CONN_CLOSING) {
        ws->rawlen = 0; /* after the response (or the close), input is dropped */
        return;
    }
    http_input(c);
    /* Upgraded: the frames behind the head are the WebSocket transport's. */
    if (!ws->upgraded || c->closed || c->state == SRV_CONN_CLOSING) return;
    c->ops->input(c);
}

/* The handshake timer fired before a complete request: nothing to say in
 * v1, and a half request gets no answer. */
static int http_timeout(srv_conn *c)
{
    srv_conn_close(c, 0, "no complete HTTP request in time");
    return 1;
}

/* No closing or going_away: before the upgrade there is no close frame to
 * send. message_head is the WebSocket one, as it always was, for a v1
 * message queued before the switch. */
static const srv_transport web_transport = {
    .alloc = http_alloc,
    .received = srv_ws_received,
    .input = web_input,
    .message_head = srv_ws_message_head,
    .timeout = http_timeout,
    .refuse = web_refuse,
    .free = srv_ws_free,
    .linger = 1,
    .label = " (http)",
};

/* ------------------------------------------------------------------ */
/* --metrics: /metrics and /healthz                                    */

static const srv_transport metrics_transport;

static int view_eq(ws_view v, const char *lit) { return v.len == strlen(lit) && !memcmp(v.ptr, lit, v.len); }

int srv_web_attach_metrics(srv_web *w, srv_conn *c)
{
    if (srv_web_attach(w, c) < 0) return -1;
    c->ops = &metrics_transport;
    c->metrics = &w->uncounted;
    return 0;
}

int srv_web_metrics_start(srv_web *w, const char *hostport, const char *port_file, uv_connection_cb on_connection,
                          void *data, char *err, size_t errlen)
{
    struct sockaddr_storage ss;
    int loop = 0;
    if (srv_parse_hostport(hostport, &ss, &loop) < 0) {
        snprintf(err, errlen, "--metrics %s: expected HOST:PORT", hostport);
        return SRV_EUSAGE;
    }
    uv_tcp_init(w->loop, &w->mlistener);
    w->mlistener.data = data;
    w->mon = 1;
    int rc = uv_tcp_bind(&w->mlistener, (struct sockaddr *)&ss, 0);
    if (rc == 0) rc = uv_listen((uv_stream_t *)&w->mlistener, SRV_METRICS_LISTEN_BACKLOG, on_connection);
    if (rc != 0) {
        snprintf(err, errlen, "cannot serve metrics on %s: %s", hostport, uv_strerror(rc));
        return SRV_EFAIL;
    }
    int port = srv_bound_port(&w->mlistener);
    if (port_file && srv_write_port_file(port_file, port, err, errlen) < 0)
        return SRV_EFAIL;
    srv_log("metrics on http://%s/metrics (port %d)", hostport, port);
    return 0;
}

void srv_web_metrics_close(srv_web *w)
{
    if (!w->mon) return;
    w->mon = 0;
    uv_close((uv_handle_t *)&w->mlistener, noop_close);
}

/* The --metrics answers keep their short head (no browser reads them). */
static void metrics_send(srv_conn *c, const char *status, const char *type, const char *body, size_t blen)
{
    c->ws->responded = 1;
    char head[256];
    int hl = snprintf(head, sizeof head,
                      "HTTP/1.1 %s\r\nContent-Type: %s\r\nContent-Length: %zu\r\nConnection: close\r\n\r\n",
                      status, type, blen);
    uint8_t *out = hl > 0 && hl < (int)sizeof head ? malloc((size_t)hl + blen) : NULL;
    c->state = SRV_CONN_CLOSING;
    if (!out) { srv_conn_close(c, 0, "out of memory"); return; }
    memcpy(out, head, (size_t)hl);
    if (blen) memcpy(out + hl, body, blen);
    if (srv_conn_write_raw(c, out, (size_t)hl + blen) < 0) return;
    srv_conn_close(c, 1, "metrics answer sent");
}

static void metrics_request(srv_conn *c, const ws_http_request *rq)
{
    const srv_web_probe *p = &c->ws->web->probe;
    ws_view path = rq->target;
    const char *q = memchr(path.ptr, '?', path.len);
    int get = view_eq(rq->method, "GET");
    if (q && view_eq((ws_view){ path.ptr, (size_t)(q - path.ptr) }, "/metrics")) path.len = (size_t)(q - path.ptr);
    if (get && view_eq(path, "/metrics")) {
        size_t n = 0;
        char *text = p->text(p->ctx, &n);
        if (!text) { c->state = SRV_CONN_CLOSING; srv_conn_close(c, 0, "out of memory"); return; }
        metrics_send(c, "200 OK", "text/plain; version=0.0.4; charset=utf-8", text, n);
        free(text);
    } else if (get && view_eq(rq->target, "/readyz")) {
        /* --bus: ready once the stage is joined (docs/DEPLOY.md). */
        int ok = p->ready ? p->ready(p->ctx) : p->healthy(p->ctx);
        const char *body = ok ? "ready\n" : "not ready: the bus is not joined\n";
        metrics_send(c, ok ? "200 OK" : "503 Service Unavailable", "text/plain; charset=utf-8", body, strlen(body));
    } else if (get && view_eq(rq->target, "/healthz")) {
        int ok = p->healthy(p->ctx);
        const char *body = ok ? "ok\n" : "shutting down\n";
        metrics_send(c, ok ? "200 OK" : "503 Service Unavailable", "text/plain; charset=utf-8", body, strlen(body));
    } else {
        const char *body = "try /metrics or /healthz\n";
        metrics_send(c, "404 Not Found", "text/plain; charset=utf-8", body, strlen(body));
    }
}

static void metrics_text_error(srv_conn *c, const char *status, const char *body)
{
    metrics_send(c, status, "text/plain; charset=utf-8", body, strlen(body));
}

/* The head buffer holds --metrics-head-max - 1 bytes: a head that fills
 * it is too large. */
static void metrics_alloc(srv_conn *c, uv_buf_t *buf)
{
    srv_ws *ws = c->ws;
    size_t most = SRV_METRICS_HEAD_MAX - 1;
    *buf = srv_conn_read_buf(&ws->raw, ws->rawlen, &ws->rawcap, ws->rawlen < most ? most - ws->rawlen : 1);
}

static void metrics_input(srv_conn *c)
{
    srv_ws *ws = c->ws;
    if (ws->responded || c->state == SRV_CONN_CLOSING) {
        ws->rawlen = 0;
        return;
    }
    ws_http_request rq;
    int rc = ws_http_parse((const char *)ws->raw, ws->rawlen, SRV_METRICS_HEAD_MAX - 1, &rq);
    if (rc > 0) { metrics_request(c, &rq); return; }
    /* NUL and other control bytes, bad tokens, not HTTP/1.x. */
    if (rc == WS_EMALFORMED) { metrics_text_error(c, "400 Bad Request", "not an HTTP request\n"); return; }
    if (rc == WS_ELIMIT || ws->rawlen >= SRV_METRICS_HEAD_MAX - 1)
        metrics_text_error(c, "431 Request Header Fields Too Large", "request head over 4096 bytes\n");
}

/* --metrics-timeout from accept bounds the request and the answer alike:
 * a peer that sends nothing, or never reads, is closed, without a word. */
static int metrics_timeout(srv_conn *c)
{
    srv_conn_hard_close(c);
    return 1;
}

static void metrics_refuse(srv_conn *c, int reason)
{
    char text[160];
    if (reason == SRV_REFUSE_DESCRIPTORS) snprintf(text, sizeof text, "server short of file descriptors\n");
    else snprintf(text, sizeof text, "too many metrics connections (limit %d)\n", c->lim->metrics_max_connections);
    metrics_text_error(c, "503 Service Unavailable", text);
}

static const srv_transport metrics_transport = {
    .alloc = metrics_alloc,
    .received = srv_ws_received,
    .input = metrics_input,
    .timeout = metrics_timeout,
    .refuse = metrics_refuse,
    .free = srv_ws_free,
    .keep_timer = 1,
    .quiet = 1,
    .label = " (metrics)",
};
