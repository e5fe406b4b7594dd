#include "cli_albedo.h"
#include "skin.h"

#include <stdlib.h>

/* The lookup runs on the worker pool in rows of the map; errors (a NaN
 * input) are kept per call, read after. */
typedef struct lookup_job {
    const skin_lut *lut;
    const float *cm, *chd;
    float *rgb;
    size_t n, row;
    int failed;
} lookup_job;

static void lookup_rows(void *ctx, int begin, int end)
{
    lookup_job *j = ctx;
    size_t lo = (size_t)begin * j->row, hi = (size_t)end * j->row;
    if (hi > j->n) hi = j->n;
    if (skin_albedo_eval(j->lut, j->cm + lo, j->chd + lo, hi - lo, j->rgb + 3 * lo) < 0) j->failed = 1;
}

int cli_albedo_write(const float *cm, const float *chd, int w, int h, const char *exr_path,
                     const char *png_path, int half, cli_progress *prog, rig_error *err)
{
    size_t n = (size_t)w * (size_t)h;
    skin_lut *lut = NULL;
    int rc = skin_lut_default(&lut, err);
    if (rc < 0) return rc;
    float *rgb = malloc(sizeof(float) * 3 * n);
    float *planes = malloc(sizeof(float) * 3 * n);
    uint8_t *px = malloc(3 * n);
    if (!rgb || !planes || !px) {
        rc = rig_error_set(err, RIG_ENOMEM, "albedo: out of memory for %dx%d", w, h);
        goto done;
    }
    /* This step's span, split by cost: lookup, EXR, preview. */
    double f0 = prog ? prog->f0 : 0, f1 = prog ? prog->f1 : 1;
    double c_look = CLI_COST_LOOKUP, c_exr = exr_path ? 3 * CLI_COST_EXR_CHANNEL : 0, c_png = png_path ? CLI_COST_PNG : 0;
    double total = c_look + c_exr + c_png, a = f0 + (f1 - f0) * c_look / total, b = a + (f1 - f0) * c_exr / total;
    /* In slices of rows so the progress moves between them. */
    lookup_job j = { lut, cm, chd, rgb, n, (size_t)w, 0 };
    const int slice = 64;
    for (int y = 0; y < h; y += slice) {
        int m = h - y < slice ? h - y : slice;
        lookup_job js = j;
        js.cm = cm + (size_t)y * w;
        js.chd = chd + (size_t)y * w;
        js.rgb = rgb + 3 * (size_t)y * w;
        js.n = (size_t)m * w;
        rig_pool_run(cli_pool(), m, 4, lookup_rows, &js);
        if (js.failed) {
            rc = rig_error_set(err, RIG_EINVAL, "albedo: lookup failed (a NaN in row %d-%d)", y, y + m - 1);
            goto done;
        }
        if (prog) cli_progress_update(prog, (f1 > f0 ? (a - f0) / (f1 - f0) : 1) * (y + m) / h);
    }
    if (exr_path) {
        /* EXR channels are planar. */
        for (size_t i = 0; i < n; i++) {
            planes[i] = rgb[3 * i];
            planes[n + i] = rgb[3 * i + 1];
            planes[2 * n + i] = rgb[3 * i + 2];
        }
        rig_exr_channel ch[3] = { { "R", planes }, { "G", planes + n }, { "B", planes + 2 * n } };
        if (prog) cli_progress_span(prog, a, b);
        if ((rc = rig_exr_write_progress(exr_path, w, h, ch, 3, half, prog ? cli_progress_cb : NULL, prog, err)) < 0)
            goto done;
    }
    if (png_path) {
        if (prog) cli_progress_span(prog, b, f1);
        for (size_t i = 0; i < 3 * n; i++) px[i] = rig_linear_to_srgb8(rgb[i]);
        if ((rc = rig_png_write(png_path, w, h, 3, px, err)) < 0) goto done;
        if (prog) cli_progress_update(prog, 1);
    }
    if (prog) cli_progress_span(prog, f1, f1);
done:
    free(rgb);
    free(planes);
    free(px);
    skin_lut_free(lut);
    return rc;
}
