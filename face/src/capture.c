/* The geometric half of `blush capture`: a camera and an expression fitted
 * to 68 image landmarks, the photo projected into the face primitive's UV
 * tile with visibility and view-angle weights, spherical-harmonic shading
 * divided out, and the holes filled. Plain C (no OpenCV, no dlib) so that
 * blushd can call it once a SET_STATE may come from a photo. */
#include "face_internal.h"

#include <float.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

/* The shapes the landmark fit solves for: what 68 landmarks can see (jaw,
 * brows, lids, mouth corners and lips, and the cheek squint that lifts the
 * lower lids), which covers the action units of the curve -> emotion
 * table. Cheek puff, nose and gaze do not move a Multi-PIE landmark enough
 * to be told apart from pose. */
static const char *const fit_shape_names[] = {
    "jawOpen",        "jawLeft",         "jawRight",         "browDown_L",      "browDown_R",
    "browInnerUp_L",  "browInnerUp_R",   "browOuterUp_L",    "browOuterUp_R",   "mouthSmile_L",
    "mouthSmile_R",   "mouthFrown_L",    "mouthFrown_R",     "mouthStretch_L",  "mouthStretch_R",
    "mouthPucker",    "mouthFunnel",     "mouthUpperUp_L",   "mouthUpperUp_R",  "mouthLowerDown_L",
    "mouthLowerDown_R", "eyeBlink_L",    "eyeBlink_R",       "eyeSquint_L",     "eyeSquint_R",
    "eyeWide_L",      "eyeWide_R",       "cheekSquint_L",    "cheekSquint_R",   "mouthPress_L",
    "mouthPress_R",
};
#define NFIT_NAMES ((int)(sizeof fit_shape_names / sizeof fit_shape_names[0]))

double face_camera_project(const face_camera *c, const float p[3], double *x, double *y)
{
    double X = c->R[0] * p[0] + c->R[1] * p[1] + c->R[2] * p[2] + c->t[0];
    double Y = c->R[3] * p[0] + c->R[4] * p[1] + c->R[5] * p[2] + c->t[1];
    double Z = c->R[6] * p[0] + c->R[7] * p[1] + c->R[8] * p[2] + c->t[2];
    if (Z > 1e-9) {
        *x = c->cx + c->f * X / Z;
        *y = c->cy + c->f * Y / Z;
    } else {
        *x = *y = NAN;
    }
    return Z;
}

void face_camera_pose_deg(const face_camera *c, double *yaw, double *pitch, double *roll)
{
    /* A frontal camera is R = diag(1, -1, -1) (mesh +Y up and +Z forward,
     * camera y down and z away). The head's own rotation is F·R with F that
     * flip; decomposed as Ry(yaw)·Rx(pitch)·Rz(roll). A camera moved to the
     * subject's left is the head turned to its right: the sign is flipped
     * so that yaw reads as `blush render --yaw`. */
    double H[9];
    for (int j = 0; j < 3; j++) {
        H[j] = c->R[j];
        H[3 + j] = -c->R[3 + j];
        H[6 + j] = -c->R[6 + j];
    }
    double sp = -H[5];
    sp = sp > 1 ? 1 : sp < -1 ? -1 : sp;
    const double d = 180.0 / M_PI;
    *pitch = -asin(sp) * d;
    *yaw = -atan2(H[2], H[8]) * d;
    *roll = atan2(H[3], H[4]) * d;
}

/* ---- the landmark fit ---- */

static void rodrigues(const double w[3], double R[9])
{
    double th = sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]);
    if (th < 1e-12) {
        static const double I[9] = { 1, 0, 0, 0, 1, 0, 0, 0, 1 };
        memcpy(R, I, sizeof I);
        return;
    }
    double k[3] = { w[0] / th, w[1] / th, w[2] / th }, c = cos(th), s = sin(th), v = 1 - c;
    R[0] = c + k[0] * k[0] * v;
    R[1] = k[0] * k[1] * v - k[2] * s;
    R[2] = k[0] * k[2] * v + k[1] * s;
    R[3] = k[1] * k[0] * v + k[2] * s;
    R[4] = c + k[1] * k[1] * v;
    R[5] = k[1] * k[2] * v - k[0] * s;
    R[6] = k[2] * k[0] * v - k[1] * s;
    R[7] = k[2] * k[1] * v + k[0] * s;
    R[8] = c + k[2] * k[2] * v;
}

static void matmul3(const double A[9], const double B[9], double C[9])
{
    double T[9];
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) T[3 * i + j] = A[3 * i] * B[j] + A[3 * i + 1] * B[3 + j] + A[3 * i + 2] * B[6 + j];
    memcpy(C, T, sizeof T);
}

/* Solves A x = b (n×n, symmetric positive definite) by Cholesky in place.
 * Returns -1 when A is not positive definite. */
static int cholesky_solve(double *A, double *b, int n)
{
    for (int j = 0; j < n; j++) {
        double d = A[j * n + j];
        for (int k = 0; k < j; k++) d -= A[j * n + k] * A[j * n + k];
        if (!(d > 0)) return -1;
        d = sqrt(d);
        A[j * n + j] = d;
        for (int i = j + 1; i < n; i++) {
            double s = A[i * n + j];
            for (int k = 0; k < j; k++) s -= A[i * n + k] * A[j * n + k];
            A[i * n + j] = s / d;
        }
    }
    for (int i = 0; i < n; i++) {
        double s = b[i];
        for (int k = 0; k < i; k++) s -= A[i * n + k] * b[k];
        b[i] = s / A[i * n + i];
    }
    for (int i = n - 1; i >= 0; i--) {
        double s = b[i];
        for (int k = i + 1; k < n; k++) s -= A[k * n + i] * b[k];
        b[i] = s / A[i * n + i];
    }
    return 0;
}

typedef struct fit_ctx {
    int K;                                    /* shapes */
    double base[FACE_MESH_LANDMARKS][3];      /* neutral landmark positions */
    double delta[FACE_FIT_MAX_SHAPES][FACE_MESH_LANDMARKS][3];
    const double (*lm)[2];
    double lw[FACE_MESH_LANDMARKS];           /* per-landmark weight / scale */
    double cx, cy, logf0, sqrt_lambda, sqrt_mu;
    double R0[9];
} fit_ctx;

/* Parameters: [w_rot(3), t(3), log f, weights(K)]. Residuals: 136 landmark
 * coordinates (normalised by the eye distance), K regularisers, 1 prior. */
static int fit_nres(const fit_ctx *c) { return 2 * FACE_MESH_LANDMARKS + c->K + 1; }

static void fit_camera(const fit_ctx *c, const double *p, face_camera *cam)
{
    double dR[9];
    rodrigues(p, dR);
    matmul3(dR, c->R0, cam->R);
    memcpy(cam->t, p + 3, sizeof cam->t);
    cam->f = exp(p[6]);
    cam->cx = c->cx;
    cam->cy = c->cy;
}

static void fit_project(const fit_ctx *c, const double *p, double out[FACE_MESH_LANDMARKS][2])
{
    face_camera cam;
    fit_camera(c, p, &cam);
    for (int i = 0; i < FACE_MESH_LANDMARKS; i++) {
        float X[3];
        for (int k = 0; k < 3; k++) {
            double v = c->base[i][k];
            for (int s = 0; s < c->K; s++) v += p[7 + s] * c->delta[s][i][k];
            X[k] = (float)v;
        }
        face_camera_project(&cam, X, &out[i][0], &out[i][1]);
    }
}

static void fit_residuals(const fit_ctx *c, const double *p, double *r)
{
    double pr[FACE_MESH_LANDMARKS][2];
    fit_project(c, p, pr);
    for (int i = 0; i < FACE_MESH_LANDMARKS; i++) {
        double a = pr[i][0] - c->lm[i][0], b = pr[i][1] - c->lm[i][1];
        /* Behind the camera: a large finite residual keeps LM away. */
        if (!isfinite(a) || !isfinite(b)) a = b = 1e3;
        r[2 * i] = a * c->lw[i];
        r[2 * i + 1] = b * c->lw[i];
    }
    for (int s = 0; s < c->K; s++) r[2 * FACE_MESH_LANDMARKS + s] = c->sqrt_lambda * p[7 + s];
    r[2 * FACE_MESH_LANDMARKS + c->K] = c->sqrt_mu * (p[6] - c->logf0);
}

static double sumsq(const double *r, int n)
{
    double s = 0;
    for (int i = 0; i < n; i++) s += r[i] * r[i];
    return s;
}

/* Position delta of one shape at one vertex (binary search of the sparse list). */
static void shape_delta(const face_mesh_sparse *sp, uint32_t v, double d[3])
{
    d[0] = d[1] = d[2] = 0;
    uint32_t lo = 0, hi = sp->count;
    while (lo < hi) {
        uint32_t mid = lo + (hi - lo) / 2;
        if (sp->index[mid] < v) lo = mid + 1;
        else hi = mid;
    }
    if (lo < sp->count && sp->index[lo] == v)
        for (int k = 0; k < 3; k++) d[k] = sp->delta[3 * lo + k];
}

/* Weak-perspective start: the affine map of the centred 3-D landmarks onto
 * the centred image landmarks, its rows made orthonormal. */
static int weak_perspective(const fit_ctx *c, double f, face_camera *cam)
{
    double X0[3] = { 0, 0, 0 }, x0[2] = { 0, 0 };
    int n = FACE_MESH_LANDMARKS;
    for (int i = 0; i < n; i++) {
        for (int k = 0; k < 3; k++) X0[k] += c->base[i][k] / n;
        x0[0] += c->lm[i][0] / n;
        x0[1] += c->lm[i][1] / n;
    }
    double rows[2][3];
    for (int r = 0; r < 2; r++) {
        double A[9] = { 0 }, b[3] = { 0 };
        for (int i = 0; i < n; i++) {
            double d[3] = { c->base[i][0] - X0[0], c->base[i][1] - X0[1], c->base[i][2] - X0[2] };
            double y = c->lm[i][r] - x0[r];
            for (int a = 0; a < 3; a++) {
                b[a] += d[a] * y;
                for (int q = 0; q < 3; q++) A[3 * a + q] += d[a] * d[q];
            }
        }
        for (int a = 0; a < 3; a++) A[4 * a] += 1e-12;
        if (cholesky_solve(A, b, 3) < 0) return -1;
        memcpy(rows[r], b, sizeof b);
    }
    double n1 = sqrt(rows[0][0] * rows[0][0] + rows[0][1] * rows[0][1] + rows[0][2] * rows[0][2]);
    if (!(n1 > 0)) return -1;
    double r1[3] = { rows[0][0] / n1, rows[0][1] / n1, rows[0][2] / n1 };
    double dot = rows[1][0] * r1[0] + rows[1][1] * r1[1] + rows[1][2] * r1[2];
    double r2[3] = { rows[1][0] - dot * r1[0], rows[1][1] - dot * r1[1], rows[1][2] - dot * r1[2] };
    double n2 = sqrt(r2[0] * r2[0] + r2[1] * r2[1] + r2[2] * r2[2]);
    if (!(n2 > 0)) return -1;
    double n2full = sqrt(rows[1][0] * rows[1][0] + rows[1][1] * rows[1][1] + rows[1][2] * rows[1][2]);
    for (int k = 0; k < 3; k++) r2[k] /= n2;
    double r3[3] = { r1[1] * r2[2] - r1[2] * r2[1], r1[2] * r2[0] - r1[0] * r2[2], r1[0] * r2[1] - r1[1] * r2[0] };
    double s = 0.5 * (n1 + n2full);
    for (int k = 0; k < 3; k++) {
        cam->R[k] = r1[k];
        cam->R[3 + k] = r2[k];
        cam->R[6 + k] = r3[k];
    }
    double RX[3];
    for (int a = 0; a < 3; a++) RX[a] = cam->R[3 * a] * X0[0] + cam->R[3 * a + 1] * X0[1] + cam->R[3 * a + 2] * X0[2];
    double Z = f / s;
    cam->t[2] = Z - RX[2];
    cam->t[0] = (x0[0] - c->cx) * Z / f - RX[0];
    cam->t[1] = (x0[1] - c->cy) * Z / f - RX[1];
    cam->f = f;
    cam->cx = c->cx;
    cam->cy = c->cy;
    return 0;
}

int face_fit_landmarks(const face_mesh *m, const double lm[FACE_MESH_LANDMARKS][2], int w, int h,
                       const face_fit_opts *o, face_fit_result *out, char *err, size_t errlen)
{
    if (!m || !lm || !out || w < 1 || h < 1) return face__err(err, errlen, RIG_EINVAL, "landmark fit: bad arguments");
    memset(out, 0, sizeof *out);
    if (m->nlandmarks != FACE_MESH_LANDMARKS)
        return face__err(err, errlen, RIG_EINVAL, "landmark fit: the mesh has %d landmarks, not %d", m->nlandmarks,
                         FACE_MESH_LANDMARKS);
    for (int i = 0; i < FACE_MESH_LANDMARKS; i++) {
        if (!isfinite(lm[i][0]) || !isfinite(lm[i][1]))
            return face__err(err, errlen, RIG_ERANGE, "landmark %d is not a finite position", i);
        if (lm[i][0] < -0.5 || lm[i][1] < -0.5 || lm[i][0] > w - 0.5 || lm[i][1] > h - 0.5)
            return face__err(err, errlen, RIG_ERANGE, "landmark %d at (%.1f, %.1f) lies off the %dx%d image", i,
                             lm[i][0], lm[i][1], w, h);
    }
    face_fit_opts def = { 0 };
    if (!o) o = &def;
    fit_ctx *c = calloc(1, sizeof *c);
    if (!c) return face__err(err, errlen, RIG_ENOMEM, "landmark fit: out of memory");
    c->lm = lm;
    c->cx = (w - 1) * 0.5;
    c->cy = (h - 1) * 0.5;
    const face_mesh_prim *fp = &m->prim[FACE_MESH_FACE];
    for (int i = 0; i < FACE_MESH_LANDMARKS; i++)
        for (int k = 0; k < 3; k++) c->base[i][k] = fp->positions[3 * m->landmarks[i] + k];
    if (!o->no_shapes)
        for (int n = 0; n < NFIT_NAMES && c->K < FACE_FIT_MAX_SHAPES; n++) {
            int s = face_mesh_find_shape(m, fit_shape_names[n]);
            if (s < 0) continue;
            out->shape[c->K] = s;
            for (int i = 0; i < FACE_MESH_LANDMARKS; i++) shape_delta(&fp->shapes[s], m->landmarks[i], c->delta[c->K][i]);
            c->K++;
        }
    out->nshapes = c->K;
    /* Residuals in units of the outer eye-corner distance (36-45), so that
     * lambda means the same for a small and a large face. */
    double eye = hypot(lm[45][0] - lm[36][0], lm[45][1] - lm[36][1]);
    if (!(eye > 2)) {
        free(c);
        return face__err(err, errlen, RIG_ERANGE,
                         "landmarks 36 and 45 (outer eye corners) are %.1f px apart: not a face", eye);
    }
    for (int i = 0; i < FACE_MESH_LANDMARKS; i++) c->lw[i] = (i <= 16 ? 0.5 : 1.0) / eye;
    double f0 = o->focal_prior > 0 ? o->focal_prior : 2.5 * (w > h ? w : h);
    c->logf0 = log(f0);
    c->sqrt_lambda = sqrt(o->lambda > 0 ? o->lambda : 1e-3);
    c->sqrt_mu = sqrt(1e-3);

    face_camera cam;
    if (o->init) {
        cam = *o->init;
        cam.cx = c->cx;
        cam.cy = c->cy;
        if (!(cam.f > 0)) cam.f = f0;
    } else if (weak_perspective(c, f0, &cam) < 0) {
        free(c);
        return face__err(err, errlen, RIG_ERANGE, "landmark fit: the landmarks are degenerate (collinear)");
    }
    int P = 7 + c->K, M = fit_nres(c);
    double *buf = calloc((size_t)P * M + 3 * (size_t)M + (size_t)P * P + 4 * (size_t)P, sizeof(double));
    if (!buf) {
        free(c);
        return face__err(err, errlen, RIG_ENOMEM, "landmark fit: out of memory");
    }
    double *J = buf, *r = J + (size_t)P * M, *r2 = r + M, *A = r2 + 2 * M, *g = A + (size_t)P * P, *p = g + P,
           *q = p + P, *dl = q + P;
    memcpy(c->R0, cam.R, sizeof c->R0);
    memset(p, 0, sizeof(double) * P);
    memcpy(p + 3, cam.t, sizeof cam.t);
    p[6] = log(cam.f);
    fit_residuals(c, p, r);
    double cost = sumsq(r, M), mu = 1e-3;
    int it;
    for (it = 0; it < 100; it++) {
        /* Forward differences: the model is smooth and the weights enter
         * linearly, so this is as good as the analytic Jacobian here. */
        for (int j = 0; j < P; j++) {
            double hstep = j < 3 ? 1e-5 : j < 6 ? 1e-6 : j == 6 ? 1e-5 : 1e-4;
            memcpy(q, p, sizeof(double) * P);
            q[j] += hstep;
            fit_residuals(c, q, r2);
            for (int i = 0; i < M; i++) J[(size_t)i * P + j] = (r2[i] - r[i]) / hstep;
        }
        for (int a = 0; a < P; a++) {
            double s = 0;
            for (int i = 0; i < M; i++) s += J[(size_t)i * P + a] * r[i];
            g[a] = -s;
        }
        int improved = 0;
        for (int tries = 0; tries < 10; tries++) {
            for (int a = 0; a < P; a++)
                for (int b = 0; b <= a; b++) {
                    double s = 0;
                    for (int i = 0; i < M; i++) s += J[(size_t)i * P + a] * J[(size_t)i * P + b];
                    A[a * P + b] = A[b * P + a] = s;
                }
            for (int a = 0; a < P; a++) A[a * P + a] += mu * (A[a * P + a] + 1e-9);
            memcpy(dl, g, sizeof(double) * P);
            if (cholesky_solve(A, dl, P) < 0) {
                mu *= 10;
                continue;
            }
            for (int a = 0; a < P; a++) q[a] = p[a] + dl[a];
            for (int s = 0; s < c->K; s++) q[7 + s] = q[7 + s] < 0 ? 0 : q[7 + s] > 1 ? 1 : q[7 + s];
            fit_residuals(c, q, r2);
            double nc = sumsq(r2, M);
            if (nc < cost) {
                double gain = cost - nc;
                /* Fold the rotation step into R0 so the next Jacobian is at 0. */
                double dR[9];
                rodrigues(q, dR);
                matmul3(dR, c->R0, c->R0);
                q[0] = q[1] = q[2] = 0;
                memcpy(p, q, sizeof(double) * P);
                fit_residuals(c, p, r);
                cost = sumsq(r, M);
                mu = fmax(mu * 0.3, 1e-9);
                improved = 1;
                if (gain < 1e-12 * (1 + cost)) tries = 99;
                break;
            }
            mu *= 10;
        }
        if (!improved) break;
    }
    fit_camera(c, p, &out->cam);
    out->iterations = it;
    for (int s = 0; s < c->K; s++) out->weight[s] = (float)p[7 + s];
    fit_project(c, p, out->fitted);
    double ss = 0, mx = 0;
    for (int i = 0; i < FACE_MESH_LANDMARKS; i++) {
        double e = hypot(out->fitted[i][0] - lm[i][0], out->fitted[i][1] - lm[i][1]);
        if (!isfinite(e)) e = INFINITY;
        ss += e * e;
        if (e > mx) mx = e;
    }
    out->rms_px = sqrt(ss / FACE_MESH_LANDMARKS);
    out->max_px = mx;
    free(buf);
    free(c);
    if (!isfinite(out->rms_px) || out->cam.t[2] <= 0)
        return face__err(err, errlen, RIG_ERANGE, "landmark fit: no camera puts the face in front of it");
    return 0;
}

void face_fit_weights(const face_mesh *m, const face_fit_result *r, float *weights, int nweights)
{
    for (int i = 0; i < nweights; i++) weights[i] = 0;
    for (int s = 0; s < r->nshapes; s++)
        if (r->shape[s] >= 0 && r->shape[s] < nweights && r->shape[s] < m->nshapes) weights[r->shape[s]] = r->weight[s];
}

/* ---- projection into the tile ---- */

void face_projection_free(face_projection *p)
{
    if (!p) return;
    free(p->rgb);
    free(p->weight);
    free(p->shading);
    free(p->chart);
    memset(p, 0, sizeof *p);
}

/* Real spherical harmonics up to order 2 (constants folded into the
 * coefficients: only the shapes matter for a fit). */
static void sh_basis(const double n[3], double b[9])
{
    double x = n[0], y = n[1], z = n[2];
    b[0] = 1;
    b[1] = y;
    b[2] = z;
    b[3] = x;
    b[4] = x * y;
    b[5] = y * z;
    b[6] = 3 * z * z - 1;
    b[7] = x * z;
    b[8] = x * x - y * y;
}

static int cmp_float(const void *a, const void *b)
{
    float x = *(const float *)a, y = *(const float *)b;
    return (x > y) - (x < y);
}

static double median_of(float *v, size_t n)
{
    if (!n) return NAN;
    qsort(v, n, sizeof *v, cmp_float);
    return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

/* Rasterises the UV triangles of prim into tri/bary (later triangles win,
 * as face_mesh_rasterize_uv does); tri = -1 off the charts. */
static void raster_uv(const face_mesh_prim *pr, int S, int32_t *tri, float *bary)
{
    for (size_t i = 0; i < (size_t)S * S; i++) tri[i] = -1;
    for (uint32_t f = 0; f < pr->ntris; f++) {
        const uint32_t *ix = pr->indices + 3 * f;
        face__tri t;
        for (int k = 0; k < 3; k++) {
            t.X[k] = (double)pr->uvs[2 * ix[k]] * S - 0.5;
            t.Y[k] = (double)pr->uvs[2 * ix[k] + 1] * S - 0.5;
        }
        if (!face__tri_setup(&t, S, S)) continue;
        for (int y = t.y0; y <= t.y1; y++)
            for (int x = t.x0; x <= t.x1; x++) {
                double b0, b1;
                if (!face__tri_at(&t, x, y, 1e-9, &b0, &b1)) continue;
                size_t o = (size_t)y * S + x;
                tri[o] = (int32_t)f;
                bary[2 * o] = (float)b0;
                bary[2 * o + 1] = (float)b1;
            }
    }
}

/* Nearest depth per pixel of the projected triangles (screen-space linear
 * depth: the triangles are a few pixels, the error far below the test's
 * tolerance). */
static void raster_depth(const float *sx, const float *sy, const float *sz, const uint32_t *idx, uint32_t ntris,
                         int W, int H, float *zb)
{
    for (uint32_t f = 0; f < ntris; f++) {
        uint32_t a = idx[3 * f], b = idx[3 * f + 1], c = idx[3 * f + 2];
        if (!(sz[a] > 0 && sz[b] > 0 && sz[c] > 0)) continue;
        face__tri t = { { sx[a], sx[b], sx[c] }, { sy[a], sy[b], sy[c] }, 0, 0, 0, 0, 0 };
        double Z[3] = { sz[a], sz[b], sz[c] };
        if (!face__tri_setup(&t, W, H)) continue;
        for (int y = t.y0; y <= t.y1; y++)
            for (int x = t.x0; x <= t.x1; x++) {
                double b0, b1;
                if (!face__tri_at(&t, x, y, 1e-6, &b0, &b1)) continue;
                double b2 = 1 - b0 - b1;
                float z = (float)(b0 * Z[0] + b1 * Z[1] + b2 * Z[2]);
                size_t o = (size_t)y * W + x;
                if (z < zb[o]) zb[o] = z;
            }
    }
}

static void sample_bilinear(const float *img, int W, int H, double x, double y, float out[3])
{
    if (x < 0) x = 0;
    if (y < 0) y = 0;
    if (x > W - 1) x = W - 1;
    if (y > H - 1) y = H - 1;
    int x0 = (int)x, y0 = (int)y;
    int x1 = x0 + 1 < W ? x0 + 1 : x0, y1 = y0 + 1 < H ? y0 + 1 : y0;
    double fx = x - x0, fy = y - y0;
    for (int k = 0; k < 3; k++) {
        double a = img[3 * ((size_t)y0 * W + x0) + k], b = img[3 * ((size_t)y0 * W + x1) + k];
        double c = img[3 * ((size_t)y1 * W + x0) + k], d = img[3 * ((size_t)y1 * W + x1) + k];
        out[k] = (float)((a * (1 - fx) + b * fx) * (1 - fy) + (c * (1 - fx) + d * fx) * fy);
    }
}

int face_project_photo(const face_mesh *m, const float *weights, const face_camera *cam0, const float *rgb, int w,
                       int h, int size, const face_project_opts *o, face_projection *out, char *err, size_t errlen)
{
    if (!m || !cam0 || !rgb || !out || w < 2 || h < 2)
        return face__err(err, errlen, RIG_EINVAL, "projection: bad arguments");
    memset(out, 0, sizeof *out);
    if (size < 16 || size > 8192) return face__err(err, errlen, RIG_ERANGE, "projection: size %d outside 16-8192", size);
    face_project_opts def = { 0 };
    if (!o) o = &def;
    double min_cos = o->min_cos > 0 ? o->min_cos : 0.25;
    int sh_n = o->sh_order == 1 ? 4 : 9;
    const face_mesh_prim *P0 = &m->prim[0], *P1 = &m->prim[1];
    size_t nv0 = P0->nverts, nv1 = P1->nverts, nt = (size_t)size * size;
    float *pos = malloc(sizeof(float) * 3 * (nv0 + nv1)), *nrm = malloc(sizeof(float) * 3 * (nv0 + nv1));
    float *sx = malloc(sizeof(float) * 3 * (nv0 + nv1));
    float *zw = calloc((size_t)m->nshapes + 1, sizeof(float));
    int32_t *tri = malloc(sizeof(int32_t) * nt);
    float *bary = malloc(sizeof(float) * 2 * nt);
    out->size = size;
    out->rgb = calloc(nt * 3, sizeof(float));
    out->weight = calloc(nt, sizeof(float));
    out->shading = calloc(nt, sizeof(float));
    out->chart = calloc(nt, 1);
    float *img = NULL, *zb = NULL, *lum = NULL, *tmp = NULL;
    double (*ncam)[3] = malloc(sizeof(double[3]) * nt);
    int rc = 0;
    if (!pos || !nrm || !sx || !zw || !tri || !bary || !out->rgb || !out->weight || !out->shading || !out->chart ||
        !ncam) {
        rc = face__err(err, errlen, RIG_ENOMEM, "projection: out of memory");
        goto done;
    }
    {
        float *pp[2] = { pos, pos + 3 * nv0 }, *nn[2] = { nrm, nrm + 3 * nv0 };
        rc = face_mesh_blend_cpu(m, weights ? weights : zw, m->nshapes, pp, nn, err, errlen);
        if (rc < 0) goto done;
    }
    face_camera cam = *cam0;
    float *sy = sx + (nv0 + nv1), *sz = sy + (nv0 + nv1);
    double minx = INFINITY, maxx = -INFINITY;
    for (size_t v = 0; v < nv0 + nv1; v++) {
        double x, y, z = face_camera_project(&cam, pos + 3 * v, &x, &y);
        if (v < nv0 && z > 0) {
            minx = fmin(minx, x);
            maxx = fmax(maxx, x);
        }
    }
    /* A face much larger in the photo than in the tile would alias: sample
     * a box-filtered copy whose pixels are about one texel. The face tile
     * spans the head's width; the face primitive's projection about that. */
    int k = (int)floor((maxx - minx) / size);
    if (k < 1 || !isfinite(maxx - minx)) k = 1;
    int W = w / k, H = h / k;
    if (W < 2 || H < 2) k = 1, W = w, H = h;
    if (k > 1) {
        img = malloc(sizeof(float) * 3 * (size_t)W * H);
        if (!img) {
            rc = face__err(err, errlen, RIG_ENOMEM, "projection: out of memory");
            goto done;
        }
        for (int y = 0; y < H; y++)
            for (int x = 0; x < W; x++)
                for (int c = 0; c < 3; c++) {
                    double s = 0;
                    for (int j = 0; j < k; j++)
                        for (int i = 0; i < k; i++) s += rgb[3 * ((size_t)(y * k + j) * w + x * k + i) + c];
                    img[3 * ((size_t)y * W + x) + c] = (float)(s / (k * k));
                }
        cam.f /= k;
        cam.cx = (cam.cx + 0.5) / k - 0.5;
        cam.cy = (cam.cy + 0.5) / k - 0.5;
    }
    const float *src = k > 1 ? img : rgb;
    for (size_t v = 0; v < nv0 + nv1; v++) {
        double x, y, z = face_camera_project(&cam, pos + 3 * v, &x, &y);
        sx[v] = (float)x;
        sy[v] = (float)y;
        sz[v] = (float)z;
    }
    zb = malloc(sizeof(float) * (size_t)W * H);
    if (!zb) {
        rc = face__err(err, errlen, RIG_ENOMEM, "projection: out of memory");
        goto done;
    }
    for (size_t i = 0; i < (size_t)W * H; i++) zb[i] = INFINITY;
    raster_depth(sx, sy, sz, P0->indices, P0->ntris, W, H, zb);
    {
        /* The second primitive's indices address its own vertices. */
        raster_depth(sx + nv0, sy + nv0, sz + nv0, P1->indices, P1->ntris, W, H, zb);
    }
    raster_uv(P0, size, tri, bary);
    /* A surface point is visible when nothing nearer covers its pixel:
     * 4 mm of slack (the z-buffer's pixel grid, the skin's own bumps)
     * against the centimetres by which the nose hides a cheek. */
    const double ztol = 0.004;
    for (size_t t = 0; t < nt; t++) {
        if (tri[t] < 0) continue;
        out->chart[t] = 1;
        out->chart_texels++;
        const uint32_t *ix = P0->indices + 3 * (size_t)tri[t];
        double b0 = bary[2 * t], b1 = bary[2 * t + 1], b2 = 1 - b0 - b1;
        float Pp[3];
        double N[3], nl = 0;
        for (int c = 0; c < 3; c++) {
            Pp[c] = (float)(b0 * pos[3 * ix[0] + c] + b1 * pos[3 * ix[1] + c] + b2 * pos[3 * ix[2] + c]);
            N[c] = b0 * nrm[3 * ix[0] + c] + b1 * nrm[3 * ix[1] + c] + b2 * nrm[3 * ix[2] + c];
            nl += N[c] * N[c];
        }
        if (!(nl > 0)) continue;
        nl = sqrt(nl);
        double x, y, z = face_camera_project(&cam, Pp, &x, &y);
        if (!(z > 0) || !(x >= 1 && y >= 1 && x <= W - 2 && y <= H - 2)) continue;
        int xi = (int)lround(x), yi = (int)lround(y);
        /* Next to the silhouette the pixel mixes in background: skip. */
        int edge = 0;
        for (int dy = -1; dy <= 1; dy++)
            for (int dx = -1; dx <= 1; dx++) edge |= !isfinite(zb[(size_t)(yi + dy) * W + xi + dx]);
        if (edge || z > zb[(size_t)yi * W + xi] + ztol) continue;
        double Xc[3], nc[3];
        for (int a = 0; a < 3; a++) {
            Xc[a] = cam.R[3 * a] * Pp[0] + cam.R[3 * a + 1] * Pp[1] + cam.R[3 * a + 2] * Pp[2] + cam.t[a];
            nc[a] = (cam.R[3 * a] * N[0] + cam.R[3 * a + 1] * N[1] + cam.R[3 * a + 2] * N[2]) / nl;
        }
        double xl = sqrt(Xc[0] * Xc[0] + Xc[1] * Xc[1] + Xc[2] * Xc[2]);
        double cs = -(nc[0] * Xc[0] + nc[1] * Xc[1] + nc[2] * Xc[2]) / xl;
        if (cs < min_cos) continue;
        sample_bilinear(src, W, H, x, y, out->rgb + 3 * t);
        out->weight[t] = (float)cs;
        memcpy(ncam[t], nc, sizeof nc);
    }
    /* Shading: luminance = albedo luminance · S(n) with S low-order SH. The
     * albedo varies (lips, brows), so fit robustly: each round keeps the
     * texels whose ratio to the fit is within 20 % of the median ratio. */
    lum = malloc(sizeof(float) * nt);
    tmp = malloc(sizeof(float) * nt);
    uint8_t *in = calloc(nt, 1);
    if (!lum || !tmp || !in) {
        free(in);
        rc = face__err(err, errlen, RIG_ENOMEM, "projection: out of memory");
        goto done;
    }
    size_t nseen = 0;
    for (size_t t = 0; t < nt; t++) {
        const float *c = out->rgb + 3 * t;
        lum[t] = 0.2126f * c[0] + 0.7152f * c[1] + 0.0722f * c[2];
        in[t] = out->weight[t] > 0 && lum[t] > 0;
        nseen += in[t];
    }
    double coef[9] = { 0 };
    if (o->no_shading || nseen < 50) {
        for (size_t t = 0; t < nt; t++) out->shading[t] = out->weight[t] > 0 ? 1.0f : 0.0f;
        coef[0] = 1;
    } else {
        for (int round = 0; round < 5; round++) {
            double A[81] = { 0 }, bv[9] = { 0 };
            for (size_t t = 0; t < nt; t++) {
                if (!in[t]) continue;
                double b[9], wt = out->weight[t];
                sh_basis(ncam[t], b);
                for (int i = 0; i < sh_n; i++) {
                    bv[i] += wt * b[i] * lum[t];
                    for (int j = 0; j < sh_n; j++) A[i * sh_n + j] += wt * b[i] * b[j];
                }
            }
            /* A small ridge on the directional terms: one view sees only a
             * hemisphere of normals, where some order-2 terms are nearly
             * collinear. */
            for (int i = 1; i < sh_n; i++) A[i * sh_n + i] += 1e-3 * A[0];
            A[0] += 1e-9;
            if (cholesky_solve(A, bv, sh_n) < 0) break;
            memcpy(coef, bv, sizeof(double) * sh_n);
            size_t nr = 0;
            for (size_t t = 0; t < nt; t++) {
                if (!(out->weight[t] > 0)) continue;
                double b[9], s = 0;
                sh_basis(ncam[t], b);
                for (int i = 0; i < sh_n; i++) s += coef[i] * b[i];
                out->shading[t] = (float)s;
                if (s > 0) tmp[nr++] = lum[t] / (float)s;
            }
            double med = median_of(tmp, nr);
            for (size_t t = 0; t < nt; t++) {
                if (!(out->weight[t] > 0)) continue;
                double q = out->shading[t] > 0 ? lum[t] / out->shading[t] : 0;
                in[t] = lum[t] > 0 && q > 0.8 * med && q < 1.2 * med;
            }
        }
        /* Normalise to median 1: the level (exposure) is the unmix's
         * calibration, the shading only its shape. */
        size_t ns = 0;
        for (size_t t = 0; t < nt; t++)
            if (out->weight[t] > 0) tmp[ns++] = out->shading[t];
        double med = median_of(tmp, ns);
        if (!(med > 0)) med = 1;
        for (int i = 0; i < sh_n; i++) coef[i] /= med;
        for (size_t t = 0; t < nt; t++) {
            if (!(out->weight[t] > 0)) continue;
            double s = out->shading[t] / med;
            out->shading[t] = (float)s;
            /* In deep shadow the division only amplifies noise. */
            if (!(s > 0.2)) {
                out->weight[t] = 0;
                continue;
            }
            for (int c = 0; c < 3; c++) out->rgb[3 * t + c] = (float)(out->rgb[3 * t + c] / s);
        }
    }
    free(in);
    memcpy(out->sh, coef, sizeof coef);
    for (size_t t = 0; t < nt; t++) {
        out->seen += out->weight[t] > 0;
        if (!(out->weight[t] > 0)) {
            out->rgb[3 * t] = out->rgb[3 * t + 1] = out->rgb[3 * t + 2] = 0;
            out->shading[t] = 0;
        }
    }
done:
    free(pos);
    free(nrm);
    free(sx);
    free(zw);
    free(tri);
    free(bary);
    free(img);
    free(zb);
    free(lum);
    free(tmp);
    free(ncam);
    if (rc < 0) face_projection_free(out);
    return rc;
}

/* ---- hole filling ---- */

/* Push-pull: a pyramid of coverage-weighted means, coarse values pulled
 * back into the unknown texels of each finer level, then Jacobi sweeps of
 * the membrane (Laplace) equation over the unknowns for smoothness. */
static int pushpull(float *v, const uint8_t *known, int S)
{
    if (S <= 1) return 0;
    int C = (S + 1) / 2;
    float *cv = calloc((size_t)C * C, sizeof(float));
    uint8_t *ck = calloc((size_t)C * C, 1);
    if (!cv || !ck) {
        free(cv);
        free(ck);
        return RIG_ENOMEM;
    }
    int anyk = 0;
    for (int y = 0; y < C; y++)
        for (int x = 0; x < C; x++) {
            double s = 0;
            int n = 0;
            for (int j = 0; j < 2; j++)
                for (int i = 0; i < 2; i++) {
                    int xx = 2 * x + i, yy = 2 * y + j;
                    if (xx >= S || yy >= S || !known[(size_t)yy * S + xx]) continue;
                    s += v[(size_t)yy * S + xx];
                    n++;
                }
            if (n) {
                cv[(size_t)y * C + x] = (float)(s / n);
                ck[(size_t)y * C + x] = 1;
                anyk = 1;
            }
        }
    int rc = 0;
    if (anyk && C < S) rc = pushpull(cv, ck, C);
    if (rc == 0)
        for (int y = 0; y < S; y++)
            for (int x = 0; x < S; x++) {
                size_t o = (size_t)y * S + x;
                if (known[o]) continue;
                /* Bilinear from the coarse level at this texel's centre. */
                double cxp = (x + 0.5) / 2 - 0.5, cyp = (y + 0.5) / 2 - 0.5;
                if (cxp < 0) cxp = 0;
                if (cyp < 0) cyp = 0;
                if (cxp > C - 1) cxp = C - 1;
                if (cyp > C - 1) cyp = C - 1;
                int x0 = (int)cxp, y0 = (int)cyp, x1 = x0 + 1 < C ? x0 + 1 : x0, y1 = y0 + 1 < C ? y0 + 1 : y0;
                double fx = cxp - x0, fy = cyp - y0;
                v[o] = (float)((cv[(size_t)y0 * C + x0] * (1 - fx) + cv[(size_t)y0 * C + x1] * fx) * (1 - fy) +
                               (cv[(size_t)y1 * C + x0] * (1 - fx) + cv[(size_t)y1 * C + x1] * fx) * fy);
            }
    free(cv);
    free(ck);
    return rc;
}

int face_fill_holes(const face_mesh *m, int size, float *const *maps, int nmaps, const float *coverage,
                    uint8_t *mirrored, char *err, size_t errlen)
{
    if (!m || !maps || nmaps < 0 || !coverage || size < 2)
        return face__err(err, errlen, RIG_EINVAL, "hole fill: bad arguments");
    size_t nt = (size_t)size * size;
    float *p3 = malloc(sizeof(float) * 3 * nt);
    uint8_t *chart = malloc(nt), *known = malloc(nt);
    if (!p3 || !chart || !known) {
        free(p3);
        free(chart);
        free(known);
        return face__err(err, errlen, RIG_ENOMEM, "hole fill: out of memory");
    }
    if (mirrored) memset(mirrored, 0, nt);
    int nc = face_mesh_rasterize_uv(m, FACE_MESH_FACE, size, size, p3, NULL, chart);
    int count = 0;
    if (nc < 0) {
        free(p3);
        free(chart);
        free(known);
        return face__err(err, errlen, nc, "hole fill: cannot rasterise the face tile at %d", size);
    }
    for (size_t t = 0; t < nt; t++) known[t] = coverage[t] > 0;
    /* The mirror: the texel at the other side of the tile holds the same
     * anatomy when its surface point is this one's mirror image in x. */
    for (int y = 0; y < size; y++)
        for (int x = 0; x < size; x++) {
            size_t o = (size_t)y * size + x, q = (size_t)y * size + (size - 1 - x);
            if (known[o] || !chart[o] || !chart[q] || !(coverage[q] > 0)) continue;
            double dx = p3[3 * q] + p3[3 * o], dy = p3[3 * q + 1] - p3[3 * o + 1], dz = p3[3 * q + 2] - p3[3 * o + 2];
            if (dx * dx + dy * dy + dz * dz > 0.006 * 0.006) continue;
            for (int k = 0; k < nmaps; k++) maps[k][o] = maps[k][q];
            if (mirrored) mirrored[o] = 1;
            chart[o] = 2;
            count++;
        }
    for (int y = 0; y < size; y++)
        for (int x = 0; x < size; x++) {
            size_t o = (size_t)y * size + x;
            /* Marked in the chart mask's copy so that mirrored texels count
             * as known below even when the caller did not ask for them. */
            if (!known[o] && chart[o] == 2) known[o] = 1;
        }
    int rc = 0;
    for (int k = 0; k < nmaps && rc == 0; k++) {
        rc = pushpull(maps[k], known, size);
        /* Membrane sweeps smooth the blocky pyramid values. */
        for (int it = 0; it < 40 && rc == 0; it++)
            for (int y = 0; y < size; y++)
                for (int x = 0; x < size; x++) {
                    size_t o = (size_t)y * size + x;
                    if (known[o]) continue;
                    double s = 0;
                    int n = 0;
                    if (x > 0) s += maps[k][o - 1], n++;
                    if (x < size - 1) s += maps[k][o + 1], n++;
                    if (y > 0) s += maps[k][o - size], n++;
                    if (y < size - 1) s += maps[k][o + size], n++;
                    maps[k][o] = (float)(s / n);
                }
    }
    free(p3);
    free(chart);
    free(known);
    if (rc < 0) return face__err(err, errlen, rc, "hole fill: out of memory");
    return count;
}
