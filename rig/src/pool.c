/* The project's own small worker pool.
 *
 * Jobs are parallel loops over [0, n). A caller posts its job on a shared
 * list, then runs chunks of it itself until none is left, and waits only for
 * chunks other threads took. Workers take chunks from the oldest job first.
 * Because callers always work on their own job, nested or concurrent use
 * (server workers each evaluating a frame) never deadlocks. */
#include "rig.h"

#include <malloc.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdlib.h>
#include <unistd.h>

typedef struct pool_job {
    rig_pool_fn fn;
    void *ctx;
    int n, grain;
    int next;     /* next chunk start, under the pool lock */
    int running;  /* chunks taken but not finished */
    struct pool_job *prev, *nextjob;
    pthread_cond_t done;
} pool_job;

struct rig_pool {
    pthread_mutex_t lock;
    pthread_cond_t work;
    pool_job *head, *tail;
    int nthreads;
    int stopping;
    pthread_t *threads;
};

static void job_unlink(rig_pool *p, pool_job *j)
{
    if (j->prev) j->prev->nextjob = j->nextjob; else p->head = j->nextjob;
    if (j->nextjob) j->nextjob->prev = j->prev; else p->tail = j->prev;
    j->prev = j->nextjob = NULL;
}

/* Takes one chunk of j; the lock is held on entry and on return. */
static void run_chunk(rig_pool *p, pool_job *j)
{
    int begin = j->next;
    int end = begin + j->grain < j->n ? begin + j->grain : j->n;
    j->next = end;
    j->running++;
    if (j->next >= j->n) job_unlink(p, j);
    pthread_mutex_unlock(&p->lock);
    j->fn(j->ctx, begin, end);
    pthread_mutex_lock(&p->lock);
    j->running--;
    if (j->running == 0 && j->next >= j->n) pthread_cond_broadcast(&j->done);
}

static void *worker_main(void *arg)
{
    rig_pool *p = arg;
    pthread_mutex_lock(&p->lock);
    for (;;) {
        while (!p->head && !p->stopping) pthread_cond_wait(&p->work, &p->lock);
        if (p->stopping && !p->head) break;
        run_chunk(p, p->head);
    }
    pthread_mutex_unlock(&p->lock);
    return NULL;
}

int rig_pool_create(int nthreads, rig_pool **out, rig_error *err)
{
    *out = NULL;
    if (nthreads <= 0) {
        long n = sysconf(_SC_NPROCESSORS_ONLN);
        nthreads = n > 0 ? (int)n : 1;
    }
    if (nthreads > 256)
        return rig_error_set(err, RIG_EINVAL, "worker pool: %d threads is more than 256", nthreads);
    rig_pool *p = calloc(1, sizeof *p);
    if (!p) return rig_error_set(err, RIG_ENOMEM, "worker pool: out of memory");
    pthread_mutex_init(&p->lock, NULL);
    pthread_cond_init(&p->work, NULL);
    /* The caller of rig_pool_run always helps, so n-1 threads keep n cores busy. */
    p->nthreads = nthreads;
    int nworkers = nthreads - 1;
    p->threads = calloc(nworkers > 0 ? (size_t)nworkers : 1, sizeof *p->threads);
    if (!p->threads) { free(p); return rig_error_set(err, RIG_ENOMEM, "worker pool: out of memory"); }
    for (int i = 0; i < nworkers; i++) {
        if (pthread_create(&p->threads[i], NULL, worker_main, p) != 0) {
            p->nthreads = i + 1;
            rig_pool_destroy(p);
            return rig_error_set(err, RIG_EINTERNAL, "worker pool: cannot start thread %d", i);
        }
    }
    *out = p;
    return 0;
}

void rig_pool_destroy(rig_pool *p)
{
    if (!p) return;
    pthread_mutex_lock(&p->lock);
    p->stopping = 1;
    pthread_cond_broadcast(&p->work);
    pthread_mutex_unlock(&p->lock);
    for (int i = 0; i < p->nthreads - 1; i++) pthread_join(p->threads[i], NULL);
    pthread_cond_destroy(&p->work);
    pthread_mutex_destroy(&p->lock);
    free(p->threads);
    free(p);
}

int rig_pool_threads(const rig_pool *p)
{
    return p ? p->nthreads : 1;
}

void rig_pool_run(rig_pool *p, int n, int grain, rig_pool_fn fn, void *ctx)
{
    if (n <= 0) return;
    if (grain < 1) grain = 1;
    if (!p || p->nthreads <= 1 || n <= grain) {
        fn(ctx, 0, n);
        return;
    }
    pool_job j = { .fn = fn, .ctx = ctx, .n = n, .grain = grain };
    pthread_cond_init(&j.done, NULL);
    pthread_mutex_lock(&p->lock);
    j.prev = p->tail;
    if (p->tail) p->tail->nextjob = &j; else p->head = &j;
    p->tail = &j;
    pthread_cond_broadcast(&p->work);
    while (j.next < j.n) run_chunk(p, &j);
    while (j.running > 0) pthread_cond_wait(&j.done, &p->lock);
    pthread_mutex_unlock(&p->lock);
    pthread_cond_destroy(&j.done);
}

void rig_tune_allocator(void)
{
    /* 32 MiB is the largest threshold glibc accepts on 64-bit. */
    mallopt(M_MMAP_THRESHOLD, 32 << 20);
    mallopt(M_TRIM_THRESHOLD, 256 << 20);
}
