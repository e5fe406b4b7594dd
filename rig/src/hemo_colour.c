/* The one hemoglobin -> colour mapping (docs/MODEL.md section 7):
 * every preview of a Chd map — blush synth, eval --preview, render's map
 * output, blush-client watch's PNGs — and, through its twin
 * client/web/colour.js, the browser viewer. test_hemo_colour holds the two
 * equal value for value. */
#include "rig.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* Six stops from black through purple and red to pale yellow (a
 * magma-like ramp): lightness rises monotonically, so more blood reads as
 * brighter and warmer also in greyscale print. Linear in between. */
static const uint8_t STOPS[6][3] = {
    { 0, 0, 4 }, { 59, 15, 112 }, { 140, 41, 129 }, { 222, 73, 104 }, { 254, 159, 109 }, { 252, 253, 191 },
};

int rig_hemoglobin_level(double chd, double lo, double hi)
{
    /* NaN and values at or below lo are level 0, as are bad ranges (the
     * callers check ranges; a preview never traps). The arithmetic is in
     * double, in this order, so that JavaScript gets the same level. */
    if (!(hi > lo) || !(chd > lo)) return 0;
    double q = (chd - lo) / (hi - lo) * 255.0;
    if (q >= 255.0) return 255;
    return (int)floor(q + 0.5);
}

void rig_hemoglobin_ramp(int level, uint8_t rgb[3])
{
    if (level < 0) level = 0;
    if (level > 255) level = 255;
    double x = (double)level / 255.0 * 5.0;
    int k = (int)floor(x);
    if (k > 4) k = 4;
    double f = x - k;
    for (int c = 0; c < 3; c++) rgb[c] = (uint8_t)floor(STOPS[k][c] * (1.0 - f) + STOPS[k + 1][c] * f + 0.5);
}

void rig_hemoglobin_colour(double chd, double lo, double hi, uint8_t rgb[3])
{
    rig_hemoglobin_ramp(rig_hemoglobin_level(chd, lo, hi), rgb);
}

int rig_hemoglobin_range_parse(const char *s, double *lo, double *hi)
{
    if (!s) return RIG_EINVAL;
    char *end;
    double a = strtod(s, &end);
    if (end == s || *end != ':') return RIG_EINVAL;
    const char *b = end + 1;
    double c = strtod(b, &end);
    if (end == b || *end || !isfinite(a) || !isfinite(c) || !(c > a)) return RIG_EINVAL;
    *lo = a;
    *hi = c;
    return 0;
}

/* A 3×5 digit font for the colour bar's two labels: the previews need
 * only digits, '.' and '-', and a bitmap keeps rig/ free of a text library. */
static const uint8_t DIGITS[13][5] = {
    { 7, 5, 5, 5, 7 }, { 2, 6, 2, 2, 7 }, { 7, 1, 7, 4, 7 }, { 7, 1, 7, 1, 7 }, { 5, 5, 7, 1, 1 },
    { 7, 4, 7, 1, 7 }, { 7, 4, 7, 5, 7 }, { 7, 1, 1, 1, 1 }, { 7, 5, 7, 5, 7 }, { 7, 5, 7, 1, 7 },
    { 0, 0, 0, 0, 2 }, { 0, 0, 7, 0, 0 }, { 0, 0, 0, 0, 0 },
};

static void label(uint8_t *px, int W, int H, int x, int y, int s, const char *t)
{
    for (; *t; t++, x += 4 * s) {
        int g = *t >= '0' && *t <= '9' ? *t - '0' : *t == '.' ? 10 : *t == '-' ? 11 : 12;
        for (int r = 0; r < 5; r++)
            for (int b = 0; b < 3; b++)
                if (DIGITS[g][r] & (4 >> b))
                    for (int dy = 0; dy < s; dy++)
                        for (int dx = 0; dx < s; dx++) {
                            int X = x + b * s + dx, Y = y + r * s + dy;
                            if (X < 0 || Y < 0 || X >= W || Y >= H) continue;
                            uint8_t *p = px + ((size_t)Y * (size_t)W + (size_t)X) * 3;
                            p[0] = p[1] = p[2] = 230;
                        }
    }
}

int rig_hemoglobin_preview_bar_width(int w, int h)
{
    int s = h >= 256 ? 2 : 1;
    int bar = w / 16 < 8 ? 8 : w / 16;
    return 2 * s + bar + 2 * s + 4 * 4 * s + 2 * s; /* gap, bar, gap, 4 glyphs, margin */
}

int rig_hemoglobin_preview(const float *map, int w, int h, double lo, double hi, int with_bar,
                           uint8_t **out, int *out_w, rig_error *err)
{
    *out = NULL;
    *out_w = 0;
    if (w <= 0 || h <= 0 || !(hi > lo) || !isfinite(lo) || !isfinite(hi))
        return rig_error_set(err, RIG_EINVAL, "hemoglobin preview: bad size %dx%d or range %g:%g", w, h, lo, hi);
    int extra = with_bar ? rig_hemoglobin_preview_bar_width(w, h) : 0;
    int W = w + extra;
    uint8_t *px = calloc((size_t)W * (size_t)h, 3);
    if (!px) return rig_error_set(err, RIG_ENOMEM, "hemoglobin preview: out of memory");
    uint8_t lut[256][3];
    for (int i = 0; i < 256; i++) rig_hemoglobin_ramp(i, lut[i]);
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++)
            memcpy(px + ((size_t)y * W + x) * 3, lut[rig_hemoglobin_level(map[(size_t)y * w + x], lo, hi)], 3);
    if (with_bar) {
        /* Dark grey panel; the bar runs from hi at the top to lo at the
         * bottom, labelled with both ends of the range. */
        int s = h >= 256 ? 2 : 1, bar = w / 16 < 8 ? 8 : w / 16, x0 = w + 2 * s;
        for (int y = 0; y < h; y++)
            for (int x = w; x < W; x++) px[((size_t)y * W + x) * 3] = px[((size_t)y * W + x) * 3 + 1] =
                                            px[((size_t)y * W + x) * 3 + 2] = 38;
        for (int y = 0; y < h; y++) {
            int lev = h > 1 ? (int)floor((double)(h - 1 - y) / (double)(h - 1) * 255.0 + 0.5) : 255;
            for (int x = x0; x < x0 + bar; x++) memcpy(px + ((size_t)y * W + x) * 3, lut[lev], 3);
        }
        char a[16], b[16];
        snprintf(a, sizeof a, "%.3g", hi);
        snprintf(b, sizeof b, "%.3g", lo);
        a[4] = b[4] = 0; /* four glyphs fit */
        label(px, W, h, x0 + bar + 2 * s, 0, s, a);
        label(px, W, h, x0 + bar + 2 * s, h - 5 * s, s, b);
    }
    *out = px;
    *out_w = W;
    return 0;
}

int rig_hemoglobin_preview_png(const char *path, const float *map, int w, int h, double lo, double hi,
                               rig_error *err)
{
    uint8_t *px;
    int W;
    rig_error e = { 0 };
    int rc = rig_hemoglobin_preview(map, w, h, lo, hi, 1, &px, &W, &e);
    if (rc < 0) return rig_error_set(err, rc, "%s: %s", path, e.msg);
    rc = rig_png_write(path, W, h, 3, px, err);
    free(px);
    return rc;
}

/* The skin table's edges (skin.h SKIN_CHD_MAX 0.32, SKIN_CM_MAX 0.5; rig
 * does not depend on skin): exact zero, or within 3 % of the top, which
 * is where a projected colour lands. */
int rig_neutral_unlike_skin(const float *hemoglobin, const float *melanin, size_t n, double *edge_share)
{
    size_t edge = 0;
    for (size_t i = 0; i < n; i++) {
        float h = hemoglobin[i];
        int e = !(h > 1e-6f) || h >= 0.97f * 0.32f;
        if (melanin) {
            float m = melanin[i];
            e |= !(m > 1e-6f) || m >= 0.97f * 0.5f;
        }
        edge += (size_t)e;
    }
    double share = n ? (double)edge / (double)n : 0.0;
    if (edge_share) *edge_share = share;
    return share > RIG_UNLIKE_SKIN_SHARE;
}
