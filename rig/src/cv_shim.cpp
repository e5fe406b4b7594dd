// The only C++ in the project: extern "C" wrappers over OpenCV. The caller's
// memory is wrapped in cv::Mat without copying, and every exception becomes
// an error code, so no C++ exception ever crosses into C.
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include <cstdlib>
#include <cstring>
#include <mutex>
#include <vector>

#include "rig_internal.h"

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

extern "C" int rig_cv_filter2d_disk(const float *src, int w, int h, int radius, float *dst)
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

extern "C" int rig_cv_eval(const rig_subject *s, const rig_resolved *rs, float *out)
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

// Disk sums by FFT convolution: the only way found to make the cost of the
// exact disk independent of r (row-span running sums still cost O(r) per
// pixel). Inputs are double so the sums of (M - ref) and (M - ref)^2 keep
// their digits; zero padding of r on the far side makes the circular
// convolution linear, which is exactly the clipped disk of MODEL.md. The
// kernel's spectrum is computed once and shared read-only by the
// convolutions, which may run on different threads.
namespace {
// A CV_64F matrix over a huge-page buffer, freed with it.
struct big_mat {
    void *mem = nullptr;
    cv::Mat m;
    big_mat(int rows, int cols, int type)
    {
        size_t bytes = (size_t)rows * cols * CV_ELEM_SIZE(type);
        mem = rig__alloc_big(bytes);
        if (!mem) throw std::bad_alloc();
        m = cv::Mat(rows, cols, type, mem);
    }
    ~big_mat() { free(mem); }
    big_mat(const big_mat &) = delete;
    big_mat &operator=(const big_mat &) = delete;
};
} // namespace

struct rig__disk_fft {
    int w, h, r, P, Q;
    int refs = 1;
    void *mem = nullptr;
    cv::Mat KF;
    ~rig__disk_fft() { free(mem); }
};

// OpenCV's "optimal" sizes include powers of 3 and 5 that are slow here
// (measured fwd+inv at 2048 rows: 2160 88 ms, 2187 = 3^7 140 ms, 2304 98 ms,
// 2430 180 ms): keep to sizes with at most 3^3 and 5^2.
static int fast_dft_size(int n)
{
    for (int m = n > 1 ? n : 1;; m++) {
        int k = m, b = 0, c = 0;
        while (k % 2 == 0) k /= 2;
        while (k % 3 == 0) { k /= 3; b++; }
        while (k % 5 == 0) { k /= 5; c++; }
        if (k == 1 && b <= 3 && c <= 2) return m;
    }
}

extern "C" int rig__cv_disk_plan(int w, int h, int r, rig__disk_fft **out)
{
    *out = nullptr;
    return guarded([&] {
        rig__disk_fft *p = new rig__disk_fft;
        p->w = w;
        p->h = h;
        p->r = r;
        p->P = fast_dft_size(w + r);
        p->Q = fast_dft_size(h + r);
        cv::Mat K(p->Q, p->P, CV_64F, cv::Scalar(0));
        long long r2 = (long long)r * r;
        for (int dy = -r; dy <= r; dy++)
            for (int dx = -r; dx <= r; dx++)
                if ((long long)dx * dx + (long long)dy * dy <= r2)
                    K.at<double>((dy + p->Q) % p->Q, (dx + p->P) % p->P) = 1.0;
        try {
            p->mem = rig__alloc_big((size_t)p->P * p->Q * sizeof(double));
            if (!p->mem) throw std::bad_alloc();
            p->KF = cv::Mat(p->Q, p->P, CV_64F, p->mem);
            cv::dft(K, p->KF);
        } catch (...) {
            delete p;
            throw;
        }
        *out = p;
    });
}

// The kernel spectrum depends only on (w, h, r): building a subject asks for
// the same one for the neutral and every target, so the last plan is kept
// (one, to bound memory: ~40 MB at 2048^2) and shared by reference count.
namespace {
std::mutex plan_lock;
rig__disk_fft *cached_plan = nullptr;
} // namespace

extern "C" void rig__cv_disk_plan_release(rig__disk_fft *p)
{
    if (!p) return;
    std::lock_guard<std::mutex> g(plan_lock);
    if (--p->refs == 0) delete p;
}

extern "C" int rig__cv_disk_plan_get(int w, int h, int r, rig__disk_fft **out)
{
    *out = nullptr;
    {
        std::lock_guard<std::mutex> g(plan_lock);
        if (cached_plan && cached_plan->w == w && cached_plan->h == h && cached_plan->r == r) {
            cached_plan->refs++;
            *out = cached_plan;
            return 0;
        }
    }
    rig__disk_fft *p = nullptr;
    int rc = rig__cv_disk_plan(w, h, r, &p);
    if (rc < 0) return rc;
    std::lock_guard<std::mutex> g(plan_lock);
    p->refs = 2; // the caller's and the cache's
    if (cached_plan && --cached_plan->refs == 0) delete cached_plan;
    cached_plan = p;
    *out = p;
    return 0;
}


extern "C" int rig__cv_disk_conv(const rig__disk_fft *p, const double *src, double *dst)
{
    return guarded([&] {
        int w = p->w, h = p->h;
        // Preallocated outputs of the right size and type are reused by cv::dft.
        big_mat X(p->Q, p->P, CV_64F), XF(p->Q, p->P, CV_64F), Y(p->Q, p->P, CV_64F);
        X.m.setTo(cv::Scalar(0));
        for (int y = 0; y < h; y++) {
            double *row = X.m.ptr<double>(y);
            if (src)
                std::memcpy(row, src + (size_t)y * w, sizeof(double) * w);
            else
                for (int x = 0; x < w; x++) row[x] = 1.0;
        }
        cv::dft(X.m, XF.m, 0, h);
        cv::mulSpectrums(XF.m, p->KF, XF.m, 0);
        cv::dft(XF.m, Y.m, cv::DFT_INVERSE | cv::DFT_SCALE | cv::DFT_REAL_OUTPUT, h);
        for (int y = 0; y < h; y++) std::memcpy(dst + (size_t)y * w, Y.m.ptr<double>(y), sizeof(double) * w);
    });
}
