/* The frame job's work (job threads only): evaluate the rig state, turn it
 * into albedo or render it, encode; and the forget job that drops a
 * subject's GPU copy before the subject is freed. The loop's side of the
 * frame job (products, streams) is in rigs.c. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "streams.h"
#include "rnd.h"

/* The skin LUT is loaded (or built) once per process, by the first job
 * that needs albedo, never on the loop thread. */
static pthread_mutex_t lut_mu = PTHREAD_MUTEX_INITIALIZER;
static skin_lut *lut;
static int lut_rc = 1; /* 1: not tried yet */
static char lut_err[RIG_ERRMSG_MAX + 32];

static const skin_lut *get_lut(char *err, size_t errlen)
{
    pthread_mutex_lock(&lut_mu);
    if (lut_rc == 1) {
        rig_error re;
        lut_rc = skin_lut_default(&lut, &re);
        if (lut_rc < 0) snprintf(lut_err, sizeof lut_err, "skin lookup table: %s", re.msg);
    }
    const skin_lut *l = lut_rc == 0 ? lut : NULL;
    if (!l) snprintf(err, errlen, "%s", lut_err);
    pthread_mutex_unlock(&lut_mu);
    return l;
}

static double now_s(void) { return (double)srv_now_ns() * 1e-9; }

/* What a job thread keeps between frame jobs: its encoder (TurboJPEG
 * handles are not shareable) and, on the GL lane, the renderer, created by
 * the first rendered frame and owning its context for the thread's life. */
typedef struct frame_thread {
    srv_encoder enc;
    rnd_renderer *r;
    int render_failed;
    int msaa;             /* samples for served frames: 1 on llvmpipe, 0 = the default */
    int sss_taps;         /* SSS taps for served frames: 7 on llvmpipe, 0 = the default */
} frame_thread;

static void frame_thread_free(void *p)
{
    frame_thread *t = p;
    rnd_renderer_destroy(t->r);
    srv_encoder_free(&t->enc);
    free(t);
}

static frame_thread *thread_state(srv_worker *w)
{
    if (!w->state) {
        w->state = calloc(1, sizeof(frame_thread));
        if (w->state) w->state_free = frame_thread_free;
    }
    return w->state;
}

static void cpu_frame(srv_worker *w, srv_encoder *enc, srv_frame_job *j)
{
    size_t np = (size_t)j->width * (size_t)j->height;
    float *hb = malloc(sizeof(float) * np);
    float *cm = NULL, *rgb = NULL;
    rig_error re;
    if (!hb) { j->rc = RIG_ENOMEM; snprintf(j->err, sizeof j->err, "out of memory"); goto done; }
    j->rc = rig_eval_sized(j->subject, &j->state, j->width, j->height, w->pool, hb, &re);
    if (j->rc < 0) { snprintf(j->err, sizeof j->err, "evaluation: %s", re.msg); goto done; }
    if (j->content == WIRE_CONTENT_HEMOGLOBIN) {
        j->t_eval1 = srv_now_ns();
        j->rc = srv_encode(enc, j->encoding, j->quality, j->width, j->height, 1, hb, NULL,
                           &j->data, &j->len, j->err, sizeof j->err);
    } else if (j->content == WIRE_CONTENT_ALBEDO) {
        const skin_lut *l = get_lut(j->err, sizeof j->err);
        if (!l) { j->rc = RIG_EIO; goto done; }
        const rig_subject *s = j->subject;
        cm = malloc(sizeof(float) * np);
        rgb = malloc(sizeof(float) * np * 3);
        if (!cm || !rgb || !s->melanin) {
            j->rc = RIG_ENOMEM;
            snprintf(j->err, sizeof j->err, s->melanin ? "out of memory" : "subject has no melanin map");
            goto done;
        }
        j->rc = rig_resample(s->melanin, s->width, s->height, cm, j->width, j->height);
        if (j->rc == 0) j->rc = skin_albedo_eval(l, cm, hb, np, rgb);
        if (j->rc < 0) { snprintf(j->err, sizeof j->err, "albedo evaluation failed"); goto done; }
        j->t_eval1 = srv_now_ns();
        j->rc = srv_encode(enc, j->encoding, j->quality, j->width, j->height, 3, rgb, NULL,
                           &j->data, &j->len, j->err, sizeof j->err);
    } else {
        j->rc = RIG_EUNSUPPORTED;
        snprintf(j->err, sizeof j->err, "content %d has no CPU path", j->content);
    }
done:
    free(hb);
    free(cm);
    free(rgb);
}

/* Encodes a rendered frame's pixels and lets them go: on the render thread
 * (serial path) or on a CPU job thread (pipeline, the job's second step). */
static void encode_rendered(srv_encoder *enc, srv_frame_job *j)
{
    double t0 = now_s();
    j->rc = srv_encode(enc, j->encoding, j->quality, j->width, j->height, 3, NULL, j->rgb, &j->data, &j->len,
                       j->err, sizeof j->err);
    j->encode_s = now_s() - t0;
    j->encoded = 1;
    free(j->rgb);
    j->rgb = NULL;
}

/* Content 3, on the GL lane: render and read back, timed apart, then encode
 * here unless the loop asked for the pipeline (encoding on the CPU lane). */
static void gl_frame(frame_thread *t, srv_frame_job *j)
{
    if (!t->r && !t->render_failed) {
        if (rnd_renderer_create(NULL, &t->r, j->err, sizeof j->err) < 0 ||
            rnd_renderer_init_gl(t->r, j->err, sizeof j->err) < 0) {
            rnd_renderer_destroy(t->r);
            t->r = NULL;
            t->render_failed = 1;
        } else {
            /* On a software rasteriser 4x MSAA is most of a frame's cost
             * (docs/RENDER.md: ~75 % on llvmpipe), so served frames there use
             * one sample and keep their rate; a GPU gets the default 4. */
            int soft = strstr(rnd_renderer_gl_renderer(t->r), "llvmpipe") != NULL;
            t->msaa = soft ? 1 : 0;
            /* And 7 SSS taps instead of 17: docs/PARETO.md measured 7 to 33
             * taps equal within 0.002 mean ΔE2000 at 512², 7 being 17 %
             * cheaper than 17 on llvmpipe. */
            t->sss_taps = soft ? 7 : 0;
        }
    }
    if (t->render_failed || !t->r) {
        j->rc = RIG_EUNSUPPORTED;
        j->code = WIRE_CODE_UNSUPPORTED;
        return;
    }
    rnd_view v = { 0 };
    v.msaa = j->msaa ? j->msaa : t->msaa; /* --render-msaa, else the platform's choice */
    v.sss_taps = t->sss_taps;
    v.width = j->width;
    v.height = j->height;
    v.yaw_deg = j->camera[0];
    v.pitch_deg = j->camera[1];
    v.distance = j->camera[2];
    if (j->has_curves) v.arkit_curves = j->curves; /* 1.1: tracked face */
    j->rgb = malloc((size_t)j->width * (size_t)j->height * 3);
    if (!j->rgb) {
        j->rc = RIG_ENOMEM;
        snprintf(j->err, sizeof j->err, "out of memory");
        return;
    }
    rnd_stats before, after;
    rnd_renderer_stats(t->r, &before);
    const rig_state *states[1] = { &j->state };
    /* Start issues the GL work and the readback into a pixel buffer;
     * finish waits for its fence and copies the pixels out. Timed apart,
     * they show where a frame's time goes (/metrics, docs/SERVER.md). */
    double t0 = now_s();
    int ticket = rnd_render_start(t->r, j->subject, states, 1, &v, j->err, sizeof j->err);
    double t1 = now_s();
    j->rc = ticket < 0 ? ticket : rnd_render_finish(t->r, ticket, j->rgb, j->err, sizeof j->err);
    double t2 = now_s();
    j->t_eval1 = srv_now_ns();
    rnd_renderer_stats(t->r, &after);
    j->gl_ran = after.frames_rendered > before.frames_rendered;
    j->render_s = t1 - t0;
    j->readback_s = t2 - t1;
    j->rendered = 1;
    if (j->rc < 0) {
        free(j->rgb);
        j->rgb = NULL;
        return;
    }
    if (!j->pipeline) encode_rendered(&t->enc, j);
}

void srv_frame_work(srv_job *job, srv_worker *w)
{
    srv_frame_job *j = (srv_frame_job *)job;
    double t0 = now_s();
    /* A pipelined rendered frame comes here twice (render, then encode):
     * its eval stage starts at the first step. */
    if (!j->t_eval0) j->t_eval0 = srv_now_ns();
    j->code = WIRE_CODE_INTERNAL;
    frame_thread *t = thread_state(w);
    if (!t) {
        j->rc = RIG_ENOMEM;
        snprintf(j->err, sizeof j->err, "out of memory");
    } else if (w->lane == SRV_LANE_GL) {
        gl_frame(t, j);
    } else if (j->rgb) {
        encode_rendered(&t->enc, j); /* the pipeline's second step */
    } else {
        cpu_frame(w, &t->enc, j);
    }
    j->t_ready = srv_now_ns();
    j->seconds += now_s() - t0; /* both steps of a pipelined frame */
}

void srv_forget_work(srv_job *job, srv_worker *w)
{
    srv_forget_job *j = (srv_forget_job *)job;
    frame_thread *t = w->state;
    if (t && t->r) rnd_renderer_forget_subject(t->r, j->subject);
    /* Freed here, after the renderer let go of it: a later subject at the
     * same address can never hit a stale GPU copy. */
    rig_subject_free(j->subject);
    j->subject = NULL;
}
