/* busmsg.h — the bytes blushd puts on its NATS bus (bus.c) and the one
 * decoder that reads them back (busmsg.c). Anything on the bus subjects
 * is hostile input: a foreign client may write any bytes into the bucket,
 * so the decoder checks every length, name and number before a value
 * leaves it, and bus.c applies only what decoded (tests/fuzz/fuzz_bus.c).
 *
 * Layout (little endian), docs/SERVER.md "Shared instances on a bus":
 *   "BLB1" kind:u8 origin:str8 pub:u64 then
 *   kind 1 (state):   subject:str8 instance:str8 seq:u32 curves_seq:u32
 *                     global_scale:f32 nb:u16 weights:f32[nb] derived:f32[nb]
 *                     has_curves:u8 [curves:f32[61]]
 *   kind 2 (subject): op:u8 (1 stored, 2 removed) subject:str8
 * where str8 is a length byte and that many bytes of [A-Za-z0-9_.-]. */
#ifndef BLUSH_SRV_BUSMSG_H
#define BLUSH_SRV_BUSMSG_H

#include <stddef.h>
#include <stdint.h>

#include "net.h"
#include "rig.h"
#include "wire.h"

#define SRV_BUSMSG_MAGIC "BLB1"
enum { SRV_BUSMSG_STATE = 1, SRV_BUSMSG_SUBJECT = 2 };
enum { SRV_BUSMSG_STORED = 1, SRV_BUSMSG_REMOVED = 2 };
/* A replica's id: its --name, a '.', 16 hex digits. */
#define SRV_BUS_ORIGIN_MAX 96
/* The longest message: a state with every basis and the curves. */
#define SRV_BUSMSG_MAX (4 + 1 + 1 + SRV_BUS_ORIGIN_MAX + 8 + 2 * (1 + WIRE_NAME_MAX) + 4 + 4 + 4 + 2 + \
                        8 * RIG_MAX_BASES + 1 + 4 * WIRE_NCURVES)

typedef struct srv_busmsg {
    int kind;
    char origin[SRV_BUS_ORIGIN_MAX + 1];
    uint64_t pub;      /* the origin's publish counter */
    char subject[WIRE_NAME_MAX + 1];
    /* kind 1 */
    char instance[WIRE_NAME_MAX + 1];
    uint32_t seq, curves_seq;
    float global_scale;
    int nb;
    float weights[RIG_MAX_BASES]; /* the operator's, per subject basis */
    float derived[RIG_MAX_BASES]; /* from the curves (emotion.c), smoothed */
    int has_curves;
    float curves[WIRE_NCURVES];
    /* kind 2 */
    int op;
} srv_busmsg;

/* Writes m into buf (cap bytes, SRV_BUSMSG_MAX is always enough); returns
 * the length, or 0 when m does not fit or holds a bad name. */
size_t srv_busmsg_encode(const srv_busmsg *m, uint8_t *buf, size_t cap);
/* Reads len bytes into *m. Returns 0, or SRV_EFAIL with err naming the
 * field and value that is wrong (truncated, bad name, weight outside
 * [0, 1], NaN, trailing bytes ...); *m is then unspecified. */
int srv_busmsg_decode(const uint8_t *p, size_t len, srv_busmsg *m, char *err, size_t errlen);

#endif
