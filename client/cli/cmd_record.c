/* blush-client record: a take from the server, in Live Link Face's CSV.
 *
 * Subscribes to a rig's state stream and writes one row per STATE that
 * has curves: the Timecode (the STATE's 1.2 timecode -- the Live Link
 * packet's frame time -- or, for curves from SET_CURVES, the server's
 * t_state), BlendShapeCount, the 61 curves as the rig applied them
 * (calibrated, mapped, filtered), then a state_<basis> column per basis of
 * the subject with the applied weight. `blush-client play take.csv` reads
 * it back; the values are written with 9 significant digits, so every
 * float comes back bit for bit. */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bcli.h"
#include "wire.h"

typedef struct rec {
    blush_client *c;
    uv_timer_t timer;
    bcli_signals sig;
    uint32_t rig, stream;
    const char *target, *out;
    FILE *f;
    double seconds, fps;
    int done, rc, header, nbases, rows, no_tc;
    char bases[BLUSH_CLIENT_MAX_BASES][BLUSH_CLIENT_NAME_MAX];
} rec;

static void rec_stop(rec *r, int rc)
{
    if (r->done) return;
    r->done = 1;
    r->rc = rc;
    uv_timer_stop(&r->timer);
    uv_close((uv_handle_t *)&r->timer, NULL);
    bcli_signals_stop(&r->sig);
    blush_client_destroy(r->c);
}

static void rec_on_signal(void *user) { rec_stop(user, BCLI_OK); }
static void rec_on_timer(uv_timer_t *t) { rec_stop(t->data, BCLI_OK); }

/* HH:MM:SS:FF.fff at fps frames a second, as the app writes it. */
static void timecode_str(uint64_t ns, double fps, char *out, size_t len)
{
    uint64_t s = ns / 1000000000ull;
    double frac = (double)(ns % 1000000000ull) * 1e-9 * fps;
    snprintf(out, len, "%02llu:%02llu:%02llu:%06.3f", (unsigned long long)(s / 3600), (unsigned long long)(s / 60 % 60),
             (unsigned long long)(s % 60), frac);
}

static void rec_on_state(blush_client *c, const blush_client_state_msg *s, void *user)
{
    (void)c;
    rec *r = user;
    if (r->done || s->rig != r->rig || s->curves.n != WIRE_NCURVES) return;
    if (!r->header) {
        fprintf(r->f, "Timecode,BlendShapeCount");
        for (int i = 0; i < WIRE_NCURVES; i++)
            fprintf(r->f, ",%c%s", wire_curve_names[i][0] - 'a' + 'A', wire_curve_names[i] + 1);
        r->nbases = s->applied.n;
        for (int i = 0; i < r->nbases; i++) {
            snprintf(r->bases[i], sizeof r->bases[i], "%s", s->applied.names[i]);
            fprintf(r->f, ",state_%s", r->bases[i]);
        }
        fprintf(r->f, "\n");
        r->header = 1;
    }
    char tc[48];
    if (!s->has_timecode) r->no_tc++;
    timecode_str(s->has_timecode ? s->timecode_ns : s->t_state, r->fps, tc, sizeof tc);
    fprintf(r->f, "%s,%d", tc, WIRE_NCURVES);
    /* The STATE lists the curves in Live Link order (PROTOCOL.md 1.1). */
    for (int i = 0; i < WIRE_NCURVES; i++) fprintf(r->f, ",%.9g", (double)s->curves.values[i]);
    for (int i = 0; i < r->nbases; i++) fprintf(r->f, ",%.9g", i < s->applied.n ? (double)s->applied.weights[i] : 0.0);
    fprintf(r->f, "\n");
    r->rows++;
}

static void rec_on_open(blush_client *c, int status, const blush_client_error *e, uint32_t rig,
                        const blush_client_rig_info *info, void *user)
{
    (void)c;
    (void)rig;
    (void)info;
    rec *r = user;
    if (status < 0) {
        bcli_error("record %s: %s", r->target, e ? e->msg : blush_client_strerror(status));
        rec_stop(r, BCLI_FAIL);
    }
}

static void rec_on_sub(blush_client *c, int status, const blush_client_error *e, uint32_t stream,
                       const blush_client_sub_params *p, void *user)
{
    (void)c;
    (void)p;
    (void)stream;
    rec *r = user;
    if (status < 0) {
        bcli_error("record %s: %s", r->target, e ? e->msg : blush_client_strerror(status));
        rec_stop(r, BCLI_FAIL);
        return;
    }
    uv_timer_start(&r->timer, rec_on_timer, (uint64_t)llround(r->seconds * 1000.0), 0);
}

int bcli_record_main(int argc, char **argv)
{
    if (bcli_wants_help(argc, argv)) {
        printf("usage: blush-client [--connect HOST:PORT] record SUBJECT/INSTANCE --out take.csv [--seconds S]\n"
               "           [--take-fps N] [--fps N]\n\n"
               "Records what a rig applies as a Live Link Face CSV take: Timecode,BlendShapeCount,\n"
               "the 61 curves (as applied: calibrated, mapped, filtered), then state_<basis> per\n"
               "basis (the applied weights), one row per STATE with curves, for S seconds (default\n"
               "10; Ctrl-C ends sooner). Timecode is the Live Link packet's (protocol 1.2; frames\n"
               "at --take-fps, default 60), or the server clock for curves set over the protocol.\n"
               "blush-client play take.csv SUBJECT/INSTANCE replays it.\n");
        return BCLI_OK;
    }
    rec r;
    memset(&r, 0, sizeof r);
    r.seconds = 10;
    r.fps = 60;
    long fps = 0;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--out") && v) { r.out = v; i++; }
        else if (!strcmp(a, "--seconds") && v) {
            if (bcli_parse_double(v, 0.1, 86400, &r.seconds) < 0) return bcli_usage_error("record", "--seconds \"%s\" is not 0.1..86400", v);
            i++;
        } else if (!strcmp(a, "--take-fps") && v) {
            if (bcli_parse_double(v, 1, 1000, &r.fps) < 0) return bcli_usage_error("record", "--take-fps \"%s\" is not 1..1000", v);
            i++;
        } else if (!strcmp(a, "--fps") && v) {
            if (bcli_parse_int(v, 0, 1000, &fps) < 0) return bcli_usage_error("record", "--fps \"%s\" is not 0..1000", v);
            i++;
        } else if (a[0] == '-') return bcli_usage_error("record", "unknown option \"%s\"", a);
        else if (!r.target) r.target = a;
        else return bcli_usage_error("record", "unexpected argument \"%s\"", a);
    }
    char subject[BLUSH_CLIENT_SUBJECT_MAX], instance[BLUSH_CLIENT_SUBJECT_MAX];
    if (!r.target || !r.out) return bcli_usage_error("record", "needs SUBJECT/INSTANCE and --out FILE.csv");
    if (bcli_parse_target(r.target, subject, instance) < 0 || !instance[0])
        return bcli_usage_error("record", "\"%s\" is not SUBJECT/INSTANCE", r.target);
    r.f = fopen(r.out, "w");
    if (!r.f) { bcli_error("record: %s: %s", r.out, strerror(errno)); return BCLI_FAIL; }
    uv_loop_t loop;
    uv_loop_init(&loop);
    blush_client_config cfg;
    bcli_config(&cfg);
    cfg.on_state = rec_on_state;
    cfg.user = &r;
    blush_client_error err;
    if (blush_client_create(&loop, &cfg, &r.c, &err) < 0) {
        bcli_error("%s", err.msg);
        uv_loop_close(&loop);
        fclose(r.f);
        return BCLI_FAIL;
    }
    uv_timer_init(&loop, &r.timer);
    r.timer.data = &r;
    blush_client_open(r.c, subject, instance, rec_on_open, &r, &r.rig);
    blush_client_sub_params sp = { .content = BLUSH_CLIENT_CONTENT_STATE, .max_fps = (int)fps };
    blush_client_subscribe(r.c, r.rig, &sp, rec_on_sub, &r, &r.stream);
    bcli_signals_start(&loop, &r.sig, rec_on_signal, &r);
    bcli_drain(&loop);
    uv_loop_close(&loop);
    if (fclose(r.f) != 0 && !r.rc) { bcli_error("record: %s: %s", r.out, strerror(errno)); return BCLI_FAIL; }
    if (r.rc) return r.rc;
    if (!r.rows) {
        bcli_error("record %s: no STATE with curves in %g s (is anything driving the rig?); %s has no rows", r.target,
                   r.seconds, r.out);
        return BCLI_FAIL;
    }
    fprintf(stderr, "blush-client record: %s: %d rows of %s%s\n", r.out, r.rows, r.target,
            r.no_tc ? " (some without a Live Link timecode: the server clock)" : "");
    return BCLI_OK;
}
