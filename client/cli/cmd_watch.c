/* blush-client watch: subscribe to one or more contents of a rig, save the
 * frames (EXR for float data, PNG for 8-bit or as a preview), print one
 * line per frame with its state-to-frame latency. Reconnects on its own. */
#include <errno.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "bcli.h"
#include "rig.h"
#include "wire.h"

#define MAX_STREAMS 4

enum { SAVE_DEFAULT, SAVE_EXR, SAVE_PNG, SAVE_BOTH, SAVE_NONE };

typedef struct wstream {
    uint32_t id;
    int content, encoding;
    long frames;
    int have_range;
    float lo, hi;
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
    int user_range;
    float lo, hi;
    wstream s[MAX_STREAMS];
    int ns;
    uv_timer_t timer;
    bcli_signals sig;
    int done, rc;
    double t0, last_frame;
    double *lat_server, *lat_e2e;
    size_t nlat, caplat, ne2e, cape2e;
    float *fbuf;
    uint8_t *bbuf;
    size_t fcap, bcap;
    int reconnects;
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
        if (w->reconnects++ > 0) fprintf(stderr, "blush-client watch: reconnected; rig and streams restored\n");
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

static int ensure(void **p, size_t *cap, size_t need)
{
    if (need <= *cap) return 0;
    void *q = realloc(*p, need);
    if (!q) return -1;
    *p = q;
    *cap = need;
    return 0;
}

/* Writes the encoded bytes as they came (PNG, JPEG, EXR from the server). */
static int write_bytes(const char *path, const uint8_t *data, size_t n, rig_error *err)
{
    char tmp[4200];
    snprintf(tmp, sizeof tmp, "%s.tmp.%d", path, (int)getpid());
    FILE *f = fopen(tmp, "wb");
    if (!f) return rig_error_set(err, RIG_EIO, "%s: %s", tmp, strerror(errno));
    size_t k = fwrite(data, 1, n, f);
    if (fclose(f) != 0 || k != n) {
        remove(tmp);
        return rig_error_set(err, RIG_EIO, "%s: write failed", tmp);
    }
    if (rename(tmp, path) != 0) {
        remove(tmp);
        return rig_error_set(err, RIG_EIO, "%s: %s", path, strerror(errno));
    }
    return 0;
}

/* Decodes and saves one frame; returns 0 or -1 with err filled. `path`
 * receives the last file written (for the log line). */
static int save_frame(watch *w, wstream *s, const blush_client_frame *f, char *path, size_t plen, rig_error *err)
{
    path[0] = 0;
    const char *cname = blush_client_content_name(f->content);
    if (!cname) cname = "content";
    char base[4096];
    snprintf(base, sizeof base, "%s/%s_%06ld", w->out, cname, s->frames);
    int ch = wire_content_channels(f->content);
    int ss = wire_raw_sample_size(f->encoding);
    if (ss == 0) {
        const char *ext = f->encoding == BLUSH_CLIENT_ENC_PNG ? "png" : f->encoding == BLUSH_CLIENT_ENC_JPEG ? "jpg" : "exr";
        snprintf(path, plen, "%s.%s", base, ext);
        return write_bytes(path, f->data, f->size, err);
    }
    if (ch == 0) return rig_error_set(err, RIG_EFORMAT, "frame of unknown content %d", f->content);
    size_t npix = (size_t)f->width * (size_t)f->height, nval = npix * (size_t)ch;
    if (npix == 0 || f->size != nval * (size_t)ss)
        return rig_error_set(err, RIG_EFORMAT, "frame has %zu bytes for %dx%d %s %s (expected %zu)", f->size, f->width,
                             f->height, cname, blush_client_encoding_name(f->encoding), nval * (size_t)ss);
    if (f->encoding == BLUSH_CLIENT_ENC_U8) {
        snprintf(path, plen, "%s.png", base);
        return rig_png_write(path, f->width, f->height, ch, f->data, err);
    }
    /* Raw floats: to planar f32 for EXR, to 8 bits for a PNG preview. */
    if (ensure((void **)&w->fbuf, &w->fcap, nval * sizeof(float)) < 0)
        return rig_error_set(err, RIG_ENOMEM, "out of memory");
    float *v = w->fbuf;
    if (f->encoding == BLUSH_CLIENT_ENC_F32) {
        wire_get_f32s(v, f->data, nval);
    } else {
        for (size_t i = 0; i < nval; i++) v[i] = wire_f16_to_f32((uint16_t)(f->data[2 * i] | (f->data[2 * i + 1] << 8)));
    }
    int save = w->save == SAVE_DEFAULT ? SAVE_EXR : w->save;
    if (save == SAVE_EXR || save == SAVE_BOTH) {
        snprintf(path, plen, "%s.exr", base);
        int rc;
        if (ch == 1) {
            rig_exr_channel c1 = { "hemoglobin", v };
            rc = rig_exr_write(path, f->width, f->height, &c1, 1, f->encoding == BLUSH_CLIENT_ENC_F16, err);
        } else {
            if (ensure((void **)&w->bbuf, &w->bcap, nval * sizeof(float)) < 0)
                return rig_error_set(err, RIG_ENOMEM, "out of memory");
            float *pl = (float *)w->bbuf;
            for (size_t i = 0; i < npix; i++)
                for (int k = 0; k < 3; k++) pl[(size_t)k * npix + i] = v[i * 3 + (size_t)k];
            rig_exr_channel c3[3] = { { "B", pl + 2 * npix }, { "G", pl + npix }, { "R", pl } };
            rc = rig_exr_write(path, f->width, f->height, c3, 3, f->encoding == BLUSH_CLIENT_ENC_F16, err);
        }
        if (rc < 0) return rc;
    }
    if (save == SAVE_PNG || save == SAVE_BOTH) {
        uint8_t *px = malloc(nval);
        if (!px) return rig_error_set(err, RIG_ENOMEM, "out of memory");
        if (ch == 1) {
            /* Hemoglobin preview: a fixed range per stream (from --range or
             * the first frame) so brightness is comparable across frames. */
            if (!s->have_range) {
                if (w->user_range) {
                    s->lo = w->lo;
                    s->hi = w->hi;
                } else {
                    float mx = 0;
                    for (size_t i = 0; i < npix; i++)
                        if (v[i] > mx) mx = v[i];
                    s->lo = 0;
                    s->hi = mx > 0 ? mx * 1.5f : 1.0f;
                }
                s->have_range = 1;
            }
            float scale = 255.0f / (s->hi - s->lo);
            for (size_t i = 0; i < npix; i++) {
                float q = (v[i] - s->lo) * scale;
                px[i] = (uint8_t)(q <= 0 ? 0 : q >= 255 ? 255 : q + 0.5f);
            }
        } else if (f->content == BLUSH_CLIENT_CONTENT_ALBEDO) {
            for (size_t i = 0; i < nval; i++) px[i] = rig_linear_to_srgb8(v[i]);
        } else {
            for (size_t i = 0; i < nval; i++) {
                float q = v[i] * 255.0f;
                px[i] = (uint8_t)(q <= 0 ? 0 : q >= 255 ? 255 : q + 0.5f);
            }
        }
        snprintf(path, plen, "%s.png", base);
        int rc = rig_png_write(path, f->width, f->height, ch, px, err);
        free(px);
        if (rc < 0) return rc;
    }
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
    push_lat(&w->lat_server, &w->nlat, &w->caplat, server_ms);
    if (f->clock_synced) push_lat(&w->lat_e2e, &w->ne2e, &w->cape2e, e2e_ms);
    /* Latest wins: a seq gap means states no frame of this stream showed
     * (expected above --fps or when the reader falls behind). */
    blush_client_seq_stats_frame(&s->seq, f->state_seq, f->t_recv);
    char path[4200] = "";
    rig_error err = { 0 };
    int rc = 0;
    if (w->out && w->save != SAVE_NONE) rc = save_frame(w, s, f, path, sizeof path, &err);
    if (!w->quiet) {
        printf("frame %ld %s seq %u %dx%d %s %zu B latency server %.2f ms e2e ", w->total,
               blush_client_content_name(f->content) ? blush_client_content_name(f->content) : "?", f->state_seq,
               f->width, f->height, blush_client_encoding_name(f->encoding) ? blush_client_encoding_name(f->encoding) : "?",
               f->size, server_ms);
        if (f->clock_synced) printf("%.2f ms", e2e_ms);
        else printf("? ms");
        if (path[0] && rc == 0) printf(" -> %s", path);
        printf("\n");
        fflush(stdout);
    }
    s->frames++;
    w->total++;
    if (rc < 0) {
        bcli_error("watch: frame %ld: %s", w->total - 1, err.msg);
        finish(w, BCLI_FAIL);
        return;
    }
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
    (void)c;
    (void)stream;
    watch *w = user;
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
           "           [--out DIR] [--save exr|png|both|none]\n"
           "           [--range LO:HI] [--count N] [--duration S] [--idle-exit S] [--quiet]\n\n"
           "Subscribes to the rig's frames (several contents: a comma list) and prints one\n"
           "line per frame: state_seq, size, and its state-to-frame latency, server-side\n"
           "(t_ready - t_state) and end-to-end (receive time mapped into the server clock\n"
           "by PING/PONG, minus t_state). With --out, frames are saved as\n"
           "DIR/<content>_NNNNNN.<ext>: raw float frames as OpenEXR (--save exr, the\n"
           "default), as an 8-bit PNG preview (--save png; hemoglobin scaled from --range,\n"
           "default 0 to 1.5x the first frame's maximum) or both; u8 frames as PNG;\n"
           "PNG/JPEG/EXR encodings as they came. Default encoding: f16 for hemoglobin and\n"
           "albedo, png for frame. Survives server restarts (reconnects, restores the\n"
           "subscription). Stops after --count frames, --duration seconds, --idle-exit\n"
           "seconds without frames (after the first), or on SIGINT/SIGTERM (exit 0).\n"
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
            double lo = k == 0 ? -360 : k == 1 ? -89 : 0, hi = k == 0 ? 360 : k == 1 ? 89 : 100;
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
        } else if (!strcmp(a, "--range") && v) {
            const char *colon = strchr(v, ':');
            char lo[64];
            double dl, dh;
            if (!colon || (size_t)(colon - v) >= sizeof lo) return bcli_usage_error("watch", "--range \"%s\" is not LO:HI", v);
            memcpy(lo, v, (size_t)(colon - v));
            lo[colon - v] = 0;
            if (bcli_parse_double(lo, -1e30, 1e30, &dl) < 0 || bcli_parse_double(colon + 1, -1e30, 1e30, &dh) < 0 || !(dh > dl))
                return bcli_usage_error("watch", "--range \"%s\" is not LO:HI with LO < HI", v);
            w.user_range = 1;
            w.lo = (float)dl;
            w.hi = (float)dh;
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
            if (w.ns >= MAX_STREAMS) return bcli_usage_error("watch", "at most %d contents", MAX_STREAMS);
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
    if (w.out && mkdirs(w.out) < 0) {
        bcli_error("watch: cannot create %s: %s", w.out, strerror(errno));
        return BCLI_FAIL;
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
                                       .height = height, .max_fps = fps, .quality = quality,
                                       .has_camera = has_camera, .yaw_deg = cam[0], .pitch_deg = cam[1],
                                       .distance = cam[2] };
        blush_client_subscribe(w.c, rig, &sp, on_sub, &w, &w.s[i].id);
    }
    uv_timer_init(&loop, &w.timer);
    w.timer.data = &w;
    uv_timer_start(&w.timer, on_tick, 50, 50);
    bcli_signals_start(&loop, &w.sig, on_signal, &w);
    w.t0 = bcli_now_s();
    bcli_drain(&loop);
    uv_loop_close(&loop);

    double el = bcli_now_s() - w.t0;
    uint64_t dropped = 0, dropped_rc = 0;
    for (int i = 0; i < w.ns; i++) {
        dropped += w.s[i].seq.dropped;
        dropped_rc += w.s[i].seq.dropped_reconnect;
    }
    /* A state-only watch has no frame latencies: qsort must not see NULL. */
    if (w.nlat) qsort(w.lat_server, w.nlat, sizeof(double), cmp_d);
    if (w.ne2e) qsort(w.lat_e2e, w.ne2e, sizeof(double), cmp_d);
    fprintf(stderr,
            "blush-client watch: %ld frames in %.1f s (%.1f fps); latency server p50 %.2f p99 %.2f ms, "
            "end-to-end p50 %.2f p99 %.2f ms; %llu states skipped (state_seq gaps), %llu across reconnects\n",
            w.total, el, el > 0 ? (double)w.total / el : 0.0, pct(w.lat_server, w.nlat, 50), pct(w.lat_server, w.nlat, 99),
            pct(w.lat_e2e, w.ne2e, 50), pct(w.lat_e2e, w.ne2e, 99), (unsigned long long)dropped,
            (unsigned long long)dropped_rc);
    free(w.lat_server);
    free(w.lat_e2e);
    free(w.fbuf);
    free(w.bbuf);
    return w.rc;
}
