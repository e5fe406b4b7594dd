/* blush bench NAME: benchmarks that measure figures and ratios side by side
 * in one run. Speed targets live here, never in timed unit tests. */
#include "cli.h"

#include <stdlib.h>
#include <string.h>

static const cli_command benches[] = {
    { "eval", cli_bench_eval_main, "fused CPU evaluation vs memcpy and an OpenCV composition" },
    { "stats", cli_bench_stats_main, "local statistics vs radius, vs OpenCV filter2D" },
    { "stress", cli_bench_stress_main, "numerical stress: degenerate maps, many random states" },
    { "render", cli_bench_render_main, "GPU frames: ms per frame, SSS/specular on/off, rig cost" },
    { "skin", cli_bench_skin_main, "skin model vs Monte Carlo, LUT size vs error, table build time" },
    { "capture", cli_bench_capture_main, "photo to maps stage by stage, infer on a map and a video frame" },
    { "unmix", cli_bench_unmix_main, "unmix's fast path vs the exhaustive reference: time, ratio, residuals" },
    { "pareto", cli_bench_pareto_main, "every time/accuracy knob: error vs time, Pareto fronts, CSV/JSON/SVG" },
    { NULL, NULL, NULL },
};

int cli_bench_main(int argc, char **argv)
{
    if (argc < 2 || !strcmp(argv[1], "--help") || !strcmp(argv[1], "-h")) {
        FILE *f = argc < 2 ? stderr : stdout;
        fprintf(f, "usage: blush bench NAME [--json] [options]\n\nbenchmarks:\n");
        for (const cli_command *c = benches; c->name; c++) fprintf(f, "  %-8s %s\n", c->name, c->summary);
        return argc < 2 ? CLI_USAGE : CLI_OK;
    }
    for (const cli_command *c = benches; c->name; c++)
        if (!strcmp(argv[1], c->name)) return c->main(argc - 1, argv + 1);
    cli_error("bench: unknown benchmark \"%s\" (try blush bench --help)", argv[1]);
    return CLI_USAGE;
}

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return x < y ? -1 : x > y;
}

double cli_median(double *v, int n)
{
    qsort(v, (size_t)n, sizeof *v, cmp_double);
    return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}
