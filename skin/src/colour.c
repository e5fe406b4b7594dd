/* Colour of a reflectance spectrum: CIE 1931 2° observer under D65 to XYZ
 * (perfect white Y = 1), linear sRGB, CIELAB and CIEDE2000. */
#include "skin_internal.h"

#include <math.h>
#include <string.h>

/* IEC 61966-2-1 (sRGB) matrices, Rec. 709 primaries, D65 white. */
static const double XYZ_TO_RGB[3][3] = {
    { 3.2404542, -1.5371385, -0.4985314 },
    { -0.9692660, 1.8760108, 0.0415560 },
    { 0.0556434, -0.2040259, 1.0572252 },
};
static const double RGB_TO_XYZ[3][3] = {
    { 0.4124564, 0.3575761, 0.1804375 },
    { 0.2126729, 0.7151522, 0.0721750 },
    { 0.0193339, 0.1191920, 0.9503041 },
};

void skin_xyz_to_linear_srgb(const double xyz[3], double rgb[3])
{
    for (int i = 0; i < 3; i++)
        rgb[i] = XYZ_TO_RGB[i][0] * xyz[0] + XYZ_TO_RGB[i][1] * xyz[1] + XYZ_TO_RGB[i][2] * xyz[2];
}

void skin_linear_srgb_to_xyz(const double rgb[3], double xyz[3])
{
    for (int i = 0; i < 3; i++)
        xyz[i] = RGB_TO_XYZ[i][0] * rgb[0] + RGB_TO_XYZ[i][1] * rgb[1] + RGB_TO_XYZ[i][2] * rgb[2];
}

void skin__xyz_from_5nm(const skin__data *d, const double *refl, double xyz[3])
{
    for (int j = 0; j < 3; j++) {
        double s = 0;
        for (int k = 0; k < SKIN_NLAMBDA; k++) s += d->w5nm[j][k] * refl[k];
        xyz[j] = s;
    }
}

int skin_spectrum_to_xyz(const double *refl, double xyz[3], rig_error *err)
{
    memset(xyz, 0, 3 * sizeof *xyz);
    const skin__data *d = skin__data_get(err);
    if (!d) return err ? err->code : RIG_EIO;
    for (int k = 0; k < SKIN_NLAMBDA; k++)
        if (!isfinite(refl[k]))
            return rig_error_set(err, RIG_EINVAL, "reflectance at %g nm is not finite", skin__lambda(k));
    skin__xyz_from_5nm(d, refl, xyz);
    return 0;
}

int skin_sparse_spectrum_to_xyz(const double *lambda, const double *refl, int n, double xyz[3],
                                    rig_error *err)
{
    memset(xyz, 0, 3 * sizeof *xyz);
    const skin__data *d = skin__data_get(err);
    if (!d) return err ? err->code : RIG_EIO;
    if (n < 2 || lambda[0] > 380 || lambda[n - 1] < 780)
        return rig_error_set(err, RIG_EINVAL, "sparse spectrum must cover 380-780 nm");
    for (int i = 0; i < n; i++)
        if (!isfinite(refl[i]) || (i && !(lambda[i] > lambda[i - 1])))
            return rig_error_set(err, RIG_EINVAL, "sparse spectrum: bad sample %d", i);
    int seg = 0;
    for (int i = 0; i <= 400; i++) {
        double l = 380 + i;
        while (seg < n - 2 && lambda[seg + 1] < l) seg++;
        double t = (l - lambda[seg]) / (lambda[seg + 1] - lambda[seg]);
        double r = refl[seg] + t * (refl[seg + 1] - refl[seg]);
        for (int j = 0; j < 3; j++) xyz[j] += r * d->w1nm[j][i];
    }
    return 0;
}

int skin_white_xyz(double xyz[3], rig_error *err)
{
    memset(xyz, 0, 3 * sizeof *xyz);
    const skin__data *d = skin__data_get(err);
    if (!d) return err ? err->code : RIG_EIO;
    memcpy(xyz, d->white, 3 * sizeof *xyz);
    return 0;
}

static double lab_f(double t)
{
    const double e = 216.0 / 24389.0, k = 24389.0 / 27.0;
    return t > e ? cbrt(t) : (k * t + 16) / 116;
}

void skin_xyz_to_lab(const double xyz[3], const double white[3], double lab[3])
{
    double fx = lab_f(xyz[0] / white[0]), fy = lab_f(xyz[1] / white[1]), fz = lab_f(xyz[2] / white[2]);
    lab[0] = 116 * fy - 16;
    lab[1] = 500 * (fx - fy);
    lab[2] = 200 * (fy - fz);
}

/* CIEDE2000 (Sharma, Wu and Dalal 2005, kL = kC = kH = 1). */
double skin_ciede2000(const double lab1[3], const double lab2[3])
{
    const double deg = M_PI / 180;
    double L1 = lab1[0], a1 = lab1[1], b1 = lab1[2], L2 = lab2[0], a2 = lab2[1], b2 = lab2[2];
    double C1 = hypot(a1, b1), C2 = hypot(a2, b2), Cb = (C1 + C2) / 2;
    double Cb7 = pow(Cb, 7), G = 0.5 * (1 - sqrt(Cb7 / (Cb7 + pow(25, 7))));
    double a1p = (1 + G) * a1, a2p = (1 + G) * a2;
    double C1p = hypot(a1p, b1), C2p = hypot(a2p, b2);
    double h1p = (a1p == 0 && b1 == 0) ? 0 : atan2(b1, a1p), h2p = (a2p == 0 && b2 == 0) ? 0 : atan2(b2, a2p);
    if (h1p < 0) h1p += 2 * M_PI;
    if (h2p < 0) h2p += 2 * M_PI;
    double dLp = L2 - L1, dCp = C2p - C1p, dhp;
    if (C1p * C2p == 0) dhp = 0;
    else {
        dhp = h2p - h1p;
        if (dhp > M_PI) dhp -= 2 * M_PI;
        else if (dhp < -M_PI) dhp += 2 * M_PI;
    }
    double dHp = 2 * sqrt(C1p * C2p) * sin(dhp / 2);
    double Lbp = (L1 + L2) / 2, Cbp = (C1p + C2p) / 2, hbp;
    if (C1p * C2p == 0) hbp = h1p + h2p;
    else if (fabs(h1p - h2p) <= M_PI) hbp = (h1p + h2p) / 2;
    else hbp = (h1p + h2p < 2 * M_PI) ? (h1p + h2p + 2 * M_PI) / 2 : (h1p + h2p - 2 * M_PI) / 2;
    double T = 1 - 0.17 * cos(hbp - 30 * deg) + 0.24 * cos(2 * hbp) + 0.32 * cos(3 * hbp + 6 * deg) -
               0.20 * cos(4 * hbp - 63 * deg);
    double dtheta = 30 * deg * exp(-pow((hbp / deg - 275) / 25, 2));
    double Cbp7 = pow(Cbp, 7), RC = 2 * sqrt(Cbp7 / (Cbp7 + pow(25, 7)));
    double SL = 1 + 0.015 * (Lbp - 50) * (Lbp - 50) / sqrt(20 + (Lbp - 50) * (Lbp - 50));
    double SC = 1 + 0.045 * Cbp, SH = 1 + 0.015 * Cbp * T, RT = -sin(2 * dtheta) * RC;
    double tl = dLp / SL, tc = dCp / SC, th = dHp / SH;
    return sqrt(tl * tl + tc * tc + th * th + RT * tc * th);
}

double skin_delta_e_rgb(const float a[3], const float b[3])
{
    double w[3], ra[3] = { a[0], a[1], a[2] }, rb[3] = { b[0], b[1], b[2] }, xa[3], xb[3], la[3], lb[3];
    if (skin_white_xyz(w, NULL) < 0) return NAN;
    skin_linear_srgb_to_xyz(ra, xa);
    skin_linear_srgb_to_xyz(rb, xb);
    skin_xyz_to_lab(xa, w, la);
    skin_xyz_to_lab(xb, w, lb);
    return skin_ciede2000(la, lb);
}

int skin_eval(const skin_params *p, skin_result *out, rig_error *err)
{
    memset(out, 0, sizeof *out);
    int rc = skin_params_check(p, err);
    if (rc < 0) return rc;
    const skin__data *d = skin__data_get(err);
    if (!d) return err ? err->code : RIG_EIO;
    if ((rc = skin__model_check(d, skin__model_of(p), err)) < 0) return rc;
    for (int k = 0; k < SKIN_NLAMBDA; k++) {
        skin_optics o;
        skin__optics_k(d, p, k, &o);
        out->lambda_nm[k] = skin__lambda(k);
        out->reflectance[k] = skin_slab_reflectance(&o, 0);
        if (!(out->reflectance[k] >= 0 && out->reflectance[k] <= 1)) {
            double bad = out->reflectance[k];
            memset(out, 0, sizeof *out);
            return rig_error_set(err, RIG_EINTERNAL, "skin solver: R(%g nm) = %g", skin__lambda(k), bad);
        }
    }
    skin__xyz_from_5nm(d, out->reflectance, out->xyz);
    skin_xyz_to_lab(out->xyz, d->white, out->lab);
    skin_xyz_to_linear_srgb(out->xyz, out->rgb_linear);
    for (int i = 0; i < 3; i++) out->srgb8[i] = rig_linear_to_srgb8((float)out->rgb_linear[i]);
    return 0;
}
