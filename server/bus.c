/* --bus: shared instances across replicas on NATS JetStream (bus.h).
 *
 * Order. The state bucket's revision is the one order of the stage. A
 * replica applies its own operator's state at once (its viewers do not
 * wait for the bus) and puts it in the bucket; the put's echo on the watch
 * only records the revision. A foreign state is applied when its revision
 * is newer than the rig's, unless one of our own puts is still on its way:
 * the watch delivers in revision order, so anything that arrives before
 * our echo is older than our put and would be overwritten by it (counted
 * as stale). So each replica applies states in increasing revision, and
 * all end on the bucket's last one. The seq a viewer sees is the one the
 * state was made with, carried in the message, so it is the same on every
 * replica.
 *
 * Faults. While the connection is down, local states are applied and
 * marked dirty; when the stage is joined again (connected, buckets made
 * or found, watchers restarted), each dirty instance is put again: the put
 * that lands last has the newest revision and wins everywhere. */
#include <errno.h>
#include <inttypes.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include <nats/nats.h>

#include "bus.h"

/* Presence keys are refreshed this often and expire this long after
 * their last refresh (the bucket's max age), so a replica killed with -9
 * stops counting as a holder within the expiry. */
#define PRESENCE_REFRESH_MS 2000
#define PRESENCE_TTL_MS 6000
/* The buckets' consumers send a heartbeat every second when idle: two
 * missed, and the consumer is taken for gone (it lived on a NATS node that
 * left the cluster) and made afresh. */
#define WATCH_HEARTBEAT_MS 1000
/* How long a JetStream request may wait (a put's acknowledgement). */
#define JS_WAIT_MS 1000
#define MIRROR_MAX 4096   /* state keys mirrored; more are dropped (logged) */
#define URLS_MAX 8
/* A name escaped (each dot three bytes), and the longest key: presence,
 * "pr." subject "." instance "." replica id. */
#define ESC_MAX (3 * SRV_BUS_ORIGIN_MAX + 1)
#define NAME_ESC (3 * WIRE_NAME_MAX + 1)
#define PREFIX_MAX (3 + 2 * (3 * WIRE_NAME_MAX + 1) + 8)
#define KEY_MAX (PREFIX_MAX + ESC_MAX)

enum { B_STATE, B_PRESENCE, B_N };
enum { OUT_PUT, OUT_DELETE };
enum {
    IN_ENTRY, IN_INITIAL_DONE, IN_WATCH_RESET, IN_PUT_DONE, IN_CONNECTED, IN_DISCONNECTED, IN_READY, IN_CLOSED,
    IN_DRAINED, IN_CONNECTED_FIRST, IN_CONNECT_FAILED, IN_WATCH_LOST,
};
enum { DROP_STALE, DROP_MALFORMED, DROP_FOREIGN, DROP_N };
static const char *const drop_names[DROP_N] = { "stale", "malformed", "foreign" };

typedef struct out_item {
    struct out_item *next;
    int op, bucket;
    char key[KEY_MAX];
    uint64_t pub;  /* states: the pub number (the loop waits for its echo) */
    size_t len;
    uint8_t data[];
} out_item;

typedef struct in_item {
    struct in_item *next;
    int type, bucket, op, ok, epoch;
    char key[KEY_MAX];
    uint64_t rev, pub;
    int64_t created;  /* ns since the epoch, the server's clock */
    size_t len;
    uint8_t data[];
} in_item;

typedef struct mirror_entry {
    char key[KEY_MAX];
    uint64_t rev;
    int64_t created;
    srv_busmsg msg;
    uint64_t orphan_since; /* ns (loop clock): no holder anywhere since then */
    int ending;            /* its delete is queued */
} mirror_entry;

typedef struct presence_entry {
    char key[KEY_MAX];
    int count;
    int64_t created;
} presence_entry;

typedef struct watch_arg {
    struct srv_bus *bus;
    int which;
    /* Its subscription's, read on the delivery thread: the epoch it was
     * made in and whether its current values are all in. */
    int epoch, initial_posted;
    char prefix[100];
    /* The subscription in use (under the bus's mu): libnats names it when
     * its heartbeats stop. */
    natsSubscription *sub;
} watch_arg;

typedef struct srv_bus {
    srv_server *srv;
    char id[SRV_BUS_ORIGIN_MAX + 1];
    char bucket[B_N][80];
    char kv_prefix[100];  /* "$KV.<state bucket>.": the subject of a key */
    char urls[URLS_MAX][256];
    int nurls, next_url;
    int grace_s, replicas;
    natsOptions *opts;
    /* Shared with the threads, under mu. */
    uv_mutex_t mu;
    uv_cond_t cond;
    natsConnection *nc;
    jsCtx *js;
    kvStore *kv[B_N];
    int connected, setup_needed, ready_threads, stop, epoch, closing;
    int draining;       /* shutdown: the queue is worked off, then IN_DRAINED */
    unsigned connect_failures; /* the bus thread's, for its log lines */
    out_item *out_head, *out_tail;
    in_item *in_head, *in_tail;
    uv_thread_t bus_thread, watch_thread[B_N];
    watch_arg watch_args[B_N];
    int threads_on;
    /* Loop thread only. */
    uv_async_t inbox;
    uv_timer_t tick;
    int handles_open, tick_on, drain_started;
    int up;             /* connected, as the loop last heard */
    int joined;         /* buckets there and the state watch's initial values read */
    int initial_done[B_N];
    int watch_epoch[B_N]; /* the epoch of each bucket's current subscription */
    int epochs_seen;    /* watcher restarts of the state bucket */
    uint64_t pub;       /* our publish counter */
    int rescanning, rescan_again; /* a removal elsewhere: the folder read again */
    uint64_t last_presence, started;
    mirror_entry *mirror;
    int nmirror, capmirror;
    presence_entry *presence;
    int npresence, cappresence;
    /* Subjects announced: key and the revision last acted on. */
    struct seen_subject { char key[KEY_MAX]; uint64_t rev; } *seen;
    int nseen, capseen;
    /* /metrics */
    uint64_t published, publish_failed, applied, own_echoes, republished, dropped[DROP_N];
    uint64_t subjects_loaded, instances_ended, reconnects, watch_lost;
    double lag_sum, lag_last, lag_max;
    uint64_t lag_count;
} srv_bus;

/* ------------------------------------------------------------------ */
/* Keys                                                                */

/* Bucket keys are dot-separated tokens of [-/_=.A-Za-z0-9]: a name's own
 * dots become "=2E" so every name is exactly one token. */
static void esc(char *out, size_t cap, const char *s)
{
    size_t n = 0;
    for (; *s && n + 4 < cap; s++) {
        if (*s == '.') { memcpy(out + n, "=2E", 3); n += 3; }
        else out[n++] = *s;
    }
    out[n] = 0;
}

static void state_key(char *out, size_t cap, const char *subject, const char *instance)
{
    char a[NAME_ESC], b[NAME_ESC];
    esc(a, sizeof a, subject);
    esc(b, sizeof b, instance);
    snprintf(out, cap, "st.%s.%s", a, b);
}

static void presence_prefix(char *out, size_t cap, const char *subject, const char *instance)
{
    char a[NAME_ESC], b[NAME_ESC];
    esc(a, sizeof a, subject);
    esc(b, sizeof b, instance);
    snprintf(out, cap, "pr.%s.%s.", a, b);
}

static void presence_key(const srv_bus *b, char *out, size_t cap, const srv_rig *rig)
{
    char p[PREFIX_MAX], id[ESC_MAX];
    presence_prefix(p, sizeof p, rig->subj->s->name, rig->instance);
    esc(id, sizeof id, b->id);
    snprintf(out, cap, "%s%s", p, id);
}

static int64_t wall_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts);
    return (int64_t)ts.tv_sec * 1000000000 + ts.tv_nsec;
}

/* ------------------------------------------------------------------ */
/* Queues between the threads and the loop                             */

/* Any thread: hands an item to the loop (dropped once closing). */
static void post(srv_bus *b, in_item *it)
{
    uv_mutex_lock(&b->mu);
    if (b->closing) {
        uv_mutex_unlock(&b->mu);
        free(it);
        return;
    }
    if (b->in_tail) b->in_tail->next = it;
    else b->in_head = it;
    b->in_tail = it;
    uv_async_send(&b->inbox);
    uv_mutex_unlock(&b->mu);
}

static in_item *in_new(int type, size_t len)
{
    in_item *it = calloc(1, sizeof *it + len);
    if (it) { it->type = type; it->len = len; }
    return it;
}

static void post_simple(srv_bus *b, int type)
{
    in_item *it = in_new(type, 0);
    if (it) post(b, it);
}

/* Loop thread: queues a put or delete for the bus thread. A put of a key
 * already queued replaces it (only the latest state of an instance is
 * worth a round trip); the replaced one's pub is never echoed, which is
 * fine: the loop waits for the latest only. */
static void enqueue(srv_bus *b, int op, int bucket, const char *key, uint64_t pub, const uint8_t *data, size_t len)
{
    out_item *it = calloc(1, sizeof *it + len);
    if (!it) { srv_log("bus: out of memory queueing %s", key); return; }
    it->op = op;
    it->bucket = bucket;
    snprintf(it->key, sizeof it->key, "%s", key);
    it->pub = pub;
    it->len = len;
    if (len) memcpy(it->data, data, len);
    uv_mutex_lock(&b->mu);
    for (out_item **pp = &b->out_head, *prev = NULL; *pp; prev = *pp, pp = &(*pp)->next) {
        out_item *o = *pp;
        if (o->bucket == bucket && !strcmp(o->key, key)) {
            it->next = o->next;
            *pp = it;
            if (b->out_tail == o) b->out_tail = it;
            free(o);
            (void)prev;
            uv_cond_signal(&b->cond);
            uv_mutex_unlock(&b->mu);
            return;
        }
    }
    if (b->out_tail) b->out_tail->next = it;
    else b->out_head = it;
    b->out_tail = it;
    uv_cond_signal(&b->cond);
    uv_mutex_unlock(&b->mu);
}

/* ------------------------------------------------------------------ */
/* The bus thread: what waits for a reply                              */

static int make_bucket(srv_bus *b, int which)
{
    kvConfig c;
    kvConfig_Init(&c);
    c.Bucket = b->bucket[which];
    c.History = 1;
    c.MaxValueSize = which == B_STATE ? (int32_t)SRV_BUSMSG_MAX : 64;
    c.StorageType = js_FileStorage;
    c.Replicas = b->replicas;
    if (which == B_PRESENCE) c.TTL = (int64_t)PRESENCE_TTL_MS * 1000000; /* nanoseconds, as the stream's max age */
    kvStore *kv = NULL;
    natsStatus s = js_CreateKeyValue(&kv, b->js, &c);
    char why[256];
    snprintf(why, sizeof why, "%s", s == NATS_OK ? "" : nats_GetLastError(NULL) ? nats_GetLastError(NULL) : "");
    /* Made by another replica with other settings: use it as it is. */
    if (s != NATS_OK) s = js_KeyValue(&kv, b->js, b->bucket[which]);
    if (s != NATS_OK) {
        srv_log("bus: bucket %s cannot be made (%s) nor found: %s", b->bucket[which], why, natsStatus_GetText(s));
        return -1;
    }
    /* The first handle stays for good (a handle is only the bucket's
     * name, and the watcher may be using it). */
    uv_mutex_lock(&b->mu);
    int keep = b->kv[which] == NULL;
    if (keep) b->kv[which] = kv;
    uv_mutex_unlock(&b->mu);
    if (!keep) kvStore_Destroy(kv);
    return 0;
}

static void setup(srv_bus *b)
{
    if (make_bucket(b, B_STATE) < 0 || make_bucket(b, B_PRESENCE) < 0) return;
    uv_mutex_lock(&b->mu);
    b->setup_needed = 0;
    b->epoch++; /* the watchers start afresh from the buckets' current values */
    uv_mutex_unlock(&b->mu);
    post_simple(b, IN_READY);
}

static void do_out(srv_bus *b, out_item *it)
{
    uv_mutex_lock(&b->mu);
    kvStore *kv = b->kv[it->bucket];
    uv_mutex_unlock(&b->mu);
    uint64_t rev = 0;
    natsStatus s = NATS_ERR;
    if (kv) {
        if (it->op == OUT_PUT) s = kvStore_Put(&rev, kv, it->key, it->data, (int)it->len);
        else s = kvStore_Delete(kv, it->key);
    }
    in_item *r = in_new(IN_PUT_DONE, 0);
    if (!r) return;
    r->bucket = it->bucket;
    r->op = it->op;
    r->ok = s == NATS_OK;
    r->rev = rev;
    r->pub = it->pub;
    snprintf(r->key, sizeof r->key, "%s", it->key);
    post(b, r);
}

static void on_pub_ack(jsCtx *js, natsMsg *msg, jsPubAck *pa, jsPubAckErr *pae, void *closure);

/* Bus thread: one attempt to connect (blocking, bounded by the connect
 * timeout, never on the loop). Returns 1 when connected. */
static int bus_connect(srv_bus *b)
{
    natsConnection *nc = NULL;
    natsStatus s = natsConnection_Connect(&nc, b->opts);
    if (s != NATS_OK) {
        if ((b->connect_failures++ % 60) == 0) {
            /* The first, then every 30 s: a bus that is late is no flood. */
            in_item *r = in_new(IN_CONNECT_FAILED, 0);
            if (r) {
                snprintf(r->key, sizeof r->key, "%s", natsStatus_GetText(s));
                post(b, r);
            }
        }
        return 0;
    }
    jsOptions o;
    jsOptions_Init(&o);
    o.Wait = JS_WAIT_MS;
    o.PublishAsync.AckHandler = on_pub_ack;
    o.PublishAsync.AckHandlerClosure = b;
    o.PublishAsync.MaxPending = 8192;
    /* Never wait in a put: a full window fails it (then put again). */
    o.PublishAsync.StallWait = 1;
    jsCtx *js = NULL;
    if (natsConnection_JetStream(&js, nc, &o) != NATS_OK) {
        natsConnection_Destroy(nc);
        return 0;
    }
    b->connect_failures = 0;
    in_item *r = in_new(IN_CONNECTED_FIRST, 0);
    if (r) {
        natsConnection_GetConnectedUrl(nc, r->key, sizeof r->key);
        post(b, r);
    }
    uv_mutex_lock(&b->mu);
    b->js = js;
    b->nc = nc;
    b->connected = 1;
    b->setup_needed = 1;
    uv_mutex_unlock(&b->mu);
    return 1;
}

static void bus_thread(void *arg)
{
    srv_bus *b = arg;
    uv_mutex_lock(&b->mu);
    while (!b->stop) {
        if (!b->nc && !b->draining) {
            uv_mutex_unlock(&b->mu);
            int ok = bus_connect(b);
            uv_mutex_lock(&b->mu);
            if (!ok && !b->stop) uv_cond_timedwait(&b->cond, &b->mu, 500 * 1000000ull);
            continue;
        }
        if (b->connected && b->setup_needed) {
            uv_mutex_unlock(&b->mu);
            setup(b);
            uv_mutex_lock(&b->mu);
            if (b->setup_needed && !b->stop) uv_cond_timedwait(&b->cond, &b->mu, 200 * 1000000ull);
            continue;
        }
        out_item *it = b->out_head;
        if (it && (b->connected || !b->nc)) {
            b->out_head = it->next;
            if (!b->out_head) b->out_tail = NULL;
            int up = b->connected;
            uv_mutex_unlock(&b->mu);
            if (up) do_out(b, it);
            else {
                /* Never connected yet: nothing can be put; the loop marks
                 * the state dirty and puts it once the stage is joined. */
                in_item *r = in_new(IN_PUT_DONE, 0);
                if (r) {
                    r->bucket = it->bucket;
                    r->op = it->op;
                    r->pub = it->pub;
                    snprintf(r->key, sizeof r->key, "%s", it->key);
                    post(b, r);
                }
            }
            free(it);
            uv_mutex_lock(&b->mu);
            continue;
        }
        if (it && !b->connected) {
            /* Down: what is queued fails now (dirty, put again on return)
             * rather than waiting for an acknowledgement that cannot come. */
            b->out_head = NULL;
            b->out_tail = NULL;
            uv_mutex_unlock(&b->mu);
            while (it) {
                out_item *n = it->next;
                in_item *r = in_new(IN_PUT_DONE, 0);
                if (r) {
                    r->bucket = it->bucket;
                    r->op = it->op;
                    r->pub = it->pub;
                    snprintf(r->key, sizeof r->key, "%s", it->key);
                    post(b, r);
                }
                free(it);
                it = n;
            }
            uv_mutex_lock(&b->mu);
            continue;
        }
        if (b->draining == 1) {
            /* Shutdown: what was queued (the presence deletes) is done. */
            b->draining = 2;
            uv_mutex_unlock(&b->mu);
            post_simple(b, IN_DRAINED);
            uv_mutex_lock(&b->mu);
            continue;
        }
        uv_cond_timedwait(&b->cond, &b->mu, 500 * 1000000ull);
    }
    uv_mutex_unlock(&b->mu);
}

/* ------------------------------------------------------------------ */
/* The watchers: one thread per bucket                                 */


/* One bucket's entries, on the subscription's delivery thread: each
 * message of the bucket's stream, its sequence being the revision. */
static void on_bucket_msg(natsConnection *nc, natsSubscription *sub, natsMsg *msg, void *closure)
{
    (void)nc;
    (void)sub;
    watch_arg *wa = closure;
    srv_bus *b = wa->bus;
    jsMsgMetaData *meta = NULL;
    const char *subj = natsMsg_GetSubject(msg);
    size_t pl = strlen(wa->prefix);
    if (natsMsg_GetMetaData(&meta, msg) == NATS_OK && subj && !strncmp(subj, wa->prefix, pl)) {
        int vl = natsMsg_GetDataLength(msg);
        /* Over the longest message: kept as one byte more, which the
         * decoder then refuses (counted as malformed). */
        size_t len = vl < 0 ? 0 : (size_t)vl > SRV_BUSMSG_MAX ? SRV_BUSMSG_MAX + 1 : (size_t)vl;
        in_item *r = in_new(IN_ENTRY, len);
        if (r) {
            const char *op = NULL;
            r->bucket = wa->which;
            r->op = natsMsgHeader_Get(msg, "KV-Operation", &op) == NATS_OK && op ? OUT_DELETE : OUT_PUT;
            r->rev = meta->Sequence.Stream;
            r->created = meta->Timestamp;
            r->epoch = wa->epoch;
            snprintf(r->key, sizeof r->key, "%s", subj + pl);
            if (len) memcpy(r->data, natsMsg_GetData(msg), len < (size_t)vl ? len : (size_t)vl);
            post(b, r);
        }
        /* The last of the current values: the stage's state is read. */
        if (meta->NumPending == 0 && !wa->initial_posted) {
            wa->initial_posted = 1;
            in_item *d = in_new(IN_INITIAL_DONE, 0);
            if (d) { d->bucket = wa->which; d->epoch = wa->epoch; post(b, d); }
        }
    }
    if (meta) jsMsgMetaData_Destroy(meta);
    natsMsg_Destroy(msg);
}

/* One thread per bucket: a JetStream push subscription (delivering the
 * last value of every key, then each new one), made afresh on each join.
 * Not libnats' kvWatcher: that is an ordered consumer, and destroying one
 * while libnats resets it after a reconnect reads freed memory in libnats
 * 3.4.1 (seen under ASan in test_bus_outage); a plain consumer has no such
 * reset. */
static void watch_thread(void *arg)
{
    watch_arg *wa = arg;
    srv_bus *b = wa->bus;
    int which = wa->which;
    natsSubscription *sub = NULL;
    int my_epoch = 0;
    char stream[100];
    snprintf(stream, sizeof stream, "KV_%s", b->bucket[which]);
    snprintf(wa->prefix, sizeof wa->prefix, "$KV.%s.", b->bucket[which]);
    char filter[sizeof wa->prefix + 1];
    snprintf(filter, sizeof filter, "%s>", wa->prefix);
    for (;;) {
        uv_mutex_lock(&b->mu);
        int stop = b->stop, epoch = b->epoch, up = b->connected && !b->setup_needed;
        jsCtx *js = b->js;
        uv_mutex_unlock(&b->mu);
        if (stop) break;
        if (sub && epoch != my_epoch) {
            /* Joined again, or the consumer was lost: a fresh consumer
             * gives the current values, so nothing missed is lost. */
            uv_mutex_lock(&b->mu);
            wa->sub = NULL;
            uv_mutex_unlock(&b->mu);
            natsSubscription_Unsubscribe(sub);
            natsSubscription_Destroy(sub);
            sub = NULL;
        }
        if (sub || !up || !js || epoch == 0) { usleep(20000); continue; }
        wa->epoch = epoch;
        wa->initial_posted = 0;
        in_item *r = in_new(IN_WATCH_RESET, 0);
        if (r) { r->bucket = which; r->epoch = epoch; post(b, r); }
        jsSubOptions so;
        jsSubOptions_Init(&so);
        so.Stream = stream;
        so.Config.DeliverPolicy = js_DeliverLastPerSubject;
        so.Config.AckPolicy = js_AckNone;
        so.Config.FilterSubject = filter;
        /* A consumer lives on one NATS node (the stream's leader when it
         * was made): its heartbeats tell when that node is gone though the
         * connection, to another node, stays up (on_async_error). */
        so.Config.Heartbeat = (int64_t)WATCH_HEARTBEAT_MS * 1000000;
        jsErrCode ec = 0;
        natsStatus s = js_Subscribe(&sub, js, filter, on_bucket_msg, wa, NULL, &so, &ec);
        if (s != NATS_OK) {
            sub = NULL;
            usleep(100000);
            continue;
        }
        my_epoch = epoch;
        uv_mutex_lock(&b->mu);
        wa->sub = sub;
        uv_mutex_unlock(&b->mu);
        /* An empty bucket delivers nothing: then it is read already. */
        jsConsumerInfo *ci = NULL;
        if (natsSubscription_GetConsumerInfo(&ci, sub, NULL, &ec) == NATS_OK && ci) {
            if (ci->Delivered.Stream == 0 && ci->NumPending == 0 && !wa->initial_posted) {
                wa->initial_posted = 1;
                in_item *d = in_new(IN_INITIAL_DONE, 0);
                if (d) { d->bucket = which; d->epoch = epoch; post(b, d); }
            }
            jsConsumerInfo_Destroy(ci);
        }
    }
    if (sub) {
        uv_mutex_lock(&b->mu);
        wa->sub = NULL;
        uv_mutex_unlock(&b->mu);
        natsSubscription_Unsubscribe(sub);
        natsSubscription_Destroy(sub);
    }
}

/* A state put's acknowledgement (or its failure), on a libnats thread:
 * the loop learns which pub of which key landed. */
static void on_pub_ack(jsCtx *js, natsMsg *msg, jsPubAck *pa, jsPubAckErr *pae, void *closure)
{
    (void)js;
    (void)pae;
    srv_bus *b = closure;
    in_item *r = in_new(IN_PUT_DONE, 0);
    srv_busmsg m;
    char err[128];
    const char *subj = natsMsg_GetSubject(msg);
    size_t pl = strlen(b->kv_prefix);
    if (r && subj && !strncmp(subj, b->kv_prefix, pl) &&
        srv_busmsg_decode((const uint8_t *)natsMsg_GetData(msg), (size_t)natsMsg_GetDataLength(msg), &m, err,
                          sizeof err) == 0) {
        r->bucket = B_STATE;
        r->op = OUT_PUT;
        r->ok = pa != NULL;
        r->rev = pa ? pa->Sequence : 0;
        r->pub = m.pub;
        snprintf(r->key, sizeof r->key, "%s", subj + pl);
        post(b, r);
    } else {
        free(r);
    }
    natsMsg_Destroy(msg);
}

/* ------------------------------------------------------------------ */
/* Connection callbacks (libnats' threads)                             */

/* libnats' asynchronous errors. Missed heartbeats on a bucket's
 * subscription: its consumer is gone with the NATS node that held it (a
 * node of a cluster killed or cut off) while this connection, to another
 * node, never dropped; so no reconnect would ever renew it. Both watchers
 * subscribe afresh (a new epoch) and read the current values again. */
static void on_async_error(natsConnection *nc, natsSubscription *sub, natsStatus err, void *closure)
{
    (void)nc;
    srv_bus *b = closure;
    if (err != NATS_MISSED_HEARTBEAT || !sub) return;
    int which = -1;
    uv_mutex_lock(&b->mu);
    for (int i = 0; i < B_N; i++)
        if (b->watch_args[i].sub == sub) which = i;
    if (which >= 0) {
        b->epoch++;
        for (int i = 0; i < B_N; i++) b->watch_args[i].sub = NULL; /* reported once */
    }
    uv_mutex_unlock(&b->mu);
    if (which < 0) return;
    in_item *r = in_new(IN_WATCH_LOST, 0);
    if (r) { r->bucket = which; post(b, r); }
}

static void on_disconnected(natsConnection *nc, void *closure)
{
    (void)nc;
    srv_bus *b = closure;
    uv_mutex_lock(&b->mu);
    b->connected = 0;
    uv_mutex_unlock(&b->mu);
    post_simple(b, IN_DISCONNECTED);
}

static void on_reconnected(natsConnection *nc, void *closure)
{
    (void)nc;
    srv_bus *b = closure;
    uv_mutex_lock(&b->mu);
    b->connected = 1;
    b->setup_needed = 1;
    uv_cond_signal(&b->cond);
    uv_mutex_unlock(&b->mu);
    post_simple(b, IN_CONNECTED);
}

static void on_closed(natsConnection *nc, void *closure)
{
    (void)nc;
    srv_bus *b = closure;
    uv_mutex_lock(&b->mu);
    b->connected = 0;
    uv_mutex_unlock(&b->mu);
    post_simple(b, IN_CLOSED);
}

/* ------------------------------------------------------------------ */
/* The mirror of the buckets (loop thread)                             */

static mirror_entry *mirror_find(srv_bus *b, const char *key)
{
    for (int i = 0; i < b->nmirror; i++)
        if (!strcmp(b->mirror[i].key, key)) return &b->mirror[i];
    return NULL;
}

static void mirror_remove(srv_bus *b, const char *key)
{
    mirror_entry *e = mirror_find(b, key);
    if (e) *e = b->mirror[--b->nmirror];
}

static presence_entry *presence_find(srv_bus *b, const char *key)
{
    for (int i = 0; i < b->npresence; i++)
        if (!strcmp(b->presence[i].key, key)) return &b->presence[i];
    return NULL;
}

static int remote_holders(const srv_bus *b, const char *subject, const char *instance)
{
    char prefix[PREFIX_MAX], mine[KEY_MAX], id[ESC_MAX];
    presence_prefix(prefix, sizeof prefix, subject, instance);
    esc(id, sizeof id, b->id);
    snprintf(mine, sizeof mine, "%s%s", prefix, id);
    size_t pl = strlen(prefix);
    int64_t fresh = wall_ns() - (int64_t)PRESENCE_TTL_MS * 1000000;
    int n = 0;
    for (int i = 0; i < b->npresence; i++) {
        const presence_entry *p = &b->presence[i];
        if (strncmp(p->key, prefix, pl) || !strcmp(p->key, mine) || strchr(p->key + pl, '.')) continue;
        if (p->created >= fresh) n += p->count;
    }
    return n;
}

static srv_rig *find_rig(srv_server *srv, const char *subject, const char *instance)
{
    for (srv_rig *r = srv->shared; r; r = r->next)
        if (!strcmp(r->instance, instance) && !strcmp(r->subj->s->name, subject)) return r;
    return NULL;
}

/* Sets rig to a state of the bucket; returns 0, or -1 when it does not fit
 * the rig's subject (counted as foreign). */
static int apply_msg(srv_bus *b, srv_rig *rig, const srv_busmsg *m)
{
    if (m->nb != rig->subj->s->nbases) {
        b->dropped[DROP_FOREIGN]++;
        return -1;
    }
    srv_rig_set_applied(b->srv, rig, m->weights, m->derived, m->global_scale, m->seq, m->has_curves, m->curves,
                        m->curves_seq);
    b->applied++;
    return 0;
}

static void note_lag(srv_bus *b, int64_t created)
{
    double lag = (double)(wall_ns() - created) * 1e-9;
    if (lag < 0) lag = 0;
    b->lag_last = lag;
    b->lag_sum += lag;
    b->lag_count++;
    if (lag > b->lag_max) b->lag_max = lag;
}

static int log_drop(uint64_t n) { return n == 1 || n % 100 == 0; }

static void finish_close(srv_bus *b);

static void subject_entry(srv_bus *b, const in_item *it, const srv_busmsg *m);

static mirror_entry *mirror_of(srv_bus *b, const srv_rig *rig)
{
    char key[KEY_MAX];
    state_key(key, sizeof key, rig->subj->s->name, rig->instance);
    return mirror_find(b, key);
}

/* The newest foreign state the mirror holds for rig, if it is newer than
 * what the rig has: applied (a state that arrived while our own put was
 * on its way, and turned out newer). */
static void catch_up(srv_bus *b, srv_rig *rig)
{
    mirror_entry *e = mirror_of(b, rig);
    if (!e || e->rev <= rig->bus_rev || !strcmp(e->msg.origin, b->id)) return;
    if (apply_msg(b, rig, &e->msg) == 0) {
        rig->bus_rev = e->rev;
        note_lag(b, e->created);
    }
}

/* Our latest put of rig landed at revision rev (its acknowledgement or
 * its echo, whichever came first: the watch may skip a revision that a
 * newer put of the key replaced before it was delivered). What the mirror
 * holds beyond it is newer and wins; what it held below is stale. */
static void resolve(srv_bus *b, srv_rig *rig, uint64_t rev)
{
    rig->bus_pending = 0;
    if (rev > rig->bus_rev) rig->bus_rev = rev;
    mirror_entry *e = mirror_of(b, rig);
    if (e && e->rev < rev && strcmp(e->msg.origin, b->id)) b->dropped[DROP_STALE]++;
    catch_up(b, rig);
}

static void state_entry(srv_bus *b, const in_item *it)
{
    srv_server *srv = b->srv;
    if (it->op != OUT_PUT) {
        mirror_remove(b, it->key);
        return;
    }
    srv_busmsg m;
    char err[256];
    if (srv_busmsg_decode(it->data, it->len, &m, err, sizeof err) < 0) {
        if (log_drop(++b->dropped[DROP_MALFORMED]))
            srv_log("bus: %s revision %" PRIu64 " dropped: %s (%llu malformed so far)", it->key, it->rev, err,
                    (unsigned long long)b->dropped[DROP_MALFORMED]);
        return;
    }
    if (m.kind == SRV_BUSMSG_SUBJECT) {
        char want[KEY_MAX], e2[ESC_MAX];
        esc(e2, sizeof e2, m.subject);
        snprintf(want, sizeof want, "sj.%s", e2);
        if (strcmp(want, it->key)) { b->dropped[DROP_FOREIGN]++; return; }
        subject_entry(b, it, &m);
        return;
    }
    char want[KEY_MAX];
    state_key(want, sizeof want, m.subject, m.instance);
    if (strcmp(want, it->key)) {
        /* A state under another instance's key: someone else's bytes. */
        if (log_drop(++b->dropped[DROP_FOREIGN]))
            srv_log("bus: %s holds a state of %s/%s; dropped (%llu foreign so far)", it->key, m.subject, m.instance,
                    (unsigned long long)b->dropped[DROP_FOREIGN]);
        return;
    }
    mirror_entry *e = mirror_find(b, it->key);
    if (!e) {
        if (b->nmirror >= MIRROR_MAX) {
            if (log_drop(++b->dropped[DROP_FOREIGN])) srv_log("bus: more than %d instances in the bucket", MIRROR_MAX);
            return;
        }
        if (SRV_ARRAY_RESERVE(b->mirror, b->nmirror, b->capmirror, 16) < 0) return;
        e = &b->mirror[b->nmirror++];
        memset(e, 0, sizeof *e);
        snprintf(e->key, sizeof e->key, "%s", it->key);
    }
    if (it->rev > e->rev) {
        e->rev = it->rev;
        e->created = it->created;
        e->msg = m;
        e->ending = 0;
    }
    srv_rig *rig = find_rig(srv, m.subject, m.instance);
    if (!rig) return;
    if (it->rev <= rig->bus_rev) { b->dropped[DROP_STALE]++; return; }
    if (!strcmp(m.origin, b->id)) {
        /* Our own put coming back: the rig has it (or a newer one). */
        b->own_echoes++;
        note_lag(b, it->created);
        if (m.pub == rig->bus_pending) resolve(b, rig, it->rev);
        else rig->bus_rev = it->rev;
        return;
    }
    /* Our own put is on its way: whether this one is older or newer is
     * known once its revision is (resolve); the mirror keeps it till then. */
    if (rig->bus_pending) return;
    if (apply_msg(b, rig, &m) == 0) {
        rig->bus_rev = it->rev;
        note_lag(b, it->created);
    }
}

static void presence_entry_in(srv_bus *b, const in_item *it)
{
    presence_entry *p = presence_find(b, it->key);
    if (it->op != OUT_PUT) {
        if (p) *p = b->presence[--b->npresence];
        return;
    }
    /* The value is a holders count in decimal; anything else is dropped. */
    char v[16];
    if (it->len == 0 || it->len >= sizeof v) { b->dropped[DROP_MALFORMED]++; return; }
    memcpy(v, it->data, it->len);
    v[it->len] = 0;
    char *end;
    long n = strtol(v, &end, 10);
    if (*end || n < 0 || n > 65535 || strncmp(it->key, "pr.", 3)) { b->dropped[DROP_MALFORMED]++; return; }
    if (!p) {
        if (b->npresence >= MIRROR_MAX * 4) return;
        if (SRV_ARRAY_RESERVE(b->presence, b->npresence, b->cappresence, 16) < 0) return;
        p = &b->presence[b->npresence++];
        snprintf(p->key, sizeof p->key, "%s", it->key);
    }
    p->count = (int)n;
    p->created = it->created;
}

/* ------------------------------------------------------------------ */
/* Publishing (loop thread)                                            */

static void publish_state(srv_bus *b, srv_rig *rig)
{
    srv_busmsg m;
    memset(&m, 0, sizeof m);
    m.kind = SRV_BUSMSG_STATE;
    snprintf(m.origin, sizeof m.origin, "%s", b->id);
    m.pub = ++b->pub;
    snprintf(m.subject, sizeof m.subject, "%s", rig->subj->s->name);
    snprintf(m.instance, sizeof m.instance, "%s", rig->instance);
    m.seq = rig->seq;
    m.curves_seq = rig->curves_seq;
    m.global_scale = rig->global_scale;
    m.nb = rig->subj->s->nbases;
    memcpy(m.weights, rig->weights, sizeof(float) * (size_t)m.nb);
    memcpy(m.derived, rig->derived, sizeof(float) * (size_t)m.nb);
    m.has_curves = rig->has_curves;
    if (m.has_curves) memcpy(m.curves, rig->curves, sizeof m.curves);
    uint8_t buf[SRV_BUSMSG_MAX];
    size_t n = srv_busmsg_encode(&m, buf, sizeof buf);
    if (!n) return;
    char key[KEY_MAX];
    state_key(key, sizeof key, m.subject, m.instance);
    if (!b->joined) {
        /* Away: served here, put once the stage is joined again. */
        rig->bus_dirty = 1;
        rig->bus_pending = 0;
        return;
    }
    /* Every accepted state is put, in the order accepted: published
     * asynchronously from this thread (the acknowledgement comes back
     * through on_pub_ack), so a burst costs no round trip each. */
    char subj[sizeof b->kv_prefix + KEY_MAX];
    snprintf(subj, sizeof subj, "%s%s", b->kv_prefix, key);
    jsPubOptions po;
    jsPubOptions_Init(&po);
    po.MaxWait = JS_WAIT_MS;
    natsStatus s = js_PublishAsync(b->js, subj, buf, (int)n, &po);
    if (s != NATS_OK) {
        b->publish_failed++;
        rig->bus_dirty = 1;
        rig->bus_pending = 0;
        return;
    }
    rig->bus_pending = m.pub;
}

static void publish_presence(srv_bus *b, srv_rig *rig)
{
    if (!b->joined) return;
    char key[KEY_MAX], v[16];
    presence_key(b, key, sizeof key, rig);
    if (rig->refs > 0) {
        int n = snprintf(v, sizeof v, "%d", rig->refs);
        enqueue(b, OUT_PUT, B_PRESENCE, key, 0, (const uint8_t *)v, (size_t)n);
    } else {
        enqueue(b, OUT_DELETE, B_PRESENCE, key, 0, NULL, 0);
    }
}

/* The rig events of streams.h. */
static void on_held(srv_server *srv, srv_rig *rig, int is_new)
{
    srv_bus *b = srv->bus;
    if (is_new) {
        /* Join: an instance that lives elsewhere starts from the bucket's
         * latest state, never neutral. */
        char key[KEY_MAX];
        state_key(key, sizeof key, rig->subj->s->name, rig->instance);
        mirror_entry *e = mirror_find(b, key);
        if (e && apply_msg(b, rig, &e->msg) == 0) {
            rig->bus_rev = e->rev;
            srv_log("bus: %s/%s joined at revision %" PRIu64 " (seq %u, from %s)", rig->subj->s->name, rig->instance,
                    e->rev, srv_rig_state_seq(rig), e->msg.origin);
        }
    }
    publish_presence(b, rig);
}

static void on_released(srv_server *srv, srv_rig *rig) { publish_presence(srv->bus, rig); }

static void on_changed(srv_server *srv, srv_rig *rig) { publish_state(srv->bus, rig); }

/* ------------------------------------------------------------------ */
/* Subjects announced by other replicas                                */

typedef struct load_job {
    srv_job job;            /* ctx: the srv_bus */
    char name[WIRE_NAME_MAX + 1];
    char path[4096];
    int op;
    rig_subject *made;
    int rc;
    char err[RIG_ERRMSG_MAX + 64];
} load_job;

static void load_work(srv_job *job, srv_worker *w)
{
    (void)w;
    load_job *j = (load_job *)job;
    if (j->op != SRV_BUSMSG_STORED) return;
    rig_error re;
    j->rc = rig_subject_read(j->path, &j->made, &re);
    if (j->rc < 0) snprintf(j->err, sizeof j->err, "%s", re.msg);
    else snprintf(j->made->name, sizeof j->made->name, "%s", j->name);
}

static void load_done(srv_job *job)
{
    load_job *j = (load_job *)job;
    srv_bus *b = j->job.ctx;
    if (j->op == SRV_BUSMSG_STORED && j->made && !atomic_load(&job->cancel)) {
        srv_subject_add(&b->srv->reg, j->made);
        j->made = NULL;
        b->subjects_loaded++;
        srv_log("bus: loaded subject \"%s\" from %s (announced by another replica)", j->name, j->path);
    } else if (j->op == SRV_BUSMSG_STORED) {
        srv_log("bus: subject \"%s\" announced but not loaded: %s", j->name, j->err[0] ? j->err : "cancelled");
    }
    rig_subject_free(j->made);
    free(j);
}

static void load_cancelled(srv_job *job, const char *why)
{
    load_job *j = (load_job *)job;
    snprintf(j->err, sizeof j->err, "%s", why);
    load_done(job);
}

/* A removal elsewhere: the folder is read again on a job thread and
 * replaces the registry, as SIGHUP does (one at a time; one more after it
 * when another removal came meanwhile). */
typedef struct rescan_job {
    srv_job job;          /* ctx: the srv_bus */
    char dir[4096];
    int stale_s, rc;
    char err[RIG_ERRMSG_MAX + 64];
    rig_subject **loaded;
    int nloaded;
    srv_skipped skipped; /* files that do not read now: their loaded versions stay */
} rescan_job;

static void rescan(srv_bus *b);

static void rescan_work(srv_job *job, srv_worker *w)
{
    (void)w;
    rescan_job *j = (rescan_job *)job;
    j->rc = srv_load_subjects(j->dir, j->stale_s, &j->loaded, &j->nloaded, &j->skipped, j->err, sizeof j->err);
}

static void rescan_done(srv_job *job)
{
    rescan_job *j = (rescan_job *)job;
    srv_bus *b = j->job.ctx;
    b->rescanning = 0;
    if (j->rc == 0 && !atomic_load(&job->cancel)) {
        /* As a SIGHUP: a file half copied here keeps its loaded version. */
        int nkept = srv_subjects_reload(&b->srv->reg, j->loaded, j->nloaded, &j->skipped, NULL);
        free(j->loaded);
        j->loaded = NULL;
        srv_log("bus: %d subjects after the folder was read again (%d kept at their loaded version)", b->srv->reg.n,
                nkept);
    } else {
        srv_log("bus: subjects folder not read again: %s; keeping %d subjects", j->err, b->srv->reg.n);
    }
    if (j->loaded) {
        for (int i = 0; i < j->nloaded; i++) rig_subject_free(j->loaded[i]);
        free(j->loaded);
    }
    srv_skipped_free(&j->skipped);
    free(j);
    if (b->rescan_again && !b->srv->shutting_down) {
        b->rescan_again = 0;
        rescan(b);
    }
}

static void rescan_cancelled(srv_job *job, const char *why)
{
    rescan_job *j = (rescan_job *)job;
    j->rc = -1;
    snprintf(j->err, sizeof j->err, "%s", why);
    rescan_done(job);
}

static void rescan(srv_bus *b)
{
    if (b->rescanning) { b->rescan_again = 1; return; }
    rescan_job *j = calloc(1, sizeof *j);
    if (!j) return;
    srv_job_init(&j->job, SRV_LANE_CPU, rescan_work, rescan_done, rescan_cancelled, b);
    snprintf(j->dir, sizeof j->dir, "%s", b->srv->cfg.subjects_dir);
    j->stale_s = b->srv->lim.stale_upload_s;
    b->rescanning = 1;
    srv_jobs_submit(&b->srv->jobs, &j->job);
}

static void subject_entry(srv_bus *b, const in_item *it, const srv_busmsg *m)
{
    struct seen_subject *s = NULL;
    for (int i = 0; i < b->nseen; i++)
        if (!strcmp(b->seen[i].key, it->key)) s = &b->seen[i];
    if (!s) {
        if (b->nseen >= MIRROR_MAX || SRV_ARRAY_RESERVE(b->seen, b->nseen, b->capseen, 16) < 0) return;
        s = &b->seen[b->nseen++];
        snprintf(s->key, sizeof s->key, "%s", it->key);
        s->rev = 0;
    }
    /* The first watch's current values are what the start-up scan read
     * already; later ones (new announcements, those missed while away)
     * are acted on once each. */
    int act = it->rev > s->rev && strcmp(m->origin, b->id) != 0 && (b->epochs_seen > 1 || b->initial_done[B_STATE]);
    if (it->rev > s->rev) s->rev = it->rev;
    if (!act) return;
    if (m->op == SRV_BUSMSG_REMOVED) {
        srv_log("bus: subject \"%s\" removed on another replica; reading the subjects folder again", m->subject);
        rescan(b);
        return;
    }
    load_job *j = calloc(1, sizeof *j);
    if (!j) return;
    srv_job_init(&j->job, SRV_LANE_CPU, load_work, load_done, load_cancelled, b);
    snprintf(j->name, sizeof j->name, "%s", m->subject);
    snprintf(j->path, sizeof j->path, "%s/%s.exr", b->srv->cfg.subjects_dir, m->subject);
    j->op = m->op;
    srv_jobs_submit(&b->srv->jobs, &j->job);
}

void srv_bus_subject_changed(srv_server *srv, const char *name, int op)
{
    srv_bus *b = srv->bus;
    if (!b) return;
    srv_busmsg m;
    memset(&m, 0, sizeof m);
    m.kind = SRV_BUSMSG_SUBJECT;
    snprintf(m.origin, sizeof m.origin, "%s", b->id);
    m.pub = ++b->pub;
    m.op = op;
    snprintf(m.subject, sizeof m.subject, "%s", name);
    uint8_t buf[SRV_BUSMSG_MAX];
    size_t n = srv_busmsg_encode(&m, buf, sizeof buf);
    if (!n) return;
    char key[KEY_MAX], e[ESC_MAX];
    esc(e, sizeof e, name);
    snprintf(key, sizeof key, "sj.%s", e);
    enqueue(b, OUT_PUT, B_STATE, key, 0, buf, n);
}

/* ------------------------------------------------------------------ */
/* The loop's side of the queue                                        */

static void joined_again(srv_bus *b)
{
    srv_server *srv = b->srv;
    int n = 0;
    for (srv_rig *r = srv->shared; r; r = r->next) {
        if (r->bus_dirty) {
            r->bus_dirty = 0;
            publish_state(b, r);
            n++;
        }
        publish_presence(b, r);
    }
    b->republished += (uint64_t)n;
    b->last_presence = srv_now_ns();
    if (n) srv_log("bus: republishing %d instance%s changed while the bus was away", n, n == 1 ? "" : "s");
}

static void handle(srv_bus *b, in_item *it)
{
    srv_server *srv = b->srv;
    /* What a subscription of an earlier join delivered late is not of
     * this one's current values (its revisions are compared anyway). */
    if ((it->type == IN_ENTRY || it->type == IN_INITIAL_DONE) && it->epoch != b->watch_epoch[it->bucket]) {
        if (it->type == IN_INITIAL_DONE) return;
    }
    switch (it->type) {
    case IN_ENTRY:
        if (it->bucket == B_STATE) state_entry(b, it);
        else presence_entry_in(b, it);
        break;
    case IN_WATCH_RESET:
        b->watch_epoch[it->bucket] = it->epoch;
        b->initial_done[it->bucket] = 0;
        if (it->bucket == B_STATE) {
            b->epochs_seen++;
            /* Fresh current values follow: each is newer than nothing. An
             * echo still awaited may have been lost with the old watch, so
             * that state is put again once joined. */
            b->nmirror = 0;
            for (srv_rig *r = srv->shared; r; r = r->next) {
                r->bus_rev = 0;
                if (r->bus_pending) { r->bus_pending = 0; r->bus_dirty = 1; }
            }
        } else {
            b->npresence = 0;
        }
        break;
    case IN_INITIAL_DONE:
        b->initial_done[it->bucket] = 1;
        if (it->bucket == B_STATE && !b->joined && b->up) {
            b->joined = 1;
            srv_log("bus: joined stage (bucket %s, %d instance%s in it)", b->bucket[B_STATE], b->nmirror,
                    b->nmirror == 1 ? "" : "s");
            joined_again(b);
        }
        break;
    case IN_READY:
        srv_log("bus: buckets %s and %s ready; reading the current states", b->bucket[B_STATE], b->bucket[B_PRESENCE]);
        break;
    case IN_PUT_DONE:
        if (it->bucket == B_STATE && it->pub) {
            if (it->ok) b->published++;
            else b->publish_failed++;
            for (srv_rig *r = srv->shared; r; r = r->next) {
                char key[KEY_MAX];
                state_key(key, sizeof key, r->subj->s->name, r->instance);
                if (strcmp(key, it->key)) continue;
                if (it->ok) {
                    if (r->bus_pending == it->pub) resolve(b, r, it->rev);
                    else if (it->rev > r->bus_rev) r->bus_rev = it->rev;
                } else if (r->bus_pending == it->pub) {
                    /* It did not land: the bucket never had it, so a
                     * foreign state seen meanwhile is the newest; else
                     * ours is put again once the stage is joined. */
                    r->bus_pending = 0;
                    mirror_entry *e = mirror_of(b, r);
                    if (e && e->rev > r->bus_rev && strcmp(e->msg.origin, b->id)) catch_up(b, r);
                    else r->bus_dirty = 1;
                }
            }
        }
        break;
    case IN_CONNECTED:
        b->up = 1;
        b->reconnects++;
        srv_log("bus: reconnected to %s; joining the stage again", b->nc ? "NATS" : "?");
        break;
    case IN_DISCONNECTED:
        if (b->up) srv_log("bus: disconnected; serving the instances held here until it returns");
        b->up = 0;
        b->joined = 0;
        break;
    case IN_DRAINED:
        finish_close(b);
        break;
    case IN_CONNECTED_FIRST:
        b->up = 1;
        srv_log("bus: connected to %s as %s", it->key, b->id);
        break;
    case IN_WATCH_LOST:
        b->watch_lost++;
        srv_log("bus: bucket %s's consumer sends no heartbeat (its NATS node is gone); reading the buckets afresh",
                b->bucket[it->bucket]);
        break;
    case IN_CONNECT_FAILED:
        srv_log("bus: cannot connect to %s (%s); serving locally, trying every 500 ms", b->urls[0], it->key);
        break;
    case IN_CLOSED:
        b->up = 0;
        b->joined = 0;
        if (srv->shutting_down || b->drain_started || b->closing) break;
        /* Closed for good while running (libnats gave up on it): the bus
         * thread connects afresh. The
         * old connection, context and bucket handles are left as they are,
         * not freed: a thread may still hold one, and this is rare. */
        uv_mutex_lock(&b->mu);
        int had = b->nc != NULL;
        b->nc = NULL;
        b->js = NULL;
        for (int i = 0; i < B_N; i++) b->kv[i] = NULL;
        b->connected = 0;
        b->setup_needed = 0;
        b->epoch++;
        uv_mutex_unlock(&b->mu);
        if (had) srv_log("bus: connection closed; connecting afresh");
        break;
    }
}

static void on_inbox(uv_async_t *a)
{
    srv_bus *b = a->data;
    uv_mutex_lock(&b->mu);
    in_item *it = b->in_head;
    b->in_head = b->in_tail = NULL;
    uv_mutex_unlock(&b->mu);
    while (it) {
        in_item *n = it->next;
        handle(b, it);
        free(it);
        it = n;
    }
}

/* ------------------------------------------------------------------ */
/* Connecting without blocking the loop                                */

static int parse_url(const char *url, char *host, size_t hcap, int *port)
{
    const char *p = url;
    if (!strncmp(p, "nats://", 7)) p += 7;
    else return -1;
    const char *at = strrchr(p, '@');
    if (at) p = at + 1; /* user:password@ is the client's business */
    const char *colon = strrchr(p, ':');
    if (!colon || colon == p) return -1;
    size_t hl = (size_t)(colon - p);
    if (hl >= hcap) return -1;
    memcpy(host, p, hl);
    host[hl] = 0;
    char *end;
    long v = strtol(colon + 1, &end, 10);
    if (*end || v < 1 || v > 65535) return -1;
    *port = (int)v;
    return 0;
}

static void start_threads(srv_bus *b)
{
    if (b->threads_on) return;
    b->threads_on = 1;
    uv_thread_create(&b->bus_thread, bus_thread, b);
    for (int i = 0; i < B_N; i++) {
        b->watch_args[i] = (watch_arg){ .bus = b, .which = i };
        uv_thread_create(&b->watch_thread[i], watch_thread, &b->watch_args[i]);
    }
}

/* Every 500 ms: presence refresh, puts tried again, and instances that
 * nobody anywhere has held for --bus-grace end. */
static void on_tick(uv_timer_t *t)
{
    srv_bus *b = t->data;
    srv_server *srv = b->srv;
    if (!b->joined) return;
    uint64_t now = srv_now_ns();
    /* A put that failed while joined (a full publish window, a lost
     * acknowledgement) is tried again: else the last state of a burst
     * could stay here alone. */
    for (srv_rig *r = srv->shared; r; r = r->next)
        if (r->bus_dirty && !r->bus_pending) {
            r->bus_dirty = 0;
            b->republished++;
            publish_state(b, r);
        }
    if (now - b->last_presence >= (uint64_t)PRESENCE_REFRESH_MS * 1000000) {
        b->last_presence = now;
        for (srv_rig *r = srv->shared; r; r = r->next) publish_presence(b, r);
    }
    for (int i = 0; i < b->nmirror; i++) {
        mirror_entry *e = &b->mirror[i];
        const srv_busmsg *m = &e->msg;
        if (find_rig(srv, m->subject, m->instance) || remote_holders(b, m->subject, m->instance) > 0) {
            e->orphan_since = 0;
            continue;
        }
        if (!e->orphan_since) { e->orphan_since = now; continue; }
        if (e->ending || now - e->orphan_since < (uint64_t)b->grace_s * 1000000000ull) continue;
        e->ending = 1;
        b->instances_ended++;
        srv_log("bus: instance %s/%s ended: no holder on any replica for %d s", m->subject, m->instance, b->grace_s);
        enqueue(b, OUT_DELETE, B_STATE, e->key, 0, NULL, 0);
    }
}

/* ------------------------------------------------------------------ */
/* Start and stop                                                      */

static int stage_ok(const char *s)
{
    size_t n = strlen(s);
    if (n < 1 || n > 48) return 0;
    for (size_t i = 0; i < n; i++)
        if (!((s[i] >= 'a' && s[i] <= 'z') || (s[i] >= 'A' && s[i] <= 'Z') || (s[i] >= '0' && s[i] <= '9') ||
              s[i] == '_' || s[i] == '-'))
            return 0;
    return 1;
}

int srv_bus_start(srv_server *srv, char *err, size_t errlen)
{
    const srv_config *cfg = &srv->cfg;
    if (!cfg->bus) return 0;
    const char *stage = cfg->bus_name ? cfg->bus_name : "blush";
    if (!stage_ok(stage)) {
        snprintf(err, errlen, "--bus-name %s: expected 1-48 of [A-Za-z0-9_-]", stage);
        return SRV_EUSAGE;
    }
    srv_bus *b = calloc(1, sizeof *b);
    if (!b) { snprintf(err, errlen, "out of memory"); return SRV_EFAIL; }
    b->srv = srv;
    b->grace_s = cfg->bus_grace_s > 0 ? cfg->bus_grace_s : 30;
    b->replicas = cfg->bus_replicas > 0 ? cfg->bus_replicas : 1;
    snprintf(b->bucket[B_STATE], sizeof b->bucket[B_STATE], "blush_%s", stage);
    snprintf(b->bucket[B_PRESENCE], sizeof b->bucket[B_PRESENCE], "blush_%s_presence", stage);
    snprintf(b->kv_prefix, sizeof b->kv_prefix, "$KV.%s.", b->bucket[B_STATE]);
    /* The list, split on commas; each must be nats://HOST:PORT. */
    const char *p = cfg->bus;
    while (*p) {
        const char *c = strchr(p, ',');
        size_t n = c ? (size_t)(c - p) : strlen(p);
        char host[256];
        int port;
        if (b->nurls >= URLS_MAX || n >= sizeof b->urls[0]) {
            snprintf(err, errlen, "--bus %s: at most %d URLs of under 256 bytes", cfg->bus, URLS_MAX);
            free(b);
            return SRV_EUSAGE;
        }
        memcpy(b->urls[b->nurls], p, n);
        b->urls[b->nurls][n] = 0;
        /* An empty entry (",," or a trailing comma) is a typo, not a list. */
        if (parse_url(b->urls[b->nurls], host, sizeof host, &port) < 0 || (c && !c[1])) {
            if (c && !c[1] && n) b->urls[b->nurls][0] = 0;
            snprintf(err, errlen, "--bus %s: \"%s\" is not nats://HOST:PORT", cfg->bus, b->urls[b->nurls]);
            free(b);
            return SRV_EUSAGE;
        }
        b->nurls++;
        p += n;
        if (*p == ',') p++;
    }
    if (!b->nurls) {
        snprintf(err, errlen, "--bus: no URL given (nats://HOST:PORT)");
        free(b);
        return SRV_EUSAGE;
    }
    /* This run's own id: the name plus 64 random bits, so its echoes are
     * told from another replica's, and from its own earlier runs. */
    uint64_t r = 0;
    FILE *u = fopen("/dev/urandom", "rb");
    if (!u || fread(&r, sizeof r, 1, u) != 1) r = (uint64_t)srv_now_ns() ^ ((uint64_t)getpid() << 32);
    if (u) fclose(u);
    snprintf(b->id, sizeof b->id, "%s.%016" PRIx64, srv->name, r);

    const char *list[URLS_MAX];
    for (int i = 0; i < b->nurls; i++) list[i] = b->urls[i];
    natsStatus s = natsOptions_Create(&b->opts);
    if (s == NATS_OK) s = natsOptions_SetServers(b->opts, list, b->nurls);
    if (s == NATS_OK) s = natsOptions_SetName(b->opts, b->id);
    if (s == NATS_OK) s = natsOptions_SetNoRandomize(b->opts, true);
    if (s == NATS_OK) s = natsOptions_SetTimeout(b->opts, 1000);
    if (s == NATS_OK) s = natsOptions_SetAllowReconnect(b->opts, true);
    if (s == NATS_OK) s = natsOptions_SetMaxReconnect(b->opts, -1);
    if (s == NATS_OK) s = natsOptions_SetReconnectWait(b->opts, 100);
    /* A server that died says nothing: pings find out within ~2 s. */
    if (s == NATS_OK) s = natsOptions_SetPingInterval(b->opts, 1000);
    if (s == NATS_OK) s = natsOptions_SetMaxPingsOut(b->opts, 2);
    /* Nothing is kept for later while reconnecting: a state put then must
     * fail (and be put again, as the newest, on return) rather than land
     * late with a newer revision than it deserves. */
    if (s == NATS_OK) s = natsOptions_SetReconnectBufSize(b->opts, 1);
    if (s == NATS_OK) s = natsOptions_SetDisconnectedCB(b->opts, on_disconnected, b);
    if (s == NATS_OK) s = natsOptions_SetReconnectedCB(b->opts, on_reconnected, b);
    if (s == NATS_OK) s = natsOptions_SetClosedCB(b->opts, on_closed, b);
    if (s == NATS_OK) s = natsOptions_SetErrorHandler(b->opts, on_async_error, b);
    if (s != NATS_OK) {
        snprintf(err, errlen, "--bus: NATS options: %s", natsStatus_GetText(s));
        if (b->opts) natsOptions_Destroy(b->opts);
        free(b);
        return SRV_EFAIL;
    }
    uv_mutex_init(&b->mu);
    uv_cond_init(&b->cond);
    uv_async_init(srv->loop, &b->inbox, on_inbox);
    b->inbox.data = b;
    uv_timer_init(srv->loop, &b->tick);
    b->tick.data = b;
    b->handles_open = 2;
    b->tick_on = 1;
    b->started = srv_now_ns();
    srv->bus = b;
    srv->rig_events = (srv_rig_events){ on_held, on_released, on_changed };
    start_threads(b);
    srv_log("bus: stage \"%s\" on %s (grace %d s, replica id %s)", stage, cfg->bus, b->grace_s, b->id);
    uv_timer_start(&b->tick, on_tick, 500, 500);
    return 0;
}

static void handle_closed(uv_handle_t *h)
{
    srv_bus *b = h->data;
    b->handles_open--;
}

/* At most this long for the presence deletes at shutdown. */
#define DRAIN_MS 500

static void on_drain_timeout(uv_timer_t *t) { finish_close(t->data); }

/* Shutdown, in two steps so the loop never waits for the bus: this
 * replica's presence keys are deleted (the other replicas stop counting
 * its holders now, not at their expiry), then, once the bus thread has
 * worked its queue off or DRAIN_MS passed, everything stops. */
void srv_bus_close(srv_server *srv)
{
    srv_bus *b = srv->bus;
    if (!b || b->closing || b->drain_started) return;
    b->drain_started = 1;
    srv->rig_events = (srv_rig_events){ 0 };
    if (b->joined) {
        char key[KEY_MAX];
        for (srv_rig *r = srv->shared; r; r = r->next) {
            presence_key(b, key, sizeof key, r);
            enqueue(b, OUT_DELETE, B_PRESENCE, key, 0, NULL, 0);
        }
    }
    uv_mutex_lock(&b->mu);
    b->draining = 1;
    uv_cond_broadcast(&b->cond);
    uv_mutex_unlock(&b->mu);
    uv_timer_stop(&b->tick);
    uv_timer_start(&b->tick, on_drain_timeout, DRAIN_MS, 0);
}

static void finish_close(srv_bus *b)
{
    if (b->closing) return;
    uv_mutex_lock(&b->mu);
    b->stop = 1;
    uv_cond_broadcast(&b->cond);
    natsConnection *nc = b->nc;
    uv_mutex_unlock(&b->mu);
    /* Closing first fails any request still waiting (a put) at once, so
     * the threads end without their timeouts. */
    if (nc) natsConnection_Close(nc);
    if (b->threads_on) {
        uv_thread_join(&b->bus_thread);
        for (int i = 0; i < B_N; i++) uv_thread_join(&b->watch_thread[i]);
        b->threads_on = 0;
    }
    uv_mutex_lock(&b->mu);
    b->closing = 1;
    uv_mutex_unlock(&b->mu);
    uv_close((uv_handle_t *)&b->inbox, handle_closed);
    uv_close((uv_handle_t *)&b->tick, handle_closed);
    srv_log("bus: closed (%llu states published, %llu applied)", (unsigned long long)b->published,
            (unsigned long long)b->applied);
}

void srv_bus_free(srv_server *srv)
{
    srv_bus *b = srv->bus;
    if (!b) return;
    for (int i = 0; i < B_N; i++)
        if (b->kv[i]) kvStore_Destroy(b->kv[i]);
    if (b->js) jsCtx_Destroy(b->js);
    if (b->nc) natsConnection_Destroy(b->nc);
    natsOptions_Destroy(b->opts);
    /* libnats' own threads may still run a callback whose closure is b
     * (the closed handler, an acknowledgement): wait for them all before
     * b goes. The loop has ended; nothing else waits on this. */
    nats_CloseAndWait(2000);
    uv_mutex_lock(&b->mu);
    b->closing = 1;
    uv_mutex_unlock(&b->mu);
    for (out_item *o = b->out_head, *n; o; o = n) { n = o->next; free(o); }
    for (in_item *o = b->in_head, *n; o; o = n) { n = o->next; free(o); }
    uv_mutex_destroy(&b->mu);
    uv_cond_destroy(&b->cond);
    free(b->mirror);
    free(b->presence);
    free(b->seen);
    free(b);
    srv->bus = NULL;
}

/* ------------------------------------------------------------------ */
/* Readiness and metrics                                               */

int srv_bus_ready(const srv_server *srv) { return !srv->bus || srv->bus->joined; }

int srv_bus_remote_holders(const srv_server *srv, const srv_rig *rig)
{
    if (!srv->bus || !rig->instance[0]) return 0;
    return remote_holders(srv->bus, rig->subj->s->name, rig->instance);
}

char *srv_bus_metrics_text(const srv_server *srv)
{
    const srv_bus *b = srv->bus;
    if (!b) return NULL;
    size_t cap = 4096;
    char *t = malloc(cap);
    if (!t) return NULL;
    int n = snprintf(t, cap,
        "# HELP blush_bus_connected Whether the NATS bus is connected (1) or not (0).\n# TYPE blush_bus_connected gauge\n"
        "blush_bus_connected %d\n"
        "# HELP blush_bus_joined Whether the stage is joined: buckets there, current states read (/readyz).\n"
        "# TYPE blush_bus_joined gauge\nblush_bus_joined %d\n"
        "# HELP blush_bus_published_total States put in the stage's bucket and acknowledged.\n"
        "# TYPE blush_bus_published_total counter\nblush_bus_published_total %llu\n"
        "# HELP blush_bus_publish_failed_total State puts that failed (the bus was away; put again on return).\n"
        "# TYPE blush_bus_publish_failed_total counter\nblush_bus_publish_failed_total %llu\n"
        "# HELP blush_bus_republished_total Instances put again after the bus returned.\n"
        "# TYPE blush_bus_republished_total counter\nblush_bus_republished_total %llu\n"
        "# HELP blush_bus_applied_total States of other replicas applied here.\n"
        "# TYPE blush_bus_applied_total counter\nblush_bus_applied_total %llu\n"
        "# HELP blush_bus_echoes_total This replica's own states seen back on the watch.\n"
        "# TYPE blush_bus_echoes_total counter\nblush_bus_echoes_total %llu\n"
        "# HELP blush_bus_dropped_total Bus entries dropped, by reason (stale: older than the state held).\n"
        "# TYPE blush_bus_dropped_total counter\n"
        "blush_bus_dropped_total{reason=\"%s\"} %llu\nblush_bus_dropped_total{reason=\"%s\"} %llu\n"
        "blush_bus_dropped_total{reason=\"%s\"} %llu\n"
        "# HELP blush_bus_lag_seconds From a state's put in the bucket to its arrival here.\n"
        "# TYPE blush_bus_lag_seconds summary\nblush_bus_lag_seconds_sum %.9f\nblush_bus_lag_seconds_count %llu\n"
        "# HELP blush_bus_lag_last_seconds The last state's lag.\n# TYPE blush_bus_lag_last_seconds gauge\n"
        "blush_bus_lag_last_seconds %.9f\n"
        "# HELP blush_bus_lag_max_seconds The longest lag seen.\n# TYPE blush_bus_lag_max_seconds gauge\n"
        "blush_bus_lag_max_seconds %.9f\n"
        "# HELP blush_bus_reconnects_total Times the bus came back after a disconnection.\n"
        "# TYPE blush_bus_reconnects_total counter\nblush_bus_reconnects_total %llu\n"
        "# HELP blush_bus_subjects_loaded_total Subjects loaded because another replica announced them.\n"
        "# TYPE blush_bus_subjects_loaded_total counter\nblush_bus_subjects_loaded_total %llu\n"
        "# HELP blush_bus_instances_ended_total Instances ended after --bus-grace with no holder anywhere.\n"
        "# TYPE blush_bus_instances_ended_total counter\nblush_bus_instances_ended_total %llu\n"
        "# HELP blush_bus_watch_lost_total Bucket consumers lost with their NATS node (no heartbeat) and made afresh.\n"
        "# TYPE blush_bus_watch_lost_total counter\nblush_bus_watch_lost_total %llu\n",
        b->up, b->joined, (unsigned long long)b->published, (unsigned long long)b->publish_failed,
        (unsigned long long)b->republished, (unsigned long long)b->applied, (unsigned long long)b->own_echoes,
        drop_names[0], (unsigned long long)b->dropped[0], drop_names[1], (unsigned long long)b->dropped[1],
        drop_names[2], (unsigned long long)b->dropped[2], b->lag_sum, (unsigned long long)b->lag_count, b->lag_last,
        b->lag_max, (unsigned long long)b->reconnects, (unsigned long long)b->subjects_loaded,
        (unsigned long long)b->instances_ended, (unsigned long long)b->watch_lost);
    if (n < 0 || (size_t)n >= cap) { free(t); return NULL; }
    return t;
}
