/* `blush capture`: ordinary photographs to a map file in the face's UV
 * layout (docs/CAPTURE.md). Per photo: landmarks (dlib, or a file), the
 * camera and expression fitted to them (OpenCV solvePnP start, then
 * face_fit_landmarks), the photo projected into the tile with its SH
 * shading divided out (face_project_photo); then the photos merged by
 * weight, unmixed (skin_unmix_photo), the holes filled (face_fill_holes)
 * and the map written in one atomic rename. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "capture.h"
#include "cli.h"
#include "cv_chart.h"
#include "synth.h"

void cap_result_free(cap_result *r)
{
    if (!r) return;
    free(r->hemoglobin);
    free(r->melanin);
    free(r->coverage);
    free(r->residual);
    free(r->albedo);
    free(r->chart);
    memset(r, 0, sizeof *r);
}

/* The five reported regions from the synthetic generator's soft weights
 * (docs/SYNTH.md), computed at 64² and resampled: they are smooth. */
static int region_weights_make(int size, float **out, char *err, size_t elen);
/* The last size's weights are kept (a video's frames all ask for one
 * size; making them is a synthetic generation, tens of ms a frame). The
 * kept copy is reachable until exit. */
static int region_weights(int size, float **out, char *err, size_t elen)
{
    static float *kept;
    static int kept_size;
    size_t n = (size_t)size * size * CAP_NREGIONS;
    if (!kept || kept_size != size) {
        float *w = NULL;
        int rc = region_weights_make(size, &w, err, elen);
        if (rc < 0) return rc;
        free(kept);
        kept = w;
        kept_size = size;
    }
    *out = malloc(sizeof(float) * n);
    if (!*out) {
        snprintf(err, elen, "capture: out of memory");
        return RIG_ENOMEM;
    }
    memcpy(*out, kept, sizeof(float) * n);
    return 0;
}

static int region_weights_make(int size, float **out, char *err, size_t elen)
{
    static const int ids[CAP_NREGIONS] = { CLI_SYNTH_R_FOREHEAD, CLI_SYNTH_R_CHEEK, CLI_SYNTH_R_NOSE, CLI_SYNTH_R_LIPS,
                                           CLI_SYNTH_R_CHIN };
    cli_synth_params p = { .size = 64, .seed = 1, .warp_px = 0 };
    cli_synth_maps sm;
    int rc = cli_synth_generate(&p, &sm, err, elen);
    if (rc < 0) return rc;
    size_t n = (size_t)size * size;
    float *w = malloc(sizeof(float) * n * CAP_NREGIONS);
    if (!w) {
        cli_synth_maps_free(&sm);
        snprintf(err, elen, "capture: out of memory");
        return RIG_ENOMEM;
    }
    for (int k = 0; k < CAP_NREGIONS; k++) rig_resample(sm.region[ids[k]].data, 64, 64, w + n * k, size, size);
    cli_synth_maps_free(&sm);
    *out = w;
    return 0;
}

typedef struct cap_acc {
    double *rgbw, *wsum;
} cap_acc;

/* One photo (linear RGB, owned by the caller) into the accumulators. */
static int cap_photo_run(const cap_opts *o, int idx, const float *rgb, const uint8_t *rgb8_in, int w, int h,
                         const char *label,
                         const face_mesh *m, cap_result *r, cap_acc *acc, char *err, size_t elen)
{
    cap_photo *p = &r->photo[idx];
    p->path = label;
    p->w = w;
    p->h = h;
    double t0 = cli_now();
    if (o->landmarks[idx]) {
        char e2[768];
        int rc = cap_read_landmarks(o->landmarks[idx], p->lm, e2, sizeof e2);
        if (rc < 0) {
            snprintf(err, elen, "%s: its landmarks: %s", label, e2);
            return rc;
        }
        double x0 = INFINITY, y0 = INFINITY, x1 = -INFINITY, y1 = -INFINITY;
        for (int i = 0; i < FACE_MESH_LANDMARKS; i++) {
            x0 = fmin(x0, p->lm[i][0]);
            x1 = fmax(x1, p->lm[i][0]);
            y0 = fmin(y0, p->lm[i][1]);
            y1 = fmax(y1, p->lm[i][1]);
        }
        p->box[0] = x0, p->box[1] = y0, p->box[2] = x1 - x0, p->box[3] = y1 - y0;
    } else {
        double tm = cli_now();
        if (fd_load(o->model, err, elen) < 0) return RIG_EIO;
        r->t_model += cli_now() - tm;
        t0 = cli_now();
        size_t n = (size_t)w * h;
        /* A frame already in 8-bit sRGB goes to dlib as it is. */
        uint8_t *rgb8 = rgb8_in ? NULL : malloc(n * 3);
        if (!rgb8_in && !rgb8) {
            snprintf(err, elen, "%s: out of memory", label);
            return RIG_ENOMEM;
        }
        if (rgb8)
            for (size_t i = 0; i < 3 * n; i++) rgb8[i] = rig_linear_to_srgb8(rgb[i]);
        const uint8_t *img8 = rgb8_in ? rgb8_in : rgb8;
        fd_face faces[2];
        char e2[512];
        int nf = idx == 0 && o->track_box ? fd_track(img8, w, h, o->track_box, faces, e2, sizeof e2)
                                          : fd_detect(img8, w, h, faces, 2, e2, sizeof e2);
        free(rgb8);
        if (nf < 0) {
            snprintf(err, elen, "%s: %s", label, e2);
            return RIG_EINTERNAL;
        }
        if (nf == 0) {
            snprintf(err, elen,
                     "%s: no face found: give a photo with one face seen from the front or the side up to "
                     "about 40 degrees, at least 80 px wide, or its landmarks with --landmarks FILE",
                     label);
            return RIG_ENOTFOUND;
        }
        if (nf > 1) {
            snprintf(err, elen,
                     "%s: %d faces found (%.0f and %.0f px wide): crop the photo to the actor's face, or "
                     "give its landmarks with --landmarks FILE",
                     label, nf, faces[0].box[2], faces[1].box[2]);
            return RIG_ERANGE;
        }
        memcpy(p->box, faces[0].box, sizeof p->box);
        memcpy(p->lm, faces[0].lm, sizeof p->lm);
        p->detected = 1;
    }
    p->t_detect = cli_now() - t0;
    double eye = hypot(p->lm[45][0] - p->lm[36][0], p->lm[45][1] - p->lm[36][1]);
    for (int i = 0; i < FACE_MESH_LANDMARKS; i++)
        if (!(p->lm[i][0] >= -0.5 && p->lm[i][1] >= -0.5 && p->lm[i][0] <= w - 0.5 && p->lm[i][1] <= h - 0.5)) {
            snprintf(err, elen,
                     "%s: landmark %d at (%.1f, %.1f) lies off the %dx%d image: the face must be whole in the "
                     "photo (or the landmarks belong to another image)",
                     label, i, p->lm[i][0], p->lm[i][1], w, h);
            return RIG_ERANGE;
        }
    if (!(eye >= CAP_MIN_EYE_PX)) {
        snprintf(err, elen,
                 "%s: the face is too small: its outer eye corners are %.1f px apart, at least %.0f needed; "
                 "use a closer or larger photo",
                 label, eye, CAP_MIN_EYE_PX);
        return RIG_ERANGE;
    }
    /* The camera start by solvePnP, then the joint fit. */
    t0 = cli_now();
    double obj[3 * FACE_MESH_LANDMARKS], img[2 * FACE_MESH_LANDMARKS];
    for (int i = 0; i < FACE_MESH_LANDMARKS; i++) {
        for (int k = 0; k < 3; k++) obj[3 * i + k] = m->prim[FACE_MESH_FACE].positions[3 * m->landmarks[i] + k];
        img[2 * i] = p->lm[i][0];
        img[2 * i + 1] = p->lm[i][1];
    }
    face_camera init = { .f = 2.5 * (w > h ? w : h), .cx = (w - 1) * 0.5, .cy = (h - 1) * 0.5 };
    char e3[512];
    int have_init = cv_solve_pnp(obj, img, FACE_MESH_LANDMARKS, init.f, init.cx, init.cy, init.R, init.t, e3,
                                 sizeof e3) == 0 &&
                    init.t[2] > 0;
    face_fit_opts fo = { .init = have_init ? &init : NULL };
    char e4[512];
    int rc = face_fit_landmarks(m, p->lm, w, h, &fo, &p->fit, e4, sizeof e4);
    if (rc < 0) {
        snprintf(err, elen, "%s: %s", label, e4);
        return rc;
    }
    for (int s = 0; s < p->fit.nshapes; s++)
        snprintf(p->shape_name[s], sizeof p->shape_name[s], "%s", m->shape_names[p->fit.shape[s]]);
    face_camera_pose_deg(&p->fit.cam, &p->yaw, &p->pitch, &p->roll);
    p->t_fit = cli_now() - t0;
    float *wts = calloc((size_t)m->nshapes + 1, sizeof(float));
    if (!wts) {
        snprintf(err, elen, "%s: out of memory", label);
        return RIG_ENOMEM;
    }
    face_fit_weights(m, &p->fit, wts, m->nshapes);
    if (idx == 0) memcpy(r->fit_weights, wts, sizeof(float) * (size_t)m->nshapes);
    t0 = cli_now();
    face_projection pj;
    face_project_opts po = { .no_shading = o->no_shading };
    rc = face_project_photo(m, wts, &p->fit.cam, rgb, w, h, r->size, &po, &pj, e4, sizeof e4);
    free(wts);
    if (rc < 0) {
        snprintf(err, elen, "%s: %s", label, e4);
        return rc;
    }
    size_t nt = (size_t)r->size * r->size;
    for (size_t t = 0; t < nt; t++) {
        r->chart[t] = pj.chart[t];
        double wt = pj.weight[t];
        if (!(wt > 0)) continue;
        for (int c = 0; c < 3; c++) acc->rgbw[3 * t + c] += wt * pj.rgb[3 * t + c];
        acc->wsum[t] += wt;
        if (wt > r->coverage[t]) r->coverage[t] = (float)wt;
    }
    p->covered = pj.chart_texels ? (double)pj.seen / pj.chart_texels : 0;
    face_projection_free(&pj);
    p->t_project = cli_now() - t0;
    return 0;
}

static int cmp_f(const void *a, const void *b)
{
    float x = *(const float *)a, y = *(const float *)b;
    return (x > y) - (x < y);
}

/* Dark blotches: a shadow, a stubble or a hairline that passed the skin
 * mask unmixes to several times the face's melanin. Texels whose log
 * melanin lies more than 4 robust standard deviations (1.4826 · MAD) above
 * the face's median count as not measured and are filled. Melanin only:
 * hemoglobin varies several-fold over a face by nature (the lips hold 3-6
 * times the forehead's blood, flushed cheeks twice), and where the rest of
 * the face is even its MAD is small, so the same rule on blood cut away
 * the lips and cheeks, the very pattern a capture is for (on rendered
 * frames it took hemoglobin's r from 0.95 to 0.66-0.81). */
static size_t reject_outliers(cap_result *r, size_t nt)
{
    float *v = malloc(sizeof(float) * nt);
    if (!v) return 0;
    size_t out = 0;
    const float *x = r->melanin;
    size_t n = 0;
    for (size_t t = 0; t < nt; t++)
        if (r->coverage[t] > 0) v[n++] = logf(fmaxf(x[t], 1e-5f));
    if (n >= 100) {
        qsort(v, n, sizeof *v, cmp_f);
        float med = v[n / 2];
        for (size_t i = 0; i < n; i++) v[i] = fabsf(v[i] - med);
        qsort(v, n, sizeof *v, cmp_f);
        float cut = med + 4 * 1.4826f * fmaxf(v[n / 2], 0.05f);
        for (size_t t = 0; t < nt; t++)
            if (r->coverage[t] > 0 && logf(fmaxf(x[t], 1e-5f)) > cut) {
                r->coverage[t] = 0;
                out++;
            }
    }
    free(v);
    return out;
}

/* Shading read as melanin. The chromaticity unmix gives each texel a
 * free brightness: the observed luminance over the fitted albedo's (at
 * the calibrated exposure, after the SH division). Where the photo's
 * shadow or tone curve shifts the colour, the chromaticity lands on a
 * darker skin (more melanin) while the texel's brightness stays that of
 * its neighbours, so that brightness comes out several times the face's
 * (on data/portraits/obama_face.jpg the texels at 5-10 times the median
 * melanin had 4.5 times the median brightness ratio, those at 10 times
 * 15 times): the two halves of the fit disagree, and re-rendered such
 * texels are the dark blotches. A texel whose brightness ratio lies more
 * than a factor CAP_SHADE_TOLERANCE from the skin's median counts as not
 * measured and is filled. */
#define CAP_SHADE_TOLERANCE 2.0
static size_t reject_inconsistent(cap_result *r, const float *shade, size_t nt)
{
    float *v = malloc(sizeof(float) * nt);
    if (!v) return 0;
    size_t n = 0, out = 0;
    for (size_t t = 0; t < nt; t++)
        if (r->coverage[t] > 0 && shade[t] > 0) v[n++] = shade[t];
    if (n >= 100) {
        qsort(v, n, sizeof *v, cmp_f);
        double med = v[n / 2], lo = med / CAP_SHADE_TOLERANCE, hi = med * CAP_SHADE_TOLERANCE;
        for (size_t t = 0; t < nt; t++)
            if (r->coverage[t] > 0 && !(shade[t] >= lo && shade[t] <= hi)) {
                r->coverage[t] = 0;
                out++;
            }
    }
    free(v);
    return out;
}

/* White balance by the skin model's gamut. skin_unmix_photo's own
 * calibration prefers the camera's balance among near-equal fits (a 10 %
 * departure costs a tenth of the pixels' fit), which on a portrait whose
 * light or camera cast a warm tint leaves a fifth of the face out of
 * gamut: the tint is read as blood everywhere. Here the albedo is already
 * light-out (SH-divided and merged), so its chromaticity should lie on the
 * model's surface up to the balance: search the red and blue gains (green
 * fixed) for the most texels within the model, on a sample of the
 * measured texels, chromaticity only (free brightness per texel, so the
 * remaining shading does not enter). The prior is a tenth of the library's:
 * a 10 % departure must buy 1 % of the texels back. Exposure then takes
 * the median brightness ratio of the fitting texels, as the library's
 * calibration does. */
#define CAP_WB_SAMPLES 400
static int cap_balance(const skin_lut *lut, const float *pk, size_t nm, double gains[3], double *exposure,
                       double *in_gamut_sample)
{
    size_t ns = nm < CAP_WB_SAMPLES ? nm : CAP_WB_SAMPLES, stride = nm / ns;
    float *buf = malloc(sizeof(float) * ns * 8);
    if (!buf) return RIG_ENOMEM;
    float *sub = buf, *cm = buf + 3 * ns, *chd = cm + ns, *res = chd + ns, *sh = res + ns, *mask = sh + ns;
    for (size_t j = 0; j < ns; j++) memcpy(sub + 3 * j, pk + 3 * (j * stride), sizeof(float) * 3);
    double g[3] = { 1, 1, 1 }, best_share = 0;
    int rc = 0;
    for (double span = 0.4; span > 0.04 && rc == 0; span /= 2) {
        double best = INFINITY, bg[3] = { g[0], 1, g[2] };
        for (int a = -1; a <= 1 && rc == 0; a++)
            for (int b = -1; b <= 1; b++) {
                skin_unmix_photo_opts uo = { .calibrate = 0, .shading = 1, .mask_de = 6,
                                             .gains = { g[0] * exp(span * a), 1, g[2] * exp(span * b) }, .exposure = 1 };
                skin_unmix_photo_out out = { cm, chd, res, sh, mask, { 0, 0, 0 }, 0, 0, 0, 0 };
                rig_error e;
                if ((rc = skin_unmix_photo(lut, sub, (int)ns, 1, cli_pool(), &uo, &out, &e)) < 0) break;
                /* Capped residual: a texel far off (hair, a collar) counts
                 * as much as one just out, so they do not steer it. */
                double loss = 0;
                for (size_t j = 0; j < ns; j++) loss += fmin(res[j], 2.0);
                loss = loss / ns + 0.1 * (fabs(log(uo.gains[0])) + fabs(log(uo.gains[2])));
                if (loss < best) {
                    best = loss;
                    memcpy(bg, uo.gains, sizeof bg);
                    best_share = out.skin_pixels ? (double)out.within / out.skin_pixels : 0;
                }
            }
        memcpy(g, bg, sizeof g);
    }
    if (rc == 0) {
        skin_unmix_photo_opts uo = { .calibrate = 0, .shading = 1, .mask_de = 6, .gains = { g[0], 1, g[2] },
                                     .exposure = 1 };
        skin_unmix_photo_out out = { cm, chd, res, sh, mask, { 0, 0, 0 }, 0, 0, 0, 0 };
        rig_error e;
        rc = skin_unmix_photo(lut, sub, (int)ns, 1, cli_pool(), &uo, &out, &e);
        size_t m = 0;
        for (size_t j = 0; j < ns && rc == 0; j++)
            if (mask[j] > 0.5f && res[j] <= SKIN_UNMIX_GAMUT_DE && sh[j] > 0) sub[m++] = sh[j];
        if (rc == 0 && m >= 20) {
            qsort(sub, m, sizeof *sub, cmp_f);
            *exposure = sub[m / 2];
            memcpy(gains, g, sizeof g);
            *in_gamut_sample = best_share;
        } else if (rc == 0) {
            rc = 1; /* too few fit: leave it to the library's calibration */
        }
    }
    free(buf);
    return rc;
}

/* The unmix of the packed texels with options uo into out (its arrays
 * the caller's, np each). auto: the brightness fit after the SH division
 * uses all the colour (it tells blood from melanin best on dark skin);
 * where the SH left too much shading for it, fewer than 80 % of the skin
 * texels fit within 1 ΔE2000, and chromaticity alone (a free brightness
 * per texel) is fitted instead, keeping whichever fits more skin. */
static int unmix_auto(const cap_opts *o, const skin_lut *lut, const float *pk, int pw, int ph,
                      skin_unmix_photo_opts uo, skin_unmix_photo_out *out, int *chromaticity, rig_error *e)
{
    size_t np = (size_t)pw * ph;
    int rc = skin_unmix_photo(lut, pk, pw, ph, cli_pool(), &uo, out, e);
    *chromaticity = uo.shading;
    if (rc == 0 && o->unmix_mode == CAP_UNMIX_AUTO && out->skin_pixels &&
        (double)out->within / out->skin_pixels < 0.8) {
        float *alt = malloc(sizeof(float) * np * 5);
        if (alt) {
            skin_unmix_photo_out a2 = { alt, alt + np, alt + 2 * np, alt + 3 * np, alt + 4 * np, { 0, 0, 0 }, 0, 0, 0, 0 };
            uo.shading = 1;
            rig_error e2;
            if (skin_unmix_photo(lut, pk, pw, ph, cli_pool(), &uo, &a2, &e2) == 0 && a2.skin_pixels &&
                (double)a2.within / a2.skin_pixels > (double)out->within / out->skin_pixels) {
                /* out's five arrays are consecutive np-float blocks of one
                 * allocation in both callers. */
                memcpy(out->cm, alt, sizeof(float) * np);
                memcpy(out->chd, alt + np, sizeof(float) * np);
                memcpy(out->residual, alt + 2 * np, sizeof(float) * np);
                memcpy(out->shading, alt + 3 * np, sizeof(float) * np);
                memcpy(out->mask, alt + 4 * np, sizeof(float) * np);
                a2.cm = out->cm, a2.chd = out->chd, a2.residual = out->residual, a2.shading = out->shading,
                a2.mask = out->mask;
                *out = a2;
                *chromaticity = 1;
            }
            free(alt);
        }
    }
    return rc;
}

/* Merged albedo to maps: unmix of the measured texels, holes filled,
 * region means. */
static int cap_finish(const cap_opts *o, const face_mesh *m, const skin_lut *lut, cap_result *r, cap_acc *acc,
                      char *err, size_t elen)
{
    size_t nt = (size_t)r->size * r->size, nm = 0, nchart = 0;
    for (size_t t = 0; t < nt; t++) {
        nchart += r->chart[t];
        if (acc->wsum[t] > 0) {
            for (int c = 0; c < 3; c++) r->albedo[3 * t + c] = (float)(acc->rgbw[3 * t + c] / acc->wsum[t]);
            nm++;
        } else {
            r->coverage[t] = 0;
        }
    }
    if (nm < 100) {
        snprintf(err, elen, "%s: only %zu texels of the face were seen: is the face in the photo?", r->photo[0].path,
                 nm);
        return RIG_ERANGE;
    }
    r->coverage_share = nchart ? (double)nm / nchart : 0;
    /* The measured texels as one n×1 image: no blur (neighbours in the
     * packing are not neighbours on the face). */
    /* The unmix takes images up to RIG_MAX_SIDE a side: rows of 1024,
     * the last one padded by repeating texels from the start. */
    int pw = nm < 1024 ? (int)nm : 1024, ph = (int)((nm + (size_t)pw - 1) / (size_t)pw);
    size_t np = (size_t)pw * ph;
    float *pk = malloc(sizeof(float) * np * 8);
    if (!pk) {
        snprintf(err, elen, "capture: out of memory");
        return RIG_ENOMEM;
    }
    size_t k = 0;
    for (size_t t = 0; t < nt; t++)
        if (r->coverage[t] > 0) {
            memcpy(pk + 3 * k, r->albedo + 3 * t, sizeof(float) * 3);
            k++;
        }
    for (size_t i = nm; i < np; i++) memcpy(pk + 3 * i, pk + 3 * (i - nm), sizeof(float) * 3);
    float *cm = pk + 3 * np, *chd = cm + np, *res = chd + np, *sh = res + np, *mask = sh + np;
    /* The mask at 6 ΔE2000 rather than unmix's 3: an ordinary photo keeps
     * some specular and shadow, which should not cost skin its coverage. */
    skin_unmix_photo_opts uo = { .calibrate = !o->chart, .shading = o->unmix_mode == CAP_UNMIX_CHROMATICITY, .blur = 0,
                                 .mask_de = 6 };
    if (o->chart) uo.gains[0] = uo.gains[1] = uo.gains[2] = 1, uo.exposure = 1;
    if (o->fixed_colour) {
        uo.calibrate = 0;
        memcpy(uo.gains, o->gains, sizeof uo.gains);
        uo.exposure = o->exposure;
    }
    skin_unmix_photo_out uout = { cm, chd, res, sh, mask, { 0, 0, 0 }, 0, 0, 0, 0 };
    rig_error e;
    double t0 = cli_now();
    int rc = unmix_auto(o, lut, pk, pw, ph, uo, &uout, &r->chromaticity, &e);
    r->t_unmix = cli_now() - t0;
    /* Where the library's balance leaves more than a tenth of the skin out
     * of gamut, the balance by gamut (cap_balance) is tried, and kept when
     * it fits more of the skin. Only then: on frames whose colour is right
     * (rendered ones) the library's answer stays as it was. */
    t0 = cli_now();
    if (rc == 0 && !o->chart && !o->fixed_colour && o->balance != CAP_BALANCE_LIBRARY && uout.skin_pixels &&
        (double)uout.within / uout.skin_pixels < 0.9) {
        double bg[3], be = 1, bs = 0;
        int brc = cap_balance(lut, pk, nm, bg, &be, &bs);
        float *alt = brc == 0 ? malloc(sizeof(float) * np * 5) : NULL;
        if (alt) {
            skin_unmix_photo_opts u2 = uo;
            u2.calibrate = 0;
            memcpy(u2.gains, bg, sizeof bg);
            u2.exposure = be;
            skin_unmix_photo_out a2 = { alt, alt + np, alt + 2 * np, alt + 3 * np, alt + 4 * np, { 0, 0, 0 }, 0, 0, 0, 0 };
            int chroma2 = 0;
            rig_error e2;
            if (unmix_auto(o, lut, pk, pw, ph, u2, &a2, &chroma2, &e2) == 0 && a2.skin_pixels &&
                (double)a2.within / a2.skin_pixels > (double)uout.within / uout.skin_pixels) {
                memcpy(cm, alt, sizeof(float) * np * 5);
                a2.cm = cm, a2.chd = chd, a2.residual = res, a2.shading = sh, a2.mask = mask;
                uout = a2;
                r->chromaticity = chroma2;
                r->balance_gamut = 1;
            }
            free(alt);
        } else if (brc == RIG_ENOMEM) {
            rc = RIG_ENOMEM;
            snprintf(e.msg, sizeof e.msg, "out of memory");
        }
    }
    r->t_balance = cli_now() - t0;
    if (rc < 0) {
        free(pk);
        snprintf(err, elen, "%s: unmix: %s", r->photo[0].path, e.msg);
        return rc;
    }
    memcpy(r->gains, uout.gains, sizeof r->gains);
    r->exposure = uout.exposure;
    float *shade = malloc(sizeof(float) * nt);
    if (!shade) {
        free(pk);
        snprintf(err, elen, "capture: out of memory");
        return RIG_ENOMEM;
    }
    k = 0;
    size_t within = 0, within_seen = 0, skin = 0;
    for (size_t t = 0; t < nt; t++)
        if (r->coverage[t] > 0) {
            r->melanin[t] = cm[k];
            r->hemoglobin[t] = chd[k];
            r->residual[t] = res[k];
            shade[t] = sh[k];
            within_seen += res[k] <= SKIN_UNMIX_GAMUT_DE;
            /* Teeth, hair, brows, a collar or background that the fitted
             * mesh covers are not skin: not measured, filled like holes. */
            if (!(mask[k] > 0.5f)) {
                r->coverage[t] = 0;
            } else {
                skin++;
                within += res[k] <= SKIN_UNMIX_GAMUT_DE;
            }
            k++;
        }
    free(pk);
    size_t outliers = reject_outliers(r, nt);
    r->outliers = outliers;
    r->inconsistent = r->chromaticity ? reject_inconsistent(r, shade, nt) : 0;
    outliers += r->inconsistent;
    free(shade);
    r->in_gamut = skin ? (double)within / skin : 0;
    r->in_gamut_seen = (double)within_seen / nm;
    r->skin_share = (double)skin / nm;
    r->coverage_share = nchart ? (double)(skin - outliers) / nchart : 0;
    t0 = cli_now();
    if (!o->no_fill) {
        float *maps[2] = { r->hemoglobin, r->melanin };
        char e2[256];
        rc = face_fill_holes(m, r->size, maps, 2, r->coverage, NULL, e2, sizeof e2);
        if (rc < 0) {
            snprintf(err, elen, "capture: %s", e2);
            return rc;
        }
        r->mirrored = (size_t)rc;
    }
    float *rw = NULL;
    char e3[512];
    if (region_weights(r->size, &rw, e3, sizeof e3) == 0) {
        for (int g = 0; g < CAP_NREGIONS; g++) {
            double sh_ = 0, sm = 0, sw = 0;
            for (size_t t = 0; t < nt; t++) {
                double wt = rw[nt * g + t];
                if (!(r->coverage[t] > 0) || !(wt > 0.3)) continue;
                sh_ += wt * r->hemoglobin[t];
                sm += wt * r->melanin[t];
                sw += wt;
            }
            r->region_hb[g] = sw > 0 ? sh_ / sw : NAN;
            r->region_mel[g] = sw > 0 ? sm / sw : NAN;
        }
        free(rw);
    } else {
        for (int g = 0; g < CAP_NREGIONS; g++) r->region_hb[g] = r->region_mel[g] = NAN;
    }
    r->t_fill = cli_now() - t0;
    return 0;
}

static int cap_alloc(cap_result *r, int size, cap_acc *acc, char *err, size_t elen)
{
    size_t nt = (size_t)size * size;
    r->size = size;
    r->hemoglobin = calloc(nt, sizeof(float));
    r->melanin = calloc(nt, sizeof(float));
    r->coverage = calloc(nt, sizeof(float));
    r->residual = calloc(nt, sizeof(float));
    r->albedo = calloc(nt * 3, sizeof(float));
    r->chart = calloc(nt, 1);
    acc->rgbw = calloc(nt * 3, sizeof(double));
    acc->wsum = calloc(nt, sizeof(double));
    if (!r->hemoglobin || !r->melanin || !r->coverage || !r->residual || !r->albedo || !r->chart || !acc->rgbw ||
        !acc->wsum) {
        snprintf(err, elen, "capture: out of memory for a %dx%d tile", size, size);
        return RIG_ENOMEM;
    }
    return 0;
}

static void apply_ccm(float *rgb, size_t n, const double ccm[9])
{
    for (size_t i = 0; i < n; i++) {
        float *p = rgb + 3 * i, q[3];
        for (int c = 0; c < 3; c++) q[c] = (float)(p[0] * ccm[c] + p[1] * ccm[3 + c] + p[2] * ccm[6 + c]);
        memcpy(p, q, sizeof q);
    }
}

int cap_run(const cap_opts *o, const char *const *photos, int n, const face_mesh *m, const skin_lut *lut,
            cap_result *out, char *err, size_t elen)
{
    memset(out, 0, sizeof *out);
    if (n < 1 || n > CAP_MAX_PHOTOS) {
        snprintf(err, elen, "capture: %d photos; 1 to %d", n, CAP_MAX_PHOTOS);
        return RIG_EINVAL;
    }
    double t_start = cli_now();
    cap_acc acc = { 0 };
    int rc = cap_alloc(out, o->size > 0 ? o->size : CAP_DEFAULT_SIZE, &acc, err, elen);
    double ccm[9] = { 1, 0, 0, 0, 1, 0, 0, 0, 1 };
    for (int i = 0; i < n && rc == 0; i++) {
        float *rgb = NULL;
        int w = 0, h = 0;
        double t0 = cli_now();
        rc = cap_read_photo(photos[i], &rgb, &w, &h, err, elen);
        if (rc < 0) break;
        if (o->chart) {
            if (i == 0) {
                cv_chart ch;
                char e2[512];
                if (cv_chart_fit(rgb, w, h, &ch, e2, sizeof e2) < 0) {
                    snprintf(err, elen, "%s: --chart: %s", photos[i], e2);
                    free(rgb);
                    rc = RIG_ENOTFOUND;
                    break;
                }
                memcpy(ccm, ch.ccm, sizeof ccm);
            }
            apply_ccm(rgb, (size_t)w * h, ccm);
        }
        out->photo[i].t_read = cli_now() - t0;
        out->nphotos = i + 1;
        rc = cap_photo_run(o, i, rgb, NULL, w, h, photos[i], m, out, &acc, err, elen);
        free(rgb);
    }
    if (rc == 0) rc = cap_finish(o, m, lut, out, &acc, err, elen);
    free(acc.rgbw);
    free(acc.wsum);
    out->t_total = cli_now() - t_start;
    if (rc < 0) cap_result_free(out);
    return rc;
}

int cap_run_rgb8(const cap_opts *o, const uint8_t *rgb8, int w, int h, const char *label, const face_mesh *m,
                 const skin_lut *lut, cap_result *out, char *err, size_t elen)
{
    memset(out, 0, sizeof *out);
    double t_start = cli_now();
    cap_acc acc = { 0 };
    size_t n = (size_t)w * h;
    float *rgb = malloc(sizeof(float) * 3 * n);
    int rc = rgb ? cap_alloc(out, o->size > 0 ? o->size : CAP_DEFAULT_SIZE, &acc, err, elen) : RIG_ENOMEM;
    if (!rgb) snprintf(err, elen, "%s: out of memory", label);
    if (rc == 0) {
        for (size_t i = 0; i < 3 * n; i++) rgb[i] = rig_srgb8_to_linear(rgb8[i]);
        rc = cap_check_colour(label, rgb, w, h, err, elen);
    }
    if (rc == 0) {
        out->nphotos = 1;
        rc = cap_photo_run(o, 0, rgb, rgb8, w, h, label, m, out, &acc, err, elen);
    }
    free(rgb);
    if (rc == 0) rc = cap_finish(o, m, lut, out, &acc, err, elen);
    free(acc.rgbw);
    free(acc.wsum);
    out->t_total = cli_now() - t_start;
    if (rc < 0) cap_result_free(out);
    return rc;
}

/* ---- the command ---- */

static const char capture_help[] =
    "usage: blush capture PHOTO... --out MAP.exr [--json] [--landmarks FILE ...] [--mesh FACE.gltf]\n"
    "                     [--size N] [--chart] [--preview P.png] [--model SHAPE_PREDICTOR.dat]\n"
    "                     [--no-shading] [--unmix auto|luminance|chromaticity] [--balance gamut|library]\n"
    "                     [--no-fill] [--quiet]\n"
    "\n"
    "Ordinary photographs of one actor (PNG/JPEG in sRGB, or linear OpenEXR; front, left,\n"
    "right) to one map file in the face's UV layout with channels hemoglobin, melanin,\n"
    "coverage (0: not seen, filled from the other side or smoothly; else the best\n"
    "cos(view angle) of the photos that saw the texel) and residual (ΔE2000 of the unmix),\n"
    "which `blush build`, `blush transfer` and `blush-client upload` take as it is.\n"
    "\n"
    "  --landmarks FILE  68 Multi-PIE landmarks of the photo in the same position (\"x y\"\n"
    "                    lines or a JSON array): skips the face detector; give one per photo\n"
    "  --size N          side of the map, 32-4096 (default 256)\n"
    "  --chart           a ColorChecker 24 in the first photo sets colour and exposure\n"
    "                    (blush unmix --chart); else white balance and exposure are fitted\n"
    "                    to the skin (--balance)\n"
    "  --preview P.png   each photo with the fitted mesh and landmarks (green: found, red:\n"
    "                    fitted) beside the captured albedo in UV (grey: not seen); the\n"
    "                    second photo's goes to P_2.png, and so on\n"
    "  --model FILE      dlib 68-point shape predictor (default " FD_DEFAULT_MODEL ",\n"
    "                    from libdlib-data; trained on iBUG 300-W: non-commercial terms)\n"
    "  --no-shading      do not divide out the estimated SH shading (for comparison)\n"
    "  --unmix MODE      luminance: fit brightness and chromaticity after the SH division;\n"
    "                    chromaticity: chromaticity only, a free brightness per texel;\n"
    "                    auto (default): luminance, or chromaticity where that fits more\n"
    "                    skin when luminance fits under 80 %% of it within 1 ΔE2000\n"
    "  --balance MODE    library (default): blush unmix --calibrate auto (prefers the\n"
    "                    camera's balance); gamut: where that leaves over a tenth of the\n"
    "                    skin out of gamut, the red and blue gains that put the most\n"
    "                    light-out texels within the skin model (for a tinted photo:\n"
    "                    more skin fits, but a right balance can be moved off too)\n"
    "  --no-fill         leave unseen texels at 0\n"
    "  --json            the report as JSON on stdout: per photo face box, landmarks,\n"
    "                    reprojection error, yaw/pitch/roll, covered share; coverage,\n"
    "                    in_gamut, regional hemoglobin and melanin\n"
    "\n"
    "See docs/CAPTURE.md.\n";

static int preview_name(const char *base, int i, char *buf, size_t len)
{
    if (i == 0) return snprintf(buf, len, "%s", base) >= (int)len ? -1 : 0;
    const char *dot = strrchr(base, '.');
    size_t stem = dot ? (size_t)(dot - base) : strlen(base);
    return snprintf(buf, len, "%.*s_%d%s", (int)stem, base, i + 1, dot ? dot : "") >= (int)len ? -1 : 0;
}

int cli_capture_main(int argc, char **argv)
{
    if (cli_wants_help(argc, argv)) {
        fputs(capture_help, stdout);
        return CLI_OK;
    }
    cap_opts o = { 0 };
    const char *photos[CAP_MAX_PHOTOS], *out = NULL, *preview = NULL, *mesh = NULL;
    int nph = 0, nlm = 0, json = 0;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        long l;
        if (!strcmp(a, "--out") && v) out = argv[++i];
        else if (!strcmp(a, "--preview") && v) preview = argv[++i];
        else if (!strcmp(a, "--mesh") && v) mesh = argv[++i];
        else if (!strcmp(a, "--model") && v) o.model = argv[++i];
        else if (!strcmp(a, "--landmarks") && v) {
            if (nlm >= CAP_MAX_PHOTOS) return cli_usage_error("capture", "more than %d --landmarks", CAP_MAX_PHOTOS);
            o.landmarks[nlm++] = argv[++i];
        } else if (!strcmp(a, "--size") && v) {
            if (cli_parse_int(argv[++i], 32, 4096, &l) < 0)
                return cli_usage_error("capture", "--size \"%s\" is not an integer in 32-4096", argv[i]);
            o.size = (int)l;
        } else if (!strcmp(a, "--chart")) o.chart = 1;
        else if (!strcmp(a, "--json")) json = 1;
        else if (!strcmp(a, "--no-shading")) o.no_shading = 1;
        else if (!strcmp(a, "--unmix") && v) {
            v = argv[++i];
            if (!strcmp(v, "auto")) o.unmix_mode = CAP_UNMIX_AUTO;
            else if (!strcmp(v, "luminance")) o.unmix_mode = CAP_UNMIX_LUMINANCE;
            else if (!strcmp(v, "chromaticity")) o.unmix_mode = CAP_UNMIX_CHROMATICITY;
            else return cli_usage_error("capture", "--unmix \"%s\" is not auto, luminance or chromaticity", v);
        }
        else if (!strcmp(a, "--balance") && v) {
            v = argv[++i];
            if (!strcmp(v, "gamut")) o.balance = CAP_BALANCE_GAMUT;
            else if (!strcmp(v, "library")) o.balance = CAP_BALANCE_LIBRARY;
            else return cli_usage_error("capture", "--balance \"%s\" is not gamut or library", v);
        }
        else if (!strcmp(a, "--no-fill")) o.no_fill = 1;
        else if (!strcmp(a, "--quiet")) cli_progress_quiet();
        else if (a[0] == '-' && a[1]) return cli_usage_error("capture", "unknown option \"%s\" (or it needs a value)", a);
        else {
            if (nph >= CAP_MAX_PHOTOS) return cli_usage_error("capture", "more than %d photos", CAP_MAX_PHOTOS);
            photos[nph++] = a;
        }
    }
    if (!nph || !out) return cli_usage_error("capture", "at least one photo and --out MAP.exr are required");
    if (nlm && nlm != nph)
        return cli_usage_error("capture", "%d --landmarks for %d photos: give one per photo, in order", nlm, nph);
    char err[1024];
    face_mesh *m = NULL;
    skin_lut *lut = NULL;
    cap_result r;
    memset(&r, 0, sizeof r);
    rig_error e;
    int rc = face_mesh_load(mesh ? mesh : face_mesh_default_path(), &m, err, sizeof err);
    if (rc < 0) {
        cli_error("capture: %s", err);
        return CLI_FAIL;
    }
    if (skin_lut_cached(SKIN_LUT_DEFAULT_SIZE, cli_pool(), &lut, NULL, &e) < 0) {
        cli_error("capture: %s", e.msg);
        face_mesh_free(m);
        return CLI_FAIL;
    }
    rc = cap_run(&o, photos, nph, m, lut, &r, err, sizeof err);
    if (rc < 0) {
        cli_error("capture: %s", err);
        goto done;
    }
    {
        rig_exr_channel ch[4] = { { "hemoglobin", r.hemoglobin }, { "melanin", r.melanin },
                                  { "coverage", r.coverage }, { "residual", r.residual } };
        /* rig_exr_write goes through a temporary and a rename: a failure
         * leaves no half-written map. */
        if (rig_exr_write(out, r.size, r.size, ch, 4, 0, &e) < 0) {
            cli_error("capture: %s", e.msg);
            rc = -1;
            goto done;
        }
    }
    if (preview) {
        for (int i = 0; i < r.nphotos && rc == 0; i++) {
            char pn[4096], tmp[4200];
            float *rgb = NULL;
            int w, h;
            float *wts = calloc((size_t)m->nshapes + 1, sizeof(float));
            if (!wts || preview_name(preview, i, pn, sizeof pn) < 0 || cap_read_photo(photos[i], &rgb, &w, &h, err, sizeof err) < 0) {
                free(wts);
                cli_error("capture: --preview %s: cannot prepare it", preview);
                rc = -1;
                break;
            }
            face_fit_weights(m, &r.photo[i].fit, wts, m->nshapes);
            snprintf(tmp, sizeof tmp, "%s.tmp", pn);
            rc = cap_write_preview(tmp, rgb, w, h, m, wts, &r.photo[i], &r, err, sizeof err);
            if (rc == 0 && rename(tmp, pn) != 0) {
                snprintf(err, sizeof err, "%.900s: cannot rename the preview into place", pn);
                rc = -1;
            }
            if (rc < 0) {
                remove(tmp);
                cli_error("capture: %s", err);
            }
            free(rgb);
            free(wts);
        }
        if (rc < 0) goto done;
    }
    if (json) {
        char *s = cap_report_json(&r);
        if (s) puts(s);
        free(s);
    } else {
        for (int i = 0; i < r.nphotos; i++) {
            const cap_photo *p = &r.photo[i];
            printf("%s: %dx%d, landmarks from %s, reprojection %.2f px rms (max %.2f), yaw %.1f pitch %.1f roll %.1f, "
                   "saw %.1f %% of the face tile\n",
                   p->path, p->w, p->h, p->detected ? "dlib" : "the file", p->fit.rms_px, p->fit.max_px, p->yaw,
                   p->pitch, p->roll, 100 * p->covered);
        }
        printf("%s: %dx%d, coverage %.1f %% (skin %.1f %% of the seen texels; %zu mirrored, the rest smoothly filled), in gamut %.1f %%, "
               "lips/forehead hemoglobin %.2f\n",
               out, r.size, r.size, 100 * r.coverage_share, 100 * r.skin_share, r.mirrored, 100 * r.in_gamut, r.region_hb[3] / r.region_hb[0]);
        printf("time: %.2f s (model load %.2f, unmix %.2f)\n", r.t_total, r.t_model, r.t_unmix);
    }
done:
    cap_result_free(&r);
    skin_lut_free(lut);
    face_mesh_free(m);
    return rc < 0 ? CLI_FAIL : CLI_OK;
}
