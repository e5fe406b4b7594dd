/* blush-client loadtest: N concurrent clients on one libuv loop, one thread.
 *
 *   - operators: one per shared instance, each sends a state at --rate Hz
 *     (a --timeline looped, or a sine on the subject's first basis, so every
 *     tick is a change);
 *   - viewers: spread round-robin over the instances, each subscribes with
 *     the given content/encoding/size/fps and counts what arrives;
 *   - stalled viewers (--stall K): subscribe, then never read again; they
 *     exercise the server's latest-wins rule (its RSS must stay flat);
 *   - churn clients (--churn K): each OPENs a rig (private, or one of the
 *     shared instances), loops 1-16 times SUBSCRIBE at a random size up to
 *     --churn-max and a random raw encoding, the first FRAME, UNSUBSCRIBE,
 *     then CLOSEs it and starts over; they exercise the server's product
 *     cache bounds (RSS flat again).
 *
 * Measured over a window that starts --warmup seconds after every viewer is
 * subscribed and lasts --duration seconds; printed as one JSON object.
 *
 * Latency of a frame, three ways (docs/CLIENT.md):
 *   server      t_ready - t_state (both server clock)
 *   end_to_end  t_recv mapped into the server clock (PING/PONG offset) - t_state
 *   send_to_frame  t_recv - the operator's send time of that seq (one process,
 *               one clock: exact, includes the operator's own send path)
 * States skipped by latest-wins: for each viewer, states the operator sent
 * that no frame showed, i.e. the sum of (state_seq - previous state_seq -
 * 1) over the viewer's frames in the window (expected when --fps is below
 * --rate or the viewer or server falls behind; no frame was lost, none was
 * made), as blush_client_seq_stats defines it: frames with seq 0 (a
 * restarted server's fresh instance, seen before the operator's restored
 * state) are no reference, and a gap that spans a reconnect is counted
 * apart (skipped_across_reconnect).
 * Real losses, apart: frames whose size is wrong (bad_size), and viewers
 * that never get their instance's last state: after the window each
 * operator sends one final, different state, which the protocol promises
 * every reader (the trailing frame); a viewer without it within
 * SETTLE_S seconds counts in final_state_missing.
 * Frame gaps: the largest interval between two consecutive frames of a
 * viewer in the window. Reconnect gaps: from a client's DISCONNECTED to its
 * first frame after it (viewers) or its next READY (operators, which get
 * no frames). */
#include <math.h>
#include <netdb.h>
#include <poll.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <unistd.h>

#include "bcli.h"
#include "wire.h"

/* Reconnect gaps remembered per client; more are counted, not listed. */
#define MAX_RGAPS 8

/* Send times remembered per instance: 4096 seqs at 60 Hz is 68 s, far more
 * than any frame can lag. */
#define SEQ_RING 4096
/* How long viewers have to show the operators' final state: a frame of a
 * loaded server comes within tens of ms; a second is a loss. */
#define SETTLE_S 3.0

/* The run's phases. */
enum { PH_SETUP, PH_WARMUP, PH_WINDOW, PH_SETTLE, PH_DONE };

enum { K_OPERATOR, K_VIEWER, K_STALL, K_CHURN };

typedef struct lt lt;

typedef struct inst {
    char name[BLUSH_CLIENT_SUBJECT_MAX];
    uint32_t seq_of[SEQ_RING];
    uint64_t t_send[SEQ_RING];
    uint32_t final_seq; /* the operator's final state (PH_SETTLE) */
    int has_final;
} inst;

typedef struct lc {
    lt *t;
    int kind, inst, index;
    blush_client *c;
    uint32_t rig, stream;
    int opened, subscribed, failed;
    char basis[BLUSH_CLIENT_NAME_MAX];
    uv_timer_t timer; /* operators */
    int timer_init;
    blush_client_stats stats; /* snapshot taken before the client is destroyed */
    uint64_t next_due;
    uint64_t frames_win, states_win;
    blush_client_state last; /* operators: the last state sent */
    int has_last;
    int got_final;           /* viewers: a frame of the final state came */
    blush_client_seq_stats seq; /* window frames: drops and frame gaps */
    uint64_t t_lost;            /* when the connection was lost, 0 if not pending */
    int nlost;                  /* losses after setup */
    double rgap_ms[MAX_RGAPS];  /* loss -> first frame (viewer) / READY (operator) */
    int nrgap;
    /* churn clients */
    uint32_t rng;
    int awaiting;               /* subscribed, waiting for the first frame */
    int rig_open, subs_left;    /* the rig in use, and subscriptions it has left */
    uint64_t cycles, cycles_win, churn_errors;
} lc;

typedef struct samples {
    double *v;
    size_t n, cap;
} samples;

/* The server's per-stage histograms (blush_frame_stage_seconds, latency.h
 * of blushd) as scraped from --metrics: cumulative counts per bound. */
#define LT_STAGES 7
#define LT_BOUNDS 48
static const char *const lt_stage_names[LT_STAGES] = { "schedule", "queue", "eval", "encode", "hold", "write", "total" };
typedef struct scrape {
    int ok;
    int nb;                         /* finite bounds, the same for every stage */
    double le[LT_BOUNDS];
    double cum[LT_STAGES][LT_BOUNDS + 1]; /* last: +Inf */
    double frames_sent;
} scrape;

struct lt {
    uv_loop_t *loop;
    char subject[BLUSH_CLIENT_SUBJECT_MAX], inst_prefix[BLUSH_CLIENT_SUBJECT_MAX];
    int nviewers, nstall, ninst, nchurn, churn_max;
    int content, encoding, width, height, fps;
    double rate, duration, warmup;
    blush_client_timeline *tl;
    long server_pid;
    inst *insts;
    lc *cl;
    int ncl;
    int nsubscribed_needed, nsubscribed;
    int phase; /* PH_* */
    uint64_t t_ready, t_win0, t_win1, t_settle;
    int settled;          /* every checked viewer has the final state */
    long final_missing;   /* -1: not checked (--no-operator) */
    int in_w, in_h, in_fps, have_in_force; /* SUBSCRIBED's values, the first viewer's */
    uv_timer_t ctl;
    bcli_signals sig;
    samples lat_server, lat_e2e, lat_send, lat_ready_recv;
    const char *metrics;  /* --metrics HOST:PORT, or NULL */
    int no_operator;      /* --no-operator: another process drives the instances */
    char op_host[256];    /* --operator-connect HOST:PORT: the operators' server (a replica of a --bus stage) */
    int op_port;
    int discard_payload;  /* --discard-payload: viewers drop images in the kernel */
    scrape sc0, sc1;
    uint64_t local_errors, bad_frames, setup_failures;
    int64_t max_abs_offset;
    uint64_t max_rtt;
    /* server stats */
    double cpu0, cpu1;
    long rss_start, rss_end, rss_max;
    double self0, self1;
    int aborted;
};

static int push(samples *s, double v)
{
    if (s->n == s->cap) {
        size_t nc = s->cap ? s->cap * 2 : 4096;
        double *p = realloc(s->v, nc * sizeof *p);
        if (!p) return -1;
        s->v = p;
        s->cap = nc;
    }
    s->v[s->n++] = v;
    return 0;
}

static int cmp_d(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return x < y ? -1 : x > y;
}

/* Nearest-rank percentile of sorted values. */
static double pct(const samples *s, double p)
{
    if (!s->n) return NAN;
    size_t k = (size_t)ceil(p / 100.0 * (double)s->n);
    if (k < 1) k = 1;
    return s->v[k - 1];
}

static void print_num(double v)
{
    if (isfinite(v)) printf("%.3f", v);
    else printf("null");
}

static void print_lat(const char *name, samples *s, int last)
{
    qsort(s->v, s->n, sizeof(double), cmp_d);
    printf("    \"%s\": {\"n\": %zu, \"p50\": ", name, s->n);
    print_num(pct(s, 50));
    printf(", \"p90\": ");
    print_num(pct(s, 90));
    printf(", \"p95\": ");
    print_num(pct(s, 95));
    printf(", \"p99\": ");
    print_num(pct(s, 99));
    printf(", \"max\": ");
    print_num(s->n ? s->v[s->n - 1] : NAN);
    printf("}%s\n", last ? "" : ",");
}

/* ---- /proc of the server ---- */

static double proc_cpu_s(long pid)
{
    char path[64], buf[1024];
    snprintf(path, sizeof path, "/proc/%ld/stat", pid);
    FILE *f = fopen(path, "r");
    if (!f) return NAN;
    size_t n = fread(buf, 1, sizeof buf - 1, f);
    fclose(f);
    buf[n] = 0;
    /* Fields after the ")" that ends the command name: state is field 3,
     * utime 14 and stime 15. */
    char *p = strrchr(buf, ')');
    if (!p) return NAN;
    unsigned long ut = 0, st = 0;
    if (sscanf(p + 2, "%*c %*d %*d %*d %*d %*d %*u %*u %*u %*u %*u %lu %lu", &ut, &st) != 2) return NAN;
    return (double)(ut + st) / (double)sysconf(_SC_CLK_TCK);
}

static long proc_rss_kb(long pid)
{
    char path[64], line[256];
    snprintf(path, sizeof path, "/proc/%ld/status", pid);
    FILE *f = fopen(path, "r");
    if (!f) return -1;
    long kb = -1;
    while (fgets(line, sizeof line, f))
        if (!strncmp(line, "VmRSS:", 6)) kb = strtol(line + 6, NULL, 10);
    fclose(f);
    return kb;
}

static double self_cpu_s(void)
{
    struct rusage ru;
    getrusage(RUSAGE_SELF, &ru);
    return (double)ru.ru_utime.tv_sec + ru.ru_utime.tv_usec / 1e6 + (double)ru.ru_stime.tv_sec + ru.ru_stime.tv_usec / 1e6;
}

/* ---- the server's /metrics (--metrics) ---- */

/* One GET /metrics over a blocking socket, bounded to 2 s: it runs at the
 * window's two edges only, where pausing this loop for a moment costs no
 * measurement. Returns a malloc'd body or NULL (err filled). */
static char *http_get_metrics(const char *hostport, char *err, size_t errlen)
{
    char host[256];
    const char *colon = strrchr(hostport, ':');
    if (!colon || colon == hostport || (size_t)(colon - hostport) >= sizeof host) {
        snprintf(err, errlen, "--metrics \"%s\" is not HOST:PORT", hostport);
        return NULL;
    }
    memcpy(host, hostport, (size_t)(colon - hostport));
    host[colon - hostport] = 0;
    if (host[0] == '[' && strlen(host) > 2 && host[strlen(host) - 1] == ']') {
        memmove(host, host + 1, strlen(host));
        host[strlen(host) - 1] = 0;
    }
    struct addrinfo hints = { .ai_socktype = SOCK_STREAM }, *ai = NULL;
    int g = getaddrinfo(host, colon + 1, &hints, &ai);
    if (g != 0) {
        snprintf(err, errlen, "--metrics %s: %s", hostport, gai_strerror(g));
        return NULL;
    }
    int fd = socket(ai->ai_family, SOCK_STREAM, 0);
    if (fd < 0 || connect(fd, ai->ai_addr, ai->ai_addrlen) < 0) {
        snprintf(err, errlen, "--metrics %s: cannot connect", hostport);
        if (fd >= 0) close(fd);
        freeaddrinfo(ai);
        return NULL;
    }
    freeaddrinfo(ai);
    static const char req[] = "GET /metrics HTTP/1.0\r\nHost: blush\r\n\r\n";
    if (send(fd, req, sizeof req - 1, MSG_NOSIGNAL) != (ssize_t)(sizeof req - 1)) {
        snprintf(err, errlen, "--metrics %s: cannot send the request", hostport);
        close(fd);
        return NULL;
    }
    size_t cap = 1 << 16, n = 0;
    char *buf = malloc(cap);
    double t0 = bcli_now_s();
    while (buf) {
        struct pollfd pf = { .fd = fd, .events = POLLIN };
        if (bcli_now_s() - t0 > 2.0 || poll(&pf, 1, 200) < 0) { free(buf); buf = NULL; break; }
        if (!(pf.revents & (POLLIN | POLLHUP | POLLERR))) continue;
        if (n + 1 >= cap) {
            /* Bounded: the text is a few tens of kB; 4 MiB is no server. */
            char *nb = cap < (4u << 20) ? realloc(buf, cap * 2) : NULL;
            if (!nb) { free(buf); buf = NULL; break; }
            buf = nb;
            cap *= 2;
        }
        ssize_t k = recv(fd, buf + n, cap - n - 1, 0);
        if (k < 0) { free(buf); buf = NULL; break; }
        if (k == 0) break;
        n += (size_t)k;
    }
    close(fd);
    if (!buf) {
        snprintf(err, errlen, "--metrics %s: no complete answer within 2 s", hostport);
        return NULL;
    }
    buf[n] = 0;
    if (strncmp(buf, "HTTP/1.1 200", 12) && strncmp(buf, "HTTP/1.0 200", 12)) {
        snprintf(err, errlen, "--metrics %s: the answer is not 200 OK", hostport);
        free(buf);
        return NULL;
    }
    return buf;
}

static int stage_index(const char *name, size_t len)
{
    for (int i = 0; i < LT_STAGES; i++)
        if (strlen(lt_stage_names[i]) == len && !memcmp(lt_stage_names[i], name, len)) return i;
    return -1;
}

/* Reads the stage histograms and the frames counter out of the text. */
static int parse_scrape(const char *text, scrape *sc, char *err, size_t errlen)
{
    memset(sc, 0, sizeof *sc);
    int nb[LT_STAGES] = { 0 }, inf[LT_STAGES] = { 0 };
    for (const char *l = text; l && *l; l = strchr(l, '\n') ? strchr(l, '\n') + 1 : NULL) {
        static const char pre[] = "blush_frame_stage_seconds_bucket{stage=\"", fs[] = "blush_frames_sent_total ";
        if (!strncmp(l, fs, sizeof fs - 1)) { sc->frames_sent = strtod(l + sizeof fs - 1, NULL); continue; }
        if (strncmp(l, pre, sizeof pre - 1)) continue;
        const char *nm = l + sizeof pre - 1, *q = strchr(nm, '"');
        if (!q || strncmp(q, "\",le=\"", 6)) continue;
        int s = stage_index(nm, (size_t)(q - nm));
        if (s < 0) continue;
        const char *lv = q + 6, *lq = strchr(lv, '"');
        if (!lq || strncmp(lq, "\"} ", 3)) continue;
        double v = strtod(lq + 3, NULL);
        if (!strncmp(lv, "+Inf", 4)) { sc->cum[s][LT_BOUNDS] = v; inf[s] = 1; continue; }
        if (nb[s] >= LT_BOUNDS) { snprintf(err, errlen, "/metrics: more than %d buckets per stage", LT_BOUNDS); return -1; }
        double le = strtod(lv, NULL);
        if (s == 0) sc->le[nb[s]] = le;
        else if (nb[s] >= nb[0] || sc->le[nb[s]] != le) {
            snprintf(err, errlen, "/metrics: stage %s has other buckets than stage schedule", lt_stage_names[s]);
            return -1;
        }
        sc->cum[s][nb[s]++] = v;
    }
    for (int s = 0; s < LT_STAGES; s++)
        if (!inf[s] || nb[s] != nb[0] || !nb[0]) {
            snprintf(err, errlen, "/metrics has no blush_frame_stage_seconds histogram for stage %s (an older blushd?)",
                     lt_stage_names[s]);
            return -1;
        }
    sc->nb = nb[0];
    sc->ok = 1;
    return 0;
}

static void take_scrape(lt *t, scrape *sc)
{
    char err[300];
    char *body = http_get_metrics(t->metrics, err, sizeof err);
    if (!body || parse_scrape(body, sc, err, sizeof err) < 0) {
        bcli_error("loadtest: %s", err);
        sc->ok = 0;
    }
    free(body);
}

/* Percentile p of the window's frames in one stage, from the bucket
 * difference after - before: the rank's bucket is found and the value
 * interpolated linearly inside it (0 below the first bound). Past the
 * last finite bound the answer is that bound (a lower limit). */
static double hist_pct(const scrape *a, const scrape *b, int s, double p, double *n_out)
{
    double n = b->cum[s][LT_BOUNDS] - a->cum[s][LT_BOUNDS];
    if (n_out) *n_out = n;
    if (n <= 0) return NAN;
    double rank = p / 100.0 * n, prev = 0, lo = 0;
    for (int i = 0; i < b->nb; i++) {
        double c = b->cum[s][i] - a->cum[s][i];
        if (c >= rank && c > prev) return (lo + (b->le[i] - lo) * (rank - prev) / (c - prev)) * 1e3;
        prev = c;
        lo = b->le[i];
    }
    return lo * 1e3;
}

/* The largest value's bucket bound (ms): "max <= this". */
static double hist_max(const scrape *a, const scrape *b, int s)
{
    double n = b->cum[s][LT_BOUNDS] - a->cum[s][LT_BOUNDS];
    if (n <= 0) return NAN;
    for (int i = 0; i < b->nb; i++)
        if (b->cum[s][i] - a->cum[s][i] >= n) return b->le[i] * 1e3;
    return INFINITY;
}

/* ---- operators ---- */

static void op_tick(uv_timer_t *tm)
{
    lc *o = tm->data;
    lt *t = o->t;
    if (t->phase >= PH_SETTLE) return;
    uint64_t now = blush_client_now();
    double el = (double)(now - t->t_ready) / 1e9;
    blush_client_state st;
    if (t->tl) {
        double d = blush_client_timeline_duration(t->tl);
        blush_client_timeline_sample(t->tl, d > 0 ? fmod(el, d) : 0, &st);
    } else {
        blush_client_state_init(&st);
        /* Phase-shifted per instance so instances do not move in lockstep. */
        float w = (float)(0.5 + 0.45 * sin(2 * M_PI * el / 3.0 + o->inst));
        blush_client_state_set(&st, o->basis, w, NULL);
    }
    int seq = blush_client_set_state(o->c, o->rig, &st, NULL, NULL);
    if (seq > 0) {
        o->last = st;
        o->has_last = 1;
        inst *in = &t->insts[o->inst];
        in->seq_of[(uint32_t)seq % SEQ_RING] = (uint32_t)seq;
        in->t_send[(uint32_t)seq % SEQ_RING] = blush_client_now();
        if (t->phase == PH_WINDOW) o->states_win++;
    } else {
        t->local_errors++;
    }
    /* Re-arm against an absolute schedule so the rate does not drift with
     * millisecond timer rounding. */
    uint64_t period = (uint64_t)(1e9 / t->rate);
    o->next_due += period;
    if (o->next_due + period < now) o->next_due = now; /* fell far behind: resync */
    uint64_t delay_ms = o->next_due > now ? (o->next_due - now + 500000) / 1000000 : 0;
    uv_timer_start(&o->timer, op_tick, delay_ms, 0);
}

/* ---- callbacks ---- */

static void check_all_ready(lt *t);

static void on_sub(blush_client *c, int status, const blush_client_error *e, uint32_t stream,
                   const blush_client_sub_params *p, void *user)
{
    (void)stream;
    lc *v = user;
    if (status < 0) {
        bcli_error("loadtest: viewer %d: %s", v->index, e ? e->msg : blush_client_strerror(status));
        v->failed = 1;
        v->t->setup_failures++;
        v->t->nsubscribed++;
        check_all_ready(v->t);
        return;
    }
    v->subscribed = 1;
    v->t->nsubscribed++;
    if (!v->t->have_in_force) { /* what "0" (the subject's size, the server's fps) turned out to be */
        v->t->in_w = p->width;
        v->t->in_h = p->height;
        v->t->in_fps = p->max_fps;
        v->t->have_in_force = 1;
    }
    if (v->kind == K_STALL) blush_client_pause_reading(c, 1);
    check_all_ready(v->t);
}

static void on_open(blush_client *c, int status, const blush_client_error *e, uint32_t rig,
                    const blush_client_rig_info *info, void *user)
{
    (void)c;
    (void)rig;
    lc *x = user;
    lt *t = x->t;
    if (status < 0) {
        bcli_error("loadtest: client %d: %s", x->index, e ? e->msg : blush_client_strerror(status));
        x->failed = 1;
        t->setup_failures++;
        if (x->kind != K_OPERATOR) {
            t->nsubscribed++;
            check_all_ready(t);
        }
        return;
    }
    x->opened = 1;
    if (x->kind == K_OPERATOR) {
        if (!t->tl) {
            if (info->nbases < 1) {
                bcli_error("loadtest: subject %s has no basis to drive", info->name);
                t->setup_failures++;
                return;
            }
            snprintf(x->basis, sizeof x->basis, "%s", info->bases[0]);
        } else {
            for (int i = 0; i < t->tl->nbases; i++) {
                int found = 0;
                for (int j = 0; j < info->nbases; j++) found |= !strcmp(info->bases[j], t->tl->names[i]);
                if (!found) {
                    bcli_error("loadtest: timeline column \"%s\" is not a basis of %s", t->tl->names[i], info->name);
                    t->setup_failures++;
                    t->aborted = 1;
                    return;
                }
            }
        }
        /* --no-operator: the rig is held open, another generator drives it. */
        if (t->no_operator) return;
        uv_timer_init(t->loop, &x->timer);
        x->timer_init = 1;
        x->timer.data = x;
        x->next_due = blush_client_now();
        op_tick(&x->timer);
    }
}

static void reconnected(lc *x, uint64_t now)
{
    if (!x->t_lost) return;
    if (x->nrgap < MAX_RGAPS) x->rgap_ms[x->nrgap] = (double)(now - x->t_lost) / 1e6;
    x->nrgap++;
    x->t_lost = 0;
}

static void on_frame(blush_client *c, const blush_client_frame *f, void *user)
{
    lc *v = user;
    lt *t = v->t;
    uint64_t now = f->t_recv;
    reconnected(v, now);
    if (t->phase == PH_SETTLE) {
        const inst *in = &t->insts[v->inst];
        if (in->has_final && f->state_seq == in->final_seq) v->got_final = 1;
        return;
    }
    if (t->phase != PH_WINDOW) return;
    if (now > t->t_win1) return;
    int ss = wire_raw_sample_size(f->encoding), ch = wire_content_channels(f->content);
    if (ss && f->size != (size_t)f->width * (size_t)f->height * (size_t)ch * (size_t)ss) t->bad_frames++;
    v->frames_win++;
    push(&t->lat_server, ((double)f->t_ready - (double)f->t_state) / 1e6);
    if (f->clock_synced) {
        push(&t->lat_e2e, ((double)f->t_recv_server - (double)f->t_state) / 1e6);
        push(&t->lat_ready_recv, ((double)f->t_recv_server - (double)f->t_ready) / 1e6);
        int64_t off;
        uint64_t rtt;
        if (blush_client_clock(c, &off, &rtt) == 0) {
            if (llabs(off) > t->max_abs_offset) t->max_abs_offset = llabs(off);
            if (rtt > t->max_rtt) t->max_rtt = rtt;
        }
    }
    inst *in = &t->insts[v->inst];
    uint32_t k = f->state_seq % SEQ_RING;
    if (f->state_seq && in->seq_of[k] == f->state_seq) push(&t->lat_send, ((double)now - (double)in->t_send[k]) / 1e6);
    blush_client_seq_stats_frame(&v->seq, f->state_seq, now);
}

/* --content state: a STATE counts as a viewer's frame; it has no t_ready,
 * so only end_to_end and send_to_frame are timed. */
static void on_state(blush_client *c, const blush_client_state_msg *s, void *user)
{
    (void)c;
    lc *v = user;
    lt *t = v->t;
    uint64_t now = s->t_recv;
    reconnected(v, now);
    /* The operators' final state counts for a state viewer as its frame
     * does for a frame viewer (without this every one was "missing"). */
    if (t->phase == PH_SETTLE) {
        const inst *in = &t->insts[v->inst];
        if (in->has_final && s->state_seq == in->final_seq) v->got_final = 1;
        return;
    }
    if (t->phase != PH_WINDOW || now > t->t_win1) return;
    v->frames_win++;
    if (s->t_recv_server) push(&t->lat_e2e, ((double)s->t_recv_server - (double)s->t_state) / 1e6);
    inst *in = &t->insts[v->inst];
    uint32_t k = s->state_seq % SEQ_RING;
    if (s->state_seq && in->seq_of[k] == s->state_seq) push(&t->lat_send, ((double)now - (double)in->t_send[k]) / 1e6);
    blush_client_seq_stats_frame(&v->seq, s->state_seq, now);
}

static void on_event(blush_client *c, blush_client_event ev, const blush_client_error *e, void *user)
{
    (void)c;
    lc *x = user;
    if (ev == BLUSH_CLIENT_EV_DISCONNECTED) {
        /* The next seq gap spans the outage; the gap is timed from now
         * (from the first loss when several attempts fail in a row). */
        blush_client_seq_stats_reconnect(&x->seq);
        if (x->t->phase >= PH_WARMUP && x->t->phase < PH_SETTLE && !x->t_lost) {
            x->t_lost = blush_client_now();
            x->nlost++;
        }
    } else if (ev == BLUSH_CLIENT_EV_READY && x->kind == K_OPERATOR) {
        reconnected(x, blush_client_now());
    }
    if (ev == BLUSH_CLIENT_EV_STOPPED || ev == BLUSH_CLIENT_EV_RESTORE_FAILED) {
        bcli_error("loadtest: client %d: %s", x->index, e ? e->msg : "stopped");
        x->t->local_errors++;
        if (x->t->phase == PH_SETUP) {
            x->t->aborted = 1;
        }
    }
}

/* ---- churn clients ---- */

static uint32_t next_rand(uint32_t *s)
{
    /* xorshift32: reproducible per client, no shared state */
    *s ^= *s << 13;
    *s ^= *s >> 17;
    *s ^= *s << 5;
    return *s;
}

static void churn_start(uv_timer_t *tm);

/* The next cycle starts from a timer, never from inside a callback: the
 * client library may complete a request synchronously when disconnected. */
static void churn_again(lc *x)
{
    if (x->t->phase == PH_DONE || !x->timer_init) return;
    uv_timer_start(&x->timer, churn_start, 1, 0);
}

static void churn_closed(blush_client *c, int status, const blush_client_error *e, void *user)
{
    (void)c;
    (void)e;
    lc *x = user;
    if (status < 0) x->churn_errors++;
    x->rig_open = 0;
    churn_again(x);
}

static void churn_unsubscribed(blush_client *c, int status, const blush_client_error *e, void *user)
{
    (void)e;
    lc *x = user;
    if (status < 0) x->churn_errors++;
    x->cycles++;
    if (x->t->phase == PH_WINDOW) x->cycles_win++;
    if (x->t->phase == PH_DONE) return;
    /* Several sizes on one rig before it closes: a server that kept one
     * product per size for the rig's life would grow here. */
    if (--x->subs_left > 0) churn_again(x);
    else blush_client_close_rig(c, x->rig, churn_closed, x);
}

static void churn_frame(blush_client *c, const blush_client_frame *f, void *user)
{
    lc *x = user;
    if (!x->awaiting || f->stream != x->stream || x->t->phase == PH_DONE) return;
    x->awaiting = 0;
    blush_client_unsubscribe(c, x->stream, churn_unsubscribed, x);
}

static void churn_subscribed(blush_client *c, int status, const blush_client_error *e, uint32_t stream,
                             const blush_client_sub_params *p, void *user)
{
    (void)stream;
    (void)p;
    (void)e;
    lc *x = user;
    if (status >= 0 || x->t->phase == PH_DONE) return;
    x->churn_errors++;
    x->awaiting = 0;
    x->subs_left = 0;
    blush_client_close_rig(c, x->rig, churn_closed, x);
}

static void churn_opened(blush_client *c, int status, const blush_client_error *e, uint32_t rig,
                         const blush_client_rig_info *info, void *user)
{
    (void)c;
    (void)e;
    (void)rig;
    (void)info;
    lc *x = user;
    if (status < 0) x->churn_errors++; /* the SUBSCRIBE then fails too and closes */
}

static void churn_start(uv_timer_t *tm)
{
    lc *x = tm->data;
    lt *t = x->t;
    if (t->phase == PH_DONE || !x->c) return;
    if (!x->rig_open) {
        uint32_t r = next_rand(&x->rng);
        /* A quarter of the rigs are a shared instance (the operators' ones),
         * the rest private; each serves 1 to 16 subscriptions, then closes. */
        const char *inst = r % 4 == 0 ? t->insts[(r >> 2) % (uint32_t)t->ninst].name : "";
        blush_client_open(x->c, t->subject, inst, churn_opened, x, &x->rig);
        x->rig_open = 1;
        x->subs_left = 1 + (int)((r >> 8) % 16);
    }
    blush_client_sub_params sp = { .content = t->content, .encoding = t->encoding, .max_fps = t->fps };
    if (t->content == BLUSH_CLIENT_CONTENT_HEMOGLOBIN)
        sp.encoding = next_rand(&x->rng) % 2 ? BLUSH_CLIENT_ENC_F32 : BLUSH_CLIENT_ENC_F16;
    sp.width = 16 + (int)(next_rand(&x->rng) % (uint32_t)(t->churn_max - 15));
    sp.height = 16 + (int)(next_rand(&x->rng) % (uint32_t)(t->churn_max - 15));
    x->awaiting = 1;
    blush_client_subscribe(x->c, x->rig, &sp, churn_subscribed, x, &x->stream);
}

/* ---- control ---- */

static void stop_all(lt *t)
{
    if (t->phase == PH_DONE) return;
    t->phase = PH_DONE;
    uv_timer_stop(&t->ctl);
    uv_close((uv_handle_t *)&t->ctl, NULL);
    bcli_signals_stop(&t->sig);
    for (int i = 0; i < t->ncl; i++) {
        lc *x = &t->cl[i];
        if (x->timer_init) {
            uv_timer_stop(&x->timer);
            uv_close((uv_handle_t *)&x->timer, NULL);
            x->timer_init = 0;
        }
        if (x->c) x->stats = *blush_client_get_stats(x->c);
        blush_client_destroy(x->c);
        x->c = NULL;
    }
}

static void settle_count(lt *t);

static void on_signal(void *user)
{
    lt *t = user;
    /* The window is over once settling: report it, with what came. */
    if (t->phase == PH_SETTLE) settle_count(t);
    else t->aborted = 1;
    stop_all(t);
}

static void check_all_ready(lt *t)
{
    if (t->phase == PH_SETUP && t->nsubscribed >= t->nsubscribed_needed) {
        t->phase = PH_WARMUP;
        t->t_ready = blush_client_now();
    }
}

/* After the window: operators stop and each sends one final state that
 * differs from its last, so that the rig changes and every viewer of it
 * must get a frame of that seq (PROTOCOL.md: the latest state is always
 * delivered). Frames no longer count in the window's figures. */
static void start_settle(lt *t, uint64_t now)
{
    t->phase = PH_SETTLE;
    t->t_settle = now;
    if (t->no_operator) { /* another process's states: nothing to check */
        t->final_missing = -1;
        t->settled = 1;
        return;
    }
    for (int i = 0; i < t->ncl; i++) {
        lc *o = &t->cl[i];
        if (o->kind != K_OPERATOR) continue;
        if (o->timer_init) uv_timer_stop(&o->timer);
        if (!o->opened || o->failed || !o->has_last || !o->c) continue;
        blush_client_state st = o->last;
        if (st.n > 0) st.weights[0] = st.weights[0] < 0.5f ? st.weights[0] + 0.25f : st.weights[0] - 0.25f;
        else st.global_scale = st.global_scale < 2.0f ? st.global_scale + 0.25f : st.global_scale - 0.25f;
        int seq = blush_client_set_state(o->c, o->rig, &st, NULL, NULL);
        if (seq > 0) {
            t->insts[o->inst].final_seq = (uint32_t)seq;
            t->insts[o->inst].has_final = 1;
        } else {
            t->local_errors++;
        }
    }
}

static int settle_needs(const lt *t, const lc *v)
{
    return v->kind == K_VIEWER && v->subscribed && !v->failed && t->insts[v->inst].has_final;
}

static void settle_check(lt *t)
{
    for (int i = 0; i < t->ncl; i++)
        if (settle_needs(t, &t->cl[i]) && !t->cl[i].got_final) return;
    t->settled = 1;
}

static void settle_count(lt *t)
{
    if (t->final_missing < 0) return;
    t->final_missing = 0;
    for (int i = 0; i < t->ncl; i++)
        if (settle_needs(t, &t->cl[i]) && !t->cl[i].got_final) t->final_missing++;
}

static void on_ctl(uv_timer_t *tm)
{
    lt *t = tm->data;
    uint64_t now = blush_client_now();
    if (t->aborted) {
        stop_all(t);
        return;
    }
    if (t->phase == PH_SETUP && now - t->t_win0 > 20000000000ull) {
        bcli_error("loadtest: only %d of %d viewers subscribed after 20 s", t->nsubscribed, t->nsubscribed_needed);
        t->aborted = 1;
        stop_all(t);
        return;
    }
    if (t->phase == PH_WARMUP && now >= t->t_ready + (uint64_t)(t->warmup * 1e9)) {
        t->phase = PH_WINDOW;
        t->t_win0 = now;
        t->t_win1 = now + (uint64_t)(t->duration * 1e9);
        if (t->server_pid > 0) {
            t->cpu0 = proc_cpu_s(t->server_pid);
            t->rss_start = t->rss_max = proc_rss_kb(t->server_pid);
        }
        t->self0 = self_cpu_s();
        if (t->metrics) take_scrape(t, &t->sc0);
    }
    if (t->phase == PH_SETTLE) {
        if (!t->settled) settle_check(t);
        if (t->settled || now >= t->t_settle + (uint64_t)(SETTLE_S * 1e9)) {
            settle_count(t);
            stop_all(t);
        }
        return;
    }
    if (t->phase == PH_WINDOW) {
        if (t->server_pid > 0) {
            long r = proc_rss_kb(t->server_pid);
            if (r > t->rss_max) t->rss_max = r;
        }
        if (now >= t->t_win1) {
            if (t->server_pid > 0) {
                t->cpu1 = proc_cpu_s(t->server_pid);
                t->rss_end = proc_rss_kb(t->server_pid);
            }
            t->self1 = self_cpu_s();
            t->t_win1 = now;
            /* Scraped at the window's edge: a frame written just before
             * and still on its way counts here but not at the viewer, so the
             * server's n may exceed the viewers' by about one per viewer. */
            if (t->metrics) take_scrape(t, &t->sc1);
            start_settle(t, now);
        }
    }
}

/* The per-stage breakdown: the server's stages from the /metrics bucket
 * differences over the window (interpolated inside buckets, so each value
 * is only as fine as its bucket), the client's from exact samples. JSON
 * on stdout, the same as a table on stderr. */
static void report_stages(lt *t)
{
    static const double ps[3] = { 50, 90, 99 };
    int have = t->metrics && t->sc0.ok && t->sc1.ok;
    printf("  \"stages_ms\": {\"server_source\": %s,\n", have ? "\"/metrics histograms, bucket-interpolated\"" : "null");
    if (have)
        fprintf(stderr, "stage (ms)            n      p50      p90      p99      max\n"
                        "server, from /metrics histogram buckets (interpolated; max is its bucket's bound):\n");
    for (int s = 0; have && s < LT_STAGES; s++) {
        double n, v[3];
        for (int k = 0; k < 3; k++) v[k] = hist_pct(&t->sc0, &t->sc1, s, ps[k], &n);
        double mx = hist_max(&t->sc0, &t->sc1, s);
        printf("    \"%s\": {\"n\": %.0f, \"p50\": ", lt_stage_names[s], n);
        print_num(v[0]);
        printf(", \"p90\": ");
        print_num(v[1]);
        printf(", \"p99\": ");
        print_num(v[2]);
        printf(", \"max_le\": ");
        print_num(mx);
        printf("},\n");
        fprintf(stderr, "  %-16s %8.0f %8.3f %8.3f %8.3f %8.3f\n", lt_stage_names[s], n, v[0], v[1], v[2], mx);
    }
    if (have)
        printf("    \"frames_sent\": %.0f,\n", t->sc1.frames_sent - t->sc0.frames_sent);
    samples *cs[2] = { &t->lat_ready_recv, &t->lat_e2e };
    static const char *const cn[2] = { "ready_to_receive", "end_to_end" };
    if (have) fprintf(stderr, "client, exact (server clock through the PING/PONG offset):\n");
    for (int k = 0; k < 2; k++) {
        samples *x = cs[k];
        qsort(x->v, x->n, sizeof(double), cmp_d);
        double mx = x->n ? x->v[x->n - 1] : NAN;
        printf("    \"%s\": {\"n\": %zu, \"p50\": ", cn[k], x->n);
        print_num(pct(x, 50));
        printf(", \"p90\": ");
        print_num(pct(x, 90));
        printf(", \"p99\": ");
        print_num(pct(x, 99));
        printf(", \"max\": ");
        print_num(mx);
        printf("}%s\n", k ? "" : ",");
        if (have) fprintf(stderr, "  %-16s %8zu %8.3f %8.3f %8.3f %8.3f\n", cn[k], x->n, pct(x, 50), pct(x, 90), pct(x, 99), mx);
    }
    printf("  },\n");
}

static void report(lt *t)
{
    double win = (double)(t->t_win1 - t->t_win0) / 1e9;
    printf("{\n");
    /* size and fps as the server put them in force (SUBSCRIBED), beside
     * what was asked: "0x0" and 0 mean "the subject's" and "the server's
     * maximum", which a reader of the report wants as numbers. */
    int sw = t->have_in_force ? t->in_w : t->width, sh = t->have_in_force ? t->in_h : t->height;
    int sf = t->have_in_force ? t->in_fps : t->fps;
    printf("  \"config\": {\"subject\": \"%s\", \"instances\": %d, \"viewers\": %d, \"stalled\": %d, \"content\": \"%s\", "
           "\"encoding\": \"%s\", \"size\": \"%dx%d\", \"size_asked\": \"%dx%d\", \"fps\": %d, \"fps_asked\": %d, "
           "\"rate_hz\": %.3f, \"duration_s\": %.3f, \"warmup_s\": %.3f, \"timeline\": %s, \"discard_payload\": %s},\n",
           t->subject, t->ninst, t->nviewers, t->nstall, blush_client_content_name(t->content),
           blush_client_encoding_name(t->encoding), sw, sh, t->width, t->height, sf, t->fps, t->rate, t->duration,
           t->warmup, t->tl ? "true" : "false", t->discard_payload ? "true" : "false");
    printf("  \"window_s\": %.3f,\n", win);
    double fmin = INFINITY, fmax = 0, fsum = 0;
    uint64_t frames = 0, dropped = 0, dropped_rc = 0, bytes = 0, max_gap = 0;
    int nv = 0;
    for (int i = 0; i < t->ncl; i++) {
        lc *x = &t->cl[i];
        if (x->kind != K_VIEWER) continue;
        double fps = win > 0 ? (double)x->frames_win / win : 0;
        if (fps < fmin) fmin = fps;
        if (fps > fmax) fmax = fps;
        fsum += fps;
        frames += x->frames_win;
        dropped += x->seq.dropped;
        dropped_rc += x->seq.dropped_reconnect;
        if (x->seq.max_gap_ns > max_gap) max_gap = x->seq.max_gap_ns;
        nv++;
    }
    (void)bytes;
    printf("  \"viewers\": {\"count\": %d, \"fps_mean\": ", nv);
    print_num(nv ? fsum / nv : NAN);
    printf(", \"fps_min\": ");
    print_num(nv ? fmin : NAN);
    printf(", \"fps_max\": ");
    print_num(nv ? fmax : NAN);
    printf(",\n    \"fps_per_viewer\": [");
    int k = 0;
    for (int i = 0; i < t->ncl; i++) {
        lc *x = &t->cl[i];
        if (x->kind != K_VIEWER) continue;
        printf("%s%.2f", k++ ? ", " : "", win > 0 ? (double)x->frames_win / win : 0);
    }
    printf("],\n    \"max_frame_gap_ms\": %.3f, \"max_frame_gap_ms_per_viewer\": [", (double)max_gap / 1e6);
    k = 0;
    for (int i = 0; i < t->ncl; i++) {
        lc *x = &t->cl[i];
        if (x->kind != K_VIEWER) continue;
        printf("%s%.3f", k++ ? ", " : "", (double)x->seq.max_gap_ns / 1e6);
    }
    printf("]},\n");
    printf("  \"operators\": {\"count\": %d, \"states_per_s\": [", t->ninst);
    k = 0;
    for (int i = 0; i < t->ncl; i++) {
        lc *x = &t->cl[i];
        if (x->kind != K_OPERATOR) continue;
        printf("%s%.2f", k++ ? ", " : "", win > 0 ? (double)x->states_win / win : 0);
    }
    printf("]},\n");
    uint64_t cyc = 0, cyc_all = 0, cerr = 0;
    for (int i = 0; i < t->ncl; i++) {
        if (t->cl[i].kind != K_CHURN) continue;
        cyc += t->cl[i].cycles_win;
        cyc_all += t->cl[i].cycles;
        cerr += t->cl[i].churn_errors;
    }
    printf("  \"churn\": {\"clients\": %d, \"max_side\": %d, \"cycles\": %llu, \"cycles_per_s\": ", t->nchurn,
           t->churn_max, (unsigned long long)cyc);
    print_num(win > 0 && t->nchurn ? (double)cyc / win : NAN);
    printf(", \"cycles_total\": %llu, \"errors\": %llu},\n", (unsigned long long)cyc_all, (unsigned long long)cerr);
    printf("  \"latency_ms\": {\n");
    print_lat("server", &t->lat_server, 0);
    print_lat("end_to_end", &t->lat_e2e, 0);
    print_lat("send_to_frame", &t->lat_send, 0);
    print_lat("ready_to_receive", &t->lat_ready_recv, 1);
    printf("  },\n");
    report_stages(t);
    printf("  \"clock\": {\"max_abs_offset_us\": %.3f, \"max_rtt_us\": %.3f},\n", (double)t->max_abs_offset / 1e3,
           (double)t->max_rtt / 1e3);
    /* States no frame showed (latest wins: not lost, never made) apart
     * from real losses: frames of the wrong size, and viewers that never
     * got their instance's final state. */
    uint64_t lost = t->bad_frames + (t->final_missing > 0 ? (uint64_t)t->final_missing : 0);
    printf("  \"frames\": {\"received\": %llu, \"skipped_latest_wins\": %llu, \"skipped_fraction\": ",
           (unsigned long long)frames, (unsigned long long)dropped);
    print_num(frames + dropped ? (double)dropped / (double)(frames + dropped) : NAN);
    /* Whole run, every viewer: with --discard-payload most image bytes
     * should be dropped in the kernel, the rest came through the buffer. */
    uint64_t img_bytes = 0, img_dropped = 0;
    for (int i = 0; i < t->ncl; i++) {
        if (t->cl[i].kind != K_VIEWER) continue;
        img_bytes += t->cl[i].stats.frame_bytes;
        img_dropped += t->cl[i].stats.payload_bytes_discarded;
    }
    printf(",\n    \"skipped_across_reconnect\": %llu, \"lost\": %llu, \"bad_size\": %llu, \"final_state_missing\": ",
           (unsigned long long)dropped_rc, (unsigned long long)lost, (unsigned long long)t->bad_frames);
    if (t->final_missing >= 0) printf("%ld", t->final_missing);
    else printf("null");
    printf(",\n    \"image_bytes_run\": %llu, \"image_bytes_dropped_in_kernel\": %llu},\n", (unsigned long long)img_bytes,
           (unsigned long long)img_dropped);
    /* Errors: ERROR replies by protocol code, summed over every client. */
    uint64_t by[WIRE_ERROR_COUNT] = { 0 }, reconnects = 0;
    for (int i = 0; i < t->ncl; i++) {
        const blush_client_stats *st = &t->cl[i].stats;
        for (int j = 0; j < WIRE_ERROR_COUNT; j++) by[j] += st->errors_by_code[j];
        reconnects += st->reconnects;
    }
    printf("  \"errors\": {");
    k = 0;
    for (int j = 1; j < WIRE_ERROR_COUNT; j++)
        if (by[j]) printf("%s\"%s\": %llu", k++ ? ", " : "", blush_client_remote_name(j), (unsigned long long)by[j]);
    printf("%s\"local\": %llu, \"setup\": %llu},\n", k ? ", " : "", (unsigned long long)t->local_errors,
           (unsigned long long)t->setup_failures);
    printf("  \"reconnects\": %llu,\n", (unsigned long long)reconnects);
    /* Per client that lost its connection after setup: each loss's gap to
     * its first frame (viewer) or READY (operator); null if none came. */
    double rmax = NAN;
    int nr = 0;
    for (int i = 0; i < t->ncl; i++)
        for (int j = 0; j < t->cl[i].nrgap && j < MAX_RGAPS; j++) {
            nr++;
            if (!(t->cl[i].rgap_ms[j] <= rmax)) rmax = t->cl[i].rgap_ms[j];
        }
    printf("  \"reconnect_gap_ms\": {\"n\": %d, \"max\": ", nr);
    print_num(rmax);
    printf(", \"per_client\": [");
    k = 0;
    for (int i = 0; i < t->ncl; i++) {
        lc *x = &t->cl[i];
        if (!x->nlost) continue;
        printf("%s\n    {\"client\": %d, \"kind\": \"%s\", \"losses\": %d, \"gaps\": [", k++ ? "," : "", i,
               x->kind == K_OPERATOR ? "operator" : x->kind == K_VIEWER ? "viewer" : x->kind == K_CHURN ? "churn" : "stalled",
               x->nlost);
        for (int j = 0; j < x->nrgap && j < MAX_RGAPS; j++) printf("%s%.3f", j ? ", " : "", x->rgap_ms[j]);
        if (x->t_lost) printf("%snull", x->nrgap ? ", " : "");
        printf("]}");
    }
    printf("%s]},\n", k ? "\n  " : "");
    printf("  \"client_cpu_percent\": ");
    print_num(win > 0 ? (t->self1 - t->self0) / win * 100 : NAN);
    printf(",\n  \"server\": ");
    if (t->server_pid > 0) {
        printf("{\"pid\": %ld, \"cpu_percent\": ", t->server_pid);
        print_num(win > 0 ? (t->cpu1 - t->cpu0) / win * 100 : NAN);
        printf(", \"rss_kb\": {\"start\": %ld, \"end\": %ld, \"max\": %ld}}\n", t->rss_start, t->rss_end, t->rss_max);
    } else {
        printf("null\n");
    }
    printf("}\n");
    fflush(stdout);

    /* One line for a person, on stderr: the JSON is for programs. */
    uint64_t nerr = t->local_errors + t->setup_failures;
    for (int j = 1; j < WIRE_ERROR_COUNT; j++) nerr += by[j];
    char cpu[96];
    if (t->server_pid > 0)
        snprintf(cpu, sizeof cpu, "server CPU %.0f%%, client %.0f%%", win > 0 ? (t->cpu1 - t->cpu0) / win * 100 : 0.0,
                 win > 0 ? (t->self1 - t->self0) / win * 100 : 0.0);
    else
        snprintf(cpu, sizeof cpu, "client CPU %.0f%% (server CPU: --server-pid)",
                 win > 0 ? (t->self1 - t->self0) / win * 100 : 0.0);
    char lat[96];
    const samples *le = t->lat_e2e.n ? &t->lat_e2e : &t->lat_server;
    if (le->n)
        snprintf(lat, sizeof lat, "%s p50 %.2f p99 %.2f ms", le == &t->lat_e2e ? "end-to-end" : "server-side",
                 pct(le, 50), pct(le, 99));
    else
        snprintf(lat, sizeof lat, "no latency (no frames)");
    char problems[256] = "";
    size_t pn = 0;
    if (nerr) pn += (size_t)snprintf(problems + pn, sizeof problems - pn, "%s%llu errors", pn ? ", " : "", (unsigned long long)nerr);
    if (lost)
        pn += (size_t)snprintf(problems + pn, sizeof problems - pn, "%s%llu lost (bad size %llu, final state missing %ld)",
                               pn ? ", " : "", (unsigned long long)lost, (unsigned long long)t->bad_frames,
                               t->final_missing > 0 ? t->final_missing : 0L);
    if (nv && !(fmin > 0))
        pn += (size_t)snprintf(problems + pn, sizeof problems - pn, "%sa viewer got no frame", pn ? ", " : "");
    if (reconnects)
        pn += (size_t)snprintf(problems + pn, sizeof problems - pn, "%s%llu reconnects", pn ? ", " : "",
                               (unsigned long long)reconnects);
    fprintf(stderr,
            "blush-client loadtest: %s: %d viewers of %dx%d %s at %.1f fps (min %.1f, at most %d), %s, %s, "
            "%.0f%% of states skipped by latest-wins, %llu errors, %llu lost%s%s\n",
            pn ? "PROBLEMS" : "ok", nv, sw, sh, blush_client_content_name(t->content), nv ? fsum / nv : 0.0,
            nv ? fmin : 0.0, sf, lat, cpu, frames + dropped ? 100.0 * (double)dropped / (double)(frames + dropped) : 0.0,
            (unsigned long long)nerr, (unsigned long long)lost, pn ? ": " : "", problems);
}

static void help(void)
{
    printf("usage: blush-client [--connect HOST:PORT] loadtest SUBJECT[/INSTANCE]\n"
           "           [--viewers N] [--instances K] [--stall S] [--content C] [--encoding E]\n"
           "           [--size WxH] [--fps N] [--rate HZ] [--timeline FILE] [--duration S]\n"
           "           [--warmup S] [--server-pid PID] [--churn K] [--churn-max N]\n"
           "           [--metrics HOST:PORT] [--no-operator] [--discard-payload]\n"
           "           [--operator-connect HOST:PORT]\n\n"
           "Runs K shared rigs (instances INSTANCE-0..K-1, default \"loadtest\"), each\n"
           "driven by one operator at --rate Hz (default 60; a --timeline looped, or a\n"
           "sine on the subject's first basis), and N viewers (default 16) spread over\n"
           "them, subscribed with --content (hemoglobin), --encoding (f16), --size (0 =\n"
           "the subject's), --fps (0 = the server's maximum). --stall S adds S viewers\n"
           "that subscribe and then never read. All clients share one thread and loop.\n"
           "After every viewer is subscribed and --warmup s (1) passed, measures for\n"
           "--duration s (10) and prints JSON: fps per viewer, state-to-frame latency\n"
           "p50/p95/p99/max (server-side t_ready-t_state; end-to-end via the PING/PONG\n"
           "clock offset; send-to-frame from the operator's send time), states skipped\n"
           "by latest-wins (state_seq gaps, no frame lost; seq-0 frames of a restarted\n"
           "server's fresh instance are no reference, gaps across a reconnect are\n"
           "counted apart), real losses (frames of a wrong size; viewers that never get\n"
           "the final state each operator sends after the window), the largest interval\n"
           "between two frames per viewer (max_frame_gap_ms), errors by code, reconnects\n"
           "and each client's reconnect gap (loss to its first frame, or to READY for an\n"
           "operator); with --server-pid, the server's CPU%% and RSS (start/end/max) over\n"
           "the window. --churn K adds K clients that loop OPEN, SUBSCRIBE at a random\n"
           "size (16..--churn-max, default 1024, each side), first FRAME, UNSUBSCRIBE,\n"
           "then 1-16 such cycles per rig before CLOSE, a quarter of the rigs shared;\n"
           "\"churn\" counts subscribe cycles. --metrics HOST:PORT (blushd's --metrics)\n"
           "scrapes /metrics at the window's start and end and adds \"stages_ms\": each\n"
           "server stage of a frame (schedule, queue, eval, encode, hold, write, total)\n"
           "as p50/p90/p99 interpolated inside the histogram buckets, and max as its\n"
           "bucket's bound; with the client's ready_to_receive and end_to_end (exact);\n"
           "the same as a table on stderr. The server's histograms count every\n"
           "client's frames: run one generator per server for a clean breakdown.\n"
           "--no-operator opens the instances but sends no state: viewers only, for\n"
           "a second generator process on the instances another one drives.\n"
           "--operator-connect HOST:PORT puts the operators on that server and the\n"
           "viewers on --connect's: two replicas of one blushd --bus stage, so\n"
           "send-to-frame is the operator-to-viewer time across the bus.\n"
           "--content state: viewers take STATE messages (content 4) as their frames;\n"
           "only end_to_end and send_to_frame are timed (a STATE has no t_ready).\n"
           "--discard-payload (for load generation): viewers read each FRAME's header\n"
           "and fixed fields and have the kernel drop the image (TCP recv MSG_TRUNC, no\n"
           "copy into the process); the bytes still leave the socket as it is read, so\n"
           "the server's flow control is unchanged. Frame size checks (bad_size) use\n"
           "the declared image size. On a unix: socket the images are read as usual.\n"
           "Besides the JSON on stdout (every field: docs/CLIENT.md), one line for a\n"
           "person on stderr: ok or PROBLEMS, viewers, fps, latency p50/p99, CPU,\n"
           "skipped states, errors, losses.\n");
}

int bcli_loadtest_main(int argc, char **argv)
{
    if (bcli_wants_help(argc, argv)) {
        help();
        return BCLI_OK;
    }
    lt t;
    memset(&t, 0, sizeof t);
    t.nviewers = 16;
    t.ninst = 1;
    t.content = BLUSH_CLIENT_CONTENT_HEMOGLOBIN;
    t.encoding = BLUSH_CLIENT_ENC_F16;
    t.rate = 60;
    t.duration = 10;
    t.warmup = 1;
    t.churn_max = 1024;
    const char *target = NULL, *tlpath = NULL;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        long l;
        if (!strcmp(a, "--viewers") && v) {
            if (bcli_parse_int(v, 0, 100000, &l) < 0) return bcli_usage_error("loadtest", "--viewers \"%s\" is not 0..100000", v);
            t.nviewers = (int)l;
            i++;
        } else if (!strcmp(a, "--instances") && v) {
            if (bcli_parse_int(v, 1, 10000, &l) < 0) return bcli_usage_error("loadtest", "--instances \"%s\" is not 1..10000", v);
            t.ninst = (int)l;
            i++;
        } else if (!strcmp(a, "--stall") && v) {
            if (bcli_parse_int(v, 0, 100000, &l) < 0) return bcli_usage_error("loadtest", "--stall \"%s\" is not 0..100000", v);
            t.nstall = (int)l;
            i++;
        } else if (!strcmp(a, "--content") && v) {
            if (!(t.content = blush_client_content_parse(v))) return bcli_usage_error("loadtest", "--content \"%s\" unknown", v);
            i++;
        } else if (!strcmp(a, "--encoding") && v) {
            if (!(t.encoding = blush_client_encoding_parse(v))) return bcli_usage_error("loadtest", "--encoding \"%s\" unknown", v);
            i++;
        } else if (!strcmp(a, "--size") && v) {
            if (bcli_parse_size(v, &t.width, &t.height) < 0) return bcli_usage_error("loadtest", "--size \"%s\" is not WxH", v);
            i++;
        } else if (!strcmp(a, "--fps") && v) {
            if (bcli_parse_int(v, 0, 65535, &l) < 0) return bcli_usage_error("loadtest", "--fps \"%s\" is not 0..65535", v);
            t.fps = (int)l;
            i++;
        } else if (!strcmp(a, "--rate") && v) {
            if (bcli_parse_double(v, 0.1, 1000, &t.rate) < 0) return bcli_usage_error("loadtest", "--rate \"%s\" is not 0.1..1000", v);
            i++;
        } else if (!strcmp(a, "--duration") && v) {
            if (bcli_parse_double(v, 0.1, 86400, &t.duration) < 0) return bcli_usage_error("loadtest", "--duration \"%s\" is not seconds", v);
            i++;
        } else if (!strcmp(a, "--warmup") && v) {
            if (bcli_parse_double(v, 0, 3600, &t.warmup) < 0) return bcli_usage_error("loadtest", "--warmup \"%s\" is not seconds", v);
            i++;
        } else if (!strcmp(a, "--timeline") && v) {
            tlpath = v;
            i++;
        } else if (!strcmp(a, "--churn") && v) {
            if (bcli_parse_int(v, 0, 10000, &l) < 0) return bcli_usage_error("loadtest", "--churn \"%s\" is not 0..10000", v);
            t.nchurn = (int)l;
            i++;
        } else if (!strcmp(a, "--churn-max") && v) {
            if (bcli_parse_int(v, 16, 65535, &l) < 0) return bcli_usage_error("loadtest", "--churn-max \"%s\" is not 16..65535", v);
            t.churn_max = (int)l;
            i++;
        } else if (!strcmp(a, "--operator-connect") && v) {
            const char *colon = strrchr(v, ':');
            if (!colon || colon == v || (size_t)(colon - v) >= sizeof t.op_host || bcli_parse_int(colon + 1, 1, 65535, &l) < 0)
                return bcli_usage_error("loadtest", "--operator-connect \"%s\" is not HOST:PORT", v);
            memcpy(t.op_host, v, (size_t)(colon - v));
            t.op_host[colon - v] = 0;
            t.op_port = (int)l;
            i++;
        } else if (!strcmp(a, "--no-operator")) {
            t.no_operator = 1;
        } else if (!strcmp(a, "--discard-payload")) {
            t.discard_payload = 1;
        } else if (!strcmp(a, "--metrics") && v) {
            if (!strchr(v, ':')) return bcli_usage_error("loadtest", "--metrics \"%s\" is not HOST:PORT", v);
            t.metrics = v;
            i++;
        } else if (!strcmp(a, "--server-pid") && v) {
            if (bcli_parse_int(v, 1, 1L << 30, &t.server_pid) < 0) return bcli_usage_error("loadtest", "--server-pid \"%s\" is not a pid", v);
            i++;
        } else if (a[0] == '-') return bcli_usage_error("loadtest", "unknown option \"%s\"", a);
        else if (!target) target = a;
        else return bcli_usage_error("loadtest", "unexpected argument \"%s\"", a);
    }
    if (!target) return bcli_usage_error("loadtest", "missing SUBJECT[/INSTANCE]");
    if (bcli_parse_target(target, t.subject, t.inst_prefix) < 0)
        return bcli_usage_error("loadtest", "\"%s\" is not SUBJECT[/INSTANCE]", target);
    if (!t.inst_prefix[0]) snprintf(t.inst_prefix, sizeof t.inst_prefix, "loadtest");
    if (strlen(t.inst_prefix) > 56) return bcli_usage_error("loadtest", "instance name too long for a -K suffix");
    if (t.content != BLUSH_CLIENT_CONTENT_STATE && !wire_combo_supported(t.content, t.encoding))
        return bcli_usage_error("loadtest", "content %s cannot be sent as %s", blush_client_content_name(t.content),
                                blush_client_encoding_name(t.encoding));
    blush_client_error err;
    if (tlpath && blush_client_timeline_load(tlpath, &t.tl, &err) < 0) {
        bcli_error("loadtest: %s", err.msg);
        return BCLI_FAIL;
    }
    t.insts = calloc((size_t)t.ninst, sizeof *t.insts);
    t.ncl = t.ninst + t.nviewers + t.nstall + t.nchurn;
    t.cl = calloc((size_t)t.ncl, sizeof *t.cl);
    if (!t.insts || !t.cl) {
        bcli_error("loadtest: out of memory");
        return BCLI_FAIL;
    }
    /* Prefix <= 56 bytes and i < 10000 (--instances): "-9999" fits in 64;
     * the bounds are spelled out so the compiler sees no truncation. */
    for (int i = 0; i < t.ninst; i++)
        snprintf(t.insts[i].name, sizeof t.insts[i].name, "%.56s-%d", t.inst_prefix, i % 100000);

    uv_loop_t loop;
    uv_loop_init(&loop);
    t.loop = &loop;
    t.nsubscribed_needed = t.nviewers + t.nstall;
    int rc = BCLI_OK;
    for (int i = 0; i < t.ncl; i++) {
        lc *x = &t.cl[i];
        x->t = &t;
        x->index = i;
        x->kind = i < t.ninst ? K_OPERATOR : i < t.ninst + t.nviewers ? K_VIEWER
                : i < t.ninst + t.nviewers + t.nstall ? K_STALL : K_CHURN;
        x->inst = i < t.ninst ? i : (i - t.ninst) % t.ninst;
        blush_client_config cfg;
        bcli_config(&cfg);
        char name[64];
        static const char *const kinds[] = { "op", "view", "stall", "churn" };
        snprintf(name, sizeof name, "loadtest-%s-%d", kinds[x->kind], i);
        cfg.name = name;
        if (x->kind == K_OPERATOR && t.op_host[0]) {
            cfg.host = t.op_host;
            cfg.port = t.op_port;
        }
        cfg.on_event = on_event;
        cfg.on_frame = x->kind == K_VIEWER ? on_frame : x->kind == K_CHURN ? churn_frame : NULL;
        if (x->kind == K_VIEWER && t.content == BLUSH_CLIENT_CONTENT_STATE) cfg.on_state = on_state;
        cfg.user = x;
        if (x->kind != K_VIEWER) cfg.sync_ms = -1; /* only viewers need the clock */
        /* Viewers only: churn clients look at nothing but the first frame,
         * stalled ones read nothing. */
        if (x->kind == K_VIEWER) cfg.discard_payload = t.discard_payload;
        if (blush_client_create(&loop, &cfg, &x->c, &err) < 0) {
            bcli_error("loadtest: %s", err.msg);
            rc = BCLI_FAIL;
            t.ncl = i;
            break;
        }
        if (x->kind == K_CHURN) {
            x->rng = 0x9e3779b9u ^ (uint32_t)(i * 2654435761u);
            if (!x->rng) x->rng = 1;
            uv_timer_init(&loop, &x->timer);
            x->timer_init = 1;
            x->timer.data = x;
            churn_again(x);
            continue;
        }
        blush_client_open(x->c, t.subject, t.insts[x->inst].name, on_open, x, &x->rig);
        if (x->kind != K_OPERATOR) {
            blush_client_sub_params sp = { .content = t.content, .encoding = t.encoding, .width = t.width,
                                           .height = t.height, .max_fps = t.fps };
            blush_client_subscribe(x->c, x->rig, &sp, on_sub, x, &x->stream);
        }
    }
    uv_timer_init(&loop, &t.ctl);
    t.ctl.data = &t;
    t.t_win0 = blush_client_now(); /* setup deadline base until the window starts */
    uv_timer_start(&t.ctl, on_ctl, 100, 100);
    bcli_signals_start(&loop, &t.sig, on_signal, &t);
    check_all_ready(&t);
    if (rc != BCLI_OK) stop_all(&t);
    bcli_drain(&loop);
    uv_loop_close(&loop);
    if (t.phase == PH_DONE && !t.aborted && t.t_win1 > t.t_win0 && rc == BCLI_OK) {
        report(&t);
    } else if (rc == BCLI_OK) {
        bcli_error("loadtest: aborted before the measurement window ended");
        rc = BCLI_FAIL;
    }
    free(t.lat_server.v);
    free(t.lat_e2e.v);
    free(t.lat_send.v);
    free(t.lat_ready_recv.v);
    free(t.insts);
    free(t.cl);
    blush_client_timeline_free(t.tl);
    return rc;
}
