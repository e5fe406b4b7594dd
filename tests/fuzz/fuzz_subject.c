/* libFuzzer target: the subject-file loader over arbitrary bytes. Every
 * input must either load a subject that passes validation or be refused
 * with a message; never crash, hang or read out of bounds. */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>

#include "rig.h"

/* Inputs larger than this only slow the fuzzer down. */
#define FUZZ_SUBJECT_MAX_INPUT (1u << 20)

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size > FUZZ_SUBJECT_MAX_INPUT) return 0;
    rig_subject *s = NULL;
    rig_error err;
    err.msg[0] = 0;
    if (rig_subject_read_mem(data, size, "fuzz.exr", &s, &err) == 0) {
        /* What loads must be what validation promises. */
        size_t n = (size_t)s->width * (size_t)s->height;
        for (size_t i = 0; i < n; i++)
            if (!isfinite(s->neutral[i]) || s->neutral[i] < 0 || s->neutral[i] > 1) abort();
        rig_state st;
        rig_state_init(&st);
        for (int i = 0; i < s->nbases && i < 4; i++) rig_state_set(&st, s->basis_names[i], 0.3f, NULL);
        float *h = malloc(n * sizeof(float));
        if (h && n <= (1u << 22)) {
            if (rig_eval(s, &st, NULL, h, &err) != 0) abort();
            for (size_t i = 0; i < n; i++)
                if (!isfinite(h[i]) || h[i] < 0) abort();
        }
        free(h);
        rig_subject_free(s);
    } else if (!err.msg[0]) {
        abort(); /* refused without saying why */
    }
    return 0;
}
