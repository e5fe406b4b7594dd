/* rnd.h — the Blush renderer: headless EGL/OpenGL drawing the face of
 * face/face.h with the rig of rig/rig.h and the skin colour of skin/skin.h.
 * Only this module links EGL and GL.
 */
#ifndef BLUSH_RND_H
#define BLUSH_RND_H

#include <stddef.h>
#include <stdint.h>

#include "face.h"
#include "rig.h"
#include "skin.h"

#ifdef __cplusplus
extern "C" {
#endif




/* ---- renderer: begin ---- */
/* The headless renderer (docs/RENDER.md): EGL with no window system, one
 * OpenGL 3.3+ core context owned by one thread, drawing the face mesh with
 * GPU blend shapes and the skin shader of the paper's section 6.
 *
 * Per frame, skipping whatever the view does not need:
 *   1. blend shapes on the GPU (transform feedback; only non-zero weights
 *      are visited), normals recomputed on the welded surface;
 *   2. hemoglobin from the subject's basis textures in the fragment shader
 *      (MODEL.md section 3; Σ wᵢ Δbᵢ and Σ wᵢ Δsᵢ combined on the CPU at
 *      Bw×Bh, upsampled in the shader with the exact GL_LINEAR weights);
 *   3. albedo from the skin LUT (MODEL.md section 5, cube-root coordinates);
 *   4. into three render targets: diffuse irradiance (+ depth), albedo,
 *      specular (Kelemen/Szirmay-Kalos, spatially varying roughness);
 *      screen-space separable SSS on the diffuse only (two 1-D passes,
 *      kernel width scaled by depth); composite diffuse·albedo + specular,
 *      tone map (Khronos PBR Neutral by default, filmic as an option), sRGB.
 *   The G pass is 4x multisampled by default; eyes, teeth, gums, tongue and
 *   the mouth socket (face_parts) follow the same weight vector as the skin.
 * The emotion states drive both the hemoglobin and the expression blend
 * shapes (face_expressions_*); exercise, alcohol and the global scale touch
 * colour only.
 *
 * Usage (on the one thread that will own the GL context):
 *   rnd_renderer *r = NULL;
 *   char err[512];
 *   if (rnd_renderer_create(NULL, &r, err, sizeof err) < 0) die(err);
 *   rnd_view v = { .width = 512, .height = 512 };
 *   uint8_t *rgb = malloc(512 * 512 * 3);
 *   if (rnd_render(r, subject, &state, &v, rgb, err, sizeof err) < 0) die(err);
 *   ...
 *   rnd_renderer_forget_subject(r, subject);  // before rig_subject_free
 *   rnd_renderer_destroy(r);
 *
 * Threads
 *   A renderer and its GL context belong to one thread: the thread that
 *   first touches GL (the first render call, or rnd_renderer_create when
 *   opt->eager is set). Every rnd_renderer_* / rnd_render* call on one
 *   renderer must come from that thread; a call from another thread is
 *   refused with RIG_EINVAL (checked, not undefined). rig_subject objects
 *   passed in are only read, and must stay alive (and unchanged) until
 *   rnd_renderer_forget_subject or rnd_renderer_destroy. The expression
 *   table and rnd_view_* helpers are pure and thread-safe.
 *
 * Laziness ("no subscriber, no GL work")
 *   Creating a renderer does no EGL or GL work unless opt->eager is set;
 *   nothing but a render call does GL work; a render whose (subject, state,
 *   view) equals a recent one returns the cached pixels without touching GL
 *   (counted in rnd_stats.frames_reused); a hemoglobin-only consumer should
 *   call rig_eval on the CPU and never create a renderer at all.
 */

/* Limits, each with its reason. */
/* Frame side: 4096² needs ~400 MB of float render targets already. */
#define RND_MAX_SIDE 4096
/* Heads per frame: figure 1 has five; eight keeps per-head buffers small. */
#define RND_MAX_HEADS 8
/* Blend shapes blended per transform-feedback pass (uniform array size);
 * more active shapes take more passes, so any number works. */
#define RND_SHAPES_PER_PASS 64
/* Frames remembered for "no state change, no re-render". */
#define RND_FRAME_CACHE 4
/* In-flight asynchronous readbacks (PBO ring). */
#define RND_MAX_INFLIGHT 4

typedef enum rnd_platform {
    RND_PLATFORM_AUTO = 0,    /* device (a GPU driver's), then surfaceless, then default */
    RND_PLATFORM_DEVICE,      /* EGL_EXT_platform_device, any device incl. software */
    RND_PLATFORM_SURFACELESS, /* EGL_MESA_platform_surfaceless (llvmpipe on a CPU machine) */
    RND_PLATFORM_DEFAULT      /* eglGetDisplay(EGL_DEFAULT_DISPLAY) */
} rnd_platform;

/* Zero means default for every field. */
typedef struct rnd_options {
    rnd_platform platform;
    int device_index;          /* with RND_PLATFORM_DEVICE: which device (0 first) */
    const char *mesh_path;     /* NULL: face_mesh_default_path(); loaded at the first face render */
    const char *expressions_path; /* NULL: the built-in table; else a JSON file (docs/RENDER.md) */
    int eager;                 /* create the EGL context in rnd_renderer_create */
    int no_frame_cache;        /* always re-render (tests, benchmarks) */
    int quiet;                 /* do not log the chosen platform / GL_RENDERER */
    const char *parts_path;    /* eyes and mouth; NULL: ict_eyes_mouth.gltf beside the mesh, if present */
    int no_parts;              /* draw the skin alone (empty eye and mouth openings) */
    /* Where the one-line log goes; NULL: stderr, prefixed "rnd: ". */
    void (*log)(void *ud, const char *line);
    void *log_ud;
} rnd_options;

/* A camera and what to draw. Zero means default for every field. */
typedef struct rnd_view {
    int width, height;     /* pixels; 0: 512 */
    float yaw_deg;         /* orbit about the head's vertical axis; + moves the camera to the subject's left (+X) */
    float pitch_deg;       /* + looks from above */
    float distance;        /* metres from the look-at point; 0: fit the heads */
    float fov_deg;         /* vertical field of view; 0: 25 */
    int heads;             /* heads in a row; 0: 1 */
    int no_sss;            /* skip the subsurface-scattering passes */
    int no_specular;       /* skip the specular term */
    int static_hemoglobin; /* benchmark: sample Hn as a plain texture, no rig */
    /* The rig's low-frequency basis sum is sampled once per vertex and
     * interpolated (the default: its cost per fragment is one varying);
     * 1 samples it per fragment, bilinear as MODEL.md's upsampling, for a
     * reference (docs/RENDER.md gives the difference between the two). */
    int rig_per_fragment;
    float sss_width;       /* kernel width scale; 0: 1 (physical mm) */
    int sss_taps;          /* samples of each 1-D SSS pass, odd, 3..33; 0: 17 */
    float exposure;        /* linear multiplier before tone mapping; 0: 1 */
    /* Face tracking (face_arkit_*): NULL, or FACE_ARKIT_NCURVES curves in
     * Live Link Face order. They set the blend shapes (instead of the
     * emotion table) and headYaw/Pitch/Roll turn the head about the neck. */
    const float *arkit_curves;
    /* The head's own rotation about the neck, radians (yaw about +Y, pitch
     * about +X, roll about +Z), each within ±pi; arkit_curves, when given,
     * sets them from headYaw/headPitch/headRoll. */
    float head_yaw, head_pitch, head_roll;
    /* Picture (issue 12): anti-aliasing, tone map, colour chart, albedo view. */
    int msaa;              /* samples per pixel, 1, 2 or 4; 0: 4 */
    int tonemap;           /* RND_TONEMAP_*; 0: Khronos PBR Neutral */
    int chart;             /* draw a 24-patch ColorChecker beside the heads */
    int show_albedo;       /* 1: write the albedo alone (no light, no tone map); 2: the specular occlusion */
    int hide_parts;        /* draw the skin without the eyes and mouth that are loaded */
} rnd_view;
typedef enum rnd_tonemap { RND_TONEMAP_NEUTRAL = 0, RND_TONEMAP_FILMIC = 1 } rnd_tonemap;
/* The chart's 24 patches in display sRGB, row by row from "dark skin" to
 * "black" (X-Rite's published values for the ColorChecker Classic). */
extern const uint8_t rnd_chart_srgb[24][3];
/* Pixel centre of chart patch k (0..23) in a frame of nheads heads drawn
 * with view->chart set. Returns 0 or RIG_EINVAL / RIG_ERANGE. */
int rnd_view_chart_patch(const rnd_view *view, int nheads, int k, float *px, float *py);

typedef struct rnd_renderer rnd_renderer;

/* Counters, for tests and metrics. gl_draws counts every draw call and
 * transform-feedback pass; it stays 0 as long as no frame is rendered. */
typedef struct rnd_stats {
    uint64_t frames_rendered;  /* frames that ran the GL pipeline */
    uint64_t frames_reused;    /* served from the frame cache, no GL */
    uint64_t gl_draws;
    uint64_t blend_passes;     /* transform-feedback blend passes */
    uint64_t sss_passes;
    uint64_t uploads;          /* subject texture uploads */
    uint64_t readbacks;
    int gl_initialized;        /* the EGL context exists */
} rnd_stats;

/* Does no EGL work unless opt->eager (see Laziness). opt may be NULL. */
int rnd_renderer_create(const rnd_options *opt, rnd_renderer **out, char *err, size_t errlen);
/* Frees GL objects, the context and the display. Accepts NULL. Must run on
 * the owning thread when the context exists. */
void rnd_renderer_destroy(rnd_renderer *r);
/* Creates the context now if it does not exist yet (what the first render
 * does). Useful to log the platform early or to fail fast. */
int rnd_renderer_init_gl(rnd_renderer *r, char *err, size_t errlen);
/* "device", "surfaceless" or "default", and GL_RENDERER / GL_VERSION;
 * empty strings before the context exists. */
const char *rnd_renderer_platform(const rnd_renderer *r);
const char *rnd_renderer_gl_renderer(const rnd_renderer *r);
const char *rnd_renderer_gl_version(const rnd_renderer *r);
void rnd_renderer_stats(const rnd_renderer *r, rnd_stats *out);
/* Drops the GPU copy of a subject and every cached frame of it. Call before
 * freeing (or changing) a subject that was rendered, on the owning thread
 * (from another thread only the cached frames are dropped). */
void rnd_renderer_forget_subject(rnd_renderer *r, const rig_subject *s);

/* Renders one frame: view->heads copies of the subject in state st (st may
 * be NULL: neutral). rgb_out receives width*height*3 bytes of display sRGB,
 * row 0 at the top. Blocks until the pixels are back. */
int rnd_render(rnd_renderer *r, const rig_subject *s, const rig_state *st,
               const rnd_view *view, uint8_t *rgb_out, char *err, size_t errlen);
/* The same with one state per head (nheads = states given; view->heads is
 * ignored), e.g. the paper's figure 1 from face_figure1_states. */
int rnd_render_heads(rnd_renderer *r, const rig_subject *s, const rig_state *const *states,
                     int nheads, const rnd_view *view, uint8_t *rgb_out, char *err,
                     size_t errlen);

/* Asynchronous readback through a ring of pixel-buffer objects: start
 * issues the GL work and the readback into a PBO and returns a ticket
 * (> 0) at once; finish waits for that frame's fence (usually already
 * signalled when one frame is kept in flight) and copies its pixels.
 * Every ticket must be finished (rgb_out may be NULL to discard); at most
 * RND_MAX_INFLIGHT tickets are open at once. A frame-cache hit still gets
 * a ticket and costs no GL. */
int rnd_render_start(rnd_renderer *r, const rig_subject *s, const rig_state *const *states,
                     int nheads, const rnd_view *view, char *err, size_t errlen);
int rnd_render_finish(rnd_renderer *r, int ticket, uint8_t *rgb_out, char *err, size_t errlen);

/* UV-space mode: the subject's maps evaluated by the GPU shader at the
 * subject's own W×H, one fragment per map texel, read back as floats, for
 * comparing with rig_eval pixel for pixel. */
typedef enum rnd_uv_content {
    RND_UV_HEMOGLOBIN = 1, /* out: W*H floats, MODEL.md section 3 */
    RND_UV_ALBEDO = 2      /* out: W*H*3 linear RGB from the skin LUT */
} rnd_uv_content;
int rnd_render_uv(rnd_renderer *r, const rig_subject *s, const rig_state *st,
                  rnd_uv_content content, float *out, char *err, size_t errlen);

/* The render targets of the last face frame (rnd_render*), read back as
 * width*height*4 floats, row 0 at the top: for tests of "SSS changes the
 * diffuse only". RGB of diffuse is the irradiance after SSS (before it when
 * the view had no_sss), alpha the view depth in metres (0: background). */
typedef enum rnd_target {
    RND_TARGET_DIFFUSE = 1,
    RND_TARGET_ALBEDO = 2,
    RND_TARGET_SPECULAR = 3
} rnd_target;
int rnd_read_target(rnd_renderer *r, rnd_target which, float *out, char *err, size_t errlen);

/* The blended vertex positions of head `head` in the last face frame, both
 * primitives in order (prim 0 then prim 1), 3 floats each: for comparing
 * the GPU blend with face_mesh_blend_cpu. *nverts receives the count; pos
 * may be NULL to ask for it. */
int rnd_read_positions(rnd_renderer *r, int head, float *pos, int *nverts, char *err, size_t errlen);

/* The camera of a view: projects a point of head `head` (mesh coordinates,
 * metres) to pixel coordinates (x right, y down, row 0 at the top) for a
 * frame of nheads heads. Returns 0, or RIG_ERANGE behind the camera. */
int rnd_view_project(const rnd_view *view, int nheads, int head, const float p[3], float *px,
                     float *py);
/* The background's display sRGB colour (what pixels without skin hold). */
void rnd_background_srgb(uint8_t rgb[3]);

/* What the web viewer needs to draw the same face as this renderer,
 * made on the CPU (no GL; the mesh is loaded on first use): the vertex
 * attributes, indices, welded adjacency and blend-shape deltas exactly as
 * they go to the GPU here (deltas sparse: per shape delta_start[s] ..
 * delta_start[s+1] into delta_vertex / delta_xyz), and in json the
 * constants the frame sets as uniforms (lights, materials, eyes, SSS
 * kernel), the shape names, the expression table and the ARKit curve map
 * (docs/WEB.md, "Assets"). rnd_mesh_export_free frees it. */
enum { RND_EXPORT_F32 = 0, RND_EXPORT_U32 = 1, RND_EXPORT_I32 = 2 };
typedef struct rnd_mesh_export {
    char *json;
    int narrays;
    struct {
        char name[32];
        int type; /* RND_EXPORT_* (4 bytes each) */
        void *data;
        size_t count;
    } array[8];
} rnd_mesh_export;
int rnd_renderer_export_mesh(rnd_renderer *r, rnd_mesh_export *out, char *err, size_t errlen);
void rnd_mesh_export_free(rnd_mesh_export *e);

/* The renderer's GLSL sources (the .glsl files of render/shaders/), embedded at build
 * time. They carry no #version line: each host puts its own prelude
 * first (docs/RENDER.md, "Shader sources"): the EGL renderer GLSL 3.30
 * core, the web viewer GLSL ES 3.00, both defining BUF_F, BUF_I and
 * BUF_FETCH for the per-vertex buffers (buffer textures here, 2-D
 * textures in WebGL2) and RIG_MODE / PACKED where the file uses them.
 * blushd serves the same bytes to the web viewer. */
typedef struct rnd_shader_file {
    const char *name; /* "face.frag.glsl" */
    const char *src;  /* NUL-terminated, printable ASCII */
    size_t len;       /* strlen(src) */
} rnd_shader_file;
extern const rnd_shader_file rnd_shader_files[];
extern const int rnd_shader_nfiles;
/* The file of that name, or NULL. */
const rnd_shader_file *rnd_shader_find(const char *name);

/* ---- renderer: end ---- */

#ifdef __cplusplus
}
#endif

#endif
