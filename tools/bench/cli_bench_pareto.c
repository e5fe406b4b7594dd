/* blush bench pareto: every knob that trades time for accuracy, swept in
 * one process, each setting timed (median of repeated runs, settings
 * interleaved) and judged against the best available reference. Prints the
 * table, writes it as CSV and JSON, and plots error against cost per knob
 * with the Pareto front and the shipped defaults (SVG). See pareto.h for
 * how the work is split and docs/PARETO.md for what the numbers say. */
#include "pareto.h"

#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

static const char pareto_help[] =
    "usage: blush bench pareto [--quick] [--size N] [--runs K] [--out DIR] [--json]\n"
    "                          [--hm-stride K] [--photons P] [--lut-points K] [--render-size N]\n"
    "                          [--no-render] [--no-skin] [--seed S]\n"
    "Sweeps every knob that trades time for accuracy on a synthetic NxN subject (default 1024,\n"
    "made in memory) and prints, per setting, the time (median of K runs, default 7, settings\n"
    "interleaved) and the error against the best available reference:\n"
    "  basis    basis resolution 32..512, full  x  f32 / f16       vs full-resolution f32\n"
    "  gauss    the Gaussian approximation                        vs exact local histogram matching\n"
    "           (double, on every k-th pixel: --hm-stride, default N/256), per state and region\n"
    "  radius   disk radius r = N/256..N/16, disk vs box filter    vs the aligned (unwarped) target\n"
    "  outsize  output N/2..N/8: direct low-res evaluation          vs evaluate-then-downsample\n"
    "  method   adding-doubling 2..16 directions, diffusion        vs Monte Carlo (P photons, default 50000)\n"
    "  step     wavelength step 1..40 nm                           vs the 1 nm spectrum\n"
    "  lut      LUT side 8..256                                    vs direct evaluation (--lut-points)\n"
    "  render   render size and SSS on/off                         vs the --render-size SSS render (2048)\n"
    "Writes DIR/pareto.csv, DIR/pareto.json and DIR/pareto.svg (default DIR out/pareto).\n"
    "--quick: a 256 subject, 3 runs, fewer photons and points, 256 reference render (< 1 minute).\n"
    "--json prints the JSON on stdout instead of the table. A few minutes on two cores by default.\n";

static int mkdir_p(const char *path)
{
    char buf[4096];
    if (snprintf(buf, sizeof buf, "%s", path) >= (int)sizeof buf) return -1;
    for (char *p = buf + 1; *p; p++)
        if (*p == '/') {
            *p = 0;
            if (mkdir(buf, 0777) < 0 && errno != EEXIST) return -1;
            *p = '/';
        }
    if (mkdir(buf, 0777) < 0 && errno != EEXIST) return -1;
    return 0;
}

static void csv_str(FILE *f, const char *s)
{
    fputc('"', f);
    for (; *s; s++) {
        if (*s == '"') fputc('"', f);
        fputc(*s, f);
    }
    fputc('"', f);
}

static void json_str(FILE *f, const char *s)
{
    fputc('"', f);
    for (; *s; s++) {
        unsigned char c = (unsigned char)*s;
        if (c == '"' || c == '\\') fprintf(f, "\\%c", c);
        else if (c < 0x20) fprintf(f, "\\u%04x", c);
        else fputc(c, f);
    }
    fputc('"', f);
}

static void json_num(FILE *f, double v)
{
    if (isfinite(v)) fprintf(f, "%.6g", v);
    else fputs("null", f);
}

static int write_csv(const cli_pareto_table *t, const char *path)
{
    FILE *f = fopen(path, "w");
    if (!f) return -1;
    /* Free text last: knob and setting never hold commas, so the numeric
     * columns can be read with a plain split. */
    fprintf(f, "knob,setting,is_default,is_reference,front");
    for (int k = 0; k < CLI_PARETO_NFIELDS; k++) fprintf(f, ",%s", cli_pareto_field_keys[k]);
    fprintf(f, ",time_what,note\n");
    for (int i = 0; i < t->n; i++) {
        const cli_pareto_row *r = &t->rows[i];
        csv_str(f, r->knob);
        fputc(',', f);
        csv_str(f, r->setting);
        fprintf(f, ",%d,%d,%s", r->is_default, r->is_reference, r->front);
        for (int k = 0; k < CLI_PARETO_NFIELDS; k++) {
            fputc(',', f);
            if (isfinite(r->v[k])) fprintf(f, "%.6g", r->v[k]);
        }
        fputc(',', f);
        csv_str(f, r->time_what);
        fputc(',', f);
        csv_str(f, r->note);
        fputc('\n', f);
    }
    return fclose(f) == 0 ? 0 : -1;
}

static void write_json(const cli_pareto_table *t, const cli_pareto_opts *o, double total_s, FILE *f)
{
    fprintf(f, "{\"benchmark\":\"pareto\",\"size\":%d,\"quick\":%s,\"runs\":%d,\"threads\":%d,\"hm_stride\":%d,"
               "\"photons\":%ld,\"lut_points\":%d,\"render_size\":%d,\"seed\":%llu,\"total_s\":%.1f,\n\"groups\":[",
            o->size, o->quick ? "true" : "false", o->runs, rig_pool_threads(cli_pool()), o->hm_stride, o->photons,
            o->lut_points, o->render_ref, (unsigned long long)o->seed, total_s);
    for (int i = 0; i < t->nheaders; i++) {
        fprintf(f, "%s{\"knob\":", i ? "," : "");
        json_str(f, t->headers[i][0]);
        fprintf(f, ",\"description\":");
        json_str(f, t->headers[i][1]);
        fputc('}', f);
    }
    fprintf(f, "],\n\"rows\":[\n");
    for (int i = 0; i < t->n; i++) {
        const cli_pareto_row *r = &t->rows[i];
        fprintf(f, "%s{\"knob\":", i ? ",\n" : "");
        json_str(f, r->knob);
        fprintf(f, ",\"setting\":");
        json_str(f, r->setting);
        fprintf(f, ",\"is_default\":%s,\"is_reference\":%s,\"front\":", r->is_default ? "true" : "false",
                r->is_reference ? "true" : "false");
        json_str(f, r->front);
        fprintf(f, ",\"time_what\":");
        json_str(f, r->time_what);
        for (int k = 0; k < CLI_PARETO_NFIELDS; k++) {
            fprintf(f, ",\"%s\":", cli_pareto_field_keys[k]);
            json_num(f, r->v[k]);
        }
        fprintf(f, ",\"note\":");
        json_str(f, r->note);
        fputc('}', f);
    }
    fprintf(f, "\n]}\n");
}

static int write_json_file(const cli_pareto_table *t, const cli_pareto_opts *o, double total_s, const char *path)
{
    FILE *f = fopen(path, "w");
    if (!f) return -1;
    write_json(t, o, total_s, f);
    return fclose(f) == 0 ? 0 : -1;
}

/* Width of a UTF-8 string in terminal columns (each code point one). */
static int ucols(const char *s)
{
    int n = 0;
    for (; *s; s++) n += ((unsigned char)*s & 0xC0) != 0x80;
    return n;
}

static void pad(const char *s, int width)
{
    fputs(s, stdout);
    for (int k = ucols(s); k < width; k++) fputc(' ', stdout);
}

static void fmt_val(char *buf, size_t len, int field, double v)
{
    if (!isfinite(v)) {
        snprintf(buf, len, field == CLI_PARETO_F_PSNR && v > 0 ? "inf" : "");
        return;
    }
    if (field == CLI_PARETO_F_BYTES) {
        if (v >= 1e6) snprintf(buf, len, "%.2fM", v / 1e6);
        else if (v >= 1e3) snprintf(buf, len, "%.1fk", v / 1e3);
        else snprintf(buf, len, "%.0f", v);
    } else if (field == CLI_PARETO_F_TIME_MS) {
        snprintf(buf, len, v >= 100 ? "%.0f" : v >= 10 ? "%.1f" : v >= 1 ? "%.2f" : "%.3f", v);
    } else if (field == CLI_PARETO_F_PSNR) {
        snprintf(buf, len, "%.2f", v);
    } else if (v == 0) {
        snprintf(buf, len, "0");
    } else {
        snprintf(buf, len, "%.3g", v);
    }
}

/* One block per knob group, in the order the groups were measured, with
 * only the columns that group fills. */
static void print_table(const cli_pareto_table *t)
{
    for (int h = 0; h < t->nheaders; h++) {
        const char *knob = t->headers[h][0];
        printf("\n[%s] %s\n", knob, t->headers[h][1]);
        int used[CLI_PARETO_NFIELDS] = { 0 }, nrows = 0, wset = 7, wwhat = 0;
        for (int i = 0; i < t->n; i++) {
            const cli_pareto_row *r = &t->rows[i];
            if (strcmp(r->knob, knob)) continue;
            nrows++;
            if (ucols(r->setting) > wset) wset = ucols(r->setting);
            if (ucols(r->time_what) > wwhat) wwhat = ucols(r->time_what);
            for (int k = 0; k < CLI_PARETO_NFIELDS; k++)
                if (isfinite(r->v[k]) || (k == CLI_PARETO_F_PSNR && r->v[k] > 0)) used[k] = 1;
        }
        if (!nrows) continue;
        printf("  ");
        pad("setting", wset + 2);
        for (int k = 0; k < CLI_PARETO_NFIELDS; k++)
            if (used[k]) printf("%12s", cli_pareto_field_labels[k]);
        printf("  flags  ");
        if (wwhat) pad("time is", wwhat + 2);
        printf("note\n");
        for (int i = 0; i < t->n; i++) {
            const cli_pareto_row *r = &t->rows[i];
            if (strcmp(r->knob, knob)) continue;
            printf("  ");
            pad(r->setting, wset + 2);
            for (int k = 0; k < CLI_PARETO_NFIELDS; k++)
                if (used[k]) {
                    char buf[32];
                    fmt_val(buf, sizeof buf, k, r->v[k]);
                    printf("%12s", buf);
                }
            char flags[16];
            snprintf(flags, sizeof flags, "%s%s%s", r->is_default ? "D" : "", r->is_reference ? "R" : "", r->front);
            printf("  %-5s  ", flags);
            if (wwhat) pad(r->time_what, wwhat + 2);
            printf("%s\n", r->note);
        }
    }
}

int cli_bench_pareto_main(int argc, char **argv)
{
    cli_pareto_opts o = { .size = 1024, .runs = 7, .hm_stride = 0, .photons = 50000, .lut_points = 200,
                          .render_ref = 2048, .seed = 1 };
    int json = 0, size_set = 0, runs_set = 0, photons_set = 0, points_set = 0, render_set = 0;
    const char *out = "out/pareto";
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        long l;
        if (!strcmp(a, "--help") || !strcmp(a, "-h")) {
            fputs(pareto_help, stdout);
            return CLI_OK;
        } else if (!strcmp(a, "--quick")) {
            o.quick = 1;
        } else if (!strcmp(a, "--json")) {
            json = 1;
        } else if (!strcmp(a, "--no-render")) {
            o.no_render = 1;
        } else if (!strcmp(a, "--no-skin")) {
            o.no_skin = 1;
        } else if (!strcmp(a, "--size") && v) {
            if (cli_parse_int(v, 64, 4096, &l) < 0) return cli_usage_error("bench pareto", "--size \"%s\": 64-4096", v);
            o.size = (int)l;
            size_set = 1;
            i++;
        } else if (!strcmp(a, "--runs") && v) {
            if (cli_parse_int(v, 1, 100, &l) < 0) return cli_usage_error("bench pareto", "--runs \"%s\": 1-100", v);
            o.runs = (int)l;
            runs_set = 1;
            i++;
        } else if (!strcmp(a, "--hm-stride") && v) {
            if (cli_parse_int(v, 1, 64, &l) < 0) return cli_usage_error("bench pareto", "--hm-stride \"%s\": 1-64", v);
            o.hm_stride = (int)l;
            i++;
        } else if (!strcmp(a, "--photons") && v) {
            if (cli_parse_int(v, 100, 100000000, &l) < 0)
                return cli_usage_error("bench pareto", "--photons \"%s\": 100-1e8", v);
            o.photons = l;
            photons_set = 1;
            i++;
        } else if (!strcmp(a, "--lut-points") && v) {
            if (cli_parse_int(v, 1, 100000, &l) < 0)
                return cli_usage_error("bench pareto", "--lut-points \"%s\": 1-100000", v);
            o.lut_points = (int)l;
            points_set = 1;
            i++;
        } else if (!strcmp(a, "--render-size") && v) {
            if (cli_parse_int(v, 64, 4096, &l) < 0)
                return cli_usage_error("bench pareto", "--render-size \"%s\": 64-4096", v);
            o.render_ref = (int)l;
            render_set = 1;
            i++;
        } else if (!strcmp(a, "--seed") && v) {
            if (cli_parse_int(v, 0, 1000000000, &l) < 0) return cli_usage_error("bench pareto", "--seed \"%s\"", v);
            o.seed = (uint64_t)l;
            i++;
        } else if (!strcmp(a, "--out") && v) {
            out = v;
            i++;
        } else {
            return cli_usage_error("bench pareto", "unknown or bad option \"%s\"", a);
        }
    }
    if (o.quick) {
        if (!size_set) o.size = 256;
        if (!runs_set) o.runs = 3;
        if (!photons_set) o.photons = 2000;
        if (!points_set) o.lut_points = 30;
        if (!render_set) o.render_ref = 256;
    }
    if (!o.hm_stride) o.hm_stride = o.size / 256 > 1 ? o.size / 256 : 1;
    if (mkdir_p(out) < 0) {
        cli_error("bench pareto: cannot create %s: %s", out, strerror(errno));
        return CLI_FAIL;
    }
    char err[1024] = "";
    cli_pareto_table t = { 0 };
    cli_pareto_maps m;
    int rc = CLI_FAIL;
    double t0 = cli_now();
    fprintf(stderr, "pareto: synthesising a %dx%d subject (twice: warped and aligned targets) ...\n", o.size, o.size);
    if (cli_pareto_maps_make(&o, &m, err, sizeof err) < 0) {
        cli_error("bench pareto: %s", err);
        return CLI_FAIL;
    }
    fprintf(stderr, "pareto: synth %.1f s, build %.1f s\n", m.synth_s, m.build_s);
    struct {
        const char *name;
        int (*fn)(const cli_pareto_opts *, const cli_pareto_maps *, cli_pareto_table *, char *, size_t);
    } steps[] = {
        { "basis", cli_pareto_basis },   { "outsize", cli_pareto_outsize }, { "radius", cli_pareto_radius },
        { "gauss", cli_pareto_gauss },   { "render", cli_pareto_render },
    };
    for (size_t k = 0; k < sizeof steps / sizeof *steps; k++) {
        if (!strcmp(steps[k].name, "render") && o.no_render) continue;
        double a = cli_now();
        if (steps[k].fn(&o, &m, &t, err, sizeof err) < 0) {
            cli_error("bench pareto: %s", err);
            goto done;
        }
        fprintf(stderr, "pareto: %-8s %.1f s\n", steps[k].name, cli_now() - a);
    }
    if (!o.no_skin) {
        double a = cli_now();
        if (cli_pareto_skin(&o, &t, err, sizeof err) < 0) {
            cli_error("bench pareto: %s", err);
            goto done;
        }
        fprintf(stderr, "pareto: %-8s %.1f s\n", "skin", cli_now() - a);
    }
    cli_pareto_mark_fronts(&t);
    double total = cli_now() - t0;
    char path[4400], sub[512];
    snprintf(sub, sizeof sub,
             "%dx%d synthetic subject (seed %llu), %d threads, median of %d runs; %.0f s in all. D = shipped "
             "default, R = reference, t/b = on the Pareto front of time/bytes",
             o.size, o.size, (unsigned long long)o.seed, rig_pool_threads(cli_pool()), o.runs, total);
    snprintf(path, sizeof path, "%s/pareto.csv", out);
    if (write_csv(&t, path) < 0) {
        cli_error("bench pareto: %s: %s", path, strerror(errno));
        goto done;
    }
    snprintf(path, sizeof path, "%s/pareto.json", out);
    if (write_json_file(&t, &o, total, path) < 0) {
        cli_error("bench pareto: %s: %s", path, strerror(errno));
        goto done;
    }
    snprintf(path, sizeof path, "%s/pareto.svg", out);
    if (cli_pareto_write_svg(&t, path, sub, err, sizeof err) < 0) {
        cli_error("bench pareto: %s", err);
        goto done;
    }
    if (json) {
        write_json(&t, &o, total, stdout);
    } else {
        printf("blush bench pareto: %s\n", sub);
        print_table(&t);
        printf("\nwrote %s/pareto.csv, pareto.json, pareto.svg\n", out);
    }
    rc = CLI_OK;
done:
    cli_pareto_maps_free(&m);
    cli_pareto_table_free(&t);
    return rc;
}
