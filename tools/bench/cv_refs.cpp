// The only C++ in the project: extern "C" wrappers over OpenCV. The caller's
// memory is wrapped in cv::Mat without copying, and every exception becomes
// an error code, so no C++ exception ever crosses into C.
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include <cstdlib>
#include <cstring>

#include "cv_refs.h"

namespace {

template <typename F> int guarded(F &&f)
{
    try {
        f();
        return 0;
    } catch (const cv::Exception &) {
        return RIG_EINTERNAL;
    } catch (const std::bad_alloc &) {
        return RIG_ENOMEM;
    } catch (...) {
        return RIG_EINTERNAL;
    }
}

cv::Mat wrap(const float *p, int w, int h, int ch = 1)
{
    return cv::Mat(h, w, CV_MAKETYPE(CV_32F, ch), const_cast<float *>(p));
}

} // namespace

extern "C" int bench_cv_filter2d_disk(const float *src, int w, int h, int radius, float *dst)
{
    return guarded([&] {
        int k = 2 * radius + 1;
        cv::Mat kernel(k, k, CV_32F, cv::Scalar(0));
        double count = 0;
        for (int dy = -radius; dy <= radius; dy++)
            for (int dx = -radius; dx <= radius; dx++)
                if (dx * dx + dy * dy <= radius * radius) {
                    kernel.at<float>(dy + radius, dx + radius) = 1.0f;
                    count += 1;
                }
        kernel /= count;
        cv::Mat out = wrap(dst, w, h);
        cv::filter2D(wrap(src, w, h), out, CV_32F, kernel, cv::Point(-1, -1), 0, cv::BORDER_REFLECT);
    });
}

extern "C" int bench_cv_eval(const rig_subject *s, const rig_resolved *rs, float *out)
{
    return guarded([&] {
        int W = s->width, H = s->height, bw = s->basis_width, bh = s->basis_height;
        cv::Mat db(bh, bw, CV_32F, cv::Scalar(0)), ds(bh, bw, CV_32F, cv::Scalar(0));
        for (int k = 0; k < rs->nactive; k++) {
            int i = rs->index[k];
            cv::scaleAdd(wrap(s->dbias[i], bw, bh), rs->weight[k], db, db);
            cv::scaleAdd(wrap(s->dscale[i], bw, bh), rs->weight[k], ds, ds);
        }
        cv::Mat dbu, dsu;
        cv::resize(db, dbu, cv::Size(W, H), 0, 0, cv::INTER_LINEAR);
        cv::resize(ds, dsu, cv::Size(W, H), 0, 0, cv::INTER_LINEAR);
        cv::Mat h = wrap(out, W, H);
        cv::multiply(wrap(s->detail, W, H), dsu, h);
        cv::add(h, dbu, h);
        cv::add(h, wrap(s->neutral, W, H), h);
        cv::max(h, 0.0, h);
        if (rs->global_scale != 1.0f) h *= rs->global_scale;
    });
}
