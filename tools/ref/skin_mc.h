/* Monte Carlo reference for the two-layer skin slab (bench and tests only).
 *
 * A plain photon random walk: collimated beam at normal incidence entering
 * through a Fresnel surface (the specular part is not counted), epidermis of
 * the given thickness over a semi-infinite dermis, index matched between
 * layers, Henyey-Greenstein scattering with μs = μs'/(1-g), partial Fresnel
 * reflection (photon splitting) at the top surface from inside.
 *
 * Absorption enters by Beer-Lambert weighting of each escaping photon's path
 * lengths in the two layers ("white" Monte Carlo): one set of walks at one
 * wavelength's scattering serves any number of absorption pairs, and each
 * estimate is unbiased; Russian roulette ends walks whose weight is below
 * 1e-4 for even the least absorbing pair. Deterministic for a given seed,
 * whatever the thread count (photons run in fixed, separately seeded blocks
 * summed in order). */
#ifndef BLUSH_SKIN_MC_H
#define BLUSH_SKIN_MC_H

#include <stdint.h>

#include "rig.h"
#include "skin.h"

typedef struct skin_mc_config {
    double musp_epi, musp_derm; /* mm^-1 */
    double g;                   /* 0: SKIN_G */
    double index;               /* 0: SKIN_INDEX */
    double thickness;           /* 0: SKIN_EPI_MM */
    long photons;
    uint64_t seed;
} skin_mc_config;

typedef struct skin_mc_point {
    double mua_epi, mua_derm;
} skin_mc_point;

typedef struct skin_mc_result {
    double r;  /* diffuse reflectance per unit incident power */
    double se; /* its standard error */
} skin_mc_result;

/* Runs cfg->photons walks; out[i] for pts[i]. pool may be NULL. Returns 0 or
 * RIG_EINVAL / RIG_ENOMEM. */
int skin_mc_run(const skin_mc_config *cfg, const skin_mc_point *pts, int npts, rig_pool *pool,
                skin_mc_result *out);

#endif
