/* Synthetic subjects: plausible SIAscope-like chromophore maps laid out in the
 * UV space of the face mesh (docs/SYNTH.md explains how they are made).
 *
 *   cli_synth_params p = { .size = 512, .seed = 7, .warp_px = -1 };
 *   cli_synth_maps m;
 *   char err[512];
 *   if (cli_synth_generate(&p, &m, err, sizeof err) < 0) die(err);
 *   ... m.hemoglobin, m.melanin, m.targets[i] (cli_synth_target_names[i]) ...
 *   cli_synth_maps_free(&m);
 *
 * Everything is a pure function of (size, seed, warp_px, mesh): the same
 * arguments give the same bytes, on any number of threads. */
#ifndef BLUSH_SYNTH_H
#define BLUSH_SYNTH_H

#include <stddef.h>
#include <stdint.h>

#include "rig.h"
#include "face.h"

/* The eight standard basis states of MODEL.md, in file order. */
#define CLI_SYNTH_NTARGETS 8
extern const char *const cli_synth_target_names[CLI_SYNTH_NTARGETS];

/* Sides: below 32 texels the regions (lips are ~6 % of the tile high) no
 * longer resolve; 8192² already takes ~0.5 GiB per set of maps. */
#define CLI_SYNTH_MIN_SIZE 32
#define CLI_SYNTH_MAX_SIZE 8192
#define CLI_SYNTH_DEFAULT_SIZE 1024

/* Soft anatomical region weights (0..1) the maps are built from; exported
 * so tests and other tools can look at a region. */
#define CLI_SYNTH_REGIONS(X) \
    X(CHEEK, "cheek")             \
    X(NOSE, "nose")               \
    X(LIPS, "lips")               \
    X(EARS, "ears")               \
    X(FOREHEAD, "forehead")       \
    X(PERIORBITAL, "periorbital") \
    X(CHIN, "chin")               \
    X(GLABELLA, "glabella")       \
    X(NASOLABIAL, "nasolabial")   \
    X(NECK, "neck")

typedef enum {
#define CLI_SYNTH__R(id, name) CLI_SYNTH_R_##id,
    CLI_SYNTH_REGIONS(CLI_SYNTH__R)
#undef CLI_SYNTH__R
    CLI_SYNTH_NREGIONS
} cli_synth_region;
extern const char *const cli_synth_region_names[CLI_SYNTH_NREGIONS];

typedef struct cli_synth_params {
    int size;          /* side of the square maps; 0: CLI_SYNTH_DEFAULT_SIZE */
    uint64_t seed;
    float warp_px;     /* misregistration amplitude of the targets in pixels;
                          < 0: default max(1, size/256); 0: perfectly aligned */
    const char *mesh;  /* glTF path; NULL: face_mesh_default_path() */
    int skin_type;     /* Fitzpatrick type 1..6 (cli_synth_skin_types); 0: 2 */
    /* Optional progress callback, fraction in [0,1]. */
    void (*progress)(void *ctx, double fraction);
    void *progress_ctx;
} cli_synth_params;

typedef struct cli_synth_maps {
    int size;
    rig_map hemoglobin;                     /* neutral Chd */
    rig_map melanin;                        /* Cm */
    rig_map targets[CLI_SYNTH_NTARGETS];    /* Chd of each basis state */
    rig_map region[CLI_SYNTH_NREGIONS];     /* soft weights, unwarped */
    uint8_t *face_mask;                     /* size², 1 where a face UV chart covers */
} cli_synth_maps;

/* Fitzpatrick skin types: the chromophore ranges a subject of each type is
 * drawn from (one table in synth.c, docs/SYNTH.md), chosen so that each
 * type's albedo falls in its ITA° class under the skin model. */
#define CLI_SYNTH_SKIN_TYPES 6
#define CLI_SYNTH_DEFAULT_SKIN_TYPE 2
typedef struct cli_synth_skin_type {
    float cm_lo, cm_hi;   /* base melanin (Cm) of the subject, uniform in [lo, hi] */
    float chd_lo, chd_hi; /* base blood (Chd) */
    float ita_lo, ita_hi; /* the ITA° class the albedo should fall in */
    const char *ita_class;
} cli_synth_skin_type;
extern const cli_synth_skin_type cli_synth_skin_types[CLI_SYNTH_SKIN_TYPES]; /* [type - 1] */

/* Generates every map. Returns 0 or a negative RIG_E* code with a message
 * in err; *out is zeroed first and left zeroed on failure. */
int cli_synth_generate(const cli_synth_params *p, cli_synth_maps *out, char *err, size_t errlen);
void cli_synth_maps_free(cli_synth_maps *m);

/* The whole `blush synth` output under dir (created if missing; its parent
 * must exist): neutral.exr, targets/<name>.exr, subject.exr and PNG
 * previews. size 0 means the default. */
int cli_synth_subject(const char *dir, int size, uint64_t seed, char *err, size_t errlen);
/* The same with all parameters, and an optional pool for the subject build. */
int cli_synth_write(const char *dir, const cli_synth_params *p, rig_pool *pool, char *err, size_t errlen);

#endif
