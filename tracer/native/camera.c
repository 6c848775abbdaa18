/* Camera rays and sample offsets in C: tracer/camera.py's Camera.directions and
 * tracer/sampling.py's pixel_offsets and progressive_offsets, the same integer hashes and the
 * same IEEE operations in the same order (compiled with -ffp-contract=off), and the camera's
 * rays traced straight away (rf_trace_camera), so that a batch of eye rays never becomes numpy
 * arrays.
 */
#include <math.h>

#include "kernel.h"
#include "trace.h"

/* sampling.hash32: Chris Wellons' lowbias32 */
static inline uint32_t hash32(uint32_t x) {
    x ^= x >> 16;
    x *= 0x7FEB352Du;
    x ^= x >> 15;
    x *= 0x846CA68Bu;
    x ^= x >> 16;
    return x;
}

/* sampling.uniform: a float64 in [0, 1) from 24 hashed bits of (seed, row, col, sample, dim) */
static inline double uniform1(uint32_t seed, int64_t row, int64_t col, int64_t sample, int dim) {
    uint32_t h = hash32(seed ^ (uint32_t)dim);
    h = hash32(h ^ (uint32_t)row);
    h = hash32(h ^ (uint32_t)col);
    h = hash32(h ^ (uint32_t)sample);
    return (double)(h >> 8) * (1.0 / (1 << 24));
}

/* sampling.pixel_offsets for spp > 1 on an m × nn grid (m·nn = spp): sx, sy (npix, spp) */
void rf_pixel_offsets(uint32_t seed, int64_t spp, int64_t m, int64_t nn, int64_t npix,
                      const int64_t *rows, const int64_t *cols, double *sx, double *sy) {
    for (int64_t p = 0; p < npix; p++) {
        for (int64_t s = 0; s < spp; s++) {
            double jx = uniform1(seed, rows[p], cols[p], s, 0);
            double jy = uniform1(seed, rows[p], cols[p], s, 1);
            sx[p * spp + s] = ((double)(s % m) + jx) / (double)m;
            sy[p * spp + s] = ((double)(s / m) + jy) / (double)nn;
        }
    }
}

/* sampling.reverse_bits */
static inline uint32_t reverse_bits(uint32_t x) {
    x = ((x >> 1) & 0x55555555u) | ((x & 0x55555555u) << 1);
    x = ((x >> 2) & 0x33333333u) | ((x & 0x33333333u) << 2);
    x = ((x >> 4) & 0x0F0F0F0Fu) | ((x & 0x0F0F0F0Fu) << 4);
    x = ((x >> 8) & 0x00FF00FFu) | ((x & 0x00FF00FFu) << 8);
    return (x >> 16) | (x << 16);
}

/* sampling.owen_scramble */
static inline uint32_t owen_scramble(uint32_t x, uint32_t seed) {
    uint32_t v = reverse_bits(x);
    v ^= v * 0x3D20ADEAu;
    v += seed;
    v *= (seed >> 16) | 1u;
    v ^= v * 0x05526C56u;
    v ^= v * 0x53A22864u;
    return reverse_bits(v);
}

/* sampling.progressive_offsets: samples first .. first+count-1 of npix pixels, sx, sy
 * (npix, count): Owen-scrambled 2-D Sobol' points (the second dimension's direction numbers
 * v_0 = 2^31, v_j = v_{j-1} ^ (v_{j-1} >> 1)). */
void rf_progressive_offsets(uint32_t seed, int64_t first, int64_t count, int64_t npix,
                            const int64_t *rows, const int64_t *cols, double *sx, double *sy) {
    uint32_t sv[32];
    sv[0] = 1u << 31;
    for (int j = 1; j < 32; j++) sv[j] = sv[j - 1] ^ (sv[j - 1] >> 1);
    for (int64_t p = 0; p < npix; p++) {
        uint32_t r = (uint32_t)rows[p], c = (uint32_t)cols[p], h[2];
        for (int axis = 0; axis < 2; axis++) {
            uint32_t x = hash32(seed ^ 0x5B0B01D5u);
            x = hash32(x ^ (uint32_t)axis);
            x = hash32(x ^ r);
            h[axis] = hash32(x ^ c);
        }
        for (int64_t k = 0; k < count; k++) {
            uint32_t i = (uint32_t)(first + k), y = 0;
            for (int j = 0; j < 32; j++)
                if ((i >> j) & 1u) y ^= sv[j];
            uint32_t a = owen_scramble(reverse_bits(i), h[0]), b = owen_scramble(y, h[1]);
            sx[p * count + k] = (double)(a >> 8) * (1.0 / (1 << 24));
            sy[p * count + k] = (double)(b >> 8) * (1.0 / (1 << 24));
        }
    }
}

/* Camera.directions for sample s of pixel p (rows, cols repeated spp times: sample k of the
 * batch is pixel k / spp): the unit direction through (col + sx, row + sy). cam (16,): eye, u,
 * v, n (3 each), half_w, half_h, width, height. */
static inline void direction1(const double *cam, double row, double col, double sx, double sy,
                              double *d) {
    const double *u = cam + 3, *v = cam + 6, *n = cam + 9;
    double half_w = cam[12], half_h = cam[13], width = cam[14], height = cam[15];
    double a = -half_w + 2.0 * half_w * (col + sx) / width;
    double b = half_h - 2.0 * half_h * (row + sy) / height;
    for (int k = 0; k < 3; k++) d[k] = a * u[k] + b * v[k] - n[k];
    double length = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
    for (int k = 0; k < 3; k++) d[k] = d[k] / length;
}

/* rf_trace of the camera's rays for samples (sx, sy) (npix, spp) of pixels (rows, cols) (npix,):
 * out (npix · spp, 3), sample by sample of each pixel in turn. Returns 0, or -1 where memory
 * ran out. */
int64_t rf_trace_camera(const World *W, const Shading *S, const Trace *R, const double *cam,
                        int64_t npix, int64_t spp, const int64_t *rows, const int64_t *cols,
                        const double *sx, const double *sy, double min_weight, double *out,
                        int64_t *stats) {
    int64_t n = npix * spp;
    double *o, *d;
    Scratch *X = trace_take(W, n, &o, &d);
    if (!X) return -1;
    for (int64_t p = 0; p < npix; p++) {
        for (int64_t s = 0; s < spp; s++) {
            int64_t k = p * spp + s;
            for (int c = 0; c < 3; c++) o[3 * k + c] = cam[c];
            direction1(cam, (double)rows[p], (double)cols[p], sx[k], sy[k], d + 3 * k);
        }
    }
    return trace_run(W, S, R, X, n, min_weight, out, stats);
}
