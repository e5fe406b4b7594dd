/* The blush CLI end to end: build, eval, transfer, info on real files, and
 * bad input answered with exit code, a message naming the culprit, and no
 * output file. */
#include <math.h>
#include <stdarg.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "rigref.h"
#include "test.h"
#include "skin.h"

static char *tmp(const char *name)
{
    static char buf[16][512];
    static int k;
    char *b = buf[k++ % 16];
    snprintf(b, 512, "%s/%s", test_tmpdir(), name);
    return b;
}

static int exists(const char *p)
{
    struct stat st;
    return stat(p, &st) == 0;
}

/* Runs blush with args; returns the exit code, stderr+stdout in out. */
static int blush(char *out, size_t outlen, const char *fmt, ...) __attribute__((format(printf, 3, 4)));
static int blush(char *out, size_t outlen, const char *fmt, ...)
{
    char bin[512], args[3000], cmd[4000];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(args, sizeof args, fmt, ap);
    va_end(ap);
    snprintf(cmd, sizeof cmd, "'%s' %s 2>&1", test_bin_path("blush", bin, sizeof bin), args);
    return test_run_cmd(cmd, out, outlen);
}

static void write_map(const char *path, const char *channel, int w, int h, unsigned seed, float base, float amp)
{
    float *m = malloc((size_t)w * h * 4);
    ref_fill_map(m, w, h, seed, base, amp);
    rig_exr_channel ch = { channel, m };
    ASSERT_OK(rig_exr_write(path, w, h, &ch, 1, 0, NULL));
    free(m);
}

static void make_inputs(int w, int h)
{
    float *hn = malloc((size_t)w * h * 4), *cm = malloc((size_t)w * h * 4);
    ref_fill_map(hn, w, h, 1, 0.04f, 0.03f);
    ref_fill_map(cm, w, h, 2, 0.1f, 0.05f);
    rig_exr_channel ch[2] = { { "hemoglobin", hn }, { "melanin", cm } };
    ASSERT_OK(rig_exr_write(tmp("neutral.exr"), w, h, ch, 2, 0, NULL));
    write_map(tmp("anger.exr"), "hemoglobin", w, h, 3, 0.06f, 0.04f);
    write_map(tmp("fear.exr"), "hemoglobin", w, h, 4, 0.02f, 0.02f);
    free(hn);
    free(cm);
}

static void test_build_eval_info_transfer(void)
{
    char out[8192];
    make_inputs(64, 48);
    int rc = blush(out, sizeof out, "build --neutral %s --target anger=%s --target fear=%s --radius 2 --basis-size 16x12 --out %s",
                   tmp("neutral.exr"), tmp("anger.exr"), tmp("fear.exr"), tmp("s.exr"));
    if (rc != 0) test_fail_at(__FILE__, __LINE__, "build failed (%d): %s", rc, out);
    rc = blush(out, sizeof out, "info %s --json", tmp("s.exr"));
    ASSERT_EQ_INT(rc, 0);
    ASSERT_STR_CONTAINS(out, "\"width\":64");
    ASSERT_STR_CONTAINS(out, "\"basis_width\":16");
    ASSERT_STR_CONTAINS(out, "\"name\":\"anger\"");
    ASSERT_STR_CONTAINS(out, "\"subject\":\"s\"");

    rc = blush(out, sizeof out, "eval %s --set anger=0.7 --set fear=0.2 --global-scale 1.1 --out %s --preview %s",
               tmp("s.exr"), tmp("h.exr"), tmp("h.png"));
    if (rc != 0) test_fail_at(__FILE__, __LINE__, "eval failed (%d): %s", rc, out);
    ASSERT(exists(tmp("h.png")));
    /* The CLI writes what the library computes. */
    rig_subject *s = NULL;
    ASSERT_OK(rig_subject_read(tmp("s.exr"), &s, NULL));
    rig_state st;
    rig_state_init(&st);
    st.global_scale = 1.1f;
    ASSERT_OK(rig_state_set(&st, "anger", 0.7f, NULL));
    ASSERT_OK(rig_state_set(&st, "fear", 0.2f, NULL));
    float *h = malloc(64 * 48 * 4);
    ASSERT_OK(rig_eval(s, &st, NULL, h, NULL));
    rig_map m;
    ASSERT_OK(rig_map_read(tmp("h.exr"), "hemoglobin", 0, 1, &m, NULL));
    ASSERT(memcmp(m.data, h, 64 * 48 * 4) == 0);
    rig_map_free(&m);

    /* Albedo: linear RGB through the default skin table, from the subject's melanin. */
    rc = blush(out, sizeof out, "eval %s --set anger=0.7 --set fear=0.2 --global-scale 1.1 --albedo %s --albedo-preview %s",
               tmp("s.exr"), tmp("a.exr"), tmp("a.png"));
    if (rc != 0) test_fail_at(__FILE__, __LINE__, "eval --albedo failed (%d): %s", rc, out);
    ASSERT(exists(tmp("a.png")));
    {
        rig_channel_req req[3] = { { .name = "R" }, { .name = "G" }, { .name = "B" } };
        rig_map a[3];
        ASSERT_OK(rig_exr_read_channels(tmp("a.exr"), req, 3, a, NULL));
        skin_lut *lut = NULL;
        ASSERT_OK(skin_lut_default(&lut, NULL));
        float *rgb = malloc(64 * 48 * 12);
        ASSERT_OK(skin_albedo_eval(lut, s->melanin, h, 64 * 48, rgb));
        for (int i = 0; i < 64 * 48; i++)
            for (int c = 0; c < 3; c++) ASSERT_NEAR(a[c].data[i], rgb[3 * i + c], 0);
        /* More hemoglobin is redder relative to green: the albedo is not a constant. */
        double rmin = 1, rmax = 0;
        for (int i = 0; i < 64 * 48; i++) {
            double r = a[0].data[i] / a[1].data[i];
            rmin = r < rmin ? r : rmin;
            rmax = r > rmax ? r : rmax;
        }
        ASSERT_GT(rmax - rmin, 0.01);
        free(rgb);
        skin_lut_free(lut);
        for (int c = 0; c < 3; c++) rig_map_free(&a[c]);
    }

    rc = blush(out, sizeof out, "eval %s --set fear=1 --size 32x24 --out %s", tmp("s.exr"), tmp("small.exr"));
    ASSERT_EQ_INT(rc, 0);
    ASSERT_OK(rig_map_read(tmp("small.exr"), "hemoglobin", 0, 1, &m, NULL));
    ASSERT_EQ_INT(m.width, 32);
    ASSERT_EQ_INT(m.height, 24);
    rig_map_free(&m);

    /* Transfer onto the subject's own neutral reproduces plain evaluation. */
    rc = blush(out, sizeof out, "transfer %s --neutral %s --out %s", tmp("s.exr"), tmp("neutral.exr"), tmp("t.exr"));
    if (rc != 0) test_fail_at(__FILE__, __LINE__, "transfer failed (%d): %s", rc, out);
    rc = blush(out, sizeof out, "eval %s --set anger=0.7 --set fear=0.2 --global-scale 1.1 --out %s", tmp("t.exr"), tmp("h2.exr"));
    ASSERT_EQ_INT(rc, 0);
    ASSERT_OK(rig_map_read(tmp("h2.exr"), "hemoglobin", 0, 1, &m, NULL));
    for (int i = 0; i < 64 * 48; i++) ASSERT_NEAR(m.data[i], h[i], 1e-6);
    rig_map_free(&m);
    free(h);
    rig_subject_free(s);
}

/* Every refusal: exit code, a message naming the culprit, no output file. */
static void expect_refusal(int want_rc, const char *needle, const char *outfile, const char *args)
{
    char out[8192];
    int rc = blush(out, sizeof out, "%s", args);
    if (rc != want_rc) test_fail_at(__FILE__, __LINE__, "blush %s: exit %d, wanted %d: %s", args, rc, want_rc, out);
    if (!strstr(out, needle)) test_fail_at(__FILE__, __LINE__, "blush %s: message lacks \"%s\": %s", args, needle, out);
    if (strncmp(out, "blush", 5) != 0) test_fail_at(__FILE__, __LINE__, "message does not start with the program name: %s", out);
    if (outfile && exists(outfile)) test_fail_at(__FILE__, __LINE__, "blush %s: wrote %s anyway", args, outfile);
}

static void test_bad_input_refused_without_output(void)
{
    char a[3000];
    make_inputs(32, 24);
    snprintf(a, sizeof a, "build --neutral %s --target anger=%s --radius 2 --out %s", tmp("neutral.exr"), tmp("anger.exr"), tmp("s.exr"));
    char out[4096];
    ASSERT_EQ_INT(blush(out, sizeof out, "%s", a), 0);

    /* NaN in a target */
    float *m = malloc(32 * 24 * 4);
    ref_fill_map(m, 32, 24, 9, 0.05f, 0.02f);
    m[5 * 32 + 7] = NAN;
    rig_exr_channel ch = { "hemoglobin", m };
    ASSERT_OK(rig_exr_write(tmp("nan.exr"), 32, 24, &ch, 1, 0, NULL));
    snprintf(a, sizeof a, "build --neutral %s --target anger=%s --out %s", tmp("neutral.exr"), tmp("nan.exr"), tmp("o1.exr"));
    expect_refusal(1, "NaN at (7, 5)", tmp("o1.exr"), a);
    /* wrong channel name */
    ch.name = "blood";
    m[5 * 32 + 7] = 0.05f;
    ASSERT_OK(rig_exr_write(tmp("blood.exr"), 32, 24, &ch, 1, 0, NULL));
    snprintf(a, sizeof a, "build --neutral %s --target anger=%s --out %s", tmp("neutral.exr"), tmp("blood.exr"), tmp("o2.exr"));
    expect_refusal(1, "no channel \"hemoglobin\"", tmp("o2.exr"), a);
    /* size mismatch */
    write_map(tmp("small.exr"), "hemoglobin", 16, 24, 5, 0.05f, 0.02f);
    snprintf(a, sizeof a, "build --neutral %s --target anger=%s --out %s", tmp("neutral.exr"), tmp("small.exr"), tmp("o3.exr"));
    expect_refusal(1, "16x24", tmp("o3.exr"), a);
    /* truncated file */
    FILE *f = fopen(tmp("trunc.exr"), "wb");
    fputs("v/1\001\002\000\000", f);
    fclose(f);
    snprintf(a, sizeof a, "build --neutral %s --out %s", tmp("trunc.exr"), tmp("o4.exr"));
    expect_refusal(1, "trunc.exr", tmp("o4.exr"), a);
    /* out-of-range weights, unknown basis, bad scale */
    snprintf(a, sizeof a, "eval %s --set anger=1.5 --out %s", tmp("s.exr"), tmp("o5.exr"));
    expect_refusal(2, "anger", tmp("o5.exr"), a);
    snprintf(a, sizeof a, "eval %s --set anger=nan --out %s", tmp("s.exr"), tmp("o5.exr"));
    expect_refusal(2, "anger", tmp("o5.exr"), a);
    snprintf(a, sizeof a, "eval %s --set sadness=0.5 --out %s", tmp("s.exr"), tmp("o6.exr"));
    expect_refusal(1, "no basis \"sadness\"", tmp("o6.exr"), a);
    snprintf(a, sizeof a, "eval %s --global-scale 5 --out %s", tmp("s.exr"), tmp("o7.exr"));
    expect_refusal(2, "--global-scale", tmp("o7.exr"), a);
    snprintf(a, sizeof a, "eval %s --out %s", tmp("neutral.exr"), tmp("o8.exr"));
    expect_refusal(1, "neutral.exr", tmp("o8.exr"), a);
    /* usage errors */
    expect_refusal(2, "--out is required", NULL, "build --neutral x.exr");
    expect_refusal(2, "unknown command", NULL, "frobnicate");
    snprintf(a, sizeof a, "build --neutral %s --target Anger=%s --out %s", tmp("neutral.exr"), tmp("anger.exr"), tmp("o9.exr"));
    expect_refusal(2, "Anger", tmp("o9.exr"), a);
    snprintf(a, sizeof a, "build --neutral %s --basis-size 64x64 --out %s", tmp("neutral.exr"), tmp("o10.exr"));
    expect_refusal(1, "larger than the map", tmp("o10.exr"), a);
    free(m);
}

/* An existing output survives a failed command intact. */
static void test_failed_command_keeps_existing_output(void)
{
    char a[3000], out[4096];
    make_inputs(24, 24);
    snprintf(a, sizeof a, "build --neutral %s --target anger=%s --radius 1 --out %s", tmp("neutral.exr"), tmp("anger.exr"), tmp("s.exr"));
    ASSERT_EQ_INT(blush(out, sizeof out, "%s", a), 0);
    struct stat before, after;
    ASSERT_EQ_INT(stat(tmp("s.exr"), &before), 0);
    snprintf(a, sizeof a, "build --neutral %s --target anger=%s --radius 1 --out %s", tmp("neutral.exr"), tmp("missing.exr"), tmp("s.exr"));
    ASSERT_EQ_INT(blush(out, sizeof out, "%s", a), 1);
    ASSERT_EQ_INT(stat(tmp("s.exr"), &after), 0);
    ASSERT_EQ_INT(before.st_size, after.st_size);
    ASSERT_EQ_INT(before.st_mtime, after.st_mtime);
    rig_subject *s = NULL;
    ASSERT_OK(rig_subject_read(tmp("s.exr"), &s, NULL));
    rig_subject_free(s);
}

static void test_help_and_version(void)
{
    char out[8192];
    ASSERT_EQ_INT(blush(out, sizeof out, "--version"), 0);
    ASSERT_STR_CONTAINS(out, "blush ");
    ASSERT_EQ_INT(blush(out, sizeof out, "--help"), 0);
    const char *cmds[] = { "build", "eval", "transfer", "info", "bench" };
    for (unsigned i = 0; i < 5; i++) {
        char a[64];
        snprintf(a, sizeof a, "%s --help", cmds[i]);
        ASSERT_EQ_INT(blush(out, sizeof out, "%s", a), 0);
        ASSERT_STR_CONTAINS(out, "usage: blush");
    }
    ASSERT_EQ_INT(blush(out, sizeof out, " "), 2);
}

static const test_case cases[] = {
    TEST(test_build_eval_info_transfer),
    TEST(test_bad_input_refused_without_output),
    TEST(test_failed_command_keeps_existing_output),
    TEST(test_help_and_version),
    { 0 },
};

int main(int argc, char **argv) { return test_main(cases, argc, argv); }
