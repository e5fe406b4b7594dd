/* libFuzzer target for the bus decoder (server/busmsg.c): anything in the
 * stage's bucket is hostile. A message that decodes must hold only valid
 * names and in-range numbers, and re-encode to exactly the bytes it came
 * from; decoding must never read past the input (ASan checks that). */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "busmsg.h"

static void check(int cond)
{
    if (!cond) abort();
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    srv_busmsg m;
    char err[256];
    if (srv_busmsg_decode(data, size, &m, err, sizeof err) != 0) {
        check(err[0] != 0); /* a refusal always says why */
        return 0;
    }
    check(m.kind == SRV_BUSMSG_STATE || m.kind == SRV_BUSMSG_SUBJECT);
    check(m.origin[0] && strlen(m.origin) <= SRV_BUS_ORIGIN_MAX);
    if (m.kind == SRV_BUSMSG_STATE) {
        check(m.nb >= 0 && m.nb <= RIG_MAX_BASES);
        check(isfinite(m.global_scale) && m.global_scale >= 0 && m.global_scale <= RIG_GLOBAL_SCALE_MAX);
        for (int i = 0; i < m.nb; i++) check(m.weights[i] >= 0 && m.weights[i] <= 1 && m.derived[i] >= 0 && m.derived[i] <= 1);
        for (int i = 0; m.has_curves && i < WIRE_NCURVES; i++) check(wire_curve_value_valid(i, m.curves[i]));
    }
    static uint8_t out[SRV_BUSMSG_MAX];
    size_t n = srv_busmsg_encode(&m, out, sizeof out);
    check(n == size && memcmp(out, data, size) == 0);
    return 0;
}
