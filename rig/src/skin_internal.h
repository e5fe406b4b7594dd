/* Internals of the skin colour model shared by rig/src/skin_*.c. */
#ifndef BLUSH_SKIN_INTERNAL_H
#define BLUSH_SKIN_INTERNAL_H

#include "rig_internal.h"

/* Prahl's table: 250-1000 nm every 2 nm. */
#define RIG__HB_MAX_ROWS 400

typedef struct rig__skin_data {
    /* Raw Prahl table. */
    int nhb;
    double hb_lambda[RIG__HB_MAX_ROWS], hb_oxy[RIG__HB_MAX_ROWS], hb_deoxy[RIG__HB_MAX_ROWS];
    /* Oxy- and deoxy-haemoglobin absorption of whole blood (mm^-1) on the
     * model's 5 nm grid; a set mixes them by its γ. */
    double oxy[RIG_SKIN_NLAMBDA], deoxy[RIG_SKIN_NLAMBDA];
    /* 1 nm colour weights over 380-780: D65(λ)·cmf(λ) / Σ D65·ȳ. */
    double w1nm[3][401];
    /* Weights of the 5 nm samples when R is interpolated linearly to 1 nm. */
    double w5nm[3][RIG_SKIN_NLAMBDA];
    double white[3];
    /* FNV-1a of the three files' bytes, part of the LUT cache key. */
    uint64_t checksum;
} rig__skin_data;

/* Loads the tables once per process; NULL with err filled on failure (a
 * later call tries again). */
const rig__skin_data *rig__skin_data_get(rig_error *err);

/* Model wavelength k (0..RIG_SKIN_NLAMBDA-1) in nm. */
static inline double rig__skin_lambda(int k) { return RIG_SKIN_LAMBDA_MIN + RIG_SKIN_LAMBDA_STEP * k; }

/* p->model, or the default set. */
const rig_skin_model *rig__skin_model_of(const rig_skin_params *p);

/* Optics at model wavelength index k (no range checks). */
void rig__skin_optics_k(const rig__skin_data *d, const rig_skin_params *p, int k,
                        rig_skin_optics *o);

/* ---- adding-doubling (skin_solver.c) ---- */

/* Directions per hemisphere: 1 collimated + 2·nhalf quadrature. */
#define RIG__AD_MAXHALF 16
#define RIG__AD_MAXN (1 + 2 * RIG__AD_MAXHALF)
/* The accurate default, chosen from the convergence study in SKIN.md. */
#define RIG__AD_DEFAULT_HALF 8

typedef struct rig__ad_top {
    int n;
    double r0;                   /* diffuse reflectance of epidermis + surface alone */
    double tdn[RIG__AD_MAXN];    /* downward flux into the dermis per unit incident power */
    double tup[RIG__AD_MAXN];    /* escape to air per unit upward flux at the epidermis base */
    double rb[RIG__AD_MAXN * RIG__AD_MAXN]; /* reflection of the top part seen from below */
} rig__ad_top;

/* nhalf 0 means default. Returns the system size n, or a negative code. */
int rig__ad_top_build(int nhalf, double mua, double musp, double thickness, rig__ad_top *top);
int rig__ad_semi_infinite(int nhalf, double mua, double musp, double *rd /* n*n */);
double rig__ad_combine(const rig__ad_top *top, const double *rd);

/* ---- colour (skin_colour.c) ---- */
void rig__skin_xyz_from_5nm(const rig__skin_data *d, const double *refl, double xyz[3]);

/* ---- hashing ---- */
static inline uint64_t rig__fnv1a(uint64_t h, const void *data, size_t len)
{
    const unsigned char *p = data;
    for (size_t i = 0; i < len; i++) {
        h ^= p[i];
        h *= 1099511628211ull;
    }
    return h;
}
#define RIG__FNV_INIT 14695981039346656037ull

#endif
