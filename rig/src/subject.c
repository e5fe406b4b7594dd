/* Subjects: building the basis (MODEL.md section 2) and the subject file
 * format of INTERFACES.md (parts "neutral" and "basis"). */
#include "rig_internal.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

void rig_subject_free(rig_subject *s)
{
    if (!s) return;
    free(s->neutral);
    free(s->melanin);
    free(s->detail);
    free(s->neutral_mean);
    for (int i = 0; i < s->nbases; i++) {
        free(s->dbias[i]);
        free(s->dscale[i]);
    }
    free(s);
}

int rig_subject_find_basis(const rig_subject *s, const char *name)
{
    for (int i = 0; i < s->nbases; i++)
        if (strcmp(s->basis_names[i], name) == 0) return i;
    return RIG_ENOTFOUND;
}

/* ---- building ---- */

static int resolve_basis_size(const rig_build_params *p, int W, int H, int *bw, int *bh, rig_error *err)
{
    int w = p ? p->basis_width : 0, h = p ? p->basis_height : 0;
    if (w < 0 || h < 0) {
        *bw = W;
        *bh = H;
        return 0;
    }
    if (w == 0) w = W < RIG_DEFAULT_BASIS_SIDE ? W : RIG_DEFAULT_BASIS_SIDE;
    if (h == 0) h = H < RIG_DEFAULT_BASIS_SIDE ? H : RIG_DEFAULT_BASIS_SIDE;
    if (w > W || h > H)
        return rig_error_set(err, RIG_ERANGE, "basis size %dx%d is larger than the map (%dx%d)", w, h, W, H);
    *bw = w;
    *bh = h;
    return 0;
}

static float *downsample_or_take(float *full, int W, int H, int bw, int bh)
{
    if (bw == W && bh == H) return full;
    float *low = malloc(sizeof(float) * (size_t)bw * (size_t)bh);
    if (low && rig_resample_area(full, W, H, low, bw, bh) < 0) {
        free(low);
        low = NULL;
    }
    free(full);
    return low;
}

int rig_subject_build(const rig_map *neutral, const rig_map *melanin, const rig_target *targets,
                      int ntargets, const rig_build_params *params, rig_pool *pool,
                      rig_subject **out, rig_error *err)
{
    *out = NULL;
    if (!neutral || !neutral->data)
        return rig_error_set(err, RIG_EINVAL, "build: no neutral map");
    int W = neutral->width, H = neutral->height;
    if (rig_size_check(W, H, 1, 4, NULL) < 0)
        return rig_error_set(err, RIG_EINVAL, "build: neutral size %dx%d outside 1..%d", W, H, RIG_MAX_SIDE);
    if (ntargets < 0 || ntargets > RIG_MAX_BASES)
        return rig_error_set(err, RIG_ERANGE, "build: %d targets; at most %d", ntargets, RIG_MAX_BASES);
    int rc = rig__check_values(neutral->data, W, H, 0.0f, RIG_HEMOGLOBIN_MAX, "neutral hemoglobin", err);
    if (rc < 0) return rc;
    if (melanin && melanin->data) {
        if (melanin->width != W || melanin->height != H)
            return rig_error_set(err, RIG_EINVAL, "build: melanin is %dx%d but the neutral is %dx%d",
                                 melanin->width, melanin->height, W, H);
        if ((rc = rig__check_values(melanin->data, W, H, 0.0f, RIG_MELANIN_MAX, "melanin", err)) < 0) return rc;
    }
    for (int i = 0; i < ntargets; i++) {
        if (!rig_basis_name_valid(targets[i].name))
            return rig_error_set(err, RIG_EINVAL, "build: basis name \"%s\" is not [a-z0-9_]{1,31}",
                                 targets[i].name ? targets[i].name : "");
        for (int j = 0; j < i; j++)
            if (!strcmp(targets[i].name, targets[j].name))
                return rig_error_set(err, RIG_EINVAL, "build: basis \"%s\" given twice", targets[i].name);
        const rig_map *t = targets[i].map;
        if (!t || !t->data || t->width != W || t->height != H)
            return rig_error_set(err, RIG_EINVAL, "build: target \"%s\" is %dx%d but the neutral is %dx%d",
                                 targets[i].name, t ? t->width : 0, t ? t->height : 0, W, H);
        char what[96];
        snprintf(what, sizeof what, "target \"%s\"", targets[i].name);
        if ((rc = rig__check_values(t->data, W, H, 0.0f, RIG_HEMOGLOBIN_MAX, what, err)) < 0) return rc;
    }
    int radius = params && params->radius > 0 ? params->radius : rig_default_radius(W);
    float eps = params && params->epsilon > 0 ? params->epsilon : RIG_DEFAULT_EPSILON;
    float smax = params && params->scale_max > 0 ? params->scale_max : RIG_DEFAULT_SCALE_MAX;
    const char *name = params && params->name ? params->name : "subject";
    if (!rig_subject_name_valid(name))
        return rig_error_set(err, RIG_EINVAL, "build: subject name \"%s\" is not [A-Za-z0-9_.-]{1,63}", name);
    int bw = 0, bh = 0;
    if ((rc = resolve_basis_size(params, W, H, &bw, &bh, err)) < 0) return rc;

    size_t n = (size_t)W * (size_t)H;
    rig_subject *s = calloc(1, sizeof *s);
    float *sig_n = malloc(sizeof(float) * n);
    float *mu_i = malloc(sizeof(float) * n), *sig_i = malloc(sizeof(float) * n);
    if (!s || !sig_n || !mu_i || !sig_i) goto nomem;
    snprintf(s->name, sizeof s->name, "%s", name);
    s->width = W;
    s->height = H;
    s->basis_width = bw;
    s->basis_height = bh;
    s->radius = (float)radius;
    s->epsilon = eps;
    s->scale_max = smax;
    s->neutral = malloc(sizeof(float) * n);
    s->detail = malloc(sizeof(float) * n);
    s->neutral_mean = malloc(sizeof(float) * n);
    if (!s->neutral || !s->detail || !s->neutral_mean) goto nomem;
    memcpy(s->neutral, neutral->data, sizeof(float) * n);
    if (melanin && melanin->data) {
        if (!(s->melanin = malloc(sizeof(float) * n))) goto nomem;
        memcpy(s->melanin, melanin->data, sizeof(float) * n);
    }
    if ((rc = rig_local_stats(s->neutral, W, H, radius, pool, s->neutral_mean, sig_n, err)) < 0) goto fail;
    for (size_t k = 0; k < n; k++) s->detail[k] = s->neutral[k] - s->neutral_mean[k];

    for (int i = 0; i < ntargets; i++) {
        if ((rc = rig_local_stats(targets[i].map->data, W, H, radius, pool, mu_i, sig_i, err)) < 0) goto fail;
        float *db = malloc(sizeof(float) * n), *ds = malloc(sizeof(float) * n);
        if (!db || !ds) { free(db); free(ds); goto nomem; }
        for (size_t k = 0; k < n; k++) {
            db[k] = mu_i[k] - s->neutral_mean[k];
            float den = sig_n[k] > eps ? sig_n[k] : eps;
            float sc = sig_i[k] / den;
            sc = sc < 0 ? 0 : sc > smax ? smax : sc;
            ds[k] = sc - 1.0f;
        }
        snprintf(s->basis_names[i], RIG_NAME_MAX, "%s", targets[i].name);
        s->dbias[i] = downsample_or_take(db, W, H, bw, bh);
        s->dscale[i] = downsample_or_take(ds, W, H, bw, bh);
        s->nbases = i + 1;
        if (!s->dbias[i] || !s->dscale[i]) goto nomem;
    }
    free(sig_n); free(mu_i); free(sig_i);
    *out = s;
    return 0;
nomem:
    rc = rig_error_set(err, RIG_ENOMEM, "build: out of memory for a %dx%d subject", W, H);
fail:
    free(sig_n); free(mu_i); free(sig_i);
    rig_subject_free(s);
    return rc;
}

/* ---- the file format ---- */

int rig_subject_write(const char *path, const rig_subject *s, rig_error *err)
{
    rig_exr_channel nch[3];
    int nn = 0;
    nch[nn++] = (rig_exr_channel){ "detail", s->detail };
    nch[nn++] = (rig_exr_channel){ "hemoglobin", s->neutral };
    if (s->melanin) nch[nn++] = (rig_exr_channel){ "melanin", s->melanin };
    rig_exr_channel *bch = calloc((size_t)(2 * (s->nbases > 0 ? s->nbases : 1)), sizeof *bch);
    char (*names)[RIG_NAME_MAX + 8] = calloc((size_t)(2 * (s->nbases > 0 ? s->nbases : 1)), sizeof *names);
    if (!bch || !names) {
        free(bch); free(names);
        return rig_error_set(err, RIG_ENOMEM, "%s: out of memory", path);
    }
    for (int i = 0; i < s->nbases; i++) {
        snprintf(names[2 * i], sizeof names[0], "%s.dbias", s->basis_names[i]);
        snprintf(names[2 * i + 1], sizeof names[0], "%s.dscale", s->basis_names[i]);
        bch[2 * i] = (rig_exr_channel){ names[2 * i], s->dbias[i] };
        bch[2 * i + 1] = (rig_exr_channel){ names[2 * i + 1], s->dscale[i] };
    }
    rig__exr_attr attrs[] = {
        { .name = "blushVersion", .type = RIG__ATTR_INT, .ival = 1 },
        { .name = "blushRadius", .type = RIG__ATTR_FLOAT, .fval = s->radius },
        { .name = "blushEpsilon", .type = RIG__ATTR_FLOAT, .fval = s->epsilon },
        { .name = "blushScaleMax", .type = RIG__ATTR_FLOAT, .fval = s->scale_max },
        { .name = "blushSubject", .type = RIG__ATTR_STRING, .sval = s->name },
    };
    rig__exr_part parts[2] = {
        { .name = "neutral", .width = s->width, .height = s->height, .ch = nch, .nch = nn,
          .attrs = attrs, .nattrs = 5 },
        { .name = "basis", .width = s->basis_width, .height = s->basis_height,
          .display_width = s->width, .display_height = s->height, .ch = bch, .nch = 2 * s->nbases },
    };
    /* A basis part with no channels is not a valid EXR part: a subject with
     * no bases is written as the neutral part alone. */
    int rc = rig__exr_write_parts(path, parts, s->nbases > 0 ? 2 : 1, NULL, NULL, err);
    free(bch);
    free(names);
    return rc;
}

static int read_attr_float(rig__exr_file *f, int part, const char *name, float *out, rig_error *err)
{
    if (exr_attr_get_float(f->ctx, part, name, out) != EXR_ERR_SUCCESS)
        return rig_error_set(err, RIG_EFORMAT, "%s: part \"neutral\": missing float attribute %s", f->path, name);
    if (!isfinite(*out))
        return rig_error_set(err, RIG_ERANGE, "%s: attribute %s is not finite", f->path, name);
    return 0;
}

static int subject_read_open(rig__exr_file *fp, rig_subject **out, rig_error *err);

int rig_subject_read(const char *path, rig_subject **out, rig_error *err)
{
    *out = NULL;
    rig__exr_file f;
    int rc = rig__exr_open(path, &f, err);
    return rc < 0 ? rc : subject_read_open(&f, out, err);
}

int rig_subject_read_mem(const uint8_t *data, size_t len, const char *label, rig_subject **out, rig_error *err)
{
    *out = NULL;
    rig__exr_file f;
    int rc = rig__exr_open_mem(data, len, label, &f, err);
    return rc < 0 ? rc : subject_read_open(&f, out, err);
}

/* The refusal of a file with no "neutral" part. A one-part file is a map
 * file (what eval, unmix and lut write), and a person who passed one where
 * a subject belongs is told so, with the map's size and channels, rather
 * than about a part they never heard of. */
static int not_a_subject(rig__exr_file *fp, rig_error *err)
{
    int count = 0;
    if (exr_get_count(fp->ctx, &count) != EXR_ERR_SUCCESS) count = 0;
    const exr_attr_chlist_t *cl = NULL;
    exr_attr_box2i_t dw;
    if (count != 1 || exr_get_channels(fp->ctx, 0, &cl) != EXR_ERR_SUCCESS || !cl ||
        exr_get_data_window(fp->ctx, 0, &dw) != EXR_ERR_SUCCESS)
        return rig_error_set(err, RIG_EFORMAT, "%s: no part named \"neutral\": not a subject file (%d parts)",
                             fp->path, count);
    char have[512] = "";
    size_t used = 0;
    for (int k = 0; k < cl->num_channels && used + 70 < sizeof have; k++)
        used += (size_t)snprintf(have + used, sizeof have - used, "%s%.60s", k ? ", " : "", cl->entries[k].name.str);
    return rig_error_set(err, RIG_EFORMAT,
                         "%s: this is a map file (%lldx%lld, channels %s), not a subject: a subject file has a part "
                         "named \"neutral\" and its bases (blush build makes one from maps)",
                         fp->path, (long long)dw.max.x - dw.min.x + 1, (long long)dw.max.y - dw.min.y + 1,
                         have[0] ? have : "none");
}

/* Reads and validates a subject from an open file; closes it. */
static int subject_read_open(rig__exr_file *fp, rig_subject **out, rig_error *err)
{
    const char *path = fp->path;
    int rc = 0;
    rig_subject *s = calloc(1, sizeof *s);
    if (!s) { rig__exr_close(fp); return rig_error_set(err, RIG_ENOMEM, "%s: out of memory", path); }
    int pn = rig__exr_find_part(fp, "neutral");
    if (pn < 0) { rc = not_a_subject(fp, err); goto fail; }
    int32_t version = 0;
    if (exr_attr_get_int(fp->ctx, pn, "blushVersion", &version) != EXR_ERR_SUCCESS) {
        rc = rig_error_set(err, RIG_EFORMAT, "%s: part \"neutral\": missing int attribute blushVersion", path);
        goto fail;
    }
    if (version != 1) { rc = rig_error_set(err, RIG_EFORMAT, "%s: blushVersion %d; this build reads 1", path, version); goto fail; }
    if ((rc = read_attr_float(fp, pn, "blushRadius", &s->radius, err)) < 0) goto fail;
    if ((rc = read_attr_float(fp, pn, "blushEpsilon", &s->epsilon, err)) < 0) goto fail;
    if ((rc = read_attr_float(fp, pn, "blushScaleMax", &s->scale_max, err)) < 0) goto fail;
    if (s->radius < 1 || s->radius > RIG_MAX_SIDE || s->epsilon <= 0 || s->epsilon > 1 || s->scale_max < 1 || s->scale_max > 1000) {
        rc = rig_error_set(err, RIG_ERANGE, "%s: attributes out of range (blushRadius %g, blushEpsilon %g, blushScaleMax %g)",
                           path, s->radius, s->epsilon, s->scale_max);
        goto fail;
    }
    const char *sname = NULL;
    int32_t slen = 0;
    if (exr_attr_get_string(fp->ctx, pn, "blushSubject", &slen, &sname) == EXR_ERR_SUCCESS && sname && slen > 0 &&
        slen < RIG_SUBJECT_NAME_MAX) {
        memcpy(s->name, sname, (size_t)slen);
        s->name[slen] = 0;
    } else {
        snprintf(s->name, sizeof s->name, "subject");
    }

    rig_channel_req nreq[3] = {
        { .name = "hemoglobin", .lo = 0.0f, .hi = RIG_HEMOGLOBIN_MAX },
        { .name = "melanin", .optional = 1, .lo = 0.0f, .hi = RIG_MELANIN_MAX },
        /* detail = Hn - µn lies in [-1, 1] for any valid Hn. */
        { .name = "detail", .lo = -RIG_HEMOGLOBIN_MAX, .hi = RIG_HEMOGLOBIN_MAX },
    };
    rig_map nm[3];
    if ((rc = rig__exr_read_part(fp, pn, "part \"neutral\"", nreq, 3, nm, err)) < 0) goto fail;
    s->width = nm[0].width;
    s->height = nm[0].height;
    s->neutral = nm[0].data;
    s->melanin = nm[1].data;
    s->detail = nm[2].data;

    int pb = rig__exr_find_part(fp, "basis");
    if (pb >= 0) {
        const exr_attr_chlist_t *cl = NULL;
        if (exr_get_channels(fp->ctx, pb, &cl) != EXR_ERR_SUCCESS || !cl) {
            rc = rig_error_set(err, RIG_EFORMAT, "%s: part \"basis\": no channel list", path);
            goto fail;
        }
        int bw, bh;
        if ((rc = rig__exr_part_size(fp, pb, &bw, &bh, err)) < 0) goto fail;
        if (bw > s->width || bh > s->height) {
            rc = rig_error_set(err, RIG_EFORMAT, "%s: part \"basis\" is %dx%d, larger than the neutral %dx%d",
                               path, bw, bh, s->width, s->height);
            goto fail;
        }
        s->basis_width = bw;
        s->basis_height = bh;
        /* Channels come sorted by name, so NAME.dbias is followed by NAME.dscale. */
        char names[RIG_MAX_BASES][RIG_NAME_MAX];
        int nb = 0;
        for (int k = 0; k < cl->num_channels; k++) {
            const char *cn = cl->entries[k].name.str;
            const char *dot = strrchr(cn, '.');
            char base[64];
            size_t bl = dot ? (size_t)(dot - cn) : 0;
            if (!dot || bl >= sizeof base || (strcmp(dot, ".dbias") && strcmp(dot, ".dscale"))) {
                rc = rig_error_set(err, RIG_EFORMAT, "%s: part \"basis\": channel \"%s\" is not NAME.dbias or NAME.dscale", path, cn);
                goto fail;
            }
            memcpy(base, cn, bl);
            base[bl] = 0;
            if (!rig_basis_name_valid(base)) {
                rc = rig_error_set(err, RIG_EFORMAT, "%s: part \"basis\": channel \"%s\": basis name is not [a-z0-9_]{1,31}", path, cn);
                goto fail;
            }
            int seen = 0;
            for (int j = 0; j < nb; j++) seen |= !strcmp(names[j], base);
            if (!seen) {
                if (nb == RIG_MAX_BASES) {
                    rc = rig_error_set(err, RIG_ERANGE, "%s: more than %d bases", path, RIG_MAX_BASES);
                    goto fail;
                }
                snprintf(names[nb++], RIG_NAME_MAX, "%.31s", base);
            }
        }
        /* One decode of the part for all its channels. */
        char cnames[2 * RIG_MAX_BASES][RIG_NAME_MAX + 8];
        rig_channel_req breq[2 * RIG_MAX_BASES];
        rig_map bm[2 * RIG_MAX_BASES];
        for (int j = 0; j < nb; j++) {
            snprintf(cnames[2 * j], sizeof cnames[0], "%.31s.dbias", names[j]);
            snprintf(cnames[2 * j + 1], sizeof cnames[0], "%.31s.dscale", names[j]);
            /* Δb is a difference of means of valid maps; Δs = clamp(...) - 1 lies in [-1, smax - 1]. */
            breq[2 * j] = (rig_channel_req){ .name = cnames[2 * j], .lo = -RIG_HEMOGLOBIN_MAX, .hi = RIG_HEMOGLOBIN_MAX };
            breq[2 * j + 1] = (rig_channel_req){ .name = cnames[2 * j + 1], .lo = -1.0f, .hi = s->scale_max - 1.0f };
        }
        if (nb > 0 && (rc = rig__exr_read_part(fp, pb, "part \"basis\"", breq, 2 * nb, bm, err)) < 0) goto fail;
        for (int j = 0; j < nb; j++) {
            snprintf(s->basis_names[j], RIG_NAME_MAX, "%.31s", names[j]);
            s->dbias[j] = bm[2 * j].data;
            s->dscale[j] = bm[2 * j + 1].data;
        }
        s->nbases = nb;
    } else {
        s->basis_width = s->width;
        s->basis_height = s->height;
    }
    rig__exr_close(fp);
    *out = s;
    return 0;
fail:
    rig__exr_close(fp);
    rig_subject_free(s);
    return rc;
}
