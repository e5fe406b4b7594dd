// extern "C" wrappers over dlib's HOG face detector and 68-point shape
// predictor for `blush capture` (face_detect.h). No exception crosses into C.
#include <dlib/image_processing.h>
#include <dlib/image_processing/frontal_face_detector.h>
#include <dlib/image_transforms.h>

#include <algorithm>
#include <cstdio>
#include <cstring>
#include <cmath>
#include <mutex>
#include <new>
#include <string>
#include <vector>

#include "face_detect.h"

namespace {

std::mutex g_lock;
std::string g_path;
dlib::shape_predictor g_sp;
bool g_loaded = false;

template <typename F> int guarded(const char *what, char *err, size_t elen, F &&f)
{
    try {
        return f();
    } catch (const std::bad_alloc &) {
        std::snprintf(err, elen, "%s: out of memory", what);
    } catch (const std::exception &e) {
        std::snprintf(err, elen, "%s: dlib: %s", what, e.what());
    } catch (...) {
        std::snprintf(err, elen, "%s: unexpected exception", what);
    }
    return -1;
}

} // namespace

extern "C" int fd_load(const char *model_path, char *err, size_t elen)
{
    if (err && elen) err[0] = 0;
    const char *p = model_path ? model_path : FD_DEFAULT_MODEL;
    std::lock_guard<std::mutex> lk(g_lock);
    if (g_loaded && g_path == p) return 0;
    FILE *f = std::fopen(p, "rb");
    if (!f) {
        std::snprintf(err, elen,
                      "%s: cannot open the landmark model (install libdlib-data, or give --model FILE or "
                      "--landmarks FILE)",
                      p);
        return -1;
    }
    std::fclose(f);
    return guarded(p, err, elen, [&]() -> int {
        dlib::deserialize(p) >> g_sp;
        if (g_sp.num_parts() != FD_LANDMARKS) {
            std::snprintf(err, elen, "%s: the model places %lu landmarks, not %d", p, (unsigned long)g_sp.num_parts(),
                          FD_LANDMARKS);
            g_loaded = false;
            return -1;
        }
        g_path = p;
        g_loaded = true;
        return 0;
    });
}

extern "C" int fd_detect(const uint8_t *rgb, int w, int h, fd_face *faces, int max, char *err, size_t elen)
{
    if (err && elen) err[0] = 0;
    if (!rgb || w < 1 || h < 1 || max < 0) {
        std::snprintf(err, elen, "detect: bad arguments");
        return -1;
    }
    return guarded("detect", err, elen, [&]() -> int {
        std::lock_guard<std::mutex> lk(g_lock);
        if (!g_loaded) {
            std::snprintf(err, elen, "detect: no landmark model loaded");
            return -1;
        }
        dlib::array2d<dlib::rgb_pixel> img(h, w);
        for (int y = 0; y < h; y++)
            for (int x = 0; x < w; x++) {
                const uint8_t *p = rgb + 3 * ((size_t)y * w + x);
                img[y][x] = dlib::rgb_pixel(p[0], p[1], p[2]);
            }
        // The HOG detector's window is 80 px: upsample small photos so a
        // 40 px face still fits it (each doubling costs 4x the time).
        int ups = 0;
        while ((std::max(w, h) << ups) < 800 && ups < 2) ups++;
        dlib::array2d<dlib::rgb_pixel> big;
        dlib::array2d<dlib::rgb_pixel> *use = &img;
        if (ups) {
            big.set_size((long)h << ups, (long)w << ups);
            dlib::resize_image(img, big, dlib::interpolate_bilinear());
            use = &big;
        }
        static dlib::frontal_face_detector det = dlib::get_frontal_face_detector();
        std::vector<dlib::rect_detection> dets;
        det(*use, dets, 0.0);
        std::sort(dets.begin(), dets.end(), [](const dlib::rect_detection &a, const dlib::rect_detection &b) {
            return a.rect.area() > b.rect.area();
        });
        double s = 1.0 / (1 << ups);
        int n = (int)dets.size();
        for (int i = 0; i < n && i < max; i++) {
            const dlib::rectangle &r = dets[i].rect;
            dlib::rectangle rr((long)(r.left() * s), (long)(r.top() * s), (long)(r.right() * s),
                               (long)(r.bottom() * s));
            // The predictor on the original image: its landmarks are then
            // in the photo's own pixels.
            dlib::full_object_detection sh = g_sp(img, rr);
            fd_face &f = faces[i];
            f.box[0] = r.left() * s;
            f.box[1] = r.top() * s;
            f.box[2] = r.width() * s;
            f.box[3] = r.height() * s;
            f.score = dets[i].detection_confidence;
            for (int k = 0; k < FD_LANDMARKS; k++) {
                f.lm[k][0] = sh.part(k).x();
                f.lm[k][1] = sh.part(k).y();
            }
        }
        return n;
    });
}

extern "C" int fd_track(const uint8_t *rgb, int w, int h, const double box[4], fd_face *face, char *err, size_t elen)
{
    if (err && elen) err[0] = 0;
    if (!rgb || w < 1 || h < 1 || !box || !face || !(box[2] > 1) || !(box[3] > 1)) {
        std::snprintf(err, elen, "track: bad arguments");
        return -1;
    }
    return guarded("track", err, elen, [&]() -> int {
        std::lock_guard<std::mutex> lk(g_lock);
        if (!g_loaded) {
            std::snprintf(err, elen, "track: no landmark model loaded");
            return -1;
        }
        // Only the box and a margin of its size around it: the predictor
        // looks inside the box, and a 1024² frame's copy cost more than
        // the predictor itself.
        int x0 = std::max(0, (int)std::floor(box[0] - box[2])), y0 = std::max(0, (int)std::floor(box[1] - box[3]));
        int x1 = std::min(w, (int)std::ceil(box[0] + 2 * box[2])), y1 = std::min(h, (int)std::ceil(box[1] + 2 * box[3]));
        if (x1 - x0 < 2 || y1 - y0 < 2) {
            std::snprintf(err, elen, "track: the box lies off the %dx%d image", w, h);
            return -1;
        }
        dlib::array2d<dlib::rgb_pixel> img(y1 - y0, x1 - x0);
        for (int y = y0; y < y1; y++)
            for (int x = x0; x < x1; x++) {
                const uint8_t *p = rgb + 3 * ((size_t)y * w + x);
                img[y - y0][x - x0] = dlib::rgb_pixel(p[0], p[1], p[2]);
            }
        dlib::rectangle rr((long)(box[0] - x0), (long)(box[1] - y0), (long)(box[0] + box[2] - x0),
                           (long)(box[1] + box[3] - y0));
        dlib::full_object_detection sh = g_sp(img, rr);
        for (int i = 0; i < 4; i++) face->box[i] = box[i];
        face->score = 0;
        for (int k = 0; k < FD_LANDMARKS; k++) {
            face->lm[k][0] = sh.part(k).x() + x0;
            face->lm[k][1] = sh.part(k).y() + y0;
        }
        return 1;
    });
}
