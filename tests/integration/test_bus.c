/* blushd --bus with a real nats-server (started here on a free port with
 * JetStream in a temporary folder; nothing mocked): replicas share one
 * stage. Cases: three replicas agree on the operator's state and frames
 * and a fresh one joins at the current state; the operator's replica is
 * killed -9 behind a real HAProxy (leastconn) and the operator comes back
 * through it; a bus outage (nats-server
 * killed, restarted) keeps local service and converges; two operators on
 * two replicas end in the bucket's order; an upload on one replica is
 * served by the others; hostile bytes in the bucket are counted and
 * dropped; an instance nobody holds ends after --bus-grace. Skips (passes
 * with a message) only when nats-server is not installed. */
#include <nats/nats.h>
#include <pthread.h>

#include "srvtest.h"
#include "busmsg.h"

static int nats_port;
static pid_t nats_pid;
static char nats_dir[700];

static int have_nats(void) { return system("command -v nats-server >/dev/null 2>&1") == 0; }

static int free_port(void)
{
    int fd = socket(AF_INET, SOCK_STREAM, 0);
    struct sockaddr_in a = { .sin_family = AF_INET, .sin_addr.s_addr = htonl(INADDR_LOOPBACK) };
    ASSERT(bind(fd, (struct sockaddr *)&a, sizeof a) == 0);
    socklen_t l = sizeof a;
    getsockname(fd, (struct sockaddr *)&a, &l);
    close(fd);
    return ntohs(a.sin_port);
}

static int port_open(int port)
{
    int fd = socket(AF_INET, SOCK_STREAM, 0);
    struct sockaddr_in a = { .sin_family = AF_INET, .sin_port = htons((uint16_t)port),
                             .sin_addr.s_addr = htonl(INADDR_LOOPBACK) };
    int ok = connect(fd, (struct sockaddr *)&a, sizeof a) == 0;
    close(fd);
    return ok;
}

static void nats_start(void)
{
    if (!nats_port) nats_port = free_port();
    if (!nats_dir[0]) {
        snprintf(nats_dir, sizeof nats_dir, "%s/js", test_tmpdir());
        mkdir(nats_dir, 0755);
    }
    char port[16], log[800];
    snprintf(port, sizeof port, "%d", nats_port);
    snprintf(log, sizeof log, "%s/nats.log", test_tmpdir());
    nats_pid = fork();
    ASSERT(nats_pid >= 0);
    if (nats_pid == 0) {
        prctl(PR_SET_PDEATHSIG, SIGKILL);
        int fd = open(log, O_WRONLY | O_CREAT | O_APPEND, 0644);
        if (fd >= 0) { dup2(fd, 1); dup2(fd, 2); }
        execlp("nats-server", "nats-server", "-js", "-a", "127.0.0.1", "-p", port, "-sd", nats_dir, (char *)NULL);
        _exit(127);
    }
    for (int i = 0; i < 500 && !port_open(nats_port); i++) usleep(10000);
    ASSERT(port_open(nats_port));
}

static void nats_kill(void)
{
    kill(nats_pid, SIGKILL);
    waitpid(nats_pid, NULL, 0);
    nats_pid = 0;
}

/* ------------------------------------------------------------------ */
/* Replicas                                                            */

typedef struct rep {
    test_blushd d;
    int mport;
    char name[16];
} rep;

/* When set, rep_start's --bus list and --bus-replicas (the cluster case). */
static const char *rep_urls, *rep_replicas;

static void rep_start(rep *r, const char *name, const char *grace)
{
    if (!subjects_dir[0]) make_subjects();
    snprintf(r->name, sizeof r->name, "%s", name);
    char url[256], mpf[800], log[800], pf[800];
    if (rep_urls) snprintf(url, sizeof url, "%s", rep_urls);
    else snprintf(url, sizeof url, "nats://127.0.0.1:%d", nats_port);
    snprintf(mpf, sizeof mpf, "%s/%s.mport", test_tmpdir(), name);
    snprintf(log, sizeof log, "%s/%s.log", test_tmpdir(), name);
    snprintf(pf, sizeof pf, "%s/%s.port", test_tmpdir(), name);
    const char *argv[] = { "--subjects", subjects_dir, "--listen", "127.0.0.1:0", "--threads", "2", "--name", name,
                           "--metrics", "127.0.0.1:0", "--metrics-port-file", mpf, "--bus", url, "--bus-name", "t",
                           "--bus-grace", grace ? grace : "30", rep_replicas ? "--bus-replicas" : NULL,
                           rep_replicas, NULL };
    const char *more[] = { mpf, NULL };
    int ports[1] = { 0 };
    test_blushd_start(&r->d, &(test_blushd_spec){ .args = argv, .log = log, .port_file = pf, .more_port_files = more,
                                                   .more_ports = ports, .in_child = srvtest_in_child });
    r->mport = ports[0];
}

/* A connection to port must open (the replicas' --metrics): fails with
 * errno and which port, instead of srvtest.h's bare assertion. */
static void must_connect(int port, const char *what)
{
    for (int attempt = 0;; attempt++) {
        int fd = socket(AF_INET, SOCK_STREAM, 0);
        struct sockaddr_in a = { .sin_family = AF_INET, .sin_port = htons((uint16_t)port),
                                 .sin_addr.s_addr = htonl(INADDR_LOOPBACK) };
        int ok = connect(fd, (struct sockaddr *)&a, sizeof a) == 0;
        int e = errno;
        close(fd);
        if (ok) return;
        if (attempt < 3 && (e == EAGAIN || e == EADDRNOTAVAIL || e == EINTR)) { usleep(50000); continue; }
        test_fail_at(__FILE__, __LINE__, "%s: connect to port %d: %s", what, port, strerror(e));
    }
}

static int readyz(int mport)
{
    must_connect(mport, "GET /readyz");
    char body[4096];
    return http_exchange(mport, "GET /readyz HTTP/1.1\r\nHost: x\r\n\r\n", body, sizeof body, 3000);
}

/* Fails, with the replica's log, when it is no longer running. */
static void check_alive(rep *r)
{
    int st;
    if (r->d.pid && waitpid(r->d.pid, &st, WNOHANG) == r->d.pid) {
        r->d.pid = 0;
        test_print_tail(r->d.log, 40);
        test_fail_at(__FILE__, __LINE__, "replica %s exited (%s %d)", r->name, WIFSIGNALED(st) ? "signal" : "status",
                     WIFSIGNALED(st) ? WTERMSIG(st) : WEXITSTATUS(st));
    }
}

static void wait_ready(rep *r, int want, int timeout_ms)
{
    for (int t = 0; t < timeout_ms; t += 20) {
        check_alive(r);
        if ((readyz(r->mport) == 200) == want) return;
        usleep(20000);
    }
    test_print_tail(r->d.log, 30);
    test_fail_at(__FILE__, __LINE__, "replica %s: /readyz never became %s", r->name, want ? "200" : "503");
}

static long metric(rep *r, const char *name)
{
    check_alive(r);
    must_connect(r->mport, name);
    return scrape(r->mport, name);
}

static const char *AF[] = { "anger", "fear" };

/* The next STATE within timeout_ms (frames and replies skipped): 1 or 0. */
static int next_state(client *c, int timeout_ms)
{
    uint64_t end = (uint64_t)timeout_ms;
    struct timespec t0;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (;;) {
        struct timespec t1;
        clock_gettime(CLOCK_MONOTONIC, &t1);
        uint64_t el = (uint64_t)((t1.tv_sec - t0.tv_sec) * 1000 + (t1.tv_nsec - t0.tv_nsec) / 1000000);
        if (el >= end) return 0;
        int rc = cl_recv(c, (int)(end - el));
        if (rc != 1) return 0;
        if (c->m.type == WIRE_STATE) return 1;
    }
}

/* The seq of the last STATE wait_state_seq saw, for failure messages. */
static long last_seen_seq = -1;

/* Waits for a STATE with this seq; fills w (anger, fear). */
static int wait_state_seq(client *c, uint32_t seq, float *w, int timeout_ms)
{
    for (;;) {
        if (!next_state(c, timeout_ms)) return 0;
        last_seen_seq = c->m.u.state.state_seq;
        if (c->m.u.state.state_seq == seq) {
            w[0] = c->m.u.state.w[0].weight;
            w[1] = c->m.u.state.w[1].weight;
            return 1;
        }
    }
}

static uint32_t viewer(client *c, rep *r, uint32_t *handle, int content)
{
    hello(c, r->d.port);
    *handle = do_open(c, "ann", "stage");
    return subscribe(c, *handle, content, content == WIRE_CONTENT_STATE ? 0 : WIRE_ENC_F32, 0, 0, 60);
}

static double ms_since(const struct timespec *t0)
{
    struct timespec t1;
    clock_gettime(CLOCK_MONOTONIC, &t1);
    return (double)(t1.tv_sec - t0->tv_sec) * 1e3 + (double)(t1.tv_nsec - t0->tv_nsec) * 1e-6;
}

/* After a bus outage the replicas converge within 2 s (the design's
 * bound, measured in Release builds); a sanitizer build runs several times
 * slower on a shared machine and gets a wider bound, still printed. */
#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
#define CONVERGE_MS 8000
#else
#define CONVERGE_MS 2000
#endif

#define SKIP_WITHOUT_NATS() do { if (!have_nats()) { \
    printf("SKIP: nats-server is not installed (scripts/install-deps.sh installs it); nothing tested\n"); return; } } while (0)

/* ------------------------------------------------------------------ */
/* Cases                                                               */

/* Operator on A, viewers on B and C: the operator's last state exactly,
 * the same state_seq, byte-identical hemoglobin frames; OPENED counts the
 * holders of every replica; a fresh replica D's first STATE is current. */
static void test_bus_three_replicas(void)
{
    SKIP_WITHOUT_NATS();
    nats_start();
    rep a, b, c;
    rep_start(&a, "A", NULL);
    rep_start(&b, "B", NULL);
    rep_start(&c, "C", NULL);
    wait_ready(&a, 1, 10000);
    wait_ready(&b, 1, 10000);
    wait_ready(&c, 1, 10000);
    client op, vb, vc, fa, fb, fc;
    uint32_t ho, hb, hc, hfa, hfb, hfc;
    hello(&op, a.d.port);
    ho = do_open(&op, "ann", "stage");
    ASSERT_EQ_INT(op.m.u.opened.holders, 1);
    usleep(300000); /* A's presence key reaches B */
    uint32_t sb = viewer(&vb, &b, &hb, WIRE_CONTENT_STATE);
    (void)sb;
    uint32_t sc = viewer(&vc, &c, &hc, WIRE_CONTENT_STATE);
    (void)sc;
    /* Hemoglobin frames of the same state on A, B and C. */
    uint32_t sfa = viewer(&fa, &a, &hfa, WIRE_CONTENT_HEMOGLOBIN);
    uint32_t sfb = viewer(&fb, &b, &hfb, WIRE_CONTENT_HEMOGLOBIN);
    uint32_t sfc = viewer(&fc, &c, &hfc, WIRE_CONTENT_HEMOGLOBIN);
    /* fb's OPEN came after A's and B's viewer: holders from all replicas. */
    float want[2] = { 0 };
    for (uint32_t s = 1; s <= 30; s++) {
        float w[2] = { 0.01f * (float)s, 0.3f - 0.005f * (float)s };
        want[0] = w[0];
        want[1] = w[1];
        set_state_ok(&op, ho, s, 1.0f, 2, AF, w);
    }
    float got[2];
    ASSERT(wait_state_seq(&vb, 30, got, 5000));
    ASSERT_NEAR(got[0], want[0], 1e-6);
    ASSERT_NEAR(got[1], want[1], 1e-6);
    ASSERT(wait_state_seq(&vc, 30, got, 5000));
    ASSERT_NEAR(got[0], want[0], 1e-6);
    ASSERT_NEAR(got[1], want[1], 1e-6);
    frame f[3];
    client *fcl[3] = { &fa, &fb, &fc };
    uint32_t fst[3] = { sfa, sfb, sfc };
    for (int i = 0; i < 3; i++) {
        for (;;) {
            ASSERT_EQ_INT(next_frame(fcl[i], fst[i], &f[i], 5000), 1);
            if (f[i].f.state_seq == 30) break;
            free(f[i].data);
        }
    }
    ASSERT_EQ_INT(f[1].f.data_len, f[0].f.data_len);
    ASSERT_EQ_INT(f[2].f.data_len, f[0].f.data_len);
    ASSERT(memcmp(f[0].data, f[1].data, f[0].f.data_len) == 0);
    ASSERT(memcmp(f[0].data, f[2].data, f[0].f.data_len) == 0);
    printf("three replicas: state_seq 30 on B and C, weights within 1e-6; hemoglobin frames of %zu bytes "
           "identical on A, B, C\n", f[0].f.data_len);
    /* Holders: A's operator and frame viewer, B's two, C's two; a new OPEN
     * on C counts all of them and itself (presence refreshes every 2 s). */
    usleep(600000);
    client h;
    hello(&h, c.d.port);
    do_open(&h, "ann", "stage");
    printf("OPENED on C reports %u holders (7 open on three replicas)\n", h.m.u.opened.holders);
    ASSERT_EQ_INT(h.m.u.opened.holders, 7);
    /* A fresh replica D: its first STATE is the current one. */
    rep d;
    rep_start(&d, "D", NULL);
    wait_ready(&d, 1, 10000);
    client vd;
    uint32_t hd;
    viewer(&vd, &d, &hd, WIRE_CONTENT_STATE);
    ASSERT(next_state(&vd, 5000));
    ASSERT_EQ_INT(vd.m.u.state.state_seq, 30);
    ASSERT_NEAR(vd.m.u.state.w[0].weight, want[0], 1e-6);
    ASSERT_NEAR(vd.m.u.state.w[1].weight, want[1], 1e-6);
    ASSERT_GE(metric(&b, "blush_bus_applied_total"), 1);
    ASSERT_EQ_INT(metric(&b, "blush_bus_connected"), 1);
    for (int i = 0; i < 3; i++) free(f[i].data);
    /* A stopped with SIGTERM deletes its presence on the way out: its two
     * handles stop counting at once, not at the keys' expiry (6 s). */
    ASSERT_EQ_INT(test_blushd_stop(&a.d, SIGTERM, 10000), 0);
    usleep(300000);
    client h2;
    hello(&h2, c.d.port);
    do_open(&h2, "ann", "stage");
    printf("after A's SIGTERM, OPENED on C reports %u holders (B 2, C 4, D 1)\n", h2.m.u.opened.holders);
    ASSERT_EQ_INT(h2.m.u.opened.holders, 7);
    /* A clean shutdown with the bus: exit 0 (under ASan, no leak). */
    rep *all[3] = { &b, &c, &d };
    for (int i = 0; i < 3; i++) {
        int rc = test_blushd_stop(&all[i]->d, SIGTERM, 10000);
        if (rc != 0) test_print_tail(all[i]->d.log, 30);
        ASSERT_EQ_INT(rc, 0);
    }
}

/* kill -9 of the replica that holds the operator: the operator comes back
 * on another replica (as through the balancer) and goes on; no viewer on
 * B or C ever sees state_seq go back or a neutral state, and what the bus
 * acknowledged before the kill is what they show. */
static void test_bus_failover(void)
{
    SKIP_WITHOUT_NATS();
    nats_start();
    rep r[3];
    rep_start(&r[0], "A", NULL);
    rep_start(&r[1], "B", NULL);
    rep_start(&r[2], "C", NULL);
    for (int i = 0; i < 3; i++) wait_ready(&r[i], 1, 10000);
    client op, v[2];
    uint32_t ho, hv[2];
    hello(&op, r[0].d.port);
    ho = do_open(&op, "ann", "stage");
    for (int i = 0; i < 2; i++) viewer(&v[i], &r[i + 1], &hv[i], WIRE_CONTENT_STATE);
    uint32_t seq = 0;
    for (int i = 0; i < 50; i++) {
        float w[2] = { 0.005f * (float)(i + 1), 0.2f };
        send_state(&op, ho, ++seq, 1.0f, 2, AF, w, 0);
        usleep(3000);
    }
    ping_ok(&op);
    usleep(300000); /* acknowledged by the bus */
    kill(r[0].d.pid, SIGKILL);
    waitpid(r[0].d.pid, NULL, 0);
    r[0].d.pid = 0;
    cl_close(&op);
    /* The operator's reconnect lands on B: the instance is there, current. */
    client op2, own;
    hello(&op2, r[1].d.port);
    uint32_t h2 = do_open(&op2, "ann", "stage");
    uint32_t hown;
    viewer(&own, &r[1], &hown, WIRE_CONTENT_STATE);
    ASSERT(next_state(&own, 3000));
    ASSERT_EQ_INT(own.m.u.state.state_seq, 50);
    for (int i = 50; i < 100; i++) {
        float w[2] = { 0.005f * (float)(i + 1), 0.2f };
        send_state(&op2, h2, ++seq, 1.0f, 2, AF, w, 0);
        usleep(3000);
    }
    ping_ok(&op2);
    for (int i = 0; i < 2; i++) {
        uint32_t last = 0;
        int started = 0, n = 0;
        while (next_state(&v[i], 1000)) {
            uint32_t s = v[i].m.u.state.state_seq;
            float a = v[i].m.u.state.w[0].weight;
            if (!started && s == 0) continue; /* subscribed before the first state */
            started = 1;
            n++;
            if (s < last || a == 0.0f)
                test_fail_at(__FILE__, __LINE__, "replica %s: state_seq %u after %u (anger %g)", r[i + 1].name, s,
                             last, (double)a);
            last = s;
        }
        printf("replica %s: %d states, state_seq never back, never neutral, last %u\n", r[i + 1].name, n, last);
        ASSERT_EQ_INT(last, 100);
    }
}

/* ------------------------------------------------------------------ */
/* Failover through HAProxy                                            */

static const char *haproxy_bin(void)
{
    if (system("command -v haproxy >/dev/null 2>&1") == 0) return "haproxy";
    return access("/usr/sbin/haproxy", X_OK) == 0 ? "/usr/sbin/haproxy" : NULL;
}

/* A child process with its output appended to log; killed with the case. */
static pid_t spawn(const char *log, const char *const *argv, const char *const *env)
{
    pid_t p = fork();
    ASSERT(p >= 0);
    if (p == 0) {
        prctl(PR_SET_PDEATHSIG, SIGKILL);
        int fd = open(log, O_WRONLY | O_CREAT | O_APPEND, 0644);
        if (fd >= 0) { dup2(fd, 1); dup2(fd, 2); }
        for (int i = 0; env && env[i]; i += 2) setenv(env[i], env[i + 1], 1);
        execvp(argv[0], (char *const *)argv);
        _exit(127);
    }
    return p;
}

/* HAProxy's view of server NAME in backend blushd (UP, DOWN, ...), from its
 * CSV stats; "" when it cannot say. */
static void haproxy_status(int stats_port, const char *name, char *out, size_t cap)
{
    static char body[1 << 16];
    out[0] = 0;
    if (!port_open(stats_port)) return;
    if (http_exchange(stats_port, "GET /stats;csv HTTP/1.0\r\n\r\n", body, sizeof body, 2000) != 200) return;
    char key[64];
    snprintf(key, sizeof key, "\nblushd,%s,", name);
    const char *at = strstr(body, key);
    if (!at) return;
    at += 1;
    for (int f = 0; f < 17 && at; f++) { /* field 18: status */
        at = strchr(at, ',');
        if (at) at++;
    }
    if (!at) return;
    size_t n = strcspn(at, ",\n");
    if (n >= cap) n = cap - 1;
    memcpy(out, at, n);
    out[n] = 0;
}

/* What one viewer saw of the stage: every STATE checked as it comes. */
typedef struct seen {
    client c;
    const char *name;
    int started, n, back, neutral;
    uint32_t last;
    float w[2];
    double first_after_kill_ms; /* first STATE newer than the kill, -1 */
} seen;

/* Reads what is there (up to wait_ms for the first message). */
static void seen_poll(seen *s, int wait_ms, const struct timespec *t_kill)
{
    for (int first = 1; cl_recv(&s->c, first ? wait_ms : 0) == 1; first = 0) {
        if (s->c.m.type != WIRE_STATE) continue;
        const wire_state_msg *st = &s->c.m.u.state;
        if (!s->started && st->state_seq == 0) continue; /* subscribed before the operator's first state */
        s->started = 1;
        s->n++;
        if (st->state_seq < s->last) {
            s->back++;
            printf("viewer on %s: state_seq %u after %u\n", s->name, st->state_seq, s->last);
        }
        if (st->state_seq == 0 || st->w[0].weight == 0.0f) {
            s->neutral++;
            printf("viewer on %s: a neutral state (seq %u, anger %g)\n", s->name, st->state_seq, (double)st->w[0].weight);
        }
        if (t_kill && s->first_after_kill_ms < 0 && st->state_seq > s->last) s->first_after_kill_ms = ms_since(t_kill);
        s->last = st->state_seq;
        s->w[0] = st->w[0].weight;
        s->w[1] = st->w[1].weight;
    }
}

/* Three replicas behind the shipped haproxy.cfg with BLUSH_BALANCE=
 * leastconn; blush-client play drives the stage through HAProxy. kill -9
 * of the replica that holds the operator: the operator reconnects through
 * HAProxy and goes on; the viewers on the other two never see state_seq go
 * back nor a neutral state and end on the timeline's last row; a fresh
 * replica D's first STATE is that current state. */
static void test_bus_haproxy_failover(void)
{
    SKIP_WITHOUT_NATS();
    const char *hap = haproxy_bin();
    if (!hap) {
        printf("SKIP: haproxy is not installed (scripts/install-deps.sh installs it); nothing tested\n");
        return;
    }
    char cfg[700], bin[700];
    test_source_path("deploy/haproxy/haproxy.cfg", cfg, sizeof cfg);
    test_bin_path("blush-client", bin, sizeof bin);
    nats_start();
    rep r[3];
    rep_start(&r[0], "A", NULL);
    rep_start(&r[1], "B", NULL);
    rep_start(&r[2], "C", NULL);
    for (int i = 0; i < 3; i++) wait_ready(&r[i], 1, 10000);
    int hport = 0, sport = 0, up = 0;
    pid_t hp = 0;
    char hbind[32], sbind[32], addr[3][32], chk[3][16], hlog[800];
    for (int i = 0; i < 3; i++) {
        snprintf(addr[i], sizeof addr[i], "127.0.0.1:%d", r[i].d.port);
        snprintf(chk[i], sizeof chk[i], "%d", r[i].mport);
    }
    snprintf(hlog, sizeof hlog, "%s/haproxy.log", test_tmpdir());
    /* All three UP in HAProxy's stats before the operator comes. A port
     * found free can be taken by a parallel test before HAProxy binds it:
     * then it exits, and new ports are tried. */
    for (int t = 0, tries = 0; t < 300 && up < 3; t++) {
        int hst;
        if (hp && waitpid(hp, &hst, WNOHANG) == hp) hp = 0;
        if (!hp) {
            if (++tries > 3) { /* a few tries, not a loop on a broken config */
                test_print_tail(hlog, 30);
                test_fail_at(__FILE__, __LINE__, "haproxy exited %d times", tries - 1);
            }
            hport = free_port();
            sport = free_port();
            snprintf(hbind, sizeof hbind, "127.0.0.1:%d", hport);
            snprintf(sbind, sizeof sbind, "127.0.0.1:%d", sport);
            const char *henv[] = { "BLUSH_TCP_BIND", hbind, "BLUSH_STATS_BIND", sbind, "BLUSH_BALANCE", "leastconn",
                                   "BLUSHD1_ADDR", addr[0], "BLUSHD1_CHECK", chk[0], "BLUSHD2_ADDR", addr[1],
                                   "BLUSHD2_CHECK", chk[1], "BLUSHD3_ADDR", addr[2], "BLUSHD3_CHECK", chk[2], NULL };
            const char *hargv[] = { hap, "-db", "-f", cfg, NULL };
            hp = spawn(hlog, hargv, henv);
        }
        up = 0;
        for (int i = 0; i < 3; i++) {
            char st[32], nm[16];
            snprintf(nm, sizeof nm, "blushd%d", i + 1);
            haproxy_status(sport, nm, st, sizeof st);
            up += strcmp(st, "UP") == 0;
        }
        if (up < 3) usleep(100000);
    }
    if (up < 3) test_print_tail(hlog, 30);
    ASSERT_EQ_INT(up, 3);
    /* A viewer on every replica (directly: HAProxy's leastconn counts only
     * its own connections), then the operator through HAProxy. */
    seen v[3];
    for (int i = 0; i < 3; i++) {
        memset(&v[i], 0, sizeof v[i]);
        v[i].name = r[i].name;
        v[i].first_after_kill_ms = -1;
        uint32_t h;
        viewer(&v[i].c, &r[i], &h, WIRE_CONTENT_STATE);
    }
    /* 8 s of timeline, anger rising from 0.05 (never neutral). */
    char tl[800], plog[800], conn[32];
    snprintf(tl, sizeof tl, "%s/rise.csv", test_tmpdir());
    const char *csv = "t,anger,fear,global_scale\n0,0.05,0.2,1\n8,0.85,0.1,1\n";
    test_write_file(tl, csv, strlen(csv));
    snprintf(plog, sizeof plog, "%s/play.log", test_tmpdir());
    snprintf(conn, sizeof conn, "127.0.0.1:%d", hport);
    const char *pargv[] = { bin, "--connect", conn, "play", tl, "ann/stage", "--rate", "60", NULL };
    pid_t pp = spawn(plog, pargv, NULL);
    /* The operator's replica: the one with two connections (its viewer and
     * the operator). */
    int x = -1;
    for (int t = 0; t < 100 && x < 0; t++) {
        for (int i = 0; i < 3; i++) {
            seen_poll(&v[i], 0, NULL);
            if (metric(&r[i], "blush_connections") == 2) x = i;
        }
        if (x < 0) usleep(50000);
    }
    if (x < 0) test_print_tail(plog, 20);
    ASSERT(x >= 0);
    /* 2.5 s of states, then kill -9 of the operator's replica. */
    struct timespec t0;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    while (ms_since(&t0) < 2500)
        for (int i = 0; i < 3; i++) seen_poll(&v[i], 5, NULL);
    uint32_t before = 0;
    for (int i = 0; i < 3; i++)
        if (i != x && v[i].last > before) before = v[i].last;
    ASSERT_GT(before, 0);
    struct timespec t_kill;
    clock_gettime(CLOCK_MONOTONIC, &t_kill);
    kill(r[x].d.pid, SIGKILL);
    waitpid(r[x].d.pid, NULL, 0);
    r[x].d.pid = 0;
    cl_close(&v[x].c);
    printf("killed %s (-9) holding the operator; the other viewers had seq %u\n", r[x].name, before);
    /* The timeline plays out through HAProxy; the other viewers watch. */
    int st = 0, done = 0, z = -1;
    while (!done) {
        for (int i = 0; i < 3; i++)
            if (i != x) seen_poll(&v[i], 10, &t_kill);
        /* A second after the kill: where HAProxy sent the operator. */
        for (int i = 0; i < 3 && z < 0 && ms_since(&t_kill) > 1000; i++)
            if (i != x && metric(&r[i], "blush_connections") == 2) z = i;
        if (waitpid(pp, &st, WNOHANG) == pp) done = 1;
        if (ms_since(&t_kill) > 30000) break;
    }
    if (!done || !WIFEXITED(st) || WEXITSTATUS(st) != 0) {
        test_print_tail(plog, 30);
        if (!done) kill(pp, SIGKILL);
        test_fail_at(__FILE__, __LINE__, "blush-client play through HAProxy did not end well");
    }
    char out[8192] = { 0 };
    FILE *f = fopen(plog, "r");
    ASSERT(f);
    size_t nout = fread(out, 1, sizeof out - 1, f);
    out[nout] = 0;
    fclose(f);
    ASSERT_STR_CONTAINS(out, "reconnecting");
    /* Until a quiet second: the last state has arrived everywhere. */
    for (int i = 0; i < 3; i++)
        if (i != x)
            for (int k = v[i].n; ; k = v[i].n) {
                seen_poll(&v[i], 1000, &t_kill);
                if (v[i].n == k) break;
            }
    int y = -1;
    for (int i = 0; i < 3; i++) {
        if (i == x) continue;
        printf("viewer on %s: %d states, state_seq never back (%d), never neutral (%d), first newer state %.0f ms "
               "after the kill, last seq %u anger %g fear %g\n", v[i].name, v[i].n, v[i].back, v[i].neutral,
               v[i].first_after_kill_ms, v[i].last, (double)v[i].w[0], (double)v[i].w[1]);
        ASSERT_EQ_INT(v[i].back, 0);
        ASSERT_EQ_INT(v[i].neutral, 0);
        ASSERT_GT(v[i].last, before);
        ASSERT(v[i].first_after_kill_ms >= 0);
        ASSERT_NEAR(v[i].w[0], 0.85f, 1e-6);
        ASSERT_NEAR(v[i].w[1], 0.1f, 1e-6);
        if (y >= 0) ASSERT_EQ_INT(v[i].last, v[y].last);
        y = i;
    }
    /* The operator came back on a surviving replica, through HAProxy. */
    ASSERT(z >= 0 && z != x);
    printf("the operator reconnected through HAProxy to %s\n", r[z].name);
    /* A fresh replica D: its first STATE is the current one. */
    rep d;
    rep_start(&d, "D", NULL);
    wait_ready(&d, 1, 10000);
    client vd;
    uint32_t hd;
    viewer(&vd, &d, &hd, WIRE_CONTENT_STATE);
    ASSERT(next_state(&vd, 5000));
    printf("fresh replica D: first STATE seq %u anger %g fear %g (current: seq %u)\n", vd.m.u.state.state_seq,
           (double)vd.m.u.state.w[0].weight, (double)vd.m.u.state.w[1].weight, v[y].last);
    ASSERT_EQ_INT(vd.m.u.state.state_seq, v[y].last);
    ASSERT_NEAR(vd.m.u.state.w[0].weight, 0.85f, 1e-6);
    ASSERT_NEAR(vd.m.u.state.w[1].weight, 0.1f, 1e-6);
    kill(hp, SIGTERM);
    waitpid(hp, NULL, 0);
    /* The survivors and D exit cleanly (under a sanitizer: no report). */
    rep *left[3] = { &r[(x + 1) % 3], &r[(x + 2) % 3], &d };
    for (int i = 0; i < 3; i++) {
        int rc = test_blushd_stop(&left[i]->d, SIGTERM, 10000);
        if (rc != 0) test_print_tail(left[i]->d.log, 60);
        ASSERT_EQ_INT(rc, 0);
    }
}

/* SET_CURVES on A (Live Link takes the same path): B shows the same
 * curves and the same derived weights, to the bit, under the same seq;
 * the curve filter ran once, on A. */
static void test_bus_curves(void)
{
    SKIP_WITHOUT_NATS();
    nats_start();
    rep a, b;
    rep_start(&a, "A", NULL);
    rep_start(&b, "B", NULL);
    wait_ready(&a, 1, 10000);
    wait_ready(&b, 1, 10000);
    client op, va, vb;
    uint32_t ho, ha, hb;
    hello(&op, a.d.port);
    ho = do_open(&op, "ann", "stage");
    viewer(&va, &a, &ha, WIRE_CONTENT_STATE);
    viewer(&vb, &b, &hb, WIRE_CONTENT_STATE);
    const char *names[] = { "browInnerUp", "browDownLeft", "browDownRight", "jawOpen" };
    for (uint32_t s = 1; s <= 20; s++) {
        wire_msg m = { .type = WIRE_SET_CURVES, .flags = s == 20 ? WIRE_FLAG_ACK : 0 };
        m.u.set_curves.handle = ho;
        m.u.set_curves.seq = s;
        m.u.set_curves.n = 4;
        for (int i = 0; i < 4; i++) {
            m.u.set_curves.c[i].name = wire_cstr(names[i]);
            m.u.set_curves.c[i].value = 0.04f * (float)s * (float)(i + 1) / 4.0f;
        }
        uint32_t id = cl_send(&op, &m);
        if (s == 20) EXPECT_REPLY(&op, WIRE_OK, id);
        usleep(5000);
    }
    wire_state_msg sa, sb;
    float w[2];
    ASSERT(wait_state_seq(&va, 20, w, 3000));
    sa = va.m.u.state;
    ASSERT(wait_state_seq(&vb, 20, w, 3000));
    sb = vb.m.u.state;
    ASSERT_EQ_INT(sb.n, sa.n);
    ASSERT_EQ_INT(sb.m, 61);
    ASSERT_EQ_INT(sa.m, 61);
    for (int i = 0; i < sa.n; i++) ASSERT(memcmp(&sa.w[i].weight, &sb.w[i].weight, 4) == 0);
    for (int i = 0; i < 61; i++) ASSERT(memcmp(&sa.c[i].value, &sb.c[i].value, 4) == 0);
    ASSERT_GT(sa.w[1].weight, 0.0f); /* fear, derived from the brows */
    printf("curves: seq 20 on A and B, derived fear %.6f on both, 61 curves identical\n", (double)sb.w[1].weight);
}

/* Bad --bus options: exit status 2 and a message naming the value; needs
 * no nats-server. */
static void test_bus_usage(void)
{
    if (!subjects_dir[0]) make_subjects();
    char bin[700], cmd[2400], out[4096];
    test_bin_path("blushd", bin, sizeof bin);
    const struct { const char *args, *want; } bad[] = {
        { "--bus http://127.0.0.1:4222", "\"http://127.0.0.1:4222\" is not nats://HOST:PORT" },
        { "--bus nats://127.0.0.1:99999", "is not nats://HOST:PORT" },
        { "--bus nats://127.0.0.1:4222, --bus-name x", "\"\" is not nats://HOST:PORT" },
        { "--bus nats://127.0.0.1:4222 --bus-name 'a b'", "--bus-name a b: expected" },
        { "--bus nats://127.0.0.1:4222 --bus-grace 0", "--bus-grace 0: expected 1 to 86400" },
        { "--bus nats://127.0.0.1:4222 --bus-replicas 7", "--bus-replicas 7: expected 1 to 5" },
    };
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        snprintf(cmd, sizeof cmd, "timeout 10 %s --subjects %s --listen 127.0.0.1:0 %s 2>&1", bin, subjects_dir,
                 bad[i].args);
        ASSERT_EQ_INT(test_run_cmd(cmd, out, sizeof out), 2);
        ASSERT_STR_CONTAINS(out, bad[i].want);
    }
}

/* The outage case's stage: an operator on A streaming at 60 Hz, a STATE
 * viewer on each replica. Every state's weights follow from its seq, so a
 * viewer's STATE is checked exactly whatever seq it shows. */
typedef struct stream_stage {
    rep *r;
    int nrep;
    client op, v[3];
    uint32_t ho, seq;
    uint32_t last[3];   /* the newest seq each viewer showed */
    long shown[3];      /* STATEs each viewer got */
    double next_send;   /* test_now_ms() of the operator's next state */
    int paused;         /* 1: stream_for only reads */
} stream_stage;

static void stream_weights(uint32_t seq, float *w)
{
    w[0] = 0.1f + 0.007f * (float)(seq % 100);
    w[1] = 0.1f;
}

/* Streams at 60 Hz for ms milliseconds, reading every viewer meanwhile;
 * fails on a STATE whose weights are not its seq's or whose seq goes back. */
static void stream_for(stream_stage *s, double ms)
{
    double end = test_now_ms() + ms;
    while (test_now_ms() < end) {
        if (!s->paused && test_now_ms() >= s->next_send) {
            float w[2];
            stream_weights(++s->seq, w);
            send_state(&s->op, s->ho, s->seq, 1.0f, 2, AF, w, 0);
            s->next_send += 1000.0 / 60.0;
            if (s->next_send < test_now_ms()) s->next_send = test_now_ms() + 1000.0 / 60.0;
        }
        /* States go without ACK: an ERROR would be the only answer. */
        while (cl_recv(&s->op, 0) == 1)
            if (s->op.m.type == WIRE_ERROR)
                test_fail_at(__FILE__, __LINE__, "operator's state refused: %.*s", (int)s->op.m.u.error.message.len,
                             s->op.m.u.error.message.ptr);
        for (int i = 0; i < s->nrep; i++)
            while (cl_recv(&s->v[i], 1) == 1) {
                if (s->v[i].m.type != WIRE_STATE) continue;
                const wire_state_msg *st = &s->v[i].m.u.state;
                if (st->state_seq == 0) continue; /* subscribed before the first state */
                float w[2];
                stream_weights(st->state_seq, w);
                if (st->state_seq < s->last[i] || fabsf(st->w[0].weight - w[0]) > 1e-6f ||
                    fabsf(st->w[1].weight - w[1]) > 1e-6f)
                    test_fail_at(__FILE__, __LINE__, "viewer on %s: seq %u (after %u) anger %g fear %g", s->r[i].name,
                                 st->state_seq, s->last[i], (double)st->w[0].weight, (double)st->w[1].weight);
                s->last[i] = st->state_seq;
                s->shown[i]++;
            }
    }
}

/* nats-server killed (-9) for BLUSH_BUS_OUTAGE_MS (default 5 s) while an
 * operator on A streams at 60 Hz, BLUSH_BUS_OUTAGES times (default 3;
 * scripts/bench-latency.sh BUSOUTAGE runs 20): no replica exits, /healthz
 * stays 200 and /readyz says 503, A's viewer keeps getting A's states;
 * after the restart the viewers on B and C show the state that was newest
 * at the restart (or a newer one) within 2 s. */
static void test_bus_outage(void)
{
    SKIP_WITHOUT_NATS();
    nats_start();
    rep r[3];
    rep_start(&r[0], "A", NULL);
    rep_start(&r[1], "B", NULL);
    rep_start(&r[2], "C", NULL);
    for (int i = 0; i < 3; i++) wait_ready(&r[i], 1, 10000);
    static stream_stage s;
    memset(&s, 0, sizeof s);
    s.r = r;
    s.nrep = 3;
    hello(&s.op, r[0].d.port);
    s.ho = do_open(&s.op, "ann", "stage");
    for (int i = 0; i < 3; i++) {
        uint32_t h;
        viewer(&s.v[i], &r[i], &h, WIRE_CONTENT_STATE);
    }
    s.next_send = test_now_ms();
    stream_for(&s, 1000);
    for (int i = 0; i < 3; i++) ASSERT_GT(s.last[i], 0);
    int rounds = getenv("BLUSH_BUS_OUTAGES") ? atoi(getenv("BLUSH_BUS_OUTAGES")) : 3;
    double outage_ms = getenv("BLUSH_BUS_OUTAGE_MS") ? atof(getenv("BLUSH_BUS_OUTAGE_MS")) : 5000;
    double worst = 0, sum = 0;
    for (int round = 0; round < rounds; round++) {
        nats_kill();
        double t_kill = test_now_ms();
        uint32_t at_kill = s.seq;
        long shown_a = s.shown[0];
        for (int i = 0; i < 3; i++) wait_ready(&r[i], 0, 5000);
        for (int i = 0; i < 3; i++) {
            ASSERT_EQ_INT(healthz(r[i].mport), 200);
            ASSERT_EQ_INT(metric(&r[i], "blush_bus_connected"), 0);
        }
        /* The rest of the outage under the stream. */
        stream_for(&s, outage_ms - (test_now_ms() - t_kill));
        for (int i = 0; i < 3; i++) check_alive(&r[i]);
        /* Local service: A's viewer followed A's operator all along. */
        long during = s.shown[0] - shown_a;
        if (s.last[0] <= at_kill || s.seq - s.last[0] > 120)
            test_fail_at(__FILE__, __LINE__, "outage %d: A's viewer at seq %u, the operator at %u (%u at the kill)",
                         round + 1, s.last[0], s.seq, at_kill);
        ASSERT_LE(s.last[1], at_kill);
        ASSERT_LE(s.last[2], at_kill);
        uint32_t want = s.seq;
        double t0 = test_now_ms();
        nats_start();
        double up_ms = test_now_ms() - t0; /* nats-server accepting connections */
        double ms = -1;
        while (test_now_ms() - t0 < CONVERGE_MS + 3000) {
            stream_for(&s, 5);
            if (s.last[1] >= want && s.last[2] >= want) { ms = test_now_ms() - t0; break; }
        }
        if (ms < 0) {
            for (int i = 0; i < 3; i++) test_print_tail(r[i].d.log, 60);
            test_fail_at(__FILE__, __LINE__, "outage %d: B at seq %u, C at %u, never %u", round + 1, s.last[1],
                         s.last[2], want);
        }
        printf("outage %d: %.1f s, A's viewer got %ld of A's states meanwhile; B and C at seq %u (newest at the "
               "restart) %.0f ms after nats-server restarted (its port open after %.0f ms)\n", round + 1,
               (t0 - t_kill) / 1e3, during, want, ms, up_ms);
        fflush(stdout);
        ASSERT_LT(ms, CONVERGE_MS);
        if (ms > worst) worst = ms;
        sum += ms;
        stream_for(&s, 500);
    }
    ASSERT_GE(metric(&r[0], "blush_bus_republished_total"), rounds);
    printf("%d outages in a row: convergence mean %.0f ms, longest %.0f ms\n", rounds, sum / rounds, worst);
    for (int i = 0; i < 3; i++) {
        int rc = test_blushd_stop(&r[i].d, SIGTERM, 10000);
        if (rc != 0) test_print_tail(r[i].d.log, 150);
        ASSERT_EQ_INT(rc, 0);
    }
    nats_kill(); /* before the case's folder goes: it writes in it */
}

/* ------------------------------------------------------------------ */
/* A NATS cluster                                                      */

typedef struct nnode {
    int port, cport, mport; /* clients, routes, monitoring (HTTP) */
    pid_t pid;
    char dir[700], name[8];
} nnode;

/* Node i of three, routed to the other two (one JetStream cluster). */
static void node_start(nnode *n, int i)
{
    char port[16], mport[16], cl[64], routes[160], log[800];
    snprintf(port, sizeof port, "%d", n[i].port);
    snprintf(mport, sizeof mport, "%d", n[i].mport);
    snprintf(cl, sizeof cl, "nats://127.0.0.1:%d", n[i].cport);
    routes[0] = 0;
    for (int j = 0; j < 3; j++)
        if (j != i)
            snprintf(routes + strlen(routes), sizeof routes - strlen(routes), "%snats://127.0.0.1:%d",
                     routes[0] ? "," : "", n[j].cport);
    snprintf(log, sizeof log, "%s/%s.log", test_tmpdir(), n[i].name);
    const char *argv[] = { "nats-server", "-js", "-a", "127.0.0.1", "-p", port, "-m", mport, "-sd", n[i].dir, "--server_name",
                           n[i].name, "--cluster_name", "blush", "--cluster", cl, "--routes", routes, NULL };
    n[i].pid = spawn(log, argv, NULL);
    for (int t = 0; t < 500 && !port_open(n[i].port); t++) usleep(10000);
    ASSERT(port_open(n[i].port));
}

/* The cluster's JetStream meta leader as node n reports it (its /jsz),
 * or "?". */
static void meta_leader(const nnode *n, char *out, size_t cap)
{
    static char body[1 << 16];
    snprintf(out, cap, "?");
    if (http_exchange(n->mport, "GET /jsz HTTP/1.0\r\n\r\n", body, sizeof body, 2000) != 200) return;
    const char *at = strstr(body, "\"meta_cluster\"");
    if (at) at = strstr(at, "\"leader\"");
    if (at) at = strchr(at + 8, '"');
    if (!at) return;
    size_t len = strcspn(at + 1, "\"");
    if (len >= cap) len = cap - 1;
    memcpy(out, at + 1, len);
    out[len] = 0;
}

/* The state bucket's stream as the cluster reports it: replicas and the
 * leader's name (leader[0] == 0 while it has none). */
static int bucket_info(int port, char *leader, size_t cap, int *current)
{
    char url[64];
    snprintf(url, sizeof url, "nats://127.0.0.1:%d", port);
    natsConnection *nc = NULL;
    jsCtx *js = NULL;
    jsStreamInfo *si = NULL;
    int replicas = -1;
    leader[0] = 0;
    *current = 0;
    if (natsConnection_ConnectTo(&nc, url) == NATS_OK && natsConnection_JetStream(&js, nc, NULL) == NATS_OK &&
        js_GetStreamInfo(&si, js, "KV_blush_t", NULL, NULL) == NATS_OK && si) {
        replicas = (int)si->Config->Replicas;
        if (si->Cluster && si->Cluster->Leader) snprintf(leader, cap, "%s", si->Cluster->Leader);
        for (int i = 0; si->Cluster && i < si->Cluster->ReplicasLen; i++)
            *current += si->Cluster->Replicas[i]->Current && !si->Cluster->Replicas[i]->Offline;
    }
    if (si) jsStreamInfo_Destroy(si);
    if (js) jsCtx_Destroy(js);
    if (nc) natsConnection_Destroy(nc);
    return replicas;
}

/* Three nats-server nodes clustered on loopback, the stage's buckets R3
 * (--bus-replicas 3); replica A on node 1, B on node 2, C on node 3 (each
 * lists its own node first). They converge on A's operator; then the node
 * that leads the state bucket is killed -9 while the operator streams
 * (BLUSH_BUS_CLUSTER_KILL=follower: a node that does not lead it): the
 * stage goes on (a new leader, the replicas on the dead node move to
 * another, consumers lost with it are made afresh), every viewer shows
 * states sent after the kill, and all three end on the operator's last
 * state. */
static void test_bus_cluster(void)
{
    SKIP_WITHOUT_NATS();
    static nnode n[3];
    for (int i = 0; i < 3; i++) {
        n[i].port = free_port();
        n[i].cport = free_port();
        n[i].mport = free_port();
        snprintf(n[i].name, sizeof n[i].name, "n%d", i + 1);
        snprintf(n[i].dir, sizeof n[i].dir, "%s/js-n%d", test_tmpdir(), i + 1);
        mkdir(n[i].dir, 0755);
    }
    for (int i = 0; i < 3; i++) node_start(n, i);
    static char urls[3][256];
    rep r[3];
    rep_replicas = "3";
    for (int i = 0; i < 3; i++) {
        snprintf(urls[i], sizeof urls[i], "nats://127.0.0.1:%d,nats://127.0.0.1:%d,nats://127.0.0.1:%d", n[i].port,
                 n[(i + 1) % 3].port, n[(i + 2) % 3].port);
        rep_urls = urls[i];
        rep_start(&r[i], (const char *[]){ "A", "B", "C" }[i], NULL);
    }
    rep_urls = NULL;
    rep_replicas = NULL;
    /* The cluster elects its JetStream leader first: a longer wait. */
    for (int i = 0; i < 3; i++) wait_ready(&r[i], 1, 30000);
    char leader[64];
    int current = 0, reps = bucket_info(n[0].port, leader, sizeof leader, &current);
    printf("cluster: bucket KV_blush_t with %d replicas, leader %s, %d followers current\n", reps, leader, current);
    ASSERT_EQ_INT(reps, 3);
    ASSERT(leader[0]);
    static stream_stage s;
    memset(&s, 0, sizeof s);
    s.r = r;
    s.nrep = 3;
    hello(&s.op, r[0].d.port);
    s.ho = do_open(&s.op, "ann", "stage");
    for (int i = 0; i < 3; i++) {
        uint32_t h;
        viewer(&s.v[i], &r[i], &h, WIRE_CONTENT_STATE);
    }
    s.next_send = test_now_ms();
    stream_for(&s, 1500);
    s.paused = 1;
    stream_for(&s, 1000);
    printf("cluster: operator on A (node n1) sent seq %u; viewers on A, B, C at %u, %u, %u\n", s.seq, s.last[0],
           s.last[1], s.last[2]);
    for (int i = 0; i < 3; i++) ASSERT_EQ_INT(s.last[i], s.seq);
    /* Kill the leader's node (or a follower's) while the operator streams. */
    int k = -1, follower = getenv("BLUSH_BUS_CLUSTER_KILL") && !strcmp(getenv("BLUSH_BUS_CLUSTER_KILL"), "follower");
    for (int i = 0; i < 3; i++)
        if (!strcmp(leader, n[i].name)) k = i;
    ASSERT(k >= 0);
    if (follower) k = (k + 1) % 3;
    s.paused = 0;
    s.next_send = test_now_ms();
    stream_for(&s, 300);
    uint32_t at_kill = s.seq;
    char meta[64];
    meta_leader(&n[(k + 1) % 3], meta, sizeof meta);
    double t_kill = test_now_ms();
    kill(n[k].pid, SIGKILL);
    waitpid(n[k].pid, NULL, 0);
    n[k].pid = 0;
    double ms[3] = { -1, -1, -1 };
    while (test_now_ms() - t_kill < 20000) {
        stream_for(&s, 5);
        int all = 1;
        for (int i = 0; i < 3; i++) {
            if (ms[i] < 0 && s.last[i] > at_kill) ms[i] = test_now_ms() - t_kill;
            all &= ms[i] >= 0;
        }
        if (all) break;
    }
    for (int i = 0; i < 3; i++) check_alive(&r[i]);
    printf("cluster: killed node %s (%s, replica %s's own node; meta leader %s) at seq %u; first newer state on "
           "A, B, C after %.0f, %.0f, %.0f ms\n", n[k].name,
           follower ? "a follower of the bucket" : "the bucket's leader", r[k].name, meta, at_kill, ms[0], ms[1], ms[2]);
    for (int i = 0; i < 3; i++)
        if (ms[i] < 0) {
            for (int j = 0; j < 3; j++) test_print_tail(r[j].d.log, 40);
            test_fail_at(__FILE__, __LINE__, "viewer on %s stayed at seq %u after the node's kill", r[i].name, s.last[i]);
        }
    if (getenv("BLUSH_BUS_LOGS"))
        for (int j = 0; j < 3; j++) test_print_tail(r[j].d.log, 30);
    stream_for(&s, 1000);
    s.paused = 1;
    stream_for(&s, 1500);
    printf("cluster: after the kill the operator sent up to seq %u; viewers at %u, %u, %u\n", s.seq, s.last[0],
           s.last[1], s.last[2]);
    for (int i = 0; i < 3; i++) ASSERT_EQ_INT(s.last[i], s.seq);
    int alive = (k + 1) % 3;
    char leader2[64];
    reps = bucket_info(n[alive].port, leader2, sizeof leader2, &current);
    printf("cluster: bucket now led by %s (%d replicas, %d followers current)\n", leader2, reps, current);
    ASSERT_EQ_INT(reps, 3);
    ASSERT(leader2[0]);
    if (!follower) ASSERT(strcmp(leader2, leader) != 0);
    /* A replica that was on the dead node joins again once the cluster
     * has a meta leader (a new one, if that node was it: 4 to 9 s). */
    for (int i = 0; i < 3; i++) wait_ready(&r[i], 1, 20000);
    for (int i = 0; i < 3; i++) {
        int rc = test_blushd_stop(&r[i].d, SIGTERM, 10000);
        if (rc != 0) test_print_tail(r[i].d.log, 60);
        ASSERT_EQ_INT(rc, 0);
    }
    for (int i = 0; i < 3; i++)
        if (n[i].pid) {
            kill(n[i].pid, SIGKILL);
            waitpid(n[i].pid, NULL, 0);
        }
}

/* Records the bucket's order of states: a watcher of the bucket (an
 * ordered consumer) sees the puts in revision order, though it may skip
 * one that a newer put of the same key replaced before it was delivered.
 * Each is (anger, fear) of the state decoded. */
typedef struct order_log {
    kvWatcher *w;
    pthread_t th;
    pthread_mutex_t mu;
    int stop;
    float fear[8192], anger[8192];
    int n;
} order_log;

static void *order_thread(void *arg)
{
    order_log *o = arg;
    for (;;) {
        pthread_mutex_lock(&o->mu);
        int stop = o->stop;
        pthread_mutex_unlock(&o->mu);
        if (stop) break;
        kvEntry *e = NULL;
        if (kvWatcher_Next(&e, o->w, 100) != NATS_OK || !e) continue;
        srv_busmsg m;
        char err[200];
        if (kvEntry_Operation(e) == kvOp_Put &&
            srv_busmsg_decode((const uint8_t *)kvEntry_Value(e), (size_t)kvEntry_ValueLen(e), &m, err, sizeof err) == 0 &&
            m.kind == SRV_BUSMSG_STATE) {
            pthread_mutex_lock(&o->mu);
            if (o->n < 8192) {
                o->anger[o->n] = m.weights[0];
                o->fear[o->n] = m.weights[1];
                o->n++;
            }
            pthread_mutex_unlock(&o->mu);
        }
        kvEntry_Destroy(e);
    }
    return NULL;
}

/* Two operators on A and B, N states each, pipelined: every replica ends
 * on the bucket's last state, and what each viewer saw is in the bucket's
 * order (a subsequence of it). */
static void test_bus_two_operators(void)
{
    SKIP_WITHOUT_NATS();
    nats_start();
    rep r[3];
    rep_start(&r[0], "A", NULL);
    rep_start(&r[1], "B", NULL);
    rep_start(&r[2], "C", NULL);
    for (int i = 0; i < 3; i++) wait_ready(&r[i], 1, 10000);
    static order_log ol;
    pthread_mutex_init(&ol.mu, NULL);
    char url[64];
    snprintf(url, sizeof url, "nats://127.0.0.1:%d", nats_port);
    natsConnection *nc;
    jsCtx *js;
    kvStore *kv;
    ASSERT(natsConnection_ConnectTo(&nc, url) == NATS_OK);
    ASSERT(natsConnection_JetStream(&js, nc, NULL) == NATS_OK);
    ASSERT(js_KeyValue(&kv, js, "blush_t") == NATS_OK);
    ASSERT(kvStore_WatchAll(&ol.w, kv, NULL) == NATS_OK);
    pthread_create(&ol.th, NULL, order_thread, &ol);
    client opa, opb, v[3];
    uint32_t ha, hb, hv[3];
    hello(&opa, r[0].d.port);
    ha = do_open(&opa, "ann", "stage");
    hello(&opb, r[1].d.port);
    hb = do_open(&opb, "ann", "stage");
    for (int i = 0; i < 3; i++) viewer(&v[i], &r[i], &hv[i], WIRE_CONTENT_STATE);
    int n = getenv("BLUSH_BUS_STATES") ? atoi(getenv("BLUSH_BUS_STATES")) : 300;
    /* fear tells the operator (0.1 A, 0.2 B), anger the index. */
    for (int i = 1; i <= n; i++) {
        /* anger + fear stays under 1: STATE shows them unnormalised */
        float ang = 0.7f * (float)i / (float)n, wa[2] = { ang, 0.1f }, wb[2] = { ang, 0.2f };
        send_state(&opa, ha, (uint32_t)i, 1.0f, 2, AF, wa, 0);
        send_state(&opb, hb, (uint32_t)i, 1.0f, 2, AF, wb, 0);
        /* 500 states a second from each: viewers at 60 fps see dozens. */
        usleep(2000);
    }
    ping_ok(&opa);
    ping_ok(&opb);
    /* Each viewer's states until a quiet half second. */
    static float seen_a[3][4096], seen_f[3][4096];
    int ns[3] = { 0 };
    for (int i = 0; i < 3; i++)
        while (next_state(&v[i], 1500) && ns[i] < 4096) {
            seen_a[i][ns[i]] = v[i].m.u.state.w[0].weight;
            seen_f[i][ns[i]] = v[i].m.u.state.w[1].weight;
            ns[i]++;
        }
    /* The bucket's last state, as it holds it. */
    kvEntry *last = NULL;
    ASSERT(kvStore_Get(&last, kv, "st.ann.stage") == NATS_OK);
    srv_busmsg lm;
    char lerr[200];
    ASSERT_OK(srv_busmsg_decode((const uint8_t *)kvEntry_Value(last), (size_t)kvEntry_ValueLen(last), &lm, lerr,
                                sizeof lerr));
    uint64_t last_rev = kvEntry_Revision(last);
    kvEntry_Destroy(last);
    float last_a = lm.weights[0], last_f = lm.weights[1];
    pthread_mutex_lock(&ol.mu);
    ol.stop = 1;
    int nb = ol.n;
    pthread_mutex_unlock(&ol.mu);
    pthread_join(ol.th, NULL);
    printf("bucket: last revision %llu; the test's watcher saw %d of the %d puts\n", (unsigned long long)last_rev, nb,
           2 * n);
    ASSERT_GT(nb, 0);
    for (int i = 0; i < 3; i++)
        printf("replica %s: last seen anger %g fear %g; bucket's last anger %g fear %g (%d puts)\n", r[i].name,
               (double)seen_a[i][ns[i] - 1], (double)seen_f[i][ns[i] - 1], (double)last_a, (double)last_f, nb);
    for (int i = 0; i < 3; i++) {
        ASSERT_GT(ns[i], 0);
        ASSERT_NEAR(seen_a[i][ns[i] - 1], last_a, 1e-6);
        ASSERT_NEAR(seen_f[i][ns[i] - 1], last_f, 1e-6);
        /* In the bucket's order: the states this viewer saw that the
         * test's watcher saw too come in increasing revision. */
        int at = 0, ok = 1, matched = 0;
        for (int k = 0; k < ns[i] && ok; k++) {
            if (seen_a[i][k] == 0 && seen_f[i][k] == 0) continue; /* the neutral start, before any state */
            int pos = -1;
            for (int q = 0; q < nb; q++)
                if (fabsf(ol.anger[q] - seen_a[i][k]) < 1e-7f && fabsf(ol.fear[q] - seen_f[i][k]) < 1e-7f) { pos = q; break; }
            if (pos < 0) continue;
            matched++;
            if (pos < at) {
                ok = 0;
                printf("replica %s: state %d (anger %g fear %g) is before the previous one in the bucket\n", r[i].name,
                       k, (double)seen_a[i][k], (double)seen_f[i][k]);
            }
            at = pos;
        }
        /* Each operator's own states in the order it sent them. */
        float prev[2] = { -1, -1 };
        for (int k = 0; k < ns[i] && ok; k++) {
            int o = seen_f[i][k] > 0.15f ? 1 : 0;
            if (seen_f[i][k] == 0) continue;
            if (seen_a[i][k] < prev[o]) {
                ok = 0;
                printf("replica %s: operator %c's state %g after its %g\n", r[i].name, "AB"[o], (double)seen_a[i][k],
                       (double)prev[o]);
            }
            prev[o] = seen_a[i][k];
        }
        printf("replica %s: %d states seen, %d of them also seen by the test's watcher, all in its order\n", r[i].name,
               ns[i], matched);
        ASSERT(ok);
    }
    long stale = metric(&r[0], "blush_bus_dropped_total{reason=\"stale\"}");
    printf("A dropped %ld stale states (older than its own put on the way)\n", stale);
    kvWatcher_Destroy(ol.w);
    kvStore_Destroy(kv);
    jsCtx_Destroy(js);
    natsConnection_Destroy(nc);
}

/* An upload on A: B and C list and open the new subject within 1 s. */
static void test_bus_upload(void)
{
    SKIP_WITHOUT_NATS();
    nats_start();
    rep r[3];
    rep_start(&r[0], "A", NULL);
    rep_start(&r[1], "B", NULL);
    rep_start(&r[2], "C", NULL);
    for (int i = 0; i < 3; i++) wait_ready(&r[i], 1, 10000);
    client up, lb[2];
    hello(&up, r[0].d.port);
    hello(&lb[0], r[1].d.port);
    hello(&lb[1], r[2].d.port);
    static float px[32 * 24];
    for (int i = 0; i < 32 * 24; i++) px[i] = 0.04f + 0.00005f * (float)i;
    wire_msg m = { .type = WIRE_UPLOAD_NEUTRAL };
    m.u.upload.new_subject = wire_cstr("carl");
    m.u.upload.source_subject = wire_cstr("ann");
    m.u.upload.width = 32;
    m.u.upload.height = 24;
    m.u.upload.pixels = px;
    uint32_t id = cl_send(&up, &m);
    EXPECT_REPLY(&up, WIRE_OK, id);
    struct timespec t0;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    double at[2] = { -1, -1 };
    while (ms_since(&t0) < 3000 && (at[0] < 0 || at[1] < 0)) {
        for (int i = 0; i < 2; i++) {
            if (at[i] >= 0) continue;
            wire_msg o = { .type = WIRE_OPEN };
            o.u.open.subject = wire_cstr("carl");
            o.u.open.instance = wire_cstr("");
            uint32_t oid = cl_send(&lb[i], &o);
            ASSERT_EQ_INT(cl_reply(&lb[i], 5000), 1);
            ASSERT_EQ_INT(lb[i].m.id, oid);
            if (lb[i].m.type == WIRE_OPENED) at[i] = ms_since(&t0);
        }
        usleep(10000);
    }
    printf("upload on A: served by B after %.0f ms, by C after %.0f ms\n", at[0], at[1]);
    ASSERT(at[0] >= 0 && at[0] < 1000);
    ASSERT(at[1] >= 0 && at[1] < 1000);
    ASSERT_EQ_INT(metric(&r[1], "blush_bus_subjects_loaded_total"), 1);
    /* Removed from the folder and A reloaded (SIGHUP): B and C drop it. */
    char path[900];
    snprintf(path, sizeof path, "%s/carl.exr", subjects_dir);
    ASSERT(unlink(path) == 0);
    kill(r[0].d.pid, SIGHUP);
    clock_gettime(CLOCK_MONOTONIC, &t0);
    at[0] = at[1] = -1;
    while (ms_since(&t0) < 3000 && (at[0] < 0 || at[1] < 0)) {
        for (int i = 0; i < 2; i++) {
            if (at[i] >= 0) continue;
            wire_msg o = { .type = WIRE_OPEN };
            o.u.open.subject = wire_cstr("carl");
            o.u.open.instance = wire_cstr("");
            uint32_t oid = cl_send(&lb[i], &o);
            ASSERT_EQ_INT(cl_reply(&lb[i], 5000), 1);
            ASSERT_EQ_INT(lb[i].m.id, oid);
            if (lb[i].m.type == WIRE_ERROR && lb[i].m.u.error.code == WIRE_CODE_NOT_FOUND) at[i] = ms_since(&t0);
        }
        usleep(10000);
    }
    printf("removal on A (SIGHUP): gone from B after %.0f ms, from C after %.0f ms\n", at[0], at[1]);
    ASSERT(at[0] >= 0 && at[0] < 1000);
    ASSERT(at[1] >= 0 && at[1] < 1000);
}

/* Hostile bytes in the bucket (garbage, a weight of 2, a state under
 * another instance's key): counted as malformed or foreign, never applied. */
static void test_bus_hostile(void)
{
    SKIP_WITHOUT_NATS();
    nats_start();
    rep a;
    rep_start(&a, "A", NULL);
    wait_ready(&a, 1, 10000);
    client op, v;
    uint32_t ho, hv;
    hello(&op, a.d.port);
    ho = do_open(&op, "ann", "stage");
    viewer(&v, &a, &hv, WIRE_CONTENT_STATE);
    float w[2] = { 0.25f, 0.125f }, got[2];
    set_state_ok(&op, ho, 7, 1.0f, 2, AF, w);
    ASSERT(wait_state_seq(&v, 7, got, 3000));
    char url[64];
    snprintf(url, sizeof url, "nats://127.0.0.1:%d", nats_port);
    natsConnection *nc;
    jsCtx *js;
    kvStore *kv;
    ASSERT(natsConnection_ConnectTo(&nc, url) == NATS_OK);
    ASSERT(natsConnection_JetStream(&js, nc, NULL) == NATS_OK);
    ASSERT(js_KeyValue(&kv, js, "blush_t") == NATS_OK);
    uint64_t rev;
    ASSERT(kvStore_PutString(&rev, kv, "st.ann.stage", "not a blushd message") == NATS_OK);
    srv_busmsg m = { .kind = SRV_BUSMSG_STATE, .pub = 1, .nb = 2, .global_scale = 1 };
    snprintf(m.origin, sizeof m.origin, "intruder");
    snprintf(m.subject, sizeof m.subject, "ann");
    snprintf(m.instance, sizeof m.instance, "stage");
    m.weights[0] = 0.5f;
    m.seq = 99;
    uint8_t buf[SRV_BUSMSG_MAX];
    size_t n = srv_busmsg_encode(&m, buf, sizeof buf);
    ASSERT(n > 0);
    /* weights[1] at byte n - 1 - 8 - 4: a weight of 2 */
    float two = 2.0f;
    uint8_t bad[SRV_BUSMSG_MAX];
    memcpy(bad, buf, n);
    memcpy(bad + n - 1 - 4 * 2 - 4, &two, 4);
    ASSERT(kvStore_Put(&rev, kv, "st.ann.stage", bad, (int)n) == NATS_OK);
    /* A valid state under another instance's key. */
    ASSERT(kvStore_Put(&rev, kv, "st.ann.other", buf, (int)n) == NATS_OK);
    usleep(500000);
    ASSERT_GE(metric(&a, "blush_bus_dropped_total{reason=\"malformed\"}"), 2);
    ASSERT_GE(metric(&a, "blush_bus_dropped_total{reason=\"foreign\"}"), 1);
    ASSERT_EQ_INT(next_state(&v, 300), 0); /* nothing applied */
    ping_ok(&op);
    kvStore_Destroy(kv);
    jsCtx_Destroy(js);
    natsConnection_Destroy(nc);
}

/* --bus-grace 1: an instance reopened within the grace (a failover)
 * starts from its state; one nobody held for longer ends (neutral). */
static void test_bus_grace(void)
{
    SKIP_WITHOUT_NATS();
    nats_start();
    rep a, b;
    rep_start(&a, "A", "1");
    rep_start(&b, "B", "1");
    wait_ready(&a, 1, 10000);
    wait_ready(&b, 1, 10000);
    client op;
    hello(&op, a.d.port);
    uint32_t ho = do_open(&op, "ann", "stage");
    float w[2] = { 0.4f, 0.2f }, got[2];
    set_state_ok(&op, ho, 5, 1.0f, 2, AF, w);
    cl_close(&op);
    usleep(200000);
    client v;
    uint32_t hv;
    viewer(&v, &b, &hv, WIRE_CONTENT_STATE);
    ASSERT(wait_state_seq(&v, 5, got, 3000));
    ASSERT_NEAR(got[0], 0.4f, 1e-6);
    cl_close(&v);
    /* Nobody holds it now: after the presence expiry (6 s) and the grace. */
    client v2;
    struct timespec t0;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (int t = 0; t < 200; t++) {
        if (metric(&a, "blush_bus_instances_ended_total") + metric(&b, "blush_bus_instances_ended_total") >= 1) break;
        usleep(50000);
    }
    printf("instance ended %.0f ms after its last holder closed (--bus-grace 1)\n", ms_since(&t0));
    ASSERT_GE(metric(&b, "blush_bus_instances_ended_total") + metric(&a, "blush_bus_instances_ended_total"), 1);
    usleep(300000);
    viewer(&v2, &a, &hv, WIRE_CONTENT_STATE);
    ASSERT(next_state(&v2, 3000));
    ASSERT_EQ_INT(v2.m.u.state.state_seq, 0);
    ASSERT_NEAR(v2.m.u.state.w[0].weight, 0.0f, 1e-9);
}

static const test_case cases[] = {
    TEST(test_bus_three_replicas), TEST(test_bus_failover), TEST(test_bus_haproxy_failover), TEST(test_bus_curves), TEST(test_bus_outage), TEST(test_bus_two_operators),
    TEST(test_bus_upload),         TEST(test_bus_hostile), TEST(test_bus_grace), TEST(test_bus_cluster),
    TEST(test_bus_usage),
    { 0 },
};

int main(int argc, char **argv) { return test_main(cases, argc, argv); }
