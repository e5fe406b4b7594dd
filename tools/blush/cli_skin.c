/* blush skin, blush lut, blush unmix: the skin colour model from the
 * command line (MODEL.md section 5, INTERFACES.md). */
#include "cli.h"
#include "cli_albedo.h"
#include "cv_chart.h"
#include "skin.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

static const char SKIN_USAGE[] =
    "usage: blush skin --cm X --chd Y [--betam B] [--che Z] [--params NAME] [--json]\n"
    "  The two-layer skin model at one point: reflectance R(λ) 380-780 nm every 5 nm\n"
    "  (adding-doubling transport solver), XYZ (D65, white Y = 1), linear sRGB, 8-bit sRGB.\n"
    "  --cm X     epidermal melanin volume fraction, 0-0.5\n"
    "  --chd Y    dermal blood volume fraction, 0-0.32\n"
    "  --betam B  eumelanin share of the melanin, 0-1 (default: the set's, 0.61)\n"
    "  --che Z    epidermal blood volume fraction, 0-0.1 (default: the set's, 0.25·chd)\n"
    "  --params NAME  optical set: " SKIN_MODEL_NAMES " (docs/SKIN.md)\n"
    "  --json     one JSON object (fields: README.md, \"blush skin --json\")\n";

static int need_value(const char *cmd, int argc, char **argv, int i)
{
    if (i + 1 >= argc) return cli_usage_error(cmd, "%s needs a value", argv[i]);
    return 0;
}

static int parse_param(const char *cmd, const char *opt, const char *s, double hi, double *out)
{
    /* Range checking happens in skin_params_check, with the model's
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
    double cm = NAN, chd = NAN, betam = NAN, che = NAN;
    const skin_model *set = skin_model_default();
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
        } else if (!strcmp(a, "--params")) {
            if (need_value("skin", argc, argv, i)) return CLI_USAGE;
            if (!(set = skin_model_find(argv[++i])))
                return cli_usage_error("skin", "--params: unknown set \"%s\" (" SKIN_MODEL_NAMES ")",
                                       argv[i]);
        } else {
            return cli_usage_error("skin", "unknown option \"%s\"", a);
        }
    }
    if (isnan(cm) || isnan(chd)) return cli_usage_error("skin", "--cm and --chd are required");
    skin_params p = { cm, chd, isnan(betam) ? set->betam : betam, isnan(che) ? set->che_per_chd * chd : che,
                          set };
    rig_error err;
    if (skin_params_check(&p, &err) < 0) return cli_usage_error("skin", "%s", err.msg);
    skin_result r;
    if (skin_eval(&p, &r, &err) < 0) {
        cli_error("skin: %s", err.msg);
        return CLI_FAIL;
    }
    if (json) {
        printf("{\"cm\":%.9g,\"chd\":%.9g,\"betam\":%.9g,\"che\":%.9g,\"lambda_nm\":[", p.cm, p.chd, p.betam, p.che);
        for (int k = 0; k < SKIN_NLAMBDA; k++) printf("%s%g", k ? "," : "", r.lambda_nm[k]);
        printf("],\"reflectance\":[");
        for (int k = 0; k < SKIN_NLAMBDA; k++) printf("%s%.9g", k ? "," : "", r.reflectance[k]);
        /* INTERFACES.md's keys in its order; the set's name comes last. */
        printf("],\"xyz\":[%.9g,%.9g,%.9g],\"rgb_linear\":[%.9g,%.9g,%.9g],\"srgb8\":[%d,%d,%d],\"params\":\"%s\"}\n",
               r.xyz[0], r.xyz[1], r.xyz[2], r.rgb_linear[0], r.rgb_linear[1], r.rgb_linear[2], r.srgb8[0],
               r.srgb8[1], r.srgb8[2], set->name);
        return CLI_OK;
    }
    printf("skin model (%s): Cm %.4g  Chd %.4g  betam %.4g  Che %.4g\n", set->name, p.cm, p.chd, p.betam, p.che);
    printf("slab: epidermis %.2f mm over semi-infinite dermis, n %.1f, HG g %.1f; adding-doubling\n",
           SKIN_EPI_MM, SKIN_INDEX, SKIN_G);
    printf("diffuse reflectance (collimated normal beam, specular excluded):\n");
    for (int k = 0; k < SKIN_NLAMBDA; k += 4) {
        printf("  %3.0f nm  %.4f", r.lambda_nm[k], r.reflectance[k]);
        if (k + 2 < SKIN_NLAMBDA) printf("    %3.0f nm  %.4f", r.lambda_nm[k + 2], r.reflectance[k + 2]);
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
    "usage: blush lut [--size N] --out L.exr [--png L.png] [--no-cache] [--params NAME] [--betam B]\n"
    "  The skin colour lookup table (MODEL.md section 5): N×N linear sRGB, column u = cbrt(Cm/0.5),\n"
    "  row v = cbrt(Chd/0.32), texel centres (k+0.5)/N, the set's betam (0.61) and Che (0.25·Chd).\n"
    "  --params NAME optical set: " SKIN_MODEL_NAMES " (docs/SKIN.md)\n"
    "  --betam B   the table at melanin blend B (0-1) instead of the set's: one slice of the\n"
    "              third axis `unmix --betam-slices` uses (cached under its own key)\n"
    "  --size N    table side, 2-1024 (default " "%d" ", chosen in docs/SKIN.md)\n"
    "  --out L.exr OpenEXR map file, channels R, G, B (FLOAT)\n"
    "  --png L.png sRGB preview with labelled axes\n"
    "  --no-cache  build with the solver, neither reading nor writing the cache\n"
    "  Tables are cached in $BLUSH_CACHE_DIR, else $XDG_CACHE_HOME/blush, else ~/.cache/blush.\n";

int cli_lut_main(int argc, char **argv)
{
    if (cli_wants_help(argc, argv)) {
        printf(LUT_USAGE, SKIN_LUT_DEFAULT_SIZE);
        return CLI_OK;
    }
    long size = SKIN_LUT_DEFAULT_SIZE;
    const char *out = NULL, *png = NULL;
    int nocache = 0;
    double betam = NAN;
    const skin_model *set = skin_model_default();
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        if (!strcmp(a, "--betam")) {
            if (need_value("lut", argc, argv, i)) return CLI_USAGE;
            if (cli_parse_float(argv[++i], 0, 1, &betam) < 0)
                return cli_usage_error("lut", "--betam: \"%s\" is not a number in 0-1", argv[i]);
        } else if (!strcmp(a, "--params")) {
            if (need_value("lut", argc, argv, i)) return CLI_USAGE;
            if (!(set = skin_model_find(argv[++i])))
                return cli_usage_error("lut", "--params: unknown set \"%s\" (" SKIN_MODEL_NAMES ")",
                                       argv[i]);
        } else if (!strcmp(a, "--size")) {
            if (need_value("lut", argc, argv, i)) return CLI_USAGE;
            if (cli_parse_int(argv[++i], 2, SKIN_LUT_MAX_SIZE, &size) < 0)
                return cli_usage_error("lut", "--size: \"%s\" is not an integer in 2-%d", argv[i], SKIN_LUT_MAX_SIZE);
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
    if (cli_check_out_ext("lut", "--out", out, ".exr", "an OpenEXR map") ||
        cli_check_out_ext("lut", "--png", png, ".png", "an sRGB PNG"))
        return CLI_USAGE;
    rig_error err;
    skin_lut *lut = NULL;
    int from_cache = 0, rc;
    /* A slice: the set with another βm (the key hashes βm, so it caches apart). */
    skin_model slice;
    if (!isnan(betam)) {
        slice = *set;
        slice.betam = betam;
        set = &slice;
    }
    double t0 = cli_now();
    if (nocache) {
        rc = skin_lut_build_model(set, (int)size, cli_pool(), &lut, &err);
    } else {
        rc = skin_lut_cached_model(set, (int)size, cli_pool(), &lut, &from_cache, &err);
    }
    if (rc < 0) {
        cli_error("lut: %s", err.msg);
        return CLI_FAIL;
    }
    double t1 = cli_now();
    if (skin_lut_write_exr(lut, out, &err) < 0 || (png && skin_lut_write_png(lut, png, &err) < 0)) {
        cli_error("lut: %s", err.msg);
        skin_lut_free(lut);
        return CLI_FAIL;
    }
    fprintf(stderr, "blush lut: %ldx%ld table (%s, βm %.3g) %s in %.2f s, wrote %s%s%s\n", size, size, set->name,
            set->betam, from_cache ? "read from cache" : "built", t1 - t0, out, png ? " and " : "", png ? png : "");
    skin_lut_free(lut);
    return CLI_OK;
}

/* Seconds of unmix work per pixel on two cores (blush bench unmix), for
 * the progress line's spans: an albedo pixel, a photo pixel with shading
 * (most background pixels are off the table and take the CIEDE2000
 * steps), and the whole calibration. */
#define UNMIX_COST_ALBEDO 5e-7
#define UNMIX_COST_PHOTO 5e-6
#define UNMIX_COST_CALIBRATION 0.4

static const char UNMIX_USAGE[] =
    "usage: blush unmix PHOTO.png|PHOTO.jpg|PHOTO.exr --out MAPS.exr [--lut-size N] [--params NAME]\n"
    "                   [--calibrate auto|off] [--gains R,G,B] [--exposure X] [--shading|--no-shading]\n"
    "                   [--blur R] [--mask-de X] [--regions FILE] [--chart] [--residual] [--json] [--quiet]\n"
    "                   [--betam-slices K [--betam-smooth R]]\n"
    "  Colour to chromophores: inverts the skin LUT per pixel (a start from rows of the table, then\n"
    "  Gauss-Newton steps in CIELAB and on CIEDE2000 itself). PHOTO is a linear-RGB EXR (channels\n"
    "  R, G, B) or an 8-bit sRGB PNG or JPEG (decoded to linear). Writes channels melanin (Cm),\n"
    "  hemoglobin (Chd), mask (1 on fitted skin), shading (with --shading) and with --residual the\n"
    "  fit's CIEDE2000 residual. Colours the table cannot reach are projected to the closest\n"
    "  reachable one and counted (residual above %.1f ΔE2000).\n"
    "  --calibrate auto  fit white-balance gains and exposure over skin pixels, robustly (default for\n"
    "                    PNG/JPEG; off for EXR, which is taken as calibrated albedo)\n"
    "  --chart           find an X-Rite ColorChecker 24 in the photo, fit a 3x3 correction to linear\n"
    "                    sRGB from its patches, apply it first and report its residual (implies\n"
    "                    --calibrate off unless --calibrate auto is given); no chart is an error\n"
    "  --gains R,G,B     divide the photo by these gains (implies --calibrate off)\n"
    "  --exposure X      divide the photo by X (implies --calibrate off)\n"
    "  --shading         fit a per-pixel shading scale with (Cm, Chd) (default for PNG/JPEG)\n"
    "  --blur R          box-blur radius before fitting (default 1 for PNG/JPEG, 0 for EXR)\n"
    "  --mask-de X       residual above which a pixel leaves the skin mask (default %.1f)\n"
    "  --regions FILE    report statistics over hand-placed regions (docs/SKIN.md, \"Photographs\")\n"
    "  --params NAME     optical set of the table: " SKIN_MODEL_NAMES "\n"
    "  --lut-size N      table side (default %d)\n"
    "  --betam-slices K  also solve the melanin blend βm per pixel: K tables at βm 0..1 (2-9), the\n"
    "                    fit repeated at each with the first fit's calibration, and per pixel the\n"
    "                    slice whose residual, box-averaged over the neighbourhood, is least (the\n"
    "                    smoothness prior); writes a betam channel (docs/SKIN.md)\n"
    "  --betam-smooth R  that neighbourhood's radius in pixels (default 4; 0: per pixel)\n"
    "  --json            the report as one JSON object on stdout\n"
    "  --quiet           no progress line on the terminal\n";

/* βm per pixel (--betam-slices): K tables at βm = q/(K-1); the photo is
 * fitted again at each with the first fit's gains and exposure (so the
 * slices see the same light), and each pixel takes the slice whose
 * residual, box-averaged over a (2R+1)² neighbourhood, is least. The
 * average is the prior that keeps βm smooth: a slice wins a region, not
 * a pixel, so noise does not make βm flicker, and βm changes only where
 * the evidence over a neighbourhood changes. Cm, Chd, shading and the
 * residual are the winning slice's; the mask stays the first fit's. */
#define BETAM_SLICES_MAX 9

/* Box average of a w×h image in place, radius r, edges by the pixels present. */
static int box_average(float *img, int w, int h, int r)
{
    if (r <= 0) return 0;
    double *row = malloc(sizeof(double) * (size_t)(w > h ? w : h) + sizeof(double));
    float *tmp = malloc(sizeof(float) * (size_t)(w > h ? w : h));
    if (!row || !tmp) {
        free(row);
        free(tmp);
        return -1;
    }
    for (int pass = 0; pass < 2; pass++) {
        int n = pass ? h : w, lines = pass ? w : h;
        for (int l = 0; l < lines; l++) {
            /* prefix sums along the line */
            row[0] = 0;
            for (int i = 0; i < n; i++) {
                size_t k = pass ? (size_t)i * w + l : (size_t)l * w + i;
                row[i + 1] = row[i] + img[k];
            }
            for (int i = 0; i < n; i++) {
                int a = i - r < 0 ? 0 : i - r, b = i + r + 1 > n ? n : i + r + 1;
                tmp[i] = (float)((row[b] - row[a]) / (b - a));
            }
            for (int i = 0; i < n; i++) img[pass ? (size_t)i * w + l : (size_t)l * w + i] = tmp[i];
        }
    }
    free(row);
    free(tmp);
    return 0;
}

static int unmix_betam(const skin_model *set, int size, const float *rgb, int w, int h,
                       const skin_unmix_photo_opts *po, skin_unmix_photo_out *out, int k, int smooth,
                       float **betam_out, rig_error *err)
{
    size_t n = (size_t)w * (size_t)h;
    float *betam = malloc(sizeof(float) * n), *best = malloc(sizeof(float) * n);
    float *buf = malloc(sizeof(float) * n * 6);
    skin_model *ms = malloc(sizeof(skin_model) * (size_t)k);
    int rc = 0;
    if (!betam || !best || !buf || !ms) {
        rc = rig_error_set(err, RIG_ENOMEM, "unmix --betam-slices: out of memory");
        goto done;
    }
    skin_unmix_photo_opts o = *po;
    o.calibrate = 0;
    for (int c = 0; c < 3; c++) o.gains[c] = out->gains[c];
    o.exposure = out->exposure;
    o.progress = NULL;
    for (int q = 0; q < k && rc == 0; q++) {
        ms[q] = *set;
        ms[q].betam = (double)q / (k - 1);
        skin_lut *lut = NULL;
        if ((rc = skin_lut_cached_model(&ms[q], size, cli_pool(), &lut, NULL, err)) < 0) break;
        skin_unmix_photo_out so = { buf, buf + n, buf + 2 * n, buf + 3 * n, buf + 4 * n, { 0, 0, 0 }, 0, 0, 0, 0 };
        rc = skin_unmix_photo(lut, rgb, w, h, cli_pool(), &o, &so, err);
        skin_lut_free(lut);
        if (rc < 0) break;
        float *cost = buf + 5 * n;
        memcpy(cost, so.residual, sizeof(float) * n);
        if (box_average(cost, w, h, smooth) < 0) {
            rc = rig_error_set(err, RIG_ENOMEM, "unmix --betam-slices: out of memory");
            break;
        }
        for (size_t i = 0; i < n; i++)
            if (q == 0 || cost[i] < best[i]) {
                best[i] = cost[i];
                betam[i] = (float)ms[q].betam;
                out->cm[i] = so.cm[i];
                out->chd[i] = so.chd[i];
                out->residual[i] = so.residual[i];
                out->shading[i] = so.shading[i];
            }
    }
done:
    free(best);
    free(buf);
    free(ms);
    if (rc < 0) {
        free(betam);
        return rc;
    }
    *betam_out = betam;
    return 0;
}

/* Hand-placed regions of a portrait: one per line, "NAME ellipse CX CY RX
 * RY" or "NAME rect X0 Y0 X1 Y1" (pixels, inclusive-exclusive), '#'
 * comments. "face" is the face, "exclude" rectangles are cut out of it
 * (eyes, brows, mouth); "forehead", "lips", "cheeks" are sampled for
 * medians. Up to 32 lines. */
#define REGIONS_MAX 32
typedef struct region {
    char name[16];
    int ellipse;
    double a, b, c, d;
} region;

static int read_regions(const char *path, region *r, int *nr, char *e, size_t elen)
{
    *nr = 0;
    FILE *f = fopen(path, "r");
    if (!f) {
        snprintf(e, elen, "%s: cannot open", path);
        return -1;
    }
    char line[256];
    int lineno = 0, rc = 0;
    while (fgets(line, sizeof line, f)) {
        lineno++;
        char *hash = strchr(line, '#');
        if (hash) *hash = 0;
        char name[16], kind[16];
        double v[4];
        int k = sscanf(line, "%15s %15s %lf %lf %lf %lf", name, kind, &v[0], &v[1], &v[2], &v[3]);
        if (k <= 0) continue;
        if (k != 6 || (strcmp(kind, "rect") && strcmp(kind, "ellipse"))) {
            snprintf(e, elen, "%s: line %d: expected NAME rect|ellipse A B C D", path, lineno);
            rc = -1;
            break;
        }
        if (*nr >= REGIONS_MAX) {
            snprintf(e, elen, "%s: more than %d regions", path, REGIONS_MAX);
            rc = -1;
            break;
        }
        region *q = &r[(*nr)++];
        snprintf(q->name, sizeof q->name, "%s", name);
        q->ellipse = !strcmp(kind, "ellipse");
        q->a = v[0]; q->b = v[1]; q->c = v[2]; q->d = v[3];
    }
    fclose(f);
    return rc;
}

static int in_region(const region *q, int x, int y)
{
    double px = x + 0.5, py = y + 0.5;
    if (q->ellipse) {
        double dx = (px - q->a) / q->c, dy = (py - q->b) / q->d;
        return dx * dx + dy * dy <= 1;
    }
    return px >= q->a && px < q->c && py >= q->b && py < q->d;
}

static int cmp_float(const void *a, const void *b)
{
    float x = *(const float *)a, y = *(const float *)b;
    return x < y ? -1 : x > y;
}

/* Median of src over the pixels of every region named `name` (and, for
 * "face", outside the exclusions); NAN when there are none. */
static double region_median(const region *r, int nr, const char *name, int w, int h, const float *src,
                            float *scratch, size_t *count)
{
    size_t m = 0;
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++) {
            int in = 0, out = 0;
            for (int i = 0; i < nr; i++) {
                if (!strcmp(r[i].name, name) && in_region(&r[i], x, y)) in = 1;
                if (!strcmp(name, "face") && !strcmp(r[i].name, "exclude") && in_region(&r[i], x, y)) out = 1;
            }
            if (in && !out) scratch[m++] = src[(size_t)y * w + x];
        }
    if (count) *count = m;
    if (!m) return NAN;
    qsort(scratch, m, sizeof *scratch, cmp_float);
    return m % 2 ? scratch[m / 2] : 0.5 * (scratch[m / 2 - 1] + scratch[m / 2]);
}

static void json_num(const char *key, double v, int comma)
{
    if (isfinite(v)) printf("\"%s\":%.6g%s", key, v, comma ? "," : "");
    else printf("\"%s\":null%s", key, comma ? "," : "");
}

/* --chart: finds the ColorChecker, applies its 3x3 correction to rgb in
 * place and measures the fit over the patches it used: mean/max CIEDE2000
 * of corrected against reference, and the mean before correction. */
static int unmix_chart(const char *in, float *rgb, int w, int h, cv_chart *c, double *mean, double *max,
                       double *before, rig_error *err)
{
    char e[512];
    int rc = cv_chart_fit(rgb, w, h, c, e, sizeof e);
    if (rc < 0)
        return rig_error_set(err, rc == CV_CHART_NOT_FOUND ? RIG_ENOTFOUND : RIG_EINTERNAL, "%s: %s%s", in, e,
                             rc == CV_CHART_NOT_FOUND ? " (--chart needs the whole chart in view, unoccluded)" : "");
    if (c->nused < 6)
        return rig_error_set(err, RIG_ERANGE, "%s: chart: only %d of %d patches unclipped, too few to fit", in,
                             c->nused, CV_CHART_PATCHES);
    double s = 0, s0 = 0, mx = 0;
    for (int i = 0; i < CV_CHART_PATCHES; i++) {
        if (!c->used[i]) continue;
        float a[3], b[3], m[3];
        for (int k = 0; k < 3; k++) {
            a[k] = (float)c->corrected[i][k];
            b[k] = (float)c->reference[i][k];
            m[k] = (float)c->measured[i][k];
        }
        double d = skin_delta_e_rgb(a, b);
        s += d;
        s0 += skin_delta_e_rgb(m, b);
        if (d > mx) mx = d;
    }
    *mean = s / c->nused;
    *max = mx;
    *before = s0 / c->nused;
    size_t n = (size_t)w * (size_t)h;
    for (size_t p = 0; p < n; p++) {
        float *q = rgb + 3 * p;
        double r = q[0], g = q[1], b = q[2];
        for (int k = 0; k < 3; k++) q[k] = (float)(r * c->ccm[k] + g * c->ccm[3 + k] + b * c->ccm[6 + k]);
    }
    return 0;
}

int cli_unmix_main(int argc, char **argv)
{
    if (cli_wants_help(argc, argv)) {
        printf(UNMIX_USAGE, SKIN_UNMIX_GAMUT_DE, SKIN_PHOTO_MASK_DE, SKIN_LUT_DEFAULT_SIZE);
        return CLI_OK;
    }
    const char *in = NULL, *out = NULL, *regions = NULL;
    const skin_model *set = NULL;
    long size = SKIN_LUT_DEFAULT_SIZE, blur = -1;
    int want_res = 0, json = 0, calibrate = -1, shading = -1, want_chart = 0;
    long bslices = 0, bsmooth = 4;
    double gains[3] = { 0, 0, 0 }, exposure = 0, mask_de = 0;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        if (!strcmp(a, "--out")) {
            if (need_value("unmix", argc, argv, i)) return CLI_USAGE;
            out = argv[++i];
        } else if (!strcmp(a, "--lut-size")) {
            if (need_value("unmix", argc, argv, i)) return CLI_USAGE;
            if (cli_parse_int(argv[++i], 2, SKIN_LUT_MAX_SIZE, &size) < 0)
                return cli_usage_error("unmix", "--lut-size: \"%s\" is not an integer in 2-%d", argv[i],
                                       SKIN_LUT_MAX_SIZE);
        } else if (!strcmp(a, "--params")) {
            if (need_value("unmix", argc, argv, i)) return CLI_USAGE;
            if (!(set = skin_model_find(argv[++i])))
                return cli_usage_error("unmix", "--params: unknown set \"%s\" (" SKIN_MODEL_NAMES ")", argv[i]);
        } else if (!strcmp(a, "--calibrate")) {
            if (need_value("unmix", argc, argv, i)) return CLI_USAGE;
            const char *v = argv[++i];
            if (!strcmp(v, "auto")) calibrate = 1;
            else if (!strcmp(v, "off")) calibrate = 0;
            else return cli_usage_error("unmix", "--calibrate: \"%s\" is not auto or off", v);
        } else if (!strcmp(a, "--gains")) {
            if (need_value("unmix", argc, argv, i)) return CLI_USAGE;
            const char *v = argv[++i];
            char tail;
            if (sscanf(v, "%lf,%lf,%lf%c", &gains[0], &gains[1], &gains[2], &tail) != 3 ||
                !(gains[0] > 0 && gains[1] > 0 && gains[2] > 0) || !isfinite(gains[0] + gains[1] + gains[2]))
                return cli_usage_error("unmix", "--gains: \"%s\" is not three positive numbers R,G,B", v);
            calibrate = 0;
        } else if (!strcmp(a, "--exposure")) {
            if (need_value("unmix", argc, argv, i)) return CLI_USAGE;
            if (cli_parse_float(argv[++i], 1e-6, 1e6, &exposure) < 0)
                return cli_usage_error("unmix", "--exposure: \"%s\" is not a number in 1e-6-1e6", argv[i]);
            calibrate = 0;
        } else if (!strcmp(a, "--shading")) {
            shading = 1;
        } else if (!strcmp(a, "--no-shading")) {
            shading = 0;
        } else if (!strcmp(a, "--blur")) {
            if (need_value("unmix", argc, argv, i)) return CLI_USAGE;
            if (cli_parse_int(argv[++i], 0, 8, &blur) < 0)
                return cli_usage_error("unmix", "--blur: \"%s\" is not an integer in 0-8", argv[i]);
        } else if (!strcmp(a, "--mask-de")) {
            if (need_value("unmix", argc, argv, i)) return CLI_USAGE;
            if (cli_parse_float(argv[++i], 0.1, 100, &mask_de) < 0)
                return cli_usage_error("unmix", "--mask-de: \"%s\" is not a number in 0.1-100", argv[i]);
        } else if (!strcmp(a, "--regions")) {
            if (need_value("unmix", argc, argv, i)) return CLI_USAGE;
            regions = argv[++i];
        } else if (!strcmp(a, "--chart")) {
            want_chart = 1;
        } else if (!strcmp(a, "--residual")) {
            want_res = 1;
        } else if (!strcmp(a, "--betam-slices")) {
            if (need_value("unmix", argc, argv, i)) return CLI_USAGE;
            if (cli_parse_int(argv[++i], 2, BETAM_SLICES_MAX, &bslices) < 0)
                return cli_usage_error("unmix", "--betam-slices: \"%s\" is not an integer in 2-%d", argv[i],
                                       BETAM_SLICES_MAX);
        } else if (!strcmp(a, "--betam-smooth")) {
            if (need_value("unmix", argc, argv, i)) return CLI_USAGE;
            if (cli_parse_int(argv[++i], 0, 64, &bsmooth) < 0)
                return cli_usage_error("unmix", "--betam-smooth: \"%s\" is not an integer in 0-64", argv[i]);
        } else if (!strcmp(a, "--json")) {
            json = 1;
        } else if (!strcmp(a, "--quiet")) {
            cli_progress_quiet();
        } else if (a[0] == '-' && a[1]) {
            return cli_usage_error("unmix", "unknown option \"%s\"", a);
        } else if (!in) {
            in = a;
        } else {
            return cli_usage_error("unmix", "one input photograph only (got \"%s\" and \"%s\")", in, a);
        }
    }
    if (!in || !out) return cli_usage_error("unmix", "an input photograph and --out are required");
    if (cli_check_out_ext("unmix", "--out", out, ".exr", "an OpenEXR map")) return CLI_USAGE;
    if (calibrate == 1 && (gains[0] > 0 || exposure > 0))
        return cli_usage_error("unmix", "--calibrate auto and --gains/--exposure exclude each other");
    if (want_chart && (gains[0] > 0 || exposure > 0))
        return cli_usage_error("unmix", "--chart and --gains/--exposure exclude each other (the chart sets both)");
    /* The chart's correction already white-balances and exposes the photo. */
    if (want_chart && calibrate < 0) calibrate = 0;
    /* A photo is lit and white-balanced by a camera; an EXR is taken as
     * calibrated albedo (the paper's cross-polarised capture). */
    int photo = !skin_path_has_ext(in, ".exr");
    skin_unmix_photo_opts po = { calibrate >= 0 ? calibrate : photo, shading >= 0 ? shading : photo,
                                blur >= 0 ? (int)blur : photo, { gains[0], gains[1], gains[2] }, exposure, mask_de,
                                cli_progress_cb, NULL };
    region reg[REGIONS_MAX];
    int nreg = 0;
    char emsg[512];
    if (regions && read_regions(regions, reg, &nreg, emsg, sizeof emsg) < 0) {
        cli_error("unmix: %s", emsg);
        return CLI_FAIL;
    }
    rig_error err;
    float *rgb = NULL, *buf = NULL, *betam = NULL;
    skin_lut *lut = NULL;
    int w = 0, h = 0, rc = CLI_FAIL, from_cache = 0;
    /* Progress over the whole job: reading, the table, the fit (the
     * library reports its calibration steps and per-pixel blocks), the
     * EXR's chunks. The fit's share by its measured cost per pixel. */
    cli_progress prog;
    cli_progress_begin(&prog, "unmix");
    po.progress_ctx = &prog;
    double t_read0 = cli_now();
    if (skin_read_rgb_image(in, &rgb, &w, &h, &err) < 0) goto fail;
    cv_chart chart;
    double chart_mean = 0, chart_max = 0, chart_before = 0;
    if (want_chart && unmix_chart(in, rgb, w, h, &chart, &chart_mean, &chart_max, &chart_before, &err) < 0) goto fail;
    double t_lut0 = cli_now();
    if (skin_lut_cached_model(set, (int)size, cli_pool(), &lut, &from_cache, &err) < 0) goto fail;
    size_t n = (size_t)w * (size_t)h;
    int nout = 3 + (po.shading ? 1 : 0) + (want_res ? 1 : 0);
    double c_fit = (double)n * (po.shading ? UNMIX_COST_PHOTO : UNMIX_COST_ALBEDO) +
                   (po.calibrate ? UNMIX_COST_CALIBRATION : 0);
    double c_write = (double)n * nout * CLI_COST_EXR_CHANNEL, f_fit = c_fit / (c_fit + c_write);
    buf = malloc(sizeof(float) * n * 6);
    if (!buf) {
        rig_error_set(&err, RIG_ENOMEM, "%s: out of memory", in);
        goto fail;
    }
    skin_unmix_photo_out po_out = { buf, buf + n, buf + 2 * n, buf + 3 * n, buf + 4 * n, { 0, 0, 0 }, 0, 0, 0, 0 };
    float *scratch = buf + 5 * n;
    double t0 = cli_now();
    cli_progress_span(&prog, 0, f_fit);
    int urc = skin_unmix_photo(lut, rgb, w, h, cli_pool(), &po, &po_out, &err);
    if (urc < 0) goto fail;
    if (bslices && unmix_betam(set ? set : skin_model_default(), (int)size, rgb, w, h, &po, &po_out, (int)bslices,
                               (int)bsmooth, &betam, &err) < 0)
        goto fail;
    double t1 = cli_now();
    rig_exr_channel ch[6] = { { "hemoglobin", po_out.chd }, { "melanin", po_out.cm }, { "mask", po_out.mask } };
    int nch = 3;
    if (betam) ch[nch++] = (rig_exr_channel){ "betam", betam };
    if (po.shading) ch[nch++] = (rig_exr_channel){ "shading", po_out.shading };
    if (want_res) ch[nch++] = (rig_exr_channel){ "residual", po_out.residual };
    cli_progress_span(&prog, f_fit, 1);
    if (rig_exr_write_progress(out, w, h, ch, nch, 0, cli_progress_cb, &prog, &err) < 0) goto fail;
    cli_progress_end(&prog);
    double t2 = cli_now();
    size_t oog = 0;
    double sum = 0, mx = 0;
    for (size_t i = 0; i < n; i++) {
        double r = po_out.residual[i];
        oog += r > SKIN_UNMIX_GAMUT_DE;
        sum += r;
        if (r > mx) mx = r;
    }
    /* Region statistics. */
    size_t face_n = 0, face_within = 0, face_mask = 0;
    double face_cm = NAN, fh_chd = NAN, lips_chd = NAN, cheek_chd = NAN, fh_cm = NAN, face_betam = NAN;
    if (nreg) {
        for (int y = 0; y < h; y++)
            for (int x = 0; x < w; x++) {
                int inf = 0, ex = 0;
                for (int i = 0; i < nreg; i++) {
                    if (!strcmp(reg[i].name, "face") && in_region(&reg[i], x, y)) inf = 1;
                    if (!strcmp(reg[i].name, "exclude") && in_region(&reg[i], x, y)) ex = 1;
                }
                if (!inf || ex) continue;
                size_t k = (size_t)y * w + x;
                face_n++;
                face_within += po_out.residual[k] <= SKIN_UNMIX_GAMUT_DE;
                face_mask += po_out.mask[k] > 0.5f;
            }
        face_cm = region_median(reg, nreg, "face", w, h, po_out.cm, scratch, NULL);
        fh_cm = region_median(reg, nreg, "forehead", w, h, po_out.cm, scratch, NULL);
        fh_chd = region_median(reg, nreg, "forehead", w, h, po_out.chd, scratch, NULL);
        lips_chd = region_median(reg, nreg, "lips", w, h, po_out.chd, scratch, NULL);
        cheek_chd = region_median(reg, nreg, "cheeks", w, h, po_out.chd, scratch, NULL);
        if (betam) face_betam = region_median(reg, nreg, "face", w, h, betam, scratch, NULL);
    }
    double ffrac = face_n ? (double)face_within / (double)face_n : NAN;
    if (json) {
        printf("{\"input\":\"%s\",\"width\":%d,\"height\":%d,\"pixels\":%zu,\"out_of_gamut\":%zu,", in, w, h, n, oog);
        json_num("gamut_threshold_de2000", SKIN_UNMIX_GAMUT_DE, 1);
        json_num("mean_residual_de2000", n ? sum / (double)n : 0, 1);
        json_num("max_residual_de2000", mx, 1);
        printf("\"params\":\"%s\",\"calibrate\":%s,\"shading\":%s,\"blur\":%d,\"gains\":[%.6g,%.6g,%.6g],",
               lut->model ? lut->model->name : "?", po.calibrate ? "true" : "false", po.shading ? "true" : "false",
               po.blur, po_out.gains[0], po_out.gains[1], po_out.gains[2]);
        json_num("exposure", po_out.exposure, 1);
        printf("\"calibration_samples\":%zu,\"mask_pixels\":%zu,\"mask_within_1de\":%zu,", po_out.calibration_samples,
               po_out.skin_pixels, po_out.within);
        if (nreg) {
            printf("\"face_pixels\":%zu,\"face_in_mask\":%zu,", face_n, face_mask);
            json_num("face_fraction_within_1de", ffrac, 1);
            json_num("face_median_melanin", face_cm, 1);
            json_num("forehead_median_melanin", fh_cm, 1);
            json_num("forehead_median_hemoglobin", fh_chd, 1);
            json_num("cheeks_median_hemoglobin", cheek_chd, 1);
            json_num("lips_median_hemoglobin", lips_chd, 1);
            json_num("lips_over_forehead_hemoglobin", lips_chd / fh_chd, 1);
            if (betam) json_num("face_median_betam", face_betam, 1);
        }
        printf("\"betam_slices\":%ld,", bslices);
        if (want_chart) {
            printf("\"chart\":{\"found\":true,\"patches\":%d,\"patches_used\":%d,", CV_CHART_PATCHES, chart.nused);
            json_num("mean_de2000", chart_mean, 1);
            json_num("max_de2000", chart_max, 1);
            json_num("uncorrected_mean_de2000", chart_before, 1);
            printf("\"ccm\":[");
            for (int k = 0; k < 9; k++) printf("%.6g%s", chart.ccm[k], k < 8 ? "," : "],");
            printf("\"corners\":[");
            for (int k = 0; k < 8; k++) printf("%.1f%s", chart.corners[k], k < 7 ? "," : "]},");
        } else {
            printf("\"chart\":null,");
        }
        printf("\"lut_size\":%ld,\"lut_from_cache\":%s,\"seconds\":%.3f,\"read_seconds\":%.3f,"
               "\"lut_seconds\":%.3f,\"write_seconds\":%.3f}\n",
               size, from_cache ? "true" : "false", t1 - t0, t_lut0 - t_read0, t0 - t_lut0, t2 - t1);
    } else {
        printf("unmix %s (%dx%d) -> %s  [set %s]\n", in, w, h, out, lut->model ? lut->model->name : "?");
        printf("  calibration       %s: gains R %.4f G %.4f B %.4f, exposure %.4f%s\n",
               po.calibrate ? "auto" : want_chart ? "chart (no gain fit)" : "given", po_out.gains[0], po_out.gains[1], po_out.gains[2], po_out.exposure,
               po.shading ? ", per-pixel shading" : "");
        if (want_chart)
            printf("  chart             ColorChecker 24 at (%.0f,%.0f)-(%.0f,%.0f), %d of %d patches fitted; corrected"
                   " ΔE2000 mean %.3f max %.3f (uncorrected mean %.3f)\n", chart.corners[0], chart.corners[1],
                   chart.corners[4], chart.corners[5], chart.nused, CV_CHART_PATCHES, chart_mean, chart_max,
                   chart_before);
        printf("  pixels            %zu\n", n);
        printf("  out of gamut      %zu (%.2f %%; residual > %.1f CIEDE2000, projected to the closest reachable colour)\n",
               oog, n ? 100.0 * (double)oog / (double)n : 0.0, SKIN_UNMIX_GAMUT_DE);
        printf("  residual ΔE2000   mean %.3f  max %.3f\n", n ? sum / (double)n : 0, mx);
        printf("  skin mask         %zu pixels, %zu of them within %.1f ΔE2000\n", po_out.skin_pixels, po_out.within,
               SKIN_UNMIX_GAMUT_DE);
        if (nreg) {
            printf("  face (regions)    %zu pixels, %.1f %% within %.1f ΔE2000, %zu in the mask\n", face_n,
                   100 * ffrac, SKIN_UNMIX_GAMUT_DE, face_mask);
            printf("  medians           face Cm %.4f; forehead Cm %.4f Chd %.4f; cheeks Chd %.4f; lips Chd %.4f"
                   " (lips/forehead %.2f)\n", face_cm, fh_cm, fh_chd, cheek_chd, lips_chd, lips_chd / fh_chd);
        }
        if (betam) {
            printf("  βm per pixel      %ld slices, smoothed over radius %ld", bslices, bsmooth);
            if (nreg) printf("; face median %.3f", face_betam);
            printf("\n");
        }
        printf("  table             %ldx%ld, %s in %.2f s\n", size, size, from_cache ? "read from the cache" : "built",
               t0 - t_lut0);
        printf("  time              unmix %.2f s (%s), reading %.2f s, writing %.2f s\n", t1 - t0,
               po.calibrate ? "calibration and per-pixel fit" : "per-pixel fit", t_lut0 - t_read0, t2 - t1);
    }
    rc = CLI_OK;
    goto done;
fail:
    if (prog.shown) fputc('\n', stderr); /* the error on a line of its own */
    cli_error("unmix: %s", err.msg);
done:
    free(rgb);
    free(buf);
    free(betam);
    skin_lut_free(lut);
    return rc;
}
