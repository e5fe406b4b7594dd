/* The skin colour model: optical properties, transport solver, colour,
 * lookup table and its cache (MODEL.md section 5, SKIN_MODEL.md). */
#include "test.h"

#include <stdlib.h>
#include <string.h>

#include <sys/stat.h>
#include <unistd.h>

#include "rig.h"
#include "skin.h"

static double rel(double a, double b) { return fabs(a - b) / fabs(b); }

/* SKIN_MODEL.md section 6, worked by hand from the formulas (mm^-1). A
 * cm^-1 constant used as mm^-1 would be off by 10× and fail these. */
static void test_optics_reference_values(void)
{
    static const double ref[4][5] = {
        { 400, 3.6401, 12.539, 2.9636, 6.2694 },
        { 500, 1.2953, 7.2760, 0.29281, 3.6380 },
        { 600, 0.64538, 5.3058, 0.098827, 2.6529 },
        { 700, 0.36720, 4.4043, 0.033234, 2.2021 },
    };
    /* SKIN_MODEL.md's table values are those of the dj2006 set. */
    skin_params p = { 0.02, 0.02, 0.61, 0.005, skin_model_find("dj2006") };
    rig_error err;
    for (int i = 0; i < 4; i++) {
        skin_optics o;
        ASSERT_OK(skin_optics_at(&p, ref[i][0], &o, &err));
        ASSERT_LT(rel(o.mua_epi, ref[i][1]), 2e-4);
        ASSERT_LT(rel(o.musp_epi, ref[i][2]), 2e-4);
        ASSERT_LT(rel(o.mua_derm, ref[i][3]), 2e-4);
        ASSERT_LT(rel(o.musp_derm, ref[i][4]), 2e-4);
    }
}

static void test_chromophore_values(void)
{
    /* SKIN_MODEL.md section 1: values at 500 nm, mm^-1. */
    ASSERT_LT(rel(skin_mua_eumelanin(500), 67.9), 1e-3);
    ASSERT_LT(rel(skin_mua_pheomelanin(500), 43.9), 1e-3);
    ASSERT_LT(rel(skin_mua_baseline(500), 0.0702), 1e-3);
    double blood;
    rig_error err;
    ASSERT_OK(skin_mua_blood(500, &blood, &err));
    ASSERT_LT(rel(blood, 11.20), 1e-3);
    /* Prahl at 400 nm: eps HbO2 266232, Hb 223296 (cm^-1/M) by hand:
     * ln10·eps·150/64500/10 gives 142.56 and 119.57 mm^-1. */
    ASSERT_OK(skin_mua_blood(400, &blood, &err));
    ASSERT_LT(rel(blood, 0.75 * 142.56 + 0.25 * 119.58), 1e-3);
    /* Scattering, section 3. */
    ASSERT_LT(rel(skin_musp_epidermis(400), 12.54), 1e-3);
    ASSERT_LT(rel(skin_musp_epidermis(700), 4.40), 1e-3);
    /* Outside the haemoglobin table. */
    ASSERT_EQ_INT(skin_mua_blood(1200, &blood, &err), RIG_ERANGE);
    ASSERT(isnan(blood));
}

static void test_bad_parameters_refused(void)
{
    rig_error err;
    skin_result r;
    skin_optics o;
    skin_params bad[] = {
        { NAN, 0.1, 0.61, 0.0, NULL }, { 0.1, NAN, 0.61, 0.0, NULL }, { 0.6, 0.1, 0.61, 0, NULL },  { -0.01, 0.1, 0.61, 0, NULL },
        { 0.1, 0.33, 0.61, 0, NULL },  { 0.1, 0.1, 1.5, 0, NULL },    { 0.1, 0.1, 0.61, 0.2, NULL }, { 0.1, 0.1, NAN, 0, NULL },
        { 0.1, 0.1, 0.61, -1, NULL },  { INFINITY, 0, 0.61, 0, NULL },
    };
    static const char *names[] = { "cm", "chd", "cm", "cm", "chd", "betam", "che", "betam", "che", "cm" };
    for (size_t i = 0; i < sizeof bad / sizeof *bad; i++) {
        memset(&err, 0, sizeof err);
        ASSERT_EQ_INT(skin_eval(&bad[i], &r, &err), RIG_ERANGE);
        ASSERT_STR_CONTAINS(err.msg, names[i]);
        ASSERT_EQ_INT(skin_optics_at(&bad[i], 500, &o, &err), RIG_ERANGE);
        ASSERT_EQ_INT(r.srgb8[0], 0); /* out-param cleared */
    }
    /* The solver refuses nonsense optics rather than returning a number. */
    skin_optics nan_o = { NAN, 5, 0.1, 2 }, neg_o = { 0.1, 5, -0.1, 2 }, zero_s = { 0.1, 0, 0.1, 2 };
    ASSERT(isnan(skin_slab_reflectance(&nan_o, 0)));
    ASSERT(isnan(skin_slab_reflectance(&neg_o, 0)));
    ASSERT(isnan(skin_slab_reflectance(&zero_s, 0)));
    ASSERT(isnan(skin_slab_reflectance(NULL, 0)));
}

/* 0 <= R <= 1 - Rspec everywhere; with almost no absorption nearly all the
 * refracted light comes back (semi-infinite, non-absorbing: R -> 1-Rspec). */
static void test_energy_conservation(void)
{
    const double rspec = (0.4 / 2.4) * (0.4 / 2.4);
    static const double cms[] = { 0, 0.01, 0.1, 0.5 }, chds[] = { 0, 0.02, 0.32 };
    rig_error err;
    for (int a = 0; a < 4; a++)
        for (int b = 0; b < 3; b++) {
            skin_params p;
            skin_params_default(&p, cms[a], chds[b]);
            skin_result r;
            ASSERT_OK(skin_eval(&p, &r, &err));
            for (int k = 0; k < SKIN_NLAMBDA; k++) {
                ASSERT_GE(r.reflectance[k], 0);
                ASSERT_LE(r.reflectance[k], 1 - rspec);
            }
        }
    skin_optics o = { 1e-6, 10, 1e-6, 5 };
    double R = skin_slab_reflectance(&o, 0);
    ASSERT_LE(R, 1 - rspec);
    ASSERT_GT(R, 0.95);
    /* An opaque epidermis returns only its own scattering: small but > 0. */
    skin_optics black = { 500, 5, 0.1, 2 };
    R = skin_slab_reflectance(&black, 0);
    ASSERT_GT(R, 0);
    ASSERT_LT(R, 0.01);
}

/* More melanin or more blood never brightens any wavelength (both absorb
 * more than the tissue they displace everywhere in 380-780 nm). */
static void test_monotonicity(void)
{
    static const double steps[] = { 0, 0.2, 0.4, 0.7, 1.0 };
    rig_error err;
    for (int fixed = 0; fixed < 3; fixed++) {
        double other = fixed * 0.5;
        for (int axis = 0; axis < 2; axis++) {
            double prevR[SKIN_NLAMBDA], prevY = INFINITY;
            for (int s = 0; s < 5; s++) {
                double cm = axis == 0 ? SKIN_CM_MAX * pow(steps[s], 3) : SKIN_CM_MAX * pow(other, 3);
                double chd = axis == 1 ? SKIN_CHD_MAX * pow(steps[s], 3) : SKIN_CHD_MAX * pow(other, 3);
                skin_params p;
                skin_params_default(&p, cm, chd);
                skin_result r;
                ASSERT_OK(skin_eval(&p, &r, &err));
                for (int k = 0; k < SKIN_NLAMBDA; k++) {
                    if (s > 0) ASSERT_LE(r.reflectance[k], prevR[k] + 1e-12);
                    prevR[k] = r.reflectance[k];
                }
                ASSERT_LE(r.xyz[1], prevY + 1e-12);
                prevY = r.xyz[1];
            }
        }
    }
    /* And it is not flat: blood darkens green far more than red. */
    skin_params p0, p1;
    skin_params_default(&p0, 0.01, 0.0);
    skin_params_default(&p1, 0.01, 0.2);
    skin_result r0, r1;
    ASSERT_OK(skin_eval(&p0, &r0, &err));
    ASSERT_OK(skin_eval(&p1, &r1, &err));
    int k545 = (545 - 380) / 5, k700 = (700 - 380) / 5;
    double g = r1.reflectance[k545] / r0.reflectance[k545], r = r1.reflectance[k700] / r0.reflectance[k700];
    ASSERT_LT(g, 0.6);
    ASSERT_GT(r, g + 0.2);
}

static void test_white_point(void)
{
    rig_error err;
    double one[SKIN_NLAMBDA], zero[SKIN_NLAMBDA], xyz[3], rgb[3], w[3], lab[3];
    for (int k = 0; k < SKIN_NLAMBDA; k++) one[k] = 1, zero[k] = 0;
    ASSERT_OK(skin_spectrum_to_xyz(one, xyz, &err));
    ASSERT_NEAR(xyz[1], 1.0, 1e-12);
    /* D65 white from the CIE tables: x = 0.3127, y = 0.3290. */
    double s = xyz[0] + xyz[1] + xyz[2];
    ASSERT_NEAR(xyz[0] / s, 0.3127, 2e-4);
    ASSERT_NEAR(xyz[1] / s, 0.3290, 2e-4);
    skin_xyz_to_linear_srgb(xyz, rgb);
    for (int c = 0; c < 3; c++) ASSERT_NEAR(rgb[c], 1.0, 2e-3);
    ASSERT_OK(skin_white_xyz(w, &err));
    skin_xyz_to_lab(xyz, w, lab);
    ASSERT_NEAR(lab[0], 100, 1e-9);
    ASSERT_NEAR(lab[1], 0, 1e-9);
    ASSERT_OK(skin_spectrum_to_xyz(zero, xyz, &err));
    ASSERT_NEAR(xyz[0] + xyz[1] + xyz[2], 0, 1e-15);
    /* A sparse flat spectrum is white too. */
    double l2[3] = { 380, 580, 780 }, r2[3] = { 0.5, 0.5, 0.5 };
    ASSERT_OK(skin_sparse_spectrum_to_xyz(l2, r2, 3, xyz, &err));
    ASSERT_NEAR(xyz[1], 0.5, 1e-12);
    one[3] = NAN;
    ASSERT_EQ_INT(skin_spectrum_to_xyz(one, xyz, &err), RIG_EINVAL);
}

/* Sharma, Wu and Dalal (2005) test data, pairs 1, 7, 17, 25 and 34. */
static void test_ciede2000(void)
{
    static const double d[][7] = {
        { 50.0000, 2.6772, -79.7751, 50.0000, 0.0000, -82.7485, 2.0425 },
        { 50.0000, 0.0000, 0.0000, 50.0000, -1.0000, 2.0000, 2.3669 },
        { 50.0000, 2.5000, 0.0000, 73.0000, 25.0000, -18.0000, 27.1492 },
        { 60.2574, -34.0099, 36.2677, 60.4626, -34.1751, 39.4387, 1.2644 },
        { 22.7233, 20.0904, -46.6940, 23.0331, 14.9730, -42.5619, 2.0373 },
    };
    for (size_t i = 0; i < sizeof d / sizeof *d; i++) {
        ASSERT_NEAR(skin_ciede2000(d[i], d[i] + 3), d[i][6], 1e-4);
        ASSERT_NEAR(skin_ciede2000(d[i] + 3, d[i]), d[i][6], 1e-4);
    }
}

static void test_known_colours(void)
{
    /* Pale skin is light and warm; a Cm = 0.5 epidermis is dark brown. */
    rig_error err;
    skin_params p;
    skin_result r;
    skin_params_default(&p, 0.005, 0.01);
    ASSERT_OK(skin_eval(&p, &r, &err));
    ASSERT_GT(r.lab[0], 60);
    ASSERT_GT(r.rgb_linear[0], r.rgb_linear[1]);
    ASSERT_GT(r.rgb_linear[1], r.rgb_linear[2]);
    skin_params_default(&p, 0.5, 0.05);
    ASSERT_OK(skin_eval(&p, &r, &err));
    ASSERT_LT(r.lab[0], 15);
    ASSERT_GT(r.lab[2], 0); /* yellow-brown */
    ASSERT_EQ_INT(r.srgb8[0], rig_linear_to_srgb8((float)r.rgb_linear[0]));
    ASSERT_NEAR(r.lambda_nm[0], 380, 0);
    ASSERT_NEAR(r.lambda_nm[SKIN_NLAMBDA - 1], 780, 0);
}

static void test_solver_converged(void)
{
    /* The default quadrature against twice as many directions. */
    rig_error err;
    skin_params p;
    skin_params_default(&p, 0.05, 0.05);
    for (int l = 400; l <= 700; l += 100) {
        skin_optics o;
        ASSERT_OK(skin_optics_at(&p, l, &o, &err));
        double a = skin_slab_reflectance(&o, 0), b = skin_slab_reflectance(&o, 16);
        ASSERT_LT(rel(a, b), 5e-3);
    }
}

static void lab_of_rgb(const float *rgb, double lab[3])
{
    double w[3], r[3] = { rgb[0], rgb[1], rgb[2] }, xyz[3];
    skin_white_xyz(w, NULL);
    skin_linear_srgb_to_xyz(r, xyz);
    skin_xyz_to_lab(xyz, w, lab);
}

/* The table's corners (and centre) against direct evaluation at the same
 * texel-centre parameters: only the per-wavelength absorption tables'
 * interpolation separates them. */
static void test_lut_corners(void)
{
    rig_error err;
    skin_lut *lut = NULL;
    const int n = 16;
    ASSERT_OK(skin_lut_build(n, &lut, &err));
    ASSERT_EQ_INT(lut->size, n);
    int pts[5][2] = { { 0, 0 }, { n - 1, 0 }, { 0, n - 1 }, { n - 1, n - 1 }, { n / 2, n / 3 } };
    for (int i = 0; i < 5; i++) {
        int col = pts[i][0], row = pts[i][1];
        double u = (col + 0.5) / n, v = (row + 0.5) / n;
        skin_params p;
        skin_params_default(&p, 0.5 * u * u * u, 0.32 * v * v * v);
        skin_result r;
        ASSERT_OK(skin_eval(&p, &r, &err));
        const float *t = lut->rgb + ((size_t)row * n + col) * 3;
        for (int c = 0; c < 3; c++) ASSERT_NEAR(t[c], r.rgb_linear[c], 1e-3 + 5e-3 * r.rgb_linear[c]);
        double lab[3];
        lab_of_rgb(t, lab);
        ASSERT_LT(skin_ciede2000(lab, r.lab), 0.1);
        /* The sampler at a texel centre returns that texel. */
        float s[3];
        skin_lut_sample(lut, (float)p.cm, (float)p.chd, s);
        for (int c = 0; c < 3; c++) ASSERT_NEAR(s[c], t[c], 1e-5 + 1e-4 * t[c]);
    }
    skin_lut_free(lut);
}

static void test_lut_sampler(void)
{
    /* A synthetic 4×4 table whose texel value encodes its position. */
    skin_lut lut = { 4, NULL, NULL };
    float data[4 * 4 * 3];
    for (int r = 0; r < 4; r++)
        for (int c = 0; c < 4; c++) {
            data[(r * 4 + c) * 3 + 0] = (float)c;
            data[(r * 4 + c) * 3 + 1] = (float)r;
            data[(r * 4 + c) * 3 + 2] = (float)(r * 4 + c);
        }
    lut.rgb = data;
    float rgb[3];
    /* u = cbrt(cm/0.5); texel centre k at (k+0.5)/4. */
    double u = 1.5 / 4, v = 2.5 / 4;
    skin_lut_sample(&lut, (float)(0.5 * u * u * u), (float)(0.32 * v * v * v), rgb);
    ASSERT_NEAR(rgb[0], 1, 1e-4);
    ASSERT_NEAR(rgb[1], 2, 1e-4);
    /* Halfway between centres 1 and 2 along u (u = 0.5). */
    skin_lut_sample(&lut, (float)(0.5 * 0.125), (float)(0.32 * v * v * v), rgb);
    ASSERT_NEAR(rgb[0], 1.5, 1e-4);
    /* Clamp to edge: below the first centre, beyond the range, negative. */
    skin_lut_sample(&lut, 0.0f, -1.0f, rgb);
    ASSERT_NEAR(rgb[0], 0, 0);
    ASSERT_NEAR(rgb[1], 0, 0);
    skin_lut_sample(&lut, 5.0f, 1.0f, rgb);
    ASSERT_NEAR(rgb[0], 3, 0);
    ASSERT_NEAR(rgb[1], 3, 0);
    skin_lut_sample(&lut, NAN, 0.1f, rgb);
    ASSERT(isnan(rgb[0]));
    /* Batch evaluation and its refusals. */
    float cm[2] = { 0.0f, 0.5f }, chd[2] = { 0.32f, 0.0f }, out[6];
    ASSERT_OK(skin_albedo_eval(&lut, cm, chd, 2, out));
    ASSERT_NEAR(out[0], 0, 0);
    ASSERT_NEAR(out[1], 3, 0);
    ASSERT_NEAR(out[3], 3, 0);
    ASSERT_NEAR(out[4], 0, 0);
    chd[1] = NAN;
    ASSERT_EQ_INT(skin_albedo_eval(&lut, cm, chd, 2, out), RIG_EINVAL);
    ASSERT_EQ_INT(skin_albedo_eval(NULL, cm, chd, 2, out), RIG_EINVAL);
    rig_error err;
    skin_lut *bad = NULL;
    ASSERT_EQ_INT(skin_lut_build(1, &bad, &err), RIG_ERANGE);
    ASSERT(bad == NULL);
    ASSERT_EQ_INT(skin_lut_build(SKIN_LUT_MAX_SIZE + 1, &bad, &err), RIG_ERANGE);
}

static long file_size(const char *p)
{
    struct stat st;
    return stat(p, &st) == 0 ? (long)st.st_size : -1;
}

static void flip_byte(const char *path, long off)
{
    FILE *f = fopen(path, "r+b");
    ASSERT(f != NULL);
    ASSERT(fseek(f, off, SEEK_SET) == 0);
    int c = fgetc(f);
    ASSERT(fseek(f, off, SEEK_SET) == 0);
    fputc(c ^ 0x5a, f);
    fclose(f);
}

static void test_lut_cache(void)
{
    char dir[600];
    snprintf(dir, sizeof dir, "%s/cache/nested", test_tmpdir());
    setenv("BLUSH_CACHE_DIR", dir, 1);
    rig_error err;
    skin_lut *a = NULL, *b = NULL;
    int from = -1;
    const int n = 8;
    ASSERT_OK(skin_lut_cached(n, NULL, &a, &from, &err));
    ASSERT_EQ_INT(from, 0);
    char path[4400];
    ASSERT_OK(skin_lut_cache_path(n, path, sizeof path, &err));
    ASSERT_STR_CONTAINS(path, dir);
    long sz = file_size(path);
    ASSERT_EQ_INT(sz, 40 + 4L * 3 * n * n);
    ASSERT_OK(skin_lut_cached(n, NULL, &b, &from, &err));
    ASSERT_EQ_INT(from, 1);
    ASSERT(memcmp(a->rgb, b->rgb, sizeof(float) * 3 * n * n) == 0);
    skin_lut_free(b);
    /* Corrupt payload, header key, size field, magic; then truncate and
     * extend: each time the table is rebuilt (and equals the original). */
    long offsets[] = { sz - 5, 16, 12, 0 };
    for (int i = 0; i < 4; i++) {
        flip_byte(path, offsets[i]);
        ASSERT_OK(skin_lut_cached(n, NULL, &b, &from, &err));
        ASSERT_EQ_INT(from, 0);
        ASSERT(memcmp(a->rgb, b->rgb, sizeof(float) * 3 * n * n) == 0);
        skin_lut_free(b);
        ASSERT_OK(skin_lut_cached(n, NULL, &b, &from, &err));
        ASSERT_EQ_INT(from, 1); /* rewritten valid */
        skin_lut_free(b);
    }
    ASSERT(truncate(path, sz - 4) == 0);
    ASSERT_OK(skin_lut_cached(n, NULL, &b, &from, &err));
    ASSERT_EQ_INT(from, 0);
    skin_lut_free(b);
    FILE *f = fopen(path, "ab");
    fputc(0, f);
    fclose(f);
    ASSERT_OK(skin_lut_cached(n, NULL, &b, &from, &err));
    ASSERT_EQ_INT(from, 0);
    skin_lut_free(b);
    /* A NaN smuggled in with a matching checksum is still refused: write
     * NaN into the payload and fix the checksum by hand. */
    {
        FILE *g = fopen(path, "r+b");
        unsigned char hdr[40];
        ASSERT(fread(hdr, 1, 40, g) == 40);
        float *pay = malloc(sizeof(float) * 3 * n * n);
        ASSERT(fread(pay, sizeof(float), 3 * n * n, g) == (size_t)(3 * n * n));
        pay[7] = NAN;
        uint64_t h = 14695981039346656037ull;
        const unsigned char *pb = (const unsigned char *)pay;
        for (size_t i = 0; i < sizeof(float) * 3 * n * n; i++) {
            h ^= pb[i];
            h *= 1099511628211ull;
        }
        memcpy(hdr + 32, &h, 8);
        fseek(g, 0, SEEK_SET);
        fwrite(hdr, 1, 40, g);
        fwrite(pay, sizeof(float), 3 * n * n, g);
        fclose(g);
        free(pay);
        ASSERT_OK(skin_lut_cached(n, NULL, &b, &from, &err));
        ASSERT_EQ_INT(from, 0);
        ASSERT(!isnan(b->rgb[7]));
        skin_lut_free(b);
    }
    /* Another size has another key and file. */
    char path2[4400];
    ASSERT_OK(skin_lut_cache_path(n + 1, path2, sizeof path2, &err));
    ASSERT(strcmp(path, path2) != 0);
    /* An unwritable cache folder costs time, not the table. */
    setenv("BLUSH_CACHE_DIR", "/proc/blush-no-such-dir", 1);
    ASSERT_OK(skin_lut_cached(n, NULL, &b, &from, &err));
    ASSERT_EQ_INT(from, 0);
    skin_lut_free(b);
    skin_lut_free(a);
}

static void test_lut_files(void)
{
    rig_error err;
    skin_lut *lut = NULL;
    ASSERT_OK(skin_lut_build(8, &lut, &err));
    char exr[600], png[600];
    snprintf(exr, sizeof exr, "%s/lut.exr", test_tmpdir());
    snprintf(png, sizeof png, "%s/lut.png", test_tmpdir());
    ASSERT_OK(skin_lut_write_exr(lut, exr, &err));
    ASSERT_OK(skin_lut_write_png(lut, png, &err));
    ASSERT_GT(file_size(png), 1000);
    rig_channel_req req[3] = { { "R", 0, 0, 0 }, { "G", 0, 0, 0 }, { "B", 0, 0, 0 } };
    rig_map m[3];
    ASSERT_OK(rig_exr_read_channels(exr, req, 3, m, &err));
    ASSERT_EQ_INT(m[0].width, 8);
    ASSERT_EQ_INT(m[0].height, 8);
    for (int i = 0; i < 64; i++)
        for (int c = 0; c < 3; c++) ASSERT_NEAR(m[c].data[i], lut->rgb[3 * i + c], 0);
    for (int c = 0; c < 3; c++) rig_map_free(&m[c]);
    skin_lut_free(lut);
}

/* The commands, through the built program. */
static void test_cli(void)
{
    char bin[600], cmd[1400], out[16384];
    test_bin_path("blush", bin, sizeof bin);
    snprintf(cmd, sizeof cmd, "'%s' skin --cm 0.05 --chd 0.05 --json", bin);
    ASSERT_EQ_INT(test_run_cmd(cmd, out, sizeof out), 0);
    ASSERT_STR_CONTAINS(out, "{\"cm\":0.05,\"chd\":0.05,\"betam\":0.61,\"che\":0.0125,\"lambda_nm\":[380,385,");
    ASSERT_STR_CONTAINS(out, "\"params\":\"" SKIN_MODEL_DEFAULT "\"}");
    ASSERT_STR_CONTAINS(out, "\"reflectance\":[");
    ASSERT_STR_CONTAINS(out, "\"xyz\":[");
    ASSERT_STR_CONTAINS(out, "\"rgb_linear\":[");
    ASSERT_STR_CONTAINS(out, "\"srgb8\":[");
    snprintf(cmd, sizeof cmd, "'%s' skin --cm 0.05 --chd 0.05", bin);
    ASSERT_EQ_INT(test_run_cmd(cmd, out, sizeof out), 0);
    ASSERT_STR_CONTAINS(out, "sRGB 8-bit");
    const char *bad[] = { "--cm 0.7 --chd 0.1", "--cm nan --chd 0.1", "--cm 0.1", "--cm 0.1 --chd 0.1 --che 0.5",
                          "--cm 0.1 --chd x" };
    for (int i = 0; i < 5; i++) {
        snprintf(cmd, sizeof cmd, "'%s' skin %s 2>&1", bin, bad[i]);
        ASSERT_EQ_INT(test_run_cmd(cmd, out, sizeof out), 2);
        ASSERT_STR_CONTAINS(out, "blush skin:");
    }
    snprintf(cmd, sizeof cmd, "BLUSH_CACHE_DIR='%s/c' '%s' lut --size 12 --out '%s/l.exr' --png '%s/l.png' 2>&1",
             test_tmpdir(), bin, test_tmpdir(), test_tmpdir());
    ASSERT_EQ_INT(test_run_cmd(cmd, out, sizeof out), 0);
    char p[700];
    snprintf(p, sizeof p, "%s/l.exr", test_tmpdir());
    ASSERT_GT(file_size(p), 100);
    snprintf(cmd, sizeof cmd, "'%s' lut --size 1 --out x.exr 2>&1", bin);
    ASSERT_EQ_INT(test_run_cmd(cmd, out, sizeof out), 2);
}

/* The fit recovers the parameters of a spectrum the model itself made:
 * solver spectrum (not the table's) at known (Cm, Chd), fitted on the
 * table by ΔE2000 and by spectral RMS, with and without the surface term. */
static void test_fit_recovers_model_spectrum(void)
{
    rig_error err;
    skin_table *t = NULL;
    ASSERT_OK(skin_table_build(NULL, NULL, &t, &err));
    const double pts[][2] = { { 0.004, 0.02 }, { 0.03, 0.05 }, { 0.12, 0.01 } };
    for (int i = 0; i < 3; i++) {
        skin_params p;
        skin_params_default(&p, pts[i][0], pts[i][1]);
        skin_result r;
        ASSERT_OK(skin_eval(&p, &r, &err));
        for (int spec = 0; spec < 2; spec++) {
            double refl[SKIN_NLAMBDA];
            for (int k = 0; k < SKIN_NLAMBDA; k++) refl[k] = r.reflectance[k] + (spec ? SKIN_FRESNEL0 : 0);
            for (int metric = 0; metric < 2; metric++) {
                skin_fit_opts o = { metric, 0, spec ? SKIN_FRESNEL0 : 0 };
                skin_fit_result f;
                ASSERT_OK(skin_fit(t, r.lambda_nm, refl, SKIN_NLAMBDA, &o, &f, &err));
                ASSERT_LE(f.de2000, 0.1);
                ASSERT_NEAR(f.p.cm, pts[i][0], 0.05 * pts[i][0]);
                /* Blood hides under melanin: the darkest point pins it less. */
                ASSERT_NEAR(f.p.chd, pts[i][1], (pts[i][0] > 0.1 ? 0.3 : 0.05) * pts[i][1]);
            }
        }
    }
    /* Bad input is refused. */
    double l2[2] = { 400, 700 }, r2[2] = { 0.5, 0.5 };
    skin_fit_opts o = { SKIN_FIT_DE2000, 0, 0 };
    skin_fit_result f;
    ASSERT_TRUE(skin_fit(t, l2, r2, 2, &o, &f, &err) < 0);
    skin_table_free(t);
}

/* The sets: named, distinct, and the cache keeps them apart. */
static void test_parameter_sets(void)
{
    const skin_model *d = skin_model_find("dj2006"), *n = skin_model_default();
    ASSERT_TRUE(d != NULL && n != NULL && d != n);
    ASSERT_TRUE(skin_model_find(SKIN_MODEL_DEFAULT) == n);
    ASSERT_TRUE(skin_model_find("nonesuch") == NULL);
    ASSERT_NEAR(d->betam, 0.61, 1e-12);
    double e, m;
    skin_model_musp(n, 500, &e, &m);
    ASSERT_NEAR(e, 4.60, 1e-9); /* Jacques 2013: 46.0 cm^-1 at 500 nm */
    skin_model_musp(n, 700, &e, &m);
    ASSERT_NEAR(m, 4.60 * pow(1.4, -1.421), 1e-9);
    char pa[4400], pb[4400];
    rig_error err;
    setenv("BLUSH_CACHE_DIR", test_tmpdir(), 1);
    ASSERT_OK(skin_lut_cache_path_model(d, 96, pa, sizeof pa, &err));
    ASSERT_OK(skin_lut_cache_path_model(n, 96, pb, sizeof pb, &err));
    ASSERT_TRUE(strcmp(pa, pb) != 0);
    /* The default LUT is the new set's: reddening with blood, not only darkening. */
    skin_lut *ld = NULL, *ln = NULL;
    ASSERT_OK(skin_lut_build_model(d, 32, NULL, &ld, &err));
    ASSERT_OK(skin_lut_build(32, &ln, &err));
    ASSERT_TRUE(ln->model == n && ld->model == d);
    float a[3], b[3];
    skin_lut_sample(ln, 0.01f, 0.05f, a);
    skin_lut_sample(ld, 0.01f, 0.05f, b);
    ASSERT_GT(skin_delta_e_rgb(a, b), 2.0);
    skin_lut_free(ld);
    skin_lut_free(ln);
}

/* rig's default hemoglobin colour range covers the blood the model's fits
 * to measured skin reach (docs/SKIN.md: Chd up to 0.044) and stays inside
 * the model's range. */
static void test_hemo_colour_range_is_the_models(void)
{
    ASSERT(RIG_HEMO_COLOUR_HI >= 0.044 * 1.5);
    ASSERT(RIG_HEMO_COLOUR_HI <= SKIN_CHD_MAX);
    ASSERT_NEAR(RIG_HEMO_COLOUR_LO, 0.0, 0.0);
}


/* Bilirubin (the model's Gaussian band, SKIN.md "blush2026b"): the peak is
 * Agati & Fusi's 55 000 cm^-1/M at 451 nm, the half maximum 2 200 cm^-1
 * either side of it, converted per µmol/L; the set that has it
 * absorbs in the blue and barely elsewhere; the sets without it hold none
 * and keep their cache files apart from it; an out-of-range amount is
 * refused by name. */
static void test_bilirubin(void)
{
    rig_error err;
    double mua;
    ASSERT_OK(skin_mua_bilirubin(451, &mua, &err));
    double peak = log(10.0) * 55000e-6 / 10.0;
    ASSERT_NEAR(mua, peak, 1e-12);
    ASSERT_OK(skin_mua_bilirubin(1e7 / (1e7 / 451.0 - 2200.0), &mua, &err));
    ASSERT_NEAR(mua, 0.5 * peak, 1e-12); /* half maximum, red side (501 nm) */
    ASSERT_OK(skin_mua_bilirubin(1e7 / (1e7 / 451.0 + 2200.0), &mua, &err));
    ASSERT_NEAR(mua, 0.5 * peak, 1e-12); /* and blue side (410 nm) */
    ASSERT_OK(skin_mua_bilirubin(440, &mua, &err));
    double m440 = mua;
    ASSERT_OK(skin_mua_bilirubin(460, &mua, &err));
    ASSERT_TRUE(m440 < peak && mua < peak); /* 451 nm is the maximum */
    ASSERT_OK(skin_mua_bilirubin(720, &mua, &err));
    ASSERT_TRUE(mua < 1e-4 * peak); /* the band is gone in the red */
    ASSERT_TRUE(skin_mua_bilirubin(900, &mua, &err) < 0);
    const skin_model *b = skin_model_find("blush2026b"), *n = skin_model_default(), *d = skin_model_find("dj2006");
    ASSERT_TRUE(b != NULL && b != n);
    ASSERT_GT(b->bili_derm_um, 0.0);
    ASSERT_NEAR(n->bili_epi_um + n->bili_derm_um + d->bili_epi_um + d->bili_derm_um, 0.0, 0.0);
    skin_params pb, pn;
    skin_params_model(&pb, b, 0.01, 0.02);
    skin_params_model(&pn, n, 0.01, 0.02);
    pb.betam = pn.betam; /* bilirubin alone */
    skin_result rb, rn;
    ASSERT_OK(skin_eval(&pb, &rb, &err));
    ASSERT_OK(skin_eval(&pn, &rn, &err));
    int k460 = (460 - SKIN_LAMBDA_MIN) / SKIN_LAMBDA_STEP, k650 = (650 - SKIN_LAMBDA_MIN) / SKIN_LAMBDA_STEP;
    ASSERT_TRUE(rb.reflectance[k460] < 0.97 * rn.reflectance[k460]); /* measured 0.948 (23.6 µmol/L) */
    ASSERT_TRUE(rel(rb.reflectance[k650], rn.reflectance[k650]) < 0.01);
    ASSERT_GT(rb.lab[2], rn.lab[2]); /* yellower */
    char pa[4400], pc[4400];
    setenv("BLUSH_CACHE_DIR", test_tmpdir(), 1);
    ASSERT_OK(skin_lut_cache_path_model(b, 96, pa, sizeof pa, &err));
    ASSERT_OK(skin_lut_cache_path_model(n, 96, pc, sizeof pc, &err));
    ASSERT_TRUE(strcmp(pa, pc) != 0);
    skin_model bad = *b;
    bad.bili_derm_um = 2 * SKIN_BILI_MAX_UM;
    skin_table *t = NULL;
    ASSERT_TRUE(skin_table_build(&bad, NULL, &t, &err) == RIG_ERANGE);
    ASSERT_TRUE(t == NULL);
    ASSERT_TRUE(strstr(err.msg, "bili_derm_um") != NULL);
    skin_params pbad = pb;
    pbad.model = &bad;
    skin_optics o;
    ASSERT_TRUE(skin_optics_at(&pbad, 500, &o, &err) == RIG_ERANGE);
}

static const test_case cases[] = {
    TEST(test_bilirubin),
    TEST(test_hemo_colour_range_is_the_models),
    TEST(test_fit_recovers_model_spectrum),
    TEST(test_parameter_sets),
    TEST(test_optics_reference_values),
    TEST(test_chromophore_values),
    TEST(test_bad_parameters_refused),
    TEST(test_energy_conservation),
    TEST(test_monotonicity),
    TEST(test_white_point),
    TEST(test_ciede2000),
    TEST(test_known_colours),
    TEST(test_solver_converged),
    TEST(test_lut_corners),
    TEST(test_lut_sampler),
    TEST(test_lut_cache),
    TEST(test_lut_files),
    TEST(test_cli),
    { 0 },
};

int main(int argc, char **argv) { return test_main(cases, argc, argv); }
