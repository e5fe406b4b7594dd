/* The text of weights, read the same way everywhere: `blush eval/render
 * --set`, `blush-client set` and the numbers of a timeline. Kept with the
 * error helpers in the small `rig_text` library, which the client library
 * links without the rest of the rig (OpenEXR, FFTW). */
#include "rig.h"

#include <errno.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

const char *rig_decimal_parse(const char *s, size_t n, double *out)
{
    if (n == 0) return "is empty";
    if (n > RIG_DECIMAL_MAX) return "is too long for a number";
    /* strtod alone would also take "inf", "nan", hex floats (0x1p-1) and
     * leading blanks, none of which a person means by a weight. */
    int digits = 0;
    for (size_t i = 0; i < n; i++) {
        char ch = s[i];
        if (ch >= '0' && ch <= '9') digits++;
        else if (!(ch == '+' || ch == '-' || ch == '.' || ch == 'e' || ch == 'E')) return "is not a number";
    }
    if (!digits) return "is not a number";
    char buf[RIG_DECIMAL_MAX + 1];
    memcpy(buf, s, n);
    buf[n] = 0;
    char *end = NULL;
    errno = 0;
    double v = strtod(buf, &end);
    if (end != buf + n) return "is not a number";
    if (!isfinite(v) || errno == ERANGE) return "is out of range";
    *out = v;
    return NULL;
}

int rig_weight_parse(const char *text, const char (*given)[RIG_NAME_MAX], int ngiven, char name[RIG_NAME_MAX],
                     float *weight, rig_error *err)
{
    const char *eq = text ? strchr(text, '=') : NULL;
    if (!eq || eq == text) return rig_error_set(err, RIG_EINVAL, "\"%s\" is not NAME=WEIGHT", text ? text : "");
    size_t n = (size_t)(eq - text);
    if (n >= RIG_NAME_MAX)
        return rig_error_set(err, RIG_EINVAL, "\"%s\": basis name is not [a-z0-9_]{1,31}", text);
    memcpy(name, text, n);
    name[n] = 0;
    if (!rig_basis_name_valid(name))
        return rig_error_set(err, RIG_EINVAL, "\"%s\": basis name \"%s\" is not [a-z0-9_]{1,31}", text, name);
    double w = 0;
    const char *why = rig_decimal_parse(eq + 1, strlen(eq + 1), &w);
    if (why) return rig_error_set(err, RIG_EINVAL, "\"%s\": weight \"%s\" %s", text, eq + 1, why);
    if (w < 0.0 || w > 1.0)
        return rig_error_set(err, RIG_ERANGE, "weight of \"%s\" is %s; weights must be finite and in [0, 1]", name,
                             eq + 1);
    for (int i = 0; i < ngiven; i++)
        if (!strcmp(given[i], name)) return rig_error_set(err, RIG_EINVAL, "basis \"%s\" is given twice", name);
    if (ngiven >= RIG_MAX_BASES)
        return rig_error_set(err, RIG_ERANGE, "more than %d weights in one state", RIG_MAX_BASES);
    *weight = (float)w;
    return 0;
}
