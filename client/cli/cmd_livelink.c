/* blush-client livelink: what a phone running Live Link Face would send.
 *
 *   livelink send FILE.gesichter --to HOST:PORT [--rate 60] [--loop]
 *       replays a packet recording over UDP, one datagram per frame;
 *   livelink bench SUBJECT/INSTANCE --to HOST:PORT [--seconds S] [--rate 60]
 *       measures UDP packet -> STATE and UDP packet -> hemoglobin frame on
 *       the rig that blushd --livelink-rig drives. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "bcli.h"
#include "wire.h"

static int parse_to(const char *s, struct sockaddr_storage *ss)
{
    char host[256];
    const char *colon = strrchr(s, ':');
    if (!colon || colon == s || (size_t)(colon - s) >= sizeof host) return -1;
    memcpy(host, s, (size_t)(colon - s));
    host[colon - s] = 0;
    long port;
    if (bcli_parse_int(colon + 1, 1, 65535, &port) < 0) return -1;
    if (!strcmp(host, "localhost")) snprintf(host, sizeof host, "127.0.0.1");
    if (host[0] == '[') {
        size_t L = strlen(host);
        if (L < 3 || host[L - 1] != ']') return -1;
        host[L - 1] = 0;
        return uv_ip6_addr(host + 1, (int)port, (struct sockaddr_in6 *)ss) == 0 ? 0 : -1;
    }
    return uv_ip4_addr(host, (int)port, (struct sockaddr_in *)ss) == 0 ? 0 : -1;
}

/* ------------------------------------------------------------------ */
/* send                                                                */

/* What each command here runs on, the first member of its state (so a
 * callback's user pointer is one too): the client (none for send), the
 * UDP socket (none for calibrate), the timer and the signals; stopped
 * once, by ll_stop. */
typedef struct ll_run {
    blush_client *c;
    uv_udp_t udp;
    uv_timer_t timer;
    bcli_signals sig;
    int udp_on, done, rc;
} ll_run;

/* Returns 0 when it had stopped already. */
static int ll_stop(ll_run *r, int rc)
{
    if (r->done) return 0;
    r->done = 1;
    r->rc = rc;
    uv_timer_stop(&r->timer);
    uv_close((uv_handle_t *)&r->timer, NULL);
    if (r->udp_on) uv_close((uv_handle_t *)&r->udp, NULL);
    bcli_signals_stop(&r->sig);
    if (r->c) blush_client_destroy(r->c);
    return 1;
}

static void ll_on_signal(void *user) { ll_stop(user, BCLI_OK); }

/* The benches' OPEN and SUBSCRIBE answers: a refusal ends the bench. */
static int ll_bench_refused(void *user, int status, const blush_client_error *e)
{
    if (status >= 0) return 0;
    bcli_error("livelink bench: %s", e ? e->msg : blush_client_strerror(status));
    ll_stop(user, BCLI_FAIL);
    return 1;
}

static void ll_bench_on_open(blush_client *c, int status, const blush_client_error *e, uint32_t rig,
                             const blush_client_rig_info *info, void *user)
{
    (void)c;
    (void)rig;
    (void)info;
    ll_bench_refused(user, status, e);
}

typedef struct sender {
    ll_run io;
    struct sockaddr_storage to;
    blush_client_recording *rec;
    int loop, quiet;
    long next, sent, loops;
    int32_t frame_span; /* frames the recording covers: the offset per loop */
    uint8_t buf[BLUSH_CLIENT_LL_MAX_PACKET];
} sender;


static void send_tick(uv_timer_t *t)
{
    sender *s = t->data;
    if (s->io.done) return;
    if (s->next >= s->rec->n) {
        if (!s->loop) {
            fprintf(stderr, "blush-client livelink send: %ld datagrams sent\n", s->sent);
            ll_stop(&s->io, BCLI_OK);
            return;
        }
        s->next = 0;
        s->loops++;
    }
    const uint8_t *pkt = s->rec->packet[s->next];
    size_t len = s->rec->len[s->next];
    s->next++;
    if (s->loops > 0) {
        /* On a loop the frame numbers would go back in time and the server
         * would drop the packets as reordered: re-stamp them forward. */
        wire_ll_packet p;
        if (wire_ll_parse(pkt, len, &p) == 0) {
            p.frame += (int32_t)(s->loops * s->frame_span);
            int n = wire_ll_write(&p, s->buf, sizeof s->buf);
            if (n > 0) { pkt = s->buf; len = (size_t)n; }
        }
    }
    /* uv_udp_try_send: a datagram either goes now or is dropped, as a phone
     * would drop it; nothing queues behind a slow network. */
    uv_buf_t b = uv_buf_init((char *)pkt, (unsigned)len);
    int rc = uv_udp_try_send(&s->io.udp, &b, 1, (const struct sockaddr *)&s->to);
    if (rc >= 0) s->sent++;
    else if (!s->quiet) fprintf(stderr, "blush-client livelink send: datagram %ld: %s\n", s->next - 1, uv_strerror(rc));
}

static int cmd_send(int argc, char **argv)
{
    if (bcli_wants_help(argc, argv)) {
        printf("usage: blush-client livelink send FILE.gesichter --to HOST:PORT [--rate HZ] [--loop] [--quiet]\n"
               "                                   [--partial]\n\n"
               "Replays a Live Link Face packet recording (.gesichter: gzip, think-biq/LLV's\n"
               "container) as UDP datagrams to HOST:PORT, one every 1/HZ s (default 60), as\n"
               "the phone app would send them: point it at blushd --livelink. --loop repeats\n"
               "until SIGINT/SIGTERM, moving the frame numbers forward on each loop so the\n"
               "server does not drop the repeats as reordered. A recording cut short (an\n"
               "interrupted copy: it ends inside a frame) is refused unless --partial, which\n"
               "plays the whole frames before the cut.\n");
        return BCLI_OK;
    }
    static sender s;
    memset(&s, 0, sizeof s);
    const char *file = NULL, *to = NULL;
    double rate = 60;
    int partial = 0;
    for (int i = 2; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--to") && v) { to = v; i++; }
        else if (!strcmp(a, "--rate") && v) {
            if (bcli_parse_double(v, 0.1, 10000, &rate) < 0) return bcli_usage_error("livelink send", "--rate \"%s\" is not 0.1..10000 Hz", v);
            i++;
        } else if (!strcmp(a, "--loop")) s.loop = 1;
        else if (!strcmp(a, "--quiet")) s.quiet = 1;
        else if (!strcmp(a, "--partial")) partial = 1;
        else if (a[0] == '-') return bcli_usage_error("livelink send", "unknown option \"%s\"", a);
        else if (!file) file = a;
        else return bcli_usage_error("livelink send", "unexpected argument \"%s\"", a);
    }
    if (!file || !to) return bcli_usage_error("livelink send", "needs FILE.gesichter and --to HOST:PORT");
    if (parse_to(to, &s.to) < 0) return bcli_usage_error("livelink send", "--to \"%s\" is not HOST:PORT", to);
    blush_client_error err;
    if (blush_client_recording_load_ex(file, partial, &s.rec, &err) < 0) {
        int cut = strstr(err.msg, "cut short") && strstr(err.msg, "played");
        bcli_error("livelink send: %s%s", err.msg, cut ? " (--partial plays them)" : "");
        return BCLI_FAIL;
    }
    if (s.rec->cut)
        fprintf(stderr, "blush-client livelink send: %s is cut short: playing its %d whole frames of the %u announced\n",
                file, s.rec->n, s.rec->declared);
    wire_ll_packet first, last;
    if (wire_ll_parse(s.rec->packet[0], s.rec->len[0], &first) == 0 &&
        wire_ll_parse(s.rec->packet[s.rec->n - 1], s.rec->len[s.rec->n - 1], &last) == 0)
        s.frame_span = last.frame - first.frame + 1;
    if (s.frame_span <= 0) s.frame_span = s.rec->n;
    uv_loop_t loop;
    uv_loop_init(&loop);
    uv_udp_init(&loop, &s.io.udp);
    s.io.udp_on = 1;
    uv_timer_init(&loop, &s.io.timer);
    s.io.timer.data = &s;
    uint64_t period_us = (uint64_t)llround(1e6 / rate);
    /* libuv timers tick in milliseconds: above 1 kHz several datagrams go
     * per tick, keeping the average rate. */
    uint64_t ms = period_us / 1000 ? period_us / 1000 : 1;
    uv_timer_start(&s.io.timer, send_tick, 0, ms);
    bcli_signals_start(&loop, &s.io.sig, ll_on_signal, &s);
    fprintf(stderr, "blush-client livelink send: %s: %d datagrams to %s at %g Hz%s\n", file, s.rec->n, to,
            1000.0 / (double)ms, s.loop ? ", looping" : "");
    bcli_drain(&loop);
    uv_loop_close(&loop);
    blush_client_recording_free(s.rec);
    return s.io.rc;
}

/* ------------------------------------------------------------------ */
/* bench                                                               */

/* Each bench packet carries its number in eyeBlinkLeft as k / 2^14 (exact
 * in f32), so the STATE that shows it names the packet. */
#define BENCH_CODE 16384.0f
#define BENCH_MAX 16000

typedef struct bench {
    ll_run io;
    struct sockaddr_storage to;
    uint32_t rig, st_state, st_hb;
    int started, done, rc;
    long k, npackets;
    uint64_t t_send[BENCH_MAX];
    uint32_t seq_of[BENCH_MAX];  /* state_seq the STATE of packet k carried */
    double lat_state[BENCH_MAX], lat_frame[BENCH_MAX];
    int nstate, nframe;
    double t_end;
    uint8_t buf[512];
} bench;


static void bench_tick(uv_timer_t *t)
{
    bench *b = t->data;
    if (b->io.done || !b->started) return;
    if (b->k >= b->npackets) {
        /* Half a second for the last replies, then report. */
        if (bcli_now_s() > b->t_end + 0.5) ll_stop(&b->io, BCLI_OK);
        return;
    }
    wire_ll_packet p;
    memset(&p, 0, sizeof p);
    p.device = wire_cstr("blush-client-livelink-bench");
    p.subject = wire_cstr("bench");
    p.frame = (int32_t)b->k;
    p.rate_num = 60;
    p.rate_den = 1;
    p.count = WIRE_NCURVES;
    p.curves[0] = (float)(b->k + 1) / BENCH_CODE;
    /* A moving smile and jaw: the derived happiness, so the hemoglobin,
     * changes with every packet. */
    p.curves[23] = p.curves[24] = 0.5f + 0.45f * sinf(0.21f * (float)b->k);
    p.curves[17] = 0.3f + 0.25f * sinf(0.13f * (float)b->k);
    int n = wire_ll_write(&p, b->buf, sizeof b->buf);
    uv_buf_t ub = uv_buf_init((char *)b->buf, (unsigned)n);
    b->t_send[b->k] = blush_client_now();
    if (uv_udp_try_send(&b->io.udp, &ub, 1, (const struct sockaddr *)&b->to) < 0) b->t_send[b->k] = 0;
    b->k++;
    if (b->k == b->npackets) b->t_end = bcli_now_s();
}

static void bench_on_state(blush_client *c, const blush_client_state_msg *s, void *user)
{
    (void)c;
    bench *b = user;
    if (s->curves.n < 1) return;
    float code = s->curves.values[0] * BENCH_CODE;
    long k = lroundf(code) - 1;
    if (k < 0 || k >= b->k || fabsf(code - (float)(k + 1)) > 1e-3f || !b->t_send[k]) return;
    b->seq_of[k] = s->state_seq;
    if (b->nstate < BENCH_MAX) b->lat_state[b->nstate++] = (double)(s->t_recv - b->t_send[k]) / 1e6;
}

static void bench_on_frame(blush_client *c, const blush_client_frame *f, void *user)
{
    (void)c;
    bench *b = user;
    /* The packet whose STATE carried this frame's seq. */
    for (long k = b->k - 1; k >= 0 && k >= b->k - 240; k--)
        if (b->seq_of[k] == f->state_seq && b->t_send[k]) {
            if (b->nframe < BENCH_MAX) b->lat_frame[b->nframe++] = (double)(f->t_recv - b->t_send[k]) / 1e6;
            b->t_send[k] = 0; /* one frame per packet */
            return;
        }
}

static void bench_on_sub(blush_client *c, int status, const blush_client_error *e, uint32_t stream,
                         const blush_client_sub_params *p, void *user)
{
    (void)c;
    (void)p;
    bench *b = user;
    if (ll_bench_refused(user, status, e)) return;
    if (stream == b->st_hb) b->started = 1; /* both streams are up (in order) */
}

static int cmp_d(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return x < y ? -1 : x > y;
}

static double pct(double *v, int n, double p)
{
    if (n <= 0) return NAN;
    int k = (int)ceil(p / 100.0 * n);
    return v[k < 1 ? 0 : k - 1];
}

/* ------------------------------------------------------------------ */
/* bench --rigs: filters side by side                                  */

/* Each rig of --rigs NAME=SUBJECT/INSTANCE gets the same noisy packets
 * under its subject name, so one server run with one --livelink-rig per
 * filter (NAME=SUBJECT/INSTANCE@FILTER) compares them on the same input.
 * A STATE names its packet by state_seq: the receiver counts the packets
 * it applied to the rig, from the seq of the first STATE seen. */
#define FB_RIGS 8
#define FB_MAX 4096

typedef struct fb_rig {
    char name[64], subject[BLUSH_CLIENT_SUBJECT_MAX], instance[BLUSH_CLIENT_SUBJECT_MAX];
    uint32_t rig, stream;
    int subscribed, have_seq0;
    uint32_t seq0;
    double lat[FB_MAX];
    int nlat;
    float out[FB_MAX];  /* mouthSmileLeft as the STATE of packet k showed it; NaN: none */
} fb_rig;

typedef struct fbench {
    ll_run io;
    struct sockaddr_storage to;
    fb_rig r[FB_RIGS];
    int nr, done, rc, started;
    long k, npackets;
    double noise, t_end;
    uint64_t t_send[FB_MAX];
    float clean[FB_MAX], noisy[FB_MAX];
    uint8_t buf[512];
} fbench;


/* A smooth performance (two slow sines on the smile) plus Gaussian noise
 * of sigma --noise, from a fixed seed so runs compare. */
static void fb_signal(fbench *b)
{
    uint64_t s = 0x9e3779b97f4a7c15ull;
    for (long k = 0; k < b->npackets; k++) {
        double t = (double)k / 60.0;
        b->clean[k] = (float)(0.5 + 0.3 * sin(2 * M_PI * 0.7 * t) + 0.1 * sin(2 * M_PI * 1.9 * t));
        s = s * 6364136223846793005ull + 1442695040888963407ull;
        double u1 = ((double)(s >> 11) + 0.5) / 9007199254740992.0;
        s = s * 6364136223846793005ull + 1442695040888963407ull;
        double u2 = ((double)(s >> 11) + 0.5) / 9007199254740992.0;
        double g = sqrt(-2 * log(u1)) * cos(2 * M_PI * u2);
        double v = b->clean[k] + b->noise * g;
        b->noisy[k] = (float)(v < 0 ? 0 : v > 1 ? 1 : v);
    }
}

static void fb_tick(uv_timer_t *t)
{
    fbench *b = t->data;
    if (b->io.done || !b->started) return;
    if (b->k >= b->npackets) {
        if (bcli_now_s() > b->t_end + 0.5) ll_stop(&b->io, BCLI_OK);
        return;
    }
    b->t_send[b->k] = blush_client_now();
    for (int i = 0; i < b->nr; i++) {
        wire_ll_packet p;
        memset(&p, 0, sizeof p);
        char dev[80];
        snprintf(dev, sizeof dev, "blush-client-bench-%s", b->r[i].name);
        p.device = wire_cstr(dev);
        p.subject = wire_cstr(b->r[i].name);
        p.frame = (int32_t)b->k;
        p.rate_num = 60;
        p.rate_den = 1;
        p.count = WIRE_NCURVES;
        p.curves[23] = p.curves[24] = b->noisy[b->k];
        int n = wire_ll_write(&p, b->buf, sizeof b->buf);
        uv_buf_t ub = uv_buf_init((char *)b->buf, (unsigned)n);
        uv_udp_try_send(&b->io.udp, &ub, 1, (const struct sockaddr *)&b->to);
    }
    b->k++;
    if (b->k == b->npackets) b->t_end = bcli_now_s();
}

static void fb_on_state(blush_client *c, const blush_client_state_msg *s, void *user)
{
    (void)c;
    fbench *b = user;
    for (int i = 0; i < b->nr; i++) {
        fb_rig *r = &b->r[i];
        if (r->stream != s->stream) continue;
        if (!r->have_seq0) {
            r->have_seq0 = 1;
            r->seq0 = s->state_seq;
            int all = 1;
            for (int j = 0; j < b->nr; j++) all &= b->r[j].have_seq0;
            if (all) b->started = 1;
            return;
        }
        long k = (long)(s->state_seq - r->seq0) - 1;
        if (k < 0 || k >= b->k || s->curves.n < WIRE_NCURVES) return;
        r->out[k] = s->curves.values[23];
        if (r->nlat < FB_MAX) r->lat[r->nlat++] = (double)(s->t_recv - b->t_send[k]) / 1e6;
        return;
    }
}

static void fb_on_sub(blush_client *c, int status, const blush_client_error *e, uint32_t stream,
                      const blush_client_sub_params *p, void *user)
{
    (void)c;
    (void)p;
    (void)stream;
    ll_bench_refused(user, status, e);
}

/* RMS of the second difference over packets whose three STATEs were seen:
 * near 0 for the smooth performance, sigma * sqrt(6) for white noise. */
static double fb_jitter(const float *y, long n)
{
    double s = 0;
    long m = 0;
    for (long k = 1; k + 1 < n; k++) {
        if (isnan(y[k - 1]) || isnan(y[k]) || isnan(y[k + 1])) continue;
        double d = (double)y[k + 1] - 2.0 * y[k] + y[k - 1];
        s += d * d;
        m++;
    }
    return m ? sqrt(s / (double)m) : NAN;
}

/* The delay (in packets, 0..30) that best lines y up with the clean
 * signal, and the RMS error there. */
static int fb_lag(const float *y, const float *clean, long n, double *rms)
{
    int best = 0;
    double bestv = INFINITY;
    for (int L = 0; L <= 30; L++) {
        double s = 0;
        long m = 0;
        for (long k = 60 + L; k < n; k++) {
            if (isnan(y[k])) continue;
            double d = (double)y[k] - clean[k - L];
            s += d * d;
            m++;
        }
        if (m && s / (double)m < bestv) { bestv = s / (double)m; best = L; }
    }
    *rms = sqrt(bestv);
    return best;
}

static int cmd_bench_rigs(const char *rigs, const char *to, double seconds, double noise, long fps)
{
    static fbench b;
    memset(&b, 0, sizeof b);
    b.noise = noise;
    char list[1024];
    snprintf(list, sizeof list, "%s", rigs);
    for (char *p = list, *tok; (tok = strsep(&p, ",")) != NULL;) {
        char *eq = strchr(tok, '=');
        if (!eq || eq == tok || (size_t)(eq - tok) >= sizeof b.r[0].name || b.nr == FB_RIGS)
            return bcli_usage_error("livelink bench", "--rigs \"%s\": expected NAME=SUBJECT/INSTANCE, at most %d", tok,
                                    FB_RIGS);
        fb_rig *r = &b.r[b.nr];
        memcpy(r->name, tok, (size_t)(eq - tok));
        if (bcli_parse_target(eq + 1, r->subject, r->instance) < 0 || !r->instance[0])
            return bcli_usage_error("livelink bench", "--rigs: \"%s\" is not SUBJECT/INSTANCE", eq + 1);
        for (long k = 0; k < FB_MAX; k++) r->out[k] = NAN;
        b.nr++;
    }
    if (parse_to(to, &b.to) < 0) return bcli_usage_error("livelink bench", "--to \"%s\" is not HOST:PORT", to);
    b.npackets = (long)(seconds * 60);
    if (b.npackets > FB_MAX) b.npackets = FB_MAX;
    fb_signal(&b);
    uv_loop_t loop;
    uv_loop_init(&loop);
    blush_client_config cfg;
    bcli_config(&cfg);
    cfg.on_state = fb_on_state;
    cfg.user = &b;
    blush_client_error err;
    if (blush_client_create(&loop, &cfg, &b.io.c, &err) < 0) {
        bcli_error("%s", err.msg);
        uv_loop_close(&loop);
        return BCLI_FAIL;
    }
    for (int i = 0; i < b.nr; i++) {
        blush_client_open(b.io.c, b.r[i].subject, b.r[i].instance, ll_bench_on_open, &b, &b.r[i].rig);
        blush_client_sub_params sp = { .content = BLUSH_CLIENT_CONTENT_STATE, .max_fps = (int)fps };
        blush_client_subscribe(b.io.c, b.r[i].rig, &sp, fb_on_sub, &b, &b.r[i].stream);
    }
    uv_udp_init(&loop, &b.io.udp);
    b.io.udp_on = 1;
    uv_timer_init(&loop, &b.io.timer);
    b.io.timer.data = &b;
    uv_timer_start(&b.io.timer, fb_tick, 17, 17);
    bcli_signals_start(&loop, &b.io.sig, ll_on_signal, &b);
    bcli_drain(&loop);
    uv_loop_close(&loop);
    if (b.io.rc) return b.io.rc;
    double jin = fb_jitter(b.noisy, b.npackets);
    printf("livelink bench: %ld packets at 60 Hz to %s per rig; mouthSmile = smooth performance + Gaussian noise "
           "sigma %g\n", b.k, to, noise);
    printf("  input jitter (RMS 2nd difference) %.4f\n", jin);
    printf("  %-10s %-20s %6s %9s %9s %9s %10s %8s %9s\n", "rig", "instance", "n", "p50 ms", "p99 ms", "jitter",
           "reduction", "lag ms", "rms err");
    int bad = 0;
    for (int i = 0; i < b.nr; i++) {
        fb_rig *r = &b.r[i];
        char inst[2 * BLUSH_CLIENT_SUBJECT_MAX + 2];
        snprintf(inst, sizeof inst, "%s/%s", r->subject, r->instance);
        if (!r->nlat) {
            printf("  %-10s %-20s %6d  (no STATE showed a packet: is %s mapped to this name?)\n", r->name, inst, 0,
                   inst);
            bad = 1;
            continue;
        }
        qsort(r->lat, (size_t)r->nlat, sizeof(double), cmp_d);
        double j = fb_jitter(r->out, b.npackets), rms;
        int lag = fb_lag(r->out, b.clean, b.npackets, &rms);
        printf("  %-10s %-20s %6d %9.3f %9.3f %9.4f %9.2fx %8.1f %9.4f\n", r->name, inst, r->nlat,
               pct(r->lat, r->nlat, 50), pct(r->lat, r->nlat, 99), j, jin / j, lag * 1000.0 / 60.0, rms);
    }
    printf("  (jitter: RMS of y[k+1] - 2 y[k] + y[k-1] of the STATEs' mouthSmileLeft; lag: the delay, in whole\n"
           "   packets, that best lines the STATEs up with the noise-free signal; rms err: the error there)\n");
    return bad ? BCLI_FAIL : BCLI_OK;
}

static int cmd_bench(int argc, char **argv)
{
    if (bcli_wants_help(argc, argv)) {
        printf("usage: blush-client [--connect HOST:PORT] livelink bench SUBJECT/INSTANCE --to HOST:PORT\n"
               "           [--seconds S] [--rate HZ] [--size WxH] [--fps N]\n\n"
               "Latency of the Live Link path on one machine: sends Live Link Face packets\n"
               "over UDP to blushd --livelink HOST:PORT (default 10 s at 60 Hz) while watching\n"
               "SUBJECT/INSTANCE (the --livelink-rig) on a state stream and a hemoglobin\n"
               "stream (f16, --size, default the subject's), and prints p50/p99 of\n"
               "UDP packet -> STATE and UDP packet -> hemoglobin frame, each from the send to\n"
               "the receipt on this client's monotonic clock. --fps is the streams' max_fps\n"
               "(0: the server's maximum): at 60 the stream's minimum interval meets the\n"
               "packets' own 60 Hz, so timer jitter on either side holds some STATEs back\n"
               "by up to a frame; run blushd --max-fps 240 and --fps 240 to see the path\n"
               "without that gate.\n\n"
               "       blush-client livelink bench --rigs NAME=SUBJECT/INSTANCE,... --to HOST:PORT\n"
               "           [--seconds S] [--noise SIGMA] [--fps N]\n"
               "Curve filters side by side: the same noisy smile (a smooth performance plus\n"
               "Gaussian noise, sigma 0.03) goes to every rig under its NAME; run blushd with one\n"
               "--livelink-rig NAME=SUBJECT/INSTANCE@FILTER per filter. Prints per rig p50/p99\n"
               "of packet -> STATE, the STATEs' jitter and its reduction from the input's, the\n"
               "lag that best lines them up with the noise-free signal, and the error there.\n");
        return BCLI_OK;
    }
    static bench b;
    memset(&b, 0, sizeof b);
    const char *target = NULL, *to = NULL, *rigs = NULL;
    double seconds = 10, rate = 60, noise = 0.03;
    int w = 0, h = 0;
    long fps = 0;
    for (int i = 2; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--to") && v) { to = v; i++; }
        else if (!strcmp(a, "--rigs") && v) { rigs = v; i++; }
        else if (!strcmp(a, "--noise") && v) {
            if (bcli_parse_double(v, 0, 0.5, &noise) < 0) return bcli_usage_error("livelink bench", "--noise \"%s\" is not 0..0.5", v);
            i++;
        }
        else if (!strcmp(a, "--seconds") && v) {
            if (bcli_parse_double(v, 0.5, 200, &seconds) < 0) return bcli_usage_error("livelink bench", "--seconds \"%s\" is not 0.5..200", v);
            i++;
        } else if (!strcmp(a, "--rate") && v) {
            if (bcli_parse_double(v, 1, 1000, &rate) < 0) return bcli_usage_error("livelink bench", "--rate \"%s\" is not 1..1000 Hz", v);
            i++;
        } else if (!strcmp(a, "--size") && v) {
            if (bcli_parse_size(v, &w, &h) < 0) return bcli_usage_error("livelink bench", "--size \"%s\" is not WxH", v);
            i++;
        } else if (!strcmp(a, "--fps") && v) {
            if (bcli_parse_int(v, 0, 1000, &fps) < 0) return bcli_usage_error("livelink bench", "--fps \"%s\" is not 0..1000", v);
            i++;
        } else if (a[0] == '-') return bcli_usage_error("livelink bench", "unknown option \"%s\"", a);
        else if (!target) target = a;
        else return bcli_usage_error("livelink bench", "unexpected argument \"%s\"", a);
    }
    if (rigs) {
        if (target) return bcli_usage_error("livelink bench", "--rigs replaces SUBJECT/INSTANCE; give one of them");
        if (!to) return bcli_usage_error("livelink bench", "needs --to HOST:PORT");
        return cmd_bench_rigs(rigs, to, seconds, noise, fps);
    }
    char subject[BLUSH_CLIENT_SUBJECT_MAX], instance[BLUSH_CLIENT_SUBJECT_MAX];
    if (!target || !to) return bcli_usage_error("livelink bench", "needs SUBJECT/INSTANCE and --to HOST:PORT");
    if (bcli_parse_target(target, subject, instance) < 0 || !instance[0])
        return bcli_usage_error("livelink bench", "\"%s\" is not SUBJECT/INSTANCE", target);
    if (parse_to(to, &b.to) < 0) return bcli_usage_error("livelink bench", "--to \"%s\" is not HOST:PORT", to);
    b.npackets = (long)(seconds * rate);
    if (b.npackets > BENCH_MAX) b.npackets = BENCH_MAX;
    uv_loop_t loop;
    uv_loop_init(&loop);
    blush_client_config cfg;
    bcli_config(&cfg);
    cfg.on_state = bench_on_state;
    cfg.on_frame = bench_on_frame;
    cfg.user = &b;
    blush_client_error err;
    if (blush_client_create(&loop, &cfg, &b.io.c, &err) < 0) {
        bcli_error("%s", err.msg);
        uv_loop_close(&loop);
        return BCLI_FAIL;
    }
    blush_client_open(b.io.c, subject, instance, ll_bench_on_open, &b, &b.rig);
    blush_client_sub_params sp = { .content = BLUSH_CLIENT_CONTENT_STATE, .max_fps = (int)fps };
    blush_client_subscribe(b.io.c, b.rig, &sp, bench_on_sub, &b, &b.st_state);
    blush_client_sub_params hp = { .content = BLUSH_CLIENT_CONTENT_HEMOGLOBIN, .encoding = BLUSH_CLIENT_ENC_F16,
                                   .width = w, .height = h, .max_fps = (int)fps };
    blush_client_subscribe(b.io.c, b.rig, &hp, bench_on_sub, &b, &b.st_hb);
    uv_udp_init(&loop, &b.io.udp);
    b.io.udp_on = 1;
    uv_timer_init(&loop, &b.io.timer);
    b.io.timer.data = &b;
    uint64_t ms = (uint64_t)llround(1000.0 / rate);
    uv_timer_start(&b.io.timer, bench_tick, ms ? ms : 1, ms ? ms : 1);
    bcli_signals_start(&loop, &b.io.sig, ll_on_signal, &b);
    bcli_drain(&loop);
    uv_loop_close(&loop);
    if (b.io.rc) return b.io.rc;
    qsort(b.lat_state, (size_t)b.nstate, sizeof(double), cmp_d);
    qsort(b.lat_frame, (size_t)b.nframe, sizeof(double), cmp_d);
    /* No STATE showed a packet: there is no latency to report, so the
     * error comes alone (a percentile of nothing is no number). */
    if (b.nstate == 0) {
        bcli_error("livelink bench: %ld packets sent, but no STATE showed one: is %s the --livelink-rig of the server "
                   "at %s (and is this host in its --livelink-allow)?",
                   b.k, target, to);
        return BCLI_FAIL;
    }
    printf("livelink bench: %ld packets at %.1f Hz to %s, rig %s, streams max_fps %ld (0: server max)\n", b.k,
           1000.0 / (double)(ms ? ms : 1), to, target, fps);
    printf("  %-30s n=%-5d p50 %7.3f ms  p99 %7.3f ms\n", "UDP packet -> STATE", b.nstate, pct(b.lat_state, b.nstate, 50),
           pct(b.lat_state, b.nstate, 99));
    if (b.nframe > 0)
        printf("  %-30s n=%-5d p50 %7.3f ms  p99 %7.3f ms  (f16 %s)\n", "UDP packet -> hemoglobin frame", b.nframe,
               pct(b.lat_frame, b.nframe, 50), pct(b.lat_frame, b.nframe, 99), w ? "at --size" : "at the subject's size");
    else
        printf("  %-30s n=0     (no frame showed a bench packet)\n", "UDP packet -> hemoglobin frame");
    return BCLI_OK;
}

/* ------------------------------------------------------------------ */
/* calibrate                                                           */

typedef struct calib {
    ll_run io;
    uint32_t rig;
    int action, timer_on;
    double seconds;
    const char *target;
} calib;

static void calib_on_signal(void *user) { ll_stop(user, BCLI_FAIL); }

static void calib_on_done(blush_client *c, int status, const blush_client_error *e, void *user)
{
    (void)c;
    calib *k = user;
    if (status < 0) {
        bcli_error("livelink calibrate %s: %s", k->target, e ? e->msg : blush_client_strerror(status));
        ll_stop(&k->io, BCLI_FAIL);
        return;
    }
    if (k->action) printf("calibrated %s: its rest pose is the mean of the last %g s of curves\n", k->target, k->seconds);
    else printf("calibration of %s cleared\n", k->target);
    ll_stop(&k->io, BCLI_OK);
}

static void calib_send(calib *k)
{
    int rc = blush_client_calibrate(k->io.c, k->rig, k->action, (float)k->seconds, calib_on_done, k);
    if (rc < 0) {
        bcli_error("livelink calibrate %s: %s", k->target, blush_client_strerror(rc));
        ll_stop(&k->io, BCLI_FAIL);
    }
}

static void calib_tick(uv_timer_t *t) { calib_send(t->data); }

static void calib_on_open(blush_client *c, int status, const blush_client_error *e, uint32_t rig,
                          const blush_client_rig_info *info, void *user)
{
    (void)c;
    (void)rig;
    (void)info;
    calib *k = user;
    if (status < 0) {
        bcli_error("livelink calibrate %s: %s", k->target, e ? e->msg : blush_client_strerror(status));
        ll_stop(&k->io, BCLI_FAIL);
        return;
    }
    if (!k->action) { calib_send(k); return; }
    /* The window starts now: the server averages what arrives while the
     * actor holds the pose, asked for when it is over. */
    fprintf(stderr, "livelink calibrate: hold a neutral face for %g s ...\n", k->seconds);
    uv_timer_start(&k->io.timer, calib_tick, (uint64_t)llround(k->seconds * 1000.0), 0);
}

static int cmd_calibrate(int argc, char **argv)
{
    if (bcli_wants_help(argc, argv)) {
        printf("usage: blush-client [--connect HOST:PORT] livelink calibrate SUBJECT/INSTANCE [--seconds S] [--clear]\n"
               "Takes the actor's neutral pose for a --livelink-rig: hold a relaxed face for S seconds (default 2,\n"
               "at most 4); the server averages the curves it received meanwhile, and from then on applies\n"
               "max(0, (v - rest) / (1 - rest)) to each expression curve. --clear removes the calibration.\n");
        return BCLI_OK;
    }
    calib k;
    memset(&k, 0, sizeof k);
    k.action = 1;
    k.seconds = 2;
    for (int i = 2; i < argc; i++) {
        const char *a = argv[i];
        if (!strcmp(a, "--clear")) k.action = 0;
        else if (!strcmp(a, "--seconds")) {
            if (i + 1 >= argc) return bcli_usage_error("livelink calibrate", "--seconds needs a value");
            const char *v = argv[++i];
            if (bcli_parse_double(v, 0.05, 4, &k.seconds) < 0)
                return bcli_usage_error("livelink calibrate", "--seconds \"%s\" is not 0.05..4", v);
        } else if (a[0] == '-') return bcli_usage_error("livelink calibrate", "unknown option \"%s\"", a);
        else if (!k.target) k.target = a;
        else return bcli_usage_error("livelink calibrate", "unexpected argument \"%s\"", a);
    }
    char subject[BLUSH_CLIENT_SUBJECT_MAX], instance[BLUSH_CLIENT_SUBJECT_MAX];
    if (!k.target) return bcli_usage_error("livelink calibrate", "needs SUBJECT/INSTANCE");
    if (bcli_parse_target(k.target, subject, instance) < 0 || !instance[0])
        return bcli_usage_error("livelink calibrate", "\"%s\" is not SUBJECT/INSTANCE", k.target);
    uv_loop_t loop;
    uv_loop_init(&loop);
    blush_client_config cfg;
    bcli_config(&cfg);
    cfg.user = &k;
    blush_client_error err;
    if (blush_client_create(&loop, &cfg, &k.io.c, &err) < 0) {
        bcli_error("%s", err.msg);
        uv_loop_close(&loop);
        return BCLI_FAIL;
    }
    uv_timer_init(&loop, &k.io.timer);
    k.io.timer.data = &k;
    blush_client_open(k.io.c, subject, instance, calib_on_open, &k, &k.rig);
    bcli_signals_start(&loop, &k.io.sig, calib_on_signal, &k);
    bcli_drain(&loop);
    uv_loop_close(&loop);
    return k.io.rc;
}

int bcli_livelink_main(int argc, char **argv)
{
    if (argc < 2 || !strcmp(argv[1], "--help") || !strcmp(argv[1], "-h")) {
        printf("usage: blush-client livelink send FILE.gesichter --to HOST:PORT [--rate HZ] [--loop]\n"
               "       blush-client [--connect HOST:PORT] livelink bench SUBJECT/INSTANCE --to HOST:PORT\n"
               "           [--seconds S] [--rate HZ] [--size WxH]\n"
               "       blush-client [--connect HOST:PORT] livelink calibrate SUBJECT/INSTANCE [--seconds S] [--clear]\n"
               "(blush-client livelink send --help, livelink bench --help, livelink calibrate --help for details)\n");
        return argc < 2 ? BCLI_USAGE : BCLI_OK;
    }
    if (!strcmp(argv[1], "send")) return cmd_send(argc, argv);
    if (!strcmp(argv[1], "bench")) return cmd_bench(argc, argv);
    if (!strcmp(argv[1], "calibrate")) return cmd_calibrate(argc, argv);
    return bcli_usage_error("livelink", "unknown subcommand \"%s\" (send, bench or calibrate)", argv[1]);
}
