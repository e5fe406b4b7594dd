/* Local statistics over a clipped disk (MODEL.md section 1).
 *
 * The sums of (M - ref) and (M - ref)^2 over the disk come from FFT
 * convolutions in double, so the cost is the same for r = 8 and r = 128.
 * Subtracting the map's mean first keeps E[X^2] - E[X]^2 from cancelling on
 * smooth regions with a large offset. The count of pixels in the clipped
 * disk comes from the same convolution of an all-ones image, rounded. */
#include "rig_internal.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

int rig_default_radius(int width)
{
    int r = (int)lround((double)width / 64.0);
    return r < 1 ? 1 : r;
}

typedef struct conv_job {
    const rig__disk_fft *plan;
    const double *src[3];
    double *dst[3];
    int rc[3];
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
    double *cnt = rig__alloc_big(n * sizeof(double));
    int rc = 0;
    if (!a || !b || !sa || !sb || !cnt) {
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
    rc = rig__cv_disk_plan(width, height, r, &plan);
    if (rc == 0) {
        /* The three convolutions are independent: one per pool thread. */
        conv_job j = { plan, { a, sigma ? b : NULL, NULL }, { sa, sigma ? sb : NULL, cnt }, { 0, 0, 0 } };
        rig_pool_run(pool, 3, 1, conv_one, &j);
        rc = j.rc[0] < 0 ? j.rc[0] : j.rc[1] < 0 ? j.rc[1] : j.rc[2];
    }
    rig__cv_disk_plan_free(plan);
    if (rc < 0) {
        rc = rig_error_set(err, rc, "local statistics: FFT convolution failed (%dx%d, r=%d)", width, height, r);
        goto done;
    }
    for (size_t i = 0; i < n; i++) {
        double c = floor(cnt[i] + 0.5);
        if (c < 1) c = 1;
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
