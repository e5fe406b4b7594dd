/* Internal to face/: shared helpers of the mesh, expression and ARKit code. */
#ifndef BLUSH_FACE_INTERNAL_H
#define BLUSH_FACE_INTERNAL_H

#include "face.h"

#include <math.h>

/* Formats err like snprintf and returns code (err may be NULL). */
int face__err(char *err, size_t errlen, int code, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));

/* One triangle's walk over pixel centres: (x, y) is the centre of pixel
 * (x, y), the box is clipped to W x H. face__tri_setup returns 0 for a
 * triangle with no area; face__tri_at gives the barycentrics b0, b1 (b2 =
 * 1 - b0 - b1) and whether the centre is inside, edges counted in down to
 * -tol. Shared by the UV rasteriser and capture's rasterisers, so the
 * three agree texel for texel. */
typedef struct {
    double X[3], Y[3], inv;
    int x0, x1, y0, y1;
} face__tri;

static inline int face__tri_setup(face__tri *t, int W, int H)
{
    const double *X = t->X, *Y = t->Y;
    double area = (X[1] - X[0]) * (Y[2] - Y[0]) - (X[2] - X[0]) * (Y[1] - Y[0]);
    if (fabs(area) < 1e-12) return 0;
    t->x0 = (int)ceil(fmin(X[0], fmin(X[1], X[2])));
    t->x1 = (int)floor(fmax(X[0], fmax(X[1], X[2])));
    t->y0 = (int)ceil(fmin(Y[0], fmin(Y[1], Y[2])));
    t->y1 = (int)floor(fmax(Y[0], fmax(Y[1], Y[2])));
    if (t->x0 < 0) t->x0 = 0;
    if (t->y0 < 0) t->y0 = 0;
    if (t->x1 > W - 1) t->x1 = W - 1;
    if (t->y1 > H - 1) t->y1 = H - 1;
    t->inv = 1.0 / area;
    return 1;
}

static inline int face__tri_at(const face__tri *t, int x, int y, double tol, double *b0, double *b1)
{
    const double *X = t->X, *Y = t->Y;
    *b0 = ((X[1] - x) * (Y[2] - y) - (X[2] - x) * (Y[1] - y)) * t->inv;
    *b1 = ((X[2] - x) * (Y[0] - y) - (X[0] - x) * (Y[2] - y)) * t->inv;
    return !(*b0 < -tol || *b1 < -tol || 1.0 - *b0 - *b1 < -tol);
}

#endif
