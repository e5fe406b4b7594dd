/* Live Link Face takes (take.h): parsing from a buffer, every field and
 * every row checked; reading a file is a bounded read into that parser. */
#include "take.h"

#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifndef M_PI
#define M_PI 3.14159265358979323846
#endif

static int fail_msg(char *err, size_t errlen, int code, const char *fmt, ...) __attribute__((format(printf, 4, 5)));
static int fail_msg(char *err, size_t errlen, int code, const char *fmt, ...)
{
    if (err && errlen) {
        va_list ap;
        va_start(ap, fmt);
        vsnprintf(err, errlen, fmt, ap);
        va_end(ap);
    }
    return code;
}

int take_detect(const char *buf, size_t len)
{
    return buf && len >= 9 && !memcmp(buf, "Timecode,", 9);
}

void take_free(take_data *t)
{
    if (!t) return;
    free(t->t);
    free(t->curves);
    free(t->state);
    free(t);
}

/* The next field of a line: [p, end) up to a comma, blanks around it
 * trimmed. Returns 1 when more fields follow, 0 at the line's end, -1 when
 * the field does not fit cap. */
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
    return c < end;
}

/* HH:MM:SS:FF[.fff] at `fps` -> seconds; -1 when it does not parse or a
 * part is out of its range (a frame number past the rate is a wrong rate,
 * not a later second). */
static double timecode_s(const char *s, double fps)
{
    int hh, mm, ss, used = 0;
    double ff;
    if (sscanf(s, "%d:%d:%d:%lf%n", &hh, &mm, &ss, &ff, &used) != 4 || s[used]) return -1;
    if (hh < 0 || mm < 0 || mm > 59 || ss < 0 || ss > 59 || !(ff >= 0) || ff >= fps + 1) return -1;
    return hh * 3600.0 + mm * 60.0 + ss + ff / fps;
}

/* "EyeBlinkLeft" (the app's header) -> the curve index, or -1. */
static int header_curve(const char *h)
{
    char low[96];
    snprintf(low, sizeof low, "%s", h);
    if (low[0] >= 'A' && low[0] <= 'Z') low[0] = (char)(low[0] - 'A' + 'a');
    return arkit_curve_index(low, strlen(low));
}

static int curve_value_ok(int ci, double v)
{
    return ci < ARKIT_SHAPE_CURVES ? v >= 0 && v <= 1 : fabs(v) <= M_PI;
}

#define MAX_COLS (2 + ARKIT_NCURVES + TAKE_MAX_STATE)
/* col[k] of a column: >= 0 a curve index; COL_TIME, COL_COUNT, or
 * COL_STATE - j for the j-th state column. */
#define COL_TIME (-1)
#define COL_COUNT (-2)
#define COL_STATE (-100)

/* The header line [q, le): fills col[] and t's state names; returns the
 * number of columns or a TAKE_E* code. */
static int parse_header(const char *q, const char *le, const char *name, int line, take_data *t, int *col,
                        char *err, size_t errlen)
{
    char f[96];
    int k = 0, more = 1;
    while (more) {
        if (k >= MAX_COLS) return fail_msg(err, errlen, TAKE_EFORMAT, "%s:%d: more than %d columns", name, line, MAX_COLS);
        more = next_field(&q, le, f, sizeof f);
        if (more < 0) return fail_msg(err, errlen, TAKE_EFORMAT, "%s:%d: column %d name too long", name, line, k + 1);
        if (k == 0) {
            if (strcmp(f, "Timecode"))
                return fail_msg(err, errlen, TAKE_EFORMAT,
                                "%s:%d: not a Live Link Face take: column 1 is \"%s\", not Timecode", name, line, f);
            col[k++] = COL_TIME;
            continue;
        }
        if (k == 1) {
            if (strcmp(f, "BlendShapeCount"))
                return fail_msg(err, errlen, TAKE_EFORMAT, "%s:%d: column 2 is \"%s\", not BlendShapeCount", name, line, f);
            col[k++] = COL_COUNT;
            continue;
        }
        if (!strncmp(f, "state_", 6)) {
            if (t->nstate >= TAKE_MAX_STATE || strlen(f + 6) >= TAKE_NAME_MAX)
                return fail_msg(err, errlen, TAKE_EFORMAT,
                                "%s:%d: column %d, state column \"%s\" (more than %d, or a name over %d bytes)", name,
                                line, k + 1, f, TAKE_MAX_STATE, TAKE_NAME_MAX - 1);
            snprintf(t->state_names[t->nstate], TAKE_NAME_MAX, "%s", f + 6);
            col[k++] = COL_STATE - t->nstate++;
            continue;
        }
        int ci = header_curve(f);
        if (ci < 0)
            return fail_msg(err, errlen, TAKE_EFORMAT, "%s:%d: column %d, \"%s\" is not an ARKit curve (nor state_NAME)",
                            name, line, k + 1, f);
        for (int j = 2; j < k; j++)
            if (col[j] == ci)
                return fail_msg(err, errlen, TAKE_EFORMAT, "%s:%d: column %d, curve \"%s\" appears twice", name, line,
                                k + 1, f);
        col[k++] = ci;
    }
    if (k < 3) return fail_msg(err, errlen, TAKE_EFORMAT, "%s:%d: no curve columns", name, line);
    return k;
}

/* Room for one more row. */
static int grow(take_data *t, int *cap, const char *name, char *err, size_t errlen)
{
    if (t->nrows < *cap) return 0;
    int nc = *cap ? *cap * 2 : 256;
    void *a = realloc(t->t, sizeof *t->t * (size_t)nc);
    if (a) t->t = a;
    void *b = a ? realloc(t->curves, sizeof *t->curves * (size_t)nc) : NULL;
    if (b) t->curves = b;
    void *c = b ? realloc(t->state, sizeof(float) * (size_t)nc * (size_t)(t->nstate ? t->nstate : 1)) : NULL;
    if (c) t->state = c;
    if (!c) return fail_msg(err, errlen, TAKE_ENOMEM, "%s: out of memory", name);
    *cap = nc;
    return 0;
}

/* One data line [q, le) into row t->nrows. */
static int parse_row(const char *q, const char *le, const char *name, int line, const int *col, int ncols, double *t0,
                     take_data *t, char *err, size_t errlen, double fps)
{
    char f[96];
    float *row = t->curves[t->nrows];
    memset(row, 0, sizeof t->curves[0]);
    int k = 0, more = 1;
    while (more) {
        if (k >= ncols) return fail_msg(err, errlen, TAKE_EFORMAT, "%s:%d: more fields than the header's %d", name, line, ncols);
        more = next_field(&q, le, f, sizeof f);
        if (more < 0) return fail_msg(err, errlen, TAKE_EFORMAT, "%s:%d: field %d too long", name, line, k + 1);
        if (col[k] == COL_TIME) {
            double tc = timecode_s(f, fps);
            if (tc < 0)
                return fail_msg(err, errlen, TAKE_EFORMAT, "%s:%d: field 1, timecode \"%s\" is not HH:MM:SS:FF[.fff] at %g fps",
                                name, line, f, fps);
            if (t->nrows == 0) *t0 = tc;
            double rel = tc - *t0;
            if (rel < 0 || (t->nrows && rel < t->t[t->nrows - 1]))
                return fail_msg(err, errlen, TAKE_EFORMAT, "%s:%d: field 1, timecode \"%s\" goes back in time", name, line, f);
            t->t[t->nrows] = rel;
        } else if (col[k] != COL_COUNT) {
            char *e2;
            errno = 0;
            double v = strtod(f, &e2);
            int ok = e2 != f && !*e2 && !errno && isfinite(v);
            if (col[k] >= 0) {
                if (ok) ok = curve_value_ok(col[k], v);
                if (!ok)
                    return fail_msg(err, errlen, TAKE_ERANGE, "%s:%d: field %d, %s = \"%s\" is not a number in %s", name,
                                    line, k + 1, arkit_curve_names[col[k]], f,
                                    col[k] < ARKIT_SHAPE_CURVES ? "[0, 1]" : "[-pi, pi]");
                row[col[k]] = (float)v;
            } else {
                int j = COL_STATE - col[k];
                if (!ok)
                    return fail_msg(err, errlen, TAKE_ERANGE, "%s:%d: field %d, state_%s = \"%s\" is not a number", name,
                                    line, k + 1, t->state_names[j], f);
                t->state[(size_t)t->nrows * (size_t)t->nstate + (size_t)j] = (float)v;
            }
        }
        k++;
    }
    if (k != ncols) return fail_msg(err, errlen, TAKE_EFORMAT, "%s:%d: %d fields, the header has %d", name, line, k, ncols);
    return 0;
}

int take_parse(const char *buf, size_t len, const char *name, double fps, take_data **out, char *err, size_t errlen)
{
    *out = NULL;
    if (!name) name = "take";
    if (!buf && len) return fail_msg(err, errlen, TAKE_EINVAL, "%s: no buffer", name);
    if (!(fps > 0 && fps <= 1000)) return fail_msg(err, errlen, TAKE_ERANGE, "%s: frame rate %g is not in (0, 1000]", name, fps);
    take_data *t = calloc(1, sizeof *t);
    if (!t) return fail_msg(err, errlen, TAKE_ENOMEM, "%s: out of memory", name);
    int col[MAX_COLS], ncols = 0, rc = 0, line = 0, cap = 0;
    double t0 = 0;
    const char *p = buf, *end = buf + len;
    while (p < end) {
        const char *eol = memchr(p, '\n', (size_t)(end - p));
        const char *le = eol ? eol : end;
        const char *q = p;
        line++;
        p = eol ? eol + 1 : end;
        if (le > q && le[-1] == '\r') le--;
        if (le == q) continue;
        if (!ncols) {
            rc = parse_header(q, le, name, line, t, col, err, errlen);
            if (rc < 0) goto fail;
            ncols = rc;
            rc = 0;
            continue;
        }
        if (t->nrows >= TAKE_MAX_ROWS) {
            rc = fail_msg(err, errlen, TAKE_ERANGE, "%s:%d: more than %d rows", name, line, TAKE_MAX_ROWS);
            goto fail;
        }
        if ((rc = grow(t, &cap, name, err, errlen)) < 0) goto fail;
        if ((rc = parse_row(q, le, name, line, col, ncols, &t0, t, err, errlen, fps)) < 0) goto fail;
        t->nrows++;
    }
    if (!ncols) { rc = fail_msg(err, errlen, TAKE_EFORMAT, "%s: empty file", name); goto fail; }
    if (!t->nrows) { rc = fail_msg(err, errlen, TAKE_EFORMAT, "%s: no rows after the header", name); goto fail; }
    *out = t;
    return 0;
fail:
    take_free(t);
    return rc;
}

int take_load(const char *path, double fps, take_data **out, char *err, size_t errlen)
{
    *out = NULL;
    FILE *f = fopen(path, "rb");
    if (!f) return fail_msg(err, errlen, TAKE_EIO, "%s: %s", path, strerror(errno));
    size_t cap = 1 << 16, n = 0;
    char *buf = malloc(cap);
    int rc = 0;
    while (buf) {
        if (n == cap) {
            if (cap >= TAKE_MAX_BYTES) {
                rc = fail_msg(err, errlen, TAKE_ERANGE, "%s: larger than %zu bytes", path, TAKE_MAX_BYTES);
                break;
            }
            char *nb = realloc(buf, cap * 2);
            if (!nb) {
                free(buf);
                buf = NULL;
                break;
            }
            buf = nb;
            cap *= 2;
        }
        size_t k = fread(buf + n, 1, cap - n, f);
        n += k;
        if (k == 0) break;
    }
    if (!buf) rc = fail_msg(err, errlen, TAKE_ENOMEM, "%s: out of memory", path);
    else if (!rc && ferror(f)) rc = fail_msg(err, errlen, TAKE_EIO, "%s: read error", path);
    fclose(f);
    if (!rc) rc = take_parse(buf, n, path, fps, out, err, errlen);
    free(buf);
    return rc;
}
