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
#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
#define RIG_HAVE_X86 1
#endif

struct eval_job;
typedef struct eval_job {
    const rig_subject *s;
    const float *db, *ds; /* combined, Bw×Bh */
    float g;
    float *out;
    const int *x0, *x1;
    const float *tx;
    int use_avx2, use_ratio;
    void (*fallback)(const struct eval_job *j, int begin, int end);
} eval_job;

/* AVX2+FMA where the CPU has it (8 lanes instead of SSE2's 4), chosen at
 * load time, so one binary still runs on any x86-64. Not under ASan or TSan:
 * the ifunc resolver runs before the sanitizer runtime is set up (a TSan
 * blushd crashed in it at load). */
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__) && !defined(__SANITIZE_ADDRESS__) && \
    !defined(__SANITIZE_THREAD__)
#define RIG_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define RIG_CLONES
#endif

RIG_CLONES static void upsample_row(const float *low, const int *x0, const int *x1, const float *tx, int W, float *dst)
{
    for (int x = 0; x < W; x++) dst[x] = low[x0[x]] + (low[x1[x]] - low[x0[x]]) * tx[x];
}

static void eval_row(const float *restrict hn, const float *restrict h0, const float *restrict b0,
                     const float *restrict b1, const float *restrict s0, const float *restrict s1,
                     float ty, float g, float *restrict o, int W)
{
    for (int x = 0; x < W; x++) {
        float db = b0[x] + (b1[x] - b0[x]) * ty;
        float ds = s0[x] + (s1[x] - s0[x]) * ty;
        float h = hn[x] + db + h0[x] * ds;
        o[x] = g * (h > 0.0f ? h : 0.0f);
    }
}

#ifdef RIG_HAVE_X86
/* The same row with AVX2. Non-temporal stores were measured here and were
 * 2x slower: on this project's machines a 2048^2 working set stays in the
 * (large) last-level cache, and streaming the output past it costs. */
__attribute__((target("avx2,fma"))) static void eval_row_avx2(
    const float *restrict hn, const float *restrict h0, const float *restrict b0,
    const float *restrict b1, const float *restrict s0, const float *restrict s1, float ty,
    float g, float *restrict o, int W)
{
    int x = 0;
    const __m256 vt = _mm256_set1_ps(ty), vg = _mm256_set1_ps(g), zero = _mm256_setzero_ps();
    for (; x + 8 <= W; x += 8) {
        __m256 a0 = _mm256_loadu_ps(b0 + x), a1 = _mm256_loadu_ps(b1 + x);
        __m256 c0 = _mm256_loadu_ps(s0 + x), c1 = _mm256_loadu_ps(s1 + x);
        __m256 db = _mm256_fmadd_ps(_mm256_sub_ps(a1, a0), vt, a0);
        __m256 ds = _mm256_fmadd_ps(_mm256_sub_ps(c1, c0), vt, c0);
        __m256 h = _mm256_fmadd_ps(_mm256_loadu_ps(h0 + x), ds, _mm256_add_ps(_mm256_loadu_ps(hn + x), db));
        _mm256_storeu_ps(o + x, _mm256_mul_ps(vg, _mm256_max_ps(h, zero)));
    }
    for (; x < W; x++) {
        float db = b0[x] + (b1[x] - b0[x]) * ty, ds = s0[x] + (s1[x] - s0[x]) * ty;
        float h = hn[x] + db + h0[x] * ds;
        o[x] = g * (h > 0.0f ? h : 0.0f);
    }
}
#endif

#ifdef RIG_HAVE_X86
/* When W = k·Bw with k a multiple of 8, the k outputs over basis texel i
 * interpolate between texels i-1, i, i+1 with weights that depend only on
 * the lane: out = T[i-1]·w0 + T[i]·w1 + T[i+1]·w2 (texel-centre alignment,
 * clamp-to-edge by clamping the neighbours' indices). So each output row
 * needs only the vertical blend of two basis rows at basis resolution
 * (Bw values), and the pixel loop is broadcasts and FMAs: no per-row
 * upsampling pass and no gathers. */
__attribute__((target("avx2,fma"))) static void eval_row_ratio_avx2(
    const float *restrict hn, const float *restrict h0, const float *restrict dbv, const float *restrict dsv,
    int bw, int k, const float *restrict wts /* 3*k */, float g, float *restrict o)
{
    const __m256 vg = _mm256_set1_ps(g), zero = _mm256_setzero_ps();
    for (int i = 0; i < bw; i++) {
        int il = i > 0 ? i - 1 : 0, ir = i + 1 < bw ? i + 1 : bw - 1;
        __m256 bl = _mm256_broadcast_ss(dbv + il), bc = _mm256_broadcast_ss(dbv + i), br = _mm256_broadcast_ss(dbv + ir);
        __m256 sl = _mm256_broadcast_ss(dsv + il), sc = _mm256_broadcast_ss(dsv + i), sr = _mm256_broadcast_ss(dsv + ir);
        for (int v = 0; v < k; v += 8) {
            __m256 w0 = _mm256_loadu_ps(wts + v), w1 = _mm256_loadu_ps(wts + k + v), w2 = _mm256_loadu_ps(wts + 2 * k + v);
            __m256 db = _mm256_fmadd_ps(br, w2, _mm256_fmadd_ps(bc, w1, _mm256_mul_ps(bl, w0)));
            __m256 ds = _mm256_fmadd_ps(sr, w2, _mm256_fmadd_ps(sc, w1, _mm256_mul_ps(sl, w0)));
            size_t x = (size_t)i * k + v;
            __m256 h = _mm256_fmadd_ps(_mm256_loadu_ps(h0 + x), ds, _mm256_add_ps(_mm256_loadu_ps(hn + x), db));
            _mm256_storeu_ps(o + x, _mm256_mul_ps(vg, _mm256_max_ps(h, zero)));
        }
    }
}

static void eval_rows_ratio(const eval_job *j, int begin, int end)
{
    const rig_subject *s = j->s;
    int W = s->width, H = s->height, bw = s->basis_width, bh = s->basis_height, k = W / bw;
    float *tmp = malloc(sizeof(float) * (2 * (size_t)bw + 3 * (size_t)k));
    if (!tmp) { j->fallback(j, begin, end); return; }
    float *dbv = tmp, *dsv = tmp + bw, *wts = tmp + 2 * (size_t)bw;
    for (int l = 0; l < k; l++) {
        /* u - i for lane l of any interior texel i */
        float du = ((float)l + 0.5f) / (float)k - 0.5f;
        if (du < 0) { wts[l] = -du; wts[k + l] = 1.0f + du; wts[2 * k + l] = 0; }
        else { wts[l] = 0; wts[k + l] = 1.0f - du; wts[2 * k + l] = du; }
    }
    for (int y = begin; y < end; y++) {
        int y0, y1;
        float ty;
        rig__bilinear_coord(y, H, bh, &y0, &y1, &ty);
        const float *b0 = j->db + (size_t)y0 * bw, *b1 = j->db + (size_t)y1 * bw;
        const float *s0 = j->ds + (size_t)y0 * bw, *s1 = j->ds + (size_t)y1 * bw;
        for (int i = 0; i < bw; i++) {
            dbv[i] = b0[i] + (b1[i] - b0[i]) * ty;
            dsv[i] = s0[i] + (s1[i] - s0[i]) * ty;
        }
        eval_row_ratio_avx2(s->neutral + (size_t)y * W, s->detail + (size_t)y * W, dbv, dsv, bw, k, wts, j->g,
                            j->out + (size_t)y * W);
    }
    free(tmp);
}
#endif

static void eval_rows_general(const eval_job *j, int begin, int end);

static void eval_rows(void *ctx, int begin, int end)
{
    const eval_job *j = ctx;
#ifdef RIG_HAVE_X86
    if (j->use_ratio) {
        eval_rows_ratio(j, begin, end);
        return;
    }
#endif
    eval_rows_general(j, begin, end);
}

static void eval_rows_general(const eval_job *j, int begin, int end)
{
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
        const float *hn = s->neutral + (size_t)y * W, *h0 = s->detail + (size_t)y * W;
        float *o = j->out + (size_t)y * W;
#ifdef RIG_HAVE_X86
        if (j->use_avx2) {
            eval_row_avx2(hn, h0, B0, B1, S0, S1, ty, j->g, o, W);
            continue;
        }
#endif
        eval_row(hn, h0, B0, B1, S0, S1, ty, j->g, o, W);
    }
    free(scratch);
}

typedef struct combine_job {
    const rig_subject *s;
    const rig_resolved *rs;
    float *db, *ds;
    int bw;
} combine_job;

/* Σ wᵢΔbᵢ and Σ wᵢΔsᵢ at basis resolution, for basis rows [begin, end). */
RIG_CLONES static void combine_rows(void *ctx, int begin, int end)
{
    const combine_job *j = ctx;
    size_t a = (size_t)begin * j->bw, b = (size_t)end * j->bw;
    for (int k = 0; k < j->rs->nactive; k++) {
        const float *restrict bi = j->s->dbias[j->rs->index[k]], *restrict si = j->s->dscale[j->rs->index[k]];
        float *restrict db = j->db, *restrict ds = j->ds;
        float w = j->rs->weight[k];
        for (size_t i = a; i < b; i++) {
            db[i] += w * bi[i];
            ds[i] += w * si[i];
        }
    }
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
    combine_job cj = { s, rs, db, ds, bw };
    rig_pool_run(pool, bh, bh / (2 * rig_pool_threads(pool)) + 1, combine_rows, &cj);
    for (int x = 0; x < W; x++) rig__bilinear_coord(x, W, bw, &x0[x], &x1[x], &tx[x]);
    eval_job j = { .s = s, .db = db, .ds = ds, .g = rs->global_scale, .out = out, .x0 = x0, .x1 = x1, .tx = tx };
#ifdef RIG_HAVE_X86
    j.use_avx2 = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
    j.use_ratio = j.use_avx2 && W % bw == 0 && (W / bw) % 8 == 0 && H % bh == 0;
    j.fallback = eval_rows_general;
#endif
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
        rc = rig_resample(full, s->width, s->height, out, width, height);
        if (rc < 0) rc = rig_error_set(err, rc, "evaluation: resampling to %dx%d failed", width, height);
    }
    free(full);
    return rc;
}
