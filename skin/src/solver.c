/* Reflectance of the two-layer skin slab by adding-doubling.
 *
 * Why a transport solver: diffusion misses Monte Carlo by several ΔE2000
 * under a pigmented epidermis (low albedo, 0.25 mm thin), see SKIN.md.
 *
 * Discretisation. Directions inside the tissue are cosines μ in (0, 1] per
 * hemisphere: Gauss-Legendre nodes on [0, μc] and on [μc, 1], split at the
 * critical angle μc = sqrt(1 - 1/n²) where the surface's reflectance jumps
 * to total internal reflection, plus one extra node μ = 1 with zero weight
 * that carries the unscattered collimated beam (nothing scatters into it,
 * so it is exactly the refracted incident beam). Unknowns are fluxes per
 * direction bin, so a layer is a pair of flux matrices R, T (column j:
 * incident bin, row i: outgoing bin) and adding is plain matrix algebra.
 *
 * Phase function: Henyey-Greenstein g = 0.9 (μs = μs'/(1-g)), made
 * tractable by delta-M: the forward peak f = g^M goes into the unscattered
 * beam, the rest is a Legendre series of M terms, azimuthally averaged
 * (only the m = 0 Fourier term matters for a normal beam and total flux),
 * with each column renormalised so scattering conserves energy exactly.
 *
 * Thin-layer start: the diamond-difference (second-order) initialisation,
 * then doubling to the layer's optical depth; the dermis doubles until its
 * transmission is negligible (semi-infinite). */
#include "skin_internal.h"

#include <math.h>
#include <pthread.h>
#include <string.h>

#define N_MAX SKIN__AD_MAXN
/* Largest optical depth of the first thin layer. Measured: 1e-3 and 1e-4
 * agree to 2e-6 in R (SKIN.md), 1/16 of μmin keeps the small-angle bins
 * accurate too. */
#ifndef AD_DTAU_MAX
#define AD_DTAU_MAX 2e-3
#endif
/* The semi-infinite dermis doubles until no column transmits more than this. */
#define AD_SEMI_EPS 1e-11

typedef struct quad {
    int n, nhalf, nleg;
    double mu[N_MAX], w[N_MAX];
    double fres[N_MAX]; /* internal reflectance of the surface for bin i */
    double rspec;       /* external normal-incidence reflectance */
    double f;           /* delta-M truncated fraction */
    double pdd[N_MAX * N_MAX], pud[N_MAX * N_MAX];
} quad;

static void gauss_legendre(int m, double a, double b, double *x, double *w)
{
    for (int i = 0; i < m; i++) {
        double z = cos(M_PI * (i + 0.75) / (m + 0.5)), pp = 0;
        for (int it = 0; it < 100; it++) {
            double p1 = 1, p2 = 0;
            for (int j = 1; j <= m; j++) {
                double p3 = p2;
                p2 = p1;
                p1 = ((2.0 * j - 1) * z * p2 - (j - 1.0) * p3) / j;
            }
            pp = m * (z * p1 - p2) / (z * z - 1);
            double dz = p1 / pp;
            z -= dz;
            if (fabs(dz) < 1e-15) break;
        }
        x[i] = a + (b - a) * (1 - z) / 2; /* ascending */
        w[i] = (b - a) / ((1 - z * z) * pp * pp);
    }
}

static double fresnel_inside(double n, double mui)
{
    double si2 = 1 - mui * mui, st2 = n * n * si2;
    if (st2 >= 1) return 1.0;
    double mut = sqrt(1 - st2);
    double rs = (n * mui - mut) / (n * mui + mut), rp = (n * mut - mui) / (n * mut + mui);
    return 0.5 * (rs * rs + rp * rp);
}

static void legendre_all(int nleg, double x, double *p)
{
    p[0] = 1;
    if (nleg > 1) p[1] = x;
    for (int k = 2; k < nleg; k++) p[k] = ((2.0 * k - 1) * x * p[k - 1] - (k - 1.0) * p[k - 2]) / k;
}

static void quad_init(quad *q, int nhalf)
{
    memset(q, 0, sizeof *q);
    const double n = SKIN_INDEX, g = SKIN_G;
    double muc = sqrt(1 - 1 / (n * n));
    q->nhalf = nhalf;
    q->n = 1 + 2 * nhalf;
    q->mu[0] = 1.0;
    q->w[0] = 0.0;
    gauss_legendre(nhalf, 0, muc, q->mu + 1, q->w + 1);
    gauss_legendre(nhalf, muc, 1, q->mu + 1 + nhalf, q->w + 1 + nhalf);
    for (int i = 0; i < q->n; i++) q->fres[i] = fresnel_inside(n, q->mu[i]);
    q->rspec = (n - 1) * (n - 1) / ((n + 1) * (n + 1));
    /* As many Legendre terms as quadrature directions over the sphere. */
    int nleg = 2 * (q->n - 1);
    q->nleg = nleg;
    q->f = pow(g, nleg);
    double chi[4 * SKIN__AD_MAXHALF + 2], pi[N_MAX][4 * SKIN__AD_MAXHALF + 2];
    for (int k = 0; k < nleg; k++) chi[k] = (2 * k + 1) * (pow(g, k) - q->f) / (1 - q->f);
    for (int i = 0; i < q->n; i++) legendre_all(nleg, q->mu[i], pi[i]);
    for (int j = 0; j < q->n; j++) {
        double s = 0;
        for (int i = 0; i < q->n; i++) {
            double hd = 0, hu = 0;
            for (int k = 0; k < nleg; k++) {
                double t = chi[k] * pi[i][k] * pi[j][k];
                hd += t;
                hu += (k & 1) ? -t : t;
            }
            /* Truncated series can dip below zero far from the peak; a
             * negative probability would break positivity of R and T. */
            q->pdd[i * q->n + j] = 0.5 * q->w[i] * (hd > 0 ? hd : 0);
            q->pud[i * q->n + j] = 0.5 * q->w[i] * (hu > 0 ? hu : 0);
            s += q->pdd[i * q->n + j] + q->pud[i * q->n + j];
        }
        for (int i = 0; i < q->n; i++) {
            q->pdd[i * q->n + j] /= s;
            q->pud[i * q->n + j] /= s;
        }
    }
}

static quad quads[SKIN__AD_MAXHALF + 1];
static pthread_once_t quads_once = PTHREAD_ONCE_INIT;

static void quads_init(void)
{
    for (int h = 1; h <= SKIN__AD_MAXHALF; h++) quad_init(&quads[h], h);
}

static const quad *get_quad(int nhalf)
{
    if (nhalf == 0) nhalf = SKIN__AD_DEFAULT_HALF;
    if (nhalf < 1 || nhalf > SKIN__AD_MAXHALF) return NULL;
    pthread_once(&quads_once, quads_init);
    return &quads[nhalf];
}

/* ---- small dense linear algebra (n <= N_MAX, row-major) ---- */

static void mat_mul(int n, const double *a, const double *b, double *c)
{
    for (int i = 0; i < n; i++) {
        double *ci = c + i * n;
        for (int j = 0; j < n; j++) ci[j] = 0;
        for (int k = 0; k < n; k++) {
            double aik = a[i * n + k];
            if (aik == 0) continue;
            const double *bk = b + k * n;
            for (int j = 0; j < n; j++) ci[j] += aik * bk[j];
        }
    }
}

/* Solves A X = B for X (n×m, stored with row stride m) in place of B; A is
 * destroyed. Partial pivoting; the matrices here are diagonally dominant
 * M-matrix-like (I minus a sub-stochastic product), so this is stable. */
static int solve(int n, double *a, double *b, int m)
{
    for (int c = 0; c < n; c++) {
        int p = c;
        for (int r = c + 1; r < n; r++)
            if (fabs(a[r * n + c]) > fabs(a[p * n + c])) p = r;
        if (a[p * n + c] == 0) return -1;
        if (p != c) {
            for (int k = 0; k < n; k++) { double t = a[c * n + k]; a[c * n + k] = a[p * n + k]; a[p * n + k] = t; }
            for (int k = 0; k < m; k++) { double t = b[c * m + k]; b[c * m + k] = b[p * m + k]; b[p * m + k] = t; }
        }
        double inv = 1.0 / a[c * n + c];
        for (int r = c + 1; r < n; r++) {
            double f = a[r * n + c] * inv;
            if (f == 0) continue;
            for (int k = c; k < n; k++) a[r * n + k] -= f * a[c * n + k];
            for (int k = 0; k < m; k++) b[r * m + k] -= f * b[c * m + k];
        }
    }
    for (int c = n - 1; c >= 0; c--) {
        double inv = 1.0 / a[c * n + c];
        for (int k = 0; k < m; k++) {
            double s = b[c * m + k];
            for (int j = c + 1; j < n; j++) s -= a[c * n + j] * b[j * m + k];
            b[c * m + k] = s * inv;
        }
    }
    return 0;
}

/* ---- layers ---- */

/* Diamond-difference thin layer of optical depth d and albedo a. */
static void thin_layer(const quad *q, double d, double a, double *R, double *T)
{
    int n = q->n, nn = n * n;
    double A[N_MAX * N_MAX], B[N_MAX * N_MAX], AiB[N_MAX * N_MAX], BAiB[N_MAX * N_MAX], tmp[N_MAX * N_MAX];
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            double inv = 1.0 / q->mu[j];
            double alpha = (i == j ? inv : 0) - a * q->pdd[i * n + j] * inv;
            A[i * n + j] = (i == j) + 0.5 * d * alpha;
            B[i * n + j] = 0.5 * d * a * q->pud[i * n + j] * inv;
        }
    memcpy(tmp, A, sizeof(double) * nn);
    memcpy(AiB, B, sizeof(double) * nn);
    solve(n, tmp, AiB, n);
    mat_mul(n, B, AiB, BAiB);
    /* L = A - B A^-1 B, rhs = C + B A^-1 B with C = 2I - A. */
    for (int k = 0; k < nn; k++) {
        tmp[k] = A[k] - BAiB[k];
        T[k] = (k % (n + 1) == 0 ? 2.0 : 0.0) - A[k] + BAiB[k];
    }
    solve(n, tmp, T, n);
    mat_mul(n, AiB, T, R);
    for (int k = 0; k < nn; k++) R[k] += AiB[k];
}

/* One doubling step of a homogeneous (top-bottom symmetric) layer. */
static void double_layer(int n, double *R, double *T)
{
    int nn = n * n;
    double K[N_MAX * N_MAX], RHS[N_MAX * 2 * N_MAX], RT[N_MAX * N_MAX], X[N_MAX * N_MAX] = { 0 };
    mat_mul(n, R, R, K);
    for (int k = 0; k < nn; k++) K[k] = (k % (n + 1) == 0) - K[k];
    mat_mul(n, R, T, RT);
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            RHS[i * 2 * n + j] = T[i * n + j];
            RHS[i * 2 * n + n + j] = RT[i * n + j];
        }
    solve(n, K, RHS, 2 * n);
    /* T2 = T (I-RR)^-1 T, R2 = R + T (I-RR)^-1 R T. */
    double Tn[N_MAX * N_MAX];
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) X[i * n + j] = RHS[i * 2 * n + j];
    mat_mul(n, T, X, Tn);
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) X[i * n + j] = RHS[i * 2 * n + n + j];
    mat_mul(n, T, X, RT);
    for (int k = 0; k < nn; k++) {
        R[k] += RT[k];
        T[k] = Tn[k];
    }
}

/* Delta-M scaled optical depth per mm and albedo. */
static void scaled(const quad *q, double mua, double musp, double *sigt, double *a)
{
    double mus = musp / (1 - SKIN_G) * (1 - q->f);
    *sigt = mua + mus;
    *a = *sigt > 0 ? mus / *sigt : 0;
}

static void finite_layer(const quad *q, double mua, double musp, double thick, double *R, double *T)
{
    double sigt, a;
    scaled(q, mua, musp, &sigt, &a);
    double tau = sigt * thick;
    int k = 0;
    double d = tau;
    while (d > AD_DTAU_MAX && k < 60) {
        d *= 0.5;
        k++;
    }
    thin_layer(q, d, a, R, T);
    for (int i = 0; i < k; i++) double_layer(q->n, R, T);
}

int skin__ad_semi_infinite(int nhalf, double mua, double musp, double *rd)
{
    const quad *q = get_quad(nhalf);
    if (!q || !(mua >= 0) || !(musp > 0) || !isfinite(mua) || !isfinite(musp)) return RIG_EINVAL;
    double sigt, a, T[N_MAX * N_MAX];
    scaled(q, mua, musp, &sigt, &a);
    thin_layer(q, AD_DTAU_MAX, a, rd, T);
    for (int it = 0; it < 80; it++) {
        double maxcol = 0;
        for (int j = 0; j < q->n; j++) {
            double s = 0;
            for (int i = 0; i < q->n; i++) s += T[i * q->n + j];
            if (s > maxcol) maxcol = s;
        }
        if (maxcol < AD_SEMI_EPS) break;
        double_layer(q->n, rd, T);
    }
    return q->n;
}

int skin__ad_top_build(int nhalf, double mua, double musp, double thick, skin__ad_top *top)
{
    memset(top, 0, sizeof *top);
    const quad *q = get_quad(nhalf);
    if (!q || !(mua >= 0) || !(musp > 0) || !(thick > 0) || !isfinite(mua) || !isfinite(musp))
        return RIG_EINVAL;
    int n = q->n, nn = n * n;
    top->n = n;
    double R[N_MAX * N_MAX], T[N_MAX * N_MAX], K[N_MAX * N_MAX], Z[N_MAX * (N_MAX + 1)];
    finite_layer(q, mua, musp, thick, R, T);
    double x0 = 1 - q->rspec; /* refracted share of the normal beam */
    /* Z = (I - R F)^-1 [R x | T], F = diag(fres) reflects upward flux down. */
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) K[i * n + j] = (i == j) - R[i * n + j] * q->fres[j];
    for (int i = 0; i < n; i++) {
        Z[i * (n + 1)] = R[i * n] * x0;
        for (int j = 0; j < n; j++) Z[i * (n + 1) + 1 + j] = T[i * n + j];
    }
    if (solve(n, K, Z, n + 1) < 0) return RIG_EINTERNAL;
    double down[N_MAX];
    for (int i = 0; i < n; i++) {
        double u = Z[i * (n + 1)];
        top->r0 += (1 - q->fres[i]) * u;
        down[i] = (i == 0 ? x0 : 0) + q->fres[i] * u;
    }
    for (int i = 0; i < n; i++) {
        double s = 0;
        for (int j = 0; j < n; j++) s += T[i * n + j] * down[j];
        top->tdn[i] = s;
    }
    for (int j = 0; j < n; j++) {
        double s = 0;
        for (int i = 0; i < n; i++) s += (1 - q->fres[i]) * Z[i * (n + 1) + 1 + j];
        top->tup[j] = s;
    }
    /* rb = R + T F Z_T */
    double TF[N_MAX * N_MAX] = { 0 }, ZT[N_MAX * N_MAX] = { 0 };
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            TF[i * n + j] = T[i * n + j] * q->fres[j];
            ZT[i * n + j] = Z[i * (n + 1) + 1 + j];
        }
    mat_mul(n, TF, ZT, top->rb);
    for (int k = 0; k < nn; k++) top->rb[k] += R[k];
    return n;
}

double skin__ad_combine(const skin__ad_top *top, const double *rd)
{
    int n = top->n;
    double K[N_MAX * N_MAX], y[N_MAX];
    /* y = (I - Rd Rb)^-1 Rd tdn: upward flux at the epidermis base. */
    mat_mul(n, rd, top->rb, K);
    for (int k = 0; k < n * n; k++) K[k] = (k % (n + 1) == 0) - K[k];
    for (int i = 0; i < n; i++) {
        double s = 0;
        for (int j = 0; j < n; j++) s += rd[i * n + j] * top->tdn[j];
        y[i] = s;
    }
    if (solve(n, K, y, 1) < 0) return NAN;
    double r = top->r0;
    for (int i = 0; i < n; i++) r += top->tup[i] * y[i];
    return r;
}

static int optics_ok(const skin_optics *o)
{
    return o && isfinite(o->mua_epi) && isfinite(o->mua_derm) && isfinite(o->musp_epi) &&
           isfinite(o->musp_derm) && o->mua_epi >= 0 && o->mua_derm >= 0 && o->musp_epi > 0 &&
           o->musp_derm > 0;
}

double skin_slab_reflectance(const skin_optics *o, int nhalf)
{
    if (!optics_ok(o)) return NAN;
    skin__ad_top top;
    double rd[N_MAX * N_MAX];
    if (skin__ad_top_build(nhalf, o->mua_epi, o->musp_epi, SKIN_EPI_MM, &top) < 0) return NAN;
    if (skin__ad_semi_infinite(nhalf, o->mua_derm, o->musp_derm, rd) < 0) return NAN;
    return skin__ad_combine(&top, rd);
}

/* ---- diffusion, for comparison (SKIN_MODEL.md section 7) ---- */

static void multipole(double mua, double musp, double d, double a0, double ad, double *R, double *T)
{
    double sigt = mua + musp, alpha = musp / sigt, D = 1 / (3 * sigt);
    double str = sqrt(3 * mua * sigt), zr = 1 / sigt, zb0 = 2 * a0 * D, zbd = 2 * ad * D;
    double r = 0, t = 0;
    for (int i = -20; i <= 20; i++) {
        double l = 2.0 * i * (d + zb0 + zbd);
        double zri = l + zr, zvi = l - zr - 2 * zb0;
        r += (zri >= 0 ? 1 : -1) * exp(-str * fabs(zri)) - (zvi >= 0 ? 1 : -1) * exp(-str * fabs(zvi));
        double tr = d - zri, tv = d - zvi;
        t += (tr >= 0 ? 1 : -1) * exp(-str * fabs(tr)) - (tv >= 0 ? 1 : -1) * exp(-str * fabs(tv));
    }
    *R = 0.5 * alpha * r;
    *T = 0.5 * alpha * t;
}

double skin_slab_reflectance_diffusion(const skin_optics *o)
{
    if (!optics_ok(o)) return NAN;
    const double n = SKIN_INDEX;
    double fdr = -1.4399 / (n * n) + 0.7099 / n + 0.6681 + 0.0636 * n, A = (1 + fdr) / (1 - fdr);
    double r1p, t1p, r1m, t1m;
    multipole(o->mua_epi, o->musp_epi, SKIN_EPI_MM, A, 1, &r1p, &t1p);
    multipole(o->mua_epi, o->musp_epi, SKIN_EPI_MM, 1, A, &r1m, &t1m);
    double sigt = o->mua_derm + o->musp_derm, ap = o->musp_derm / sigt, s = sqrt(3 * (1 - ap));
    double r2 = 0.5 * ap * (1 + exp(-(4.0 / 3.0) * 1.0 * s)) * exp(-s);
    double rs = (n - 1) * (n - 1) / ((n + 1) * (n + 1));
    return (1 - rs) * (r1p + t1p * t1m * r2 / (1 - r1m * r2));
}
