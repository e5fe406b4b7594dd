/* srv_limits.h — every limit of blushd in one table (SRV_LIMITS_MAP), each
 * row with its name, field, type, default, range, help and reason. The
 * table generates the srv_limits struct, its defaults, the command-line
 * options (`--NAME VALUE`, listed by `blushd --help`), the constants of the
 * fixed limits and the limits table of docs/SERVER.md, which
 * tests/unit/test_server_limits.c compares with srv_limits_markdown().
 *
 * Types: INT, U32 and SIZE rows are run-time options and fields of
 * srv_limits. FIXED rows are compile-time constants (SRV_<FIELD>, e.g.
 * SRV_LISTEN_BACKLOG) because they size arrays or are not an operator's
 * business; they are in the table so that every number is documented once.
 *
 * Zero is accepted only where a row's range starts at 0 and its help says
 * what 0 means (threads: one per CPU; stale-upload: never remove); for every
 * other limit an operator who wants "no limit" sets a large number on
 * purpose.
 *
 * Thread safety: the struct is filled before srv_run and read-only after. */
#ifndef BLUSH_SRV_LIMITS_H
#define BLUSH_SRV_LIMITS_H

#include <stddef.h>
#include <stdint.h>

#include "net.h"

/* X(name, field, type, default, lo, hi, help, reason) */
#define SRV_LIMITS_MAP(X) \
    X("max-connections", max_connections, INT, 256, 1, 100000, \
      "connections at once", \
      "Each costs a read buffer (up to max-payload while a large message arrives) and up to two frames per stream.") \
    X("max-payload", max_payload, U32, 64u * 1024 * 1024 + 4096, 4096, 4294967295.0, \
      "bytes of a client message after HELLO", \
      "A 4096x4096 f32 neutral upload (64 MiB) plus its names; before WELCOME the protocol fixes 4096.") \
    X("max-width", max_width, INT, 4096, 1, 16384, \
      "largest frame width", \
      "A 4096x4096 albedo frame as f32 is already 192 MiB.") \
    X("max-height", max_height, INT, 4096, 1, 16384, \
      "largest frame height", \
      "As max-width.") \
    X("max-fps", max_fps, INT, 60, 1, 1000, \
      "frames per second per stream", \
      "More than any display shows.") \
    X("max-subscriptions", max_subscriptions, INT, 16, 1, 4096, \
      "streams per connection", \
      "Each stream may hold two frames in memory.") \
    X("max-handles", max_handles, INT, 64, 1, 65536, \
      "open handles per connection", \
      "Each private handle is a rig.") \
    X("handshake-timeout", handshake_timeout_ms, INT, 5000, 1, 3600000, \
      "ms from accept to HELLO", \
      "PROTOCOL.md fixes 5 s from accept to a completed HELLO.") \
    X("idle-timeout", idle_timeout_ms, INT, 300000, 1, 86400000, \
      "ms without traffic before a close", \
      "A connection that neither sends a message nor receives a frame for this long is closed; clients that only wait should PING.") \
    X("output-cap", output_cap, SIZE, (size_t)256 * 1024 * 1024, 65536, 1e15, \
      "bytes queued for one client before it is dropped", \
      "Frames are latest-wins, so only a client stuck far behind on replies (or a burst of huge frames) reaches it.") \
    X("reply-backlog", reply_backlog, SIZE, 1024 * 1024, 4096, 1e15, \
      "reply bytes queued before reading pauses", \
      "Reading resumes at half: a client that pipelines without reading its replies is slowed instead of growing our memory.") \
    X("notsent-lowat", notsent_lowat, INT, 16 * 1024, 1024, 1 << 30, \
      "unsent bytes the kernel may hold per socket", \
      "TCP_NOTSENT_LOWAT: a client that resumes reading gets a recent frame soon.") \
    X("notsent-lowat-frame", notsent_lowat_frame, INT, 1024 * 1024, 0, 1 << 30, \
      "most the low-water mark may rise to fit one frame", \
      "A connection whose frames are larger than --notsent-lowat gets one frame's bytes as its mark, up to this (0: never): a frame then goes in one write, not one per 16 KiB, and the kernel still holds about one frame at most.") \
    X("eval-threads", eval_threads, INT, 2, 1, 256, \
      "threads taking evaluation jobs", \
      "Each job also fans out over the worker pool.") \
    X("threads", pool_threads, INT, 0, 0, 1024, \
      "worker pool threads, 0 = one per CPU", \
      "The project's worker pool that every evaluation spreads over.") \
    X("render-msaa", render_msaa, INT, 0, 0, 4, \
      "samples per pixel of rendered frames (1, 2 or 4), 0 = 1 on llvmpipe and 4 on a GPU", \
      "4x MSAA is most of a software frame's cost (docs/RENDER.md); choose it where the budget allows.") \
    X("render-pipeline", render_pipeline, INT, 1, 0, 1, \
      "1: a rendered frame is encoded on an eval thread while the next one renders; 0: all on the render thread", \
      "0 is the serial path, kept so scripts/bench-render-stream.sh can show what the pipeline gives.") \
    X("max-uploads", max_uploads, INT, 2, 1, 64, \
      "uploads computed at once", \
      "Server-wide; more are answered BUSY.") \
    X("linger", linger_ms, INT, 2000, 1, 600000, \
      "ms a closing connection may flush", \
      "Time for the last replies (an ERROR before a close) to reach the peer.") \
    X("stale-upload", stale_upload_s, INT, 3600, 0, 100000000, \
      "s after which an interrupted upload's temporary file is removed at (re)load, 0 = never", \
      "An hour is far beyond any upload in progress on another replica sharing the folder (seconds).") \
    X("http-head-max", http_head_max, INT, 8192, 1024, 1 << 20, \
      "bytes of an HTTP request head on --http", \
      "A browser's WebSocket upgrade is under 1 KiB; 8 KiB is what common servers allow and bounds what an unauthenticated peer makes us hold.") \
    X("web-file-max", web_file_max, SIZE, (size_t)4 * 1024 * 1024, 1024, 1e10, \
      "largest web client file served", \
      "--web-root files are read into memory at start-up (the web client is ~50 KiB).") \
    X("web-total-max", web_total_max, SIZE, (size_t)32 * 1024 * 1024, 1024, 1e11, \
      "web client files in all", \
      "As web-file-max, for all files together.") \
    X("product-cache-rig", product_cache_rig, SIZE, (size_t)64 * 1024 * 1024, 1, 1e15, \
      "bytes of cached frames per rig", \
      "Frames kept after delivery so identical requests share them; 64 MiB is sixteen 1024x1024 f32 frames. Least recently used go first.") \
    X("product-cache", product_cache_max, SIZE, (size_t)256 * 1024 * 1024, 1, 1e15, \
      "bytes of cached frames in all", \
      "Keeps a busy server well under 1 GiB; only products some live stream still asks for are kept at all.") \
    X("metrics-max-connections", metrics_max_connections, INT, 16, 1, 10000, \
      "--metrics connections at once", \
      "A scraper and a health check need one each; at the cap the oldest idle one (no request yet) is closed for a new one, and only when all are mid-request is the new one answered 503.") \
    X("metrics-timeout", metrics_timeout_ms, INT, 5000, 1, 3600000, \
      "ms for a --metrics request and its response", \
      "A slowloris peer is closed after it.") \
    X("fd-reserve", fd_reserve, INT, 32, 8, 100000, \
      "descriptors kept free below RLIMIT_NOFILE", \
      "Subject files, uploads and GL keep working; metrics connections stop twice as far from the limit.") \
    X("shutdown-drain", shutdown_drain_ms, INT, 5000, 1, 600000, \
      "ms SIGTERM waits for connections to flush", \
      "Whatever is still open then is closed hard, and the server exits.") \
    X("listen-backlog", LISTEN_BACKLOG, FIXED, 128, 128, 128, \
      "pending accepts of --listen and --http", \
      "The kernel's usual somaxconn; accepts are cheap, the connection limit is max-connections.") \
    X("metrics-listen-backlog", METRICS_LISTEN_BACKLOG, FIXED, 16, 16, 16, \
      "pending accepts of --metrics", \
      "As many as metrics-max-connections.") \
    X("metrics-head-max", METRICS_HEAD_MAX, FIXED, 4096, 4096, 4096, \
      "bytes of a --metrics request head", \
      "GET /metrics from a scraper is under 300 bytes; a longer head is answered 431.") \
    X("read-chunk", READ_CHUNK, FIXED, 65536, 65536, 65536, \
      "bytes a connection's read buffer grows by (TCP and --http)", \
      "One socket read of a busy link; large payloads grow the buffer to the message's size at once.") \
    X("web-depth-max", WEB_DEPTH_MAX, FIXED, 3, 3, 3, \
      "folder depth under --web-root", \
      "vendor/, img/ and the like are served; a deeper tree is a mistake (or a loop).") \
    X("web-files-max", WEB_FILES_MAX, FIXED, 256, 256, 256, \
      "files under --web-root", \
      "The web client has a dozen.") \
    X("token-min-len", TOKEN_MIN_LEN, FIXED, 8, 8, 8, \
      "shortest token in a tokens file", \
      "A truncated or mistyped secret is more likely short than a deliberate one; 8 bytes is a floor, not a recommendation (use 32 random bytes).")

#define SRV_LIMIT_CTYPE_INT int
#define SRV_LIMIT_CTYPE_U32 uint32_t
#define SRV_LIMIT_CTYPE_SIZE size_t

#define SRV_LIMIT_FIELD_INT(f) int f;
#define SRV_LIMIT_FIELD_U32(f) uint32_t f;
#define SRV_LIMIT_FIELD_SIZE(f) size_t f;
#define SRV_LIMIT_FIELD_FIXED(f)
#define SRV_LIMIT_FIELD_(n, f, t, d, lo, hi, help, why) SRV_LIMIT_FIELD_##t(f)

typedef struct srv_limits {
    SRV_LIMITS_MAP(SRV_LIMIT_FIELD_)
} srv_limits;

#define SRV_LIMIT_CONST_INT(f, d)
#define SRV_LIMIT_CONST_U32(f, d)
#define SRV_LIMIT_CONST_SIZE(f, d)
#define SRV_LIMIT_CONST_FIXED(f, d) SRV_##f = (d),
#define SRV_LIMIT_CONST_(n, f, t, d, lo, hi, help, why) SRV_LIMIT_CONST_##t(f, d)

enum { SRV_LIMITS_MAP(SRV_LIMIT_CONST_) SRV_LIMIT_FIXED_END_ };

/* Fills every option with its default. */
void srv_limits_default(srv_limits *l);

/* One row of the table, as data. */
typedef struct srv_limit_option {
    const char *name;
    const char *help;
    const char *reason;
    size_t offset;  /* into srv_limits; unused for SRV_LIMIT_FIXED */
    int kind;       /* SRV_LIMIT_INT, _U32, _SIZE, _FIXED */
    double def, lo, hi;
} srv_limit_option;

enum { SRV_LIMIT_INT, SRV_LIMIT_U32, SRV_LIMIT_SIZE, SRV_LIMIT_FIXED };

/* Every row, options and fixed ones, in table order. */
extern const srv_limit_option srv_limit_options[];
extern const int srv_limit_noptions;

/* Sets the option `name` (without "--") from text. Returns 0,
 * SRV_ENOTFOUND for an unknown name (fixed rows are not options), or
 * SRV_EUSAGE for a bad or out-of-range value; the caller words the message
 * (it knows how the option was spelt). */
int srv_limits_set(srv_limits *l, const char *name, const char *value);

/* The "Limits" lines of --help: `  --NAME  HELP (DEFAULT)`, options only.
 * Writes at most len bytes (always terminated); returns the length the
 * whole text needs. */
size_t srv_limits_help(char *buf, size_t len);

/* docs/SERVER.md's limits table (Markdown, one row per table row), same
 * contract as srv_limits_help. */
size_t srv_limits_markdown(char *buf, size_t len);

/* The whole configuration blushd runs with: the addresses and files of
 * the command line, and the limits above. */
/* --livelink-rig entries: a stage has a few actors. */
#define SRV_LL_RIGS 16
typedef struct srv_config {
    const char *subjects_dir;
    const char *listen;      /* HOST:PORT or unix:PATH; NULL = 127.0.0.1:7421 */
    const char *tokens_path; /* NULL: loopback only, any token is an operator */
    const char *metrics;     /* HOST:PORT or NULL */
    const char *name;        /* server_name in WELCOME; NULL = "blushd" */
    const char *port_file;   /* if set, the bound TCP port is written there */
    const char *http;        /* --http HOST:PORT: web client and WebSocket, or NULL */
    int no_render_assets;    /* --render-assets off: no face for the page's own renderer */
    const char *web_root;    /* --web-root DIR; NULL = the source tree's client/web */
    const char *http_port_file;    /* the bound --http port is written there */
    const char *metrics_port_file; /* the bound --metrics port is written there */
    /* 1.1 (livelink.c, emotion.c) */
    const char *livelink;       /* --livelink HOST:PORT (UDP), or NULL: off */
    /* --livelink-rig [NAME=]SUBJECT/INSTANCE, repeatable: NAME is the
     * packet's subject name; the one without NAME takes the rest. */
    const char *livelink_rig[SRV_LL_RIGS];
    int nlivelink_rig;
    const char *livelink_allow; /* --livelink-allow LIST; NULL = loopback only */
    const char *livelink_port_file; /* the bound UDP port is written there */
    const char *emotion_map;    /* --emotion-map FILE; NULL = the built-in table */
    const char *curve_map;      /* --curve-map FILE (llcurves.h); NULL = identity; reread on SIGHUP */
    const char *curve_filter;   /* --curve-filter SPEC (llcurves.h); NULL = none */
    int emotion_tau_ms;         /* --emotion-tau-ms; 0 = 50 */
    /* --bus (bus.c): shared instances across replicas on NATS JetStream */
    const char *bus;            /* nats://HOST:PORT[,nats://...], or NULL: off */
    const char *bus_name;       /* --bus-name STAGE; NULL = "blush" */
    int bus_grace_s;            /* --bus-grace S; 0 = 30 */
    int bus_replicas;           /* --bus-replicas N, the buckets' JetStream replicas; 0 = 1 */
    srv_limits limits;
} srv_config;

#endif
