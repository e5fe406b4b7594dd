/* llcurves.h — what happens to a Live Link packet's curves before they
 * reach a rig (llcurves.c, docs/SERVER.md "Live Link Face"): pure
 * functions, no I/O but the map file read at start-up and on SIGHUP.
 *
 *     packet values --clamp to the curve's range, NaN/inf held--> sane
 *        --neutral calibration: max(0, (v - rest) / (1 - rest))--> calibrated
 *        --curve map: gain * v + offset, clamped to [min, max]--> mapped
 *        --curve filter: none, ema:T or oneeuro:MINCUT,BETA--> smoothed
 *        --> the rig (SET_CURVES, then the emotion table and its own
 *            ema smoothing of the derived weights, the same filter) */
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

/* Smoothing (--curve-filter). Both filters are first-order low-passes
 * whose step is set by the time since the last sample, so they behave the
 * same at 30 or 60 Hz:
 *   ema:T          alpha = 1 - exp(-dt / T), T in milliseconds;
 *   oneeuro:MINCUT,BETA   the One Euro filter (Casiez, Roussel & Vogel,
 *                  CHI 2012): the cut-off rises with the signal's speed,
 *                  MINCUT + BETA * |dx/dt| Hz, so a still face is smoothed
 *                  hard and a fast one lags little; the speed itself is
 *                  low-passed at 1 Hz. */
enum { SRV_FILTER_NONE, SRV_FILTER_EMA, SRV_FILTER_ONEEURO };
typedef struct srv_filter {
    int kind;
    double tau_s;          /* ema */
    double mincut, beta;   /* oneeuro, Hz and s */
    double dcut;           /* oneeuro: the speed's cut-off, 1 Hz */
} srv_filter;
typedef struct srv_filter_state {
    int primed;
    float x[WIRE_NCURVES], dx[WIRE_NCURVES];
} srv_filter_state;
/* "none", "ema:T" (T 1..10000 ms) or "oneeuro:MINCUT,BETA" (MINCUT
 * 0.01..100 Hz, BETA 0..100): 0, or -1 naming what is wrong. */
int srv_filter_parse(const char *s, srv_filter *f, char *err, size_t errlen);
/* "none", "ema:50", "oneeuro:1,0.007" (for logs). */
void srv_filter_name(const srv_filter *f, char *out, size_t len);
/* The ema step for a time constant: what rigs.c smooths the derived
 * emotion weights with (ema:50 by default, --emotion-tau-ms). */
float srv_filter_ema_alpha(double dt_s, double tau_s);
/* Filters n values in place; dt_s the time since the previous call (the
 * first call, or dt_s <= 0 or over a second -- a new take -- passes x
 * through and starts again from it). */
void srv_filter_step(const srv_filter *f, srv_filter_state *s, float *x, int n, double dt_s);

#endif
