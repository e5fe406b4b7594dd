/* The numerical stress suite in ctest: every case of tools/bench/stress.c, a few
 * hundred random states each, against the double-precision definition. */
#include "stress.h"
#include "test.h"

static void test_stress_suite(void)
{
    cli_stress_report rep;
    ASSERT_OK(cli_stress_run(200, 1, 1, 25, &rep, stdout));
    fflush(stdout);
    printf("  %d cases, %d refused, %d evaluations, %lld outputs, max rel err %.3g (bound %.3g) in %s\n", rep.cases,
           rep.refused, rep.evaluations, rep.pixels, rep.max_rel_err, rep.bound, rep.worst_case);
    if (rep.failures) test_fail_at(__FILE__, __LINE__, "%d failures; first: %s", rep.failures, rep.first_failure);
    ASSERT_EQ_INT(rep.nonfinite, 0);
    ASSERT_EQ_INT(rep.negative, 0);
    ASSERT_EQ_INT(rep.neutral_inexact, 0);
    ASSERT_EQ_INT(rep.basis_out_of_range, 0);
    ASSERT_EQ_INT(rep.refused, 2);
    ASSERT_LE(rep.max_rel_err, rep.bound);
    ASSERT_GT(rep.evaluations, 1000);
    /* CI machines have llvmpipe: the GPU path is checked there too. */
    printf("  GPU: %d evaluations compared, max |GPU - CPU| %.3g\n", rep.gpu_evaluations, rep.gpu_max_abs_err);
    ASSERT_GT(rep.gpu_evaluations, 20);
    ASSERT_LE(rep.gpu_max_abs_err, 1e-4);
}

static const test_case cases[] = {
    TEST(test_stress_suite),
    { 0 },
};

int main(int argc, char **argv) { return test_main(cases, argc, argv); }
