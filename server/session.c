/* The requests of PROTOCOL.md, one handler each. Checks run in the order
 * the protocol fixes: role (FORBIDDEN), then existence of handle, stream,
 * subject or basis (NOT_FOUND), then values (INVALID_VALUE); limits last. */
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "session.h"

static const char *role_name(int r)
{
    return r == WIRE_ROLE_ADMIN ? "admin" : r == WIRE_ROLE_OPERATOR ? "operator" : "viewer";
}

static int needs_operator(int type)
{
    return type == WIRE_SET_STATE || type == WIRE_UPLOAD_NEUTRAL || type == WIRE_SET_CURVES || type == WIRE_CALIBRATE;
}

static void reply_ok(srv_conn *c, uint32_t id)
{
    wire_msg m = { .type = WIRE_OK, .id = id };
    srv_conn_send(c, &m);
}

static srv_handle *find_handle(srv_conn *c, uint32_t id)
{
    for (int i = 0; i < c->nhandles; i++)
        if (c->handles[i].id == id) return &c->handles[i];
    return NULL;
}

static int find_stream(srv_conn *c, uint32_t id)
{
    for (int i = 0; i < c->nstreams; i++)
        if (c->streams[i]->id == id) return i;
    return -1;
}

/* ------------------------------------------------------------------ */
/* Streams and handles of a connection                                 */

static void on_stream_closed(uv_handle_t *h) { free(h->data); }

static void remove_stream(srv_conn *c, int i)
{
    srv_stream *st = c->streams[i];
    srv_stream_detach(c->srv, st);
    st->conn = NULL;
    uv_timer_stop(&st->timer);
    uv_close((uv_handle_t *)&st->timer, on_stream_closed);
    c->streams[i] = c->streams[--c->nstreams];
}

void srv_stream_free_all(srv_conn *c)
{
    while (c->nstreams > 0) remove_stream(c, c->nstreams - 1);
    for (int i = 0; i < c->nhandles; i++) srv_rig_release(c->srv, c->handles[i].rig);
    c->nhandles = 0;
}

/* ------------------------------------------------------------------ */
/* HELLO                                                               */

static void on_hello(srv_conn *c, const wire_msg *m)
{
    srv_server *srv = c->srv;
    const wire_hello *h = &m->u.hello;
    if (memcmp(h->magic, WIRE_MAGIC, 4) != 0) {
        srv_conn_send_error(c, m->id, WIRE_CODE_VERSION, "bad magic: expected \"BLSH\"");
        srv_conn_close(c, 1, "bad magic");
        return;
    }
    if (h->major != WIRE_MAJOR) {
        srv_conn_send_error(c, m->id, WIRE_CODE_VERSION, "protocol major %u not supported (this server speaks %d)",
                            h->major, WIRE_MAJOR);
        srv_conn_close(c, 1, "version");
        return;
    }
    if (!wire_name_valid(h->client_name)) {
        srv_conn_send_error(c, m->id, WIRE_CODE_MALFORMED, "client_name must be 1-63 bytes of [A-Za-z0-9_.-]");
        srv_conn_close(c, 1, "bad client name");
        return;
    }
    char tokname[WIRE_NAME_MAX + 1] = "";
    int role;
    if (srv->have_tokens) {
        role = srv_tokens_lookup(&srv->tokens, (const uint8_t *)h->token.ptr, h->token.len, tokname, sizeof tokname);
    } else {
        /* No tokens file: loopback only (enforced at listen), any token is
         * an operator. */
        role = WIRE_ROLE_OPERATOR;
    }
    if (!role) {
        srv_conn_send_error(c, m->id, WIRE_CODE_AUTH, "unknown token");
        srv_conn_close(c, 1, "unknown token");
        return;
    }
    c->role = role;
    wire_str_copy(c->name, sizeof c->name, h->client_name);
    srv_conn_ready(c);
    srv_log("conn %llu: hello from %s as %s%s%s", (unsigned long long)c->id, c->name, role_name(role),
            tokname[0] ? ", token " : "", tokname);
    wire_msg w = { .type = WIRE_WELCOME, .id = m->id };
    w.u.welcome.major = WIRE_MAJOR;
    w.u.welcome.minor = WIRE_MINOR;
    w.u.welcome.server_name = wire_cstr(srv->name);
    w.u.welcome.role = (uint8_t)role;
    w.u.welcome.max_payload = srv->lim.max_payload;
    w.u.welcome.max_width = (uint16_t)(srv->lim.max_width > 65535 ? 65535 : srv->lim.max_width);
    w.u.welcome.max_height = (uint16_t)(srv->lim.max_height > 65535 ? 65535 : srv->lim.max_height);
    w.u.welcome.max_fps = (uint16_t)srv->lim.max_fps;
    srv_conn_send(c, &w);
}

/* ------------------------------------------------------------------ */
/* Requests                                                            */

static void on_list(srv_conn *c, const wire_msg *m)
{
    srv_server *srv = c->srv;
    int n = srv->reg.n > 65535 ? 65535 : srv->reg.n;
    wire_subject_info *items = calloc((size_t)(n > 0 ? n : 1), sizeof *items);
    if (!items) { srv_conn_send_error(c, m->id, WIRE_CODE_INTERNAL, "out of memory"); return; }
    for (int i = 0; i < n; i++) {
        const rig_subject *s = srv->reg.items[i]->s;
        items[i].name = wire_cstr(s->name);
        items[i].width = (uint16_t)s->width;
        items[i].height = (uint16_t)s->height;
        items[i].nb = (uint16_t)(s->nbases > WIRE_LIST_MAX ? WIRE_LIST_MAX : s->nbases);
        for (int b = 0; b < items[i].nb; b++) items[i].bases[b] = wire_cstr(s->basis_names[b]);
    }
    wire_msg r = { .type = WIRE_SUBJECTS, .id = m->id };
    r.u.subjects.n = (uint16_t)n;
    r.u.subjects.items = items;
    srv_conn_send(c, &r);
    free(items);
}

static void on_open(srv_conn *c, const wire_msg *m)
{
    srv_server *srv = c->srv;
    const wire_open *o = &m->u.open;
    int subj_ok = wire_name_valid(o->subject);
    srv_subject *subj = subj_ok ? srv_subject_find(&srv->reg, o->subject.ptr, o->subject.len) : NULL;
    char name[WIRE_NAME_MAX + 1], inst[WIRE_NAME_MAX + 1] = "";
    if (subj_ok && !subj) {
        wire_str_copy(name, sizeof name, o->subject);
        srv_conn_send_error(c, m->id, WIRE_CODE_NOT_FOUND, "no subject \"%s\"", name);
        return;
    }
    if (!subj_ok) {
        srv_conn_send_error(c, m->id, WIRE_CODE_INVALID_VALUE, "subject name must be 1-63 bytes of [A-Za-z0-9_.-]");
        return;
    }
    if (o->instance.len && !wire_name_valid(o->instance)) {
        srv_conn_send_error(c, m->id, WIRE_CODE_INVALID_VALUE, "instance name must be empty or 1-63 bytes of [A-Za-z0-9_.-]");
        return;
    }
    wire_str_copy(inst, sizeof inst, o->instance);
    if (c->nhandles >= srv->lim.max_handles) {
        srv_conn_send_error(c, m->id, WIRE_CODE_LIMIT, "%d handles open, the limit", srv->lim.max_handles);
        return;
    }
    if (SRV_ARRAY_RESERVE(c->handles, c->nhandles, c->caphandles, 4) < 0) {
        srv_conn_send_error(c, m->id, WIRE_CODE_INTERNAL, "out of memory");
        return;
    }
    srv_rig *rig = srv_rig_open(srv, subj, inst);
    if (!rig) { srv_conn_send_error(c, m->id, WIRE_CODE_INTERNAL, "out of memory"); return; }
    uint32_t hid = c->next_handle++;
    c->handles[c->nhandles++] = (srv_handle){ hid, rig };
    const rig_subject *s = subj->s;
    wire_msg r = { .type = WIRE_OPENED, .id = m->id };
    r.u.opened.handle = hid;
    r.u.opened.subject = wire_cstr(s->name);
    r.u.opened.width = (uint16_t)s->width;
    r.u.opened.height = (uint16_t)s->height;
    r.u.opened.nb = (uint16_t)(s->nbases > WIRE_LIST_MAX ? WIRE_LIST_MAX : s->nbases);
    for (int b = 0; b < r.u.opened.nb; b++) r.u.opened.bases[b] = wire_cstr(s->basis_names[b]);
    r.u.opened.has_holders = 1; /* extension */
    /* --bus: the holders on every replica (bus.c presence keys). */
    int holders = rig->refs + srv_bus_remote_holders(srv, rig);
    r.u.opened.holders = (uint16_t)(holders > 65535 ? 65535 : holders);
    srv_conn_send(c, &r);
}

static void on_close_handle(srv_conn *c, const wire_msg *m)
{
    uint32_t id = m->u.close.handle;
    srv_handle *h = find_handle(c, id);
    if (!h) { srv_conn_send_error(c, m->id, WIRE_CODE_NOT_FOUND, "no handle %u", id); return; }
    /* Its streams end first: no FRAME of them follows the OK. */
    for (int i = c->nstreams - 1; i >= 0; i--)
        if (c->streams[i]->handle == id) remove_stream(c, i);
    srv_rig_release(c->srv, h->rig);
    *h = c->handles[--c->nhandles];
    reply_ok(c, m->id);
}

static int bad_float(float v, float lo, float hi) { return !isfinite(v) || v < lo || v > hi; }

static void on_set_state(srv_conn *c, const wire_msg *m)
{
    const wire_set_state *s = &m->u.set_state;
    srv_handle *h = find_handle(c, s->handle);
    if (!h) { srv_conn_send_error(c, m->id, WIRE_CODE_NOT_FOUND, "no handle %u", s->handle); return; }
    const rig_subject *subj = h->rig->subj->s;
    int idx[WIRE_LIST_MAX];
    char name[RIG_NAME_MAX];
    for (int i = 0; i < s->n; i++) {
        idx[i] = -1;
        if (!wire_basis_valid(s->w[i].basis)) continue;
        wire_str_copy(name, sizeof name, s->w[i].basis);
        idx[i] = rig_subject_find_basis(subj, name);
        if (idx[i] < 0) {
            srv_conn_send_error(c, m->id, WIRE_CODE_NOT_FOUND, "subject \"%s\" has no basis \"%s\"", subj->name, name);
            return;
        }
    }
    float w[RIG_MAX_BASES] = { 0 };
    int seen[RIG_MAX_BASES] = { 0 };
    for (int i = 0; i < s->n; i++) {
        if (idx[i] < 0) {
            srv_conn_send_error(c, m->id, WIRE_CODE_INVALID_VALUE, "entry %d: basis names are 1-31 bytes of [a-z0-9_]", i);
            return;
        }
        if (seen[idx[i]]) {
            srv_conn_send_error(c, m->id, WIRE_CODE_INVALID_VALUE, "basis \"%s\" given twice", subj->basis_names[idx[i]]);
            return;
        }
        seen[idx[i]] = 1;
        if (bad_float(s->w[i].weight, 0.0f, 1.0f)) {
            srv_conn_send_error(c, m->id, WIRE_CODE_INVALID_VALUE, "weight of \"%s\" is %g, outside [0, 1]",
                                subj->basis_names[idx[i]], (double)s->w[i].weight);
            return;
        }
        w[idx[i]] = s->w[i].weight;
    }
    if (bad_float(s->global_scale, 0.0f, RIG_GLOBAL_SCALE_MAX)) {
        srv_conn_send_error(c, m->id, WIRE_CODE_INVALID_VALUE, "global_scale is %g, outside [0, %g]",
                            (double)s->global_scale, (double)RIG_GLOBAL_SCALE_MAX);
        return;
    }
    srv_rig_set(c->srv, h->rig, w, s->global_scale, s->seq);
    if (m->flags & WIRE_FLAG_ACK) reply_ok(c, m->id);
}

/* SET_CURVES (1.1): names first (NOT_FOUND), then values (INVALID_VALUE);
 * any refusal keeps the previous curves. */
static void on_set_curves(srv_conn *c, const wire_msg *m)
{
    const wire_set_curves *s = &m->u.set_curves;
    srv_handle *h = find_handle(c, s->handle);
    if (!h) { srv_conn_send_error(c, m->id, WIRE_CODE_NOT_FOUND, "no handle %u", s->handle); return; }
    int idx[WIRE_CURVES_MAX];
    char name[WIRE_CURVE_NAME_MAX + 1];
    for (int i = 0; i < s->n; i++) {
        idx[i] = wire_curve_index(s->c[i].name);
        if (idx[i] < 0) {
            if (wire_str_copy(name, sizeof name, s->c[i].name) < 0) snprintf(name, sizeof name, "(%u bytes)", s->c[i].name.len);
            srv_conn_send_error(c, m->id, WIRE_CODE_NOT_FOUND,
                                "no curve \"%s\" (the 61 Live Link Face names, eyeBlinkLeft ... rightEyeRoll)", name);
            return;
        }
    }
    float v[WIRE_NCURVES] = { 0 };
    int seen[WIRE_NCURVES] = { 0 };
    for (int i = 0; i < s->n; i++) {
        if (seen[idx[i]]) {
            srv_conn_send_error(c, m->id, WIRE_CODE_INVALID_VALUE, "curve \"%s\" given twice", wire_curve_names[idx[i]]);
            return;
        }
        seen[idx[i]] = 1;
        if (!wire_curve_value_valid(idx[i], s->c[i].value)) {
            srv_conn_send_error(c, m->id, WIRE_CODE_INVALID_VALUE, "curve \"%s\" is %g, outside %s",
                                wire_curve_names[idx[i]], (double)s->c[i].value,
                                idx[i] < WIRE_CURVE_SHAPES ? "[0, 1]" : "[-pi, pi]");
            return;
        }
        v[idx[i]] = s->c[i].value;
    }
    srv_rig_set_curves(c->srv, h->rig, v, s->n > 0, s->seq);
    if (m->flags & WIRE_FLAG_ACK) reply_ok(c, m->id);
}

/* CALIBRATE (Live Link neutral pose): livelink.c does the work; always
 * answered, OK or ERROR. */
static void on_calibrate(srv_conn *c, const wire_msg *m)
{
    srv_handle *h = find_handle(c, m->u.calibrate.handle);
    if (!h) { srv_conn_send_error(c, m->id, WIRE_CODE_NOT_FOUND, "no handle %u", m->u.calibrate.handle); return; }
    char why[300];
    int code = srv_livelink_calibrate(c->srv, h->rig, m->u.calibrate.action, m->u.calibrate.seconds, why, sizeof why);
    if (code) srv_conn_send_error(c, m->id, code, "%s", why);
    else reply_ok(c, m->id);
}

static void on_subscribe(srv_conn *c, const wire_msg *m)
{
    srv_server *srv = c->srv;
    const wire_subscribe *q = &m->u.subscribe;
    srv_handle *h = find_handle(c, q->handle);
    if (!h) { srv_conn_send_error(c, m->id, WIRE_CODE_NOT_FOUND, "no handle %u", q->handle); return; }
    const rig_subject *subj = h->rig->subj->s;
    /* 1.1: a state stream ignores encoding, size and quality. */
    int is_state = q->content == WIRE_CONTENT_STATE;
    if (!is_state && !wire_combo_supported(q->content, q->encoding)) {
        srv_conn_send_error(c, m->id, WIRE_CODE_UNSUPPORTED, "content %u with encoding %u is not supported",
                            q->content, q->encoding);
        return;
    }
    if (q->content == WIRE_CONTENT_RENDER && !srv->has_renderer) {
        srv_conn_send_error(c, m->id, WIRE_CODE_UNSUPPORTED, "renderer not built");
        return;
    }
    if (q->content == WIRE_CONTENT_ALBEDO && !subj->melanin) {
        srv_conn_send_error(c, m->id, WIRE_CODE_UNSUPPORTED, "subject \"%s\" has no melanin map, so no albedo",
                            subj->name);
        return;
    }
    int w = is_state ? 0 : q->width ? q->width : subj->width;
    int hgt = is_state ? 0 : q->height ? q->height : subj->height;
    if (w > srv->lim.max_width || hgt > srv->lim.max_height) {
        srv_conn_send_error(c, m->id, WIRE_CODE_LIMIT, "size %dx%d is over the limit %dx%d", w, hgt,
                            srv->lim.max_width, srv->lim.max_height);
        return;
    }
    if (!is_state && q->quality > 100) {
        srv_conn_send_error(c, m->id, WIRE_CODE_INVALID_VALUE, "quality %u is over 100", q->quality);
        return;
    }
    /* The camera extension (docs/PROTOCOL.md): the renderer's own ranges. */
    char cam_msg[200];
    if (q->has_camera && rig_camera_check(q->yaw_deg, q->pitch_deg, q->distance, cam_msg, sizeof cam_msg) < 0) {
        srv_conn_send_error(c, m->id, WIRE_CODE_INVALID_VALUE, "%s", cam_msg);
        return;
    }
    if (c->nstreams >= srv->lim.max_subscriptions) {
        srv_conn_send_error(c, m->id, WIRE_CODE_LIMIT, "%d subscriptions on this connection, the limit",
                            srv->lim.max_subscriptions);
        return;
    }
    if (SRV_ARRAY_RESERVE(c->streams, c->nstreams, c->capstreams, 4) < 0) {
        srv_conn_send_error(c, m->id, WIRE_CODE_INTERNAL, "out of memory");
        return;
    }
    srv_stream *st = calloc(1, sizeof *st);
    if (!st || srv_stream_timer_init(srv, st) < 0) {
        free(st);
        srv_conn_send_error(c, m->id, WIRE_CODE_INTERNAL, "out of memory");
        return;
    }
    st->id = c->next_stream++;
    st->handle = q->handle;
    st->conn = c;
    st->content = q->content;
    st->encoding = is_state ? 0 : q->encoding;
    /* Quality only matters to JPEG; fixing it elsewhere lets identical
     * requests that differ in an ignored field share one product. */
    st->quality = is_state ? 0 : q->encoding == WIRE_ENC_JPEG ? (q->quality ? q->quality : WIRE_DEFAULT_QUALITY) : 0;
    st->width = (uint16_t)w;
    st->height = (uint16_t)hgt;
    /* Only rendered frames look through a camera; keeping it zero for the
     * others lets them share products regardless of what was sent. */
    if (q->has_camera && q->content == WIRE_CONTENT_RENDER) {
        st->camera[0] = q->yaw_deg;
        st->camera[1] = q->pitch_deg;
        st->camera[2] = q->distance;
    }
    st->fps = (uint16_t)(q->max_fps == 0 || q->max_fps > srv->lim.max_fps ? srv->lim.max_fps : q->max_fps);
    st->interval_ns = 1000000000ull / st->fps;
    c->streams[c->nstreams++] = st;
    srv_stream_attach(st, h->rig);
    wire_msg r = { .type = WIRE_SUBSCRIBED, .id = m->id };
    r.u.subscribed = (wire_subscribed){ st->id, st->content, st->encoding, st->width, st->height, st->fps };
    srv_conn_send(c, &r);
    srv_stream_kick(srv, st);
}

static void on_unsubscribe(srv_conn *c, const wire_msg *m)
{
    int i = find_stream(c, m->u.unsubscribe.handle);
    if (i < 0) { srv_conn_send_error(c, m->id, WIRE_CODE_NOT_FOUND, "no stream %u", m->u.unsubscribe.handle); return; }
    remove_stream(c, i);
    reply_ok(c, m->id);
}

static void on_ping(srv_conn *c, const wire_msg *m)
{
    wire_msg r = { .type = WIRE_PONG, .id = m->id };
    r.u.pong.client_time = m->u.ping.client_time;
    r.u.pong.server_time = srv_now_ns();
    srv_conn_send(c, &r);
}

/* Returns 1 when a job was made that needs the read buffer. */
/* Job thread: the transfer (rig_transfer over the worker pool), then a
 * durable write of the new subject file. */
static void upload_work(srv_job *job, srv_worker *w)
{
    srv_upload_job *j = (srv_upload_job *)job;
    rig_map m = { 0 }, mel = { 0 };
    rig_error re;
    j->code = WIRE_CODE_INTERNAL;
    j->rc = rig_map_alloc(&m, j->width, j->height, &re);
    if (j->rc < 0) { snprintf(j->err, sizeof j->err, "%s", re.msg); goto done; }
    wire_get_f32s(m.data, j->raw, (size_t)j->width * (size_t)j->height);
    if (j->melanin_raw) {
        /* The character's own melanin replaces the source's, as `blush
         * transfer` does with a neutral file that has one; it is checked
         * as a map file's melanin channel would be. */
        j->rc = rig_map_alloc(&mel, j->width, j->height, &re);
        if (j->rc < 0) { snprintf(j->err, sizeof j->err, "%s", re.msg); goto done; }
        size_t n = (size_t)j->width * (size_t)j->height;
        wire_get_f32s(mel.data, j->melanin_raw, n);
        for (size_t i = 0; i < n; i++)
            if (!(mel.data[i] >= 0.0f && mel.data[i] <= RIG_MELANIN_MAX)) {
                j->rc = RIG_ERANGE;
                j->code = WIRE_CODE_INVALID_VALUE;
                snprintf(j->err, sizeof j->err, "melanin at (%zu, %zu) is %g; it must be in [0, %g]", i % (size_t)j->width,
                         i / (size_t)j->width, mel.data[i], RIG_MELANIN_MAX);
                goto done;
            }
    }
    /* A photo pasted in instead of an albedo in UV layout is stored (it
     * is a valid map), but the log says so (docs/CAPTURE.md). */
    j->unlike_skin = rig_neutral_unlike_skin(m.data, mel.data, (size_t)j->width * (size_t)j->height, &j->edge_share);
    /* The payload is not needed any more: give its memory back early. */
    free(j->buf);
    j->buf = NULL;
    j->raw = NULL;
    j->melanin_raw = NULL;
    j->rc = rig_transfer(j->subject, &m, 0, w->pool, &j->made, &re);
    if (j->rc < 0) {
        if (j->rc == RIG_ERANGE || j->rc == RIG_EINVAL) j->code = WIRE_CODE_INVALID_VALUE;
        snprintf(j->err, sizeof j->err, "%s", re.msg);
        goto done;
    }
    if (mel.data) {
        free(j->made->melanin);
        j->made->melanin = mel.data;
        mel.data = NULL;
    }
    snprintf(j->made->name, sizeof j->made->name, "%s", j->name);
    /* Temporary file, fsync, rename, fsync of the folder (rig_subject_write):
     * a crash leaves the old file or the complete new one. It writes to a
     * name starting with '.' (".NAME.exr.up.PID.ID", its own temporary
     * that plus ".tmp.*"), which no subject name can have, and only the
     * final rename gives the file its subject name: so the stale-temporary
     * sweep can tell ours from any subject, whatever it is called. */
    char up[sizeof j->path + 64];
    const char *slash = strrchr(j->path, '/');
    size_t dl = slash ? (size_t)(slash - j->path + 1) : 0;
    snprintf(up, sizeof up, "%.*s.%s.up.%ld.%llu", (int)dl, j->path, j->path + dl, (long)getpid(),
             (unsigned long long)j->id);
    j->rc = rig_subject_write(up, j->made, &re);
    if (j->rc == 0 && rename(up, j->path) != 0) {
        snprintf(re.msg, sizeof re.msg, "%.900s: cannot rename into place: %s", j->path, strerror(errno));
        unlink(up);
        j->rc = RIG_EIO;
    }
    if (j->rc == 0) {
        /* The rename is durable once the folder is synced. */
        char dir[sizeof j->path];
        snprintf(dir, sizeof dir, "%.*s", dl ? (int)dl : 1, dl ? j->path : ".");
        int dfd = open(dir, O_RDONLY | O_DIRECTORY);
        if (dfd >= 0) { fsync(dfd); close(dfd); }
    }
    if (j->rc < 0) {
        snprintf(j->err, sizeof j->err, "%s", re.msg);
        rig_subject_free(j->made);
        j->made = NULL;
    }
done:
    rig_map_free(&m);
    rig_map_free(&mel);
}

static void upload_done(srv_job *base);
static void upload_cancelled(srv_job *base, const char *why);

static int on_upload(srv_conn *c, const wire_msg *m)
{
    srv_server *srv = c->srv;
    const wire_upload *u = &m->u.upload;
    int src_ok = wire_name_valid(u->source_subject);
    srv_subject *src = src_ok ? srv_subject_find(&srv->reg, u->source_subject.ptr, u->source_subject.len) : NULL;
    if (src_ok && !src) {
        char n[WIRE_NAME_MAX + 1];
        wire_str_copy(n, sizeof n, u->source_subject);
        srv_conn_send_error(c, m->id, WIRE_CODE_NOT_FOUND, "no subject \"%s\"", n);
        return 0;
    }
    /* A leading '.' is refused: it marks the server's own temporaries in
     * the subjects folder (and "." and ".." are no names at all). */
    if (!src_ok || !wire_name_valid(u->new_subject) || u->new_subject.ptr[0] == '.') {
        srv_conn_send_error(c, m->id, WIRE_CODE_INVALID_VALUE,
                            "subject names must be 1-63 bytes of [A-Za-z0-9_.-], not starting with '.'");
        return 0;
    }
    if (u->width != src->s->width || u->height != src->s->height) {
        srv_conn_send_error(c, m->id, WIRE_CODE_INVALID_VALUE,
                            "map is %ux%u but subject \"%s\" is %dx%d (transfer needs one UV layout)",
                            u->width, u->height, src->s->name, src->s->width, src->s->height);
        return 0;
    }
    /* Extension: a client that sends the flags byte asks for replace
     * explicitly; without the byte (1.0 clients) an upload replaces. */
    if (u->has_flags && !(u->flags & WIRE_UPLOAD_REPLACE) &&
        srv_subject_find(&srv->reg, u->new_subject.ptr, u->new_subject.len)) {
        char n[WIRE_NAME_MAX + 1];
        wire_str_copy(n, sizeof n, u->new_subject);
        srv_conn_send_error(c, m->id, WIRE_CODE_INVALID_VALUE,
                            "subject \"%s\" exists; an upload replaces it only when asked to (replace flag)", n);
        return 0;
    }
    if (srv->uploads >= srv->lim.max_uploads) {
        srv_conn_send_error(c, m->id, WIRE_CODE_BUSY, "%d uploads in progress; retry later", srv->uploads);
        return 0;
    }
    if (SRV_ARRAY_RESERVE(srv->inflight, srv->ninflight, srv->capinflight, 16) < 0) {
        srv_conn_send_error(c, m->id, WIRE_CODE_INTERNAL, "out of memory");
        return 0;
    }
    srv_upload_job *j = calloc(1, sizeof *j);
    if (!j) { srv_conn_send_error(c, m->id, WIRE_CODE_INTERNAL, "out of memory"); return 0; }
    srv_job_init(&j->job, SRV_LANE_CPU, upload_work, upload_done, upload_cancelled, srv);
    j->id = ++srv->next_job_id;
    j->subject = src->s;
    j->raw = u->raw;
    j->melanin_raw = u->melanin_raw;
    j->width = u->width;
    j->height = u->height;
    j->conn_id = c->id;
    j->req_id = m->id;
    wire_str_copy(j->name, sizeof j->name, u->new_subject);
    snprintf(j->path, sizeof j->path, "%s/%s.exr", srv->cfg.subjects_dir, j->name);
    src->refs++;
    srv->inflight[srv->ninflight++] = (struct srv_inflight){ j->id, NULL, src };
    srv->uploads++;
    c->busy = 1;
    c->upload_job = j;
    srv_log("conn %llu: upload of \"%s\" from \"%s\" (%ux%u%s)", (unsigned long long)c->id, j->name,
            src->s->name, u->width, u->height, u->melanin_raw ? ", with melanin" : "");
    return 1;
}

void srv_upload_job_free(srv_upload_job *j)
{
    if (!j) return;
    free(j->buf);
    rig_subject_free(j->made);
    free(j);
}

/* The conn layer's answer to on_upload's claim: the read buffer holding
 * the pixels, and the job goes to the queue. */
void srv_session_take_buffer(srv_conn *c, uint8_t *buf)
{
    srv_upload_job *j = c->upload_job;
    c->upload_job = NULL;
    if (!j) { free(buf); return; }
    if (!buf) {
        srv_conn_send_error(c, j->req_id, WIRE_CODE_INTERNAL, "out of memory");
        srv_upload_job_free(j);
        c->busy = 0;
        return;
    }
    j->buf = buf;
    srv_jobs_submit(&c->srv->jobs, &j->job);
}

void srv_session_free(srv_conn *c)
{
    srv_upload_job_free(c->upload_job);
    c->upload_job = NULL;
    free(c->handles);
    free(c->streams);
}

srv_conn *srv_conn_find(srv_server *srv, uint64_t id)
{
    for (srv_conn *c = srv->conns; c; c = c->next)
        if (c->id == id) return c;
    return NULL;
}

/* Loop thread: store the subject, answer the connection if it is still
 * there, let it read again. */
static void upload_done(srv_job *base)
{
    srv_upload_job *job = (srv_upload_job *)base;
    srv_server *srv = job->job.ctx;
    srv->uploads--;
    for (int i = 0; i < srv->ninflight; i++) {
        if (srv->inflight[i].job_id != job->id) continue;
        srv_subject_release(srv->inflight[i].subj);
        srv->inflight[i] = srv->inflight[--srv->ninflight];
        break;
    }
    if (job->rc == 0 && job->made) {
        srv->metrics.uploads_ok++;
        srv_log("stored subject \"%s\" in %s", job->name, job->path);
        if (job->unlike_skin) {
            srv->metrics.uploads_unlike_skin++;
            srv_log("warning: the neutral of \"%s\" does not look like skin in UV layout: %.1f %% of its pixels "
                    "are on the skin model's edge (out of gamut), over %.0f %%; a photo that is not projected into "
                    "the face's UV layout renders pasted across the head (docs/CAPTURE.md)",
                    job->name, 100 * job->edge_share, 100 * RIG_UNLIKE_SKIN_SHARE);
        }
        srv_subject_add(&srv->reg, job->made);
        job->made = NULL;
        srv_bus_subject_changed(srv, job->name, SRV_BUSMSG_STORED); /* --bus: the other replicas load it */
    } else {
        srv->metrics.uploads_failed++;
        srv_log("upload of \"%s\" failed: %s", job->name, job->err);
    }
    srv_conn *c = srv_conn_find(srv, job->conn_id);
    if (c && !c->closed && c->state == SRV_CONN_READY) {
        if (job->rc == 0) reply_ok(c, job->req_id);
        else srv_conn_send_error(c, job->req_id, job->code ? job->code : WIRE_CODE_INTERNAL, "%s", job->err);
        c->busy = 0;
        srv_conn_resume(c);
    }
    srv_upload_job_free(job);
}

/* Only the queue stopping cancels an upload: it fails like any other. */
static void upload_cancelled(srv_job *base, const char *why)
{
    srv_upload_job *job = (srv_upload_job *)base;
    job->rc = RIG_EINVAL;
    snprintf(job->err, sizeof job->err, "%s", why);
    upload_done(base);
}

/* ------------------------------------------------------------------ */
/* Dispatch                                                            */

int srv_session_handle(srv_conn *c, const wire_msg *m, int rc)
{
    if (c->state == SRV_CONN_HANDSHAKE) {
        if (m->type != WIRE_HELLO) {
            srv_conn_send_error(c, m->id, WIRE_CODE_MALFORMED, "the first message must be HELLO, not type %u", m->type);
            srv_conn_close(c, 1, "no HELLO");
        } else if (rc < 0) {
            srv_conn_send_error(c, m->id, WIRE_CODE_MALFORMED, "HELLO does not parse: %s", wire_strerror(rc));
            srv_conn_close(c, 1, "malformed HELLO");
        } else {
            on_hello(c, m);
        }
        return 0;
    }
    if (rc == WIRE_ETYPE) {
        srv_conn_send_error(c, m->id, WIRE_CODE_UNSUPPORTED, "unknown message type %u", m->type);
        return 0;
    }
    if (m->type >= WIRE_WELCOME && m->type <= WIRE_STATE) {
        srv_conn_send_error(c, m->id, WIRE_CODE_UNSUPPORTED, "%s is a server-to-client message", wire_type_name(m->type));
        return 0;
    }
    if (m->type == WIRE_HELLO) {
        srv_conn_send_error(c, m->id, WIRE_CODE_UNSUPPORTED, "HELLO after WELCOME");
        return 0;
    }
    if (needs_operator(m->type) && c->role < WIRE_ROLE_OPERATOR) {
        srv_conn_send_error(c, m->id, WIRE_CODE_FORBIDDEN, "%s needs the operator role; this connection is a %s",
                            wire_type_name(m->type), role_name(c->role));
        return 0;
    }
    /* Existence before limits (PROTOCOL.md): the codec read the handle
     * before it stopped at the over-long list. */
    if (rc == WIRE_ELIMIT && m->type == WIRE_SET_STATE && !find_handle(c, m->u.set_state.handle)) {
        srv_conn_send_error(c, m->id, WIRE_CODE_NOT_FOUND, "no handle %u", m->u.set_state.handle);
        return 0;
    }
    if (rc == WIRE_ELIMIT) {
        srv_conn_send_error(c, m->id, WIRE_CODE_LIMIT, "%s lists more than %d entries", wire_type_name(m->type),
                            m->type == WIRE_SET_CURVES ? WIRE_CURVES_MAX : WIRE_LIST_MAX);
        return 0;
    }
    if (rc < 0) {
        srv_conn_send_error(c, m->id, WIRE_CODE_MALFORMED, "%s does not parse: %s", wire_type_name(m->type),
                            wire_strerror(rc));
        srv_conn_close(c, 1, "malformed message");
        return 0;
    }
    switch (m->type) {
    case WIRE_LIST: on_list(c, m); break;
    case WIRE_OPEN: on_open(c, m); break;
    case WIRE_CLOSE: on_close_handle(c, m); break;
    case WIRE_SET_STATE: on_set_state(c, m); break;
    case WIRE_SET_CURVES: on_set_curves(c, m); break;
    case WIRE_CALIBRATE: on_calibrate(c, m); break;
    case WIRE_SUBSCRIBE: on_subscribe(c, m); break;
    case WIRE_UNSUBSCRIBE: on_unsubscribe(c, m); break;
    case WIRE_PING: on_ping(c, m); break;
    case WIRE_UPLOAD_NEUTRAL: return on_upload(c, m);
    case WIRE_BYE: srv_conn_close(c, 1, "BYE"); break;
    default:
        srv_conn_send_error(c, m->id, WIRE_CODE_UNSUPPORTED, "unknown message type %u", m->type);
        break;
    }
    return 0;
}
