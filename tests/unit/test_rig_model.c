/* Basis build, evaluation and transfer (MODEL.md sections 2-4) against the
 * double-precision reference, plus the model's algebraic properties. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "rigref.h"
#include "test.h"

typedef struct fixture {
    int W, H;
    rig_map neutral, melanin, targets[3];
    rig_subject *s;
} fixture;

static const char *const names[3] = { "anger", "fear", "happiness" };

static void fixture_make(fixture *f, int W, int H, int r, int bw, int bh)
{
    memset(f, 0, sizeof *f);
    f->W = W;
    f->H = H;
    rig_error err;
    ASSERT_OK(rig_map_alloc(&f->neutral, W, H, NULL));
    ASSERT_OK(rig_map_alloc(&f->melanin, W, H, NULL));
    ref_fill_map(f->neutral.data, W, H, 1, 0.04f, 0.03f);
    ref_fill_map(f->melanin.data, W, H, 2, 0.1f, 0.05f);
    rig_target t[3];
    for (int i = 0; i < 3; i++) {
        ASSERT_OK(rig_map_alloc(&f->targets[i], W, H, NULL));
        ref_fill_map(f->targets[i].data, W, H, (unsigned)(10 + i), 0.03f + 0.02f * i, 0.02f + 0.01f * i);
        t[i] = (rig_target){ names[i], &f->targets[i] };
    }
    rig_build_params bp = { .radius = r, .basis_width = bw, .basis_height = bh, .name = "fixture" };
    if (rig_subject_build(&f->neutral, &f->melanin, t, 3, &bp, NULL, &f->s, &err) < 0)
        test_fail_at(__FILE__, __LINE__, "build: %s", err.msg);
}

static void fixture_free(fixture *f)
{
    rig_subject_free(f->s);
    rig_map_free(&f->neutral);
    rig_map_free(&f->melanin);
    for (int i = 0; i < 3; i++) rig_map_free(&f->targets[i]);
}

static void check_basis(int W, int H, int r, int bw, int bh)
{
    fixture f;
    fixture_make(&f, W, H, r, bw, bh);
    int ew = bw < 0 ? W : bw, eh = bh < 0 ? H : bh;
    ASSERT_EQ_INT(f.s->basis_width, ew);
    ASSERT_EQ_INT(f.s->basis_height, eh);
    size_t nb = (size_t)ew * eh, n = (size_t)W * H;
    double *db = malloc(nb * 8), *ds = malloc(nb * 8), *h0 = malloc(n * 8);
    for (int i = 0; i < 3; i++) {
        ref_basis(f.neutral.data, f.targets[i].data, W, H, r, 1e-5, 8, ew, eh, db, ds, h0);
        for (size_t k = 0; k < nb; k++) {
            ASSERT_NEAR(f.s->dbias[i][k], db[k], 2e-6);
            ASSERT_NEAR(f.s->dscale[i][k], ds[k], 2e-5 * (1 + fabs(ds[k])));
        }
    }
    for (size_t k = 0; k < n; k++) ASSERT_NEAR(f.s->detail[k], h0[k], 2e-7);
    free(db); free(ds); free(h0);
    fixture_free(&f);
}

static void test_basis_full_resolution(void) { check_basis(41, 29, 3, -1, -1); }
static void test_basis_downsampled_integer(void) { check_basis(64, 32, 4, 16, 8); }
static void test_basis_downsampled_fractional(void) { check_basis(45, 27, 2, 10, 7); }
static void test_basis_radius_beyond_image(void) { check_basis(16, 12, 40, 5, 5); }

static void test_basis_default_size_is_256_capped(void)
{
    fixture f;
    fixture_make(&f, 40, 24, 0, 0, 0);
    ASSERT_EQ_INT(f.s->basis_width, 40);
    ASSERT_EQ_INT(f.s->basis_height, 24);
    ASSERT_NEAR(f.s->radius, 1, 0);
    fixture_free(&f);
}

static void check_eval(int W, int H, int bw, int bh, const float *w, float g)
{
    fixture f;
    fixture_make(&f, W, H, 3, bw, bh);
    rig_state st;
    rig_state_init(&st);
    st.global_scale = g;
    double sum = 0;
    for (int i = 0; i < 3; i++) {
        ASSERT_OK(rig_state_set(&st, names[i], w[i], NULL));
        sum += w[i];
    }
    double wn[3];
    for (int i = 0; i < 3; i++) wn[i] = sum > 1 ? w[i] / sum : w[i];
    size_t n = (size_t)W * H;
    float *out = malloc(n * 4);
    double *ref = malloc(n * 8);
    rig_pool *pool;
    ASSERT_OK(rig_pool_create(2, &pool, NULL));
    rig_error err;
    if (rig_eval(f.s, &st, pool, out, &err) < 0) test_fail_at(__FILE__, __LINE__, "eval: %s", err.msg);
    ref_eval(f.s, wn, g, ref);
    for (size_t k = 0; k < n; k++) ASSERT_NEAR(out[k], ref[k], 2e-6);
    rig_pool_destroy(pool);
    free(out); free(ref);
    fixture_free(&f);
}

static void test_eval_matches_reference(void)
{
    const float w1[3] = { 0.5f, 0.0f, 0.3f }, w2[3] = { 0.2f, 0.7f, 0.1f };
    check_eval(64, 48, 16, 12, w1, 1.0f);
    check_eval(45, 27, 10, 7, w2, 1.27f);
    check_eval(33, 33, -1, -1, w1, 0.81f);
    check_eval(1, 1, 1, 1, w2, 1.0f);
    check_eval(1, 37, 1, 5, w1, 1.0f);
    check_eval(300, 1, 20, 1, w2, 2.0f);
}

static void test_eval_normalises_sums_above_one(void)
{
    const float w[3] = { 0.9f, 0.8f, 0.7f };
    check_eval(40, 30, 8, 6, w, 1.0f);
}

static void test_eval_neutral_is_exact(void)
{
    fixture f;
    fixture_make(&f, 37, 29, 3, 9, 7);
    rig_state st;
    rig_state_init(&st);
    size_t n = (size_t)37 * 29;
    float *out = malloc(n * 4);
    ASSERT_OK(rig_eval(f.s, &st, NULL, out, NULL));
    ASSERT(memcmp(out, f.neutral.data, n * 4) == 0);
    /* Explicit zero weights are the neutral too. */
    ASSERT_OK(rig_state_set(&st, "anger", 0.0f, NULL));
    ASSERT_OK(rig_state_set(&st, "fear", 0.0f, NULL));
    memset(out, 0, n * 4);
    ASSERT_OK(rig_eval(f.s, &st, NULL, out, NULL));
    ASSERT(memcmp(out, f.neutral.data, n * 4) == 0);
    free(out);
    fixture_free(&f);
}

static void eval_weights(const rig_subject *s, const float *w, float g, float *out)
{
    rig_state st;
    rig_state_init(&st);
    st.global_scale = g;
    for (int i = 0; i < 3; i++) ASSERT_OK(rig_state_set(&st, names[i], w[i], NULL));
    ASSERT_OK(rig_eval(s, &st, NULL, out, NULL));
}

/* H - Hn is linear in the weights while nothing clamps at zero, and the
 * global scale multiplies. */
static void test_eval_linear_in_weights(void)
{
    fixture f;
    fixture_make(&f, 32, 24, 2, 8, 6);
    size_t n = 32 * 24;
    float *a = malloc(n * 4), *b = malloc(n * 4), *ab = malloc(n * 4), *g2 = malloc(n * 4);
    const float wa[3] = { 0.3f, 0.0f, 0.1f }, wb[3] = { 0.0f, 0.25f, 0.2f }, wab[3] = { 0.3f, 0.25f, 0.3f };
    eval_weights(f.s, wa, 1, a);
    eval_weights(f.s, wb, 1, b);
    eval_weights(f.s, wab, 1, ab);
    eval_weights(f.s, wab, 2, g2);
    int unclamped = 0;
    for (size_t k = 0; k < n; k++) {
        if (a[k] <= 0 || b[k] <= 0 || ab[k] <= 0) continue;
        unclamped++;
        double hn = f.neutral.data[k];
        ASSERT_NEAR(ab[k] - hn, (a[k] - hn) + (b[k] - hn), 2e-6);
        ASSERT_NEAR(g2[k], 2.0 * ab[k], 1e-6);
    }
    ASSERT_GT(unclamped, (int)(n / 2));
    free(a); free(b); free(ab); free(g2);
    fixture_free(&f);
}

/* Affine: weights (2a, 2b) with a+b = 0.5 are normalised to (a, b)/(0.5*2)... i.e. to the
 * same result as weights scaled to sum exactly 1. */
static void test_eval_affine_normalisation(void)
{
    fixture f;
    fixture_make(&f, 30, 20, 2, 6, 4);
    size_t n = 30 * 20;
    float *x = malloc(n * 4), *y = malloc(n * 4);
    const float w1[3] = { 0.8f, 0.6f, 0.6f }, w2[3] = { 0.4f, 0.3f, 0.3f };
    eval_weights(f.s, w1, 1, x);
    eval_weights(f.s, w2, 1, y);
    for (size_t k = 0; k < n; k++) ASSERT_NEAR(x[k], y[k], 1e-6);
    free(x); free(y);
    fixture_free(&f);
}

static void test_state_errors(void)
{
    fixture f;
    fixture_make(&f, 16, 16, 2, 4, 4);
    rig_state st;
    rig_error err;
    float out[256];
    rig_state_init(&st);
    ASSERT_EQ_INT(rig_state_set(&st, "anger", NAN, &err), RIG_ERANGE);
    ASSERT_STR_CONTAINS(err.msg, "anger");
    ASSERT_EQ_INT(rig_state_set(&st, "anger", 1.5f, &err), RIG_ERANGE);
    ASSERT_EQ_INT(rig_state_set(&st, "anger", -0.1f, &err), RIG_ERANGE);
    ASSERT_EQ_INT(rig_state_set(&st, "anger", INFINITY, &err), RIG_ERANGE);
    ASSERT_EQ_INT(rig_state_set(&st, "Anger", 0.5f, &err), RIG_EINVAL);
    ASSERT_OK(rig_state_set(&st, "anger", 0.5f, &err));
    ASSERT_EQ_INT(rig_state_set(&st, "anger", 0.2f, &err), RIG_EINVAL);
    ASSERT_STR_CONTAINS(err.msg, "twice");
    ASSERT_EQ_INT(rig_state_parse_assignment(&st, "fear=abc", &err), RIG_EINVAL);
    ASSERT_EQ_INT(rig_state_parse_assignment(&st, "fear=", &err), RIG_EINVAL);
    ASSERT_EQ_INT(rig_state_parse_assignment(&st, "=0.5", &err), RIG_EINVAL);
    /* "nan" is no decimal number: refused as text, as a timeline refuses it. */
    ASSERT_EQ_INT(rig_state_parse_assignment(&st, "fear=nan", &err), RIG_EINVAL);

    rig_state bad;
    rig_state_init(&bad);
    ASSERT_OK(rig_state_set(&bad, "sadness", 0.5f, NULL));
    ASSERT_EQ_INT(rig_eval(f.s, &bad, NULL, out, &err), RIG_ENOTFOUND);
    ASSERT_STR_CONTAINS(err.msg, "sadness");
    rig_state_init(&bad);
    bad.global_scale = 4.5f;
    ASSERT_EQ_INT(rig_eval(f.s, &bad, NULL, out, &err), RIG_ERANGE);
    ASSERT_STR_CONTAINS(err.msg, "global scale");
    bad.global_scale = NAN;
    ASSERT_EQ_INT(rig_eval(f.s, &bad, NULL, out, &err), RIG_ERANGE);
    /* A hand-made state with a duplicate or an out-of-range weight is refused too. */
    rig_state_init(&bad);
    bad.n = 2;
    strcpy(bad.names[0], "fear");
    strcpy(bad.names[1], "fear");
    bad.weights[0] = bad.weights[1] = 0.2f;
    ASSERT_EQ_INT(rig_eval(f.s, &bad, NULL, out, &err), RIG_EINVAL);
    bad.n = 1;
    bad.weights[0] = 2.0f;
    ASSERT_EQ_INT(rig_eval(f.s, &bad, NULL, out, &err), RIG_ERANGE);
    /* Global scale limits 0 and 4 are allowed. */
    rig_state_init(&bad);
    bad.global_scale = 0.0f;
    ASSERT_OK(rig_eval(f.s, &bad, NULL, out, &err));
    for (int i = 0; i < 256; i++) ASSERT_EQ_INT(out[i] == 0.0f, 1);
    bad.global_scale = 4.0f;
    ASSERT_OK(rig_eval(f.s, &bad, NULL, out, &err));
    ASSERT_NEAR(out[17], 4.0 * f.neutral.data[17], 1e-7);
    fixture_free(&f);
}

static void test_eval_sized(void)
{
    fixture f;
    fixture_make(&f, 40, 30, 2, 8, 6);
    rig_state st;
    rig_state_init(&st);
    ASSERT_OK(rig_state_set(&st, "fear", 0.6f, NULL));
    float *full = malloc(40 * 30 * 4), *down = malloc(13 * 10 * 4), *up = malloc(81 * 61 * 4);
    double *fd = malloc(40 * 30 * 8), *rd = malloc(13 * 10 * 8);
    ASSERT_OK(rig_eval(f.s, &st, NULL, full, NULL));
    ASSERT_OK(rig_eval_sized(f.s, &st, 13, 10, NULL, down, NULL));
    for (int i = 0; i < 40 * 30; i++) fd[i] = full[i];
    ref_area(fd, 40, 30, rd, 13, 10);
    for (int i = 0; i < 130; i++) ASSERT_NEAR(down[i], rd[i], 1e-6);
    ASSERT_OK(rig_eval_sized(f.s, &st, 81, 61, NULL, up, NULL));
    for (int y = 0; y < 61; y++)
        for (int x = 0; x < 81; x++) ASSERT_NEAR(up[y * 81 + x], ref_bilinear(full, 40, 30, 81, 61, x, y), 1e-6);
    free(full); free(down); free(up); free(fd); free(rd);
    fixture_free(&f);
}

static void test_transfer_onto_own_neutral_equals_eval(void)
{
    fixture f;
    fixture_make(&f, 36, 28, 3, 9, 7);
    for (int relative = 0; relative <= 1; relative++) {
        rig_subject *t = NULL;
        rig_error err;
        if (rig_transfer(f.s, &f.neutral, relative, NULL, &t, &err) < 0) test_fail_at(__FILE__, __LINE__, "%s", err.msg);
        const float w[3] = { 0.4f, 0.2f, 0.3f };
        float *a = malloc(36 * 28 * 4), *b = malloc(36 * 28 * 4);
        eval_weights(f.s, w, 1.1f, a);
        eval_weights(t, w, 1.1f, b);
        for (int i = 0; i < 36 * 28; i++) ASSERT_NEAR(a[i], b[i], 1e-6);
        free(a); free(b);
        rig_subject_free(t);
    }
    fixture_free(&f);
}

static void test_transfer_to_other_character(void)
{
    fixture f;
    fixture_make(&f, 32, 32, 3, 8, 8);
    rig_map c;
    ASSERT_OK(rig_map_alloc(&c, 32, 32, NULL));
    ref_fill_map(c.data, 32, 32, 77, 0.08f, 0.02f); /* a redder character */
    rig_subject *abs_s = NULL, *rel_s = NULL;
    ASSERT_OK(rig_transfer(f.s, &c, 0, NULL, &abs_s, NULL));
    ASSERT_OK(rig_transfer(f.s, &c, 1, NULL, &rel_s, NULL));
    /* Neutral of the result is the character's own map, exactly. */
    rig_state st;
    rig_state_init(&st);
    float *h = malloc(32 * 32 * 4);
    ASSERT_OK(rig_eval(abs_s, &st, NULL, h, NULL));
    ASSERT(memcmp(h, c.data, 32 * 32 * 4) == 0);
    /* Absolute: the same bias as the source. Relative: bias scaled by mu_c/mu_n. */
    double *muc = malloc(32 * 32 * 8), *mun = malloc(32 * 32 * 8), *lc = malloc(64 * 8), *ln = malloc(64 * 8);
    ref_local_stats(c.data, 32, 32, 3, muc, NULL);
    ref_local_stats(f.neutral.data, 32, 32, 3, mun, NULL);
    ref_area(muc, 32, 32, lc, 8, 8);
    ref_area(mun, 32, 32, ln, 8, 8);
    for (int i = 0; i < 3; i++)
        for (int k = 0; k < 64; k++) {
            ASSERT_NEAR(abs_s->dbias[i][k], f.s->dbias[i][k], 0);
            ASSERT_NEAR(rel_s->dbias[i][k], f.s->dbias[i][k] * lc[k] / ln[k], 1e-6);
        }
    /* Detail is the character's own. */
    for (int k = 0; k < 32 * 32; k++) ASSERT_NEAR(abs_s->detail[k], c.data[k] - muc[k], 1e-6);
    rig_error err;
    rig_map small;
    ASSERT_OK(rig_map_alloc(&small, 16, 32, NULL));
    memset(small.data, 0, 16 * 32 * 4);
    rig_subject *t = NULL;
    ASSERT_EQ_INT(rig_transfer(f.s, &small, 0, NULL, &t, &err), RIG_EINVAL);
    ASSERT_STR_CONTAINS(err.msg, "16x32");
    ASSERT(t == NULL);
    free(h); free(muc); free(mun); free(lc); free(ln);
    rig_map_free(&c);
    rig_map_free(&small);
    rig_subject_free(abs_s);
    rig_subject_free(rel_s);
    fixture_free(&f);
}

static void test_build_refuses_bad_maps(void)
{
    rig_map n, t;
    ASSERT_OK(rig_map_alloc(&n, 8, 8, NULL));
    ASSERT_OK(rig_map_alloc(&t, 8, 6, NULL));
    for (int i = 0; i < 64; i++) n.data[i] = 0.05f;
    for (int i = 0; i < 48; i++) t.data[i] = 0.05f;
    rig_target tg = { "anger", &t };
    rig_subject *s = NULL;
    rig_error err;
    ASSERT_EQ_INT(rig_subject_build(&n, NULL, &tg, 1, NULL, NULL, &s, &err), RIG_EINVAL);
    ASSERT_STR_CONTAINS(err.msg, "8x6");
    n.data[9] = NAN;
    ASSERT_EQ_INT(rig_subject_build(&n, NULL, NULL, 0, NULL, NULL, &s, &err), RIG_ERANGE);
    ASSERT_STR_CONTAINS(err.msg, "(1, 1)");
    n.data[9] = 2.0f;
    ASSERT_EQ_INT(rig_subject_build(&n, NULL, NULL, 0, NULL, NULL, &s, &err), RIG_ERANGE);
    n.data[9] = 0.05f;
    tg.name = "Bad-Name";
    ASSERT_EQ_INT(rig_subject_build(&n, NULL, &tg, 1, NULL, NULL, &s, &err), RIG_EINVAL);
    rig_build_params bp = { .basis_width = 16, .basis_height = 4 };
    ASSERT_EQ_INT(rig_subject_build(&n, NULL, NULL, 0, &bp, NULL, &s, &err), RIG_ERANGE);
    ASSERT(s == NULL);
    rig_map_free(&n);
    rig_map_free(&t);
}

static const test_case cases[] = {
    TEST(test_basis_full_resolution),
    TEST(test_basis_downsampled_integer),
    TEST(test_basis_downsampled_fractional),
    TEST(test_basis_radius_beyond_image),
    TEST(test_basis_default_size_is_256_capped),
    TEST(test_eval_matches_reference),
    TEST(test_eval_normalises_sums_above_one),
    TEST(test_eval_neutral_is_exact),
    TEST(test_eval_linear_in_weights),
    TEST(test_eval_affine_normalisation),
    TEST(test_state_errors),
    TEST(test_eval_sized),
    TEST(test_transfer_onto_own_neutral_equals_eval),
    TEST(test_transfer_to_other_character),
    TEST(test_build_refuses_bad_maps),
    { 0 },
};

int main(int argc, char **argv) { return test_main(cases, argc, argv); }
