/* Internal helpers shared by the rig's source files; not part of rig.h. */
#ifndef BLUSH_RIG_INTERNAL_H
#define BLUSH_RIG_INTERNAL_H

#include "rig.h"

#include <openexr.h>

/* ---- OpenEXR ---- */

enum { RIG__ATTR_INT, RIG__ATTR_FLOAT, RIG__ATTR_STRING };

typedef struct rig__exr_attr {
    const char *name;
    int type;
    int ival;
    float fval;
    const char *sval;
} rig__exr_attr;

typedef struct rig__exr_part {
    const char *name;                   /* part name; NULL for a plain single-part file */
    int width, height;                  /* data window (0,0)-(w-1,h-1) */
    int display_width, display_height;  /* 0: the data window */
    const rig_exr_channel *ch;
    int nch;
    const rig__exr_attr *attrs;
    int nattrs;
    int half;
    /* Called after each chunk of scanlines with the part's fraction written
     * (0..1), on the writing thread; NULL for none. */
    void (*progress)(void *ctx, double fraction);
    void *progress_ctx;
} rig__exr_part;

/* Writes parts to `path` (atomically: temporary + fsync + rename) or, when
 * path is NULL, to a malloc'd buffer. */
int rig__exr_write_parts(const char *path, const rig__exr_part *parts, int nparts,
                         uint8_t **mem, size_t *memlen, rig_error *err);

typedef struct rig__exr_file {
    char lasterr[512]; /* first: the library's error callback writes here */
    exr_context_t ctx;
    const char *path;  /* the file, or a label for an in-memory file */
    const uint8_t *mem;
    size_t memlen;
} rig__exr_file;

int rig__exr_open(const char *path, rig__exr_file *f, rig_error *err);
/* The same over bytes in memory (not copied; they must outlive f). */
int rig__exr_open_mem(const uint8_t *data, size_t len, const char *label, rig__exr_file *f, rig_error *err);
void rig__exr_close(rig__exr_file *f);
int rig__exr_find_part(rig__exr_file *f, const char *name);
int rig__exr_part_size(rig__exr_file *f, int part, int *w, int *h, rig_error *err);
/* partlabel names the part in messages (e.g. "part \"basis\""), may be NULL. */
int rig__exr_read_part(rig__exr_file *f, int part, const char *partlabel,
                       const rig_channel_req *req, int n, rig_map *out, rig_error *err);

/* Checks every value finite and (when lo < hi) within [lo, hi]; names the
 * first bad pixel. */
int rig__check_values(const float *v, int w, int h, float lo, float hi,
                      const char *what, rig_error *err);


/* Bilinear sample setup shared by evaluation paths: for output index x of
 * n outputs over a texture of m texels, texel-centre aligned and clamped. */
static inline void rig__bilinear_coord(int x, int n, int m, int *i0, int *i1, float *t)
{
    float u = ((float)x + 0.5f) * (float)m / (float)n - 0.5f;
    if (u <= 0.0f) { *i0 = *i1 = 0; *t = 0.0f; return; }
    if (u >= (float)(m - 1)) { *i0 = *i1 = m - 1; *t = 0.0f; return; }
    int i = (int)u;
    *i0 = i;
    *i1 = i + 1;
    *t = u - (float)i;
}


/* Large buffers (maps, FFT planes): 2 MiB aligned and advised for
 * transparent huge pages. Free with free(). */
#ifdef __cplusplus
extern "C" {
#endif
void *rig__alloc_big(size_t bytes);
#ifdef __cplusplus
}
#endif

#endif
