/* The wire codec against PROTOCOL.md: hand-written byte vectors (not made by
 * the encoder, so the encoder is checked against the document, not against
 * itself), each parsed whole, one byte at a time and split at every offset,
 * with the input ending right before an unreadable page; round trips of
 * every message; truncated and oversized inputs. */
#include <sys/mman.h>
#include <unistd.h>

#include "test.h"
#include "wire.h"

/* ------------------------------------------------------------------ */
/* Vectors                                                             */

typedef struct vec {
    const char *name;
    const char *hex; /* spaces ignored */
    void (*check)(const wire_msg *m);
} vec;

static size_t unhex(const char *hex, uint8_t *out, size_t cap)
{
    size_t n = 0;
    int hi = -1;
    for (const char *p = hex; *p; p++) {
        int v;
        if (*p >= '0' && *p <= '9') v = *p - '0';
        else if (*p >= 'a' && *p <= 'f') v = *p - 'a' + 10;
        else if (*p >= 'A' && *p <= 'F') v = *p - 'A' + 10;
        else continue;
        if (hi < 0) { hi = v; continue; }
        ASSERT(n < cap);
        out[n++] = (uint8_t)(hi << 4 | v);
        hi = -1;
    }
    ASSERT(hi < 0);
    return n;
}

#define STR_IS(s, lit) do { ASSERT_EQ_INT((s).len, strlen(lit)); \
    ASSERT(memcmp((s).ptr, lit, strlen(lit)) == 0); } while (0)

static void ck_hello(const wire_msg *m)
{
    ASSERT_EQ_INT(m->type, WIRE_HELLO);
    ASSERT_EQ_INT(m->id, 1);
    ASSERT(memcmp(m->u.hello.magic, "BLSH", 4) == 0);
    ASSERT_EQ_INT(m->u.hello.major, 1);
    ASSERT_EQ_INT(m->u.hello.minor, 2);
    STR_IS(m->u.hello.token, "tok");
    STR_IS(m->u.hello.client_name, "cli");
}
static void ck_list(const wire_msg *m) { ASSERT_EQ_INT(m->type, WIRE_LIST); ASSERT_EQ_INT(m->id, 0x04030201); }
static void ck_open(const wire_msg *m)
{
    ASSERT_EQ_INT(m->type, WIRE_OPEN);
    STR_IS(m->u.open.subject, "ann");
    STR_IS(m->u.open.instance, "");
}
static void ck_close(const wire_msg *m) { ASSERT_EQ_INT(m->type, WIRE_CLOSE); ASSERT_EQ_INT(m->u.close.handle, 0x01020304); }
static void ck_set(const wire_msg *m)
{
    ASSERT_EQ_INT(m->type, WIRE_SET_STATE);
    ASSERT_EQ_INT(m->flags, WIRE_FLAG_ACK);
    const wire_set_state *s = &m->u.set_state;
    ASSERT_EQ_INT(s->handle, 1);
    ASSERT_EQ_INT(s->seq, 9);
    ASSERT_NEAR(s->global_scale, 1.0, 0);
    ASSERT_EQ_INT(s->n, 2);
    STR_IS(s->w[0].basis, "anger");
    ASSERT_NEAR(s->w[0].weight, 0.5, 0);
    STR_IS(s->w[1].basis, "fear");
    ASSERT_NEAR(s->w[1].weight, 0.25, 0);
}
static void ck_sub(const wire_msg *m)
{
    ASSERT_EQ_INT(m->type, WIRE_SUBSCRIBE);
    const wire_subscribe *s = &m->u.subscribe;
    ASSERT_EQ_INT(s->handle, 2);
    ASSERT_EQ_INT(s->content, 2);
    ASSERT_EQ_INT(s->encoding, 5);
    ASSERT_EQ_INT(s->width, 256);
    ASSERT_EQ_INT(s->height, 128);
    ASSERT_EQ_INT(s->max_fps, 30);
    ASSERT_EQ_INT(s->quality, 90);
}
static void ck_unsub(const wire_msg *m) { ASSERT_EQ_INT(m->type, WIRE_UNSUBSCRIBE); ASSERT_EQ_INT(m->u.unsubscribe.handle, 7); }
static void ck_ping(const wire_msg *m)
{
    ASSERT_EQ_INT(m->type, WIRE_PING);
    ASSERT(m->u.ping.client_time == 0x0807060504030201ull);
}
static void ck_upload(const wire_msg *m)
{
    ASSERT_EQ_INT(m->type, WIRE_UPLOAD_NEUTRAL);
    const wire_upload *u = &m->u.upload;
    STR_IS(u->new_subject, "b");
    STR_IS(u->source_subject, "a");
    ASSERT_EQ_INT(u->width, 2);
    ASSERT_EQ_INT(u->height, 1);
    float px[2];
    wire_get_f32s(px, u->raw, 2);
    ASSERT_NEAR(px[0], 0.5, 0);
    ASSERT_NEAR(px[1], -2.0, 0);
}
static void ck_bye(const wire_msg *m) { ASSERT_EQ_INT(m->type, WIRE_BYE); }
static void ck_welcome(const wire_msg *m)
{
    ASSERT_EQ_INT(m->type, WIRE_WELCOME);
    const wire_welcome *w = &m->u.welcome;
    ASSERT_EQ_INT(w->major, 1);
    ASSERT_EQ_INT(w->minor, 0);
    STR_IS(w->server_name, "srv");
    ASSERT_EQ_INT(w->role, 2);
    ASSERT_EQ_INT(w->max_payload, 0x00100000);
    ASSERT_EQ_INT(w->max_width, 4096);
    ASSERT_EQ_INT(w->max_height, 2048);
    ASSERT_EQ_INT(w->max_fps, 60);
}
static void ck_subjects(const wire_msg *m)
{
    ASSERT_EQ_INT(m->type, WIRE_SUBJECTS);
    ASSERT_EQ_INT(m->u.subjects.n, 2);
    wire_subjects_iter it;
    wire_subject_info e;
    wire_subjects_iter_init(&it, &m->u.subjects);
    ASSERT_EQ_INT(wire_subjects_next(&it, &e), 1);
    STR_IS(e.name, "ann");
    ASSERT_EQ_INT(e.width, 64);
    ASSERT_EQ_INT(e.height, 32);
    ASSERT_EQ_INT(e.nb, 2);
    STR_IS(e.bases[0], "anger");
    STR_IS(e.bases[1], "fear");
    ASSERT_EQ_INT(wire_subjects_next(&it, &e), 1);
    STR_IS(e.name, "bo");
    ASSERT_EQ_INT(e.nb, 0);
    ASSERT_EQ_INT(wire_subjects_next(&it, &e), 0);
}
static void ck_opened(const wire_msg *m)
{
    ASSERT_EQ_INT(m->type, WIRE_OPENED);
    const wire_opened *o = &m->u.opened;
    ASSERT_EQ_INT(o->handle, 3);
    STR_IS(o->subject, "ann");
    ASSERT_EQ_INT(o->width, 64);
    ASSERT_EQ_INT(o->height, 32);
    ASSERT_EQ_INT(o->nb, 1);
    STR_IS(o->bases[0], "anger");
}
static void ck_subscribed(const wire_msg *m)
{
    ASSERT_EQ_INT(m->type, WIRE_SUBSCRIBED);
    const wire_subscribed *s = &m->u.subscribed;
    ASSERT_EQ_INT(s->stream, 5);
    ASSERT_EQ_INT(s->content, 1);
    ASSERT_EQ_INT(s->encoding, 1);
    ASSERT_EQ_INT(s->width, 64);
    ASSERT_EQ_INT(s->height, 32);
    ASSERT_EQ_INT(s->max_fps, 60);
}
static void ck_frame(const wire_msg *m)
{
    ASSERT_EQ_INT(m->type, WIRE_FRAME);
    const wire_frame *f = &m->u.frame;
    ASSERT_EQ_INT(m->id, 5);
    ASSERT_EQ_INT(f->stream, 5);
    ASSERT_EQ_INT(f->state_seq, 9);
    ASSERT(f->t_state == 0x100);
    ASSERT(f->t_ready == 0x200);
    ASSERT_EQ_INT(f->content, 1);
    ASSERT_EQ_INT(f->encoding, 3);
    ASSERT_EQ_INT(f->width, 2);
    ASSERT_EQ_INT(f->height, 1);
    ASSERT_EQ_INT(f->data_len, 2);
    ASSERT_EQ_INT(f->data[0], 0xaa);
    ASSERT_EQ_INT(f->data[1], 0xbb);
}
static void ck_pong(const wire_msg *m)
{
    ASSERT_EQ_INT(m->type, WIRE_PONG);
    ASSERT(m->u.pong.client_time == 1);
    ASSERT(m->u.pong.server_time == 0x0102030405060708ull);
}
static void ck_ok(const wire_msg *m) { ASSERT_EQ_INT(m->type, WIRE_OK); ASSERT_EQ_INT(m->id, 42); }
static void ck_error(const wire_msg *m)
{
    ASSERT_EQ_INT(m->type, WIRE_ERROR);
    ASSERT_EQ_INT(m->u.error.code, WIRE_CODE_NOT_FOUND);
    STR_IS(m->u.error.message, "no");
}
static void ck_set_curves(const wire_msg *m)
{
    ASSERT_EQ_INT(m->type, WIRE_SET_CURVES);
    const wire_set_curves *s = &m->u.set_curves;
    ASSERT_EQ_INT(s->handle, 1);
    ASSERT_EQ_INT(s->seq, 5);
    ASSERT_EQ_INT(s->n, 2);
    STR_IS(s->c[0].name, "jawOpen");
    ASSERT_NEAR(s->c[0].value, 0.5, 0);
    STR_IS(s->c[1].name, "headYaw");
    ASSERT_NEAR(s->c[1].value, -0.25, 0);
}
static void ck_state(const wire_msg *m)
{
    ASSERT_EQ_INT(m->type, WIRE_STATE);
    const wire_state_msg *s = &m->u.state;
    ASSERT_EQ_INT(s->stream, 3);
    ASSERT_EQ_INT(s->state_seq, 9);
    ASSERT_EQ_INT(s->t_state, 256);
    ASSERT_NEAR(s->global_scale, 1.0, 0);
    ASSERT_EQ_INT(s->n, 2);
    STR_IS(s->w[0].basis, "anger");
    ASSERT_NEAR(s->w[0].weight, 0.5, 0);
    STR_IS(s->w[1].basis, "fear");
    ASSERT_NEAR(s->w[1].weight, 0.25, 0);
    ASSERT_EQ_INT(s->m, 1);
    STR_IS(s->c[0].name, "jawOpen");
    ASSERT_NEAR(s->c[0].value, 1.0, 0);
}
static void ck_state_timecode(const wire_msg *m)
{
    ck_state(m);
    ASSERT(m->u.state.has_timecode);
    ASSERT(m->u.state.timecode_ns == 20566666667ull); /* frame 1234 at 60 fps */
}
static void ck_state_no_timecode(const wire_msg *m)
{
    ck_state(m);
    ASSERT(!m->u.state.has_timecode);
}
static void ck_calibrate(const wire_msg *m)
{
    ASSERT_EQ_INT(m->type, WIRE_CALIBRATE);
    ASSERT_EQ_INT(m->id, 3);
    ASSERT_EQ_INT(m->u.calibrate.handle, 1);
    ASSERT_EQ_INT(m->u.calibrate.action, WIRE_CALIBRATE_REST);
    ASSERT_NEAR(m->u.calibrate.seconds, 2.0, 0);
}
/* An unknown trailing field must be ignored (that is how fields are added). */
static void ck_ping_trailing(const wire_msg *m) { ck_ping(m); ASSERT_EQ_INT(m->length, 10); }

static const vec vectors[] = {
    { "hello", "12000000 0100 0000 01000000  424c5348 0100 0200 0300 746f6b 0300 636c69", ck_hello },
    { "list", "00000000 0200 0000 01020304", ck_list },
    { "open", "07000000 0300 0000 02000000  0300 616e6e 0000", ck_open },
    { "close", "04000000 0400 0000 03000000  04030201", ck_close },
    { "set_state", "23000000 0500 0100 04000000  01000000 09000000 0000803f 0200"
                   " 0500 616e676572 0000003f  0400 66656172 0000803e", ck_set },
    { "subscribe", "0d000000 0600 0000 05000000  02000000 02 05 0001 8000 1e00 5a", ck_sub },
    { "unsubscribe", "04000000 0700 0000 06000000  07000000", ck_unsub },
    { "ping", "08000000 0800 0000 07000000  0102030405060708", ck_ping },
    { "upload", "12000000 0900 0000 08000000  0100 62 0100 61 0200 0100 0000003f 000000c0", ck_upload },
    { "bye", "00000000 0a00 0000 09000000", ck_bye },
    { "welcome", "14000000 8100 0000 01000000  0100 0000 0300 737276 02 00001000 0010 0008 3c00", ck_welcome },
    { "subjects", "24000000 8200 0000 02000000  0200"
                  " 0300 616e6e 4000 2000 0200 0500 616e676572 0400 66656172"
                  " 0200 626f 0100 0100 0000", ck_subjects },
    { "opened", "16000000 8300 0000 03000000  03000000 0300 616e6e 4000 2000 0100 0500 616e676572", ck_opened },
    { "subscribed", "0c000000 8400 0000 05000000  05000000 01 01 4000 2000 3c00", ck_subscribed },
    { "frame", "20000000 8500 0000 05000000  05000000 09000000 0001000000000000 0002000000000000"
               " 01 03 0200 0100 aabb", ck_frame },
    { "pong", "10000000 8600 0000 0a000000  0100000000000000 0807060504030201", ck_pong },
    { "ok", "00000000 8700 0000 2a000000", ck_ok },
    { "error", "06000000 8800 0000 0b000000  0500 0200 6e6f", ck_error },
    { "set_curves", "24000000 0b00 0000 0c000000  01000000 05000000 0200"
                    " 0700 6a61774f70656e 0000003f  0700 68656164596177 000080be", ck_set_curves },
    { "state", "3a000000 8900 0000 03000000  03000000 09000000 0001000000000000 0000803f 0200"
               " 0500 616e676572 0000003f  0400 66656172 0000803e  0100 0700 6a61774f70656e 0000803f", ck_state_no_timecode },
    { "state_timecode", "42000000 8900 0000 03000000  03000000 09000000 0001000000000000 0000803f 0200"
               " 0500 616e676572 0000003f  0400 66656172 0000803e  0100 0700 6a61774f70656e 0000803f"
               "  ab6ddec904000000", ck_state_timecode },
    { "calibrate", "09000000 0c00 0000 03000000  01000000 01 00000040", ck_calibrate },
    { "ping_trailing", "0a000000 0800 0000 07000000  0102030405060708 ffff", ck_ping_trailing },
};
#define NVEC (sizeof vectors / sizeof vectors[0])

/* A buffer whose last byte sits right before a PROT_NONE page, so any read
 * past the given length faults. */
typedef struct guard {
    uint8_t *base;
    size_t page, pages;
} guard;

static uint8_t *guard_place(guard *g, const uint8_t *src, size_t n)
{
    g->page = (size_t)sysconf(_SC_PAGESIZE);
    g->pages = (n + g->page - 1) / g->page + 1;
    g->base = mmap(NULL, (g->pages + 1) * g->page, PROT_READ | PROT_WRITE,
                   MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
    ASSERT(g->base != MAP_FAILED);
    ASSERT(mprotect(g->base + g->pages * g->page, g->page, PROT_NONE) == 0);
    uint8_t *p = g->base + g->pages * g->page - n;
    if (n) memcpy(p, src, n);
    return p;
}

static void guard_free(guard *g) { munmap(g->base, (g->pages + 1) * g->page); }

static void test_vectors_whole(void)
{
    for (size_t i = 0; i < NVEC; i++) {
        uint8_t buf[512];
        size_t n = unhex(vectors[i].hex, buf, sizeof buf);
        guard g;
        uint8_t *p = guard_place(&g, buf, n);
        wire_msg m;
        size_t used = 99;
        int rc = wire_parse(p, n, 1u << 20, &m, &used);
        if (rc != 1) test_fail_at(__FILE__, __LINE__, "vector %s: rc %d", vectors[i].name, rc);
        ASSERT_EQ_INT(used, n);
        vectors[i].check(&m);
        guard_free(&g);
    }
}

/* Feeding a growing prefix is what a reader does as bytes trickle in: every
 * proper prefix is "incomplete" (never "bad"), the full input is one
 * message. Each prefix ends at the guard page. */
static void test_vectors_byte_by_byte(void)
{
    for (size_t i = 0; i < NVEC; i++) {
        uint8_t buf[512];
        size_t n = unhex(vectors[i].hex, buf, sizeof buf);
        for (size_t k = 0; k <= n; k++) {
            guard g;
            uint8_t *p = guard_place(&g, buf, k);
            wire_msg m;
            size_t used = 99;
            int rc = wire_parse(p, k, 1u << 20, &m, &used);
            if (k < n) {
                if (rc != 0) test_fail_at(__FILE__, __LINE__, "%s prefix %zu: rc %d", vectors[i].name, k, rc);
                ASSERT_EQ_INT(used, 0);
                ASSERT_EQ_INT(m.has_header, k >= WIRE_HEADER_SIZE);
            } else {
                ASSERT_EQ_INT(rc, 1);
                ASSERT_EQ_INT(used, n);
                vectors[i].check(&m);
            }
            guard_free(&g);
        }
    }
}

/* Two messages back to back, delivered in two reads split at every offset:
 * a reader that appends the second read to what is left of the first must
 * get both messages intact. */
static void test_vectors_split(void)
{
    for (size_t i = 0; i < NVEC; i++) {
        uint8_t a[512], both[1024];
        size_t na = unhex(vectors[i].hex, a, sizeof a);
        size_t nb = unhex(vectors[(i + 1) % NVEC].hex, both + na, sizeof both - na);
        memcpy(both, a, na);
        size_t total = na + nb;
        for (size_t cut = 0; cut <= total; cut++) {
            uint8_t acc[1024];
            size_t have = 0, off = 0;
            int got = 0;
            const uint8_t *chunks[2] = { both, both + cut };
            size_t lens[2] = { cut, total - cut };
            for (int c = 0; c < 2; c++) {
                memcpy(acc + have, chunks[c], lens[c]);
                have += lens[c];
                for (;;) {
                    guard g;
                    uint8_t *p = guard_place(&g, acc + off, have - off);
                    wire_msg m;
                    size_t used;
                    int rc = wire_parse(p, have - off, 1u << 20, &m, &used);
                    ASSERT(rc >= 0);
                    if (rc == 1) {
                        vectors[(i + (size_t)got) % NVEC].check(&m);
                        got++;
                        off += used;
                    }
                    guard_free(&g);
                    if (rc == 0) break;
                }
            }
            ASSERT_EQ_INT(got, 2);
            ASSERT_EQ_INT(off, total);
        }
    }
}

/* Every payload shortened by any number of bytes (header length adjusted,
 * so framing is fine) is MALFORMED, except that messages without payload
 * have nothing to shorten and FRAME's image may shrink to nothing. */
static void test_truncated_payloads(void)
{
    for (size_t i = 0; i < NVEC; i++) {
        uint8_t buf[512];
        size_t n = unhex(vectors[i].hex, buf, sizeof buf);
        wire_header h;
        ASSERT_EQ_INT(wire_header_read(buf, n, &h), WIRE_HEADER_SIZE);
        /* Bytes the decoder may lose without becoming malformed. */
        size_t slack = 0;
        if (h.type == WIRE_FRAME) slack = 2;
        if (!strcmp(vectors[i].name, "ping_trailing")) slack = 2;
        /* The optional trailing timecode: without it, a 1.1 STATE. */
        if (!strcmp(vectors[i].name, "state_timecode")) slack = 8;
        for (size_t cut = 1; cut <= h.length; cut++) {
            wire_header t = h;
            t.length = h.length - (uint32_t)cut;
            uint8_t b2[512];
            memcpy(b2, buf, n);
            wire_header_write(b2, &t);
            guard g;
            uint8_t *p = guard_place(&g, b2, WIRE_HEADER_SIZE + t.length);
            wire_msg m;
            size_t used;
            int rc = wire_parse(p, WIRE_HEADER_SIZE + t.length, 1u << 20, &m, &used);
            if (cut <= slack) {
                ASSERT_EQ_INT(rc, 1);
            } else {
                if (rc != WIRE_EMALFORMED)
                    test_fail_at(__FILE__, __LINE__, "%s cut %zu: rc %d", vectors[i].name, cut, rc);
                ASSERT_EQ_INT(used, WIRE_HEADER_SIZE + t.length);
                ASSERT_EQ_INT(m.has_header, 1);
                ASSERT_EQ_INT(m.id, h.id);
            }
            guard_free(&g);
        }
    }
}

/* A declared length over the caller's limit is refused from the header
 * alone: the payload is not there (and must not be waited for). */
static void test_oversized(void)
{
    uint8_t hdr[WIRE_HEADER_SIZE];
    wire_header h = { 4097, WIRE_HELLO, 0, 77 };
    wire_header_write(hdr, &h);
    guard g;
    uint8_t *p = guard_place(&g, hdr, sizeof hdr);
    wire_msg m;
    size_t used = 5;
    ASSERT_EQ_INT(wire_parse(p, sizeof hdr, WIRE_HANDSHAKE_MAX_PAYLOAD, &m, &used), WIRE_ELIMIT);
    ASSERT_EQ_INT(used, 0);
    ASSERT_EQ_INT(m.has_header, 1);
    ASSERT_EQ_INT(m.id, 77);
    /* Exactly at the limit is fine (and incomplete here). */
    h.length = 4096;
    wire_header_write(p, &h);
    ASSERT_EQ_INT(wire_parse(p, sizeof hdr, WIRE_HANDSHAKE_MAX_PAYLOAD, &m, &used), 0);
    /* The largest declared length cannot overflow anything. */
    h.length = UINT32_MAX;
    wire_header_write(p, &h);
    ASSERT_EQ_INT(wire_parse(p, sizeof hdr, UINT32_MAX, &m, &used), 0);
    ASSERT_EQ_INT(wire_parse(p, sizeof hdr, UINT32_MAX - 1, &m, &used), WIRE_ELIMIT);
    guard_free(&g);
}

/* Lengths inside the payload that run past it, and lists over capacity. */
static void test_bad_inner_lengths(void)
{
    struct { const char *hex; int rc; } cases[] = {
        /* OPEN whose subject string claims 0xffff bytes */
        { "07000000 0300 0000 01000000  ffff 616e6e 0000", WIRE_EMALFORMED },
        /* SET_STATE with n = 65 (over WIRE_LIST_MAX) */
        { "0e000000 0500 0000 01000000  01000000 00000000 0000803f 4100", WIRE_ELIMIT },
        /* SET_STATE with n = 3 but one entry */
        { "15000000 0500 0000 01000000  01000000 00000000 0000803f 0300 0100 61 00000000", WIRE_EMALFORMED },
        /* UPLOAD 1000x1000 with 4 bytes of pixels */
        { "0e000000 0900 0000 01000000  0100 62 0100 61 e803 e803 00000000", WIRE_EMALFORMED },
        /* unknown type */
        { "00000000 3300 0000 01000000", WIRE_ETYPE },
        /* SUBJECTS whose second entry is cut */
        { "10000000 8200 0000 01000000  0200 0100 61 0100 0100 0000 0100 62 0100", WIRE_EMALFORMED },
        /* SET_CURVES with n = 65 (over WIRE_CURVES_MAX) */
        { "0a000000 0b00 0000 01000000  01000000 00000000 4100", WIRE_ELIMIT },
        /* SET_CURVES whose curve name runs past the payload */
        { "12000000 0b00 0000 01000000  01000000 00000000 0100 0900 6a61774f 0000", WIRE_EMALFORMED },
        /* STATE with no bases and m = 255 */
        { "18000000 8900 0000 01000000  01000000 00000000 0000000000000000 0000803f 0000 ff00", WIRE_ELIMIT },
        /* OPENED with nb = 200 */
        { "0d000000 8300 0000 01000000  01000000 0100 61 0100 0100 c800", WIRE_ELIMIT },
    };
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        uint8_t buf[256];
        size_t n = unhex(cases[i].hex, buf, sizeof buf);
        guard g;
        uint8_t *p = guard_place(&g, buf, n);
        wire_msg m;
        size_t used;
        int rc = wire_parse(p, n, 1u << 20, &m, &used);
        if (rc != cases[i].rc) test_fail_at(__FILE__, __LINE__, "case %zu: rc %d, want %d", i, rc, cases[i].rc);
        ASSERT_EQ_INT(used, n);
        ASSERT_EQ_INT(m.id, 1);
        guard_free(&g);
    }
}

/* ------------------------------------------------------------------ */
/* Round trips                                                         */

static void roundtrip(const wire_msg *in, wire_msg *out, uint8_t *buf, size_t cap, size_t *n)
{
    size_t need;
    ASSERT_EQ_INT(wire_encode(in, NULL, 0, &need), WIRE_ENOSPACE);
    ASSERT_EQ_INT(wire_encode(in, buf, need - 1, n), WIRE_ENOSPACE);
    ASSERT_EQ_INT(wire_encode(in, buf, cap, n), 0);
    ASSERT_EQ_INT(*n, need);
    size_t used;
    ASSERT_EQ_INT(wire_parse(buf, *n, UINT32_MAX, out, &used), 1);
    ASSERT_EQ_INT(used, *n);
    ASSERT_EQ_INT(out->type, in->type);
    ASSERT_EQ_INT(out->flags, in->flags);
    ASSERT_EQ_INT(out->id, in->id);
    /* Re-encoding the decoded message gives the same bytes. */
    wire_msg again = *out;
    if (again.type == WIRE_SUBJECTS) again.u.subjects = in->u.subjects;
    if (again.type == WIRE_UPLOAD_NEUTRAL) again.u.upload.pixels = NULL;
    uint8_t *b2;
    size_t n2;
    ASSERT_EQ_INT(wire_encode_alloc(&again, &b2, &n2), 0);
    ASSERT_EQ_INT(n2, *n);
    ASSERT(memcmp(b2, buf, n2) == 0);
    free(b2);
}

static void test_roundtrip_all(void)
{
    static uint8_t buf[1 << 16];
    size_t n;
    wire_msg m, o;

    m = (wire_msg){ .type = WIRE_HELLO, .id = 1, .flags = 3 };
    memcpy(m.u.hello.magic, "BLSH", 4);
    m.u.hello.major = 1; m.u.hello.minor = 7;
    m.u.hello.token = wire_cstr("secret"); m.u.hello.client_name = wire_cstr("me");
    roundtrip(&m, &o, buf, sizeof buf, &n);
    ASSERT(memcmp(o.u.hello.magic, "BLSH", 4) == 0);
    ASSERT_EQ_INT(o.u.hello.minor, 7);
    ASSERT(wire_str_eq(o.u.hello.token, "secret"));
    ASSERT(wire_str_eq(o.u.hello.client_name, "me"));

    int plain[] = { WIRE_LIST, WIRE_BYE, WIRE_OK };
    for (int i = 0; i < 3; i++) {
        m = (wire_msg){ .type = (uint16_t)plain[i], .id = 0xffffffffu };
        roundtrip(&m, &o, buf, sizeof buf, &n);
        ASSERT_EQ_INT(n, WIRE_HEADER_SIZE);
    }

    m = (wire_msg){ .type = WIRE_OPEN, .id = 2 };
    m.u.open.subject = wire_cstr("s1"); m.u.open.instance = wire_cstr("room");
    roundtrip(&m, &o, buf, sizeof buf, &n);
    ASSERT(wire_str_eq(o.u.open.instance, "room"));

    m = (wire_msg){ .type = WIRE_CLOSE, .id = 3, .u.close.handle = 99 };
    roundtrip(&m, &o, buf, sizeof buf, &n);
    ASSERT_EQ_INT(o.u.close.handle, 99);

    m = (wire_msg){ .type = WIRE_SET_STATE, .id = 4, .flags = WIRE_FLAG_ACK };
    m.u.set_state.handle = 5; m.u.set_state.seq = 123456; m.u.set_state.global_scale = 1.27f;
    m.u.set_state.n = WIRE_LIST_MAX;
    char names[WIRE_LIST_MAX][8];
    for (int i = 0; i < WIRE_LIST_MAX; i++) {
        snprintf(names[i], sizeof names[i], "b%d", i);
        m.u.set_state.w[i].basis = wire_cstr(names[i]);
        m.u.set_state.w[i].weight = (float)i / 64.0f;
    }
    roundtrip(&m, &o, buf, sizeof buf, &n);
    ASSERT_EQ_INT(o.u.set_state.n, WIRE_LIST_MAX);
    ASSERT_NEAR(o.u.set_state.global_scale, 1.27f, 0);
    ASSERT(wire_str_eq(o.u.set_state.w[63].basis, "b63"));
    ASSERT_NEAR(o.u.set_state.w[63].weight, 63.0 / 64.0, 0);

    m = (wire_msg){ .type = WIRE_SUBSCRIBE, .id = 5 };
    m.u.subscribe = (wire_subscribe){ .handle = 7, .content = 3, .encoding = 5, .width = 640, .height = 480,
                                      .max_fps = 25, .quality = 77 };
    roundtrip(&m, &o, buf, sizeof buf, &n);
    ASSERT_EQ_INT(o.u.subscribe.quality, 77);
    ASSERT_EQ_INT(o.u.subscribe.height, 480);
    ASSERT_EQ_INT(o.u.subscribe.has_camera, 0);
    ASSERT_EQ_INT(n, 12 + 13); /* no camera: the v1 bytes exactly */

    /* The camera extension: three trailing f32, read back when present. */
    m.u.subscribe.has_camera = 1;
    m.u.subscribe.yaw_deg = -30.5f;
    m.u.subscribe.pitch_deg = 10.0f;
    m.u.subscribe.distance = 0.75f;
    roundtrip(&m, &o, buf, sizeof buf, &n);
    ASSERT_EQ_INT(n, 12 + 13 + 12);
    ASSERT_EQ_INT(o.u.subscribe.has_camera, 1);
    ASSERT_NEAR(o.u.subscribe.yaw_deg, -30.5f, 0);
    ASSERT_NEAR(o.u.subscribe.pitch_deg, 10.0f, 0);
    ASSERT_NEAR(o.u.subscribe.distance, 0.75f, 0);

    m = (wire_msg){ .type = WIRE_UNSUBSCRIBE, .id = 6, .u.unsubscribe.handle = 8 };
    roundtrip(&m, &o, buf, sizeof buf, &n);
    ASSERT_EQ_INT(o.u.unsubscribe.handle, 8);

    m = (wire_msg){ .type = WIRE_PING, .id = 7, .u.ping.client_time = UINT64_MAX };
    roundtrip(&m, &o, buf, sizeof buf, &n);
    ASSERT(o.u.ping.client_time == UINT64_MAX);

    float px[12];
    for (int i = 0; i < 12; i++) px[i] = 0.01f * (float)i;
    m = (wire_msg){ .type = WIRE_UPLOAD_NEUTRAL, .id = 8 };
    m.u.upload.new_subject = wire_cstr("new"); m.u.upload.source_subject = wire_cstr("old");
    m.u.upload.width = 4; m.u.upload.height = 3; m.u.upload.pixels = px;
    roundtrip(&m, &o, buf, sizeof buf, &n);
    float back[12];
    wire_get_f32s(back, o.u.upload.raw, 12);
    ASSERT(memcmp(back, px, sizeof px) == 0);

    m = (wire_msg){ .type = WIRE_WELCOME, .id = 1 };
    m.u.welcome = (wire_welcome){ 1, 0, wire_cstr("blushd"), 3, 67108864, 4096, 4096, 120 };
    roundtrip(&m, &o, buf, sizeof buf, &n);
    ASSERT_EQ_INT(o.u.welcome.max_payload, 67108864);
    ASSERT(wire_str_eq(o.u.welcome.server_name, "blushd"));

    static wire_subject_info items[3];
    memset(items, 0, sizeof items);
    items[0].name = wire_cstr("a"); items[0].width = 1; items[0].height = 2; items[0].nb = 2;
    items[0].bases[0] = wire_cstr("anger"); items[0].bases[1] = wire_cstr("joy");
    items[1].name = wire_cstr("b"); items[1].nb = 0;
    items[2].name = wire_cstr("c"); items[2].nb = WIRE_LIST_MAX;
    for (int i = 0; i < WIRE_LIST_MAX; i++) items[2].bases[i] = wire_cstr(names[i]);
    m = (wire_msg){ .type = WIRE_SUBJECTS, .id = 9 };
    m.u.subjects.n = 3; m.u.subjects.items = items;
    roundtrip(&m, &o, buf, sizeof buf, &n);
    wire_subjects_iter it;
    wire_subject_info e;
    wire_subjects_iter_init(&it, &o.u.subjects);
    for (int k = 0; k < 3; k++) {
        ASSERT_EQ_INT(wire_subjects_next(&it, &e), 1);
        ASSERT_EQ_INT(e.nb, items[k].nb);
        ASSERT_EQ_INT(e.height, items[k].height);
        ASSERT_EQ_INT(e.name.len, 1);
        ASSERT_EQ_INT(e.name.ptr[0], 'a' + k);
    }
    ASSERT(wire_str_eq(e.bases[63], "b63"));
    ASSERT_EQ_INT(wire_subjects_next(&it, &e), 0);

    m = (wire_msg){ .type = WIRE_OPENED, .id = 10 };
    m.u.opened.handle = 1; m.u.opened.subject = wire_cstr("a"); m.u.opened.width = 3;
    m.u.opened.height = 4; m.u.opened.nb = 1; m.u.opened.bases[0] = wire_cstr("anger");
    roundtrip(&m, &o, buf, sizeof buf, &n);
    ASSERT(wire_str_eq(o.u.opened.bases[0], "anger"));

    m = (wire_msg){ .type = WIRE_SUBSCRIBED, .id = 11 };
    m.u.subscribed = (wire_subscribed){ 4, 2, 6, 100, 200, 30 };
    roundtrip(&m, &o, buf, sizeof buf, &n);
    ASSERT_EQ_INT(o.u.subscribed.encoding, 6);

    uint8_t img[1000];
    for (int i = 0; i < 1000; i++) img[i] = (uint8_t)(i * 7);
    m = (wire_msg){ .type = WIRE_FRAME, .id = 4 };
    m.u.frame = (wire_frame){ 4, 17, 1000, 2000, 2, 4, 10, 20, img, sizeof img };
    roundtrip(&m, &o, buf, sizeof buf, &n);
    ASSERT_EQ_INT(o.u.frame.data_len, 1000);
    ASSERT(memcmp(o.u.frame.data, img, 1000) == 0);
    /* The split head plus the image is the same message. */
    uint8_t head[WIRE_FRAME_HEAD];
    ASSERT_EQ_INT(wire_frame_head(&m.u.frame, head), 0);
    ASSERT(memcmp(head, buf, WIRE_FRAME_HEAD) == 0);

    m = (wire_msg){ .type = WIRE_PONG, .id = 12, .u.pong = { 5, 6 } };
    roundtrip(&m, &o, buf, sizeof buf, &n);
    ASSERT(o.u.pong.server_time == 6);

    /* 1.1: a full Live Link Face curve set, and a STATE with bases and
     * curves at their capacities' working sizes. */
    static char cnames[WIRE_CURVES_MAX][16];
    m = (wire_msg){ .type = WIRE_SET_CURVES, .id = 14, .flags = WIRE_FLAG_ACK };
    m.u.set_curves.handle = 3; m.u.set_curves.seq = 77; m.u.set_curves.n = 61;
    for (int i = 0; i < 61; i++) {
        snprintf(cnames[i], sizeof cnames[i], "c%d", i);
        m.u.set_curves.c[i].name = wire_cstr(cnames[i]);
        m.u.set_curves.c[i].value = (float)i / 64.0f - 0.25f;
    }
    roundtrip(&m, &o, buf, sizeof buf, &n);
    ASSERT_EQ_INT(o.u.set_curves.n, 61);
    ASSERT_EQ_INT(o.u.set_curves.seq, 77);
    for (int i = 0; i < 61; i++) {
        ASSERT(wire_str_eq(o.u.set_curves.c[i].name, cnames[i]));
        ASSERT_NEAR(o.u.set_curves.c[i].value, (float)i / 64.0f - 0.25f, 0);
    }
    m = (wire_msg){ .type = WIRE_STATE, .id = 15 };
    wire_state_msg *sm = &m.u.state;
    sm->stream = 2; sm->state_seq = 99; sm->t_state = 0x1122334455667788ull; sm->global_scale = 1.27f;
    sm->n = 8;
    for (int i = 0; i < 8; i++) { sm->w[i].basis = wire_cstr(cnames[i]); sm->w[i].weight = 0.125f * (float)i; }
    sm->m = 61;
    for (int i = 0; i < 61; i++) { sm->c[i].name = wire_cstr(cnames[60 - i]); sm->c[i].value = -(float)i / 61.0f; }
    roundtrip(&m, &o, buf, sizeof buf, &n);
    ASSERT(o.u.state.t_state == 0x1122334455667788ull);
    ASSERT_NEAR(o.u.state.global_scale, 1.27f, 0);
    ASSERT_EQ_INT(o.u.state.n, 8);
    ASSERT_EQ_INT(o.u.state.m, 61);
    ASSERT_NEAR(o.u.state.w[7].weight, 0.875, 0);
    ASSERT(wire_str_eq(o.u.state.c[60].name, cnames[0]));
    ASSERT_NEAR(o.u.state.c[60].value, -60.0f / 61.0f, 0);
    /* An empty STATE (no bases, no curves) is 24 bytes of payload. */
    sm->n = 0; sm->m = 0;
    roundtrip(&m, &o, buf, sizeof buf, &n);
    ASSERT_EQ_INT(n, WIRE_HEADER_SIZE + 24);

    m = (wire_msg){ .type = WIRE_ERROR, .id = 13 };
    m.u.error.code = WIRE_CODE_LIMIT; m.u.error.message = wire_cstr("too big");
    roundtrip(&m, &o, buf, sizeof buf, &n);
    ASSERT_EQ_INT(o.u.error.code, WIRE_CODE_LIMIT);
    ASSERT(wire_str_eq(o.u.error.message, "too big"));
}

static void test_encode_refuses(void)
{
    size_t n;
    wire_msg m = { .type = 0x55 };
    ASSERT_EQ_INT(wire_encode(&m, NULL, 0, &n), WIRE_ETYPE);
    ASSERT_EQ_INT(n, 0);
    m = (wire_msg){ .type = WIRE_SET_STATE };
    m.u.set_state.n = WIRE_LIST_MAX + 1;
    ASSERT_EQ_INT(wire_encode(&m, NULL, 0, &n), WIRE_ELIMIT);
    m = (wire_msg){ .type = WIRE_OPEN };
    m.u.open.subject.len = 3; /* ptr NULL */
    ASSERT_EQ_INT(wire_encode(&m, NULL, 0, &n), WIRE_EINVAL);
    m = (wire_msg){ .type = WIRE_UPLOAD_NEUTRAL };
    m.u.upload.width = 2; m.u.upload.height = 2;
    ASSERT_EQ_INT(wire_encode(&m, NULL, 0, &n), WIRE_EINVAL);
    wire_frame f = { .stream = 1, .data_len = (size_t)UINT32_MAX };
    uint8_t head[WIRE_FRAME_HEAD];
    ASSERT_EQ_INT(wire_frame_head(&f, head), WIRE_ELIMIT);
}

/* ------------------------------------------------------------------ */
/* Helpers                                                             */

static void test_names(void)
{
    ASSERT(wire_name_valid(wire_cstr("Ann-2.v_1")));
    ASSERT(!wire_name_valid(wire_cstr("")));
    ASSERT(!wire_name_valid(wire_cstr("a/b")));
    ASSERT(!wire_name_valid(wire_cstr("a b")));
    char long64[65];
    memset(long64, 'a', 64); long64[64] = 0;
    ASSERT(!wire_name_valid(wire_cstr(long64)));
    long64[63] = 0;
    ASSERT(wire_name_valid(wire_cstr(long64)));
    ASSERT(wire_basis_valid(wire_cstr("anger_2")));
    ASSERT(!wire_basis_valid(wire_cstr("Anger")));
    ASSERT(!wire_basis_valid(wire_cstr("a.b")));
    long64[32] = 0;
    ASSERT(!wire_basis_valid(wire_cstr(long64)));
    long64[31] = 0;
    ASSERT(wire_basis_valid(wire_cstr(long64)));

    char dst[4];
    wire_str s = { "abc", 3 };
    ASSERT_EQ_INT(wire_str_copy(dst, sizeof dst, s), 3);
    ASSERT_STR_EQ(dst, "abc");
    s.ptr = "abcd"; s.len = 4;
    ASSERT_EQ_INT(wire_str_copy(dst, sizeof dst, s), WIRE_ELIMIT);
    ASSERT_STR_EQ(dst, "");
    s.ptr = "a\0b"; s.len = 3;
    ASSERT_EQ_INT(wire_str_copy(dst, sizeof dst, s), WIRE_EINVAL);
}

static void test_combos(void)
{
    int ok = 0;
    for (int c = 0; c <= 4; c++)
        for (int e = 0; e <= 7; e++) ok += wire_combo_supported(c, e);
    /* hemoglobin 3 + albedo 6 + render 3 */
    ASSERT_EQ_INT(ok, 12);
    ASSERT(wire_combo_supported(WIRE_CONTENT_HEMOGLOBIN, WIRE_ENC_EXR));
    ASSERT(!wire_combo_supported(WIRE_CONTENT_HEMOGLOBIN, WIRE_ENC_PNG));
    ASSERT(!wire_combo_supported(WIRE_CONTENT_RENDER, WIRE_ENC_F32));
    ASSERT_STR_EQ(wire_code_name(WIRE_CODE_INVALID_VALUE), "INVALID_VALUE");
    ASSERT_STR_EQ(wire_type_name(WIRE_UPLOAD_NEUTRAL), "UPLOAD_NEUTRAL");
    ASSERT_STR_EQ(wire_type_name(0x99), "unknown");
}

static void test_half(void)
{
    ASSERT_EQ_INT(wire_f32_to_f16(1.0f), 0x3c00);
    ASSERT_EQ_INT(wire_f32_to_f16(-2.0f), 0xc000);
    ASSERT_EQ_INT(wire_f32_to_f16(65504.0f), 0x7bff);
    ASSERT_EQ_INT(wire_f32_to_f16(65520.0f), 0x7c00); /* rounds up to infinity */
    ASSERT_EQ_INT(wire_f32_to_f16(65519.0f), 0x7bff);
    ASSERT_EQ_INT(wire_f32_to_f16(ldexpf(1.0f, -24)), 0x0001);
    ASSERT_EQ_INT(wire_f32_to_f16(ldexpf(1.0f, -25)), 0x0000); /* tie to even */
    ASSERT_EQ_INT(wire_f32_to_f16(ldexpf(1.5f, -25)), 0x0001);
    ASSERT_EQ_INT(wire_f32_to_f16(-0.0f), 0x8000);
    ASSERT_EQ_INT(wire_f32_to_f16(INFINITY), 0x7c00);
    ASSERT(isnan(wire_f16_to_f32(wire_f32_to_f16(NAN))));
    ASSERT_EQ_INT(wire_f32_to_f16(1.0f + ldexpf(1.0f, -11)), 0x3c00); /* tie to even */
    ASSERT_EQ_INT(wire_f32_to_f16(1.0f + 3 * ldexpf(1.0f, -11)), 0x3c02);
    ASSERT_NEAR(wire_f16_to_f32(0x3555), 0.333251953125, 0);
    /* Every non-NaN half survives half -> float -> half. */
    for (uint32_t h = 0; h < 65536; h++) {
        float f = wire_f16_to_f32((uint16_t)h);
        if (isnan(f)) { ASSERT(((h >> 10) & 0x1f) == 0x1f && (h & 0x3ff)); continue; }
        if (wire_f32_to_f16(f) != h) test_fail_at(__FILE__, __LINE__, "half 0x%04x -> %g -> 0x%04x", h, f, wire_f32_to_f16(f));
    }
    /* Rounding is to nearest: error at most half a unit in the last place. */
    for (float f = 1e-3f; f < 60000.0f; f *= 1.0013f) {
        float back = wire_f16_to_f32(wire_f32_to_f16(f));
        ASSERT_LE(fabsf(back - f), fabsf(f) * (1.0f / 2048.0f) + 1e-8f);
    }
}


/* The printer walks the same table as the codec: every vector prints as
 * PROTOCOL.md names its fields, and a short buffer still learns the
 * length. Decoded SUBJECTS print through their raw view. */
static void test_print(void)
{
    static const struct { const char *name, *line; } want[] = {
        { "hello", "HELLO id=1 magic=\"BLSH\" major=1 minor=2 token=\"tok\" client_name=\"cli\"" },
        { "set_state",
          "SET_STATE id=4 flags=0x1 handle=1 seq=9 global_scale=1 weights=[{basis=\"anger\" weight=0.5} {basis=\"fear\" weight=0.25}]" },
        { "unsubscribe", "UNSUBSCRIBE id=6 stream=7" },
        { "upload",
          "UPLOAD_NEUTRAL id=8 new_subject=\"b\" source_subject=\"a\" width=2 height=1 hemoglobin=<2 f32>" },
        { "subjects",
          "SUBJECTS id=2 subjects=[{name=\"ann\" width=64 height=32 bases=[\"anger\" \"fear\"]} {name=\"bo\" width=1 height=1 bases=[]}]" },
        { "frame",
          "FRAME id=5 stream=5 state_seq=9 t_state=256 t_ready=512 content=1 encoding=3 width=2 height=1 data=<2 bytes>" },
        { "ok", "OK id=42" },
        { "error", "ERROR id=11 code=5 message=\"no\"" },
        { "state_timecode",
          "STATE id=3 stream=3 state_seq=9 t_state=256 global_scale=1 weights=[{basis=\"anger\" weight=0.5} {basis=\"fear\" weight=0.25}] curves=[{curve=\"jawOpen\" value=1}] timecode_ns=20566666667" },
    };
    for (size_t k = 0; k < sizeof want / sizeof want[0]; k++) {
        size_t i = 0;
        while (i < NVEC && strcmp(vectors[i].name, want[k].name)) i++;
        ASSERT(i < NVEC);
        uint8_t buf[512];
        size_t n = unhex(vectors[i].hex, buf, sizeof buf);
        wire_msg m;
        size_t used;
        ASSERT_EQ_INT(wire_parse(buf, n, 1u << 20, &m, &used), 1);
        char line[512];
        size_t len = wire_print(&m, line, sizeof line);
        if (strcmp(line, want[k].line))
            test_fail_at(__FILE__, __LINE__, "%s printed\n  %s\nnot\n  %s", want[k].name, line, want[k].line);
        ASSERT_EQ_INT(len, strlen(want[k].line));
        char small[8];
        ASSERT_EQ_INT(wire_print(&m, small, sizeof small), len);
        ASSERT_EQ_INT(strlen(small), sizeof small - 1);
    }
}

static const test_case cases[] = {
    TEST(test_vectors_whole),
    TEST(test_vectors_byte_by_byte),
    TEST(test_vectors_split),
    TEST(test_truncated_payloads),
    TEST(test_oversized),
    TEST(test_bad_inner_lengths),
    TEST(test_roundtrip_all),
    TEST(test_encode_refuses),
    TEST(test_names),
    TEST(test_combos),
    TEST(test_half),
    TEST(test_print),
    { 0 },
};

int main(int argc, char **argv) { return test_main(cases, argc, argv); }
