#include "rigref.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

void ref_local_stats(const float *m, int w, int h, int r, double *mu, double *sigma)
{
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++) {
            double s = 0, n = 0;
            for (int dy = -r; dy <= r; dy++) {
                int yy = y + dy;
                if (yy < 0 || yy >= h) continue;
                for (int dx = -r; dx <= r; dx++) {
                    int xx = x + dx;
                    if (xx < 0 || xx >= w || (long long)dx * dx + (long long)dy * dy > (long long)r * r) continue;
                    s += m[(size_t)yy * w + xx];
                    n += 1;
                }
            }
            double mean = s / n, v = 0;
            for (int dy = -r; dy <= r; dy++) {
                int yy = y + dy;
                if (yy < 0 || yy >= h) continue;
                for (int dx = -r; dx <= r; dx++) {
                    int xx = x + dx;
                    if (xx < 0 || xx >= w || (long long)dx * dx + (long long)dy * dy > (long long)r * r) continue;
                    double d = m[(size_t)yy * w + xx] - mean;
                    v += d * d; /* two-pass: the honest reference */
                }
            }
            if (mu) mu[(size_t)y * w + x] = mean;
            if (sigma) sigma[(size_t)y * w + x] = sqrt(v / n);
        }
}

void ref_area(const double *src, int sw, int sh, double *dst, int dw, int dh)
{
    double sx = (double)sw / dw, sy = (double)sh / dh;
    for (int ky = 0; ky < dh; ky++)
        for (int kx = 0; kx < dw; kx++) {
            double a0 = kx * sx, a1 = (kx + 1) * sx, b0 = ky * sy, b1 = (ky + 1) * sy, s = 0, wsum = 0;
            for (int y = 0; y < sh; y++) {
                double oy = fmin(b1, y + 1.0) - fmax(b0, (double)y);
                if (oy <= 0) continue;
                for (int x = 0; x < sw; x++) {
                    double ox = fmin(a1, x + 1.0) - fmax(a0, (double)x);
                    if (ox <= 0) continue;
                    s += ox * oy * src[(size_t)y * sw + x];
                    wsum += ox * oy;
                }
            }
            dst[(size_t)ky * dw + kx] = s / wsum;
        }
}

double ref_bilinear(const float *tex, int bw, int bh, int W, int H, int x, int y)
{
    double u = (x + 0.5) * bw / W - 0.5, v = (y + 0.5) * bh / H - 0.5;
    if (u < 0) u = 0;
    if (v < 0) v = 0;
    if (u > bw - 1) u = bw - 1;
    if (v > bh - 1) v = bh - 1;
    int i0 = (int)floor(u), j0 = (int)floor(v);
    int i1 = i0 + 1 < bw ? i0 + 1 : i0, j1 = j0 + 1 < bh ? j0 + 1 : j0;
    double tu = u - i0, tv = v - j0;
    double a = tex[(size_t)j0 * bw + i0] * (1 - tu) + tex[(size_t)j0 * bw + i1] * tu;
    double b = tex[(size_t)j1 * bw + i0] * (1 - tu) + tex[(size_t)j1 * bw + i1] * tu;
    return a * (1 - tv) + b * tv;
}

void ref_basis(const float *hn, const float *t, int W, int H, int r, double eps, double smax, int bw,
               int bh, double *db, double *ds, double *h0)
{
    size_t n = (size_t)W * H;
    double *mun = malloc(n * 8), *sn = malloc(n * 8), *mut = malloc(n * 8), *st = malloc(n * 8);
    double *fb = malloc(n * 8), *fs = malloc(n * 8);
    ref_local_stats(hn, W, H, r, mun, sn);
    ref_local_stats(t, W, H, r, mut, st);
    for (size_t i = 0; i < n; i++) {
        fb[i] = mut[i] - mun[i];
        double sc = st[i] / fmax(sn[i], eps);
        sc = sc < 0 ? 0 : sc > smax ? smax : sc;
        fs[i] = sc - 1;
        if (h0) h0[i] = hn[i] - mun[i];
    }
    if (bw == W && bh == H) {
        memcpy(db, fb, n * 8);
        memcpy(ds, fs, n * 8);
    } else {
        ref_area(fb, W, H, db, bw, bh);
        ref_area(fs, W, H, ds, bw, bh);
    }
    free(mun); free(sn); free(mut); free(st); free(fb); free(fs);
}

void ref_eval(const rig_subject *s, const double *weights, double g, double *out)
{
    int W = s->width, H = s->height;
    for (int y = 0; y < H; y++)
        for (int x = 0; x < W; x++) {
            double b = 0, sc = 0;
            for (int i = 0; i < s->nbases; i++) {
                if (weights[i] == 0) continue;
                b += weights[i] * ref_bilinear(s->dbias[i], s->basis_width, s->basis_height, W, H, x, y);
                sc += weights[i] * ref_bilinear(s->dscale[i], s->basis_width, s->basis_height, W, H, x, y);
            }
            size_t k = (size_t)y * W + x;
            double h = s->neutral[k] + b + s->detail[k] * sc;
            out[k] = g * (h > 0 ? h : 0);
        }
}

void ref_fill_map(float *m, int w, int h, unsigned seed, float base, float amp)
{
    rig_rng r = rig_rng_make(seed, 7);
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++) {
            double noise = rig_rng_uniform(&r) - 0.5;
            double smooth = sin(x * 0.21 * (seed % 5 + 1)) * cos(y * 0.17 + seed);
            m[(size_t)y * w + x] = (float)(base + amp * (1.0 + 0.6 * smooth + 0.4 * noise));
        }
}
