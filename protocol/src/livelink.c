/* Live Link Face packets (version 6) and the curve names of PROTOCOL.md 1.1.
 * Like the rest of the codec: bytes in, structure out, no I/O. The layout
 * is documented in data/livelink's README (checked against the recordings
 * of think-biq/LLV); everything is big-endian, unlike the Blush wire. */
#include <math.h>
#include <string.h>

#include "wire.h"

/* pi as a float bound: the rotations of Live Link Face are radians. */
#define LL_PI 3.14159265358979323846f

int wire_curve_index(wire_str name) { return arkit_curve_index(name.ptr, name.len); }

int wire_curve_value_valid(int index, float v)
{
    if (!isfinite(v) || index < 0 || index >= WIRE_NCURVES) return 0;
    if (index < WIRE_CURVE_SHAPES) return v >= 0.0f && v <= 1.0f;
    return v >= -LL_PI && v <= LL_PI;
}

const char *wire_ll_err_label(int code)
{
    switch (code) {
#define WIRE__LL_LABEL(name, v, label, text) case v: return label;
        WIRE_LL_ERR_MAP(WIRE__LL_LABEL)
#undef WIRE__LL_LABEL
    default: return "unknown";
    }
}

const char *wire_ll_strerror(int code)
{
    switch (code) {
#define WIRE__LL_TEXT(name, v, label, text) case v: return text;
        WIRE_LL_ERR_MAP(WIRE__LL_TEXT)
#undef WIRE__LL_TEXT
    case 0: return "success";
    default: return "unknown error";
    }
}

static uint32_t be32(const uint8_t *p)
{
    return ((uint32_t)p[0] << 24) | ((uint32_t)p[1] << 16) | ((uint32_t)p[2] << 8) | (uint32_t)p[3];
}
static void put_be32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)(v >> 24); p[1] = (uint8_t)(v >> 16); p[2] = (uint8_t)(v >> 8); p[3] = (uint8_t)v;
}
static float bef32(const uint8_t *p) { uint32_t u = be32(p); float f; memcpy(&f, &u, 4); return f; }

/* A string field: u32 length then bytes, the length checked against what
 * is left before anything is read past it. */
static int rd_name(const uint8_t *buf, size_t len, size_t *off, wire_str *out)
{
    if (len - *off < 4) return WIRE_LL_ETRUNCATED;
    uint32_t n = be32(buf + *off);
    *off += 4;
    if (n > len - *off) return WIRE_LL_ETRUNCATED;
    if (n == 0 || n > WIRE_LL_NAME_MAX) return WIRE_LL_ENAME;
    out->ptr = (const char *)(buf + *off);
    out->len = (uint16_t)n;
    *off += n;
    return 0;
}

static int ll_parse(const uint8_t *buf, size_t len, wire_ll_packet *out, int check_values);

int wire_ll_parse(const uint8_t *buf, size_t len, wire_ll_packet *out) { return ll_parse(buf, len, out, 1); }
int wire_ll_parse_raw(const uint8_t *buf, size_t len, wire_ll_packet *out) { return ll_parse(buf, len, out, 0); }

static int ll_parse(const uint8_t *buf, size_t len, wire_ll_packet *out, int check_values)
{
    memset(out, 0, sizeof *out);
    int rc;
    size_t off = 0;
    if (!buf || len < 1) return WIRE_LL_ETRUNCATED;
    /* The version decides the layout, so it is checked before any length. */
    if (buf[0] != WIRE_LL_VERSION) return WIRE_LL_EVERSION;
    off = 1;
    wire_ll_packet p;
    memset(&p, 0, sizeof p);
    if ((rc = rd_name(buf, len, &off, &p.device)) < 0) return rc;
    if ((rc = rd_name(buf, len, &off, &p.subject)) < 0) return rc;
    if (len - off < 17) return WIRE_LL_ETRUNCATED;
    p.frame = (int32_t)be32(buf + off);
    p.subframe = bef32(buf + off + 4);
    p.rate_num = (int32_t)be32(buf + off + 8);
    p.rate_den = (int32_t)be32(buf + off + 12);
    p.count = buf[off + 16];
    off += 17;
    if (p.count != WIRE_NCURVES) return WIRE_LL_ECOUNT;
    if (len - off < (size_t)p.count * 4) return WIRE_LL_ETRUNCATED;
    if (len - off > (size_t)p.count * 4) return WIRE_LL_ETRAILING;
    if (p.rate_num <= 0 || p.rate_den <= 0) return WIRE_LL_ERATE;
    /* The sub-frame is nominally in [0, 1), but senders let it run on (the
     * reference recordings reach 2.4): any finite non-negative value is
     * taken as is, frame time = frame + sub-frame. Past 2^24 a float no
     * longer resolves a frame. */
    if (!isfinite(p.subframe) || p.subframe < 0.0f || p.subframe >= 16777216.0f) return WIRE_LL_EVALUE;
    for (int i = 0; i < p.count; i++) {
        p.curves[i] = bef32(buf + off + 4 * (size_t)i);
        if (check_values && !wire_curve_value_valid(i, p.curves[i])) return WIRE_LL_EVALUE;
    }
    *out = p;
    return 0;
}

int wire_ll_write(const wire_ll_packet *p, uint8_t *buf, size_t cap)
{
    if (!p || p->count < 0 || p->count > WIRE_NCURVES || (p->device.len && !p->device.ptr) ||
        (p->subject.len && !p->subject.ptr))
        return WIRE_EINVAL;
    size_t need = 1 + 4 + p->device.len + 4 + p->subject.len + 17 + 4 * (size_t)p->count;
    if (!buf || cap < need) return WIRE_ENOSPACE;
    size_t off = 0;
    buf[off++] = WIRE_LL_VERSION;
    put_be32(buf + off, p->device.len);
    memcpy(buf + off + 4, p->device.ptr, p->device.len);
    off += 4 + p->device.len;
    put_be32(buf + off, p->subject.len);
    memcpy(buf + off + 4, p->subject.ptr, p->subject.len);
    off += 4 + p->subject.len;
    uint32_t u;
    put_be32(buf + off, (uint32_t)p->frame);
    memcpy(&u, &p->subframe, 4);
    put_be32(buf + off + 4, u);
    put_be32(buf + off + 8, (uint32_t)p->rate_num);
    put_be32(buf + off + 12, (uint32_t)p->rate_den);
    buf[off + 16] = (uint8_t)p->count;
    off += 17;
    for (int i = 0; i < p->count; i++) {
        memcpy(&u, &p->curves[i], 4);
        put_be32(buf + off, u);
        off += 4;
    }
    return (int)need;
}
