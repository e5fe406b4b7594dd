/* blush bench render: milliseconds per frame of the renderer, and the cost
 * of the appearance rig itself (hemoglobin from the basis vs Hn as a plain
 * texture), side by side in one run — the paper's "negligible cost". */
#include "cli.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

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
    "  held        full in the same state as the frame before (drawn untimed first), so\n"
    "              the rig is not re-evaluated; 'held - static-hb' is the rig's cost\n"
    "              between state changes\n"
    "  rig-frag    full, with the rig's basis sampled per fragment (bilinear, the\n"
    "              reference) instead of per vertex; 'rig-frag - static-hb' is what\n"
    "              the rig cost before it moved to the vertices\n"
    "'full' is everything a frame has by default: eyes and mouth, 4x MSAA, Neutral tone map.\n"
    "The configurations are interleaved: each of K rounds (default 15) renders every\n"
    "configuration once, in a shuffled order, after one warm-up round. Each render\n"
    "that uses the rig gets the other of two states than the render before (anger 0.8,\n"
    "and anger 0.8 + exercise 0.6: one expression, two colours), so it re-evaluates\n"
    "the rig while every configuration draws the same shapes; the frame cache is off.\n"
    "Times are wall time of rnd_render including the readback: each column is the\n"
    "median over the rounds, and 'rig cost', 'MSAA' and 'parts' are the median of the\n"
    "per-round paired differences full - static-hb, full - no-aa and full - no-parts,\n"
    "as a fraction of the median full frame, with the quartiles of that difference in\n"
    "brackets (the spread the load leaves). The same tables follow\n"
    "in process CPU time (every llvmpipe thread), which load stretches far less.\n"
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

#define NMODES 9
static const char *const modes[NMODES] = { "full",      "no-sss", "no-spec",  "bare",    "static-hb",
                                           "no-aa",     "no-parts", "held",   "rig-frag" };

/* One (size, heads) configuration: per mode the median and quartiles of
 * its frame time, and of the paired difference full - mode taken within
 * the same round (a load spike that hits a round hits both sides). */
typedef struct row {
    int size, heads;
    double med[NMODES], p25[NMODES], p75[NMODES];
    double d_med[NMODES], d_p25[NMODES], d_p75[NMODES];
    double c_med[NMODES], cd_med[NMODES], cd_p25[NMODES], cd_p75[NMODES]; /* the same in process CPU time */
    double h_med, h_p25, h_p75, ch_med, ch_p25, ch_p75; /* held - static-hb: the rig between state changes */
    double f_med, f_p25, f_p75, cf_med, cf_p25, cf_p75; /* rig-frag - static-hb: the per-fragment rig */
} row;

/* CPU time of the whole process, every llvmpipe thread included: the
 * work a frame takes, which a loaded machine stretches much less than
 * wall time (it does not count time spent waiting for a core). */
static double cpu_ms(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
    return (double)ts.tv_sec * 1e3 + (double)ts.tv_nsec * 1e-6;
}

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return x < y ? -1 : x > y;
}

/* Linear-interpolated quantile q of v[0..n) (v is sorted in place). */
static double quantile(double *v, int n, double q)
{
    qsort(v, (size_t)n, sizeof *v, cmp_double);
    double at = q * (double)(n - 1);
    int lo = (int)floor(at), hi = lo + 1 < n ? lo + 1 : lo;
    return v[lo] + (v[hi] - v[lo]) * (at - (double)lo);
}

static void stats3(const double *v, int n, double *scratch, double *med, double *p25, double *p75)
{
    memcpy(scratch, v, (size_t)n * sizeof *v);
    *p25 = quantile(scratch, n, 0.25);
    *med = quantile(scratch, n, 0.5);
    *p75 = quantile(scratch, n, 0.75);
}

/* Median and quartiles of the per-round difference mode a - mode b. */
static void paired(const double *t, int frames, int a, int b, double *d, double *scratch, double *med, double *p25,
                   double *p75)
{
    for (int f = 0; f < frames; f++) d[f] = t[(size_t)f * NMODES + a] - t[(size_t)f * NMODES + b];
    stats3(d, frames, scratch, med, p25, p75);
}

static void view_for(rnd_view *v, int size, int heads, int mi)
{
    memset(v, 0, sizeof *v);
    v->width = size;
    v->height = size;
    v->heads = heads;
    v->no_sss = mi == 1 || mi == 3;
    v->no_specular = mi == 2 || mi == 3;
    v->static_hemoglobin = mi == 4;
    v->msaa = mi == 5 ? 1 : 0;
    v->hide_parts = mi == 6;
    v->rig_per_fragment = mi == 8;
}

int cli_bench_render_main(int argc, char **argv)
{
    int json = 0, frames = 15;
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
        } else if (!strcmp(a, "--frames") && v && cli_parse_int(v, 2, 1000, &l) == 0) {
            frames = (int)l;
            i++;
        } else if (!strcmp(a, "--subject") && v) {
            subj = v;
            i++;
        } else if (!strcmp(a, "--quick")) {
            sizes[0] = 256;
            nsizes = 1;
            frames = 3;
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
    double *t = calloc((size_t)frames * NMODES, sizeof *t), *tc = calloc((size_t)frames * NMODES, sizeof *tc),
           *d = calloc((size_t)frames, sizeof *d),
           *scratch = calloc((size_t)frames, sizeof *scratch);
    row rows[4 * 2];
    int nrows = 0, rc = CLI_FAIL;
    if (!t || !tc || !d || !scratch) {
        cli_error("bench render: out of memory");
        free(t);
        free(tc);
        free(d);
        free(scratch);
        return CLI_FAIL;
    }
    if (subj ? rig_subject_read(subj, &s, &err) < 0 : !(s = bench_subject(&err))) {
        cli_error("bench render: %s", err.msg);
        free(t);
        free(tc);
        free(d);
        free(scratch);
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
    rig_state st[2];
    rig_state_init(&st[0]);
    rig_state_init(&st[1]);
    /* Two states with the same expression and different colour: every
     * rig-using render re-evaluates the rig, while the blend shapes (and so
     * the fragments drawn) stay the same in every configuration, so a
     * paired difference measures the rig and not the expression. Exercise
     * drives no shapes (docs/RENDER.md); without it, the global scale. */
    const char *first = rig_subject_find_basis(s, "anger") >= 0 ? "anger" : s->nbases > 0 ? s->basis_names[0] : NULL;
    if (first) {
        rig_state_set(&st[0], first, 0.8f, NULL);
        rig_state_set(&st[1], first, 0.8f, NULL);
    }
    if (rig_subject_find_basis(s, "exercise") >= 0 && (!first || strcmp(first, "exercise")))
        rig_state_set(&st[1], "exercise", 0.6f, NULL);
    else
        st[1].global_scale = 1.1f;
    uint32_t seed = 12345;
    int flip = 0; /* the state the next rig-using render gets */
    for (int si = 0; si < nsizes; si++)
        for (int heads = 1; heads <= 5; heads += 4) {
            row *w = &rows[nrows++];
            w->size = sizes[si];
            w->heads = heads;
            for (int f = -1; f < frames; f++) {
                int order[NMODES];
                for (int i = 0; i < NMODES; i++) order[i] = i;
                for (int i = NMODES - 1; i > 0; i--) { /* Fisher-Yates with a fixed LCG: reproducible */
                    seed = seed * 1664525u + 1013904223u;
                    int j = (int)((seed >> 8) % (uint32_t)(i + 1)), x = order[i];
                    order[i] = order[j];
                    order[j] = x;
                }
                for (int oi = 0; oi < NMODES; oi++) {
                    int mi = order[oi];
                    rnd_view v;
                    view_for(&v, sizes[si], heads, mi);
                    /* The static-hb render ignores the state's colour but
                     * still blends its shapes; it takes the state the
                     * rig-using renders are not using now. */
                    const rig_state *use = mi == 4 ? &st[flip ^ 1] : &st[flip];
                    if (mi != 4) flip ^= 1;
                    /* held: full, in the state of the render just before
                     * it (drawn untimed first), as between state changes. */
                    if (mi == 7 && rnd_render(r, s, use, &v, rgb, msg, sizeof msg) < 0) goto fail;
                    double t0 = cli_now(), c0 = cpu_ms();
                    if (rnd_render(r, s, use, &v, rgb, msg, sizeof msg) < 0) goto fail;
                    if (f >= 0) {
                        t[(size_t)f * NMODES + mi] = (cli_now() - t0) * 1e3;
                        tc[(size_t)f * NMODES + mi] = cpu_ms() - c0;
                    }
                }
            }
            for (int mi = 0; mi < NMODES; mi++) {
                for (int f = 0; f < frames; f++) d[f] = t[(size_t)f * NMODES + mi];
                stats3(d, frames, scratch, &w->med[mi], &w->p25[mi], &w->p75[mi]);
                paired(t, frames, 0, mi, d, scratch, &w->d_med[mi], &w->d_p25[mi], &w->d_p75[mi]);
                double q1, q3;
                for (int f = 0; f < frames; f++) d[f] = tc[(size_t)f * NMODES + mi];
                stats3(d, frames, scratch, &w->c_med[mi], &q1, &q3);
                paired(tc, frames, 0, mi, d, scratch, &w->cd_med[mi], &w->cd_p25[mi], &w->cd_p75[mi]);
            }
            paired(t, frames, 7, 4, d, scratch, &w->h_med, &w->h_p25, &w->h_p75);
            paired(tc, frames, 7, 4, d, scratch, &w->ch_med, &w->ch_p25, &w->ch_p75);
            paired(t, frames, 8, 4, d, scratch, &w->f_med, &w->f_p25, &w->f_p75);
            paired(tc, frames, 8, 4, d, scratch, &w->cf_med, &w->cf_p25, &w->cf_p75);
        }
    if (json) {
        printf("{\"benchmark\":\"render\",\"platform\":\"%s\",\"gl_renderer\":\"%s\",\"frames\":%d,\"rows\":[",
               rnd_renderer_platform(r), rnd_renderer_gl_renderer(r), frames);
        int first = 1;
        for (int i = 0; i < nrows; i++)
            for (int mi = 0; mi < NMODES; mi++) {
                printf("%s{\"size\":%d,\"heads\":%d,\"mode\":\"%s\",\"ms\":%.3f,\"p25\":%.3f,\"p75\":%.3f,"
                       "\"full_minus_ms\":%.3f,\"full_minus_p25\":%.3f,\"full_minus_p75\":%.3f}",
                       first ? "" : ",", rows[i].size, rows[i].heads, modes[mi], rows[i].med[mi], rows[i].p25[mi],
                       rows[i].p75[mi], rows[i].d_med[mi], rows[i].d_p25[mi], rows[i].d_p75[mi]);
                first = 0;
            }
        printf("],\"rig_cost\":[");
        for (int i = 0; i < nrows; i++)
            printf("%s{\"size\":%d,\"heads\":%d,\"full_ms\":%.3f,\"static_ms\":%.3f,\"rig_ms\":%.3f,\"rig_fraction\":%.4f,"
                   "\"msaa_ms\":%.3f,\"parts_ms\":%.3f,\"cpu_full_ms\":%.3f,\"cpu_rig_ms\":%.3f,"
                   "\"cpu_rig_fraction\":%.4f,\"held_rig_ms\":%.3f,\"cpu_held_rig_ms\":%.3f,"
                   "\"fragment_rig_ms\":%.3f,\"cpu_fragment_rig_ms\":%.3f}",
                   i ? "," : "", rows[i].size, rows[i].heads, rows[i].med[0], rows[i].med[4], rows[i].d_med[4],
                   rows[i].d_med[4] / rows[i].med[0], rows[i].d_med[5], rows[i].d_med[6], rows[i].c_med[0],
                   rows[i].cd_med[4], rows[i].cd_med[4] / rows[i].c_med[0], rows[i].h_med, rows[i].ch_med, rows[i].f_med,
                   rows[i].cf_med);
        printf("]}\n");
    } else {
        printf("renderer: EGL %s, GL_RENDERER %s\n", rnd_renderer_platform(r), rnd_renderer_gl_renderer(r));
        printf("subject %s %dx%d, basis %dx%d; %d interleaved rounds, ms per frame (incl. readback),\n"
               "median [quartiles] over the rounds; costs are paired differences within a round\n\n",
               s->name, s->width, s->height, s->basis_width, s->basis_height, frames);
        printf("%5s %5s %22s %9s %9s %9s %10s %9s %9s %9s %9s %8s\n", "size", "heads", "full [p25 p75]", "no-sss",
               "no-spec", "bare", "static-hb", "no-aa", "no-parts", "held", "rig-frag", "fps");
        for (int i = 0; i < nrows; i++)
            printf("%5d %5d %8.2f [%5.1f %5.1f] %9.2f %9.2f %9.2f %10.2f %9.2f %9.2f %9.2f %9.2f %8.1f\n", rows[i].size,
                   rows[i].heads, rows[i].med[0], rows[i].p25[0], rows[i].p75[0], rows[i].med[1], rows[i].med[2],
                   rows[i].med[3], rows[i].med[4], rows[i].med[5], rows[i].med[6], rows[i].med[7], rows[i].med[8],
                   1e3 / rows[i].med[0]);
        printf("\n%5s %5s %32s %32s %32s\n", "size", "heads", "rig cost ms (%) [p25 p75]", "MSAA ms (%) [p25 p75]",
               "parts ms (%) [p25 p75]");
        for (int i = 0; i < nrows; i++) {
            printf("%5d %5d", rows[i].size, rows[i].heads);
            static const int col[3] = { 4, 5, 6 };
            for (int c = 0; c < 3; c++) {
                int mi = col[c];
                printf(" %7.2f (%5.1f%%) [%6.2f %6.2f]", rows[i].d_med[mi], 100.0 * rows[i].d_med[mi] / rows[i].med[0],
                       rows[i].d_p25[mi], rows[i].d_p75[mi]);
            }
            printf("\n");
        }
        for (int i = 0; i < nrows; i++)
            printf("%5d %5d rig with the state held (held - static-hb): %.2f ms (%.1f%%) [%.2f %.2f]\n", rows[i].size,
                   rows[i].heads, rows[i].h_med, 100.0 * rows[i].h_med / rows[i].med[7], rows[i].h_p25, rows[i].h_p75);
        for (int i = 0; i < nrows; i++)
            printf("%5d %5d rig sampled per fragment (rig-frag - static-hb): %.2f ms (%.1f%%) [%.2f %.2f]\n",
                   rows[i].size, rows[i].heads, rows[i].f_med, 100.0 * rows[i].f_med / rows[i].med[8], rows[i].f_p25,
                   rows[i].f_p75);
        printf("\nprocess CPU ms per frame (all threads), the same rounds:\n");
        printf("%5s %5s %9s %9s %9s %9s %10s %9s %9s %9s %9s\n", "size", "heads", "full", "no-sss", "no-spec",
               "bare", "static-hb", "no-aa", "no-parts", "held", "rig-frag");
        for (int i = 0; i < nrows; i++)
            printf("%5d %5d %9.2f %9.2f %9.2f %9.2f %10.2f %9.2f %9.2f %9.2f %9.2f\n", rows[i].size, rows[i].heads,
                   rows[i].c_med[0], rows[i].c_med[1], rows[i].c_med[2], rows[i].c_med[3], rows[i].c_med[4],
                   rows[i].c_med[5], rows[i].c_med[6], rows[i].c_med[7], rows[i].c_med[8]);
        printf("%5s %5s %32s %32s %32s\n", "size", "heads", "rig cost CPU ms (%) [p25 p75]", "MSAA CPU ms (%)",
               "parts CPU ms (%)");
        for (int i = 0; i < nrows; i++) {
            printf("%5d %5d", rows[i].size, rows[i].heads);
            static const int col[3] = { 4, 5, 6 };
            for (int c = 0; c < 3; c++) {
                int mi = col[c];
                printf(" %7.2f (%5.1f%%) [%6.2f %6.2f]", rows[i].cd_med[mi],
                       100.0 * rows[i].cd_med[mi] / rows[i].c_med[0], rows[i].cd_p25[mi], rows[i].cd_p75[mi]);
            }
            printf("\n");
        }
        for (int i = 0; i < nrows; i++)
            printf("%5d %5d rig with the state held (held - static-hb): %.2f CPU ms (%.1f%%) [%.2f %.2f]\n",
                   rows[i].size, rows[i].heads, rows[i].ch_med, 100.0 * rows[i].ch_med / rows[i].c_med[7],
                   rows[i].ch_p25, rows[i].ch_p75);
        for (int i = 0; i < nrows; i++)
            printf("%5d %5d rig sampled per fragment (rig-frag - static-hb): %.2f CPU ms (%.1f%%) [%.2f %.2f]\n",
                   rows[i].size, rows[i].heads, rows[i].cf_med, 100.0 * rows[i].cf_med / rows[i].c_med[8],
                   rows[i].cf_p25, rows[i].cf_p75);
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
    free(tc);
    free(d);
    free(scratch);
    return rc;
}
