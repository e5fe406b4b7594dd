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

int face_emotion_table_load(const char *path, face_emotion_table *out, char *err, size_t errlen)
{
    memset(out, 0, sizeof *out);
    FILE *f = fopen(path, "r");
    if (!f) return face__err(err, errlen, RIG_EIO, "%s: %s", path, strerror(errno));
    char line[512];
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
            rc = face__err(err, errlen, RIG_EFORMAT, "%s:%d: the first row must be emotion,au,curve,weight", path,
                           lineno);
            break;
        }
        if (!rig_basis_name_valid(fields[0])) {
            rc = face__err(err, errlen, RIG_EFORMAT, "%s:%d: emotion \"%s\" is not a basis name", path, lineno,
                           fields[0]);
            break;
        }
        int c = face_arkit_index(fields[2]);
        if (c < 0 || c >= FACE_ARKIT_SHAPE_CURVES) {
            rc = face__err(err, errlen, RIG_EFORMAT, "%s:%d: \"%s\" is not an ARKit blend-shape curve", path, lineno,
                           fields[2]);
            break;
        }
        char *end;
        errno = 0;
        double w = strtod(fields[3], &end);
        if (end == fields[3] || *end || errno || !(w >= -1 && w <= 1)) {
            rc = face__err(err, errlen, RIG_EFORMAT, "%s:%d: weight \"%s\" is not a number in [-1, 1]", path, lineno,
                           fields[3]);
            break;
        }
        int e;
        for (e = 0; e < out->n; e++)
            if (!strcmp(out->name[e], fields[0])) break;
        if (e == out->n) {
            if (out->n >= FACE_EMOTION_MAX) {
                rc = face__err(err, errlen, RIG_ERANGE, "%s:%d: more than %d emotions", path, lineno, FACE_EMOTION_MAX);
                break;
            }
            snprintf(out->name[e], sizeof out->name[e], "%s", fields[0]);
            out->n++;
        }
        out->curve_weight[e][c] += (float)w;
        if (w > 0) out->positive[e] += (float)w;
    }
    fclose(f);
    if (rc == 0 && !header) rc = face__err(err, errlen, RIG_EFORMAT, "%s: no rows", path);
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
