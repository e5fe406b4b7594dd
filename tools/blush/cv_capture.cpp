// extern "C" wrappers over OpenCV's solvePnP and VideoCapture for `blush
// capture` and `blush infer` (face_detect.h). No exception crosses into C.
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <new>
#include <string>
#include <vector>

#include "face_detect.h"
#include "cv_guard.hpp"

using blush_cv::guarded;

struct cv_video {
    cv::VideoCapture cap;
    std::string path;
};

extern "C" int cv_solve_pnp(const double *obj, const double *img, int n, double f, double cx, double cy, double R[9],
                            double t[3], char *err, size_t elen)
{
    if (err && elen) err[0] = 0;
    if (n < 6) {
        std::snprintf(err, elen, "solvePnP: %d points, at least 6 needed", n);
        return -1;
    }
    return guarded("solvePnP", err, elen, [&]() -> int {
        std::vector<cv::Point3d> o(n);
        std::vector<cv::Point2d> p(n);
        for (int i = 0; i < n; i++) {
            o[i] = cv::Point3d(obj[3 * i], obj[3 * i + 1], obj[3 * i + 2]);
            p[i] = cv::Point2d(img[2 * i], img[2 * i + 1]);
        }
        cv::Mat K = (cv::Mat_<double>(3, 3) << f, 0, cx, 0, f, cy, 0, 0, 1);
        cv::Mat rv, tv;
        if (!cv::solvePnP(o, p, K, cv::Mat(), rv, tv, false, cv::SOLVEPNP_ITERATIVE)) {
            std::snprintf(err, elen, "solvePnP: no pose found");
            return -1;
        }
        cv::Mat Rm;
        cv::Rodrigues(rv, Rm);
        for (int i = 0; i < 9; i++) R[i] = Rm.at<double>(i / 3, i % 3);
        for (int i = 0; i < 3; i++) t[i] = tv.at<double>(i);
        return 0;
    });
}

extern "C" int cv_video_open(const char *path, cv_video **out, double *fps, char *err, size_t elen)
{
    if (err && elen) err[0] = 0;
    *out = nullptr;
    return guarded(path, err, elen, [&]() -> int {
        cv_video *v = new cv_video;
        v->path = path;
        if (!v->cap.open(path, cv::CAP_ANY)) {
            std::snprintf(err, elen,
                          "%s: OpenCV cannot open it as a video or an image sequence (frame_%%06d.png)", path);
            delete v;
            return -1;
        }
        double r = v->cap.get(cv::CAP_PROP_FPS);
        *fps = r > 0 && r < 1000 ? r : 0;
        *out = v;
        return 0;
    });
}

extern "C" int cv_video_read(cv_video *v, uint8_t **rgb, int *w, int *h, char *err, size_t elen)
{
    if (err && elen) err[0] = 0;
    *rgb = nullptr;
    return guarded(v->path.c_str(), err, elen, [&]() -> int {
        cv::Mat f;
        if (!v->cap.read(f) || f.empty()) return 0;
        if (f.depth() != CV_8U) {
            std::snprintf(err, elen, "%s: frame is not 8-bit", v->path.c_str());
            return -1;
        }
        cv::Mat c;
        if (f.channels() == 3) cv::cvtColor(f, c, cv::COLOR_BGR2RGB);
        else if (f.channels() == 4) cv::cvtColor(f, c, cv::COLOR_BGRA2RGB);
        else cv::cvtColor(f, c, cv::COLOR_GRAY2RGB);
        size_t bytes = (size_t)c.cols * c.rows * 3;
        uint8_t *p = (uint8_t *)std::malloc(bytes);
        if (!p) throw std::bad_alloc();
        for (int y = 0; y < c.rows; y++) std::memcpy(p + (size_t)y * c.cols * 3, c.ptr<uint8_t>(y), (size_t)c.cols * 3);
        *rgb = p;
        *w = c.cols;
        *h = c.rows;
        return 1;
    });
}

extern "C" void cv_video_close(cv_video *v) { delete v; }
