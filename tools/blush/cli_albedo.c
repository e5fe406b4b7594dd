#include "cli_albedo.h"
#include "skin.h"

#include <stdlib.h>

int cli_albedo_write(const float *cm, const float *chd, int w, int h, const char *exr_path,
                     const char *png_path, int half, rig_error *err)
{
    size_t n = (size_t)w * (size_t)h;
    skin_lut *lut = NULL;
    int rc = skin_lut_default(&lut, err);
    if (rc < 0) return rc;
    float *rgb = malloc(sizeof(float) * 3 * n);
    float *planes = malloc(sizeof(float) * 3 * n);
    uint8_t *px = malloc(3 * n);
    if (!rgb || !planes || !px) {
        rc = rig_error_set(err, RIG_ENOMEM, "albedo: out of memory for %dx%d", w, h);
        goto done;
    }
    if ((rc = skin_albedo_eval(lut, cm, chd, n, rgb)) < 0) {
        rc = rig_error_set(err, rc, "albedo: lookup failed");
        goto done;
    }
    if (exr_path) {
        /* EXR channels are planar. */
        for (size_t i = 0; i < n; i++) {
            planes[i] = rgb[3 * i];
            planes[n + i] = rgb[3 * i + 1];
            planes[2 * n + i] = rgb[3 * i + 2];
        }
        rig_exr_channel ch[3] = { { "R", planes }, { "G", planes + n }, { "B", planes + 2 * n } };
        if ((rc = rig_exr_write(exr_path, w, h, ch, 3, half, err)) < 0) goto done;
    }
    if (png_path) {
        for (size_t i = 0; i < 3 * n; i++) px[i] = rig_linear_to_srgb8(rgb[i]);
        if ((rc = rig_png_write(png_path, w, h, 3, px, err)) < 0) goto done;
    }
done:
    free(rgb);
    free(planes);
    free(px);
    skin_lut_free(lut);
    return rc;
}
