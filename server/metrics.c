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

/* One counter or gauge with its HELP and TYPE lines. Every value here is
 * a count or a size, never negative, so one unsigned format serves all. */
static void metric_line(sbuf *b, const char *type, const char *name, const char *help, unsigned long long v)
{
    sb_printf(b, "# HELP %s %s\n# TYPE %s %s\n%s %llu\n", name, help, name, type, name, v);
}
static void metric_counter(sbuf *b, const char *name, const char *help, unsigned long long v)
{
    metric_line(b, "counter", name, help, v);
}
static void metric_gauge(sbuf *b, const char *name, const char *help, unsigned long long v)
{
    metric_line(b, "gauge", name, help, v);
}

static void metrics_text(srv_server *srv, sbuf *b)
{
    const srv_metrics *m = &srv->metrics;
    int nshared = 0;
    for (srv_rig *r = srv->shared; r; r = r->next) nshared++;
    metric_gauge(b, "blush_connections", "Open client connections.", srv->nconns);
    metric_counter(b, "blush_connections_total", "Connections accepted.", m->connections_total);
    metric_gauge(b, "blush_subjects", "Subjects loaded.", srv->reg.n);
    metric_gauge(b, "blush_shared_instances", "Shared rig instances open.", nshared);
    metric_counter(b, "blush_frames_sent_total", "FRAME messages written.", m->frames_sent);
    metric_counter(b, "blush_frames_dropped_total",
                 "Unsent frames replaced by newer ones (latest wins).", m->frames_dropped);
    metric_counter(b, "blush_frames_computed_total",
                 "Frames evaluated and encoded (shared ones once).", m->frames_computed);
    metric_counter(b, "blush_bytes_sent_total", "Bytes written to clients.", m->bytes_sent);
    metric_counter(b, "blush_bytes_received_total", "Bytes read from clients.", m->bytes_received);
    metric_counter(b, "blush_http_requests_total", "HTTP requests on --http (files and upgrades).", m->http_requests);
    metric_counter(b, "blush_websocket_upgrades_total", "WebSocket connections opened on --http.", m->ws_upgrades);
    size_t queued = 0, rbufs = 0, pending = 0;
    int nstreams = 0;
    for (const srv_conn *c = srv->conns; c; c = c->next) {
        if (!c->closed) queued += uv_stream_get_write_queue_size(&c->h.stream);
        rbufs += c->rcap + (c->ws ? c->ws->rawcap : 0);
        nstreams += c->nstreams;
        for (int i = 0; i < c->nstreams; i++)
            if (c->streams[i]->pending) pending += c->streams[i]->pending->len;
    }
    metric_gauge(b, "blush_product_cache_bytes",
                 "Bytes of encoded frames kept for sharing (bound: --product-cache).", srv->cache_bytes);
    metric_gauge(b, "blush_product_cache_limit_bytes", "The --product-cache bound.", srv->lim.product_cache_max);
    metric_gauge(b, "blush_products", "Frame products cached or being computed.", srv->nproducts);
    metric_counter(b, "blush_product_cache_evictions_total",
                 "Products dropped to stay within a cache bound.", srv->cache_evictions);
    metric_gauge(b, "blush_jobs_inflight", "Frame and upload jobs queued or running.", srv->ninflight);
    metric_gauge(b, "blush_streams", "Subscriptions open.", nstreams);
    metric_gauge(b, "blush_pending_frame_bytes",
                 "Bytes of unsent frames held in stream slots (one per stream).", pending);
    metric_gauge(b, "blush_output_queued_bytes",
                 "Bytes queued for clients in user space (bound: --output-cap each).", queued);
    metric_gauge(b, "blush_read_buffer_bytes",
                 "Read buffers of client connections (bound: --max-payload each).", rbufs);
    metric_gauge(b, "blush_metrics_connections",
                 "Open --metrics connections (bound: --metrics-max-connections).", srv->nmconns);
    sb_printf(b, "# HELP blush_refused_total Connections refused at accept, by reason.\n# TYPE blush_refused_total counter\n"
                 "blush_refused_total{listener=\"metrics\"} %llu\nblush_refused_total{listener=\"descriptors\"} %llu\n",
              (unsigned long long)srv->metrics_refused, (unsigned long long)srv->fd_refused);
    sb_printf(b, "# HELP blush_errors_total ERROR replies by protocol code.\n# TYPE blush_errors_total counter\n");
    for (int code = 1; code <= WIRE_CODE_INTERNAL; code++)
        sb_printf(b, "blush_errors_total{code=\"%s\"} %llu\n", wire_code_name(code),
                  (unsigned long long)m->errors[code]);
    metric_counter(b, "blush_states_sent_total", "STATE messages written (content 4).", m->states_sent);
    metric_counter(b, "blush_livelink_applied_total", "Live Link Face datagrams applied to the rig.", m->ll_applied);
    sb_printf(b, "# HELP blush_livelink_dropped_total Live Link Face datagrams dropped, by reason.\n"
                 "# TYPE blush_livelink_dropped_total counter\n");
    for (int i = 0; i < SRV_LL_NREASONS; i++)
        sb_printf(b, "blush_livelink_dropped_total{reason=\"%s\"} %llu\n", srv_ll_reason_label(i),
                  (unsigned long long)m->ll_dropped[i]);
    metric_counter(b, "blush_frames_rendered_total",
                 "Rendered frames (content 3) that ran the GL pipeline.", m->frames_rendered);
    metric_counter(b, "blush_render_reused_total",
                 "Rendered frames the renderer's frame cache answered (no GL).", m->render_reused);
    metric_counter(b, "blush_render_prefetched_total",
                 "Rendered frames started while the previous one was encoded.", m->render_prefetched);
    /* Where a rendered frame's time goes: render (GL work and the readback
     * issued), readback (fence wait and copy out), encode. */
    const struct { const char *stage; double sum, max; uint64_t n; } stg[] = {
        { "render", m->render_sum, m->render_max, m->render_count },
        { "readback", m->readback_sum, m->readback_max, m->render_count },
        { "encode", m->encode_sum, m->encode_max, m->encode_count },
    };
    sb_printf(b, "# HELP blush_render_stage_seconds Time of each step of a rendered frame.\n"
                 "# TYPE blush_render_stage_seconds summary\n");
    for (int i = 0; i < 3; i++)
        sb_printf(b, "blush_render_stage_seconds_sum{stage=\"%s\"} %.9f\n"
                     "blush_render_stage_seconds_count{stage=\"%s\"} %llu\n",
                  stg[i].stage, stg[i].sum, stg[i].stage, (unsigned long long)stg[i].n);
    sb_printf(b, "# HELP blush_render_stage_max_seconds Longest time of each step of a rendered frame.\n"
                 "# TYPE blush_render_stage_max_seconds gauge\n");
    for (int i = 0; i < 3; i++)
        sb_printf(b, "blush_render_stage_max_seconds{stage=\"%s\"} %.9f\n", stg[i].stage, stg[i].max);
    sb_printf(b, "# HELP blush_eval_seconds Evaluation plus encoding time of one frame.\n"
                 "# TYPE blush_eval_seconds histogram\n");
    for (int i = 0; i < SRV_HIST_BUCKETS; i++)
        sb_printf(b, "blush_eval_seconds_bucket{le=\"%g\"} %llu\n", srv_hist_bounds[i],
                  (unsigned long long)m->eval_buckets[i]);
    sb_printf(b, "blush_eval_seconds_bucket{le=\"+Inf\"} %llu\n", (unsigned long long)m->eval_count);
    sb_printf(b, "blush_eval_seconds_sum %.9f\nblush_eval_seconds_count %llu\n", m->eval_sum,
              (unsigned long long)m->eval_count);
    /* --bus (bus.c): its own lines. */
    char *bus = srv_bus_metrics_text(srv);
    if (bus) {
        sb_printf(b, "%s", bus);
        free(bus);
    }
    /* Per-stage frame latency (latency.h): sized first, then written. */
    size_t need = srv_latency_text(&m->lat, NULL, 0);
    char *lat = malloc(need + 1);
    if (lat) {
        srv_latency_text(&m->lat, lat, need + 1);
        sb_printf(b, "%s", lat);
        free(lat);
    }
}

/* The web layer's probe (web.h srv_web_probe). */
static char *metrics_body(void *ctx, size_t *len)
{
    sbuf b = { malloc(8192), 0, 8192 };
    metrics_text(ctx, &b);
    *len = b.n;
    return b.p;
}

static int metrics_healthy(void *ctx) { return !((srv_server *)ctx)->shutting_down; }

static int metrics_ready(void *ctx) { return metrics_healthy(ctx) && srv_bus_ready(ctx); }

static void metrics_conn_closing(srv_conn *c) { (void)c; }

static void metrics_conn_freed(srv_conn *c)
{
    srv_server *srv = c->srv;
    if (c->prev) c->prev->next = c->next;
    else srv->mconns = c->next;
    if (c->next) c->next->prev = c->prev;
    srv->nmconns--;
}

/* Never called: a --metrics connection speaks no v1. */
static int metrics_conn_message(srv_conn *c, const wire_msg *m, int rc)
{
    (void)m;
    (void)rc;
    srv_conn_close(c, 0, "v1 on --metrics");
    return 0;
}

static void metrics_conn_take_buffer(srv_conn *c, uint8_t *buf) { (void)c; free(buf); }

static const srv_conn_events metrics_conn_events = {
    .message = metrics_conn_message,
    .take_buffer = metrics_conn_take_buffer,
    .closing = metrics_conn_closing,
    .freed = metrics_conn_freed,
};

/* Refusals are logged, but a flood of them must not flood the log: the
 * first, then every 100th, each with the running count. */
static int log_refusal(uint64_t n) { return n == 1 || n % 100 == 0; }

/* Every --metrics connection is on srv->mconns, so shutdown can close
 * them all, and each has its timer from accept on, so a peer that sends
 * nothing (or never reads) is closed after metrics_timeout_ms instead of
 * holding a descriptor for good. */
static void metrics_accept(uv_stream_t *server, int status)
{
    srv_server *srv = server->data;
    if (status < 0) {
        srv->metrics_refused++;
        if (log_refusal(srv->metrics_refused))
            srv_log("metrics connection: accept failed: %s (%llu refused so far)", uv_strerror(status),
                    (unsigned long long)srv->metrics_refused);
        return;
    }
    srv_conn *c = calloc(1, sizeof *c);
    if (!c) return;
    c->srv = srv;
    c->ev = &metrics_conn_events;
    c->lim = &srv->lim;
    c->state = SRV_CONN_HANDSHAKE;
    if (srv_web_attach_metrics(&srv->web, c) < 0) { free(c); return; }
    if (srv_conn_init(c, srv->loop, 0) != 0) {
        c->ops->free(c);
        free(c);
        return;
    }
    c->next = srv->mconns;
    if (srv->mconns) srv->mconns->prev = c;
    srv->mconns = c;
    srv->nmconns++;
    if (uv_accept(server, &c->h.stream) != 0 || srv->shutting_down) { srv_conn_hard_close(c); return; }
    /* The answer to a refusal must reach the peer too, so the timer runs
     * from here on every path. */
    srv_conn_arm(c, srv->lim.metrics_timeout_ms);
    uv_os_fd_t fd = -1;
    uv_fileno(&c->h.handle, &fd);
    const char *why = NULL;
    int reason = 0;
    if (srv->nofile > 0 && (long)fd >= srv->nofile - 2L * srv->lim.fd_reserve) {
        why = "descriptors";
        reason = SRV_REFUSE_DESCRIPTORS;
    } else if (srv->nmconns > srv->lim.metrics_max_connections) {
        why = "connections";
        reason = SRV_REFUSE_CONNECTIONS;
    }
    if (why) {
        srv->metrics_refused++;
        if (log_refusal(srv->metrics_refused))
            srv_log("metrics connection refused: %d open (limit %d), fd %d of %ld (%s; %llu refused so far)",
                    srv->nmconns - 1, srv->lim.metrics_max_connections, (int)fd, srv->nofile, why,
                    (unsigned long long)srv->metrics_refused);
        c->ops->refuse(c, reason);
        return;
    }
    srv_conn_start_reading(c);
}

int srv_metrics_start(srv_server *srv, const char *hostport, char *err, size_t errlen)
{
    srv->web.probe = (srv_web_probe){ metrics_body, metrics_healthy, metrics_ready, srv };
    return srv_web_metrics_start(&srv->web, hostport, srv->cfg.metrics_port_file, metrics_accept, srv, err, errlen);
}

void srv_metrics_close(srv_server *srv)
{
    for (srv_conn *c = srv->mconns, *n; c; c = n) {
        n = c->next;
        srv_conn_hard_close(c);
    }
    srv_web_metrics_close(&srv->web);
}
