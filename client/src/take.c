/* Live Link Face takes for `blush-client play`: the client's names for the
 * one take parser (take/), its messages carried in a blush_client_error. */
#include <string.h>

#include "blush_client.h"

/* The take's state columns are the rig's bases and global_scale. */
_Static_assert(TAKE_MAX_STATE == BLUSH_CLIENT_MAX_BASES + 1, "take state columns = bases + global_scale");
_Static_assert(TAKE_NAME_MAX == BLUSH_CLIENT_NAME_MAX, "take state names fit a basis name");

/* take.h's codes are rig.h's numbers; the client's differ past RANGE. */
static int client_code(int rc)
{
    switch (rc) {
    case TAKE_EINVAL: return BLUSH_CLIENT_EINVAL;
    case TAKE_ENOMEM: return BLUSH_CLIENT_ENOMEM;
    case TAKE_EIO: return BLUSH_CLIENT_EIO;
    case TAKE_ERANGE: return BLUSH_CLIENT_ERANGE;
    default: return BLUSH_CLIENT_EFORMAT;
    }
}

static int carry(int rc, const char *msg, blush_client_error *err)
{
    return rc < 0 ? blush_client_error_set(err, client_code(rc), "%s", msg) : 0;
}

int blush_client_take_detect(const char *buf, size_t len)
{
    return take_detect(buf, len);
}

void blush_client_take_free(blush_client_take *t)
{
    take_free(t);
}

int blush_client_take_parse(const char *buf, size_t len, const char *name, double fps, blush_client_take **out,
                            blush_client_error *err)
{
    char msg[BLUSH_CLIENT_ERRMSG_MAX];
    return carry(take_parse(buf, len, name, fps, out, msg, sizeof msg), msg, err);
}

int blush_client_take_load(const char *path, double fps, blush_client_take **out, blush_client_error *err)
{
    char msg[BLUSH_CLIENT_ERRMSG_MAX];
    return carry(take_load(path, fps, out, msg, sizeof msg), msg, err);
}
