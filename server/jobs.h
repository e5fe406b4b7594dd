/* jobs.h — blushd's job queue: work that must not run on the loop thread
 * (evaluation, encoding, rendering, disk), in lanes, with completion back on
 * the loop. The queue knows no consumer (like libuv's uv__work): a job is
 * three function pointers and the job's own memory around them.
 *
 *     loop: srv_jobs_submit(js, &my->job)      job thread of its lane
 *                                  \-->  work(job, worker)   (unless cancelled first)
 *     loop (uv_async): done(job)            work ran
 *                      cancelled(job, why)  work never ran: srv_job_cancel
 *                                           before it started, the queue
 *                                           stopping, or a lane that
 *                                           cannot start
 *
 * Lanes: SRV_LANE_CPU has eval_threads threads, started with the queue;
 * SRV_LANE_GL has one thread, started by its first job, because a GL
 * context is bound to one thread for its life. Either callback frees the
 * job (it owns the memory around it).
 *
 * Usage
 *   typedef struct { srv_job job; int in, out; } sq_job;
 *   static void sq_work(srv_job *j, srv_worker *w) { sq_job *s = (sq_job *)j; s->out = s->in * s->in; }
 *   static void sq_done(srv_job *j) { ... use ((sq_job *)j)->out; free(j); }
 *   static void sq_cancelled(srv_job *j, const char *why) { free(j); }
 *   sq_job *s = calloc(1, sizeof *s);
 *   srv_job_init(&s->job, SRV_LANE_CPU, sq_work, sq_done, sq_cancelled, ctx);
 *   srv_jobs_submit(js, &s->job);
 *
 * Threads: submit, cancel, lane_on, start and stop are for the loop thread;
 * work runs on a lane thread, done and cancelled on the loop thread. */
#ifndef BLUSH_SRV_JOBS_H
#define BLUSH_SRV_JOBS_H

#include <pthread.h>
#include <stdatomic.h>
#include <uv.h>

#include "rig.h"

enum { SRV_LANE_CPU, SRV_LANE_GL, SRV_NLANES };

/* What a lane thread lends the work it runs. `state` belongs to the
 * thread: a job type may park its per-thread objects there (an encoder, a
 * GL renderer) and set state_free, called when the thread ends. */
typedef struct srv_worker {
    int lane;
    rig_pool *pool;
    void *state;
    void (*state_free)(void *state);
} srv_worker;

typedef struct srv_job srv_job;
struct srv_job {
    srv_job *next;
    int lane;
    int keep_on_stop;    /* still run when the queue stops (freeing GPU copies) */
    int ran;
    const char *why;     /* set by the queue when it completes the job unrun */
    atomic_int cancel;   /* set on the loop: skip the work if not started */
    void (*work)(srv_job *j, srv_worker *w);
    void (*done)(srv_job *j);
    void (*cancelled)(srv_job *j, const char *why);
    void *ctx;           /* the owner's, untouched by the queue */
};

void srv_job_init(srv_job *j, int lane, void (*work)(srv_job *, srv_worker *), void (*done)(srv_job *),
                  void (*cancelled)(srv_job *, const char *), void *ctx);
/* Asks for the work to be skipped; a job already running completes. */
void srv_job_cancel(srv_job *j);

typedef struct srv_lane {
    struct srv_jobs *js;
    int id;
    srv_job *head, *tail;
    pthread_cond_t cv;
    int nthreads, on;
    pthread_t *threads;
} srv_lane;

typedef struct srv_jobs {
    pthread_mutex_t mu;
    srv_lane lane[SRV_NLANES];
    srv_job *done_head, *done_tail;
    int stop;
    uv_async_t async;
    rig_pool *pool;
} srv_jobs;

/* Starts the CPU lane's threads and the worker pool; the async handle is
 * made on loop. Returns 0 or -1 with a message. */
int srv_jobs_start(srv_jobs *js, uv_loop_t *loop, int cpu_threads, int pool_threads, char *err, size_t errlen);
/* Queues a job (ownership passes; its callbacks free it). */
void srv_jobs_submit(srv_jobs *js, srv_job *job);
/* 1 when the lane has its threads. */
int srv_jobs_lane_on(const srv_jobs *js, int lane);
/* Lets every lane finish: queued jobs not marked keep_on_stop are
 * cancelled, the threads are joined, every callback has run on return. The
 * async handle is closed by the caller. */
void srv_jobs_stop(srv_jobs *js);
/* 1 after start succeeded in part (threads or pool to stop). */
int srv_jobs_started(const srv_jobs *js);

#endif
