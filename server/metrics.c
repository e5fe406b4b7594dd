/* --metrics HOST:PORT: Prometheus text on GET /metrics and a liveness
 * answer on GET /healthz, served from the loop thread (the numbers are the
 * loop's own counters, so reading them needs no lock). */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>

#include "server.h"

/* Evaluation plus encoding, seconds: from a small map's raw f32 frame to a
 * large JPEG. */
const double srv_hist_bounds[SRV_HIST_BUCKETS] = {
    0.0005, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0,
};

void srv_metrics_eval(srv_metrics *m, double seconds)
{
    m->eval_count++;
    m->eval_sum += seconds;
    for (int i = 0; i < SRV_HIST_BUCKETS; i++)
        if (seconds <= srv_hist_bounds[i]) m->eval_buckets[i]++;
}


/* One --metrics connection: one request, one response, then a close.
 * Every one is on srv->mconns, so shutdown can close them all, and each
 * has a timer, so a peer that sends nothing (or never reads) is closed
 * after metrics_timeout_ms instead of holding a descriptor for good. */
typedef struct srv_http_conn {
    uv_tcp_t tcp;
    uv_timer_t timer;
    srv_server *srv;
    struct srv_http_conn *next, *prev;
    int closes;            /* close callbacks still due (tcp, timer) */
    int closing;
    char buf[SRV_METRICS_HEAD_MAX];
    size_t len;
    int done;
    uv_write_t wreq;
    uv_shutdown_t sreq;
    char *out;
} http_conn;

static void http_closed(uv_handle_t *h)
{
    http_conn *hc = h->data;
    if (--hc->closes > 0) return;
    srv_server *srv = hc->srv;
    if (hc->prev) hc->prev->next = hc->next;
    else srv->mconns = hc->next;
    if (hc->next) hc->next->prev = hc->prev;
    srv->nmconns--;
    free(hc->out);
    free(hc);
}

static void http_close(http_conn *hc)
{
    if (hc->closing) return;
    hc->closing = 1;
    hc->closes = 2;
    uv_close((uv_handle_t *)&hc->tcp, http_closed);
    uv_close((uv_handle_t *)&hc->timer, http_closed);
}

static void http_timeout(uv_timer_t *t) { http_close(t->data); }

static void http_shut(uv_shutdown_t *r, int status) { (void)status; http_close(r->data); }

static void http_written(uv_write_t *w, int status)
{
    http_conn *hc = w->data;
    if (hc->closing) return;
    if (status < 0 || uv_shutdown(&hc->sreq, (uv_stream_t *)&hc->tcp, http_shut) != 0) http_close(hc);
}

typedef struct sbuf {
    char *p;
    size_t n, cap;
} sbuf;

static void sb_printf(sbuf *b, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static void sb_printf(sbuf *b, const char *fmt, ...)
{
    if (!b->p) return;
    for (;;) {
        va_list ap;
        va_start(ap, fmt);
        int k = vsnprintf(b->p + b->n, b->cap - b->n, fmt, ap);
        va_end(ap);
        if (k < 0) return;
        if ((size_t)k < b->cap - b->n) { b->n += (size_t)k; return; }
        char *np = realloc(b->p, b->cap * 2);
        if (!np) { free(b->p); b->p = NULL; return; }
        b->p = np;
        b->cap *= 2;
    }
}

static void metrics_text(srv_server *srv, sbuf *b)
{
    const srv_metrics *m = &srv->metrics;
    int nshared = 0;
    for (srv_rig *r = srv->shared; r; r = r->next) nshared++;
    sb_printf(b, "# HELP blush_connections Open client connections.\n# TYPE blush_connections gauge\n"
                 "blush_connections %d\n", srv->nconns);
    sb_printf(b, "# HELP blush_connections_total Connections accepted.\n# TYPE blush_connections_total counter\n"
                 "blush_connections_total %llu\n", (unsigned long long)m->connections_total);
    sb_printf(b, "# HELP blush_subjects Subjects loaded.\n# TYPE blush_subjects gauge\nblush_subjects %d\n",
              srv->nsubjects);
    sb_printf(b, "# HELP blush_shared_instances Shared rig instances open.\n# TYPE blush_shared_instances gauge\n"
                 "blush_shared_instances %d\n", nshared);
    sb_printf(b, "# HELP blush_frames_sent_total FRAME messages written.\n# TYPE blush_frames_sent_total counter\n"
                 "blush_frames_sent_total %llu\n", (unsigned long long)m->frames_sent);
    sb_printf(b, "# HELP blush_frames_dropped_total Unsent frames replaced by newer ones (latest wins).\n"
                 "# TYPE blush_frames_dropped_total counter\nblush_frames_dropped_total %llu\n",
              (unsigned long long)m->frames_dropped);
    sb_printf(b, "# HELP blush_frames_computed_total Frames evaluated and encoded (shared ones once).\n"
                 "# TYPE blush_frames_computed_total counter\nblush_frames_computed_total %llu\n",
              (unsigned long long)m->frames_computed);
    sb_printf(b, "# HELP blush_bytes_sent_total Bytes written to clients.\n# TYPE blush_bytes_sent_total counter\n"
                 "blush_bytes_sent_total %llu\n", (unsigned long long)m->bytes_sent);
    sb_printf(b, "# HELP blush_bytes_received_total Bytes read from clients.\n"
                 "# TYPE blush_bytes_received_total counter\nblush_bytes_received_total %llu\n",
              (unsigned long long)m->bytes_received);
    sb_printf(b, "# HELP blush_http_requests_total HTTP requests on --http (files and upgrades).\n"
                 "# TYPE blush_http_requests_total counter\nblush_http_requests_total %llu\n",
              (unsigned long long)m->http_requests);
    sb_printf(b, "# HELP blush_websocket_upgrades_total WebSocket connections opened on --http.\n"
                 "# TYPE blush_websocket_upgrades_total counter\nblush_websocket_upgrades_total %llu\n",
              (unsigned long long)m->ws_upgrades);
    size_t queued = 0, rbufs = 0, pending = 0;
    int nstreams = 0;
    for (const srv_conn *c = srv->conns; c; c = c->next) {
        if (!c->closed) queued += uv_stream_get_write_queue_size(&c->h.stream);
        rbufs += c->rcap + (c->ws ? c->ws->rawcap : 0);
        nstreams += c->nstreams;
        for (int i = 0; i < c->nstreams; i++)
            if (c->streams[i]->pending) pending += c->streams[i]->pending->len;
    }
    sb_printf(b, "# HELP blush_product_cache_bytes Bytes of encoded frames kept for sharing (bound: --product-cache).\n"
                 "# TYPE blush_product_cache_bytes gauge\nblush_product_cache_bytes %zu\n", srv->cache_bytes);
    sb_printf(b, "# HELP blush_product_cache_limit_bytes The --product-cache bound.\n"
                 "# TYPE blush_product_cache_limit_bytes gauge\nblush_product_cache_limit_bytes %zu\n",
              srv->lim.product_cache_max);
    sb_printf(b, "# HELP blush_products Frame products cached or being computed.\n# TYPE blush_products gauge\n"
                 "blush_products %d\n", srv->nproducts);
    sb_printf(b, "# HELP blush_product_cache_evictions_total Products dropped to stay within a cache bound.\n"
                 "# TYPE blush_product_cache_evictions_total counter\nblush_product_cache_evictions_total %llu\n",
              (unsigned long long)srv->cache_evictions);
    sb_printf(b, "# HELP blush_jobs_inflight Frame and upload jobs queued or running.\n# TYPE blush_jobs_inflight gauge\n"
                 "blush_jobs_inflight %d\n", srv->ninflight);
    sb_printf(b, "# HELP blush_streams Subscriptions open.\n# TYPE blush_streams gauge\nblush_streams %d\n", nstreams);
    sb_printf(b, "# HELP blush_pending_frame_bytes Bytes of unsent frames held in stream slots (one per stream).\n"
                 "# TYPE blush_pending_frame_bytes gauge\nblush_pending_frame_bytes %zu\n", pending);
    sb_printf(b, "# HELP blush_output_queued_bytes Bytes queued for clients in user space (bound: --output-cap each).\n"
                 "# TYPE blush_output_queued_bytes gauge\nblush_output_queued_bytes %zu\n", queued);
    sb_printf(b, "# HELP blush_read_buffer_bytes Read buffers of client connections (bound: --max-payload each).\n"
                 "# TYPE blush_read_buffer_bytes gauge\nblush_read_buffer_bytes %zu\n", rbufs);
    sb_printf(b, "# HELP blush_metrics_connections Open --metrics connections (bound: --metrics-max-connections).\n"
                 "# TYPE blush_metrics_connections gauge\nblush_metrics_connections %d\n", srv->nmconns);
    sb_printf(b, "# HELP blush_refused_total Connections refused at accept, by reason.\n# TYPE blush_refused_total counter\n"
                 "blush_refused_total{listener=\"metrics\"} %llu\nblush_refused_total{listener=\"descriptors\"} %llu\n",
              (unsigned long long)srv->metrics_refused, (unsigned long long)srv->fd_refused);
    sb_printf(b, "# HELP blush_errors_total ERROR replies by protocol code.\n# TYPE blush_errors_total counter\n");
    for (int code = 1; code <= WIRE_CODE_INTERNAL; code++)
        sb_printf(b, "blush_errors_total{code=\"%s\"} %llu\n", wire_code_name(code),
                  (unsigned long long)m->errors[code]);
    sb_printf(b, "# HELP blush_states_sent_total STATE messages written (content 4).\n"
                 "# TYPE blush_states_sent_total counter\nblush_states_sent_total %llu\n",
              (unsigned long long)m->states_sent);
    sb_printf(b, "# HELP blush_livelink_applied_total Live Link Face datagrams applied to the rig.\n"
                 "# TYPE blush_livelink_applied_total counter\nblush_livelink_applied_total %llu\n",
              (unsigned long long)m->ll_applied);
    sb_printf(b, "# HELP blush_livelink_dropped_total Live Link Face datagrams dropped, by reason.\n"
                 "# TYPE blush_livelink_dropped_total counter\n");
    for (int i = 0; i < SRV_LL_NREASONS; i++)
        sb_printf(b, "blush_livelink_dropped_total{reason=\"%s\"} %llu\n", srv_ll_reason_label(i),
                  (unsigned long long)m->ll_dropped[i]);
    sb_printf(b, "# HELP blush_eval_seconds Evaluation plus encoding time of one frame.\n"
                 "# TYPE blush_eval_seconds histogram\n");
    for (int i = 0; i < SRV_HIST_BUCKETS; i++)
        sb_printf(b, "blush_eval_seconds_bucket{le=\"%g\"} %llu\n", srv_hist_bounds[i],
                  (unsigned long long)m->eval_buckets[i]);
    sb_printf(b, "blush_eval_seconds_bucket{le=\"+Inf\"} %llu\n", (unsigned long long)m->eval_count);
    sb_printf(b, "blush_eval_seconds_sum %.9f\nblush_eval_seconds_count %llu\n", m->eval_sum,
              (unsigned long long)m->eval_count);
    /* Per-stage frame latency (latency.h): sized first, then written. */
    size_t need = srv_latency_text(&m->lat, NULL, 0);
    char *lat = malloc(need + 1);
    if (lat) {
        srv_latency_text(&m->lat, lat, need + 1);
        sb_printf(b, "%s", lat);
        free(lat);
    }
}

static void http_send(http_conn *hc, const char *status, const char *type, sbuf body);

static int view_is(ws_view v, const char *lit) { return v.len == strlen(lit) && !memcmp(v.ptr, lit, v.len); }

/* The request head, parsed by the one HTTP parser (wire.h ws_http_parse,
 * shared with --http): GET /metrics[?...], GET /healthz, else 404. */
static void http_respond(http_conn *hc, const ws_http_request *rq)
{
    hc->done = 1;
    uv_read_stop((uv_stream_t *)&hc->tcp);
    const char *status = "200 OK", *type = "text/plain; version=0.0.4; charset=utf-8";
    sbuf body = { malloc(8192), 0, 8192 };
    if (!body.p) { http_close(hc); return; }
    int get = view_is(rq->method, "GET");
    ws_view path = rq->target;
    const char *q = memchr(path.ptr, '?', path.len);
    if (q && view_is((ws_view){ path.ptr, (size_t)(q - path.ptr) }, "/metrics")) path.len = (size_t)(q - path.ptr);
    if (get && view_is(path, "/metrics")) {
        metrics_text(hc->srv, &body);
    } else if (get && view_is(rq->target, "/healthz")) {
        type = "text/plain; charset=utf-8";
        sb_printf(&body, hc->srv->shutting_down ? "shutting down\n" : "ok\n");
        if (hc->srv->shutting_down) status = "503 Service Unavailable";
    } else {
        status = "404 Not Found";
        type = "text/plain; charset=utf-8";
        sb_printf(&body, "try /metrics or /healthz\n");
    }
    http_send(hc, status, type, body);
}

/* Queues the response (taking body) and closes after it is written. */
static void http_send(http_conn *hc, const char *status, const char *type, sbuf body)
{
    if (!body.p) { http_close(hc); return; }
    sbuf out = { malloc(body.n + 256), 0, body.n + 256 };
    sb_printf(&out, "HTTP/1.1 %s\r\nContent-Type: %s\r\nContent-Length: %zu\r\nConnection: close\r\n\r\n",
              status, type, body.n);
    if (out.p) {
        if (out.cap - out.n < body.n + 1) {
            char *np = realloc(out.p, out.n + body.n + 1);
            if (!np) { free(out.p); out.p = NULL; }
            else { out.p = np; out.cap = out.n + body.n + 1; }
        }
    }
    if (!out.p) { free(body.p); http_close(hc); return; }
    memcpy(out.p + out.n, body.p, body.n);
    out.n += body.n;
    free(body.p);
    hc->out = out.p;
    uv_buf_t b = uv_buf_init(out.p, (unsigned)out.n);
    hc->wreq.data = hc;
    hc->sreq.data = hc;
    if (uv_write(&hc->wreq, (uv_stream_t *)&hc->tcp, &b, 1, http_written) != 0) http_close(hc);
}

/* A short error answer; the connection closes after it. */
static void http_refuse(http_conn *hc, const char *status, const char *text)
{
    hc->done = 1;
    uv_read_stop((uv_stream_t *)&hc->tcp);
    sbuf body = { malloc(256), 0, 256 };
    sb_printf(&body, "%s", text);
    http_send(hc, status, "text/plain; charset=utf-8", body);
}

static void http_alloc(uv_handle_t *h, size_t s, uv_buf_t *b)
{
    (void)s;
    http_conn *hc = h->data;
    *b = uv_buf_init(hc->buf + hc->len, (unsigned)(SRV_METRICS_HEAD_MAX - 1 - hc->len));
}

static void http_read(uv_stream_t *s, ssize_t n, const uv_buf_t *b)
{
    (void)b;
    http_conn *hc = s->data;
    if (hc->done) return;
    if (n < 0) { http_close(hc); return; }
    hc->len += (size_t)n;
    hc->buf[hc->len] = 0;
    ws_http_request rq;
    int rc = ws_http_parse(hc->buf, hc->len, SRV_METRICS_HEAD_MAX - 1, &rq);
    if (rc > 0) { http_respond(hc, &rq); return; }
    /* NUL and other control bytes, bad tokens, not HTTP/1.x. */
    if (rc == WS_EMALFORMED) { http_refuse(hc, "400 Bad Request", "not an HTTP request\n"); return; }
    if (rc == WS_ELIMIT || hc->len >= SRV_METRICS_HEAD_MAX - 1)
        http_refuse(hc, "431 Request Header Fields Too Large", "request head over 4096 bytes\n");
}

/* Refusals are logged, but a flood of them must not flood the log: the
 * first, then every 100th, each with the running count. */
static int log_refusal(uint64_t n) { return n == 1 || n % 100 == 0; }

static void http_accept(uv_stream_t *server, int status)
{
    srv_server *srv = server->data;
    if (status < 0) {
        srv->metrics_refused++;
        if (log_refusal(srv->metrics_refused))
            srv_log("metrics connection: accept failed: %s (%llu refused so far)", uv_strerror(status),
                    (unsigned long long)srv->metrics_refused);
        return;
    }
    http_conn *hc = calloc(1, sizeof *hc);
    if (!hc) return;
    hc->srv = srv;
    uv_tcp_init(srv->loop, &hc->tcp);
    uv_timer_init(srv->loop, &hc->timer);
    hc->tcp.data = hc;
    hc->timer.data = hc;
    hc->next = srv->mconns;
    if (srv->mconns) srv->mconns->prev = hc;
    srv->mconns = hc;
    srv->nmconns++;
    if (uv_accept(server, (uv_stream_t *)&hc->tcp) != 0 || srv->shutting_down) { http_close(hc); return; }
    /* The answer to a refusal must reach the peer too, so the timer runs
     * from here on every path. */
    uv_timer_start(&hc->timer, http_timeout, (uint64_t)srv->lim.metrics_timeout_ms, 0);
    uv_os_fd_t fd = -1;
    uv_fileno((uv_handle_t *)&hc->tcp, &fd);
    const char *why = NULL;
    char text[160];
    if (srv->nofile > 0 && (long)fd >= srv->nofile - 2L * srv->lim.fd_reserve) {
        why = "descriptors";
        snprintf(text, sizeof text, "server short of file descriptors\n");
    } else if (srv->nmconns > srv->lim.metrics_max_connections) {
        why = "connections";
        snprintf(text, sizeof text, "too many metrics connections (limit %d)\n", srv->lim.metrics_max_connections);
    }
    if (why) {
        srv->metrics_refused++;
        if (log_refusal(srv->metrics_refused))
            srv_log("metrics connection refused: %d open (limit %d), fd %d of %ld (%s; %llu refused so far)",
                    srv->nmconns - 1, srv->lim.metrics_max_connections, (int)fd, srv->nofile, why,
                    (unsigned long long)srv->metrics_refused);
        http_refuse(hc, "503 Service Unavailable", text);
        return;
    }
    uv_read_start((uv_stream_t *)&hc->tcp, http_alloc, http_read);
}

int srv_metrics_start(srv_server *srv, const char *hostport, char *err, size_t errlen)
{
    struct sockaddr_storage ss;
    int loop = 0;
    if (srv_parse_hostport(hostport, &ss, &loop) < 0) {
        snprintf(err, errlen, "--metrics %s: expected HOST:PORT", hostport);
        return SRV_EUSAGE;
    }
    uv_tcp_init(srv->loop, &srv->metrics_listener);
    srv->metrics_listener.data = srv;
    srv->metrics_on = 1;
    int rc = uv_tcp_bind(&srv->metrics_listener, (struct sockaddr *)&ss, 0);
    if (rc == 0) rc = uv_listen((uv_stream_t *)&srv->metrics_listener, SRV_METRICS_LISTEN_BACKLOG, http_accept);
    if (rc != 0) {
        snprintf(err, errlen, "cannot serve metrics on %s: %s", hostport, uv_strerror(rc));
        return SRV_EFAIL;
    }
    int port = srv_bound_port(&srv->metrics_listener);
    if (srv->cfg.metrics_port_file && srv_write_port_file(srv->cfg.metrics_port_file, port, err, errlen) < 0)
        return SRV_EFAIL;
    srv_log("metrics on http://%s/metrics (port %d)", hostport, port);
    return 0;
}

static void noop(uv_handle_t *h) { (void)h; }

void srv_metrics_close(srv_server *srv)
{
    for (http_conn *hc = srv->mconns; hc; hc = hc->next) http_close(hc);
    if (!srv->metrics_on) return;
    srv->metrics_on = 0;
    uv_close((uv_handle_t *)&srv->metrics_listener, noop);
}
