/* deadline.h — sub-millisecond deadlines on the loop (issue 16).
 *
 * libuv's timers count whole milliseconds from a loop time cached at the
 * start of each iteration, so a stream gated at 16.667 ms waited 17 ms or
 * more and 60 fps came out as 57. Here every armed deadline sits in one
 * min-heap, and one timerfd (CLOCK_MONOTONIC, absolute: the clock of
 * srv_now_ns) is set to the earliest; a uv_poll on it runs the callbacks of
 * everything due. Where timerfd is missing the heap falls back to a
 * millisecond uv_timer, rounded up (late, never early).
 *
 *     srv_deadline_init(&st->dl, on_due);
 *     srv_deadline_arm(&srv->deadlines, &st->dl, srv_now_ns() + 16666667);
 *     ...
 *     srv_deadline_cancel(&srv->deadlines, &st->dl);   (before freeing st)
 *
 * Loop thread only. The handles start with the first arm; close them once
 * at shutdown (srv_deadlines_close), after which arming does nothing. */
#ifndef BLUSH_SRV_DEADLINE_H
#define BLUSH_SRV_DEADLINE_H

#include <stdint.h>
#include <uv.h>

typedef struct srv_deadline {
    uint64_t at;   /* ns, srv_now_ns's clock */
    int idx;       /* place in the heap, -1 while not armed */
    void (*cb)(struct srv_deadline *d);
} srv_deadline;

typedef struct srv_deadlines {
    uv_loop_t *loop;
    srv_deadline **heap;
    int n, cap;
    int started, closed;
    int tfd;             /* the timerfd, or -1 */
    int use_tfd;         /* 0: the uv_timer fallback */
    uv_poll_t poll;
    uv_timer_t timer;
    uint64_t armed_at;   /* what the clock is set to; 0 = disarmed */
    uint64_t fired;      /* deadlines run, for /metrics */
} srv_deadlines;

void srv_deadline_init(srv_deadline *d, void (*cb)(srv_deadline *d));
/* Arms (or moves) d to `at`; a time already past runs on the next turn. */
void srv_deadline_arm(srv_deadlines *ds, uv_loop_t *loop, srv_deadline *d, uint64_t at);
void srv_deadline_cancel(srv_deadlines *ds, srv_deadline *d);
static inline int srv_deadline_armed(const srv_deadline *d) { return d->idx >= 0; }
void srv_deadlines_close(srv_deadlines *ds);

#endif
