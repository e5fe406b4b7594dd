/* Error codes, names of protocol enums, and rig-state helpers: the parts
 * of the client that need no connection. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "blush_client.h"
#include "rig.h"

_Static_assert(BLUSH_CLIENT_NAME_MAX == RIG_NAME_MAX && BLUSH_CLIENT_MAX_BASES == RIG_MAX_BASES,
               "a client state and a rig state hold the same names");

const char *blush_client_strerror(int code)
{
    switch (code) {
    case 0: return "success";
#define BLUSH_CLIENT__ERR_TEXT(name, c, text) case c: return text;
        BLUSH_CLIENT_ERRNO_MAP(BLUSH_CLIENT__ERR_TEXT)
#undef BLUSH_CLIENT__ERR_TEXT
    default: return "unknown error";
    }
}

const char *blush_client_remote_name(int remote)
{
    /* Fixed numbers of PROTOCOL.md "Errors"; they are the wire's, not ours. */
    static const char *const names[] = {
        "NONE", "MALFORMED", "VERSION", "AUTH", "FORBIDDEN", "NOT_FOUND",
        "LIMIT", "INVALID_VALUE", "UNSUPPORTED", "BUSY", "INTERNAL",
    };
    if (remote >= 0 && remote < (int)(sizeof names / sizeof names[0])) return names[remote];
    return "UNKNOWN";
}

int blush_client_error_set(blush_client_error *err, int code, const char *fmt, ...)
{
    if (err) {
        err->code = code;
        err->remote = 0;
        va_list ap;
        va_start(ap, fmt);
        vsnprintf(err->msg, sizeof err->msg, fmt, ap);
        va_end(ap);
    }
    return code;
}

static const char *const content_names[] = { NULL, "hemoglobin", "albedo", "frame", "state" };
static const char *const encoding_names[] = { NULL, "f32", "f16", "u8", "png", "jpeg", "exr" };

int blush_client_content_parse(const char *name)
{
    if (!name) return 0;
    for (int i = 1; i < (int)(sizeof content_names / sizeof content_names[0]); i++)
        if (!strcmp(name, content_names[i])) return i;
    return 0;
}

int blush_client_encoding_parse(const char *name)
{
    if (!name) return 0;
    for (int i = 1; i < (int)(sizeof encoding_names / sizeof encoding_names[0]); i++)
        if (!strcmp(name, encoding_names[i])) return i;
    if (!strcmp(name, "jpg")) return BLUSH_CLIENT_ENC_JPEG;
    return 0;
}

const char *blush_client_content_name(int content)
{
    if (content >= 1 && content <= 3) return content_names[content];
    return NULL;
}

const char *blush_client_encoding_name(int encoding)
{
    if (encoding >= 1 && encoding <= 6) return encoding_names[encoding];
    return NULL;
}

void blush_client_state_init(blush_client_state *st)
{
    memset(st, 0, sizeof *st);
    st->global_scale = 1.0f;
}

static int basis_name_valid(const char *s)
{
    size_t n = strlen(s);
    if (n < 1 || n >= BLUSH_CLIENT_NAME_MAX) return 0;
    for (size_t i = 0; i < n; i++) {
        char ch = s[i];
        if (!((ch >= 'a' && ch <= 'z') || (ch >= '0' && ch <= '9') || ch == '_')) return 0;
    }
    return 1;
}

int blush_client_state_set(blush_client_state *st, const char *name, float weight,
                           blush_client_error *err)
{
    if (!basis_name_valid(name))
        return blush_client_error_set(err, BLUSH_CLIENT_EINVAL,
                                      "basis name \"%s\" is not [a-z0-9_]{1,31}", name);
    if (!isfinite(weight))
        return blush_client_error_set(err, BLUSH_CLIENT_ERANGE, "weight of \"%s\" is not finite",
                                      name);
    for (int i = 0; i < st->n; i++) {
        if (!strcmp(st->names[i], name)) {
            st->weights[i] = weight;
            return 0;
        }
    }
    if (st->n >= BLUSH_CLIENT_MAX_BASES)
        return blush_client_error_set(err, BLUSH_CLIENT_ERANGE, "more than %d bases in one state",
                                      BLUSH_CLIENT_MAX_BASES);
    memcpy(st->names[st->n], name, strlen(name) + 1);
    st->weights[st->n] = weight;
    st->n++;
    return 0;
}

int blush_client_state_parse(blush_client_state *st, const char *text, blush_client_error *err)
{
    /* The one reading of NAME=W (rig.h), so `set` refuses what `blush eval
     * --set` refuses, in the same words: a basis twice, a hex float, a
     * weight outside [0, 1]. */
    char name[RIG_NAME_MAX];
    float w = 0;
    rig_error re = { 0 };
    if (rig_weight_parse(text, (const char(*)[RIG_NAME_MAX])st->names, st->n, name, &w, &re) < 0)
        return blush_client_error_set(err, re.code == RIG_ERANGE ? BLUSH_CLIENT_ERANGE : BLUSH_CLIENT_EINVAL, "%s",
                                      re.msg);
    return blush_client_state_set(st, name, w, err);
}
