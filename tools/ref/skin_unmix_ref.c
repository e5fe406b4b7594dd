/* The exhaustive unmix: the skin model's colour-to-chromophore inverse as
 * it was first written, kept as the reference `blush bench unmix` times the
 * product's fast path against (bench and tests only, never the product).
 *
 * Per pixel: along each of 64 rows of constant Chd lightness falls strictly
 * with melanin, so the row's best Cm follows from inverting L* by
 * bisection; the rows' chroma misfits rank Chd. The best two rows seed
 * damped Gauss-Newton steps in CIELAB with central-difference derivatives
 * (up to 60 iterations), then a Nelder-Mead on CIEDE2000 (up to 60 more),
 * and the better of the two answers is kept. With shading the table colour
 * is scaled to the pixel's luminance first and the starts come from a
 * 16 x 32 grid instead. Every evaluation goes through skin_lut_sample, the
 * public sampler. */

#include "skin_unmix_ref.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

/* Start search: ROWS rows of constant Chd, SAMPLES along Cm in each. */
#define UNMIX_ROWS 64
#define UNMIX_SAMPLES 128
#define UNMIX_ITERS 60

typedef struct unmix_ctx {
    const skin_lut *lut;
    double lo, hi; /* texel-centre box */
    double white[3];
    double grid_lab[UNMIX_ROWS][UNMIX_SAMPLES][3];
    const float *rgb;
    float *cm, *chd, *res, *shading; /* shading non-NULL: fit a per-pixel scale too */
    size_t n;
    /* per chunk stats, merged after */
    size_t *oog;
    double *maxres, *sumres;
    int chunk;
} unmix_ctx;

/* Table colour at (u, v) in CIELAB; with ty > 0 scaled first to luminance
 * ty (the shading fit: the scale that matches the pixel's luminance). */
static void lab_at(const unmix_ctx *c, double ty, double u, double v, double lab[3])
{
    float rgb[3];
    double r[3], xyz[3];
    /* Sample in (u, v) directly: same as skin_lut_sample after its cbrt. */
    float cm = (float)(SKIN_CM_MAX * u * u * u), chd = (float)(SKIN_CHD_MAX * v * v * v);
    skin_lut_sample(c->lut, cm, chd, rgb);
    for (int k = 0; k < 3; k++) r[k] = rgb[k];
    skin_linear_srgb_to_xyz(r, xyz);
    if (ty > 0 && xyz[1] > 1e-9) {
        double k = ty / xyz[1];
        for (int q = 0; q < 3; q++) xyz[q] *= k;
    }
    skin_xyz_to_lab(xyz, c->white, lab);
}

static double dist2(const double a[3], const double b[3])
{
    double d0 = a[0] - b[0], d1 = a[1] - b[1], d2 = a[2] - b[2];
    return d0 * d0 + d1 * d1 + d2 * d2;
}

static double clampbox(const unmix_ctx *c, double x) { return x < c->lo ? c->lo : x > c->hi ? c->hi : x; }

/* Parameter for a table coordinate, the clamp band's middle at the edges. */
static double param_of(const unmix_ctx *c, double u, double max)
{
    const double eps = 1e-6;
    if (u <= c->lo + eps) return 0.5 * max * c->lo * c->lo * c->lo;
    if (u >= c->hi - eps) return 0.5 * max * (c->hi * c->hi * c->hi + 1.0);
    return max * u * u * u;
}

/* Levenberg-Marquardt from (u, v); returns the final squared distance. */
static double refine(const unmix_ctx *c, double ty, const double target[3], double *pu, double *pv)
{
    double u = *pu, v = *pv, lab[3], lam = 1e-3;
    lab_at(c, ty, u, v, lab);
    double cost = dist2(lab, target);
    /* Central differences narrower than one texel (1/N) but far above
     * float rounding. */
    const double h = 0.25 / c->lut->size;
    for (int it = 0; it < UNMIX_ITERS && cost > 1e-12; it++) {
        double lu0[3], lu1[3], lv0[3], lv1[3], ju[3], jv[3];
        double ua = clampbox(c, u - h), ub = clampbox(c, u + h), va = clampbox(c, v - h), vb = clampbox(c, v + h);
        lab_at(c, ty, ua, v, lu0);
        lab_at(c, ty, ub, v, lu1);
        lab_at(c, ty, u, va, lv0);
        lab_at(c, ty, u, vb, lv1);
        for (int k = 0; k < 3; k++) {
            ju[k] = (lu1[k] - lu0[k]) / (ub - ua);
            jv[k] = (lv1[k] - lv0[k]) / (vb - va);
        }
        double a = 0, b = 0, d = 0, gu = 0, gv = 0;
        for (int k = 0; k < 3; k++) {
            double r = lab[k] - target[k];
            a += ju[k] * ju[k];
            b += ju[k] * jv[k];
            d += jv[k] * jv[k];
            gu += ju[k] * r;
            gv += jv[k] * r;
        }
        int accepted = 0;
        for (int tries = 0; tries < 8 && !accepted; tries++) {
            double a2 = a + lam * (a + 1e-9), d2 = d + lam * (d + 1e-9), det = a2 * d2 - b * b;
            if (!(det > 0)) { lam *= 10; continue; }
            double du = -(d2 * gu - b * gv) / det, dv = -(a2 * gv - b * gu) / det;
            double nu = clampbox(c, u + du), nv = clampbox(c, v + dv), nl[3];
            lab_at(c, ty, nu, nv, nl);
            double ncost = dist2(nl, target);
            if (ncost < cost) {
                double step = fabs(nu - u) + fabs(nv - v);
                u = nu;
                v = nv;
                cost = ncost;
                memcpy(lab, nl, sizeof lab);
                lam = lam > 1e-7 ? lam * 0.3 : lam;
                accepted = 1;
                if (step < 1e-9) it = UNMIX_ITERS;
            } else {
                lam *= 10;
            }
        }
        if (!accepted) break;
    }
    *pu = u;
    *pv = v;
    return cost;
}

/* Nelder-Mead on CIEDE2000 itself from the CIELAB optimum: the reported
 * residual is ΔE2000, so that is what the last steps minimise (CIELAB
 * distance weighs lightness and chroma differently and leaves up to ~0.5
 * ΔE2000 behind on skin colours). Returns the final ΔE2000. */
static double polish_de2000(const unmix_ctx *c, double ty, const double target[3], double *pu, double *pv)
{
    double s[3][2], f[3], lab[3];
    const double step = 0.5 / c->lut->size;
    for (int i = 0; i < 3; i++) {
        s[i][0] = clampbox(c, *pu + (i == 1 ? step : 0));
        s[i][1] = clampbox(c, *pv + (i == 2 ? step : 0));
        if (i && s[i][0] == s[0][0] && s[i][1] == s[0][1]) s[i][i - 1] = clampbox(c, s[i][i - 1] - step);
        lab_at(c, ty, s[i][0], s[i][1], lab);
        f[i] = skin_ciede2000(lab, target);
    }
    for (int it = 0; it < UNMIX_ITERS; it++) {
        for (int i = 1; i < 3; i++)
            for (int j = i; j > 0 && f[j] < f[j - 1]; j--) {
                double tf = f[j], t0 = s[j][0], t1 = s[j][1];
                f[j] = f[j - 1]; s[j][0] = s[j - 1][0]; s[j][1] = s[j - 1][1];
                f[j - 1] = tf; s[j - 1][0] = t0; s[j - 1][1] = t1;
            }
        if (fabs(s[2][0] - s[0][0]) + fabs(s[2][1] - s[0][1]) < 1e-7) break;
        double cu = 0.5 * (s[0][0] + s[1][0]), cv = 0.5 * (s[0][1] + s[1][1]);
        double ru = clampbox(c, 2 * cu - s[2][0]), rv = clampbox(c, 2 * cv - s[2][1]);
        lab_at(c, ty, ru, rv, lab);
        double fr = skin_ciede2000(lab, target);
        if (fr < f[0]) {
            double eu = clampbox(c, 3 * cu - 2 * s[2][0]), ev = clampbox(c, 3 * cv - 2 * s[2][1]);
            lab_at(c, ty, eu, ev, lab);
            double fe = skin_ciede2000(lab, target);
            if (fe < fr) { s[2][0] = eu; s[2][1] = ev; f[2] = fe; }
            else { s[2][0] = ru; s[2][1] = rv; f[2] = fr; }
        } else if (fr < f[1]) {
            s[2][0] = ru; s[2][1] = rv; f[2] = fr;
        } else {
            double ku = 0.5 * (cu + s[2][0]), kv = 0.5 * (cv + s[2][1]);
            lab_at(c, ty, ku, kv, lab);
            double fk = skin_ciede2000(lab, target);
            if (fk < f[2]) { s[2][0] = ku; s[2][1] = kv; f[2] = fk; }
            else
                for (int i = 1; i < 3; i++) {
                    s[i][0] = 0.5 * (s[0][0] + s[i][0]);
                    s[i][1] = 0.5 * (s[0][1] + s[i][1]);
                    lab_at(c, ty, s[i][0], s[i][1], lab);
                    f[i] = skin_ciede2000(lab, target);
                }
        }
    }
    int b = f[1] < f[0] ? (f[2] < f[1] ? 2 : 1) : (f[2] < f[0] ? 2 : 0);
    *pu = s[b][0];
    *pv = s[b][1];
    return f[b];
}

static void unmix_chunk(void *ctx, int begin, int end)
{
    unmix_ctx *c = ctx;
    int chunk = begin / c->chunk;
    size_t oog = 0;
    double maxres = 0, sumres = 0;
    for (int ci = begin; ci < end; ci++) {
        size_t lo = (size_t)ci * 1024, hi = lo + 1024 < c->n ? lo + 1024 : c->n;
        for (size_t i = lo; i < hi; i++) {
            double rgb[3] = { c->rgb[3 * i], c->rgb[3 * i + 1], c->rgb[3 * i + 2] }, xyz[3], target[3];
            skin_linear_srgb_to_xyz(rgb, xyz);
            skin_xyz_to_lab(xyz, c->white, target);
            /* With shading the table colour is scaled to the pixel's Y, so
             * only chromaticity is fitted; the scale is the shading. */
            double ty = c->shading ? (xyz[1] > 1e-9 ? xyz[1] : 1e-9) : 0;
            /* Per row: invert L* along u, score the chroma misfit. */
            int best[2] = { 0, 0 };
            double bd[2] = { INFINITY, INFINITY }, bu0[2] = { c->lo, c->lo };
            /* Shading: lightness says nothing, so start from the best two of
             * a coarse grid of the table scaled to the pixel's luminance. */
            for (int r = 0; c->shading && r < UNMIX_ROWS; r += 4)
                for (int k = 0; k < UNMIX_SAMPLES; k += 4) {
                    double u = c->lo + (c->hi - c->lo) * k / (double)(UNMIX_SAMPLES - 1), l[3];
                    lab_at(c, ty, u, c->lo + (c->hi - c->lo) * r / (double)(UNMIX_ROWS - 1), l);
                    double dd = dist2(l, target);
                    if (dd < bd[0]) { bd[1] = bd[0]; best[1] = best[0]; bu0[1] = bu0[0]; bd[0] = dd; best[0] = r; bu0[0] = u; }
                    else if (dd < bd[1]) { bd[1] = dd; best[1] = r; bu0[1] = u; }
                }
            for (int r = 0; !c->shading && r < UNMIX_ROWS; r++) {
                double (*row)[3] = c->grid_lab[r];
                int k0 = 0, k1 = UNMIX_SAMPLES - 1;
                double t;
                if (target[0] >= row[0][0]) { k1 = 1; t = 0; }
                else if (target[0] <= row[UNMIX_SAMPLES - 1][0]) { k0 = UNMIX_SAMPLES - 2; t = 1; }
                else {
                    while (k1 - k0 > 1) {
                        int m = (k0 + k1) / 2;
                        if (row[m][0] >= target[0]) k0 = m; else k1 = m;
                    }
                    double dl = row[k0][0] - row[k1][0];
                    t = dl > 0 ? (row[k0][0] - target[0]) / dl : 0;
                }
                k1 = k0 + 1;
                double l[3];
                for (int q = 0; q < 3; q++) l[q] = row[k0][q] + t * (row[k1][q] - row[k0][q]);
                double dd = dist2(l, target);
                double u = c->lo + (c->hi - c->lo) * (k0 + t) / (UNMIX_SAMPLES - 1);
                if (dd < bd[0]) { bd[1] = bd[0]; best[1] = best[0]; bu0[1] = bu0[0]; bd[0] = dd; best[0] = r; bu0[0] = u; }
                else if (dd < bd[1]) { bd[1] = dd; best[1] = r; bu0[1] = u; }
            }
            double bu = 0, bv = 0, bcost = INFINITY;
            for (int s = 0; s < 2; s++) {
                double u = bu0[s];
                double v = c->lo + (c->hi - c->lo) * best[s] / (double)(UNMIX_ROWS - 1);
                refine(c, ty, target, &u, &v);
                double cost = polish_de2000(c, ty, target, &u, &v);
                if (cost < bcost) { bcost = cost; bu = u; bv = v; }
            }
            c->cm[i] = (float)param_of(c, bu, SKIN_CM_MAX);
            c->chd[i] = (float)param_of(c, bv, SKIN_CHD_MAX);
            double fit[3];
            lab_at(c, ty, bu, bv, fit);
            double de = skin_ciede2000(fit, target);
            if (c->res) c->res[i] = (float)de;
            if (c->shading) {
                float a[3];
                skin_lut_sample(c->lut, c->cm[i], c->chd[i], a);
                double ya = 0.2126729 * a[0] + 0.7151522 * a[1] + 0.0721750 * a[2];
                c->shading[i] = (float)(ya > 1e-9 ? xyz[1] / ya : 0);
            }
            if (de > SKIN_UNMIX_GAMUT_DE) oog++;
            if (de > maxres) maxres = de;
            sumres += de;
        }
    }
    /* Chunks of one pool call are disjoint ranges; one slot per chunk. */
    c->oog[chunk] = oog;
    c->maxres[chunk] = maxres;
    c->sumres[chunk] = sumres;
}

int skin_unmix_ref(const skin_lut *lut, const float *rgb, size_t n, rig_pool *pool, float *cm, float *chd,
                   float *residual_de, float *shading, skin_unmix_stats *stats, rig_error *err)
{
    if (stats) memset(stats, 0, sizeof *stats);
    if (!lut || !lut->rgb || lut->size < 2 || !rgb || !cm || !chd)
        return rig_error_set(err, RIG_EINVAL, "unmix reference: NULL argument");
    for (size_t i = 0; i < 3 * n; i++)
        if (!isfinite(rgb[i]))
            return rig_error_set(err, RIG_EINVAL, "unmix reference: pixel %zu has a non-finite value", i / 3);
    int rc = 0;
    unmix_ctx *c = calloc(1, sizeof *c);
    if (!c) return rig_error_set(err, RIG_ENOMEM, "unmix reference: out of memory");
    c->lut = lut;
    c->lo = 0.5 / lut->size;
    c->hi = 1.0 - 0.5 / lut->size;
    if ((rc = skin_white_xyz(c->white, err)) < 0) goto done;
    for (int r = 0; r < UNMIX_ROWS; r++)
        for (int k = 0; k < UNMIX_SAMPLES; k++)
            lab_at(c, 0, c->lo + (c->hi - c->lo) * k / (double)(UNMIX_SAMPLES - 1),
                   c->lo + (c->hi - c->lo) * r / (double)(UNMIX_ROWS - 1), c->grid_lab[r][k]);
    c->rgb = rgb;
    c->cm = cm;
    c->chd = chd;
    c->res = residual_de;
    c->shading = shading;
    c->n = n;
    int nblocks = (int)((n + 1023) / 1024);
    c->chunk = 4;
    int nchunks = (nblocks + c->chunk - 1) / c->chunk;
    c->oog = calloc((size_t)nchunks + 1, sizeof *c->oog);
    c->maxres = calloc((size_t)nchunks + 1, sizeof *c->maxres);
    c->sumres = calloc((size_t)nchunks + 1, sizeof *c->sumres);
    if (!c->oog || !c->maxres || !c->sumres) {
        rc = rig_error_set(err, RIG_ENOMEM, "unmix reference: out of memory");
        goto done;
    }
    if (nblocks) rig_pool_run(pool, nblocks, c->chunk, unmix_chunk, c);
    if (stats) {
        stats->pixels = n;
        double sum = 0;
        for (int k = 0; k < nchunks; k++) {
            stats->out_of_gamut += c->oog[k];
            if (c->maxres[k] > stats->max_residual_de) stats->max_residual_de = c->maxres[k];
            sum += c->sumres[k];
        }
        stats->mean_residual_de = n ? sum / (double)n : 0;
    }
done:
    if (c) {
        free(c->oog);
        free(c->maxres);
        free(c->sumres);
    }
    free(c);
    return rc;
}
