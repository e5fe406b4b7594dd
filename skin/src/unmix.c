/* Colour to chromophores: inverting the albedo LUT.
 *
 * The table maps the unit square (u, v) = (cbrt(Cm/0.5), cbrt(Chd/0.32))
 * onto a surface in colour space. Per pixel the answer is the (u, v) whose
 * bilinear table colour is nearest to the pixel in CIEDE2000 (the reported
 * metric); a colour the table cannot reach ends at the closest reachable
 * one, its residual is reported and pixels above SKIN_UNMIX_GAMUT_DE are
 * counted. Because the search runs on the same bilinear table that
 * `skin_albedo_eval` samples, maps → albedo → unmix returns the maps
 * wherever the table is one-to-one.
 *
 * A lookup, then a few Newton steps:
 *
 *  1. Start. Under a dark epidermis the whole Chd axis moves the colour by
 *     well under 1 ΔE while Cm moves it by tens, so a nearest-sample start
 *     cannot place Chd. Instead, along each of 64 precomputed rows of
 *     constant Chd, lightness falls strictly with melanin (melanin absorbs
 *     at every wavelength), so the row's best Cm follows from inverting L*
 *     by bisection; the rows' chroma misfits rank Chd and the best two rows
 *     are the starts. With shading (photographs) lightness is free, and the
 *     starts are the best two of a 16 x 32 grid compared at the pixel's
 *     luminance, from precomputed chromaticities (no cube root per sample).
 *  2. Damped Gauss-Newton (Levenberg-Marquardt) on the CIELAB distance, with
 *     the exact derivatives of the bilinear table (the XYZ of the four
 *     texels, the chain rule through the CIELAB cube root), constrained to
 *     the square. A colour on the table converges in a few steps to a match
 *     far below 0.001 ΔE, and is done.
 *  3. Otherwise (off the table, or a fold), the same steps on CIEDE2000
 *     itself, written as the length of a 3-vector (its lightness, chroma
 *     and hue terms, the rotation term folded in by a 2 x 2 Cholesky
 *     factor), so that Gauss-Newton applies; the vector's derivatives come
 *     from differences along the table's exact CIELAB tangents. CIELAB
 *     distance weighs lightness and chroma differently, so its optimum
 *     leaves up to ~0.5 ΔE2000 behind on skin colours; this step removes
 *     that. The second start is refined only when the first did not match;
 *     a colour still off the table gets starts on the Chd = 0 and Chd = max
 *     edges, where CIEDE2000 (weighing blood's hue shift differently from
 *     CIELAB) often has its better optimum.
 *
 * A pixel whose predecessor in its block matched first tries a few CIELAB
 * steps from that answer (neighbours are alike); a match ends the search.
 * Only without shading: there L* pins melanin, so a match is the match;
 * with shading the table's chromaticities fold (two (Cm, Chd) of equal
 * chromaticity), and a warm start would keep the previous pixel's branch.
 * Blocks start afresh, so results do not depend on the thread count.
 *
 * The first version searched the same starts with difference derivatives
 * and a Nelder-Mead on CIEDE2000, about 50 times slower at the same
 * residuals; it is kept as the reference `blush bench unmix` measures this
 * against (tools/ref/skin_unmix_ref.c).
 *
 * The search box is the texel-centre square [0.5/N, 1 - 0.5/N]²: outside it
 * the clamping sampler is flat, so a start there would see no gradient, and
 * every value in such a band gives the same colour. An answer on the box's
 * edge is therefore reported as the middle of its clamp band (in Cm or Chd),
 * which halves the worst error there: with N = 96 the top band of each axis
 * is 1.55 % of its range and the error at most 0.78 %. */
#include "skin_internal.h"

#include <math.h>
#include <png.h>
#include <stdio.h>
#include <turbojpeg.h>
#include <stdlib.h>
#include <string.h>

/* Start search: ROWS rows of constant Chd, SAMPLES along Cm in each; with
 * shading every SHADE_STEP-th of both. */
#define UNMIX_ROWS 64
#define UNMIX_SAMPLES 128
#define UNMIX_LBINS 512
#define SHADE_STEP 4
#define SHADE_ROWS (UNMIX_ROWS / SHADE_STEP)
#define SHADE_SAMPLES (UNMIX_SAMPLES / SHADE_STEP)
/* Gauss-Newton iterations per stage: on-table colours take 3-6. */
#define UNMIX_ITERS 40
/* Steps from the previous pixel's answer before the full search. */
#define UNMIX_WARM_ITERS 6
/* A CIELAB distance below this (squared, ΔE76²) is a match: step 3 is
 * skipped. 1e-8 is 1e-4 ΔE, far below what any image stores. */
#define UNMIX_MATCH2 1e-8
/* A fit missing by more than this ΔE2000 is off the table: starts on the
 * table's Chd edges too. */
#define UNMIX_OFF_DE 0.05
/* ... and from the edge's line-search optimum the 2-D steps run when it is
 * within this of the best so far. */
#define UNMIX_EDGE_DE 0.3
/* Pixels per block (one stats slot each) and blocks per pool call between
 * two progress reports. */
#define UNMIX_BLOCK 1024
#define UNMIX_SLICE 8

/* CIELAB's f and its constants (skin_xyz_to_lab). */
#define LAB_E (216.0 / 24389.0)
#define LAB_K (24389.0 / 27.0)

typedef struct unmix_ctx {
    const skin_lut *lut;
    int size;
    double lo, hi; /* texel-centre box */
    double white[3];
    double *xyz; /* size² texels' XYZ: the table is linear in XYZ as in RGB */
    double grid_lab[UNMIX_ROWS][UNMIX_SAMPLES][3];
    /* Per row and L* bin (UNMIX_LBINS over 0-100): the last sample whose
     * L* is at or above the bin's top, -1 when none; the row's bracket for
     * any L* in the bin is at most a step or two on (replaces bisection). */
    int8_t lstart[UNMIX_ROWS][UNMIX_LBINS];
    /* Shading starts: per grid point X/(Y·Xn), Z/(Y·Zn) and their cube
     * roots, so the colour scaled to any luminance is exact in CIELAB. */
    double shade_q[SHADE_ROWS][SHADE_SAMPLES][4];
    const float *rgb;
    float *cm, *chd, *res, *shading; /* shading non-NULL: fit a per-pixel scale too */
    size_t n;
    int block0; /* first block of the current pool call */
    /* per block stats, merged after */
    size_t *oog;
    double *maxres, *sumres;
} unmix_ctx;

static double lab_f(double q) { return q > LAB_E ? cbrt(q) : (LAB_K * q + 16) / 116; }

/* Table colour at (u, v) in CIELAB, with ty > 0 scaled first to luminance ty
 * (the shading fit: the scale that matches the pixel's luminance), and its
 * derivatives in u and v (ju, jv may be NULL). (u, v) must be in the box. */
static void lab_jac(const unmix_ctx *c, double ty, double u, double v, double lab[3], double ju[3], double jv[3])
{
    const int n = c->size;
    double s = u * n - 0.5, t = v * n - 0.5;
    s = s < 0 ? 0 : s > n - 1 ? n - 1 : s;
    t = t < 0 ? 0 : t > n - 1 ? n - 1 : t;
    int i = (int)s, j = (int)t;
    if (i > n - 2) i = n - 2;
    if (j > n - 2) j = n - 2;
    double fs = s - i, ft = t - j;
    const double *p00 = c->xyz + ((size_t)j * n + i) * 3, *p01 = p00 + 3, *p10 = p00 + 3 * (size_t)n, *p11 = p10 + 3;
    double x[3], xu[3], xv[3];
    for (int k = 0; k < 3; k++) {
        double top = p00[k] + fs * (p01[k] - p00[k]), bot = p10[k] + fs * (p11[k] - p10[k]);
        x[k] = top + ft * (bot - top);
        xu[k] = n * ((p01[k] - p00[k]) + ft * ((p11[k] - p10[k]) - (p01[k] - p00[k])));
        xv[k] = n * (bot - top);
    }
    if (ty > 0 && x[1] > 1e-9) {
        /* x' = x·ty/Y: dx' = (dx·Y - x·dY)·ty/Y². */
        double k = ty / x[1], ku = -k * xu[1] / x[1], kv = -k * xv[1] / x[1];
        for (int q = 0; q < 3; q++) {
            xu[q] = k * xu[q] + x[q] * ku;
            xv[q] = k * xv[q] + x[q] * kv;
            x[q] *= k;
        }
    }
    double f[3], fd[3];
    for (int k = 0; k < 3; k++) {
        double q = x[k] / c->white[k];
        if (q > LAB_E) {
            f[k] = cbrt(q);
            fd[k] = f[k] / (3 * q) / c->white[k];
        } else {
            f[k] = (LAB_K * q + 16) / 116;
            fd[k] = LAB_K / 116 / c->white[k];
        }
    }
    lab[0] = 116 * f[1] - 16;
    lab[1] = 500 * (f[0] - f[1]);
    lab[2] = 200 * (f[1] - f[2]);
    if (!ju) return;
    double gu[3], gv[3];
    for (int k = 0; k < 3; k++) {
        gu[k] = fd[k] * xu[k];
        gv[k] = fd[k] * xv[k];
    }
    ju[0] = 116 * gu[1];
    ju[1] = 500 * (gu[0] - gu[1]);
    ju[2] = 200 * (gu[1] - gu[2]);
    jv[0] = 116 * gv[1];
    jv[1] = 500 * (gv[0] - gv[1]);
    jv[2] = 200 * (gv[1] - gv[2]);
}

/* Table colour at (u, v) in CIELAB through the public sampler, as
 * skin_albedo_eval gives it: the residual reported is of this colour. */
static void lab_at(const unmix_ctx *c, double ty, double u, double v, double lab[3])
{
    float rgb[3];
    double r[3], xyz[3];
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

/* CIEDE2000 of lab1 against lab2 (skin_ciede2000's formula, kL = kC = kH =
 * 1) as a vector r with |r| = ΔE2000: the terms tl, tc, th and RT enter as
 * tl² + tc² + th² + RT·tc·th = |(tl, tc + RT·th/2, th·sqrt(1 - RT²/4))|²
 * (|RT| <= 2, so the root is real). It runs a few times per step, so the
 * angles are handled as unit vectors: the hue difference's half-angle sine
 * from their dot and cross products, the mean hue as their bisector (the
 * formula's mean of h1' and h2' the short way round is exactly that), T's
 * cosines of multiples of it by angle addition; one atan2 remains, for the
 * rotation term's hue in degrees. The same value as skin_ciede2000 to
 * rounding, which still gives the residual that is reported. */
static void de2000_vec(const double lab1[3], const double lab2[3], double r[3])
{
    const double deg = M_PI / 180, p25 = 6103515625.0; /* 25^7 */
    double L1 = lab1[0], a1 = lab1[1], b1 = lab1[2], L2 = lab2[0], a2 = lab2[1], b2 = lab2[2];
    double C1 = sqrt(a1 * a1 + b1 * b1), C2 = sqrt(a2 * a2 + b2 * b2), Cb = (C1 + C2) / 2;
    double Cb2 = Cb * Cb, Cb7 = Cb2 * Cb2 * Cb2 * Cb, G = 0.5 * (1 - sqrt(Cb7 / (Cb7 + p25)));
    double a1p = (1 + G) * a1, a2p = (1 + G) * a2;
    double C1p = sqrt(a1p * a1p + b1 * b1), C2p = sqrt(a2p * a2p + b2 * b2);
    double dLp = L2 - L1, dCp = C2p - C1p, dHp = 0, ch, sh; /* ch, sh: cos, sin of the mean hue */
    if (C1p * C2p == 0) {
        /* One colour is grey: no hue difference, the mean hue is the other's. */
        double x = a1p + a2p, y = b1 + b2, m = sqrt(x * x + y * y);
        ch = m > 0 ? x / m : 1;
        sh = m > 0 ? y / m : 0;
    } else {
        double x1 = a1p / C1p, y1 = b1 / C1p, x2 = a2p / C2p, y2 = b2 / C2p;
        double cosd = x1 * x2 + y1 * y2, sind = x1 * y2 - y1 * x2; /* of h2' - h1' */
        double s2 = 0.5 * (1 - cosd);
        double shalf = sqrt(s2 > 0 ? s2 : 0) * (sind < 0 ? -1 : 1);
        dHp = 2 * sqrt(C1p * C2p) * shalf;
        double x = x1 + x2, y = y1 + y2, m = sqrt(x * x + y * y);
        if (m > 1e-12) { ch = x / m; sh = y / m; }
        else { ch = -y1; sh = x1; } /* opposite hues: either bisector; this one is h1' + 90° */
    }
    double Lbp = (L1 + L2) / 2, Cbp = (C1p + C2p) / 2;
    double c2 = 2 * ch * ch - 1, s2h = 2 * sh * ch, c3 = ch * (4 * ch * ch - 3), s3 = sh * (3 - 4 * sh * sh);
    double c4 = 2 * c2 * c2 - 1, s4 = 2 * s2h * c2;
    double T = 1 - 0.17 * (ch * cos(30 * deg) + sh * sin(30 * deg)) + 0.24 * c2 +
               0.32 * (c3 * cos(6 * deg) - s3 * sin(6 * deg)) - 0.20 * (c4 * cos(63 * deg) + s4 * sin(63 * deg));
    double hdeg = atan2(sh, ch) / deg;
    if (hdeg < 0) hdeg += 360;
    double e = (hdeg - 275) / 25, dtheta = 30 * deg * exp(-e * e);
    double Cbp2 = Cbp * Cbp, Cbp7 = Cbp2 * Cbp2 * Cbp2 * Cbp, RC = 2 * sqrt(Cbp7 / (Cbp7 + p25));
    double SL = 1 + 0.015 * (Lbp - 50) * (Lbp - 50) / sqrt(20 + (Lbp - 50) * (Lbp - 50));
    double SC = 1 + 0.045 * Cbp, SH = 1 + 0.015 * Cbp * T, RT = -sin(2 * dtheta) * RC;
    double tl = dLp / SL, tc = dCp / SC, th = dHp / SH, q = 1 - 0.25 * RT * RT;
    r[0] = tl;
    r[1] = tc + 0.5 * RT * th;
    r[2] = th * sqrt(q > 0 ? q : 0);
}

/* A residual function of (u, v) for the Gauss-Newton steps: the CIELAB
 * difference itself (de = 0) or the CIEDE2000 vector (de = 1). */
typedef struct fit_point {
    double u, v, lab[3], ju[3], jv[3];
    double r[3], ru[3], rv[3], cost; /* residual, its derivatives, |r|² */
} fit_point;

static void fit_eval(const unmix_ctx *c, double ty, const double target[3], int de, double u, double v, fit_point *p)
{
    p->u = u;
    p->v = v;
    lab_jac(c, ty, u, v, p->lab, p->ju, p->jv);
    if (!de) {
        for (int k = 0; k < 3; k++) {
            p->r[k] = p->lab[k] - target[k];
            p->ru[k] = p->ju[k];
            p->rv[k] = p->jv[k];
        }
    } else {
        /* Derivatives of the vector along the exact CIELAB tangents, by a
         * forward difference of 1e-4 ΔE-sized steps (far above rounding,
         * far below the curvature of the metric). */
        de2000_vec(p->lab, target, p->r);
        double nu = sqrt(dist2(p->ju, (double[3]){ 0, 0, 0 })), nv = sqrt(dist2(p->jv, (double[3]){ 0, 0, 0 }));
        double hu = nu > 0 ? 1e-4 / nu : 0, hv = nv > 0 ? 1e-4 / nv : 0, l[3], rr[3];
        for (int k = 0; k < 3; k++) l[k] = p->lab[k] + hu * p->ju[k];
        de2000_vec(l, target, rr);
        for (int k = 0; k < 3; k++) p->ru[k] = hu > 0 ? (rr[k] - p->r[k]) / hu : 0;
        for (int k = 0; k < 3; k++) l[k] = p->lab[k] + hv * p->jv[k];
        de2000_vec(l, target, rr);
        for (int k = 0; k < 3; k++) p->rv[k] = hv > 0 ? (rr[k] - p->r[k]) / hv : 0;
    }
    p->cost = p->r[0] * p->r[0] + p->r[1] * p->r[1] + p->r[2] * p->r[2];
}

/* Levenberg-Marquardt from (*pu, *pv), projected onto the box; returns the
 * final |r|² and leaves the point in *pu, *pv. hold 1 keeps u, 2 keeps v
 * (a line search along the other). */
static double gauss_newton_n(const unmix_ctx *c, double ty, const double target[3], int de, int hold, int maxit,
                             double *pu, double *pv)
{
    fit_point p, q;
    fit_eval(c, ty, target, de, *pu, *pv, &p);
    double lam = 1e-3;
    const double stop = de ? 1e-14 : 1e-16;
    for (int it = 0; it < maxit && p.cost > stop; it++) {
        double a = 0, b = 0, d = 0, gu = 0, gv = 0;
        for (int k = 0; k < 3; k++) {
            a += p.ru[k] * p.ru[k];
            b += p.ru[k] * p.rv[k];
            d += p.rv[k] * p.rv[k];
            gu += p.ru[k] * p.r[k];
            gv += p.rv[k] * p.r[k];
        }
        int accepted = 0;
        double step = 0, gain = 0;
        /* Active set: a coordinate on the box's edge whose descent leads
         * out stays there, and the step is Newton's in the other one
         * (projecting the 2-D step instead crawls along the edge). */
        int fu = hold == 1 || (p.u <= c->lo && gu > 0) || (p.u >= c->hi && gu < 0);
        int fv = hold == 2 || (p.v <= c->lo && gv > 0) || (p.v >= c->hi && gv < 0);
        if (fu && fv) break;
        for (int tries = 0; tries < 10 && !accepted; tries++) {
            double a2 = a + lam * (a + 1e-9), d2 = d + lam * (d + 1e-9), du, dv;
            if (fu) { du = 0; dv = -gv / d2; }
            else if (fv) { du = -gu / a2; dv = 0; }
            else {
                double det = a2 * d2 - b * b;
                if (!(det > 0)) { lam *= 10; continue; }
                du = -(d2 * gu - b * gv) / det;
                dv = -(a2 * gv - b * gu) / det;
            }
            double nu = clampbox(c, p.u + du), nv = clampbox(c, p.v + dv);
            step = fabs(nu - p.u) + fabs(nv - p.v);
            if (!(step > 0)) break;
            fit_eval(c, ty, target, de, nu, nv, &q);
            if (q.cost < p.cost) {
                gain = p.cost - q.cost;
                p = q;
                lam = lam > 1e-7 ? lam * 0.3 : lam;
                accepted = 1;
            } else {
                lam *= 10;
            }
        }
        /* Done when no step helps, the step is below float resolution of
         * the table coordinate, or the cost stalls (a minimum on a texel
         * border, where the bilinear pieces meet, is approached slowly:
         * in CIELAB a relative gain of 1e-7 in |r|², in CIEDE2000 a gain
         * of 1e-5 ΔE, since |r|² - |q|² = (|r| + |q|)(|r| - |q|)). */
        if (!accepted || step < 1e-10 || gain < (de ? 2e-5 * sqrt(p.cost) : 1e-7 * p.cost)) break;
    }
    *pu = p.u;
    *pv = p.v;
    return p.cost;
}

static double gauss_newton(const unmix_ctx *c, double ty, const double target[3], int de, int hold, double *pu,
                           double *pv)
{
    return gauss_newton_n(c, ty, target, de, hold, UNMIX_ITERS, pu, pv);
}

/* Step 3: Gauss-Newton on the CIEDE2000 vector. Off the table the optimum
 * often lies on a texel border, where the bilinear pieces meet and the
 * derivative across the border jumps: 2-D steps then zig-zag across it and
 * stall. So from a point on a border (a box edge counts too), line
 * searches along each axis in turn (the one along the border moves the
 * point on it) and a 2-D round again, until a round gains under 1e-5 ΔE;
 * returns |r|². */
static int on_border(const unmix_ctx *c, double u)
{
    double s = u * c->size - 0.5;
    return fabs(s - floor(s + 0.5)) < 1e-4;
}

static double polish_de2000(const unmix_ctx *c, double ty, const double target[3], double *pu, double *pv)
{
    double cost = gauss_newton(c, ty, target, 1, 0, pu, pv);
    for (int round = 0; round < 4 && (on_border(c, *pu) || on_border(c, *pv)); round++) {
        double before = cost;
        gauss_newton(c, ty, target, 1, 1, pu, pv);
        gauss_newton(c, ty, target, 1, 2, pu, pv);
        cost = gauss_newton(c, ty, target, 1, 0, pu, pv);
        if (sqrt(before) - sqrt(cost) < 1e-5) break;
    }
    return cost;
}

/* Keeps the best two (distance, row, u) candidates. */
static void keep_best(double dd, int r, double u, double bd[2], int best[2], double bu[2])
{
    if (dd < bd[0]) {
        bd[1] = bd[0]; best[1] = best[0]; bu[1] = bu[0];
        bd[0] = dd; best[0] = r; bu[0] = u;
    } else if (dd < bd[1]) {
        bd[1] = dd; best[1] = r; bu[1] = u;
    }
}

/* Stores pixel i's answer (u, v) and its residual, through the public
 * sampler as skin_albedo_eval gives it. */
static void finish_pixel(const unmix_ctx *c, size_t i, double ty, const double xyz[3], const double target[3],
                         double bu, double bv, size_t *oog, double *maxres, double *sumres)
{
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
    if (de > SKIN_UNMIX_GAMUT_DE) (*oog)++;
    if (de > *maxres) *maxres = de;
    *sumres += de;
}

static void unmix_block(const unmix_ctx *c, int blk)
{
    size_t oog = 0;
    double maxres = 0, sumres = 0;
    size_t lo = (size_t)blk * UNMIX_BLOCK, hi = lo + UNMIX_BLOCK < c->n ? lo + UNMIX_BLOCK : c->n;
    const double span = c->hi - c->lo;
    int warm = 0; /* the previous pixel of the block matched, at (wu, wv) */
    double wu = 0, wv = 0;
    for (size_t i = lo; i < hi; i++) {
        double rgb[3] = { c->rgb[3 * i], c->rgb[3 * i + 1], c->rgb[3 * i + 2] }, xyz[3], target[3];
        skin_linear_srgb_to_xyz(rgb, xyz);
        skin_xyz_to_lab(xyz, c->white, target);
        /* With shading the table colour is scaled to the pixel's Y, so
         * only chromaticity is fitted; the scale is the shading. */
        double ty = c->shading ? (xyz[1] > 1e-9 ? xyz[1] : 1e-9) : 0;
        if (warm) {
            /* The previous pixel matched: neighbours in an image are alike,
             * so a few steps from its answer usually match too (a match
             * is an answer: nothing is nearer than the colour itself). */
            double u = wu, v = wv;
            if (gauss_newton_n(c, ty, target, 0, 0, UNMIX_WARM_ITERS, &u, &v) < UNMIX_MATCH2) {
                wu = u;
                wv = v;
                finish_pixel(c, i, ty, xyz, target, u, v, &oog, &maxres, &sumres);
                continue;
            }
        }
        int best[2] = { 0, 0 };
        double bd[2] = { INFINITY, INFINITY }, bu0[2] = { c->lo, c->lo };
        double rowu[UNMIX_ROWS], rowl[UNMIX_ROWS][3]; /* each row's L*-matched point (no shading) */
        if (c->shading) {
            /* The grid's colours at luminance ty: L* is the pixel's, a* and
             * b* from the stored ratios (exactly lab_at's, no cube root
             * unless a ratio falls in CIELAB's linear part). */
            double cy = cbrt(ty), fy = lab_f(ty / c->white[1]);
            for (int r = 0; r < SHADE_ROWS; r++)
                for (int k = 0; k < SHADE_SAMPLES; k++) {
                    const double *q = c->shade_q[r][k];
                    double qx = ty * q[0], qz = ty * q[1];
                    double fx = qx > LAB_E ? cy * q[2] : (LAB_K * qx + 16) / 116;
                    double fz = qz > LAB_E ? cy * q[3] : (LAB_K * qz + 16) / 116;
                    double da = 500 * (fx - fy) - target[1], db = 200 * (fy - fz) - target[2];
                    double dl = 116 * fy - 16 - target[0];
                    keep_best(dl * dl + da * da + db * db, r * SHADE_STEP,
                              c->lo + span * (k * SHADE_STEP) / (double)(UNMIX_SAMPLES - 1), bd, best, bu0);
                }
        } else {
            /* Per row: invert L* along u, score the chroma misfit. */
            int lbin = (int)(target[0] * (UNMIX_LBINS / 100.0));
            lbin = lbin < 0 ? 0 : lbin >= UNMIX_LBINS ? UNMIX_LBINS - 1 : lbin;
            for (int r = 0; r < UNMIX_ROWS; r++) {
                const double(*row)[3] = c->grid_lab[r];
                int k0 = 0;
                double t;
                if (target[0] >= row[0][0]) t = 0;
                else if (target[0] <= row[UNMIX_SAMPLES - 1][0]) { k0 = UNMIX_SAMPLES - 2; t = 1; }
                else {
                    /* row[k0] at or above the target's L*, row[k0 + 1] below. */
                    k0 = c->lstart[r][lbin];
                    if (k0 < 0) k0 = 0;
                    while (k0 < UNMIX_SAMPLES - 2 && row[k0 + 1][0] >= target[0]) k0++;
                    double dl = row[k0][0] - row[k0 + 1][0];
                    t = dl > 0 ? (row[k0][0] - target[0]) / dl : 0;
                }
                int k1 = k0 + 1;
                double l[3];
                for (int q = 0; q < 3; q++) l[q] = row[k0][q] + t * (row[k1][q] - row[k0][q]);
                rowu[r] = c->lo + span * (k0 + t) / (UNMIX_SAMPLES - 1);
                memcpy(rowl[r], l, sizeof l);
                keep_best(dist2(l, target), r, rowu[r], bd, best, bu0);
            }
        }
        double bu = c->lo, bv = c->lo, bde = INFINITY, lu[2], lv[2];
        for (int s = 0; s < 2; s++) {
            double u = bu0[s], v = c->lo + span * best[s] / (double)(UNMIX_ROWS - 1);
            double cost = gauss_newton(c, ty, target, 0, 0, &u, &v), de;
            lu[s] = u;
            lv[s] = v;
            /* Both starts led to the same CIELAB optimum: so would step 3. */
            if (s && fabs(u - lu[0]) + fabs(v - lv[0]) < 1e-7) break;
            if (cost < UNMIX_MATCH2) {
                /* On the table: ΔE2000 is as small as the CIELAB miss (on
                 * skin colours within a factor of about 2 of it). */
                de = sqrt(cost);
            } else {
                de = sqrt(polish_de2000(c, ty, target, &u, &v));
            }
            if (de < bde) { bde = de; bu = u; bv = v; }
            if (bde < 1e-3) break; /* a match: the other start cannot do better */
        }
        if (bde > UNMIX_OFF_DE) {
            /* Off the table CIEDE2000 can have another, better optimum on
             * the table's Chd = 0 or Chd = max edge that the CIELAB starts
             * do not lead to (CIEDE2000 weighs the hue shift blood brings
             * differently from CIELAB): a start on each, a line search
             * along Cm first. */
            for (int e = 0; e < 2; e++) {
                double u = c->shading ? bu0[0] : rowu[e ? UNMIX_ROWS - 1 : 0], v = e ? c->hi : c->lo;
                double de = sqrt(gauss_newton(c, ty, target, 1, 2, &u, &v));
                /* The 2-D steps from there only when the edge is near the
                 * best (far above it they lead back into the interior). */
                if (de < bde + UNMIX_EDGE_DE) de = sqrt(polish_de2000(c, ty, target, &u, &v));
                if (de < bde) { bde = de; bu = u; bv = v; }
            }
        }
        /* Not with shading: the table's chromaticities fold, so a colour
         * can match exactly at two far-apart (Cm, Chd), and a warm start
         * would carry the previous pixel's branch along a whole run where
         * the fresh search finds the reference's answer. */
        warm = bde < 1e-3 && !c->shading;
        wu = bu;
        wv = bv;
        finish_pixel(c, i, ty, xyz, target, bu, bv, &oog, &maxres, &sumres);
    }
    c->oog[blk] = oog;
    c->maxres[blk] = maxres;
    c->sumres[blk] = sumres;
}

static void unmix_chunk(void *ctx, int begin, int end)
{
    const unmix_ctx *c = ctx;
    for (int b = begin; b < end; b++) unmix_block(c, c->block0 + b);
}

/* Progress of the per-pixel fit: called between pool calls on the calling
 * thread with the fraction f0 + (f1 - f0)·done. */
typedef struct unmix_progress {
    void (*fn)(void *ctx, double fraction);
    void *ctx;
    double f0, f1;
} unmix_progress;

static int unmix_impl(const skin_lut *lut, const float *rgb, size_t n, rig_pool *pool, float *cm, float *chd,
                      float *residual_de, float *shading, skin_unmix_stats *stats, const unmix_progress *pr,
                      rig_error *err);

int skin_unmix(const skin_lut *lut, const float *rgb, size_t n, rig_pool *pool, float *cm, float *chd,
              float *residual_de, skin_unmix_stats *stats, rig_error *err)
{
    return unmix_impl(lut, rgb, n, pool, cm, chd, residual_de, NULL, stats, NULL, err);
}

static int unmix_impl(const skin_lut *lut, const float *rgb, size_t n, rig_pool *pool, float *cm, float *chd,
                      float *residual_de, float *shading, skin_unmix_stats *stats, const unmix_progress *pr,
                      rig_error *err)
{
    if (stats) memset(stats, 0, sizeof *stats);
    if (!lut || !lut->rgb || lut->size < 2 || !rgb || !cm || !chd)
        return rig_error_set(err, RIG_EINVAL, "unmix: NULL argument");
    for (size_t i = 0; i < 3 * n; i++)
        if (!isfinite(rgb[i]))
            return rig_error_set(err, RIG_EINVAL, "unmix: pixel %zu has a non-finite value", i / 3);
    size_t nb = (n + UNMIX_BLOCK - 1) / UNMIX_BLOCK;
    if (nb > (size_t)INT32_MAX) return rig_error_set(err, RIG_ERANGE, "unmix: %zu pixels are too many", n);
    int rc = 0, nblocks = (int)nb, size = lut->size;
    unmix_ctx *c = calloc(1, sizeof *c);
    if (!c) return rig_error_set(err, RIG_ENOMEM, "unmix: out of memory");
    c->lut = lut;
    c->size = size;
    c->lo = 0.5 / size;
    c->hi = 1.0 - 0.5 / size;
    c->xyz = malloc(sizeof(double) * 3 * (size_t)size * (size_t)size);
    c->oog = calloc(nb + 1, sizeof *c->oog);
    c->maxres = calloc(nb + 1, sizeof *c->maxres);
    c->sumres = calloc(nb + 1, sizeof *c->sumres);
    if (!c->xyz || !c->oog || !c->maxres || !c->sumres) {
        rc = rig_error_set(err, RIG_ENOMEM, "unmix: out of memory");
        goto done;
    }
    if ((rc = skin_white_xyz(c->white, err)) < 0) goto done;
    for (size_t t = 0; t < (size_t)size * (size_t)size; t++) {
        double r[3] = { lut->rgb[3 * t], lut->rgb[3 * t + 1], lut->rgb[3 * t + 2] };
        skin_linear_srgb_to_xyz(r, c->xyz + 3 * t);
    }
    for (int r = 0; r < UNMIX_ROWS; r++)
        for (int k = 0; k < UNMIX_SAMPLES; k++) {
            double u = c->lo + (c->hi - c->lo) * k / (double)(UNMIX_SAMPLES - 1);
            double v = c->lo + (c->hi - c->lo) * r / (double)(UNMIX_ROWS - 1);
            lab_jac(c, 0, u, v, c->grid_lab[r][k], NULL, NULL);
            if (r % SHADE_STEP || k % SHADE_STEP) continue;
            /* The XYZ at this point, from L*a*b* back (exact inverse). */
            const double *l = c->grid_lab[r][k];
            double fy = (l[0] + 16) / 116, f3[3] = { fy + l[1] / 500, fy, fy - l[2] / 200 }, x[3];
            for (int q = 0; q < 3; q++)
                x[q] = c->white[q] * (f3[q] > 6.0 / 29 ? f3[q] * f3[q] * f3[q] : (116 * f3[q] - 16) / LAB_K);
            double *sq = c->shade_q[r / SHADE_STEP][k / SHADE_STEP];
            double y = x[1] > 1e-9 ? x[1] : 1e-9;
            sq[0] = x[0] / (y * c->white[0]);
            sq[1] = x[2] / (y * c->white[2]);
            sq[2] = cbrt(sq[0]);
            sq[3] = cbrt(sq[1]);
        }
    for (int r = 0; r < UNMIX_ROWS; r++) {
        /* Bins run up in L*, samples down: the last sample at or above the
         * bin's top only moves back as the top rises. */
        int last = UNMIX_SAMPLES - 1;
        for (int b = 0; b < UNMIX_LBINS; b++) {
            double top = (b + 1) * (100.0 / UNMIX_LBINS);
            while (last >= 0 && c->grid_lab[r][last][0] < top) last--;
            c->lstart[r][b] = (int8_t)last;
        }
    }
    c->rgb = rgb;
    c->cm = cm;
    c->chd = chd;
    c->res = residual_de;
    c->shading = shading;
    c->n = n;
    for (int b0 = 0; b0 < nblocks; b0 += UNMIX_SLICE) {
        int nbk = nblocks - b0 < UNMIX_SLICE ? nblocks - b0 : UNMIX_SLICE;
        c->block0 = b0;
        rig_pool_run(pool, nbk, 1, unmix_chunk, c);
        if (pr && pr->fn) pr->fn(pr->ctx, pr->f0 + (pr->f1 - pr->f0) * (double)(b0 + nbk) / nblocks);
    }
    if (stats) {
        stats->pixels = n;
        double sum = 0;
        for (size_t k = 0; k < nb; k++) {
            stats->out_of_gamut += c->oog[k];
            if (c->maxres[k] > stats->max_residual_de) stats->max_residual_de = c->maxres[k];
            sum += c->sumres[k];
        }
        stats->mean_residual_de = n ? sum / (double)n : 0;
    }
done:
    free(c->xyz);
    free(c->oog);
    free(c->maxres);
    free(c->sumres);
    free(c);
    return rc;
}

int skin_path_has_ext(const char *path, const char *ext)
{
    size_t a = strlen(path), b = strlen(ext);
    if (a < b) return 0;
    for (size_t i = 0; i < b; i++) {
        char x = path[a - b + i];
        if (x >= 'A' && x <= 'Z') x = (char)(x - 'A' + 'a');
        if (x != ext[i]) return 0;
    }
    return 1;
}

/* A JPEG file is compressed pixels: 64 MB is far above any photo this
 * tool is for (a 24 Mpixel camera JPEG is about 10 MB). */
#define JPEG_MAX_BYTES (64u << 20)

static int read_jpeg(const char *path, float **out, int *w, int *h, rig_error *err)
{
    FILE *f = fopen(path, "rb");
    if (!f) return rig_error_set(err, RIG_EIO, "%s: cannot open", path);
    unsigned char *buf = malloc(JPEG_MAX_BYTES + 1);
    uint8_t *px = NULL;
    float *rgb = NULL;
    tjhandle tj = NULL;
    int rc = 0;
    if (!buf) {
        fclose(f);
        return rig_error_set(err, RIG_ENOMEM, "%s: out of memory", path);
    }
    size_t len = fread(buf, 1, JPEG_MAX_BYTES + 1, f);
    int ioerr = ferror(f);
    fclose(f);
    if (ioerr) { rc = rig_error_set(err, RIG_EIO, "%s: read error", path); goto done; }
    if (len > JPEG_MAX_BYTES) { rc = rig_error_set(err, RIG_ERANGE, "%s: larger than %u MB", path, JPEG_MAX_BYTES >> 20); goto done; }
    if (!(tj = tjInitDecompress())) { rc = rig_error_set(err, RIG_ENOMEM, "%s: TurboJPEG: %s", path, tjGetErrorStr2(NULL)); goto done; }
    int jw = 0, jh = 0, sub = 0, cs = 0;
    if (tjDecompressHeader3(tj, buf, (unsigned long)len, &jw, &jh, &sub, &cs) < 0) {
        rc = rig_error_set(err, RIG_EFORMAT, "%s: not a JPEG: %s", path, tjGetErrorStr2(tj));
        goto done;
    }
    if (jw < 1 || jh < 1 || jw > RIG_MAX_SIDE || jh > RIG_MAX_SIDE) {
        rc = rig_error_set(err, RIG_ERANGE, "%s: size %dx%d outside 1..%d", path, jw, jh, RIG_MAX_SIDE);
        goto done;
    }
    size_t n = (size_t)jw * (size_t)jh;
    px = malloc(n * 3);
    rgb = malloc(sizeof(float) * 3 * n);
    if (!px || !rgb) { rc = rig_error_set(err, RIG_ENOMEM, "%s: out of memory", path); goto done; }
    if (tjDecompress2(tj, buf, (unsigned long)len, px, jw, 0, jh, TJPF_RGB, TJFLAG_ACCURATEDCT) < 0) {
        rc = rig_error_set(err, RIG_EFORMAT, "%s: %s", path, tjGetErrorStr2(tj));
        goto done;
    }
    for (size_t i = 0; i < 3 * n; i++) rgb[i] = rig_srgb8_to_linear(px[i]);
    *out = rgb;
    rgb = NULL;
    *w = jw;
    *h = jh;
done:
    if (tj) tjDestroy(tj);
    free(buf);
    free(px);
    free(rgb);
    return rc;
}

int skin_read_rgb_image(const char *path, float **out, int *w, int *h, rig_error *err)
{
    *out = NULL;
    *w = *h = 0;
    if (skin_path_has_ext(path, ".exr")) {
        rig_channel_req req[3] = { { "R", 0, 0, 0 }, { "G", 0, 0, 0 }, { "B", 0, 0, 0 } };
        rig_map m[3];
        memset(m, 0, sizeof m);
        int rc = rig_exr_read_channels(path, req, 3, m, err);
        if (rc < 0) return rc;
        size_t n = (size_t)m[0].width * (size_t)m[0].height;
        float *rgb = malloc(sizeof(float) * 3 * (n ? n : 1));
        if (!rgb) rc = rig_error_set(err, RIG_ENOMEM, "%s: out of memory", path);
        else
            for (size_t i = 0; i < n; i++)
                for (int c = 0; c < 3; c++) rgb[3 * i + c] = m[c].data[i];
        if (rc == 0) {
            *out = rgb;
            *w = m[0].width;
            *h = m[0].height;
        }
        for (int c = 0; c < 3; c++) rig_map_free(&m[c]);
        return rc;
    }
    if (skin_path_has_ext(path, ".jpg") || skin_path_has_ext(path, ".jpeg")) return read_jpeg(path, out, w, h, err);
    if (!skin_path_has_ext(path, ".png"))
        return rig_error_set(err, RIG_EINVAL, "%s: expected a .png, .jpg/.jpeg or .exr file", path);
    png_image img;
    memset(&img, 0, sizeof img);
    img.version = PNG_IMAGE_VERSION;
    if (!png_image_begin_read_from_file(&img, path))
        return rig_error_set(err, RIG_EFORMAT, "%s: %s", path, img.message);
    if (rig_size_check((int)img.width, (int)img.height, 3, 1, NULL) < 0 || img.width > RIG_MAX_SIDE ||
        img.height > RIG_MAX_SIDE) {
        png_image_free(&img);
        return rig_error_set(err, RIG_ERANGE, "%s: size %ux%u outside 1..%d", path, img.width, img.height,
                             RIG_MAX_SIDE);
    }
    img.format = PNG_FORMAT_RGB;
    size_t n = (size_t)img.width * img.height;
    uint8_t *px = malloc(n * 3);
    float *rgb = malloc(sizeof(float) * 3 * n);
    if (!px || !rgb) {
        png_image_free(&img);
        free(px);
        free(rgb);
        return rig_error_set(err, RIG_ENOMEM, "%s: out of memory", path);
    }
    if (!png_image_finish_read(&img, NULL, px, 0, NULL)) {
        int rc = rig_error_set(err, RIG_EFORMAT, "%s: %s", path, img.message);
        png_image_free(&img);
        free(px);
        free(rgb);
        return rc;
    }
    for (size_t i = 0; i < 3 * n; i++) rgb[i] = rig_srgb8_to_linear(px[i]);
    free(px);
    *out = rgb;
    *w = (int)img.width;
    *h = (int)img.height;
    return 0;
}

/* ---- photographs: calibration, shading, skin mask ----
 *
 * A photo is not albedo: photo_c = exposure · gain_c · shading · albedo_c,
 * with white-balance gains per channel and a shading scale per pixel (the
 * lighting). With the shading free, lightness is free too, so the fit
 * compares the table colour scaled to the pixel's luminance (unmix_ctx's
 * shading mode): only chromaticity is fitted, and the scale is the
 * shading. (Alternating "fit, then rescale" was tried first: the first
 * fit's lightness pins melanin and the rounds do not recover from it.)
 *
 * Automatic calibration fits the gains and exposure over likely skin
 * pixels with a robust loss: each round fits every sampled pixel, keeps
 * those whose residual is below max(RIG_PHOTO_INLIER_DE, the median)
 * (hair, eyes, lips' edges and background are outliers), and multiplies
 * each gain by the median of photo/model over the inliers; exposure takes
 * the median shading so shading stays near 1. Medians, not means: one
 * bright highlight must not move the white balance. Then a direct search
 * of the two balance ratios on the capped residual (below). */

#define PHOTO_CAL_ROUNDS 6
/* Pixels used for calibration: enough for a stable median, few enough
 * that calibration costs a fraction of the full fit. */
#define PHOTO_CAL_SAMPLES 2000
#define RIG_PHOTO_INLIER_DE 3.0
/* Pixels per trial of the white-balance search (75 trials). */
#define PHOTO_GRID_SAMPLES 500

static int cmp_f(const void *a, const void *b)
{
    float x = *(const float *)a, y = *(const float *)b;
    return x < y ? -1 : x > y;
}

static double median_f(float *v, size_t n)
{
    if (!n) return NAN;
    qsort(v, n, sizeof *v, cmp_f);
    return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

static double luminance(const float *c) { return 0.2126729 * c[0] + 0.7151522 * c[1] + 0.0721750 * c[2]; }

/* A loose photographic skin-colour rule on sRGB (Kovač et al. 2003's
 * daylight rule): a start for calibration, never the final mask. */
static int skin_like(const float *lin)
{
    int r = rig_linear_to_srgb8(lin[0]), g = rig_linear_to_srgb8(lin[1]), b = rig_linear_to_srgb8(lin[2]);
    int mx = r > g ? (r > b ? r : b) : (g > b ? g : b), mn = r < g ? (r < b ? r : b) : (g < b ? g : b);
    return r > 95 && g > 40 && b > 20 && mx - mn > 15 && abs(r - g) > 15 && r > g && r > b && mx < 250;
}

/* Fits n pixels of `lin` (already divided by exposure and gains): cm, chd,
 * residual, and shading when `shade` is set (else shading stays 1). */
static int fit_pixels(const skin_lut *lut, const float *lin, size_t n, int shade, rig_pool *pool, float *cm,
                      float *chd, float *res, float *shading, const unmix_progress *pr, rig_error *err)
{
    for (size_t i = 0; i < n; i++) shading[i] = 1.0f;
    return unmix_impl(lut, lin, n, pool, cm, chd, res, shade ? shading : NULL, NULL, pr, err);
}

/* Progress: the calibration's rounds and grid fits, weighted by the pixels
 * they fit against the final per-pixel fit's, which reports as it goes. */
static void photo_step(const skin_unmix_photo_opts *o, double fraction)
{
    if (o->progress) o->progress(o->progress_ctx, fraction);
}

int skin_unmix_photo(const skin_lut *lut, const float *rgb, int w, int h, rig_pool *pool,
                    const skin_unmix_photo_opts *o, skin_unmix_photo_out *out, rig_error *err)
{
    if (!lut || !rgb || !o || !out || !out->cm || !out->chd || !out->residual || !out->shading || !out->mask)
        return rig_error_set(err, RIG_EINVAL, "unmix photo: NULL argument");
    if (w < 1 || h < 1 || w > RIG_MAX_SIDE || h > RIG_MAX_SIDE)
        return rig_error_set(err, RIG_ERANGE, "unmix photo: size %dx%d outside 1..%d", w, h, RIG_MAX_SIDE);
    if (o->blur < 0 || o->blur > 8) return rig_error_set(err, RIG_ERANGE, "unmix photo: blur %d outside 0-8", o->blur);
    double g[3], e = o->exposure > 0 ? o->exposure : 1.0;
    for (int c = 0; c < 3; c++) {
        g[c] = o->gains[c] > 0 ? o->gains[c] : 1.0;
        if (!isfinite(o->gains[c]) || o->gains[c] < 0)
            return rig_error_set(err, RIG_ERANGE, "unmix photo: gain %d = %g is not a positive number", c, o->gains[c]);
    }
    if (!isfinite(e)) return rig_error_set(err, RIG_ERANGE, "unmix photo: exposure %g", o->exposure);
    double mask_de = o->mask_de > 0 ? o->mask_de : SKIN_PHOTO_MASK_DE;
    size_t n = (size_t)w * (size_t)h;
    for (size_t i = 0; i < 3 * n; i++)
        if (!isfinite(rgb[i])) return rig_error_set(err, RIG_EINVAL, "unmix: pixel %zu has a non-finite value", i / 3);
    int rc = 0;
    /* Calibration: its rounds and 3 grid levels of 25 fits, each step
     * weighted by its pixels; then the final fit of all n. */
    int ncal = o->calibrate ? PHOTO_CAL_ROUNDS + 75 : 0, step = 0;
    double cal_px = o->calibrate ? PHOTO_CAL_ROUNDS * (double)PHOTO_CAL_SAMPLES + 75.0 * PHOTO_GRID_SAMPLES : 0;
    double fcal = cal_px / (cal_px + (double)n);
    float *src = malloc(sizeof(float) * 3 * n), *lin = malloc(sizeof(float) * 3 * n);
    size_t *idx = malloc(sizeof(size_t) * PHOTO_CAL_SAMPLES);
    float *sl = malloc(sizeof(float) * 3 * PHOTO_CAL_SAMPLES), *scm = malloc(sizeof(float) * 4 * PHOTO_CAL_SAMPLES);
    float *ratio = malloc(sizeof(float) * PHOTO_CAL_SAMPLES), *salb = malloc(sizeof(float) * 3 * PHOTO_CAL_SAMPLES);
    if (!src || !lin || !idx || !sl || !scm || !ratio || !salb) {
        rc = rig_error_set(err, RIG_ENOMEM, "unmix photo %dx%d: out of memory", w, h);
        goto done;
    }
    /* Box blur (separable would be faster; radius is 0-1 in practice):
     * JPEG blocks and sensor noise scatter single pixels off the table. */
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++) {
            double s[3] = { 0, 0, 0 };
            int cnt = 0;
            for (int dy = -o->blur; dy <= o->blur; dy++)
                for (int dx = -o->blur; dx <= o->blur; dx++) {
                    int yy = y + dy, xx = x + dx;
                    if (yy < 0 || yy >= h || xx < 0 || xx >= w) continue;
                    const float *p = rgb + 3 * ((size_t)yy * w + xx);
                    for (int c = 0; c < 3; c++) s[c] += p[c];
                    cnt++;
                }
            for (int c = 0; c < 3; c++) src[3 * ((size_t)y * w + x) + c] = (float)(s[c] / cnt);
        }
    size_t ns = 0;
    if (o->calibrate) {
        /* Candidates: skin-like pixels, strided evenly over the image. */
        size_t cand = 0;
        for (size_t i = 0; i < n; i++) cand += skin_like(rgb + 3 * i);
        if (cand < 50) {
            rc = rig_error_set(err, RIG_EINVAL,
                               "unmix photo: only %zu skin-coloured pixels, too few to calibrate (give --gains/--exposure)",
                               cand);
            goto done;
        }
        size_t stride = cand / PHOTO_CAL_SAMPLES + 1, k = 0;
        for (size_t i = 0; i < n && ns < PHOTO_CAL_SAMPLES; i++)
            if (skin_like(rgb + 3 * i) && k++ % stride == 0) idx[ns++] = i;
        /* Start: unit gains, exposure putting the median candidate at the
         * luminance of mid-table skin (Y about 0.3). */
        for (size_t j = 0; j < ns; j++) ratio[j] = (float)luminance(src + 3 * idx[j]);
        g[0] = g[1] = g[2] = 1;
        e = median_f(ratio, ns) / 0.3;
        if (!(e > 0)) e = 1;
        float *scm_cm = scm, *scm_chd = scm + ns, *scm_res = scm + 2 * ns, *scm_sh = scm + 3 * ns;
        for (int round = 0; round < PHOTO_CAL_ROUNDS; round++) {
            photo_step(o, fcal * step++ / ncal);
            for (size_t j = 0; j < ns; j++)
                for (int c = 0; c < 3; c++) sl[3 * j + c] = (float)(src[3 * idx[j] + c] / (e * g[c]));
            if ((rc = fit_pixels(lut, sl, ns, 1, pool, scm_cm, scm_chd, scm_res, scm_sh, NULL, err)) < 0) goto done;
            if ((rc = skin_albedo_eval(lut, scm_cm, scm_chd, ns, salb)) < 0) {
                rc = rig_error_set(err, rc, "unmix: albedo evaluation failed");
                goto done;
            }
            /* Inliers: the best-fitting pixels, at most RIG_PHOTO_INLIER_DE
             * but at least the better half (the first rounds fit poorly). */
            for (size_t j = 0; j < ns; j++) ratio[j] = scm_res[j];
            double cut = median_f(ratio, ns);
            if (cut < RIG_PHOTO_INLIER_DE) cut = RIG_PHOTO_INLIER_DE;
            double newg[3];
            for (int c = 0; c < 3; c++) {
                size_t m = 0;
                for (size_t j = 0; j < ns; j++) {
                    double a = scm_sh[j] * salb[3 * j + c];
                    if (scm_res[j] <= cut && a > 1e-6) ratio[m++] = (float)(sl[3 * j + c] / a);
                }
                newg[c] = m ? g[c] * median_f(ratio, m) : g[c];
            }
            size_t m = 0;
            for (size_t j = 0; j < ns; j++)
                if (scm_res[j] <= cut) ratio[m++] = scm_sh[j];
            double sh = m ? median_f(ratio, m) : 1;
            /* Exposure carries the overall scale; gains are relative to green. */
            e *= newg[1] * (sh > 0 ? sh : 1);
            for (int c = 0; c < 3; c++) newg[c] /= newg[1];
            memcpy(g, newg, sizeof g);
        }
        /* The median-ratio rounds balance the channels on average, but
         * what matters is how many pixels the model can reach: search the
         * two white-balance ratios directly on a robust loss (mean of the
         * residual capped at RIG_PHOTO_INLIER_DE), on a shrinking grid. */
        size_t nq = ns < PHOTO_GRID_SAMPLES ? ns : PHOTO_GRID_SAMPLES, qs = ns / nq;
        float *scm_cm2 = scm, *scm_chd2 = scm + nq, *scm_res2 = scm + 2 * nq, *scm_sh2 = scm + 3 * nq;
        double span = 0.2;
        for (int level = 0; level < 3; level++, span /= 3) {
            double best = INFINITY, bg[3] = { g[0], 1, g[2] };
            for (int a = -2; a <= 2; a++)
                for (int b = -2; b <= 2; b++) {
                    double tg[3] = { g[0] * exp(span * a), 1, g[2] * exp(span * b) };
                    photo_step(o, fcal * step++ / ncal);
                    for (size_t j = 0; j < nq; j++)
                        for (int c = 0; c < 3; c++) sl[3 * j + c] = (float)(src[3 * idx[j * qs] + c] / (e * tg[c]));
                    if ((rc = fit_pixels(lut, sl, nq, 1, pool, scm_cm2, scm_chd2, scm_res2, scm_sh2, NULL, err)) < 0)
                        goto done;
                    /* Skin alone pins the white balance only weakly (a 2-D
                     * model with free shading fits a range of balances
                     * equally well), so among near-equal fits prefer the
                     * camera's own balance: a 10 % departure costs as much
                     * as a tenth of the pixels losing 1 ΔE2000 of fit. */
                    double loss = (double)nq * (fabs(log(tg[0])) + fabs(log(tg[2])));
                    for (size_t j = 0; j < nq; j++)
                        loss += scm_res2[j] < SKIN_UNMIX_GAMUT_DE ? scm_res2[j] : SKIN_UNMIX_GAMUT_DE;
                    if (loss < best) {
                        best = loss;
                        memcpy(bg, tg, sizeof bg);
                    }
                }
            memcpy(g, bg, sizeof g);
        }
    }
    for (size_t i = 0; i < n; i++)
        for (int c = 0; c < 3; c++) lin[3 * i + c] = (float)(src[3 * i + c] / (e * g[c]));
    photo_step(o, fcal);
    unmix_progress pr = { o->progress, o->progress_ctx, fcal, 1.0 };
    if ((rc = fit_pixels(lut, lin, n, o->shading, pool, out->cm, out->chd, out->residual, out->shading, &pr, err)) < 0)
        goto done;
    out->skin_pixels = out->within = 0;
    for (size_t i = 0; i < n; i++) {
        const float *p = rgb + 3 * i;
        int clipped = p[0] >= 0.98f || p[1] >= 0.98f || p[2] >= 0.98f || luminance(p) < 0.002;
        int skin = !clipped && out->residual[i] <= mask_de && skin_like(src + 3 * i);
        out->mask[i] = skin ? 1.0f : 0.0f;
        out->skin_pixels += (size_t)skin;
        out->within += (size_t)(skin && out->residual[i] <= SKIN_UNMIX_GAMUT_DE);
    }
    out->exposure = e;
    memcpy(out->gains, g, sizeof g);
    out->calibration_samples = ns;
done:
    free(src);
    free(lin);
    free(idx);
    free(sl);
    free(scm);
    free(ratio);
    free(salb);
    return rc;
}
