/* The transport solver against the Monte Carlo reference (tools/ref/skin_mc.c),
 * with few photons: tolerances come from the Monte Carlo standard error.
 * `blush bench skin` runs the full comparison with many more photons. */
#include "test.h"

#include "rig.h"
#include "skin_mc.h"
#include "skin.h"

/* |AD - MC| <= 4 standard errors (a false failure about once in 16 000
 * comparisons) plus 0.5 % of R for the solver's own discretisation
 * (measured AD default vs 4× the directions: < 0.3 %). */
static void compare(double lambda, long photons)
{
    static const double cms[] = { 0, 0.02, 0.2, 0.5 }, chds[] = { 0, 0.05, 0.32 };
    skin_mc_point pts[12];
    skin_optics o[12];
    rig_error err;
    for (int a = 0; a < 4; a++)
        for (int b = 0; b < 3; b++) {
            skin_params p;
            skin_params_default(&p, cms[a], chds[b]);
            ASSERT_OK(skin_optics_at(&p, lambda, &o[a * 3 + b], &err));
            pts[a * 3 + b].mua_epi = o[a * 3 + b].mua_epi;
            pts[a * 3 + b].mua_derm = o[a * 3 + b].mua_derm;
        }
    rig_pool *pool = NULL;
    ASSERT_OK(rig_pool_create(2, &pool, &err));
    skin_mc_config cfg = { o[0].musp_epi, o[0].musp_derm, 0, 0, 0, photons, 42 };
    skin_mc_result res[12];
    ASSERT_OK(skin_mc_run(&cfg, pts, 12, pool, res));
    for (int i = 0; i < 12; i++) {
        double ad = skin_slab_reflectance(&o[i], 0);
        fprintf(stderr, "  %g nm mua %.4g/%.4g: MC %.5f ± %.5f, AD %.5f\n", lambda, pts[i].mua_epi, pts[i].mua_derm,
               res[i].r, res[i].se, ad);
        ASSERT_GT(res[i].se, 0);
        ASSERT_LE(fabs(ad - res[i].r), 4 * res[i].se + 0.005 * ad);
    }
    rig_pool_destroy(pool);
}

static void test_solver_vs_mc_blue(void) { compare(450, 6000); }
static void test_solver_vs_mc_green(void) { compare(560, 6000); }
static void test_solver_vs_mc_red(void) { compare(660, 4000); }

static void test_mc_deterministic(void)
{
    rig_error err;
    skin_mc_point pt[2] = { { 0.5, 0.1 }, { 5, 1 } };
    skin_mc_config cfg = { 7.0, 3.5, 0, 0, 0, 5000, 9 };
    skin_mc_result a[2], b[2], c[2];
    rig_pool *pool = NULL;
    ASSERT_OK(rig_pool_create(2, &pool, &err));
    ASSERT_OK(skin_mc_run(&cfg, pt, 2, NULL, a));
    ASSERT_OK(skin_mc_run(&cfg, pt, 2, pool, b));
    ASSERT_OK(skin_mc_run(&cfg, pt, 1, pool, c)); /* fewer points: same walks */
    for (int i = 0; i < 2; i++) {
        ASSERT_NEAR(a[i].r, b[i].r, 0);
        ASSERT_NEAR(a[i].se, b[i].se, 0);
    }
    ASSERT_NEAR(c[0].r, a[0].r, 0);
    cfg.seed = 10;
    ASSERT_OK(skin_mc_run(&cfg, pt, 2, pool, c));
    ASSERT(c[0].r != a[0].r);
    /* More absorption, less light; and R within (0, 1 - Rspec). */
    ASSERT_LT(a[1].r, a[0].r);
    ASSERT_GT(a[1].r, 0);
    ASSERT_LT(a[0].r, 1 - (0.4 / 2.4) * (0.4 / 2.4));
    /* Refusals. */
    skin_mc_point zero = { 0.1, 0 };
    ASSERT_EQ_INT(skin_mc_run(&cfg, &zero, 1, pool, c), RIG_EINVAL);
    skin_mc_point nanp = { NAN, 0.1 };
    ASSERT_EQ_INT(skin_mc_run(&cfg, &nanp, 1, pool, c), RIG_EINVAL);
    rig_pool_destroy(pool);
}

static const test_case cases[] = {
    TEST(test_solver_vs_mc_blue),
    TEST(test_solver_vs_mc_green),
    TEST(test_solver_vs_mc_red),
    TEST(test_mc_deterministic),
    { 0 },
};

int main(int argc, char **argv) { return test_main(cases, argc, argv); }
