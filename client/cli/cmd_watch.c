/* blush-client watch: subscribe to one or more contents of a rig, save the
 * frames (EXR for float data, PNG for 8-bit or as a preview; on a worker
 * thread, numbered in the folder and indexed, watch_writer.c), print one
 * line per frame with its state-to-frame latency. Reconnects on its own. */
#include <errno.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "bcli.h"
#include "rig.h"
#include "watch_writer.h"
#include "wire.h"

#define MAX_STREAMS 5 /* four asked for, and the index's hidden state stream */

enum { SAVE_DEFAULT, SAVE_EXR, SAVE_PNG, SAVE_BOTH, SAVE_NONE };

typedef struct wstream {
    uint32_t id;
    int content, encoding;
    long frames;
    int hidden; /* the state stream --out adds for the index: not printed, not counted */
    /* The first frame of a subscription shows the state the rig already
     * had, whose t_state may be long past: its latency is timed from the
     * SUBSCRIBE (client clock) and kept out of the state-to-frame figures. */
    uint64_t t_sub;
    int first_pending;
    blush_client_seq_stats seq; /* drops per docs/CLIENT.md "Frames dropped" */
} wstream;

typedef struct watch {
    blush_client *c;
    uv_loop_t *loop;
    char target[140];
    const char *out;
    int save;
    int quiet;
    long count, total;
    double duration, idle_exit;
    double lo, hi; /* hemoglobin preview range */
    wstream s[MAX_STREAMS];
    int ns;
    uv_timer_t timer;
    bcli_signals sig;
    int done, rc;
    double t0, last_frame;
    double *lat_server, *lat_e2e, *lat_first;
    size_t nlat, caplat, ne2e, cape2e, nfirst, capfirst;
    int reconnects;
    watch_writer ww;
    int writing;
    int folder_mode; /* WW_FOLDER_* */
    int keep_all, paused;
    long pauses;     /* times reading paused for the disk (--keep-all) */
} watch;

static void finish(watch *w, int rc)
{
    if (w->done) return;
    w->done = 1;
    w->rc = rc;
    uv_timer_stop(&w->timer);
    uv_close((uv_handle_t *)&w->timer, NULL);
    bcli_signals_stop(&w->sig);
    blush_client_destroy(w->c);
}

static void on_signal(void *user) { finish(user, BCLI_OK); }

static void on_tick(uv_timer_t *t)
{
    watch *w = t->data;
    double now = bcli_now_s();
    if (w->writing) { /* a failed write ends the watch (the message is printed at the end) */
        ww_stats ws;
        ww_stats_get(&w->ww, &ws, NULL, 0);
        if (ws.failed) {
            finish(w, BCLI_FAIL);
            return;
        }
    }
    /* --keep-all: reading resumes once the disk has caught up by half. */
    if (w->paused && ww_half_empty(&w->ww)) {
        blush_client_pause_reading(w->c, 0);
        w->paused = 0;
    }
    if (w->paused) w->last_frame = now; /* no frames while we do not read: not idle */
    if (w->duration > 0 && now - w->t0 >= w->duration) finish(w, BCLI_OK);
    else if (w->idle_exit > 0 && w->total > 0 && now - w->last_frame >= w->idle_exit) finish(w, BCLI_OK);
}

static void on_event(blush_client *c, blush_client_event ev, const blush_client_error *e, void *user)
{
    (void)c;
    watch *w = user;
    if (ev == BLUSH_CLIENT_EV_DISCONNECTED) {
        for (int i = 0; i < w->ns; i++) blush_client_seq_stats_reconnect(&w->s[i].seq);
        fprintf(stderr, "blush-client watch: %s; reconnecting\n", e ? e->msg : "disconnected");
    } else if (ev == BLUSH_CLIENT_EV_READY) {
        if (w->reconnects++ > 0) {
            fprintf(stderr, "blush-client watch: reconnected; rig and streams restored\n");
            /* The library subscribes again now: a new first frame. */
            for (int i = 0; i < w->ns; i++) {
                w->s[i].t_sub = blush_client_now();
                w->s[i].first_pending = 1;
            }
        }
    } else if (ev == BLUSH_CLIENT_EV_STOPPED || ev == BLUSH_CLIENT_EV_RESTORE_FAILED) {
        bcli_error("watch %s: %s", w->target, e ? e->msg : "stopped");
        finish(w, BCLI_FAIL);
    }
}

static int push_lat(double **arr, size_t *n, size_t *cap, double v)
{
    if (*n == *cap) {
        size_t nc = *cap ? *cap * 2 : 1024;
        double *p = realloc(*arr, nc * sizeof *p);
        if (!p) return -1;
        *arr = p;
        *cap = nc;
    }
    (*arr)[(*n)++] = v;
    return 0;
}

static void on_frame(blush_client *c, const blush_client_frame *f, void *user)
{
    (void)c;
    watch *w = user;
    if (w->done) return;
    wstream *s = NULL;
    for (int i = 0; i < w->ns; i++)
        if (w->s[i].id == f->stream) s = &w->s[i];
    if (!s) return;
    w->last_frame = bcli_now_s();
    double server_ms = ((double)f->t_ready - (double)f->t_state) / 1e6;
    double e2e_ms = ((double)f->t_recv_server - (double)f->t_state) / 1e6;
    int first = s->first_pending;
    double first_ms = first ? ((double)f->t_recv - (double)s->t_sub) / 1e6 : 0;
    s->first_pending = 0;
    if (first) {
        push_lat(&w->lat_first, &w->nfirst, &w->capfirst, first_ms);
    } else {
        push_lat(&w->lat_server, &w->nlat, &w->caplat, server_ms);
        if (f->clock_synced) push_lat(&w->lat_e2e, &w->ne2e, &w->cape2e, e2e_ms);
    }
    /* Latest wins: a seq gap means states no frame of this stream showed
     * (expected above --fps or when the reader falls behind). */
    blush_client_seq_stats_frame(&s->seq, f->state_seq, f->t_recv);
    int queued = 0, dropped = 0;
    if (w->writing) {
        int save = w->save == SAVE_BOTH ? WW_SAVE_EXR | WW_SAVE_PNG : w->save == SAVE_PNG ? WW_SAVE_PNG : WW_SAVE_EXR;
        /* Copied and queued; the worker names, writes and indexes it.
         * Never waits for the disk: with --keep-all a full queue stops
         * the reading instead (the server's latest-wins skips states
         * meanwhile), and the frames already read still go in. */
        dropped = ww_push(&w->ww, f, (uint32_t)w->reconnects, save, w->lo, w->hi, w->keep_all);
        queued = !dropped;
        if (w->keep_all && !w->paused && ww_full(&w->ww)) {
            blush_client_pause_reading(w->c, 1);
            w->paused = 1;
            w->pauses++;
        }
    }
    if (!w->quiet) {
        printf("frame %ld %s seq %u %dx%d %s %zu B ", w->total,
               blush_client_content_name(f->content) ? blush_client_content_name(f->content) : "?", f->state_seq,
               f->width, f->height, blush_client_encoding_name(f->encoding) ? blush_client_encoding_name(f->encoding) : "?",
               f->size);
        if (first) printf("first frame %.2f ms after SUBSCRIBE", first_ms);
        else if (f->clock_synced) printf("latency server %.2f ms e2e %.2f ms", server_ms, e2e_ms);
        else printf("latency server %.2f ms e2e ? ms", server_ms);
        if (queued) printf(" -> %s", w->out);
        else if (dropped) printf(" (not saved: the disk is behind)");
        printf("\n");
        fflush(stdout);
    }
    s->frames++;
    w->total++;
    if (w->count > 0 && w->total >= w->count) finish(w, BCLI_OK);
}

/* --content state (protocol 1.1): one JSON object per STATE on stdout,
 * with what the rig applies (weights after every rule) and its curves. */
static void on_state(blush_client *c, const blush_client_state_msg *st, void *user)
{
    (void)c;
    watch *w = user;
    if (w->done) return;
    wstream *s = NULL;
    for (int i = 0; i < w->ns; i++)
        if (w->s[i].id == st->stream) s = &w->s[i];
    if (!s) return;
    /* The index's state column: "anger=0.5 fear=0.1 g=1", by connection
     * and seq (a restarted server counts seqs from 0 again). */
    if (w->writing) {
        char t[1024];
        size_t n = 0, cap = sizeof t;
        t[0] = 0;
        for (int i = 0; i < st->applied.n && n < cap; i++)
            if (st->applied.weights[i] != 0)
                n += (size_t)snprintf(t + n, cap - n, "%s=%.4g ", st->applied.names[i], (double)st->applied.weights[i]);
        if (n < cap) snprintf(t + n, cap - n, "g=%.4g", (double)st->applied.global_scale);
        ww_state(&w->ww, (uint32_t)w->reconnects, st->state_seq, t, st->has_timecode, st->timecode_ns);
    }
    if (s->hidden) return;
    w->last_frame = bcli_now_s();
    double e2e_ms = ((double)st->t_recv_server - (double)st->t_state) / 1e6;
    blush_client_seq_stats_frame(&s->seq, st->state_seq, st->t_recv);
    if (!w->quiet) {
        printf("{\"seq\":%u,\"t_state\":%llu,\"latency_ms\":%.3f,\"global_scale\":%.9g,\"weights\":{", st->state_seq,
               (unsigned long long)st->t_state, e2e_ms, (double)st->applied.global_scale);
        for (int i = 0; i < st->applied.n; i++)
            printf("%s\"%s\":%.9g", i ? "," : "", st->applied.names[i], (double)st->applied.weights[i]);
        printf("},\"curves\":{");
        for (int i = 0; i < st->curves.n; i++)
            printf("%s\"%s\":%.9g", i ? "," : "", st->curves.names[i], (double)st->curves.values[i]);
        printf("}}\n");
        fflush(stdout);
    }
    s->frames++;
    w->total++;
    if (w->count > 0 && w->total >= w->count) finish(w, BCLI_OK);
}

static void on_sub(blush_client *c, int status, const blush_client_error *e, uint32_t stream,
                   const blush_client_sub_params *p, void *user)
{
    watch *w = user;
    for (int i = 0; i < w->ns; i++)
        if (w->s[i].hidden && w->s[i].id == stream) {
            /* A 1.0 server has no state stream: the index's state column
             * says so, nothing else changes. */
            if (status < 0) {
                const blush_client_welcome *wel = blush_client_welcome_info(c);
                char why[200];
                if (wel && wel->major == 1 && wel->minor == 0)
                    snprintf(why, sizeof why, "the server speaks protocol 1.0, which sends no states");
                else
                    snprintf(why, sizeof why, "the server refused the state stream: %.150s",
                             e ? e->msg : blush_client_strerror(status));
                ww_states_unavailable(&w->ww, why);
                w->s[i].id = 0;
            } else {
                ww_states_fps(&w->ww, p->max_fps);
            }
            return;
        }
    if (status < 0) {
        bcli_error("watch %s: %s", w->target, e ? e->msg : blush_client_strerror(status));
        finish(w, BCLI_FAIL);
        return;
    }
    if (p->content == BLUSH_CLIENT_CONTENT_STATE)
        fprintf(stderr, "blush-client watch: subscribed state at most %d a second\n", p->max_fps);
    else
        fprintf(stderr, "blush-client watch: subscribed %s %s %dx%d at most %d fps\n",
                blush_client_content_name(p->content), blush_client_encoding_name(p->encoding), p->width, p->height,
                p->max_fps);
}

static void on_open(blush_client *c, int status, const blush_client_error *e, uint32_t rig,
                    const blush_client_rig_info *info, void *user)
{
    (void)c;
    (void)rig;
    (void)info;
    watch *w = user;
    if (status < 0) {
        bcli_error("watch %s: %s", w->target, e ? e->msg : blush_client_strerror(status));
        finish(w, BCLI_FAIL);
    }
}

static int cmp_d(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return x < y ? -1 : x > y;
}

static double pct(const double *v, size_t n, double p)
{
    if (!n) return NAN;
    size_t k = (size_t)ceil(p / 100.0 * (double)n);
    if (k < 1) k = 1;
    return v[k - 1];
}

static int mkdirs(const char *path)
{
    char buf[4096];
    snprintf(buf, sizeof buf, "%s", path);
    for (char *p = buf + 1; *p; p++) {
        if (*p != '/') continue;
        *p = 0;
        if (mkdir(buf, 0777) < 0 && errno != EEXIST) return -1;
        *p = '/';
    }
    if (mkdir(buf, 0777) < 0 && errno != EEXIST) return -1;
    return 0;
}

static void help(void)
{
    printf("usage: blush-client [--connect HOST:PORT] watch SUBJECT[/INSTANCE]\n"
           "           --content hemoglobin|albedo|frame|state[,...] [--encoding f32|f16|u8|png|jpeg|exr]\n"
           "           [--size WxH] [--fps N] [--quality Q] [--yaw DEG] [--pitch DEG] [--distance M]\n"
           "           [--out DIR [--append|--overwrite] [--keep-all]] [--save exr|png|both|none]\n"
           "           [--preview-range LO:HI] [--count N] [--duration S] [--idle-exit S] [--quiet]\n\n"
           "Subscribes to the rig's frames (several contents: a comma list) and prints one\n"
           "line per frame: state_seq, size, and its state-to-frame latency, server-side\n"
           "(t_ready - t_state) and end-to-end (receive time mapped into the server clock\n"
           "by PING/PONG, minus t_state). With --out, frames are saved as\n"
           "DIR/<content>_<number, 6 digits>.<ext>, numbered in the folder (the contents\n"
           "of one state share the number), and DIR/index.csv gets a row per saved frame:\n"
           "frame,watcher,seq,content,state,t_state_ns,t_ready_ns,t_recv_ns,timecode_ns,files\n"
           "(state: the weights the rig applied, from a protocol 1.1 server, or \"unknown:\n"
           "why\"; timecode_ns: the Live Link timecode the state carried, 1.2, else empty).\n"
           "A folder with files in it is refused unless --append (numbering goes on) or\n"
           "--overwrite (watch's frames and index there are removed first); several watch\n"
           "processes may share a folder (a lock file, DIR/.blush-watch). Raw float frames\n"
           "are saved as OpenEXR (--save exr, the default; header attributes blush:seq,\n"
           "blush:state, blush:t_state, blush:frame, blush:timecode), as an 8-bit PNG preview (--save\n"
           "png; hemoglobin in the colour map of docs/MODEL.md section 7, Chd\n"
           "0..0.08 or --preview-range LO:HI, with a colour bar) or both; u8 frames as\n"
           "PNG; PNG/JPEG/EXR encodings as they came. Files are written by a worker\n"
           "thread with a queue of 64 frames: when the disk falls behind, frames are not\n"
           "saved (still printed) and counted in the summary. --keep-all saves every frame\n"
           "received instead: reading pauses while the queue is full, and the server skips\n"
           "states meanwhile (latest wins). The summary counts states skipped by\n"
           "latest-wins and frames skipped by the disk apart. Default encoding: f16 for\n"
           "hemoglobin and albedo, png for frame. Survives server restarts (reconnects,\n"
           "restores the subscription). Stops after --count frames, --duration seconds,\n"
           "--idle-exit seconds without frames (after the first), or on SIGINT/SIGTERM\n"
           "(exit 0).\n"
           "--content state (protocol 1.1) prints one JSON line per state the rig\n"
           "applies: {\"seq\":N,\"t_state\":NS,\"latency_ms\":MS,\"global_scale\":G,\n"
           "\"weights\":{basis:w,...},\"curves\":{name:v,...}} (weights after every rule:\n"
           "normalisation, curve-derived emotions; curves empty when the rig has none).\n");
}

int bcli_watch_main(int argc, char **argv)
{
    if (bcli_wants_help(argc, argv)) {
        help();
        return BCLI_OK;
    }
    watch w;
    memset(&w, 0, sizeof w);
    w.lo = RIG_HEMO_COLOUR_LO;
    w.hi = RIG_HEMO_COLOUR_HI;
    const char *target = NULL, *contents = NULL;
    int encoding = 0, width = 0, height = 0, fps = 0, quality = 0, has_camera = 0;
    float cam[3] = { 0, 0, 0 };
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        const char *v = i + 1 < argc ? argv[i + 1] : NULL;
        long l;
        double d;
        if (!strcmp(a, "--content") && v) { contents = v; i++; }
        else if (!strcmp(a, "--encoding") && v) {
            if (!(encoding = blush_client_encoding_parse(v)))
                return bcli_usage_error("watch", "--encoding \"%s\" is not f32, f16, u8, png, jpeg or exr", v);
            i++;
        } else if (!strcmp(a, "--size") && v) {
            if (bcli_parse_size(v, &width, &height) < 0) return bcli_usage_error("watch", "--size \"%s\" is not WxH", v);
            i++;
        } else if (!strcmp(a, "--fps") && v) {
            if (bcli_parse_int(v, 0, 65535, &l) < 0) return bcli_usage_error("watch", "--fps \"%s\" is not 0..65535", v);
            fps = (int)l;
            i++;
        } else if ((!strcmp(a, "--yaw") || !strcmp(a, "--pitch") || !strcmp(a, "--distance")) && v) {
            char *end;
            double d = strtod(v, &end);
            int k = a[2] == 'y' ? 0 : a[2] == 'p' ? 1 : 2;
            double hi = k == 0 ? RIG_CAMERA_YAW_MAX_DEG : k == 1 ? RIG_CAMERA_PITCH_MAX_DEG : RIG_CAMERA_DISTANCE_MAX_M;
            double lo = k == 2 ? 0.0 : -hi;
            if (*v == 0 || *end || !(d >= lo && d <= hi))
                return bcli_usage_error("watch", "%s \"%s\" must be a number in [%g, %g]", a, v, lo, hi);
            cam[k] = (float)d;
            has_camera = 1;
            i++;
        } else if (!strcmp(a, "--quality") && v) {
            if (bcli_parse_int(v, 1, 100, &l) < 0) return bcli_usage_error("watch", "--quality \"%s\" is not 1..100", v);
            quality = (int)l;
            i++;
        } else if (!strcmp(a, "--out") && v) { w.out = v; i++; }
        else if (!strcmp(a, "--save") && v) {
            if (!strcmp(v, "exr")) w.save = SAVE_EXR;
            else if (!strcmp(v, "png")) w.save = SAVE_PNG;
            else if (!strcmp(v, "both")) w.save = SAVE_BOTH;
            else if (!strcmp(v, "none")) w.save = SAVE_NONE;
            else return bcli_usage_error("watch", "--save \"%s\" is not exr, png, both or none", v);
            i++;
        } else if ((!strcmp(a, "--preview-range") || !strcmp(a, "--range")) && v) {
            /* --range: the old name, kept for scripts. */
            if (rig_hemoglobin_range_parse(v, &w.lo, &w.hi) < 0)
                return bcli_usage_error("watch", "%s \"%s\" is not LO:HI with LO < HI", a, v);
            i++;
        } else if (!strcmp(a, "--count") && v) {
            if (bcli_parse_int(v, 1, 1L << 40, &w.count) < 0) return bcli_usage_error("watch", "--count \"%s\" is not a positive count", v);
            i++;
        } else if (!strcmp(a, "--duration") && v) {
            if (bcli_parse_double(v, 0.01, 1e7, &d) < 0) return bcli_usage_error("watch", "--duration \"%s\" is not seconds", v);
            w.duration = d;
            i++;
        } else if (!strcmp(a, "--idle-exit") && v) {
            if (bcli_parse_double(v, 0.01, 1e7, &d) < 0) return bcli_usage_error("watch", "--idle-exit \"%s\" is not seconds", v);
            w.idle_exit = d;
            i++;
        } else if (!strcmp(a, "--quiet")) w.quiet = 1;
        else if (!strcmp(a, "--append")) {
            if (w.folder_mode == WW_FOLDER_OVERWRITE) return bcli_usage_error("watch", "--append and --overwrite: choose one");
            w.folder_mode = WW_FOLDER_APPEND;
        } else if (!strcmp(a, "--overwrite")) {
            if (w.folder_mode == WW_FOLDER_APPEND) return bcli_usage_error("watch", "--append and --overwrite: choose one");
            w.folder_mode = WW_FOLDER_OVERWRITE;
        } else if (!strcmp(a, "--keep-all")) w.keep_all = 1;
        else if (a[0] == '-') return bcli_usage_error("watch", "unknown option \"%s\"", a);
        else if (!target) target = a;
        else return bcli_usage_error("watch", "unexpected argument \"%s\"", a);
    }
    char subject[BLUSH_CLIENT_SUBJECT_MAX], instance[BLUSH_CLIENT_SUBJECT_MAX];
    if (!target) return bcli_usage_error("watch", "missing SUBJECT[/INSTANCE]");
    if (bcli_parse_target(target, subject, instance) < 0)
        return bcli_usage_error("watch", "\"%s\" is not SUBJECT[/INSTANCE]", target);
    snprintf(w.target, sizeof w.target, "%s", target);
    if (!contents) return bcli_usage_error("watch", "missing --content");
    {
        char list[128];
        snprintf(list, sizeof list, "%s", contents);
        for (char *tok = strtok(list, ","); tok; tok = strtok(NULL, ",")) {
            int ct = blush_client_content_parse(tok);
            if (!ct) return bcli_usage_error("watch", "--content \"%s\" is not hemoglobin, albedo, frame or state", tok);
            if (w.ns >= MAX_STREAMS - 1) return bcli_usage_error("watch", "at most %d contents", MAX_STREAMS);
            w.s[w.ns].content = ct;
            if (ct == BLUSH_CLIENT_CONTENT_STATE) { /* no encoding: STATE messages */
                w.s[w.ns].encoding = 0;
                w.ns++;
                continue;
            }
            int enc = encoding ? encoding : ct == BLUSH_CLIENT_CONTENT_FRAME ? BLUSH_CLIENT_ENC_PNG : BLUSH_CLIENT_ENC_F16;
            if (!wire_combo_supported(ct, enc))
                return bcli_usage_error("watch", "content %s cannot be sent as %s (PROTOCOL.md)", tok,
                                        blush_client_encoding_name(enc));
            w.s[w.ns].encoding = enc;
            w.ns++;
        }
    }
    if (!w.out && (w.folder_mode || w.keep_all))
        return bcli_usage_error("watch", "%s needs --out DIR",
                                w.keep_all ? "--keep-all" : w.folder_mode == WW_FOLDER_APPEND ? "--append" : "--overwrite");
    if (w.out && mkdirs(w.out) < 0) {
        bcli_error("watch: cannot create %s: %s", w.out, strerror(errno));
        return BCLI_FAIL;
    }
    if (w.out && w.save != SAVE_NONE) {
        int has_state = 0;
        for (int i = 0; i < w.ns; i++) has_state |= w.s[i].content == BLUSH_CLIENT_CONTENT_STATE;
        int has_frames = 0;
        for (int i = 0; i < w.ns; i++) has_frames |= w.s[i].content != BLUSH_CLIENT_CONTENT_STATE;
        (void)has_state;
        if (has_frames) {
            char e[4600];
            int rc = ww_start(&w.ww, w.out, w.folder_mode, WW_QUEUE_FRAMES, WW_QUEUE_BYTES, e, sizeof e);
            if (rc == -2) return bcli_usage_error("watch", "%s", e);
            if (rc < 0) {
                bcli_error("watch: %s", e);
                return BCLI_FAIL;
            }
            w.writing = 1;
            /* The index's state column: its own state stream at the
             * server's highest rate (max_fps 0), whatever --fps the frames
             * have, so that the state a frame names has come (a stream at
             * the frames' rate sends other seqs than the frames show). */
            w.s[w.ns].content = BLUSH_CLIENT_CONTENT_STATE;
            w.s[w.ns].hidden = 1;
            w.ns++;
            if (w.keep_all)
                fprintf(stderr, "blush-client watch: --keep-all: every frame received is saved; when the disk falls "
                                "behind, reading pauses and the server skips states meanwhile (latest wins; counted "
                                "at the end)\n");
        }
    }
    uv_loop_t loop;
    uv_loop_init(&loop);
    w.loop = &loop;
    blush_client_config cfg;
    bcli_config(&cfg);
    cfg.on_event = on_event;
    cfg.on_frame = on_frame;
    cfg.on_state = on_state;
    cfg.user = &w;
    blush_client_error err;
    if (blush_client_create(&loop, &cfg, &w.c, &err) < 0) {
        bcli_error("%s", err.msg);
        uv_loop_close(&loop);
        return BCLI_FAIL;
    }
    uint32_t rig = 0;
    blush_client_open(w.c, subject, instance, on_open, &w, &rig);
    for (int i = 0; i < w.ns; i++) {
        blush_client_sub_params sp = { .content = w.s[i].content, .encoding = w.s[i].encoding, .width = width,
                                       .height = height, .max_fps = w.s[i].hidden ? 0 : fps, .quality = quality,
                                       .has_camera = has_camera, .yaw_deg = cam[0], .pitch_deg = cam[1],
                                       .distance = cam[2] };
        w.s[i].t_sub = blush_client_now();
        w.s[i].first_pending = 1;
        blush_client_subscribe(w.c, rig, &sp, on_sub, &w, &w.s[i].id);
    }
    uv_timer_init(&loop, &w.timer);
    w.timer.data = &w;
    uv_timer_start(&w.timer, on_tick, 50, 50);
    bcli_signals_start(&loop, &w.sig, on_signal, &w);
    w.t0 = bcli_now_s();
    bcli_drain(&loop);
    uv_loop_close(&loop);
    double el = bcli_now_s() - w.t0; /* the stream's time, not the drain's */
    ww_stats ws = { 0 };
    char werr[1200] = "";
    if (w.writing) {
        int left = ww_pending(&w.ww);
        /* The signal handlers are gone: a second Ctrl-C ends the program
         * at once, and every file already written is whole (temporary
         * names renamed into place, index rows flushed one by one). */
        if (left > 0)
            fprintf(stderr, "blush-client watch: writing %d queued frame%s (Ctrl-C again to leave them)\n", left,
                    left == 1 ? "" : "s");
        ww_stop(&w.ww); /* writes what is still queued */
        ww_stats_get(&w.ww, &ws, werr, sizeof werr);
    }

    uint64_t dropped = 0, dropped_rc = 0;
    for (int i = 0; i < w.ns; i++) {
        if (w.s[i].hidden) continue;
        dropped += w.s[i].seq.dropped;
        dropped_rc += w.s[i].seq.dropped_reconnect;
    }
    if (w.nlat) qsort(w.lat_server, w.nlat, sizeof(double), cmp_d);
    if (w.ne2e) qsort(w.lat_e2e, w.ne2e, sizeof(double), cmp_d);
    if (w.nfirst) qsort(w.lat_first, w.nfirst, sizeof(double), cmp_d);
    /* Percentiles of nothing are not numbers: say what there is. */
    char lat[240];
    if (w.nlat == 0 && w.nfirst == 0) snprintf(lat, sizeof lat, "no frames, so no latency");
    else if (w.nlat == 0)
        snprintf(lat, sizeof lat, "first frame %.2f ms after SUBSCRIBE (p50 of %zu); no later frame, so no "
                 "state-to-frame latency", pct(w.lat_first, w.nfirst, 50), w.nfirst);
    else if (w.ne2e == 0)
        snprintf(lat, sizeof lat, "latency server p50 %.2f p99 %.2f ms, end-to-end not measured (no PONG yet)",
                 pct(w.lat_server, w.nlat, 50), pct(w.lat_server, w.nlat, 99));
    else
        snprintf(lat, sizeof lat, "latency server p50 %.2f p99 %.2f ms, end-to-end p50 %.2f p99 %.2f ms",
                 pct(w.lat_server, w.nlat, 50), pct(w.lat_server, w.nlat, 99), pct(w.lat_e2e, w.ne2e, 50),
                 pct(w.lat_e2e, w.ne2e, 99));
    if (w.nlat > 0 && w.nfirst > 0) {
        size_t n = strlen(lat);
        snprintf(lat + n, sizeof lat - n, "; first frame %.2f ms after SUBSCRIBE (p50 of %zu)",
                 pct(w.lat_first, w.nfirst, 50), w.nfirst);
    }
    fprintf(stderr, "blush-client watch: %ld frames in %.1f s (%.1f fps); %s\n", w.total, el,
            el > 0 ? (double)w.total / el : 0.0, lat);
    /* The two ways a state goes without a saved frame, apart: the
     * server's latest-wins (no frame showed it: expected above --fps) and
     * this side's disk (a frame came but was not saved). */
    fprintf(stderr,
            "blush-client watch: skipped: %llu states by latest-wins (state_seq gaps; %llu more across reconnects)",
            (unsigned long long)dropped, (unsigned long long)dropped_rc);
    if (w.writing)
        fprintf(stderr, ", %llu frames by the disk (not saved)%s", (unsigned long long)ws.dropped,
                w.keep_all ? " with --keep-all" : "");
    fprintf(stderr, "\n");
    if (w.writing) {
        char nums[80] = "";
        if (ws.written)
            snprintf(nums, sizeof nums, ", numbers %06lld..%06lld", ws.first_number, ws.last_number);
        char how[160];
        if (w.keep_all)
            snprintf(how, sizeof how, "--keep-all: reading paused %ld time%s for the disk; at most %d waited", w.pauses,
                     w.pauses == 1 ? "" : "s", ws.queue_max);
        else
            snprintf(how, sizeof how, "the disk was behind; queue of %d frames, at most %d waited",
                     w.ww.max_frames, ws.queue_max);
        fprintf(stderr,
                "blush-client watch: saved %llu frames (%llu files%s) in %s, index %s/index.csv; %llu not saved "
                "(%s); %llu rows with state unknown\n",
                (unsigned long long)ws.written, (unsigned long long)ws.files, nums, w.out, w.out,
                (unsigned long long)ws.dropped, how, (unsigned long long)ws.unknown_state);
        if (ws.failed) {
            bcli_error("watch: %s", werr);
            if (w.rc == BCLI_OK) w.rc = BCLI_FAIL;
        }
    }
    free(w.lat_server);
    free(w.lat_e2e);
    free(w.lat_first);
    return w.rc;
}
