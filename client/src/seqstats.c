/* Frame accounting shared by `watch` and `loadtest`: one definition of
 * "dropped" (blush_client.h, docs/CLIENT.md), kept pure so that a unit test
 * can replay any sequence of frames and reconnects. */
#include <string.h>

#include "blush_client.h"

void blush_client_seq_stats_init(blush_client_seq_stats *s) { memset(s, 0, sizeof *s); }

void blush_client_seq_stats_frame(blush_client_seq_stats *s, uint32_t state_seq, uint64_t t_recv)
{
    s->frames++;
    if (s->have_t && t_recv > s->last_t && t_recv - s->last_t > s->max_gap_ns) s->max_gap_ns = t_recv - s->last_t;
    s->last_t = t_recv;
    s->have_t = 1;
    /* Seq 0 is a fresh instance's initial state, not an operator's: taking
     * it as the reference would count every state before the operator's
     * restored one (0 -> N) as dropped. */
    if (state_seq == 0) return;
    if (s->have_seq && state_seq > s->last_seq) {
        uint64_t gap = (uint64_t)(state_seq - s->last_seq - 1);
        if (s->reconnected) s->dropped_reconnect += gap;
        else s->dropped += gap;
    }
    s->last_seq = state_seq;
    s->have_seq = 1;
    s->reconnected = 0;
}

void blush_client_seq_stats_reconnect(blush_client_seq_stats *s) { s->reconnected = 1; }
