/* Internal to render/: the renderer object, EGL and GL helpers. */
#ifndef BLUSH_RND_INTERNAL_H
#define BLUSH_RND_INTERNAL_H

#define GL_GLEXT_PROTOTYPES 1
#include <EGL/egl.h>
#include <EGL/eglext.h>
#include <GL/glcorearb.h>
#include <pthread.h>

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

/* ---- camera (renderer.c) ---- */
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
void rnd__camera_make(const rnd_view *v, int nheads, rnd__camera *c);

#endif
