/* blush bench eval | stats */
#include "cli.h"
#include "cv_refs.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

/* A deterministic smooth-plus-texture map, so benchmarks need no files. */
static void bench_map(float *m, int w, int h, unsigned seed, float base, float amp)
{
    rig_rng r = rig_rng_make(seed, 1);
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++) {
            float noise = (float)rig_rng_uniform(&r) - 0.5f;
            float smooth = sinf(x * 0.004f * (seed + 1)) * cosf(y * 0.003f);
            m[(size_t)y * w + x] = base + amp * (0.6f * smooth + 0.4f * noise) + amp;
        }
}

static const char *const bench_bases[8] = { "anger", "disgust", "fear", "happiness",
                                            "sadness", "surprise", "exercise", "alcohol" };

typedef struct copy_job { const float *src; float *dst; } copy_job;

static void copy_rows(void *ctx, int begin, int end)
{
    copy_job *j = ctx;
    /* Chunks are 64 KiB of floats. */
    memcpy(j->dst + (size_t)begin * 16384, j->src + (size_t)begin * 16384, sizeof(float) * 16384 * (size_t)(end - begin));
}

int cli_bench_eval_main(int argc, char **argv)
{
    int json = 0, size = 2048, runs = 30;
    for (int i = 1; i < argc; i++) {
        long v;
        if (!strcmp(argv[i], "--json")) json = 1;
        else if (!strcmp(argv[i], "--quiet")) cli_progress_quiet();
        else if (!strcmp(argv[i], "--size") && i + 1 < argc && cli_parse_int(argv[i + 1], 16, 8192, &v) == 0) { size = (int)v; i++; }
        else if (!strcmp(argv[i], "--runs") && i + 1 < argc && cli_parse_int(argv[i + 1], 1, 1000, &v) == 0) { runs = (int)v; i++; }
        else if (!strcmp(argv[i], "--help")) {
            printf("usage: blush bench eval [--size N] [--runs K] [--json] [--quiet]\n"
                   "Evaluates an NxN subject with 8 active bases (256x256 basis) and compares, in the same\n"
                   "run: a parallel memcpy moving the same bytes (read Hn and H0, write H: 12 bytes/pixel),\n"
                   "and the same equation composed from OpenCV calls (cv::resize of the combined textures,\n"
                   "then multiply and add). Medians of K runs. On a terminal, progress goes to stderr\n"
                   "(--quiet: none).\n");
            return CLI_OK;
        } else return cli_usage_error("bench eval", "unknown or bad option \"%s\"", argv[i]);
    }
    rig_error err;
    size_t n = (size_t)size * size;
    rig_map neutral = {0}, targets[8];
    memset(targets, 0, sizeof targets);
    rig_target tg[8];
    rig_subject *s = NULL;
    float *out = NULL, *ref = NULL, *big = NULL, *bigdst = NULL;
    double *t_eval = calloc((size_t)runs, sizeof(double)), *t_copy = calloc((size_t)runs, sizeof(double)),
           *t_cv = calloc((size_t)runs, sizeof(double));
    int rc = CLI_FAIL;
    /* Building the subject and 32 rounds take ~10 s at 2048: say so on a terminal. */
    cli_progress prog;
    cli_progress_begin(&prog, "bench eval");
    if (rig_map_alloc(&neutral, size, size, &err) < 0) goto fail;
    bench_map(neutral.data, size, size, 0, 0.05f, 0.03f);
    for (int i = 0; i < 8; i++) {
        if (rig_map_alloc(&targets[i], size, size, &err) < 0) goto fail;
        bench_map(targets[i].data, size, size, (unsigned)i + 1, 0.06f, 0.035f);
        tg[i] = (rig_target){ bench_bases[i], &targets[i] };
    }
    rig_build_params bp = { .basis_width = size < 256 ? size : 256, .basis_height = size < 256 ? size : 256, .name = "bench" };
    if (rig_subject_build(&neutral, NULL, tg, 8, &bp, cli_pool(), &s, &err) < 0) goto fail;
    cli_progress_update(&prog, 0.2);
    rig_state st;
    rig_state_init(&st);
    for (int i = 0; i < 8; i++) rig_state_set(&st, bench_bases[i], 0.11f, &err);
    rig_resolved rs;
    if (rig_state_resolve(s, &st, &rs, &err) < 0) goto fail;
    out = malloc(sizeof(float) * n);
    ref = malloc(sizeof(float) * n);
    /* 1.5 n floats copied = n*12 bytes moved, the evaluation's own traffic. */
    size_t ncopy = (n * 3 / 2 + 16383) / 16384 * 16384;
    big = malloc(sizeof(float) * ncopy);
    bigdst = malloc(sizeof(float) * ncopy);
    if (!out || !ref || !big || !bigdst || !t_eval || !t_copy || !t_cv) { rig_error_set(&err, RIG_ENOMEM, "out of memory"); goto fail; }
    memset(big, 1, sizeof(float) * ncopy);
    memset(bigdst, 0, sizeof(float) * ncopy);
    rig_pool *pool = cli_pool();
    copy_job cj = { big, bigdst };
    /* Interleave the three so drift on a shared machine hits all alike. */
    for (int r = 0; r < runs + 2; r++) {
        double t0 = cli_now();
        rig_eval_resolved(s, &rs, pool, out);
        double t1 = cli_now();
        rig_pool_run(pool, (int)(ncopy / 16384), 4, copy_rows, &cj);
        double t2 = cli_now();
        if (bench_cv_eval(s, &rs, ref) < 0) { rig_error_set(&err, RIG_EINTERNAL, "OpenCV composition failed"); goto fail; }
        double t3 = cli_now();
        if (r >= 2) { /* two warm-up rounds */
            t_eval[r - 2] = (t1 - t0) * 1e3;
            t_copy[r - 2] = (t2 - t1) * 1e3;
            t_cv[r - 2] = (t3 - t2) * 1e3;
        }
        cli_progress_update(&prog, 0.2 + 0.8 * (r + 1) / (runs + 2));
    }
    cli_progress_end(&prog);
    double maxdiff = 0;
    for (size_t i = 0; i < n; i++) {
        double d = fabs((double)out[i] - ref[i]);
        if (d > maxdiff) maxdiff = d;
    }
    double me = cli_median(t_eval, runs), mc = cli_median(t_copy, runs), mo = cli_median(t_cv, runs);
    double gbs = (double)n * 12.0 / (me * 1e-3) / 1e9;
    if (json) {
        printf("{\"size\":%d,\"bases\":8,\"eval_ms\":%.3f,\"memcpy_ms\":%.3f,\"opencv_ms\":%.3f,"
               "\"ratio_memcpy\":%.3f,\"speedup_vs_opencv\":%.3f,\"max_abs_diff_opencv\":%.3g}\n",
               size, me, mc, mo, me / mc, mo / me, maxdiff);
    } else {
        printf("blush bench eval: %dx%d map, 8 active bases, basis %dx%d, %d threads, median of %d runs\n",
               size, size, s->basis_width, s->basis_height, rig_pool_threads(pool), runs);
        printf("  %-34s %9s %9s %8s\n", "path", "ms/map", "GB/s", "ratio");
        printf("  %-34s %9.3f %9.2f %8.2f\n", "fused evaluation (rig_eval)", me, gbs, 1.0);
        printf("  %-34s %9.3f %9.2f %8.2f\n", "memcpy of the same bytes", mc, (double)n * 12.0 / (mc * 1e-3) / 1e9, me / mc);
        printf("  %-34s %9.3f %9.2f %8.2f\n", "OpenCV composition", mo, (double)n * 12.0 / (mo * 1e-3) / 1e9, me / mo);
        printf("  eval / memcpy = %.2fx (target <= 2)   OpenCV / eval = %.2fx (target >= 3)   max |diff| vs OpenCV = %.3g\n",
               me / mc, mo / me, maxdiff);
    }
    rc = CLI_OK;
    goto done;
fail:
    cli_error("bench eval: %s", err.msg);
done:
    rig_map_free(&neutral);
    for (int i = 0; i < 8; i++) rig_map_free(&targets[i]);
    rig_subject_free(s);
    free(out); free(ref); free(big); free(bigdst); free(t_eval); free(t_copy); free(t_cv);
    return rc;
}

int cli_bench_stats_main(int argc, char **argv)
{
    int json = 0, size = 2048, runs = 3;
    for (int i = 1; i < argc; i++) {
        long v;
        if (!strcmp(argv[i], "--json")) json = 1;
        else if (!strcmp(argv[i], "--quiet")) cli_progress_quiet();
        else if (!strcmp(argv[i], "--size") && i + 1 < argc && cli_parse_int(argv[i + 1], 16, 8192, &v) == 0) { size = (int)v; i++; }
        else if (!strcmp(argv[i], "--runs") && i + 1 < argc && cli_parse_int(argv[i + 1], 1, 100, &v) == 0) { runs = (int)v; i++; }
        else if (!strcmp(argv[i], "--help")) {
            printf("usage: blush bench stats [--size N] [--runs K] [--json] [--quiet]\n"
                   "Local mean and standard deviation over the clipped disk (MODEL.md section 1) of an NxN\n"
                   "map for r = 8, 32, 128, against OpenCV filter2D with the same disk kernel applied to M\n"
                   "and M^2 (what mu and sigma need), in the same run. Medians of K runs.\n");
            return CLI_OK;
        } else return cli_usage_error("bench stats", "unknown or bad option \"%s\"", argv[i]);
    }
    static const int radii[3] = { 8, 32, 128 };
    size_t n = (size_t)size * size;
    float *m = malloc(sizeof(float) * n), *m2 = malloc(sizeof(float) * n);
    float *mu = malloc(sizeof(float) * n), *sg = malloc(sizeof(float) * n), *tmp = malloc(sizeof(float) * n);
    /* [huge pages off/on][radius] */
    double t_ours[100], t_cv[100], med_ours[2][3], med_cv[2][3], cold[2][3];
    rig_error err;
    if (!m || !m2 || !mu || !sg || !tmp) {
        cli_error("bench stats: out of memory");
        free(m); free(m2); free(mu); free(sg); free(tmp);
        return CLI_FAIL;
    }
    bench_map(m, size, size, 3, 0.05f, 0.03f);
    for (size_t i = 0; i < n; i++) m2[i] = m[i] * m[i];
    int huge_default = rig_huge_pages();
    cli_progress prog;
    cli_progress_begin(&prog, "bench stats");
    /* One untimed pass of each warms the allocator and OpenCV's DFT tables. */
    bench_cv_filter2d_disk(m, size, size, radii[0], tmp);
    for (int hp = 0; hp < 2; hp++) {
        rig_set_huge_pages(hp);
        rig_local_stats_trim();
        for (int k = 0; k < 3; k++) {
            /* The first call at a new radius builds the plan (kernel
             * spectrum, buffers): reported as "cold"; a build pays it once
             * for the neutral and all its targets. */
            double t0 = cli_now();
            if (rig_local_stats(m, size, size, radii[k], cli_pool(), mu, sg, &err) < 0) {
                cli_error("bench stats: %s", err.msg);
                free(m); free(m2); free(mu); free(sg); free(tmp);
                return CLI_FAIL;
            }
            cold[hp][k] = (cli_now() - t0) * 1e3;
            for (int r = 0; r < runs; r++) {
                t0 = cli_now();
                if (rig_local_stats(m, size, size, radii[k], cli_pool(), mu, sg, &err) < 0) {
                    cli_error("bench stats: %s", err.msg);
                    free(m); free(m2); free(mu); free(sg); free(tmp);
                    return CLI_FAIL;
                }
                double t1 = cli_now();
                bench_cv_filter2d_disk(m, size, size, radii[k], tmp);
                bench_cv_filter2d_disk(m2, size, size, radii[k], tmp);
                double t2 = cli_now();
                t_ours[r] = (t1 - t0) * 1e3;
                t_cv[r] = (t2 - t1) * 1e3;
                cli_progress_update(&prog, (double)((hp * 3 + k) * runs + r + 1) / (6 * runs));
            }
            med_ours[hp][k] = cli_median(t_ours, runs);
            med_cv[hp][k] = cli_median(t_cv, runs);
        }
    }
    rig_set_huge_pages(huge_default);
    rig_local_stats_trim();
    cli_progress_end(&prog);
    if (json) {
        printf("{\"size\":%d,\"rows\":[", size);
        for (int hp = 0, first = 1; hp < 2; hp++)
            for (int k = 0; k < 3; k++, first = 0)
                printf("%s{\"huge_pages\":%s,\"r\":%d,\"ms\":%.3f,\"cold_ms\":%.3f,\"opencv_ms\":%.3f}", first ? "" : ",",
                       hp ? "true" : "false", radii[k], med_ours[hp][k], cold[hp][k], med_cv[hp][k]);
        printf("]}\n");
    } else {
        printf("blush bench stats: %dx%d map, mu and sigma over the clipped disk, median of %d runs\n", size, size, runs);
        printf("  %-11s %6s %10s %10s %18s %10s\n", "huge pages", "r", "ms (ours)", "cold ms", "ms (OpenCV 2x f2D)", "speedup");
        for (int hp = 1; hp >= 0; hp--)
            for (int k = 0; k < 3; k++)
                printf("  %-11s %6d %10.1f %10.1f %18.1f %10.2f\n", hp ? "on" : "off", radii[k], med_ours[hp][k], cold[hp][k],
                       med_cv[hp][k], med_cv[hp][k] / med_ours[hp][k]);
        for (int hp = 1; hp >= 0; hp--) {
            double worst = 1e30;
            for (int k = 0; k < 3; k++) worst = fmin(worst, med_cv[hp][k] / med_ours[hp][k]);
            printf("  huge pages %-3s: flatness t(r=128) / t(r=8) = %.2f (target <= 1.2); slowest speedup vs OpenCV %.2f (target >= 1)\n",
                   hp ? "on" : "off", med_ours[hp][2] / med_ours[hp][0], worst);
        }
    }
    free(m); free(m2); free(mu); free(sg); free(tmp);
    return CLI_OK;
}
