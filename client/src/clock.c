/* The clock estimate: each PONG is a sample of the server clock's
 * offset; the one with the shortest round trip of the last SYNC_SAMPLES
 * wins. */
#include "client_internal.h"

void bc_clock_sample(blush_client *c, uint64_t t_send, uint64_t t_recv, uint64_t server_time,
                         uint64_t *rtt_out, int64_t *off_out)
{
    uint64_t rtt = t_recv - t_send;
    /* The server read its clock somewhere inside the round trip; the
     * midpoint is the estimate with the smallest worst-case error. */
    int64_t off = (int64_t)(server_time - (t_send + rtt / 2));
    *rtt_out = rtt;
    *off_out = off;
    c->offset[c->sample_pos] = off;
    c->rtt[c->sample_pos] = rtt;
    c->sample_pos = (c->sample_pos + 1) % SYNC_SAMPLES;
    if (c->nsamples < SYNC_SAMPLES) c->nsamples++;
    int best = 0;
    for (int i = 1; i < c->nsamples; i++)
        if (c->rtt[i] < c->rtt[best]) best = i;
    c->best_offset = c->offset[best];
    c->best_rtt = c->rtt[best];
    c->synced = 1;
}

void bc_on_sync_timer(uv_timer_t *t)
{
    blush_client *c = t->data;
    if (c->state == ST_READY) bc_send_ping(c, 1, NULL, NULL);
}

int blush_client_clock(const blush_client *c, int64_t *offset_ns, uint64_t *rtt_ns)
{
    if (offset_ns) *offset_ns = 0;
    if (rtt_ns) *rtt_ns = 0;
    if (!c->synced) return BLUSH_CLIENT_ENOTFOUND;
    if (offset_ns) *offset_ns = c->best_offset;
    if (rtt_ns) *rtt_ns = c->best_rtt;
    return 0;
}
