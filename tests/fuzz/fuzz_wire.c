/* libFuzzer target for the wire codec: the input is a byte stream of
 * messages. Every message that parses must re-encode to exactly the bytes
 * it came from (up to ignored trailing fields), and parsing must never read
 * past the input (ASan checks that) nor disagree with itself; printing a
 * parsed message stays inside its buffer. */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "wire.h"

static void check(int cond)
{
    if (!cond) abort();
}

/* Re-encodes m; the result must parse to a message with the same bytes. */
static void reencode(const wire_msg *m, const uint8_t *orig, size_t orig_len)
{
    wire_msg c = *m;
    if (c.type == WIRE_SUBJECTS) {
        /* Decoded SUBJECTS are read through the iterator; rebuild items. */
        static wire_subject_info items[512];
        if (c.u.subjects.n > 512) return;
        wire_subjects_iter it;
        wire_subjects_iter_init(&it, &m->u.subjects);
        for (int i = 0; i < c.u.subjects.n; i++) check(wire_subjects_next(&it, &items[i]) == 1);
        wire_subject_info end;
        check(wire_subjects_next(&it, &end) == 0);
        c.u.subjects.items = items;
    }
    uint8_t *buf;
    size_t n;
    check(wire_encode_alloc(&c, &buf, &n) == 0);
    /* Same fields, so the same prefix; the original may carry trailing
     * bytes the codec ignores (except FRAME, whose image is the tail). */
    check(n <= orig_len);
    check(memcmp(buf + WIRE_HEADER_SIZE, orig + WIRE_HEADER_SIZE, n - WIRE_HEADER_SIZE) == 0);
    check(memcmp(buf + 4, orig + 4, 8) == 0);
    wire_msg again;
    size_t used;
    check(wire_parse(buf, n, UINT32_MAX, &again, &used) == 1);
    check(used == n);
    check(again.type == m->type && again.id == m->id && again.flags == m->flags);
    free(buf);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size < 1) return 0;
    /* The first byte picks the limit so both sides of it get explored. */
    uint32_t limits[4] = { 0, 16, WIRE_HANDSHAKE_MAX_PAYLOAD, 1u << 20 };
    uint32_t max_payload = limits[data[0] & 3];
    data++;
    size--;
    size_t off = 0;
    while (off < size) {
        wire_msg m;
        size_t used;
        int rc = wire_parse(data + off, size - off, max_payload, &m, &used);
        if (rc == 0) {
            check(used == 0);
            /* Incomplete must stay incomplete for every shorter prefix. */
            if (size - off > 0) {
                wire_msg p;
                size_t u2;
                check(wire_parse(data + off, (size - off) / 2, max_payload, &p, &u2) == 0);
            }
            break;
        }
        if (rc < 0) {
            check(rc == WIRE_ELIMIT || rc == WIRE_EMALFORMED || rc == WIRE_ETYPE);
            if (used == 0) break;
            off += used; /* skippable: framing was fine */
            continue;
        }
        check(used >= WIRE_HEADER_SIZE && used <= size - off);
        /* The printer walks the same table: it must agree with itself on
         * the length whatever the buffer, and stay inside it. */
        static char line[1 << 16];
        char small[16];
        size_t len = wire_print(&m, line, sizeof line);
        check(wire_print(&m, small, sizeof small) == len);
        check(strlen(small) == (len < sizeof small ? len : sizeof small - 1));
        reencode(&m, data + off, used);
        off += used;
    }
    return 0;
}
