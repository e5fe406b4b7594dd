/* Slow, simple double-precision references of MODEL.md, for the tests and
 * for benchmarks that report error against the model's definition. */
#ifndef BLUSH_RIGREF_H
#define BLUSH_RIGREF_H

#include "rig.h"

/* Brute-force clipped disk mean and standard deviation. */
void ref_local_stats(const float *m, int w, int h, int r, double *mu, double *sigma);
/* Area average with fractional coverage, by explicit overlap of cells. */
void ref_area(const double *src, int sw, int sh, double *dst, int dw, int dh);
/* GL_LINEAR + CLAMP_TO_EDGE sample of a bw×bh texture at output pixel (x, y) of W×H. */
double ref_bilinear(const float *tex, int bw, int bh, int W, int H, int x, int y);
/* MODEL.md section 2 from scratch: Δb and Δs for target t at bw×bh, and H0. */
void ref_basis(const float *hn, const float *t, int W, int H, int r, double eps, double smax, int bw,
               int bh, double *db, double *ds, double *h0);
/* MODEL.md section 3 for normalised weights over a subject's stored basis. */
void ref_eval(const rig_subject *s, const double *weights /* per basis */, double g, double *out);

/* Deterministic test maps. */
void ref_fill_map(float *m, int w, int h, unsigned seed, float base, float amp);

#endif
