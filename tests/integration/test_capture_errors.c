/* `blush capture` on bad photos, as a user would run it: no face, two
 * faces, a face too small, landmarks off the image, a grey and a
 * one-colour image, a 16-bit PNG, a CMYK JPEG, truncated PNG and JPEG
 * files. Each fails with exit 1, a message naming the photo and what is
 * wrong, and leaves nothing behind (no map, no temporary). Then a good
 * capture of a real portrait, `blush infer` on the map it wrote, and a
 * rendered image sequence inferred to a take. */
#include <dirent.h>
#include <math.h>
#include <stdarg.h>
#include <sys/stat.h>
#include <turbojpeg.h>
#include <zlib.h>

#include "rig.h"
#include "test.h"

static char *tmp(const char *name)
{
    static char buf[16][700];
    static int k;
    char *b = buf[k++ % 16];
    snprintf(b, 700, "%s/%s", test_tmpdir(), name);
    return b;
}

static int blush(char *out, size_t outlen, const char *fmt, ...) __attribute__((format(printf, 3, 4)));
static int blush(char *out, size_t outlen, const char *fmt, ...)
{
    char bin[512], args[4000], cmd[5000];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(args, sizeof args, fmt, ap);
    va_end(ap);
    snprintf(cmd, sizeof cmd, "'%s' %s 2>&1", test_bin_path("blush", bin, sizeof bin), args);
    return test_run_cmd(cmd, out, outlen);
}

/* Only the inputs are in the folder: no map, no preview, no temporary. */
static void assert_nothing_written(void)
{
    DIR *d = opendir(test_tmpdir());
    ASSERT(d != NULL);
    struct dirent *e;
    while ((e = readdir(d)))
        if (strstr(e->d_name, "out") || strstr(e->d_name, ".tmp"))
            test_fail_at(__FILE__, __LINE__, "left behind: %s", e->d_name);
    closedir(d);
}

static void expect_refused(const char *photo, const char *extra, const char *what)
{
    static char out[16384];
    int rc = blush(out, sizeof out, "capture '%s' %s --out '%s' --preview '%s' --size 64 --quiet", photo, extra,
                   tmp("out.exr"), tmp("out.png"));
    printf("%s -> exit %d: %s", photo, rc, out);
    ASSERT_EQ_INT(rc, 1);
    const char *base = strrchr(photo, '/');
    ASSERT(strstr(out, base ? base + 1 : photo) != NULL);
    if (!strstr(out, what)) test_fail_at(__FILE__, __LINE__, "expected \"%s\" in: %s", what, out);
    assert_nothing_written();
}

static void write_png8(const char *path, int w, int h, const uint8_t *rgb)
{
    rig_error e;
    ASSERT_OK(rig_png_write(path, w, h, 3, rgb, &e));
}

static void test_no_face(void)
{
    /* Colourful smooth blobs: skin-like colours, nothing face-like. */
    int w = 320, h = 320;
    uint8_t *p = malloc((size_t)w * h * 3);
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++) {
            uint8_t *q = p + 3 * ((size_t)y * w + x);
            q[0] = (uint8_t)(180 + 60 * sin(x * 0.03));
            q[1] = (uint8_t)(120 + 50 * cos(y * 0.05));
            q[2] = (uint8_t)(90 + 40 * sin((x + y) * 0.02));
        }
    write_png8(tmp("blobs.png"), w, h, p);
    free(p);
    expect_refused(tmp("blobs.png"), "", "no face found");
}

static void test_grey_and_one_colour(void)
{
    int w = 200, h = 200;
    uint8_t *p = malloc((size_t)w * h * 3);
    for (int i = 0; i < w * h; i++) p[3 * i] = p[3 * i + 1] = p[3 * i + 2] = (uint8_t)((i * 37) % 251);
    write_png8(tmp("grey.png"), w, h, p);
    for (int i = 0; i < w * h; i++) p[3 * i] = 200, p[3 * i + 1] = 150, p[3 * i + 2] = 120;
    write_png8(tmp("flat.png"), w, h, p);
    free(p);
    expect_refused(tmp("grey.png"), "", "grey");
    expect_refused(tmp("flat.png"), "", "one colour");
}

static void copy_prefix(const char *src, const char *dst, double share)
{
    FILE *f = fopen(src, "rb");
    ASSERT(f != NULL);
    static uint8_t buf[1 << 20];
    size_t n = fread(buf, 1, sizeof buf, f);
    fclose(f);
    f = fopen(dst, "wb");
    ASSERT(f != NULL);
    fwrite(buf, 1, (size_t)(n * share), f);
    fclose(f);
}

static void test_truncated(void)
{
    char src[700];
    copy_prefix(test_source_path("data/portraits/obama_face.jpg", src, sizeof src), tmp("cut.jpg"), 0.6);
    expect_refused(tmp("cut.jpg"), "", "truncated JPEG");
    copy_prefix(test_source_path("data/portraits/astronaut_face.png", src, sizeof src), tmp("cut.png"), 0.6);
    expect_refused(tmp("cut.png"), "", "truncated PNG");
}

static void put32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)(v >> 24), p[1] = (uint8_t)(v >> 16), p[2] = (uint8_t)(v >> 8), p[3] = (uint8_t)v;
}

static void chunk(FILE *f, const char *type, const uint8_t *data, uint32_t len)
{
    uint8_t hd[8];
    put32(hd, len);
    memcpy(hd + 4, type, 4);
    fwrite(hd, 1, 8, f);
    if (len) fwrite(data, 1, len, f);
    uint32_t c = (uint32_t)crc32(0, (const Bytef *)type, 4);
    if (len) c = (uint32_t)crc32(c, data, len);
    uint8_t cb[4];
    put32(cb, c);
    fwrite(cb, 1, 4, f);
}

static void test_16bit_png(void)
{
    int w = 64, h = 64;
    size_t raw_len = (size_t)h * (1 + (size_t)w * 6);
    uint8_t *raw = calloc(raw_len, 1);
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w * 3; x++) {
            uint16_t v = (uint16_t)(20000 + 300 * x + 100 * y + (x % 3) * 9000);
            raw[(size_t)y * (1 + w * 6) + 1 + 2 * x] = (uint8_t)(v >> 8);
            raw[(size_t)y * (1 + w * 6) + 2 + 2 * x] = (uint8_t)v;
        }
    uLongf zl = compressBound(raw_len);
    uint8_t *z = malloc(zl);
    ASSERT(compress2(z, &zl, raw, raw_len, 6) == Z_OK);
    FILE *f = fopen(tmp("deep.png"), "wb");
    fwrite("\x89PNG\r\n\x1a\n", 1, 8, f);
    uint8_t ihdr[13];
    put32(ihdr, (uint32_t)w);
    put32(ihdr + 4, (uint32_t)h);
    ihdr[8] = 16, ihdr[9] = 2, ihdr[10] = 0, ihdr[11] = 0, ihdr[12] = 0;
    chunk(f, "IHDR", ihdr, 13);
    chunk(f, "IDAT", z, (uint32_t)zl);
    chunk(f, "IEND", NULL, 0);
    fclose(f);
    free(raw);
    free(z);
    expect_refused(tmp("deep.png"), "", "16-bit PNG");
}

static void test_cmyk_jpeg(void)
{
    int w = 64, h = 64;
    uint8_t *p = malloc((size_t)w * h * 4);
    for (int i = 0; i < w * h; i++) p[4 * i] = 20, p[4 * i + 1] = 80, p[4 * i + 2] = 90, p[4 * i + 3] = (uint8_t)i;
    tjhandle t = tjInitCompress();
    unsigned char *jpg = NULL;
    unsigned long len = 0;
    ASSERT(tjCompress2(t, p, w, 0, h, TJPF_CMYK, &jpg, &len, TJSAMP_444, 90, 0) == 0);
    FILE *f = fopen(tmp("cmyk.jpg"), "wb");
    fwrite(jpg, 1, len, f);
    fclose(f);
    tjFree(jpg);
    tjDestroy(t);
    free(p);
    expect_refused(tmp("cmyk.jpg"), "", "CMYK JPEG");
}

static void write_landmarks(const char *path, double scale, double dx, int off)
{
    /* A plausible face layout: the real portrait's own landmarks, scaled. */
    static const double eyes[2][2] = { { 70, 120 }, { 140, 120 } };
    FILE *f = fopen(path, "w");
    for (int i = 0; i < 68; i++) {
        double x = 105 + (i % 17 - 8) * 6, y = 100 + (i / 17) * 25;
        if (i == 36) x = eyes[0][0], y = eyes[0][1];
        if (i == 45) x = eyes[1][0], y = eyes[1][1];
        x = 105 + (x - 105) * scale + dx;
        y = 130 + (y - 130) * scale;
        if (i == off) x = -40;
        fprintf(f, "%.2f %.2f\n", x, y);
    }
    fclose(f);
}

static void test_landmark_problems(void)
{
    char src[700], extra[1600];
    test_source_path("data/portraits/biden_face.jpg", src, sizeof src);
    write_landmarks(tmp("tiny.txt"), 0.1, 0, -1);
    snprintf(extra, sizeof extra, "--landmarks '%s'", tmp("tiny.txt"));
    expect_refused(src, extra, "too small");
    write_landmarks(tmp("off.txt"), 1, 0, 12);
    snprintf(extra, sizeof extra, "--landmarks '%s'", tmp("off.txt"));
    expect_refused(src, extra, "landmark 12 at (-40.0");
    FILE *f = fopen(tmp("short.txt"), "w");
    fprintf(f, "1 2\n3 4\n");
    fclose(f);
    snprintf(extra, sizeof extra, "--landmarks '%s'", tmp("short.txt"));
    expect_refused(src, extra, "4 numbers, expected 68");
}

static void test_two_faces(void)
{
    static char out[16384];
    char subj[700];
    snprintf(subj, sizeof subj, "%s/s", test_tmpdir());
    ASSERT_EQ_INT(blush(out, sizeof out, "synth --out '%s' --size 64 --quiet", subj), 0);
    ASSERT_EQ_INT(blush(out, sizeof out, "render '%s/subject.exr' --heads 2 --size 900x450 --out '%s'", subj,
                        tmp("two.png")),
                  0);
    expect_refused(tmp("two.png"), "", "2 faces found");
}

/* A real portrait captures, and the map goes straight into infer (and
 * would into build/transfer/upload: the same hemoglobin and melanin). */
static void test_portrait_then_infer(void)
{
    static char out[65536];
    char src[700], subj[700];
    test_source_path("data/portraits/astronaut_face.png", src, sizeof src);
    int rc = blush(out, sizeof out, "capture '%s' --out '%s' --size 64 --json --quiet", src, tmp("a.exr"));
    printf("%s", out);
    ASSERT_EQ_INT(rc, 0);
    ASSERT(strstr(out, "\"reprojection_rms_px\"") != NULL);
    rig_error e;
    rig_channel_req req[3] = { { "hemoglobin", 0, 0, 1 }, { "melanin", 0, 0, 1 }, { "coverage", 0, 0, 1 } };
    rig_map m[3];
    ASSERT_OK(rig_exr_read_channels(tmp("a.exr"), req, 3, m, &e));
    size_t cov = 0;
    for (int i = 0; i < 64 * 64; i++) cov += m[2].data[i] > 0;
    ASSERT(cov > 64 * 64 / 5);
    for (int i = 0; i < 3; i++) rig_map_free(&m[i]);
    snprintf(subj, sizeof subj, "%s/s", test_tmpdir());
    ASSERT_EQ_INT(blush(out, sizeof out, "synth --out '%s' --size 64 --quiet", subj), 0);
    ASSERT_EQ_INT(blush(out, sizeof out, "transfer '%s/subject.exr' --neutral '%s' --out '%s'", subj, tmp("a.exr"),
                        tmp("actor.exr")),
                  0);
    ASSERT_EQ_INT(blush(out, sizeof out, "eval '%s' --set anger=0.7 --global-scale 1.2 --out '%s'", tmp("actor.exr"),
                        tmp("m.exr")),
                  0);
    ASSERT_EQ_INT(blush(out, sizeof out, "infer '%s' '%s' --json", tmp("actor.exr"), tmp("m.exr")), 0);
    printf("%s", out);
    ASSERT(strstr(out, "\"dominant\": \"anger\"") != NULL);
    ASSERT(strstr(out, "\"anger\": 0.70000") != NULL);
}


/* --reference: the rest photo's calibration and shapes hold for the
 * photos. The photo as its own reference gives the same colour answer as
 * without one (the same balance, now fixed) and no deformation at all
 * (its shapes are the baseline); a map with --reference is refused. */
static void test_infer_reference(void)
{
    static char out[65536], ref[65536];
    char src[700], subj[700];
    test_source_path("data/portraits/astronaut_face.png", src, sizeof src);
    snprintf(subj, sizeof subj, "%s/sr", test_tmpdir());
    ASSERT_EQ_INT(blush(out, sizeof out, "capture '%s' --out '%s' --size 64 --quiet", src, tmp("ra.exr")), 0);
    ASSERT_EQ_INT(blush(out, sizeof out, "synth --out '%s' --size 64 --quiet", subj), 0);
    ASSERT_EQ_INT(blush(out, sizeof out, "transfer '%s/subject.exr' --neutral '%s' --out '%s'", subj, tmp("ra.exr"),
                        tmp("ractor.exr")),
                  0);
    ASSERT_EQ_INT(blush(out, sizeof out, "infer '%s' '%s' --size 64 --json", tmp("ractor.exr"), src), 0);
    ASSERT_EQ_INT(blush(ref, sizeof ref, "infer '%s' '%s' --size 64 --reference '%s' --json", tmp("ractor.exr"), src,
                        src),
                  0);
    const char *c0 = strstr(out, "\"colour\""), *d0 = strstr(out, "\"deformation\"");
    const char *c1 = strstr(ref, "\"colour\""), *d1 = strstr(ref, "\"deformation\"");
    ASSERT(c0 && d0 && c1 && d1 && d0 > c0 && d1 > c1);
    ASSERT_EQ_INT((int)(d1 - c1), (int)(d0 - c0));
    ASSERT(memcmp(c0, c1, (size_t)(d0 - c0)) == 0);
    /* Every deformation weight 0 against its own baseline; without the
     * reference the rest face reads a little smile or frown. */
    const char *w = strstr(d1, "\"weights\": {"), *end = w ? strchr(w, '}') : NULL;
    ASSERT(w && end);
    int nonzero_ref = 0, nonzero = 0;
    for (const char *p = strchr(w, ':') + 1; p && p < end; p = strchr(p + 1, ':')) nonzero_ref += atof(p + 1) != 0;
    w = strstr(d0, "\"weights\": {");
    end = w ? strchr(w, '}') : NULL;
    ASSERT(w && end);
    for (const char *p = strchr(w, ':') + 1; p && p < end; p = strchr(p + 1, ':')) nonzero += atof(p + 1) != 0;
    printf("deformation weights not 0: %d without --reference, %d with the photo as its own\n", nonzero, nonzero_ref);
    ASSERT_EQ_INT(nonzero_ref, 0);
    ASSERT(nonzero > 0);
    ASSERT(blush(out, sizeof out, "infer '%s' '%s' --reference '%s'", tmp("ractor.exr"), tmp("ra.exr"), src) == 2);
    ASSERT(strstr(out, "--reference is for photos") != NULL);
}

/* A video as an image sequence (`blush render --curves`: a rest face, then
 * a full smile) to a take that `blush-client play` reads: a header of the
 * subject's bases and global_scale, one row per frame, the smile read as
 * happiness above the rest face's (which the baseline makes 0). */
static void test_video_take(void)
{
    static char out[16384];
    char subj[700];
    snprintf(subj, sizeof subj, "%s/v", test_tmpdir());
    ASSERT_EQ_INT(blush(out, sizeof out, "synth --out '%s' --size 64 --quiet", subj), 0);
    FILE *f = fopen(tmp("take.csv"), "w");
    ASSERT(f != NULL);
    fprintf(f, "Timecode,BlendShapeCount,MouthSmileLeft,MouthSmileRight,CheekSquintLeft,CheekSquintRight\n"
               "00:00:00:00,61,0,0,0,0\n00:00:00:01,61,1,1,0.6,0.6\n");
    fclose(f);
    ASSERT_EQ_INT(blush(out, sizeof out, "render '%s/subject.exr' --curves '%s' --size 384x384 --out '%s'", subj,
                        tmp("take.csv"), tmp("frame.png")),
                  0);
    int rc = blush(out, sizeof out, "infer '%s/subject.exr' '%s' --take '%s' --cue deformation", subj,
                   tmp("frame_%06d.png"), tmp("inferred.csv"));
    printf("%s", out);
    ASSERT_EQ_INT(rc, 0);
    ASSERT(strstr(out, "2 frames") != NULL);
    f = fopen(tmp("inferred.csv"), "r");
    ASSERT(f != NULL);
    char line[1024];
    int rows = 0, happy_col = -1;
    double happy[2] = { -1, -1 };
    while (fgets(line, sizeof line, f)) {
        if (line[0] == '#') continue;
        if (!strncmp(line, "t,", 2)) {
            ASSERT(strstr(line, ",global_scale") != NULL);
            int col = 0;
            for (char *p = line, *tok; (tok = strsep(&p, ",\n")) != NULL; col++)
                if (!strcmp(tok, "happiness")) happy_col = col;
            continue;
        }
        int col = 0;
        for (char *p = line, *tok; (tok = strsep(&p, ",\n")) != NULL; col++)
            if (col == happy_col && rows < 2) happy[rows] = atof(tok);
        rows++;
    }
    fclose(f);
    printf("happiness: rest %.3f, smile %.3f\n", happy[0], happy[1]);
    ASSERT(happy_col > 0);
    ASSERT_EQ_INT(rows, 2);
    ASSERT_NEAR(happy[0], 0, 1e-6);
    ASSERT(happy[1] > 0.2);
}

/* A number after "key": in capture's --json (first occurrence). */
static double json_number(const char *json, const char *key)
{
    char pat[64];
    snprintf(pat, sizeof pat, "\"%s\":", key);
    const char *p = strstr(json, pat);
    return p ? atof(p + strlen(pat)) : NAN;
}

/* The warm-lit portrait (biden_face.jpg): the library's balance leaves a
 * fifth of the skin out of gamut and the tint read as blood everywhere;
 * the balance by gamut puts 85 % or more within 1 ΔE2000 and the lips
 * above the forehead. Texels whose brightness disagrees with their colour
 * are counted and dropped. */
static void test_portrait_balance(void)
{
    static char out[65536], lib[65536];
    char src[700];
    test_source_path("data/portraits/biden_face.jpg", src, sizeof src);
    ASSERT_EQ_INT(blush(out, sizeof out, "capture '%s' --out '%s' --size 64 --json --quiet --balance gamut", src, tmp("g.exr")),
                  0);
    ASSERT_EQ_INT(blush(lib, sizeof lib, "capture '%s' --out '%s' --size 64 --json --quiet --balance library", src,
                        tmp("l.exr")),
                  0);
    double g_in = json_number(out, "in_gamut"), l_in = json_number(lib, "in_gamut");
    double g_lf = json_number(out, "lips_forehead_hemoglobin"), l_lf = json_number(lib, "lips_forehead_hemoglobin");
    double inc = json_number(out, "inconsistent_texels");
    printf("balance by gamut: in gamut %.3f, lips/forehead %.2f; library's: %.3f, %.2f; inconsistent texels %.0f\n",
           g_in, g_lf, l_in, l_lf, inc);
    ASSERT(strstr(out, "\"balance\":\"gamut\"") != NULL);
    ASSERT(strstr(lib, "\"balance\":\"library\"") != NULL);
    ASSERT(g_in >= 0.85);
    ASSERT(g_in > l_in + 0.05);
    ASSERT(g_lf > 1.3);
    ASSERT(inc > 0);
    ASSERT(blush(out, sizeof out, "capture '%s' --out '%s' --balance bogus", src, tmp("x.exr")) == 2);
    ASSERT(strstr(out, "--balance \"bogus\" is not gamut or library") != NULL);
}

static const test_case cases[] = {
    TEST(test_no_face),
    TEST(test_grey_and_one_colour),
    TEST(test_truncated),
    TEST(test_16bit_png),
    TEST(test_cmyk_jpeg),
    TEST(test_landmark_problems),
    TEST(test_two_faces),
    TEST(test_portrait_then_infer),
    TEST(test_infer_reference),
    TEST(test_portrait_balance),
    TEST(test_video_take),
    { 0 },
};

int main(int argc, char **argv) { return test_main(cases, argc, argv); }
