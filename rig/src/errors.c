#include "rig.h"

#include <stdarg.h>
#include <stdio.h>
#include <string.h>

const char *rig_strerror(int code)
{
    switch (code) {
    case 0: return "success";
#define RIG__ERR_STR(name, c, text) case c: return text;
    RIG_ERRNO_MAP(RIG__ERR_STR)
#undef RIG__ERR_STR
    default: return "unknown error";
    }
}

int rig_error_set(rig_error *err, int code, const char *fmt, ...)
{
    if (err) {
        va_list ap;
        va_start(ap, fmt);
        vsnprintf(err->msg, sizeof err->msg, fmt, ap);
        va_end(ap);
        err->code = code;
    }
    return code;
}

static int name_valid(const char *name, int max, const char *extra, int lower_only)
{
    if (!name) return 0;
    size_t n = strlen(name);
    if (n < 1 || n > (size_t)max) return 0;
    for (size_t i = 0; i < n; i++) {
        unsigned char c = (unsigned char)name[i];
        int ok = (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') ||
                 (!lower_only && c >= 'A' && c <= 'Z') || (c && strchr(extra, c));
        if (!ok) return 0;
    }
    return 1;
}

int rig_basis_name_valid(const char *name)
{
    return name_valid(name, RIG_NAME_MAX - 1, "_", 1);
}

int rig_subject_name_valid(const char *name)
{
    return name_valid(name, RIG_SUBJECT_NAME_MAX - 1, "_.-", 0);
}
