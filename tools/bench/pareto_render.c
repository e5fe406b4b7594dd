/* blush bench pareto, the renderer knobs: render size, SSS on/off and the
 * SSS tap count, judged against a maximum-quality render (the largest size,
 * SSS with 33 taps). A
 * smaller render is upsampled bilinearly to the reference size (what a
 * viewer shown the reference size would see) and compared over the skin
 * region: PSNR of the 8-bit sRGB values and CIEDE2000 per pixel. */
#include "pareto.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "rnd.h"

static float srgb_to_linear(float c)
{
    c /= 255.0f;
    return c <= 0.04045f ? c / 12.92f : powf((c + 0.055f) / 1.055f, 2.4f);
}

static void lab_of(const float srgb[3], const double white[3], double lab[3])
{
    double lin[3] = { srgb_to_linear(srgb[0]), srgb_to_linear(srgb[1]), srgb_to_linear(srgb[2]) }, xyz[3];
    skin_linear_srgb_to_xyz(lin, xyz);
    skin_xyz_to_lab(xyz, white, lab);
}

typedef struct cmp_job {
    const uint8_t *ref, *img, *mask;
    int R, n;
    const double *white;
    double se[64], demax[64], desum[64];
    size_t cnt[64];
    unsigned *hist; /* [64][HBINS] ΔE histogram per slot, for the percentile */
    int chunk;
} cmp_job;
/* ΔE histogram: bins of 0.02 up to 100 (the last bin takes the rest). */
#define HBINS 5000
#define HBIN 0.02

/* Rows [begin, end) of the reference: bilinear (texel centres, clamp) from
 * the n×n image, squared error and ΔE2000 over the mask. */
static void cmp_rows(void *ctx, int begin, int end)
{
    cmp_job *j = ctx;
    int slot = begin / j->chunk;
    if (slot > 63) slot = 63;
    double se = 0, dm = 0, ds = 0;
    size_t cnt = 0;
    float scale = (float)j->n / (float)j->R;
    for (int y = begin; y < end; y++) {
        float fy = (y + 0.5f) * scale - 0.5f;
        if (fy < 0) fy = 0;
        if (fy > j->n - 1) fy = (float)(j->n - 1);
        int y0 = (int)fy, y1 = y0 + 1 < j->n ? y0 + 1 : y0;
        float ty = fy - y0;
        for (int x = 0; x < j->R; x++) {
            size_t p = (size_t)y * j->R + x;
            if (!j->mask[p]) continue;
            float fx = (x + 0.5f) * scale - 0.5f;
            if (fx < 0) fx = 0;
            if (fx > j->n - 1) fx = (float)(j->n - 1);
            int x0 = (int)fx, x1 = x0 + 1 < j->n ? x0 + 1 : x0;
            float tx = fx - x0;
            float c[3], r[3];
            for (int k = 0; k < 3; k++) {
                float a = j->img[((size_t)y0 * j->n + x0) * 3 + k], b = j->img[((size_t)y0 * j->n + x1) * 3 + k];
                float cc = j->img[((size_t)y1 * j->n + x0) * 3 + k], d = j->img[((size_t)y1 * j->n + x1) * 3 + k];
                float top = a + (b - a) * tx, bot = cc + (d - cc) * tx;
                c[k] = top + (bot - top) * ty;
                r[k] = j->ref[p * 3 + k];
                se += (double)(c[k] - r[k]) * (c[k] - r[k]);
            }
            double la[3], lb[3];
            lab_of(c, j->white, la);
            lab_of(r, j->white, lb);
            double de = skin_ciede2000(la, lb);
            int bin = (int)(de / HBIN);
            j->hist[(size_t)slot * HBINS + (bin < HBINS ? bin : HBINS - 1)]++;
            ds += de;
            if (de > dm) dm = de;
            cnt++;
        }
    }
    j->se[slot] += se;
    j->desum[slot] += ds;
    if (dm > j->demax[slot]) j->demax[slot] = dm;
    j->cnt[slot] += cnt;
}

/* The skin region: reference pixels that are not background, eroded by e
 * pixels so silhouettes (where any resampling is wrong by the full
 * face-to-background contrast) do not decide the maximum. */
static void skin_mask(const uint8_t *ref, int R, int e, uint8_t *mask, int *sat)
{
    uint8_t bg[3];
    rnd_background_srgb(bg);
    size_t w1 = (size_t)R + 1;
    memset(sat, 0, sizeof(int) * w1);
    for (int y = 0; y < R; y++) {
        int run = 0;
        sat[(size_t)(y + 1) * w1] = 0;
        for (int x = 0; x < R; x++) {
            const uint8_t *p = ref + ((size_t)y * R + x) * 3;
            run += !(p[0] == bg[0] && p[1] == bg[1] && p[2] == bg[2]);
            sat[(size_t)(y + 1) * w1 + x + 1] = sat[(size_t)y * w1 + x + 1] + run;
        }
    }
    for (int y = 0; y < R; y++)
        for (int x = 0; x < R; x++) {
            int x0 = x - e, x1 = x + e, y0 = y - e, y1 = y + e;
            if (x0 < 0 || y0 < 0 || x1 >= R || y1 >= R) {
                mask[(size_t)y * R + x] = 0;
                continue;
            }
            int s = sat[(size_t)(y1 + 1) * w1 + x1 + 1] - sat[(size_t)y0 * w1 + x1 + 1] - sat[(size_t)(y1 + 1) * w1 + x0] +
                    sat[(size_t)y0 * w1 + x0];
            mask[(size_t)y * R + x] = s == (2 * e + 1) * (2 * e + 1);
        }
}

typedef struct rsetting {
    int size, sss, taps;
    double t[16];
    double psnr, demax, demean, dep99;
    size_t npix;
} rsetting;

int cli_pareto_render(const cli_pareto_opts *o, const cli_pareto_maps *m, cli_pareto_table *t, char *err,
                      size_t errlen)
{
    rnd_options opt = { .no_frame_cache = 1, .quiet = 1 };
    rnd_renderer *r = NULL;
    char msg[512] = "";
    int R = o->render_ref, rc = 0;
    if (rnd_renderer_create(&opt, &r, msg, sizeof msg) < 0 || rnd_renderer_init_gl(r, msg, sizeof msg) < 0) {
        rnd_renderer_destroy(r);
        cli_pareto_header(t, "render", "render: skipped, no renderer here (%s)", msg);
        return 1;
    }
    const rig_subject *s = m->deflt;
    rig_state st;
    rig_state_init(&st);
    rig_state_set(&st, "happiness", 0.7f, NULL);
    /* Sizes with SSS (17 taps, the default) and without; at the shipped 512² also the
     * tap counts; the reference is the largest size with the most taps. */
    rsetting set[24];
    int nset = 0;
    for (int div = 8; div >= 1; div /= 2) {
        int n = R / div;
        if (n < 64) continue;
        set[nset++] = (rsetting){ .size = n, .sss = 1, .taps = div == 1 ? 33 : 17 };
        set[nset++] = (rsetting){ .size = n, .sss = 0, .taps = 17 };
        if (n == 512) {
            static const int taps[] = { 7, 11, 25, 33 };
            for (unsigned q = 0; q < sizeof taps / sizeof taps[0]; q++)
                set[nset++] = (rsetting){ .size = n, .sss = 1, .taps = taps[q] };
        }
    }
    int frames = o->runs < 5 ? o->runs : 5;
    size_t nref = (size_t)R * R;
    uint8_t *ref = malloc(nref * 3), *img = malloc(nref * 3), *mask = malloc(nref);
    int *sat = malloc(sizeof(int) * ((size_t)R + 1) * (R + 1));
    unsigned *hist = malloc(sizeof(unsigned) * 64 * HBINS);
    double white[3], one[3] = { 1, 1, 1 };
    skin_linear_srgb_to_xyz(one, white);
    if (!ref || !img || !mask || !sat || !hist) {
        rc = -1;
        snprintf(err, errlen, "render: out of memory");
        goto done;
    }
    /* One sample per pixel throughout: the sweep compares SSS settings, and
     * 4x MSAA would only multiply every frame's cost (and the reference's
     * memory) without changing that comparison. */
    rnd_view vref = { .width = R, .height = R, .sss_taps = 33, .msaa = 1 };
    if (rnd_render(r, s, &st, &vref, ref, msg, sizeof msg) < 0) goto gl_fail;
    /* Errors from one (deterministic) frame per setting, then timing with
     * the settings interleaved. */
    for (int k = 0; k < nset; k++) {
        rnd_view v = { .width = set[k].size, .height = set[k].size, .no_sss = !set[k].sss, .sss_taps = set[k].taps,
                       .msaa = 1 };
        if (rnd_render(r, s, &st, &v, img, msg, sizeof msg) < 0) goto gl_fail;
        int e = (R + set[k].size - 1) / set[k].size + 1;
        skin_mask(ref, R, e, mask, sat);
        memset(hist, 0, sizeof(unsigned) * 64 * HBINS);
        cmp_job j = { .ref = ref, .img = img, .mask = mask, .R = R, .n = set[k].size, .white = white, .hist = hist };
        j.chunk = R / 64 + 1;
        rig_pool_run(cli_pool(), R, j.chunk, cmp_rows, &j);
        double se = 0, ds = 0, dm = 0;
        size_t cnt = 0;
        for (int q = 0; q < 64; q++) {
            se += j.se[q];
            ds += j.desum[q];
            cnt += j.cnt[q];
            if (j.demax[q] > dm) dm = j.demax[q];
        }
        double mse = cnt ? se / (3.0 * cnt) : NAN;
        set[k].psnr = mse > 0 ? 10 * log10(255.0 * 255.0 / mse) : INFINITY;
        set[k].demax = dm;
        set[k].demean = cnt ? ds / cnt : NAN;
        set[k].npix = cnt;
        /* 99th percentile: the upper edge of the bin where the count passes it. */
        size_t target = (size_t)ceil(0.99 * (double)cnt), run = 0;
        set[k].dep99 = 0;
        for (int b = 0; b < HBINS && cnt; b++) {
            for (int q = 0; q < 64; q++) run += hist[(size_t)q * HBINS + b];
            if (run >= target) {
                set[k].dep99 = b == 0 && dm == 0 ? 0 : (b + 1) * HBIN;
                break;
            }
        }
    }
    for (int f = -1; f < frames; f++)
        for (int k = 0; k < nset; k++) {
            rnd_view v = { .width = set[k].size, .height = set[k].size, .no_sss = !set[k].sss, .sss_taps = set[k].taps,
                           .msaa = 1 };
            double t0 = cli_now();
            if (rnd_render(r, s, &st, &v, img, msg, sizeof msg) < 0) goto gl_fail;
            if (f >= 0) set[k].t[f] = (cli_now() - t0) * 1e3;
        }
    for (int k = 0; k < nset; k++) {
        cli_pareto_row *row = set[k].sss ? cli_pareto_add(t, "render", "%d² SSS %d taps", set[k].size, set[k].taps)
                                         : cli_pareto_add(t, "render", "%d² no SSS", set[k].size);
        if (!row) {
            rc = -1;
            snprintf(err, errlen, "out of memory");
            goto done;
        }
        row->is_default = set[k].sss && set[k].size == 512 && set[k].taps == 17;
        row->is_reference = set[k].sss && set[k].size == R && set[k].taps == 33;
        snprintf(row->time_what, sizeof row->time_what, "rnd_render, 1 head");
        row->v[CLI_PARETO_F_TIME_MS] = cli_pareto_median_ms(set[k].t, frames);
        row->v[CLI_PARETO_F_PSNR] = set[k].psnr;
        row->v[CLI_PARETO_F_DE_MEAN_MODEL] = set[k].demean;
        row->v[CLI_PARETO_F_DE_MAX_MODEL] = set[k].demax;
        row->v[CLI_PARETO_F_DE_P99] = set[k].dep99;
        snprintf(row->note, sizeof row->note, "%zu skin px (eroded %d px)", set[k].npix,
                 (R + set[k].size - 1) / set[k].size + 1);
    }
    cli_pareto_header(t, "render",
                      "render size and SSS (%s, %s): one head, happiness 0.7, %dx%d basis; each frame upsampled "
                      "bilinearly to %dx%d and compared with the %dx%d SSS render over the skin (not background, "
                      "eroded): PSNR of 8-bit sRGB, CIEDE2000 mean/max/99th percentile (D65 white; the max sits on geometric edges "
                      "inside the skin); the reference uses 33 SSS taps, the others 17 (the default) unless stated",
                      rnd_renderer_platform(r), rnd_renderer_gl_renderer(r), s->basis_width, s->basis_height, R, R, R, R);
    goto done;
gl_fail:
    rc = -1;
    snprintf(err, errlen, "render: %s", msg);
done:
    rnd_renderer_forget_subject(r, s);
    rnd_renderer_destroy(r);
    free(ref);
    free(img);
    free(mask);
    free(sat);
    free(hist);
    return rc;
}

