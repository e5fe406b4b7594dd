/* Reconnect: backoff with jitter between attempts, what a lost
 * connection fails and forgets, the restore of rigs, states and streams
 * on the next READY, and stopping for good when retrying cannot help. */
#include <stdlib.h>

#include "client_internal.h"

static uint32_t rand_u32(blush_client *c)
{
    /* xorshift64*: jitter only needs to decorrelate clients. */
    c->rng ^= c->rng >> 12;
    c->rng ^= c->rng << 25;
    c->rng ^= c->rng >> 27;
    return (uint32_t)((c->rng * 2685821657736338717ull) >> 32);
}

/* Fails what a lost connection leaves behind, and forgets the server's
 * ids. Rigs and streams stay: the next READY restores them. */
void bc_reset_after_disconnect(blush_client *c, const blush_client_error *why)
{
    blush_client_error e;
    bc_req *q = c->head;
    c->head = c->tail = NULL;
    while (q) {
        bc_req *next = q->next;
        if (q->type == WIRE_CLOSE || q->type == WIRE_UNSUBSCRIBE) {
            /* The object died with the connection: what was asked is done. */
            if (q->type == WIRE_CLOSE) {
                bc_rig *r = bc_rig_get(c, q->obj);
                if (r) bc_rig_free(c, r);
            } else {
                bc_stream *s = bc_stream_get(c, q->obj);
                if (s) bc_stream_free(c, s);
            }
            bc_complete_oneshot(c, q, 0, NULL);
        } else if (q->type == WIRE_LIST || q->type == WIRE_PING || q->type == WIRE_SET_STATE ||
                   q->type == WIRE_UPLOAD_NEUTRAL || q->type == WIRE_CALIBRATE) {
            blush_client_error_set(&e, BLUSH_CLIENT_ECLOSED, "%s", why ? why->msg : "connection closed");
            bc_complete_oneshot(c, q, BLUSH_CLIENT_ECLOSED, &e);
        }
        free(q);
        if (c->stopping) {
            /* The callback destroyed the client; the rest needs no answer. */
            for (q = next; q; q = next) { next = q->next; free(q); }
            return;
        }
        q = next;
    }
    for (uint32_t i = 0; i < c->nrigs; i++) {
        bc_rig *r = c->rigs[i];
        if (!r) continue;
        r->server = 0;
        r->st = OBJ_NONE;
        if (r->has_state) r->state_unsent = 1;
        if (r->has_curves) r->curves_unsent = 1;
    }
    for (uint32_t i = 0; i < c->nstreams; i++) {
        bc_stream *s = c->streams[i];
        if (!s) continue;
        if (s->gone) {
            /* Unsubscribed while its SUBSCRIBE was under way: not restored. */
            blush_client_done_cb cb = s->unsub_cb;
            void *u = s->unsub_user;
            bc_stream_free(c, s);
            if (cb) cb(c, 0, NULL, u);
            if (c->stopping) return;
            continue;
        }
        s->server = 0;
        s->st = OBJ_NONE;
    }
    c->last_hit = NULL;
}

static void on_backoff(uv_timer_t *t) { bc_start_connect(t->data); }

void bc_schedule_retry(blush_client *c)
{
    uint64_t base = (uint64_t)c->cfg.backoff_ms, cap = (uint64_t)c->cfg.backoff_cap_ms;
    uint64_t d = base;
    for (int i = 0; i < c->attempts && d < cap; i++) d *= 2;
    if (d > cap) d = cap;
    /* Equal jitter: half fixed, half random, so a crowd of clients that
     * lost one server does not come back in lockstep. */
    d = d / 2 + (d / 2 + 1) * (rand_u32(c) % 1000) / 1000;
    if (c->attempts < 62) c->attempts++;
    c->state = ST_BACKOFF;
    uv_timer_stop(&c->timer);
    uv_timer_start(&c->timer, on_backoff, d, 0);
}

void bc_stop_for_good(blush_client *c, const blush_client_error *e)
{
    c->state = ST_STOPPED;
    uv_timer_stop(&c->timer);
    uv_timer_stop(&c->sync_timer);
    bc_conn_close(c);
    bc_reset_after_disconnect(c, e);
    if (c->stopping) return;
    /* Everything still waiting would wait forever: fail it. */
    blush_client_error se;
    blush_client_error_set(&se, BLUSH_CLIENT_ESTOPPED, "%s", e ? e->msg : "client stopped");
    bc_req *q = c->dhead;
    c->dhead = c->dtail = NULL;
    while (q) {
        bc_req *next = q->next;
        if (!c->stopping) bc_complete_oneshot(c, q, BLUSH_CLIENT_ESTOPPED, &se);
        bc_req_free(q);
        q = next;
    }
    for (uint32_t i = 0; i < c->nrigs && !c->stopping; i++) {
        bc_rig *r = c->rigs[i];
        if (!r) continue;
        if (!r->reported && r->open_cb) {
            r->reported = 1;
            r->open_cb(c, BLUSH_CLIENT_ESTOPPED, &se, r->id, NULL, r->open_user);
        }
    }
    for (uint32_t i = 0; i < c->nstreams && !c->stopping; i++) {
        bc_stream *s = c->streams[i];
        if (!s) continue;
        if (!s->reported && s->cb) {
            s->reported = 1;
            s->cb(c, BLUSH_CLIENT_ESTOPPED, &se, s->id, NULL, s->user);
        }
    }
    if (!c->stopping) bc_emit(c, BLUSH_CLIENT_EV_STOPPED, e);
}

void bc_on_ready(blush_client *c)
{
    uv_timer_stop(&c->timer);
    c->state = ST_READY;
    c->ready_at = blush_client_now();
    if (c->ever_ready) c->stats.reconnects++;
    c->ever_ready = 1;
    bc_req *q = c->dhead;
    c->dhead = c->dtail = NULL;
    while (q) {
        bc_req *next = q->next;
        if (q->type == WIRE_LIST) bc_send_list(c, (blush_client_list_cb)q->cb, q->user);
        else if (q->type == WIRE_PING) bc_send_ping(c, 0, (blush_client_pong_cb)q->cb, q->user);
        else if (q->type == WIRE_UPLOAD_NEUTRAL) {
            bc_upload *u = q->upload;
            blush_client_error e;
            blush_client_upload_params p;
            bc_upload_params_of(u, &p);
            if (bc_upload_fits(c, &p, u->ext, &e) < 0) bc_complete_oneshot(c, q, e.code, &e);
            else bc_send_upload(c, &p, u->ext, (blush_client_done_cb)q->cb, q->user);
        }
        bc_req_free(q);
        q = next;
        if (c->stopping) {
            /* A callback destroyed the client: the rest needs no answer. */
            while (q) { next = q->next; bc_req_free(q); q = next; }
            return;
        }
    }
    /* Restore: every rig is re-opened; its state and streams follow its
     * OPENED (they need the new server handle). */
    for (uint32_t i = 0; i < c->nrigs; i++) {
        bc_rig *r = c->rigs[i];
        if (!r || r->dead) continue;
        if (r->closing) {
            /* Closed while disconnected: nothing to restore. */
            blush_client_done_cb cb = r->close_cb;
            void *u = r->close_user;
            bc_rig_free(c, r);
            if (cb) cb(c, 0, NULL, u);
            if (c->stopping) return;
            continue;
        }
        if (bc_send_open(c, r) < 0) return;
    }
    if (c->cfg.sync_ms >= 0) {
        for (int i = 0; i < SYNC_BURST; i++) bc_send_ping(c, 1, NULL, NULL);
        uv_timer_start(&c->sync_timer, bc_on_sync_timer, (uint64_t)c->cfg.sync_ms, (uint64_t)c->cfg.sync_ms);
    }
    bc_emit(c, BLUSH_CLIENT_EV_READY, NULL);
}
