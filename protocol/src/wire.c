/* The wire codec: parsing and encoding of PROTOCOL.md messages.
 *
 * Parsing walks the payload with a bounded reader: every field read first
 * checks that it fits in what remains, so no read ever goes past the bytes
 * given, and a short payload is MALFORMED (the framing already told
 * "incomplete" apart: a payload is only decoded once all of it is there). */
#include "wire.h"

#include <stdlib.h>
#include <string.h>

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

static int rd_list_count(rd *r, uint16_t *n) { return rd_count_max(r, n, WIRE_LIST_MAX); }

/* One SUBJECTS entry; used by decode (validation) and by the iterator. */
static int rd_subject_info(rd *r, wire_subject_info *e)
{
    memset(e, 0, sizeof *e);
    e->name = rd_str(r);
    e->width = rd_u16(r);
    e->height = rd_u16(r);
    int rc = rd_list_count(r, &e->nb);
    if (rc < 0) return rc;
    for (int i = 0; i < e->nb; i++) e->bases[i] = rd_str(r);
    return r->bad ? WIRE_EMALFORMED : 0;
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
    int rc = 0;

    switch (h->type) {
    case WIRE_HELLO: {
        wire_hello *m = &out->u.hello;
        const uint8_t *mg = rd_bytes(&r, 4);
        if (mg) memcpy(m->magic, mg, 4);
        m->major = rd_u16(&r);
        m->minor = rd_u16(&r);
        m->token = rd_str(&r);
        m->client_name = rd_str(&r);
        break;
    }
    case WIRE_LIST:
    case WIRE_BYE:
    case WIRE_OK:
        break;
    case WIRE_OPEN:
        out->u.open.subject = rd_str(&r);
        out->u.open.instance = rd_str(&r);
        break;
    case WIRE_CLOSE:
        out->u.close.handle = rd_u32(&r);
        break;
    case WIRE_SET_STATE: {
        wire_set_state *m = &out->u.set_state;
        m->handle = rd_u32(&r);
        m->seq = rd_u32(&r);
        m->global_scale = rd_f32(&r);
        rc = rd_list_count(&r, &m->n);
        if (rc < 0) { m->n = 0; return rc; }
        for (int i = 0; i < m->n; i++) {
            m->w[i].basis = rd_str(&r);
            m->w[i].weight = rd_f32(&r);
        }
        break;
    }
    case WIRE_SET_CURVES: {
        wire_set_curves *m = &out->u.set_curves;
        m->handle = rd_u32(&r);
        m->seq = rd_u32(&r);
        rc = rd_count_max(&r, &m->n, WIRE_CURVES_MAX);
        if (rc < 0) { m->n = 0; return rc; }
        for (int i = 0; i < m->n; i++) {
            m->c[i].name = rd_str(&r);
            m->c[i].value = rd_f32(&r);
        }
        break;
    }
    case WIRE_STATE: {
        wire_state_msg *m = &out->u.state;
        m->stream = rd_u32(&r);
        m->state_seq = rd_u32(&r);
        m->t_state = rd_u64(&r);
        m->global_scale = rd_f32(&r);
        rc = rd_list_count(&r, &m->n);
        if (rc < 0) { memset(&out->u, 0, sizeof out->u); return rc; }
        for (int i = 0; i < m->n; i++) {
            m->w[i].basis = rd_str(&r);
            m->w[i].weight = rd_f32(&r);
        }
        rc = rd_count_max(&r, &m->m, WIRE_CURVES_MAX);
        if (rc < 0) { memset(&out->u, 0, sizeof out->u); return rc; }
        for (int i = 0; i < m->m; i++) {
            m->c[i].name = rd_str(&r);
            m->c[i].value = rd_f32(&r);
        }
        /* 1.2: fewer than 8 bytes left are ignored like any unknown
         * trailing bytes. */
        if (!r.bad && r.left >= 8) {
            m->timecode_ns = rd_u64(&r);
            m->has_timecode = 1;
        }
        break;
    }
    case WIRE_SUBSCRIBE: {
        wire_subscribe *m = &out->u.subscribe;
        m->handle = rd_u32(&r);
        m->content = rd_u8(&r);
        m->encoding = rd_u8(&r);
        m->width = rd_u16(&r);
        m->height = rd_u16(&r);
        m->max_fps = rd_u16(&r);
        m->quality = rd_u8(&r);
        /* Trailing camera (extension): all three or none; fewer than 12
         * bytes left are ignored like any unknown trailing bytes. */
        m->has_camera = 0;
        if (!r.bad && r.left >= 12) {
            m->yaw_deg = rd_f32(&r);
            m->pitch_deg = rd_f32(&r);
            m->distance = rd_f32(&r);
            m->has_camera = 1;
        }
        break;
    }
    case WIRE_UNSUBSCRIBE:
        out->u.unsubscribe.handle = rd_u32(&r);
        break;
    case WIRE_CALIBRATE:
        out->u.calibrate.handle = rd_u32(&r);
        out->u.calibrate.action = rd_u8(&r);
        out->u.calibrate.seconds = rd_f32(&r);
        break;
    case WIRE_PING:
        out->u.ping.client_time = rd_u64(&r);
        break;
    case WIRE_UPLOAD_NEUTRAL: {
        wire_upload *m = &out->u.upload;
        m->new_subject = rd_str(&r);
        m->source_subject = rd_str(&r);
        m->width = rd_u16(&r);
        m->height = rd_u16(&r);
        /* Fits size_t easily: at most 65535² × 4 < 2^34, and the payload
         * itself bounds it (checked by rd_bytes before any use). */
        uint64_t bytes = (uint64_t)m->width * m->height * 4u;
        if (!r.bad && bytes > r.left) return WIRE_EMALFORMED;
        m->raw = rd_bytes(&r, (size_t)bytes);
        /* Extension: flags, then the melanin map when announced. */
        if (!r.bad && r.left >= 1) {
            m->has_flags = 1;
            m->flags = rd_u8(&r);
            if (m->flags & WIRE_UPLOAD_MELANIN) {
                if (bytes > r.left) return WIRE_EMALFORMED;
                m->melanin_raw = rd_bytes(&r, (size_t)bytes);
            }
        }
        break;
    }
    case WIRE_WELCOME: {
        wire_welcome *m = &out->u.welcome;
        m->major = rd_u16(&r);
        m->minor = rd_u16(&r);
        m->server_name = rd_str(&r);
        m->role = rd_u8(&r);
        m->max_payload = rd_u32(&r);
        m->max_width = rd_u16(&r);
        m->max_height = rd_u16(&r);
        m->max_fps = rd_u16(&r);
        break;
    }
    case WIRE_SUBJECTS: {
        wire_subjects *m = &out->u.subjects;
        m->n = rd_u16(&r);
        if (r.bad) return WIRE_EMALFORMED;
        m->raw = r.p;
        /* Validate every entry now so the iterator cannot meet bad bytes. */
        wire_subject_info tmp;
        for (int i = 0; i < m->n; i++) {
            rc = rd_subject_info(&r, &tmp);
            if (rc < 0) { m->n = 0; m->raw = NULL; return rc; }
        }
        m->raw_len = (size_t)(r.p - m->raw);
        break;
    }
    case WIRE_OPENED: {
        wire_opened *m = &out->u.opened;
        m->handle = rd_u32(&r);
        m->subject = rd_str(&r);
        m->width = rd_u16(&r);
        m->height = rd_u16(&r);
        if (r.bad) return WIRE_EMALFORMED;
        rc = rd_list_count(&r, &m->nb);
        if (rc < 0) { m->nb = 0; return rc; }
        for (int i = 0; i < m->nb; i++) m->bases[i] = rd_str(&r);
        if (!r.bad && r.left >= 2) { /* extension: holders */
            m->has_holders = 1;
            m->holders = rd_u16(&r);
        }
        break;
    }
    case WIRE_SUBSCRIBED: {
        wire_subscribed *m = &out->u.subscribed;
        m->stream = rd_u32(&r);
        m->content = rd_u8(&r);
        m->encoding = rd_u8(&r);
        m->width = rd_u16(&r);
        m->height = rd_u16(&r);
        m->max_fps = rd_u16(&r);
        break;
    }
    case WIRE_FRAME: {
        wire_frame *m = &out->u.frame;
        m->stream = rd_u32(&r);
        m->state_seq = rd_u32(&r);
        m->t_state = rd_u64(&r);
        m->t_ready = rd_u64(&r);
        m->content = rd_u8(&r);
        m->encoding = rd_u8(&r);
        m->width = rd_u16(&r);
        m->height = rd_u16(&r);
        if (r.bad) break;
        /* The image runs to the end of the payload, so FRAME can carry no
         * trailing fields; none are defined. */
        m->data = r.p;
        m->data_len = r.left;
        r.p += r.left;
        r.left = 0;
        break;
    }
    case WIRE_PONG:
        out->u.pong.client_time = rd_u64(&r);
        out->u.pong.server_time = rd_u64(&r);
        break;
    case WIRE_ERROR:
        out->u.error.code = rd_u16(&r);
        out->u.error.message = rd_str(&r);
        break;
    default:
        return WIRE_ETYPE;
    }
    if (r.bad) {
        /* Leave no half-decoded fields behind. */
        memset(&out->u, 0, sizeof out->u);
        return WIRE_EMALFORMED;
    }
    return 0;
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
    int rc = rd_subject_info(&r, out);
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

static void wr_payload(wr *w, const wire_msg *m)
{
    switch (m->type) {
    case WIRE_HELLO:
        wr_bytes(w, m->u.hello.magic, 4);
        wr_u16(w, m->u.hello.major);
        wr_u16(w, m->u.hello.minor);
        wr_str(w, m->u.hello.token);
        wr_str(w, m->u.hello.client_name);
        break;
    case WIRE_LIST:
    case WIRE_BYE:
    case WIRE_OK:
        break;
    case WIRE_OPEN:
        wr_str(w, m->u.open.subject);
        wr_str(w, m->u.open.instance);
        break;
    case WIRE_CLOSE:
        wr_u32(w, m->u.close.handle);
        break;
    case WIRE_SET_STATE: {
        const wire_set_state *s = &m->u.set_state;
        wr_u32(w, s->handle);
        wr_u32(w, s->seq);
        wr_f32(w, s->global_scale);
        wr_count(w, s->n, WIRE_LIST_MAX);
        for (int i = 0; i < s->n && i < WIRE_LIST_MAX; i++) {
            wr_str(w, s->w[i].basis);
            wr_f32(w, s->w[i].weight);
        }
        break;
    }
    case WIRE_SET_CURVES: {
        const wire_set_curves *s = &m->u.set_curves;
        wr_u32(w, s->handle);
        wr_u32(w, s->seq);
        wr_count(w, s->n, WIRE_CURVES_MAX);
        for (int i = 0; i < s->n && i < WIRE_CURVES_MAX; i++) {
            wr_str(w, s->c[i].name);
            wr_f32(w, s->c[i].value);
        }
        break;
    }
    case WIRE_STATE: {
        const wire_state_msg *s = &m->u.state;
        wr_u32(w, s->stream);
        wr_u32(w, s->state_seq);
        wr_u64(w, s->t_state);
        wr_f32(w, s->global_scale);
        wr_count(w, s->n, WIRE_LIST_MAX);
        for (int i = 0; i < s->n && i < WIRE_LIST_MAX; i++) {
            wr_str(w, s->w[i].basis);
            wr_f32(w, s->w[i].weight);
        }
        wr_count(w, s->m, WIRE_CURVES_MAX);
        for (int i = 0; i < s->m && i < WIRE_CURVES_MAX; i++) {
            wr_str(w, s->c[i].name);
            wr_f32(w, s->c[i].value);
        }
        if (s->has_timecode) wr_u64(w, s->timecode_ns);
        break;
    }
    case WIRE_SUBSCRIBE: {
        const wire_subscribe *s = &m->u.subscribe;
        wr_u32(w, s->handle);
        wr_u8(w, s->content);
        wr_u8(w, s->encoding);
        wr_u16(w, s->width);
        wr_u16(w, s->height);
        wr_u16(w, s->max_fps);
        wr_u8(w, s->quality);
        if (s->has_camera) {
            wr_f32(w, s->yaw_deg);
            wr_f32(w, s->pitch_deg);
            wr_f32(w, s->distance);
        }
        break;
    }
    case WIRE_UNSUBSCRIBE:
        wr_u32(w, m->u.unsubscribe.handle);
        break;
    case WIRE_PING:
        wr_u64(w, m->u.ping.client_time);
        break;
    case WIRE_CALIBRATE:
        wr_u32(w, m->u.calibrate.handle);
        wr_u8(w, m->u.calibrate.action);
        wr_f32(w, m->u.calibrate.seconds);
        break;
    case WIRE_UPLOAD_NEUTRAL: {
        const wire_upload *u = &m->u.upload;
        wr_str(w, u->new_subject);
        wr_str(w, u->source_subject);
        wr_u16(w, u->width);
        wr_u16(w, u->height);
        size_t count = (size_t)u->width * u->height;
        if (count && !u->pixels && !u->raw) { w->err = WIRE_EINVAL; break; }
        if (w->p && count) {
            if (u->pixels) wire_put_f32s(w->p + w->n, u->pixels, count);
            else memcpy(w->p + w->n, u->raw, count * 4);
        }
        w->n += (uint64_t)count * 4;
        if (u->has_flags) {
            wr_u8(w, u->flags);
            if (u->flags & WIRE_UPLOAD_MELANIN) {
                if (count && !u->melanin && !u->melanin_raw) { w->err = WIRE_EINVAL; break; }
                if (w->p && count) {
                    if (u->melanin) wire_put_f32s(w->p + w->n, u->melanin, count);
                    else memcpy(w->p + w->n, u->melanin_raw, count * 4);
                }
                w->n += (uint64_t)count * 4;
            }
        }
        break;
    }
    case WIRE_WELCOME: {
        const wire_welcome *s = &m->u.welcome;
        wr_u16(w, s->major);
        wr_u16(w, s->minor);
        wr_str(w, s->server_name);
        wr_u8(w, s->role);
        wr_u32(w, s->max_payload);
        wr_u16(w, s->max_width);
        wr_u16(w, s->max_height);
        wr_u16(w, s->max_fps);
        break;
    }
    case WIRE_SUBJECTS: {
        const wire_subjects *s = &m->u.subjects;
        if (s->n && !s->items) { w->err = WIRE_EINVAL; break; }
        wr_u16(w, s->n);
        for (int i = 0; i < s->n; i++) {
            const wire_subject_info *e = &s->items[i];
            wr_str(w, e->name);
            wr_u16(w, e->width);
            wr_u16(w, e->height);
            wr_count(w, e->nb, WIRE_LIST_MAX);
            for (int j = 0; j < e->nb && j < WIRE_LIST_MAX; j++) wr_str(w, e->bases[j]);
        }
        break;
    }
    case WIRE_OPENED: {
        const wire_opened *s = &m->u.opened;
        wr_u32(w, s->handle);
        wr_str(w, s->subject);
        wr_u16(w, s->width);
        wr_u16(w, s->height);
        wr_count(w, s->nb, WIRE_LIST_MAX);
        for (int j = 0; j < s->nb && j < WIRE_LIST_MAX; j++) wr_str(w, s->bases[j]);
        if (s->has_holders) wr_u16(w, s->holders);
        break;
    }
    case WIRE_SUBSCRIBED: {
        const wire_subscribed *s = &m->u.subscribed;
        wr_u32(w, s->stream);
        wr_u8(w, s->content);
        wr_u8(w, s->encoding);
        wr_u16(w, s->width);
        wr_u16(w, s->height);
        wr_u16(w, s->max_fps);
        break;
    }
    case WIRE_FRAME: {
        const wire_frame *f = &m->u.frame;
        if (f->data_len && !f->data) { w->err = WIRE_EINVAL; break; }
        wr_u32(w, f->stream);
        wr_u32(w, f->state_seq);
        wr_u64(w, f->t_state);
        wr_u64(w, f->t_ready);
        wr_u8(w, f->content);
        wr_u8(w, f->encoding);
        wr_u16(w, f->width);
        wr_u16(w, f->height);
        wr_bytes(w, f->data, f->data_len);
        break;
    }
    case WIRE_PONG:
        wr_u64(w, m->u.pong.client_time);
        wr_u64(w, m->u.pong.server_time);
        break;
    case WIRE_ERROR:
        wr_u16(w, m->u.error.code);
        wr_str(w, m->u.error.message);
        break;
    default:
        w->err = WIRE_ETYPE;
        break;
    }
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
