/* The mesh as a renderer draws it, built on the CPU without GL: per-vertex
 * specular regions, cavity occlusion and the back of the head's fill, the
 * eyes' and mouth's materials, and the arrays blushd's renderer uploads and
 * hands to the web viewer (face_draw_mesh_build), so both draw the same
 * attributes. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "face_internal.h"

/* Spatially varying specular (after Weyrich et al. 2006's per-region
 * Torrance-Sparrow fits as d'Eon & Luebke 2007 use them): roughness m and
 * intensity ρs per face region, blended smoothly by distance to region
 * centres placed at the mesh's landmarks. The values are representative,
 * not measured for this mesh. Intensity is relative to the physical
 * Fresnel F0 = 0.028 (1 = plain skin). */
static void landmark(const face_mesh *m, int k, float out[3])
{
    const float *p = m->prim[FACE_MESH_FACE].positions;
    uint32_t v = m->landmarks[k];
    if (v >= m->prim[FACE_MESH_FACE].nverts) v = 0;
    memcpy(out, p + 3 * (size_t)v, 3 * sizeof(float));
}

/* A region centred between landmarks i and j (i == j: at landmark i),
 * raised by dy metres. */
static face_spec_region between(const face_mesh *m, int i, int j, float dy, float radius, float rough, float rho)
{
    float a[3], b[3];
    landmark(m, i, a);
    landmark(m, j, b);
    return (face_spec_region){ { 0.5f * (a[0] + b[0]), 0.5f * (a[1] + b[1]) + dy, 0.5f * (a[2] + b[2]) }, radius,
                               rough, rho };
}

int face_spec_regions(const face_mesh *m, face_spec_region *reg)
{
    if (m->nlandmarks < 68) return 0;
    int n = 0;
    reg[n++] = between(m, 30, 30, 0.01f, 0.022f, 0.25f, 1.4f);   /* nose (oily, smoother) */
    reg[n++] = between(m, 19, 24, 0.045f, 0.045f, 0.30f, 1.2f);  /* forehead: above the brows */
    reg[n++] = between(m, 2, 31, 0.01f, 0.03f, 0.37f, 0.8f);     /* cheeks: between the jaw line */
    reg[n++] = between(m, 14, 35, 0.01f, 0.03f, 0.37f, 0.8f);    /* and the nostrils */
    reg[n++] = between(m, 51, 57, 0.0f, 0.02f, 0.22f, 1.3f);     /* lips (smooth, moist) */
    reg[n++] = between(m, 8, 8, 0.015f, 0.02f, 0.32f, 1.0f);     /* chin */
    reg[n++] = between(m, 37, 40, 0.0f, 0.015f, 0.40f, 0.6f);    /* eyelids and under the eyes */
    reg[n++] = between(m, 43, 46, 0.0f, 0.015f, 0.40f, 0.6f);    /* (dry, rough) */
    return n;
}

void face_spec_at(const face_spec_region *reg, int nreg, const float p[3], float *m, float *rho)
{
    /* Everything else (neck, ears, scalp): rough and dull. */
    float wsum = 0.25f, ms = 0.25f * 0.40f, rs = 0.25f * 0.6f;
    for (int i = 0; i < nreg; i++) {
        float dx = p[0] - reg[i].c[0], dy = p[1] - reg[i].c[1], dz = p[2] - reg[i].c[2];
        float w = expf(-(dx * dx + dy * dy + dz * dz) / (2.0f * reg[i].radius * reg[i].radius));
        wsum += w;
        ms += w * reg[i].m;
        rs += w * reg[i].rho;
    }
    *m = ms / wsum;
    *rho = rs / wsum;
}

/* Cavities (no white specks in the nostrils or on the lid margins). For
 * each skin vertex, the share of the other vertices within CAVITY_R that
 * lie in the direction of its normal (at under 70 degrees from it:
 * cosine > 0.34): about 0 on a flat or convex patch,
 * clearly positive inside a nostril or a crease. Vertices
 * near an open edge of the skin (the lid margins and the inner lip edge,
 * where the surface rolls inwards) count as cavities as well. Out: per
 * vertex diffuse occlusion in [0.6, 1] and specular occlusion in [0, 1]
 * (0 on an open edge itself). */
#define CAVITY_R 0.009f
#define OPEN_EDGE_R 0.003f
int face_skin_cavities(const face_mesh *m, float *occ_d, float *occ_s)
{
    uint32_t nv0 = m->prim[0].nverts, n = nv0 + m->prim[1].nverts;
    const float *P[2] = { m->prim[0].positions, m->prim[1].positions };
    const float *Nn[2] = { m->prim[0].normals, m->prim[1].normals };
#define PT(i) ((i) < nv0 ? P[0] + 3 * (size_t)(i) : P[1] + 3 * (size_t)((i) - nv0))
#define NT(i) ((i) < nv0 ? Nn[0] + 3 * (size_t)(i) : Nn[1] + 3 * (size_t)((i) - nv0))
    int dim[3];
    for (int k = 0; k < 3; k++) dim[k] = (int)((m->bbox_max[k] - m->bbox_min[k]) / CAVITY_R) + 1;
    size_t ncell = (size_t)dim[0] * dim[1] * dim[2];
    uint32_t *start = calloc(ncell + 1, sizeof *start), *cellof = malloc(n * sizeof *cellof);
    uint32_t *order = malloc(n * sizeof *order), *fill = calloc(ncell, sizeof *fill);
    /* Open edges: counted on the surface welded by ICT vertex. */
    uint32_t nict = m->nict;
    uint8_t *open = calloc(nict ? nict : 1, 1);
    size_t T = (size_t)m->prim[0].ntris + m->prim[1].ntris;
    uint64_t *edges = malloc(T * 3 * sizeof *edges);
    if (!start || !cellof || !order || !fill || !open || !edges) {
        free(start); free(cellof); free(order); free(fill); free(open); free(edges);
        return RIG_ENOMEM;
    }
    size_t ne = 0;
    for (int p = 0; p < 2; p++) {
        const face_mesh_prim *pr = &m->prim[p];
        for (uint32_t t = 0; t < pr->ntris; t++)
            for (int k = 0; k < 3; k++) {
                uint64_t a = pr->ict_vertex[pr->indices[3 * t + k]], b = pr->ict_vertex[pr->indices[3 * t + (k + 1) % 3]];
                edges[ne++] = a < b ? (a << 32) | b : (b << 32) | a;
            }
    }
    /* Sort the edge keys; a key seen once is an open edge. */
    for (size_t gap = ne / 2; gap > 0; gap /= 2) /* shell sort: no qsort callback needed, n log² n is fine */
        for (size_t i = gap; i < ne; i++) {
            uint64_t x = edges[i];
            size_t j = i;
            for (; j >= gap && edges[j - gap] > x; j -= gap) edges[j] = edges[j - gap];
            edges[j] = x;
        }
    for (size_t i = 0; i < ne;) {
        size_t j = i;
        while (j < ne && edges[j] == edges[i]) j++;
        if (j - i == 1) {
            uint32_t a = (uint32_t)(edges[i] >> 32), b = (uint32_t)edges[i];
            if (a < nict) open[a] = 1;
            if (b < nict) open[b] = 1;
        }
        i = j;
    }
    for (uint32_t i = 0; i < n; i++) {
        const float *p = PT(i);
        int c[3];
        for (int k = 0; k < 3; k++) {
            c[k] = (int)((p[k] - m->bbox_min[k]) / CAVITY_R);
            if (c[k] < 0) c[k] = 0;
            if (c[k] >= dim[k]) c[k] = dim[k] - 1;
        }
        cellof[i] = (uint32_t)(((size_t)c[2] * dim[1] + c[1]) * dim[0] + c[0]);
        start[cellof[i] + 1]++;
    }
    for (size_t c = 0; c < ncell; c++) start[c + 1] += start[c];
    for (uint32_t i = 0; i < n; i++) order[start[cellof[i]] + fill[cellof[i]]++] = i;
    for (uint32_t i = 0; i < n; i++) {
        const float *p = PT(i), *nn = NT(i);
        uint32_t ci = cellof[i];
        int cx = (int)(ci % (uint32_t)dim[0]), cy = (int)((ci / (uint32_t)dim[0]) % (uint32_t)dim[1]),
            cz = (int)(ci / ((uint32_t)dim[0] * dim[1]));
        double sum = 0.0;
        int cnt = 0;
        float dopen = 1.0f;
        for (int z = cz - 1; z <= cz + 1; z++)
            for (int y = cy - 1; y <= cy + 1; y++)
                for (int x = cx - 1; x <= cx + 1; x++) {
                    if (x < 0 || y < 0 || z < 0 || x >= dim[0] || y >= dim[1] || z >= dim[2]) continue;
                    size_t c = ((size_t)z * dim[1] + y) * dim[0] + x;
                    for (uint32_t k = start[c]; k < start[c + 1]; k++) {
                        uint32_t j = order[k];
                        if (j == i) continue;
                        const float *q = PT(j);
                        float d[3] = { q[0] - p[0], q[1] - p[1], q[2] - p[2] };
                        float l = sqrtf(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
                        if (l <= 0.0f || l > CAVITY_R) continue;
                        sum += (d[0] * nn[0] + d[1] * nn[1] + d[2] * nn[2]) / l > 0.34f ? 1.0 : 0.0;
                        cnt++;
                        uint32_t ict = j < nv0 ? m->prim[0].ict_vertex[j] : m->prim[1].ict_vertex[j - nv0];
                        if (ict < nict && open[ict] && l / OPEN_EDGE_R < dopen) dopen = l / OPEN_EDGE_R;
                    }
                }
        uint32_t own = i < nv0 ? m->prim[0].ict_vertex[i] : m->prim[1].ict_vertex[i - nv0];
        if (own < nict && open[own]) dopen = 0.0f;
        float cav = cnt ? (float)(sum / cnt) : 0.0f;
        float t = (cav - 0.04f) / (0.25f - 0.04f);
        t = t < 0.0f ? 0.0f : t > 1.0f ? 1.0f : t;
        t = t * t * (3.0f - 2.0f * t);
        occ_d[i] = 1.0f - 0.40f * t;
        occ_s[i] = (1.0f - t) * dopen * dopen;
    }
#undef PT
#undef NT
    free(start); free(cellof); free(order); free(fill); free(open); free(edges);
    return 0;
}

/* The back of the head (no seam where the face chart ends): each
 * head_neck vertex takes the face UV of the nearest face vertex on the
 * shared boundary, and a weight that rises from 0 there to 1 at FILL_FADE
 * away, where the shader's value has become the state's mean. */
#define FILL_FADE 0.05f
int face_head_fill(const face_mesh *m, float *uv, float *w)
{
    const face_mesh_prim *f = &m->prim[FACE_MESH_FACE], *h = &m->prim[FACE_MESH_HEAD_NECK];
    uint32_t nict = m->nict;
    int32_t *face_of = malloc((size_t)(nict ? nict : 1) * sizeof *face_of);
    uint8_t *in_head = calloc(nict ? nict : 1, 1);
    uint32_t *bnd = malloc((size_t)f->nverts * sizeof *bnd);
    if (!face_of || !in_head || !bnd) {
        free(face_of); free(in_head); free(bnd);
        return RIG_ENOMEM;
    }
    for (uint32_t c = 0; c < nict; c++) face_of[c] = -1;
    for (uint32_t i = 0; i < h->nverts; i++) in_head[h->ict_vertex[i]] = 1;
    uint32_t nb = 0;
    for (uint32_t i = 0; i < f->nverts; i++) {
        uint32_t c = f->ict_vertex[i];
        if (face_of[c] < 0) face_of[c] = (int32_t)i;
        if (in_head[c] && face_of[c] == (int32_t)i) bnd[nb++] = i;
    }
    for (uint32_t i = 0; i < h->nverts; i++) {
        const float *p = h->positions + 3 * (size_t)i;
        int32_t at = face_of[h->ict_vertex[i]];
        float best = 0.0f;
        if (at < 0) {
            best = INFINITY;
            for (uint32_t k = 0; k < nb; k++) {
                const float *q = f->positions + 3 * (size_t)bnd[k];
                float d = (p[0] - q[0]) * (p[0] - q[0]) + (p[1] - q[1]) * (p[1] - q[1]) + (p[2] - q[2]) * (p[2] - q[2]);
                if (d < best) {
                    best = d;
                    at = (int32_t)bnd[k];
                }
            }
            best = sqrtf(best);
        }
        if (at < 0) at = 0;
        uv[2 * i] = f->uvs[2 * (size_t)at];
        uv[2 * i + 1] = f->uvs[2 * (size_t)at + 1];
        float t = best / FILL_FADE;
        t = t > 1.0f ? 1.0f : t;
        w[i] = t * t * (3.0f - 2.0f * t);
    }
    free(face_of); free(in_head); free(bnd);
    return 0;
}

/* Materials of the eyes and mouth (linear base colour, Beckmann roughness,
 * specular scale relative to skin), after data/face/ict_eyes_mouth_materials.txt;
 * the eyeball's low roughness and high scale make the cornea highlight. */
const face_draw_material face_draw_materials[FACE_DRAW_CODES] = {
    [2] = { { 0.060f, 0.012f, 0.012f }, 0.60f, 0.3f },  /* mouth socket: dark */
    [3] = { { 0.420f, 0.150f, 0.130f }, 0.40f, 0.5f },  /* eye socket */
    [4] = { { 0.450f, 0.090f, 0.100f }, 0.35f, 1.0f },  /* gums */
    [5] = { { 0.300f, 0.050f, 0.060f }, 0.40f, 0.8f },  /* palate and floor */
    [6] = { { 0.500f, 0.140f, 0.140f }, 0.45f, 0.8f },  /* tongue */
    [7] = { { 0.780f, 0.720f, 0.580f }, 0.30f, 1.0f },  /* teeth */
    [8] = { { 0.800f, 0.760f, 0.720f }, 0.05f, 2.0f },  /* sclera, cornea */
    [9] = { { 0.800f, 0.760f, 0.720f }, 0.05f, 2.0f },
};
const float face_draw_iris_rgb[3] = { 0.155f, 0.064f, 0.021f }, face_draw_pupil_rgb[3] = { 0.010f, 0.010f, 0.010f };

static int part_code(face_part_kind k)
{
    switch (k) {
    case FACE_PART_MOUTH_SOCKET: return 2;
    case FACE_PART_EYE_SOCKET: return 3;
    case FACE_PART_GUMS: return 4;
    case FACE_PART_PALATE: return 5;
    case FACE_PART_TONGUE: return 6;
    case FACE_PART_TEETH: return 7;
    case FACE_PART_EYEBALL: return 8;
    default: return -1; /* iris: inside the opaque eyeball, not drawn */
    }
}

void face_draw_mesh_free(face_draw_mesh *d)
{
    if (!d) return;
    free(d->base);
    free(d->attr);
    free(d->deltas);
    free(d->index);
    free(d->adj_range);
    free(d->adj_tris);
    memset(d, 0, sizeof *d);
}

int face_draw_mesh_build(const face_mesh *m, const face_parts *pt, face_draw_mesh *out, char *err, size_t errlen)
{
    if (!out) return face__err(err, errlen, RIG_EINVAL, "draw mesh: NULL output");
    memset(out, 0, sizeof *out);
    if (!m) return face__err(err, errlen, RIG_EINVAL, "draw mesh: NULL mesh");
    int rc = 0;
    /* Every primitive drawn, skin first: (prim, its code or -1 for skin). */
    const face_mesh_prim *prims[FACE_MESH_PRIMS + FACE_PARTS_MAX];
    int codes[FACE_MESH_PRIMS + FACE_PARTS_MAX];
    int np = 0, neyes = 0;
    for (int p = 0; p < FACE_MESH_PRIMS; p++) {
        prims[np] = &m->prim[p];
        codes[np++] = p == FACE_MESH_FACE ? 1 : 0;
    }
    for (int p = 0; pt && p < pt->nprims; p++) {
        int c = part_code(pt->kind[p]);
        if (c < 0) continue;
        if (c == 8) {
            if (neyes == 2) continue; /* two eyes at most */
            const face_part_eye *e = &pt->eye[p];
            memcpy(out->eye_c[neyes], e->centre, sizeof e->centre);
            memcpy(out->eye_g[neyes], e->gaze, sizeof e->gaze);
            out->eye_c[neyes][3] = cosf(e->iris_angle_deg * (float)M_PI / 180.0f);
            out->eye_g[neyes][3] = cosf(e->pupil_angle_deg * (float)M_PI / 180.0f);
            c += neyes++;
        }
        prims[np] = &pt->prim[p];
        codes[np++] = c;
    }
    size_t V = 0, T = 0;
    uint32_t off[FACE_MESH_PRIMS + FACE_PARTS_MAX];
    for (int p = 0; p < np; p++) {
        off[p] = (uint32_t)V;
        V += prims[p]->nverts;
        T += prims[p]->ntris;
    }
    uint32_t nv0 = m->prim[0].nverts, nv1 = m->prim[1].nverts;
    size_t S = (size_t)m->nshapes;
    /* Weld keys: skin by ICT vertex; the parts among themselves only
     * (their rims share skin vertices but keep their own crease). */
    uint32_t nict_skin = m->nict, nict = nict_skin;
    for (int p = FACE_MESH_PRIMS; p < np; p++)
        for (uint32_t i = 0; i < prims[p]->nverts; i++)
            if (nict_skin + prims[p]->ict_vertex[i] + 1 > nict) nict = nict_skin + prims[p]->ict_vertex[i] + 1;
    float *base = calloc(V * 4, sizeof(float));
    float *attr = calloc(V * FACE_DRAW_ATTR, sizeof(float));
    float *deltas = calloc(S * V * 4 + 4, sizeof(float));
    uint32_t *idx = malloc(T * 3 * sizeof(uint32_t));
    uint32_t *key = malloc(V * sizeof(uint32_t));
    uint32_t *ict_count = calloc((size_t)nict + 1, sizeof(uint32_t));
    uint32_t *ict_off = calloc((size_t)nict + 1, sizeof(uint32_t));
    int32_t *range = calloc(V * 2, sizeof(int32_t));
    float *occ_d = malloc(((size_t)nv0 + nv1) * sizeof(float)), *occ_s = malloc(((size_t)nv0 + nv1) * sizeof(float));
    float *fill_uv = malloc((size_t)nv1 * 2 * sizeof(float)), *fill_w = malloc((size_t)nv1 * sizeof(float));
    int32_t *tris = NULL;
    if (!base || !attr || !deltas || !idx || !key || !ict_count || !ict_off || !range || !occ_d || !occ_s || !fill_uv ||
        !fill_w || face_skin_cavities(m, occ_d, occ_s) < 0 || face_head_fill(m, fill_uv, fill_w) < 0) {
        rc = face__err(err, errlen, RIG_ENOMEM, "mesh upload: out of memory");
        goto done;
    }
    face_spec_region reg[FACE_SPEC_REGIONS_MAX];
    int nreg = face_spec_regions(m, reg);
    /* The mouth's depth for the parts' occlusion: the inner lip contour. */
    float lip[3] = { 0, 0, 0 };
    if (m->nlandmarks >= 68) {
        float a[3], b[3];
        landmark(m, 62, a);
        landmark(m, 66, b);
        for (int k = 0; k < 3; k++) lip[k] = 0.5f * (a[k] + b[k]);
    }
    for (int p = 0; p < np; p++) {
        const face_mesh_prim *pr = prims[p];
        size_t o = off[p];
        int c = codes[p];
        for (uint32_t i = 0; i < pr->nverts; i++) {
            const float *pp = pr->positions + 3 * (size_t)i;
            float *b = base + 4 * (o + i);
            b[0] = pp[0]; b[1] = pp[1]; b[2] = pp[2]; b[3] = 1.0f;
            float *a = attr + FACE_DRAW_ATTR * (o + i);
            a[0] = pr->uvs[2 * (size_t)i];
            a[1] = pr->uvs[2 * (size_t)i + 1];
            a[4] = (float)c;
            if (c <= 1) {
                face_spec_at(reg, nreg, pp, &a[2], &a[3]);
                size_t si = (size_t)(p == 0 ? 0 : nv0) + i;
                a[6] = occ_d[si];
                a[7] = occ_s[si];
                if (c == 0) {
                    a[0] = fill_uv[2 * i];
                    a[1] = fill_uv[2 * i + 1];
                    a[5] = fill_w[i];
                }
                key[o + i] = pr->ict_vertex[i];
            } else {
                a[2] = face_draw_materials[c].m;
                a[3] = face_draw_materials[c].rho;
                /* Inside the mouth: darker with depth behind the lips, as
                 * the lips and cheeks shade it (no shadow maps here). */
                float ao = 1.0f;
                if (c >= 2 && c <= 7 && c != 3) {
                    /* Even the front teeth sit behind the lips' shade. */
                    float t = (pp[2] - (lip[2] - 0.045f)) / 0.045f;
                    t = t < 0.0f ? 0.0f : t > 1.0f ? 1.0f : t;
                    /* The soft tissue sits lower and further in than the
                     * front teeth: less light reaches it. */
                    ao = 0.05f + (c == 7 ? 0.60f : 0.40f) * t * sqrtf(t);
                } else if (c == 3) {
                    ao = 0.5f;
                }
                if (c == 8 || c == 9) ao = 0.85f; /* the lids shade the eyeball a little */
                a[6] = ao;
                a[7] = ao;
                key[o + i] = nict_skin + pr->ict_vertex[i];
            }
        }
        /* Deltas: the same target index in both files. */
        for (size_t s = 0; s < S; s++) {
            const face_mesh_sparse *sp = &pr->shapes[s];
            for (uint32_t k = 0; k < sp->count; k++) {
                uint32_t v = sp->index[k];
                if (v >= pr->nverts) continue;
                float *d = deltas + 4 * (s * V + o + v);
                d[0] = sp->delta[3 * (size_t)k];
                d[1] = sp->delta[3 * (size_t)k + 1];
                d[2] = sp->delta[3 * (size_t)k + 2];
            }
        }
    }
    size_t t = 0;
    for (int p = 0; p < np; p++) {
        const face_mesh_prim *pr = prims[p];
        for (uint32_t i = 0; i < pr->ntris * 3; i++) idx[t * 3 + i] = pr->indices[i] + off[p];
        t += pr->ntris;
    }
    for (size_t i = 0; i < T * 3; i++) {
        uint32_t c = key[idx[i]];
        if (c < nict) ict_count[c]++;
    }
    size_t total = 0;
    for (uint32_t c = 0; c < nict; c++) {
        ict_off[c] = (uint32_t)total;
        total += ict_count[c];
        ict_count[c] = 0;
    }
    tris = calloc(total * 4 + 4, sizeof(int32_t));
    if (!tris) {
        rc = face__err(err, errlen, RIG_ENOMEM, "mesh upload: out of memory");
        goto done;
    }
    for (size_t tri = 0; tri < T; tri++)
        for (int k = 0; k < 3; k++) {
            uint32_t c = key[idx[tri * 3 + k]];
            if (c >= nict) continue;
            int32_t *e = tris + 4 * ((size_t)ict_off[c] + ict_count[c]++);
            e[0] = (int32_t)idx[tri * 3];
            e[1] = (int32_t)idx[tri * 3 + 1];
            e[2] = (int32_t)idx[tri * 3 + 2];
        }
    for (size_t g = 0; g < V; g++) {
        uint32_t c = key[g];
        range[2 * g] = c < nict ? (int32_t)ict_off[c] : 0;
        range[2 * g + 1] = c < nict ? (int32_t)ict_count[c] : 0;
    }
    out->nverts = V;
    out->ntris = T;
    out->nshapes = S;
    out->nadj = total;
    out->nskin = (int)(nv0 + nv1);
    out->nidx = (int)(T * 3);
    out->nidx_skin = (int)(((size_t)m->prim[0].ntris + m->prim[1].ntris) * 3);
    out->base = base;
    out->attr = attr;
    out->deltas = deltas;
    out->index = idx;
    out->adj_range = range;
    out->adj_tris = tris;
    base = attr = deltas = NULL;
    idx = NULL;
    range = tris = NULL;
    rc = 0;
done:
    free(base);
    free(attr);
    free(deltas);
    free(idx);
    free(key);
    free(ict_count);
    free(ict_off);
    free(range);
    free(occ_d);
    free(occ_s);
    free(fill_uv);
    free(fill_w);
    free(tris);
    return rc;
}
