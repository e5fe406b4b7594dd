#ifndef BLUSH_CV_CHART_H
#define BLUSH_CV_CHART_H
/* ColorChecker 24 detection and a 3x3 colour correction to linear sRGB,
 * through OpenCV's contrib `mcc` module (cv_chart.cpp, the only place the
 * unmix command touches OpenCV; the skin library stays C). */
#include <stddef.h>

#ifdef __cplusplus
extern "C" {
#endif

#define CV_CHART_PATCHES 24
#define CV_CHART_NOT_FOUND (-2) /* the detector found no chart */

typedef struct cv_chart {
    /* out_c = sum_k in_k · ccm[3k + c], linear RGB in, linear sRGB out. */
    double ccm[9];
    double measured[CV_CHART_PATCHES][3];  /* patch means as found, linear */
    double corrected[CV_CHART_PATCHES][3]; /* measured · ccm */
    double reference[CV_CHART_PATCHES][3]; /* the chart's reference, linear sRGB (D65) */
    int used[CV_CHART_PATCHES];            /* 1 where the fit used the patch (not clipped) */
    int nused;
    double corners[8]; /* the chart's box in the image, x,y four times */
} cv_chart;

/* Finds a ColorChecker 24 in rgb (linear, 3·w·h interleaved; shown to the
 * detector as 8-bit sRGB) and fits the correction by CIEDE2000. 0 on
 * success; CV_CHART_NOT_FOUND or -1 with err filled. */
int cv_chart_fit(const float *rgb, int w, int h, cv_chart *out, char *err, size_t elen);

/* The 24 reference colours OpenCV's ccm holds for the chart, as linear
 * sRGB (D65, Bradford-adapted from its D50 CIELAB). 0 or -1 with err. */
int cv_chart_reference(double ref[CV_CHART_PATCHES][3], char *err, size_t elen);

#ifdef __cplusplus
}
#endif
#endif
