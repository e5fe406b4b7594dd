/* The wire codec: parsing, encoding and printing of PROTOCOL.md messages.
 * What each message holds is written once, in wire_layout.c; this file
 * walks those rows (decode_fields, encode_fields, print_fields).
 *
 * Parsing walks the payload with a bounded reader: every field read first
 * checks that it fits in what remains, so no read ever goes past the bytes
 * given, and a short payload is MALFORMED (the framing already told
 * "incomplete" apart: a payload is only decoded once all of it is there). */
#include "wire.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "wire_layout.h"

const char *wire_strerror(int code)
{
    switch (code) {
#define WIRE__ERR_STR(name, v, text) case v: return text;
        WIRE_ERRNO_MAP(WIRE__ERR_STR)
#undef WIRE__ERR_STR
    case 0: return "success";
    default: return "unknown error";
    }
}

const char *wire_type_name(int type)
{
    switch (type) {
#define WIRE__TYPE_STR(name, v) case v: return #name;
        WIRE_TYPE_MAP(WIRE__TYPE_STR)
#undef WIRE__TYPE_STR
    default: return "unknown";
    }
}

const char *wire_code_name(int code)
{
    switch (code) {
#define WIRE__CODE_STR(name, v, text) case v: return #name;
        WIRE_CODE_MAP(WIRE__CODE_STR)
#undef WIRE__CODE_STR
    default: return "unknown";
    }
}

/* ------------------------------------------------------------------ */
/* Little-endian access                                                */

static uint16_t get16(const uint8_t *p) { return (uint16_t)(p[0] | (p[1] << 8)); }
static uint32_t get32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}
static uint64_t get64(const uint8_t *p) { return (uint64_t)get32(p) | ((uint64_t)get32(p + 4) << 32); }
static void put16(uint8_t *p, uint16_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); }
static void put32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); p[2] = (uint8_t)(v >> 16); p[3] = (uint8_t)(v >> 24);
}
static void put64(uint8_t *p, uint64_t v) { put32(p, (uint32_t)v); put32(p + 4, (uint32_t)(v >> 32)); }
static float f32_from_bits(uint32_t u) { float f; memcpy(&f, &u, 4); return f; }
static uint32_t f32_bits(float f) { uint32_t u; memcpy(&u, &f, 4); return u; }

void wire_get_f32s(float *dst, const uint8_t *src, size_t n)
{
    for (size_t i = 0; i < n; i++) dst[i] = f32_from_bits(get32(src + 4 * i));
}

void wire_put_f32s(uint8_t *dst, const float *src, size_t n)
{
    for (size_t i = 0; i < n; i++) put32(dst + 4 * i, f32_bits(src[i]));
}

/* ------------------------------------------------------------------ */
/* Bounded reader                                                      */

typedef struct rd {
    const uint8_t *p;
    size_t left;
    int bad; /* sticky: once a read failed, every later read fails */
} rd;

static int rd_need(rd *r, size_t n)
{
    if (r->bad || r->left < n) { r->bad = 1; return 0; }
    return 1;
}
static uint8_t rd_u8(rd *r)
{
    if (!rd_need(r, 1)) return 0;
    uint8_t v = r->p[0];
    r->p += 1; r->left -= 1;
    return v;
}
static uint16_t rd_u16(rd *r)
{
    if (!rd_need(r, 2)) return 0;
    uint16_t v = get16(r->p);
    r->p += 2; r->left -= 2;
    return v;
}
static uint32_t rd_u32(rd *r)
{
    if (!rd_need(r, 4)) return 0;
    uint32_t v = get32(r->p);
    r->p += 4; r->left -= 4;
    return v;
}
static uint64_t rd_u64(rd *r)
{
    if (!rd_need(r, 8)) return 0;
    uint64_t v = get64(r->p);
    r->p += 8; r->left -= 8;
    return v;
}
static float rd_f32(rd *r) { return f32_from_bits(rd_u32(r)); }
static wire_str rd_str(rd *r)
{
    wire_str s = { "", 0 };
    uint16_t n = rd_u16(r);
    if (!rd_need(r, n)) return s;
    s.ptr = (const char *)r->p;
    s.len = n;
    r->p += n; r->left -= n;
    return s;
}
static const uint8_t *rd_bytes(rd *r, size_t n)
{
    if (!rd_need(r, n)) return NULL;
    const uint8_t *p = r->p;
    r->p += n; r->left -= n;
    return p;
}

/* ------------------------------------------------------------------ */
/* Framing                                                             */

int wire_header_read(const uint8_t *buf, size_t len, wire_header *h)
{
    memset(h, 0, sizeof *h);
    if (len < WIRE_HEADER_SIZE) return 0;
    h->length = get32(buf);
    h->type = get16(buf + 4);
    h->flags = get16(buf + 6);
    h->id = get32(buf + 8);
    return WIRE_HEADER_SIZE;
}

void wire_header_write(uint8_t out[WIRE_HEADER_SIZE], const wire_header *h)
{
    put32(out, h->length);
    put16(out + 4, h->type);
    put16(out + 6, h->flags);
    put32(out + 8, h->id);
}

int wire_split(const uint8_t *buf, size_t len, uint32_t max_payload,
               wire_header *h, const uint8_t **payload, size_t *total)
{
    *payload = NULL;
    *total = 0;
    if (wire_header_read(buf, len, h) == 0) return 0;
    /* Checked before anything waits for the payload: a declared length over
     * the limit is refused without reading (or buffering) a byte of it. */
    if (h->length > max_payload) return WIRE_ELIMIT;
    size_t need = (size_t)WIRE_HEADER_SIZE + h->length;
    if (len < need) return 0;
    *payload = buf + WIRE_HEADER_SIZE;
    *total = need;
    return 1;
}

/* ------------------------------------------------------------------ */
/* Decoding                                                            */

static int rd_count_max(rd *r, uint16_t *n, unsigned max)
{
    *n = rd_u16(r);
    if (r->bad) return WIRE_EMALFORMED;
    if (*n > max) return WIRE_ELIMIT;
    return 0;
}

#define AT(base, off, T) ((T *)((base) + (off)))

/* Bytes the fixed-size fields after an OPTIONAL marker take: the group is
 * read only when all of them are there. */
static size_t optional_need(const wire_layout *L, int from)
{
    size_t n = 0;
    for (int i = from; i < L->nfields; i++) {
        switch (L->f[i].kind) {
        case WIRE_K_U8: n += 1; break;
        case WIRE_K_U16: n += 2; break;
        case WIRE_K_U32:
        case WIRE_K_F32: n += 4; break;
        case WIRE_K_U64: n += 8; break;
        default: return n; /* a variable part: the group is its fixed head */
        }
    }
    return n;
}

static uint64_t pixel_count(const wire_field *f, const uint8_t *base)
{
    return (uint64_t)*AT(base, f->width, const uint16_t) * *AT(base, f->height, const uint16_t);
}

static int pixels_wanted(const wire_field *f, const uint8_t *base)
{
    return !f->when || (*AT(base, f->when_off, const uint8_t) & f->when);
}

/* Reads L's fields into base. Returns 0, WIRE_EMALFORMED (a field runs past
 * the payload), or WIRE_ELIMIT (a list over its capacity: that list's count
 * is 0, the fields before it stay, so a receiver can still name the handle
 * it was for). */
static int decode_fields(rd *r, const wire_layout *L, uint8_t *base)
{
    for (int i = 0; i < L->nfields; i++) {
        const wire_field *f = &L->f[i];
        uint8_t *v = base + f->off;
        switch (f->kind) {
        case WIRE_K_U8: *(uint8_t *)v = rd_u8(r); break;
        case WIRE_K_U16: *AT(base, f->off, uint16_t) = rd_u16(r); break;
        case WIRE_K_U32: *AT(base, f->off, uint32_t) = rd_u32(r); break;
        case WIRE_K_U64: *AT(base, f->off, uint64_t) = rd_u64(r); break;
        case WIRE_K_F32: *AT(base, f->off, float) = rd_f32(r); break;
        case WIRE_K_STR: *AT(base, f->off, wire_str) = rd_str(r); break;
        case WIRE_K_MAGIC: {
            const uint8_t *p = rd_bytes(r, 4);
            if (p) memcpy(v, p, 4);
            break;
        }
        case WIRE_K_LIST: {
            uint16_t *n = AT(base, f->count, uint16_t);
            int rc = rd_count_max(r, n, f->max);
            if (rc < 0) { *n = 0; return rc; }
            for (int k = 0; k < *n; k++) {
                rc = decode_fields(r, f->elem, v + (size_t)k * f->elem->size);
                if (rc < 0) return rc;
            }
            break;
        }
        case WIRE_K_ENTRIES: {
            /* Every entry is validated now, so the iterator (which reads
             * the raw view again) cannot meet bad bytes. */
            uint16_t *n = AT(base, f->count, uint16_t);
            *n = rd_u16(r);
            if (r->bad) return WIRE_EMALFORMED;
            const uint8_t *raw = r->p;
            wire_subject_info tmp;
            for (int k = 0; k < *n; k++) {
                memset(&tmp, 0, sizeof tmp);
                int rc = decode_fields(r, f->elem, (uint8_t *)&tmp);
                if (rc < 0) { *n = 0; return rc; }
            }
            *AT(base, f->view, const uint8_t *) = raw;
            *AT(base, f->len, size_t) = (size_t)(r->p - raw);
            break;
        }
        case WIRE_K_PIXELS: {
            if (!pixels_wanted(f, base)) break;
            /* Fits size_t easily: at most 65535² × 4 < 2^34, and the payload
             * bounds it (rd_bytes checks before any use). */
            uint64_t bytes = pixel_count(f, base) * 4u;
            if (r->bad || bytes > r->left) return WIRE_EMALFORMED;
            *AT(base, f->view, const uint8_t *) = rd_bytes(r, (size_t)bytes);
            break;
        }
        case WIRE_K_REST:
            /* The tail runs to the end of the payload, so such a message
             * can carry no trailing fields; none are defined. */
            if (r->bad) break;
            *AT(base, f->off, const uint8_t *) = r->p;
            *AT(base, f->len, size_t) = r->left;
            r->p += r->left;
            r->left = 0;
            break;
        case WIRE_K_OPTIONAL:
            /* Fewer bytes than the group needs are ignored like any
             * unknown trailing bytes (an older or newer peer). */
            if (r->bad || r->left < optional_need(L, i + 1)) return 0;
            *AT(base, f->has, int) = 1;
            break;
        }
        if (r->bad) return WIRE_EMALFORMED;
    }
    return 0;
}

int wire_decode(const wire_header *h, const uint8_t *payload, wire_msg *out)
{
    memset(out, 0, sizeof *out);
    out->type = h->type;
    out->flags = h->flags;
    out->id = h->id;
    out->length = h->length;
    out->has_header = 1;
    rd r = { payload, h->length, 0 };
    if (h->length > 0 && !payload) return WIRE_EINVAL;
    const wire_layout *L = wire__layout(h->type);
    if (!L) return WIRE_ETYPE;
    int rc = decode_fields(&r, L, (uint8_t *)&out->u);
    if (rc == WIRE_EMALFORMED) memset(&out->u, 0, sizeof out->u); /* no half-decoded fields */
    return rc;
}

int wire_parse(const uint8_t *buf, size_t len, uint32_t max_payload,
               wire_msg *out, size_t *consumed)
{
    wire_header h;
    const uint8_t *payload;
    size_t total;
    memset(out, 0, sizeof *out);
    *consumed = 0;
    int rc = wire_split(buf, len, max_payload, &h, &payload, &total);
    if (rc == WIRE_ELIMIT || (rc == 0 && len >= WIRE_HEADER_SIZE)) {
        /* The header is known: let the caller echo its id. */
        out->type = h.type;
        out->flags = h.flags;
        out->id = h.id;
        out->length = h.length;
        out->has_header = 1;
    }
    if (rc <= 0) return rc;
    *consumed = total;
    rc = wire_decode(&h, payload, out);
    return rc < 0 ? rc : 1;
}

void wire_subjects_iter_init(wire_subjects_iter *it, const wire_subjects *s)
{
    it->p = s->raw;
    it->left = s->raw ? s->raw_len : 0;
    it->remaining = s->raw ? s->n : 0;
}

int wire_subjects_next(wire_subjects_iter *it, wire_subject_info *out)
{
    memset(out, 0, sizeof *out);
    if (it->remaining == 0) return 0;
    rd r = { it->p, it->left, 0 };
    int rc = decode_fields(&r, wire__layout(WIRE_SUBJECTS)->f[0].elem, (uint8_t *)out);
    if (rc < 0) { it->remaining = 0; return rc; }
    it->p = r.p;
    it->left = r.left;
    it->remaining--;
    return 1;
}

/* ------------------------------------------------------------------ */
/* Encoding                                                            */

/* A writer that measures as it goes and writes only when the buffer is big
 * enough for the whole message (the first pass measures with buf NULL). */
typedef struct wr {
    uint8_t *p;    /* NULL while measuring */
    uint64_t n;    /* bytes so far */
    int err;
} wr;

static void wr_bytes(wr *w, const void *src, size_t n)
{
    if (w->p && n) memcpy(w->p + w->n, src, n);
    w->n += n;
}
static void wr_u8(wr *w, uint8_t v) { wr_bytes(w, &v, 1); }
static void wr_u16(wr *w, uint16_t v) { uint8_t b[2]; put16(b, v); wr_bytes(w, b, 2); }
static void wr_u32(wr *w, uint32_t v) { uint8_t b[4]; put32(b, v); wr_bytes(w, b, 4); }
static void wr_u64(wr *w, uint64_t v) { uint8_t b[8]; put64(b, v); wr_bytes(w, b, 8); }
static void wr_f32(wr *w, float v) { wr_u32(w, f32_bits(v)); }
static void wr_str(wr *w, wire_str s)
{
    if (s.len && !s.ptr) { w->err = WIRE_EINVAL; return; }
    wr_u16(w, s.len);
    wr_bytes(w, s.ptr, s.len);
}
static void wr_count(wr *w, unsigned n, unsigned max)
{
    if (n > max) { w->err = WIRE_ELIMIT; return; }
    wr_u16(w, (uint16_t)n);
}

/* Writes L's fields from base; a bad value sets w->err (and the caller
 * drops the result). */
static void encode_fields(wr *w, const wire_layout *L, const uint8_t *base)
{
    for (int i = 0; i < L->nfields && !w->err; i++) {
        const wire_field *f = &L->f[i];
        const uint8_t *v = base + f->off;
        switch (f->kind) {
        case WIRE_K_U8: wr_u8(w, *v); break;
        case WIRE_K_U16: wr_u16(w, *AT(base, f->off, const uint16_t)); break;
        case WIRE_K_U32: wr_u32(w, *AT(base, f->off, const uint32_t)); break;
        case WIRE_K_U64: wr_u64(w, *AT(base, f->off, const uint64_t)); break;
        case WIRE_K_F32: wr_f32(w, *AT(base, f->off, const float)); break;
        case WIRE_K_STR: wr_str(w, *AT(base, f->off, const wire_str)); break;
        case WIRE_K_MAGIC: wr_bytes(w, v, 4); break;
        case WIRE_K_LIST: {
            unsigned n = *AT(base, f->count, const uint16_t);
            wr_count(w, n, f->max);
            for (unsigned k = 0; k < n && k < f->max; k++) encode_fields(w, f->elem, v + (size_t)k * f->elem->size);
            break;
        }
        case WIRE_K_ENTRIES: {
            unsigned n = *AT(base, f->count, const uint16_t);
            const uint8_t *items = *AT(base, f->off, const uint8_t *const);
            if (n && !items) { w->err = WIRE_EINVAL; break; }
            wr_u16(w, (uint16_t)n);
            for (unsigned k = 0; k < n; k++) encode_fields(w, f->elem, items + (size_t)k * f->elem->size);
            break;
        }
        case WIRE_K_PIXELS: {
            if (!pixels_wanted(f, base)) break;
            size_t count = (size_t)pixel_count(f, base);
            const float *host = *AT(base, f->off, const float *const);
            const uint8_t *raw = *AT(base, f->view, const uint8_t *const);
            if (count && !host && !raw) { w->err = WIRE_EINVAL; break; }
            if (w->p && count) {
                if (host) wire_put_f32s(w->p + w->n, host, count);
                else memcpy(w->p + w->n, raw, count * 4);
            }
            w->n += (uint64_t)count * 4;
            break;
        }
        case WIRE_K_REST: {
            const uint8_t *data = *AT(base, f->off, const uint8_t *const);
            size_t len = *AT(base, f->len, const size_t);
            if (len && !data) { w->err = WIRE_EINVAL; break; }
            wr_bytes(w, data, len);
            break;
        }
        case WIRE_K_OPTIONAL:
            if (!*AT(base, f->has, const int)) return;
            break;
        }
    }
}

static void wr_payload(wr *w, const wire_msg *m)
{
    const wire_layout *L = wire__layout(m->type);
    if (!L) { w->err = WIRE_ETYPE; return; }
    encode_fields(w, L, (const uint8_t *)&m->u);
}

int wire_encode(const wire_msg *m, uint8_t *buf, size_t cap, size_t *len)
{
    *len = 0;
    wr w = { NULL, WIRE_HEADER_SIZE, 0 };
    wr_payload(&w, m);
    if (w.err) return w.err;
    uint64_t payload = w.n - WIRE_HEADER_SIZE;
    if (payload > UINT32_MAX || w.n > SIZE_MAX) return WIRE_ELIMIT;
    *len = (size_t)w.n;
    if (!buf || cap < *len) return WIRE_ENOSPACE;
    wire_header h = { (uint32_t)payload, m->type, m->flags, m->id };
    wire_header_write(buf, &h);
    w.p = buf;
    w.n = WIRE_HEADER_SIZE;
    wr_payload(&w, m);
    return w.err;
}

int wire_encode_alloc(const wire_msg *m, uint8_t **buf, size_t *len)
{
    *buf = NULL;
    size_t n;
    int rc = wire_encode(m, NULL, 0, &n);
    *len = 0;
    if (rc != WIRE_ENOSPACE) return rc < 0 ? rc : WIRE_EINVAL;
    uint8_t *b = malloc(n);
    if (!b) return WIRE_ELIMIT;
    rc = wire_encode(m, b, n, &n);
    if (rc < 0) { free(b); return rc; }
    *buf = b;
    *len = n;
    return 0;
}

int wire_frame_head(const wire_frame *f, uint8_t out[WIRE_FRAME_HEAD])
{
    if (f->data_len > (uint64_t)UINT32_MAX - WIRE_FRAME_FIXED) return WIRE_ELIMIT;
    wire_header h = { (uint32_t)(WIRE_FRAME_FIXED + f->data_len), WIRE_FRAME, 0, f->stream };
    wire_header_write(out, &h);
    uint8_t *p = out + WIRE_HEADER_SIZE;
    put32(p, f->stream);
    put32(p + 4, f->state_seq);
    put64(p + 8, f->t_state);
    put64(p + 16, f->t_ready);
    p[24] = f->content;
    p[25] = f->encoding;
    put16(p + 26, f->width);
    put16(p + 28, f->height);
    return 0;
}

/* ------------------------------------------------------------------ */
/* Printing                                                            */

/* A string as C would write it: printable ASCII as is, the rest \xNN. */
static void print_str(wire_sbuf *b, const char *s, size_t n)
{
    wire__cat(b, "\"");
    for (size_t i = 0; i < n; i++) {
        unsigned char c = (unsigned char)s[i];
        if (c == '"' || c == '\\') wire__cat(b, "\\%c", c);
        else if (c >= 0x20 && c < 0x7f) wire__cat(b, "%c", c);
        else wire__cat(b, "\\x%02x", c);
    }
    wire__cat(b, "\"");
}

static void print_fields(wire_sbuf *b, const wire_layout *L, const uint8_t *base, int bare);

static void print_elements(wire_sbuf *b, const wire_field *f, const uint8_t *items, unsigned n)
{
    int bare = f->elem->nfields == 1;
    for (unsigned k = 0; k < n; k++) {
        wire__cat(b, "%s", k ? " " : "");
        if (!bare) wire__cat(b, "{");
        print_fields(b, f->elem, items + (size_t)k * f->elem->size, bare);
        if (!bare) wire__cat(b, "}");
    }
}

/* bare: a one-field element, printed as its value alone. */
static void print_fields(wire_sbuf *b, const wire_layout *L, const uint8_t *base, int bare)
{
    for (int i = 0; i < L->nfields; i++) {
        const wire_field *f = &L->f[i];
        const uint8_t *v = base + f->off;
        if (f->kind == WIRE_K_OPTIONAL) {
            if (!*AT(base, f->has, const int)) return;
            continue;
        }
        if (f->kind == WIRE_K_PIXELS && !pixels_wanted(f, base)) continue;
        if (!bare) wire__cat(b, "%s%s=", i ? " " : "", f->name);
        switch (f->kind) {
        case WIRE_K_U8: wire__cat(b, "%u", (unsigned)*v); break;
        case WIRE_K_U16: wire__cat(b, "%u", (unsigned)*AT(base, f->off, const uint16_t)); break;
        case WIRE_K_U32: wire__cat(b, "%lu", (unsigned long)*AT(base, f->off, const uint32_t)); break;
        case WIRE_K_U64: wire__cat(b, "%llu", (unsigned long long)*AT(base, f->off, const uint64_t)); break;
        case WIRE_K_F32: wire__cat(b, "%.9g", (double)*AT(base, f->off, const float)); break;
        case WIRE_K_STR: {
            const wire_str *s = AT(base, f->off, const wire_str);
            print_str(b, s->ptr ? s->ptr : "", s->ptr ? s->len : 0);
            break;
        }
        case WIRE_K_MAGIC: print_str(b, (const char *)v, 4); break;
        case WIRE_K_LIST: {
            unsigned n = *AT(base, f->count, const uint16_t);
            wire__cat(b, "[");
            print_elements(b, f, v, n < f->max ? n : f->max);
            wire__cat(b, "]");
            break;
        }
        case WIRE_K_ENTRIES: {
            unsigned n = *AT(base, f->count, const uint16_t);
            const uint8_t *items = *AT(base, f->off, const uint8_t *const);
            wire__cat(b, "[");
            if (items) {
                print_elements(b, f, items, n);
            } else { /* decoded: the validated raw view */
                rd r = { *AT(base, f->view, const uint8_t *const), *AT(base, f->len, const size_t), 0 };
                wire_subject_info e;
                for (unsigned k = 0; k < n && r.p; k++) {
                    memset(&e, 0, sizeof e);
                    if (decode_fields(&r, f->elem, (uint8_t *)&e) < 0) break;
                    print_elements(b, f, (const uint8_t *)&e, 1);
                    if (k + 1 < n) wire__cat(b, " ");
                }
            }
            wire__cat(b, "]");
            break;
        }
        case WIRE_K_PIXELS:
            wire__cat(b, "<%llu f32>", (unsigned long long)pixel_count(f, base));
            break;
        case WIRE_K_REST: wire__cat(b, "<%zu bytes>", *AT(base, f->len, const size_t)); break;
        }
    }
}

size_t wire_print(const wire_msg *m, char *buf, size_t cap)
{
    wire_sbuf b = { buf, cap, 0 };
    if (cap) buf[0] = '\0';
    wire__cat(&b, "%s id=%lu", wire_type_name(m->type), (unsigned long)m->id);
    if (m->flags) wire__cat(&b, " flags=0x%x", (unsigned)m->flags);
    const wire_layout *L = wire__layout(m->type);
    if (!L) {
        wire__cat(&b, " (type 0x%x)", (unsigned)m->type);
        return b.n;
    }
    if (L->nfields) wire__cat(&b, " ");
    print_fields(&b, L, (const uint8_t *)&m->u, 0);
    return b.n;
}

/* ------------------------------------------------------------------ */
/* Values                                                              */

wire_str wire_cstr(const char *s)
{
    wire_str r = { "", 0 };
    if (!s) return r;
    size_t n = strlen(s);
    r.ptr = s;
    r.len = (uint16_t)(n > UINT16_MAX ? UINT16_MAX : n);
    return r;
}

int wire_str_eq(wire_str s, const char *c)
{
    size_t n = strlen(c);
    return n == s.len && (n == 0 || memcmp(s.ptr, c, n) == 0);
}

int wire_str_copy(char *dst, size_t cap, wire_str s)
{
    if (cap) dst[0] = '\0';
    if ((size_t)s.len >= cap) return WIRE_ELIMIT;
    if (s.len && memchr(s.ptr, '\0', s.len)) return WIRE_EINVAL;
    if (s.len) memcpy(dst, s.ptr, s.len);
    dst[s.len] = '\0';
    return s.len;
}

int wire_name_valid(wire_str s)
{
    if (s.len < 1 || s.len > WIRE_NAME_MAX) return 0;
    for (int i = 0; i < s.len; i++) {
        char c = s.ptr[i];
        if (!((c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
              c == '_' || c == '.' || c == '-'))
            return 0;
    }
    return 1;
}

int wire_basis_valid(wire_str s)
{
    if (s.len < 1 || s.len > WIRE_BASIS_NAME_MAX) return 0;
    for (int i = 0; i < s.len; i++) {
        char c = s.ptr[i];
        if (!((c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_')) return 0;
    }
    return 1;
}

int wire_combo_supported(int content, int encoding)
{
    switch (content) {
    case WIRE_CONTENT_HEMOGLOBIN:
        return encoding == WIRE_ENC_F32 || encoding == WIRE_ENC_F16 || encoding == WIRE_ENC_EXR;
    case WIRE_CONTENT_ALBEDO:
        return encoding >= WIRE_ENC_F32 && encoding <= WIRE_ENC_EXR;
    case WIRE_CONTENT_RENDER:
        return encoding == WIRE_ENC_U8 || encoding == WIRE_ENC_PNG || encoding == WIRE_ENC_JPEG;
    default:
        return 0;
    }
}

int wire_content_channels(int content)
{
    switch (content) {
    case WIRE_CONTENT_HEMOGLOBIN: return 1;
    case WIRE_CONTENT_ALBEDO:
    case WIRE_CONTENT_RENDER: return 3;
    default: return 0;
    }
}

int wire_raw_sample_size(int encoding)
{
    switch (encoding) {
    case WIRE_ENC_F32: return 4;
    case WIRE_ENC_F16: return 2;
    case WIRE_ENC_U8: return 1;
    default: return 0;
    }
}

/* Half conversion by bit manipulation, so results do not depend on the
 * compiler's _Float16 support. */
uint16_t wire_f32_to_f16(float f)
{
    uint32_t x = f32_bits(f);
    uint32_t sign = (x >> 16) & 0x8000u;
    uint32_t exp = (x >> 23) & 0xffu;
    uint32_t man = x & 0x7fffffu;
    if (exp == 0xff) /* infinity or NaN (keep NaN quiet and non-zero) */
        return (uint16_t)(sign | 0x7c00u | (man ? 0x200u | (man >> 13) : 0));
    int e = (int)exp - 127 + 15;
    if (e >= 31) return (uint16_t)(sign | 0x7c00u); /* overflow to infinity */
    if (e <= 0) {
        /* Subnormal half (or zero): shift the full mantissa into place with
         * round to nearest even. */
        if (e < -10) return (uint16_t)sign;
        man |= 0x800000u;
        int shift = 14 - e;
        uint32_t half = man >> shift;
        uint32_t rem = man & ((1u << shift) - 1);
        uint32_t mid = 1u << (shift - 1);
        if (rem > mid || (rem == mid && (half & 1))) half++;
        return (uint16_t)(sign | half);
    }
    uint32_t half = ((uint32_t)e << 10) | (man >> 13);
    uint32_t rem = man & 0x1fffu;
    /* A carry out of the mantissa correctly bumps the exponent (up to
     * infinity). */
    if (rem > 0x1000u || (rem == 0x1000u && (half & 1))) half++;
    return (uint16_t)(sign | half);
}

float wire_f16_to_f32(uint16_t h)
{
    uint32_t sign = (uint32_t)(h & 0x8000u) << 16;
    uint32_t exp = (h >> 10) & 0x1fu;
    uint32_t man = h & 0x3ffu;
    uint32_t x;
    if (exp == 0) {
        if (man == 0) {
            x = sign;
        } else { /* subnormal: normalise */
            int e = -1;
            do { man <<= 1; e++; } while (!(man & 0x400u));
            x = sign | ((uint32_t)(127 - 15 - e) << 23) | ((man & 0x3ffu) << 13);
        }
    } else if (exp == 31) {
        x = sign | 0x7f800000u | (man << 13);
    } else {
        x = sign | ((exp - 15 + 127) << 23) | (man << 13);
    }
    return f32_from_bits(x);
}
