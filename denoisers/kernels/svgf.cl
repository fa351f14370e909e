// SVGF: Schied et al., "Spatiotemporal Variance-Guided Filtering", HPG 2017.
//
// Filter-side images use a PADDED planar layout: each plane is (H + 2*PAD) rows
// of S floats, pixel (x, y) at ORIGIN + y*S + x with ORIGIN = PAD*S + PAD. The
// pad holds zeros, and a zero normal there gives every tap into it a zero
// weight, so the a-trous taps need no bounds tests and load whole vectors.
// Defines: S (padded row stride), PS (padded plane size), ORIGIN, VW (pixels per
// work-item), STEP (a-trous step), SIGMA_N (normal exponent), SIGMA_N_INT
// (1 when SIGMA_N is a positive integer), DEPTH_FWIDTH (Falcor's depth term),
// VAR_FALCOR (Falcor's spatial variance estimate).
#include "common.h"

#ifndef VW
#define VW 8
#endif
// PoCL 3.0 (this build) calls every OpenCL builtin out of line, vloadN, fabs,
// fmax and exp included, which dominated the a-trous loop; plain operators and
// clang's __builtin_* functions inline.
#if VW == 4
#define FV float4
#define FUV uint4
#define FIV int4
#elif VW == 8
#define FV float8
#define FUV uint8
#define FIV int8
#elif VW == 16
#define FV float16
#define FUV uint16
#define FIV int16
#endif

// exp2 for x <= 0: 2^x = 2^k * 2^f, k = round(x), f in [-1/2, 1/2], degree-4
// weighted Chebyshev fit of 2^f (relative error < 6e-6), 2^k added to the
// exponent bits (x is clamped at -126, so the result stays >= ~1e-38).
#define LOG2E 1.44269504f
#define DEF_HELPERS(T, UT, IT, SUF)                                                     \
    inline T vabs##SUF(T x) { return as_##T(as_##UT(x) & (UT)(0x7fffffffu)); }         \
    inline T vmax##SUF(T a, T b) { return a > b ? a : b; }                             \
    inline T vmin##SUF(T a, T b) { return a < b ? a : b; }                             \
    inline T vexp2n##SUF(T x) {                                                        \
        x = vmax##SUF(x, (T)(-126.0f));                                                \
        const IT k = convert_##IT(x - 0.5f);                                           \
        const T f = x - convert_##T(k);                                                \
        T p = (T)(9.554104879498482e-3f);                                              \
        p = p * f + 5.5870410054922104e-2f;                                            \
        p = p * f + 0.2402469664812088f;                                               \
        p = p * f + 0.6931280493736267f;                                               \
        p = p * f + 0.999999463558197f;                                                \
        return as_##T(as_##IT(p) + (k << 23));                                         \
    }

#define DEF_HELPERS_X(T, UT, IT, SUF) DEF_HELPERS(T, UT, IT, SUF)
DEF_HELPERS(float, uint, int, 1)
#ifdef FV
DEF_HELPERS_X(FV, FUV, FIV, V)
#if DB_CLANG_EXT
typedef FV __attribute__((aligned(4))) FVU;
#endif
// any() is an out-of-line call too, and every call spills all live vectors;
// OR-folding the lanes of a mask inlines.
inline int any_mask(const FIV m) {
#if VW == 16
    const int8 m8 = m.lo | m.hi;
#elif VW == 8
    const int8 m8 = m;
#endif
#if VW >= 8
    const int4 m4 = m8.lo | m8.hi;
#else
    const int4 m4 = m;
#endif
    const int2 m2 = m4.lo | m4.hi;
    return (m2.x | m2.y) < 0;
}
#if DB_CLANG_EXT
#define VLOAD(o, p) (*(const __global FVU*)(p))
#define VSTORE(v, o, p) (*(__global FVU*)(p) = (v))
#define VSTORE_P(v, p) (*(FVU*)(p) = (v))
#else
#define VLOAD(o, p) DB_CAT(vload, VW)(0, (const __global float*)(p))
#define VSTORE(v, o, p) DB_CAT(vstore, VW)((v), 0, (__global float*)(p))
#define VSTORE_P(v, p) DB_CAT(vstore, VW)((v), 0, (float*)(p))
#endif
#endif

#define LUMA(r, g, b) (0.2126f * (r) + 0.7152f * (g) + 0.0722f * (b))
// Relative depth epsilon of the paper's depth term (the paper leaves it open).
#define EPS_Z_REL 1e-4f
// Falcor's epsilon inside the square root of the variance (SVGFAtrous.ps.slang).
#define EPS_VAR 1e-10f

// max(0, d)^SIGMA_N by square-and-multiply: pow() is very slow on PoCL.
// Constant exponent bits: the loop unrolls to 7 squarings for 128.
#define NPOW_BODY(T, SUF)                              \
    d = vmax##SUF(d, (T)(0.0f));                       \
    if (SIGMA_N_INT) {                                 \
        T r = (T)(1.0f);                               \
        _Pragma("unroll")                              \
        for (int b = 0; b < 13; ++b) {                 \
            if (((int)SIGMA_N >> b) & 1) r *= d;       \
            d *= d;                                    \
        }                                              \
        return r;                                      \
    }                                                  \
    /* d <= 0 weighs 0 for any sigma_n: misses and the pad rely on it */      \
    return d > (T)(0.0f) ? exp2((T)(SIGMA_N) * log2(vmax##SUF(d, (T)(1e-30f)))) : (T)(0.0f);

#ifdef FV
inline FV npowv(FV d) { NPOW_BODY(FV, V) }
#endif

// ---------------------------------------------------------------------------
// Guides: padded depth, unit normal and the per-pixel depth term.
// Paper: screen-space depth gradient (one-sided differences, the smaller of the
// two sides, so that silhouettes do not inflate it). Falcor: max(|dz/dx|, |dz/dy|)
// (GBufferRaster.3d.slang, "linear z and its derivative") from the same differences.
inline void guide_px(__global const float* restrict depth, __global const float* restrict normal,
                     __global float* restrict gd, const int W, const int H, const int x, const int y)
{
    const int n = W * H, i = y * W + x, o = ORIGIN + y * S + x;
    const float z = depth[i];
    float3 nn = (float3)(normal[i], normal[i + n], normal[i + 2 * n]);
    const float len2 = nn.x * nn.x + nn.y * nn.y + nn.z * nn.z;
    nn = (len2 > 0.0f && z > 0.0f) ? nn * (1.0f / __builtin_sqrtf(len2)) : (float3)(0.0f);
    float g[2];
    for (int a = 0; a < 2; ++a) {
        const int dx = a == 0, dy = a == 1;
        const int xm = x - dx, ym = y - dy, xp = x + dx, yp = y + dy;
        const bool okm = xm >= 0 && ym >= 0 && depth[ym * W + xm] > 0.0f;
        const bool okp = xp < W && yp < H && depth[yp * W + xp] > 0.0f;
        const float dm = okm ? z - depth[ym * W + xm] : 0.0f;
        const float dp = okp ? depth[yp * W + xp] - z : 0.0f;
        g[a] = (okm && okp) ? (__builtin_fabsf(dm) < __builtin_fabsf(dp) ? dm : dp) : (okm ? dm : dp);
    }
    if (z <= 0.0f) { g[0] = 0.0f; g[1] = 0.0f; }
    gd[o] = __builtin_fmaxf(z, 0.0f);
    gd[o + PS] = nn.x;
    gd[o + 2 * PS] = nn.y;
    gd[o + 3 * PS] = nn.z;
#if DEPTH_FWIDTH
    gd[o + 4 * PS] = __builtin_fmaxf(__builtin_fmaxf(__builtin_fabsf(g[0]), __builtin_fabsf(g[1])), 1e-8f);
    gd[o + 5 * PS] = 0.0f;
#else
    gd[o + 4 * PS] = g[0];
    gd[o + 5 * PS] = g[1];
#endif
}

// VW pixels per work-item; the first and last work-items of a row take the
// per-pixel path, so that no vector load leaves the row.
__kernel void guides(__global const float* restrict depth, __global const float* restrict normal,
                     __global float* restrict gd, const int W, const int H)
{
    const int x0 = get_global_id(0) * VW, y = get_global_id(1);
    if (x0 >= W || y >= H) return;
    if (x0 == 0 || x0 + VW >= W) {
        for (int x = x0; x < x0 + VW && x < W; ++x) guide_px(depth, normal, gd, W, H, x, y);
        return;
    }
    const int n = W * H, i = y * W + x0, c = ORIGIN + y * S + x0;
    const FV zero = (FV)(0.0f);
    const FV z = VLOAD(0, depth + i);
    const FV zl = VLOAD(0, depth + i - 1), zr = VLOAD(0, depth + i + 1);
    const FV zu = y > 0 ? VLOAD(0, depth + i - W) : zero;
    const FV zd = y + 1 < H ? VLOAD(0, depth + i + W) : zero;
    const FIV hit = z > zero;
#define ONE_SIDED(zm, zp, out)                                                         \
    {                                                                                  \
        const FIV okm = (zm) > zero, okp = (zp) > zero;                                \
        const FV dm = okm ? z - (zm) : zero, dp = okp ? (zp) - z : zero;              \
        out = (okm & okp) ? (vabsV(dm) < vabsV(dp) ? dm : dp) : (okm ? dm : dp);       \
        out = hit ? out : zero;                                                        \
    }
    FV gx, gy;
    ONE_SIDED(zl, zr, gx)
    ONE_SIDED(zu, zd, gy)
    FV nx = VLOAD(0, normal + i), ny = VLOAD(0, normal + n + i), nz = VLOAD(0, normal + 2 * n + i);
    const FV len2 = nx * nx + ny * ny + nz * nz;
    const FIV ok = hit & (len2 > zero);
    const FV inv = 1.0f / sqrt(ok ? len2 : (FV)(1.0f));
    nx = ok ? nx * inv : zero; ny = ok ? ny * inv : zero; nz = ok ? nz * inv : zero;
    VSTORE(vmaxV(z, zero), 0, gd + c);
    VSTORE(nx, 0, gd + PS + c);
    VSTORE(ny, 0, gd + 2 * PS + c);
    VSTORE(nz, 0, gd + 3 * PS + c);
#if DEPTH_FWIDTH
    VSTORE(vmaxV(vmaxV(vabsV(gx), vabsV(gy)), (FV)(1e-8f)), 0, gd + 4 * PS + c);
    VSTORE(zero, 0, gd + 5 * PS + c);
#else
    VSTORE(gx, 0, gd + 4 * PS + c);
    VSTORE(gy, 0, gd + 5 * PS + c);
#endif
}

// ---------------------------------------------------------------------------
// Temporal accumulation of demodulated colour and the two luminance moments
// on the shared reprojection taps; a 3x3 search of the previous frame where no
// bilinear tap passed (paper Sec. 4.1; Falcor SVGFReproject.ps.slang).
// The fallback applies the shared reprojection's tap and depth tests (common.h) to
// each of the 3x3 previous pixels around the reprojected position, equal weights.
__kernel void accumulate(__global const float* restrict illum,
                         __global const int* restrict tap_x0, __global const int* restrict tap_y0,
                         __global const float* restrict tap_w, __global const float* restrict accepted,
                         __global const float* restrict prev_x, __global const float* restrict prev_y,
                         __global const float* restrict hist_c, __global const float* restrict hist_m,
                         __global const float* restrict hist_n,
                         __global const float* restrict cur_pos, __global const float* restrict cur_nrm,
                         __global const float* restrict cur_z,
                         __global const float* restrict prv_pos, __global const float* restrict prv_nrm,
                         __global const float* restrict prv_z,
                         __global float* restrict out_c, __global float* restrict out_n,
                         const int W, const int H, const float alpha, const float alpha_m,
                         const int fallback, const float pos_limit, const float normal_limit,
                         const int depth_test, const float depth_limit, const float depth_eps)
{
    const int x = get_global_id(0), y = get_global_id(1);
    if (x >= W || y >= H) return;
    const int n = W * H, i = y * W + x;
    const float3 c = (float3)(illum[i], illum[i + n], illum[i + 2 * n]);
    const float l = LUMA(c.x, c.y, c.z);

    float3 pc = (float3)(0.0f);
    float2 pm = (float2)(0.0f);
    float plen = 0.0f;
    bool ok = false;
    const float z = cur_z[i];
    if (accepted[i] > 0.0f) {
        const int x0 = tap_x0[i], y0 = tap_y0[i];
        for (int k = 0; k < 4; ++k) {
            const float w = tap_w[i + k * n];
            if (w > 0.0f) {
                const int j = ORIGIN + (y0 + (k >> 1)) * S + x0 + (k & 1);
                pc += w * (float3)(hist_c[j], hist_c[j + PS], hist_c[j + 2 * PS]);
                pm += w * (float2)(hist_m[j + 3 * PS], hist_m[j + 4 * PS]);
                plen += w * hist_n[j];
            }
        }
        ok = true;
    } else if (fallback && z > 0.0f && prev_x[i] >= 0.0f && prev_y[i] >= 0.0f) {
        const int cx = (int)__builtin_floorf(prev_x[i]), cy = (int)__builtin_floorf(prev_y[i]);
        const float3 p = (float3)(cur_pos[i], cur_pos[i + n], cur_pos[i + 2 * n]);
        const float3 nn = (float3)(cur_nrm[i], cur_nrm[i + n], cur_nrm[i + 2 * n]);
        // The shared reprojection's tests (common.h), with the same fwidth(z).
        const int hl = x > 0, hr = x + 1 < W, hu = y > 0, hd = y + 1 < H;
        const float dtol = DB_DEPTH_TOLERANCE(z, cur_z[i - hl], hl, cur_z[i + hr], hr, cur_z[i - (hu ? W : 0)], hu,
                                              cur_z[i + (hd ? W : 0)], hd, depth_limit, depth_eps);
        float cnt = 0.0f;
        for (int yy = -1; yy <= 1; ++yy)
            for (int xx = -1; xx <= 1; ++xx) {
                const int qx = cx + xx, qy = cy + yy;
                if (qx < 0 || qy < 0 || qx >= W || qy >= H) continue;
                const int j = qy * W + qx;
                const float zq = prv_z[j];
                const float3 dp = (float3)(prv_pos[j], prv_pos[j + n], prv_pos[j + 2 * n]) - p;
                const float3 dn = (float3)(prv_nrm[j], prv_nrm[j + n], prv_nrm[j + 2 * n]) - nn;
                bool pass = DB_TAP_OK(zq, dp.x, dp.y, dp.z, dn.x, dn.y, dn.z, pos_limit, normal_limit);
                if (depth_test) pass = pass && DB_DEPTH_OK(zq, z, dtol);
                if (!pass) continue;
                const int jp = ORIGIN + qy * S + qx;
                pc += (float3)(hist_c[jp], hist_c[jp + PS], hist_c[jp + 2 * PS]);
                pm += (float2)(hist_m[jp + 3 * PS], hist_m[jp + 4 * PS]);
                plen += hist_n[jp];
                cnt += 1.0f;
            }
        if (cnt > 0.0f) {
            const float r = 1.0f / cnt;
            pc *= r; pm *= r; plen *= r;
            ok = true;
        }
    }
    const float len = DB_HISTORY_LENGTH(plen, ok);
    DB_HISTORY_ALPHA(a, len, alpha)
    DB_HISTORY_ALPHA(am, len, alpha_m)
    const float3 oc = ok ? pc + (c - pc) * a : c;
    const float2 om = ok ? pm + ((float2)(l, l * l) - pm) * am : (float2)(l, l * l);
    const int o = ORIGIN + y * S + x;
    out_c[o] = oc.x; out_c[o + PS] = oc.y; out_c[o + 2 * PS] = oc.z;
    out_c[o + 3 * PS] = om.x; out_c[o + 4 * PS] = om.y;
    out_n[o] = len + 1.0f;
}

// ---------------------------------------------------------------------------
// One a-trous iteration (paper Sec. 4.3-4.4): 5x5 B3-spline taps at STEP
// spacing, weights w_z * w_n * w_l, the centre with weight 1 (as Falcor),
// colour normalised by sum(w), variance by sum(w)^2. Each work-item filters VW
// consecutive pixels of a row as one vector.
// flags: 1 write padded R,G,B,Var,L to dst; 2 write padded RGB to hist;
// 4 write RGB to out (W*H planes).
#ifdef FV
// log2 of the B3-spline weights scaled to 1 at the centre (2/3, 1/6; the centre is 1).
#define H1 -0.5849625007211562f
#define H2 -2.584962500721156f

// __builtin_sqrtf of a constant folds; sqrt() stayed an out-of-line call per tap pair.
#if DEPTH_FWIDTH
#define ZREC(i, j) (ginv * (1.0f / (__builtin_sqrtf((float)((i) * (i) + (j) * (j))) * (float)(STEP))))
#else
#define ZREC(i, j) (1.0f / (vabsV(ga * (float)((i) * STEP) + gb * (float)((j) * STEP)) + epsz))
#endif

// Taps (i, j) and (-i, -j) share the depth denominator: one reciprocal per pair.
#define TAP(i, j, hk, rz)                                                                 \
    {                                                                                    \
        const int q = c + (j) * STEP * S + (i) * STEP;                                   \
        const FV nd = nx * VLOAD(0, gnx + q) + ny * VLOAD(0, gny + q) + nz * VLOAD(0, gnz + q); \
        const FV e = vabsV(zp - VLOAD(0, gz + q)) * (rz) + vabsV(lp - VLOAD(0, sL + q)) * invl; \
        const FV w = npowv(nd) * vexp2nV((hk) - e);                                      \
        sw += w;                                                                         \
        sr += w * VLOAD(0, sR + q);                                                      \
        sg += w * VLOAD(0, sG + q);                                                      \
        sb += w * VLOAD(0, sB + q);                                                      \
        sv += (w * w) * VLOAD(0, sV + q);                                                \
    }
#define PAIR(i, j, hk)                 \
    {                                  \
        const FV rz = ZREC(i, j);      \
        TAP(i, j, hk, rz)              \
        TAP(-(i), -(j), hk, rz)        \
    }

__kernel void atrous(__global const float* restrict src, __global const float* restrict gd,
                     __global float* restrict dst, __global float* restrict hist,
                     __global float* restrict out, const int W, const int H, const int flags,
                     const float sigma_z, const float sigma_l)
{
    const int x0 = get_global_id(0) * VW, y = get_global_id(1);
    if (x0 >= W || y >= H) return;
    const int c = ORIGIN + y * S + x0;
    __global const float* sR = src;
    __global const float* sG = src + PS;
    __global const float* sB = src + 2 * PS;
    __global const float* sV = src + 3 * PS;
    __global const float* sL = src + 4 * PS;
    __global const float* gz = gd;
    __global const float* gnx = gd + PS;
    __global const float* gny = gd + 2 * PS;
    __global const float* gnz = gd + 3 * PS;

    const FV zp = VLOAD(0, gz + c);
    const FV nx = VLOAD(0, gnx + c), ny = VLOAD(0, gny + c), nz = VLOAD(0, gnz + c);
    const FV lp = VLOAD(0, sL + c);
    const FV v3 = 0.25f * VLOAD(0, sV + c)
        + 0.125f * (VLOAD(0, sV + c - 1) + VLOAD(0, sV + c + 1) + VLOAD(0, sV + c - S) + VLOAD(0, sV + c + S))
        + 0.0625f * (VLOAD(0, sV + c - S - 1) + VLOAD(0, sV + c - S + 1) + VLOAD(0, sV + c + S - 1)
                     + VLOAD(0, sV + c + S + 1));
    // log2(e) folded into the per-pixel scales: the taps evaluate exp2.
    const FV invl = LOG2E / (sigma_l * sqrt(vmaxV(v3, (FV)(0.0f)) + EPS_VAR));
#if DEPTH_FWIDTH
    const FV ga = VLOAD(0, gd + 4 * PS + c);
    const FV ginv = LOG2E / vmaxV(ga, (FV)(1e-8f));
#else
    const FV ga = (sigma_z / LOG2E) * VLOAD(0, gd + 4 * PS + c);
    const FV gb = (sigma_z / LOG2E) * VLOAD(0, gd + 5 * PS + c);
    const FV epsz = vmaxV((EPS_Z_REL / LOG2E) * zp, (FV)(1e-20f));
#endif
    FV sr = VLOAD(0, sR + c), sg = VLOAD(0, sG + c), sb = VLOAD(0, sB + c);
    FV sv = VLOAD(0, sV + c);
    FV sw = (FV)(1.0f);
    // A miss (z = 0, normal 0) gives every tap weight 0: skip vectors of misses.
    if (any_mask(zp > (FV)(0.0f))) {
        PAIR(1, 0, H1) PAIR(2, 0, H2)
        PAIR(-2, 1, H2 + H1) PAIR(-1, 1, H1 + H1) PAIR(0, 1, H1) PAIR(1, 1, H1 + H1) PAIR(2, 1, H2 + H1)
        PAIR(-2, 2, H2 + H2) PAIR(-1, 2, H1 + H2) PAIR(0, 2, H2) PAIR(1, 2, H1 + H2) PAIR(2, 2, H2 + H2)
    }
    const FV r = 1.0f / sw;
    sr *= r; sg *= r; sb *= r;
    sv *= r * r;
    if (flags & 1) {
        VSTORE(sr, 0, dst + c);
        VSTORE(sg, 0, dst + PS + c);
        VSTORE(sb, 0, dst + 2 * PS + c);
        VSTORE(sv, 0, dst + 3 * PS + c);
        VSTORE(LUMA(sr, sg, sb), 0, dst + 4 * PS + c);
    }
    if (flags & 2) {
        VSTORE(sr, 0, hist + c);
        VSTORE(sg, 0, hist + PS + c);
        VSTORE(sb, 0, hist + 2 * PS + c);
    }
    const int n = W * H, u = y * W + x0;
    if (flags & 4) {
        __global float* o = out;
        if (x0 + VW <= W) {
            VSTORE(sr, 0, o + u);
            VSTORE(sg, 0, o + n + u);
            VSTORE(sb, 0, o + 2 * n + u);
        } else {
            float tr[VW], tg[VW], tb[VW];
            VSTORE_P(sr, tr);
            VSTORE_P(sg, tg);
            VSTORE_P(sb, tb);
            for (int k = 0; k < W - x0; ++k) {
                o[u + k] = tr[k];
                o[n + u + k] = tg[k];
                o[2 * n + u + k] = tb[k];
            }
        }
    }
}

// ---------------------------------------------------------------------------
// Variance (paper Sec. 4.2): mu2 - mu1^2 of the accumulated moments where the
// history holds at least 4 frames, else a 7x7 bilateral estimate from the
// moments with the depth and normal edge-stopping functions (box kernel, the
// centre weighing 1). With VAR_FALCOR the 7x7 filter also uses the luminance
// term with phi = sigma_l, uses Falcor's depth step 3, filters the colour as
// well and scales the variance by 4/h (SVGFFilterMoments.ps.slang).
// acc: padded R, G, B, m1, m2; writes the padded filter input R, G, B, Var, L.
#define VTAP(i, j)                                                                        \
    {                                                                                    \
        const int q = c + (j) * S + (i);                                                 \
        const FV nd = nx * VLOAD(0, gnx + q) + ny * VLOAD(0, gny + q) + nz * VLOAD(0, gnz + q); \
        FV e = vabsV(zp - VLOAD(0, gz + q)) * ZREC1(i, j);                               \
        VLUM_TERM(q)                                                                     \
        const FV w = npowv(nd) * vexp2nV(-e);                                            \
        sw += w;                                                                         \
        s1 += w * VLOAD(0, aM1 + q);                                                     \
        s2 += w * VLOAD(0, aM2 + q);                                                     \
        VCOL_SUM(q)                                                                      \
    }
#if DEPTH_FWIDTH
#define ZREC1(i, j) (ginv * (1.0f / (__builtin_sqrtf((float)((i) * (i) + (j) * (j))) * VSTEP)))
#else
#define ZREC1(i, j) (1.0f / (vabsV(ga * (float)(i) + gb * (float)(j)) + epsz))
#endif
#if VAR_FALCOR
#define VSTEP 3.0f
#define VLUM_TERM(q) e += vabsV(lp - LUMA(VLOAD(0, aR + q), VLOAD(0, aG + q), VLOAD(0, aB + q))) * invl;
#define VCOL_SUM(q) sr += w * VLOAD(0, aR + q); sg += w * VLOAD(0, aG + q); sb += w * VLOAD(0, aB + q);
#else
#define VSTEP 1.0f
#define VLUM_TERM(q)
#define VCOL_SUM(q)
#endif
#define VROW(j) VTAP(-3, j) VTAP(-2, j) VTAP(-1, j) VTAP(0, j) VTAP(1, j) VTAP(2, j) VTAP(3, j)
#define VROW0 VTAP(-3, 0) VTAP(-2, 0) VTAP(-1, 0) VTAP(1, 0) VTAP(2, 0) VTAP(3, 0)

__kernel void variance(__global const float* restrict acc, __global const float* restrict acc_n,
                       __global const float* restrict gd, __global float* restrict dst,
                       const int W, const int H, const float sigma_z, const float sigma_l)
{
    const int x0 = get_global_id(0) * VW, y = get_global_id(1);
    if (x0 >= W || y >= H) return;
    const int c = ORIGIN + y * S + x0;
    __global const float* aR = acc;
    __global const float* aG = acc + PS;
    __global const float* aB = acc + 2 * PS;
    __global const float* aM1 = acc + 3 * PS;
    __global const float* aM2 = acc + 4 * PS;
    __global const float* gz = gd;
    __global const float* gnx = gd + PS;
    __global const float* gny = gd + 2 * PS;
    __global const float* gnz = gd + 3 * PS;
    FV sr = VLOAD(0, aR + c), sg = VLOAD(0, aG + c), sb = VLOAD(0, aB + c);
    const FV m1 = VLOAD(0, aM1 + c), m2 = VLOAD(0, aM2 + c);
    const FV h = VLOAD(0, acc_n + c);
    FV var = vmaxV(m2 - m1 * m1, (FV)(0.0f));
    const FV zp = VLOAD(0, gz + c);
    // Misses (z = 0) keep their own values, as in Falcor.
    const FIV shortv = (h < (FV)(4.0f)) & (zp > (FV)(0.0f));
    if (any_mask(shortv)) {
        const FV nx = VLOAD(0, gnx + c), ny = VLOAD(0, gny + c), nz = VLOAD(0, gnz + c);
#if DEPTH_FWIDTH
        const FV ginv = LOG2E / vmaxV(VLOAD(0, gd + 4 * PS + c), (FV)(1e-8f));
#else
        const FV ga = (sigma_z / LOG2E) * VLOAD(0, gd + 4 * PS + c);
        const FV gb = (sigma_z / LOG2E) * VLOAD(0, gd + 5 * PS + c);
        const FV epsz = vmaxV((EPS_Z_REL / LOG2E) * zp, (FV)(1e-20f));
#endif
        const FV lp = LUMA(sr, sg, sb);
        const FV invl = (FV)(LOG2E / sigma_l);
        FV sw = (FV)(1.0f), s1 = m1, s2 = m2;  // the centre weighs 1
        VROW(-3) VROW(-2) VROW(-1) VROW0 VROW(1) VROW(2) VROW(3)
        const FV r = 1.0f / sw;
        FV sv = vmaxV(s2 * r - (s1 * r) * (s1 * r), (FV)(0.0f));
#if VAR_FALCOR
        sv *= 4.0f / vmaxV(h, (FV)(1.0f));
        sr *= r; sg *= r; sb *= r;
        const FV c0r = VLOAD(0, aR + c), c0g = VLOAD(0, aG + c), c0b = VLOAD(0, aB + c);
        sr = shortv ? sr : c0r;
        sg = shortv ? sg : c0g;
        sb = shortv ? sb : c0b;
#else
        sr = VLOAD(0, aR + c); sg = VLOAD(0, aG + c); sb = VLOAD(0, aB + c);
#endif
        var = shortv ? sv : var;
    }
    VSTORE(sr, 0, dst + c);
    VSTORE(sg, 0, dst + PS + c);
    VSTORE(sb, 0, dst + 2 * PS + c);
    VSTORE(var, 0, dst + 3 * PS + c);
    VSTORE(LUMA(sr, sg, sb), 0, dst + 4 * PS + c);
}
#endif
