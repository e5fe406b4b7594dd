/* srv_limits.h — every limit of blushd in one place, each with its reason and
 * default; each is also a command-line option (srv_limits_options, printed by
 * `blushd --help`). Zero is never a valid value: an operator who wants "no
 * limit" sets a large number on purpose. */
#ifndef BLUSH_SRV_LIMITS_H
#define BLUSH_SRV_LIMITS_H

#include <stddef.h>
#include <stdint.h>

typedef struct srv_limits {
    /* Connections at once. Each costs a read buffer (up to max_payload
     * while a large message arrives) and up to two frames per stream. */
    int max_connections;              /* 256 */
    /* Client-to-server payload after WELCOME: a 4096² f32 neutral upload
     * (64 MiB) plus its names. Before WELCOME the protocol fixes 4096. */
    uint32_t max_payload;             /* 64 MiB + 4 KiB */
    /* Largest frame side a subscription may ask for; 4096² albedo as f32 is
     * already 192 MiB per frame. */
    int max_width, max_height;        /* 4096, 4096 */
    /* Frames per second per stream: more than any display shows. */
    int max_fps;                      /* 60 */
    /* Streams per connection: each may hold two frames in memory. */
    int max_subscriptions;            /* 16 */
    /* Open handles per connection: each private one is a rig. */
    int max_handles;                  /* 64 */
    /* Time from accept to a completed HELLO (PROTOCOL.md: 5 s). */
    int handshake_timeout_ms;         /* 5000 */
    /* A connection that neither sends a message nor receives a frame for
     * this long is closed; clients that only wait should PING. */
    int idle_timeout_ms;              /* 300000 */
    /* Hard cap on bytes queued for one connection in user space. Frames
     * are latest-wins, so only a client stuck far behind on replies (or a
     * burst of huge frames) reaches it; it is then disconnected. */
    size_t output_cap;                /* 256 MiB */
    /* Reply bytes queued before the server stops reading a connection's
     * requests (it resumes at half): a client that pipelines without
     * reading its replies is slowed instead of growing our memory. */
    size_t reply_backlog;             /* 1 MiB */
    /* Unsent bytes the kernel may hold per socket (TCP_NOTSENT_LOWAT), so
     * a client that resumes reading gets a recent frame soon. */
    int notsent_lowat;                /* 16 KiB */
    /* Threads that take evaluation and encoding jobs; each job also fans
     * out over the worker pool. */
    int eval_threads;                 /* 2 */
    /* Worker pool threads; 0 means one per CPU. */
    int pool_threads;                 /* 0 */
    /* Uploads computed at once server-wide; more are answered BUSY. */
    int max_uploads;                  /* 2 */
    /* Time a closing connection may take to flush its last replies. */
    int linger_ms;                    /* 2000 */
    /* Temporary files (NAME.exr.tmp.*) of uploads interrupted by a crash are
     * removed when subjects are (re)loaded once they are this old. An hour
     * is far beyond any upload in progress on another replica sharing the
     * folder (seconds); 0 keeps them. */
    int stale_upload_s;               /* 3600 */
    /* --http: bytes of one HTTP request head (request line and headers).
     * A browser's WebSocket upgrade is under 1 KiB; 8 KiB is what common
     * servers allow, and it bounds what an unauthenticated peer can make us
     * hold. WebSocket messages are bounded by max_payload (plus the 12-byte
     * v1 header), and by 4096 + 12 before WELCOME, like TCP. */
    int http_head_max;                /* 8192 */
    /* --web-root: the largest file served, and all files together; they are
     * read into memory at start-up (the web client is ~50 KiB). */
    size_t web_file_max;              /* 4 MiB */
    size_t web_total_max;             /* 32 MiB */
    /* Encoded frames kept after delivery so that identical requests share
     * them (PROTOCOL.md "computed once"), in bytes, per rig and for the
     * whole server. Only a product some live stream of the rig still asks
     * for is kept at all; past a bound the least recently used ones go
     * first (a later identical request recomputes). 64 MiB is sixteen
     * 1024² f32 frames; 256 MiB keeps a busy server well under 1 GiB. */
    size_t product_cache_rig;         /* 64 MiB */
    size_t product_cache_max;         /* 256 MiB */
    /* --metrics connections at once: a scraper and a health check need
     * one each; more are answered 503 and closed. */
    int metrics_max_connections;      /* 16 */
    /* --metrics: time from accept to a complete request head, and for the
     * response to be read; a slowloris peer is closed after it. */
    int metrics_timeout_ms;           /* 5000 */
    /* Descriptors kept free below RLIMIT_NOFILE: a protocol connection
     * accepted into them gets ERROR LIMIT and a log line, and subject
     * files, uploads and GL keep working. Metrics connections stop twice
     * as far from the limit, so they can never take the protocol's room. */
    int fd_reserve;                   /* 32 */
    /* SIGTERM: connections get this long to flush their last replies;
     * whatever is still open then is closed hard, and the server exits. */
    int shutdown_drain_ms;            /* 5000 */
} srv_limits;

/* The shortest token a tokens file may hold. A truncated or mistyped
 * secret (a NUL in the middle, a pasted fragment) is far more likely to be
 * short than a deliberate one; 8 bytes is the floor, not a recommendation
 * (use 32 random bytes). */
#define SRV_TOKEN_MIN_LEN 8

void srv_limits_default(srv_limits *l);

/* One command-line option per limit: --NAME VALUE. */
typedef struct srv_limit_option {
    const char *name;
    const char *help;
    size_t offset;  /* into srv_limits */
    int kind;       /* SRV_LIMIT_INT, _U32, _SIZE */
    double lo, hi;
} srv_limit_option;

enum { SRV_LIMIT_INT, SRV_LIMIT_U32, SRV_LIMIT_SIZE };

extern const srv_limit_option srv_limit_options[];
extern const int srv_limit_noptions;

/* Sets the option `name` (without "--") from text. Returns 0, -1 for an
 * unknown name, -2 for a bad or out-of-range value. */
int srv_limits_set(srv_limits *l, const char *name, const char *value);

#endif
