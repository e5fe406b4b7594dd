/* Internal to face/: shared helpers of the mesh, expression and ARKit code. */
#ifndef BLUSH_FACE_INTERNAL_H
#define BLUSH_FACE_INTERNAL_H

#include "face.h"

/* Formats err like snprintf and returns code (err may be NULL). */
int face__err(char *err, size_t errlen, int code, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));

#endif
