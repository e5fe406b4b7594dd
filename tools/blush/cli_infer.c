/* `blush infer`: the state (basis weights, global scale) back from an
 * observed hemoglobin map, from photos (through capture) or from a video,
 * frame by frame into a take that `blush-client play` replays. Two cues:
 * colour (rig_infer on the captured hemoglobin) and deformation (the
 * landmark fit's blend shapes as ARKit curves through the curve -> emotion
 * table of blushd, srv_emotion_eval). docs/MODEL.md section 8. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "capture.h"
#include "cli.h"

static const char infer_help[] =
    "usage: blush infer SUBJECT.exr MAP.exr|PHOTO...|VIDEO [--json] [--take OUT.csv]\n"
    "                   [--emotion-map FILE.csv] [--size N] [--landmarks FILE ...] [--mesh FACE.gltf]\n"
    "                   [--cue colour|deformation|combined] [--frames N] [--no-baseline]\n"
    "                   [--parsimony P] [--no-track] [--reference REST.png] [--quiet]\n"
    "\n"
    "The weights and global scale that best explain what is observed, under SUBJECT's own\n"
    "basis (docs/MODEL.md section 8):\n"
    "  MAP.exr     a map file with a hemoglobin channel (coverage, when present, weights\n"
    "              the texels; 0 is left out); resampled to the subject's size\n"
    "  PHOTO...    PNG/JPEG photos of the face: captured first (blush capture), then the\n"
    "              colour fit; the landmark fit's blend shapes give the deformation cue\n"
    "  VIDEO       a video file or an image sequence (frame_%06d.png): every frame is one\n"
    "              row of the take\n"
    "\n"
    "  --take OUT.csv    rows t,<basis>...,global_scale (the timeline `blush-client play`\n"
    "                    replays onto any rig), from the --cue estimate (default combined)\n"
    "  --emotion-map F   the curve -> emotion table (the CSV blushd's --emotion-map reads;\n"
    "                    default <data>/emotion_map.csv)\n"
    "  --size N          capture size for photos and frames (default 128; 64 for video)\n"
    "  --frames N        at most N video frames\n"
    "  --no-baseline     video: keep the first frame's blend shapes (by default the take\n"
    "                    starts on the rest face, and its fitted shapes are taken off\n"
    "                    every frame's before the emotion table)\n"
    "  --no-track        video: run the face detector on every frame (by default it runs\n"
    "                    every 30 frames, and the landmarks follow the previous frame's)\n"
    "  --parsimony P     keep the fewest bases whose fit's residual sum of squares is within\n"
    "                    P times the map's of the full fit's (default 0.002 for photos and\n"
    "                    video, 0 for maps: every basis)\n"
    "  --reference REST  photos: a photo of the same actor at rest, taken with the same\n"
    "                    camera and light; its white balance, exposure and unmix mode\n"
    "                    hold for the photos (a per-photo balance takes part of a flush\n"
    "                    for a tint), and its fitted blend shapes are the baseline taken\n"
    "                    off theirs, as the first frame is for a video\n"
    "  --json            the report as JSON: colour, deformation, combined\n";

typedef struct infer_est {
    int n;
    char names[RIG_MAX_BASES][RIG_NAME_MAX];
    float colour[RIG_MAX_BASES], deform[RIG_MAX_BASES], combined[RIG_MAX_BASES];
    int has_deform[RIG_MAX_BASES];
    float scale;
    rig_infer_result fit;
    int have_colour, have_deform;
} infer_est;

static int has_ext(const char *s, const char *e)
{
    size_t a = strlen(s), b = strlen(e);
    return a >= b && !strcasecmp(s + a - b, e);
}

/* Frames between two runs of the face detector in a video. */
#define INFER_REDETECT 30

/* Bounding box (left, top, width, height) of 68 landmarks. */
static void lm_bbox(const double lm[FACE_MESH_LANDMARKS][2], double b[4])
{
    double x0 = INFINITY, y0 = INFINITY, x1 = -INFINITY, y1 = -INFINITY;
    for (int i = 0; i < FACE_MESH_LANDMARKS; i++) {
        x0 = fmin(x0, lm[i][0]);
        x1 = fmax(x1, lm[i][0]);
        y0 = fmin(y0, lm[i][1]);
        y1 = fmax(y1, lm[i][1]);
    }
    b[0] = x0, b[1] = y0, b[2] = fmax(x1 - x0, 1), b[3] = fmax(y1 - y0, 1);
}

static void estimate_deformation(const face_mesh *m, const face_emotion_table *em, const float *shape_w, infer_est *e)
{
    float curves[FACE_ARKIT_NCURVES], emo[FACE_EMOTION_MAX];
    face_shapes_to_curves(m, shape_w, curves);
    face_emotion_eval(em, curves, emo);
    for (int b = 0; b < e->n; b++)
        for (int k = 0; k < em->n; k++)
            if (!strcmp(em->name[k], e->names[b])) {
                e->deform[b] = emo[k];
                e->has_deform[b] = 1;
            }
    e->have_deform = 1;
}

/* Colour and deformation averaged where both speak; colour alone for the
 * bases no face movement shows (exercise, alcohol). */
static void combine(infer_est *e)
{
    for (int b = 0; b < e->n; b++)
        e->combined[b] = e->have_colour && e->have_deform && e->has_deform[b] ? 0.5f * (e->colour[b] + e->deform[b])
                         : e->have_colour                                   ? e->colour[b]
                                                                            : e->deform[b];
}

static int infer_colour(const rig_subject *s, const float *hb, const float *cov, int w, int h, double parsimony,
                        infer_est *e, char *err, size_t elen)
{
    rig_error re;
    rig_infer_opts io = { .parsimony = parsimony };
    if (rig_infer_ex(s, hb, cov, w, h, cli_pool(), &io, &e->fit, &re) < 0) {
        snprintf(err, elen, "%s", re.msg);
        return -1;
    }
    for (int b = 0; b < e->n; b++) e->colour[b] = e->fit.state.weights[b];
    e->scale = e->fit.state.global_scale;
    e->have_colour = 1;
    return 0;
}

static void print_row(FILE *f, const char *label, const infer_est *e, const float *v, int with_scale)
{
    fprintf(f, "%-12s", label);
    for (int b = 0; b < e->n; b++)
        if (v[b] >= 0.005f) fprintf(f, " %s=%.3f", e->names[b], v[b]);
    if (with_scale) fprintf(f, "  global_scale=%.3f", e->scale);
    fputc('\n', f);
}

static void print_json_weights(FILE *f, const infer_est *e, const float *v, const int *mask)
{
    fputc('{', f);
    int first = 1;
    for (int b = 0; b < e->n; b++) {
        if (mask && !mask[b]) continue;
        fprintf(f, "%s\"%s\": %.5f", first ? "" : ", ", e->names[b], v[b]);
        first = 0;
    }
    fputc('}', f);
}

static int dominant(const infer_est *e, const float *v)
{
    int d = -1;
    float best = 0;
    for (int b = 0; b < e->n; b++)
        if (v[b] > best) best = v[b], d = b;
    return d;
}

static void report(const infer_est *e, int json, const char *source)
{
    int dc = dominant(e, e->colour), dd = dominant(e, e->deform), dm = dominant(e, e->combined);
    if (json) {
        printf("{\"source\": \"%s\", ", source);
        if (e->have_colour) {
            printf("\"colour\": {\"weights\": ");
            print_json_weights(stdout, e, e->colour, NULL);
            printf(", \"products\": {");
            for (int b = 0; b < e->n; b++) printf("%s\"%s\": %.5f", b ? ", " : "", e->names[b], e->fit.product[b]);
            printf("}");
            printf(", \"global_scale\": %.5f, \"dominant\": \"%s\", \"texels\": %zu, \"rms\": %.6g, "
                   "\"rel_rms\": %.5f, \"normalised\": %s, \"condition\": %.4g, \"resampled\": %s}",
                   e->scale, dc >= 0 ? e->names[dc] : "", e->fit.texels, e->fit.rms, e->fit.rel_rms,
                   e->fit.normalised ? "true" : "false", e->fit.cond, e->fit.resampled ? "true" : "false");
        } else {
            printf("\"colour\": null");
        }
        if (e->have_deform) {
            printf(", \"deformation\": {\"weights\": ");
            print_json_weights(stdout, e, e->deform, e->has_deform);
            printf(", \"dominant\": \"%s\"}", dd >= 0 ? e->names[dd] : "");
        } else {
            printf(", \"deformation\": null");
        }
        printf(", \"combined\": {\"weights\": ");
        print_json_weights(stdout, e, e->combined, NULL);
        printf(", \"global_scale\": %.5f, \"dominant\": \"%s\"}}\n", e->have_colour ? e->scale : 1.0,
               dm >= 0 ? e->names[dm] : "");
        return;
    }
    printf("%s:\n", source);
    if (e->have_colour) {
        print_row(stdout, "  colour", e, e->colour, 1);
        printf("              (%zu texels, residual %.2f %% of the map%s)\n", e->fit.texels, 100 * e->fit.rel_rms,
               e->fit.normalised ? ", weights summed above 1 and were normalised" : "");
    }
    if (e->have_deform) print_row(stdout, "  deformation", e, e->deform, 0);
    print_row(stdout, "  combined", e, e->combined, e->have_colour);
}

static const float *pick_cue(const infer_est *e, int cue)
{
    return cue == 1 ? e->colour : cue == 2 ? e->deform : e->combined;
}

static void take_row(FILE *f, double t, const infer_est *e, int cue)
{
    const float *v = pick_cue(e, cue);
    fprintf(f, "%.4f", t);
    for (int b = 0; b < e->n; b++) fprintf(f, ",%.4f", v[b]);
    fprintf(f, ",%.4f\n", cue == 2 || !e->have_colour ? 1.0 : e->scale);
}

static FILE *take_open(const char *path, const infer_est *e, char *tmp, size_t tl)
{
    snprintf(tmp, tl, "%s.tmp", path);
    FILE *f = fopen(tmp, "w");
    if (!f) return NULL;
    fprintf(f, "# blush infer: the state read back frame by frame (docs/MODEL.md section 8)\nt");
    for (int b = 0; b < e->n; b++) fprintf(f, ",%s", e->names[b]);
    fprintf(f, ",global_scale\n");
    return f;
}

static int take_close(FILE *f, const char *tmp, const char *path)
{
    int bad = ferror(f);
    if (fclose(f) != 0 || bad || rename(tmp, path) != 0) {
        remove(tmp);
        cli_error("infer: cannot write %s", path);
        return -1;
    }
    return 0;
}

int cli_infer_main(int argc, char **argv)
{
    if (cli_wants_help(argc, argv)) {
        fputs(infer_help, stdout);
        return CLI_OK;
    }
    const char *subj = NULL, *inputs[CAP_MAX_PHOTOS], *take = NULL, *emap = NULL, *mesh = NULL, *reference = NULL;
    int nin = 0, json = 0, cue = 0, nlm = 0, baseline = 1, track = 1;
    long size = 0, max_frames = 100000;
    /* Parsimony (rig_infer_ex): off for maps (an exact map from blush eval
     * is fitted exactly), on for photos and frames, whose captured map
     * has a few % of noise for overlapping bases to share out. */
    double map_parsimony = 0, photo_parsimony = 0.002;
    cap_opts o = { 0 };
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--json")) json = 1;
        else if (!strcmp(a, "--take") && v) take = argv[++i];
        else if (!strcmp(a, "--emotion-map") && v) emap = argv[++i];
        else if (!strcmp(a, "--mesh") && v) mesh = argv[++i];
        else if (!strcmp(a, "--landmarks") && v) {
            if (nlm >= CAP_MAX_PHOTOS) return cli_usage_error("infer", "more than %d --landmarks", CAP_MAX_PHOTOS);
            o.landmarks[nlm++] = argv[++i];
        } else if (!strcmp(a, "--size") && v) {
            if (cli_parse_int(argv[++i], 32, 4096, &size) < 0)
                return cli_usage_error("infer", "--size \"%s\" is not an integer in 32-4096", argv[i]);
        } else if (!strcmp(a, "--frames") && v) {
            if (cli_parse_int(argv[++i], 1, 1000000, &max_frames) < 0)
                return cli_usage_error("infer", "--frames \"%s\" is not a positive integer", argv[i]);
        } else if (!strcmp(a, "--cue") && v) {
            v = argv[++i];
            if (!strcmp(v, "combined")) cue = 0;
            else if (!strcmp(v, "colour")) cue = 1;
            else if (!strcmp(v, "deformation")) cue = 2;
            else return cli_usage_error("infer", "--cue \"%s\" is not colour, deformation or combined", v);
        } else if (!strcmp(a, "--parsimony") && v) {
            char *end;
            double pv = strtod(argv[++i], &end);
            if (*end || end == argv[i] || !(pv >= 0 && pv <= 1))
                return cli_usage_error("infer", "--parsimony \"%s\" is not a number in 0-1", argv[i]);
            map_parsimony = photo_parsimony = pv;
        } else if (!strcmp(a, "--no-baseline")) baseline = 0;
        else if (!strcmp(a, "--no-track")) track = 0;
        else if (!strcmp(a, "--reference") && v) reference = argv[++i];
        else if (!strcmp(a, "--quiet")) cli_progress_quiet();
        else if (a[0] == '-' && a[1]) return cli_usage_error("infer", "unknown option \"%s\" (or it needs a value)", a);
        else if (!subj) subj = a;
        else {
            if (nin >= CAP_MAX_PHOTOS) return cli_usage_error("infer", "more than %d inputs", CAP_MAX_PHOTOS);
            inputs[nin++] = a;
        }
    }
    if (!subj || !nin) return cli_usage_error("infer", "a subject and a map, photos or a video are required");
    /* A printf pattern (frame_%06d.png) is an image sequence, a video. */
    int pattern = strchr(inputs[0], '%') != NULL;
    int kind_map = !pattern && has_ext(inputs[0], ".exr");
    int kind_photo = !pattern && (has_ext(inputs[0], ".png") || has_ext(inputs[0], ".jpg") || has_ext(inputs[0], ".jpeg"));
    int kind_video = !kind_map && !kind_photo;
    if ((kind_map || kind_video) && nin > 1)
        return cli_usage_error("infer", "one map or one video at a time (photos may be several)");
    if (nlm && nlm != nin) return cli_usage_error("infer", "%d --landmarks for %d photos: one per photo", nlm, nin);
    if (reference && !kind_photo) return cli_usage_error("infer", "--reference is for photos (a video's first frame is its own)");
    if (reference && nlm) return cli_usage_error("infer", "--reference with --landmarks: not supported (the rest photo's landmarks are found)");
    rig_error re;
    rig_subject *s = NULL;
    if (rig_subject_read(subj, &s, &re) < 0) {
        cli_error("infer: %s", re.msg);
        return CLI_FAIL;
    }
    infer_est e;
    memset(&e, 0, sizeof e);
    e.n = s->nbases;
    for (int b = 0; b < e.n; b++) memcpy(e.names[b], s->basis_names[b], RIG_NAME_MAX);
    face_emotion_table em;
    char err[1024];
    int rc = 0;
    face_mesh *m = NULL;
    skin_lut *lut = NULL;
    char defmap[4096];
    if (!emap) {
        snprintf(defmap, sizeof defmap, "%s/emotion_map.csv", rig_data_dir());
        emap = defmap;
    }
    if (face_emotion_table_load(emap, &em, err, sizeof err) < 0) {
        cli_error("infer: %s", err);
        rig_subject_free(s);
        return CLI_FAIL;
    }
    if (kind_map) {
        /* blush eval does not clamp H above: a neutral near the top of the
         * range under a basis' scale (up to RIG_DEFAULT_SCALE_MAX) and the
         * global scale gives values over 1, which the fit must take as
         * eval wrote them. */
        rig_channel_req req[2] = { { "hemoglobin", 0, 0, RIG_DEFAULT_SCALE_MAX * RIG_GLOBAL_SCALE_MAX },
                                   { "coverage", 1, 0, 1 } };
        rig_map mp[2];
        if (rig_exr_read_channels(inputs[0], req, 2, mp, &re) < 0) {
            cli_error("infer: %s", re.msg);
            rc = -1;
        } else {
            rc = infer_colour(s, mp[0].data, mp[1].data, mp[0].width, mp[0].height, map_parsimony, &e, err, sizeof err);
            if (rc < 0) cli_error("infer: %s: %s", inputs[0], err);
            rig_map_free(&mp[0]);
            rig_map_free(&mp[1]);
        }
        if (rc == 0) {
            combine(&e);
            report(&e, json, inputs[0]);
        }
    } else {
        if (face_mesh_load(mesh ? mesh : face_mesh_default_path(), &m, err, sizeof err) < 0 ||
            skin_lut_cached(SKIN_LUT_DEFAULT_SIZE, cli_pool(), &lut, NULL, &re) < 0) {
            cli_error("infer: %s", m ? re.msg : err);
            rc = -1;
            goto done;
        }
        o.size = (int)(size ? size : kind_video ? 64 : 128);
        o.quiet = 1;
        float *fw = calloc((size_t)m->nshapes + 1, sizeof(float));
        if (!fw) {
            rc = -1;
            goto done;
        }
        if (kind_photo) {
            cap_result r;
            float *fw0 = NULL;
            if (reference) {
                /* The rest photo first: its colour calibration and unmix
                 * mode are fixed for the photos, its shapes kept. */
                cap_result r0;
                const char *ref[1] = { reference };
                rc = cap_run(&o, ref, 1, m, lut, &r0, err, sizeof err);
                if (rc < 0) {
                    cli_error("infer: --reference %s", err);
                    free(fw);
                    goto done;
                }
                if (o.unmix_mode == CAP_UNMIX_AUTO)
                    o.unmix_mode = r0.chromaticity ? CAP_UNMIX_CHROMATICITY : CAP_UNMIX_LUMINANCE;
                o.fixed_colour = 1;
                memcpy(o.gains, r0.gains, sizeof o.gains);
                o.exposure = r0.exposure;
                fw0 = calloc((size_t)m->nshapes + 1, sizeof(float));
                if (fw0) face_fit_weights(m, &r0.photo[0].fit, fw0, m->nshapes);
                cap_result_free(&r0);
                if (!fw0) {
                    cli_error("infer: out of memory");
                    rc = -1;
                    free(fw);
                    goto done;
                }
            }
            rc = cap_run(&o, inputs, nin, m, lut, &r, err, sizeof err);
            if (rc < 0) {
                cli_error("infer: %s", err);
            } else {
                rc = infer_colour(s, r.hemoglobin, r.coverage, r.size, r.size, photo_parsimony, &e, err, sizeof err);
                if (rc < 0) cli_error("infer: %s: %s", inputs[0], err);
                face_fit_weights(m, &r.photo[0].fit, fw, m->nshapes);
                for (int k = 0; fw0 && k < m->nshapes; k++) fw[k] = fw[k] > fw0[k] ? fw[k] - fw0[k] : 0;
                estimate_deformation(m, &em, fw, &e);
                combine(&e);
                if (rc == 0) report(&e, json, inputs[0]);
                cap_result_free(&r);
            }
            free(fw0);
            if (rc == 0 && take) {
                char tmp[4200];
                FILE *f = take_open(take, &e, tmp, sizeof tmp);
                if (!f) {
                    cli_error("infer: cannot create %s", take);
                    rc = -1;
                } else {
                    take_row(f, 0, &e, cue);
                    rc = take_close(f, tmp, take);
                }
            }
        } else {
            cv_video *v = NULL;
            double fps = 0;
            if (cv_video_open(inputs[0], &v, &fps, err, sizeof err) < 0) {
                cli_error("infer: %s", err);
                rc = -1;
                free(fw);
                goto done;
            }
            if (!(fps > 0)) fps = 30;
            char tmp[4200];
            FILE *f = take ? take_open(take, &e, tmp, sizeof tmp) : NULL;
            if (take && !f) {
                cli_error("infer: cannot create %s", take);
                rc = -1;
            }
            int frame = 0;
            double t_sum = 0, tbox[4] = { 0 }, rel[4] = { 0 };
            float *fw0 = calloc((size_t)m->nshapes + 1, sizeof(float));
            if (!fw0) rc = -1;
            while (rc == 0 && frame < max_frames) {
                uint8_t *rgb8 = NULL;
                int w, h;
                int got = cv_video_read(v, &rgb8, &w, &h, err, sizeof err);
                if (got <= 0) {
                    if (got < 0) {
                        cli_error("infer: %s", err);
                        rc = -1;
                    }
                    break;
                }
                char label[4200];
                snprintf(label, sizeof label, "%s frame %d", inputs[0], frame);
                double t0 = cli_now();
                cap_result r;
                /* Tracking: after a detected frame the landmarks are placed
                 * in the box the previous frame's landmarks give (the
                 * detector's box in their frame, as the last detection
                 * had it), and the detector runs again every
                 * INFER_REDETECT frames and wherever tracking fails. */
                o.track_box = track && frame % INFER_REDETECT ? tbox : NULL;
                rc = cap_run_rgb8(&o, rgb8, w, h, label, m, lut, &r, err, sizeof err);
                if (rc < 0 && o.track_box) {
                    o.track_box = NULL;
                    rc = cap_run_rgb8(&o, rgb8, w, h, label, m, lut, &r, err, sizeof err);
                }
                free(rgb8);
                if (rc == 0 && track) {
                    double lb[4];
                    lm_bbox(r.photo[0].lm, lb);
                    if (!o.track_box) /* detected: the box in the landmarks' frame */
                        for (int i = 0; i < 2; i++) {
                            rel[i] = (r.photo[0].box[i] - lb[i]) / lb[2 + i];
                            rel[2 + i] = r.photo[0].box[2 + i] / lb[2 + i];
                        }
                    for (int i = 0; i < 2; i++) {
                        tbox[i] = lb[i] + rel[i] * lb[2 + i];
                        tbox[2 + i] = rel[2 + i] * lb[2 + i];
                    }
                }
                if (rc < 0) {
                    cli_error("infer: %s", err);
                    break;
                }
                /* The first frame's white balance and exposure hold for
                 * the take: one camera, one light, and no per-frame drift. */
                if (frame == 0) {
                    /* The unmix mode auto chose as well: auto tries
                     * luminance first and then chromaticity, twice the
                     * unmix on every frame after. */
                    if (o.unmix_mode == CAP_UNMIX_AUTO)
                        o.unmix_mode = r.chromaticity ? CAP_UNMIX_CHROMATICITY : CAP_UNMIX_LUMINANCE;
                    o.fixed_colour = 1;
                    memcpy(o.gains, r.gains, sizeof o.gains);
                    o.exposure = r.exposure;
                }
                memset(e.colour, 0, sizeof e.colour);
                rc = infer_colour(s, r.hemoglobin, r.coverage, r.size, r.size, photo_parsimony, &e, err, sizeof err);
                face_fit_weights(m, &r.photo[0].fit, fw, m->nshapes);
                /* The take starts on the actor's rest face: what the fit
                 * reads there (the detector's markup is not the mesh's, so
                 * a rest face fits a little smile and frown) is the
                 * baseline taken off every frame, shape by shape. */
                if (baseline) {
                    if (frame == 0) memcpy(fw0, fw, sizeof(float) * (size_t)m->nshapes);
                    for (int k = 0; k < m->nshapes; k++) fw[k] = fw[k] > fw0[k] ? fw[k] - fw0[k] : 0;
                }
                estimate_deformation(m, &em, fw, &e);
                combine(&e);
                cap_result_free(&r);
                if (rc < 0) {
                    cli_error("infer: %s: %s", label, err);
                    break;
                }
                t_sum += cli_now() - t0;
                if (f) take_row(f, frame / fps, &e, cue);
                if (json) report(&e, 1, label);
                frame++;
            }
            cv_video_close(v);
            free(fw0);
            if (f) {
                if (rc == 0) rc = take_close(f, tmp, take);
                else {
                    fclose(f);
                    remove(tmp);
                }
            }
            if (rc == 0 && frame == 0) {
                cli_error("infer: %s: no frames", inputs[0]);
                rc = -1;
            }
            if (rc == 0 && !json)
                printf("%s: %d frames at %.3g fps, %.0f ms per frame%s%s\n", inputs[0], frame, fps,
                       1e3 * t_sum / frame, take ? ", take " : "", take ? take : "");
        }
        free(fw);
    }
done:
    skin_lut_free(lut);
    face_mesh_free(m);
    rig_subject_free(s);
    return rc < 0 ? CLI_FAIL : CLI_OK;
}
