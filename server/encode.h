/* encode.h — frame encodings (encode.c): raw f32/f16/u8, PNG, JPEG
 * (TurboJPEG), OpenEXR in memory. Job threads only; one srv_encoder per
 * thread. */
#ifndef BLUSH_SRV_ENCODE_H
#define BLUSH_SRV_ENCODE_H

#include <stddef.h>
#include <stdint.h>

/* Per-thread encoder state (the TurboJPEG handle is not shareable). */
typedef struct srv_encoder {
    void *tj;
} srv_encoder;
void srv_encoder_free(srv_encoder *e);

/* Encodes w×h pixels of `ch` interleaved channels. Exactly one of f (float:
 * hemoglobin, or linear RGB albedo) and u8 (display sRGB) is given. *out is
 * malloc'd. Returns 0 or a negative RIG_E* code with a message in err. */
int srv_encode(srv_encoder *e, int encoding, int quality, int w, int h, int ch,
               const float *f, const uint8_t *u8, uint8_t **out, size_t *len,
               char *err, size_t errlen);

/* f32 -> little-endian f16 (wire_f32_to_f16's rule) for n samples;
 * allow_simd 0 forces the scalar path (tests compare the two). */
void srv__put_f16s(uint8_t *o, const float *f, size_t n, int allow_simd);

#endif
