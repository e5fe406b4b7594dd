/* capture.h — `blush capture` and `blush infer` inside the tool: photos to
 * UV maps (cli_capture.c), the photo checks, landmark files and previews
 * (cli_capture_io.c). The geometry is face.h's, the unmix skin.h's, the
 * inverse rig.h's; dlib and OpenCV sit behind face_detect.h. */
#ifndef BLUSH_CAPTURE_H
#define BLUSH_CAPTURE_H

#include <stdint.h>

#include "face.h"
#include "face_detect.h"
#include "skin.h"

#define CAP_MAX_PHOTOS 16
#define CAP_DEFAULT_SIZE 256
/* Below this many pixels between the outer eye corners the landmarks are
 * too coarse for a texel-accurate projection. */
#define CAP_MIN_EYE_PX 20.0
/* The regions reported (docs/SYNTH.md's, on the UV layout). */
#define CAP_NREGIONS 5
extern const char *const cap_region_names[CAP_NREGIONS];

enum { CAP_UNMIX_AUTO = 0, CAP_UNMIX_LUMINANCE = 1, CAP_UNMIX_CHROMATICITY = 2 };
enum { CAP_BALANCE_LIBRARY = 0, CAP_BALANCE_GAMUT = 1 };
typedef struct cap_opts {
    int size;                 /* tile side; 0: CAP_DEFAULT_SIZE */
    const char *landmarks[CAP_MAX_PHOTOS]; /* per photo, or NULL: detect */
    const char *model;        /* dlib shape predictor; NULL: FD_DEFAULT_MODEL */
    int chart;                /* ColorChecker in the first photo sets the colour */
    int no_shading;           /* keep the photo's shading (comparison) */
    int unmix_mode;           /* CAP_UNMIX_*: see `blush capture --help` */
    int no_fill;              /* leave holes at 0 */
    int fixed_colour;         /* use gains and exposure below (video after frame 0) */
    double gains[3], exposure;
    const double *track_box;  /* first photo: landmarks in this box (fd_track), no detector (video) */
    int balance;              /* CAP_BALANCE_*: the library's white balance (default) or by gamut */
    int quiet;
} cap_opts;

typedef struct cap_photo {
    const char *path;
    int w, h;
    int detected;             /* 1: dlib found it; 0: landmarks from a file */
    double box[4];
    double lm[FACE_MESH_LANDMARKS][2];
    face_fit_result fit;
    char shape_name[FACE_FIT_MAX_SHAPES][FACE_MESH_NAME_MAX]; /* of fit.shape[] */
    double yaw, pitch, roll;
    double covered;           /* share of the face tile this photo saw */
    double t_read, t_detect, t_fit, t_project; /* seconds */
} cap_photo;

typedef struct cap_result {
    int size, nphotos;
    cap_photo photo[CAP_MAX_PHOTOS];
    float *hemoglobin, *melanin, *coverage, *residual; /* size² each */
    float *albedo;            /* size²·3, linear, the merged albedo (0 unseen) */
    uint8_t *chart;           /* size²: the face primitive's UV charts */
    double coverage_share;    /* measured skin texels / chart texels */
    double in_gamut;          /* of the skin texels, residual <= 1 ΔE2000 */
    double in_gamut_seen;     /* the same of every seen texel (hair, teeth included) */
    double skin_share;        /* of the seen texels, those the unmix's mask calls skin */
    double region_hb[CAP_NREGIONS], region_mel[CAP_NREGIONS];
    double gains[3], exposure;
    size_t mirrored;
    size_t outliers;          /* skin texels dropped as outliers (4 robust sd above the median) */
    size_t inconsistent;      /* skin texels dropped: brightness and chromaticity disagree */
    int chromaticity;         /* the unmix fitted chromaticity only */
    int balance_gamut;        /* gains and exposure from cap_balance, not the library's calibration */
    double t_balance, t_unmix, t_fill, t_total, t_model;
    float fit_weights[FACE_MESH_MAX_SHAPES]; /* the first photo's, full mesh vector */
} cap_result;

/* Photos (linear RGB after the file checks) to maps; the mesh is the
 * caller's. rgb8 frames for video go through cap_run_rgb. */
int cap_run(const cap_opts *o, const char *const *photos, int n, const face_mesh *m, const skin_lut *lut,
            cap_result *out, char *err, size_t elen);
/* One frame already in memory (8-bit sRGB, w×h×3), named label. */
int cap_run_rgb8(const cap_opts *o, const uint8_t *rgb8, int w, int h, const char *label, const face_mesh *m,
                 const skin_lut *lut, cap_result *out, char *err, size_t elen);
void cap_result_free(cap_result *r);

/* cli_capture_io.c */
/* Reads a photo as linear RGB with the checks capture needs: a clear error
 * naming the file for a truncated file, a 16-bit PNG, a CMYK JPEG, and an
 * image with no colour in it (grey or one colour). */
int cap_read_photo(const char *path, float **rgb, int *w, int *h, char *err, size_t elen);
/* The same checks for an image in memory (linear RGB). */
int cap_check_colour(const char *label, const float *rgb, int w, int h, char *err, size_t elen);
/* 68 landmarks from a file: 68 lines of "x y", or a JSON array of 68
 * [x, y] pairs (or 136 numbers). */
int cap_read_landmarks(const char *path, double lm[FACE_MESH_LANDMARKS][2], char *err, size_t elen);
/* The preview: the photo with the fitted mesh (wireframe), the detected
 * landmarks (green) and the fitted ones (red), beside the captured albedo
 * in UV (sRGB), written as one PNG. */
int cap_write_preview(const char *path, const float *rgb, int w, int h, const face_mesh *m,
                      const float *weights, const cap_photo *p, const cap_result *r, char *err, size_t elen);
/* The report as JSON (json-c string, malloc'd). */
char *cap_report_json(const cap_result *r);

#endif
