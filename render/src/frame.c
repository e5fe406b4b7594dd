/* The frame pipeline of MODEL.md section 6 (each step skipped when the
 * view does not need it):
 *
 *   states ──► blend (TF, per head, only if a shape is active)
 *          └─► Σ wΔb, Σ wΔs at Bw×Bh (CPU, per head, only if changed)
 *   G pass: heads ──► diffuse irradiance+depth | albedo | specular (MRT)
 *   SSS:    diffuse ─H─► tmp ─V─► diffuse'           (if view->no_sss == 0)
 *   (G pass into 4x multisampled targets, resolved per covered sample)
 *   composite: diffuse'·albedo + specular ─► tone map ─► sRGB8 ─► PBO
 * The eyes and mouth (data/face/ict_eyes_mouth.gltf) share the skin's
 * buffers and blend pass; the colour chart is drawn in the G pass too.
 * Here: the lights, the SSS kernel, the frame's key and the draw itself;
 * readback.c reads the result back. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "rnd_internal.h"

/* The SSS kernel: d'Eon et al.'s six-Gaussian fit of skin's diffusion
 * profile (variances in mm², RGB weights), sampled in 1-D at offsets
 * denser near the centre, each weight the profile integrated over the
 * sample's interval, normalised per channel (colourless). */
void rnd__build_kernel(rnd_renderer *r, int taps)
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

/* Lights in view space (they stay with the camera): a warm key from the
 * upper left, a cool fill from the right, a rim from behind and above,
 * and a sky/ground hemispherical ambient so the sides of the face are not
 * black. Scaled (rnd__lights) so a surface facing the camera receives
 * an irradiance of exactly 1: lit skin then shows its albedo. */
static const float LIGHT_DIR[3][3] = { { -0.50f, 0.50f, 0.75f }, { 0.75f, -0.05f, 0.65f }, { 0.30f, 0.55f, -0.80f } };
static const float LIGHT_COL[3][3] = { { 0.62f, 0.60f, 0.57f }, { 0.24f, 0.26f, 0.30f }, { 0.45f, 0.45f, 0.48f } };
static const float SKY[3] = { 0.44f, 0.45f, 0.48f }, GROUND[3] = { 0.27f, 0.26f, 0.25f };

void rnd__lights(float ld[3][3], float lc[3][3], float sky[3], float ground[3])
{
    float e_front = 0.5f * (SKY[1] + GROUND[1]);
    for (int i = 0; i < 3; i++) {
        float l = sqrtf(LIGHT_DIR[i][0] * LIGHT_DIR[i][0] + LIGHT_DIR[i][1] * LIGHT_DIR[i][1] +
                        LIGHT_DIR[i][2] * LIGHT_DIR[i][2]);
        for (int c = 0; c < 3; c++) ld[i][c] = LIGHT_DIR[i][c] / l;
        if (ld[i][2] > 0.0f) e_front += LIGHT_COL[i][1] * ld[i][2];
    }
    float escale = 1.0f / e_front;
    for (int i = 0; i < 3; i++)
        for (int c = 0; c < 3; c++) lc[i][c] = LIGHT_COL[i][c] * escale;
    for (int c = 0; c < 3; c++) {
        sky[c] = SKY[c] * escale;
        ground[c] = GROUND[c] * escale;
    }
}

void rnd__part_colours(float mat[FACE_DRAW_CODES][3])
{
    memset(mat, 0, FACE_DRAW_CODES * sizeof mat[0]);
    for (int c = 2; c < 10; c++) memcpy(mat[c], face_draw_materials[c].rgb, sizeof mat[c]);
}

int rnd__draw_frame(rnd_renderer *r, const rig_subject *s, gpu_subject *gs, const frame_key *k, char *err,
                      size_t errlen)
{
    const rnd_view *v = &k->view;
    int rc = rnd__ensure_targets(r, v->width, v->height, v->msaa, err, errlen);
    if (rc < 0) return rc;
    rnd__camera cam;
    rnd__camera_make(v, k->nheads, &cam);
    GLuint pos_tex[RND_MAX_HEADS], nrm_tex[RND_MAX_HEADS];
    /* Framebuffer 0 is incomplete without a surface, and a draw against it
     * fails even with rasterizer discard: bind ours before the blends. */
    glBindFramebuffer(GL_FRAMEBUFFER, r->fbo_g);
    for (int hi = 0; hi < k->nheads; hi++) {
        pos_tex[hi] = rnd__blend_head(r, hi, k->shape_w[hi]);
        nrm_tex[hi] = rnd__head_normals(r, hi, pos_tex[hi]);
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
        rc = rnd__upload_basis(r, &r->heads[hi], s, &k->rs[hi], v->rig_per_fragment, !v->rig_per_fragment, err, errlen);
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
    float ld[3][3], lc[3][3], sky[3], ground[3];
    rnd__lights(ld, lc, sky, ground);
    float up[3] = { cam.view[4], cam.view[5], cam.view[6] }; /* the head's +Y in view space */
    float mat[FACE_DRAW_CODES][3];
    rnd__part_colours(mat);
    int rig_mode = v->static_hemoglobin ? 0 : v->rig_per_fragment ? 2 : 1;
    GLuint progs[2] = { rnd__face_program(r, rig_mode, packed, err, errlen), packed ? r->p_chart_packed : r->p_chart };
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
        glUniform3fv(glGetUniformLocation(p, "u_mat"), FACE_DRAW_CODES, &mat[0][0]);
        glUniform4fv(glGetUniformLocation(p, "u_eye_c"), 2, &r->eye_c[0][0]);
        glUniform4fv(glGetUniformLocation(p, "u_eye_g"), 2, &r->eye_g[0][0]);
        glUniform3fv(glGetUniformLocation(p, "u_iris"), 1, face_draw_iris_rgb);
        glUniform3fv(glGetUniformLocation(p, "u_pupil"), 1, face_draw_pupil_rgb);
        glUniform1i(glGetUniformLocation(p, "u_spec"), !v->no_specular);
    }
    GLuint p = progs[0];
    glUseProgram(p);
    rnd__bind_tex(p, "u_hnh0", 0, GL_TEXTURE_2D, gs->hnh0);
    rnd__bind_tex(p, "u_cm", 2, GL_TEXTURE_2D, gs->cm ? gs->cm : r->zero_tex);
    rnd__bind_tex(p, "u_lut", 3, GL_TEXTURE_2D, r->lut);
    rnd__bind_tex(p, "u_rest", 8, GL_TEXTURE_BUFFER, r->tbo_base);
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
            rnd__model_view(&cam, hi, mv);
            glUniformMatrix4fv(glGetUniformLocation(p, "u_model_view"), 1, GL_FALSE, mv);
            glUniform1f(glGetUniformLocation(p, "u_g"), k->rs[hi].global_scale);
            const head_slot *h = &r->heads[basis_of[hi]];
            glUniform4f(glGetUniformLocation(p, "u_back"), gs->hn_mean, gs->cm_mean,
                        v->static_hemoglobin ? 0.0f : h->b_mean, v->static_hemoglobin ? 0.0f : gs->h0_mean * h->s_mean);
            rnd__bind_tex(p, "u_basis", 4, GL_TEXTURE_2D, rig_mode == 2 ? h->basis : r->zero_tex);
            if (rig_mode == 1) {
                glBindBuffer(GL_ARRAY_BUFFER, h->bsv_buf);
                glVertexAttribPointer(3, 4, GL_FLOAT, GL_FALSE, 4 * sizeof(float), (void *)0);
                glEnableVertexAttribArray(3);
                glBindBuffer(GL_ARRAY_BUFFER, 0);
            } else {
                glDisableVertexAttribArray(3);
            }
            rnd__bind_tex(p, "u_pos", 7, GL_TEXTURE_BUFFER, pos_tex[hi]);
            rnd__bind_tex(p, "u_nrm", 6, GL_TEXTURE_BUFFER, nrm_tex[hi]);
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
        rnd__model_view(&cam, k->nheads, mv);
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
    rnd__heads_rect(r, &cam, k, rect);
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
        glClearColor(rnd__background[0] / 255.0f, rnd__background[1] / 255.0f, rnd__background[2] / 255.0f, 1.0f);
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
            rnd__bind_tex(r->p_resolve_packed, "u_g", 0, GL_TEXTURE_2D_MULTISAMPLE, r->t_ms[0]);
            rnd__bind_tex(r->p_resolve_packed, "u_depth", 1, GL_TEXTURE_2D_MULTISAMPLE, r->t_ms_depth);
            glUniform2f(glGetUniformLocation(r->p_resolve_packed, "u_proj_z"), cam.proj[10], cam.proj[14]);
            glUniform1i(glGetUniformLocation(r->p_resolve_packed, "u_samples"), r->ms_samples);
        } else {
            glUseProgram(r->p_resolve);
            rnd__bind_tex(r->p_resolve, "u_d", 0, GL_TEXTURE_2D_MULTISAMPLE, r->t_ms[0]);
            rnd__bind_tex(r->p_resolve, "u_a", 1, GL_TEXTURE_2D_MULTISAMPLE, r->t_ms[1]);
            rnd__bind_tex(r->p_resolve, "u_s", 2, GL_TEXTURE_2D_MULTISAMPLE, r->t_ms[2]);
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
        if (r->kernel_taps != v->sss_taps) rnd__build_kernel(r, v->sss_taps);
        glUniform1i(glGetUniformLocation(r->p_sss, "u_n"), r->kernel_taps);
        glUniform4fv(glGetUniformLocation(r->p_sss, "u_kernel"), r->kernel_taps, &r->kernel[0][0]);
        glBindFramebuffer(GL_FRAMEBUFFER, r->fbo_tmp);
        rnd__bind_tex(r->p_sss, "u_src", 0, GL_TEXTURE_2D, r->t_diffuse);
        glUniform2f(glGetUniformLocation(r->p_sss, "u_dir"), 1.0f, 0.0f);
        glDrawArrays(GL_TRIANGLES, 0, 3);
        glBindFramebuffer(GL_FRAMEBUFFER, r->fbo_d2);
        rnd__bind_tex(r->p_sss, "u_src", 0, GL_TEXTURE_2D, r->t_tmp);
        glUniform2f(glGetUniformLocation(r->p_sss, "u_dir"), 0.0f, 1.0f);
        glDrawArrays(GL_TRIANGLES, 0, 3);
        r->stats.gl_draws += 2;
        r->stats.sss_passes += 2;
        diffuse = r->t_diffuse2;
    }
    /* Composite, tone map, sRGB. */
    glBindFramebuffer(GL_FRAMEBUFFER, r->fbo_final);
    glUseProgram(r->p_comp);
    rnd__bind_tex(r->p_comp, "u_diffuse", 0, GL_TEXTURE_2D, diffuse);
    rnd__bind_tex(r->p_comp, "u_albedo", 1, GL_TEXTURE_2D, r->t_albedo);
    rnd__bind_tex(r->p_comp, "u_spec", 2, GL_TEXTURE_2D, r->t_spec);
    glUniform1i(glGetUniformLocation(r->p_comp, "u_use_spec"), !v->no_specular);
    glUniform1f(glGetUniformLocation(r->p_comp, "u_exposure"), v->exposure);
    glUniform1i(glGetUniformLocation(r->p_comp, "u_tonemap"), v->tonemap);
    glUniform1i(glGetUniformLocation(r->p_comp, "u_show"), v->show_albedo);
    glUniform1f(glGetUniformLocation(r->p_comp, "u_f90"), NEUTRAL_F90);
    glUniform3f(glGetUniformLocation(r->p_comp, "u_bg"), rnd__background[0] / 255.0f, rnd__background[1] / 255.0f,
                rnd__background[2] / 255.0f);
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

int rnd__make_key(rnd_renderer *r, const rig_subject *s, const rig_state *const *states, int nheads,
                    const rnd_view *view, frame_key *k, char *err, size_t errlen)
{
    memset(k, 0, sizeof *k);
    k->s = s;
    k->neutral = s->neutral;
    k->nheads = nheads;
    rnd__view_defaults(view, &k->view);
    k->view.heads = nheads;
    int rc = rnd__view_check(&k->view, err, errlen);
    if (rc < 0) return rc;
    rc = rnd__ensure_mesh_cpu(r, err, errlen);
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

