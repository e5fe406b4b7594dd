/* ws.h — the server side of RFC 6455 (WebSocket) and the bit of HTTP/1.1
 * it rides on, as a codec with no I/O: SHA-1 and base64 for the handshake,
 * an HTTP request-head parser, the opening-handshake checks, a frame reader
 * and frame heads to write. blushd's loop (http.c) feeds it the bytes a
 * socket delivered and turns what it answers into writes; the v1 messages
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
 *   int status = ws_handshake_check(&rq, accept);     // 101 or 400/426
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
#ifndef BLUSH_SRV_WS_H
#define BLUSH_SRV_WS_H

#include <stddef.h>
#include <stdint.h>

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

#endif
