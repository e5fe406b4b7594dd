/* Local statistics (MODEL.md section 1) and resampling against brute force. */
#include <math.h>
#include <pthread.h>
#include <string.h>
#include <stdlib.h>

#include "rigref.h"
#include "test.h"

static void check_stats(int w, int h, int r, float base, float amp, double tol_mu, double tol_sigma)
{
    size_t n = (size_t)w * h;
    float *m = malloc(n * 4), *mu = malloc(n * 4), *sg = malloc(n * 4);
    double *rmu = malloc(n * 8), *rsg = malloc(n * 8);
    ref_fill_map(m, w, h, (unsigned)(w * 31 + h + r), base, amp);
    rig_pool *pool = NULL;
    ASSERT_OK(rig_pool_create(2, &pool, NULL));
    rig_error err;
    int rc = rig_local_stats(m, w, h, r, pool, mu, sg, &err);
    if (rc < 0) test_fail_at(__FILE__, __LINE__, "rig_local_stats: %s", err.msg);
    ref_local_stats(m, w, h, r, rmu, rsg);
    double emu = 0, esg = 0;
    for (size_t i = 0; i < n; i++) {
        emu = fmax(emu, fabs(mu[i] - rmu[i]));
        esg = fmax(esg, fabs(sg[i] - rsg[i]));
    }
    if (emu > tol_mu || esg > tol_sigma)
        test_fail_at(__FILE__, __LINE__, "%dx%d r=%d base=%g amp=%g: max |mu err| %.3g (tol %.3g), max |sigma err| %.3g (tol %.3g)",
                     w, h, r, base, amp, emu, tol_mu, esg, tol_sigma);
    rig_pool_destroy(pool);
    free(m); free(mu); free(sg); free(rmu); free(rsg);
}

static void test_stats_nonsquare(void)
{
    check_stats(53, 31, 1, 0.05f, 0.02f, 1e-7, 1e-6);
    check_stats(53, 31, 3, 0.05f, 0.02f, 1e-7, 1e-6);
    check_stats(31, 53, 7, 0.05f, 0.02f, 1e-7, 1e-6);
    check_stats(64, 40, 12, 0.1f, 0.05f, 1e-7, 1e-6);
}

static void test_stats_radius_beyond_image(void)
{
    check_stats(20, 13, 20, 0.05f, 0.02f, 1e-7, 1e-6);
    check_stats(20, 13, 64, 0.05f, 0.02f, 1e-7, 1e-6);
    check_stats(9, 9, 1000, 0.05f, 0.02f, 1e-7, 1e-6);
}

static void test_stats_degenerate_shapes(void)
{
    check_stats(1, 1, 1, 0.05f, 0.02f, 1e-7, 1e-7);
    check_stats(1, 1, 5, 0.05f, 0.02f, 1e-7, 1e-7);
    check_stats(1, 40, 3, 0.05f, 0.02f, 1e-7, 1e-6);
    check_stats(40, 1, 3, 0.05f, 0.02f, 1e-7, 1e-6);
    check_stats(200, 1, 17, 0.05f, 0.02f, 1e-7, 1e-6);
}

/* A large offset with a tiny variance: float E[M^2] - E[M]^2 would give
 * garbage here (sigma ~ 1e-6 under a mean of 0.9). */
static void test_stats_cancellation(void)
{
    check_stats(48, 48, 4, 0.9f, 2e-6f, 1e-7, 2e-8);
}

/* Radii inside the guard band share one transform size, radii past it
 * widen the padding; both must stay exact. 160 = band of a 160-wide map is
 * 10, so r = 9, 10 (inside), 11 and 40 (outside). The mean-only call goes
 * through the one-sum path. */
static void test_stats_guard_band_edges(void)
{
    check_stats(160, 90, 9, 0.05f, 0.02f, 1e-7, 1e-6);
    check_stats(160, 90, 10, 0.05f, 0.02f, 1e-7, 1e-6);
    check_stats(160, 90, 11, 0.05f, 0.02f, 1e-7, 1e-6);
    check_stats(160, 90, 40, 0.05f, 0.02f, 1e-7, 1e-6);
    int w = 160, h = 90, r = 12;
    float *m = malloc(w * h * 4), *mu = malloc(w * h * 4);
    double *rmu = malloc(w * h * 8), *rsg = malloc(w * h * 8);
    ref_fill_map(m, w, h, 77, 0.05f, 0.02f);
    ASSERT_OK(rig_local_stats(m, w, h, r, NULL, mu, NULL, NULL));
    ref_local_stats(m, w, h, r, rmu, rsg);
    for (int i = 0; i < w * h; i++) ASSERT_NEAR(mu[i], rmu[i], 1e-7);
    free(m); free(mu); free(rmu); free(rsg);
}

/* Two threads share the cached plan: one gets its buffers, the other a
 * private pair; both results must equal a single-threaded run. Then the
 * cache is dropped and rebuilt without huge pages. */
typedef struct stats_thread_arg {
    const float *m;
    int w, h, r;
    float *mu, *sg;
    int rc;
} stats_thread_arg;

static void *stats_thread(void *v)
{
    stats_thread_arg *a = v;
    for (int k = 0; k < 4 && a->rc == 0; k++) a->rc = rig_local_stats(a->m, a->w, a->h, a->r, NULL, a->mu, a->sg, NULL);
    return NULL;
}

static void test_stats_concurrent_callers_and_trim(void)
{
    int w = 300, h = 200, r = 9;
    size_t n = (size_t)w * h;
    float *m = malloc(n * 4), *mu0 = malloc(n * 4), *sg0 = malloc(n * 4);
    float *mu[2] = { malloc(n * 4), malloc(n * 4) }, *sg[2] = { malloc(n * 4), malloc(n * 4) };
    ref_fill_map(m, w, h, 11, 0.2f, 0.05f);
    ASSERT_OK(rig_local_stats(m, w, h, r, NULL, mu0, sg0, NULL));
    pthread_t t[2];
    stats_thread_arg a[2];
    for (int i = 0; i < 2; i++) {
        a[i] = (stats_thread_arg){ m, w, h, r, mu[i], sg[i], 0 };
        ASSERT_EQ_INT(pthread_create(&t[i], NULL, stats_thread, &a[i]), 0);
    }
    for (int i = 0; i < 2; i++) {
        pthread_join(t[i], NULL);
        ASSERT_OK(a[i].rc);
        ASSERT_EQ_INT(memcmp(mu[i], mu0, n * 4), 0);
        ASSERT_EQ_INT(memcmp(sg[i], sg0, n * 4), 0);
    }
    int hp = rig_huge_pages();
    rig_local_stats_trim();
    rig_set_huge_pages(0);
    ASSERT_OK(rig_local_stats(m, w, h, r, NULL, mu[0], sg[0], NULL));
    ASSERT_EQ_INT(memcmp(mu[0], mu0, n * 4), 0);
    ASSERT_EQ_INT(memcmp(sg[0], sg0, n * 4), 0);
    rig_set_huge_pages(hp);
    free(m); free(mu0); free(sg0);
    for (int i = 0; i < 2; i++) { free(mu[i]); free(sg[i]); }
}

static void test_stats_constant_map_zero_sigma(void)
{
    int w = 37, h = 23;
    float *m = malloc(w * h * 4), *mu = malloc(w * h * 4), *sg = malloc(w * h * 4);
    for (int i = 0; i < w * h; i++) m[i] = 0.123f;
    ASSERT_OK(rig_local_stats(m, w, h, 5, NULL, mu, sg, NULL));
    for (int i = 0; i < w * h; i++) {
        ASSERT_NEAR(mu[i], 0.123f, 1e-8);
        ASSERT(sg[i] >= 0 && sg[i] < 1e-8);
    }
    free(m); free(mu); free(sg);
}

static void test_stats_bad_arguments(void)
{
    float m[4] = { 0 }, mu[4], sg[4];
    rig_error err;
    ASSERT_EQ_INT(rig_local_stats(m, 2, 2, 0, NULL, mu, sg, &err), RIG_EINVAL);
    ASSERT_STR_CONTAINS(err.msg, "radius");
    ASSERT_EQ_INT(rig_local_stats(m, 0, 2, 1, NULL, mu, sg, &err), RIG_EINVAL);
}

static void test_default_radius(void)
{
    ASSERT_EQ_INT(rig_default_radius(2048), 32);
    ASSERT_EQ_INT(rig_default_radius(1000), 16);
    ASSERT_EQ_INT(rig_default_radius(10), 1);
    ASSERT_EQ_INT(rig_default_radius(1), 1);
}

static void check_area(int sw, int sh, int dw, int dh)
{
    float *src = malloc((size_t)sw * sh * 4), *dst = malloc((size_t)dw * dh * 4);
    double *s2 = malloc((size_t)sw * sh * 8), *ref = malloc((size_t)dw * dh * 8);
    ref_fill_map(src, sw, sh, 5, 0.1f, 0.1f);
    for (int i = 0; i < sw * sh; i++) s2[i] = src[i];
    ASSERT_OK(rig_resample_area(src, sw, sh, dst, dw, dh));
    ref_area(s2, sw, sh, ref, dw, dh);
    for (int i = 0; i < dw * dh; i++) ASSERT_NEAR(dst[i], ref[i], 1e-6);
    free(src); free(dst); free(s2); free(ref);
}

static void test_area_fractional_coverage(void)
{
    check_area(64, 64, 16, 16);  /* integer ratio */
    check_area(37, 23, 10, 7);   /* fractional both ways */
    check_area(100, 3, 7, 1);
    check_area(5, 5, 5, 5);      /* identity */
    check_area(1, 9, 1, 4);
}

static void test_area_preserves_mean(void)
{
    int sw = 97, sh = 61, dw = 13, dh = 11;
    float *src = malloc(sw * sh * 4), *dst = malloc(dw * dh * 4);
    ref_fill_map(src, sw, sh, 9, 0.0f, 1.0f);
    ASSERT_OK(rig_resample_area(src, sw, sh, dst, dw, dh));
    double a = 0, b = 0;
    for (int i = 0; i < sw * sh; i++) a += src[i];
    for (int i = 0; i < dw * dh; i++) b += dst[i];
    ASSERT_NEAR(a / (sw * sh), b / (dw * dh), 1e-6);
    free(src); free(dst);
}

static void test_bilinear_matches_gl_convention(void)
{
    int bw = 7, bh = 5, W = 29, H = 17;
    float *tex = malloc(bw * bh * 4), *out = malloc(W * H * 4);
    ref_fill_map(tex, bw, bh, 3, 0.0f, 1.0f);
    ASSERT_OK(rig_resample_bilinear(tex, bw, bh, out, W, H));
    for (int y = 0; y < H; y++)
        for (int x = 0; x < W; x++) {
            /* Two float ulps of the value: the reference is in double. */
            double ref = ref_bilinear(tex, bw, bh, W, H, x, y);
            ASSERT_NEAR(out[y * W + x], ref, 2.4e-7 * fmax(1.0, fabs(ref)));
        }
    free(tex); free(out);
}


/* The one resampling rule: shrink by area, grow bilinear, mixed = area on the
 * shrinking axis first, then bilinear; checked against the double-precision
 * references, not against the two primitives it is built from. */
static void test_resample_rule(void)
{
    int sw = 23, sh = 19;
    float *src = malloc(sw * sh * 4);
    double *s2 = malloc(sw * sh * 8);
    ref_fill_map(src, sw, sh, 4, 0.0f, 1.0f);
    for (int i = 0; i < sw * sh; i++) s2[i] = src[i];
    float *out = malloc(64 * 64 * 4);
    ASSERT_OK(rig_resample(src, sw, sh, out, sw, sh));
    for (int i = 0; i < sw * sh; i++) ASSERT_TRUE(out[i] == src[i]);
    double *ref = malloc(64 * 64 * 8);
    ASSERT_OK(rig_resample(src, sw, sh, out, 7, 5));
    ref_area(s2, sw, sh, ref, 7, 5);
    for (int i = 0; i < 7 * 5; i++) ASSERT_NEAR(out[i], ref[i], 1e-6);
    ASSERT_OK(rig_resample(src, sw, sh, out, 41, 37));
    for (int y = 0; y < 37; y++)
        for (int x = 0; x < 41; x++) ASSERT_NEAR(out[y * 41 + x], ref_bilinear(src, sw, sh, 41, 37, x, y), 1e-6);
    /* 23x19 -> 11x40: x shrinks to 11 by area (height kept), then y grows to 40. */
    double *mid = malloc(11 * sh * 8);
    ref_area(s2, sw, sh, mid, 11, sh);
    float *midf = malloc(11 * sh * 4);
    for (int i = 0; i < 11 * sh; i++) midf[i] = (float)mid[i];
    ASSERT_OK(rig_resample(src, sw, sh, out, 11, 40));
    for (int y = 0; y < 40; y++)
        for (int x = 0; x < 11; x++) ASSERT_NEAR(out[y * 11 + x], ref_bilinear(midf, 11, sh, 11, 40, x, y), 1e-5);
    ASSERT_TRUE(rig_resample(src, 0, sh, out, 4, 4) == RIG_EINVAL);
    free(src); free(s2); free(out); free(ref); free(mid); free(midf);
}


/* One camera rule for every door: the bounds are inclusive, 0 distance is
 * "fit", and the message names the value that was refused. */
static void test_camera_rule(void)
{
    char msg[200] = "";
    ASSERT_EQ_INT(rig_camera_check(0, 0, 0, msg, sizeof msg), 0);
    ASSERT_EQ_INT(rig_camera_check(-360, 89, 100, msg, sizeof msg), 0);
    ASSERT_EQ_INT(rig_camera_check(360.5, 0, 1, msg, sizeof msg), RIG_ERANGE);
    ASSERT_TRUE(strstr(msg, "yaw 360.5") != NULL);
    ASSERT_EQ_INT(rig_camera_check(0, -89.01, 1, msg, sizeof msg), RIG_ERANGE);
    ASSERT_EQ_INT(rig_camera_check(0, 0, -0.01, msg, sizeof msg), RIG_ERANGE);
    ASSERT_EQ_INT(rig_camera_check(0, 0, 100.5, msg, sizeof msg), RIG_ERANGE);
    ASSERT_TRUE(strstr(msg, "distance 100.5") != NULL);
    ASSERT_EQ_INT(rig_camera_check(NAN, 0, 1, NULL, 0), RIG_ERANGE);
    ASSERT_EQ_INT(rig_camera_check(0, INFINITY, 1, NULL, 0), RIG_ERANGE);
}

static void run_count(void *ctx, int begin, int end)
{
    int *hits = ctx;
    for (int i = begin; i < end; i++) __atomic_fetch_add(&hits[i], 1, __ATOMIC_RELAXED);
}

static void test_pool_runs_every_index_once(void)
{
    rig_pool *pool;
    ASSERT_OK(rig_pool_create(3, &pool, NULL));
    int hits[1000] = { 0 };
    rig_pool_run(pool, 1000, 7, run_count, hits);
    for (int i = 0; i < 1000; i++) ASSERT_EQ_INT(hits[i], 1);
    rig_pool_run(NULL, 1000, 7, run_count, hits);
    for (int i = 0; i < 1000; i++) ASSERT_EQ_INT(hits[i], 2);
    rig_pool_destroy(pool);
}

static const test_case cases[] = {
    TEST(test_stats_nonsquare),
    TEST(test_stats_radius_beyond_image),
    TEST(test_stats_degenerate_shapes),
    TEST(test_stats_cancellation),
    TEST(test_stats_guard_band_edges),
    TEST(test_stats_concurrent_callers_and_trim),
    TEST(test_stats_constant_map_zero_sigma),
    TEST(test_stats_bad_arguments),
    TEST(test_default_radius),
    TEST(test_area_fractional_coverage),
    TEST(test_area_preserves_mean),
    TEST(test_bilinear_matches_gl_convention),
    TEST(test_resample_rule),
    TEST(test_camera_rule),
    TEST(test_pool_runs_every_index_once),
    { 0 },
};

int main(int argc, char **argv) { return test_main(cases, argc, argv); }
