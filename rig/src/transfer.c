/* Appearance transfer (MODEL.md section 4): the source subject's basis on a
 * character's own neutral, whose detail is taken with the source's radius. */
#include "rig_internal.h"

#include <stdlib.h>
#include <string.h>

int rig_transfer(const rig_subject *src, const rig_map *nc, int relative, rig_pool *pool,
                 rig_subject **out, rig_error *err)
{
    *out = NULL;
    if (!nc || !nc->data) return rig_error_set(err, RIG_EINVAL, "transfer: no character neutral");
    int W = nc->width, H = nc->height;
    if (W != src->width || H != src->height)
        return rig_error_set(err, RIG_EINVAL,
                             "transfer: the character's neutral is %dx%d but subject \"%s\" is %dx%d "
                             "(both must share one UV layout and size)", W, H, src->name, src->width, src->height);
    int rc = rig__check_values(nc->data, W, H, 0.0f, RIG_HEMOGLOBIN_MAX, "character neutral", err);
    if (rc < 0) return rc;
    size_t n = (size_t)W * (size_t)H, nb = (size_t)src->basis_width * (size_t)src->basis_height;
    int radius = (int)(src->radius + 0.5f);
    rig_subject *s = calloc(1, sizeof *s);
    float *mu_src = NULL, *mu_src_low = NULL, *mu_c_low = NULL;
    if (!s) return rig_error_set(err, RIG_ENOMEM, "transfer: out of memory");
    memcpy(s->name, src->name, sizeof s->name);
    s->width = W;
    s->height = H;
    s->basis_width = src->basis_width;
    s->basis_height = src->basis_height;
    s->radius = src->radius;
    s->epsilon = src->epsilon;
    s->scale_max = src->scale_max;
    s->neutral = malloc(sizeof(float) * n);
    s->detail = malloc(sizeof(float) * n);
    s->neutral_mean = malloc(sizeof(float) * n);
    if (!s->neutral || !s->detail || !s->neutral_mean) goto nomem;
    if (src->melanin) {
        if (!(s->melanin = malloc(sizeof(float) * n))) goto nomem;
        memcpy(s->melanin, src->melanin, sizeof(float) * n);
    }
    memcpy(s->neutral, nc->data, sizeof(float) * n);
    if ((rc = rig_local_stats(s->neutral, W, H, radius, pool, s->neutral_mean, NULL, err)) < 0) goto fail;
    for (size_t i = 0; i < n; i++) s->detail[i] = s->neutral[i] - s->neutral_mean[i];

    if (relative) {
        /* Δb scaled by µc/µn at basis resolution; µn is recomputed from the
         * source neutral when the source was read from a file. */
        mu_src_low = malloc(sizeof(float) * nb);
        mu_c_low = malloc(sizeof(float) * nb);
        if (!mu_src_low || !mu_c_low) goto nomem;
        const float *mus = src->neutral_mean;
        if (!mus) {
            if (!(mu_src = malloc(sizeof(float) * n))) goto nomem;
            if ((rc = rig_local_stats(src->neutral, W, H, radius, pool, mu_src, NULL, err)) < 0) goto fail;
            mus = mu_src;
        }
        rig_resample_area(mus, W, H, mu_src_low, s->basis_width, s->basis_height);
        rig_resample_area(s->neutral_mean, W, H, mu_c_low, s->basis_width, s->basis_height);
    }
    for (int i = 0; i < src->nbases; i++) {
        memcpy(s->basis_names[i], src->basis_names[i], RIG_NAME_MAX);
        s->dbias[i] = malloc(sizeof(float) * nb);
        s->dscale[i] = malloc(sizeof(float) * nb);
        s->nbases = i + 1;
        if (!s->dbias[i] || !s->dscale[i]) goto nomem;
        memcpy(s->dscale[i], src->dscale[i], sizeof(float) * nb);
        for (size_t k = 0; k < nb; k++) {
            float f = 1.0f;
            if (relative) f = mu_c_low[k] / (mu_src_low[k] > src->epsilon ? mu_src_low[k] : src->epsilon);
            float v = src->dbias[i][k] * f;
            if (!(v >= -RIG_HEMOGLOBIN_MAX && v <= RIG_HEMOGLOBIN_MAX)) {
                rc = rig_error_set(err, RIG_ERANGE,
                                   "relative transfer: basis \"%s\" bias at texel (%zu, %zu) becomes %g "
                                   "(mu_c/mu_n = %g), outside [-1, 1]; use the absolute mode",
                                   src->basis_names[i], k % (size_t)s->basis_width, k / (size_t)s->basis_width, v, f);
                goto fail;
            }
            s->dbias[i][k] = v;
        }
    }
    free(mu_src); free(mu_src_low); free(mu_c_low);
    *out = s;
    return 0;
nomem:
    rc = rig_error_set(err, RIG_ENOMEM, "transfer: out of memory");
fail:
    free(mu_src); free(mu_src_low); free(mu_c_low);
    rig_subject_free(s);
    return rc;
}
