// cv_guard.hpp — internal to tools/blush: the one place where the OpenCV
// shims (cv_chart.cpp, cv_capture.cpp) turn an exception into an error code
// and a message, so that no C++ exception crosses into C. (face_detect.cpp
// has its own: dlib throws std::exception, with other wording.)
#ifndef BLUSH_CV_GUARD_HPP
#define BLUSH_CV_GUARD_HPP

#include <opencv2/core.hpp>

#include <cstddef>
#include <cstdio>
#include <new>

namespace blush_cv {

// Runs f() and returns what it returns; an exception gives -1 and
// "<what>: OpenCV: ...", "<what>: out of memory" or "<what>: unexpected
// exception" in err.
template <typename F> int guarded(const char *what, char *err, size_t elen, F &&f)
{
    try {
        return f();
    } catch (const cv::Exception &e) {
        std::snprintf(err, elen, "%s: OpenCV: %s", what, e.what());
    } catch (const std::bad_alloc &) {
        std::snprintf(err, elen, "%s: out of memory", what);
    } catch (...) {
        std::snprintf(err, elen, "%s: unexpected exception", what);
    }
    return -1;
}

} // namespace blush_cv

#endif
