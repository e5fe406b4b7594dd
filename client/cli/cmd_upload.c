/* blush-client upload: UPLOAD_NEUTRAL of a neutral hemoglobin map. Reads the
 * map before connecting (a bad file should not cost a connection), checks
 * it against the protocol's u16 sizes and the WELCOME's max_payload before
 * sending, waits for the server's OK (stored durably), then LISTs once to
 * print what the server now serves under the new name. No reconnect: an
 * upload is not repeated behind the user's back. */
#include <stdlib.h>
#include <string.h>

#include "bcli.h"
#include "rig.h"

typedef struct upload {
    blush_client *c;
    uv_timer_t timeout;
    double timeout_s;
    const char *subject, *source, *path;
    rig_map map, melanin; /* melanin: empty when the file has none */
    int replace, had_melanin;
    int sent, done, rc;
    uint64_t t_send, t_ok;
} upload;

static void finish(upload *u, int rc)
{
    if (u->done) return;
    u->done = 1;
    u->rc = rc;
    uv_timer_stop(&u->timeout);
    uv_close((uv_handle_t *)&u->timeout, NULL);
    blush_client_destroy(u->c);
}

static void on_timeout(uv_timer_t *t)
{
    upload *u = t->data;
    if (u->sent)
        bcli_error("upload %s: no answer within %g s (the server may still store it; --timeout raises the wait)",
                   u->subject, u->timeout_s);
    else
        bcli_error("upload %s: no connection to %s:%d within %g s", u->subject, bcli_opts.host, bcli_opts.port,
                   u->timeout_s);
    finish(u, BCLI_FAIL);
}

static void on_list(blush_client *c, int status, const blush_client_error *e, const blush_client_subject *s, int n,
                    void *user)
{
    (void)c;
    upload *u = user;
    if (status < 0) {
        /* The upload itself succeeded; only the confirmation failed. */
        bcli_error("upload %s: stored, but LIST failed: %s", u->subject, e ? e->msg : blush_client_strerror(status));
        finish(u, BCLI_FAIL);
        return;
    }
    for (int i = 0; i < n; i++) {
        if (strcmp(s[i].name, u->subject)) continue;
        printf("uploaded %s: %dx%d, basis of %s (", s[i].name, s[i].width, s[i].height, u->source);
        for (int j = 0; j < s[i].nbases; j++) printf("%s%s", j ? "," : "", s[i].bases[j]);
        printf("), melanin of %s, stored in %.0f ms\n", u->had_melanin ? u->path : u->source,
               (double)(u->t_ok - u->t_send) / 1e6);
        finish(u, BCLI_OK);
        return;
    }
    bcli_error("upload %s: the server said OK but does not list %s", u->subject, u->subject);
    finish(u, BCLI_FAIL);
}

static void on_done(blush_client *c, int status, const blush_client_error *e, void *user)
{
    upload *u = user;
    if (status < 0) {
        const char *msg = e ? e->msg : blush_client_strerror(status);
        /* The server's refusal names no flag of ours: add the one that helps. */
        int exists = !u->replace && e && e->remote == 7 /* INVALID_VALUE */ && strstr(msg, "exists");
        bcli_error("upload %s from %s: %s%s", u->subject, u->source, msg,
                   exists ? " (--replace overwrites it)" : "");
        finish(u, BCLI_FAIL);
        return;
    }
    u->t_ok = blush_client_now();
    if (blush_client_list(c, on_list, u) < 0) {
        bcli_error("upload %s: stored, but LIST could not be sent", u->subject);
        finish(u, BCLI_FAIL);
    }
}

static void on_event(blush_client *c, blush_client_event ev, const blush_client_error *e, void *user)
{
    upload *u = user;
    if (u->done) return;
    if (ev == BLUSH_CLIENT_EV_READY && !u->sent) {
        const blush_client_welcome *w = blush_client_welcome_info(c);
        if (w->role < 2) {
            /* The server would say FORBIDDEN; say why before sending 4 bytes a pixel. */
            bcli_error("upload %s: this token is a viewer; UPLOAD_NEUTRAL needs an operator or admin token",
                       u->subject);
            finish(u, BCLI_FAIL);
            return;
        }
        blush_client_error err;
        u->t_send = blush_client_now();
        blush_client_upload_params p = { u->subject, u->source, u->map.width, u->map.height, u->map.data,
                                         u->melanin.data, u->replace };
        if (blush_client_upload_ex(c, &p, on_done, u, &err) < 0) {
            bcli_error("%s (%s)", err.msg, u->path);
            finish(u, BCLI_FAIL);
            return;
        }
        u->sent = 1;
        /* The message is encoded into the write queue: the maps are no longer needed. */
        rig_map_free(&u->map);
        rig_map_free(&u->melanin);
    } else if (ev == BLUSH_CLIENT_EV_STOPPED || ev == BLUSH_CLIENT_EV_DISCONNECTED) {
        bcli_error("upload %s: %s", u->subject, e ? e->msg : "connection lost");
        finish(u, BCLI_FAIL);
    }
}

int bcli_upload_main(int argc, char **argv)
{
    upload u;
    memset(&u, 0, sizeof u);
    u.timeout_s = 120;
    if (bcli_wants_help(argc, argv)) {
        printf("usage: blush-client [--connect HOST:PORT] [--token T] upload NEW_SUBJECT --source SUBJECT\n"
               "                    --neutral C.exr [--replace] [--timeout S]\n\n"
               "Sends the \"hemoglobin\" channel of C.exr (a map file, values in [0, 1]), and its\n"
               "\"melanin\" channel when it has one, as UPLOAD_NEUTRAL: the server builds\n"
               "NEW_SUBJECT by appearance transfer of SUBJECT's basis onto it, with C.exr's\n"
               "melanin (else SUBJECT's), stores it durably, and serves it from then on: the\n"
               "stored file is the one `blush transfer S.exr --neutral C.exr --name NEW_SUBJECT`\n"
               "writes. A subject of that name is replaced only with --replace (servers older\n"
               "than this extension always replace, and keep SUBJECT's melanin). The message\n"
               "must fit the protocol's 16-bit sizes and the server's max_payload. Waits for\n"
               "the OK (--timeout, default 120 s), then prints the new subject as LIST shows\n"
               "it. Needs an operator or admin token.\n");
        return BCLI_OK;
    }
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--source") && v) {
            u.source = v;
            i++;
        } else if (!strcmp(a, "--neutral") && v) {
            u.path = v;
            i++;
        } else if (!strcmp(a, "--replace")) {
            u.replace = 1;
        } else if (!strcmp(a, "--timeout") && v) {
            if (bcli_parse_double(v, 0.1, 86400, &u.timeout_s) < 0)
                return bcli_usage_error("upload", "--timeout \"%s\" is not 0.1..86400 seconds", v);
            i++;
        } else if (a[0] == '-') {
            return bcli_usage_error("upload", "unknown option \"%s\"", a);
        } else if (!u.subject) {
            u.subject = a;
        } else {
            return bcli_usage_error("upload", "unexpected argument \"%s\"", a);
        }
    }
    char name[BLUSH_CLIENT_SUBJECT_MAX], inst[BLUSH_CLIENT_SUBJECT_MAX];
    if (!u.subject) return bcli_usage_error("upload", "missing NEW_SUBJECT");
    if (bcli_parse_target(u.subject, name, inst) < 0 || inst[0])
        return bcli_usage_error("upload", "NEW_SUBJECT \"%s\" is not [A-Za-z0-9_.-]{1,63}", u.subject);
    if (!u.source) return bcli_usage_error("upload", "--source SUBJECT is required");
    if (bcli_parse_target(u.source, name, inst) < 0 || inst[0])
        return bcli_usage_error("upload", "--source \"%s\" is not [A-Za-z0-9_.-]{1,63}", u.source);
    if (!u.path) return bcli_usage_error("upload", "--neutral C.exr is required");

    rig_error rerr;
    /* The channels and ranges `blush transfer` reads, so both make one subject. */
    rig_channel_req req[2] = {
        { .name = "hemoglobin", .lo = 0, .hi = RIG_HEMOGLOBIN_MAX },
        { .name = "melanin", .optional = 1, .lo = 0, .hi = RIG_MELANIN_MAX },
    };
    rig_map maps[2] = { { 0 } };
    if (rig_exr_read_channels(u.path, req, 2, maps, &rerr) < 0) {
        bcli_error("upload %s: %s", u.subject, rerr.msg);
        return BCLI_FAIL;
    }
    u.map = maps[0];
    u.melanin = maps[1];
    u.had_melanin = u.melanin.data != NULL;
    if (u.map.width > 65535 || u.map.height > 65535) {
        bcli_error("upload %s: %s is %dx%d; the protocol's width and height are 16-bit (at most 65535)", u.subject,
                   u.path, u.map.width, u.map.height);
        rig_map_free(&u.map);
        rig_map_free(&u.melanin);
        return BCLI_FAIL;
    }

    /* A warning, not a refusal: the map is valid, only unlikely to be an
     * albedo in the face's UV layout (rig.h rig_neutral_unlike_skin). */
    double edge = 0;
    if (rig_neutral_unlike_skin(u.map.data, u.melanin.data, (size_t)u.map.width * (size_t)u.map.height, &edge))
        fprintf(stderr,
                "blush-client: warning: %s does not look like skin in UV layout: %.1f %% of its pixels are on the "
                "skin model's edge (out of gamut; over %.0f %% suggests a photo that was not projected onto the "
                "face's UV layout, or background and hair). It is uploaded anyway; see docs/CAPTURE.md section 1.\n",
                u.path, 100 * edge, 100 * RIG_UNLIKE_SKIN_SHARE);
    uv_loop_t loop;
    uv_loop_init(&loop);
    blush_client_config cfg;
    bcli_config(&cfg);
    cfg.reconnect = -1;
    cfg.sync_ms = -1;
    cfg.on_event = on_event;
    cfg.user = &u;
    blush_client_error err;
    if (blush_client_create(&loop, &cfg, &u.c, &err) < 0) {
        bcli_error("%s", err.msg);
        rig_map_free(&u.map);
        rig_map_free(&u.melanin);
        uv_loop_close(&loop);
        return BCLI_FAIL;
    }
    uv_timer_init(&loop, &u.timeout);
    u.timeout.data = &u;
    uv_timer_start(&u.timeout, on_timeout, (uint64_t)(u.timeout_s * 1000), 0);
    bcli_drain(&loop);
    uv_loop_close(&loop);
    rig_map_free(&u.map);
    rig_map_free(&u.melanin);
    return u.rc;
}
