/* The mesh on the GPU: the face and its parts loaded and checked against
 * the expression table, the arrays face_draw_mesh_build prepares uploaded
 * as vertex, index and buffer textures, and the two transform-feedback
 * passes each head runs per frame: the blend of its active shapes
 * (blend.vert.glsl, RND_SHAPES_PER_PASS at a time, ping-pong) and the
 * normals of the blended positions (normals.vert.glsl). */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "rnd_internal.h"

int rnd__ensure_mesh_cpu(rnd_renderer *r, char *err, size_t errlen)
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

int rnd__mesh_arrays(rnd_renderer *r, face_draw_mesh *out, char *err, size_t errlen)
{
    memset(out, 0, sizeof *out);
    int rc = rnd__ensure_mesh_cpu(r, err, errlen);
    if (rc < 0) return rc;
    rc = face_draw_mesh_build(r->mesh, r->parts, out, err, errlen);
    if (rc < 0) return rc;
    memcpy(r->eye_c, out->eye_c, sizeof r->eye_c);
    memcpy(r->eye_g, out->eye_g, sizeof r->eye_g);
    r->nverts = (int)out->nverts;
    r->nskin = out->nskin;
    free(r->skin_uv);
    r->skin_uv = malloc((size_t)r->nskin * 2 * sizeof(float));
    if (!r->skin_uv) {
        face_draw_mesh_free(out);
        return rnd__err(err, errlen, RIG_ENOMEM, "mesh upload: out of memory");
    }
    for (int i = 0; i < r->nskin; i++) {
        r->skin_uv[2 * i] = out->attr[FACE_DRAW_ATTR * (size_t)i];
        r->skin_uv[2 * i + 1] = out->attr[FACE_DRAW_ATTR * (size_t)i + 1];
    }
    r->nidx = out->nidx;
    r->nidx_skin = out->nidx_skin;
    memcpy(r->bbox_min, r->mesh->bbox_min, sizeof r->bbox_min);
    memcpy(r->bbox_max, r->mesh->bbox_max, sizeof r->bbox_max);
    return 0;
}

static GLuint buffer_texture(GLuint buf, GLenum fmt)
{
    GLuint t = 0;
    glGenTextures(1, &t);
    glBindTexture(GL_TEXTURE_BUFFER, t);
    glTexBuffer(GL_TEXTURE_BUFFER, fmt, buf);
    return t;
}

int rnd__ensure_mesh_gpu(rnd_renderer *r, char *err, size_t errlen)
{
    if (r->mesh_gpu) return 0;
    face_draw_mesh ma;
    int rc = rnd__mesh_arrays(r, &ma, err, errlen);
    if (rc < 0) return rc;
    size_t V = ma.nverts, T = ma.ntris, S = ma.nshapes, total = ma.nadj;
    const float *base = ma.base, *attr = ma.attr, *deltas = ma.deltas;
    const uint32_t *idx = ma.index;
    const int32_t *range = ma.adj_range, *tris = ma.adj_tris;
    GLint maxtb = 0;
    glGetIntegerv(GL_MAX_TEXTURE_BUFFER_SIZE, &maxtb);
    if ((double)S * (double)V > (double)maxtb) {
        rc = rnd__err(err, errlen, RIG_EUNSUPPORTED,
                      "GL: %zu shapes x %zu vertices exceed GL_MAX_TEXTURE_BUFFER_SIZE %d", S, V, (int)maxtb);
        goto done;
    }
    glGenVertexArrays(1, &r->vao_face);
    glBindVertexArray(r->vao_face);
    glGenBuffers(1, &r->vbo_attr);
    glBindBuffer(GL_ARRAY_BUFFER, r->vbo_attr);
    glBufferData(GL_ARRAY_BUFFER, (GLsizeiptr)(V * FACE_DRAW_ATTR * sizeof(float)), attr, GL_STATIC_DRAW);
    glEnableVertexAttribArray(0);
    glVertexAttribPointer(0, 2, GL_FLOAT, GL_FALSE, FACE_DRAW_ATTR * sizeof(float), (void *)0);
    glEnableVertexAttribArray(1);
    glVertexAttribPointer(1, 4, GL_FLOAT, GL_FALSE, FACE_DRAW_ATTR * sizeof(float), (void *)(2 * sizeof(float)));
    glEnableVertexAttribArray(2);
    glVertexAttribPointer(2, 2, GL_FLOAT, GL_FALSE, FACE_DRAW_ATTR * sizeof(float), (void *)(6 * sizeof(float)));
    glGenBuffers(1, &r->ebo);
    glBindBuffer(GL_ELEMENT_ARRAY_BUFFER, r->ebo);
    glBufferData(GL_ELEMENT_ARRAY_BUFFER, (GLsizeiptr)(T * 3 * sizeof(uint32_t)), idx, GL_STATIC_DRAW);
    glBindVertexArray(0);

    /* The chart card, drawn in the chart slot. */
    {
        float q[RND__CHART_VERTICES * 3];
        rnd__chart_card(q);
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
    face_draw_mesh_free(&ma);
    return rc;
}

/* Blends head h's shapes into its buffers; returns the buffer texture
 * holding the positions (the base when no shape is active). */
GLuint rnd__blend_head(rnd_renderer *r, int hi, const float *w)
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
        rnd__bind_tex(r->p_blend, "u_src", 0, GL_TEXTURE_BUFFER, src);
        rnd__bind_tex(r->p_blend, "u_deltas", 1, GL_TEXTURE_BUFFER, r->tbo_deltas);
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
GLuint rnd__head_normals(rnd_renderer *r, int hi, GLuint pos)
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
    rnd__bind_tex(r->p_normals, "u_pos", 0, GL_TEXTURE_BUFFER, pos);
    rnd__bind_tex(r->p_normals, "u_adj_range", 1, GL_TEXTURE_BUFFER, r->tbo_range);
    rnd__bind_tex(r->p_normals, "u_adj_tris", 2, GL_TEXTURE_BUFFER, r->tbo_tris);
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

