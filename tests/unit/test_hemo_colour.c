/* The one hemoglobin colour mapping (rig/src/hemo_colour.c) and its
 * browser twin (client/web/colour.js): properties of the ramp, the PNG
 * preview with its colour bar, the data folder lookup, and the C and JS
 * sides value for value (tests/web/colour.test.mjs, run with node). */
#include <math.h>
#include <png.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "rig.h"
#include "test.h"
#include "wire.h"

static void test_levels_and_ramp(void)
{
    ASSERT_EQ_INT(rig_hemoglobin_level(0.0, 0, 0.32), 0);
    ASSERT_EQ_INT(rig_hemoglobin_level(-1.0, 0, 0.32), 0);
    ASSERT_EQ_INT(rig_hemoglobin_level(NAN, 0, 0.32), 0);
    ASSERT_EQ_INT(rig_hemoglobin_level(0.32, 0, 0.32), 255);
    ASSERT_EQ_INT(rig_hemoglobin_level(5.0, 0, 0.32), 255);
    ASSERT_EQ_INT(rig_hemoglobin_level(INFINITY, 0, 0.32), 255);
    ASSERT_EQ_INT(rig_hemoglobin_level(0.16, 0, 0.32), 128); /* 127.5 rounds up */
    ASSERT_EQ_INT(rig_hemoglobin_level(0.2, 0.1, 0.3), 128);
    ASSERT_EQ_INT(rig_hemoglobin_level(0.2, 0.3, 0.1), 0); /* a bad range never traps */
    uint8_t c[3];
    rig_hemoglobin_ramp(0, c);
    ASSERT(c[0] == 0 && c[1] == 0 && c[2] == 4);
    rig_hemoglobin_ramp(255, c);
    ASSERT(c[0] == 252 && c[1] == 253 && c[2] == 191);
    rig_hemoglobin_ramp(51, c); /* exactly the second stop */
    ASSERT(c[0] == 59 && c[1] == 15 && c[2] == 112);
    /* Lightness rises over the whole ramp: more blood is never darker. */
    double prev = -1;
    for (int i = 0; i < 256; i++) {
        rig_hemoglobin_ramp(i, c);
        double y = 0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2];
        if (y < prev - 1e-9) test_fail_at(__FILE__, __LINE__, "level %d is darker (%.2f) than %d (%.2f)", i, y, i - 1, prev);
        prev = y;
    }
    double lo, hi;
    ASSERT_EQ_INT(rig_hemoglobin_range_parse("0.05:0.2", &lo, &hi), 0);
    ASSERT_NEAR(lo, 0.05, 0);
    ASSERT_NEAR(hi, 0.2, 0);
    const char *bad[] = { "0.2:0.1", "1", ":1", "0:", "0:nan", "a:b", "0:1x", "0:inf", "" };
    for (size_t i = 0; i < sizeof bad / sizeof *bad; i++)
        if (rig_hemoglobin_range_parse(bad[i], &lo, &hi) == 0) test_fail_at(__FILE__, __LINE__, "accepted \"%s\"", bad[i]);
}

static void test_preview_png_has_bar(void)
{
    enum { W = 64, H = 48 };
    float map[W * H];
    for (int y = 0; y < H; y++)
        for (int x = 0; x < W; x++) map[y * W + x] = 0.32f * (float)x / (W - 1);
    char path[1200];
    snprintf(path, sizeof path, "%s/h.png", test_tmpdir());
    rig_error err;
    ASSERT_OK(rig_hemoglobin_preview_png(path, map, W, H, 0, 0.32, &err));
    png_image im;
    memset(&im, 0, sizeof im);
    im.version = PNG_IMAGE_VERSION;
    ASSERT(png_image_begin_read_from_file(&im, path));
    int bw = rig_hemoglobin_preview_bar_width(W, H);
    ASSERT_EQ_INT(im.width, W + bw);
    ASSERT_EQ_INT(im.height, H);
    im.format = PNG_FORMAT_RGB;
    uint8_t *px = malloc((size_t)im.width * im.height * 3);
    ASSERT(png_image_finish_read(&im, NULL, px, 0, NULL));
    uint8_t c[3];
    /* The map: left edge level 0, right edge level 255. */
    rig_hemoglobin_colour(0.0, 0, 0.32, c);
    ASSERT(memcmp(px + (size_t)(10 * im.width + 0) * 3, c, 3) == 0);
    rig_hemoglobin_ramp(255, c);
    ASSERT(memcmp(px + (size_t)(10 * im.width + W - 1) * 3, c, 3) == 0);
    /* The bar: the top row is the top of the ramp, the bottom row its foot. */
    int xb = W + 2 + 4; /* inside the bar (gap 2 at this height, bar 8 wide) */
    ASSERT(memcmp(px + (size_t)(0 * im.width + xb) * 3, c, 3) == 0);
    rig_hemoglobin_ramp(0, c);
    ASSERT(memcmp(px + (size_t)((H - 1) * im.width + xb) * 3, c, 3) == 0);
    /* A label is drawn (light pixels right of the bar). */
    int light = 0;
    for (int y = 0; y < 8; y++)
        for (int x = W + 2 + 8; x < (int)im.width; x++) light += px[(size_t)(y * im.width + x) * 3] == 230;
    ASSERT_GT(light, 5);
    free(px);
    ASSERT_EQ_INT(rig_hemoglobin_preview_png(path, map, W, H, 0.3, 0.1, &err), RIG_EINVAL);
    ASSERT_STR_CONTAINS(err.msg, "h.png");
}

static void test_data_dir(void)
{
    unsetenv("BLUSH_DATA_DIR");
    /* A build-tree program has no ../share/blush: the source tree's data. */
    char want[1200];
    test_source_path("data", want, sizeof want);
    ASSERT_STR_CONTAINS(rig_data_dir(), "/data");
    char spectra[1300];
    snprintf(spectra, sizeof spectra, "%s/spectra/hemoglobin_prahl.csv", rig_data_dir());
    ASSERT_EQ_INT(access(spectra, R_OK), 0);
    setenv("BLUSH_DATA_DIR", "/opt/blush/share", 1);
    ASSERT_STR_EQ(rig_data_dir(), "/opt/blush/share");
    unsetenv("BLUSH_DATA_DIR");
}

/* Writes the C side's levels for every half-float pattern (as the viewer
 * gets them) and for float values over several ranges, plus the 256
 * colours; colour.test.mjs recomputes them in JavaScript. */
static void test_js_twin_agrees(void)
{
    char table[1200];
    snprintf(table, sizeof table, "%s/colour_table.txt", test_tmpdir());
    FILE *f = fopen(table, "w");
    ASSERT(f);
    for (int i = 0; i < 256; i++) {
        uint8_t c[3];
        rig_hemoglobin_ramp(i, c);
        fprintf(f, "lut %d %d %d %d\n", i, c[0], c[1], c[2]);
    }
    for (int h = 0; h < 65536; h++) {
        float v = wire_f16_to_f32((uint16_t)h);
        fprintf(f, "half %d %d\n", h, rig_hemoglobin_level(v, RIG_HEMO_COLOUR_LO, RIG_HEMO_COLOUR_HI));
    }
    const double ranges[][2] = { { RIG_HEMO_COLOUR_LO, RIG_HEMO_COLOUR_HI }, { 0, 0.25 }, { 0.05, 0.2 }, { -0.1, 1.5 } };
    unsigned s = 12345;
    for (size_t r = 0; r < sizeof ranges / sizeof *ranges; r++)
        for (int i = 0; i < 5000; i++) {
            s = s * 1103515245u + 12345u;
            double v = (double)(float)((double)(s >> 8) / (double)(1u << 24) * 0.4 - 0.02);
            if (i < 256) v = ranges[r][0] + (ranges[r][1] - ranges[r][0]) * (i + 0.5) / 255.0; /* half-way points */
            fprintf(f, "val %.17g %.17g %.17g %d\n", v, ranges[r][0], ranges[r][1],
                    rig_hemoglobin_level(v, ranges[r][0], ranges[r][1]));
        }
    ASSERT_EQ_INT(fclose(f), 0);
    char src[1200], cmd[4000], out[8192];
    test_source_path("tests/web/colour.test.mjs", src, sizeof src);
    snprintf(cmd, sizeof cmd, "BLUSH_COLOUR_TABLE='%s' node --test '%s' 2>&1; echo \"rc $?\"", table, src);
    ASSERT_EQ_INT(test_run_cmd(cmd, out, sizeof out), 0);
    if (!strstr(out, "rc 0")) test_fail_at(__FILE__, __LINE__, "colour.test.mjs (node) failed:\n%s", out);
}

static const test_case cases[] = {
    TEST(test_levels_and_ramp),
    TEST(test_preview_png_has_bar),
    TEST(test_data_dir),
    TEST(test_js_twin_agrees),
    { 0 },
};

int main(int argc, char **argv) { return test_main(cases, argc, argv); }
