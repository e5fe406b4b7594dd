/* protocol/src/ws.c: SHA-1 (FIPS 180 / RFC 3174 vectors), base64 (RFC 4648),
 * the Sec-WebSocket-Accept of RFC 6455's example, HTTP request heads and
 * client frames. Every parser input is fed whole, one byte at a time and
 * split at every offset, always ending right before a PROT_NONE page, so a
 * read past the end crashes the test. */
#include <sys/mman.h>
#include <unistd.h>

#include "test.h"
#include "wire.h"

/* ------------------------------------------------------------------ */
/* Input that ends at an unreadable page                               */

typedef struct guard {
    uint8_t *map;
    size_t maplen;
    uint8_t *p; /* n bytes ending at the guard page */
} guard;

static void guard_make(guard *g, const void *src, size_t n)
{
    size_t page = (size_t)sysconf(_SC_PAGESIZE);
    size_t data = (n + page - 1) / page * page;
    if (data == 0) data = page;
    g->maplen = data + page;
    g->map = mmap(NULL, g->maplen, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
    ASSERT(g->map != MAP_FAILED);
    ASSERT(mprotect(g->map + data, page, PROT_NONE) == 0);
    g->p = g->map + data - n;
    if (n) memcpy(g->p, src, n);
}

static void guard_free(guard *g) { munmap(g->map, g->maplen); }

static void hexs(const uint8_t *d, size_t n, char *out)
{
    for (size_t i = 0; i < n; i++) sprintf(out + 2 * i, "%02x", d[i]);
    out[2 * n] = 0;
}

/* ------------------------------------------------------------------ */
/* SHA-1                                                               */

static void sha1_hex(const void *d, size_t n, char out[41])
{
    uint8_t dg[20];
    ws_sha1(d, n, dg);
    hexs(dg, 20, out);
}

static void test_sha1_vectors(void)
{
    char h[41];
    sha1_hex("", 0, h);
    ASSERT_STR_EQ(h, "da39a3ee5e6b4b0d3255bfef95601890afd80709");
    sha1_hex("abc", 3, h);
    ASSERT_STR_EQ(h, "a9993e364706816aba3e25717850c26c9cd0d89d");
    const char *m2 = "abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq";
    sha1_hex(m2, strlen(m2), h);
    ASSERT_STR_EQ(h, "84983e441c3bd26ebaae4aa1f95129e5e54670f1");
    /* FIPS 180-2 appendix A.3: a million 'a', fed in uneven pieces. */
    ws_sha1_ctx c;
    ws_sha1_init(&c);
    char a[1000];
    memset(a, 'a', sizeof a);
    size_t left = 1000000, k = 1;
    while (left) {
        size_t n = k < left ? k : left;
        ws_sha1_update(&c, a, n);
        left -= n;
        k = k % 997 + 1;
    }
    uint8_t dg[20];
    ws_sha1_final(&c, dg);
    hexs(dg, 20, h);
    ASSERT_STR_EQ(h, "34aa973cd4c4daa4f61eeb2bdbad27316534016f");
    /* RFC 3174 test 4: 80 bytes ten times (crosses block edges unevenly). */
    const char *t4 = "0123456701234567012345670123456701234567012345670123456701234567";
    ws_sha1_init(&c);
    for (int i = 0; i < 10; i++) ws_sha1_update(&c, t4, strlen(t4));
    ws_sha1_final(&c, dg);
    hexs(dg, 20, h);
    ASSERT_STR_EQ(h, "dea356a2cddd90c7a7ecedc5ebb563934f460452");
    /* Lengths around the padding edge (55, 56, 63, 64 bytes) agree between
     * one call and a split at every offset. */
    for (size_t n = 50; n <= 70; n++) {
        char ref[41];
        sha1_hex(a, n, ref);
        for (size_t cut = 0; cut <= n; cut++) {
            ws_sha1_init(&c);
            ws_sha1_update(&c, a, cut);
            ws_sha1_update(&c, a + cut, n - cut);
            ws_sha1_final(&c, dg);
            hexs(dg, 20, h);
            ASSERT_STR_EQ(h, ref);
        }
    }
    /* 56 'a' is known independently (two-block padding). */
    sha1_hex(a, 56, h);
    ASSERT_STR_EQ(h, "c2db330f6083854c99d4b5bfb6e8f29f201be699");
}

/* ------------------------------------------------------------------ */
/* base64 and the accept key                                           */

static void test_base64(void)
{
    static const char *v[][2] = { { "", "" },         { "f", "Zg==" },         { "fo", "Zm8=" },
                                  { "foo", "Zm9v" },  { "foob", "Zm9vYg==" },  { "fooba", "Zm9vYmE=" },
                                  { "foobar", "Zm9vYmFy" } };
    for (size_t i = 0; i < sizeof v / sizeof v[0]; i++) {
        char out[32];
        ASSERT_EQ_INT(ws_base64_encode((const uint8_t *)v[i][0], strlen(v[i][0]), out, sizeof out), strlen(v[i][1]));
        ASSERT_STR_EQ(out, v[i][1]);
        uint8_t d[16];
        guard g;
        guard_make(&g, v[i][1], strlen(v[i][1]));
        ASSERT_EQ_INT(ws_base64_decode((const char *)g.p, strlen(v[i][1]), d, sizeof d), strlen(v[i][0]));
        guard_free(&g);
        ASSERT(memcmp(d, v[i][0], strlen(v[i][0])) == 0);
    }
    char small[4];
    ASSERT_EQ_INT(ws_base64_encode((const uint8_t *)"foo", 3, small, sizeof small), WS_ELIMIT);
    static const char *bad[] = { "Zg=", "Z===", "Zh==", "Zm9", "Zm9v!A==", "=Zm9", "Zg==Zg==", "Zm=v" };
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        uint8_t d[16];
        ASSERT_EQ_INT(ws_base64_decode(bad[i], strlen(bad[i]), d, sizeof d), WS_EMALFORMED);
    }
    uint8_t d2[2];
    ASSERT_EQ_INT(ws_base64_decode("Zm9v", 4, d2, sizeof d2), WS_ELIMIT);
}

static void test_accept_key(void)
{
    /* RFC 6455 section 1.3. */
    char acc[WS_ACCEPT_LEN + 1];
    ws_accept_key("dGhlIHNhbXBsZSBub25jZQ==", 24, acc);
    ASSERT_STR_EQ(acc, "s3pPLMBiTxaQ9kYGzzhZRbK+xOo=");
}

/* ------------------------------------------------------------------ */
/* HTTP                                                                */

static const char upgrade_req[] =
    "GET /ws HTTP/1.1\r\n"
    "Host: server.example.com\r\n"
    "Upgrade: websocket\r\n"
    "Connection: keep-alive, Upgrade\r\n"
    "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
    "Origin: http://example.com\r\n"
    "Sec-WebSocket-Protocol: chat, blush.v1\r\n"
    "Sec-WebSocket-Version: 13\r\n"
    "\r\n"
    "\x82\x80"; /* a frame already behind the head */

/* Parses every prefix of req: 0 until the head is complete, then its length. */
static void parse_prefixes(const char *req, size_t n, size_t max_head, int want)
{
    ws_http_request rq;
    for (size_t k = 0; k <= n; k++) {
        guard g;
        guard_make(&g, req, k);
        int rc = ws_http_parse((const char *)g.p, k, max_head, &rq);
        guard_free(&g);
        if (want > 0 && k < (size_t)want) ASSERT_EQ_INT(rc, 0);
        else if (want > 0) ASSERT_EQ_INT(rc, want);
        else if (rc != 0) { ASSERT_EQ_INT(rc, want); return; }
    }
    if (want < 0) {
        guard g;
        guard_make(&g, req, n);
        ASSERT_EQ_INT(ws_http_parse((const char *)g.p, n, max_head, &rq), want);
        guard_free(&g);
    }
}

static void test_http_parse(void)
{
    size_t n = sizeof upgrade_req - 1;
    int head = (int)(n - 2);
    parse_prefixes(upgrade_req, n, 8192, head);
    ws_http_request rq;
    ASSERT_EQ_INT(ws_http_parse(upgrade_req, n, 8192, &rq), head);
    ASSERT_EQ_INT(rq.method.len, 3);
    ASSERT(!memcmp(rq.target.ptr, "/ws", 3) && rq.target.len == 3);
    ASSERT_EQ_INT(rq.minor, 1);
    ASSERT_EQ_INT(rq.nheaders, 7);
    const ws_view *host = ws_http_header_get(&rq, "host");
    ASSERT(host && host->len == 18 && !memcmp(host->ptr, "server.example.com", 18));
    ASSERT(ws_http_has_token(&rq, "connection", "upgrade"));
    ASSERT(ws_http_has_token(&rq, "Sec-WebSocket-Protocol", "blush.v1"));
    ASSERT(!ws_http_has_token(&rq, "Sec-WebSocket-Protocol", "blush"));
    char acc[WS_ACCEPT_LEN + 1];
    const char *why;
    ASSERT_EQ_INT(ws_handshake_check(&rq, acc, &why), 101);
    ASSERT_STR_EQ(acc, "s3pPLMBiTxaQ9kYGzzhZRbK+xOo=");

    /* Bare LF line ends and whitespace around values. */
    const char *lf = "GET / HTTP/1.0\nX-A:  b c \t\n\n";
    parse_prefixes(lf, strlen(lf), 8192, (int)strlen(lf));
    ASSERT_EQ_INT(ws_http_parse(lf, strlen(lf), 8192, &rq), (int)strlen(lf));
    ASSERT(rq.headers[0].value.len == 3 && !memcmp(rq.headers[0].value.ptr, "b c", 3));
    ASSERT_EQ_INT(rq.minor, 0);

    /* Over the head limit, while still incomplete or complete. */
    parse_prefixes(upgrade_req, n, 64, WS_ELIMIT);
    ASSERT_EQ_INT(ws_http_parse(upgrade_req, n, 100, &rq), WS_ELIMIT);
    /* Too many headers. */
    char many[4096] = "GET / HTTP/1.1\r\n";
    for (int i = 0; i < WS_HTTP_MAX_HEADERS + 1; i++) strcat(many, "A: b\r\n");
    strcat(many, "\r\n");
    ASSERT_EQ_INT(ws_http_parse(many, strlen(many), 8192, &rq), WS_ELIMIT);

    static const char *bad[] = {
        "GET /ws\r\n\r\n",                       /* no version */
        "GET /ws HTTP/2.0\r\n\r\n",              /* not 1.x */
        "GET  /ws HTTP/1.1\r\n\r\n",             /* empty target */
        "G(T / HTTP/1.1\r\n\r\n",                /* method not a token */
        "GET / HTTP/1.1\r\nBad Name: x\r\n\r\n", /* space in a name */
        "GET / HTTP/1.1\r\nA: b\r\n c\r\n\r\n",  /* obs-fold */
        "GET / HTTP/1.1\r\nA: b\x01\r\n\r\n",    /* control byte */
        "GET / HTTP/1.1\r\n: x\r\n\r\n",         /* empty name */
        "GET /\x7f HTTP/1.1\r\n\r\n",            /* DEL in the target */
    };
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) parse_prefixes(bad[i], strlen(bad[i]), 8192, WS_EMALFORMED);
}

static int check(const char *req, char *acc, const char **why)
{
    ws_http_request rq;
    int n = ws_http_parse(req, strlen(req), 8192, &rq);
    ASSERT_EQ_INT(n, (int)strlen(req));
    return ws_handshake_check(&rq, acc, why);
}

static void test_handshake_check(void)
{
    char acc[WS_ACCEPT_LEN + 1];
    const char *why;
#define REQ(method, ver, extra) method " /ws HTTP/1." ver "\r\nHost: h\r\n" extra "\r\n"
#define OKH "Upgrade: WebSocket\r\nConnection: upgrade\r\nSec-WebSocket-Key: AQIDBAUGBwgJCgsMDQ4PEA==\r\n"
    ASSERT_EQ_INT(check(REQ("GET", "1", OKH "Sec-WebSocket-Version: 13\r\n"), acc, &why), 101);
    ASSERT_EQ_INT(strlen(acc), WS_ACCEPT_LEN);
    ASSERT_EQ_INT(check(REQ("GET", "1", OKH "Sec-WebSocket-Version: 8\r\n"), acc, &why), 426);
    ASSERT_STR_CONTAINS(why, "13");
    ASSERT_EQ_INT(check(REQ("GET", "1", OKH), acc, &why), 426);
    ASSERT_EQ_INT(check(REQ("POST", "1", OKH "Sec-WebSocket-Version: 13\r\n"), acc, &why), 400);
    ASSERT_EQ_INT(check(REQ("get", "1", OKH "Sec-WebSocket-Version: 13\r\n"), acc, &why), 400);
    ASSERT_EQ_INT(check(REQ("GET", "0", OKH "Sec-WebSocket-Version: 13\r\n"), acc, &why), 400);
    ASSERT_EQ_INT(check(REQ("GET", "1", OKH "Sec-WebSocket-Version: 13\r\nContent-Length: 5\r\n"), acc, &why), 400);
    ASSERT_EQ_INT(check("GET /ws HTTP/1.1\r\n" OKH "Sec-WebSocket-Version: 13\r\n\r\n", acc, &why), 400); /* no Host */
    ASSERT_EQ_INT(check(REQ("GET", "1", "Upgrade: websocket\r\nConnection: keep-alive\r\n"
                                        "Sec-WebSocket-Key: AQIDBAUGBwgJCgsMDQ4PEA==\r\nSec-WebSocket-Version: 13\r\n"),
                        acc, &why), 400);
    ASSERT_EQ_INT(check(REQ("GET", "1", "Upgrade: h2c\r\nConnection: upgrade\r\n"
                                        "Sec-WebSocket-Key: AQIDBAUGBwgJCgsMDQ4PEA==\r\nSec-WebSocket-Version: 13\r\n"),
                        acc, &why), 400);
    /* A key of 15 bytes, and one that is not base64. */
    ASSERT_EQ_INT(check(REQ("GET", "1", "Upgrade: websocket\r\nConnection: Upgrade\r\n"
                                        "Sec-WebSocket-Key: AQIDBAUGBwgJCgsMDQ4P\r\nSec-WebSocket-Version: 13\r\n"),
                        acc, &why), 400);
    ASSERT_EQ_INT(check(REQ("GET", "1", "Upgrade: websocket\r\nConnection: Upgrade\r\n"
                                        "Sec-WebSocket-Key: not*base64*at*all*here==\r\nSec-WebSocket-Version: 13\r\n"),
                        acc, &why), 400);
#undef REQ
#undef OKH
}

/* ------------------------------------------------------------------ */
/* Frames                                                              */

static const uint8_t MASK[4] = { 0x37, 0xfa, 0x21, 0x3d };

/* Appends one client frame (masked with MASK unless unmasked). */
static size_t put_frame(uint8_t *out, int first_byte, const void *payload, size_t n, int masked)
{
    uint8_t head[WS_HEAD_MAX];
    size_t h = ws_frame_head_write(head, first_byte & 0x0F, first_byte & 0x80, n, masked ? MASK : NULL);
    head[0] = (uint8_t)first_byte; /* RSV bits as given */
    memcpy(out, head, h);
    if (n) memcpy(out + h, payload, n);
    if (masked) ws_mask(out + h, n, MASK, 0);
    return h + n;
}

/* Feeds in[0..n) in the pieces that cuts[] gives (ascending offsets, the
 * last == n) to a fresh reader; summarises every event in out. */
static void feed(const uint8_t *in, size_t n, const size_t *cuts, int ncuts, uint64_t max, char *out, size_t cap)
{
    ws_reader rd;
    ws_reader_init(&rd);
    uint8_t *pend = malloc(n + 1);
    size_t plen = 0, at = 0;
    out[0] = 0;
    for (int c = 0; c < ncuts; c++) {
        memcpy(pend + plen, in + at, cuts[c] - at);
        plen += cuts[c] - at;
        at = cuts[c];
        for (;;) {
            guard g;
            guard_make(&g, pend, plen);
            ws_event ev;
            size_t used = 99;
            int rc = ws_read(&rd, g.p, plen, max, &ev, &used);
            char e[400] = "";
            if (rc < 0) {
                snprintf(e, sizeof e, "E%d/%d|", rc, ev.close_code);
                strncat(out, e, cap - strlen(out) - 1);
                guard_free(&g);
                free(pend);
                return;
            }
            if (rc == 0) {
                ASSERT_EQ_INT(used, 0);
                /* Incomplete input is left as it was. */
                ASSERT(memcmp(g.p, pend, plen) == 0);
                guard_free(&g);
                break;
            }
            char pl[260];
            size_t k = ev.len < 120 ? ev.len : 120;
            hexs(ev.payload, k, pl);
            if (ev.kind == WS_EV_DATA)
                snprintf(e, sizeof e, "D%d%s%s:%s:%llu|", ev.opcode, ev.first ? "f" : "", ev.last ? "l" : "", pl,
                         (unsigned long long)ev.message_size);
            else if (ev.kind == WS_EV_CLOSE)
                snprintf(e, sizeof e, "C%d:%.*s|", ev.close_code, (int)ev.reason_len, (const char *)ev.reason);
            else
                snprintf(e, sizeof e, "%s:%s|", ev.kind == WS_EV_PING ? "PING" : "PONG", pl);
            strncat(out, e, cap - strlen(out) - 1);
            guard_free(&g);
            memmove(pend, pend + used, plen - used);
            plen -= used;
        }
    }
    if (plen) {
        char e[32];
        snprintf(e, sizeof e, "rest%zu|", plen);
        strncat(out, e, cap - strlen(out) - 1);
    }
    free(pend);
}

/* Whole, byte by byte, and split at every offset: the same events. */
static void check_stream(const uint8_t *in, size_t n, uint64_t max, const char *want)
{
    static char got[1 << 16];
    size_t cut1[1] = { n };
    feed(in, n, cut1, 1, max, got, sizeof got);
    ASSERT_STR_EQ(got, want);
    size_t *cuts = malloc(sizeof *cuts * (n + 1));
    for (size_t i = 0; i < n; i++) cuts[i] = i + 1;
    feed(in, n, cuts, (int)n, max, got, sizeof got);
    ASSERT_STR_EQ(got, want);
    for (size_t k = 0; k <= n; k++) {
        size_t c2[2] = { k, n };
        feed(in, n, c2, 2, max, got, sizeof got);
        ASSERT_STR_EQ(got, want);
    }
    free(cuts);
}

static void test_frames_rfc_examples(void)
{
    /* RFC 6455 section 5.7: a masked "Hello" text frame (refused: v1 is
     * binary) and a masked ping. */
    const uint8_t text[] = { 0x81, 0x85, 0x37, 0xfa, 0x21, 0x3d, 0x7f, 0x9f, 0x4d, 0x51, 0x58 };
    check_stream(text, sizeof text, 1 << 20, "E-4/1003|");
    const uint8_t ping[] = { 0x89, 0x85, 0x37, 0xfa, 0x21, 0x3d, 0x7f, 0x9f, 0x4d, 0x51, 0x58 };
    check_stream(ping, sizeof ping, 1 << 20, "PING:48656c6c6f|");
    /* The unmasked "Hello" of the same section: a client must mask. */
    const uint8_t unmasked[] = { 0x82, 0x05, 0x48, 0x65, 0x6c, 0x6c, 0x6f };
    check_stream(unmasked, sizeof unmasked, 1 << 20, "E-3/1002|");
}

static void test_frames_sequences(void)
{
    uint8_t buf[300000];
    size_t n = 0;
    /* A fragmented binary message with a ping between its fragments,
     * then a pong, then an empty binary message, then a close. */
    n += put_frame(buf + n, 0x02, "Hel", 3, 1);
    n += put_frame(buf + n, 0x89, "p", 1, 1);
    n += put_frame(buf + n, 0x00, "l", 1, 1);
    n += put_frame(buf + n, 0x80, "o", 1, 1);
    n += put_frame(buf + n, 0x8A, "", 0, 1);
    n += put_frame(buf + n, 0x82, "", 0, 1);
    uint8_t cl[WS_CONTROL_MAX];
    size_t cn = ws_close_payload(cl, 1000, "bye");
    n += put_frame(buf + n, 0x88, cl, cn, 1);
    check_stream(buf, n, 1 << 20, "D2f:48656c:3|PING:70|D2:6c:4|D2l:6f:5|PONG:|D2fl::0|C1000:bye|");

    /* 16-bit and 64-bit lengths: 256 and 65536 bytes. */
    static uint8_t big[65536];
    for (size_t i = 0; i < sizeof big; i++) big[i] = (uint8_t)(i * 7);
    n = put_frame(buf, 0x82, big, 256, 1);
    ASSERT_EQ_INT(buf[1], 0x80 | 126);
    ASSERT_EQ_INT(buf[2] << 8 | buf[3], 256);
    char want[1024], pl[260];
    hexs(big, 120, pl);
    snprintf(want, sizeof want, "D2fl:%s:256|", pl);
    check_stream(buf, n, 1 << 20, want);
    n = put_frame(buf, 0x82, big, 65536, 1);
    ASSERT_EQ_INT(buf[1], 0x80 | 127);
    snprintf(want, sizeof want, "D2fl:%s:65536|", pl);
    /* Byte by byte over 65 KiB would be slow with a guard page per call;
     * whole and a few splits (inside the head, the mask, the payload). */
    char got[2048];
    size_t c1[1] = { n };
    feed(buf, n, c1, 1, 1 << 20, got, sizeof got);
    ASSERT_STR_EQ(got, want);
    size_t offs[] = { 1, 2, 5, 9, 10, 13, 14, 15, 1000, n - 1 };
    for (size_t i = 0; i < sizeof offs / sizeof offs[0]; i++) {
        size_t c2[2] = { offs[i], n };
        feed(buf, n, c2, 2, 1 << 20, got, sizeof got);
        ASSERT_STR_EQ(got, want);
    }
    /* The message limit: one frame over it, and fragments that add up
     * over it; refused as soon as the head is read. */
    n = put_frame(buf, 0x82, big, 300, 1);
    check_stream(buf, n, 299, "E-2/1009|");
    snprintf(want, sizeof want, "D2fl:%s:300|", pl);
    check_stream(buf, n, 300, want);
    n = put_frame(buf, 0x02, big, 200, 1);
    n += put_frame(buf + n, 0x80, big, 200, 1);
    char w2[1024];
    snprintf(w2, sizeof w2, "D2f:%s:200|E-2/1009|", pl);
    check_stream(buf, n, 399, w2);
    /* Only the head is needed to refuse: 8 bytes declaring 4464. */
    const uint8_t head_only[] = { 0x82, 0xFE, 0x11, 0x70, 1, 2, 3, 4 };
    check_stream(head_only, sizeof head_only, 4096, "E-2/1009|");
}

static void test_frames_errors(void)
{
    uint8_t buf[512];
    size_t n;
    uint8_t big[200] = { 0 };
    n = put_frame(buf, 0xC2, "x", 1, 1); /* RSV1 */
    check_stream(buf, n, 1 << 20, "E-3/1002|");
    n = put_frame(buf, 0x83, "x", 1, 1); /* reserved data opcode */
    check_stream(buf, n, 1 << 20, "E-3/1002|");
    n = put_frame(buf, 0x8B, "x", 1, 1); /* reserved control opcode */
    check_stream(buf, n, 1 << 20, "E-3/1002|");
    n = put_frame(buf, 0x09, "x", 1, 1); /* fragmented ping */
    check_stream(buf, n, 1 << 20, "E-3/1002|");
    n = put_frame(buf, 0x89, big, 126, 1); /* control frame over 125 */
    check_stream(buf, n, 1 << 20, "E-3/1002|");
    n = put_frame(buf, 0x80, "x", 1, 1); /* continuation without a message */
    check_stream(buf, n, 1 << 20, "E-3/1002|");
    n = put_frame(buf, 0x02, "a", 1, 1); /* a new message inside one */
    n += put_frame(buf + n, 0x82, "b", 1, 1);
    check_stream(buf, n, 1 << 20, "D2f:61:1|E-3/1002|");
    n = put_frame(buf, 0x01, "a", 1, 1); /* fragmented text: refused at once */
    check_stream(buf, n, 1 << 20, "E-4/1003|");
    /* Lengths not in their shortest form. */
    const uint8_t long16[] = { 0x82, 0xFE, 0x00, 0x05, 1, 2, 3, 4, 0, 0, 0, 0, 0 };
    check_stream(long16, sizeof long16, 1 << 20, "E-1/1002|");
    const uint8_t long64[] = { 0x82, 0xFF, 0, 0, 0, 0, 0, 0, 0x01, 0x00, 1, 2, 3, 4 };
    check_stream(long64, sizeof long64, 1 << 20, "E-1/1002|");
    const uint8_t top64[] = { 0x82, 0xFF, 0x80, 0, 0, 0, 0, 0, 0, 0, 1, 2, 3, 4 };
    check_stream(top64, sizeof top64, 1 << 20, "E-1/1002|");
    /* Close frames: one byte, reserved codes, bad UTF-8; none is fine. */
    n = put_frame(buf, 0x88, "\x03", 1, 1);
    check_stream(buf, n, 1 << 20, "E-3/1002|");
    n = put_frame(buf, 0x88, "\x03\xed", 2, 1); /* 1005 */
    check_stream(buf, n, 1 << 20, "E-3/1002|");
    n = put_frame(buf, 0x88, "\x03\xe7", 2, 1); /* 999 */
    check_stream(buf, n, 1 << 20, "E-3/1002|");
    n = put_frame(buf, 0x88, "\x03\xe8\xc3\x28", 4, 1); /* 1000, invalid UTF-8 */
    check_stream(buf, n, 1 << 20, "E-5/1007|");
    n = put_frame(buf, 0x88, "\x0f\xa0\xc3\xa9", 4, 1); /* 4000, "é" */
    check_stream(buf, n, 1 << 20, "C4000:\xc3\xa9|");
    n = put_frame(buf, 0x88, "", 0, 1);
    check_stream(buf, n, 1 << 20, "C1005:|");
}

static void test_frame_heads_out(void)
{
    uint8_t h[WS_HEAD_MAX];
    char s[64];
    hexs(h, ws_frame_head_write(h, WS_OP_BINARY, 1, 0, NULL), s);
    ASSERT_STR_EQ(s, "8200");
    hexs(h, ws_frame_head_write(h, WS_OP_BINARY, 1, 125, NULL), s);
    ASSERT_STR_EQ(s, "827d");
    hexs(h, ws_frame_head_write(h, WS_OP_BINARY, 1, 126, NULL), s);
    ASSERT_STR_EQ(s, "827e007e");
    hexs(h, ws_frame_head_write(h, WS_OP_BINARY, 0, 65535, NULL), s);
    ASSERT_STR_EQ(s, "027effff");
    hexs(h, ws_frame_head_write(h, WS_OP_CLOSE, 1, 65536, NULL), s);
    ASSERT_STR_EQ(s, "887f0000000000010000");
    hexs(h, ws_frame_head_write(h, WS_OP_PING, 1, 5, MASK), s);
    ASSERT_STR_EQ(s, "898537fa213d");
    /* A round trip through the reader's head parser. */
    ws_frame f;
    size_t k = ws_frame_head_write(h, WS_OP_BINARY, 1, 70000, MASK);
    ASSERT_EQ_INT(ws_frame_head_parse(h, k, &f), 1);
    ASSERT_EQ_INT(f.length, 70000);
    ASSERT_EQ_INT(f.head_len, 14);
    ASSERT(f.masked && f.fin && f.opcode == WS_OP_BINARY && !memcmp(f.mask, MASK, 4));
    for (size_t i = 0; i < k; i++) ASSERT_EQ_INT(ws_frame_head_parse(h, i, &f), 0);
}

static void test_close_payload_and_utf8(void)
{
    uint8_t p[WS_CONTROL_MAX];
    ASSERT_EQ_INT(ws_close_payload(p, 1001, NULL), 2);
    ASSERT(p[0] == 0x03 && p[1] == 0xE9);
    /* 200 two-byte characters: cut at 123 bytes would split one. */
    char r[401];
    for (int i = 0; i < 200; i++) { r[2 * i] = (char)0xC3; r[2 * i + 1] = (char)0xA9; }
    r[400] = 0;
    size_t n = ws_close_payload(p, 1000, r);
    ASSERT_EQ_INT(n, 2 + 122);
    ASSERT(ws_utf8_valid(p + 2, n - 2));
    ASSERT(ws_utf8_valid((const uint8_t *)"", 0));
    ASSERT(ws_utf8_valid((const uint8_t *)"\xf0\x9f\x98\x80 ok \xe2\x82\xac", 11));
    static const char *bad[] = { "\xc0\xaf", "\xe0\x80\xaf", "\xed\xa0\x80", "\xf4\x90\x80\x80", "\xff", "\xc3",
                                 "\xe2\x82", "\x80" };
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++)
        ASSERT(!ws_utf8_valid((const uint8_t *)bad[i], strlen(bad[i])));
}

static const test_case cases[] = {
    TEST(test_sha1_vectors),     TEST(test_base64),           TEST(test_accept_key),
    TEST(test_http_parse),       TEST(test_handshake_check),  TEST(test_frames_rfc_examples),
    TEST(test_frames_sequences), TEST(test_frames_errors),    TEST(test_frame_heads_out),
    TEST(test_close_payload_and_utf8),
    { 0 },
};

int main(int argc, char **argv) { return test_main(cases, argc, argv); }
