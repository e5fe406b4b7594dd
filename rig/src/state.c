/* Rig states: parsing, checking against a subject, normalisation. */
#include "rig_internal.h"

#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

void rig_state_init(rig_state *st)
{
    memset(st, 0, sizeof *st);
    st->global_scale = 1.0f;
}

int rig_state_set(rig_state *st, const char *name, float weight, rig_error *err)
{
    if (!rig_basis_name_valid(name))
        return rig_error_set(err, RIG_EINVAL, "basis name \"%s\" is not [a-z0-9_]{1,31}", name ? name : "");
    if (!isfinite(weight) || weight < 0.0f || weight > 1.0f)
        return rig_error_set(err, RIG_ERANGE, "weight of \"%s\" is %g; weights must be finite and in [0, 1]", name, weight);
    for (int i = 0; i < st->n; i++)
        if (!strcmp(st->names[i], name))
            return rig_error_set(err, RIG_EINVAL, "basis \"%s\" is given twice", name);
    if (st->n >= RIG_MAX_BASES)
        return rig_error_set(err, RIG_ERANGE, "more than %d weights in one state", RIG_MAX_BASES);
    snprintf(st->names[st->n], RIG_NAME_MAX, "%s", name);
    st->weights[st->n] = weight;
    st->n++;
    return 0;
}

int rig_state_parse_assignment(rig_state *st, const char *text, rig_error *err)
{
    char name[RIG_NAME_MAX];
    float w = 0;
    int rc = rig_weight_parse(text, (const char(*)[RIG_NAME_MAX])st->names, st->n, name, &w, err);
    if (rc < 0) return rc;
    return rig_state_set(st, name, w, err);
}

int rig_state_resolve(const rig_subject *s, const rig_state *st, rig_resolved *out, rig_error *err)
{
    memset(out, 0, sizeof *out);
    if (st->n < 0 || st->n > RIG_MAX_BASES)
        return rig_error_set(err, RIG_ERANGE, "state has %d weights; at most %d", st->n, RIG_MAX_BASES);
    /* Existence first, then values (PROTOCOL.md's order of checks). */
    for (int i = 0; i < st->n; i++)
        if (rig_basis_name_valid(st->names[i]) && rig_subject_find_basis(s, st->names[i]) < 0) {
            /* Name what there is: the usual cause is a typo. */
            char list[RIG_MAX_BASES * (RIG_NAME_MAX + 2) + 1] = "";
            size_t off = 0;
            for (int j = 0; j < s->nbases; j++)
                off += (size_t)snprintf(list + off, sizeof list - off, "%s%s", j ? ", " : "", s->basis_names[j]);
            return rig_error_set(err, RIG_ENOTFOUND, "subject \"%s\" has no basis \"%s\" (it has: %s)", s->name,
                                 st->names[i], s->nbases ? list : "no bases");
        }
    float g = st->global_scale;
    if (!isfinite(g) || g < 0.0f || g > RIG_GLOBAL_SCALE_MAX)
        return rig_error_set(err, RIG_ERANGE, "global scale %g must be finite and in [0, %g]", g, RIG_GLOBAL_SCALE_MAX);
    double sum = 0;
    for (int i = 0; i < st->n; i++) {
        if (!rig_basis_name_valid(st->names[i]))
            return rig_error_set(err, RIG_EINVAL, "basis name \"%s\" is not [a-z0-9_]{1,31}", st->names[i]);
        for (int j = 0; j < i; j++)
            if (!strcmp(st->names[i], st->names[j]))
                return rig_error_set(err, RIG_EINVAL, "basis \"%s\" is given twice", st->names[i]);
        float w = st->weights[i];
        if (!isfinite(w) || w < 0.0f || w > 1.0f)
            return rig_error_set(err, RIG_ERANGE, "weight of \"%s\" is %g; weights must be finite and in [0, 1]", st->names[i], w);
        sum += w;
    }
    out->global_scale = g;
    /* Above 1 the weights are divided by their sum so the blend stays affine. */
    double norm = sum > 1.0 ? 1.0 / sum : 1.0;
    for (int i = 0; i < st->n; i++) {
        if (st->weights[i] == 0.0f) continue;
        out->index[out->nactive] = rig_subject_find_basis(s, st->names[i]);
        out->weight[out->nactive] = (float)(st->weights[i] * norm);
        out->nactive++;
    }
    return 0;
}
