/* The defaults, options, help and docs table generated from SRV_LIMITS_MAP
 * (srv_limits.h). */
#include "srv_limits.h"

#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define SRV_LIMIT_DEF_INT(f, d) l->f = (d);
#define SRV_LIMIT_DEF_U32(f, d) l->f = (d);
#define SRV_LIMIT_DEF_SIZE(f, d) l->f = (d);
#define SRV_LIMIT_DEF_FIXED(f, d)
#define SRV_LIMIT_DEF_(n, f, t, d, lo, hi, help, why) SRV_LIMIT_DEF_##t(f, d)

void srv_limits_default(srv_limits *l)
{
    memset(l, 0, sizeof *l);
    SRV_LIMITS_MAP(SRV_LIMIT_DEF_)
}

#define SRV_LIMIT_OFF_INT(f) offsetof(srv_limits, f)
#define SRV_LIMIT_OFF_U32(f) offsetof(srv_limits, f)
#define SRV_LIMIT_OFF_SIZE(f) offsetof(srv_limits, f)
#define SRV_LIMIT_OFF_FIXED(f) 0
#define SRV_LIMIT_ROW_(n, f, t, d, lo, hi, help, why) \
    { n, help, why, SRV_LIMIT_OFF_##t(f), SRV_LIMIT_##t, (double)(d), lo, hi },

const srv_limit_option srv_limit_options[] = { SRV_LIMITS_MAP(SRV_LIMIT_ROW_) };
const int srv_limit_noptions = (int)(sizeof srv_limit_options / sizeof srv_limit_options[0]);

int srv_limits_set(srv_limits *l, const char *name, const char *value)
{
    for (int i = 0; i < srv_limit_noptions; i++) {
        const srv_limit_option *o = &srv_limit_options[i];
        if (o->kind == SRV_LIMIT_FIXED || strcmp(o->name, name) != 0) continue;
        if (!value || !*value) return SRV_EUSAGE;
        char *end;
        errno = 0;
        double v = strtod(value, &end);
        if (errno || *end || !isfinite(v) || v != floor(v) || v < o->lo || v > o->hi) return SRV_EUSAGE;
        char *p = (char *)l + o->offset;
        switch (o->kind) {
        case SRV_LIMIT_INT: *(int *)p = (int)v; break;
        case SRV_LIMIT_U32: *(uint32_t *)p = (uint32_t)v; break;
        default: *(size_t *)p = (size_t)v; break;
        }
        return 0;
    }
    return SRV_ENOTFOUND;
}

/* Appends to buf like snprintf at buf + *n, counting past the end so the
 * caller learns the length it needs. */
static void cat(char *buf, size_t len, size_t *n, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));
static void cat(char *buf, size_t len, size_t *n, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    int k = vsnprintf(*n < len ? buf + *n : NULL, *n < len ? len - *n : 0, fmt, ap);
    va_end(ap);
    if (k > 0) *n += (size_t)k;
}

size_t srv_limits_help(char *buf, size_t len)
{
    size_t n = 0;
    if (len) buf[0] = 0;
    for (int i = 0; i < srv_limit_noptions; i++) {
        const srv_limit_option *o = &srv_limit_options[i];
        if (o->kind == SRV_LIMIT_FIXED) continue;
        cat(buf, len, &n, "  --%-20s %s (%.0f)\n", o->name, o->help, o->def);
    }
    return n;
}

size_t srv_limits_markdown(char *buf, size_t len)
{
    size_t n = 0;
    if (len) buf[0] = 0;
    cat(buf, len, &n, "| limit | default | range | what | why |\n| --- | --- | --- | --- | --- |\n");
    for (int i = 0; i < srv_limit_noptions; i++) {
        const srv_limit_option *o = &srv_limit_options[i];
        if (o->kind == SRV_LIMIT_FIXED)
            cat(buf, len, &n, "| %s | %.0f | fixed | %s | %s |\n", o->name, o->def, o->help, o->reason);
        else
            cat(buf, len, &n, "| `--%s` | %.0f | %.0f to %.0f | %s | %s |\n", o->name, o->def, o->lo, o->hi,
                o->help, o->reason);
    }
    return n;
}
