/* blush_client.h — client library for the Blush rig server (PROTOCOL.md v1).
 *
 * Overview
 *   A blush_client is one logical connection to a blushd server. It connects,
 *   says HELLO, and then lets the application open rigs, set their state,
 *   subscribe to frame streams and receive frames through a callback. When
 *   the connection breaks it reconnects by itself, with exponential backoff
 *   and jitter, and restores what the application had: it re-opens every rig
 *   (same subject and instance), re-subscribes every stream and re-sends each
 *   rig's last state. The application only ever sees the client's own rig
 *   and stream ids, which stay the same across reconnects; the library maps
 *   them to whatever ids the current server connection handed out.
 *
 *   Connection state machine:
 *
 *        create/start
 *             |
 *             v        connect fails / closed / handshake error
 *       +-> CONNECTING --------------------------------+
 *       |     | TCP up, HELLO sent                     |
 *       |     v                                        v
 *       |   HANDSHAKE ---- ERROR / close --------->  BACKOFF (timer:
 *       |     | WELCOME: re-OPEN, re-SUBSCRIBE,        ^  min(cap, base*2^k)
 *       |     | re-SET, clock sync                     |  * jitter [0.5, 1))
 *       |     v                                        |
 *       |   READY ---------- read error / EOF ---------+
 *       |                                              |
 *       +----------------------------------------------+
 *     (BACKOFF expires)          AUTH / VERSION errors and blush_client_stop
 *                                lead to STOPPED instead (no retry).
 *
 * Usage (one loop, any number of clients)
 *   uv_loop_t *loop = uv_default_loop();
 *   blush_client_config cfg = {0};
 *   cfg.host = "127.0.0.1"; cfg.port = 7421;
 *   cfg.on_frame = my_frame_cb;             // frames of every stream
 *   blush_client *c = NULL;
 *   blush_client_error err;
 *   if (blush_client_create(loop, &cfg, &c, &err) < 0) die(err.msg);
 *   uint32_t rig = 0;
 *   blush_client_open(c, "demo", "shared1", my_opened_cb, NULL, &rig);
 *   blush_client_sub_params sp = { .content = BLUSH_CLIENT_CONTENT_HEMOGLOBIN,
 *                                  .encoding = BLUSH_CLIENT_ENC_F16 };
 *   uint32_t stream = 0;
 *   blush_client_subscribe(c, rig, &sp, NULL, NULL, &stream);
 *   uv_run(loop, UV_RUN_DEFAULT);            // callbacks run in here
 *   ...
 *   blush_client_destroy(c);                 // then let the loop run once more
 *
 *   Requests may be issued at once after create: they wait in the client
 *   until the handshake is done, and open rigs / subscriptions survive
 *   reconnects. One-shot requests (LIST, PING) that were in flight when a
 *   connection broke complete with BLUSH_CLIENT_ECLOSED.
 *
 * Threads
 *   The library has no threads of its own. A client lives on the libuv loop
 *   it was created with: every blush_client_* call on a client and every
 *   uv_run of that loop must happen on one thread, and every callback runs
 *   on it, inside uv_run. Many clients may share one loop (that is how
 *   `blush-client loadtest` drives hundreds of connections from one thread);
 *   clients on different loops in different threads are independent. The
 *   timeline functions touch no loop and are safe from any thread.
 *
 * Errors
 *   Functions return 0 (or a count / id) on success and a negative
 *   BLUSH_CLIENT_E* code on failure, and fill a caller's blush_client_error
 *   (may be NULL) with a message. When the server refused a request, the
 *   code is BLUSH_CLIENT_EREMOTE and err.remote holds the protocol's error
 *   code (PROTOCOL.md "Errors", e.g. 7 INVALID_VALUE).
 *
 * Clock
 *   Frames carry t_state and t_ready in the server's monotonic clock. The
 *   client estimates the offset of that clock from its own (CLOCK_MONOTONIC)
 *   with PING/PONG: offset = server_time - (t_send + t_recv) / 2, keeping the
 *   sample with the smallest round trip among the last few (its error is at
 *   most half that round trip). Each frame reports its receive time both in
 *   the client clock and mapped into the server clock, so end-to-end
 *   latency is t_recv_server - t_state. See docs/CLIENT.md.
 */
#ifndef BLUSH_CLIENT_H
#define BLUSH_CLIENT_H

#include <stddef.h>
#include <stdint.h>

#include "take.h"

#ifdef __cplusplus
extern "C" {
#endif

struct uv_loop_s;

/* ------------------------------------------------------------------ */
/* Errors                                                              */

#define BLUSH_CLIENT_ERRNO_MAP(X)                                  \
    X(INVAL, -1, "invalid argument")                               \
    X(NOMEM, -2, "out of memory")                                  \
    X(IO, -3, "input/output error")                                \
    X(FORMAT, -4, "malformed input")                               \
    X(RANGE, -5, "value out of range")                             \
    X(CONNECT, -6, "cannot connect")                               \
    X(CLOSED, -7, "connection closed")                             \
    X(PROTOCOL, -8, "protocol violation by the server")            \
    X(REMOTE, -9, "refused by the server")                         \
    X(TIMEOUT, -10, "timed out")                                   \
    X(NOTFOUND, -11, "no such rig or stream")                      \
    X(STOPPED, -12, "client stopped")                              \
    X(SUPERSEDED, -13, "replaced by a newer state before it was sent")

typedef enum {
#define BLUSH_CLIENT__ERR_ENUM(name, code, text) BLUSH_CLIENT_E##name = code,
    BLUSH_CLIENT_ERRNO_MAP(BLUSH_CLIENT__ERR_ENUM)
#undef BLUSH_CLIENT__ERR_ENUM
} blush_client_errcode;

/* Protocol error messages are up to 1024 bytes; a local prefix fits too. */
#define BLUSH_CLIENT_ERRMSG_MAX 1200

typedef struct blush_client_error {
    int code;   /* BLUSH_CLIENT_E*, 0 when none */
    int remote; /* protocol error code when code == BLUSH_CLIENT_EREMOTE */
    char msg[BLUSH_CLIENT_ERRMSG_MAX];
} blush_client_error;

const char *blush_client_strerror(int code);
/* Name of a protocol error code ("INVALID_VALUE"), "UNKNOWN" otherwise. */
const char *blush_client_remote_name(int remote);
/* Fills err (if non-NULL) and returns code. */
int blush_client_error_set(blush_client_error *err, int code, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));

/* ------------------------------------------------------------------ */
/* Limits                                                              */

/* Basis names are [a-z0-9_]{1,31} (MODEL.md), so 32 bytes with the NUL. */
#define BLUSH_CLIENT_NAME_MAX 32
/* Subject, instance and client names are 1-63 bytes (PROTOCOL.md). */
#define BLUSH_CLIENT_SUBJECT_MAX 64
/* Bases per state: matches the rig's RIG_MAX_BASES, far above the eight
 * standard states, small enough for a fixed array. */
#define BLUSH_CLIENT_MAX_BASES 64
/* Largest message accepted from the server by default: a 4096² albedo in
 * raw f32 is 192 MiB, far beyond any sane stream; 256 MiB bounds memory
 * while letting such a frame through. Configurable per client. */
#define BLUSH_CLIENT_DEFAULT_MAX_MESSAGE (256u << 20)
/* Reconnect backoff: first retry after 100 ms, doubling, capped at 5 s. */
#define BLUSH_CLIENT_DEFAULT_BACKOFF_MS 100
#define BLUSH_CLIENT_DEFAULT_BACKOFF_CAP_MS 5000
/* Handshake must finish within this (the server's own default is 5 s). */
#define BLUSH_CLIENT_DEFAULT_HANDSHAKE_MS 5000
/* Clock re-sync period: monotonic clocks of one host do not drift, across
 * hosts they drift by ppm, so a few seconds is plenty. */
#define BLUSH_CLIENT_DEFAULT_SYNC_MS 2000

/* ------------------------------------------------------------------ */
/* Protocol enums (PROTOCOL.md)                                        */

enum {
    BLUSH_CLIENT_CONTENT_HEMOGLOBIN = 1,
    BLUSH_CLIENT_CONTENT_ALBEDO = 2,
    BLUSH_CLIENT_CONTENT_FRAME = 3,
    BLUSH_CLIENT_CONTENT_STATE = 4, /* 1.1: STATE messages (on_state), not frames */
};
enum {
    BLUSH_CLIENT_ENC_F32 = 1,
    BLUSH_CLIENT_ENC_F16 = 2,
    BLUSH_CLIENT_ENC_U8 = 3,
    BLUSH_CLIENT_ENC_PNG = 4,
    BLUSH_CLIENT_ENC_JPEG = 5,
    BLUSH_CLIENT_ENC_EXR = 6,
};
/* Name <-> value for command lines: "hemoglobin", "albedo", "frame";
 * "f32", "f16", "u8", "png", "jpeg", "exr". Return 0 / NULL when unknown. */
int blush_client_content_parse(const char *name);
int blush_client_encoding_parse(const char *name);
const char *blush_client_content_name(int content);
const char *blush_client_encoding_name(int encoding);

/* ------------------------------------------------------------------ */
/* Rig state                                                           */

typedef struct blush_client_state {
    float global_scale; /* g, default 1 */
    int n;
    char names[BLUSH_CLIENT_MAX_BASES][BLUSH_CLIENT_NAME_MAX];
    float weights[BLUSH_CLIENT_MAX_BASES];
} blush_client_state;

/* All weights 0, scale 1. */
void blush_client_state_init(blush_client_state *st);
/* Adds or replaces one weight; checks the name's syntax (values are the
 * server's to judge, but NaN is refused here already). */
int blush_client_state_set(blush_client_state *st, const char *name, float weight,
                           blush_client_error *err);
/* Parses "NAME=W" and adds it, read as `blush eval --set` reads it (rig.h
 * rig_weight_parse, the same messages): NAME a basis name not yet in st
 * (a basis twice is refused, unlike blush_client_state_set, which
 * replaces), W a plain decimal in [0, 1] (no hex, inf or nan). */
int blush_client_state_parse(blush_client_state *st, const char *text, blush_client_error *err);

/* ------------------------------------------------------------------ */
/* Timelines (CSV)                                                     */

/* A timeline is CSV with a header row: `t` (seconds) first, then one column
 * per basis name and optionally `global_scale`:
 *
 *     t,happiness,anger,global_scale
 *     0,0,0,1
 *     2,1,0,1
 *     4,0,0.8,1.27
 *
 * Rules (each violation is an error naming the line and column):
 *   - fields are separated by commas; spaces and tabs around a field are
 *     ignored; lines end in LF or CRLF; no quoting;
 *   - empty lines and lines whose first non-blank character is '#' are
 *     skipped;
 *   - column names are basis names ([a-z0-9_]{1,31}) or `global_scale`,
 *     each at most once;
 *   - every data row has as many fields as the header; numbers are decimal
 *     (strtod syntax without hex, inf or nan);
 *   - t is >= 0 and strictly increasing; weights in [0, 1]; global_scale in
 *     [0, 4] (MODEL.md section 3); at least one data row.
 * Between rows, states are interpolated linearly; before the first row the
 * first row holds, after the last the last. */

/* Rows: 100k keys at 60 Hz is 27 minutes; with 64 columns that bounds the
 * parsed timeline to about 26 MB. */
#define BLUSH_CLIENT_TIMELINE_MAX_ROWS 100000
/* A file larger than this is refused before it is read (16 MiB holds the
 * largest timeline allowed above with short numbers). */
#define BLUSH_CLIENT_TIMELINE_MAX_BYTES (16u << 20)
/* Longest number field: "0.123456789012345678" style values fit easily. */
#define BLUSH_CLIENT_TIMELINE_MAX_FIELD 64

typedef struct blush_client_timeline {
    int nbases;                                        /* basis columns */
    char names[BLUSH_CLIENT_MAX_BASES][BLUSH_CLIENT_NAME_MAX];
    int has_scale;                                     /* a global_scale column */
    int nrows;
    double *t;                                         /* nrows, strictly increasing */
    float *w;                                          /* nrows * nbases, row-major */
    float *scale;                                      /* nrows (1 when no column) */
} blush_client_timeline;

/* Parses a whole CSV buffer (not NUL-terminated; len bytes). `name` is used
 * in error messages ("timeline.csv:4: ..."); NULL means "timeline". Pure:
 * no I/O, no globals, no locale beyond the C default. */
int blush_client_timeline_parse(const char *buf, size_t len, const char *name,
                                blush_client_timeline **out, blush_client_error *err);
/* Reads a file (bounded by BLUSH_CLIENT_TIMELINE_MAX_BYTES) and parses it. */
int blush_client_timeline_load(const char *path, blush_client_timeline **out,
                               blush_client_error *err);
void blush_client_timeline_free(blush_client_timeline *tl);
/* Time of the last row, seconds. */
double blush_client_timeline_duration(const blush_client_timeline *tl);
/* The state at time t (linear between rows, clamped at the ends): every
 * basis column, zero weights included, and the scale. */
void blush_client_timeline_sample(const blush_client_timeline *tl, double t,
                                  blush_client_state *out);

/* ------------------------------------------------------------------ */
/* Client                                                              */

typedef struct blush_client blush_client;

/* Connection events, for the application's information (logging,
 * counting reconnects). */
typedef enum {
    BLUSH_CLIENT_EV_READY = 1,        /* WELCOME received, state restored */
    BLUSH_CLIENT_EV_DISCONNECTED = 2, /* connection lost; will retry (err says why) */
    BLUSH_CLIENT_EV_STOPPED = 3,      /* gave up (AUTH, VERSION) or stopped */
    BLUSH_CLIENT_EV_RESTORE_FAILED = 4, /* a re-OPEN or re-SUBSCRIBE after a
                                         * reconnect was refused (err says
                                         * which); that rig/stream is dead */
} blush_client_event;

typedef struct blush_client_welcome {
    int major, minor;
    char server_name[BLUSH_CLIENT_SUBJECT_MAX];
    int role; /* 1 viewer, 2 operator, 3 admin */
    uint32_t max_payload;
    int max_width, max_height, max_fps;
} blush_client_welcome;

/* One received frame. Pointers are valid during the callback only. */
typedef struct blush_client_frame {
    uint32_t stream;        /* the client's stream id */
    uint32_t rig;           /* the client's rig id */
    uint32_t state_seq;
    uint64_t t_state;       /* server clock, ns */
    uint64_t t_ready;       /* server clock, ns */
    uint64_t t_recv;        /* client clock (CLOCK_MONOTONIC), ns, when parsed */
    int64_t t_recv_server;  /* t_recv mapped into the server clock */
    int clock_synced;       /* 0 until the first PONG: t_recv_server is t_recv */
    int content, encoding, width, height;
    const uint8_t *data;    /* NULL with the config's discard_payload */
    size_t size;            /* the image's bytes (declared, when discarded) */
} blush_client_frame;

typedef struct blush_client_subject {
    char name[BLUSH_CLIENT_SUBJECT_MAX];
    int width, height;
    int nbases;
    char bases[BLUSH_CLIENT_MAX_BASES][BLUSH_CLIENT_NAME_MAX];
    /* OPENED only (protocol extension): handles holding the rig when it
     * was opened, this one included; 0 when the server does not say. A
     * shared rig with 1 holder ends when this client closes it. */
    int holders;
} blush_client_subject;

/* What OPENED said about a rig. */
typedef blush_client_subject blush_client_rig_info;

typedef struct blush_client_sub_params {
    int content;   /* BLUSH_CLIENT_CONTENT_* */
    int encoding;  /* BLUSH_CLIENT_ENC_* */
    int width, height; /* 0: the subject's own size */
    int max_fps;   /* 0: the server's maximum */
    int quality;   /* JPEG 1-100, 0: default */
    /* Rendered frames only (protocol extension, docs/PROTOCOL.md): the
     * camera, sent when has_camera is set. Yaw and pitch in degrees (pitch
     * within ±89), distance in metres (0: fit the head). */
    int has_camera;
    float yaw_deg, pitch_deg, distance;
} blush_client_sub_params;

typedef void (*blush_client_event_cb)(blush_client *c, blush_client_event ev,
                                      const blush_client_error *err, void *user);
typedef void (*blush_client_frame_cb)(blush_client *c, const blush_client_frame *f, void *user);
/* Generic completion: status 0 or a negative code; err non-NULL on failure. */
typedef void (*blush_client_done_cb)(blush_client *c, int status,
                                     const blush_client_error *err, void *user);
typedef void (*blush_client_list_cb)(blush_client *c, int status, const blush_client_error *err,
                                     const blush_client_subject *subjects, int n, void *user);
/* Runs on the first OPENED of the rig (not again after reconnects). */
typedef void (*blush_client_open_cb)(blush_client *c, int status, const blush_client_error *err,
                                     uint32_t rig, const blush_client_rig_info *info, void *user);
/* Runs on the first SUBSCRIBED; `in_force` holds the server's values. */
typedef void (*blush_client_sub_cb)(blush_client *c, int status, const blush_client_error *err,
                                    uint32_t stream, const blush_client_sub_params *in_force,
                                    void *user);
typedef void (*blush_client_pong_cb)(blush_client *c, int status, const blush_client_error *err,
                                     uint64_t rtt_ns, int64_t offset_ns, void *user);

/* ------------------------------------------------------------------ */
/* Curves and the state stream (protocol 1.1)                          */

/* Face-tracking curves by ARKit name (the 61 of Live Link Face: 0-51 in
 * [0, 1], the head and eye rotations in radians within ±pi). */
#define BLUSH_CLIENT_MAX_CURVES 64
typedef struct blush_client_curves {
    int n;
    char names[BLUSH_CLIENT_MAX_CURVES][BLUSH_CLIENT_NAME_MAX];
    float values[BLUSH_CLIENT_MAX_CURVES];
} blush_client_curves;

/* One STATE of a content-4 stream: what the rig applies. */
typedef struct blush_client_state_msg {
    uint32_t stream, rig;     /* the client's ids */
    uint32_t state_seq;
    uint64_t t_state;         /* server clock, ns */
    uint64_t t_recv;          /* client clock, ns */
    int64_t t_recv_server;    /* t_recv mapped into the server clock */
    blush_client_state applied; /* every basis of the subject, in its order, and g */
    blush_client_curves curves; /* n 0 when the rig has no curves */
    int has_timecode;         /* 1.2: the Live Link packet's frame time */
    uint64_t timecode_ns;
} blush_client_state_msg;
typedef void (*blush_client_state_cb)(blush_client *c, const blush_client_state_msg *s, void *user);

/* Live Link Face takes: the app's recorded CSV, parsed by the one take
 * parser (take/, take.h: header `Timecode,BlendShapeCount,EyeBlinkLeft,...`,
 * timecode HH:MM:SS:FF[.fff] at `fps`, `state_<basis>` columns kept apart
 * in `state`, a missing curve 0, values in SET_CURVES' ranges). The
 * client's names for it, with blush_client_error for its messages. */
#define BLUSH_CLIENT_TAKE_MAX_ROWS TAKE_MAX_ROWS
typedef take_data blush_client_take;
/* 1 when buf starts with a take's header ("Timecode,"). */
int blush_client_take_detect(const char *buf, size_t len);
int blush_client_take_parse(const char *buf, size_t len, const char *name, double fps, blush_client_take **out,
                            blush_client_error *err);
int blush_client_take_load(const char *path, double fps, blush_client_take **out, blush_client_error *err);
void blush_client_take_free(blush_client_take *t);

/* Live Link Face packet recordings (`.gesichter`, think-biq/LLV's format:
 * gzip of u8 version 6, u32 N, N x (u32 L, L bytes), big-endian): the
 * datagrams a phone sent, for `livelink send` and tests. Every length is
 * checked: N and L against the limits below and the decompressed size. */
/* A datagram is at most 65,507 bytes (UDP over IPv4). */
#define BLUSH_CLIENT_LL_MAX_PACKET 65507
/* Decompressed recordings are refused past 64 MiB (an hour of 60 Hz
 * packets of 320 bytes is 69 MB: split longer takes). */
#define BLUSH_CLIENT_LL_MAX_BYTES (64u << 20)
typedef struct blush_client_recording {
    int n;
    const uint8_t **packet; /* n views into data */
    uint32_t *len;
    uint8_t *data;          /* the decompressed file */
    size_t size;
    uint32_t declared;      /* frames the header announces (n, unless cut) */
    int cut;                /* the file ends inside frame n: only frames before it are here */
} blush_client_recording;
int blush_client_recording_load(const char *path, blush_client_recording **out, blush_client_error *err);
/* A recording cut short (an interrupted copy, an app killed mid-take:
 * the data, or the gzip stream, ends inside a frame) is refused by
 * blush_client_recording_load with an error that says so and how many
 * whole frames come before the cut; with keep_cut set those frames are
 * loaded instead (cut = 1). A corrupt frame length is refused either way. */
int blush_client_recording_load_ex(const char *path, int keep_cut, blush_client_recording **out,
                                   blush_client_error *err);
void blush_client_recording_free(blush_client_recording *r);

/* Zero means default everywhere. */
typedef struct blush_client_config {
    const char *host;        /* "127.0.0.1"; or "unix:/path/to/socket" */
    int port;                /* 7421 */
    const char *token;       /* "blush" (any token is an operator on loopback) */
    /* Where the user sets a token, named when a server with a tokens
     * file refuses the default one: "this server needs a token (HINT)".
     * blush-client passes "--token, BLUSH_TOKEN". */
    const char *token_hint;  /* "blush_client_config.token" */
    const char *name;        /* client name, "blush-client" */
    int reconnect;           /* 0: reconnect (default); -1: never */
    int backoff_ms;          /* BLUSH_CLIENT_DEFAULT_BACKOFF_MS */
    int backoff_cap_ms;      /* BLUSH_CLIENT_DEFAULT_BACKOFF_CAP_MS */
    int handshake_ms;        /* BLUSH_CLIENT_DEFAULT_HANDSHAKE_MS */
    int sync_ms;             /* BLUSH_CLIENT_DEFAULT_SYNC_MS; -1: no clock sync */
    uint32_t max_message;    /* BLUSH_CLIENT_DEFAULT_MAX_MESSAGE */
    int recv_buffer;         /* SO_RCVBUF bytes, 0: kernel default */
    /* Load generation: 1 reports every FRAME with data NULL (size is the
     * image's declared byte count) and never copies its image into user
     * space. On TCP the library reads a frame's header and fixed fields,
     * then drops the image inside the kernel (recv with MSG_TRUNC, Linux)
     * and reports the frame once its last byte is gone (t_recv as usual);
     * the bytes still leave the socket at the rate they are read, so the
     * server's flow control and backpressure see an ordinary reader. Unix
     * sockets cannot drop bytes that way (MSG_TRUNC there copies, and with
     * no buffer fails), so there the images are read as usual and only
     * hidden. Replies and STATE messages are parsed as always. */
    int discard_payload;
    blush_client_event_cb on_event;
    blush_client_frame_cb on_frame;
    blush_client_state_cb on_state; /* STATE messages of content-4 streams */
    void *user;              /* passed to on_event, on_frame and on_state */
} blush_client_config;

/* Slots of errors_by_code: wire.h's WIRE_ERROR_COUNT (this header does not
 * include wire.h; client.c asserts the two are equal). */
#define BLUSH_CLIENT_ERROR_COUNT 16

typedef struct blush_client_stats {
    uint64_t frames, frame_bytes;
    uint64_t reconnects;       /* READY events after the first */
    uint64_t errors_by_code[BLUSH_CLIENT_ERROR_COUNT]; /* ERROR replies by protocol code (index = code) */
    uint64_t states_sent;
    /* discard_payload on TCP: image bytes dropped in the kernel without a
     * copy (the rest of frame_bytes went through the read buffer). */
    uint64_t payload_bytes_discarded;
} blush_client_stats;

/* Creates the client and starts connecting. cfg is copied. */
int blush_client_create(struct uv_loop_s *loop, const blush_client_config *cfg,
                        blush_client **out, blush_client_error *err);
/* Sends BYE when connected, closes the socket and frees the client once
 * the loop has run the close callbacks (run the loop afterwards). Pending
 * callbacks are not called. Accepts NULL. */
void blush_client_destroy(blush_client *c);

/* 1 when the handshake is done and the restore requests are sent. */
int blush_client_ready(const blush_client *c);
/* The last WELCOME (zeros before the first). */
const blush_client_welcome *blush_client_welcome_info(const blush_client *c);
const blush_client_stats *blush_client_get_stats(const blush_client *c);
/* Current clock estimate: server = client + offset; rtt of that sample.
 * Returns 0, or BLUSH_CLIENT_ENOTFOUND before the first PONG. */
int blush_client_clock(const blush_client *c, int64_t *offset_ns, uint64_t *rtt_ns);
/* The client clock used for t_recv (CLOCK_MONOTONIC, ns). */
uint64_t blush_client_now(void);

/* Stops reading from the socket (1) or resumes (0). A paused client
 * exercises the server's latest-wins rule; replies wait as well. */
int blush_client_pause_reading(blush_client *c, int paused);

/* LIST. */
int blush_client_list(blush_client *c, blush_client_list_cb cb, void *user);
/* OPEN; *rig receives the client's rig id at once (valid immediately for
 * set_state and subscribe, which wait for the OPENED). instance NULL or ""
 * is a private rig. */
int blush_client_open(blush_client *c, const char *subject, const char *instance,
                      blush_client_open_cb cb, void *user, uint32_t *rig);
/* CLOSE; the rig's streams end with it, and no frame of them is delivered
 * after this call. cb may be NULL; when not connected it runs before the
 * call returns. */
int blush_client_close_rig(blush_client *c, uint32_t rig, blush_client_done_cb cb, void *user);
/* SET_STATE with the rig's next seq (returned, > 0). The state is kept and
 * re-sent after a reconnect. With cb, ACK is requested and cb gets the OK
 * or the ERROR (BLUSH_CLIENT_ESUPERSEDED when the state was still waiting
 * for its rig's OPENED and a newer state replaced it: only the latest is
 * sent); without cb, a refusal is only counted in stats.errors_by_code, so
 * pass cb when it matters. */
int blush_client_set_state(blush_client *c, uint32_t rig, const blush_client_state *st,
                           blush_client_done_cb cb, void *user);
/* SET_CURVES (1.1) with the rig's next seq (shared with set_state, so the
 * server's STATE reports the later of the two). Replaces the rig's whole
 * curve set; n 0 clears it. Kept and re-sent after a reconnect. cb as for
 * set_state. */
int blush_client_set_curves(blush_client *c, uint32_t rig, const blush_client_curves *cv,
                            blush_client_done_cb cb, void *user);
/* CALIBRATE (Live Link neutral pose, docs/PROTOCOL.md): action 1 takes
 * the rest curves from what the rig's --livelink-rig received in the last
 * `seconds` (at most 4), 0 clears them. Needs the rig OPENED and the client
 * READY (else BLUSH_CLIENT_ECLOSED at once; it is not re-sent after a
 * reconnect). cb gets 0 on OK or the server's ERROR (BLUSH_CLIENT_EREMOTE:
 * not a Live Link rig, no curves in the window, a bad value). */
int blush_client_calibrate(blush_client *c, uint32_t rig, int action, float seconds, blush_client_done_cb cb,
                           void *user);
/* SUBSCRIBE; *stream receives the client's stream id at once. */
int blush_client_subscribe(blush_client *c, uint32_t rig, const blush_client_sub_params *p,
                           blush_client_sub_cb cb, void *user, uint32_t *stream);
/* UNSUBSCRIBE; after cb (or at once when not connected) no frame of the
 * stream is delivered. */
int blush_client_unsubscribe(blush_client *c, uint32_t stream, blush_client_done_cb cb, void *user);
/* PING: cb gets the round trip and the offset measured by this one ping. */
int blush_client_ping(blush_client *c, blush_client_pong_cb cb, void *user);

/* UPLOAD_NEUTRAL: asks the server to build subject `new_subject` by
 * appearance transfer of `source`'s basis onto a width x height neutral
 * hemoglobin map (row-major, row 0 at the top). The pixels are copied, so
 * the caller may free them on return. The request waits for READY; then,
 * before anything is sent, the sizes must fit the protocol's u16 fields
 * (1..65535) and the whole message must fit the WELCOME's max_payload:
 * otherwise BLUSH_CLIENT_ERANGE (returned at once when the client is READY,
 * else given to cb) and nothing is sent. cb gets 0 on the server's OK
 * (the subject is stored durably and listed from then on) or its ERROR as
 * BLUSH_CLIENT_EREMOTE. An upload in flight when the connection breaks
 * fails with BLUSH_CLIENT_ECLOSED and is not re-sent (the server may or may
 * not have stored it; a repeat overwrites the same name). */
int blush_client_upload(blush_client *c, const char *new_subject, const char *source, int width, int height,
                        const float *pixels, blush_client_done_cb cb, void *user, blush_client_error *err);
/* Payload bytes of that UPLOAD_NEUTRAL message (names + 4 + width*height*4),
 * to compare with max_payload before reading or sending anything; 0 when
 * the sizes are out of range. */
uint64_t blush_client_upload_payload_size(const char *new_subject, const char *source, int width, int height);

/* The same upload with the protocol extension (docs/PROTOCOL.md): the
 * character's melanin map (optional; the server otherwise keeps the
 * source's) and whether an existing subject of that name may be replaced
 * (otherwise the server refuses with INVALID_VALUE). A 1.0 server ignores
 * both: it keeps the source's melanin and replaces. */
typedef struct blush_client_upload_params {
    const char *new_subject, *source;
    int width, height;
    const float *pixels;  /* hemoglobin, width*height */
    const float *melanin; /* NULL, or width*height in [0, 1] */
    int replace;
} blush_client_upload_params;
int blush_client_upload_ex(blush_client *c, const blush_client_upload_params *p, blush_client_done_cb cb,
                           void *user, blush_client_error *err);
/* Payload bytes of that message (with the flags byte and the melanin). */
uint64_t blush_client_upload_ex_payload_size(const blush_client_upload_params *p);

/* ------------------------------------------------------------------ */
/* Frame accounting (pure, no loop)                                    */

/* What `watch` and `loadtest` count per stream (docs/CLIENT.md "Frames
 * dropped"). Operators number their states 1, 2, 3...; seq 0 is the
 * initial state of a fresh instance (no operator state in it yet), which a
 * viewer sees at the start and, after a reconnect to a restarted server,
 * before the operator's restored state arrives. So:
 *   - every frame counts in `frames`, and the interval since the previous
 *     frame (whatever its seq) feeds `max_gap_ns`;
 *   - a frame with seq 0 never enters the seq chain: it neither adds drops
 *     nor becomes the reference for the next frame;
 *   - for a frame with seq s > 0 after a reference r (the last seq > 0):
 *     s - r - 1 states were shown by no frame; they go to `dropped`, or to
 *     `dropped_reconnect` when a reconnect happened between r and s (those
 *     states were lost to the outage, not to latest-wins); s <= r (the
 *     operator restarted its numbering) adds nothing;
 *   - s becomes the reference. */
typedef struct blush_client_seq_stats {
    uint64_t frames;
    uint64_t dropped;           /* seq gaps within one connection */
    uint64_t dropped_reconnect; /* seq gaps across a reconnect */
    uint64_t max_gap_ns;        /* largest interval between consecutive frames */
    uint64_t last_t;
    uint32_t last_seq;
    int have_seq, have_t, reconnected;
} blush_client_seq_stats;

/* Zeroes the counters (a zeroed struct is also a valid start). */
void blush_client_seq_stats_init(blush_client_seq_stats *s);
/* One frame with its state_seq, received at t_recv (any ns clock). */
void blush_client_seq_stats_frame(blush_client_seq_stats *s, uint32_t state_seq, uint64_t t_recv);
/* The connection was lost: the next seq gap spans an outage. */
void blush_client_seq_stats_reconnect(blush_client_seq_stats *s);

#ifdef __cplusplus
}
#endif

#endif
