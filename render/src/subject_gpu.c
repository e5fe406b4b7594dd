/* What the GPU holds of the appearance: the skin albedo table, each
 * subject's maps (least recently used of MAX_SUBJECTS goes), and the
 * state's basis sum per head, on the CPU then uploaded as a texture or per
 * vertex. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "rnd_internal.h"

int rnd__ensure_lut(rnd_renderer *r, char *err, size_t errlen)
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

void rnd__subject_release(gpu_subject *g)
{
    GLuint t[4] = { g->hn, g->h0, g->cm, g->hnh0 };
    glDeleteTextures(4, t);
    memset(g, 0, sizeof *g);
}

void rnd_renderer_forget_subject(rnd_renderer *r, const rig_subject *s)
{
    if (!r || !s) return;
    rnd__forget_frames_of(r, s);
    if (!r->gl_ready || !pthread_equal(r->owner, pthread_self())) return;
    for (int i = 0; i < MAX_SUBJECTS; i++)
        if (r->subjects[i].s == s) rnd__subject_release(&r->subjects[i]);
}

static GLuint upload_map(const float *data, int w, int h)
{
    GLuint t = rnd__texture(GL_R32F, w, h, GL_LINEAR);
    glTexSubImage2D(GL_TEXTURE_2D, 0, 0, 0, w, h, GL_RED, GL_FLOAT, data);
    return t;
}

int rnd__ensure_subject(rnd_renderer *r, const rig_subject *s, gpu_subject **out, char *err, size_t errlen)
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
        if (g->s == s) rnd__subject_release(g); /* changed under the same pointer */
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
        rnd__forget_frames_of(r, g->s);
        rnd__subject_release(g);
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
        rnd__subject_release(g);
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
int rnd__upload_basis(rnd_renderer *r, head_slot *h, const rig_subject *s, const rig_resolved *rs, int want_texture,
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
