/* libblush_client against a scripted fake server: a thread with blocking
 * sockets that speaks the wire codec. Checks the handshake, request/reply
 * matching, the mapping of server ids to the client's stable ids, the
 * clock offset from PING/PONG, reconnect with restore (re-OPEN, re-SET,
 * re-SUBSCRIBE), no retry after AUTH, and the backoff schedule. */
#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <pthread.h>
#include <sys/socket.h>
#include <unistd.h>
#include <uv.h>

#include "blush_client.h"
#include "test.h"
#include "wire.h"

/* ------------------------------------------------------------------ */
/* Fake server                                                          */

typedef struct fake {
    int lfd, port;
    pthread_t th;
    void (*script)(struct fake *);
    uint8_t *buf; /* payload of the last message read */
    size_t cap;
    int64_t clock_skew; /* added to client_time in PONG */
    int connections;
} fake;

static int fake_accept(fake *f, int timeout_ms)
{
    struct pollfd p = { .fd = f->lfd, .events = POLLIN };
    if (poll(&p, 1, timeout_ms) <= 0) return -1;
    int fd = accept(f->lfd, NULL, NULL);
    if (fd >= 0) f->connections++;
    return fd;
}

static int read_full(int fd, uint8_t *p, size_t n)
{
    while (n) {
        struct pollfd pf = { .fd = fd, .events = POLLIN };
        if (poll(&pf, 1, 5000) <= 0) return -1;
        ssize_t k = read(fd, p, n);
        if (k <= 0) return -1;
        p += k;
        n -= (size_t)k;
    }
    return 0;
}

static void fake_send(int fd, const wire_msg *m)
{
    uint8_t *b = NULL;
    size_t n = 0;
    if (wire_encode_alloc(m, &b, &n) < 0) test_fail_at(__FILE__, __LINE__, "encode %s", wire_type_name(m->type));
    size_t o = 0;
    while (o < n) {
        ssize_t k = write(fd, b + o, n - o);
        if (k <= 0) break;
        o += (size_t)k;
    }
    free(b);
}

/* Reads the next message other than PING (PINGs are answered on the way).
 * Returns 0, or -1 on EOF/timeout. */
static int fake_read(fake *f, int fd, wire_msg *m)
{
    for (;;) {
        uint8_t hb[WIRE_HEADER_SIZE];
        if (read_full(fd, hb, sizeof hb) < 0) return -1;
        wire_header h;
        wire_header_read(hb, sizeof hb, &h);
        if (h.length > (1u << 24)) test_fail_at(__FILE__, __LINE__, "client sent %u bytes", (unsigned)h.length);
        size_t total = WIRE_HEADER_SIZE + h.length;
        if (total > f->cap) {
            f->buf = realloc(f->buf, total);
            f->cap = total;
        }
        memcpy(f->buf, hb, sizeof hb);
        if (read_full(fd, f->buf + WIRE_HEADER_SIZE, h.length) < 0) return -1;
        size_t used;
        int rc = wire_parse(f->buf, total, 1u << 24, m, &used);
        if (rc != 1) test_fail_at(__FILE__, __LINE__, "client sent a bad message: %d", rc);
        if (m->type == WIRE_PING) {
            wire_msg p = { .type = WIRE_PONG, .id = m->id };
            p.u.pong.client_time = m->u.ping.client_time;
            p.u.pong.server_time = (uint64_t)((int64_t)m->u.ping.client_time + f->clock_skew);
            fake_send(fd, &p);
            continue;
        }
        return 0;
    }
}

static void expect_type(fake *f, int fd, wire_msg *m, int type)
{
    if (fake_read(f, fd, m) < 0) test_fail_at(__FILE__, __LINE__, "no %s from the client", wire_type_name(type));
    if (m->type != type)
        test_fail_at(__FILE__, __LINE__, "expected %s, got %s", wire_type_name(type), wire_type_name(m->type));
}

static void fake_handshake(fake *f, int fd)
{
    wire_msg m;
    expect_type(f, fd, &m, WIRE_HELLO);
    ASSERT(memcmp(m.u.hello.magic, "BLSH", 4) == 0);
    ASSERT_EQ_INT(m.u.hello.major, 1);
    ASSERT(wire_str_eq(m.u.hello.token, "tok"));
    ASSERT(wire_str_eq(m.u.hello.client_name, "unit"));
    wire_msg w = { .type = WIRE_WELCOME, .id = m.id };
    w.u.welcome.major = 1;
    w.u.welcome.server_name = wire_cstr("fake");
    w.u.welcome.role = 2;
    w.u.welcome.max_payload = 1 << 20;
    w.u.welcome.max_width = 4096;
    w.u.welcome.max_height = 4096;
    w.u.welcome.max_fps = 60;
    fake_send(fd, &w);
}

static void send_opened(int fd, uint32_t id, uint32_t handle)
{
    wire_msg o = { .type = WIRE_OPENED, .id = id };
    o.u.opened.handle = handle;
    o.u.opened.subject = wire_cstr("demo");
    o.u.opened.width = 64;
    o.u.opened.height = 32;
    o.u.opened.nb = 2;
    o.u.opened.bases[0] = wire_cstr("anger");
    o.u.opened.bases[1] = wire_cstr("fear");
    fake_send(fd, &o);
}

static void send_subscribed(int fd, uint32_t id, uint32_t stream, const wire_subscribe *s)
{
    wire_msg o = { .type = WIRE_SUBSCRIBED, .id = id };
    o.u.subscribed.stream = stream;
    o.u.subscribed.content = s->content;
    o.u.subscribed.encoding = s->encoding;
    o.u.subscribed.width = s->width ? s->width : 64;
    o.u.subscribed.height = s->height ? s->height : 32;
    o.u.subscribed.max_fps = 30;
    fake_send(fd, &o);
}

static void send_frame(int fd, uint32_t stream, uint32_t seq, size_t bytes, uint8_t fill)
{
    uint8_t *img = malloc(bytes ? bytes : 1);
    memset(img, fill, bytes);
    wire_msg fr = { .type = WIRE_FRAME, .id = stream };
    fr.u.frame.stream = stream;
    fr.u.frame.state_seq = seq;
    fr.u.frame.t_state = 1000;
    fr.u.frame.t_ready = 3000;
    fr.u.frame.content = 1;
    fr.u.frame.encoding = 1;
    fr.u.frame.width = 64;
    fr.u.frame.height = 32;
    fr.u.frame.data = img;
    fr.u.frame.data_len = bytes;
    fake_send(fd, &fr);
    free(img);
}

static void *fake_main(void *arg)
{
    fake *f = arg;
    f->script(f);
    return NULL;
}

static void fake_start(fake *f, void (*script)(fake *))
{
    memset(f, 0, sizeof *f);
    f->lfd = socket(AF_INET, SOCK_STREAM, 0);
    ASSERT(f->lfd >= 0);
    struct sockaddr_in a = { .sin_family = AF_INET, .sin_addr.s_addr = htonl(INADDR_LOOPBACK) };
    ASSERT_OK(bind(f->lfd, (struct sockaddr *)&a, sizeof a));
    ASSERT_OK(listen(f->lfd, 8));
    socklen_t al = sizeof a;
    getsockname(f->lfd, (struct sockaddr *)&a, &al);
    f->port = ntohs(a.sin_port);
    f->script = script;
    pthread_create(&f->th, NULL, fake_main, f);
}

static void fake_join(fake *f)
{
    pthread_join(f->th, NULL);
    close(f->lfd);
    free(f->buf);
}

/* ------------------------------------------------------------------ */
/* Client side                                                          */

typedef struct ctx {
    int ready, disconnected, stopped, restore_failed;
    int frames;
    blush_client_frame last;
    uint8_t first_byte, last_byte;
    int nsubjects;
    char subject0[160];
    int open_status, opened, open_remote;
    blush_client_rig_info info;
    uint32_t open_rig;
    int sub_status, subscribed;
    blush_client_sub_params in_force;
    int ack_status, acked;
    uint64_t rtt;
    int64_t offset;
    int ponged;
    int want_frames;
    double ev_times[64];
    int nev;
    char last_err[BLUSH_CLIENT_ERRMSG_MAX];
    uv_loop_t *loop;
} ctx;

static void on_event(blush_client *c, blush_client_event ev, const blush_client_error *e, void *user)
{
    (void)c;
    ctx *x = user;
    if (ev == BLUSH_CLIENT_EV_READY) x->ready++;
    if (ev == BLUSH_CLIENT_EV_DISCONNECTED) {
        x->disconnected++;
        if (x->nev < 64) x->ev_times[x->nev++] = blush_client_now() / 1e9;
    }
    if (ev == BLUSH_CLIENT_EV_STOPPED) x->stopped++;
    if (ev == BLUSH_CLIENT_EV_RESTORE_FAILED) x->restore_failed++;
    if (e) snprintf(x->last_err, sizeof x->last_err, "%s", e->msg);
}

static void on_frame(blush_client *c, const blush_client_frame *f, void *user)
{
    (void)c;
    ctx *x = user;
    x->frames++;
    x->last = *f;
    x->first_byte = f->size ? f->data[0] : 0;
    x->last_byte = f->size ? f->data[f->size - 1] : 0;
    x->last.data = NULL;
}

static void on_list(blush_client *c, int status, const blush_client_error *e, const blush_client_subject *s, int n,
                    void *user)
{
    (void)c;
    (void)e;
    ctx *x = user;
    ASSERT_EQ_INT(status, 0);
    x->nsubjects = n;
    if (n) snprintf(x->subject0, sizeof x->subject0, "%s/%dx%d/%d", s[0].name, s[0].width, s[0].height, s[0].nbases);
}

static void on_open(blush_client *c, int status, const blush_client_error *e, uint32_t rig,
                    const blush_client_rig_info *info, void *user)
{
    (void)c;
    ctx *x = user;
    x->opened++;
    x->open_status = status;
    x->open_rig = rig;
    if (info) x->info = *info;
    if (e) {
        x->open_remote = e->remote;
        snprintf(x->last_err, sizeof x->last_err, "%s", e->msg);
    }
}

static void on_sub(blush_client *c, int status, const blush_client_error *e, uint32_t stream,
                   const blush_client_sub_params *p, void *user)
{
    (void)c;
    (void)e;
    (void)stream;
    ctx *x = user;
    x->subscribed++;
    x->sub_status = status;
    if (p) x->in_force = *p;
}

static void on_ack(blush_client *c, int status, const blush_client_error *e, void *user)
{
    (void)c;
    (void)e;
    ctx *x = user;
    x->acked++;
    x->ack_status = status;
}

static void on_pong(blush_client *c, int status, const blush_client_error *e, uint64_t rtt, int64_t off, void *user)
{
    (void)c;
    (void)e;
    ctx *x = user;
    ASSERT_EQ_INT(status, 0);
    x->ponged++;
    x->rtt = rtt;
    x->offset = off;
}

/* Runs the loop until cond(x) holds or timeout_ms passes. */
static int run_until(uv_loop_t *loop, int (*cond)(ctx *), ctx *x, int timeout_ms)
{
    uint64_t end = blush_client_now() + (uint64_t)timeout_ms * 1000000ull;
    while (!cond(x)) {
        if (blush_client_now() > end) return -1;
        uv_run(loop, UV_RUN_NOWAIT);
        usleep(500);
    }
    return 0;
}

static blush_client *make_client(uv_loop_t *loop, fake *f, ctx *x, int sync_ms)
{
    blush_client_config cfg = { 0 };
    cfg.host = "127.0.0.1";
    cfg.port = f->port;
    cfg.token = "tok";
    cfg.name = "unit";
    cfg.backoff_ms = 20;
    cfg.backoff_cap_ms = 200;
    cfg.sync_ms = sync_ms;
    cfg.on_event = on_event;
    cfg.on_frame = on_frame;
    cfg.user = x;
    blush_client *c = NULL;
    blush_client_error err;
    if (blush_client_create(loop, &cfg, &c, &err) < 0) test_fail_at(__FILE__, __LINE__, "create: %s", err.msg);
    return c;
}

static void finish(uv_loop_t *loop, blush_client *c)
{
    blush_client_destroy(c);
    uv_run(loop, UV_RUN_DEFAULT); /* runs the close callbacks; returns when nothing is left */
    ASSERT_EQ_INT(uv_loop_close(loop), 0);
}

/* ------------------------------------------------------------------ */
/* Cases                                                                */

static void script_requests(fake *f)
{
    f->clock_skew = 1000000000; /* server clock 1 s ahead */
    int fd = fake_accept(f, 5000);
    ASSERT(fd >= 0);
    fake_handshake(f, fd);
    wire_msg m;
    expect_type(f, fd, &m, WIRE_LIST);
    wire_subject_info si = { .name = wire_cstr("demo"), .width = 64, .height = 32, .nb = 1 };
    si.bases[0] = wire_cstr("anger");
    wire_msg s = { .type = WIRE_SUBJECTS, .id = m.id };
    s.u.subjects.n = 1;
    s.u.subjects.items = &si;
    fake_send(fd, &s);
    expect_type(f, fd, &m, WIRE_OPEN);
    ASSERT(wire_str_eq(m.u.open.subject, "demo"));
    ASSERT(wire_str_eq(m.u.open.instance, "shared1"));
    send_opened(fd, m.id, 7);
    /* set_state was called before OPENED: the state follows OPENED, ACKed. */
    expect_type(f, fd, &m, WIRE_SET_STATE);
    ASSERT_EQ_INT(m.u.set_state.handle, 7);
    ASSERT_EQ_INT(m.u.set_state.seq, 1);
    ASSERT(m.flags & WIRE_FLAG_ACK);
    ASSERT_EQ_INT(m.u.set_state.n, 1);
    ASSERT(wire_str_eq(m.u.set_state.w[0].basis, "anger"));
    ASSERT_NEAR(m.u.set_state.w[0].weight, 0.5, 0);
    ASSERT_NEAR(m.u.set_state.global_scale, 1.27f, 0);
    wire_msg ok = { .type = WIRE_OK, .id = m.id };
    fake_send(fd, &ok);
    expect_type(f, fd, &m, WIRE_SUBSCRIBE);
    ASSERT_EQ_INT(m.u.subscribe.handle, 7);
    ASSERT_EQ_INT(m.u.subscribe.content, 1);
    ASSERT_EQ_INT(m.u.subscribe.encoding, 2);
    ASSERT_EQ_INT(m.u.subscribe.width, 16);
    wire_subscribe sub = m.u.subscribe;
    send_subscribed(fd, m.id, 9, &sub);
    /* An unknown message type (a compatible extension) is skipped. */
    wire_msg unk = { .type = WIRE_OK, .id = 0 };
    uint8_t hb[WIRE_HEADER_SIZE + 3] = { 0 };
    size_t n;
    wire_encode(&unk, hb, sizeof hb, &n);
    hb[0] = 3;    /* length 3 */
    hb[4] = 0x99; /* type 0x99 */
    ASSERT_EQ_INT(write(fd, hb, sizeof hb), (long)sizeof hb);
    /* A large frame (2 MiB) arrives intact through the growing buffer. */
    send_frame(fd, 9, 1, 2u << 20, 0xAB);
    /* Wait for BYE from destroy. */
    expect_type(f, fd, &m, WIRE_BYE);
    close(fd);
}

static int cond_requests(ctx *x) { return x->frames >= 1 && x->ponged >= 1 && x->acked && x->nsubjects; }

static void test_requests_and_ids(void)
{
    fake f;
    fake_start(&f, script_requests);
    uv_loop_t loop;
    uv_loop_init(&loop);
    ctx x = { 0 };
    blush_client *c = make_client(&loop, &f, &x, -1);
    ASSERT_OK(blush_client_list(c, on_list, &x));
    uint32_t rig = 0, stream = 0;
    ASSERT_GT(blush_client_open(c, "demo", "shared1", on_open, &x, &rig), 0);
    ASSERT_EQ_INT(rig, 1);
    blush_client_state st;
    blush_client_state_init(&st);
    st.global_scale = 1.27f;
    ASSERT_OK(blush_client_state_parse(&st, "anger=0.5", NULL));
    ASSERT_EQ_INT(blush_client_set_state(c, rig, &st, on_ack, &x), 1);
    blush_client_sub_params sp = { .content = 1, .encoding = 2, .width = 16, .height = 8 };
    ASSERT_GT(blush_client_subscribe(c, rig, &sp, on_sub, &x, &stream), 0);
    ASSERT_EQ_INT(stream, 1);
    ASSERT_OK(blush_client_ping(c, on_pong, &x));
    if (run_until(&loop, cond_requests, &x, 5000) < 0)
        test_fail_at(__FILE__, __LINE__, "timeout: frames %d pong %d ack %d subjects %d (%s)", x.frames, x.ponged,
                     x.acked, x.nsubjects, x.last_err);
    ASSERT_STR_EQ(x.subject0, "demo/64x32/1");
    ASSERT_EQ_INT(x.open_status, 0);
    ASSERT_EQ_INT(x.open_rig, 1);
    ASSERT_STR_EQ(x.info.name, "demo");
    ASSERT_EQ_INT(x.info.nbases, 2);
    ASSERT_STR_EQ(x.info.bases[1], "fear");
    ASSERT_EQ_INT(x.ack_status, 0);
    ASSERT_EQ_INT(x.sub_status, 0);
    ASSERT_EQ_INT(x.in_force.max_fps, 30);
    /* The server's ids (7, 9) never reach the application. */
    ASSERT_EQ_INT(x.last.stream, 1);
    ASSERT_EQ_INT(x.last.rig, 1);
    ASSERT_EQ_INT(x.last.state_seq, 1);
    ASSERT_EQ_INT(x.last.t_ready - x.last.t_state, 2000);
    ASSERT_EQ_INT(x.last.size, 2u << 20);
    ASSERT_EQ_INT(x.first_byte, 0xAB);
    ASSERT_EQ_INT(x.last_byte, 0xAB);
    /* Offset is the server's skew, within half a round trip. */
    ASSERT_NEAR((double)x.offset, 1e9, (double)x.rtt / 2 + 1);
    int64_t off;
    uint64_t rtt;
    ASSERT_OK(blush_client_clock(c, &off, &rtt));
    ASSERT_NEAR((double)off, 1e9, (double)rtt / 2 + 1);
    ASSERT_EQ_INT(x.ready, 1);
    ASSERT_EQ_INT(blush_client_get_stats(c)->reconnects, 0);
    finish(&loop, c);
    fake_join(&f);
}

static void script_reconnect(fake *f)
{
    int fd = fake_accept(f, 5000);
    ASSERT(fd >= 0);
    fake_handshake(f, fd);
    wire_msg m;
    expect_type(f, fd, &m, WIRE_OPEN);
    send_opened(fd, m.id, 3);
    expect_type(f, fd, &m, WIRE_SUBSCRIBE);
    wire_subscribe sub = m.u.subscribe;
    send_subscribed(fd, m.id, 5, &sub);
    send_frame(fd, 5, 0, 16, 1);
    expect_type(f, fd, &m, WIRE_SET_STATE);
    ASSERT_EQ_INT(m.u.set_state.handle, 3);
    ASSERT_EQ_INT(m.u.set_state.seq, 1);
    send_frame(fd, 5, 1, 16, 2);
    expect_type(f, fd, &m, WIRE_SET_STATE);
    ASSERT_EQ_INT(m.u.set_state.seq, 2);
    /* The server dies. */
    close(fd);

    fd = fake_accept(f, 5000);
    ASSERT(fd >= 0);
    fake_handshake(f, fd);
    expect_type(f, fd, &m, WIRE_OPEN);
    ASSERT(wire_str_eq(m.u.open.subject, "demo"));
    ASSERT(wire_str_eq(m.u.open.instance, "inst"));
    send_opened(fd, m.id, 11);
    /* The last state comes back first, with its seq and weights. */
    expect_type(f, fd, &m, WIRE_SET_STATE);
    ASSERT_EQ_INT(m.u.set_state.handle, 11);
    ASSERT_EQ_INT(m.u.set_state.seq, 2);
    ASSERT(wire_str_eq(m.u.set_state.w[0].basis, "fear"));
    ASSERT_NEAR(m.u.set_state.w[0].weight, 0.75, 0);
    expect_type(f, fd, &m, WIRE_SUBSCRIBE);
    ASSERT_EQ_INT(m.u.subscribe.handle, 11);
    ASSERT_EQ_INT(m.u.subscribe.encoding, sub.encoding);
    ASSERT_EQ_INT(m.u.subscribe.max_fps, sub.max_fps);
    send_subscribed(fd, m.id, 2, &m.u.subscribe);
    send_frame(fd, 2, 2, 16, 3);
    expect_type(f, fd, &m, WIRE_BYE);
    close(fd);
}

static int cond_first(ctx *x) { return x->frames >= 1; }
static int cond_restored(ctx *x) { return x->frames >= 3; }

static void test_reconnect_restores(void)
{
    fake f;
    fake_start(&f, script_reconnect);
    uv_loop_t loop;
    uv_loop_init(&loop);
    ctx x = { 0 };
    blush_client *c = make_client(&loop, &f, &x, -1);
    uint32_t rig = 0, stream = 0;
    blush_client_open(c, "demo", "inst", on_open, &x, &rig);
    blush_client_sub_params sp = { .content = 1, .encoding = 1, .max_fps = 25 };
    blush_client_subscribe(c, rig, &sp, on_sub, &x, &stream);
    ASSERT_OK(run_until(&loop, cond_first, &x, 2000));
    /* Frame 0 arrived; now two states. */
    blush_client_state st;
    blush_client_state_init(&st);
    blush_client_state_set(&st, "anger", 0.25f, NULL);
    ASSERT_EQ_INT(blush_client_set_state(c, rig, &st, NULL, NULL), 1);
    blush_client_state_init(&st);
    blush_client_state_set(&st, "fear", 0.75f, NULL);
    ASSERT_EQ_INT(blush_client_set_state(c, rig, &st, NULL, NULL), 2);
    if (run_until(&loop, cond_restored, &x, 5000) < 0)
        test_fail_at(__FILE__, __LINE__, "timeout: frames %d ready %d (%s)", x.frames, x.ready, x.last_err);
    ASSERT_EQ_INT(x.ready, 2);
    ASSERT_EQ_INT(x.disconnected, 1);
    ASSERT_EQ_INT(x.opened, 1);     /* the app hears of the rig once */
    ASSERT_EQ_INT(x.subscribed, 1);
    ASSERT_EQ_INT(x.last.stream, stream);
    ASSERT_EQ_INT(x.last.rig, rig);
    ASSERT_EQ_INT(x.last.state_seq, 2);
    ASSERT_EQ_INT(x.last_byte, 3);
    ASSERT_EQ_INT(blush_client_get_stats(c)->reconnects, 1);
    finish(&loop, c);
    fake_join(&f);
    ASSERT_EQ_INT(f.connections, 2);
}

static void script_auth(fake *f)
{
    int fd = fake_accept(f, 5000);
    ASSERT(fd >= 0);
    wire_msg m;
    expect_type(f, fd, &m, WIRE_HELLO);
    wire_msg e = { .type = WIRE_ERROR, .id = m.id };
    e.u.error.code = WIRE_CODE_AUTH;
    e.u.error.message = wire_cstr("unknown token");
    fake_send(fd, &e);
    close(fd);
    /* No second attempt may come. */
    int fd2 = fake_accept(f, 600);
    if (fd2 >= 0) close(fd2);
}

static int cond_stopped(ctx *x) { return x->stopped > 0; }

static void test_auth_error_stops(void)
{
    fake f;
    fake_start(&f, script_auth);
    uv_loop_t loop;
    uv_loop_init(&loop);
    ctx x = { 0 };
    blush_client *c = make_client(&loop, &f, &x, -1);
    uint32_t rig;
    blush_client_open(c, "demo", NULL, on_open, &x, &rig);
    ASSERT_OK(run_until(&loop, cond_stopped, &x, 3000));
    ASSERT_STR_CONTAINS(x.last_err, "unknown token");
    ASSERT_STR_CONTAINS(x.last_err, "AUTH");
    ASSERT_EQ_INT(x.opened, 1);
    ASSERT_EQ_INT(x.open_status, BLUSH_CLIENT_ESTOPPED);
    ASSERT_EQ_INT(blush_client_open(c, "demo", NULL, NULL, NULL, &rig), BLUSH_CLIENT_ESTOPPED);
    /* Keep the loop going while the fake waits for a retry that must not come. */
    uint64_t end = blush_client_now() + 700000000ull;
    while (blush_client_now() < end) {
        uv_run(&loop, UV_RUN_NOWAIT);
        usleep(1000);
    }
    fake_join(&f);
    ASSERT_EQ_INT(f.connections, 1);
    finish(&loop, c);
}

static void script_open_error(fake *f)
{
    int fd = fake_accept(f, 5000);
    ASSERT(fd >= 0);
    fake_handshake(f, fd);
    wire_msg m;
    expect_type(f, fd, &m, WIRE_OPEN);
    wire_msg e = { .type = WIRE_ERROR, .id = m.id };
    e.u.error.code = WIRE_CODE_NOT_FOUND;
    e.u.error.message = wire_cstr("no subject \"nope\"");
    fake_send(fd, &e);
    expect_type(f, fd, &m, WIRE_BYE);
    close(fd);
}

static int cond_opened(ctx *x) { return x->opened > 0 && x->subscribed > 0; }

static void test_open_error(void)
{
    fake f;
    fake_start(&f, script_open_error);
    uv_loop_t loop;
    uv_loop_init(&loop);
    ctx x = { 0 };
    blush_client *c = make_client(&loop, &f, &x, -1);
    uint32_t rig, stream;
    blush_client_open(c, "nope", "", on_open, &x, &rig);
    blush_client_sub_params sp = { .content = 1, .encoding = 1 };
    blush_client_subscribe(c, rig, &sp, on_sub, &x, &stream);
    ASSERT_OK(run_until(&loop, cond_opened, &x, 3000));
    ASSERT_EQ_INT(x.open_status, BLUSH_CLIENT_EREMOTE);
    ASSERT_EQ_INT(x.open_remote, 5);
    ASSERT_STR_CONTAINS(x.last_err, "no subject \"nope\"");
    ASSERT_EQ_INT(x.sub_status, BLUSH_CLIENT_EREMOTE);
    /* The rig is gone: using it is NOT_FOUND. */
    blush_client_state st;
    blush_client_state_init(&st);
    ASSERT_EQ_INT(blush_client_set_state(c, rig, &st, NULL, NULL), BLUSH_CLIENT_ENOTFOUND);
    finish(&loop, c);
    fake_join(&f);
}

static void script_none(fake *f) { (void)f; }

static int cond_many_disconnects(ctx *x) { return x->disconnected >= 8; }

static void test_backoff_schedule(void)
{
    /* A port with nothing listening: every attempt fails at once, so the
     * gaps between failures are the backoff delays. */
    fake f;
    fake_start(&f, script_none);
    fake_join(&f); /* closes the listening socket */
    uv_loop_t loop;
    uv_loop_init(&loop);
    ctx x = { 0 };
    blush_client *c = make_client(&loop, &f, &x, -1);
    ASSERT_OK(run_until(&loop, cond_many_disconnects, &x, 5000));
    /* Delay k is in [d/2, d] with d = min(200, 20 * 2^k) ms. The lower bound
     * is the property (never sooner than the backoff; later gaps' lower
     * bounds prove the growth); the upper one only catches a wrong schedule,
     * with room for a loaded 2-core machine (timers fire late, never early). */
    for (int k = 1; k < x.nev && k < 8; k++) {
        double gap = (x.ev_times[k] - x.ev_times[k - 1]) * 1000;
        double d = 20.0 * (1 << (k - 1));
        if (d > 200) d = 200;
        if (gap < d / 2 - 2 || gap > 2 * d + 100)
            test_fail_at(__FILE__, __LINE__, "gap %d: %.1f ms outside [%.0f, %.0f]", k, gap, d / 2, 2 * d + 100);
    }
    ASSERT_EQ_INT(x.ready, 0);
    finish(&loop, c);
}

static const test_case cases[] = {
    TEST(test_requests_and_ids),
    TEST(test_reconnect_restores),
    TEST(test_auth_error_stops),
    TEST(test_open_error),
    TEST(test_backoff_schedule),
    { 0 },
};

int main(int argc, char **argv) { return test_main(cases, argc, argv); }
