/* blush bench skin: accuracy of the skin colour model and its table.
 *
 *  1. The transport solver (adding-doubling) and, for comparison, the
 *     paper's kind of diffusion solver against Monte Carlo photon transport
 *     in the same slab, per test point: R at a few wavelengths and CIEDE2000.
 *     Monte Carlo runs at every 20 nm; both solvers are sampled at the same
 *     wavelengths and all spectra go through the same interpolation to 1 nm,
 *     so ΔE measures the solvers, not the sampling.
 *  2. LUT side N against interpolation error: max and mean CIEDE2000 of the
 *     bilinear table against direct evaluation at random points.
 *  3. Build time of the default table (cold, no cache) and of a cache hit. */
#include "cli.h"
#include "skin_mc.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#define MC_STEP 20
#define MC_NL ((780 - 380) / MC_STEP + 1)

static const double CM_PTS[] = { 0, 0.005, 0.05, 0.15, 0.5 };
static const double CHD_PTS[] = { 0, 0.01, 0.05, 0.32 };
#define NCM ((int)(sizeof CM_PTS / sizeof *CM_PTS))
#define NCHD ((int)(sizeof CHD_PTS / sizeof *CHD_PTS))
#define NPTS (NCM * NCHD)

static void lab_of(const double *lambda, const double *r, int n, const double white[3], double lab[3])
{
    double xyz[3];
    rig_skin_sparse_spectrum_to_xyz(lambda, r, n, xyz, NULL);
    rig_xyz_to_lab(xyz, white, lab);
}

static int cmp_d(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return x < y ? -1 : x > y;
}

static double median(double *v, int n)
{
    double *c = malloc(sizeof(double) * (size_t)n);
    if (!c) return NAN;
    memcpy(c, v, sizeof(double) * (size_t)n);
    qsort(c, (size_t)n, sizeof *c, cmp_d);
    double m = n % 2 ? c[n / 2] : 0.5 * (c[n / 2 - 1] + c[n / 2]);
    free(c);
    return m;
}

typedef struct direct_job {
    const double *u, *v;
    double (*lab)[3];
    int failed;
} direct_job;

static void direct_chunk(void *ctx, int begin, int end)
{
    direct_job *j = ctx;
    for (int i = begin; i < end; i++) {
        rig_skin_params p;
        rig_skin_params_default(&p, RIG_SKIN_CM_MAX * pow(j->u[i], 3), RIG_SKIN_CHD_MAX * pow(j->v[i], 3));
        rig_skin_result r;
        if (rig_skin_eval(&p, &r, NULL) < 0) j->failed = 1;
        memcpy(j->lab[i], r.lab, sizeof r.lab);
    }
}

int cli_bench_skin_main(int argc, char **argv)
{
    long photons = 50000, npoints = 200;
    int skip_mc = 0;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--help") || !strcmp(argv[i], "-h")) {
            printf("usage: blush bench skin [--photons P] [--points K] [--no-mc]\n"
                   "  Solver accuracy against Monte Carlo (P photons per wavelength, default 50000),\n"
                   "  LUT size against interpolation error at K random points (default 200), and the\n"
                   "  default table's build time. Takes a few minutes on two cores.\n");
            return CLI_OK;
        } else if (!strcmp(argv[i], "--photons") && i + 1 < argc) {
            if (cli_parse_int(argv[++i], 100, 100000000, &photons) < 0)
                return cli_usage_error("bench skin", "--photons: bad value \"%s\"", argv[i]);
        } else if (!strcmp(argv[i], "--points") && i + 1 < argc) {
            if (cli_parse_int(argv[++i], 1, 100000, &npoints) < 0)
                return cli_usage_error("bench skin", "--points: bad value \"%s\"", argv[i]);
        } else if (!strcmp(argv[i], "--no-mc")) {
            skip_mc = 1;
        } else {
            return cli_usage_error("bench skin", "unknown option \"%s\"", argv[i]);
        }
    }
    rig_error err;
    double white[3];
    if (rig_skin_white_xyz(white, &err) < 0) {
        cli_error("bench skin: %s", err.msg);
        return CLI_FAIL;
    }
    rig_pool *pool = cli_pool();
    int threads = pool ? rig_pool_threads(pool) : 1;
    printf("blush bench skin  (%d threads, %ld CPUs online)\n", threads, sysconf(_SC_NPROCESSORS_ONLN));
    printf("slab: epidermis %.2f mm over semi-infinite dermis, n %.1f under air, HG g %.1f (mus = mus'/(1-g)),\n"
           "      collimated normal beam, specular excluded; betam %.2f, Che = %.2f Chd\n\n",
           RIG_SKIN_EPI_MM, RIG_SKIN_INDEX, RIG_SKIN_G, RIG_SKIN_BETAM_DEFAULT, RIG_SKIN_CHE_PER_CHD);

    /* ---- 1. solvers against Monte Carlo ---- */
    if (!skip_mc) {
        static double lam[MC_NL], mc[NPTS][MC_NL], mcse[NPTS][MC_NL], ad[NPTS][MC_NL], dif[NPTS][MC_NL];
        double t0 = cli_now();
        for (int k = 0; k < MC_NL; k++) {
            lam[k] = 380 + MC_STEP * k;
            skin_mc_point pts[NPTS];
            rig_skin_optics o[NPTS];
            for (int a = 0; a < NCM; a++)
                for (int b = 0; b < NCHD; b++) {
                    rig_skin_params p;
                    rig_skin_params_default(&p, CM_PTS[a], CHD_PTS[b]);
                    int i = a * NCHD + b;
                    if (rig_skin_optics_at(&p, lam[k], &o[i], &err) < 0) {
                        cli_error("bench skin: %s", err.msg);
                        return CLI_FAIL;
                    }
                    pts[i].mua_epi = o[i].mua_epi;
                    pts[i].mua_derm = o[i].mua_derm;
                    ad[i][k] = rig_skin_slab_reflectance(&o[i], 0);
                    dif[i][k] = rig_skin_slab_reflectance_diffusion(&o[i]);
                }
            skin_mc_config cfg = { o[0].musp_epi, o[0].musp_derm, 0, 0, 0, photons, 0x5eed0000u + (uint64_t)k };
            skin_mc_result res[NPTS];
            if (skin_mc_run(&cfg, pts, NPTS, pool, res) < 0) {
                cli_error("bench skin: Monte Carlo failed at %g nm", lam[k]);
                return CLI_FAIL;
            }
            for (int i = 0; i < NPTS; i++) {
                mc[i][k] = res[i].r;
                mcse[i][k] = res[i].se;
            }
            fprintf(stderr, "\rblush bench skin: Monte Carlo %3.0f nm (%.0f s)   ", lam[k], cli_now() - t0);
        }
        fprintf(stderr, "\n");
        double tmc = cli_now() - t0;
        printf("1. Solver accuracy against Monte Carlo (%ld photons per wavelength, %d wavelengths 380-780 nm every %d nm, %.0f s)\n",
               photons, MC_NL, MC_STEP, tmc);
        printf("   R: Monte Carlo ± standard error / adding-doubling / diffusion (multipole+dipole);\n"
               "   ΔE2000 of each solver's colour against the Monte Carlo colour\n");
        printf("   %-6s %-5s | %-27s | %-27s | %-27s | %7s %7s\n", "Cm", "Chd", "R(460 nm)", "R(560 nm)",
               "R(660 nm)", "ΔE AD", "ΔE diff");
        double dead[NPTS], dedif[NPTS];
        int show[3] = { (460 - 380) / MC_STEP, (560 - 380) / MC_STEP, (660 - 380) / MC_STEP };
        for (int i = 0; i < NPTS; i++) {
            double lm[3], la[3], ld[3];
            lab_of(lam, mc[i], MC_NL, white, lm);
            lab_of(lam, ad[i], MC_NL, white, la);
            lab_of(lam, dif[i], MC_NL, white, ld);
            dead[i] = rig_ciede2000(la, lm);
            dedif[i] = rig_ciede2000(ld, lm);
            printf("   %-6.3f %-5.2f |", CM_PTS[i / NCHD], CHD_PTS[i % NCHD]);
            for (int s = 0; s < 3; s++) {
                int k = show[s];
                printf(" %.4f±%.4f %.4f %.4f |", mc[i][k], mcse[i][k], ad[i][k], dif[i][k]);
            }
            printf(" %7.3f %7.3f\n", dead[i], dedif[i]);
        }
        double mxa = 0, mxd = 0;
        for (int i = 0; i < NPTS; i++) {
            if (dead[i] > mxa) mxa = dead[i];
            if (dedif[i] > mxd) mxd = dedif[i];
        }
        printf("   adding-doubling vs Monte Carlo: median %.3f  max %.3f ΔE2000 (target ≤ 1.0; includes MC noise)\n",
               median(dead, NPTS), mxa);
        printf("   diffusion       vs Monte Carlo: median %.3f  max %.3f ΔE2000\n\n", median(dedif, NPTS), mxd);
    }

    /* ---- 2. LUT size against interpolation error ---- */
    double *u = malloc(sizeof(double) * (size_t)npoints), *v = malloc(sizeof(double) * (size_t)npoints);
    double (*ref)[3] = malloc(sizeof(double[3]) * (size_t)npoints);
    if (!u || !v || !ref) {
        cli_error("bench skin: out of memory");
        return CLI_FAIL;
    }
    uint64_t s = 0x9e3779b97f4a7c15ull;
    for (long i = 0; i < npoints; i++) {
        /* Uniform over the table's own (cube-root) domain, edges included. */
        s = s * 6364136223846793005ull + 1442695040888963407ull;
        u[i] = (double)(s >> 11) / 9007199254740992.0;
        s = s * 6364136223846793005ull + 1442695040888963407ull;
        v[i] = (double)(s >> 11) / 9007199254740992.0;
    }
    double t0 = cli_now();
    direct_job dj = { u, v, ref, 0 };
    rig_pool_run(pool, (int)npoints, 1, direct_chunk, &dj);
    double tdirect = cli_now() - t0;
    if (dj.failed) {
        cli_error("bench skin: direct evaluation failed");
        return CLI_FAIL;
    }
    printf("2. LUT side N against error (bilinear sampling vs direct evaluation at %ld random points,\n"
           "   uniform in (cbrt(Cm/0.5), cbrt(Chd/0.32)); direct: %.1f ms per point per thread)\n",
           npoints, 1e3 * tdirect * threads / (double)npoints);
    printf("   %5s %10s %10s %10s %9s\n", "N", "max ΔE", "mean ΔE", "p99 ΔE", "build s");
    static const int sizes[] = { 8, 16, 24, 32, 48, 64, 96, 128, 256 };
    double *de = malloc(sizeof(double) * (size_t)npoints);
    for (size_t si = 0; si < sizeof sizes / sizeof *sizes; si++) {
        rig_lut *lut = NULL;
        double tb = cli_now();
        if (rig_lut_build_pool(sizes[si], pool, &lut, &err) < 0) {
            cli_error("bench skin: %s", err.msg);
            return CLI_FAIL;
        }
        tb = cli_now() - tb;
        double mx = 0, sum = 0;
        for (long i = 0; i < npoints; i++) {
            float rgb[3];
            rig_lut_sample(lut, (float)(RIG_SKIN_CM_MAX * pow(u[i], 3)), (float)(RIG_SKIN_CHD_MAX * pow(v[i], 3)), rgb);
            double r[3] = { rgb[0], rgb[1], rgb[2] }, xyz[3], lab[3];
            rig_linear_srgb_to_xyz(r, xyz);
            rig_xyz_to_lab(xyz, white, lab);
            de[i] = rig_ciede2000(lab, ref[i]);
            if (de[i] > mx) mx = de[i];
            sum += de[i];
        }
        qsort(de, (size_t)npoints, sizeof *de, cmp_d);
        printf("   %5d %10.4f %10.4f %10.4f %9.2f%s\n", sizes[si], mx, sum / (double)npoints,
               de[(size_t)((npoints - 1) * 0.99)], tb, sizes[si] == RIG_LUT_DEFAULT_SIZE ? "   <- default" : "");
        rig_lut_free(lut);
    }
    free(de);
    free(u);
    free(v);
    free(ref);

    /* ---- 3. default table: cold build and cache hit ---- */
    char dir[] = "/tmp/blush-bench-skin-XXXXXX";
    if (!mkdtemp(dir)) {
        cli_error("bench skin: cannot make a temporary cache folder");
        return CLI_FAIL;
    }
    const char *old = getenv("BLUSH_CACHE_DIR");
    char *saved = old ? strdup(old) : NULL;
    setenv("BLUSH_CACHE_DIR", dir, 1);
    rig_lut *lut = NULL;
    double tc = cli_now();
    int from = -1, rc = rig_lut_cached(RIG_LUT_DEFAULT_SIZE, pool, &lut, &from, &err);
    tc = cli_now() - tc;
    rig_lut_free(lut);
    lut = NULL;
    double th = cli_now();
    int from2 = -1;
    if (rc == 0) rc = rig_lut_cached(RIG_LUT_DEFAULT_SIZE, pool, &lut, &from2, &err);
    th = cli_now() - th;
    rig_lut_free(lut);
    char path[4400];
    if (rig_lut_cache_path(RIG_LUT_DEFAULT_SIZE, path, sizeof path, NULL) == 0) unlink(path);
    rmdir(dir);
    if (saved) setenv("BLUSH_CACHE_DIR", saved, 1);
    else unsetenv("BLUSH_CACHE_DIR");
    free(saved);
    if (rc < 0) {
        cli_error("bench skin: %s", err.msg);
        return CLI_FAIL;
    }
    printf("\n3. Default table %dx%d: cold build %.2f s on %d threads (target < 10 s on two cores), cache hit %.4f s%s\n",
           RIG_LUT_DEFAULT_SIZE, RIG_LUT_DEFAULT_SIZE, tc, threads, th,
           (from == 0 && from2 == 1) ? "" : "  (cache did not behave: check)");
    return CLI_OK;
}
