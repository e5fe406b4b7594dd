/* The mesh and the frame's constants for the web viewer (client/web),
 * which draws the same arrays with the same shaders. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "rnd_internal.h"

typedef struct jbuf {
    char *s;
    size_t n, cap;
    int oom;
} jbuf;

static void jb(jbuf *b, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static void jb(jbuf *b, const char *fmt, ...)
{
    if (b->oom) return;
    va_list ap;
    va_start(ap, fmt);
    int n = vsnprintf(b->s ? b->s + b->n : NULL, b->s ? b->cap - b->n : 0, fmt, ap);
    va_end(ap);
    if (n < 0) {
        b->oom = 1;
        return;
    }
    if (!b->s || b->n + (size_t)n + 1 > b->cap) {
        size_t cap = (b->cap ? b->cap : 4096);
        while (cap < b->n + (size_t)n + 1) cap *= 2;
        char *t = realloc(b->s, cap);
        if (!t) {
            b->oom = 1;
            return;
        }
        b->s = t;
        b->cap = cap;
        va_start(ap, fmt);
        vsnprintf(b->s + b->n, b->cap - b->n, fmt, ap);
        va_end(ap);
    }
    b->n += (size_t)n;
}

static void jb_floats(jbuf *b, const char *name, const float *v, int n)
{
    jb(b, "\"%s\":[", name);
    for (int i = 0; i < n; i++) jb(b, "%s%.9g", i ? "," : "", (double)v[i]);
    jb(b, "],");
}

void rnd_mesh_export_free(rnd_mesh_export *e)
{
    if (!e) return;
    free(e->json);
    for (int i = 0; i < e->narrays; i++) free(e->array[i].data);
    memset(e, 0, sizeof *e);
}

int rnd_renderer_export_mesh(rnd_renderer *r, rnd_mesh_export *out, char *err, size_t errlen)
{
    if (!r || !out) return rnd__err(err, errlen, RIG_EINVAL, "export: NULL");
    memset(out, 0, sizeof *out);
    face_draw_mesh ma;
    int rc = rnd__mesh_arrays(r, &ma, err, errlen);
    if (rc < 0) return rc;
    /* Deltas go sparse (the dense array is ~40 MB): per shape, the
     * vertices it moves, in the order the dense index runs. */
    size_t nd = 0;
    for (size_t i = 0; i < ma.nshapes * ma.nverts; i++) {
        const float *d = ma.deltas + 4 * i;
        nd += d[0] != 0.0f || d[1] != 0.0f || d[2] != 0.0f;
    }
    uint32_t *dstart = malloc((ma.nshapes + 1) * sizeof *dstart), *dvert = malloc((nd + 1) * sizeof *dvert);
    float *dxyz = malloc((nd * 3 + 1) * sizeof *dxyz);
    jbuf b = { 0 };
    if (!dstart || !dvert || !dxyz) {
        rc = rnd__err(err, errlen, RIG_ENOMEM, "export: out of memory");
        goto fail;
    }
    size_t k = 0;
    for (size_t s = 0; s < ma.nshapes; s++) {
        dstart[s] = (uint32_t)k;
        for (size_t v = 0; v < ma.nverts; v++) {
            const float *d = ma.deltas + 4 * (s * ma.nverts + v);
            if (d[0] == 0.0f && d[1] == 0.0f && d[2] == 0.0f) continue;
            dvert[k] = (uint32_t)v;
            memcpy(dxyz + 3 * k, d, 3 * sizeof(float));
            k++;
        }
    }
    dstart[ma.nshapes] = (uint32_t)k;
    /* The constants rnd__draw_frame sets as uniforms, computed the same way. */
    float ld[3][3], lc[3][3], sky[3], ground[3];
    rnd__lights(ld, lc, sky, ground);
    float mat[FACE_DRAW_CODES][3];
    rnd__part_colours(mat);
    if (r->kernel_taps != SSS_SAMPLES) rnd__build_kernel(r, SSS_SAMPLES);
    const face_mesh *m = r->mesh;
    jb(&b, "{\"nverts\":%zu,\"nskin\":%d,\"nidx\":%d,\"nidx_skin\":%d,\"nshapes\":%zu,\"shapes_per_pass\":%d,",
       ma.nverts, r->nskin, r->nidx, r->nidx_skin, ma.nshapes, RND_SHAPES_PER_PASS);
    jb_floats(&b, "bbox_min", r->bbox_min, 3);
    jb_floats(&b, "bbox_max", r->bbox_max, 3);
    jb_floats(&b, "eye_c", &r->eye_c[0][0], 8);
    jb_floats(&b, "eye_g", &r->eye_g[0][0], 8);
    jb_floats(&b, "mat", &mat[0][0], 3 * FACE_DRAW_CODES);
    jb_floats(&b, "iris", face_draw_iris_rgb, 3);
    jb_floats(&b, "pupil", face_draw_pupil_rgb, 3);
    jb_floats(&b, "light_dir", &ld[0][0], 9);
    jb_floats(&b, "light_col", &lc[0][0], 9);
    jb_floats(&b, "sky", sky, 3);
    jb_floats(&b, "ground", ground, 3);
    jb_floats(&b, "sss_kernel", &r->kernel[0][0], 4 * r->kernel_taps);
    jb_floats(&b, "head_centre", rnd__head_centre, 3);
    float hs[3] = { rnd__head_half_w, rnd__head_half_h, rnd__head_spacing };
    jb_floats(&b, "head_half_w_h_spacing", hs, 3);
    float bg[3] = { rnd__background[0] / 255.0f, rnd__background[1] / 255.0f, rnd__background[2] / 255.0f };
    jb_floats(&b, "background", bg, 3);
    jb(&b, "\"sss_taps\":%d,\"f90\":%.9g,\"fov_deg\":25,\"msaa\":4,\"shape_names\":[", r->kernel_taps,
       (double)NEUTRAL_F90);
    for (int i = 0; i < m->nshapes; i++) jb(&b, "%s\"%s\"", i ? "," : "", m->shape_names[i]);
    /* The expression table (emotion state -> shape weights) in force. */
    jb(&b, "],\"expressions\":{");
    for (int i = 0; i < r->expr.nstates; i++) {
        const face_expr_state *es = &r->expr.state[i];
        jb(&b, "%s\"%s\":{", i ? "," : "", es->name);
        for (int t = 0; t < es->nterms; t++)
            jb(&b, "%s\"%s\":%.9g", t ? "," : "", es->term[t].shape, (double)es->term[t].weight);
        jb(&b, "}");
    }
    /* The ARKit curve map: curve index -> the mesh's shape indices. */
    jb(&b, "},\"arkit\":[");
    for (int c = 0; c < FACE_ARKIT_SHAPE_CURVES; c++) {
        const face_mesh_arkit *e = NULL;
        for (int q = 0; q < m->narkit; q++)
            if (!strcmp(m->arkit[q].name, arkit_curve_names[c])) e = &m->arkit[q];
        jb(&b, "%s{\"curve\":\"%s\",\"shapes\":[", c ? "," : "", arkit_curve_names[c]);
        for (int s = 0; e && s < e->nshapes; s++) jb(&b, "%s%d", s ? "," : "", e->shape[s]);
        jb(&b, "]}");
    }
    jb(&b, "]}");
    if (b.oom) {
        rc = rnd__err(err, errlen, RIG_ENOMEM, "export: out of memory");
        goto fail;
    }
    out->json = b.s;
    b.s = NULL;
    const struct { const char *name; int type; void **data; size_t count; } arr[] = {
        { "base", RND_EXPORT_F32, (void **)&ma.base, ma.nverts * 4 },
        { "attr", RND_EXPORT_F32, (void **)&ma.attr, ma.nverts * FACE_DRAW_ATTR },
        { "index", RND_EXPORT_U32, (void **)&ma.index, ma.ntris * 3 },
        { "adj_range", RND_EXPORT_I32, (void **)&ma.adj_range, ma.nverts * 2 },
        { "adj_tris", RND_EXPORT_I32, (void **)&ma.adj_tris, (ma.nadj + 1) * 4 },
        { "delta_start", RND_EXPORT_U32, (void **)&dstart, ma.nshapes + 1 },
        { "delta_vertex", RND_EXPORT_U32, (void **)&dvert, nd },
        { "delta_xyz", RND_EXPORT_F32, (void **)&dxyz, nd * 3 },
    };
    for (size_t i = 0; i < sizeof arr / sizeof arr[0]; i++) {
        snprintf(out->array[i].name, sizeof out->array[i].name, "%s", arr[i].name);
        out->array[i].type = arr[i].type;
        out->array[i].data = *arr[i].data;
        out->array[i].count = arr[i].count;
        *arr[i].data = NULL;
        out->narrays++;
    }
    face_draw_mesh_free(&ma);
    return 0;
fail:
    free(b.s);
    free(dstart);
    free(dvert);
    free(dxyz);
    face_draw_mesh_free(&ma);
    rnd_mesh_export_free(out);
    return rc;
}

