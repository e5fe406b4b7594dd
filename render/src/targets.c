/* Render targets: the single-sampled G buffer, scattering and final
 * targets, and the multisampled G buffer (one packed RGBA32UI target where
 * the driver allows, else three RGBA16F) that the resolve pass reads. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "rnd_internal.h"

void rnd__delete_targets(rnd_renderer *r)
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

static GLuint ms_texture(GLenum ifmt, int w, int h, int samples)
{
    GLuint t = 0;
    glGenTextures(1, &t);
    glBindTexture(GL_TEXTURE_2D_MULTISAMPLE, t);
    glTexImage2DMultisample(GL_TEXTURE_2D_MULTISAMPLE, samples, ifmt, w, h, GL_TRUE);
    glBindTexture(GL_TEXTURE_2D_MULTISAMPLE, 0);
    return t;
}

int rnd__ensure_targets(rnd_renderer *r, int w, int h, int samples, char *err, size_t errlen)
{
    if (samples <= 1) samples = 0;
    if (r->fw == w && r->fh == h && r->fbo_g && r->ms_samples == samples) return 0;
    rnd__delete_targets(r);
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
            rnd__delete_targets(r);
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
        rnd__delete_targets(r);
        return RIG_EUNSUPPORTED;
    }
    r->fw = w;
    r->fh = h;
    r->ms_samples = samples;
    return rnd__gl_check("render targets", err, errlen);
}
