/* The deformation cue of `blush infer`: blend-shape weights of the mesh as
 * ARKit curves, and the curve -> emotion table (data/emotion_map.csv, the
 * table blushd applies to Live Link curves) evaluated on them. */
#include "face_internal.h"

#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

void face_shapes_to_curves(const face_mesh *m, const float *w, float curves[FACE_ARKIT_NCURVES])
{
    for (int a = 0; a < FACE_ARKIT_NCURVES; a++) curves[a] = 0;
    for (int a = 0; a < FACE_ARKIT_SHAPE_CURVES; a++)
        for (int j = 0; j < m->narkit; j++) {
            if (strcmp(m->arkit[j].name, arkit_curve_names[a]) || !m->arkit[j].nshapes) continue;
            double s = 0;
            for (int k = 0; k < m->arkit[j].nshapes; k++) s += w[m->arkit[j].shape[k]];
            curves[a] = (float)(s / m->arkit[j].nshapes);
        }
}

int face_emotion_csv_read(const char *path, face_emotion_row_fn row, void *ctx, char *err, size_t errlen)
{
    FILE *f = fopen(path, "r");
    if (!f) return face__err(err, errlen, RIG_EIO, "%s: %s", path, strerror(errno));
    char line[512], msg[256];
    int lineno = 0, header = 0, rc = 0;
    while (fgets(line, sizeof line, f)) {
        lineno++;
        size_t n = strlen(line);
        if (n == sizeof line - 1 && line[n - 1] != '\n') {
            rc = face__err(err, errlen, RIG_EFORMAT, "%s:%d: line longer than %zu bytes", path, lineno, sizeof line - 2);
            break;
        }
        while (n && (line[n - 1] == '\n' || line[n - 1] == '\r' || line[n - 1] == ' ')) line[--n] = 0;
        if (n == 0 || line[0] == '#') continue;
        char *fields[5] = { 0 };
        int nf = 0;
        for (char *p = line, *tok; nf < 5 && (tok = strsep(&p, ",")) != NULL;) fields[nf++] = tok;
        if (nf != 4) {
            rc = face__err(err, errlen, RIG_EFORMAT, "%s:%d: expected 4 fields (emotion,au,curve,weight), got %d",
                           path, lineno, nf);
            break;
        }
        if (!header) {
            header = 1;
            if (!strcmp(fields[0], "emotion") && !strcmp(fields[2], "curve")) continue;
            rc = face__err(err, errlen, RIG_EFORMAT, "%s:%d: the first row must be the header emotion,au,curve,weight",
                           path, lineno);
            break;
        }
        if (!rig_basis_name_valid(fields[0])) {
            rc = face__err(err, errlen, RIG_EFORMAT, "%s:%d: emotion \"%s\" is not a basis name ([a-z0-9_]{1,31})",
                           path, lineno, fields[0]);
            break;
        }
        int c = face_arkit_index(fields[2]);
        if (c < 0 || c >= FACE_ARKIT_SHAPE_CURVES) {
            rc = face__err(err, errlen, RIG_EFORMAT, "%s:%d: \"%s\" is not one of the %d ARKit blend-shape curves",
                           path, lineno, fields[2], FACE_ARKIT_SHAPE_CURVES);
            break;
        }
        char *end;
        errno = 0;
        double w = strtod(fields[3], &end);
        /* !(w >= -1 && w <= 1) is also true for NaN. */
        if (end == fields[3] || *end || errno || !(w >= -1 && w <= 1)) {
            rc = face__err(err, errlen, RIG_EFORMAT, "%s:%d: weight \"%s\" is not a number in [-1, 1]", path, lineno,
                           fields[3]);
            break;
        }
        msg[0] = 0;
        int r = row(ctx, fields[0], fields[1], c, (float)w, msg, sizeof msg);
        if (r < 0) {
            rc = face__err(err, errlen, r, "%s:%d: %s", path, lineno, msg);
            break;
        }
    }
    if (rc == 0 && ferror(f)) rc = face__err(err, errlen, RIG_EIO, "%s: read error", path);
    fclose(f);
    if (rc == 0 && !header) rc = face__err(err, errlen, RIG_EFORMAT, "%s: no rows", path);
    return rc;
}

/* face_emotion_table_load's row: a curve named twice in one emotion adds
 * up (the dense table has one weight per curve). */
static int table_row(void *ctx, const char *emotion, const char *au, int curve, float w, char *msg, size_t msglen)
{
    (void)au;
    face_emotion_table *t = ctx;
    int e;
    for (e = 0; e < t->n; e++)
        if (!strcmp(t->name[e], emotion)) break;
    if (e == t->n) {
        if (t->n >= FACE_EMOTION_MAX) {
            snprintf(msg, msglen, "more than %d emotions", FACE_EMOTION_MAX);
            return RIG_ERANGE;
        }
        snprintf(t->name[e], sizeof t->name[e], "%s", emotion);
        t->n++;
    }
    t->curve_weight[e][curve] += w;
    if (w > 0) t->positive[e] += w;
    return 0;
}

int face_emotion_table_load(const char *path, face_emotion_table *out, char *err, size_t errlen)
{
    memset(out, 0, sizeof *out);
    int rc = face_emotion_csv_read(path, table_row, out, err, errlen);
    if (rc < 0) memset(out, 0, sizeof *out);
    return rc;
}

void face_emotion_eval(const face_emotion_table *t, const float curves[FACE_ARKIT_NCURVES], float *out)
{
    for (int e = 0; e < t->n; e++) {
        double acc = 0;
        for (int c = 0; c < FACE_ARKIT_SHAPE_CURVES; c++) acc += (double)t->curve_weight[e][c] * curves[c];
        double v = t->positive[e] > 0 ? acc / t->positive[e] : 0;
        out[e] = (float)(v < 0 ? 0 : v > 1 ? 1 : v);
    }
}
