// Shared temporal stages (denoisers/stages.py) in two fused passes per frame:
// ingest (sanitise, demodulate, reproject, accumulate) and resolve (accumulate,
// remodulate, then the TAA input or the interleaved download), plus taa.
// Each pass reads its inputs once and writes only what later stages read: on
// CPUs these stages are bound by memory traffic (docs/PERFORMANCE.md).
// Planar float32 images, plain arithmetic and ?: (see common.h).
//
// Work-item (gx, y) handles pixels [gx*seg, min(gx*seg + seg, W)) of row y in
// a plain loop. On PoCL seg = W, one work-item per row: LLVM's loop
// vectoriser then runs on the x loop, where contiguous planes become vector
// loads and the data-dependent taps scalar loads into vector lanes (PoCL's
// work-group vectoriser left every kernel with taps scalar: 2-4x slower).
// seg = 1 gives one work-item per pixel (GPUs).
// In the loop body: no division (or other costly op) inside a ?: arm; clang
// makes it a branch, the merged stores lose their metadata and the
// vectoriser's run-time alias check then always picks the scalar loop.
// Loads behind ?: become masked loads: load first, then select.
#include "common.h"

#include "rows.h"

// Row r of a row-major 4x4 (m.s0123 is row 0) times (x, y, z, w).
#define ROW(m, r, x, y, z, w) ((m)[4 * (r)] * (x) + (m)[4 * (r) + 1] * (y) + (m)[4 * (r) + 2] * (z) + (m)[4 * (r) + 3] * (w))

// Sanitised radiance from raw bits: non-finite -> 0, clamped to [0, DB_RADIANCE_MAX].
#define SANE(u) DB_CLAMP(DB_BITS_FINITE_OR_ZERO(u), 0.0f, DB_RADIANCE_MAX)

// A G-buffer sample from raw input bits: any non-finite component, or depth <= 0, is a miss.
#define GBUF_BAD(unx, uny, unz, upx, upy, upz, ud) \
    (DB_BITS_NONFINITE(unx) | DB_BITS_NONFINITE(uny) | DB_BITS_NONFINITE(unz) | \
     DB_BITS_NONFINITE(upx) | DB_BITS_NONFINITE(upy) | DB_BITS_NONFINITE(upz) | \
     DB_BITS_NONFINITE(ud) | (as_float(ud) > 0.0f ? 0 : 1))
// Sanitised depth of input pixel j: the depth test's neighbours, whose planes other
// work-items may not have written yet, are read from the input.
#define INPUT_DEPTH(j) (GBUF_BAD(in_normal[3 * (j)], in_normal[3 * (j) + 1], in_normal[3 * (j) + 2], \
                                 in_position[3 * (j)], in_position[3 * (j) + 1], in_position[3 * (j) + 2], \
                                 in_depth[j]) ? 0.0f : as_float(in_depth[j]))

// The bilinear history taps (x0, y0) .. (x0 + 1, y0 + 1), weights w0..w3; rejected
// taps carry weight 0, and clamped indices keep every read in bounds.
#define HISTORY_TAPS(x0, y0) \
    const int xa_ = DB_CLAMP(x0, 0, W - 1), xb_ = DB_CLAMP((x0) + 1, 0, W - 1); \
    const int ya_ = DB_CLAMP(y0, 0, H - 1) * W, yb_ = DB_CLAMP((y0) + 1, 0, H - 1) * W; \
    const int j0 = ya_ + xa_, j1 = ya_ + xb_, j2 = yb_ + xa_, j3 = yb_ + xb_;
#define BILERP(p, o) (w0 * (p)[(o) + j0] + w1 * (p)[(o) + j1] + w2 * (p)[(o) + j2] + w3 * (p)[(o) + j3])
// out = (1-a) * history + a * (vr, vg, vb), a = max(1/(n+1), alpha_min), n the rounded
// bilinearly sampled history length (0 when rejected -> a = 1); out_len = n + 1.
#define ACCUMULATE3(prev, prev_len, out, out_len, ok, vr, vg, vb) { \
        const float len_ = DB_HISTORY_LENGTH(BILERP(prev_len, 0), ok); \
        DB_HISTORY_ALPHA(a_, len_, alpha_min) \
        STORE3(out, i, n, (1.0f - a_) * BILERP(prev, 0) + a_ * (vr), (1.0f - a_) * BILERP(prev, n) + a_ * (vg), \
               (1.0f - a_) * BILERP(prev, 2 * n) + a_ * (vb)); \
        (out_len)[i] = len_ + 1.0f; }

#ifndef REPROJECT
#define REPROJECT 1
#endif
#ifndef DEPTH_TEST
#define DEPTH_TEST 0
#endif
#ifndef LIGHT
#define LIGHT 0
#endif
#ifndef ACCUMULATE
#define ACCUMULATE 0
#endif
#ifndef STORE_COLOR
#define STORE_COLOR 0
#endif
#ifndef STORE_CHAINS
#define STORE_CHAINS 1
#endif
#if (ACCUMULATE || DEPTH_TEST) && !REPROJECT
#error "ACCUMULATE and DEPTH_TEST need REPROJECT"
#endif

// Pass 1, once per frame over the interleaved host frame (H, W, 3): sanitise,
// demodulate, reproject into the previous frame and (ACCUMULATE) blend each
// chain's demodulated input into its history, so that no intermediate plane is
// written and read back.
//
// Sanitising: colour and albedo non-finite -> 0, negative -> 0, radiance above
// DB_RADIANCE_MAX clamped (so demodulation cannot overflow); a G-buffer sample
// with any non-finite component, or depth <= 0, becomes a miss (depth, normal,
// position 0) so that reprojection treats it as one.
//
// Chains (LIGHT, denoisers/light.py), each divided by the albedo term: 0 the
// colour; 1 colour - emission (in_a), clamped at 0 (Falcor's SVGFReproject);
// 2 direct (in_a) and indirect (in_b), two chains; 3 colour - indirect (in_b), clamped
// at 0, and indirect: two chains with the emission filtered in the first.
//
// Reprojection with BMFR's tap tests (Koskela et al. 2019,
// accumulate_noisy_data): squared world-position and squared normal distance
// against limits, per bilinear tap; accepted weights renormalised. A hit's
// world position is projected with the previous world_to_clip; a miss uses the
// direction of its sample ray (a point at infinity) so that only camera
// rotation moves it; misses are never accepted (no G-buffer to test).
// u = px_prev - 0.5 - grid: the top-left tap is floor(u).
// mats: prev world_to_clip (16), current clip_to_world (16), camera xyz, jitter xy, grid xy.
//
// Defines: REPROJECT, DEPTH_TEST, LIGHT, ACCUMULATE, STORE_COLOR, STORE_CHAINS.
__kernel void ingest(const int W, const int H, const int seg, const float eps,
                     __global const uint* restrict in_color,
                     __global const uint* restrict in_albedo,
                     __global const uint* restrict in_normal,
                     __global const uint* restrict in_position,
                     __global const uint* restrict in_depth,
                     __global const uint* restrict in_a,
                     __global const uint* restrict in_b,
                     __global float* restrict color,
                     __global float* restrict albedo,
                     __global float* restrict normal,
                     __global float* restrict position,
                     __global float* restrict depth,
                     __global float* restrict chain0,
                     __global float* restrict chain1,
                     const int has_prev, const int sky,
                     __constant const float* restrict mats,
                     const float pos_limit, const float normal_limit,
                     const float depth_limit, const float depth_eps, const float min_weight,
                     __global const float* restrict prev_position,
                     __global const float* restrict prev_normal,
                     __global const float* restrict prev_depth,
                     __global int* restrict tap_x0,
                     __global int* restrict tap_y0,
                     __global float* restrict tap_w,
                     __global float* restrict accepted,
                     __global float* restrict prev_x,
                     __global float* restrict prev_y,
                     const float alpha_min,
                     __global const float* restrict hist0_prev,
                     __global const float* restrict hist0_prev_len,
                     __global float* restrict hist0_out,
                     __global float* restrict hist0_out_len,
                     __global const float* restrict hist1_prev,
                     __global const float* restrict hist1_prev_len,
                     __global float* restrict hist1_out,
                     __global float* restrict hist1_out_len) {
    ROW_BEGIN
#if REPROJECT
    // Matrices in registers: __constant reads inside the loop are reloaded per pixel.
    float pm[16], im[16];
#pragma unroll
    for (int k = 0; k < 16; ++k) { pm[k] = mats[MATS_PREV + k]; im[k] = mats[MATS_INV + k]; }
    const float camx = mats[MATS_CAM], camy = mats[MATS_CAM + 1], camz = mats[MATS_CAM + 2];
    const float jx = mats[MATS_JIT], jy = mats[MATS_JIT + 1];
    const float fW = (float)W, fH = (float)H;
    // Direction of this row's sample rays (for misses): linear in sx.
    const float sy = 1.0f - ((float)y + 0.5f + jy) / fH * 2.0f;
#endif
#if DEPTH_TEST
    const int up = y > 0 ? -W : 0, down = y < H - 1 ? W : 0;
#endif
    ROW_LOOP {
        const int k = 3 * i;
        // Raw bits in: exponent tests survive -cl-fast-relaxed-math.
        const uint ucr = in_color[k], ucg = in_color[k + 1], ucb = in_color[k + 2];
        const uint uar = in_albedo[k], uag = in_albedo[k + 1], uab = in_albedo[k + 2];
        const uint unx = in_normal[k], uny = in_normal[k + 1], unz = in_normal[k + 2];
        const uint upx = in_position[k], upy = in_position[k + 1], upz = in_position[k + 2];
        const uint ud = in_depth[i];
        const float cr = SANE(ucr), cg = SANE(ucg), cb = SANE(ucb);
        float ar = DB_BITS_FINITE_OR_ZERO(uar), ag = DB_BITS_FINITE_OR_ZERO(uag), ab = DB_BITS_FINITE_OR_ZERO(uab);
        ar = DB_MAX(ar, 0.0f); ag = DB_MAX(ag, 0.0f); ab = DB_MAX(ab, 0.0f);
        const int bad = GBUF_BAD(unx, uny, unz, upx, upy, upz, ud);
        // Selects, not products: NaN * 0 is NaN.
        const float n0 = bad ? 0.0f : as_float(unx), n1 = bad ? 0.0f : as_float(uny), n2 = bad ? 0.0f : as_float(unz);
        const float p0 = bad ? 0.0f : as_float(upx), p1 = bad ? 0.0f : as_float(upy), p2 = bad ? 0.0f : as_float(upz);
        const float d = bad ? 0.0f : as_float(ud);
#if STORE_COLOR
        STORE3(color, i, n, cr, cg, cb);
#endif
        STORE3(albedo, i, n, ar, ag, ab);
        STORE3(normal, i, n, n0, n1, n2);
        STORE3(position, i, n, p0, p1, p2);
        depth[i] = d;
        DB_DEMOD_TERMS(ar, ag, ab, eps, tr, tg, tb)
#if LIGHT == 1
        const float lr = DB_MAX(cr - SANE(in_a[k]), 0.0f), lg = DB_MAX(cg - SANE(in_a[k + 1]), 0.0f),
                    lb = DB_MAX(cb - SANE(in_a[k + 2]), 0.0f);
#elif LIGHT == 2
        const float lr = SANE(in_a[k]), lg = SANE(in_a[k + 1]), lb = SANE(in_a[k + 2]);
        const float qr1 = SANE(in_b[k]) / tr, qg1 = SANE(in_b[k + 1]) / tg, qb1 = SANE(in_b[k + 2]) / tb;
#elif LIGHT == 3
        const float ir = SANE(in_b[k]), ig = SANE(in_b[k + 1]), ib = SANE(in_b[k + 2]);
        const float lr = DB_MAX(cr - ir, 0.0f), lg = DB_MAX(cg - ig, 0.0f), lb = DB_MAX(cb - ib, 0.0f);
        const float qr1 = ir / tr, qg1 = ig / tg, qb1 = ib / tb;
#else
        const float lr = cr, lg = cg, lb = cb;
#endif
        const float qr = lr / tr, qg = lg / tg, qb = lb / tb;
#if STORE_CHAINS
        STORE3(chain0, i, n, qr, qg, qb);
#if LIGHT >= 2
        STORE3(chain1, i, n, qr1, qg1, qb1);
#endif
#endif
#if REPROJECT
        const int hit = d > 0.0f;
        const float sx = ((float)x + 0.5f + jx) / fW * 2.0f - 1.0f;
        const float ww = ROW(im, 3, sx, sy, 0.5f, 1.0f);
        const float dx = ROW(im, 0, sx, sy, 0.5f, 1.0f) / ww - camx;
        const float dy = ROW(im, 1, sx, sy, 0.5f, 1.0f) / ww - camy;
        const float dz = ROW(im, 2, sx, sy, 0.5f, 1.0f) / ww - camz;
        const float hx = hit ? p0 : dx, hy = hit ? p1 : dy, hz = hit ? p2 : dz, hw = hit ? 1.0f : 0.0f;
        const float cx = ROW(pm, 0, hx, hy, hz, hw), cy = ROW(pm, 1, hx, hy, hz, hw), cw = ROW(pm, 3, hx, hy, hz, hw);
        const int proj = has_prev & (hit | sky) & (cw > 0.0f);
        const float cws = proj ? cw : 1.0f;
        // Clamped before the int conversion; anything out here is off-screen anyway.
        float u = (cx / cws * 0.5f + 0.5f) * fW - 0.5f - jx;
        float v = (0.5f - cy / cws * 0.5f) * fH - 0.5f - jy;
        u = proj ? DB_CLAMP(u, -4.0f, fW + 4.0f) : -4.0f;
        v = proj ? DB_CLAMP(v, -4.0f, fH + 4.0f) : -4.0f;
        // floor() of values >= -4 without a call.
        const int x0 = (int)(u + 8.0f) - 8, y0 = (int)(v + 8.0f) - 8;
        // u + 8 rounds up when u lies within float rounding below an integer (a static camera
        // puts every u there): then u - x0 < 0, and renormalising the accepted taps could turn
        // such a weight into any number. Clamped, it is the floor()'s fraction to within 1e-6.
        const float fx = DB_CLAMP(u - (float)x0, 0.0f, 1.0f), fy = DB_CLAMP(v - (float)y0, 0.0f, 1.0f);
#if DEPTH_TEST
        const float dtol = DB_DEPTH_TOLERANCE(d, INPUT_DEPTH(i - (x > 0)), x > 0, INPUT_DEPTH(i + (x < W - 1)),
                                              x < W - 1, INPUT_DEPTH(i + up), y > 0, INPUT_DEPTH(i + down),
                                              y < H - 1, depth_limit, depth_eps);
#define DB_TAP_DEPTH(pd) & DB_DEPTH_OK(pd, d, dtol)
#else
#define DB_TAP_DEPTH(pd)
#endif
        // One bilinear tap: inside the image, a hit then and now, close in position and normal.
#define DB_TAP(wk, ox, oy, bw) \
        float wk; { \
            const int tx = x0 + (ox), ty = y0 + (oy); \
            const int inside = proj & hit & (tx >= 0) & (ty >= 0) & (tx < W) & (ty < H); \
            const int j = inside ? ty * W + tx : i; \
            const float pd = prev_depth[j]; \
            const float e0 = prev_position[j] - p0, e1 = prev_position[j + n] - p1, e2 = prev_position[j + 2 * n] - p2; \
            const float m0 = prev_normal[j] - n0, m1 = prev_normal[j + n] - n1, m2 = prev_normal[j + 2 * n] - n2; \
            const int ok = inside & DB_TAP_OK(pd, e0, e1, e2, m0, m1, m2, pos_limit, normal_limit) DB_TAP_DEPTH(pd); \
            wk = ok ? (bw) : 0.0f; }
        DB_TAP(b0, 0, 0, (1.0f - fx) * (1.0f - fy))
        DB_TAP(b1, 1, 0, fx * (1.0f - fy))
        DB_TAP(b2, 0, 1, (1.0f - fx) * fy)
        DB_TAP(b3, 1, 1, fx * fy)
        // Accepted when the bilinear weight of the passing taps reaches min_weight
        // (Falcor's SVGFReproject: 0.01; others: any weight above 0).
        const float total = b0 + b1 + b2 + b3;
        const int acc = (total > 0.0f) & (total >= min_weight);
        const float rcp = 1.0f / (total > 0.0f ? total : 1.0f);
        const float inv = acc ? rcp : 0.0f;
        const float w0 = b0 * inv, w1 = b1 * inv, w2 = b2 * inv, w3 = b3 * inv;
        tap_w[i] = w0;
        tap_w[n + i] = w1;
        tap_w[2 * n + i] = w2;
        tap_w[3 * n + i] = w3;
        accepted[i] = acc ? 1.0f : 0.0f;
        tap_x0[i] = x0;
        tap_y0[i] = y0;
        prev_x[i] = u + 0.5f;
        prev_y[i] = v + 0.5f;
#endif
#if ACCUMULATE
        {
            HISTORY_TAPS(x0, y0)
            ACCUMULATE3(hist0_prev, hist0_prev_len, hist0_out, hist0_out_len, acc, qr, qg, qb)
#if LIGHT >= 2
            ACCUMULATE3(hist1_prev, hist1_prev_len, hist1_out, hist1_out_len, acc, qr1, qg1, qb1)
#endif
        }
#endif
    }
}

#ifndef CHANNELS
#define CHANNELS 3
#endif
#ifndef MODULATE
#define MODULATE 0
#endif
#ifndef CHAINS
#define CHAINS 1
#endif
#ifndef EMISSION
#define EMISSION 0
#endif
#ifndef TAA
#define TAA 0
#endif
#ifndef INTERLEAVE
#define INTERLEAVE 0
#endif
#if CHANNELS != 3 && (MODULATE || TAA || INTERLEAVE)
#error "MODULATE, TAA and INTERLEAVE take 3 channels"
#endif
#if (CHAINS == 2 || EMISSION) && !MODULATE
#error "the second chain and the emission are added to remodulated values"
#endif

// YCoCg as in Karis, "High Quality Temporal Supersampling" (SIGGRAPH 2014).
#define YCOCG(r, g, b, Y, Co, Cg) { Y = 0.25f * (r) + 0.5f * (g) + 0.25f * (b); Co = 0.5f * (r) - 0.5f * (b); Cg = -0.25f * (r) + 0.5f * (g) - 0.25f * (b); }

// TAA's working domain. Default x/(1+x), inverted exactly afterwards. TAA_AUTHORS:
// the BMFR authors' LDR gamma domain, clamp(max(0, x)^(1/2.2), 0, 1) (their
// accumulate_filtered_data output), decoded with ^2.2: values above 1 are lost.
#if TAA_AUTHORS
#define TAA_FWD(v) DB_CLAMP(powr(DB_MAX((v), 0.0f), 0.454545f), 0.0f, 1.0f)
#define TAA_TOP 1.0f
#else
#define TAA_FWD(v) ((v) / (1.0f + (v)))
// 1 - 2^-24 keeps the inverse tonemap finite (at most ~1.7e7).
#define TAA_TOP 0.99999994f
#endif

// Pass 2, the output side: (ACCUMULATE) blend src into a history on this
// frame's taps, as ingest does; (MODULATE) multiply by the albedo term, the
// exact inverse of ingest's demodulation, (CHAINS 2) plus src1 remodulated on
// its own, sanitised (non-finite and negative -> 0, as ingest's input), and
// (EMISSION) plus the sanitised interleaved host emission, as the
// light paths are summed (denoisers/light.py); then either (TAA) write the
// planar result and its tonemapped YCoCg for the taa kernel into a scratch
// buffer whose planes start at `pad` (>= W+1 floats of margin before and after,
// so that taa reads its 3x3 neighbourhood with contiguous loads), or
// (INTERLEAVE) write the (H, W, 3) download, or else the planar result into rgb
// (none when the result is the accumulated history itself).
// Defines: CHANNELS, ACCUMULATE, MODULATE, CHAINS, EMISSION, TAA, TAA_AUTHORS, INTERLEAVE.
__kernel void resolve(const int W, const int H, const int seg, const float eps, const float alpha_min,
                      const int pad,
                      __global const float* restrict src,
                      __global const float* restrict src1,
                      __global const uint* restrict emission,
                      __global const float* restrict albedo,
                      __global const int* restrict tap_x0,
                      __global const int* restrict tap_y0,
                      __global const float* restrict tap_w,
                      __global const float* restrict accepted,
                      __global const float* restrict hist_prev,
                      __global const float* restrict hist_prev_len,
                      __global float* restrict hist_out,
                      __global float* restrict hist_out_len,
                      __global float* restrict rgb,
                      __global float* restrict ycc,
                      __global float* restrict out) {
    ROW_BEGIN
    ROW_LOOP {
        float v[CHANNELS];
#pragma unroll
        for (int c = 0; c < CHANNELS; ++c) v[c] = src[c * n + i];
#if ACCUMULATE
        {
            const int x0 = tap_x0[i], y0 = tap_y0[i];
            HISTORY_TAPS(x0, y0)
            const float w0 = tap_w[i], w1 = tap_w[n + i], w2 = tap_w[2 * n + i], w3 = tap_w[3 * n + i];
            const float len = DB_HISTORY_LENGTH(BILERP(hist_prev_len, 0), accepted[i] > 0.0f);
            DB_HISTORY_ALPHA(a, len, alpha_min)
#pragma unroll
            for (int c = 0; c < CHANNELS; ++c) {
                v[c] = (1.0f - a) * BILERP(hist_prev, c * n) + a * v[c];
                hist_out[c * n + i] = v[c];
            }
            hist_out_len[i] = len + 1.0f;
        }
#endif
#if MODULATE
        {
            float ar, ag, ab;
            LOAD3(albedo, i, n, ar, ag, ab);
            DB_DEMOD_TERMS(ar, ag, ab, eps, tr, tg, tb)
#if CHAINS == 2
            // Each chain remodulated on its own, as the paper sums remodulated direct and indirect.
            float s0, s1, s2;
            LOAD3(src1, i, n, s0, s1, s2);
            v[0] = v[0] * tr + s0 * tr; v[1] = v[1] * tg + s1 * tg; v[2] = v[2] * tb + s2 * tb;
#else
            v[0] *= tr; v[1] *= tg; v[2] *= tb;
#endif
            // Radiance is sanitised on the way out as on the way in: a filter that extrapolates
            // (the guided filter's a.I + b) gives no negative value, which TAA's x/(1+x) would
            // turn into ~1.7e7 below -1.
            v[0] = SANE(as_uint(v[0])); v[1] = SANE(as_uint(v[1])); v[2] = SANE(as_uint(v[2]));
#if EMISSION
            const int k = 3 * i;
            v[0] = SANE(emission[k]) + v[0]; v[1] = SANE(emission[k + 1]) + v[1]; v[2] = SANE(emission[k + 2]) + v[2];
#endif
        }
#endif
#if TAA
        {
            STORE3(rgb, i, n, v[0], v[1], v[2]);
            const float r = TAA_FWD(v[0]), g = TAA_FWD(v[1]), b = TAA_FWD(v[2]);
            float Y, Co, Cg;
            YCOCG(r, g, b, Y, Co, Cg);
            STORE3(ycc, pad + i, n, Y, Co, Cg);
        }
#elif INTERLEAVE
        out[3 * i] = v[0];
        out[3 * i + 1] = v[1];
        out[3 * i + 2] = v[2];
#elif MODULATE || !ACCUMULATE
#pragma unroll
        for (int c = 0; c < CHANNELS; ++c) rgb[c * n + i] = v[c];
#endif
    }
}

// TAA after BMFR and SVGF, on resolve's (TAA) planar result `src` and its
// tonemapped YCoCg: the bilinearly sampled history (stored tonemapped RGB)
// clamped in YCoCg to the per-channel min/max box of the 3x3 neighbourhood
// (edges replicated), blended with new-frame weight `alpha`, decoded from the
// domain. First frame / off-screen: the input passes through.
__kernel void taa(const int W, const int H, const int seg, const int pad, const int has_hist, const float alpha,
                  __global const float* restrict src,
                  __global const float* restrict ycc,
                  __global const float* restrict hist_prev,
                  __global const float* restrict prev_x,
                  __global const float* restrict prev_y,
                  __global float* restrict out,
                  __global float* restrict hist_next) {
    ROW_BEGIN
    const int up = y > 0 ? -W : 0, down = y < H - 1 ? W : 0;
    ROW_LOOP {
        const int hasl = x > 0, hasr = x < W - 1;
        float lo[3], hi[3], mid[3];
#pragma unroll
        for (int c = 0; c < 3; ++c) {
            const int o = pad + c * n + i;
            // Unconditional loads (the padding keeps them in bounds), then selects:
            // conditional loads become masked loads.
            const float m = ycc[o], l0 = ycc[o - 1], r0 = ycc[o + 1];
            const float um = ycc[o + up], ul0 = ycc[o + up - 1], ur0 = ycc[o + up + 1];
            const float dm = ycc[o + down], dl0 = ycc[o + down - 1], dr0 = ycc[o + down + 1];
            const float l = hasl ? l0 : m, r = hasr ? r0 : m;
            const float ul = hasl ? ul0 : um, ur = hasr ? ur0 : um;
            const float dl = hasl ? dl0 : dm, dr = hasr ? dr0 : dm;
            lo[c] = DB_MIN(DB_MIN(DB_MIN(m, l), DB_MIN(r, um)), DB_MIN(DB_MIN(ul, ur), DB_MIN(dm, DB_MIN(dl, dr))));
            hi[c] = DB_MAX(DB_MAX(DB_MAX(m, l), DB_MAX(r, um)), DB_MAX(DB_MAX(ul, ur), DB_MAX(dm, DB_MAX(dl, dr))));
#if TAA_AUTHORS
            // The authors' bounds: the mean of the 3x3 box's and the 5-pixel cross's.
            const float clo = DB_MIN(DB_MIN(m, l), DB_MIN(r, DB_MIN(um, dm)));
            const float chi = DB_MAX(DB_MAX(m, l), DB_MAX(r, DB_MAX(um, dm)));
            lo[c] = 0.5f * (lo[c] + clo);
            hi[c] = 0.5f * (hi[c] + chi);
#endif
            mid[c] = m;
        }
        const float qx = prev_x[i], qy = prev_y[i];
        const int on = has_hist & (qx >= 0.0f) & (qy >= 0.0f) & (qx < (float)W) & (qy < (float)H);
        const float u = qx - 0.5f, v = qy - 0.5f;
        // prev_x/prev_y >= -3.5 (reproject clamps them), so truncation after +8 is floor().
        const int x0 = (int)(u + 8.0f) - 8, y0 = (int)(v + 8.0f) - 8;
        const float fx = DB_CLAMP(u - (float)x0, 0.0f, 1.0f), fy = DB_CLAMP(v - (float)y0, 0.0f, 1.0f);
        const int xa = DB_CLAMP(x0, 0, W - 1), xb = DB_CLAMP(x0 + 1, 0, W - 1);
        const int ya = DB_CLAMP(y0, 0, H - 1) * W, yb = DB_CLAMP(y0 + 1, 0, H - 1) * W;
        const int j0 = on ? ya + xa : i, j1 = on ? ya + xb : i, j2 = on ? yb + xa : i, j3 = on ? yb + xb : i;
        const float w0 = (1.0f - fx) * (1.0f - fy), w1 = fx * (1.0f - fy), w2 = (1.0f - fx) * fy, w3 = fx * fy;
        const float h0 = w0 * hist_prev[j0] + w1 * hist_prev[j1] + w2 * hist_prev[j2] + w3 * hist_prev[j3];
        const float h1 = w0 * hist_prev[n + j0] + w1 * hist_prev[n + j1] + w2 * hist_prev[n + j2] + w3 * hist_prev[n + j3];
        const float h2 = w0 * hist_prev[2 * n + j0] + w1 * hist_prev[2 * n + j1] + w2 * hist_prev[2 * n + j2] +
                         w3 * hist_prev[2 * n + j3];
        float hY, hCo, hCg;
        YCOCG(h0, h1, h2, hY, hCo, hCg);
        hY = DB_CLAMP(hY, lo[0], hi[0]);
        hCo = DB_CLAMP(hCo, lo[1], hi[1]);
        hCg = DB_CLAMP(hCg, lo[2], hi[2]);
        const float bY = (1.0f - alpha) * hY + alpha * mid[0];
        const float bCo = (1.0f - alpha) * hCo + alpha * mid[1];
        const float bCg = (1.0f - alpha) * hCg + alpha * mid[2];
        // Back to RGB, clamped into the domain.
        const float top = TAA_TOP;
        float r = bY + bCo - bCg, g = bY + bCg, b = bY - bCo - bCg;
        r = DB_CLAMP(r, 0.0f, top); g = DB_CLAMP(g, 0.0f, top); b = DB_CLAMP(b, 0.0f, top);
        float sr, sg, sb;
        LOAD3(src, i, n, sr, sg, sb);
        const float cr = TAA_FWD(sr), cg = TAA_FWD(sg), cb = TAA_FWD(sb);
        STORE3(hist_next, i, n, on ? r : cr, on ? g : cg, on ? b : cb);
        // Divisions outside the ?: (a division in one arm becomes a branch, which
        // stops the vectoriser).
#if TAA_AUTHORS
        const float ir = powr(r, 2.2f), ig = powr(g, 2.2f), ib = powr(b, 2.2f);
        // The authors' output is LDR: a first frame's input is clamped the same way.
        sr = powr(cr, 2.2f); sg = powr(cg, 2.2f); sb = powr(cb, 2.2f);
#else
        const float ir = r / (1.0f - r), ig = g / (1.0f - g), ib = b / (1.0f - b);
#endif
        // Planar: interleaved stores here made the loop 4x slower (resolve interleaves after).
        STORE3(out, i, n, on ? ir : sr, on ? ig : sg, on ? ib : sb);
    }
}

