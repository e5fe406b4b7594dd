/* blush bench capture: one photo to maps, stage by stage (landmark model
 * load, detector, fit, projection, unmix, fill), and the inverse on a map
 * and on a video-sized frame, printed side by side with the unmix alone. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "capture.h"
#include "cli.h"
#include "synth.h"

static const char help[] =
    "usage: blush bench capture [--photo P] [--side N] [--size N] [--repeat N]\n"
    "\n"
    "Times `blush capture` of one photo scaled to N×N (default 1024; the photo default is\n"
    "data/portraits/obama_face.jpg, scaled up and padded) into an M×M tile (--size, default\n"
    "256): landmark model load, detector, fit, projection (with shading), unmix, hole\n"
    "fill; then `blush infer` on a 256² map (rig_infer alone) and on a video frame\n"
    "(capture at 64² with the white balance fixed, then rig_infer). Medians of --repeat\n"
    "runs (default 3).\n";

/* The photo scaled (bilinear) to side×side, keeping its aspect and padding
 * the sides with the edge column. */
static uint8_t *square(const float *rgb, int w, int h, int side)
{
    uint8_t *o = malloc((size_t)side * side * 3);
    if (!o) return NULL;
    double s = (double)side / (h > w ? h : w);
    int ow = (int)(w * s), oh = (int)(h * s), x0 = (side - ow) / 2, y0 = (side - oh) / 2;
    for (int y = 0; y < side; y++)
        for (int x = 0; x < side; x++) {
            int xx = x - x0, yy = y - y0;
            if (xx < 0) xx = 0;
            if (xx >= ow) xx = ow - 1;
            if (yy < 0) yy = 0;
            if (yy >= oh) yy = oh - 1;
            double fx = (xx + 0.5) / s - 0.5, fy = (yy + 0.5) / s - 0.5;
            if (fx < 0) fx = 0;
            if (fy < 0) fy = 0;
            if (fx > w - 1) fx = w - 1;
            if (fy > h - 1) fy = h - 1;
            int ix = (int)fx, iy = (int)fy, jx = ix + 1 < w ? ix + 1 : ix, jy = iy + 1 < h ? iy + 1 : iy;
            double ax = fx - ix, ay = fy - iy;
            for (int c = 0; c < 3; c++) {
                double v = (rgb[3 * ((size_t)iy * w + ix) + c] * (1 - ax) + rgb[3 * ((size_t)iy * w + jx) + c] * ax) *
                               (1 - ay) +
                           (rgb[3 * ((size_t)jy * w + ix) + c] * (1 - ax) + rgb[3 * ((size_t)jy * w + jx) + c] * ax) * ay;
                o[3 * ((size_t)y * side + x) + c] = rig_linear_to_srgb8((float)v);
            }
        }
    return o;
}

int cli_bench_capture_main(int argc, char **argv)
{
    if (cli_wants_help(argc, argv)) {
        fputs(help, stdout);
        return CLI_OK;
    }
    char photo_def[4096];
    snprintf(photo_def, sizeof photo_def, "%s/portraits/obama_face.jpg", rig_data_dir());
    const char *photo = photo_def;
    long side = 1024, size = 256, repeat = 3;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--photo") && v) photo = argv[++i];
        else if (!strcmp(a, "--side") && v) {
            if (cli_parse_int(argv[++i], 64, 4096, &side) < 0) return cli_usage_error("bench capture", "--side 64-4096");
        } else if (!strcmp(a, "--size") && v) {
            if (cli_parse_int(argv[++i], 32, 2048, &size) < 0) return cli_usage_error("bench capture", "--size 32-2048");
        } else if (!strcmp(a, "--repeat") && v) {
            if (cli_parse_int(argv[++i], 1, 100, &repeat) < 0) return cli_usage_error("bench capture", "--repeat 1-100");
        } else return cli_usage_error("bench capture", "unknown option \"%s\"", a);
    }
    char err[1024];
    float *rgb = NULL;
    int w, h, rc = CLI_FAIL;
    face_mesh *m = NULL;
    skin_lut *lut = NULL;
    rig_subject *s = NULL;
    uint8_t *img = NULL;
    float *map = NULL;
    rig_error e;
    if (cap_read_photo(photo, &rgb, &w, &h, err, sizeof err) < 0 ||
        face_mesh_load(face_mesh_default_path(), &m, err, sizeof err) < 0) {
        cli_error("bench capture: %s", err);
        goto done;
    }
    if (skin_lut_cached(SKIN_LUT_DEFAULT_SIZE, cli_pool(), &lut, NULL, &e) < 0) {
        cli_error("bench capture: %s", e.msg);
        goto done;
    }
    if (!(img = square(rgb, w, h, (int)side))) goto done;
    double t0 = cli_now();
    if (fd_load(NULL, err, sizeof err) < 0) {
        cli_error("bench capture: %s", err);
        goto done;
    }
    double t_load = cli_now() - t0;
    enum { N = 100 };
    double det[N], fit[N], proj[N], unmix[N], fill[N], total[N], mapinf[N], frame[N], tracked[N];
    cap_opts o = { .size = (int)size };
    cap_result r;
    for (int k = 0; k < repeat; k++) {
        if (cap_run_rgb8(&o, img, (int)side, (int)side, photo, m, lut, &r, err, sizeof err) < 0) {
            cli_error("bench capture: %s", err);
            goto done;
        }
        det[k] = r.photo[0].t_detect, fit[k] = r.photo[0].t_fit, proj[k] = r.photo[0].t_project;
        unmix[k] = r.t_unmix, fill[k] = r.t_fill, total[k] = r.t_total;
        if (k + 1 < repeat) cap_result_free(&r);
    }
    /* A video frame: 64² tile, white balance, exposure and unmix mode of
     * the photo (blush infer keeps the first frame's). */
    cap_opts vo = { .size = 64, .fixed_colour = 1, .exposure = r.exposure,
                    .unmix_mode = r.chromaticity ? CAP_UNMIX_CHROMATICITY : CAP_UNMIX_LUMINANCE };
    memcpy(vo.gains, r.gains, sizeof vo.gains);
    cap_result_free(&r);
    cli_synth_params sp = { .size = 256, .seed = 3 };
    cli_synth_maps sm;
    if (cli_synth_generate(&sp, &sm, err, sizeof err) < 0) {
        cli_error("bench capture: %s", err);
        goto done;
    }
    rig_target tg[CLI_SYNTH_NTARGETS];
    for (int i = 0; i < CLI_SYNTH_NTARGETS; i++) tg[i] = (rig_target){ cli_synth_target_names[i], &sm.targets[i] };
    rig_build_params bp = { .name = "bench" };
    int brc = rig_subject_build(&sm.hemoglobin, &sm.melanin, tg, CLI_SYNTH_NTARGETS, &bp, cli_pool(), &s, &e);
    cli_synth_maps_free(&sm);
    if (brc < 0) {
        cli_error("bench capture: %s", e.msg);
        goto done;
    }
    map = malloc(sizeof(float) * 256 * 256);
    rig_state st;
    rig_state_init(&st);
    rig_state_set(&st, "anger", 0.6f, &e);
    if (!map || rig_eval(s, &st, cli_pool(), map, &e) < 0) goto done;
    rig_infer_result ir;
    for (int k = 0; k < repeat; k++) {
        double a = cli_now();
        if (rig_infer(s, map, NULL, 256, 256, cli_pool(), &ir, &e) < 0) {
            cli_error("bench capture: %s", e.msg);
            goto done;
        }
        mapinf[k] = cli_now() - a;
        a = cli_now();
        if (cap_run_rgb8(&vo, img, (int)side, (int)side, "frame", m, lut, &r, err, sizeof err) < 0 ||
            rig_infer(s, r.hemoglobin, r.coverage, r.size, r.size, cli_pool(), &ir, &e) < 0) {
            cli_error("bench capture: frame: %s", err);
            goto done;
        }
        double box[4];
        memcpy(box, r.photo[0].box, sizeof box);
        cap_result_free(&r);
        frame[k] = cli_now() - a;
        /* The frames after a detected one: landmarks in the last box
         * (blush infer's tracking), no detector. */
        vo.track_box = box;
        a = cli_now();
        if (cap_run_rgb8(&vo, img, (int)side, (int)side, "frame", m, lut, &r, err, sizeof err) < 0 ||
            rig_infer(s, r.hemoglobin, r.coverage, r.size, r.size, cli_pool(), &ir, &e) < 0) {
            cli_error("bench capture: tracked frame: %s", err);
            goto done;
        }
        tracked[k] = cli_now() - a;
        if (k + 1 == repeat)
            printf("tracked frame: landmarks %.1f ms, fit %.1f, projection %.1f, unmix %.1f, fill %.1f, capture %.1f\n",
                   1e3 * r.photo[0].t_detect, 1e3 * r.photo[0].t_fit, 1e3 * r.photo[0].t_project, 1e3 * r.t_unmix,
                   1e3 * r.t_fill, 1e3 * r.t_total);
        cap_result_free(&r);
        vo.track_box = NULL;
    }
    int n = (int)repeat;
    double T = cli_median(total, n), U = cli_median(unmix, n);
    printf("capture of one %ldx%ld photo into a %ldx%ld tile (medians of %d; %d threads)\n", side, side, size, size, n,
           rig_pool_threads(cli_pool()));
    printf("  landmark model load   %8.1f ms  (once per process)\n", 1e3 * t_load);
    printf("  detector + landmarks  %8.1f ms  %5.1f %% of capture\n", 1e3 * cli_median(det, n),
           100 * cli_median(det, n) / T);
    printf("  fit (solvePnP + LM)   %8.1f ms  %5.1f %%\n", 1e3 * cli_median(fit, n), 100 * cli_median(fit, n) / T);
    printf("  projection + shading  %8.1f ms  %5.1f %%\n", 1e3 * cli_median(proj, n), 100 * cli_median(proj, n) / T);
    printf("  unmix (calibrated)    %8.1f ms  %5.1f %%\n", 1e3 * U, 100 * U / T);
    printf("  hole fill + regions   %8.1f ms  %5.1f %%\n", 1e3 * cli_median(fill, n), 100 * cli_median(fill, n) / T);
    printf("  capture total         %8.1f ms  (target 3000 ms: %s; without the unmix %.1f ms, %.2fx the unmix alone)\n",
           1e3 * T, T <= 3.0 ? "met" : "missed", 1e3 * (T - U), T / U);
    printf("infer on a 256x256 map  %8.2f ms  (target 20 ms: %s)\n", 1e3 * cli_median(mapinf, n),
           cli_median(mapinf, n) <= 0.020 ? "met" : "missed");
    printf("infer on a video frame  %8.1f ms  (64x64 tile, colour fixed; target 100 ms: %s)\n",
           1e3 * cli_median(frame, n), cli_median(frame, n) <= 0.100 ? "met" : "missed");
    printf("  tracked (no detector) %8.1f ms  (the frames between detections; target 100 ms: %s; %.2fx the first)\n",
           1e3 * cli_median(tracked, n), cli_median(tracked, n) <= 0.100 ? "met" : "missed",
           cli_median(tracked, n) / cli_median(frame, n));
    rc = CLI_OK;
done:
    free(rgb);
    free(img);
    free(map);
    rig_subject_free(s);
    skin_lut_free(lut);
    face_mesh_free(m);
    return rc;
}
