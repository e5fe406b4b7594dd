/* Fitting the skin model to a measured reflectance spectrum.
 *
 * The unknowns live on the table's own axes, u = cbrt(Cm/0.5) and
 * v = cbrt(Chd/0.32) (plus βm when asked), all in [0, 1]: the cube roots
 * spread the small, common concentrations over the search range the way
 * they spread them over the albedo table. A coarse grid finds the basin
 * (the ΔE2000 surface has long flat valleys under a dark epidermis, where
 * blood hardly shows), then Nelder-Mead polishes the best two grid points
 * on the chosen metric itself, so the figure reported is the figure
 * minimised. The spectral table (skin_table) makes one evaluation a
 * few microseconds. */
#include "skin_internal.h"

#include <math.h>
#include <string.h>

#define FIT_GU 21
#define FIT_GV 17
#define FIT_GB 5
#define FIT_NM_ITERS 200

typedef struct fit_ctx {
    const skin_table *t;
    const skin__data *d;
    const skin_fit_opts *o;
    double meas5[SKIN_NLAMBDA];
    double lab_meas[3];
    double white[3];
    int dims;
    double betam_fixed;
} fit_ctx;

static double clamp01(double x) { return x < 0 ? 0 : x > 1 ? 1 : x; }

static void params_of(const fit_ctx *c, const double *x, skin_params *p)
{
    double u = clamp01(x[0]), v = clamp01(x[1]);
    skin_params_model(p, skin_table_model(c->t), SKIN_CM_MAX * u * u * u, SKIN_CHD_MAX * v * v * v);
    p->betam = c->dims == 3 ? clamp01(x[2]) : c->betam_fixed;
}

/* Model colour and spectrum (specular added) at x; returns the cost. */
static double eval(const fit_ctx *c, const double *x, double *de, double *rms, double lab[3])
{
    skin_params p;
    params_of(c, x, &p);
    double r[SKIN_NLAMBDA], xyz[3], l[3];
    skin_table_reflectance(c->t, &p, r);
    double ss = 0;
    for (int k = 0; k < SKIN_NLAMBDA; k++) {
        r[k] += c->o->specular;
        double e = r[k] - c->meas5[k];
        ss += e * e;
    }
    skin__xyz_from_5nm(c->d, r, xyz);
    skin_xyz_to_lab(xyz, c->white, l);
    double d = skin_ciede2000(l, c->lab_meas), s = sqrt(ss / SKIN_NLAMBDA);
    if (de) *de = d;
    if (rms) *rms = s;
    if (lab) memcpy(lab, l, sizeof l);
    /* Points pushed outside the box cost more than their clamped image, so
     * the simplex walks back instead of stalling on a flat plateau. */
    double out = 0;
    for (int i = 0; i < c->dims; i++) out += x[i] < 0 ? -x[i] : x[i] > 1 ? x[i] - 1 : 0;
    return (c->o->metric == SKIN_FIT_RMS ? s : d) * (1 + out);
}

static double nelder_mead(const fit_ctx *c, double *x0, double step)
{
    int n = c->dims;
    double s[4][3] = { { 0 } }, f[4] = { 0 };
    for (int i = 0; i <= n; i++) {
        for (int j = 0; j < n; j++) s[i][j] = x0[j] + (i == j + 1 ? step : 0);
        f[i] = eval(c, s[i], NULL, NULL, NULL);
    }
    for (int it = 0; it < FIT_NM_ITERS; it++) {
        /* Order: best first. */
        for (int i = 1; i <= n; i++)
            for (int j = i; j > 0 && f[j] < f[j - 1]; j--) {
                double tf = f[j]; f[j] = f[j - 1]; f[j - 1] = tf;
                for (int q = 0; q < n; q++) { double t = s[j][q]; s[j][q] = s[j - 1][q]; s[j - 1][q] = t; }
            }
        if (f[n] - f[0] < 1e-7 * (1 + f[0])) {
            double spread = 0;
            for (int q = 0; q < n; q++) spread += fabs(s[n][q] - s[0][q]);
            if (spread < 1e-6) break;
        }
        double cen[3] = { 0, 0, 0 }, xr[3], xe[3], xc[3];
        for (int i = 0; i < n; i++)
            for (int q = 0; q < n; q++) cen[q] += s[i][q] / n;
        for (int q = 0; q < n; q++) xr[q] = cen[q] + (cen[q] - s[n][q]);
        double fr = eval(c, xr, NULL, NULL, NULL);
        if (fr < f[0]) {
            for (int q = 0; q < n; q++) xe[q] = cen[q] + 2 * (cen[q] - s[n][q]);
            double fe = eval(c, xe, NULL, NULL, NULL);
            if (fe < fr) { memcpy(s[n], xe, sizeof xe); f[n] = fe; }
            else { memcpy(s[n], xr, sizeof xr); f[n] = fr; }
        } else if (fr < f[n - 1]) {
            memcpy(s[n], xr, sizeof xr);
            f[n] = fr;
        } else {
            for (int q = 0; q < n; q++) xc[q] = cen[q] + 0.5 * (s[n][q] - cen[q]);
            double fc = eval(c, xc, NULL, NULL, NULL);
            if (fc < f[n]) {
                memcpy(s[n], xc, sizeof xc);
                f[n] = fc;
            } else {
                for (int i = 1; i <= n; i++) {
                    for (int q = 0; q < n; q++) s[i][q] = s[0][q] + 0.5 * (s[i][q] - s[0][q]);
                    f[i] = eval(c, s[i], NULL, NULL, NULL);
                }
            }
        }
    }
    int b = 0;
    for (int i = 1; i <= n; i++) if (f[i] < f[b]) b = i;
    for (int q = 0; q < n; q++) x0[q] = clamp01(s[b][q]);
    return eval(c, x0, NULL, NULL, NULL);
}

int skin_fit(const skin_table *t, const double *lambda, const double *refl, int n,
                 const skin_fit_opts *o, skin_fit_result *out, rig_error *err)
{
    memset(out, 0, sizeof *out);
    if (!t || !lambda || !refl || !o) return rig_error_set(err, RIG_EINVAL, "skin fit: NULL argument");
    if (!(o->specular >= 0 && o->specular < 0.2))
        return rig_error_set(err, RIG_ERANGE, "skin fit: specular %g outside [0, 0.2)", o->specular);
    fit_ctx c;
    memset(&c, 0, sizeof c);
    c.t = t;
    c.o = o;
    if (!(c.d = skin__data_get(err))) return err ? err->code : RIG_EIO;
    double xyz[3];
    int rc = skin_sparse_spectrum_to_xyz(lambda, refl, n, xyz, err);
    if (rc < 0) return rc;
    memcpy(c.white, c.d->white, sizeof c.white);
    skin_xyz_to_lab(xyz, c.white, c.lab_meas);
    /* The measurement on the model's grid, linear between its samples. */
    int seg = 0;
    for (int k = 0; k < SKIN_NLAMBDA; k++) {
        double l = skin__lambda(k);
        while (seg < n - 2 && lambda[seg + 1] < l) seg++;
        double s = (l - lambda[seg]) / (lambda[seg + 1] - lambda[seg]);
        c.meas5[k] = refl[seg] + s * (refl[seg + 1] - refl[seg]);
    }
    c.dims = o->fit_betam ? 3 : 2;
    c.betam_fixed = skin_table_model(t)->betam;
    /* Grid: keep the best two starts. */
    double best[2][3] = { { 0 } }, bf[2] = { INFINITY, INFINITY };
    int nb = o->fit_betam ? FIT_GB : 1;
    for (int a = 0; a < FIT_GU; a++)
        for (int b = 0; b < FIT_GV; b++)
            for (int m = 0; m < nb; m++) {
                double x[3] = { a / (FIT_GU - 1.0), b / (FIT_GV - 1.0), nb > 1 ? m / (nb - 1.0) : 0 };
                double f = eval(&c, x, NULL, NULL, NULL);
                if (f < bf[0]) {
                    bf[1] = bf[0]; memcpy(best[1], best[0], sizeof best[0]);
                    bf[0] = f; memcpy(best[0], x, sizeof x);
                } else if (f < bf[1]) {
                    bf[1] = f; memcpy(best[1], x, sizeof x);
                }
            }
    double xbest[3] = { 0 }, fbest = INFINITY;
    for (int s = 0; s < 2; s++) {
        double x[3];
        memcpy(x, best[s], sizeof x);
        double f = nelder_mead(&c, x, 0.04);
        f = nelder_mead(&c, x, 0.01); /* restart: Nelder-Mead can collapse early */
        if (f < fbest) { fbest = f; memcpy(xbest, x, sizeof x); }
    }
    params_of(&c, xbest, &out->p);
    eval(&c, xbest, &out->de2000, &out->rms, out->lab_model);
    memcpy(out->lab_measured, c.lab_meas, sizeof c.lab_meas);
    return 0;
}
