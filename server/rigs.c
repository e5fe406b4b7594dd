/* Rig instances and the per-stream frame scheduling of streams.h:
 * identical requests share one product, nothing is computed unless a stream
 * wants it, and every stream holds at most one unsent frame. */
#include <math.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "llcurves.h"
#include "streams.h"

/* ------------------------------------------------------------------ */
/* Frames and products                                                 */

void srv_frame_release(srv_frame *f)
{
    if (!f || --f->refs > 0) return;
    free(f->data);
    free(f);
}

static void inflight_remove_rig(srv_server *srv, srv_rig *rig)
{
    for (int i = 0; i < srv->ninflight; i++)
        if (srv->inflight[i].rig == rig) srv->inflight[i].rig = NULL;
}

static void product_free(srv_product *p)
{
    if (p->job) srv_job_cancel(p->job);
    srv_frame_release(p->frame);
    free(p);
}

/* Unlinks *pp from its rig, keeping the cache accounting exact. */
static void product_drop(srv_server *srv, srv_rig *rig, srv_product **pp)
{
    srv_product *p = *pp;
    *pp = p->next;
    for (srv_stream *st = rig->streams; st; st = st->rnext)
        if (st->prefetch == p) st->prefetch = NULL;
    if (p->frame) {
        rig->cache_bytes -= p->frame->len;
        srv->cache_bytes -= p->frame->len;
    }
    srv->nproducts--;
    product_free(p);
}

static int same_key(const srv_product *p, const srv_stream *st)
{
    return p->content == st->content && p->encoding == st->encoding && p->width == st->width &&
           p->height == st->height && p->quality == st->quality && !memcmp(p->camera, st->camera, sizeof p->camera);
}

static int product_has_waiters(const srv_rig *rig, const srv_product *p)
{
    for (const srv_stream *st = rig->streams; st; st = st->rnext)
        if (st->waiting == p || st->prefetch == p) return 1;
    return 0;
}

/* Some live stream of the rig could still take this product. */
static int product_wanted(const srv_rig *rig, const srv_product *p)
{
    for (const srv_stream *st = rig->streams; st; st = st->rnext)
        if (st->waiting == p || same_key(p, st)) return 1;
    return 0;
}

/* The least recently used product of rig that holds a finished frame (a
 * product being computed has waiters and no bytes yet). */
static srv_product **lru_of(srv_rig *rig)
{
    srv_product **best = NULL;
    for (srv_product **pp = &rig->products; *pp; pp = &(*pp)->next)
        if ((*pp)->frame && !(*pp)->computing && (!best || (*pp)->used < (*best)->used)) best = pp;
    return best;
}

static void consider(srv_rig *rig, srv_rig **best_rig, srv_product ***best)
{
    srv_product **pp = lru_of(rig);
    if (pp && (!*best || (*pp)->used < (**best)->used)) { *best = pp; *best_rig = rig; }
}

/* Server-wide bound: every rig is a shared instance or a handle of some
 * connection, so those two lists reach them all. */
static void evict_server(srv_server *srv)
{
    while (srv->cache_bytes > srv->lim.product_cache_max) {
        srv_rig *br = NULL;
        srv_product **bp = NULL;
        for (srv_rig *r = srv->shared; r; r = r->next) consider(r, &br, &bp);
        for (srv_conn *c = srv->conns; c; c = c->next)
            for (int i = 0; i < c->nhandles; i++)
                if (!c->handles[i].rig->instance[0]) consider(c->handles[i].rig, &br, &bp);
        if (!bp) return;
        product_drop(srv, br, bp);
        srv->cache_evictions++;
    }
}

/* Drops the products nobody can use any more: older states nobody waits
 * for, and current ones no live stream of the rig asks for (a viewer that
 * cycles through sizes leaves nothing behind). Then holds the rig and the
 * server to their byte bounds, least recently used first. Frames dropped
 * here live on in the slots and writes that hold them. */
static void prune(srv_server *srv, srv_rig *rig)
{
    srv_product **pp = &rig->products;
    while (*pp) {
        srv_product *p = *pp;
        if (!product_has_waiters(rig, p) && (p->version < rig->version || !product_wanted(rig, p)))
            product_drop(srv, rig, pp);
        else
            pp = &p->next;
    }
    while (rig->cache_bytes > srv->lim.product_cache_rig) {
        srv_product **lru = lru_of(rig);
        if (!lru) break;
        product_drop(srv, rig, lru);
        srv->cache_evictions++;
    }
    evict_server(srv);
}

static srv_product *find_product(srv_rig *rig, const srv_stream *st, uint64_t version)
{
    for (srv_product *p = rig->products; p; p = p->next)
        if (p->version == version && same_key(p, st)) return p;
    return NULL;
}

static void fill_state(const srv_rig *rig, rig_state *out)
{
    rig_state_init(out);
    out->global_scale = rig->global_scale;
    const rig_subject *s = rig->subj->s;
    float w[RIG_MAX_BASES];
    srv_rig_applied(rig, w);
    for (int i = 0; i < s->nbases && out->n < RIG_MAX_BASES; i++) {
        if (w[i] == 0.0f) continue;
        snprintf(out->names[out->n], RIG_NAME_MAX, "%s", s->basis_names[i]);
        out->weights[out->n] = w[i];
        out->n++;
    }
}

static void frame_done(srv_job *j);
static void frame_cancelled(srv_job *j, const char *why);
static void frame_complete(srv_server *srv, srv_frame_job *job, int cancelled);

static srv_product *start_product(srv_server *srv, srv_rig *rig, const srv_stream *st)
{
    if (SRV_ARRAY_RESERVE(srv->inflight, srv->ninflight, srv->capinflight, 16) < 0) return NULL;
    srv_product *p = calloc(1, sizeof *p);
    srv_frame_job *j = calloc(1, sizeof *j);
    if (!p || !j) { free(p); free(j); return NULL; }
    p->job_id = j->id = ++srv->next_job_id;
    p->version = rig->version;
    p->seq = srv_rig_state_seq(rig);
    p->t_state = rig->t_state;
    p->content = st->content;
    p->encoding = st->encoding;
    p->quality = st->quality;
    p->width = st->width;
    p->height = st->height;
    memcpy(p->camera, st->camera, sizeof p->camera);
    p->computing = 1;
    p->job = &j->job;
    p->used = ++srv->cache_tick;
    p->next = rig->products;
    rig->products = p;
    srv->nproducts++;

    srv_job_init(&j->job, st->content == WIRE_CONTENT_RENDER ? SRV_LANE_GL : SRV_LANE_CPU, srv_frame_work,
                 frame_done, frame_cancelled, srv);
    j->subject = rig->subj->s;
    if (st->content == WIRE_CONTENT_RENDER) rig->subj->rendered = 1;
    fill_state(rig, &j->state);
    j->content = st->content;
    j->msaa = srv->lim.render_msaa;
    j->pipeline = srv->lim.render_pipeline;
    j->encoding = st->encoding;
    j->quality = st->quality;
    j->width = st->width;
    j->height = st->height;
    memcpy(j->camera, st->camera, sizeof j->camera);
    if (st->content == WIRE_CONTENT_RENDER && rig->has_curves) {
        j->has_curves = 1;
        memcpy(j->curves, rig->curves, sizeof j->curves);
    }
    /* The job reads the subject; this reference keeps it alive until the
     * loop has seen the job come back. */
    rig->subj->refs++;
    srv->inflight[srv->ninflight++] = (struct srv_inflight){ j->id, rig, rig->subj };
    j->t_queued = srv_now_ns();
    srv_jobs_submit(&srv->jobs, &j->job);
    return p;
}

/* ------------------------------------------------------------------ */
/* Rigs                                                                */

srv_rig *srv_rig_open(srv_server *srv, srv_subject *subj, const char *instance)
{
    if (instance[0]) {
        for (srv_rig *r = srv->shared; r; r = r->next)
            if (strcmp(r->instance, instance) == 0 && strcmp(r->subj->s->name, subj->s->name) == 0) {
                r->refs++;
                if (srv->rig_events.held) srv->rig_events.held(srv, r, 0);
                return r;
            }
    }
    srv_rig *r = calloc(1, sizeof *r);
    if (!r) return NULL;
    r->refs = 1;
    r->id = ++srv->next_rig_id;
    r->subj = subj;
    subj->refs++;
    snprintf(r->instance, sizeof r->instance, "%s", instance);
    r->global_scale = 1.0f;
    r->seq = 0;
    r->version = 1;
    r->t_state = srv_now_ns();
    if (instance[0]) {
        r->next = srv->shared;
        srv->shared = r;
        if (srv->rig_events.held) srv->rig_events.held(srv, r, 1);
    }
    return r;
}

void srv_rig_release(srv_server *srv, srv_rig *rig)
{
    if (!rig) return;
    --rig->refs;
    if (rig->instance[0] && srv->rig_events.released) srv->rig_events.released(srv, rig);
    if (rig->refs > 0) return;
    if (rig->instance[0]) {
        for (srv_rig **pp = &srv->shared; *pp; pp = &(*pp)->next)
            if (*pp == rig) { *pp = rig->next; break; }
    }
    inflight_remove_rig(srv, rig);
    while (rig->products) product_drop(srv, rig, &rig->products);
    srv_subject_release(rig->subj);
    free(rig);
}

/* Before an effective change at `now`: how often this rig changes,
 * smoothed over ~8 changes; a pause of a second or more starts afresh. */
static void note_change(srv_rig *rig, uint64_t now)
{
    uint64_t dt = now > rig->t_state ? now - rig->t_state : 0;
    if (dt >= 1000000000ull || !rig->state_period_ns) rig->state_period_ns = dt < 1000000000ull ? dt : 0;
    else if (dt > rig->state_period_ns) rig->state_period_ns += (dt - rig->state_period_ns) / 8;
    else rig->state_period_ns -= (rig->state_period_ns - dt) / 8;
}

static int set_state_local(srv_server *srv, srv_rig *rig, const float *weights, float g, uint32_t seq);

/* --bus: every accepted state of a shared rig goes to the bus (bus.c). */
static void tell_changed(srv_server *srv, srv_rig *rig)
{
    if (rig->instance[0] && srv->rig_events.changed) srv->rig_events.changed(srv, rig);
}

/* The version bump of an effective change: its timing, the products it
 * makes stale, and the streams that want the new state. */
static void bump(srv_server *srv, srv_rig *rig, uint64_t now)
{
    rig->version++;
    note_change(rig, now);
    rig->t_state = now;
    prune(srv, rig);
    for (srv_stream *st = rig->streams; st; st = st->rnext) srv_stream_kick(srv, st);
}

int srv_rig_set(srv_server *srv, srv_rig *rig, const float *weights, float g, uint32_t seq)
{
    int r = set_state_local(srv, rig, weights, g, seq);
    tell_changed(srv, rig);
    return r;
}

static int set_state_local(srv_server *srv, srv_rig *rig, const float *weights, float g, uint32_t seq)
{
    rig->seq = seq;
    int nb = rig->subj->s->nbases;
    int same = g == rig->global_scale;
    for (int i = 0; same && i < nb; i++) same = weights[i] == rig->weights[i];
    /* Unchanged weights and scale: no new version, no work. */
    if (same) return 0;
    memcpy(rig->weights, weights, sizeof(float) * (size_t)nb);
    rig->global_scale = g;
    bump(srv, rig, srv_now_ns());
    return 1;
}

int srv_rig_set_applied(srv_server *srv, srv_rig *rig, const float *weights, const float *derived, float g,
                        uint32_t seq, int has_curves, const float *curves, uint32_t curves_seq)
{
    int nb = rig->subj->s->nbases;
    size_t wb = sizeof(float) * (size_t)nb;
    int same = g == rig->global_scale && has_curves == rig->has_curves && !memcmp(weights, rig->weights, wb) &&
               !memcmp(derived, rig->derived, wb) &&
               (!has_curves || !memcmp(curves, rig->curves, sizeof rig->curves));
    uint64_t now = srv_now_ns();
    rig->seq = seq;
    rig->curves_seq = curves_seq;
    /* A local SET_CURVES that follows smooths on from these values. */
    if (has_curves) rig->t_curves = now;
    if (same) return 0;
    memcpy(rig->weights, weights, wb);
    memcpy(rig->derived, derived, wb);
    rig->global_scale = g;
    rig->has_curves = has_curves;
    if (has_curves) memcpy(rig->curves, curves, sizeof rig->curves);
    else memset(rig->curves, 0, sizeof rig->curves);
    bump(srv, rig, now);
    return 1;
}

/* ------------------------------------------------------------------ */
/* Curves (1.1)                                                        */

/* The combination rule (docs/SERVER.md): for each emotion basis, the
 * operator's weight plus the derived one, capped at 1 (a basis weight's
 * range); exercise, alcohol, any basis the map does not name, and the
 * global scale come from the operator alone. The model's normalisation
 * (sum over 1 -> divided by the sum) then applies as to any state. */
void srv_rig_applied(const srv_rig *rig, float *w)
{
    int nb = rig->subj->s->nbases;
    for (int i = 0; i < nb; i++) {
        float v = rig->weights[i] + rig->derived[i];
        w[i] = v > 1.0f ? 1.0f : v;
    }
}

uint32_t srv_rig_state_seq(const srv_rig *rig) { return rig->seq > rig->curves_seq ? rig->seq : rig->curves_seq; }

/* Derived weights closer than this to their target snap to it, so a held
 * expression settles and stops making new versions (1e-4 is far below
 * what changes a frame: hemoglobin maps vary by ~1e-2 across a weight). */
#define DERIVED_SNAP 1e-4f

static int set_curves_local(srv_server *srv, srv_rig *rig, const float *curves, int has, uint32_t seq);

int srv_rig_set_curves(srv_server *srv, srv_rig *rig, const float *curves, int has, uint32_t seq)
{
    int r = set_curves_local(srv, rig, curves, has, seq);
    tell_changed(srv, rig);
    return r;
}

static int set_curves_local(srv_server *srv, srv_rig *rig, const float *curves, int has, uint32_t seq)
{
    const rig_subject *s = rig->subj->s;
    const srv_emotion_map *map = srv->emotions;
    uint64_t now = srv_now_ns();
    rig->curves_seq = seq;
    float target[RIG_MAX_BASES] = { 0 };
    if (has && map) {
        float e[SRV_EMOTION_MAX];
        srv_emotion_eval(map, curves, e);
        for (int k = 0; k < map->n; k++) {
            int b = rig_subject_find_basis(s, map->e[k].name);
            if (b >= 0) target[b] = e[k];
        }
    }
    /* First-order low-pass in continuous time: the step since the last
     * curves decides how far the derived weights move, so the filter is
     * the same at 30 or 60 Hz, and a lone SET_CURVES after a pause
     * (dt >> tau) applies at once. */
    double tau = map && map->tau_s > 0 ? map->tau_s : 0.05;
    double dt = rig->t_curves && now > rig->t_curves ? (double)(now - rig->t_curves) * 1e-9 : 1e9;
    float alpha = srv_filter_ema_alpha(dt, tau); /* the ema of --curve-filter (llcurves.h) */
    int changed = has != rig->has_curves;
    if (has && !changed)
        for (int i = 0; i < WIRE_NCURVES && !changed; i++) changed = curves[i] != rig->curves[i];
    for (int i = 0; i < s->nbases; i++) {
        float d = rig->derived[i] + alpha * (target[i] - rig->derived[i]);
        if (fabsf(d - target[i]) < DERIVED_SNAP) d = target[i];
        if (d != rig->derived[i]) changed = 1;
        rig->derived[i] = d;
    }
    rig->t_curves = now;
    /* A new timecode alone is no change: a held face sends no STATEs; the
     * next one carries the timecode of its curves. */
    rig->has_timecode = has && rig->has_pending_timecode;
    rig->timecode_ns = rig->has_timecode ? rig->pending_timecode_ns : 0;
    rig->has_pending_timecode = 0;
    if (has) memcpy(rig->curves, curves, sizeof rig->curves);
    else memset(rig->curves, 0, sizeof rig->curves);
    rig->has_curves = has;
    if (!changed) return 0;
    bump(srv, rig, now);
    return 1;
}

/* A content-4 stream: one STATE with what the rig applies. */
static int send_state(srv_server *srv, srv_stream *st)
{
    const srv_rig *rig = st->rig;
    const rig_subject *s = rig->subj->s;
    wire_msg m = { .type = WIRE_STATE, .id = st->id };
    wire_state_msg *o = &m.u.state;
    o->stream = st->id;
    o->state_seq = srv_rig_state_seq(rig);
    o->t_state = rig->t_state;
    o->global_scale = rig->global_scale;
    float w[RIG_MAX_BASES];
    srv_rig_applied(rig, w);
    double sum = 0;
    int nb = s->nbases > WIRE_LIST_MAX ? WIRE_LIST_MAX : s->nbases;
    for (int i = 0; i < nb; i++) sum += w[i];
    /* Report after the model's normalisation: what the maps show. */
    double norm = sum > 1.0 ? 1.0 / sum : 1.0;
    o->n = (uint16_t)nb;
    for (int i = 0; i < nb; i++) {
        o->w[i].basis = wire_cstr(s->basis_names[i]);
        o->w[i].weight = (float)(w[i] * norm);
    }
    if (rig->has_curves) {
        o->m = WIRE_NCURVES;
        for (int i = 0; i < WIRE_NCURVES; i++) {
            o->c[i].name = wire_cstr(wire_curve_names[i]);
            o->c[i].value = rig->curves[i];
        }
    }
    o->has_timecode = rig->has_timecode;
    o->timecode_ns = rig->timecode_ns;
    if (srv_conn_send(st->conn, &m) < 0) return -1;
    srv->metrics.states_sent++;
    return 0;
}

/* ------------------------------------------------------------------ */
/* Streams                                                             */

void srv_stream_attach(srv_stream *st, srv_rig *rig)
{
    st->rig = rig;
    st->rprev = NULL;
    st->rnext = rig->streams;
    if (rig->streams) rig->streams->rprev = st;
    rig->streams = st;
}

void srv_stream_detach(srv_server *srv, srv_stream *st)
{
    srv_rig *rig = st->rig;
    if (!rig) return;
    if (st->rprev) st->rprev->rnext = st->rnext;
    else rig->streams = st->rnext;
    if (st->rnext) st->rnext->rprev = st->rprev;
    st->rnext = st->rprev = NULL;
    srv_product *w = st->waiting, *pf = st->prefetch;
    st->waiting = NULL;
    st->prefetch = NULL;
    /* Nobody else wants it: a job still queued need not run. */
    if (w && w->job && !product_has_waiters(rig, w)) srv_job_cancel(w->job);
    if (pf && pf->job && !product_has_waiters(rig, pf)) srv_job_cancel(pf->job);
    srv_frame_release(st->pending);
    st->pending = NULL;
    st->rig = NULL;
    st->dead = 1;
    srv_deadline_cancel(&srv->deadlines, &st->dl);
    prune(srv, rig);
}

static void on_stream_deadline(srv_deadline *d)
{
    srv_stream *st = (srv_stream *)((char *)d - offsetof(srv_stream, dl));
    if (!st->dead && st->conn) srv_stream_kick(st->conn->srv, st);
}

/* The max_fps gate, two rules (issue 16):
 *   spacing  consecutive frames of a stream are never closer than
 *            interval - SLOT_TOLERANCE_NS;
 *   rate     a theoretical send time (tat_ns) advances one interval per
 *            frame, and a frame may go at most one interval before it
 *            (a leaky bucket one frame deep), so over any window a stream
 *            sends at most one frame more than max_fps allows: 60 means 60.
 * The spacing tolerance absorbs a frame or state that comes a little early
 * (the operator's own timer jitters by a millisecond), and the bucket lets
 * a stream's phase follow its states: a stream whose slots fell late
 * against them moves earlier by the tolerance each frame until frames go
 * as soon as they are ready, instead of holding each for most of a period.
 * The tolerance is 2 ms, an eighth of the interval for streams faster
 * than 62.5 fps: an operator at 60 Hz on a loaded machine jitters by
 * milliseconds, and the phase recovers by the tolerance each frame after
 * each late state; the rate rule keeps the long-run fps whatever it is. */
#define SLOT_TOLERANCE_NS 2000000ull

static uint64_t slot_tolerance(const srv_stream *st)
{
    uint64_t t8 = st->interval_ns / 8;
    return t8 < SLOT_TOLERANCE_NS ? t8 : SLOT_TOLERANCE_NS;
}

/* A frame (or state) of st went out at `now`. */
static void note_send(srv_stream *st, uint64_t now)
{
    uint64_t tat = st->sent_any && st->tat_ns > now ? st->tat_ns : now;
    st->tat_ns = tat + st->interval_ns;
    st->last_send = now;
    st->sent_any = 1;
    st->fresh_until = 0;
}

/* Through the sender the server gave (streams.h srv_frame_sender): the
 * write is the layer above's, which calls srv_stream_write_done back. */
static void send_now(srv_server *srv, srv_stream *st, srv_frame *f)
{
    if (srv->send_frame && srv->send_frame(st->conn, st, f) == 0) {
        st->inflight = 1;
        note_send(st, srv_now_ns());
        st->sent_version = f->version;
    }
}

/* The earliest time the next frame may go out: both rules of the gate. */
static uint64_t next_slot(const srv_stream *st)
{
    if (!st->sent_any) return 0;
    uint64_t spacing = st->last_send + st->interval_ns - slot_tolerance(st);
    uint64_t rate = st->tat_ns - st->interval_ns;
    return spacing > rate ? spacing : rate;
}

/* A nanosecond deadline (deadline.h), not a millisecond uv_timer: libuv
 * rounds to whole milliseconds from a cached loop time, which made a
 * 60 fps stream wait 17-18 ms a frame. */
static void arm_timer(srv_server *srv, srv_stream *st, uint64_t at, uint64_t now)
{
    (void)now;
    srv_deadline_arm(&srv->deadlines, srv->loop, &st->dl, at);
}

/* A frame for st: straight to the socket when its last write is done and
 * its slot is open, otherwise into the one slot, replacing an older unsent
 * frame (latest wins); a frame held only for its slot gets a timer. */
static void offer(srv_server *srv, srv_stream *st, srv_frame *f)
{
    uint64_t now = srv_now_ns(), slot = next_slot(st);
    if (st->inflight || now < slot) {
        if (st->pending == f) return;
        if (st->pending) srv->metrics.frames_dropped++;
        srv_frame_release(st->pending);
        f->refs++;
        st->pending = f;
        if (!st->inflight) arm_timer(srv, st, slot, now);
        return;
    }
    /* An older frame still held (a stream waiting for this fresher one,
     * wait_for_fresh) is dropped: it must never follow a newer one. */
    if (st->pending && st->pending != f) {
        srv->metrics.frames_dropped++;
        srv_frame_release(st->pending);
        st->pending = NULL;
    } else if (st->pending == f) {
        st->pending = NULL;
        send_now(srv, st, f);
        srv_frame_release(f);
        return;
    }
    send_now(srv, st, f);
}

/* Sends the held frame once the write is done and the slot is open. */
/* A stream slower than its rig's states (a 30 fps viewer of a 60 Hz
 * operator) would send at each slot whatever frame the last state made, up
 * to a state period old, and stay in that phase for good. So when its slot
 * opens on a frame older than half a state period while states keep
 * coming, it waits for the next state's frame (offer sends that at once),
 * for at most one period and a lead: its slots then line up with the
 * states, and later frames go out as soon as they are made. Returns 1
 * while it waits. */
static int wait_for_fresh(srv_server *srv, srv_stream *st, uint64_t now)
{
    const srv_rig *rig = st->rig;
    uint64_t per = rig ? rig->state_period_ns : 0;
    if (st->fresh_until) return now < st->fresh_until;
    if (!per || st->interval_ns < per + per / 2 || st->content == WIRE_CONTENT_STATE) return 0;
    if (now < st->pending->t_state + per / 2) return 0;  /* fresh enough */
    if (now > rig->t_state + per + per / 2) return 0;    /* states paused: the trailing frame goes now */
    uint64_t lead = st->lead_ns < per ? st->lead_ns : per;
    st->fresh_until = now + per + lead;
    arm_timer(srv, st, st->fresh_until, now);
    return 1;
}

static int flush_pending(srv_server *srv, srv_stream *st)
{
    /* A newer frame being made for this stream goes instead, as soon as
     * it is done (offer): sending the held one now would put two frames
     * within a compute time of each other's making. */
    if (!st->pending || st->inflight || st->waiting) return 0;
    uint64_t now = srv_now_ns(), slot = next_slot(st);
    if (now < slot) {
        arm_timer(srv, st, slot, now);
        return 0;
    }
    if (wait_for_fresh(srv, st, now)) return 0;
    srv_frame *f = st->pending;
    st->pending = NULL;
    send_now(srv, st, f);
    srv_frame_release(f);
    return 1;
}

/* Replies queued past this make a state stream wait (and then send the
 * latest state): a reader that stalls holds at most this much of STATE. */
#define STATE_QUEUE_MAX (64u * 1024u)

static void maybe_prefetch(srv_server *srv, srv_stream *st);

void srv_stream_kick(srv_server *srv, srv_stream *st)
{
    if (st->dead || !st->rig || !st->conn || st->conn->state != SRV_CONN_READY) return;
    if (st->waiting) {
        /* Its frame is rendered and being encoded: the render thread may
         * take the newer state now (pipeline). */
        if (st->waiting->rendered) maybe_prefetch(srv, st);
        return;
    }
    srv_rig *rig = st->rig;
    uint64_t target = rig->version;
    if (st->content == WIRE_CONTENT_STATE) {
        /* No product, no job: a STATE is made here, now, from the rig.
         * Latest wins because whatever is sent is the current state. */
        if (st->sent_any && st->sent_version == target) return;
        uint64_t now = srv_now_ns(), slot = next_slot(st);
        if (now < slot) { arm_timer(srv, st, slot, now); return; }
        if (st->conn->reply_queued > STATE_QUEUE_MAX) { arm_timer(srv, st, now + st->interval_ns, now); return; }
        if (send_state(srv, st) == 0) {
            note_send(st, now);
            st->sent_version = target;
        }
        return;
    }
    if (st->pending) {
        flush_pending(srv, st);
        if (!st->pending) return;
        if (st->pending->version == target) return;
        srv_product *p = find_product(rig, st, target);
        if (p && p->frame) { p->used = ++srv->cache_tick; offer(srv, st, p->frame); return; }
        /* A frame held only for its slot (the stream's write is done) gives
         * way to the newer state's, computed now, so what goes at the slot
         * is the latest. A slow reader (its write not done) computes
         * nothing more: one unsent frame's worth of work at most. */
        if (st->inflight) return;
        if (!p && !(p = start_product(srv, rig, st))) return;
        st->kick_time = srv_now_ns();
        p->used = ++srv->cache_tick;
        if (p->computing) st->waiting = p;
        return;
    }
    if (st->sent_any && st->sent_version == target) return;
    /* Start computing one lead time before the slot, so the frame is ready
     * when the slot opens: the stream then keeps its max_fps instead of
     * losing the evaluation time every period. The frame itself is held
     * until the slot (offer), so frames are never closer than the interval. */
    uint64_t now = srv_now_ns(), slot = next_slot(st);
    /* At most half an interval early: a frame's t_ready then stays within
     * half an interval of its send (the spacing the tests read from it). */
    uint64_t lead = st->lead_ns < st->interval_ns / 2 ? st->lead_ns : st->interval_ns / 2;
    if (slot > lead && now < slot - lead) {
        arm_timer(srv, st, slot - lead, now);
        return;
    }
    srv_product *p = find_product(rig, st, target);
    if (!p) {
        p = start_product(srv, rig, st);
        if (!p) { srv_log("conn %llu: out of memory for a frame", (unsigned long long)st->conn->id); return; }
    }
    st->kick_time = now;
    p->used = ++srv->cache_tick;
    if (st->prefetch == p) st->prefetch = NULL; /* what it rendered ahead is now its turn */
    if (p->frame) offer(srv, st, p->frame);
    else if (p->computing) st->waiting = p;
    /* else: this state failed to evaluate (logged); wait for the next. */
}

/* The render pipeline (docs/SERVER.md "Rendered frames"): while the frame
 * a stream waits for is being encoded on a CPU thread, the render thread
 * is free, so a stream that cannot keep its rate one frame at a time (it
 * waits at least its interval for each) has the rig's newer state rendered
 * now. At most one such product per stream; the stream takes it once its
 * current frame is out, so it still holds at most one unsent frame. A
 * stream that keeps its rate gets nothing ahead: it would only render
 * frames that "latest wins" then drops. */
static void maybe_prefetch(srv_server *srv, srv_stream *st)
{
    srv_rig *rig = st->rig;
    const srv_product *w = st->waiting;
    if (st->prefetch || !w || st->content != WIRE_CONTENT_RENDER || !srv->lim.render_pipeline) return;
    /* Both the smoothed wait and the last one: the smoothed lead alone
     * stays high for a few dozen frames after the first (shader
     * compilation), when a stream may well keep its rate. */
    if (rig->version == w->version || st->lead_ns < st->interval_ns || st->last_wait_ns < st->interval_ns) return;
    srv_product *q = find_product(rig, st, rig->version);
    if (!q) q = start_product(srv, rig, st);
    if (!q) return;
    q->used = ++srv->cache_tick;
    st->prefetch = q;
    st->prefetch_time = srv_now_ns();
    srv->metrics.render_prefetched++;
}

/* st's frame is out: the product rendered ahead for it becomes the one it
 * waits for (or, finished first, is offered now). */
static void take_prefetch(srv_server *srv, srv_stream *st)
{
    srv_product *q = st->prefetch;
    if (!q) return;
    st->prefetch = NULL;
    if (q->computing) {
        st->waiting = q;
        st->kick_time = st->prefetch_time;
    } else if (q->frame && (!st->sent_any || q->version > st->sent_version) &&
               (!st->pending || st->pending->version < q->version)) {
        q->used = ++srv->cache_tick; /* newer than anything the stream has: never a frame twice */
        offer(srv, st, q->frame);
    }
}

/* Smooths how long this stream waits for a computed frame (the prefetch
 * lead): rises at once, decays by 1/8 per frame. */
static void note_lead(srv_stream *st)
{
    uint64_t now = srv_now_ns();
    if (!st->kick_time || now < st->kick_time) return;
    uint64_t d = now - st->kick_time;
    st->last_wait_ns = d;
    st->lead_ns = d > st->lead_ns ? d : st->lead_ns - (st->lead_ns - d) / 8;
}

void srv_stream_write_done(srv_server *srv, srv_stream *st)
{
    st->inflight = 0;
    if (st->dead) return;
    flush_pending(srv, st);
    srv_stream_kick(srv, st);
}

int srv_stream_timer_init(srv_server *srv, srv_stream *st)
{
    if (uv_timer_init(srv->loop, &st->timer) != 0) return -1;
    st->timer.data = st;
    srv_deadline_init(&st->dl, on_stream_deadline);
    return 0;
}

/* ------------------------------------------------------------------ */
/* A frame job came back                                               */

static void frame_job_free(srv_frame_job *job)
{
    free(job->data);
    free(job->rgb);
    free(job);
}

static void stage_add(double s, double *sum, double *max)
{
    *sum += s;
    if (s > *max) *max = s;
}

/* A rendered frame's GL step came back, counted once whatever follows. */
static void note_render(srv_metrics *m, const srv_frame_job *job)
{
    if (job->gl_ran) m->frames_rendered++;
    else m->render_reused++;
    m->render_count++;
    stage_add(job->render_s, &m->render_sum, &m->render_max);
    stage_add(job->readback_s, &m->readback_sum, &m->readback_max);
}

/* The GL step of a pipelined frame is done: its encode goes to the CPU
 * lane, and the render thread may take the next state of the streams that
 * wait for this frame. */
static void render_step_done(srv_server *srv, srv_frame_job *job)
{
    srv_rig *rig = NULL;
    for (int i = 0; i < srv->ninflight; i++)
        if (srv->inflight[i].job_id == job->id) rig = srv->inflight[i].rig;
    srv_product *p = NULL;
    if (rig)
        for (p = rig->products; p; p = p->next)
            if (p->job_id == job->id && p->computing) break;
    /* No product left (the rig or the stream went away), or the queue is
     * stopping: nothing to encode for. */
    if (!p || !srv_jobs_lane_on(&srv->jobs, SRV_LANE_CPU)) {
        frame_complete(srv, job, 1);
        return;
    }
    p->rendered = 1;
    srv_job_init(&job->job, SRV_LANE_CPU, srv_frame_work, frame_done, frame_cancelled, srv);
    srv_jobs_submit(&srv->jobs, &job->job);
    for (srv_stream *st = rig->streams; st; st = st->rnext)
        if (st->waiting == p) maybe_prefetch(srv, st);
}

/* Both ends of a frame job: `cancelled` says whether the loop asked for it
 * to be skipped (then the result, if any, is dropped). */
static void frame_complete(srv_server *srv, srv_frame_job *job, int cancelled)
{
    srv_rig *rig = NULL;
    for (int i = 0; i < srv->ninflight; i++) {
        if (srv->inflight[i].job_id != job->id) continue;
        rig = srv->inflight[i].rig;
        srv_subject_release(srv->inflight[i].subj);
        srv->inflight[i] = srv->inflight[--srv->ninflight];
        break;
    }
    if (!cancelled && job->rc == 0) {
        srv->metrics.frames_computed++;
        srv_metrics_eval(&srv->metrics, job->seconds);
    }
    if (job->encoded && job->content == WIRE_CONTENT_RENDER) {
        srv->metrics.encode_count++;
        stage_add(job->encode_s, &srv->metrics.encode_sum, &srv->metrics.encode_max);
    }
    srv_product *p = NULL, **pp = NULL;
    if (rig)
        for (pp = &rig->products; *pp; pp = &(*pp)->next)
            if ((*pp)->job_id == job->id && (*pp)->computing) { p = *pp; break; }
    if (!p) { frame_job_free(job); return; }
    p->computing = 0;
    p->job = NULL;
    if (cancelled) {
        /* Cancelled while queued, yet someone asked again since: drop the
         * product and let the waiters start a fresh one. */
        product_drop(srv, rig, pp);
        for (srv_stream *st = rig->streams; st; st = st->rnext)
            if (st->waiting == p) { st->waiting = NULL; srv_stream_kick(srv, st); }
        frame_job_free(job);
        return;
    }
    if (job->rc == 0) {
        srv_frame *f = calloc(1, sizeof *f);
        if (f) {
            f->refs = 1; /* the product's */
            f->version = p->version;
            f->seq = p->seq;
            f->t_state = p->t_state;
            f->t_ready = job->t_ready;
            f->t_queued = job->t_queued;
            f->t_eval0 = job->t_eval0;
            f->t_eval1 = job->t_eval1;
            f->content = p->content;
            f->encoding = p->encoding;
            f->width = p->width;
            f->height = p->height;
            f->data = job->data;
            f->len = job->len;
            job->data = NULL;
            p->frame = f;
            rig->cache_bytes += f->len;
            srv->cache_bytes += f->len;
        }
    } else {
        srv->metrics.errors[WIRE_CODE_INTERNAL]++;
        srv_log("frame for subject %s failed: %s", rig->subj->s->name, job->err);
        if (job->code == WIRE_CODE_UNSUPPORTED && p->content == WIRE_CONTENT_RENDER && srv->has_renderer) {
            /* No GL here after all: later subscriptions are refused. */
            srv->has_renderer = 0;
            srv_log("renderer unavailable; content 3 is refused from now on");
        }
    }
    for (srv_stream *st = rig->streams; st; st = st->rnext) {
        if (st->waiting != p) continue;
        st->waiting = NULL;
        note_lead(st);
        if (p->frame) offer(srv, st, p->frame);
        take_prefetch(srv, st);
        srv_stream_kick(srv, st);
    }
    prune(srv, rig);
    frame_job_free(job);
}

static void frame_done(srv_job *j)
{
    srv_frame_job *job = (srv_frame_job *)j;
    srv_server *srv = job->job.ctx;
    if (job->rendered && !job->noted && job->rc == 0) { /* a failed render is counted as an error */
        job->noted = 1;
        note_render(&srv->metrics, job);
    }
    int cancelled = atomic_load(&j->cancel);
    if (job->rgb && !cancelled && job->rc == 0) {
        render_step_done(srv, job);
        return;
    }
    frame_complete(srv, job, cancelled);
}

/* Never ran: skipped after srv_job_cancel or at shutdown (cancelled), or
 * its lane could not start (a failure: no renderer here). */
static void frame_cancelled(srv_job *j, const char *why)
{
    srv_frame_job *job = (srv_frame_job *)j;
    int asked = atomic_load(&j->cancel);
    if (!asked) {
        job->rc = RIG_EUNSUPPORTED;
        job->code = WIRE_CODE_UNSUPPORTED;
        snprintf(job->err, sizeof job->err, "%s", why);
    }
    frame_complete(job->job.ctx, job, asked);
}
