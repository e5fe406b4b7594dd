/* The exhaustive unmix (bench and tests only): the reference the product's
 * skin_unmix is measured against. See skin_unmix_ref.c for the method. */
#ifndef BLUSH_SKIN_UNMIX_REF_H
#define BLUSH_SKIN_UNMIX_REF_H

#include <stddef.h>

#include "rig.h"
#include "skin.h"

/* As skin_unmix; with shading non-NULL the table colour is scaled to each
 * pixel's luminance and shading[i] receives the scale (the photo path's
 * per-pixel fit). */
int skin_unmix_ref(const skin_lut *lut, const float *rgb, size_t n, rig_pool *pool, float *cm, float *chd,
                   float *residual_de, float *shading, skin_unmix_stats *stats, rig_error *err);

#endif
