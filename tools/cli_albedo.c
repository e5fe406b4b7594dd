#include "cli_albedo.h"

int cli_albedo_write(const float *cm, const float *chd, int w, int h, const char *exr_path,
                     const char *png_path, int half, rig_error *err)
{
    (void)cm; (void)chd; (void)w; (void)h; (void)exr_path; (void)png_path; (void)half;
    /* TEMPORARY until the skin lookup table lands (issue 3). */
    return rig_error_set(err, RIG_EUNSUPPORTED, "albedo: the skin lookup table is not built into this version yet");
}
