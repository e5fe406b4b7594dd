/* blush render: offline frames from the renderer (docs/RENDER.md). */
#include "cli.h"

#include <stdlib.h>
#include <string.h>

#include "rnd.h"

static const char render_help[] =
    "usage: blush render SUBJECT.exr [--set NAME=W ...] [--global-scale G] [--size WxH]\n"
    "                    [--heads N] [--yaw DEG] [--pitch DEG] [--distance M] [--fov DEG]\n"
    "                    [--no-sss] [--no-specular] [--sss-width X] [--sss-taps N] [--exposure X]\n"
    "                    [--uv hemoglobin|albedo] [--platform auto|device|surfaceless|default]\n"
    "                    [--mesh FACE.gltf] [--expressions FILE.json] [--curves TAKE.csv [--frame N]]\n"
    "                    [--chart] [--tonemap neutral|filmic] [--msaa 1|2|4] [--show lit|albedo|occlusion]\n"
    "                    [--parts EYES_MOUTH.gltf | --no-parts] [--rig-sampling vertex|fragment]\n"
    "                    --out FRAME.png|.exr\n"
    "\n"
    "Renders the face mesh with the subject's appearance rig on EGL without a window system\n"
    "(the EGL device platform where a GPU driver offers one, Mesa's surfaceless llvmpipe\n"
    "otherwise; the choice and GL_RENDERER are logged on stderr).\n"
    "\n"
    "  --set NAME=W      a basis weight; emotions also drive the expression blend shapes\n"
    "                    (docs/RENDER.md lists the mapping); exercise, alcohol and\n"
    "                    --global-scale change colour only\n"
    "  --size WxH        frame size (default 512x512, or 1600x480 with --heads 5)\n"
    "  --heads N         N heads in a row (1-8); --heads 5 without --set is the paper's\n"
    "                    figure 1: sad smile, anger (g 1.27), neutral, fear (g 0.81), disgust\n"
    "  --yaw/--pitch     camera orbit in degrees; --distance in metres (default: fit)\n"
    "  --no-sss          skip the subsurface-scattering passes\n"
    "  --sss-taps N      samples per 1-D scattering pass, odd, 3..33 (default 17)\n"
    "  --no-specular     skip the specular term\n"
    "  --uv CONTENT      UV-space mode: the GPU's hemoglobin map (or albedo) at the\n"
    "                    subject's size, for comparing with `blush eval` pixel for pixel;\n"
    "                    .exr gets float channels, .png an 8-bit preview\n"
    "  --out FILE        .png: display sRGB; .exr: the same frame decoded to linear R,G,B\n"
    "  --chart           a 24-patch ColorChecker beside the heads, through the same lights\n"
    "                    and tone map (a surface facing the camera gets irradiance 1)\n"
    "  --tonemap T       neutral (Khronos PBR Neutral, keeps base colours; default) or filmic\n"
    "  --msaa N          anti-aliasing samples per pixel (default 4; 1 is off)\n"
    "  --show albedo     the skin model's colour alone, no light: compare with a lit frame;\n"
    "                    occlusion: the specular occlusion of cavities (white: none)\n"
    "  --parts FILE      eyes and mouth (default data/face/ict_eyes_mouth.gltf when present);\n"
    "                    --no-parts draws the skin alone\n"
    "  --rig-sampling S  where the rig's low-frequency basis is sampled: vertex (default,\n"
    "                    interpolated across triangles) or fragment (bilinear per pixel, as\n"
    "                    `blush eval`; a reference, 4-5 % slower on llvmpipe)\n"
    "  --curves TAKE.csv face-tracking curves (a Live Link Face take: Timecode,BlendShapeCount,\n"
    "                    <ARKit names>) drive the blend shapes (instead of the emotions) and\n"
    "                    turn the head; a one-row take is one frame, a longer one writes\n"
    "                    OUT_NNNNNN.png per row, --frame N just row N (PNG only)\n";

/* cli_render_curves.c */
int cli__render_curves(rnd_renderer *r, const rig_subject *s, const rig_state *st, const rnd_view *view,
                       const char *take, int frame, const char *outp, char *msg, size_t msglen);

static int has_suffix(const char *s, const char *suf)
{
    size_t n = strlen(s), m = strlen(suf);
    return n >= m && !strcasecmp(s + n - m, suf);
}

int cli_render_main(int argc, char **argv)
{
    if (cli_wants_help(argc, argv)) {
        fputs(render_help, stdout);
        return CLI_OK;
    }
    const char *subj = NULL, *outp = NULL, *uv = NULL, *mesh = NULL, *expr = NULL, *curves = NULL;
    long curve_frame = -1;
    rnd_view view = { 0 };
    rnd_options opt = { 0 };
    int have_set = 0, have_size = 0, heads = 1;
    rig_state st;
    rig_state_init(&st);
    rig_error err;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        const char *v = i + 1 < argc ? argv[i + 1] : NULL;
        double d;
        long l;
        if (!strcmp(a, "--set") && v) {
            if (rig_state_parse_assignment(&st, v, &err) < 0) return cli_usage_error("render", "--set: %s", err.msg);
            have_set = 1;
            i++;
        } else if (!strcmp(a, "--global-scale") && v) {
            if (cli_parse_float(v, 0.0, RIG_GLOBAL_SCALE_MAX, &d) < 0)
                return cli_usage_error("render", "--global-scale \"%s\" must be a number in [0, 4]", v);
            st.global_scale = (float)d;
            have_set = 1;
            i++;
        } else if (!strcmp(a, "--size") && v) {
            if (cli_parse_size(v, &view.width, &view.height) < 0 || view.width > RND_MAX_SIDE ||
                view.height > RND_MAX_SIDE)
                return cli_usage_error("render", "--size \"%s\" is not WxH with sides 1-%d", v, RND_MAX_SIDE);
            have_size = 1;
            i++;
        } else if (!strcmp(a, "--heads") && v) {
            if (cli_parse_int(v, 1, RND_MAX_HEADS, &l) < 0)
                return cli_usage_error("render", "--heads \"%s\" must be 1-%d", v, RND_MAX_HEADS);
            heads = (int)l;
            i++;
        } else if (!strcmp(a, "--yaw") && v) {
            if (cli_parse_float(v, -RIG_CAMERA_YAW_MAX_DEG, RIG_CAMERA_YAW_MAX_DEG, &d) < 0)
                return cli_usage_error("render", "--yaw \"%s\" must be degrees within ±%g", v, RIG_CAMERA_YAW_MAX_DEG);
            view.yaw_deg = (float)d;
            i++;
        } else if (!strcmp(a, "--pitch") && v) {
            if (cli_parse_float(v, -RIG_CAMERA_PITCH_MAX_DEG, RIG_CAMERA_PITCH_MAX_DEG, &d) < 0)
                return cli_usage_error("render", "--pitch \"%s\" must be degrees within ±%g", v, RIG_CAMERA_PITCH_MAX_DEG);
            view.pitch_deg = (float)d;
            i++;
        } else if (!strcmp(a, "--distance") && v) {
            if (cli_parse_float(v, 0, RIG_CAMERA_DISTANCE_MAX_M, &d) < 0)
                return cli_usage_error("render", "--distance \"%s\" must be 0-%g m (0 fits the heads)", v,
                                       RIG_CAMERA_DISTANCE_MAX_M);
            view.distance = (float)d;
            i++;
        } else if (!strcmp(a, "--fov") && v) {
            if (cli_parse_float(v, 1, 120, &d) < 0) return cli_usage_error("render", "--fov \"%s\" must be 1-120", v);
            view.fov_deg = (float)d;
            i++;
        } else if (!strcmp(a, "--sss-taps") && v) {
            if (cli_parse_int(v, 3, 33, &l) < 0 || l % 2 == 0)
                return cli_usage_error("render", "--sss-taps \"%s\" must be an odd number in 3..33", v);
            view.sss_taps = (int)l;
            i++;
        } else if (!strcmp(a, "--sss-width") && v) {
            if (cli_parse_float(v, 0.01, 20, &d) < 0) return cli_usage_error("render", "--sss-width \"%s\": 0.01-20", v);
            view.sss_width = (float)d;
            i++;
        } else if (!strcmp(a, "--exposure") && v) {
            if (cli_parse_float(v, 0.01, 100, &d) < 0) return cli_usage_error("render", "--exposure \"%s\": 0.01-100", v);
            view.exposure = (float)d;
            i++;
        } else if (!strcmp(a, "--chart")) {
            view.chart = 1;
        } else if (!strcmp(a, "--tonemap") && v) {
            if (!strcmp(v, "neutral")) view.tonemap = RND_TONEMAP_NEUTRAL;
            else if (!strcmp(v, "filmic")) view.tonemap = RND_TONEMAP_FILMIC;
            else return cli_usage_error("render", "--tonemap \"%s\" must be neutral or filmic", v);
            i++;
        } else if (!strcmp(a, "--msaa") && v) {
            if (cli_parse_int(v, 1, 4, &l) < 0 || l == 3)
                return cli_usage_error("render", "--msaa \"%s\" must be 1, 2 or 4", v);
            view.msaa = (int)l;
            i++;
        } else if (!strcmp(a, "--show") && v) {
            if (strcmp(v, "lit") && strcmp(v, "albedo") && strcmp(v, "occlusion"))
                return cli_usage_error("render", "--show \"%s\" must be lit, albedo or occlusion", v);
            view.show_albedo = !strcmp(v, "albedo") ? 1 : !strcmp(v, "occlusion") ? 2 : 0;
            i++;
        } else if (!strcmp(a, "--parts") && v) {
            opt.parts_path = v;
            i++;
        } else if (!strcmp(a, "--no-parts")) {
            opt.no_parts = 1;
        } else if (!strcmp(a, "--rig-sampling") && v) {
            if (strcmp(v, "vertex") && strcmp(v, "fragment"))
                return cli_usage_error("render", "--rig-sampling \"%s\" must be vertex or fragment", v);
            view.rig_per_fragment = !strcmp(v, "fragment");
            i++;
        } else if (!strcmp(a, "--no-sss")) {
            view.no_sss = 1;
        } else if (!strcmp(a, "--no-specular")) {
            view.no_specular = 1;
        } else if (!strcmp(a, "--uv") && v) {
            if (strcmp(v, "hemoglobin") && strcmp(v, "albedo"))
                return cli_usage_error("render", "--uv \"%s\" must be hemoglobin or albedo", v);
            uv = v;
            i++;
        } else if (!strcmp(a, "--platform") && v) {
            if (!strcmp(v, "auto")) opt.platform = RND_PLATFORM_AUTO;
            else if (!strcmp(v, "device")) opt.platform = RND_PLATFORM_DEVICE;
            else if (!strcmp(v, "surfaceless")) opt.platform = RND_PLATFORM_SURFACELESS;
            else if (!strcmp(v, "default")) opt.platform = RND_PLATFORM_DEFAULT;
            else return cli_usage_error("render", "--platform \"%s\" must be auto, device, surfaceless or default", v);
            i++;
        } else if (!strcmp(a, "--mesh") && v) {
            mesh = v;
            i++;
        } else if (!strcmp(a, "--expressions") && v) {
            expr = v;
            i++;
        } else if (!strcmp(a, "--out") && v) {
            outp = v;
            i++;
        } else if (!strcmp(a, "--curves") && v) {
            curves = v;
            i++;
        } else if (!strcmp(a, "--frame") && v) {
            if (cli_parse_int(v, 0, 10000000, &curve_frame) < 0) return cli_usage_error("render", "--frame \"%s\" is not a row number", v);
            i++;
        } else if (a[0] != '-' && !subj) {
            subj = a;
        } else {
            return cli_usage_error("render", "unknown or incomplete option \"%s\"", a);
        }
    }
    if (!subj) return cli_usage_error("render", "a subject file is required");
    if (!outp) return cli_usage_error("render", "--out is required");
    if (!has_suffix(outp, ".png") && !has_suffix(outp, ".exr"))
        return cli_usage_error("render", "--out \"%s\" must end in .png or .exr", outp);
    if (uv && (heads != 1 || have_size))
        return cli_usage_error("render", "--uv renders at the subject's size, one map: no --heads or --size");
    if (curves && (uv || heads != 1 || !has_suffix(outp, ".png")))
        return cli_usage_error("render", "--curves renders one head to PNG: no --uv, --heads or .exr");
    if (curve_frame >= 0 && !curves) return cli_usage_error("render", "--frame needs --curves");
    int figure1 = heads == 5 && !have_set;
    if (!have_size && heads == 5) {
        view.width = view.chart ? 1920 : 1600;
        view.height = 480;
    } else if (!have_size && view.chart) {
        view.width = 1024;
        view.height = 512;
    }
    opt.mesh_path = mesh;
    opt.expressions_path = expr;

    rig_subject *s = NULL;
    rnd_renderer *r = NULL;
    uint8_t *rgb = NULL;
    float *f = NULL;
    char msg[1024] = "";
    int rc = CLI_FAIL;
    char stored[RIG_SUBJECT_NAME_MAX];
    if (cli_subject_read(subj, &s, stored, &err) < 0) {
        cli_error("%s", err.msg);
        return CLI_FAIL;
    }
    if (rnd_renderer_create(&opt, &r, msg, sizeof msg) < 0) goto fail;
    if (uv) {
        int albedo = !strcmp(uv, "albedo");
        size_t n = (size_t)s->width * s->height;
        f = malloc(n * (albedo ? 3 : 1) * sizeof *f);
        if (!f) {
            snprintf(msg, sizeof msg, "out of memory");
            goto fail;
        }
        if (rnd_render_uv(r, s, &st, albedo ? RND_UV_ALBEDO : RND_UV_HEMOGLOBIN, f, msg, sizeof msg) < 0) goto fail;
        if (has_suffix(outp, ".exr")) {
            if (albedo) {
                float *pl = malloc(n * 3 * sizeof *pl);
                if (!pl) {
                    snprintf(msg, sizeof msg, "out of memory");
                    goto fail;
                }
                for (size_t i = 0; i < n; i++)
                    for (int c = 0; c < 3; c++) pl[c * n + i] = f[3 * i + c];
                rig_exr_channel ch[3] = { { "R", pl }, { "G", pl + n }, { "B", pl + 2 * n } };
                int wrc = rig_exr_write(outp, s->width, s->height, ch, 3, 0, &err);
                free(pl);
                if (wrc < 0) goto fail_rig;
            } else {
                rig_exr_channel ch = { "hemoglobin", f };
                if (rig_exr_write(outp, s->width, s->height, &ch, 1, 0, &err) < 0) goto fail_rig;
            }
        } else if (albedo) {
            rgb = malloc(n * 3);
            if (!rgb) {
                snprintf(msg, sizeof msg, "out of memory");
                goto fail;
            }
            for (size_t i = 0; i < n * 3; i++) rgb[i] = rig_linear_to_srgb8(f[i]);
            if (rig_png_write(outp, s->width, s->height, 3, rgb, &err) < 0) goto fail_rig;
        } else if (rig_hemoglobin_preview_png(outp, f, s->width, s->height, RIG_HEMO_COLOUR_LO, RIG_HEMO_COLOUR_HI,
                                              &err) < 0) {
            goto fail_rig;
        }
    } else {
        if (!view.width) view.width = 512;
        if (!view.height) view.height = 512;
        size_t n = (size_t)view.width * view.height;
        rgb = malloc(n * 3);
        if (!rgb) {
            snprintf(msg, sizeof msg, "out of memory");
            goto fail;
        }
        if (curves) {
            if (cli__render_curves(r, s, &st, &view, curves, (int)curve_frame, outp, msg, sizeof msg) < 0) goto fail;
            rc = CLI_OK;
            goto done;
        }
        rig_state fig[5];
        const rig_state *states[RND_MAX_HEADS];
        if (figure1) face_figure1_states(s, fig);
        for (int i = 0; i < heads; i++) states[i] = figure1 ? &fig[i] : &st;
        if (rnd_render_heads(r, s, states, heads, &view, rgb, msg, sizeof msg) < 0) goto fail;
        if (has_suffix(outp, ".png")) {
            if (rig_png_write(outp, view.width, view.height, 3, rgb, &err) < 0) goto fail_rig;
        } else {
            f = malloc(n * 3 * sizeof *f);
            if (!f) {
                snprintf(msg, sizeof msg, "out of memory");
                goto fail;
            }
            for (size_t i = 0; i < n; i++)
                for (int c = 0; c < 3; c++) f[c * n + i] = rig_srgb8_to_linear(rgb[3 * i + c]);
            rig_exr_channel ch[3] = { { "R", f }, { "G", f + n }, { "B", f + 2 * n } };
            if (rig_exr_write(outp, view.width, view.height, ch, 3, 0, &err) < 0) goto fail_rig;
        }
    }
    rc = CLI_OK;
    goto done;
fail_rig:
    snprintf(msg, sizeof msg, "%s", err.msg);
fail:
    cli_error("render: %s: %s", subj, msg);
done:
    if (r) rnd_renderer_forget_subject(r, s);
    rnd_renderer_destroy(r);
    rig_subject_free(s);
    free(rgb);
    free(f);
    return rc;
}

