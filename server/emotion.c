/* Face-tracking curves -> the six emotion weights (PROTOCOL.md 1.1; the
 * rule and its sources are in docs/SERVER.md, "Curves and emotions").
 *
 * Each emotion is a prototype of FACS action units, each action unit one
 * or two ARKit curves. The derived weight is the weighted mean of those
 * curves over the positive weights, clamped to [0, 1]: a face showing the
 * whole prototype gives 1, half of it about 0.5; negative weights inhibit
 * (a lowered brow says fear rather than surprise). The table is data: the
 * built-in one below has the same rows as data/emotion_map.csv (a unit test
 * holds them equal), and --emotion-map replaces it, read by face's reader
 * of that CSV (the one `blush infer` uses too). */
#include <stdio.h>
#include <string.h>

#include "emotion.h"
#include "face.h"
#include "net.h"

/* The blood response follows the expression within about a tenth of a
 * second without visible dynamics (the paper, section 4, found none), yet
 * 60 Hz tracking jitters frame to frame: a 50 ms first-order low-pass
 * keeps 63 % of a step after 50 ms, 95 % after 150 ms, and damps a
 * frame-to-frame (30 Hz) wobble about ten times. */
#define EMOTION_TAU_DEFAULT_S 0.050

typedef struct row { const char *emotion, *au, *curve; float w; } row;

static const row builtin[] = {
    { "happiness", "AU6", "cheekSquintLeft", 0.5f }, { "happiness", "AU6", "cheekSquintRight", 0.5f },
    { "happiness", "AU12", "mouthSmileLeft", 0.5f }, { "happiness", "AU12", "mouthSmileRight", 0.5f },
    { "sadness", "AU1", "browInnerUp", 1.0f },
    { "sadness", "AU4", "browDownLeft", 0.5f }, { "sadness", "AU4", "browDownRight", 0.5f },
    { "sadness", "AU15", "mouthFrownLeft", 0.5f }, { "sadness", "AU15", "mouthFrownRight", 0.5f },
    { "surprise", "AU1", "browInnerUp", 1.0f },
    { "surprise", "AU2", "browOuterUpLeft", 0.5f }, { "surprise", "AU2", "browOuterUpRight", 0.5f },
    { "surprise", "AU5", "eyeWideLeft", 0.5f }, { "surprise", "AU5", "eyeWideRight", 0.5f },
    { "surprise", "AU26", "jawOpen", 1.0f },
    { "surprise", "AU4", "browDownLeft", -0.5f }, { "surprise", "AU4", "browDownRight", -0.5f },
    { "fear", "AU1", "browInnerUp", 1.0f },
    { "fear", "AU2", "browOuterUpLeft", 0.5f }, { "fear", "AU2", "browOuterUpRight", 0.5f },
    { "fear", "AU4", "browDownLeft", 0.5f }, { "fear", "AU4", "browDownRight", 0.5f },
    { "fear", "AU5", "eyeWideLeft", 0.5f }, { "fear", "AU5", "eyeWideRight", 0.5f },
    { "fear", "AU20", "mouthStretchLeft", 0.5f }, { "fear", "AU20", "mouthStretchRight", 0.5f },
    { "fear", "AU26", "jawOpen", 1.0f },
    { "anger", "AU4", "browDownLeft", 0.5f }, { "anger", "AU4", "browDownRight", 0.5f },
    { "anger", "AU5", "eyeWideLeft", 0.5f }, { "anger", "AU5", "eyeWideRight", 0.5f },
    { "anger", "AU7", "eyeSquintLeft", 0.5f }, { "anger", "AU7", "eyeSquintRight", 0.5f },
    { "anger", "AU23", "mouthPressLeft", 0.5f }, { "anger", "AU23", "mouthPressRight", 0.5f },
    { "disgust", "AU9", "noseSneerLeft", 0.5f }, { "disgust", "AU9", "noseSneerRight", 0.5f },
    { "disgust", "AU15", "mouthFrownLeft", 0.5f }, { "disgust", "AU15", "mouthFrownRight", 0.5f },
    { "disgust", "AU16", "mouthLowerDownLeft", 0.5f }, { "disgust", "AU16", "mouthLowerDownRight", 0.5f },
};

/* Adds one term; the caller has validated the fields. Returns 0 or -1
 * (too many emotions or terms) with a message. */
static int add_term(srv_emotion_map *m, const char *emotion, const char *au, int curve, float w, char *err,
                    size_t errlen)
{
    srv_emotion *e = NULL;
    for (int i = 0; i < m->n; i++)
        if (!strcmp(m->e[i].name, emotion)) e = &m->e[i];
    if (!e) {
        if (m->n >= SRV_EMOTION_MAX) {
            snprintf(err, errlen, "more than %d emotions", SRV_EMOTION_MAX);
            return SRV_EFAIL;
        }
        e = &m->e[m->n++];
        memset(e, 0, sizeof *e);
        snprintf(e->name, sizeof e->name, "%s", emotion);
    }
    for (int t = 0; t < e->nterms; t++)
        if (e->term[t].curve == curve) {
            snprintf(err, errlen, "emotion \"%s\" names curve \"%s\" twice", emotion, wire_curve_names[curve]);
            return SRV_EFAIL;
        }
    if (e->nterms >= SRV_EMOTION_TERMS) {
        snprintf(err, errlen, "emotion \"%s\" has more than %d terms", emotion, SRV_EMOTION_TERMS);
        return SRV_EFAIL;
    }
    srv_emotion_term *t = &e->term[e->nterms++];
    t->curve = curve;
    t->weight = w;
    snprintf(t->au, sizeof t->au, "%s", au);
    if (w > 0) e->positive += w;
    return 0;
}

void srv_emotion_map_default(srv_emotion_map *out)
{
    memset(out, 0, sizeof *out);
    out->tau_s = EMOTION_TAU_DEFAULT_S;
    char err[128];
    for (size_t i = 0; i < sizeof builtin / sizeof builtin[0]; i++)
        (void)add_term(out, builtin[i].emotion, builtin[i].au, wire_curve_index(wire_cstr(builtin[i].curve)),
                       builtin[i].w, err, sizeof err);
}

/* The CSV is read by face's reader (face_emotion_csv_read: header, fields,
 * emotion, curve and weight checked); this row adds what the server keeps:
 * the action unit and one term per curve. */
static int map_row(void *ctx, const char *emotion, const char *au, int curve, float w, char *msg, size_t msglen)
{
    srv_emotion_map *m = ctx;
    if (strlen(au) >= sizeof m->e[0].term[0].au) {
        snprintf(msg, msglen, "action unit \"%s\" is longer than %zu bytes", au, sizeof m->e[0].term[0].au - 1);
        return RIG_EFORMAT;
    }
    return add_term(m, emotion, au, curve, w, msg, msglen) < 0 ? RIG_ERANGE : 0;
}

int srv_emotion_map_load(const char *path, srv_emotion_map *out, char *err, size_t errlen)
{
    memset(out, 0, sizeof *out);
    out->tau_s = EMOTION_TAU_DEFAULT_S;
    int rc = face_emotion_csv_read(path, map_row, out, err, errlen) < 0 ? SRV_EFAIL : 0;
    for (int i = 0; rc == 0 && i < out->n; i++)
        if (out->e[i].positive <= 0) {
            snprintf(err, errlen, "%s: emotion \"%s\" has no positive weight", path, out->e[i].name);
            rc = SRV_EFAIL;
        }
    if (rc == 0 && out->n == 0) {
        snprintf(err, errlen, "%s: no rows", path);
        rc = SRV_EFAIL;
    }
    if (rc < 0) {
        memset(out, 0, sizeof *out);
        out->tau_s = EMOTION_TAU_DEFAULT_S;
    }
    return rc;
}

void srv_emotion_eval(const srv_emotion_map *m, const float *curves, float *out)
{
    for (int i = 0; i < m->n; i++) {
        const srv_emotion *e = &m->e[i];
        double acc = 0;
        for (int t = 0; t < e->nterms; t++) acc += (double)e->term[t].weight * curves[e->term[t].curve];
        double v = e->positive > 0 ? acc / e->positive : 0;
        out[i] = (float)(v < 0 ? 0 : v > 1 ? 1 : v);
    }
}
