/* 8-bit PNG output through libpng's simplified API. */
#include "rig_internal.h"

#include <math.h>
#include <png.h>
#include <stdlib.h>
#include <string.h>

static int png_setup(png_image *img, int width, int height, int channels, rig_error *err)
{
    if (channels != 1 && channels != 3 && channels != 4)
        return rig_error_set(err, RIG_EINVAL, "PNG: %d channels; expected 1, 3 or 4", channels);
    if (rig_size_check(width, height, channels, 1, NULL) < 0)
        return rig_error_set(err, RIG_EINVAL, "PNG: bad size %dx%d", width, height);
    memset(img, 0, sizeof *img);
    img->version = PNG_IMAGE_VERSION;
    img->width = (png_uint_32)width;
    img->height = (png_uint_32)height;
    img->format = channels == 1 ? PNG_FORMAT_GRAY : channels == 3 ? PNG_FORMAT_RGB : PNG_FORMAT_RGBA;
    return 0;
}

int rig_png_write(const char *path, int width, int height, int channels, const uint8_t *pixels,
                  rig_error *err)
{
    uint8_t *buf = NULL;
    size_t len = 0;
    int rc = rig_png_encode(width, height, channels, pixels, -1, &buf, &len, err);
    if (rc < 0) return rc;
    rc = rig_write_file_atomic(path, buf, len, err);
    free(buf);
    return rc;
}

int rig_png_encode(int width, int height, int channels, const uint8_t *pixels, int level,
                   uint8_t **out, size_t *outlen, rig_error *err)
{
    *out = NULL;
    *outlen = 0;
    png_image img;
    int rc = png_setup(&img, width, height, channels, err);
    if (rc < 0) return rc;
    /* The simplified API has two speeds: zlib's default, or its "fast"
     * setting, which is what live streams want (levels 0-3). */
    if (level >= 0 && level <= 3) img.flags |= PNG_IMAGE_FLAG_FAST;
    png_alloc_size_t size = 0;
    if (!png_image_write_to_memory(&img, NULL, &size, 0, pixels, 0, NULL))
        return rig_error_set(err, RIG_EINTERNAL, "PNG: %s", img.message);
    uint8_t *buf = malloc(size ? size : 1);
    if (!buf) return rig_error_set(err, RIG_ENOMEM, "PNG: out of memory");
    if (!png_image_write_to_memory(&img, buf, &size, 0, pixels, 0, NULL)) {
        free(buf);
        return rig_error_set(err, RIG_EINTERNAL, "PNG: %s", img.message);
    }
    *out = buf;
    *outlen = size;
    return 0;
}

uint8_t rig_linear_to_srgb8(float v)
{
    if (!(v > 0.0f)) return 0;
    if (v >= 1.0f) return 255;
    float s = v <= 0.0031308f ? 12.92f * v : 1.055f * powf(v, 1.0f / 2.4f) - 0.055f;
    return (uint8_t)(s * 255.0f + 0.5f);
}

float rig_srgb8_to_linear(uint8_t v)
{
    float s = (float)v / 255.0f;
    return s <= 0.04045f ? s / 12.92f : powf((s + 0.055f) / 1.055f, 2.4f);
}

int rig_png_write_map(const char *path, const float *map, int w, int h, float lo, float hi,
                          rig_error *err)
{
    size_t n = (size_t)w * (size_t)h;
    uint8_t *px = malloc(n ? n : 1);
    if (!px) return rig_error_set(err, RIG_ENOMEM, "%s: out of memory", path);
    float scale = hi > lo ? 255.0f / (hi - lo) : 0.0f;
    for (size_t i = 0; i < n; i++) {
        float v = (map[i] - lo) * scale;
        px[i] = (uint8_t)(v < 0 ? 0 : v > 255 ? 255 : v + 0.5f);
    }
    int rc = rig_png_write(path, w, h, 1, px, err);
    free(px);
    return rc;
}
