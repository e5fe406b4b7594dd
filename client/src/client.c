/* The client's lifetime: create (configuration checked, the address
 * resolved before the loop runs), destroy (BYE, then every handle closed
 * before the memory goes), the accessors, and the helpers every file of
 * the library uses. The other jobs: client_internal.h. */
#include <errno.h>
#include <netdb.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>

#include "client_internal.h"

_Static_assert(BLUSH_CLIENT_ERROR_COUNT == WIRE_ERROR_COUNT, "blush_client.h and wire.h count error codes alike");

uint64_t blush_client_now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000ull + (uint64_t)ts.tv_nsec;
}

int bc_grow_ptrs(void ***arr, uint32_t *cap, uint32_t need)
{
    if (need <= *cap) return 0;
    uint32_t nc = *cap ? *cap * 2 : 8;
    while (nc < need) nc *= 2;
    void **p = realloc(*arr, sizeof(void *) * nc);
    if (!p) return -1;
    *arr = p;
    *cap = nc;
    return 0;
}

static int resolve(blush_client *c, blush_client_error *err)
{
    if (!strncmp(c->host, "unix:", 5)) {
        memmove(c->host, c->host + 5, strlen(c->host + 5) + 1);
        if (!c->host[0]) return blush_client_error_set(err, BLUSH_CLIENT_EINVAL, "empty unix socket path");
        c->is_pipe = 1;
        return 0;
    }
    const char *h = strcmp(c->host, "localhost") ? c->host : "127.0.0.1";
    if (uv_ip4_addr(h, c->cfg.port, (struct sockaddr_in *)&c->addr) == 0) return 0;
    if (uv_ip6_addr(h, c->cfg.port, (struct sockaddr_in6 *)&c->addr) == 0) return 0;
    /* A name: resolved once, here, before the loop runs (creation is
     * setup; the loop itself never blocks on DNS). */
    struct addrinfo hints = { .ai_socktype = SOCK_STREAM }, *res = NULL;
    int rc = getaddrinfo(c->host, NULL, &hints, &res);
    if (rc != 0 || !res)
        return blush_client_error_set(err, BLUSH_CLIENT_ECONNECT, "cannot resolve \"%s\": %s", c->host,
                                      gai_strerror(rc));
    memcpy(&c->addr, res->ai_addr, res->ai_addrlen);
    if (res->ai_family == AF_INET) ((struct sockaddr_in *)&c->addr)->sin_port = htons((uint16_t)c->cfg.port);
    else ((struct sockaddr_in6 *)&c->addr)->sin6_port = htons((uint16_t)c->cfg.port);
    freeaddrinfo(res);
    return 0;
}

static int copy_cfg_str(char *dst, size_t cap, const char *src, const char *def, const char *what,
                        blush_client_error *err)
{
    if (!src) src = def;
    size_t n = strlen(src);
    if (n >= cap) return blush_client_error_set(err, BLUSH_CLIENT_EINVAL, "%s is longer than %zu bytes", what, cap - 1);
    memcpy(dst, src, n + 1);
    return 0;
}

int blush_client_create(uv_loop_t *loop, const blush_client_config *cfg, blush_client **out,
                        blush_client_error *err)
{
    *out = NULL;
    if (!loop || !cfg) return blush_client_error_set(err, BLUSH_CLIENT_EINVAL, "no loop or config");
    blush_client *c = calloc(1, sizeof *c);
    if (!c) return blush_client_error_set(err, BLUSH_CLIENT_ENOMEM, "out of memory");
    c->loop = loop;
    c->cfg = *cfg;
    if (!c->cfg.port) c->cfg.port = WIRE_DEFAULT_PORT;
    if (!c->cfg.backoff_ms) c->cfg.backoff_ms = BLUSH_CLIENT_DEFAULT_BACKOFF_MS;
    if (!c->cfg.backoff_cap_ms) c->cfg.backoff_cap_ms = BLUSH_CLIENT_DEFAULT_BACKOFF_CAP_MS;
    if (!c->cfg.handshake_ms) c->cfg.handshake_ms = BLUSH_CLIENT_DEFAULT_HANDSHAKE_MS;
    if (!c->cfg.sync_ms) c->cfg.sync_ms = BLUSH_CLIENT_DEFAULT_SYNC_MS;
    if (!c->cfg.max_message) c->cfg.max_message = BLUSH_CLIENT_DEFAULT_MAX_MESSAGE;
    int rc;
    if ((rc = copy_cfg_str(c->host, sizeof c->host, cfg->host, "127.0.0.1", "host", err)) < 0 ||
        (rc = copy_cfg_str(c->token, sizeof c->token, cfg->token, "blush", "token", err)) < 0 ||
        (rc = copy_cfg_str(c->name, sizeof c->name, cfg->name, "blush-client", "client name", err)) < 0 ||
        (rc = copy_cfg_str(c->token_hint, sizeof c->token_hint, cfg->token_hint, "blush_client_config.token",
                           "token hint", err)) < 0)
        goto fail;
    c->token_defaulted = !cfg->token;
    if (c->cfg.port < 1 || c->cfg.port > 65535 || c->cfg.backoff_ms < 1 || c->cfg.backoff_cap_ms < c->cfg.backoff_ms ||
        c->cfg.handshake_ms < 1 || c->cfg.max_message < 64) {
        rc = blush_client_error_set(err, BLUSH_CLIENT_EINVAL, "invalid client configuration");
        goto fail;
    }
    if (!c->token[0] || !wire_name_valid(wire_cstr(c->name))) {
        rc = blush_client_error_set(err, BLUSH_CLIENT_EINVAL, "token empty or client name \"%s\" not [A-Za-z0-9_.-]{1,63}",
                                    c->name);
        goto fail;
    }
    if ((rc = resolve(c, err)) < 0) goto fail;
    c->kdiscard = c->cfg.discard_payload && !c->is_pipe;
    c->rng = blush_client_now() ^ (uint64_t)(uintptr_t)c ^ 0x9e3779b97f4a7c15ull;
    if (!c->rng) c->rng = 1;
    uv_timer_init(loop, &c->timer);
    uv_timer_init(loop, &c->sync_timer);
    c->timer.data = c;
    c->sync_timer.data = c;
    c->freed_handles_pending = 2;
    *out = c;
    bc_start_connect(c);
    return 0;
fail:
    free(c);
    return rc;
}

static void free_all(blush_client *c)
{
    for (uint32_t i = 0; i < c->nrigs; i++) free(c->rigs[i]);
    for (uint32_t i = 0; i < c->nstreams; i++) free(c->streams[i]);
    free(c->rigs);
    free(c->streams);
    bc_req *q = c->head;
    while (q) { bc_req *n = q->next; free(q); q = n; }
    q = c->dhead;
    while (q) { bc_req *n = q->next; bc_req_free(q); q = n; }
    free(c->rbuf);
    free(c);
}

void bc_maybe_free(blush_client *c)
{
    if (c->stopping && c->freed_handles_pending == 0) free_all(c);
}

static void on_timer_closed(uv_handle_t *h)
{
    blush_client *c = h->data;
    c->freed_handles_pending--;
    bc_maybe_free(c);
}

static void on_bye_shutdown(uv_shutdown_t *req, int status)
{
    (void)status;
    conn *cn = req->data;
    if (!uv_is_closing(&cn->h.handle)) uv_close(&cn->h.handle, bc_on_conn_closed);
}

void blush_client_destroy(blush_client *c)
{
    if (!c || c->stopping) return;
    c->stopping = 1;
    conn *cn = c->cn;
    /* A server that stopped reading would hold a shutdown forever. */
    if (cn && c->state == ST_READY && uv_stream_get_write_queue_size(&cn->h.stream) < 65536) {
        /* BYE, then a shutdown that completes once it is written: the close
         * must not cancel the BYE still in the write queue. */
        wire_msg m = { .type = WIRE_BYE, .id = ++c->next_id };
        bc_send_msg(c, &m);
        uv_read_stop(&cn->h.stream);
        c->cn = NULL;
        cn->dead = 1;
        cn->sreq.data = cn;
        if (uv_shutdown(&cn->sreq, &cn->h.stream, on_bye_shutdown) < 0) uv_close(&cn->h.handle, bc_on_conn_closed);
    } else {
        bc_conn_close(c);
    }
    uv_close((uv_handle_t *)&c->timer, on_timer_closed);
    uv_close((uv_handle_t *)&c->sync_timer, on_timer_closed);
}

int blush_client_ready(const blush_client *c) { return c->state == ST_READY; }

const blush_client_welcome *blush_client_welcome_info(const blush_client *c) { return &c->welcome; }

const blush_client_stats *blush_client_get_stats(const blush_client *c) { return &c->stats; }

int bc_check_usable(blush_client *c, blush_client_error *err)
{
    if (c->stopping || c->state == ST_STOPPED)
        return blush_client_error_set(err, BLUSH_CLIENT_ESTOPPED, "client stopped");
    return 0;
}

int blush_client_pause_reading(blush_client *c, int paused)
{
    if (bc_check_usable(c, NULL) < 0) return BLUSH_CLIENT_ESTOPPED;
    c->paused = paused ? 1 : 0;
    if (c->cn && !c->cn->dead && c->state >= ST_HANDSHAKE) {
        if (paused) uv_read_stop(&c->cn->h.stream);
        else uv_read_start(&c->cn->h.stream, bc_on_alloc, bc_on_read);
    }
    return 0;
}
