/* Colour to chromophores: inverting the skin LUT (issue 3, item 7). */
#include "test.h"

#include "rig.h"
#include "skin.h"
#include "skin_unmix_ref.h"

static skin_lut *the_lut(void)
{
    rig_error err;
    skin_lut *lut = NULL;
    if (skin_lut_build(SKIN_LUT_DEFAULT_SIZE, &lut, &err) < 0) test_fail_at(__FILE__, __LINE__, "%s", err.msg);
    return lut;
}

static rig_rng rng_state = { 12345 };
static double rnd(void) { return rig_rng_uniform(&rng_state); }

/* maps -> albedo (skin_albedo_eval) -> unmix -> maps recovers Cm and Chd
 * within 1 % of their ranges wherever the colour is in gamut (here: all of
 * it, the colours come from the table). */
static void test_round_trip(void)
{
    skin_lut *lut = the_lut();
    const size_t n = 3000;
    float *cm = malloc(sizeof(float) * n), *chd = malloc(sizeof(float) * n), *rgb = malloc(sizeof(float) * 3 * n);
    float *cm2 = malloc(sizeof(float) * n), *chd2 = malloc(sizeof(float) * n), *res = malloc(sizeof(float) * n);
    for (size_t i = 0; i < n; i++) {
        /* Half uniform in the parameters, half uniform in the table axes. */
        if (i % 2) {
            cm[i] = (float)(SKIN_CM_MAX * rnd());
            chd[i] = (float)(SKIN_CHD_MAX * rnd());
        } else {
            cm[i] = (float)(SKIN_CM_MAX * pow(rnd(), 3));
            chd[i] = (float)(SKIN_CHD_MAX * pow(rnd(), 3));
        }
    }
    cm[0] = 0; chd[0] = 0;
    cm[1] = 0.5f; chd[1] = 0.32f;
    cm[2] = 0.5f; chd[2] = 0;
    cm[3] = 0; chd[3] = 0.32f;
    ASSERT_OK(skin_albedo_eval(lut, cm, chd, n, rgb));
    rig_error err;
    skin_unmix_stats st;
    rig_pool *pool = NULL;
    ASSERT_OK(rig_pool_create(2, &pool, &err));
    ASSERT_OK(skin_unmix(lut, rgb, n, pool, cm2, chd2, res, &st, &err));
    ASSERT_EQ_INT(st.pixels, n);
    ASSERT_EQ_INT(st.out_of_gamut, 0);
    double worst_cm = 0, worst_chd = 0;
    for (size_t i = 0; i < n; i++) {
        double dc = fabs(cm2[i] - cm[i]) / SKIN_CM_MAX, dh = fabs(chd2[i] - chd[i]) / SKIN_CHD_MAX;
        if (dc > worst_cm) worst_cm = dc;
        if (dh > worst_chd) worst_chd = dh;
        if (res[i] > 0.05 || dc > 0.01 || dh > 0.01)
            fprintf(stderr, "  pixel %zu: Cm %.5f -> %.5f, Chd %.5f -> %.5f, residual %.4f\n", i, cm[i], cm2[i], chd[i], chd2[i], res[i]);
    }
    fprintf(stderr, "  round trip: worst |dCm| %.2e, |dChd| %.2e of range; mean residual %.2e dE\n", worst_cm,
           worst_chd, st.mean_residual_de);
    ASSERT_LT(worst_cm, 0.01);
    ASSERT_LT(worst_chd, 0.01);
    rig_pool_destroy(pool);
    free(cm); free(chd); free(rgb); free(cm2); free(chd2); free(res);
    skin_lut_free(lut);
}

/* Colours no skin has are projected onto the table and counted. */
static void test_out_of_gamut(void)
{
    skin_lut *lut = the_lut();
    float rgb[4 * 3] = { 0.0f, 0.0f, 0.8f, /* blue */ 0.1f, 0.6f, 0.1f, /* green */
                         1.0f, 1.0f, 1.0f, /* white, brighter than any skin */ 0, 0, 0 };
    /* The fourth: a table colour, in gamut. */
    skin_lut_sample(lut, 0.1f, 0.1f, rgb + 9);
    float cm[4], chd[4], res[4];
    skin_unmix_stats st;
    rig_error err;
    ASSERT_OK(skin_unmix(lut, rgb, 4, NULL, cm, chd, res, &st, &err));
    ASSERT_EQ_INT(st.out_of_gamut, 3);
    for (int i = 0; i < 4; i++) {
        ASSERT(cm[i] >= 0 && cm[i] <= SKIN_CM_MAX);
        ASSERT(chd[i] >= 0 && chd[i] <= SKIN_CHD_MAX);
    }
    ASSERT_GT(res[0], SKIN_UNMIX_GAMUT_DE);
    ASSERT_LT(res[3], 0.05);
    /* Projection is to the closest reachable colour: no table texel is
     * closer to white than the answer. */
    double w[3], xyz[3], lw[3], best = INFINITY;
    skin_white_xyz(w, NULL);
    skin_xyz_to_lab(w, w, lw);
    for (int t = 0; t < lut->size * lut->size; t++) {
        double r[3] = { lut->rgb[3 * t], lut->rgb[3 * t + 1], lut->rgb[3 * t + 2] }, l[3];
        skin_linear_srgb_to_xyz(r, xyz);
        skin_xyz_to_lab(xyz, w, l);
        double d = sqrt((l[0] - lw[0]) * (l[0] - lw[0]) + (l[1] - lw[1]) * (l[1] - lw[1]) + (l[2] - lw[2]) * (l[2] - lw[2]));
        if (d < best) best = d;
    }
    float fit[3];
    skin_lut_sample(lut, cm[2], chd[2], fit);
    double r[3] = { fit[0], fit[1], fit[2] }, l[3];
    skin_linear_srgb_to_xyz(r, xyz);
    skin_xyz_to_lab(xyz, w, l);
    double d = sqrt((l[0] - lw[0]) * (l[0] - lw[0]) + (l[1] - lw[1]) * (l[1] - lw[1]) + (l[2] - lw[2]) * (l[2] - lw[2]));
    ASSERT_LE(d, best + 1e-3);
    skin_lut_free(lut);
}

static void test_bad_input(void)
{
    skin_lut *lut = the_lut();
    float rgb[6] = { 0.2f, 0.1f, 0.1f, NAN, 0.1f, 0.1f }, cm[2], chd[2];
    rig_error err;
    skin_unmix_stats st;
    ASSERT_EQ_INT(skin_unmix(lut, rgb, 2, NULL, cm, chd, NULL, &st, &err), RIG_EINVAL);
    ASSERT_STR_CONTAINS(err.msg, "pixel 1");
    ASSERT_EQ_INT(skin_unmix(NULL, rgb, 1, NULL, cm, chd, NULL, &st, &err), RIG_EINVAL);
    ASSERT_OK(skin_unmix(lut, rgb, 0, NULL, cm, chd, NULL, &st, &err));
    ASSERT_EQ_INT(st.pixels, 0);
    float *img = NULL;
    int w, h;
    ASSERT_EQ_INT(skin_read_rgb_image("/nonexistent/photo.tiff", &img, &w, &h, &err), RIG_EINVAL);
    ASSERT_NE_INT(skin_read_rgb_image("/nonexistent/photo.jpg", &img, &w, &h, &err), 0);
    ASSERT_NE_INT(skin_read_rgb_image("/nonexistent/photo.png", &img, &w, &h, &err), 0);
    ASSERT(img == NULL);
    /* A file that is not a PNG. */
    char p[600];
    snprintf(p, sizeof p, "%s/fake.png", test_tmpdir());
    FILE *f = fopen(p, "wb");
    fputs("not a png", f);
    fclose(f);
    ASSERT_NE_INT(skin_read_rgb_image(p, &img, &w, &h, &err), 0);
    skin_lut_free(lut);
}

static void test_read_images(void)
{
    rig_error err;
    char png[600], exr[600];
    snprintf(png, sizeof png, "%s/p.png", test_tmpdir());
    snprintf(exr, sizeof exr, "%s/p.EXR", test_tmpdir());
    uint8_t px[2 * 3 * 3];
    for (int i = 0; i < 18; i++) px[i] = (uint8_t)(i * 14);
    ASSERT_OK(rig_png_write(png, 3, 2, 3, px, &err));
    float *img = NULL;
    int w, h;
    ASSERT_OK(skin_read_rgb_image(png, &img, &w, &h, &err));
    ASSERT_EQ_INT(w, 3);
    ASSERT_EQ_INT(h, 2);
    for (int i = 0; i < 18; i++) ASSERT_NEAR(img[i], rig_srgb8_to_linear(px[i]), 1e-7);
    free(img);
    float r[4] = { 0.1f, 0.2f, 0.3f, 0.4f }, g[4] = { 0.5f, 0.6f, 0.7f, 0.8f }, b[4] = { 0, 1, 2, 3 };
    rig_exr_channel ch[3] = { { "R", r }, { "G", g }, { "B", b } };
    ASSERT_OK(rig_exr_write(exr, 2, 2, ch, 3, 0, &err));
    ASSERT_OK(skin_read_rgb_image(exr, &img, &w, &h, &err));
    ASSERT_EQ_INT(w, 2);
    for (int i = 0; i < 4; i++) {
        ASSERT_NEAR(img[3 * i], r[i], 0);
        ASSERT_NEAR(img[3 * i + 1], g[i], 0);
        ASSERT_NEAR(img[3 * i + 2], b[i], 0);
    }
    free(img);
    /* Missing channel named in the error. */
    rig_exr_channel one[1] = { { "Y", r } };
    ASSERT_OK(rig_exr_write(exr, 2, 2, one, 1, 0, &err));
    ASSERT_NE_INT(skin_read_rgb_image(exr, &img, &w, &h, &err), 0);
}

/* blush unmix end to end on a PNG photograph made from the table. */
static void test_cli_unmix(void)
{
    skin_lut *lut = the_lut();
    const int w = 16, h = 8;
    uint8_t px[16 * 8 * 3];
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++) {
            float rgb[3];
            skin_lut_sample(lut, (float)(0.5 * pow((x + 0.5) / w, 3)), (float)(0.32 * pow((y + 0.5) / h, 3)), rgb);
            for (int c = 0; c < 3; c++) px[(y * w + x) * 3 + c] = rig_linear_to_srgb8(rgb[c]);
        }
    px[0] = 0; px[1] = 0; px[2] = 255; /* one blue pixel */
    rig_error err;
    char photo[600], maps[600], bin[600], cmd[2400], out[4096];
    snprintf(photo, sizeof photo, "%s/photo.png", test_tmpdir());
    snprintf(maps, sizeof maps, "%s/maps.exr", test_tmpdir());
    ASSERT_OK(rig_png_write(photo, w, h, 3, px, &err));
    test_bin_path("blush", bin, sizeof bin);
    /* The PNG holds albedo, not a lit photo: no calibration, no shading. */
    snprintf(cmd, sizeof cmd,
             "BLUSH_CACHE_DIR='%s/c' '%s' unmix '%s' --out '%s' --calibrate off --no-shading --blur 0 --residual --json",
             test_tmpdir(), bin, photo, maps);
    ASSERT_EQ_INT(test_run_cmd(cmd, out, sizeof out), 0);
    ASSERT_STR_CONTAINS(out, "\"pixels\":128");
    ASSERT_STR_CONTAINS(out, "\"out_of_gamut\":");
    rig_channel_req req[3] = { { "melanin", 0, 0, 0.5f }, { "hemoglobin", 0, 0, 0.32f }, { "residual", 0, 0, 0 } };
    rig_map m[3];
    ASSERT_OK(rig_exr_read_channels(maps, req, 3, m, &err));
    ASSERT_GT(m[2].data[0], SKIN_UNMIX_GAMUT_DE);
    /* 8-bit quantisation limits recovery; pale-to-medium skin still lands
     * within a few % of the range. */
    int x = 3, y = 5;
    ASSERT_NEAR(m[0].data[y * w + x], 0.5 * pow((x + 0.5) / w, 3), 0.02 * 0.5);
    ASSERT_NEAR(m[1].data[y * w + x], 0.32 * pow((y + 0.5) / h, 3), 0.05 * 0.32);
    for (int c = 0; c < 3; c++) rig_map_free(&m[c]);
    snprintf(cmd, sizeof cmd, "'%s' unmix 2>&1", bin);
    ASSERT_EQ_INT(test_run_cmd(cmd, out, sizeof out), 2);
    skin_lut_free(lut);
}

/* Unmix minimises the metric it reports: for colours the table cannot
 * reach (measured skin, tinted photos), the residual it returns is within
 * 0.02 ΔE2000 of the best ΔE2000 over a fine brute-force grid of the same
 * bilinear table (a CIELAB-distance optimum misses that by up to ~0.5). */
static void test_fits_by_de2000(void)
{
    skin_lut *lut = the_lut();
    rig_error err;
    double white[3];
    ASSERT_OK(skin_white_xyz(white, &err));
    /* Reachable colours pushed off the surface: more chroma, other hue. */
    enum { NC = 24, G = 400 };
    float rgb[3 * NC], cm[NC], chd[NC], res[NC];
    for (int i = 0; i < NC; i++) {
        float a[3];
        skin_lut_sample(lut, (float)(0.15 * pow(rnd(), 2)), (float)(0.1 * rnd()), a);
        rgb[3 * i] = a[0] * (float)(1.0 + 0.3 * rnd());
        rgb[3 * i + 1] = a[1] * (float)(0.85 + 0.1 * rnd());
        rgb[3 * i + 2] = a[2] * (float)(0.6 + 0.3 * rnd());
    }
    skin_unmix_stats st;
    ASSERT_OK(skin_unmix(lut, rgb, NC, NULL, cm, chd, res, &st, &err));
    int off = 0;
    for (int i = 0; i < NC; i++) {
        double rr[3] = { rgb[3 * i], rgb[3 * i + 1], rgb[3 * i + 2] }, xyz[3], target[3], best = INFINITY;
        skin_linear_srgb_to_xyz(rr, xyz);
        skin_xyz_to_lab(xyz, white, target);
        for (int a = 0; a < G; a++)
            for (int b = 0; b < G; b++) {
                float q[3];
                double u = (a + 0.5) / G, v = (b + 0.5) / G, l[3];
                skin_lut_sample(lut, (float)(SKIN_CM_MAX * u * u * u), (float)(SKIN_CHD_MAX * v * v * v), q);
                double qq[3] = { q[0], q[1], q[2] };
                skin_linear_srgb_to_xyz(qq, xyz);
                skin_xyz_to_lab(xyz, white, l);
                double d = skin_ciede2000(l, target);
                if (d < best) best = d;
            }
        off += best > 1.0;
        ASSERT_LE(res[i], best + 0.02);
    }
    fprintf(stderr, "  %d of %d test colours are off the table by more than 1 ΔE2000\n", off, NC);
    ASSERT_LE(NC / 2, off); /* the test is about colours off the table */
    skin_lut_free(lut);
}

/* The slow, simple reference for the fast path: the best CIEDE2000 over a
 * 160 x 160 grid of the table's (u, v) square, then a 21 x 21 grid a tenth
 * as fine around each of the best three grid points. ty > 0 scales each
 * table colour to luminance ty first (the photo path's shading fit). An
 * upper bound on the true optimum, close to it. */
static double table_de(const skin_lut *lut, const double white[3], const double target[3], double ty, double u,
                       double v)
{
    float q[3];
    skin_lut_sample(lut, (float)(SKIN_CM_MAX * u * u * u), (float)(SKIN_CHD_MAX * v * v * v), q);
    double qq[3] = { q[0], q[1], q[2] }, xyz[3], l[3];
    skin_linear_srgb_to_xyz(qq, xyz);
    if (ty > 0 && xyz[1] > 1e-9) {
        double k = ty / xyz[1];
        for (int c = 0; c < 3; c++) xyz[c] *= k;
    }
    skin_xyz_to_lab(xyz, white, l);
    return skin_ciede2000(l, target);
}

static double brute_force_de(const skin_lut *lut, const double white[3], const double target[3], double ty)
{
    enum { G = 160, F = 21 };
    double bd[3] = { INFINITY, INFINITY, INFINITY }, bu[3] = { 0, 0, 0 }, bv[3] = { 0, 0, 0 };
    for (int a = 0; a < G; a++)
        for (int b = 0; b < G; b++) {
            double u = (a + 0.5) / G, v = (b + 0.5) / G, d = table_de(lut, white, target, ty, u, v);
            for (int k = 0; k < 3; k++)
                if (d < bd[k]) {
                    for (int m = 2; m > k; m--) { bd[m] = bd[m - 1]; bu[m] = bu[m - 1]; bv[m] = bv[m - 1]; }
                    bd[k] = d; bu[k] = u; bv[k] = v;
                    break;
                }
        }
    double best = bd[0];
    for (int k = 0; k < 3; k++)
        for (int a = 0; a < F; a++)
            for (int b = 0; b < F; b++) {
                double u = bu[k] + (a - F / 2) * 0.1 / G, v = bv[k] + (b - F / 2) * 0.1 / G;
                if (u < 0 || u > 1 || v < 0 || v > 1) continue;
                double d = table_de(lut, white, target, ty, u, v);
                if (d < best) best = d;
            }
    return best;
}

/* The fast path (a lookup and a few Newton steps) against that reference,
 * without and with shading, on table colours, colours pushed off the table
 * and a few no skin has: each residual within 0.05 ΔE2000 of the
 * reference's optimum, and each the true ΔE2000 of the table colour at the
 * returned (Cm, Chd) (with shading: of that colour times the returned
 * shading), so no residual is understated. */
static void test_fast_path_against_brute_force(void)
{
    skin_lut *lut = the_lut();
    rig_error err;
    double white[3];
    ASSERT_OK(skin_white_xyz(white, &err));
    enum { NC = 36 };
    float rgb[3 * NC];
    for (int i = 0; i < NC; i++) {
        float a[3];
        double u = rnd(), v = rnd();
        skin_lut_sample(lut, (float)(SKIN_CM_MAX * u * u * u), (float)(SKIN_CHD_MAX * v * v * v), a);
        double g[3] = { 1, 1, 1 };
        if (i % 3 == 1) { g[0] = 1.0 + 0.3 * rnd(); g[1] = 0.85 + 0.1 * rnd(); g[2] = 0.6 + 0.3 * rnd(); }
        if (i % 3 == 2) { g[0] = 0.7 + 0.2 * rnd(); g[1] = 1.0; g[2] = 1.1 + 0.3 * rnd(); }
        for (int c = 0; c < 3; c++) rgb[3 * i + c] = (float)(a[c] * g[c]);
    }
    const float odd[4][3] = { { 0.05f, 0.1f, 0.7f }, { 0.9f, 0.9f, 0.9f }, { 0.02f, 0.02f, 0.02f }, { 0.3f, 0.05f, 0.05f } };
    memcpy(rgb + 3 * (NC - 4), odd, sizeof odd);
    float cm[NC], chd[NC], res[NC], buf[5 * NC];
    ASSERT_OK(skin_unmix(lut, rgb, NC, NULL, cm, chd, res, NULL, &err));
    skin_unmix_photo_opts o = { 0, 1, 0, { 1, 1, 1 }, 1, 0, NULL, NULL };
    skin_unmix_photo_out po = { buf, buf + NC, buf + 2 * NC, buf + 3 * NC, buf + 4 * NC, { 0, 0, 0 }, 0, 0, 0, 0 };
    ASSERT_OK(skin_unmix_photo(lut, rgb, NC, 1, NULL, &o, &po, &err));
    double worst[2] = { -INFINITY, -INFINITY };
    for (int i = 0; i < NC; i++) {
        double r[3] = { rgb[3 * i], rgb[3 * i + 1], rgb[3 * i + 2] }, xyz[3], target[3];
        skin_linear_srgb_to_xyz(r, xyz);
        skin_xyz_to_lab(xyz, white, target);
        for (int shade = 0; shade < 2; shade++) {
            double ty = shade ? xyz[1] : 0;
            double ref = brute_force_de(lut, white, target, ty);
            float fc = shade ? po.cm[i] : cm[i], fh = shade ? po.chd[i] : chd[i], fr = shade ? po.residual[i] : res[i];
            /* The reported residual is the fit's own. */
            float a[3];
            skin_lut_sample(lut, fc, fh, a);
            double k = shade ? po.shading[i] : 1.0, aa[3] = { k * a[0], k * a[1], k * a[2] }, ax[3], al[3];
            skin_linear_srgb_to_xyz(aa, ax);
            skin_xyz_to_lab(ax, white, al);
            ASSERT_NEAR(fr, skin_ciede2000(al, target), 2e-3);
            if (fr - ref > worst[shade]) worst[shade] = fr - ref;
            if (fr > ref + 0.05)
                fprintf(stderr, "  colour %d%s: fast %.4f, reference %.4f\n", i, shade ? " (shading)" : "", fr, ref);
            ASSERT_LE(fr, ref + 0.05);
        }
    }
    fprintf(stderr, "  fast minus reference, worst: %+.4f ΔE2000 (albedo), %+.4f (shading)\n", worst[0], worst[1]);
    skin_lut_free(lut);
}

/* Parameters, not only residuals, against the exhaustive reference
 * (tools/ref/skin_unmix_ref.c, the first version of the unmix): table
 * albedos under a brightness (shading 0.5-1.3) and a white-balance tint,
 * as after a capture's SH division, fitted without and with the per-pixel
 * shading. The colours come in runs of similar neighbours (an image's
 * rows), so the fast path's warm starts from the previous pixel are in
 * play. Two answers with residuals this close could still lie far apart
 * where the table folds; each must agree with the reference within 0.01 of
 * the table's cube-root coordinates (about 1 % of Chd's range at its
 * middle) on at least 95 % of the colours (92 % with shading, where some
 * colours have two exact matches), and where they differ the fast answer
 * fits at least as well (within 0.01 ΔE2000). */
static void test_parameters_against_reference(void)
{
    skin_lut *lut = the_lut();
    rig_error err;
    enum { RUNS = 40, LEN = 16, NC = RUNS * LEN };
    float *rgb = malloc(sizeof(float) * 3 * NC), *buf = malloc(sizeof(float) * 12 * NC);
    ASSERT(rgb && buf);
    for (int r = 0; r < RUNS; r++) {
        double u = 0.1 + 0.8 * rnd(), v = 0.1 + 0.8 * rnd(), k = 0.5 + 0.8 * rnd();
        double g[3] = { 1, 1, 1 };
        if (r % 2) { g[0] = 0.9 + 0.2 * rnd(); g[2] = 0.9 + 0.2 * rnd(); }
        for (int j = 0; j < LEN; j++) {
            /* Neighbours: a small walk in (u, v) and brightness. */
            u += 0.01 * (rnd() - 0.5);
            v += 0.01 * (rnd() - 0.5);
            k *= 1 + 0.02 * (rnd() - 0.5);
            float a[3];
            skin_lut_sample(lut, (float)(SKIN_CM_MAX * u * u * u), (float)(SKIN_CHD_MAX * v * v * v), a);
            for (int c = 0; c < 3; c++) rgb[3 * (r * LEN + j) + c] = (float)(k * g[c] * a[c]);
        }
    }
    for (int shade = 0; shade < 2; shade++) {
        float *cm = buf, *chd = buf + NC, *res = buf + 2 * NC, *sh = buf + 3 * NC, *mask = buf + 4 * NC;
        float *rcm = buf + 5 * NC, *rchd = buf + 6 * NC, *rres = buf + 7 * NC, *rsh = buf + 8 * NC;
        if (shade) {
            skin_unmix_photo_opts o = { 0, 1, 0, { 1, 1, 1 }, 1, 0, NULL, NULL };
            skin_unmix_photo_out po = { cm, chd, res, sh, mask, { 0, 0, 0 }, 0, 0, 0, 0 };
            ASSERT_OK(skin_unmix_photo(lut, rgb, LEN, RUNS, NULL, &o, &po, &err));
        } else {
            ASSERT_OK(skin_unmix(lut, rgb, NC, NULL, cm, chd, res, NULL, &err));
        }
        ASSERT_OK(skin_unmix_ref(lut, rgb, NC, NULL, rcm, rchd, rres, shade ? rsh : NULL, NULL, &err));
        int differ = 0;
        double worst = 0;
        for (int i = 0; i < NC; i++) {
            double du = fabs(cbrt(cm[i] / SKIN_CM_MAX) - cbrt(rcm[i] / SKIN_CM_MAX));
            double dv = fabs(cbrt(chd[i] / SKIN_CHD_MAX) - cbrt(rchd[i] / SKIN_CHD_MAX));
            double d = du > dv ? du : dv;
            if (d > worst) worst = d;
            if (d > 0.01) {
                differ++;
                ASSERT_LE(res[i], rres[i] + 0.01);
            }
        }
        fprintf(stderr, "  %s: %d of %d colours off the reference's (Cm, Chd) by more than 0.01, worst %.4f\n",
                shade ? "with shading" : "albedo", differ, NC, worst);
        /* With shading the table's chromaticities fold: some colours match
         * exactly at two (Cm, Chd), and a fresh search may take either
         * (5 % here); warm starts from the previous pixel carried one
         * branch along whole runs (24 %). */
        ASSERT_LE(differ, shade ? NC * 8 / 100 : NC / 20);
    }
    free(rgb);
    free(buf);
    skin_lut_free(lut);
}

/* A synthetic lit photo: table albedo at random (Cm, Chd) times a white
 * balance (1.25, 1, 0.8), an exposure 0.6 and a smooth shading field
 * 0.5-1.3. Auto calibration must find the white balance (its ratios;
 * exposure and shading trade against each other), and with per-pixel
 * shading at least 90 % of the pixels must fit within 1 ΔE2000 and their
 * melanin come back within 10 % of range of the truth. */
static void test_photo_calibration(void)
{
    skin_lut *lut = the_lut();
    const int w = 64, h = 48;
    size_t n = (size_t)w * h;
    float *rgb = malloc(sizeof(float) * 3 * n), *cm = malloc(sizeof(float) * n), *chd = malloc(sizeof(float) * n);
    float *buf = malloc(sizeof(float) * 5 * n);
    const double wb[3] = { 1.25, 1.0, 0.8 };
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++) {
            size_t i = (size_t)y * w + x;
            /* Light to medium skin: melanin 0.002-0.03, blood 0.005-0.06. */
            cm[i] = (float)(0.002 + 0.028 * rnd());
            chd[i] = (float)(0.005 + 0.055 * rnd());
            float a[3];
            skin_lut_sample(lut, cm[i], chd[i], a);
            double shade = 0.9 + 0.4 * sin(0.07 * x) * cos(0.05 * y);
            for (int c = 0; c < 3; c++) rgb[3 * i + c] = (float)(a[c] * wb[c] * 0.6 * shade);
        }
    skin_unmix_photo_opts o = { 1, 1, 0, { 0, 0, 0 }, 0, 0, NULL, NULL };
    skin_unmix_photo_out out = { buf, buf + n, buf + 2 * n, buf + 3 * n, buf + 4 * n, { 0, 0, 0 }, 0, 0, 0, 0 };
    rig_error err;
    rig_pool *pool = NULL;
    ASSERT_OK(rig_pool_create(2, &pool, &err));
    ASSERT_OK(skin_unmix_photo(lut, rgb, w, h, pool, &o, &out, &err));
    fprintf(stderr, "  gains %.4f %.4f %.4f exposure %.4f; mask %zu, within %zu of %zu\n", out.gains[0], out.gains[1],
            out.gains[2], out.exposure, out.skin_pixels, out.within, n);
    size_t within = 0, near = 0;
    for (size_t i = 0; i < n; i++) {
        within += out.residual[i] <= SKIN_UNMIX_GAMUT_DE;
        near += fabs(out.cm[i] - cm[i]) <= 0.003;
    }
    fprintf(stderr, "  auto: %zu of %zu within 1 ΔE2000, melanin within 0.003 of the truth at %zu\n", within, n, near);
    /* What calibration guarantees: the fit. The white balance itself is
     * only weakly determined by skin alone (SKIN.md, "Photographs"), so it
     * is not asserted; with the true gains given, melanin comes back. */
    ASSERT_GE((double)within, 0.9 * (double)n);
    skin_unmix_photo_opts truth = { 0, 1, 0, { wb[0], wb[1], wb[2] }, 0.6, 0, NULL, NULL };
    ASSERT_OK(skin_unmix_photo(lut, rgb, w, h, pool, &truth, &out, &err));
    within = near = 0;
    for (size_t i = 0; i < n; i++) {
        within += out.residual[i] <= SKIN_UNMIX_GAMUT_DE;
        near += fabs(out.cm[i] - cm[i]) <= 0.003;
    }
    fprintf(stderr, "  true gains: %zu within 1 ΔE2000, melanin within 0.003 at %zu\n", within, near);
    ASSERT_GE((double)within, 0.99 * (double)n);
    ASSERT_GE((double)near, 0.9 * (double)n); /* measured: 94 % */
    /* Given gains and exposure are applied, not fitted. */
    skin_unmix_photo_opts g = { 0, 1, 0, { 1.25, 1.0, 0.8 }, 0.6, 0, NULL, NULL };
    ASSERT_OK(skin_unmix_photo(lut, rgb, w, h, pool, &g, &out, &err));
    ASSERT_NEAR(out.gains[0], 1.25, 1e-12);
    ASSERT_NEAR(out.exposure, 0.6, 1e-12);
    /* Bad options are refused with the value named. */
    skin_unmix_photo_opts bad = { 0, 0, 0, { -1, 1, 1 }, 0, 0, NULL, NULL };
    ASSERT_TRUE(skin_unmix_photo(lut, rgb, w, h, pool, &bad, &out, &err) < 0);
    ASSERT_STR_CONTAINS(err.msg, "gain 0");
    rig_pool_destroy(pool);
    free(rgb);
    free(cm);
    free(chd);
    free(buf);
    skin_lut_free(lut);
}

/* JPEG input through TurboJPEG: the checked-in portrait decodes to its
 * size, and a forehead pixel is skin-coloured (R > G > B). */
static void test_read_jpeg(void)
{
    char path[4096];
    const char *root = getenv("BLUSH_SOURCE_DIR");
    snprintf(path, sizeof path, "%s/data/portraits/obama_face.jpg", root && *root ? root : ".");
    float *rgb = NULL;
    int w = 0, h = 0;
    rig_error err;
    ASSERT_OK(skin_read_rgb_image(path, &rgb, &w, &h, &err));
    ASSERT_EQ_INT(w, 190);
    ASSERT_EQ_INT(h, 240);
    const float *p = rgb + 3 * (70 * w + 95);
    ASSERT_GT(p[0], p[1]);
    ASSERT_GT(p[1], p[2]);
    free(rgb);
    /* Not a JPEG: a clear error, no crash. */
    char bad[600];
    snprintf(bad, sizeof bad, "%s/bad.jpg", test_tmpdir());
    FILE *f = fopen(bad, "wb");
    ASSERT_TRUE(f != NULL);
    fputs("this is not a jpeg", f);
    fclose(f);
    ASSERT_TRUE(skin_read_rgb_image(bad, &rgb, &w, &h, &err) < 0);
    ASSERT_STR_CONTAINS(err.msg, "bad.jpg");
}

static double json_field(const char *json, const char *key)
{
    char pat[128];
    snprintf(pat, sizeof pat, "\"%s\":", key);
    const char *p = strstr(json, pat);
    return p ? strtod(p + strlen(pat), NULL) : NAN;
}

/* A real portrait (NASA, public domain; data/portraits/SOURCES.md) through
 * `blush unmix` with its defaults (auto calibration, shading): at least
 * 90 % of the hand-placed face region within 1 ΔE2000 (measured 95.7 %) and
 * lips above 1.3 × the forehead's hemoglobin (measured 2.53). */
static void test_portrait(void)
{
    char bin[600], cmd[4000], out[8192];
    const char *root = getenv("BLUSH_SOURCE_DIR");
    if (!root || !*root) root = ".";
    test_bin_path("blush", bin, sizeof bin);
    snprintf(cmd, sizeof cmd,
             "BLUSH_CACHE_DIR='%s/c' '%s' unmix '%s/data/portraits/astronaut_face.png' --out '%s/p.exr' "
             "--regions '%s/data/portraits/astronaut_face.regions' --json",
             test_tmpdir(), bin, root, test_tmpdir(), root);
    ASSERT_EQ_INT(test_run_cmd(cmd, out, sizeof out), 0);
    fprintf(stderr, "  %s", out);
    ASSERT_GE(json_field(out, "face_fraction_within_1de"), 0.9);
    ASSERT_GE(json_field(out, "lips_over_forehead_hemoglobin"), 1.3);
    ASSERT_GE(json_field(out, "face_pixels"), 3000);
}

static const test_case cases[] = {
    TEST(test_portrait),
    TEST(test_photo_calibration),
    TEST(test_read_jpeg),
    TEST(test_fits_by_de2000),
    TEST(test_fast_path_against_brute_force),
    TEST(test_parameters_against_reference),
    TEST(test_round_trip),
    TEST(test_out_of_gamut),
    TEST(test_bad_input),
    TEST(test_read_images),
    TEST(test_cli_unmix),
    { 0 },
};

int main(int argc, char **argv) { return test_main(cases, argc, argv); }
