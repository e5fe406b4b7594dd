/* RFC 6455 server-side codec: SHA-1, base64, HTTP request heads, the
 * opening handshake and client frames. No I/O (wire.h, WebSocket section). */
#include "wire.h"

#include <string.h>

const char *ws_strerror(int code)
{
    switch (code) {
#define WS__ERR_TEXT(name, v, text) case v: return text;
        WS_ERRNO_MAP(WS__ERR_TEXT)
#undef WS__ERR_TEXT
    }
    return "unknown error";
}

/* ------------------------------------------------------------------ */
/* SHA-1 (FIPS 180-4 section 6.1)                                      */

static uint32_t rol(uint32_t x, int n) { return (x << n) | (x >> (32 - n)); }

static void sha1_block(uint32_t h[5], const uint8_t *p)
{
    uint32_t w[80];
    for (int i = 0; i < 16; i++)
        w[i] = (uint32_t)p[4 * i] << 24 | (uint32_t)p[4 * i + 1] << 16 | (uint32_t)p[4 * i + 2] << 8 | p[4 * i + 3];
    for (int i = 16; i < 80; i++) w[i] = rol(w[i - 3] ^ w[i - 8] ^ w[i - 14] ^ w[i - 16], 1);
    uint32_t a = h[0], b = h[1], c = h[2], d = h[3], e = h[4];
    for (int i = 0; i < 80; i++) {
        uint32_t f, k;
        if (i < 20) { f = (b & c) | (~b & d); k = 0x5A827999u; }
        else if (i < 40) { f = b ^ c ^ d; k = 0x6ED9EBA1u; }
        else if (i < 60) { f = (b & c) | (b & d) | (c & d); k = 0x8F1BBCDCu; }
        else { f = b ^ c ^ d; k = 0xCA62C1D6u; }
        uint32_t t = rol(a, 5) + f + e + k + w[i];
        e = d;
        d = c;
        c = rol(b, 30);
        b = a;
        a = t;
    }
    h[0] += a;
    h[1] += b;
    h[2] += c;
    h[3] += d;
    h[4] += e;
}

void ws_sha1_init(ws_sha1_ctx *c)
{
    static const uint32_t iv[5] = { 0x67452301u, 0xEFCDAB89u, 0x98BADCFEu, 0x10325476u, 0xC3D2E1F0u };
    memcpy(c->h, iv, sizeof iv);
    c->bytes = 0;
    c->fill = 0;
}

void ws_sha1_update(ws_sha1_ctx *c, const void *data, size_t len)
{
    const uint8_t *p = data;
    c->bytes += len;
    while (len > 0) {
        if (c->fill == 0 && len >= 64) {
            sha1_block(c->h, p);
            p += 64;
            len -= 64;
            continue;
        }
        size_t k = 64 - c->fill < len ? 64 - c->fill : len;
        memcpy(c->block + c->fill, p, k);
        c->fill += k;
        p += k;
        len -= k;
        if (c->fill == 64) {
            sha1_block(c->h, c->block);
            c->fill = 0;
        }
    }
}

void ws_sha1_final(ws_sha1_ctx *c, uint8_t digest[20])
{
    uint64_t bits = c->bytes * 8;
    uint8_t pad = 0x80;
    /* update() counts bytes, so save the length before padding. */
    ws_sha1_update(c, &pad, 1);
    uint8_t zero = 0;
    while (c->fill != 56) ws_sha1_update(c, &zero, 1);
    uint8_t len[8];
    for (int i = 0; i < 8; i++) len[i] = (uint8_t)(bits >> (56 - 8 * i));
    ws_sha1_update(c, len, 8);
    for (int i = 0; i < 5; i++) {
        digest[4 * i] = (uint8_t)(c->h[i] >> 24);
        digest[4 * i + 1] = (uint8_t)(c->h[i] >> 16);
        digest[4 * i + 2] = (uint8_t)(c->h[i] >> 8);
        digest[4 * i + 3] = (uint8_t)c->h[i];
    }
}

void ws_sha1(const void *data, size_t len, uint8_t digest[20])
{
    ws_sha1_ctx c;
    ws_sha1_init(&c);
    ws_sha1_update(&c, data, len);
    ws_sha1_final(&c, digest);
}

/* ------------------------------------------------------------------ */
/* base64 (RFC 4648 section 4)                                         */

static const char b64[] = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";

int ws_base64_encode(const uint8_t *src, size_t n, char *dst, size_t cap)
{
    size_t need = (n + 2) / 3 * 4;
    if (cap < need + 1) {
        if (cap) dst[0] = 0;
        return WS_ELIMIT;
    }
    size_t o = 0;
    for (size_t i = 0; i < n; i += 3) {
        uint32_t v = (uint32_t)src[i] << 16;
        if (i + 1 < n) v |= (uint32_t)src[i + 1] << 8;
        if (i + 2 < n) v |= src[i + 2];
        dst[o++] = b64[v >> 18 & 63];
        dst[o++] = b64[v >> 12 & 63];
        dst[o++] = i + 1 < n ? b64[v >> 6 & 63] : '=';
        dst[o++] = i + 2 < n ? b64[v & 63] : '=';
    }
    dst[o] = 0;
    return (int)o;
}

static int b64_value(char ch)
{
    if (ch >= 'A' && ch <= 'Z') return ch - 'A';
    if (ch >= 'a' && ch <= 'z') return ch - 'a' + 26;
    if (ch >= '0' && ch <= '9') return ch - '0' + 52;
    if (ch == '+') return 62;
    if (ch == '/') return 63;
    return -1;
}

int ws_base64_decode(const char *src, size_t n, uint8_t *dst, size_t cap)
{
    if (n % 4) return WS_EMALFORMED;
    size_t o = 0;
    for (size_t i = 0; i < n; i += 4) {
        int pad = 0, v[4];
        for (int k = 0; k < 4; k++) {
            if (src[i + k] == '=') {
                /* Padding only at the very end, at most two, and nothing
                 * but padding after it. */
                if (i + 4 != n || k < 2) return WS_EMALFORMED;
                pad++;
                v[k] = 0;
                continue;
            }
            if (pad) return WS_EMALFORMED;
            v[k] = b64_value(src[i + k]);
            if (v[k] < 0) return WS_EMALFORMED;
        }
        uint32_t w = (uint32_t)v[0] << 18 | (uint32_t)v[1] << 12 | (uint32_t)v[2] << 6 | (uint32_t)v[3];
        int out = 3 - pad;
        /* Canonical form: the bits the padding drops must be zero. */
        if ((pad == 1 && (w & 0xFF)) || (pad == 2 && (w & 0xFFFF))) return WS_EMALFORMED;
        if (o + (size_t)out > cap) return WS_ELIMIT;
        dst[o++] = (uint8_t)(w >> 16);
        if (out > 1) dst[o++] = (uint8_t)(w >> 8);
        if (out > 2) dst[o++] = (uint8_t)w;
    }
    return (int)o;
}

void ws_accept_key(const char *key, size_t len, char out[WS_ACCEPT_LEN + 1])
{
    static const char guid[] = "258EAFA5-E914-47DA-95CA-C5AB0DC85B11";
    ws_sha1_ctx c;
    uint8_t d[20];
    ws_sha1_init(&c);
    ws_sha1_update(&c, key, len);
    ws_sha1_update(&c, guid, sizeof guid - 1);
    ws_sha1_final(&c, d);
    ws_base64_encode(d, 20, out, WS_ACCEPT_LEN + 1);
}

/* ------------------------------------------------------------------ */
/* HTTP request heads                                                  */

/* tchar of RFC 9110 section 5.6.2. */
static int is_tchar(unsigned char ch)
{
    if ((ch >= 'a' && ch <= 'z') || (ch >= 'A' && ch <= 'Z') || (ch >= '0' && ch <= '9')) return 1;
    return ch && strchr("!#$%&'*+-.^_`|~", ch) != NULL;
}

/* The end of the line starting at p (the index of its LF), or -1. */
static long line_end(const char *buf, size_t len, size_t p)
{
    const char *nl = memchr(buf + p, '\n', len - p);
    return nl ? (long)(nl - buf) : -1;
}

int ws_http_parse(const char *buf, size_t len, size_t max_head, ws_http_request *out)
{
    memset(out, 0, sizeof *out);
    size_t scan = len < max_head ? len : max_head;
    /* Request line: METHOD SP TARGET SP HTTP/1.x */
    long e = line_end(buf, scan, 0);
    if (e < 0) return len >= max_head ? WS_ELIMIT : 0;
    size_t le = (size_t)e;
    size_t lend = le > 0 && buf[le - 1] == '\r' ? le - 1 : le;
    size_t i = 0;
    while (i < lend && is_tchar((unsigned char)buf[i])) i++;
    if (i == 0 || i >= lend || buf[i] != ' ') return WS_EMALFORMED;
    out->method = (ws_view){ buf, i };
    size_t t0 = ++i;
    while (i < lend && (unsigned char)buf[i] > 0x20 && (unsigned char)buf[i] < 0x7f) i++;
    if (i == t0 || i >= lend || buf[i] != ' ') return WS_EMALFORMED;
    out->target = (ws_view){ buf + t0, i - t0 };
    i++;
    if (lend - i != 8 || memcmp(buf + i, "HTTP/1.", 7) != 0 || buf[i + 7] < '0' || buf[i + 7] > '9')
        return WS_EMALFORMED;
    out->minor = buf[i + 7] - '0';
    size_t p = le + 1;
    /* Header fields until an empty line. */
    for (;;) {
        e = line_end(buf, scan, p);
        if (e < 0) return len >= max_head ? WS_ELIMIT : 0;
        le = (size_t)e;
        lend = le > p && buf[le - 1] == '\r' ? le - 1 : le;
        if (lend == p) return (int)(le + 1);
        /* obs-fold (a line starting with whitespace) is refused, as RFC
         * 9112 section 5.2 allows for a server. */
        size_t k = p;
        while (k < lend && is_tchar((unsigned char)buf[k])) k++;
        if (k == p || k >= lend || buf[k] != ':') return WS_EMALFORMED;
        ws_view name = { buf + p, k - p };
        k++;
        for (size_t j = k; j < lend; j++) {
            unsigned char ch = (unsigned char)buf[j];
            if ((ch < 0x20 && ch != '\t') || ch == 0x7f) return WS_EMALFORMED;
        }
        while (k < lend && (buf[k] == ' ' || buf[k] == '\t')) k++;
        size_t v1 = lend;
        while (v1 > k && (buf[v1 - 1] == ' ' || buf[v1 - 1] == '\t')) v1--;
        if (out->nheaders == WS_HTTP_MAX_HEADERS) return WS_ELIMIT;
        out->headers[out->nheaders++] = (ws_http_header){ name, { buf + k, v1 - k } };
        p = le + 1;
    }
}

static int ieq(ws_view v, const char *s)
{
    size_t n = strlen(s);
    if (v.len != n) return 0;
    for (size_t i = 0; i < n; i++) {
        char a = v.ptr[i], b = s[i];
        if (a >= 'A' && a <= 'Z') a = (char)(a - 'A' + 'a');
        if (b >= 'A' && b <= 'Z') b = (char)(b - 'A' + 'a');
        if (a != b) return 0;
    }
    return 1;
}

const ws_view *ws_http_header_get(const ws_http_request *r, const char *name)
{
    for (int i = 0; i < r->nheaders; i++)
        if (ieq(r->headers[i].name, name)) return &r->headers[i].value;
    return NULL;
}

int ws_http_has_token(const ws_http_request *r, const char *name, const char *token)
{
    for (int i = 0; i < r->nheaders; i++) {
        if (!ieq(r->headers[i].name, name)) continue;
        ws_view v = r->headers[i].value;
        size_t s = 0;
        while (s <= v.len) {
            size_t e = s;
            while (e < v.len && v.ptr[e] != ',') e++;
            size_t a = s, b = e;
            while (a < b && (v.ptr[a] == ' ' || v.ptr[a] == '\t')) a++;
            while (b > a && (v.ptr[b - 1] == ' ' || v.ptr[b - 1] == '\t')) b--;
            if (ieq((ws_view){ v.ptr + a, b - a }, token)) return 1;
            s = e + 1;
        }
    }
    return 0;
}

int ws_handshake_check(const ws_http_request *r, char accept[WS_ACCEPT_LEN + 1], const char **why)
{
    accept[0] = 0;
    *why = "";
    /* Methods are case-sensitive (RFC 9110 section 9.1). */
    if (r->method.len != 3 || memcmp(r->method.ptr, "GET", 3) != 0) { *why = "the method must be GET"; return 400; }
    if (r->minor < 1) { *why = "HTTP/1.1 or later is required"; return 400; }
    if (!ws_http_header_get(r, "Host")) { *why = "no Host header"; return 400; }
    if (!ws_http_has_token(r, "Upgrade", "websocket")) { *why = "no \"Upgrade: websocket\""; return 400; }
    if (!ws_http_has_token(r, "Connection", "upgrade")) { *why = "no \"Connection: Upgrade\""; return 400; }
    const ws_view *cl = ws_http_header_get(r, "Content-Length");
    if (ws_http_header_get(r, "Transfer-Encoding") || (cl && !(cl->len == 1 && cl->ptr[0] == '0'))) {
        *why = "an upgrade request has no body";
        return 400;
    }
    const ws_view *key = ws_http_header_get(r, "Sec-WebSocket-Key");
    uint8_t raw[18];
    if (!key || ws_base64_decode(key->ptr, key->len, raw, sizeof raw) != 16) {
        *why = "Sec-WebSocket-Key must be the base64 of 16 bytes";
        return 400;
    }
    const ws_view *ver = ws_http_header_get(r, "Sec-WebSocket-Version");
    if (!ver || ver->len != 2 || memcmp(ver->ptr, "13", 2) != 0) {
        *why = "Sec-WebSocket-Version must be 13";
        return 426;
    }
    ws_accept_key(key->ptr, key->len, accept);
    return 101;
}

/* ------------------------------------------------------------------ */
/* Frames                                                              */

int ws_frame_head_parse(const uint8_t *buf, size_t len, ws_frame *f)
{
    memset(f, 0, sizeof *f);
    if (len < 2) return 0;
    f->fin = buf[0] >> 7;
    f->opcode = buf[0] & 0x0F;
    f->masked = buf[1] >> 7;
    uint64_t n = buf[1] & 0x7F;
    size_t h = 2;
    if (n == 126) {
        if (len < 4) return 0;
        n = (uint64_t)buf[2] << 8 | buf[3];
        h = 4;
        if (n < 126) return WS_EMALFORMED;
    } else if (n == 127) {
        if (len < 10) return 0;
        n = 0;
        for (int i = 0; i < 8; i++) n = n << 8 | buf[2 + i];
        h = 10;
        if (n >> 63) return WS_EMALFORMED;
        if (n < 65536) return WS_EMALFORMED;
    }
    if (f->masked) {
        if (len < h + 4) return 0;
        memcpy(f->mask, buf + h, 4);
        h += 4;
    }
    f->length = n;
    f->head_len = h;
    return 1;
}

size_t ws_frame_head_write(uint8_t out[WS_HEAD_MAX], int opcode, int fin, uint64_t length, const uint8_t *mask)
{
    size_t h = 2;
    out[0] = (uint8_t)((fin ? 0x80 : 0) | (opcode & 0x0F));
    uint8_t m = mask ? 0x80 : 0;
    if (length < 126) {
        out[1] = (uint8_t)(m | length);
    } else if (length <= 0xFFFF) {
        out[1] = (uint8_t)(m | 126);
        out[2] = (uint8_t)(length >> 8);
        out[3] = (uint8_t)length;
        h = 4;
    } else {
        out[1] = (uint8_t)(m | 127);
        for (int i = 0; i < 8; i++) out[2 + i] = (uint8_t)(length >> (56 - 8 * i));
        h = 10;
    }
    if (mask) {
        memcpy(out + h, mask, 4);
        h += 4;
    }
    return h;
}

void ws_mask(uint8_t *p, size_t n, const uint8_t mask[4], uint64_t offset)
{
    for (size_t i = 0; i < n; i++) p[i] ^= mask[(offset + i) & 3];
}

int ws_utf8_valid(const uint8_t *p, size_t n)
{
    size_t i = 0;
    while (i < n) {
        uint8_t c = p[i];
        if (c < 0x80) { i++; continue; }
        int k;
        uint32_t cp, min;
        if ((c & 0xE0) == 0xC0) { k = 1; cp = c & 0x1F; min = 0x80; }
        else if ((c & 0xF0) == 0xE0) { k = 2; cp = c & 0x0F; min = 0x800; }
        else if ((c & 0xF8) == 0xF0) { k = 3; cp = c & 0x07; min = 0x10000; }
        else return 0;
        if (n - i <= (size_t)k) return 0;
        for (int j = 1; j <= k; j++) {
            if ((p[i + (size_t)j] & 0xC0) != 0x80) return 0;
            cp = cp << 6 | (p[i + (size_t)j] & 0x3F);
        }
        if (cp < min || cp > 0x10FFFF || (cp >= 0xD800 && cp <= 0xDFFF)) return 0;
        i += (size_t)k + 1;
    }
    return 1;
}

size_t ws_close_payload(uint8_t out[WS_CONTROL_MAX], int code, const char *reason)
{
    out[0] = (uint8_t)(code >> 8);
    out[1] = (uint8_t)code;
    size_t n = reason ? strlen(reason) : 0;
    if (n > WS_CONTROL_MAX - 2) {
        n = WS_CONTROL_MAX - 2;
        /* Never cut a UTF-8 sequence: back up to a lead byte. */
        while (n > 0 && ((uint8_t)reason[n] & 0xC0) == 0x80) n--;
    }
    if (n) memcpy(out + 2, reason, n);
    return 2 + n;
}

void ws_reader_init(ws_reader *r) { memset(r, 0, sizeof *r); }

/* Codes a peer may send (section 7.4): 1000-1003, 1007-1011 (1012-1014
 * are registered since), and the 3000-4999 ranges for libraries and
 * applications. 1004, 1005, 1006 and 1015 never appear on the wire. */
static int close_code_valid(int c)
{
    return (c >= 1000 && c <= 1003) || (c >= 1007 && c <= 1014) || (c >= 3000 && c <= 4999);
}

static int fail(ws_event *ev, int code, int close_code)
{
    ev->close_code = close_code;
    return code;
}

int ws_read(ws_reader *r, uint8_t *buf, size_t len, uint64_t max_message, ws_event *ev, size_t *consumed)
{
    memset(ev, 0, sizeof *ev);
    *consumed = 0;
    ws_frame f;
    int rc = ws_frame_head_parse(buf, len, &f);
    if (rc < 0) return fail(ev, WS_EMALFORMED, WS_CLOSE_PROTOCOL);
    if (rc == 0) return 0;
    /* Everything decidable from the head is decided before the payload
     * arrives, so a bad or oversized frame is never buffered. */
    if (buf[0] & 0x70) return fail(ev, WS_EPROTOCOL, WS_CLOSE_PROTOCOL); /* no extension negotiated */
    if (!f.masked) return fail(ev, WS_EPROTOCOL, WS_CLOSE_PROTOCOL);     /* section 5.1 */
    int control = f.opcode >= 8;
    if (control) {
        if (f.opcode > WS_OP_PONG) return fail(ev, WS_EPROTOCOL, WS_CLOSE_PROTOCOL);
        if (!f.fin || f.length > WS_CONTROL_MAX) return fail(ev, WS_EPROTOCOL, WS_CLOSE_PROTOCOL);
    } else {
        if (f.opcode > WS_OP_BINARY) return fail(ev, WS_EPROTOCOL, WS_CLOSE_PROTOCOL);
        if (f.opcode == WS_OP_CONT && !r->in_message) return fail(ev, WS_EPROTOCOL, WS_CLOSE_PROTOCOL);
        if (f.opcode != WS_OP_CONT && r->in_message) return fail(ev, WS_EPROTOCOL, WS_CLOSE_PROTOCOL);
        if (f.opcode == WS_OP_TEXT) return fail(ev, WS_EUNSUPPORTED, WS_CLOSE_UNSUPPORTED);
        uint64_t before = f.opcode == WS_OP_CONT ? r->size : 0;
        if (f.length > max_message || before > max_message - f.length) return fail(ev, WS_ELIMIT, WS_CLOSE_TOO_BIG);
    }
    if (len - f.head_len < f.length) return 0;
    uint8_t *pl = buf + f.head_len;
    size_t n = (size_t)f.length;
    ws_mask(pl, n, f.mask, 0);
    ev->payload = pl;
    ev->len = n;
    if (control) {
        if (f.opcode == WS_OP_CLOSE) {
            if (n == 1) return fail(ev, WS_EPROTOCOL, WS_CLOSE_PROTOCOL);
            ev->close_code = WS_CLOSE_NO_STATUS;
            if (n >= 2) {
                int code = pl[0] << 8 | pl[1];
                if (!close_code_valid(code)) return fail(ev, WS_EPROTOCOL, WS_CLOSE_PROTOCOL);
                if (!ws_utf8_valid(pl + 2, n - 2)) return fail(ev, WS_EBADDATA, WS_CLOSE_BAD_DATA);
                ev->close_code = code;
                ev->reason = pl + 2;
                ev->reason_len = n - 2;
            }
            ev->kind = WS_EV_CLOSE;
        } else {
            ev->kind = f.opcode == WS_OP_PING ? WS_EV_PING : WS_EV_PONG;
        }
        *consumed = f.head_len + n;
        return 1;
    }
    ev->kind = WS_EV_DATA;
    ev->first = f.opcode != WS_OP_CONT;
    ev->last = f.fin;
    if (ev->first) {
        r->opcode = f.opcode;
        r->size = 0;
    }
    ev->opcode = r->opcode;
    r->size += n;
    ev->message_size = r->size;
    r->in_message = !f.fin;
    *consumed = f.head_len + n;
    return 1;
}
