/* arkit.h — the face-tracking vocabulary every module that speaks of ARKit
 * curves shares: the 61 curves of Live Link Face in its packet order (the
 * data/livelink README), 0-51 ARKit blend-shape coefficients in [0, 1],
 * 52-60 head and eye rotations in radians within [-pi, pi].
 *
 * One table, one home: the wire codec (protocol/, wire.h's
 * wire_curve_names) and the face (face/, the mesh's arkit52 map and takes)
 * both name curves by this list, so they cannot drift apart. No
 * dependencies, no I/O, no allocation: any module may include it. */
#ifndef BLUSH_ARKIT_H
#define BLUSH_ARKIT_H

#include <stddef.h>

#define ARKIT_NCURVES 61
#define ARKIT_SHAPE_CURVES 52 /* 0..51 are coefficients, 52.. rotations */

extern const char *const arkit_curve_names[ARKIT_NCURVES];

/* Index of the curve named by the n bytes at name (exact, case-sensitive;
 * no NUL needed), or -1. */
int arkit_curve_index(const char *name, size_t n);

#endif
