/* rig_infer, the inverse of MODEL.md section 3 (section 8): random states
 * through rig_eval and back, a map at another size, partial coverage,
 * the normalisation rule, and bad input. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "test.h"

#include "rig.h"
#include "synth.h"

static rig_subject *subject(int size)
{
    cli_synth_params p = { .size = size, .seed = 5 };
    cli_synth_maps m;
    char err[512];
    if (cli_synth_generate(&p, &m, err, sizeof err) < 0) test_fail_at(__FILE__, __LINE__, "%s", err);
    rig_target t[CLI_SYNTH_NTARGETS];
    for (int i = 0; i < CLI_SYNTH_NTARGETS; i++) t[i] = (rig_target){ cli_synth_target_names[i], &m.targets[i] };
    rig_build_params bp = { .name = "infer" };
    rig_subject *s = NULL;
    rig_error e;
    if (rig_subject_build(&m.hemoglobin, &m.melanin, t, CLI_SYNTH_NTARGETS, &bp, NULL, &s, &e) < 0)
        test_fail_at(__FILE__, __LINE__, "%s", e.msg);
    cli_synth_maps_free(&m);
    return s;
}

/* 50 states of 1-3 active bases, weights 0.1-0.9, global scale 0.8-1.3:
 * weight MAE <= 0.02 against the weights as applied (normalised when they
 * sum above 1) and the dominant basis right every time. */
static void test_random_states_come_back(void)
{
    rig_subject *s = subject(128);
    size_t n = (size_t)s->width * s->height;
    float *h = malloc(sizeof(float) * n);
    rig_rng rng = rig_rng_make(22, 1);
    double abs_sum = 0, worst = 0, scale_err = 0;
    int count = 0, dominant_ok = 0;
    rig_error e;
    for (int trial = 0; trial < 50; trial++) {
        rig_state st;
        rig_state_init(&st);
        int k = 1 + (int)(rig_rng_uniform(&rng) * 3);
        float truth[RIG_MAX_BASES] = { 0 };
        for (int j = 0; j < k; j++) {
            int b;
            do b = (int)(rig_rng_uniform(&rng) * s->nbases);
            while (truth[b] > 0);
            truth[b] = (float)rig_rng_range(&rng, 0.1, 0.9);
            ASSERT_OK(rig_state_set(&st, s->basis_names[b], truth[b], &e));
        }
        st.global_scale = (float)rig_rng_range(&rng, 0.8, 1.3);
        rig_resolved rs;
        ASSERT_OK(rig_state_resolve(s, &st, &rs, &e));
        float applied[RIG_MAX_BASES] = { 0 };
        for (int j = 0; j < rs.nactive; j++) applied[rs.index[j]] = rs.weight[j];
        ASSERT_OK(rig_eval(s, &st, NULL, h, &e));
        rig_infer_result r;
        ASSERT_OK(rig_infer(s, h, NULL, s->width, s->height, NULL, &r, &e));
        int dom = 0;
        for (int b = 0; b < s->nbases; b++) {
            if (applied[b] > applied[dom]) dom = b;
            double d = fabs(r.state.weights[b] - applied[b]);
            abs_sum += d;
            worst = fmax(worst, d);
            count++;
        }
        dominant_ok += r.dominant == dom;
        scale_err = fmax(scale_err, fabs(r.state.global_scale - st.global_scale));
    }
    double mae = abs_sum / count;
    printf("50 states: weight MAE %.2e, worst %.2e, global scale worst %.2e, dominant right %d of 50\n", mae, worst,
           scale_err, dominant_ok);
    ASSERT(mae <= 0.02);
    ASSERT_EQ_INT(dominant_ok, 50);
    free(h);
    rig_subject_free(s);
}

/* A map at half the subject's size (rig_eval_sized) is fitted with the
 * model resampled to it, and coverage leaves texels out. */
static void test_other_size_and_coverage(void)
{
    rig_subject *s = subject(128);
    size_t n = (size_t)s->width * s->height;
    float *h = malloc(sizeof(float) * n), *half = malloc(sizeof(float) * n / 4), *cov = malloc(sizeof(float) * n);
    rig_error e;
    rig_state st;
    rig_state_init(&st);
    ASSERT_OK(rig_state_set(&st, "happiness", 0.6f, &e));
    st.global_scale = 1.1f;
    ASSERT_OK(rig_eval(s, &st, NULL, h, &e));
    ASSERT_OK(rig_eval_sized(s, &st, s->width / 2, s->height / 2, NULL, half, &e));
    rig_infer_result r;
    ASSERT_OK(rig_infer(s, half, NULL, s->width / 2, s->height / 2, NULL, &r, &e));
    int hb = rig_subject_find_basis(s, "happiness");
    printf("from a 64x64 map: happiness %.3f (true 0.6), global scale %.3f (1.1), resampled %d\n",
           r.state.weights[hb], r.state.global_scale, r.resampled);
    ASSERT_EQ_INT(r.resampled, 1);
    ASSERT_NEAR(r.state.weights[hb], 0.6, 1e-3);
    ASSERT_NEAR(r.state.global_scale, 1.1, 1e-3);
    /* Only the left half covered, the right half garbage: still exact. */
    for (size_t i = 0; i < n; i++) {
        int left = (int)(i % (size_t)s->width) < s->width / 2;
        cov[i] = left ? 1.0f : 0.0f;
        if (!left) h[i] = 0.3f;
    }
    ASSERT_OK(rig_infer(s, h, cov, s->width, s->height, NULL, &r, &e));
    ASSERT_NEAR(r.state.weights[hb], 0.6, 1e-3);
    ASSERT_EQ_INT((int)r.texels, (int)(n / 2));
    free(h);
    free(half);
    free(cov);
    rig_subject_free(s);
}

/* Weights that sum above 1 come back as SET_STATE applies them. */
static void test_normalisation_rule(void)
{
    rig_subject *s = subject(64);
    size_t n = (size_t)s->width * s->height;
    float *h = malloc(sizeof(float) * n);
    rig_error e;
    rig_state st;
    rig_state_init(&st);
    ASSERT_OK(rig_state_set(&st, "anger", 0.9f, &e));
    ASSERT_OK(rig_state_set(&st, "exercise", 0.9f, &e));
    ASSERT_OK(rig_eval(s, &st, NULL, h, &e));
    rig_infer_result r;
    ASSERT_OK(rig_infer(s, h, NULL, s->width, s->height, NULL, &r, &e));
    ASSERT_NEAR(r.state.weights[rig_subject_find_basis(s, "anger")], 0.5, 1e-3);
    ASSERT_NEAR(r.state.weights[rig_subject_find_basis(s, "exercise")], 0.5, 1e-3);
    ASSERT_EQ_INT(r.normalised, 1);
    free(h);
    rig_subject_free(s);
}

static void test_bad_input(void)
{
    rig_subject *s = subject(64);
    size_t n = (size_t)s->width * s->height;
    float *h = calloc(n, sizeof(float)), *cov = calloc(n, sizeof(float));
    rig_error e;
    rig_infer_result r;
    h[5 * s->width + 7] = NAN;
    ASSERT(rig_infer(s, h, NULL, s->width, s->height, NULL, &r, &e) == RIG_ERANGE);
    ASSERT(strstr(e.msg, "(7, 5)") != NULL);
    h[5 * s->width + 7] = 0;
    /* Nothing covered: refused, not a silent zero state. */
    ASSERT(rig_infer(s, h, cov, s->width, s->height, NULL, &r, &e) == RIG_ERANGE);
    ASSERT(strstr(e.msg, "covered texels") != NULL);
    ASSERT(rig_infer(s, h, NULL, 0, 10, NULL, &r, &e) == RIG_ERANGE);
    free(h);
    free(cov);
    rig_subject_free(s);
}

/* rig_infer_ex's parsimony on a noisy map of one basis (and a trace of
 * another): the fewest bases
 * within the tolerance name it alone, at its weight; the residual stays
 * within the tolerance of the full fit's; 0 is rig_infer exactly. */
static void test_parsimony(void)
{
    rig_subject *s = subject(64);
    size_t n = (size_t)s->width * s->height;
    float *h = malloc(sizeof(float) * n);
    rig_error e;
    int anger = -1;
    for (int b = 0; b < s->nbases; b++)
        if (!strcmp(s->basis_names[b], "anger")) anger = b;
    ASSERT(anger >= 0);
    rig_state st;
    rig_state_init(&st);
    ASSERT_OK(rig_state_set(&st, "anger", 0.8f, &e));
    /* A trace of a second basis, as a rendered frame's shading or the
     * capture's own error leaves in a captured map: the full fit finds it. */
    ASSERT_OK(rig_state_set(&st, "alcohol", 0.06f, &e));
    ASSERT_OK(rig_eval(s, &st, NULL, h, &e));
    rig_rng rng = rig_rng_make(7, 1);
    /* 8 % multiplicative noise per texel: a captured map's level. */
    for (size_t i = 0; i < n; i++) h[i] *= (float)(1 + rig_rng_range(&rng, -0.08, 0.08));
    rig_infer_result full, sparse, zero;
    ASSERT_OK(rig_infer(s, h, NULL, s->width, s->height, NULL, &full, &e));
    rig_infer_opts o0 = { 0 }, o = { .parsimony = 0.002 };
    ASSERT_OK(rig_infer_ex(s, h, NULL, s->width, s->height, NULL, &o0, &zero, &e));
    ASSERT_OK(rig_infer_ex(s, h, NULL, s->width, s->height, NULL, &o, &sparse, &e));
    int nfull = 0, nsparse = 0;
    for (int b = 0; b < s->nbases; b++) {
        nfull += full.state.weights[b] > 0.005f;
        nsparse += sparse.state.weights[b] > 0.005f;
        ASSERT(zero.state.weights[b] == full.state.weights[b]);
    }
    printf("full fit: %d bases (anger %.3f, g %.3f, rel rms %.4f); parsimony: %d (anger %.3f, g %.3f, rel rms %.4f)\n",
           nfull, full.state.weights[anger], full.state.global_scale, full.rel_rms, nsparse,
           sparse.state.weights[anger], sparse.state.global_scale, sparse.rel_rms);
    ASSERT(nfull >= 2);
    ASSERT_EQ_INT(nsparse, 1);
    ASSERT_EQ_INT(sparse.dominant, anger);
    ASSERT(fabs(sparse.state.weights[anger] - 0.8) < 0.05);
    ASSERT(sparse.rel_rms * sparse.rel_rms <= full.rel_rms * full.rel_rms + 0.002 + 1e-9);
    free(h);
    rig_subject_free(s);
}

static const test_case cases[] = {
    TEST(test_random_states_come_back),
    TEST(test_other_size_and_coverage),
    TEST(test_normalisation_rule),
    TEST(test_bad_input),
    TEST(test_parsimony),
    { 0 },
};

int main(int argc, char **argv) { return test_main(cases, argc, argv); }
