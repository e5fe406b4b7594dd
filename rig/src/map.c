#include "rig_internal.h"

#include <stdatomic.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>

int rig_size_check(int width, int height, int channels, size_t elem, size_t *bytes)
{
    if (width < 1 || height < 1 || width > RIG_MAX_SIDE || height > RIG_MAX_SIDE || channels < 1 ||
        channels > 64 || elem == 0)
        return RIG_EINVAL;
    size_t n = (size_t)width * (size_t)height;
    if (n > SIZE_MAX / (size_t)channels) return RIG_EINVAL;
    n *= (size_t)channels;
    if (n > SIZE_MAX / elem) return RIG_EINVAL;
    if (bytes) *bytes = n * elem;
    return 0;
}

int rig_map_alloc(rig_map *m, int width, int height, rig_error *err)
{
    memset(m, 0, sizeof *m);
    size_t bytes;
    if (rig_size_check(width, height, 1, sizeof(float), &bytes) < 0)
        return rig_error_set(err, RIG_EINVAL, "map size %dx%d is outside 1..%d per side", width,
                             height, RIG_MAX_SIDE);
    m->data = malloc(bytes);
    if (!m->data) return rig_error_set(err, RIG_ENOMEM, "out of memory for a %dx%d map", width, height);
    m->width = width;
    m->height = height;
    return 0;
}

void rig_map_free(rig_map *m)
{
    if (!m) return;
    free(m->data);
    m->data = NULL;
    m->width = m->height = 0;
}

/* -1: not yet read from the environment. */
static atomic_int huge_pages = -1;

int rig_huge_pages(void)
{
    int v = atomic_load(&huge_pages);
    if (v < 0) {
        const char *e = getenv("BLUSH_HUGE_PAGES");
        v = !(e && !strcmp(e, "0"));
        atomic_store(&huge_pages, v);
    }
    return v;
}

void rig_set_huge_pages(int on)
{
    atomic_store(&huge_pages, on ? 1 : 0);
}

void *rig__alloc_big(size_t bytes)
{
    /* Below a few megabytes the ordinary allocator is as good. */
    if (bytes < (4u << 20)) return malloc(bytes ? bytes : 1);
    const size_t huge = 2u << 20;
    size_t rounded = (bytes + huge - 1) / huge * huge;
    void *p = NULL;
    if (posix_memalign(&p, huge, rounded) != 0) return NULL;
    /* Transparent huge pages: a 40 MB FFT buffer costs ~20 page faults
     * instead of ~10000, which on this project's VMs is most of the time
     * of a local-statistics pass. Advice only; failure is harmless. */
    madvise(p, rounded, rig_huge_pages() ? MADV_HUGEPAGE : MADV_NOHUGEPAGE);
    return p;
}
