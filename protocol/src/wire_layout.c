/* Every v1 message once: its payload fields in wire order (PROTOCOL.md's
 * tables), each tied to the wire.h member that holds it. The decoder, the
 * encoder and the printer in wire.c walk these rows; wire_layout_json()
 * prints them for the check of client/web/wire.js. A new field is one line
 * here (and its member in wire.h). */
#include "wire_layout.h"

#include <stdarg.h>
#include <stdio.h>

#include "wire.h"

/* Field makers; S is the struct of the row being written. */
#define FIELD(K, m, nm) { .name = nm, .kind = WIRE_K_##K, .off = offsetof(S, m) }
#define U8(m) FIELD(U8, m, #m)
#define U16(m) FIELD(U16, m, #m)
#define U32(m) FIELD(U32, m, #m)
#define U32_AS(m, nm) FIELD(U32, m, nm)
#define U64(m) FIELD(U64, m, #m)
#define F32(m) FIELD(F32, m, #m)
#define STR(m) FIELD(STR, m, #m)
#define STR_AS(m, nm) FIELD(STR, m, nm)
#define MAGIC(m) FIELD(MAGIC, m, #m)
/* A u16 count `n` then that many `e` into the array `m` (capacity cap). */
#define LIST(m, n, nm, e, cap) \
    { .name = nm, .kind = WIRE_K_LIST, .off = offsetof(S, m), .count = offsetof(S, n), .max = cap, .elem = &e }
/* Trailing fields of a later version: read when all of them are there,
 * written when has_ is set. */
#define OPTIONAL(has_) { .name = #has_, .kind = WIRE_K_OPTIONAL, .has = offsetof(S, has_) }
/* width * height f32: host floats `m` to encode, or the little-endian
 * bytes `raw` (which decoding sets); only when the u8 `flag` has `bit`. */
#define PIXELS_IF(m, raw, nm, flag, bit)                                                              \
    { .name = nm, .kind = WIRE_K_PIXELS, .off = offsetof(S, m), .view = offsetof(S, raw),             \
      .width = offsetof(S, width), .height = offsetof(S, height), .when = bit, .when_off = offsetof(S, flag) }
#define PIXELS(m, raw, nm)                                                                             \
    { .name = nm, .kind = WIRE_K_PIXELS, .off = offsetof(S, m), .view = offsetof(S, raw),             \
      .width = offsetof(S, width), .height = offsetof(S, height) }
#define NFIELDS(f) (int)(sizeof f / sizeof f[0])
#define ELEMENT(var, nm, f) static const wire_layout var = { 0, nm, sizeof(S), NFIELDS(f), f }

/* ------------------------------------------------------------------ */
/* Elements of lists                                                   */

#define S wire_str
static const wire_field basis_f[] = { { .name = "basis", .kind = WIRE_K_STR, .off = 0 } };
ELEMENT(basis_e, "basis", basis_f);
#undef S

#define S wire_weight
static const wire_field weight_f[] = { STR(basis), F32(weight) };
ELEMENT(weight_e, "weight", weight_f);
#undef S

#define S wire_curve
static const wire_field curve_f[] = { STR_AS(name, "curve"), F32(value) };
ELEMENT(curve_e, "curve", curve_f);
#undef S

#define S wire_subject_info
static const wire_field subject_f[] = { STR(name), U16(width), U16(height), LIST(bases, nb, "bases", basis_e, WIRE_LIST_MAX) };
ELEMENT(subject_e, "subject", subject_f);
#undef S

/* ------------------------------------------------------------------ */
/* Client to server                                                    */

#define S wire_hello
static const wire_field hello_f[] = { MAGIC(magic), U16(major), U16(minor), STR(token), STR(client_name) };
#undef S
#define S wire_open
static const wire_field open_f[] = { STR(subject), STR(instance) };
#undef S
#define S wire_handle_msg
static const wire_field close_f[] = { U32(handle) };
static const wire_field unsubscribe_f[] = { U32_AS(handle, "stream") };
#undef S
#define S wire_set_state
static const wire_field set_state_f[] = { U32(handle), U32(seq), F32(global_scale),
                                          LIST(w, n, "weights", weight_e, WIRE_LIST_MAX) };
#undef S
#define S wire_subscribe
static const wire_field subscribe_f[] = { U32(handle), U8(content), U8(encoding), U16(width), U16(height),
                                          U16(max_fps), U8(quality),
                                          OPTIONAL(has_camera), F32(yaw_deg), F32(pitch_deg), F32(distance) };
#undef S
#define S wire_ping
static const wire_field ping_f[] = { U64(client_time) };
#undef S
#define S wire_upload
static const wire_field upload_f[] = { STR(new_subject), STR(source_subject), U16(width), U16(height),
                                       PIXELS(pixels, raw, "hemoglobin"),
                                       OPTIONAL(has_flags), U8(flags),
                                       PIXELS_IF(melanin, melanin_raw, "melanin", flags, WIRE_UPLOAD_MELANIN) };
#undef S
#define S wire_set_curves
static const wire_field set_curves_f[] = { U32(handle), U32(seq), LIST(c, n, "curves", curve_e, WIRE_CURVES_MAX) };
#undef S
#define S wire_calibrate
static const wire_field calibrate_f[] = { U32(handle), U8(action), F32(seconds) };
#undef S

/* ------------------------------------------------------------------ */
/* Server to client                                                    */

#define S wire_welcome
static const wire_field welcome_f[] = { U16(major), U16(minor), STR(server_name), U8(role), U32(max_payload),
                                        U16(max_width), U16(max_height), U16(max_fps) };
#undef S
#define S wire_subjects
static const wire_field subjects_f[] = {
    { .name = "subjects", .kind = WIRE_K_ENTRIES, .off = offsetof(S, items), .count = offsetof(S, n),
      .view = offsetof(S, raw), .len = offsetof(S, raw_len), .elem = &subject_e },
};
#undef S
#define S wire_opened
static const wire_field opened_f[] = { U32(handle), STR(subject), U16(width), U16(height),
                                       LIST(bases, nb, "bases", basis_e, WIRE_LIST_MAX),
                                       OPTIONAL(has_holders), U16(holders) };
#undef S
#define S wire_subscribed
static const wire_field subscribed_f[] = { U32(stream), U8(content), U8(encoding), U16(width), U16(height), U16(max_fps) };
#undef S
#define S wire_frame
static const wire_field frame_f[] = {
    U32(stream), U32(state_seq), U64(t_state), U64(t_ready), U8(content), U8(encoding), U16(width), U16(height),
    { .name = "data", .kind = WIRE_K_REST, .off = offsetof(S, data), .len = offsetof(S, data_len) },
};
#undef S
#define S wire_pong
static const wire_field pong_f[] = { U64(client_time), U64(server_time) };
#undef S
#define S wire_error_msg
static const wire_field error_f[] = { U16(code), STR(message) };
#undef S
#define S wire_state_msg
static const wire_field state_f[] = { U32(stream), U32(state_seq), U64(t_state), F32(global_scale),
                                      LIST(w, n, "weights", weight_e, WIRE_LIST_MAX),
                                      LIST(c, m, "curves", curve_e, WIRE_CURVES_MAX),
                                      OPTIONAL(has_timecode), U64(timecode_ns) };
#undef S

/* ------------------------------------------------------------------ */
/* The table, in type order                                            */

#define MSG(T, S_, f) { WIRE_##T, #T, sizeof(S_), NFIELDS(f), f }
#define EMPTY(T) { WIRE_##T, #T, 0, 0, NULL }
static const wire_layout layouts[] = {
    MSG(HELLO, wire_hello, hello_f),
    EMPTY(LIST),
    MSG(OPEN, wire_open, open_f),
    MSG(CLOSE, wire_handle_msg, close_f),
    MSG(SET_STATE, wire_set_state, set_state_f),
    MSG(SUBSCRIBE, wire_subscribe, subscribe_f),
    MSG(UNSUBSCRIBE, wire_handle_msg, unsubscribe_f),
    MSG(PING, wire_ping, ping_f),
    MSG(UPLOAD_NEUTRAL, wire_upload, upload_f),
    EMPTY(BYE),
    MSG(SET_CURVES, wire_set_curves, set_curves_f),
    MSG(CALIBRATE, wire_calibrate, calibrate_f),
    MSG(WELCOME, wire_welcome, welcome_f),
    MSG(SUBJECTS, wire_subjects, subjects_f),
    MSG(OPENED, wire_opened, opened_f),
    MSG(SUBSCRIBED, wire_subscribed, subscribed_f),
    MSG(FRAME, wire_frame, frame_f),
    MSG(PONG, wire_pong, pong_f),
    EMPTY(OK),
    MSG(ERROR, wire_error_msg, error_f),
    MSG(STATE, wire_state_msg, state_f),
};
#define NLAYOUTS (int)(sizeof layouts / sizeof layouts[0])

/* Every type of WIRE_TYPE_MAP has a row (and no row is left over). */
#define WIRE__TYPE_COUNT(name, v) +1
_Static_assert(NFIELDS(layouts) == 0 WIRE_TYPE_MAP(WIRE__TYPE_COUNT), "a message type without a layout row");
#undef WIRE__TYPE_COUNT

const wire_layout *wire__layout(int type)
{
    for (int i = 0; i < NLAYOUTS; i++)
        if (layouts[i].type == type) return &layouts[i];
    return NULL;
}

/* ------------------------------------------------------------------ */
/* The table as JSON                                                   */

static const char *kind_json(int k)
{
    switch (k) {
#define WIRE__KIND_JSON(name, json) case WIRE_K_##name: return json;
        WIRE_KIND_MAP(WIRE__KIND_JSON)
#undef WIRE__KIND_JSON
    default: return "?";
    }
}

void wire__cat(wire_sbuf *b, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    int k = vsnprintf(b->n < b->cap ? b->p + b->n : NULL, b->n < b->cap ? b->cap - b->n : 0, fmt, ap);
    va_end(ap);
    if (k > 0) b->n += (size_t)k;
}

static void fields_json(wire_sbuf *b, const wire_layout *L)
{
    wire__cat(b, "[");
    for (int i = 0; i < L->nfields; i++) {
        const wire_field *f = &L->f[i];
        wire__cat(b, "%s{\"name\":\"%s\",\"kind\":\"%s\"", i ? "," : "", f->name, kind_json(f->kind));
        if (f->kind == WIRE_K_LIST) wire__cat(b, ",\"max\":%u", (unsigned)f->max);
        if (f->kind == WIRE_K_PIXELS) wire__cat(b, ",\"count\":\"width*height\"");
        if (f->when) {
            /* The u8 it depends on, by name (a field of the same row). */
            const char *flag = "?";
            for (int k = 0; k < L->nfields; k++)
                if (L->f[k].kind == WIRE_K_U8 && L->f[k].off == f->when_off) flag = L->f[k].name;
            wire__cat(b, ",\"when\":{\"field\":\"%s\",\"bit\":%u}", flag, (unsigned)f->when);
        }
        if (f->elem) {
            wire__cat(b, ",\"of\":");
            fields_json(b, f->elem);
        }
        wire__cat(b, "}");
    }
    wire__cat(b, "]");
}

size_t wire_layout_json(char *buf, size_t cap)
{
    wire_sbuf b = { buf, cap, 0 };
    if (cap) buf[0] = '\0';
    wire__cat(&b, "{\"major\":%d,\"minor\":%d,\"header_size\":%d,\"messages\":[\n", WIRE_MAJOR, WIRE_MINOR,
         WIRE_HEADER_SIZE);
    for (int i = 0; i < NLAYOUTS; i++) {
        wire__cat(&b, "%s{\"type\":%d,\"name\":\"%s\",\"fields\":", i ? ",\n" : "", layouts[i].type, layouts[i].name);
        fields_json(&b, &layouts[i]);
        wire__cat(&b, "}");
    }
    wire__cat(&b, "\n]}\n");
    return b.n;
}
