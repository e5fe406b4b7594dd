/* Defaults and the option table of srv_limits.h. */
#include "srv_limits.h"

#include <errno.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

void srv_limits_default(srv_limits *l)
{
    l->max_connections = 256;
    l->max_payload = 64u * 1024 * 1024 + 4096;
    l->max_width = 4096;
    l->max_height = 4096;
    l->max_fps = 60;
    l->max_subscriptions = 16;
    l->max_handles = 64;
    l->handshake_timeout_ms = 5000;
    l->idle_timeout_ms = 300000;
    l->output_cap = (size_t)256 * 1024 * 1024;
    l->reply_backlog = 1024 * 1024;
    l->notsent_lowat = 16 * 1024;
    l->eval_threads = 2;
    l->pool_threads = 0;
    l->max_uploads = 2;
    l->linger_ms = 2000;
    l->stale_upload_s = 3600;
    l->http_head_max = 8192;
    l->web_file_max = (size_t)4 * 1024 * 1024;
    l->web_total_max = (size_t)32 * 1024 * 1024;
    l->product_cache_rig = (size_t)64 * 1024 * 1024;
    l->product_cache_max = (size_t)256 * 1024 * 1024;
    l->metrics_max_connections = 16;
    l->metrics_timeout_ms = 5000;
    l->fd_reserve = 32;
    l->shutdown_drain_ms = 5000;
}

#define OPT(n, field, kind, lo, hi, help) { n, help, offsetof(srv_limits, field), kind, lo, hi }

const srv_limit_option srv_limit_options[] = {
    OPT("max-connections", max_connections, SRV_LIMIT_INT, 1, 100000, "connections at once (256)"),
    OPT("max-payload", max_payload, SRV_LIMIT_U32, 4096, 4294967295.0, "bytes of a client message after HELLO (67112960)"),
    OPT("max-width", max_width, SRV_LIMIT_INT, 1, 16384, "largest frame width (4096)"),
    OPT("max-height", max_height, SRV_LIMIT_INT, 1, 16384, "largest frame height (4096)"),
    OPT("max-fps", max_fps, SRV_LIMIT_INT, 1, 1000, "frames per second per stream (60)"),
    OPT("max-subscriptions", max_subscriptions, SRV_LIMIT_INT, 1, 4096, "streams per connection (16)"),
    OPT("max-handles", max_handles, SRV_LIMIT_INT, 1, 65536, "open handles per connection (64)"),
    OPT("handshake-timeout", handshake_timeout_ms, SRV_LIMIT_INT, 1, 3600000, "ms from accept to HELLO (5000)"),
    OPT("idle-timeout", idle_timeout_ms, SRV_LIMIT_INT, 1, 86400000, "ms without traffic before a close (300000)"),
    OPT("output-cap", output_cap, SRV_LIMIT_SIZE, 65536, 1e15, "bytes queued for one client before it is dropped (268435456)"),
    OPT("reply-backlog", reply_backlog, SRV_LIMIT_SIZE, 4096, 1e15, "reply bytes queued before reading pauses (1048576)"),
    OPT("notsent-lowat", notsent_lowat, SRV_LIMIT_INT, 1024, 1 << 30, "unsent bytes the kernel may hold per socket (16384)"),
    OPT("eval-threads", eval_threads, SRV_LIMIT_INT, 1, 256, "threads taking evaluation jobs (2)"),
    OPT("threads", pool_threads, SRV_LIMIT_INT, 0, 1024, "worker pool threads, 0 = one per CPU (0)"),
    OPT("max-uploads", max_uploads, SRV_LIMIT_INT, 1, 64, "uploads computed at once (2)"),
    OPT("linger", linger_ms, SRV_LIMIT_INT, 1, 600000, "ms a closing connection may flush (2000)"),
    OPT("stale-upload", stale_upload_s, SRV_LIMIT_INT, 0, 100000000, "s after which an interrupted upload's temporary file is removed at (re)load, 0 = never (3600)"),
    OPT("http-head-max", http_head_max, SRV_LIMIT_INT, 1024, 1 << 20, "bytes of an HTTP request head on --http (8192)"),
    OPT("web-file-max", web_file_max, SRV_LIMIT_SIZE, 1024, 1e10, "largest web client file served (4194304)"),
    OPT("web-total-max", web_total_max, SRV_LIMIT_SIZE, 1024, 1e11, "web client files in all (33554432)"),
    OPT("product-cache-rig", product_cache_rig, SRV_LIMIT_SIZE, 1, 1e15, "bytes of cached frames per rig (67108864)"),
    OPT("product-cache", product_cache_max, SRV_LIMIT_SIZE, 1, 1e15, "bytes of cached frames in all (268435456)"),
    OPT("metrics-max-connections", metrics_max_connections, SRV_LIMIT_INT, 1, 10000, "--metrics connections at once (16)"),
    OPT("metrics-timeout", metrics_timeout_ms, SRV_LIMIT_INT, 1, 3600000, "ms for a --metrics request and its response (5000)"),
    OPT("fd-reserve", fd_reserve, SRV_LIMIT_INT, 8, 100000, "descriptors kept free below RLIMIT_NOFILE (32)"),
    OPT("shutdown-drain", shutdown_drain_ms, SRV_LIMIT_INT, 1, 600000, "ms SIGTERM waits for connections to flush (5000)"),
};
const int srv_limit_noptions = (int)(sizeof srv_limit_options / sizeof srv_limit_options[0]);

int srv_limits_set(srv_limits *l, const char *name, const char *value)
{
    for (int i = 0; i < srv_limit_noptions; i++) {
        const srv_limit_option *o = &srv_limit_options[i];
        if (strcmp(o->name, name) != 0) continue;
        if (!value || !*value) return -2;
        char *end;
        errno = 0;
        double v = strtod(value, &end);
        if (errno || *end || !isfinite(v) || v != floor(v) || v < o->lo || v > o->hi) return -2;
        char *p = (char *)l + o->offset;
        switch (o->kind) {
        case SRV_LIMIT_INT: *(int *)p = (int)v; break;
        case SRV_LIMIT_U32: *(uint32_t *)p = (uint32_t)v; break;
        default: *(size_t *)p = (size_t)v; break;
        }
        return 0;
    }
    return -1;
}
