/* wire.h — the Blush wire protocol v1 codec (docs/PROTOCOL.md). No I/O.
 *
 * Overview
 *   Every message is a 12-byte header (u32 length, u16 type, u16 flags,
 *   u32 id, little-endian) followed by `length` bytes of payload. This module
 *   turns bytes into a wire_msg and a wire_msg into bytes; it knows nothing
 *   of sockets, threads or the rig.
 *
 *   Parsing is incremental and never reads past the bytes it was given: hand
 *   wire_parse() whatever has arrived so far; it answers "one message of
 *   *consumed bytes", "incomplete, give me more" or "bad". It never
 *   allocates. Decoded strings, lists and images are views into the caller's
 *   buffer (wire_str is pointer + length, NOT NUL-terminated), valid while
 *   that buffer is.
 *
 *   The codec checks structure only: that every length fits in what remains
 *   of the payload and in the codec's fixed capacities. Values (magic,
 *   version, name syntax, NaN, ranges, content/encoding combinations) are the
 *   receiver's business; helpers for them are at the end of this header.
 *
 * Usage (receiving)
 *   wire_msg m;
 *   size_t used;
 *   int rc = wire_parse(buf, len, max_payload, &m, &used);
 *   if (rc == 0)      read more bytes, then call again with the longer buffer;
 *   else if (rc > 0)  handle m (m.type, m.id, m.u.<type>), drop `used` bytes;
 *   else              bad input: reply ERROR (m.has_header tells whether
 *                     m.id is the request's id) and close.
 *
 * Usage (sending)
 *   wire_msg m = { .type = WIRE_PING, .id = 7, .u.ping.client_time = t };
 *   uint8_t buf[64];
 *   size_t n;
 *   if (wire_encode(&m, buf, sizeof buf, &n) == 0) send(buf, n);
 *
 * Errors
 *   Functions return 0 (or a positive count) on success and a negative
 *   WIRE_E* code on failure. Out-parameters are cleared on entry.
 *
 * Threads
 *   No state: every function may be called from any thread at once.
 */
#ifndef BLUSH_WIRE_H
#define BLUSH_WIRE_H

#include <stddef.h>
#include <stdint.h>

#include "arkit.h"

#ifdef __cplusplus
extern "C" {
#endif

/* ------------------------------------------------------------------ */
/* Constants of the protocol (PROTOCOL.md)                             */

#define WIRE_MAJOR 1
/* 1.1: SET_CURVES, content 4 (state) and STATE (PROTOCOL.md, "Version 1.1"). */
/* 1.2: STATE's trailing timecode_ns. */
#define WIRE_MINOR 2
#define WIRE_MAGIC "BLSH"
#define WIRE_DEFAULT_PORT 7421
#define WIRE_HEADER_SIZE 12
/* Before WELCOME no payload may exceed this (PROTOCOL.md, Session). */
#define WIRE_HANDSHAKE_MAX_PAYLOAD 4096
/* Subject, instance and client names: [A-Za-z0-9_.-]{1,63}. */
#define WIRE_NAME_MAX 63
/* Basis names: [a-z0-9_]{1,31} (MODEL.md). */
#define WIRE_BASIS_NAME_MAX 31
#define WIRE_TOKEN_MAX 255
#define WIRE_ERRMSG_MAX 1024
/* JPEG quality when a SUBSCRIBE says 0. */
#define WIRE_DEFAULT_QUALITY 90
/* Entries the codec decodes into one fixed array: SET_STATE weights, the
 * bases of OPENED and of each SUBJECTS entry. A subject holds at most 64
 * bases (rig.h RIG_MAX_BASES), so a longer list can only name duplicates or
 * unknown bases; the codec answers WIRE_ELIMIT instead of guessing. */
#define WIRE_LIST_MAX 64
/* FRAME: header plus the fixed payload fields before the image. */
#define WIRE_FRAME_FIXED 30
#define WIRE_FRAME_HEAD (WIRE_HEADER_SIZE + WIRE_FRAME_FIXED)
/* Curves in one SET_CURVES or STATE (1.1): Live Link Face sends 61 (52
 * ARKit coefficients + 9 rotations); a longer list can only repeat names. */
#define WIRE_CURVES_MAX 64
/* Curve names: the longest ARKit name is 19 bytes ("mouthLowerDownRight"). */
#define WIRE_CURVE_NAME_MAX 31

/* Header flags: bit 0 asks for an OK on an otherwise silent request. */
#define WIRE_FLAG_ACK 0x0001

/* Message types: X(NAME, value). */
#define WIRE_TYPE_MAP(X)   \
    X(HELLO, 1)            \
    X(LIST, 2)             \
    X(OPEN, 3)             \
    X(CLOSE, 4)            \
    X(SET_STATE, 5)        \
    X(SUBSCRIBE, 6)        \
    X(UNSUBSCRIBE, 7)      \
    X(PING, 8)             \
    X(UPLOAD_NEUTRAL, 9)   \
    X(BYE, 10)             \
    X(SET_CURVES, 11)      \
    X(CALIBRATE, 12)       \
    X(WELCOME, 0x81)       \
    X(SUBJECTS, 0x82)      \
    X(OPENED, 0x83)        \
    X(SUBSCRIBED, 0x84)    \
    X(FRAME, 0x85)         \
    X(PONG, 0x86)          \
    X(OK, 0x87)            \
    X(ERROR, 0x88)         \
    X(STATE, 0x89)

typedef enum {
#define WIRE__TYPE_ENUM(name, v) WIRE_##name = v,
    WIRE_TYPE_MAP(WIRE__TYPE_ENUM)
#undef WIRE__TYPE_ENUM
} wire_type;

/* Protocol error codes carried by ERROR: X(NAME, code, meaning). These are
 * fixed numbers of the protocol, not the codec's return codes. */
#define WIRE_CODE_MAP(X)                                                   \
    X(MALFORMED, 1, "bad header, bad lengths, unknown type before WELCOME") \
    X(VERSION, 2, "unsupported major version or bad magic")               \
    X(AUTH, 3, "unknown token")                                           \
    X(FORBIDDEN, 4, "the role does not allow this request")               \
    X(NOT_FOUND, 5, "no such subject, basis, handle or stream")          \
    X(LIMIT, 6, "over a limit")                                           \
    X(INVALID_VALUE, 7, "a value out of its range, NaN or infinity")      \
    X(UNSUPPORTED, 8, "unsupported combination or type")                  \
    X(BUSY, 9, "the server is shedding load; retry later")                \
    X(INTERNAL, 10, "a fault on the server side")

typedef enum {
#define WIRE__CODE_ENUM(name, v, text) WIRE_CODE_##name = v,
    WIRE_CODE_MAP(WIRE__CODE_ENUM)
#undef WIRE__CODE_ENUM
} wire_code;

/* Slots of a per-code counter array (index = code, 0 unused): the codes
 * above plus room for ones a later minor version adds, so a client or
 * server built today still counts them. Every such array uses this. */
#define WIRE_ERROR_COUNT 16
#define WIRE__CODE_FITS(name, v, text) _Static_assert(v < WIRE_ERROR_COUNT, "WIRE_ERROR_COUNT too small for " #name);
WIRE_CODE_MAP(WIRE__CODE_FITS)
#undef WIRE__CODE_FITS

typedef enum {
    WIRE_ROLE_VIEWER = 1,   /* LIST, OPEN, CLOSE, SUBSCRIBE, UNSUBSCRIBE, PING, BYE */
    WIRE_ROLE_OPERATOR = 2, /* also SET_STATE and UPLOAD_NEUTRAL */
    WIRE_ROLE_ADMIN = 3     /* everything */
} wire_role;

typedef enum {
    WIRE_CONTENT_HEMOGLOBIN = 1, /* 1 channel */
    WIRE_CONTENT_ALBEDO = 2,     /* 3 channels, linear RGB */
    WIRE_CONTENT_RENDER = 3,     /* 3 channels, display sRGB */
    WIRE_CONTENT_STATE = 4       /* 1.1: STATE messages instead of FRAMEs */
} wire_content;

typedef enum {
    WIRE_ENC_F32 = 1,  /* raw little-endian f32, row-major, interleaved */
    WIRE_ENC_F16 = 2,  /* raw little-endian IEEE half */
    WIRE_ENC_U8 = 3,   /* raw 8-bit, sRGB-encoded for colour */
    WIRE_ENC_PNG = 4,
    WIRE_ENC_JPEG = 5,
    WIRE_ENC_EXR = 6   /* OpenEXR, one part, lossless */
} wire_encoding;

/* ------------------------------------------------------------------ */
/* Codec return codes                                                  */

#define WIRE_ERRNO_MAP(X)                                              \
    X(MALFORMED, -1, "malformed message: a length runs past the payload") \
    X(LIMIT, -2, "over a limit of the codec or the caller")            \
    X(TYPE, -3, "unknown message type")                                \
    X(NOSPACE, -4, "output buffer too small")                          \
    X(INVAL, -5, "invalid argument")

typedef enum {
#define WIRE__ERR_ENUM(name, v, text) WIRE_E##name = v,
    WIRE_ERRNO_MAP(WIRE__ERR_ENUM)
#undef WIRE__ERR_ENUM
} wire_errcode;

const char *wire_strerror(int code);
/* "HELLO", "FRAME", ...; "unknown" for other values. */
const char *wire_type_name(int type);
/* "MALFORMED", ...; "unknown" for other values. */
const char *wire_code_name(int code);

/* ------------------------------------------------------------------ */
/* Messages                                                            */

/* A string on the wire: u16 length then bytes. A view, not terminated. */
typedef struct wire_str {
    const char *ptr;
    uint16_t len;
} wire_str;

typedef struct wire_header {
    uint32_t length; /* payload bytes after the header */
    uint16_t type;
    uint16_t flags;
    uint32_t id;
} wire_header;

typedef struct wire_hello {
    uint8_t magic[4]; /* "BLSH"; checked by the receiver, not the codec */
    uint16_t major, minor;
    wire_str token;
    wire_str client_name;
} wire_hello;

typedef struct wire_open {
    wire_str subject;
    wire_str instance; /* empty: a rig private to this connection */
} wire_open;

typedef struct wire_handle_msg {
    uint32_t handle; /* CLOSE: a handle; UNSUBSCRIBE: a stream */
} wire_handle_msg;

typedef struct wire_weight {
    wire_str basis;
    float weight;
} wire_weight;

typedef struct wire_set_state {
    uint32_t handle;
    uint32_t seq;
    float global_scale;
    uint16_t n;
    wire_weight w[WIRE_LIST_MAX];
} wire_set_state;

/* SET_CURVES (1.1): the rig's whole curve set, by ARKit name. */
typedef struct wire_curve {
    wire_str name;
    float value;
} wire_curve;

typedef struct wire_set_curves {
    uint32_t handle;
    uint32_t seq;
    uint16_t n;
    wire_curve c[WIRE_CURVES_MAX];
} wire_set_curves;

/* CALIBRATE (1.1 extension): a Live Link rig's neutral pose, taken from
 * the curves it received in the last `seconds`, or cleared. */
#define WIRE_CALIBRATE_CLEAR 0
#define WIRE_CALIBRATE_REST 1
#define WIRE_CALIBRATE_MAX_S 4.0f
typedef struct wire_calibrate {
    uint32_t handle;
    uint8_t action;   /* WIRE_CALIBRATE_CLEAR or _REST */
    float seconds;    /* the window for _REST: (0, WIRE_CALIBRATE_MAX_S] */
} wire_calibrate;

typedef struct wire_subscribe {
    uint32_t handle;
    uint8_t content, encoding;
    uint16_t width, height, max_fps;
    uint8_t quality;
    /* Extension (docs/PROTOCOL.md): an optional camera for rendered frames,
     * three trailing f32 (yaw and pitch in degrees, distance in metres, 0 =
     * fit the head). Old peers neither send nor read them. */
    int has_camera;
    float yaw_deg, pitch_deg, distance;
} wire_subscribe;

typedef struct wire_ping {
    uint64_t client_time;
} wire_ping;

typedef struct wire_upload {
    wire_str new_subject;
    wire_str source_subject;
    uint16_t width, height;
    /* Encoding reads `pixels` (width*height host floats). Decoding sets
     * `raw` to the width*height*4 little-endian bytes in the payload (not
     * aligned; read them with wire_get_f32s) and leaves `pixels` NULL. */
    const float *pixels;
    const uint8_t *raw;
    /* Extension (docs/PROTOCOL.md): a trailing u8 of flags, then, with
     * WIRE_UPLOAD_MELANIN, width*height f32 of the character's melanin
     * (`melanin` to encode; `melanin_raw` when decoded, as for `raw`).
     * Without the byte (has_flags 0: an old client) an existing subject is
     * replaced, as in 1.0. */
    int has_flags;
    uint8_t flags;
    const float *melanin;
    const uint8_t *melanin_raw;
} wire_upload;

enum {
    WIRE_UPLOAD_REPLACE = 1, /* overwrite a subject of that name */
    WIRE_UPLOAD_MELANIN = 2  /* a melanin map follows the hemoglobin */
};

typedef struct wire_welcome {
    uint16_t major, minor;
    wire_str server_name;
    uint8_t role;
    uint32_t max_payload;
    uint16_t max_width, max_height, max_fps;
} wire_welcome;

typedef struct wire_subject_info {
    wire_str name;
    uint16_t width, height;
    uint16_t nb;
    wire_str bases[WIRE_LIST_MAX];
} wire_subject_info;

typedef struct wire_subjects {
    uint16_t n;
    /* Encoding reads items[0..n). */
    const wire_subject_info *items;
    /* Decoding leaves items NULL and points raw at the n entries, already
     * validated; read them with wire_subjects_iter/wire_subjects_next. */
    const uint8_t *raw;
    size_t raw_len;
} wire_subjects;

typedef struct wire_opened {
    uint32_t handle;
    wire_str subject;
    uint16_t width, height;
    uint16_t nb;
    wire_str bases[WIRE_LIST_MAX];
    /* Extension (docs/PROTOCOL.md): a trailing u16, the handles holding
     * this rig now, this one included, so a client can tell that nobody
     * else will keep a shared state alive. Old servers do not send it. */
    int has_holders;
    uint16_t holders;
} wire_opened;

typedef struct wire_subscribed {
    uint32_t stream;
    uint8_t content, encoding;
    uint16_t width, height, max_fps;
} wire_subscribed;

typedef struct wire_frame {
    uint32_t stream;
    uint32_t state_seq;
    uint64_t t_state, t_ready; /* ns of the server's monotonic clock */
    uint8_t content, encoding;
    uint16_t width, height;
    const uint8_t *data; /* the encoded image, to the end of the payload */
    size_t data_len;
} wire_frame;

/* STATE (1.1): what a rig applies, on a content-4 stream. */
typedef struct wire_state_msg {
    uint32_t stream;
    uint32_t state_seq;
    uint64_t t_state;
    float global_scale;
    uint16_t n; /* the subject's bases, in its order */
    wire_weight w[WIRE_LIST_MAX];
    uint16_t m; /* 0 when the rig has no curves */
    wire_curve c[WIRE_CURVES_MAX];
    /* 1.2, trailing, optional: the Live Link packet's frame time in ns
     * ((frame + sub-frame) * den / num s) of the state. */
    int has_timecode;
    uint64_t timecode_ns;
} wire_state_msg;

typedef struct wire_pong {
    uint64_t client_time, server_time;
} wire_pong;

typedef struct wire_error_msg {
    uint16_t code; /* a wire_code */
    wire_str message;
} wire_error_msg;

typedef struct wire_msg {
    uint16_t type;
    uint16_t flags;
    uint32_t id;
    /* Set by wire_parse/wire_decode when the 12 header bytes were read, so
     * an ERROR reply can echo `id` (PROTOCOL.md: "whenever the header could
     * be read; otherwise 0"). */
    int has_header;
    uint32_t length; /* payload length from the header (decode only) */
    union {
        wire_hello hello;
        wire_open open;
        wire_handle_msg close;
        wire_set_state set_state;
        wire_set_curves set_curves;
        wire_calibrate calibrate;
        wire_state_msg state;
        wire_subscribe subscribe;
        wire_handle_msg unsubscribe;
        wire_ping ping;
        wire_upload upload;
        wire_welcome welcome;
        wire_subjects subjects;
        wire_opened opened;
        wire_subscribed subscribed;
        wire_frame frame;
        wire_pong pong;
        wire_error_msg error;
    } u; /* LIST, BYE and OK have no payload */
} wire_msg;

/* ------------------------------------------------------------------ */
/* Parsing                                                             */

/* Reads the 12-byte header. Returns WIRE_HEADER_SIZE, or 0 when len < 12. */
int wire_header_read(const uint8_t *buf, size_t len, wire_header *h);
/* Writes the 12-byte header. */
void wire_header_write(uint8_t out[WIRE_HEADER_SIZE], const wire_header *h);

/* Frames one message out of buf[0..len) without looking at its payload.
 * Returns 1 with *payload and *total (12 + length) set when the whole
 * message is there; 0 when more bytes are needed (h is filled once 12 bytes
 * are there, so the caller knows how much to expect); WIRE_ELIMIT as soon
 * as the header declares a payload over max_payload (the payload is never
 * read). */
int wire_split(const uint8_t *buf, size_t len, uint32_t max_payload,
               wire_header *h, const uint8_t **payload, size_t *total);

/* Decodes the payload of one framed message into out (views into payload).
 * Returns 0, WIRE_ETYPE for an unknown type, WIRE_EMALFORMED when a field or
 * a length runs past the payload (out->u is then all zero), WIRE_ELIMIT
 * when a list exceeds its capacity (WIRE_LIST_MAX, WIRE_CURVES_MAX): that
 * list's count is 0 and the fields before it are kept, so a receiver can
 * still tell which handle it was for. out->type/flags/id/has_header are set
 * on every path. Trailing bytes past the known fields are ignored. */
int wire_decode(const wire_header *h, const uint8_t *payload, wire_msg *out);

/* wire_split + wire_decode. Returns 1 with *consumed set when one message
 * was decoded; 0 when incomplete (*consumed 0); a negative code when bad.
 * On WIRE_ETYPE/WIRE_EMALFORMED/WIRE_ELIMIT from decoding, *consumed is the
 * message's size so a caller that wants to carry on can skip it; on
 * WIRE_ELIMIT from the header it is 0 (the payload was never read). */
int wire_parse(const uint8_t *buf, size_t len, uint32_t max_payload,
               wire_msg *out, size_t *consumed);

/* Iterates over a decoded SUBJECTS message. */
typedef struct wire_subjects_iter {
    const uint8_t *p;
    size_t left;
    uint16_t remaining;
} wire_subjects_iter;
void wire_subjects_iter_init(wire_subjects_iter *it, const wire_subjects *s);
/* Returns 1 with *out filled, 0 at the end, WIRE_EMALFORMED on bytes that
 * were not validated by wire_decode. */
int wire_subjects_next(wire_subjects_iter *it, wire_subject_info *out);

/* ------------------------------------------------------------------ */
/* Encoding                                                            */

/* Writes m (type, flags, id and the payload for its type) to buf. *len is
 * always set to the message's full size (0 when m cannot be encoded), so a
 * call with cap 0 measures. Returns 0, WIRE_ENOSPACE when cap < *len
 * (nothing written), WIRE_ETYPE for an unknown type, WIRE_ELIMIT when a
 * string, a list or the payload is too long for its length field,
 * WIRE_EINVAL for NULL data with a non-zero length. */
int wire_encode(const wire_msg *m, uint8_t *buf, size_t cap, size_t *len);
/* The same into a malloc'd buffer of exactly *len bytes. */
int wire_encode_alloc(const wire_msg *m, uint8_t **buf, size_t *len);

/* The first WIRE_FRAME_HEAD bytes of a FRAME whose image (f->data_len bytes,
 * f->data not read) follows separately: lets a server send one shared image
 * buffer to many streams with a small per-stream head. The message id and
 * the payload's stream field both carry f->stream (bytes 8..11 and 12..15).
 * Returns 0 or WIRE_ELIMIT when the payload would not fit a u32. */
int wire_frame_head(const wire_frame *f, uint8_t out[WIRE_FRAME_HEAD]);

/* ------------------------------------------------------------------ */
/* Printing and the message table                                      */

/* One line for m, for logs and tests: its type, id, flags when set, then
 * every field by PROTOCOL.md's name, lists in [...], strings quoted with
 * non-printable bytes as \xNN, images and maps by their size only, e.g.
 *   SET_STATE id=3 flags=0x1 handle=1 seq=9 global_scale=1 weights=[{basis="anger" weight=0.5}]
 * Works like snprintf: writes at most cap bytes (NUL included) and returns
 * the length the whole line needs. */
size_t wire_print(const wire_msg *m, char *buf, size_t cap);
/* The codec's table of message layouts (src/wire_layout.c, the one place
 * each message is described) as JSON: {"major", "minor", "header_size",
 * "messages": [{"type", "name", "fields": [{"name", "kind", ...}]}]}.
 * Kinds: u8 u16 u32 u64 f32 str magic4, list (u16 count, "max", "of" the
 * element's fields), f32s (width*height floats; "when" names the u8
 * field and the bit it is sent under),
 * bytes (to the end), optional (the fields after it trail, all or none).
 * client/web/wire.js is checked against it (tests/web/wire_layout.test.mjs).
 * Returns the length like wire_print. */
size_t wire_layout_json(char *buf, size_t cap);

/* ------------------------------------------------------------------ */
/* Helpers for values                                                  */

/* A view of a C string (strlen clamped to 65535; longer strings are refused
 * by wire_encode only if they were meant to be longer, so check first). */
wire_str wire_cstr(const char *s);
/* 1 when s equals the C string c. */
int wire_str_eq(wire_str s, const char *c);
/* Copies s into dst as a C string. Returns s.len, or WIRE_ELIMIT when
 * s.len >= cap, WIRE_EINVAL when s holds a NUL byte. dst is "" on failure. */
int wire_str_copy(char *dst, size_t cap, wire_str s);
/* [A-Za-z0-9_.-]{1,63}: subject, instance and client names. */
int wire_name_valid(wire_str s);
/* [a-z0-9_]{1,31}: basis names. */
int wire_basis_valid(wire_str s);
/* 1 when PROTOCOL.md allows this content with this encoding. */
int wire_combo_supported(int content, int encoding);
/* Channels of a content (1 or 3), 0 for an unknown content. */
int wire_content_channels(int content);
/* Bytes per sample of a raw encoding (4, 2, 1), 0 for the others. */
int wire_raw_sample_size(int encoding);

/* IEEE 754 half conversion, round to nearest even, NaN and infinity kept. */
uint16_t wire_f32_to_f16(float f);
float wire_f16_to_f32(uint16_t h);
/* n little-endian f32 from/to unaligned bytes. */
void wire_get_f32s(float *dst, const uint8_t *src, size_t n);
void wire_put_f32s(uint8_t *dst, const float *src, size_t n);

/* ------------------------------------------------------------------ */
/* Curves and Live Link Face packets (1.1)                             */

/* The 61 curves of Live Link Face, in its packet order (data/livelink
 * README): 0-51 ARKit blend-shape coefficients in [0, 1], 52-60 head and
 * eye rotations in radians within [-pi, pi]. SET_CURVES names them;
 * STATE lists them in this order. The table is arkit.h's (arkit/), the
 * one the face module names curves by too; these are the codec's names
 * for it. */
#define WIRE_NCURVES ARKIT_NCURVES
#define WIRE_CURVE_SHAPES ARKIT_SHAPE_CURVES
#define wire_curve_names arkit_curve_names
/* Index of a curve by exact (case-sensitive) name, or -1. */
int wire_curve_index(wire_str name);
/* 1 when v is finite and in the curve's range. */
int wire_curve_value_valid(int index, float v);

/* One Live Link Face datagram, packet version 6, big-endian throughout:
 * u8 version, u32 n + device id, u32 n + subject name, i32 frame, f32
 * sub-frame, i32 rate numerator, i32 rate denominator, u8 count, count f32.
 * Device and subject are views into the datagram. */
#define WIRE_LL_VERSION 6
/* Device ids are UUIDs (36 bytes; the recordings carry 32), subject names
 * short labels: 255 bytes is generous for both and bounds what a receiver
 * keeps per device. */
#define WIRE_LL_NAME_MAX 255
typedef struct wire_ll_packet {
    wire_str device, subject;
    int32_t frame;
    float subframe;
    int32_t rate_num, rate_den;
    int count;
    float curves[WIRE_NCURVES];
} wire_ll_packet;

/* Why a datagram was refused: X(NAME, code, metrics label, text). */
#define WIRE_LL_ERR_MAP(X)                                                              \
    X(TRUNCATED, -1, "truncated", "a field or length runs past the datagram")          \
    X(VERSION, -2, "version", "packet version is not 6")                               \
    X(NAME, -3, "name", "device id or subject name is empty or over 255 bytes")        \
    X(COUNT, -4, "count", "curve count is not 61")                                     \
    X(VALUE, -5, "value", "a curve is NaN, infinite or out of its range")              \
    X(TRAILING, -6, "trailing", "bytes follow the last curve")                         \
    X(RATE, -7, "rate", "frame rate numerator or denominator is not positive")
#define WIRE_LL_NERR 7
typedef enum {
#define WIRE__LL_ENUM(name, v, label, text) WIRE_LL_E##name = v,
    WIRE_LL_ERR_MAP(WIRE__LL_ENUM)
#undef WIRE__LL_ENUM
} wire_ll_err;
/* "truncated", ...: the label /metrics counts under; "unknown" otherwise. */
const char *wire_ll_err_label(int code);
const char *wire_ll_strerror(int code);
/* Parses one datagram; every length is checked against len before it is
 * used. Returns 0 or a WIRE_LL_E* code; *out is cleared on failure. */
int wire_ll_parse(const uint8_t *buf, size_t len, wire_ll_packet *out);
/* The same checks but for the curve values, which are returned as sent
 * (NaN and out-of-range included): for a receiver that clamps and counts
 * them itself (blushd --livelink). */
int wire_ll_parse_raw(const uint8_t *buf, size_t len, wire_ll_packet *out);
/* Writes a version-6 packet (for senders and tests). Returns the size, or
 * WIRE_ENOSPACE / WIRE_EINVAL. */
int wire_ll_write(const wire_ll_packet *p, uint8_t *buf, size_t cap);

/* ================================================================== */
/* WebSocket (RFC 6455) and HTTP/1.1 request heads: prefix ws_, codes  */
/* WS_E* (src/ws.c)                                                    */
/* ================================================================== */

/* The server side of RFC 6455 (WebSocket) and the bit of HTTP/1.1
 * it rides on, as a codec with no I/O: SHA-1 and base64 for the handshake,
 * an HTTP request-head parser, the opening-handshake checks, a frame reader
 * and frame heads to write. blushd's web layer (server/http.c) feeds it the
 * bytes a socket delivered and turns what it answers into writes; the v1 messages
 * carried in binary WebSocket messages go to the same session code as over
 * TCP (docs/PROTOCOL.md, "Transport").
 *
 * Overview
 *   Like wire.h, every parser takes the bytes that have arrived so far and
 *   answers "done, *consumed bytes", "incomplete, call again with more"
 *   (0) or "bad" (a negative WS_E* code). Parsers never allocate and never
 *   read past the given length. Results are views into the caller's buffer.
 *
 * Usage (a connection)
 *   ws_http_request rq;
 *   int n = ws_http_parse(buf, len, head_max, &rq);   // 0: read more
 *   char accept[WS_ACCEPT_LEN + 1];
 *   const char *why;
 *   int status = ws_handshake_check(&rq, accept, &why); // 101, or 400/426 and why
 *   ... write the 101 response, then for every read:
 *   ws_reader rd;  ws_reader_init(&rd);
 *   ws_event ev;  size_t used;
 *   int rc = ws_read(&rd, buf, len, max_message, &ev, &used);
 *   rc == 1: an event (a data fragment, ping, pong or close), drop `used`;
 *   rc == 0: read more;  rc < 0: send a close with ev.close_code.
 *
 * Threads
 *   ws_reader is the only state, one per connection; everything else is
 *   pure and may be called from any thread.
 */

/* ------------------------------------------------------------------ */
/* Codes                                                               */

#define WS_ERRNO_MAP(X)                                                \
    X(MALFORMED, -1, "malformed HTTP request or WebSocket frame")      \
    X(LIMIT, -2, "over a size limit")                                  \
    X(PROTOCOL, -3, "WebSocket protocol violation")                    \
    X(UNSUPPORTED, -4, "unsupported WebSocket data (text frames)")     \
    X(BADDATA, -5, "invalid data in a close frame (UTF-8, code)")

typedef enum {
#define WS__ERR_ENUM(name, v, text) WS_E##name = v,
    WS_ERRNO_MAP(WS__ERR_ENUM)
#undef WS__ERR_ENUM
} ws_errcode;

const char *ws_strerror(int code);

/* Opcodes (RFC 6455 section 5.2). */
enum { WS_OP_CONT = 0, WS_OP_TEXT = 1, WS_OP_BINARY = 2, WS_OP_CLOSE = 8, WS_OP_PING = 9, WS_OP_PONG = 10 };

/* Close codes (RFC 6455 section 7.4.1) used by blushd. */
enum {
    WS_CLOSE_NORMAL = 1000,
    WS_CLOSE_GOING_AWAY = 1001,
    WS_CLOSE_PROTOCOL = 1002,
    WS_CLOSE_UNSUPPORTED = 1003,
    WS_CLOSE_NO_STATUS = 1005,  /* never sent: "the close frame had no code" */
    WS_CLOSE_BAD_DATA = 1007,
    WS_CLOSE_POLICY = 1008,
    WS_CLOSE_TOO_BIG = 1009,
    WS_CLOSE_INTERNAL = 1011
};

/* A frame head is 2 bytes plus 2 or 8 of length plus 4 of mask. */
#define WS_HEAD_MAX 14
/* Control frames carry at most 125 bytes (section 5.5). */
#define WS_CONTROL_MAX 125
/* base64 of a 20-byte SHA-1 digest. */
#define WS_ACCEPT_LEN 28
/* Headers one request may have; the codec keeps them in a fixed array. A
 * browser's upgrade request has about 15. */
#define WS_HTTP_MAX_HEADERS 64

/* ------------------------------------------------------------------ */
/* SHA-1 (FIPS 180-4) and base64 (RFC 4648), for Sec-WebSocket-Accept  */

typedef struct ws_sha1_ctx {
    uint32_t h[5];
    uint64_t bytes;
    uint8_t block[64];
    size_t fill;
} ws_sha1_ctx;

void ws_sha1_init(ws_sha1_ctx *c);
void ws_sha1_update(ws_sha1_ctx *c, const void *data, size_t len);
void ws_sha1_final(ws_sha1_ctx *c, uint8_t digest[20]);
void ws_sha1(const void *data, size_t len, uint8_t digest[20]);

/* Writes the padded base64 of src and a NUL. Returns the length written
 * (4 * ceil(n / 3)), or WS_ELIMIT when cap is too small ("" then). */
int ws_base64_encode(const uint8_t *src, size_t n, char *dst, size_t cap);
/* Decodes padded base64 (no whitespace). Returns the byte count, or
 * WS_EMALFORMED / WS_ELIMIT (more than cap bytes). */
int ws_base64_decode(const char *src, size_t n, uint8_t *dst, size_t cap);

/* Sec-WebSocket-Accept for a Sec-WebSocket-Key: base64(SHA-1(key + GUID)). */
void ws_accept_key(const char *key, size_t len, char out[WS_ACCEPT_LEN + 1]);

/* ------------------------------------------------------------------ */
/* HTTP/1.1 request heads (RFC 9112)                                   */

typedef struct ws_view {
    const char *ptr;
    size_t len;
} ws_view;

typedef struct ws_http_header {
    ws_view name, value; /* value without surrounding whitespace */
} ws_http_header;

typedef struct ws_http_request {
    ws_view method, target;
    int minor;           /* HTTP/1.minor */
    int nheaders;
    ws_http_header headers[WS_HTTP_MAX_HEADERS];
} ws_http_request;

/* Parses a request line and headers up to the empty line (CRLF or bare LF
 * line ends). Returns the head's length in bytes once it is complete, 0
 * while it is not (and still within max_head), WS_ELIMIT when the head
 * is longer than max_head or has more than WS_HTTP_MAX_HEADERS headers,
 * WS_EMALFORMED for anything else that is not HTTP/1.x: control bytes,
 * a bad token, an obsolete folded line, a version other than 1.x. */
int ws_http_parse(const char *buf, size_t len, size_t max_head, ws_http_request *out);

/* The first header of that name (case-insensitive), or NULL. */
const ws_view *ws_http_header_get(const ws_http_request *r, const char *name);
/* 1 when the comma-separated header `name` lists `token` (case-insensitive;
 * all headers of that name count), else 0. */
int ws_http_has_token(const ws_http_request *r, const char *name, const char *token);

/* The opening handshake (RFC 6455 section 4.2.1). Returns 101 with the
 * accept value in `accept` for a valid upgrade: GET, HTTP/1.1 or later, a
 * Host, Upgrade: websocket, Connection: upgrade, a key that is base64 of
 * 16 bytes, Sec-WebSocket-Version: 13, and no body. Returns 426 when only
 * the version is wrong (the response must then name version 13), 400
 * otherwise; *why says what was wrong. The request target is not looked at. */
int ws_handshake_check(const ws_http_request *r, char accept[WS_ACCEPT_LEN + 1], const char **why);

/* ------------------------------------------------------------------ */
/* Frames                                                              */

typedef struct ws_frame {
    int fin;
    int opcode;
    int masked;
    uint8_t mask[4];
    uint64_t length;    /* payload bytes */
    size_t head_len;    /* 2..14 */
} ws_frame;

/* Reads one frame head. Returns 1 when the head is complete (the payload
 * may not be there yet), 0 when more bytes are needed, WS_EMALFORMED for a
 * length that does not use the shortest form or sets the 64-bit length's
 * top bit. Checks nothing else. */
int ws_frame_head_parse(const uint8_t *buf, size_t len, ws_frame *f);

/* Writes a frame head: FIN as given, no RSV bits, masked with `mask` when
 * it is not NULL (clients; servers send unmasked). Returns its length. */
size_t ws_frame_head_write(uint8_t out[WS_HEAD_MAX], int opcode, int fin, uint64_t length, const uint8_t *mask);
/* XORs n bytes with the mask, starting `offset` bytes into the payload. */
void ws_mask(uint8_t *p, size_t n, const uint8_t mask[4], uint64_t offset);

/* A close frame's payload: a big-endian code and a reason (cut to fit 125
 * bytes at a UTF-8 boundary). Returns its length. */
size_t ws_close_payload(uint8_t out[WS_CONTROL_MAX], int code, const char *reason);
/* 1 when the n bytes are valid UTF-8 (no overlongs, surrogates or code
 * points above U+10FFFF). */
int ws_utf8_valid(const uint8_t *p, size_t n);

/* ------------------------------------------------------------------ */
/* Reading a client's frames                                           */

/* Sequencing state between frames: is a fragmented message open? */
typedef struct ws_reader {
    int in_message;
    int opcode;          /* of the open message */
    uint64_t size;       /* its payload bytes so far */
} ws_reader;

enum { WS_EV_DATA = 1, WS_EV_PING, WS_EV_PONG, WS_EV_CLOSE };

typedef struct ws_event {
    int kind;            /* WS_EV_* */
    int opcode;          /* DATA: the message's opcode (always BINARY; text is refused) */
    int first, last;     /* DATA: the frame starts / ends its message */
    uint8_t *payload;    /* unmasked in place, inside the caller's buffer */
    size_t len;
    uint64_t message_size; /* DATA: the message's bytes so far, this frame included */
    int close_code;      /* CLOSE: the peer's code (WS_CLOSE_NO_STATUS if none);
                            on an error: the code to close with */
    const uint8_t *reason;  /* CLOSE: the peer's reason (valid UTF-8) */
    size_t reason_len;
} ws_event;

void ws_reader_init(ws_reader *r);

/* Takes one complete frame from buf[0..len), checks it against RFC 6455
 * for a server (masked, no RSV bits, known opcodes, control frames short
 * and unfragmented, continuations only inside a message, close codes and
 * reasons valid) and unmasks its payload in place. A data message is
 * refused once its payload would pass max_message (WS_ELIMIT, close code
 * 1009), as soon as the frame head is read. Text messages are refused
 * (WS_EUNSUPPORTED, 1003): v1 messages are binary.
 * Returns 1 with *ev and *consumed set; 0 while the frame is incomplete (the
 * buffer is untouched); a negative code with ev->close_code set. */
int ws_read(ws_reader *r, uint8_t *buf, size_t len, uint64_t max_message, ws_event *ev, size_t *consumed);

#ifdef __cplusplus
}
#endif

#endif
