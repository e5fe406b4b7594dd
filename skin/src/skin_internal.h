/* Internals of the skin colour model shared by rig/src/skin_*.c. */
#ifndef BLUSH_SKIN_INTERNAL_H
#define BLUSH_SKIN_INTERNAL_H

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "skin.h"

/* Prahl's table: 250-1000 nm every 2 nm. */
#define SKIN__HB_MAX_ROWS 400

typedef struct skin__data {
    /* Raw Prahl table. */
    int nhb;
    double hb_lambda[SKIN__HB_MAX_ROWS], hb_oxy[SKIN__HB_MAX_ROWS], hb_deoxy[SKIN__HB_MAX_ROWS];
    /* Oxy- and deoxy-haemoglobin absorption of whole blood (mm^-1) on the
     * model's 5 nm grid; a set mixes them by its γ. */
    double oxy[SKIN_NLAMBDA], deoxy[SKIN_NLAMBDA];
    /* 1 nm colour weights over 380-780: D65(λ)·cmf(λ) / Σ D65·ȳ. */
    double w1nm[3][401];
    /* Weights of the 5 nm samples when R is interpolated linearly to 1 nm. */
    double w5nm[3][SKIN_NLAMBDA];
    double white[3];
    /* FNV-1a of the three files' bytes, part of the LUT cache key. */
    uint64_t checksum;
    /* Bilirubin's molar extinction (cm^-1/M, decadic) on the 5 nm grid,
     * from the model's own band (skin__bili_eps, no file).
     * bili_checksum, a hash of the band's constants, enters the key of
     * the sets that use it, so changing the band invalidates their LUTs. */
    double bili[SKIN_NLAMBDA];
    uint64_t bili_checksum;
} skin__data;

/* Loads the tables once per process; NULL with err filled on failure (a
 * later call tries again). */
const skin__data *skin__data_get(rig_error *err);

/* Model wavelength k (0..SKIN_NLAMBDA-1) in nm. */
static inline double skin__lambda(int k) { return SKIN_LAMBDA_MIN + SKIN_LAMBDA_STEP * k; }

/* Bilirubin's decadic molar extinction (cm^-1/M) at l nm: the model's
 * parametric band (data.c, docs/SKIN.md "blush2026b"). */
double skin__bili_eps(double l);

/* 0, or an error naming the set's out-of-range bilirubin. */
int skin__model_check(const skin__data *d, const skin_model *m, rig_error *err);

/* p->model, or the default set. */
const skin_model *skin__model_of(const skin_params *p);

/* Optics at model wavelength index k (no range checks). */
void skin__optics_k(const skin__data *d, const skin_params *p, int k,
                        skin_optics *o);

/* ---- adding-doubling (skin_solver.c) ---- */

/* Directions per hemisphere: 1 collimated + 2·nhalf quadrature. */
#define SKIN__AD_MAXHALF 16
#define SKIN__AD_MAXN (1 + 2 * SKIN__AD_MAXHALF)
/* The accurate default, chosen from the convergence study in SKIN.md. */
#define SKIN__AD_DEFAULT_HALF 8

typedef struct skin__ad_top {
    int n;
    double r0;                   /* diffuse reflectance of epidermis + surface alone */
    double tdn[SKIN__AD_MAXN];    /* downward flux into the dermis per unit incident power */
    double tup[SKIN__AD_MAXN];    /* escape to air per unit upward flux at the epidermis base */
    double rb[SKIN__AD_MAXN * SKIN__AD_MAXN]; /* reflection of the top part seen from below */
} skin__ad_top;

/* nhalf 0 means default. Returns the system size n, or a negative code. */
int skin__ad_top_build(int nhalf, double mua, double musp, double thickness, skin__ad_top *top);
int skin__ad_semi_infinite(int nhalf, double mua, double musp, double *rd /* n*n */);
double skin__ad_combine(const skin__ad_top *top, const double *rd);

/* ---- colour (skin_colour.c) ---- */
void skin__xyz_from_5nm(const skin__data *d, const double *refl, double xyz[3]);

/* ---- hashing ---- */
static inline uint64_t skin__fnv1a(uint64_t h, const void *data, size_t len)
{
    const unsigned char *p = data;
    for (size_t i = 0; i < len; i++) {
        h ^= p[i];
        h *= 1099511628211ull;
    }
    return h;
}
#define SKIN__FNV_INIT 14695981039346656037ull

#endif
