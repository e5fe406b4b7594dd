/* The albedo lookup table of MODEL.md section 5.
 *
 * Factoring: at one wavelength the slab's reflectance depends on just two
 * numbers, the epidermis' and the dermis' absorption coefficients (the
 * scattering is fixed by λ). So per wavelength the builder solves the
 * epidermis (with the surface) at KE absorptions and the semi-infinite
 * dermis at KD absorptions, log-spaced over exactly the range the table's
 * parameters reach at that λ, combines every pair (one small linear solve),
 * and then evaluates each texel by bicubic (Catmull-Rom) interpolation in
 * log μa. Cost is independent of the table size: 81·(KE + KD) transport
 * solves plus 81·KE·KD combines. The interpolation error is measured in
 * SKIN.md (`blush bench skin`). */
#include "skin_internal.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

/* Absorption nodes per layer and wavelength. Measured (SKIN.md): 24 nodes
 * keep the table within 0.02 ΔE2000 of direct evaluation over the LUT's
 * range; the spectral table also spans βm 0-1 and Che up to its maximum, a
 * slightly wider absorption range, hence 28. */
#define LUT_KE 28
#define LUT_KD 28

struct skin_table {
    const skin__data *d;
    const skin_model *m;
    double loge0[SKIN_NLAMBDA], logestep[SKIN_NLAMBDA];
    double logd0[SKIN_NLAMBDA], logdstep[SKIN_NLAMBDA];
    double r[SKIN_NLAMBDA][LUT_KE][LUT_KD];
    int failed;
};
typedef struct skin_table lut_tables;

/* The absorption range every parameter in range reaches at wavelength k:
 * μa is linear in each parameter, so the corners bound it. */
static void range_at(const lut_tables *t, int k, double *elo, double *ehi, double *dlo, double *dhi)
{
    *elo = *dlo = INFINITY;
    *ehi = *dhi = 0;
    for (int c = 0; c < 16; c++) {
        skin_params p = { (c & 1) ? SKIN_CM_MAX : 0, (c & 2) ? SKIN_CHD_MAX : 0, (c & 4) ? 1.0 : 0.0,
                              (c & 8) ? SKIN_CHE_MAX : 0, t->m };
        skin_optics o;
        skin__optics_k(t->d, &p, k, &o);
        if (o.mua_epi < *elo) *elo = o.mua_epi;
        if (o.mua_epi > *ehi) *ehi = o.mua_epi;
        if (o.mua_derm < *dlo) *dlo = o.mua_derm;
        if (o.mua_derm > *dhi) *dhi = o.mua_derm;
    }
    /* A hair of margin so texel values never sit outside the nodes. */
    *elo *= 0.999; *ehi *= 1.001; *dlo *= 0.999; *dhi *= 1.001;
}

static void build_lambda(void *ctx, int begin, int end)
{
    lut_tables *t = ctx;
    skin__ad_top *tops = malloc(sizeof(skin__ad_top) * LUT_KE);
    double *rds = malloc(sizeof(double) * LUT_KD * SKIN__AD_MAXN * SKIN__AD_MAXN);
    if (!tops || !rds) {
        t->failed = 1;
        free(tops);
        free(rds);
        return;
    }
    for (int k = begin; k < end; k++) {
        double elo, ehi, dlo, dhi;
        range_at(t, k, &elo, &ehi, &dlo, &dhi);
        t->loge0[k] = log(elo);
        t->logestep[k] = (log(ehi) - log(elo)) / (LUT_KE - 1);
        t->logd0[k] = log(dlo);
        t->logdstep[k] = (log(dhi) - log(dlo)) / (LUT_KD - 1);
        double musp_e, musp_d;
        skin_model_musp(t->m, skin__lambda(k), &musp_e, &musp_d);
        for (int i = 0; i < LUT_KE; i++)
            if (skin__ad_top_build(0, exp(t->loge0[k] + i * t->logestep[k]), musp_e, SKIN_EPI_MM, &tops[i]) < 0)
                t->failed = 1;
        for (int i = 0; i < LUT_KD; i++)
            if (skin__ad_semi_infinite(0, exp(t->logd0[k] + i * t->logdstep[k]), musp_d,
                                      rds + (size_t)i * SKIN__AD_MAXN * SKIN__AD_MAXN) < 0)
                t->failed = 1;
        if (t->failed) break;
        for (int i = 0; i < LUT_KE; i++)
            for (int j = 0; j < LUT_KD; j++)
                t->r[k][i][j] = skin__ad_combine(&tops[i], rds + (size_t)j * SKIN__AD_MAXN * SKIN__AD_MAXN);
    }
    free(tops);
    free(rds);
}

/* Catmull-Rom weights for fractional position s in [0, 1). */
static void cr_weights(double s, double w[4])
{
    double s2 = s * s, s3 = s2 * s;
    w[0] = 0.5 * (-s3 + 2 * s2 - s);
    w[1] = 0.5 * (3 * s3 - 5 * s2 + 2);
    w[2] = 0.5 * (-3 * s3 + 4 * s2 + s);
    w[3] = 0.5 * (s3 - s2);
}

/* Node value with linear extrapolation one node past either end. */
static double node(const double *row, int stride, int n, int i)
{
    if (i < 0) return 2 * row[0] - row[stride];
    if (i >= n) return 2 * row[(n - 1) * stride] - row[(n - 2) * stride];
    return row[i * stride];
}

static void locate(double x, int n, int *i, double *s)
{
    if (x < 0) x = 0;
    if (x > n - 1) x = n - 1;
    int k = (int)x;
    if (k > n - 2) k = n - 2;
    *i = k;
    *s = x - k;
}

static double interp_r(const lut_tables *t, int k, double mua_e, double mua_d)
{
    int ie, id;
    double se, sd, we[4], wd[4];
    locate((log(mua_e) - t->loge0[k]) / t->logestep[k], LUT_KE, &ie, &se);
    locate((log(mua_d) - t->logd0[k]) / t->logdstep[k], LUT_KD, &id, &sd);
    cr_weights(se, we);
    cr_weights(sd, wd);
    double r = 0;
    for (int a = 0; a < 4; a++) {
        int ia = ie - 1 + a;
        double col = 0;
        /* Interpolate along the dermis axis at epidermis node ia (which may
         * be a ghost node: extrapolate rows linearly). */
        for (int b = 0; b < 4; b++) {
            int jb = id - 1 + b;
            double v;
            if (ia < 0) v = 2 * node(t->r[k][0], 1, LUT_KD, jb) - node(t->r[k][1], 1, LUT_KD, jb);
            else if (ia >= LUT_KE) v = 2 * node(t->r[k][LUT_KE - 1], 1, LUT_KD, jb) - node(t->r[k][LUT_KE - 2], 1, LUT_KD, jb);
            else v = node(t->r[k][ia], 1, LUT_KD, jb);
            col += wd[b] * v;
        }
        r += we[a] * col;
    }
    return r;
}

int skin_table_build(const skin_model *m, rig_pool *pool, skin_table **out, rig_error *err)
{
    *out = NULL;
    const skin__data *d = skin__data_get(err);
    if (!d) return err ? err->code : RIG_EIO;
    int rc = skin__model_check(d, m ? m : skin_model_default(), err);
    if (rc < 0) return rc;
    skin_table *t = calloc(1, sizeof *t);
    if (!t) return rig_error_set(err, RIG_ENOMEM, "skin table: out of memory");
    t->d = d;
    t->m = m ? m : skin_model_default();
    rig_pool_run(pool, SKIN_NLAMBDA, 1, build_lambda, t);
    if (t->failed) {
        free(t);
        return rig_error_set(err, RIG_EINTERNAL, "skin table (%s): transport solver failed", m ? m->name : "default");
    }
    *out = t;
    return 0;
}

void skin_table_free(skin_table *t) { free(t); }

const skin_model *skin_table_model(const skin_table *t) { return t->m; }

void skin_table_reflectance(const skin_table *t, const skin_params *p, double *refl)
{
    skin_params q = *p;
    q.model = t->m;
    for (int k = 0; k < SKIN_NLAMBDA; k++) {
        skin_optics o;
        skin__optics_k(t->d, &q, k, &o);
        refl[k] = interp_r(t, k, o.mua_epi, o.mua_derm);
    }
}

typedef struct texel_job {
    const lut_tables *t;
    int size;
    float *rgb;
} texel_job;

static void build_rows(void *ctx, int begin, int end)
{
    texel_job *j = ctx;
    const lut_tables *t = j->t;
    int n = j->size;
    for (int row = begin; row < end; row++) {
        double v = (row + 0.5) / n;
        for (int col = 0; col < n; col++) {
            double u = (col + 0.5) / n;
            skin_params p;
            skin_params_model(&p, t->m, SKIN_CM_MAX * u * u * u, SKIN_CHD_MAX * v * v * v);
            double refl[SKIN_NLAMBDA], xyz[3], rgb[3];
            skin_table_reflectance(t, &p, refl);
            skin__xyz_from_5nm(t->d, refl, xyz);
            skin_xyz_to_linear_srgb(xyz, rgb);
            float *px = j->rgb + ((size_t)row * n + col) * 3;
            for (int c = 0; c < 3; c++) px[c] = (float)rgb[c];
        }
    }
}

int skin_lut_build_model(const skin_model *m, int size, rig_pool *pool, skin_lut **out, rig_error *err)
{
    *out = NULL;
    if (size < 2 || size > SKIN_LUT_MAX_SIZE)
        return rig_error_set(err, RIG_ERANGE, "LUT size %d outside [2, %d]", size, SKIN_LUT_MAX_SIZE);
    if (!m) m = skin_model_default();
    int rc = 0;
    lut_tables *t = NULL;
    if ((rc = skin_table_build(m, pool, &t, err)) < 0) return rc;
    skin_lut *lut = calloc(1, sizeof *lut);
    if (!lut) goto nomem;
    lut->size = size;
    lut->model = m;
    lut->rgb = malloc(sizeof(float) * 3 * (size_t)size * (size_t)size);
    if (!lut->rgb) goto nomem;
    texel_job j = { t, size, lut->rgb };
    rig_pool_run(pool, size, 1, build_rows, &j);
    for (size_t i = 0; i < 3 * (size_t)size * (size_t)size; i++)
        if (!isfinite(lut->rgb[i])) {
            rc = rig_error_set(err, RIG_EINTERNAL, "LUT: non-finite value at texel %zu", i / 3);
            goto fail;
        }
    free(t);
    *out = lut;
    return 0;
nomem:
    rc = rig_error_set(err, RIG_ENOMEM, "LUT %dx%d: out of memory", size, size);
fail:
    free(t);
    skin_lut_free(lut);
    return rc;
}

int skin_lut_build_pool(int size, rig_pool *pool, skin_lut **out, rig_error *err)
{
    return skin_lut_build_model(NULL, size, pool, out, err);
}

int skin_lut_build(int size, skin_lut **out, rig_error *err)
{
    return skin_lut_build_pool(size, NULL, out, err);
}

void skin_lut_free(skin_lut *lut)
{
    if (!lut) return;
    free(lut->rgb);
    free(lut);
}

/* GL_LINEAR with CLAMP_TO_EDGE at texture coordinate x in [0, 1]. */
static void sampler_coord(float x, int n, int *i0, int *i1, float *t)
{
    float s = x * (float)n - 0.5f;
    if (!(s > 0.0f)) { *i0 = *i1 = 0; *t = 0; return; }
    if (s >= (float)(n - 1)) { *i0 = *i1 = n - 1; *t = 0; return; }
    int i = (int)s;
    *i0 = i;
    *i1 = i + 1;
    *t = s - (float)i;
}

void skin_lut_sample(const skin_lut *lut, float cm, float chd, float rgb[3])
{
    if (isnan(cm) || isnan(chd)) {
        rgb[0] = rgb[1] = rgb[2] = NAN;
        return;
    }
    float a = cm / (float)SKIN_CM_MAX, b = chd / (float)SKIN_CHD_MAX;
    float u = a <= 0 ? 0 : a >= 1 ? 1 : cbrtf(a);
    float v = b <= 0 ? 0 : b >= 1 ? 1 : cbrtf(b);
    int n = lut->size, c0, c1, r0, r1;
    float tu, tv;
    sampler_coord(u, n, &c0, &c1, &tu);
    sampler_coord(v, n, &r0, &r1, &tv);
    const float *p00 = lut->rgb + ((size_t)r0 * n + c0) * 3, *p01 = lut->rgb + ((size_t)r0 * n + c1) * 3;
    const float *p10 = lut->rgb + ((size_t)r1 * n + c0) * 3, *p11 = lut->rgb + ((size_t)r1 * n + c1) * 3;
    for (int c = 0; c < 3; c++) {
        float top = p00[c] + tu * (p01[c] - p00[c]), bot = p10[c] + tu * (p11[c] - p10[c]);
        rgb[c] = top + tv * (bot - top);
    }
}

int skin_albedo_eval(const skin_lut *lut, const float *cm, const float *chd, size_t n, float *rgb)
{
    if (!lut || !lut->rgb || lut->size < 2 || !cm || !chd || !rgb) return RIG_EINVAL;
    for (size_t i = 0; i < n; i++) {
        if (isnan(cm[i]) || isnan(chd[i])) return RIG_EINVAL;
        skin_lut_sample(lut, cm[i], chd[i], rgb + 3 * i);
    }
    return 0;
}

int skin_lut_write_exr(const skin_lut *lut, const char *path, rig_error *err)
{
    if (!lut || !lut->rgb) return rig_error_set(err, RIG_EINVAL, "%s: no LUT", path);
    size_t n = (size_t)lut->size * (size_t)lut->size;
    float *planes = malloc(sizeof(float) * 3 * n);
    if (!planes) return rig_error_set(err, RIG_ENOMEM, "%s: out of memory", path);
    for (size_t i = 0; i < n; i++)
        for (int c = 0; c < 3; c++) planes[c * n + i] = lut->rgb[3 * i + c];
    rig_exr_channel ch[3] = { { "R", planes }, { "G", planes + n }, { "B", planes + 2 * n } };
    int rc = rig_exr_write(path, lut->size, lut->size, ch, 3, 0, err);
    free(planes);
    return rc;
}
