/* blushd's server layer: listeners, accept, signals, reload, start and
 * shutdown. A connection's bytes are the conn layer's (conn.c, http.c),
 * what its messages mean the session's: this file makes the connection,
 * sets its transport and events, and keeps the list of them. Everything
 * here runs on the loop thread; see streams.h for the threading rules.
 */
#include <arpa/inet.h>
#include <errno.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include "frame_send.h"
#include "llcurves.h"
#include "server.h"

/* The server's own part: handles only this file touches. srv first, so
 * a callback's srv_server is its daemon. */
typedef struct srv_daemon {
    srv_server srv;
    int is_pipe;
    union {
        uv_handle_t handle;
        uv_stream_t stream;
        uv_tcp_t tcp;
        uv_pipe_t pipe;
    } listener;
    int listening;
    uv_signal_t sig_hup, sig_term, sig_int;
    int reloading;
    int signals_on;
    uv_timer_t drain_timer;
    int drain_on;
} srv_daemon;

static void maybe_finish_shutdown(srv_daemon *d);

/* ------------------------------------------------------------------ */
/* The connections' events                                             */

static void conn_freed(srv_conn *c)
{
    srv_server *srv = c->srv;
    srv_session_free(c);
    if (c->prev) c->prev->next = c->next;
    else srv->conns = c->next;
    if (c->next) c->next->prev = c->prev;
    srv->nconns--;
    maybe_finish_shutdown((srv_daemon *)srv);
}

static const srv_conn_events conn_events = {
    .message = srv_session_handle,
    .take_buffer = srv_session_take_buffer,
    .closing = srv_stream_free_all,
    .freed = conn_freed,
};

/* ------------------------------------------------------------------ */
/* Accepting                                                           */

static void set_socket_options(srv_server *srv, srv_conn *c)
{
    if (c->h.handle.type != UV_TCP) return;
    uv_tcp_nodelay(&c->h.tcp, 1);
    uv_os_fd_t fd;
    if (uv_fileno(&c->h.handle, &fd) != 0) return;
    int v = srv->lim.notsent_lowat;
#ifdef TCP_NOTSENT_LOWAT
    if (setsockopt(fd, IPPROTO_TCP, TCP_NOTSENT_LOWAT, &v, sizeof v) == 0) { c->lowat = v; return; }
#endif
    /* Without TCP_NOTSENT_LOWAT a small send buffer bounds stale bytes. */
    v *= 4;
    setsockopt(fd, SOL_SOCKET, SO_SNDBUF, &v, sizeof v);
}

static void peer_name(srv_conn *c)
{
    snprintf(c->peer, sizeof c->peer, "local");
    if (c->h.handle.type != UV_TCP) return;
    struct sockaddr_storage ss;
    int len = sizeof ss;
    if (uv_tcp_getpeername(&c->h.tcp, (struct sockaddr *)&ss, &len) != 0) return;
    char ip[48];
    if (ss.ss_family == AF_INET) {
        struct sockaddr_in *a = (struct sockaddr_in *)&ss;
        uv_ip4_name(a, ip, sizeof ip);
        snprintf(c->peer, sizeof c->peer, "%s:%d", ip, ntohs(a->sin_port));
    } else if (ss.ss_family == AF_INET6) {
        struct sockaddr_in6 *a = (struct sockaddr_in6 *)&ss;
        uv_ip6_name(a, ip, sizeof ip);
        snprintf(c->peer, sizeof c->peer, "[%s]:%d", ip, ntohs(a->sin6_port));
    }
}

static void on_connection(uv_stream_t *server, int status)
{
    srv_daemon *d = server->data;
    srv_server *srv = &d->srv;
    if (status < 0) {
        /* libuv has already accepted and closed the connection it could not
         * keep (EMFILE); the descriptor reserve below makes this rare. */
        srv->fd_refused++;
        srv_log("accept: %s (%llu refused for descriptors so far)", uv_strerror(status),
                (unsigned long long)srv->fd_refused);
        return;
    }
    srv_conn *c = calloc(1, sizeof *c);
    if (!c) return;
    c->srv = srv;
    c->ops = &srv_tcp_transport;
    c->ev = &conn_events;
    c->lim = &srv->lim;
    c->metrics = &srv->metrics;
    c->id = ++srv->next_conn_id;
    c->state = SRV_CONN_HANDSHAKE;
    c->next_handle = 1;
    c->next_stream = 1;
    int web = server == (uv_stream_t *)&srv->web.listener;
    if (web && srv_web_attach(&srv->web, c) < 0) { free(c); return; }
    if (srv_conn_init(c, srv->loop, d->is_pipe && !web) != 0) {
        if (c->ops->free) c->ops->free(c);
        free(c);
        return;
    }
    c->next = srv->conns;
    if (srv->conns) srv->conns->prev = c;
    srv->conns = c;
    srv->nconns++;
    if (uv_accept(server, &c->h.stream) != 0) {
        srv_conn_hard_close(c);
        return;
    }
    srv->metrics.connections_total++;
    peer_name(c);
    set_socket_options(srv, c);
    if (srv->shutting_down) { srv_conn_hard_close(c); return; }
    uv_os_fd_t fd = -1;
    uv_fileno(&c->h.handle, &fd);
    /* Descriptors are allocated lowest first, so this one's number is how
     * many are open: past nofile - fd_reserve the peer is refused with
     * bytes it can read while the reserve still lets us log and answer. */
    if (srv->nofile > 0 && (long)fd >= srv->nofile - srv->lim.fd_reserve) {
        srv->fd_refused++;
        srv_log("conn %llu from %s: refused, fd %d is within the reserve of %d descriptors below the limit %ld",
                (unsigned long long)c->id, c->peer, (int)fd, srv->lim.fd_reserve, srv->nofile);
        c->ops->refuse(c, SRV_REFUSE_DESCRIPTORS);
        return;
    }
    if (srv->nconns > srv->lim.max_connections) {
        srv_log("conn %llu from %s: refused, %d connections is the limit", (unsigned long long)c->id,
                c->peer, srv->lim.max_connections);
        c->ops->refuse(c, SRV_REFUSE_CONNECTIONS);
        return;
    }
    srv_log("conn %llu: accepted from %s%s", (unsigned long long)c->id, c->peer, c->ops->label);
    srv_conn_start(c);
}

/* ------------------------------------------------------------------ */
/* Addresses                                                           */


static int start_listener(srv_daemon *d, char *err, size_t errlen)
{
    srv_server *srv = &d->srv;
    const char *l = srv->cfg.listen ? srv->cfg.listen : "127.0.0.1:7421";
    int rc;
    if (!strncmp(l, "unix:", 5)) {
        d->is_pipe = 1;
        const char *path = l + 5;
        if (!*path) { snprintf(err, errlen, "--listen %s: empty socket path", l); return SRV_EUSAGE; }
        uv_pipe_init(srv->loop, &d->listener.pipe, 0);
        d->listener.handle.data = d;
        unlink(path); /* a stale socket from an earlier run */
        rc = uv_pipe_bind(&d->listener.pipe, path);
    } else {
        struct sockaddr_storage ss;
        int loop = 0;
        if (srv_parse_hostport(l, &ss, &loop) < 0) {
            snprintf(err, errlen, "--listen %s: expected HOST:PORT (IPv4, [IPv6] or localhost) or unix:PATH", l);
            return SRV_EUSAGE;
        }
        if (!loop && !srv->have_tokens) {
            snprintf(err, errlen, "--listen %s: without --tokens the server listens on loopback only", l);
            return SRV_EUSAGE;
        }
        uv_tcp_init(srv->loop, &d->listener.tcp);
        d->listener.handle.data = d;
        rc = uv_tcp_bind(&d->listener.tcp, (struct sockaddr *)&ss, 0);
    }
    if (rc == 0) rc = uv_listen(&d->listener.stream, SRV_LISTEN_BACKLOG, on_connection);
    d->listening = 1;
    if (rc != 0) {
        snprintf(err, errlen, "cannot listen on %s: %s", l, uv_strerror(rc));
        return SRV_EFAIL;
    }
    int port = d->is_pipe ? 0 : srv_bound_port(&d->listener.tcp);
    if (srv->cfg.port_file && srv_write_port_file(srv->cfg.port_file, port, err, errlen) < 0) return SRV_EFAIL;
    if (d->is_pipe) srv_log("listening on %s", l);
    else srv_log("listening on port %d (%s)", port, l);
    if (d->is_pipe) snprintf(srv->web.protocol_port, sizeof srv->web.protocol_port, "%s", l);
    else snprintf(srv->web.protocol_port, sizeof srv->web.protocol_port, "%d", port);
    return 0;
}



/* ------------------------------------------------------------------ */
/* Signals, reload, shutdown                                           */

static void noop_close(uv_handle_t *h) { (void)h; }

static void maybe_finish_shutdown(srv_daemon *d)
{
    srv_server *srv = &d->srv;
    if (!srv->shutting_down || srv->nconns > 0 || srv->shutting_down == 2) return;
    srv->shutting_down = 2;
    if (d->drain_on) { d->drain_on = 0; uv_close((uv_handle_t *)&d->drain_timer, noop_close); }
    /* Jobs still running finish (an upload stays durable); then nothing is
     * left on the loop and uv_run returns. */
    srv_jobs_stop(&srv->jobs);
    srv_deadlines_close(&srv->deadlines);
    uv_close((uv_handle_t *)&srv->jobs.async, noop_close);
    uv_close((uv_handle_t *)&d->sig_hup, noop_close);
    uv_close((uv_handle_t *)&d->sig_term, noop_close);
    uv_close((uv_handle_t *)&d->sig_int, noop_close);
}

/* The drain is bounded: whatever has not flushed by now is closed hard. */
static void on_drain_timer(uv_timer_t *t)
{
    srv_server *srv = t->data;
    srv_log("shutdown: %d connections still open after %d ms; closing them", srv->nconns,
            srv->lim.shutdown_drain_ms);
    for (srv_conn *c = srv->conns, *n; c; c = n) {
        n = c->next;
        srv_conn_hard_close(c);
    }
}

static void begin_shutdown(srv_daemon *d, const char *why)
{
    srv_server *srv = &d->srv;
    if (srv->shutting_down) return;
    srv->shutting_down = 1;
    srv_log("shutting down (%s)", why);
    if (d->listening) { uv_close(&d->listener.handle, noop_close); d->listening = 0; }
    srv_metrics_close(srv);
    srv_web_close(&srv->web);
    srv_livelink_close(srv);
    srv_bus_close(srv);
    if (uv_timer_init(srv->loop, &d->drain_timer) == 0) {
        d->drain_on = 1;
        d->drain_timer.data = srv;
        uv_timer_start(&d->drain_timer, on_drain_timer, (uint64_t)srv->lim.shutdown_drain_ms, 0);
    }
    for (srv_conn *c = srv->conns, *n; c; c = n) {
        n = c->next;
        if (c->ops->going_away) c->ops->going_away(c);
        srv_conn_close(c, 1, "server shutting down");
    }
    maybe_finish_shutdown(d);
}

/* SIGHUP: the subjects folder (and the tokens file) read again on a job
 * thread; the loop swaps the results in. */
typedef struct reload_job {
    srv_job job;                /* ctx: the srv_daemon */
    char dir[4096];
    char tokens_path[4096];     /* "" without --tokens */
    int stale_s;
    int rc, tokens_rc;
    char err[RIG_ERRMSG_MAX + 64];
    rig_subject **loaded;
    int nloaded;
    srv_skipped skipped;        /* files that exist but did not read */
    srv_tokens tokens;
    /* --curve-map, reread with the subjects (llcurves.h) */
    char curve_map[4096];       /* "" without --curve-map */
    int curve_map_rc;
    srv_curve_map map;
    char curve_map_err[600];
} reload_job;

static void reload_free(reload_job *j)
{
    if (j->loaded) {
        for (int i = 0; i < j->nloaded; i++) rig_subject_free(j->loaded[i]);
        free(j->loaded);
    }
    srv_tokens_free(&j->tokens);
    srv_skipped_free(&j->skipped);
    free(j);
}

static void reload_work(srv_job *job, srv_worker *w)
{
    (void)w;
    reload_job *j = (reload_job *)job;
    j->rc = srv_load_subjects(j->dir, j->stale_s, &j->loaded, &j->nloaded, &j->skipped, j->err, sizeof j->err);
    if (j->tokens_path[0]) j->tokens_rc = srv_tokens_load(j->tokens_path, &j->tokens, j->err, sizeof j->err);
    if (j->curve_map[0])
        j->curve_map_rc = srv_curve_map_load(j->curve_map, &j->map, j->curve_map_err, sizeof j->curve_map_err);
}

static void reload_done(srv_job *base)
{
    reload_job *job = (reload_job *)base;
    srv_daemon *d = job->job.ctx;
    srv_server *srv = &d->srv;
    d->reloading = 0;
    /* The curve map stands on its own: a bad one keeps the one in use,
     * whatever the subjects did. */
    if (job->curve_map[0] && !atomic_load(&base->cancel)) {
        if (job->curve_map_rc == 0) {
            srv_livelink_set_curve_map(srv, &job->map);
            srv_log("reloaded --curve-map %s (%d curves remapped)", job->curve_map, job->map.rows);
        } else {
            srv_log("--curve-map not reloaded, keeping the one in use: %s", job->curve_map_err);
        }
    }
    if (job->rc < 0 || atomic_load(&base->cancel)) {
        srv->metrics.reloads_failed++;
        srv_log("reload failed: %s; keeping %d subjects", job->err, srv->reg.n);
    } else {
        /* --bus: a subject gone from the folder (neither loaded nor kept
         * at its loaded version because its file does not read now) is
         * announced, so the other replicas drop it too (bus.c). */
        for (int i = 0; srv->bus && i < srv->reg.n; i++) {
            const char *name = srv->reg.items[i]->s->name;
            int stays = 0;
            for (int k = 0; k < job->nloaded && !stays; k++) stays = !strcmp(job->loaded[k]->name, name);
            for (int k = 0; k < job->skipped.n && !stays; k++) stays = !strcmp(job->skipped.items[k].name, name);
            if (!stays) srv_bus_subject_changed(srv, name, SRV_BUSMSG_REMOVED);
        }
        int nsk = job->skipped.n;
        int *kept = nsk ? calloc((size_t)nsk, sizeof *kept) : NULL;
        int nkept = srv_subjects_reload(&srv->reg, job->loaded, job->nloaded, &job->skipped, kept);
        free(job->loaded);
        job->loaded = NULL;
        job->nloaded = 0;
        srv->metrics.reloads_ok++;
        srv->metrics.subjects_skipped += (uint64_t)nsk;
        srv->metrics.subjects_kept += (uint64_t)nkept;
        for (int i = 0; kept && i < nsk; i++)
            if (kept[i])
                srv_log("reload: refused the new %s.exr (%s); still serving the loaded \"%s\" until the file "
                        "reads cleanly",
                        job->skipped.items[i].name, job->skipped.items[i].why, job->skipped.items[i].name);
        free(kept);
        if (nkept) srv_log("reloaded %d subjects (%d kept at their loaded version)", srv->reg.n, nkept);
        else srv_log("reloaded %d subjects", srv->reg.n);
        if (job->tokens_path[0]) {
            if (job->tokens_rc == 0) {
                srv_tokens_free(&srv->tokens);
                srv->tokens = job->tokens;
                memset(&job->tokens, 0, sizeof job->tokens);
                srv_log("reloaded %d tokens", srv->tokens.n);
            } else {
                srv_log("tokens not reloaded: %s", job->err);
            }
        }
    }
    reload_free(job);
}

static void reload_cancelled(srv_job *base, const char *why)
{
    reload_job *job = (reload_job *)base;
    job->rc = -1;
    snprintf(job->err, sizeof job->err, "%s", why);
    reload_done(base);
}

static void on_signal(uv_signal_t *s, int signum)
{
    srv_daemon *d = s->data;
    srv_server *srv = &d->srv;
    if (signum == SIGHUP) {
        if (d->reloading || srv->shutting_down) return;
        reload_job *j = calloc(1, sizeof *j);
        if (!j) return;
        srv_job_init(&j->job, SRV_LANE_CPU, reload_work, reload_done, reload_cancelled, d);
        snprintf(j->dir, sizeof j->dir, "%s", srv->cfg.subjects_dir);
        j->stale_s = srv->lim.stale_upload_s;
        if (srv->cfg.tokens_path) snprintf(j->tokens_path, sizeof j->tokens_path, "%s", srv->cfg.tokens_path);
        if (srv->cfg.curve_map && srv->livelink)
            snprintf(j->curve_map, sizeof j->curve_map, "%s", srv->cfg.curve_map);
        d->reloading = 1;
        srv_log("SIGHUP: reloading subjects");
        srv_jobs_submit(&srv->jobs, &j->job);
        return;
    }
    begin_shutdown(d, signum == SIGTERM ? "SIGTERM" : "SIGINT");
}

/* ------------------------------------------------------------------ */
/* Entry point                                                         */

/* Without --tokens only loopback is allowed, for --http as for --listen,
 * and every address must parse (the listeners themselves check again;
 * this only moves the refusal before any "listening" line). */
static int check_addresses(const srv_server *srv, char *err, size_t errlen)
{
    const char *l = srv->cfg.listen ? srv->cfg.listen : "127.0.0.1:7421";
    struct sockaddr_storage ss;
    int loop = 1;
    const struct { const char *opt, *addr, *or_else; } addrs[] = {
        { "--listen", strncmp(l, "unix:", 5) ? l : NULL, " or unix:PATH" },
        { "--http", srv->cfg.http, "" },
        { "--metrics", srv->cfg.metrics, "" },
    };
    for (size_t i = 0; i < sizeof addrs / sizeof addrs[0]; i++)
        if (addrs[i].addr && srv_parse_hostport(addrs[i].addr, &ss, &loop) < 0) {
            snprintf(err, errlen, "%s %s: expected HOST:PORT (IPv4, [IPv6] or localhost)%s", addrs[i].opt,
                     addrs[i].addr, addrs[i].or_else);
            return SRV_EUSAGE;
        }
    if (srv->have_tokens) return 0;
    loop = 1;
    if (strncmp(l, "unix:", 5) && srv_parse_hostport(l, &ss, &loop) == 0 && !loop) {
        snprintf(err, errlen, "--listen %s: without --tokens the server listens on loopback only", l);
        return SRV_EUSAGE;
    }
    loop = 1;
    if (srv->cfg.http && srv_parse_hostport(srv->cfg.http, &ss, &loop) == 0 && !loop) {
        snprintf(err, errlen, "--http %s: without --tokens the server listens on loopback only", srv->cfg.http);
        return SRV_EUSAGE;
    }
    return 0;
}

int srv_run(const srv_config *cfg, char *err, size_t errlen)
{
    srv_daemon *d = calloc(1, sizeof *d);
    if (!d) { snprintf(err, errlen, "out of memory"); return SRV_EFAIL; }
    srv_server *srv = &d->srv;
    int rc = SRV_EFAIL;
    srv->cfg = *cfg;
    srv->lim = cfg->limits;
    snprintf(srv->name, sizeof srv->name, "%s", cfg->name ? cfg->name : "blushd");
    if (!wire_name_valid(wire_cstr(srv->name))) {
        snprintf(err, errlen, "--name %s: expected [A-Za-z0-9_.-]{1,63}", srv->name);
        free(d);
        return SRV_EUSAGE;
    }
    uv_loop_t loop;
    if (uv_loop_init(&loop) != 0) { snprintf(err, errlen, "uv_loop_init failed"); free(d); return SRV_EFAIL; }
    srv->loop = &loop;
    srv->send_frame = srv_frame_send; /* the rigs' sender (frame_send.h) */
    srv->web.loop = &loop;
    srv->web.lim = &srv->lim;
    srv->web.metrics = &srv->metrics;
    srv_subjects_init(&srv->reg, &srv->jobs, srv_forget_work);
    /* The renderer is always built; a host without GL finds out on the
     * first rendered frame (the GL lane then refuses content 3). */
    srv->has_renderer = 1;
    struct rlimit rl;
    srv->nofile = getrlimit(RLIMIT_NOFILE, &rl) == 0 && rl.rlim_cur != RLIM_INFINITY ? (long)rl.rlim_cur : 0;

    if (cfg->tokens_path) {
        if (srv_tokens_load(cfg->tokens_path, &srv->tokens, err, errlen) < 0) goto fail_tokens;
        srv->have_tokens = 1;
    }
    /* Every address is checked before any listener starts: a refusal must
     * come before the log says "listening" on another one. */
    if (check_addresses(srv, err, errlen) < 0) {
        rc = SRV_EUSAGE;
        goto fail_subjects;
    }
    rig_subject **loaded;
    int n;
    srv_skipped skipped = { 0 };
    if (srv_load_subjects(cfg->subjects_dir, srv->lim.stale_upload_s, &loaded, &n, &skipped, err, errlen) < 0)
        goto fail_subjects;
    srv->metrics.subjects_skipped += (uint64_t)skipped.n;
    srv_skipped_free(&skipped);
    srv_subjects_replace(&srv->reg, loaded, n);
    free(loaded);
    srv_log("%d subjects from %s", srv->reg.n, cfg->subjects_dir);

    /* 1.1: the curve -> emotion table, read before anything can send curves. */
    srv->emotions = calloc(1, sizeof *srv->emotions);
    if (!srv->emotions) { snprintf(err, errlen, "out of memory"); goto fail_emotions; }
    if (cfg->emotion_map) {
        if (srv_emotion_map_load(cfg->emotion_map, srv->emotions, err, errlen) < 0) { rc = SRV_EUSAGE; goto fail_emotions; }
    } else {
        srv_emotion_map_default(srv->emotions);
    }
    if (cfg->emotion_tau_ms > 0) srv->emotions->tau_s = cfg->emotion_tau_ms * 1e-3;

    /* Like the addresses, the Live Link options are refused before any
     * listener says "listening" (the subjects are loaded by now). */
    if ((rc = srv_livelink_check(srv, err, errlen)) < 0) goto fail_emotions;
    if (srv_jobs_start(&srv->jobs, &loop, srv->lim.eval_threads, srv->lim.pool_threads, err, errlen) < 0) goto fail_jobs;
    /* The handlers go in before the port file is written: a SIGHUP sent
     * as soon as the port is known would otherwise meet the default
     * action and end the daemon. libuv holds a signal until uv_run. */
    uv_signal_init(&loop, &d->sig_hup);
    uv_signal_init(&loop, &d->sig_term);
    uv_signal_init(&loop, &d->sig_int);
    d->sig_hup.data = d->sig_term.data = d->sig_int.data = d;
    uv_signal_start(&d->sig_hup, on_signal, SIGHUP);
    uv_signal_start(&d->sig_term, on_signal, SIGTERM);
    uv_signal_start(&d->sig_int, on_signal, SIGINT);
    d->signals_on = 1;
    rc = start_listener(d, err, errlen);
    if (rc < 0) goto fail_listen;
    if (cfg->metrics && (rc = srv_metrics_start(srv, cfg->metrics, err, errlen)) < 0) goto fail_listen;
    if (cfg->http && cfg->no_render_assets) srv_log("render assets off (--render-assets off); viewers get server frames only");
    if (cfg->http && !cfg->no_render_assets) {
        /* The render assets the page draws the face from (docs/WEB.md
         * "Assets"), made by a job: the listeners are up and answering
         * while it runs (a manifest asked meanwhile gets a 503 with
         * Retry-After). Without them the viewer shows server frames. */
        srv->web.tokens = srv->have_tokens ? &srv->tokens : NULL;
        srv->web.subjects = &srv->reg;
        srv_assets_start(&srv->web.assets, &srv->jobs);
    }
    if (cfg->http && (rc = srv_web_start(&srv->web, cfg->http, cfg->web_root, cfg->http_port_file, srv->have_tokens,
                                         on_connection, d, err, errlen)) < 0)
        goto fail_listen;
    if ((rc = srv_livelink_start(srv, err, errlen)) < 0) goto fail_listen;
    if ((rc = srv_bus_start(srv, err, errlen)) < 0) goto fail_listen;

    uv_run(&loop, UV_RUN_DEFAULT);
    rc = 0;
    srv_log("stopped");
    goto done;

fail_listen:
    if (d->listening) uv_close(&d->listener.handle, noop_close);
    if (d->signals_on) {
        uv_close((uv_handle_t *)&d->sig_hup, noop_close);
        uv_close((uv_handle_t *)&d->sig_term, noop_close);
        uv_close((uv_handle_t *)&d->sig_int, noop_close);
    }
    srv_metrics_close(srv);
    srv_web_close(&srv->web);
    srv_livelink_close(srv);
    srv_jobs_stop(&srv->jobs);
    uv_close((uv_handle_t *)&srv->jobs.async, noop_close);
    uv_run(&loop, UV_RUN_DEFAULT);
    goto done;
fail_jobs:
    if (srv_jobs_started(&srv->jobs)) srv_jobs_stop(&srv->jobs);
    uv_run(&loop, UV_RUN_DEFAULT);
done:
    srv_bus_free(srv);
fail_emotions:
    free(srv->emotions);
    srv_assets_free(&srv->web.assets); /* its subject references first */
    srv_subjects_free(&srv->reg);
fail_subjects:
    srv_tokens_free(&srv->tokens);
fail_tokens:
    free(srv->inflight);
    srv_web_free(&srv->web);
    uv_loop_close(&loop);
    free(d);
    return rc;
}
