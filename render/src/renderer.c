/* The renderer: GL objects, the per-frame pipeline of MODEL.md section 6,
 * the frame cache, PBO readback and the UV-space mode.
 *
 * Frame pipeline (each step skipped when the view does not need it):
 *
 *   states ──► blend (TF, per head, only if a shape is active)
 *          └─► Σ wΔb, Σ wΔs at Bw×Bh (CPU, per head, only if changed)
 *   G pass: heads ──► diffuse irradiance+depth | albedo | specular (MRT)
 *   SSS:    diffuse ─H─► tmp ─V─► diffuse'           (if view->no_sss == 0)
 *   (G pass into 4x multisampled targets, resolved per covered sample)
 *   composite: diffuse'·albedo + specular ─► tone map ─► sRGB8 ─► PBO
 * The eyes and mouth (data/face/ict_eyes_mouth.gltf) share the skin's
 * buffers and blend pass; the colour chart is drawn in the G pass too.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "rnd_internal.h"

#define MAX_SUBJECTS 8
/* Default samples of the SSS kernel: centre plus 8 a side. Chosen from
 * `blush bench pareto` (docs/PARETO.md): at 512² against a 2048² render
 * with 33 taps, 7, 11, 17, 25 and 33 taps all give ΔE2000 mean 0.292-0.294
 * and PSNR 42.9-43.0 dB, while the time grows with the taps (25.9, 27.7,
 * 31.0, 35.9, 39.9 ms on llvmpipe); 17 keeps a margin for renders larger
 * than the face's diffusion width in pixels at 14 % less than 25. */
#define SSS_SAMPLES 17
/* The shader's kernel array holds 33 (rnd_view.sss_taps is 3..33, odd). */
#define SSS_SAMPLES_MAX 33
/* UV mode renders in bands of at most this many texels (16M: 256 MB of
 * RGBA32F), so a 16384² subject does not need a 4 GB target. */
#define UV_BAND_TEXELS (1 << 24)

typedef struct gpu_subject {
    const rig_subject *s;
    const float *neutral; /* guards against a reused pointer */
    int width, height, nbases;
    GLuint hn, h0, cm;
    GLuint hnh0; /* RG32F (Hn, H0) for the G pass: one fetch where there were two */
    float hn_mean, cm_mean, h0_mean;
    uint64_t used;
} gpu_subject;

/* What a frame depends on, compared with memcmp (zeroed before filling). */
typedef struct frame_key {
    const rig_subject *s;
    const float *neutral;
    int nheads;
    rig_resolved rs[RND_MAX_HEADS];
    float shape_w[RND_MAX_HEADS][FACE_MESH_MAX_SHAPES];
    rnd_view view;
} frame_key;

typedef struct cache_entry {
    int valid;
    frame_key key;
    uint8_t *rgb;
    size_t cap;
    uint64_t used;
} cache_entry;

typedef struct pbo_slot {
    int ticket;  /* 0: free */
    int cached;  /* pixels already in cpu (frame-cache hit) */
    GLuint pbo;
    size_t pbo_cap;
    GLsync fence;
    int w, h;
    uint8_t *cpu;
    size_t cpu_cap;
    frame_key key;
} pbo_slot;

typedef struct head_slot {
    GLuint basis; /* RG32F Bw×Bh */
    int bw, bh;
    const rig_subject *key_s; /* what the texture holds */
    rig_resolved key_rs;
    int key_valid;
    GLuint buf[2], tbo[2];    /* blended positions, ping-pong */
    GLuint nbuf, ntbo;        /* normals of the frame's positions (normals.vert.glsl) */
    float b_mean, s_mean;     /* means of Σ wΔb, Σ wΔs (the back of the head's fill) */
    GLuint bsv_buf;           /* the basis sum per vertex (vertex_basis): attribute 3, 4 floats each */
    int bsv_nverts;           /* vertices the buffer was made for */
    float *rg;                /* bw*bh*2: the sum on the CPU, for whichever upload is asked later */
    int tex_ok, bsv_ok;       /* the texture / vertex buffer hold the key's sum */
} head_slot;

struct rnd_renderer {
    rnd_options opt;
    char mesh_path[1024];
    char parts_path[1024]; /* empty: look beside the mesh */
    face_expressions expr;
    pthread_t owner;
    int gl_ready;
    rnd__egl egl;
    rnd_stats stats;
    uint64_t clock;
    int next_ticket;

    GLuint p_blend, p_uv, p_sss, p_comp, p_resolve, p_chart, p_normals;
    GLuint p_chart_packed, p_resolve_packed; /* the one-target multisampled G buffer */
    /* The face program by rig sampling (RIG_MODE: 0 none, the benchmark's
     * baseline; 1 per vertex, the default; 2 per fragment, the reference)
     * and G buffer (plain, packed). llvmpipe runs every side of a branch
     * under a mask, so the modes are compiled apart rather than switched
     * by a uniform: made on first use (face_program). */
    GLuint p_face[3][2];
    int ms_packed; /* t_ms[0] is the packed RGBA32UI G buffer (t_ms[1], t_ms[2] unused) */
    GLuint vao_empty;

    /* mesh */
    face_mesh *mesh;
    face_parts *parts; /* NULL: no eyes and mouth file */
    int mesh_gpu;
    int nverts, nidx;
    int nskin;        /* skin vertices (prims 0, 1); the parts follow */
    int nidx_skin;    /* indices of the skin alone (the first ones) */
    float *skin_uv;   /* nskin*2: each skin vertex's shading UV (a_uv), for vertex_basis */
    float eye_c[2][4], eye_g[2][4]; /* shader uniforms of the two eyeballs */
    GLuint vao_chart, vbo_chart;
    float bbox_min[3], bbox_max[3];
    GLuint vao_face, vbo_attr, ebo;
    GLuint buf_base, tbo_base, buf_deltas, tbo_deltas;
    GLuint buf_range, tbo_range, buf_tris, tbo_tris;
    GLuint tf; /* transform feedback object */

    GLuint lut;
    GLuint zero_tex; /* 1×1 zero for a subject without melanin */

    /* frame targets */
    int fw, fh;
    GLuint t_diffuse, t_albedo, t_spec, t_depth, t_tmp, t_diffuse2, t_final;
    GLuint fbo_g, fbo_tmp, fbo_d2, fbo_final;
    int ms_samples;                 /* of the multisampled G buffer; 0: none */
    GLuint t_ms[3], t_ms_depth, fbo_ms;
    int last_w, last_h, last_sss, have_last, last_heads;
    GLuint last_pos_buf[RND_MAX_HEADS]; /* buffer holding each head's positions */

    /* UV mode target */
    int uw, uh;
    GLuint t_uv, fbo_uv;

    float kernel[SSS_SAMPLES_MAX][4];
    int kernel_taps; /* samples in kernel[] */

    head_slot heads[RND_MAX_HEADS];
    gpu_subject subjects[MAX_SUBJECTS];
    cache_entry cache[RND_FRAME_CACHE];
    pbo_slot ring[RND_MAX_INFLIGHT];
};

/* ------------------------------------------------------------------ */
/* Small utilities                                                     */

static void logline(rnd_renderer *r, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static void logline(rnd_renderer *r, const char *fmt, ...)
{
    if (r->opt.quiet) return;
    char buf[512];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf, sizeof buf, fmt, ap);
    va_end(ap);
    if (r->opt.log)
        r->opt.log(r->opt.log_ud, buf);
    else
        fprintf(stderr, "rnd: %s\n", buf);
}

static int check_thread(rnd_renderer *r, char *err, size_t errlen)
{
    if (r->gl_ready && !pthread_equal(r->owner, pthread_self()))
        return rnd__err(err, errlen, RIG_EINVAL,
                        "renderer: called from a thread that does not own its GL context");
    return 0;
}

static void view_defaults(const rnd_view *in, rnd_view *v)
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
        } else { /* view_check reports it */
            v->head_yaw = NAN;
        }
    }
}

static int view_check(const rnd_view *v, char *err, size_t errlen)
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
static const float HEAD_CENTRE[3] = { 0.0f, -0.024f, 0.02f };
static const float HEAD_HALF_H = 0.185f, HEAD_HALF_W = 0.135f;
/* Heads in a row, 0.3 m apart: ears of neighbours do not touch. */
static const float HEAD_SPACING = 0.30f;

static void mat_identity(float *m)
{
    memset(m, 0, 16 * sizeof *m);
    m[0] = m[5] = m[10] = m[15] = 1.0f;
}

void rnd__camera_make(const rnd_view *in, int nheads, rnd__camera *c)
{
    rnd_view v;
    view_defaults(in, &v);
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
        c->head_offset[i][0] = ((float)i - 0.5f * (float)(nheads - 1)) * HEAD_SPACING;
        c->head_offset[i][1] = 0.0f;
        c->head_offset[i][2] = 0.0f;
    }
    float d = v.distance;
    if (d <= 0.0f) {
        float hw = HEAD_HALF_W + 0.5f * (float)(nheads - 1) * HEAD_SPACING;
        float dh = HEAD_HALF_H / t, dw = hw / (t * aspect);
        /* The face's front is ~0.11 m nearer than the box centre. */
        d = (dh > dw ? dh : dw) + 0.11f;
    }
    /* In a row, each head turns to face the eye, as in the paper's figure 1. */
    for (int i = 0; i < nheads; i++) c->head_yaw[i] = atan2f(-c->head_offset[i][0], d);
    float yaw = v.yaw_deg * (float)M_PI / 180.0f, pitch = v.pitch_deg * (float)M_PI / 180.0f;
    float eye[3] = { HEAD_CENTRE[0] + d * sinf(yaw) * cosf(pitch), HEAD_CENTRE[1] + d * sinf(pitch),
                     HEAD_CENTRE[2] + d * cosf(yaw) * cosf(pitch) };
    /* Look-at: f forward, s right, u up. */
    float f[3] = { HEAD_CENTRE[0] - eye[0], HEAD_CENTRE[1] - eye[1], HEAD_CENTRE[2] - eye[2] };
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
    float n = 0.02f, fa = d + 2.0f + 0.5f * (float)nheads * HEAD_SPACING;
    float *p = c->proj;
    memset(p, 0, 16 * sizeof *p);
    p[0] = 1.0f / (t * aspect);
    p[5] = 1.0f / t;
    p[10] = -(fa + n) / (fa - n);
    p[11] = -1.0f;
    p[14] = -2.0f * fa * n / (fa - n);
    c->focal_px = 0.5f * (float)v.height / t;
}

static void mat_mul(const float *a, const float *b, float *o)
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

static void model_view(const rnd__camera *c, int head, float *mv)
{
    /* model = T(offset + centre) · R_y(yaw) · T(-centre): turn about the head's centre. */
    float cy = cosf(c->head_yaw[head]), sy = sinf(c->head_yaw[head]);
    float model[16];
    mat_identity(model);
    model[0] = cy;
    model[8] = sy;
    model[2] = -sy;
    model[10] = cy;
    float cx = HEAD_CENTRE[0], cz = HEAD_CENTRE[2];
    model[12] = c->head_offset[head][0] + cx - (cy * cx + sy * cz);
    model[13] = c->head_offset[head][1];
    model[14] = c->head_offset[head][2] + cz - (-sy * cx + cy * cz);
    mat_mul(model, c->head_pose, model);
    mat_mul(c->view, model, mv);
}

int rnd_view_project(const rnd_view *view, int nheads, int head, const float p[3], float *px, float *py)
{
    if (!p || !px || !py || head < 0 || head >= (nheads < 1 ? 1 : nheads)) return RIG_EINVAL;
    rnd__camera c;
    rnd__camera_make(view, nheads, &c);
    float mv[16], mvp[16];
    model_view(&c, head, mv);
    mat_mul(c.proj, mv, mvp);
    float x = p[0], y = p[1], z = p[2];
    float cx = mvp[0] * x + mvp[4] * y + mvp[8] * z + mvp[12];
    float cy = mvp[1] * x + mvp[5] * y + mvp[9] * z + mvp[13];
    float cw = mvp[3] * x + mvp[7] * y + mvp[11] * z + mvp[15];
    if (cw <= 1e-6f) return RIG_ERANGE;
    *px = (cx / cw * 0.5f + 0.5f) * (float)c.width;
    *py = (1.0f - (cy / cw * 0.5f + 0.5f)) * (float)c.height;
    return 0;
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
    out[0] = HEAD_CENTRE[0] + ((float)col - 2.5f) * (CHART_PATCH + CHART_GAP);
    out[1] = HEAD_CENTRE[1] + (1.5f - (float)row) * (CHART_PATCH + CHART_GAP);
    out[2] = CHART_Z;
}

int rnd_view_chart_patch(const rnd_view *view, int nheads, int k, float *px, float *py)
{
    if (!view || !view->chart || k < 0 || k >= 24 || nheads < 1 || nheads > RND_MAX_HEADS) return RIG_EINVAL;
    float c[3];
    chart_patch_centre(k, c);
    rnd__camera cam;
    rnd__camera_make(view, nheads, &cam);
    float mv[16], mvp[16];
    model_view(&cam, nheads, mv);
    mat_mul(cam.proj, mv, mvp);
    float cx = mvp[0] * c[0] + mvp[4] * c[1] + mvp[8] * c[2] + mvp[12];
    float cy = mvp[1] * c[0] + mvp[5] * c[1] + mvp[9] * c[2] + mvp[13];
    float cw = mvp[3] * c[0] + mvp[7] * c[1] + mvp[11] * c[2] + mvp[15];
    if (cw <= 1e-6f) return RIG_ERANGE;
    *px = (cx / cw * 0.5f + 0.5f) * (float)cam.width;
    *py = (1.0f - (cy / cw * 0.5f + 0.5f)) * (float)cam.height;
    return 0;
}

/* Display sRGB of the background: a neutral dark grey. */
static const uint8_t BACKGROUND[3] = { 38, 40, 46 };
void rnd_background_srgb(uint8_t rgb[3]) { memcpy(rgb, BACKGROUND, 3); }

/* ------------------------------------------------------------------ */
/* Lifetime                                                            */

int rnd_renderer_create(const rnd_options *opt, rnd_renderer **out, char *err, size_t errlen)
{
    if (!out) return rnd__err(err, errlen, RIG_EINVAL, "renderer: NULL output");
    *out = NULL;
    rnd_renderer *r = calloc(1, sizeof *r);
    if (!r) return rnd__err(err, errlen, RIG_ENOMEM, "renderer: out of memory");
    if (opt) r->opt = *opt;
    r->opt.mesh_path = NULL;
    r->opt.parts_path = NULL;
    r->opt.expressions_path = NULL;
    snprintf(r->mesh_path, sizeof r->mesh_path, "%s",
             opt && opt->mesh_path ? opt->mesh_path : face_mesh_default_path());
    if (opt && opt->parts_path) snprintf(r->parts_path, sizeof r->parts_path, "%s", opt->parts_path);
    int rc = 0;
    if (opt && opt->expressions_path) {
        rc = face_expressions_load(opt->expressions_path, &r->expr, err, errlen);
        if (rc < 0) goto fail;
    } else {
        r->expr = *face_expressions_default();
    }
    r->next_ticket = 1;
    if (r->opt.eager) {
        rc = rnd_renderer_init_gl(r, err, errlen);
        if (rc < 0) goto fail;
    }
    *out = r;
    return 0;
fail:
    rnd_renderer_destroy(r);
    return rc;
}

static void delete_targets(rnd_renderer *r)
{
    GLuint tex[] = { r->t_diffuse, r->t_albedo, r->t_spec, r->t_depth, r->t_tmp, r->t_diffuse2, r->t_final };
    glDeleteTextures(sizeof tex / sizeof tex[0], tex);
    GLuint fb[] = { r->fbo_g, r->fbo_tmp, r->fbo_d2, r->fbo_final };
    glDeleteFramebuffers(4, fb);
    r->t_diffuse = r->t_albedo = r->t_spec = r->t_depth = r->t_tmp = r->t_diffuse2 = r->t_final = 0;
    r->fbo_g = r->fbo_tmp = r->fbo_d2 = r->fbo_final = 0;
    glDeleteTextures(3, r->t_ms);
    glDeleteTextures(1, &r->t_ms_depth);
    glDeleteFramebuffers(1, &r->fbo_ms);
    memset(r->t_ms, 0, sizeof r->t_ms);
    r->t_ms_depth = r->fbo_ms = 0;
    r->ms_samples = 0;
    r->ms_packed = 0;
    r->fw = r->fh = 0;
    r->have_last = 0;
}

static void subject_release(gpu_subject *g)
{
    GLuint t[4] = { g->hn, g->h0, g->cm, g->hnh0 };
    glDeleteTextures(4, t);
    memset(g, 0, sizeof *g);
}

void rnd_renderer_destroy(rnd_renderer *r)
{
    if (!r) return;
    if (r->gl_ready && pthread_equal(r->owner, pthread_self())) {
        for (int i = 0; i < RND_MAX_INFLIGHT; i++) {
            if (r->ring[i].fence) glDeleteSync(r->ring[i].fence);
            if (r->ring[i].pbo) glDeleteBuffers(1, &r->ring[i].pbo);
        }
        for (int i = 0; i < MAX_SUBJECTS; i++)
            if (r->subjects[i].s) subject_release(&r->subjects[i]);
        for (int i = 0; i < RND_MAX_HEADS; i++) {
            head_slot *h = &r->heads[i];
            glDeleteTextures(1, &h->basis);
            glDeleteBuffers(1, &h->bsv_buf);
            glDeleteTextures(2, h->tbo);
            glDeleteTextures(1, &h->ntbo);
            glDeleteBuffers(1, &h->nbuf);
            glDeleteBuffers(2, h->buf);
        }
        delete_targets(r);
        glDeleteTextures(1, &r->t_uv);
        glDeleteFramebuffers(1, &r->fbo_uv);
        GLuint tex[] = { r->tbo_base, r->tbo_deltas, r->tbo_range, r->tbo_tris, r->lut, r->zero_tex };
        glDeleteTextures(sizeof tex / sizeof tex[0], tex);
        GLuint bufs[] = { r->vbo_attr, r->ebo, r->buf_base, r->buf_deltas, r->buf_range, r->buf_tris };
        glDeleteBuffers(sizeof bufs / sizeof bufs[0], bufs);
        glDeleteVertexArrays(1, &r->vao_face);
        glDeleteVertexArrays(1, &r->vao_chart);
        glDeleteBuffers(1, &r->vbo_chart);
        glDeleteVertexArrays(1, &r->vao_empty);
        glDeleteTransformFeedbacks(1, &r->tf);
        GLuint progs[] = { r->p_blend, r->p_uv,    r->p_sss,         r->p_comp,          r->p_resolve,
                            r->p_chart, r->p_normals, r->p_chart_packed, r->p_resolve_packed };
        for (size_t i = 0; i < sizeof progs / sizeof progs[0]; i++)
            if (progs[i]) glDeleteProgram(progs[i]);
        for (int m = 0; m < 3; m++)
            for (int k = 0; k < 2; k++)
                if (r->p_face[m][k]) glDeleteProgram(r->p_face[m][k]);
        rnd__egl_close(&r->egl);
    } else if (r->gl_ready) {
        /* Another thread cannot make the context current while its owner may
         * hold it; leak the GL objects rather than race. Documented misuse. */
        fprintf(stderr, "rnd: renderer destroyed off its GL thread; GL objects leaked\n");
    }
    for (int i = 0; i < RND_FRAME_CACHE; i++) free(r->cache[i].rgb);
    for (int i = 0; i < RND_MAX_INFLIGHT; i++) free(r->ring[i].cpu);
    face_parts_free(r->parts);
    face_mesh_free(r->mesh);
    for (int i = 0; i < RND_MAX_HEADS; i++) free(r->heads[i].rg);
    free(r->skin_uv);
    free(r);
}

const char *rnd_renderer_platform(const rnd_renderer *r) { return r && r->gl_ready ? r->egl.platform : ""; }
const char *rnd_renderer_gl_renderer(const rnd_renderer *r) { return r && r->gl_ready ? r->egl.gl_renderer : ""; }
const char *rnd_renderer_gl_version(const rnd_renderer *r) { return r && r->gl_ready ? r->egl.gl_version : ""; }

void rnd_renderer_stats(const rnd_renderer *r, rnd_stats *out)
{
    if (!out) return;
    memset(out, 0, sizeof *out);
    if (!r) return;
    *out = r->stats;
    out->gl_initialized = r->gl_ready;
}

/* The SSS kernel: d'Eon et al.'s six-Gaussian fit of skin's diffusion
 * profile (variances in mm², RGB weights), sampled in 1-D at offsets
 * denser near the centre, each weight the profile integrated over the
 * sample's interval, normalised per channel (colourless). */
static void build_kernel(rnd_renderer *r, int taps)
{
    static const float var[6] = { 0.0064f, 0.0484f, 0.187f, 0.567f, 1.99f, 7.41f };
    static const float wt[6][3] = { { 0.233f, 0.455f, 0.649f }, { 0.100f, 0.336f, 0.344f },
                                    { 0.118f, 0.198f, 0.000f }, { 0.113f, 0.007f, 0.007f },
                                    { 0.358f, 0.004f, 0.000f }, { 0.078f, 0.000f, 0.000f } };
    const float range = 8.0f; /* mm: 3σ of the widest Gaussian */
    const int side = (taps - 1) / 2;
    float off[SSS_SAMPLES_MAX];
    off[0] = 0.0f;
    for (int k = 1; k <= side; k++) {
        float t = (float)k / (float)side;
        off[2 * k - 1] = range * t * t;
        off[2 * k] = -range * t * t;
    }
    float sum[3] = { 0, 0, 0 };
    for (int i = 0; i < taps; i++) {
        /* The interval a sample stands for: half-way to its neighbours. */
        int k = (i + 1) / 2;
        float lo = k == 0 ? 0.0f : range * powf(((float)k - 0.5f) / (float)side, 2.0f);
        float hi = range * powf(((float)k + 0.5f) / (float)side, 2.0f);
        float width = k == 0 ? 2.0f * hi : hi - lo;
        for (int ch = 0; ch < 3; ch++) {
            float p = 0.0f;
            for (int g = 0; g < 6; g++)
                p += wt[g][ch] * expf(-off[i] * off[i] / (2.0f * var[g])) / sqrtf(2.0f * (float)M_PI * var[g]);
            r->kernel[i][ch] = p * width;
            sum[ch] += r->kernel[i][ch];
        }
        r->kernel[i][3] = off[i];
    }
    for (int i = 0; i < taps; i++)
        for (int ch = 0; ch < 3; ch++) r->kernel[i][ch] /= sum[ch];
    r->kernel_taps = taps;
}

/* A program of face.frag.glsl with the given vertex shader file, RIG_MODE
 * and PACKED defined in the prelude of both. */
static GLuint face_variant(const char *name, const char *vs_file, int rig_mode, int packed, char *err, size_t errlen)
{
    char defs[64];
    snprintf(defs, sizeof defs, "%s#define RIG_MODE %d\n", packed ? "#define PACKED 1\n" : "", rig_mode);
    return rnd__program_files(name, vs_file, "face.frag.glsl",
                              packed ? "#extension GL_ARB_shading_language_packing : require\n" : NULL, defs, NULL, 0,
                              err, errlen);
}

/* The face program for a rig mode and G buffer, linked on first use. */
static GLuint face_program(rnd_renderer *r, int rig_mode, int packed, char *err, size_t errlen)
{
    if (r->p_face[rig_mode][packed]) return r->p_face[rig_mode][packed];
    static const char *const names[3][2] = { { "face (no rig)", "face (no rig, packed)" },
                                             { "face", "face (packed)" },
                                             { "face (rig per fragment)", "face (rig per fragment, packed)" } };
    r->p_face[rig_mode][packed] = face_variant(names[rig_mode][packed], "face.vert.glsl", rig_mode, packed, err, errlen);
    return r->p_face[rig_mode][packed];
}

int rnd_renderer_init_gl(rnd_renderer *r, char *err, size_t errlen)
{
    if (!r) return rnd__err(err, errlen, RIG_EINVAL, "renderer: NULL");
    if (r->gl_ready) return check_thread(r, err, errlen);
    int rc = rnd__egl_open(&r->egl, r->opt.platform, r->opt.device_index, err, errlen);
    if (rc < 0) return rc;
    r->owner = pthread_self();
    r->gl_ready = 1;
    logline(r, "EGL platform %s, GL_RENDERER %s, GL_VERSION %s", r->egl.platform, r->egl.gl_renderer,
            r->egl.gl_version);
    static const char *const tf_vars[] = { "v_pos" };
    r->p_blend = rnd__program_files("blend", "blend.vert.glsl", NULL, NULL, NULL, tf_vars, 1, err, errlen);
    if (!r->p_blend) return RIG_EINTERNAL;
    static const char *const tf_nrm[] = { "v_nrm" };
    r->p_normals = rnd__program_files("normals", "normals.vert.glsl", NULL, NULL, NULL, tf_nrm, 1, err, errlen);
    if (!r->p_normals) return RIG_EINTERNAL;
    r->p_uv = rnd__program_files("uv", "quad.vert.glsl", "uv.frag.glsl", NULL, NULL, NULL, 0, err, errlen);
    if (!r->p_uv) return RIG_EINTERNAL;
    r->p_sss = rnd__program_files("sss", "quad.vert.glsl", "sss.frag.glsl", NULL, NULL, NULL, 0, err, errlen);
    if (!r->p_sss) return RIG_EINTERNAL;
    r->p_comp = rnd__program_files("composite", "quad.vert.glsl", "composite.frag.glsl", NULL, NULL, NULL, 0, err, errlen);
    if (!r->p_comp) return RIG_EINTERNAL;
    r->p_resolve = rnd__program_files("resolve", "quad.vert.glsl", "resolve.frag.glsl", NULL, NULL, NULL, 0, err, errlen);
    if (!r->p_resolve) return RIG_EINTERNAL;
    /* The chart never shows skin: its variant has no rig at all. */
    r->p_chart = face_variant("chart", "chart.vert.glsl", 0, 0, err, errlen);
    if (!r->p_chart) return RIG_EINTERNAL;
    if (!face_program(r, 1, 0, err, errlen)) return RIG_EINTERNAL;
    /* Without GL_ARB_shading_language_packing (core in 4.2) the three
     * RGBA16F targets are used: not an error. */
    char perr[512];
    r->p_chart_packed = face_variant("chart (packed)", "chart.vert.glsl", 0, 1, perr, sizeof perr);
    GLuint fp = r->p_chart_packed ? face_program(r, 1, 1, perr, sizeof perr) : 0;
    r->p_resolve_packed =
        fp ? rnd__program_files("resolve (packed)", "quad.vert.glsl", "resolve_packed.frag.glsl",
                                "#extension GL_ARB_shading_language_packing : require\n", NULL, NULL, 0, perr,
                                sizeof perr) : 0;
    if (!r->p_resolve_packed) {
        logline(r, "packed G buffer unavailable (%s); three multisampled targets", perr);
        GLuint pk[3] = { fp, r->p_chart_packed, r->p_resolve_packed };
        for (int i = 0; i < 3; i++)
            if (pk[i]) glDeleteProgram(pk[i]);
        r->p_face[1][1] = r->p_chart_packed = r->p_resolve_packed = 0;
        while (glGetError() != GL_NO_ERROR) {
        }
    }
    glGenVertexArrays(1, &r->vao_empty);
    r->zero_tex = rnd__texture(GL_R32F, 1, 1, GL_NEAREST);
    float zero = 0.0f;
    glTexSubImage2D(GL_TEXTURE_2D, 0, 0, 0, 1, 1, GL_RED, GL_FLOAT, &zero);
    glPixelStorei(GL_UNPACK_ALIGNMENT, 1);
    glPixelStorei(GL_PACK_ALIGNMENT, 1);
    build_kernel(r, SSS_SAMPLES);
    return rnd__gl_check("init", err, errlen);
}

static int ensure_gl(rnd_renderer *r, char *err, size_t errlen)
{
    if (!r->gl_ready) return rnd_renderer_init_gl(r, err, errlen);
    return check_thread(r, err, errlen);
}

/* ------------------------------------------------------------------ */
/* Resources                                                           */

static int ensure_lut(rnd_renderer *r, char *err, size_t errlen)
{
    if (r->lut) return 0;
    rig_error rerr;
    skin_lut *lut = NULL;
    if (skin_lut_default(&lut, &rerr) < 0)
        return rnd__err(err, errlen, rerr.code ? rerr.code : RIG_EIO, "skin LUT: %s", rerr.msg);
    r->lut = rnd__texture(GL_RGB32F, lut->size, lut->size, GL_LINEAR);
    /* Row v of the table is row v of the texture (t = (v + 0.5)/N). */
    glTexSubImage2D(GL_TEXTURE_2D, 0, 0, 0, lut->size, lut->size, GL_RGB, GL_FLOAT, lut->rgb);
    skin_lut_free(lut);
    r->stats.uploads++;
    return rnd__gl_check("LUT upload", err, errlen);
}

static void forget_frames_of(rnd_renderer *r, const rig_subject *s)
{
    for (int i = 0; i < RND_FRAME_CACHE; i++)
        if (r->cache[i].valid && r->cache[i].key.s == s) r->cache[i].valid = 0;
    for (int i = 0; i < RND_MAX_HEADS; i++)
        if (r->heads[i].key_s == s) r->heads[i].key_valid = 0;
}

void rnd_renderer_forget_subject(rnd_renderer *r, const rig_subject *s)
{
    if (!r || !s) return;
    forget_frames_of(r, s);
    if (!r->gl_ready || !pthread_equal(r->owner, pthread_self())) return;
    for (int i = 0; i < MAX_SUBJECTS; i++)
        if (r->subjects[i].s == s) subject_release(&r->subjects[i]);
}

static GLuint upload_map(const float *data, int w, int h)
{
    GLuint t = rnd__texture(GL_R32F, w, h, GL_LINEAR);
    glTexSubImage2D(GL_TEXTURE_2D, 0, 0, 0, w, h, GL_RED, GL_FLOAT, data);
    return t;
}

static int ensure_subject(rnd_renderer *r, const rig_subject *s, gpu_subject **out, char *err, size_t errlen)
{
    *out = NULL;
    GLint maxtex = 0;
    glGetIntegerv(GL_MAX_TEXTURE_SIZE, &maxtex);
    int lru = 0;
    for (int i = 0; i < MAX_SUBJECTS; i++) {
        gpu_subject *g = &r->subjects[i];
        if (g->s == s && g->neutral == s->neutral && g->width == s->width && g->height == s->height &&
            g->nbases == s->nbases) {
            g->used = ++r->clock;
            *out = g;
            return 0;
        }
        if (g->s == s) subject_release(g); /* changed under the same pointer */
        if (r->subjects[i].used < r->subjects[lru].used) lru = i;
    }
    for (int i = 0; i < MAX_SUBJECTS; i++)
        if (!r->subjects[i].s) {
            lru = i;
            break;
        }
    if (s->width > maxtex || s->height > maxtex)
        return rnd__err(err, errlen, RIG_ERANGE, "subject \"%s\": %dx%d exceeds GL_MAX_TEXTURE_SIZE %d",
                        s->name, s->width, s->height, maxtex);
    gpu_subject *g = &r->subjects[lru];
    if (g->s) {
        forget_frames_of(r, g->s);
        subject_release(g);
    }
    g->s = s;
    g->neutral = s->neutral;
    g->width = s->width;
    g->height = s->height;
    g->nbases = s->nbases;
    g->hn = upload_map(s->neutral, s->width, s->height);
    g->h0 = upload_map(s->detail, s->width, s->height);
    g->cm = s->melanin ? upload_map(s->melanin, s->width, s->height) : 0;
    size_t n = (size_t)s->width * s->height;
    float *pair = malloc(2 * n * sizeof *pair);
    if (!pair) {
        subject_release(g);
        return rnd__err(err, errlen, RIG_ENOMEM, "subject \"%s\": out of memory (%dx%d)", s->name, s->width,
                        s->height);
    }
    for (size_t i = 0; i < n; i++) {
        pair[2 * i] = s->neutral[i];
        pair[2 * i + 1] = s->detail[i];
    }
    g->hnh0 = rnd__texture(GL_RG32F, s->width, s->height, GL_LINEAR);
    glTexSubImage2D(GL_TEXTURE_2D, 0, 0, 0, s->width, s->height, GL_RG, GL_FLOAT, pair);
    free(pair);
    double sh = 0, sc = 0, sd = 0;
    for (size_t i = 0; i < n; i++) {
        sh += s->neutral[i];
        sd += s->detail[i];
        if (s->melanin) sc += s->melanin[i];
    }
    g->hn_mean = (float)(sh / (double)n);
    g->cm_mean = (float)(sc / (double)n);
    g->h0_mean = (float)(sd / (double)n);
    g->used = ++r->clock;
    r->stats.uploads++;
    *out = g;
    return rnd__gl_check("subject upload", err, errlen);
}

static GLuint buffer_texture(GLuint buf, GLenum fmt)
{
    GLuint t = 0;
    glGenTextures(1, &t);
    glBindTexture(GL_TEXTURE_BUFFER, t);
    glTexBuffer(GL_TEXTURE_BUFFER, fmt, buf);
    return t;
}

/* Bilinear sample of the RG basis sum at (u, v), as GL_LINEAR with
 * GL_CLAMP_TO_EDGE samples it (texel centres at (i + 0.5) / Bw). */
static void basis_at(const float *rg, int bw, int bh, float u, float v, float out[2])
{
    float x = u * (float)bw - 0.5f, y = v * (float)bh - 0.5f;
    float fx0 = floorf(x), fy0 = floorf(y), fx = x - fx0, fy = y - fy0;
    int x0 = (int)fx0, y0 = (int)fy0, x1 = x0 + 1, y1 = y0 + 1;
    x0 = x0 < 0 ? 0 : x0 >= bw ? bw - 1 : x0;
    x1 = x1 < 0 ? 0 : x1 >= bw ? bw - 1 : x1;
    y0 = y0 < 0 ? 0 : y0 >= bh ? bh - 1 : y0;
    y1 = y1 < 0 ? 0 : y1 >= bh ? bh - 1 : y1;
    const float *a = rg + 2 * ((size_t)y0 * bw + x0), *b = rg + 2 * ((size_t)y0 * bw + x1),
                *c = rg + 2 * ((size_t)y1 * bw + x0), *d = rg + 2 * ((size_t)y1 * bw + x1);
    for (int k = 0; k < 2; k++) {
        float top = a[k] + fx * (b[k] - a[k]), bot = c[k] + fx * (d[k] - c[k]);
        out[k] = top + fy * (bot - top);
    }
}

/* The basis sum per skin vertex for face.vert.glsl. For Σ wΔb: the value f
 * at the vertex's UV and the gradient g (central differences one texel
 * apart), stored as (f - g·uv/2, g/2) so that the fragment's
 * f - g·uv/2 + g/2·uv, interpolated, is the mean of the linear
 * interpolant and the Taylor expansions (shaders.c says why). Σ wΔs is
 * only interpolated: it is multiplied by H0, the map's small detail, so
 * its error is scaled down with it (test_render_face: mean ΔE2000 0.066
 * with its gradient, 0.096 without, p99 0.66 either way). Vertex i,
 * 4 floats (attribute 3): f.b', f.s, g.b/2 (u, v). The parts' vertices
 * get zeros. */
static int vertex_basis(rnd_renderer *r, head_slot *h, const float *rg, int bw, int bh, char *err, size_t errlen)
{
    size_t nv = (size_t)r->nverts;
    if (!h->bsv_buf || h->bsv_nverts != r->nverts) {
        if (!h->bsv_buf) glGenBuffers(1, &h->bsv_buf);
        glBindBuffer(GL_ARRAY_BUFFER, h->bsv_buf);
        glBufferData(GL_ARRAY_BUFFER, (GLsizeiptr)(nv * 4 * sizeof(float)), NULL, GL_DYNAMIC_DRAW);
        h->bsv_nverts = r->nverts;
    }
    float *t = calloc(nv * 4, sizeof *t);
    if (!t) return rnd__err(err, errlen, RIG_ENOMEM, "basis: out of memory (%zu vertices)", nv);
    float du = 1.0f / (float)bw, dv = 1.0f / (float)bh;
    for (int i = 0; i < r->nskin; i++) {
        float u = r->skin_uv[2 * i], v = r->skin_uv[2 * i + 1], f[2], up[2], um[2], vp[2], vm[2];
        basis_at(rg, bw, bh, u, v, f);
        basis_at(rg, bw, bh, u + du, v, up);
        basis_at(rg, bw, bh, u - du, v, um);
        basis_at(rg, bw, bh, u, v + dv, vp);
        basis_at(rg, bw, bh, u, v - dv, vm);
        float *o = t + 4 * (size_t)i;
        float gu = (up[0] - um[0]) / (2.0f * du), gv = (vp[0] - vm[0]) / (2.0f * dv);
        o[0] = f[0] - 0.5f * (gu * u + gv * v);
        o[1] = f[1];
        o[2] = 0.5f * gu;
        o[3] = 0.5f * gv;
    }
    glBindBuffer(GL_ARRAY_BUFFER, h->bsv_buf);
    glBufferSubData(GL_ARRAY_BUFFER, 0, (GLsizeiptr)(nv * 4 * sizeof(float)), t);
    glBindBuffer(GL_ARRAY_BUFFER, 0);
    free(t);
    return 0;
}

/* Σ wᵢΔbᵢ and Σ wᵢΔsᵢ at Bw×Bh for the head slot, summed on the CPU once
 * per state (~0.1 ms per active basis at 256²), then uploaded as asked:
 * per vertex (vertex_basis, what the face samples by default) and/or as
 * the RG32F texture that the per-fragment reference and the UV mode
 * sample. Either costs less than binding every basis as a texture layer
 * would cost every fragment. */
static int upload_basis(rnd_renderer *r, head_slot *h, const rig_subject *s, const rig_resolved *rs, int want_texture,
                        int want_vertices, char *err, size_t errlen)
{
    int bw = s->basis_width, bh = s->basis_height;
    size_t n = (size_t)bw * bh;
    if (!(h->key_valid && h->key_s == s && h->rg && h->bw == bw && h->bh == bh && !memcmp(&h->key_rs, rs, sizeof *rs))) {
        if (!h->rg || h->bw != bw || h->bh != bh) {
            free(h->rg);
            h->rg = malloc(2 * n * sizeof *h->rg);
            glDeleteTextures(1, &h->basis);
            h->basis = 0;
            h->key_valid = 0;
            if (!h->rg) return rnd__err(err, errlen, RIG_ENOMEM, "basis: out of memory (%dx%d)", bw, bh);
            h->bw = bw;
            h->bh = bh;
        }
        float *rg = h->rg;
        memset(rg, 0, 2 * n * sizeof *rg);
        for (int a = 0; a < rs->nactive; a++) {
            const float *db = s->dbias[rs->index[a]], *ds = s->dscale[rs->index[a]];
            float w = rs->weight[a];
            for (size_t k = 0; k < n; k++) {
                rg[2 * k] += w * db[k];
                rg[2 * k + 1] += w * ds[k];
            }
        }
        double mb = 0, ms = 0;
        for (size_t k = 0; k < n; k++) {
            mb += rg[2 * k];
            ms += rg[2 * k + 1];
        }
        h->b_mean = (float)(mb / (double)n);
        h->s_mean = (float)(ms / (double)n);
        h->key_s = s;
        h->key_rs = *rs;
        h->key_valid = 1;
        h->tex_ok = h->bsv_ok = 0;
    }
    if (want_texture && !h->tex_ok) {
        if (!h->basis) h->basis = rnd__texture(GL_RG32F, bw, bh, GL_LINEAR);
        glBindTexture(GL_TEXTURE_2D, h->basis);
        glTexSubImage2D(GL_TEXTURE_2D, 0, 0, 0, bw, bh, GL_RG, GL_FLOAT, h->rg);
        h->tex_ok = 1;
        r->stats.uploads++;
    }
    if (want_vertices && !(h->bsv_ok && h->bsv_nverts == r->nverts)) {
        int rc = vertex_basis(r, h, h->rg, bw, bh, err, errlen);
        if (rc < 0) return rc;
        h->bsv_ok = 1;
        r->stats.uploads++;
    }
    return 0;
}

static int ensure_mesh_cpu(rnd_renderer *r, char *err, size_t errlen)
{
    if (r->mesh) return 0;
    int rc = face_mesh_load(r->mesh_path, &r->mesh, err, errlen);
    if (rc < 0) return rc;
    /* Every expression shape must exist in the mesh: fail now, not mid-frame. */
    for (int i = 0; i < r->expr.nstates; i++)
        for (int t = 0; t < r->expr.state[i].nterms; t++)
            if (face_mesh_find_shape(r->mesh, r->expr.state[i].term[t].shape) < 0) {
                rc = rnd__err(err, errlen, RIG_ENOTFOUND,
                              "expressions: state \"%s\" names shape \"%s\", which %s lacks",
                              r->expr.state[i].name, r->expr.state[i].term[t].shape, r->mesh_path);
                face_mesh_free(r->mesh);
                r->mesh = NULL;
                return rc;
            }
    /* Eyes and mouth: optional. A named file must load; the default one
     * beside the mesh is used when it exists (without it, empty sockets). */
    if (!r->opt.no_parts) {
        const char *pp = r->parts_path[0] ? r->parts_path : face_parts_path_beside(r->mesh_path);
        FILE *f = r->parts_path[0] ? NULL : fopen(pp, "rb");
        if (f) fclose(f);
        if (r->parts_path[0] || f) {
            char path[1024];
            snprintf(path, sizeof path, "%s", pp);
            rc = face_parts_load(path, r->mesh, &r->parts, err, errlen);
            if (rc < 0) {
                face_mesh_free(r->mesh);
                r->mesh = NULL;
                return rc;
            }
        }
    }
    return 0;
}

/* Spatially varying specular (after Weyrich et al. 2006's per-region
 * Torrance-Sparrow fits as d'Eon & Luebke 2007 use them): roughness m and
 * intensity ρs per face region, blended smoothly by distance to region
 * centres placed at the mesh's landmarks. The values are representative,
 * not measured for this mesh. Intensity is relative to the physical
 * Fresnel F0 = 0.028 (1 = plain skin). */
typedef struct spec_region {
    float c[3], radius, m, rho;
} spec_region;

static void landmark(const face_mesh *m, int k, float out[3])
{
    const float *p = m->prim[FACE_MESH_FACE].positions;
    uint32_t v = m->landmarks[k];
    if (v >= m->prim[FACE_MESH_FACE].nverts) v = 0;
    memcpy(out, p + 3 * (size_t)v, 3 * sizeof(float));
}

static int spec_regions(const face_mesh *m, spec_region *reg)
{
    if (m->nlandmarks < 68) return 0;
    float a[3], b[3];
    int n = 0;
    /* nose (oily, smoother) */
    landmark(m, 30, a);
    reg[n++] = (spec_region){ { a[0], a[1] + 0.01f, a[2] }, 0.022f, 0.25f, 1.4f };
    /* forehead: above the brows */
    landmark(m, 19, a);
    landmark(m, 24, b);
    reg[n++] = (spec_region){ { 0.5f * (a[0] + b[0]), 0.5f * (a[1] + b[1]) + 0.045f, 0.5f * (a[2] + b[2]) }, 0.045f,
                              0.30f, 1.2f };
    /* cheeks: between the jaw line and the nostrils */
    landmark(m, 2, a);
    landmark(m, 31, b);
    reg[n++] = (spec_region){ { 0.5f * (a[0] + b[0]), 0.5f * (a[1] + b[1]) + 0.01f, 0.5f * (a[2] + b[2]) }, 0.03f,
                              0.37f, 0.8f };
    landmark(m, 14, a);
    landmark(m, 35, b);
    reg[n++] = (spec_region){ { 0.5f * (a[0] + b[0]), 0.5f * (a[1] + b[1]) + 0.01f, 0.5f * (a[2] + b[2]) }, 0.03f,
                              0.37f, 0.8f };
    /* lips (smooth, moist) */
    landmark(m, 51, a);
    landmark(m, 57, b);
    reg[n++] = (spec_region){ { 0.5f * (a[0] + b[0]), 0.5f * (a[1] + b[1]), 0.5f * (a[2] + b[2]) }, 0.02f, 0.22f,
                              1.3f };
    /* chin */
    landmark(m, 8, a);
    reg[n++] = (spec_region){ { a[0], a[1] + 0.015f, a[2] }, 0.02f, 0.32f, 1.0f };
    /* eyelids and under the eyes (dry, rough) */
    landmark(m, 37, a);
    landmark(m, 40, b);
    reg[n++] = (spec_region){ { 0.5f * (a[0] + b[0]), 0.5f * (a[1] + b[1]), 0.5f * (a[2] + b[2]) }, 0.015f, 0.40f,
                              0.6f };
    landmark(m, 43, a);
    landmark(m, 46, b);
    reg[n++] = (spec_region){ { 0.5f * (a[0] + b[0]), 0.5f * (a[1] + b[1]), 0.5f * (a[2] + b[2]) }, 0.015f, 0.40f,
                              0.6f };
    return n;
}

static void spec_at(const spec_region *reg, int nreg, const float *p, float *m, float *rho)
{
    /* Everything else (neck, ears, scalp): rough and dull. */
    float wsum = 0.25f, ms = 0.25f * 0.40f, rs = 0.25f * 0.6f;
    for (int i = 0; i < nreg; i++) {
        float dx = p[0] - reg[i].c[0], dy = p[1] - reg[i].c[1], dz = p[2] - reg[i].c[2];
        float w = expf(-(dx * dx + dy * dy + dz * dz) / (2.0f * reg[i].radius * reg[i].radius));
        wsum += w;
        ms += w * reg[i].m;
        rs += w * reg[i].rho;
    }
    *m = ms / wsum;
    *rho = rs / wsum;
}

/* Cavities (issue 12: no white specks in the nostrils or on the lid
 * margins). For each skin vertex, the mean cosine between its normal and
 * the directions to the other vertices within CAVITY_R: about 0 on a flat
 * or convex patch, clearly positive inside a nostril or a crease. Vertices
 * near an open edge of the skin (the lid margins and the inner lip edge,
 * where the surface rolls inwards) count as cavities as well. Out: per
 * vertex diffuse occlusion and specular occlusion, both in (0, 1]. */
#define CAVITY_R 0.009f
#define OPEN_EDGE_R 0.003f
static int skin_cavities(const face_mesh *m, float *occ_d, float *occ_s)
{
    uint32_t nv0 = m->prim[0].nverts, n = nv0 + m->prim[1].nverts;
    const float *P[2] = { m->prim[0].positions, m->prim[1].positions };
    const float *Nn[2] = { m->prim[0].normals, m->prim[1].normals };
#define PT(i) ((i) < nv0 ? P[0] + 3 * (size_t)(i) : P[1] + 3 * (size_t)((i) - nv0))
#define NT(i) ((i) < nv0 ? Nn[0] + 3 * (size_t)(i) : Nn[1] + 3 * (size_t)((i) - nv0))
    int dim[3];
    for (int k = 0; k < 3; k++) dim[k] = (int)((m->bbox_max[k] - m->bbox_min[k]) / CAVITY_R) + 1;
    size_t ncell = (size_t)dim[0] * dim[1] * dim[2];
    uint32_t *start = calloc(ncell + 1, sizeof *start), *cellof = malloc(n * sizeof *cellof);
    uint32_t *order = malloc(n * sizeof *order), *fill = calloc(ncell, sizeof *fill);
    /* Open edges: counted on the surface welded by ICT vertex. */
    uint32_t nict = m->nict;
    uint8_t *open = calloc(nict ? nict : 1, 1);
    size_t T = (size_t)m->prim[0].ntris + m->prim[1].ntris;
    uint64_t *edges = malloc(T * 3 * sizeof *edges);
    if (!start || !cellof || !order || !fill || !open || !edges) {
        free(start); free(cellof); free(order); free(fill); free(open); free(edges);
        return RIG_ENOMEM;
    }
    size_t ne = 0;
    for (int p = 0; p < 2; p++) {
        const face_mesh_prim *pr = &m->prim[p];
        for (uint32_t t = 0; t < pr->ntris; t++)
            for (int k = 0; k < 3; k++) {
                uint64_t a = pr->ict_vertex[pr->indices[3 * t + k]], b = pr->ict_vertex[pr->indices[3 * t + (k + 1) % 3]];
                edges[ne++] = a < b ? (a << 32) | b : (b << 32) | a;
            }
    }
    /* Sort the edge keys; a key seen once is an open edge. */
    for (size_t gap = ne / 2; gap > 0; gap /= 2) /* shell sort: no qsort callback needed, n log² n is fine */
        for (size_t i = gap; i < ne; i++) {
            uint64_t x = edges[i];
            size_t j = i;
            for (; j >= gap && edges[j - gap] > x; j -= gap) edges[j] = edges[j - gap];
            edges[j] = x;
        }
    for (size_t i = 0; i < ne;) {
        size_t j = i;
        while (j < ne && edges[j] == edges[i]) j++;
        if (j - i == 1) {
            uint32_t a = (uint32_t)(edges[i] >> 32), b = (uint32_t)edges[i];
            if (a < nict) open[a] = 1;
            if (b < nict) open[b] = 1;
        }
        i = j;
    }
    for (uint32_t i = 0; i < n; i++) {
        const float *p = PT(i);
        int c[3];
        for (int k = 0; k < 3; k++) {
            c[k] = (int)((p[k] - m->bbox_min[k]) / CAVITY_R);
            if (c[k] < 0) c[k] = 0;
            if (c[k] >= dim[k]) c[k] = dim[k] - 1;
        }
        cellof[i] = (uint32_t)(((size_t)c[2] * dim[1] + c[1]) * dim[0] + c[0]);
        start[cellof[i] + 1]++;
    }
    for (size_t c = 0; c < ncell; c++) start[c + 1] += start[c];
    for (uint32_t i = 0; i < n; i++) order[start[cellof[i]] + fill[cellof[i]]++] = i;
    for (uint32_t i = 0; i < n; i++) {
        const float *p = PT(i), *nn = NT(i);
        uint32_t ci = cellof[i];
        int cx = (int)(ci % (uint32_t)dim[0]), cy = (int)((ci / (uint32_t)dim[0]) % (uint32_t)dim[1]),
            cz = (int)(ci / ((uint32_t)dim[0] * dim[1]));
        double sum = 0.0;
        int cnt = 0;
        float dopen = 1.0f;
        for (int z = cz - 1; z <= cz + 1; z++)
            for (int y = cy - 1; y <= cy + 1; y++)
                for (int x = cx - 1; x <= cx + 1; x++) {
                    if (x < 0 || y < 0 || z < 0 || x >= dim[0] || y >= dim[1] || z >= dim[2]) continue;
                    size_t c = ((size_t)z * dim[1] + y) * dim[0] + x;
                    for (uint32_t k = start[c]; k < start[c + 1]; k++) {
                        uint32_t j = order[k];
                        if (j == i) continue;
                        const float *q = PT(j);
                        float d[3] = { q[0] - p[0], q[1] - p[1], q[2] - p[2] };
                        float l = sqrtf(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
                        if (l <= 0.0f || l > CAVITY_R) continue;
                        sum += (d[0] * nn[0] + d[1] * nn[1] + d[2] * nn[2]) / l > 0.34f ? 1.0 : 0.0;
                        cnt++;
                        uint32_t ict = j < nv0 ? m->prim[0].ict_vertex[j] : m->prim[1].ict_vertex[j - nv0];
                        if (ict < nict && open[ict] && l / OPEN_EDGE_R < dopen) dopen = l / OPEN_EDGE_R;
                    }
                }
        uint32_t own = i < nv0 ? m->prim[0].ict_vertex[i] : m->prim[1].ict_vertex[i - nv0];
        if (own < nict && open[own]) dopen = 0.0f;
        float cav = cnt ? (float)(sum / cnt) : 0.0f;
        float t = (cav - 0.04f) / (0.25f - 0.04f);
        t = t < 0.0f ? 0.0f : t > 1.0f ? 1.0f : t;
        t = t * t * (3.0f - 2.0f * t);
        occ_d[i] = 1.0f - 0.40f * t;
        occ_s[i] = (1.0f - t) * dopen * dopen;
    }
#undef PT
#undef NT
    free(start); free(cellof); free(order); free(fill); free(open); free(edges);
    return 0;
}

/* The back of the head (issue 12: no seam where the face chart ends): each
 * head_neck vertex takes the face UV of the nearest face vertex on the
 * shared boundary, and a weight that rises from 0 there to 1 at FILL_FADE
 * away, where the shader's value has become the state's mean. */
#define FILL_FADE 0.05f
static int head_fill(const face_mesh *m, float *uv, float *w)
{
    const face_mesh_prim *f = &m->prim[FACE_MESH_FACE], *h = &m->prim[FACE_MESH_HEAD_NECK];
    uint32_t nict = m->nict;
    int32_t *face_of = malloc((size_t)(nict ? nict : 1) * sizeof *face_of);
    uint8_t *in_head = calloc(nict ? nict : 1, 1);
    uint32_t *bnd = malloc((size_t)f->nverts * sizeof *bnd);
    if (!face_of || !in_head || !bnd) {
        free(face_of); free(in_head); free(bnd);
        return RIG_ENOMEM;
    }
    for (uint32_t c = 0; c < nict; c++) face_of[c] = -1;
    for (uint32_t i = 0; i < h->nverts; i++) in_head[h->ict_vertex[i]] = 1;
    uint32_t nb = 0;
    for (uint32_t i = 0; i < f->nverts; i++) {
        uint32_t c = f->ict_vertex[i];
        if (face_of[c] < 0) face_of[c] = (int32_t)i;
        if (in_head[c] && face_of[c] == (int32_t)i) bnd[nb++] = i;
    }
    for (uint32_t i = 0; i < h->nverts; i++) {
        const float *p = h->positions + 3 * (size_t)i;
        int32_t at = face_of[h->ict_vertex[i]];
        float best = 0.0f;
        if (at < 0) {
            best = INFINITY;
            for (uint32_t k = 0; k < nb; k++) {
                const float *q = f->positions + 3 * (size_t)bnd[k];
                float d = (p[0] - q[0]) * (p[0] - q[0]) + (p[1] - q[1]) * (p[1] - q[1]) + (p[2] - q[2]) * (p[2] - q[2]);
                if (d < best) {
                    best = d;
                    at = (int32_t)bnd[k];
                }
            }
            best = sqrtf(best);
        }
        if (at < 0) at = 0;
        uv[2 * i] = f->uvs[2 * (size_t)at];
        uv[2 * i + 1] = f->uvs[2 * (size_t)at + 1];
        float t = best / FILL_FADE;
        t = t > 1.0f ? 1.0f : t;
        w[i] = t * t * (3.0f - 2.0f * t);
    }
    free(face_of); free(in_head); free(bnd);
    return 0;
}

/* Materials of the eyes and mouth (linear base colour, Beckmann roughness,
 * specular scale relative to skin), after data/face/ict_eyes_mouth_materials.txt;
 * the eyeball's low roughness and high scale make the cornea highlight. */
typedef struct part_mat {
    float rgb[3], m, rho;
} part_mat;
static const part_mat PART_MAT[11] = {
    [2] = { { 0.060f, 0.012f, 0.012f }, 0.60f, 0.3f },  /* mouth socket: dark */
    [3] = { { 0.420f, 0.150f, 0.130f }, 0.40f, 0.5f },  /* eye socket */
    [4] = { { 0.450f, 0.090f, 0.100f }, 0.35f, 1.0f },  /* gums */
    [5] = { { 0.300f, 0.050f, 0.060f }, 0.40f, 0.8f },  /* palate and floor */
    [6] = { { 0.500f, 0.140f, 0.140f }, 0.45f, 0.8f },  /* tongue */
    [7] = { { 0.780f, 0.720f, 0.580f }, 0.30f, 1.0f },  /* teeth */
    [8] = { { 0.800f, 0.760f, 0.720f }, 0.05f, 2.0f },  /* sclera, cornea */
    [9] = { { 0.800f, 0.760f, 0.720f }, 0.05f, 2.0f },
};
static const float IRIS_RGB[3] = { 0.155f, 0.064f, 0.021f }, PUPIL_RGB[3] = { 0.010f, 0.010f, 0.010f };

static int part_code(face_part_kind k)
{
    switch (k) {
    case FACE_PART_MOUTH_SOCKET: return 2;
    case FACE_PART_EYE_SOCKET: return 3;
    case FACE_PART_GUMS: return 4;
    case FACE_PART_PALATE: return 5;
    case FACE_PART_TONGUE: return 6;
    case FACE_PART_TEETH: return 7;
    case FACE_PART_EYEBALL: return 8;
    default: return -1; /* iris: inside the opaque eyeball, not drawn */
    }
}

/* The mesh as the GPU takes it, built on the CPU (no GL): what
 * ensure_mesh_gpu uploads and rnd_renderer_export_mesh hands to the web
 * viewer, so both draw the same attributes. */
typedef struct mesh_arrays {
    size_t V, T, S, total;
    float *base;     /* V*4: rest positions, w = 1 */
    float *attr;     /* V*8: uv, roughness, specular scale, code, fill, diffuse and specular occlusion */
    float *deltas;   /* (S*V + 1)*4: dense, shape s vertex v at s*V + v */
    uint32_t *idx;   /* T*3 */
    int32_t *range;  /* V*2: first entry and count in tris */
    int32_t *tris;   /* (total + 1)*4: the triangles around each welded vertex */
} mesh_arrays;

static void mesh_arrays_free(mesh_arrays *a)
{
    free(a->base);
    free(a->attr);
    free(a->deltas);
    free(a->idx);
    free(a->range);
    free(a->tris);
    memset(a, 0, sizeof *a);
}

static int mesh_arrays_build(rnd_renderer *r, mesh_arrays *out, char *err, size_t errlen)
{
    memset(out, 0, sizeof *out);
    int rc = ensure_mesh_cpu(r, err, errlen);
    if (rc < 0) return rc;
    const face_mesh *m = r->mesh;
    const face_parts *pt = r->parts;
    /* Every primitive drawn, skin first: (prim, its code or -1 for skin). */
    const face_mesh_prim *prims[FACE_MESH_PRIMS + FACE_PARTS_MAX];
    int codes[FACE_MESH_PRIMS + FACE_PARTS_MAX];
    int np = 0, neyes = 0;
    for (int p = 0; p < FACE_MESH_PRIMS; p++) {
        prims[np] = &m->prim[p];
        codes[np++] = p == FACE_MESH_FACE ? 1 : 0;
    }
    for (int p = 0; pt && p < pt->nprims; p++) {
        int c = part_code(pt->kind[p]);
        if (c < 0) continue;
        if (c == 8) {
            if (neyes == 2) continue; /* two eyes at most */
            const face_part_eye *e = &pt->eye[p];
            memcpy(r->eye_c[neyes], e->centre, sizeof e->centre);
            memcpy(r->eye_g[neyes], e->gaze, sizeof e->gaze);
            r->eye_c[neyes][3] = cosf(e->iris_angle_deg * (float)M_PI / 180.0f);
            r->eye_g[neyes][3] = cosf(e->pupil_angle_deg * (float)M_PI / 180.0f);
            c += neyes++;
        }
        prims[np] = &pt->prim[p];
        codes[np++] = c;
    }
    size_t V = 0, T = 0;
    uint32_t off[FACE_MESH_PRIMS + FACE_PARTS_MAX];
    for (int p = 0; p < np; p++) {
        off[p] = (uint32_t)V;
        V += prims[p]->nverts;
        T += prims[p]->ntris;
    }
    uint32_t nv0 = m->prim[0].nverts, nv1 = m->prim[1].nverts;
    size_t S = (size_t)m->nshapes;
    /* Weld keys: skin by ICT vertex; the parts among themselves only
     * (their rims share skin vertices but keep their own crease). */
    uint32_t nict_skin = m->nict, nict = nict_skin;
    for (int p = FACE_MESH_PRIMS; p < np; p++)
        for (uint32_t i = 0; i < prims[p]->nverts; i++)
            if (nict_skin + prims[p]->ict_vertex[i] + 1 > nict) nict = nict_skin + prims[p]->ict_vertex[i] + 1;
#define ATTR 8
    float *base = calloc(V * 4, sizeof(float));
    float *attr = calloc(V * ATTR, sizeof(float));
    float *deltas = calloc(S * V * 4 + 4, sizeof(float));
    uint32_t *idx = malloc(T * 3 * sizeof(uint32_t));
    uint32_t *key = malloc(V * sizeof(uint32_t));
    uint32_t *ict_count = calloc((size_t)nict + 1, sizeof(uint32_t));
    uint32_t *ict_off = calloc((size_t)nict + 1, sizeof(uint32_t));
    int32_t *range = calloc(V * 2, sizeof(int32_t));
    float *occ_d = malloc(((size_t)nv0 + nv1) * sizeof(float)), *occ_s = malloc(((size_t)nv0 + nv1) * sizeof(float));
    float *fill_uv = malloc((size_t)nv1 * 2 * sizeof(float)), *fill_w = malloc((size_t)nv1 * sizeof(float));
    int32_t *tris = NULL;
    if (!base || !attr || !deltas || !idx || !key || !ict_count || !ict_off || !range || !occ_d || !occ_s || !fill_uv ||
        !fill_w || skin_cavities(m, occ_d, occ_s) < 0 || head_fill(m, fill_uv, fill_w) < 0) {
        rc = rnd__err(err, errlen, RIG_ENOMEM, "mesh upload: out of memory");
        goto done;
    }
    spec_region reg[16];
    int nreg = spec_regions(m, reg);
    /* The mouth's depth for the parts' occlusion: the inner lip contour. */
    float lip[3] = { 0, 0, 0 };
    if (m->nlandmarks >= 68) {
        float a[3], b[3];
        landmark(m, 62, a);
        landmark(m, 66, b);
        for (int k = 0; k < 3; k++) lip[k] = 0.5f * (a[k] + b[k]);
    }
    for (int p = 0; p < np; p++) {
        const face_mesh_prim *pr = prims[p];
        size_t o = off[p];
        int c = codes[p];
        for (uint32_t i = 0; i < pr->nverts; i++) {
            const float *pp = pr->positions + 3 * (size_t)i;
            float *b = base + 4 * (o + i);
            b[0] = pp[0]; b[1] = pp[1]; b[2] = pp[2]; b[3] = 1.0f;
            float *a = attr + ATTR * (o + i);
            a[0] = pr->uvs[2 * (size_t)i];
            a[1] = pr->uvs[2 * (size_t)i + 1];
            a[4] = (float)c;
            if (c <= 1) {
                spec_at(reg, nreg, pp, &a[2], &a[3]);
                size_t si = (size_t)(p == 0 ? 0 : nv0) + i;
                a[6] = occ_d[si];
                a[7] = occ_s[si];
                if (c == 0) {
                    a[0] = fill_uv[2 * i];
                    a[1] = fill_uv[2 * i + 1];
                    a[5] = fill_w[i];
                }
                key[o + i] = pr->ict_vertex[i];
            } else {
                a[2] = PART_MAT[c].m;
                a[3] = PART_MAT[c].rho;
                /* Inside the mouth: darker with depth behind the lips, as
                 * the lips and cheeks shade it (no shadow maps here). */
                float ao = 1.0f;
                if (c >= 2 && c <= 7 && c != 3) {
                    /* Even the front teeth sit behind the lips' shade. */
                    float t = (pp[2] - (lip[2] - 0.045f)) / 0.045f;
                    t = t < 0.0f ? 0.0f : t > 1.0f ? 1.0f : t;
                    /* The soft tissue sits lower and further in than the
                     * front teeth: less light reaches it. */
                    ao = 0.05f + (c == 7 ? 0.60f : 0.40f) * t * sqrtf(t);
                } else if (c == 3) {
                    ao = 0.5f;
                }
                if (c == 8 || c == 9) ao = 0.85f; /* the lids shade the eyeball a little */
                a[6] = ao;
                a[7] = ao;
                key[o + i] = nict_skin + pr->ict_vertex[i];
            }
        }
        /* Deltas: the same target index in both files. */
        for (size_t s = 0; s < S; s++) {
            const face_mesh_sparse *sp = &pr->shapes[s];
            for (uint32_t k = 0; k < sp->count; k++) {
                uint32_t v = sp->index[k];
                if (v >= pr->nverts) continue;
                float *d = deltas + 4 * (s * V + o + v);
                d[0] = sp->delta[3 * (size_t)k];
                d[1] = sp->delta[3 * (size_t)k + 1];
                d[2] = sp->delta[3 * (size_t)k + 2];
            }
        }
    }
    size_t t = 0;
    for (int p = 0; p < np; p++) {
        const face_mesh_prim *pr = prims[p];
        for (uint32_t i = 0; i < pr->ntris * 3; i++) idx[t * 3 + i] = pr->indices[i] + off[p];
        t += pr->ntris;
    }
    for (size_t i = 0; i < T * 3; i++) {
        uint32_t c = key[idx[i]];
        if (c < nict) ict_count[c]++;
    }
    size_t total = 0;
    for (uint32_t c = 0; c < nict; c++) {
        ict_off[c] = (uint32_t)total;
        total += ict_count[c];
        ict_count[c] = 0;
    }
    tris = calloc(total * 4 + 4, sizeof(int32_t));
    if (!tris) {
        rc = rnd__err(err, errlen, RIG_ENOMEM, "mesh upload: out of memory");
        goto done;
    }
    for (size_t tri = 0; tri < T; tri++)
        for (int k = 0; k < 3; k++) {
            uint32_t c = key[idx[tri * 3 + k]];
            if (c >= nict) continue;
            int32_t *e = tris + 4 * ((size_t)ict_off[c] + ict_count[c]++);
            e[0] = (int32_t)idx[tri * 3];
            e[1] = (int32_t)idx[tri * 3 + 1];
            e[2] = (int32_t)idx[tri * 3 + 2];
        }
    for (size_t g = 0; g < V; g++) {
        uint32_t c = key[g];
        range[2 * g] = c < nict ? (int32_t)ict_off[c] : 0;
        range[2 * g + 1] = c < nict ? (int32_t)ict_count[c] : 0;
    }
    r->nverts = (int)V;
    r->nskin = (int)(nv0 + nv1);
    free(r->skin_uv);
    r->skin_uv = malloc((size_t)r->nskin * 2 * sizeof(float));
    if (!r->skin_uv) {
        rc = rnd__err(err, errlen, RIG_ENOMEM, "mesh upload: out of memory");
        goto done;
    }
    for (int i = 0; i < r->nskin; i++) {
        r->skin_uv[2 * i] = attr[ATTR * (size_t)i];
        r->skin_uv[2 * i + 1] = attr[ATTR * (size_t)i + 1];
    }
    r->nidx = (int)(T * 3);
    r->nidx_skin = (int)(((size_t)m->prim[0].ntris + m->prim[1].ntris) * 3);
    memcpy(r->bbox_min, m->bbox_min, sizeof r->bbox_min);
    memcpy(r->bbox_max, m->bbox_max, sizeof r->bbox_max);

#undef ATTR
    out->V = V;
    out->T = T;
    out->S = S;
    out->total = total;
    out->base = base;
    out->attr = attr;
    out->deltas = deltas;
    out->idx = idx;
    out->range = range;
    out->tris = tris;
    base = attr = deltas = NULL;
    idx = NULL;
    range = tris = NULL;
    rc = 0;
done:
    free(base);
    free(attr);
    free(deltas);
    free(idx);
    free(key);
    free(ict_count);
    free(ict_off);
    free(range);
    free(occ_d);
    free(occ_s);
    free(fill_uv);
    free(fill_w);
    free(tris);
    return rc;
}

static int ensure_mesh_gpu(rnd_renderer *r, char *err, size_t errlen)
{
    if (r->mesh_gpu) return 0;
    mesh_arrays ma;
    int rc = mesh_arrays_build(r, &ma, err, errlen);
    if (rc < 0) return rc;
    size_t V = ma.V, T = ma.T, S = ma.S, total = ma.total;
    const float *base = ma.base, *attr = ma.attr, *deltas = ma.deltas;
    const uint32_t *idx = ma.idx;
    const int32_t *range = ma.range, *tris = ma.tris;
    GLint maxtb = 0;
    glGetIntegerv(GL_MAX_TEXTURE_BUFFER_SIZE, &maxtb);
    if ((double)S * (double)V > (double)maxtb) {
        rc = rnd__err(err, errlen, RIG_EUNSUPPORTED,
                      "GL: %zu shapes x %zu vertices exceed GL_MAX_TEXTURE_BUFFER_SIZE %d", S, V, (int)maxtb);
        goto done;
    }
#define ATTR 8
    glGenVertexArrays(1, &r->vao_face);
    glBindVertexArray(r->vao_face);
    glGenBuffers(1, &r->vbo_attr);
    glBindBuffer(GL_ARRAY_BUFFER, r->vbo_attr);
    glBufferData(GL_ARRAY_BUFFER, (GLsizeiptr)(V * ATTR * sizeof(float)), attr, GL_STATIC_DRAW);
    glEnableVertexAttribArray(0);
    glVertexAttribPointer(0, 2, GL_FLOAT, GL_FALSE, ATTR * sizeof(float), (void *)0);
    glEnableVertexAttribArray(1);
    glVertexAttribPointer(1, 4, GL_FLOAT, GL_FALSE, ATTR * sizeof(float), (void *)(2 * sizeof(float)));
    glEnableVertexAttribArray(2);
    glVertexAttribPointer(2, 2, GL_FLOAT, GL_FALSE, ATTR * sizeof(float), (void *)(6 * sizeof(float)));
    glGenBuffers(1, &r->ebo);
    glBindBuffer(GL_ELEMENT_ARRAY_BUFFER, r->ebo);
    glBufferData(GL_ELEMENT_ARRAY_BUFFER, (GLsizeiptr)(T * 3 * sizeof(uint32_t)), idx, GL_STATIC_DRAW);
    glBindVertexArray(0);
#undef ATTR

    /* The chart card: the backing, then 24 patches, two triangles each, in
     * the card's own frame (drawn in the chart slot). */
    {
        float q[25 * 6 * 3];
        for (int k = 0; k < 25; k++) {
            float c[3], h;
            if (k == 0) {
                c[0] = HEAD_CENTRE[0];
                c[1] = HEAD_CENTRE[1];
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
        glGenVertexArrays(1, &r->vao_chart);
        glBindVertexArray(r->vao_chart);
        glGenBuffers(1, &r->vbo_chart);
        glBindBuffer(GL_ARRAY_BUFFER, r->vbo_chart);
        glBufferData(GL_ARRAY_BUFFER, (GLsizeiptr)sizeof q, q, GL_STATIC_DRAW);
        glEnableVertexAttribArray(0);
        glVertexAttribPointer(0, 3, GL_FLOAT, GL_FALSE, 3 * sizeof(float), (void *)0);
        glBindVertexArray(0);
    }

    GLuint bufs[4];
    glGenBuffers(4, bufs);
    r->buf_base = bufs[0];
    r->buf_deltas = bufs[1];
    r->buf_range = bufs[2];
    r->buf_tris = bufs[3];
    glBindBuffer(GL_TEXTURE_BUFFER, r->buf_base);
    glBufferData(GL_TEXTURE_BUFFER, (GLsizeiptr)(V * 4 * sizeof(float)), base, GL_STATIC_DRAW);
    glBindBuffer(GL_TEXTURE_BUFFER, r->buf_deltas);
    glBufferData(GL_TEXTURE_BUFFER, (GLsizeiptr)((S * V * 4 + 4) * sizeof(float)), deltas, GL_STATIC_DRAW);
    glBindBuffer(GL_TEXTURE_BUFFER, r->buf_range);
    glBufferData(GL_TEXTURE_BUFFER, (GLsizeiptr)(V * 2 * sizeof(int32_t)), range, GL_STATIC_DRAW);
    glBindBuffer(GL_TEXTURE_BUFFER, r->buf_tris);
    glBufferData(GL_TEXTURE_BUFFER, (GLsizeiptr)((total * 4 + 4) * sizeof(int32_t)), tris, GL_STATIC_DRAW);
    glBindBuffer(GL_TEXTURE_BUFFER, 0);
    r->tbo_base = buffer_texture(r->buf_base, GL_RGBA32F);
    r->tbo_deltas = buffer_texture(r->buf_deltas, GL_RGBA32F);
    r->tbo_range = buffer_texture(r->buf_range, GL_RG32I);
    r->tbo_tris = buffer_texture(r->buf_tris, GL_RGBA32I);
    glGenTransformFeedbacks(1, &r->tf);
    r->mesh_gpu = 1;
    r->stats.uploads++;
    rc = rnd__gl_check("mesh upload", err, errlen);
done:
    mesh_arrays_free(&ma);
    return rc;
}

static GLuint ms_texture(GLenum ifmt, int w, int h, int samples)
{
    GLuint t = 0;
    glGenTextures(1, &t);
    glBindTexture(GL_TEXTURE_2D_MULTISAMPLE, t);
    glTexImage2DMultisample(GL_TEXTURE_2D_MULTISAMPLE, samples, ifmt, w, h, GL_TRUE);
    glBindTexture(GL_TEXTURE_2D_MULTISAMPLE, 0);
    return t;
}

static int ensure_targets(rnd_renderer *r, int w, int h, int samples, char *err, size_t errlen)
{
    if (samples <= 1) samples = 0;
    if (r->fw == w && r->fh == h && r->fbo_g && r->ms_samples == samples) return 0;
    delete_targets(r);
    if (samples) {
        /* The G pass draws into multisampled targets; a resolve pass
         * (resolve[_packed].frag.glsl) writes the single-sampled ones below.
         * One packed RGBA32UI target where integer multisampling goes to
         * this many samples, else the three RGBA16F ones. */
        GLint max_int = 0;
        glGetIntegerv(GL_MAX_INTEGER_SAMPLES, &max_int);
        int packed = r->p_resolve_packed && max_int >= samples;
        int nt = packed ? 1 : 3;
        for (int i = 0; i < nt; i++) r->t_ms[i] = ms_texture(packed ? GL_RGBA32UI : GL_RGBA16F, w, h, samples);
        r->t_ms_depth = ms_texture(GL_DEPTH_COMPONENT24, w, h, samples);
        glGenFramebuffers(1, &r->fbo_ms);
        glBindFramebuffer(GL_FRAMEBUFFER, r->fbo_ms);
        for (int i = 0; i < nt; i++)
            glFramebufferTexture2D(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT0 + i, GL_TEXTURE_2D_MULTISAMPLE, r->t_ms[i], 0);
        glFramebufferTexture2D(GL_FRAMEBUFFER, GL_DEPTH_ATTACHMENT, GL_TEXTURE_2D_MULTISAMPLE, r->t_ms_depth, 0);
        const GLenum bufs[3] = { GL_COLOR_ATTACHMENT0, GL_COLOR_ATTACHMENT1, GL_COLOR_ATTACHMENT2 };
        glDrawBuffers(nt, bufs);
        GLenum st = glCheckFramebufferStatus(GL_FRAMEBUFFER);
        glBindFramebuffer(GL_FRAMEBUFFER, 0);
        r->ms_packed = packed;
        if (st != GL_FRAMEBUFFER_COMPLETE) {
            delete_targets(r);
            return rnd__err(err, errlen, RIG_EUNSUPPORTED, "GL: %d-sample G buffer incomplete (0x%x)", samples,
                            (unsigned)st);
        }
        r->ms_samples = samples;
    }
    r->t_diffuse = rnd__texture(GL_RGBA16F, w, h, GL_LINEAR);
    r->t_albedo = rnd__texture(GL_RGBA16F, w, h, GL_NEAREST);
    r->t_spec = rnd__texture(GL_RGBA16F, w, h, GL_NEAREST);
    r->t_depth = rnd__texture(GL_DEPTH_COMPONENT24, w, h, GL_NEAREST);
    r->t_tmp = rnd__texture(GL_RGBA16F, w, h, GL_LINEAR);
    r->t_diffuse2 = rnd__texture(GL_RGBA16F, w, h, GL_NEAREST);
    r->t_final = rnd__texture(GL_RGBA8, w, h, GL_NEAREST);
    GLuint g[3] = { r->t_diffuse, r->t_albedo, r->t_spec };
    r->fbo_g = rnd__fbo(g, 3, r->t_depth, err, errlen);
    r->fbo_tmp = r->fbo_g ? rnd__fbo(&r->t_tmp, 1, 0, err, errlen) : 0;
    r->fbo_d2 = r->fbo_tmp ? rnd__fbo(&r->t_diffuse2, 1, 0, err, errlen) : 0;
    r->fbo_final = r->fbo_d2 ? rnd__fbo(&r->t_final, 1, 0, err, errlen) : 0;
    glBindFramebuffer(GL_FRAMEBUFFER, 0);
    if (!r->fbo_final) {
        delete_targets(r);
        return RIG_EUNSUPPORTED;
    }
    r->fw = w;
    r->fh = h;
    r->ms_samples = samples;
    return rnd__gl_check("render targets", err, errlen);
}

static void bind_tex(GLuint prog, const char *name, int unit, GLenum target, GLuint tex)
{
    glActiveTexture(GL_TEXTURE0 + unit);
    glBindTexture(target, tex);
    glUniform1i(glGetUniformLocation(prog, name), unit);
}

/* ------------------------------------------------------------------ */
/* The frame                                                           */

/* Blends head h's shapes into its buffers; returns the buffer texture
 * holding the positions (the base when no shape is active). */
static GLuint blend_head(rnd_renderer *r, int hi, const float *w)
{
    head_slot *h = &r->heads[hi];
    int active[FACE_MESH_MAX_SHAPES];
    int na = 0;
    for (int s = 0; s < r->mesh->nshapes; s++)
        if (w[s] != 0.0f) active[na++] = s;
    if (na == 0) return r->tbo_base;
    if (!h->buf[0]) {
        glGenBuffers(2, h->buf);
        for (int k = 0; k < 2; k++) {
            glBindBuffer(GL_TEXTURE_BUFFER, h->buf[k]);
            glBufferData(GL_TEXTURE_BUFFER, (GLsizeiptr)((size_t)r->nverts * 4 * sizeof(float)), NULL,
                         GL_DYNAMIC_COPY);
            h->tbo[k] = buffer_texture(h->buf[k], GL_RGBA32F);
        }
        glBindBuffer(GL_TEXTURE_BUFFER, 0);
    }
    glUseProgram(r->p_blend);
    glUniform1i(glGetUniformLocation(r->p_blend, "u_nverts"), r->nverts);
    glBindVertexArray(r->vao_empty);
    glEnable(GL_RASTERIZER_DISCARD);
    GLuint src = r->tbo_base;
    int dst = 0;
    for (int first = 0; first < na; first += RND_SHAPES_PER_PASS) {
        int cnt = na - first < RND_SHAPES_PER_PASS ? na - first : RND_SHAPES_PER_PASS;
        int shp[RND_SHAPES_PER_PASS];
        float wt[RND_SHAPES_PER_PASS];
        for (int i = 0; i < cnt; i++) {
            shp[i] = active[first + i];
            wt[i] = w[active[first + i]];
        }
        glUniform1i(glGetUniformLocation(r->p_blend, "u_count"), cnt);
        glUniform1iv(glGetUniformLocation(r->p_blend, "u_shape"), cnt, shp);
        glUniform1fv(glGetUniformLocation(r->p_blend, "u_weight"), cnt, wt);
        bind_tex(r->p_blend, "u_src", 0, GL_TEXTURE_BUFFER, src);
        bind_tex(r->p_blend, "u_deltas", 1, GL_TEXTURE_BUFFER, r->tbo_deltas);
        glBindTransformFeedback(GL_TRANSFORM_FEEDBACK, r->tf);
        glBindBufferBase(GL_TRANSFORM_FEEDBACK_BUFFER, 0, h->buf[dst]);
        glBeginTransformFeedback(GL_POINTS);
        glDrawArrays(GL_POINTS, 0, r->nverts);
        glEndTransformFeedback();
        glBindBufferBase(GL_TRANSFORM_FEEDBACK_BUFFER, 0, 0);
        glBindTransformFeedback(GL_TRANSFORM_FEEDBACK, 0);
        r->stats.gl_draws++;
        r->stats.blend_passes++;
        src = h->tbo[dst];
        dst ^= 1;
    }
    glDisable(GL_RASTERIZER_DISCARD);
    return src;
}

/* Normals of head hi's positions into its normal buffer (one
 * transform-feedback pass); returns the buffer texture. */
static GLuint head_normals(rnd_renderer *r, int hi, GLuint pos)
{
    head_slot *h = &r->heads[hi];
    if (!h->nbuf) {
        glGenBuffers(1, &h->nbuf);
        glBindBuffer(GL_TEXTURE_BUFFER, h->nbuf);
        glBufferData(GL_TEXTURE_BUFFER, (GLsizeiptr)((size_t)r->nverts * 4 * sizeof(float)), NULL, GL_DYNAMIC_COPY);
        h->ntbo = buffer_texture(h->nbuf, GL_RGBA32F);
        glBindBuffer(GL_TEXTURE_BUFFER, 0);
    }
    glUseProgram(r->p_normals);
    glBindVertexArray(r->vao_empty);
    glEnable(GL_RASTERIZER_DISCARD);
    bind_tex(r->p_normals, "u_pos", 0, GL_TEXTURE_BUFFER, pos);
    bind_tex(r->p_normals, "u_adj_range", 1, GL_TEXTURE_BUFFER, r->tbo_range);
    bind_tex(r->p_normals, "u_adj_tris", 2, GL_TEXTURE_BUFFER, r->tbo_tris);
    glBindTransformFeedback(GL_TRANSFORM_FEEDBACK, r->tf);
    glBindBufferBase(GL_TRANSFORM_FEEDBACK_BUFFER, 0, h->nbuf);
    glBeginTransformFeedback(GL_POINTS);
    glDrawArrays(GL_POINTS, 0, r->nverts);
    glEndTransformFeedback();
    glBindBufferBase(GL_TRANSFORM_FEEDBACK_BUFFER, 0, 0);
    glBindTransformFeedback(GL_TRANSFORM_FEEDBACK, 0);
    glDisable(GL_RASTERIZER_DISCARD);
    r->stats.gl_draws++;
    return h->ntbo;
}

typedef struct frame_in {
    const rig_subject *s;
    int nheads;
    rnd_view view;
    frame_key *key; /* filled */
} frame_in;

static int find_cache(rnd_renderer *r, const frame_key *k)
{
    if (r->opt.no_frame_cache) return -1;
    for (int i = 0; i < RND_FRAME_CACHE; i++)
        if (r->cache[i].valid && !memcmp(&r->cache[i].key, k, sizeof *k)) return i;
    return -1;
}

static void cache_store(rnd_renderer *r, const frame_key *k, const uint8_t *rgb, size_t n)
{
    if (r->opt.no_frame_cache) return;
    int slot = 0;
    for (int i = 0; i < RND_FRAME_CACHE; i++) {
        if (!r->cache[i].valid) {
            slot = i;
            break;
        }
        if (r->cache[i].used < r->cache[slot].used) slot = i;
    }
    cache_entry *e = &r->cache[slot];
    if (e->cap < n) {
        uint8_t *p = realloc(e->rgb, n);
        if (!p) return; /* a cache miss later, nothing worse */
        e->rgb = p;
        e->cap = n;
    }
    memcpy(e->rgb, rgb, n);
    memcpy(&e->key, k, sizeof *k); /* bytes, padding included: keys are memcmp'd */
    e->valid = 1;
    e->used = ++r->clock;
}

/* Lights in view space (they stay with the camera): a warm key from the
 * upper left, a cool fill from the right, a rim from behind and above,
 * and a sky/ground hemispherical ambient so the sides of the face are not
 * black. Scaled in draw_frame so a surface facing the camera receives an
 * irradiance of exactly 1: lit skin then shows its albedo (issue 12). */
static const float LIGHT_DIR[3][3] = { { -0.50f, 0.50f, 0.75f }, { 0.75f, -0.05f, 0.65f }, { 0.30f, 0.55f, -0.80f } };
static const float LIGHT_COL[3][3] = { { 0.62f, 0.60f, 0.57f }, { 0.24f, 0.26f, 0.30f }, { 0.45f, 0.45f, 0.48f } };
/* The Neutral curve's black offset: 0, see composite.frag.glsl. */
#define NEUTRAL_F90 0.0f
static const float SKY[3] = { 0.44f, 0.45f, 0.48f }, GROUND[3] = { 0.27f, 0.26f, 0.25f };

/* The pixels the heads can cover, in window coordinates (x0, y0, x1, y1;
 * y up): the mesh's box padded by 5 cm (room for the blend shapes, the
 * mouth and the parts) through each head's model-view-projection, every
 * corner of it. The passes after the G pass are scissored to it (the
 * background outside needs no resolve, scattering or tone map). The whole
 * frame when a corner is behind the camera or the chart is drawn. */
static void heads_rect(const rnd_renderer *r, const rnd__camera *cam, const frame_key *k, int rect[4])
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
        model_view(cam, hi, mv);
        mat_mul(cam->proj, mv, mvp);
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

static int draw_frame(rnd_renderer *r, const rig_subject *s, gpu_subject *gs, const frame_key *k, char *err,
                      size_t errlen)
{
    const rnd_view *v = &k->view;
    int rc = ensure_targets(r, v->width, v->height, v->msaa, err, errlen);
    if (rc < 0) return rc;
    rnd__camera cam;
    rnd__camera_make(v, k->nheads, &cam);
    GLuint pos_tex[RND_MAX_HEADS], nrm_tex[RND_MAX_HEADS];
    /* Framebuffer 0 is incomplete without a surface, and a draw against it
     * fails even with rasterizer discard: bind ours before the blends. */
    glBindFramebuffer(GL_FRAMEBUFFER, r->fbo_g);
    for (int hi = 0; hi < k->nheads; hi++) {
        pos_tex[hi] = blend_head(r, hi, k->shape_w[hi]);
        nrm_tex[hi] = head_normals(r, hi, pos_tex[hi]);
        r->last_pos_buf[hi] = pos_tex[hi] == r->tbo_base ? r->buf_base
                              : pos_tex[hi] == r->heads[hi].tbo[0] ? r->heads[hi].buf[0]
                                                                  : r->heads[hi].buf[1];
    }
    /* Heads in the same state (--heads N with one state, a crowd) share
     * the first such head's sum: evaluated and uploaded once. */
    int basis_of[RND_MAX_HEADS];
    for (int hi = 0; hi < k->nheads; hi++) {
        basis_of[hi] = hi;
        if (v->static_hemoglobin) continue;
        for (int j = 0; j < hi; j++)
            if (basis_of[j] == j && !memcmp(&k->rs[j], &k->rs[hi], sizeof k->rs[hi])) {
                basis_of[hi] = j;
                break;
            }
        if (basis_of[hi] != hi) continue;
        rc = upload_basis(r, &r->heads[hi], s, &k->rs[hi], v->rig_per_fragment, !v->rig_per_fragment, err, errlen);
        if (rc < 0) return rc;
    }
    /* G pass, into the multisampled targets when anti-aliasing is on. */
    glBindFramebuffer(GL_FRAMEBUFFER, r->ms_samples ? r->fbo_ms : r->fbo_g);
    glViewport(0, 0, v->width, v->height);
    glClearColor(0, 0, 0, 0);
    glClearDepth(1.0);
    if (r->ms_samples && r->ms_packed) {
        static const GLuint zero4[4] = { 0, 0, 0, 0 };
        glClearBufferuiv(GL_COLOR, 0, zero4);
        glClear(GL_DEPTH_BUFFER_BIT);
    } else {
        glClear(GL_COLOR_BUFFER_BIT | GL_DEPTH_BUFFER_BIT);
    }
    int packed = r->ms_samples && r->ms_packed;
    glEnable(GL_DEPTH_TEST);
    glDepthFunc(GL_LESS);
    glDisable(GL_CULL_FACE);
    /* Lights scaled so that a normal facing the camera gets E = 1. */
    float ld[3][3], lc[3][3], e_front = 0.5f * (SKY[1] + GROUND[1]);
    for (int i = 0; i < 3; i++) {
        float l = sqrtf(LIGHT_DIR[i][0] * LIGHT_DIR[i][0] + LIGHT_DIR[i][1] * LIGHT_DIR[i][1] +
                        LIGHT_DIR[i][2] * LIGHT_DIR[i][2]);
        for (int c = 0; c < 3; c++) ld[i][c] = LIGHT_DIR[i][c] / l;
        if (ld[i][2] > 0.0f) e_front += LIGHT_COL[i][1] * ld[i][2];
    }
    float escale = 1.0f / e_front;
    for (int i = 0; i < 3; i++)
        for (int c = 0; c < 3; c++) lc[i][c] = LIGHT_COL[i][c] * escale;
    float sky[3], ground[3];
    for (int c = 0; c < 3; c++) {
        sky[c] = SKY[c] * escale;
        ground[c] = GROUND[c] * escale;
    }
    float up[3] = { cam.view[4], cam.view[5], cam.view[6] }; /* the head's +Y in view space */
    float mat[11][3];
    memset(mat, 0, sizeof mat);
    for (int c = 2; c < 10; c++) memcpy(mat[c], PART_MAT[c].rgb, sizeof mat[c]);
    int rig_mode = v->static_hemoglobin ? 0 : v->rig_per_fragment ? 2 : 1;
    GLuint progs[2] = { face_program(r, rig_mode, packed, err, errlen), packed ? r->p_chart_packed : r->p_chart };
    if (!progs[0]) return RIG_EINTERNAL;
    for (int pi = 0; pi < 2; pi++) {
        GLuint p = progs[pi];
        glUseProgram(p);
        glUniformMatrix4fv(glGetUniformLocation(p, "u_proj"), 1, GL_FALSE, cam.proj);
        glUniform3fv(glGetUniformLocation(p, "u_light_dir"), 3, &ld[0][0]);
        glUniform3fv(glGetUniformLocation(p, "u_light_col"), 3, &lc[0][0]);
        glUniform3fv(glGetUniformLocation(p, "u_sky"), 1, sky);
        glUniform3fv(glGetUniformLocation(p, "u_ground"), 1, ground);
        glUniform3fv(glGetUniformLocation(p, "u_up"), 1, up);
        glUniform3fv(glGetUniformLocation(p, "u_mat"), 11, &mat[0][0]);
        glUniform4fv(glGetUniformLocation(p, "u_eye_c"), 2, &r->eye_c[0][0]);
        glUniform4fv(glGetUniformLocation(p, "u_eye_g"), 2, &r->eye_g[0][0]);
        glUniform3fv(glGetUniformLocation(p, "u_iris"), 1, IRIS_RGB);
        glUniform3fv(glGetUniformLocation(p, "u_pupil"), 1, PUPIL_RGB);
        glUniform1i(glGetUniformLocation(p, "u_spec"), !v->no_specular);
    }
    GLuint p = progs[0];
    glUseProgram(p);
    bind_tex(p, "u_hnh0", 0, GL_TEXTURE_2D, gs->hnh0);
    bind_tex(p, "u_cm", 2, GL_TEXTURE_2D, gs->cm ? gs->cm : r->zero_tex);
    bind_tex(p, "u_lut", 3, GL_TEXTURE_2D, r->lut);
    bind_tex(p, "u_rest", 8, GL_TEXTURE_BUFFER, r->tbo_base);
    glBindVertexArray(r->vao_face);
    /* Front faces of every head first, then the back faces: a back face
     * is seen only through an open edge (the bust's cut, the mouth), so
     * behind the front faces already drawn it fails the early depth test
     * and is not shaded. One depth-tested pass over both keeps the same
     * nearest surface but shades the back of the head wherever it is
     * drawn before the face that hides it. */
    glEnable(GL_CULL_FACE);
    for (int side = 0; side < 2; side++) {
        glCullFace(side == 0 ? GL_BACK : GL_FRONT);
        for (int hi = 0; hi < k->nheads; hi++) {
            float mv[16];
            model_view(&cam, hi, mv);
            glUniformMatrix4fv(glGetUniformLocation(p, "u_model_view"), 1, GL_FALSE, mv);
            glUniform1f(glGetUniformLocation(p, "u_g"), k->rs[hi].global_scale);
            const head_slot *h = &r->heads[basis_of[hi]];
            glUniform4f(glGetUniformLocation(p, "u_back"), gs->hn_mean, gs->cm_mean,
                        v->static_hemoglobin ? 0.0f : h->b_mean, v->static_hemoglobin ? 0.0f : gs->h0_mean * h->s_mean);
            bind_tex(p, "u_basis", 4, GL_TEXTURE_2D, rig_mode == 2 ? h->basis : r->zero_tex);
            if (rig_mode == 1) {
                glBindBuffer(GL_ARRAY_BUFFER, h->bsv_buf);
                glVertexAttribPointer(3, 4, GL_FLOAT, GL_FALSE, 4 * sizeof(float), (void *)0);
                glEnableVertexAttribArray(3);
                glBindBuffer(GL_ARRAY_BUFFER, 0);
            } else {
                glDisableVertexAttribArray(3);
            }
            bind_tex(p, "u_pos", 7, GL_TEXTURE_BUFFER, pos_tex[hi]);
            bind_tex(p, "u_nrm", 6, GL_TEXTURE_BUFFER, nrm_tex[hi]);
            glDrawElements(GL_TRIANGLES, v->hide_parts ? r->nidx_skin : r->nidx, GL_UNSIGNED_INT, (void *)0);
            r->stats.gl_draws++;
        }
    }
    glDisable(GL_CULL_FACE);
    if (v->chart) {
        /* The chart through the same lights, resolve, SSS and tone map. */
        p = progs[1];
        glUseProgram(p);
        float mv[16];
        model_view(&cam, k->nheads, mv);
        glUniformMatrix4fv(glGetUniformLocation(p, "u_model_view"), 1, GL_FALSE, mv);
        glBindVertexArray(r->vao_chart);
        for (int q = 0; q < 25; q++) {
            float c[3] = { 0.03f, 0.03f, 0.03f }; /* the card's black backing */
            if (q > 0)
                for (int ch = 0; ch < 3; ch++) c[ch] = rig_srgb8_to_linear(rnd_chart_srgb[q - 1][ch]);
            glUniform3fv(glGetUniformLocation(p, "u_chart_col"), 1, c);
            glDrawArrays(GL_TRIANGLES, q * 6, 6);
            r->stats.gl_draws++;
        }
    }
    int rect[4];
    heads_rect(r, &cam, k, rect);
    int scissor = rect[0] > 0 || rect[1] > 0 || rect[2] < v->width || rect[3] < v->height;
    if (scissor) {
        /* Outside the rectangle every target reads as background (what
         * the unscissored passes write there), so the SSS taps that
         * reach past its edge and rnd_read_target see no stale pixels. */
        glClearColor(0, 0, 0, 0);
        GLuint fbs[3] = { r->ms_samples ? r->fbo_g : 0, r->fbo_tmp, r->fbo_d2 };
        for (int i = 0; i < 3; i++) {
            if (!fbs[i]) continue;
            glBindFramebuffer(GL_FRAMEBUFFER, fbs[i]);
            glClear(GL_COLOR_BUFFER_BIT);
        }
        glBindFramebuffer(GL_FRAMEBUFFER, r->fbo_final);
        glClearColor(BACKGROUND[0] / 255.0f, BACKGROUND[1] / 255.0f, BACKGROUND[2] / 255.0f, 1.0f);
        glClear(GL_COLOR_BUFFER_BIT);
        glClearColor(0, 0, 0, 0);
        glScissor(rect[0], rect[1], rect[2] - rect[0], rect[3] - rect[1]);
        glEnable(GL_SCISSOR_TEST);
    }
    if (r->ms_samples) {
        glDisable(GL_DEPTH_TEST);
        glBindFramebuffer(GL_FRAMEBUFFER, r->fbo_g);
        if (packed) {
            glUseProgram(r->p_resolve_packed);
            bind_tex(r->p_resolve_packed, "u_g", 0, GL_TEXTURE_2D_MULTISAMPLE, r->t_ms[0]);
            bind_tex(r->p_resolve_packed, "u_depth", 1, GL_TEXTURE_2D_MULTISAMPLE, r->t_ms_depth);
            glUniform2f(glGetUniformLocation(r->p_resolve_packed, "u_proj_z"), cam.proj[10], cam.proj[14]);
            glUniform1i(glGetUniformLocation(r->p_resolve_packed, "u_samples"), r->ms_samples);
        } else {
            glUseProgram(r->p_resolve);
            bind_tex(r->p_resolve, "u_d", 0, GL_TEXTURE_2D_MULTISAMPLE, r->t_ms[0]);
            bind_tex(r->p_resolve, "u_a", 1, GL_TEXTURE_2D_MULTISAMPLE, r->t_ms[1]);
            bind_tex(r->p_resolve, "u_s", 2, GL_TEXTURE_2D_MULTISAMPLE, r->t_ms[2]);
            glUniform1i(glGetUniformLocation(r->p_resolve, "u_samples"), r->ms_samples);
        }
        glBindVertexArray(r->vao_empty);
        glDrawArrays(GL_TRIANGLES, 0, 3);
        r->stats.gl_draws++;
    }
    glDisable(GL_DEPTH_TEST);
    glBindVertexArray(r->vao_empty);
    /* SSS on the diffuse irradiance only. */
    GLuint diffuse = r->t_diffuse;
    if (!v->no_sss) {
        glUseProgram(r->p_sss);
        glUniform2f(glGetUniformLocation(r->p_sss, "u_size"), (float)v->width, (float)v->height);
        glUniform1f(glGetUniformLocation(r->p_sss, "u_focal"), cam.focal_px);
        glUniform1f(glGetUniformLocation(r->p_sss, "u_width"), v->sss_width);
        if (r->kernel_taps != v->sss_taps) build_kernel(r, v->sss_taps);
        glUniform1i(glGetUniformLocation(r->p_sss, "u_n"), r->kernel_taps);
        glUniform4fv(glGetUniformLocation(r->p_sss, "u_kernel"), r->kernel_taps, &r->kernel[0][0]);
        glBindFramebuffer(GL_FRAMEBUFFER, r->fbo_tmp);
        bind_tex(r->p_sss, "u_src", 0, GL_TEXTURE_2D, r->t_diffuse);
        glUniform2f(glGetUniformLocation(r->p_sss, "u_dir"), 1.0f, 0.0f);
        glDrawArrays(GL_TRIANGLES, 0, 3);
        glBindFramebuffer(GL_FRAMEBUFFER, r->fbo_d2);
        bind_tex(r->p_sss, "u_src", 0, GL_TEXTURE_2D, r->t_tmp);
        glUniform2f(glGetUniformLocation(r->p_sss, "u_dir"), 0.0f, 1.0f);
        glDrawArrays(GL_TRIANGLES, 0, 3);
        r->stats.gl_draws += 2;
        r->stats.sss_passes += 2;
        diffuse = r->t_diffuse2;
    }
    /* Composite, tone map, sRGB. */
    glBindFramebuffer(GL_FRAMEBUFFER, r->fbo_final);
    glUseProgram(r->p_comp);
    bind_tex(r->p_comp, "u_diffuse", 0, GL_TEXTURE_2D, diffuse);
    bind_tex(r->p_comp, "u_albedo", 1, GL_TEXTURE_2D, r->t_albedo);
    bind_tex(r->p_comp, "u_spec", 2, GL_TEXTURE_2D, r->t_spec);
    glUniform1i(glGetUniformLocation(r->p_comp, "u_use_spec"), !v->no_specular);
    glUniform1f(glGetUniformLocation(r->p_comp, "u_exposure"), v->exposure);
    glUniform1i(glGetUniformLocation(r->p_comp, "u_tonemap"), v->tonemap);
    glUniform1i(glGetUniformLocation(r->p_comp, "u_show"), v->show_albedo);
    glUniform1f(glGetUniformLocation(r->p_comp, "u_f90"), NEUTRAL_F90);
    glUniform3f(glGetUniformLocation(r->p_comp, "u_bg"), BACKGROUND[0] / 255.0f, BACKGROUND[1] / 255.0f,
                BACKGROUND[2] / 255.0f);
    glDrawArrays(GL_TRIANGLES, 0, 3);
    r->stats.gl_draws++;
    glDisable(GL_SCISSOR_TEST);
    r->last_w = v->width;
    r->last_h = v->height;
    r->last_sss = !v->no_sss;
    r->last_heads = k->nheads;
    r->have_last = 1;
    r->stats.frames_rendered++;
    return rnd__gl_check("frame", err, errlen);
}

static int make_key(rnd_renderer *r, const rig_subject *s, const rig_state *const *states, int nheads,
                    const rnd_view *view, frame_key *k, char *err, size_t errlen)
{
    memset(k, 0, sizeof *k);
    k->s = s;
    k->neutral = s->neutral;
    k->nheads = nheads;
    view_defaults(view, &k->view);
    k->view.heads = nheads;
    int rc = view_check(&k->view, err, errlen);
    if (rc < 0) return rc;
    rc = ensure_mesh_cpu(r, err, errlen);
    if (rc < 0) return rc;
    for (int i = 0; i < nheads; i++) {
        rig_state neutral;
        const rig_state *st = states ? states[i] : NULL;
        if (!st) {
            rig_state_init(&neutral);
            st = &neutral;
        }
        rig_error rerr;
        rerr.msg[0] = 0;
        if (rig_state_resolve(s, st, &k->rs[i], &rerr) < 0)
            return rnd__err(err, errlen, rerr.code ? rerr.code : RIG_EINVAL, "head %d: %s", i, rerr.msg);
        if (k->view.arkit_curves)
            rc = face_arkit_shape_weights(r->mesh, k->view.arkit_curves, k->shape_w[i], FACE_MESH_MAX_SHAPES, err, errlen);
        else
            rc = face_expressions_weights(&r->expr, r->mesh, st, k->shape_w[i], FACE_MESH_MAX_SHAPES, err, errlen);
        if (rc < 0) return rc;
        if (k->view.static_hemoglobin) { /* the rig is off: colour ignores the state */
            memset(&k->rs[i], 0, sizeof k->rs[i]);
            k->rs[i].global_scale = 1.0f;
        }
    }
    /* The curves now live in shape_w and the head angles: keys compare
     * values, never the caller's pointer. */
    k->view.arkit_curves = NULL;
    return 0;
}

static pbo_slot *free_slot(rnd_renderer *r)
{
    for (int i = 0; i < RND_MAX_INFLIGHT; i++)
        if (!r->ring[i].ticket) return &r->ring[i];
    return NULL;
}

static int slot_cpu(pbo_slot *sl, size_t n)
{
    if (sl->cpu_cap >= n) return 0;
    uint8_t *p = realloc(sl->cpu, n);
    if (!p) return RIG_ENOMEM;
    sl->cpu = p;
    sl->cpu_cap = n;
    return 0;
}

int rnd_render_start(rnd_renderer *r, const rig_subject *s, const rig_state *const *states, int nheads,
                     const rnd_view *view, char *err, size_t errlen)
{
    if (!r || !s) return rnd__err(err, errlen, RIG_EINVAL, "render: NULL renderer or subject");
    if (nheads < 1 || nheads > RND_MAX_HEADS)
        return rnd__err(err, errlen, RIG_ERANGE, "render: %d heads; 1 to %d", nheads, RND_MAX_HEADS);
    int rc = check_thread(r, err, errlen);
    if (rc < 0) return rc;
    pbo_slot *sl = free_slot(r);
    if (!sl)
        return rnd__err(err, errlen, RIG_ERANGE, "render: %d frames already in flight; finish one first",
                        RND_MAX_INFLIGHT);
    frame_key *k = &sl->key;
    rc = make_key(r, s, states, nheads, view, k, err, errlen);
    if (rc < 0) return rc;
    size_t n = (size_t)k->view.width * k->view.height * 3;
    int hit = find_cache(r, k);
    if (hit >= 0) {
        if (slot_cpu(sl, n) < 0) return rnd__err(err, errlen, RIG_ENOMEM, "render: out of memory");
        memcpy(sl->cpu, r->cache[hit].rgb, n);
        r->cache[hit].used = ++r->clock;
        sl->cached = 1;
        sl->w = k->view.width;
        sl->h = k->view.height;
        sl->ticket = r->next_ticket++;
        if (r->next_ticket <= 0) r->next_ticket = 1;
        r->stats.frames_reused++;
        return sl->ticket;
    }
    rc = ensure_gl(r, err, errlen);
    if (rc < 0) return rc;
    rc = ensure_mesh_gpu(r, err, errlen);
    if (rc < 0) return rc;
    rc = ensure_lut(r, err, errlen);
    if (rc < 0) return rc;
    gpu_subject *gs = NULL;
    rc = ensure_subject(r, s, &gs, err, errlen);
    if (rc < 0) return rc;
    rc = draw_frame(r, s, gs, k, err, errlen);
    if (rc < 0) return rc;
    /* Readback into this slot's PBO; the copy runs while we return. */
    size_t bytes = (size_t)k->view.width * k->view.height * 4;
    if (!sl->pbo) glGenBuffers(1, &sl->pbo);
    glBindBuffer(GL_PIXEL_PACK_BUFFER, sl->pbo);
    if (sl->pbo_cap < bytes) {
        glBufferData(GL_PIXEL_PACK_BUFFER, (GLsizeiptr)bytes, NULL, GL_STREAM_READ);
        sl->pbo_cap = bytes;
    }
    glBindFramebuffer(GL_READ_FRAMEBUFFER, r->fbo_final);
    glReadBuffer(GL_COLOR_ATTACHMENT0);
    glReadPixels(0, 0, k->view.width, k->view.height, GL_RGBA, GL_UNSIGNED_BYTE, (void *)0);
    glBindBuffer(GL_PIXEL_PACK_BUFFER, 0);
    sl->fence = glFenceSync(GL_SYNC_GPU_COMMANDS_COMPLETE, 0);
    glFlush();
    r->stats.readbacks++;
    rc = rnd__gl_check("readback", err, errlen);
    if (rc < 0) return rc;
    sl->cached = 0;
    sl->w = k->view.width;
    sl->h = k->view.height;
    sl->ticket = r->next_ticket++;
    if (r->next_ticket <= 0) r->next_ticket = 1;
    return sl->ticket;
}

int rnd_render_finish(rnd_renderer *r, int ticket, uint8_t *rgb_out, char *err, size_t errlen)
{
    if (!r || ticket <= 0) return rnd__err(err, errlen, RIG_EINVAL, "render: bad ticket %d", ticket);
    int rc = check_thread(r, err, errlen);
    if (rc < 0) return rc;
    pbo_slot *sl = NULL;
    for (int i = 0; i < RND_MAX_INFLIGHT; i++)
        if (r->ring[i].ticket == ticket) sl = &r->ring[i];
    if (!sl) return rnd__err(err, errlen, RIG_ENOTFOUND, "render: no frame in flight with ticket %d", ticket);
    size_t n = (size_t)sl->w * sl->h * 3;
    if (sl->cached) {
        if (rgb_out) memcpy(rgb_out, sl->cpu, n);
        sl->ticket = 0;
        return 0;
    }
    /* A frame's fence normally signals within a frame time; 10 s means a
     * hung driver, reported instead of waiting forever. */
    GLenum w = glClientWaitSync(sl->fence, GL_SYNC_FLUSH_COMMANDS_BIT, 10000000000ull);
    glDeleteSync(sl->fence);
    sl->fence = 0;
    sl->ticket = 0;
    if (w == GL_TIMEOUT_EXPIRED || w == GL_WAIT_FAILED)
        return rnd__err(err, errlen, RIG_EINTERNAL, "GL: frame readback did not complete (fence %s)",
                        w == GL_TIMEOUT_EXPIRED ? "timed out" : "failed");
    if (slot_cpu(sl, n) < 0) return rnd__err(err, errlen, RIG_ENOMEM, "render: out of memory");
    glBindBuffer(GL_PIXEL_PACK_BUFFER, sl->pbo);
    const uint8_t *px = glMapBufferRange(GL_PIXEL_PACK_BUFFER, 0, (GLsizeiptr)((size_t)sl->w * sl->h * 4),
                                         GL_MAP_READ_BIT);
    if (!px) {
        glBindBuffer(GL_PIXEL_PACK_BUFFER, 0);
        return rnd__gl_check("map readback", err, errlen) < 0 ? RIG_EINTERNAL
                                                                : rnd__err(err, errlen, RIG_EINTERNAL,
                                                                           "GL: cannot map the readback buffer");
    }
    /* GL's row 0 is the bottom; ours is the top. */
    for (int y = 0; y < sl->h; y++) {
        const uint8_t *src = px + (size_t)(sl->h - 1 - y) * sl->w * 4;
        uint8_t *dst = sl->cpu + (size_t)y * sl->w * 3;
        for (int x = 0; x < sl->w; x++) {
            dst[3 * x] = src[4 * x];
            dst[3 * x + 1] = src[4 * x + 1];
            dst[3 * x + 2] = src[4 * x + 2];
        }
    }
    glUnmapBuffer(GL_PIXEL_PACK_BUFFER);
    glBindBuffer(GL_PIXEL_PACK_BUFFER, 0);
    cache_store(r, &sl->key, sl->cpu, n);
    if (rgb_out) memcpy(rgb_out, sl->cpu, n);
    return rnd__gl_check("readback map", err, errlen);
}

int rnd_render_heads(rnd_renderer *r, const rig_subject *s, const rig_state *const *states, int nheads,
                     const rnd_view *view, uint8_t *rgb_out, char *err, size_t errlen)
{
    int t = rnd_render_start(r, s, states, nheads, view, err, errlen);
    if (t < 0) return t;
    return rnd_render_finish(r, t, rgb_out, err, errlen);
}

int rnd_render(rnd_renderer *r, const rig_subject *s, const rig_state *st, const rnd_view *view,
               uint8_t *rgb_out, char *err, size_t errlen)
{
    int n = view && view->heads > 0 ? view->heads : 1;
    if (n > RND_MAX_HEADS) return rnd__err(err, errlen, RIG_ERANGE, "render: %d heads; 1 to %d", n, RND_MAX_HEADS);
    const rig_state *states[RND_MAX_HEADS];
    for (int i = 0; i < n; i++) states[i] = st;
    return rnd_render_heads(r, s, states, n, view, rgb_out, err, errlen);
}

int rnd_read_target(rnd_renderer *r, rnd_target which, float *out, char *err, size_t errlen)
{
    if (!r || !out) return rnd__err(err, errlen, RIG_EINVAL, "read_target: NULL argument");
    int rc = check_thread(r, err, errlen);
    if (rc < 0) return rc;
    if (!r->gl_ready || !r->have_last)
        return rnd__err(err, errlen, RIG_ENOTFOUND, "read_target: no frame rendered yet");
    GLuint fbo = r->fbo_g;
    GLenum att = GL_COLOR_ATTACHMENT0;
    switch (which) {
    case RND_TARGET_DIFFUSE:
        if (r->last_sss) fbo = r->fbo_d2;
        break;
    case RND_TARGET_ALBEDO: att = GL_COLOR_ATTACHMENT1; break;
    case RND_TARGET_SPECULAR: att = GL_COLOR_ATTACHMENT2; break;
    default: return rnd__err(err, errlen, RIG_EINVAL, "read_target: unknown target %d", (int)which);
    }
    int w = r->last_w, h = r->last_h;
    float *tmp = malloc((size_t)w * h * 4 * sizeof(float));
    if (!tmp) return rnd__err(err, errlen, RIG_ENOMEM, "read_target: out of memory");
    glBindFramebuffer(GL_READ_FRAMEBUFFER, fbo);
    glReadBuffer(att);
    glReadPixels(0, 0, w, h, GL_RGBA, GL_FLOAT, tmp);
    for (int y = 0; y < h; y++)
        memcpy(out + (size_t)y * w * 4, tmp + (size_t)(h - 1 - y) * w * 4, (size_t)w * 4 * sizeof(float));
    free(tmp);
    r->stats.readbacks++;
    return rnd__gl_check("read_target", err, errlen);
}

/* ------------------------------------------------------------------ */
/* UV-space mode                                                       */

int rnd_render_uv(rnd_renderer *r, const rig_subject *s, const rig_state *st, rnd_uv_content content, float *out,
                  char *err, size_t errlen)
{
    if (!r || !s || !out) return rnd__err(err, errlen, RIG_EINVAL, "render_uv: NULL argument");
    if (content != RND_UV_HEMOGLOBIN && content != RND_UV_ALBEDO)
        return rnd__err(err, errlen, RIG_EINVAL, "render_uv: unknown content %d", (int)content);
    rig_state neutral;
    if (!st) {
        rig_state_init(&neutral);
        st = &neutral;
    }
    rig_resolved rs;
    rig_error rerr;
    rerr.msg[0] = 0;
    if (rig_state_resolve(s, st, &rs, &rerr) < 0)
        return rnd__err(err, errlen, rerr.code ? rerr.code : RIG_EINVAL, "%s", rerr.msg);
    int rc = ensure_gl(r, err, errlen);
    if (rc < 0) return rc;
    if (content == RND_UV_ALBEDO && (rc = ensure_lut(r, err, errlen)) < 0) return rc;
    gpu_subject *gs = NULL;
    rc = ensure_subject(r, s, &gs, err, errlen);
    if (rc < 0) return rc;
    rc = upload_basis(r, &r->heads[0], s, &rs, 1, 0, err, errlen);
    if (rc < 0) return rc;
    int W = s->width, H = s->height;
    int band = (int)(UV_BAND_TEXELS / (size_t)W);
    if (band < 1) band = 1;
    if (band > H) band = H;
    if (r->uw != W || r->uh != band) {
        glDeleteTextures(1, &r->t_uv);
        glDeleteFramebuffers(1, &r->fbo_uv);
        r->t_uv = rnd__texture(GL_RGBA32F, W, band, GL_NEAREST);
        r->fbo_uv = rnd__fbo(&r->t_uv, 1, 0, err, errlen);
        if (!r->fbo_uv) {
            glDeleteTextures(1, &r->t_uv);
            r->t_uv = 0;
            r->uw = r->uh = 0;
            return RIG_EUNSUPPORTED;
        }
        r->uw = W;
        r->uh = band;
    }
    float *tmp = malloc((size_t)W * band * 4 * sizeof(float));
    if (!tmp) return rnd__err(err, errlen, RIG_ENOMEM, "render_uv: out of memory");
    GLuint p = r->p_uv;
    glUseProgram(p);
    bind_tex(p, "u_hn", 0, GL_TEXTURE_2D, gs->hn);
    bind_tex(p, "u_h0", 1, GL_TEXTURE_2D, gs->h0);
    bind_tex(p, "u_cm", 2, GL_TEXTURE_2D, gs->cm ? gs->cm : r->zero_tex);
    bind_tex(p, "u_basis", 3, GL_TEXTURE_2D, r->heads[0].basis);
    bind_tex(p, "u_lut", 4, GL_TEXTURE_2D, content == RND_UV_ALBEDO ? r->lut : r->zero_tex);
    glUniform2i(glGetUniformLocation(p, "u_size"), W, H);
    glUniform2i(glGetUniformLocation(p, "u_bsize"), s->basis_width, s->basis_height);
    glUniform1i(glGetUniformLocation(p, "u_rig"), 1);
    glUniform1f(glGetUniformLocation(p, "u_g"), rs.global_scale);
    glUniform1i(glGetUniformLocation(p, "u_content"), (int)content);
    glBindVertexArray(r->vao_empty);
    glBindFramebuffer(GL_FRAMEBUFFER, r->fbo_uv);
    glDisable(GL_DEPTH_TEST);
    for (int y0 = 0; y0 < H; y0 += band) {
        int rows = H - y0 < band ? H - y0 : band;
        /* Fragment row y of the band is map row y0 + y. */
        glViewport(0, 0, W, rows);
        glUniform1i(glGetUniformLocation(p, "u_y0"), y0);
        glDrawArrays(GL_TRIANGLES, 0, 3);
        r->stats.gl_draws++;
        glReadPixels(0, 0, W, rows, GL_RGBA, GL_FLOAT, tmp);
        r->stats.readbacks++;
        for (size_t i = 0; i < (size_t)W * rows; i++) {
            size_t o = (size_t)y0 * W + i;
            if (content == RND_UV_HEMOGLOBIN) {
                out[o] = tmp[4 * i];
            } else {
                out[3 * o] = tmp[4 * i];
                out[3 * o + 1] = tmp[4 * i + 1];
                out[3 * o + 2] = tmp[4 * i + 2];
            }
        }
    }
    free(tmp);
    return rnd__gl_check("render_uv", err, errlen);
}

int rnd_read_positions(rnd_renderer *r, int head, float *pos, int *nverts, char *err, size_t errlen)
{
    if (!r || !nverts) return rnd__err(err, errlen, RIG_EINVAL, "read_positions: NULL argument");
    *nverts = 0;
    int rc = check_thread(r, err, errlen);
    if (rc < 0) return rc;
    if (!r->gl_ready || !r->have_last || head < 0 || head >= r->last_heads)
        return rnd__err(err, errlen, RIG_ENOTFOUND, "read_positions: no head %d in the last frame", head);
    *nverts = r->nskin;
    if (!pos) return 0;
    float *tmp = malloc((size_t)r->nverts * 4 * sizeof(float));
    if (!tmp) return rnd__err(err, errlen, RIG_ENOMEM, "read_positions: out of memory");
    glBindBuffer(GL_TEXTURE_BUFFER, r->last_pos_buf[head]);
    glGetBufferSubData(GL_TEXTURE_BUFFER, 0, (GLsizeiptr)((size_t)r->nverts * 4 * sizeof(float)), tmp);
    glBindBuffer(GL_TEXTURE_BUFFER, 0);
    for (int i = 0; i < r->nskin; i++)
        for (int c = 0; c < 3; c++) pos[3 * (size_t)i + c] = tmp[4 * (size_t)i + c];
    free(tmp);
    return rnd__gl_check("read_positions", err, errlen);
}

/* ------------------------------------------------------------------ */
/* Export for the web viewer                                           */

typedef struct jbuf {
    char *s;
    size_t n, cap;
    int oom;
} jbuf;

static void jb(jbuf *b, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static void jb(jbuf *b, const char *fmt, ...)
{
    if (b->oom) return;
    va_list ap;
    va_start(ap, fmt);
    int n = vsnprintf(b->s ? b->s + b->n : NULL, b->s ? b->cap - b->n : 0, fmt, ap);
    va_end(ap);
    if (n < 0) {
        b->oom = 1;
        return;
    }
    if (!b->s || b->n + (size_t)n + 1 > b->cap) {
        size_t cap = (b->cap ? b->cap : 4096);
        while (cap < b->n + (size_t)n + 1) cap *= 2;
        char *t = realloc(b->s, cap);
        if (!t) {
            b->oom = 1;
            return;
        }
        b->s = t;
        b->cap = cap;
        va_start(ap, fmt);
        vsnprintf(b->s + b->n, b->cap - b->n, fmt, ap);
        va_end(ap);
    }
    b->n += (size_t)n;
}

static void jb_floats(jbuf *b, const char *name, const float *v, int n)
{
    jb(b, "\"%s\":[", name);
    for (int i = 0; i < n; i++) jb(b, "%s%.9g", i ? "," : "", (double)v[i]);
    jb(b, "],");
}

void rnd_mesh_export_free(rnd_mesh_export *e)
{
    if (!e) return;
    free(e->json);
    for (int i = 0; i < e->narrays; i++) free(e->array[i].data);
    memset(e, 0, sizeof *e);
}

int rnd_renderer_export_mesh(rnd_renderer *r, rnd_mesh_export *out, char *err, size_t errlen)
{
    if (!r || !out) return rnd__err(err, errlen, RIG_EINVAL, "export: NULL");
    memset(out, 0, sizeof *out);
    mesh_arrays ma;
    int rc = mesh_arrays_build(r, &ma, err, errlen);
    if (rc < 0) return rc;
    /* Deltas go sparse (the dense array is ~40 MB): per shape, the
     * vertices it moves, in the order the dense index runs. */
    size_t nd = 0;
    for (size_t i = 0; i < ma.S * ma.V; i++) {
        const float *d = ma.deltas + 4 * i;
        nd += d[0] != 0.0f || d[1] != 0.0f || d[2] != 0.0f;
    }
    uint32_t *dstart = malloc((ma.S + 1) * sizeof *dstart), *dvert = malloc((nd + 1) * sizeof *dvert);
    float *dxyz = malloc((nd * 3 + 1) * sizeof *dxyz);
    jbuf b = { 0 };
    if (!dstart || !dvert || !dxyz) {
        rc = rnd__err(err, errlen, RIG_ENOMEM, "export: out of memory");
        goto fail;
    }
    size_t k = 0;
    for (size_t s = 0; s < ma.S; s++) {
        dstart[s] = (uint32_t)k;
        for (size_t v = 0; v < ma.V; v++) {
            const float *d = ma.deltas + 4 * (s * ma.V + v);
            if (d[0] == 0.0f && d[1] == 0.0f && d[2] == 0.0f) continue;
            dvert[k] = (uint32_t)v;
            memcpy(dxyz + 3 * k, d, 3 * sizeof(float));
            k++;
        }
    }
    dstart[ma.S] = (uint32_t)k;
    /* The constants draw_frame sets as uniforms, computed the same way. */
    float ld[3][3], lc[3][3], e_front = 0.5f * (SKY[1] + GROUND[1]);
    for (int i = 0; i < 3; i++) {
        float l = sqrtf(LIGHT_DIR[i][0] * LIGHT_DIR[i][0] + LIGHT_DIR[i][1] * LIGHT_DIR[i][1] +
                        LIGHT_DIR[i][2] * LIGHT_DIR[i][2]);
        for (int c = 0; c < 3; c++) ld[i][c] = LIGHT_DIR[i][c] / l;
        if (ld[i][2] > 0.0f) e_front += LIGHT_COL[i][1] * ld[i][2];
    }
    float escale = 1.0f / e_front, sky[3], ground[3];
    for (int i = 0; i < 3; i++)
        for (int c = 0; c < 3; c++) lc[i][c] = LIGHT_COL[i][c] * escale;
    for (int c = 0; c < 3; c++) {
        sky[c] = SKY[c] * escale;
        ground[c] = GROUND[c] * escale;
    }
    float mat[11][3];
    memset(mat, 0, sizeof mat);
    for (int c = 2; c < 10; c++) memcpy(mat[c], PART_MAT[c].rgb, sizeof mat[c]);
    if (r->kernel_taps != SSS_SAMPLES) build_kernel(r, SSS_SAMPLES);
    const face_mesh *m = r->mesh;
    jb(&b, "{\"nverts\":%zu,\"nskin\":%d,\"nidx\":%d,\"nidx_skin\":%d,\"nshapes\":%zu,\"shapes_per_pass\":%d,",
       ma.V, r->nskin, r->nidx, r->nidx_skin, ma.S, RND_SHAPES_PER_PASS);
    jb_floats(&b, "bbox_min", r->bbox_min, 3);
    jb_floats(&b, "bbox_max", r->bbox_max, 3);
    jb_floats(&b, "eye_c", &r->eye_c[0][0], 8);
    jb_floats(&b, "eye_g", &r->eye_g[0][0], 8);
    jb_floats(&b, "mat", &mat[0][0], 33);
    jb_floats(&b, "iris", IRIS_RGB, 3);
    jb_floats(&b, "pupil", PUPIL_RGB, 3);
    jb_floats(&b, "light_dir", &ld[0][0], 9);
    jb_floats(&b, "light_col", &lc[0][0], 9);
    jb_floats(&b, "sky", sky, 3);
    jb_floats(&b, "ground", ground, 3);
    jb_floats(&b, "sss_kernel", &r->kernel[0][0], 4 * r->kernel_taps);
    jb_floats(&b, "head_centre", HEAD_CENTRE, 3);
    float hs[3] = { HEAD_HALF_W, HEAD_HALF_H, HEAD_SPACING };
    jb_floats(&b, "head_half_w_h_spacing", hs, 3);
    float bg[3] = { BACKGROUND[0] / 255.0f, BACKGROUND[1] / 255.0f, BACKGROUND[2] / 255.0f };
    jb_floats(&b, "background", bg, 3);
    jb(&b, "\"sss_taps\":%d,\"f90\":%.9g,\"fov_deg\":25,\"msaa\":4,\"shape_names\":[", r->kernel_taps,
       (double)NEUTRAL_F90);
    for (int i = 0; i < m->nshapes; i++) jb(&b, "%s\"%s\"", i ? "," : "", m->shape_names[i]);
    /* The expression table (emotion state -> shape weights) in force. */
    jb(&b, "],\"expressions\":{");
    for (int i = 0; i < r->expr.nstates; i++) {
        const face_expr_state *es = &r->expr.state[i];
        jb(&b, "%s\"%s\":{", i ? "," : "", es->name);
        for (int t = 0; t < es->nterms; t++)
            jb(&b, "%s\"%s\":%.9g", t ? "," : "", es->term[t].shape, (double)es->term[t].weight);
        jb(&b, "}");
    }
    /* The ARKit curve map: curve index -> the mesh's shape indices. */
    jb(&b, "},\"arkit\":[");
    for (int c = 0; c < FACE_ARKIT_SHAPE_CURVES; c++) {
        const face_mesh_arkit *e = NULL;
        for (int q = 0; q < m->narkit; q++)
            if (!strcmp(m->arkit[q].name, arkit_curve_names[c])) e = &m->arkit[q];
        jb(&b, "%s{\"curve\":\"%s\",\"shapes\":[", c ? "," : "", arkit_curve_names[c]);
        for (int s = 0; e && s < e->nshapes; s++) jb(&b, "%s%d", s ? "," : "", e->shape[s]);
        jb(&b, "]}");
    }
    jb(&b, "]}");
    if (b.oom) {
        rc = rnd__err(err, errlen, RIG_ENOMEM, "export: out of memory");
        goto fail;
    }
    out->json = b.s;
    b.s = NULL;
    const struct { const char *name; int type; void **data; size_t count; } arr[] = {
        { "base", RND_EXPORT_F32, (void **)&ma.base, ma.V * 4 },
        { "attr", RND_EXPORT_F32, (void **)&ma.attr, ma.V * 8 },
        { "index", RND_EXPORT_U32, (void **)&ma.idx, ma.T * 3 },
        { "adj_range", RND_EXPORT_I32, (void **)&ma.range, ma.V * 2 },
        { "adj_tris", RND_EXPORT_I32, (void **)&ma.tris, (ma.total + 1) * 4 },
        { "delta_start", RND_EXPORT_U32, (void **)&dstart, ma.S + 1 },
        { "delta_vertex", RND_EXPORT_U32, (void **)&dvert, nd },
        { "delta_xyz", RND_EXPORT_F32, (void **)&dxyz, nd * 3 },
    };
    for (size_t i = 0; i < sizeof arr / sizeof arr[0]; i++) {
        snprintf(out->array[i].name, sizeof out->array[i].name, "%s", arr[i].name);
        out->array[i].type = arr[i].type;
        out->array[i].data = *arr[i].data;
        out->array[i].count = arr[i].count;
        *arr[i].data = NULL;
        out->narrays++;
    }
    mesh_arrays_free(&ma);
    return 0;
fail:
    free(b.s);
    free(dstart);
    free(dvert);
    free(dxyz);
    mesh_arrays_free(&ma);
    rnd_mesh_export_free(out);
    return rc;
}
