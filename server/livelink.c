/* The Live Link Face receiver (blushd --livelink, PROTOCOL.md 1.1).
 *
 * One UDP socket on the loop. Each datagram is one packet of Epic's Live
 * Link Face app (version 6, parsed by wire_ll_parse with every length
 * checked against the datagram); a good one becomes a SET_CURVES on the
 * shared instance named by --livelink-rig, which this receiver opens at
 * start and holds until the server stops. Several actors share the port:
 * each --livelink-rig NAME=SUBJECT/INSTANCE takes the packets whose
 * subject name (the app's "subject name" field) is NAME, and the one
 * without NAME= takes every other name. What is dropped, and why, is
 * counted in /metrics (blush_livelink_dropped_total{reason=...}):
 *
 *     datagram --source not allowed--> forbidden
 *        |-----cut by the buffer-----> partial
 *        |-----does not parse-------> truncated|version|name|count|value|trailing|rate
 *        |-----no rig for its name---> subject (and blush_livelink_unknown_subject_total by name)
 *        |-----older frame time------> reordered (per device)
 *        +--> applied (blush_livelink_applied_total)
 *
 * Nothing here blocks: a datagram is parsed and applied in its callback. */
#include <arpa/inet.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "llcurves.h"
#include "session.h"

/* A UDP payload is at most 65,507 bytes over IPv4 and 65,527 over IPv6
 * (no jumbograms here), so a 64 KiB buffer holds any datagram whole, and
 * a truncated read can only mean a larger jumbogram: counted as partial. */
#define LL_BUF 65536
/* Phones remembered for the reorder check; a stage has a handful. The
 * least recently heard is forgotten first. */
#define LL_DEVICES 16
/* A frame time more than this far behind the last one is a new take or a
 * restarted app (its clock jumped), not a late packet: it is applied and
 * becomes the new reference. Late UDP packets are milliseconds late. */
#define LL_RESTART_S 10.0
/* Allow-list entries: a few networks. */
#define LL_ALLOW_MAX 16
/* Packets kept per actor for a neutral calibration's window: 4 s of a
 * 60 Hz phone (WIRE_CALIBRATE_MAX_S); a faster sender's window is what
 * these hold. */
#define LL_HIST 256

typedef struct ll_hist {
    uint64_t t; /* ns, when it arrived */
    float v[WIRE_NCURVES];
} ll_hist;

typedef struct ll_net {
    int family; /* AF_INET, AF_INET6, or 0: any */
    uint8_t addr[16];
    int bits;
} ll_net;

typedef struct ll_device {
    char id[WIRE_LL_NAME_MAX + 1];
    size_t len;
    double last_t;   /* seconds, of the last applied packet */
    uint64_t heard;  /* ns */
} ll_device;

/* One --livelink-rig: packets named `name` (or, for the catch-all with
 * len 0, every name no other route takes) drive `rig`. */
typedef struct ll_route {
    char name[WIRE_LL_NAME_MAX + 1];
    size_t len;                 /* 0: the catch-all */
    srv_subject *subj;
    char inst[WIRE_NAME_MAX + 1];
    srv_rig *rig;
    uint32_t seq;               /* this rig's SET_CURVES sequence */
    float curves[WIRE_NCURVES]; /* the last curves given to the rig */
    /* The pipeline's state (llcurves.h): the last sane packet values, the
     * neutral pose (0s: none), and the recent sane packets it is taken from. */
    int has_raw;
    float raw[WIRE_NCURVES];
    float rest[WIRE_NCURVES];
    int calibrated;
    srv_filter filter;           /* --curve-filter, or this rig's @FILTER */
    srv_filter_state fstate;
    double last_t;               /* the packet clock of the last applied packet, s */
    ll_hist hist[LL_HIST];
    int nhist, hist_at;          /* count held, next slot */
} ll_route;

typedef struct srv_livelink {
    uv_udp_t udp;
    srv_server *srv;
    ll_route route[SRV_LL_RIGS];
    int nroute;
    int logged_other_unknown;   /* "other" unknown names: logged once */
    int logged_clamp;           /* the first clamped value: logged once */
    srv_curve_map map;          /* --curve-map, identity without one */
    ll_net allow[LL_ALLOW_MAX];
    int nallow;
    ll_device dev[LL_DEVICES];
    int ndev;
    uint32_t seq;
    int logged[SRV_LL_NREASONS];
    uint8_t buf[LL_BUF];
} srv_livelink;

/* "loopback", "any", or an IPv4/IPv6 address with an optional /bits. */
static int parse_net(const char *s, ll_net *out, ll_net *second)
{
    memset(out, 0, sizeof *out);
    if (second) memset(second, 0, sizeof *second);
    if (!strcmp(s, "any")) return 1;
    if (!strcmp(s, "loopback")) {
        out->family = AF_INET;
        out->addr[0] = 127;
        out->bits = 8;
        second->family = AF_INET6;
        second->addr[15] = 1;
        second->bits = 128;
        return 2;
    }
    char host[64];
    const char *slash = strchr(s, '/');
    size_t hl = slash ? (size_t)(slash - s) : strlen(s);
    if (hl == 0 || hl >= sizeof host) return -1;
    memcpy(host, s, hl);
    host[hl] = 0;
    if (inet_pton(AF_INET, host, out->addr) == 1) { out->family = AF_INET; out->bits = 32; }
    else if (inet_pton(AF_INET6, host, out->addr) == 1) { out->family = AF_INET6; out->bits = 128; }
    else return -1;
    if (slash) {
        char *end;
        long b = strtol(slash + 1, &end, 10);
        if (!slash[1] || *end || b < 0 || b > out->bits) return -1;
        out->bits = (int)b;
    }
    return 1;
}

static int net_has(const ll_net *n, int family, const uint8_t *a)
{
    if (n->family == 0) return 1;
    if (n->family != family) return 0;
    int full = n->bits / 8, rest = n->bits % 8;
    if (memcmp(n->addr, a, (size_t)full)) return 0;
    if (rest) {
        uint8_t mask = (uint8_t)(0xff << (8 - rest));
        if ((n->addr[full] & mask) != (a[full] & mask)) return 0;
    }
    return 1;
}

static int allowed(const srv_livelink *ll, const struct sockaddr *sa)
{
    uint8_t a[16];
    int family;
    if (sa->sa_family == AF_INET) {
        family = AF_INET;
        memcpy(a, &((const struct sockaddr_in *)sa)->sin_addr, 4);
    } else if (sa->sa_family == AF_INET6) {
        const struct in6_addr *x = &((const struct sockaddr_in6 *)sa)->sin6_addr;
        if (IN6_IS_ADDR_V4MAPPED(x)) { family = AF_INET; memcpy(a, x->s6_addr + 12, 4); }
        else { family = AF_INET6; memcpy(a, x->s6_addr, 16); }
    } else {
        return 0;
    }
    for (int i = 0; i < ll->nallow; i++)
        if (net_has(&ll->allow[i], family, a)) return 1;
    return 0;
}

/* The counts of the datagram's source address (counters.h
 * srv_ll_source): a table of the first SRV_LL_SOURCES sources, the rest
 * summed in the last slot. */
static srv_ll_source *source_of(srv_livelink *ll, const struct sockaddr *sa)
{
    srv_metrics *m = &ll->srv->metrics;
    char ip[48] = "?";
    if (sa->sa_family == AF_INET) {
        uv_ip4_name((const struct sockaddr_in *)sa, ip, sizeof ip);
    } else if (sa->sa_family == AF_INET6) {
        const struct sockaddr_in6 *a6 = (const struct sockaddr_in6 *)sa;
        if (IN6_IS_ADDR_V4MAPPED(&a6->sin6_addr)) inet_ntop(AF_INET, a6->sin6_addr.s6_addr + 12, ip, sizeof ip);
        else uv_ip6_name(a6, ip, sizeof ip);
    }
    for (int i = 0; i < m->ll_nsources; i++)
        if (!strcmp(m->ll_sources[i].addr, ip)) return &m->ll_sources[i];
    if (m->ll_nsources == SRV_LL_SOURCES) return &m->ll_sources[SRV_LL_SOURCES];
    srv_ll_source *s = &m->ll_sources[m->ll_nsources++];
    snprintf(s->addr, sizeof s->addr, "%s", ip);
    return s;
}

static void drop(srv_livelink *ll, srv_ll_source *src, int reason, const char *detail)
{
    ll->srv->metrics.ll_dropped[reason]++;
    src->dropped++;
    /* One log line per reason: a flood of bad datagrams must not flood
     * the log; /metrics has the counts. */
    if (!ll->logged[reason]) {
        ll->logged[reason] = 1;
        srv_log("livelink: dropped a datagram (%s: %s); further drops are only counted", srv_ll_reason_label(reason),
                detail);
    }
}

static ll_device *device_for(srv_livelink *ll, wire_str id, uint64_t now)
{
    for (int i = 0; i < ll->ndev; i++)
        if (ll->dev[i].len == id.len && !memcmp(ll->dev[i].id, id.ptr, id.len)) return &ll->dev[i];
    ll_device *d;
    if (ll->ndev < LL_DEVICES) {
        d = &ll->dev[ll->ndev++];
    } else {
        d = &ll->dev[0];
        for (int i = 1; i < LL_DEVICES; i++)
            if (ll->dev[i].heard < d->heard) d = &ll->dev[i];
    }
    memset(d, 0, sizeof *d);
    memcpy(d->id, id.ptr, id.len);
    d->len = id.len;
    d->last_t = -1e300;
    d->heard = now;
    return d;
}

/* The route for a packet's subject name: its own, else the catch-all,
 * else NULL. */
static ll_route *route_for(srv_livelink *ll, wire_str name)
{
    ll_route *any = NULL;
    for (int i = 0; i < ll->nroute; i++) {
        ll_route *r = &ll->route[i];
        if (!r->len) any = r;
        else if (r->len == name.len && !memcmp(r->name, name.ptr, name.len)) return r;
    }
    return any;
}

/* A name no route takes: counted by name (the first SRV_LL_SOURCES names,
 * the rest as "other", so spoofed names cannot grow /metrics without
 * bound) and logged the first time each is seen. The name is network
 * bytes: only [A-Za-z0-9_.-] reach the log and the metric label. */
static void unknown_subject(srv_livelink *ll, srv_ll_source *src, wire_str name)
{
    srv_metrics *m = &ll->srv->metrics;
    char clean[sizeof m->ll_unknown[0].name];
    size_t n = name.len < sizeof clean - 1 ? name.len : sizeof clean - 1;
    for (size_t i = 0; i < n; i++) {
        char ch = name.ptr[i];
        int ok = (ch >= 'a' && ch <= 'z') || (ch >= 'A' && ch <= 'Z') || (ch >= '0' && ch <= '9') || ch == '_' ||
                 ch == '.' || ch == '-';
        clean[i] = ok ? ch : '_';
    }
    clean[n] = 0;
    m->ll_dropped[SRV_LL_SUBJECT]++;
    src->dropped++;
    for (int i = 0; i < m->ll_nunknown; i++)
        if (!strcmp(m->ll_unknown[i].name, clean)) { m->ll_unknown[i].count++; return; }
    srv_ll_unknown *u;
    if (m->ll_nunknown < SRV_LL_SOURCES) {
        u = &m->ll_unknown[m->ll_nunknown++];
        snprintf(u->name, sizeof u->name, "%s", clean);
        srv_log("livelink: subject name \"%s\" (from %s) has no --livelink-rig NAME= and there is no catch-all: "
                "not applied; further packets of it are only counted",
                clean, src->addr);
    } else {
        u = &m->ll_unknown[SRV_LL_SOURCES];
        if (!ll->logged_other_unknown) {
            ll->logged_other_unknown = 1;
            srv_log("livelink: more than %d unknown subject names; the rest are counted as \"other\"",
                    SRV_LL_SOURCES);
        }
    }
    u->count++;
}

/* The route's last sane packet through calibration, the map and the
 * filter (dt_s: packet time since the previous one; 0 restarts the
 * filter), to its rig. */
static void route_apply(srv_livelink *ll, ll_route *r, double dt_s)
{
    float v[WIRE_NCURVES];
    /* The packet's frame time travels with its state (STATE 1.2). */
    if (r->last_t >= 0 && r->last_t < 1.8e10) {
        r->rig->has_pending_timecode = 1;
        r->rig->pending_timecode_ns = (uint64_t)llround(r->last_t * 1e9);
    }
    srv_curve_calibrate(r->rest, r->raw, v);
    srv_curve_map_apply(&ll->map, v, r->curves);
    srv_filter_step(&r->filter, &r->fstate, r->curves, WIRE_NCURVES, dt_s);
    srv_rig_set_curves(ll->srv, r->rig, r->curves, 1, ++r->seq);
}

int srv_livelink_calibrate(srv_server *srv, srv_rig *rig, int action, float seconds, char *why, size_t whylen)
{
    srv_livelink *ll = srv->livelink;
    const char *sn = rig->subj->s->name, *in = rig->instance[0] ? rig->instance : "(private)";
    int found = 0;
    for (int i = 0; ll && i < ll->nroute; i++) found += ll->route[i].rig == rig;
    if (!found) {
        snprintf(why, whylen, "%s/%s is not driven by Live Link (no --livelink-rig names it): nothing to calibrate", sn,
                 in);
        return WIRE_CODE_NOT_FOUND;
    }
    if (action != WIRE_CALIBRATE_CLEAR && action != WIRE_CALIBRATE_REST) {
        snprintf(why, whylen, "CALIBRATE action %d: expected 0 (clear) or 1 (rest pose)", action);
        return WIRE_CODE_INVALID_VALUE;
    }
    if (action == WIRE_CALIBRATE_REST && !(seconds > 0.0f && seconds <= WIRE_CALIBRATE_MAX_S)) {
        snprintf(why, whylen, "CALIBRATE seconds %g: expected more than 0, at most %g", (double)seconds,
                 (double)WIRE_CALIBRATE_MAX_S);
        return WIRE_CODE_INVALID_VALUE;
    }
    uint64_t now = srv_now_ns(), span = (uint64_t)((double)seconds * 1e9);
    /* Every actor on this rig (usually one): all checked before any is
     * changed, so a refusal changes nothing. */
    double sum[SRV_LL_RIGS][WIRE_NCURVES];
    int n[SRV_LL_RIGS] = { 0 };
    for (int i = 0; action == WIRE_CALIBRATE_REST && i < ll->nroute; i++) {
        const ll_route *r = &ll->route[i];
        if (r->rig != rig) continue;
        memset(sum[i], 0, sizeof sum[i]);
        for (int k = 0; k < r->nhist; k++) {
            const ll_hist *h = &r->hist[k];
            if (now - h->t > span) continue;
            for (int c = 0; c < WIRE_NCURVES; c++) sum[i][c] += h->v[c];
            n[i]++;
        }
        if (!n[i]) {
            snprintf(why, whylen, "%s/%s received no Live Link curves in the last %g s: calibration needs the actor's "
                     "tracked face (is the phone sending%s%s%s?)", sn, in, (double)seconds,
                     r->len ? " with subject name \"" : "", r->len ? r->name : "", r->len ? "\"" : "");
            return WIRE_CODE_INVALID_VALUE;
        }
    }
    for (int i = 0; i < ll->nroute; i++) {
        ll_route *r = &ll->route[i];
        if (r->rig != rig) continue;
        char top[200] = "";
        size_t tl = 0;
        for (int c = 0; c < WIRE_NCURVES; c++) {
            r->rest[c] = action == WIRE_CALIBRATE_REST && c < WIRE_CURVE_SHAPES ? (float)(sum[i][c] / n[i]) : 0.0f;
            if (r->rest[c] >= 0.05f && tl < sizeof top - 40)
                tl += (size_t)snprintf(top + tl, sizeof top - tl, " %s %.3f", wire_curve_names[c], (double)r->rest[c]);
        }
        r->calibrated = action == WIRE_CALIBRATE_REST;
        if (r->calibrated)
            srv_log("livelink: %s/%s calibrated from %d packets of the last %g s; rest above 0.05:%s", sn, in, n[i],
                    (double)seconds, tl ? top : " none");
        else
            srv_log("livelink: %s/%s calibration cleared", sn, in);
        if (r->has_raw) route_apply(ll, r, 0.0);
    }
    return 0;
}

static void on_alloc(uv_handle_t *h, size_t suggested, uv_buf_t *buf)
{
    (void)suggested;
    srv_livelink *ll = h->data;
    *buf = uv_buf_init((char *)ll->buf, sizeof ll->buf);
}

static void on_recv(uv_udp_t *u, ssize_t nread, const uv_buf_t *buf, const struct sockaddr *addr, unsigned flags)
{
    srv_livelink *ll = u->data;
    if (nread == 0 && !addr) return; /* nothing more to read this time */
    if (nread < 0) {
        srv_log("livelink: receive error: %s", uv_strerror((int)nread));
        return;
    }
    if (!addr) return;
    srv_ll_source *src = source_of(ll, addr);
    if (!allowed(ll, addr)) {
        char why[160];
        snprintf(why, sizeof why, "source %s not in --livelink-allow %s", src->addr,
                 ll->srv->cfg.livelink_allow ? ll->srv->cfg.livelink_allow : "loopback (the default)");
        drop(ll, src, SRV_LL_FORBIDDEN, why);
        return;
    }
    if (flags & UV_UDP_PARTIAL) { drop(ll, src, SRV_LL_PARTIAL, "datagram larger than 64 KiB"); return; }
    wire_ll_packet p;
    int rc = wire_ll_parse_raw((const uint8_t *)buf->base, (size_t)nread, &p);
    if (rc < 0) { drop(ll, src, -rc - 1, wire_ll_strerror(rc)); return; }
    ll_route *route = route_for(ll, p.subject);
    if (!route) { unknown_subject(ll, src, p.subject); return; }
    uint64_t now = srv_now_ns();
    /* The packet's own clock: frame number plus sub-frame at its rate. */
    double t = ((double)p.frame + (double)p.subframe) * (double)p.rate_den / (double)p.rate_num;
    ll_device *d = device_for(ll, p.device, now);
    if (t < d->last_t && d->last_t - t < LL_RESTART_S) {
        drop(ll, src, SRV_LL_REORDERED, "frame time older than the last applied one");
        return;
    }
    d->last_t = t;
    d->heard = now;
    ll->srv->metrics.ll_applied++;
    src->applied++;
    /* Never a raw value: out-of-range ones clamped, NaN/inf hold the last
     * (users have seen -9.8e5 in real packets); then calibration and map. */
    srv_curve_clamps cl = { 0, 0 };
    srv_curve_sanitize(p.curves, route->raw, route->raw, &cl);
    route->has_raw = 1;
    ll_hist *hh = &route->hist[route->hist_at];
    hh->t = now;
    memcpy(hh->v, route->raw, sizeof hh->v);
    route->hist_at = (route->hist_at + 1) % LL_HIST;
    if (route->nhist < LL_HIST) route->nhist++;
    ll->srv->metrics.ll_clamped_range += cl.range;
    ll->srv->metrics.ll_clamped_nonfinite += cl.nonfinite;
    if ((cl.range || cl.nonfinite) && !ll->logged_clamp) {
        ll->logged_clamp = 1;
        srv_log("livelink: %s sent %llu curve values out of range and %llu not finite: clamped (non-finite ones keep "
                "the last value); further ones are only counted (blush_livelink_clamped_total)",
                src->addr, cl.range, cl.nonfinite);
    }
    /* The filter steps on the phone's clock, not the network's: a burst of
     * late datagrams is not a burst of motion. */
    double dt_s = route->last_t > -1e299 ? t - route->last_t : 0.0;
    route->last_t = t;
    route_apply(ll, route, dt_s);
}

/* One --livelink-rig value, [NAME=]SUBJECT/INSTANCE, into *r. */
static int parse_route(srv_server *srv, const char *spec, ll_route *r, char *err, size_t errlen)
{
    memset(r, 0, sizeof *r);
    r->last_t = -1e300;
    char why[300];
    if (srv_filter_parse(srv->cfg.curve_filter, &r->filter, why, sizeof why) < 0) {
        snprintf(err, errlen, "%s", why);
        return SRV_EUSAGE;
    }
    /* [NAME=]SUBJECT/INSTANCE[@FILTER]: names cannot hold '@'. */
    char buf[WIRE_LL_NAME_MAX + 2 * WIRE_NAME_MAX + 64];
    const char *at = spec ? strchr(spec, '@') : NULL;
    if (at) {
        if (srv_filter_parse(at + 1, &r->filter, why, sizeof why) < 0) {
            snprintf(err, errlen, "--livelink-rig %s: %s", spec, why);
            return SRV_EUSAGE;
        }
        if ((size_t)(at - spec) >= sizeof buf) {
            snprintf(err, errlen, "--livelink-rig %.80s...: too long", spec);
            return SRV_EUSAGE;
        }
        memcpy(buf, spec, (size_t)(at - spec));
        buf[at - spec] = 0;
        spec = buf;
    }
    const char *eq = spec ? strchr(spec, '=') : NULL;
    const char *rig = eq ? eq + 1 : spec;
    if (eq) {
        size_t n = (size_t)(eq - spec);
        if (n == 0 || n > WIRE_LL_NAME_MAX) {
            snprintf(err, errlen, "--livelink-rig %s: NAME= must be 1-%d bytes (the packets' subject name)", spec,
                     WIRE_LL_NAME_MAX);
            return SRV_EUSAGE;
        }
        memcpy(r->name, spec, n);
        r->len = n;
    }
    const char *slash = rig ? strchr(rig, '/') : NULL;
    if (!slash || slash == rig || !slash[1]) {
        snprintf(err, errlen, "--livelink-rig SUBJECT/INSTANCE is required with --livelink, or NAME=SUBJECT/INSTANCE (got \"%s\")",
                 spec ? spec : "");
        return SRV_EUSAGE;
    }
    wire_str subj_name = { rig, (uint16_t)(slash - rig) };
    if (!wire_name_valid(subj_name) || !wire_name_valid(wire_cstr(slash + 1))) {
        snprintf(err, errlen, "--livelink-rig %s: subject and instance must be 1-63 bytes of [A-Za-z0-9_.-]", spec);
        return SRV_EUSAGE;
    }
    snprintf(r->inst, sizeof r->inst, "%s", slash + 1);
    r->subj = srv_subject_find(&srv->reg, subj_name.ptr, subj_name.len);
    if (!r->subj) {
        snprintf(err, errlen, "--livelink-rig %s: no subject \"%.*s\" in %s", spec, (int)subj_name.len,
                 subj_name.ptr, srv->cfg.subjects_dir);
        return SRV_EUSAGE;
    }
    return 0;
}

/* Everything about --livelink that can be wrong, checked without binding
 * anything: srv_livelink_check runs it before any listener starts, so a
 * refusal never follows a "listening on" line. Returns 0 with *nroute 0
 * when --livelink is not given. */
static int ll_options(srv_server *srv, ll_route *route, int *nroute, ll_net *allow, int *nallow,
                      int *any_interface, srv_curve_map *map, char *err, size_t errlen)
{
    const srv_config *cfg = &srv->cfg;
    *nroute = 0;
    *nallow = 0;
    if (!cfg->livelink) {
        if (cfg->nlivelink_rig || cfg->livelink_allow || cfg->curve_map || cfg->curve_filter) {
            snprintf(err, errlen, "--livelink-rig, --livelink-allow, --curve-map and --curve-filter need --livelink "
                     "HOST:PORT");
            return SRV_EUSAGE;
        }
        return 0;
    }
    srv_curve_map_identity(map);
    if (cfg->curve_map) {
        char why[512];
        if (srv_curve_map_load(cfg->curve_map, map, why, sizeof why) < 0) {
            snprintf(err, errlen, "--curve-map %s", why);
            return SRV_EUSAGE;
        }
    }
    struct sockaddr_storage ss;
    int loop;
    if (srv_parse_hostport(cfg->livelink, &ss, &loop) < 0) {
        snprintf(err, errlen, "--livelink %s: expected HOST:PORT (IPv4, [IPv6] or localhost)", cfg->livelink);
        return SRV_EUSAGE;
    }
    *any_interface = !loop;
    if (!cfg->nlivelink_rig) return parse_route(srv, NULL, &route[0], err, errlen);
    for (int i = 0; i < cfg->nlivelink_rig && i < SRV_LL_RIGS; i++) {
        int rc = parse_route(srv, cfg->livelink_rig[i], &route[i], err, errlen);
        if (rc < 0) return rc;
        for (int j = 0; j < i; j++)
            if (route[j].len == route[i].len && !memcmp(route[j].name, route[i].name, route[i].len)) {
                if (route[i].len)
                    snprintf(err, errlen, "--livelink-rig %s: the name \"%s\" is given twice", cfg->livelink_rig[i],
                             route[i].name);
                else
                    snprintf(err, errlen, "--livelink-rig %s and %s: only one rig may be the catch-all (without "
                             "NAME=)", cfg->livelink_rig[j], cfg->livelink_rig[i]);
                return SRV_EUSAGE;
            }
    }
    /* The allow list: loopback unless told otherwise. */
    char list[512];
    snprintf(list, sizeof list, "%s", cfg->livelink_allow ? cfg->livelink_allow : "loopback");
    for (char *p = list, *tok; (tok = strsep(&p, ",")) != NULL;) {
        ll_net x, y;
        int k = parse_net(tok, &x, &y);
        if (k < 0 || *nallow + k > LL_ALLOW_MAX) {
            snprintf(err, errlen, "--livelink-allow: \"%s\" is not loopback, any or ADDRESS[/BITS] (at most %d)", tok,
                     LL_ALLOW_MAX);
            return SRV_EUSAGE;
        }
        allow[(*nallow)++] = x;
        if (k == 2) allow[(*nallow)++] = y;
    }
    *nroute = cfg->nlivelink_rig;
    return 0;
}

int srv_livelink_check(srv_server *srv, char *err, size_t errlen)
{
    ll_route *route = calloc(SRV_LL_RIGS, sizeof *route);
    if (!route) { snprintf(err, errlen, "out of memory"); return SRV_EFAIL; }
    ll_net allow[LL_ALLOW_MAX];
    srv_curve_map map;
    int nroute, nallow, any = 0;
    int rc = ll_options(srv, route, &nroute, allow, &nallow, &any, &map, err, errlen);
    free(route);
    return rc;
}

int srv_livelink_start(srv_server *srv, char *err, size_t errlen)
{
    const srv_config *cfg = &srv->cfg;
    srv_livelink *ll = calloc(1, sizeof *ll);
    if (!ll) { snprintf(err, errlen, "out of memory"); return SRV_EFAIL; }
    int any_interface = 0;
    int orc = ll_options(srv, ll->route, &ll->nroute, ll->allow, &ll->nallow, &any_interface, &ll->map, err, errlen);
    if (orc < 0 || !ll->nroute) { free(ll); return orc; }
    struct sockaddr_storage ss;
    int loop;
    srv_parse_hostport(cfg->livelink, &ss, &loop);
    ll->srv = srv;
    int rc = uv_udp_init(srv->loop, &ll->udp);
    if (rc == 0) {
        ll->udp.data = ll;
        rc = uv_udp_bind(&ll->udp, (struct sockaddr *)&ss, 0);
        if (rc == 0) rc = uv_udp_recv_start(&ll->udp, on_alloc, on_recv);
        if (rc != 0) {
            snprintf(err, errlen, "--livelink %s: %s", cfg->livelink, uv_strerror(rc));
            ll->nroute = 0;            /* no rig opened yet */
            srv->livelink = ll; /* closed (and freed) by srv_livelink_close */
            return SRV_EFAIL;
        }
    } else {
        snprintf(err, errlen, "--livelink: %s", uv_strerror(rc));
        free(ll);
        return SRV_EFAIL;
    }
    srv->livelink = ll;
    for (int i = 0; i < ll->nroute; i++) {
        ll->route[i].rig = srv_rig_open(srv, ll->route[i].subj, ll->route[i].inst);
        if (!ll->route[i].rig) { snprintf(err, errlen, "out of memory"); return SRV_EFAIL; }
    }
    struct sockaddr_storage bound;
    int blen = sizeof bound, port = 0;
    if (uv_udp_getsockname(&ll->udp, (struct sockaddr *)&bound, &blen) == 0)
        port = ntohs(bound.ss_family == AF_INET6 ? ((struct sockaddr_in6 *)&bound)->sin6_port
                                                 : ((struct sockaddr_in *)&bound)->sin_port);
    if (cfg->livelink_port_file && (rc = srv_write_port_file(cfg->livelink_port_file, port, err, errlen)) < 0)
        return rc;
    for (int i = 0; i < ll->nroute; i++) {
        const ll_route *r = &ll->route[i];
        char fname[64];
        srv_filter_name(&r->filter, fname, sizeof fname);
        if (r->len)
            srv_log("livelink: Live Link Face on udp %s (port %d): subject name \"%s\" drives %s/%s (curve filter "
                    "%s); allowed: %s",
                    cfg->livelink, port, r->name, r->subj->s->name, r->inst, fname,
                    cfg->livelink_allow ? cfg->livelink_allow : "loopback");
        else
            srv_log("livelink: Live Link Face on udp %s (port %d) drives %s/%s%s (curve filter %s); allowed: %s",
                    cfg->livelink, port, r->subj->s->name, r->inst,
                    ll->nroute > 1 ? " (every other subject name)" : "", fname,
                    cfg->livelink_allow ? cfg->livelink_allow : "loopback");
    }
    if (cfg->curve_map) srv_log("livelink: --curve-map %s: %d curves remapped", cfg->curve_map, ll->map.rows);
    /* Listening on every interface while only loopback may send is almost
     * always a phone on the LAN that will be dropped without a trace on
     * its side: say so where the operator looks first, and how to fix it. */
    if (any_interface && !cfg->livelink_allow)
        srv_log("WARNING: --livelink %s receives on every interface, but only loopback sources are allowed (the "
                "default --livelink-allow): a phone on the network is DROPPED. Allow it, e.g. --livelink-allow "
                "192.168.1.0/24 (its network) or --livelink-allow any; drops are counted by source in "
                "blush_livelink_packets_total on --metrics",
                cfg->livelink);
    return 0;
}

void srv_livelink_set_curve_map(srv_server *srv, const srv_curve_map *map)
{
    if (srv->livelink) srv->livelink->map = *map;
}

static void on_udp_closed(uv_handle_t *h) { free(h->data); }

void srv_livelink_close(srv_server *srv)
{
    srv_livelink *ll = srv->livelink;
    if (!ll) return;
    srv->livelink = NULL;
    for (int i = 0; i < ll->nroute; i++)
        if (ll->route[i].rig) srv_rig_release(srv, ll->route[i].rig);
    ll->nroute = 0;
    uv_udp_recv_stop(&ll->udp);
    uv_close((uv_handle_t *)&ll->udp, on_udp_closed);
}
