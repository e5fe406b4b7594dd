/* blush bench pareto: every knob that trades time for accuracy, measured
 * side by side in one process against the best available reference.
 *
 * The benchmark is split by subject matter: pareto_maps.c (basis
 * resolution and precision, the Gaussian approximation against exact local
 * histogram matching, radius and statistics filter, output size),
 * pareto_skin.c (LUT size, wavelength step, reflectance method against
 * Monte Carlo), pareto_render.c (render size and SSS), pareto_svg.c (the
 * plot) and cli_bench_pareto.c (options, the table, CSV and JSON).
 *
 * Every measurement is one row of one table. Fields that do not apply to a
 * knob are NaN (printed as blanks, written as null). */
#ifndef BLUSH_PARETO_H
#define BLUSH_PARETO_H

#include <stddef.h>
#include <stdint.h>

#include "cli.h"
#include "rig.h"
#include "synth.h"

typedef struct cli_pareto_opts {
    int size;         /* side of the synthetic subject */
    int quick;        /* the < 1 minute smoke-test configuration */
    int runs;         /* timing repetitions (median) */
    int hm_stride;    /* exact histogram matching on every k-th pixel in x and y */
    long photons;     /* Monte Carlo photons per wavelength */
    int lut_points;   /* random points for the LUT interpolation error */
    int render_ref;   /* side of the reference render */
    int no_render, no_skin;
    uint64_t seed;
} cli_pareto_opts;

/* Which value a field of a row holds; used by the printer, the writers and
 * the plot to pick columns and axes. */
#define CLI_PARETO_FIELDS(X)                                                     \
    X(TIME_MS, time_ms, "time_ms", "ms")                                         \
    X(BYTES, bytes, "bytes", "bytes")                                            \
    X(RMSE, rmse, "rmse", "RMSE")                                                \
    X(MAX_ABS, max_abs, "max_abs", "max|err|")                                   \
    X(RMSE_REL, rmse_rel, "rmse_rel", "RMSE/rng")                                \
    X(MAX_REL, max_rel, "max_rel", "max/rng")                                    \
    X(TRUTH_RMSE, truth_rmse, "truth_rmse", "RMSE(truth)")                       \
    X(REF_TRUTH_RMSE, ref_truth_rmse, "ref_truth_rmse", "ref RMSE(truth)")       \
    X(DE_MEAN, de_mean, "de_mean_mc", "dE mean(MC)")                             \
    X(DE_MAX, de_max, "de_max_mc", "dE max(MC)")                                 \
    X(DE_MEAN_MODEL, de_mean_model, "de_mean", "dE mean")                        \
    X(DE_MAX_MODEL, de_max_model, "de_max", "dE max")                            \
    X(DE_P99, de_p99, "de_p99", "dE p99")                                        \
    X(PSNR, psnr_db, "psnr_db", "PSNR dB")

typedef enum {
#define CLI_PARETO__F(id, member, key, label) CLI_PARETO_F_##id,
    CLI_PARETO_FIELDS(CLI_PARETO__F)
#undef CLI_PARETO__F
    CLI_PARETO_NFIELDS
} cli_pareto_field;

extern const char *const cli_pareto_field_keys[CLI_PARETO_NFIELDS];
extern const char *const cli_pareto_field_labels[CLI_PARETO_NFIELDS];

typedef struct cli_pareto_row {
    char knob[24];     /* group: basis, gauss, gauss_region, radius, lut, method, step, render, outsize */
    char setting[48];
    int is_default;    /* the shipped default */
    int is_reference;  /* the reference itself (error 0 by definition) */
    char time_what[48];
    double v[CLI_PARETO_NFIELDS];
    char front[8];     /* panels whose Pareto front holds the row ("t", "b") */
    char note[128];
} cli_pareto_row;

typedef struct cli_pareto_table {
    cli_pareto_row *rows;
    int n, cap;
    /* One line per knob group: what was compared with what. */
    char headers[16][2][800]; /* [i][0] knob, [i][1] text */
    int nheaders;
} cli_pareto_table;

/* A new row with every field NaN; NULL when out of memory. The pointer is
 * valid until the next add. */
cli_pareto_row *cli_pareto_add(cli_pareto_table *t, const char *knob, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));
/* The description printed above a knob's rows. */
void cli_pareto_header(cli_pareto_table *t, const char *knob, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));
void cli_pareto_table_free(cli_pareto_table *t);

/* One panel of the plot: error (y) against cost (x) for one knob group. */
typedef struct cli_pareto_panel {
    const char *knob;
    const char *title;
    cli_pareto_field x, y;
    double hline; /* a tolerance drawn across the panel; 0: none */
} cli_pareto_panel;
extern const cli_pareto_panel cli_pareto_panels[];
extern const int cli_pareto_npanels;

/* Marks front[] of every row by the panels' Pareto fronts. */
void cli_pareto_mark_fronts(cli_pareto_table *t);

/* ---- the measurements; each returns 0 or a negative RIG_E* code ---- */

/* State shared by the map knobs: the synthetic subject (warped captures),
 * its perfectly aligned targets (the truth the model tries to recover),
 * and the full-resolution f32 subject every H is compared with. */
typedef struct cli_pareto_maps {
    cli_synth_maps syn;                   /* warped targets: what the rig is built from */
    rig_map aligned[CLI_SYNTH_NTARGETS];  /* the same targets without misregistration */
    rig_subject *full;                    /* basis at full resolution, f32, default radius */
    rig_subject *deflt;                   /* the shipped default basis size */
    double synth_s, build_s;
} cli_pareto_maps;

int cli_pareto_maps_make(const cli_pareto_opts *o, cli_pareto_maps *m, char *err, size_t errlen);
void cli_pareto_maps_free(cli_pareto_maps *m);

int cli_pareto_basis(const cli_pareto_opts *o, const cli_pareto_maps *m, cli_pareto_table *t, char *err, size_t errlen);
int cli_pareto_outsize(const cli_pareto_opts *o, const cli_pareto_maps *m, cli_pareto_table *t, char *err, size_t errlen);
int cli_pareto_radius(const cli_pareto_opts *o, const cli_pareto_maps *m, cli_pareto_table *t, char *err, size_t errlen);
int cli_pareto_gauss(const cli_pareto_opts *o, const cli_pareto_maps *m, cli_pareto_table *t, char *err, size_t errlen);
int cli_pareto_skin(const cli_pareto_opts *o, cli_pareto_table *t, char *err, size_t errlen);
/* Returns 1 (and adds a header saying why) when no renderer is available. */
int cli_pareto_render(const cli_pareto_opts *o, const cli_pareto_maps *m, cli_pareto_table *t, char *err, size_t errlen);

/* Writes the plot; 0 or RIG_EIO. */
int cli_pareto_write_svg(const cli_pareto_table *t, const char *path, const char *subtitle, char *err,
                         size_t errlen);

/* Helpers shared by the measurement files. */
double cli_pareto_median_ms(double *v, int n);
/* Float rounded through IEEE half (round to nearest even), as a GPU's
 * R16F texture stores it. */
float cli_pareto_half(float v);

#endif
