/* emotion.h — the curve -> emotion table (emotion.c, docs/SERVER.md):
 * pure functions over a table read once at start-up. */
#ifndef BLUSH_SRV_EMOTION_H
#define BLUSH_SRV_EMOTION_H

#include <stddef.h>

#include "rig.h"
#include "wire.h"

#define SRV_EMOTION_MAX 16
#define SRV_EMOTION_TERMS 32
typedef struct srv_emotion_term {
    int curve;      /* wire_curve_names index, < WIRE_CURVE_SHAPES */
    float weight;   /* may be negative: inhibits */
    char au[8];     /* the FACS action unit it stands for, for the docs */
} srv_emotion_term;
typedef struct srv_emotion {
    char name[RIG_NAME_MAX]; /* a basis name: happiness, ... */
    int nterms;
    srv_emotion_term term[SRV_EMOTION_TERMS];
    float positive;          /* sum of the positive weights */
} srv_emotion;
typedef struct srv_emotion_map {
    int n;
    srv_emotion e[SRV_EMOTION_MAX];
    double tau_s;            /* smoothing time constant */
} srv_emotion_map;
/* The built-in table (the same rows as data/emotion_map.csv). */
void srv_emotion_map_default(srv_emotion_map *out);
/* Reads a CSV of `emotion,au,curve,weight` rows; errors name file and line. */
int srv_emotion_map_load(const char *path, srv_emotion_map *out, char *err, size_t errlen);
/* Each emotion's derived weight in [0, 1] for these curves (out[e], map
 * order). */
void srv_emotion_eval(const srv_emotion_map *m, const float *curves, float *out);

#endif
