/* The inverse of MODEL.md section 3: weights and global scale from an
 * observed hemoglobin map, by non-negative least squares over the subject's
 * own basis (MODEL.md section 8). */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "rig.h"

/* Projected Gauss-Seidel on the normal equations: min ½aᵀGa − cᵀa, a ≥ 0.
 * With at most 65 unknowns a sweep is a few thousand flops, so plenty of
 * sweeps cost nothing; it converges for any positive definite G. */
static void nnls_gram(const double *G, const double *c, int n, double *a)
{
    for (int i = 0; i < n; i++) a[i] = 0;
    for (int sweep = 0; sweep < 20000; sweep++) {
        double change = 0, scale = 0;
        for (int i = 0; i < n; i++) {
            if (!(G[i * n + i] > 0)) continue;
            double r = c[i];
            for (int j = 0; j < n; j++) r -= G[i * n + j] * a[j];
            double v = a[i] + r / G[i * n + i];
            if (v < 0) v = 0;
            change = fmax(change, fabs(v - a[i]));
            scale = fmax(scale, fabs(v));
            a[i] = v;
        }
        if (change <= 1e-13 * (scale + 1e-30)) break;
    }
}

/* Condition number of the Gram matrix scaled to unit diagonal, by Jacobi
 * eigenvalues (n is small). */
static double gram_cond(const double *G, int n)
{
    double *A = malloc(sizeof(double) * (size_t)n * n);
    if (!A) return NAN;
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            double d = sqrt(G[i * n + i] * G[j * n + j]);
            A[i * n + j] = d > 0 ? G[i * n + j] / d : (i == j);
        }
    for (int sweep = 0; sweep < 60; sweep++) {
        double off = 0;
        for (int p = 0; p < n; p++)
            for (int q = p + 1; q < n; q++) off += A[p * n + q] * A[p * n + q];
        if (off < 1e-22) break;
        for (int p = 0; p < n; p++)
            for (int q = p + 1; q < n; q++) {
                double apq = A[p * n + q];
                if (fabs(apq) < 1e-300) continue;
                double th = (A[q * n + q] - A[p * n + p]) / (2 * apq);
                double t = (th >= 0 ? 1 : -1) / (fabs(th) + sqrt(th * th + 1));
                double c = 1 / sqrt(t * t + 1), s = t * c;
                for (int k = 0; k < n; k++) {
                    double akp = A[k * n + p], akq = A[k * n + q];
                    A[k * n + p] = c * akp - s * akq;
                    A[k * n + q] = s * akp + c * akq;
                }
                for (int k = 0; k < n; k++) {
                    double apk = A[p * n + k], aqk = A[q * n + k];
                    A[p * n + k] = c * apk - s * aqk;
                    A[q * n + k] = s * apk + c * aqk;
                }
            }
    }
    double lo = INFINITY, hi = 0;
    for (int i = 0; i < n; i++) {
        lo = fmin(lo, fabs(A[i * n + i]));
        hi = fmax(hi, fabs(A[i * n + i]));
    }
    free(A);
    return lo > 0 ? hi / lo : INFINITY;
}

/* One chunk's share of the normal equations: at least 8192 texels, and at
 * most 64 chunks, so the partial sums stay small next to the maps. */
#define GRAM_CHUNK 8192
#define GRAM_MAX_CHUNKS 64
typedef struct gram_part {
    double G[(RIG_MAX_BASES + 1) * (RIG_MAX_BASES + 1)], c[RIG_MAX_BASES + 1];
    size_t used;
} gram_part;
typedef struct gram_job {
    size_t N, chunk;
    int n, nb, clamp, nchunks;
    const float *hn, *B, *o, *wt;
    const double *a;
    gram_part *part;
} gram_job;

static void gram_rows(void *ctx, int begin, int end)
{
    gram_job *j = ctx;
    int n = j->n, nb = j->nb;
    for (int ch = begin; ch < end; ch++) {
        gram_part *p = &j->part[ch];
        size_t i0 = (size_t)ch * j->chunk, i1 = i0 + j->chunk < j->N ? i0 + j->chunk : j->N;
        double v[RIG_MAX_BASES + 1];
        for (size_t i = i0; i < i1; i++) {
            double q = j->wt[i];
            if (!(q > 0)) continue;
            v[0] = j->hn[i];
            for (int b = 0; b < nb; b++) v[b + 1] = j->B[j->N * (size_t)b + i];
            if (j->clamp) {
                /* The model clamps at 0: a texel it clamps says nothing
                 * linear about the coefficients. */
                double pred = 0;
                for (int k = 0; k < n; k++) pred += j->a[k] * v[k];
                if (pred <= 0) continue;
            }
            p->used++;
            double qo = q * j->o[i];
            for (int k = 0; k < n; k++) {
                double qv = q * v[k];
                p->c[k] += v[k] * qo;
                for (int m = 0; m <= k; m++) p->G[k * n + m] += qv * v[m];
            }
        }
    }
}

int rig_infer(const rig_subject *s, const float *obs, const float *weight, int w, int h, rig_pool *pool,
              rig_infer_result *out, rig_error *err)
{
    return rig_infer_ex(s, obs, weight, w, h, pool, NULL, out, err);
}

/* Residual sum of squares of a from the normal equations: oo − 2cᵀa + aᵀGa. */
static double gram_ss(const double *G, const double *c, double oo, const double *a, int n)
{
    double ss = oo;
    for (int i = 0; i < n; i++) {
        ss -= 2 * c[i] * a[i];
        for (int j = 0; j < n; j++) ss += a[i] * G[i * n + j] * a[j];
    }
    return ss;
}

/* The parsimony rule of rig_infer_ex on the final normal equations. */
static void parsimony(const double *G, const double *c, double oo, int n, double tol, double *a)
{
    double full = gram_ss(G, c, oo, a, n);
    int order[RIG_MAX_BASES + 1], K = 0;
    double share[RIG_MAX_BASES + 1];
    for (int i = 1; i < n; i++)
        if (a[i] > 0) {
            share[i] = a[i] * sqrt(G[i * n + i]);
            order[K++] = i;
        }
    for (int i = 1; i < K; i++)
        for (int j = i; j > 0 && share[order[j]] > share[order[j - 1]]; j--) {
            int t = order[j];
            order[j] = order[j - 1];
            order[j - 1] = t;
        }
    double *Gs = malloc(sizeof(double) * (size_t)n * n), cs[RIG_MAX_BASES + 1], as[RIG_MAX_BASES + 1];
    if (!Gs) return;
    for (int k = 0; k < K; k++) {
        int keep[RIG_MAX_BASES + 1] = { 0 };
        keep[0] = 1;
        for (int j = 0; j < k; j++) keep[order[j]] = 1;
        /* Rows and columns of the dropped bases zero: nnls_gram leaves a
         * coefficient with no diagonal at 0. */
        for (int i = 0; i < n; i++) {
            cs[i] = keep[i] ? c[i] : 0;
            for (int j = 0; j < n; j++) Gs[i * n + j] = keep[i] && keep[j] ? G[i * n + j] : 0;
        }
        nnls_gram(Gs, cs, n, as);
        if (gram_ss(G, c, oo, as, n) <= full + tol * oo) {
            memcpy(a, as, sizeof(double) * n);
            break;
        }
    }
    free(Gs);
}

int rig_infer_ex(const rig_subject *s, const float *obs, const float *weight, int w, int h, rig_pool *pool,
                 const rig_infer_opts *opt, rig_infer_result *out, rig_error *err)
{
    if (!s || !obs || !out) return rig_error_set(err, RIG_EINVAL, "infer: NULL argument");
    memset(out, 0, sizeof *out);
    out->dominant = -1;
    rig_state_init(&out->state);
    if (rig_size_check(w, h, 1, sizeof(float), NULL) < 0)
        return rig_error_set(err, RIG_ERANGE, "infer: map size %dx%d outside 1..%d", w, h, RIG_MAX_SIDE);
    for (size_t i = 0; i < (size_t)w * h; i++) {
        if (!isfinite(obs[i]) || (weight && !isfinite(weight[i])))
            return rig_error_set(err, RIG_ERANGE, "infer: the map is not finite at texel (%zu, %zu)", i % (size_t)w,
                                 i / (size_t)w);
    }
    int W = s->width, H = s->height, nb = s->nbases, n = nb + 1;
    size_t NS = (size_t)W * H, N = (size_t)w * h;
    float *o = NULL, *wt = NULL, *B = NULL, *up = NULL, *full = NULL, *hn = NULL;
    int rc = RIG_ENOMEM;
    o = malloc(sizeof(float) * N);
    wt = malloc(sizeof(float) * N);
    hn = malloc(sizeof(float) * N);
    B = malloc(sizeof(float) * N * (size_t)(nb ? nb : 1));
    up = malloc(sizeof(float) * NS);
    full = malloc(sizeof(float) * NS);
    if (!o || !wt || !hn || !B || !up || !full) goto fail_mem;
    memcpy(o, obs, sizeof(float) * N);
    for (size_t i = 0; i < N; i++) wt[i] = weight ? weight[i] : 1.0f;
    /* Another size: the model goes to the map's size (rig_resample, the
     * rule rig_eval_sized uses), not the map to the subject's. The model
     * is linear in the coefficients and so is the resampling, so a map
     * made by rig_eval_sized is fitted exactly. */
    out->resampled = w != W || h != H;
    if (rig_resample(s->neutral, W, H, hn, w, h) < 0) goto fail_mem;
    /* Bᵢ = Δbᵢ↑ + H0·Δsᵢ↑, upsampled as rig_eval does (GL_LINEAR). */
    for (int b = 0; b < nb; b++) {
        float *Bi = B + N * (size_t)b;
        if (rig_resample_bilinear(s->dbias[b], s->basis_width, s->basis_height, full, W, H) < 0 ||
            rig_resample_bilinear(s->dscale[b], s->basis_width, s->basis_height, up, W, H) < 0)
            goto fail_mem;
        for (size_t i = 0; i < NS; i++) full[i] += s->detail[i] * up[i];
        if (rig_resample(full, W, H, Bi, w, h) < 0) goto fail_mem;
    }
    double G[(RIG_MAX_BASES + 1) * (RIG_MAX_BASES + 1)], c[RIG_MAX_BASES + 1], a[RIG_MAX_BASES + 1];
    for (int pass = 0; pass < 3; pass++) {
        if (pass > 0) {
            /* Refit only when the fit clamps some texel: usually none. */
            size_t clamped = 0;
            for (size_t i = 0; i < N && !clamped; i++) {
                if (!(wt[i] > 0)) continue;
                double pred = a[0] * hn[i];
                for (int b = 0; b < nb; b++) pred += a[b + 1] * B[N * (size_t)b + i];
                clamped += pred <= 0;
            }
            if (!clamped) break;
        }
        /* The normal equations in chunks of texels on the pool, each into
         * its own partial sums, added in chunk order (the same sums, in
         * the same order, whatever the thread count). */
        gram_job gj = { .N = N, .n = n, .nb = nb, .hn = hn, .B = B, .o = o, .wt = wt, .a = a, .clamp = pass > 0 };
        gj.chunk = (N + GRAM_MAX_CHUNKS - 1) / GRAM_MAX_CHUNKS;
        if (gj.chunk < GRAM_CHUNK) gj.chunk = GRAM_CHUNK;
        gj.nchunks = (int)((N + gj.chunk - 1) / gj.chunk);
        gj.part = calloc((size_t)gj.nchunks, sizeof(gram_part));
        if (!gj.part) goto fail_mem;
        rig_pool_run(pool, gj.nchunks, 1, gram_rows, &gj);
        memset(G, 0, sizeof(double) * n * n);
        memset(c, 0, sizeof(double) * n);
        size_t used = 0;
        for (int ch = 0; ch < gj.nchunks; ch++) {
            used += gj.part[ch].used;
            for (int k = 0; k < n; k++) {
                c[k] += gj.part[ch].c[k];
                for (int j = 0; j <= k; j++) G[k * n + j] += gj.part[ch].G[k * n + j];
            }
        }
        free(gj.part);
        for (int k = 0; k < n; k++)
            for (int j = 0; j < k; j++) G[j * n + k] = G[k * n + j];
        if (used < (size_t)n) {
            rc = rig_error_set(err, RIG_ERANGE, "infer: %zu covered texels, fewer than the %d coefficients", used, n);
            goto fail;
        }
        out->texels = used;
        nnls_gram(G, c, n, a);
    }
    out->cond = gram_cond(G, n);
    if (opt && opt->parsimony > 0) {
        double oo = 0;
        for (size_t i = 0; i < N; i++)
            if (wt[i] > 0) oo += wt[i] * (double)o[i] * o[i];
        parsimony(G, c, oo, n, opt->parsimony, a);
    }
    double ss = 0, so = 0, sw = 0;
    for (size_t i = 0; i < N; i++) {
        if (!(wt[i] > 0)) continue;
        double pred = a[0] * hn[i];
        for (int b = 0; b < nb; b++) pred += a[b + 1] * B[N * (size_t)b + i];
        if (pred < 0) pred = 0;
        ss += wt[i] * (pred - o[i]) * (pred - o[i]);
        so += wt[i] * (double)o[i] * o[i];
        sw += wt[i];
    }
    out->rms = sw > 0 ? sqrt(ss / sw) : NAN;
    out->rel_rms = so > 0 ? sqrt(ss / so) : NAN;
    out->scale = a[0];
    double g = a[0], sum = 0, best = 0;
    double wv[RIG_MAX_BASES];
    for (int b = 0; b < nb; b++) {
        out->product[b] = a[b + 1];
        wv[b] = g > 0 ? a[b + 1] / g : 0;
        sum += wv[b];
    }
    if (sum > 1) {
        out->normalised = 1;
        for (int b = 0; b < nb; b++) wv[b] /= sum;
    }
    if (g > RIG_GLOBAL_SCALE_MAX) g = RIG_GLOBAL_SCALE_MAX;
    out->state.global_scale = (float)g;
    for (int b = 0; b < nb; b++) {
        if (rig_state_set(&out->state, s->basis_names[b], (float)(wv[b] > 1 ? 1 : wv[b]), err) < 0) {
            rc = RIG_EINTERNAL;
            goto fail;
        }
        if (wv[b] > best) {
            best = wv[b];
            out->dominant = b;
        }
    }
    free(o);
    free(wt);
    free(hn);
    free(B);
    free(up);
    free(full);
    return 0;
fail_mem:
    rc = rig_error_set(err, RIG_ENOMEM, "infer: out of memory for %d bases at %dx%d", nb, W, H);
fail:
    free(o);
    free(wt);
    free(hn);
    free(B);
    free(up);
    free(full);
    return rc;
}
