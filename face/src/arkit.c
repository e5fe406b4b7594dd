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
#include "take.h"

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
/* Live Link Face takes (CSV): the one take parser (take/); the renderer
 * keeps the curves and times and drops the state columns. */

_Static_assert(TAKE_EINVAL == RIG_EINVAL && TAKE_ENOMEM == RIG_ENOMEM && TAKE_EIO == RIG_EIO &&
                   TAKE_EFORMAT == RIG_EFORMAT && TAKE_ERANGE == RIG_ERANGE,
               "take.h's codes are rig.h's");

void face_arkit_take_free(face_arkit_take *t)
{
    if (!t) return;
    free(t->curves);
    free(t->t);
    memset(t, 0, sizeof *t);
}

int face_arkit_take_load(const char *path, double fps, face_arkit_take *out, char *err, size_t errlen)
{
    memset(out, 0, sizeof *out);
    take_data *t = NULL;
    int rc = take_load(path, fps, &t, err, errlen);
    /* take.h's codes are rig.h's numbers for the same conditions. */
    if (rc < 0) return rc;
    out->n = t->nrows;
    out->curves = t->curves;
    out->t = t->t;
    t->curves = NULL;
    t->t = NULL;
    take_free(t);
    return out->n;
}
