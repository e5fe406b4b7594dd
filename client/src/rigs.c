/* Rigs: OPEN and CLOSE, and the state a rig keeps (SET_STATE,
 * SET_CURVES) so that a reconnect can send it again after the new OPENED;
 * CALIBRATE, which is not kept. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "client_internal.h"

bc_rig *bc_rig_get(blush_client *c, uint32_t id)
{
    if (id == 0 || id > c->nrigs) return NULL;
    return c->rigs[id - 1];
}

void bc_rig_free(blush_client *c, bc_rig *r)
{
    c->rigs[r->id - 1] = NULL;
    free(r);
}

int bc_send_open(blush_client *c, bc_rig *r)
{
    bc_req *q = bc_req_push(c, WIRE_OPEN, r->id);
    if (!q) return BLUSH_CLIENT_ENOMEM;
    wire_msg m = { .type = WIRE_OPEN, .id = q->id };
    m.u.open.subject = wire_cstr(r->subject);
    m.u.open.instance = wire_cstr(r->instance);
    int rc = bc_send_msg(c, &m);
    if (rc < 0) { bc_req_drop(c, q); return rc; }
    r->st = OBJ_SENT;
    return 0;
}

/* Sends m, a SET_STATE or SET_CURVES of r: with ACK and a request that
 * waits for the OK when cb is given, else under a fresh id that no reply
 * will name. */
static int send_kept(blush_client *c, bc_rig *r, wire_msg *m, blush_client_done_cb cb, void *user)
{
    bc_req *q = NULL;
    if (cb) {
        q = bc_req_push(c, m->type, r->id);
        if (!q) return BLUSH_CLIENT_ENOMEM;
        q->cb = (void (*)(void))cb;
        q->user = user;
        m->id = q->id;
        m->flags = WIRE_FLAG_ACK;
    } else {
        m->id = ++c->next_id;
    }
    int rc = bc_send_msg(c, m);
    if (rc < 0 && q) bc_req_drop(c, q);
    return rc;
}

static int send_state(blush_client *c, bc_rig *r, blush_client_done_cb cb, void *user)
{
    wire_msg m = { .type = WIRE_SET_STATE };
    m.u.set_state.handle = r->server;
    m.u.set_state.seq = r->seq;
    m.u.set_state.global_scale = r->last.global_scale;
    m.u.set_state.n = (uint16_t)r->last.n;
    for (int i = 0; i < r->last.n; i++) {
        m.u.set_state.w[i].basis = wire_cstr(r->last.names[i]);
        m.u.set_state.w[i].weight = r->last.weights[i];
    }
    int rc = send_kept(c, r, &m, cb, user);
    if (rc < 0) return rc;
    r->state_unsent = 0;
    c->stats.states_sent++;
    return 0;
}

static int send_curves(blush_client *c, bc_rig *r, blush_client_done_cb cb, void *user)
{
    wire_msg m = { .type = WIRE_SET_CURVES };
    m.u.set_curves.handle = r->server;
    m.u.set_curves.seq = r->seq;
    m.u.set_curves.n = (uint16_t)r->curves.n;
    for (int i = 0; i < r->curves.n; i++) {
        m.u.set_curves.c[i].name = wire_cstr(r->curves.names[i]);
        m.u.set_curves.c[i].value = r->curves.values[i];
    }
    int rc = send_kept(c, r, &m, cb, user);
    if (rc < 0) return rc;
    r->curves_unsent = 0;
    return 0;
}

void bc_on_opened(blush_client *c, bc_req *q, const wire_msg *m)
{
    bc_rig *r = bc_rig_get(c, q->obj);
    if (!r) return;
    if (m->type == WIRE_ERROR) {
        blush_client_error e;
        char what[160];
        snprintf(what, sizeof what, "open %s/%s", r->subject, r->instance);
        bc_fill_remote(&e, m, what);
        /* The rig and its streams die: the server will not have them. */
        for (uint32_t i = 0; i < c->nstreams && !c->stopping; i++) {
            bc_stream *s = c->streams[i];
            if (!s || s->rig != r->id) continue;
            int rep = s->reported;
            blush_client_sub_cb cb = s->cb;
            void *u = s->user;
            bc_stream_free(c, s);
            if (!rep && cb) cb(c, e.code, &e, i + 1, NULL, u);
        }
        if (c->stopping) return;
        if (r->closing) {
            blush_client_done_cb ccb = r->close_cb;
            void *cu = r->close_user;
            bc_rig_free(c, r);
            if (ccb) ccb(c, 0, NULL, cu);
            return;
        }
        if (!r->reported) {
            blush_client_open_cb cb = r->open_cb;
            void *u = r->open_user;
            uint32_t id = r->id;
            blush_client_done_cb scb = r->state_cb, ccb2 = r->curves_cb;
            void *su = r->state_user, *cu2 = r->curves_user;
            bc_rig_free(c, r);
            if (scb) scb(c, e.code, &e, su);
            if (!c->stopping && ccb2) ccb2(c, e.code, &e, cu2);
            if (!c->stopping && cb) cb(c, e.code, &e, id, NULL, u);
        } else {
            r->dead = 1;
            r->st = OBJ_NONE;
            bc_emit(c, BLUSH_CLIENT_EV_RESTORE_FAILED, &e);
        }
        return;
    }
    if (m->type != WIRE_OPENED) {
        bc_conn_fail(c, BLUSH_CLIENT_EPROTOCOL, "OPEN answered by %s", wire_type_name(m->type));
        return;
    }
    const wire_opened *o = &m->u.opened;
    r->server = o->handle;
    r->st = OBJ_LIVE;
    blush_client_rig_info *info = &r->info;
    memset(info, 0, sizeof *info);
    wire_str_copy(info->name, sizeof info->name, o->subject);
    info->width = o->width;
    info->height = o->height;
    for (int i = 0; i < o->nb && i < BLUSH_CLIENT_MAX_BASES; i++)
        if (wire_str_copy(info->bases[info->nbases], BLUSH_CLIENT_NAME_MAX, o->bases[i]) >= 0) info->nbases++;
    info->holders = o->has_holders ? o->holders : 0;
    if (r->closing) {
        bc_send_handle_req(c, WIRE_CLOSE, r->server, r->id, (void (*)(void))r->close_cb, r->close_user);
        r->close_cb = NULL;
        return;
    }
    if (r->has_state && r->state_unsent) {
        blush_client_done_cb cb = r->state_cb;
        void *u = r->state_user;
        r->state_cb = NULL;
        if (send_state(c, r, cb, u) < 0) return;
    }
    if (r->has_curves && r->curves_unsent) {
        blush_client_done_cb cb = r->curves_cb;
        void *u = r->curves_user;
        r->curves_cb = NULL;
        if (send_curves(c, r, cb, u) < 0) return;
    }
    for (uint32_t i = 0; i < c->nstreams; i++) {
        bc_stream *s = c->streams[i];
        if (s && s->rig == r->id && !s->dead && s->st == OBJ_NONE)
            if (bc_send_subscribe(c, s, r) < 0) return;
    }
    if (!r->reported) {
        r->reported = 1;
        if (r->open_cb) r->open_cb(c, 0, NULL, r->id, info, r->open_user);
    }
}

int blush_client_calibrate(blush_client *c, uint32_t id, int action, float seconds, blush_client_done_cb cb,
                           void *user)
{
    int rc = bc_check_usable(c, NULL);
    if (rc < 0) return rc;
    bc_rig *r = bc_rig_get(c, id);
    if (!r || r->closing || r->dead) return BLUSH_CLIENT_ENOTFOUND;
    if (action < 0 || action > 255 || !(seconds >= 0.0f && seconds <= 1e6f)) return BLUSH_CLIENT_EINVAL;
    /* Not kept for a reconnect: a pose taken later is another pose. */
    if (r->st != OBJ_LIVE || c->state != ST_READY) return BLUSH_CLIENT_ECLOSED;
    bc_req *q = bc_req_push(c, WIRE_CALIBRATE, r->id);
    if (!q) return BLUSH_CLIENT_ENOMEM;
    q->cb = (void (*)(void))cb;
    q->user = user;
    wire_msg m = { .type = WIRE_CALIBRATE, .id = q->id };
    m.u.calibrate.handle = r->server;
    m.u.calibrate.action = (uint8_t)action;
    m.u.calibrate.seconds = seconds;
    rc = bc_send_msg(c, &m);
    if (rc < 0) bc_req_drop(c, q);
    return rc < 0 ? rc : 0;
}

int blush_client_open(blush_client *c, const char *subject, const char *instance, blush_client_open_cb cb,
                      void *user, uint32_t *rig)
{
    if (rig) *rig = 0;
    int rc = bc_check_usable(c, NULL);
    if (rc < 0) return rc;
    if (!instance) instance = "";
    if (!subject || !wire_name_valid(wire_cstr(subject)) || (instance[0] && !wire_name_valid(wire_cstr(instance))))
        return BLUSH_CLIENT_EINVAL;
    if (bc_grow_ptrs((void ***)&c->rigs, &c->caprigs, c->nrigs + 1) < 0) return BLUSH_CLIENT_ENOMEM;
    bc_rig *r = calloc(1, sizeof *r);
    if (!r) return BLUSH_CLIENT_ENOMEM;
    r->id = c->nrigs + 1;
    snprintf(r->subject, sizeof r->subject, "%s", subject);
    snprintf(r->instance, sizeof r->instance, "%s", instance);
    r->open_cb = cb;
    r->open_user = user;
    blush_client_state_init(&r->last);
    c->rigs[c->nrigs++] = r;
    if (rig) *rig = r->id;
    if (c->state == ST_READY) bc_send_open(c, r);
    return (int)r->id;
}

int blush_client_close_rig(blush_client *c, uint32_t id, blush_client_done_cb cb, void *user)
{
    int rc = bc_check_usable(c, NULL);
    if (rc < 0) return rc;
    bc_rig *r = bc_rig_get(c, id);
    if (!r || r->closing) return BLUSH_CLIENT_ENOTFOUND;
    r->closing = 1;
    /* Its streams end with it: no frame of them is delivered from now on. */
    for (uint32_t i = 0; i < c->nstreams; i++) {
        bc_stream *s = c->streams[i];
        if (s && s->rig == id) {
            s->gone = 1;
            if (s->st != OBJ_SENT) bc_stream_free(c, s);
        }
    }
    if (r->state_cb) {
        blush_client_error e;
        blush_client_error_set(&e, BLUSH_CLIENT_ESUPERSEDED, "rig closed before its state was sent");
        blush_client_done_cb scb = r->state_cb;
        r->state_cb = NULL;
        scb(c, e.code, &e, r->state_user);
    }
    if (r->st == OBJ_LIVE) {
        rc = bc_send_handle_req(c, WIRE_CLOSE, r->server, r->id, (void (*)(void))cb, user);
        if (rc < 0) return rc;
    } else if (r->st == OBJ_SENT) {
        /* The OPEN is under way: its OPENED sends the CLOSE. */
        r->close_cb = cb;
        r->close_user = user;
    } else {
        bc_rig_free(c, r);
        if (cb) cb(c, 0, NULL, user);
    }
    return 0;
}

/* A kept value's ack that a newer value (or the rig's close) replaces
 * before it was sent: answered SUPERSEDED. Returns -1 when that callback
 * destroyed the client. */
static int supersede(blush_client *c, blush_client_done_cb *cb, void *user, const char *why)
{
    if (!*cb) return 0;
    blush_client_error e;
    blush_client_error_set(&e, BLUSH_CLIENT_ESUPERSEDED, "%s", why);
    blush_client_done_cb scb = *cb;
    *cb = NULL;
    scb(c, e.code, &e, user);
    return c->stopping ? -1 : 0;
}

typedef int (*send_fn)(blush_client *c, bc_rig *r, blush_client_done_cb cb, void *user);

/* A new kept value of r (state or curves, already stored): the next seq,
 * sent now when the rig is live, else kept with its ack (*kcb, *kuser)
 * for the restore. Returns the seq as the public calls do, or an error. */
static int send_or_keep(blush_client *c, bc_rig *r, send_fn send, blush_client_done_cb cb, void *user,
                        blush_client_done_cb *kcb, void **kuser)
{
    if (r->st == OBJ_LIVE && c->state == ST_READY) {
        int rc = send(c, r, cb, user);
        if (rc == 0) return (int)(r->seq & 0x7fffffff);
        if (rc != BLUSH_CLIENT_ECLOSED) return rc;
        /* A closed connection keeps the value (and its ack) for the restore. */
    }
    *kcb = cb;
    *kuser = user;
    return (int)(r->seq & 0x7fffffff);
}

static void next_seq(bc_rig *r)
{
    r->seq++;
    if (r->seq == 0) r->seq = 1; /* 0 is the initial state's seq */
}

int blush_client_set_state(blush_client *c, uint32_t id, const blush_client_state *st, blush_client_done_cb cb,
                           void *user)
{
    int rc = bc_check_usable(c, NULL);
    if (rc < 0) return rc;
    bc_rig *r = bc_rig_get(c, id);
    if (!r || r->closing || r->dead) return BLUSH_CLIENT_ENOTFOUND;
    if (!st || st->n < 0 || st->n > BLUSH_CLIENT_MAX_BASES) return BLUSH_CLIENT_EINVAL;
    if (supersede(c, &r->state_cb, r->state_user, "a newer state replaced it before it was sent") < 0)
        return BLUSH_CLIENT_ESTOPPED;
    next_seq(r);
    r->last = *st;
    r->has_state = 1;
    r->state_unsent = 1;
    return send_or_keep(c, r, send_state, cb, user, &r->state_cb, &r->state_user);
}

int blush_client_set_curves(blush_client *c, uint32_t id, const blush_client_curves *cv, blush_client_done_cb cb,
                            void *user)
{
    int rc = bc_check_usable(c, NULL);
    if (rc < 0) return rc;
    bc_rig *r = bc_rig_get(c, id);
    if (!r || r->closing || r->dead) return BLUSH_CLIENT_ENOTFOUND;
    if (!cv || cv->n < 0 || cv->n > BLUSH_CLIENT_MAX_CURVES) return BLUSH_CLIENT_EINVAL;
    if (supersede(c, &r->curves_cb, r->curves_user, "newer curves replaced them before they were sent") < 0)
        return BLUSH_CLIENT_ESTOPPED;
    next_seq(r);
    r->curves = *cv;
    r->has_curves = 1;
    r->curves_unsent = 1;
    return send_or_keep(c, r, send_curves, cb, user, &r->curves_cb, &r->curves_user);
}
