/* Frame accounting of watch and loadtest (blush_client_seq_stats): seq
 * gaps, the seq-0 frame of a restarted server's fresh instance, gaps that
 * span a reconnect, and the largest interval between frames. */
#include <string.h>

#include "blush_client.h"
#include "test.h"

#define MS 1000000ull

static void feed(blush_client_seq_stats *s, const int *seqs, int n, uint64_t *t, uint64_t step)
{
    /* -1 in the list marks a reconnect. */
    for (int i = 0; i < n; i++) {
        if (seqs[i] < 0) {
            blush_client_seq_stats_reconnect(s);
            continue;
        }
        *t += step;
        blush_client_seq_stats_frame(s, (uint32_t)seqs[i], *t);
    }
}

static void test_gaps_within_a_connection(void)
{
    blush_client_seq_stats s;
    blush_client_seq_stats_init(&s);
    uint64_t t = 0;
    /* The initial frame (seq 0), then the operator's states with 2 and 5-6 skipped. */
    const int seq[] = { 0, 1, 3, 4, 7, 8 };
    feed(&s, seq, 6, &t, 16 * MS);
    ASSERT_EQ_INT(s.frames, 6);
    ASSERT_EQ_INT(s.dropped, 3);
    ASSERT_EQ_INT(s.dropped_reconnect, 0);
    ASSERT_EQ_INT(s.max_gap_ns, 16 * MS);
    /* A repeated seq (another stream's trailing frame of the same state) adds nothing. */
    blush_client_seq_stats_frame(&s, 8, t + 5 * MS);
    ASSERT_EQ_INT(s.dropped, 3);
    ASSERT_EQ_INT(s.frames, 7);
}

/* The case the old accounting got wrong: after a reconnect to a restarted
 * server, a viewer sees the fresh instance's seq 0 before the operator's
 * restored state N. The old rule took 0 as the reference and counted N-1
 * drops (here 39); the states between the last frame before the loss (7)
 * and N=40 were lost to the outage, and are counted apart. */
static void test_seq0_after_reconnect(void)
{
    blush_client_seq_stats s;
    blush_client_seq_stats_init(&s);
    uint64_t t = 0;
    const int before[] = { 5, 6, 7 };
    feed(&s, before, 3, &t, 16 * MS);
    blush_client_seq_stats_reconnect(&s);
    t += 250 * MS; /* the outage */
    blush_client_seq_stats_frame(&s, 0, t);
    t += 4 * MS;
    blush_client_seq_stats_frame(&s, 40, t);
    t += 16 * MS;
    blush_client_seq_stats_frame(&s, 41, t);
    ASSERT_EQ_INT(s.frames, 6);
    ASSERT_EQ_INT(s.dropped, 0);
    ASSERT_EQ_INT(s.dropped_reconnect, 40 - 7 - 1);
    ASSERT_EQ_INT(s.max_gap_ns, 250 * MS);
    /* Later gaps are ordinary drops again. */
    blush_client_seq_stats_frame(&s, 44, t + 16 * MS);
    ASSERT_EQ_INT(s.dropped, 2);
    ASSERT_EQ_INT(s.dropped_reconnect, 32);
}

static void test_reconnect_without_seq0(void)
{
    blush_client_seq_stats s;
    blush_client_seq_stats_init(&s);
    uint64_t t = 0;
    /* The operator's state came back first: 3 -> 9 spans the outage. */
    const int seq[] = { 2, 3, -1, 9, 10, -1, 0, 0, 10, 12 };
    feed(&s, seq, 10, &t, 10 * MS);
    ASSERT_EQ_INT(s.frames, 8);
    ASSERT_EQ_INT(s.dropped, 1);           /* 10 -> 12 */
    ASSERT_EQ_INT(s.dropped_reconnect, 5); /* 3 -> 9; 10 -> 0 -> 0 -> 10 adds none */
}

static void test_first_frame_and_restart_numbering(void)
{
    blush_client_seq_stats s;
    memset(&s, 0, sizeof s); /* a zeroed struct is a valid start */
    /* The window may start in the middle: the first frame is no gap. */
    blush_client_seq_stats_frame(&s, 100, 1000);
    ASSERT_EQ_INT(s.dropped, 0);
    ASSERT_EQ_INT(s.max_gap_ns, 0);
    /* An operator that restarted counts from 1 again: no drops, new reference. */
    blush_client_seq_stats_frame(&s, 1, 2000);
    blush_client_seq_stats_frame(&s, 3, 2500);
    ASSERT_EQ_INT(s.dropped, 1);
    ASSERT_EQ_INT(s.max_gap_ns, 1000);
}

static const test_case cases[] = {
    TEST(test_gaps_within_a_connection),
    TEST(test_seq0_after_reconnect),
    TEST(test_reconnect_without_seq0),
    TEST(test_first_frame_and_restart_numbering),
    { 0 },
};

int main(int argc, char **argv) { return test_main(cases, argc, argv); }
