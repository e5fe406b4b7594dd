/* The Live Link Face receiver and protocol 1.1 end to end, over real
 * loopback sockets: every one-curve recording of tests/data/livelink (the
 * named curve rises, every other stays 0), malformed datagrams dropped and
 * counted by reason with the rig unchanged and the server answering,
 * packets in -> STATE out with the same curve values and a derived
 * happiness that rises with mouthSmile, SET_CURVES refusals, the
 * operator/derived combination, and a rendered frame that changes with
 * jawOpen. */
#include <errno.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <time.h>
#include <turbojpeg.h>
#include <unistd.h>

#include "srvtest.h"
#include "blush_client.h"

/* ------------------------------------------------------------------ */
/* Subjects                                                            */

/* ann: 32x24 with melanin, bases happiness, anger, exercise. */
static void make_livelink_subjects(const char *dir)
{
    rig_error err;
    rig_map neutral, mel, t[3];
    fill_map(&neutral, 32, 24, 0.05f, 0.05f, 1);
    fill_map(&mel, 32, 24, 0.05f, 0.1f, 2);
    for (int i = 0; i < 3; i++) fill_map(&t[i], 32, 24, 0.08f + 0.02f * (float)i, 0.05f, 3 + i);
    rig_target tg[3] = { { "happiness", &t[0] }, { "anger", &t[1] }, { "exercise", &t[2] } };
    rig_build_params p = { 0 };
    p.name = "ann";
    p.basis_width = 16;
    p.basis_height = 12;
    rig_subject *s = NULL;
    if (rig_subject_build(&neutral, &mel, tg, 3, &p, NULL, &s, &err) < 0) test_fail_at(__FILE__, __LINE__, "build: %s", err.msg);
    char path[1024];
    snprintf(path, sizeof path, "%s/ann.exr", dir);
    if (rig_subject_write(path, s, &err) < 0) test_fail_at(__FILE__, __LINE__, "write: %s", err.msg);
    rig_subject_free(s);
    rig_map_free(&neutral);
    rig_map_free(&mel);
    for (int i = 0; i < 3; i++) rig_map_free(&t[i]);
}

/* blushd with --metrics and --livelink on ephemeral ports, applying
 * Live Link to the shared rig ann/live. */
static void start_livelink_server(server *sv, const char *const *extra)
{
    srvtest_subjects = make_livelink_subjects;
    srvtest_livelink_rig = "ann/live";
    start_server_args(sv, extra, 1);
}

/* ------------------------------------------------------------------ */
/* 1.1 helpers                                                         */

static uint32_t subscribe_state(client *c, uint32_t handle)
{
    wire_msg m = { .type = WIRE_SUBSCRIBE };
    m.u.subscribe.handle = handle;
    m.u.subscribe.content = WIRE_CONTENT_STATE;
    m.u.subscribe.encoding = 99; /* ignored for state streams */
    m.u.subscribe.width = 12345;
    uint32_t id = cl_send(c, &m);
    EXPECT_REPLY(c, WIRE_SUBSCRIBED, id);
    ASSERT_EQ_INT(c->m.u.subscribed.content, WIRE_CONTENT_STATE);
    ASSERT_EQ_INT(c->m.u.subscribed.encoding, 0);
    ASSERT_EQ_INT(c->m.u.subscribed.width, 0);
    ASSERT_EQ_INT(c->m.u.subscribed.height, 0);
    return c->m.u.subscribed.stream;
}

/* The next STATE within timeout_ms (other messages are skipped): 1 or 0. */
static int next_state(client *c, int timeout_ms)
{
    for (;;) {
        int rc = cl_recv(c, timeout_ms);
        if (rc != 1) return 0;
        if (c->m.type == WIRE_STATE) return 1;
    }
}

static float state_weight(const client *c, const char *basis)
{
    const wire_state_msg *s = &c->m.u.state;
    for (int i = 0; i < s->n; i++)
        if (wire_str_eq(s->w[i].basis, basis)) return s->w[i].weight;
    test_fail_at(__FILE__, __LINE__, "STATE has no basis %s", basis);
}

/* Subscribes c to the state of rig h and reads the first STATE (in c->m). */
static void watch_state(client *c, uint32_t h)
{
    subscribe_state(c, h);
    if (!next_state(c, 5000)) test_fail_at(__FILE__, __LINE__, "no first STATE on handle %u", (unsigned)h);
}

/* c past WELCOME with ann/INSTANCE open and its state watched (the first
 * STATE in c->m); returns the handle. */
static uint32_t watch_rig(client *c, const server *sv, const char *instance)
{
    hello(c, sv->port);
    uint32_t h = do_open(c, "ann", instance);
    watch_state(c, h);
    return h;
}

static int udp_socket(void)
{
    int fd = socket(AF_INET, SOCK_DGRAM, 0);
    ASSERT(fd >= 0);
    int big = 1 << 20;
    setsockopt(fd, SOL_SOCKET, SO_SNDBUF, &big, sizeof big);
    return fd;
}

static void udp_send(int fd, int port, const void *p, size_t n)
{
    struct sockaddr_in a = { .sin_family = AF_INET, .sin_port = htons((uint16_t)port),
                             .sin_addr.s_addr = htonl(INADDR_LOOPBACK) };
    ssize_t k = sendto(fd, p, n, 0, (struct sockaddr *)&a, sizeof a);
    if (k != (ssize_t)n) test_fail_at(__FILE__, __LINE__, "sendto %zu bytes: %s", n, strerror(errno));
}

/* Big-endian fields of a recorded packet, read here independently of the
 * codec under test: the curves are the last 61 * 4 bytes. */
static float be_f32(const uint8_t *p)
{
    uint32_t u = ((uint32_t)p[0] << 24) | ((uint32_t)p[1] << 16) | ((uint32_t)p[2] << 8) | p[3];
    float f;
    memcpy(&f, &u, 4);
    return f;
}
static void put_be_f32(uint8_t *p, float f)
{
    uint32_t u;
    memcpy(&u, &f, 4);
    p[0] = (uint8_t)(u >> 24); p[1] = (uint8_t)(u >> 16); p[2] = (uint8_t)(u >> 8); p[3] = (uint8_t)u;
}
static void put_be32(uint8_t *p, uint32_t u)
{
    p[0] = (uint8_t)(u >> 24); p[1] = (uint8_t)(u >> 16); p[2] = (uint8_t)(u >> 8); p[3] = (uint8_t)u;
}

/* The recordings' packets are 320 bytes: version, 32-byte device id,
 * 18-byte subject, 16 bytes of frame time, count, 61 curves. */
#define PKT_LEN 320
#define PKT_DEVICE 5
#define PKT_FRAME (1 + 4 + 32 + 4 + 18)
#define PKT_COUNT (PKT_FRAME + 16)
#define PKT_CURVES (PKT_COUNT + 1)

/* The device id of the packets this program writes by hand. */
#define STAGE_DEVICE "0123456789abcdef0123456789abcdef"

/* A packet from `device` named `subject` at `frame`, 60 fps, all 61
 * curves 0. */
static void ll_packet(wire_ll_packet *p, const char *device, const char *subject, int frame)
{
    memset(p, 0, sizeof *p);
    p->device = wire_cstr(device);
    p->subject = wire_cstr(subject);
    p->frame = frame;
    p->rate_num = 60;
    p->rate_den = 1;
    p->count = WIRE_NCURVES;
}

/* p written by the codec and sent to the server's Live Link port. */
static void ll_send(int u, int port, const wire_ll_packet *p)
{
    uint8_t buf[PKT_LEN + 64];
    int n = wire_ll_write(p, buf, sizeof buf);
    ASSERT_GT(n, 0);
    udp_send(u, port, buf, (size_t)n);
}

static blush_client_recording *load_recording(const char *name)
{
    char rel[256], path[1024];
    snprintf(rel, sizeof rel, "tests/data/livelink/%s", name);
    test_source_path(rel, path, sizeof path);
    blush_client_recording *r = NULL;
    blush_client_error err;
    if (blush_client_recording_load(path, &r, &err) < 0) test_fail_at(__FILE__, __LINE__, "%s", err.msg);
    return r;
}

static long dropped(int mport, const char *reason)
{
    char key[96];
    snprintf(key, sizeof key, "blush_livelink_dropped_total{reason=\"%s\"}", reason);
    return scrape(mport, key);
}

/* ------------------------------------------------------------------ */
/* Tests                                                               */

/* Every one-curve recording, each from its own device id (the files share
 * one id and one range of frame numbers, which would otherwise be
 * reordered): before each, a zero packet; then, in every STATE, the named
 * curve never falls and ends at the last applied value, and every other
 * curve is exactly 0. The recordings step each curve from -1 to 1; the
 * negative half of a coefficient is out of range: applied clamped to 0 and
 * counted as clamped. */
static void test_every_one_curve_recording(void)
{
    server sv;
    start_livelink_server(&sv, NULL);
    client c;
    watch_rig(&c, &sv, "live");
    ASSERT_EQ_INT(c.m.u.state.m, 0); /* no curves yet */
    ASSERT_EQ_INT(c.m.u.state.n, 3);
    int u = udp_socket();
    long applied = 0, out_of_range = 0;
    for (int ci = 0; ci < WIRE_NCURVES; ci++) {
        char file[96], lower[64];
        snprintf(lower, sizeof lower, "%s", wire_curve_names[ci]);
        for (char *p = lower; *p; p++) *p = (char)(*p >= 'A' && *p <= 'Z' ? *p - 'A' + 'a' : *p);
        snprintf(file, sizeof file, "debug-%s.gesichter", lower);
        blush_client_recording *r = load_recording(file);
        ASSERT(r->n > 10);
        uint8_t pkt[PKT_LEN];
        ASSERT_EQ_INT(r->len[0], PKT_LEN);
        memcpy(pkt, r->packet[0], PKT_LEN);
        /* This recording's device: the last two characters of the id. */
        char tag[3];
        snprintf(tag, sizeof tag, "%02x", ci);
        pkt[PKT_DEVICE + 30] = (uint8_t)tag[0];
        pkt[PKT_DEVICE + 31] = (uint8_t)tag[1];
        memset(pkt + PKT_CURVES, 0, 61 * 4);
        put_be32(pkt + PKT_FRAME, 0);
        udp_send(u, sv.uport, pkt, PKT_LEN);
        applied++;
        for (;;) {
            if (!next_state(&c, 5000)) test_fail_at(__FILE__, __LINE__, "%s: no STATE for the zero packet", file);
            const wire_state_msg *s = &c.m.u.state;
            ASSERT_EQ_INT(s->m, WIRE_NCURVES);
            int zero = 1;
            for (int i = 0; i < s->m; i++) zero &= s->c[i].value == 0.0f;
            if (zero) break;
        }
        float last = 0, seen_max = -10;
        int nseen = 0;
        for (int k = 0; k < r->n; k++) {
            ASSERT_EQ_INT(r->len[k], PKT_LEN);
            memcpy(pkt, r->packet[k], PKT_LEN);
            pkt[PKT_DEVICE + 30] = (uint8_t)tag[0];
            pkt[PKT_DEVICE + 31] = (uint8_t)tag[1];
            float v = be_f32(pkt + PKT_CURVES + 4 * ci);
            if (ci < WIRE_CURVE_SHAPES && v < 0) { out_of_range++; v = 0; }
            applied++;
            last = v;
            udp_send(u, sv.uport, pkt, PKT_LEN);
        }
        float prev = -10;
        for (;;) {
            if (!next_state(&c, 5000))
                test_fail_at(__FILE__, __LINE__, "%s: STATE never reached %s = %g (last %g)", file, wire_curve_names[ci],
                             (double)last, (double)prev);
            const wire_state_msg *s = &c.m.u.state;
            ASSERT_EQ_INT(s->m, WIRE_NCURVES);
            for (int i = 0; i < s->m; i++) {
                ASSERT(wire_str_eq(s->c[i].name, wire_curve_names[i]));
                if (i != ci && s->c[i].value != 0.0f)
                    test_fail_at(__FILE__, __LINE__, "%s: curve %s is %g, expected 0", file, wire_curve_names[i],
                                 (double)s->c[i].value);
            }
            float v = s->c[ci].value;
            if (v < prev) test_fail_at(__FILE__, __LINE__, "%s: %s fell from %g to %g", file, wire_curve_names[ci],
                                       (double)prev, (double)v);
            prev = v;
            nseen++;
            if (v > seen_max) seen_max = v;
            if (fabsf(v - last) <= 1e-6f) break;
        }
        ASSERT_GE(nseen, 1);
        /* It rose: the recordings end at the top of their range. */
        ASSERT_GE(seen_max, 0.95);
        blush_client_recording_free(r);
    }
    close(u);
    ASSERT_EQ_INT(scrape(sv.mport, "blush_livelink_applied_total"), applied);
    ASSERT_EQ_INT(dropped(sv.mport, "value"), 0);
    ASSERT_EQ_INT(scrape(sv.mport, "blush_livelink_clamped_total{reason=\"range\"}"), out_of_range);
    ASSERT_EQ_INT(dropped(sv.mport, "reordered"), 0);
    ASSERT_EQ_INT(dropped(sv.mport, "truncated"), 0);
    /* 52 coefficient recordings have their negative half clamped (33 packets of 66). */
    ASSERT_EQ_INT(out_of_range, 52 * 33);
    cl_close(&c);
    stop_server(&sv);
}

/* A good packet (from the jawOpen recording, jawOpen 0.5 and mouthSmile
 * 0.25 written in), then every kind of bad datagram: nothing changes the
 * rig, each is counted under its reason, and the server still answers. */
static void test_malformed_datagrams(void)
{
    server sv;
    start_livelink_server(&sv, NULL);
    client c;
    watch_rig(&c, &sv, "live");
    blush_client_recording *r = load_recording("debug-jawopen.gesichter");
    uint8_t good[PKT_LEN];
    memcpy(good, r->packet[40], PKT_LEN);
    blush_client_recording_free(r);
    memset(good + PKT_CURVES, 0, 61 * 4);
    put_be_f32(good + PKT_CURVES + 4 * 17, 0.5f);
    put_be_f32(good + PKT_CURVES + 4 * 23, 0.25f);
    put_be_f32(good + PKT_CURVES + 4 * 52, -0.75f);
    int u = udp_socket();
    udp_send(u, sv.uport, good, PKT_LEN);
    do ASSERT(next_state(&c, 5000)); while (c.m.u.state.m == 0);
    ASSERT_NEAR(c.m.u.state.c[17].value, 0.5, 0);
    uint32_t seq_before = c.m.u.state.state_seq;

    static uint8_t big[65507];
    long n_trunc = 0;
    /* Truncated at every byte, the empty datagram included. */
    for (size_t k = 0; k < PKT_LEN; k++) {
        udp_send(u, sv.uport, good, k);
        n_trunc++;
        if (k % 64 == 63) usleep(2000); /* keep the kernel's buffer from overflowing */
    }
    uint8_t b[PKT_LEN];
    /* A device id length past the end, and a subject length past it. */
    memcpy(b, good, PKT_LEN); put_be32(b + 1, 0xffffffffu); udp_send(u, sv.uport, b, PKT_LEN); n_trunc++;
    memcpy(b, good, PKT_LEN); put_be32(b + 1 + 4 + 32, 1000); udp_send(u, sv.uport, b, PKT_LEN); n_trunc++;
    /* Curve counts 0 and 255. */
    memcpy(b, good, PKT_LEN); b[PKT_COUNT] = 0; udp_send(u, sv.uport, b, PKT_LEN);
    memcpy(b, good, PKT_LEN); b[PKT_COUNT] = 255; udp_send(u, sv.uport, b, PKT_LEN);
    /* A NaN and a negative sub-frame (curve values out of range are
     * clamped, not dropped: test_clamped_values). */
    memcpy(b, good, PKT_LEN); put_be_f32(b + PKT_FRAME + 4, NAN); udp_send(u, sv.uport, b, PKT_LEN);
    memcpy(b, good, PKT_LEN); put_be_f32(b + PKT_FRAME + 4, -0.5f); udp_send(u, sv.uport, b, PKT_LEN);
    /* Wrong versions. */
    memcpy(b, good, PKT_LEN); b[0] = 5; udp_send(u, sv.uport, b, PKT_LEN);
    memcpy(b, good, PKT_LEN); b[0] = 7; udp_send(u, sv.uport, b, PKT_LEN);
    /* 64 KiB datagrams: a good packet followed by zeros, and one whose
     * device id claims 65,000 bytes (more than a name may be). */
    memset(big, 0, sizeof big);
    memcpy(big, good, PKT_LEN);
    udp_send(u, sv.uport, big, sizeof big);
    memcpy(big, good, PKT_LEN);
    put_be32(big + 1, 65000);
    udp_send(u, sv.uport, big, sizeof big);
    /* An older frame time from the same device: reordered. */
    memcpy(b, good, PKT_LEN);
    put_be32(b + PKT_FRAME, 1300);
    put_be_f32(b + PKT_CURVES + 4 * 17, 0.9f);
    udp_send(u, sv.uport, b, PKT_LEN);

    /* Alive: a PING is answered, and no STATE came (the rig is unchanged). */
    wire_msg ping = { .type = WIRE_PING, .u.ping.client_time = 42 };
    uint32_t pid = cl_send(&c, &ping);
    for (;;) {
        int rc = cl_recv(&c, 5000);
        ASSERT_EQ_INT(rc, 1);
        if (c.m.type == WIRE_STATE)
            test_fail_at(__FILE__, __LINE__, "a bad datagram changed the rig (seq %u, jawOpen %g)", c.m.u.state.state_seq,
                         (double)c.m.u.state.c[17].value);
        if (c.m.type == WIRE_PONG) break;
    }
    ASSERT_EQ_INT(c.m.id, pid);
    ASSERT_EQ_INT(c.m.u.pong.client_time, 42);
    /* The counts settle once every datagram was read. */
    for (int i = 0; i < 100 && dropped(sv.mport, "reordered") < 1; i++) usleep(20000);
    ASSERT_EQ_INT(dropped(sv.mport, "truncated"), n_trunc);
    ASSERT_EQ_INT(dropped(sv.mport, "count"), 2);
    ASSERT_EQ_INT(dropped(sv.mport, "value"), 2);
    ASSERT_EQ_INT(dropped(sv.mport, "version"), 2);
    ASSERT_EQ_INT(dropped(sv.mport, "trailing"), 1);
    ASSERT_EQ_INT(dropped(sv.mport, "name"), 1);
    ASSERT_EQ_INT(dropped(sv.mport, "reordered"), 1);
    ASSERT_EQ_INT(scrape(sv.mport, "blush_livelink_applied_total"), 1);
    ASSERT_EQ_INT(cl_recv(&c, 200), 0); /* still no STATE */
    /* A new subscriber sees the good packet's curves. */
    client v;
    watch_rig(&v, &sv, "live");
    ASSERT_EQ_INT(v.m.u.state.state_seq, seq_before);
    ASSERT_NEAR(v.m.u.state.c[17].value, 0.5, 0);
    ASSERT_NEAR(v.m.u.state.c[23].value, 0.25, 0);
    ASSERT_NEAR(v.m.u.state.c[52].value, -0.75, 0);
    close(u);
    cl_close(&v);
    cl_close(&c);
    stop_server(&sv);
}

/* Packets in -> STATE out: the 61 curves equal to 1e-6, and the derived
 * happiness rises with mouthSmile; then an operator's SET_STATE adds to it
 * (exercise from the operator only), as docs/SERVER.md says. */
static void test_packets_to_state(void)
{
    server sv;
    start_livelink_server(&sv, NULL);
    client c;
    uint32_t h = watch_rig(&c, &sv, "live");
    ASSERT_NEAR(state_weight(&c, "happiness"), 0, 0);
    int u = udp_socket();
    float prev_h = 0;
    for (int k = 1; k <= 4; k++) {
        wire_ll_packet p;
        ll_packet(&p, STAGE_DEVICE, "stage-phone", 1000 + k);
        p.subframe = 0.5f;
        p.curves[23] = p.curves[24] = 0.25f * (float)k; /* mouthSmileLeft/Right */
        p.curves[17] = 0.1f * (float)k;                 /* jawOpen */
        p.curves[0] = 0.0123f * (float)k;               /* eyeBlinkLeft */
        p.curves[52] = -0.3f;                           /* headYaw */
        p.curves[60] = 0.2f * (float)k;                 /* rightEyeRoll */
        ll_send(u, sv.uport, &p);
        for (;;) {
            ASSERT(next_state(&c, 5000));
            if (c.m.u.state.m == WIRE_NCURVES && c.m.u.state.c[23].value == p.curves[23]) break;
        }
        for (int i = 0; i < WIRE_NCURVES; i++) ASSERT_NEAR(c.m.u.state.c[i].value, p.curves[i], 1e-6);
        float hap = state_weight(&c, "happiness");
        if (!(hap > prev_h)) test_fail_at(__FILE__, __LINE__, "smile %g: happiness %g did not rise from %g",
                                          (double)p.curves[23], (double)hap, (double)prev_h);
        /* A smile alone is half the prototype (AU12 without AU6). */
        ASSERT_LE(hap, 0.5 + 1e-6);
        ASSERT_NEAR(state_weight(&c, "exercise"), 0, 0);
        prev_h = hap;
        usleep(100000);
    }
    ASSERT_GT(prev_h, 0.4);
    /* The operator adds happiness 0.3 and exercise 0.5: applied weights
     * are the sums, normalised by the model's rule when over 1. */
    const char *names[2] = { "happiness", "exercise" };
    float w[2] = { 0.3f, 0.5f };
    wire_msg m = { .type = WIRE_SET_STATE, .flags = WIRE_FLAG_ACK };
    m.u.set_state.handle = h;
    m.u.set_state.seq = 7;
    m.u.set_state.global_scale = 1.5f;
    m.u.set_state.n = 2;
    for (int i = 0; i < 2; i++) { m.u.set_state.w[i].basis = wire_cstr(names[i]); m.u.set_state.w[i].weight = w[i]; }
    uint32_t id = cl_send(&c, &m);
    int got_ok = 0, got_state = 0;
    while (!got_ok || !got_state) {
        ASSERT_EQ_INT(cl_recv(&c, 5000), 1);
        if (c.m.type == WIRE_OK) { ASSERT_EQ_INT(c.m.id, id); got_ok = 1; }
        else if (c.m.type == WIRE_STATE && c.m.u.state.global_scale == 1.5f) {
            got_state = 1;
            float hsum = 0.3f + prev_h > 1 ? 1 : 0.3f + prev_h, sum = hsum + 0.5f;
            float norm = sum > 1 ? 1.0f / sum : 1.0f;
            ASSERT_NEAR(state_weight(&c, "happiness"), hsum * norm, 1e-5);
            ASSERT_NEAR(state_weight(&c, "exercise"), 0.5f * norm, 1e-5);
            ASSERT_NEAR(state_weight(&c, "anger"), 0, 0);
            /* state_seq: the larger of SET_STATE's 7 and the receiver's 4. */
            ASSERT_EQ_INT(c.m.u.state.state_seq, 7);
            ASSERT_EQ_INT(c.m.u.state.m, WIRE_NCURVES);
        }
    }
    close(u);
    cl_close(&c);
    stop_server(&sv);
}

static uint32_t set_curves(client *c, uint32_t h, uint32_t seq, int n, const char *const *names, const float *v)
{
    wire_msg m = { .type = WIRE_SET_CURVES, .flags = WIRE_FLAG_ACK };
    m.u.set_curves.handle = h;
    m.u.set_curves.seq = seq;
    m.u.set_curves.n = (uint16_t)n;
    for (int i = 0; i < n; i++) { m.u.set_curves.c[i].name = wire_cstr(names[i]); m.u.set_curves.c[i].value = v[i]; }
    return cl_send(c, &m);
}

/* SET_CURVES over TCP: refusals in the protocol's order, the previous
 * curves kept; the viewer role is refused. */
static void test_set_curves_errors(void)
{
    server sv;
    start_livelink_server(&sv, NULL);
    client c;
    hello(&c, sv.port);
    uint32_t h = do_open(&c, "ann", "");
    const char *jaw[1] = { "jawOpen" };
    float quarter[1] = { 0.25f };
    uint32_t id = set_curves(&c, h, 1, 1, jaw, quarter);
    EXPECT_REPLY(&c, WIRE_OK, id);
    const char *unknown[2] = { "jawOpen", "jawClose" };
    float v2[2] = { 0.5f, 0.5f };
    id = set_curves(&c, h, 2, 2, unknown, v2);
    EXPECT_ERROR(&c, WIRE_CODE_NOT_FOUND, id);
    ASSERT_STR_CONTAINS(c.m.u.error.message.ptr, "jawClose");
    /* An unknown name wins over a bad value (existence before values). */
    float bad[2] = { NAN, 0.5f };
    id = set_curves(&c, h, 3, 2, unknown, bad);
    EXPECT_ERROR(&c, WIRE_CODE_NOT_FOUND, id);
    float nan1[1] = { NAN }, over[1] = { 1.5f }, neg[1] = { -0.01f }, inf1[1] = { INFINITY };
    id = set_curves(&c, h, 4, 1, jaw, nan1);
    EXPECT_ERROR(&c, WIRE_CODE_INVALID_VALUE, id);
    id = set_curves(&c, h, 5, 1, jaw, over);
    EXPECT_ERROR(&c, WIRE_CODE_INVALID_VALUE, id);
    id = set_curves(&c, h, 6, 1, jaw, neg);
    EXPECT_ERROR(&c, WIRE_CODE_INVALID_VALUE, id);
    const char *yaw[1] = { "headYaw" };
    float four[1] = { 4.0f };
    id = set_curves(&c, h, 7, 1, yaw, four);
    EXPECT_ERROR(&c, WIRE_CODE_INVALID_VALUE, id);
    id = set_curves(&c, h, 8, 1, yaw, inf1);
    EXPECT_ERROR(&c, WIRE_CODE_INVALID_VALUE, id);
    const char *twice[2] = { "jawOpen", "jawOpen" };
    id = set_curves(&c, h, 9, 2, twice, v2);
    EXPECT_ERROR(&c, WIRE_CODE_INVALID_VALUE, id);
    id = set_curves(&c, 999, 10, 1, jaw, quarter);
    EXPECT_ERROR(&c, WIRE_CODE_NOT_FOUND, id);
    /* 65 entries: over the codec's list limit. */
    uint8_t raw[WIRE_HEADER_SIZE + 10];
    wire_header hd = { 10, WIRE_SET_CURVES, 0, 77 };
    wire_header_write(raw, &hd);
    memset(raw + WIRE_HEADER_SIZE, 0, 10);
    raw[WIRE_HEADER_SIZE] = (uint8_t)h;
    raw[WIRE_HEADER_SIZE + 8] = 65;
    send_raw(&c, raw, sizeof raw);
    EXPECT_ERROR(&c, WIRE_CODE_LIMIT, 77);
    /* The previous curves stayed: the first STATE shows jawOpen 0.25 and
     * the seq of the last accepted SET_CURVES. */
    watch_state(&c, h);
    ASSERT_EQ_INT(c.m.u.state.m, WIRE_NCURVES);
    ASSERT_NEAR(c.m.u.state.c[17].value, 0.25, 0);
    ASSERT_EQ_INT(c.m.u.state.state_seq, 1);
    for (int i = 0; i < WIRE_NCURVES; i++)
        if (i != 17) ASSERT_NEAR(c.m.u.state.c[i].value, 0, 0);
    /* SET_CURVES with n = 0 clears the curves: m is 0 again. */
    id = set_curves(&c, h, 11, 0, NULL, NULL);
    int ok = 0, cleared = 0;
    while (!ok || !cleared) {
        ASSERT_EQ_INT(cl_recv(&c, 5000), 1);
        if (c.m.type == WIRE_OK) ok = 1;
        if (c.m.type == WIRE_STATE && c.m.u.state.m == 0) cleared = 1;
    }
    cl_close(&c);
    stop_server(&sv);
}

/* Only sources on --livelink-allow reach the rig: loopback is refused
 * when the list names another network. */
static void test_allow_list(void)
{
    server sv;
    const char *extra[] = { "--livelink-allow", "10.0.0.0/8,192.168.1.7", NULL };
    start_livelink_server(&sv, extra);
    wire_ll_packet p;
    ll_packet(&p, "dev", "s", 0);
    p.curves[17] = 1;
    int u = udp_socket();
    for (int i = 0; i < 3; i++) ll_send(u, sv.uport, &p);
    for (int i = 0; i < 100 && dropped(sv.mport, "forbidden") < 3; i++) usleep(20000);
    ASSERT_EQ_INT(dropped(sv.mport, "forbidden"), 3);
    ASSERT_EQ_INT(scrape(sv.mport, "blush_livelink_applied_total"), 0);
    close(u);
    stop_server(&sv);
    /* Bad options are usage errors (exit 2). */
    EXPECT_BLUSHD_REFUSED("no subject \"nobody\"", "--livelink 127.0.0.1:0 --livelink-rig nobody/x");
    EXPECT_BLUSHD_REFUSED("300.1.1.1", "--livelink 127.0.0.1:0 --livelink-rig ann/x --livelink-allow 300.1.1.1");
    EXPECT_BLUSHD_REFUSED("--livelink-rig", "--livelink 127.0.0.1:0");
}

/* Served rendered frames follow the curves: jawOpen opens the mouth, the
 * head turns with headYaw, and the same curves give the same frame. */
static void test_rendered_frame_follows_jaw(void)
{
    server sv;
    start_livelink_server(&sv, NULL);
    client c;
    hello(&c, sv.port);
    uint32_t h = do_open(&c, "ann", "");
    wire_msg m = { .type = WIRE_SUBSCRIBE };
    m.u.subscribe.handle = h;
    m.u.subscribe.content = WIRE_CONTENT_RENDER;
    m.u.subscribe.encoding = WIRE_ENC_U8;
    m.u.subscribe.width = 96;
    m.u.subscribe.height = 96;
    uint32_t id = cl_send(&c, &m);
    ASSERT_EQ_INT(cl_reply(&c, 5000), 1);
    if (c.m.type == WIRE_ERROR && c.m.u.error.code == WIRE_CODE_UNSUPPORTED) {
        printf("renderer not available: skipped\n");
        cl_close(&c);
        stop_server(&sv);
        return;
    }
    ASSERT_EQ_INT(c.m.type, WIRE_SUBSCRIBED);
    ASSERT_EQ_INT(c.m.id, id);
    static uint8_t f0[96 * 96 * 3], f1[96 * 96 * 3], f2[96 * 96 * 3];
    uint8_t *dst[3] = { f0, f1, f2 };
    const char *jaw[1] = { "jawOpen" }, *yaw[1] = { "headYaw" };
    float one[1] = { 1.0f }, half[1] = { 0.5f };
    for (int k = 0; k < 3; k++) {
        if (k == 1) set_curves(&c, h, 1, 1, jaw, one);
        if (k == 2) set_curves(&c, h, 2, 1, yaw, half);
        for (;;) {
            int rc = cl_recv(&c, 60000);
            if (rc != 1) test_fail_at(__FILE__, __LINE__, "no frame %d (see %s)", k, sv.log);
            if (c.m.type == WIRE_ERROR)
                test_fail_at(__FILE__, __LINE__, "error %.*s", c.m.u.error.message.len, c.m.u.error.message.ptr);
            if (c.m.type == WIRE_FRAME && c.m.u.frame.state_seq == (uint32_t)k) break;
        }
        ASSERT_EQ_INT(c.m.u.frame.data_len, sizeof f0);
        memcpy(dst[k], c.m.u.frame.data, sizeof f0);
    }
    int d01 = 0, d12 = 0;
    for (size_t i = 0; i < sizeof f0; i += 3) {
        d01 += abs(f0[i] - f1[i]) + abs(f0[i + 1] - f1[i + 1]) > 24;
        d12 += abs(f1[i] - f2[i]) + abs(f1[i + 1] - f2[i + 1]) > 24;
    }
    /* The open mouth and the turned head change a visible area (the face
     * covers about a third of the 9216 pixels). */
    ASSERT_GT(d01, 20);
    ASSERT_GT(d12, 100);
    cl_close(&c);
    stop_server(&sv);
}

/* The good packets of a recording (the negative half of each coefficient
 * does not parse) renamed to one actor: its subject name and its own
 * device id. Returns how many, each wire_ll_write'n into out[k]. */
#define ACTOR_MAX 256
static int actor_packets(const char *file, const char *subject, const char *device, uint8_t out[][PKT_LEN + 64],
                         int *len, wire_ll_packet *pk)
{
    blush_client_recording *r = load_recording(file);
    int n = 0;
    for (int i = 0; i < (int)r->n && n < ACTOR_MAX; i++) {
        wire_ll_packet p;
        if (wire_ll_parse(r->packet[i], r->len[i], &p) < 0) continue;
        p.subject = wire_cstr(subject);
        p.device = wire_cstr(device);
        int k = wire_ll_write(&p, out[n], PKT_LEN + 64);
        ASSERT_GT(k, 0);
        len[n] = k;
        pk[n] = p;
        pk[n].subject = pk[n].device = (wire_str){ 0 }; /* point into the freed recording otherwise */
        n++;
    }
    blush_client_recording_free(r);
    return n;
}

/* Waits for a STATE whose curves are exactly want's (1e-6), failing after
 * five seconds with the last one seen. */
static void expect_curves(client *c, const wire_ll_packet *want, const char *who, int k)
{
    for (;;) {
        if (!next_state(c, 5000)) test_fail_at(__FILE__, __LINE__, "%s packet %d: no STATE with its curves", who, k);
        if (c->m.u.state.m != WIRE_NCURVES) continue;
        int same = 1;
        for (int i = 0; i < WIRE_NCURVES && same; i++) same = fabsf(c->m.u.state.c[i].value - want->curves[i]) <= 1e-6f;
        if (same) return;
    }
}

/* Two actors on one port: alice (the mouthSmileLeft recording) and bob
 * (jawOpen), interleaved packet by packet, each name mapped to its own
 * rig; every STATE of each rig equals its own actor's last packet and
 * never the other's. A third name, with no catch-all, is counted by name
 * in /metrics and changes neither rig. Then with a catch-all: the third
 * name drives it, the named ones still their own. */
static void test_two_actors(void)
{
    server sv;
    srvtest_subjects = make_livelink_subjects;
    srvtest_livelink_rig = "alice=ann/a";
    const char *extra[] = { "--livelink-rig", "bob=ann/b", NULL };
    start_server_args(&sv, extra, 1);
    client ca, cb;
    watch_rig(&ca, &sv, "a");
    watch_rig(&cb, &sv, "b");
    static uint8_t pa[ACTOR_MAX][PKT_LEN + 64], pb[ACTOR_MAX][PKT_LEN + 64];
    static wire_ll_packet ka[ACTOR_MAX], kb[ACTOR_MAX];
    int la[ACTOR_MAX], lb[ACTOR_MAX];
    int na = actor_packets("debug-mouthsmileleft.gesichter", "alice", "alice-phone", pa, la, ka);
    int nb = actor_packets("debug-jawopen.gesichter", "bob", "bob-phone", pb, lb, kb);
    ASSERT_GT(na, 10);
    ASSERT_GT(nb, 10);
    int n = na < nb ? na : nb;
    int u = udp_socket();
    float max_smile = 0, max_jaw = 0;
    for (int k = 0; k < n; k++) {
        udp_send(u, sv.uport, pa[k], (size_t)la[k]);
        udp_send(u, sv.uport, pb[k], (size_t)lb[k]);
        expect_curves(&ca, &ka[k], "alice", k);
        expect_curves(&cb, &kb[k], "bob", k);
        /* Each rig only ever has its own actor's curve. */
        ASSERT_NEAR(ca.m.u.state.c[17].value, 0, 0);
        ASSERT_NEAR(cb.m.u.state.c[23].value, 0, 0);
        if (ca.m.u.state.c[23].value > max_smile) max_smile = ca.m.u.state.c[23].value;
        if (cb.m.u.state.c[17].value > max_jaw) max_jaw = cb.m.u.state.c[17].value;
    }
    ASSERT_GT(max_smile, 0.9);
    ASSERT_GT(max_jaw, 0.9);
    /* An unmapped name: counted, logged once, applied nowhere. */
    wire_ll_packet carol = ka[n / 2];
    carol.subject = wire_cstr("carol");
    carol.device = wire_cstr("carol-phone");
    uint8_t buf[PKT_LEN + 64];
    int cl = wire_ll_write(&carol, buf, sizeof buf);
    for (int i = 0; i < 5; i++) udp_send(u, sv.uport, buf, (size_t)cl);
    long got = 0;
    for (int i = 0; i < 100 && got < 5; i++) {
        got = scrape(sv.mport, "blush_livelink_unknown_subject_total{subject=\"carol\"}");
        if (got < 5) usleep(20000);
    }
    ASSERT_EQ_INT(got, 5);
    ASSERT_EQ_INT(dropped(sv.mport, "subject"), 5);
    ASSERT_EQ_INT(scrape(sv.mport, "blush_livelink_applied_total"), 2 * n);
    ASSERT(!next_state(&ca, 200)); /* neither rig changed: no STATE */
    ASSERT(!next_state(&cb, 200));
    int logged = 0;
    char line[1024];
    FILE *f = fopen(sv.log, "r");
    ASSERT(f);
    while (fgets(line, sizeof line, f)) logged += strstr(line, "subject name \"carol\"") != NULL;
    fclose(f);
    ASSERT_EQ_INT(logged, 1);
    printf("two actors: %d packets each, interleaved; alice's STATE = alice's packets (mouthSmileLeft peak %.3f, "
           "jawOpen 0), bob's = bob's (jawOpen peak %.3f, mouthSmileLeft 0); carol: 5 counted, 0 applied\n",
           n, (double)max_smile, (double)max_jaw);
    close(ca.fd);
    close(cb.fd);
    stop_server(&sv);

    /* With a catch-all: carol drives it, alice still her own rig. */
    srvtest_livelink_rig = "ann/live";
    const char *extra2[] = { "--livelink-rig", "alice=ann/a", NULL };
    start_server_args(&sv, extra2, 1);
    client cl2, ca2;
    watch_rig(&cl2, &sv, "live");
    watch_rig(&ca2, &sv, "a");
    udp_send(u, sv.uport, buf, (size_t)cl);
    expect_curves(&cl2, &carol, "carol (catch-all)", 0);
    udp_send(u, sv.uport, pa[1], (size_t)la[1]);
    expect_curves(&ca2, &ka[1], "alice", 1);
    ASSERT(!strstr(scrape_all(sv.mport), "subject=\"carol\""));
    ASSERT_EQ_INT(dropped(sv.mport, "subject"), 0);
    close(u);
    close(cl2.fd);
    close(ca2.fd);
    stop_server(&sv);
    srvtest_livelink_rig = NULL;
}

/* --livelink-rig mistakes are refused at start-up, naming the value. */
static void test_rig_option_errors(void)
{
    struct { const char *a, *b, *want; } cases[] = {
        { "alice=ann/a", "alice=ann/b", "the name \"alice\" is given twice" },
        { "ann/a", "ann/b", "only one rig may be the catch-all" },
        { "=ann/a", NULL, "NAME= must be 1-255 bytes" },
        { "alice=ann", NULL, "SUBJECT/INSTANCE is required" },
        { "alice=nobody/a", NULL, "no subject \"nobody\"" },
    };
    srvtest_subjects = make_livelink_subjects;
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++)
        EXPECT_BLUSHD_REFUSED(cases[i].want, "--livelink 127.0.0.1:0 --livelink-rig '%s'%s%s", cases[i].a,
                              cases[i].b ? " --livelink-rig " : "", cases[i].b ? cases[i].b : "");
}

/* ------------------------------------------------------------------ */
/* Clamps and the curve map                                            */

/* One packet from "stage-phone" with these curves. */
static void send_curves(int u, int port, int frame, const float *curves)
{
    wire_ll_packet p;
    ll_packet(&p, STAGE_DEVICE, "stage-phone", frame);
    memcpy(p.curves, curves, sizeof p.curves);
    ll_send(u, port, &p);
}

/* The next STATE whose curve `ci` is v (to 1e-6), or fail. */
static void expect_curve(client *c, int ci, float v, const char *what)
{
    float last = NAN;
    for (;;) {
        if (!next_state(c, 5000))
            test_fail_at(__FILE__, __LINE__, "%s: no STATE with %s = %g (last %g)", what, wire_curve_names[ci],
                         (double)v, (double)last);
        if (c->m.u.state.m != WIRE_NCURVES) continue;
        last = c->m.u.state.c[ci].value;
        if (fabsf(last - v) <= 1e-6f) return;
    }
}

/* Out-of-range values are applied clamped to their range, NaN and
 * infinity keep the curve's last value; each is counted, none reaches the
 * rig raw (a real phone has sent -9.8e5). */
static void test_clamped_values(void)
{
    server sv;
    start_livelink_server(&sv, NULL);
    client c;
    watch_rig(&c, &sv, "live");
    int u = udp_socket();
    float cv[WIRE_NCURVES] = { 0 };
    cv[23] = -9.8e5f; /* mouthSmileLeft */
    cv[17] = 1.5f;    /* jawOpen */
    cv[0] = 0.3f;     /* eyeBlinkLeft */
    cv[52] = -7.0f;   /* headYaw: past -pi */
    send_curves(u, sv.uport, 1, cv);
    expect_curve(&c, 17, 1.0f, "jawOpen 1.5");
    ASSERT_NEAR(c.m.u.state.c[23].value, 0, 0);
    ASSERT_NEAR(c.m.u.state.c[0].value, 0.3, 1e-6);
    ASSERT_NEAR(c.m.u.state.c[52].value, -3.14159265, 1e-6);
    float cv2[WIRE_NCURVES] = { 0 };
    cv2[0] = NAN;
    cv2[52] = INFINITY;
    cv2[17] = 0.5f;
    send_curves(u, sv.uport, 2, cv2);
    expect_curve(&c, 17, 0.5f, "jawOpen 0.5");
    ASSERT_NEAR(c.m.u.state.c[0].value, 0.3, 1e-6);          /* NaN: held */
    ASSERT_NEAR(c.m.u.state.c[52].value, -3.14159265, 1e-6); /* inf: held */
    for (int i = 0; i < WIRE_NCURVES; i++) ASSERT(isfinite(c.m.u.state.c[i].value));
    ASSERT_EQ_INT(scrape(sv.mport, "blush_livelink_clamped_total{reason=\"range\"}"), 3);
    ASSERT_EQ_INT(scrape(sv.mport, "blush_livelink_clamped_total{reason=\"nonfinite\"}"), 2);
    ASSERT_EQ_INT(scrape(sv.mport, "blush_livelink_applied_total"), 2);
    ASSERT(log_contains(&sv, "curve values out of range"));
    close(u);
    cl_close(&c);
    stop_server(&sv);
}

static void write_text(const char *path, const char *text)
{
    FILE *f = fopen(path, "w");
    ASSERT(f);
    fputs(text, f);
    fclose(f);
}

/* --curve-map: gain, offset and clamp per curve before the emotion table;
 * reread on SIGHUP, a bad file then keeping the map in use; bad files at
 * start refused naming FILE:LINE. */
static void test_curve_map(void)
{
    char map[800];
    snprintf(map, sizeof map, "%s/curves.csv", test_tmpdir());
    write_text(map, "# stage A\ncurve,gain,offset,min,max\nmouthSmileLeft,2,0,0,0.8\nmouthSmileRight, 2, 0, 0, 0.8\n"
                    "jawOpen,0.5,0.1,0,1\n");
    const char *extra[] = { "--curve-map", map, NULL };
    server sv;
    start_livelink_server(&sv, extra);
    ASSERT(log_contains(&sv, "3 curves remapped"));
    client c;
    watch_rig(&c, &sv, "live");
    int u = udp_socket();
    float cv[WIRE_NCURVES] = { 0 };
    cv[23] = cv[24] = 0.3f;
    cv[17] = 0.4f;
    cv[0] = 0.25f;
    send_curves(u, sv.uport, 1, cv);
    expect_curve(&c, 17, 0.3f, "jawOpen 0.4 * 0.5 + 0.1");
    ASSERT_NEAR(c.m.u.state.c[23].value, 0.6, 1e-6);
    ASSERT_NEAR(c.m.u.state.c[24].value, 0.6, 1e-6);
    ASSERT_NEAR(c.m.u.state.c[0].value, 0.25, 1e-6); /* not in the map: as sent */
    /* The emotion table sees the mapped curves: a smile of 0.6 (AU12 of
     * AU6 + AU12) is happiness 0.3; the first curves apply at once. */
    ASSERT_NEAR(state_weight(&c, "happiness"), 0.3, 1e-5);
    cv[23] = cv[24] = 0.5f;
    send_curves(u, sv.uport, 3, cv);
    expect_curve(&c, 23, 0.8f, "mouthSmileLeft 0.5 * 2, clamped to 0.8");
    /* SIGHUP: a new map from the next packet. */
    write_text(map, "jawOpen,1,0,0,0.2\n");
    kill(sv.pid, SIGHUP);
    ASSERT(wait_log(&sv, "reloaded --curve-map", 5000));
    cv[17] = 0.4f;
    cv[23] = cv[24] = 0.3f;
    send_curves(u, sv.uport, 4, cv);
    expect_curve(&c, 17, 0.2f, "jawOpen clamped to 0.2 after SIGHUP");
    ASSERT_NEAR(c.m.u.state.c[23].value, 0.3, 1e-6);
    /* A bad map on SIGHUP: logged, the map in use kept. */
    write_text(map, "jawOpen,nan,0,0,1\n");
    kill(sv.pid, SIGHUP);
    ASSERT(wait_log(&sv, "--curve-map not reloaded", 5000));
    ASSERT(log_contains(&sv, "curves.csv:1: gain \"nan\" of jawOpen is not a finite number"));
    cv[17] = 0.5f;
    send_curves(u, sv.uport, 5, cv);
    expect_curve(&c, 17, 0.2f, "jawOpen still clamped to 0.2");
    close(u);
    cl_close(&c);
    stop_server(&sv);

    /* Refused at start, before listening, naming FILE:LINE. */
    struct { const char *text, *want; } bad[] = {
        { "mouthSmileLeft,1,0,0,1\nmouthSmile,1,0,0,1\n", "curves.csv:2: curve \"mouthSmile\" is not one of" },
        { "jawOpen,NaN,0,0,1\n", "curves.csv:1: gain \"NaN\" of jawOpen is not a finite number" },
        { "jawOpen,1,0,0.8,0.2\n", "curves.csv:1: jawOpen min 0.8 is above max 0.2" },
        { "jawOpen,1,0,0,2\n", "curves.csv:1: jawOpen min..max 0..2 is outside the curve's range 0..1" },
        { "jawOpen,1,0,0\n", "curves.csv:1: 4 fields, expected 5" },
        { "jawOpen,1,0,0,1\njawOpen,1,0,0,1\n", "curves.csv:2: curve jawOpen already mapped on line 1" },
    };
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        write_text(map, bad[i].text);
        EXPECT_BLUSHD_REFUSED(bad[i].want, "--livelink 127.0.0.1:0 --livelink-rig ann/live --curve-map %s", map);
    }
}

/* ------------------------------------------------------------------ */
/* Neutral calibration                                                 */

/* CALIBRATE on handle h: the reply's type (OK or ERROR), its message in c. */
static int calibrate(client *c, uint32_t h, int action, float seconds)
{
    wire_msg m = { .type = WIRE_CALIBRATE };
    m.u.calibrate.handle = h;
    m.u.calibrate.action = (uint8_t)action;
    m.u.calibrate.seconds = seconds;
    uint32_t id = cl_send(c, &m);
    ASSERT_EQ_INT(cl_reply(c, 5000), 1);
    ASSERT_EQ_INT(c->m.id, id);
    return c->m.type;
}

static void expect_refusal(client *c, uint32_t h, int action, float seconds, int code, const char *want)
{
    ASSERT_EQ_INT(calibrate(c, h, action, seconds), WIRE_ERROR);
    char msg[400];
    snprintf(msg, sizeof msg, "%.*s", (int)c->m.u.error.message.len, c->m.u.error.message.ptr);
    if (c->m.u.error.code != code || !strstr(msg, want))
        test_fail_at(__FILE__, __LINE__, "CALIBRATE %d %g: %s \"%s\", wanted %s \"%s\"", action, (double)seconds,
                     wire_code_name(c->m.u.error.code), msg, wire_code_name(code), want);
}

/* What a STATE said, kept past the next read. */
typedef struct seen_state {
    float happiness;
    float curves[WIRE_NCURVES];
} seen_state;

/* One packet with the next frame number of the test's clock (the
 * receiver drops frame times that go back). */
static int calib_frame;
static void send_next(int u, int port, wire_ll_packet *p)
{
    p->frame = ++calib_frame;
    ll_send(u, port, p);
}

/* Sends one packet three times, 250 ms apart (so the emotion smoothing
 * has settled on it: each step leaves e^-5 of the way), then keeps the
 * rig's latest STATE in *out. */
static void settle(int u, int port, wire_ll_packet *p, client *c, seen_state *out)
{
    for (int i = 0; i < 3; i++) {
        if (i) usleep(250000);
        send_next(u, port, p);
    }
    int got = 0;
    while (next_state(c, 300)) {
        got = 1;
        out->happiness = state_weight(c, "happiness");
        for (int i = 0; i < WIRE_NCURVES; i++) out->curves[i] = c->m.u.state.m == WIRE_NCURVES ? c->m.u.state.c[i].value : 0;
    }
    ASSERT(got);
}

/* The mouthSmileLeft recording with a constant +0.3 on the smile (a face
 * that rests half-smiling) drives alice; the same recording without it
 * drives bob. Before calibration alice's rest shows happiness; after
 * `blush-client livelink calibrate` her rest gives 0 and her peak the same
 * happiness as bob's; a SIGHUP reload keeps it; CLEAR removes it. Asked for
 * with no curves, on a rig Live Link does not drive, or with a bad window,
 * it is refused with a message and nothing changes. */
static void test_calibration(void)
{
    server sv;
    srvtest_subjects = make_livelink_subjects;
    srvtest_livelink_rig = "alice=ann/a";
    const char *extra[] = { "--livelink-rig", "bob=ann/b", NULL };
    start_server_args(&sv, extra, 1);
    client ca, cb, cc;
    watch_rig(&ca, &sv, "a");
    watch_rig(&cb, &sv, "b");
    hello(&cc, sv.port);
    uint32_t ha = do_open(&cc, "ann", "a"), hother = do_open(&cc, "ann", "other");
    /* Refusals first: no curves yet, not a Live Link rig, bad values. */
    expect_refusal(&cc, ha, 1, 2.0f, WIRE_CODE_INVALID_VALUE, "ann/a received no Live Link curves in the last 2 s");
    expect_refusal(&cc, hother, 1, 2.0f, WIRE_CODE_NOT_FOUND, "ann/other is not driven by Live Link");
    expect_refusal(&cc, ha, 1, 0.0f, WIRE_CODE_INVALID_VALUE, "seconds 0");
    expect_refusal(&cc, ha, 1, NAN, WIRE_CODE_INVALID_VALUE, "seconds nan");
    expect_refusal(&cc, ha, 1, 5.0f, WIRE_CODE_INVALID_VALUE, "at most 4");
    expect_refusal(&cc, ha, 7, 1.0f, WIRE_CODE_INVALID_VALUE, "action 7");
    ASSERT(!next_state(&ca, 200)); /* none changed the rig */

    static uint8_t pa[ACTOR_MAX][PKT_LEN + 64];
    static wire_ll_packet ka[ACTOR_MAX], kb[ACTOR_MAX];
    int la[ACTOR_MAX];
    int na = actor_packets("debug-mouthsmileleft.gesichter", "alice", "alice-phone", pa, la, ka);
    int nb = actor_packets("debug-mouthsmileleft.gesichter", "bob", "bob-phone", pa, la, kb);
    ASSERT_EQ_INT(na, nb);
    int peak = 0;
    for (int k = 0; k < na; k++)
        if (ka[k].curves[23] > ka[peak].curves[23]) peak = k;
    for (int k = 0; k < na; k++) {
        /* alice: +0.3 on the smile, as her tracker reads her resting face */
        ka[k].curves[23] = fminf(1.0f, ka[k].curves[23] + 0.3f);
    }
    for (int k = 0; k < na; k++) {
        ka[k].subject = wire_cstr("alice");
        ka[k].device = wire_cstr("alice-phone");
        kb[k].subject = wire_cstr("bob");
        kb[k].device = wire_cstr("bob-phone");
    }
    /* Her resting face: the recording's first frame with the smile at
     * exactly 0, plus her offset. */
    wire_ll_packet rest = ka[0];
    rest.curves[23] = 0.3f;
    int u = udp_socket();
    seen_state sa, sb;
    settle(u, sv.uport, &rest, &ca, &sa);
    float h_before = sa.happiness;
    ASSERT_NEAR(h_before, 0.3 * 0.5 / 2, 1e-5); /* AU12 left at 0.3 of AU6 + AU12 */

    /* The operator's command, while her resting face keeps arriving. */
    char bin[600], cmd[1200], out[2048] = "";
    test_bin_path("blush-client", bin, sizeof bin);
    snprintf(cmd, sizeof cmd, "%s --connect 127.0.0.1:%d livelink calibrate ann/a --seconds 0.5 2>&1", bin, sv.port);
    FILE *p = popen(cmd, "r");
    ASSERT(p);
    for (int i = 0; i < 40; i++) { send_next(u, sv.uport, &rest); usleep(20000); }
    size_t got = fread(out, 1, sizeof out - 1, p);
    out[got] = 0;
    int rc = pclose(p);
    if (rc != 0 || !strstr(out, "calibrated ann/a"))
        test_fail_at(__FILE__, __LINE__, "livelink calibrate: status %d: %s", rc, out);
    ASSERT(wait_log(&sv, "ann/a calibrated from", 5000));
    ASSERT(log_contains(&sv, "mouthSmileLeft 0.300"));
    settle(u, sv.uport, &rest, &ca, &sa);
    ASSERT_NEAR(sa.curves[23], 0, 0);
    ASSERT_NEAR(sa.happiness, 0, 0);

    /* The whole recording, then its peak: the same happiness as bob's. */
    for (int k = 0; k < na; k++) {
        send_next(u, sv.uport, &ka[k]);
        send_next(u, sv.uport, &kb[k]);
        usleep(5000);
    }
    settle(u, sv.uport, &ka[peak], &ca, &sa);
    settle(u, sv.uport, &kb[peak], &cb, &sb);
    float ha_peak = sa.happiness, hb_peak = sb.happiness;
    ASSERT_GT(hb_peak, 0.2);
    ASSERT_NEAR(ha_peak, hb_peak, 1e-5);
    ASSERT_NEAR(sa.curves[23], sb.curves[23], 1e-6);
    printf("calibration: alice (smile +0.3) happiness at rest %.4f before, %.4f after; peak %.4f (bob, no offset: "
           "%.4f)\n", (double)h_before, 0.0, (double)ha_peak, (double)hb_peak);

    /* A reload keeps it. */
    kill(sv.pid, SIGHUP);
    ASSERT(wait_log(&sv, "reloaded", 5000));
    settle(u, sv.uport, &rest, &ca, &sa);
    ASSERT_NEAR(sa.curves[23], 0, 0);
    ASSERT_NEAR(sa.happiness, 0, 0);
    /* CLEAR: the rest pose shows again at once. */
    ASSERT_EQ_INT(calibrate(&cc, ha, 0, 0.0f), WIRE_OK);
    expect_curve(&ca, 23, 0.3f, "cleared");
    close(u);
    cl_close(&ca);
    cl_close(&cb);
    cl_close(&cc);
    stop_server(&sv);
    srvtest_livelink_rig = NULL;
}

/* --curve-filter on the phone's clock: a step of jawOpen from 0 to 1 one
 * frame (1/60 s) later reads 1 - e^(-16.7/50) with ema:50, whenever the
 * datagrams arrive; a rig's own @FILTER overrides it (none: the step as
 * sent); a bad filter is refused at start. */
static void test_curve_filter(void)
{
    server sv;
    srvtest_subjects = make_livelink_subjects;
    srvtest_livelink_rig = "ann/live";
    const char *extra[] = { "--curve-filter", "ema:50", "--livelink-rig", "raw=ann/raw@none", NULL };
    start_server_args(&sv, extra, 1);
    ASSERT(log_contains(&sv, "curve filter ema:50"));
    ASSERT(log_contains(&sv, "drives ann/raw (curve filter none)"));
    client c, r;
    watch_rig(&c, &sv, "live");
    watch_rig(&r, &sv, "raw");
    int u = udp_socket();
    float cv[WIRE_NCURVES] = { 0 };
    send_curves(u, sv.uport, 100, cv);
    expect_curve(&c, 17, 0.0f, "jawOpen 0");
    usleep(100000); /* arrival times do not matter: the packet clock does */
    cv[17] = 1.0f;
    send_curves(u, sv.uport, 101, cv);
    expect_curve(&c, 17, (float)(1.0 - exp(-1.0 / 60 / 0.05)), "jawOpen after one frame of ema:50");
    /* The same step for the rig mapped with @none. */
    wire_ll_packet p;
    ll_packet(&p, "raw-phone", "raw", 100);
    ll_send(u, sv.uport, &p);
    p.frame = 101;
    p.curves[17] = 1.0f;
    ll_send(u, sv.uport, &p);
    expect_curve(&r, 17, 1.0f, "jawOpen unfiltered");
    close(u);
    cl_close(&c);
    cl_close(&r);
    stop_server(&sv);
    srvtest_livelink_rig = NULL;
    EXPECT_BLUSHD_REFUSED("--curve-filter oneeuro:1: oneeuro:MINCUT,BETA takes",
                          "--livelink 127.0.0.1:0 --livelink-rig ann/live --curve-filter oneeuro:1");
    EXPECT_BLUSHD_REFUSED("--livelink-rig a=ann/live@ema:x: --curve-filter ema:x",
                          "--livelink 127.0.0.1:0 --livelink-rig 'a=ann/live@ema:x'");
}

/* STATE 1.2: the timecode of a Live Link state is its packet's frame time;
 * over a recording every STATE's timecode gives back, frame-exact, the
 * frame of the packet whose curves it shows. Curves from SET_CURVES carry
 * none. */
static void test_timecode(void)
{
    server sv;
    start_livelink_server(&sv, NULL);
    client c;
    uint32_t h = watch_rig(&c, &sv, "live");
    ASSERT(!c.m.u.state.has_timecode); /* no curves yet */
    static uint8_t pk[ACTOR_MAX][PKT_LEN + 64];
    static wire_ll_packet kp[ACTOR_MAX];
    int lk[ACTOR_MAX];
    int n = actor_packets("debug-jawopen.gesichter", "stage", "stage-phone", pk, lk, kp);
    ASSERT_GT(n, 10);
    int u = udp_socket();
    for (int k = 0; k < n; k++) {
        udp_send(u, sv.uport, pk[k], (size_t)lk[k]);
        expect_curves(&c, &kp[k], "timecode", k);
        ASSERT(c.m.u.state.has_timecode);
        double t = ((double)kp[k].frame + kp[k].subframe) * kp[k].rate_den / kp[k].rate_num;
        ASSERT_EQ_INT((long long)c.m.u.state.timecode_ns, (long long)llround(t * 1e9));
        long frame = lround((double)c.m.u.state.timecode_ns * 1e-9 * kp[k].rate_num / kp[k].rate_den - kp[k].subframe);
        ASSERT_EQ_INT(frame, kp[k].frame);
    }
    printf("timecode: %d STATEs, each frame-exact (frames %d..%d at %d/%d fps)\n", n, kp[0].frame, kp[n - 1].frame,
           kp[0].rate_num, kp[0].rate_den);
    const char *names[1] = { "jawOpen" };
    float v[1] = { 0.25f };
    set_curves(&c, h, 99, 1, names, v);
    for (;;) {
        ASSERT(next_state(&c, 5000));
        if (c.m.u.state.m == WIRE_NCURVES && c.m.u.state.c[17].value == 0.25f) break;
    }
    ASSERT(!c.m.u.state.has_timecode);
    close(u);
    cl_close(&c);
    stop_server(&sv);
}

static const test_case cases[] = {
    TEST(test_every_one_curve_recording),
    TEST(test_malformed_datagrams),
    TEST(test_packets_to_state),
    TEST(test_set_curves_errors),
    TEST(test_allow_list),
    TEST(test_rendered_frame_follows_jaw),
    TEST(test_two_actors),
    TEST(test_rig_option_errors),
    TEST(test_clamped_values),
    TEST(test_curve_map),
    TEST(test_calibration),
    TEST(test_curve_filter),
    TEST(test_timecode),
    { 0 },
};

int main(int argc, char **argv) { return test_main(cases, argc, argv); }
