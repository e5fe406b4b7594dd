/* CPU evaluation of a rig state (MODEL.md section 3), fused in one pass.
 *
 * The active bases are first combined at basis resolution (Σ wᵢΔbᵢ and
 * Σ wᵢΔsᵢ, Bw×Bh: cheap). Bilinear upsampling is separable, so each thread
 * upsamples the two basis rows around its current output row horizontally
 * once (a W-long row, reused by the W/Bw output rows that share them) and
 * the per-pixel loop is a straight, vectorisable lerp + multiply-add over
 * contiguous arrays: no gathers, no full-resolution temporaries. */
#include "rig_internal.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

typedef struct eval_job {
    const rig_subject *s;
    const float *db, *ds; /* combined, Bw×Bh */
    float g;
    float *out;
    const int *x0, *x1;
    const float *tx;
} eval_job;

static void upsample_row(const float *low, const int *x0, const int *x1, const float *tx, int W, float *dst)
{
    for (int x = 0; x < W; x++) dst[x] = low[x0[x]] + (low[x1[x]] - low[x0[x]]) * tx[x];
}

static void eval_rows(void *ctx, int begin, int end)
{
    const eval_job *j = ctx;
    const rig_subject *s = j->s;
    int W = s->width, H = s->height, bw = s->basis_width, bh = s->basis_height;
    float *scratch = malloc(sizeof(float) * 4 * (size_t)W);
    if (!scratch) {
        /* No memory for four rows: fall back to a gathering loop. */
        for (int y = begin; y < end; y++) {
            int y0, y1;
            float ty;
            rig__bilinear_coord(y, H, bh, &y0, &y1, &ty);
            const float *hn = s->neutral + (size_t)y * W, *h0 = s->detail + (size_t)y * W;
            float *o = j->out + (size_t)y * W;
            for (int x = 0; x < W; x++) {
                const float *b0 = j->db + (size_t)y0 * bw, *b1 = j->db + (size_t)y1 * bw;
                const float *s0 = j->ds + (size_t)y0 * bw, *s1 = j->ds + (size_t)y1 * bw;
                float ba = b0[j->x0[x]] + (b0[j->x1[x]] - b0[j->x0[x]]) * j->tx[x];
                float bb = b1[j->x0[x]] + (b1[j->x1[x]] - b1[j->x0[x]]) * j->tx[x];
                float sa = s0[j->x0[x]] + (s0[j->x1[x]] - s0[j->x0[x]]) * j->tx[x];
                float sb = s1[j->x0[x]] + (s1[j->x1[x]] - s1[j->x0[x]]) * j->tx[x];
                float h = hn[x] + (ba + (bb - ba) * ty) + h0[x] * (sa + (sb - sa) * ty);
                o[x] = j->g * (h > 0.0f ? h : 0.0f);
            }
        }
        return;
    }
    float *B0 = scratch, *B1 = scratch + W, *S0 = scratch + 2 * (size_t)W, *S1 = scratch + 3 * (size_t)W;
    int have0 = -1, have1 = -1;
    for (int y = begin; y < end; y++) {
        int y0, y1;
        float ty;
        rig__bilinear_coord(y, H, bh, &y0, &y1, &ty);
        if (y0 != have0) {
            if (y0 == have1) { /* slide the window down one basis row */
                float *t = B0; B0 = B1; B1 = t;
                t = S0; S0 = S1; S1 = t;
                have0 = have1;
                have1 = -1;
            } else {
                upsample_row(j->db + (size_t)y0 * bw, j->x0, j->x1, j->tx, W, B0);
                upsample_row(j->ds + (size_t)y0 * bw, j->x0, j->x1, j->tx, W, S0);
                have0 = y0;
            }
        }
        if (y1 != have1) {
            upsample_row(j->db + (size_t)y1 * bw, j->x0, j->x1, j->tx, W, B1);
            upsample_row(j->ds + (size_t)y1 * bw, j->x0, j->x1, j->tx, W, S1);
            have1 = y1;
        }
        const float *restrict hn = s->neutral + (size_t)y * W;
        const float *restrict h0 = s->detail + (size_t)y * W;
        const float *restrict b0 = B0, *restrict b1 = B1, *restrict s0 = S0, *restrict s1 = S1;
        float *restrict o = j->out + (size_t)y * W;
        const float g = j->g;
        for (int x = 0; x < W; x++) {
            float db = b0[x] + (b1[x] - b0[x]) * ty;
            float ds = s0[x] + (s1[x] - s0[x]) * ty;
            float h = hn[x] + db + h0[x] * ds;
            o[x] = g * (h > 0.0f ? h : 0.0f);
        }
    }
    free(scratch);
}

int rig_eval_resolved(const rig_subject *s, const rig_resolved *rs, rig_pool *pool, float *out)
{
    int W = s->width, H = s->height, bw = s->basis_width, bh = s->basis_height;
    size_t n = (size_t)W * (size_t)H;
    if (rs->nactive == 0) {
        /* The neutral pose is Hn itself, bit for bit. */
        if (rs->global_scale == 1.0f) {
            memcpy(out, s->neutral, n * sizeof(float));
        } else {
            for (size_t i = 0; i < n; i++) out[i] = rs->global_scale * s->neutral[i];
        }
        return 0;
    }
    size_t nb = (size_t)bw * (size_t)bh;
    float *db = calloc(nb, sizeof(float)), *ds = calloc(nb, sizeof(float));
    int *x0 = malloc(sizeof(int) * (size_t)W), *x1 = malloc(sizeof(int) * (size_t)W);
    float *tx = malloc(sizeof(float) * (size_t)W);
    int rc = RIG_ENOMEM;
    if (!db || !ds || !x0 || !x1 || !tx) goto done;
    for (int k = 0; k < rs->nactive; k++) {
        const float *b = s->dbias[rs->index[k]], *sc = s->dscale[rs->index[k]];
        float w = rs->weight[k];
        for (size_t i = 0; i < nb; i++) {
            db[i] += w * b[i];
            ds[i] += w * sc[i];
        }
    }
    for (int x = 0; x < W; x++) rig__bilinear_coord(x, W, bw, &x0[x], &x1[x], &tx[x]);
    eval_job j = { .s = s, .db = db, .ds = ds, .g = rs->global_scale, .out = out, .x0 = x0, .x1 = x1, .tx = tx };
    /* Chunks of rows big enough to reuse upsampled basis rows several times. */
    int grain = H / (4 * rig_pool_threads(pool));
    if (grain < 16) grain = 16;
    rig_pool_run(pool, H, grain, eval_rows, &j);
    rc = 0;
done:
    free(db); free(ds); free(x0); free(x1); free(tx);
    return rc;
}

int rig_eval(const rig_subject *s, const rig_state *st, rig_pool *pool, float *out, rig_error *err)
{
    rig_resolved rs;
    int rc = rig_state_resolve(s, st, &rs, err);
    if (rc < 0) return rc;
    rc = rig_eval_resolved(s, &rs, pool, out);
    if (rc < 0) return rig_error_set(err, rc, "evaluation: out of memory (%dx%d)", s->width, s->height);
    return 0;
}

int rig_eval_sized(const rig_subject *s, const rig_state *st, int width, int height, rig_pool *pool,
                   float *out, rig_error *err)
{
    if (width == s->width && height == s->height) return rig_eval(s, st, pool, out, err);
    if (rig_size_check(width, height, 1, 4, NULL) < 0)
        return rig_error_set(err, RIG_EINVAL, "output size %dx%d outside 1..%d", width, height, RIG_MAX_SIDE);
    float *full = malloc(sizeof(float) * (size_t)s->width * (size_t)s->height);
    if (!full) return rig_error_set(err, RIG_ENOMEM, "evaluation: out of memory");
    int rc = rig_eval(s, st, pool, full, err);
    if (rc == 0) {
        int W = s->width, H = s->height;
        if (width <= W && height <= H) {
            rc = rig_resample_area(full, W, H, out, width, height);
        } else if (width >= W && height >= H) {
            rc = rig_resample_bilinear(full, W, H, out, width, height);
        } else {
            /* Down on one axis, up on the other: area first, then bilinear. */
            int mw = width < W ? width : W, mh = height < H ? height : H;
            float *mid = malloc(sizeof(float) * (size_t)mw * (size_t)mh);
            rc = mid ? rig_resample_area(full, W, H, mid, mw, mh) : RIG_ENOMEM;
            if (rc == 0) rc = rig_resample_bilinear(mid, mw, mh, out, width, height);
            free(mid);
        }
        if (rc < 0) rc = rig_error_set(err, rc, "evaluation: resampling to %dx%d failed", width, height);
    }
    free(full);
    return rc;
}
