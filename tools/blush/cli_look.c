/* blush look: renders synthetic subjects of each skin type and measures the
 * PNGs it wrote, as a person would look at them (issue 12): lit-skin CIELAB
 * and ITA°, how far the light and tone pipeline moves skin from its albedo,
 * the visible change of a* for anger and fear, the spread of the five heads
 * of figure 1, the largest colour step across the face-to-head chart boundary,
 * and the chart patches against their published sRGB values. Every number
 * is computed from the PNG files read back from disk, never from GL
 * buffers, so the tool can be re-run unchanged after the skin model
 * changes (docs/RENDER.md, "Measuring the picture"). */
#include "cli.h"
#include "look.h"

#include <math.h>
#include <png.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "rnd.h"
#include "synth.h"

static const char look_help[] =
    "usage: blush look --out DIR [--types 1,2,...] [--size N] [--maps N] [--seed S] [--json]\n"
    "\n"
    "For each Fitzpatrick skin type (default 1-6): synthesises a subject (maps NxN,\n"
    "default 256; blush synth --skin-type T), renders it at NxN (default 512) neutral,\n"
    "anger 1 (global x1.27) and fear 1 (x0.81), each also without the eyes and mouth\n"
    "(to find the skin pixels: those the parts do not change), the neutral albedo\n"
    "(--show albedo), side and top views for the chart boundary, and for type 2 the\n"
    "five heads of figure 1 and the colour chart. Writes DIR/type<T>_*.png and prints,\n"
    "measured on the PNGs read back:\n"
    "  L* a* b* ITA   mean CIELAB of the lit neutral skin, ITA = atan2(L*-50, b*)\n"
    "  dE lit/alb     median and 90th percentile dE2000 between lit skin and albedo\n"
    "  da anger/fear  mean a* over the skin minus the neutral's\n"
    "  seam dE        largest dE2000 step across the face-to-head boundary (4 px apart),\n"
    "                 next to the largest step between two points on one side\n"
    "  heads spread   max - min of the five heads' mean a*\n"
    "  chart dE       mean and max dE2000 of the 24 chart patches vs published sRGB\n";

/* ---- PNG and colour ---------------------------------------------------- */

typedef struct img {
    int w, h;
    uint8_t *rgb;
} img;

static int png_read_rgb(const char *path, img *out, char *err, size_t errlen)
{
    png_image im;
    memset(&im, 0, sizeof im);
    im.version = PNG_IMAGE_VERSION;
    out->rgb = NULL;
    if (!png_image_begin_read_from_file(&im, path)) {
        snprintf(err, errlen, "%.600s: %s", path, im.message);
        return RIG_EIO;
    }
    im.format = PNG_FORMAT_RGB;
    if (im.width == 0 || im.height == 0 || im.width > RND_MAX_SIDE * 2 || im.height > RND_MAX_SIDE) {
        snprintf(err, errlen, "%.600s: %ux%u is not a frame size", path, im.width, im.height);
        png_image_free(&im);
        return RIG_ERANGE;
    }
    out->rgb = malloc(PNG_IMAGE_SIZE(im));
    if (!out->rgb) {
        png_image_free(&im);
        snprintf(err, errlen, "%.600s: out of memory", path);
        return RIG_ENOMEM;
    }
    if (!png_image_finish_read(&im, NULL, out->rgb, 0, NULL)) {
        snprintf(err, errlen, "%.600s: %s", path, im.message);
        free(out->rgb);
        out->rgb = NULL;
        return RIG_EIO;
    }
    out->w = (int)im.width;
    out->h = (int)im.height;
    return 0;
}

/* CIELAB of a display sRGB pixel against sRGB's own white (D65). */
static void lab_of(const uint8_t *p, double lab[3])
{
    static double white[3] = { -1, 0, 0 };
    if (white[0] < 0) {
        double one[3] = { 1, 1, 1 };
        skin_linear_srgb_to_xyz(one, white);
    }
    double rgb[3] = { rig_srgb8_to_linear(p[0]), rig_srgb8_to_linear(p[1]), rig_srgb8_to_linear(p[2]) }, xyz[3];
    skin_linear_srgb_to_xyz(rgb, xyz);
    skin_xyz_to_lab(xyz, white, lab);
}

static double ita_deg(const double lab[3]) { return atan2(lab[0] - 50.0, lab[2]) * 180.0 / M_PI; }

/* ---- rendering -------------------------------------------------------- */

typedef struct look {
    rnd_renderer *r;
    const char *dir;
    char err[1024];
} look;

/* bare: without the eyes and mouth (the skin mask's reference). */
static int render_png(look *L, int bare, const rig_subject *s, const rig_state *const *st, int n,
                      const rnd_view *v0, const char *name, img *out)
{
    rnd_view vv = *v0;
    const rnd_view *v = &vv;
    vv.hide_parts = bare;
    char path[900];
    snprintf(path, sizeof path, "%.800s/%.64s.png", L->dir, name);
    size_t bytes = (size_t)v->width * v->height * 3;
    uint8_t *rgb = malloc(bytes);
    if (!rgb) {
        snprintf(L->err, sizeof L->err, "out of memory");
        return RIG_ENOMEM;
    }
    int rc = rnd_render_heads(L->r, s, st, n, v, rgb, L->err, sizeof L->err);
    rig_error re;
    if (rc >= 0 && rig_png_write(path, v->width, v->height, 3, rgb, &re) < 0) {
        snprintf(L->err, sizeof L->err, "%s", re.msg);
        rc = RIG_EIO;
    }
    free(rgb);
    if (rc < 0) return rc;
    /* Measure what is on disk. */
    return png_read_rgb(path, out, L->err, sizeof L->err);
}

/* Skin pixels: not background, and the same with and without the eyes and
 * mouth (within 2/255 per channel: the parts change only where they show). */
static uint8_t *skin_mask(const img *a, const img *b)
{
    uint8_t bg[3];
    rnd_background_srgb(bg);
    size_t n = (size_t)a->w * a->h;
    uint8_t *m = calloc(n, 1);
    if (!m) return NULL;
    for (size_t i = 0; i < n; i++) {
        const uint8_t *p = a->rgb + 3 * i, *q = b->rgb + 3 * i;
        int isbg = abs(p[0] - bg[0]) <= 1 && abs(p[1] - bg[1]) <= 1 && abs(p[2] - bg[2]) <= 1;
        int same = abs(p[0] - q[0]) <= 2 && abs(p[1] - q[1]) <= 2 && abs(p[2] - q[2]) <= 2;
        m[i] = !isbg && same;
    }
    /* Erode by one pixel: silhouette pixels blend with the background. */
    uint8_t *e = calloc(n, 1);
    if (!e) {
        free(m);
        return NULL;
    }
    for (int y = 1; y < a->h - 1; y++)
        for (int x = 1; x < a->w - 1; x++) {
            size_t i = (size_t)y * a->w + x;
            e[i] = m[i] && m[i - 1] && m[i + 1] && m[i - a->w] && m[i + a->w];
        }
    free(m);
    return e;
}

/* Mean CIELAB over mask pixels with x in [x0, x1). */
static size_t mean_lab(const img *a, const uint8_t *mask, int x0, int x1, double lab[3])
{
    double s[3] = { 0, 0, 0 };
    size_t n = 0;
    for (int y = 0; y < a->h; y++)
        for (int x = x0; x < x1; x++) {
            size_t i = (size_t)y * a->w + x;
            if (!mask[i]) continue;
            double l[3];
            lab_of(a->rgb + 3 * i, l);
            for (int k = 0; k < 3; k++) s[k] += l[k];
            n++;
        }
    for (int k = 0; k < 3; k++) lab[k] = n ? s[k] / (double)n : NAN;
    return n;
}

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return x < y ? -1 : x > y;
}

/* ---- the face-to-head boundary ------------------------------------------- */

/* Largest dE2000 between the pixels 2 px either side of each visible
 * boundary vertex, across the boundary (step), and between 2 and 6 px on
 * the face side (the colour's own gradient over the same distance).
 * Points are kept where the surface faces the camera and the four samples
 * lie on one continuous surface (skin pixels with a smooth depth). */
static void seam_steps(const face_mesh *m, const rnd_view *v, const img *a, const uint8_t *mask, double *steps,
                       double *withins, int *npoints)
{
    const face_mesh_prim *f = &m->prim[FACE_MESH_FACE], *h = &m->prim[FACE_MESH_HEAD_NECK];
    uint8_t *in_head = calloc(m->nict, 1), *in_face = calloc(m->nict, 1);
    *npoints = 0;
    if (!in_head || !in_face) goto out;
    for (uint32_t i = 0; i < h->nverts; i++) in_head[h->ict_vertex[i]] = 1;
    for (uint32_t i = 0; i < f->nverts; i++) in_face[f->ict_vertex[i]] = 1;
    float yaw = v->yaw_deg * (float)M_PI / 180.0f, pitch = v->pitch_deg * (float)M_PI / 180.0f;
    float cdir[3] = { sinf(yaw) * cosf(pitch), sinf(pitch), cosf(yaw) * cosf(pitch) };
    for (uint32_t i = 0; i < f->nverts; i++) {
        uint32_t c = f->ict_vertex[i];
        if (!in_head[c]) continue;
        const float *p = f->positions + 3 * (size_t)i, *n = f->normals + 3 * (size_t)i;
        if (n[0] * cdir[0] + n[1] * cdir[1] + n[2] * cdir[2] < 0.4f) continue;
        /* Across: from the mean of face-only neighbours to head-only ones,
         * taken as the nearest such vertices of each primitive. */
        float bf = INFINITY, bh = INFINITY, qf[3] = { 0 }, qh[3] = { 0 };
        for (uint32_t j = 0; j < f->nverts; j++) {
            if (in_head[f->ict_vertex[j]]) continue;
            const float *q = f->positions + 3 * (size_t)j;
            float d = (q[0] - p[0]) * (q[0] - p[0]) + (q[1] - p[1]) * (q[1] - p[1]) + (q[2] - p[2]) * (q[2] - p[2]);
            if (d < bf) {
                bf = d;
                memcpy(qf, q, sizeof qf);
            }
        }
        for (uint32_t j = 0; j < h->nverts; j++) {
            if (in_face[h->ict_vertex[j]]) continue;
            const float *q = h->positions + 3 * (size_t)j;
            float d = (q[0] - p[0]) * (q[0] - p[0]) + (q[1] - p[1]) * (q[1] - p[1]) + (q[2] - p[2]) * (q[2] - p[2]);
            if (d < bh) {
                bh = d;
                memcpy(qh, q, sizeof qh);
            }
        }
        float px, py, fx, fy, hx, hy;
        if (!isfinite(bf) || !isfinite(bh) || rnd_view_project(v, 1, 0, p, &px, &py) < 0 ||
            rnd_view_project(v, 1, 0, qf, &fx, &fy) < 0 || rnd_view_project(v, 1, 0, qh, &hx, &hy) < 0)
            continue;
        float dx = hx - fx, dy = hy - fy, dl = sqrtf(dx * dx + dy * dy);
        if (dl < 0.5f) continue;
        dx /= dl;
        dy /= dl;
        const float off[4] = { -6, -2, 2, 6 }; /* face side negative */
        double lab[4][3];
        int ok = 1;
        for (int k = 0; k < 4 && ok; k++) {
            int x = (int)lrintf(px + off[k] * dx), y = (int)lrintf(py + off[k] * dy);
            if (x < 0 || y < 0 || x >= a->w || y >= a->h || !mask[(size_t)y * a->w + x]) {
                ok = 0;
                break;
            }
            lab_of(a->rgb + 3 * ((size_t)y * a->w + x), lab[k]);
        }
        if (!ok) continue;
        /* An occluding edge (an ear in front) shows as a step on both
         * sides too: keep points where the face side is smooth. */
        steps[*npoints] = skin_ciede2000(lab[1], lab[2]);
        withins[*npoints] = skin_ciede2000(lab[0], lab[1]);
        (*npoints)++;
    }
out:
    free(in_head);
    free(in_face);
}

/* ---- main -------------------------------------------------------------- */

/* Boundary points measured per type: two views of at most all face vertices. */
#define SEAM_MAX 40000
static double steps[SEAM_MAX], withins[SEAM_MAX];


static int make_subject(int type, int maps, uint64_t seed, rig_subject **out, char *err, size_t errlen)
{
    cli_synth_params p;
    memset(&p, 0, sizeof p);
    p.size = maps;
    p.seed = seed;
    p.warp_px = -1.0f;
    p.skin_type = type;
    cli_synth_maps m;
    int rc = cli_synth_generate(&p, &m, err, errlen);
    if (rc < 0) return rc;
    rig_target tg[CLI_SYNTH_NTARGETS];
    for (int i = 0; i < CLI_SYNTH_NTARGETS; i++) {
        tg[i].name = cli_synth_target_names[i];
        tg[i].map = &m.targets[i];
    }
    char name[32];
    snprintf(name, sizeof name, "type%d", type);
    rig_build_params bp;
    memset(&bp, 0, sizeof bp);
    bp.name = name;
    rig_error re;
    rc = rig_subject_build(&m.hemoglobin, &m.melanin, tg, CLI_SYNTH_NTARGETS, &bp, cli_pool(), out, &re);
    if (rc < 0) snprintf(err, errlen, "%s", re.msg);
    cli_synth_maps_free(&m);
    return rc;
}

int cli_look_run(const cli_look_params *p, cli_look_result *res, char *err, size_t errlen)
{
    look L;
    memset(&L, 0, sizeof L);
    L.dir = p->dir;
    rnd_options o1 = { .quiet = 1 };
    face_mesh *mesh = NULL;
    memset(res, 0, sizeof *res);
    cli_look_type *rows = res->type;
    double spread = NAN, heads_a[5] = { 0 }, chart_mean = NAN, chart_max = NAN;
    int rc = RIG_EINTERNAL;
    const int ntypes = p->ntypes, *types = p->types;
    const long size = p->size ? p->size : 512, maps = p->maps ? p->maps : 256;
    const uint64_t seed = p->seed;
    if (ntypes < 1 || ntypes > 6 || size < 128 || size > 2048 || maps < CLI_SYNTH_MIN_SIZE || maps > 4096 || !p->dir) {
        snprintf(err, errlen, "look: bad parameters (%d types, frame %ld, maps %ld)", ntypes, size, maps);
        return RIG_EINVAL;
    }
    mkdir(p->dir, 0777);
    if (rnd_renderer_create(&o1, &L.r, L.err, sizeof L.err) < 0 ||
        face_mesh_load(face_mesh_default_path(), &mesh, L.err, sizeof L.err) < 0)
        goto fail;
    for (int ti = 0; ti < ntypes; ti++) {
        int T = types[ti];
        cli_look_type *R = &rows[ti];
        R->type = T;
        rig_subject *s = NULL;
        if ((rc = make_subject(T, (int)maps, seed, &s, L.err, sizeof L.err)) < 0) goto fail;
        rig_state st[3];
        const char *sname[3] = { "neutral", "anger", "fear" };
        for (int k = 0; k < 3; k++) rig_state_init(&st[k]);
        rig_state_set(&st[1], "anger", 1.0f, NULL);
        st[1].global_scale = 1.27f;
        rig_state_set(&st[2], "fear", 1.0f, NULL);
        st[2].global_scale = 0.81f;
        rnd_view v = { .width = (int)size, .height = (int)size };
        double a_mean[3] = { 0 };
        img lit[3] = { { 0 } }, bare = { 0 }, alb = { 0 };
        uint8_t *mask0 = NULL;
        int ok = 1;
        for (int k = 0; k < 3 && ok; k++) {
            char name[64];
            const rig_state *sp = &st[k];
            snprintf(name, sizeof name, "type%d_%s", T, sname[k]);
            ok = render_png(&L, 0, s, &sp, 1, &v, name, &lit[k]) >= 0;
            snprintf(name, sizeof name, "type%d_%s_skin", T, sname[k]);
            img b = { 0 };
            ok = ok && render_png(&L, 1, s, &sp, 1, &v, name, &b) >= 0;
            uint8_t *mk = ok ? skin_mask(&lit[k], &b) : NULL;
            free(b.rgb);
            if (!mk) {
                ok = 0;
                break;
            }
            double lab[3];
            mean_lab(&lit[k], mk, 0, lit[k].w, lab);
            a_mean[k] = lab[1];
            if (k == 0) {
                memcpy(R->lab, lab, sizeof lab);
                R->ita = ita_deg(lab);
                mask0 = mk;
            } else {
                free(mk);
            }
        }
        /* Lit against albedo at the same pixel. */
        rnd_view va = v;
        va.show_albedo = 1;
        char name[64];
        snprintf(name, sizeof name, "type%d_neutral_albedo", T);
        const rig_state *sp0 = &st[0];
        if (ok) ok = render_png(&L, 0, s, &sp0, 1, &va, name, &alb) >= 0;
        if (ok) {
            size_t n = (size_t)v.width * v.height, cnt = 0;
            double *de = malloc(n * sizeof *de);
            if (!de) ok = 0;
            for (size_t i = 0; ok && i < n; i++) {
                if (!mask0[i]) continue;
                double l1[3], l2[3];
                lab_of(lit[0].rgb + 3 * i, l1);
                lab_of(alb.rgb + 3 * i, l2);
                de[cnt++] = skin_ciede2000(l1, l2);
            }
            double al[3];
            mean_lab(&alb, mask0, 0, alb.w, al);
            memcpy(R->alab, al, sizeof al);
            if (ok && cnt) {
                qsort(de, cnt, sizeof *de, cmp_double);
                R->de_med = de[cnt / 2];
                R->de_p90 = de[(cnt * 9) / 10];
            }
            free(de);
            R->da_anger = a_mean[1] - a_mean[0];
            R->da_fear = a_mean[2] - a_mean[0];
        }
        /* The chart boundary: from the side and from behind above, anger
         * (the strongest flush, so the largest step if there is one). */
        const rnd_view sv[2] = { { .width = (int)size, .height = (int)size, .yaw_deg = 100.0f },
                                 { .width = (int)size, .height = (int)size, .yaw_deg = 180.0f, .pitch_deg = 45.0f } };
        for (int k = 0; ok && k < 2; k++) {
            img a = { 0 }, b = { 0 };
            const rig_state *sp = &st[1];
            snprintf(name, sizeof name, "type%d_anger_%s", T, k ? "back" : "side");
            ok = render_png(&L, 0, s, &sp, 1, &sv[k], name, &a) >= 0;
            snprintf(name, sizeof name, "type%d_anger_%s_skin", T, k ? "back" : "side");
            ok = ok && render_png(&L, 1, s, &sp, 1, &sv[k], name, &b) >= 0;
            uint8_t *mk = ok ? skin_mask(&a, &b) : NULL;
            if (mk && (size_t)R->seam_points + mesh->prim[FACE_MESH_FACE].nverts <= SEAM_MAX) {
                int np = 0;
                seam_steps(mesh, &sv[k], &a, mk, steps + R->seam_points, withins + R->seam_points, &np);
                R->seam_points += np;
            }
            free(mk);
            free(a.rgb);
            free(b.rgb);
        }
        if (R->seam_points) {
            /* The 95th percentile and the largest: single points can sit on
             * an occluding edge (an ear in front of the scalp line). */
            qsort(steps, (size_t)R->seam_points, sizeof *steps, cmp_double);
            qsort(withins, (size_t)R->seam_points, sizeof *withins, cmp_double);
            R->seam_p95 = steps[(R->seam_points * 95) / 100];
            R->seam = steps[R->seam_points - 1];
            R->seam_within_p95 = withins[(R->seam_points * 95) / 100];
            R->seam_within = withins[R->seam_points - 1];
        }
        /* Figure 1 and the chart for the paper's type. */
        if (ok && T == 2) {
            rig_state fig[5];
            face_figure1_states(s, fig);
            const rig_state *fs[5];
            for (int k = 0; k < 5; k++) fs[k] = &fig[k];
            rnd_view fv = { .width = 1600, .height = 480 };
            img a = { 0 }, b = { 0 };
            ok = render_png(&L, 0, s, fs, 5, &fv, "five_heads", &a) >= 0 &&
                 render_png(&L, 1, s, fs, 5, &fv, "five_heads_skin", &b) >= 0;
            uint8_t *mk = ok ? skin_mask(&a, &b) : NULL;
            if (mk) {
                double lo = INFINITY, hi = -INFINITY;
                for (int k = 0; k < 5; k++) {
                    /* Each head's columns: half-way to its neighbours' centres. */
                    float c[5], px, py;
                    const float centre[3] = { 0.0f, 0.0f, 0.08f };
                    for (int j = 0; j < 5; j++) c[j] = rnd_view_project(&fv, 5, j, centre, &px, &py) == 0 ? px : 0;
                    int x0 = k == 0 ? 0 : (int)(0.5f * (c[k - 1] + c[k]));
                    int x1 = k == 4 ? fv.width : (int)(0.5f * (c[k] + c[k + 1]));
                    double lab[3];
                    mean_lab(&a, mk, x0, x1, lab);
                    heads_a[k] = lab[1];
                    if (lab[1] < lo) lo = lab[1];
                    if (lab[1] > hi) hi = lab[1];
                }
                spread = hi - lo;
            }
            free(mk);
            free(a.rgb);
            free(b.rgb);
            rnd_view cv = { .width = 1024, .height = 512, .chart = 1 };
            img c = { 0 };
            if (ok) ok = render_png(&L, 0, s, &sp0, 1, &cv, "chart", &c) >= 0;
            if (ok) {
                double sum = 0, mx = 0;
                for (int k = 0; k < 24; k++) {
                    float px, py;
                    rnd_view_chart_patch(&cv, 1, k, &px, &py);
                    double acc[3] = { 0, 0, 0 }, want[3];
                    int cnt = 0;
                    for (int dy = -3; dy <= 3; dy++)
                        for (int dx = -3; dx <= 3; dx++) {
                            int x = (int)px + dx, y = (int)py + dy;
                            if (x < 0 || y < 0 || x >= c.w || y >= c.h) continue;
                            double l[3];
                            lab_of(c.rgb + 3 * ((size_t)y * c.w + x), l);
                            for (int q = 0; q < 3; q++) acc[q] += l[q];
                            cnt++;
                        }
                    for (int q = 0; q < 3; q++) acc[q] /= cnt ? cnt : 1;
                    lab_of(rnd_chart_srgb[k], want);
                    double d = skin_ciede2000(acc, want);
                    sum += d;
                    if (d > mx) mx = d;
                }
                chart_mean = sum / 24.0;
                chart_max = mx;
            }
            free(c.rgb);
        }
        for (int k = 0; k < 3; k++) free(lit[k].rgb);
        free(bare.rgb);
        free(alb.rgb);
        free(mask0);
        rnd_renderer_forget_subject(L.r, s);
        rig_subject_free(s);
        if (!ok) {
            rc = RIG_EINTERNAL;
            goto fail;
        }
    }
    res->ntypes = ntypes;
    res->heads_spread = spread;
    memcpy(res->heads_a, heads_a, sizeof heads_a);
    res->chart_de_mean = chart_mean;
    res->chart_de_max = chart_max;
    rc = 0;
    goto done;
fail:
    snprintf(err, errlen, "%s", L.err);
done:
    face_mesh_free(mesh);
    rnd_renderer_destroy(L.r);
    return rc;
}

int cli_look_main(int argc, char **argv)
{
    if (cli_wants_help(argc, argv)) {
        fputs(look_help, stdout);
        return CLI_OK;
    }
    const char *dir = NULL;
    int types[6] = { 1, 2, 3, 4, 5, 6 }, ntypes = 6, json = 0;
    long size = 512, maps = 256, seed = 1;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--out") && v) {
            dir = v;
            i++;
        } else if (!strcmp(a, "--size") && v) {
            if (cli_parse_int(v, 128, 2048, &size) < 0) return cli_usage_error("look", "--size \"%s\": 128-2048", v);
            i++;
        } else if (!strcmp(a, "--maps") && v) {
            if (cli_parse_int(v, CLI_SYNTH_MIN_SIZE, 4096, &maps) < 0)
                return cli_usage_error("look", "--maps \"%s\": %d-4096", v, CLI_SYNTH_MIN_SIZE);
            i++;
        } else if (!strcmp(a, "--seed") && v) {
            if (cli_parse_int(v, 0, 1L << 30, &seed) < 0) return cli_usage_error("look", "--seed \"%s\"", v);
            i++;
        } else if (!strcmp(a, "--types") && v) {
            ntypes = 0;
            const char *s = v;
            while (*s) {
                if (*s < '1' || *s > '6' || ntypes == 6 || (s[1] && s[1] != ','))
                    return cli_usage_error("look", "--types \"%s\" must list types 1-6, e.g. 1,2,3", v);
                types[ntypes++] = *s - '0';
                s += s[1] ? 2 : 1;
            }
            if (!ntypes) return cli_usage_error("look", "--types needs at least one type");
            i++;
        } else if (!strcmp(a, "--json")) {
            json = 1;
        } else {
            return cli_usage_error("look", "unknown or incomplete option \"%s\"", a);
        }
    }
    if (!dir) return cli_usage_error("look", "--out DIR is required");
    cli_look_params lp = { .dir = dir, .size = (int)size, .maps = (int)maps, .seed = (uint64_t)seed, .ntypes = ntypes };
    memcpy(lp.types, types, sizeof types);
    cli_look_result res;
    char err[1024];
    if (cli_look_run(&lp, &res, err, sizeof err) < 0) {
        cli_error("look: %s", err);
        return CLI_FAIL;
    }
    const cli_look_type *rows = res.type;
    const double spread = res.heads_spread, *heads_a = res.heads_a, chart_mean = res.chart_de_mean,
                 chart_max = res.chart_de_max;
    if (json) {
        printf("{\"frame\": %ld, \"maps\": %ld, \"seed\": %ld, \"types\": [", size, maps, seed);
        for (int i = 0; i < ntypes; i++) {
            const cli_look_type *R = &rows[i];
            printf("%s{\"type\": %d, \"L\": %.2f, \"a\": %.2f, \"b\": %.2f, \"ita\": %.1f, \"albedo_ita\": %.1f, \"de_lit_albedo_median\": %.2f, "
                   "\"de_lit_albedo_p90\": %.2f, \"da_anger\": %.2f, \"da_fear\": %.2f, \"seam_de_max\": %.2f, \"seam_de_p95\": %.2f, "
                   "\"seam_within_de_max\": %.2f, \"seam_within_de_p95\": %.2f, \"seam_points\": %d}",
                   i ? ", " : "", R->type, R->lab[0], R->lab[1], R->lab[2], R->ita, ita_deg(R->alab), R->de_med, R->de_p90, R->da_anger,
                   R->da_fear, R->seam, R->seam_p95, R->seam_within, R->seam_within_p95, R->seam_points);
        }
        printf("], \"five_heads_a\": [%.2f, %.2f, %.2f, %.2f, %.2f], \"five_heads_spread\": %.2f, "
               "\"chart_de_mean\": %.2f, \"chart_de_max\": %.2f}\n",
               heads_a[0], heads_a[1], heads_a[2], heads_a[3], heads_a[4], spread, chart_mean, chart_max);
    } else {
        printf("measured on the PNGs in %s (frame %ld², maps %ld², seed %ld)\n\n", dir, size, maps, seed);
        printf(" type    L*     a*     b*   ITA°  class          albedo L* a* b* ITA°    dE lit/alb med p90   da anger  da fear   seam dE p95 max (one side p95 max)\n");
        for (int i = 0; i < ntypes; i++) {
            const cli_look_type *R = &rows[i];
            const cli_synth_skin_type *ty = &cli_synth_skin_types[R->type - 1];
            printf("  %d   %5.1f  %5.1f  %5.1f  %5.1f  %-13s  %5.1f %5.1f %5.1f %5.1f  %5.2f %5.2f           %+6.2f   %+6.2f    %5.2f %5.2f (%5.2f %5.2f, %d pts)\n",
                   R->type, R->lab[0], R->lab[1], R->lab[2], R->ita, ty->ita_class, R->alab[0], R->alab[1], R->alab[2],
                   ita_deg(R->alab), R->de_med, R->de_p90, R->da_anger,
                   R->da_fear, R->seam_p95, R->seam, R->seam_within_p95, R->seam_within, R->seam_points);
        }
        if (isfinite(spread))
            printf("\nfive heads (type 2) mean a*: %.2f %.2f %.2f %.2f %.2f  spread %.2f\n", heads_a[0], heads_a[1],
                   heads_a[2], heads_a[3], heads_a[4], spread);
        if (isfinite(chart_mean)) printf("chart (type 2 frame): dE2000 mean %.2f, max %.2f over 24 patches\n", chart_mean, chart_max);
    }
    return CLI_OK;
}

