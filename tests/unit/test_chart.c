/* `blush unmix --chart`: a flat synthetic ColorChecker 24 (OpenCV ccm's own
 * reference colours) beside a patch of model skin, both under one colour
 * cast. The detector must find the chart, its 3x3 correction must bring the
 * patches back to the reference, and the skin must then unmix to the
 * (Cm, Chd) it was made from, which it does not with the cast left in. */
#include "cv_chart.h"
#include "rig.h"
#include "skin.h"
#include "test.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* The scene's light: per-channel cast and exposure. */
static const double CAST[3] = { 1.2, 1.0, 0.8 }, EXPOSURE = 0.7;
static const float SKIN_CM = 0.01f, SKIN_CHD = 0.03f;
enum { W = 560, H = 300, PATCH = 50, GAP = 10, BOARD_X = 15, BOARD_Y = 25 };
enum { SKIN_X0 = 420, SKIN_X1 = 540, SKIN_Y0 = 40, SKIN_Y1 = 260 };

/* Linear image: grey background, black board with 4x6 patches in the
 * chart's order, and a rectangle of skin albedo; with_chart 0 leaves the
 * board out. */
static float *scene(const skin_lut *lut, int with_chart)
{
    double ref[CV_CHART_PATCHES][3];
    char e[512];
    if (cv_chart_reference(ref, e, sizeof e) < 0) test_fail_at(__FILE__, __LINE__, "%s", e);
    float skin[3];
    skin_lut_sample(lut, SKIN_CM, SKIN_CHD, skin);
    float *rgb = malloc(sizeof(float) * 3 * W * H);
    ASSERT_TRUE(rgb != NULL);
    for (int y = 0; y < H; y++)
        for (int x = 0; x < W; x++) {
            double c[3] = { 0.2, 0.2, 0.2 };
            int bx = x - BOARD_X, by = y - BOARD_Y;
            if (with_chart && bx >= 0 && by >= 0 && bx < 6 * (PATCH + GAP) + GAP && by < 4 * (PATCH + GAP) + GAP) {
                c[0] = c[1] = c[2] = 0.01; /* the board */
                int px = (bx - GAP) / (PATCH + GAP), py = (by - GAP) / (PATCH + GAP);
                if (bx >= GAP && by >= GAP && (bx - GAP) % (PATCH + GAP) < PATCH && (by - GAP) % (PATCH + GAP) < PATCH)
                    for (int k = 0; k < 3; k++) c[k] = ref[py * 6 + px][k];
            }
            if (x >= SKIN_X0 && x < SKIN_X1 && y >= SKIN_Y0 && y < SKIN_Y1)
                for (int k = 0; k < 3; k++) c[k] = skin[k];
            for (int k = 0; k < 3; k++) rgb[3 * ((size_t)y * W + x) + k] = (float)(c[k] * CAST[k] * EXPOSURE);
        }
    return rgb;
}

static void write_png(const char *path, const float *rgb)
{
    uint8_t *px = malloc(3 * W * H);
    ASSERT_TRUE(px != NULL);
    for (size_t i = 0; i < 3u * W * H; i++) px[i] = rig_linear_to_srgb8(rgb[i]);
    rig_error err;
    ASSERT_OK(rig_png_write(path, W, H, 3, px, &err));
    free(px);
}

static skin_lut *the_lut(void)
{
    rig_error err;
    skin_lut *lut = NULL;
    if (skin_lut_build(SKIN_LUT_DEFAULT_SIZE, &lut, &err) < 0) test_fail_at(__FILE__, __LINE__, "%s", err.msg);
    return lut;
}

/* The wrapper alone: chart found, correction close to the inverse cast,
 * corrected patches within the bound of the reference. */
static void test_chart_fit(void)
{
    skin_lut *lut = the_lut();
    float *rgb = scene(lut, 1);
    cv_chart c;
    char e[512];
    int rc = cv_chart_fit(rgb, W, H, &c, e, sizeof e);
    if (rc < 0) test_fail_at(__FILE__, __LINE__, "%s", e);
    double s = 0, s0 = 0, mx = 0;
    for (int i = 0; i < CV_CHART_PATCHES; i++) {
        if (!c.used[i]) continue;
        float a[3], b[3], m[3];
        for (int k = 0; k < 3; k++) {
            a[k] = (float)c.corrected[i][k];
            b[k] = (float)c.reference[i][k];
            m[k] = (float)c.measured[i][k];
        }
        double d = skin_delta_e_rgb(a, b);
        s += d;
        s0 += skin_delta_e_rgb(m, b);
        /* Cyan (patch 18) lies outside sRGB (R < 0): an sRGB image cannot
         * hold it, so it bounds the mean, not the max. */
        if (d > mx && b[0] >= 0 && b[1] >= 0 && b[2] >= 0) mx = d;
    }
    fprintf(stderr, "  %d patches used; corrected ΔE2000 mean %.3f, max %.3f over in-gamut patches; uncorrected mean %.3f\n", c.nused,
            s / c.nused, mx, s0 / c.nused);
    fprintf(stderr, "  ccm %.4f %.4f %.4f / %.4f %.4f %.4f / %.4f %.4f %.4f\n", c.ccm[0], c.ccm[1], c.ccm[2], c.ccm[3],
            c.ccm[4], c.ccm[5], c.ccm[6], c.ccm[7], c.ccm[8]);
    ASSERT_GE(c.nused, 20);
    ASSERT_TRUE(s / c.nused <= 0.6); /* measured 0.44 */
    ASSERT_TRUE(mx <= 1.5);          /* measured 1.00 (neutral 6.5) */
    ASSERT_TRUE(s0 / c.nused >= 5.0); /* the cast is there to remove */
    /* The correction undoes the light: diagonal 1/(cast·exposure), off-diagonal small. */
    for (int k = 0; k < 3; k++) {
        ASSERT_NEAR(c.ccm[4 * k], 1.0 / (CAST[k] * EXPOSURE), 0.03 / (CAST[k] * EXPOSURE));
        for (int j = 0; j < 3; j++)
            if (j != k) ASSERT_TRUE(fabs(c.ccm[3 * k + j]) <= 0.03);
    }
    free(rgb);
    /* No chart in view: a clear error, not a guess. */
    rgb = scene(lut, 0);
    rc = cv_chart_fit(rgb, W, H, &c, e, sizeof e);
    ASSERT_EQ_INT(rc, CV_CHART_NOT_FOUND);
    ASSERT_STR_CONTAINS(e, "no ColorChecker 24 found");
    free(rgb);
    skin_lut_free(lut);
}

static double json_field(const char *s, const char *key)
{
    char k[64];
    snprintf(k, sizeof k, "\"%s\":", key);
    const char *p = strstr(s, k);
    if (!p) test_fail_at(__FILE__, __LINE__, "no %s in %s", key, s);
    return strtod(p + strlen(k), NULL);
}

/* Skin-rectangle medians of the unmix maps: |Cm - truth|, |Chd - truth|, residual. */
static void skin_stats(const char *maps, double *dcm, double *dchd, double *res)
{
    rig_channel_req req[3] = { { "melanin", 0, 0, 0.5f }, { "hemoglobin", 0, 0, 0.32f }, { "residual", 0, 0, 0 } };
    rig_map m[3];
    rig_error err;
    ASSERT_OK(rig_exr_read_channels(maps, req, 3, m, &err));
    double a = 0, b = 0, r = 0;
    int n = 0;
    for (int y = SKIN_Y0 + 2; y < SKIN_Y1 - 2; y++)
        for (int x = SKIN_X0 + 2; x < SKIN_X1 - 2; x++) {
            size_t i = (size_t)y * W + x;
            a += fabs(m[0].data[i] - SKIN_CM);
            b += fabs(m[1].data[i] - SKIN_CHD);
            r += m[2].data[i];
            n++;
        }
    *dcm = a / n;
    *dchd = b / n;
    *res = r / n;
    for (int c = 0; c < 3; c++) rig_map_free(&m[c]);
}

static void test_cli_chart(void)
{
    skin_lut *lut = the_lut();
    float *rgb = scene(lut, 1);
    char photo[600], bare[600], maps[600], bin[600], cmd[3000], out[8192];
    snprintf(photo, sizeof photo, "%s/chart.png", test_tmpdir());
    snprintf(bare, sizeof bare, "%s/nochart.png", test_tmpdir());
    snprintf(maps, sizeof maps, "%s/maps.exr", test_tmpdir());
    write_png(photo, rgb);
    free(rgb);
    rgb = scene(lut, 0);
    write_png(bare, rgb);
    free(rgb);
    test_bin_path("blush", bin, sizeof bin);
    /* No shading fit: the chart fixes exposure too, so absolute albedo is tested. */
    snprintf(cmd, sizeof cmd,
             "BLUSH_CACHE_DIR='%s/c' '%s' unmix '%s' --out '%s' --chart --no-shading --blur 0 --residual --json",
             test_tmpdir(), bin, photo, maps);
    ASSERT_EQ_INT(test_run_cmd(cmd, out, sizeof out), 0);
    ASSERT_STR_CONTAINS(out, "\"chart\":{\"found\":true");
    double mean = json_field(out, "mean_de2000"), before = json_field(out, "uncorrected_mean_de2000");
    double dcm, dchd, res;
    skin_stats(maps, &dcm, &dchd, &res);
    fprintf(stderr, "  --chart: chart mean ΔE2000 %.3f (uncorrected %.3f); skin |ΔCm| %.5f |ΔChd| %.5f residual %.3f\n",
            mean, before, dcm, dchd, res);
    ASSERT_TRUE(mean <= 0.6);
    ASSERT_TRUE(before >= 5.0);
    /* Without the chart, the cast stays in the skin. */
    snprintf(cmd, sizeof cmd,
             "BLUSH_CACHE_DIR='%s/c' '%s' unmix '%s' --out '%s' --calibrate off --no-shading --blur 0 --residual --json",
             test_tmpdir(), bin, photo, maps);
    ASSERT_EQ_INT(test_run_cmd(cmd, out, sizeof out), 0);
    ASSERT_STR_CONTAINS(out, "\"chart\":null");
    double dcm0, dchd0, res0;
    skin_stats(maps, &dcm0, &dchd0, &res0);
    fprintf(stderr, "  no chart: skin |ΔCm| %.5f |ΔChd| %.5f residual %.3f\n", dcm0, dchd0, res0);
    ASSERT_TRUE(res <= 0.5);
    ASSERT_TRUE(res < 0.5 * res0);
    ASSERT_TRUE(dcm <= 0.1 * SKIN_CM);
    ASSERT_TRUE(dchd <= 0.1 * SKIN_CHD);
    ASSERT_TRUE(dcm + dchd < 0.5 * (dcm0 + dchd0));
    /* No chart in the photo: a clear error naming the file. */
    snprintf(cmd, sizeof cmd, "BLUSH_CACHE_DIR='%s/c' '%s' unmix '%s' --out '%s' --chart 2>&1", test_tmpdir(), bin, bare,
             maps);
    ASSERT_EQ_INT(test_run_cmd(cmd, out, sizeof out), 1);
    ASSERT_STR_CONTAINS(out, "nochart.png: chart: no ColorChecker 24 found");
    snprintf(cmd, sizeof cmd, "'%s' unmix '%s' --out '%s' --chart --gains 1,1,1 2>&1", bin, photo, maps);
    ASSERT_EQ_INT(test_run_cmd(cmd, out, sizeof out), 2);
    skin_lut_free(lut);
}

static const test_case cases[] = {
    TEST(test_chart_fit),
    TEST(test_cli_chart),
    { 0 },
};

int main(int argc, char **argv) { return test_main(cases, argc, argv); }
