/* llcurves.h — what happens to a Live Link packet's curves before they
 * reach a rig (llcurves.c, docs/SERVER.md "Live Link Face"): pure
 * functions, no I/O but the map file read at start-up and on SIGHUP.
 *
 *     packet values --clamp to the curve's range, NaN/inf held--> sane
 *        --neutral calibration: max(0, (v - rest) / (1 - rest))--> calibrated
 *        --curve map: gain * v + offset, clamped to [min, max]--> mapped
 *        --> the rig (SET_CURVES, then the emotion table) */
#ifndef BLUSH_SRV_LLCURVES_H
#define BLUSH_SRV_LLCURVES_H

#include <stddef.h>

#include "wire.h"

/* --curve-map FILE: per curve gain, offset and clamp; curves the file does
 * not name pass unchanged (gain 1, offset 0, their whole range). */
typedef struct srv_curve_map {
    float gain[WIRE_NCURVES], offset[WIRE_NCURVES];
    float lo[WIRE_NCURVES], hi[WIRE_NCURVES];
    int rows; /* rows the file gave; 0 = identity */
} srv_curve_map;

/* A curve's valid range: [0, 1] for the 52 coefficients, [-pi, pi] for
 * the rotations. */
void srv_curve_range(int curve, float *lo, float *hi);
void srv_curve_map_identity(srv_curve_map *m);
/* Reads a CSV of `curve,gain,offset,min,max` rows (an optional header of
 * those words, `#` comments, blank lines). Every value is checked: an
 * unknown or repeated curve, a field that is not a finite number, min >
 * max, min or max outside the curve's range, or a wrong field count is an
 * error naming FILE:LINE and the field. *m is written only on success. */
int srv_curve_map_load(const char *path, srv_curve_map *m, char *err, size_t errlen);

/* Counts of packet values that were not applied as sent. */
typedef struct srv_curve_clamps {
    unsigned long long range;     /* finite but outside the curve's range: clamped */
    unsigned long long nonfinite; /* NaN or infinite: the last applied value kept */
} srv_curve_clamps;

/* in: the packet's curves as sent (any float); prev: the last sane curves
 * of this actor (0s before the first); out: sane curves. A non-finite value
 * keeps prev's, an out-of-range one is clamped to its range, both counted
 * into *c. out may be in. */
void srv_curve_sanitize(const float *in, const float *prev, float *out, srv_curve_clamps *c);
/* The neutral pose: each coefficient becomes max(0, (v - rest) / (1 - rest))
 * (0 where rest is 1: nothing is left to move); the rotations, which have
 * no rest of 0, pass unchanged. out may be in. */
void srv_curve_calibrate(const float *rest, const float *in, float *out);
/* gain * v + offset, clamped to the row's [min, max]. out may be in. */
void srv_curve_map_apply(const srv_curve_map *m, const float *in, float *out);

#endif
