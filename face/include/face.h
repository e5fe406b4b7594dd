/* face.h — the face: the glTF mesh with its blend shapes (CPU blend as the
 * reference for the GPU), UV-space rasterisation, the optional eyes and
 * mouth, the emotion -> blend-shape table and ARKit face-tracking curves.
 * No GL: offline tools (blush synth) use it without EGL.
 *
 * Overview
 *   The face mesh (data/face/ict_face.gltf, the ICT Face Model Light skin
 *   with 55 expression blend shapes) is loaded into plain arrays by
 *   face_mesh_load; the renderer uploads them and blends on the GPU, while
 *   face_mesh_blend_cpu is the CPU reference its tests compare against.
 *   face_mesh_rasterize_uv maps every texel of a primitive's UV tile back to
 *   the 3-D surface, which lets offline tools lay out maps on the real face.
 *
 * Errors
 *   Functions return 0 (or a count) or a negative RIG_E* code and write a
 *   message naming the file, field or value into (err, errlen).
 *
 * Threads
 *   A loaded face_mesh is immutable: any number of threads may read, blend
 *   (into their own buffers) and rasterise from it at once.
 */
#ifndef BLUSH_FACE_H
#define BLUSH_FACE_H

#include <stddef.h>
#include <stdint.h>

#include "arkit.h"
#include "rig.h"

#ifdef __cplusplus
extern "C" {
#endif

/* ---- mesh: begin ---- */
/* The face mesh: two primitives, each with its own [0,1]² UV tile
 * (glTF convention: (0,0) is the top-left texel, row 0 of a map), and 55
 * blend shapes stored as sparse position deltas. Units are metres, +Y up,
 * +Z forward (where the face looks), +X the subject's left.
 *
 *   char err[512];
 *   face_mesh *m = NULL;
 *   if (face_mesh_load(face_mesh_default_path(), &m, err, sizeof err) < 0) die(err);
 *   int jaw = face_mesh_find_shape(m, "jawOpen");
 *   ...
 *   face_mesh_free(m);
 */

/* Primitive indices. */
enum { FACE_MESH_FACE = 0, FACE_MESH_HEAD_NECK = 1, FACE_MESH_PRIMS = 2 };

/* Limits the loader enforces before allocating anything from the file:
 * the ICT skin has 9547 + 2110 vertices and 55 shapes; these leave room for
 * a denser remesh while refusing absurd counts from a corrupt file. */
#define FACE_MESH_MAX_VERTICES (1u << 20)
#define FACE_MESH_MAX_TRIANGLES (1u << 21)
#define FACE_MESH_MAX_SHAPES 256
#define FACE_MESH_NAME_MAX 64
/* Multi-PIE 68-point landmarks, ICT order. */
#define FACE_MESH_LANDMARKS 68
/* ARKit's 52 names map to at most two ICT shapes each here; 4 leaves slack. */
#define FACE_MESH_ARKIT_MAX 64
#define FACE_MESH_ARKIT_SHAPES_MAX 4

/* One blend shape on one primitive: only the vertices that move. */
typedef struct face_mesh_sparse {
    uint32_t count;  /* vertices that move */
    uint32_t *index; /* count, strictly increasing vertex indices */
    float *delta;    /* count*3, metres, added to the base position */
    float max_abs;   /* largest |delta| (Euclidean) over the vertices */
} face_mesh_sparse;

typedef struct face_mesh_prim {
    char region[FACE_MESH_NAME_MAX]; /* "face" or "head_neck" */
    uint32_t nverts, ntris;
    float *positions;    /* nverts*3, the neutral (base) pose */
    float *normals;      /* nverts*3, unit, from the file */
    float *uvs;          /* nverts*2, glTF convention (v down) */
    uint32_t *indices;   /* ntris*3, CCW front-facing */
    uint32_t *ict_vertex; /* nverts: the ICT vertex each vertex came from; UV
                             seam duplicates share one, so it welds seams and
                             the face/head_neck boundary */
    face_mesh_sparse *shapes; /* nshapes, same order as face_mesh.shape_names */
} face_mesh_prim;

typedef struct face_mesh_arkit {
    char name[FACE_MESH_NAME_MAX]; /* e.g. "browInnerUp" */
    int nshapes;                  /* 0 for tongueOut: there is no tongue */
    int shape[FACE_MESH_ARKIT_SHAPES_MAX];
} face_mesh_arkit;

typedef struct face_mesh {
    face_mesh_prim prim[FACE_MESH_PRIMS];
    int nshapes;
    char (*shape_names)[FACE_MESH_NAME_MAX]; /* nshapes */
    uint32_t nict;                          /* 1 + largest ICT vertex index */
    /* ICT Multi-PIE 68 landmarks: vertex indices into the face primitive. */
    int nlandmarks;
    uint32_t landmarks[FACE_MESH_LANDMARKS];
    /* ICT's "narrow face area": face-primitive vertices [first, last]. */
    uint32_t narrow_face_first, narrow_face_last;
    int narkit;
    face_mesh_arkit arkit[FACE_MESH_ARKIT_MAX];
    float bbox_min[3], bbox_max[3]; /* of the base pose, both primitives */
} face_mesh;

/* Loads and validates the glTF (and its .bin buffers next to it): counts,
 * index ranges, finite values, names, landmarks. Returns 0 or a negative
 * RIG_E* code with a message naming the file and field in err. *out is
 * NULL on failure. */
int face_mesh_load(const char *gltf_path, face_mesh **out, char *err, size_t errlen);
void face_mesh_free(face_mesh *m);
/* Index of a shape by exact name, or RIG_ENOTFOUND. */
int face_mesh_find_shape(const face_mesh *m, const char *name);
/* <rig_data_dir()>/face/ict_face.gltf: $BLUSH_DATA_DIR, an installed
 * tree's share/blush, or the source tree. The string is valid until the next call from
 * the same thread. */
const char *face_mesh_default_path(void);

/* CPU reference of the blend: P = P_base + Σ_t w_t D_t over the shapes with
 * w_t != 0 (weights has nshapes entries, any finite value), then
 * area-weighted vertex normals recomputed on the surface welded by
 * ict_vertex across seams and primitives. pos[p] and nrm[p] hold
 * prim[p].nverts*3 floats each; nrm may be NULL (or nrm[p] NULL) to skip
 * normals. With every weight 0 the positions equal the base bit for bit. */
int face_mesh_blend_cpu(const face_mesh *m, const float *weights, int nweights,
                       float *const pos[FACE_MESH_PRIMS], float *const nrm[FACE_MESH_PRIMS],
                       char *err, size_t errlen);

/* Rasterises primitive `prim` into its UV tile at W×H: for every texel
 * whose centre ((x+0.5)/W, (y+0.5)/H) lies in a triangle, the base-pose
 * position (pos3, W*H*3), unit normal (normal3, W*H*3) interpolated
 * barycentrically, and mask = 1; other texels get mask 0 and zeros. Any
 * output may be NULL. Where UV triangles overlap, the later one wins.
 * Returns the number of covered texels, or a negative RIG_E* code. */
int face_mesh_rasterize_uv(const face_mesh *m, int prim, int W, int H, float *pos3,
                          float *normal3, uint8_t *mask);
/* ---- mesh: end ---- */

/* ---- parts (eyes and mouth): begin ---- */
/* The optional second file (data/face/ict_eyes_mouth.gltf): eyeballs, eye
 * and mouth sockets, gums, palate, tongue and teeth of the same face model,
 * with the same target names in the same order, so the skin's weight
 * vector drives both. Primitives are kept in file order; each one's kind
 * comes from its extras.region. The iris meshes lie inside the eyeballs
 * and only matter to a renderer with a see-through cornea. */
#define FACE_PARTS_MAX 16
typedef enum face_part_kind {
    FACE_PART_MOUTH_SOCKET = 1, FACE_PART_EYE_SOCKET, FACE_PART_GUMS, FACE_PART_PALATE,
    FACE_PART_TONGUE, FACE_PART_TEETH, FACE_PART_EYEBALL, FACE_PART_IRIS
} face_part_kind;
typedef struct face_part_eye {
    float centre[3];       /* metres: the pivot of the gaze */
    float gaze[3];         /* unit axis at rest */
    float iris_angle_deg;  /* half-angle of the iris edge seen from centre */
    float pupil_angle_deg;
} face_part_eye;
typedef struct face_parts {
    int nprims, nshapes;
    face_mesh_prim prim[FACE_PARTS_MAX]; /* region holds extras.region */
    face_part_kind kind[FACE_PARTS_MAX];
    face_part_eye eye[FACE_PARTS_MAX];   /* filled for FACE_PART_EYEBALL */
} face_parts;
/* Loads and validates the file; its target names must equal skin's. */
int face_parts_load(const char *gltf_path, const face_mesh *skin, face_parts **out, char *err, size_t errlen);
void face_parts_free(face_parts *p);
/* ict_eyes_mouth.gltf in the folder of skin_gltf (same thread rule as
 * face_mesh_default_path). */
const char *face_parts_path_beside(const char *skin_gltf);
/* ---- parts: end ---- */

/* ---- draw mesh: the mesh as a renderer draws it (draw_mesh.c) ---- */
/* Everything a GPU renderer needs of the skin and the parts, prepared on
 * the CPU without GL: blushd's renderer (rnd) uploads these arrays and
 * hands the same ones to the web viewer, so both draw the same attributes.
 * Per-vertex shading inputs come from the mesh alone: spatially varying
 * specular by face region, cavity occlusion, and the back of the head's
 * fill towards the face chart.
 *
 *   face_draw_mesh d;
 *   if (face_draw_mesh_build(mesh, parts, &d, err, sizeof err) < 0) die(err);
 *   upload(d.base, d.attr, ...);
 *   face_draw_mesh_free(&d);
 */

/* Specular region (after Weyrich et al. 2006's per-region Torrance-Sparrow
 * fits as d'Eon & Luebke 2007 use them): a Gaussian of `radius` metres
 * about centre c with Beckmann roughness m and intensity rho relative to
 * the physical Fresnel F0 = 0.028 (1 = plain skin). Representative values,
 * not measured for this mesh. */
#define FACE_SPEC_REGIONS_MAX 16
typedef struct face_spec_region {
    float c[3], radius, m, rho;
} face_spec_region;
/* The regions placed at the mesh's 68 landmarks (nose, forehead, cheeks,
 * lips, chin, lids: 8) into reg (FACE_SPEC_REGIONS_MAX entries); returns
 * their count, 0 when the mesh has fewer than 68 landmarks. */
int face_spec_regions(const face_mesh *m, face_spec_region *reg);
/* Roughness and intensity at point p: the regions blended by their
 * weights, with a rough, dull background (m 0.40, rho 0.6) at weight 0.25. */
void face_spec_at(const face_spec_region *reg, int nreg, const float p[3], float *m, float *rho);
/* Cavity occlusion of every skin vertex (face primitive, then head_neck:
 * prim[0].nverts + prim[1].nverts entries each): diffuse occlusion occ_d in
 * [0.6, 1] and specular occlusion occ_s in [0, 1] (1: open; lower in
 * nostrils, creases and near the open edges of the lids and lips, 0 on
 * such an edge). Returns 0 or RIG_ENOMEM. */
int face_skin_cavities(const face_mesh *m, float *occ_d, float *occ_s);
/* The back of the head's fill: each head_neck vertex's face-chart UV (uv,
 * prim[1].nverts*2: the nearest face vertex on the shared boundary) and a
 * weight w (prim[1].nverts) from 0 on the boundary to 1 at 5 cm from it,
 * where the renderer shows the state's mean. Returns 0 or RIG_ENOMEM. */
int face_head_fill(const face_mesh *m, float *uv, float *w);

/* Vertex codes (attr[4]): 0 head_neck skin, 1 face skin, 2 mouth socket,
 * 3 eye socket, 4 gums, 5 palate, 6 tongue, 7 teeth, 8 and 9 the two
 * eyeballs (irises are inside them and not drawn). */
#define FACE_DRAW_CODES 11
/* The parts' materials by code (linear base colour, Beckmann roughness,
 * specular scale relative to skin; after data/face/ict_eyes_mouth_materials.txt),
 * and the iris and pupil colours the eyeball shader paints. */
typedef struct face_draw_material {
    float rgb[3], m, rho;
} face_draw_material;
extern const face_draw_material face_draw_materials[FACE_DRAW_CODES];
extern const float face_draw_iris_rgb[3], face_draw_pupil_rgb[3];

/* Floats per vertex in face_draw_mesh.attr: uv (the skin's shading UV; the
 * head_neck's face-chart fill UV), roughness, specular scale, code, fill
 * weight, diffuse and specular occlusion. */
#define FACE_DRAW_ATTR 8
typedef struct face_draw_mesh {
    size_t nverts;     /* V: skin (face, head_neck) first, then the parts drawn */
    size_t ntris;      /* T */
    size_t nshapes;    /* S: the mesh's blend shapes, shared by the parts */
    size_t nadj;       /* entries of adj_tris, less the one spare */
    int nskin;         /* skin vertices: the first ones */
    int nidx;          /* T*3 */
    int nidx_skin;     /* indices of the skin alone: the first ones */
    float *base;       /* V*4: rest positions, w = 1 */
    float *attr;       /* V*FACE_DRAW_ATTR */
    float *deltas;     /* (S*V + 1)*4: dense, shape s vertex v at s*V + v */
    uint32_t *index;   /* T*3 */
    int32_t *adj_range; /* V*2: first entry and count in adj_tris of the welded vertex */
    int32_t *adj_tris;  /* (nadj + 1)*4: the triangles around each welded vertex */
    float eye_c[2][4]; /* eyeball centre; w: cos of the iris half-angle (zeros without eyes) */
    float eye_g[2][4]; /* gaze axis; w: cos of the pupil half-angle */
} face_draw_mesh;
/* Builds the arrays of mesh and parts (NULL: the skin alone). Vertices are
 * welded for normals by ICT vertex across the skin's seams and primitives,
 * the parts among themselves only. *out is zeroed on failure. */
int face_draw_mesh_build(const face_mesh *m, const face_parts *parts, face_draw_mesh *out, char *err, size_t errlen);
/* Frees the arrays (NULL is fine) and zeroes d. */
void face_draw_mesh_free(face_draw_mesh *d);
/* ---- draw mesh: end ---- */

/* ---- expressions: emotion states → blend-shape weights ---- */
/* Geometry and appearance on one rig (paper section 5): each emotion state
 * name maps to blend-shape weights, summed over the state's (normalised)
 * weights and clamped to [0, 1]. The built-in table starts from the FACS
 * recipes of assets/face/LAYOUT.md and is listed in docs/RENDER.md; a JSON
 * file of the same shape replaces it (rnd_options.expressions_path):
 *   { "anger": { "browDown_L": 0.9, ... }, "exercise": {}, ... }
 * States with no entry (exercise, alcohol, any other name) change no shape. */
#define FACE_EXPR_MAX_STATES 32
#define FACE_EXPR_MAX_TERMS 24
typedef struct face_expr_term {
    char shape[FACE_MESH_NAME_MAX];
    float weight;
} face_expr_term;
typedef struct face_expr_state {
    char name[RIG_NAME_MAX];
    int nterms;
    face_expr_term term[FACE_EXPR_MAX_TERMS];
} face_expr_state;
typedef struct face_expressions {
    int nstates;
    face_expr_state state[FACE_EXPR_MAX_STATES];
} face_expressions;

/* The built-in table (static, immutable). */
const face_expressions *face_expressions_default(void);
/* Loads a JSON table; errors name the file, state and shape. */
int face_expressions_load(const char *path, face_expressions *out, char *err, size_t errlen);
/* Blend-shape weights (nweights = mesh->nshapes) for a state: each state
 * weight is divided by Σ w when Σ w > 1 (as MODEL.md section 3 does for
 * hemoglobin), then Σ w_e · table[e][shape], clamped to [0, 1]. A shape the
 * mesh lacks is an error naming it. Returns the number of non-zero weights. */
int face_expressions_weights(const face_expressions *ex, const face_mesh *m, const rig_state *st,
                            float *weights, int nweights, char *err, size_t errlen);

/* The five heads of the paper's figure 1, left to right: a sad smile
 * (sadness 0.5 + happiness 0.5), anger (global scale 1.27), neutral, fear
 * (global scale 0.81), disgust. Names the subject lacks are left out of
 * the hemoglobin state (subject may be NULL to keep every name). */
void face_figure1_states(const rig_subject *s, rig_state out[5]);

/* ---- arkit: face-tracking curves → geometry (arkit.c) ---- */
/* The 61 curves of Live Link Face in its packet order: 0-51 ARKit
 * coefficients in [0, 1], 52-60 head and eye rotations in radians; their
 * names are arkit.h's arkit_curve_names, the table the wire codec uses
 * too. Curves take precedence over the emotion table for the geometry:
 * with curves, the expression blend shapes come from them alone. */
#define FACE_ARKIT_NCURVES ARKIT_NCURVES
#define FACE_ARKIT_SHAPE_CURVES ARKIT_SHAPE_CURVES
/* Index by exact name, or RIG_ENOTFOUND. */
int face_arkit_index(const char *name);
/* Blend-shape weights (nweights >= mesh->nshapes) from curves[0..51]
 * through the mesh's arkit52 map. Returns the number of non-zero weights,
 * or RIG_ERANGE naming a curve outside [0, 1]. */
int face_arkit_shape_weights(const face_mesh *m, const float *curves, float *weights, int nweights,
                            char *err, size_t errlen);
/* Head yaw, pitch, roll (radians) from curves[52..54]; RIG_ERANGE past ±pi. */
int face_arkit_head(const float *curves, float ypr[3], char *err, size_t errlen);
/* A Live Link Face take, read by the one take parser (take.h: the app's
 * CSV, Timecode,BlendShapeCount,<names>, SMPTE timecode HH:MM:SS:FF[.fff]
 * at `fps`): n frames of FACE_ARKIT_NCURVES curves (missing columns 0,
 * state_ columns dropped) and their times in seconds from the first row.
 * Returns n or a negative RIG_E* code, the message naming file, line and
 * field. */
typedef struct face_arkit_take {
    int n;
    float (*curves)[FACE_ARKIT_NCURVES];
    double *t;
} face_arkit_take;
int face_arkit_take_load(const char *path, double fps, face_arkit_take *out, char *err, size_t errlen);
void face_arkit_take_free(face_arkit_take *t);

/* The head's rotation about the neck as a column-major 4x4 matrix from
 * yaw, pitch, roll in radians (the renderer's model matrix for tracked heads). */
void face_arkit_head_matrix(const float ypr[3], float m[16]);


/* ---- capture: a photo onto the face's UV tile (capture.c) ---- */
/* The geometric half of `blush capture` (docs/CAPTURE.md), in C so that the
 * server can call it later: a pinhole camera fitted to 68 image landmarks
 * together with the blend-shape weights of an expression, the photo
 * projected into the face primitive's UV tile (visibility by a CPU z-buffer,
 * weight cos(view angle)), low-order spherical-harmonic shading divided out,
 * and holes filled from the mirrored side, then smoothly. Finding the
 * landmarks (dlib) and the solvePnP start (OpenCV) live in tools/. */

/* Mesh (metres) to camera: Xc = R·X + t, OpenCV's frame (x right, y down,
 * z away from the camera); pixel = (cx + f·Xc.x/Xc.z, cy + f·Xc.y/Xc.z),
 * pixel centres at integers, row 0 at the top. */
typedef struct face_camera {
    double R[9]; /* row-major rotation */
    double t[3];
    double f, cx, cy;
} face_camera;
/* Pixel position of p; returns its depth Xc.z (metres), <= 0 behind. */
double face_camera_project(const face_camera *c, const float p[3], double *x, double *y);
/* Head pose relative to a frontal camera, degrees: yaw > 0 when the camera
 * sits on the subject's left (as `blush render --yaw`), pitch > 0 when it
 * looks from above, roll about the view axis. */
void face_camera_pose_deg(const face_camera *c, double *yaw, double *pitch, double *roll);

/* Shapes the landmark fit solves for (jaw, brows, smile, lids, lips): a
 * fixed list of the ICT names; shapes the mesh lacks are skipped. */
#define FACE_FIT_MAX_SHAPES 32
typedef struct face_fit_opts {
    const face_camera *init; /* a start (e.g. OpenCV solvePnP), or NULL: weak perspective */
    double focal_prior;      /* px; 0: 2.5·max(w, h) */
    double lambda;           /* blend-shape weight regulariser, in squared eye-corner
                                distances per unit weight²; 0: 1e-3 */
    int no_shapes;           /* pose and focal only */
} face_fit_opts;
typedef struct face_fit_result {
    face_camera cam;
    double rms_px, max_px;   /* reprojection error over the 68 landmarks */
    int iterations;
    int nshapes;             /* shapes fitted */
    int shape[FACE_FIT_MAX_SHAPES];   /* their mesh indices */
    float weight[FACE_FIT_MAX_SHAPES]; /* their weights, [0, 1] */
    double fitted[FACE_MESH_LANDMARKS][2]; /* the model's landmarks projected */
} face_fit_result;
/* Fits pose, focal length and expression so that the mesh's 68 landmarks
 * project onto lm (pixels, Multi-PIE order) in a w×h image: Levenberg-
 * Marquardt on the reprojection error (jaw-line points at half weight: on
 * a turned head they slide along the silhouette) with the weights kept in
 * [0, 1] and pulled to 0 by lambda, the focal length weakly to its prior.
 * Errors name the landmark (non-finite, off the image) or the failure. */
int face_fit_landmarks(const face_mesh *m, const double lm[FACE_MESH_LANDMARKS][2], int w, int h,
                       const face_fit_opts *o, face_fit_result *out, char *err, size_t errlen);
/* The fitted weights as a full weight vector (nweights = m->nshapes). */
void face_fit_weights(const face_mesh *m, const face_fit_result *r, float *weights, int nweights);

/* One photo projected into the face tile at size×size. The caller owns and
 * frees the arrays (face_projection_free). */
typedef struct face_projection {
    int size;
    float *rgb;      /* size²·3 linear RGB, shading divided out where weight > 0 */
    float *weight;   /* size²: cos(view angle) where visible and not grazing, else 0 */
    float *shading;  /* size²: the SH shading that was divided out (0 where unseen) */
    uint8_t *chart;  /* size²: 1 on the face primitive's UV charts */
    double sh[9];    /* luminance SH coefficients (camera frame, real SH order 0-2) */
    size_t seen;     /* texels with weight > 0 */
    size_t chart_texels;
} face_projection;
typedef struct face_project_opts {
    double min_cos;  /* grazing cut-off; 0: 0.25 (75.5 degrees) */
    int no_shading;  /* keep the photo's shading (for comparison) */
    int sh_order;    /* 1 or 2; 0: 2 */
} face_project_opts;
/* Projects the photo rgb (linear, w×h×3) through the fitted camera and
 * blend-shape weights (m->nshapes, may be NULL: neutral) into the tile:
 * every chart texel's blended surface point is looked up in a z-buffer of
 * both primitives (hidden: weight 0), weighted by cos(view angle) and
 * dropped below min_cos, sampled bilinearly (from a box-filtered copy when
 * the face is larger in the photo than the tile). Then the shading: 9 (or
 * 4) SH coefficients of luminance against the camera-frame normals, fitted
 * robustly (lips, brows and highlights fall out as outliers), normalised
 * to median 1 over the seen texels, divided out. */
int face_project_photo(const face_mesh *m, const float *weights, const face_camera *cam, const float *rgb,
                       int w, int h, int size, const face_project_opts *o, face_projection *out, char *err,
                       size_t errlen);
void face_projection_free(face_projection *p);

/* Fills the texels of maps[0..nmaps) (size², planar) where coverage is 0:
 * first from the mirrored texel (the subject's other side: the tile is
 * left-right symmetric to a few texels, checked per texel against the mesh
 * within 6 mm) where that one is covered, then by a smooth membrane fill
 * from the covered neighbours (all texels, so the openings and corners
 * hold plausible values for a bilinear fetch). mirrored (size², may be
 * NULL) gets 1 where the mirror filled. Returns the count mirror-filled. */
int face_fill_holes(const face_mesh *m, int size, float *const *maps, int nmaps, const float *coverage,
                    uint8_t *mirrored, char *err, size_t errlen);

/* ---- deformation cue: blend shapes -> ARKit curves -> emotions (cues.c) ---- */
/* The mesh's blend-shape weights (m->nshapes) as the 52 ARKit coefficient
 * curves: each the mean of the shapes the arkit52 map gives it. */
void face_shapes_to_curves(const face_mesh *m, const float *w, float curves[FACE_ARKIT_NCURVES]);
/* The curve -> emotion table in the CSV of data/emotion_map.csv (rows
 * emotion,au,curve,weight; the table blushd's --emotion-map reads): an
 * emotion's weight is clamp(Σ weight·curve / Σ positive weights, 0, 1). */
#define FACE_EMOTION_MAX 16
typedef struct face_emotion_table {
    int n;
    char name[FACE_EMOTION_MAX][RIG_NAME_MAX];
    float curve_weight[FACE_EMOTION_MAX][FACE_ARKIT_SHAPE_CURVES];
    float positive[FACE_EMOTION_MAX];
} face_emotion_table;
/* The one reader of that CSV, for this table and for blushd's (which keeps
 * terms and action units): checks the header, the field count, the
 * emotion (a basis name), the curve (one of the FACE_ARKIT_SHAPE_CURVES)
 * and the weight (in [-1, 1]), then hands each row to `row`. A row
 * function returns 0, or a negative RIG_E* code with a message in msg,
 * which the reader prefixes with file:line. Errors name file and line; a
 * file without a row after its header is fine here (callers say). */
typedef int (*face_emotion_row_fn)(void *ctx, const char *emotion, const char *au, int curve, float weight,
                                   char *msg, size_t msglen);
int face_emotion_csv_read(const char *path, face_emotion_row_fn row, void *ctx, char *err, size_t errlen);
int face_emotion_table_load(const char *path, face_emotion_table *out, char *err, size_t errlen);
/* out[e] for each of the table's emotions, in table order. */
void face_emotion_eval(const face_emotion_table *t, const float curves[FACE_ARKIT_NCURVES], float *out);

#ifdef __cplusplus
}
#endif

#endif
