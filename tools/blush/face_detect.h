#ifndef BLUSH_FACE_DETECT_H
#define BLUSH_FACE_DETECT_H
/* Faces and their 68 Multi-PIE landmarks through dlib (face_detect.cpp:
 * the HOG frontal-face detector and the shape predictor of Debian's
 * libdlib-data), and the camera start and video frames through OpenCV
 * (cv_capture.cpp: solvePnP, VideoCapture). C++ stays behind these extern
 * "C" functions; every exception becomes an error code and a message. */
#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define FD_LANDMARKS 68
#define FD_MAX_FACES 16
/* The model libdlib-data installs (trained on iBUG 300-W: non-commercial
 * terms, docs/CAPTURE.md). */
#define FD_DEFAULT_MODEL "/usr/share/dlib/shape_predictor_68_face_landmarks.dat"

typedef struct fd_face {
    double box[4];                  /* left, top, width, height, pixels */
    double score;                   /* the detector's confidence */
    double lm[FD_LANDMARKS][2];     /* x, y pixels */
} fd_face;

/* Loads the shape predictor once per process (0.5 s for the 95 MiB file);
 * later calls with the same path reuse it. 0 or -1 with err. */
int fd_load(const char *model_path, char *err, size_t elen);
/* Detects faces in an 8-bit RGB image (w×h×3), upsampling small images
 * so that faces down to 40 px are found, and places 68 landmarks on each.
 * Fills up to max faces (largest first) and returns how many were found
 * (may exceed max), or -1 with err. fd_load must have succeeded. */
int fd_detect(const uint8_t *rgb, int w, int h, fd_face *faces, int max, char *err, size_t elen);
/* The 68 landmarks in a given face box (left, top, width, height) without
 * the detector: a video frame after the previous frame's face, whose box
 * moved little (the detector's upsampled HOG scan is most of a frame's
 * time). 1, or -1 with err. */
int fd_track(const uint8_t *rgb, int w, int h, const double box[4], fd_face *face, char *err, size_t elen);

/* The camera start: OpenCV solvePnP (iterative) of the 3-D points obj
 * (n×3, metres) onto img (n×2, pixels) with focal f and the principal
 * point (cx, cy). R row-major (mesh to camera, OpenCV frame) and t out. */
int cv_solve_pnp(const double *obj, const double *img, int n, double f, double cx, double cy, double R[9],
                 double t[3], char *err, size_t elen);

/* Video frames: a file OpenCV's VideoCapture can read, or an image
 * sequence pattern such as frame_%06d.png. */
typedef struct cv_video cv_video;
int cv_video_open(const char *path, cv_video **out, double *fps, char *err, size_t elen);
/* The next frame as 8-bit RGB (*rgb malloc'd here, w×h×3; freed by the
 * caller). Returns 1 for a frame, 0 at the end, -1 with err. */
int cv_video_read(cv_video *v, uint8_t **rgb, int *w, int *h, char *err, size_t elen);
void cv_video_close(cv_video *v);

#ifdef __cplusplus
}
#endif
#endif
