/* wire_layout.h — the codec's one description of every message (private to
 * protocol/src). Each message type has one row in wire_layout.c: its
 * payload fields in wire order, each with the member of the wire.h struct
 * it lives in. wire.c walks these rows to decode, to encode and to print,
 * and wire_layout_json() prints them for the browser codec's check
 * (tests/web/wire_layout.test.mjs), so a field is written down once. */
#ifndef BLUSH_WIRE_LAYOUT_H
#define BLUSH_WIRE_LAYOUT_H

#include <stddef.h>
#include <stdint.h>

/* X(NAME, json name): what a field is on the wire. */
#define WIRE_KIND_MAP(X)                                                       \
    X(U8, "u8")         /* uint8_t */                                          \
    X(U16, "u16")       /* uint16_t, little-endian */                          \
    X(U32, "u32")                                                              \
    X(U64, "u64")                                                              \
    X(F32, "f32")       /* float, IEEE bits little-endian */                   \
    X(MAGIC, "magic4")  /* uint8_t[4], as sent */                              \
    X(STR, "str")       /* u16 length + bytes: a wire_str view */              \
    X(LIST, "list")     /* u16 count + count elements, into a fixed array */   \
    X(ENTRIES, "list")  /* the same on the wire; decoded as a validated raw    \
                           view (SUBJECTS), encoded from a pointer */          \
    X(PIXELS, "f32s")   /* width * height f32 (UPLOAD_NEUTRAL) */              \
    X(REST, "bytes")    /* every byte to the end of the payload (FRAME) */     \
    X(OPTIONAL, "optional") /* the fields after it trail: all or none */

typedef enum {
#define WIRE__KIND_ENUM(name, json) WIRE_K_##name,
    WIRE_KIND_MAP(WIRE__KIND_ENUM)
#undef WIRE__KIND_ENUM
} wire_kind;

struct wire_layout;

/* One field. Members are byte offsets into the message's struct (the
 * union member of wire_msg, or an element of a list). */
typedef struct wire_field {
    const char *name;  /* PROTOCOL.md's name for it */
    uint8_t kind;      /* wire_kind */
    uint16_t off;      /* the value; LIST: the array; ENTRIES: the items
                          pointer (to encode); PIXELS: the host floats (to
                          encode); REST: the pointer */
    uint16_t count;    /* LIST, ENTRIES: the u16 count member */
    uint16_t view;     /* PIXELS, ENTRIES: the decoded view (a pointer) */
    uint16_t len;      /* ENTRIES: raw_len; REST: data_len (size_t) */
    uint16_t width, height; /* PIXELS: the u16 members it counts by */
    uint16_t has;      /* OPTIONAL: the int has_ member */
    uint16_t max;      /* LIST: capacity */
    uint8_t when;      /* PIXELS: only when the u8 member at when_off has
                          this bit (0: always) */
    uint16_t when_off;
    const struct wire_layout *elem; /* LIST, ENTRIES: one element */
} wire_field;

typedef struct wire_layout {
    int type;          /* wire_type; 0 for an element layout */
    const char *name;  /* "HELLO", ...; an element: what PROTOCOL.md calls it */
    size_t size;       /* of the struct the offsets are into */
    int nfields;
    const wire_field *f;
} wire_layout;

/* The row of a message type, or NULL for an unknown one. */
const wire_layout *wire__layout(int type);

/* Text appended like snprintf at p + n, counting on past cap so the caller
 * learns the length it needs (wire_print, wire_layout_json). */
typedef struct wire_sbuf {
    char *p;
    size_t cap, n;
} wire_sbuf;
void wire__cat(wire_sbuf *b, const char *fmt, ...) __attribute__((format(printf, 2, 3)));

#endif
