/* blush bench stress: the numerical stress suite with many more states. */
#include <string.h>

#include "cli.h"
#include "stress.h"

int cli_bench_stress_main(int argc, char **argv)
{
    long states = 5000, seed = 1;
    int json = 0;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--json")) json = 1;
        else if (!strcmp(argv[i], "--states") && i + 1 < argc && cli_parse_int(argv[i + 1], 1, 1000000, &states) == 0) i++;
        else if (!strcmp(argv[i], "--seed") && i + 1 < argc && cli_parse_int(argv[i + 1], 0, 1L << 30, &seed) == 0) i++;
        else if (!strcmp(argv[i], "--help")) {
            printf("usage: blush bench stress [--states N] [--seed S] [--json]\n"
                   "Degenerate and extreme maps (constant, 1e-7 noise, large offset with tiny variance, spikes,\n"
                   "denormals, range limits, r = 1 and r >= size, 1x1, 1xN, 16384x1, 1x16384), each with the\n"
                   "fixed edge states and N random states, every output checked finite, >= 0 and against the\n"
                   "double-precision definition; invalid maps must be refused.\n");
            return CLI_OK;
        } else return cli_usage_error("bench stress", "unknown or bad option \"%s\"", argv[i]);
    }
    cli_stress_report rep;
    double t0 = cli_now();
    if (cli_stress_run((int)states, (uint64_t)seed, 1, 10, &rep, json ? NULL : stdout) < 0) {
        cli_error("bench stress: out of memory");
        return CLI_FAIL;
    }
    double t = cli_now() - t0;
    if (json) {
        printf("{\"cases\":%d,\"refused\":%d,\"evaluations\":%d,\"outputs\":%lld,\"nonfinite\":%d,\"negative\":%d,"
               "\"neutral_inexact\":%d,\"max_rel_err\":%.4g,\"bound\":%.4g,\"gpu_evaluations\":%d,\"gpu_max_abs_err\":%.4g,"
               "\"failures\":%d,\"seconds\":%.2f}\n",
               rep.cases, rep.refused, rep.evaluations, rep.pixels, rep.nonfinite, rep.negative, rep.neutral_inexact,
               rep.max_rel_err, rep.bound, rep.gpu_evaluations, rep.gpu_max_abs_err, rep.failures, t);
    } else {
        printf("blush bench stress: %d cases (%d invalid, refused), %d evaluations, %lld outputs in %.1f s\n",
               rep.cases, rep.refused, rep.evaluations, rep.pixels, t);
        printf("  non-finite %d, negative %d, neutral not exact %d, basis out of range %d\n", rep.nonfinite,
               rep.negative, rep.neutral_inexact, rep.basis_out_of_range);
        printf("  max |f32 - f64| / term size = %.3g (bound %.3g) in \"%s\"\n", rep.max_rel_err, rep.bound, rep.worst_case);
        printf("  GPU (UV mode): %d evaluations compared, max |GPU - CPU| = %.3g (contract 1e-4)\n", rep.gpu_evaluations,
               rep.gpu_max_abs_err);
        if (rep.failures) printf("  FAILED: %d violations; first: %s\n", rep.failures, rep.first_failure);
        else printf("  all checks passed\n");
    }
    return rep.failures ? CLI_FAIL : CLI_OK;
}
