/* The disk writer of blush-client watch --out (watch_writer.h). */
#include "watch_writer.h"

#include <errno.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "rig.h"
#include "wire.h"

/* How long a row waits for a STATE that is on its way: one state stream
 * period at 4 fps, far above loopback delays. */
#define WW_STATE_WAIT_MS 250

struct ww_job {
    ww_job *next;
    int content, encoding, width, height, save;
    uint32_t seq;
    uint64_t t_state, t_ready, t_recv;
    double lo, hi;
    char state[1024];
    size_t size;
    uint8_t data[]; /* the frame's payload, copied */
};

void ww_name(const watch_writer *w, int content, uint32_t seq, char *buf, size_t len)
{
    const char *cname = blush_client_content_name(content);
    snprintf(buf, len, "%s/%s_%06u", w->dir, cname ? cname : "content", seq);
}

/* Encoded bytes as they came, via a temporary name renamed into place so
 * a reader never sees half a file. */
static int write_bytes(const char *path, const uint8_t *data, size_t n, rig_error *err)
{
    char tmp[4400];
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

/* Saves one frame; the file names go into `files` (';'-separated). */
static int save_job(watch_writer *w, const ww_job *j, char *files, size_t flen, rig_error *err)
{
    files[0] = 0;
    char base[4000];
    ww_name(w, j->content, j->seq, base, sizeof base);
    int slot = j->content & 7;
    if ((long long)j->seq <= w->last_seq[slot]) {
        /* A seq this run saved already (a reconnect shows the last state
         * again; a restarted server counts from 0): a suffix, never an
         * overwrite of this run's files. */
        char probe[4000];
        for (int k = 2; k < 100000; k++) {
            if (snprintf(probe, sizeof probe, "%s-%d", base, k) >= (int)sizeof probe) break;
            char any[4100];
            snprintf(any, sizeof any, "%s.exr", probe);
            int taken = access(any, F_OK) == 0;
            snprintf(any, sizeof any, "%s.png", probe);
            taken |= access(any, F_OK) == 0;
            snprintf(any, sizeof any, "%s.jpg", probe);
            taken |= access(any, F_OK) == 0;
            if (!taken) break;
        }
        memcpy(base, probe, sizeof base);
    } else {
        w->last_seq[slot] = j->seq;
    }
    char path[4100];
    const char *cname = blush_client_content_name(j->content);
    int ch = wire_content_channels(j->content);
    int ss = wire_raw_sample_size(j->encoding);
    if (ss == 0) {
        const char *ext = j->encoding == BLUSH_CLIENT_ENC_PNG ? "png" : j->encoding == BLUSH_CLIENT_ENC_JPEG ? "jpg" : "exr";
        snprintf(path, sizeof path, "%s.%s", base, ext);
        snprintf(files, flen, "%s", path);
        return write_bytes(path, j->data, j->size, err);
    }
    if (ch == 0) return rig_error_set(err, RIG_EFORMAT, "frame of unknown content %d", j->content);
    size_t npix = (size_t)j->width * (size_t)j->height, nval = npix * (size_t)ch;
    if (npix == 0 || j->size != nval * (size_t)ss)
        return rig_error_set(err, RIG_EFORMAT, "frame has %zu bytes for %dx%d %s %s (expected %zu)", j->size, j->width,
                             j->height, cname ? cname : "?", blush_client_encoding_name(j->encoding), nval * (size_t)ss);
    if (j->encoding == BLUSH_CLIENT_ENC_U8) {
        snprintf(path, sizeof path, "%s.png", base);
        snprintf(files, flen, "%s", path);
        return rig_png_write(path, j->width, j->height, ch, j->data, err);
    }
    int rc = 0;
    float *v = malloc(nval * sizeof(float));
    float *pl = NULL;
    uint8_t *px = NULL;
    if (!v) return rig_error_set(err, RIG_ENOMEM, "out of memory");
    if (j->encoding == BLUSH_CLIENT_ENC_F32) wire_get_f32s(v, j->data, nval);
    else
        for (size_t i = 0; i < nval; i++) v[i] = wire_f16_to_f32((uint16_t)(j->data[2 * i] | (j->data[2 * i + 1] << 8)));
    if (j->save & WW_SAVE_EXR) {
        snprintf(path, sizeof path, "%s.exr", base);
        if (ch == 1) {
            rig_exr_channel c1 = { "hemoglobin", v };
            rc = rig_exr_write(path, j->width, j->height, &c1, 1, j->encoding == BLUSH_CLIENT_ENC_F16, err);
        } else {
            pl = malloc(nval * sizeof(float));
            if (!pl) { rc = rig_error_set(err, RIG_ENOMEM, "out of memory"); goto done; }
            for (size_t i = 0; i < npix; i++)
                for (int k = 0; k < 3; k++) pl[(size_t)k * npix + i] = v[i * 3 + (size_t)k];
            rig_exr_channel c3[3] = { { "B", pl + 2 * npix }, { "G", pl + npix }, { "R", pl } };
            rc = rig_exr_write(path, j->width, j->height, c3, 3, j->encoding == BLUSH_CLIENT_ENC_F16, err);
        }
        if (rc < 0) goto done;
        snprintf(files, flen, "%s", path);
    }
    if (j->save & WW_SAVE_PNG) {
        snprintf(path, sizeof path, "%s.png", base);
        if (ch == 1) {
            /* The one hemoglobin colour mapping, with its colour bar. */
            rc = rig_hemoglobin_preview_png(path, v, j->width, j->height, j->lo, j->hi, err);
        } else {
            px = malloc(nval);
            if (!px) { rc = rig_error_set(err, RIG_ENOMEM, "out of memory"); goto done; }
            if (j->content == BLUSH_CLIENT_CONTENT_ALBEDO)
                for (size_t i = 0; i < nval; i++) px[i] = rig_linear_to_srgb8(v[i]);
            else
                for (size_t i = 0; i < nval; i++) {
                    float q = v[i] * 255.0f;
                    px[i] = (uint8_t)(q <= 0 ? 0 : q >= 255 ? 255 : q + 0.5f);
                }
            rc = rig_png_write(path, j->width, j->height, ch, px, err);
        }
        if (rc < 0) goto done;
        size_t used = strlen(files);
        snprintf(files + used, flen - used, "%s%s", used ? ";" : "", path);
    }
done:
    free(v);
    free(pl);
    free(px);
    return rc;
}

static void csv_field(FILE *f, const char *s)
{
    fputc('"', f);
    for (; *s; s++) {
        if (*s == '"') fputc('"', f);
        fputc(*s, f);
    }
    fputc('"', f);
}

static void *worker(void *arg)
{
    watch_writer *w = arg;
    pthread_mutex_lock(&w->mu);
    for (;;) {
        while (!w->head && !w->stop) pthread_cond_wait(&w->cv, &w->mu);
        ww_job *j = w->head;
        if (!j) break; /* stopping and drained */
        w->head = j->next;
        if (!w->head) w->tail = NULL;
        w->nq--;
        w->qbytes -= j->size;
        int failed = w->st.failed;
        pthread_mutex_unlock(&w->mu);
        char files[9000];
        rig_error err = { 0 };
        if (w->delay_ms > 0) {
            struct timespec ts = { w->delay_ms / 1000, (w->delay_ms % 1000) * 1000000L };
            nanosleep(&ts, NULL);
        }
        int rc = failed ? 0 : save_job(w, j, files, sizeof files, &err);
        if (!failed && rc == 0 && w->index) {
            if (!j->state[0]) { /* its STATE may have come meanwhile, or be on its way */
                pthread_mutex_lock(&w->mu);
                int k = (int)(j->seq % 64);
                struct timespec until;
                clock_gettime(CLOCK_MONOTONIC, &until);
                until.tv_nsec += WW_STATE_WAIT_MS * 1000000L;
                if (until.tv_nsec >= 1000000000L) { until.tv_sec++; until.tv_nsec -= 1000000000L; }
                while (!(w->states[k].used && w->states[k].seq == j->seq) && w->any_state &&
                       (int32_t)(j->seq - w->newest_state) > 0 && !w->stop &&
                       pthread_cond_timedwait(&w->scv, &w->mu, &until) == 0) {
                }
                if (w->states[k].used && w->states[k].seq == j->seq)
                    memcpy(j->state, w->states[k].text, sizeof j->state);
                pthread_mutex_unlock(&w->mu);
            }
            fprintf(w->index, "%u,%s,", j->seq, blush_client_content_name(j->content));
            csv_field(w->index, j->state);
            fprintf(w->index, ",%llu,%llu,%llu,", (unsigned long long)j->t_state, (unsigned long long)j->t_ready,
                    (unsigned long long)j->t_recv);
            csv_field(w->index, files);
            fputc('\n', w->index);
            fflush(w->index); /* a reader of the index sees whole rows */
        }
        pthread_mutex_lock(&w->mu);
        if (!failed) {
            if (rc < 0) {
                w->st.failed = 1;
                snprintf(w->error, sizeof w->error, "%s", err.msg);
            } else {
                w->st.written++;
                for (const char *p = files; *p; p++) w->st.files += *p == ';';
                w->st.files += files[0] != 0;
            }
        }
        free(j);
    }
    pthread_mutex_unlock(&w->mu);
    return NULL;
}

int ww_start(watch_writer *w, const char *dir, int max_frames, size_t max_bytes, char *err, size_t errlen)
{
    memset(w, 0, sizeof *w);
    for (int i = 0; i < 8; i++) w->last_seq[i] = -1;
    w->max_frames = max_frames;
    const char *d = getenv("BLUSH_WATCH_DISK_DELAY_MS");
    if (d && *d) {
        char *end;
        long v = strtol(d, &end, 10);
        if (*end || v < 0 || v > 60000) {
            snprintf(err, errlen, "BLUSH_WATCH_DISK_DELAY_MS=\"%s\" is not 0..60000", d);
            return -1;
        }
        w->delay_ms = v;
    }
    w->max_bytes = max_bytes;
    if (strlen(dir) >= sizeof w->dir) {
        snprintf(err, errlen, "--out: a folder name of %zu bytes is too long (at most %zu)", strlen(dir),
                 sizeof w->dir - 1);
        return -1;
    }
    memcpy(w->dir, dir, strlen(dir) + 1);
    char path[4200];
    snprintf(path, sizeof path, "%s/index.csv", dir);
    w->index = fopen(path, "w");
    if (!w->index) {
        snprintf(err, errlen, "%s: %s", path, strerror(errno));
        return -1;
    }
    fputs("seq,content,state,t_state_ns,t_ready_ns,t_recv_ns,files\n", w->index);
    pthread_mutex_init(&w->mu, NULL);
    pthread_cond_init(&w->cv, NULL);
    pthread_condattr_t ca;
    pthread_condattr_init(&ca);
    pthread_condattr_setclock(&ca, CLOCK_MONOTONIC);
    pthread_cond_init(&w->scv, &ca);
    pthread_condattr_destroy(&ca);
    int rc = pthread_create(&w->thread, NULL, worker, w);
    if (rc != 0) {
        snprintf(err, errlen, "cannot start the writer thread: %s", strerror(rc));
        fclose(w->index);
        w->index = NULL;
        pthread_cond_destroy(&w->cv);
        pthread_cond_destroy(&w->scv);
        pthread_mutex_destroy(&w->mu);
        return -1;
    }
    w->started = 1;
    return 0;
}

int ww_push(watch_writer *w, const blush_client_frame *f, int save, double lo, double hi, const char *state)
{
    pthread_mutex_lock(&w->mu);
    int full = w->nq >= w->max_frames || w->qbytes + f->size > w->max_bytes;
    if (full) {
        w->st.dropped++;
        pthread_mutex_unlock(&w->mu);
        return 1;
    }
    pthread_mutex_unlock(&w->mu);
    /* The copy is made outside the lock: only this thread pushes. */
    ww_job *j = malloc(sizeof *j + f->size);
    if (!j) {
        pthread_mutex_lock(&w->mu);
        w->st.dropped++;
        pthread_mutex_unlock(&w->mu);
        return 1;
    }
    memset(j, 0, sizeof *j);
    j->content = f->content;
    j->encoding = f->encoding;
    j->width = f->width;
    j->height = f->height;
    j->save = save;
    j->seq = f->state_seq;
    j->t_state = f->t_state;
    j->t_ready = f->t_ready;
    j->t_recv = f->t_recv;
    j->lo = lo;
    j->hi = hi;
    snprintf(j->state, sizeof j->state, "%s", state ? state : "");
    j->size = f->size;
    memcpy(j->data, f->data, f->size);
    pthread_mutex_lock(&w->mu);
    if (w->tail) w->tail->next = j;
    else w->head = j;
    w->tail = j;
    w->nq++;
    w->qbytes += j->size;
    w->st.queued++;
    if (w->nq > w->st.queue_max) w->st.queue_max = w->nq;
    pthread_cond_signal(&w->cv);
    pthread_mutex_unlock(&w->mu);
    return 0;
}

void ww_state(watch_writer *w, uint32_t seq, const char *text)
{
    pthread_mutex_lock(&w->mu);
    int k = (int)(seq % 64);
    w->states[k].seq = seq;
    w->states[k].used = 1;
    snprintf(w->states[k].text, sizeof w->states[k].text, "%s", text);
    if (!w->any_state || (int32_t)(seq - w->newest_state) > 0) w->newest_state = seq;
    w->any_state = 1;
    pthread_cond_broadcast(&w->scv);
    pthread_mutex_unlock(&w->mu);
}

void ww_stats_get(watch_writer *w, ww_stats *out, char *err, size_t errlen)
{
    pthread_mutex_lock(&w->mu);
    *out = w->st;
    if (err && errlen) snprintf(err, errlen, "%s", w->error);
    pthread_mutex_unlock(&w->mu);
}

int ww_pending(watch_writer *w)
{
    pthread_mutex_lock(&w->mu);
    int n = w->nq;
    pthread_mutex_unlock(&w->mu);
    return n;
}

void ww_stop(watch_writer *w)
{
    if (!w->started) return;
    pthread_mutex_lock(&w->mu);
    w->stop = 1;
    pthread_cond_signal(&w->cv);
    pthread_cond_broadcast(&w->scv);
    pthread_mutex_unlock(&w->mu);
    pthread_join(w->thread, NULL);
    w->started = 0;
    if (w->index) fclose(w->index);
    w->index = NULL;
    pthread_cond_destroy(&w->cv);
    pthread_cond_destroy(&w->scv);
    pthread_mutex_destroy(&w->mu);
}
