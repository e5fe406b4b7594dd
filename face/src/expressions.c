/* Emotion states → expression blend-shape weights (paper section 5:
 * geometry and appearance on one rig).
 *
 * The built-in table starts from the EMFACS prototypes in
 * assets/face/LAYOUT.md ("Six basic emotions"), mapped to ICT shapes with
 * its FACS table; the weights are this project's choice, picked so that
 * each expression reads clearly at weight 1 without the mesh folding.
 * docs/RENDER.md lists it; a JSON file of the same shape replaces it. */
#include <json-c/json.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "face_internal.h"

#define PAIR(s, w) { s "_L", w }, { s "_R", w }

static const face_expressions builtin = {
    .nstates = 8,
    .state = {
        /* AU6 cheek raiser + AU12 lip corner puller (+ a little AU7). */
        { "happiness", 8, { PAIR("cheekSquint", 0.6f), PAIR("cheekRaiser", 0.5f),
                            PAIR("mouthSmile", 0.9f), PAIR("eyeSquint", 0.2f) } },
        /* AU1 inner brow raiser + AU4 brow lowerer + AU15 lip corner depressor. */
        { "sadness", 8, { PAIR("browInnerUp", 0.8f), PAIR("browDown", 0.3f),
                          PAIR("mouthFrown", 0.7f), PAIR("eyeSquint", 0.15f) } },
        /* AU1 + AU2 + AU5 + AU26 (jaw drop, partial). */
        { "surprise", 7, { PAIR("browInnerUp", 0.9f), PAIR("browOuterUp", 0.9f),
                           PAIR("eyeWide", 0.8f), { "jawOpen", 0.35f } } },
        /* AU1 + AU2 + AU4 + AU5 + AU7 + AU20 + AU26. */
        { "fear", 13, { PAIR("browInnerUp", 0.8f), PAIR("browOuterUp", 0.4f),
                        PAIR("browDown", 0.3f), PAIR("eyeWide", 0.8f), PAIR("eyeSquint", 0.2f),
                        PAIR("mouthStretch", 0.6f), { "jawOpen", 0.2f } } },
        /* AU4 + AU5 + AU7 + AU23 (lip press as its closest shape), plus a
         * slight nose wrinkle that the measured anger faces show. */
        { "anger", 10, { PAIR("browDown", 0.9f), PAIR("eyeWide", 0.3f), PAIR("eyeSquint", 0.5f),
                         PAIR("mouthPress", 0.6f), PAIR("noseSneer", 0.2f) } },
        /* AU9 nose wrinkler + AU15 + AU16 lower lip depressor (+ AU10). */
        { "disgust", 7, { PAIR("noseSneer", 0.8f), PAIR("mouthFrown", 0.4f),
                          PAIR("mouthLowerDown", 0.4f), { "mouthShrugUpper", 0.4f } } },
        /* Global states: colour only. */
        { "exercise", 0, { { "", 0 } } },
        { "alcohol", 0, { { "", 0 } } },
    },
};

const face_expressions *face_expressions_default(void) { return &builtin; }

int face_expressions_load(const char *path, face_expressions *out, char *err, size_t errlen)
{
    if (!out) return face__err(err, errlen, RIG_EINVAL, "expressions: NULL output");
    memset(out, 0, sizeof *out);
    if (!path) return face__err(err, errlen, RIG_EINVAL, "expressions: NULL path");
    json_object *root = json_object_from_file(path);
    if (!root)
        return face__err(err, errlen, RIG_EFORMAT, "%s: not readable as JSON (%s)", path,
                        json_util_get_last_err() ? json_util_get_last_err() : "?");
    int rc = 0;
    if (!json_object_is_type(root, json_type_object)) {
        rc = face__err(err, errlen, RIG_EFORMAT, "%s: the top level must be an object of states", path);
        goto done;
    }
    json_object_object_foreach(root, sname, sval) {
        if (!rig_basis_name_valid(sname)) {
            rc = face__err(err, errlen, RIG_EFORMAT, "%s: state \"%s\" is not a valid name ([a-z0-9_]{1,31})",
                          path, sname);
            goto done;
        }
        if (out->nstates >= FACE_EXPR_MAX_STATES) {
            rc = face__err(err, errlen, RIG_ERANGE, "%s: more than %d states", path, FACE_EXPR_MAX_STATES);
            goto done;
        }
        for (int i = 0; i < out->nstates; i++)
            if (!strcmp(out->state[i].name, sname)) {
                rc = face__err(err, errlen, RIG_EFORMAT, "%s: state \"%s\" appears twice", path, sname);
                goto done;
            }
        if (!json_object_is_type(sval, json_type_object)) {
            rc = face__err(err, errlen, RIG_EFORMAT, "%s: state \"%s\" must be an object of shape weights",
                          path, sname);
            goto done;
        }
        face_expr_state *es = &out->state[out->nstates++];
        snprintf(es->name, sizeof es->name, "%s", sname);
        json_object_object_foreach(sval, shape, wval) {
            if (strlen(shape) == 0 || strlen(shape) >= FACE_MESH_NAME_MAX) {
                rc = face__err(err, errlen, RIG_EFORMAT, "%s: state \"%s\": shape name \"%s\" is empty or too long",
                              path, sname, shape);
                goto done;
            }
            if (es->nterms >= FACE_EXPR_MAX_TERMS) {
                rc = face__err(err, errlen, RIG_ERANGE, "%s: state \"%s\": more than %d shapes", path, sname,
                              FACE_EXPR_MAX_TERMS);
                goto done;
            }
            if (!json_object_is_type(wval, json_type_double) && !json_object_is_type(wval, json_type_int)) {
                rc = face__err(err, errlen, RIG_EFORMAT, "%s: state \"%s\": shape \"%s\" needs a number",
                              path, sname, shape);
                goto done;
            }
            double w = json_object_get_double(wval);
            if (!isfinite(w) || w < 0.0 || w > 1.0) {
                rc = face__err(err, errlen, RIG_ERANGE, "%s: state \"%s\": shape \"%s\" weight %g is not in [0, 1]",
                              path, sname, shape, w);
                goto done;
            }
            face_expr_term *t = &es->term[es->nterms++];
            snprintf(t->shape, sizeof t->shape, "%s", shape);
            t->weight = (float)w;
        }
    }
done:
    json_object_put(root);
    if (rc < 0) memset(out, 0, sizeof *out);
    return rc;
}

int face_expressions_weights(const face_expressions *ex, const face_mesh *m, const rig_state *st,
                            float *weights, int nweights, char *err, size_t errlen)
{
    if (!ex || !m || !weights || nweights < m->nshapes)
        return face__err(err, errlen, RIG_EINVAL, "expressions: bad arguments");
    for (int i = 0; i < nweights; i++) weights[i] = 0.0f;
    if (!st) return 0;
    double sum = 0.0;
    for (int i = 0; i < st->n; i++) {
        float w = st->weights[i];
        if (!isfinite(w) || w < 0.0f || w > 1.0f)
            return face__err(err, errlen, RIG_ERANGE, "state: weight %s=%g is not in [0, 1]", st->names[i],
                            (double)w);
        sum += w;
    }
    /* The same affine normalisation as the hemoglobin (MODEL.md section 3). */
    double norm = sum > 1.0 ? 1.0 / sum : 1.0;
    for (int i = 0; i < st->n; i++) {
        if (st->weights[i] == 0.0f) continue;
        const face_expr_state *es = NULL;
        for (int k = 0; k < ex->nstates; k++)
            if (!strcmp(ex->state[k].name, st->names[i])) es = &ex->state[k];
        if (!es) continue;
        for (int t = 0; t < es->nterms; t++) {
            int idx = face_mesh_find_shape(m, es->term[t].shape);
            if (idx < 0)
                return face__err(err, errlen, RIG_ENOTFOUND,
                                "expressions: state \"%s\" names shape \"%s\", which the mesh lacks",
                                es->name, es->term[t].shape);
            weights[idx] += (float)(st->weights[i] * norm) * es->term[t].weight;
        }
    }
    int active = 0;
    for (int i = 0; i < m->nshapes; i++) {
        if (weights[i] > 1.0f) weights[i] = 1.0f;
        if (weights[i] != 0.0f) active++;
    }
    return active;
}

void face_figure1_states(const rig_subject *s, rig_state out[5])
{
    static const struct {
        const char *a;
        float wa;
        const char *b;
        float wb;
        float g;
    } fig[5] = {
        { "sadness", 0.5f, "happiness", 0.5f, 1.0f }, /* a sad smile */
        { "anger", 1.0f, NULL, 0, 1.27f },            /* the paper's 127 % */
        { NULL, 0, NULL, 0, 1.0f },                   /* neutral */
        { "fear", 1.0f, NULL, 0, 0.81f },             /* the paper's 81 % */
        { "disgust", 1.0f, NULL, 0, 1.0f },
    };
    for (int i = 0; i < 5; i++) {
        rig_state_init(&out[i]);
        out[i].global_scale = fig[i].g;
        if (fig[i].a && (!s || rig_subject_find_basis(s, fig[i].a) >= 0))
            rig_state_set(&out[i], fig[i].a, fig[i].wa, NULL);
        if (fig[i].b && (!s || rig_subject_find_basis(s, fig[i].b) >= 0))
            rig_state_set(&out[i], fig[i].b, fig[i].wb, NULL);
    }
}
