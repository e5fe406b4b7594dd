/* OpenEXR map and subject I/O over the C Core API. */
#include "rig_internal.h"

#include <errno.h>
#include <fcntl.h>
#include <libgen.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

/* ---- errors from the library ---- */

static void exr_error_cb(exr_const_context_t ctxt, exr_result_t code, const char *msg)
{
    void *ud = NULL;
    if (exr_get_user_data(ctxt, &ud) == EXR_ERR_SUCCESS && ud) {
        char *buf = ud;
        snprintf(buf, 512, "%s", msg ? msg : exr_get_default_error_message(code));
    }
}

/* ---- value checks ---- */

int rig__check_values(const float *v, int w, int h, float lo, float hi,
                      const char *what, rig_error *err)
{
    size_t n = (size_t)w * (size_t)h;
    int check_range = lo < hi;
    for (size_t i = 0; i < n; i++) {
        float x = v[i];
        if (!isfinite(x))
            return rig_error_set(err, RIG_ERANGE, "%s has %s at (%zu, %zu)", what,
                                 isnan(x) ? "NaN" : "infinity", i % (size_t)w, i / (size_t)w);
        if (check_range && (x < lo || x > hi))
            return rig_error_set(err, RIG_ERANGE, "%s has %g at (%zu, %zu), outside [%g, %g]",
                                 what, x, i % (size_t)w, i / (size_t)w, lo, hi);
    }
    return 0;
}

/* ---- atomic file writes ---- */

static int fsync_dir_of(const char *path)
{
    char tmp[4096];
    snprintf(tmp, sizeof tmp, "%s", path);
    int fd = open(dirname(tmp), O_RDONLY | O_DIRECTORY);
    if (fd < 0) return -1;
    int rc = fsync(fd);
    close(fd);
    return rc;
}

static int make_temp_path(const char *path, char *tmp, size_t len)
{
    static unsigned counter;
    int n = snprintf(tmp, len, "%s.tmp.%ld.%u", path, (long)getpid(),
                     __atomic_fetch_add(&counter, 1, __ATOMIC_RELAXED));
    return n > 0 && (size_t)n < len ? 0 : -1;
}

static int finish_atomic(const char *tmp, const char *path, rig_error *err)
{
    int fd = open(tmp, O_RDONLY);
    if (fd < 0 || fsync(fd) != 0) {
        int e = errno;
        if (fd >= 0) close(fd);
        unlink(tmp);
        return rig_error_set(err, RIG_EIO, "%s: cannot sync: %s", path, strerror(e));
    }
    close(fd);
    if (rename(tmp, path) != 0) {
        int e = errno;
        unlink(tmp);
        return rig_error_set(err, RIG_EIO, "%s: cannot rename into place: %s", path, strerror(e));
    }
    fsync_dir_of(path);
    return 0;
}

int rig_write_file_atomic(const char *path, const uint8_t *data, size_t len, rig_error *err)
{
    char tmp[4200];
    if (make_temp_path(path, tmp, sizeof tmp) < 0)
        return rig_error_set(err, RIG_EINVAL, "%s: path too long", path);
    int fd = open(tmp, O_WRONLY | O_CREAT | O_TRUNC, 0644);
    if (fd < 0) return rig_error_set(err, RIG_EIO, "%s: cannot create: %s", path, strerror(errno));
    size_t off = 0;
    while (off < len) {
        ssize_t k = write(fd, data + off, len - off);
        if (k < 0 && errno == EINTR) continue;
        if (k <= 0) {
            int e = errno;
            close(fd);
            unlink(tmp);
            return rig_error_set(err, RIG_EIO, "%s: write failed: %s", path, strerror(e));
        }
        off += (size_t)k;
    }
    if (close(fd) != 0) {
        unlink(tmp);
        return rig_error_set(err, RIG_EIO, "%s: close failed: %s", path, strerror(errno));
    }
    return finish_atomic(tmp, path, err);
}

/* ---- writing ---- */

typedef struct mem_sink {
    uint8_t *buf;
    size_t len, cap;
    int failed;
} mem_sink;

/* The Core library patches the offset table at the end, so writes arrive at
 * arbitrary offsets: grow the buffer to cover each one. */
static int64_t mem_write(exr_const_context_t ctxt, void *ud, const void *buffer, uint64_t sz,
                         uint64_t offset, exr_stream_error_func_ptr_t error_cb)
{
    (void)ctxt; (void)error_cb;
    char *errbuf = ud;
    mem_sink *m = *(mem_sink **)(errbuf + 512);
    size_t end = (size_t)(offset + sz);
    if (end > m->cap) {
        size_t cap = m->cap ? m->cap : 65536;
        while (cap < end) cap *= 2;
        uint8_t *nb = realloc(m->buf, cap);
        if (!nb) { m->failed = 1; return -1; }
        m->buf = nb;
        m->cap = cap;
    }
    memcpy(m->buf + offset, buffer, sz);
    if (end > m->len) m->len = end;
    return (int64_t)sz;
}

/* OpenEXR 3.1.5's Core encoder stores a chunk raw when compression does not
 * shrink it, but what it stores for ZIP/ZIPS is not the raw data (found by
 * our tests: files that its own C++ reader also decodes as garbage). The
 * packed buffer is intact after compression, so when the result is not
 * smaller we put the raw packed bytes in the output ourselves. */
typedef exr_result_t (*compress_fn_t)(exr_encode_pipeline_t *);

static exr_result_t compress_or_store_raw(exr_encode_pipeline_t *enc)
{
    compress_fn_t inner = (compress_fn_t)(uintptr_t)enc->encoding_user_data;
    exr_result_t rv = inner(enc);
    if (rv == EXR_ERR_SUCCESS && enc->compressed_bytes >= enc->packed_bytes &&
        enc->compressed_buffer && enc->compressed_buffer != enc->packed_buffer &&
        enc->compressed_alloc_size >= enc->packed_bytes) {
        memcpy(enc->compressed_buffer, enc->packed_buffer, enc->packed_bytes);
        enc->compressed_bytes = enc->packed_bytes;
    }
    return rv;
}

static int write_part_pixels(exr_context_t ctx, int p, const rig__exr_part *part,
                             const char *label, char *lasterr, rig_error *err)
{
    int32_t lines = 0;
    exr_result_t rv = exr_get_scanlines_per_chunk(ctx, p, &lines);
    if (rv != EXR_ERR_SUCCESS || lines <= 0)
        return rig_error_set(err, RIG_EINTERNAL, "%s: cannot plan chunks: %s", label, lasterr);
    exr_encode_pipeline_t enc;
    int started = 0;
    int rc = 0;
    for (int y = 0; y < part->height; y += lines) {
        exr_chunk_info_t ci;
        rv = exr_write_scanline_chunk_info(ctx, p, y, &ci);
        if (rv != EXR_ERR_SUCCESS) { rc = -1; break; }
        rv = started ? exr_encoding_update(ctx, p, &ci, &enc)
                     : exr_encoding_initialize(ctx, p, &ci, &enc);
        if (rv != EXR_ERR_SUCCESS) { rc = -1; break; }
        for (int c = 0; c < enc.channel_count; c++) {
            exr_coding_channel_info_t *cc = &enc.channels[c];
            const float *src = NULL;
            for (int k = 0; k < part->nch; k++)
                if (strcmp(part->ch[k].name, cc->channel_name) == 0) src = part->ch[k].data;
            cc->user_bytes_per_element = 4;
            cc->user_data_type = EXR_PIXEL_FLOAT;
            cc->user_pixel_stride = 4;
            cc->user_line_stride = 4 * part->width;
            cc->encode_from_ptr = (const uint8_t *)(src + (size_t)y * (size_t)part->width);
        }
        if (!started) {
            rv = exr_encoding_choose_default_routines(ctx, p, &enc);
            if (rv != EXR_ERR_SUCCESS) { rc = -1; started = 1; break; }
            started = 1;
            if (enc.compress_fn) {
                enc.encoding_user_data = (void *)(uintptr_t)enc.compress_fn;
                enc.compress_fn = compress_or_store_raw;
            }
        }
        rv = exr_encoding_run(ctx, p, &enc);
        if (rv != EXR_ERR_SUCCESS) { rc = -1; break; }
        if (part->progress) {
            int done = y + lines < part->height ? y + lines : part->height;
            part->progress(part->progress_ctx, (double)done / part->height);
        }
    }
    if (started) exr_encoding_destroy(ctx, &enc);
    if (rc < 0)
        return rig_error_set(err, RIG_EIO, "%s: encoding failed: %s (%s)", label,
                             exr_get_default_error_message(rv), lasterr);
    return 0;
}

int rig__exr_write_parts(const char *path, const rig__exr_part *parts, int nparts,
                         uint8_t **mem, size_t *memlen, rig_error *err)
{
    const char *label = path ? path : "in-memory EXR";
    if (mem) { *mem = NULL; *memlen = 0; }
    for (int i = 0; i < nparts; i++) {
        size_t bytes;
        if (rig_size_check(parts[i].width, parts[i].height, parts[i].nch, 4, &bytes) < 0)
            return rig_error_set(err, RIG_EINVAL, "%s: bad size %dx%d", label,
                                 parts[i].width, parts[i].height);
        for (int k = 0; k < parts[i].nch; k++)
            if (!parts[i].ch[k].data || !parts[i].ch[k].name)
                return rig_error_set(err, RIG_EINVAL, "%s: channel %d has no data", label, k);
    }
    /* user_data: 512 bytes of error text, then the memory sink pointer. */
    struct { char lasterr[512]; mem_sink *sink; } ud;
    memset(&ud, 0, sizeof ud);
    mem_sink sink = {0};
    ud.sink = &sink;
    char tmp[4200];
    if (path && make_temp_path(path, tmp, sizeof tmp) < 0)
        return rig_error_set(err, RIG_EINVAL, "%s: path too long", path);

    exr_context_initializer_t init = EXR_DEFAULT_CONTEXT_INITIALIZER;
    init.error_handler_fn = exr_error_cb;
    init.user_data = &ud;
    if (!path) init.write_fn = mem_write;
    exr_context_t ctx = NULL;
    exr_result_t rv = exr_start_write(&ctx, path ? tmp : "memory", EXR_WRITE_FILE_DIRECTLY, &init);
    if (rv != EXR_ERR_SUCCESS)
        return rig_error_set(err, RIG_EIO, "%s: cannot create: %s", label, ud.lasterr);

    int rc = 0;
    for (int i = 0; i < nparts && rc == 0; i++) {
        const rig__exr_part *pt = &parts[i];
        int p = 0;
        rv = exr_add_part(ctx, pt->name ? pt->name : "", EXR_STORAGE_SCANLINE, &p);
        if (rv == EXR_ERR_SUCCESS)
            rv = exr_initialize_required_attr_simple(ctx, p, pt->width, pt->height, EXR_COMPRESSION_ZIP);
        if (rv == EXR_ERR_SUCCESS && pt->display_width > 0) {
            exr_attr_box2i_t dw;
            dw.min.x = 0;
            dw.min.y = 0;
            dw.max.x = pt->display_width - 1;
            dw.max.y = pt->display_height - 1;
            rv = exr_set_display_window(ctx, p, &dw);
        }
        for (int k = 0; k < pt->nch && rv == EXR_ERR_SUCCESS; k++)
            rv = exr_add_channel(ctx, p, pt->ch[k].name, pt->half ? EXR_PIXEL_HALF : EXR_PIXEL_FLOAT,
                                 EXR_PERCEPTUALLY_LINEAR, 1, 1);
        for (int a = 0; a < pt->nattrs && rv == EXR_ERR_SUCCESS; a++) {
            const rig__exr_attr *at = &pt->attrs[a];
            if (at->type == RIG__ATTR_INT) rv = exr_attr_set_int(ctx, p, at->name, at->ival);
            else if (at->type == RIG__ATTR_FLOAT) rv = exr_attr_set_float(ctx, p, at->name, at->fval);
            else rv = exr_attr_set_string(ctx, p, at->name, at->sval);
        }
        if (rv != EXR_ERR_SUCCESS)
            rc = rig_error_set(err, RIG_EIO, "%s: cannot set up part %d: %s", label, i, ud.lasterr);
    }
    if (rc == 0 && exr_write_header(ctx) != EXR_ERR_SUCCESS)
        rc = rig_error_set(err, RIG_EIO, "%s: cannot write header: %s", label, ud.lasterr);
    for (int i = 0; i < nparts && rc == 0; i++)
        rc = write_part_pixels(ctx, i, &parts[i], label, ud.lasterr, err);
    rv = exr_finish(&ctx);
    if (rc == 0 && rv != EXR_ERR_SUCCESS)
        rc = rig_error_set(err, RIG_EIO, "%s: cannot finish: %s", label, ud.lasterr);
    if (rc == 0 && sink.failed)
        rc = rig_error_set(err, RIG_ENOMEM, "%s: out of memory", label);
    if (path) {
        if (rc == 0) return finish_atomic(tmp, path, err);
        unlink(tmp);
        return rc;
    }
    if (rc < 0) { free(sink.buf); return rc; }
    *mem = sink.buf;
    *memlen = sink.len;
    return 0;
}

int rig_exr_write(const char *path, int width, int height, const rig_exr_channel *ch, int n,
                  int half_out, rig_error *err)
{
    rig__exr_part part = { .width = width, .height = height, .ch = ch, .nch = n, .half = half_out };
    return rig__exr_write_parts(path, &part, 1, NULL, NULL, err);
}

int rig_exr_write_attrs(const char *path, int width, int height, const rig_exr_channel *ch, int n, int half_out,
                        const rig_exr_attr *attrs, int nattrs, rig_error *err)
{
    enum { MAX_ATTRS = 16 };
    if (nattrs < 0 || nattrs > MAX_ATTRS || (nattrs && !attrs))
        return rig_error_set(err, RIG_EINVAL, "%s: %d header attributes (at most %d)", path, nattrs, MAX_ATTRS);
    rig__exr_attr at[MAX_ATTRS];
    for (int i = 0; i < nattrs; i++) {
        if (!attrs[i].name || !attrs[i].name[0] ||
            (attrs[i].type == RIG_EXR_ATTR_STRING ? !attrs[i].sval : attrs[i].type != RIG_EXR_ATTR_INT))
            return rig_error_set(err, RIG_EINVAL, "%s: header attribute %d is not a named int or string", path, i);
        at[i] = (rig__exr_attr){ .name = attrs[i].name,
                                 .type = attrs[i].type == RIG_EXR_ATTR_INT ? RIG__ATTR_INT : RIG__ATTR_STRING,
                                 .ival = attrs[i].ival,
                                 .sval = attrs[i].sval };
    }
    rig__exr_part part = { .width = width, .height = height, .ch = ch, .nch = n, .half = half_out, .attrs = at,
                           .nattrs = nattrs };
    return rig__exr_write_parts(path, &part, 1, NULL, NULL, err);
}

int rig_exr_write_progress(const char *path, int width, int height, const rig_exr_channel *ch, int n,
                           int half_out, void (*progress)(void *ctx, double fraction), void *progress_ctx,
                           rig_error *err)
{
    rig__exr_part part = { .width = width, .height = height, .ch = ch, .nch = n, .half = half_out,
                           .progress = progress, .progress_ctx = progress_ctx };
    return rig__exr_write_parts(path, &part, 1, NULL, NULL, err);
}

int rig_exr_write_mem(int width, int height, const rig_exr_channel *ch, int n, int half_out,
                      uint8_t **buf, size_t *len, rig_error *err)
{
    rig__exr_part part = { .width = width, .height = height, .ch = ch, .nch = n, .half = half_out };
    return rig__exr_write_parts(NULL, &part, 1, buf, len, err);
}

/* ---- reading ---- */

/* What a file that is not OpenEXR is, from its first bytes, so that a PNG
 * given for a map says so instead of showing the library's "bad magic
 * number". NULL when the bytes are not a format we know. */
static const char *other_format(const uint8_t *b, size_t n)
{
    static const struct { const char *name; size_t off, len; const char *magic; } known[] = {
        { "a PNG image", 0, 8, "\x89PNG\r\n\x1a\n" },
        { "a JPEG image", 0, 3, "\xff\xd8\xff" },
        { "a TIFF image", 0, 4, "II*\0" },
        { "a TIFF image", 0, 4, "MM\0*" },
        { "a GIF image", 0, 4, "GIF8" },
        { "a WebP image", 8, 4, "WEBP" },
        { "a Radiance HDR image", 0, 2, "#?" },
        { "a gzip archive", 0, 2, "\x1f\x8b" },
        { "a zip archive", 0, 4, "PK\x03\x04" },
        { "a PDF document", 0, 5, "%PDF-" },
        { "a BMP image", 0, 2, "BM" },
    };
    for (size_t i = 0; i < sizeof known / sizeof known[0]; i++)
        if (n >= known[i].off + known[i].len && !memcmp(b + known[i].off, known[i].magic, known[i].len))
            return known[i].name;
    if (n == 0) return "empty";
    return NULL;
}

static int open_failed(rig__exr_file *f, const uint8_t *head, size_t nhead, exr_result_t rv, rig_error *err)
{
    const char *what = other_format(head, nhead);
    if (what)
        return rig_error_set(err, RIG_EFORMAT, "%s: this is %s, not an OpenEXR file", f->path,
                             strcmp(what, "empty") ? what : "an empty file");
    return rig_error_set(err, RIG_EFORMAT, "%s: not a readable OpenEXR file: %s", f->path,
                         f->lasterr[0] ? f->lasterr : exr_get_default_error_message(rv));
}

int rig__exr_open(const char *path, rig__exr_file *f, rig_error *err)
{
    memset(f, 0, sizeof *f);
    f->path = path;
    struct stat st;
    if (stat(path, &st) != 0)
        return rig_error_set(err, RIG_EIO, "%s: %s", path, strerror(errno));
    if (!S_ISREG(st.st_mode))
        return rig_error_set(err, RIG_EIO, "%s: not a regular file", path);
    exr_context_initializer_t init = EXR_DEFAULT_CONTEXT_INITIALIZER;
    init.error_handler_fn = exr_error_cb;
    init.user_data = f;
    init.max_image_width = RIG_MAX_SIDE;
    init.max_image_height = RIG_MAX_SIDE;
    exr_result_t rv = exr_start_read(&f->ctx, path, &init);
    if (rv != EXR_ERR_SUCCESS) {
        f->ctx = NULL;
        uint8_t head[16];
        size_t nhead = 0;
        FILE *fp = fopen(path, "rb");
        if (fp) {
            nhead = fread(head, 1, sizeof head, fp);
            fclose(fp);
        }
        return open_failed(f, head, nhead, rv, err);
    }
    return 0;
}

static int64_t mem_read(exr_const_context_t ctxt, void *ud, void *buffer, uint64_t sz, uint64_t offset,
                        exr_stream_error_func_ptr_t error_cb)
{
    (void)ctxt; (void)error_cb;
    const rig__exr_file *f = ud;
    if (offset >= f->memlen) return 0;
    uint64_t n = f->memlen - offset < sz ? f->memlen - offset : sz;
    memcpy(buffer, f->mem + offset, (size_t)n);
    return (int64_t)n;
}

static int64_t mem_size(exr_const_context_t ctxt, void *ud)
{
    (void)ctxt;
    return (int64_t)((const rig__exr_file *)ud)->memlen;
}

int rig__exr_open_mem(const uint8_t *data, size_t len, const char *label, rig__exr_file *f, rig_error *err)
{
    memset(f, 0, sizeof *f);
    f->path = label ? label : "in-memory EXR";
    f->mem = data;
    f->memlen = len;
    exr_context_initializer_t init = EXR_DEFAULT_CONTEXT_INITIALIZER;
    init.error_handler_fn = exr_error_cb;
    init.user_data = f;
    init.read_fn = mem_read;
    init.size_fn = mem_size;
    init.max_image_width = RIG_MAX_SIDE;
    init.max_image_height = RIG_MAX_SIDE;
    exr_result_t rv = exr_start_read(&f->ctx, f->path, &init);
    if (rv != EXR_ERR_SUCCESS) {
        f->ctx = NULL;
        return open_failed(f, data, len < 16 ? len : 16, rv, err);
    }
    return 0;
}

void rig__exr_close(rig__exr_file *f)
{
    if (f && f->ctx) exr_finish(&f->ctx);
}

int rig__exr_find_part(rig__exr_file *f, const char *name)
{
    int count = 0;
    if (exr_get_count(f->ctx, &count) != EXR_ERR_SUCCESS) return RIG_ENOTFOUND;
    for (int i = 0; i < count; i++) {
        const char *pn = NULL;
        if (exr_get_name(f->ctx, i, &pn) == EXR_ERR_SUCCESS && pn && strcmp(pn, name) == 0) return i;
    }
    return RIG_ENOTFOUND;
}

int rig__exr_part_size(rig__exr_file *f, int part, int *w, int *h, rig_error *err)
{
    exr_attr_box2i_t dw;
    if (exr_get_data_window(f->ctx, part, &dw) != EXR_ERR_SUCCESS)
        return rig_error_set(err, RIG_EFORMAT, "%s: part %d has no data window", f->path, part);
    long long ww = (long long)dw.max.x - dw.min.x + 1, hh = (long long)dw.max.y - dw.min.y + 1;
    if (ww < 1 || hh < 1 || ww > RIG_MAX_SIDE || hh > RIG_MAX_SIDE)
        return rig_error_set(err, RIG_EFORMAT, "%s: size %lldx%lld outside 1..%d per side",
                             f->path, ww, hh, RIG_MAX_SIDE);
    *w = (int)ww;
    *h = (int)hh;
    return 0;
}

static const char *compression_name(exr_compression_t c)
{
    switch (c) {
    case EXR_COMPRESSION_NONE: return "NONE";
    case EXR_COMPRESSION_RLE: return "RLE";
    case EXR_COMPRESSION_ZIPS: return "ZIPS";
    case EXR_COMPRESSION_ZIP: return "ZIP";
    case EXR_COMPRESSION_PIZ: return "PIZ";
    case EXR_COMPRESSION_PXR24: return "PXR24";
    case EXR_COMPRESSION_B44: return "B44";
    case EXR_COMPRESSION_B44A: return "B44A";
    case EXR_COMPRESSION_DWAA: return "DWAA";
    case EXR_COMPRESSION_DWAB: return "DWAB";
    default: return "unknown";
    }
}

int rig__exr_read_part(rig__exr_file *f, int part, const char *partlabel,
                       const rig_channel_req *req, int n, rig_map *out, rig_error *err)
{
    char where[4200];
    if (partlabel) snprintf(where, sizeof where, "%s: %s", f->path, partlabel);
    else snprintf(where, sizeof where, "%s", f->path);
    for (int i = 0; i < n; i++) memset(&out[i], 0, sizeof out[i]);

    exr_storage_t storage;
    if (exr_get_storage(f->ctx, part, &storage) != EXR_ERR_SUCCESS || storage != EXR_STORAGE_SCANLINE)
        return rig_error_set(err, RIG_EFORMAT, "%s: only scanline images are supported (this part is %s)",
                             where, storage == EXR_STORAGE_TILED ? "tiled" : "deep");
    exr_compression_t comp;
    if (exr_get_compression(f->ctx, part, &comp) != EXR_ERR_SUCCESS)
        return rig_error_set(err, RIG_EFORMAT, "%s: no compression attribute", where);
    if (comp == EXR_COMPRESSION_DWAA || comp == EXR_COMPRESSION_DWAB)
        return rig_error_set(err, RIG_EUNSUPPORTED,
                             "%s: %s compression is not supported by this OpenEXR build; "
                             "re-save with ZIP or PIZ", where, compression_name(comp));
    int w, h;
    int rc = rig__exr_part_size(f, part, &w, &h, err);
    if (rc < 0) return rc;
    exr_attr_box2i_t dw;
    exr_get_data_window(f->ctx, part, &dw);

    const exr_attr_chlist_t *cl = NULL;
    if (exr_get_channels(f->ctx, part, &cl) != EXR_ERR_SUCCESS || !cl)
        return rig_error_set(err, RIG_EFORMAT, "%s: no channel list", where);
    for (int i = 0; i < n; i++) {
        const exr_attr_chlist_entry_t *e = NULL;
        for (int k = 0; k < cl->num_channels; k++)
            if (strcmp(cl->entries[k].name.str, req[i].name) == 0) e = &cl->entries[k];
        if (!e) {
            if (req[i].optional) continue;
            char have[1024] = "";
            for (int k = 0; k < cl->num_channels && strlen(have) < 900; k++) {
                strcat(have, k ? ", " : "");
                strncat(have, cl->entries[k].name.str, 60);
            }
            rc = rig_error_set(err, RIG_ENOTFOUND, "%s: no channel \"%s\" (channels: %s)", where,
                               req[i].name, have[0] ? have : "none");
            goto fail;
        }
        if (e->pixel_type != EXR_PIXEL_HALF && e->pixel_type != EXR_PIXEL_FLOAT) {
            rc = rig_error_set(err, RIG_EFORMAT, "%s: channel \"%s\" is UINT; expected HALF or FLOAT",
                               where, req[i].name);
            goto fail;
        }
        if (e->x_sampling != 1 || e->y_sampling != 1) {
            rc = rig_error_set(err, RIG_EFORMAT, "%s: channel \"%s\" is subsampled (%dx%d); not supported",
                               where, req[i].name, e->x_sampling, e->y_sampling);
            goto fail;
        }
        rc = rig_map_alloc(&out[i], w, h, err);
        if (rc < 0) goto fail;
    }

    int32_t lines = 0;
    if (exr_get_scanlines_per_chunk(f->ctx, part, &lines) != EXR_ERR_SUCCESS || lines <= 0) {
        rc = rig_error_set(err, RIG_EFORMAT, "%s: bad chunk layout", where);
        goto fail;
    }
    exr_decode_pipeline_t dec;
    int started = 0;
    for (int y = dw.min.y; y <= dw.max.y; y += lines) {
        exr_chunk_info_t ci;
        exr_result_t rv = exr_read_scanline_chunk_info(f->ctx, part, y, &ci);
        if (rv == EXR_ERR_SUCCESS)
            rv = started ? exr_decoding_update(f->ctx, part, &ci, &dec)
                         : exr_decoding_initialize(f->ctx, part, &ci, &dec);
        if (rv != EXR_ERR_SUCCESS) {
            if (started) exr_decoding_destroy(f->ctx, &dec);
            rc = rig_error_set(err, RIG_EFORMAT, "%s: corrupt or truncated at scanline %d: %s",
                               where, y - dw.min.y, f->lasterr[0] ? f->lasterr : exr_get_default_error_message(rv));
            goto fail;
        }
        int row0 = ci.start_y - dw.min.y;
        for (int c = 0; c < dec.channel_count; c++) {
            exr_coding_channel_info_t *cc = &dec.channels[c];
            cc->decode_to_ptr = NULL;
            for (int i = 0; i < n; i++) {
                if (out[i].data && strcmp(req[i].name, cc->channel_name) == 0) {
                    cc->decode_to_ptr = (uint8_t *)(out[i].data + (size_t)row0 * (size_t)w);
                    cc->user_pixel_stride = 4;
                    cc->user_line_stride = 4 * w;
                    cc->user_bytes_per_element = 4;
                    cc->user_data_type = EXR_PIXEL_FLOAT;
                }
            }
        }
        if (!started) {
            started = 1;
            rv = exr_decoding_choose_default_routines(f->ctx, part, &dec);
        }
        if (rv == EXR_ERR_SUCCESS) rv = exr_decoding_run(f->ctx, part, &dec);
        if (rv != EXR_ERR_SUCCESS) {
            exr_decoding_destroy(f->ctx, &dec);
            rc = rig_error_set(err, RIG_EFORMAT, "%s: corrupt or truncated at scanline %d: %s",
                               where, row0, f->lasterr[0] ? f->lasterr : exr_get_default_error_message(rv));
            goto fail;
        }
    }
    if (started) exr_decoding_destroy(f->ctx, &dec);

    for (int i = 0; i < n; i++) {
        if (!out[i].data) continue;
        char what[4400];
        snprintf(what, sizeof what, "%s: channel \"%s\"", where, req[i].name);
        rc = rig__check_values(out[i].data, w, h, req[i].lo, req[i].hi, what, err);
        if (rc < 0) goto fail;
    }
    return 0;
fail:
    for (int i = 0; i < n; i++) rig_map_free(&out[i]);
    return rc;
}

int rig_exr_read_channels(const char *path, const rig_channel_req *req, int n, rig_map *out,
                          rig_error *err)
{
    for (int i = 0; i < n; i++) memset(&out[i], 0, sizeof out[i]);
    rig__exr_file f;
    int rc = rig__exr_open(path, &f, err);
    if (rc < 0) return rc;
    int count = 0;
    exr_get_count(f.ctx, &count);
    if (count != 1) {
        rig__exr_close(&f);
        return rig_error_set(err, RIG_EFORMAT, "%s: a map file has one part; this file has %d", path, count);
    }
    rc = rig__exr_read_part(&f, 0, NULL, req, n, out, err);
    rig__exr_close(&f);
    return rc;
}

int rig_map_read(const char *path, const char *channel, float lo, float hi, rig_map *out,
                 rig_error *err)
{
    rig_channel_req req = { .name = channel, .lo = lo, .hi = hi };
    return rig_exr_read_channels(path, &req, 1, out, err);
}
