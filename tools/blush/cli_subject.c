/* blush build | eval | transfer | info */
#include "cli.h"

#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>

#include "cli_albedo.h"

/* ---- build ---- */

static const char build_help[] =
    "usage: blush build --neutral N.exr [--melanin M.exr] --target NAME=T.exr ... [options] --out S.exr\n"
    "\n"
    "Builds a subject file (MODEL.md sections 1-2) from a neutral hemoglobin map and one\n"
    "target map per basis state (all the same size, channel \"hemoglobin\").\n"
    "\n"
    "  --neutral FILE        neutral map (channel hemoglobin; melanin is read from it if present)\n"
    "  --melanin FILE        melanin map (channel melanin), if not in the neutral file\n"
    "  --target NAME=FILE    a basis state; NAME is [a-z0-9_]{1,31}; repeatable\n"
    "  --radius R            local-statistics disk radius in pixels (default round(W/64))\n"
    "  --basis-size BwxBh    basis texture size, or \"full\" (default 256x256, at most the map)\n"
    "  --epsilon E           sigma floor (default 1e-5)\n"
    "  --scale-max S         scale clamp (default 8)\n"
    "  --name NAME           subject name stored in the file (default: file name)\n"
    "  --out FILE            the subject file to write\n"
    "  --quiet               no progress line on a terminal\n";

/* The subject name: --name, else the output file's name without ".exr".
 * Returns NULL (after the usage message) when it is not a valid name. */
static const char *subject_name_for(const char *cmd, const char *given, const char *outp, char *buf, size_t len)
{
    if (!given) {
        const char *b = strrchr(outp, '/');
        snprintf(buf, len, "%s", b ? b + 1 : outp);
        char *dot = strrchr(buf, '.');
        if (dot && !strcmp(dot, ".exr")) *dot = 0;
        given = buf;
    }
    if (!rig_subject_name_valid(given)) {
        cli_usage_error(cmd, "subject name \"%s\" is not [A-Za-z0-9_.-]{1,63} (use --name)", given);
        return NULL;
    }
    return given;
}

int cli_build_main(int argc, char **argv)
{
    if (cli_wants_help(argc, argv)) { fputs(build_help, stdout); return CLI_OK; }
    const char *neutral = NULL, *melanin = NULL, *outp = NULL, *name = NULL;
    const char *tnames[RIG_MAX_BASES], *tpaths[RIG_MAX_BASES];
    char tbuf[RIG_MAX_BASES][RIG_NAME_MAX];
    int nt = 0;
    rig_build_params bp = {0};
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        const char *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--neutral") && v) { neutral = v; i++; }
        else if (!strcmp(a, "--melanin") && v) { melanin = v; i++; }
        else if (!strcmp(a, "--out") && v) { outp = v; i++; }
        else if (!strcmp(a, "--name") && v) { name = v; i++; }
        else if (!strcmp(a, "--quiet")) cli_progress_quiet();
        else if (!strcmp(a, "--target") && v) {
            const char *eq = strchr(v, '=');
            if (!eq || eq == v || !eq[1] || (size_t)(eq - v) >= RIG_NAME_MAX)
                return cli_usage_error("build", "--target wants NAME=FILE, got \"%s\"", v);
            if (nt == RIG_MAX_BASES) return cli_usage_error("build", "more than %d targets", RIG_MAX_BASES);
            memcpy(tbuf[nt], v, (size_t)(eq - v));
            tbuf[nt][eq - v] = 0;
            if (!rig_basis_name_valid(tbuf[nt]))
                return cli_usage_error("build", "basis name \"%s\" is not [a-z0-9_]{1,31}", tbuf[nt]);
            /* A usage error like eval's twice-given --set (exit 2), found before any file is read. */
            for (int k = 0; k < nt; k++)
                if (!strcmp(tnames[k], tbuf[nt]))
                    return cli_usage_error("build", "--target \"%s\" is given twice", tbuf[nt]);
            tnames[nt] = tbuf[nt];
            tpaths[nt] = eq + 1;
            nt++;
            i++;
        } else if (!strcmp(a, "--radius") && v) {
            long r;
            if (cli_parse_int(v, 1, RIG_MAX_SIDE, &r) < 0) return cli_usage_error("build", "--radius \"%s\" is not an integer in 1..%d", v, RIG_MAX_SIDE);
            bp.radius = (int)r;
            i++;
        } else if (!strcmp(a, "--basis-size") && v) {
            if (!strcmp(v, "full")) bp.basis_width = bp.basis_height = -1;
            else if (cli_parse_size(v, &bp.basis_width, &bp.basis_height) < 0)
                return cli_usage_error("build", "--basis-size \"%s\" is not WxH or full", v);
            i++;
        } else if (!strcmp(a, "--epsilon") && v) {
            double e;
            if (cli_parse_float(v, 1e-12, 1.0, &e) < 0) return cli_usage_error("build", "--epsilon \"%s\" must be in (0, 1]", v);
            bp.epsilon = (float)e;
            i++;
        } else if (!strcmp(a, "--scale-max") && v) {
            double e;
            if (cli_parse_float(v, 1.0, 1000.0, &e) < 0) return cli_usage_error("build", "--scale-max \"%s\" must be in [1, 1000]", v);
            bp.scale_max = (float)e;
            i++;
        } else return cli_usage_error("build", "unknown or incomplete option \"%s\"", a);
    }
    if (!neutral) return cli_usage_error("build", "--neutral is required");
    if (!outp) return cli_usage_error("build", "--out is required");
    if (cli_check_out_ext("build", "--out", outp, ".exr", "an OpenEXR subject file")) return CLI_USAGE;
    char defname[RIG_SUBJECT_NAME_MAX];
    if (!(name = subject_name_for("build", name, outp, defname, sizeof defname))) return CLI_USAGE;
    bp.name = name;

    rig_error err;
    int rc = CLI_FAIL;
    rig_map nm[2] = {{0}}, mm = {0}, tm[RIG_MAX_BASES];
    memset(tm, 0, sizeof tm);
    rig_subject *s = NULL;
    rig_target targets[RIG_MAX_BASES];
    cli_progress prog;
    cli_progress_begin(&prog, "build");
    rig_channel_req nreq[2] = {
        { .name = "hemoglobin", .lo = 0, .hi = RIG_HEMOGLOBIN_MAX },
        { .name = "melanin", .optional = 1, .lo = 0, .hi = RIG_MELANIN_MAX },
    };
    if (rig_exr_read_channels(neutral, nreq, 2, nm, &err) < 0) goto fail;
    if (melanin && rig_map_read(melanin, "melanin", 0, RIG_MELANIN_MAX, &mm, &err) < 0) goto fail;
    for (int i = 0; i < nt; i++) {
        if (rig_map_read(tpaths[i], "hemoglobin", 0, RIG_HEMOGLOBIN_MAX, &tm[i], &err) < 0) goto fail;
        if (tm[i].width != nm[0].width || tm[i].height != nm[0].height) {
            rig_error_set(&err, RIG_EINVAL, "%s: target \"%s\" is %dx%d but the neutral %s is %dx%d", tpaths[i],
                          tnames[i], tm[i].width, tm[i].height, neutral, nm[0].width, nm[0].height);
            goto fail;
        }
        targets[i] = (rig_target){ tnames[i], &tm[i] };
        cli_progress_update(&prog, 0.3 * (i + 1) / (nt ? nt : 1));
    }
    if (mm.data && (mm.width != nm[0].width || mm.height != nm[0].height)) {
        rig_error_set(&err, RIG_EINVAL, "%s: melanin is %dx%d but the neutral %s is %dx%d", melanin, mm.width,
                      mm.height, neutral, nm[0].width, nm[0].height);
        goto fail;
    }
    if (rig_subject_build(&nm[0], mm.data ? &mm : nm[1].data ? &nm[1] : NULL, targets, nt, &bp, cli_pool(), &s, &err) < 0)
        goto fail;
    cli_progress_update(&prog, 0.9);
    if (rig_subject_write(outp, s, &err) < 0) goto fail;
    cli_progress_end(&prog);
    printf("%s: ", outp);
    cli_print_subject_name(outp, s->name);
    printf(", %dx%d, %d bases at %dx%d, radius %g\n", s->width, s->height, s->nbases, s->basis_width,
           s->basis_height, s->radius);
    rc = CLI_OK;
    goto done;
fail:
    cli_error("%s", err.msg);
done:
    rig_subject_free(s);
    rig_map_free(&nm[0]);
    rig_map_free(&nm[1]);
    rig_map_free(&mm);
    for (int i = 0; i < nt; i++) rig_map_free(&tm[i]);
    return rc;
}

/* ---- eval ---- */

static const char eval_help[] =
    "usage: blush eval S.exr [--set NAME=W ...] [--global-scale G] [--size WxH] [--out H.exr]\n"
    "                  [--albedo A.exr] [--preview H.png] [--preview-range LO:HI]\n"
    "                  [--albedo-preview A.png] [--half]\n"
    "\n"
    "Evaluates a rig state (MODEL.md section 3) and writes the hemoglobin map, its albedo,\n"
    "their previews, or any of them: at least one of --out, --albedo, --preview and\n"
    "--albedo-preview is needed, none is required on its own.\n"
    "\n"
    "  --set NAME=W          weight of a basis state, W in [0, 1]; repeatable; unnamed bases are 0\n"
    "  --global-scale G      global hemoglobin scale, in [0, 4] (default 1)\n"
    "  --size WxH            output size (default: the subject's); area-averaged down, bilinear up\n"
    "  --out FILE            hemoglobin map (channel hemoglobin, ZIP)\n"
    "  --albedo FILE         also write linear RGB albedo from the skin lookup table\n"
    "  --preview FILE        PNG preview of the hemoglobin map in the colour map of\n"
    "                        docs/MODEL.md section 7, with a colour bar\n"
    "  --preview-range LO:HI Chd shown from the bottom to the top of the ramp (default 0:0.08)\n"
    "  --albedo-preview FILE sRGB PNG preview of the albedo\n"
    "  --half                write HALF channels instead of FLOAT\n"
    "  --quiet               no progress line on a terminal\n"
    "\n"
    "Output names must match their format (.exr, .png). Prints the state as applied:\n"
    "when the weights sum to more than 1 each is divided by the sum (MODEL.md section 3).\n";

/* The state as evaluated: MODEL.md divides the weights by their sum when it
 * exceeds 1, and a user who typed anger=1 happiness=1 should see that the
 * result is 0.5 + 0.5 rather than find out from the pixels. */
static void print_applied(const char *what, int w, int h, const rig_subject *s, const rig_state *st)
{
    rig_resolved rs;
    rig_error err;
    if (rig_state_resolve(s, st, &rs, &err) < 0) return; /* evaluated already: cannot fail here */
    double sum = 0;
    for (int i = 0; i < st->n; i++) sum += st->weights[i];
    printf("%s: %dx%d, applied state:", what, w, h);
    if (!rs.nactive) printf(" neutral");
    for (int i = 0; i < rs.nactive; i++) printf(" %s=%.4g", s->basis_names[rs.index[i]], rs.weight[i]);
    printf(", global scale %.4g", rs.global_scale);
    if (sum > 1.0) printf(" (the weights sum to %.4g > 1, so each was divided by the sum: MODEL.md section 3)", sum);
    printf("\n");
}

int cli_eval_main(int argc, char **argv)
{
    if (cli_wants_help(argc, argv)) { fputs(eval_help, stdout); return CLI_OK; }
    const char *subj = NULL, *outp = NULL, *albedo = NULL, *preview = NULL, *apreview = NULL;
    int ow = 0, oh = 0, half = 0;
    double plo = RIG_HEMO_COLOUR_LO, phi = RIG_HEMO_COLOUR_HI;
    rig_state st;
    rig_state_init(&st);
    rig_error err;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        const char *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--set") && v) {
            if (rig_state_parse_assignment(&st, v, &err) < 0) return cli_usage_error("eval", "--set: %s", err.msg);
            i++;
        } else if (!strcmp(a, "--global-scale") && v) {
            double g;
            if (cli_parse_float(v, 0.0, RIG_GLOBAL_SCALE_MAX, &g) < 0)
                return cli_usage_error("eval", "--global-scale \"%s\" must be a number in [0, 4]", v);
            st.global_scale = (float)g;
            i++;
        } else if (!strcmp(a, "--size") && v) {
            if (cli_parse_size(v, &ow, &oh) < 0) return cli_usage_error("eval", "--size \"%s\" is not WxH", v);
            i++;
        } else if (!strcmp(a, "--out") && v) { outp = v; i++; }
        else if (!strcmp(a, "--albedo") && v) { albedo = v; i++; }
        else if (!strcmp(a, "--preview") && v) { preview = v; i++; }
        else if (!strcmp(a, "--albedo-preview") && v) { apreview = v; i++; }
        else if (!strcmp(a, "--preview-range") && v) {
            if (rig_hemoglobin_range_parse(v, &plo, &phi) < 0)
                return cli_usage_error("eval", "--preview-range \"%s\" is not LO:HI with LO < HI", v);
            i++;
        }
        else if (!strcmp(a, "--half")) half = 1;
        else if (!strcmp(a, "--quiet")) cli_progress_quiet();
        else if (a[0] != '-' && !subj) subj = a;
        else return cli_usage_error("eval", "unknown or incomplete option \"%s\"", a);
    }
    if (!subj) return cli_usage_error("eval", "a subject file is required");
    if (!outp && !albedo && !preview && !apreview)
        return cli_usage_error("eval", "nothing to write: give --out, --albedo, --preview or --albedo-preview");
    if (cli_check_out_ext("eval", "--out", outp, ".exr", "an OpenEXR map") ||
        cli_check_out_ext("eval", "--albedo", albedo, ".exr", "an OpenEXR map") ||
        cli_check_out_ext("eval", "--preview", preview, ".png", "an 8-bit PNG") ||
        cli_check_out_ext("eval", "--albedo-preview", apreview, ".png", "an sRGB PNG"))
        return CLI_USAGE;

    rig_subject *s = NULL;
    float *h = NULL, *cm = NULL;
    int rc = CLI_FAIL;
    cli_progress prog;
    cli_progress_begin(&prog, "eval");
    /* Spans by cost: reading the file, then per output pixel the
     * evaluation, each EXR channel, each preview and the albedo's lookup
     * (CLI_COST_*), reading by the file's size (its share shows once the
     * output size is known). */
    struct stat fst;
    double c_read = stat(subj, &fst) == 0 ? (double)fst.st_size * CLI_COST_READ_BYTE : 0;
    cli_progress_span(&prog, 0, 0);
    char stored[RIG_SUBJECT_NAME_MAX];
    if (cli_subject_read(subj, &s, stored, &err) < 0) goto fail;
    if (!ow) { ow = s->width; oh = s->height; }
    size_t n = (size_t)ow * (size_t)oh;
    double c_eval = n * CLI_COST_EVAL, c_out = outp ? n * CLI_COST_EXR_CHANNEL : 0, c_prev = preview ? n * CLI_COST_PNG : 0;
    double c_alb = albedo || apreview ? n * (CLI_COST_LOOKUP + CLI_COST_RESAMPLE) : 0;
    if (albedo) c_alb += n * 3 * CLI_COST_EXR_CHANNEL;
    if (apreview) c_alb += n * CLI_COST_PNG;
    double total = c_read + c_eval + c_out + c_prev + c_alb, at = c_read / total;
    cli_progress_span(&prog, at, at + c_eval / total);
    at += c_eval / total;
    h = malloc(sizeof(float) * n);
    if (!h) { rig_error_set(&err, RIG_ENOMEM, "out of memory"); goto fail; }
    if (rig_eval_sized(s, &st, ow, oh, cli_pool(), h, &err) < 0) {
        /* Name the file the state was checked against. */
        char msg[RIG_ERRMSG_MAX];
        snprintf(msg, sizeof msg, "%s", err.msg);
        rig_error_set(&err, err.code, "%s: %s", subj, msg);
        goto fail;
    }
    if (outp) {
        cli_progress_span(&prog, at, at + c_out / total);
        at += c_out / total;
        rig_exr_channel ch = { "hemoglobin", h };
        if (rig_exr_write_progress(outp, ow, oh, &ch, 1, half, cli_progress_cb, &prog, &err) < 0) goto fail;
    }
    if (preview) {
        cli_progress_span(&prog, at, at + c_prev / total);
        at += c_prev / total;
        if (rig_hemoglobin_preview_png(preview, h, ow, oh, plo, phi, &err) < 0) goto fail;
    }
    if (albedo || apreview) {
        if (!s->melanin) {
            rig_error_set(&err, RIG_ENOTFOUND, "%s: no melanin channel, so no albedo can be made", subj);
            goto fail;
        }
        cm = malloc(sizeof(float) * n);
        if (!cm) { rig_error_set(&err, RIG_ENOMEM, "out of memory"); goto fail; }
        cli_progress_span(&prog, at, at + c_alb / total);
        if (rig_resample(s->melanin, s->width, s->height, cm, ow, oh) < 0) {
            rig_error_set(&err, RIG_ENOMEM, "%s: melanin to %dx%d: out of memory", subj, ow, oh);
            goto fail;
        }
        if (cli_albedo_write(cm, h, ow, oh, albedo, apreview, half, &prog, &err) < 0) goto fail;
    }
    cli_progress_span(&prog, 1, 1);
    cli_progress_end(&prog);
    print_applied(outp ? outp : albedo ? albedo : preview ? preview : apreview, ow, oh, s, &st);
    rc = CLI_OK;
    goto done;
fail:
    if (prog.shown) fputc('\n', stderr); /* the error on a line of its own */
    cli_error("%s", err.msg);
done:
    free(h); free(cm);
    rig_subject_free(s);
    return rc;
}

/* ---- transfer ---- */

static const char transfer_help[] =
    "usage: blush transfer S.exr --neutral C.exr [--relative] [--name NAME] --out S2.exr\n"
    "\n"
    "Transfers subject S's appearance rig onto a character whose neutral hemoglobin map C\n"
    "(channel hemoglobin; melanin too if present) shares S's UV layout and size (MODEL.md\n"
    "section 4).\n"
    "\n"
    "  --relative   scale each bias by mu_c/mu_n (default: the paper's absolute mode)\n"
    "  --name NAME  subject name for the result (default: the output file name)\n"
    "  --quiet      no progress line on a terminal\n";

int cli_transfer_main(int argc, char **argv)
{
    if (cli_wants_help(argc, argv)) { fputs(transfer_help, stdout); return CLI_OK; }
    const char *subj = NULL, *neutral = NULL, *outp = NULL, *name = NULL;
    int relative = 0;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        const char *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--neutral") && v) { neutral = v; i++; }
        else if (!strcmp(a, "--out") && v) { outp = v; i++; }
        else if (!strcmp(a, "--name") && v) { name = v; i++; }
        else if (!strcmp(a, "--relative")) relative = 1;
        else if (!strcmp(a, "--quiet")) cli_progress_quiet();
        else if (a[0] != '-' && !subj) subj = a;
        else return cli_usage_error("transfer", "unknown or incomplete option \"%s\"", a);
    }
    if (!subj) return cli_usage_error("transfer", "a subject file is required");
    if (!neutral) return cli_usage_error("transfer", "--neutral is required");
    if (!outp) return cli_usage_error("transfer", "--out is required");
    if (cli_check_out_ext("transfer", "--out", outp, ".exr", "an OpenEXR subject file")) return CLI_USAGE;
    char defname[RIG_SUBJECT_NAME_MAX];
    if (!(name = subject_name_for("transfer", name, outp, defname, sizeof defname))) return CLI_USAGE;
    rig_error err;
    rig_subject *s = NULL, *t = NULL;
    rig_map cm[2] = {{0}};
    int rc = CLI_FAIL;
    rig_channel_req req[2] = {
        { .name = "hemoglobin", .lo = 0, .hi = RIG_HEMOGLOBIN_MAX },
        { .name = "melanin", .optional = 1, .lo = 0, .hi = RIG_MELANIN_MAX },
    };
    cli_progress prog;
    cli_progress_begin(&prog, "transfer");
    char stored[RIG_SUBJECT_NAME_MAX];
    if (cli_subject_read(subj, &s, stored, &err) < 0) goto fail;
    if (rig_exr_read_channels(neutral, req, 2, cm, &err) < 0) goto fail;
    cli_progress_update(&prog, 0.3);
    if (rig_transfer(s, &cm[0], relative, cli_pool(), &t, &err) < 0) {
        char msg[RIG_ERRMSG_MAX];
        snprintf(msg, sizeof msg, "%s", err.msg);
        rig_error_set(&err, err.code, "%s onto %s: %s", subj, neutral, msg);
        goto fail;
    }
    snprintf(t->name, sizeof t->name, "%s", name);
    if (cm[1].data) { /* the character's own melanin replaces the source's */
        free(t->melanin);
        t->melanin = cm[1].data;
        cm[1].data = NULL;
    }
    cli_progress_update(&prog, 0.7);
    if (rig_subject_write(outp, t, &err) < 0) goto fail;
    cli_progress_end(&prog);
    printf("%s: ", outp);
    cli_print_subject_name(outp, t->name);
    printf(" from \"%s\" (%s transfer), %d bases\n", s->name, relative ? "relative" : "absolute", t->nbases);
    rc = CLI_OK;
    goto done;
fail:
    cli_error("%s", err.msg);
done:
    rig_subject_free(s);
    rig_subject_free(t);
    rig_map_free(&cm[0]);
    rig_map_free(&cm[1]);
    return rc;
}

/* ---- info ---- */

static const char info_help[] =
    "usage: blush info S.exr [--json]\n"
    "\n"
    "Describes a subject file: size, basis size, parameters, bases and value ranges.\n"
    "Its name is the file name without .exr, the name blushd lists and blush-client asks\n"
    "for; the name stored in the file is shown beside it where the two differ (JSON:\n"
    "\"subject\" and \"stored_name\"). A map file (what eval, unmix or lut write) is\n"
    "refused as such, with its size and channels.\n";

static void range_of(const float *v, size_t n, float *lo, float *hi)
{
    *lo = n ? v[0] : 0;
    *hi = *lo;
    for (size_t i = 1; i < n; i++) {
        if (v[i] < *lo) *lo = v[i];
        if (v[i] > *hi) *hi = v[i];
    }
}

int cli_info_main(int argc, char **argv)
{
    if (cli_wants_help(argc, argv)) { fputs(info_help, stdout); return CLI_OK; }
    const char *subj = NULL;
    int json = 0;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--json")) json = 1;
        else if (argv[i][0] != '-' && !subj) subj = argv[i];
        else return cli_usage_error("info", "unknown option \"%s\"", argv[i]);
    }
    if (!subj) return cli_usage_error("info", "a subject file is required");
    rig_error err;
    rig_subject *s = NULL;
    char stored[RIG_SUBJECT_NAME_MAX];
    if (cli_subject_read(subj, &s, stored, &err) < 0) {
        cli_error("%s", err.msg);
        return CLI_FAIL;
    }
    size_t n = (size_t)s->width * s->height, nb = (size_t)s->basis_width * s->basis_height;
    float hlo, hhi, mlo = 0, mhi = 0;
    range_of(s->neutral, n, &hlo, &hhi);
    if (s->melanin) range_of(s->melanin, n, &mlo, &mhi);
    if (json) {
        printf("{\"file\":\"%s\",\"subject\":\"%s\",\"stored_name\":\"%s\",\"width\":%d,\"height\":%d,\"basis_width\":%d,"
               "\"basis_height\":%d,\"radius\":%g,\"epsilon\":%g,\"scale_max\":%g,\"melanin\":%s,"
               "\"hemoglobin_range\":[%g,%g],", subj, s->name, stored, s->width, s->height, s->basis_width,
               s->basis_height, s->radius, s->epsilon, s->scale_max, s->melanin ? "true" : "false", hlo, hhi);
        if (s->melanin) printf("\"melanin_range\":[%g,%g],", mlo, mhi);
        printf("\"bases\":[");
        for (int i = 0; i < s->nbases; i++) {
            float blo, bhi, slo, shi;
            range_of(s->dbias[i], nb, &blo, &bhi);
            range_of(s->dscale[i], nb, &slo, &shi);
            printf("%s{\"name\":\"%s\",\"dbias_range\":[%g,%g],\"dscale_range\":[%g,%g]}", i ? "," : "",
                   s->basis_names[i], blo, bhi, slo, shi);
        }
        printf("]}\n");
    } else {
        /* The name blushd lists and blush-client asks for; the stored one
         * only where it differs (blush build --name, or a renamed file). */
        printf("%s: ", subj);
        cli_print_subject_name(subj, stored);
        printf("\n");
        printf("  neutral     %dx%d, hemoglobin %.4g..%.4g", s->width, s->height, hlo, hhi);
        if (s->melanin) printf(", melanin %.4g..%.4g", mlo, mhi);
        printf("\n  basis       %dx%d, radius %g px, epsilon %g, scale max %g\n", s->basis_width,
               s->basis_height, s->radius, s->epsilon, s->scale_max);
        printf("  bases       %d\n", s->nbases);
        for (int i = 0; i < s->nbases; i++) {
            float blo, bhi, slo, shi;
            range_of(s->dbias[i], nb, &blo, &bhi);
            range_of(s->dscale[i], nb, &slo, &shi);
            printf("    %-12s dbias %+.4f..%+.4f  dscale %+.3f..%+.3f\n", s->basis_names[i], blo, bhi, slo, shi);
        }
    }
    rig_subject_free(s);
    return CLI_OK;
}
