// Guided filter (He et al., "Guided Image Filtering", ECCV 2010) with a C-channel
// guide I and a P-channel input p, on planar float32 images.
//
// Build defines:
//   GF_C  guide channels (1..10)   GF_P  input channels (1..4)
//   GF_HSEG  8-pixel chunks between restarts of the horizontal sliding sums
//   GF_VSEG  rows per work-item in the vertical passes
// Kernel arguments R (radius: window 2R+1) and reflect:
//   reflect 1: OpenCV's BORDER_REFLECT (edge sample repeated, periodic for any
//              R; every window has (2R+1)^2 samples)
//           0: windows truncated at the image border and normalised by their
//              sample count, as in He et al.'s reference code
// (run-time values, so that one build serves every radius and border).
//
// Passes:
//   gf_box_products  horizontal window sums of I, p, I_i*I_j (i<=j), I_i*p_k
//   gf_solve         vertical sums of those, divided by the window size; per pixel
//                    a = (Sigma_I + eps*U)^-1 cov(I, p) by LDL^T, b = mean(p) - a.mean(I)
//   gf_box_h         horizontal window sums of a and b
//   gf_output        vertical means of a and b; q = mean(a).I + mean(b)
//
// Box means are separable sliding sums, O(1) per pixel for any R: a work-item
// sums the window before its segment directly, then slides. Horizontally the
// slide is vectorised over 8 pixels: the differences (entering - leaving
// sample) are prefix-summed inside a float8 and added to the carried sum. A
// sliding float sum drifts with the number of steps; restarting every segment
// bounds the drift. (Compensated sums would be folded away by
// -cl-fast-relaxed-math.)
//
// Layout: inputs and outputs are planar. The horizontal passes write their
// sums as 8-pixel chunks with all planes of a chunk adjacent
// ([y][x/8][plane][8]), so that the vertical passes, which step across rows,
// touch a few pages per row instead of one per plane.

#include "common.h"

#ifndef GF_C
#define GF_C 3
#endif
#ifndef GF_P
#define GF_P 3
#endif
#ifndef GF_HSEG
#define GF_HSEG 8
#endif
#ifndef GF_VSEG
#define GF_VSEG 32
#endif

#ifndef GF_VLOAD
#define GF_VLOAD 0
#endif

#define GF_NII (GF_C * (GF_C + 1) / 2)
#define GF_NIP (GF_C * GF_P)
// Planes of the products pass, in this order:
#define GF_OFF_I 0
#define GF_OFF_P (GF_OFF_I + GF_C)
#define GF_OFF_II (GF_OFF_P + GF_P)
#define GF_OFF_IP (GF_OFF_II + GF_NII)
#define GF_NS (GF_OFF_IP + GF_NIP)
// Planes of a (plane c*P+k is a_ck) then b (P planes).
#define GF_NAB (GF_NIP + GF_P)

// Inputs are clamped to this magnitude so that products and sums stay finite.
#define GF_MAX 1.0e12f

#if DB_CLANG_EXT
#define GF_INLINE inline __attribute__((always_inline))
#else
#define GF_INLINE inline
#endif

// PoCL does not inline its vload/vstore/select/clamp/min/max builtins (each is
// a call), so the hot paths use plain vector loads and ternaries instead.
// (GF_VLOAD=1, set by the host for other OpenCL implementations, uses the builtins.)
#if GF_VLOAD || !DB_CLANG_EXT
#define GF_LD8U(ptr) vload8(0, (ptr))
#define GF_ST8U(ptr, v) vstore8((v), 0, (ptr))
#else
typedef float gf_f8u __attribute__((ext_vector_type(8), aligned(4)));
#define GF_LD8U(ptr) (*(const __global gf_f8u*)(ptr))
#define GF_ST8U(ptr, v) (*(__global gf_f8u*)(ptr) = (v))
#endif
#define GF_MIN(a, b) ((a) < (b) ? (a) : (b))
#define GF_MAX2(a, b) ((a) > (b) ? (a) : (b))

GF_INLINE float gf_clean(float v) {
    v = v > GF_MAX ? GF_MAX : v;
    v = v < -GF_MAX ? -GF_MAX : v;
    return DB_NONFINITE(v) ? 0.0f : v;
}

GF_INLINE float8 gf_clean8(float8 v) {
    const int8 bad = (as_int8(v) & (int8)(0x7f800000)) == (int8)(0x7f800000);
    v = v > (float8)(GF_MAX) ? (float8)(GF_MAX) : v;
    v = v < (float8)(-GF_MAX) ? (float8)(-GF_MAX) : v;
    return bad ? (float8)(0.0f) : v;
}

GF_INLINE float8 gf_from_array(const float* t) {
    return (float8)(t[0], t[1], t[2], t[3], t[4], t[5], t[6], t[7]);
}

// Sample position j (may lie outside [0, n)) -> index to read and its weight.
GF_INLINE int gf_index(int j, int n, int reflect, float* w) {
    if (reflect) {
        *w = 1.0f;
        if (j >= 0 && j < n) return j;
        const int m = 2 * n;
        j %= m;
        if (j < 0) j += m;
        return j < n ? j : m - 1 - j;
    }
    *w = (j >= 0 && j < n) ? 1.0f : 0.0f;
    return j < 0 ? 0 : (j >= n ? n - 1 : j);
}

// 1 / number of samples of the window centred at x on a line of n pixels.
GF_INLINE float gf_inv_count(int x, int n, int R, int reflect) {
    if (reflect) return 1.0f / (float)(2 * R + 1);
    const int lo = GF_MAX2(x - R, 0), hi = GF_MIN(x + R, n - 1);
    return 1.0f / (float)(hi - lo + 1);
}

GF_INLINE float8 gf_inv_count8(int x, int n, int R, int reflect) {
    if (reflect) return (float8)(1.0f / (float)(2 * R + 1));
    const float8 xs = (float8)((float)x) + (float8)(0.0f, 1.0f, 2.0f, 3.0f, 4.0f, 5.0f, 6.0f, 7.0f);
    float8 lo = xs - (float)R, hi = xs + (float)R;
    lo = lo < (float8)(0.0f) ? (float8)(0.0f) : lo;
    hi = hi > (float8)((float)(n - 1)) ? (float8)((float)(n - 1)) : hi;
    const float8 cnt = hi - lo + 1.0f;
    return 1.0f / (cnt < (float8)(1.0f) ? (float8)(1.0f) : cnt);
}

// Inclusive prefix sum across the 8 lanes: within each 4-lane half first (cheap
// in-lane shuffles), then the low half's total added to the high half (one
// cross-lane step; a log-step scan over all 8 lanes measured ~1.3x slower in
// gf_box_products on AVX2).
GF_INLINE float8 gf_scan8(float8 d) {
    float4 lo = d.lo, hi = d.hi;
    lo += (float4)(0.0f, lo.s0, lo.s1, lo.s2);
    hi += (float4)(0.0f, hi.s0, hi.s1, hi.s2);
    lo += (float4)(0.0f, 0.0f, lo.s0, lo.s1);
    hi += (float4)(0.0f, 0.0f, hi.s0, hi.s1);
    hi += lo.s3;
    return (float8)(lo, hi);
}

GF_INLINE float gf_hsum8(float8 v) {
    float4 s = v.lo + v.hi;
    return (s.x + s.y) + (s.z + s.w);
}

// Eight consecutive samples j..j+7 of a row: which to read, and their weights
// (border handling; lanes with lane >= valid get weight 0).
typedef struct {
    int fast;
    int idx[8];
    float w[8];
} gf_taps;

GF_INLINE void gf_taps_make(gf_taps* t, int j, int n, int valid, int reflect) {
    t->fast = (j >= 0 && j + 7 < n && valid >= 8);
    if (t->fast) return;
    for (int i = 0; i < 8; ++i) {
        float w;
        t->idx[i] = gf_index(j + i, n, reflect, &w);
        t->w[i] = i < valid ? w : 0.0f;
    }
}

// Without cleaning: for a and b, which gf_solve has already cleaned.
GF_INLINE float8 gf_taps_load_clean(const gf_taps* t, __global const float* row, int j) {
    if (t->fast) return GF_LD8U(row + j);
    float v[8];
    for (int i = 0; i < 8; ++i) v[i] = t->w[i] * row[t->idx[i]];
    return gf_from_array(v);
}

GF_INLINE float8 gf_taps_load(const gf_taps* t, __global const float* row, int j) {
    if (t->fast) return gf_clean8(GF_LD8U(row + j));
    float v[8];
    for (int i = 0; i < 8; ++i) v[i] = t->w[i] * gf_clean(row[t->idx[i]]);
    return gf_from_array(v);
}

// All GF_NS products of 8 pixels given their guide and input values.
GF_INLINE void gf_products8(const float8* g, const float8* q, float8* v) {
#pragma unroll
    for (int c = 0; c < GF_C; ++c) v[GF_OFF_I + c] = g[c];
#pragma unroll
    for (int k = 0; k < GF_P; ++k) v[GF_OFF_P + k] = q[k];
    int t = GF_OFF_II;
#pragma unroll
    for (int c = 0; c < GF_C; ++c) {
#pragma unroll
        for (int d = c; d < GF_C; ++d) v[t++] = g[c] * g[d];
    }
#pragma unroll
    for (int c = 0; c < GF_C; ++c) {
#pragma unroll
        for (int k = 0; k < GF_P; ++k) v[GF_OFF_IP + c * GF_P + k] = g[c] * q[k];
    }
}

GF_INLINE void gf_load_products8(const gf_taps* t, __global const float* I, __global const float* p,
                                  int row, int j, int n, float8* v) {
    float8 g[GF_C], q[GF_P];
#pragma unroll
    for (int c = 0; c < GF_C; ++c) g[c] = gf_taps_load(t, I + c * n + row, j);
#pragma unroll
    for (int k = 0; k < GF_P; ++k) q[k] = gf_taps_load(t, p + k * n + row, j);
    gf_products8(g, q, v);
}

// Window sums centred at x0 - 1 of the NPL values that `LOADER` yields for 8
// samples (R and reflect come from the enclosing kernel, as in GF_VSLIDE/GF_VINIT).
#define GF_HCARRY(NPL, carry, v, x0, W, LOADER)                                        \
    do {                                                                               \
        float8 acc_[NPL];                                                              \
        _Pragma("unroll") for (int t_ = 0; t_ < (NPL); ++t_) acc_[t_] = 0.0f;          \
        for (int j_ = (x0) - 1 - R; j_ <= (x0) - 1 + R; j_ += 8) {               \
            gf_taps tp_;                                                               \
            gf_taps_make(&tp_, j_, (W), (x0) + R - j_, reflect);                             \
            LOADER(&tp_, j_, v);                                                       \
            _Pragma("unroll") for (int t_ = 0; t_ < (NPL); ++t_) acc_[t_] += v[t_];    \
        }                                                                              \
        _Pragma("unroll") for (int t_ = 0; t_ < (NPL); ++t_) carry[t_] = gf_hsum8(acc_[t_]); \
    } while (0)

// One work-item per row, walking it in 8-pixel chunks and restarting its sums
// every GF_HSEG chunks (few, long-lived work-items: PoCL's per-work-group cost
// is high). Writes hs[y][x/8][GF_NS][8].
__kernel void gf_box_products(__global const float* I, __global const float* p,
                              __global float* hs, int W, int H, int R, int reflect) {
    const int y = get_global_id(0);
    if (y >= H) return;
    const int WC = (W + 7) / 8, n = W * H, row = y * W;
    float8 v[GF_NS], vo[GF_NS];
    float carry[GF_NS];
#define GF_LOAD_PRODUCTS(tp, j, out) gf_load_products8(tp, I, p, row, j, n, out)
    for (int xc = 0; xc < WC; ++xc) {
        const int x = xc * 8;
        if (xc % GF_HSEG == 0) GF_HCARRY(GF_NS, carry, v, x, W, GF_LOAD_PRODUCTS);
        gf_taps ti, to;
        gf_taps_make(&ti, x + R, W, 8, reflect);
        gf_taps_make(&to, x - R - 1, W, 8, reflect);
        gf_load_products8(&ti, I, p, row, x + R, n, v);
        gf_load_products8(&to, I, p, row, x - R - 1, n, vo);
        __global float8* dst = (__global float8*)(hs + (size_t)(y * WC + xc) * (GF_NS * 8));
#pragma unroll
        for (int t = 0; t < GF_NS; ++t) {
            const float8 s = gf_scan8(v[t] - vo[t]) + carry[t];
            carry[t] = s.s7;
            dst[t] = s;
        }
    }
#undef GF_LOAD_PRODUCTS
}

// Horizontal window sums of the GF_NAB planar planes of a and b, as gf_box_products.
// Writes hab[y][x/8][GF_NAB][8].
__kernel void gf_box_h(__global const float* ab, __global float* hab, int W, int H, int R, int reflect) {
    const int y = get_global_id(0);
    if (y >= H) return;
    const int WC = (W + 7) / 8, n = W * H, row = y * W;
    float8 v[GF_NAB];
    float carry[GF_NAB];
#define GF_LOAD_AB(tp, j, out)                                                         \
    _Pragma("unroll") for (int u_ = 0; u_ < GF_NAB; ++u_) out[u_] = gf_taps_load_clean(tp, ab + u_ * n + row, j)
    for (int xc = 0; xc < WC; ++xc) {
        const int x = xc * 8;
        if (xc % GF_HSEG == 0) GF_HCARRY(GF_NAB, carry, v, x, W, GF_LOAD_AB);
        gf_taps ti, to;
        gf_taps_make(&ti, x + R, W, 8, reflect);
        gf_taps_make(&to, x - R - 1, W, 8, reflect);
        __global float8* dst = (__global float8*)(hab + (size_t)(y * WC + xc) * (GF_NAB * 8));
#pragma unroll
        for (int t = 0; t < GF_NAB; ++t) {
            const float8 d = gf_taps_load_clean(&ti, ab + t * n + row, x + R)
                           - gf_taps_load_clean(&to, ab + t * n + row, x - R - 1);
            const float8 s = gf_scan8(d) + carry[t];
            carry[t] = s.s7;
            dst[t] = s;
        }
    }
#undef GF_LOAD_AB
}

// Solves (A + eps*U) x = rhs for GF_P right-hand sides by LDL^T, 8 pixels at a
// time. A is the packed upper triangle (i <= j, row-major), rhs[c*P+k]. The
// pivots of an SPD matrix are at least its smallest eigenvalue, so >= eps; a
// variance is only known to within the rounding of E[I_k^2] - E[I_k]^2, so pivot
// k is floored at eps + GF_VAR_TOL * E[I_k^2] (tiny next to any useful eps, and
// a constant guide with eps = 0 then gives a ~ 0, not rounding noise / 0).
#define GF_VAR_TOL 1.0e-6f
GF_INLINE void gf_ldlt_solve8(const float8* A, const float8* floor, float eps, float8* rhs) {
    float8 L[GF_C][GF_C], d[GF_C], inv[GF_C];
    int t = 0;
#pragma unroll
    for (int i = 0; i < GF_C; ++i) {
#pragma unroll
        for (int j = i; j < GF_C; ++j) L[j][i] = A[t++];
    }
#pragma unroll
    for (int k = 0; k < GF_C; ++k) {
        float8 dk = L[k][k] + eps;
#pragma unroll
        for (int j = 0; j < k; ++j) dk -= L[k][j] * L[k][j] * d[j];
        dk = dk < floor[k] ? floor[k] : dk;
        d[k] = dk;
        inv[k] = 1.0f / dk;
#pragma unroll
        for (int i = k + 1; i < GF_C; ++i) {
            float8 v = L[i][k];
#pragma unroll
            for (int j = 0; j < k; ++j) v -= L[i][j] * L[k][j] * d[j];
            L[i][k] = v * inv[k];
        }
    }
#pragma unroll
    for (int m = 0; m < GF_P; ++m) {
        float8 y[GF_C];
#pragma unroll
        for (int i = 0; i < GF_C; ++i) {
            float8 v = rhs[i * GF_P + m];
#pragma unroll
            for (int j = 0; j < i; ++j) v -= L[i][j] * y[j];
            y[i] = v;
        }
#pragma unroll
        for (int i = GF_C - 1; i >= 0; --i) {
            float8 v = y[i] * inv[i];
#pragma unroll
            for (int j = i + 1; j < GF_C; ++j) v -= L[j][i] * y[j];
            y[i] = v;
        }
#pragma unroll
        for (int i = 0; i < GF_C; ++i) rhs[i * GF_P + m] = y[i];
    }
}

// Stores the lanes of v that fall inside the row (x + lane < W).
GF_INLINE void gf_store8(__global float* dst, int x, int W, float8 v) {
    if (x + 8 <= W) {
        GF_ST8U(dst + x, v);
        return;
    }
    const float t[8] = {v.s0, v.s1, v.s2, v.s3, v.s4, v.s5, v.s6, v.s7};
    for (int i = 0; x + i < W; ++i) dst[x + i] = t[i];
}

GF_INLINE float8 gf_load8_row(__global const float* src, int x, int W) {
    if (x + 8 <= W) return gf_clean8(GF_LD8U(src + x));
    float t[8];
    for (int i = 0; i < 8; ++i) t[i] = x + i < W ? gf_clean(src[x + i]) : 0.0f;
    return gf_from_array(t);
}

// Vertical sliding sum over chunked planes: s += w_in*src[y+R] - w_out*src[y-R-1].
#define GF_VSLIDE(NPL, src, s, y, H, rowpitch)                                        \
    do {                                                                              \
        float wi_, wo_;                                                               \
        const int ii_ = gf_index((y) + R, (H), reflect, &wi_);                              \
        const int io_ = gf_index((y) - R - 1, (H), reflect, &wo_);                          \
        __global const float* ri_ = (src) + (size_t)ii_ * (rowpitch);                 \
        __global const float* ro_ = (src) + (size_t)io_ * (rowpitch);                 \
        _Pragma("unroll") for (int t_ = 0; t_ < (NPL); ++t_)                          \
            s[t_] += wi_ * ((__global const float8*)ri_)[t_] - wo_ * ((__global const float8*)ro_)[t_];                   \
    } while (0)

#define GF_VINIT(NPL, src, s, y0, H, rowpitch)                                        \
    do {                                                                              \
        _Pragma("unroll") for (int t_ = 0; t_ < (NPL); ++t_) s[t_] = 0.0f;            \
        for (int j_ = (y0) - 1 - R; j_ <= (y0) - 1 + R; ++j_) {                 \
            float w_;                                                                 \
            __global const float* r_ = (src) + (size_t)gf_index(j_, (H), reflect, &w_) * (rowpitch); \
            _Pragma("unroll") for (int t_ = 0; t_ < (NPL); ++t_)                      \
                s[t_] += w_ * ((__global const float8*)r_)[t_];                                         \
        }                                                                             \
    } while (0)

// global (8-pixel chunks, row segments).
__kernel void gf_solve(__global const float* hs, __global float* ab, float eps, int W, int H, int R, int reflect) {
    const int xc = get_global_id(0);
    const int y0 = get_global_id(1) * GF_VSEG;
    const int WC = (W + 7) / 8;
    if (xc >= WC || y0 >= H) return;
    const int n = W * H, x = xc * 8, pitch = WC * GF_NS * 8;
    __global const float* col = hs + xc * (GF_NS * 8);
    const float8 icx = gf_inv_count8(x, W, R, reflect);
    float8 s[GF_NS];
    GF_VINIT(GF_NS, col, s, y0, H, pitch);
    const int yn = GF_MIN(H, y0 + GF_VSEG);
    for (int y = y0; y < yn; ++y) {
        GF_VSLIDE(GF_NS, col, s, y, H, pitch);
        const float8 ic = gf_inv_count(y, H, R, reflect) * icx;
        float8 mI[GF_C], mp[GF_P], A[GF_NII], X[GF_NIP];
#pragma unroll
        for (int c = 0; c < GF_C; ++c) mI[c] = s[GF_OFF_I + c] * ic;
#pragma unroll
        for (int m = 0; m < GF_P; ++m) mp[m] = s[GF_OFF_P + m] * ic;
        int t = 0;
#pragma unroll
        for (int c = 0; c < GF_C; ++c) {
#pragma unroll
            for (int d = c; d < GF_C; ++d, ++t) A[t] = s[GF_OFF_II + t] * ic - mI[c] * mI[d];
        }
#pragma unroll
        for (int c = 0; c < GF_C; ++c) {
#pragma unroll
            for (int m = 0; m < GF_P; ++m)
                X[c * GF_P + m] = s[GF_OFF_IP + c * GF_P + m] * ic - mI[c] * mp[m];
        }
        float8 fl[GF_C];
#pragma unroll
        for (int c = 0, u = 0; c < GF_C; u += GF_C - c, ++c)
            fl[c] = eps + 1.0e-20f + GF_VAR_TOL * (s[GF_OFF_II + u] * ic);
        gf_ldlt_solve8(A, fl, eps, X);
        const int row = y * W;
#pragma unroll
        for (int m = 0; m < GF_P; ++m) {
            float8 b = mp[m];
#pragma unroll
            for (int c = 0; c < GF_C; ++c) b -= X[c * GF_P + m] * mI[c];
            gf_store8(ab + (GF_NIP + m) * n + row, x, W, gf_clean8(b));
        }
#pragma unroll
        for (int c = 0; c < GF_NIP; ++c) gf_store8(ab + c * n + row, x, W, gf_clean8(X[c]));
    }
}

// global (8-pixel chunks, row segments).
__kernel void gf_output(__global const float* hab, __global const float* I,
                        __global float* q, int W, int H, int R, int reflect) {
    const int xc = get_global_id(0);
    const int y0 = get_global_id(1) * GF_VSEG;
    const int WC = (W + 7) / 8;
    if (xc >= WC || y0 >= H) return;
    const int n = W * H, x = xc * 8, pitch = WC * GF_NAB * 8;
    __global const float* col = hab + xc * (GF_NAB * 8);
    const float8 icx = gf_inv_count8(x, W, R, reflect);
    float8 s[GF_NAB];
    GF_VINIT(GF_NAB, col, s, y0, H, pitch);
    const int yn = GF_MIN(H, y0 + GF_VSEG);
    for (int y = y0; y < yn; ++y) {
        GF_VSLIDE(GF_NAB, col, s, y, H, pitch);
        const float8 ic = gf_inv_count(y, H, R, reflect) * icx;
        const int row = y * W;
        float8 g[GF_C];
#pragma unroll
        for (int c = 0; c < GF_C; ++c) g[c] = gf_load8_row(I + c * n + row, x, W);
#pragma unroll
        for (int m = 0; m < GF_P; ++m) {
            float8 v = s[GF_NIP + m];
#pragma unroll
            for (int c = 0; c < GF_C; ++c) v += s[c * GF_P + m] * g[c];
            v *= ic;
            const int8 bad = (as_int8(v) & (int8)(0x7f800000)) == (int8)(0x7f800000);
            gf_store8(q + m * n + row, x, W, bad ? (float8)(0.0f) : v);
        }
    }
}

// Guide planes from the G-buffer, in the order normal (3), depth (1),
// position (3), albedo (3), each group present when its GF_G_* define is 1.
// Depth and position are divided by `scale` (the scene extent) so that eps is
// unit-free; position is taken relative to the camera (smaller magnitudes,
// less cancellation in the window variances). Misses (depth 0) give 0.
// global (W, H), one work-item per pixel.
__kernel void gf_guide(__global const float* normal, __global const float* position,
                       __global const float* depth, __global const float* albedo,
                       __global float* guide, int W, int H, float inv_scale,
                       float cx, float cy, float cz) {
    const int x = get_global_id(0), y = get_global_id(1);
    if (x >= W || y >= H) return;
    const int n = W * H, i = y * W + x;
    const float d = depth[i];
    const float hit = d > 0.0f ? 1.0f : 0.0f;
    int c = 0;
#if GF_G_NORMAL
    guide[(c++) * n + i] = normal[i];
    guide[(c++) * n + i] = normal[n + i];
    guide[(c++) * n + i] = normal[2 * n + i];
#endif
#if GF_G_DEPTH
    guide[(c++) * n + i] = d * inv_scale;
#endif
#if GF_G_POSITION
    guide[(c++) * n + i] = hit * (position[i] - cx) * inv_scale;
    guide[(c++) * n + i] = hit * (position[n + i] - cy) * inv_scale;
    guide[(c++) * n + i] = hit * (position[2 * n + i] - cz) * inv_scale;
#endif
#if GF_G_ALBEDO
    guide[(c++) * n + i] = albedo[i];
    guide[(c++) * n + i] = albedo[n + i];
    guide[(c++) * n + i] = albedo[2 * n + i];
#endif
}
