/* The face a person sees (issue 12): eyes and mouth from the second glTF,
 * the picture measured on written PNGs (skin colour against its albedo,
 * visible anger and fear, the five heads, the chart, the chart boundary),
 * anti-aliasing, specular occlusion in cavities, and the eyes following
 * the blend shapes. Frames are small (256²) so llvmpipe on two cores
 * stays fast; the full-size figures come from `blush look`. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "look.h"
#include "rnd.h"
#include "synth.h"
#include "test.h"

static const char *parts_path(char *buf, size_t n) { return test_source_path("data/face/ict_eyes_mouth.gltf", buf, n); }

static void test_parts_load(void)
{
    char err[512], pb[1024];
    face_mesh *m = NULL;
    face_parts *p = NULL;
    ASSERT_EQ_INT(face_mesh_load(face_mesh_default_path(), &m, err, sizeof err), 0);
    int rc = face_parts_load(parts_path(pb, sizeof pb), m, &p, err, sizeof err);
    if (rc < 0) test_fail_at(__FILE__, __LINE__, "%s", err);
    ASSERT_EQ_INT(p->nprims, 11);
    ASSERT_EQ_INT(p->nshapes, 55);
    int eyes = 0, teeth = 0;
    for (int i = 0; i < p->nprims; i++) {
        if (p->kind[i] == FACE_PART_EYEBALL) {
            eyes++;
            /* LAYOUT.md: eyeball_L centre x 0.031539, iris 30.939°, pupil 5.358°; _R mirrored. */
            ASSERT_NEAR(fabsf(p->eye[i].centre[0]), 0.031539, 1e-5);
            ASSERT_NEAR(p->eye[i].iris_angle_deg, 30.939, 1e-3);
            ASSERT_NEAR(p->eye[i].pupil_angle_deg, 5.358, 1e-3);
            ASSERT_GT(p->eye[i].gaze[2], 0.99);
        }
        if (p->kind[i] == FACE_PART_TEETH) {
            teeth++;
            ASSERT_EQ_INT(p->prim[i].nverts, 5352);
        }
    }
    ASSERT_EQ_INT(eyes, 2);
    ASSERT_EQ_INT(teeth, 1);
    /* The eyeballs turn with eyeLookUp (a synthesised rotation): its
     * target moves eyeball_L, which jawOpen does not. */
    int up = face_mesh_find_shape(m, "eyeLookUp_L"), jaw = face_mesh_find_shape(m, "jawOpen");
    ASSERT_GE(up, 0);
    for (int i = 0; i < p->nprims; i++)
        if (!strcmp(p->prim[i].region, "eyeball_L")) {
            ASSERT_GT(p->prim[i].shapes[up].max_abs, 1e-3);
            ASSERT_LT(p->prim[i].shapes[jaw].max_abs, 1e-6);
        }
    face_parts_free(p);
    /* A skin with other target names is refused, naming the field. */
    snprintf(m->shape_names[3], FACE_MESH_NAME_MAX, "notAShape");
    ASSERT_LT(face_parts_load(pb, m, &p, err, sizeof err), 0);
    ASSERT(p == NULL);
    ASSERT_STR_CONTAINS(err, "targetNames[3]");
    face_mesh_free(m);
}

/* A type-2 subject at 128² maps, for the frame tests below. */
static rig_subject *subject(void)
{
    cli_synth_params p;
    memset(&p, 0, sizeof p);
    p.size = 128;
    p.seed = 3;
    p.warp_px = -1.0f;
    cli_synth_maps m;
    char err[512];
    if (cli_synth_generate(&p, &m, err, sizeof err) < 0) test_fail_at(__FILE__, __LINE__, "%s", err);
    rig_target tg[CLI_SYNTH_NTARGETS];
    for (int i = 0; i < CLI_SYNTH_NTARGETS; i++) {
        tg[i].name = cli_synth_target_names[i];
        tg[i].map = &m.targets[i];
    }
    rig_build_params bp;
    memset(&bp, 0, sizeof bp);
    bp.name = "t";
    rig_subject *s = NULL;
    rig_error re;
    if (rig_subject_build(&m.hemoglobin, &m.melanin, tg, CLI_SYNTH_NTARGETS, &bp, NULL, &s, &re) < 0)
        test_fail_at(__FILE__, __LINE__, "%s", re.msg);
    cli_synth_maps_free(&m);
    return s;
}

static double luma(const uint8_t *p) { return 0.2126 * p[0] + 0.7152 * p[1] + 0.0722 * p[2]; }

/* The pupil is dark and the sclera beside it bright; without the parts the
 * same pixel is something else; looking up moves the pupil up. */
static void test_eyes_drawn_and_follow_shapes(void)
{
    char err[512], path[1024];
    const char *dir = test_tmpdir();
    snprintf(path, sizeof path, "%s/expr.json", dir);
    FILE *f = fopen(path, "w");
    ASSERT(f != NULL);
    /* "surprise" drives only the gaze here, so the test sees the eyes turn. */
    fputs("{ \"surprise\": { \"eyeLookUp_L\": 1.0, \"eyeLookUp_R\": 1.0 } }\n", f);
    fclose(f);
    rnd_options o = { .quiet = 1, .expressions_path = path };
    rnd_renderer *r = NULL;
    ASSERT_EQ_INT(rnd_renderer_create(&o, &r, err, sizeof err), 0);
    rig_subject *s = subject();
    rnd_view v = { .width = 256, .height = 256, .distance = 0.40f, .pitch_deg = 8.0f };
    uint8_t *a = malloc(256 * 256 * 3), *b = malloc(256 * 256 * 3), *c = malloc(256 * 256 * 3);
    if (rnd_render(r, s, NULL, &v, a, err, sizeof err) < 0) test_fail_at(__FILE__, __LINE__, "%s", err);
    rnd_view vb = v;
    vb.hide_parts = 1;
    ASSERT_EQ_INT(rnd_render(r, s, NULL, &vb, b, err, sizeof err), 0);
    rig_state st;
    rig_state_init(&st);
    rig_state_set(&st, "surprise", 1.0f, NULL);
    ASSERT_EQ_INT(rnd_render(r, s, &st, &v, c, err, sizeof err), 0);
    /* The subject's left eye (+X): the darkest pixel near its projected centre. */
    const float centre[3] = { 0.031539f, 0.036138f, 0.0965f };
    float px, py;
    ASSERT_EQ_INT(rnd_view_project(&v, 1, 0, centre, &px, &py), 0);
    int bx = -1, by = -1, cx = -1, cy = -1;
    double bl = 1e9, cl = 1e9;
    for (int y = (int)py - 20; y <= (int)py + 20; y++)
        for (int x = (int)px - 20; x <= (int)px + 20; x++) {
            if (x < 0 || y < 0 || x >= 256 || y >= 256) continue;
            double la = luma(a + 3 * (y * 256 + x)), lc = luma(c + 3 * (y * 256 + x));
            if (la < bl) { bl = la; bx = x; by = y; }
            if (lc < cl) { cl = lc; cx = x; cy = y; }
        }
    ASSERT_LT(bl, 25.0);                                     /* the pupil */
    /* Sclera: the brightest pixel on the pupil's row, within the eye. */
    double scl = 0.0;
    for (int x = bx - 15; x <= bx + 15; x++)
        if (x >= 0 && x < 256 && luma(a + 3 * (by * 256 + x)) > scl) scl = luma(a + 3 * (by * 256 + x));
    ASSERT_GT(scl, 150.0);
    ASSERT_GT(fabs(luma(b + 3 * (by * 256 + bx)) - bl), 20.0); /* no parts: not a pupil */
    ASSERT_LT(cl, 25.0);
    ASSERT_LE(cy, by - 2); /* eyeLookUp turns the gaze up (rows grow downwards) */
    ASSERT_LE(abs(cx - bx), 3);
    free(a);
    free(b);
    free(c);
    rnd_renderer_forget_subject(r, s);
    rnd_renderer_destroy(r);
    rig_subject_free(s);
}

/* 4x MSAA: silhouette pixels mix skin and background; without it almost
 * none does. The specular occlusion (alpha of the specular target) is low
 * inside the nostrils and 1 on the cheek. */
static void test_msaa_and_cavities(void)
{
    char err[512];
    rnd_options o = { .quiet = 1 };
    rnd_renderer *r = NULL;
    ASSERT_EQ_INT(rnd_renderer_create(&o, &r, err, sizeof err), 0);
    rig_subject *s = subject();
    uint8_t bg[3];
    rnd_background_srgb(bg);
    int mixed[2] = { 0, 0 };
    for (int k = 0; k < 2; k++) {
        rnd_view v = { .width = 256, .height = 256, .msaa = k ? 4 : 1, .no_sss = 1 };
        uint8_t *a = malloc(256 * 256 * 3);
        ASSERT_EQ_INT(rnd_render(r, s, NULL, &v, a, err, sizeof err), 0);
        /* Along each row, the first non-background pixel: is it a blend
         * (between the background and the next pixel inwards)? */
        for (int y = 20; y < 236; y++)
            for (int x = 1; x < 255; x++) {
                const uint8_t *p = a + 3 * (y * 256 + x), *q = p + 3;
                if (abs(p[0] - bg[0]) + abs(p[1] - bg[1]) + abs(p[2] - bg[2]) <= 3) continue;
                double lp = luma(p), lb = luma(bg), lq = luma(q);
                if (lp > lb + 0.15 * (lq - lb) && lp < lb + 0.85 * (lq - lb)) mixed[k]++;
                break;
            }
        free(a);
    }
    ASSERT_GT(mixed[1], 60);
    ASSERT_GT(mixed[1], 3 * mixed[0]);

    rnd_view v = { .width = 256, .height = 256, .distance = 0.30f };
    uint8_t *a = malloc(256 * 256 * 3);
    float *spec = malloc(256 * 256 * 4 * sizeof(float));
    ASSERT_EQ_INT(rnd_render(r, s, NULL, &v, a, err, sizeof err), 0);
    ASSERT_EQ_INT(rnd_read_target(r, RND_TARGET_SPECULAR, spec, err, sizeof err), 0);
    face_mesh *m = NULL;
    ASSERT_EQ_INT(face_mesh_load(face_mesh_default_path(), &m, err, sizeof err), 0);
    /* Nostrils: between the nose tip (30) and the alae (31, 35), raised
     * a little; the lowest occlusion near there. The cheek: between 2 and 31. */
    const float *P = m->prim[FACE_MESH_FACE].positions;
    double lo = 1.0;
    for (int side = 0; side < 2; side++) {
        const float *t = P + 3 * m->landmarks[33], *al = P + 3 * m->landmarks[side ? 35 : 31];
        float q[3] = { 0.5f * (t[0] + al[0]), 0.5f * (t[1] + al[1]) + 0.002f, 0.5f * (t[2] + al[2]) };
        float px, py;
        ASSERT_EQ_INT(rnd_view_project(&v, 1, 0, q, &px, &py), 0);
        for (int y = (int)py - 4; y <= (int)py + 4; y++)
            for (int x = (int)px - 4; x <= (int)px + 4; x++)
                if (spec[4 * (y * 256 + x) + 3] < lo) lo = spec[4 * (y * 256 + x) + 3];
    }
    const float *c0 = P + 3 * m->landmarks[2], *c1 = P + 3 * m->landmarks[31];
    float cq[3] = { 0.5f * (c0[0] + c1[0]), 0.5f * (c0[1] + c1[1]) + 0.01f, 0.5f * (c0[2] + c1[2]) + 0.01f }, cx, cy;
    ASSERT_EQ_INT(rnd_view_project(&v, 1, 0, cq, &cx, &cy), 0);
    ASSERT_LT(lo, 0.3);
    ASSERT_GT(spec[4 * ((int)cy * 256 + (int)cx) + 3], 0.9);
    face_mesh_free(m);
    free(a);
    free(spec);
    rnd_renderer_forget_subject(r, s);
    rnd_renderer_destroy(r);
    rig_subject_free(s);
}

/* The measurement tool on its own PNGs, type 2 at 256²: skin keeps its
 * albedo (median dE2000 <= 5), anger and fear are visible (>= +2, <= -1),
 * the five heads differ (spread >= 3), the chart is reproduced (mean
 * dE2000 < 2), the lit skin is in the type's ITA class +- 5°, and the step
 * across the face/head boundary is no larger than the colour's own change
 * over the same distance on one side plus 2 dE. */
static void test_look_measures_pngs(void)
{
    cli_look_params p = { .dir = test_tmpdir(), .types = { 2 }, .ntypes = 1, .size = 256, .maps = 128, .seed = 1 };
    cli_look_result r;
    char err[1024];
    int rc = cli_look_run(&p, &r, err, sizeof err);
    if (rc < 0) test_fail_at(__FILE__, __LINE__, "%s", err);
    const cli_look_type *t = &r.type[0];
    printf("type 2 at 256²: L* %.1f a* %.1f b* %.1f ITA %.1f; dE lit/albedo median %.2f; da anger %+.2f fear %+.2f; "
           "spread %.2f; chart dE %.2f/%.2f; seam p95 %.2f vs %.2f\n",
           t->lab[0], t->lab[1], t->lab[2], t->ita, t->de_med, t->da_anger, t->da_fear, r.heads_spread,
           r.chart_de_mean, r.chart_de_max, t->seam_p95, t->seam_within_p95);
    ASSERT_LE(t->de_med, 5.0);
    ASSERT_GE(t->da_anger, 2.0);
    ASSERT_LE(t->da_fear, -1.0);
    ASSERT_GE(r.heads_spread, 3.0);
    ASSERT_LT(r.chart_de_mean, 2.0);
    const cli_synth_skin_type *ty = &cli_synth_skin_types[1];
    /* Issue 12's target: the lit skin's ITA° inside the type's class (the
     * measured-skin table puts type 2 near the middle of 41–55). */
    ASSERT_GE(t->ita, ty->ita_lo);
    ASSERT_LE(t->ita, ty->ita_hi);
    ASSERT_GT(t->seam_points, 20);
    ASSERT_LE(t->seam_p95, t->seam_within_p95 + 2.0);
    /* The PNGs are there for a person to open. */
    char path[1024];
    snprintf(path, sizeof path, "%s/five_heads.png", p.dir);
    FILE *f = fopen(path, "rb");
    ASSERT(f != NULL);
    fclose(f);
}

static void test_view_checks(void)
{
    char err[512];
    rnd_options o = { .quiet = 1 };
    rnd_renderer *r = NULL;
    ASSERT_EQ_INT(rnd_renderer_create(&o, &r, err, sizeof err), 0);
    rig_subject *s = subject();
    uint8_t px[64 * 64 * 3];
    rnd_view v = { .width = 64, .height = 64, .msaa = 3 };
    ASSERT_EQ_INT(rnd_render(r, s, NULL, &v, px, err, sizeof err), RIG_ERANGE);
    ASSERT_STR_CONTAINS(err, "msaa 3");
    v.msaa = 0;
    v.tonemap = 7;
    ASSERT_EQ_INT(rnd_render(r, s, NULL, &v, px, err, sizeof err), RIG_ERANGE);
    ASSERT_STR_CONTAINS(err, "tone map 7");
    /* Filmic stays available, and darker than neutral on the mid-tones. */
    v.tonemap = RND_TONEMAP_FILMIC;
    ASSERT_EQ_INT(rnd_render(r, s, NULL, &v, px, err, sizeof err), 0);
    double lf = luma(px + 3 * (32 * 64 + 32));
    v.tonemap = RND_TONEMAP_NEUTRAL;
    ASSERT_EQ_INT(rnd_render(r, s, NULL, &v, px, err, sizeof err), 0);
    ASSERT_GT(luma(px + 3 * (32 * 64 + 32)), lf + 5.0);
    float x, y;
    ASSERT_EQ_INT(rnd_view_chart_patch(&v, 1, 0, &x, &y), RIG_EINVAL); /* no chart in this view */
    rnd_renderer_forget_subject(r, s);
    rnd_renderer_destroy(r);
    rig_subject_free(s);
}

static const test_case cases[] = {
    TEST(test_parts_load),
    TEST(test_eyes_drawn_and_follow_shapes),
    TEST(test_msaa_and_cavities),
    TEST(test_look_measures_pngs),
    TEST(test_view_checks),
    { 0 },
};

int main(int argc, char **argv) { return test_main(cases, argc, argv); }
