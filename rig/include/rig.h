/* rig.h — the Blush appearance model (Jimenez et al. 2010): maps, subjects,
 * local statistics, evaluation and transfer. Skin optics are skin/skin.h.
 *
 * Overview
 *   A subject holds a neutral hemoglobin map Hn, an optional melanin map Cm,
 *   the mean-free detail H0 = Hn - µn, and for each named basis state two
 *   low-frequency textures Δb (bias) and Δs (scale) at Bw×Bh. Evaluating a
 *   state (weights per basis and a global scale g) gives
 *       H = g · max(0, Hn + Σ wᵢ Δbᵢ↑ + H0 · Σ wᵢ Δsᵢ↑)
 *   exactly as ../docs/MODEL.md defines it.
 *
 * Usage
 *   rig_error err;
 *   rig_subject *s = NULL;
 *   if (rig_subject_read("subject.exr", &s, &err) < 0) die(err.msg);
 *   rig_state st;
 *   rig_state_init(&st);
 *   rig_state_set(&st, "anger", 0.8f, &err);
 *   float *h = malloc(sizeof(float) * s->width * s->height);
 *   if (rig_eval(s, &st, pool, h, &err) < 0) die(err.msg);
 *   rig_subject_free(s);
 *
 * Errors
 *   Functions return 0 (or a count) on success and a negative RIG_E* code on
 *   failure; `err` (may be NULL) receives a message naming the file, part,
 *   channel, pixel or value at fault. Out-parameters are cleared on entry and
 *   nothing half-built is returned.
 *
 * Threads
 *   A loaded rig_subject is immutable and may be evaluated from any number of
 *   threads at once. A rig_pool may be shared by threads: concurrent
 *   rig_pool_run calls are queued and each caller helps run its own job.
 */
#ifndef BLUSH_RIG_H
#define BLUSH_RIG_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* ------------------------------------------------------------------ */
/* Errors                                                              */

#define RIG_ERRNO_MAP(X)                                   \
    X(INVAL, -1, "invalid argument")                       \
    X(NOMEM, -2, "out of memory")                          \
    X(IO, -3, "input/output error")                        \
    X(FORMAT, -4, "malformed or unsupported file")         \
    X(RANGE, -5, "value out of range")                     \
    X(NOTFOUND, -6, "not found")                           \
    X(UNSUPPORTED, -7, "unsupported")                      \
    X(INTERNAL, -8, "internal error")

typedef enum {
#define RIG__ERR_ENUM(name, code, text) RIG_E##name = code,
    RIG_ERRNO_MAP(RIG__ERR_ENUM)
#undef RIG__ERR_ENUM
} rig_errcode;

/* Long enough for a path, a part, a channel and a pixel. */
#define RIG_ERRMSG_MAX 1024

typedef struct rig_error {
    int code;
    char msg[RIG_ERRMSG_MAX];
} rig_error;

const char *rig_strerror(int code);
/* Fills err (if non-NULL) and returns code. */
int rig_error_set(rig_error *err, int code, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));

/* ------------------------------------------------------------------ */
/* Limits (see MODEL.md and INTERFACES.md)                             */

/* Map sides: OpenEXR allows more, but 16384² floats is already 1 GiB per
 * channel; nothing a face rig needs. */
#define RIG_MAX_SIDE 16384
/* Basis names are [a-z0-9_]{1,31}. */
#define RIG_NAME_MAX 32
/* Subject names: [A-Za-z0-9_.-]{1,63}. */
#define RIG_SUBJECT_NAME_MAX 64
/* Bases per subject: far above the 8 standard states, small enough that a
 * state fits in a fixed array. */
#define RIG_MAX_BASES 64
#define RIG_GLOBAL_SCALE_MAX 4.0f
/* Physical ranges of MODEL.md: a map outside them is refused on load. */
#define RIG_HEMOGLOBIN_MAX 1.0f
#define RIG_MELANIN_MAX 1.0f
#define RIG_DEFAULT_EPSILON 1e-5f
#define RIG_DEFAULT_SCALE_MAX 8.0f
#define RIG_DEFAULT_BASIS_SIDE 256

/* True when name matches [a-z0-9_]{1,31}. */
int rig_basis_name_valid(const char *name);
/* True when name matches [A-Za-z0-9_.-]{1,63}. */
int rig_subject_name_valid(const char *name);

/* ------------------------------------------------------------------ */
/* Randomness: the project's one PRNG                                  */

/* splitmix64 (Steele, Lea, Flood 2014): one independent stream per (seed,
 * stream) pair, for synthetic subjects, references, benchmarks and tests.
 * Deterministic on every machine; not for secrets. */
typedef struct rig_rng {
    uint64_t s;
} rig_rng;

static inline uint64_t rig_rng_mix(uint64_t z)
{
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    return z ^ (z >> 31);
}
static inline rig_rng rig_rng_make(uint64_t seed, uint64_t stream)
{
    rig_rng r = { rig_rng_mix(seed ^ rig_rng_mix(stream + 0x9e3779b97f4a7c15ull)) };
    return r;
}
static inline uint64_t rig_rng_next(rig_rng *r)
{
    r->s += 0x9e3779b97f4a7c15ull;
    return rig_rng_mix(r->s);
}
/* Uniform in [0, 1) with 53 random bits. */
static inline double rig_rng_uniform(rig_rng *r) { return (double)(rig_rng_next(r) >> 11) * (1.0 / 9007199254740992.0); }
static inline double rig_rng_range(rig_rng *r, double lo, double hi) { return lo + (hi - lo) * rig_rng_uniform(r); }

/* ------------------------------------------------------------------ */
/* Worker pool                                                         */

typedef struct rig_pool rig_pool;

/* Runs fn(ctx, begin, end) over [0, n) in chunks of `grain`. */
typedef void (*rig_pool_fn)(void *ctx, int begin, int end);

/* nthreads 0 means one per CPU. */
int rig_pool_create(int nthreads, rig_pool **out, rig_error *err);
void rig_pool_destroy(rig_pool *pool);
int rig_pool_threads(const rig_pool *pool);
/* Blocks until every chunk ran. The calling thread runs chunks too, so a
 * NULL pool or a pool busy with other callers still makes progress. */
void rig_pool_run(rig_pool *pool, int n, int grain, rig_pool_fn fn, void *ctx);

/* Process-wide allocator tuning for programs (call once at start of main).
 * glibc hands every large block back to the kernel on free, so the tens of
 * megabytes of FFT and map buffers are page-faulted afresh on every call
 * (measured: 400k page faults, local statistics 3x slower). This serves
 * blocks up to 32 MiB from the heap and keeps up to 256 MiB of freed
 * memory there. */
void rig_tune_allocator(void);
/* Whether large buffers are advised for transparent huge pages: on unless
 * BLUSH_HUGE_PAGES=0 is in the environment; benchmarks switch it to show
 * both. Affects buffers allocated afterwards. */
void rig_set_huge_pages(int on);
int rig_huge_pages(void);

/* ------------------------------------------------------------------ */
/* Maps and OpenEXR files                                              */

/* A single-channel float map, row-major, row 0 at the top. Owns data. */
typedef struct rig_map {
    int width, height;
    float *data;
} rig_map;

int rig_map_alloc(rig_map *m, int width, int height, rig_error *err);
void rig_map_free(rig_map *m);
/* w*h*channels*bytes with overflow and RIG_MAX_SIDE checks. */
int rig_size_check(int width, int height, int channels, size_t elem, size_t *bytes);

/* Reads channels `names[0..n)` of a single-part scanline map file into
 * planar maps (allocated here; free with rig_map_free). A missing channel is
 * an error unless optional[i] is set (then out[i].data stays NULL). Values
 * are checked finite and within [lo[i], hi[i]] when lo/hi are given. */
typedef struct rig_channel_req {
    const char *name;
    int optional;
    float lo, hi; /* range check when lo < hi */
} rig_channel_req;
int rig_exr_read_channels(const char *path, const rig_channel_req *req, int n,
                          rig_map *out, rig_error *err);
/* Convenience: one channel, range-checked to [lo, hi]. */
int rig_map_read(const char *path, const char *channel, float lo, float hi,
                 rig_map *out, rig_error *err);

/* Writes a single-part scanline file with n planar FLOAT (or HALF when
 * half_out) channels, ZIP-compressed, via a temporary file renamed into place
 * so a failure never leaves a truncated file under `path`. */
typedef struct rig_exr_channel {
    const char *name;
    const float *data; /* width*height, planar */
} rig_exr_channel;
int rig_exr_write(const char *path, int width, int height,
                  const rig_exr_channel *ch, int n, int half_out, rig_error *err);
/* The same with header attributes (an OpenEXR reader such as Nuke shows
 * them as metadata): each an int or a string, named as the caller likes
 * ("blush:seq"); names must differ from the required attributes. */
enum { RIG_EXR_ATTR_INT = 1, RIG_EXR_ATTR_STRING = 2 };
typedef struct rig_exr_attr {
    const char *name;
    int type;         /* RIG_EXR_ATTR_* */
    int ival;
    const char *sval; /* NUL-terminated */
} rig_exr_attr;
int rig_exr_write_attrs(const char *path, int width, int height, const rig_exr_channel *ch, int n, int half_out,
                        const rig_exr_attr *attrs, int nattrs, rig_error *err);
/* The same, calling progress(progress_ctx, fraction) on the calling thread
 * after each chunk of scanlines is compressed and written (fraction 0..1):
 * ZIP compression of a large map takes seconds, and a command's progress
 * line should move meanwhile. */
int rig_exr_write_progress(const char *path, int width, int height, const rig_exr_channel *ch, int n,
                           int half_out, void (*progress)(void *ctx, double fraction), void *progress_ctx,
                           rig_error *err);
/* The same file in memory (for the server's OpenEXR encoding). *buf is
 * malloc'd; the caller frees it. */
int rig_exr_write_mem(int width, int height, const rig_exr_channel *ch, int n,
                      int half_out, uint8_t **buf, size_t *len, rig_error *err);

/* Writes a file atomically: data goes to a temporary in the same folder,
 * fsync'd, then renamed; a failure leaves the old file as it was. */
int rig_write_file_atomic(const char *path, const uint8_t *data, size_t len, rig_error *err);
/* Writes an 8-bit PNG (1 or 3 channels, interleaved). */
int rig_png_write(const char *path, int width, int height, int channels,
                  const uint8_t *pixels, rig_error *err);
/* Writes a map as an 8-bit greyscale PNG, lo..hi to 0..255 (clamped: a
 * preview, not data). */
int rig_png_write_map(const char *path, const float *map, int w, int h, float lo, float hi,
                      rig_error *err);
/* Encodes a PNG in memory; *buf is malloc'd. level 0-3 picks libpng's fast
 * compression (live streams), anything else its default. */
int rig_png_encode(int width, int height, int channels, const uint8_t *pixels,
                   int level, uint8_t **buf, size_t *len, rig_error *err);
/* sRGB transfer function of a linear value in [0,1] (clamped), to 8 bits. */
uint8_t rig_linear_to_srgb8(float v);
float rig_srgb8_to_linear(uint8_t v);

/* ---- hemoglobin colour and data folder (issue 14) ---- */
/* The one documented Chd -> colour mapping (docs/MODEL.md "Showing
 * hemoglobin"); client/web/colour.js is its twin. Default range: the
 * model's whole Chd range, so nothing a subject can reach clips. */
#define RIG_HEMO_COLOUR_LO 0.0
/* 0.08: real skin's blood (the measured-skin fits reach Chd 0.044, docs/
 * SKIN.md) with room for a flush and the lips, so a face's map uses the
 * ramp; the model goes to 0.32 (SKIN_CHD_MAX), which --preview-range shows.
 * test_skin checks the default covers the fits and stays in the model. */
#define RIG_HEMO_COLOUR_HI 0.08
/* Level 0..255 of chd in [lo, hi] (NaN and below lo: 0, above hi: 255). */
int rig_hemoglobin_level(double chd, double lo, double hi);
/* Colour of a level on the ramp (black, purple, red, pale yellow). */
void rig_hemoglobin_ramp(int level, uint8_t rgb[3]);
void rig_hemoglobin_colour(double chd, double lo, double hi, uint8_t rgb[3]);
/* "LO:HI" with LO < HI, both finite (the --preview-range option). */
int rig_hemoglobin_range_parse(const char *s, double *lo, double *hi);
/* Does a neutral map look like skin in UV layout? `blush unmix` gives a
 * colour skin cannot have (background, hair, clothes, a shaded photo) the
 * chromophores of the closest reachable one, which sits on the edge of the
 * skin table: hemoglobin 0 or near SKIN_CHD_MAX, melanin 0 or near
 * SKIN_CM_MAX. A captured albedo in UV layout has almost no such pixels
 * (the synthetic skin types 1-6: none), a photo pasted in most (a 256²
 * portrait: 78 %). *edge_share gets the share of pixels on an edge; the
 * result is 1 when it is over RIG_UNLIKE_SKIN_SHARE. melanin may be NULL
 * (hemoglobin only). For a warning, never a refusal. */
#define RIG_UNLIKE_SKIN_SHARE 0.10
int rig_neutral_unlike_skin(const float *hemoglobin, const float *melanin, size_t n, double *edge_share);
/* Interleaved RGB preview of a w×h map; with_bar adds a labelled colour
 * bar on the right, so the image is *out_w (> w) wide. *out is malloc'd. */
int rig_hemoglobin_preview(const float *map, int w, int h, double lo, double hi, int with_bar,
                           uint8_t **out, int *out_w, rig_error *err);
int rig_hemoglobin_preview_bar_width(int w, int h);
/* The preview with its colour bar, as an RGB PNG. */
int rig_hemoglobin_preview_png(const char *path, const float *map, int w, int h, double lo, double hi,
                               rig_error *err);
/* Folder of the data files (spectra/, face/, web/, emotion_map.csv):
 * $BLUSH_DATA_DIR when set, else <program folder>/../share/blush when it
 * holds spectra/ (an installed tree), else the source tree's data/. */
const char *rig_data_dir(void);

/* The camera of a rendered view (SUBSCRIBE's camera extension, `blush render
 * --yaw/--pitch/--distance`, rnd_view): yaw and pitch in degrees, distance in
 * metres from the head's centre, 0 = fit the heads. One definition of the
 * ranges for every program; rig_camera_check returns 0 or RIG_ERANGE with a
 * message naming the value and the ranges. */
#define RIG_CAMERA_YAW_MAX_DEG 360.0
#define RIG_CAMERA_PITCH_MAX_DEG 89.0
#define RIG_CAMERA_DISTANCE_MAX_M 100.0
int rig_camera_check(double yaw_deg, double pitch_deg, double distance_m, char *msg, size_t msglen);

/* ------------------------------------------------------------------ */
/* Local statistics (MODEL.md section 1)                               */

/* µ and σ over the disk of radius r clipped to the image, for every pixel.
 * The disk sums are FFT convolutions in double around the map's mean, the
 * pixel counts of the clipped disk exact; the transform size depends on the
 * map size only (for r up to max(W,H)/16), so the cost is flat in r. mu and
 * sigma may be NULL when not wanted. Thread-safe. */
int rig_local_stats(const float *map, int width, int height, int radius,
                    rig_pool *pool, float *mu, float *sigma, rig_error *err);
/* Frees the cached transform plan and buffers of the last map size (about
 * 95 MB at 2048²); the next call rebuilds them. */
void rig_local_stats_trim(void);
/* The default radius round(W/64), at least 1. */
int rig_default_radius(int width);

/* Area-average resampling with fractional coverage (downscale) — each output
 * texel is the mean of the input pixels it covers. */
int rig_resample_area(const float *src, int sw, int sh, float *dst, int dw, int dh);
/* Bilinear, texel-centre aligned, clamp-to-edge (GL_LINEAR semantics). */
int rig_resample_bilinear(const float *src, int sw, int sh, float *dst, int dw, int dh);
/* The project's one rule for a map at another size: a copy at the same size,
 * area-average where the map shrinks, bilinear where it grows (down on one
 * axis and up on the other: area first, then bilinear). Hemoglobin from
 * rig_eval_sized, melanin of served albedo and `blush subject` all use it,
 * so two products of one request line up texel for texel. */
int rig_resample(const float *src, int sw, int sh, float *dst, int dw, int dh);

/* ------------------------------------------------------------------ */
/* Subjects (MODEL.md section 2, INTERFACES.md subject files)          */

typedef struct rig_subject {
    char name[RIG_SUBJECT_NAME_MAX];
    int width, height;             /* W×H of the neutral */
    int basis_width, basis_height; /* Bw×Bh */
    float radius, epsilon, scale_max;
    float *neutral;                /* Hn, W*H */
    float *melanin;                /* Cm, W*H, or NULL */
    float *detail;                 /* H0 = Hn - µn, W*H */
    float *neutral_mean;           /* µn, W*H, or NULL (needed by relative transfer) */
    int nbases;
    char basis_names[RIG_MAX_BASES][RIG_NAME_MAX];
    float *dbias[RIG_MAX_BASES];   /* Bw*Bh each */
    float *dscale[RIG_MAX_BASES];  /* Bw*Bh each */
} rig_subject;

void rig_subject_free(rig_subject *s);
/* Index of a basis by name, or RIG_ENOTFOUND. */
int rig_subject_find_basis(const rig_subject *s, const char *name);

int rig_subject_read(const char *path, rig_subject **out, rig_error *err);
/* The same from bytes in memory; label names them in messages. */
int rig_subject_read_mem(const uint8_t *data, size_t len, const char *label, rig_subject **out,
                         rig_error *err);
/* Atomic: temporary file in the same folder, fsync, rename, fsync(dir). */
int rig_subject_write(const char *path, const rig_subject *s, rig_error *err);

typedef struct rig_target {
    const char *name;   /* basis name */
    const rig_map *map; /* Ti, same size as the neutral */
} rig_target;

typedef struct rig_build_params {
    int radius;                    /* 0: rig_default_radius(W) */
    int basis_width, basis_height; /* 0: min(256, side); -1: full */
    float epsilon;                 /* 0: RIG_DEFAULT_EPSILON */
    float scale_max;               /* 0: RIG_DEFAULT_SCALE_MAX */
    const char *name;              /* subject name; NULL: "subject" */
} rig_build_params;

int rig_subject_build(const rig_map *neutral, const rig_map *melanin,
                      const rig_target *targets, int ntargets,
                      const rig_build_params *params, rig_pool *pool,
                      rig_subject **out, rig_error *err);

/* Appearance transfer (MODEL.md section 4): A's basis onto character C's
 * neutral. relative scales Δb by µc/µn (needs A's µn, recomputed if absent). */
int rig_transfer(const rig_subject *src, const rig_map *neutral_c, int relative,
                 rig_pool *pool, rig_subject **out, rig_error *err);

/* ------------------------------------------------------------------ */
/* Rig states and evaluation (MODEL.md section 3)                      */

typedef struct rig_state {
    float global_scale; /* g, default 1 */
    int n;
    char names[RIG_MAX_BASES][RIG_NAME_MAX];
    float weights[RIG_MAX_BASES];
} rig_state;

void rig_state_init(rig_state *st);
/* Adds or replaces one weight; checks the name's syntax and the value. */
int rig_state_set(rig_state *st, const char *name, float weight, rig_error *err);
/* Parses "NAME=W" (rig_weight_parse) and adds it. */
int rig_state_parse_assignment(rig_state *st, const char *text, rig_error *err);

/* The one reading of weights as text (`blush eval/render --set`,
 * `blush-client set`, timeline numbers); in the `rig_text` library, which
 * needs nothing else of the rig.
 * rig_decimal_parse: n bytes of a plain decimal ([+-]digits[.digits]
 * [e[+-]digits]; no blanks, hex floats, inf or nan; at most
 * RIG_DECIMAL_MAX bytes). NULL on success, else why not ("is not a
 * number", "is out of range", ...), to follow the quoted text.
 * rig_weight_parse: "NAME=W" with NAME a basis name, W a decimal in
 * [0, 1], and NAME not among the `ngiven` names already in `given`
 * ("basis \"anger\" is given twice"). Fills name and weight. */
#define RIG_DECIMAL_MAX 64
const char *rig_decimal_parse(const char *s, size_t n, double *out);
int rig_weight_parse(const char *text, const char (*given)[RIG_NAME_MAX], int ngiven, char name[RIG_NAME_MAX],
                     float *weight, rig_error *err);

/* Checks a state against a subject (names exist, values finite, in range,
 * no duplicates) and produces one weight per subject basis, normalised when
 * the sum exceeds 1. */
typedef struct rig_resolved {
    float global_scale;
    int nactive;
    int index[RIG_MAX_BASES];  /* basis indices with non-zero weight */
    float weight[RIG_MAX_BASES];
} rig_resolved;
int rig_state_resolve(const rig_subject *s, const rig_state *st,
                      rig_resolved *out, rig_error *err);

/* H at the subject's W×H into out (W*H floats). */
int rig_eval(const rig_subject *s, const rig_state *st, rig_pool *pool,
             float *out, rig_error *err);
int rig_eval_resolved(const rig_subject *s, const rig_resolved *rs,
                      rig_pool *pool, float *out);
/* H at another size: evaluate, then area-average (down) or bilinear (up). */
int rig_eval_sized(const rig_subject *s, const rig_state *st, int width,
                   int height, rig_pool *pool, float *out, rig_error *err);


/* ------------------------------------------------------------------ */
/* The inverse: a state from an observed map (MODEL.md section 8)      */

/* The weights and global scale that best explain an observed hemoglobin
 * map under a subject's own basis. Without the clamp at 0 the model is
 * linear in a₀ = g and aᵢ = g·wᵢ:
 *     H = a₀·Hn + Σ aᵢ·(Δbᵢ↑ + H0·Δsᵢ↑)
 * so the fit is non-negative least squares over those nbases + 1
 * coefficients on the texels with observation weight > 0 (texels the model
 * clamps at 0 are dropped and the fit repeated). Then g = a₀, wᵢ = aᵢ/a₀,
 * and when Σ wᵢ > 1 the weights are divided by their sum, as SET_STATE
 * applies them (normalised is set). */
typedef struct rig_infer_result {
    rig_state state;              /* every basis by name, weights as applied; global scale */
    double product[RIG_MAX_BASES]; /* aᵢ = g·wᵢ per basis (before normalisation) */
    double scale;                 /* a₀ = g */
    int normalised;               /* Σ wᵢ was above 1 */
    int dominant;                 /* basis with the largest weight, -1 when all are 0 */
    size_t texels;                /* texels fitted */
    double rms, rel_rms;          /* residual, and over the observation's rms */
    double cond;                  /* condition number of the normalised normal matrix */
    int resampled;                /* the model was resampled to the map's size */
} rig_infer_result;
/* obs and weight (may be NULL: every texel, weight 1) are w×h; at another
 * size than the subject's the model is resampled to the map's (rig_resample,
 * as rig_eval_sized), so the fit runs at w×h. Non-finite observations are
 * refused naming the texel. */
int rig_infer(const rig_subject *s, const float *obs, const float *weight, int w, int h, rig_pool *pool,
              rig_infer_result *out, rig_error *err);
/* The same with a parsimony rule, for observations with noise (a map
 * captured from a photo): after the full fit, the fewest bases (taken by
 * their share of the fitted map, largest first; the neutral always in)
 * whose own non-negative fit leaves a residual sum of squares within
 * `parsimony` · Σ w·obs² of the full fit's is kept instead. On a
 * rendered frame bases that overlap (anger's and fear's flush, exercise's)
 * share the signal out between them; the full fit's spread is noise
 * fitted, and the smaller set names the state. 0: rig_infer. */
typedef struct rig_infer_opts {
    double parsimony;
} rig_infer_opts;
int rig_infer_ex(const rig_subject *s, const float *obs, const float *weight, int w, int h, rig_pool *pool,
                 const rig_infer_opts *o, rig_infer_result *out, rig_error *err);

#ifdef __cplusplus
}
#endif

#endif
