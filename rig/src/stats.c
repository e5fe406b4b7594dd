/* Local statistics over a clipped disk (MODEL.md section 1).
 *
 * The sums of (M - ref) and (M - ref)^2 over the disk come from FFT
 * convolutions in double (FFTW), with three choices that make the cost the
 * same for every radius a subject uses and keep it below OpenCV's filter2D:
 *
 * - A fixed guard band. The padded transform size is chosen from the map
 *   size and a band of max(W, H)/16 pixels, not from r, so r = 8 and r = 128
 *   run the same transforms (r beyond the band widens the padding).
 * - Fused column passes. The 2-D transform is done as 1-D row transforms of
 *   the h rows that hold data, then, for a few spectrum columns at a time,
 *   forward column transform, multiply, inverse column transform while the
 *   columns sit in cache, then 1-D inverse rows. The disk is symmetric, so
 *   its spectrum is real and the multiply is a scale.
 * - Reused buffers. The kernel spectrum, the clipped-disk count table and
 *   the spectrum planes are kept with the plan, so a repeat call (one per
 *   basis target in a build) touches no fresh pages: the cost does not
 *   depend on whether the kernel hands out transparent huge pages.
 *
 * Subtracting the map's mean first keeps E[X^2] - E[X]^2 from cancelling on
 * smooth regions with a large offset. The count of pixels in the clipped
 * disk is exact, from per-column prefix sums of the disk's row widths. */
#include "rig_internal.h"

#include <fftw3.h>
#include <math.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdlib.h>
#include <string.h>

int rig_default_radius(int width)
{
    int r = (int)lround((double)width / 64.0);
    return r < 1 ? 1 : r;
}

/* Spectrum columns handled together in the fused column pass: four complex
 * doubles are one 64-byte cache line of each row (measured at 2048²: 2 and
 * 4 equal, 8 +30 %, 16 +80 %). */
#define STATS_COL_BLOCK 4
/* Complex values per row are padded to a multiple of this, so every row
 * starts on the 64-byte alignment FFTW's SIMD code was planned for. */
#define STATS_ALIGN_CPLX 4

/* Smallest even m >= n of the form 2^a 3^b 5^c 7^d with b <= 3, c <= 2,
 * d <= 1: FFTW is fast on these; high powers of 3 and 5 are not (measured
 * per conv at 2048 rows: 2160 49 ms, 2240 54 ms, 2187 = 3^7 92 ms). */
static int stats_fft_size(int n)
{
    for (int m = n < 2 ? 2 : n;; m++) {
        if (m % 2) continue;
        int k = m, b = 0, c = 0, d = 0;
        while (k % 2 == 0) k /= 2;
        while (k % 3 == 0) { k /= 3; b++; }
        while (k % 5 == 0) { k /= 5; c++; }
        while (k % 7 == 0) { k /= 7; d++; }
        if (k == 1 && b <= 3 && c <= 2 && d <= 1) return m;
    }
}

/* The guard band: a disk up to this radius fits the padding chosen for the
 * map size, so radii up to max(W,H)/16 (the bench's 8..128 at 2048², the
 * default W/64 at any size) share one transform size. */
static int stats_guard_band(int w, int h)
{
    int s = w > h ? w : h;
    return (s + 15) / 16;
}

static void *stats_alloc(size_t bytes)
{
    if (bytes >= (4u << 20)) return rig__alloc_big(bytes);
    void *p = NULL;
    return posix_memalign(&p, 64, bytes ? bytes : 64) == 0 ? p : NULL;
}

/* FFTW's planner is not thread-safe; executing a plan on new arrays is. */
static pthread_mutex_t stats_fftw_lock = PTHREAD_MUTEX_INITIALIZER;

typedef struct stats_plan {
    int w, h, r;
    int P, Q;       /* padded transform sizes (columns, rows) */
    int C, Cs;      /* spectrum columns P/2+1, and the padded row stride */
    int Qs;         /* padded column length in the column pass */
    int dmax;
    double *kf;     /* real kernel spectrum, column-major: kf[c * Q + y] */
    double *span;   /* span[d * w + x]: exact clipped-disk prefix counts */
    fftw_plan row_fwd, row_inv, col_fwd, col_inv;
    fftw_complex *planes[2]; /* h × Cs spectrum planes, reused */
    int planes_busy;
    int refs;
} stats_plan;

static void stats_plan_free(stats_plan *p)
{
    if (!p) return;
    pthread_mutex_lock(&stats_fftw_lock);
    if (p->row_fwd) fftw_destroy_plan(p->row_fwd);
    if (p->row_inv) fftw_destroy_plan(p->row_inv);
    if (p->col_fwd) fftw_destroy_plan(p->col_fwd);
    if (p->col_inv) fftw_destroy_plan(p->col_inv);
    pthread_mutex_unlock(&stats_fftw_lock);
    free(p->kf);
    free(p->span);
    free(p->planes[0]);
    free(p->planes[1]);
    free(p);
}

/* The number of pixels in the clipped disk, exactly and in O(1) per pixel:
 * with hw(d) = floor(sqrt(r² - d²)) the half-width of the disk's row at
 * offset d, and L(x, a) the length of [x-a, x+a] clipped to [0, W-1],
 *     count(x, y) = Σ_{d = -min(r,y)}^{min(r,H-1-y)} L(x, hw(|d|))
 *                 = S(min(r, H-1-y), x) + S(min(r, y), x) - S(0, x)
 * where S(k, x) = Σ_{d=0}^{k} L(x, hw(d)), tabulated row by row. */
static int stats_span_table(stats_plan *p)
{
    int w = p->w, r = p->r, dmax = p->dmax;
    p->span = malloc(sizeof(double) * (size_t)(dmax + 1) * (size_t)w);
    if (!p->span) return RIG_ENOMEM;
    for (int d = 0; d <= dmax; d++) {
        long long q = (long long)r * r - (long long)d * d;
        int a = (int)floor(sqrt((double)q));
        while ((long long)(a + 1) * (a + 1) <= q) a++;
        while ((long long)a * a > q) a--;
        double *row = p->span + (size_t)d * w;
        const double *prev = d ? row - w : NULL;
        for (int x = 0; x < w; x++) {
            int lo = x - a < 0 ? 0 : x - a, hi = x + a > w - 1 ? w - 1 : x + a;
            row[x] = (prev ? prev[x] : 0.0) + (hi - lo + 1);
        }
    }
    return 0;
}

/* Gathers columns [c0, c0+nb) of an h-row plane into blk (column j at
 * blk + j*Qs), zero-padded to Q rows. */
static void stats_gather(const stats_plan *p, const fftw_complex *plane, int rows, int c0, int nb, fftw_complex *blk)
{
    for (int y = 0; y < rows; y++) {
        const fftw_complex *src = plane + (size_t)y * p->Cs + c0;
        for (int j = 0; j < nb; j++) {
            blk[(size_t)j * p->Qs + y][0] = src[j][0];
            blk[(size_t)j * p->Qs + y][1] = src[j][1];
        }
    }
    for (int j = 0; j < nb; j++)
        memset(blk + (size_t)j * p->Qs + rows, 0, sizeof(fftw_complex) * (size_t)(p->Q - rows));
}

/* The kernel's spectrum: the disk, wrapped onto the Q×P torus (entries add
 * where a small torus folds it; offsets that fold never meet a pair of
 * in-map pixels, since P >= w + r and Q >= h + r), transformed by the same
 * row and column passes. Only the rows the disk touches are transformed and
 * gathered. Imaginary parts vanish by symmetry. */
static int stats_kernel_spectrum(stats_plan *p)
{
    int P = p->P, Q = p->Q, C = p->C, Cs = p->Cs, r = p->r;
    int nrows = 2 * r + 1 < Q ? 2 * r + 1 : Q;
    int rc = 0;
    fftw_complex *rows = stats_alloc(sizeof(fftw_complex) * (size_t)nrows * Cs);
    int *row_of = malloc(sizeof(int) * (size_t)nrows); /* torus row of each slot */
    double *line = stats_alloc(sizeof(double) * (size_t)P);
    fftw_complex *blk = stats_alloc(sizeof(fftw_complex) * (size_t)p->Qs);
    p->kf = malloc(sizeof(double) * (size_t)C * Q);
    if (!rows || !row_of || !line || !blk || !p->kf) { rc = RIG_ENOMEM; goto done; }
    long long r2 = (long long)r * r;
    int slot = 0;
    for (int yi = 0; yi < Q && slot < nrows; yi++) {
        int any = 0;
        memset(line, 0, sizeof(double) * (size_t)P);
        for (int dy = -r; dy <= r; dy++) {
            if (((dy % Q) + Q) % Q != yi) continue;
            long long q = r2 - (long long)dy * dy;
            int a = (int)floor(sqrt((double)q));
            while ((long long)(a + 1) * (a + 1) <= q) a++;
            while ((long long)a * a > q) a--;
            for (int dx = -a; dx <= a; dx++) line[((dx % P) + P) % P] += 1.0;
            any = 1;
        }
        if (!any) continue;
        row_of[slot] = yi;
        fftw_execute_dft_r2c(p->row_fwd, line, rows + (size_t)slot * Cs);
        slot++;
    }
    for (int c = 0; c < C; c++) {
        memset(blk, 0, sizeof(fftw_complex) * (size_t)Q);
        for (int k = 0; k < slot; k++) {
            blk[row_of[k]][0] = rows[(size_t)k * Cs + c][0];
            blk[row_of[k]][1] = rows[(size_t)k * Cs + c][1];
        }
        fftw_execute_dft(p->col_fwd, blk, blk);
        double *out = p->kf + (size_t)c * Q;
        for (int y = 0; y < Q; y++) out[y] = blk[y][0];
    }
done:
    free(rows);
    free(row_of);
    free(line);
    free(blk);
    return rc;
}

static int stats_plan_create(int w, int h, int r, stats_plan **out)
{
    *out = NULL;
    stats_plan *p = calloc(1, sizeof *p);
    if (!p) return RIG_ENOMEM;
    int band = stats_guard_band(w, h);
    int g = r > band ? r : band;
    p->w = w;
    p->h = h;
    p->r = r;
    p->refs = 1;
    p->P = stats_fft_size(w + g);
    p->Q = stats_fft_size(h + g);
    p->C = p->P / 2 + 1;
    p->Cs = (p->C + STATS_ALIGN_CPLX - 1) / STATS_ALIGN_CPLX * STATS_ALIGN_CPLX;
    p->Qs = (p->Q + STATS_ALIGN_CPLX - 1) / STATS_ALIGN_CPLX * STATS_ALIGN_CPLX;
    p->dmax = r < h - 1 ? r : h - 1;

    /* Plans are made on scratch arrays of the alignment every later array
     * has (64 bytes); FFTW_ESTIMATE does not touch them. */
    int rc = 0;
    double *line = stats_alloc(sizeof(double) * (size_t)p->P);
    fftw_complex *spec = stats_alloc(sizeof(fftw_complex) * (size_t)(p->Cs > p->Qs ? p->Cs : p->Qs));
    if (!line || !spec) rc = RIG_ENOMEM;
    if (rc == 0) {
        pthread_mutex_lock(&stats_fftw_lock);
        p->row_fwd = fftw_plan_dft_r2c_1d(p->P, line, spec, FFTW_ESTIMATE);
        p->row_inv = fftw_plan_dft_c2r_1d(p->P, spec, line, FFTW_ESTIMATE | FFTW_DESTROY_INPUT);
        p->col_fwd = fftw_plan_dft_1d(p->Q, spec, spec, FFTW_FORWARD, FFTW_ESTIMATE);
        p->col_inv = fftw_plan_dft_1d(p->Q, spec, spec, FFTW_BACKWARD, FFTW_ESTIMATE);
        pthread_mutex_unlock(&stats_fftw_lock);
        if (!p->row_fwd || !p->row_inv || !p->col_fwd || !p->col_inv) rc = RIG_EINTERNAL;
    }
    free(line);
    free(spec);
    if (rc == 0) rc = stats_span_table(p);
    if (rc == 0) rc = stats_kernel_spectrum(p);
    if (rc < 0) {
        stats_plan_free(p);
        return rc;
    }
    *out = p;
    return 0;
}

/* One plan is kept (keyed by w, h, r): building a subject asks for the same
 * one for the neutral and every target. It holds ~95 MB at 2048² (kernel
 * spectrum 20 MB, two spectrum planes 74 MB); rig_local_stats_trim drops it. */
static pthread_mutex_t stats_cache_lock = PTHREAD_MUTEX_INITIALIZER;
static stats_plan *stats_cached;

static void stats_plan_release(stats_plan *p)
{
    if (!p) return;
    pthread_mutex_lock(&stats_cache_lock);
    int last = --p->refs == 0;
    pthread_mutex_unlock(&stats_cache_lock);
    if (last) stats_plan_free(p);
}

static int stats_plan_get(int w, int h, int r, stats_plan **out)
{
    *out = NULL;
    pthread_mutex_lock(&stats_cache_lock);
    if (stats_cached && stats_cached->w == w && stats_cached->h == h && stats_cached->r == r) {
        stats_cached->refs++;
        *out = stats_cached;
        pthread_mutex_unlock(&stats_cache_lock);
        return 0;
    }
    pthread_mutex_unlock(&stats_cache_lock);
    stats_plan *p = NULL;
    int rc = stats_plan_create(w, h, r, &p);
    if (rc < 0) return rc;
    pthread_mutex_lock(&stats_cache_lock);
    stats_plan *old = stats_cached;
    p->refs = 2; /* the caller's and the cache's */
    stats_cached = p;
    int drop = old && --old->refs == 0;
    pthread_mutex_unlock(&stats_cache_lock);
    if (drop) stats_plan_free(old);
    *out = p;
    return 0;
}

void rig_local_stats_trim(void)
{
    pthread_mutex_lock(&stats_cache_lock);
    stats_plan *old = stats_cached;
    stats_cached = NULL;
    int drop = old && --old->refs == 0;
    pthread_mutex_unlock(&stats_cache_lock);
    if (drop) stats_plan_free(old);
}

/* The spectrum planes: the plan's own when free, else a private pair. */
static int stats_planes_take(stats_plan *p, int nsum, fftw_complex *planes[2], int *owned)
{
    size_t bytes = sizeof(fftw_complex) * (size_t)p->h * p->Cs;
    *owned = 0;
    pthread_mutex_lock(&stats_cache_lock);
    if (!p->planes_busy) {
        p->planes_busy = 1;
        *owned = 1;
    }
    pthread_mutex_unlock(&stats_cache_lock);
    for (int s = 0; s < 2; s++) {
        if (*owned) {
            if (s < nsum && !p->planes[s] && !(p->planes[s] = stats_alloc(bytes))) return RIG_ENOMEM;
            planes[s] = p->planes[s];
        } else {
            planes[s] = s < nsum ? stats_alloc(bytes) : NULL;
            if (s < nsum && !planes[s]) return RIG_ENOMEM;
        }
    }
    return 0;
}

static void stats_planes_give(stats_plan *p, fftw_complex *planes[2], int owned)
{
    if (owned) {
        pthread_mutex_lock(&stats_cache_lock);
        p->planes_busy = 0;
        pthread_mutex_unlock(&stats_cache_lock);
    } else {
        free(planes[0]);
        free(planes[1]);
    }
}

typedef struct stats_job {
    const stats_plan *p;
    const float *map;
    double ref;
    int nsum;            /* 1: mean only; 2: mean and sigma */
    fftw_complex *plane[2];
    float *mu, *sigma;
    atomic_int failed;
} stats_job;

/* Pass 1: forward row transforms of (M - ref) and (M - ref)^2. */
static void stats_rows_forward(void *ctx, int begin, int end)
{
    stats_job *j = ctx;
    const stats_plan *p = j->p;
    double *line = stats_alloc(sizeof(double) * (size_t)p->P);
    if (!line) { atomic_store(&j->failed, 1); return; }
    memset(line, 0, sizeof(double) * (size_t)p->P);
    for (int i = begin; i < end; i++) {
        int s = i / p->h, y = i % p->h;
        const float *src = j->map + (size_t)y * p->w;
        for (int x = 0; x < p->w; x++) {
            double a = (double)src[x] - j->ref;
            line[x] = s ? a * a : a;
        }
        fftw_execute_dft_r2c(p->row_fwd, line, j->plane[s] + (size_t)y * p->Cs);
    }
    free(line);
}

/* Pass 2: per block of spectrum columns, forward column transform, scale
 * by the kernel's real spectrum, inverse column transform, in cache. */
static void stats_columns(void *ctx, int begin, int end)
{
    stats_job *j = ctx;
    const stats_plan *p = j->p;
    int nblk = (p->C + STATS_COL_BLOCK - 1) / STATS_COL_BLOCK;
    fftw_complex *blk = stats_alloc(sizeof(fftw_complex) * (size_t)p->Qs * STATS_COL_BLOCK);
    if (!blk) { atomic_store(&j->failed, 1); return; }
    for (int i = begin; i < end; i++) {
        int s = i / nblk, c0 = (i % nblk) * STATS_COL_BLOCK;
        int nb = p->C - c0 < STATS_COL_BLOCK ? p->C - c0 : STATS_COL_BLOCK;
        stats_gather(p, j->plane[s], p->h, c0, nb, blk);
        for (int k = 0; k < nb; k++) {
            fftw_complex *col = blk + (size_t)k * p->Qs;
            const double *kf = p->kf + (size_t)(c0 + k) * p->Q;
            fftw_execute_dft(p->col_fwd, col, col);
            for (int y = 0; y < p->Q; y++) {
                col[y][0] *= kf[y];
                col[y][1] *= kf[y];
            }
            fftw_execute_dft(p->col_inv, col, col);
        }
        for (int y = 0; y < p->h; y++) {
            fftw_complex *dst = j->plane[s] + (size_t)y * p->Cs + c0;
            for (int k = 0; k < nb; k++) {
                dst[k][0] = blk[(size_t)k * p->Qs + y][0];
                dst[k][1] = blk[(size_t)k * p->Qs + y][1];
            }
        }
    }
    free(blk);
}

/* Pass 3: inverse row transforms, then mean and deviation per pixel. */
static void stats_rows_finish(void *ctx, int begin, int end)
{
    stats_job *j = ctx;
    const stats_plan *p = j->p;
    double *sa = stats_alloc(sizeof(double) * (size_t)p->P * 2);
    if (!sa) { atomic_store(&j->failed, 1); return; }
    double *sb = sa + p->P;
    const double scale = 1.0 / ((double)p->P * (double)p->Q);
    for (int y = begin; y < end; y++) {
        int up = y < p->dmax ? y : p->dmax, down = p->h - 1 - y < p->dmax ? p->h - 1 - y : p->dmax;
        const double *s_up = p->span + (size_t)up * p->w, *s_down = p->span + (size_t)down * p->w;
        const double *s_0 = p->span;
        fftw_execute_dft_c2r(p->row_inv, j->plane[0] + (size_t)y * p->Cs, sa);
        if (j->nsum > 1) fftw_execute_dft_c2r(p->row_inv, j->plane[1] + (size_t)y * p->Cs, sb);
        for (int x = 0; x < p->w; x++) {
            double c = s_up[x] + s_down[x] - s_0[x];
            double m = sa[x] * scale / c;
            size_t i = (size_t)y * p->w + x;
            if (j->mu) j->mu[i] = (float)(j->ref + m);
            if (j->sigma) {
                double v = sb[x] * scale / c - m * m;
                j->sigma[i] = (float)sqrt(v > 0 ? v : 0);
            }
        }
    }
    free(sa);
}

int rig_local_stats(const float *map, int width, int height, int radius, rig_pool *pool,
                    float *mu, float *sigma, rig_error *err)
{
    size_t n;
    if (rig_size_check(width, height, 1, sizeof(double), &n) < 0)
        return rig_error_set(err, RIG_EINVAL, "local statistics: bad map size %dx%d", width, height);
    if (radius < 1)
        return rig_error_set(err, RIG_EINVAL, "local statistics: radius %d must be at least 1", radius);
    n /= sizeof(double);
    /* A disk larger than the map's diagonal covers it from every pixel; clamp
     * r there so padding stays bounded. The clipped disk is unchanged. */
    long long diag = (long long)ceil(sqrt((double)width * width + (double)height * height));
    int r = radius > diag ? (int)diag : radius;
    if (!mu && !sigma) return 0;

    double ref = 0.0;
    for (size_t i = 0; i < n; i++) ref += map[i];
    ref /= (double)n;

    stats_plan *plan = NULL;
    int rc = stats_plan_get(width, height, r, &plan);
    if (rc < 0)
        return rig_error_set(err, rc, "local statistics: %s for the %dx%d, r=%d transform",
                             rc == RIG_ENOMEM ? "out of memory" : "no FFT plan", width, height, r);
    stats_job j = { .p = plan, .map = map, .ref = ref, .nsum = sigma ? 2 : 1, .mu = mu, .sigma = sigma };
    atomic_init(&j.failed, 0);
    int owned = 0;
    if ((rc = stats_planes_take(plan, j.nsum, j.plane, &owned)) < 0) {
        rc = rig_error_set(err, RIG_ENOMEM, "local statistics: out of memory for %dx%d", width, height);
        goto done;
    }
    int nblk = (plan->C + STATS_COL_BLOCK - 1) / STATS_COL_BLOCK;
    rig_pool_run(pool, j.nsum * height, 16, stats_rows_forward, &j);
    if (!atomic_load(&j.failed)) rig_pool_run(pool, j.nsum * nblk, 4, stats_columns, &j);
    if (!atomic_load(&j.failed)) rig_pool_run(pool, height, 16, stats_rows_finish, &j);
    if (atomic_load(&j.failed))
        rc = rig_error_set(err, RIG_ENOMEM, "local statistics: out of memory for %dx%d", width, height);
done:
    stats_planes_give(plan, j.plane, owned);
    stats_plan_release(plan);
    return rc;
}
