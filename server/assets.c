/* The web viewer's render assets on --http (docs/WEB.md, "Assets"): what
 * the page fetches once to draw the face itself. Each asset is served at
 * /assets/<hash>/<name>, hash = the first 16 hex digits of the SHA-1 of
 * its bytes, with a cache lifetime of a year: a changed asset (a subject
 * replaced by an upload) has a new URL, so a browser never needs to ask
 * again for one it has. GET /assets/manifest.json?subject=NAME (never
 * cached) names the current URLs.
 *
 * Nothing here is made on the loop. The static set (shader files, face,
 * skin LUT, the mesh's glTF files) is made by one CPU-lane job queued when
 * --http starts (the mesh export: ~0.8 s in Release, seconds under a
 * sanitizer); a subject's asset by a job queued the first time a manifest
 * names that subject object (its maps converted to f16 and hashed: a few
 * ms at 512², more for large subjects). Until then the manifest is a 503
 * with Retry-After, which the page retries. The cache holds a reference on
 * each subject (taken on the loop before its job is queued), so a
 * replaced subject can never alias the old one's address, and a job's
 * subject cannot be freed under it. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "jobs.h"
#include "net.h" /* srv_log */
#include "rnd.h" /* with skin.h: the LUT */
#include "web.h"
#include "wire.h"

/* IEEE half from float, rounded to nearest even (denormals kept, out of
 * range to infinity, NaN kept). */
static uint16_t f16(float f)
{
    uint32_t x;
    memcpy(&x, &f, 4);
    uint32_t sign = (x >> 16) & 0x8000u, e = (x >> 23) & 0xFFu, m = x & 0x7FFFFFu;
    if (e == 0xFFu) return (uint16_t)(sign | 0x7C00u | (m ? 0x200u : 0u));
    int ex = (int)e - 127 + 15;
    if (ex >= 31) return (uint16_t)(sign | 0x7C00u);
    if (ex <= 0) {
        if (ex < -10) return (uint16_t)sign;
        m |= 0x800000u;
        int shift = 14 - ex;
        uint32_t h = m >> shift, rem = m & ((1u << shift) - 1u), half = 1u << (shift - 1);
        if (rem > half || (rem == half && (h & 1u))) h++;
        return (uint16_t)(sign | h);
    }
    uint32_t h = ((uint32_t)ex << 10) | (m >> 13), rem = m & 0x1FFFu;
    if (rem > 0x1000u || (rem == 0x1000u && (h & 1u))) h++; /* may carry into the exponent: still right */
    return (uint16_t)(sign | h);
}

typedef struct carr {
    const char *name;
    const char *type; /* "f32", "u32", "i32", "f16" */
    const void *data;
    size_t count;     /* elements */
    int f32_to_f16;   /* data holds floats to convert */
} carr;

static size_t elem_size(const carr *a) { return !strcmp(a->type, "f16") ? 2 : 4; }

/* The container: "BLSA", u32 version 1, u32 header length, the JSON header
 * (padded with spaces so every array starts 4-aligned), the arrays. The
 * header names each array's type, byte offset and count and the total
 * length, so a truncated file is refused before anything is read. */
static int container(const char *meta, const carr *a, int n, uint8_t **out, size_t *len, char *err, size_t errlen)
{
    size_t hcap = strlen(meta) + 256 + (size_t)n * 128;
    char *h = malloc(hcap);
    if (!h) return snprintf(err, errlen, "assets: out of memory"), -1;
    /* Offsets depend on the header's length: measured with offsets from
     * 0, then written with room for each offset's extra digits. */
    size_t hl = 0, data_at = 0, total = 0;
    for (int pass = 0; pass < 2; pass++) {
        size_t o = data_at;
        int k = snprintf(h, hcap, "{\"meta\":%s,\"arrays\":{", meta);
        for (int i = 0; i < n; i++) {
            k += snprintf(h + k, hcap - (size_t)k, "%s\"%s\":{\"type\":\"%s\",\"offset\":%zu,\"count\":%zu}",
                          i ? "," : "", a[i].name, a[i].type, o, a[i].count);
            o += (a[i].count * elem_size(&a[i]) + 3) & ~(size_t)3;
        }
        k += snprintf(h + k, hcap - (size_t)k, "},\"bytes\":%zu}", o);
        hl = (size_t)k;
        total = o;
        if (pass == 0) data_at = (12 + hl + 16 * (size_t)n + 32 + 3) & ~(size_t)3;
    }
    if (hl > data_at - 12 || hl >= hcap) {
        free(h);
        return snprintf(err, errlen, "assets: header does not fit"), -1;
    }
    uint8_t *b = calloc(1, total);
    if (!b) {
        free(h);
        return snprintf(err, errlen, "assets: out of memory (%zu bytes)", total), -1;
    }
    memcpy(b, "BLSA", 4);
    uint32_t v = 1, hlen = (uint32_t)(data_at - 12);
    memcpy(b + 4, &v, 4);
    memcpy(b + 8, &hlen, 4);
    memset(b + 12, ' ', data_at - 12);
    memcpy(b + 12, h, hl);
    free(h);
    size_t o = data_at;
    for (int i = 0; i < n; i++) {
        if (a[i].f32_to_f16) {
            const float *f = a[i].data;
            for (size_t j = 0; j < a[i].count; j++) {
                uint16_t q = f16(f[j]);
                memcpy(b + o + 2 * j, &q, 2);
            }
        } else if (a[i].count) {
            memcpy(b + o, a[i].data, a[i].count * elem_size(&a[i]));
        }
        o += (a[i].count * elem_size(&a[i]) + 3) & ~(size_t)3;
    }
    *out = b;
    *len = total;
    return 0;
}

static void hash_of(const uint8_t *d, size_t n, char hex[17])
{
    uint8_t dg[20];
    ws_sha1(d, n, dg);
    for (int i = 0; i < 8; i++) snprintf(hex + 2 * i, 3, "%02x", dg[i]);
}

/* A set of assets being made off the loop (the static set's job). */
typedef struct aset {
    srv_asset items[SRV_ASSETS_MAX];
    int n;
} aset;

static void asset_set(srv_asset *a, const char *name, const char *type, uint8_t *data, size_t len)
{
    memset(a, 0, sizeof *a);
    snprintf(a->name, sizeof a->name, "%s", name);
    a->type = type;
    a->data = data;
    a->len = len;
    char hx[17];
    hash_of(data, len, hx);
    memcpy(a->hash, hx, sizeof hx);
    snprintf(a->path, sizeof a->path, "/assets/%s/%s", hx, name);
}

static int add(aset *as, const char *name, const char *type, uint8_t *data, size_t len, char *err, size_t errlen)
{
    if (as->n >= SRV_ASSETS_MAX) {
        free(data);
        return snprintf(err, errlen, "assets: more than %d", SRV_ASSETS_MAX), -1;
    }
    asset_set(&as->items[as->n++], name, type, data, len);
    return 0;
}

static int add_file(aset *as, const char *dir, const char *name, const char *type, char *err, size_t errlen)
{
    char p[1200];
    snprintf(p, sizeof p, "%s/%s", dir, name);
    FILE *f = fopen(p, "rb");
    if (!f) return 0; /* optional: the page does not read the glTF itself */
    uint8_t *d = NULL;
    long n = -1;
    if (fseek(f, 0, SEEK_END) == 0) n = ftell(f);
    if (n >= 0 && n <= (64L << 20) && fseek(f, 0, SEEK_SET) == 0 && (d = malloc((size_t)n + 1)) &&
        fread(d, 1, (size_t)n, f) == (size_t)n) {
        fclose(f);
        return add(as, name, type, d, (size_t)n, err, errlen);
    }
    fclose(f);
    free(d);
    return snprintf(err, errlen, "assets: %s: unreadable or over 64 MiB", p), -1;
}

/* The static set, on a job thread (reads files; no GL context is made). */
static int make_static(aset *as, char *err, size_t errlen)
{
    for (int i = 0; i < rnd_shader_nfiles; i++) {
        uint8_t *d = malloc(rnd_shader_files[i].len + 1);
        if (!d) return snprintf(err, errlen, "assets: out of memory"), -1;
        memcpy(d, rnd_shader_files[i].src, rnd_shader_files[i].len);
        if (add(as, rnd_shader_files[i].name, "text/plain; charset=utf-8", d, rnd_shader_files[i].len, err, errlen) <
            0)
            return -1;
    }
    /* The face as the renderer prepares it (no GL context is made). */
    rnd_renderer *r = NULL;
    rnd_mesh_export ex;
    if (rnd_renderer_create(NULL, &r, err, errlen) < 0) return -1;
    int rc = rnd_renderer_export_mesh(r, &ex, err, errlen);
    rnd_renderer_destroy(r);
    if (rc < 0) return -1;
    /* Two files: the mesh, and the blend shapes' deltas (delta_*), each
     * well under the 10 MB a browser's in-memory cache keeps per entry. */
    carr mesh[8], shapes[8];
    int nm = 0, ns = 0;
    static const char *const tn[] = { "f32", "u32", "i32" };
    for (int i = 0; i < ex.narrays; i++) {
        carr a = { ex.array[i].name, tn[ex.array[i].type], ex.array[i].data, ex.array[i].count, 0 };
        if (!strncmp(a.name, "delta_", 6)) shapes[ns++] = a;
        else mesh[nm++] = a;
    }
    uint8_t *b, *b2 = NULL;
    size_t bl, bl2 = 0;
    rc = container(ex.json, mesh, nm, &b, &bl, err, errlen);
    if (rc == 0 && (rc = container("{}", shapes, ns, &b2, &bl2, err, errlen)) < 0) free(b);
    rnd_mesh_export_free(&ex);
    if (rc < 0) return -1;
    if (add(as, "face.bin", "application/octet-stream", b, bl, err, errlen) < 0) {
        free(b2);
        return -1;
    }
    if (add(as, "shapes.bin", "application/octet-stream", b2, bl2, err, errlen) < 0) return -1;
    /* The skin LUT (rows: hemoglobin axis, columns: melanin), RGB f16. */
    skin_lut *lut = NULL;
    rig_error re;
    if (skin_lut_default(&lut, &re) < 0) return snprintf(err, errlen, "assets: skin LUT: %s", re.msg), -1;
    char meta[96];
    snprintf(meta, sizeof meta, "{\"size\":%d}", lut->size);
    carr la = { "rgb", "f16", lut->rgb, (size_t)lut->size * lut->size * 3, 1 };
    rc = container(meta, &la, 1, &b, &bl, err, errlen);
    skin_lut_free(lut);
    if (rc < 0 || add(as, "lut.bin", "application/octet-stream", b, bl, err, errlen) < 0) return -1;
    /* The mesh files as `blush render` reads them. */
    char dir[1024];
    snprintf(dir, sizeof dir, "%s", face_mesh_default_path());
    char *slash = strrchr(dir, '/');
    if (slash) *slash = 0;
    static const char *const gl[] = { "ict_face.gltf", "ict_face_mesh.bin", "ict_face_morphs_0.bin",
                                      "ict_face_morphs_1.bin", "ict_face_morphs_2.bin", "ict_eyes_mouth.gltf",
                                      "ict_eyes_mouth_mesh.bin", "ict_eyes_mouth_morphs_0.bin",
                                      "ict_eyes_mouth_morphs_1.bin" };
    for (size_t i = 0; i < sizeof gl / sizeof gl[0]; i++)
        if (add_file(as, dir, gl[i], strstr(gl[i], ".gltf") ? "model/gltf+json" : "application/octet-stream", err,
                     errlen) < 0)
            return -1;
    return 0;
}

static void subject_entry_free(srv_asset_subject *e)
{
    free(e->asset.data);
    if (e->ref) srv_subject_release(e->ref);
    memset(e, 0, sizeof *e);
}

/* ---- the static set's job ---- */

typedef struct static_job {
    srv_job job;
    srv_assets *as;
    aset made;
    int rc;
    char err[1400]; /* a path and a reason */
    double ms;
} static_job;

static void static_work(srv_job *j, srv_worker *w)
{
    (void)w;
    static_job *sj = (static_job *)j;
    uint64_t t0 = uv_hrtime();
    sj->rc = make_static(&sj->made, sj->err, sizeof sj->err);
    sj->ms = (double)(uv_hrtime() - t0) * 1e-6;
}

static void static_free(static_job *sj)
{
    for (int i = 0; i < sj->made.n; i++) free(sj->made.items[i].data);
    free(sj);
}

static void static_done(srv_job *j)
{
    static_job *sj = (static_job *)j;
    srv_assets *as = sj->as;
    if (sj->rc < 0) {
        as->state = SRV_ASSETS_FAILED;
        snprintf(as->why, sizeof as->why, "%.200s", sj->err);
        srv_log("render assets unavailable (%s); viewers get server frames only", sj->err);
        static_free(sj);
        return;
    }
    memcpy(as->items, sj->made.items, sizeof as->items);
    as->n = as->nstatic = sj->made.n;
    sj->made.n = 0; /* moved */
    as->state = SRV_ASSETS_READY;
    srv_log("render assets: %d files for the viewer's own renderer (made in %.0f ms off the loop)", as->n, sj->ms);
    static_free(sj);
}

static void static_cancelled(srv_job *j, const char *why)
{
    static_job *sj = (static_job *)j;
    sj->as->state = SRV_ASSETS_FAILED;
    snprintf(sj->as->why, sizeof sj->as->why, "not made (%s)", why ? why : "cancelled");
    static_free(sj);
}

void srv_assets_start(srv_assets *as, struct srv_jobs *js)
{
    memset(as, 0, sizeof *as);
    as->jobs = js;
    static_job *sj = calloc(1, sizeof *sj);
    if (!sj) {
        as->state = SRV_ASSETS_FAILED;
        snprintf(as->why, sizeof as->why, "out of memory");
        srv_log("render assets unavailable (out of memory); viewers get server frames only");
        return;
    }
    sj->as = as;
    as->state = SRV_ASSETS_PREPARING;
    srv_job_init(&sj->job, SRV_LANE_CPU, static_work, static_done, static_cancelled, NULL);
    srv_jobs_submit(js, &sj->job);
}

void srv_assets_free(srv_assets *as)
{
    for (int i = 0; i < as->n; i++) free(as->items[i].data);
    for (int i = 0; i < SRV_ASSET_SUBJECTS; i++) subject_entry_free(&as->subj[i]);
    memset(as, 0, sizeof *as);
}

const srv_asset *srv_assets_find(srv_assets *as, const char *path, size_t len)
{
    for (int i = 0; i < as->n; i++)
        if (strlen(as->items[i].path) == len && !memcmp(as->items[i].path, path, len)) return &as->items[i];
    for (int i = 0; i < SRV_ASSET_SUBJECTS; i++) {
        const srv_asset *a = &as->subj[i].asset;
        if (a->data && strlen(a->path) == len && !memcmp(a->path, path, len)) return a;
    }
    return NULL;
}

/* ---- a subject's asset ---- */

/* Hn, H0, Cm at W×H and every basis' Δb, Δs at Bw×Bh as f16, with the
 * header the page needs (sizes, names, radius, epsilon, scale limit, and
 * the map means the renderer fills the back of the head with, computed
 * here as it computes them). On a job thread: s is immutable while the
 * job's reference holds it. */
static int make_subject(const rig_subject *s, srv_asset *x, char *err, size_t errlen)
{
    size_t n = (size_t)s->width * s->height, nb = (size_t)s->basis_width * s->basis_height;
    double sh = 0, sc = 0, sd = 0;
    for (size_t i = 0; i < n; i++) {
        sh += s->neutral[i];
        sd += s->detail[i];
        if (s->melanin) sc += s->melanin[i];
    }
    char meta[4096];
    int k = snprintf(meta, sizeof meta,
                     "{\"name\":\"%s\",\"width\":%d,\"height\":%d,\"basis_width\":%d,\"basis_height\":%d,"
                     "\"radius\":%.9g,\"epsilon\":%.9g,\"scale_max\":%.9g,\"global_scale_max\":%.9g,"
                     "\"hn_mean\":%.9g,\"h0_mean\":%.9g,\"cm_mean\":%.9g,\"melanin\":%s,\"bases\":[",
                     s->name, s->width, s->height, s->basis_width, s->basis_height, (double)s->radius,
                     (double)s->epsilon, (double)s->scale_max, (double)RIG_GLOBAL_SCALE_MAX,
                     (double)(float)(sh / (double)n), (double)(float)(sd / (double)n),
                     (double)(float)(sc / (double)n), s->melanin ? "true" : "false");
    for (int b = 0; b < s->nbases && k < (int)sizeof meta - 64; b++)
        k += snprintf(meta + k, sizeof meta - (size_t)k, "%s\"%s\"", b ? "," : "", s->basis_names[b]);
    snprintf(meta + k, sizeof meta - (size_t)k, "]}");
    carr a[3 + 2 * RIG_MAX_BASES];
    char names[2 * RIG_MAX_BASES][RIG_NAME_MAX + 8];
    int na = 0;
    a[na++] = (carr){ "hn", "f16", s->neutral, n, 1 };
    a[na++] = (carr){ "h0", "f16", s->detail, n, 1 };
    if (s->melanin) a[na++] = (carr){ "cm", "f16", s->melanin, n, 1 };
    for (int b = 0; b < s->nbases; b++) {
        snprintf(names[2 * b], sizeof names[0], "db_%s", s->basis_names[b]);
        snprintf(names[2 * b + 1], sizeof names[0], "ds_%s", s->basis_names[b]);
        a[na++] = (carr){ names[2 * b], "f16", s->dbias[b], nb, 1 };
        a[na++] = (carr){ names[2 * b + 1], "f16", s->dscale[b], nb, 1 };
    }
    uint8_t *data;
    size_t len;
    if (container(meta, a, na, &data, &len, err, errlen) < 0) return -1;
    asset_set(x, "subject.bin", "application/octet-stream", data, len);
    return 0;
}

typedef struct subject_job {
    srv_job job;
    srv_assets *as;
    srv_subject *ss; /* the reference taken for the job */
    const rig_subject *s;
    srv_asset made;
    int rc;
    char err[256];
} subject_job;

static void subject_work(srv_job *j, srv_worker *w)
{
    (void)w;
    subject_job *sj = (subject_job *)j;
    sj->rc = make_subject(sj->s, &sj->made, sj->err, sizeof sj->err);
}

static void unbuild(srv_assets *as, srv_subject *ss)
{
    for (int i = 0; i < as->nbuilding; i++)
        if (as->building[i] == ss) {
            as->building[i] = as->building[--as->nbuilding];
            return;
        }
}

static void subject_done(srv_job *j)
{
    subject_job *sj = (subject_job *)j;
    srv_assets *as = sj->as;
    unbuild(as, sj->ss);
    if (sj->rc < 0) {
        /* Not cached: the next manifest asks again (out of memory). */
        srv_log("render assets: subject %s: %s", sj->s->name, sj->err);
        srv_subject_release(sj->ss);
        free(sj);
        return;
    }
    int lru = 0;
    for (int i = 0; i < SRV_ASSET_SUBJECTS; i++) {
        srv_asset_subject *e = &as->subj[i];
        if (!e->ref) { lru = i; break; }
        if (e->used < as->subj[lru].used) lru = i;
    }
    srv_asset_subject *e = &as->subj[lru];
    subject_entry_free(e);
    e->ref = sj->ss; /* the job's reference is the cache's now */
    e->used = ++as->clock;
    e->asset = sj->made;
    free(sj);
}

static void subject_cancelled(srv_job *j, const char *why)
{
    (void)why;
    subject_job *sj = (subject_job *)j;
    unbuild(sj->as, sj->ss);
    srv_subject_release(sj->ss);
    free(sj);
}

/* ss's cached asset, or NULL with *retry set once its job is queued (or
 * already is), or NULL with err. */
static const srv_asset *subject_asset(srv_assets *as, srv_subject *ss, int *retry, char *err, size_t errlen)
{
    for (int i = 0; i < SRV_ASSET_SUBJECTS; i++) {
        srv_asset_subject *e = &as->subj[i];
        if (e->ref == ss) {
            e->used = ++as->clock;
            return &e->asset;
        }
    }
    *retry = 1;
    for (int i = 0; i < as->nbuilding; i++)
        if (as->building[i] == ss) return NULL;
    if (as->nbuilding >= SRV_ASSET_SUBJECTS) return NULL; /* asked again once one is done */
    subject_job *sj = calloc(1, sizeof *sj);
    if (!sj) {
        *retry = 0;
        snprintf(err, errlen, "out of memory");
        return NULL;
    }
    sj->as = as;
    sj->ss = ss;
    sj->s = ss->s;
    ss->refs++;
    as->building[as->nbuilding++] = ss;
    srv_job_init(&sj->job, SRV_LANE_CPU, subject_work, subject_done, subject_cancelled, NULL);
    srv_jobs_submit(as->jobs, &sj->job);
    return NULL;
}

char *srv_assets_manifest(srv_assets *as, srv_subject *ss, size_t *len, int *retry, char *err, size_t errlen)
{
    *retry = 0;
    if (as->state == SRV_ASSETS_PREPARING) {
        *retry = 1;
        snprintf(err, errlen, "the render assets are being prepared");
        return NULL;
    }
    if (as->state != SRV_ASSETS_READY) {
        snprintf(err, errlen, "render assets unavailable: %s", as->why);
        return NULL;
    }
    const srv_asset *sa = ss ? subject_asset(as, ss, retry, err, errlen) : NULL;
    if (ss && !sa) {
        if (*retry) snprintf(err, errlen, "subject %s's render asset is being prepared", ss->s->name);
        return NULL;
    }
    size_t cap = 1024 + (size_t)as->n * 400;
    char *m = malloc(cap);
    if (!m) return snprintf(err, errlen, "out of memory"), NULL;
    int k = snprintf(m, cap, "{\"version\":1,\"subject\":");
    if (sa)
        k += snprintf(m + k, cap - (size_t)k, "{\"name\":\"%s\",\"url\":\"%s\",\"bytes\":%zu}", ss->s->name, sa->path,
                      sa->len);
    else
        k += snprintf(m + k, cap - (size_t)k, "null");
    k += snprintf(m + k, cap - (size_t)k, ",\"files\":{");
    for (int i = 0; i < as->nstatic; i++)
        k += snprintf(m + k, cap - (size_t)k, "%s\"%s\":{\"url\":\"%s\",\"bytes\":%zu}", i ? "," : "",
                      as->items[i].name, as->items[i].path, as->items[i].len);
    k += snprintf(m + k, cap - (size_t)k, "}}\n");
    *len = (size_t)k;
    return m;
}
