// extern "C" wrappers over OpenCV's contrib mcc module (chart detection and
// colour correction) for `blush unmix --chart`. Every exception becomes an
// error code and a message, so no C++ exception crosses into C.
#include <opencv2/core.hpp>
#include <opencv2/mcc.hpp>
#include <opencv2/mcc/ccm.hpp>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <new>

#include "cv_chart.h"
#include "cv_guard.hpp"

using blush_cv::guarded;

namespace {

double srgb_encode(double v)
{
    v = v < 0 ? 0 : v > 1 ? 1 : v;
    return v <= 0.0031308 ? 12.92 * v : 1.055 * std::pow(v, 1 / 2.4) - 0.055;
}

double srgb_decode(double v)
{
    return v <= 0.04045 ? v / 12.92 : std::pow((v + 0.055) / 1.055, 2.4);
}

// Fits the 3x3 matrix from linear patch colours (24x1 CV_64FC3) by CIEDE2000
// against the Macbeth reference; linearisation identity, as the input is
// already linear.
cv::ccm::ColorCorrectionModel fit_model(const cv::Mat &src)
{
    cv::ccm::ColorCorrectionModel m(src, cv::ccm::COLORCHECKER_Macbeth);
    m.setColorSpace(cv::ccm::COLOR_SPACE_sRGB);
    m.setCCM_TYPE(cv::ccm::CCM_3x3);
    m.setDistance(cv::ccm::DISTANCE_CIE2000);
    m.setLinear(cv::ccm::LINEARIZATION_IDENTITY);
    m.run();
    return m;
}

} // namespace

extern "C" int cv_chart_fit(const float *rgb, int w, int h, cv_chart *out, char *err, size_t elen)
{
    std::memset(out, 0, sizeof *out);
    if (err && elen) err[0] = 0;
    if (!rgb || w < 16 || h < 16) {
        std::snprintf(err, elen, "chart: image %dx%d is too small to hold a ColorChecker", w, h);
        return -1;
    }
    return guarded("chart", err, elen, [&]() -> int {
        // The detector works on 8-bit BGR, as a camera would store it.
        cv::Mat bgr(h, w, CV_8UC3);
        for (int y = 0; y < h; y++) {
            const float *s = rgb + (size_t)y * w * 3;
            unsigned char *d = bgr.ptr<unsigned char>(y);
            for (int x = 0; x < w; x++)
                for (int c = 0; c < 3; c++) {
                    float v = s[3 * x + c];
                    d[3 * x + 2 - c] = (unsigned char)std::lround(255.0 * srgb_encode(std::isfinite(v) ? v : 0));
                }
        }
        cv::Ptr<cv::mcc::CCheckerDetector> det = cv::mcc::CCheckerDetector::create();
        if (!det->process(bgr, cv::mcc::MCC24, 1)) {
            std::snprintf(err, elen, "chart: no ColorChecker 24 found in the %dx%d image", w, h);
            return CV_CHART_NOT_FOUND;
        }
        cv::Ptr<cv::mcc::CChecker> ck = det->getBestColorChecker();
        if (!ck) {
            std::snprintf(err, elen, "chart: no ColorChecker 24 found in the %dx%d image", w, h);
            return CV_CHART_NOT_FOUND;
        }
        // Per patch three rows (R, G, B); column 1 is the patch's mean of
        // the 8-bit values.
        cv::Mat st = ck->getChartsRGB();
        if (st.rows != 3 * CV_CHART_PATCHES || st.cols < 2) {
            std::snprintf(err, elen, "chart: detector returned %d patch rows, expected %d", st.rows / 3,
                          CV_CHART_PATCHES);
            return -1;
        }
        cv::Mat src(CV_CHART_PATCHES, 1, CV_64FC3);
        for (int i = 0; i < CV_CHART_PATCHES; i++)
            for (int c = 0; c < 3; c++) {
                double v = srgb_decode(st.at<double>(3 * i + c, 1) / 255.0);
                out->measured[i][c] = v;
                src.at<cv::Vec3d>(i, 0)[c] = v;
            }
        std::vector<cv::Point2f> box = ck->getBox();
        for (size_t k = 0; k < box.size() && k < 4; k++) {
            out->corners[2 * k] = box[k].x;
            out->corners[2 * k + 1] = box[k].y;
        }
        cv::ccm::ColorCorrectionModel m = fit_model(src);
        cv::Mat M = m.getCCM();
        if (M.rows != 3 || M.cols != 3) {
            std::snprintf(err, elen, "chart: correction matrix is %dx%d, expected 3x3", M.rows, M.cols);
            return -1;
        }
        M.convertTo(M, CV_64F);
        for (int r = 0; r < 3; r++)
            for (int c = 0; c < 3; c++) out->ccm[3 * r + c] = M.at<double>(r, c);
        double ref[CV_CHART_PATCHES][3];
        char e2[256];
        if (cv_chart_reference(ref, e2, sizeof e2) < 0) {
            std::snprintf(err, elen, "%s", e2);
            return -1;
        }
        cv::Mat mask = m.getMask();
        for (int i = 0; i < CV_CHART_PATCHES; i++) {
            for (int c = 0; c < 3; c++) {
                double v = 0;
                for (int k = 0; k < 3; k++) v += out->measured[i][k] * out->ccm[3 * k + c];
                out->corrected[i][c] = v;
                out->reference[i][c] = ref[i][c];
            }
            out->used[i] = mask.total() == CV_CHART_PATCHES ? mask.at<unsigned char>(i) != 0 : 1;
            out->nused += out->used[i];
        }
        return 0;
    });
}

extern "C" int cv_chart_reference(double ref[CV_CHART_PATCHES][3], char *err, size_t elen)
{
    if (err && elen) err[0] = 0;
    return guarded("chart reference", err, elen, [&]() -> int {
        // ccm exposes its reference only through a fitted model: fit any
        // well-conditioned unclipped input and read the destination back.
        cv::Mat src(CV_CHART_PATCHES, 1, CV_64FC3);
        for (int i = 0; i < CV_CHART_PATCHES; i++)
            for (int c = 0; c < 3; c++) src.at<cv::Vec3d>(i, 0)[c] = 0.1 + 0.8 * std::fmod(0.37 * (3 * i + c + 1), 1.0);
        cv::ccm::ColorCorrectionModel m = fit_model(src);
        cv::Mat d = m.get_dst_rgbl();
        if (d.total() != CV_CHART_PATCHES || d.channels() != 3) {
            std::snprintf(err, elen, "chart reference: %zu colours, expected %d", (size_t)d.total(), CV_CHART_PATCHES);
            return -1;
        }
        d = d.reshape(3, CV_CHART_PATCHES);
        d.convertTo(d, CV_64FC3);
        for (int i = 0; i < CV_CHART_PATCHES; i++)
            for (int c = 0; c < 3; c++) ref[i][c] = d.at<cv::Vec3d>(i, 0)[c];
        return 0;
    });
}
