/* blush-client and libblush_client end to end against a real blushd on a
 * synthetic 64² subject: subjects, set + watch (the saved EXR equals the
 * rig's own evaluation of that state), play (the last frame shows the
 * timeline's last row), and reconnect after the server is killed and
 * restarted (the library restores rig, stream and state on the new server). */
#include <signal.h>
#include <sys/stat.h>
#include <unistd.h>
#include <uv.h>

#include <openexr.h>

#include "blush_client.h"
#include "rig.h"
#include "test.h"

static char subjects_dir[1024], subject_path[1100];
static int port;
static test_blushd server;

static void make_subject(void)
{
    char blush[1024], cmd[4096], out[4096];
    test_bin_path("blush", blush, sizeof blush);
    snprintf(subjects_dir, sizeof subjects_dir, "%s/subjects", test_tmpdir());
    mkdir(subjects_dir, 0777);
    snprintf(subject_path, sizeof subject_path, "%s/t.exr", subjects_dir);
    snprintf(cmd, sizeof cmd, "'%s' synth --out '%s/synth' --size 64 2>&1 && cp '%s/synth/subject.exr' '%s'", blush,
             test_tmpdir(), test_tmpdir(), subject_path);
    int rc = test_run_cmd(cmd, out, sizeof out);
    if (rc != 0) test_fail_at(__FILE__, __LINE__, "synth failed (%d): %s", rc, out);
}

/* On port 0, or with on_port the port of a server before it (a restart the
 * library must reconnect to). Up once it wrote the port it bound. */
static void start_server(int on_port)
{
    char listen[64];
    snprintf(listen, sizeof listen, "127.0.0.1:%d", on_port);
    const char *args[] = { "--subjects", subjects_dir, "--listen", listen, NULL };
    test_blushd_start(&server, &(test_blushd_spec){ .args = args });
    port = server.port;
}

static void stop_server(int sig)
{
    if (server.pid <= 0) return;
    int rc = test_blushd_stop(&server, sig, 10000);
    if (sig == SIGTERM && rc != 0)
        test_fail_at(__FILE__, __LINE__, "blushd did not exit 0 on SIGTERM (status %d, log %s)", rc, server.log);
}

static void setup(void)
{
    make_subject();
    start_server(0);
}

static int client(const char *args, char *out, size_t outlen)
{
    char bin[1024], cmd[8192];
    test_bin_path("blush-client", bin, sizeof bin);
    snprintf(cmd, sizeof cmd, "'%s' --connect 127.0.0.1:%d %s 2>&1", bin, port, args);
    return test_run_cmd(cmd, out, outlen);
}

/* Max |a - b| of the EXR's hemoglobin against rig_eval of the state. */
static double diff_to_eval(const char *exr, const rig_state *st)
{
    rig_error err;
    rig_subject *s = NULL;
    if (rig_subject_read(subject_path, &s, &err) < 0) test_fail_at(__FILE__, __LINE__, "%s", err.msg);
    float *ref = malloc(sizeof(float) * (size_t)s->width * (size_t)s->height);
    if (rig_eval(s, st, NULL, ref, &err) < 0) test_fail_at(__FILE__, __LINE__, "%s", err.msg);
    rig_map m = { 0 };
    if (rig_map_read(exr, "hemoglobin", 0, 0, &m, &err) < 0) test_fail_at(__FILE__, __LINE__, "%s", err.msg);
    ASSERT_EQ_INT(m.width, s->width);
    ASSERT_EQ_INT(m.height, s->height);
    double d = 0;
    for (int i = 0; i < m.width * m.height; i++) d = fmax(d, fabs((double)m.data[i] - ref[i]));
    rig_map_free(&m);
    free(ref);
    rig_subject_free(s);
    return d;
}

static void test_subjects_set_watch(void)
{
    setup();
    char out[16384];
    ASSERT_EQ_INT(client("subjects", out, sizeof out), 0);
    ASSERT_STR_CONTAINS(out, "t 64x64 ");
    ASSERT_STR_CONTAINS(out, "anger");
    ASSERT_EQ_INT(client("subjects --json", out, sizeof out), 0);
    ASSERT_STR_CONTAINS(out, "{\"name\":\"t\",\"width\":64,\"height\":64,\"bases\":[");

    /* A shared instance lives while someone holds it: a watcher holds it
     * while `set` changes it, and refused sets leave it unchanged. */
    char bin[1024], cmd[8192];
    test_bin_path("blush-client", bin, sizeof bin);
    snprintf(cmd, sizeof cmd,
             "exec 2>&1; B='%s'; C='--connect 127.0.0.1:%d'; D='%s';"
             " $B $C watch t/s1 --content hemoglobin --encoding f32 --out $D/w1 --idle-exit 1.5 > $D/w1.log 2>&1 &"
             " W=$!; sleep 0.4;"
             " $B $C set t/s1 anger=0.8 fear=0.1 --global-scale 1.2; echo \"set $?\";"
             " $B $C set t/s1 nosuch=0.5; echo \"unknown $?\";"
             " $B $C set t/s1 anger=1.5; echo \"range $?\";"
             " $B $C set zz/s1 anger=0.5; echo \"subject $?\";"
             " wait $W; echo \"watch $?\"; cat $D/w1.log",
             bin, port, test_tmpdir());
    ASSERT_EQ_INT(test_run_cmd(cmd, out, sizeof out), 0);
    ASSERT_STR_CONTAINS(out, "set 0");
    ASSERT_STR_CONTAINS(out, "no basis \"nosuch\"");
    ASSERT_STR_CONTAINS(out, "unknown 1");
    ASSERT_STR_CONTAINS(out, "range 2");
    ASSERT_STR_CONTAINS(out, "NOT_FOUND");
    ASSERT_STR_CONTAINS(out, "subject 1");
    ASSERT_STR_CONTAINS(out, "watch 0");
    /* The first frame shows the state the rig had: timed from the SUBSCRIBE. */
    ASSERT_STR_CONTAINS(out, "frame 0 hemoglobin seq 0 64x64 f32 16384 B first frame ");
    ASSERT_STR_CONTAINS(out, "frame 1 hemoglobin seq 1 64x64 f32 16384 B latency server ");
    if (strstr(out, "frame 2 ")) test_fail_at(__FILE__, __LINE__, "a refused state made a frame: %s", out);
    char exr[1200];
    /* Frames are numbered in the folder from 1: seq 0, then seq 1. */
    snprintf(exr, sizeof exr, "%s/w1/hemoglobin_000002.exr", test_tmpdir());
    rig_state st;
    rig_state_init(&st);
    rig_state_set(&st, "anger", 0.8f, NULL);
    rig_state_set(&st, "fear", 0.1f, NULL);
    st.global_scale = 1.2f;
    ASSERT_LT(diff_to_eval(exr, &st), 1e-5);
    /* The first frame is the initial state (all weights 0, scale 1). */
    snprintf(exr, sizeof exr, "%s/w1/hemoglobin_000001.exr", test_tmpdir());
    rig_state_init(&st);
    ASSERT_LT(diff_to_eval(exr, &st), 1e-5);

    char args[2048];
    /* f16 and a PNG preview; a smaller size. */
    snprintf(args, sizeof args,
             "watch t/s1 --content hemoglobin --encoding f16 --size 32x32 --count 1 --save both --out '%s/w3'",
             test_tmpdir());
    ASSERT_EQ_INT(client(args, out, sizeof out), 0);
    ASSERT_STR_CONTAINS(out, "32x32 f16 2048 B");
    char png[1200];
    snprintf(png, sizeof png, "%s/w3/hemoglobin_000001.png", test_tmpdir());
    ASSERT_EQ_INT(access(png, R_OK), 0);
    stop_server(SIGTERM);
}

static void test_play_timeline(void)
{
    setup();
    char tl[1200], out[65536], cmd[8192], bin[1024];
    snprintf(tl, sizeof tl, "%s/tl.csv", test_tmpdir());
    FILE *f = fopen(tl, "w");
    ASSERT(f);
    fputs("t,anger,happiness,global_scale\n0,0,0,1\n0.6,1,0,1.27\n1.2,0,0.7,0.9\n", f);
    fclose(f);
    test_bin_path("blush-client", bin, sizeof bin);
    /* watch in the background until 1.5 s without frames; play meanwhile. */
    snprintf(cmd, sizeof cmd,
             "B='%s'; C='--connect 127.0.0.1:%d'; D='%s';"
             " $B $C watch t/p --content hemoglobin --encoding f32 --out $D/pw --idle-exit 1.5 > $D/watch.log 2>&1 &"
             " W=$!; sleep 0.4; $B $C play $D/tl.csv t/p --quiet > $D/play.log 2>&1; P=$?; wait $W; Q=$?;"
             " cat $D/play.log $D/watch.log; echo \"rc $P $Q\"",
             bin, port, test_tmpdir());
    ASSERT_EQ_INT(test_run_cmd(cmd, out, sizeof out), 0);
    ASSERT_STR_CONTAINS(out, "rc 0 0");
    ASSERT_STR_CONTAINS(out, "done:");
    /* Frames were saved, numbered in the folder and listed in index.csv
     * (one row per frame: frame,watcher,seq,content,state,times,files);
     * the last one shows the timeline's last row. */
    char idx[1200], line[4096], lastfile[2048] = "", laststate[256] = "";
    long last_seq = -1;
    unsigned long long last_t_state = 0;
    snprintf(idx, sizeof idx, "%s/pw/index.csv", test_tmpdir());
    FILE *ix = fopen(idx, "r");
    ASSERT(ix);
    ASSERT(fgets(line, sizeof line, ix));
    ASSERT_STR_EQ(line, "frame,watcher,seq,content,state,t_state_ns,t_ready_ns,t_recv_ns,timecode_ns,files\n");
    long rows = 0, prev_seq = -1;
    int saw_state = 0;
    while (fgets(line, sizeof line, ix)) {
        char *p = line;
        long number = strtol(p, &p, 10);
        ASSERT_EQ_INT(number, rows + 1); /* numbered 1, 2, ... in the folder */
        ASSERT(*p == ',');
        p = strchr(p + 1, ','); /* past the watcher, "PID/CONNECTION" */
        ASSERT(p);
        long seq = strtol(p + 1, &p, 10);
        ASSERT_GT(seq, prev_seq); /* one row per state here, in order */
        prev_seq = seq;
        ASSERT_STR_CONTAINS(line, ",hemoglobin,");
        char want[64];
        snprintf(want, sizeof want, "hemoglobin_%06ld.exr\"", number);
        ASSERT_STR_CONTAINS(line, want);
        /* The state column and t_state, for the file's header below. */
        const char *q0 = strchr(p, '"');
        ASSERT(q0);
        const char *q1 = strchr(q0 + 1, '"');
        ASSERT(q1);
        snprintf(laststate, sizeof laststate, "%.*s", (int)(q1 - q0 - 1), q0 + 1);
        last_t_state = strtoull(q1 + 2, NULL, 10);
        last_seq = seq;
        saw_state |= strstr(line, "\"happiness=0.7 g=0.9\"") != NULL;
        char *q = strrchr(line, ','); /* the files field, quoted */
        snprintf(lastfile, sizeof lastfile, "%s", q + 2);
        char *e = strchr(lastfile, '"');
        if (e) *e = 0;
        rows++;
    }
    fclose(ix);
    if (rows < 4) test_fail_at(__FILE__, __LINE__, "only %ld frames: %s", rows, out);
    ASSERT(saw_state); /* the state column names the applied weights */
    char exr[2100];
    snprintf(exr, sizeof exr, "%s", lastfile);
    /* Its OpenEXR header carries the same seq, state and t_state, read
     * back through the OpenEXR C Core API as any OpenEXR reader would. */
    exr_context_t ctx = NULL;
    exr_context_initializer_t init = EXR_DEFAULT_CONTEXT_INITIALIZER;
    ASSERT_EQ_INT(exr_start_read(&ctx, exr, &init), EXR_ERR_SUCCESS);
    const exr_attribute_t *a = NULL;
    ASSERT_EQ_INT(exr_get_attribute_by_name(ctx, 0, "blush:seq", &a), EXR_ERR_SUCCESS);
    ASSERT_EQ_INT(a->type, EXR_ATTR_INT);
    ASSERT_EQ_INT(a->i, last_seq);
    ASSERT_EQ_INT(exr_get_attribute_by_name(ctx, 0, "blush:state", &a), EXR_ERR_SUCCESS);
    ASSERT_EQ_INT(a->type, EXR_ATTR_STRING);
    ASSERT_STR_EQ(a->string->str, laststate);
    ASSERT_STR_EQ(a->string->str, "happiness=0.7 g=0.9");
    ASSERT_EQ_INT(exr_get_attribute_by_name(ctx, 0, "blush:t_state", &a), EXR_ERR_SUCCESS);
    ASSERT_EQ_INT(a->type, EXR_ATTR_STRING);
    char ts[32];
    snprintf(ts, sizeof ts, "%llu", last_t_state);
    ASSERT_STR_EQ(a->string->str, ts);
    ASSERT_EQ_INT(exr_get_attribute_by_name(ctx, 0, "blush:frame", &a), EXR_ERR_SUCCESS);
    ASSERT_EQ_INT(a->i, rows);
    exr_finish(&ctx);
    rig_state st;
    rig_state_init(&st);
    rig_state_set(&st, "happiness", 0.7f, NULL);
    st.global_scale = 0.9f;
    ASSERT_LT(diff_to_eval(exr, &st), 1e-5);
    /* A timeline naming a basis the subject lacks is refused, naming it. */
    f = fopen(tl, "w");
    fputs("t,nosuch\n0,0\n", f);
    fclose(f);
    char args[2048];
    snprintf(args, sizeof args, "play '%s' t/p", tl);
    ASSERT_EQ_INT(client(args, out, sizeof out), 1);
    ASSERT_STR_CONTAINS(out, "column \"nosuch\"");
    /* A bad timeline: line and column named. */
    f = fopen(tl, "w");
    fputs("t,anger\n0,0\n1,1.7\n", f);
    fclose(f);
    ASSERT_EQ_INT(client(args, out, sizeof out), 1);
    ASSERT_STR_CONTAINS(out, "tl.csv:3: column \"anger\": value 1.7 outside [0, 1]");
    stop_server(SIGTERM);
}

/* ---- reconnect, through the library ---- */

typedef struct rc_ctx {
    int ready, frames;
    uint32_t stream, seq;
    float *data;
    int w, h;
} rc_ctx;

static void rc_event(blush_client *c, blush_client_event ev, const blush_client_error *e, void *user)
{
    (void)c;
    (void)e;
    rc_ctx *x = user;
    if (ev == BLUSH_CLIENT_EV_READY) x->ready++;
}

static void rc_frame(blush_client *c, const blush_client_frame *f, void *user)
{
    (void)c;
    rc_ctx *x = user;
    x->frames++;
    x->stream = f->stream;
    x->seq = f->state_seq;
    x->w = f->width;
    x->h = f->height;
    free(x->data);
    x->data = malloc(f->size);
    memcpy(x->data, f->data, f->size); /* f32 LE on a LE host */
}

static int run_until(uv_loop_t *loop, rc_ctx *x, int ready, uint32_t seq, int timeout_ms)
{
    uint64_t end = blush_client_now() + (uint64_t)timeout_ms * 1000000ull;
    while (!(x->ready >= ready && x->frames > 0 && x->seq == seq)) {
        if (blush_client_now() > end) return -1;
        uv_run(loop, UV_RUN_NOWAIT);
        usleep(1000);
    }
    return 0;
}

static void test_reconnect_after_restart(void)
{
    setup();
    uv_loop_t loop;
    uv_loop_init(&loop);
    rc_ctx x = { 0 };
    blush_client_config cfg = { .host = "127.0.0.1", .port = port, .backoff_ms = 50, .backoff_cap_ms = 400,
                                .on_event = rc_event, .on_frame = rc_frame, .user = &x };
    blush_client *c = NULL;
    blush_client_error err;
    ASSERT_OK(blush_client_create(&loop, &cfg, &c, &err));
    uint32_t rig, stream;
    blush_client_open(c, "t", "r1", NULL, NULL, &rig);
    blush_client_sub_params sp = { .content = BLUSH_CLIENT_CONTENT_HEMOGLOBIN, .encoding = BLUSH_CLIENT_ENC_F32 };
    blush_client_subscribe(c, rig, &sp, NULL, NULL, &stream);
    blush_client_state st;
    blush_client_state_init(&st);
    blush_client_state_set(&st, "anger", 0.6f, NULL);
    ASSERT_EQ_INT(blush_client_set_state(c, rig, &st, NULL, NULL), 1);
    if (run_until(&loop, &x, 1, 1, 5000) < 0) test_fail_at(__FILE__, __LINE__, "no frame of seq 1 (frames %d)", x.frames);

    /* Kill the server hard and start a fresh one on the same port: the
     * shared instance is gone there, so only the client can restore it.
     * (While it is down a parallel test could bind that port; the restart
     * then fails at once with blushd's "address already in use".) */
    int first_port = port;
    stop_server(SIGKILL);
    x.frames = 0;
    x.seq = 0;
    for (int i = 0; i < 50; i++) {
        uv_run(&loop, UV_RUN_NOWAIT);
        usleep(2000);
    }
    start_server(first_port);
    ASSERT_EQ_INT(port, first_port);
    if (run_until(&loop, &x, 2, 1, 10000) < 0)
        test_fail_at(__FILE__, __LINE__, "not restored: ready %d frames %d seq %u", x.ready, x.frames, x.seq);
    ASSERT_EQ_INT(x.stream, stream);
    ASSERT_GE(blush_client_get_stats(c)->reconnects, 1);
    /* The restored frame is the restored state, evaluated by the new server. */
    char path[1200];
    snprintf(path, sizeof path, "%s/restored.exr", test_tmpdir());
    rig_exr_channel ch = { "hemoglobin", x.data };
    rig_error rerr;
    ASSERT_OK(rig_exr_write(path, x.w, x.h, &ch, 1, 0, &rerr));
    rig_state rs;
    rig_state_init(&rs);
    rig_state_set(&rs, "anger", 0.6f, NULL);
    ASSERT_LT(diff_to_eval(path, &rs), 1e-5);
    free(x.data);
    blush_client_destroy(c);
    uv_run(&loop, UV_RUN_DEFAULT);
    uv_loop_close(&loop);
    stop_server(SIGTERM);
}

static const test_case cases[] = {
    TEST(test_subjects_set_watch),
    TEST(test_play_timeline),
    TEST(test_reconnect_after_restart),
    { 0 },
};

int main(int argc, char **argv) { return test_main(cases, argc, argv); }
