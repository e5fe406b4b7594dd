/* The face mesh loader (data/face/ict_face.gltf), its CPU blend reference and
 * a UV-space rasteriser.
 *
 * Geometry comes from assimp's C API; what assimp does not give back is read
 * from the glTF JSON (json-c) and the .bin buffers directly:
 *   - TEXCOORD_0: assimp flips v to OpenGL's bottom-left origin; reading the
 *     accessor keeps glTF's top-left origin without a double flip.
 *   - _ICT_VERTEX: assimp drops custom attributes.
 *   - POSITION is read raw as well and compared bit for bit with assimp's, which
 *     proves that assimp kept the file's vertex order (landmarks index it).
 *   - nodes[0].extras (landmarks, ARKit map) and the target names.
 * Every count, index and value is checked before use; errors name the file
 * and the JSON field. */
#include "face_internal.h"

#include <assimp/cimport.h>
#include <assimp/mesh.h>
#include <assimp/scene.h>
#include <errno.h>
#include <json-c/json.h>
#include <limits.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* The glTF JSON of the ICT mesh is 66 kB; 64 MiB refuses a runaway file
 * before it is read into memory. */
#define MESH_JSON_MAX ((long)64 << 20)
/* Buffers: the largest ICT buffer is 1.35 MB; 512 MiB bounds a corrupt
 * byteLength before allocation. */
#define MESH_BUFFER_MAX ((uint64_t)512 << 20)
#define MESH_MAX_BUFFERS 64
/* Stored normals are unit length to float precision; 1e-3 allows a file
 * written with half-precision-like rounding but catches garbage. */
#define MESH_NORMAL_TOL 1e-3f

#define GLTF_FLOAT 5126
#define GLTF_USHORT 5123
#define GLTF_UINT 5125
#define GLTF_UBYTE 5121


/* ------------------------------------------------------------------ */
/* Loader context                                                      */

typedef struct loader {
    const char *path;  /* the .gltf */
    char dir[4096];    /* its folder, with trailing '/' (or empty) */
    char *err;
    size_t errlen;
    json_object *root;
    int nbuffers;
    uint8_t *buf[MESH_MAX_BUFFERS];
    uint64_t buflen[MESH_MAX_BUFFERS];
} loader;

#define LERR(L, code, ...) face__err((L)->err, (L)->errlen, (code), __VA_ARGS__)

/* Member `key` of `obj` with JSON type `type`; field names the path for the
 * error. optional: a missing member returns NULL without an error. */
static json_object *jget(loader *L, json_object *obj, const char *field, const char *key,
                         json_type type, int optional, int *rc)
{
    json_object *v = NULL;
    if (!obj || !json_object_object_get_ex(obj, key, &v)) {
        if (!optional) *rc = LERR(L, RIG_EFORMAT, "%s: missing field %s.%s", L->path, field, key);
        return NULL;
    }
    if (!json_object_is_type(v, type)) {
        *rc = LERR(L, RIG_EFORMAT, "%s: field %s.%s has the wrong JSON type (%s, expected %s)", L->path,
                   field, key, json_type_to_name(json_object_get_type(v)), json_type_to_name(type));
        return NULL;
    }
    return v;
}

/* A non-negative integer member below `limit`. */
static int jget_uint(loader *L, json_object *obj, const char *field, const char *key, uint64_t limit,
                     int optional, uint64_t dflt, uint64_t *out)
{
    int rc = 0;
    json_object *v = NULL;
    *out = dflt;
    if (!json_object_object_get_ex(obj, key, &v)) {
        if (optional) return 0;
        return LERR(L, RIG_EFORMAT, "%s: missing field %s.%s", L->path, field, key);
    }
    if (!json_object_is_type(v, json_type_int))
        return LERR(L, RIG_EFORMAT, "%s: field %s.%s is not an integer", L->path, field, key);
    int64_t x = json_object_get_int64(v);
    if (x < 0 || (uint64_t)x >= limit)
        return LERR(L, RIG_ERANGE, "%s: field %s.%s = %lld is out of range [0, %llu)", L->path, field,
                    key, (long long)x, (unsigned long long)limit);
    *out = (uint64_t)x;
    return rc;
}

static int read_whole_file(loader *L, const char *path, uint64_t max, uint8_t **out, uint64_t *len)
{
    *out = NULL;
    *len = 0;
    FILE *f = fopen(path, "rb");
    if (!f) return LERR(L, RIG_EIO, "%s: cannot open: %s", path, strerror(errno));
    int rc = 0;
    long n = -1;
    if (fseek(f, 0, SEEK_END) == 0) n = ftell(f);
    if (n < 0 || fseek(f, 0, SEEK_SET) != 0) {
        rc = LERR(L, RIG_EIO, "%s: cannot determine the size: %s", path, strerror(errno));
        goto fail_close;
    }
    if ((uint64_t)n > max) {
        rc = LERR(L, RIG_ERANGE, "%s: %ld bytes is larger than the limit %llu", path, n,
                  (unsigned long long)max);
        goto fail_close;
    }
    uint8_t *b = malloc((size_t)n + 1);
    if (!b) {
        rc = LERR(L, RIG_ENOMEM, "%s: out of memory for %ld bytes", path, n);
        goto fail_close;
    }
    if (n > 0 && fread(b, 1, (size_t)n, f) != (size_t)n) {
        rc = LERR(L, RIG_EIO, "%s: short read", path);
        free(b);
        goto fail_close;
    }
    b[n] = 0;
    *out = b;
    *len = (uint64_t)n;
fail_close:
    fclose(f);
    return rc;
}

static int parse_json(loader *L)
{
    uint8_t *text = NULL;
    uint64_t len = 0;
    int rc = read_whole_file(L, L->path, (uint64_t)MESH_JSON_MAX, &text, &len);
    if (rc < 0) return rc;
    json_tokener *tok = json_tokener_new();
    if (!tok) {
        free(text);
        return LERR(L, RIG_ENOMEM, "%s: out of memory", L->path);
    }
    L->root = json_tokener_parse_ex(tok, (const char *)text, (int)len);
    enum json_tokener_error je = json_tokener_get_error(tok);
    if (!L->root || je != json_tokener_success) {
        rc = LERR(L, RIG_EFORMAT, "%s: invalid JSON at byte %zu: %s", L->path,
                  json_tokener_get_parse_end(tok), json_tokener_error_desc(je == json_tokener_success
                                                                               ? json_tokener_continue
                                                                               : je));
        if (L->root) json_object_put(L->root);
        L->root = NULL;
    } else if (json_tokener_get_parse_end(tok) < len) {
        /* Trailing bytes after the document: tolerate whitespace only. */
        for (size_t i = json_tokener_get_parse_end(tok); i < len; i++)
            if (text[i] != ' ' && text[i] != '\n' && text[i] != '\r' && text[i] != '\t') {
                rc = LERR(L, RIG_EFORMAT, "%s: trailing data after the JSON document at byte %zu",
                          L->path, i);
                json_object_put(L->root);
                L->root = NULL;
                break;
            }
    }
    if (L->root && !json_object_is_type(L->root, json_type_object)) {
        rc = LERR(L, RIG_EFORMAT, "%s: the JSON document is not an object", L->path);
        json_object_put(L->root);
        L->root = NULL;
    }
    json_tokener_free(tok);
    free(text);
    return rc;
}

static int load_buffer(loader *L, int b)
{
    int rc = 0;
    if (L->buf[b]) return 0;
    json_object *buffers = jget(L, L->root, "gltf", "buffers", json_type_array, 0, &rc);
    if (!buffers) return rc;
    char field[64];
    snprintf(field, sizeof field, "buffers[%d]", b);
    json_object *jb = json_object_array_get_idx(buffers, (size_t)b);
    if (!jb || !json_object_is_type(jb, json_type_object))
        return LERR(L, RIG_EFORMAT, "%s: %s is not an object", L->path, field);
    json_object *uri = jget(L, jb, field, "uri", json_type_string, 0, &rc);
    if (!uri) return rc;
    uint64_t declared;
    if ((rc = jget_uint(L, jb, field, "byteLength", MESH_BUFFER_MAX + 1, 0, 0, &declared)) < 0) return rc;
    const char *u = json_object_get_string(uri);
    /* Only plain relative file names: no data: URIs, no escapes, no paths
     * that leave the model's folder. */
    if (!*u || strncmp(u, "data:", 5) == 0 || strchr(u, '%') || strstr(u, "..") || u[0] == '/')
        return LERR(L, RIG_EUNSUPPORTED, "%s: %s.uri \"%s\" is not a plain relative file name", L->path,
                    field, u);
    char path[4096 + 256];
    if ((size_t)snprintf(path, sizeof path, "%s%s", L->dir, u) >= sizeof path)
        return LERR(L, RIG_EINVAL, "%s: %s.uri is too long", L->path, field);
    uint8_t *data;
    uint64_t len;
    if ((rc = read_whole_file(L, path, MESH_BUFFER_MAX, &data, &len)) < 0) return rc;
    if (len < declared) {
        free(data);
        return LERR(L, RIG_EFORMAT, "%s: %s is %llu bytes, %s.byteLength says %llu", L->path, path,
                    (unsigned long long)len, field, (unsigned long long)declared);
    }
    L->buf[b] = data;
    L->buflen[b] = declared;
    return 0;
}

static int comp_size(int ct)
{
    switch (ct) {
    case GLTF_FLOAT: case GLTF_UINT: return 4;
    case GLTF_USHORT: return 2;
    case GLTF_UBYTE: return 1;
    default: return 0;
    }
}

static int type_ncomp(const char *t)
{
    if (!strcmp(t, "SCALAR")) return 1;
    if (!strcmp(t, "VEC2")) return 2;
    if (!strcmp(t, "VEC3")) return 3;
    if (!strcmp(t, "VEC4")) return 4;
    return 0;
}

/* Reads a dense (non-sparse) accessor into out (count*ncomp values, as
 * float for FLOAT accessors, as uint32 for integer ones). The caller names
 * the expected component type, element type and count. */
static int read_accessor(loader *L, int64_t index, int want_ct, int want_ncomp, uint32_t want_count,
                         const char *what, void *out)
{
    int rc = 0;
    char field[64];
    snprintf(field, sizeof field, "accessors[%lld]", (long long)index);
    json_object *accs = jget(L, L->root, "gltf", "accessors", json_type_array, 0, &rc);
    if (!accs) return rc;
    if (index < 0 || (size_t)index >= json_object_array_length(accs))
        return LERR(L, RIG_ERANGE, "%s: %s: accessor %lld does not exist (%zu accessors)", L->path, what,
                    (long long)index, json_object_array_length(accs));
    json_object *a = json_object_array_get_idx(accs, (size_t)index);
    if (!json_object_is_type(a, json_type_object))
        return LERR(L, RIG_EFORMAT, "%s: %s is not an object", L->path, field);
    uint64_t ct, count, bvi, aoff;
    if ((rc = jget_uint(L, a, field, "componentType", 1u << 16, 0, 0, &ct)) < 0) return rc;
    if ((rc = jget_uint(L, a, field, "count", FACE_MESH_MAX_TRIANGLES * 3ull + 1, 0, 0, &count)) < 0) return rc;
    json_object *type = jget(L, a, field, "type", json_type_string, 0, &rc);
    if (!type) return rc;
    if ((int)ct != want_ct || type_ncomp(json_object_get_string(type)) != want_ncomp)
        return LERR(L, RIG_EFORMAT, "%s: %s (%s) has componentType %llu type %s, expected %d with %d components",
                    L->path, field, what, (unsigned long long)ct, json_object_get_string(type), want_ct,
                    want_ncomp);
    if (count != want_count)
        return LERR(L, RIG_EFORMAT, "%s: %s.count (%s) is %llu, expected %u", L->path, field, what,
                    (unsigned long long)count, want_count);
    if (json_object_object_get_ex(a, "sparse", NULL))
        return LERR(L, RIG_EUNSUPPORTED, "%s: %s (%s) is sparse where a dense accessor is expected",
                    L->path, field, what);
    if ((rc = jget_uint(L, a, field, "bufferView", 1u << 20, 0, 0, &bvi)) < 0) return rc;
    if ((rc = jget_uint(L, a, field, "byteOffset", MESH_BUFFER_MAX, 1, 0, &aoff)) < 0) return rc;

    json_object *bvs = jget(L, L->root, "gltf", "bufferViews", json_type_array, 0, &rc);
    if (!bvs) return rc;
    char bfield[64];
    snprintf(bfield, sizeof bfield, "bufferViews[%llu]", (unsigned long long)bvi);
    if (bvi >= json_object_array_length(bvs))
        return LERR(L, RIG_ERANGE, "%s: %s.bufferView = %llu does not exist", L->path, field,
                    (unsigned long long)bvi);
    json_object *bv = json_object_array_get_idx(bvs, (size_t)bvi);
    if (!json_object_is_type(bv, json_type_object))
        return LERR(L, RIG_EFORMAT, "%s: %s is not an object", L->path, bfield);
    uint64_t buffer, boff, blen, stride;
    if ((rc = jget_uint(L, bv, bfield, "buffer", MESH_MAX_BUFFERS, 0, 0, &buffer)) < 0) return rc;
    if ((rc = jget_uint(L, bv, bfield, "byteOffset", MESH_BUFFER_MAX, 1, 0, &boff)) < 0) return rc;
    if ((rc = jget_uint(L, bv, bfield, "byteLength", MESH_BUFFER_MAX + 1, 0, 0, &blen)) < 0) return rc;
    if ((rc = jget_uint(L, bv, bfield, "byteStride", 253, 1, 0, &stride)) < 0) return rc;
    if ((rc = load_buffer(L, (int)buffer)) < 0) return rc;

    uint64_t esize = (uint64_t)comp_size((int)ct) * (uint64_t)want_ncomp;
    if (stride == 0) stride = esize;
    if (stride < esize)
        return LERR(L, RIG_EFORMAT, "%s: %s.byteStride %llu is smaller than an element (%llu)", L->path,
                    bfield, (unsigned long long)stride, (unsigned long long)esize);
    if (boff + blen > L->buflen[buffer])
        return LERR(L, RIG_ERANGE, "%s: %s runs past the end of buffer %llu", L->path, bfield,
                    (unsigned long long)buffer);
    if (count > 0 && aoff + (count - 1) * stride + esize > blen)
        return LERR(L, RIG_ERANGE, "%s: %s (%s) runs past the end of %s", L->path, field, what, bfield);
    const uint8_t *base = L->buf[buffer] + boff + aoff;
    for (uint64_t i = 0; i < count; i++) {
        const uint8_t *e = base + i * stride;
        for (int c = 0; c < want_ncomp; c++) {
            size_t o = (size_t)(i * (uint64_t)want_ncomp + (uint64_t)c);
            if (ct == GLTF_FLOAT) {
                float v;
                memcpy(&v, e + 4 * c, 4);
                ((float *)out)[o] = v;
            } else if (ct == GLTF_UINT) {
                uint32_t v;
                memcpy(&v, e + 4 * c, 4);
                ((uint32_t *)out)[o] = v;
            } else if (ct == GLTF_USHORT) {
                uint16_t v;
                memcpy(&v, e + 2 * c, 2);
                ((uint32_t *)out)[o] = v;
            } else {
                ((uint32_t *)out)[o] = e[c];
            }
        }
    }
    return 0;
}

/* ------------------------------------------------------------------ */
/* Freeing                                                             */

void face_mesh_free(face_mesh *m)
{
    if (!m) return;
    for (int p = 0; p < FACE_MESH_PRIMS; p++) {
        face_mesh_prim *pr = &m->prim[p];
        free(pr->positions);
        free(pr->normals);
        free(pr->uvs);
        free(pr->indices);
        free(pr->ict_vertex);
        if (pr->shapes)
            for (int t = 0; t < m->nshapes; t++) {
                free(pr->shapes[t].index);
                free(pr->shapes[t].delta);
            }
        free(pr->shapes);
    }
    free(m->shape_names);
    free(m);
}

int face_mesh_find_shape(const face_mesh *m, const char *name)
{
    if (!m || !name) return RIG_EINVAL;
    for (int t = 0; t < m->nshapes; t++)
        if (!strcmp(m->shape_names[t], name)) return t;
    return RIG_ENOTFOUND;
}

const char *face_mesh_default_path(void)
{
    static _Thread_local char buf[4096];
    snprintf(buf, sizeof buf, "%s/face/ict_face.gltf", rig_data_dir()); /* env, install, source tree */
    return buf;
}

/* ------------------------------------------------------------------ */
/* Loading                                                             */

static int copy_name(loader *L, char *dst, const char *src, const char *field)
{
    size_t n = strlen(src);
    if (n == 0 || n >= FACE_MESH_NAME_MAX)
        return LERR(L, RIG_EFORMAT, "%s: %s \"%.80s\" is empty or longer than %d bytes", L->path, field, src,
                    FACE_MESH_NAME_MAX - 1);
    memcpy(dst, src, n + 1);
    return 0;
}

static int load_names(loader *L, face_mesh *m, json_object *mesh0)
{
    int rc = 0;
    json_object *extras = jget(L, mesh0, "meshes[0]", "extras", json_type_object, 0, &rc);
    if (!extras) return rc;
    json_object *names = jget(L, extras, "meshes[0].extras", "targetNames", json_type_array, 0, &rc);
    if (!names) return rc;
    size_t n = json_object_array_length(names);
    if (n == 0 || n > FACE_MESH_MAX_SHAPES)
        return LERR(L, RIG_ERANGE, "%s: meshes[0].extras.targetNames has %zu names (1 to %d allowed)",
                    L->path, n, FACE_MESH_MAX_SHAPES);
    m->shape_names = calloc(n, sizeof *m->shape_names);
    if (!m->shape_names) return LERR(L, RIG_ENOMEM, "%s: out of memory", L->path);
    m->nshapes = (int)n;
    for (size_t t = 0; t < n; t++) {
        json_object *s = json_object_array_get_idx(names, t);
        char field[64];
        snprintf(field, sizeof field, "meshes[0].extras.targetNames[%zu]", t);
        if (!json_object_is_type(s, json_type_string))
            return LERR(L, RIG_EFORMAT, "%s: %s is not a string", L->path, field);
        if ((rc = copy_name(L, m->shape_names[t], json_object_get_string(s), field)) < 0) return rc;
        for (size_t u = 0; u < t; u++)
            if (!strcmp(m->shape_names[u], m->shape_names[t]))
                return LERR(L, RIG_EFORMAT, "%s: %s \"%s\" is a duplicate of targetNames[%zu]", L->path,
                            field, m->shape_names[t], u);
    }
    return 0;
}

static int load_node_extras(loader *L, face_mesh *m)
{
    int rc = 0;
    json_object *nodes = jget(L, L->root, "gltf", "nodes", json_type_array, 0, &rc);
    if (!nodes) return rc;
    json_object *node = json_object_array_get_idx(nodes, 0);
    if (!node || !json_object_is_type(node, json_type_object))
        return LERR(L, RIG_EFORMAT, "%s: nodes[0] is missing or not an object", L->path);
    json_object *ex = jget(L, node, "nodes[0]", "extras", json_type_object, 0, &rc);
    if (!ex) return rc;
    const char *F = "nodes[0].extras";

    json_object *lm = jget(L, ex, F, "ict_landmarks_multipie68", json_type_array, 0, &rc);
    if (!lm) return rc;
    size_t n = json_object_array_length(lm);
    if (n != FACE_MESH_LANDMARKS)
        return LERR(L, RIG_EFORMAT, "%s: %s.ict_landmarks_multipie68 has %zu entries, expected %d", L->path, F,
                    n, FACE_MESH_LANDMARKS);
    for (size_t i = 0; i < n; i++) {
        json_object *v = json_object_array_get_idx(lm, i);
        int64_t x = json_object_is_type(v, json_type_int) ? json_object_get_int64(v) : -1;
        if (x < 0 || (uint64_t)x >= m->prim[FACE_MESH_FACE].nverts)
            return LERR(L, RIG_ERANGE,
                        "%s: %s.ict_landmarks_multipie68[%zu] = %s is not a vertex index of the face "
                        "primitive (0..%u)",
                        L->path, F, i, json_object_to_json_string(v), m->prim[FACE_MESH_FACE].nverts - 1);
        m->landmarks[i] = (uint32_t)x;
    }
    m->nlandmarks = (int)n;

    json_object *nf = jget(L, ex, F, "ict_narrow_face_area_vertices", json_type_array, 0, &rc);
    if (!nf) return rc;
    json_object *a = json_object_array_get_idx(nf, 0), *b = json_object_array_get_idx(nf, 1);
    int64_t x0 = (json_object_array_length(nf) == 2 && json_object_is_type(a, json_type_int))
                     ? json_object_get_int64(a) : -1;
    int64_t x1 = (json_object_array_length(nf) == 2 && json_object_is_type(b, json_type_int))
                     ? json_object_get_int64(b) : -1;
    if (x0 < 0 || x1 < x0 || (uint64_t)x1 >= m->prim[FACE_MESH_FACE].nverts)
        return LERR(L, RIG_ERANGE, "%s: %s.ict_narrow_face_area_vertices must be [first, last] within the "
                    "face primitive's %u vertices", L->path, F, m->prim[FACE_MESH_FACE].nverts);
    m->narrow_face_first = (uint32_t)x0;
    m->narrow_face_last = (uint32_t)x1;

    json_object *ak = jget(L, ex, F, "arkit52", json_type_object, 0, &rc);
    if (!ak) return rc;
    json_object_object_foreach(ak, key, val)
    {
        if (m->narkit >= FACE_MESH_ARKIT_MAX)
            return LERR(L, RIG_ERANGE, "%s: %s.arkit52 has more than %d entries", L->path, F,
                        FACE_MESH_ARKIT_MAX);
        face_mesh_arkit *e = &m->arkit[m->narkit];
        char field[160];
        snprintf(field, sizeof field, "%s.arkit52.%.60s", F, key);
        if ((rc = copy_name(L, e->name, key, field)) < 0) return rc;
        if (!json_object_is_type(val, json_type_array))
            return LERR(L, RIG_EFORMAT, "%s: %s is not an array", L->path, field);
        size_t k = json_object_array_length(val);
        if (k > FACE_MESH_ARKIT_SHAPES_MAX)
            return LERR(L, RIG_ERANGE, "%s: %s lists %zu shapes (at most %d)", L->path, field, k,
                        FACE_MESH_ARKIT_SHAPES_MAX);
        for (size_t i = 0; i < k; i++) {
            json_object *s = json_object_array_get_idx(val, i);
            int t = json_object_is_type(s, json_type_string)
                        ? face_mesh_find_shape(m, json_object_get_string(s)) : RIG_EFORMAT;
            if (t < 0)
                return LERR(L, RIG_EFORMAT, "%s: %s[%zu] = %s is not one of the target names", L->path,
                            field, i, json_object_to_json_string(s));
            e->shape[e->nshapes++] = t;
        }
        m->narkit++;
    }
    return 0;
}

static int all_finite(const float *v, size_t n, size_t *bad)
{
    for (size_t i = 0; i < n; i++)
        if (!isfinite(v[i])) {
            *bad = i;
            return 0;
        }
    return 1;
}

/* One primitive: JSON attributes + raw POSITION/TEXCOORD_0/_ICT_VERTEX,
 * assimp's positions (checked equal), normals, faces and anim meshes. */
static int load_prim_into(loader *L, face_mesh_prim *pr, const char *field, const char *want, int nshapes,
                          char (*shape_names)[FACE_MESH_NAME_MAX], uint32_t *nict, json_object *jprim,
                          const struct aiMesh *am)
{
    int rc = 0;
    json_object *ex = jget(L, jprim, field, "extras", json_type_object, want ? 1 : 0, &rc);
    json_object *region = ex ? jget(L, ex, field, "region", json_type_string, want ? 1 : 0, &rc) : NULL;
    if (rc < 0) return rc;
    if (want && region && strcmp(json_object_get_string(region), want))
        return LERR(L, RIG_EFORMAT, "%s: %s.extras.region is \"%s\", expected \"%s\"", L->path, field,
                    json_object_get_string(region), want);
    if (!want && strlen(json_object_get_string(region)) >= sizeof pr->region)
        return LERR(L, RIG_EFORMAT, "%s: %s.extras.region is longer than %zu bytes", L->path, field,
                    sizeof pr->region - 1);
    snprintf(pr->region, sizeof pr->region, "%s", want ? want : json_object_get_string(region));

    uint64_t mode;
    if ((rc = jget_uint(L, jprim, field, "mode", 8, 1, 4, &mode)) < 0) return rc;
    if (mode != 4)
        return LERR(L, RIG_EUNSUPPORTED, "%s: %s.mode is %llu; only triangle lists (4) are supported",
                    L->path, field, (unsigned long long)mode);
    json_object *attrs = jget(L, jprim, field, "attributes", json_type_object, 0, &rc);
    if (!attrs) return rc;
    char afield[96];
    snprintf(afield, sizeof afield, "%s.attributes", field);
    uint64_t a_pos, a_uv, a_ict;
    if ((rc = jget_uint(L, attrs, afield, "POSITION", 1u << 20, 0, 0, &a_pos)) < 0) return rc;
    if ((rc = jget_uint(L, attrs, afield, "TEXCOORD_0", 1u << 20, 0, 0, &a_uv)) < 0) return rc;
    if ((rc = jget_uint(L, attrs, afield, "_ICT_VERTEX", 1u << 20, 0, 0, &a_ict)) < 0) return rc;

    /* Counts from assimp, bounded before allocating. */
    if (am->mNumVertices == 0 || am->mNumVertices > FACE_MESH_MAX_VERTICES)
        return LERR(L, RIG_ERANGE, "%s: %s has %u vertices (1 to %u allowed)", L->path, field,
                    am->mNumVertices, FACE_MESH_MAX_VERTICES);
    if (am->mNumFaces == 0 || am->mNumFaces > FACE_MESH_MAX_TRIANGLES)
        return LERR(L, RIG_ERANGE, "%s: %s has %u triangles (1 to %u allowed)", L->path, field, am->mNumFaces,
                    FACE_MESH_MAX_TRIANGLES);
    if (!am->mVertices || !am->mNormals || !am->mFaces)
        return LERR(L, RIG_EFORMAT, "%s: %s lacks positions, normals or faces", L->path, field);
    uint32_t nv = am->mNumVertices, nt = am->mNumFaces;
    pr->nverts = nv;
    pr->ntris = nt;
    pr->positions = malloc(sizeof(float) * 3 * nv);
    pr->normals = malloc(sizeof(float) * 3 * nv);
    pr->uvs = malloc(sizeof(float) * 2 * nv);
    pr->indices = malloc(sizeof(uint32_t) * 3 * nt);
    pr->ict_vertex = malloc(sizeof(uint32_t) * nv);
    pr->shapes = calloc((size_t)nshapes, sizeof *pr->shapes);
    float *raw = malloc(sizeof(float) * 3 * nv);
    if (!pr->positions || !pr->normals || !pr->uvs || !pr->indices || !pr->ict_vertex || !pr->shapes || !raw) {
        free(raw);
        return LERR(L, RIG_ENOMEM, "%s: out of memory for %s", L->path, field);
    }

    for (uint32_t i = 0; i < nv; i++) {
        pr->positions[3 * i + 0] = (float)am->mVertices[i].x;
        pr->positions[3 * i + 1] = (float)am->mVertices[i].y;
        pr->positions[3 * i + 2] = (float)am->mVertices[i].z;
        pr->normals[3 * i + 0] = (float)am->mNormals[i].x;
        pr->normals[3 * i + 1] = (float)am->mNormals[i].y;
        pr->normals[3 * i + 2] = (float)am->mNormals[i].z;
    }
    size_t bad;
    if (!all_finite(pr->positions, 3 * (size_t)nv, &bad)) {
        rc = LERR(L, RIG_ERANGE, "%s: %s POSITION of vertex %zu is not finite", L->path, field, bad / 3);
        goto out;
    }
    if (!all_finite(pr->normals, 3 * (size_t)nv, &bad)) {
        rc = LERR(L, RIG_ERANGE, "%s: %s NORMAL of vertex %zu is not finite", L->path, field, bad / 3);
        goto out;
    }
    for (uint32_t i = 0; i < nv; i++) {
        const float *n = pr->normals + 3 * i;
        float len = sqrtf(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
        if (fabsf(len - 1.0f) > MESH_NORMAL_TOL) {
            rc = LERR(L, RIG_ERANGE, "%s: %s NORMAL of vertex %u has length %g, expected 1", L->path, field, i,
                      (double)len);
            goto out;
        }
    }

    /* Vertex order: assimp must give the accessor's order exactly. */
    if ((rc = read_accessor(L, (int64_t)a_pos, GLTF_FLOAT, 3, nv, "POSITION", raw)) < 0) goto out;
    if (memcmp(raw, pr->positions, sizeof(float) * 3 * nv) != 0) {
        rc = LERR(L, RIG_EFORMAT, "%s: %s: assimp's vertex positions differ from accessor %llu (POSITION); "
                  "the vertex order is not the file's", L->path, field, (unsigned long long)a_pos);
        goto out;
    }
    if ((rc = read_accessor(L, (int64_t)a_uv, GLTF_FLOAT, 2, nv, "TEXCOORD_0", pr->uvs)) < 0) goto out;
    for (uint32_t i = 0; i < 2 * nv; i++)
        if (!isfinite(pr->uvs[i]) || pr->uvs[i] < 0.0f || pr->uvs[i] > 1.0f) {
            rc = LERR(L, RIG_ERANGE, "%s: %s TEXCOORD_0 of vertex %u is %g, outside the [0,1] tile", L->path,
                      field, i / 2, (double)pr->uvs[i]);
            goto out;
        }
    if ((rc = read_accessor(L, (int64_t)a_ict, GLTF_FLOAT, 1, nv, "_ICT_VERTEX", raw)) < 0) goto out;
    for (uint32_t i = 0; i < nv; i++) {
        float v = raw[i];
        if (!(v >= 0.0f && v < (float)FACE_MESH_MAX_VERTICES) || v != floorf(v)) {
            rc = LERR(L, RIG_ERANGE, "%s: %s _ICT_VERTEX of vertex %u is %g, not an index below %u", L->path,
                      field, i, (double)v, FACE_MESH_MAX_VERTICES);
            goto out;
        }
        pr->ict_vertex[i] = (uint32_t)v;
        if (pr->ict_vertex[i] + 1 > *nict) *nict = pr->ict_vertex[i] + 1;
    }

    for (uint32_t f = 0; f < nt; f++) {
        const struct aiFace *fc = &am->mFaces[f];
        if (fc->mNumIndices != 3 || !fc->mIndices) {
            rc = LERR(L, RIG_EFORMAT, "%s: %s face %u has %u indices, expected 3", L->path, field, f,
                      fc->mNumIndices);
            goto out;
        }
        for (int k = 0; k < 3; k++) {
            if (fc->mIndices[k] >= nv) {
                rc = LERR(L, RIG_ERANGE, "%s: %s face %u index %u is past the %u vertices", L->path, field, f,
                          fc->mIndices[k], nv);
                goto out;
            }
            pr->indices[3 * f + k] = fc->mIndices[k];
        }
    }

    /* Blend shapes: absolute anim-mesh positions minus the base. */
    if ((int)am->mNumAnimMeshes != nshapes) {
        rc = LERR(L, RIG_EFORMAT, "%s: %s has %u morph targets, meshes[0].extras.targetNames has %d", L->path,
                  field, am->mNumAnimMeshes, nshapes);
        goto out;
    }
    float *d = raw; /* reuse: nv*3 */
    for (int t = 0; t < nshapes; t++) {
        const struct aiAnimMesh *an = am->mAnimMeshes[t];
        if (!an || an->mNumVertices != nv || !an->mVertices) {
            rc = LERR(L, RIG_EFORMAT, "%s: %s.targets[%d] (%s) has no positions for the %u vertices", L->path,
                      field, t, shape_names[t], nv);
            goto out;
        }
        if (an->mName.length && strcmp(an->mName.data, shape_names[t])) {
            rc = LERR(L, RIG_EFORMAT, "%s: %s.targets[%d] is named \"%s\" by the importer, \"%s\" by "
                      "targetNames", L->path, field, t, an->mName.data, shape_names[t]);
            goto out;
        }
        uint32_t cnt = 0;
        for (uint32_t i = 0; i < nv; i++) {
            d[3 * i + 0] = (float)an->mVertices[i].x - pr->positions[3 * i + 0];
            d[3 * i + 1] = (float)an->mVertices[i].y - pr->positions[3 * i + 1];
            d[3 * i + 2] = (float)an->mVertices[i].z - pr->positions[3 * i + 2];
            if (!isfinite(d[3 * i]) || !isfinite(d[3 * i + 1]) || !isfinite(d[3 * i + 2])) {
                rc = LERR(L, RIG_ERANGE, "%s: %s.targets[%d] (%s) delta of vertex %u is not finite", L->path,
                          field, t, shape_names[t], i);
                goto out;
            }
            if (d[3 * i] != 0.0f || d[3 * i + 1] != 0.0f || d[3 * i + 2] != 0.0f) cnt++;
        }
        face_mesh_sparse *sp = &pr->shapes[t];
        sp->index = malloc(sizeof(uint32_t) * (cnt ? cnt : 1));
        sp->delta = malloc(sizeof(float) * 3 * (cnt ? cnt : 1));
        if (!sp->index || !sp->delta) {
            rc = LERR(L, RIG_ENOMEM, "%s: out of memory for %s.targets[%d]", L->path, field, t);
            goto out;
        }
        uint32_t k = 0;
        for (uint32_t i = 0; i < nv; i++) {
            const float *v = d + 3 * i;
            if (v[0] == 0.0f && v[1] == 0.0f && v[2] == 0.0f) continue;
            sp->index[k] = i;
            memcpy(sp->delta + 3 * k, v, sizeof(float) * 3);
            float len = sqrtf(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
            if (len > sp->max_abs) sp->max_abs = len;
            k++;
        }
        sp->count = cnt;
    }
out:
    free(raw);
    return rc;
}

static int load_prim(loader *L, face_mesh *m, int p, json_object *jprim, const struct aiMesh *am)
{
    char field[64];
    snprintf(field, sizeof field, "meshes[0].primitives[%d]", p);
    return load_prim_into(L, &m->prim[p], field, p == FACE_MESH_FACE ? "face" : "head_neck", m->nshapes,
                          m->shape_names, &m->nict, jprim, am);
}

/* The loader of one glTF file: where errors go and the folder its buffer
 * files are relative to. */
static int loader_init(loader *L, const char *gltf_path, char *err, size_t errlen)
{
    memset(L, 0, sizeof *L);
    L->path = gltf_path;
    L->err = err;
    L->errlen = errlen;
    const char *slash = strrchr(gltf_path, '/');
    if (slash) {
        size_t n = (size_t)(slash - gltf_path) + 1;
        if (n >= sizeof L->dir) return LERR(L, RIG_EINVAL, "%s: path too long", gltf_path);
        memcpy(L->dir, gltf_path, n);
        L->dir[n] = 0;
    }
    return 0;
}

int face_mesh_load(const char *gltf_path, face_mesh **out, char *err, size_t errlen)
{
    if (out) *out = NULL;
    if (err && errlen) err[0] = 0;
    if (!gltf_path || !out) return face__err(err, errlen, RIG_EINVAL, "face_mesh_load: NULL argument");
    loader L;
    int rc = loader_init(&L, gltf_path, err, errlen);
    if (rc < 0) return rc;
    const struct aiScene *scene = NULL;
    face_mesh *m = calloc(1, sizeof *m);
    if (!m) return LERR(&L, RIG_ENOMEM, "%s: out of memory", gltf_path);

    /* The JSON first: it gives the clearest errors for a broken file. */
    if ((rc = parse_json(&L)) < 0) goto fail;
    json_object *meshes = jget(&L, L.root, "gltf", "meshes", json_type_array, 0, &rc);
    if (!meshes) goto fail;
    json_object *mesh0 = json_object_array_get_idx(meshes, 0);
    if (!mesh0 || !json_object_is_type(mesh0, json_type_object)) {
        rc = LERR(&L, RIG_EFORMAT, "%s: meshes[0] is missing or not an object", gltf_path);
        goto fail;
    }
    json_object *prims = jget(&L, mesh0, "meshes[0]", "primitives", json_type_array, 0, &rc);
    if (!prims) goto fail;
    if (json_object_array_length(prims) != FACE_MESH_PRIMS) {
        rc = LERR(&L, RIG_EFORMAT, "%s: meshes[0].primitives has %zu entries, expected %d (face, head_neck)",
                  gltf_path, json_object_array_length(prims), FACE_MESH_PRIMS);
        goto fail;
    }
    if ((rc = load_names(&L, m, mesh0)) < 0) goto fail;

    scene = aiImportFile(gltf_path, 0);
    if (!scene) {
        rc = LERR(&L, RIG_EFORMAT, "%s: assimp cannot import it: %s", gltf_path, aiGetErrorString());
        goto fail;
    }
    if (scene->mNumMeshes != FACE_MESH_PRIMS || !scene->mMeshes) {
        rc = LERR(&L, RIG_EFORMAT, "%s: assimp found %u meshes, expected %d (one per primitive)", gltf_path,
                  scene->mNumMeshes, FACE_MESH_PRIMS);
        goto fail;
    }
    for (int p = 0; p < FACE_MESH_PRIMS; p++) {
        json_object *jp = json_object_array_get_idx(prims, (size_t)p);
        if (!json_object_is_type(jp, json_type_object)) {
            rc = LERR(&L, RIG_EFORMAT, "%s: meshes[0].primitives[%d] is not an object", gltf_path, p);
            goto fail;
        }
        if ((rc = load_prim(&L, m, p, jp, scene->mMeshes[p])) < 0) goto fail;
    }
    if ((rc = load_node_extras(&L, m)) < 0) goto fail;

    for (int k = 0; k < 3; k++) {
        m->bbox_min[k] = INFINITY;
        m->bbox_max[k] = -INFINITY;
    }
    for (int p = 0; p < FACE_MESH_PRIMS; p++)
        for (uint32_t i = 0; i < m->prim[p].nverts; i++)
            for (int k = 0; k < 3; k++) {
                float v = m->prim[p].positions[3 * i + k];
                if (v < m->bbox_min[k]) m->bbox_min[k] = v;
                if (v > m->bbox_max[k]) m->bbox_max[k] = v;
            }

    aiReleaseImport(scene);
    json_object_put(L.root);
    for (int b = 0; b < MESH_MAX_BUFFERS; b++) free(L.buf[b]);
    *out = m;
    return 0;

fail:
    if (scene) aiReleaseImport(scene);
    if (L.root) json_object_put(L.root);
    for (int b = 0; b < MESH_MAX_BUFFERS; b++) free(L.buf[b]);
    face_mesh_free(m);
    return rc < 0 ? rc : RIG_EFORMAT;
}

/* ------------------------------------------------------------------ */
/* Eyes and mouth (ict_eyes_mouth.gltf)                                 */

static const struct {
    const char *prefix;
    face_part_kind kind;
} PART_KINDS[] = {
    { "mouth_socket", FACE_PART_MOUTH_SOCKET }, { "eye_socket", FACE_PART_EYE_SOCKET }, { "gums", FACE_PART_GUMS },
    { "palate_floor", FACE_PART_PALATE },       { "tongue", FACE_PART_TONGUE },          { "teeth", FACE_PART_TEETH },
    { "eyeball", FACE_PART_EYEBALL },           { "iris", FACE_PART_IRIS },
};

static int jget_vec(loader *L, json_object *obj, const char *field, const char *key, int n, float *out)
{
    int rc = 0;
    json_object *a = jget(L, obj, field, key, json_type_array, 0, &rc);
    if (!a) return rc;
    if ((int)json_object_array_length(a) != n)
        return LERR(L, RIG_EFORMAT, "%s: %s.%s has %zu numbers, expected %d", L->path, field, key,
                    json_object_array_length(a), n);
    for (int i = 0; i < n; i++) {
        json_object *v = json_object_array_get_idx(a, (size_t)i);
        if (!json_object_is_type(v, json_type_double) && !json_object_is_type(v, json_type_int))
            return LERR(L, RIG_EFORMAT, "%s: %s.%s[%d] is not a number", L->path, field, key, i);
        out[i] = (float)json_object_get_double(v);
        if (!isfinite(out[i])) return LERR(L, RIG_ERANGE, "%s: %s.%s[%d] is not finite", L->path, field, key, i);
    }
    return 0;
}

/* The eyeball extras the shader needs: centre, unit gaze axis and the
 * iris/pupil half-angles, each checked for a plausible range. */
static int load_eye(loader *L, json_object *jprim, const char *field, face_part_eye *e)
{
    int rc = 0;
    json_object *ex = jget(L, jprim, field, "extras", json_type_object, 0, &rc);
    if (!ex) return rc;
    char f[96];
    snprintf(f, sizeof f, "%s.extras", field);
    if ((rc = jget_vec(L, ex, f, "eye_centre", 3, e->centre)) < 0) return rc;
    if ((rc = jget_vec(L, ex, f, "gaze_axis", 3, e->gaze)) < 0) return rc;
    json_object *v = jget(L, ex, f, "iris_angle_deg", json_type_double, 0, &rc);
    if (!v) return rc;
    e->iris_angle_deg = (float)json_object_get_double(v);
    v = jget(L, ex, f, "pupil_angle_deg", json_type_double, 0, &rc);
    if (!v) return rc;
    e->pupil_angle_deg = (float)json_object_get_double(v);
    float gl = sqrtf(e->gaze[0] * e->gaze[0] + e->gaze[1] * e->gaze[1] + e->gaze[2] * e->gaze[2]);
    if (fabsf(gl - 1.0f) > 1e-3f)
        return LERR(L, RIG_ERANGE, "%s: %s.gaze_axis has length %g, expected 1", L->path, f, (double)gl);
    /* The pupil lies inside the iris, both inside a hemisphere. */
    if (!(e->pupil_angle_deg > 0.0f && e->pupil_angle_deg < e->iris_angle_deg && e->iris_angle_deg < 90.0f))
        return LERR(L, RIG_ERANGE, "%s: %s: pupil_angle_deg %g / iris_angle_deg %g must satisfy 0 < pupil < iris < 90",
                    L->path, f, (double)e->pupil_angle_deg, (double)e->iris_angle_deg);
    return 0;
}

void face_parts_free(face_parts *pt)
{
    if (!pt) return;
    for (int p = 0; p < pt->nprims; p++) {
        face_mesh_prim *pr = &pt->prim[p];
        free(pr->positions);
        free(pr->normals);
        free(pr->uvs);
        free(pr->indices);
        free(pr->ict_vertex);
        if (pr->shapes)
            for (int t = 0; t < pt->nshapes; t++) {
                free(pr->shapes[t].index);
                free(pr->shapes[t].delta);
            }
        free(pr->shapes);
    }
    free(pt);
}

const char *face_parts_path_beside(const char *skin_gltf)
{
    static _Thread_local char buf[4096];
    const char *slash = skin_gltf ? strrchr(skin_gltf, '/') : NULL;
    int n = slash ? (int)(slash - skin_gltf) + 1 : 0;
    snprintf(buf, sizeof buf, "%.*s%s", n, skin_gltf ? skin_gltf : "", "ict_eyes_mouth.gltf");
    return buf;
}

int face_parts_load(const char *gltf_path, const face_mesh *skin, face_parts **out, char *err, size_t errlen)
{
    if (out) *out = NULL;
    if (err && errlen) err[0] = 0;
    if (!gltf_path || !skin || !out) return face__err(err, errlen, RIG_EINVAL, "face_parts_load: NULL argument");
    loader L;
    int rc = loader_init(&L, gltf_path, err, errlen);
    if (rc < 0) return rc;
    const struct aiScene *scene = NULL;
    face_mesh names; /* only its shape names are used */
    memset(&names, 0, sizeof names);
    face_parts *pt = calloc(1, sizeof *pt);
    if (!pt) return LERR(&L, RIG_ENOMEM, "%s: out of memory", gltf_path);
    if ((rc = parse_json(&L)) < 0) goto fail;
    json_object *meshes = jget(&L, L.root, "gltf", "meshes", json_type_array, 0, &rc);
    if (!meshes) goto fail;
    json_object *mesh0 = json_object_array_get_idx(meshes, 0);
    if (!mesh0 || !json_object_is_type(mesh0, json_type_object)) {
        rc = LERR(&L, RIG_EFORMAT, "%s: meshes[0] is missing or not an object", gltf_path);
        goto fail;
    }
    json_object *prims = jget(&L, mesh0, "meshes[0]", "primitives", json_type_array, 0, &rc);
    if (!prims) goto fail;
    size_t np = json_object_array_length(prims);
    if (np == 0 || np > FACE_PARTS_MAX) {
        rc = LERR(&L, RIG_ERANGE, "%s: meshes[0].primitives has %zu entries (1 to %d allowed)", gltf_path, np,
                  FACE_PARTS_MAX);
        goto fail;
    }
    if ((rc = load_names(&L, &names, mesh0)) < 0) goto fail;
    /* One weight vector drives both files: the same names in the same order. */
    if (names.nshapes != skin->nshapes) {
        rc = LERR(&L, RIG_EFORMAT, "%s: %d target names, the skin has %d", gltf_path, names.nshapes, skin->nshapes);
        goto fail;
    }
    for (int t = 0; t < names.nshapes; t++)
        if (strcmp(names.shape_names[t], skin->shape_names[t])) {
            rc = LERR(&L, RIG_EFORMAT, "%s: meshes[0].extras.targetNames[%d] is \"%s\", the skin's is \"%s\"",
                      gltf_path, t, names.shape_names[t], skin->shape_names[t]);
            goto fail;
        }
    pt->nshapes = names.nshapes;
    scene = aiImportFile(gltf_path, 0);
    if (!scene) {
        rc = LERR(&L, RIG_EFORMAT, "%s: assimp cannot import it: %s", gltf_path, aiGetErrorString());
        goto fail;
    }
    if (scene->mNumMeshes != np || !scene->mMeshes) {
        rc = LERR(&L, RIG_EFORMAT, "%s: assimp found %u meshes, expected %zu (one per primitive)", gltf_path,
                  scene->mNumMeshes, np);
        goto fail;
    }
    for (size_t p = 0; p < np; p++) {
        json_object *jp = json_object_array_get_idx(prims, p);
        char field[64];
        snprintf(field, sizeof field, "meshes[0].primitives[%zu]", p);
        if (!json_object_is_type(jp, json_type_object)) {
            rc = LERR(&L, RIG_EFORMAT, "%s: %s is not an object", gltf_path, field);
            goto fail;
        }
        uint32_t nict = 0;
        pt->nprims = (int)p + 1; /* so a failure frees what this prim allocated */
        if ((rc = load_prim_into(&L, &pt->prim[p], field, NULL, pt->nshapes, names.shape_names, &nict, jp,
                                 scene->mMeshes[p])) < 0)
            goto fail;
        pt->kind[p] = 0;
        for (size_t k = 0; k < sizeof PART_KINDS / sizeof PART_KINDS[0]; k++)
            if (!strncmp(pt->prim[p].region, PART_KINDS[k].prefix, strlen(PART_KINDS[k].prefix)))
                pt->kind[p] = PART_KINDS[k].kind;
        if (!pt->kind[p]) {
            rc = LERR(&L, RIG_EFORMAT, "%s: %s.extras.region \"%s\" is not a known part", gltf_path, field,
                      pt->prim[p].region);
            goto fail;
        }
        if (pt->kind[p] == FACE_PART_EYEBALL && (rc = load_eye(&L, jp, field, &pt->eye[p])) < 0) goto fail;
    }
    aiReleaseImport(scene);
    json_object_put(L.root);
    for (int b = 0; b < MESH_MAX_BUFFERS; b++) free(L.buf[b]);
    free(names.shape_names);
    *out = pt;
    return 0;
fail:
    if (scene) aiReleaseImport(scene);
    if (L.root) json_object_put(L.root);
    for (int b = 0; b < MESH_MAX_BUFFERS; b++) free(L.buf[b]);
    free(names.shape_names);
    face_parts_free(pt);
    return rc < 0 ? rc : RIG_EFORMAT;
}

/* ------------------------------------------------------------------ */
/* CPU blend                                                           */

int face_mesh_blend_cpu(const face_mesh *m, const float *weights, int nweights,
                       float *const pos[FACE_MESH_PRIMS], float *const nrm[FACE_MESH_PRIMS],
                       char *err, size_t errlen)
{
    if (!m || !pos || (nweights > 0 && !weights))
        return face__err(err, errlen, RIG_EINVAL, "face_mesh_blend_cpu: NULL argument");
    if (nweights != m->nshapes)
        return face__err(err, errlen, RIG_EINVAL, "face_mesh_blend_cpu: %d weights for %d shapes", nweights,
                      m->nshapes);
    for (int t = 0; t < nweights; t++)
        if (!isfinite(weights[t]))
            return face__err(err, errlen, RIG_ERANGE, "face_mesh_blend_cpu: weight of shape %d (%s) is not finite",
                          t, m->shape_names[t]);
    for (int p = 0; p < FACE_MESH_PRIMS; p++)
        if (!pos[p]) return face__err(err, errlen, RIG_EINVAL, "face_mesh_blend_cpu: pos[%d] is NULL", p);

    for (int p = 0; p < FACE_MESH_PRIMS; p++) {
        const face_mesh_prim *pr = &m->prim[p];
        float *P = pos[p];
        memcpy(P, pr->positions, sizeof(float) * 3 * pr->nverts);
        /* Only non-zero weights cost anything, and an all-zero state leaves
         * the base untouched bit for bit. */
        for (int t = 0; t < m->nshapes; t++) {
            float w = weights[t];
            if (w == 0.0f) continue;
            const face_mesh_sparse *sp = &pr->shapes[t];
            for (uint32_t k = 0; k < sp->count; k++) {
                float *v = P + 3 * sp->index[k];
                const float *dd = sp->delta + 3 * k;
                v[0] += w * dd[0];
                v[1] += w * dd[1];
                v[2] += w * dd[2];
            }
        }
    }
    if (!nrm) return 0;

    /* Area-weighted normals (unnormalised cross products summed), welded by
     * ICT vertex so seams and the face/head_neck boundary stay smooth. */
    float *acc = calloc((size_t)m->nict * 3, sizeof(float));
    if (!acc) return face__err(err, errlen, RIG_ENOMEM, "face_mesh_blend_cpu: out of memory");
    for (int p = 0; p < FACE_MESH_PRIMS; p++) {
        const face_mesh_prim *pr = &m->prim[p];
        const float *P = pos[p];
        for (uint32_t f = 0; f < pr->ntris; f++) {
            const uint32_t *ix = pr->indices + 3 * f;
            const float *a = P + 3 * ix[0], *b = P + 3 * ix[1], *c = P + 3 * ix[2];
            float e1[3] = { b[0] - a[0], b[1] - a[1], b[2] - a[2] };
            float e2[3] = { c[0] - a[0], c[1] - a[1], c[2] - a[2] };
            float n[3] = { e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2],
                           e1[0] * e2[1] - e1[1] * e2[0] };
            for (int k = 0; k < 3; k++) {
                float *o = acc + 3 * (size_t)pr->ict_vertex[ix[k]];
                o[0] += n[0];
                o[1] += n[1];
                o[2] += n[2];
            }
        }
    }
    for (int p = 0; p < FACE_MESH_PRIMS; p++) {
        if (!nrm[p]) continue;
        const face_mesh_prim *pr = &m->prim[p];
        for (uint32_t i = 0; i < pr->nverts; i++) {
            const float *s = acc + 3 * (size_t)pr->ict_vertex[i];
            float len = sqrtf(s[0] * s[0] + s[1] * s[1] + s[2] * s[2]);
            float *o = nrm[p] + 3 * i;
            if (len > 0.0f && isfinite(len)) {
                o[0] = s[0] / len;
                o[1] = s[1] / len;
                o[2] = s[2] / len;
            } else {
                /* A vertex in no triangle (or fully collapsed): keep the
                 * stored normal rather than produce NaN. */
                memcpy(o, pr->normals + 3 * i, sizeof(float) * 3);
            }
        }
    }
    free(acc);
    return 0;
}

/* ------------------------------------------------------------------ */
/* UV rasteriser                                                       */

int face_mesh_rasterize_uv(const face_mesh *m, int prim, int W, int H, float *pos3, float *normal3,
                          uint8_t *mask)
{
    if (!m || prim < 0 || prim >= FACE_MESH_PRIMS) return RIG_EINVAL;
    size_t bytes;
    if (rig_size_check(W, H, 3, sizeof(float), &bytes) < 0) return RIG_ERANGE;
    size_t n = (size_t)W * (size_t)H;
    if (pos3) memset(pos3, 0, sizeof(float) * 3 * n);
    if (normal3) memset(normal3, 0, sizeof(float) * 3 * n);
    uint8_t *cover = mask;
    uint8_t *own = NULL;
    if (!cover) {
        own = calloc(n, 1);
        if (!own) return RIG_ENOMEM;
        cover = own;
    } else {
        memset(cover, 0, n);
    }
    const face_mesh_prim *pr = &m->prim[prim];
    for (uint32_t f = 0; f < pr->ntris; f++) {
        const uint32_t *ix = pr->indices + 3 * f;
        /* Texel (x, y) has its centre at u = (x + 0.5)/W: in these pixel
         * coordinates the centre is the integer point (x, y). */
        face__tri t;
        for (int k = 0; k < 3; k++) {
            t.X[k] = (double)pr->uvs[2 * ix[k]] * W - 0.5;
            t.Y[k] = (double)pr->uvs[2 * ix[k] + 1] * H - 0.5;
        }
        if (!face__tri_setup(&t, W, H)) continue; /* degenerate in UV: covers nothing */
        for (int y = t.y0; y <= t.y1; y++)
            for (int x = t.x0; x <= t.x1; x++) {
                double b0, b1;
                /* Inclusive on edges: a texel centre on a shared edge is
                 * written by both triangles with the same interpolated value. */
                if (!face__tri_at(&t, x, y, 1e-9, &b0, &b1)) continue;
                double b2 = 1.0 - b0 - b1;
                size_t o = (size_t)y * (size_t)W + (size_t)x;
                cover[o] = 1;
                if (pos3)
                    for (int k = 0; k < 3; k++)
                        pos3[3 * o + k] = (float)(b0 * pr->positions[3 * ix[0] + k] +
                                                  b1 * pr->positions[3 * ix[1] + k] +
                                                  b2 * pr->positions[3 * ix[2] + k]);
                if (normal3) {
                    double nn[3], len = 0;
                    for (int k = 0; k < 3; k++) {
                        nn[k] = b0 * pr->normals[3 * ix[0] + k] + b1 * pr->normals[3 * ix[1] + k] +
                                b2 * pr->normals[3 * ix[2] + k];
                        len += nn[k] * nn[k];
                    }
                    len = sqrt(len);
                    for (int k = 0; k < 3; k++) normal3[3 * o + k] = len > 0 ? (float)(nn[k] / len) : 0.0f;
                }
            }
    }
    int count = 0;
    for (size_t i = 0; i < n; i++) count += cover[i];
    free(own);
    return count;
}
