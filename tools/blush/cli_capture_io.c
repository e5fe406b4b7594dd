/* `blush capture` input and output: the photo checks (truncated, 16-bit,
 * CMYK, no colour), landmark files, the preview picture and the JSON
 * report. */
#include <errno.h>
#include <json-c/json.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "capture.h"
#include "cli.h"

const char *const cap_region_names[CAP_NREGIONS] = { "forehead", "cheeks", "nose", "lips", "chin" };

/* Reads the whole file (photos are small next to the 64 MiB bound). */
static int slurp(const char *path, uint8_t **data, size_t *len, char *err, size_t elen)
{
    *data = NULL;
    *len = 0;
    FILE *f = fopen(path, "rb");
    if (!f) {
        snprintf(err, elen, "%s: cannot open: %s", path, strerror(errno));
        return RIG_EIO;
    }
    if (fseek(f, 0, SEEK_END) != 0) {
        fclose(f);
        snprintf(err, elen, "%s: cannot seek", path);
        return RIG_EIO;
    }
    long n = ftell(f);
    if (n < 0 || n > (64L << 20)) {
        fclose(f);
        snprintf(err, elen, "%s: %ld bytes: not a photo this tool reads (at most 64 MiB)", path, n);
        return RIG_ERANGE;
    }
    rewind(f);
    uint8_t *b = malloc((size_t)n + 1);
    if (!b || fread(b, 1, (size_t)n, f) != (size_t)n) {
        free(b);
        fclose(f);
        snprintf(err, elen, "%s: cannot read", path);
        return RIG_EIO;
    }
    fclose(f);
    *data = b;
    *len = (size_t)n;
    return 0;
}

/* PNG: 16-bit depth is refused (the reader would quietly drop 8 bits and
 * guess the transfer curve), a missing IEND means a cut file. */
static int check_png(const char *path, const uint8_t *d, size_t n, char *err, size_t elen)
{
    if (n < 33 || memcmp(d + 12, "IHDR", 4) != 0) {
        snprintf(err, elen, "%s: truncated or broken PNG (no header chunk): export the photo again", path);
        return RIG_EFORMAT;
    }
    int depth = d[24];
    if (depth == 16) {
        snprintf(err, elen,
                 "%s: 16-bit PNG: capture reads 8-bit sRGB PNG or JPEG, or a linear OpenEXR; "
                 "convert it to one of those",
                 path);
        return RIG_EUNSUPPORTED;
    }
    if (n < 12 || memcmp(d + n - 8, "IEND", 4) != 0) {
        snprintf(err, elen, "%s: truncated PNG (no IEND chunk at the end): the file was cut; copy it again", path);
        return RIG_EFORMAT;
    }
    return 0;
}

/* JPEG: walk the markers to the frame header; 4 components is CMYK (or
 * YCCK), which has no defined meaning as display sRGB. No EOI at the end
 * means a cut file. */
static int check_jpeg(const char *path, const uint8_t *d, size_t n, char *err, size_t elen)
{
    if (n < 4 || d[0] != 0xFF || d[1] != 0xD8) {
        snprintf(err, elen, "%s: not a JPEG (no start-of-image marker)", path);
        return RIG_EFORMAT;
    }
    size_t i = 2;
    int comps = -1;
    while (i + 4 <= n) {
        if (d[i] != 0xFF) break;
        uint8_t mk = d[i + 1];
        if (mk == 0xFF) {
            i++;
            continue;
        }
        size_t seg = ((size_t)d[i + 2] << 8) | d[i + 3];
        if (mk >= 0xC0 && mk <= 0xCF && mk != 0xC4 && mk != 0xC8 && mk != 0xCC) {
            if (i + 9 < n) comps = d[i + 9];
            break;
        }
        if (mk == 0xDA) break;
        i += 2 + seg;
    }
    if (comps == 4) {
        snprintf(err, elen, "%s: CMYK JPEG: capture needs an RGB photo; convert it to sRGB (JPEG or PNG)", path);
        return RIG_EUNSUPPORTED;
    }
    if (comps < 0) {
        snprintf(err, elen, "%s: truncated or broken JPEG (no frame header)", path);
        return RIG_EFORMAT;
    }
    /* Some writers pad after EOI: look for it in the last 64 bytes. */
    int eoi = 0;
    for (size_t k = n >= 64 ? n - 64 : 0; k + 1 < n; k++)
        if (d[k] == 0xFF && d[k + 1] == 0xD9) eoi = 1;
    if (!eoi) {
        snprintf(err, elen, "%s: truncated JPEG (no end-of-image marker): the file was cut; copy it again", path);
        return RIG_EFORMAT;
    }
    return 0;
}

int cap_check_colour(const char *label, const float *rgb, int w, int h, char *err, size_t elen)
{
    size_t n = (size_t)w * h;
    double sum[3] = { 0 }, sq[3] = { 0 }, sat = 0;
    for (size_t i = 0; i < n; i++) {
        const float *p = rgb + 3 * i;
        double mx = fmax(p[0], fmax(p[1], p[2])), mn = fmin(p[0], fmin(p[1], p[2]));
        if (mx > 0.01) sat += (mx - mn) / mx;
        for (int c = 0; c < 3; c++) {
            sum[c] += p[c];
            sq[c] += (double)p[c] * p[c];
        }
    }
    double sd = 0;
    for (int c = 0; c < 3; c++) {
        double m = sum[c] / n;
        sd = fmax(sd, sqrt(fmax(0, sq[c] / n - m * m)));
    }
    if (sd < 2e-3) {
        snprintf(err, elen, "%s: the image is one colour: no face to capture; give a photo of the face", label);
        return RIG_ERANGE;
    }
    if (sat / n < 0.02) {
        snprintf(err, elen,
                 "%s: the image is grey (mean saturation %.3f): hemoglobin and melanin need colour; "
                 "give a colour photo",
                 label, sat / n);
        return RIG_ERANGE;
    }
    return 0;
}

int cap_read_photo(const char *path, float **rgb, int *w, int *h, char *err, size_t elen)
{
    *rgb = NULL;
    uint8_t *d = NULL;
    size_t n = 0;
    int rc = slurp(path, &d, &n, err, elen);
    if (rc < 0) return rc;
    if (n >= 8 && !memcmp(d, "\x89PNG\r\n\x1a\n", 8)) rc = check_png(path, d, n, err, elen);
    else if (n >= 2 && d[0] == 0xFF && d[1] == 0xD8) rc = check_jpeg(path, d, n, err, elen);
    else if (!skin_path_has_ext(path, ".exr")) {
        snprintf(err, elen, "%s: not a PNG, JPEG or OpenEXR file (by its first bytes)", path);
        rc = RIG_EFORMAT;
    }
    free(d);
    if (rc < 0) return rc;
    rig_error e;
    rc = skin_read_rgb_image(path, rgb, w, h, &e);
    if (rc < 0) {
        snprintf(err, elen, "%s", e.msg);
        return rc;
    }
    rc = cap_check_colour(path, *rgb, *w, *h, err, elen);
    if (rc < 0) {
        free(*rgb);
        *rgb = NULL;
    }
    return rc;
}

int cap_read_landmarks(const char *path, double lm[FACE_MESH_LANDMARKS][2], char *err, size_t elen)
{
    uint8_t *d = NULL;
    size_t n = 0;
    int rc = slurp(path, &d, &n, err, elen);
    if (rc < 0) return rc;
    d[n] = 0;
    double v[2 * FACE_MESH_LANDMARKS + 1];
    int k = 0;
    const char *s = (const char *)d;
    while (*s == ' ' || *s == '\t' || *s == '\n' || *s == '\r') s++;
    if (*s == '[') {
        json_object *j = json_tokener_parse(s);
        if (!j || !json_object_is_type(j, json_type_array)) {
            json_object_put(j);
            free(d);
            snprintf(err, elen, "%s: not a JSON array of 68 [x, y] pairs", path);
            return RIG_EFORMAT;
        }
        size_t len = json_object_array_length(j);
        for (size_t i = 0; i < len && k <= 2 * FACE_MESH_LANDMARKS; i++) {
            json_object *e = json_object_array_get_idx(j, i);
            if (json_object_is_type(e, json_type_array) && json_object_array_length(e) == 2) {
                for (int c = 0; c < 2 && k <= 2 * FACE_MESH_LANDMARKS; c++)
                    v[k++] = json_object_get_double(json_object_array_get_idx(e, c));
            } else if (json_object_is_type(e, json_type_double) || json_object_is_type(e, json_type_int)) {
                v[k++] = json_object_get_double(e);
            } else {
                json_object_put(j);
                free(d);
                snprintf(err, elen, "%s: element %zu is neither a number nor an [x, y] pair", path, i);
                return RIG_EFORMAT;
            }
        }
        json_object_put(j);
    } else {
        int line = 1;
        const char *p = s;
        while (*p && k <= 2 * FACE_MESH_LANDMARKS) {
            while (*p == ' ' || *p == '\t' || *p == ',' || *p == '\r') p++;
            if (*p == '\n') {
                line++;
                p++;
                continue;
            }
            if (*p == '#') {
                while (*p && *p != '\n') p++;
                continue;
            }
            if (!*p) break;
            char *end;
            errno = 0;
            double x = strtod(p, &end);
            if (end == p || errno) {
                free(d);
                snprintf(err, elen, "%s:%d: \"%.12s\" is not a number", path, line, p);
                return RIG_EFORMAT;
            }
            v[k++] = x;
            p = end;
        }
    }
    free(d);
    if (k != 2 * FACE_MESH_LANDMARKS) {
        snprintf(err, elen, "%s: %s%d numbers, expected 68 x y pairs (136)", path,
                 k > 2 * FACE_MESH_LANDMARKS ? "more than " : "", k > 2 * FACE_MESH_LANDMARKS ? 136 : k);
        return RIG_EFORMAT;
    }
    for (int i = 0; i < FACE_MESH_LANDMARKS; i++) {
        lm[i][0] = v[2 * i];
        lm[i][1] = v[2 * i + 1];
        if (!isfinite(lm[i][0]) || !isfinite(lm[i][1])) {
            snprintf(err, elen, "%s: landmark %d is not finite", path, i);
            return RIG_EFORMAT;
        }
    }
    return 0;
}

/* ---- preview ---- */

/* The photo's part of the canvas: pw×ph inside rows of `stride` pixels. */
static int g_stride;
static void put(uint8_t *img, int W, int H, int x, int y, const uint8_t c[3], double a)
{
    if (x < 0 || y < 0 || x >= W || y >= H) return;
    uint8_t *p = img + 3 * ((size_t)y * g_stride + x);
    for (int k = 0; k < 3; k++) p[k] = (uint8_t)lround(p[k] * (1 - a) + c[k] * a);
}

static void line(uint8_t *img, int W, int H, double x0, double y0, double x1, double y1, const uint8_t c[3], double a)
{
    double len = hypot(x1 - x0, y1 - y0);
    int n = (int)ceil(len) + 1;
    if (n > 4096) return;
    for (int i = 0; i <= n; i++) {
        double t = (double)i / n;
        put(img, W, H, (int)lround(x0 + t * (x1 - x0)), (int)lround(y0 + t * (y1 - y0)), c, a);
    }
}

static void dot(uint8_t *img, int W, int H, double x, double y, int r, const uint8_t c[3])
{
    for (int dy = -r; dy <= r; dy++)
        for (int dx = -r; dx <= r; dx++)
            if (dx * dx + dy * dy <= r * r) put(img, W, H, (int)lround(x) + dx, (int)lround(y) + dy, c, 1);
}

int cap_write_preview(const char *path, const float *rgb, int w, int h, const face_mesh *m, const float *weights,
                      const cap_photo *p, const cap_result *r, char *err, size_t elen)
{
    /* Small photos are drawn twice as large so the landmarks read. */
    int z = (w < 400 && h < 400) ? 2 : 1;
    int pw = w * z, ph = h * z, S = r->size;
    /* The tile drawn as tall as the photo (nearest texel). */
    int T = ph > S ? ph : S;
    int W = pw + T, H = T;
    uint8_t *img = calloc((size_t)W * H * 3, 1);
    const face_mesh_prim *pr = &m->prim[FACE_MESH_FACE];
    float *pos = malloc(sizeof(float) * 3 * (pr->nverts + m->prim[1].nverts));
    if (!img || !pos) {
        free(img);
        free(pos);
        snprintf(err, elen, "%s: out of memory", path);
        return RIG_ENOMEM;
    }
    for (int y = 0; y < ph; y++)
        for (int x = 0; x < pw; x++)
            for (int c = 0; c < 3; c++)
                img[3 * ((size_t)y * W + x) + c] = rig_linear_to_srgb8(rgb[3 * ((size_t)(y / z) * w + x / z) + c]);
    float *pp[2] = { pos, pos + 3 * pr->nverts };
    g_stride = W;
    char e2[256];
    if (face_mesh_blend_cpu(m, weights, m->nshapes, pp, NULL, e2, sizeof e2) == 0) {
        static const uint8_t mesh_c[3] = { 120, 200, 255 };
        for (uint32_t f = 0; f < pr->ntris; f++) {
            const uint32_t *ix = pr->indices + 3 * f;
            double X[3], Y[3], Z[3];
            int ok = 1;
            for (int k = 0; k < 3; k++) {
                Z[k] = face_camera_project(&p->fit.cam, pos + 3 * ix[k], &X[k], &Y[k]);
                ok &= Z[k] > 0;
                X[k] = (X[k] + 0.5) * z - 0.5;
                Y[k] = (Y[k] + 0.5) * z - 0.5;
            }
            /* Front faces only (clockwise on screen with y down). */
            double area = (X[1] - X[0]) * (Y[2] - Y[0]) - (X[2] - X[0]) * (Y[1] - Y[0]);
            if (!ok || area >= 0) continue;
            if (f % 3) continue; /* a third of the edges keep the photo visible */
            for (int k = 0; k < 3; k++) line(img, pw, ph, X[k], Y[k], X[(k + 1) % 3], Y[(k + 1) % 3], mesh_c, 0.35);
        }
    }
    static const uint8_t green[3] = { 40, 255, 40 }, red[3] = { 255, 40, 40 };
    for (int i = 0; i < FACE_MESH_LANDMARKS; i++) {
        dot(img, pw, ph, (p->lm[i][0] + 0.5) * z - 0.5, (p->lm[i][1] + 0.5) * z - 0.5, z, green);
        dot(img, pw, ph, (p->fit.fitted[i][0] + 0.5) * z - 0.5, (p->fit.fitted[i][1] + 0.5) * z - 0.5, z > 1 ? 1 : 0,
            red);
    }
    /* The captured albedo in UV; grey checks where nothing was measured. */
    for (int y = 0; y < T; y++)
        for (int x = 0; x < T; x++) {
            size_t t = (size_t)(y * S / T) * S + (size_t)(x * S / T);
            uint8_t *o = img + 3 * ((size_t)y * W + pw + x);
            if (r->coverage[t] > 0) {
                for (int c = 0; c < 3; c++) o[c] = rig_linear_to_srgb8(r->albedo[3 * t + c]);
            } else {
                uint8_t g = ((x / 12 + y / 12) & 1) ? 70 : 90;
                if (r->chart[t]) g = (uint8_t)(g + 40);
                o[0] = o[1] = o[2] = g;
            }
        }
    rig_error e;
    int rc = rig_png_write(path, W, H, 3, img, &e);
    free(img);
    free(pos);
    if (rc < 0) {
        snprintf(err, elen, "%s", e.msg);
        return rc;
    }
    return 0;
}

/* ---- JSON ---- */

static json_object *num(double v) { return isfinite(v) ? json_object_new_double(v) : json_object_new_null(); }

char *cap_report_json(const cap_result *r)
{
    json_object *root = json_object_new_object(), *ph = json_object_new_array();
    for (int i = 0; i < r->nphotos; i++) {
        const cap_photo *p = &r->photo[i];
        json_object *o = json_object_new_object(), *box = json_object_new_array(), *lm = json_object_new_array();
        json_object_object_add(o, "photo", json_object_new_string(p->path));
        json_object_object_add(o, "width", json_object_new_int(p->w));
        json_object_object_add(o, "height", json_object_new_int(p->h));
        json_object_object_add(o, "landmarks_from", json_object_new_string(p->detected ? "dlib" : "file"));
        for (int k = 0; k < 4; k++) json_object_array_add(box, num(p->box[k]));
        json_object_object_add(o, "face_box", box);
        for (int k = 0; k < FACE_MESH_LANDMARKS; k++) {
            json_object *pt = json_object_new_array();
            json_object_array_add(pt, num(p->lm[k][0]));
            json_object_array_add(pt, num(p->lm[k][1]));
            json_object_array_add(lm, pt);
        }
        json_object_object_add(o, "landmarks", lm);
        json_object_object_add(o, "reprojection_rms_px", num(p->fit.rms_px));
        json_object_object_add(o, "reprojection_max_px", num(p->fit.max_px));
        json_object_object_add(o, "focal_px", num(p->fit.cam.f));
        json_object_object_add(o, "yaw_deg", num(p->yaw));
        json_object_object_add(o, "pitch_deg", num(p->pitch));
        json_object_object_add(o, "roll_deg", num(p->roll));
        json_object_object_add(o, "covered", num(p->covered));
        json_object *bs = json_object_new_object();
        for (int s = 0; s < p->fit.nshapes; s++)
            if (p->fit.weight[s] > 0.005f) json_object_object_add(bs, p->shape_name[s], num(p->fit.weight[s]));
        json_object_object_add(o, "blend_shapes", bs);
        json_object *tm = json_object_new_object();
        json_object_object_add(tm, "read", num(p->t_read));
        json_object_object_add(tm, "detect", num(p->t_detect));
        json_object_object_add(tm, "fit", num(p->t_fit));
        json_object_object_add(tm, "project", num(p->t_project));
        json_object_object_add(o, "seconds", tm);
        json_object_array_add(ph, o);
    }
    json_object_object_add(root, "photos", ph);
    json_object_object_add(root, "size", json_object_new_int(r->size));
    json_object_object_add(root, "coverage", num(r->coverage_share));
    json_object_object_add(root, "in_gamut", num(r->in_gamut));
    json_object_object_add(root, "in_gamut_seen", num(r->in_gamut_seen));
    json_object_object_add(root, "unmix", json_object_new_string(r->chromaticity ? "chromaticity" : "luminance"));
    json_object_object_add(root, "balance", json_object_new_string(r->balance_gamut ? "gamut" : "library"));
    json_object_object_add(root, "skin", num(r->skin_share));
    json_object_object_add(root, "mirror_filled_texels", json_object_new_int64((int64_t)r->mirrored));
    json_object_object_add(root, "outlier_texels", json_object_new_int64((int64_t)r->outliers));
    json_object_object_add(root, "inconsistent_texels", json_object_new_int64((int64_t)r->inconsistent));
    json_object *hb = json_object_new_object(), *mel = json_object_new_object();
    for (int k = 0; k < CAP_NREGIONS; k++) {
        json_object_object_add(hb, cap_region_names[k], num(r->region_hb[k]));
        json_object_object_add(mel, cap_region_names[k], num(r->region_mel[k]));
    }
    json_object_object_add(root, "hemoglobin", hb);
    json_object_object_add(root, "melanin", mel);
    json_object_object_add(root, "lips_forehead_hemoglobin", num(r->region_hb[3] / r->region_hb[0]));
    json_object *g = json_object_new_array();
    for (int c = 0; c < 3; c++) json_object_array_add(g, num(r->gains[c]));
    json_object_object_add(root, "gains", g);
    json_object_object_add(root, "exposure", num(r->exposure));
    json_object *tm = json_object_new_object();
    json_object_object_add(tm, "model_load", num(r->t_model));
    json_object_object_add(tm, "balance", num(r->t_balance));
    json_object_object_add(tm, "unmix", num(r->t_unmix));
    json_object_object_add(tm, "fill", num(r->t_fill));
    json_object_object_add(tm, "total", num(r->t_total));
    json_object_object_add(root, "seconds", tm);
    char *s = strdup(json_object_to_json_string_ext(root, JSON_C_TO_STRING_PRETTY | JSON_C_TO_STRING_NOSLASHESCAPE));
    json_object_put(root);
    return s;
}
