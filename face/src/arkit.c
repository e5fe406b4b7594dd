/* Face-tracking curves (ARKit, as Live Link Face sends them) -> the face
 * mesh's blend-shape weights, and the head rotation for served frames.
 *
 * The 52 ARKit coefficients map through the mesh's own `arkit52` table
 * (assets/face/LAYOUT.md: xxxLeft -> xxx_L, browInnerUp and cheekPuff to
 * both sides, tongueOut to nothing). The eye-look coefficients are blend
 * shapes of the ICT skin, so the eyes' surroundings follow the gaze through
 * the same table. The nine rotations (52-60) are radians: headYaw, headPitch
 * and headRoll turn the head about the neck; the eye rotations repeat what
 * the eyeLook coefficients already say, so they drive nothing here. */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "face_internal.h"

int face_arkit_index(const char *name)
{
    int i = name ? arkit_curve_index(name, strlen(name)) : -1;
    return i >= 0 ? i : RIG_ENOTFOUND;
}

int face_arkit_shape_weights(const face_mesh *m, const float *curves, float *weights, int nweights, char *err,
                            size_t errlen)
{
    if (!m || !curves || !weights || nweights < m->nshapes)
        return face__err(err, errlen, RIG_EINVAL, "arkit: bad arguments");
    for (int i = 0; i < nweights; i++) weights[i] = 0.0f;
    for (int c = 0; c < FACE_ARKIT_SHAPE_CURVES; c++) {
        float v = curves[c];
        if (!isfinite(v) || v < 0.0f || v > 1.0f)
            return face__err(err, errlen, RIG_ERANGE, "arkit: curve %s is %g, not in [0, 1]",
                            arkit_curve_names[c], (double)v);
        if (v == 0.0f) continue;
        const face_mesh_arkit *e = NULL;
        for (int k = 0; k < m->narkit; k++)
            if (!strcmp(m->arkit[k].name, arkit_curve_names[c])) e = &m->arkit[k];
        if (!e) continue; /* the mesh has no shape for it (tongueOut) */
        for (int s = 0; s < e->nshapes; s++)
            if (e->shape[s] >= 0 && e->shape[s] < m->nshapes) weights[e->shape[s]] = v;
    }
    int active = 0;
    for (int i = 0; i < m->nshapes; i++) active += weights[i] != 0.0f;
    return active;
}

int face_arkit_head(const float *curves, float ypr[3], char *err, size_t errlen)
{
    for (int i = 0; i < 3; i++) {
        float v = curves[FACE_ARKIT_SHAPE_CURVES + i];
        if (!isfinite(v) || fabsf(v) > (float)M_PI)
            return face__err(err, errlen, RIG_ERANGE, "arkit: %s is %g rad, not within ±pi",
                            arkit_curve_names[FACE_ARKIT_SHAPE_CURVES + i], (double)v);
        ypr[i] = v;
    }
    return 0;
}

/* The neck pivot: about the first cervical vertebra of the ICT head
 * (below and behind the head box's centre, LAYOUT.md's bounding box). */
static const float NECK[3] = { 0.0f, -0.09f, -0.03f };

void face_arkit_head_matrix(const float ypr[3], float m[16])
{
    /* R = R_y(yaw) · R_x(pitch) · R_z(roll), about NECK; column-major. */
    float cy = cosf(ypr[0]), sy = sinf(ypr[0]);
    float cp = cosf(ypr[1]), sp = sinf(ypr[1]);
    float cr = cosf(ypr[2]), sr = sinf(ypr[2]);
    float r[9] = {
        /* column 0 */ cy * cr + sy * sp * sr, cp * sr, -sy * cr + cy * sp * sr,
        /* column 1 */ -cy * sr + sy * sp * cr, cp * cr, sy * sr + cy * sp * cr,
        /* column 2 */ sy * cp, -sp, cy * cp,
    };
    memset(m, 0, 16 * sizeof *m);
    for (int c = 0; c < 3; c++)
        for (int rr = 0; rr < 3; rr++) m[c * 4 + rr] = r[c * 3 + rr];
    m[15] = 1.0f;
    /* t = p - R p */
    for (int rr = 0; rr < 3; rr++)
        m[12 + rr] = NECK[rr] - (r[rr] * NECK[0] + r[3 + rr] * NECK[1] + r[6 + rr] * NECK[2]);
}

/* ------------------------------------------------------------------ */
/* Live Link Face takes (CSV)                                          */

/* "EyeBlinkLeft" (the app's CSV header) -> the curve index. */
static int header_index(const char *h)
{
    char low[64];
    size_t n = strlen(h);
    if (n == 0 || n >= sizeof low) return -1;
    memcpy(low, h, n + 1);
    if (low[0] >= 'A' && low[0] <= 'Z') low[0] = (char)(low[0] - 'A' + 'a');
    return face_arkit_index(low) >= 0 ? face_arkit_index(low) : -1;
}

/* HH:MM:SS:FF[.fff] at `fps` -> seconds; -1 when it does not parse. */
static double timecode_s(const char *s, double fps)
{
    int hh, mm, ss;
    double ff;
    int used = 0;
    if (sscanf(s, "%d:%d:%d:%lf%n", &hh, &mm, &ss, &ff, &used) != 4 || s[used]) return -1;
    if (hh < 0 || mm < 0 || mm > 59 || ss < 0 || ss > 59 || ff < 0 || !isfinite(ff)) return -1;
    return hh * 3600.0 + mm * 60.0 + ss + ff / fps;
}

void face_arkit_take_free(face_arkit_take *t)
{
    if (!t) return;
    free(t->curves);
    free(t->t);
    memset(t, 0, sizeof *t);
}

/* Rows past this are refused: an hour at 60 Hz (216,000 rows of 244
 * bytes, 53 MB) is longer than any take worth rendering frame by frame. */
#define TAKE_MAX_ROWS 216000

int face_arkit_take_load(const char *path, double fps, face_arkit_take *out, char *err, size_t errlen)
{
    memset(out, 0, sizeof *out);
    if (!(fps > 0) || fps > 1000) return face__err(err, errlen, RIG_ERANGE, "%s: frame rate %g is not in (0, 1000]", path, fps);
    FILE *f = fopen(path, "r");
    if (!f) return face__err(err, errlen, RIG_EIO, "%s: %s", path, strerror(errno));
    int rc = 0, lineno = 0, ncols = 0, col[2 + FACE_ARKIT_NCURVES + 8];
    char *line = NULL;
    size_t cap = 0;
    ssize_t len;
    int cap_rows = 0;
    while ((len = getline(&line, &cap, f)) >= 0) {
        lineno++;
        while (len && (line[len - 1] == '\n' || line[len - 1] == '\r')) line[--len] = 0;
        if (len == 0) continue;
        char *p = line, *tok;
        int k = 0;
        if (!ncols) {
            while ((tok = strsep(&p, ",")) != NULL) {
                if (k >= (int)(sizeof col / sizeof col[0])) {
                    rc = face__err(err, errlen, RIG_EFORMAT, "%s:1: more than %zu columns", path, sizeof col / sizeof col[0]);
                    goto done;
                }
                if (k == 0 && strcmp(tok, "Timecode")) {
                    rc = face__err(err, errlen, RIG_EFORMAT,
                                  "%s:1: not a Live Link Face take: the header must start Timecode,BlendShapeCount", path);
                    goto done;
                }
                if (k == 1 && strcmp(tok, "BlendShapeCount")) {
                    rc = face__err(err, errlen, RIG_EFORMAT, "%s:1: column 2 is \"%s\", not BlendShapeCount", path, tok);
                    goto done;
                }
                col[k] = k < 2 ? -1 : header_index(tok);
                if (k >= 2 && col[k] < 0) {
                    rc = face__err(err, errlen, RIG_ENOTFOUND, "%s:1: column \"%s\" is not an ARKit curve name", path, tok);
                    goto done;
                }
                for (int j = 2; j < k; j++)
                    if (k >= 2 && col[j] == col[k]) {
                        rc = face__err(err, errlen, RIG_EFORMAT, "%s:1: curve \"%s\" appears twice", path, tok);
                        goto done;
                    }
                k++;
            }
            if (k < 3) {
                rc = face__err(err, errlen, RIG_EFORMAT, "%s:1: no curve columns", path);
                goto done;
            }
            ncols = k;
            continue;
        }
        if (out->n >= TAKE_MAX_ROWS) {
            rc = face__err(err, errlen, RIG_ERANGE, "%s: more than %d frames", path, TAKE_MAX_ROWS);
            goto done;
        }
        if (out->n == cap_rows) {
            int nc = cap_rows ? 2 * cap_rows : 64;
            void *a = realloc(out->curves, sizeof *out->curves * (size_t)nc);
            if (!a) { rc = face__err(err, errlen, RIG_ENOMEM, "%s: out of memory", path); goto done; }
            out->curves = a;
            void *b = realloc(out->t, sizeof *out->t * (size_t)nc);
            if (!b) { rc = face__err(err, errlen, RIG_ENOMEM, "%s: out of memory", path); goto done; }
            out->t = b;
            cap_rows = nc;
        }
        float *row = out->curves[out->n];
        memset(row, 0, sizeof out->curves[0]);
        while ((tok = strsep(&p, ",")) != NULL) {
            if (k >= ncols) {
                rc = face__err(err, errlen, RIG_EFORMAT, "%s:%d: more fields than the header's %d", path, lineno, ncols);
                goto done;
            }
            if (k == 0) {
                double t = timecode_s(tok, fps);
                if (t < 0) {
                    rc = face__err(err, errlen, RIG_EFORMAT, "%s:%d: timecode \"%s\" is not HH:MM:SS:FF[.fff]", path,
                                  lineno, tok);
                    goto done;
                }
                out->t[out->n] = t;
            } else if (k >= 2) {
                char *end;
                errno = 0;
                double v = strtod(tok, &end);
                int ci = col[k];
                int ok = end != tok && !*end && !errno && isfinite(v);
                if (ok) ok = ci < FACE_ARKIT_SHAPE_CURVES ? v >= 0 && v <= 1 : fabs(v) <= M_PI;
                if (!ok) {
                    rc = face__err(err, errlen, RIG_ERANGE, "%s:%d: %s = \"%s\" is not a number in %s", path, lineno,
                                  arkit_curve_names[ci], tok, ci < FACE_ARKIT_SHAPE_CURVES ? "[0, 1]" : "[-pi, pi]");
                    goto done;
                }
                row[ci] = (float)v;
            }
            k++;
        }
        if (k != ncols) {
            rc = face__err(err, errlen, RIG_EFORMAT, "%s:%d: %d fields, the header has %d", path, lineno, k, ncols);
            goto done;
        }
        out->n++;
    }
    if (!ncols) rc = face__err(err, errlen, RIG_EFORMAT, "%s: empty file", path);
    else if (!out->n) rc = face__err(err, errlen, RIG_EFORMAT, "%s: no frames after the header", path);
done:
    free(line);
    fclose(f);
    if (rc < 0) face_arkit_take_free(out);
    return rc < 0 ? rc : out->n;
}
