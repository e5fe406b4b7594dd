/* blush bench pareto, the hemoglobin-map knobs:
 *   basis    basis resolution × storage precision, H against full-res f32;
 *   outsize  output below the map size: direct low-resolution evaluation
 *            (candidate) against evaluate-then-downsample (MODEL.md);
 *   radius   disk radius r and the statistics filter (disk vs box), H at
 *            weight 1 against the perfectly aligned target (the truth the
 *            rig tries to recover from misregistered captures);
 *   gauss    the paper's Gaussian approximation (eq. 3) against exact local
 *            histogram matching (eq. 2 with empirical CDFs over the disk),
 *            overall, per basis state and per facial region. */
#include "pareto.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static int fail(char *err, size_t errlen, int code, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));
static int fail(char *err, size_t errlen, int code, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(err, errlen, fmt, ap);
    va_end(ap);
    return code;
}

/* ---- error accumulation ---- */

typedef struct err_acc {
    double se, max;
    size_t n;
    double lo, hi; /* range of the reference */
} err_acc;

static void acc_init(err_acc *a)
{
    memset(a, 0, sizeof *a);
    a->lo = INFINITY;
    a->hi = -INFINITY;
}

static void acc_one(err_acc *a, double x, double ref)
{
    double d = fabs(x - ref);
    a->se += d * d;
    if (d > a->max) a->max = d;
    if (ref < a->lo) a->lo = ref;
    if (ref > a->hi) a->hi = ref;
    a->n++;
}

static void acc_add(err_acc *a, const float *x, const float *ref, size_t n, const uint8_t *mask)
{
    for (size_t i = 0; i < n; i++)
        if (!mask || mask[i]) acc_one(a, x[i], ref[i]);
}

static double acc_rmse(const err_acc *a) { return a->n ? sqrt(a->se / (double)a->n) : NAN; }

/* RMSE, max and both as fractions of the reference's range. */
static void acc_store(const err_acc *a, cli_pareto_row *r)
{
    double range = a->hi - a->lo;
    r->v[CLI_PARETO_F_RMSE] = acc_rmse(a);
    r->v[CLI_PARETO_F_MAX_ABS] = a->n ? a->max : NAN;
    r->v[CLI_PARETO_F_RMSE_REL] = range > 0 ? acc_rmse(a) / range : NAN;
    r->v[CLI_PARETO_F_MAX_REL] = range > 0 ? a->max / range : NAN;
}

/* ---- subjects ---- */

/* The three states every H-based knob is judged on: one basis at full
 * weight, a two-basis blend, and all eight at once (the worst case for the
 * evaluation's cost). */
static void make_states(rig_state st[3])
{
    for (int i = 0; i < 3; i++) rig_state_init(&st[i]);
    rig_state_set(&st[0], "anger", 1.0f, NULL);
    rig_state_set(&st[1], "happiness", 0.6f, NULL);
    rig_state_set(&st[1], "sadness", 0.4f, NULL);
    for (int i = 0; i < CLI_SYNTH_NTARGETS; i++) rig_state_set(&st[2], cli_synth_target_names[i], 0.125f, NULL);
}
#define NSTATES 3

static void quantise_half(float *p, size_t n)
{
    for (size_t i = 0; i < n; i++) p[i] = cli_pareto_half(p[i]);
}

/* A copy of src with its basis area-downsampled to bw×bh (exactly what
 * rig_subject_build does from the full-resolution Δb, Δs when src has a
 * full-resolution basis), optionally rounded through half precision. With
 * share_maps the neutral, detail and melanin arrays are src's own: free the
 * copy with free_clone, never rig_subject_free. */
static rig_subject *clone_subject(const rig_subject *src, int bw, int bh, int half_basis, int half_maps,
                                  int share_maps)
{
    rig_subject *s = calloc(1, sizeof *s);
    if (!s) return NULL;
    *s = *src;
    s->neutral = s->detail = s->melanin = s->neutral_mean = NULL;
    for (int i = 0; i < RIG_MAX_BASES; i++) s->dbias[i] = s->dscale[i] = NULL;
    s->basis_width = bw;
    s->basis_height = bh;
    size_t n = (size_t)src->width * (size_t)src->height, nb = (size_t)bw * (size_t)bh;
    int nb_ok = s->nbases;
    s->nbases = 0;
    if (share_maps) {
        s->neutral = src->neutral;
        s->detail = src->detail;
        s->melanin = src->melanin;
    } else {
        s->neutral = malloc(sizeof(float) * n);
        s->detail = malloc(sizeof(float) * n);
        if (!s->neutral || !s->detail) goto fail;
        memcpy(s->neutral, src->neutral, sizeof(float) * n);
        memcpy(s->detail, src->detail, sizeof(float) * n);
        if (src->melanin) {
            if (!(s->melanin = malloc(sizeof(float) * n))) goto fail;
            memcpy(s->melanin, src->melanin, sizeof(float) * n);
        }
        if (half_maps) {
            quantise_half(s->neutral, n);
            quantise_half(s->detail, n);
        }
    }
    for (int i = 0; i < nb_ok; i++) {
        s->dbias[i] = malloc(sizeof(float) * nb);
        s->dscale[i] = malloc(sizeof(float) * nb);
        s->nbases = i + 1;
        if (!s->dbias[i] || !s->dscale[i]) goto fail;
        if (rig_resample_area(src->dbias[i], src->basis_width, src->basis_height, s->dbias[i], bw, bh) < 0 ||
            rig_resample_area(src->dscale[i], src->basis_width, src->basis_height, s->dscale[i], bw, bh) < 0)
            goto fail;
        if (half_basis) {
            quantise_half(s->dbias[i], nb);
            quantise_half(s->dscale[i], nb);
        }
    }
    return s;
fail:
    if (share_maps) s->neutral = s->detail = s->melanin = NULL;
    rig_subject_free(s);
    return NULL;
}

static void free_clone(rig_subject *s, const rig_subject *owner)
{
    if (!s) return;
    if (owner && s->neutral == owner->neutral) s->neutral = NULL;
    if (owner && s->detail == owner->detail) s->detail = NULL;
    if (owner && s->melanin == owner->melanin) s->melanin = NULL;
    rig_subject_free(s);
}

int cli_pareto_maps_make(const cli_pareto_opts *o, cli_pareto_maps *m, char *err, size_t errlen)
{
    memset(m, 0, sizeof *m);
    rig_error e;
    double t0 = cli_now();
    cli_synth_params p = { .size = o->size, .seed = o->seed, .warp_px = -1.0f };
    int rc = cli_synth_generate(&p, &m->syn, err, errlen);
    if (rc < 0) return rc;
    /* The same subject with perfectly aligned targets: the synthesiser warps
     * last, from its own noise streams, so only the misregistration differs. */
    cli_synth_maps al;
    p.warp_px = 0.0f;
    if ((rc = cli_synth_generate(&p, &al, err, errlen)) < 0) goto fail;
    for (int i = 0; i < CLI_SYNTH_NTARGETS; i++) {
        m->aligned[i] = al.targets[i];
        memset(&al.targets[i], 0, sizeof al.targets[i]);
    }
    cli_synth_maps_free(&al);
    m->synth_s = cli_now() - t0;
    t0 = cli_now();
    rig_target tg[CLI_SYNTH_NTARGETS];
    for (int i = 0; i < CLI_SYNTH_NTARGETS; i++) tg[i] = (rig_target){ cli_synth_target_names[i], &m->syn.targets[i] };
    rig_build_params bp = { .basis_width = -1, .basis_height = -1, .name = "pareto" };
    if ((rc = rig_subject_build(&m->syn.hemoglobin, &m->syn.melanin, tg, CLI_SYNTH_NTARGETS, &bp, cli_pool(),
                                &m->full, &e)) < 0) {
        snprintf(err, errlen, "build: %s", e.msg);
        goto fail;
    }
    m->build_s = cli_now() - t0;
    int b = o->size < RIG_DEFAULT_BASIS_SIDE ? o->size : RIG_DEFAULT_BASIS_SIDE;
    if (!(m->deflt = clone_subject(m->full, b, b, 0, 0, 0))) {
        rc = fail(err, errlen, RIG_ENOMEM, "out of memory for the default subject");
        goto fail;
    }
    return 0;
fail:
    cli_pareto_maps_free(m);
    return rc;
}

void cli_pareto_maps_free(cli_pareto_maps *m)
{
    cli_synth_maps_free(&m->syn);
    for (int i = 0; i < CLI_SYNTH_NTARGETS; i++) rig_map_free(&m->aligned[i]);
    rig_subject_free(m->full);
    rig_subject_free(m->deflt);
    memset(m, 0, sizeof *m);
}

/* ---- basis resolution × precision ---- */

typedef struct basis_setting {
    int side; /* 0: full */
    int half_basis, half_maps;
    rig_subject *s;
    double t[1000];
} basis_setting;

int cli_pareto_basis(const cli_pareto_opts *o, const cli_pareto_maps *m, cli_pareto_table *t, char *err,
                     size_t errlen)
{
    static const int sides[] = { 32, 64, 128, 256, 512, 0 };
    int W = m->full->width, H = m->full->height;
    size_t n = (size_t)W * H;
    basis_setting *set = calloc(16, sizeof *set);
    float *ref = malloc(sizeof(float) * n * NSTATES), *out = malloc(sizeof(float) * n);
    int nset = 0, rc = 0;
    rig_error e;
    if (!set || !ref || !out) {
        rc = fail(err, errlen, RIG_ENOMEM, "basis: out of memory");
        goto done;
    }
    for (size_t k = 0; k < sizeof sides / sizeof *sides; k++) {
        if (sides[k] > W || sides[k] > H) continue;
        for (int h = 0; h < 2; h++) set[nset++] = (basis_setting){ .side = sides[k], .half_basis = h };
    }
    /* Half precision for the full-resolution maps too (Hn, H0): what a GPU
     * holding every texture in R16F would see. */
    set[nset++] = (basis_setting){ .side = W < RIG_DEFAULT_BASIS_SIDE ? W : RIG_DEFAULT_BASIS_SIDE, .half_basis = 1, .half_maps = 1 };
    set[nset++] = (basis_setting){ .side = 0, .half_basis = 1, .half_maps = 1 };
    for (int k = 0; k < nset; k++) {
        int bw = set[k].side ? set[k].side : W, bh = set[k].side ? set[k].side : H;
        set[k].s = clone_subject(m->full, bw, bh, set[k].half_basis, set[k].half_maps, !set[k].half_maps);
        if (!set[k].s) {
            rc = fail(err, errlen, RIG_ENOMEM, "basis: out of memory for %dx%d", bw, bh);
            goto done;
        }
    }
    rig_state st[NSTATES];
    make_states(st);
    for (int k = 0; k < NSTATES; k++)
        if ((rc = rig_eval(m->full, &st[k], cli_pool(), ref + n * k, &e)) < 0) {
            snprintf(err, errlen, "basis: %s", e.msg);
            goto done;
        }
    /* Timing: the eight-basis state, every setting once per round so drift
     * on a shared machine hits all alike; one warm-up round. */
    for (int r = -1; r < o->runs; r++)
        for (int k = 0; k < nset; k++) {
            double t0 = cli_now();
            rig_eval(set[k].s, &st[2], cli_pool(), out, NULL);
            if (r >= 0) set[k].t[r] = (cli_now() - t0) * 1e3;
        }
    err_acc a;
    for (int k = 0; k < nset; k++) {
        acc_init(&a);
        for (int j = 0; j < NSTATES; j++) {
            if ((rc = rig_eval(set[k].s, &st[j], cli_pool(), out, &e)) < 0) {
                snprintf(err, errlen, "basis: %s", e.msg);
                goto done;
            }
            acc_add(&a, out, ref + n * j, n, NULL);
        }
        char res[24];
        if (set[k].side) snprintf(res, sizeof res, "%d²", set[k].side);
        else snprintf(res, sizeof res, "full");
        cli_pareto_row *row = cli_pareto_add(t, "basis", "%s %s", res,
                                             set[k].half_maps ? "f16+maps" : set[k].half_basis ? "f16" : "f32");
        if (!row) {
            rc = fail(err, errlen, RIG_ENOMEM, "out of memory");
            goto done;
        }
        row->is_default = set[k].side == RIG_DEFAULT_BASIS_SIDE && !set[k].half_basis && !set[k].half_maps;
        row->is_reference = set[k].side == 0 && !set[k].half_basis;
        snprintf(row->time_what, sizeof row->time_what, "rig_eval, 8 bases");
        row->v[CLI_PARETO_F_TIME_MS] = cli_pareto_median_ms(set[k].t, o->runs);
        double texels = (double)set[k].s->basis_width * set[k].s->basis_height;
        /* Storage that the knob changes: 8 bases × (Δb, Δs); with f16+maps
         * also Hn and H0 (in f32 they are the same in every row). */
        row->v[CLI_PARETO_F_BYTES] = CLI_SYNTH_NTARGETS * 2 * texels * (set[k].half_basis ? 2 : 4) +
                                     (set[k].half_maps ? 2.0 * n * 2 : 2.0 * n * 4);
        acc_store(&a, row);
    }
    cli_pareto_header(t, "basis",
                      "basis resolution x storage precision: H of 3 states (anger 1; happiness .6 + sadness .4; all 8 at "
                      ".125) against the full-resolution f32 evaluation, all %dx%d pixels; range = that H's max - min; "
                      "bytes = the 8 bases' Δb+Δs plus Hn+H0; f16 = rounded through IEEE half (a GPU's R16F), the CPU "
                      "evaluates the rounded values in f32, so its time is the f32 path",
                      W, H);
done:
    for (int k = 0; k < nset; k++) free_clone(set[k].s, m->full);
    free(set);
    free(ref);
    free(out);
    return rc;
}

/* ---- output size below the map size ---- */

/* The candidate: a subject at the output size whose Hn and H0 are the
 * area-downsampled full-resolution maps (prepared once per output size),
 * evaluated directly there. The basis keeps its resolution unless the
 * output is smaller, then it is area-downsampled to the output size too
 * (bilinear sampling of a larger texture would alias). */
static rig_subject *small_subject(const rig_subject *s, int ow, int oh)
{
    rig_subject *d = calloc(1, sizeof *d);
    if (!d) return NULL;
    *d = *s;
    d->neutral = d->detail = d->melanin = d->neutral_mean = NULL;
    for (int i = 0; i < RIG_MAX_BASES; i++) d->dbias[i] = d->dscale[i] = NULL;
    d->nbases = 0;
    d->width = ow;
    d->height = oh;
    int bw = s->basis_width < ow ? s->basis_width : ow, bh = s->basis_height < oh ? s->basis_height : oh;
    d->basis_width = bw;
    d->basis_height = bh;
    d->neutral = malloc(sizeof(float) * (size_t)ow * oh);
    d->detail = malloc(sizeof(float) * (size_t)ow * oh);
    if (!d->neutral || !d->detail) goto fail;
    rig_resample_area(s->neutral, s->width, s->height, d->neutral, ow, oh);
    rig_resample_area(s->detail, s->width, s->height, d->detail, ow, oh);
    for (int i = 0; i < s->nbases; i++) {
        d->dbias[i] = malloc(sizeof(float) * (size_t)bw * bh);
        d->dscale[i] = malloc(sizeof(float) * (size_t)bw * bh);
        d->nbases = i + 1;
        if (!d->dbias[i] || !d->dscale[i]) goto fail;
        rig_resample_area(s->dbias[i], s->basis_width, s->basis_height, d->dbias[i], bw, bh);
        rig_resample_area(s->dscale[i], s->basis_width, s->basis_height, d->dscale[i], bw, bh);
    }
    return d;
fail:
    rig_subject_free(d);
    return NULL;
}

int cli_pareto_outsize(const cli_pareto_opts *o, const cli_pareto_maps *m, cli_pareto_table *t, char *err,
                       size_t errlen)
{
    const rig_subject *s = m->deflt;
    int W = s->width, rc = 0;
    rig_state st[NSTATES];
    make_states(st);
    rig_error e;
    for (int div = 2; div <= 8; div *= 2) {
        int ow = W / div, oh = s->height / div;
        if (ow < 16 || oh < 16) break;
        size_t no = (size_t)ow * oh;
        float *ref = malloc(sizeof(float) * no), *out = malloc(sizeof(float) * no);
        double *ta = malloc(sizeof(double) * (size_t)o->runs), *tb = malloc(sizeof(double) * (size_t)o->runs);
        double tp = cli_now();
        rig_subject *d = small_subject(s, ow, oh);
        tp = (cli_now() - tp) * 1e3;
        if (!ref || !out || !ta || !tb || !d) {
            rc = fail(err, errlen, RIG_ENOMEM, "outsize: out of memory");
            goto next;
        }
        err_acc a;
        acc_init(&a);
        /* Where the worst pixel is: inside the face charts, or in the
         * filled texels outside them (or the tile's border). */
        double max_face = 0, worst = -1;
        int worst_x = 0, worst_y = 0;
        for (int j = 0; j < NSTATES; j++) {
            if ((rc = rig_eval_sized(s, &st[j], ow, oh, cli_pool(), ref, &e)) < 0 ||
                (rc = rig_eval(d, &st[j], cli_pool(), out, &e)) < 0) {
                snprintf(err, errlen, "outsize: %s", e.msg);
                goto next;
            }
            for (size_t q = 0; q < no; q++) {
                double dq = fabs((double)out[q] - ref[q]);
                int x = (int)(q % ow), y = (int)(q / ow);
                size_t full = (size_t)(y * div + div / 2) * W + (size_t)(x * div + div / 2);
                if (dq > worst) {
                    worst = dq;
                    worst_x = x;
                    worst_y = y;
                }
                if (m->syn.face_mask[full] && dq > max_face) max_face = dq;
            }
            acc_add(&a, out, ref, no, NULL);
        }
        for (int r = -1; r < o->runs; r++) {
            double t0 = cli_now();
            rig_eval_sized(s, &st[2], ow, oh, cli_pool(), ref, NULL);
            double t1 = cli_now();
            rig_eval(d, &st[2], cli_pool(), out, NULL);
            double t2 = cli_now();
            if (r >= 0) {
                ta[r] = (t1 - t0) * 1e3;
                tb[r] = (t2 - t1) * 1e3;
            }
        }
        cli_pareto_row *row = cli_pareto_add(t, "outsize", "%d² eval+downsample", ow);
        if (!row) goto nomem;
        row->is_default = row->is_reference = 1;
        snprintf(row->time_what, sizeof row->time_what, "rig_eval_sized, 8 bases");
        row->v[CLI_PARETO_F_TIME_MS] = cli_pareto_median_ms(ta, o->runs);
        row->v[CLI_PARETO_F_RMSE] = row->v[CLI_PARETO_F_MAX_ABS] = 0;
        row->v[CLI_PARETO_F_RMSE_REL] = row->v[CLI_PARETO_F_MAX_REL] = 0;
        if (!(row = cli_pareto_add(t, "outsize", "%d² direct", ow))) goto nomem;
        snprintf(row->time_what, sizeof row->time_what, "eval at %d², 8 bases", ow);
        row->v[CLI_PARETO_F_TIME_MS] = cli_pareto_median_ms(tb, o->runs);
        acc_store(&a, row);
        snprintf(row->note, sizeof row->note, "%s MODEL.md's 1e-4 (worst at %d,%d; %.2g in the face charts); prep %.1f ms",
                 a.max <= 1e-4 ? "within" : "OUTSIDE", worst_x, worst_y, max_face, tp);
        goto next;
    nomem:
        rc = fail(err, errlen, RIG_ENOMEM, "out of memory");
    next:
        rig_subject_free(d);
        free(ref);
        free(out);
        free(ta);
        free(tb);
        if (rc < 0) return rc;
    }
    cli_pareto_header(t, "outsize",
                      "output below the map size (%dx%d map, %dx%d basis): direct evaluation at the output size "
                      "from area-downsampled Hn and H0 (prepared once per size) against MODEL.md's evaluate-then-"
                      "area-downsample (rig_eval_sized); same 3 states",
                      W, s->height, s->basis_width, s->basis_height);
    return 0;
}

/* ---- local statistics: box filter by summed-area tables ---- */

typedef struct box_job {
    const float *m;
    int W, H, r;
    double ref;
    double *S, *S2; /* (W+1)×(H+1), row 0 and column 0 zero */
    float *mu, *sg;
} box_job;

static void box_rows(void *ctx, int begin, int end)
{
    box_job *j = ctx;
    size_t w1 = (size_t)j->W + 1;
    for (int y = begin; y < end; y++) {
        double s = 0, s2 = 0;
        double *S = j->S + (size_t)(y + 1) * w1, *S2 = j->S2 + (size_t)(y + 1) * w1;
        const float *row = j->m + (size_t)y * j->W;
        S[0] = S2[0] = 0;
        for (int x = 0; x < j->W; x++) {
            double v = (double)row[x] - j->ref;
            s += v;
            s2 += v * v;
            S[x + 1] = s;
            S2[x + 1] = s2;
        }
    }
}

static void box_cols(void *ctx, int begin, int end)
{
    box_job *j = ctx;
    size_t w1 = (size_t)j->W + 1;
    for (int y = 1; y < j->H; y++) {
        double *S = j->S + (size_t)(y + 1) * w1, *P = j->S + (size_t)y * w1;
        double *S2 = j->S2 + (size_t)(y + 1) * w1, *P2 = j->S2 + (size_t)y * w1;
        for (int x = begin; x < end; x++) {
            S[x + 1] += P[x + 1];
            S2[x + 1] += P2[x + 1];
        }
    }
}

static void box_query(void *ctx, int begin, int end)
{
    box_job *j = ctx;
    size_t w1 = (size_t)j->W + 1;
    for (int y = begin; y < end; y++) {
        int y0 = y - j->r < 0 ? 0 : y - j->r, y1 = y + j->r >= j->H ? j->H - 1 : y + j->r;
        const double *A = j->S + (size_t)y0 * w1, *B = j->S + (size_t)(y1 + 1) * w1;
        const double *A2 = j->S2 + (size_t)y0 * w1, *B2 = j->S2 + (size_t)(y1 + 1) * w1;
        for (int x = 0; x < j->W; x++) {
            int x0 = x - j->r < 0 ? 0 : x - j->r, x1 = x + j->r >= j->W ? j->W - 1 : x + j->r;
            double cnt = (double)(x1 - x0 + 1) * (y1 - y0 + 1);
            double s = B[x1 + 1] - B[x0] - A[x1 + 1] + A[x0];
            double s2 = B2[x1 + 1] - B2[x0] - A2[x1 + 1] + A2[x0];
            double mean = s / cnt, var = s2 / cnt - mean * mean;
            j->mu[(size_t)y * j->W + x] = (float)(j->ref + mean);
            j->sg[(size_t)y * j->W + x] = (float)sqrt(var > 0 ? var : 0);
        }
    }
}

/* µ and σ over the (2r+1)² square clipped to the image, accumulated in
 * double around the map's mean (MODEL.md section 1's accuracy rule). */
static int box_stats(const float *m, int W, int H, int r, double *S, double *S2, float *mu, float *sg)
{
    double ref = 0;
    size_t n = (size_t)W * H;
    for (size_t i = 0; i < n; i++) ref += m[i];
    ref /= (double)n;
    box_job j = { m, W, H, r, ref, S, S2, mu, sg };
    memset(S, 0, sizeof(double) * ((size_t)W + 1));
    memset(S2, 0, sizeof(double) * ((size_t)W + 1));
    rig_pool *pool = cli_pool();
    int th = rig_pool_threads(pool);
    rig_pool_run(pool, H, H / (4 * th) + 1, box_rows, &j);
    rig_pool_run(pool, W, W / (4 * th) + 1, box_cols, &j);
    rig_pool_run(pool, H, H / (4 * th) + 1, box_query, &j);
    return 0;
}

/* H of one basis at weight 1 from the statistics, as rig_eval computes it at
 * full resolution: max(0, Hn + (µi − µn) + H0·(clamp(σi/max(σn, ε), 0, smax) − 1)),
 * rearranged to the paper's µi + σi/σn·(Hn − µn). */
static void gauss_h(const float *hn, const float *mun, const float *sgn, const float *mui, const float *sgi,
                    size_t n, float eps, float smax, float *out)
{
    for (size_t k = 0; k < n; k++) {
        float h0 = hn[k] - mun[k];
        float den = sgn[k] > eps ? sgn[k] : eps;
        float sc = sgi[k] / den;
        sc = sc < 0 ? 0 : sc > smax ? smax : sc;
        float h = hn[k] + (mui[k] - mun[k]) + h0 * (sc - 1.0f);
        out[k] = h > 0 ? h : 0;
    }
}

int cli_pareto_radius(const cli_pareto_opts *o, const cli_pareto_maps *m, cli_pareto_table *t, char *err,
                      size_t errlen)
{
    const cli_synth_maps *sy = &m->syn;
    int W = sy->hemoglobin.width, H = sy->hemoglobin.height, rc = 0;
    size_t n = (size_t)W * H;
    int rdef = rig_default_radius(W);
    int radii[5], nr = 0;
    for (int d = 256; d >= 16; d /= 2) {
        int r = (int)lround((double)W / d);
        if (r < 1) r = 1;
        if (nr && radii[nr - 1] == r) continue;
        radii[nr++] = r;
    }
    float *mun = malloc(sizeof(float) * n), *sgn = malloc(sizeof(float) * n);
    float *mui = malloc(sizeof(float) * n), *sgi = malloc(sizeof(float) * n), *h = malloc(sizeof(float) * n);
    float *ev = malloc(sizeof(float) * n);
    double *S = malloc(sizeof(double) * ((size_t)W + 1) * (H + 1)), *S2 = malloc(sizeof(double) * ((size_t)W + 1) * (H + 1));
    double *tm = malloc(sizeof(double) * 10 * (size_t)o->runs);
    rig_error e;
    if (!mun || !sgn || !mui || !sgi || !h || !ev || !S || !S2 || !tm) {
        rc = fail(err, errlen, RIG_ENOMEM, "radius: out of memory");
        goto done;
    }
    /* Timing: the statistics of one map (what building costs per basis),
     * disk and box side by side in each round. */
    for (int r = -1; r < o->runs; r++)
        for (int k = 0; k < nr; k++) {
            double t0 = cli_now();
            rig_local_stats(sy->hemoglobin.data, W, H, radii[k], cli_pool(), mun, sgn, NULL);
            double t1 = cli_now();
            box_stats(sy->hemoglobin.data, W, H, radii[k], S, S2, mun, sgn);
            double t2 = cli_now();
            if (r >= 0) {
                tm[(2 * k) * o->runs + r] = (t1 - t0) * 1e3;
                tm[(2 * k + 1) * o->runs + r] = (t2 - t1) * 1e3;
            }
        }
    double check = 0;
    for (int k = 0; k < nr; k++)
        for (int box = 0; box < 2; box++) {
            err_acc a, ad;
            acc_init(&a);
            acc_init(&ad);
            if (box) box_stats(sy->hemoglobin.data, W, H, radii[k], S, S2, mun, sgn);
            else if ((rc = rig_local_stats(sy->hemoglobin.data, W, H, radii[k], cli_pool(), mun, sgn, &e)) < 0) goto stats_fail;
            for (int i = 0; i < CLI_SYNTH_NTARGETS; i++) {
                if (box) box_stats(sy->targets[i].data, W, H, radii[k], S, S2, mui, sgi);
                else if ((rc = rig_local_stats(sy->targets[i].data, W, H, radii[k], cli_pool(), mui, sgi, &e)) < 0)
                    goto stats_fail;
                gauss_h(sy->hemoglobin.data, mun, sgn, mui, sgi, n, m->full->epsilon, m->full->scale_max, h);
                acc_add(&a, h, m->aligned[i].data, n, sy->face_mask);
                if (!box && radii[k] == rdef) {
                    /* The formula here must be the library's evaluation. */
                    rig_state st;
                    rig_state_init(&st);
                    rig_state_set(&st, cli_synth_target_names[i], 1.0f, NULL);
                    if ((rc = rig_eval(m->full, &st, cli_pool(), ev, &e)) < 0) goto stats_fail;
                    for (size_t q = 0; q < n; q++)
                        if (fabsf(ev[q] - h[q]) > check) check = fabsf(ev[q] - h[q]);
                }
            }
            cli_pareto_row *row = cli_pareto_add(t, "radius", "r=%d %s", radii[k], box ? "box" : "disk");
            if (!row) {
                rc = fail(err, errlen, RIG_ENOMEM, "out of memory");
                goto done;
            }
            row->is_default = !box && radii[k] == rdef;
            snprintf(row->time_what, sizeof row->time_what, "stats of one map");
            row->v[CLI_PARETO_F_TIME_MS] = cli_pareto_median_ms(tm + (2 * k + box) * o->runs, o->runs);
            acc_store(&a, row);
            if (row->is_default) snprintf(row->note, sizeof row->note, "max |formula - rig_eval| = %.2g", check);
        }
    /* What the rig is for: the raw, misregistered capture against the truth. */
    {
        err_acc a;
        acc_init(&a);
        for (int i = 0; i < CLI_SYNTH_NTARGETS; i++) acc_add(&a, sy->targets[i].data, m->aligned[i].data, n, sy->face_mask);
        cli_pareto_row *row = cli_pareto_add(t, "radius", "raw capture");
        if (!row) {
            rc = fail(err, errlen, RIG_ENOMEM, "out of memory");
            goto done;
        }
        acc_store(&a, row);
        snprintf(row->note, sizeof row->note, "the warped target itself (no model); not plotted");
    }
    cli_pareto_header(t, "radius",
                      "disk radius r and statistics filter (disk = MODEL.md's clipped disk, box = (2r+1)^2 square by "
                      "summed-area tables): H of each of the 8 bases at weight 1, built from the misregistered "
                      "captures (warp %.0f px), against the same target with no misregistration (the truth), over "
                      "the face charts; range = the truth's",
                      W / 256.0 < 1 ? 1.0 : W / 256.0);
    goto done;
stats_fail:
    snprintf(err, errlen, "radius: %s", e.msg);
done:
    free(mun); free(sgn); free(mui); free(sgi); free(h); free(ev); free(S); free(S2); free(tm);
    return rc;
}

/* ---- the Gaussian approximation against exact local histogram matching ---- */

/* k-th smallest of v[0..n) (partially reorders v); Hoare partition with a
 * median-of-three pivot. */
static double select_kth(double *v, int n, int k)
{
    int lo = 0, hi = n - 1;
    while (lo < hi) {
        int mid = lo + (hi - lo) / 2;
        double a = v[lo], b = v[mid], c = v[hi];
        double pivot = a < b ? (b < c ? b : a < c ? c : a) : (a < c ? a : b < c ? c : b);
        int i = lo, j = hi;
        while (i <= j) {
            while (v[i] < pivot) i++;
            while (v[j] > pivot) j--;
            if (i <= j) {
                double tmp = v[i];
                v[i] = v[j];
                v[j] = tmp;
                i++;
                j--;
            }
        }
        if (k <= j) hi = j;
        else if (k >= i) lo = i;
        else return v[k];
    }
    return v[k];
}

typedef struct hm_job {
    const cli_synth_maps *sy;
    int W, H, r, stride, nx, ny;
    const int *half; /* half-widths of the disk's rows, dy = -r..r */
    double *exact;   /* [target][sample] */
    size_t nsamp;
} hm_job;

static int gather(const float *map, int W, int H, int x, int y, int r, const int *half, double *buf)
{
    int n = 0;
    for (int dy = -r; dy <= r; dy++) {
        int yy = y + dy;
        if (yy < 0 || yy >= H) continue;
        int hw = half[dy + r], x0 = x - hw < 0 ? 0 : x - hw, x1 = x + hw >= W ? W - 1 : x + hw;
        const float *row = map + (size_t)yy * W;
        for (int xx = x0; xx <= x1; xx++) buf[n++] = row[xx];
    }
    return n;
}

/* Paper eq. 2 with empirical distributions: the percentile of Hn(x) among
 * the neutral's values over N(x) (mid-rank, so equal distributions map to
 * the identity), then the target's quantile at that percentile over the
 * same N(x), interpolated linearly between order statistics. */
static void hm_rows(void *ctx, int begin, int end)
{
    hm_job *j = ctx;
    int cap = (2 * j->r + 1) * (2 * j->r + 1);
    double *a = malloc(sizeof(double) * (size_t)cap), *b = malloc(sizeof(double) * (size_t)cap);
    if (!a || !b) {
        free(a);
        free(b);
        for (int sy = begin; sy < end; sy++)
            for (int sx = 0; sx < j->nx; sx++)
                for (int i = 0; i < CLI_SYNTH_NTARGETS; i++) j->exact[i * j->nsamp + (size_t)sy * j->nx + sx] = NAN;
        return;
    }
    const float *hn = j->sy->hemoglobin.data;
    for (int sy = begin; sy < end; sy++) {
        int y = j->stride / 2 + sy * j->stride;
        for (int sx = 0; sx < j->nx; sx++) {
            int x = j->stride / 2 + sx * j->stride;
            int n = gather(hn, j->W, j->H, x, y, j->r, j->half, a);
            double v = hn[(size_t)y * j->W + x];
            int less = 0, eq = 0;
            for (int q = 0; q < n; q++) {
                less += a[q] < v;
                eq += a[q] == v;
            }
            double pct = (less + 0.5 * eq) / n;
            double pos = pct * n - 0.5;
            if (pos < 0) pos = 0;
            if (pos > n - 1) pos = n - 1;
            int p0 = (int)pos;
            double f = pos - p0;
            for (int i = 0; i < CLI_SYNTH_NTARGETS; i++) {
                int m = gather(j->sy->targets[i].data, j->W, j->H, x, y, j->r, j->half, b);
                double t0 = select_kth(b, m, p0), t1 = t0;
                if (f > 0 && p0 + 1 < m) {
                    /* After selection everything right of p0 is >= t0: the
                     * next order statistic is their minimum. */
                    t1 = b[p0 + 1];
                    for (int q = p0 + 2; q < m; q++)
                        if (b[q] < t1) t1 = b[q];
                }
                j->exact[i * j->nsamp + (size_t)sy * j->nx + sx] = t0 + f * (t1 - t0);
            }
        }
    }
    free(a);
    free(b);
}

int cli_pareto_gauss(const cli_pareto_opts *o, const cli_pareto_maps *m, cli_pareto_table *t, char *err,
                     size_t errlen)
{
    const cli_synth_maps *sy = &m->syn;
    int W = sy->hemoglobin.width, H = sy->hemoglobin.height, r = (int)m->full->radius, rc = 0;
    int stride = o->hm_stride;
    hm_job j = { .sy = sy, .W = W, .H = H, .r = r, .stride = stride };
    j.nx = (W - stride / 2 + stride - 1) / stride;
    j.ny = (H - stride / 2 + stride - 1) / stride;
    j.nsamp = (size_t)j.nx * j.ny;
    int *half = malloc(sizeof(int) * (size_t)(2 * r + 1));
    j.exact = malloc(sizeof(double) * j.nsamp * CLI_SYNTH_NTARGETS);
    size_t n = (size_t)W * H;
    float *g = malloc(sizeof(float) * n * CLI_SYNTH_NTARGETS);
    double *tg = malloc(sizeof(double) * (size_t)o->runs);
    rig_error e;
    if (!half || !j.exact || !g || !tg) {
        rc = fail(err, errlen, RIG_ENOMEM, "gauss: out of memory");
        goto done;
    }
    for (int dy = -r; dy <= r; dy++) half[dy + r] = (int)floor(sqrt((double)r * r - (double)dy * dy) + 1e-9);
    j.half = half;
    double t0 = cli_now();
    rig_pool_run(cli_pool(), j.ny, 1, hm_rows, &j);
    double t_exact = cli_now() - t0;
    for (size_t q = 0; q < j.nsamp * CLI_SYNTH_NTARGETS; q++)
        if (!isfinite(j.exact[q])) {
            rc = fail(err, errlen, RIG_ENOMEM, "gauss: out of memory in the exact matching");
            goto done;
        }
    rig_state st[CLI_SYNTH_NTARGETS];
    for (int i = 0; i < CLI_SYNTH_NTARGETS; i++) {
        rig_state_init(&st[i]);
        rig_state_set(&st[i], cli_synth_target_names[i], 1.0f, NULL);
        if ((rc = rig_eval(m->full, &st[i], cli_pool(), g + n * i, &e)) < 0) {
            snprintf(err, errlen, "gauss: %s", e.msg);
            goto done;
        }
    }
    float *scratch = malloc(sizeof(float) * n);
    if (!scratch) {
        rc = fail(err, errlen, RIG_ENOMEM, "gauss: out of memory");
        goto done;
    }
    for (int q = -1; q < o->runs; q++) {
        double a = cli_now();
        rig_eval(m->full, &st[0], cli_pool(), scratch, NULL);
        if (q >= 0) tg[q] = (cli_now() - a) * 1e3;
    }
    free(scratch);
    /* Accumulators: [0] overall, [1..8] per basis, then per region; each
     * with the model against exact (e), the model against the truth (tm)
     * and exact against the truth (tx). */
    enum { NACC = 1 + CLI_SYNTH_NTARGETS + CLI_SYNTH_NREGIONS };
    err_acc ae[NACC], atm[NACC], atx[NACC];
    for (int k = 0; k < NACC; k++) {
        acc_init(&ae[k]);
        acc_init(&atm[k]);
        acc_init(&atx[k]);
    }
    for (int sy_i = 0; sy_i < j.ny; sy_i++)
        for (int sx = 0; sx < j.nx; sx++) {
            int x = stride / 2 + sx * stride, y = stride / 2 + sy_i * stride;
            size_t p = (size_t)y * W + x, s = (size_t)sy_i * j.nx + sx;
            if (!sy->face_mask[p]) continue;
            for (int i = 0; i < CLI_SYNTH_NTARGETS; i++) {
                double ex = j.exact[i * j.nsamp + s], ga = g[n * i + p], tr = m->aligned[i].data[p];
                int ks[2 + CLI_SYNTH_NREGIONS], nk = 0;
                ks[nk++] = 0;
                ks[nk++] = 1 + i;
                for (int rg = 0; rg < CLI_SYNTH_NREGIONS; rg++)
                    if (sy->region[rg].data[p] >= 0.5f) ks[nk++] = 1 + CLI_SYNTH_NTARGETS + rg;
                for (int q = 0; q < nk; q++) {
                    acc_one(&ae[ks[q]], ga, ex);
                    acc_one(&atm[ks[q]], ga, tr);
                    acc_one(&atx[ks[q]], ex, tr);
                }
            }
        }
    double ms_exact = t_exact * 1e3 / ((double)j.nsamp * CLI_SYNTH_NTARGETS) * (double)n;
    /* Ranges as fractions of the overall exact H's range, so regions compare. */
    double lo = ae[0].lo, hi = ae[0].hi;
    for (int k = 0; k < NACC; k++) {
        if (!ae[k].n) continue;
        const char *knob = k == 0 ? "gauss" : k <= CLI_SYNTH_NTARGETS ? "gauss_state" : "gauss_region";
        const char *what = k == 0 ? "gaussian (model)" : k <= CLI_SYNTH_NTARGETS ? cli_synth_target_names[k - 1]
                                                                          : cli_synth_region_names[k - 1 - CLI_SYNTH_NTARGETS];
        cli_pareto_row *row = cli_pareto_add(t, knob, "%s", what);
        if (!row) {
            rc = fail(err, errlen, RIG_ENOMEM, "out of memory");
            goto done;
        }
        ae[k].lo = lo;
        ae[k].hi = hi;
        acc_store(&ae[k], row);
        row->v[CLI_PARETO_F_TRUTH_RMSE] = acc_rmse(&atm[k]);
        row->v[CLI_PARETO_F_REF_TRUTH_RMSE] = acc_rmse(&atx[k]);
        if (k == 0) {
            row->is_default = 1;
            snprintf(row->time_what, sizeof row->time_what, "rig_eval, 1 basis");
            row->v[CLI_PARETO_F_TIME_MS] = cli_pareto_median_ms(tg, o->runs);
        } else {
            snprintf(row->note, sizeof row->note, "%zu samples", ae[k].n);
        }
    }
    cli_pareto_row *row = cli_pareto_add(t, "gauss", "exact local HM");
    if (!row) {
        rc = fail(err, errlen, RIG_ENOMEM, "out of memory");
        goto done;
    }
    row->is_reference = 1;
    snprintf(row->time_what, sizeof row->time_what, "1 basis, extrapolated");
    row->v[CLI_PARETO_F_TIME_MS] = ms_exact;
    row->v[CLI_PARETO_F_RMSE] = row->v[CLI_PARETO_F_MAX_ABS] = 0;
    row->v[CLI_PARETO_F_RMSE_REL] = row->v[CLI_PARETO_F_MAX_REL] = 0;
    row->v[CLI_PARETO_F_TRUTH_RMSE] = row->v[CLI_PARETO_F_REF_TRUTH_RMSE] = acc_rmse(&atx[0]);
    snprintf(row->note, sizeof row->note, "double; %zu pixels x 8 bases in %.1f s", j.nsamp, t_exact);
    cli_pareto_header(t, "gauss",
                      "the Gaussian approximation (paper eq. 3, = rig_eval at full resolution, weight 1) against exact "
                      "local histogram matching (eq. 2: empirical CDF of Hn over the disk N(x), r=%d, then the "
                      "target's inverse CDF over the same disk, in double) on every %d-th pixel in x and y (%zu of "
                      "%zu, face charts only) of the %dx%d subject, all 8 bases; range = the exact H's; RMSE(truth) "
                      "= the model against the aligned target, ref RMSE(truth) = exact HM against it",
                      r, stride, j.nsamp, n, W, H);
    cli_pareto_header(t, "gauss_state", "the same, per basis state");
    cli_pareto_header(t, "gauss_region",
                      "the same, per facial region (synth region weight >= 0.5; regions overlap), all 8 bases");
done:
    free(half);
    free(j.exact);
    free(g);
    free(tg);
    return rc;
}
