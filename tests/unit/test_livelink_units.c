/* Protocol 1.1 pieces without a server: the Live Link packet parser
 * against a recording and every truncation, the curve tables of the codec,
 * the renderer and the viewer agreeing, the curve -> emotion map (the
 * shipped CSV equals the built-in table; FACS prototypes give their
 * emotion), Live Link Face takes (client and renderer parsers), and the
 * face geometry and rendered pixels following jawOpen and headYaw. */
#include <unistd.h>

#include "blush_client.h"
#include "rig.h"
#include "llcurves.h"
#include "rnd.h"
#include "session.h"
#include "test.h"
#include "wire.h"

static blush_client_recording *load(const char *name)
{
    char rel[256], path[1024];
    snprintf(rel, sizeof rel, "tests/data/livelink/%s", name);
    test_source_path(rel, path, sizeof path);
    blush_client_recording *r = NULL;
    blush_client_error err;
    if (blush_client_recording_load(path, &r, &err) < 0) test_fail_at(__FILE__, __LINE__, "%s", err.msg);
    return r;
}

static void test_parse_recording(void)
{
    blush_client_recording *r = load("debug-headyaw.gesichter");
    ASSERT_EQ_INT(r->n, 66);
    for (int k = 0; k < r->n; k++) {
        wire_ll_packet p;
        ASSERT_EQ_INT(wire_ll_parse(r->packet[k], r->len[k], &p), 0);
        ASSERT(wire_str_eq(p.device, "DEADC0DE-1337-1337-1337-CAFEBABE"));
        ASSERT(wire_str_eq(p.subject, "LLV Default Device"));
        ASSERT_EQ_INT(p.frame, 1337 + k);
        ASSERT_EQ_INT(p.rate_num, 60);
        ASSERT_EQ_INT(p.rate_den, 1);
        ASSERT_EQ_INT(p.count, 61);
        for (int i = 0; i < 61; i++)
            if (i != 52) ASSERT_NEAR(p.curves[i], 0, 0);
        /* Writing it again gives the same bytes. */
        uint8_t out[400];
        ASSERT_EQ_INT(wire_ll_write(&p, out, sizeof out), (long long)r->len[k]);
        ASSERT(memcmp(out, r->packet[k], r->len[k]) == 0);
        /* Every proper prefix is refused as truncated. */
        for (size_t cut = 0; cut < r->len[k]; cut++) ASSERT_EQ_INT(wire_ll_parse(r->packet[k], cut, &p), WIRE_LL_ETRUNCATED);
    }
    wire_ll_packet p;
    ASSERT_EQ_INT(wire_ll_parse(r->packet[0], r->len[0], &p), 0);
    ASSERT_NEAR(p.curves[52], -1.0, 0);
    ASSERT_EQ_INT(wire_ll_parse(r->packet[65], r->len[65], &p), 0);
    ASSERT_NEAR(p.curves[52], 1.0, 0);
    /* Sub-frames past 1 (the all-curves recording reaches 2.4) are taken
     * as they are; negative or NaN ones are refused. */
    p.subframe = 2.4f;
    uint8_t out[400];
    int n = wire_ll_write(&p, out, sizeof out);
    ASSERT_EQ_INT(wire_ll_parse(out, (size_t)n, &p), 0);
    ASSERT_NEAR(p.subframe, 2.4f, 0);
    p.subframe = -0.1f;
    n = wire_ll_write(&p, out, sizeof out);
    ASSERT_EQ_INT(wire_ll_parse(out, (size_t)n, &p), WIRE_LL_EVALUE);
    blush_client_recording_free(r);
    ASSERT_STR_EQ(wire_ll_err_label(WIRE_LL_ETRAILING), "trailing");
    ASSERT_STR_EQ(srv_ll_reason_label(SRV_LL_REORDERED), "reordered");
    ASSERT_STR_EQ(srv_ll_reason_label(0), "truncated");
}

static void test_recording_errors(void)
{
    char path[1024];
    snprintf(path, sizeof path, "%s/bad.gesichter", test_tmpdir());
    blush_client_recording *r = (blush_client_recording *)1;
    blush_client_error err;
    FILE *f = fopen(path, "wb");
    fputs("not gzip at all", f);
    fclose(f);
    /* zlib reads a non-gzip file as it is: the container check refuses it. */
    ASSERT_EQ_INT(blush_client_recording_load(path, &r, &err), BLUSH_CLIENT_EFORMAT);
    ASSERT(r == NULL);
    ASSERT_STR_CONTAINS(err.msg, "container version");
    /* A frame count the file cannot hold. */
    uint8_t b[9] = { 6, 0x7f, 0xff, 0xff, 0xff, 0, 0, 0, 1 };
    f = fopen(path, "wb");
    fwrite(b, 1, sizeof b, f);
    fclose(f);
    ASSERT_EQ_INT(blush_client_recording_load(path, &r, &err), BLUSH_CLIENT_EFORMAT);
    ASSERT_STR_CONTAINS(err.msg, "frame count");
    /* A length past the end. */
    uint8_t c[12] = { 6, 0, 0, 0, 1, 0, 0, 1, 0, 6, 6, 6 };
    f = fopen(path, "wb");
    fwrite(c, 1, sizeof c, f);
    fclose(f);
    ASSERT_EQ_INT(blush_client_recording_load(path, &r, &err), BLUSH_CLIENT_EFORMAT);
    ASSERT_STR_CONTAINS(err.msg, "cut short: it ends inside frame 1 of the 1");
    /* Frame 2 of 2 cut: refused, or with keep_cut its first frame alone. */
    uint8_t d[18] = { 6, 0, 0, 0, 2, 0, 0, 0, 3, 1, 2, 3, 0, 0, 0, 9, 7, 7 };
    f = fopen(path, "wb");
    fwrite(d, 1, sizeof d, f);
    fclose(f);
    ASSERT_EQ_INT(blush_client_recording_load(path, &r, &err), BLUSH_CLIENT_EFORMAT);
    ASSERT_STR_CONTAINS(err.msg, "frame 2 of the 2");
    ASSERT_STR_CONTAINS(err.msg, "the 1 frames before the cut are whole");
    ASSERT_EQ_INT(blush_client_recording_load_ex(path, 1, &r, &err), 0);
    ASSERT_EQ_INT(r->n, 1);
    ASSERT_EQ_INT(r->cut, 1);
    ASSERT_EQ_INT((int)r->declared, 2);
    ASSERT_EQ_INT((int)r->len[0], 3);
    blush_client_recording_free(r);
    /* A zero length is corruption, not a cut. */
    d[8] = 0;
    f = fopen(path, "wb");
    fwrite(d, 1, sizeof d, f);
    fclose(f);
    ASSERT_EQ_INT(blush_client_recording_load_ex(path, 1, &r, &err), BLUSH_CLIENT_EFORMAT);
    ASSERT_STR_CONTAINS(err.msg, "frame 1: length 0 is not a datagram's");
    ASSERT_EQ_INT(blush_client_recording_load("/nonexistent/x.gesichter", &r, &err), BLUSH_CLIENT_EIO);
}

/* The one curve table (arkit.h), looked up through each module's door. */
static void test_curve_names_and_ranges(void)
{
    for (int i = 0; i < ARKIT_NCURVES; i++) {
        ASSERT_EQ_INT(arkit_curve_index(arkit_curve_names[i], strlen(arkit_curve_names[i])), i);
        ASSERT_EQ_INT(wire_curve_index(wire_cstr(wire_curve_names[i])), i);
        ASSERT_EQ_INT(face_arkit_index(wire_curve_names[i]), i);
    }
    ASSERT_STR_EQ(arkit_curve_names[17], "jawOpen");
    ASSERT_STR_EQ(arkit_curve_names[ARKIT_SHAPE_CURVES], "headYaw");
    ASSERT_EQ_INT(arkit_curve_index("jawOpenX", 7), 17); /* a length, not a NUL, ends the name */
    ASSERT_EQ_INT(arkit_curve_index("jawOpen", 6), -1);
    ASSERT_EQ_INT(face_arkit_index("nope"), RIG_ENOTFOUND);
    ASSERT_EQ_INT(wire_curve_index(wire_cstr("JawOpen")), -1); /* case matters on the wire */
    ASSERT(wire_curve_value_valid(17, 1.0f));
    ASSERT(!wire_curve_value_valid(17, 1.0001f));
    ASSERT(!wire_curve_value_valid(17, -0.0001f));
    ASSERT(wire_curve_value_valid(52, -3.14159f));
    ASSERT(!wire_curve_value_valid(52, 3.2f));
    ASSERT(!wire_curve_value_valid(0, NAN));
    /* The viewer's list (client/web/wire.js) in the same order. */
    char path[1024];
    test_source_path("client/web/wire.js", path, sizeof path);
    FILE *f = fopen(path, "r");
    ASSERT(f != NULL);
    static char js[1 << 16];
    size_t n = fread(js, 1, sizeof js - 1, f);
    fclose(f);
    js[n] = 0;
    const char *at = strstr(js, "CURVES = Object.freeze([");
    ASSERT(at != NULL);
    for (int i = 0; i < WIRE_NCURVES; i++) {
        char q[40];
        snprintf(q, sizeof q, "'%s'", wire_curve_names[i]);
        const char *hit = strstr(at, q);
        if (!hit) test_fail_at(__FILE__, __LINE__, "wire.js lacks %s after the previous curve", q);
        at = hit + strlen(q);
    }
}

static void same_map(const srv_emotion_map *a, const srv_emotion_map *b)
{
    ASSERT_EQ_INT(a->n, b->n);
    for (int i = 0; i < a->n; i++) {
        ASSERT_STR_EQ(a->e[i].name, b->e[i].name);
        ASSERT_EQ_INT(a->e[i].nterms, b->e[i].nterms);
        ASSERT_NEAR(a->e[i].positive, b->e[i].positive, 0);
        for (int t = 0; t < a->e[i].nterms; t++) {
            ASSERT_EQ_INT(a->e[i].term[t].curve, b->e[i].term[t].curve);
            ASSERT_NEAR(a->e[i].term[t].weight, b->e[i].term[t].weight, 0);
            ASSERT_STR_EQ(a->e[i].term[t].au, b->e[i].term[t].au);
        }
    }
}

static int emo(const srv_emotion_map *m, const char *name)
{
    for (int i = 0; i < m->n; i++)
        if (!strcmp(m->e[i].name, name)) return i;
    test_fail_at(__FILE__, __LINE__, "no emotion %s", name);
}

static void set(float *c, const char *name, float v) { c[wire_curve_index(wire_cstr(name))] = v; }

static void test_emotion_map(void)
{
    srv_emotion_map def, file;
    srv_emotion_map_default(&def);
    char path[1024], err[512];
    test_source_path("data/emotion_map.csv", path, sizeof path);
    if (srv_emotion_map_load(path, &file, err, sizeof err) < 0) test_fail_at(__FILE__, __LINE__, "%s", err);
    same_map(&def, &file);
    ASSERT_EQ_INT(def.n, 6);
    ASSERT_NEAR(def.tau_s, 0.05, 1e-12);
    float c[WIRE_NCURVES] = { 0 }, e[SRV_EMOTION_MAX];
    srv_emotion_eval(&def, c, e);
    for (int i = 0; i < def.n; i++) ASSERT_NEAR(e[i], 0, 0);
    /* A Duchenne smile (AU6 + AU12) is full happiness and nothing else. */
    set(c, "cheekSquintLeft", 1); set(c, "cheekSquintRight", 1);
    set(c, "mouthSmileLeft", 1); set(c, "mouthSmileRight", 1);
    srv_emotion_eval(&def, c, e);
    ASSERT_NEAR(e[emo(&def, "happiness")], 1, 1e-6);
    ASSERT_NEAR(e[emo(&def, "anger")], 0, 0);
    ASSERT_NEAR(e[emo(&def, "sadness")], 0, 0);
    /* A smile alone is half of it, and rises with the smile. */
    memset(c, 0, sizeof c);
    float prev = -1;
    for (int k = 0; k <= 4; k++) {
        set(c, "mouthSmileLeft", 0.25f * (float)k); set(c, "mouthSmileRight", 0.25f * (float)k);
        srv_emotion_eval(&def, c, e);
        ASSERT_GT(e[emo(&def, "happiness")], prev);
        prev = e[emo(&def, "happiness")];
    }
    ASSERT_NEAR(prev, 0.5, 1e-6);
    /* Surprise: AU1 + AU2 + AU5 + AU26; the lowered brow of fear inhibits it. */
    memset(c, 0, sizeof c);
    set(c, "browInnerUp", 1); set(c, "browOuterUpLeft", 1); set(c, "browOuterUpRight", 1);
    set(c, "eyeWideLeft", 1); set(c, "eyeWideRight", 1); set(c, "jawOpen", 1);
    srv_emotion_eval(&def, c, e);
    ASSERT_NEAR(e[emo(&def, "surprise")], 1, 1e-6);
    float fear_without = e[emo(&def, "fear")];
    set(c, "browDownLeft", 1); set(c, "browDownRight", 1);
    set(c, "mouthStretchLeft", 1); set(c, "mouthStretchRight", 1);
    srv_emotion_eval(&def, c, e);
    ASSERT_NEAR(e[emo(&def, "fear")], 1, 1e-6);
    ASSERT_GT(e[emo(&def, "fear")], fear_without);
    ASSERT_LT(e[emo(&def, "surprise")], 1);
    /* Disgust: AU9 + AU15 + AU16. */
    memset(c, 0, sizeof c);
    set(c, "noseSneerLeft", 1); set(c, "noseSneerRight", 1); set(c, "mouthFrownLeft", 1);
    set(c, "mouthFrownRight", 1); set(c, "mouthLowerDownLeft", 1); set(c, "mouthLowerDownRight", 1);
    srv_emotion_eval(&def, c, e);
    ASSERT_NEAR(e[emo(&def, "disgust")], 1, 1e-6);
    /* Bad files name the line. */
    struct { const char *text, *want; } bad[] = {
        { "emotion,au,curve,weight\nhappiness,AU12,mouthGrin,1\n", ":2: \"mouthGrin\"" },
        { "emotion,au,curve,weight\nhappiness,AU12,headYaw,1\n", ":2: \"headYaw\"" },
        { "emotion,au,curve,weight\nHappy,AU12,jawOpen,1\n", ":2: emotion \"Happy\"" },
        { "emotion,au,curve,weight\nhappiness,AU12,jawOpen,nan\n", ":2: weight \"nan\"" },
        { "emotion,au,curve,weight\nhappiness,AU12,jawOpen,2\n", ":2: weight \"2\"" },
        { "emotion,au,curve,weight\nhappiness,AU12,jawOpen\n", ":2: expected 4 fields" },
        { "emotion,au,curve,weight\nhappiness,AU12,jawOpen,1\nhappiness,AU6,jawOpen,1\n", ":3: emotion \"happiness\" names curve \"jawOpen\" twice" },
        { "emotion,au,curve,weight\nsadness,AU4,browDownLeft,-1\n", "no positive weight" },
        { "happiness,AU12,jawOpen,1\n", ":1: the first row must be the header" },
        { "# only a comment\n", "no rows" },
    };
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        snprintf(path, sizeof path, "%s/map%zu.csv", test_tmpdir(), i);
        FILE *f = fopen(path, "w");
        fputs(bad[i].text, f);
        fclose(f);
        ASSERT_EQ_INT(srv_emotion_map_load(path, &file, err, sizeof err), -1);
        ASSERT_STR_CONTAINS(err, bad[i].want);
        ASSERT_EQ_INT(file.n, 0);
    }
}

static const char TAKE[] =
    "Timecode,BlendShapeCount,EyeBlinkLeft,JawOpen,MouthSmileLeft,HeadYaw,state_happiness,state_global_scale\n"
    "01:02:03:00.000,61,0,0,0,0,0,1\n"
    "01:02:03:30.500,61,0.5,0.25,1,-0.5,0.25,1\n"
    "01:02:04:00.000,61,1,1,0.5,3.1,0.5,1.27\n";

static void test_client_take_parser(void)
{
    blush_client_take *t = NULL;
    blush_client_error err;
    ASSERT(blush_client_take_detect(TAKE, sizeof TAKE - 1));
    ASSERT(!blush_client_take_detect("t,anger\n0,1\n", 12));
    ASSERT_OK(blush_client_take_parse(TAKE, sizeof TAKE - 1, "take.csv", 60, &t, &err));
    ASSERT_EQ_INT(t->nrows, 3);
    ASSERT_NEAR(t->t[0], 0, 0);
    ASSERT_NEAR(t->t[1], 30.5 / 60, 1e-9);
    ASSERT_NEAR(t->t[2], 1.0, 1e-9);
    ASSERT_NEAR(t->curves[1][0], 0.5, 0);
    ASSERT_NEAR(t->curves[1][17], 0.25, 0);
    ASSERT_NEAR(t->curves[1][23], 1, 0);
    ASSERT_NEAR(t->curves[1][52], -0.5, 0);
    ASSERT_NEAR(t->curves[1][24], 0, 0); /* no column: 0 */
    ASSERT_EQ_INT(t->nstate, 2);
    ASSERT_STR_EQ(t->state_names[0], "happiness");
    ASSERT_NEAR(t->state[2 * 2 + 1], 1.27, 1e-6);
    blush_client_take_free(t);
    struct { const char *text, *want; } bad[] = {
        { "Timecode,BlendShapeCount,JawOpen\n00:00:00:00,61,1.5\n", "jawOpen = \"1.5\" is not a number in [0, 1]" },
        { "Timecode,BlendShapeCount,JawOpen\n00:00:00:00,61,nan\n", "not a number" },
        { "Timecode,BlendShapeCount,JawGrin\n", "JawGrin" },
        { "Timecode,BlendShapeCount,JawOpen\n00:00:00,61,0.5\n", "timecode" },
        { "Timecode,BlendShapeCount,JawOpen\n00:00:01:00,61,0.5\n00:00:00:00,61,0.5\n", "back in time" },
        { "Timecode,BlendShapeCount,JawOpen\n00:00:00:00,61\n", "2 fields" },
        { "Timecode,BlendShapeCount,JawOpen,JawOpen\n", "twice" },
        { "Timecode,BlendShapeCount,JawOpen\n", "no rows" },
        { "Time,BlendShapeCount,JawOpen\n", "Timecode" },
    };
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        t = (blush_client_take *)1;
        int rc = blush_client_take_parse(bad[i].text, strlen(bad[i].text), "t.csv", 60, &t, &err);
        if (rc >= 0) test_fail_at(__FILE__, __LINE__, "case %zu parsed", i);
        ASSERT(t == NULL);
        ASSERT_STR_CONTAINS(err.msg, bad[i].want);
    }
}

/* The geometry follows the curves: jawOpen moves the chin and only the
 * jaw's shape is active; tongueOut (no ICT shape) moves nothing; values
 * out of range are refused. On the GPU: the blended positions and the
 * pixels change with jawOpen and with headYaw. */
static void test_geometry_follows_curves(void)
{
    face_mesh *m = NULL;
    char err[512] = "";
    if (face_mesh_load(face_mesh_default_path(), &m, err, sizeof err) < 0) test_fail_at(__FILE__, __LINE__, "%s", err);
    float curves[FACE_ARKIT_NCURVES] = { 0 };
    float w[FACE_MESH_MAX_SHAPES];
    ASSERT_EQ_INT(face_arkit_shape_weights(m, curves, w, FACE_MESH_MAX_SHAPES, err, sizeof err), 0);
    curves[51] = 1; /* tongueOut */
    ASSERT_EQ_INT(face_arkit_shape_weights(m, curves, w, FACE_MESH_MAX_SHAPES, err, sizeof err), 0);
    curves[51] = 0;
    curves[17] = 0.8f; /* jawOpen */
    ASSERT_EQ_INT(face_arkit_shape_weights(m, curves, w, FACE_MESH_MAX_SHAPES, err, sizeof err), 1);
    int jaw = face_mesh_find_shape(m, "jawOpen");
    ASSERT_GE(jaw, 0);
    ASSERT_NEAR(w[jaw], 0.8f, 0);
    curves[43] = 0.5f; /* browInnerUp: both ICT sides */
    ASSERT_EQ_INT(face_arkit_shape_weights(m, curves, w, FACE_MESH_MAX_SHAPES, err, sizeof err), 3);
    ASSERT_NEAR(w[face_mesh_find_shape(m, "browInnerUp_L")], 0.5, 0);
    ASSERT_NEAR(w[face_mesh_find_shape(m, "browInnerUp_R")], 0.5, 0);
    curves[43] = 0;
    curves[5] = 1.5f;
    ASSERT_EQ_INT(face_arkit_shape_weights(m, curves, w, FACE_MESH_MAX_SHAPES, err, sizeof err), RIG_ERANGE);
    ASSERT_STR_CONTAINS(err, "eyeSquintLeft");
    curves[5] = 0;
    /* CPU blend: the jaw's vertices move down (-Y). */
    uint32_t nv = m->prim[0].nverts;
    float *pos0 = malloc(sizeof(float) * 3 * nv), *pos1 = malloc(sizeof(float) * 3 * nv);
    float *h0 = malloc(sizeof(float) * 3 * m->prim[1].nverts), *h1 = malloc(sizeof(float) * 3 * m->prim[1].nverts);
    float zero[FACE_MESH_MAX_SHAPES] = { 0 };
    float *const p0[2] = { pos0, h0 }, *const p1[2] = { pos1, h1 };
    float *const nn[2] = { NULL, NULL };
    ASSERT_OK(face_mesh_blend_cpu(m, zero, m->nshapes, p0, nn, err, sizeof err));
    ASSERT_OK(face_arkit_shape_weights(m, curves, w, FACE_MESH_MAX_SHAPES, err, sizeof err));
    ASSERT_OK(face_mesh_blend_cpu(m, w, m->nshapes, p1, nn, err, sizeof err));
    double max_down = 0;
    for (uint32_t i = 0; i < nv; i++) {
        double dy = pos0[3 * i + 1] - pos1[3 * i + 1];
        if (dy > max_down) max_down = dy;
    }
    /* An open jaw drops the chin by centimetres. */
    ASSERT_GT(max_down, 0.005);
    free(pos0); free(pos1); free(h0); free(h1);
    face_mesh_free(m);

    /* On the GPU (llvmpipe without one). */
    rnd_options o = { .quiet = 1, .no_frame_cache = 1 };
    rnd_renderer *r = NULL;
    if (rnd_renderer_create(&o, &r, err, sizeof err) < 0) test_fail_at(__FILE__, __LINE__, "%s", err);
    rig_map n = { 0 };
    rig_error rerr;
    ASSERT_OK(rig_map_alloc(&n, 32, 32, &rerr));
    for (int i = 0; i < 32 * 32; i++) n.data[i] = 0.05f;
    rig_build_params bp = { .basis_width = 16, .basis_height = 16, .name = "llface" };
    rig_subject *s = NULL;
    if (rig_subject_build(&n, NULL, NULL, 0, &bp, NULL, &s, &rerr) < 0) test_fail_at(__FILE__, __LINE__, "%s", rerr.msg);
    rig_map_free(&n);
    const int FW = 128, FH = 128;
    uint8_t *a = malloc(FW * FH * 3), *b = malloc(FW * FH * 3), *c = malloc(FW * FH * 3);
    float none[FACE_ARKIT_NCURVES] = { 0 }, jawc[FACE_ARKIT_NCURVES] = { 0 }, yawc[FACE_ARKIT_NCURVES] = { 0 };
    jawc[17] = 1;
    yawc[52] = 0.6f;
    rnd_view v = { .width = FW, .height = FH, .arkit_curves = none };
    ASSERT_OK(rnd_render(r, s, NULL, &v, a, err, sizeof err));
    int nvg = 0;
    ASSERT_OK(rnd_read_positions(r, 0, NULL, &nvg, err, sizeof err));
    float *g0 = malloc(sizeof(float) * 3 * (size_t)nvg), *g1 = malloc(sizeof(float) * 3 * (size_t)nvg);
    ASSERT_OK(rnd_read_positions(r, 0, g0, &nvg, err, sizeof err));
    v.arkit_curves = jawc;
    ASSERT_OK(rnd_render(r, s, NULL, &v, b, err, sizeof err));
    ASSERT_OK(rnd_read_positions(r, 0, g1, &nvg, err, sizeof err));
    double gmax = 0;
    for (int i = 0; i < nvg; i++) {
        double dy = g0[3 * i + 1] - g1[3 * i + 1];
        if (dy > gmax) gmax = dy;
    }
    ASSERT_GT(gmax, 0.005);
    v.arkit_curves = yawc;
    ASSERT_OK(rnd_render(r, s, NULL, &v, c, err, sizeof err));
    int dj = 0, dy = 0;
    for (int i = 0; i < FW * FH * 3; i += 3) {
        dj += abs(a[i] - b[i]) + abs(a[i + 1] - b[i + 1]) + abs(a[i + 2] - b[i + 2]) > 30;
        dy += abs(a[i] - c[i]) + abs(a[i + 1] - c[i + 1]) + abs(a[i + 2] - c[i + 2]) > 30;
    }
    printf("pixels changed: jawOpen 1 -> %d, headYaw 0.6 -> %d of %d\n", dj, dy, FW * FH);
    ASSERT_GT(dj, 30);
    ASSERT_GT(dy, 300);
    /* A rotation out of range is refused by the view check. */
    yawc[52] = 4.0f;
    ASSERT_EQ_INT(rnd_render(r, s, NULL, &v, c, err, sizeof err), RIG_ERANGE);
    ASSERT_STR_CONTAINS(err, "head yaw");
    free(a); free(b); free(c); free(g0); free(g1);
    rnd_renderer_forget_subject(r, s);
    rnd_renderer_destroy(r);
    rig_subject_free(s);
}

/* The curve pipeline's clamps and map, value by value: out of range to
 * the bound, NaN/inf keep the previous value, then gain, offset, clamp;
 * curves without a row pass unchanged; and the parse that leaves values
 * raw for it still refuses the structural faults. */
static void test_curve_map_apply(void)
{
    srv_curve_map m;
    srv_curve_map_identity(&m);
    m.gain[17] = 0.5f; m.offset[17] = 0.1f; m.lo[17] = 0.0f; m.hi[17] = 0.4f; /* jawOpen */
    float in[WIRE_NCURVES] = { 0 }, prev[WIRE_NCURVES] = { 0 }, out[WIRE_NCURVES];
    in[0] = -9.8e5f; in[1] = 1.25f; in[2] = NAN; prev[2] = 0.7f; in[52] = INFINITY; prev[52] = -0.2f;
    in[53] = 4.0f; in[17] = 0.2f; in[3] = 0.45f;
    srv_curve_clamps c = { 0, 0 };
    srv_curve_sanitize(in, prev, out, &c);
    srv_curve_map_apply(&m, out, out);
    ASSERT_NEAR(out[0], 0, 0);
    ASSERT_NEAR(out[1], 1, 0);
    ASSERT_NEAR(out[2], 0.7, 1e-7);
    ASSERT_NEAR(out[52], -0.2, 1e-7);
    ASSERT_NEAR(out[53], 3.14159265, 1e-6);
    ASSERT_NEAR(out[17], 0.2, 1e-7);
    ASSERT(out[3] == 0.45f); /* as sent, bit for bit */
    ASSERT_EQ_INT((long long)c.range, 3);
    ASSERT_EQ_INT((long long)c.nonfinite, 2);
    in[17] = 1.0f; /* 0.5 + 0.1 clamped to the map's 0.4 */
    srv_curve_map_apply(&m, in, out);
    ASSERT_NEAR(out[17], 0.4, 1e-7);
    /* Calibration: rest 0.3 -> 0 at rest, 1 at the top, linear between,
     * never negative; a rest of 1 leaves nothing; rotations untouched. */
    float rest[WIRE_NCURVES] = { 0 }, v[WIRE_NCURVES] = { 0 };
    rest[23] = 0.3f; rest[24] = 1.0f; rest[52] = 0.5f;
    v[23] = 0.3f; v[24] = 1.0f; v[52] = 0.25f; v[0] = 0.6f;
    srv_curve_calibrate(rest, v, out);
    ASSERT_NEAR(out[23], 0, 0);
    ASSERT_NEAR(out[24], 0, 0);
    ASSERT_NEAR(out[52], 0.25, 0);
    ASSERT(out[0] == 0.6f);
    v[23] = 1.0f; srv_curve_calibrate(rest, v, out); ASSERT_NEAR(out[23], 1, 1e-6);
    v[23] = 0.65f; srv_curve_calibrate(rest, v, out); ASSERT_NEAR(out[23], 0.5, 1e-6);
    v[23] = 0.1f; srv_curve_calibrate(rest, v, out); ASSERT_NEAR(out[23], 0, 0);
    wire_ll_packet p;
    memset(&p, 0, sizeof p);
    p.device = wire_cstr("d");
    p.subject = wire_cstr("s");
    p.rate_num = 60;
    p.rate_den = 1;
    p.count = WIRE_NCURVES;
    p.curves[5] = NAN;
    uint8_t buf[400];
    int n = wire_ll_write(&p, buf, sizeof buf);
    ASSERT_EQ_INT(wire_ll_parse(buf, (size_t)n, &p), WIRE_LL_EVALUE);
    ASSERT_EQ_INT(wire_ll_parse_raw(buf, (size_t)n, &p), 0);
    ASSERT(isnan(p.curves[5]));
    ASSERT_EQ_INT(wire_ll_parse_raw(buf, (size_t)n - 1, &p), WIRE_LL_ETRUNCATED);
}

/* The filters: parse errors named; ema's step after one time constant is
 * 1 - 1/e and a gap over a second restarts it; One Euro cuts the jitter
 * of a noisy constant more than 3 times and holds a constant exactly. */
static void test_curve_filters(void)
{
    srv_filter f;
    char err[300];
    ASSERT_EQ_INT(srv_filter_parse("ema:0", &f, err, sizeof err), -1);
    ASSERT_STR_CONTAINS(err, "ema:T takes T in milliseconds");
    ASSERT_EQ_INT(srv_filter_parse("oneeuro:1", &f, err, sizeof err), -1);
    ASSERT_STR_CONTAINS(err, "oneeuro:MINCUT,BETA");
    ASSERT_EQ_INT(srv_filter_parse("oneeuro:1,nan", &f, err, sizeof err), -1);
    ASSERT_EQ_INT(srv_filter_parse("kalman", &f, err, sizeof err), -1);
    ASSERT_STR_CONTAINS(err, "expected none, ema:T or oneeuro:MINCUT,BETA");
    ASSERT_EQ_INT(srv_filter_parse("ema:50", &f, err, sizeof err), 0);
    srv_filter_state st;
    memset(&st, 0, sizeof st);
    float x[1] = { 0 };
    srv_filter_step(&f, &st, x, 1, 0.0);
    x[0] = 1;
    srv_filter_step(&f, &st, x, 1, 0.05);
    ASSERT_NEAR(x[0], 1 - exp(-1.0), 1e-6);
    x[0] = 1;
    srv_filter_step(&f, &st, x, 1, 2.0); /* a new take */
    ASSERT_NEAR(x[0], 1, 0);
    srv_filter e;
    ASSERT_EQ_INT(srv_filter_parse("oneeuro:1,0.5", &e, err, sizeof err), 0);
    char name[64];
    srv_filter_name(&e, name, sizeof name);
    ASSERT_STR_EQ(name, "oneeuro:1,0.5");
    memset(&st, 0, sizeof st);
    double jin = 0, jout = 0, prev_in = 0.5, prev_out = 0.5;
    unsigned rnd = 12345;
    for (int k = 0; k < 600; k++) {
        rnd = rnd * 1103515245u + 12345u;
        float in = 0.5f + 0.03f * ((float)((rnd >> 8) & 0xffff) / 65535.0f - 0.5f) * 2.0f;
        x[0] = in;
        srv_filter_step(&e, &st, x, 1, 1.0 / 60);
        if (k > 60) { jin += fabs(in - prev_in); jout += fabs(x[0] - prev_out); }
        prev_in = in;
        prev_out = x[0];
    }
    if (!(jin > 3 * jout)) test_fail_at(__FILE__, __LINE__, "One Euro jitter %g of input %g", jout, jin);
    memset(&st, 0, sizeof st);
    x[0] = 0.3f;
    for (int k = 0; k < 10; k++) { x[0] = 0.3f; srv_filter_step(&e, &st, x, 1, 1.0 / 60); }
    ASSERT(x[0] == 0.3f);
}

static const test_case cases[] = {
    TEST(test_parse_recording),
    TEST(test_recording_errors),
    TEST(test_curve_names_and_ranges),
    TEST(test_emotion_map),
    TEST(test_curve_map_apply),
    TEST(test_curve_filters),
    TEST(test_client_take_parser),
    TEST(test_geometry_follows_curves),
    { 0 },
};

int main(int argc, char **argv) { return test_main(cases, argc, argv); }
