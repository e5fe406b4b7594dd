/* The view and the camera: rnd_view's defaults and ranges, the look-at
 * camera that fits the heads in a row, projection of mesh points and of the
 * colour chart's patches into the frame, the chart card's geometry and the
 * rectangle the heads can cover. No GL. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "rnd_internal.h"

void rnd__view_defaults(const rnd_view *in, rnd_view *v)
{
    memset(v, 0, sizeof *v);
    if (in) *v = *in;
    if (v->width <= 0) v->width = 512;
    if (v->height <= 0) v->height = 512;
    if (v->fov_deg <= 0.0f) v->fov_deg = 25.0f;
    if (v->heads <= 0) v->heads = 1;
    if (v->sss_width <= 0.0f) v->sss_width = 1.0f;
    if (v->sss_taps <= 0) v->sss_taps = SSS_SAMPLES;
    if (v->exposure <= 0.0f) v->exposure = 1.0f;
    if (v->msaa <= 0) v->msaa = 4;
    v->chart = v->chart != 0;
    v->hide_parts = v->hide_parts != 0;
    v->no_sss = v->no_sss != 0;
    v->no_specular = v->no_specular != 0;
    v->static_hemoglobin = v->static_hemoglobin != 0;
    v->rig_per_fragment = v->rig_per_fragment != 0;
    if (v->arkit_curves) {
        float ypr[3];
        if (face_arkit_head(v->arkit_curves, ypr, NULL, 0) == 0) {
            v->head_yaw = ypr[0];
            v->head_pitch = ypr[1];
            v->head_roll = ypr[2];
        } else { /* rnd__view_check reports it */
            v->head_yaw = NAN;
        }
    }
}

int rnd__view_check(const rnd_view *v, char *err, size_t errlen)
{
    if (v->width > RND_MAX_SIDE || v->height > RND_MAX_SIDE)
        return rnd__err(err, errlen, RIG_ERANGE, "view: size %dx%d exceeds %d per side", v->width, v->height,
                        RND_MAX_SIDE);
    char cam[200];
    if (rig_camera_check(v->yaw_deg, v->pitch_deg, v->distance, cam, sizeof cam) < 0)
        return rnd__err(err, errlen, RIG_ERANGE, "view: %s", cam);
    if (!isfinite(v->head_yaw) || !isfinite(v->head_pitch) || !isfinite(v->head_roll) ||
        fabsf(v->head_yaw) > (float)M_PI || fabsf(v->head_pitch) > (float)M_PI || fabsf(v->head_roll) > (float)M_PI)
        return rnd__err(err, errlen, RIG_ERANGE, "view: head yaw %g / pitch %g / roll %g rad must be within ±pi",
                        (double)v->head_yaw, (double)v->head_pitch, (double)v->head_roll);
    if (!isfinite(v->fov_deg) || v->fov_deg < 1.0f || v->fov_deg > 120.0f)
        return rnd__err(err, errlen, RIG_ERANGE, "view: fov %g is not in [1, 120] degrees", (double)v->fov_deg);
    if (v->heads > RND_MAX_HEADS)
        return rnd__err(err, errlen, RIG_ERANGE, "view: %d heads; at most %d", v->heads, RND_MAX_HEADS);
    if (v->sss_taps < 3 || v->sss_taps > SSS_SAMPLES_MAX || v->sss_taps % 2 == 0)
        return rnd__err(err, errlen, RIG_ERANGE, "view: sss_taps %d must be odd and in [3, %d]", v->sss_taps,
                        SSS_SAMPLES_MAX);
    if (!isfinite(v->sss_width) || v->sss_width > 20.0f || !isfinite(v->exposure) || v->exposure > 100.0f)
        return rnd__err(err, errlen, RIG_ERANGE, "view: sss_width %g / exposure %g out of range",
                        (double)v->sss_width, (double)v->exposure);
    if (v->msaa != 1 && v->msaa != 2 && v->msaa != 4)
        return rnd__err(err, errlen, RIG_ERANGE, "view: msaa %d must be 1, 2 or 4 samples", v->msaa);
    if (v->show_albedo < 0 || v->show_albedo > 2)
        return rnd__err(err, errlen, RIG_ERANGE, "view: show_albedo %d is not 0, 1 or 2", v->show_albedo);
    if (v->tonemap != RND_TONEMAP_NEUTRAL && v->tonemap != RND_TONEMAP_FILMIC)
        return rnd__err(err, errlen, RIG_ERANGE, "view: tone map %d is not neutral (0) or filmic (1)", v->tonemap);
    return 0;
}

/* ------------------------------------------------------------------ */
/* Camera                                                              */

/* The head's bounding box (ICT skin, LAYOUT.md): the look-at point is its
 * centre and the fit keeps the whole box in view. */
const float rnd__head_centre[3] = { 0.0f, -0.024f, 0.02f };
const float rnd__head_half_h = 0.185f, rnd__head_half_w = 0.135f;
/* Heads in a row, 0.3 m apart: ears of neighbours do not touch. */
const float rnd__head_spacing = 0.30f;

static void mat_identity(float *m)
{
    memset(m, 0, 16 * sizeof *m);
    m[0] = m[5] = m[10] = m[15] = 1.0f;
}

void rnd__camera_make(const rnd_view *in, int nheads, rnd__camera *c)
{
    rnd_view v;
    rnd__view_defaults(in, &v);
    if (nheads < 1) nheads = 1;
    if (nheads > RND_MAX_HEADS) nheads = RND_MAX_HEADS;
    memset(c, 0, sizeof *c);
    /* The chart takes the slot after the last head. */
    nheads += v.chart;
    c->slots = nheads;
    c->width = v.width;
    c->height = v.height;
    float ypr[3] = { v.head_yaw, v.head_pitch, v.head_roll };
    face_arkit_head_matrix(ypr, c->head_pose);
    float aspect = (float)v.width / (float)v.height;
    float t = tanf(v.fov_deg * 0.5f * (float)M_PI / 180.0f);
    for (int i = 0; i < nheads; i++) {
        c->head_offset[i][0] = ((float)i - 0.5f * (float)(nheads - 1)) * rnd__head_spacing;
        c->head_offset[i][1] = 0.0f;
        c->head_offset[i][2] = 0.0f;
    }
    float d = v.distance;
    if (d <= 0.0f) {
        float hw = rnd__head_half_w + 0.5f * (float)(nheads - 1) * rnd__head_spacing;
        float dh = rnd__head_half_h / t, dw = hw / (t * aspect);
        /* The face's front is ~0.11 m nearer than the box centre. */
        d = (dh > dw ? dh : dw) + 0.11f;
    }
    /* In a row, each head turns to face the eye, as in the paper's figure 1. */
    for (int i = 0; i < nheads; i++) c->head_yaw[i] = atan2f(-c->head_offset[i][0], d);
    float yaw = v.yaw_deg * (float)M_PI / 180.0f, pitch = v.pitch_deg * (float)M_PI / 180.0f;
    float eye[3] = { rnd__head_centre[0] + d * sinf(yaw) * cosf(pitch), rnd__head_centre[1] + d * sinf(pitch),
                     rnd__head_centre[2] + d * cosf(yaw) * cosf(pitch) };
    /* Look-at: f forward, s right, u up. */
    float f[3] = { rnd__head_centre[0] - eye[0], rnd__head_centre[1] - eye[1], rnd__head_centre[2] - eye[2] };
    float fl = sqrtf(f[0] * f[0] + f[1] * f[1] + f[2] * f[2]);
    for (int i = 0; i < 3; i++) f[i] /= fl;
    float up[3] = { 0, 1, 0 };
    float s[3] = { f[1] * up[2] - f[2] * up[1], f[2] * up[0] - f[0] * up[2], f[0] * up[1] - f[1] * up[0] };
    float sl = sqrtf(s[0] * s[0] + s[1] * s[1] + s[2] * s[2]);
    for (int i = 0; i < 3; i++) s[i] /= sl;
    float u[3] = { s[1] * f[2] - s[2] * f[1], s[2] * f[0] - s[0] * f[2], s[0] * f[1] - s[1] * f[0] };
    float *m = c->view;
    mat_identity(m);
    m[0] = s[0]; m[4] = s[1]; m[8] = s[2];
    m[1] = u[0]; m[5] = u[1]; m[9] = u[2];
    m[2] = -f[0]; m[6] = -f[1]; m[10] = -f[2];
    m[12] = -(s[0] * eye[0] + s[1] * eye[1] + s[2] * eye[2]);
    m[13] = -(u[0] * eye[0] + u[1] * eye[1] + u[2] * eye[2]);
    m[14] = (f[0] * eye[0] + f[1] * eye[1] + f[2] * eye[2]);
    float n = 0.02f, fa = d + 2.0f + 0.5f * (float)nheads * rnd__head_spacing;
    float *p = c->proj;
    memset(p, 0, 16 * sizeof *p);
    p[0] = 1.0f / (t * aspect);
    p[5] = 1.0f / t;
    p[10] = -(fa + n) / (fa - n);
    p[11] = -1.0f;
    p[14] = -2.0f * fa * n / (fa - n);
    c->focal_px = 0.5f * (float)v.height / t;
}

void rnd__mat_mul(const float *a, const float *b, float *o)
{
    float r[16];
    for (int c = 0; c < 4; c++)
        for (int rr = 0; rr < 4; rr++) {
            float acc = 0;
            for (int k = 0; k < 4; k++) acc += a[k * 4 + rr] * b[c * 4 + k];
            r[c * 4 + rr] = acc;
        }
    memcpy(o, r, sizeof r);
}

void rnd__model_view(const rnd__camera *c, int head, float *mv)
{
    /* model = T(offset + centre) · R_y(yaw) · T(-centre): turn about the head's centre. */
    float cy = cosf(c->head_yaw[head]), sy = sinf(c->head_yaw[head]);
    float model[16];
    mat_identity(model);
    model[0] = cy;
    model[8] = sy;
    model[2] = -sy;
    model[10] = cy;
    float cx = rnd__head_centre[0], cz = rnd__head_centre[2];
    model[12] = c->head_offset[head][0] + cx - (cy * cx + sy * cz);
    model[13] = c->head_offset[head][1];
    model[14] = c->head_offset[head][2] + cz - (-sy * cx + cy * cz);
    rnd__mat_mul(model, c->head_pose, model);
    rnd__mat_mul(c->view, model, mv);
}

/* Point p of head slot `slot` to pixels (row 0 at the top); RIG_ERANGE
 * behind the camera. */
static int slot_to_pixels(const rnd_view *view, int nheads, int slot, const float p[3], float *px, float *py)
{
    rnd__camera c;
    rnd__camera_make(view, nheads, &c);
    float mv[16], mvp[16];
    rnd__model_view(&c, slot, mv);
    rnd__mat_mul(c.proj, mv, mvp);
    float x = p[0], y = p[1], z = p[2];
    float cx = mvp[0] * x + mvp[4] * y + mvp[8] * z + mvp[12];
    float cy = mvp[1] * x + mvp[5] * y + mvp[9] * z + mvp[13];
    float cw = mvp[3] * x + mvp[7] * y + mvp[11] * z + mvp[15];
    if (cw <= 1e-6f) return RIG_ERANGE;
    *px = (cx / cw * 0.5f + 0.5f) * (float)c.width;
    *py = (1.0f - (cy / cw * 0.5f + 0.5f)) * (float)c.height;
    return 0;
}

int rnd_view_project(const rnd_view *view, int nheads, int head, const float p[3], float *px, float *py)
{
    if (!p || !px || !py || head < 0 || head >= (nheads < 1 ? 1 : nheads)) return RIG_EINVAL;
    return slot_to_pixels(view, nheads, head, p, px, py);
}

/* ColorChecker Classic, X-Rite's published sRGB (D65) values, patch 1
 * ("dark skin") to 24 ("black"), row by row as on the card. */
const uint8_t rnd_chart_srgb[24][3] = {
    { 115, 82, 68 },   { 194, 150, 130 }, { 98, 122, 157 },  { 87, 108, 67 },   { 133, 128, 177 }, { 103, 189, 170 },
    { 214, 126, 44 },  { 80, 91, 166 },   { 193, 90, 99 },   { 94, 60, 108 },   { 157, 188, 64 },  { 224, 163, 46 },
    { 56, 61, 150 },   { 70, 148, 73 },   { 175, 54, 60 },   { 231, 199, 31 },  { 187, 86, 149 },  { 8, 133, 161 },
    { 243, 243, 242 }, { 200, 200, 200 }, { 160, 160, 160 }, { 122, 122, 121 }, { 85, 85, 85 },    { 52, 52, 52 },
};
/* The card: 6×4 patches of 36 mm with 6 mm gaps on a black backing, at
 * the depth of the face's front so it is lit and exposed like the skin. */
#define CHART_PATCH 0.036f
#define CHART_GAP 0.006f
#define CHART_Z 0.09f

static void chart_patch_centre(int k, float out[3])
{
    int row = k / 6, col = k % 6;
    out[0] = rnd__head_centre[0] + ((float)col - 2.5f) * (CHART_PATCH + CHART_GAP);
    out[1] = rnd__head_centre[1] + (1.5f - (float)row) * (CHART_PATCH + CHART_GAP);
    out[2] = CHART_Z;
}

int rnd_view_chart_patch(const rnd_view *view, int nheads, int k, float *px, float *py)
{
    if (!view || !view->chart || k < 0 || k >= 24 || nheads < 1 || nheads > RND_MAX_HEADS) return RIG_EINVAL;
    float c[3];
    chart_patch_centre(k, c);
    return slot_to_pixels(view, nheads, nheads, c, px, py);
}

/* The chart card: the backing, then 24 patches, two triangles each, in
 * the card's own frame (drawn in the chart slot). */
void rnd__chart_card(float q[RND__CHART_VERTICES * 3])
{
    for (int k = 0; k < 25; k++) {
        float c[3], h;
        if (k == 0) {
            c[0] = rnd__head_centre[0];
            c[1] = rnd__head_centre[1];
            c[2] = CHART_Z - 0.001f;
        } else {
            chart_patch_centre(k - 1, c);
        }
        float hw = k == 0 ? 3.0f * (CHART_PATCH + CHART_GAP) + CHART_GAP : 0.5f * CHART_PATCH;
        h = k == 0 ? 2.0f * (CHART_PATCH + CHART_GAP) + CHART_GAP : 0.5f * CHART_PATCH;
        const float cx[6] = { -1, 1, 1, -1, 1, -1 }, cy[6] = { -1, -1, 1, -1, 1, 1 };
        for (int v = 0; v < 6; v++) {
            q[(k * 6 + v) * 3 + 0] = c[0] + cx[v] * hw;
            q[(k * 6 + v) * 3 + 1] = c[1] + cy[v] * h;
            q[(k * 6 + v) * 3 + 2] = c[2];
        }
    }
}

/* Display sRGB of the background: a neutral dark grey. */
const uint8_t rnd__background[3] = { 38, 40, 46 };
void rnd_background_srgb(uint8_t rgb[3]) { memcpy(rgb, rnd__background, 3); }

/* The pixels the heads can cover, in window coordinates (x0, y0, x1, y1;
 * y up): the mesh's box padded by 5 cm (room for the blend shapes, the
 * mouth and the parts) through each head's model-view-projection, every
 * corner of it. The passes after the G pass are scissored to it (the
 * background outside needs no resolve, scattering or tone map). The whole
 * frame when a corner is behind the camera or the chart is drawn. */
void rnd__heads_rect(const rnd_renderer *r, const rnd__camera *cam, const frame_key *k, int rect[4])
{
    const rnd_view *v = &k->view;
    rect[0] = 0;
    rect[1] = 0;
    rect[2] = v->width;
    rect[3] = v->height;
    if (v->chart) return;
    const float pad = 0.05f;
    float x0 = 1e30f, y0 = 1e30f, x1 = -1e30f, y1 = -1e30f;
    for (int hi = 0; hi < k->nheads; hi++) {
        float mv[16], mvp[16];
        rnd__model_view(cam, hi, mv);
        rnd__mat_mul(cam->proj, mv, mvp);
        for (int c = 0; c < 8; c++) {
            float p[3];
            for (int a = 0; a < 3; a++) p[a] = (c >> a) & 1 ? r->bbox_max[a] + pad : r->bbox_min[a] - pad;
            float cx = mvp[0] * p[0] + mvp[4] * p[1] + mvp[8] * p[2] + mvp[12];
            float cy = mvp[1] * p[0] + mvp[5] * p[1] + mvp[9] * p[2] + mvp[13];
            float cw = mvp[3] * p[0] + mvp[7] * p[1] + mvp[11] * p[2] + mvp[15];
            if (cw <= 1e-3f) return;
            float px = (cx / cw * 0.5f + 0.5f) * (float)v->width, py = (cy / cw * 0.5f + 0.5f) * (float)v->height;
            x0 = px < x0 ? px : x0;
            x1 = px > x1 ? px : x1;
            y0 = py < y0 ? py : y0;
            y1 = py > y1 ? py : y1;
        }
    }
    int ix0 = (int)floorf(x0) - 2, iy0 = (int)floorf(y0) - 2, ix1 = (int)ceilf(x1) + 2, iy1 = (int)ceilf(y1) + 2;
    rect[0] = ix0 < 0 ? 0 : ix0 > v->width ? v->width : ix0;
    rect[1] = iy0 < 0 ? 0 : iy0 > v->height ? v->height : iy0;
    rect[2] = ix1 < rect[0] ? rect[0] : ix1 > v->width ? v->width : ix1;
    rect[3] = iy1 < rect[1] ? rect[1] : iy1 > v->height ? v->height : iy1;
}
