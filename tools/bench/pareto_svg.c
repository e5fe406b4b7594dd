/* blush bench pareto: the table's rows, Pareto fronts, and the SVG plot
 * (one panel per knob, log error against log cost, front marked, shipped
 * default highlighted). Plain SVG text; no plotting library. */
#include "pareto.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

const char *const cli_pareto_field_keys[CLI_PARETO_NFIELDS] = {
#define CLI_PARETO__K(id, member, key, label) key,
    CLI_PARETO_FIELDS(CLI_PARETO__K)
#undef CLI_PARETO__K
};
const char *const cli_pareto_field_labels[CLI_PARETO_NFIELDS] = {
#define CLI_PARETO__L(id, member, key, label) label,
    CLI_PARETO_FIELDS(CLI_PARETO__L)
#undef CLI_PARETO__L
};

const cli_pareto_panel cli_pareto_panels[] = {
    { "basis", "basis resolution × precision: H RMSE vs full f32", CLI_PARETO_F_TIME_MS, CLI_PARETO_F_RMSE, 0 },
    { "basis", "basis storage: H RMSE vs full f32", CLI_PARETO_F_BYTES, CLI_PARETO_F_RMSE, 0 },
    { "gauss", "Gaussian model vs exact local HM: RMSE vs aligned truth", CLI_PARETO_F_TIME_MS, CLI_PARETO_F_TRUTH_RMSE, 0 },
    { "radius", "radius r, disk vs box: RMSE vs aligned truth", CLI_PARETO_F_TIME_MS, CLI_PARETO_F_RMSE, 0 },
    { "outsize", "output below map size: max |H - eval+downsample|", CLI_PARETO_F_TIME_MS, CLI_PARETO_F_MAX_ABS, 1e-4 },
    { "method", "reflectance method: max ΔE2000 vs Monte Carlo", CLI_PARETO_F_TIME_MS, CLI_PARETO_F_DE_MAX, 0 },
    { "step", "wavelength step: max ΔE2000 vs 1 nm", CLI_PARETO_F_TIME_MS, CLI_PARETO_F_DE_MAX_MODEL, 0 },
    { "lut", "LUT side: max ΔE2000 vs direct model (x: texture bytes)", CLI_PARETO_F_BYTES, CLI_PARETO_F_DE_MAX_MODEL, 0 },
    { "render", "render size, SSS: mean ΔE2000 vs max quality", CLI_PARETO_F_TIME_MS, CLI_PARETO_F_DE_MEAN_MODEL, 0 },
};
const int cli_pareto_npanels = (int)(sizeof cli_pareto_panels / sizeof *cli_pareto_panels);

cli_pareto_row *cli_pareto_add(cli_pareto_table *t, const char *knob, const char *fmt, ...)
{
    if (t->n == t->cap) {
        int cap = t->cap ? 2 * t->cap : 64;
        cli_pareto_row *r = realloc(t->rows, sizeof *r * (size_t)cap);
        if (!r) return NULL;
        t->rows = r;
        t->cap = cap;
    }
    cli_pareto_row *r = &t->rows[t->n++];
    memset(r, 0, sizeof *r);
    snprintf(r->knob, sizeof r->knob, "%s", knob);
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(r->setting, sizeof r->setting, fmt, ap);
    va_end(ap);
    for (int i = 0; i < CLI_PARETO_NFIELDS; i++) r->v[i] = NAN;
    return r;
}

void cli_pareto_header(cli_pareto_table *t, const char *knob, const char *fmt, ...)
{
    if (t->nheaders >= (int)(sizeof t->headers / sizeof t->headers[0])) return;
    snprintf(t->headers[t->nheaders][0], sizeof t->headers[0][0], "%s", knob);
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(t->headers[t->nheaders][1], sizeof t->headers[0][1], fmt, ap);
    va_end(ap);
    t->nheaders++;
}

void cli_pareto_table_free(cli_pareto_table *t)
{
    free(t->rows);
    memset(t, 0, sizeof *t);
}

double cli_pareto_median_ms(double *v, int n) { return n > 0 ? cli_median(v, n) : NAN; }

float cli_pareto_half(float v)
{
#if defined(__FLT16_MAX__) && !defined(__clang__)
    return (float)(_Float16)v;
#else
    /* Round to nearest even at half's 10-bit mantissa, by hand, for
     * compilers without _Float16. Covers normals, subnormals, overflow. */
    if (!isfinite(v) || v == 0) return v;
    int e;
    float m = frexpf(fabsf(v), &e); /* v = m·2^e, m in [0.5, 1) */
    if (e > 16) return copysignf(INFINITY, v);
    int bits = e - 1 >= -14 ? 11 : 11 - (-14 - (e - 1)); /* significant bits kept */
    if (bits < 0) return copysignf(0.0f, v);
    float q = ldexpf(nearbyintf(ldexpf(m, bits)), e - bits);
    if (q >= 65520.0f) return copysignf(INFINITY, v);
    return copysignf(q, v);
#endif
}

/* ---- Pareto fronts ---- */

static int in_panel(const cli_pareto_row *r, const cli_pareto_panel *p)
{
    return !strcmp(r->knob, p->knob) && isfinite(r->v[p->x]) && r->v[p->x] > 0 && isfinite(r->v[p->y]) &&
           r->v[p->y] >= 0;
}

void cli_pareto_mark_fronts(cli_pareto_table *t)
{
    for (int i = 0; i < t->n; i++) t->rows[i].front[0] = 0;
    for (int p = 0; p < cli_pareto_npanels; p++) {
        const cli_pareto_panel *pn = &cli_pareto_panels[p];
        const char *tag = pn->x == CLI_PARETO_F_BYTES ? "b" : "t";
        for (int i = 0; i < t->n; i++) {
            cli_pareto_row *a = &t->rows[i];
            if (!in_panel(a, pn)) continue;
            int dominated = 0;
            for (int j = 0; j < t->n && !dominated; j++) {
                const cli_pareto_row *b = &t->rows[j];
                if (j == i || !in_panel(b, pn)) continue;
                double ax = a->v[pn->x], ay = a->v[pn->y], bx = b->v[pn->x], by = b->v[pn->y];
                if (bx <= ax && by <= ay && (bx < ax || by < ay)) dominated = 1;
            }
            if (!dominated && !strstr(a->front, tag) && strlen(a->front) + 1 < sizeof a->front) strcat(a->front, tag);
        }
    }
}

/* ---- SVG ---- */

static int label_cols(const char *s)
{
    int n = 0;
    for (; *s; s++) n += ((unsigned char)*s & 0xC0) != 0x80;
    return n;
}

static void esc(FILE *f, const char *s)
{
    for (; *s; s++) {
        if (*s == '<') fputs("&lt;", f);
        else if (*s == '>') fputs("&gt;", f);
        else if (*s == '&') fputs("&amp;", f);
        else if (*s == '"') fputs("&quot;", f);
        else fputc(*s, f);
    }
}

static void fmt_tick(char *buf, size_t len, double v, int bytes)
{
    if (bytes) {
        if (v >= 1e9) snprintf(buf, len, "%gG", v / 1e9);
        else if (v >= 1e6) snprintf(buf, len, "%gM", v / 1e6);
        else if (v >= 1e3) snprintf(buf, len, "%gk", v / 1e3);
        else snprintf(buf, len, "%g", v);
    } else {
        snprintf(buf, len, "%g", v);
    }
}

typedef struct axis {
    double lo, hi; /* log10 */
} axis;

static axis log_axis(double mn, double mx)
{
    axis a = { floor(log10(mn)), ceil(log10(mx)) };
    if (a.hi - a.lo < 1) a.hi = a.lo + 1;
    return a;
}

#define PW 440
#define PH 310
#define ML 62
#define MR 14
#define MT 34
#define MB 42

static void panel(FILE *f, const cli_pareto_table *t, const cli_pareto_panel *p, double ox, double oy)
{
    double xmn = INFINITY, xmx = 0, ymn = INFINITY, ymx = 0;
    int any = 0;
    for (int i = 0; i < t->n; i++) {
        const cli_pareto_row *r = &t->rows[i];
        if (!in_panel(r, p)) continue;
        any = 1;
        double x = r->v[p->x], y = r->v[p->y];
        if (x < xmn) xmn = x;
        if (x > xmx) xmx = x;
        if (y > 0 && y < ymn) ymn = y;
        if (y > ymx) ymx = y;
    }
    fprintf(f, "<g transform=\"translate(%.0f,%.0f)\">\n", ox, oy);
    fprintf(f, "<rect x=\"0\" y=\"0\" width=\"%d\" height=\"%d\" fill=\"#fff\" stroke=\"#ccc\"/>\n", PW, PH);
    fprintf(f, "<text x=\"%d\" y=\"18\" font-size=\"12\" font-weight=\"bold\">", 8);
    esc(f, p->title);
    fprintf(f, "</text>\n");
    if (!any) {
        fprintf(f, "<text x=\"%d\" y=\"%d\" font-size=\"12\" fill=\"#888\">not measured in this run</text>\n</g>\n",
                PW / 2 - 70, PH / 2);
        return;
    }
    if (p->hline > 0) {
        if (p->hline < ymn) ymn = p->hline;
        if (p->hline > ymx) ymx = p->hline;
    }
    if (!isfinite(ymn)) ymn = ymx > 0 ? ymx / 10 : 1e-6;
    if (ymx <= 0) ymx = ymn * 10;
    /* Zero errors (the reference itself) sit on a floor a decade below the
     * smallest non-zero error. */
    double floor_y = ymn / 10;
    axis ax = log_axis(xmn, xmx), ay = log_axis(floor_y, ymx);
    double w = PW - ML - MR, h = PH - MT - MB;
#define XS(v) (ML + (log10(v) - ax.lo) / (ax.hi - ax.lo) * w)
#define YS(v) (MT + h - (log10(v) - ay.lo) / (ay.hi - ay.lo) * h)
    /* Grid and ticks at decades (and 2, 5 when the axis spans little). */
    for (int axis_i = 0; axis_i < 2; axis_i++) {
        axis a = axis_i ? ay : ax;
        int span = (int)(a.hi - a.lo);
        for (int d = (int)a.lo; d <= (int)a.hi; d++)
            for (int m = 1; m <= 5; m++) {
                if (m != 1 && m != 2 && m != 5) continue;
                if (m != 1 && span > 3) continue;
                double v = m * pow(10, d);
                if (log10(v) > a.hi + 1e-9) continue;
                char buf[32];
                fmt_tick(buf, sizeof buf, v, !axis_i && p->x == CLI_PARETO_F_BYTES);
                if (!axis_i) {
                    double x = XS(v);
                    fprintf(f, "<line x1=\"%.1f\" y1=\"%d\" x2=\"%.1f\" y2=\"%.1f\" stroke=\"#eee\"/>\n", x, MT, x, MT + h);
                    fprintf(f, "<text x=\"%.1f\" y=\"%.1f\" font-size=\"9\" text-anchor=\"middle\">%s</text>\n", x,
                            MT + h + 12, buf);
                } else {
                    double y = YS(v);
                    fprintf(f, "<line x1=\"%d\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\" stroke=\"#eee\"/>\n", ML, y, ML + w, y);
                    fprintf(f, "<text x=\"%d\" y=\"%.1f\" font-size=\"9\" text-anchor=\"end\">%s</text>\n", ML - 4, y + 3,
                            buf);
                }
            }
    }
    fprintf(f, "<rect x=\"%d\" y=\"%d\" width=\"%.0f\" height=\"%.0f\" fill=\"none\" stroke=\"#444\"/>\n", ML, MT, w, h);
    fprintf(f, "<line x1=\"%d\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\" stroke=\"#bbb\" stroke-dasharray=\"2,3\"/>\n", ML,
            YS(floor_y), ML + w, YS(floor_y));
    fprintf(f, "<text x=\"%.1f\" y=\"%.1f\" font-size=\"8\" fill=\"#999\" text-anchor=\"end\">zero error</text>\n",
            ML + w - 3, YS(floor_y) - 3);
    if (p->hline > 0) {
        fprintf(f, "<line x1=\"%d\" y1=\"%.1f\" x2=\"%.1f\" y2=\"%.1f\" stroke=\"#c33\" stroke-dasharray=\"5,3\"/>\n", ML,
                YS(p->hline), ML + w, YS(p->hline));
        fprintf(f, "<text x=\"%d\" y=\"%.1f\" font-size=\"9\" fill=\"#c33\">tolerance %g</text>\n", ML + 4,
                YS(p->hline) - 3, p->hline);
    }
    fprintf(f, "<text x=\"%.0f\" y=\"%d\" font-size=\"10\" text-anchor=\"middle\">%s (log)</text>\n", ML + w / 2,
            PH - 8, p->x == CLI_PARETO_F_BYTES ? "bytes" : "time, ms");
    fprintf(f, "<text transform=\"translate(12,%.0f) rotate(-90)\" font-size=\"10\" text-anchor=\"middle\">",
            MT + h / 2);
    esc(f, cli_pareto_field_labels[p->y]);
    fprintf(f, " (log)</text>\n");
    /* The front: dominated-free points joined in order of cost. */
    const char *tag = p->x == CLI_PARETO_F_BYTES ? "b" : "t";
    int idx[128], nf = 0;
    for (int i = 0; i < t->n && nf < 128; i++)
        if (in_panel(&t->rows[i], p) && strstr(t->rows[i].front, tag)) idx[nf++] = i;
    for (int a = 1; a < nf; a++)
        for (int b = a; b > 0 && t->rows[idx[b]].v[p->x] < t->rows[idx[b - 1]].v[p->x]; b--) {
            int tmp = idx[b];
            idx[b] = idx[b - 1];
            idx[b - 1] = tmp;
        }
    if (nf > 1) {
        fprintf(f, "<polyline fill=\"none\" stroke=\"#2a7\" stroke-width=\"2\" points=\"");
        for (int k = 0; k < nf; k++) {
            const cli_pareto_row *r = &t->rows[idx[k]];
            double y = r->v[p->y] > 0 ? r->v[p->y] : floor_y;
            if (k) {
                /* Staircase: the best error so far holds until the next point. */
                const cli_pareto_row *q = &t->rows[idx[k - 1]];
                double yq = q->v[p->y] > 0 ? q->v[p->y] : floor_y;
                fprintf(f, "%.1f,%.1f ", XS(r->v[p->x]), YS(yq));
            }
            fprintf(f, "%.1f,%.1f ", XS(r->v[p->x]), YS(y));
        }
        fprintf(f, "\"/>\n");
    }
    /* Markers first, then labels placed where they overlap no marker and
     * no earlier label (first free spot of a few around the point). */
    double box[256][4];
    int nbox = 0;
    for (int i = 0; i < t->n && nbox < 128; i++) {
        const cli_pareto_row *r = &t->rows[i];
        if (!in_panel(r, p)) continue;
        double x = XS(r->v[p->x]), y = YS(r->v[p->y] > 0 ? r->v[p->y] : floor_y);
        box[nbox][0] = x - 4;
        box[nbox][1] = y - 4;
        box[nbox][2] = x + 4;
        box[nbox][3] = y + 4;
        nbox++;
    }
    for (int i = 0; i < t->n; i++) {
        const cli_pareto_row *r = &t->rows[i];
        if (!in_panel(r, p)) continue;
        double x = XS(r->v[p->x]), y = YS(r->v[p->y] > 0 ? r->v[p->y] : floor_y);
        int front = strstr(r->front, tag) != NULL;
        if (r->v[p->y] > 0)
            fprintf(f, "<circle cx=\"%.1f\" cy=\"%.1f\" r=\"3.5\" fill=\"%s\" stroke=\"#135\"/>\n", x, y,
                    front ? "#2a7" : "#fff");
        else
            fprintf(f, "<path d=\"M%.1f,%.1f l-4,-7 h8 z\" fill=\"%s\" stroke=\"#135\"/>\n", x, y, front ? "#2a7" : "#fff");
        if (r->is_default)
            fprintf(f, "<circle cx=\"%.1f\" cy=\"%.1f\" r=\"8\" fill=\"none\" stroke=\"#e60\" stroke-width=\"2.5\"/>\n", x, y);
        double tw = 4.8 * label_cols(r->setting) + 2;
        static const double offs[8][2] = { { 6, -5 }, { 6, 11 }, { -1, -5 }, { -1, 11 },
                                           { 6, -14 }, { 6, 20 }, { -1, -14 }, { -1, 20 } };
        double lx = x + 6, ly = y - 5;
        for (int c = 0; c < 8; c++) {
            double cx = offs[c][0] < 0 ? x - 6 - tw : x + offs[c][0], cy = y + offs[c][1];
            double b[4] = { cx, cy - 8, cx + tw, cy + 1 };
            int clash = b[0] < ML || b[2] > PW - MR || b[1] < MT || b[3] > PH - MB;
            for (int q = 0; q < nbox && !clash; q++)
                clash = !(b[2] < box[q][0] || b[0] > box[q][2] || b[3] < box[q][1] || b[1] > box[q][3]);
            if (!clash || c == 0) {
                lx = cx;
                ly = cy;
            }
            if (!clash) break;
        }
        if (nbox < 256) {
            box[nbox][0] = lx;
            box[nbox][1] = ly - 8;
            box[nbox][2] = lx + tw;
            box[nbox][3] = ly + 1;
            nbox++;
        }
        fprintf(f, "<text x=\"%.1f\" y=\"%.1f\" font-size=\"8\" fill=\"%s\">", lx, ly, r->is_default ? "#e60" : "#333");
        esc(f, r->setting);
        fprintf(f, "</text>\n");
    }
#undef XS
#undef YS
    fprintf(f, "</g>\n");
}

int cli_pareto_write_svg(const cli_pareto_table *t, const char *path, const char *subtitle, char *err, size_t errlen)
{
    char tmp[4200];
    snprintf(tmp, sizeof tmp, "%s.tmp", path);
    FILE *f = fopen(tmp, "w");
    if (!f) {
        snprintf(err, errlen, "%s: cannot write", tmp);
        return RIG_EIO;
    }
    int cols = 3, rows = (cli_pareto_npanels + cols - 1) / cols;
    int W = cols * (PW + 10) + 10, H = rows * (PH + 10) + 70;
    fprintf(f, "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n"
               "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"%d\" height=\"%d\" viewBox=\"0 0 %d %d\" "
               "font-family=\"DejaVu Sans, Helvetica, Arial, sans-serif\">\n",
            W, H, W, H);
    fprintf(f, "<rect width=\"%d\" height=\"%d\" fill=\"#f7f7f7\"/>\n", W, H);
    fprintf(f, "<text x=\"10\" y=\"22\" font-size=\"15\" font-weight=\"bold\">blush bench pareto: error against "
               "cost per knob</text>\n<text x=\"10\" y=\"40\" font-size=\"10\">");
    esc(f, subtitle);
    fprintf(f, "</text>\n");
    /* Legend. */
    fprintf(f, "<g transform=\"translate(10,52)\" font-size=\"10\">"
               "<circle cx=\"5\" cy=\"0\" r=\"3.5\" fill=\"#fff\" stroke=\"#135\"/><text x=\"13\" y=\"3\">setting</text>"
               "<circle cx=\"75\" cy=\"0\" r=\"3.5\" fill=\"#2a7\" stroke=\"#135\"/>"
               "<line x1=\"82\" y1=\"0\" x2=\"100\" y2=\"0\" stroke=\"#2a7\" stroke-width=\"2\"/>"
               "<text x=\"104\" y=\"3\">Pareto front</text>"
               "<circle cx=\"190\" cy=\"0\" r=\"8\" fill=\"none\" stroke=\"#e60\" stroke-width=\"2.5\"/>"
               "<text x=\"202\" y=\"3\">shipped default</text>"
               "<path d=\"M300,4 l-4,-7 h8 z\" fill=\"#fff\" stroke=\"#135\"/>"
               "<text x=\"308\" y=\"3\">zero error (the reference)</text></g>\n");
    for (int i = 0; i < cli_pareto_npanels; i++)
        panel(f, t, &cli_pareto_panels[i], 10 + (i % cols) * (PW + 10), 64 + (i / cols) * (PH + 10));
    fprintf(f, "</svg>\n");
    if (fclose(f) != 0 || rename(tmp, path) != 0) {
        remove(tmp);
        snprintf(err, errlen, "%s: write failed", path);
        return RIG_EIO;
    }
    return 0;
}
