/* Live Link Face takes (the app's CSV) for `blush-client play`: parsing
 * only, from a buffer; every field and every row checked. */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "blush_client.h"
#include "wire.h"

int blush_client_take_detect(const char *buf, size_t len)
{
    return len >= 9 && !memcmp(buf, "Timecode,", 9);
}

void blush_client_take_free(blush_client_take *t)
{
    if (!t) return;
    free(t->t);
    free(t->curves);
    free(t->state);
    free(t);
}

/* The next field of a line: [p, end) up to a comma. */
static int next_field(const char **p, const char *end, char *out, size_t cap)
{
    const char *s = *p, *c = s;
    while (c < end && *c != ',') c++;
    size_t n = (size_t)(c - s);
    while (n && (s[n - 1] == ' ' || s[n - 1] == '\t' || s[n - 1] == '\r')) n--;
    while (n && (*s == ' ' || *s == '\t')) { s++; n--; }
    if (n >= cap) return -1;
    memcpy(out, s, n);
    out[n] = 0;
    *p = c < end ? c + 1 : c;
    return c < end; /* 1: more fields follow */
}

static double timecode_s(const char *s, double fps)
{
    int hh, mm, ss, used = 0;
    double ff;
    if (sscanf(s, "%d:%d:%d:%lf%n", &hh, &mm, &ss, &ff, &used) != 4 || s[used]) return -1;
    if (hh < 0 || mm < 0 || mm > 59 || ss < 0 || ss > 59 || !(ff >= 0) || ff >= fps + 1) return -1;
    return hh * 3600.0 + mm * 60.0 + ss + ff / fps;
}

#define MAX_COLS (2 + WIRE_NCURVES + BLUSH_CLIENT_MAX_BASES + 1)

int blush_client_take_parse(const char *buf, size_t len, const char *name, double fps, blush_client_take **out,
                            blush_client_error *err)
{
    *out = NULL;
    if (!name) name = "take";
    if (!(fps > 0 && fps <= 1000)) return blush_client_error_set(err, BLUSH_CLIENT_ERANGE, "%s: frame rate %g", name, fps);
    blush_client_take *t = calloc(1, sizeof *t);
    if (!t) return blush_client_error_set(err, BLUSH_CLIENT_ENOMEM, "out of memory");
    /* col[k]: >= 0 a curve index; -1 Timecode; -2 BlendShapeCount;
     * -100 - j the j-th state column. */
    int col[MAX_COLS], ncols = 0, rc = 0, line = 0, cap = 0;
    char f[96];
    double t0 = 0;
    const char *p = buf, *end = buf + len;
    while (p < end) {
        const char *eol = memchr(p, '\n', (size_t)(end - p));
        const char *le = eol ? eol : end;
        line++;
        const char *q = p;
        p = eol ? eol + 1 : end;
        if (le > q && le[-1] == '\r') le--;
        if (le == q) continue;
        int k = 0, more = 1;
        if (!ncols) {
            while (more) {
                if (k >= MAX_COLS) { rc = blush_client_error_set(err, BLUSH_CLIENT_EFORMAT, "%s:%d: more than %d columns", name, line, MAX_COLS); goto fail; }
                more = next_field(&q, le, f, sizeof f);
                if (more < 0) { rc = blush_client_error_set(err, BLUSH_CLIENT_EFORMAT, "%s:%d: column %d name too long", name, line, k + 1); goto fail; }
                if (k == 0) {
                    if (strcmp(f, "Timecode")) { rc = blush_client_error_set(err, BLUSH_CLIENT_EFORMAT, "%s:%d: a take starts with Timecode, not \"%s\"", name, line, f); goto fail; }
                    col[k++] = -1;
                    continue;
                }
                if (k == 1) {
                    if (strcmp(f, "BlendShapeCount")) { rc = blush_client_error_set(err, BLUSH_CLIENT_EFORMAT, "%s:%d: column 2 is \"%s\", not BlendShapeCount", name, line, f); goto fail; }
                    col[k++] = -2;
                    continue;
                }
                if (!strncmp(f, "state_", 6)) {
                    if (t->nstate > BLUSH_CLIENT_MAX_BASES || strlen(f + 6) >= BLUSH_CLIENT_NAME_MAX) {
                        rc = blush_client_error_set(err, BLUSH_CLIENT_EFORMAT, "%s:%d: state column \"%s\" (too many or too long)", name, line, f);
                        goto fail;
                    }
                    snprintf(t->state_names[t->nstate], BLUSH_CLIENT_NAME_MAX, "%s", f + 6);
                    col[k++] = -100 - t->nstate++;
                    continue;
                }
                char low[96];
                snprintf(low, sizeof low, "%s", f);
                if (low[0] >= 'A' && low[0] <= 'Z') low[0] = (char)(low[0] - 'A' + 'a');
                int ci = wire_curve_index(wire_cstr(low));
                if (ci < 0) { rc = blush_client_error_set(err, BLUSH_CLIENT_EFORMAT, "%s:%d: column \"%s\" is not an ARKit curve (nor state_NAME)", name, line, f); goto fail; }
                for (int j = 2; j < k; j++)
                    if (col[j] == ci) { rc = blush_client_error_set(err, BLUSH_CLIENT_EFORMAT, "%s:%d: curve \"%s\" appears twice", name, line, f); goto fail; }
                col[k++] = ci;
            }
            ncols = k;
            if (ncols < 3) { rc = blush_client_error_set(err, BLUSH_CLIENT_EFORMAT, "%s:%d: no curve columns", name, line); goto fail; }
            continue;
        }
        if (t->nrows >= BLUSH_CLIENT_TAKE_MAX_ROWS) { rc = blush_client_error_set(err, BLUSH_CLIENT_ERANGE, "%s: more than %d rows", name, BLUSH_CLIENT_TAKE_MAX_ROWS); goto fail; }
        if (t->nrows == cap) {
            int nc = cap ? cap * 2 : 256;
            void *a = realloc(t->t, sizeof *t->t * (size_t)nc);
            if (a) t->t = a;
            void *b = a ? realloc(t->curves, sizeof *t->curves * (size_t)nc) : NULL;
            if (b) t->curves = b;
            void *c = b ? realloc(t->state, sizeof(float) * (size_t)nc * (size_t)(t->nstate ? t->nstate : 1)) : NULL;
            if (c) t->state = c;
            if (!c) { rc = blush_client_error_set(err, BLUSH_CLIENT_ENOMEM, "%s: out of memory", name); goto fail; }
            cap = nc;
        }
        float *row = t->curves[t->nrows];
        memset(row, 0, sizeof t->curves[0]);
        while (more) {
            if (k >= ncols) { rc = blush_client_error_set(err, BLUSH_CLIENT_EFORMAT, "%s:%d: more fields than the header's %d", name, line, ncols); goto fail; }
            more = next_field(&q, le, f, sizeof f);
            if (more < 0) { rc = blush_client_error_set(err, BLUSH_CLIENT_EFORMAT, "%s:%d: field %d too long", name, line, k + 1); goto fail; }
            if (col[k] == -1) {
                double tc = timecode_s(f, fps);
                if (tc < 0) { rc = blush_client_error_set(err, BLUSH_CLIENT_EFORMAT, "%s:%d: timecode \"%s\" is not HH:MM:SS:FF[.fff]", name, line, f); goto fail; }
                if (t->nrows == 0) t0 = tc;
                double rel = tc - t0;
                if (rel < 0 || (t->nrows && rel < t->t[t->nrows - 1])) {
                    rc = blush_client_error_set(err, BLUSH_CLIENT_EFORMAT, "%s:%d: timecode \"%s\" goes back in time", name, line, f);
                    goto fail;
                }
                t->t[t->nrows] = rel;
            } else if (col[k] != -2) {
                char *e2;
                errno = 0;
                double v = strtod(f, &e2);
                int ok = e2 != f && !*e2 && !errno && isfinite(v);
                if (col[k] >= 0) {
                    if (ok) ok = wire_curve_value_valid(col[k], (float)v);
                    if (!ok) {
                        rc = blush_client_error_set(err, BLUSH_CLIENT_ERANGE, "%s:%d: %s = \"%s\" is not a number in %s", name, line,
                                                    wire_curve_names[col[k]], f, col[k] < WIRE_CURVE_SHAPES ? "[0, 1]" : "[-pi, pi]");
                        goto fail;
                    }
                    row[col[k]] = (float)v;
                } else {
                    if (!ok) { rc = blush_client_error_set(err, BLUSH_CLIENT_ERANGE, "%s:%d: field %d \"%s\" is not a number", name, line, k + 1, f); goto fail; }
                    t->state[(size_t)t->nrows * (size_t)t->nstate + (size_t)(-100 - col[k])] = (float)v;
                }
            }
            k++;
        }
        if (k != ncols) { rc = blush_client_error_set(err, BLUSH_CLIENT_EFORMAT, "%s:%d: %d fields, the header has %d", name, line, k, ncols); goto fail; }
        t->nrows++;
    }
    if (!ncols) { rc = blush_client_error_set(err, BLUSH_CLIENT_EFORMAT, "%s: empty", name); goto fail; }
    if (!t->nrows) { rc = blush_client_error_set(err, BLUSH_CLIENT_EFORMAT, "%s: no rows after the header", name); goto fail; }
    *out = t;
    return 0;
fail:
    blush_client_take_free(t);
    return rc;
}

int blush_client_take_load(const char *path, double fps, blush_client_take **out, blush_client_error *err)
{
    *out = NULL;
    FILE *f = fopen(path, "rb");
    if (!f) return blush_client_error_set(err, BLUSH_CLIENT_EIO, "%s: %s", path, strerror(errno));
    /* 16 MiB holds an hour of 61 curves at 60 Hz written with short numbers. */
    size_t cap = 1 << 16, n = 0, limit = 64u << 20;
    char *buf = malloc(cap);
    int rc = 0;
    while (buf) {
        if (n == cap) {
            if (cap >= limit) { rc = blush_client_error_set(err, BLUSH_CLIENT_ERANGE, "%s: larger than %zu bytes", path, limit); break; }
            char *nb = realloc(buf, cap * 2);
            if (!nb) break;
            buf = nb;
            cap *= 2;
        }
        size_t k = fread(buf + n, 1, cap - n, f);
        n += k;
        if (k == 0) break;
    }
    if (!buf) rc = blush_client_error_set(err, BLUSH_CLIENT_ENOMEM, "out of memory");
    else if (!rc && ferror(f)) rc = blush_client_error_set(err, BLUSH_CLIENT_EIO, "%s: read error", path);
    fclose(f);
    if (!rc) rc = blush_client_take_parse(buf, n, path, fps, out, err);
    free(buf);
    return rc;
}
