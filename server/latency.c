/* Per-stage frame latency histograms (latency.h). */
#include <stdarg.h>
#include <stdio.h>

#include "latency.h"

const double srv_lat_bounds[SRV_LAT_NBUCKETS] = {
    0.0001, 0.0002, 0.0003, 0.0005, 0.00075, 0.001, 0.0015, 0.002, 0.0025, 0.003,
    0.004,  0.005,  0.006,  0.008,  0.010,   0.0125, 0.015, 0.0167, 0.020, 0.025,
    0.030,  0.0333, 0.040,  0.050,  0.075,   0.100,  0.200, 0.350, 0.500, 1.000,
};

static const char *const names[SRV_LAT_NSTAGES] = {
#define X(e, s) s,
    SRV_LAT_STAGE_MAP(X)
#undef X
};

const char *srv_lat_stage_name(int stage)
{
    return stage >= 0 && stage < SRV_LAT_NSTAGES ? names[stage] : "?";
}

static void observe(srv_latency *l, int stage, uint64_t from, uint64_t to)
{
    double s = from && to > from ? (double)(to - from) * 1e-9 : 0.0;
    l->count[stage]++;
    l->sum[stage] += s;
    for (int i = 0; i < SRV_LAT_NBUCKETS; i++)
        if (s <= srv_lat_bounds[i]) { l->bucket[stage][i]++; return; }
}

void srv_latency_frame(srv_latency *l, const srv_frame_times *t, uint64_t t_first, uint64_t t_last)
{
    /* A job that failed before it stamped the end of its evaluation
     * still counts, as zero-length stages. */
    uint64_t e0 = t->t_eval0 ? t->t_eval0 : t->t_queued;
    uint64_t e1 = t->t_eval1 ? t->t_eval1 : e0;
    observe(l, SRV_LAT_SCHEDULE, t->t_state, t->t_queued);
    observe(l, SRV_LAT_QUEUE, t->t_queued, e0);
    observe(l, SRV_LAT_EVAL, e0, e1);
    observe(l, SRV_LAT_ENCODE, e1, t->t_ready);
    observe(l, SRV_LAT_HOLD, t->t_ready, t_first);
    observe(l, SRV_LAT_WRITE, t_first, t_last);
    observe(l, SRV_LAT_TOTAL, t->t_state, t_last);
}

typedef struct out { char *p; size_t cap, n; } out;

static void put(out *o, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static void put(out *o, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    size_t room = o->n < o->cap ? o->cap - o->n : 0;
    int k = vsnprintf(room ? o->p + o->n : NULL, room, fmt, ap);
    va_end(ap);
    if (k > 0) o->n += (size_t)k;
}

size_t srv_latency_text(const srv_latency *l, char *buf, size_t cap)
{
    out o = { buf, cap, 0 };
    if (buf && cap) buf[0] = 0;
    put(&o, "# HELP blush_frame_stage_seconds Time of each stage of a written frame (server clock): "
            "schedule, queue, eval, encode, hold, write, and total (state received to last byte written).\n"
            "# TYPE blush_frame_stage_seconds histogram\n");
    for (int s = 0; s < SRV_LAT_NSTAGES; s++) {
        uint64_t cum = 0;
        for (int i = 0; i < SRV_LAT_NBUCKETS; i++) {
            cum += l->bucket[s][i];
            put(&o, "blush_frame_stage_seconds_bucket{stage=\"%s\",le=\"%g\"} %llu\n", names[s], srv_lat_bounds[i],
                (unsigned long long)cum);
        }
        put(&o, "blush_frame_stage_seconds_bucket{stage=\"%s\",le=\"+Inf\"} %llu\n", names[s],
            (unsigned long long)l->count[s]);
        put(&o, "blush_frame_stage_seconds_sum{stage=\"%s\"} %.9f\n", names[s], l->sum[s]);
        put(&o, "blush_frame_stage_seconds_count{stage=\"%s\"} %llu\n", names[s], (unsigned long long)l->count[s]);
    }
    put(&o, "# HELP blush_frame_writes_blocked_total Frames whose first write found the socket full or its queue busy.\n"
            "# TYPE blush_frame_writes_blocked_total counter\nblush_frame_writes_blocked_total %llu\n",
        (unsigned long long)l->writes_blocked);
    return o.n;
}
