/* libFuzzer target for the timeline CSV parser (client/src/timeline.c).
 * Checks what must hold for any input: the parser never crashes or reads
 * past the buffer, fails with a message naming the input, and on success
 * returns rows that obey the documented ranges and sample within them. */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "blush_client.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    blush_client_timeline *tl = NULL;
    blush_client_error err;
    int rc = blush_client_timeline_parse((const char *)data, size, "fuzz.csv", &tl, &err);
    if (rc < 0) {
        if (tl || strncmp(err.msg, "fuzz.csv", 8) != 0) abort();
        return 0;
    }
    if (!tl || tl->nrows < 1 || tl->nbases < 0 || tl->nbases > BLUSH_CLIENT_MAX_BASES) abort();
    for (int r = 0; r < tl->nrows; r++) {
        if (!(tl->t[r] >= 0) || (r > 0 && !(tl->t[r] > tl->t[r - 1]))) abort();
        if (!(tl->scale[r] >= 0 && tl->scale[r] <= 4)) abort();
        for (int j = 0; j < tl->nbases; j++) {
            float w = tl->w[(size_t)r * (size_t)tl->nbases + (size_t)j];
            if (!(w >= 0 && w <= 1)) abort();
        }
    }
    double dur = blush_client_timeline_duration(tl);
    blush_client_state st;
    for (int k = 0; k <= 8; k++) {
        blush_client_timeline_sample(tl, dur * k / 8.0 + (k == 8 ? 1 : 0), &st);
        if (st.n != tl->nbases || !(st.global_scale >= 0 && st.global_scale <= 4)) abort();
        for (int j = 0; j < st.n; j++)
            if (!(st.weights[j] >= 0 && st.weights[j] <= 1)) abort();
    }
    blush_client_timeline_free(tl);
    return 0;
}
