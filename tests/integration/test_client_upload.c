/* blush-client upload (UPLOAD_NEUTRAL) against a real blushd on a synthetic
 * 64² subject: the upload is acknowledged and listed, and a frame of the new
 * subject equals `blush eval` of `blush transfer` of the same map; bad
 * inputs fail with clear errors (no source subject, missing file or
 * channel, a map over the server's max_payload: refused before sending,
 * the server untouched). */
#include <math.h>
#include <signal.h>
#include <sys/stat.h>
#include <unistd.h>
#include <uv.h>

#include "blush_client.h"
#include "rig.h"
#include "test.h"
#include "wire.h"

static char subjects_dir[1024], subject_path[1100], neutral_path[1100];
static int port;
static test_blushd server;

static void run_ok(const char *cmd)
{
    char out[8192];
    int rc = test_run_cmd(cmd, out, sizeof out);
    if (rc != 0) test_fail_at(__FILE__, __LINE__, "%s failed (%d): %s", cmd, rc, out);
}

/* Subject t (seed 1) on the server; C.exr: another synthetic character's
 * neutral hemoglobin (seed 7) alone, so that `blush transfer` and the
 * server see the same input (the upload carries no melanin). */
static void make_inputs(void)
{
    char blush[1024], cmd[4096];
    test_bin_path("blush", blush, sizeof blush);
    snprintf(subjects_dir, sizeof subjects_dir, "%s/subjects", test_tmpdir());
    mkdir(subjects_dir, 0777);
    snprintf(subject_path, sizeof subject_path, "%s/t.exr", subjects_dir);
    snprintf(cmd, sizeof cmd, "'%s' synth --out '%s/s1' --size 64 --seed 1 2>&1 && cp '%s/s1/subject.exr' '%s'", blush,
             test_tmpdir(), test_tmpdir(), subject_path);
    run_ok(cmd);
    snprintf(cmd, sizeof cmd, "'%s' synth --out '%s/s7' --size 64 --seed 7 2>&1", blush, test_tmpdir());
    run_ok(cmd);
    char src[1200];
    snprintf(src, sizeof src, "%s/s7/neutral.exr", test_tmpdir());
    rig_map m = { 0 };
    rig_error err;
    if (rig_map_read(src, "hemoglobin", 0, 0, &m, &err) < 0) test_fail_at(__FILE__, __LINE__, "%s", err.msg);
    snprintf(neutral_path, sizeof neutral_path, "%s/C.exr", test_tmpdir());
    rig_exr_channel ch = { "hemoglobin", m.data };
    if (rig_exr_write(neutral_path, m.width, m.height, &ch, 1, 0, &err) < 0) test_fail_at(__FILE__, __LINE__, "%s", err.msg);
    rig_map_free(&m);
}

/* extra: further blushd arguments, NULL-terminated, or NULL. */
static void start_server(const char *const *extra)
{
    const char *args[16] = { "--subjects", subjects_dir, "--listen", "127.0.0.1:0" };
    int n = 4;
    for (int i = 0; extra && extra[i]; i++) {
        ASSERT(n < 15);
        args[n++] = extra[i];
    }
    args[n] = NULL;
    test_blushd_start(&server, &(test_blushd_spec){ .args = args });
    port = server.port;
}

static void stop_server(void) { test_blushd_stop(&server, SIGTERM, 10000); }

static int client(const char *args, char *out, size_t outlen)
{
    char bin[1024], cmd[8192];
    test_bin_path("blush-client", bin, sizeof bin);
    snprintf(cmd, sizeof cmd, "'%s' --connect 127.0.0.1:%d %s 2>&1", bin, port, args);
    return test_run_cmd(cmd, out, outlen);
}

static char up_msg[BLUSH_CLIENT_ERRMSG_MAX];

static void on_up_done(blush_client *c, int status, const blush_client_error *e, void *user)
{
    (void)c;
    struct upctx { int *done, *status; } *x = user;
    *x->status = status;
    *x->done = 1;
    snprintf(up_msg, sizeof up_msg, "%s", e ? e->msg : "");
}

/* ---- one frame of a subject through the library ---- */

typedef struct fctx {
    int frames;
    uint32_t seq;
    float *data;
    int w, h;
} fctx;

static void on_frame(blush_client *c, const blush_client_frame *f, void *user)
{
    (void)c;
    fctx *x = user;
    x->frames++;
    x->seq = f->state_seq;
    x->w = f->width;
    x->h = f->height;
    free(x->data);
    x->data = malloc(f->size);
    memcpy(x->data, f->data, f->size); /* f32 LE on a LE host */
}

/* The f32 hemoglobin frame of `subject` in the state anger=0.7, scale 1.1. */
static void frame_of(const char *subject, fctx *x)
{
    uv_loop_t loop;
    uv_loop_init(&loop);
    blush_client_config cfg = { .host = "127.0.0.1", .port = port, .reconnect = -1, .on_frame = on_frame, .user = x };
    blush_client *c = NULL;
    blush_client_error err;
    ASSERT_OK(blush_client_create(&loop, &cfg, &c, &err));
    uint32_t rig, stream;
    blush_client_open(c, subject, NULL, NULL, NULL, &rig);
    blush_client_state st;
    blush_client_state_init(&st);
    blush_client_state_set(&st, "anger", 0.7f, NULL);
    st.global_scale = 1.1f;
    ASSERT_EQ_INT(blush_client_set_state(c, rig, &st, NULL, NULL), 1);
    blush_client_sub_params sp = { .content = BLUSH_CLIENT_CONTENT_HEMOGLOBIN, .encoding = BLUSH_CLIENT_ENC_F32 };
    blush_client_subscribe(c, rig, &sp, NULL, NULL, &stream);
    uint64_t end = blush_client_now() + 10000000000ull;
    while (!(x->frames > 0 && x->seq == 1) && blush_client_now() < end) {
        uv_run(&loop, UV_RUN_NOWAIT);
        usleep(1000);
    }
    blush_client_destroy(c);
    uv_run(&loop, UV_RUN_DEFAULT);
    uv_loop_close(&loop);
    if (x->seq != 1) test_fail_at(__FILE__, __LINE__, "no frame of seq 1 from %s (frames %d)", subject, x->frames);
}

static void test_upload_then_frame_equals_transfer(void)
{
    make_inputs();
    start_server(NULL);
    char out[16384], args[4096];
    snprintf(args, sizeof args, "upload t2 --source t --neutral '%s'", neutral_path);
    ASSERT_EQ_INT(client(args, out, sizeof out), 0);
    ASSERT_STR_CONTAINS(out, "uploaded t2: 64x64, basis of t (");
    ASSERT_STR_CONTAINS(out, "anger");
    ASSERT_EQ_INT(client("subjects", out, sizeof out), 0);
    ASSERT_STR_CONTAINS(out, "t 64x64 ");
    ASSERT_STR_CONTAINS(out, "t2 64x64 ");

    /* The same transfer offline, then the same state evaluated. */
    char blush[1024], cmd[8192];
    test_bin_path("blush", blush, sizeof blush);
    snprintf(cmd, sizeof cmd,
             "'%s' transfer '%s' --neutral '%s' --out '%s/T.exr' 2>&1 &&"
             " '%s' eval '%s/T.exr' --set anger=0.7 --global-scale 1.1 --out '%s/E.exr' 2>&1",
             blush, subject_path, neutral_path, test_tmpdir(), blush, test_tmpdir(), test_tmpdir());
    run_ok(cmd);
    char epath[1200];
    snprintf(epath, sizeof epath, "%s/E.exr", test_tmpdir());
    rig_map e = { 0 };
    rig_error rerr;
    if (rig_map_read(epath, "hemoglobin", 0, 0, &e, &rerr) < 0) test_fail_at(__FILE__, __LINE__, "%s", rerr.msg);
    fctx x = { 0 };
    frame_of("t2", &x);
    ASSERT_EQ_INT(x.w, e.width);
    ASSERT_EQ_INT(x.h, e.height);
    double d = 0;
    for (int i = 0; i < e.width * e.height; i++) d = fmax(d, fabs((double)x.data[i] - e.data[i]));
    ASSERT_LT(d, 1e-5);
    /* And it is not simply the source subject's frame. */
    fctx y = { 0 };
    frame_of("t", &y);
    double dsrc = 0;
    for (int i = 0; i < e.width * e.height; i++) dsrc = fmax(dsrc, fabs((double)y.data[i] - e.data[i]));
    ASSERT_GT(dsrc, 1e-3);
    free(x.data);
    free(y.data);
    rig_map_free(&e);

    /* Refusals, each named, and the server still answers after them. */
    snprintf(args, sizeof args, "upload t3 --source nosuch --neutral '%s'", neutral_path);
    ASSERT_EQ_INT(client(args, out, sizeof out), 1);
    ASSERT_STR_CONTAINS(out, "blush-client: upload t3 from nosuch:");
    ASSERT_STR_CONTAINS(out, "NOT_FOUND");
    snprintf(args, sizeof args, "upload t3 --source t --neutral '%s/none.exr'", test_tmpdir());
    ASSERT_EQ_INT(client(args, out, sizeof out), 1);
    ASSERT_STR_CONTAINS(out, "none.exr");
    /* A map file without a hemoglobin channel. */
    char mpath[1200];
    snprintf(mpath, sizeof mpath, "%s/melanin_only.exr", test_tmpdir());
    float px[16] = { 0 };
    rig_exr_channel ch = { "melanin", px };
    ASSERT_OK(rig_exr_write(mpath, 4, 4, &ch, 1, 0, &rerr));
    snprintf(args, sizeof args, "upload t3 --source t --neutral '%s'", mpath);
    ASSERT_EQ_INT(client(args, out, sizeof out), 1);
    ASSERT_STR_CONTAINS(out, "hemoglobin");
    ASSERT_EQ_INT(client("upload t3 --neutral x.exr", out, sizeof out), 2);
    ASSERT_STR_CONTAINS(out, "--source SUBJECT is required");
    ASSERT_EQ_INT(client("upload 'a b' --source t --neutral x.exr", out, sizeof out), 2);
    ASSERT_EQ_INT(client("subjects", out, sizeof out), 0);
    if (strstr(out, "t3 ")) test_fail_at(__FILE__, __LINE__, "a refused upload is listed: %s", out);
    stop_server();

    /* Over max_payload (16395 bytes of 1.0 payload + the extension's flags
     * byte): refused by the client before sending (the server
     * would answer LIMIT and close without reading it). */
    start_server((const char *const[]){ "--max-payload", "8192", NULL });
    snprintf(args, sizeof args, "upload t4 --source t --neutral '%s'", neutral_path);
    ASSERT_EQ_INT(client(args, out, sizeof out), 1);
    ASSERT_STR_CONTAINS(out, "a 64x64 map makes a 16396-byte message, over the server's max_payload of 8192 bytes");
    ASSERT_EQ_INT(client("subjects", out, sizeof out), 0);
    if (strstr(out, "t4 ")) test_fail_at(__FILE__, __LINE__, "t4 listed: %s", out);
    stop_server();
}

static int read_file(const char *path, unsigned char **data, size_t *len)
{
    FILE *f = fopen(path, "rb");
    if (!f) return -1;
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    *data = malloc((size_t)n + 1);
    *len = fread(*data, 1, (size_t)n, f);
    fclose(f);
    return *len == (size_t)n ? 0 : -1;
}

/* Issue 14.1: a neutral file with melanin uploads that melanin, so the
 * stored subject is byte for byte what `blush transfer` writes; 14.2: an
 * existing name is refused without --replace (the stored file untouched),
 * replaced with it, and a 1.0-style upload (no flags byte) still replaces. */
static void test_upload_matches_transfer_bytes_and_replace(void)
{
    make_inputs();
    start_server(NULL);
    char out[16384], args[4096], blush[1024], cmd[8192], n7[1200];
    snprintf(n7, sizeof n7, "%s/s7/neutral.exr", test_tmpdir()); /* hemoglobin and melanin */
    snprintf(args, sizeof args, "upload hero --source t --neutral '%s'", n7);
    ASSERT_EQ_INT(client(args, out, sizeof out), 0);
    ASSERT_STR_CONTAINS(out, "melanin of ");
    test_bin_path("blush", blush, sizeof blush);
    snprintf(cmd, sizeof cmd, "'%s' transfer '%s' --neutral '%s' --name hero --out '%s/hero_offline.exr' 2>&1", blush,
             subject_path, n7, test_tmpdir());
    run_ok(cmd);
    char stored[1200], offline[1200];
    snprintf(stored, sizeof stored, "%s/hero.exr", subjects_dir);
    snprintf(offline, sizeof offline, "%s/hero_offline.exr", test_tmpdir());
    unsigned char *a = NULL, *b = NULL;
    size_t na = 0, nb = 0;
    ASSERT_OK(read_file(stored, &a, &na));
    ASSERT_OK(read_file(offline, &b, &nb));
    ASSERT_EQ_INT(na, nb);
    size_t diff = 0;
    for (size_t i = 0; i < na && i < nb; i++) diff += a[i] != b[i];
    if (diff) test_fail_at(__FILE__, __LINE__, "%zu of %zu bytes differ between %s and %s", diff, na, stored, offline);
    free(b);
    /* And the melanin is the character's, not the source's. */
    rig_subject *s = NULL;
    rig_map m7 = { 0 };
    rig_error rerr;
    ASSERT_OK(rig_subject_read(stored, &s, &rerr));
    ASSERT_OK(rig_map_read(n7, "melanin", 0, 0, &m7, &rerr));
    ASSERT(s->melanin != NULL);
    ASSERT_EQ_INT(memcmp(s->melanin, m7.data, sizeof(float) * 64 * 64), 0);
    rig_subject_free(s);
    rig_map_free(&m7);

    /* Same name again: refused, exit 1, with the flag to use; file untouched. */
    snprintf(args, sizeof args, "upload hero --source t --neutral '%s'", neutral_path);
    ASSERT_EQ_INT(client(args, out, sizeof out), 1);
    ASSERT_STR_CONTAINS(out, "subject \"hero\" exists");
    ASSERT_STR_CONTAINS(out, "--replace");
    unsigned char *c2 = NULL;
    size_t nc = 0;
    ASSERT_OK(read_file(stored, &c2, &nc));
    ASSERT(nc == na && memcmp(a, c2, na) == 0);
    free(c2);
    /* --replace: stored anew from C.exr (no melanin: the source's is kept). */
    snprintf(args, sizeof args, "upload hero --source t --neutral '%s' --replace", neutral_path);
    ASSERT_EQ_INT(client(args, out, sizeof out), 0);
    ASSERT_STR_CONTAINS(out, "melanin of t,");
    ASSERT_OK(read_file(stored, &c2, &nc));
    ASSERT(nc != na || memcmp(a, c2, na) != 0);
    free(c2);
    free(a);

    /* A 1.0 client (blush_client_upload: no flags byte) keeps today's meaning: replace. */
    uv_loop_t loop;
    uv_loop_init(&loop);
    int done = 0, status = 1;
    blush_client_config cfg = { .host = "127.0.0.1", .port = port, .reconnect = -1 };
    blush_client *c = NULL;
    blush_client_error err;
    ASSERT_OK(blush_client_create(&loop, &cfg, &c, &err));
    float *px = malloc(sizeof(float) * 64 * 64);
    for (int i = 0; i < 64 * 64; i++) px[i] = 0.05f + 0.0001f * (float)(i % 97);
    struct upctx { int *done, *status; } ux = { &done, &status };
    ASSERT_OK(blush_client_upload(c, "hero", "t", 64, 64, px, on_up_done, &ux, &err));
    uint64_t end = blush_client_now() + 20000000000ull;
    while (!done && blush_client_now() < end) {
        uv_run(&loop, UV_RUN_NOWAIT);
        usleep(1000);
    }
    ASSERT_EQ_INT(done, 1);
    ASSERT_EQ_INT(status, 0);
    /* A melanin value out of range (only a raw client can send one: the
     * CLI's reader refuses it first) is INVALID_VALUE naming the pixel. */
    float *mel = malloc(sizeof(float) * 64 * 64);
    for (int i = 0; i < 64 * 64; i++) mel[i] = 0.1f;
    mel[1 * 64 + 3] = 2.0f;
    blush_client_upload_params p = { "hero_bad", "t", 64, 64, px, mel, 0 };
    done = 0;
    ASSERT_OK(blush_client_upload_ex(c, &p, on_up_done, &ux, &err));
    end = blush_client_now() + 20000000000ull;
    while (!done && blush_client_now() < end) {
        uv_run(&loop, UV_RUN_NOWAIT);
        usleep(1000);
    }
    ASSERT_EQ_INT(done, 1);
    ASSERT_EQ_INT(status, BLUSH_CLIENT_EREMOTE);
    ASSERT_STR_CONTAINS(up_msg, "melanin at (3, 1) is 2; it must be in [0, 1]");
    free(mel);
    blush_client_destroy(c);
    uv_run(&loop, UV_RUN_DEFAULT);
    uv_loop_close(&loop);
    free(px);
    char lst[4096];
    ASSERT_EQ_INT(client("subjects", lst, sizeof lst), 0);
    if (strstr(lst, "hero_bad")) test_fail_at(__FILE__, __LINE__, "a refused upload is listed: %s", lst);
    stop_server();
}

/* The size the client checks is the size the codec encodes. */
static void test_payload_size_matches_codec(void)
{
    float px[6] = { 0.1f, 0.2f, 0.3f, 0.4f, 0.5f, 0.6f };
    wire_msg m = { .type = WIRE_UPLOAD_NEUTRAL, .id = 1 };
    m.u.upload.new_subject = wire_cstr("abc");
    m.u.upload.source_subject = wire_cstr("source_1");
    m.u.upload.width = 3;
    m.u.upload.height = 2;
    m.u.upload.pixels = px;
    uint8_t buf[256];
    size_t len = 0;
    ASSERT_OK(wire_encode(&m, buf, sizeof buf, &len));
    ASSERT_EQ_INT(blush_client_upload_payload_size("abc", "source_1", 3, 2), len - WIRE_HEADER_SIZE);
    ASSERT_EQ_INT(blush_client_upload_payload_size("abc", "s", 0, 2), 0);
    ASSERT_EQ_INT(blush_client_upload_payload_size("abc", "s", 65536, 2), 0);
    ASSERT_EQ_INT(blush_client_upload_payload_size("abc", "s", 65535, 65535), 2 + 3 + 2 + 1 + 4 + 65535ull * 65535ull * 4);

    /* The extension: flags byte, then melanin; decoded back as sent. */
    float mel[6] = { 0.01f, 0.02f, 0.03f, 0.04f, 0.05f, 0.06f };
    m.u.upload.has_flags = 1;
    m.u.upload.flags = WIRE_UPLOAD_REPLACE | WIRE_UPLOAD_MELANIN;
    m.u.upload.melanin = mel;
    ASSERT_OK(wire_encode(&m, buf, sizeof buf, &len));
    blush_client_upload_params p = { "abc", "source_1", 3, 2, px, mel, 1 };
    ASSERT_EQ_INT(blush_client_upload_ex_payload_size(&p), len - WIRE_HEADER_SIZE);
    wire_msg d;
    size_t used = 0;
    ASSERT_EQ_INT(wire_parse(buf, len, 1u << 20, &d, &used), 1);
    ASSERT_EQ_INT(d.u.upload.has_flags, 1);
    ASSERT_EQ_INT(d.u.upload.flags, WIRE_UPLOAD_REPLACE | WIRE_UPLOAD_MELANIN);
    ASSERT(d.u.upload.melanin_raw != NULL);
    float back[6];
    wire_get_f32s(back, d.u.upload.melanin_raw, 6);
    ASSERT_EQ_INT(memcmp(back, mel, sizeof mel), 0);
    /* Announced melanin that is not there is malformed. */
    uint8_t cut[256];
    memcpy(cut, buf, len);
    wire_header h = { (uint32_t)(len - WIRE_HEADER_SIZE - 4), WIRE_UPLOAD_NEUTRAL, 0, 1 };
    wire_header_write(cut, &h);
    ASSERT(wire_parse(cut, len - 4, 1u << 20, &d, &used) < 0);
    /* Without the byte (1.0): has_flags 0. */
    m.u.upload.has_flags = 0;
    ASSERT_OK(wire_encode(&m, buf, sizeof buf, &len));
    ASSERT_EQ_INT(wire_parse(buf, len, 1u << 20, &d, &used), 1);
    ASSERT_EQ_INT(d.u.upload.has_flags, 0);
    p.melanin = NULL;
    ASSERT_EQ_INT(blush_client_upload_ex_payload_size(&p), len - WIRE_HEADER_SIZE + 1);
}

static const test_case cases[] = {
    TEST(test_payload_size_matches_codec),
    TEST(test_upload_then_frame_equals_transfer),
    TEST(test_upload_matches_transfer_bytes_and_replace),
    { 0 },
};

int main(int argc, char **argv) { return test_main(cases, argc, argv); }
