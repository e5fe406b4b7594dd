/* Synthetic subjects (tools/synth/synth.c): determinism, physical ranges, and the
 * regional behaviour each target is meant to have (paper section 3.1). */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "face.h"
#include "synth.h"
#include "test.h"

#define N 256

static void gen(uint64_t seed, float warp, int size, cli_synth_maps *m)
{
    cli_synth_params p;
    memset(&p, 0, sizeof p);
    p.size = size;
    p.seed = seed;
    p.warp_px = warp;
    char err[1024];
    int rc = cli_synth_generate(&p, m, err, sizeof err);
    if (rc < 0) test_fail_at(__FILE__, __LINE__, "cli_synth_generate: %d %s", rc, err);
    ASSERT_EQ_INT(m->size, size);
}

/* Mean of map over face texels whose region weight exceeds thr. */
static double region_mean(const cli_synth_maps *m, const float *map, int region, float thr)
{
    double s = 0;
    long n = 0;
    size_t nn = (size_t)m->size * m->size;
    for (size_t i = 0; i < nn; i++)
        if (m->face_mask[i] && m->region[region].data[i] > thr) {
            s += map[i];
            n++;
        }
    if (n < 20) test_fail_at(__FILE__, __LINE__, "region %s has only %ld texels", cli_synth_region_names[region], n);
    return s / (double)n;
}

static double face_mean(const cli_synth_maps *m, const float *map)
{
    double s = 0;
    long n = 0;
    size_t nn = (size_t)m->size * m->size;
    for (size_t i = 0; i < nn; i++)
        if (m->face_mask[i]) {
            s += map[i];
            n++;
        }
    return s / (double)n;
}

/* Pearson correlation over the face texels. */
static float *local_mean(const float *map, int size);
/* Over the face charts, leaving out the lips and the window around them:
 * the lips' blood step is anatomy every subject shares (and the local mean
 * spreads it), so it would dominate. */
static double corr(const cli_synth_maps *m, const float *a, const float *b)
{
    double sa = 0, sb = 0, saa = 0, sbb = 0, sab = 0;
    long n = 0;
    size_t nn = (size_t)m->size * m->size;
    float *near_lips = local_mean(m->region[CLI_SYNTH_R_LIPS].data, m->size);
    for (size_t i = 0; i < nn; i++) {
        if (!m->face_mask[i] || !near_lips || near_lips[i] > 1e-3f) continue;
        sa += a[i];
        sb += b[i];
        saa += (double)a[i] * a[i];
        sbb += (double)b[i] * b[i];
        sab += (double)a[i] * b[i];
        n++;
    }
    free(near_lips);
    double ca = saa - sa * sa / n, cb = sbb - sb * sb / n, cab = sab - sa * sb / n;
    return cab / sqrt(ca * cb);
}

static int target_index(const char *name)
{
    for (int t = 0; t < CLI_SYNTH_NTARGETS; t++)
        if (!strcmp(cli_synth_target_names[t], name)) return t;
    test_fail_at(__FILE__, __LINE__, "no target %s", name);
}

/* Local mean at the model's default radius (the low-frequency part the
 * rig's bias stores). */
static float *local_mean(const float *map, int size)
{
    float *mu = malloc(sizeof(float) * size * size);
    ASSERT(mu != NULL);
    rig_error err;
    ASSERT_OK(rig_local_stats(map, size, size, rig_default_radius(size), NULL, mu, NULL, &err));
    return mu;
}

static void test_deterministic(void)
{
    cli_synth_maps a, b, c;
    gen(42, -1, 96, &a);
    gen(42, -1, 96, &b);
    gen(43, -1, 96, &c);
    size_t bytes = sizeof(float) * 96 * 96;
    ASSERT_EQ_INT(memcmp(a.hemoglobin.data, b.hemoglobin.data, bytes), 0);
    ASSERT_EQ_INT(memcmp(a.melanin.data, b.melanin.data, bytes), 0);
    for (int t = 0; t < CLI_SYNTH_NTARGETS; t++) ASSERT_EQ_INT(memcmp(a.targets[t].data, b.targets[t].data, bytes), 0);
    ASSERT_NE_INT(memcmp(a.hemoglobin.data, c.hemoglobin.data, bytes), 0);
    ASSERT_NE_INT(memcmp(a.melanin.data, c.melanin.data, bytes), 0);
    for (int t = 0; t < CLI_SYNTH_NTARGETS; t++) ASSERT_NE_INT(memcmp(a.targets[t].data, c.targets[t].data, bytes), 0);
    /* Different seeds differ substantially, not only in a few bits: by more
     * than 6 % of the blood level on average (the texture is relative to the
     * subject's base, so the bound is too). */
    double dsum = 0, hsum = 0;
    for (int i = 0; i < 96 * 96; i++) {
        dsum += fabs(a.hemoglobin.data[i] - c.hemoglobin.data[i]);
        hsum += a.hemoglobin.data[i];
    }
    ASSERT_GT(dsum, 0.06 * hsum);
    cli_synth_maps_free(&a);
    cli_synth_maps_free(&b);
    cli_synth_maps_free(&c);
}

static void test_ranges(void)
{
    cli_synth_maps m;
    gen(7, -1, N, &m);
    size_t n = (size_t)N * N;
    float hmin = 1, hmax = 0, mmin = 1, mmax = 0;
    double out_sum = 0;
    long out_n = 0;
    for (size_t i = 0; i < n; i++) {
        float h = m.hemoglobin.data[i], c = m.melanin.data[i];
        ASSERT(isfinite(h) && isfinite(c));
        hmin = fminf(hmin, h);
        hmax = fmaxf(hmax, h);
        mmin = fminf(mmin, c);
        mmax = fmaxf(mmax, c);
        for (int t = 0; t < CLI_SYNTH_NTARGETS; t++) {
            float v = m.targets[t].data[i];
            ASSERT(isfinite(v) && v > 0.0f && v <= 0.32f);
        }
        if (!m.face_mask[i]) {
            out_sum += h;
            out_n++;
        }
    }
    ASSERT_GT(hmin, 0.0);
    ASSERT_LE(hmax, 0.32);
    ASSERT_GT(mmin, 0.0);
    ASSERT_LE(mmax, 0.5);
    /* Typical values: the face's mean Chd above the type's base (regional
     * blood only adds on average) and inside the measured-skin fits' blood
     * range (docs/SKIN.md: 0.006–0.044 over all classes); Cm near the
     * default skin type's base range (sun-exposed parts and freckles add). */
    const cli_synth_skin_type *ty = &cli_synth_skin_types[CLI_SYNTH_DEFAULT_SKIN_TYPE - 1];
    double hf = face_mean(&m, m.hemoglobin.data), mf = face_mean(&m, m.melanin.data);
    ASSERT_GT(hf, ty->chd_lo);
    ASSERT_LT(hf, 0.044);
    ASSERT_GT(mf, 0.9 * ty->cm_lo);
    ASSERT_LT(mf, 1.6 * ty->cm_hi);
    /* Freckles: spots well above the smooth melanin. */
    ASSERT_GT(mmax, 1.5 * mf);
    /* Lips and cheeks more perfused than the face on average; the lips by
     * at least the lowest lips/forehead ratio unmixed from photographs. */
    ASSERT_GT(region_mean(&m, m.hemoglobin.data, CLI_SYNTH_R_LIPS, 0.5f), 2.5 * hf);
    ASSERT_GT(region_mean(&m, m.hemoglobin.data, CLI_SYNTH_R_CHEEK, 0.5f), hf);
    ASSERT_GT(region_mean(&m, m.hemoglobin.data, CLI_SYNTH_R_NOSE, 0.5f), hf);
    ASSERT_GT(region_mean(&m, m.hemoglobin.data, CLI_SYNTH_R_EARS, 0.5f), hf);
    /* Lips carry less melanin than the face. */
    ASSERT_LT(region_mean(&m, m.melanin.data, CLI_SYNTH_R_LIPS, 0.5f), mf);
    /* Outside the UV charts: a plausible value, not zero. */
    ASSERT_GT(out_n, 0);
    ASSERT_GT(out_sum / out_n, ty->chd_lo);
    ASSERT_LT(out_sum / out_n, 0.044);
    cli_synth_maps_free(&m);
}

static void test_regions_where_expected(void)
{
    /* The region weights are built from 3-D distances; check independently
     * in UV that the cheeks sit below the eyes and lateral to the nose, and
     * the periorbital region around the eye landmarks. */
    cli_synth_maps m;
    gen(7, 0, N, &m);
    char err[512];
    face_mesh *mesh = NULL;
    ASSERT_OK(face_mesh_load(face_mesh_default_path(), &mesh, err, sizeof err));
    const float *uv = mesh->prim[FACE_MESH_FACE].uvs;
    double eye_v = 0, eye_u_r = 0;
    for (int k = 36; k <= 41; k++) {
        eye_v += uv[2 * mesh->landmarks[k] + 1] / 6.0;
        eye_u_r += uv[2 * mesh->landmarks[k]] / 6.0;
    }
    double nose_u = uv[2 * mesh->landmarks[30]], mouth_v = uv[2 * mesh->landmarks[51] + 1];
    double cu = 0, cv = 0, cw = 0;
    for (int y = 0; y < N; y++)
        for (int x = 0; x < N / 2; x++) { /* the subject's right half of the tile */
            float w = m.region[CLI_SYNTH_R_CHEEK].data[y * N + x];
            if (w < 0.5f) continue;
            cu += w * (x + 0.5) / N;
            cv += w * (y + 0.5) / N;
            cw += w;
        }
    ASSERT_GT(cw, 10);
    cu /= cw;
    cv /= cw;
    ASSERT_GT(cv, eye_v);   /* below the eye (v grows downwards) */
    ASSERT_LT(cv, mouth_v); /* above the lips */
    ASSERT_LT(cu, nose_u - 0.05); /* lateral to the nose */
    /* The periorbital weight is high at the eye landmarks' UV. */
    int ex = (int)(eye_u_r * N), ey = (int)(eye_v * N);
    ASSERT_GT(m.region[CLI_SYNTH_R_PERIORBITAL].data[ey * N + ex], 0.8);
    face_mesh_free(mesh);
    cli_synth_maps_free(&m);
}

static void test_neutral_structure(void)
{
    cli_synth_maps m;
    gen(11, -1, N, &m);
    double po = region_mean(&m, m.hemoglobin.data, CLI_SYNTH_R_PERIORBITAL, 0.5f);
    double ck = region_mean(&m, m.hemoglobin.data, CLI_SYNTH_R_CHEEK, 0.5f);
    ASSERT_LT(po, ck);
    ASSERT_LT(po, face_mean(&m, m.hemoglobin.data));
    cli_synth_maps_free(&m);
}

static void test_expression_regions(void)
{
    for (uint64_t seed = 1; seed <= 3; seed++) {
        cli_synth_maps m;
        gen(seed, -1, N, &m);
        const float *H = m.hemoglobin.data;
        const float *hap = m.targets[target_index("happiness")].data;
        const float *ang = m.targets[target_index("anger")].data;
        const float *fea = m.targets[target_index("fear")].data;
        /* Smile raises the cheeks clearly (paper observation 2). */
        double ck_n = region_mean(&m, H, CLI_SYNTH_R_CHEEK, 0.5f);
        ASSERT_GT(region_mean(&m, hap, CLI_SYNTH_R_CHEEK, 0.5f), 1.2 * ck_n);
        /* Anger flushes forehead and cheeks. */
        ASSERT_GT(region_mean(&m, ang, CLI_SYNTH_R_FOREHEAD, 0.5f), 1.2 * region_mean(&m, H, CLI_SYNTH_R_FOREHEAD, 0.5f));
        ASSERT_GT(region_mean(&m, ang, CLI_SYNTH_R_CHEEK, 0.5f), 1.2 * ck_n);
        /* Fear drains, overall and in the cheeks. */
        ASSERT_LT(face_mean(&m, fea), 0.95 * face_mean(&m, H));
        ASSERT_LT(region_mean(&m, fea, CLI_SYNTH_R_CHEEK, 0.5f), ck_n);
        cli_synth_maps_free(&m);
    }
}

static void test_disgust_around_nose(void)
{
    cli_synth_maps m;
    gen(5, -1, N, &m);
    float *mn = local_mean(m.hemoglobin.data, N);
    float *md = local_mean(m.targets[target_index("disgust")].data, N);
    double near = 0, far = 0;
    long nn = 0, nf = 0;
    for (int i = 0; i < N * N; i++) {
        if (!m.face_mask[i]) continue;
        double d = fabs(md[i] - mn[i]);
        if (m.region[CLI_SYNTH_R_NOSE].data[i] > 0.5f) {
            near += d;
            nn++;
        } else if (m.region[CLI_SYNTH_R_NOSE].data[i] < 0.02f && m.region[CLI_SYNTH_R_NASOLABIAL].data[i] < 0.02f &&
                   m.region[CLI_SYNTH_R_GLABELLA].data[i] < 0.02f) {
            far += d;
            nf++;
        }
    }
    ASSERT_GT(nn, 50);
    ASSERT_GT(nf, 1000);
    near /= nn;
    far /= nf;
    /* The change lives at the nose: many times larger there than away. */
    ASSERT_GT(near, 0.01);
    ASSERT_GT(near, 5.0 * far);
    free(mn);
    free(md);
    cli_synth_maps_free(&m);
}

static void test_exercise_alcohol_differ(void)
{
    cli_synth_maps m;
    gen(9, -1, N, &m);
    float *mn = local_mean(m.hemoglobin.data, N);
    float *me = local_mean(m.targets[target_index("exercise")].data, N);
    float *ma = local_mean(m.targets[target_index("alcohol")].data, N);
    for (int i = 0; i < N * N; i++) {
        me[i] -= mn[i];
        ma[i] -= mn[i];
    }
    /* Both raise blood overall ... */
    ASSERT_GT(face_mean(&m, me), 0.005);
    ASSERT_GT(face_mean(&m, ma), 0.003);
    /* ... in clearly different places (observation 5). */
    double r = corr(&m, me, ma);
    ASSERT_LT(r, 0.8);
    /* Exercise leads in the forehead, alcohol at the nose. */
    ASSERT_GT(region_mean(&m, me, CLI_SYNTH_R_FOREHEAD, 0.5f), 2.0 * region_mean(&m, ma, CLI_SYNTH_R_FOREHEAD, 0.5f));
    ASSERT_GT(region_mean(&m, ma, CLI_SYNTH_R_NOSE, 0.5f), region_mean(&m, me, CLI_SYNTH_R_NOSE, 0.5f));
    free(mn);
    free(me);
    free(ma);
    cli_synth_maps_free(&m);
}

/* Detail (map minus its local mean) of every target against the neutral's. */
static double worst_detail_corr(const cli_synth_maps *m)
{
    float *mn = local_mean(m->hemoglobin.data, N);
    float *dn = malloc(sizeof(float) * N * N), *dt = malloc(sizeof(float) * N * N);
    ASSERT(dn && dt);
    for (int i = 0; i < N * N; i++) dn[i] = m->hemoglobin.data[i] - mn[i];
    double worst = 1;
    for (int t = 0; t < CLI_SYNTH_NTARGETS; t++) {
        float *mt = local_mean(m->targets[t].data, N);
        for (int i = 0; i < N * N; i++) dt[i] = m->targets[t].data[i] - mt[i];
        double r = corr(m, dn, dt);
        if (r < worst) worst = r;
        free(mt);
    }
    free(mn);
    free(dn);
    free(dt);
    return worst;
}

static void test_vascular_pattern_preserved(void)
{
    cli_synth_maps a, w;
    gen(13, 0, N, &a);  /* aligned */
    gen(13, -1, N, &w); /* default misregistration (1 px at 256) */
    /* Another subject shares the anatomy (lip and ear edges) but not the
     * vessels and mottling: the baseline a preserved pattern must beat. */
    cli_synth_maps o;
    gen(14, 0, N, &o);
    float *mo = local_mean(o.hemoglobin.data, N), *ma = local_mean(a.hemoglobin.data, N);
    for (int i = 0; i < N * N; i++) {
        mo[i] = o.hemoglobin.data[i] - mo[i];
        ma[i] = a.hemoglobin.data[i] - ma[i];
    }
    double other = corr(&a, ma, mo);
    free(mo);
    free(ma);
    cli_synth_maps_free(&o);
    double ra = worst_detail_corr(&a), rw = worst_detail_corr(&w);
    ASSERT_GT(ra, 0.85);
    ASSERT_GT(rw, 0.75);
    ASSERT_GT(rw, other + 0.3);
    /* The warp is real: the misaligned targets are not identical. */
    ASSERT_LT(rw, ra);
    ASSERT_NE_INT(memcmp(a.targets[0].data, w.targets[0].data, sizeof(float) * N * N), 0);
    /* The warp touches only the targets. */
    ASSERT_EQ_INT(memcmp(a.hemoglobin.data, w.hemoglobin.data, sizeof(float) * N * N), 0);
    cli_synth_maps_free(&a);
    cli_synth_maps_free(&w);
}

static void test_bad_params(void)
{
    cli_synth_params p;
    memset(&p, 0, sizeof p);
    cli_synth_maps m;
    char err[512];
    p.size = 8;
    ASSERT_EQ_INT(cli_synth_generate(&p, &m, err, sizeof err), RIG_ERANGE);
    ASSERT_STR_CONTAINS(err, "size 8");
    ASSERT(m.hemoglobin.data == NULL);
    p.size = 64;
    p.mesh = "/nonexistent/face.gltf";
    ASSERT(cli_synth_generate(&p, &m, err, sizeof err) < 0);
    ASSERT_STR_CONTAINS(err, "/nonexistent/face.gltf");
    p.mesh = NULL;
    p.warp_px = 100;
    ASSERT_EQ_INT(cli_synth_generate(&p, &m, err, sizeof err), RIG_ERANGE);
}

static int read_file(const char *path, char **buf, long *len)
{
    FILE *f = fopen(path, "rb");
    if (!f) return -1;
    fseek(f, 0, SEEK_END);
    *len = ftell(f);
    fseek(f, 0, SEEK_SET);
    *buf = malloc((size_t)*len + 1);
    size_t got = fread(*buf, 1, (size_t)*len, f);
    fclose(f);
    return got == (size_t)*len ? 0 : -1;
}

static void same_file(const char *d1, const char *d2, const char *rel)
{
    char p1[2200], p2[2200];
    snprintf(p1, sizeof p1, "%s/%s", d1, rel);
    snprintf(p2, sizeof p2, "%s/%s", d2, rel);
    char *a, *b;
    long la, lb;
    if (read_file(p1, &a, &la) < 0) test_fail_at(__FILE__, __LINE__, "cannot read %s", p1);
    if (read_file(p2, &b, &lb) < 0) test_fail_at(__FILE__, __LINE__, "cannot read %s", p2);
    ASSERT_GT(la, 0);
    ASSERT_EQ_INT(la, lb);
    ASSERT_EQ_INT(memcmp(a, b, (size_t)la), 0);
    free(a);
    free(b);
}

static void test_files(void)
{
    char d1[1024], d2[1024], err[1024];
    snprintf(d1, sizeof d1, "%s/a", test_tmpdir());
    snprintf(d2, sizeof d2, "%s/b", test_tmpdir());
    int rc = cli_synth_subject(d1, 64, 99, err, sizeof err);
    if (rc < 0) test_fail_at(__FILE__, __LINE__, "cli_synth_subject: %s", err);
    ASSERT_OK(cli_synth_subject(d2, 64, 99, err, sizeof err));
    const char *files[] = { "neutral.exr", "subject.exr", "neutral_hemoglobin.png", "neutral_melanin.png",
                            "targets/anger.exr", "targets/alcohol.exr", "targets/surprise.png" };
    for (size_t i = 0; i < sizeof files / sizeof files[0]; i++) same_file(d1, d2, files[i]);
    /* Read back what was written. */
    char path[1100];
    snprintf(path, sizeof path, "%s/neutral.exr", d1);
    rig_channel_req req[2] = { { "hemoglobin", 0, 0.0f, 0.32f }, { "melanin", 0, 0.0f, 0.5f } };
    rig_map maps[2];
    rig_error re;
    ASSERT_OK(rig_exr_read_channels(path, req, 2, maps, &re));
    ASSERT_EQ_INT(maps[0].width, 64);
    cli_synth_maps m;
    gen(99, -1, 64, &m);
    ASSERT_EQ_INT(memcmp(maps[0].data, m.hemoglobin.data, sizeof(float) * 64 * 64), 0);
    rig_map_free(&maps[0]);
    rig_map_free(&maps[1]);
    for (int t = 0; t < CLI_SYNTH_NTARGETS; t++) {
        snprintf(path, sizeof path, "%s/targets/%s.exr", d1, cli_synth_target_names[t]);
        rig_map tm;
        ASSERT_OK(rig_map_read(path, "hemoglobin", 0.0f, 0.32f, &tm, &re));
        ASSERT_EQ_INT(memcmp(tm.data, m.targets[t].data, sizeof(float) * 64 * 64), 0);
        rig_map_free(&tm);
    }
    cli_synth_maps_free(&m);
    snprintf(path, sizeof path, "%s/subject.exr", d1);
    rig_subject *s = NULL;
    if (rig_subject_read(path, &s, &re) < 0) test_fail_at(__FILE__, __LINE__, "rig_subject_read: %s", re.msg);
    ASSERT_EQ_INT(s->width, 64);
    ASSERT_EQ_INT(s->nbases, 8);
    for (int t = 0; t < CLI_SYNTH_NTARGETS; t++) ASSERT(rig_subject_find_basis(s, cli_synth_target_names[t]) >= 0);
    ASSERT(s->melanin != NULL);
    rig_subject_free(s);
    /* An output folder whose parent is missing is a clear error. */
    snprintf(path, sizeof path, "%s/missing/parent", test_tmpdir());
    ASSERT(cli_synth_subject(path, 64, 1, err, sizeof err) < 0);
    ASSERT_STR_CONTAINS(err, "missing/parent");
}

static void test_cli(void)
{
    char bin[1024], cmd[4096], out[8192];
    test_bin_path("blush", bin, sizeof bin);
    snprintf(cmd, sizeof cmd, "'%s' synth --help 2>&1", bin);
    ASSERT_EQ_INT(test_run_cmd(cmd, out, sizeof out), 0);
    ASSERT_STR_CONTAINS(out, "--out DIR");
    snprintf(cmd, sizeof cmd, "'%s' synth 2>&1", bin);
    ASSERT_EQ_INT(test_run_cmd(cmd, out, sizeof out), 2);
    ASSERT_STR_CONTAINS(out, "--out");
    snprintf(cmd, sizeof cmd, "'%s' synth --out %s/x --size 5 2>&1", bin, test_tmpdir());
    ASSERT_EQ_INT(test_run_cmd(cmd, out, sizeof out), 2);
    ASSERT_STR_CONTAINS(out, "--size");
    snprintf(cmd, sizeof cmd, "'%s' synth --out %s/x --seed -3 2>&1", bin, test_tmpdir());
    ASSERT_EQ_INT(test_run_cmd(cmd, out, sizeof out), 2);
    snprintf(cmd, sizeof cmd, "'%s' synth --out %s/x --bogus 2>&1", bin, test_tmpdir());
    ASSERT_EQ_INT(test_run_cmd(cmd, out, sizeof out), 2);
    snprintf(cmd, sizeof cmd, "'%s' synth --out %s/x --size 64 --seed 4 --mesh /nonexistent.gltf 2>&1", bin,
             test_tmpdir());
    ASSERT_EQ_INT(test_run_cmd(cmd, out, sizeof out), 1);
    ASSERT_STR_CONTAINS(out, "blush: ");
    ASSERT_STR_CONTAINS(out, "/nonexistent.gltf");
    snprintf(cmd, sizeof cmd, "'%s' synth --out %s/ok --size 64 --seed 4 2>&1", bin, test_tmpdir());
    ASSERT_EQ_INT(test_run_cmd(cmd, out, sizeof out), 0);
    struct stat st;
    snprintf(cmd, sizeof cmd, "%s/ok/subject.exr", test_tmpdir());
    ASSERT_EQ_INT(stat(cmd, &st), 0);
    snprintf(cmd, sizeof cmd, "%s/ok/targets/happiness.exr", test_tmpdir());
    ASSERT_EQ_INT(stat(cmd, &st), 0);
}

static const test_case cases[] = {
    TEST(test_deterministic),         TEST(test_ranges),
    TEST(test_regions_where_expected), TEST(test_neutral_structure),
    TEST(test_expression_regions),    TEST(test_disgust_around_nose),
    TEST(test_exercise_alcohol_differ), TEST(test_vascular_pattern_preserved),
    TEST(test_bad_params),            TEST(test_files),
    TEST(test_cli),                   { 0 },
};

int main(int argc, char **argv) { return test_main(cases, argc, argv); }
