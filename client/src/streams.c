/* Streams: SUBSCRIBE and UNSUBSCRIBE (also while the SUBSCRIBE or the
 * rig's OPEN is under way), and the FRAME and STATE messages of a live
 * stream handed to the application. */
#include <stdlib.h>
#include <string.h>

#include "client_internal.h"

bc_stream *bc_stream_get(blush_client *c, uint32_t id)
{
    if (id == 0 || id > c->nstreams) return NULL;
    return c->streams[id - 1];
}

static bc_stream *stream_by_server(blush_client *c, uint32_t server)
{
    if (c->last_hit && c->last_hit->server == server && c->last_hit->st == OBJ_LIVE) return c->last_hit;
    for (uint32_t i = 0; i < c->nstreams; i++) {
        bc_stream *s = c->streams[i];
        if (s && s->server == server && s->st == OBJ_LIVE) {
            c->last_hit = s;
            return s;
        }
    }
    return NULL;
}

void bc_stream_free(blush_client *c, bc_stream *s)
{
    if (c->last_hit == s) c->last_hit = NULL;
    c->streams[s->id - 1] = NULL;
    free(s);
}

int bc_send_subscribe(blush_client *c, bc_stream *s, bc_rig *r)
{
    bc_req *q = bc_req_push(c, WIRE_SUBSCRIBE, s->id);
    if (!q) return BLUSH_CLIENT_ENOMEM;
    wire_msg m = { .type = WIRE_SUBSCRIBE, .id = q->id };
    m.u.subscribe.handle = r->server;
    m.u.subscribe.content = (uint8_t)s->params.content;
    m.u.subscribe.encoding = (uint8_t)s->params.encoding;
    m.u.subscribe.width = (uint16_t)s->params.width;
    m.u.subscribe.height = (uint16_t)s->params.height;
    m.u.subscribe.max_fps = (uint16_t)s->params.max_fps;
    m.u.subscribe.quality = (uint8_t)s->params.quality;
    m.u.subscribe.has_camera = s->params.has_camera;
    m.u.subscribe.yaw_deg = s->params.yaw_deg;
    m.u.subscribe.pitch_deg = s->params.pitch_deg;
    m.u.subscribe.distance = s->params.distance;
    int rc = bc_send_msg(c, &m);
    if (rc < 0) { bc_req_drop(c, q); return rc; }
    s->st = OBJ_SENT;
    return 0;
}

void bc_on_subscribed(blush_client *c, bc_req *q, const wire_msg *m)
{
    bc_stream *s = bc_stream_get(c, q->obj);
    if (!s) return;
    if (m->type == WIRE_ERROR) {
        blush_client_error e;
        bc_fill_remote(&e, m, "subscribe");
        if (!s->reported) {
            blush_client_sub_cb cb = s->cb;
            void *u = s->user;
            uint32_t id = s->id;
            blush_client_done_cb ucb = s->gone ? s->unsub_cb : NULL;
            void *uu = s->unsub_user;
            bc_stream_free(c, s);
            if (ucb) ucb(c, 0, NULL, uu);
            if (!c->stopping && cb) cb(c, e.code, &e, id, NULL, u);
        } else {
            s->dead = 1;
            s->st = OBJ_NONE;
            bc_emit(c, BLUSH_CLIENT_EV_RESTORE_FAILED, &e);
        }
        return;
    }
    if (m->type != WIRE_SUBSCRIBED) {
        bc_conn_fail(c, BLUSH_CLIENT_EPROTOCOL, "SUBSCRIBE answered by %s", wire_type_name(m->type));
        return;
    }
    s->server = m->u.subscribed.stream;
    s->st = OBJ_LIVE;
    s->in_force = s->params;
    s->in_force.content = m->u.subscribed.content;
    s->in_force.encoding = m->u.subscribed.encoding;
    s->in_force.width = m->u.subscribed.width;
    s->in_force.height = m->u.subscribed.height;
    s->in_force.max_fps = m->u.subscribed.max_fps;
    if (s->gone) {
        bc_rig *r = bc_rig_get(c, s->rig);
        if (r && !r->closing) {
            bc_send_handle_req(c, WIRE_UNSUBSCRIBE, s->server, s->id, (void (*)(void))s->unsub_cb, s->unsub_user);
            s->unsub_cb = NULL;
        } else {
            /* Its rig's CLOSE (already sent) ends it on the server. */
            blush_client_done_cb cb = s->unsub_cb;
            void *u = s->unsub_user;
            bc_stream_free(c, s);
            if (cb) cb(c, 0, NULL, u);
        }
        return;
    }
    if (!s->reported) {
        s->reported = 1;
        if (s->cb) s->cb(c, 0, NULL, s->id, &s->in_force, s->user);
    }
}

void bc_on_frame_msg(blush_client *c, const wire_msg *m)
{
    const wire_frame *fr = &m->u.frame;
    bc_stream *s = stream_by_server(c, fr->stream);
    /* A frame of a stream we unsubscribed (or never had) is ignored: the
     * server may have sent it before our UNSUBSCRIBE arrived. */
    if (!s || s->gone || s->dead) return;
    c->stats.frames++;
    c->stats.frame_bytes += fr->data_len;
    if (!c->cfg.on_frame) return;
    blush_client_frame f;
    f.stream = s->id;
    f.rig = s->rig;
    f.state_seq = fr->state_seq;
    f.t_state = fr->t_state;
    f.t_ready = fr->t_ready;
    f.t_recv = blush_client_now();
    f.clock_synced = c->synced;
    f.t_recv_server = (int64_t)f.t_recv + (c->synced ? c->best_offset : 0);
    f.content = fr->content;
    f.encoding = fr->encoding;
    f.width = fr->width;
    f.height = fr->height;
    f.data = c->cfg.discard_payload ? NULL : fr->data;
    f.size = fr->data_len;
    c->cfg.on_frame(c, &f, c->cfg.user);
}

void bc_on_state_msg(blush_client *c, const wire_msg *m)
{
    const wire_state_msg *sm = &m->u.state;
    bc_stream *s = stream_by_server(c, sm->stream);
    if (!s || s->gone || s->dead || !c->cfg.on_state) return;
    /* Large (two fixed arrays): one per client would do, but a callback may
     * re-enter; it lives on the heap for the call. */
    blush_client_state_msg *o = calloc(1, sizeof *o);
    if (!o) return;
    o->stream = s->id;
    o->rig = s->rig;
    o->state_seq = sm->state_seq;
    o->t_state = sm->t_state;
    o->t_recv = blush_client_now();
    o->t_recv_server = (int64_t)o->t_recv + (c->synced ? c->best_offset : 0);
    o->applied.global_scale = sm->global_scale;
    o->has_timecode = sm->has_timecode;
    o->timecode_ns = sm->timecode_ns;
    for (int i = 0; i < sm->n && o->applied.n < BLUSH_CLIENT_MAX_BASES; i++)
        if (wire_str_copy(o->applied.names[o->applied.n], BLUSH_CLIENT_NAME_MAX, sm->w[i].basis) >= 0)
            o->applied.weights[o->applied.n++] = sm->w[i].weight;
    for (int i = 0; i < sm->m && o->curves.n < BLUSH_CLIENT_MAX_CURVES; i++)
        if (wire_str_copy(o->curves.names[o->curves.n], BLUSH_CLIENT_NAME_MAX, sm->c[i].name) >= 0)
            o->curves.values[o->curves.n++] = sm->c[i].value;
    c->cfg.on_state(c, o, c->cfg.user);
    free(o);
}

int blush_client_subscribe(blush_client *c, uint32_t rig, const blush_client_sub_params *p, blush_client_sub_cb cb,
                           void *user, uint32_t *stream)
{
    if (stream) *stream = 0;
    int rc = bc_check_usable(c, NULL);
    if (rc < 0) return rc;
    bc_rig *r = bc_rig_get(c, rig);
    if (!r || r->closing || r->dead) return BLUSH_CLIENT_ENOTFOUND;
    if (!p || p->width < 0 || p->width > 65535 || p->height < 0 || p->height > 65535 || p->max_fps < 0 ||
        p->max_fps > 65535 || p->quality < 0 || p->quality > 255 || p->content < 0 || p->content > 255 ||
        p->encoding < 0 || p->encoding > 255)
        return BLUSH_CLIENT_EINVAL;
    if (bc_grow_ptrs((void ***)&c->streams, &c->capstreams, c->nstreams + 1) < 0) return BLUSH_CLIENT_ENOMEM;
    bc_stream *s = calloc(1, sizeof *s);
    if (!s) return BLUSH_CLIENT_ENOMEM;
    s->id = c->nstreams + 1;
    s->rig = rig;
    s->params = *p;
    s->cb = cb;
    s->user = user;
    c->streams[c->nstreams++] = s;
    if (stream) *stream = s->id;
    if (r->st == OBJ_LIVE && c->state == ST_READY) bc_send_subscribe(c, s, r);
    return (int)s->id;
}

int blush_client_unsubscribe(blush_client *c, uint32_t id, blush_client_done_cb cb, void *user)
{
    int rc = bc_check_usable(c, NULL);
    if (rc < 0) return rc;
    bc_stream *s = bc_stream_get(c, id);
    if (!s || s->gone) return BLUSH_CLIENT_ENOTFOUND;
    s->gone = 1;
    if (s->st == OBJ_LIVE) {
        return bc_send_handle_req(c, WIRE_UNSUBSCRIBE, s->server, s->id, (void (*)(void))cb, user);
    } else if (s->st == OBJ_SENT) {
        s->unsub_cb = cb;
        s->unsub_user = user;
    } else {
        bc_stream_free(c, s);
        if (cb) cb(c, 0, NULL, user);
    }
    return 0;
}
