/* Colour to chromophores: inverting the albedo LUT.
 *
 * The table maps the unit square (u, v) = (cbrt(Cm/0.5), cbrt(Chd/0.32))
 * onto a surface in colour space. Under a dark epidermis the whole Chd axis
 * moves the colour by well under 1 ΔE while Cm moves it by tens, so a plain
 * nearest-sample start cannot place Chd. Instead, along each of a set of
 * rows of constant Chd, lightness falls strictly with melanin (melanin
 * absorbs at every wavelength), so the row's best Cm follows from inverting
 * L* by bisection; the rows' chroma misfits then rank Chd. The best two
 * rows seed damped Gauss-Newton (Levenberg-Marquardt) steps on the bilinear
 * table itself, constrained to the square, minimising the CIELAB distance,
 * and a final Nelder-Mead on CIEDE2000 (the reported metric). A colour the table cannot reach ends at
 * the closest reachable one; its ΔE2000 residual is reported and pixels
 * above SKIN_UNMIX_GAMUT_DE are counted. Because refinement runs on the same
 * bilinear table that `skin_albedo_eval` samples, maps → albedo → unmix
 * returns the maps wherever the table is one-to-one.
 *
 * The search box is the texel-centre square [0.5/N, 1 - 0.5/N]²: outside it
 * the clamping sampler is flat, so a start there would see no gradient, and
 * every value in such a band gives the same colour. An answer on the box's
 * edge is therefore reported as the middle of its clamp band (in Cm or Chd),
 * which halves the worst error there: with N = 96 the top band of each axis
 * is 1.55 % of its range and the error at most 0.78 %. */
#include "skin_internal.h"

#include <math.h>
#include <png.h>
#include <stdio.h>
#include <turbojpeg.h>
#include <stdlib.h>
#include <string.h>

/* Start search: ROWS rows of constant Chd, SAMPLES along Cm in each. */
#define UNMIX_ROWS 64
#define UNMIX_SAMPLES 128
#define UNMIX_ITERS 60

typedef struct unmix_ctx {
    const skin_lut *lut;
    double lo, hi; /* texel-centre box */
    double white[3];
    double grid_lab[UNMIX_ROWS][UNMIX_SAMPLES][3];
    const float *rgb;
    float *cm, *chd, *res, *shading; /* shading non-NULL: fit a per-pixel scale too */
    size_t n;
    /* per chunk stats, merged after */
    size_t *oog;
    double *maxres, *sumres;
    int chunk;
} unmix_ctx;

/* Table colour at (u, v) in CIELAB; with ty > 0 scaled first to luminance
 * ty (the shading fit: the scale that matches the pixel's luminance). */
static void lab_at(const unmix_ctx *c, double ty, double u, double v, double lab[3])
{
    float rgb[3];
    double r[3], xyz[3];
    /* Sample in (u, v) directly: same as skin_lut_sample after its cbrt. */
    float cm = (float)(SKIN_CM_MAX * u * u * u), chd = (float)(SKIN_CHD_MAX * v * v * v);
    skin_lut_sample(c->lut, cm, chd, rgb);
    for (int k = 0; k < 3; k++) r[k] = rgb[k];
    skin_linear_srgb_to_xyz(r, xyz);
    if (ty > 0 && xyz[1] > 1e-9) {
        double k = ty / xyz[1];
        for (int q = 0; q < 3; q++) xyz[q] *= k;
    }
    skin_xyz_to_lab(xyz, c->white, lab);
}

static double dist2(const double a[3], const double b[3])
{
    double d0 = a[0] - b[0], d1 = a[1] - b[1], d2 = a[2] - b[2];
    return d0 * d0 + d1 * d1 + d2 * d2;
}

static double clampbox(const unmix_ctx *c, double x) { return x < c->lo ? c->lo : x > c->hi ? c->hi : x; }

/* Parameter for a table coordinate, the clamp band's middle at the edges. */
static double param_of(const unmix_ctx *c, double u, double max)
{
    const double eps = 1e-6;
    if (u <= c->lo + eps) return 0.5 * max * c->lo * c->lo * c->lo;
    if (u >= c->hi - eps) return 0.5 * max * (c->hi * c->hi * c->hi + 1.0);
    return max * u * u * u;
}

/* Levenberg-Marquardt from (u, v); returns the final squared distance. */
static double refine(const unmix_ctx *c, double ty, const double target[3], double *pu, double *pv)
{
    double u = *pu, v = *pv, lab[3], lam = 1e-3;
    lab_at(c, ty, u, v, lab);
    double cost = dist2(lab, target);
    /* Central differences narrower than one texel (1/N) but far above
     * float rounding. */
    const double h = 0.25 / c->lut->size;
    for (int it = 0; it < UNMIX_ITERS && cost > 1e-12; it++) {
        double lu0[3], lu1[3], lv0[3], lv1[3], ju[3], jv[3];
        double ua = clampbox(c, u - h), ub = clampbox(c, u + h), va = clampbox(c, v - h), vb = clampbox(c, v + h);
        lab_at(c, ty, ua, v, lu0);
        lab_at(c, ty, ub, v, lu1);
        lab_at(c, ty, u, va, lv0);
        lab_at(c, ty, u, vb, lv1);
        for (int k = 0; k < 3; k++) {
            ju[k] = (lu1[k] - lu0[k]) / (ub - ua);
            jv[k] = (lv1[k] - lv0[k]) / (vb - va);
        }
        double a = 0, b = 0, d = 0, gu = 0, gv = 0;
        for (int k = 0; k < 3; k++) {
            double r = lab[k] - target[k];
            a += ju[k] * ju[k];
            b += ju[k] * jv[k];
            d += jv[k] * jv[k];
            gu += ju[k] * r;
            gv += jv[k] * r;
        }
        int accepted = 0;
        for (int tries = 0; tries < 8 && !accepted; tries++) {
            double a2 = a + lam * (a + 1e-9), d2 = d + lam * (d + 1e-9), det = a2 * d2 - b * b;
            if (!(det > 0)) { lam *= 10; continue; }
            double du = -(d2 * gu - b * gv) / det, dv = -(a2 * gv - b * gu) / det;
            double nu = clampbox(c, u + du), nv = clampbox(c, v + dv), nl[3];
            lab_at(c, ty, nu, nv, nl);
            double ncost = dist2(nl, target);
            if (ncost < cost) {
                double step = fabs(nu - u) + fabs(nv - v);
                u = nu;
                v = nv;
                cost = ncost;
                memcpy(lab, nl, sizeof lab);
                lam = lam > 1e-7 ? lam * 0.3 : lam;
                accepted = 1;
                if (step < 1e-9) it = UNMIX_ITERS;
            } else {
                lam *= 10;
            }
        }
        if (!accepted) break;
    }
    *pu = u;
    *pv = v;
    return cost;
}

/* Nelder-Mead on CIEDE2000 itself from the CIELAB optimum: the reported
 * residual is ΔE2000, so that is what the last steps minimise (CIELAB
 * distance weighs lightness and chroma differently and leaves up to ~0.5
 * ΔE2000 behind on skin colours). Returns the final ΔE2000. */
static double polish_de2000(const unmix_ctx *c, double ty, const double target[3], double *pu, double *pv)
{
    double s[3][2], f[3], lab[3];
    const double step = 0.5 / c->lut->size;
    for (int i = 0; i < 3; i++) {
        s[i][0] = clampbox(c, *pu + (i == 1 ? step : 0));
        s[i][1] = clampbox(c, *pv + (i == 2 ? step : 0));
        if (i && s[i][0] == s[0][0] && s[i][1] == s[0][1]) s[i][i - 1] = clampbox(c, s[i][i - 1] - step);
        lab_at(c, ty, s[i][0], s[i][1], lab);
        f[i] = skin_ciede2000(lab, target);
    }
    for (int it = 0; it < UNMIX_ITERS; it++) {
        for (int i = 1; i < 3; i++)
            for (int j = i; j > 0 && f[j] < f[j - 1]; j--) {
                double tf = f[j], t0 = s[j][0], t1 = s[j][1];
                f[j] = f[j - 1]; s[j][0] = s[j - 1][0]; s[j][1] = s[j - 1][1];
                f[j - 1] = tf; s[j - 1][0] = t0; s[j - 1][1] = t1;
            }
        if (fabs(s[2][0] - s[0][0]) + fabs(s[2][1] - s[0][1]) < 1e-7) break;
        double cu = 0.5 * (s[0][0] + s[1][0]), cv = 0.5 * (s[0][1] + s[1][1]);
        double ru = clampbox(c, 2 * cu - s[2][0]), rv = clampbox(c, 2 * cv - s[2][1]);
        lab_at(c, ty, ru, rv, lab);
        double fr = skin_ciede2000(lab, target);
        if (fr < f[0]) {
            double eu = clampbox(c, 3 * cu - 2 * s[2][0]), ev = clampbox(c, 3 * cv - 2 * s[2][1]);
            lab_at(c, ty, eu, ev, lab);
            double fe = skin_ciede2000(lab, target);
            if (fe < fr) { s[2][0] = eu; s[2][1] = ev; f[2] = fe; }
            else { s[2][0] = ru; s[2][1] = rv; f[2] = fr; }
        } else if (fr < f[1]) {
            s[2][0] = ru; s[2][1] = rv; f[2] = fr;
        } else {
            double ku = 0.5 * (cu + s[2][0]), kv = 0.5 * (cv + s[2][1]);
            lab_at(c, ty, ku, kv, lab);
            double fk = skin_ciede2000(lab, target);
            if (fk < f[2]) { s[2][0] = ku; s[2][1] = kv; f[2] = fk; }
            else
                for (int i = 1; i < 3; i++) {
                    s[i][0] = 0.5 * (s[0][0] + s[i][0]);
                    s[i][1] = 0.5 * (s[0][1] + s[i][1]);
                    lab_at(c, ty, s[i][0], s[i][1], lab);
                    f[i] = skin_ciede2000(lab, target);
                }
        }
    }
    int b = f[1] < f[0] ? (f[2] < f[1] ? 2 : 1) : (f[2] < f[0] ? 2 : 0);
    *pu = s[b][0];
    *pv = s[b][1];
    return f[b];
}

static void unmix_chunk(void *ctx, int begin, int end)
{
    unmix_ctx *c = ctx;
    int chunk = begin / c->chunk;
    size_t oog = 0;
    double maxres = 0, sumres = 0;
    for (int ci = begin; ci < end; ci++) {
        size_t lo = (size_t)ci * 1024, hi = lo + 1024 < c->n ? lo + 1024 : c->n;
        for (size_t i = lo; i < hi; i++) {
            double rgb[3] = { c->rgb[3 * i], c->rgb[3 * i + 1], c->rgb[3 * i + 2] }, xyz[3], target[3];
            skin_linear_srgb_to_xyz(rgb, xyz);
            skin_xyz_to_lab(xyz, c->white, target);
            /* With shading the table colour is scaled to the pixel's Y, so
             * only chromaticity is fitted; the scale is the shading. */
            double ty = c->shading ? (xyz[1] > 1e-9 ? xyz[1] : 1e-9) : 0;
            /* Per row: invert L* along u, score the chroma misfit. */
            int best[2] = { 0, 0 };
            double bd[2] = { INFINITY, INFINITY }, bu0[2] = { c->lo, c->lo };
            /* Shading: lightness says nothing, so start from the best two of
             * a coarse grid of the table scaled to the pixel's luminance. */
            for (int r = 0; c->shading && r < UNMIX_ROWS; r += 4)
                for (int k = 0; k < UNMIX_SAMPLES; k += 4) {
                    double u = c->lo + (c->hi - c->lo) * k / (double)(UNMIX_SAMPLES - 1), l[3];
                    lab_at(c, ty, u, c->lo + (c->hi - c->lo) * r / (double)(UNMIX_ROWS - 1), l);
                    double dd = dist2(l, target);
                    if (dd < bd[0]) { bd[1] = bd[0]; best[1] = best[0]; bu0[1] = bu0[0]; bd[0] = dd; best[0] = r; bu0[0] = u; }
                    else if (dd < bd[1]) { bd[1] = dd; best[1] = r; bu0[1] = u; }
                }
            for (int r = 0; !c->shading && r < UNMIX_ROWS; r++) {
                double (*row)[3] = c->grid_lab[r];
                int k0 = 0, k1 = UNMIX_SAMPLES - 1;
                double t;
                if (target[0] >= row[0][0]) { k1 = 1; t = 0; }
                else if (target[0] <= row[UNMIX_SAMPLES - 1][0]) { k0 = UNMIX_SAMPLES - 2; t = 1; }
                else {
                    while (k1 - k0 > 1) {
                        int m = (k0 + k1) / 2;
                        if (row[m][0] >= target[0]) k0 = m; else k1 = m;
                    }
                    double dl = row[k0][0] - row[k1][0];
                    t = dl > 0 ? (row[k0][0] - target[0]) / dl : 0;
                }
                k1 = k0 + 1;
                double l[3];
                for (int q = 0; q < 3; q++) l[q] = row[k0][q] + t * (row[k1][q] - row[k0][q]);
                double dd = dist2(l, target);
                double u = c->lo + (c->hi - c->lo) * (k0 + t) / (UNMIX_SAMPLES - 1);
                if (dd < bd[0]) { bd[1] = bd[0]; best[1] = best[0]; bu0[1] = bu0[0]; bd[0] = dd; best[0] = r; bu0[0] = u; }
                else if (dd < bd[1]) { bd[1] = dd; best[1] = r; bu0[1] = u; }
            }
            double bu = 0, bv = 0, bcost = INFINITY;
            for (int s = 0; s < 2; s++) {
                double u = bu0[s];
                double v = c->lo + (c->hi - c->lo) * best[s] / (double)(UNMIX_ROWS - 1);
                refine(c, ty, target, &u, &v);
                double cost = polish_de2000(c, ty, target, &u, &v);
                if (cost < bcost) { bcost = cost; bu = u; bv = v; }
            }
            c->cm[i] = (float)param_of(c, bu, SKIN_CM_MAX);
            c->chd[i] = (float)param_of(c, bv, SKIN_CHD_MAX);
            double fit[3];
            lab_at(c, ty, bu, bv, fit);
            double de = skin_ciede2000(fit, target);
            if (c->res) c->res[i] = (float)de;
            if (c->shading) {
                float a[3];
                skin_lut_sample(c->lut, c->cm[i], c->chd[i], a);
                double ya = 0.2126729 * a[0] + 0.7151522 * a[1] + 0.0721750 * a[2];
                c->shading[i] = (float)(ya > 1e-9 ? xyz[1] / ya : 0);
            }
            if (de > SKIN_UNMIX_GAMUT_DE) oog++;
            if (de > maxres) maxres = de;
            sumres += de;
        }
    }
    /* Chunks of one pool call are disjoint ranges; one slot per chunk. */
    c->oog[chunk] = oog;
    c->maxres[chunk] = maxres;
    c->sumres[chunk] = sumres;
}

static int unmix_impl(const skin_lut *lut, const float *rgb, size_t n, rig_pool *pool, float *cm, float *chd,
                      float *residual_de, float *shading, skin_unmix_stats *stats, rig_error *err);

int skin_unmix(const skin_lut *lut, const float *rgb, size_t n, rig_pool *pool, float *cm, float *chd,
              float *residual_de, skin_unmix_stats *stats, rig_error *err)
{
    return unmix_impl(lut, rgb, n, pool, cm, chd, residual_de, NULL, stats, err);
}

static int unmix_impl(const skin_lut *lut, const float *rgb, size_t n, rig_pool *pool, float *cm, float *chd,
                      float *residual_de, float *shading, skin_unmix_stats *stats, rig_error *err)
{
    if (stats) memset(stats, 0, sizeof *stats);
    if (!lut || !lut->rgb || lut->size < 2 || !rgb || !cm || !chd)
        return rig_error_set(err, RIG_EINVAL, "unmix: NULL argument");
    for (size_t i = 0; i < 3 * n; i++)
        if (!isfinite(rgb[i]))
            return rig_error_set(err, RIG_EINVAL, "unmix: pixel %zu has a non-finite value", i / 3);
    int rc = 0;
    unmix_ctx *c = calloc(1, sizeof *c);
    if (!c) return rig_error_set(err, RIG_ENOMEM, "unmix: out of memory");
    c->lut = lut;
    c->lo = 0.5 / lut->size;
    c->hi = 1.0 - 0.5 / lut->size;
    if ((rc = skin_white_xyz(c->white, err)) < 0) goto done;
    for (int r = 0; r < UNMIX_ROWS; r++)
        for (int k = 0; k < UNMIX_SAMPLES; k++)
            lab_at(c, 0, c->lo + (c->hi - c->lo) * k / (double)(UNMIX_SAMPLES - 1),
                   c->lo + (c->hi - c->lo) * r / (double)(UNMIX_ROWS - 1), c->grid_lab[r][k]);
    c->rgb = rgb;
    c->cm = cm;
    c->chd = chd;
    c->res = residual_de;
    c->shading = shading;
    c->n = n;
    int nblocks = (int)((n + 1023) / 1024);
    c->chunk = 4;
    int nchunks = (nblocks + c->chunk - 1) / c->chunk;
    c->oog = calloc((size_t)nchunks + 1, sizeof *c->oog);
    c->maxres = calloc((size_t)nchunks + 1, sizeof *c->maxres);
    c->sumres = calloc((size_t)nchunks + 1, sizeof *c->sumres);
    if (!c->oog || !c->maxres || !c->sumres) {
        rc = rig_error_set(err, RIG_ENOMEM, "unmix: out of memory");
        goto done;
    }
    if (nblocks) rig_pool_run(pool, nblocks, c->chunk, unmix_chunk, c);
    if (stats) {
        stats->pixels = n;
        double sum = 0;
        for (int k = 0; k < nchunks; k++) {
            stats->out_of_gamut += c->oog[k];
            if (c->maxres[k] > stats->max_residual_de) stats->max_residual_de = c->maxres[k];
            sum += c->sumres[k];
        }
        stats->mean_residual_de = n ? sum / (double)n : 0;
    }
done:
    if (c) {
        free(c->oog);
        free(c->maxres);
        free(c->sumres);
    }
    free(c);
    return rc;
}

static int ends_with(const char *s, const char *suf)
{
    size_t a = strlen(s), b = strlen(suf);
    if (a < b) return 0;
    for (size_t i = 0; i < b; i++) {
        char x = s[a - b + i];
        if (x >= 'A' && x <= 'Z') x = (char)(x - 'A' + 'a');
        if (x != suf[i]) return 0;
    }
    return 1;
}

/* A JPEG file is compressed pixels: 64 MB is far above any photo this
 * tool is for (a 24 Mpixel camera JPEG is about 10 MB). */
#define JPEG_MAX_BYTES (64u << 20)

static int read_jpeg(const char *path, float **out, int *w, int *h, rig_error *err)
{
    FILE *f = fopen(path, "rb");
    if (!f) return rig_error_set(err, RIG_EIO, "%s: cannot open", path);
    unsigned char *buf = malloc(JPEG_MAX_BYTES + 1);
    uint8_t *px = NULL;
    float *rgb = NULL;
    tjhandle tj = NULL;
    int rc = 0;
    if (!buf) {
        fclose(f);
        return rig_error_set(err, RIG_ENOMEM, "%s: out of memory", path);
    }
    size_t len = fread(buf, 1, JPEG_MAX_BYTES + 1, f);
    int ioerr = ferror(f);
    fclose(f);
    if (ioerr) { rc = rig_error_set(err, RIG_EIO, "%s: read error", path); goto done; }
    if (len > JPEG_MAX_BYTES) { rc = rig_error_set(err, RIG_ERANGE, "%s: larger than %u MB", path, JPEG_MAX_BYTES >> 20); goto done; }
    if (!(tj = tjInitDecompress())) { rc = rig_error_set(err, RIG_ENOMEM, "%s: TurboJPEG: %s", path, tjGetErrorStr2(NULL)); goto done; }
    int jw = 0, jh = 0, sub = 0, cs = 0;
    if (tjDecompressHeader3(tj, buf, (unsigned long)len, &jw, &jh, &sub, &cs) < 0) {
        rc = rig_error_set(err, RIG_EFORMAT, "%s: not a JPEG: %s", path, tjGetErrorStr2(tj));
        goto done;
    }
    if (jw < 1 || jh < 1 || jw > RIG_MAX_SIDE || jh > RIG_MAX_SIDE) {
        rc = rig_error_set(err, RIG_ERANGE, "%s: size %dx%d outside 1..%d", path, jw, jh, RIG_MAX_SIDE);
        goto done;
    }
    size_t n = (size_t)jw * (size_t)jh;
    px = malloc(n * 3);
    rgb = malloc(sizeof(float) * 3 * n);
    if (!px || !rgb) { rc = rig_error_set(err, RIG_ENOMEM, "%s: out of memory", path); goto done; }
    if (tjDecompress2(tj, buf, (unsigned long)len, px, jw, 0, jh, TJPF_RGB, TJFLAG_ACCURATEDCT) < 0) {
        rc = rig_error_set(err, RIG_EFORMAT, "%s: %s", path, tjGetErrorStr2(tj));
        goto done;
    }
    for (size_t i = 0; i < 3 * n; i++) rgb[i] = rig_srgb8_to_linear(px[i]);
    *out = rgb;
    rgb = NULL;
    *w = jw;
    *h = jh;
done:
    if (tj) tjDestroy(tj);
    free(buf);
    free(px);
    free(rgb);
    return rc;
}

int skin_read_rgb_image(const char *path, float **out, int *w, int *h, rig_error *err)
{
    *out = NULL;
    *w = *h = 0;
    if (ends_with(path, ".exr")) {
        rig_channel_req req[3] = { { "R", 0, 0, 0 }, { "G", 0, 0, 0 }, { "B", 0, 0, 0 } };
        rig_map m[3];
        memset(m, 0, sizeof m);
        int rc = rig_exr_read_channels(path, req, 3, m, err);
        if (rc < 0) return rc;
        size_t n = (size_t)m[0].width * (size_t)m[0].height;
        float *rgb = malloc(sizeof(float) * 3 * (n ? n : 1));
        if (!rgb) rc = rig_error_set(err, RIG_ENOMEM, "%s: out of memory", path);
        else
            for (size_t i = 0; i < n; i++)
                for (int c = 0; c < 3; c++) rgb[3 * i + c] = m[c].data[i];
        if (rc == 0) {
            *out = rgb;
            *w = m[0].width;
            *h = m[0].height;
        }
        for (int c = 0; c < 3; c++) rig_map_free(&m[c]);
        return rc;
    }
    if (ends_with(path, ".jpg") || ends_with(path, ".jpeg")) return read_jpeg(path, out, w, h, err);
    if (!ends_with(path, ".png"))
        return rig_error_set(err, RIG_EINVAL, "%s: expected a .png, .jpg/.jpeg or .exr file", path);
    png_image img;
    memset(&img, 0, sizeof img);
    img.version = PNG_IMAGE_VERSION;
    if (!png_image_begin_read_from_file(&img, path))
        return rig_error_set(err, RIG_EFORMAT, "%s: %s", path, img.message);
    if (rig_size_check((int)img.width, (int)img.height, 3, 1, NULL) < 0 || img.width > RIG_MAX_SIDE ||
        img.height > RIG_MAX_SIDE) {
        png_image_free(&img);
        return rig_error_set(err, RIG_ERANGE, "%s: size %ux%u outside 1..%d", path, img.width, img.height,
                             RIG_MAX_SIDE);
    }
    img.format = PNG_FORMAT_RGB;
    size_t n = (size_t)img.width * img.height;
    uint8_t *px = malloc(n * 3);
    float *rgb = malloc(sizeof(float) * 3 * n);
    if (!px || !rgb) {
        png_image_free(&img);
        free(px);
        free(rgb);
        return rig_error_set(err, RIG_ENOMEM, "%s: out of memory", path);
    }
    if (!png_image_finish_read(&img, NULL, px, 0, NULL)) {
        int rc = rig_error_set(err, RIG_EFORMAT, "%s: %s", path, img.message);
        png_image_free(&img);
        free(px);
        free(rgb);
        return rc;
    }
    for (size_t i = 0; i < 3 * n; i++) rgb[i] = rig_srgb8_to_linear(px[i]);
    free(px);
    *out = rgb;
    *w = (int)img.width;
    *h = (int)img.height;
    return 0;
}

/* ---- photographs: calibration, shading, skin mask (issue 11) ----
 *
 * A photo is not albedo: photo_c = exposure · gain_c · shading · albedo_c,
 * with white-balance gains per channel and a shading scale per pixel (the
 * lighting). With the shading free, lightness is free too, so the fit
 * compares the table colour scaled to the pixel's luminance (unmix_ctx's
 * shading mode): only chromaticity is fitted, and the scale is the
 * shading. (Alternating "fit, then rescale" was tried first: the first
 * fit's lightness pins melanin and the rounds do not recover from it.)
 *
 * Automatic calibration fits the gains and exposure over likely skin
 * pixels with a robust loss: each round fits every sampled pixel, keeps
 * those whose residual is below max(RIG_PHOTO_INLIER_DE, the median)
 * (hair, eyes, lips' edges and background are outliers), and multiplies
 * each gain by the median of photo/model over the inliers; exposure takes
 * the median shading so shading stays near 1. Medians, not means: one
 * bright highlight must not move the white balance. Then a direct search
 * of the two balance ratios on the capped residual (below). */

#define PHOTO_CAL_ROUNDS 6
/* Pixels used for calibration: enough for a stable median, few enough
 * that calibration costs a fraction of the full fit. */
#define PHOTO_CAL_SAMPLES 2000
#define RIG_PHOTO_INLIER_DE 3.0
/* Pixels per trial of the white-balance search (75 trials). */
#define PHOTO_GRID_SAMPLES 500

static int cmp_f(const void *a, const void *b)
{
    float x = *(const float *)a, y = *(const float *)b;
    return x < y ? -1 : x > y;
}

static double median_f(float *v, size_t n)
{
    if (!n) return NAN;
    qsort(v, n, sizeof *v, cmp_f);
    return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

static double luminance(const float *c) { return 0.2126729 * c[0] + 0.7151522 * c[1] + 0.0721750 * c[2]; }

/* A loose photographic skin-colour rule on sRGB (Kovač et al. 2003's
 * daylight rule): a start for calibration, never the final mask. */
static int skin_like(const float *lin)
{
    int r = rig_linear_to_srgb8(lin[0]), g = rig_linear_to_srgb8(lin[1]), b = rig_linear_to_srgb8(lin[2]);
    int mx = r > g ? (r > b ? r : b) : (g > b ? g : b), mn = r < g ? (r < b ? r : b) : (g < b ? g : b);
    return r > 95 && g > 40 && b > 20 && mx - mn > 15 && abs(r - g) > 15 && r > g && r > b && mx < 250;
}

/* Fits n pixels of `lin` (already divided by exposure and gains): cm, chd,
 * residual, and shading when `shade` is set (else shading stays 1). */
/* Fits n pixels of `lin` (already divided by exposure and gains): cm, chd,
 * residual, and shading when `shade` is set (else shading stays 1). */
static int fit_pixels(const skin_lut *lut, const float *lin, size_t n, int shade, rig_pool *pool, float *cm,
                      float *chd, float *res, float *shading, rig_error *err)
{
    for (size_t i = 0; i < n; i++) shading[i] = 1.0f;
    return unmix_impl(lut, lin, n, pool, cm, chd, res, shade ? shading : NULL, NULL, err);
}

/* Progress by steps: the calibration's rounds and grid fits, then the
 * per-pixel fit. */
static void photo_step(const skin_unmix_photo_opts *o, int step, int nsteps)
{
    if (o->progress) o->progress(o->progress_ctx, nsteps > 0 ? (double)step / nsteps : 1.0);
}

int skin_unmix_photo(const skin_lut *lut, const float *rgb, int w, int h, rig_pool *pool,
                    const skin_unmix_photo_opts *o, skin_unmix_photo_out *out, rig_error *err)
{
    if (!lut || !rgb || !o || !out || !out->cm || !out->chd || !out->residual || !out->shading || !out->mask)
        return rig_error_set(err, RIG_EINVAL, "unmix photo: NULL argument");
    if (w < 1 || h < 1 || w > RIG_MAX_SIDE || h > RIG_MAX_SIDE)
        return rig_error_set(err, RIG_ERANGE, "unmix photo: size %dx%d outside 1..%d", w, h, RIG_MAX_SIDE);
    if (o->blur < 0 || o->blur > 8) return rig_error_set(err, RIG_ERANGE, "unmix photo: blur %d outside 0-8", o->blur);
    double g[3], e = o->exposure > 0 ? o->exposure : 1.0;
    for (int c = 0; c < 3; c++) {
        g[c] = o->gains[c] > 0 ? o->gains[c] : 1.0;
        if (!isfinite(o->gains[c]) || o->gains[c] < 0)
            return rig_error_set(err, RIG_ERANGE, "unmix photo: gain %d = %g is not a positive number", c, o->gains[c]);
    }
    if (!isfinite(e)) return rig_error_set(err, RIG_ERANGE, "unmix photo: exposure %g", o->exposure);
    double mask_de = o->mask_de > 0 ? o->mask_de : SKIN_PHOTO_MASK_DE;
    size_t n = (size_t)w * (size_t)h;
    for (size_t i = 0; i < 3 * n; i++)
        if (!isfinite(rgb[i])) return rig_error_set(err, RIG_EINVAL, "unmix: pixel %zu has a non-finite value", i / 3);
    int rc = 0;
    /* Calibration: its rounds and 3 grid levels of 25 fits; then the final
     * fit, weighted as half of a calibrated run (measured on a 256² portrait:
     * 14 s calibrating, 16 s fitting). */
    int ncal = o->calibrate ? PHOTO_CAL_ROUNDS + 75 : 0, step = 0;
    int nsteps = ncal + (ncal ? ncal : 1) + 1;
    float *src = malloc(sizeof(float) * 3 * n), *lin = malloc(sizeof(float) * 3 * n);
    size_t *idx = malloc(sizeof(size_t) * PHOTO_CAL_SAMPLES);
    float *sl = malloc(sizeof(float) * 3 * PHOTO_CAL_SAMPLES), *scm = malloc(sizeof(float) * 4 * PHOTO_CAL_SAMPLES);
    float *ratio = malloc(sizeof(float) * PHOTO_CAL_SAMPLES), *salb = malloc(sizeof(float) * 3 * PHOTO_CAL_SAMPLES);
    if (!src || !lin || !idx || !sl || !scm || !ratio || !salb) {
        rc = rig_error_set(err, RIG_ENOMEM, "unmix photo %dx%d: out of memory", w, h);
        goto done;
    }
    /* Box blur (separable would be faster; radius is 0-1 in practice):
     * JPEG blocks and sensor noise scatter single pixels off the table. */
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++) {
            double s[3] = { 0, 0, 0 };
            int cnt = 0;
            for (int dy = -o->blur; dy <= o->blur; dy++)
                for (int dx = -o->blur; dx <= o->blur; dx++) {
                    int yy = y + dy, xx = x + dx;
                    if (yy < 0 || yy >= h || xx < 0 || xx >= w) continue;
                    const float *p = rgb + 3 * ((size_t)yy * w + xx);
                    for (int c = 0; c < 3; c++) s[c] += p[c];
                    cnt++;
                }
            for (int c = 0; c < 3; c++) src[3 * ((size_t)y * w + x) + c] = (float)(s[c] / cnt);
        }
    size_t ns = 0;
    if (o->calibrate) {
        /* Candidates: skin-like pixels, strided evenly over the image. */
        size_t cand = 0;
        for (size_t i = 0; i < n; i++) cand += skin_like(rgb + 3 * i);
        if (cand < 50) {
            rc = rig_error_set(err, RIG_EINVAL,
                               "unmix photo: only %zu skin-coloured pixels, too few to calibrate (give --gains/--exposure)",
                               cand);
            goto done;
        }
        size_t stride = cand / PHOTO_CAL_SAMPLES + 1, k = 0;
        for (size_t i = 0; i < n && ns < PHOTO_CAL_SAMPLES; i++)
            if (skin_like(rgb + 3 * i) && k++ % stride == 0) idx[ns++] = i;
        /* Start: unit gains, exposure putting the median candidate at the
         * luminance of mid-table skin (Y about 0.3). */
        for (size_t j = 0; j < ns; j++) ratio[j] = (float)luminance(src + 3 * idx[j]);
        g[0] = g[1] = g[2] = 1;
        e = median_f(ratio, ns) / 0.3;
        if (!(e > 0)) e = 1;
        float *scm_cm = scm, *scm_chd = scm + ns, *scm_res = scm + 2 * ns, *scm_sh = scm + 3 * ns;
        for (int round = 0; round < PHOTO_CAL_ROUNDS; round++) {
            photo_step(o, ++step, nsteps);
            for (size_t j = 0; j < ns; j++)
                for (int c = 0; c < 3; c++) sl[3 * j + c] = (float)(src[3 * idx[j] + c] / (e * g[c]));
            if ((rc = fit_pixels(lut, sl, ns, 1, pool, scm_cm, scm_chd, scm_res, scm_sh, err)) < 0) goto done;
            if ((rc = skin_albedo_eval(lut, scm_cm, scm_chd, ns, salb)) < 0) {
                rc = rig_error_set(err, rc, "unmix: albedo evaluation failed");
                goto done;
            }
            /* Inliers: the best-fitting pixels, at most RIG_PHOTO_INLIER_DE
             * but at least the better half (the first rounds fit poorly). */
            for (size_t j = 0; j < ns; j++) ratio[j] = scm_res[j];
            double cut = median_f(ratio, ns);
            if (cut < RIG_PHOTO_INLIER_DE) cut = RIG_PHOTO_INLIER_DE;
            double newg[3];
            for (int c = 0; c < 3; c++) {
                size_t m = 0;
                for (size_t j = 0; j < ns; j++) {
                    double a = scm_sh[j] * salb[3 * j + c];
                    if (scm_res[j] <= cut && a > 1e-6) ratio[m++] = (float)(sl[3 * j + c] / a);
                }
                newg[c] = m ? g[c] * median_f(ratio, m) : g[c];
            }
            size_t m = 0;
            for (size_t j = 0; j < ns; j++)
                if (scm_res[j] <= cut) ratio[m++] = scm_sh[j];
            double sh = m ? median_f(ratio, m) : 1;
            /* Exposure carries the overall scale; gains are relative to green. */
            e *= newg[1] * (sh > 0 ? sh : 1);
            for (int c = 0; c < 3; c++) newg[c] /= newg[1];
            memcpy(g, newg, sizeof g);
        }
        /* The median-ratio rounds balance the channels on average, but
         * what matters is how many pixels the model can reach: search the
         * two white-balance ratios directly on a robust loss (mean of the
         * residual capped at RIG_PHOTO_INLIER_DE), on a shrinking grid. */
        size_t nq = ns < PHOTO_GRID_SAMPLES ? ns : PHOTO_GRID_SAMPLES, qs = ns / nq;
        float *scm_cm2 = scm, *scm_chd2 = scm + nq, *scm_res2 = scm + 2 * nq, *scm_sh2 = scm + 3 * nq;
        double span = 0.2;
        for (int level = 0; level < 3; level++, span /= 3) {
            double best = INFINITY, bg[3] = { g[0], 1, g[2] };
            for (int a = -2; a <= 2; a++)
                for (int b = -2; b <= 2; b++) {
                    double tg[3] = { g[0] * exp(span * a), 1, g[2] * exp(span * b) };
                    photo_step(o, ++step, nsteps);
                    for (size_t j = 0; j < nq; j++)
                        for (int c = 0; c < 3; c++) sl[3 * j + c] = (float)(src[3 * idx[j * qs] + c] / (e * tg[c]));
                    if ((rc = fit_pixels(lut, sl, nq, 1, pool, scm_cm2, scm_chd2, scm_res2, scm_sh2, err)) < 0)
                        goto done;
                    /* Skin alone pins the white balance only weakly (a 2-D
                     * model with free shading fits a range of balances
                     * equally well), so among near-equal fits prefer the
                     * camera's own balance: a 10 % departure costs as much
                     * as a tenth of the pixels losing 1 ΔE2000 of fit. */
                    double loss = (double)nq * (fabs(log(tg[0])) + fabs(log(tg[2])));
                    for (size_t j = 0; j < nq; j++)
                        loss += scm_res2[j] < SKIN_UNMIX_GAMUT_DE ? scm_res2[j] : SKIN_UNMIX_GAMUT_DE;
                    if (loss < best) {
                        best = loss;
                        memcpy(bg, tg, sizeof bg);
                    }
                }
            memcpy(g, bg, sizeof g);
        }
    }
    for (size_t i = 0; i < n; i++)
        for (int c = 0; c < 3; c++) lin[3 * i + c] = (float)(src[3 * i + c] / (e * g[c]));
    step = nsteps - (ncal ? ncal : 1) - 1;
    photo_step(o, step, nsteps);
    if ((rc = fit_pixels(lut, lin, n, o->shading, pool, out->cm, out->chd, out->residual, out->shading, err)) < 0)
        goto done;
    photo_step(o, nsteps, nsteps);
    out->skin_pixels = out->within = 0;
    for (size_t i = 0; i < n; i++) {
        const float *p = rgb + 3 * i;
        int clipped = p[0] >= 0.98f || p[1] >= 0.98f || p[2] >= 0.98f || luminance(p) < 0.002;
        int skin = !clipped && out->residual[i] <= mask_de && skin_like(src + 3 * i);
        out->mask[i] = skin ? 1.0f : 0.0f;
        out->skin_pixels += (size_t)skin;
        out->within += (size_t)(skin && out->residual[i] <= SKIN_UNMIX_GAMUT_DE);
    }
    out->exposure = e;
    memcpy(out->gains, g, sizeof g);
    out->calibration_samples = ns;
done:
    free(src);
    free(lin);
    free(idx);
    free(sl);
    free(scm);
    free(ratio);
    free(salb);
    return rc;
}
