/* The renderer's EGL setup, laziness and UV-space mode: the GPU's
 * hemoglobin (and albedo) against the CPU evaluator, texel for texel.
 * Runs on llvmpipe in CI (no GPU needed). */
#include "test.h"

#include "rnd.h"
#include "rig.h"

/* A small non-square subject whose basis size does not divide the map, so
 * the bilinear upsampling's texel-centre alignment is really exercised. */
static rig_subject *make_subject(int W, int H, int bw, int bh)
{
    rig_map n = { 0 }, m = { 0 }, t[4] = { { 0 } };
    rig_error err;
    ASSERT_OK(rig_map_alloc(&n, W, H, &err));
    ASSERT_OK(rig_map_alloc(&m, W, H, &err));
    for (int k = 0; k < 4; k++) ASSERT_OK(rig_map_alloc(&t[k], W, H, &err));
    uint32_t seed = 12345;
    for (int y = 0; y < H; y++)
        for (int x = 0; x < W; x++) {
            seed = seed * 1664525u + 1013904223u;
            float noise = (float)(seed >> 8) / 16777216.0f - 0.5f;
            float u = (float)x / W, v = (float)y / H;
            float hn = 0.06f + 0.03f * sinf(6.0f * u) * cosf(4.0f * v) + 0.01f * noise;
            size_t i = (size_t)y * W + x;
            n.data[i] = hn;
            m.data[i] = 0.05f + 0.04f * u;
            float cheek = expf(-((u - 0.3f) * (u - 0.3f) + (v - 0.5f) * (v - 0.5f)) / 0.02f);
            t[0].data[i] = hn * 1.4f + 0.04f * cheek;             /* anger: flush */
            t[1].data[i] = hn * 0.7f;                             /* fear: pallor */
            t[2].data[i] = hn + 0.02f * cheek + 0.005f * noise;   /* happiness */
            t[3].data[i] = hn * (1.0f + 0.5f * u);                /* exercise */
        }
    rig_target tg[4] = { { "anger", &t[0] }, { "fear", &t[1] }, { "happiness", &t[2] }, { "exercise", &t[3] } };
    rig_build_params bp = { .basis_width = bw, .basis_height = bh, .name = "uvtest" };
    rig_subject *s = NULL;
    int rc = rig_subject_build(&n, &m, tg, 4, &bp, NULL, &s, &err);
    if (rc < 0) test_fail_at(__FILE__, __LINE__, "build: %s", err.msg);
    rig_map_free(&n);
    rig_map_free(&m);
    for (int k = 0; k < 4; k++) rig_map_free(&t[k]);
    return s;
}

static rnd_renderer *make_renderer(int eager)
{
    rnd_options o = { .eager = eager, .quiet = 1, .no_frame_cache = 1 };
    rnd_renderer *r = NULL;
    char err[512] = "";
    int rc = rnd_renderer_create(&o, &r, err, sizeof err);
    if (rc < 0) test_fail_at(__FILE__, __LINE__, "renderer: %s", err);
    return r;
}

static void test_egl_context(void)
{
    rnd_renderer *r = make_renderer(1);
    ASSERT(strlen(rnd_renderer_platform(r)) > 0);
    ASSERT(strlen(rnd_renderer_gl_renderer(r)) > 0);
    ASSERT(strlen(rnd_renderer_gl_version(r)) > 0);
    rnd_stats st;
    rnd_renderer_stats(r, &st);
    ASSERT_EQ_INT(st.gl_initialized, 1);
    ASSERT_EQ_INT(st.gl_draws, 0);
    ASSERT_EQ_INT(st.frames_rendered, 0);
    rnd_renderer_destroy(r);
}

static void test_forced_surfaceless(void)
{
    rnd_options o = { .platform = RND_PLATFORM_SURFACELESS, .eager = 1, .quiet = 1 };
    rnd_renderer *r = NULL;
    char err[512] = "";
    int rc = rnd_renderer_create(&o, &r, err, sizeof err);
    if (rc < 0) test_fail_at(__FILE__, __LINE__, "surfaceless: %s", err);
    ASSERT_STR_CONTAINS(rnd_renderer_platform(r), "surfaceless");
    rnd_renderer_destroy(r);
}

static char logged[1024];
static void log_cb(void *ud, const char *l)
{
    (void)ud;
    snprintf(logged, sizeof logged, "%s", l);
}

static void test_log_line(void)
{
    rnd_options o = { .eager = 1, .log = log_cb };
    rnd_renderer *r = NULL;
    char err[512] = "";
    ASSERT_OK(rnd_renderer_create(&o, &r, err, sizeof err));
    ASSERT_STR_CONTAINS(logged, "GL_RENDERER");
    ASSERT_STR_CONTAINS(logged, rnd_renderer_gl_renderer(r));
    rnd_renderer_destroy(r);
}

static void test_lazy_no_gl(void)
{
    /* No render call: no context, no draws (the "no subscriber" case). */
    rnd_renderer *r = make_renderer(0);
    rnd_stats st;
    rnd_renderer_stats(r, &st);
    ASSERT_EQ_INT(st.gl_initialized, 0);
    ASSERT_EQ_INT(st.gl_draws, 0);
    ASSERT_STR_EQ(rnd_renderer_gl_renderer(r), "");
    rnd_renderer_destroy(r);
}

static double max_diff(const float *a, const float *b, size_t n, size_t *at)
{
    double m = 0;
    for (size_t i = 0; i < n; i++) {
        double d = fabs((double)a[i] - (double)b[i]);
        if (!(d <= m)) {
            m = d;
            if (at) *at = i;
        }
    }
    return m;
}

static void compare_state(rnd_renderer *r, const rig_subject *s, const rig_state *st)
{
    size_t n = (size_t)s->width * s->height;
    float *cpu = malloc(n * sizeof *cpu), *gpu = malloc(n * sizeof *gpu);
    rig_error rerr;
    char err[512] = "";
    ASSERT_OK(rig_eval(s, st, NULL, cpu, &rerr));
    int rc = rnd_render_uv(r, s, st, RND_UV_HEMOGLOBIN, gpu, err, sizeof err);
    if (rc < 0) test_fail_at(__FILE__, __LINE__, "render_uv: %s", err);
    size_t at = 0;
    double d = max_diff(cpu, gpu, n, &at);
    if (!(d <= 1e-4))
        test_fail_at(__FILE__, __LINE__, "GPU vs CPU hemoglobin differ by %.3g at (%zu, %zu): %.7g vs %.7g", d,
                     at % s->width, at / s->width, gpu[at], cpu[at]);
    /* The test must be able to fail: the state really changed the map. */
    double change = max_diff(cpu, s->neutral, n, NULL);
    if (st->n > 0 || st->global_scale != 1.0f) ASSERT_GT(change, 1e-3);
    free(cpu);
    free(gpu);
}

static void test_uv_hemoglobin_matches_cpu(void)
{
    rig_subject *s = make_subject(200, 152, 48, 36);
    rnd_renderer *r = make_renderer(0);
    rig_state st;
    rig_error rerr;
    rig_state_init(&st);
    ASSERT_OK(rig_state_set(&st, "anger", 0.6f, &rerr));
    ASSERT_OK(rig_state_set(&st, "happiness", 0.3f, &rerr));
    st.global_scale = 1.2f;
    compare_state(r, s, &st);
    /* Σ w > 1: normalised on both paths. */
    rig_state_init(&st);
    ASSERT_OK(rig_state_set(&st, "anger", 1.0f, &rerr));
    ASSERT_OK(rig_state_set(&st, "fear", 0.9f, &rerr));
    ASSERT_OK(rig_state_set(&st, "exercise", 0.7f, &rerr));
    compare_state(r, s, &st);
    /* Global scale only. */
    rig_state_init(&st);
    st.global_scale = 0.81f;
    compare_state(r, s, &st);
    rnd_renderer_forget_subject(r, s);
    rnd_renderer_destroy(r);
    rig_subject_free(s);
}

static void test_uv_full_basis_and_bands(void)
{
    /* Basis at full resolution (no upsampling) and a map tall enough to be
     * rendered in more than one band would need 16M texels; instead check
     * a full-size basis, and a 1-row-tall basis (clamp-to-edge rows). */
    rig_subject *s = make_subject(96, 80, -1, -1);
    rnd_renderer *r = make_renderer(0);
    rig_state st;
    rig_error rerr;
    rig_state_init(&st);
    ASSERT_OK(rig_state_set(&st, "fear", 0.8f, &rerr));
    compare_state(r, s, &st);
    rnd_renderer_destroy(r);
    rig_subject_free(s);
    s = make_subject(97, 61, 13, 1);
    r = make_renderer(0);
    compare_state(r, s, &st);
    rnd_renderer_destroy(r);
    rig_subject_free(s);
}

static void test_uv_neutral_is_exact(void)
{
    rig_subject *s = make_subject(128, 128, 32, 32);
    rnd_renderer *r = make_renderer(0);
    size_t n = (size_t)s->width * s->height;
    float *gpu = malloc(n * sizeof *gpu);
    char err[512] = "";
    ASSERT_OK(rnd_render_uv(r, s, NULL, RND_UV_HEMOGLOBIN, gpu, err, sizeof err));
    for (size_t i = 0; i < n; i++)
        if (gpu[i] != s->neutral[i])
            test_fail_at(__FILE__, __LINE__, "neutral texel %zu: %.9g != %.9g", i, gpu[i], s->neutral[i]);
    free(gpu);
    rnd_renderer_destroy(r);
    rig_subject_free(s);
}

static void test_uv_refuses_bad_state(void)
{
    rig_subject *s = make_subject(64, 64, 16, 16);
    rnd_renderer *r = make_renderer(0);
    float *out = malloc(64 * 64 * sizeof *out);
    rig_state st;
    rig_error rerr;
    char err[512] = "";
    rig_state_init(&st);
    ASSERT_OK(rig_state_set(&st, "surprise", 0.5f, &rerr)); /* the subject lacks it */
    ASSERT(rnd_render_uv(r, s, &st, RND_UV_HEMOGLOBIN, out, err, sizeof err) < 0);
    ASSERT_STR_CONTAINS(err, "surprise");
    rig_state_init(&st);
    st.global_scale = 9.0f;
    ASSERT(rnd_render_uv(r, s, &st, RND_UV_HEMOGLOBIN, out, err, sizeof err) < 0);
    /* Refused before any GL work. */
    rnd_stats stt;
    rnd_renderer_stats(r, &stt);
    ASSERT_EQ_INT(stt.gl_initialized, 0);
    free(out);
    rnd_renderer_destroy(r);
    rig_subject_free(s);
}

static void test_uv_albedo_matches_cpu(void)
{
    /* The LUT texture sampled by GL_LINEAR at the cube-root coordinates
     * against skin_lut_sample on the CPU's hemoglobin. The hardware keeps
     * few fractional bits of the filter weight (8 on most GPUs), so the
     * tolerance is a LUT step times 2^-8 (relative), not float rounding. */
    rig_subject *s = make_subject(96, 64, 24, 16);
    rnd_renderer *r = make_renderer(0);
    rig_state st;
    rig_error rerr;
    char err[512] = "";
    rig_state_init(&st);
    ASSERT_OK(rig_state_set(&st, "anger", 0.7f, &rerr));
    size_t n = (size_t)s->width * s->height;
    float *h = malloc(n * sizeof *h), *cpu = malloc(3 * n * sizeof *cpu), *gpu = malloc(3 * n * sizeof *gpu);
    ASSERT_OK(rig_eval(s, &st, NULL, h, &rerr));
    skin_lut *lut = NULL;
    ASSERT_OK(skin_lut_default(&lut, &rerr));
    ASSERT_OK(skin_albedo_eval(lut, s->melanin, h, n, cpu));
    int rc = rnd_render_uv(r, s, &st, RND_UV_ALBEDO, gpu, err, sizeof err);
    if (rc < 0) test_fail_at(__FILE__, __LINE__, "%s", err);
    double d = 0, lo = 1, hi = 0;
    for (size_t i = 0; i < 3 * n; i++) {
        d = fmax(d, fabs(cpu[i] - gpu[i]));
        lo = fmin(lo, cpu[i]);
        hi = fmax(hi, cpu[i]);
    }
    fprintf(stderr, "  albedo max |GPU - CPU| = %.3g (values %.3f..%.3f)\n", d, lo, hi);
    ASSERT_LT(d, 2e-3);
    ASSERT_GT(hi - lo, 0.01);
    skin_lut_free(lut);
    free(h);
    free(cpu);
    free(gpu);
    rnd_renderer_destroy(r);
    rig_subject_free(s);
}

static void test_other_thread_refused(void);

static const test_case cases[] = {
    TEST(test_egl_context),
    TEST(test_forced_surfaceless),
    TEST(test_log_line),
    TEST(test_lazy_no_gl),
    TEST(test_uv_hemoglobin_matches_cpu),
    TEST(test_uv_full_basis_and_bands),
    TEST(test_uv_neutral_is_exact),
    TEST(test_uv_refuses_bad_state),
    TEST(test_uv_albedo_matches_cpu),
    TEST(test_other_thread_refused),
    { 0 },
};

#include <pthread.h>
static rnd_renderer *thr_r;
static int thr_rc;
static void *thr_main(void *arg)
{
    (void)arg;
    char err[256] = "";
    thr_rc = rnd_renderer_init_gl(thr_r, err, sizeof err);
    return NULL;
}

static void test_other_thread_refused(void)
{
    rnd_renderer *r = make_renderer(1);
    thr_r = r;
    pthread_t t;
    pthread_create(&t, NULL, thr_main, NULL);
    pthread_join(t, NULL);
    ASSERT_EQ_INT(thr_rc, RIG_EINVAL);
    rnd_renderer_destroy(r);
}

int main(int argc, char **argv) { return test_main(cases, argc, argv); }
