/* blush look (tools/blush/cli_look.c): renders synthetic subjects of each skin
 * type and measures the PNG files it wrote (issue 12), for the CLI and
 * for tests. Every figure comes from the PNGs read back from disk.
 *
 *   cli_look_params p = { .dir = "out", .types = { 2 }, .ntypes = 1 };
 *   cli_look_result r;
 *   if (cli_look_run(&p, &r, err, sizeof err) < 0) die(err);
 *   printf("anger da* %.2f\n", r.type[0].da_anger);
 *
 * It owns one renderer (and its GL context) for the call: run it on a
 * thread that holds no other renderer's context. Not reentrant: the
 * boundary samples live in static buffers (one call at a time). */
#ifndef BLUSH_LOOK_H
#define BLUSH_LOOK_H

#include <stddef.h>
#include <stdint.h>

typedef struct cli_look_params {
    const char *dir;  /* PNGs go here (created if missing) */
    int types[6];     /* Fitzpatrick types to measure */
    int ntypes;
    int size;         /* frame side; 0: 512 */
    int maps;         /* synthetic map side; 0: 256 */
    uint64_t seed;
} cli_look_params;

typedef struct cli_look_type {
    int type;
    double lab[3];    /* mean CIELAB of the lit neutral skin */
    double alab[3];   /* of its albedo (--show albedo), same pixels */
    double ita;       /* of lab */
    double de_med, de_p90;       /* dE2000 lit vs albedo per pixel */
    double da_anger, da_fear;    /* mean a* minus the neutral's */
    double seam, seam_p95;       /* dE2000 across the face/head boundary, max and p95 */
    double seam_within, seam_within_p95; /* the same distance on one side */
    int seam_points;
} cli_look_type;

typedef struct cli_look_result {
    int ntypes;
    cli_look_type type[6];
    /* Only when type 2 is measured (NaN otherwise). */
    double heads_a[5], heads_spread;
    double chart_de_mean, chart_de_max;
} cli_look_result;

int cli_look_run(const cli_look_params *p, cli_look_result *res, char *err, size_t errlen);

#endif
