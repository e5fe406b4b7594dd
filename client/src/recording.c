/* Live Link Face packet recordings (.gesichter), read for replay: the
 * container is gzip; inside, big-endian: u8 version (6), u32 frame count,
 * then per frame u32 length and that many bytes (one datagram). */
#include <errno.h>
#include <stdlib.h>
#include <string.h>
#include <zlib.h>

#include "blush_client.h"

static uint32_t be32(const uint8_t *p)
{
    return ((uint32_t)p[0] << 24) | ((uint32_t)p[1] << 16) | ((uint32_t)p[2] << 8) | (uint32_t)p[3];
}

void blush_client_recording_free(blush_client_recording *r)
{
    if (!r) return;
    free(r->packet);
    free(r->len);
    free(r->data);
    free(r);
}

int blush_client_recording_load(const char *path, blush_client_recording **out, blush_client_error *err)
{
    return blush_client_recording_load_ex(path, 0, out, err);
}

int blush_client_recording_load_ex(const char *path, int keep_cut, blush_client_recording **out,
                                   blush_client_error *err)
{
    *out = NULL;
    gzFile g = gzopen(path, "rb");
    if (!g) return blush_client_error_set(err, BLUSH_CLIENT_EIO, "%s: %s", path, strerror(errno ? errno : ENOENT));
    blush_client_recording *r = calloc(1, sizeof *r);
    size_t cap = 1 << 16;
    uint8_t *buf = malloc(cap);
    int rc = 0, gz_cut = 0;
    if (!r || !buf) { rc = blush_client_error_set(err, BLUSH_CLIENT_ENOMEM, "%s: out of memory", path); goto fail; }
    for (;;) {
        if (r->size == cap) {
            if (cap >= BLUSH_CLIENT_LL_MAX_BYTES) {
                rc = blush_client_error_set(err, BLUSH_CLIENT_ERANGE, "%s: more than %u bytes decompressed", path,
                                            BLUSH_CLIENT_LL_MAX_BYTES);
                goto fail;
            }
            uint8_t *nb = realloc(buf, cap * 2);
            if (!nb) { rc = blush_client_error_set(err, BLUSH_CLIENT_ENOMEM, "%s: out of memory", path); goto fail; }
            buf = nb;
            cap *= 2;
        }
        int k = gzread(g, buf + r->size, (unsigned)(cap - r->size));
        if (k < 0) {
            int zerr;
            const char *msg = gzerror(g, &zerr);
            /* A gzip stream that stops early (Z_BUF_ERROR: "unexpected end
             * of file") is a file cut short, not garbage: what was
             * decompressed so far goes on to the frame check below, which
             * names the cut. */
            if (zerr == Z_BUF_ERROR && r->size > 0) { gz_cut = 1; break; }
            rc = blush_client_error_set(err, BLUSH_CLIENT_EFORMAT, "%s: not a readable gzip file (%s)", path, msg);
            goto fail;
        }
        if (k == 0) break;
        r->size += (size_t)k;
    }
    r->data = buf;
    buf = NULL;
    if (r->size < 5) { rc = blush_client_error_set(err, BLUSH_CLIENT_EFORMAT, "%s: %zu bytes, no header", path, r->size); goto fail; }
    if (r->data[0] != 6) {
        rc = blush_client_error_set(err, BLUSH_CLIENT_EFORMAT, "%s: container version %u, expected 6", path, r->data[0]);
        goto fail;
    }
    uint32_t n = be32(r->data + 1);
    /* Each frame takes at least its 4-byte length: a count the file cannot
     * hold is refused before anything is allocated from it. */
    if (n == 0 || n > (r->size - 5) / 4) {
        rc = blush_client_error_set(err, BLUSH_CLIENT_EFORMAT, "%s: frame count %u does not fit %zu bytes", path, n,
                                    r->size);
        goto fail;
    }
    r->packet = calloc(n, sizeof *r->packet);
    r->len = calloc(n, sizeof *r->len);
    if (!r->packet || !r->len) { rc = blush_client_error_set(err, BLUSH_CLIENT_ENOMEM, "%s: out of memory", path); goto fail; }
    size_t off = 5;
    r->declared = n;
    for (uint32_t i = 0; i < n; i++) {
        uint32_t L = r->size - off >= 4 ? be32(r->data + off) : 0;
        if (r->size - off >= 4 && (L == 0 || L > BLUSH_CLIENT_LL_MAX_PACKET)) {
            rc = blush_client_error_set(err, BLUSH_CLIENT_EFORMAT,
                                        "%s: frame %u: length %u is not a datagram's (1..%d bytes): the file is corrupt "
                                        "there", path, i + 1, L, BLUSH_CLIENT_LL_MAX_PACKET);
            goto fail;
        }
        if (r->size - off < 4 || L > r->size - off - 4) {
            /* Cut short: the data ends inside frame i + 1. */
            if (!keep_cut || i == 0) {
                rc = blush_client_error_set(err, BLUSH_CLIENT_EFORMAT,
                                            "%s: the recording is cut short: it ends inside frame %u of the %u its "
                                            "header announces (%s); the %u frames before the cut are whole%s",
                                            path, i + 1, n,
                                            gz_cut ? "the gzip stream stops early" : "the last frame's bytes are missing",
                                            i, i ? " and can be played on their own" : "");
                goto fail;
            }
            n = i;
            r->cut = 1;
            off = r->size;
            break;
        }
        off += 4;
        r->packet[i] = r->data + off;
        r->len[i] = L;
        off += L;
    }
    if (off != r->size) {
        rc = blush_client_error_set(err, BLUSH_CLIENT_EFORMAT, "%s: %zu bytes after the last frame", path, r->size - off);
        goto fail;
    }
    r->n = (int)n;
    gzclose(g);
    *out = r;
    return 0;
fail:
    gzclose(g);
    free(buf);
    blush_client_recording_free(r);
    return rc;
}
