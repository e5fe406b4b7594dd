/* blush skin, blush lut, blush unmix: the skin colour model from the
 * command line (MODEL.md section 5, INTERFACES.md). */
#include "cli.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

static const char SKIN_USAGE[] =
    "usage: blush skin --cm X --chd Y [--betam B] [--che Z] [--json]\n"
    "  The two-layer skin model at one point: reflectance R(λ) 380-780 nm every 5 nm\n"
    "  (adding-doubling transport solver), XYZ (D65, white Y = 1), linear sRGB, 8-bit sRGB.\n"
    "  --cm X     epidermal melanin volume fraction, 0-0.5\n"
    "  --chd Y    dermal blood volume fraction, 0-0.32\n"
    "  --betam B  eumelanin share of the melanin, 0-1 (default 0.61)\n"
    "  --che Z    epidermal blood volume fraction, 0-0.1 (default 0.25·chd)\n"
    "  --json     one JSON object (INTERFACES.md)\n";

static int need_value(const char *cmd, int argc, char **argv, int i)
{
    if (i + 1 >= argc) return cli_usage_error(cmd, "%s needs a value", argv[i]);
    return 0;
}

static int parse_param(const char *cmd, const char *opt, const char *s, double hi, double *out)
{
    /* Range checking happens in rig_skin_params_check, with the model's
     * message; here only "is it a finite number". */
    (void)hi;
    if (cli_parse_float(s, -INFINITY, INFINITY, out) < 0)
        return cli_usage_error(cmd, "%s: \"%s\" is not a finite number", opt, s);
    return 0;
}

int cli_skin_main(int argc, char **argv)
{
    if (cli_wants_help(argc, argv)) {
        fputs(SKIN_USAGE, stdout);
        return CLI_OK;
    }
    double cm = NAN, chd = NAN, betam = RIG_SKIN_BETAM_DEFAULT, che = NAN;
    int json = 0;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        double *dst = !strcmp(a, "--cm") ? &cm : !strcmp(a, "--chd") ? &chd : !strcmp(a, "--betam") ? &betam
                    : !strcmp(a, "--che") ? &che : NULL;
        if (dst) {
            if (need_value("skin", argc, argv, i)) return CLI_USAGE;
            if (parse_param("skin", a, argv[++i], 1, dst)) return CLI_USAGE;
        } else if (!strcmp(a, "--json")) {
            json = 1;
        } else {
            return cli_usage_error("skin", "unknown option \"%s\"", a);
        }
    }
    if (isnan(cm) || isnan(chd)) return cli_usage_error("skin", "--cm and --chd are required");
    rig_skin_params p = { cm, chd, betam, isnan(che) ? RIG_SKIN_CHE_PER_CHD * chd : che, NULL };
    rig_error err;
    if (rig_skin_params_check(&p, &err) < 0) return cli_usage_error("skin", "%s", err.msg);
    rig_skin_result r;
    if (rig_skin_eval(&p, &r, &err) < 0) {
        cli_error("skin: %s", err.msg);
        return CLI_FAIL;
    }
    if (json) {
        printf("{\"cm\":%.9g,\"chd\":%.9g,\"betam\":%.9g,\"che\":%.9g,\"lambda_nm\":[", p.cm, p.chd, p.betam, p.che);
        for (int k = 0; k < RIG_SKIN_NLAMBDA; k++) printf("%s%g", k ? "," : "", r.lambda_nm[k]);
        printf("],\"reflectance\":[");
        for (int k = 0; k < RIG_SKIN_NLAMBDA; k++) printf("%s%.9g", k ? "," : "", r.reflectance[k]);
        printf("],\"xyz\":[%.9g,%.9g,%.9g],\"rgb_linear\":[%.9g,%.9g,%.9g],\"srgb8\":[%d,%d,%d]}\n", r.xyz[0],
               r.xyz[1], r.xyz[2], r.rgb_linear[0], r.rgb_linear[1], r.rgb_linear[2], r.srgb8[0], r.srgb8[1],
               r.srgb8[2]);
        return CLI_OK;
    }
    printf("skin model: Cm %.4g  Chd %.4g  betam %.4g  Che %.4g\n", p.cm, p.chd, p.betam, p.che);
    printf("slab: epidermis %.2f mm over semi-infinite dermis, n %.1f, HG g %.1f; adding-doubling\n",
           RIG_SKIN_EPI_MM, RIG_SKIN_INDEX, RIG_SKIN_G);
    printf("diffuse reflectance (collimated normal beam, specular excluded):\n");
    for (int k = 0; k < RIG_SKIN_NLAMBDA; k += 4) {
        printf("  %3.0f nm  %.4f", r.lambda_nm[k], r.reflectance[k]);
        if (k + 2 < RIG_SKIN_NLAMBDA) printf("    %3.0f nm  %.4f", r.lambda_nm[k + 2], r.reflectance[k + 2]);
        printf("\n");
    }
    printf("XYZ (D65, white Y = 1)  %.5f %.5f %.5f\n", r.xyz[0], r.xyz[1], r.xyz[2]);
    printf("CIELAB                  %.2f %.2f %.2f\n", r.lab[0], r.lab[1], r.lab[2]);
    printf("linear sRGB             %.5f %.5f %.5f\n", r.rgb_linear[0], r.rgb_linear[1], r.rgb_linear[2]);
    printf("sRGB 8-bit              %d %d %d  (#%02x%02x%02x)\n", r.srgb8[0], r.srgb8[1], r.srgb8[2], r.srgb8[0],
           r.srgb8[1], r.srgb8[2]);
    return CLI_OK;
}

static const char LUT_USAGE[] =
    "usage: blush lut [--size N] --out L.exr [--png L.png] [--no-cache]\n"
    "  The skin colour lookup table (MODEL.md section 5): N×N linear sRGB, column u = cbrt(Cm/0.5),\n"
    "  row v = cbrt(Chd/0.32), texel centres (k+0.5)/N, betam 0.61, Che 0.25·Chd.\n"
    "  --size N    table side, 2-1024 (default " "%d" ", chosen in docs/SKIN.md)\n"
    "  --out L.exr OpenEXR map file, channels R, G, B (FLOAT)\n"
    "  --png L.png sRGB preview with labelled axes\n"
    "  --no-cache  build with the solver, neither reading nor writing the cache\n"
    "  Tables are cached in $BLUSH_CACHE_DIR, else $XDG_CACHE_HOME/blush, else ~/.cache/blush.\n";

int cli_lut_main(int argc, char **argv)
{
    if (cli_wants_help(argc, argv)) {
        printf(LUT_USAGE, RIG_LUT_DEFAULT_SIZE);
        return CLI_OK;
    }
    long size = RIG_LUT_DEFAULT_SIZE;
    const char *out = NULL, *png = NULL;
    int nocache = 0;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        if (!strcmp(a, "--size")) {
            if (need_value("lut", argc, argv, i)) return CLI_USAGE;
            if (cli_parse_int(argv[++i], 2, RIG_LUT_MAX_SIZE, &size) < 0)
                return cli_usage_error("lut", "--size: \"%s\" is not an integer in 2-%d", argv[i], RIG_LUT_MAX_SIZE);
        } else if (!strcmp(a, "--out")) {
            if (need_value("lut", argc, argv, i)) return CLI_USAGE;
            out = argv[++i];
        } else if (!strcmp(a, "--png")) {
            if (need_value("lut", argc, argv, i)) return CLI_USAGE;
            png = argv[++i];
        } else if (!strcmp(a, "--no-cache")) {
            nocache = 1;
        } else {
            return cli_usage_error("lut", "unknown option \"%s\"", a);
        }
    }
    if (!out) return cli_usage_error("lut", "--out is required");
    rig_error err;
    rig_lut *lut = NULL;
    int from_cache = 0, rc;
    double t0 = cli_now();
    if (nocache) {
        rc = rig_lut_build_pool((int)size, cli_pool(), &lut, &err);
    } else {
        rc = rig_lut_cached((int)size, cli_pool(), &lut, &from_cache, &err);
    }
    if (rc < 0) {
        cli_error("lut: %s", err.msg);
        return CLI_FAIL;
    }
    double t1 = cli_now();
    if (rig_lut_write_exr(lut, out, &err) < 0 || (png && rig_lut_write_png(lut, png, &err) < 0)) {
        cli_error("lut: %s", err.msg);
        rig_lut_free(lut);
        return CLI_FAIL;
    }
    fprintf(stderr, "blush lut: %ldx%ld table %s in %.2f s, wrote %s%s%s\n", size, size,
            from_cache ? "read from cache" : "built", t1 - t0, out, png ? " and " : "", png ? png : "");
    rig_lut_free(lut);
    return CLI_OK;
}

static const char UNMIX_USAGE[] =
    "usage: blush unmix PHOTO.png|PHOTO.exr --out MAPS.exr [--lut-size N] [--residual] [--json]\n"
    "  Colour to chromophores: inverts the skin LUT per pixel (nearest table point, then damped\n"
    "  Gauss-Newton on the bilinear table in CIELAB). PHOTO is a linear-RGB EXR (channels R, G, B)\n"
    "  or an 8-bit sRGB PNG (decoded to linear). Writes channels melanin (Cm) and hemoglobin (Chd),\n"
    "  and with --residual the fit's CIEDE2000 residual. Colours the table cannot reach are\n"
    "  projected to the closest reachable one and counted (residual above %.1f ΔE2000).\n"
    "  --lut-size N  table side (default %d)\n"
    "  --json        the report as one JSON object on stdout\n";

int cli_unmix_main(int argc, char **argv)
{
    if (cli_wants_help(argc, argv)) {
        printf(UNMIX_USAGE, RIG_UNMIX_GAMUT_DE, RIG_LUT_DEFAULT_SIZE);
        return CLI_OK;
    }
    const char *in = NULL, *out = NULL;
    long size = RIG_LUT_DEFAULT_SIZE;
    int want_res = 0, json = 0;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        if (!strcmp(a, "--out")) {
            if (need_value("unmix", argc, argv, i)) return CLI_USAGE;
            out = argv[++i];
        } else if (!strcmp(a, "--lut-size")) {
            if (need_value("unmix", argc, argv, i)) return CLI_USAGE;
            if (cli_parse_int(argv[++i], 2, RIG_LUT_MAX_SIZE, &size) < 0)
                return cli_usage_error("unmix", "--lut-size: \"%s\" is not an integer in 2-%d", argv[i],
                                       RIG_LUT_MAX_SIZE);
        } else if (!strcmp(a, "--residual")) {
            want_res = 1;
        } else if (!strcmp(a, "--json")) {
            json = 1;
        } else if (a[0] == '-' && a[1]) {
            return cli_usage_error("unmix", "unknown option \"%s\"", a);
        } else if (!in) {
            in = a;
        } else {
            return cli_usage_error("unmix", "one input photograph only (got \"%s\" and \"%s\")", in, a);
        }
    }
    if (!in || !out) return cli_usage_error("unmix", "an input photograph and --out are required");
    rig_error err;
    float *rgb = NULL, *cm = NULL, *chd = NULL, *res = NULL;
    rig_lut *lut = NULL;
    int w = 0, h = 0, rc = CLI_FAIL;
    if (rig_read_rgb_image(in, &rgb, &w, &h, &err) < 0) goto fail;
    if (rig_lut_cached((int)size, cli_pool(), &lut, NULL, &err) < 0) goto fail;
    size_t n = (size_t)w * (size_t)h;
    cm = malloc(sizeof(float) * n);
    chd = malloc(sizeof(float) * n);
    res = malloc(sizeof(float) * n);
    if (!cm || !chd || !res) {
        rig_error_set(&err, RIG_ENOMEM, "%s: out of memory", in);
        goto fail;
    }
    rig_unmix_stats st;
    double t0 = cli_now();
    if (rig_unmix(lut, rgb, n, cli_pool(), cm, chd, res, &st, &err) < 0) goto fail;
    double t1 = cli_now();
    rig_exr_channel ch[3] = { { "hemoglobin", chd }, { "melanin", cm }, { "residual", res } };
    if (rig_exr_write(out, w, h, ch, want_res ? 3 : 2, 0, &err) < 0) goto fail;
    if (json) {
        printf("{\"input\":\"%s\",\"width\":%d,\"height\":%d,\"pixels\":%zu,\"out_of_gamut\":%zu,"
               "\"gamut_threshold_de2000\":%.3g,\"mean_residual_de2000\":%.6g,\"max_residual_de2000\":%.6g,"
               "\"lut_size\":%ld,\"seconds\":%.3f}\n",
               in, w, h, st.pixels, st.out_of_gamut, RIG_UNMIX_GAMUT_DE, st.mean_residual_de, st.max_residual_de,
               size, t1 - t0);
    } else {
        printf("unmix %s (%dx%d) -> %s\n", in, w, h, out);
        printf("  pixels            %zu\n", st.pixels);
        printf("  out of gamut      %zu (%.2f %%; residual > %.1f CIEDE2000, projected to the closest reachable colour)\n",
               st.out_of_gamut, st.pixels ? 100.0 * (double)st.out_of_gamut / (double)st.pixels : 0.0,
               RIG_UNMIX_GAMUT_DE);
        printf("  residual ΔE2000   mean %.3f  max %.3f\n", st.mean_residual_de, st.max_residual_de);
        printf("  LUT %ldx%ld, %.2f s\n", size, size, t1 - t0);
    }
    rc = CLI_OK;
    goto done;
fail:
    cli_error("unmix: %s", err.msg);
done:
    free(rgb);
    free(cm);
    free(chd);
    free(res);
    rig_lut_free(lut);
    return rc;
}
