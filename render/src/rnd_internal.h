/* Internal to render/: the renderer object and what its files share:
 * EGL and GL helpers, the camera, and each room's entry points. */
#ifndef BLUSH_RND_INTERNAL_H
#define BLUSH_RND_INTERNAL_H

#define GL_GLEXT_PROTOTYPES 1
#include <EGL/egl.h>
#include <EGL/eglext.h>
#include <GL/glcorearb.h>
#include <pthread.h>
#include <stdint.h>

#include "rnd.h"

/* Formats err like snprintf and returns code (err may be NULL). */
int rnd__err(char *err, size_t errlen, int code, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));

/* ---- EGL (egl.c) ---- */
typedef struct rnd__egl {
    EGLDisplay dpy;
    EGLContext ctx;
    char platform[96];
    char gl_renderer[256];
    char gl_version[128];
    int gl_major, gl_minor;
} rnd__egl;

/* Chooses the display (device platform with a hardware device, then Mesa
 * surfaceless, then default; or what `platform` forces), creates a core
 * context (4.5, 4.3, then 3.3) and makes it current on the calling thread
 * with no surface. */
int rnd__egl_open(rnd__egl *e, rnd_platform platform, int device_index, char *err, size_t errlen);
void rnd__egl_close(rnd__egl *e);
/* True when the space-separated list holds exactly this token. */
int rnd__has_token(const char *list, const char *token);

/* ---- GL helpers (gl_util.c) ---- */
GLuint rnd__program(const char *name, const char *vs, const char *fs, const char *const *tf_varyings,
                    int ntf, char *err, size_t errlen);
/* A colour texture of internal format fmt (no mipmaps, clamp, filter). */
GLuint rnd__texture(GLenum ifmt, int w, int h, GLenum filter);
/* A framebuffer with n colour attachments and optional depth texture;
 * returns 0 (and fills err) when incomplete. */
GLuint rnd__fbo(const GLuint *colors, int n, GLuint depth, char *err, size_t errlen);
/* Drains glGetError; returns RIG_EINTERNAL with the first error named. */
int rnd__gl_check(const char *where, char *err, size_t errlen);
/* Binds tex (of target) to texture unit `unit` and the sampler uniform
 * `name` of the program in use to that unit. */
void rnd__bind_tex(GLuint prog, const char *name, int unit, GLenum target, GLuint tex);

/* ---- shaders (shaders.c) ---- */
/* A shader file (render/shaders/) after this host's prelude: #version 330
 * core, then extension (an #extension line or NULL), the BUF_* macros,
 * defines (#define lines or NULL) and #line 1. Malloc'd; NULL with err
 * filled when the file is unknown or memory runs out. */
char *rnd__shader_source(const char *file, const char *extension, const char *defines, char *err, size_t errlen);
/* rnd__program of two shader files (fs_file NULL: vertex only, for
 * transform feedback), both with the same prelude. */
GLuint rnd__program_files(const char *name, const char *vs_file, const char *fs_file, const char *extension,
                          const char *defines, const char *const *tf_varyings, int ntf, char *err, size_t errlen);

/* ---- the renderer object (shared by every file of render/src) ---- */
/* Subjects whose maps the GPU keeps (the least recently used goes). */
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

/* ---- renderer.c: lifetime, programs ---- */
void rnd__log(rnd_renderer *r, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
/* RIG_EINVAL when called off the thread that owns the GL context. */
int rnd__check_thread(rnd_renderer *r, char *err, size_t errlen);
/* The context made on first use, else rnd__check_thread. */
int rnd__ensure_gl(rnd_renderer *r, char *err, size_t errlen);
/* The face program for a rig mode (0 none, 1 per vertex, 2 per fragment)
 * and G buffer (packed 0/1), linked on first use; 0 with err filled. */
GLuint rnd__face_program(rnd_renderer *r, int rig_mode, int packed, char *err, size_t errlen);

/* ---- camera.c: the view, camera and projection, the chart's geometry ---- */
typedef struct rnd__camera {
    float view[16], proj[16];  /* column-major */
    float focal_px;            /* vertical focal length in pixels */
    /* One slot per head, plus one for the colour chart (after the heads). */
    float head_offset[RND_MAX_HEADS + 1][3];
    float head_yaw[RND_MAX_HEADS + 1]; /* radians: each head turned to face the camera */
    int slots;
    int width, height;
    float head_pose[16];           /* tracked head rotation about the neck (arkit.c), column-major */
} rnd__camera;
/* The head's bounding box centre (the look-at point), half height and
 * width, and the spacing of heads in a row, in metres. */
extern const float rnd__head_centre[3];
extern const float rnd__head_half_h, rnd__head_half_w, rnd__head_spacing;
/* Display sRGB of the background. */
extern const uint8_t rnd__background[3];
/* in (NULL: defaults) with every zero replaced by its default and the
 * curves' head angles taken in; rnd__view_check reports what is out of range. */
void rnd__view_defaults(const rnd_view *in, rnd_view *v);
int rnd__view_check(const rnd_view *v, char *err, size_t errlen);
void rnd__camera_make(const rnd_view *v, int nheads, rnd__camera *c);
/* o = a·b, column-major 4x4 (o may alias a or b). */
void rnd__mat_mul(const float *a, const float *b, float *o);
/* The model-view matrix of head slot `head` (nheads: the chart's slot). */
void rnd__model_view(const rnd__camera *c, int head, float *mv);
/* The chart card in its slot's frame: the backing, then the 24 patches,
 * two triangles (6 vertices, xyz) each. */
#define RND__CHART_VERTICES (25 * 6)
void rnd__chart_card(float q[RND__CHART_VERTICES * 3]);
/* The pixels the heads can cover (x0, y0, x1, y1 in window coordinates,
 * y up), for scissoring the passes after the G pass. */
void rnd__heads_rect(const rnd_renderer *r, const rnd__camera *cam, const frame_key *k, int rect[4]);

/* ---- mesh_gpu.c: the mesh on the GPU, the blend and normal passes ---- */
/* The face mesh, its expressions' shapes checked, and the parts. */
int rnd__ensure_mesh_cpu(rnd_renderer *r, char *err, size_t errlen);
/* face_draw_mesh_build of the renderer's mesh and parts; also records the
 * counts, skin UVs, box and eye uniforms the renderer keeps. */
int rnd__mesh_arrays(rnd_renderer *r, face_draw_mesh *out, char *err, size_t errlen);
int rnd__ensure_mesh_gpu(rnd_renderer *r, char *err, size_t errlen);
/* Head hi's shapes blended (transform feedback); returns the buffer
 * texture holding the positions (the base when no shape is active). */
GLuint rnd__blend_head(rnd_renderer *r, int hi, const float *w);
/* Normals of head hi's positions; returns their buffer texture. */
GLuint rnd__head_normals(rnd_renderer *r, int hi, GLuint pos);

/* ---- subject_gpu.c: the albedo table, subjects' maps, the basis sum ---- */
int rnd__ensure_lut(rnd_renderer *r, char *err, size_t errlen);
int rnd__ensure_subject(rnd_renderer *r, const rig_subject *s, gpu_subject **out, char *err, size_t errlen);
void rnd__subject_release(gpu_subject *g);
/* Σ wΔb, Σ wΔs of the state into head slot h, uploaded as a texture
 * and/or per vertex as asked. */
int rnd__upload_basis(rnd_renderer *r, head_slot *h, const rig_subject *s, const rig_resolved *rs, int want_texture,
                      int want_vertices, char *err, size_t errlen);

/* ---- targets.c: render targets and MSAA ---- */
int rnd__ensure_targets(rnd_renderer *r, int w, int h, int samples, char *err, size_t errlen);
void rnd__delete_targets(rnd_renderer *r);

/* ---- frame.c: the frame pipeline ---- */
/* The Neutral curve's black offset: 0, see composite.frag.glsl. */
#define NEUTRAL_F90 0.0f
/* The lights in view space, scaled so that a surface facing the camera
 * receives an irradiance of 1: directions, colours, sky and ground. */
void rnd__lights(float ld[3][3], float lc[3][3], float sky[3], float ground[3]);
/* The parts' base colours by vertex code (u_mat). */
void rnd__part_colours(float mat[FACE_DRAW_CODES][3]);
/* The SSS kernel of `taps` samples into r->kernel. */
void rnd__build_kernel(rnd_renderer *r, int taps);
/* What a frame depends on (the view defaulted and checked, states
 * resolved, shape weights); zeroed first, so it compares with memcmp. */
int rnd__make_key(rnd_renderer *r, const rig_subject *s, const rig_state *const *states, int nheads,
                  const rnd_view *view, frame_key *k, char *err, size_t errlen);
int rnd__draw_frame(rnd_renderer *r, const rig_subject *s, gpu_subject *gs, const frame_key *k, char *err,
                    size_t errlen);

/* ---- readback.c: PBO readback and the frame cache ---- */
/* Drops the cached frames and basis sums of subject s. */
void rnd__forget_frames_of(rnd_renderer *r, const rig_subject *s);

#endif
