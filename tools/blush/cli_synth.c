/* `blush synth`: writes a plausible synthetic subject (tools/synth/synth.c). */
#include <errno.h>
#include <inttypes.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cli.h"
#include "synth.h"

static void usage(FILE *f)
{
    fprintf(f,
            "usage: blush synth --out DIR [--size N] [--seed S] [--skin-type T] [--warp PX] [--mesh FILE.gltf] [--quiet]\n"
            "\n"
            "Writes a plausible synthetic subject laid out in the UV space of the face mesh:\n"
            "  DIR/neutral.exr             channels hemoglobin, melanin (neutral pose)\n"
            "  DIR/targets/<name>.exr      channel hemoglobin, for anger, disgust, fear, happiness,\n"
            "                              sadness, surprise, exercise, alcohol\n"
            "  DIR/subject.exr             the subject built from them (default radius, basis size)\n"
            "  DIR/*.png, DIR/targets/*.png  8-bit previews: hemoglobin in the colour map of\n"
            "                  docs/MODEL.md section 7 (Chd 0..0.08, colour bar), melanin\n"
            "                  grey (Cm 0..0.30 to black..white)\n"
            "DIR is created if missing (its parent must exist); files in it are replaced.\n"
            "\n"
            "options:\n"
            "  --out DIR       output folder (required)\n"
            "  --size N        side of the square maps, %d..%d (default %d)\n"
            "  --seed S        non-negative integer; the same seed gives the same bytes (default 1)\n"
            "  --skin-type T   Fitzpatrick type 1..6 (default %d): the melanin and blood ranges of\n"
            "                  docs/SYNTH.md, so the albedo falls in that type's ITA class\n"
            "  --quiet         no progress line on the terminal\n"
            "  --warp PX       misregistration of the targets in pixels, 0..64 (default max(1, N/256))\n"
            "  --mesh FILE     face mesh glTF (default <data>/face/ict_face.gltf: $BLUSH_DATA_DIR,\n"
            "                  else ../share/blush beside the program, else the source tree's\n"
            "                  data/; docs/FILES.md \"Data files\")\n"
            "  -h, --help      this text\n"
            "\n"
            "See docs/SYNTH.md for how the maps are made.\n",
            CLI_SYNTH_MIN_SIZE, CLI_SYNTH_MAX_SIZE, CLI_SYNTH_DEFAULT_SIZE, CLI_SYNTH_DEFAULT_SKIN_TYPE);
}

static void on_progress(void *ctx, double f) { cli_progress_update((cli_progress *)ctx, f); }

int cli_synth_main(int argc, char **argv)
{
    if (cli_wants_help(argc, argv)) {
        usage(stdout);
        return CLI_OK;
    }
    const char *out = NULL, *mesh = NULL;
    long size = CLI_SYNTH_DEFAULT_SIZE;
    uint64_t seed = 1;
    double warp = -1.0;
    long skin_type = CLI_SYNTH_DEFAULT_SKIN_TYPE;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        int has = i + 1 < argc;
        if (!strcmp(a, "--out") || !strcmp(a, "--size") || !strcmp(a, "--seed") || !strcmp(a, "--warp") ||
            !strcmp(a, "--mesh") || !strcmp(a, "--skin-type")) {
            if (!has) return cli_usage_error("synth", "%s needs a value", a);
            const char *v = argv[++i];
            if (!strcmp(a, "--out")) {
                if (!*v) return cli_usage_error("synth", "--out needs a folder name");
                out = v;
            } else if (!strcmp(a, "--mesh")) {
                mesh = v;
            } else if (!strcmp(a, "--skin-type")) {
                if (cli_parse_int(v, 1, CLI_SYNTH_SKIN_TYPES, &skin_type) < 0)
                    return cli_usage_error("synth", "--skin-type \"%s\" is not a Fitzpatrick type 1..%d", v,
                                           CLI_SYNTH_SKIN_TYPES);
            } else if (!strcmp(a, "--size")) {
                if (cli_parse_int(v, CLI_SYNTH_MIN_SIZE, CLI_SYNTH_MAX_SIZE, &size) < 0)
                    return cli_usage_error("synth", "--size \"%s\" is not an integer in %d..%d", v,
                                           CLI_SYNTH_MIN_SIZE, CLI_SYNTH_MAX_SIZE);
            } else if (!strcmp(a, "--seed")) {
                char *end;
                if (!*v || *v == '-' || *v == '+') return cli_usage_error("synth", "--seed \"%s\" is not a non-negative integer", v);
                errno = 0;
                unsigned long long s = strtoull(v, &end, 10);
                if (errno || *end) return cli_usage_error("synth", "--seed \"%s\" is not a non-negative integer", v);
                seed = (uint64_t)s;
            } else {
                if (cli_parse_float(v, 0.0, 64.0, &warp) < 0)
                    return cli_usage_error("synth", "--warp \"%s\" is not a number in 0..64", v);
            }
        } else if (!strcmp(a, "--quiet")) {
            cli_progress_quiet();
        } else {
            return cli_usage_error("synth", "unknown argument \"%s\"", a);
        }
    }
    if (!out) return cli_usage_error("synth", "--out DIR is required");

    cli_progress pr;
    cli_progress_begin(&pr, "synth");
    cli_synth_params p;
    memset(&p, 0, sizeof p);
    p.size = (int)size;
    p.seed = seed;
    p.warp_px = (float)warp;
    p.mesh = mesh;
    p.skin_type = (int)skin_type;
    p.progress = on_progress;
    p.progress_ctx = &pr;
    char err[RIG_ERRMSG_MAX];
    int rc = cli_synth_write(out, &p, cli_pool(), err, sizeof err);
    cli_progress_end(&pr);
    if (rc < 0) {
        cli_error("synth: %s", err);
        return CLI_FAIL;
    }
    return CLI_OK;
}
