/* blushd's latency breakdown and max_fps gate (issue 16), from outside:
 *   - /metrics' per-stage histograms count every FRAME written, once per
 *     stage, with cumulative buckets, and their sums add up;
 *   - the gate's two rules read from the frames' own t_ready (no clock of
 *     this process, no speed): consecutive frames of a stream at least
 *     interval/2 - 2 ms apart (a frame is computed at most half an interval
 *     before its slot, and slots are interval - 2 ms after the last send),
 *     and no more than one frame over max_fps across the whole run; and
 *     never an older state's frame after a newer one's. */
#include <stdlib.h>
#include <string.h>

#include "srvtest.h"
#include "test.h"
#include "wire.h"

static const char *AF[] = { "anger" };

/* One value out of a /metrics text (srvtest's scrape_all). */
static double value_of(const char *text, const char *key)
{
    char k[200];
    snprintf(k, sizeof k, "\n%s ", key);
    const char *at = strstr(text, k);
    if (!at) test_fail_at(__FILE__, __LINE__, "no %s in /metrics", key);
    return strtod(at + strlen(k), NULL);
}

static const char *const stages[] = { "schedule", "queue", "eval", "encode", "hold", "write", "total" };

static void test_histograms_count_every_frame(void)
{
    server sv;
    start_server_args(&sv, NULL, 1);
    client op, v1, v2;
    hello(&op, sv.port);
    hello(&v1, sv.port);
    hello(&v2, sv.port);
    uint32_t ho = do_open(&op, "ann", "lat");
    uint32_t h1 = do_open(&v1, "ann", "lat");
    uint32_t h2 = do_open(&v2, "ann", "lat");
    uint32_t s1 = subscribe(&v1, h1, 1, WIRE_ENC_F32, 0, 0, 0);
    uint32_t s2 = subscribe(&v2, h2, 1, WIRE_ENC_F16, 0, 0, 0);
    frame f;
    ASSERT_EQ_INT(next_frame(&v1, s1, &f, 5000), 1); free(f.data);
    ASSERT_EQ_INT(next_frame(&v2, s2, &f, 5000), 1); free(f.data);
    /* Eight changes, each seen by both viewers before the next. */
    for (int i = 1; i <= 8; i++) {
        float w[] = { (float)i / 10.0f };
        set_state_ok(&op, ho, (uint32_t)i, 1.0f, 1, AF, w);
        ASSERT_EQ_INT(next_frame(&v1, s1, &f, 5000), 1);
        ASSERT_EQ_INT(f.f.state_seq, i); free(f.data);
        ASSERT_EQ_INT(next_frame(&v2, s2, &f, 5000), 1);
        ASSERT_EQ_INT(f.f.state_seq, i); free(f.data);
    }
    usleep(100000); /* the last write callbacks */
    char *t = scrape_all(sv.mport);
    double sent = value_of(t, "blush_frames_sent_total");
    ASSERT_EQ_INT(sent, 18); /* 2 viewers x (1 initial + 8) */
    double sum_parts = 0, sum_total = 0;
    for (int s = 0; s < 7; s++) {
        char k[160];
        snprintf(k, sizeof k, "blush_frame_stage_seconds_count{stage=\"%s\"}", stages[s]);
        ASSERT_EQ_INT(value_of(t, k), sent);
        snprintf(k, sizeof k, "blush_frame_stage_seconds_bucket{stage=\"%s\",le=\"+Inf\"}", stages[s]);
        ASSERT_EQ_INT(value_of(t, k), sent);
        /* Cumulative: never decreasing, ending at the count. */
        char pre[120];
        snprintf(pre, sizeof pre, "blush_frame_stage_seconds_bucket{stage=\"%s\",le=\"", stages[s]);
        double prev = 0;
        int nb = 0;
        for (const char *p = strstr(t, pre); p; p = strstr(p + 1, pre)) {
            const char *v = strstr(p, "} ");
            ASSERT(v != NULL);
            double c = strtod(v + 2, NULL);
            ASSERT_GE(c, prev);
            prev = c;
            nb++;
        }
        ASSERT_GE(nb, 20); /* sub-millisecond buckets up to a second and +Inf */
        ASSERT_EQ_INT(prev, sent);
        snprintf(k, sizeof k, "blush_frame_stage_seconds_sum{stage=\"%s\"}", stages[s]);
        double sum = value_of(t, k);
        ASSERT_GE(sum, 0);
        if (s < 6) sum_parts += sum;
        else sum_total = sum;
    }
    /* Evaluation happened (9 products, shared), and the stages tile the
     * total: each frame's six stages add up to its total exactly, so the
     * sums do too (up to the text's 1 ns rounding per value). */
    ASSERT_GT(value_of(t, "blush_frame_stage_seconds_sum{stage=\"eval\"}"), 0);
    ASSERT_NEAR(sum_parts, sum_total, 1e-7 * 7);
    ASSERT_EQ_INT(value_of(t, "blush_frames_computed_total"), 18); /* f32 and f16: two keys */
    cl_close(&op); cl_close(&v1); cl_close(&v2);
    stop_server(&sv);
}

static void test_fps_gate_from_t_ready(void)
{
    server sv;
    start_server(&sv);
    client op, v;
    hello(&op, sv.port);
    hello(&v, sv.port);
    uint32_t ho = do_open(&op, "ann", "gate");
    uint32_t hv = do_open(&v, "ann", "gate");
    const int fps = 20;
    const double interval = 1e9 / fps, tol = 2e6;
    uint32_t s = subscribe(&v, hv, 1, WIRE_ENC_F32, 0, 0, fps);
    /* States every 4 ms for ~1.2 s, five times faster than the stream may
     * go; the viewer reads afterwards (small frames: the kernel keeps them,
     * and their t_ready are the server's, whenever they are read). */
    for (int i = 1; i <= 300; i++) {
        float w[] = { (float)(i % 97) / 100.0f + 0.01f };
        send_state(&op, ho, (uint32_t)i, 1.0f, 1, AF, w, 0);
        usleep(4000);
    }
    float wl[] = { 0.995f };
    set_state_ok(&op, ho, 1000, 1.0f, 1, AF, wl);
    uint64_t tr[256];
    uint32_t sq[256];
    int n = 0;
    uint32_t last = 0;
    frame f;
    while (n < 256 && next_frame(&v, s, &f, 1500) == 1) {
        sq[n] = f.f.state_seq;
        tr[n++] = f.f.t_ready;
        last = f.f.state_seq;
        free(f.data);
    }
    ASSERT_EQ_INT(last, 1000); /* the latest state arrives in the end */
    ASSERT_GE(n, 3);
    for (int i = 1; i < n; i++) {
        /* Latest wins: never an older state after a newer one. */
        if (sq[i] < sq[i - 1]) test_fail_at(__FILE__, __LINE__, "frame %d shows seq %u after seq %u", i, sq[i], sq[i - 1]);
        double d = (double)(tr[i] - tr[i - 1]);
        if (d < interval / 2 - tol)
            test_fail_at(__FILE__, __LINE__, "frames %d and %d (seq %u, %u): t_ready %.3f ms apart, the gate allows %.3f",
                         i - 1, i, sq[i - 1], sq[i], d / 1e6, (interval / 2 - tol) / 1e6);
    }
    /* The rate rule: frame j goes at least (j - i - 1) intervals after
     * frame i; t_ready is at most half an interval before its send. */
    for (int i = 0; i < n; i++)
        for (int j = i + 2; j < n; j++)
            ASSERT_GE((double)(tr[j] - tr[i]), (j - i - 1) * interval - interval / 2);
    cl_close(&op); cl_close(&v);
    stop_server(&sv);
}

int main(int argc, char **argv)
{
    static const test_case cases[] = {
        TEST(test_histograms_count_every_frame),
        TEST(test_fps_gate_from_t_ready),
        { 0 },
    };
    return test_main(cases, argc, argv);
}
