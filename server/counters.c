/* The counters' own code (net layer, counters.h): bumping the eval
 * histogram and naming the Live Link drop reasons. It sits below every
 * layer that counts, so rigs.c and livelink.c reach it with a downward
 * call, and metrics.c, which prints, reads the same names. */
#include "counters.h"

/* Evaluation plus encoding, seconds: from a small map's raw f32 frame to a
 * large JPEG. */
const double srv_hist_bounds[SRV_HIST_BUCKETS] = {
    0.0005, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0,
};

void srv_metrics_eval(srv_metrics *m, double seconds)
{
    m->eval_count++;
    m->eval_sum += seconds;
    for (int i = 0; i < SRV_HIST_BUCKETS; i++)
        if (seconds <= srv_hist_bounds[i]) m->eval_buckets[i]++;
}

const char *srv_ll_reason_label(int i)
{
    if (i >= 0 && i < WIRE_LL_NERR) return wire_ll_err_label(-(i + 1));
    switch (i) {
#define SRV__LL_REASON_CASE(name, label) case SRV_LL_##name: return label;
        SRV_LL_REASON_MAP(SRV__LL_REASON_CASE)
#undef SRV__LL_REASON_CASE
    default: return "unknown";
    }
}
