/* sRGB preview of the skin LUT with labelled axes. */
#include "skin_internal.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

/* A 5×7 bitmap font for the few characters the labels use. */
typedef struct glyph { char c; uint8_t rows[7]; } glyph;
static const glyph FONT[] = {
    { '0', { 0x0e, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0e } },
    { '1', { 0x04, 0x0c, 0x04, 0x04, 0x04, 0x04, 0x0e } },
    { '2', { 0x0e, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1f } },
    { '3', { 0x1f, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0e } },
    { '4', { 0x02, 0x06, 0x0a, 0x12, 0x1f, 0x02, 0x02 } },
    { '5', { 0x1f, 0x10, 0x1e, 0x01, 0x01, 0x11, 0x0e } },
    { '6', { 0x06, 0x08, 0x10, 0x1e, 0x11, 0x11, 0x0e } },
    { '7', { 0x1f, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08 } },
    { '8', { 0x0e, 0x11, 0x11, 0x0e, 0x11, 0x11, 0x0e } },
    { '9', { 0x0e, 0x11, 0x11, 0x0f, 0x01, 0x02, 0x0c } },
    { '.', { 0x00, 0x00, 0x00, 0x00, 0x00, 0x0c, 0x0c } },
    { 'C', { 0x0e, 0x11, 0x10, 0x10, 0x10, 0x11, 0x0e } },
    { 'm', { 0x00, 0x00, 0x1a, 0x15, 0x15, 0x11, 0x11 } },
    { 'h', { 0x10, 0x10, 0x16, 0x19, 0x11, 0x11, 0x11 } },
    { 'd', { 0x01, 0x01, 0x0d, 0x13, 0x11, 0x11, 0x0f } },
    { '>', { 0x10, 0x08, 0x04, 0x02, 0x04, 0x08, 0x10 } },
    { 'v', { 0x00, 0x00, 0x11, 0x11, 0x11, 0x0a, 0x04 } },
    { '-', { 0x00, 0x00, 0x00, 0x1f, 0x00, 0x00, 0x00 } },
};

typedef struct canvas { int w, h; uint8_t *px; } canvas;

static void put(canvas *c, int x, int y, uint8_t v)
{
    if (x < 0 || y < 0 || x >= c->w || y >= c->h) return;
    uint8_t *p = c->px + ((size_t)y * c->w + x) * 3;
    p[0] = p[1] = p[2] = v;
}

/* Text at (x, y) top-left, scale s, dark grey on the white margin. */
static void text(canvas *c, int x, int y, int s, const char *str)
{
    for (; *str; str++, x += 6 * s) {
        const glyph *g = NULL;
        for (size_t i = 0; i < sizeof FONT / sizeof *FONT; i++)
            if (FONT[i].c == *str) g = &FONT[i];
        if (!g) continue;
        for (int r = 0; r < 7; r++)
            for (int b = 0; b < 5; b++)
                if (g->rows[r] & (0x10 >> b))
                    for (int dy = 0; dy < s; dy++)
                        for (int dx = 0; dx < s; dx++) put(c, x + b * s + dx, y + r * s + dy, 40);
    }
}

static int text_width(const char *s, int scale) { return (int)strlen(s) * 6 * scale; }

int skin_lut_write_png(const skin_lut *lut, const char *path, rig_error *err)
{
    if (!lut || !lut->rgb) return rig_error_set(err, RIG_EINVAL, "%s: no LUT", path);
    int n = lut->size, zoom = n >= 512 ? 1 : 512 / n, side = n * zoom;
    const int left = 80, top = 40, right = 30, bottom = 70, s = 2;
    canvas c = { left + side + right, top + side + bottom, NULL };
    c.px = malloc((size_t)c.w * c.h * 3);
    if (!c.px) return rig_error_set(err, RIG_ENOMEM, "%s: out of memory", path);
    memset(c.px, 255, (size_t)c.w * c.h * 3);
    for (int y = 0; y < side; y++)
        for (int x = 0; x < side; x++) {
            const float *t = lut->rgb + ((size_t)(y / zoom) * n + (size_t)(x / zoom)) * 3;
            uint8_t *p = c.px + ((size_t)(top + y) * c.w + left + x) * 3;
            for (int k = 0; k < 3; k++) p[k] = rig_linear_to_srgb8(t[k]);
        }
    /* Ticks at round parameter values; the axes are cube-root. */
    static const char *cm_lab[] = { "0", "0.01", "0.05", "0.1", "0.2", "0.5" };
    static const double cm_val[] = { 0, 0.01, 0.05, 0.1, 0.2, 0.5 };
    static const char *ch_lab[] = { "0", "0.01", "0.05", "0.1", "0.2", "0.32" };
    static const double ch_val[] = { 0, 0.01, 0.05, 0.1, 0.2, 0.32 };
    for (int i = 0; i < 6; i++) {
        int x = left + (int)lround(cbrt(cm_val[i] / SKIN_CM_MAX) * (side - 1));
        for (int k = 0; k < 8; k++) put(&c, x, top + side + k, 40);
        int tx = x - text_width(cm_lab[i], s) / 2;
        if (tx + text_width(cm_lab[i], s) > c.w) tx = c.w - text_width(cm_lab[i], s);
        text(&c, tx, top + side + 12, s, cm_lab[i]);
        int y = top + (int)lround(cbrt(ch_val[i] / SKIN_CHD_MAX) * (side - 1));
        for (int k = 0; k < 8; k++) put(&c, left - 1 - k, y, 40);
        text(&c, left - 12 - text_width(ch_lab[i], s), y - 7, s, ch_lab[i]);
    }
    text(&c, left + side / 2 - text_width("Cm ->", s) / 2, top + side + 40, s, "Cm ->");
    text(&c, 8, 12, s, "Chd v");
    int rc = rig_png_write(path, c.w, c.h, 3, c.px, err);
    free(c.px);
    return rc;
}
