/* Area-average and bilinear resampling with MODEL.md's conventions. */
#include "rig_internal.h"

#include <stdlib.h>
#include <string.h>

/* Coverage of output cell [k*s, (k+1)*s) (s = src/dst) over source pixels:
 * per output index, the first source pixel and a list of weights. Shared by
 * rows and columns, so the 2-D filter is two separable passes in double. */
typedef struct area_axis {
    int *first, *count;
    double *w; /* count[k] weights starting at offset[k] */
    int *offset;
} area_axis;

static int area_axis_init(area_axis *ax, int src, int dst)
{
    ax->first = malloc(sizeof(int) * (size_t)dst);
    ax->count = malloc(sizeof(int) * (size_t)dst);
    ax->offset = malloc(sizeof(int) * (size_t)dst);
    /* Each output cell touches at most ceil(src/dst)+1 source pixels. */
    size_t per = (size_t)(src / dst) + 2;
    ax->w = malloc(sizeof(double) * per * (size_t)dst);
    if (!ax->first || !ax->count || !ax->offset || !ax->w) return RIG_ENOMEM;
    double scale = (double)src / (double)dst;
    int off = 0;
    for (int k = 0; k < dst; k++) {
        double a = k * scale, b = (k + 1) * scale;
        int i0 = (int)a, i1 = (int)b;
        if (i1 >= src) i1 = src - 1;
        if ((double)i1 >= b && i1 > i0) i1--; /* b on a pixel boundary */
        ax->first[k] = i0;
        ax->offset[k] = off;
        int c = 0;
        for (int i = i0; i <= i1; i++) {
            double lo = i > a ? i : a, hi = i + 1 < b ? i + 1 : b;
            double wgt = (hi - lo) / scale;
            ax->w[off + c++] = wgt > 0 ? wgt : 0;
        }
        ax->count[k] = c;
        off += c;
    }
    return 0;
}

static void area_axis_free(area_axis *ax)
{
    free(ax->first); free(ax->count); free(ax->offset); free(ax->w);
}

int rig_resample_area(const float *src, int sw, int sh, float *dst, int dw, int dh)
{
    if (sw < 1 || sh < 1 || dw < 1 || dh < 1) return RIG_EINVAL;
    area_axis ax = {0}, ay = {0};
    double *tmp = malloc(sizeof(double) * (size_t)dw * (size_t)sh);
    int rc = RIG_ENOMEM;
    if (!tmp || area_axis_init(&ax, sw, dw) < 0 || area_axis_init(&ay, sh, dh) < 0) goto done;
    for (int y = 0; y < sh; y++) {
        const float *row = src + (size_t)y * (size_t)sw;
        double *out = tmp + (size_t)y * (size_t)dw;
        for (int k = 0; k < dw; k++) {
            double s = 0;
            const double *w = ax.w + ax.offset[k];
            const float *p = row + ax.first[k];
            for (int c = 0; c < ax.count[k]; c++) s += w[c] * p[c];
            out[k] = s;
        }
    }
    for (int k = 0; k < dh; k++) {
        float *out = dst + (size_t)k * (size_t)dw;
        const double *w = ay.w + ay.offset[k];
        for (int x = 0; x < dw; x++) {
            double s = 0;
            for (int c = 0; c < ay.count[k]; c++) s += w[c] * tmp[(size_t)(ay.first[k] + c) * (size_t)dw + x];
            out[x] = (float)s;
        }
    }
    rc = 0;
done:
    area_axis_free(&ax);
    area_axis_free(&ay);
    free(tmp);
    return rc;
}

int rig_resample_bilinear(const float *src, int sw, int sh, float *dst, int dw, int dh)
{
    if (sw < 1 || sh < 1 || dw < 1 || dh < 1) return RIG_EINVAL;
    int *x0 = malloc(sizeof(int) * (size_t)dw), *x1 = malloc(sizeof(int) * (size_t)dw);
    float *tx = malloc(sizeof(float) * (size_t)dw);
    if (!x0 || !x1 || !tx) { free(x0); free(x1); free(tx); return RIG_ENOMEM; }
    for (int x = 0; x < dw; x++) rig__bilinear_coord(x, dw, sw, &x0[x], &x1[x], &tx[x]);
    for (int y = 0; y < dh; y++) {
        int y0, y1;
        float ty;
        rig__bilinear_coord(y, dh, sh, &y0, &y1, &ty);
        const float *r0 = src + (size_t)y0 * (size_t)sw, *r1 = src + (size_t)y1 * (size_t)sw;
        float *out = dst + (size_t)y * (size_t)dw;
        for (int x = 0; x < dw; x++) {
            float a = r0[x0[x]] + (r0[x1[x]] - r0[x0[x]]) * tx[x];
            float b = r1[x0[x]] + (r1[x1[x]] - r1[x0[x]]) * tx[x];
            out[x] = a + (b - a) * ty;
        }
    }
    free(x0); free(x1); free(tx);
    return 0;
}

int rig_resample(const float *src, int sw, int sh, float *dst, int dw, int dh)
{
    if (!src || !dst || sw < 1 || sh < 1 || dw < 1 || dh < 1) return RIG_EINVAL;
    if (dw == sw && dh == sh) {
        memcpy(dst, src, sizeof(float) * (size_t)sw * (size_t)sh);
        return 0;
    }
    if (dw <= sw && dh <= sh) return rig_resample_area(src, sw, sh, dst, dw, dh);
    if (dw >= sw && dh >= sh) return rig_resample_bilinear(src, sw, sh, dst, dw, dh);
    int mw = dw < sw ? dw : sw, mh = dh < sh ? dh : sh;
    float *mid = malloc(sizeof(float) * (size_t)mw * (size_t)mh);
    int rc = mid ? rig_resample_area(src, sw, sh, mid, mw, mh) : RIG_ENOMEM;
    if (rc == 0) rc = rig_resample_bilinear(mid, mw, mh, dst, dw, dh);
    free(mid);
    return rc;
}
