/* blush — the offline tool. */
#include <stdio.h>
#include <string.h>

#include "cli.h"

static const cli_command commands[] = {
    { "synth", cli_synth_main, "write a plausible synthetic subject" },
    { "build", cli_build_main, "build a subject file from a neutral and target maps" },
    { "eval", cli_eval_main, "evaluate a rig state to a hemoglobin map (and albedo)" },
    { "transfer", cli_transfer_main, "transfer a subject's rig onto another neutral map" },
    { "info", cli_info_main, "describe a subject file" },
    { "skin", cli_skin_main, "the skin colour model at one point" },
    { "lut", cli_lut_main, "write the skin colour lookup table" },
    { "unmix", cli_unmix_main, "colour photograph to melanin and hemoglobin maps" },
    { "capture", cli_capture_main, "ordinary photos of a face to melanin and hemoglobin maps in UV" },
    { "infer", cli_infer_main, "the state (weights, global scale) back from a map, photos or a video" },
    { "render", cli_render_main, "render frames of the face with the appearance rig (EGL, headless)" },
    { "look", cli_look_main, "render each skin type and measure the written PNGs (colour, blush, seams)" },
    { "bench", cli_bench_main, "benchmarks, measured side by side" },
    { NULL, NULL, NULL },
};

static void usage(FILE *f)
{
    fprintf(f, "usage: blush COMMAND [options]   (blush COMMAND --help for details)\n\ncommands:\n");
    for (const cli_command *c = commands; c->name; c++) fprintf(f, "  %-10s %s\n", c->name, c->summary);
}

int main(int argc, char **argv)
{
    rig_tune_allocator();
    if (argc < 2) {
        usage(stderr);
        return CLI_USAGE;
    }
    if (!strcmp(argv[1], "--help") || !strcmp(argv[1], "-h")) {
        usage(stdout);
        return CLI_OK;
    }
    if (!strcmp(argv[1], "--version")) {
        printf("blush %s\n", BLUSH_VERSION);
        return CLI_OK;
    }
    for (const cli_command *c = commands; c->name; c++)
        if (!strcmp(argv[1], c->name)) return c->main(argc - 1, argv + 1);
    cli_error("unknown command \"%s\" (try blush --help)", argv[1]);
    return CLI_USAGE;
}
