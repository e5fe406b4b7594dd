/* Albedo output shared by `blush eval` and other commands. */
#ifndef BLUSH_CLI_ALBEDO_H
#define BLUSH_CLI_ALBEDO_H

#include "rig.h"

/* Linear RGB albedo from melanin and hemoglobin maps through the default
 * skin lookup table; writes an EXR (R, G, B) and/or an sRGB PNG preview.
 * Either path may be NULL. */
int cli_albedo_write(const float *cm, const float *chd, int w, int h, const char *exr_path,
                     const char *png_path, int half, rig_error *err);

#endif
