/* blush bench pareto, the skin-colour knobs (MODEL.md section 5):
 *   method  the transport solver: adding-doubling with 2..16 directions per
 *           half-hemisphere, and the paper's kind of diffusion solver;
 *   step    the wavelength step of R(λ) before the colour integral;
 *   lut     the albedo table's side N.
 * Judged in CIEDE2000 against Monte Carlo photon transport in the same slab
 * (tools/ref/skin_mc.h, the physical ground truth), and where Monte Carlo noise
 * would hide the differences, also against the best deterministic
 * evaluation of the same model (named per knob in the header lines). */
#include "pareto.h"
#include "skin_mc.h"
#include "skin.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* The test grid of `blush bench skin`: the corners and inside of the
 * table's range, where the solver differences are largest. */
static const double CM_PTS[] = { 0, 0.005, 0.05, 0.15, 0.5 };
static const double CHD_PTS[] = { 0, 0.01, 0.05, 0.32 };
#define NCM 5
#define NCHD 4
#define NPTS (NCM * NCHD)
#define MC_STEP 20
#define MC_NL ((780 - 380) / MC_STEP + 1)
#define MAX_NL 401
/* Points timed per method and step: enough for a stable median. */
#define NTIMED 4

static int fail(char *err, size_t errlen, int code, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));
static int fail(char *err, size_t errlen, int code, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(err, errlen, fmt, ap);
    va_end(ap);
    return code;
}

static void point_params(int i, skin_params *p) { skin_params_default(p, CM_PTS[i / NCHD], CHD_PTS[i % NCHD]); }

/* CIELAB of the model at p from R sampled at lam[0..nl) by `method`
 * (1..16: adding-doubling directions per half-hemisphere; -1 diffusion). */
static int colour_at(const skin_params *p, const double *lam, int nl, int method, const double white[3],
                     double lab[3])
{
    double r[MAX_NL], xyz[3];
    for (int k = 0; k < nl; k++) {
        skin_optics o;
        if (skin_optics_at(p, lam[k], &o, NULL) < 0) return RIG_EINVAL;
        r[k] = method < 0 ? skin_slab_reflectance_diffusion(&o) : skin_slab_reflectance(&o, method);
        if (!isfinite(r[k])) return RIG_EINVAL;
    }
    if (skin_sparse_spectrum_to_xyz(lam, r, nl, xyz, NULL) < 0) return RIG_EINVAL;
    skin_xyz_to_lab(xyz, white, lab);
    return 0;
}

typedef struct colour_job {
    const skin_params *params; /* npts */
    const double *lam;
    int nl, method;
    const double *white;
    double (*lab)[3];
    int failed;
} colour_job;

static void colour_chunk(void *ctx, int begin, int end)
{
    colour_job *j = ctx;
    for (int i = begin; i < end; i++)
        if (colour_at(&j->params[i], j->lam, j->nl, j->method, j->white, j->lab[i]) < 0) j->failed = 1;
}

static int colours(const skin_params *params, int npts, const double *lam, int nl, int method,
                   const double white[3], double (*lab)[3])
{
    colour_job j = { params, lam, nl, method, white, lab, 0 };
    rig_pool_run(cli_pool(), npts, 1, colour_chunk, &j);
    return j.failed ? RIG_EINVAL : 0;
}

static int grid(int step, double *lam)
{
    int n = 0;
    for (int l = 380; l <= 780; l += step) lam[n++] = l;
    return n;
}

static void de_stats(double (*a)[3], double (*b)[3], int n, double *mean, double *max)
{
    double s = 0, m = 0;
    for (int i = 0; i < n; i++) {
        double d = skin_ciede2000(a[i], b[i]);
        s += d;
        if (d > m) m = d;
    }
    *mean = s / n;
    *max = m;
}

int cli_pareto_skin(const cli_pareto_opts *o, cli_pareto_table *t, char *err, size_t errlen)
{
    rig_error e;
    double white[3];
    if (skin_white_xyz(white, &e) < 0) return fail(err, errlen, e.code, "skin: %s", e.msg);
    rig_pool *pool = cli_pool();
    /* Skin timings are long and steady (hundreds of ms): three runs are
     * enough, one in the smoke test. */
    int runs = o->quick ? 1 : o->runs < 3 ? o->runs : 3;
    skin_params pts[NPTS];
    for (int i = 0; i < NPTS; i++) point_params(i, &pts[i]);

    /* ---- Monte Carlo at every 20 nm ---- */
    static double mcr[NPTS][MC_NL];
    double lam_mc[MC_NL], rel_se = 0;
    double t0 = cli_now();
    for (int k = 0; k < MC_NL; k++) {
        lam_mc[k] = 380 + MC_STEP * k;
        skin_mc_point mp[NPTS];
        skin_optics op[NPTS];
        for (int i = 0; i < NPTS; i++) {
            if (skin_optics_at(&pts[i], lam_mc[k], &op[i], &e) < 0) return fail(err, errlen, e.code, "skin: %s", e.msg);
            mp[i].mua_epi = op[i].mua_epi;
            mp[i].mua_derm = op[i].mua_derm;
        }
        /* Scattering depends on λ only, so one set of walks serves all points. */
        skin_mc_config cfg = { op[0].musp_epi, op[0].musp_derm, 0, 0, 0, o->photons, 0x9a4e7000u + (uint64_t)k };
        skin_mc_result res[NPTS];
        if (skin_mc_run(&cfg, mp, NPTS, pool, res) < 0)
            return fail(err, errlen, RIG_EINTERNAL, "skin: Monte Carlo failed at %g nm", lam_mc[k]);
        for (int i = 0; i < NPTS; i++) {
            mcr[i][k] = res[i].r;
            rel_se += res[i].r > 0 ? res[i].se / res[i].r : 0;
        }
    }
    double t_mc = cli_now() - t0;
    rel_se /= (double)NPTS * MC_NL;
    double lab_mc[NPTS][3];
    for (int i = 0; i < NPTS; i++) {
        double xyz[3];
        if (skin_sparse_spectrum_to_xyz(lam_mc, mcr[i], MC_NL, xyz, &e) < 0)
            return fail(err, errlen, e.code, "skin: %s", e.msg);
        skin_xyz_to_lab(xyz, white, lab_mc[i]);
    }

    /* ---- method: solvers at the Monte Carlo wavelengths ---- */
    static const int methods[] = { 2, 4, 6, 8, 16, -1 };
    enum { NMETH = sizeof methods / sizeof *methods };
    double lab_m[NMETH][NPTS][3];
    for (int m = 0; m < NMETH; m++)
        if (colours(pts, NPTS, lam_mc, MC_NL, methods[m], white, lab_m[m]) < 0)
            return fail(err, errlen, RIG_EINTERNAL, "skin: solver %d failed", methods[m]);
    double lam5[MAX_NL], lam_s[MAX_NL];
    int n5 = grid(SKIN_LAMBDA_STEP, lam5);
    double tmeth[NMETH][8];
    double (*scratch)[3] = malloc(sizeof(double[3]) * NPTS);
    if (!scratch) return fail(err, errlen, RIG_ENOMEM, "skin: out of memory");
    /* Time per colour on the shipped 5 nm grid, methods side by side. The
     * timed points span the grid's corners. */
    skin_params timed[NTIMED] = { pts[0], pts[NCHD - 1], pts[NPTS - NCHD], pts[NPTS - 1] };
    for (int r = 0; r < runs; r++)
        for (int m = 0; m < NMETH; m++) {
            double a = cli_now();
            colours(timed, NTIMED, lam5, n5, methods[m], white, scratch);
            tmeth[m][r] = (cli_now() - a) * 1e3 * rig_pool_threads(pool) / NTIMED;
        }
    for (int m = 0; m < NMETH; m++) {
        cli_pareto_row *row = methods[m] < 0 ? cli_pareto_add(t, "method", "diffusion")
                                             : cli_pareto_add(t, "method", "AD %d+%d", methods[m], methods[m]);
        if (!row) goto nomem;
        row->is_default = methods[m] == 8;
        snprintf(row->time_what, sizeof row->time_what, "per colour, 81 λ, 1 thread");
        row->v[CLI_PARETO_F_TIME_MS] = cli_pareto_median_ms(tmeth[m], runs);
        de_stats(lab_m[m], lab_mc, NPTS, &row->v[CLI_PARETO_F_DE_MEAN], &row->v[CLI_PARETO_F_DE_MAX]);
        de_stats(lab_m[m], lab_m[4], NPTS, &row->v[CLI_PARETO_F_DE_MEAN_MODEL], &row->v[CLI_PARETO_F_DE_MAX_MODEL]);
    }
    {
        cli_pareto_row *row = cli_pareto_add(t, "method", "Monte Carlo");
        if (!row) goto nomem;
        row->is_reference = 1;
        snprintf(row->time_what, sizeof row->time_what, "per colour, 21 λ, walks shared");
        row->v[CLI_PARETO_F_TIME_MS] = t_mc * 1e3 * rig_pool_threads(pool) / NPTS;
        row->v[CLI_PARETO_F_DE_MEAN] = row->v[CLI_PARETO_F_DE_MAX] = 0;
        snprintf(row->note, sizeof row->note, "%ld photons/λ; mean standard error %.2f %% of R", o->photons, 100 * rel_se);
    }
    cli_pareto_header(t, "method",
                      "reflectance method: colour from R at the Monte Carlo wavelengths (380-780 every %d nm) at %d "
                      "points (Cm 0-0.5 x Chd 0-0.32), CIEDE2000 against Monte Carlo (%ld photons per wavelength, "
                      "which itself carries ~%.2f %% noise in R) and against AD 16+16 (dE mean/max); time per colour "
                      "on the shipped 5 nm grid",
                      MC_STEP, NPTS, o->photons, 100 * rel_se);

    /* ---- wavelength step ---- */
    static const int steps[] = { 1, 5, 10, 20, 40 };
    enum { NSTEP = sizeof steps / sizeof *steps };
    double lab_s[NSTEP][NPTS][3], tstep[NSTEP][8];
    for (int s = 0; s < NSTEP; s++) {
        int nl = grid(steps[s], lam_s);
        if (colours(pts, NPTS, lam_s, nl, 8, white, lab_s[s]) < 0)
            return fail(err, errlen, RIG_EINTERNAL, "skin: step %d failed", steps[s]);
    }
    for (int r = 0; r < runs; r++)
        for (int s = 0; s < NSTEP; s++) {
            int nl = grid(steps[s], lam_s);
            double a = cli_now();
            colours(timed, NTIMED, lam_s, nl, 8, white, scratch);
            tstep[s][r] = (cli_now() - a) * 1e3 * rig_pool_threads(pool) / NTIMED;
        }
    for (int s = 0; s < NSTEP; s++) {
        cli_pareto_row *row = cli_pareto_add(t, "step", "%d nm", steps[s]);
        if (!row) goto nomem;
        row->is_default = steps[s] == SKIN_LAMBDA_STEP;
        row->is_reference = steps[s] == 1;
        snprintf(row->time_what, sizeof row->time_what, "per colour, AD 8+8, 1 thread");
        row->v[CLI_PARETO_F_TIME_MS] = cli_pareto_median_ms(tstep[s], runs);
        de_stats(lab_s[s], lab_mc, NPTS, &row->v[CLI_PARETO_F_DE_MEAN], &row->v[CLI_PARETO_F_DE_MAX]);
        de_stats(lab_s[s], lab_s[0], NPTS, &row->v[CLI_PARETO_F_DE_MEAN_MODEL], &row->v[CLI_PARETO_F_DE_MAX_MODEL]);
    }
    cli_pareto_header(t, "step",
                      "wavelength step of R(λ) (AD 8+8, linear to 1 nm before the CIE integral), same %d points: "
                      "dE mean/max against the 1 nm spectrum (the reference), dE(MC) against Monte Carlo (sampled "
                      "at 20 nm itself, so it cannot rank steps below 20 nm)",
                      NPTS);

    /* ---- LUT side ---- */
    int K = o->lut_points;
    double *u = malloc(sizeof(double) * (size_t)K), *v = malloc(sizeof(double) * (size_t)K);
    skin_params *rp = malloc(sizeof *rp * (size_t)K);
    double (*lab_d)[3] = malloc(sizeof(double[3]) * (size_t)K), (*lab_l)[3] = malloc(sizeof(double[3]) * (size_t)K);
    if (!u || !v || !rp || !lab_d || !lab_l) {
        free(u); free(v); free(rp); free(lab_d); free(lab_l);
        goto nomem;
    }
    rig_rng rr = rig_rng_make(2, 0);
    for (int i = 0; i < K; i++) {
        /* Uniform over the table's own (cube-root) domain, border bands included. */
        u[i] = rig_rng_uniform(&rr);
        v[i] = rig_rng_uniform(&rr);
        skin_params_default(&rp[i], SKIN_CM_MAX * u[i] * u[i] * u[i], SKIN_CHD_MAX * v[i] * v[i] * v[i]);
    }
    int rc = colours(rp, K, lam5, n5, 8, white, lab_d);
    static const int sizes[] = { 8, 16, 32, 64, 96, 128, 256 };
    enum { NLUT = sizeof sizes / sizeof *sizes };
    double tl[NLUT][8];
    skin_lut *luts[NLUT] = { 0 };
    for (int r = 0; rc == 0 && r < runs; r++)
        for (int s = 0; s < NLUT; s++) {
            skin_lut *l = NULL;
            double a = cli_now();
            if ((rc = skin_lut_build_pool(sizes[s], pool, &l, &e)) < 0) break;
            tl[s][r] = (cli_now() - a) * 1e3;
            skin_lut_free(luts[s]);
            luts[s] = l;
        }
    for (int s = 0; rc == 0 && s < NLUT; s++) {
        cli_pareto_row *row = cli_pareto_add(t, "lut", "N=%d", sizes[s]);
        if (!row) {
            rc = RIG_ENOMEM;
            break;
        }
        row->is_default = sizes[s] == SKIN_LUT_DEFAULT_SIZE;
        snprintf(row->time_what, sizeof row->time_what, "skin_lut_build, %d threads", rig_pool_threads(pool));
        row->v[CLI_PARETO_F_TIME_MS] = cli_pareto_median_ms(tl[s], runs);
        row->v[CLI_PARETO_F_BYTES] = (double)sizes[s] * sizes[s] * 3 * 4;
        for (int i = 0; i < K; i++) {
            float rgb[3];
            skin_lut_sample(luts[s], (float)rp[i].cm, (float)rp[i].chd, rgb);
            double c[3] = { rgb[0], rgb[1], rgb[2] }, xyz[3];
            skin_linear_srgb_to_xyz(c, xyz);
            skin_xyz_to_lab(xyz, white, lab_l[i]);
        }
        de_stats(lab_l, lab_d, K, &row->v[CLI_PARETO_F_DE_MEAN_MODEL], &row->v[CLI_PARETO_F_DE_MAX_MODEL]);
        double lab_g[NPTS][3];
        for (int i = 0; i < NPTS; i++) {
            float rgb[3];
            skin_lut_sample(luts[s], (float)pts[i].cm, (float)pts[i].chd, rgb);
            double c[3] = { rgb[0], rgb[1], rgb[2] }, xyz[3];
            skin_linear_srgb_to_xyz(c, xyz);
            skin_xyz_to_lab(xyz, white, lab_g[i]);
        }
        de_stats(lab_g, lab_mc, NPTS, &row->v[CLI_PARETO_F_DE_MEAN], &row->v[CLI_PARETO_F_DE_MAX]);
    }
    for (int s = 0; s < NLUT; s++) skin_lut_free(luts[s]);
    free(u); free(v); free(rp); free(lab_d); free(lab_l);
    free(scratch);
    if (rc == RIG_ENOMEM) return fail(err, errlen, rc, "skin: out of memory");
    if (rc < 0) return fail(err, errlen, rc, "skin: %s", e.msg);
    cli_pareto_header(t, "lut",
                      "albedo LUT side N (bilinear, cube-root axes): dE mean/max against direct evaluation of the "
                      "model (AD 8+8, 5 nm) at %d random points uniform in the table's domain; dE(MC) against Monte "
                      "Carlo at the %d grid points (floor: the solver's and Monte Carlo's own error); time = build",
                      K, NPTS);
    return 0;
nomem:
    free(scratch);
    return fail(err, errlen, RIG_ENOMEM, "skin: out of memory");
}
