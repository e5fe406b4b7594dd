/* OpenCV references for the benchmarks (cv_refs.cpp, the project's only C++):
 * what `blush bench` compares the product code with. Every exception
 * becomes an error code. Not linked by blushd or the libraries. */
#ifndef BLUSH_CV_REFS_H
#define BLUSH_CV_REFS_H

#include "rig.h"

#ifdef __cplusplus
extern "C" {
#endif

/* filter2D with the normalised disk of radius r (reflected borders). */
int bench_cv_filter2d_disk(const float *src, int w, int h, int radius, float *dst);
/* The evaluation equation composed from OpenCV calls. */
int bench_cv_eval(const rig_subject *s, const rig_resolved *rs, float *out);

#ifdef __cplusplus
}
#endif

#endif
