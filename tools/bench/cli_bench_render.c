/* blush bench render: milliseconds per frame of the renderer, and the cost
 * of the appearance rig itself (hemoglobin from the basis vs Hn as a plain
 * texture), side by side in one run — the paper's "negligible cost". */
#include "cli.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "rnd.h"

static const char bench_render_help[] =
    "usage: blush bench render [--subject S.exr] [--frames K] [--sizes N,N...] [--quick]\n"
    "                          [--platform auto|device|surfaceless] [--json]\n"
    "Renders frames at each size (default 512 and 1024 square) with 1 and 5 heads:\n"
    "  full        blend shapes + rig hemoglobin + SSS + specular\n"
    "  no-sss      without the two SSS passes\n"
    "  no-spec     without the specular term\n"
    "  bare        neither\n"
    "  static-hb   full, but hemoglobin read from Hn as a static texture (no rig)\n"
    "  no-aa       full without the 4x MSAA (one sample per pixel)\n"
    "  no-parts    full without the eyes and mouth (skin only)\n"
    "'full' is everything a frame has by default: eyes and mouth, 4x MSAA, Neutral tone map.\n"
    "Frames alternate between two states (anger 0.8 / happiness 0.7) so every frame\n"
    "re-blends and re-uploads the combined basis; the frame cache is off. Each figure\n"
    "is the median over K frames (default 5) after one warm-up frame, wall time of\n"
    "rnd_render including the readback. 'rig cost' = full - static-hb.\n"
    "Without --subject a 1024x1024 synthetic subject with 8 bases is made in memory.\n";

static rig_subject *bench_subject(rig_error *err)
{
    const int W = 1024;
    static const char *const names[8] = { "anger", "disgust", "fear", "happiness",
                                          "sadness", "surprise", "exercise", "alcohol" };
    rig_map n = { 0 }, m = { 0 }, t[8];
    memset(t, 0, sizeof t);
    rig_target tg[8];
    rig_subject *s = NULL;
    if (rig_map_alloc(&n, W, W, err) < 0 || rig_map_alloc(&m, W, W, err) < 0) goto done;
    uint32_t seed = 99;
    for (int i = 0; i < W * W; i++) {
        seed = seed * 1664525u + 1013904223u;
        float noise = (float)(seed >> 8) / 16777216.0f - 0.5f;
        n.data[i] = 0.05f + 0.01f * noise + 0.01f * sinf((float)(i % W) * 0.01f);
        m.data[i] = 0.03f;
    }
    for (int k = 0; k < 8; k++) {
        if (rig_map_alloc(&t[k], W, W, err) < 0) goto done;
        float f = 0.6f + 0.15f * (float)k;
        for (int i = 0; i < W * W; i++) t[k].data[i] = n.data[i] * f + 0.002f * (float)k;
        tg[k].name = names[k];
        tg[k].map = &t[k];
    }
    rig_build_params bp = { .name = "bench" };
    rig_subject_build(&n, &m, tg, 8, &bp, cli_pool(), &s, err);
done:
    rig_map_free(&n);
    rig_map_free(&m);
    for (int k = 0; k < 8; k++) rig_map_free(&t[k]);
    return s;
}

typedef struct row {
    int size, heads;
    const char *mode;
    double ms;
} row;

int cli_bench_render_main(int argc, char **argv)
{
    int json = 0, frames = 5;
    int sizes[4] = { 512, 1024 }, nsizes = 2;
    const char *subj = NULL;
    rnd_options opt = { .no_frame_cache = 1, .quiet = 1 };
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        long l;
        if (!strcmp(a, "--json")) json = 1;
        else if (!strcmp(a, "--help") || !strcmp(a, "-h")) {
            fputs(bench_render_help, stdout);
            return CLI_OK;
        } else if (!strcmp(a, "--frames") && v && cli_parse_int(v, 1, 1000, &l) == 0) {
            frames = (int)l;
            i++;
        } else if (!strcmp(a, "--subject") && v) {
            subj = v;
            i++;
        } else if (!strcmp(a, "--quick")) {
            sizes[0] = 256;
            nsizes = 1;
            frames = 2;
        } else if (!strcmp(a, "--sizes") && v) {
            nsizes = 0;
            char buf[128];
            snprintf(buf, sizeof buf, "%s", v);
            for (char *tok = strtok(buf, ","); tok && nsizes < 4; tok = strtok(NULL, ",")) {
                if (cli_parse_int(tok, 16, RND_MAX_SIDE, &l) < 0)
                    return cli_usage_error("bench render", "--sizes \"%s\": sides 16-%d", v, RND_MAX_SIDE);
                sizes[nsizes++] = (int)l;
            }
            if (!nsizes) return cli_usage_error("bench render", "--sizes \"%s\" is empty", v);
            i++;
        } else if (!strcmp(a, "--platform") && v) {
            if (!strcmp(v, "auto")) opt.platform = RND_PLATFORM_AUTO;
            else if (!strcmp(v, "device")) opt.platform = RND_PLATFORM_DEVICE;
            else if (!strcmp(v, "surfaceless")) opt.platform = RND_PLATFORM_SURFACELESS;
            else return cli_usage_error("bench render", "--platform \"%s\"", v);
            i++;
        } else {
            return cli_usage_error("bench render", "unknown or bad option \"%s\"", a);
        }
    }
    rig_error err;
    err.msg[0] = 0;
    char msg[1024] = "";
    rig_subject *s = NULL;
    rnd_renderer *r = NULL;
    uint8_t *rgb = NULL;
    double *t = calloc((size_t)frames, sizeof *t);
#define NMODES 7
    row rows[4 * 2 * NMODES];
    int nrows = 0, rc = CLI_FAIL;
    if (subj ? rig_subject_read(subj, &s, &err) < 0 : !(s = bench_subject(&err))) {
        cli_error("bench render: %s", err.msg);
        free(t);
        return CLI_FAIL;
    }
    if (rnd_renderer_create(&opt, &r, msg, sizeof msg) < 0 || rnd_renderer_init_gl(r, msg, sizeof msg) < 0) goto fail;
    int maxs = 0;
    for (int i = 0; i < nsizes; i++) maxs = sizes[i] > maxs ? sizes[i] : maxs;
    rgb = malloc((size_t)maxs * maxs * 3);
    if (!rgb) {
        snprintf(msg, sizeof msg, "out of memory");
        goto fail;
    }
    rig_state sa, sb;
    rig_state_init(&sa);
    rig_state_init(&sb);
    int has_a = rig_subject_find_basis(s, "anger") >= 0, has_h = rig_subject_find_basis(s, "happiness") >= 0;
    if (has_a) rig_state_set(&sa, "anger", 0.8f, NULL);
    if (has_h) rig_state_set(&sb, "happiness", 0.7f, NULL);
    if (!has_a && !has_h && s->nbases > 0) {
        rig_state_set(&sa, s->basis_names[0], 0.8f, NULL);
        rig_state_set(&sb, s->basis_names[s->nbases - 1], 0.5f, NULL);
    }
    static const char *const modes[NMODES] = { "full", "no-sss", "no-spec", "bare", "static-hb", "no-aa", "no-parts" };
    for (int si = 0; si < nsizes; si++)
        for (int heads = 1; heads <= 5; heads += 4)
            for (int mi = 0; mi < NMODES; mi++) {
                rnd_view v = { .width = sizes[si], .height = sizes[si], .heads = heads };
                v.no_sss = mi == 1 || mi == 3;
                v.no_specular = mi == 2 || mi == 3;
                v.static_hemoglobin = mi == 4;
                v.msaa = mi == 5 ? 1 : 0;
                v.hide_parts = mi == 6;
                for (int f = -1; f < frames; f++) {
                    double t0 = cli_now();
                    if (rnd_render(r, s, (f & 1) ? &sb : &sa, &v, rgb, msg, sizeof msg) < 0) goto fail;
                    if (f >= 0) t[f] = (cli_now() - t0) * 1e3;
                }
                rows[nrows++] = (row){ sizes[si], heads, modes[mi], cli_median(t, frames) };
            }
    if (json) {
        printf("{\"benchmark\":\"render\",\"platform\":\"%s\",\"gl_renderer\":\"%s\",\"frames\":%d,\"rows\":[",
               rnd_renderer_platform(r), rnd_renderer_gl_renderer(r), frames);
        for (int i = 0; i < nrows; i++)
            printf("%s{\"size\":%d,\"heads\":%d,\"mode\":\"%s\",\"ms\":%.3f}", i ? "," : "", rows[i].size,
                   rows[i].heads, rows[i].mode, rows[i].ms);
        printf("],\"rig_cost\":[");
        int first = 1;
        for (int i = 0; i + NMODES - 1 < nrows; i += NMODES) {
            printf("%s{\"size\":%d,\"heads\":%d,\"full_ms\":%.3f,\"static_ms\":%.3f,\"rig_ms\":%.3f,\"rig_fraction\":%.4f,"
                   "\"msaa_ms\":%.3f,\"parts_ms\":%.3f}",
                   first ? "" : ",", rows[i].size, rows[i].heads, rows[i].ms, rows[i + 4].ms,
                   rows[i].ms - rows[i + 4].ms, (rows[i].ms - rows[i + 4].ms) / rows[i].ms, rows[i].ms - rows[i + 5].ms,
                   rows[i].ms - rows[i + 6].ms);
            first = 0;
        }
        printf("]}\n");
    } else {
        printf("renderer: EGL %s, GL_RENDERER %s\n", rnd_renderer_platform(r), rnd_renderer_gl_renderer(r));
        printf("subject %s %dx%d, basis %dx%d; median of %d frames, ms per frame (incl. readback)\n\n", s->name,
               s->width, s->height, s->basis_width, s->basis_height, frames);
        printf("%6s %5s %9s %9s %9s %9s %10s %9s %9s %9s %8s %8s %8s\n", "size", "heads", "full", "no-sss", "no-spec",
               "bare", "static-hb", "no-aa", "no-parts", "rig cost", "MSAA", "parts", "fps");
        for (int i = 0; i + NMODES - 1 < nrows; i += NMODES)
            printf("%6d %5d %9.2f %9.2f %9.2f %9.2f %10.2f %9.2f %9.2f %8.1f%% %7.1f%% %7.1f%% %8.1f\n", rows[i].size,
                   rows[i].heads, rows[i].ms, rows[i + 1].ms, rows[i + 2].ms, rows[i + 3].ms, rows[i + 4].ms,
                   rows[i + 5].ms, rows[i + 6].ms, 100.0 * (rows[i].ms - rows[i + 4].ms) / rows[i].ms,
                   100.0 * (rows[i].ms - rows[i + 5].ms) / rows[i].ms, 100.0 * (rows[i].ms - rows[i + 6].ms) / rows[i].ms,
                   1e3 / rows[i].ms);
    }
    rc = CLI_OK;
    goto done;
fail:
    cli_error("bench render: %s", msg);
done:
    if (r && s) rnd_renderer_forget_subject(r, s);
    rnd_renderer_destroy(r);
    rig_subject_free(s);
    free(rgb);
    free(t);
    return rc;
}

