/* libFuzzer target for the 1.1 parsers that read bytes from outside: a Live
 * Link Face datagram (wire_ll_parse, what arrives over UDP) and a Live Link
 * Face take (blush_client_take_parse, a CSV a user hands to play). What
 * must hold for any input: no read past the buffer (ASan), a clean refusal,
 * and on success values in their documented ranges; a parsed packet
 * re-encodes to exactly its bytes. */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "blush_client.h"
#include "wire.h"

static void check(int c)
{
    if (!c) abort();
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    wire_ll_packet p;
    int rc = wire_ll_parse(data, size, &p);
    if (rc == 0) {
        check(p.count == WIRE_NCURVES && p.rate_num > 0 && p.rate_den > 0);
        check(p.device.len >= 1 && p.device.len <= WIRE_LL_NAME_MAX);
        for (int i = 0; i < WIRE_NCURVES; i++) check(wire_curve_value_valid(i, p.curves[i]));
        uint8_t out[1 + 4 + 255 + 4 + 255 + 17 + 4 * WIRE_NCURVES];
        int n = wire_ll_write(&p, out, sizeof out);
        check(n == (int)size && memcmp(out, data, size) == 0);
    } else {
        check(rc >= -WIRE_LL_NERR && rc < 0);
        check(strcmp(wire_ll_err_label(rc), "unknown") != 0);
    }
    blush_client_take *t = NULL;
    blush_client_error err;
    if (blush_client_take_parse((const char *)data, size, "fuzz.csv", 60, &t, &err) == 0) {
        check(t && t->nrows >= 1);
        for (int r = 0; r < t->nrows; r++) {
            check(t->t[r] >= 0 && (r == 0 || t->t[r] >= t->t[r - 1]));
            for (int i = 0; i < WIRE_NCURVES; i++) check(wire_curve_value_valid(i, t->curves[r][i]));
        }
        blush_client_take_free(t);
    } else {
        check(t == NULL && strncmp(err.msg, "fuzz.csv", 8) == 0);
    }
    return 0;
}
