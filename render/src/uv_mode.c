/* The UV-space mode: the GPU's hemoglobin map or albedo at the subject's
 * size, in bands, for comparing with `blush eval` texel for texel. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "rnd_internal.h"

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
    int rc = rnd__ensure_gl(r, err, errlen);
    if (rc < 0) return rc;
    if (content == RND_UV_ALBEDO && (rc = rnd__ensure_lut(r, err, errlen)) < 0) return rc;
    gpu_subject *gs = NULL;
    rc = rnd__ensure_subject(r, s, &gs, err, errlen);
    if (rc < 0) return rc;
    rc = rnd__upload_basis(r, &r->heads[0], s, &rs, 1, 0, err, errlen);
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
    rnd__bind_tex(p, "u_hn", 0, GL_TEXTURE_2D, gs->hn);
    rnd__bind_tex(p, "u_h0", 1, GL_TEXTURE_2D, gs->h0);
    rnd__bind_tex(p, "u_cm", 2, GL_TEXTURE_2D, gs->cm ? gs->cm : r->zero_tex);
    rnd__bind_tex(p, "u_basis", 3, GL_TEXTURE_2D, r->heads[0].basis);
    rnd__bind_tex(p, "u_lut", 4, GL_TEXTURE_2D, content == RND_UV_ALBEDO ? r->lut : r->zero_tex);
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

