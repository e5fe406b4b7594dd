#include "stress.h"

#include <float.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "rig.h"
#include "rigref.h"
#include "rnd.h"

/* Eight float roundings in the evaluation chain, relative to the size of the
 * terms: a stated bound that a wrong formula or lost digits would exceed.
 * Below FLT_MIN floats are subnormal and their precision is absolute, so
 * the error is measured against max(term size, 2 FLT_MIN), i.e. an
 * absolute floor of 16 subnormal steps. */
#define STRESS_BOUND (8.0 * FLT_EPSILON)

static const char *const stress_bases[3] = { "anger", "fear", "happiness" };

typedef rig_rng rng;

static double rnd01(rng *r) { return rig_rng_uniform(r); }

typedef enum { FILL_CONST, FILL_NOISE, FILL_SPIKE, FILL_DENORMAL, FILL_LIMITS, FILL_TEXTURE } fill_kind;

static void fill(float *m, int w, int h, fill_kind k, double base, double amp, rng *r)
{
    size_t n = (size_t)w * h;
    switch (k) {
    case FILL_CONST: for (size_t i = 0; i < n; i++) m[i] = (float)base; break;
    case FILL_NOISE: for (size_t i = 0; i < n; i++) m[i] = (float)(base + amp * (rnd01(r) - 0.5)); break;
    case FILL_SPIKE:
        for (size_t i = 0; i < n; i++) m[i] = (float)base;
        m[(size_t)(rnd01(r) * (double)n) % n] = (float)amp;
        break;
    case FILL_DENORMAL:
        for (size_t i = 0; i < n; i++) m[i] = (float)(rnd01(r) * 1e-39); /* below FLT_MIN */
        break;
    case FILL_LIMITS: for (size_t i = 0; i < n; i++) m[i] = (i * 7919u) % 3 == 0 ? 0.0f : (i % 2 ? 1.0f : 0.5f); break;
    case FILL_TEXTURE: ref_fill_map(m, w, h, (unsigned)(r->s & 0xffff), (float)base, (float)amp); break;
    }
}

static void fail(cli_stress_report *rep, const char *fmt, const char *what, double v)
{
    rep->failures++;
    if (!rep->first_failure[0]) snprintf(rep->first_failure, sizeof rep->first_failure, fmt, what, v);
}

/* GL textures top out at 16384 texels a side here; every case fits. */
static rnd_renderer *stress_gpu;
static int stress_gpu_every;

/* The GPU's UV-space evaluation of the same state must agree with the CPU
 * output within 1e-4 (the renderer's contract, MODEL.md section 3). */
static void check_gpu(const rig_subject *s, const rig_state *st, const char *label, cli_stress_report *rep,
                      const float *cpu)
{
    if (!stress_gpu || rep->evaluations % stress_gpu_every != 0) return;
    size_t n = (size_t)s->width * s->height;
    float *g = malloc(n * sizeof(float));
    char err[512];
    if (!g) return;
    if (rnd_render_uv(stress_gpu, s, st, RND_UV_HEMOGLOBIN, g, err, sizeof err) < 0) {
        fail(rep, "%s: GPU evaluation failed (%g)", label, 0);
        free(g);
        return;
    }
    rep->gpu_evaluations++;
    for (size_t i = 0; i < n; i++) {
        double e = fabs((double)g[i] - cpu[i]);
        if (!(e <= rep->gpu_max_abs_err)) rep->gpu_max_abs_err = isfinite(e) ? e : INFINITY;
    }
    if (!(rep->gpu_max_abs_err <= 1e-4)) fail(rep, "%s: GPU and CPU differ by %g", label, rep->gpu_max_abs_err);
    free(g);
}

/* Evaluates one state and checks it against the definition. */
static void check_state(const rig_subject *s, const rig_state *st, const char *label, cli_stress_report *rep,
                        float *out, double *ref)
{
    rig_resolved rs;
    rig_error err;
    if (rig_state_resolve(s, st, &rs, &err) < 0) {
        fail(rep, "%s: valid state refused (%g)", label, 0);
        return;
    }
    rig_eval_resolved(s, &rs, NULL, out);
    check_gpu(s, st, label, rep, out);
    double w[RIG_MAX_BASES] = { 0 };
    for (int k = 0; k < rs.nactive; k++) w[rs.index[k]] = rs.weight[k];
    ref_eval(s, w, rs.global_scale, ref);
    size_t n = (size_t)s->width * s->height;
    rep->evaluations++;
    rep->pixels += (long long)n;
    int neutral = rs.nactive == 0 && rs.global_scale == 1.0f;
    if (neutral && memcmp(out, s->neutral, n * sizeof(float)) != 0) {
        rep->neutral_inexact++;
        fail(rep, "%s: neutral state is not Hn bit for bit (%g)", label, 0);
    }
    int W = s->width, H = s->height;
    for (int y = 0; y < H; y++)
        for (int x = 0; x < W; x++) {
            size_t i = (size_t)y * W + x;
            float v = out[i];
            if (!isfinite(v)) {
                rep->nonfinite++;
                fail(rep, "%s: non-finite output %g", label, v);
                continue;
            }
            if (v < 0) {
                rep->negative++;
                fail(rep, "%s: negative output %g", label, v);
            }
            double sb = 0, ss = 0;
            for (int k = 0; k < s->nbases; k++) {
                if (w[k] == 0) continue;
                sb += w[k] * fabs(ref_bilinear(s->dbias[k], s->basis_width, s->basis_height, W, H, x, y));
                ss += w[k] * fabs(ref_bilinear(s->dscale[k], s->basis_width, s->basis_height, W, H, x, y));
            }
            double scale = rs.global_scale * (fabs(s->neutral[i]) + sb + fabs(s->detail[i]) * (1 + ss));
            double e = fabs(v - ref[i]);
            double rel = e / fmax(scale, 2.0 * FLT_MIN);
            if (rel > rep->max_rel_err) {
                rep->max_rel_err = rel;
                snprintf(rep->worst_case, sizeof rep->worst_case, "%s", label);
            }
        }
}

typedef struct stress_case {
    const char *name;
    int w, h, radius;
    fill_kind neutral, target;
    double nbase, namp, tbase, tamp;
    int basis_side; /* 0 default, -1 full */
    int must_refuse;
} stress_case;

static const stress_case cases[] = {
    { "constant maps (sigma 0)", 48, 40, 3, FILL_CONST, FILL_CONST, 0.05, 0, 0.08, 0, 8, 0 },
    { "near-constant, 1e-7 noise", 48, 40, 3, FILL_NOISE, FILL_NOISE, 0.05, 2e-7, 0.05, 2e-7, 8, 0 },
    { "large offset, tiny variance", 48, 40, 4, FILL_NOISE, FILL_NOISE, 0.9, 2e-6, 0.65, 4e-6, 12, 0 },
    { "single-pixel spikes", 40, 40, 2, FILL_SPIKE, FILL_SPIKE, 0.01, 1.0, 0.02, 0.9, -1, 0 },
    { "denormal values", 32, 32, 2, FILL_DENORMAL, FILL_DENORMAL, 0, 0, 0, 0, 8, 0 },
    { "values at the range limits", 30, 30, 2, FILL_LIMITS, FILL_TEXTURE, 0, 0, 0.3, 0.2, 10, 0 },
    { "textured, r = 1", 50, 30, 1, FILL_TEXTURE, FILL_TEXTURE, 0.05, 0.03, 0.07, 0.05, 10, 0 },
    { "textured, r >= size", 30, 20, 100, FILL_TEXTURE, FILL_TEXTURE, 0.05, 0.03, 0.07, 0.05, 5, 0 },
    { "1x1 map", 1, 1, 1, FILL_TEXTURE, FILL_TEXTURE, 0.05, 0.03, 0.07, 0.05, 0, 0 },
    { "1xN map", 1, 300, 4, FILL_TEXTURE, FILL_TEXTURE, 0.05, 0.03, 0.07, 0.05, 0, 0 },
    { "negative hemoglobin (refused)", 16, 16, 2, FILL_CONST, FILL_CONST, -0.01, 0, 0.05, 0, 0, 1 },
    { "hemoglobin above 1 (refused)", 16, 16, 2, FILL_CONST, FILL_CONST, 0.05, 0, 1.01, 0, 0, 1 },
    { "16384x1 map", 16384, 1, 64, FILL_TEXTURE, FILL_TEXTURE, 0.05, 0.03, 0.07, 0.05, 0, 0 },
    { "1x16384 map", 1, 16384, 64, FILL_TEXTURE, FILL_TEXTURE, 0.05, 0.03, 0.07, 0.05, 0, 0 },
};

int cli_stress_run(int random_states, uint64_t seed, int big, int gpu_every, cli_stress_report *rep, FILE *log)
{
    memset(rep, 0, sizeof *rep);
    rep->bound = STRESS_BOUND;
    stress_gpu = NULL;
    stress_gpu_every = gpu_every > 0 ? gpu_every : 1;
    if (gpu_every > 0) {
        rnd_options opt = { .quiet = 1, .no_frame_cache = 1 };
        char err[512];
        if (rnd_renderer_create(&opt, &stress_gpu, err, sizeof err) < 0 || rnd_renderer_init_gl(stress_gpu, err, sizeof err) < 0) {
            if (log) fprintf(log, "  GPU: not available (%s); CPU checks only\n", err);
            rnd_renderer_destroy(stress_gpu);
            stress_gpu = NULL;
        } else if (log) {
            fprintf(log, "  GPU: %s (every %d-th evaluation compared)\n", rnd_renderer_gl_renderer(stress_gpu), stress_gpu_every);
        }
    }
    rng r = rig_rng_make(seed, 1);
    for (unsigned c = 0; c < sizeof cases / sizeof cases[0]; c++) {
        const stress_case *sc = &cases[c];
        if (!big && (sc->w > 4096 || sc->h > 4096)) continue;
        rep->cases++;
        rig_map neutral = { 0 }, targets[3] = { { 0 } };
        rig_error err;
        if (rig_map_alloc(&neutral, sc->w, sc->h, &err) < 0) return -1;
        fill(neutral.data, sc->w, sc->h, sc->neutral, sc->nbase, sc->namp, &r);
        rig_target tg[3];
        for (int i = 0; i < 3; i++) {
            if (rig_map_alloc(&targets[i], sc->w, sc->h, &err) < 0) return -1;
            fill(targets[i].data, sc->w, sc->h, sc->target, sc->tbase * (1 + 0.2 * i), sc->tamp, &r);
            tg[i] = (rig_target){ stress_bases[i], &targets[i] };
        }
        int side = sc->basis_side;
        rig_build_params bp = { .radius = sc->radius, .name = "stress" };
        if (side < 0) bp.basis_width = bp.basis_height = -1;
        else if (side > 0) {
            bp.basis_width = side < sc->w ? side : sc->w;
            bp.basis_height = side < sc->h ? side : sc->h;
        }
        rig_subject *s = NULL;
        int rc = rig_subject_build(&neutral, NULL, tg, 3, &bp, NULL, &s, &err);
        if (sc->must_refuse) {
            if (rc < 0 && strstr(err.msg, "outside")) rep->refused++;
            else fail(rep, "%s: invalid map accepted or refused unclearly (%g)", sc->name, rc);
            if (log) fprintf(log, "  %-32s refused: %s\n", sc->name, rc < 0 ? err.msg : "NOT REFUSED");
        } else if (rc < 0) {
            fail(rep, "%s: build failed (%g)", sc->name, rc);
            if (log) fprintf(log, "  %-32s build failed: %s\n", sc->name, err.msg);
        } else {
            size_t nb = (size_t)s->basis_width * s->basis_height, n = (size_t)s->width * s->height;
            for (int i = 0; i < s->nbases; i++)
                for (size_t k = 0; k < nb; k++)
                    if (!isfinite(s->dbias[i][k]) || !(s->dscale[i][k] >= -1.0f && s->dscale[i][k] <= s->scale_max - 1.0f)) {
                        rep->basis_out_of_range++;
                        fail(rep, "%s: stored basis value out of range (%g)", sc->name, s->dscale[i][k]);
                        break;
                    }
            float *out = malloc(n * sizeof(float));
            double *ref = malloc(n * sizeof(double));
            if (!out || !ref) { free(out); free(ref); return -1; }
            int before = rep->evaluations;
            double worst_before = rep->max_rel_err;
            char worst_label[128];
            snprintf(worst_label, sizeof worst_label, "%s", rep->worst_case);
            rep->max_rel_err = 0;
            /* Fixed states: neutral, each basis at 1, all at 1 (normalised), scale limits. */
            rig_state st;
            rig_state_init(&st);
            check_state(s, &st, sc->name, rep, out, ref);
            for (int i = 0; i < 3; i++) {
                rig_state_init(&st);
                rig_state_set(&st, stress_bases[i], 1.0f, NULL);
                check_state(s, &st, sc->name, rep, out, ref);
            }
            float gs[3] = { 1.0f, 0.0f, 4.0f };
            for (int gi = 0; gi < 3; gi++) {
                rig_state_init(&st);
                st.global_scale = gs[gi];
                for (int i = 0; i < 3; i++) rig_state_set(&st, stress_bases[i], 1.0f, NULL);
                check_state(s, &st, sc->name, rep, out, ref);
            }
            int nrand = n > 4096 ? random_states / 16 + 1 : random_states;
            for (int k = 0; k < nrand; k++) {
                rig_state_init(&st);
                st.global_scale = (float)(rnd01(&r) * 4.0);
                for (int i = 0; i < 3; i++) {
                    double u = rnd01(&r);
                    /* Exact 0 and 1 show up often: they are the edges. */
                    float wv = u < 0.2 ? 0.0f : u > 0.9 ? 1.0f : (float)rnd01(&r);
                    rig_state_set(&st, stress_bases[i], wv, NULL);
                }
                check_state(s, &st, sc->name, rep, out, ref);
            }
            if (log)
                fprintf(log, "  %-32s %5dx%-5d r=%-3d basis %dx%d  %5d states  max rel err %.2e\n", sc->name, sc->w,
                        sc->h, sc->radius, s->basis_width, s->basis_height, rep->evaluations - before, rep->max_rel_err);
            if (worst_before > rep->max_rel_err) {
                rep->max_rel_err = worst_before;
                snprintf(rep->worst_case, sizeof rep->worst_case, "%s", worst_label);
            }
            free(out);
            free(ref);
            if (stress_gpu) rnd_renderer_forget_subject(stress_gpu, s);
            rig_subject_free(s);
        }
        rig_map_free(&neutral);
        for (int i = 0; i < 3; i++) rig_map_free(&targets[i]);
    }
    if (rep->max_rel_err > rep->bound)
        fail(rep, "f32 evaluation differs from the double definition by %s%g of the terms' size", "", rep->max_rel_err);
    rnd_renderer_destroy(stress_gpu);
    stress_gpu = NULL;
    return 0;
}
