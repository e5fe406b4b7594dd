/* --metrics HOST:PORT: Prometheus text on GET /metrics and a liveness
 * answer on GET /healthz, served from the loop thread (the numbers are the
 * loop's own counters, so reading them needs no lock). */
#include <dirent.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#ifndef BLUSH_GIT_COMMIT
#define BLUSH_GIT_COMMIT "unknown"
#endif

#include "server.h"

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

/* The process collector every Prometheus client library has (same names,
 * same units), from getrusage and /proc: a scrape reads three small
 * in-memory files, nothing that waits on a disk. */
static void process_text(srv_server *srv, sbuf *b)
{
    struct rusage ru;
    if (getrusage(RUSAGE_SELF, &ru) == 0)
        sb_printf(b, "# HELP process_cpu_seconds_total Total user and system CPU time spent in seconds.\n"
                     "# TYPE process_cpu_seconds_total counter\nprocess_cpu_seconds_total %.6f\n",
                  (double)ru.ru_utime.tv_sec + 1e-6 * (double)ru.ru_utime.tv_usec + (double)ru.ru_stime.tv_sec +
                      1e-6 * (double)ru.ru_stime.tv_usec);
    FILE *f = fopen("/proc/self/statm", "r");
    unsigned long long size = 0, pages = 0;
    if (f) {
        if (fscanf(f, "%llu %llu", &size, &pages) == 2)
            metric_gauge(b, "process_resident_memory_bytes", "Resident memory size in bytes.",
                         pages * (unsigned long long)sysconf(_SC_PAGESIZE));
        fclose(f);
    }
    DIR *d = opendir("/proc/self/fd");
    if (d) {
        unsigned long long n = 0;
        struct dirent *e;
        while ((e = readdir(d)))
            if (e->d_name[0] != '.') n++;
        closedir(d);
        /* The listing's own descriptor is counted: one less. */
        metric_gauge(b, "process_open_fds", "Number of open file descriptors.", n ? n - 1 : 0);
    }
    if (srv->nofile > 0)
        metric_gauge(b, "process_max_fds", "Maximum number of open file descriptors.", (unsigned long long)srv->nofile);
    sb_printf(b, "# HELP process_start_time_seconds Start time of the process since unix epoch in seconds.\n"
                 "# TYPE process_start_time_seconds gauge\nprocess_start_time_seconds %.2f\n", srv->start_time);
    sb_printf(b, "# HELP blush_build_info The version and commit blushd was built from (always 1).\n"
                 "# TYPE blush_build_info gauge\nblush_build_info{version=\"%s\",commit=\"%s\"} 1\n",
              BLUSH_VERSION, BLUSH_GIT_COMMIT);
}

/* Subjects on disk, uploads and Live Link sources (counters.h). */
static void ops_text(srv_server *srv, sbuf *b)
{
    const srv_metrics *m = &srv->metrics;
    sb_printf(b, "# HELP blush_uploads_total UPLOAD_NEUTRAL requests finished, by result.\n"
                 "# TYPE blush_uploads_total counter\nblush_uploads_total{result=\"stored\"} %llu\n"
                 "blush_uploads_total{result=\"failed\"} %llu\n",
              (unsigned long long)m->uploads_ok, (unsigned long long)m->uploads_failed);
    metric_counter(b, "blush_uploads_unlike_skin_total",
                   "Stored uploads whose neutral did not look like skin in UV layout (logged warning).",
                   m->uploads_unlike_skin);
    sb_printf(b, "# HELP blush_reloads_total SIGHUP reloads of the subjects folder, by result.\n"
                 "# TYPE blush_reloads_total counter\nblush_reloads_total{result=\"done\"} %llu\n"
                 "blush_reloads_total{result=\"failed\"} %llu\n",
              (unsigned long long)m->reloads_ok, (unsigned long long)m->reloads_failed);
    metric_counter(b, "blush_subjects_skipped_total",
                   "Subject files that did not read at start-up or a reload.", m->subjects_skipped);
    metric_counter(b, "blush_subjects_kept_total",
                   "Skipped subject files whose loaded version went on serving.", m->subjects_kept);
    sb_printf(b, "# HELP blush_livelink_packets_total Live Link Face datagrams by source address (past %d "
                 "sources: \"other\"), applied or dropped.\n# TYPE blush_livelink_packets_total counter\n",
              SRV_LL_SOURCES);
    for (int i = 0; i <= SRV_LL_SOURCES; i++) {
        const srv_ll_source *s = &m->ll_sources[i];
        if (i >= m->ll_nsources && i < SRV_LL_SOURCES) continue;
        if (i == SRV_LL_SOURCES && !s->applied && !s->dropped) continue;
        const char *a = i == SRV_LL_SOURCES ? "other" : s->addr;
        sb_printf(b, "blush_livelink_packets_total{source=\"%s\",result=\"applied\"} %llu\n"
                     "blush_livelink_packets_total{source=\"%s\",result=\"dropped\"} %llu\n",
                  a, (unsigned long long)s->applied, a, (unsigned long long)s->dropped);
    }
    sb_printf(b, "# HELP blush_livelink_unknown_subject_total Live Link Face datagrams whose subject name no "
                 "--livelink-rig maps (not applied; past %d names: \"other\").\n"
                 "# TYPE blush_livelink_unknown_subject_total counter\n",
              SRV_LL_SOURCES);
    for (int i = 0; i <= SRV_LL_SOURCES; i++) {
        const srv_ll_unknown *u = &m->ll_unknown[i];
        if (i >= m->ll_nunknown && i < SRV_LL_SOURCES) continue;
        if (i == SRV_LL_SOURCES && !u->count) continue;
        sb_printf(b, "blush_livelink_unknown_subject_total{subject=\"%s\"} %llu\n",
                  i == SRV_LL_SOURCES ? "other" : u->name, (unsigned long long)u->count);
    }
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
    metric_counter(b, "blush_metrics_evicted_total",
                   "Idle --metrics connections closed at the cap to make room for a new one.", srv->metrics_evicted);
    sb_printf(b, "# HELP blush_refused_total Connections refused at accept, by reason.\n# TYPE blush_refused_total counter\n"
                 "blush_refused_total{listener=\"metrics\"} %llu\nblush_refused_total{listener=\"descriptors\"} %llu\n",
              (unsigned long long)srv->metrics_refused, (unsigned long long)srv->fd_refused);
    sb_printf(b, "# HELP blush_errors_total ERROR replies by protocol code.\n# TYPE blush_errors_total counter\n");
    for (int code = 1; code <= WIRE_CODE_INTERNAL; code++)
        sb_printf(b, "blush_errors_total{code=\"%s\"} %llu\n", wire_code_name(code),
                  (unsigned long long)m->errors[code]);
    metric_counter(b, "blush_states_sent_total", "STATE messages written (content 4).", m->states_sent);
    metric_counter(b, "blush_livelink_applied_total", "Live Link Face datagrams applied to the rig.", m->ll_applied);
    sb_printf(b, "# HELP blush_livelink_clamped_total Live Link Face curve values not applied as sent: "
                 "out of the curve's range (clamped) or not finite (the last value kept).\n"
                 "# TYPE blush_livelink_clamped_total counter\n"
                 "blush_livelink_clamped_total{reason=\"range\"} %llu\n"
                 "blush_livelink_clamped_total{reason=\"nonfinite\"} %llu\n",
              (unsigned long long)m->ll_clamped_range, (unsigned long long)m->ll_clamped_nonfinite);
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
    ops_text(srv, b);
    process_text(srv, b);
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

/* Connections not yet closing (a closed one stays on the list until its
 * close callbacks ran). */
static int open_metrics_conns(const srv_server *srv)
{
    int n = 0;
    for (const srv_conn *c = srv->mconns; c; c = c->next) n += !c->closed;
    return n;
}

/* At the cap, a new connection (a probe, a scrape) must not be the one
 * refused while idle ones that never sent a request hold every place: a
 * flood of them would make /healthz fail and a liveness probe restart a
 * healthy server. So the oldest connection that has not completed a
 * request goes instead: not answered yet, and no request bytes waiting in
 * its socket (those are a real request the loop has not read yet). Only
 * when every place is a request in progress is the new one refused.
 * Returns 1 when one was closed. */
static int evict_idle(srv_server *srv, srv_conn *fresh)
{
    srv_conn *oldest = NULL;
    /* The list is newest first: the last match is the oldest. */
    for (srv_conn *c = srv->mconns; c; c = c->next) {
        if (c == fresh || c->closed || !c->ws || c->ws->responded || c->state == SRV_CONN_CLOSING) continue;
        uv_os_fd_t fd = -1;
        if (uv_fileno(&c->h.handle, &fd) != 0) continue;
        char byte;
        ssize_t k = recv(fd, &byte, 1, MSG_PEEK | MSG_DONTWAIT);
        if (k > 0) continue;
        oldest = c;
    }
    if (!oldest) return 0;
    srv->metrics_evicted++;
    if (log_refusal(srv->metrics_evicted))
        srv_log("metrics connection: %d open at the limit; closed the oldest idle one to serve a new one "
                "(%llu closed so far)",
                srv->lim.metrics_max_connections, (unsigned long long)srv->metrics_evicted);
    srv_conn_hard_close(oldest);
    return 1;
}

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
    } else if (open_metrics_conns(srv) > srv->lim.metrics_max_connections && !evict_idle(srv, c)) {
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

/* The process's start as Unix seconds: boot time (/proc/stat btime) plus
 * the start in clock ticks after boot (/proc/self/stat field 22), as the
 * Prometheus clients compute it; now, where /proc cannot say. */
static double process_start_time(void)
{
    struct timespec now;
    clock_gettime(CLOCK_REALTIME, &now);
    double fallback = (double)now.tv_sec + 1e-9 * (double)now.tv_nsec;
    char buf[1024];
    FILE *f = fopen("/proc/self/stat", "r");
    if (!f) return fallback;
    size_t n = fread(buf, 1, sizeof buf - 1, f);
    fclose(f);
    buf[n] = 0;
    /* The command name (field 2) may hold spaces and parentheses: the
     * fields after it start behind its last ')'. */
    char *p = strrchr(buf, ')');
    if (!p) return fallback;
    unsigned long long start = 0;
    int field = 2;
    char *save = NULL;
    for (char *tok = strtok_r(p + 1, " ", &save); tok; tok = strtok_r(NULL, " ", &save))
        if (++field == 22) { start = strtoull(tok, NULL, 10); break; }
    unsigned long long btime = 0;
    f = fopen("/proc/stat", "r");
    if (f) {
        char line[256];
        while (fgets(line, sizeof line, f))
            if (sscanf(line, "btime %llu", &btime) == 1) break;
        fclose(f);
    }
    long hz = sysconf(_SC_CLK_TCK);
    if (!btime || field != 22 || hz <= 0) return fallback;
    return (double)btime + (double)start / (double)hz;
}

int srv_metrics_start(srv_server *srv, const char *hostport, char *err, size_t errlen)
{
    srv->start_time = process_start_time();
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
