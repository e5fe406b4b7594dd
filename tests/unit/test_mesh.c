/* The face mesh loader: counts and values from data/face/LAYOUT.md, clear
 * errors for broken input, the CPU blend reference and the UV rasteriser. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "face.h"
#include "test.h"

static face_mesh *load_default(void)
{
    char path[1024], err[1024];
    test_source_path("data/face/ict_face.gltf", path, sizeof path);
    face_mesh *m = NULL;
    int rc = face_mesh_load(path, &m, err, sizeof err);
    if (rc < 0) test_fail_at(__FILE__, __LINE__, "face_mesh_load(%s): %d %s", path, rc, err);
    ASSERT(m != NULL);
    return m;
}

static void test_counts(void)
{
    face_mesh *m = load_default();
    ASSERT_EQ_INT(m->prim[FACE_MESH_FACE].nverts, 9547);
    ASSERT_EQ_INT(m->prim[FACE_MESH_FACE].ntris, 18460);
    ASSERT_EQ_INT(m->prim[FACE_MESH_HEAD_NECK].nverts, 2110);
    ASSERT_EQ_INT(m->prim[FACE_MESH_HEAD_NECK].ntris, 3828);
    ASSERT_STR_EQ(m->prim[0].region, "face");
    ASSERT_STR_EQ(m->prim[1].region, "head_neck");
    ASSERT_EQ_INT(m->nshapes, 55);
    ASSERT_STR_EQ(m->shape_names[0], "browDown_L");
    ASSERT_STR_EQ(m->shape_names[54], "cheekRaiser_R");
    ASSERT_EQ_INT(m->nlandmarks, 68);
    ASSERT_EQ_INT(m->landmarks[0], 1225);
    ASSERT_EQ_INT(m->narrow_face_first, 0);
    ASSERT_EQ_INT(m->narrow_face_last, 6705);
    ASSERT_EQ_INT(m->narkit, 52);
    /* ICT vertices 0..11247 (LAYOUT.md). */
    ASSERT_EQ_INT(m->nict, 11248);
    /* Vertex order: glTF vertex i is ICT vertex i below 9409 in the face. */
    for (uint32_t i = 0; i < 9409; i++) ASSERT_EQ_INT(m->prim[0].ict_vertex[i], i);
    ASSERT_EQ_INT(m->prim[1].ict_vertex[0], 6719);
    ASSERT_EQ_INT(m->prim[1].ict_vertex[2042], 11247);
    /* Bounding box of LAYOUT.md. */
    ASSERT_NEAR(m->bbox_min[0], -0.1242, 1e-4);
    ASSERT_NEAR(m->bbox_max[0], 0.1242, 1e-4);
    ASSERT_NEAR(m->bbox_min[1], -0.1931, 1e-4);
    ASSERT_NEAR(m->bbox_max[1], 0.1450, 1e-4);
    ASSERT_NEAR(m->bbox_min[2], -0.0923, 1e-4);
    ASSERT_NEAR(m->bbox_max[2], 0.1309, 1e-4);
    /* Index ranges and UVs (the loader checked; check the result too). */
    for (int p = 0; p < FACE_MESH_PRIMS; p++) {
        for (uint32_t k = 0; k < 3 * m->prim[p].ntris; k++) ASSERT(m->prim[p].indices[k] < m->prim[p].nverts);
        for (uint32_t k = 0; k < 2 * m->prim[p].nverts; k++)
            ASSERT(m->prim[p].uvs[k] >= 0.0f && m->prim[p].uvs[k] <= 1.0f);
    }
    /* glTF's top-left UV origin is kept (assimp would flip it): vertex 0 of
     * the face has v = 0.489724 in the file. */
    ASSERT_NEAR(m->prim[0].uvs[1], 0.489724, 1e-6);
    face_mesh_free(m);
}

static void test_arkit_map(void)
{
    face_mesh *m = load_default();
    int found = 0;
    for (int i = 0; i < m->narkit; i++) {
        if (!strcmp(m->arkit[i].name, "browInnerUp")) {
            ASSERT_EQ_INT(m->arkit[i].nshapes, 2);
            ASSERT_STR_EQ(m->shape_names[m->arkit[i].shape[0]], "browInnerUp_L");
            ASSERT_STR_EQ(m->shape_names[m->arkit[i].shape[1]], "browInnerUp_R");
            found |= 1;
        }
        if (!strcmp(m->arkit[i].name, "tongueOut")) {
            ASSERT_EQ_INT(m->arkit[i].nshapes, 0);
            found |= 2;
        }
    }
    ASSERT_EQ_INT(found, 3);
    face_mesh_free(m);
}

static void test_shapes(void)
{
    face_mesh *m = load_default();
    int jaw = face_mesh_find_shape(m, "jawOpen");
    ASSERT_EQ_INT(jaw, 26);
    ASSERT_EQ_INT(face_mesh_find_shape(m, "nope"), RIG_ENOTFOUND);
    const face_mesh_sparse *s0 = &m->prim[0].shapes[jaw], *s1 = &m->prim[1].shapes[jaw];
    /* Sparse counts of LAYOUT.md's table. */
    ASSERT_EQ_INT(s0->count, 8847);
    ASSERT_EQ_INT(s1->count, 905);
    ASSERT_EQ_INT(m->prim[0].shapes[0].count, 3327);
    ASSERT_EQ_INT(m->prim[1].shapes[54].count, 167);
    float mx = s0->max_abs > s1->max_abs ? s0->max_abs : s1->max_abs;
    ASSERT_NEAR(mx, 0.041987, 1e-5);
    for (int p = 0; p < FACE_MESH_PRIMS; p++)
        for (int t = 0; t < m->nshapes; t++) {
            const face_mesh_sparse *s = &m->prim[p].shapes[t];
            for (uint32_t k = 0; k < s->count; k++) {
                ASSERT(s->index[k] < m->prim[p].nverts);
                if (k) ASSERT(s->index[k] > s->index[k - 1]);
                ASSERT(isfinite(s->delta[3 * k]) && isfinite(s->delta[3 * k + 1]) &&
                       isfinite(s->delta[3 * k + 2]));
            }
            /* No ICT expression moves the skin by more than 10 cm. */
            ASSERT_LT(s->max_abs, 0.1);
        }
    face_mesh_free(m);
}

static void test_bad_path(void)
{
    char err[1024];
    face_mesh *m = (face_mesh *)1;
    int rc = face_mesh_load("/nonexistent/face.gltf", &m, err, sizeof err);
    ASSERT_EQ_INT(rc, RIG_EIO);
    ASSERT(m == NULL);
    ASSERT_STR_CONTAINS(err, "/nonexistent/face.gltf");
    ASSERT_STR_CONTAINS(err, "cannot open");
}

/* Writes `text` as DIR/name.gltf with the real .bin buffers linked beside it. */
static const char *write_variant(const char *name, const char *text)
{
    static char path[1024];
    const char *dir = test_tmpdir();
    const char *bins[] = { "ict_face_mesh.bin", "ict_face_morphs_0.bin", "ict_face_morphs_1.bin",
                           "ict_face_morphs_2.bin" };
    for (int i = 0; i < 4; i++) {
        char src[1024], dst[1024], rel[256];
        snprintf(rel, sizeof rel, "data/face/%s", bins[i]);
        test_source_path(rel, src, sizeof src);
        snprintf(dst, sizeof dst, "%s/%s", dir, bins[i]);
        if (access(dst, F_OK) != 0) ASSERT_EQ_INT(symlink(src, dst), 0);
    }
    snprintf(path, sizeof path, "%s/%s.gltf", dir, name);
    FILE *f = fopen(path, "wb");
    ASSERT(f != NULL);
    ASSERT_EQ_INT(fwrite(text, 1, strlen(text), f), strlen(text));
    fclose(f);
    return path;
}

static char *read_gltf_text(void)
{
    char path[1024];
    test_source_path("data/face/ict_face.gltf", path, sizeof path);
    FILE *f = fopen(path, "rb");
    ASSERT(f != NULL);
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    char *s = malloc((size_t)n + 1);
    ASSERT(s != NULL);
    ASSERT_EQ_INT(fread(s, 1, (size_t)n, f), n);
    s[n] = 0;
    fclose(f);
    return s;
}

/* Replaces the first occurrence of `from` by `to` (returns a new string). */
static char *replace_once(const char *s, const char *from, const char *to)
{
    const char *at = strstr(s, from);
    if (!at) test_fail_at(__FILE__, __LINE__, "\"%s\" not in the glTF", from);
    size_t n = strlen(s) - strlen(from) + strlen(to);
    char *r = malloc(n + 1);
    ASSERT(r != NULL);
    size_t pre = (size_t)(at - s);
    memcpy(r, s, pre);
    strcpy(r + pre, to);
    strcat(r, at + strlen(from));
    return r;
}

static void expect_error(const char *path, int code, const char *needle)
{
    char err[1024];
    face_mesh *m = NULL;
    int rc = face_mesh_load(path, &m, err, sizeof err);
    if (rc >= 0) test_fail_at(__FILE__, __LINE__, "%s loaded; expected an error with \"%s\"", path, needle);
    ASSERT(m == NULL);
    if (code) ASSERT_EQ_INT(rc, code);
    ASSERT_STR_CONTAINS(err, path);
    ASSERT_STR_CONTAINS(err, needle);
}

static void test_corrupt_json(void)
{
    char *text = read_gltf_text();
    /* Truncated in the middle. */
    text[strlen(text) / 2] = 0;
    expect_error(write_variant("truncated", text), RIG_EFORMAT, "invalid JSON");
    free(text);
    expect_error(write_variant("empty", ""), RIG_EFORMAT, "invalid JSON");
    expect_error(write_variant("array", "[1, 2]"), RIG_EFORMAT, "not an object");
}

static void test_corrupt_fields(void)
{
    char *text = read_gltf_text();
    /* A landmark past the face primitive's vertices. */
    char *a = replace_once(text, "\"ict_landmarks_multipie68\": [\n     1225,",
                           "\"ict_landmarks_multipie68\": [\n     99999,");
    expect_error(write_variant("landmark", a), RIG_ERANGE, "ict_landmarks_multipie68[0]");
    free(a);
    /* An ARKit entry naming a target that does not exist. */
    a = replace_once(text, "\"browDownLeft\": [\n      \"browDown_L\"",
                     "\"browDownLeft\": [\n      \"browDown_X\"");
    expect_error(write_variant("arkit", a), RIG_EFORMAT, "browDown_X");
    free(a);
    /* A buffer that is not there. */
    a = replace_once(text, "ict_face_mesh.bin", "missing_mesh.bin");
    expect_error(write_variant("buffer", a), 0, "missing_mesh.bin");
    free(a);
    /* targetNames of the wrong type. */
    a = replace_once(text, "\"targetNames\"", "\"targetNames\": 3, \"x\"");
    expect_error(write_variant("names", a), RIG_EFORMAT, "targetNames");
    free(a);
    free(text);
}

static void test_default_path(void)
{
    unsetenv("BLUSH_DATA_DIR");
    ASSERT_STR_CONTAINS(face_mesh_default_path(), "/data/face/ict_face.gltf");
    ASSERT_EQ_INT(access(face_mesh_default_path(), R_OK), 0);
    setenv("BLUSH_DATA_DIR", "/opt/blush/data", 1);
    ASSERT_STR_EQ(face_mesh_default_path(), "/opt/blush/data/face/ict_face.gltf");
    unsetenv("BLUSH_DATA_DIR");
}

typedef struct blendbuf {
    float *pos[FACE_MESH_PRIMS], *nrm[FACE_MESH_PRIMS];
} blendbuf;

static void bb_alloc(const face_mesh *m, blendbuf *b)
{
    for (int p = 0; p < FACE_MESH_PRIMS; p++) {
        b->pos[p] = malloc(sizeof(float) * 3 * m->prim[p].nverts);
        b->nrm[p] = malloc(sizeof(float) * 3 * m->prim[p].nverts);
        ASSERT(b->pos[p] && b->nrm[p]);
    }
}

static void bb_free(blendbuf *b)
{
    for (int p = 0; p < FACE_MESH_PRIMS; p++) {
        free(b->pos[p]);
        free(b->nrm[p]);
    }
}

static void test_blend_zero_is_base(void)
{
    face_mesh *m = load_default();
    blendbuf b;
    bb_alloc(m, &b);
    float w[55] = { 0 };
    char err[256];
    ASSERT_OK(face_mesh_blend_cpu(m, w, 55, b.pos, b.nrm, err, sizeof err));
    double worst = 0;
    for (int p = 0; p < FACE_MESH_PRIMS; p++) {
        ASSERT_EQ_INT(memcmp(b.pos[p], m->prim[p].positions, sizeof(float) * 3 * m->prim[p].nverts), 0);
        /* The file's normals were computed the same way (area-weighted on
         * the welded surface), so recomputed ones agree closely. */
        for (uint32_t i = 0; i < m->prim[p].nverts; i++) {
            const float *a = b.nrm[p] + 3 * i, *c = m->prim[p].normals + 3 * i;
            double dot = a[0] * c[0] + a[1] * c[1] + a[2] * c[2];
            if (1.0 - dot > worst) worst = 1.0 - dot;
        }
    }
    ASSERT_LT(worst, 1e-4);
    /* Argument checks. */
    ASSERT_EQ_INT(face_mesh_blend_cpu(m, w, 54, b.pos, NULL, err, sizeof err), RIG_EINVAL);
    w[3] = NAN;
    ASSERT_EQ_INT(face_mesh_blend_cpu(m, w, 55, b.pos, NULL, err, sizeof err), RIG_ERANGE);
    ASSERT_STR_CONTAINS(err, "browInnerUp_R");
    bb_free(&b);
    face_mesh_free(m);
}

static void test_blend_linear(void)
{
    face_mesh *m = load_default();
    blendbuf a, b, c;
    bb_alloc(m, &a);
    bb_alloc(m, &b);
    bb_alloc(m, &c);
    float wa[55] = { 0 }, wb[55] = { 0 }, wc[55] = { 0 };
    int jaw = face_mesh_find_shape(m, "jawOpen"), sl = face_mesh_find_shape(m, "mouthSmile_L");
    int br = face_mesh_find_shape(m, "browInnerUp_R");
    wa[jaw] = 0.6f;
    wa[sl] = 0.3f;
    wb[br] = 1.0f;
    wb[jaw] = 0.2f;
    for (int t = 0; t < 55; t++) wc[t] = 0.5f * wa[t] + 2.0f * wb[t];
    char err[256];
    ASSERT_OK(face_mesh_blend_cpu(m, wa, 55, a.pos, a.nrm, err, sizeof err));
    ASSERT_OK(face_mesh_blend_cpu(m, wb, 55, b.pos, NULL, err, sizeof err));
    ASSERT_OK(face_mesh_blend_cpu(m, wc, 55, c.pos, NULL, err, sizeof err));
    double worst = 0, moved = 0;
    for (int p = 0; p < FACE_MESH_PRIMS; p++)
        for (uint32_t k = 0; k < 3 * m->prim[p].nverts; k++) {
            double base = m->prim[p].positions[k];
            double da = a.pos[p][k] - base, db = b.pos[p][k] - base, dc = c.pos[p][k] - base;
            double e = fabs(dc - (0.5 * da + 2.0 * db));
            if (e > worst) worst = e;
            if (fabs(da) > moved) moved = fabs(da);
        }
    ASSERT_LT(worst, 1e-6);
    /* jawOpen at 0.6 moves the chin by centimetres: the test is not vacuous. */
    ASSERT_GT(moved, 0.02);
    /* Full jawOpen: the sparse delta applied at one listed vertex. */
    float w1[55] = { 0 };
    w1[jaw] = 1.0f;
    ASSERT_OK(face_mesh_blend_cpu(m, w1, 55, a.pos, a.nrm, err, sizeof err));
    const face_mesh_sparse *s = &m->prim[0].shapes[jaw];
    uint32_t v = s->index[s->count / 2];
    for (int k = 0; k < 3; k++)
        ASSERT_NEAR(a.pos[0][3 * v + k], m->prim[0].positions[3 * v + k] + s->delta[3 * (s->count / 2) + k], 1e-7);
    /* Normals stay unit length. */
    for (int p = 0; p < FACE_MESH_PRIMS; p++)
        for (uint32_t i = 0; i < m->prim[p].nverts; i++) {
            const float *n = a.nrm[p] + 3 * i;
            ASSERT_NEAR(n[0] * n[0] + n[1] * n[1] + n[2] * n[2], 1.0, 1e-5);
        }
    bb_free(&a);
    bb_free(&b);
    bb_free(&c);
    face_mesh_free(m);
}

static void test_rasterize_uv(void)
{
    face_mesh *m = load_default();
    const int W = 256, H = 256;
    float *pos = malloc(sizeof(float) * 3 * W * H), *nrm = malloc(sizeof(float) * 3 * W * H);
    uint8_t *mask = malloc((size_t)W * H);
    ASSERT(pos && nrm && mask);
    int n = face_mesh_rasterize_uv(m, FACE_MESH_FACE, W, H, pos, nrm, mask);
    ASSERT_GT(n, 0);
    /* The face charts fill a good part of their tile, not all of it. */
    ASSERT_GT(n, W * H / 4);
    ASSERT_LT(n, W * H);
    int counted = 0;
    for (int i = 0; i < W * H; i++) {
        counted += mask[i];
        if (!mask[i]) {
            ASSERT(pos[3 * i] == 0.0f && nrm[3 * i + 2] == 0.0f);
            continue;
        }
        for (int k = 0; k < 3; k++) {
            ASSERT_GE(pos[3 * i + k], m->bbox_min[k] - 1e-6);
            ASSERT_LE(pos[3 * i + k], m->bbox_max[k] + 1e-6);
        }
        ASSERT_NEAR(nrm[3 * i] * nrm[3 * i] + nrm[3 * i + 1] * nrm[3 * i + 1] + nrm[3 * i + 2] * nrm[3 * i + 2],
                    1.0, 1e-4);
    }
    ASSERT_EQ_INT(counted, n);
    /* A vertex's own UV texel maps (nearly) to that vertex: the nose tip
     * landmark (Multi-PIE 31, index 30) lands within a texel's footprint. */
    uint32_t v = m->landmarks[30];
    float u = m->prim[0].uvs[2 * v], vv = m->prim[0].uvs[2 * v + 1];
    int x = (int)(u * W), y = (int)(vv * H);
    ASSERT(mask[y * W + x]);
    double d = 0;
    for (int k = 0; k < 3; k++) {
        double e = pos[3 * (y * W + x) + k] - m->prim[0].positions[3 * v + k];
        d += e * e;
    }
    ASSERT_LT(sqrt(d), 0.005);
    /* Nose tip is the most forward part of the face (+Z). */
    ASSERT_GT(m->prim[0].positions[3 * v + 2], 0.11);
    /* NULL outputs are fine and give the same count. */
    ASSERT_EQ_INT(face_mesh_rasterize_uv(m, FACE_MESH_FACE, W, H, NULL, NULL, NULL), n);
    ASSERT_EQ_INT(face_mesh_rasterize_uv(m, 2, W, H, NULL, NULL, NULL), RIG_EINVAL);
    ASSERT_GT(face_mesh_rasterize_uv(m, FACE_MESH_HEAD_NECK, 64, 64, NULL, NULL, mask), 0);
    free(pos);
    free(nrm);
    free(mask);
    face_mesh_free(m);
}

static const test_case cases[] = {
    TEST(test_counts),         TEST(test_arkit_map),        TEST(test_shapes),
    TEST(test_bad_path),       TEST(test_corrupt_json),     TEST(test_corrupt_fields),
    TEST(test_default_path),   TEST(test_blend_zero_is_base), TEST(test_blend_linear),
    TEST(test_rasterize_uv),   { 0 },
};

int main(int argc, char **argv) { return test_main(cases, argc, argv); }
