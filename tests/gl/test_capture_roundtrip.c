/* `blush capture` on rendered frames, where the truth is known: synthetic
 * subjects of skin types 1, 3 and 5 rendered at 768² (`blush render`), the
 * landmarks from the mesh projected with the renderer's own camera, then
 * captured and compared with the subject's own maps on the covered texels:
 * Pearson r of hemoglobin >= 0.9, median relative error <= 25 %, coverage
 * >= 50 % of the face tile from one frontal frame and >= 75 % from three
 * (yaw 0 and ±25°). */
#include "test.h"

#include "cli.h"
#include "face.h"
#include "rig.h"
#include "rnd.h"
#include "synth.h"

#define CAP 128

static const char *tmp(const char *name)
{
    static char buf[8][700];
    static int k;
    k = (k + 1) % 8;
    snprintf(buf[k], sizeof buf[k], "%s/%s", test_tmpdir(), name);
    return buf[k];
}

/* The 68 mesh landmarks where the renderer draws them. */
static void write_landmarks(const face_mesh *m, int yaw, const char *path)
{
    rnd_view v = { .width = 768, .height = 768, .yaw_deg = (float)yaw };
    FILE *f = fopen(path, "w");
    ASSERT(f != NULL);
    for (int i = 0; i < FACE_MESH_LANDMARKS; i++) {
        float x, y;
        ASSERT_OK(rnd_view_project(&v, 1, 0, m->prim[FACE_MESH_FACE].positions + 3 * m->landmarks[i], &x, &y));
        fprintf(f, "%.3f %.3f\n", x, y);
    }
    fclose(f);
}

static void render(const char *subj, int yaw, const char *png)
{
    char ys[16];
    snprintf(ys, sizeof ys, "%d", yaw);
    char *a[] = { "render", (char *)subj, "--size", "768x768", "--yaw", ys, "--out", (char *)png };
    ASSERT_EQ_INT(cli_render_main(8, a), CLI_OK);
}

typedef struct cmp {
    double r_hb, rel_hb, r_mel, rel_mel, coverage;
} cmp;

static int cmp_d(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static void compare(const char *subj, const char *cap, cmp *out)
{
    rig_error err;
    rig_subject *s = NULL;
    ASSERT_OK(rig_subject_read(subj, &s, &err));
    rig_channel_req req[3] = { { "hemoglobin", 0, 0, 0 }, { "melanin", 0, 0, 0 }, { "coverage", 0, 0, 0 } };
    rig_map mp[3];
    if (rig_exr_read_channels(cap, req, 3, mp, &err) < 0) test_fail_at(__FILE__, __LINE__, "%s", err.msg);
    int S = mp[0].width;
    size_t n = (size_t)S * S;
    float *th = malloc(sizeof(float) * n), *tm = malloc(sizeof(float) * n);
    ASSERT(th && tm);
    ASSERT_OK(rig_resample(s->neutral, s->width, s->height, th, S, S));
    ASSERT_OK(rig_resample(s->melanin, s->width, s->height, tm, S, S));
    /* The tile's chart texels: the coverage share's denominator. */
    face_mesh *m = NULL;
    char e2[512];
    ASSERT_OK(face_mesh_load(face_mesh_default_path(), &m, e2, sizeof e2));
    uint8_t *chart = malloc(n);
    int nchart = face_mesh_rasterize_uv(m, FACE_MESH_FACE, S, S, NULL, NULL, chart);
    ASSERT(nchart > 0);
    double *rel = malloc(sizeof(double) * n);
    for (int pass = 0; pass < 2; pass++) {
        const float *c = mp[pass].data, *t = pass ? tm : th;
        double sx = 0, sy = 0, sxx = 0, syy = 0, sxy = 0;
        size_t k = 0;
        for (size_t i = 0; i < n; i++) {
            if (!(mp[2].data[i] > 0) || !chart[i]) continue;
            double x = c[i], y = t[i];
            sx += x, sy += y, sxx += x * x, syy += y * y, sxy += x * y;
            rel[k++] = fabs(x - y) / y;
        }
        double r = (sxy - sx * sy / k) / sqrt((sxx - sx * sx / k) * (syy - sy * sy / k));
        qsort(rel, k, sizeof *rel, cmp_d);
        if (pass == 0) out->r_hb = r, out->rel_hb = rel[k / 2], out->coverage = (double)k / nchart;
        else out->r_mel = r, out->rel_mel = rel[k / 2];
    }
    free(rel);
    free(chart);
    face_mesh_free(m);
    free(th);
    free(tm);
    for (int i = 0; i < 3; i++) rig_map_free(&mp[i]);
    rig_subject_free(s);
}

static void make_subject(int type, const char *dir)
{
    char err[512];
    cli_synth_params p = { .size = 256, .seed = (uint64_t)(40 + type), .skin_type = type };
    if (cli_synth_write(dir, &p, NULL, err, sizeof err) < 0) test_fail_at(__FILE__, __LINE__, "%s", err);
}

static void frontal(int type)
{
    char dir[700], subj[800];
    snprintf(dir, sizeof dir, "%s/type%d", test_tmpdir(), type);
    make_subject(type, dir);
    snprintf(subj, sizeof subj, "%s/subject.exr", dir);
    face_mesh *m = NULL;
    char e2[512];
    ASSERT_OK(face_mesh_load(face_mesh_default_path(), &m, e2, sizeof e2));
    write_landmarks(m, 0, tmp("lm0.txt"));
    face_mesh_free(m);
    render(subj, 0, tmp("f0.png"));
    char *a[] = { "capture", (char *)tmp("f0.png"), "--landmarks", (char *)tmp("lm0.txt"), "--size", "128",
                  "--out", (char *)tmp("cap.exr"), "--quiet" };
    ASSERT_EQ_INT(cli_capture_main(9, a), CLI_OK);
    cmp c;
    compare(subj, tmp("cap.exr"), &c);
    printf("skin type %d, one frontal frame: coverage %.1f %%, hemoglobin r %.3f, median rel. error %.1f %%; "
           "melanin r %.3f, median rel. error %.1f %%\n",
           type, 100 * c.coverage, c.r_hb, 100 * c.rel_hb, c.r_mel, 100 * c.rel_mel);
    ASSERT(c.coverage >= 0.50);
    ASSERT(c.r_hb >= 0.9);
    ASSERT(c.rel_hb <= 0.25);
}

static void test_type1_frontal(void) { frontal(1); }
static void test_type3_frontal(void) { frontal(3); }
static void test_type5_frontal(void) { frontal(5); }

static void test_type3_three_views(void)
{
    char dir[700], subj[800];
    snprintf(dir, sizeof dir, "%s/type3", test_tmpdir());
    make_subject(3, dir);
    snprintf(subj, sizeof subj, "%s/subject.exr", dir);
    face_mesh *m = NULL;
    char e2[512];
    ASSERT_OK(face_mesh_load(face_mesh_default_path(), &m, e2, sizeof e2));
    static const int yaws[3] = { 0, -25, 25 };
    char png[3][64], lm[3][64];
    for (int i = 0; i < 3; i++) {
        snprintf(png[i], sizeof png[i], "v%d.png", i);
        snprintf(lm[i], sizeof lm[i], "v%d.txt", i);
        write_landmarks(m, yaws[i], tmp(lm[i]));
        render(subj, yaws[i], tmp(png[i]));
    }
    face_mesh_free(m);
    char p0[700], p1[700], p2[700], l0[700], l1[700], l2[700];
    snprintf(p0, sizeof p0, "%s", tmp(png[0]));
    snprintf(p1, sizeof p1, "%s", tmp(png[1]));
    snprintf(p2, sizeof p2, "%s", tmp(png[2]));
    snprintf(l0, sizeof l0, "%s", tmp(lm[0]));
    snprintf(l1, sizeof l1, "%s", tmp(lm[1]));
    snprintf(l2, sizeof l2, "%s", tmp(lm[2]));
    char *a[] = { "capture", p0, p1, p2, "--landmarks", l0, "--landmarks", l1, "--landmarks", l2,
                  "--size", "128", "--out", (char *)tmp("cap3.exr"), "--quiet" };
    ASSERT_EQ_INT(cli_capture_main(15, a), CLI_OK);
    cmp c;
    compare(subj, tmp("cap3.exr"), &c);
    printf("skin type 3, three frames (yaw 0, -25, 25): coverage %.1f %%, hemoglobin r %.3f, median rel. error "
           "%.1f %%; melanin r %.3f, median rel. error %.1f %%\n",
           100 * c.coverage, c.r_hb, 100 * c.rel_hb, c.r_mel, 100 * c.rel_mel);
    ASSERT(c.coverage >= 0.75);
    ASSERT(c.r_hb >= 0.9);
    ASSERT(c.rel_hb <= 0.25);
}

static const test_case cases[] = {
    TEST(test_type1_frontal),
    TEST(test_type3_frontal),
    TEST(test_type5_frontal),
    TEST(test_type3_three_views),
    { 0 },
};

int main(int argc, char **argv) { return test_main(cases, argc, argv); }
