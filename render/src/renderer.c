/* The renderer's lifetime: creation, the GL context and programs on first
 * use, destruction, and what it reports. The other rooms of render/src:
 *
 *   camera.c       the view's defaults and checks, camera and projection,
 *                  the chart's geometry
 *   mesh_gpu.c     the mesh on the GPU (face_draw_mesh_build prepares it),
 *                  the blend and normal passes
 *   subject_gpu.c  the albedo table, each subject's maps, the basis sum
 *   targets.c      render targets and the multisampled G buffer
 *   frame.c        the frame pipeline (docs/RENDER.md "Frame pipeline")
 *   readback.c     PBO readback, the frame cache, the public render calls
 *   uv_mode.c      the UV-space mode
 *   export.c       the mesh and constants for the web viewer
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "rnd_internal.h"

/* ------------------------------------------------------------------ */
/* Small utilities                                                     */

void rnd__log(rnd_renderer *r, const char *fmt, ...)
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

int rnd__check_thread(rnd_renderer *r, char *err, size_t errlen)
{
    if (r->gl_ready && !pthread_equal(r->owner, pthread_self()))
        return rnd__err(err, errlen, RIG_EINVAL,
                        "renderer: called from a thread that does not own its GL context");
    return 0;
}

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

void rnd_renderer_destroy(rnd_renderer *r)
{
    if (!r) return;
    if (r->gl_ready && pthread_equal(r->owner, pthread_self())) {
        for (int i = 0; i < RND_MAX_INFLIGHT; i++) {
            if (r->ring[i].fence) glDeleteSync(r->ring[i].fence);
            if (r->ring[i].pbo) glDeleteBuffers(1, &r->ring[i].pbo);
        }
        for (int i = 0; i < MAX_SUBJECTS; i++)
            if (r->subjects[i].s) rnd__subject_release(&r->subjects[i]);
        for (int i = 0; i < RND_MAX_HEADS; i++) {
            head_slot *h = &r->heads[i];
            glDeleteTextures(1, &h->basis);
            glDeleteBuffers(1, &h->bsv_buf);
            glDeleteTextures(2, h->tbo);
            glDeleteTextures(1, &h->ntbo);
            glDeleteBuffers(1, &h->nbuf);
            glDeleteBuffers(2, h->buf);
        }
        rnd__delete_targets(r);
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
GLuint rnd__face_program(rnd_renderer *r, int rig_mode, int packed, char *err, size_t errlen)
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
    if (r->gl_ready) return rnd__check_thread(r, err, errlen);
    int rc = rnd__egl_open(&r->egl, r->opt.platform, r->opt.device_index, err, errlen);
    if (rc < 0) return rc;
    r->owner = pthread_self();
    r->gl_ready = 1;
    rnd__log(r, "EGL platform %s, GL_RENDERER %s, GL_VERSION %s", r->egl.platform, r->egl.gl_renderer,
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
    if (!rnd__face_program(r, 1, 0, err, errlen)) return RIG_EINTERNAL;
    /* Without GL_ARB_shading_language_packing (core in 4.2) the three
     * RGBA16F targets are used: not an error. */
    char perr[512];
    r->p_chart_packed = face_variant("chart (packed)", "chart.vert.glsl", 0, 1, perr, sizeof perr);
    GLuint fp = r->p_chart_packed ? rnd__face_program(r, 1, 1, perr, sizeof perr) : 0;
    r->p_resolve_packed =
        fp ? rnd__program_files("resolve (packed)", "quad.vert.glsl", "resolve_packed.frag.glsl",
                                "#extension GL_ARB_shading_language_packing : require\n", NULL, NULL, 0, perr,
                                sizeof perr) : 0;
    if (!r->p_resolve_packed) {
        rnd__log(r, "packed G buffer unavailable (%s); three multisampled targets", perr);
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
    rnd__build_kernel(r, SSS_SAMPLES);
    return rnd__gl_check("init", err, errlen);
}

int rnd__ensure_gl(rnd_renderer *r, char *err, size_t errlen)
{
    if (!r->gl_ready) return rnd_renderer_init_gl(r, err, errlen);
    return rnd__check_thread(r, err, errlen);
}
