/* Frames in flight and their pixels: the public render calls, the ring
 * of RND_MAX_INFLIGHT pixel-pack buffers read back behind a fence, the
 * frame cache of RND_FRAME_CACHE finished frames keyed by everything a
 * frame depends on, and reading a target or the blended positions. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "rnd_internal.h"

void rnd__forget_frames_of(rnd_renderer *r, const rig_subject *s)
{
    for (int i = 0; i < RND_FRAME_CACHE; i++)
        if (r->cache[i].valid && r->cache[i].key.s == s) r->cache[i].valid = 0;
    for (int i = 0; i < RND_MAX_HEADS; i++)
        if (r->heads[i].key_s == s) r->heads[i].key_valid = 0;
}

static int find_cache(rnd_renderer *r, const frame_key *k)
{
    if (r->opt.no_frame_cache) return -1;
    for (int i = 0; i < RND_FRAME_CACHE; i++)
        if (r->cache[i].valid && !memcmp(&r->cache[i].key, k, sizeof *k)) return i;
    return -1;
}

static void cache_store(rnd_renderer *r, const frame_key *k, const uint8_t *rgb, size_t n)
{
    if (r->opt.no_frame_cache) return;
    int slot = 0;
    for (int i = 0; i < RND_FRAME_CACHE; i++) {
        if (!r->cache[i].valid) {
            slot = i;
            break;
        }
        if (r->cache[i].used < r->cache[slot].used) slot = i;
    }
    cache_entry *e = &r->cache[slot];
    if (e->cap < n) {
        uint8_t *p = realloc(e->rgb, n);
        if (!p) return; /* a cache miss later, nothing worse */
        e->rgb = p;
        e->cap = n;
    }
    memcpy(e->rgb, rgb, n);
    memcpy(&e->key, k, sizeof *k); /* bytes, padding included: keys are memcmp'd */
    e->valid = 1;
    e->used = ++r->clock;
}

static pbo_slot *free_slot(rnd_renderer *r)
{
    for (int i = 0; i < RND_MAX_INFLIGHT; i++)
        if (!r->ring[i].ticket) return &r->ring[i];
    return NULL;
}

static int slot_cpu(pbo_slot *sl, size_t n)
{
    if (sl->cpu_cap >= n) return 0;
    uint8_t *p = realloc(sl->cpu, n);
    if (!p) return RIG_ENOMEM;
    sl->cpu = p;
    sl->cpu_cap = n;
    return 0;
}

int rnd_render_start(rnd_renderer *r, const rig_subject *s, const rig_state *const *states, int nheads,
                     const rnd_view *view, char *err, size_t errlen)
{
    if (!r || !s) return rnd__err(err, errlen, RIG_EINVAL, "render: NULL renderer or subject");
    if (nheads < 1 || nheads > RND_MAX_HEADS)
        return rnd__err(err, errlen, RIG_ERANGE, "render: %d heads; 1 to %d", nheads, RND_MAX_HEADS);
    int rc = rnd__check_thread(r, err, errlen);
    if (rc < 0) return rc;
    pbo_slot *sl = free_slot(r);
    if (!sl)
        return rnd__err(err, errlen, RIG_ERANGE, "render: %d frames already in flight; finish one first",
                        RND_MAX_INFLIGHT);
    frame_key *k = &sl->key;
    rc = rnd__make_key(r, s, states, nheads, view, k, err, errlen);
    if (rc < 0) return rc;
    size_t n = (size_t)k->view.width * k->view.height * 3;
    int hit = find_cache(r, k);
    if (hit >= 0) {
        if (slot_cpu(sl, n) < 0) return rnd__err(err, errlen, RIG_ENOMEM, "render: out of memory");
        memcpy(sl->cpu, r->cache[hit].rgb, n);
        r->cache[hit].used = ++r->clock;
        sl->cached = 1;
        sl->w = k->view.width;
        sl->h = k->view.height;
        sl->ticket = r->next_ticket++;
        if (r->next_ticket <= 0) r->next_ticket = 1;
        r->stats.frames_reused++;
        return sl->ticket;
    }
    rc = rnd__ensure_gl(r, err, errlen);
    if (rc < 0) return rc;
    rc = rnd__ensure_mesh_gpu(r, err, errlen);
    if (rc < 0) return rc;
    rc = rnd__ensure_lut(r, err, errlen);
    if (rc < 0) return rc;
    gpu_subject *gs = NULL;
    rc = rnd__ensure_subject(r, s, &gs, err, errlen);
    if (rc < 0) return rc;
    rc = rnd__draw_frame(r, s, gs, k, err, errlen);
    if (rc < 0) return rc;
    /* Readback into this slot's PBO; the copy runs while we return. */
    size_t bytes = (size_t)k->view.width * k->view.height * 4;
    if (!sl->pbo) glGenBuffers(1, &sl->pbo);
    glBindBuffer(GL_PIXEL_PACK_BUFFER, sl->pbo);
    if (sl->pbo_cap < bytes) {
        glBufferData(GL_PIXEL_PACK_BUFFER, (GLsizeiptr)bytes, NULL, GL_STREAM_READ);
        sl->pbo_cap = bytes;
    }
    glBindFramebuffer(GL_READ_FRAMEBUFFER, r->fbo_final);
    glReadBuffer(GL_COLOR_ATTACHMENT0);
    glReadPixels(0, 0, k->view.width, k->view.height, GL_RGBA, GL_UNSIGNED_BYTE, (void *)0);
    glBindBuffer(GL_PIXEL_PACK_BUFFER, 0);
    sl->fence = glFenceSync(GL_SYNC_GPU_COMMANDS_COMPLETE, 0);
    glFlush();
    r->stats.readbacks++;
    rc = rnd__gl_check("readback", err, errlen);
    if (rc < 0) return rc;
    sl->cached = 0;
    sl->w = k->view.width;
    sl->h = k->view.height;
    sl->ticket = r->next_ticket++;
    if (r->next_ticket <= 0) r->next_ticket = 1;
    return sl->ticket;
}

int rnd_render_finish(rnd_renderer *r, int ticket, uint8_t *rgb_out, char *err, size_t errlen)
{
    if (!r || ticket <= 0) return rnd__err(err, errlen, RIG_EINVAL, "render: bad ticket %d", ticket);
    int rc = rnd__check_thread(r, err, errlen);
    if (rc < 0) return rc;
    pbo_slot *sl = NULL;
    for (int i = 0; i < RND_MAX_INFLIGHT; i++)
        if (r->ring[i].ticket == ticket) sl = &r->ring[i];
    if (!sl) return rnd__err(err, errlen, RIG_ENOTFOUND, "render: no frame in flight with ticket %d", ticket);
    size_t n = (size_t)sl->w * sl->h * 3;
    if (sl->cached) {
        if (rgb_out) memcpy(rgb_out, sl->cpu, n);
        sl->ticket = 0;
        return 0;
    }
    /* A frame's fence normally signals within a frame time; 10 s means a
     * hung driver, reported instead of waiting forever. */
    GLenum w = glClientWaitSync(sl->fence, GL_SYNC_FLUSH_COMMANDS_BIT, 10000000000ull);
    glDeleteSync(sl->fence);
    sl->fence = 0;
    sl->ticket = 0;
    if (w == GL_TIMEOUT_EXPIRED || w == GL_WAIT_FAILED)
        return rnd__err(err, errlen, RIG_EINTERNAL, "GL: frame readback did not complete (fence %s)",
                        w == GL_TIMEOUT_EXPIRED ? "timed out" : "failed");
    if (slot_cpu(sl, n) < 0) return rnd__err(err, errlen, RIG_ENOMEM, "render: out of memory");
    glBindBuffer(GL_PIXEL_PACK_BUFFER, sl->pbo);
    const uint8_t *px = glMapBufferRange(GL_PIXEL_PACK_BUFFER, 0, (GLsizeiptr)((size_t)sl->w * sl->h * 4),
                                         GL_MAP_READ_BIT);
    if (!px) {
        glBindBuffer(GL_PIXEL_PACK_BUFFER, 0);
        return rnd__gl_check("map readback", err, errlen) < 0 ? RIG_EINTERNAL
                                                                : rnd__err(err, errlen, RIG_EINTERNAL,
                                                                           "GL: cannot map the readback buffer");
    }
    /* GL's row 0 is the bottom; ours is the top. */
    for (int y = 0; y < sl->h; y++) {
        const uint8_t *src = px + (size_t)(sl->h - 1 - y) * sl->w * 4;
        uint8_t *dst = sl->cpu + (size_t)y * sl->w * 3;
        for (int x = 0; x < sl->w; x++) {
            dst[3 * x] = src[4 * x];
            dst[3 * x + 1] = src[4 * x + 1];
            dst[3 * x + 2] = src[4 * x + 2];
        }
    }
    glUnmapBuffer(GL_PIXEL_PACK_BUFFER);
    glBindBuffer(GL_PIXEL_PACK_BUFFER, 0);
    cache_store(r, &sl->key, sl->cpu, n);
    if (rgb_out) memcpy(rgb_out, sl->cpu, n);
    return rnd__gl_check("readback map", err, errlen);
}

int rnd_render_heads(rnd_renderer *r, const rig_subject *s, const rig_state *const *states, int nheads,
                     const rnd_view *view, uint8_t *rgb_out, char *err, size_t errlen)
{
    int t = rnd_render_start(r, s, states, nheads, view, err, errlen);
    if (t < 0) return t;
    return rnd_render_finish(r, t, rgb_out, err, errlen);
}

int rnd_render(rnd_renderer *r, const rig_subject *s, const rig_state *st, const rnd_view *view,
               uint8_t *rgb_out, char *err, size_t errlen)
{
    int n = view && view->heads > 0 ? view->heads : 1;
    if (n > RND_MAX_HEADS) return rnd__err(err, errlen, RIG_ERANGE, "render: %d heads; 1 to %d", n, RND_MAX_HEADS);
    const rig_state *states[RND_MAX_HEADS];
    for (int i = 0; i < n; i++) states[i] = st;
    return rnd_render_heads(r, s, states, n, view, rgb_out, err, errlen);
}

int rnd_read_target(rnd_renderer *r, rnd_target which, float *out, char *err, size_t errlen)
{
    if (!r || !out) return rnd__err(err, errlen, RIG_EINVAL, "read_target: NULL argument");
    int rc = rnd__check_thread(r, err, errlen);
    if (rc < 0) return rc;
    if (!r->gl_ready || !r->have_last)
        return rnd__err(err, errlen, RIG_ENOTFOUND, "read_target: no frame rendered yet");
    GLuint fbo = r->fbo_g;
    GLenum att = GL_COLOR_ATTACHMENT0;
    switch (which) {
    case RND_TARGET_DIFFUSE:
        if (r->last_sss) fbo = r->fbo_d2;
        break;
    case RND_TARGET_ALBEDO: att = GL_COLOR_ATTACHMENT1; break;
    case RND_TARGET_SPECULAR: att = GL_COLOR_ATTACHMENT2; break;
    default: return rnd__err(err, errlen, RIG_EINVAL, "read_target: unknown target %d", (int)which);
    }
    int w = r->last_w, h = r->last_h;
    float *tmp = malloc((size_t)w * h * 4 * sizeof(float));
    if (!tmp) return rnd__err(err, errlen, RIG_ENOMEM, "read_target: out of memory");
    glBindFramebuffer(GL_READ_FRAMEBUFFER, fbo);
    glReadBuffer(att);
    glReadPixels(0, 0, w, h, GL_RGBA, GL_FLOAT, tmp);
    for (int y = 0; y < h; y++)
        memcpy(out + (size_t)y * w * 4, tmp + (size_t)(h - 1 - y) * w * 4, (size_t)w * 4 * sizeof(float));
    free(tmp);
    r->stats.readbacks++;
    return rnd__gl_check("read_target", err, errlen);
}

int rnd_read_positions(rnd_renderer *r, int head, float *pos, int *nverts, char *err, size_t errlen)
{
    if (!r || !nverts) return rnd__err(err, errlen, RIG_EINVAL, "read_positions: NULL argument");
    *nverts = 0;
    int rc = rnd__check_thread(r, err, errlen);
    if (rc < 0) return rc;
    if (!r->gl_ready || !r->have_last || head < 0 || head >= r->last_heads)
        return rnd__err(err, errlen, RIG_ENOTFOUND, "read_positions: no head %d in the last frame", head);
    *nverts = r->nskin;
    if (!pos) return 0;
    float *tmp = malloc((size_t)r->nverts * 4 * sizeof(float));
    if (!tmp) return rnd__err(err, errlen, RIG_ENOMEM, "read_positions: out of memory");
    glBindBuffer(GL_TEXTURE_BUFFER, r->last_pos_buf[head]);
    glGetBufferSubData(GL_TEXTURE_BUFFER, 0, (GLsizeiptr)((size_t)r->nverts * 4 * sizeof(float)), tmp);
    glBindBuffer(GL_TEXTURE_BUFFER, 0);
    for (int i = 0; i < r->nskin; i++)
        for (int c = 0; c < 3; c++) pos[3 * (size_t)i + c] = tmp[4 * (size_t)i + c];
    free(tmp);
    return rnd__gl_check("read_positions", err, errlen);
}

