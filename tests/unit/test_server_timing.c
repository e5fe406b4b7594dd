/* Issue 16's server pieces, each on its own: the batched f32 -> f16 of raw
 * frames against the codec's scalar rule, the stage histograms' text, and
 * the deadline heap's order and its never-early rule. */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <uv.h>

#include "deadline.h"
#include "encode.h"
#include "latency.h"
#include "net.h"
#include "test.h"
#include "wire.h"

static float from_bits(uint32_t u)
{
    float f;
    memcpy(&f, &u, sizeof f);
    return f;
}

/* Every batch length (the SIMD tail), the edges of the half range
 * (subnormals, ties, overflow, NaN) and a spread of ordinary values. */
static void test_f16_batch_equals_scalar(void)
{
    enum { N = 4099 };
    float *f = malloc(sizeof(float) * N);
    uint8_t *a = malloc(2 * N), *b = malloc(2 * N);
    ASSERT(f && a && b);
    const float edge[] = { 0.0f, -0.0f, 1.0f, -1.0f, 65504.0f, 65520.0f, 1e9f, -1e9f, 6.1035156e-05f,
                           5.9604645e-08f, 2.9802322e-08f, 8.9406967e-08f, 1.0009766f, 1.00048828f,
                           1.00146484f, from_bits(0x7f800000u), from_bits(0xff800000u), from_bits(0x7fc00001u),
                           from_bits(0x7f802000u), from_bits(0x00000001u), 0.05f, 0.0799f };
    size_t ne = sizeof edge / sizeof edge[0];
    uint32_t s = 12345;
    for (size_t i = 0; i < N; i++) {
        s ^= s << 13; s ^= s >> 17; s ^= s << 5;
        f[i] = i < ne ? edge[i] : i % 3 ? from_bits(s) : (float)(s % 100000) * 1e-6f;
    }
    for (size_t n = 0; n <= 40; n++) {
        memset(a, 0xAA, 2 * N); memset(b, 0x55, 2 * N);
        srv__put_f16s(a, f, n, 1);
        srv__put_f16s(b, f, n, 0);
        ASSERT(memcmp(a, b, 2 * n) == 0);
        if (n < N) ASSERT(a[2 * n] == 0xAA); /* nothing past n */
    }
    srv__put_f16s(a, f, N, 1);
    srv__put_f16s(b, f, N, 0);
    for (size_t i = 0; i < N; i++)
        if (a[2 * i] != b[2 * i] || a[2 * i + 1] != b[2 * i + 1])
            test_fail_at(__FILE__, __LINE__, "sample %zu (bits %08x): batch %02x%02x, scalar %02x%02x", i,
                         (unsigned)(*(uint32_t *)(void *)&f[i]), a[2 * i + 1], a[2 * i], b[2 * i + 1], b[2 * i]);
    /* The scalar path is the codec's own rule. */
    uint16_t v = wire_f32_to_f16(f[7]);
    ASSERT_EQ_INT(b[14] | (b[15] << 8), v);
    free(f); free(a); free(b);
}

static unsigned long long metric(const char *text, const char *key)
{
    const char *at = strstr(text, key);
    if (!at) test_fail_at(__FILE__, __LINE__, "no %s in the text", key);
    return strtoull(at + strlen(key), NULL, 10);
}

static void test_histogram_text(void)
{
    srv_latency l;
    memset(&l, 0, sizeof l);
    uint64_t ms = 1000000;
    /* Frame 1: 1 ms of schedule, 0.2 queue, 3 eval, 0.5 encode, 10 hold,
     * 0.4 write; frame 2: no evaluation stamps (zero-length stages). */
    srv_frame_times a = { 100 * ms, 101 * ms, 101 * ms + 200000, 104 * ms + 200000, 104 * ms + 700000 };
    srv_latency_frame(&l, &a, 114 * ms + 700000, 115 * ms + 100000);
    srv_frame_times b = { 200 * ms, 200 * ms, 0, 0, 200 * ms };
    srv_latency_frame(&l, &b, 200 * ms, 200 * ms + 50000);
    size_t need = srv_latency_text(&l, NULL, 0);
    char *t = malloc(need + 1);
    ASSERT(t);
    ASSERT_EQ_INT(srv_latency_text(&l, t, need + 1), need);
    ASSERT_EQ_INT(strlen(t), need);
    for (int s = 0; s < SRV_LAT_NSTAGES; s++) {
        char k[160];
        snprintf(k, sizeof k, "blush_frame_stage_seconds_count{stage=\"%s\"} ", srv_lat_stage_name(s));
        ASSERT_EQ_INT(metric(t, k), 2);
        snprintf(k, sizeof k, "blush_frame_stage_seconds_bucket{stage=\"%s\",le=\"+Inf\"} ", srv_lat_stage_name(s));
        ASSERT_EQ_INT(metric(t, k), 2);
    }
    /* Cumulative buckets put each value at its bound. */
    ASSERT_EQ_INT(metric(t, "{stage=\"eval\",le=\"0.0025\"} "), 1); /* frame 2's zero */
    ASSERT_EQ_INT(metric(t, "{stage=\"eval\",le=\"0.003\"} "), 2);
    ASSERT_EQ_INT(metric(t, "{stage=\"hold\",le=\"0.008\"} "), 1);
    ASSERT_EQ_INT(metric(t, "{stage=\"hold\",le=\"0.01\"} "), 2);
    ASSERT_EQ_INT(metric(t, "{stage=\"total\",le=\"0.0125\"} "), 1);
    ASSERT_EQ_INT(metric(t, "{stage=\"total\",le=\"0.015\"} "), 1);
    ASSERT_EQ_INT(metric(t, "{stage=\"total\",le=\"0.0167\"} "), 2);
    ASSERT_STR_CONTAINS(t, "blush_frame_stage_seconds_sum{stage=\"write\"} 0.000450000");
    /* A short buffer gets a terminated prefix and the full length back. */
    char small[64];
    ASSERT_EQ_INT(srv_latency_text(&l, small, sizeof small), need);
    ASSERT_EQ_INT(strlen(small), sizeof small - 1);
    free(t);
}

typedef struct fired { srv_deadline d; int order; uint64_t when; } fired;
static int nfired;
static srv_deadlines ds;
static uv_loop_t loop;
static fired *again_target;

static void on_due(srv_deadline *d)
{
    fired *f = (fired *)d;
    f->order = ++nfired;
    f->when = srv_now_ns();
    /* Re-arming another from inside a callback, at a time already past. */
    if (again_target && f != again_target && !srv_deadline_armed(&again_target->d) && !again_target->order)
        srv_deadline_arm(&ds, &loop, &again_target->d, 1);
}

static void on_idle_stop(uv_timer_t *t) { uv_stop(t->loop); }

static void test_deadlines_order_and_never_early(void)
{
    ASSERT_EQ_INT(uv_loop_init(&loop), 0);
    memset(&ds, 0, sizeof ds);
    fired f[5];
    memset(f, 0, sizeof f);
    for (int i = 0; i < 5; i++) srv_deadline_init(&f[i].d, on_due);
    uint64_t now = srv_now_ns(), ms = 1000000;
    srv_deadline_arm(&ds, &loop, &f[0].d, now + 30 * ms);
    srv_deadline_arm(&ds, &loop, &f[1].d, now + 10 * ms);
    srv_deadline_arm(&ds, &loop, &f[2].d, now + 20 * ms);
    srv_deadline_arm(&ds, &loop, &f[3].d, now + 15 * ms);
    srv_deadline_arm(&ds, &loop, &f[3].d, now + 40 * ms); /* moved later */
    srv_deadline_cancel(&ds, &f[2].d);
    ASSERT(!srv_deadline_armed(&f[2].d));
    again_target = &f[4];
    uv_timer_t stop;
    uv_timer_init(&loop, &stop);
    uv_timer_start(&stop, on_idle_stop, 200, 0);
    uv_run(&loop, UV_RUN_DEFAULT);
    ASSERT_EQ_INT(f[1].order, 1);
    ASSERT_EQ_INT(f[4].order, 2); /* armed in f[1]'s callback, for "now" */
    ASSERT_EQ_INT(f[0].order, 3);
    ASSERT_EQ_INT(f[3].order, 4);
    ASSERT_EQ_INT(f[2].order, 0);
    ASSERT(f[1].when >= now + 10 * ms);
    ASSERT(f[0].when >= now + 30 * ms);
    ASSERT(f[3].when >= now + 40 * ms);
    srv_deadlines_close(&ds);
    srv_deadline_arm(&ds, &loop, &f[2].d, now); /* closed: ignored */
    ASSERT(!srv_deadline_armed(&f[2].d));
    uv_close((uv_handle_t *)&stop, NULL);
    uv_run(&loop, UV_RUN_DEFAULT);
    ASSERT_EQ_INT(uv_loop_close(&loop), 0);
}

int main(int argc, char **argv)
{
    static const test_case cases[] = {
        TEST(test_f16_batch_equals_scalar),
        TEST(test_histogram_text),
        TEST(test_deadlines_order_and_never_early),
        { 0 },
    };
    return test_main(cases, argc, argv);
}
