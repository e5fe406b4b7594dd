/* Frame encodings of PROTOCOL.md: raw f32/f16/u8, PNG, JPEG, OpenEXR.
 *
 * JPEG goes through TurboJPEG's C API: measured against OpenCV's imencode
 * in docs/SERVER.md it is ~19 % faster at the same settings, offers 4:4:4,
 * and needs no C++ shim nor OpenCV's imgcodecs (~50 packages). */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <turbojpeg.h>
#if defined(__x86_64__) && defined(__GNUC__)
#include <immintrin.h>
#endif

#include "encode.h"
#include "rig.h"
#include "wire.h"

void srv_encoder_free(srv_encoder *e)
{
    if (e && e->tj) tjDestroy((tjhandle)e->tj);
    if (e) e->tj = NULL;
}

/* PNG is for previews over a network: zlib level 1 is ~4x faster than the
 * default and within ~10 % of its size on smooth skin maps. */
#define SRV_PNG_LEVEL 1

static uint8_t *to_u8(int n, const float *f, const uint8_t *u8)
{
    uint8_t *o = malloc(n > 0 ? (size_t)n : 1);
    if (!o) return NULL;
    if (u8) memcpy(o, u8, (size_t)n);
    else for (int i = 0; i < n; i++) o[i] = rig_linear_to_srgb8(f[i]);
    return o;
}

/* f32 -> little-endian f16 for a whole map. One call per sample into the
 * codec was ~2 ms of a 512x512 frame (issue 16's breakdown: most of the
 * encode stage); x86's F16C converts 8 at a time with the same rounding
 * (to nearest even, subnormals kept, NaN quiet with its top payload bits,
 * exactly wire_f32_to_f16's rule; tests/unit/test_server_timing.c checks them
 * equal). Elsewhere, or without F16C, the scalar rule. */
#if defined(__x86_64__) && defined(__GNUC__)
__attribute__((target("f16c,avx"))) static size_t f16_simd(uint8_t *o, const float *f, size_t n)
{
    size_t i = 0;
    for (; i + 8 <= n; i += 8) {
        __m128i h = _mm256_cvtps_ph(_mm256_loadu_ps(f + i), _MM_FROUND_TO_NEAREST_INT);
        _mm_storeu_si128((__m128i *)(void *)(o + 2 * i), h); /* x86 is little-endian, as the wire */
    }
    return i;
}
#endif

void srv__put_f16s(uint8_t *o, const float *f, size_t n, int allow_simd)
{
    size_t i = 0;
#if defined(__x86_64__) && defined(__GNUC__)
    if (allow_simd && __builtin_cpu_supports("f16c") && __builtin_cpu_supports("avx")) i = f16_simd(o, f, n);
#else
    (void)allow_simd;
#endif
    for (; i < n; i++) {
        uint16_t v = wire_f32_to_f16(f[i]);
        o[2 * i] = (uint8_t)v;
        o[2 * i + 1] = (uint8_t)(v >> 8);
    }
}

int srv_encode(srv_encoder *e, int encoding, int quality, int w, int h, int ch,
               const float *f, const uint8_t *u8, uint8_t **out, size_t *len,
               char *err, size_t errlen)
{
    *out = NULL;
    *len = 0;
    size_t bytes;
    if (rig_size_check(w, h, ch, 4, &bytes) < 0) {
        snprintf(err, errlen, "frame size %dx%dx%d out of range", w, h, ch);
        return RIG_EINVAL;
    }
    size_t n = (size_t)w * (size_t)h * (size_t)ch;
    switch (encoding) {
    case WIRE_ENC_F32:
    case WIRE_ENC_F16: {
        if (!f) break;
        size_t es = encoding == WIRE_ENC_F32 ? 4 : 2;
        uint8_t *o = malloc(n * es);
        if (!o) goto nomem;
        if (es == 4) {
            wire_put_f32s(o, f, n);
        } else {
            srv__put_f16s(o, f, n, 1);
        }
        *out = o;
        *len = n * es;
        return 0;
    }
    case WIRE_ENC_U8: {
        uint8_t *o = to_u8((int)n, f, u8);
        if (!o) goto nomem;
        *out = o;
        *len = n;
        return 0;
    }
    case WIRE_ENC_PNG: {
        uint8_t *px = to_u8((int)n, f, u8);
        if (!px) goto nomem;
        rig_error re;
        int rc = rig_png_encode(w, h, ch, px, SRV_PNG_LEVEL, out, len, &re);
        free(px);
        if (rc < 0) { snprintf(err, errlen, "PNG: %s", re.msg); return rc; }
        return 0;
    }
    case WIRE_ENC_JPEG: {
        if (ch != 3) break;
        uint8_t *px = to_u8((int)n, f, u8);
        if (!px) goto nomem;
        if (!e->tj && !(e->tj = tjInitCompress())) {
            free(px);
            snprintf(err, errlen, "JPEG: %s", tjGetErrorStr());
            return RIG_EINTERNAL;
        }
        unsigned char *jb = NULL;
        unsigned long jl = 0;
        /* 4:2:0 is 1.5x faster than 4:4:4 (docs/SERVER.md); only a client
         * asking for 95 and up gets full-resolution chroma. */
        int samp = quality >= 95 ? TJSAMP_444 : TJSAMP_420;
        int rc = tjCompress2((tjhandle)e->tj, px, w, 0, h, TJPF_RGB, &jb, &jl, samp, quality, TJFLAG_FASTDCT);
        free(px);
        if (rc != 0) {
            snprintf(err, errlen, "JPEG: %s", tjGetErrorStr2((tjhandle)e->tj));
            tjFree(jb);
            return RIG_EINTERNAL;
        }
        /* Hand the caller malloc'd memory (tjFree is not free). */
        uint8_t *o = malloc(jl);
        if (!o) { tjFree(jb); goto nomem; }
        memcpy(o, jb, jl);
        tjFree(jb);
        *out = o;
        *len = jl;
        return 0;
    }
    case WIRE_ENC_EXR: {
        if (!f) break;
        rig_error re;
        int rc;
        if (ch == 1) {
            rig_exr_channel c = { "hemoglobin", f };
            rc = rig_exr_write_mem(w, h, &c, 1, 0, out, len, &re);
        } else {
            size_t np = (size_t)w * (size_t)h;
            float *planar = malloc(sizeof(float) * n);
            if (!planar) goto nomem;
            for (size_t i = 0; i < np; i++)
                for (int k = 0; k < 3; k++) planar[(size_t)k * np + i] = f[3 * i + (size_t)k];
            rig_exr_channel c[3] = { { "B", planar + 2 * np }, { "G", planar + np }, { "R", planar } };
            rc = rig_exr_write_mem(w, h, c, 3, 0, out, len, &re);
            free(planar);
        }
        if (rc < 0) { snprintf(err, errlen, "OpenEXR: %s", re.msg); return rc; }
        return 0;
    }
    default:
        break;
    }
    snprintf(err, errlen, "encoding %d not available for %d channel(s)", encoding, ch);
    return RIG_EUNSUPPORTED;
nomem:
    snprintf(err, errlen, "out of memory encoding %dx%d", w, h);
    return RIG_ENOMEM;
}
