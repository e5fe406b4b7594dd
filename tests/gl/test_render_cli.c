/* `blush render` in-process: the UV-space map against `blush eval`, frame
 * output, usage errors. */
#include "test.h"

#include <sys/stat.h>

#include "cli.h"
#include "rig.h"

static const char *write_subject(void)
{
    static char path[600];
    int W = 80, H = 64;
    rig_map n = { 0 }, m = { 0 }, t = { 0 };
    rig_error err;
    ASSERT_OK(rig_map_alloc(&n, W, H, &err));
    ASSERT_OK(rig_map_alloc(&m, W, H, &err));
    ASSERT_OK(rig_map_alloc(&t, W, H, &err));
    for (int i = 0; i < W * H; i++) {
        n.data[i] = 0.04f + 0.02f * sinf(0.1f * (float)(i % W)) + 0.001f * (float)(i % 7);
        m.data[i] = 0.03f;
        t.data[i] = n.data[i] * (1.3f + 0.3f * cosf(0.05f * (float)(i / W)));
    }
    rig_target tg = { "anger", &t };
    rig_build_params bp = { .basis_width = 20, .basis_height = 16, .name = "clitest" };
    rig_subject *s = NULL;
    if (rig_subject_build(&n, &m, &tg, 1, &bp, NULL, &s, &err) < 0) test_fail_at(__FILE__, __LINE__, "%s", err.msg);
    snprintf(path, sizeof path, "%s/s.exr", test_tmpdir());
    if (rig_subject_write(path, s, &err) < 0) test_fail_at(__FILE__, __LINE__, "%s", err.msg);
    rig_subject_free(s);
    rig_map_free(&n);
    rig_map_free(&m);
    rig_map_free(&t);
    return path;
}

static int run(int argc, char **argv, int (*fn)(int, char **)) { return fn(argc, argv); }

static void test_uv_mode_matches_eval(void)
{
    const char *s = write_subject();
    char gpu[600], cpu[600];
    snprintf(gpu, sizeof gpu, "%s/gpu.exr", test_tmpdir());
    snprintf(cpu, sizeof cpu, "%s/cpu.exr", test_tmpdir());
    char *a1[] = { "render", (char *)s, "--uv", "hemoglobin", "--set", "anger=0.7", "--global-scale", "1.1",
                   "--out", gpu };
    ASSERT_EQ_INT(run(10, a1, cli_render_main), CLI_OK);
    char *a2[] = { "eval", (char *)s, "--set", "anger=0.7", "--global-scale", "1.1", "--out", cpu };
    ASSERT_EQ_INT(run(8, a2, cli_eval_main), CLI_OK);
    rig_map g = { 0 }, c = { 0 };
    rig_error err;
    ASSERT_OK(rig_map_read(gpu, "hemoglobin", 0, 0, &g, &err));
    ASSERT_OK(rig_map_read(cpu, "hemoglobin", 0, 0, &c, &err));
    ASSERT_EQ_INT(g.width, c.width);
    ASSERT_EQ_INT(g.height, c.height);
    double d = 0;
    for (int i = 0; i < g.width * g.height; i++) d = fmax(d, fabs(g.data[i] - c.data[i]));
    ASSERT_LT(d, 1e-4);
    rig_map_free(&g);
    rig_map_free(&c);
}

static void test_frame_png_and_exr(void)
{
    const char *s = write_subject();
    char png[600], exr[600];
    snprintf(png, sizeof png, "%s/f.png", test_tmpdir());
    snprintf(exr, sizeof exr, "%s/f.exr", test_tmpdir());
    char *a1[] = { "render", (char *)s, "--size", "96x64", "--set", "anger=0.8", "--no-sss", "--out", png };
    ASSERT_EQ_INT(run(9, a1, cli_render_main), CLI_OK);
    struct stat st;
    ASSERT_EQ_INT(stat(png, &st), 0);
    ASSERT_GT(st.st_size, 500);
    char *a2[] = { "render", (char *)s, "--size", "64x48", "--yaw", "30", "--out", exr };
    ASSERT_EQ_INT(run(8, a2, cli_render_main), CLI_OK);
    rig_map r = { 0 };
    rig_error err;
    ASSERT_OK(rig_map_read(exr, "R", 0, 0, &r, &err));
    ASSERT_EQ_INT(r.width, 64);
    ASSERT_EQ_INT(r.height, 48);
    rig_map_free(&r);
}

static void test_usage_errors(void)
{
    const char *s = write_subject();
    char out[600];
    snprintf(out, sizeof out, "%s/x.png", test_tmpdir());
    char *a1[] = { "render", (char *)s };
    ASSERT_EQ_INT(run(2, a1, cli_render_main), CLI_USAGE);
    char *a2[] = { "render", (char *)s, "--heads", "9", "--out", out };
    ASSERT_EQ_INT(run(6, a2, cli_render_main), CLI_USAGE);
    char *a3[] = { "render", (char *)s, "--out", "x.tiff" };
    ASSERT_EQ_INT(run(4, a3, cli_render_main), CLI_USAGE);
    char *a4[] = { "render", (char *)s, "--uv", "hemoglobin", "--size", "8x8", "--out", out };
    ASSERT_EQ_INT(run(8, a4, cli_render_main), CLI_USAGE);
    /* A basis the subject lacks: a failure naming it, not a crash. */
    char *a5[] = { "render", (char *)s, "--set", "fear=0.5", "--size", "16x16", "--out", out };
    ASSERT_EQ_INT(run(8, a5, cli_render_main), CLI_FAIL);
}

static const test_case cases[] = {
    TEST(test_uv_mode_matches_eval),
    TEST(test_frame_png_and_exr),
    TEST(test_usage_errors),
    { 0 },
};

int main(int argc, char **argv) { return test_main(cases, argc, argv); }
