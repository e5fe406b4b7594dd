/* The client's discard_payload mode (load generation) against a real blushd:
 * a discarding viewer and a normal one watch the same shared rig, and the
 * discarding one must see the same frame headers (seq, t_ready, sizes) with
 * no image, while its PINGs, acked SET_STATEs and LISTs, whose replies sit
 * between skipped images on the wire, still complete. On TCP the images
 * must really be dropped in the kernel (stats.payload_bytes_discarded); on
 * a unix socket, where MSG_TRUNC cannot drop stream bytes, the library
 * reads them as usual and only hides them. */
#include <signal.h>
#include <sys/stat.h>
#include <unistd.h>
#include <uv.h>

#include "blush_client.h"
#include "test.h"

/* Frames 256x256 f32 (256 KiB) from a 64x64 subject: larger than what the
 * kernel hands over at once, so images are skipped across several reads. */
#define SIDE 256
#define IMAGE_BYTES ((size_t)SIDE * SIDE * 4)
#define NSTATES 40
#define MAXF 4096

static char subjects_dir[1024];
static test_blushd server;

static void make_subject(void)
{
    char blush[1024], cmd[4096], out[4096];
    test_bin_path("blush", blush, sizeof blush);
    snprintf(subjects_dir, sizeof subjects_dir, "%s/subjects", test_tmpdir());
    mkdir(subjects_dir, 0777);
    snprintf(cmd, sizeof cmd, "'%s' synth --out '%s/synth' --size 64 2>&1 && cp '%s/synth/subject.exr' '%s/t.exr'", blush,
             test_tmpdir(), test_tmpdir(), subjects_dir);
    int rc = test_run_cmd(cmd, out, sizeof out);
    if (rc != 0) test_fail_at(__FILE__, __LINE__, "synth failed (%d): %s", rc, out);
}

/* listen: "127.0.0.1:0" or "unix:PATH"; up once blushd wrote its port
 * file (0 for a unix socket). Returns the TCP port it bound. */
static int start_server(const char *listen)
{
    const char *args[] = { "--subjects", subjects_dir, "--listen", listen, NULL };
    test_blushd_start(&server, &(test_blushd_spec){ .args = args });
    return server.port;
}

static void stop_server(void) { test_blushd_stop(&server, SIGTERM, 10000); }

typedef struct rec {
    uint32_t seq;
    uint64_t t_ready, t_state;
    size_t size;
    int w, h, content, encoding, has_data;
} rec;

typedef struct viewer {
    blush_client *c;
    int discard;
    rec f[MAXF];
    int n;
    int disconnects;
    uint32_t last_seq;
    /* Requests whose replies arrive between frames (discarding viewer). */
    uint32_t own_rig;
    int ping_out, pongs, pong_bad;
    int ack_out, oks, ok_bad;
    int list_out, lists, list_bad;
} viewer;

static void v_event(blush_client *c, blush_client_event ev, const blush_client_error *e, void *user)
{
    (void)c;
    (void)e;
    viewer *v = user;
    if (ev == BLUSH_CLIENT_EV_DISCONNECTED || ev == BLUSH_CLIENT_EV_STOPPED) v->disconnects++;
}

static void v_pong(blush_client *c, int status, const blush_client_error *err, uint64_t rtt, int64_t off, void *user)
{
    (void)c;
    (void)err;
    (void)off;
    viewer *v = user;
    v->ping_out = 0;
    if (status == 0 && rtt > 0) v->pongs++;
    else v->pong_bad++;
}

static void v_ok(blush_client *c, int status, const blush_client_error *err, void *user)
{
    (void)c;
    (void)err;
    viewer *v = user;
    v->ack_out = 0;
    if (status == 0) v->oks++;
    else v->ok_bad++;
}

static void v_list(blush_client *c, int status, const blush_client_error *err, const blush_client_subject *s, int n,
                   void *user)
{
    (void)c;
    (void)err;
    viewer *v = user;
    v->list_out = 0;
    int found = 0;
    for (int i = 0; i < n; i++) found |= !strcmp(s[i].name, "t") && s[i].width == 64;
    if (status == 0 && found) v->lists++;
    else v->list_bad++;
}

static void v_frame(blush_client *c, const blush_client_frame *f, void *user)
{
    viewer *v = user;
    if (v->n < MAXF) {
        rec *r = &v->f[v->n++];
        r->seq = f->state_seq;
        r->t_ready = f->t_ready;
        r->t_state = f->t_state;
        r->size = f->size;
        r->w = f->width;
        r->h = f->height;
        r->content = f->content;
        r->encoding = f->encoding;
        r->has_data = f->data != NULL;
    }
    v->last_seq = f->state_seq;
    if (!v->discard) return;
    /* Keep one of each request in flight, so replies keep landing between
     * the images this viewer skips. */
    if (!v->ping_out && blush_client_ping(c, v_pong, v) == 0) v->ping_out = 1;
    if (!v->ack_out && v->own_rig) {
        blush_client_state st;
        blush_client_state_init(&st);
        blush_client_state_set(&st, "happiness", (float)(v->n % 10) / 10.0f, NULL);
        if (blush_client_set_state(c, v->own_rig, &st, v_ok, v) > 0) v->ack_out = 1;
    }
    if (!v->list_out && v->n % 8 == 0 && blush_client_list(c, v_list, v) == 0) v->list_out = 1;
}

/* rcvbuf: SO_RCVBUF of the discarding viewer (0 the default); a small one
 * keeps a whole image from ever being in the kernel at once, so each one is
 * dropped over many readable events. */
static void make_viewer(uv_loop_t *loop, viewer *v, const char *host, int port, int discard, int rcvbuf, uint32_t *rig)
{
    memset(v, 0, sizeof *v);
    v->discard = discard;
    blush_client_config cfg = { .host = host, .port = port, .on_event = v_event, .on_frame = v_frame, .user = v,
                                .discard_payload = discard, .name = discard ? "discard" : "normal",
                                .recv_buffer = rcvbuf };
    blush_client_error err;
    if (blush_client_create(loop, &cfg, &v->c, &err) < 0) test_fail_at(__FILE__, __LINE__, "create: %s", err.msg);
    blush_client_open(v->c, "t", "shared", NULL, NULL, rig);
    blush_client_sub_params sp = { .content = BLUSH_CLIENT_CONTENT_HEMOGLOBIN, .encoding = BLUSH_CLIENT_ENC_F32,
                                   .width = SIDE, .height = SIDE };
    uint32_t stream;
    blush_client_subscribe(v->c, *rig, &sp, NULL, NULL, &stream);
    if (discard) blush_client_open(v->c, "t", NULL, NULL, NULL, &v->own_rig); /* private: the acked states */
}

static void step(uv_loop_t *loop)
{
    uv_run(loop, UV_RUN_NOWAIT);
    usleep(500);
}

/* The operator (the normal viewer's client) sends NSTATES states 25 ms
 * apart; the discarding viewer pauses its reads for 200 ms halfway, so the
 * socket fills while it is in the middle of an image. Ends when both have
 * the last state's frame. */
static void drive(uv_loop_t *loop, viewer *op, uint32_t op_rig, viewer *other)
{
    uint64_t t0 = blush_client_now(), end = t0 + 20000000000ull, next = t0;
    int sent = 0, paused = 0;
    uint64_t pause_end = 0;
    while (!(sent == NSTATES && op->last_seq == NSTATES && other->last_seq == NSTATES)) {
        uint64_t now = blush_client_now();
        if (now > end)
            test_fail_at(__FILE__, __LINE__, "timed out: sent %d, frames %d (seq %u) / %d (seq %u)", sent, op->n,
                         op->last_seq, other->n, other->last_seq);
        if (sent < NSTATES && now >= next && blush_client_ready(op->c)) {
            blush_client_state st;
            blush_client_state_init(&st);
            blush_client_state_set(&st, "anger", (float)(sent + 1) / NSTATES, NULL);
            ASSERT_EQ_INT(blush_client_set_state(op->c, op_rig, &st, NULL, NULL), sent + 1);
            sent++;
            next = now + 25000000ull;
            if (sent == NSTATES / 2 && other->discard) {
                ASSERT_OK(blush_client_pause_reading(other->c, 1));
                paused = 1;
                pause_end = now + 200000000ull;
            }
        }
        if (paused && now >= pause_end) {
            ASSERT_OK(blush_client_pause_reading(other->c, 0));
            paused = 0;
        }
        step(loop);
    }
}

static void finish(uv_loop_t *loop, viewer *a, viewer *b)
{
    blush_client_destroy(a->c);
    if (b) blush_client_destroy(b->c);
    uv_run(loop, UV_RUN_DEFAULT);
    uv_loop_close(loop);
}

static void check_discarded_headers(const viewer *v)
{
    ASSERT_GT(v->n, 0);
    for (int i = 0; i < v->n; i++) {
        const rec *r = &v->f[i];
        ASSERT_EQ_INT(r->has_data, 0);
        ASSERT_EQ_INT(r->size, IMAGE_BYTES);
        ASSERT_EQ_INT(r->w, SIDE);
        ASSERT_EQ_INT(r->h, SIDE);
        ASSERT_EQ_INT(r->content, BLUSH_CLIENT_CONTENT_HEMOGLOBIN);
        ASSERT_EQ_INT(r->encoding, BLUSH_CLIENT_ENC_F32);
        if (i) ASSERT_GE(r->seq, v->f[i - 1].seq); /* parsed in order, never garbage */
        ASSERT_LE(r->seq, NSTATES);
        ASSERT_LE(r->t_state, r->t_ready);
    }
}

static void test_discard_same_headers_tcp(void)
{
    make_subject();
    int port = start_server("127.0.0.1:0");
    ASSERT_GT(port, 0);
    uv_loop_t loop;
    uv_loop_init(&loop);
    static viewer a, b;
    uint32_t rig_a, rig_b;
    make_viewer(&loop, &a, "127.0.0.1", port, 0, 0, &rig_a);
    make_viewer(&loop, &b, "127.0.0.1", port, 1, 32768, &rig_b);
    /* Both subscribed before the first state, so both see every state. */
    uint64_t end = blush_client_now() + 10000000000ull;
    while (!(a.n > 0 && b.n > 0)) {
        if (blush_client_now() > end) test_fail_at(__FILE__, __LINE__, "no initial frames (%d, %d)", a.n, b.n);
        step(&loop);
    }
    drive(&loop, &a, rig_a, &b);

    for (int i = 0; i < a.n; i++) {
        ASSERT_EQ_INT(a.f[i].has_data, 1);
        ASSERT_EQ_INT(a.f[i].size, IMAGE_BYTES);
    }
    check_discarded_headers(&b);
    /* Same frames: every seq both saw carries the same t_state, t_ready
     * (one product of the shared rig, encoded once) and size. */
    int common = 0;
    for (int i = 0; i < b.n; i++) {
        for (int j = 0; j < a.n; j++) {
            if (a.f[j].seq != b.f[i].seq || b.f[i].seq == 0) continue;
            ASSERT_EQ_INT(b.f[i].t_ready, a.f[j].t_ready);
            ASSERT_EQ_INT(b.f[i].t_state, a.f[j].t_state);
            ASSERT_EQ_INT(b.f[i].size, a.f[j].size);
            common++;
            break;
        }
    }
    /* Latest wins may skip a state for one of them, and the pause skips
     * several for b; most are shared. */
    if (common < NSTATES / 2)
        test_fail_at(__FILE__, __LINE__, "only %d seqs in common (frames %d / %d)", common, a.n, b.n);
    /* Replies parsed between skipped images. */
    if (b.pongs < 5 || b.oks < 5 || b.lists < 1)
        test_fail_at(__FILE__, __LINE__, "pongs %d oks %d lists %d", b.pongs, b.oks, b.lists);
    ASSERT_EQ_INT(b.pong_bad + b.ok_bad + b.list_bad, 0);
    ASSERT_EQ_INT(a.disconnects + b.disconnects, 0);
    /* The images went through the kernel's drop, not the read buffer:
     * at most a small read per arrival while an image was in flight. */
    const blush_client_stats *sa = blush_client_get_stats(a.c), *sb = blush_client_get_stats(b.c);
    ASSERT_EQ_INT(sa->payload_bytes_discarded, 0);
    ASSERT_EQ_INT(sb->frame_bytes, (uint64_t)sb->frames * IMAGE_BYTES);
    ASSERT_LE(sb->payload_bytes_discarded, sb->frame_bytes);
    ASSERT_GT(sb->payload_bytes_discarded, sb->frame_bytes / 2);
    ASSERT_EQ_INT(sb->reconnects, 0);
    printf("frames %d / %d, %d seqs in common, pongs %d oks %d lists %d, image bytes %llu, dropped in the kernel %llu\n",
           a.n, b.n, common, b.pongs, b.oks, b.lists, (unsigned long long)sb->frame_bytes,
           (unsigned long long)sb->payload_bytes_discarded);
    finish(&loop, &a, &b);
    stop_server();
}

static void test_discard_unix_reads_as_usual(void)
{
    make_subject();
    char path[1100], listen[1200], host[1200];
    snprintf(path, sizeof path, "%s/blushd.sock", test_tmpdir());
    snprintf(listen, sizeof listen, "unix:%s", path);
    snprintf(host, sizeof host, "unix:%s", path);
    ASSERT_EQ_INT(start_server(listen), 0);
    uv_loop_t loop;
    uv_loop_init(&loop);
    static viewer b;
    uint32_t rig_b;
    make_viewer(&loop, &b, host, 0, 1, 0, &rig_b);
    uint64_t end = blush_client_now() + 10000000000ull;
    while (b.n == 0) {
        if (blush_client_now() > end) test_fail_at(__FILE__, __LINE__, "no initial frame over %s", path);
        step(&loop);
    }
    /* Its own operator: the shared rig's states from this client. */
    drive(&loop, &b, rig_b, &b);
    check_discarded_headers(&b);
    ASSERT_GE(b.pongs + b.oks, 2);
    ASSERT_EQ_INT(b.pong_bad + b.ok_bad + b.list_bad + b.disconnects, 0);
    const blush_client_stats *sb = blush_client_get_stats(b.c);
    ASSERT_EQ_INT(sb->frame_bytes, (uint64_t)sb->frames * IMAGE_BYTES);
    ASSERT_EQ_INT(sb->payload_bytes_discarded, 0); /* read, not dropped */
    finish(&loop, &b, NULL);
    stop_server();
}

static const test_case cases[] = {
    TEST(test_discard_same_headers_tcp),
    TEST(test_discard_unix_reads_as_usual),
    { 0 },
};

int main(int argc, char **argv) { return test_main(cases, argc, argv); }
