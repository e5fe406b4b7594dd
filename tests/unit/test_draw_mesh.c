/* The mesh as the renderer draws it, on the CPU without EGL
 * (face/src/draw_mesh.c): cavity occlusion, specular regions and the back
 * of the head's fill on the real ICT mesh (data/face), and the arrays that
 * blushd's renderer uploads and the web viewer draws. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "face.h"
#include "test.h"

static face_mesh *g_mesh;
static face_parts *g_parts;

static const face_mesh *mesh(void)
{
    if (g_mesh) return g_mesh;
    char path[1024], err[1024];
    test_source_path("data/face/ict_face.gltf", path, sizeof path);
    if (face_mesh_load(path, &g_mesh, err, sizeof err) < 0) test_fail_at(__FILE__, __LINE__, "%s: %s", path, err);
    return g_mesh;
}

static const face_parts *parts(void)
{
    if (g_parts) return g_parts;
    char path[1024], err[1024];
    test_source_path("data/face/ict_eyes_mouth.gltf", path, sizeof path);
    if (face_parts_load(path, mesh(), &g_parts, err, sizeof err) < 0)
        test_fail_at(__FILE__, __LINE__, "%s: %s", path, err);
    return g_parts;
}

static const float *lm_pos(const face_mesh *m, int k) { return m->prim[0].positions + 3 * (size_t)m->landmarks[k]; }

static float dist(const float *a, const float *b)
{
    float dx = a[0] - b[0], dy = a[1] - b[1], dz = a[2] - b[2];
    return sqrtf(dx * dx + dy * dy + dz * dz);
}

static int cmp_u64(const void *a, const void *b)
{
    uint64_t x = *(const uint64_t *)a, y = *(const uint64_t *)b;
    return x < y ? -1 : x > y;
}

static void cavities(const face_mesh *m, float **od, float **os)
{
    size_t n = (size_t)m->prim[0].nverts + m->prim[1].nverts;
    *od = malloc(n * sizeof **od);
    *os = malloc(n * sizeof **os);
    ASSERT(*od && *os);
    ASSERT_OK(face_skin_cavities(m, *od, *os));
}

static void test_cavity_range(void)
{
    const face_mesh *m = mesh();
    size_t n = (size_t)m->prim[0].nverts + m->prim[1].nverts;
    float *od, *os;
    cavities(m, &od, &os);
    size_t open = 0, closed = 0;
    for (size_t i = 0; i < n; i++) {
        ASSERT(od[i] >= 0.6f && od[i] <= 1.0f);
        ASSERT(os[i] >= 0.0f && os[i] <= 1.0f);
        /* Both come from one cavity measure t: od = 1 - 0.4 t and os =
         * (1 - t) times the open-edge factor (at most 1). */
        ASSERT_LE(os[i], (od[i] - 0.6f) / 0.4f + 1e-5f);
        open += os[i] == 1.0f;
        closed += os[i] == 0.0f;
    }
    /* Most of the skin is flat or convex and far from an open edge. */
    ASSERT_GT(open, n / 2);
    ASSERT_GT(closed, 0);
    free(od);
    free(os);
}

static void test_cavity_known_vertices(void)
{
    const face_mesh *m = mesh();
    float *od, *os;
    cavities(m, &od, &os);
    /* Convex or flat and far from an edge: the nose tip, chin, brows and
     * the jaw line are not occluded at all. */
    const int clear[] = { 30, 8, 19, 24, 2, 14 };
    for (size_t k = 0; k < sizeof clear / sizeof clear[0]; k++) {
        uint32_t v = m->landmarks[clear[k]];
        ASSERT_EQ_INT(od[v] == 1.0f, 1);
        ASSERT_EQ_INT(os[v] == 1.0f, 1);
    }
    /* The eye corners and the inner lower lip lie on the skin's open
     * edges (lid margins, mouth): no specular there, full diffuse
     * occlusion. */
    const int edge[] = { 36, 39, 42, 45, 66 };
    for (size_t k = 0; k < sizeof edge / sizeof edge[0]; k++) {
        uint32_t v = m->landmarks[edge[k]];
        ASSERT_EQ_INT(os[v] == 0.0f, 1);
        ASSERT_NEAR(od[v], 0.6, 1e-6);
    }
    /* The nostrils' outer points (landmarks 31, 35) are inside the
     * nostril's curl: almost fully occluded. */
    ASSERT_LT(od[m->landmarks[31]], 0.61);
    ASSERT_LT(os[m->landmarks[31]], 0.01);
    ASSERT_LT(od[m->landmarks[35]], 0.61);
    ASSERT_LT(os[m->landmarks[35]], 0.01);
    /* Partly occluded vertices, as measured on the ICT mesh when the code
     * moved here from the renderer: the upper lid's middle (37), the inner
     * upper lip (62) and the nostrils' base (33). A change to the cavity
     * measure or its thresholds shows here. */
    const struct { int lm; float od, os; } part[] = { { 37, 0.789261f, 0.473152f },
                                                      { 62, 0.755437f, 0.388593f },
                                                      { 33, 0.635953f, 0.089882f } };
    for (size_t k = 0; k < sizeof part / sizeof part[0]; k++) {
        ASSERT_NEAR(od[m->landmarks[part[k].lm]], part[k].od, 1e-5);
        ASSERT_NEAR(os[m->landmarks[part[k].lm]], part[k].os, 1e-5);
    }
    /* And within 8 mm of each nostril point some vertex has none left. */
    for (int l = 31; l <= 35; l++) {
        float mn = 1.0f;
        for (uint32_t i = 0; i < m->prim[0].nverts; i++)
            if (dist(m->prim[0].positions + 3 * (size_t)i, lm_pos(m, l)) < 0.008f && os[i] < mn) mn = os[i];
        ASSERT_EQ_INT(mn == 0.0f, 1);
    }
    free(od);
    free(os);
}

/* Every skin vertex on an edge that only one triangle uses (counted on the
 * surface welded by ICT vertex, as a seam is no edge) gets no specular:
 * enumerated here independently of the code under test. */
static void test_cavity_open_edges(void)
{
    const face_mesh *m = mesh();
    float *od, *os;
    cavities(m, &od, &os);
    size_t T = (size_t)m->prim[0].ntris + m->prim[1].ntris, ne = 0;
    uint64_t *e = malloc(T * 3 * sizeof *e);
    ASSERT(e != NULL);
    for (int p = 0; p < 2; p++)
        for (uint32_t t = 0; t < m->prim[p].ntris; t++)
            for (int k = 0; k < 3; k++) {
                uint64_t a = m->prim[p].ict_vertex[m->prim[p].indices[3 * t + k]];
                uint64_t b = m->prim[p].ict_vertex[m->prim[p].indices[3 * t + (k + 1) % 3]];
                e[ne++] = a < b ? (a << 32) | b : (b << 32) | a;
            }
    qsort(e, ne, sizeof *e, cmp_u64);
    uint8_t *on_edge = calloc(m->nict, 1);
    ASSERT(on_edge != NULL);
    size_t nopen = 0;
    for (size_t i = 0; i < ne;) {
        size_t j = i;
        while (j < ne && e[j] == e[i]) j++;
        if (j - i == 1) {
            on_edge[e[i] >> 32] = 1;
            on_edge[(uint32_t)e[i]] = 1;
            nopen++;
        }
        i = j;
    }
    /* The bust's cut, the lids' margins, the mouth and the nostrils' inner
     * rims: hundreds of open edges. */
    ASSERT_GT(nopen, 200);
    size_t checked = 0;
    uint32_t nv0 = m->prim[0].nverts;
    for (int p = 0; p < 2; p++)
        for (uint32_t i = 0; i < m->prim[p].nverts; i++)
            if (on_edge[m->prim[p].ict_vertex[i]]) {
                ASSERT_EQ_INT(os[(p ? nv0 : 0) + i] == 0.0f, 1);
                checked++;
            }
    ASSERT_GT(checked, nopen / 2);
    free(on_edge);
    free(e);
    free(od);
    free(os);
}

static void test_spec_regions(void)
{
    const face_mesh *m = mesh();
    face_spec_region reg[FACE_SPEC_REGIONS_MAX];
    ASSERT_EQ_INT(face_spec_regions(m, reg), 8);
    /* The nose region sits 1 cm above the nose tip; the forehead 4.5 cm
     * above the brows' middle; the cheeks mirror each other. */
    ASSERT_NEAR(reg[0].c[0], lm_pos(m, 30)[0], 1e-6);
    ASSERT_NEAR(reg[0].c[1], lm_pos(m, 30)[1] + 0.01f, 1e-6);
    ASSERT_NEAR(reg[1].c[1], 0.5f * (lm_pos(m, 19)[1] + lm_pos(m, 24)[1]) + 0.045f, 1e-6);
    ASSERT_NEAR(reg[2].c[0], -reg[3].c[0], 1e-4);
    ASSERT_NEAR(reg[2].c[1], reg[3].c[1], 1e-4);
    ASSERT_NEAR(reg[6].c[0], -reg[7].c[0], 1e-3);
    ASSERT_NEAR(reg[0].m, 0.25, 1e-6);
    ASSERT_NEAR(reg[4].rho, 1.3, 1e-6);
    /* Every skin vertex: a blend of the regions and the background, so
     * within their extremes (m 0.22-0.40, rho 0.6-1.4). */
    for (int p = 0; p < 2; p++)
        for (uint32_t i = 0; i < m->prim[p].nverts; i++) {
            float rough, rho;
            face_spec_at(reg, 8, m->prim[p].positions + 3 * (size_t)i, &rough, &rho);
            ASSERT(rough >= 0.22f - 1e-6f && rough <= 0.40f + 1e-6f);
            ASSERT(rho >= 0.6f - 1e-6f && rho <= 1.4f + 1e-6f);
        }
}

/* The masks the regions make on the mesh: oily (intensity above plain
 * skin) and smooth (roughness under 0.30) on the nose and lips, rough and
 * dull on the cheeks, lids and the back of the head. */
static void test_spec_masks(void)
{
    const face_mesh *m = mesh();
    face_spec_region reg[FACE_SPEC_REGIONS_MAX];
    int n = face_spec_regions(m, reg);
    const int oily[] = { 30, 33, 51, 57, 62 }, dull[] = { 2, 14, 36, 37, 45 };
    for (size_t k = 0; k < 5; k++) {
        float rough, rho;
        face_spec_at(reg, n, lm_pos(m, oily[k]), &rough, &rho);
        ASSERT_GT(rho, 1.05);
        ASSERT_LT(rough, 0.30);
        face_spec_at(reg, n, lm_pos(m, dull[k]), &rough, &rho);
        ASSERT_LT(rho, 0.80);
        ASSERT_GT(rough, 0.36);
    }
    /* Landmark values as measured on this mesh (the nose tip, the cheek). */
    float rough, rho;
    face_spec_at(reg, n, lm_pos(m, 30), &rough, &rho);
    ASSERT_NEAR(rough, 0.2874, 1e-3);
    ASSERT_NEAR(rho, 1.1856, 1e-3);
    face_spec_at(reg, n, lm_pos(m, 2), &rough, &rho);
    ASSERT_NEAR(rough, 0.3814, 1e-3);
    ASSERT_NEAR(rho, 0.7230, 1e-3);
    /* The back of the head (its rearmost vertex) is the background alone. */
    const face_mesh_prim *h = &m->prim[FACE_MESH_HEAD_NECK];
    uint32_t back = 0;
    for (uint32_t i = 0; i < h->nverts; i++)
        if (h->positions[3 * i + 2] < h->positions[3 * back + 2]) back = i;
    face_spec_at(reg, n, h->positions + 3 * (size_t)back, &rough, &rho);
    ASSERT_NEAR(rough, 0.40, 1e-6);
    ASSERT_NEAR(rho, 0.60, 1e-6);
    /* The oily mask is symmetric: the left and right cheek points agree. */
    float r2, rho2;
    face_spec_at(reg, n, lm_pos(m, 2), &rough, &rho);
    face_spec_at(reg, n, lm_pos(m, 14), &r2, &rho2);
    ASSERT_NEAR(rough, r2, 1e-4);
    ASSERT_NEAR(rho, rho2, 1e-4);
    /* Without the 68 landmarks there are no regions: background only. */
    face_mesh bare = *m;
    bare.nlandmarks = 0;
    ASSERT_EQ_INT(face_spec_regions(&bare, reg), 0);
    face_spec_at(reg, 0, lm_pos(m, 30), &rough, &rho);
    ASSERT_NEAR(rough, 0.40, 1e-7);
    ASSERT_NEAR(rho, 0.60, 1e-7);
}

static void test_head_fill(void)
{
    const face_mesh *m = mesh();
    const face_mesh_prim *f = &m->prim[FACE_MESH_FACE], *h = &m->prim[FACE_MESH_HEAD_NECK];
    float *uv = malloc((size_t)h->nverts * 2 * sizeof *uv), *w = malloc((size_t)h->nverts * sizeof *w);
    int32_t *face_of = malloc(m->nict * sizeof *face_of);
    ASSERT(uv && w && face_of);
    ASSERT_OK(face_head_fill(m, uv, w));
    for (uint32_t c = 0; c < m->nict; c++) face_of[c] = -1;
    for (uint32_t i = 0; i < f->nverts; i++)
        if (face_of[f->ict_vertex[i]] < 0) face_of[f->ict_vertex[i]] = (int32_t)i;
    /* The boundary: face vertices that the head_neck shares. */
    uint8_t *shared = calloc(m->nict, 1);
    ASSERT(shared != NULL);
    for (uint32_t i = 0; i < h->nverts; i++)
        if (face_of[h->ict_vertex[i]] >= 0) shared[h->ict_vertex[i]] = 1;
    size_t on_boundary = 0, full = 0;
    for (uint32_t i = 0; i < h->nverts; i++) {
        ASSERT(w[i] >= 0.0f && w[i] <= 1.0f);
        ASSERT(uv[2 * i] >= 0.0f && uv[2 * i] <= 1.0f && uv[2 * i + 1] >= 0.0f && uv[2 * i + 1] <= 1.0f);
        int32_t at = face_of[h->ict_vertex[i]];
        if (at >= 0) {
            /* On the seam: the face's own UV there, no fill. */
            ASSERT_EQ_INT(w[i] == 0.0f, 1);
            ASSERT_EQ_INT(uv[2 * i] == f->uvs[2 * at] && uv[2 * i + 1] == f->uvs[2 * at + 1], 1);
            on_boundary++;
            continue;
        }
        /* Elsewhere a smoothstep of the distance to the nearest boundary
         * vertex over 5 cm. */
        float best = INFINITY;
        for (uint32_t k = 0; k < f->nverts; k++)
            if (shared[f->ict_vertex[k]] && face_of[f->ict_vertex[k]] == (int32_t)k) {
                float d = dist(h->positions + 3 * (size_t)i, f->positions + 3 * (size_t)k);
                if (d < best) best = d;
            }
        float t = best / 0.05f;
        t = t > 1.0f ? 1.0f : t;
        ASSERT_NEAR(w[i], t * t * (3.0f - 2.0f * t), 1e-5);
        full += w[i] == 1.0f;
    }
    /* The ICT bust: 211 head_neck vertices on the seam, and the back of
     * the head (a quarter of it) fully filled. */
    ASSERT_EQ_INT(on_boundary, 211);
    ASSERT_GT(full, h->nverts / 5);
    free(shared);
    free(face_of);
    free(uv);
    free(w);
}

static void test_draw_mesh_arrays(void)
{
    const face_mesh *m = mesh();
    const face_parts *pt = parts();
    char err[512];
    face_draw_mesh d;
    ASSERT_OK(face_draw_mesh_build(m, pt, &d, err, sizeof err));
    uint32_t nv0 = m->prim[0].nverts, nv1 = m->prim[1].nverts;
    ASSERT_EQ_INT(d.nskin, nv0 + nv1);
    ASSERT_EQ_INT(d.nidx_skin, 3 * (m->prim[0].ntris + m->prim[1].ntris));
    ASSERT_EQ_INT(d.nidx, 3 * d.ntris);
    ASSERT_EQ_INT(d.nshapes, m->nshapes);
    /* Every corner belongs to a welded vertex: one adjacency entry each. */
    ASSERT_EQ_INT(d.nadj, 3 * d.ntris);
    int count[FACE_DRAW_CODES] = { 0 };
    for (size_t i = 0; i < d.nverts; i++) {
        float c = d.attr[FACE_DRAW_ATTR * i + 4];
        ASSERT(c >= 0.0f && c < FACE_DRAW_CODES && c == floorf(c));
        count[(int)c]++;
        ASSERT_EQ_INT(d.base[4 * i + 3] == 1.0f, 1);
    }
    ASSERT_EQ_INT(count[0], nv1);
    ASSERT_EQ_INT(count[1], nv0);
    ASSERT_GT(count[7], 0); /* teeth */
    ASSERT_GT(count[8], 0); /* the two eyeballs, alike */
    ASSERT_EQ_INT(count[8], count[9]);
    ASSERT_EQ_INT(count[10], 0);
    /* The skin's attributes are the per-vertex preparations above. */
    float *od, *os, *fuv = malloc((size_t)nv1 * 2 * sizeof *fuv), *fw = malloc((size_t)nv1 * sizeof *fw);
    ASSERT(fuv && fw);
    cavities(m, &od, &os);
    ASSERT_OK(face_head_fill(m, fuv, fw));
    face_spec_region reg[FACE_SPEC_REGIONS_MAX];
    int nreg = face_spec_regions(m, reg);
    for (uint32_t i = 0; i < nv0 + nv1; i++) {
        int p = i < nv0 ? 0 : 1;
        uint32_t j = p ? i - nv0 : i;
        const float *pos = m->prim[p].positions + 3 * (size_t)j, *a = d.attr + FACE_DRAW_ATTR * (size_t)i;
        ASSERT_EQ_INT(memcmp(d.base + 4 * (size_t)i, pos, 3 * sizeof(float)), 0);
        float rough, rho;
        face_spec_at(reg, nreg, pos, &rough, &rho);
        ASSERT_EQ_INT(a[2] == rough && a[3] == rho && a[6] == od[i] && a[7] == os[i], 1);
        if (p == 0)
            ASSERT_EQ_INT(a[0] == m->prim[0].uvs[2 * j] && a[1] == m->prim[0].uvs[2 * j + 1] && a[5] == 0.0f, 1);
        else
            ASSERT_EQ_INT(a[0] == fuv[2 * j] && a[1] == fuv[2 * j + 1] && a[5] == fw[j], 1);
    }
    /* The parts: their material's roughness, and shade that deepens into
     * the mouth (teeth 0.05-0.65), the eyeballs a little under the lids. */
    for (size_t i = (size_t)d.nskin; i < d.nverts; i++) {
        const float *a = d.attr + FACE_DRAW_ATTR * i;
        int c = (int)a[4];
        ASSERT_EQ_INT(a[2] == face_draw_materials[c].m && a[3] == face_draw_materials[c].rho, 1);
        ASSERT_EQ_INT(a[6] == a[7], 1);
        if (c == 7) ASSERT(a[6] >= 0.05f && a[6] <= 0.65f);
        if (c == 8 || c == 9) ASSERT_NEAR(a[6], 0.85, 1e-6);
        if (c == 3) ASSERT_NEAR(a[6], 0.5, 1e-6);
    }
    /* Two eyes, one on each side, the iris wider than the pupil. */
    ASSERT_LT(d.eye_c[0][0] * d.eye_c[1][0], 0.0);
    ASSERT(d.eye_c[0][3] > 0.0f && d.eye_c[0][3] < 1.0f);
    ASSERT_GT(d.eye_g[0][3], d.eye_c[0][3]);
    /* A shape's sparse deltas land at its dense slot; the rest are zero. */
    int s = face_mesh_find_shape(m, "jawOpen");
    ASSERT_GE(s, 0);
    const face_mesh_sparse *sp = &m->prim[0].shapes[s];
    ASSERT_GT(sp->count, 0);
    for (uint32_t k = 0; k < sp->count; k++)
        ASSERT_EQ_INT(memcmp(d.deltas + 4 * ((size_t)s * d.nverts + sp->index[k]), sp->delta + 3 * (size_t)k,
                             3 * sizeof(float)), 0);
    /* Each skin vertex's adjacency lists triangles that touch its welded
     * (ICT) vertex. */
    for (uint32_t i = 0; i < nv0 + nv1; i += 7) {
        uint32_t ict = i < nv0 ? m->prim[0].ict_vertex[i] : m->prim[1].ict_vertex[i - nv0];
        int32_t first = d.adj_range[2 * i], n = d.adj_range[2 * i + 1];
        ASSERT_GT(n, 0);
        for (int32_t t = first; t < first + n; t++) {
            int touches = 0;
            for (int k = 0; k < 3; k++) {
                uint32_t v = (uint32_t)d.adj_tris[4 * t + k];
                if (v < (uint32_t)d.nskin)
                    touches |= (v < nv0 ? m->prim[0].ict_vertex[v] : m->prim[1].ict_vertex[v - nv0]) == ict;
            }
            ASSERT_EQ_INT(touches, 1);
        }
    }
    free(od);
    free(os);
    free(fuv);
    free(fw);
    face_draw_mesh_free(&d);
    ASSERT(d.base == NULL && d.nverts == 0);
    face_draw_mesh_free(NULL);
}

static void test_draw_mesh_skin_only(void)
{
    const face_mesh *m = mesh();
    char err[512];
    face_draw_mesh d;
    ASSERT_OK(face_draw_mesh_build(m, NULL, &d, err, sizeof err));
    ASSERT_EQ_INT(d.nverts, d.nskin);
    ASSERT_EQ_INT(d.nidx, d.nidx_skin);
    ASSERT_EQ_INT(d.eye_c[0][3] == 0.0f && d.eye_c[1][3] == 0.0f, 1);
    face_draw_mesh_free(&d);
    /* No mesh: an error that names the call, and a zeroed output. */
    memset(&d, 0xff, sizeof d);
    ASSERT_EQ_INT(face_draw_mesh_build(NULL, NULL, &d, err, sizeof err), RIG_EINVAL);
    ASSERT_STR_CONTAINS(err, "draw mesh");
    ASSERT(d.base == NULL && d.nverts == 0);
}

static const test_case cases[] = {
    TEST(test_cavity_range),     TEST(test_cavity_known_vertices), TEST(test_cavity_open_edges),
    TEST(test_spec_regions),     TEST(test_spec_masks),            TEST(test_head_fill),
    TEST(test_draw_mesh_arrays), TEST(test_draw_mesh_skin_only),   { 0 },
};

int main(int argc, char **argv)
{
    int rc = test_main(cases, argc, argv);
    face_parts_free(g_parts);
    face_mesh_free(g_mesh);
    return rc;
}
