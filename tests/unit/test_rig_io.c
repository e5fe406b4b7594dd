/* Map and subject files (INTERFACES.md): round trips, every input
 * compression and type, and every kind of bad file. */
#include <png.h> /* first: it must see <limits.h> before other headers redefine its checks */
#include <math.h>
#include <openexr.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "rigref.h"
#include "test.h"

/* Writes a single-part scanline file with any compression, pixel type and
 * data-window origin, straight through the Core API (not the project's
 * writer, so the reader is tested against independent files). */
static void write_custom(const char *path, int w, int h, int ox, int oy, const char *const *names,
                         float *const *planes, int n, exr_pixel_type_t type, exr_compression_t comp)
{
    exr_context_t ctx;
    exr_context_initializer_t init = EXR_DEFAULT_CONTEXT_INITIALIZER;
    ASSERT_EQ_INT(exr_start_write(&ctx, path, EXR_WRITE_FILE_DIRECTLY, &init), EXR_ERR_SUCCESS);
    int p;
    ASSERT_EQ_INT(exr_add_part(ctx, "", EXR_STORAGE_SCANLINE, &p), EXR_ERR_SUCCESS);
    ASSERT_EQ_INT(exr_initialize_required_attr_simple(ctx, p, w, h, comp), EXR_ERR_SUCCESS);
    exr_attr_box2i_t dw;
    dw.min.x = ox; dw.min.y = oy; dw.max.x = ox + w - 1; dw.max.y = oy + h - 1;
    ASSERT_EQ_INT(exr_set_data_window(ctx, p, &dw), EXR_ERR_SUCCESS);
    for (int c = 0; c < n; c++)
        ASSERT_EQ_INT(exr_add_channel(ctx, p, names[c], type, EXR_PERCEPTUALLY_LINEAR, 1, 1), EXR_ERR_SUCCESS);
    ASSERT_EQ_INT(exr_write_header(ctx), EXR_ERR_SUCCESS);
    int32_t lines;
    exr_get_scanlines_per_chunk(ctx, p, &lines);
    exr_encode_pipeline_t enc;
    int started = 0;
    for (int y = 0; y < h; y += lines) {
        exr_chunk_info_t ci;
        ASSERT_EQ_INT(exr_write_scanline_chunk_info(ctx, p, oy + y, &ci), EXR_ERR_SUCCESS);
        ASSERT_EQ_INT(started ? exr_encoding_update(ctx, p, &ci, &enc) : exr_encoding_initialize(ctx, p, &ci, &enc), EXR_ERR_SUCCESS);
        for (int c = 0; c < enc.channel_count; c++) {
            for (int k = 0; k < n; k++)
                if (!strcmp(names[k], enc.channels[c].channel_name))
                    enc.channels[c].encode_from_ptr = (const uint8_t *)(planes[k] + (size_t)y * w);
            enc.channels[c].user_bytes_per_element = 4;
            enc.channels[c].user_data_type = EXR_PIXEL_FLOAT;
            enc.channels[c].user_pixel_stride = 4;
            enc.channels[c].user_line_stride = 4 * w;
        }
        if (!started) ASSERT_EQ_INT(exr_encoding_choose_default_routines(ctx, p, &enc), EXR_ERR_SUCCESS);
        started = 1;
        ASSERT_EQ_INT(exr_encoding_run(ctx, p, &enc), EXR_ERR_SUCCESS);
    }
    exr_encoding_destroy(ctx, &enc);
    ASSERT_EQ_INT(exr_finish(&ctx), EXR_ERR_SUCCESS);
}

static char *tmp(const char *name)
{
    static char buf[8][512];
    static int k;
    char *b = buf[k++ % 8];
    snprintf(b, 512, "%s/%s", test_tmpdir(), name);
    return b;
}

static void test_map_reads_every_lossless_compression(void)
{
    int w = 37, h = 41;
    float *m = malloc(w * h * 4);
    ref_fill_map(m, w, h, 4, 0.05f, 0.03f);
    /* Coarse steps keep every chunk compressible: OpenEXR 3.1.5's Core
     * encoder corrupts HALF chunks it has to store uncompressed (checked
     * with the C++ reader), which would test the writer, not our reader. */
    for (int i = 0; i < w * h; i++) m[i] = roundf(m[i] * 64.0f) / 64.0f;
    const char *names[1] = { "hemoglobin" };
    float *planes[1] = { m };
    exr_compression_t comps[] = { EXR_COMPRESSION_NONE, EXR_COMPRESSION_RLE, EXR_COMPRESSION_ZIPS,
                                  EXR_COMPRESSION_ZIP, EXR_COMPRESSION_PIZ };
    for (unsigned c = 0; c < sizeof comps / sizeof comps[0]; c++)
        for (int half = 0; half <= 1; half++) {
            char *p = tmp("m.exr");
            write_custom(p, w, h, 5, -3, names, planes, 1, half ? EXR_PIXEL_HALF : EXR_PIXEL_FLOAT, comps[c]);
            rig_map out;
            rig_error err;
            if (rig_map_read(p, "hemoglobin", 0, 1, &out, &err) < 0)
                test_fail_at(__FILE__, __LINE__, "compression %d half %d: %s", comps[c], half, err.msg);
            ASSERT_EQ_INT(out.width, w);
            ASSERT_EQ_INT(out.height, h);
            for (int i = 0; i < w * h; i++) ASSERT_NEAR(out.data[i], m[i], half ? 1e-4 : 0);
            rig_map_free(&out);
        }
    free(m);
}

static void test_map_errors_name_file_channel_pixel(void)
{
    int w = 8, h = 6;
    float *m = calloc(w * h, 4), *g = calloc(w * h, 4);
    for (int i = 0; i < w * h; i++) m[i] = g[i] = 0.05f;
    rig_map out;
    rig_error err;
    const char *n1[1] = { "hemoglobin" }, *n2[1] = { "blood" };
    float *p1[1] = { m };
    char *p = tmp("bad.exr");

    m[3 * w + 5] = NAN;
    write_custom(p, w, h, 0, 0, n1, p1, 1, EXR_PIXEL_FLOAT, EXR_COMPRESSION_ZIP);
    ASSERT_EQ_INT(rig_map_read(p, "hemoglobin", 0, 1, &out, &err), RIG_ERANGE);
    ASSERT_STR_CONTAINS(err.msg, "bad.exr");
    ASSERT_STR_CONTAINS(err.msg, "\"hemoglobin\"");
    ASSERT_STR_CONTAINS(err.msg, "NaN at (5, 3)");
    ASSERT(out.data == NULL);

    m[3 * w + 5] = INFINITY;
    write_custom(p, w, h, 0, 0, n1, p1, 1, EXR_PIXEL_HALF, EXR_COMPRESSION_PIZ);
    ASSERT_EQ_INT(rig_map_read(p, "hemoglobin", 0, 1, &out, &err), RIG_ERANGE);
    ASSERT_STR_CONTAINS(err.msg, "infinity at (5, 3)");

    m[3 * w + 5] = 1.5f;
    write_custom(p, w, h, 0, 0, n1, p1, 1, EXR_PIXEL_FLOAT, EXR_COMPRESSION_ZIP);
    ASSERT_EQ_INT(rig_map_read(p, "hemoglobin", 0, 1, &out, &err), RIG_ERANGE);
    ASSERT_STR_CONTAINS(err.msg, "1.5 at (5, 3)");

    float *p2[1] = { g };
    write_custom(p, w, h, 0, 0, n2, p2, 1, EXR_PIXEL_FLOAT, EXR_COMPRESSION_ZIP);
    ASSERT_EQ_INT(rig_map_read(p, "hemoglobin", 0, 1, &out, &err), RIG_ENOTFOUND);
    ASSERT_STR_CONTAINS(err.msg, "no channel \"hemoglobin\"");
    ASSERT_STR_CONTAINS(err.msg, "blood");

    ASSERT_EQ_INT(rig_map_read(tmp("missing.exr"), "hemoglobin", 0, 1, &out, &err), RIG_EIO);
    ASSERT_STR_CONTAINS(err.msg, "missing.exr");

    FILE *f = fopen(p, "wb");
    fputs("this is not an EXR file at all", f);
    fclose(f);
    ASSERT_EQ_INT(rig_map_read(p, "hemoglobin", 0, 1, &out, &err), RIG_EFORMAT);
    ASSERT_STR_CONTAINS(err.msg, "bad.exr");
    free(m); free(g);
}

static long file_size(const char *p)
{
    struct stat st;
    return stat(p, &st) == 0 ? (long)st.st_size : -1;
}

/* Every truncation of a valid file is refused cleanly (no crash, no map). */
static void test_truncated_and_corrupt_files(void)
{
    int w = 64, h = 64;
    float *m = malloc(w * h * 4);
    ref_fill_map(m, w, h, 2, 0.05f, 0.03f);
    rig_exr_channel ch = { "hemoglobin", m };
    char *good = tmp("good.exr"), *cut = tmp("cut.exr");
    ASSERT_OK(rig_exr_write(good, w, h, &ch, 1, 0, NULL));
    long size = file_size(good);
    ASSERT_GT(size, 100);
    FILE *f = fopen(good, "rb");
    uint8_t *bytes = malloc((size_t)size);
    ASSERT_EQ_INT(fread(bytes, 1, (size_t)size, f), size);
    fclose(f);
    int refused = 0;
    for (long len = 0; len < size; len += (len < 400 ? 7 : 97)) {
        f = fopen(cut, "wb");
        fwrite(bytes, 1, (size_t)len, f);
        fclose(f);
        rig_map out;
        rig_error err;
        int rc = rig_map_read(cut, "hemoglobin", 0, 1, &out, &err);
        ASSERT(rc < 0);
        ASSERT_STR_CONTAINS(err.msg, "cut.exr");
        ASSERT(out.data == NULL);
        refused++;
    }
    ASSERT_GT(refused, 10);
    /* Flipped bytes in the compressed data: refused or decoded, never a crash. */
    for (long k = size / 2; k < size; k += size / 16) {
        uint8_t *c = malloc((size_t)size);
        memcpy(c, bytes, (size_t)size);
        c[k] ^= 0xA5;
        f = fopen(cut, "wb");
        fwrite(c, 1, (size_t)size, f);
        fclose(f);
        rig_map out;
        rig_error err;
        if (rig_map_read(cut, "hemoglobin", 0, 1, &out, &err) == 0) {
            for (int i = 0; i < w * h; i++) ASSERT(isfinite(out.data[i]));
            rig_map_free(&out);
        }
        free(c);
    }
    free(bytes);
    free(m);
}

static rig_subject *make_subject(int W, int H, int bw, int bh)
{
    rig_map n, mel, t[2];
    ASSERT_OK(rig_map_alloc(&n, W, H, NULL));
    ASSERT_OK(rig_map_alloc(&mel, W, H, NULL));
    ref_fill_map(n.data, W, H, 1, 0.05f, 0.03f);
    ref_fill_map(mel.data, W, H, 2, 0.1f, 0.05f);
    rig_target tg[2];
    const char *names[2] = { "happiness", "anger" };
    for (int i = 0; i < 2; i++) {
        ASSERT_OK(rig_map_alloc(&t[i], W, H, NULL));
        ref_fill_map(t[i].data, W, H, (unsigned)(3 + i), 0.06f, 0.03f);
        tg[i] = (rig_target){ names[i], &t[i] };
    }
    rig_build_params bp = { .radius = 2, .basis_width = bw, .basis_height = bh, .name = "roundtrip" };
    rig_subject *s = NULL;
    rig_error err;
    if (rig_subject_build(&n, &mel, tg, 2, &bp, NULL, &s, &err) < 0) test_fail_at(__FILE__, __LINE__, "%s", err.msg);
    rig_map_free(&n); rig_map_free(&mel); rig_map_free(&t[0]); rig_map_free(&t[1]);
    return s;
}

static void test_subject_round_trip(void)
{
    rig_subject *s = make_subject(48, 40, 12, 10);
    char *p = tmp("subject.exr");
    rig_error err;
    ASSERT_OK(rig_subject_write(p, s, &err));
    rig_subject *r = NULL;
    if (rig_subject_read(p, &r, &err) < 0) test_fail_at(__FILE__, __LINE__, "%s", err.msg);
    ASSERT_STR_EQ(r->name, "roundtrip");
    ASSERT_EQ_INT(r->width, 48);
    ASSERT_EQ_INT(r->height, 40);
    ASSERT_EQ_INT(r->basis_width, 12);
    ASSERT_EQ_INT(r->basis_height, 10);
    ASSERT_NEAR(r->radius, 2, 0);
    ASSERT_NEAR(r->epsilon, 1e-5, 1e-12);
    ASSERT_NEAR(r->scale_max, 8, 0);
    ASSERT_EQ_INT(r->nbases, 2);
    /* Channels come back sorted by name. */
    ASSERT_STR_EQ(r->basis_names[0], "anger");
    ASSERT_STR_EQ(r->basis_names[1], "happiness");
    ASSERT(memcmp(r->neutral, s->neutral, 48 * 40 * 4) == 0);
    ASSERT(memcmp(r->melanin, s->melanin, 48 * 40 * 4) == 0);
    ASSERT(memcmp(r->detail, s->detail, 48 * 40 * 4) == 0);
    int ia = rig_subject_find_basis(s, "anger");
    ASSERT(memcmp(r->dbias[0], s->dbias[ia], 120 * 4) == 0);
    ASSERT(memcmp(r->dscale[0], s->dscale[ia], 120 * 4) == 0);
    rig_subject_free(r);
    rig_subject_free(s);
}

/* OpenEXR's own C++ tools must read what we write (shared attributes such
 * as displayWindow have to agree across parts). */
static void test_subject_readable_by_openexr_tools(void)
{
    rig_subject *s = make_subject(40, 24, 10, 6);
    char *p = tmp("subject.exr");
    ASSERT_OK(rig_subject_write(p, s, NULL));
    char cmd[1024], out[16384];
    snprintf(cmd, sizeof cmd, "exrheader '%s' 2>&1", p);
    int rc = test_run_cmd(cmd, out, sizeof out);
    if (rc != 0) test_fail_at(__FILE__, __LINE__, "exrheader failed (%d): %s", rc, out);
    ASSERT_STR_CONTAINS(out, "blushRadius");
    ASSERT_STR_CONTAINS(out, "happiness.dscale");
    ASSERT_STR_CONTAINS(out, "neutral");
    rig_subject_free(s);
}

static void test_subject_validation(void)
{
    rig_subject *s = make_subject(16, 16, 4, 4);
    char *p = tmp("s.exr");
    rig_error err;
    rig_subject *r = NULL;
    /* A NaN in a basis channel is named with its part, channel and texel. */
    s->dscale[1][4 * 2 + 3] = NAN;
    ASSERT_OK(rig_subject_write(p, s, NULL));
    ASSERT_EQ_INT(rig_subject_read(p, &r, &err), RIG_ERANGE);
    ASSERT_STR_CONTAINS(err.msg, "part \"basis\"");
    ASSERT_STR_CONTAINS(err.msg, "anger.dscale");
    ASSERT_STR_CONTAINS(err.msg, "(3, 2)");
    ASSERT(r == NULL);
    /* A map file is not a subject file. */
    float m[4] = { 0.1f, 0.1f, 0.1f, 0.1f };
    rig_exr_channel ch = { "hemoglobin", m };
    ASSERT_OK(rig_exr_write(p, 2, 2, &ch, 1, 0, NULL));
    ASSERT_EQ_INT(rig_subject_read(p, &r, &err), RIG_EFORMAT);
    ASSERT_STR_CONTAINS(err.msg, "neutral");
    /* ... and is named as what it is, with its size and channels. */
    ASSERT_STR_CONTAINS(err.msg, "this is a map file (2x2, channels hemoglobin), not a subject");
    rig_subject_free(s);
}

/* A failed write leaves whatever was there before. */
static void test_failed_write_keeps_old_file(void)
{
    float m[4] = { 0.1f, 0.2f, 0.3f, 0.4f };
    rig_exr_channel ch = { "hemoglobin", m };
    char *p = tmp("keep.exr");
    ASSERT_OK(rig_exr_write(p, 2, 2, &ch, 1, 0, NULL));
    long before = file_size(p);
    rig_exr_channel bad = { "hemoglobin", NULL };
    ASSERT(rig_exr_write(p, 2, 2, &bad, 1, 0, NULL) < 0);
    ASSERT(rig_exr_write("/nonexistent-dir/x.exr", 2, 2, &ch, 1, 0, NULL) < 0);
    ASSERT_EQ_INT(file_size(p), before);
    rig_map out;
    ASSERT_OK(rig_map_read(p, "hemoglobin", 0, 1, &out, NULL));
    ASSERT_NEAR(out.data[3], 0.4f, 0);
    rig_map_free(&out);
}

static void test_exr_in_memory_matches_file(void)
{
    int w = 19, h = 7;
    float *m = malloc(w * h * 4);
    ref_fill_map(m, w, h, 8, 0.05f, 0.03f);
    rig_exr_channel ch = { "hemoglobin", m };
    uint8_t *buf = NULL;
    size_t len = 0;
    ASSERT_OK(rig_exr_write_mem(w, h, &ch, 1, 0, &buf, &len, NULL));
    ASSERT_GT(len, 50);
    char *p = tmp("mem.exr");
    FILE *f = fopen(p, "wb");
    fwrite(buf, 1, len, f);
    fclose(f);
    rig_map out;
    ASSERT_OK(rig_map_read(p, "hemoglobin", 0, 1, &out, NULL));
    ASSERT(memcmp(out.data, m, w * h * 4) == 0);
    rig_map_free(&out);
    free(buf);
    free(m);
}

/* Incompressible noise, written by us as HALF and FLOAT, must read back:
 * OpenEXR 3.1.5's Core encoder stores such ZIP chunks wrongly unless
 * exr.c puts the raw bytes in place itself. The C++ reader checks it too. */
static void test_half_output_of_noise_reads_back(void)
{
    int w = 64, h = 48;
    float *m = malloc(w * h * 4);
    ref_fill_map(m, w, h, 11, 0.05f, 0.03f);
    rig_exr_channel ch = { "hemoglobin", m };
    char *p = tmp("half.exr");
    for (int half = 0; half <= 1; half++) {
        for (int i = 0; i < w * h; i++) m[i] = (float)((i * 2654435761u) % 100003) / 100003.0f;
        ASSERT_OK(rig_exr_write(p, w, h, &ch, 1, half, NULL));
        rig_map out;
        rig_error err;
        if (rig_map_read(p, "hemoglobin", 0, 1, &out, &err) < 0) test_fail_at(__FILE__, __LINE__, "half %d: %s", half, err.msg);
        for (int i = 0; i < w * h; i++) ASSERT_NEAR(out.data[i], m[i], half ? 5e-4 : 0);
        rig_map_free(&out);
        char cmd[700], out2[4096];
        snprintf(cmd, sizeof cmd, "exrheader '%s' >/dev/null 2>&1 && echo ok", p);
        ASSERT_EQ_INT(test_run_cmd(cmd, out2, sizeof out2), 0);
    }
    free(m);
}

static void test_png_and_srgb(void)
{
    ASSERT_EQ_INT(rig_linear_to_srgb8(0.0f), 0);
    ASSERT_EQ_INT(rig_linear_to_srgb8(1.0f), 255);
    ASSERT_EQ_INT(rig_linear_to_srgb8(0.5f), 188);
    ASSERT_EQ_INT(rig_linear_to_srgb8(NAN), 0);
    for (int v = 0; v < 256; v++) ASSERT_EQ_INT(rig_linear_to_srgb8(rig_srgb8_to_linear((uint8_t)v)), v);
    uint8_t px[12] = { 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12 };
    uint8_t *buf;
    size_t len;
    /* Both speeds decode to the same pixels. */
    for (int level = -1; level <= 1; level += 2) {
        ASSERT_OK(rig_png_encode(2, 2, 3, px, level, &buf, &len, NULL));
        ASSERT(len > 8 && buf[1] == 'P' && buf[2] == 'N' && buf[3] == 'G');
        png_image img;
        memset(&img, 0, sizeof img);
        img.version = PNG_IMAGE_VERSION;
        ASSERT(png_image_begin_read_from_memory(&img, buf, len));
        img.format = PNG_FORMAT_RGB;
        uint8_t back[12];
        ASSERT(png_image_finish_read(&img, NULL, back, 0, NULL));
        ASSERT(memcmp(back, px, sizeof px) == 0);
        free(buf);
    }
}

static const test_case cases[] = {
    TEST(test_map_reads_every_lossless_compression),
    TEST(test_map_errors_name_file_channel_pixel),
    TEST(test_truncated_and_corrupt_files),
    TEST(test_subject_round_trip),
    TEST(test_subject_readable_by_openexr_tools),
    TEST(test_subject_validation),
    TEST(test_failed_write_keeps_old_file),
    TEST(test_exr_in_memory_matches_file),
    TEST(test_half_output_of_noise_reads_back),
    TEST(test_png_and_srgb),
    { 0 },
};

int main(int argc, char **argv) { return test_main(cases, argc, argv); }
