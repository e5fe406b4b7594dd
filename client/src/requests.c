/* Requests: the queue of requests in flight on the current connection
 * (replies come in request order, matched by id), the one-shots that wait
 * for READY (LIST, PING, UPLOAD_NEUTRAL), and on_reply, which hands every
 * reply to the request it answers. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "client_internal.h"

void bc_req_free(bc_req *q)
{
    if (!q) return;
    free(q->upload);
    free(q);
}

void bc_fill_remote(blush_client_error *e, const wire_msg *m, const char *what)
{
    char text[WIRE_ERRMSG_MAX + 1];
    if (wire_str_copy(text, sizeof text, m->u.error.message) < 0) snprintf(text, sizeof text, "(unreadable)");
    blush_client_error_set(e, BLUSH_CLIENT_EREMOTE, "%s: %s (%s)", what, text,
                           blush_client_remote_name(m->u.error.code));
    e->remote = m->u.error.code;
}

bc_req *bc_req_push(blush_client *c, uint16_t type, uint32_t obj)
{
    bc_req *q = calloc(1, sizeof *q);
    if (!q) return NULL;
    q->id = ++c->next_id;
    if (q->id == 0) q->id = ++c->next_id;
    q->type = type;
    q->obj = obj;
    if (c->tail) c->tail->next = q;
    else c->head = q;
    c->tail = q;
    return q;
}

/* Removes and returns the request with this id (usually the head: replies
 * come in request order). */
static bc_req *req_take(blush_client *c, uint32_t id)
{
    bc_req *prev = NULL;
    for (bc_req *q = c->head; q; prev = q, q = q->next) {
        if (q->id != id) continue;
        if (prev) prev->next = q->next;
        else c->head = q->next;
        if (c->tail == q) c->tail = prev;
        q->next = NULL;
        return q;
    }
    return NULL;
}

/* Drops a request whose send failed. */
void bc_req_drop(blush_client *c, bc_req *q)
{
    bc_req *t = req_take(c, q->id);
    free(t);
}

int bc_send_handle_req(blush_client *c, uint16_t type, uint32_t server, uint32_t obj,
                           void (*cb)(void), void *user)
{
    bc_req *q = bc_req_push(c, type, obj);
    if (!q) return BLUSH_CLIENT_ENOMEM;
    q->cb = cb;
    q->user = user;
    wire_msg m = { .type = type, .id = q->id };
    m.u.close.handle = server; /* CLOSE and UNSUBSCRIBE share the layout */
    int rc = bc_send_msg(c, &m);
    if (rc < 0) bc_req_drop(c, q);
    return rc;
}

int bc_send_ping(blush_client *c, int internal, blush_client_pong_cb cb, void *user)
{
    bc_req *q = bc_req_push(c, WIRE_PING, 0);
    if (!q) return BLUSH_CLIENT_ENOMEM;
    q->internal = internal;
    q->cb = (void (*)(void))cb;
    q->user = user;
    q->t_send = blush_client_now();
    wire_msg m = { .type = WIRE_PING, .id = q->id };
    m.u.ping.client_time = q->t_send;
    int rc = bc_send_msg(c, &m);
    if (rc < 0) bc_req_drop(c, q);
    return rc;
}

int bc_send_list(blush_client *c, blush_client_list_cb cb, void *user)
{
    bc_req *q = bc_req_push(c, WIRE_LIST, 0);
    if (!q) return BLUSH_CLIENT_ENOMEM;
    q->cb = (void (*)(void))cb;
    q->user = user;
    wire_msg m = { .type = WIRE_LIST, .id = q->id };
    int rc = bc_send_msg(c, &m);
    if (rc < 0) bc_req_drop(c, q);
    return rc;
}

/* ext: the extension's flags byte goes out (blush_client_upload_ex). */
int bc_send_upload(blush_client *c, const blush_client_upload_params *p, int ext, blush_client_done_cb cb,
                       void *user)
{
    bc_req *q = bc_req_push(c, WIRE_UPLOAD_NEUTRAL, 0);
    if (!q) return BLUSH_CLIENT_ENOMEM;
    q->cb = (void (*)(void))cb;
    q->user = user;
    wire_msg m = { .type = WIRE_UPLOAD_NEUTRAL, .id = q->id };
    m.u.upload.new_subject = wire_cstr(p->new_subject);
    m.u.upload.source_subject = wire_cstr(p->source);
    m.u.upload.width = (uint16_t)p->width;
    m.u.upload.height = (uint16_t)p->height;
    m.u.upload.pixels = p->pixels;
    if (ext) {
        m.u.upload.has_flags = 1;
        m.u.upload.flags = (uint8_t)((p->replace ? WIRE_UPLOAD_REPLACE : 0) | (p->melanin ? WIRE_UPLOAD_MELANIN : 0));
        m.u.upload.melanin = p->melanin;
    }
    int rc = bc_send_msg(c, &m);
    if (rc < 0) bc_req_drop(c, q);
    return rc;
}

uint64_t blush_client_upload_payload_size(const char *new_subject, const char *source, int width, int height)
{
    if (!new_subject || !source || width < 1 || width > 65535 || height < 1 || height > 65535) return 0;
    /* str, str, u16 width, u16 height, width*height f32 (PROTOCOL.md). */
    return 2 + (uint64_t)strlen(new_subject) + 2 + (uint64_t)strlen(source) + 4 +
           (uint64_t)width * (uint64_t)height * 4;
}

uint64_t blush_client_upload_ex_payload_size(const blush_client_upload_params *p)
{
    uint64_t n = p ? blush_client_upload_payload_size(p->new_subject, p->source, p->width, p->height) : 0;
    if (!n) return 0;
    /* The flags byte, then the melanin map when there is one. */
    return n + 1 + (p->melanin ? (uint64_t)p->width * (uint64_t)p->height * 4 : 0);
}

static uint64_t upload_size(const blush_client_upload_params *p, int ext)
{
    return ext ? blush_client_upload_ex_payload_size(p)
               : blush_client_upload_payload_size(p->new_subject, p->source, p->width, p->height);
}

/* The message must fit the server's max_payload, or the server would
 * answer LIMIT and close the connection without reading it. */
int bc_upload_fits(blush_client *c, const blush_client_upload_params *p, int ext, blush_client_error *err)
{
    uint64_t n = upload_size(p, ext);
    if (n > c->welcome.max_payload)
        return blush_client_error_set(err, BLUSH_CLIENT_ERANGE,
                                      "upload %s: a %dx%d map%s makes a %llu-byte message, over the server's "
                                      "max_payload of %u bytes (blushd --max-payload raises it)",
                                      p->new_subject, p->width, p->height, p->melanin ? " with melanin" : "",
                                      (unsigned long long)n, (unsigned)c->welcome.max_payload);
    return 0;
}

void bc_upload_params_of(const bc_upload *u, blush_client_upload_params *p)
{
    size_t npx = (size_t)u->width * (size_t)u->height;
    *p = (blush_client_upload_params){ u->subject, u->source, u->width, u->height, u->pixels,
                                       u->has_melanin ? u->pixels + npx : NULL, u->replace };
}

/* ------------------------------------------------------------------ */
/* Completing requests                                                  */

void bc_complete_oneshot(blush_client *c, bc_req *q, int status, const blush_client_error *e)
{
    if (q->internal || !q->cb) return;
    switch (q->type) {
    case WIRE_LIST:
        ((blush_client_list_cb)q->cb)(c, status, e, NULL, 0, q->user);
        break;
    case WIRE_PING:
        ((blush_client_pong_cb)q->cb)(c, status, e, 0, 0, q->user);
        break;
    default:
        ((blush_client_done_cb)q->cb)(c, status, e, q->user);
        break;
    }
}

void bc_on_reply(blush_client *c, const wire_msg *m)
{
    bc_req *q = req_take(c, m->id);
    if (m->type == WIRE_ERROR && m->u.error.code < WIRE_ERROR_COUNT) c->stats.errors_by_code[m->u.error.code]++;
    if (!q) return; /* e.g. the refusal of a SET_STATE sent without ACK */
    blush_client_error e;
    int err = m->type == WIRE_ERROR;
    if (err) bc_fill_remote(&e, m, wire_type_name(q->type));
    switch (q->type) {
    case WIRE_OPEN:
        bc_on_opened(c, q, m);
        break;
    case WIRE_SUBSCRIBE:
        bc_on_subscribed(c, q, m);
        break;
    case WIRE_CLOSE: {
        bc_rig *r = bc_rig_get(c, q->obj);
        if (r) bc_rig_free(c, r);
        if (err) bc_complete_oneshot(c, q, e.code, &e);
        else bc_complete_oneshot(c, q, 0, NULL);
        break;
    }
    case WIRE_UNSUBSCRIBE: {
        bc_stream *s = bc_stream_get(c, q->obj);
        if (s) bc_stream_free(c, s);
        if (err) bc_complete_oneshot(c, q, e.code, &e);
        else bc_complete_oneshot(c, q, 0, NULL);
        break;
    }
    case WIRE_UPLOAD_NEUTRAL:
    case WIRE_CALIBRATE:
        if (err) bc_complete_oneshot(c, q, e.code, &e);
        else if (m->type == WIRE_OK) bc_complete_oneshot(c, q, 0, NULL);
        else bc_conn_fail(c, BLUSH_CLIENT_EPROTOCOL, "%s answered by %s", wire_type_name(q->type), wire_type_name(m->type));
        break;
    case WIRE_SET_STATE:
    case WIRE_SET_CURVES:
        if (err) bc_complete_oneshot(c, q, e.code, &e);
        else if (m->type == WIRE_OK) bc_complete_oneshot(c, q, 0, NULL);
        else bc_conn_fail(c, BLUSH_CLIENT_EPROTOCOL, "%s answered by %s", wire_type_name(q->type), wire_type_name(m->type));
        break;
    case WIRE_PING:
        if (m->type == WIRE_PONG) {
            uint64_t now = blush_client_now(), rtt;
            int64_t off;
            if (m->u.pong.client_time != q->t_send) {
                bc_conn_fail(c, BLUSH_CLIENT_EPROTOCOL, "PONG echoed another client_time");
                break;
            }
            bc_clock_sample(c, q->t_send, now, m->u.pong.server_time, &rtt, &off);
            if (!q->internal && q->cb) ((blush_client_pong_cb)q->cb)(c, 0, NULL, rtt, off, q->user);
        } else if (err) {
            bc_complete_oneshot(c, q, e.code, &e);
        } else {
            bc_conn_fail(c, BLUSH_CLIENT_EPROTOCOL, "PING answered by %s", wire_type_name(m->type));
        }
        break;
    case WIRE_LIST:
        if (m->type == WIRE_SUBJECTS) {
            int n = m->u.subjects.n;
            blush_client_subject *list = calloc(n ? (size_t)n : 1, sizeof *list);
            if (!list) {
                blush_client_error_set(&e, BLUSH_CLIENT_ENOMEM, "LIST: out of memory");
                bc_complete_oneshot(c, q, e.code, &e);
                break;
            }
            wire_subjects_iter it;
            wire_subject_info si;
            int k = 0;
            wire_subjects_iter_init(&it, &m->u.subjects);
            while (k < n && wire_subjects_next(&it, &si) == 1) {
                blush_client_subject *d = &list[k++];
                wire_str_copy(d->name, sizeof d->name, si.name);
                d->width = si.width;
                d->height = si.height;
                for (int j = 0; j < si.nb && j < BLUSH_CLIENT_MAX_BASES; j++)
                    if (wire_str_copy(d->bases[d->nbases], BLUSH_CLIENT_NAME_MAX, si.bases[j]) >= 0) d->nbases++;
            }
            if (q->cb) ((blush_client_list_cb)q->cb)(c, 0, NULL, list, k, q->user);
            free(list);
        } else if (err) {
            bc_complete_oneshot(c, q, e.code, &e);
        } else {
            bc_conn_fail(c, BLUSH_CLIENT_EPROTOCOL, "LIST answered by %s", wire_type_name(m->type));
        }
        break;
    default:
        break;
    }
    free(q);
}

static bc_req *defer_push(blush_client *c, uint16_t type, void (*cb)(void), void *user)
{
    bc_req *q = calloc(1, sizeof *q);
    if (!q) return NULL;
    q->type = type;
    q->cb = cb;
    q->user = user;
    if (c->dtail) c->dtail->next = q;
    else c->dhead = q;
    c->dtail = q;
    return q;
}

int blush_client_list(blush_client *c, blush_client_list_cb cb, void *user)
{
    int rc = bc_check_usable(c, NULL);
    if (rc < 0) return rc;
    if (c->state == ST_READY) return bc_send_list(c, cb, user);
    return defer_push(c, WIRE_LIST, (void (*)(void))cb, user) ? 0 : BLUSH_CLIENT_ENOMEM;
}

int blush_client_ping(blush_client *c, blush_client_pong_cb cb, void *user)
{
    int rc = bc_check_usable(c, NULL);
    if (rc < 0) return rc;
    if (c->state == ST_READY) return bc_send_ping(c, 0, cb, user);
    return defer_push(c, WIRE_PING, (void (*)(void))cb, user) ? 0 : BLUSH_CLIENT_ENOMEM;
}

static int upload_common(blush_client *c, const blush_client_upload_params *p, int ext, blush_client_done_cb cb,
                         void *user, blush_client_error *err)
{
    const char *new_subject = p->new_subject, *source = p->source;
    int width = p->width, height = p->height;
    const float *pixels = p->pixels;
    int rc = bc_check_usable(c, err);
    if (rc < 0) return rc;
    if (!new_subject || !wire_name_valid(wire_cstr(new_subject)))
        return blush_client_error_set(err, BLUSH_CLIENT_EINVAL, "upload: new subject name \"%s\" is not [A-Za-z0-9_.-]{1,63}",
                                      new_subject ? new_subject : "(null)");
    if (!source || !wire_name_valid(wire_cstr(source)))
        return blush_client_error_set(err, BLUSH_CLIENT_EINVAL, "upload: source subject name \"%s\" is not [A-Za-z0-9_.-]{1,63}",
                                      source ? source : "(null)");
    if (width < 1 || width > 65535 || height < 1 || height > 65535)
        return blush_client_error_set(err, BLUSH_CLIENT_ERANGE,
                                      "upload %s: map size %dx%d does not fit the protocol's u16 width and height",
                                      new_subject, width, height);
    if (!pixels) return blush_client_error_set(err, BLUSH_CLIENT_EINVAL, "upload %s: no pixels", new_subject);
    if (c->state == ST_READY) {
        if ((rc = bc_upload_fits(c, p, ext, err)) < 0) return rc;
        rc = bc_send_upload(c, p, ext, cb, user);
        if (rc < 0) return blush_client_error_set(err, rc, "upload %s: %s", new_subject, blush_client_strerror(rc));
        return 0;
    }
    size_t npx = (size_t)width * (size_t)height;
    size_t nmaps = p->melanin ? 2 : 1;
    bc_upload *u = malloc(sizeof *u + nmaps * npx * sizeof(float));
    if (!u) return blush_client_error_set(err, BLUSH_CLIENT_ENOMEM, "upload %s: out of memory for %zu pixels", new_subject, npx);
    snprintf(u->subject, sizeof u->subject, "%s", new_subject);
    snprintf(u->source, sizeof u->source, "%s", source);
    u->width = width;
    u->height = height;
    u->ext = ext;
    u->replace = p->replace;
    u->has_melanin = p->melanin != NULL;
    memcpy(u->pixels, pixels, npx * sizeof(float));
    if (p->melanin) memcpy(u->pixels + npx, p->melanin, npx * sizeof(float));
    bc_req *q = defer_push(c, WIRE_UPLOAD_NEUTRAL, (void (*)(void))cb, user);
    if (!q) {
        free(u);
        return blush_client_error_set(err, BLUSH_CLIENT_ENOMEM, "upload %s: out of memory", new_subject);
    }
    q->upload = u;
    return 0;
}

int blush_client_upload(blush_client *c, const char *new_subject, const char *source, int width, int height,
                        const float *pixels, blush_client_done_cb cb, void *user, blush_client_error *err)
{
    /* The 1.0 message: no flags byte, so the server replaces as it always did. */
    blush_client_upload_params p = { new_subject, source, width, height, pixels, NULL, 1 };
    return upload_common(c, &p, 0, cb, user, err);
}

int blush_client_upload_ex(blush_client *c, const blush_client_upload_params *p, blush_client_done_cb cb,
                           void *user, blush_client_error *err)
{
    if (!p) return blush_client_error_set(err, BLUSH_CLIENT_EINVAL, "upload: no parameters");
    return upload_common(c, p, 1, cb, user, err);
}
