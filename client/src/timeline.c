/* Timeline CSV: a pure parser over a buffer (fuzzed by
 * tests/fuzz/fuzz_timeline.c) plus sampling with linear interpolation.
 * The format is specified in blush_client.h next to the declarations. */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "blush_client.h"
#include "rig.h"

/* t, up to BLUSH_CLIENT_MAX_BASES basis columns, global_scale. */
#define TL_MAX_FIELDS (BLUSH_CLIENT_MAX_BASES + 2)

typedef struct field {
    const char *p;
    size_t n;
} field;

/* A field's text made safe to print: bounded, non-printables as '?', so a
 * hostile file cannot smuggle control characters into a terminal. */
static const char *printable(const field *f, char *buf, size_t len)
{
    size_t n = f->n < len - 4 ? f->n : len - 4, o = 0;
    for (size_t i = 0; i < n; i++) {
        unsigned char ch = (unsigned char)f->p[i];
        buf[o++] = (ch >= 32 && ch < 127) ? (char)ch : '?';
    }
    if (n < f->n) { buf[o++] = '.'; buf[o++] = '.'; buf[o++] = '.'; }
    buf[o] = 0;
    return buf;
}

static int is_blank(char c) { return c == ' ' || c == '\t'; }

/* Splits [p, p+n) at commas, trimming blanks; returns the field count or
 * -1 when there are more than max. */
static int split(const char *p, size_t n, field *out, int max)
{
    int k = 0;
    size_t start = 0;
    for (size_t i = 0; i <= n; i++) {
        if (i == n || p[i] == ',') {
            if (k >= max) return -1;
            size_t a = start, b = i;
            while (a < b && is_blank(p[a])) a++;
            while (b > a && is_blank(p[b - 1])) b--;
            out[k].p = p + a;
            out[k].n = b - a;
            k++;
            start = i + 1;
        }
    }
    return k;
}

static int field_is(const field *f, const char *s)
{
    size_t n = strlen(s);
    return f->n == n && memcmp(f->p, s, n) == 0;
}

static int field_is_basis_name(const field *f)
{
    if (f->n < 1 || f->n >= BLUSH_CLIENT_NAME_MAX) return 0;
    for (size_t i = 0; i < f->n; i++) {
        char ch = f->p[i];
        if (!((ch >= 'a' && ch <= 'z') || (ch >= '0' && ch <= '9') || ch == '_')) return 0;
    }
    return 1;
}

/* Decimal numbers only, read as every weight is (rig.h). 0 on success,
 * else a reason. */
static const char *parse_number(const field *f, double *out)
{
    return rig_decimal_parse(f->p, f->n, out);
}

void blush_client_timeline_free(blush_client_timeline *tl)
{
    if (!tl) return;
    free(tl->t);
    free(tl->w);
    free(tl->scale);
    free(tl);
}

/* Grows the row arrays to hold at least `need` rows. */
static int grow(blush_client_timeline *tl, int *cap, int need)
{
    if (need <= *cap) return 0;
    int nc = *cap ? *cap * 2 : 64;
    if (nc > BLUSH_CLIENT_TIMELINE_MAX_ROWS) nc = BLUSH_CLIENT_TIMELINE_MAX_ROWS;
    size_t nb = tl->nbases ? (size_t)tl->nbases : 1;
    double *t = realloc(tl->t, sizeof(double) * (size_t)nc);
    if (!t) return -1;
    tl->t = t;
    float *w = realloc(tl->w, sizeof(float) * (size_t)nc * nb);
    if (!w) return -1;
    tl->w = w;
    float *s = realloc(tl->scale, sizeof(float) * (size_t)nc);
    if (!s) return -1;
    tl->scale = s;
    *cap = nc;
    return 0;
}

int blush_client_timeline_parse(const char *buf, size_t len, const char *name,
                                blush_client_timeline **out, blush_client_error *err)
{
    field f[TL_MAX_FIELDS + 1];
    char pv[48];
    int rc = 0, cap = 0, header_line = 0, scale_col = -1;
    double prev_t = 0;
    int prev_line = 0;
    /* Column index (field position) -> basis index, or -1 for t/scale. */
    int colmap[TL_MAX_FIELDS];
    int nfields = 0;
    *out = NULL;
    if (!name) name = "timeline";
    if (!buf && len) return blush_client_error_set(err, BLUSH_CLIENT_EINVAL, "%s: no buffer", name);
    if (len > BLUSH_CLIENT_TIMELINE_MAX_BYTES)
        return blush_client_error_set(err, BLUSH_CLIENT_ERANGE, "%s: %zu bytes, more than the %u allowed",
                                      name, len, BLUSH_CLIENT_TIMELINE_MAX_BYTES);
    blush_client_timeline *tl = calloc(1, sizeof *tl);
    if (!tl) return blush_client_error_set(err, BLUSH_CLIENT_ENOMEM, "%s: out of memory", name);

    size_t pos = 0;
    int line = 0;
    while (pos < len) {
        line++;
        const char *p = buf + pos;
        const char *nl = memchr(p, '\n', len - pos);
        size_t n = nl ? (size_t)(nl - p) : len - pos;
        pos += n + (nl ? 1 : 0);
        if (n && p[n - 1] == '\r') n--;
        size_t a = 0;
        while (a < n && is_blank(p[a])) a++;
        if (a == n || p[a] == '#') continue;

        int k = split(p, n, f, TL_MAX_FIELDS + 1);
        if (!header_line) {
            header_line = line;
            if (k < 0 || k > TL_MAX_FIELDS) {
                rc = blush_client_error_set(err, BLUSH_CLIENT_ERANGE,
                                            "%s:%d: more than %d columns (t, %d bases, global_scale)",
                                            name, line, TL_MAX_FIELDS, BLUSH_CLIENT_MAX_BASES);
                goto fail;
            }
            if (!field_is(&f[0], "t")) {
                rc = blush_client_error_set(err, BLUSH_CLIENT_EFORMAT,
                                            "%s:%d: column 1: header must start with \"t\", not \"%s\"",
                                            name, line, printable(&f[0], pv, sizeof pv));
                goto fail;
            }
            colmap[0] = -1;
            for (int i = 1; i < k; i++) {
                for (int j = 0; j < i; j++) {
                    if (f[j].n == f[i].n && memcmp(f[j].p, f[i].p, f[i].n) == 0) {
                        rc = blush_client_error_set(err, BLUSH_CLIENT_EFORMAT,
                                                    "%s:%d: column %d: \"%s\" appears twice", name,
                                                    line, i + 1, printable(&f[i], pv, sizeof pv));
                        goto fail;
                    }
                }
                if (field_is(&f[i], "global_scale")) {
                    scale_col = i;
                    colmap[i] = -1;
                    tl->has_scale = 1;
                } else if (field_is_basis_name(&f[i])) {
                    if (tl->nbases >= BLUSH_CLIENT_MAX_BASES) {
                        rc = blush_client_error_set(err, BLUSH_CLIENT_ERANGE,
                                                    "%s:%d: more than %d basis columns", name, line,
                                                    BLUSH_CLIENT_MAX_BASES);
                        goto fail;
                    }
                    memcpy(tl->names[tl->nbases], f[i].p, f[i].n);
                    tl->names[tl->nbases][f[i].n] = 0;
                    colmap[i] = tl->nbases++;
                } else {
                    rc = blush_client_error_set(err, BLUSH_CLIENT_EFORMAT,
                                                "%s:%d: column %d: \"%s\" is neither a basis name "
                                                "([a-z0-9_]{1,31}) nor global_scale",
                                                name, line, i + 1, printable(&f[i], pv, sizeof pv));
                    goto fail;
                }
            }
            nfields = k;
            continue;
        }

        if (k != nfields) {
            if (k < 0)
                rc = blush_client_error_set(err, BLUSH_CLIENT_EFORMAT,
                                            "%s:%d: more fields than the header's %d", name, line, nfields);
            else
                rc = blush_client_error_set(err, BLUSH_CLIENT_EFORMAT,
                                            "%s:%d: %d field%s, the header (line %d) has %d", name, line,
                                            k, k == 1 ? "" : "s", header_line, nfields);
            goto fail;
        }
        if (tl->nrows >= BLUSH_CLIENT_TIMELINE_MAX_ROWS) {
            rc = blush_client_error_set(err, BLUSH_CLIENT_ERANGE, "%s:%d: more than %d rows", name, line,
                                        BLUSH_CLIENT_TIMELINE_MAX_ROWS);
            goto fail;
        }
        if (grow(tl, &cap, tl->nrows + 1) < 0) {
            rc = blush_client_error_set(err, BLUSH_CLIENT_ENOMEM, "%s:%d: out of memory", name, line);
            goto fail;
        }
        int r = tl->nrows;
        tl->scale[r] = 1.0f;
        for (int i = 0; i < k; i++) {
            const char *col = i == 0 ? "t" : i == scale_col ? "global_scale" : tl->names[colmap[i]];
            double v = 0;
            const char *why = parse_number(&f[i], &v);
            if (why) {
                rc = blush_client_error_set(err, BLUSH_CLIENT_EFORMAT, "%s:%d: column \"%s\": \"%s\" %s",
                                            name, line, col, printable(&f[i], pv, sizeof pv), why);
                goto fail;
            }
            if (i == 0) {
                if (v < 0) {
                    rc = blush_client_error_set(err, BLUSH_CLIENT_ERANGE,
                                                "%s:%d: column \"t\": value %s is negative", name, line,
                                                printable(&f[i], pv, sizeof pv));
                    goto fail;
                }
                if (r > 0 && !(v > prev_t)) {
                    rc = blush_client_error_set(err, BLUSH_CLIENT_ERANGE,
                                                "%s:%d: column \"t\": value %s is not after %.9g (line %d)",
                                                name, line, printable(&f[i], pv, sizeof pv), prev_t,
                                                prev_line);
                    goto fail;
                }
                tl->t[r] = v;
            } else if (i == scale_col) {
                if (v < 0 || v > 4) {
                    rc = blush_client_error_set(err, BLUSH_CLIENT_ERANGE,
                                                "%s:%d: column \"global_scale\": value %s outside [0, 4]",
                                                name, line, printable(&f[i], pv, sizeof pv));
                    goto fail;
                }
                tl->scale[r] = (float)v;
            } else {
                if (v < 0 || v > 1) {
                    rc = blush_client_error_set(err, BLUSH_CLIENT_ERANGE,
                                                "%s:%d: column \"%s\": value %s outside [0, 1]", name,
                                                line, col, printable(&f[i], pv, sizeof pv));
                    goto fail;
                }
                tl->w[(size_t)r * (size_t)tl->nbases + (size_t)colmap[i]] = (float)v;
            }
        }
        prev_t = tl->t[r];
        prev_line = line;
        tl->nrows++;
    }
    if (!header_line) {
        rc = blush_client_error_set(err, BLUSH_CLIENT_EFORMAT, "%s: no header row (expected \"t,...\")", name);
        goto fail;
    }
    if (tl->nrows == 0) {
        rc = blush_client_error_set(err, BLUSH_CLIENT_EFORMAT, "%s:%d: no data rows after the header", name,
                                    header_line);
        goto fail;
    }
    *out = tl;
    return 0;

fail:
    blush_client_timeline_free(tl);
    return rc;
}

int blush_client_timeline_load(const char *path, blush_client_timeline **out, blush_client_error *err)
{
    *out = NULL;
    FILE *fp = fopen(path, "rb");
    if (!fp) return blush_client_error_set(err, BLUSH_CLIENT_EIO, "%s: %s", path, strerror(errno));
    struct stat st;
    if (fstat(fileno(fp), &st) < 0 || !S_ISREG(st.st_mode)) {
        fclose(fp);
        return blush_client_error_set(err, BLUSH_CLIENT_EIO, "%s: not a regular file", path);
    }
    if ((unsigned long long)st.st_size > BLUSH_CLIENT_TIMELINE_MAX_BYTES) {
        fclose(fp);
        return blush_client_error_set(err, BLUSH_CLIENT_ERANGE, "%s: %lld bytes, more than the %u allowed",
                                      path, (long long)st.st_size, BLUSH_CLIENT_TIMELINE_MAX_BYTES);
    }
    size_t n = (size_t)st.st_size;
    char *buf = malloc(n ? n : 1);
    if (!buf) {
        fclose(fp);
        return blush_client_error_set(err, BLUSH_CLIENT_ENOMEM, "%s: out of memory", path);
    }
    size_t got = fread(buf, 1, n, fp);
    int rerr = ferror(fp);
    fclose(fp);
    if (rerr || got != n) {
        free(buf);
        return blush_client_error_set(err, BLUSH_CLIENT_EIO, "%s: read error", path);
    }
    /* Errors name the file as the user typed it. */
    int rc = blush_client_timeline_parse(buf, n, path, out, err);
    free(buf);
    return rc;
}

double blush_client_timeline_duration(const blush_client_timeline *tl)
{
    return tl->nrows ? tl->t[tl->nrows - 1] : 0.0;
}

void blush_client_timeline_sample(const blush_client_timeline *tl, double t, blush_client_state *out)
{
    blush_client_state_init(out);
    out->n = tl->nbases;
    for (int j = 0; j < tl->nbases; j++) memcpy(out->names[j], tl->names[j], BLUSH_CLIENT_NAME_MAX);
    int r0, r1;
    double a = 0;
    if (!(t > tl->t[0])) {
        r0 = r1 = 0;
    } else if (t >= tl->t[tl->nrows - 1]) {
        r0 = r1 = tl->nrows - 1;
    } else {
        /* Last row with t[r] <= t: rows are strictly increasing. */
        int lo = 0, hi = tl->nrows - 1;
        while (hi - lo > 1) {
            int mid = lo + (hi - lo) / 2;
            if (tl->t[mid] <= t) lo = mid;
            else hi = mid;
        }
        r0 = lo;
        r1 = hi;
        a = (t - tl->t[r0]) / (tl->t[r1] - tl->t[r0]);
    }
    const float *w0 = tl->w + (size_t)r0 * (size_t)tl->nbases;
    const float *w1 = tl->w + (size_t)r1 * (size_t)tl->nbases;
    for (int j = 0; j < tl->nbases; j++) {
        double v = w0[j] + a * (w1[j] - w0[j]);
        /* Rounding must never leave the range the server enforces. */
        out->weights[j] = (float)(v < 0 ? 0 : v > 1 ? 1 : v);
    }
    double s = tl->scale[r0] + a * (tl->scale[r1] - tl->scale[r0]);
    out->global_scale = (float)(s < 0 ? 0 : s > 4 ? 4 : s);
}
