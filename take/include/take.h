/* take.h — Live Link Face takes: the CSV the app records, header
 * `Timecode,BlendShapeCount,EyeBlinkLeft,...` (curve names as arkit.h's
 * with the first letter capitalised), one row per frame, timecode
 * HH:MM:SS:FF[.fff] with frames at `fps`.
 *
 * One parser, one home: the renderer (face/, `blush render --curves`) and
 * the client (`blush-client play`) both read takes through this module, so
 * what a take may hold and how a bad one is named cannot drift apart.
 * Depends on arkit/ alone; no globals.
 *
 * Columns named `state_<basis>` (what the viewer's record button adds: the
 * weights the rig applied) are kept apart in `state`; a reader that knows
 * curves only ignores them. A missing curve column is 0. Values follow the
 * curves' ranges: 0-51 in [0, 1], 52-60 radians within [-pi, pi]. Every
 * refusal names the file (or `name`), the line and the field. */
#ifndef BLUSH_TAKE_H
#define BLUSH_TAKE_H

#include <stddef.h>

#include "arkit.h"

/* Error codes (negative), numerically those of rig.h and blush_client.h
 * for the same conditions. */
#define TAKE_EINVAL (-1)
#define TAKE_ENOMEM (-2)
#define TAKE_EIO (-3)
#define TAKE_EFORMAT (-4)
#define TAKE_ERANGE (-5)

#define TAKE_MAX_ROWS 216000            /* an hour at 60 Hz */
#define TAKE_MAX_STATE 65               /* state_ columns: 64 bases and global_scale */
#define TAKE_NAME_MAX 32                /* a state column's name after state_, with its NUL */
#define TAKE_MAX_BYTES ((size_t)256 << 20) /* a file larger than this is refused */

typedef struct take_data {
    int nrows;
    double *t;                          /* seconds from the first row, non-decreasing */
    float (*curves)[ARKIT_NCURVES];     /* nrows x the 61 curves in Live Link order */
    int nstate;                         /* state_ columns */
    char state_names[TAKE_MAX_STATE][TAKE_NAME_MAX];
    float *state;                       /* nrows x nstate */
} take_data;

/* 1 when buf starts with a take's header ("Timecode,"). */
int take_detect(const char *buf, size_t len);
/* Parses a whole buffer (len bytes, no NUL needed). `name` names the take
 * in messages ("take.csv:4: ..."); NULL means "take". On success *out is
 * a new take (free with take_free) and 0 is returned; on failure *out is
 * NULL, a TAKE_E* code is returned and err holds the message. */
int take_parse(const char *buf, size_t len, const char *name, double fps, take_data **out, char *err, size_t errlen);
/* Reads and parses the file at path (messages name path). */
int take_load(const char *path, double fps, take_data **out, char *err, size_t errlen);
void take_free(take_data *t);

#endif
