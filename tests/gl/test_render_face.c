/* Rendered frames of the face, checked by property rather than golden
 * pixels: coverage, colour shifts in CIELAB, SSS on the diffuse only,
 * determinism, the frame cache and laziness (GL work counted), the GPU
 * blend against the CPU reference, async PBO readback. Small frames
 * (<= 256²) so llvmpipe keeps the file fast. */
#include "test.h"

#include "rnd.h"
#include "rig.h"
#include "skin.h"

#define FW 192
#define FH 192

/* A subject whose anger raises hemoglobin everywhere and whose fear lowers
 * it, laid out over the whole UV tile, so any face region shows it. */
static rig_subject *make_subject(void)
{
    int W = 128, H = 128;
    rig_map n = { 0 }, m = { 0 }, t[4] = { { 0 } };
    rig_error err;
    ASSERT_OK(rig_map_alloc(&n, W, H, &err));
    ASSERT_OK(rig_map_alloc(&m, W, H, &err));
    for (int k = 0; k < 4; k++) ASSERT_OK(rig_map_alloc(&t[k], W, H, &err));
    uint32_t seed = 777;
    for (int i = 0; i < W * H; i++) {
        seed = seed * 1664525u + 1013904223u;
        float noise = (float)(seed >> 8) / 16777216.0f - 0.5f;
        /* Fair skin (little melanin), where the LUT's redness responds
         * most to blood: a* rises ~3 from Chd 0.025 to 0.2 at Cm 0.02. */
        float hn = 0.03f + 0.005f * noise;
        n.data[i] = hn;
        m.data[i] = 0.015f;
        t[0].data[i] = hn * 3.0f + 0.05f; /* anger */
        t[1].data[i] = hn * 0.3f;         /* fear */
        t[2].data[i] = hn * 1.2f;         /* happiness */
        t[3].data[i] = hn * 1.5f;         /* exercise */
    }
    rig_target tg[4] = { { "anger", &t[0] }, { "fear", &t[1] }, { "happiness", &t[2] }, { "exercise", &t[3] } };
    rig_build_params bp = { .basis_width = 32, .basis_height = 32, .name = "facetest" };
    rig_subject *s = NULL;
    if (rig_subject_build(&n, &m, tg, 4, &bp, NULL, &s, &err) < 0) test_fail_at(__FILE__, __LINE__, "%s", err.msg);
    rig_map_free(&n);
    rig_map_free(&m);
    for (int k = 0; k < 4; k++) rig_map_free(&t[k]);
    return s;
}

static rnd_renderer *make_renderer(int cache)
{
    rnd_options o = { .quiet = 1, .no_frame_cache = !cache };
    rnd_renderer *r = NULL;
    char err[512] = "";
    if (rnd_renderer_create(&o, &r, err, sizeof err) < 0) test_fail_at(__FILE__, __LINE__, "%s", err);
    return r;
}

static void render(rnd_renderer *r, const rig_subject *s, const rig_state *st, const rnd_view *v, uint8_t *rgb)
{
    char err[512] = "";
    if (rnd_render(r, s, st, v, rgb, err, sizeof err) < 0) test_fail_at(__FILE__, __LINE__, "render: %s", err);
}

static rig_state state1(const char *name, float w, float g)
{
    rig_state st;
    rig_state_init(&st);
    if (name) rig_state_set(&st, name, w, NULL);
    st.global_scale = g;
    return st;
}

static int is_bg(const uint8_t *p)
{
    uint8_t bg[3];
    rnd_background_srgb(bg);
    return p[0] == bg[0] && p[1] == bg[1] && p[2] == bg[2];
}

static face_mesh *load_mesh(void)
{
    face_mesh *m = NULL;
    char err[512] = "";
    if (face_mesh_load(face_mesh_default_path(), &m, err, sizeof err) < 0) test_fail_at(__FILE__, __LINE__, "%s", err);
    return m;
}

static void test_head_covers_expected_region(void)
{
    rig_subject *s = make_subject();
    rnd_renderer *r = make_renderer(0);
    face_mesh *m = load_mesh();
    rnd_view v = { .width = FW, .height = FH };
    uint8_t *rgb = malloc(FW * FH * 3);
    render(r, s, NULL, &v, rgb);
    /* The projected bounding box of the mesh bounds the silhouette. */
    float x0 = 1e9f, x1 = -1e9f, y0 = 1e9f, y1 = -1e9f;
    for (int c = 0; c < 8; c++) {
        float p[3] = { c & 1 ? m->bbox_max[0] : m->bbox_min[0], c & 2 ? m->bbox_max[1] : m->bbox_min[1],
                       c & 4 ? m->bbox_max[2] : m->bbox_min[2] };
        float px, py;
        ASSERT_OK(rnd_view_project(&v, 1, 0, p, &px, &py));
        x0 = fminf(x0, px); x1 = fmaxf(x1, px); y0 = fminf(y0, py); y1 = fmaxf(y1, py);
    }
    int mx0 = FW, mx1 = -1, my0 = FH, my1 = -1, count = 0;
    for (int y = 0; y < FH; y++)
        for (int x = 0; x < FW; x++)
            if (!is_bg(rgb + 3 * (y * FW + x))) {
                count++;
                if (x < mx0) mx0 = x;
                if (x > mx1) mx1 = x;
                if (y < my0) my0 = y;
                if (y > my1) my1 = y;
            }
    double frac = (double)count / (FW * FH);
    ASSERT_GT(frac, 0.15);
    ASSERT_LT(frac, 0.75);
    ASSERT_GE(mx0, x0 - 2);
    ASSERT_LE(mx1, x1 + 2);
    ASSERT_GE(my0, y0 - 2);
    ASSERT_LE(my1, y1 + 2);
    /* ... and the silhouette fills most of it (the box is a loose bound). */
    ASSERT_GT(mx1 - mx0, 0.6 * (x1 - x0));
    ASSERT_GT(my1 - my0, 0.7 * (y1 - y0));
    /* Centred, whole: the middle is skin, the corners background. */
    ASSERT(!is_bg(rgb + 3 * (FH / 2 * FW + FW / 2)));
    ASSERT(is_bg(rgb));
    ASSERT(is_bg(rgb + 3 * (FW - 1)));
    ASSERT_LT(fabs(0.5 * (mx0 + mx1) - FW / 2.0), FW * 0.05);
    /* The nose tip projects onto skin. */
    float px, py;
    ASSERT_OK(rnd_view_project(&v, 1, 0, m->prim[0].positions + 3 * (size_t)m->landmarks[30], &px, &py));
    ASSERT(!is_bg(rgb + 3 * ((int)py * FW + (int)px)));
    free(rgb);
    face_mesh_free(m);
    rnd_renderer_destroy(r);
    rig_subject_free(s);
}

/* sRGB8 → CIELAB (D65). */
static void lab_of(const uint8_t *p, double lab[3])
{
    double c[3];
    for (int i = 0; i < 3; i++) {
        double v = p[i] / 255.0;
        c[i] = v <= 0.04045 ? v / 12.92 : pow((v + 0.055) / 1.055, 2.4);
    }
    double X = 0.4124 * c[0] + 0.3576 * c[1] + 0.1805 * c[2];
    double Y = 0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2];
    double Z = 0.0193 * c[0] + 0.1192 * c[1] + 0.9505 * c[2];
    double w[3] = { 0.95047, 1.0, 1.08883 }, v3[3] = { X / w[0], Y / w[1], Z / w[2] }, f[3];
    for (int i = 0; i < 3; i++) f[i] = v3[i] > 216.0 / 24389 ? cbrt(v3[i]) : (24389.0 / 27 * v3[i] + 16) / 116;
    lab[0] = 116 * f[1] - 16;
    lab[1] = 500 * (f[0] - f[1]);
    lab[2] = 200 * (f[1] - f[2]);
}

/* Mean L*, a* over 7×7 windows around both cheeks (landmarks: between the
 * jaw line and the nostrils). */
static void cheek_lab(const face_mesh *m, const rnd_view *v, const uint8_t *rgb, double out[2])
{
    static const int pairs[2][2] = { { 2, 31 }, { 14, 35 } };
    double L = 0, a = 0;
    int n = 0;
    for (int k = 0; k < 2; k++) {
        const float *pa = m->prim[0].positions + 3 * (size_t)m->landmarks[pairs[k][0]];
        const float *pb = m->prim[0].positions + 3 * (size_t)m->landmarks[pairs[k][1]];
        float c[3] = { 0.5f * (pa[0] + pb[0]), 0.5f * (pa[1] + pb[1]), 0.5f * (pa[2] + pb[2]) + 0.01f };
        float px, py;
        ASSERT_OK(rnd_view_project(v, 1, 0, c, &px, &py));
        for (int dy = -3; dy <= 3; dy++)
            for (int dx = -3; dx <= 3; dx++) {
                int x = (int)px + dx, y = (int)py + dy;
                ASSERT(x >= 0 && x < v->width && y >= 0 && y < v->height);
                const uint8_t *p = rgb + 3 * (y * v->width + x);
                ASSERT(!is_bg(p));
                double lab[3];
                lab_of(p, lab);
                L += lab[0];
                a += lab[1];
                n++;
            }
    }
    out[0] = L / n;
    out[1] = a / n;
}

static void test_anger_redder_fear_paler(void)
{
    rig_subject *s = make_subject();
    rnd_renderer *r = make_renderer(0);
    face_mesh *m = load_mesh();
    rnd_view v = { .width = 256, .height = 256 };
    uint8_t *rgb = malloc(256 * 256 * 3);
    double neu[2], ang[2], fea[2];
    rig_state st = state1(NULL, 0, 1);
    render(r, s, &st, &v, rgb);
    cheek_lab(m, &v, rgb, neu);
    st = state1("anger", 0.8f, 1);
    render(r, s, &st, &v, rgb);
    cheek_lab(m, &v, rgb, ang);
    st = state1("fear", 1.0f, 1);
    render(r, s, &st, &v, rgb);
    cheek_lab(m, &v, rgb, fea);
    fprintf(stderr, "  cheek L*/a*: neutral %.2f/%.2f anger %.2f/%.2f fear %.2f/%.2f\n", neu[0], neu[1], ang[0],
            ang[1], fea[0], fea[1]);
    ASSERT_GT(ang[1], neu[1] + 1.0);
    ASSERT_LT(fea[1], neu[1] - 1.0);
    ASSERT_GT(fea[0], neu[0] + 0.5); /* paler: lighter as well as less red */
    free(rgb);
    face_mesh_free(m);
    rnd_renderer_destroy(r);
    rig_subject_free(s);
}

/* The rig's basis is sampled per vertex and interpolated across the
 * triangles (the default) or per fragment, bilinear as MODEL.md's
 * upsampling (the reference). On a subject whose anger varies in space
 * at the scale of a blush (Gaussian patches 0.03-0.06 of the UV tile, and
 * a ripple of period 0.1) at the default 256² basis, the two albedo
 * frames agree within what the eye can tell (CIEDE2000 p99 < 1), while
 * the state itself moves the same pixels far more. */
static void test_rig_per_vertex_matches_per_fragment(void)
{
    int W = 512, H = 512;
    rig_map n = { 0 }, m = { 0 }, t = { 0 };
    rig_error err;
    ASSERT_OK(rig_map_alloc(&n, W, H, &err));
    ASSERT_OK(rig_map_alloc(&m, W, H, &err));
    ASSERT_OK(rig_map_alloc(&t, W, H, &err));
    static const float blob[4][3] = { { 0.30f, 0.55f, 0.05f }, { 0.70f, 0.55f, 0.05f },
                                      { 0.50f, 0.35f, 0.03f }, { 0.50f, 0.75f, 0.06f } };
    uint32_t seed = 99;
    for (int y = 0; y < H; y++)
        for (int x = 0; x < W; x++) {
            float u = (x + 0.5f) / (float)W, v = (y + 0.5f) / (float)H, b = 0.0f;
            for (int k = 0; k < 4; k++) {
                float du = u - blob[k][0], dv = v - blob[k][1];
                b += expf(-(du * du + dv * dv) / (2.0f * blob[k][2] * blob[k][2]));
            }
            b += 0.3f * (0.5f + 0.5f * sinf(6.2831853f * u / 0.1f));
            seed = seed * 1664525u + 1013904223u;
            float hn = 0.03f + 0.006f * ((float)(seed >> 8) / 16777216.0f - 0.5f);
            n.data[(size_t)y * W + x] = hn;
            m.data[(size_t)y * W + x] = 0.015f;
            t.data[(size_t)y * W + x] = hn * (1.0f + 2.0f * b) + 0.06f * b;
        }
    rig_target tg[1] = { { "anger", &t } };
    rig_build_params bp = { .name = "sampling" };
    rig_subject *s = NULL;
    if (rig_subject_build(&n, &m, tg, 1, &bp, NULL, &s, &err) < 0) test_fail_at(__FILE__, __LINE__, "%s", err.msg);
    ASSERT_EQ_INT(s->basis_width, 256);
    rig_map_free(&n);
    rig_map_free(&m);
    rig_map_free(&t);

    rnd_renderer *r = make_renderer(0);
    enum { S = 256 };
    uint8_t *vert = malloc(S * S * 3), *frag = malloc(S * S * 3), *neu = malloc(S * S * 3);
    rnd_view v = { .width = S, .height = S, .show_albedo = 1 };
    rig_state st = state1(NULL, 0, 1);
    render(r, s, &st, &v, neu);
    st = state1("anger", 1.0f, 1);
    render(r, s, &st, &v, vert);
    v.rig_per_fragment = 1;
    render(r, s, &st, &v, frag);
    double *de = malloc(sizeof(double) * S * S), sum = 0, sum_state = 0;
    int nd = 0;
    for (int i = 0; i < S * S; i++) {
        if (is_bg(&neu[3 * i])) continue;
        double a[3], b[3], c[3];
        lab_of(&vert[3 * i], a);
        lab_of(&frag[3 * i], b);
        lab_of(&neu[3 * i], c);
        de[nd] = skin_ciede2000(a, b);
        sum += de[nd++];
        sum_state += skin_ciede2000(c, b);
    }
    ASSERT_GT(nd, S * S / 10);
    for (int i = 1; i < nd; i++) /* insertion sort: a few 10k values */
        for (int j = i; j > 0 && de[j - 1] > de[j]; j--) {
            double x = de[j];
            de[j] = de[j - 1];
            de[j - 1] = x;
        }
    double mean = sum / nd, p99 = de[(int)(0.99 * (nd - 1))], mx = de[nd - 1], mean_state = sum_state / nd;
    fprintf(stderr, "  per vertex vs per fragment: %d pixels, dE2000 mean %.3f p99 %.3f max %.3f; anger vs neutral mean %.2f\n",
            nd, mean, p99, mx, mean_state);
    ASSERT_GT(mean_state, 3.0);
    ASSERT_LT(mean, 0.2);
    ASSERT_LT(p99, 1.0);
    ASSERT_LT(mx, 3.0);
    free(de);
    free(vert);
    free(frag);
    free(neu);
    rnd_renderer_destroy(r);
    rig_subject_free(s);
}

static size_t count_diff(const uint8_t *a, const uint8_t *b, size_t n)
{
    size_t d = 0;
    for (size_t i = 0; i < n; i++) d += a[i] != b[i];
    return d;
}

static void test_geometry_and_colour_on_one_rig(void)
{
    /* With the colour rig off (static hemoglobin), anger still changes the
     * image (it frowns) while exercise and the global scale change nothing:
     * they are colour only. With the rig on, exercise changes colour. */
    rig_subject *s = make_subject();
    rnd_renderer *r = make_renderer(0);
    rnd_view v = { .width = FW, .height = FH, .static_hemoglobin = 1 };
    size_t n = FW * FH * 3;
    uint8_t *a = malloc(n), *b = malloc(n);
    render(r, s, NULL, &v, a);
    rig_state st = state1("anger", 0.8f, 1);
    render(r, s, &st, &v, b);
    ASSERT_GT(count_diff(a, b, n), 200);
    st = state1("exercise", 1.0f, 1.5f);
    render(r, s, &st, &v, b);
    ASSERT_EQ_INT(count_diff(a, b, n), 0);
    v.static_hemoglobin = 0;
    render(r, s, NULL, &v, a);
    render(r, s, &st, &v, b);
    ASSERT_GT(count_diff(a, b, n), 1000);
    /* The expression table: anger frowns, exercise moves nothing. */
    face_mesh *m = load_mesh();
    float *w = calloc((size_t)m->nshapes, sizeof *w);
    char err[512] = "";
    st = state1("anger", 0.8f, 1);
    ASSERT_GT(face_expressions_weights(face_expressions_default(), m, &st, w, m->nshapes, err, sizeof err), 0);
    ASSERT_GT(w[face_mesh_find_shape(m, "browDown_L")], 0.5f);
    ASSERT_GT(w[face_mesh_find_shape(m, "browDown_R")], 0.5f);
    st = state1("exercise", 1.0f, 1);
    ASSERT_EQ_INT(face_expressions_weights(face_expressions_default(), m, &st, w, m->nshapes, err, sizeof err), 0);
    /* Σ w > 1 is normalised as for hemoglobin: anger 1 + fear 1 = half each. */
    rig_state_init(&st);
    rig_state_set(&st, "anger", 1.0f, NULL);
    rig_state_set(&st, "fear", 1.0f, NULL);
    ASSERT_OK(face_expressions_weights(face_expressions_default(), m, &st, w, m->nshapes, err, sizeof err));
    ASSERT_NEAR(w[face_mesh_find_shape(m, "mouthPress_L")], 0.5 * 0.6, 1e-6);
    free(w);
    face_mesh_free(m);
    free(a);
    free(b);
    rnd_renderer_destroy(r);
    rig_subject_free(s);
}

static void test_sss_changes_diffuse_only(void)
{
    rig_subject *s = make_subject();
    rnd_renderer *r = make_renderer(0);
    rnd_view v = { .width = FW, .height = FH };
    size_t n = FW * FH * 3, nf = FW * FH * 4;
    uint8_t *a = malloc(n), *b = malloc(n);
    float *t[2][3];
    char err[512] = "";
    for (int pass = 0; pass < 2; pass++) {
        v.no_sss = pass;
        render(r, s, NULL, &v, pass ? b : a);
        for (int k = 0; k < 3; k++) {
            t[pass][k] = malloc(nf * sizeof(float));
            if (rnd_read_target(r, (rnd_target)(k + 1), t[pass][k], err, sizeof err) < 0)
                test_fail_at(__FILE__, __LINE__, "%s", err);
        }
    }
    /* Albedo and specular identical; diffuse irradiance changed, but its
     * depth channel and the background untouched; the frame changed. */
    ASSERT_EQ_INT(memcmp(t[0][1], t[1][1], nf * sizeof(float)), 0);
    ASSERT_EQ_INT(memcmp(t[0][2], t[1][2], nf * sizeof(float)), 0);
    double dmax = 0;
    for (size_t i = 0; i < nf; i++) {
        if (i % 4 == 3) {
            ASSERT_EQ_INT(t[0][0][i] == t[1][0][i], 1);
            continue;
        }
        if (t[0][0][i - i % 4 + 3] <= 0.0f) ASSERT_EQ_INT(t[0][0][i] == t[1][0][i], 1);
        dmax = fmax(dmax, fabs(t[0][0][i] - t[1][0][i]));
    }
    ASSERT_GT(dmax, 0.02);
    ASSERT_GT(count_diff(a, b, n), 100);
    /* Energy-conserving kernel: the mean irradiance over the skin barely
     * moves (light is moved, not made). */
    double s0 = 0, s1 = 0;
    for (size_t i = 0; i < nf; i += 4)
        if (t[0][0][i + 3] > 0) {
            s0 += t[0][0][i];
            s1 += t[1][0][i];
        }
    ASSERT_NEAR(s0 / s1, 1.0, 0.03);
    /* Specular off: every pixel at most as bright, some strictly darker.
     * Compared as luma: the Neutral tone map compresses a highlight by its
     * peak channel and desaturates it, so a brighter highlight can lower
     * one channel a little while the pixel as a whole gets brighter. */
    v.no_sss = 0;
    v.no_specular = 1;
    render(r, s, NULL, &v, b);
    size_t darker = 0;
    for (size_t i = 0; i < n; i += 3) {
        double ya = 0.2126 * a[i] + 0.7152 * a[i + 1] + 0.0722 * a[i + 2];
        double yb = 0.2126 * b[i] + 0.7152 * b[i + 1] + 0.0722 * b[i + 2];
        ASSERT_LE(yb, ya + 0.5);
        darker += yb < ya;
    }
    ASSERT_GT(darker, 50);
    for (int p = 0; p < 2; p++)
        for (int k = 0; k < 3; k++) free(t[p][k]);
    free(a);
    free(b);
    rnd_renderer_destroy(r);
    rig_subject_free(s);
}

static void test_same_state_same_image(void)
{
    rig_subject *s = make_subject();
    rnd_renderer *r = make_renderer(0);
    rnd_view v = { .width = FW, .height = FH };
    size_t n = FW * FH * 3;
    uint8_t *a = malloc(n), *b = malloc(n), *c = malloc(n);
    rig_state st = state1("happiness", 0.7f, 1.1f), other = state1("fear", 0.9f, 1);
    render(r, s, &st, &v, a);
    render(r, s, &other, &v, b);
    render(r, s, &st, &v, c);
    ASSERT_GT(count_diff(a, b, n), 100);
    ASSERT_EQ_INT(count_diff(a, c, n), 0);
    rnd_stats stt;
    rnd_renderer_stats(r, &stt);
    ASSERT_EQ_INT(stt.frames_rendered, 3); /* really re-rendered (cache off) */
    free(a);
    free(b);
    free(c);
    rnd_renderer_destroy(r);
    rig_subject_free(s);
}

static void test_no_subscriber_no_gl_work(void)
{
    rig_subject *s = make_subject();
    rnd_renderer *r = make_renderer(1);
    rnd_stats st;
    rnd_renderer_stats(r, &st);
    ASSERT_EQ_INT(st.gl_initialized, 0); /* nobody asked for a frame */
    ASSERT_EQ_INT(st.gl_draws, 0);
    rnd_view v = { .width = 128, .height = 128 };
    uint8_t *a = malloc(128 * 128 * 3), *b = malloc(128 * 128 * 3);
    rig_state sa = state1("anger", 0.5f, 1);
    render(r, s, &sa, &v, a);
    rnd_renderer_stats(r, &st);
    uint64_t draws = st.gl_draws;
    ASSERT_GT(draws, 0);
    ASSERT_EQ_INT(st.frames_rendered, 1);
    /* No state change, no re-render: the same frame again costs no GL. */
    render(r, s, &sa, &v, b);
    rnd_renderer_stats(r, &st);
    ASSERT_EQ_INT(st.gl_draws, draws);
    ASSERT_EQ_INT(st.frames_rendered, 1);
    ASSERT_EQ_INT(st.frames_reused, 1);
    ASSERT_EQ_INT(memcmp(a, b, 128 * 128 * 3), 0);
    /* A state change renders again. */
    sa.weights[0] = 0.6f;
    render(r, s, &sa, &v, b);
    rnd_renderer_stats(r, &st);
    ASSERT_EQ_INT(st.frames_rendered, 2);
    ASSERT_GT(st.gl_draws, draws);
    /* Skipping: neutral (no active shapes) does no blend pass; no_sss does
     * no SSS pass. */
    uint64_t blends = st.blend_passes, sss = st.sss_passes;
    v.no_sss = 1;
    render(r, s, NULL, &v, b);
    rnd_renderer_stats(r, &st);
    ASSERT_EQ_INT(st.blend_passes, blends);
    ASSERT_EQ_INT(st.sss_passes, sss);
    /* Forgetting the subject drops its cached frames. */
    rnd_renderer_forget_subject(r, s);
    v.no_sss = 0;
    render(r, s, &sa, &v, b);
    rnd_renderer_stats(r, &st);
    ASSERT_EQ_INT(st.frames_rendered, 4);
    free(a);
    free(b);
    rnd_renderer_destroy(r);
    rig_subject_free(s);
}

static void test_async_readback(void)
{
    rig_subject *s = make_subject();
    rnd_renderer *r = make_renderer(0);
    rnd_view v = { .width = 128, .height = 96 };
    size_t n = 128 * 96 * 3;
    uint8_t *a = malloc(n), *b = malloc(n), *sa = malloc(n), *sb = malloc(n);
    rig_state x = state1("anger", 0.9f, 1.2f), y = state1("happiness", 1.0f, 1);
    const rig_state *px = &x, *py = &y;
    char err[512] = "";
    render(r, s, &x, &v, sa);
    render(r, s, &y, &v, sb);
    int t1 = rnd_render_start(r, s, &px, 1, &v, err, sizeof err);
    ASSERT_GT(t1, 0);
    int t2 = rnd_render_start(r, s, &py, 1, &v, err, sizeof err);
    ASSERT_GT(t2, 0);
    ASSERT_NE_INT(t1, t2);
    ASSERT_OK(rnd_render_finish(r, t1, a, err, sizeof err));
    ASSERT_OK(rnd_render_finish(r, t2, b, err, sizeof err));
    ASSERT_EQ_INT(memcmp(a, sa, n), 0);
    ASSERT_EQ_INT(memcmp(b, sb, n), 0);
    ASSERT(rnd_render_finish(r, t1, a, err, sizeof err) < 0); /* already finished */
    /* The ring is bounded. */
    int t[RND_MAX_INFLIGHT];
    for (int i = 0; i < RND_MAX_INFLIGHT; i++) ASSERT_GT(t[i] = rnd_render_start(r, s, &px, 1, &v, err, sizeof err), 0);
    ASSERT(rnd_render_start(r, s, &px, 1, &v, err, sizeof err) < 0);
    for (int i = 0; i < RND_MAX_INFLIGHT; i++) ASSERT_OK(rnd_render_finish(r, t[i], NULL, err, sizeof err));
    free(a);
    free(b);
    free(sa);
    free(sb);
    rnd_renderer_destroy(r);
    rig_subject_free(s);
}

static void test_gpu_blend_matches_cpu(void)
{
    rig_subject *s = make_subject();
    rnd_renderer *r = make_renderer(0);
    face_mesh *m = load_mesh();
    rnd_view v = { .width = 64, .height = 64 };
    uint8_t *rgb = malloc(64 * 64 * 3);
    rig_state st;
    rig_state_init(&st);
    rig_state_set(&st, "anger", 0.7f, NULL);
    rig_state_set(&st, "happiness", 0.6f, NULL);
    render(r, s, &st, &v, rgb);
    int nv = 0;
    char err[512] = "";
    ASSERT_OK(rnd_read_positions(r, 0, NULL, &nv, err, sizeof err));
    ASSERT_EQ_INT(nv, (int)(m->prim[0].nverts + m->prim[1].nverts));
    float *gpu = malloc((size_t)nv * 3 * sizeof(float));
    ASSERT_OK(rnd_read_positions(r, 0, gpu, &nv, err, sizeof err));
    float *w = calloc((size_t)m->nshapes, sizeof *w);
    ASSERT_GT(face_expressions_weights(face_expressions_default(), m, &st, w, m->nshapes, err, sizeof err), 4);
    float *p0 = malloc(m->prim[0].nverts * 3 * sizeof(float)), *p1 = malloc(m->prim[1].nverts * 3 * sizeof(float));
    float *const pos[2] = { p0, p1 };
    float *const nrm[2] = { NULL, NULL };
    ASSERT_OK(face_mesh_blend_cpu(m, w, m->nshapes, pos, nrm, err, sizeof err));
    double dmax = 0, moved = 0;
    for (uint32_t i = 0; i < m->prim[0].nverts * 3; i++) {
        dmax = fmax(dmax, fabs(gpu[i] - p0[i]));
        moved = fmax(moved, fabs(p0[i] - m->prim[0].positions[i]));
    }
    for (uint32_t i = 0; i < m->prim[1].nverts * 3; i++)
        dmax = fmax(dmax, fabs(gpu[m->prim[0].nverts * 3 + i] - p1[i]));
    ASSERT_LT(dmax, 1e-6);
    ASSERT_GT(moved, 1e-3); /* a millimetre at least: the blend did something */
    free(p0);
    free(p1);
    free(w);
    free(gpu);
    free(rgb);
    face_mesh_free(m);
    rnd_renderer_destroy(r);
    rig_subject_free(s);
}

static void test_five_heads(void)
{
    rig_subject *s = make_subject();
    rnd_renderer *r = make_renderer(0);
    rnd_view v = { .width = 400, .height = 120 };
    uint8_t *rgb = malloc(400 * 120 * 3);
    rig_state fig[5];
    face_figure1_states(s, fig); /* the subject lacks sadness and disgust: left out */
    ASSERT_EQ_INT(fig[0].n, 1);
    ASSERT_NEAR(fig[1].global_scale, 1.27, 1e-6);
    ASSERT_NEAR(fig[3].global_scale, 0.81, 1e-6);
    const rig_state *st[5] = { &fig[0], &fig[1], &fig[2], &fig[3], &fig[4] };
    char err[512] = "";
    ASSERT_OK(rnd_render_heads(r, s, st, 5, &v, rgb, err, sizeof err));
    /* Five blobs: count runs of skin columns along the row at eye height. */
    int runs = 0, in = 0;
    for (int x = 0; x < 400; x++) {
        int skin = 0;
        for (int y = 0; y < 120; y++) skin |= !is_bg(rgb + 3 * (y * 400 + x));
        if (skin && !in) runs++;
        in = skin;
    }
    ASSERT_EQ_INT(runs, 5);
    free(rgb);
    rnd_renderer_destroy(r);
    rig_subject_free(s);
}

static void test_expressions_json(void)
{
    char path[600];
    snprintf(path, sizeof path, "%s/expr.json", test_tmpdir());
    FILE *f = fopen(path, "w");
    fputs("{ \"anger\": { \"browDown_L\": 1.0, \"jawOpen\": 0.25 }, \"exercise\": {} }", f);
    fclose(f);
    face_expressions ex;
    char err[512] = "";
    ASSERT_OK(face_expressions_load(path, &ex, err, sizeof err));
    ASSERT_EQ_INT(ex.nstates, 2);
    face_mesh *m = load_mesh();
    float *w = calloc((size_t)m->nshapes, sizeof *w);
    rig_state st = state1("anger", 0.5f, 1);
    ASSERT_EQ_INT(face_expressions_weights(&ex, m, &st, w, m->nshapes, err, sizeof err), 2);
    ASSERT_NEAR(w[face_mesh_find_shape(m, "jawOpen")], 0.125, 1e-6);
    /* Errors name the file and the field. */
    f = fopen(path, "w");
    fputs("{ \"anger\": { \"browDown_L\": 3 } }", f);
    fclose(f);
    ASSERT(face_expressions_load(path, &ex, err, sizeof err) < 0);
    ASSERT_STR_CONTAINS(err, "browDown_L");
    ASSERT_STR_CONTAINS(err, "expr.json");
    f = fopen(path, "w");
    fputs("{ \"anger\": { \"noSuchShape\": 0.5 } }", f);
    fclose(f);
    ASSERT_OK(face_expressions_load(path, &ex, err, sizeof err));
    ASSERT(face_expressions_weights(&ex, m, &st, w, m->nshapes, err, sizeof err) < 0);
    ASSERT_STR_CONTAINS(err, "noSuchShape");
    /* A renderer with that table refuses it at the first face frame. */
    rnd_options o = { .quiet = 1, .expressions_path = path };
    rnd_renderer *r = NULL;
    ASSERT_OK(rnd_renderer_create(&o, &r, err, sizeof err));
    rig_subject *s = make_subject();
    uint8_t px[3 * 16 * 16];
    rnd_view v = { .width = 16, .height = 16 };
    ASSERT(rnd_render(r, s, NULL, &v, px, err, sizeof err) < 0);
    ASSERT_STR_CONTAINS(err, "noSuchShape");
    rnd_renderer_destroy(r);
    rig_subject_free(s);
    f = fopen(path, "w");
    fputs("[1, 2]", f);
    fclose(f);
    ASSERT(face_expressions_load(path, &ex, err, sizeof err) < 0);
    free(w);
    face_mesh_free(m);
}

static void test_bad_views_refused(void)
{
    rig_subject *s = make_subject();
    rnd_renderer *r = make_renderer(0);
    uint8_t px[3];
    char err[512] = "";
    rnd_view v = { .width = RND_MAX_SIDE + 1, .height = 10 };
    ASSERT(rnd_render(r, s, NULL, &v, px, err, sizeof err) < 0);
    ASSERT_STR_CONTAINS(err, "exceeds");
    rnd_view v2 = { .width = 8, .height = 8, .pitch_deg = 120 };
    ASSERT(rnd_render(r, s, NULL, &v2, px, err, sizeof err) < 0);
    rnd_view v3 = { .width = 8, .height = 8, .heads = RND_MAX_HEADS + 1 };
    ASSERT(rnd_render(r, s, NULL, &v3, px, err, sizeof err) < 0);
    rnd_stats st;
    rnd_renderer_stats(r, &st);
    ASSERT_EQ_INT(st.gl_draws, 0);
    rnd_renderer_destroy(r);
    rig_subject_free(s);
}

static const test_case cases[] = {
    TEST(test_head_covers_expected_region),
    TEST(test_anger_redder_fear_paler),
    TEST(test_rig_per_vertex_matches_per_fragment),
    TEST(test_geometry_and_colour_on_one_rig),
    TEST(test_sss_changes_diffuse_only),
    TEST(test_same_state_same_image),
    TEST(test_no_subscriber_no_gl_work),
    TEST(test_async_readback),
    TEST(test_gpu_blend_matches_cpu),
    TEST(test_five_heads),
    TEST(test_expressions_json),
    TEST(test_bad_views_refused),
    { 0 },
};

int main(int argc, char **argv) { return test_main(cases, argc, argv); }
