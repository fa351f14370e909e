// Light-path inputs of the temporal denoisers (denoisers/light.py): the
// demodulated input of one filter chain from the optional emission, direct and
// indirect buffers, and the output as emission plus the remodulated chains.
// Same row-segment launch and sanitising as stages.cl's prepare (see there).
#include "rows.h"

// Sanitised radiance from raw bits: non-finite -> 0, clamped to [0, DB_RADIANCE_MAX].
#define SANE(u) DB_CLAMP(DB_BITS_FINITE_OR_ZERO(u), 0.0f, DB_RADIANCE_MAX)

// dst = max(a - (subtract ? b : 0), 0) / albedo term, 3 planes. a, b: interleaved
// host images (H, W, 3); albedo: the sanitised planar albedo of Temporal.load.
// subtract = 1 is Falcor's colour - emission (SVGFReproject.ps.slang).
__kernel void light_demodulate(const int W, const int H, const int seg, const float eps, const int subtract,
                               __global const uint* restrict a,
                               __global const uint* restrict b,
                               __global const float* restrict albedo,
                               __global float* restrict dst) {
    ROW_BEGIN
    ROW_LOOP {
        const int k = 3 * i;
        const uint ur = a[k], ug = a[k + 1], ub = a[k + 2];
        const uint vr = b[k], vg = b[k + 1], vb = b[k + 2];
        const float s = subtract ? 1.0f : 0.0f;
        float r = SANE(ur) - s * SANE(vr), g = SANE(ug) - s * SANE(vg), bl = SANE(ub) - s * SANE(vb);
        r = DB_MAX(r, 0.0f); g = DB_MAX(g, 0.0f); bl = DB_MAX(bl, 0.0f);
        float ar, ag, ab;
        LOAD3(albedo, i, n, ar, ag, ab);
        DB_DEMOD_TERMS(ar, ag, ab, eps, tr, tg, tb)
        STORE3(dst, i, n, r / tr, g / tg, bl / tb);
    }
}

// dst = emission + (c0 + c1) * albedo term, 3 planes; c0, c1: the filtered,
// demodulated chains (planar; c1 is read only when chains == 2); emission:
// the interleaved host image, sanitised (used only when add_emission).
__kernel void light_combine(const int W, const int H, const int seg, const float eps, const int chains,
                            const int add_emission,
                            __global const float* restrict c0,
                            __global const float* restrict c1,
                            __global const uint* restrict emission,
                            __global const float* restrict albedo,
                            __global float* restrict dst) {
    ROW_BEGIN
    ROW_LOOP {
        const int k = 3 * i;
        float ar, ag, ab, r, g, bl, r1, g1, b1;
        LOAD3(albedo, i, n, ar, ag, ab);
        LOAD3(c0, i, n, r, g, bl);
        LOAD3(c1, i, n, r1, g1, b1);
        const uint er = emission[k], eg = emission[k + 1], eb = emission[k + 2];
        const float two = chains == 2 ? 1.0f : 0.0f, e = add_emission ? 1.0f : 0.0f;
        DB_DEMOD_TERMS(ar, ag, ab, eps, tr, tg, tb)
        // Each chain remodulated on its own, as the paper sums remodulated direct and indirect.
        STORE3(dst, i, n, e * SANE(er) + (r * tr + two * (r1 * tr)),
               e * SANE(eg) + (g * tg + two * (g1 * tg)),
               e * SANE(eb) + (bl * tb + two * (b1 * tb)));
    }
}
