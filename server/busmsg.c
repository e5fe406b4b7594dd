/* The bus messages of busmsg.h: encoder and the checking decoder. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "busmsg.h"

typedef struct wr {
    uint8_t *p;
    size_t n, cap;
    int bad;
} wr;

static void put(wr *w, const void *v, size_t n)
{
    if (w->bad || n > w->cap - w->n) { w->bad = 1; return; }
    memcpy(w->p + w->n, v, n);
    w->n += n;
}
static void put_u8(wr *w, unsigned v) { uint8_t b = (uint8_t)v; put(w, &b, 1); }
static void put_u16(wr *w, unsigned v) { uint8_t b[2] = { (uint8_t)v, (uint8_t)(v >> 8) }; put(w, b, 2); }
static void put_u32(wr *w, uint32_t v)
{
    uint8_t b[4] = { (uint8_t)v, (uint8_t)(v >> 8), (uint8_t)(v >> 16), (uint8_t)(v >> 24) };
    put(w, b, 4);
}
static void put_u64(wr *w, uint64_t v)
{
    put_u32(w, (uint32_t)v);
    put_u32(w, (uint32_t)(v >> 32));
}
static void put_f32(wr *w, float f)
{
    uint32_t u;
    memcpy(&u, &f, 4);
    put_u32(w, u);
}

/* Names on the bus follow the wire's rule ([A-Za-z0-9_.-]); the origin may
 * be longer than a wire name (it carries a random suffix). */
static int name_ok(const char *s, size_t n, size_t max)
{
    if (n < 1 || n > max) return 0;
    for (size_t i = 0; i < n; i++) {
        char c = s[i];
        if (!((c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_' || c == '.' ||
              c == '-'))
            return 0;
    }
    return 1;
}

static void put_str(wr *w, const char *s, size_t max)
{
    size_t n = strlen(s);
    if (!name_ok(s, n, max)) { w->bad = 1; return; }
    put_u8(w, (unsigned)n);
    put(w, s, n);
}

size_t srv_busmsg_encode(const srv_busmsg *m, uint8_t *buf, size_t cap)
{
    wr w = { buf, 0, cap, 0 };
    put(&w, SRV_BUSMSG_MAGIC, 4);
    put_u8(&w, (unsigned)m->kind);
    put_str(&w, m->origin, SRV_BUS_ORIGIN_MAX);
    put_u64(&w, m->pub);
    if (m->kind == SRV_BUSMSG_STATE) {
        if (m->nb < 0 || m->nb > RIG_MAX_BASES) return 0;
        put_str(&w, m->subject, WIRE_NAME_MAX);
        put_str(&w, m->instance, WIRE_NAME_MAX);
        put_u32(&w, m->seq);
        put_u32(&w, m->curves_seq);
        put_f32(&w, m->global_scale);
        put_u16(&w, (unsigned)m->nb);
        for (int i = 0; i < m->nb; i++) put_f32(&w, m->weights[i]);
        for (int i = 0; i < m->nb; i++) put_f32(&w, m->derived[i]);
        put_u8(&w, m->has_curves ? 1 : 0);
        if (m->has_curves)
            for (int i = 0; i < WIRE_NCURVES; i++) put_f32(&w, m->curves[i]);
    } else if (m->kind == SRV_BUSMSG_SUBJECT) {
        put_u8(&w, (unsigned)m->op);
        put_str(&w, m->subject, WIRE_NAME_MAX);
    } else {
        return 0;
    }
    return w.bad ? 0 : w.n;
}

typedef struct rd {
    const uint8_t *p;
    size_t n, at;
    char *err;
    size_t errlen;
    int bad;
} rd;

static int need(rd *r, size_t n, const char *field)
{
    if (r->bad) return 0;
    if (n > r->n - r->at) {
        snprintf(r->err, r->errlen, "%s: truncated at byte %zu of %zu (needs %zu more)", field, r->at, r->n, n);
        r->bad = 1;
        return 0;
    }
    return 1;
}
static unsigned get_u8(rd *r, const char *f) { return need(r, 1, f) ? r->p[r->at++] : 0; }
static unsigned get_u16(rd *r, const char *f)
{
    if (!need(r, 2, f)) return 0;
    unsigned v = (unsigned)r->p[r->at] | (unsigned)r->p[r->at + 1] << 8;
    r->at += 2;
    return v;
}
static uint32_t get_u32(rd *r, const char *f)
{
    if (!need(r, 4, f)) return 0;
    const uint8_t *b = r->p + r->at;
    r->at += 4;
    return (uint32_t)b[0] | (uint32_t)b[1] << 8 | (uint32_t)b[2] << 16 | (uint32_t)b[3] << 24;
}
static uint64_t get_u64(rd *r, const char *f)
{
    uint64_t lo = get_u32(r, f);
    return lo | (uint64_t)get_u32(r, f) << 32;
}
static float get_f32(rd *r, const char *f)
{
    uint32_t u = get_u32(r, f);
    float v;
    memcpy(&v, &u, 4);
    return v;
}
static void get_str(rd *r, char *out, size_t max, const char *f)
{
    out[0] = 0;
    unsigned n = get_u8(r, f);
    if (r->bad) return;
    if (!need(r, n, f)) return;
    if (!name_ok((const char *)r->p + r->at, n, max)) {
        snprintf(r->err, r->errlen, "%s: %u bytes that are not 1-%zu of [A-Za-z0-9_.-]", f, n, max);
        r->bad = 1;
        return;
    }
    memcpy(out, r->p + r->at, n);
    out[n] = 0;
    r->at += n;
}

static void check_range(rd *r, const char *f, int i, float v, float lo, float hi)
{
    if (r->bad) return;
    if (!isfinite(v) || v < lo || v > hi) {
        snprintf(r->err, r->errlen, "%s[%d] is %g, outside [%g, %g]", f, i, (double)v, (double)lo, (double)hi);
        r->bad = 1;
    }
}

int srv_busmsg_decode(const uint8_t *p, size_t len, srv_busmsg *m, char *err, size_t errlen)
{
    rd r = { p, len, 0, err, errlen, 0 };
    memset(m, 0, sizeof *m);
    if (len < 4 || memcmp(p, SRV_BUSMSG_MAGIC, 4) != 0) {
        snprintf(err, errlen, "magic: not \"%s\" (%zu bytes, not a blushd bus message)", SRV_BUSMSG_MAGIC, len);
        return SRV_EFAIL;
    }
    r.at = 4;
    m->kind = (int)get_u8(&r, "kind");
    get_str(&r, m->origin, SRV_BUS_ORIGIN_MAX, "origin");
    m->pub = get_u64(&r, "pub");
    if (r.bad) return SRV_EFAIL;
    if (m->kind == SRV_BUSMSG_STATE) {
        get_str(&r, m->subject, WIRE_NAME_MAX, "subject");
        get_str(&r, m->instance, WIRE_NAME_MAX, "instance");
        m->seq = get_u32(&r, "seq");
        m->curves_seq = get_u32(&r, "curves_seq");
        m->global_scale = get_f32(&r, "global_scale");
        check_range(&r, "global_scale", 0, m->global_scale, 0.0f, RIG_GLOBAL_SCALE_MAX);
        m->nb = (int)get_u16(&r, "nb");
        if (!r.bad && m->nb > RIG_MAX_BASES) {
            snprintf(err, errlen, "nb is %d, over %d bases", m->nb, RIG_MAX_BASES);
            return SRV_EFAIL;
        }
        for (int i = 0; i < m->nb && !r.bad; i++) {
            m->weights[i] = get_f32(&r, "weights");
            check_range(&r, "weights", i, m->weights[i], 0.0f, 1.0f);
        }
        for (int i = 0; i < m->nb && !r.bad; i++) {
            m->derived[i] = get_f32(&r, "derived");
            check_range(&r, "derived", i, m->derived[i], 0.0f, 1.0f);
        }
        unsigned hc = get_u8(&r, "has_curves");
        if (!r.bad && hc > 1) {
            snprintf(err, errlen, "has_curves is %u, not 0 or 1", hc);
            return SRV_EFAIL;
        }
        m->has_curves = (int)hc;
        for (int i = 0; m->has_curves && i < WIRE_NCURVES && !r.bad; i++) {
            m->curves[i] = get_f32(&r, "curves");
            if (!r.bad && !wire_curve_value_valid(i, m->curves[i])) {
                snprintf(err, errlen, "curves[%d] (%s) is %g, outside its range", i, wire_curve_names[i],
                         (double)m->curves[i]);
                return SRV_EFAIL;
            }
        }
    } else if (m->kind == SRV_BUSMSG_SUBJECT) {
        m->op = (int)get_u8(&r, "op");
        if (!r.bad && m->op != SRV_BUSMSG_STORED && m->op != SRV_BUSMSG_REMOVED) {
            snprintf(err, errlen, "op is %d, not 1 (stored) or 2 (removed)", m->op);
            return SRV_EFAIL;
        }
        get_str(&r, m->subject, WIRE_NAME_MAX, "subject");
    } else {
        snprintf(err, errlen, "kind is %d, not 1 (state) or 2 (subject)", m->kind);
        return SRV_EFAIL;
    }
    if (r.bad) return SRV_EFAIL;
    if (r.at != len) {
        snprintf(err, errlen, "%zu trailing bytes after a complete message of %zu", len - r.at, r.at);
        return SRV_EFAIL;
    }
    return 0;
}
