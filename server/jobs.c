/* Job threads: evaluation and encoding of frames, uploads and reloads, off
 * the loop thread. Finished jobs go back through a queue whose uv_async
 * callback drains it whole (uv_async_send coalesces). */
#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include <sys/stat.h>
#include <time.h>

#include "srv.h"
#ifdef BLUSH_HAVE_RND
#include "rnd.h"
#endif

/* The skin LUT is loaded (or built) once per process, by the first job
 * that needs albedo, never on the loop thread. */
static pthread_mutex_t lut_mu = PTHREAD_MUTEX_INITIALIZER;
static skin_lut *lut;
static int lut_rc = 1; /* 1: not tried yet */
static char lut_err[RIG_ERRMSG_MAX + 32];

static const skin_lut *get_lut(char *err, size_t errlen)
{
    pthread_mutex_lock(&lut_mu);
    if (lut_rc == 1) {
        rig_error re;
        lut_rc = skin_lut_default(&lut, &re);
        if (lut_rc < 0) snprintf(lut_err, sizeof lut_err, "skin lookup table: %s", re.msg);
    }
    const skin_lut *l = lut_rc == 0 ? lut : NULL;
    if (!l) snprintf(err, errlen, "%s", lut_err);
    pthread_mutex_unlock(&lut_mu);
    return l;
}

static double now_s(void) { return (double)srv_now_ns() * 1e-9; }

/* The same resampling rule as rig_eval_sized, for the melanin map. */
static int resize_like_eval(const float *src, int W, int H, float *dst, int w, int h)
{
    if (w == W && h == H) { memcpy(dst, src, sizeof(float) * (size_t)w * (size_t)h); return 0; }
    if (w <= W && h <= H) return rig_resample_area(src, W, H, dst, w, h);
    if (w >= W && h >= H) return rig_resample_bilinear(src, W, H, dst, w, h);
    int mw = w < W ? w : W, mh = h < H ? h : H;
    float *mid = malloc(sizeof(float) * (size_t)mw * (size_t)mh);
    int rc = mid ? rig_resample_area(src, W, H, mid, mw, mh) : RIG_ENOMEM;
    if (rc == 0) rc = rig_resample_bilinear(mid, mw, mh, dst, w, h);
    free(mid);
    return rc;
}

static void run_frame(srv_jobs *js, srv_encoder *enc, srv_job *j)
{
    double t0 = now_s();
    size_t np = (size_t)j->width * (size_t)j->height;
    float *hb = malloc(sizeof(float) * np);
    float *cm = NULL, *rgb = NULL;
    rig_error re;
    j->code = WIRE_CODE_INTERNAL;
    if (!hb) { j->rc = RIG_ENOMEM; snprintf(j->err, sizeof j->err, "out of memory"); goto done; }
    j->rc = rig_eval_sized(j->subject, &j->state, j->width, j->height, js->pool, hb, &re);
    if (j->rc < 0) { snprintf(j->err, sizeof j->err, "evaluation: %s", re.msg); goto done; }
    if (j->content == WIRE_CONTENT_HEMOGLOBIN) {
        j->rc = srv_encode(enc, j->encoding, j->quality, j->width, j->height, 1, hb, NULL,
                           &j->data, &j->len, j->err, sizeof j->err);
    } else if (j->content == WIRE_CONTENT_ALBEDO) {
        const skin_lut *l = get_lut(j->err, sizeof j->err);
        if (!l) { j->rc = RIG_EIO; goto done; }
        const rig_subject *s = j->subject;
        cm = malloc(sizeof(float) * np);
        rgb = malloc(sizeof(float) * np * 3);
        if (!cm || !rgb || !s->melanin) {
            j->rc = RIG_ENOMEM;
            snprintf(j->err, sizeof j->err, s->melanin ? "out of memory" : "subject has no melanin map");
            goto done;
        }
        j->rc = resize_like_eval(s->melanin, s->width, s->height, cm, j->width, j->height);
        if (j->rc == 0) j->rc = skin_albedo_eval(l, cm, hb, np, rgb);
        if (j->rc < 0) { snprintf(j->err, sizeof j->err, "albedo evaluation failed"); goto done; }
        j->rc = srv_encode(enc, j->encoding, j->quality, j->width, j->height, 3, rgb, NULL,
                           &j->data, &j->len, j->err, sizeof j->err);
    } else {
        j->rc = RIG_EUNSUPPORTED;
        snprintf(j->err, sizeof j->err, "content %d has no CPU path", j->content);
    }
done:
    free(hb);
    free(cm);
    free(rgb);
    j->t_ready = srv_now_ns();
    j->seconds = now_s() - t0;
}

static void run_upload(srv_jobs *js, srv_job *j)
{
    rig_map m = { 0 }, mel = { 0 };
    rig_error re;
    j->code = WIRE_CODE_INTERNAL;
    j->rc = rig_map_alloc(&m, j->up_w, j->up_h, &re);
    if (j->rc < 0) { snprintf(j->err, sizeof j->err, "%s", re.msg); goto done; }
    wire_get_f32s(m.data, j->raw, (size_t)j->up_w * (size_t)j->up_h);
    if (j->melanin_raw) {
        /* The character's own melanin replaces the source's, as `blush
         * transfer` does with a neutral file that has one; it is checked
         * as a map file's melanin channel would be. */
        j->rc = rig_map_alloc(&mel, j->up_w, j->up_h, &re);
        if (j->rc < 0) { snprintf(j->err, sizeof j->err, "%s", re.msg); goto done; }
        size_t n = (size_t)j->up_w * (size_t)j->up_h;
        wire_get_f32s(mel.data, j->melanin_raw, n);
        for (size_t i = 0; i < n; i++)
            if (!(mel.data[i] >= 0.0f && mel.data[i] <= RIG_MELANIN_MAX)) {
                j->rc = RIG_ERANGE;
                j->code = WIRE_CODE_INVALID_VALUE;
                snprintf(j->err, sizeof j->err, "melanin at (%zu, %zu) is %g; it must be in [0, %g]", i % (size_t)j->up_w,
                         i / (size_t)j->up_w, mel.data[i], RIG_MELANIN_MAX);
                goto done;
            }
    }
    /* The payload is not needed any more: give its memory back early. */
    free(j->buf);
    j->buf = NULL;
    j->raw = NULL;
    j->melanin_raw = NULL;
    j->rc = rig_transfer(j->subject, &m, 0, js->pool, &j->made, &re);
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

static void run_reload(srv_job *j)
{
    j->rc = srv_load_subjects(j->dir, j->stale_s, &j->loaded, &j->nloaded, j->err, sizeof j->err);
    if (j->path[0]) j->tokens_rc = srv_tokens_load(j->path, &j->tokens, j->err, sizeof j->err);
}

static void post_done(srv_jobs *js, srv_job *j);

static void *worker(void *arg)
{
    srv_jobs *js = arg;
    srv_encoder enc = { 0 };
    for (;;) {
        pthread_mutex_lock(&js->mu);
        while (!js->stop && !js->head) pthread_cond_wait(&js->cv, &js->mu);
        srv_job *j = js->head;
        if (!j) { pthread_mutex_unlock(&js->mu); break; }
        js->head = j->next;
        if (!js->head) js->tail = NULL;
        pthread_mutex_unlock(&js->mu);

        j->next = NULL;
        if (atomic_load(&j->cancelled)) {
            j->rc = RIG_EINVAL;
            snprintf(j->err, sizeof j->err, "cancelled");
        } else if (j->kind == SRV_JOB_FRAME) {
            run_frame(js, &enc, j);
        } else if (j->kind == SRV_JOB_UPLOAD) {
            run_upload(js, j);
        } else {
            run_reload(j);
        }

        post_done(js, j);
    }
    srv_encoder_free(&enc);
    return NULL;
}

static void post_done(srv_jobs *js, srv_job *j)
{
    pthread_mutex_lock(&js->mu);
    if (js->done_tail) js->done_tail->next = j;
    else js->done_head = j;
    js->done_tail = j;
    pthread_mutex_unlock(&js->mu);
    uv_async_send(&js->async);
}

/* Content 3: the one thread that owns the renderer and its GL context. */
static void *render_worker(void *arg)
{
    srv_jobs *js = arg;
    srv_encoder enc = { 0 };
#ifdef BLUSH_HAVE_RND
    rnd_renderer *r = NULL;
    int failed = 0;
#endif
    for (;;) {
        pthread_mutex_lock(&js->mu);
        while (!js->rstop && !js->rhead) pthread_cond_wait(&js->rcv, &js->mu);
        srv_job *j = js->rhead;
        if (!j) { pthread_mutex_unlock(&js->mu); break; }
        js->rhead = j->next;
        if (!js->rhead) js->rtail = NULL;
        pthread_mutex_unlock(&js->mu);
        j->next = NULL;
        if (j->kind == SRV_JOB_FORGET) {
#ifdef BLUSH_HAVE_RND
            if (r) rnd_renderer_forget_subject(r, j->made);
#endif
            srv_job_free(j); /* frees the subject in j->made */
            continue;
        }
        double t0 = (double)srv_now_ns() * 1e-9;
        j->code = WIRE_CODE_INTERNAL;
        if (atomic_load(&j->cancelled)) {
            j->rc = RIG_EINVAL;
            snprintf(j->err, sizeof j->err, "cancelled");
        } else {
#ifdef BLUSH_HAVE_RND
            if (!r && !failed && rnd_renderer_create(NULL, &r, j->err, sizeof j->err) < 0) failed = 1;
            if (failed || !r) {
                j->rc = RIG_EUNSUPPORTED;
                j->code = WIRE_CODE_UNSUPPORTED;
            } else {
                rnd_view v = { 0 };
                v.width = j->width;
                v.height = j->height;
                v.yaw_deg = j->camera[0];
                v.pitch_deg = j->camera[1];
                v.distance = j->camera[2];
                if (j->has_curves) v.arkit_curves = j->curves; /* 1.1: tracked face */
                uint8_t *rgb = malloc((size_t)j->width * (size_t)j->height * 3);
                if (!rgb) {
                    j->rc = RIG_ENOMEM;
                    snprintf(j->err, sizeof j->err, "out of memory");
                } else {
                    j->rc = rnd_render(r, j->subject, &j->state, &v, rgb, j->err, sizeof j->err);
                    if (j->rc == 0)
                        j->rc = srv_encode(&enc, j->encoding, j->quality, j->width, j->height, 3, NULL, rgb,
                                           &j->data, &j->len, j->err, sizeof j->err);
                    free(rgb);
                }
            }
#else
            j->rc = RIG_EUNSUPPORTED;
            j->code = WIRE_CODE_UNSUPPORTED;
            snprintf(j->err, sizeof j->err, "renderer not built");
#endif
        }
        j->t_ready = srv_now_ns();
        j->seconds = (double)j->t_ready * 1e-9 - t0;
        post_done(js, j);
    }
#ifdef BLUSH_HAVE_RND
    rnd_renderer_destroy(r);
#endif
    srv_encoder_free(&enc);
    return NULL;
}

static void dispatch(srv_server *srv, srv_job *j)
{
    if (j->kind == SRV_JOB_FORGET) srv_job_free(j);
    else if (j->kind == SRV_JOB_FRAME) srv_on_frame_job(srv, j);
    else if (j->kind == SRV_JOB_UPLOAD) srv_on_upload_job(srv, j);
    else srv_on_reload_job(srv, j);
}

static void drain(srv_server *srv)
{
    srv_jobs *js = &srv->jobs;
    pthread_mutex_lock(&js->mu);
    srv_job *list = js->done_head;
    js->done_head = js->done_tail = NULL;
    pthread_mutex_unlock(&js->mu);
    while (list) {
        srv_job *j = list;
        list = j->next;
        j->next = NULL;
        dispatch(srv, j);
    }
}

static void on_async(uv_async_t *a) { drain(a->data); }

int srv_jobs_start(srv_server *srv, int nthreads, int pool_threads, char *err, size_t errlen)
{
    srv_jobs *js = &srv->jobs;
    memset(js, 0, sizeof *js);
    js->srv = srv;
    rig_error re;
    if (rig_pool_create(pool_threads, &js->pool, &re) < 0) {
        snprintf(err, errlen, "worker pool: %s", re.msg);
        return -1;
    }
    pthread_mutex_init(&js->mu, NULL);
    pthread_cond_init(&js->cv, NULL);
    pthread_cond_init(&js->rcv, NULL);
    if (uv_async_init(srv->loop, &js->async, on_async) != 0) {
        snprintf(err, errlen, "uv_async_init failed");
        return -1;
    }
    js->async.data = srv;
    js->threads = calloc((size_t)nthreads, sizeof *js->threads);
    if (!js->threads) { snprintf(err, errlen, "out of memory"); return -1; }
    for (int i = 0; i < nthreads; i++) {
        if (pthread_create(&js->threads[i], NULL, worker, js) != 0) {
            snprintf(err, errlen, "cannot start job thread %d", i);
            return -1;
        }
        js->nthreads++;
    }
    return 0;
}

void srv_jobs_submit(srv_server *srv, srv_job *job)
{
    srv_jobs *js = &srv->jobs;
    job->next = NULL;
    int to_render = job->kind == SRV_JOB_FORGET ||
                    (job->kind == SRV_JOB_FRAME && job->content == WIRE_CONTENT_RENDER);
    if (to_render) {
        if (job->kind == SRV_JOB_FORGET && !js->rthread_on) { srv_job_free(job); return; }
        if (!js->rthread_on) {
            if (js->rstop || pthread_create(&js->rthread, NULL, render_worker, js) != 0) {
                job->rc = RIG_EUNSUPPORTED;
                job->code = WIRE_CODE_UNSUPPORTED;
                snprintf(job->err, sizeof job->err, "cannot start the render thread");
                post_done(js, job);
                return;
            }
            js->rthread_on = 1;
        }
        pthread_mutex_lock(&js->mu);
        if (js->rtail) js->rtail->next = job;
        else js->rhead = job;
        js->rtail = job;
        pthread_cond_signal(&js->rcv);
        pthread_mutex_unlock(&js->mu);
        return;
    }
    pthread_mutex_lock(&js->mu);
    if (js->tail) js->tail->next = job;
    else js->head = job;
    js->tail = job;
    pthread_cond_signal(&js->cv);
    pthread_mutex_unlock(&js->mu);
}

void srv_jobs_stop(srv_server *srv)
{
    srv_jobs *js = &srv->jobs;
    pthread_mutex_lock(&js->mu);
    js->stop = 1;
    /* Jobs not started are completed as cancelled, so their references are
     * released by the normal path. */
    for (srv_job *j = js->head; j; j = j->next) {
        atomic_store(&j->cancelled, 1);
        j->rc = RIG_EINVAL;
        snprintf(j->err, sizeof j->err, "server shutting down");
    }
    if (js->head) {
        if (js->done_tail) js->done_tail->next = js->head;
        else js->done_head = js->head;
        js->done_tail = js->tail;
        js->head = js->tail = NULL;
    }
    /* Render frames not started are cancelled; FORGET jobs still run, so
     * subjects are freed after the renderer dropped them. */
    for (srv_job *j = js->rhead; j; j = j->next)
        if (j->kind == SRV_JOB_FRAME) atomic_store(&j->cancelled, 1);
    js->rstop = 1;
    pthread_cond_broadcast(&js->cv);
    pthread_cond_broadcast(&js->rcv);
    pthread_mutex_unlock(&js->mu);
    for (int i = 0; i < js->nthreads; i++) pthread_join(js->threads[i], NULL);
    if (js->rthread_on) pthread_join(js->rthread, NULL);
    js->rthread_on = 0;
    free(js->threads);
    js->threads = NULL;
    js->nthreads = 0;
    drain(srv);
    rig_pool_destroy(js->pool);
    js->pool = NULL;
}

void srv_job_free(srv_job *job)
{
    if (!job) return;
    free(job->buf);
    free(job->data);
    rig_subject_free(job->made);
    if (job->loaded) {
        for (int i = 0; i < job->nloaded; i++) rig_subject_free(job->loaded[i]);
        free(job->loaded);
    }
    srv_tokens_free(&job->tokens);
    free(job);
}

static int by_name(const void *a, const void *b)
{
    const rig_subject *x = *(rig_subject *const *)a, *y = *(rig_subject *const *)b;
    return strcmp(x->name, y->name);
}

/* An interrupted upload leaves ".NAME.exr.up.PID.ID" or that plus
 * ".tmp.PID.N" (run_upload, rig/src/exr.c). Only names starting with '.'
 * are ever ours: a subject name never starts with one. */
static void remove_if_stale_temp(const char *dir, const char *name, int stale_s)
{
    if (stale_s <= 0 || name[0] != '.' || !strstr(name, ".exr.up.")) return;
    char path[4096 + 256];
    snprintf(path, sizeof path, "%s/%s", dir, name);
    struct stat st;
    if (lstat(path, &st) != 0 || !S_ISREG(st.st_mode)) return;
    time_t now = time(NULL);
    if (now - st.st_mtime < stale_s) return;
    if (unlink(path) == 0) srv_log("removed stale upload temporary %s (%lld s old)", path, (long long)(now - st.st_mtime));
}

int srv_load_subjects(const char *dir, int stale_s, rig_subject ***out, int *n, char *err, size_t errlen)
{
    *out = NULL;
    *n = 0;
    DIR *d = opendir(dir);
    if (!d) {
        snprintf(err, errlen, "%s: cannot open subjects folder", dir);
        return -1;
    }
    int cap = 16, cnt = 0;
    rig_subject **arr = malloc(sizeof *arr * (size_t)cap);
    if (!arr) { closedir(d); snprintf(err, errlen, "out of memory"); return -1; }
    struct dirent *e;
    while ((e = readdir(d))) {
        size_t L = strlen(e->d_name);
        remove_if_stale_temp(dir, e->d_name, stale_s);
        if (L < 5 || strcmp(e->d_name + L - 4, ".exr") != 0) continue;
        wire_str base = { e->d_name, (uint16_t)(L - 4) };
        /* Temporary files of an interrupted write never match; nor do
         * hidden files ("..exr" from an older server is no subject). */
        if (L - 4 > WIRE_NAME_MAX || !wire_name_valid(base) || e->d_name[0] == '.') continue;
        char path[4096 + 256];
        snprintf(path, sizeof path, "%s/%s", dir, e->d_name);
        rig_subject *s = NULL;
        rig_error re;
        if (rig_subject_read(path, &s, &re) < 0) {
            srv_log("skipping subject %s: %s", path, re.msg);
            continue;
        }
        /* The protocol's subject name is the file name. */
        memcpy(s->name, e->d_name, L - 4);
        s->name[L - 4] = 0;
        if (cnt == cap) {
            cap *= 2;
            rig_subject **na = realloc(arr, sizeof *arr * (size_t)cap);
            if (!na) { rig_subject_free(s); break; }
            arr = na;
        }
        arr[cnt++] = s;
    }
    closedir(d);
    qsort(arr, (size_t)cnt, sizeof *arr, by_name);
    *out = arr;
    *n = cnt;
    return 0;
}
