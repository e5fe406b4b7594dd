/* Albedo output shared by `blush eval` and other commands. */
#ifndef BLUSH_CLI_ALBEDO_H
#define BLUSH_CLI_ALBEDO_H

#include "cli.h"
#include "rig.h"

/* Linear RGB albedo from melanin and hemoglobin maps through the default
 * skin lookup table; writes an EXR (R, G, B) and/or an sRGB PNG preview.
 * Either path may be NULL. prog (may be NULL) is moved through the
 * current step's span: the lookup, the EXR's chunks, the preview. */
int cli_albedo_write(const float *cm, const float *chd, int w, int h, const char *exr_path,
                     const char *png_path, int half, cli_progress *prog, rig_error *err);

/* Relative cost of the parts of a job, for progress spans: seconds per
 * pixel measured on two cores (4096 x 4096, ZIP at zlib's default level). */
#define CLI_COST_EXR_CHANNEL 1.3e-7 /* one FLOAT channel compressed and written */
#define CLI_COST_PNG 9.0e-8         /* an 8-bit RGB preview */
#define CLI_COST_LOOKUP 2.0e-8      /* the albedo table's lookup, per core */
#define CLI_COST_RESAMPLE 2.0e-8    /* a map resampled to the output size */
#define CLI_COST_EVAL 3.0e-8        /* rig_eval_sized */
#define CLI_COST_READ_BYTE 1.0e-8   /* reading a compressed EXR, per file byte */

#endif
