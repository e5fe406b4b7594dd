/* Monte Carlo photon transport in the two-layer skin slab; see skin_mc.h. */
#include "skin_mc.h"
#include "skin.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

/* Photons per independently seeded block: large enough that scheduling
 * costs nothing, small enough to spread over threads. */
#define MC_BLOCK 2000
#define MC_MAX_POINTS 256
/* Roulette: below this weight (least absorbing pair) a walk survives with
 * probability 1/10 at ten times the weight. */
#define MC_ROULETTE_W 1e-4
#define MC_ROULETTE_SURVIVE 0.1

/* The project's PRNG (rig.h); uniform in (0, 1]: never 0, so -log is finite. */
typedef rig_rng rng;
static double uniform(rng *r) { return ((rig_rng_next(r) >> 11) + 1) * (1.0 / 9007199254740992.0); }

typedef struct mc_job {
    const skin_mc_config *cfg;
    double g, n, d, mus_e, mus_d, rspec;
    double min_e, min_d;
    const skin_mc_point *pts;
    int npts;
    long nblocks;
    double *sum, *sumsq; /* nblocks × npts */
} mc_job;

static double fresnel_inside(double n, double mui)
{
    double st2 = n * n * (1 - mui * mui);
    if (st2 >= 1) return 1.0;
    double mut = sqrt(1 - st2);
    double rs = (n * mui - mut) / (n * mui + mut), rp = (n * mut - mui) / (n * mut + mui);
    return 0.5 * (rs * rs + rp * rp);
}

static void scatter(rng *r, double g, double *ux, double *uy, double *uz)
{
    double ct;
    if (g == 0) {
        ct = 2 * uniform(r) - 1;
    } else {
        double t = (1 - g * g) / (1 - g + 2 * g * uniform(r));
        ct = (1 + g * g - t * t) / (2 * g);
        if (ct < -1) ct = -1;
        if (ct > 1) ct = 1;
    }
    double st = sqrt(1 - ct * ct), phi = 2 * M_PI * uniform(r), cp = cos(phi), sp = sin(phi);
    double x = *ux, y = *uy, z = *uz;
    if (fabs(z) > 0.99999) {
        *ux = st * cp;
        *uy = st * sp;
        *uz = (z > 0 ? 1 : -1) * ct;
    } else {
        double tmp = sqrt(1 - z * z);
        *ux = st * (x * z * cp - y * sp) / tmp + x * ct;
        *uy = st * (y * z * cp + x * sp) / tmp + y * ct;
        *uz = -st * cp * tmp + z * ct;
    }
    /* Keep the direction a unit vector over thousands of rotations. */
    double nrm = 1 / sqrt(*ux * *ux + *uy * *uy + *uz * *uz);
    *ux *= nrm; *uy *= nrm; *uz *= nrm;
}

static void run_block(mc_job *j, long b, double *tally)
{
    const skin_mc_config *c = j->cfg;
    uint64_t seed = c->seed ^ (0x5851f42d4c957f2dull * (uint64_t)(b + 1));
    rng r = rig_rng_make(seed, 0);
    long first = b * MC_BLOCK, count = c->photons - first < MC_BLOCK ? c->photons - first : MC_BLOCK;
    double *sum = j->sum + b * j->npts, *sumsq = j->sumsq + b * j->npts;
    for (int k = 0; k < j->npts; k++) sum[k] = sumsq[k] = 0;
    for (long p = 0; p < count; p++) {
        for (int k = 0; k < j->npts; k++) tally[k] = 0;
        double z = 0, ux = 0, uy = 0, uz = 1, w = 1 - j->rspec, path[2] = { 0, 0 };
        int layer = 0; /* 0 epidermis, 1 dermis; tracked explicitly, not from z */
        for (;;) {
            /* Free path in units of scattering depth, spent across layers. */
            double s = -log(uniform(&r));
            while (s > 0) {
                double mus = layer ? j->mus_d : j->mus_e, db;
                if (layer == 0) db = uz < 0 ? z / -uz : uz > 0 ? (j->d - z) / uz : INFINITY;
                else db = uz < 0 ? (z - j->d) / -uz : INFINITY;
                double dist = s / mus;
                if (dist < db) {
                    z += dist * uz;
                    path[layer] += dist;
                    break;
                }
                path[layer] += db;
                s -= db * mus;
                if (layer == 0 && uz < 0) {
                    /* Top surface from inside: split into escape and reflection. */
                    z = 0;
                    double f = fresnel_inside(j->n, -uz);
                    if (f < 1) {
                        double e = w * (1 - f);
                        for (int k = 0; k < j->npts; k++)
                            tally[k] += e * exp(-j->pts[k].mua_epi * path[0] - j->pts[k].mua_derm * path[1]);
                        w *= f;
                    }
                    uz = -uz;
                } else {
                    /* Index-matched interface: straight through. */
                    z = j->d;
                    layer = !layer;
                }
            }
            double bound = w * exp(-j->min_e * path[0] - j->min_d * path[1]);
            if (bound < MC_ROULETTE_W) {
                if (uniform(&r) < MC_ROULETTE_SURVIVE) w /= MC_ROULETTE_SURVIVE;
                else break;
            }
            scatter(&r, j->g, &ux, &uy, &uz);
        }
        for (int k = 0; k < j->npts; k++) {
            sum[k] += tally[k];
            sumsq[k] += tally[k] * tally[k];
        }
    }
}

static void mc_chunk(void *ctx, int begin, int end)
{
    mc_job *j = ctx;
    double tally[MC_MAX_POINTS];
    for (int b = begin; b < end; b++) run_block(j, b, tally);
}

int skin_mc_run(const skin_mc_config *cfg, const skin_mc_point *pts, int npts, rig_pool *pool,
                skin_mc_result *out)
{
    if (!cfg || !pts || !out || npts < 1 || npts > MC_MAX_POINTS || cfg->photons < 1 ||
        !(cfg->musp_epi > 0) || !(cfg->musp_derm > 0))
        return RIG_EINVAL;
    mc_job j;
    memset(&j, 0, sizeof j);
    j.cfg = cfg;
    j.g = cfg->g > 0 ? cfg->g : SKIN_G;
    j.n = cfg->index > 0 ? cfg->index : SKIN_INDEX;
    j.d = cfg->thickness > 0 ? cfg->thickness : SKIN_EPI_MM;
    if (!(j.g < 1)) return RIG_EINVAL;
    j.mus_e = cfg->musp_epi / (1 - j.g);
    j.mus_d = cfg->musp_derm / (1 - j.g);
    j.rspec = (j.n - 1) * (j.n - 1) / ((j.n + 1) * (j.n + 1));
    j.min_e = j.min_d = INFINITY;
    for (int k = 0; k < npts; k++) {
        if (!(pts[k].mua_epi >= 0) || !(pts[k].mua_derm >= 0)) return RIG_EINVAL;
        if (pts[k].mua_epi < j.min_e) j.min_e = pts[k].mua_epi;
        if (pts[k].mua_derm < j.min_d) j.min_d = pts[k].mua_derm;
    }
    /* Without absorption in the dermis a walk in a semi-infinite medium has
     * no finite mean length; the model never has it (baseline > 0.02). */
    if (!(j.min_d > 0)) return RIG_EINVAL;
    j.pts = pts;
    j.npts = npts;
    j.nblocks = (cfg->photons + MC_BLOCK - 1) / MC_BLOCK;
    if (j.nblocks > 1000000) return RIG_EINVAL;
    j.sum = calloc((size_t)j.nblocks * (size_t)npts, sizeof(double));
    j.sumsq = calloc((size_t)j.nblocks * (size_t)npts, sizeof(double));
    if (!j.sum || !j.sumsq) {
        free(j.sum);
        free(j.sumsq);
        return RIG_ENOMEM;
    }
    rig_pool_run(pool, (int)j.nblocks, 1, mc_chunk, &j);
    for (int k = 0; k < npts; k++) {
        double s = 0, s2 = 0;
        for (long b = 0; b < j.nblocks; b++) {
            s += j.sum[b * npts + k];
            s2 += j.sumsq[b * npts + k];
        }
        double nph = (double)cfg->photons, mean = s / nph, var = s2 / nph - mean * mean;
        out[k].r = mean;
        out[k].se = sqrt((var > 0 ? var : 0) / nph);
    }
    free(j.sum);
    free(j.sumsq);
    return 0;
}
