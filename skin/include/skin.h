/* skin.h — the spectral skin colour model (MODEL.md section 5): optical
 * parameter sets, the adding-doubling reflectance solver, colour under D65,
 * the albedo lookup table with its disk cache, its inverse (unmix, also for
 * photographs) and the fit to measured spectra. Depends on rig.h only;
 * errors are rig's codes and rig_error (one error space for the model).
 */
#ifndef BLUSH_SKIN_H
#define BLUSH_SKIN_H

#include <stddef.h>
#include <stdint.h>

#include "rig.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Spectral two-layer skin model (data/spectra/SKIN_MODEL.md in the repository), its
 * reflectance by an adding-doubling transport solver, colour under D65, the
 * albedo lookup table and its inverse. See docs/SKIN.md for the method
 * and measured accuracy.
 *
 * Usage
 *   skin_lut *lut = NULL;
 *   if (skin_lut_default(&lut, &err) < 0) die(err.msg);   // cached on disk
 *   float rgb[3];
 *   skin_lut_sample(lut, 0.1f, 0.05f, rgb);                // linear sRGB
 *   skin_lut_free(lut);
 *
 * Threads: everything here is reentrant; a built skin_lut is immutable. The
 * spectral tables are loaded once per process (first call, under a lock). */

/* Wavelength grid used for R(λ): 380-780 nm every 5 nm. */
#define SKIN_LAMBDA_MIN 380
#define SKIN_LAMBDA_STEP 5
#define SKIN_NLAMBDA 81
/* Parameter ranges (SKIN_MODEL.md section 5); anything outside is refused. */
#define SKIN_CM_MAX 0.5
#define SKIN_CHD_MAX 0.32
#define SKIN_CHE_MAX 0.1
/* The dj2006 set's βm and Che/Chd (MODEL.md section 5); the default set
 * has its own (skin_model). */
#define SKIN_BETAM_DEFAULT 0.61
#define SKIN_CHE_PER_CHD 0.25
/* Slab geometry and phase function, the same in solver and Monte Carlo:
 * epidermis 0.25 mm over a semi-infinite dermis, n = 1.4 under air, index
 * matched between layers, Henyey-Greenstein g = 0.9 with μs = μs'/(1-g). */
#define SKIN_EPI_MM 0.25
#define SKIN_INDEX 1.4
#define SKIN_G 0.9
/* Blood oxygenation γ of the dj2006 set (SKIN_MODEL.md note 3). */
#define SKIN_GAMMA 0.75
/* Fresnel reflectance of the air-skin surface at normal incidence,
 * ((n-1)/(n+1))², added when comparing with measurements that include the
 * specular reflection (NIST's sphere geometry). */
#define SKIN_FRESNEL0 0.027777777777777776
/* Default LUT side, chosen from the measured N-versus-error table. */
#define SKIN_LUT_DEFAULT_SIZE 96
#define SKIN_LUT_MAX_SIZE 1024

/* A named optical parameter set (docs/SKIN.md gives each value's source).
 * Reduced scattering of a layer is mie·(λ/500 nm)^-bmie + ray·(λ/500 nm)^-4
 * in mm^-1. "dj2006" is Donner & Jensen 2006 as SKIN_MODEL.md states it
 * (the Monte Carlo references and the literature use it); the default set
 * is SKIN_MODEL_DEFAULT, fitted to measured skin. */
typedef struct skin_model {
    const char *name;
    double betam;       /* default eumelanin share of the melanin */
    double che_per_chd; /* epidermal blood per dermal blood on the table */
    double gamma;       /* blood oxygen saturation */
    double epi_mie, epi_bmie, epi_ray;
    double derm_mie, derm_bmie, derm_ray;
    /* Bilirubin in each layer, µmol per litre of tissue (0: none; then the
     * set needs no bilirubin table and its cache key is as before). */
    double bili_epi_um, bili_derm_um;
} skin_model;
#define SKIN_MODEL_DEFAULT "blush2026"
/* Every set's name, for messages. */
#define SKIN_MODEL_NAMES "blush2026 (default), blush2026b or dj2006"
/* The set with that name, or NULL. */
const skin_model *skin_model_find(const char *name);
/* The default set (never NULL). */
const skin_model *skin_model_default(void);
/* Reduced scattering of both layers at lambda, mm^-1. */
void skin_model_musp(const skin_model *m, double lambda_nm, double *epi, double *derm);

typedef struct skin_params {
    double cm;    /* epidermal melanin volume fraction, 0-0.5 */
    double chd;   /* dermal blood volume fraction, 0-0.32 */
    double betam; /* eumelanin share of the melanin, 0-1 */
    double che;   /* epidermal blood volume fraction, 0-0.1 */
    const skin_model *model; /* optical set; NULL means the default */
} skin_params;

/* The table point of the default set: its βm and Che = che_per_chd·Chd. */
void skin_params_default(skin_params *p, double cm, double chd);
/* The same for a named set (m NULL: the default). */
void skin_params_model(skin_params *p, const skin_model *m, double cm, double chd);
/* 0, or RIG_ERANGE naming the parameter (NaN included). */
int skin_params_check(const skin_params *p, rig_error *err);

/* Chromophore spectra, mm^-1 (SKIN_MODEL.md section 1). */
double skin_mua_eumelanin(double lambda_nm);
double skin_mua_pheomelanin(double lambda_nm);
double skin_mua_baseline(double lambda_nm);
double skin_musp_epidermis(double lambda_nm);
/* Whole blood at γ from Prahl's table (linear on its 2 nm grid); needs the
 * data folder, hence the error. lambda 250-1000 nm. */
int skin_mua_blood(double lambda_nm, double *mua, rig_error *err);
/* Bilirubin at 1 µmol/L, mm^-1 (ln 10 · ε · 1e-6 / 10, ε the model's
 * Gaussian band in chloroform: 55 000 cm^-1/M at 451 nm, FWHM 4 400 cm^-1;
 * docs/SKIN.md). Computed, no file; the error is for the data folder the
 * other chromophores need. lambda 380-780 nm. */
int skin_mua_bilirubin(double lambda_nm, double *mua, rig_error *err);
/* The largest bilirubin a set may hold, µmol/L (20× normal serum). */
#define SKIN_BILI_MAX_UM 400.0

/* Optical properties of both layers at one wavelength, mm^-1. */
typedef struct skin_optics {
    double mua_epi, musp_epi, mua_derm, musp_derm;
} skin_optics;
int skin_optics_at(const skin_params *p, double lambda_nm, skin_optics *out,
                       rig_error *err);

/* Diffuse reflectance of the slab for a collimated normal beam, per unit
 * incident power, specular surface reflection excluded, by adding-doubling
 * (delta-M, 1 + 2·nhalf directions per hemisphere split at the critical
 * angle). nhalf 0 means the accurate default. Returns NaN for bad input. */
double skin_slab_reflectance(const skin_optics *o, int nhalf);
/* The paper's kind of solver, for comparison only (SKIN_MODEL.md section 7):
 * multipole epidermis over a dipole dermis, times (1 - Rspec). */
double skin_slab_reflectance_diffusion(const skin_optics *o);

/* Colour: XYZ under D65 normalised so a perfect white reflector has Y = 1. */
int skin_spectrum_to_xyz(const double *refl /* SKIN_NLAMBDA */, double xyz[3],
                             rig_error *err);
/* As above for a reflectance sampled at n wavelengths lambda[] (increasing,
 * within 380-780, covering it), interpolated linearly to 1 nm. */
int skin_sparse_spectrum_to_xyz(const double *lambda, const double *refl, int n,
                                    double xyz[3], rig_error *err);
/* XYZ of the perfect white reflector (Y = 1). */
int skin_white_xyz(double xyz[3], rig_error *err);
void skin_xyz_to_linear_srgb(const double xyz[3], double rgb[3]);
void skin_linear_srgb_to_xyz(const double rgb[3], double xyz[3]);
/* CIELAB against the model's D65 white (skin_white_xyz). */
void skin_xyz_to_lab(const double xyz[3], const double white[3], double lab[3]);
double skin_ciede2000(const double lab1[3], const double lab2[3]);
/* ΔE2000 between two linear sRGB colours (model white). */
double skin_delta_e_rgb(const float a[3], const float b[3]);

typedef struct skin_result {
    double lambda_nm[SKIN_NLAMBDA];
    double reflectance[SKIN_NLAMBDA];
    double xyz[3];
    double lab[3];
    double rgb_linear[3];
    uint8_t srgb8[3];
} skin_result;
/* The model at one point with the accurate solver. */
int skin_eval(const skin_params *p, skin_result *out, rig_error *err);

/* The albedo table: row v (Chd axis), column u (Cm axis), texel (col, row)
 * at u = (col + 0.5)/N, v = (row + 0.5)/N, Cm = 0.5·u³, Chd = 0.32·v³. */
typedef struct skin_lut {
    int size;
    float *rgb; /* size*size*3 linear RGB, row index v (Chd axis), column u (Cm axis) */
    const skin_model *model; /* the optical set it was built from */
} skin_lut;
/* Builds with the accurate solver, factored per wavelength; pool may be NULL. */
int skin_lut_build(int size, skin_lut **out, rig_error *err);
int skin_lut_build_pool(int size, rig_pool *pool, skin_lut **out, rig_error *err);
/* The same for a named optical set (NULL: the default). */
int skin_lut_build_model(const skin_model *m, int size, rig_pool *pool, skin_lut **out, rig_error *err);
int skin_lut_cached_model(const skin_model *m, int size, rig_pool *pool, skin_lut **out, int *from_cache,
                         rig_error *err);
int skin_lut_cache_path_model(const skin_model *m, int size, char *buf, size_t len, rig_error *err);
/* SKIN_LUT_DEFAULT_SIZE from the disk cache ($BLUSH_CACHE_DIR, else
 * $XDG_CACHE_HOME/blush, else $HOME/.cache/blush), built and stored when
 * missing, stale or corrupt. */
int skin_lut_default(skin_lut **out, rig_error *err);
/* Any size through the cache. *from_cache (may be NULL) says whether the
 * table came from disk. */
int skin_lut_cached(int size, rig_pool *pool, skin_lut **out, int *from_cache, rig_error *err);
/* The cache file's path for size; 0 or RIG_EINVAL when no folder is known. */
int skin_lut_cache_path(int size, char *buf, size_t len, rig_error *err);
void skin_lut_free(skin_lut *lut);
/* Bilinear, cube-root axes, texel centres (k+0.5)/N, clamped (GL_LINEAR,
 * CLAMP_TO_EDGE). NaN input gives NaN. */
void skin_lut_sample(const skin_lut *lut, float cm, float chd, float rgb[3]);
/* rgb[3i..3i+2] = skin_lut_sample(cm[i], chd[i]); values outside the table
 * clamp as a sampler does. RIG_EINVAL on a NULL argument or a NaN input. */
int skin_albedo_eval(const skin_lut *lut, const float *cm, const float *chd, size_t n, float *rgb);
/* Writes the table as an EXR map file (channels R, G, B, linear). */
int skin_lut_write_exr(const skin_lut *lut, const char *path, rig_error *err);
/* An sRGB preview of the table, scaled up, with labelled Cm and Chd axes. */
int skin_lut_write_png(const skin_lut *lut, const char *path, rig_error *err);

/* Colour to chromophores: per pixel the (Cm, Chd) whose bilinear table
 * albedo is nearest to rgb (linear sRGB) in CIEDE2000 (the residual it
 * reports); non-finite input is refused. A lookup and a few Newton steps
 * (docs/SKIN.md, "Unmixing"): about 1 µs of one core per pixel of skin
 * colour, a few µs off the table; the pixels are shared over pool (NULL:
 * the calling thread) in blocks of 1024. */
typedef struct skin_unmix_stats {
    size_t pixels;
    size_t out_of_gamut;   /* residual above SKIN_UNMIX_GAMUT_DE */
    double max_residual_de, mean_residual_de; /* ΔE2000, over all valid pixels */
} skin_unmix_stats;
/* A colour counts as reachable when its fit misses by at most this ΔE2000. */
#define SKIN_UNMIX_GAMUT_DE 1.0
int skin_unmix(const skin_lut *lut, const float *rgb /* 3n */, size_t n, rig_pool *pool,
              float *cm, float *chd, float *residual_de /* may be NULL */,
              skin_unmix_stats *stats, rig_error *err);
/* Fast spectral evaluation for fitting: per wavelength a table of the
 * solver's reflectance over both layers' absorption (the LUT's factoring),
 * covering every parameter in range (βm and Che included), interpolated
 * bicubically (within 0.02 ΔE2000 of the solver, SKIN.md). Immutable once
 * built; one table serves one optical set. */
typedef struct skin_table skin_table;
int skin_table_build(const skin_model *m, rig_pool *pool, skin_table **out, rig_error *err);
void skin_table_free(skin_table *t);
const skin_model *skin_table_model(const skin_table *t);
/* Diffuse reflectance on the 5 nm grid; p must pass skin_params_check
 * (its model is ignored: the table's is used). */
void skin_table_reflectance(const skin_table *t, const skin_params *p, double *refl);

/* Fitting the model to a measured reflectance spectrum. */
typedef enum skin_fit_metric { SKIN_FIT_DE2000 = 0, SKIN_FIT_RMS = 1 } skin_fit_metric;
typedef struct skin_fit_opts {
    skin_fit_metric metric;
    int fit_betam;   /* also fit βm (else the set's) */
    double specular; /* added to the model's R(λ) before comparing (0 or SKIN_FRESNEL0) */
} skin_fit_opts;
typedef struct skin_fit_result {
    skin_params p;
    double de2000;            /* CIEDE2000 of model against measurement (D65, 2°) */
    double rms;               /* spectral RMS over 380-780 nm at 5 nm */
    double lab_model[3], lab_measured[3];
} skin_fit_result;
/* lambda[] increasing and covering 380-780 nm; refl finite. */
int skin_fit(const skin_table *t, const double *lambda, const double *refl, int n,
                 const skin_fit_opts *o, skin_fit_result *out, rig_error *err);

/* Unmix for photographs (docs/SKIN.md, "Photographs"): photo = exposure ·
 * gain_c · shading · albedo_c. With calibrate set, gains (relative to
 * green) and exposure are fitted over skin-coloured pixels with a robust
 * loss, else the given ones are used (0 means 1). With shading set each
 * pixel also gets a shading scale (else 1). The input is box-blurred by
 * `blur` pixels first. mask is 1 on skin: fitted within mask_de (0:
 * SKIN_PHOTO_MASK_DE) ΔE2000, skin-coloured and not clipped; 0 elsewhere
 * (hair, eyes, background). All five out arrays hold w·h floats. */
#define SKIN_PHOTO_MASK_DE 3.0
typedef struct skin_unmix_photo_opts {
    int calibrate, shading, blur;
    double gains[3], exposure;
    double mask_de;
    /* Called on the calling thread with the fraction done (0..1), or NULL. */
    void (*progress)(void *ctx, double fraction);
    void *progress_ctx;
} skin_unmix_photo_opts;
typedef struct skin_unmix_photo_out {
    float *cm, *chd, *residual, *shading, *mask; /* caller's, w·h each */
    double gains[3], exposure;                    /* as applied */
    size_t skin_pixels, within;                   /* mask = 1; of those, residual <= SKIN_UNMIX_GAMUT_DE */
    size_t calibration_samples;
} skin_unmix_photo_out;
int skin_unmix_photo(const skin_lut *lut, const float *rgb, int w, int h, rig_pool *pool,
                    const skin_unmix_photo_opts *o, skin_unmix_photo_out *out, rig_error *err);

/* Reads a photograph as linear RGB: an EXR with R, G, B channels (linear),
 * an 8-bit PNG or a JPEG (.jpg/.jpeg, TurboJPEG; both sRGB-decoded).
 * *rgb is malloc'd, 3·w·h interleaved. */
int skin_read_rgb_image(const char *path, float **rgb, int *w, int *h, rig_error *err);
/* True when path ends in ext (lower case, with its dot), ignoring the
 * path's case: ".exr" matches "A.EXR". The test skin_read_rgb_image picks
 * its reader by; callers that treat an EXR differently ask the same. */
int skin_path_has_ext(const char *path, const char *ext);

#ifdef __cplusplus
}
#endif

#endif
