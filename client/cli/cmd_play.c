/* blush-client play: drives a rig with a CSV timeline at the timeline's own
 * pace: every 1/rate seconds it samples the timeline (linear between rows)
 * at the elapsed time and sends the state when it changed. Reconnects on its
 * own; the timeline clock keeps running meanwhile and the library re-sends
 * the latest state on reconnect. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "bcli.h"
#include "wire.h"

typedef struct play {
    blush_client *c;
    blush_client_timeline *tl;
    const char *path;
    char target[140];
    uint32_t rig;
    double rate, speed;
    int loop, quiet;
    int started, done, rc, final_sent;
    double t0, duration;
    uint64_t states;
    blush_client_state last;
    int have_last;
    uv_timer_t timer;
    bcli_signals sig;
    double next_print;
    /* A Live Link Face take instead of a timeline (protocol 1.1): rows of
     * curves sent as SET_CURVES at their recorded times. */
    blush_client_take *take;
    double take_fps;
    int sent_row;
    uint64_t loops;
} play;

static void finish(play *p, int rc)
{
    if (p->done) return;
    p->done = 1;
    p->rc = rc;
    uv_timer_stop(&p->timer);
    uv_close((uv_handle_t *)&p->timer, NULL);
    bcli_signals_stop(&p->sig);
    blush_client_destroy(p->c);
}

static void on_signal(void *user) { finish(user, BCLI_OK); }

static int same_state(const blush_client_state *a, const blush_client_state *b)
{
    if (a->n != b->n || a->global_scale != b->global_scale) return 0;
    for (int i = 0; i < a->n; i++)
        if (a->weights[i] != b->weights[i]) return 0;
    return 1;
}

static void on_final_ack(blush_client *c, int status, const blush_client_error *e, void *user)
{
    (void)c;
    play *p = user;
    if (status < 0) {
        bcli_error("play %s: last state: %s", p->target, e ? e->msg : blush_client_strerror(status));
        finish(p, BCLI_FAIL);
        return;
    }
    fprintf(stderr, "blush-client play: %s done: %.2f s of timeline, %llu states sent\n", p->path,
            bcli_now_s() - p->t0, (unsigned long long)p->states);
    finish(p, BCLI_OK);
}

/* A refusal of a state sent without ACK would otherwise go unnoticed. */
static void on_state_ack(blush_client *c, int status, const blush_client_error *e, void *user)
{
    (void)c;
    play *p = user;
    if (status < 0 && status != BLUSH_CLIENT_ECLOSED && status != BLUSH_CLIENT_ESUPERSEDED) {
        bcli_error("play %s: %s", p->target, e ? e->msg : blush_client_strerror(status));
        finish(p, BCLI_FAIL);
    }
}

static void fill_curves(const play *p, int row, blush_client_curves *cv)
{
    cv->n = WIRE_NCURVES;
    for (int i = 0; i < WIRE_NCURVES; i++) {
        snprintf(cv->names[i], BLUSH_CLIENT_NAME_MAX, "%s", wire_curve_names[i]);
        cv->values[i] = p->take->curves[row][i];
    }
}

/* Take mode: the latest row whose time has come, once; the last row with
 * ACK (its OK says every earlier row reached the server). */
static void take_tick(play *p)
{
    double now = bcli_now_s();
    double tt = (now - p->t0) * p->speed;
    const blush_client_take *tk = p->take;
    if (p->loop && p->duration > 0 && tt > p->duration) {
        uint64_t k = (uint64_t)(tt / p->duration);
        if (k != p->loops) { p->loops = k; p->sent_row = -1; }
        tt = fmod(tt, p->duration);
    }
    int row = p->sent_row < 0 ? 0 : p->sent_row;
    while (row + 1 < tk->nrows && tk->t[row + 1] <= tt) row++;
    if (row == p->sent_row) return;
    blush_client_curves cv;
    fill_curves(p, row, &cv);
    int last = !p->loop && row == tk->nrows - 1;
    int rc = blush_client_set_curves(p->c, p->rig, &cv, last ? on_final_ack : on_state_ack, p);
    if (rc < 0) {
        bcli_error("play %s: %s", p->target, blush_client_strerror(rc));
        finish(p, BCLI_FAIL);
        return;
    }
    p->sent_row = row;
    p->states++;
    if (last) p->final_sent = 1;
    if (!p->quiet && now >= p->next_print) {
        p->next_print = now + 1.0;
        fprintf(stderr, "blush-client play: t=%.2f s row %d of %d jawOpen=%.3f mouthSmileLeft=%.3f\n", tt, row + 1,
                tk->nrows, cv.values[17], cv.values[23]);
    }
}

static void on_tick(uv_timer_t *t)
{
    play *p = t->data;
    if (!p->started || p->done || p->final_sent) return;
    if (p->take) { take_tick(p); return; }
    double now = bcli_now_s();
    double tt = (now - p->t0) * p->speed;
    int last = 0;
    if (p->loop && p->duration > 0) tt = fmod(tt, p->duration);
    else if (tt >= p->duration) {
        tt = p->duration;
        last = 1;
    }
    blush_client_state st;
    blush_client_timeline_sample(p->tl, tt, &st);
    if (last) {
        /* The final state goes with ACK: its OK (in order after every
         * earlier state) says the whole timeline reached the server. */
        p->final_sent = 1;
        p->states++;
        int rc = blush_client_set_state(p->c, p->rig, &st, on_final_ack, p);
        if (rc < 0) {
            bcli_error("play %s: %s", p->target, blush_client_strerror(rc));
            finish(p, BCLI_FAIL);
        }
        return;
    }
    if (p->have_last && same_state(&st, &p->last)) return;
    int rc = blush_client_set_state(p->c, p->rig, &st, on_state_ack, p);
    if (rc < 0) {
        bcli_error("play %s: %s", p->target, blush_client_strerror(rc));
        finish(p, BCLI_FAIL);
        return;
    }
    p->last = st;
    p->have_last = 1;
    p->states++;
    if (!p->quiet && now >= p->next_print) {
        p->next_print = now + 1.0;
        fprintf(stderr, "blush-client play: t=%.2f s seq %d", tt, rc);
        for (int i = 0; i < st.n; i++)
            if (st.weights[i] > 0) fprintf(stderr, " %s=%.3f", st.names[i], st.weights[i]);
        fprintf(stderr, " g=%.3f\n", st.global_scale);
    }
}

static void on_open(blush_client *c, int status, const blush_client_error *e, uint32_t rig,
                    const blush_client_rig_info *info, void *user)
{
    (void)c;
    (void)rig;
    play *p = user;
    if (status < 0) {
        bcli_error("play %s: %s", p->target, e ? e->msg : blush_client_strerror(status));
        finish(p, BCLI_FAIL);
        return;
    }
    for (int i = 0; p->tl && i < p->tl->nbases; i++) {
        int found = 0;
        for (int j = 0; j < info->nbases; j++) found |= !strcmp(info->bases[j], p->tl->names[i]);
        if (!found) {
            char list[2048] = "";
            size_t off = 0;
            for (int j = 0; j < info->nbases && off < sizeof list - 40; j++)
                off += (size_t)snprintf(list + off, sizeof list - off, "%s%s", j ? ", " : "", info->bases[j]);
            bcli_error("play %s: column \"%s\" of %s is not a basis of subject %s (it has: %s)", p->target,
                       p->tl->names[i], p->path, info->name, list);
            finish(p, BCLI_FAIL);
            return;
        }
    }
    p->started = 1;
    p->t0 = bcli_now_s();
    p->next_print = p->t0;
    on_tick(&p->timer);
}

static void on_event(blush_client *c, blush_client_event ev, const blush_client_error *e, void *user)
{
    (void)c;
    play *p = user;
    if (ev == BLUSH_CLIENT_EV_DISCONNECTED)
        fprintf(stderr, "blush-client play: %s; reconnecting (the timeline keeps running)\n", e ? e->msg : "disconnected");
    else if (ev == BLUSH_CLIENT_EV_STOPPED || ev == BLUSH_CLIENT_EV_RESTORE_FAILED) {
        bcli_error("play %s: %s", p->target, e ? e->msg : "stopped");
        finish(p, BCLI_FAIL);
    }
}

int bcli_play_main(int argc, char **argv)
{
    if (bcli_wants_help(argc, argv)) {
        printf("usage: blush-client [--connect HOST:PORT] play TIMELINE.csv|TAKE.csv SUBJECT[/INSTANCE]\n"
               "           [--rate HZ] [--speed X] [--loop] [--take-fps N] [--quiet]\n\n"
               "Plays a CSV timeline (header: t, basis names, optional global_scale; see\n"
               "docs/CLIENT.md) on the rig in real time: every 1/HZ s (default 60) it sends\n"
               "the state interpolated linearly at the elapsed time, when it changed. The\n"
               "last row goes with ACK and the command exits once the server confirmed it.\n"
               "--speed scales time; --loop repeats until SIGINT/SIGTERM. Every column must\n"
               "be a basis of the subject. Reconnects and restores the rig if the server\n"
               "restarts. Viewers see it on a shared rig (SUBJECT/INSTANCE).\n\n"
               "A Live Link Face take (the app's CSV: Timecode,BlendShapeCount,<curve names>,\n"
               "as the viewer's record button also writes) is recognised by its header and\n"
               "played as SET_CURVES (protocol 1.1) at its recorded times: the timecodes'\n"
               "frame part counts --take-fps frames a second (default 60). state_* columns\n"
               "(applied weights a recording kept for reference) are not sent: the curves\n"
               "reproduce the derived emotions.\n");
        return BCLI_OK;
    }
    play p;
    memset(&p, 0, sizeof p);
    p.rate = 60;
    p.speed = 1;
    p.take_fps = 60;
    p.sent_row = -1;
    const char *target = NULL;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--rate") && v) {
            if (bcli_parse_double(v, 0.1, 1000, &p.rate) < 0) return bcli_usage_error("play", "--rate \"%s\" is not 0.1..1000 Hz", v);
            i++;
        } else if (!strcmp(a, "--speed") && v) {
            if (bcli_parse_double(v, 0.001, 1000, &p.speed) < 0) return bcli_usage_error("play", "--speed \"%s\" is not 0.001..1000", v);
            i++;
        } else if (!strcmp(a, "--take-fps") && v) {
            if (bcli_parse_double(v, 1, 1000, &p.take_fps) < 0) return bcli_usage_error("play", "--take-fps \"%s\" is not 1..1000", v);
            i++;
        } else if (!strcmp(a, "--loop")) p.loop = 1;
        else if (!strcmp(a, "--quiet")) p.quiet = 1;
        else if (a[0] == '-') return bcli_usage_error("play", "unknown option \"%s\"", a);
        else if (!p.path) p.path = a;
        else if (!target) target = a;
        else return bcli_usage_error("play", "unexpected argument \"%s\"", a);
    }
    if (!p.path || !target) return bcli_usage_error("play", "needs TIMELINE.csv and SUBJECT[/INSTANCE]");
    char subject[BLUSH_CLIENT_SUBJECT_MAX], instance[BLUSH_CLIENT_SUBJECT_MAX];
    if (bcli_parse_target(target, subject, instance) < 0)
        return bcli_usage_error("play", "\"%s\" is not SUBJECT[/INSTANCE]", target);
    snprintf(p.target, sizeof p.target, "%s", target);
    blush_client_error err;
    char head[16] = "";
    FILE *hf = fopen(p.path, "rb");
    size_t hn = hf ? fread(head, 1, sizeof head, hf) : 0;
    if (hf) fclose(hf);
    if (blush_client_take_detect(head, hn)) {
        if (blush_client_take_load(p.path, p.take_fps, &p.take, &err) < 0) {
            bcli_error("play: %s", err.msg);
            return BCLI_FAIL;
        }
        p.duration = p.take->t[p.take->nrows - 1];
        fprintf(stderr, "blush-client play: %s is a Live Link Face take: %d rows, %.2f s\n", p.path, p.take->nrows,
                p.duration);
    } else {
        if (blush_client_timeline_load(p.path, &p.tl, &err) < 0) {
            bcli_error("play: %s", err.msg);
            return BCLI_FAIL;
        }
        p.duration = blush_client_timeline_duration(p.tl) / 1.0;
    }
    uv_loop_t loop;
    uv_loop_init(&loop);
    blush_client_config cfg;
    bcli_config(&cfg);
    cfg.on_event = on_event;
    cfg.user = &p;
    if (blush_client_create(&loop, &cfg, &p.c, &err) < 0) {
        bcli_error("%s", err.msg);
        blush_client_timeline_free(p.tl);
        blush_client_take_free(p.take);
        uv_loop_close(&loop);
        return BCLI_FAIL;
    }
    blush_client_open(p.c, subject, instance, on_open, &p, &p.rig);
    uv_timer_init(&loop, &p.timer);
    p.timer.data = &p;
    uint64_t period = (uint64_t)llround(1000.0 / p.rate);
    if (period < 1) period = 1;
    uv_timer_start(&p.timer, on_tick, period, period);
    bcli_signals_start(&loop, &p.sig, on_signal, &p);
    bcli_drain(&loop);
    uv_loop_close(&loop);
    blush_client_timeline_free(p.tl);
    blush_client_take_free(p.take);
    return p.rc;
}
