/* Local statistics over a clipped disk (MODEL.md section 1).
 *
 * The sums of (M - ref) and (M - ref)^2 over the disk come from FFT
 * convolutions in double, so the cost is the same for r = 8 and r = 128.
 * Subtracting the map's mean first keeps E[X^2] - E[X]^2 from cancelling on
 * smooth regions with a large offset. The count of pixels in the clipped
 * disk is computed exactly from per-column prefix sums. */
#include "rig_internal.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

int rig_default_radius(int width)
{
    int r = (int)lround((double)width / 64.0);
    return r < 1 ? 1 : r;
}

/* The number of pixels in the clipped disk, exactly and in O(1) per pixel:
 * with hw(d) = floor(sqrt(r² - d²)) the half-width of the disk's row at
 * offset d, and L(x, a) the length of [x-a, x+a] clipped to [0, W-1],
 *     count(x, y) = Σ_{d = -min(r,y)}^{min(r,H-1-y)} L(x, hw(|d|))
 *                 = P_x(min(r, H-1-y)) + P_x(min(r, y)) - L(x, hw(0))
 * where P_x(k) = Σ_{d=0}^{k} L(x, hw(d)) is tabulated once per column.
 * This replaces a third FFT convolution. */
static int clipped_disk_counts(int W, int H, int r, float *cnt)
{
    int dmax = r < H - 1 ? r : H - 1;
    int *hw = malloc(sizeof(int) * (size_t)(dmax + 1));
    double *P = malloc(sizeof(double) * (size_t)(dmax + 1));
    if (!hw || !P) { free(hw); free(P); return RIG_ENOMEM; }
    for (int d = 0; d <= dmax; d++) {
        long long q = (long long)r * r - (long long)d * d;
        int a = (int)floor(sqrt((double)q));
        while ((long long)(a + 1) * (a + 1) <= q) a++;
        while ((long long)a * a > q) a--;
        hw[d] = a;
    }
    for (int x = 0; x < W; x++) {
        double acc = 0;
        for (int d = 0; d <= dmax; d++) {
            int lo = x - hw[d] < 0 ? 0 : x - hw[d], hi = x + hw[d] > W - 1 ? W - 1 : x + hw[d];
            acc += hi - lo + 1;
            P[d] = acc;
        }
        for (int y = 0; y < H; y++) {
            int up = y < r ? y : r, down = H - 1 - y < r ? H - 1 - y : r;
            cnt[(size_t)y * W + x] = (float)(P[down] + P[up] - P[0]);
        }
    }
    free(hw);
    free(P);
    return 0;
}

typedef struct conv_job {
    const rig__disk_fft *plan;
    const double *src[2];
    double *dst[2];
    int rc[2];
} conv_job;

static void conv_one(void *ctx, int begin, int end)
{
    conv_job *j = ctx;
    for (int i = begin; i < end; i++) {
        /* Slot 1 (squares) is skipped when sigma is not wanted. */
        if (i == 1 && !j->src[1]) continue;
        j->rc[i] = rig__cv_disk_conv(j->plan, j->src[i], j->dst[i]);
    }
}

int rig_local_stats(const float *map, int width, int height, int radius, rig_pool *pool,
                    float *mu, float *sigma, rig_error *err)
{
    size_t n;
    if (rig_size_check(width, height, 1, sizeof(double), &n) < 0)
        return rig_error_set(err, RIG_EINVAL, "local statistics: bad map size %dx%d", width, height);
    if (radius < 1)
        return rig_error_set(err, RIG_EINVAL, "local statistics: radius %d must be at least 1", radius);
    n /= sizeof(double);
    /* A disk larger than the map's diagonal covers it from every pixel; clamp
     * r there so padding stays bounded. The clipped disk is unchanged. */
    long long diag = (long long)ceil(sqrt((double)width * width + (double)height * height));
    int r = radius > diag ? (int)diag : radius;

    double *a = rig__alloc_big(n * sizeof(double)), *b = rig__alloc_big(n * sizeof(double));
    double *sa = rig__alloc_big(n * sizeof(double)), *sb = rig__alloc_big(n * sizeof(double));
    float *cnt = rig__alloc_big(n * sizeof(float));
    int rc = 0;
    if (!a || !b || !sa || !sb || !cnt || clipped_disk_counts(width, height, r, cnt) < 0) {
        rc = rig_error_set(err, RIG_ENOMEM, "local statistics: out of memory for %dx%d", width, height);
        goto done;
    }
    double ref = 0.0;
    for (size_t i = 0; i < n; i++) ref += map[i];
    ref /= (double)n;
    for (size_t i = 0; i < n; i++) {
        a[i] = (double)map[i] - ref;
        b[i] = a[i] * a[i];
    }
    rig__disk_fft *plan = NULL;
    rc = rig__cv_disk_plan_get(width, height, r, &plan);
    if (rc == 0) {
        /* The two convolutions are independent: one per pool thread. */
        conv_job j = { plan, { a, sigma ? b : NULL }, { sa, sigma ? sb : NULL }, { 0, 0 } };
        rig_pool_run(pool, 2, 1, conv_one, &j);
        rc = j.rc[0] < 0 ? j.rc[0] : j.rc[1];
    }
    rig__cv_disk_plan_release(plan);
    if (rc < 0) {
        rc = rig_error_set(err, rc, "local statistics: FFT convolution failed (%dx%d, r=%d)", width, height, r);
        goto done;
    }
    for (size_t i = 0; i < n; i++) {
        double c = cnt[i];
        double m = sa[i] / c;
        if (mu) mu[i] = (float)(ref + m);
        if (sigma) {
            double v = sb[i] / c - m * m;
            sigma[i] = (float)sqrt(v > 0 ? v : 0);
        }
    }
done:
    free(a); free(b); free(sa); free(sb); free(cnt);
    return rc;
}
