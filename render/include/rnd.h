/* rnd.h — the Blush renderer (headless EGL/GL) and the face mesh it draws.
 *
 * Overview
 *   The face mesh (data/face/ict_face.gltf, the ICT Face Model Light skin
 *   with 55 expression blend shapes) is loaded into plain arrays by
 *   rnd_mesh_load; the renderer uploads them and blends on the GPU, while
 *   rnd_mesh_blend_cpu is the CPU reference its tests compare against.
 *   rnd_mesh_rasterize_uv maps every texel of a primitive's UV tile back to
 *   the 3-D surface, which lets offline tools lay out maps on the real face.
 *
 * Threads
 *   A loaded rnd_mesh is immutable: any number of threads may read, blend
 *   (into their own buffers) and rasterise from it at once.
 */
#ifndef BLUSH_RND_H
#define BLUSH_RND_H

#include <stddef.h>
#include <stdint.h>

#include "rig.h"

#ifdef __cplusplus
extern "C" {
#endif

/* ---- mesh: begin ---- */
/* The face mesh: two primitives, each with its own [0,1]² UV tile
 * (glTF convention: (0,0) is the top-left texel, row 0 of a map), and 55
 * blend shapes stored as sparse position deltas. Units are metres, +Y up,
 * +Z forward (where the face looks), +X the subject's left.
 *
 *   char err[512];
 *   rnd_mesh *m = NULL;
 *   if (rnd_mesh_load(rnd_mesh_default_path(), &m, err, sizeof err) < 0) die(err);
 *   int jaw = rnd_mesh_find_shape(m, "jawOpen");
 *   ...
 *   rnd_mesh_free(m);
 */

/* Primitive indices. */
enum { RND_MESH_FACE = 0, RND_MESH_HEAD_NECK = 1, RND_MESH_PRIMS = 2 };

/* Limits the loader enforces before allocating anything from the file:
 * the ICT skin has 9547 + 2110 vertices and 55 shapes; these leave room for
 * a denser remesh while refusing absurd counts from a corrupt file. */
#define RND_MESH_MAX_VERTICES (1u << 20)
#define RND_MESH_MAX_TRIANGLES (1u << 21)
#define RND_MESH_MAX_SHAPES 256
#define RND_MESH_NAME_MAX 64
/* Multi-PIE 68-point landmarks, ICT order. */
#define RND_MESH_LANDMARKS 68
/* ARKit's 52 names map to at most two ICT shapes each here; 4 leaves slack. */
#define RND_MESH_ARKIT_MAX 64
#define RND_MESH_ARKIT_SHAPES_MAX 4

/* One blend shape on one primitive: only the vertices that move. */
typedef struct rnd_mesh_sparse {
    uint32_t count;  /* vertices that move */
    uint32_t *index; /* count, strictly increasing vertex indices */
    float *delta;    /* count*3, metres, added to the base position */
    float max_abs;   /* largest |delta| (Euclidean) over the vertices */
} rnd_mesh_sparse;

typedef struct rnd_mesh_prim {
    char region[RND_MESH_NAME_MAX]; /* "face" or "head_neck" */
    uint32_t nverts, ntris;
    float *positions;    /* nverts*3, the neutral (base) pose */
    float *normals;      /* nverts*3, unit, from the file */
    float *uvs;          /* nverts*2, glTF convention (v down) */
    uint32_t *indices;   /* ntris*3, CCW front-facing */
    uint32_t *ict_vertex; /* nverts: the ICT vertex each vertex came from; UV
                             seam duplicates share one, so it welds seams and
                             the face/head_neck boundary */
    rnd_mesh_sparse *shapes; /* nshapes, same order as rnd_mesh.shape_names */
} rnd_mesh_prim;

typedef struct rnd_mesh_arkit {
    char name[RND_MESH_NAME_MAX]; /* e.g. "browInnerUp" */
    int nshapes;                  /* 0 for tongueOut: there is no tongue */
    int shape[RND_MESH_ARKIT_SHAPES_MAX];
} rnd_mesh_arkit;

typedef struct rnd_mesh {
    rnd_mesh_prim prim[RND_MESH_PRIMS];
    int nshapes;
    char (*shape_names)[RND_MESH_NAME_MAX]; /* nshapes */
    uint32_t nict;                          /* 1 + largest ICT vertex index */
    /* ICT Multi-PIE 68 landmarks: vertex indices into the face primitive. */
    int nlandmarks;
    uint32_t landmarks[RND_MESH_LANDMARKS];
    /* ICT's "narrow face area": face-primitive vertices [first, last]. */
    uint32_t narrow_face_first, narrow_face_last;
    int narkit;
    rnd_mesh_arkit arkit[RND_MESH_ARKIT_MAX];
    float bbox_min[3], bbox_max[3]; /* of the base pose, both primitives */
} rnd_mesh;

/* Loads and validates the glTF (and its .bin buffers next to it): counts,
 * index ranges, finite values, names, landmarks. Returns 0 or a negative
 * RIG_E* code with a message naming the file and field in err. *out is
 * NULL on failure. */
int rnd_mesh_load(const char *gltf_path, rnd_mesh **out, char *err, size_t errlen);
void rnd_mesh_free(rnd_mesh *m);
/* Index of a shape by exact name, or RIG_ENOTFOUND. */
int rnd_mesh_find_shape(const rnd_mesh *m, const char *name);
/* <rig_data_dir()>/face/ict_face.gltf: $BLUSH_DATA_DIR, an installed
 * tree's share/blush, or the source tree. The string is valid until the next call from
 * the same thread. */
const char *rnd_mesh_default_path(void);

/* CPU reference of the blend: P = P_base + Σ_t w_t D_t over the shapes with
 * w_t != 0 (weights has nshapes entries, any finite value), then
 * area-weighted vertex normals recomputed on the surface welded by
 * ict_vertex across seams and primitives. pos[p] and nrm[p] hold
 * prim[p].nverts*3 floats each; nrm may be NULL (or nrm[p] NULL) to skip
 * normals. With every weight 0 the positions equal the base bit for bit. */
int rnd_mesh_blend_cpu(const rnd_mesh *m, const float *weights, int nweights,
                       float *const pos[RND_MESH_PRIMS], float *const nrm[RND_MESH_PRIMS],
                       char *err, size_t errlen);

/* Rasterises primitive `prim` into its UV tile at W×H: for every texel
 * whose centre ((x+0.5)/W, (y+0.5)/H) lies in a triangle, the base-pose
 * position (pos3, W*H*3), unit normal (normal3, W*H*3) interpolated
 * barycentrically, and mask = 1; other texels get mask 0 and zeros. Any
 * output may be NULL. Where UV triangles overlap, the later one wins.
 * Returns the number of covered texels, or a negative RIG_E* code. */
int rnd_mesh_rasterize_uv(const rnd_mesh *m, int prim, int W, int H, float *pos3,
                          float *normal3, uint8_t *mask);
/* ---- mesh: end ---- */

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
 *      filmic tone map, sRGB.
 * The emotion states drive both the hemoglobin and the expression blend
 * shapes (rnd_expressions_*); exercise, alcohol and the global scale touch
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
    const char *mesh_path;     /* NULL: rnd_mesh_default_path(); loaded at the first face render */
    const char *expressions_path; /* NULL: the built-in table; else a JSON file (docs/RENDER.md) */
    int eager;                 /* create the EGL context in rnd_renderer_create */
    int no_frame_cache;        /* always re-render (tests, benchmarks) */
    int quiet;                 /* do not log the chosen platform / GL_RENDERER */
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
    float sss_width;       /* kernel width scale; 0: 1 (physical mm) */
    int sss_taps;          /* samples of each 1-D SSS pass, odd, 3..33; 0: 17 */
    float exposure;        /* linear multiplier before tone mapping; 0: 1 */
    /* Face tracking (rnd_arkit_*): NULL, or RND_ARKIT_NCURVES curves in
     * Live Link Face order. They set the blend shapes (instead of the
     * emotion table) and headYaw/Pitch/Roll turn the head about the neck. */
    const float *arkit_curves;
    /* The head's own rotation about the neck, radians (yaw about +Y, pitch
     * about +X, roll about +Z), each within ±pi; arkit_curves, when given,
     * sets them from headYaw/headPitch/headRoll. */
    float head_yaw, head_pitch, head_roll;
} rnd_view;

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
 * ignored), e.g. the paper's figure 1 from rnd_figure1_states. */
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
 * the GPU blend with rnd_mesh_blend_cpu. *nverts receives the count; pos
 * may be NULL to ask for it. */
int rnd_read_positions(rnd_renderer *r, int head, float *pos, int *nverts, char *err, size_t errlen);

/* The camera of a view: projects a point of head `head` (mesh coordinates,
 * metres) to pixel coordinates (x right, y down, row 0 at the top) for a
 * frame of nheads heads. Returns 0, or RIG_ERANGE behind the camera. */
int rnd_view_project(const rnd_view *view, int nheads, int head, const float p[3], float *px,
                     float *py);
/* The background's display sRGB colour (what pixels without skin hold). */
void rnd_background_srgb(uint8_t rgb[3]);

/* ---- expressions: emotion states → blend-shape weights ---- */
/* Geometry and appearance on one rig (paper section 5): each emotion state
 * name maps to blend-shape weights, summed over the state's (normalised)
 * weights and clamped to [0, 1]. The built-in table starts from the FACS
 * recipes of assets/face/LAYOUT.md and is listed in docs/RENDER.md; a JSON
 * file of the same shape replaces it (rnd_options.expressions_path):
 *   { "anger": { "browDown_L": 0.9, ... }, "exercise": {}, ... }
 * States with no entry (exercise, alcohol, any other name) change no shape. */
#define RND_EXPR_MAX_STATES 32
#define RND_EXPR_MAX_TERMS 24
typedef struct rnd_expr_term {
    char shape[RND_MESH_NAME_MAX];
    float weight;
} rnd_expr_term;
typedef struct rnd_expr_state {
    char name[RIG_NAME_MAX];
    int nterms;
    rnd_expr_term term[RND_EXPR_MAX_TERMS];
} rnd_expr_state;
typedef struct rnd_expressions {
    int nstates;
    rnd_expr_state state[RND_EXPR_MAX_STATES];
} rnd_expressions;

/* The built-in table (static, immutable). */
const rnd_expressions *rnd_expressions_default(void);
/* Loads a JSON table; errors name the file, state and shape. */
int rnd_expressions_load(const char *path, rnd_expressions *out, char *err, size_t errlen);
/* Blend-shape weights (nweights = mesh->nshapes) for a state: each state
 * weight is divided by Σ w when Σ w > 1 (as MODEL.md section 3 does for
 * hemoglobin), then Σ w_e · table[e][shape], clamped to [0, 1]. A shape the
 * mesh lacks is an error naming it. Returns the number of non-zero weights. */
int rnd_expressions_weights(const rnd_expressions *ex, const rnd_mesh *m, const rig_state *st,
                            float *weights, int nweights, char *err, size_t errlen);

/* The five heads of the paper's figure 1, left to right: a sad smile
 * (sadness 0.5 + happiness 0.5), anger (global scale 1.27), neutral, fear
 * (global scale 0.81), disgust. Names the subject lacks are left out of
 * the hemoglobin state (subject may be NULL to keep every name). */
void rnd_figure1_states(const rig_subject *s, rig_state out[5]);
/* ---- renderer: end ---- */

/* ---- arkit: face-tracking curves → geometry (arkit.c) ---- */
/* The 61 curves of Live Link Face in its packet order: 0-51 ARKit
 * coefficients in [0, 1], 52-60 head and eye rotations in radians
 * (data/livelink README; the wire codec's wire_curve_names is the same
 * list). Curves take precedence over the emotion table for the geometry:
 * with curves, the expression blend shapes come from them alone. */
#define RND_ARKIT_NCURVES 61
#define RND_ARKIT_SHAPE_CURVES 52
extern const char *const rnd_arkit_curve_names[RND_ARKIT_NCURVES];
/* Index by exact name, or RIG_ENOTFOUND. */
int rnd_arkit_index(const char *name);
/* Blend-shape weights (nweights >= mesh->nshapes) from curves[0..51]
 * through the mesh's arkit52 map. Returns the number of non-zero weights,
 * or RIG_ERANGE naming a curve outside [0, 1]. */
int rnd_arkit_shape_weights(const rnd_mesh *m, const float *curves, float *weights, int nweights,
                            char *err, size_t errlen);
/* Head yaw, pitch, roll (radians) from curves[52..54]; RIG_ERANGE past ±pi. */
int rnd_arkit_head(const float *curves, float ypr[3], char *err, size_t errlen);
/* A Live Link Face take (the app's CSV: Timecode,BlendShapeCount,<names>,
 * names capitalised, SMPTE timecode HH:MM:SS:FF[.fff] at `fps`): n frames
 * of RND_ARKIT_NCURVES curves (missing columns 0) and their times in
 * seconds. Returns n or a negative RIG_E* code naming file, line, column. */
typedef struct rnd_arkit_take {
    int n;
    float (*curves)[RND_ARKIT_NCURVES];
    double *t;
} rnd_arkit_take;
int rnd_arkit_take_load(const char *path, double fps, rnd_arkit_take *out, char *err, size_t errlen);
void rnd_arkit_take_free(rnd_arkit_take *t);

#ifdef __cplusplus
}
#endif

#endif
