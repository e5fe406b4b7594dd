/* The face module's one way of returning detail: a message in the caller's
 * buffer, the code as the return value. */
#include <stdarg.h>
#include <stdio.h>

#include "face_internal.h"

int face__err(char *err, size_t errlen, int code, const char *fmt, ...)
{
    if (err && errlen) {
        va_list ap;
        va_start(ap, fmt);
        vsnprintf(err, errlen, fmt, ap);
        va_end(ap);
    }
    return code;
}
