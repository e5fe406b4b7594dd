/* The job queue of jobs.h: lanes of threads running one worker loop, and a
 * done queue that one uv_async callback drains whole (uv_async_send
 * coalesces). Nothing here knows what a job does. */
#include "jobs.h"
#include "net.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

void srv_job_init(srv_job *j, int lane, void (*work)(srv_job *, srv_worker *), void (*done)(srv_job *),
                  void (*cancelled)(srv_job *, const char *), void *ctx)
{
    j->next = NULL;
    j->lane = lane;
    j->ran = 0;
    j->why = NULL;
    atomic_store(&j->cancel, 0);
    j->work = work;
    j->done = done;
    j->cancelled = cancelled;
    j->ctx = ctx;
}

void srv_job_cancel(srv_job *j) { atomic_store(&j->cancel, 1); }

/* Called with js->mu held. */
static void push_done(srv_jobs *js, srv_job *j)
{
    j->next = NULL;
    if (js->done_tail) js->done_tail->next = j;
    else js->done_head = j;
    js->done_tail = j;
}

/* The one worker loop, for every lane. */
static void *worker(void *arg)
{
    srv_lane *ln = arg;
    srv_jobs *js = ln->js;
    srv_worker w = { .lane = ln->id, .pool = js->pool };
    for (;;) {
        pthread_mutex_lock(&js->mu);
        while (!js->stop && !ln->head) pthread_cond_wait(&ln->cv, &js->mu);
        srv_job *j = ln->head;
        if (!j) { pthread_mutex_unlock(&js->mu); break; }
        ln->head = j->next;
        if (!ln->head) ln->tail = NULL;
        pthread_mutex_unlock(&js->mu);

        j->next = NULL;
        if (!atomic_load(&j->cancel)) {
            j->work(j, &w);
            j->ran = 1;
        }
        pthread_mutex_lock(&js->mu);
        push_done(js, j);
        pthread_mutex_unlock(&js->mu);
        uv_async_send(&js->async);
    }
    if (w.state && w.state_free) w.state_free(w.state);
    return NULL;
}

static void drain(srv_jobs *js)
{
    pthread_mutex_lock(&js->mu);
    srv_job *list = js->done_head;
    js->done_head = js->done_tail = NULL;
    int stopping = js->stop;
    pthread_mutex_unlock(&js->mu);
    while (list) {
        srv_job *j = list;
        list = j->next;
        j->next = NULL;
        if (j->ran) j->done(j);
        else j->cancelled(j, j->why ? j->why : stopping ? "server shutting down" : "cancelled");
    }
}

static void on_async(uv_async_t *a) { drain(a->data); }

static int lane_start(srv_lane *ln, int n)
{
    ln->threads = calloc((size_t)n, sizeof *ln->threads);
    if (!ln->threads) return SRV_EFAIL;
    for (int i = 0; i < n; i++) {
        if (pthread_create(&ln->threads[i], NULL, worker, ln) != 0) return SRV_EFAIL;
        ln->nthreads++;
    }
    ln->on = 1;
    return 0;
}

int srv_jobs_start(srv_jobs *js, uv_loop_t *loop, int cpu_threads, int pool_threads, char *err, size_t errlen)
{
    memset(js, 0, sizeof *js);
    rig_error re;
    if (rig_pool_create(pool_threads, &js->pool, &re) < 0) {
        snprintf(err, errlen, "worker pool: %s", re.msg);
        return SRV_EFAIL;
    }
    pthread_mutex_init(&js->mu, NULL);
    for (int i = 0; i < SRV_NLANES; i++) {
        js->lane[i].js = js;
        js->lane[i].id = i;
        pthread_cond_init(&js->lane[i].cv, NULL);
    }
    if (uv_async_init(loop, &js->async, on_async) != 0) {
        snprintf(err, errlen, "uv_async_init failed");
        return SRV_EFAIL;
    }
    js->async.data = js;
    if (lane_start(&js->lane[SRV_LANE_CPU], cpu_threads) < 0) {
        snprintf(err, errlen, "cannot start job thread %d", js->lane[SRV_LANE_CPU].nthreads);
        return SRV_EFAIL;
    }
    return 0;
}

int srv_jobs_lane_on(const srv_jobs *js, int lane) { return js->lane[lane].on; }

int srv_jobs_started(const srv_jobs *js) { return js->lane[SRV_LANE_CPU].nthreads > 0 || js->pool != NULL; }

void srv_jobs_submit(srv_jobs *js, srv_job *job)
{
    srv_lane *ln = &js->lane[job->lane];
    job->next = NULL;
    pthread_mutex_lock(&js->mu);
    int stopped = js->stop;
    pthread_mutex_unlock(&js->mu);
    /* The GL lane starts with its first job; a lane that cannot start (or
     * a queue that has stopped) completes the job as cancelled. */
    if (!ln->on && (stopped || lane_start(ln, 1) < 0)) {
        job->why = stopped ? "server shutting down" : "cannot start the lane's thread";
        pthread_mutex_lock(&js->mu);
        push_done(js, job);
        pthread_mutex_unlock(&js->mu);
        uv_async_send(&js->async);
        return;
    }
    pthread_mutex_lock(&js->mu);
    if (ln->tail) ln->tail->next = job;
    else ln->head = job;
    ln->tail = job;
    pthread_cond_signal(&ln->cv);
    pthread_mutex_unlock(&js->mu);
}

void srv_jobs_stop(srv_jobs *js)
{
    pthread_mutex_lock(&js->mu);
    js->stop = 1;
    /* Jobs not started are skipped by their thread and completed as
     * cancelled, so their owners release what they hold by the normal
     * path; keep_on_stop jobs (GPU copies to forget) still run. */
    for (int i = 0; i < SRV_NLANES; i++) {
        for (srv_job *j = js->lane[i].head; j; j = j->next)
            if (!j->keep_on_stop) atomic_store(&j->cancel, 1);
        pthread_cond_broadcast(&js->lane[i].cv);
    }
    pthread_mutex_unlock(&js->mu);
    for (int i = 0; i < SRV_NLANES; i++) {
        srv_lane *ln = &js->lane[i];
        for (int k = 0; k < ln->nthreads; k++) pthread_join(ln->threads[k], NULL);
        free(ln->threads);
        ln->threads = NULL;
        ln->nthreads = 0;
        ln->on = 0;
    }
    drain(js);
    rig_pool_destroy(js->pool);
    js->pool = NULL;
}
