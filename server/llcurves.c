/* The Live Link curve pipeline (llcurves.h): range clamps and the
 * --curve-map file. */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "llcurves.h"

#define LLC_PI 3.14159265358979323846f

void srv_curve_range(int curve, float *lo, float *hi)
{
    if (curve < WIRE_CURVE_SHAPES) { *lo = 0.0f; *hi = 1.0f; }
    else { *lo = -LLC_PI; *hi = LLC_PI; }
}

void srv_curve_map_identity(srv_curve_map *m)
{
    memset(m, 0, sizeof *m);
    for (int i = 0; i < WIRE_NCURVES; i++) {
        m->gain[i] = 1.0f;
        srv_curve_range(i, &m->lo[i], &m->hi[i]);
    }
}

/* A whole field as a finite float, or -1. */
static int num(const char *s, float *out)
{
    while (*s == ' ' || *s == '\t') s++;
    if (!*s) return -1;
    char *end;
    errno = 0;
    double v = strtod(s, &end);
    while (*end == ' ' || *end == '\t') end++;
    if (*end || errno == ERANGE || !isfinite(v) || fabs(v) > 1e30) return -1;
    *out = (float)v;
    return 0;
}

static void trim(char *s)
{
    size_t n = strlen(s);
    while (n && (s[n - 1] == '\n' || s[n - 1] == '\r' || s[n - 1] == ' ' || s[n - 1] == '\t')) s[--n] = 0;
    size_t k = 0;
    while (s[k] == ' ' || s[k] == '\t') k++;
    if (k) memmove(s, s + k, n - k + 1);
}

int srv_curve_map_load(const char *path, srv_curve_map *out, char *err, size_t errlen)
{
    FILE *f = fopen(path, "r");
    if (!f) { snprintf(err, errlen, "%s: %s", path, strerror(errno)); return -1; }
    srv_curve_map m;
    srv_curve_map_identity(&m);
    int seen[WIRE_NCURVES] = { 0 };
    char line[512];
    int ln = 0, rc = 0;
    static const char *const field[5] = { "curve", "gain", "offset", "min", "max" };
    while (fgets(line, sizeof line, f)) {
        ln++;
        if (!strchr(line, '\n') && !feof(f)) {
            snprintf(err, errlen, "%s:%d: line longer than %zu bytes", path, ln, sizeof line - 2);
            rc = -1;
            break;
        }
        trim(line);
        if (!line[0] || line[0] == '#') continue;
        char *col[6];
        int n = 0;
        for (char *p = line, *tok; (tok = strsep(&p, ",")) != NULL;) {
            if (n < 6) col[n] = tok;
            n++;
        }
        if (n != 5) {
            snprintf(err, errlen, "%s:%d: %d fields, expected 5 (curve,gain,offset,min,max)", path, ln, n);
            rc = -1;
            break;
        }
        for (int i = 0; i < 5; i++) trim(col[i]);
        if (!strcmp(col[0], "curve") && !strcmp(col[1], "gain")) continue; /* the header */
        int c = wire_curve_index(wire_cstr(col[0]));
        if (c < 0) {
            snprintf(err, errlen, "%s:%d: curve \"%s\" is not one of the 61 Live Link curve names", path, ln, col[0]);
            rc = -1;
            break;
        }
        if (seen[c]) {
            snprintf(err, errlen, "%s:%d: curve %s already mapped on line %d", path, ln, col[0], seen[c]);
            rc = -1;
            break;
        }
        float v[5];
        int bad = 0;
        for (int i = 1; i < 5 && !bad; i++)
            if (num(col[i], &v[i]) < 0) {
                snprintf(err, errlen, "%s:%d: %s \"%s\" of %s is not a finite number", path, ln, field[i], col[i],
                         col[0]);
                bad = 1;
            }
        if (bad) { rc = -1; break; }
        float lo, hi;
        srv_curve_range(c, &lo, &hi);
        if (v[3] > v[4]) {
            snprintf(err, errlen, "%s:%d: %s min %g is above max %g", path, ln, col[0], (double)v[3], (double)v[4]);
            rc = -1;
            break;
        }
        if (v[3] < lo || v[4] > hi) {
            snprintf(err, errlen, "%s:%d: %s min..max %g..%g is outside the curve's range %g..%g", path, ln, col[0],
                     (double)v[3], (double)v[4], (double)lo, (double)hi);
            rc = -1;
            break;
        }
        seen[c] = ln;
        m.gain[c] = v[1];
        m.offset[c] = v[2];
        m.lo[c] = v[3];
        m.hi[c] = v[4];
        m.rows++;
    }
    if (rc == 0 && ferror(f)) { snprintf(err, errlen, "%s: read error", path); rc = -1; }
    fclose(f);
    if (rc == 0) *out = m;
    return rc;
}

void srv_curve_sanitize(const float *in, const float *prev, float *out, srv_curve_clamps *c)
{
    for (int i = 0; i < WIRE_NCURVES; i++) {
        float v = in[i], lo, hi;
        srv_curve_range(i, &lo, &hi);
        if (!isfinite(v)) {
            /* Nothing to clamp towards: hold the last value rather than
             * jump to a bound. */
            c->nonfinite++;
            out[i] = prev[i];
        } else if (v < lo || v > hi) {
            c->range++;
            out[i] = v < lo ? lo : hi;
        } else {
            out[i] = v;
        }
    }
}

void srv_curve_calibrate(const float *rest, const float *in, float *out)
{
    for (int i = 0; i < WIRE_NCURVES; i++) {
        if (i >= WIRE_CURVE_SHAPES || rest[i] <= 0.0f) { out[i] = in[i]; continue; }
        float r = rest[i];
        float v = r >= 1.0f ? 0.0f : (in[i] - r) / (1.0f - r);
        out[i] = v < 0.0f ? 0.0f : v > 1.0f ? 1.0f : v;
    }
}

int srv_filter_parse(const char *s, srv_filter *f, char *err, size_t errlen)
{
    memset(f, 0, sizeof *f);
    f->dcut = 1.0;
    if (!s || !strcmp(s, "none")) return 0;
    char *end;
    if (!strncmp(s, "ema:", 4)) {
        errno = 0;
        double t = strtod(s + 4, &end);
        if (s[4] && !*end && !errno && t >= 1 && t <= 10000) {
            f->kind = SRV_FILTER_EMA;
            f->tau_s = t * 1e-3;
            return 0;
        }
        snprintf(err, errlen, "--curve-filter %s: ema:T takes T in milliseconds, 1 to 10000", s);
        return -1;
    }
    if (!strncmp(s, "oneeuro:", 8)) {
        errno = 0;
        double mc = strtod(s + 8, &end);
        if (s[8] && *end == ',' && !errno && mc >= 0.01 && mc <= 100) {
            const char *b = end + 1;
            double beta = strtod(b, &end);
            if (*b && !*end && !errno && beta >= 0 && beta <= 100) {
                f->kind = SRV_FILTER_ONEEURO;
                f->mincut = mc;
                f->beta = beta;
                return 0;
            }
        }
        snprintf(err, errlen, "--curve-filter %s: oneeuro:MINCUT,BETA takes MINCUT 0.01 to 100 Hz and BETA 0 to 100", s);
        return -1;
    }
    snprintf(err, errlen, "--curve-filter %s: expected none, ema:T or oneeuro:MINCUT,BETA", s);
    return -1;
}

void srv_filter_name(const srv_filter *f, char *out, size_t len)
{
    if (f->kind == SRV_FILTER_EMA) snprintf(out, len, "ema:%g", f->tau_s * 1e3);
    else if (f->kind == SRV_FILTER_ONEEURO) snprintf(out, len, "oneeuro:%g,%g", f->mincut, f->beta);
    else snprintf(out, len, "none");
}

float srv_filter_ema_alpha(double dt_s, double tau_s) { return (float)(1.0 - exp(-dt_s / tau_s)); }

/* The One Euro filter's smoothing factor for a cut-off (its paper, eq. 2
 * with tau = 1 / (2 pi fc)). */
static float euro_alpha(double dt, double fc)
{
    double tau = 1.0 / (2.0 * 3.14159265358979323846 * fc);
    return (float)(1.0 / (1.0 + tau / dt));
}

void srv_filter_step(const srv_filter *f, srv_filter_state *s, float *x, int n, double dt)
{
    if (n > WIRE_NCURVES) n = WIRE_NCURVES;
    if (f->kind == SRV_FILTER_NONE) return;
    if (!s->primed || !(dt > 0) || dt > 1.0) {
        memcpy(s->x, x, sizeof(float) * (size_t)n);
        memset(s->dx, 0, sizeof s->dx);
        s->primed = 1;
        return;
    }
    if (f->kind == SRV_FILTER_EMA) {
        float a = srv_filter_ema_alpha(dt, f->tau_s);
        for (int i = 0; i < n; i++) x[i] = s->x[i] = s->x[i] + a * (x[i] - s->x[i]);
        return;
    }
    float ad = euro_alpha(dt, f->dcut);
    for (int i = 0; i < n; i++) {
        float d = (float)((x[i] - s->x[i]) / dt);
        s->dx[i] += ad * (d - s->dx[i]);
        float a = euro_alpha(dt, f->mincut + f->beta * fabsf(s->dx[i]));
        x[i] = s->x[i] = s->x[i] + a * (x[i] - s->x[i]);
    }
}

void srv_curve_map_apply(const srv_curve_map *m, const float *in, float *out)
{
    for (int i = 0; i < WIRE_NCURVES; i++) {
        float v = m->gain[i] * in[i] + m->offset[i];
        out[i] = v < m->lo[i] ? m->lo[i] : v > m->hi[i] ? m->hi[i] : v;
    }
}
