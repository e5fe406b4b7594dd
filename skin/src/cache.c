/* Disk cache of built skin LUTs.
 *
 * A file holds one table and says which parameters built it: a fixed magic,
 * a format version, the table size, a key hashing everything the table
 * depends on (model version, spectral data files, solver settings, size),
 * the payload length and a checksum of the payload. A file whose any of
 * those disagree, whose length is not exactly header + payload, or whose
 * values are not finite is ignored and rebuilt: never trust a stale or
 * corrupt cache. Files are written atomically (temporary + rename). */
#include "skin_internal.h"

#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

/* Bump when anything in the model, solver or table layout changes in a way
 * the key below does not capture. */
/* /2: named optical sets (the set's name and every value enter the key),
 * 28 absorption nodes per layer. */
#define LUT_MODEL_VERSION "blush-skin-lut/2 ad8 delta-M hg0.9 n1.4 d0.25 ke28 kd28 5nm"

static const char MAGIC[8] = { 'B', 'L', 'U', 'S', 'H', 'L', 'U', 'T' };
#define CACHE_FORMAT 1u

typedef struct cache_header {
    char magic[8];
    uint32_t format, size;
    uint64_t key;
    uint64_t payload_bytes;
    uint64_t checksum;
} cache_header;

static uint64_t lut_key(const skin__data *d, const skin_model *m, int size)
{
    uint64_t h = SKIN__FNV_INIT;
    h = skin__fnv1a(h, LUT_MODEL_VERSION, strlen(LUT_MODEL_VERSION));
    h = skin__fnv1a(h, &d->checksum, sizeof d->checksum);
    h = skin__fnv1a(h, m->name, strlen(m->name));
    double consts[] = { SKIN_CM_MAX, SKIN_CHD_MAX, SKIN_CHE_MAX, SKIN_EPI_MM, SKIN_INDEX,
                        SKIN_G, m->betam, m->che_per_chd, m->gamma, m->epi_mie, m->epi_bmie, m->epi_ray,
                        m->derm_mie, m->derm_bmie, m->derm_ray };
    h = skin__fnv1a(h, consts, sizeof consts);
    /* Bilirubin enters only the keys of sets that have it, so the keys of
     * the sets from before it are unchanged. */
    if (m->bili_epi_um > 0 || m->bili_derm_um > 0) {
        double b[] = { m->bili_epi_um, m->bili_derm_um };
        h = skin__fnv1a(h, b, sizeof b);
        h = skin__fnv1a(h, &d->bili_checksum, sizeof d->bili_checksum);
    }
    uint32_t s = (uint32_t)size;
    return skin__fnv1a(h, &s, sizeof s);
}

static int cache_dir(char *buf, size_t len)
{
    const char *e = getenv("BLUSH_CACHE_DIR");
    int n;
    if (e && *e) n = snprintf(buf, len, "%s", e);
    else if ((e = getenv("XDG_CACHE_HOME")) && *e) n = snprintf(buf, len, "%s/blush", e);
    else if ((e = getenv("HOME")) && *e) n = snprintf(buf, len, "%s/.cache/blush", e);
    else return -1;
    return n > 0 && (size_t)n < len ? 0 : -1;
}

int skin_lut_cache_path(int size, char *buf, size_t len, rig_error *err)
{
    return skin_lut_cache_path_model(NULL, size, buf, len, err);
}

int skin_lut_cache_path_model(const skin_model *m, int size, char *buf, size_t len, rig_error *err)
{
    if (!m) m = skin_model_default();
    if (len) buf[0] = 0;
    const skin__data *d = skin__data_get(err);
    if (!d) return err ? err->code : RIG_EIO;
    char dir[4096];
    if (cache_dir(dir, sizeof dir) < 0)
        return rig_error_set(err, RIG_EINVAL, "LUT cache: no folder (set BLUSH_CACHE_DIR or HOME)");
    int n = snprintf(buf, len, "%s/skin-lut-%s-%d-%016llx.bin", dir, m->name, size,
                     (unsigned long long)lut_key(d, m, size));
    if (n < 0 || (size_t)n >= len) return rig_error_set(err, RIG_EINVAL, "LUT cache: path too long");
    return 0;
}

/* mkdir -p of the folder part of path. */
static int make_parents(const char *path)
{
    char tmp[4096];
    if (snprintf(tmp, sizeof tmp, "%s", path) >= (int)sizeof tmp) return -1;
    char *slash = strrchr(tmp, '/');
    if (!slash || slash == tmp) return 0;
    *slash = 0;
    for (char *p = tmp + 1; *p; p++) {
        if (*p != '/') continue;
        *p = 0;
        if (mkdir(tmp, 0755) < 0 && errno != EEXIST) return -1;
        *p = '/';
    }
    if (mkdir(tmp, 0755) < 0 && errno != EEXIST) return -1;
    return 0;
}

/* 1 when a valid table was read into *out, 0 when missing or invalid. */
static int cache_read(const char *path, const skin_model *m, int size, uint64_t key, skin_lut **out)
{
    *out = NULL;
    FILE *f = fopen(path, "rb");
    if (!f) return 0;
    cache_header h;
    size_t payload = sizeof(float) * 3 * (size_t)size * (size_t)size;
    skin_lut *lut = NULL;
    int ok = 0;
    if (fread(&h, sizeof h, 1, f) != 1) goto done;
    if (memcmp(h.magic, MAGIC, sizeof MAGIC) || h.format != CACHE_FORMAT || h.size != (uint32_t)size ||
        h.key != key || h.payload_bytes != payload)
        goto done;
    lut = calloc(1, sizeof *lut);
    if (!lut || !(lut->rgb = malloc(payload))) goto done;
    lut->size = size;
    lut->model = m;
    if (fread(lut->rgb, 1, payload, f) != payload) goto done;
    if (fgetc(f) != EOF) goto done; /* trailing bytes: not our file */
    if (skin__fnv1a(SKIN__FNV_INIT, lut->rgb, payload) != h.checksum) goto done;
    for (size_t i = 0; i < 3 * (size_t)size * (size_t)size; i++)
        if (!isfinite(lut->rgb[i])) goto done;
    ok = 1;
done:
    fclose(f);
    if (ok) *out = lut;
    else skin_lut_free(lut);
    return ok;
}

static int cache_write(const char *path, const skin_lut *lut, uint64_t key, rig_error *err)
{
    size_t payload = sizeof(float) * 3 * (size_t)lut->size * (size_t)lut->size;
    uint8_t *buf = malloc(sizeof(cache_header) + payload);
    if (!buf) return rig_error_set(err, RIG_ENOMEM, "%s: out of memory", path);
    cache_header h;
    memset(&h, 0, sizeof h);
    memcpy(h.magic, MAGIC, sizeof MAGIC);
    h.format = CACHE_FORMAT;
    h.size = (uint32_t)lut->size;
    h.key = key;
    h.payload_bytes = payload;
    h.checksum = skin__fnv1a(SKIN__FNV_INIT, lut->rgb, payload);
    memcpy(buf, &h, sizeof h);
    memcpy(buf + sizeof h, lut->rgb, payload);
    int rc = make_parents(path) < 0 ? rig_error_set(err, RIG_EIO, "%s: cannot create folder: %s", path,
                                                    strerror(errno))
                                    : rig_write_file_atomic(path, buf, sizeof h + payload, err);
    free(buf);
    return rc;
}

int skin_lut_cached_model(const skin_model *m, int size, rig_pool *pool, skin_lut **out, int *from_cache,
                         rig_error *err)
{
    *out = NULL;
    if (from_cache) *from_cache = 0;
    if (!m) m = skin_model_default();
    if (size < 2 || size > SKIN_LUT_MAX_SIZE)
        return rig_error_set(err, RIG_ERANGE, "LUT size %d outside [2, %d]", size, SKIN_LUT_MAX_SIZE);
    const skin__data *d = skin__data_get(err);
    if (!d) return err ? err->code : RIG_EIO;
    char path[4400];
    uint64_t key = lut_key(d, m, size);
    int have_path = skin_lut_cache_path_model(m, size, path, sizeof path, NULL) == 0;
    if (have_path && cache_read(path, m, size, key, out)) {
        if (from_cache) *from_cache = 1;
        return 0;
    }
    int rc = skin_lut_build_model(m, size, pool, out, err);
    if (rc < 0) return rc;
    /* A cache that cannot be written (read-only home, full disk) costs
     * only time, so the table is still returned. */
    if (have_path) cache_write(path, *out, key, NULL);
    return 0;
}

int skin_lut_cached(int size, rig_pool *pool, skin_lut **out, int *from_cache, rig_error *err)
{
    return skin_lut_cached_model(NULL, size, pool, out, from_cache, err);
}

int skin_lut_default(skin_lut **out, rig_error *err)
{
    /* A cache miss builds on every CPU (the pool is only created here, so a
     * hit costs no threads); without a pool it still builds, serially. */
    rig_pool *pool = NULL;
    char path[4400];
    skin_lut *hit = NULL;
    const skin__data *d = skin__data_get(err);
    if (!d) {
        *out = NULL;
        return err ? err->code : RIG_EIO;
    }
    if (skin_lut_cache_path(SKIN_LUT_DEFAULT_SIZE, path, sizeof path, NULL) == 0 &&
        cache_read(path, skin_model_default(), SKIN_LUT_DEFAULT_SIZE,
                   lut_key(d, skin_model_default(), SKIN_LUT_DEFAULT_SIZE), &hit)) {
        *out = hit;
        return 0;
    }
    if (rig_pool_create(0, &pool, NULL) < 0) pool = NULL;
    int rc = skin_lut_cached(SKIN_LUT_DEFAULT_SIZE, pool, out, NULL, err);
    rig_pool_destroy(pool);
    return rc;
}
