/* Numerical stress of the rig: degenerate maps, extreme values and many
 * random states, each evaluation checked against the double-precision
 * definition. Shared by the ctest suite and `blush bench stress`. */
#ifndef BLUSH_STRESS_H
#define BLUSH_STRESS_H

#include <stdint.h>
#include <stdio.h>

typedef struct cli_stress_report {
    int cases;            /* maps tried */
    int refused;          /* invalid maps refused, as they must be */
    int evaluations;      /* states evaluated */
    long long pixels;     /* outputs checked */
    int nonfinite;        /* outputs that were NaN or infinite */
    int negative;         /* outputs below zero */
    int neutral_inexact;  /* zero-weight states that did not return Hn bit for bit */
    int basis_out_of_range; /* stored Δs outside [-1, s_max - 1] or Δb non-finite */
    double max_rel_err;   /* max |H32 - H64| / max(scale, 2 FLT_MIN), scale = g (|Hn| + Σw|Δb| + |H0|(1 + Σw|Δs|)) */
    double bound;         /* the stated bound on max_rel_err */
    int gpu_evaluations;  /* states also evaluated by the renderer's UV mode */
    double gpu_max_abs_err; /* max |GPU - CPU| over those (contract: 1e-4) */
    int failures;         /* anything above: counts of violations */
    char first_failure[512];
    char worst_case[128];
} cli_stress_report;

/* Runs every case with `random_states` random states each; `big` adds the
 * 16384×1 and 1×16384 maps; gpu_every > 0 also compares every gpu_every-th
 * evaluation with the renderer's GPU path (when a renderer is built and an
 * EGL display exists). log (may be NULL) gets one line per case. */
int cli_stress_run(int random_states, uint64_t seed, int big, int gpu_every, cli_stress_report *rep, FILE *log);

#endif
