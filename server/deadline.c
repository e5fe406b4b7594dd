/* The deadline heap and its one timerfd (deadline.h). */
#include <errno.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#ifdef __linux__
#include <sys/timerfd.h>
#endif

#include "deadline.h"
#include "net.h"

void srv_deadline_init(srv_deadline *d, void (*cb)(srv_deadline *d))
{
    d->at = 0;
    d->idx = -1;
    d->cb = cb;
}

static void swap(srv_deadlines *ds, int i, int j)
{
    srv_deadline *t = ds->heap[i];
    ds->heap[i] = ds->heap[j];
    ds->heap[j] = t;
    ds->heap[i]->idx = i;
    ds->heap[j]->idx = j;
}

static void up(srv_deadlines *ds, int i)
{
    while (i > 0 && ds->heap[(i - 1) / 2]->at > ds->heap[i]->at) {
        swap(ds, i, (i - 1) / 2);
        i = (i - 1) / 2;
    }
}

static void down(srv_deadlines *ds, int i)
{
    for (;;) {
        int l = 2 * i + 1, r = l + 1, m = i;
        if (l < ds->n && ds->heap[l]->at < ds->heap[m]->at) m = l;
        if (r < ds->n && ds->heap[r]->at < ds->heap[m]->at) m = r;
        if (m == i) return;
        swap(ds, i, m);
        i = m;
    }
}

static void remove_at(srv_deadlines *ds, int i)
{
    srv_deadline *d = ds->heap[i];
    ds->n--;
    if (i != ds->n) {
        ds->heap[i] = ds->heap[ds->n];
        ds->heap[i]->idx = i;
        down(ds, i);
        up(ds, i);
    }
    d->idx = -1;
}

static void on_fallback_timer(uv_timer_t *t);

/* Sets the clock to the earliest deadline (or disarms it). */
static void program(srv_deadlines *ds)
{
    uint64_t at = ds->n ? ds->heap[0]->at : 0;
#ifdef __linux__
    if (ds->use_tfd) {
        if (at == ds->armed_at) return;
        /* Absolute CLOCK_MONOTONIC, srv_now_ns's clock: a time already past
         * fires at once; an all-zero value disarms. */
        struct itimerspec its;
        memset(&its, 0, sizeof its);
        its.it_value.tv_sec = (time_t)(at / 1000000000ull);
        its.it_value.tv_nsec = (long)(at % 1000000000ull);
        if (timerfd_settime(ds->tfd, TFD_TIMER_ABSTIME, &its, NULL) == 0) {
            ds->armed_at = at;
            return;
        }
        srv_log("timerfd_settime: %s; deadlines fall back to millisecond timers", strerror(errno));
        ds->use_tfd = 0;
    }
#endif
    if (!at) { uv_timer_stop(&ds->timer); return; }
    uint64_t now = srv_now_ns();
    /* Rounded up: a millisecond timer may be late, never early. */
    uint64_t ms = at > now ? (at - now + 999999) / 1000000 : 0;
    uv_timer_start(&ds->timer, on_fallback_timer, ms, 0);
}

/* Runs everything due. A callback may arm deadlines again (also at once);
 * those wait for the next turn, so one turn always ends. */
static void run_due(srv_deadlines *ds)
{
    uint64_t now = srv_now_ns();
    int budget = ds->n;
    while (ds->n && budget-- > 0 && ds->heap[0]->at <= now) {
        srv_deadline *d = ds->heap[0];
        remove_at(ds, 0);
        ds->fired++;
        d->cb(d);
    }
    ds->armed_at = 0; /* the timerfd is spent once it fired */
    program(ds);
}

static void on_fallback_timer(uv_timer_t *t) { run_due(t->data); }

#ifdef __linux__
static void on_tfd(uv_poll_t *p, int status, int events)
{
    (void)events;
    srv_deadlines *ds = p->data;
    uint64_t expirations;
    /* Non-blocking: EAGAIN when another turn already read it. */
    if (status == 0 && read(ds->tfd, &expirations, sizeof expirations) < 0 && errno != EAGAIN) {
        srv_log("timerfd read: %s", strerror(errno));
    }
    run_due(ds);
}
#endif

static int start(srv_deadlines *ds, uv_loop_t *loop)
{
    ds->loop = loop;
    ds->tfd = -1;
    if (uv_timer_init(loop, &ds->timer) != 0) return -1;
    ds->timer.data = ds;
    uv_unref((uv_handle_t *)&ds->timer);
#ifdef __linux__
    int fd = timerfd_create(CLOCK_MONOTONIC, TFD_NONBLOCK | TFD_CLOEXEC);
    if (fd >= 0 && uv_poll_init(loop, &ds->poll, fd) == 0) {
        ds->poll.data = ds;
        ds->tfd = fd;
        ds->use_tfd = 1;
        uv_poll_start(&ds->poll, UV_READABLE, on_tfd);
        /* Deadlines alone never keep the loop running. */
        uv_unref((uv_handle_t *)&ds->poll);
    } else {
        if (fd >= 0) close(fd);
        srv_log("timerfd: %s; deadlines use millisecond timers", strerror(errno));
    }
#endif
    ds->started = 1;
    return 0;
}

void srv_deadline_arm(srv_deadlines *ds, uv_loop_t *loop, srv_deadline *d, uint64_t at)
{
    if (ds->closed) return;
    if (!ds->started && start(ds, loop) < 0) return;
    if (at == 0) at = 1;
    if (d->idx >= 0) {
        d->at = at;
        down(ds, d->idx);
        up(ds, d->idx);
    } else {
        if (ds->n == ds->cap) {
            int nc = ds->cap ? ds->cap * 2 : 64;
            srv_deadline **nh = realloc(ds->heap, sizeof *nh * (size_t)nc);
            if (!nh) {
                srv_log("deadlines: out of memory; a stream waits for its next state");
                return;
            }
            ds->heap = nh;
            ds->cap = nc;
        }
        d->at = at;
        d->idx = ds->n;
        ds->heap[ds->n++] = d;
        up(ds, d->idx);
    }
    program(ds);
}

void srv_deadline_cancel(srv_deadlines *ds, srv_deadline *d)
{
    if (d->idx < 0 || d->idx >= ds->n || ds->heap[d->idx] != d) { d->idx = -1; return; }
    remove_at(ds, d->idx);
    /* The clock stays set: an early wake-up with nothing due only re-arms. */
}

static void on_poll_closed(uv_handle_t *h)
{
    srv_deadlines *ds = h->data;
    if (ds->tfd >= 0) close(ds->tfd);
    ds->tfd = -1;
}

void srv_deadlines_close(srv_deadlines *ds)
{
    if (ds->closed) return;
    ds->closed = 1;
    for (int i = 0; i < ds->n; i++) ds->heap[i]->idx = -1;
    ds->n = 0;
    free(ds->heap);
    ds->heap = NULL;
    ds->cap = 0;
    if (!ds->started) return;
    uv_close((uv_handle_t *)&ds->timer, NULL);
#ifdef __linux__
    if (ds->tfd >= 0) {
        uv_poll_stop(&ds->poll);
        uv_close((uv_handle_t *)&ds->poll, on_poll_closed);
    }
#endif
}
