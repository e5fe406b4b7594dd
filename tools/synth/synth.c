/* Synthetic subjects (docs/SYNTH.md): a neutral hemoglobin map with vascular
 * texture and regional perfusion, a melanin map with freckles, and the eight
 * standard targets as regional changes of the neutral, slightly misaligned.
 *
 * Layout comes from the face mesh: each texel of the face primitive's UV
 * tile is rasterised back to its 3-D point, and regions are soft functions
 * of distance to anatomical anchors derived from the 68 ICT landmarks.
 * Texture comes from seeded gradient noise and random branching vessel
 * trees drawn in UV space. No rand(): one splitmix64 stream per component,
 * so every map is a pure function of (size, seed, warp, mesh). */
#include "synth.h"

#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "skin.h"
#include "face.h"

const char *const cli_synth_target_names[CLI_SYNTH_NTARGETS] = {
    "anger", "disgust", "fear", "happiness", "sadness", "surprise", "exercise", "alcohol",
};

const char *const cli_synth_region_names[CLI_SYNTH_NREGIONS] = {
#define SYN__RN(id, name) name,
    CLI_SYNTH_REGIONS(SYN__RN)
#undef SYN__RN
};

/* Fitzpatrick types I-VI: the ONE table to retune when the skin model
 * changes (issue 12). Grounded in the fits of the default optical set
 * (blush2026) to the 100 NIST spectra (docs/SKIN.md, "Fitted (Cm, Chd)
 * ranges per ITA class"): light (ITA° > 41) Cm 0-0.007, Chd 0.006-0.044;
 * intermediate/tan (10-41) Cm 0.006-0.019, Chd 0.006-0.021; brown (-30-10)
 * Cm 0.021-0.036, Chd 0.012-0.038; dark (< -30) has no measured spectrum,
 * so type 6 is an extrapolation (Cm above 0.04). In this set blood lowers
 * ITA° as much as melanin does (at Cm 0.001, Chd 0.02 -> 0.05 moves ITA°
 * from 51 to 32), so the light types sit at the low end of the measured
 * blood range: at Chd 0.04 no melanin would reach the light classes.
 * Types 1-2 use the light class's melanin, 3-4 the lower half of the
 * intermediate/tan range (the face adds sun-exposed melanin, freckles and
 * regional blood, and lighting lowers ITA° by 1-5°), 5 the lower half of
 * the brown range.
 * The classes are Chardon's (very light > 55 > light > 41 > intermediate
 * > 28 > tan > 10 > brown > -30 > dark). `blush look` (tools/cli_look.c)
 * re-measures each type on rendered PNGs (docs/RENDER.md). */
const cli_synth_skin_type cli_synth_skin_types[CLI_SYNTH_SKIN_TYPES] = {
    { 0.0002f, 0.0005f, 0.0060f, 0.0075f, 55.0f, 90.0f, "very light" },
    { 0.0018f, 0.0030f, 0.0110f, 0.0130f, 41.0f, 55.0f, "light" },
    { 0.0060f, 0.0070f, 0.0110f, 0.0130f, 28.0f, 41.0f, "intermediate" },
    { 0.0100f, 0.0120f, 0.0120f, 0.0140f, 10.0f, 28.0f, "tan" },
    { 0.0220f, 0.0270f, 0.0130f, 0.0160f, -30.0f, 10.0f, "brown" },
    { 0.0450f, 0.0650f, 0.0130f, 0.0160f, -90.0f, -30.0f, "dark" },
};

/* Physical clamps of the output (MODEL.md: Chd 0–0.32 typical, Cm 0–0.5).
 * The floor keeps a trace of blood everywhere, as real maps have. */
#define SYN_CHD_MIN 0.002f
#define SYN_CHD_MAX 0.32f
#define SYN_CM_MIN 0.001f
#define SYN_CM_MAX 0.5f
/* Vessel segments per subject: ~100 trees of a few hundred segments; the cap
 * bounds the work whatever the random branching does. */
#define SYN_MAX_SEGMENTS 40000

enum { ST_NEUTRAL = 1, ST_DETAIL, ST_BLOTCH, ST_VESSELS, ST_MEL_LOW, ST_MEL_FINE, ST_FRECKLES, ST_JITTER,
       ST_TARGET = 100 };

static int seterr(char *err, size_t errlen, int code, const char *fmt, ...) __attribute__((format(printf, 4, 5)));
static int seterr(char *err, size_t errlen, int code, const char *fmt, ...)
{
    if (err && errlen) {
        va_list ap;
        va_start(ap, fmt);
        vsnprintf(err, errlen, fmt, ap);
        va_end(ap);
    }
    return code;
}

/* ------------------------------------------------------------------ */
/* Randomness                                                          */

/* The project's PRNG (rig.h, splitmix64): one independent stream per
 * (seed, component). */
typedef rig_rng prng;
#define prng_make rig_rng_make
#define prng_next rig_rng_next
#define prng_uniform rig_rng_uniform
#define prng_range rig_rng_range
#define mix64 rig_rng_mix

static double prng_gauss(prng *r)
{
    /* Box–Muller; u1 > 0 so the log is finite. */
    double u1 = (prng_uniform(r) + 1e-12), u2 = prng_uniform(r);
    return sqrt(-2.0 * log(u1)) * cos(6.283185307179586 * u2);
}

/* Lattice hash for gradient noise. */
static uint32_t hash3(int32_t x, int32_t y, uint64_t key)
{
    uint64_t h = key ^ ((uint64_t)(uint32_t)x * 0x9e3779b185ebca87ull) ^ ((uint64_t)(uint32_t)y * 0xc2b2ae3d27d4eb4full);
    return (uint32_t)(mix64(h) >> 32);
}

/* 16 unit gradient directions. */
static const float grad16[16][2] = {
    { 1.0f, 0.0f },        { 0.92388f, 0.38268f },   { 0.70711f, 0.70711f },   { 0.38268f, 0.92388f },
    { 0.0f, 1.0f },        { -0.38268f, 0.92388f },  { -0.70711f, 0.70711f },  { -0.92388f, 0.38268f },
    { -1.0f, 0.0f },       { -0.92388f, -0.38268f }, { -0.70711f, -0.70711f }, { -0.38268f, -0.92388f },
    { 0.0f, -1.0f },       { 0.38268f, -0.92388f },  { 0.70711f, -0.70711f },  { 0.92388f, -0.38268f },
};

static float fade(float t) { return t * t * t * (t * (t * 6.0f - 15.0f) + 10.0f); }

/* Gradient noise, roughly in [-0.7, 0.7], zero at lattice points. */
static float gnoise(float x, float y, uint64_t key)
{
    float fx = floorf(x), fy = floorf(y);
    int32_t ix = (int32_t)fx, iy = (int32_t)fy;
    float tx = x - fx, ty = y - fy;
    float d[4];
    for (int k = 0; k < 4; k++) {
        int dx = k & 1, dy = k >> 1;
        const float *g = grad16[hash3(ix + dx, iy + dy, key) & 15];
        d[k] = g[0] * (tx - (float)dx) + g[1] * (ty - (float)dy);
    }
    float u = fade(tx), v = fade(ty);
    float a = d[0] + u * (d[1] - d[0]);
    float b = d[2] + u * (d[3] - d[2]);
    return a + v * (b - a);
}

/* Fractal sum over octaves: frequency f0·2^k cycles per tile, amplitude
 * gain^k, normalised so the sum keeps roughly gnoise's range. */
static float fbm(float u, float v, float f0, int octaves, float gain, uint64_t key)
{
    float s = 0.0f, a = 1.0f, norm = 0.0f, f = f0;
    for (int k = 0; k < octaves; k++) {
        /* A per-octave offset keeps lattice points of octaves apart. */
        s += a * gnoise(u * f + 17.31f * (float)k, v * f + 5.77f * (float)k, key + (uint64_t)k * 0x632be59bd9b4e019ull);
        norm += a;
        a *= gain;
        f *= 2.0f;
    }
    return s / norm;
}

/* Octaves from f0 up to about a third of the map's resolution. */
static int octaves_for(float f0, int size)
{
    int n = 0;
    for (float f = f0; f <= (float)size / 3.0f && n < 12; f *= 2.0f) n++;
    return n > 0 ? n : 1;
}

static float smoothstep(float e0, float e1, float x)
{
    float t = (x - e0) / (e1 - e0);
    t = t < 0 ? 0 : t > 1 ? 1 : t;
    return t * t * (3.0f - 2.0f * t);
}

static float clampf(float x, float lo, float hi) { return x < lo ? lo : x > hi ? hi : x; }

/* ------------------------------------------------------------------ */
/* Layout: texels → 3-D points → region weights                        */

typedef struct v3 {
    float x, y, z;
} v3;

static v3 v3_sub(v3 a, v3 b) { return (v3){ a.x - b.x, a.y - b.y, a.z - b.z }; }
static float v3_dot(v3 a, v3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
static v3 v3_lerp(v3 a, v3 b, float t) { return (v3){ a.x + t * (b.x - a.x), a.y + t * (b.y - a.y), a.z + t * (b.z - a.z) }; }

static float gauss3(v3 p, v3 c, float sigma)
{
    v3 d = v3_sub(p, c);
    return expf(-v3_dot(d, d) / (2.0f * sigma * sigma));
}

/* Distance from p to the segment ab. */
static float seg_dist(v3 p, v3 a, v3 b)
{
    v3 ab = v3_sub(b, a), ap = v3_sub(p, a);
    float t = v3_dot(ap, ab) / fmaxf(v3_dot(ab, ab), 1e-12f);
    t = clampf(t, 0, 1);
    v3 d = v3_sub(p, v3_lerp(a, b, t));
    return sqrtf(v3_dot(d, d));
}

typedef struct anchors {
    v3 eye[2];       /* subject's right (−X), left (+X) */
    v3 cheek[2];
    v3 ala[2];
    v3 corner[2];    /* mouth corners */
    v3 nose_tip, nose_root;
    v3 mouth;        /* centre of the outer lip contour */
    float mouth_a, mouth_b; /* half width, half height of the lips */
    v3 glabella;
    v3 chin;
    float brow_y, jaw_y;
    /* Where the face chart meets the back of the head beside the ears
     * (face vertices shared with head_neck, |x| > 0.05 m). */
    v3 seam[512];
    int nseam;
} anchors;

static v3 vert(const face_mesh *m, int lm)
{
    const float *p = m->prim[FACE_MESH_FACE].positions + 3 * (size_t)m->landmarks[lm];
    return (v3){ p[0], p[1], p[2] };
}

static v3 mean_lm(const face_mesh *m, int a, int b)
{
    v3 s = { 0, 0, 0 };
    for (int i = a; i <= b; i++) {
        v3 v = vert(m, i);
        s.x += v.x;
        s.y += v.y;
        s.z += v.z;
    }
    float n = (float)(b - a + 1);
    return (v3){ s.x / n, s.y / n, s.z / n };
}

/* The forward-facing surface point nearest to (x, y) in the frontal view. */
static v3 surface_at(const face_mesh *m, float x, float y)
{
    const face_mesh_prim *pr = &m->prim[FACE_MESH_FACE];
    float best = INFINITY;
    v3 r = { x, y, 0 };
    for (uint32_t i = 0; i < pr->nverts; i++) {
        const float *p = pr->positions + 3 * i, *n = pr->normals + 3 * i;
        if (n[2] < 0.3f) continue;
        float d = (p[0] - x) * (p[0] - x) + (p[1] - y) * (p[1] - y);
        if (d < best) {
            best = d;
            r = (v3){ p[0], p[1], p[2] };
        }
    }
    return r;
}

/* Multi-PIE 68 indices: jaw 0–16, brows 17–26, nose 27–35, eyes 36–47
 * (36–41 the subject's right), lips 48–67. Each subject's anchors are
 * jittered a little: perfusion patterns differ between people. */
static void make_anchors(const face_mesh *m, prng *jit, anchors *A)
{
    A->eye[0] = mean_lm(m, 36, 41);
    A->eye[1] = mean_lm(m, 42, 47);
    A->ala[0] = vert(m, 31);
    A->ala[1] = vert(m, 35);
    A->corner[0] = vert(m, 48);
    A->corner[1] = vert(m, 54);
    A->nose_tip = vert(m, 30);
    A->nose_root = vert(m, 27);
    A->mouth = mean_lm(m, 48, 59);
    A->mouth_a = 0.5f * fabsf(vert(m, 54).x - vert(m, 48).x);
    A->mouth_b = 0.5f * fabsf(vert(m, 51).y - vert(m, 57).y);
    v3 b21 = vert(m, 21), b22 = vert(m, 22);
    A->brow_y = mean_lm(m, 17, 26).y;
    A->glabella = surface_at(m, 0.5f * (b21.x + b22.x), 0.5f * (b21.y + b22.y) - 0.004f);
    v3 c8 = vert(m, 8), c57 = vert(m, 57);
    A->chin = surface_at(m, c8.x, 0.6f * c8.y + 0.4f * c57.y);
    A->jaw_y = c8.y;
    A->nseam = 0;
    const face_mesh_prim *fp = &m->prim[FACE_MESH_FACE], *hp = &m->prim[FACE_MESH_HEAD_NECK];
    uint8_t *in_head = m->nict ? calloc(m->nict, 1) : NULL;
    if (in_head) {
        for (uint32_t i = 0; i < hp->nverts; i++) in_head[hp->ict_vertex[i]] = 1;
        for (uint32_t i = 0; i < fp->nverts && A->nseam < (int)(sizeof A->seam / sizeof A->seam[0]); i++) {
            const float *q = fp->positions + 3 * (size_t)i;
            if (in_head[fp->ict_vertex[i]] && fabsf(q[0]) > 0.05f) A->seam[A->nseam++] = (v3){ q[0], q[1], q[2] };
        }
        free(in_head);
    }
    /* Cheeks: over the cheekbones, below the eyes, lateral to the nose. */
    float dx = (float)prng_range(jit, -0.003, 0.003), dy = (float)prng_range(jit, -0.003, 0.003);
    for (int s = 0; s < 2; s++) {
        float sx = s ? 1.0f : -1.0f;
        float x = A->eye[s].x * 1.22f + sx * dx;
        float y = 0.5f * (A->eye[s].y + A->ala[s].y) - 0.006f + dy;
        A->cheek[s] = surface_at(m, x, y);
    }
}

static void region_weights(const anchors *A, v3 p, v3 n, float *w)
{
    float front = smoothstep(0.0f, 0.4f, n.z);
    /* Cheeks: two broad blobs. */
    float ck = fmaxf(gauss3(p, A->cheek[0], 0.016f), gauss3(p, A->cheek[1], 0.016f));
    w[CLI_SYNTH_R_CHEEK] = ck * front;
    /* Nose: dorsum (root to tip), tip and alae. */
    float nose = fmaxf(expf(-powf(seg_dist(p, A->nose_root, A->nose_tip) / 0.0075f, 2.0f) * 0.5f),
                       gauss3(p, A->nose_tip, 0.010f));
    nose = fmaxf(nose, fmaxf(gauss3(p, A->ala[0], 0.0065f), gauss3(p, A->ala[1], 0.0065f)));
    w[CLI_SYNTH_R_NOSE] = nose * front;
    /* Lips: an ellipse around the lip contour, in front of the mouth only. */
    float ex = (p.x - A->mouth.x) / A->mouth_a, ey = (p.y - A->mouth.y) / A->mouth_b;
    float e = ex * ex + ey * ey;
    w[CLI_SYNTH_R_LIPS] = smoothstep(1.3f, 0.8f, e) * smoothstep(A->mouth.z - 0.025f, A->mouth.z - 0.012f, p.z);
    /* Ears: what sticks out sideways beyond the side of the head (which
     * reaches |x| ≈ 0.075 m on this mesh) behind the cheek, and only at the
     * ear's own height: the mesh's points beyond |x| 0.083 span y -0.009 to
     * 0.036, while the skull's side above the ear still reaches |x| 0.076-0.083
     * up to y 0.086 and without this bound flushed like an ear (a patch
     * above and behind the ear ending in a straight line). */
    float ear = smoothstep(0.076f, 0.083f, fabsf(p.x)) * smoothstep(0.025f, 0.008f, p.z) *
                smoothstep(0.052f, 0.040f, p.y) * smoothstep(-0.030f, -0.018f, p.y);
    /* The ear's back edge is where the face chart ends, and the renderer
     * continues the chart's boundary values onto the back of the head: an
     * ear flushed up to that edge left a flushed patch on the scalp behind
     * it. The flush fades out over the last centimetre before the edge. */
    if (ear > 0.0f) {
        float d2 = INFINITY;
        for (int k = 0; k < A->nseam; k++) {
            v3 d = v3_sub(p, A->seam[k]);
            float q = d.x * d.x + d.y * d.y + d.z * d.z;
            if (q < d2) d2 = q;
        }
        ear *= smoothstep(0.002f, 0.010f, sqrtf(d2));
    }
    w[CLI_SYNTH_R_EARS] = ear;
    /* Forehead: above the brows, below the hairline, central. */
    float fh = smoothstep(A->brow_y + 0.006f, A->brow_y + 0.022f, p.y) *
               smoothstep(A->brow_y + 0.085f, A->brow_y + 0.060f, p.y) * expf(-p.x * p.x / (2.0f * 0.038f * 0.038f));
    w[CLI_SYNTH_R_FOREHEAD] = fh * front;
    /* Around the eyes: anisotropic blobs, wider than tall. */
    float po = 0.0f;
    for (int s = 0; s < 2; s++) {
        v3 d = v3_sub(p, A->eye[s]);
        float q = d.x * d.x / (2.0f * 0.015f * 0.015f) + d.y * d.y / (2.0f * 0.010f * 0.010f) +
                  d.z * d.z / (2.0f * 0.015f * 0.015f);
        po = fmaxf(po, expf(-q));
    }
    w[CLI_SYNTH_R_PERIORBITAL] = po;
    w[CLI_SYNTH_R_CHIN] = gauss3(p, A->chin, 0.012f) * front;
    w[CLI_SYNTH_R_GLABELLA] = gauss3(p, A->glabella, 0.008f);
    float nl = 0.0f;
    for (int s = 0; s < 2; s++) nl = fmaxf(nl, expf(-powf(seg_dist(p, A->ala[s], A->corner[s]) / 0.006f, 2.0f) * 0.5f));
    w[CLI_SYNTH_R_NASOLABIAL] = nl * front;
    w[CLI_SYNTH_R_NECK] = smoothstep(A->jaw_y - 0.005f, A->jaw_y - 0.030f, p.y);
}

/* Gives every uncovered texel the 3-D point and normal of the nearest
 * covered texel (breadth-first from the charts), so the maps continue
 * plausibly beyond the charts instead of dropping to zero. */
static int fill_outside(int N, const uint8_t *mask, float *pos, float *nrm)
{
    size_t n = (size_t)N * (size_t)N;
    int32_t *queue = malloc(sizeof(int32_t) * n);
    uint8_t *done = malloc(n);
    if (!queue || !done) {
        free(queue);
        free(done);
        return RIG_ENOMEM;
    }
    size_t head = 0, tail = 0;
    for (size_t i = 0; i < n; i++) {
        done[i] = mask[i];
        if (mask[i]) queue[tail++] = (int32_t)i;
    }
    if (tail == 0) {
        /* Cannot happen with the ICT mesh; keep zeros rather than loop. */
        free(queue);
        free(done);
        return 0;
    }
    while (head < tail) {
        int32_t i = queue[head++];
        int x = i % N, y = i / N;
        const int nb[4][2] = { { 1, 0 }, { -1, 0 }, { 0, 1 }, { 0, -1 } };
        for (int k = 0; k < 4; k++) {
            int xx = x + nb[k][0], yy = y + nb[k][1];
            if (xx < 0 || yy < 0 || xx >= N || yy >= N) continue;
            int32_t j = yy * N + xx;
            if (done[j]) continue;
            done[j] = 1;
            memcpy(pos + 3 * (size_t)j, pos + 3 * (size_t)i, sizeof(float) * 3);
            memcpy(nrm + 3 * (size_t)j, nrm + 3 * (size_t)i, sizeof(float) * 3);
            queue[tail++] = j;
        }
    }
    free(queue);
    free(done);
    return 0;
}

/* ------------------------------------------------------------------ */
/* Vessels: random branching trees in UV space                         */

typedef struct walker {
    double u, v, ang, width;
    int steps, depth;
} walker;

/* Draws a segment with a Gaussian cross-section of standard deviation
 * sigma (pixels) into V, keeping the maximum where vessels cross. */
static void draw_segment(float *V, int N, double x0, double y0, double x1, double y1, double sigma, float amp)
{
    double r = 3.0 * sigma;
    int xa = (int)floor(fmin(x0, x1) - r), xb = (int)ceil(fmax(x0, x1) + r);
    int ya = (int)floor(fmin(y0, y1) - r), yb = (int)ceil(fmax(y0, y1) + r);
    if (xa < 0) xa = 0;
    if (ya < 0) ya = 0;
    if (xb > N - 1) xb = N - 1;
    if (yb > N - 1) yb = N - 1;
    double dx = x1 - x0, dy = y1 - y0, len2 = dx * dx + dy * dy;
    double inv2s2 = 1.0 / (2.0 * sigma * sigma);
    for (int y = ya; y <= yb; y++)
        for (int x = xa; x <= xb; x++) {
            double px = x - x0, py = y - y0;
            double t = len2 > 0 ? (px * dx + py * dy) / len2 : 0;
            t = t < 0 ? 0 : t > 1 ? 1 : t;
            double ex = px - t * dx, ey = py - t * dy;
            float val = amp * (float)exp(-(ex * ex + ey * ey) * inv2s2);
            float *o = V + (size_t)y * N + x;
            if (val > *o) *o = val;
        }
}

/* Vessel trees: each starts somewhere on the tile, meanders, thins and
 * forks. Widths are in UV units so the pattern is the same at any size;
 * the narrowest are drawn at least ~0.6 px wide so they do not alias away. */
static void vessels(float *V, int N, uint64_t seed)
{
    prng r = prng_make(seed, ST_VESSELS);
    int ntrees = 40 + (int)(prng_uniform(&r) * 25);
    walker stack[256];
    int nseg = 0;
    for (int t = 0; t < ntrees && nseg < SYN_MAX_SEGMENTS; t++) {
        int sp = 0;
        stack[sp++] = (walker){ prng_uniform(&r), prng_uniform(&r), prng_range(&r, 0, 6.283185307179586),
                                prng_range(&r, 0.0018, 0.0040), 0, 0 };
        float amp = (float)prng_range(&r, 0.5, 1.0);
        while (sp > 0 && nseg < SYN_MAX_SEGMENTS) {
            walker w = stack[--sp];
            while (w.steps < 160 && w.width > 0.0006 && nseg < SYN_MAX_SEGMENTS) {
                double step = 0.0035;
                double u1 = w.u + step * cos(w.ang), v1 = w.v + step * sin(w.ang);
                double sigma = fmax(0.5 * w.width * N, 0.6);
                /* Thinner vessels are fainter: less blood in the column. */
                float a = amp * (float)fmin(1.0, 0.35 + w.width / 0.004);
                draw_segment(V, N, w.u * N - 0.5, w.v * N - 0.5, u1 * N - 0.5, v1 * N - 0.5, sigma, a);
                nseg++;
                w.u = u1;
                w.v = v1;
                if (w.u < -0.05 || w.u > 1.05 || w.v < -0.05 || w.v > 1.05) break;
                w.ang += 0.14 * prng_gauss(&r);
                w.width *= 0.988;
                w.steps++;
                if (prng_uniform(&r) < 0.07 && w.depth < 5 && sp < 255) {
                    double side = prng_uniform(&r) < 0.5 ? -1.0 : 1.0;
                    stack[sp++] = (walker){ w.u, w.v, w.ang + side * prng_range(&r, 0.4, 0.9), w.width * 0.72, 0,
                                            w.depth + 1 };
                    w.ang -= side * 0.2;
                    w.width *= 0.9;
                }
            }
        }
    }
}

/* ------------------------------------------------------------------ */
/* Target recipes                                                      */

/* A change of the neutral: T = Hn·(1 + mult) + add, where mult and add are
 * sums over regions plus a global term. Numbers follow the paper's
 * observations (section 3.1) and the physiology it cites: deformation
 * drains compressed skin and perfuses other parts (smile: cheeks), anger
 * flushes, fear blanches, exercise and alcohol raise blood in different
 * places. */
typedef struct recipe {
    const char *name;
    float gmult, gadd;
    float mult[CLI_SYNTH_NREGIONS], add[CLI_SYNTH_NREGIONS];
    float blotch; /* multiplicative amplitude of blotchy low-frequency flush */
} recipe;

#define R_(id) [CLI_SYNTH_R_##id]
/* Magnitudes (issue 12, retuned for the measured-skin set blush2026):
 * chosen so that the paper's settings look as they do in its figure 1 on
 * a rendered face, anger at 127 % clearly flushed and fear at 81 % paler,
 * without a brick-red face. In blush2026 a doubling of blood moves a* by
 * about 3 units (it was 2-3 with a desaturated look in dj2006), so anger
 * raises the face's blood by about 1.5× before the global 1.27 (≈ 1.9× in
 * all, +2.5-3 a*), fear lowers it to about 0.8× before the 0.81. The
 * additive terms are small because the bases are now 0.006-0.016. */
static const recipe recipes[CLI_SYNTH_NTARGETS] = {
    { "anger", 0.30f, 0.002f,
      { R_(FOREHEAD) = 0.45f, R_(CHEEK) = 0.45f, R_(GLABELLA) = 0.25f, R_(NOSE) = 0.20f, R_(EARS) = 0.40f,
        R_(NECK) = 0.30f, R_(LIPS) = 0.05f, R_(CHIN) = 0.15f },
      { R_(FOREHEAD) = 0.005f, R_(CHEEK) = 0.005f, R_(EARS) = 0.004f, R_(NECK) = 0.003f }, 0.0f },
    { "disgust", 0.03f, 0.0f,
      { R_(NOSE) = 0.55f, R_(NASOLABIAL) = 0.40f, R_(GLABELLA) = 0.30f, R_(LIPS) = -0.08f, R_(CHEEK) = 0.08f },
      { R_(NOSE) = 0.0035f, R_(NASOLABIAL) = 0.002f, R_(GLABELLA) = 0.001f }, 0.0f },
    /* Fear blanches multiplicatively (vasoconstriction keeps the vascular
     * pattern; large subtractive terms would clip it to the floor). */
    { "fear", -0.16f, 0.0f,
      { R_(CHEEK) = -0.14f, R_(LIPS) = -0.16f, R_(FOREHEAD) = -0.10f, R_(NOSE) = -0.10f, R_(EARS) = -0.06f },
      { 0 }, 0.0f },
    { "happiness", 0.03f, 0.0f,
      { R_(CHEEK) = 0.55f, R_(NASOLABIAL) = 0.18f, R_(PERIORBITAL) = -0.15f, R_(LIPS) = -0.12f, R_(CHIN) = -0.06f },
      { R_(CHEEK) = 0.005f, R_(NASOLABIAL) = 0.0015f }, 0.0f },
    { "sadness", -0.06f, 0.0f,
      { R_(PERIORBITAL) = 0.30f, R_(NOSE) = 0.25f, R_(CHIN) = 0.30f, R_(GLABELLA) = 0.18f, R_(LIPS) = -0.12f,
        R_(CHEEK) = -0.10f },
      { R_(PERIORBITAL) = 0.0025f, R_(CHIN) = 0.0025f, R_(NOSE) = 0.002f }, 0.0f },
    { "surprise", -0.06f, 0.0f,
      { R_(FOREHEAD) = -0.18f, R_(PERIORBITAL) = -0.20f, R_(LIPS) = -0.18f, R_(CHEEK) = -0.08f, R_(CHIN) = -0.12f },
      { R_(FOREHEAD) = -0.0012f }, 0.0f },
    /* Exercise: a broad rise led by the cheeks and forehead (thermal
     * regulation), little blotchiness. */
    { "exercise", 0.30f, 0.003f,
      { R_(CHEEK) = 0.65f, R_(FOREHEAD) = 0.45f, R_(EARS) = 0.30f, R_(NECK) = 0.22f, R_(NOSE) = 0.10f,
        R_(PERIORBITAL) = -0.10f },
      { R_(CHEEK) = 0.008f, R_(FOREHEAD) = 0.005f }, 0.06f },
    /* Alcohol: vasodilation centred on the nose, around the eyes, the ears
     * and the neck, in blotches; the forehead hardly changes. */
    { "alcohol", 0.06f, 0.001f,
      { R_(NOSE) = 0.60f, R_(PERIORBITAL) = 0.40f, R_(EARS) = 0.50f, R_(NECK) = 0.40f, R_(NASOLABIAL) = 0.22f,
        R_(CHEEK) = 0.16f, R_(FOREHEAD) = -0.04f },
      { R_(NOSE) = 0.008f, R_(PERIORBITAL) = 0.004f, R_(EARS) = 0.006f, R_(NECK) = 0.0045f }, 0.30f },
};
#undef R_

/* ------------------------------------------------------------------ */
/* Generation                                                          */

void cli_synth_maps_free(cli_synth_maps *m)
{
    if (!m) return;
    rig_map_free(&m->hemoglobin);
    rig_map_free(&m->melanin);
    for (int i = 0; i < CLI_SYNTH_NTARGETS; i++) rig_map_free(&m->targets[i]);
    for (int i = 0; i < CLI_SYNTH_NREGIONS; i++) rig_map_free(&m->region[i]);
    free(m->face_mask);
    memset(m, 0, sizeof *m);
}

static void progress(const cli_synth_params *p, double f)
{
    if (p->progress) p->progress(p->progress_ctx, f);
}

/* Bilinear sample with clamp-to-edge at pixel coordinates (x, y). */
static float sample(const float *img, int N, float x, float y)
{
    x = clampf(x, 0.0f, (float)(N - 1));
    y = clampf(y, 0.0f, (float)(N - 1));
    int x0 = (int)x, y0 = (int)y;
    int x1 = x0 + 1 < N ? x0 + 1 : x0, y1 = y0 + 1 < N ? y0 + 1 : y0;
    float tx = x - (float)x0, ty = y - (float)y0;
    const float *r0 = img + (size_t)y0 * N, *r1 = img + (size_t)y1 * N;
    float a = r0[x0] + tx * (r0[x1] - r0[x0]);
    float b = r1[x0] + tx * (r1[x1] - r1[x0]);
    return a + ty * (b - a);
}

int cli_synth_generate(const cli_synth_params *p, cli_synth_maps *out, char *err, size_t errlen)
{
    if (out) memset(out, 0, sizeof *out);
    if (!p || !out) return seterr(err, errlen, RIG_EINVAL, "synth: NULL argument");
    int N = p->size ? p->size : CLI_SYNTH_DEFAULT_SIZE;
    if (N < CLI_SYNTH_MIN_SIZE || N > CLI_SYNTH_MAX_SIZE)
        return seterr(err, errlen, RIG_ERANGE, "synth: size %d is outside %d..%d", N, CLI_SYNTH_MIN_SIZE,
                      CLI_SYNTH_MAX_SIZE);
    float warp = p->warp_px < 0 ? fmaxf(1.0f, (float)N / 256.0f) : p->warp_px;
    if (!isfinite(warp) || warp > 64.0f)
        return seterr(err, errlen, RIG_ERANGE, "synth: warp %g px is outside 0..64", (double)warp);
    const char *mesh_path = p->mesh ? p->mesh : face_mesh_default_path();
    int skin_type = p->skin_type ? p->skin_type : CLI_SYNTH_DEFAULT_SKIN_TYPE;
    if (skin_type < 1 || skin_type > CLI_SYNTH_SKIN_TYPES)
        return seterr(err, errlen, RIG_ERANGE, "synth: skin type %d is outside 1..%d", skin_type, CLI_SYNTH_SKIN_TYPES);
    const uint64_t seed = p->seed;
    size_t n = (size_t)N * (size_t)N;
    int rc = 0;
    rig_error re;
    face_mesh *mesh = NULL;
    float *pos = NULL, *nrm = NULL, *V = NULL, *work = NULL;

    if ((rc = face_mesh_load(mesh_path, &mesh, err, errlen)) < 0) return rc;
    pos = malloc(sizeof(float) * 3 * n);
    nrm = malloc(sizeof(float) * 3 * n);
    V = calloc(n, sizeof(float));
    work = malloc(sizeof(float) * n);
    out->face_mask = malloc(n);
    out->size = N;
    if (!pos || !nrm || !V || !work || !out->face_mask) goto nomem;
    if (rig_map_alloc(&out->hemoglobin, N, N, &re) < 0 || rig_map_alloc(&out->melanin, N, N, &re) < 0) goto nomem;
    for (int i = 0; i < CLI_SYNTH_NTARGETS; i++)
        if (rig_map_alloc(&out->targets[i], N, N, &re) < 0) goto nomem;
    for (int i = 0; i < CLI_SYNTH_NREGIONS; i++)
        if (rig_map_alloc(&out->region[i], N, N, &re) < 0) goto nomem;

    /* 1. Layout. */
    rc = face_mesh_rasterize_uv(mesh, FACE_MESH_FACE, N, N, pos, nrm, out->face_mask);
    if (rc <= 0) {
        rc = seterr(err, errlen, rc < 0 ? rc : RIG_EFORMAT, "synth: %s: the face UV tile covers no texel at %d×%d",
                    mesh_path, N, N);
        goto fail;
    }
    if ((rc = fill_outside(N, out->face_mask, pos, nrm)) < 0) goto nomem;
    prng jit = prng_make(seed, ST_JITTER);
    anchors A;
    make_anchors(mesh, &jit, &A);
    for (size_t i = 0; i < n; i++) {
        float w[CLI_SYNTH_NREGIONS];
        v3 pp = { pos[3 * i], pos[3 * i + 1], pos[3 * i + 2] }, nn = { nrm[3 * i], nrm[3 * i + 1], nrm[3 * i + 2] };
        region_weights(&A, pp, nn, w);
        for (int r = 0; r < CLI_SYNTH_NREGIONS; r++) out->region[r].data[i] = w[r];
    }
    progress(p, 0.1);

    /* 2. Neutral hemoglobin. Regional amplitudes are relative to the
     * subject's base (a fair, low-blood subject keeps the same pattern, not
     * a stronger one) and vary ±20 % per subject: individual patterns differ
     * (observation 3). Lips: seven times the base at full weight, 5.4 times the
     * forehead, inside the 2.5-5.6× lips/forehead ratios unmixed from
     * photographs (docs/SKIN.md). */
    prng nr = prng_make(seed, ST_NEUTRAL);
    const cli_synth_skin_type *ty = &cli_synth_skin_types[skin_type - 1];
    float base = (float)prng_range(&nr, ty->chd_lo, ty->chd_hi);
    float amp[CLI_SYNTH_NREGIONS] = { 0 };
    const float amp0[CLI_SYNTH_NREGIONS] = {
        [CLI_SYNTH_R_CHEEK] = 0.90f, [CLI_SYNTH_R_NOSE] = 0.75f, [CLI_SYNTH_R_LIPS] = 6.00f,
        [CLI_SYNTH_R_EARS] = 0.65f, [CLI_SYNTH_R_FOREHEAD] = 0.30f, [CLI_SYNTH_R_PERIORBITAL] = -0.35f,
        [CLI_SYNTH_R_CHIN] = 0.25f, [CLI_SYNTH_R_GLABELLA] = 0.08f, [CLI_SYNTH_R_NASOLABIAL] = 0.18f,
        [CLI_SYNTH_R_NECK] = -0.15f,
    };
    for (int r = 0; r < CLI_SYNTH_NREGIONS; r++) amp[r] = base * amp0[r] * (float)prng_range(&nr, 0.8, 1.2);
    float detail_amp = (float)prng_range(&nr, 0.30, 0.40);
    /* Vessels, also relative to the base: at half to two thirds of it they
     * read as faint telangiectasia in the saturated skin model, not as the
     * dark lines an absolute 0.03 draws on a 0.01 subject. */
    float vessel_amp = base * (float)prng_range(&nr, 0.50, 0.70);
    const uint64_t k_detail = mix64(seed ^ ST_DETAIL), k_blotch = mix64(seed ^ ST_BLOTCH);
    int oct_detail = octaves_for(12.0f, N);
    vessels(V, N, seed);
    progress(p, 0.25);
    for (int y = 0; y < N; y++) {
        for (int x = 0; x < N; x++) {
            size_t i = (size_t)y * N + x;
            float u = ((float)x + 0.5f) / (float)N, v = ((float)y + 0.5f) / (float)N;
            float reg = base;
            for (int r = 0; r < CLI_SYNTH_NREGIONS; r++) reg += amp[r] * out->region[r].data[i];
            reg = fmaxf(reg, 0.6f * base);
            float low = 1.0f + 0.25f * fbm(u, v, 3.0f, 3, 0.5f, k_blotch);
            /* Capillary mottling: fine multi-octave noise, gain 0.6 keeps
             * the small scales visible. */
            float det = 1.0f + detail_amp * fbm(u, v, 12.0f, oct_detail, 0.6f, k_detail);
            /* Vessels show most where the skin is thin and sun-worn
             * (cheeks, nose), hardly on the lips. */
            float vfac = 0.25f + 0.9f * out->region[CLI_SYNTH_R_CHEEK].data[i] +
                         0.9f * out->region[CLI_SYNTH_R_NOSE].data[i] +
                         0.3f * out->region[CLI_SYNTH_R_FOREHEAD].data[i];
            /* Lips: the most blood of the face under the thinnest, least
             * pigmented cover (red lips), with less capillary mottling. */
            float lips = out->region[CLI_SYNTH_R_LIPS].data[i];
            float h = reg * (1.0f + (low * det - 1.0f) * (1.0f - 0.7f * lips)) + vessel_amp * V[i] * vfac;
            out->hemoglobin.data[i] = clampf(h, SYN_CHD_MIN, SYN_CHD_MAX);
        }
        if ((y & 63) == 0) progress(p, 0.25 + 0.15 * (double)y / N);
    }

    /* 3. Melanin: smooth, sun-exposed parts darker, lips lighter, freckles. */
    prng mr = prng_make(seed, ST_MEL_LOW);
    float mbase = (float)prng_range(&mr, ty->cm_lo, ty->cm_hi);
    const uint64_t k_ml = mix64(seed ^ ST_MEL_LOW), k_mf = mix64(seed ^ ST_MEL_FINE);
    /* Lips keep a third of the face's melanin on fair skin, but more on
     * dark skin, whose lips are pigmented too: at a third, a type 6 face
     * (Cm 0.05) got pale pink lips that no real dark-skinned person has. */
    const float lips_keep = 0.35f + 0.35f * smoothstep(0.005f, 0.05f, mbase);
    int oct_mf = octaves_for(24.0f, N);
    for (size_t i = 0; i < n; i++) {
        int x = (int)(i % (size_t)N), y = (int)(i / (size_t)N);
        float u = ((float)x + 0.5f) / (float)N, v = ((float)y + 0.5f) / (float)N;
        float sun = out->region[CLI_SYNTH_R_NOSE].data[i] + 0.6f * out->region[CLI_SYNTH_R_CHEEK].data[i] +
                    0.5f * out->region[CLI_SYNTH_R_FOREHEAD].data[i];
        /* Relative to the type's base, so a fair subject gets fair detail. */
        float c = mbase * (1.0f + 0.18f * fbm(u, v, 2.5f, 3, 0.5f, k_ml) + 0.30f * sun +
                           0.20f * out->region[CLI_SYNTH_R_PERIORBITAL].data[i]);
        c *= 1.0f - (1.0f - lips_keep) * out->region[CLI_SYNTH_R_LIPS].data[i];
        c += 0.07f * mbase * fbm(u, v, 24.0f, oct_mf, 0.55f, k_mf);
        out->melanin.data[i] = c;
    }
    prng fr = prng_make(seed, ST_FRECKLES);
    int nfreckles = (int)prng_range(&fr, 250, 600);
    /* Ephelides belong to fair skin (types I-II); on brown and dark skin a
     * few hundred dark dots read as a rash, so they thin out with the base. */
    nfreckles = (int)((float)nfreckles * (1.0f - 0.85f * smoothstep(0.005f, 0.03f, mbase)));
    float fscale = (float)prng_range(&fr, 0.6, 1.0);
    for (int k = 0, tries = 0; k < nfreckles && tries < 50 * nfreckles; tries++) {
        double u = prng_uniform(&fr), v = prng_uniform(&fr), acc = prng_uniform(&fr);
        double rad = prng_range(&fr, 0.0015, 0.0045) * N, a = fscale * mbase * prng_range(&fr, 0.35, 1.0);
        size_t at = (size_t)fmin(N - 1, v * N) * N + (size_t)fmin(N - 1, u * N);
        /* Freckles gather where the sun reaches: nose, cheeks, forehead. */
        double like = 0.08 + 0.92 * fmax(out->region[CLI_SYNTH_R_NOSE].data[at],
                                         fmax(out->region[CLI_SYNTH_R_CHEEK].data[at],
                                              0.6 * out->region[CLI_SYNTH_R_FOREHEAD].data[at]));
        if (acc > like) continue;
        k++;
        double cx = u * N - 0.5, cy = v * N - 0.5, rr = fmax(rad, 0.7);
        int xa = (int)floor(cx - rr), xb = (int)ceil(cx + rr), ya = (int)floor(cy - rr), yb = (int)ceil(cy + rr);
        for (int y = ya < 0 ? 0 : ya; y <= yb && y < N; y++)
            for (int x = xa < 0 ? 0 : xa; x <= xb && x < N; x++) {
                double d2 = ((x - cx) * (x - cx) + (y - cy) * (y - cy)) / (rr * rr);
                if (d2 >= 1.0) continue;
                out->melanin.data[(size_t)y * N + x] += (float)(a * (1.0 - d2) * (1.0 - d2));
            }
    }
    for (size_t i = 0; i < n; i++) out->melanin.data[i] = clampf(out->melanin.data[i], SYN_CM_MIN, SYN_CM_MAX);
    progress(p, 0.5);

    /* 4. Targets: regional change of the neutral (so its vascular pattern
     * stays), then a smooth warp of up to `warp` pixels (misregistration of
     * a real capture), then a trace of sensor noise. */
    for (int t = 0; t < CLI_SYNTH_NTARGETS; t++) {
        const recipe *rp = &recipes[t];
        prng tr = prng_make(seed, ST_TARGET + (uint64_t)t);
        float jm[CLI_SYNTH_NREGIONS], ja[CLI_SYNTH_NREGIONS];
        for (int r = 0; r < CLI_SYNTH_NREGIONS; r++) {
            float j = (float)prng_range(&tr, 0.85, 1.15);
            jm[r] = rp->mult[r] * j;
            ja[r] = rp->add[r] * j;
        }
        float gm = rp->gmult * (float)prng_range(&tr, 0.85, 1.15), ga = rp->gadd;
        const uint64_t k_bl = prng_next(&tr), k_wx = prng_next(&tr), k_wy = prng_next(&tr), k_no = prng_next(&tr);
        for (size_t i = 0; i < n; i++) {
            int x = (int)(i % (size_t)N), y = (int)(i / (size_t)N);
            float u = ((float)x + 0.5f) / (float)N, v = ((float)y + 0.5f) / (float)N;
            float mult = gm, add = ga;
            for (int r = 0; r < CLI_SYNTH_NREGIONS; r++) {
                float w = out->region[r].data[i];
                mult += jm[r] * w;
                add += ja[r] * w;
            }
            if (rp->blotch > 0) mult += rp->blotch * fmaxf(0.0f, 1.6f * fbm(u, v, 5.0f, 2, 0.5f, k_bl));
            work[i] = out->hemoglobin.data[i] * fmaxf(0.05f, 1.0f + mult) + add;
        }
        float *T = out->targets[t].data;
        for (size_t i = 0; i < n; i++) {
            int x = (int)(i % (size_t)N), y = (int)(i / (size_t)N);
            float u = ((float)x + 0.5f) / (float)N, v = ((float)y + 0.5f) / (float)N;
            float h;
            if (warp > 0) {
                /* fbm/0.5 spans about ±1; two octaves from 1.5 cycles per
                 * tile: a slow, non-rigid misalignment. */
                float dx = warp * clampf(fbm(u, v, 1.5f, 2, 0.5f, k_wx) * 2.0f, -1, 1);
                float dy = warp * clampf(fbm(u, v, 1.5f, 2, 0.5f, k_wy) * 2.0f, -1, 1);
                h = sample(work, N, (float)x + dx, (float)y + dy);
            } else {
                h = work[i];
            }
            /* Sensor noise of a calibrated capture: small against the
             * vascular contrast. Relative (±1.8 %, what ±0.0008 was on the
             * old 0.045 base), so a fair, low-blood subject keeps the same
             * signal-to-noise as a darker one. */
            uint32_t hn = hash3(x, y, k_no);
            h *= 1.0f + 0.018f * (((float)(hn & 0xffff) / 65535.0f) - 0.5f) * 2.0f;
            T[i] = clampf(h, SYN_CHD_MIN, SYN_CHD_MAX);
        }
        progress(p, 0.5 + 0.5 * (double)(t + 1) / CLI_SYNTH_NTARGETS);
    }
    rc = 0;
    goto done;

nomem:
    rc = seterr(err, errlen, RIG_ENOMEM, "synth: out of memory for %d×%d maps", N, N);
fail:
    cli_synth_maps_free(out);
done:
    free(pos);
    free(nrm);
    free(V);
    free(work);
    face_mesh_free(mesh);
    return rc;
}

/* ------------------------------------------------------------------ */
/* Files                                                               */

static int ensure_dir(const char *path, char *err, size_t errlen)
{
    if (mkdir(path, 0777) == 0 || errno == EEXIST) {
        struct stat st;
        if (stat(path, &st) == 0 && S_ISDIR(st.st_mode)) return 0;
        return seterr(err, errlen, RIG_EIO, "%s: exists and is not a folder", path);
    }
    return seterr(err, errlen, RIG_EIO, "%s: cannot create the folder: %s", path, strerror(errno));
}

static int join(char *buf, size_t len, const char *dir, const char *a, const char *b, char *err, size_t errlen)
{
    if ((size_t)snprintf(buf, len, "%s/%s%s", dir, a, b ? b : "") >= len)
        return seterr(err, errlen, RIG_EINVAL, "%s: path too long", dir);
    return 0;
}

/* Melanin preview range: Cm 0–0.3 covers the synthetic values (hemoglobin
 * previews use the one mapping of rig_hemoglobin_preview_png). */
#define PREVIEW_CM_MAX 0.30f

/* Generation is about a third of the wall time; file writing and the
 * subject build the rest, so the caller's progress is rescaled. */
typedef struct write_progress {
    const cli_synth_params *outer;
} write_progress;

static void gen_progress(void *ctx, double f)
{
    const write_progress *w = ctx;
    w->outer->progress(w->outer->progress_ctx, 0.35 * f);
}

static void write_step(const cli_synth_params *p, double f)
{
    if (p->progress) p->progress(p->progress_ctx, f);
}

int cli_synth_write(const char *dir, const cli_synth_params *p, rig_pool *pool, char *err, size_t errlen)
{
    if (!dir || !*dir || !p) return seterr(err, errlen, RIG_EINVAL, "synth: no output folder");
    cli_synth_maps m;
    int rc;
    rig_error re;
    re.msg[0] = 0;
    char path[4096];
    rig_subject *s = NULL;
    if ((rc = ensure_dir(dir, err, errlen)) < 0) return rc;
    if ((rc = join(path, sizeof path, dir, "targets", NULL, err, errlen)) < 0) return rc;
    if ((rc = ensure_dir(path, err, errlen)) < 0) return rc;
    cli_synth_params gp = *p;
    write_progress wp = { p };
    if (p->progress) {
        gp.progress = gen_progress;
        gp.progress_ctx = &wp;
    }
    if ((rc = cli_synth_generate(&gp, &m, err, errlen)) < 0) return rc;
    int N = m.size;

    rig_exr_channel nch[2] = { { "hemoglobin", m.hemoglobin.data }, { "melanin", m.melanin.data } };
    if ((rc = join(path, sizeof path, dir, "neutral.exr", NULL, err, errlen)) < 0) goto out;
    if ((rc = rig_exr_write(path, N, N, nch, 2, 0, &re)) < 0) goto rig_fail;
    if ((rc = join(path, sizeof path, dir, "neutral_hemoglobin.png", NULL, err, errlen)) < 0) goto out;
    if ((rc = rig_hemoglobin_preview_png(path, m.hemoglobin.data, N, N, RIG_HEMO_COLOUR_LO, RIG_HEMO_COLOUR_HI, &re)) < 0) goto rig_fail;
    if ((rc = join(path, sizeof path, dir, "neutral_melanin.png", NULL, err, errlen)) < 0) goto out;
    if ((rc = rig_png_write_map(path, m.melanin.data, N, N, 0.0f, PREVIEW_CM_MAX, &re)) < 0) goto rig_fail;

    rig_target tg[CLI_SYNTH_NTARGETS];
    for (int t = 0; t < CLI_SYNTH_NTARGETS; t++) {
        char name[64];
        snprintf(name, sizeof name, "targets/%s", cli_synth_target_names[t]);
        rig_exr_channel ch = { "hemoglobin", m.targets[t].data };
        if ((rc = join(path, sizeof path, dir, name, ".exr", err, errlen)) < 0) goto out;
        if ((rc = rig_exr_write(path, N, N, &ch, 1, 0, &re)) < 0) goto rig_fail;
        if ((rc = join(path, sizeof path, dir, name, ".png", err, errlen)) < 0) goto out;
        if ((rc = rig_hemoglobin_preview_png(path, m.targets[t].data, N, N, RIG_HEMO_COLOUR_LO,
                                              RIG_HEMO_COLOUR_HI, &re)) < 0)
            goto rig_fail;
        tg[t].name = cli_synth_target_names[t];
        tg[t].map = &m.targets[t];
        write_step(p, 0.35 + 0.25 * (t + 1) / CLI_SYNTH_NTARGETS);
    }

    char sname[RIG_SUBJECT_NAME_MAX];
    snprintf(sname, sizeof sname, "synth_%llu", (unsigned long long)p->seed);
    rig_build_params bp;
    memset(&bp, 0, sizeof bp);
    bp.name = sname;
    if ((rc = rig_subject_build(&m.hemoglobin, &m.melanin, tg, CLI_SYNTH_NTARGETS, &bp, pool, &s, &re)) < 0)
        goto rig_fail;
    write_step(p, 0.8);
    if ((rc = join(path, sizeof path, dir, "subject.exr", NULL, err, errlen)) < 0) goto out;
    if ((rc = rig_subject_write(path, s, &re)) < 0) goto rig_fail;
    write_step(p, 1.0);
    rc = 0;
    goto out;

rig_fail:
    seterr(err, errlen, rc, "%s", re.msg[0] ? re.msg : rig_strerror(rc));
out:
    rig_subject_free(s);
    cli_synth_maps_free(&m);
    return rc;
}

int cli_synth_subject(const char *dir, int size, uint64_t seed, char *err, size_t errlen)
{
    cli_synth_params p;
    memset(&p, 0, sizeof p);
    p.size = size;
    p.seed = seed;
    p.warp_px = -1.0f;
    return cli_synth_write(dir, &p, NULL, err, errlen);
}
