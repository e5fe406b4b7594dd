/* blush bench unmix: the product's unmix (skin_unmix, a lookup and a few
 * Newton steps) against the exhaustive reference it replaced
 * (tools/ref/skin_unmix_ref.c), on the same pixels in one run: fit time of
 * each (wall and CPU seconds), their ratio, and the residuals side by side,
 * per pixel as well as in the mean.
 *
 * Inputs:
 *  - per --size N a synthetic N x N albedo of table colours over the whole
 *    table (smooth Cm and Chd fields on the table's cube-root axes: what
 *    `blush eval --albedo` writes), and an N x N/4 image of the same colours
 *    pushed off the table (channel gains R 1.0-1.3, G 0.85-0.95, B 0.6-0.9,
 *    as a tinted photo), so both the on-table path and the projection of
 *    unreachable colours are timed;
 *  - the checked-in portrait (data/portraits/astronaut_face.png) through
 *    the photo path's per-pixel fit with shading (no calibration), and the
 *    whole photo pipeline with its defaults (the fast path only: the
 *    reference has no calibration). */
#include "cli.h"
#include "skin.h"
#include "skin_unmix_ref.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

static double cpu_now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
    return (double)t.tv_sec + (double)t.tv_nsec * 1e-9;
}

/* One input's comparison. */
typedef struct unmix_row {
    char name[64];
    size_t pixels, over;            /* over: pixels where fast > reference + 0.05 ΔE2000 */
    double wall[2], cpu[2];         /* [0] fast, [1] reference */
    double mean[2], max[2];         /* residual ΔE2000 */
    double dmax, dmean;             /* per pixel fast - reference */
    double cm_dmax, chd_dmax;       /* where both match (< 0.05): |Δ| in % of range */
    size_t oog[2];
} unmix_row;

/* The synthetic images (see the file comment): table colours from smooth
 * (Cm, Chd) fields over the whole table, and with tint the same pushed off
 * the table. */
static void synthetic(const skin_lut *lut, int w, int h, int tint, float *rgb)
{
    rig_rng rng = { 20261225 };
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++) {
            double fx = (x + 0.5) / w, fy = (y + 0.5) / h;
            double u = fmod(fx + 0.15 * sin(9.0 * fy), 1.0), v = 0.5 + 0.5 * sin(6.2831853 * (fy + 0.3 * fx));
            if (u < 0) u += 1;
            float a[3];
            skin_lut_sample(lut, (float)(SKIN_CM_MAX * u * u * u), (float)(SKIN_CHD_MAX * v * v * v), a);
            float *p = rgb + 3 * ((size_t)y * w + x);
            if (tint) {
                p[0] = a[0] * (float)(1.0 + 0.3 * rig_rng_uniform(&rng));
                p[1] = a[1] * (float)(0.85 + 0.1 * rig_rng_uniform(&rng));
                p[2] = a[2] * (float)(0.6 + 0.3 * rig_rng_uniform(&rng));
            } else {
                memcpy(p, a, sizeof a);
            }
        }
}

static void compare(unmix_row *r, size_t n, const float *res, const float *rref, const float *cm, const float *cmr,
                    const float *chd, const float *chdr)
{
    r->pixels = n;
    double s[2] = { 0, 0 }, ds = 0;
    r->dmax = -INFINITY;
    for (size_t i = 0; i < n; i++) {
        const float q[2] = { res[i], rref[i] };
        for (int k = 0; k < 2; k++) {
            s[k] += q[k];
            if (q[k] > r->max[k]) r->max[k] = q[k];
            r->oog[k] += q[k] > SKIN_UNMIX_GAMUT_DE;
        }
        double d = (double)q[0] - q[1];
        ds += d;
        if (d > r->dmax) r->dmax = d;
        r->over += d > 0.05;
        if (q[0] < 0.05 && q[1] < 0.05) {
            double dc = 100 * fabs(cm[i] - cmr[i]) / SKIN_CM_MAX, dh = 100 * fabs(chd[i] - chdr[i]) / SKIN_CHD_MAX;
            if (dc > r->cm_dmax) r->cm_dmax = dc;
            if (dh > r->chd_dmax) r->chd_dmax = dh;
        }
    }
    for (int k = 0; k < 2; k++) r->mean[k] = n ? s[k] / (double)n : 0;
    r->dmean = n ? ds / (double)n : 0;
}

/* Fast and reference on rgb; shading: the photo path's per-pixel fit. */
static int run_pair(const skin_lut *lut, const float *rgb, int w, int h, int shading, rig_pool *pool, unmix_row *r,
                    rig_error *err)
{
    size_t n = (size_t)w * (size_t)h;
    float *buf = malloc(sizeof(float) * 10 * (n ? n : 1));
    if (!buf) return rig_error_set(err, RIG_ENOMEM, "bench unmix: out of memory for %dx%d", w, h);
    float *cm = buf, *chd = buf + n, *res = buf + 2 * n, *sh = buf + 3 * n, *mask = buf + 4 * n;
    float *cmr = buf + 5 * n, *chdr = buf + 6 * n, *resr = buf + 7 * n, *shr = buf + 8 * n;
    int rc = 0;
    double t0 = cli_now(), c0 = cpu_now();
    if (shading) {
        skin_unmix_photo_opts o = { 0, 1, 0, { 1, 1, 1 }, 1, 0, NULL, NULL };
        skin_unmix_photo_out out = { cm, chd, res, sh, mask, { 0, 0, 0 }, 0, 0, 0, 0 };
        rc = skin_unmix_photo(lut, rgb, w, h, pool, &o, &out, err);
    } else {
        rc = skin_unmix(lut, rgb, n, pool, cm, chd, res, NULL, err);
    }
    r->wall[0] = cli_now() - t0;
    r->cpu[0] = cpu_now() - c0;
    if (rc == 0) {
        t0 = cli_now();
        c0 = cpu_now();
        rc = skin_unmix_ref(lut, rgb, n, pool, cmr, chdr, resr, shading ? shr : NULL, NULL, err);
        r->wall[1] = cli_now() - t0;
        r->cpu[1] = cpu_now() - c0;
    }
    if (rc == 0) compare(r, n, res, resr, cm, cmr, chd, chdr);
    free(buf);
    return rc;
}

static void print_row(const unmix_row *r)
{
    printf("  %-34s %8zu  %7.3f %7.3f  %8.3f %8.3f  %6.1fx   %6.3f / %6.3f  %6.3f / %6.3f   %+.4f %+.5f %zu\n",
           r->name, r->pixels, r->wall[0], r->cpu[0], r->wall[1], r->cpu[1],
           r->wall[0] > 0 ? r->wall[1] / r->wall[0] : 0, r->mean[0], r->max[0], r->mean[1], r->max[1], r->dmax,
           r->dmean, r->over);
}

static void json_row(const unmix_row *r, int comma)
{
    printf("{\"input\":\"%s\",\"pixels\":%zu,\"fast_wall_s\":%.4f,\"fast_cpu_s\":%.4f,\"reference_wall_s\":%.4f,"
           "\"reference_cpu_s\":%.4f,\"ratio_wall\":%.2f,\"fast_mean_de2000\":%.5f,\"fast_max_de2000\":%.5f,"
           "\"reference_mean_de2000\":%.5f,\"reference_max_de2000\":%.5f,\"per_pixel_max_diff_de2000\":%.5f,"
           "\"per_pixel_mean_diff_de2000\":%.6f,\"pixels_worse_by_0_05\":%zu,\"fast_out_of_gamut\":%zu,"
           "\"reference_out_of_gamut\":%zu,\"matched_max_dcm_pct\":%.4f,\"matched_max_dchd_pct\":%.4f}%s",
           r->name, r->pixels, r->wall[0], r->cpu[0], r->wall[1], r->cpu[1],
           r->wall[0] > 0 ? r->wall[1] / r->wall[0] : 0, r->mean[0], r->max[0], r->mean[1], r->max[1], r->dmax,
           r->dmean, r->over, r->oog[0], r->oog[1], r->cm_dmax, r->chd_dmax, comma ? "," : "");
}

int cli_bench_unmix_main(int argc, char **argv)
{
    int sizes[8], nsizes = 0, json = 0, photo = 1;
    const char *photo_path = NULL;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--help") || !strcmp(argv[i], "-h")) {
            printf("usage: blush bench unmix [--size N[,N...]] [--photo FILE | --no-photo] [--json]\n"
                   "  The product's unmix (a lookup and a few Newton steps) against the exhaustive\n"
                   "  reference it replaced, on the same pixels in one run: fit seconds of each (wall\n"
                   "  and CPU, on the worker pool), their ratio, and the CIEDE2000 residuals side by\n"
                   "  side and per pixel. Inputs per --size N (default 256): an NxN albedo of table colours\n"
                   "  and an Nx(N/4) image of them tinted off the table; unless --no-photo,\n"
                   "  the checked-in 256x256 portrait through the photo path's per-pixel fit with\n"
                   "  shading, and its whole default pipeline (fast path only; --photo: another\n"
                   "  PNG/JPEG/EXR; an installed tree has no portraits, so these rows are skipped\n"
                   "  there). The reference takes about a minute per 1024x1024 on two cores.\n");
            return CLI_OK;
        } else if (!strcmp(argv[i], "--size") && i + 1 < argc) {
            const char *s = argv[++i];
            while (*s) {
                char *end;
                long v = strtol(s, &end, 10);
                if (end == s || v < 8 || v > 4096 || nsizes >= 8 || (*end && *end != ','))
                    return cli_usage_error("bench unmix", "--size: \"%s\" is not sizes 8-4096 separated by commas "
                                           "(at most 8)", argv[i]);
                sizes[nsizes++] = (int)v;
                s = *end ? end + 1 : end;
            }
        } else if (!strcmp(argv[i], "--photo") && i + 1 < argc) {
            photo_path = argv[++i];
        } else if (!strcmp(argv[i], "--no-photo")) {
            photo = 0;
        } else if (!strcmp(argv[i], "--json")) {
            json = 1;
        } else {
            return cli_usage_error("bench unmix", "unknown option \"%s\"", argv[i]);
        }
    }
    if (!nsizes) sizes[nsizes++] = 256;
    rig_error err;
    skin_lut *lut = NULL;
    int from_cache = 0;
    double t0 = cli_now();
    if (skin_lut_cached(SKIN_LUT_DEFAULT_SIZE, cli_pool(), &lut, &from_cache, &err) < 0) {
        cli_error("bench unmix: %s", err.msg);
        return CLI_FAIL;
    }
    double t_lut = cli_now() - t0;
    rig_pool *pool = cli_pool();
    unmix_row rows[2 * 8 + 1];
    int nrows = 0, rc = CLI_OK;
    memset(rows, 0, sizeof rows);
    if (!json) {
        printf("blush bench unmix: table %dx%d (set %s, %s in %.2f s), %d threads\n", lut->size, lut->size,
               lut->model ? lut->model->name : "?", from_cache ? "read from cache" : "built", t_lut,
               pool ? rig_pool_threads(pool) : 1);
        printf("  fit seconds exclude reading, the table and writing; residual ΔE2000 is the fit's miss;\n"
               "  \"worse\" counts pixels where fast > reference + 0.05 ΔE2000.\n");
        printf("  %-34s %8s  %-15s  %-17s  %-7s  %-15s  %-15s   %s\n", "input", "pixels", "fast wall/cpu s",
               "reference wall/cpu", "ratio", "fast mean/max", "ref. mean/max", "fast-ref max, mean, worse");
    }
    for (int k = 0; k < 2 * nsizes && rc == CLI_OK; k++) {
        int tint = k % 2, w = sizes[k / 2], h = tint ? (w + 3) / 4 : w;
        float *rgb = malloc(sizeof(float) * 3 * (size_t)w * (size_t)h);
        if (!rgb) { cli_error("bench unmix: out of memory for %dx%d", w, h); rc = CLI_FAIL; break; }
        synthetic(lut, w, h, tint, rgb);
        unmix_row *r = &rows[nrows];
        snprintf(r->name, sizeof r->name, tint ? "tinted %dx%d, off the table" : "albedo %dx%d, table colours", w, h);
        if (run_pair(lut, rgb, w, h, 0, pool, r, &err) < 0) { cli_error("bench unmix: %s", err.msg); rc = CLI_FAIL; }
        else if (!json) print_row(&rows[nrows++]);
        else nrows++;
        free(rgb);
    }
    double photo_wall = NAN, photo_cpu = NAN;
    int pw = 0, ph = 0;
    if (rc == CLI_OK && photo) {
        char path[4096];
        snprintf(path, sizeof path, "%s", photo_path ? photo_path : "");
        if (!photo_path) snprintf(path, sizeof path, "%s/portraits/astronaut_face.png", rig_data_dir());
        float *rgb = NULL;
        if (!photo_path && access(path, R_OK) != 0) {
            /* The source tree's portrait; an installed data folder has none. */
            if (!json) printf("  (no portrait at %s: photo rows skipped; --photo FILE gives one)\n", path);
        } else if (skin_read_rgb_image(path, &rgb, &pw, &ph, &err) < 0) {
            cli_error("bench unmix: %s", err.msg);
            rc = CLI_FAIL;
        } else {
            unmix_row *r = &rows[nrows];
            snprintf(r->name, sizeof r->name, "%s %dx%d, shading fit", photo_path ? "photo" : "portrait", pw, ph);
            if (run_pair(lut, rgb, pw, ph, 1, pool, r, &err) < 0) {
                cli_error("bench unmix: %s", err.msg);
                rc = CLI_FAIL;
            } else {
                if (!json) print_row(r);
                nrows++;
                size_t n = (size_t)pw * (size_t)ph;
                float *buf = malloc(sizeof(float) * 5 * n);
                skin_unmix_photo_opts o = { 1, 1, 1, { 0, 0, 0 }, 0, 0, NULL, NULL };
                skin_unmix_photo_out out = { buf, buf + n, buf + 2 * n, buf + 3 * n, buf + 4 * n, { 0, 0, 0 }, 0, 0, 0, 0 };
                double w0 = cli_now(), c0 = cpu_now();
                if (!buf || skin_unmix_photo(lut, rgb, pw, ph, pool, &o, &out, &err) < 0) {
                    cli_error("bench unmix: %s", buf ? err.msg : "out of memory");
                    rc = CLI_FAIL;
                } else {
                    photo_wall = cli_now() - w0;
                    photo_cpu = cpu_now() - c0;
                    if (!json)
                        printf("  %-34s %8zu  %7.3f %7.3f  (calibration, shading and mask: blush unmix's defaults)\n",
                               photo_path ? "photo, whole photo pipeline" : "portrait, whole photo pipeline", n,
                               photo_wall, photo_cpu);
                }
                free(buf);
            }
            free(rgb);
        }
    }
    if (rc == CLI_OK && json) {
        printf("{\"bench\":\"unmix\",\"lut_size\":%d,\"lut_seconds\":%.4f,\"lut_from_cache\":%s,\"threads\":%d,\"rows\":[",
               lut->size, t_lut, from_cache ? "true" : "false", pool ? rig_pool_threads(pool) : 1);
        for (int i = 0; i < nrows; i++) json_row(&rows[i], i + 1 < nrows);
        printf("],\"photo_pipeline\":");
        if (isfinite(photo_wall))
            printf("{\"pixels\":%d,\"wall_s\":%.4f,\"cpu_s\":%.4f}}\n", pw * ph, photo_wall, photo_cpu);
        else
            printf("null}\n");
    }
    skin_lut_free(lut);
    return rc;
}
