// BMFR: blockwise multi-order feature regression (Koskela et al., ACM TOG 2019).
//
// Layout of the block matrix A: block b, column c, row r at ((b * NC) + c) * BP + r, so each
// column's rows are contiguous and one work-item factors one block with vectorisable loops.
// Columns: NF feature columns (canonical order: constant, normal xyz, position xyz,
// position^2 xyz, depth, albedo rgb; each group compiled in by F_* flags) then 3 colour columns.
//
// Compile-time defines (set by denoisers/bmfr.py):
//   W, H        image size          BS   block edge (16/32/64)     NBX, NBY  block grid size
//   NF          feature columns     SCALED_MASK  bit c: column c is shifted/scaled per block
//   NOISE_MASK  bit c: column c gets the stochastic regularisation noise
//   F_CONSTANT F_NORMAL F_POSITION F_POSITION2 F_DEPTH F_ALBEDO  feature groups (0/1)
//
// Built with -cl-fast-relaxed-math: every input is finite (sanitised by stages.cl) and clamped
// here to magnitudes whose squares and block sums stay finite; the only non-finite tests are
// integer bit tests, which fast math cannot fold away.

#include "common.h"

// Unaligned 8-float loads and stores as plain dereferences of an under-aligned float8: PoCL
// calls vload8/vstore8 (and select) out of line (docs/PERFORMANCE.md). Other compilers get
// vload8/vstore8 (common.h, DB_CLANG_EXT).
#if DB_CLANG_EXT
typedef float8 __attribute__((aligned(4))) float8u_;
#define VLD8(p) (*(const global float8u_*)(p))
#define VST8(v, p) (*(global float8u_*)(p) = (v))
#else
#define VLD8(p) vload8(0, (p))
#define VST8(v, p) vstore8((v), 0, (p))
#endif

#define BP (BS * BS)
#define NC (NF + 3)
#define N (W * H)

// Magnitude limits: POS_MAX^2 * BP and COL_MAX^2 * BP stay far below FLT_MAX.
#define POS_MAX 1.0e9f
#define COL_MAX 1.0e15f

static inline bool is_finite_bits(float x) {
    return (as_uint(x) & 0x7f800000u) != 0x7f800000u;
}

// Mirror an index into [0, n) repeating the edge pixel, as the authors do (-1 -> 0,
// n -> n-1), but valid at any distance (period 2n) so tiny images work too.
static inline int mirror_index(int i, int n) {
    int p = 2 * n;
    i %= p;
    if (i < 0) i += p;
    return i < n ? i : p - 1 - i;
}

// 32-bit integer hash (lowbias32, C. Wellons), chained over pixel, feature and frame.
static inline uint hash32(uint x) {
    x ^= x >> 16; x *= 0x7feb352du;
    x ^= x >> 15; x *= 0x846ca68bu;
    x ^= x >> 16;
    return x;
}

// Plain selects: PoCL's fmin/fmax are out-of-line calls that block vectorisation.
#define MINF(a, b) ((a) < (b) ? (a) : (b))
#define MAXF(a, b) ((a) > (b) ? (a) : (b))

static inline float hsum8(float8 v) {
    float4 h = v.lo + v.hi;
    float2 q = h.lo + h.hi;
    return q.x + q.y;
}

static inline float clampf(float v, float lim) { return MINF(MAXF(v, -lim), lim); }
static inline float8 clampf8(float8 v, float lim) { return MINF(MAXF(v, (float8)(-lim)), (float8)(lim)); }

static inline uint8 hash32_8(uint8 x) {
    x ^= x >> 16; x *= 0x7feb352du;
    x ^= x >> 15; x *= 0x846ca68bu;
    x ^= x >> 16;
    return x;
}

// The noise-free feature vector of image pixel i.
static inline void pixel_features(float *f, int i,
                                  const global float *normal, const global float *position,
                                  const global float *depth, const global float *albedo) {
    int k = 0;
#if F_CONSTANT
    f[k++] = 1.0f;
#endif
#if F_NORMAL
    f[k++] = clampf(normal[i], 1.0f);
    f[k++] = clampf(normal[i + N], 1.0f);
    f[k++] = clampf(normal[i + 2 * N], 1.0f);
#endif
#if F_POSITION || F_POSITION2
    float px = clampf(position[i], POS_MAX);
    float py = clampf(position[i + N], POS_MAX);
    float pz = clampf(position[i + 2 * N], POS_MAX);
#endif
#if F_POSITION
    f[k++] = px; f[k++] = py; f[k++] = pz;
#endif
#if F_POSITION2
    f[k++] = px * px; f[k++] = py * py; f[k++] = pz * pz;
#endif
#if F_DEPTH
    f[k++] = clampf(depth[i], POS_MAX);
#endif
#if F_ALBEDO
    f[k++] = clampf(albedo[i], COL_MAX);
    f[k++] = clampf(albedo[i + N], COL_MAX);
    f[k++] = clampf(albedo[i + 2 * N], COL_MAX);
#endif
}

// The same features for 8 consecutive pixels whose G-buffer values are already loaded.
static inline void features8(float8 *f, const float8 *nrm, const float8 *pos, float8 dep, const float8 *alb) {
    int k = 0;
#if F_CONSTANT
    f[k++] = (float8)(1.0f);
#endif
#if F_NORMAL
    for (int c = 0; c < 3; ++c) f[k++] = clampf8(nrm[c], 1.0f);
#endif
#if F_POSITION
    for (int c = 0; c < 3; ++c) f[k++] = clampf8(pos[c], POS_MAX);
#endif
#if F_POSITION2
    for (int c = 0; c < 3; ++c) { float8 p = clampf8(pos[c], POS_MAX); f[k++] = p * p; }
#endif
#if F_DEPTH
    f[k++] = clampf8(dep, POS_MAX);
#endif
#if F_ALBEDO
    for (int c = 0; c < 3; ++c) f[k++] = clampf8(alb[c], COL_MAX);
#endif
}

// Load 8 consecutive pixels of each G-buffer plane (contiguous, or mirrored by index).
#define LOAD_GBUFFER8(LD)                                                            \
    float8 nrm[3], pos[3], alb[3], dep = 0.0f;                                        \
    for (int c = 0; c < 3; ++c) {                                                     \
        nrm[c] = (F_NORMAL) ? LD(normal + c * N) : (float8)0.0f;                       \
        pos[c] = (F_POSITION || F_POSITION2) ? LD(position + c * N) : (float8)0.0f;    \
        alb[c] = (F_ALBEDO) ? LD(albedo + c * N) : (float8)0.0f;                       \
    }                                                                                 \
    if (F_DEPTH) dep = LD(depth);

static inline float8 gather8(const global float *plane, int rowbase, const int *xs) {
    return (float8)(plane[rowbase + xs[0]], plane[rowbase + xs[1]], plane[rowbase + xs[2]],
                    plane[rowbase + xs[3]], plane[rowbase + xs[4]], plane[rowbase + xs[5]],
                    plane[rowbase + xs[6]], plane[rowbase + xs[7]]);
}

// The authors' per-block scaling: shift by the block minimum, divide by the range if it
// exceeds 1. Returns the multiplier; the scaled value is (v - mn) * scale_of(mn, mx).
static inline float scale_of(float mn, float mx) {
    float r = mx - mn;
    return r > 1.0f ? 1.0f / r : 1.0f;
}

// Mirror for indices less than one image size out of range (the common case, branch-light);
// farther indices (images smaller than the grid margin) take the general path.
static inline int mirror_near(int i, int n) {
    if (i < 0) i = -1 - i;
    else if (i >= n) i = 2 * n - 1 - i;
    return (i >= 0 && i < n) ? i : mirror_index(i, n);
}

// Gather one block row's BS (mirrored) pixels, 8 at a time, write their raw feature and
// colour values into the block's columns and fold them into the running min/max.
static inline void gather_row(const global float *restrict illum,
                              const global float *restrict normal,
                              const global float *restrict position,
                              const global float *restrict depth,
                              const global float *restrict albedo,
                              global float *restrict blk, const int x0, const int y, const int ry,
                              float8 *mn, float8 *mx) {
    const int rowbase = mirror_near(y, H) * W;
    global float *dst = blk + ry * BS;
    const bool interior = x0 >= 0 && x0 + BS <= W;
    for (int q = 0; q < BS; q += 8) {
        float8 f[NF], col[3];
        if (interior) {
#define LD_ROW(plane) VLD8((plane) + rowbase + x0 + q)
            LOAD_GBUFFER8(LD_ROW)
            features8(f, nrm, pos, dep, alb);
            for (int c = 0; c < 3; ++c) col[c] = LD_ROW(illum + c * N);
#undef LD_ROW
        } else {
            int xs[8];
            for (int t = 0; t < 8; ++t) xs[t] = mirror_near(x0 + q + t, W);
#define LD_MIR(plane) gather8((plane), rowbase, xs)
            LOAD_GBUFFER8(LD_MIR)
            features8(f, nrm, pos, dep, alb);
            for (int c = 0; c < 3; ++c) col[c] = LD_MIR(illum + c * N);
#undef LD_MIR
        }
        for (int c = 0; c < NF; ++c) {
            VST8(f[c], dst + c * BP + q);
            if ((SCALED_MASK >> c) & 1) { mn[c] = MINF(mn[c], f[c]); mx[c] = MAXF(mx[c], f[c]); }
        }
        for (int c = 0; c < 3; ++c) VST8(MINF(col[c], (float8)(COL_MAX)), dst + (NF + c) * BP + q);
    }
}

static inline float hmin8(float8 v) {
    float4 a = MINF(v.lo, v.hi);
    float2 b = MINF(a.lo, a.hi);
    return MINF(b.x, b.y);
}

static inline float hmax8(float8 v) {
    float4 a = MAXF(v.lo, v.hi);
    float2 b = MAXF(a.lo, a.hi);
    return MAXF(b.x, b.y);
}

// One work-item per block: gather the block (mirrored at the image border) into its columns
// while tracking the min/max of the scaled columns, then, on the still-cached block, apply
// the per-block scaling and add the stochastic regularisation noise.
kernel void bmfr_features(const global float *restrict illum,
                          const global float *restrict normal,
                          const global float *restrict position,
                          const global float *restrict depth,
                          const global float *restrict albedo,
                          global float *restrict A,
                          global float *restrict minmax,
                          const int ox, const int oy, const uint frame, const float eps) {
    const int b = get_global_id(0);
    if (b >= NBX * NBY) return;
    const int x0 = ox + (b % NBX) * BS, y0 = oy + (b / NBX) * BS;
    global float *blk = A + (size_t)b * NC * BP;
    float8 mn[NF], mx[NF];
    for (int c = 0; c < NF; ++c) { mn[c] = (float8)(FLT_MAX); mx[c] = (float8)(-FLT_MAX); }  // no Inf under fast math
    for (int ry = 0; ry < BS; ++ry)
        gather_row(illum, normal, position, depth, albedo, blk, x0, y0 + ry, ry, mn, mx);

    const uint pix0 = (uint)b * BP;
    const uint8 lane = (uint8)(0, 1, 2, 3, 4, 5, 6, 7);
    for (int c = 0; c < NF; ++c) {
        const bool scaled = (SCALED_MASK >> c) & 1;
        const bool noised = (NOISE_MASK >> c) & 1;
        if (!scaled && !noised) continue;
        global float8 *col8 = (global float8 *)(blk + c * BP);
        float lo = 0.0f, inv = 1.0f;
        if (scaled) {
            lo = hmin8(mn[c]);
            const float hi = hmax8(mx[c]);
            minmax[(b * NF + c) * 2 + 0] = lo;
            minmax[(b * NF + c) * 2 + 1] = hi;
            inv = scale_of(lo, hi);
        }
        if (noised) {
            const uint ch = hash32(c * 0x9e3779b9u + hash32(frame + 0x632be5abu));
            for (int r = 0; r < BP / 8; ++r) {
                const uint8 h = hash32_8(((uint8)(pix0 + 8 * r) + lane) ^ ch);
                const float8 u = convert_float8(as_int8(h >> 8)) * (2.0f / 16777216.0f) - 1.0f;
                col8[r] = (col8[r] - lo) * inv + eps * u;
            }
        } else {
            for (int r = 0; r < BP / 8; ++r) col8[r] = (col8[r] - lo) * inv;
        }
    }
}

// Dot product of two CH-row chunk columns with four independent accumulators: one
// accumulator would make every step wait for the previous FMA's latency.
static inline float dot_chunk(const global float8 *x, const global float8 *y) {
    float8 d0 = 0.0f, d1 = 0.0f, d2 = 0.0f, d3 = 0.0f;
    for (int i = 0; i < CH / 8; i += 4) {
        d0 += x[i] * y[i];
        d1 += x[i + 1] * y[i + 1];
        d2 += x[i + 2] * y[i + 2];
        d3 += x[i + 3] * y[i + 3];
    }
    return hsum8((d0 + d1) + (d2 + d3));
}

// y -= s * x over a chunk column, returning the dot product of the updated y with z.
static inline float update_dot(global float8 *y, const global float8 *x, const float s, const global float8 *z) {
    float8 d0 = 0.0f, d1 = 0.0f, d2 = 0.0f, d3 = 0.0f;
    for (int i = 0; i < CH / 8; i += 4) {
        const float8 y0 = y[i] - s * x[i], y1 = y[i + 1] - s * x[i + 1];
        const float8 y2 = y[i + 2] - s * x[i + 2], y3 = y[i + 3] - s * x[i + 3];
        y[i] = y0; y[i + 1] = y1; y[i + 2] = y2; y[i + 3] = y3;
        d0 += y0 * z[i]; d1 += y1 * z[i + 1]; d2 += y2 * z[i + 2]; d3 += y3 * z[i + 3];
    }
    return hsum8((d0 + d1) + (d2 + d3));
}

// One work-item per block: Householder QR of the BP x NC matrix [T+N | zR zG zB], with the
// three colour columns transformed by the same reflectors (so they end up holding Q^T z),
// then back substitution R alpha = (Q^T z)[0:NF] per channel.
//
// The rows are folded in CH-row chunks (sequential TSQR): each chunk is stacked under the
// current NC-column R and reduced by NF Householder reflectors of that stacked matrix. The
// reflector for column k touches only row k of R and the chunk's rows, so a chunk's data stays
// in L1 for all its reflectors instead of every reflector streaming the whole 1024-row block.
// The resulting R and Q^T z equal those of one Householder QR of the whole block (up to row
// signs), so the weights are the same least-squares solution.
//
// weights: (b * 3 + ch) * NF + k. diag: |R_kk|. status: 1 when R is numerically singular or a
// weight is non-finite; then the weights are zeroed and the weighted sum uses the input colour.
kernel void bmfr_fit(global float *restrict A,
                     global float *restrict weights,
                     global float *restrict diag,
                     global int *restrict status) {
    const int b = get_global_id(0);
    if (b >= NBX * NBY) return;
    global float *a = A + (size_t)b * NC * BP;
    float R[NF][NC];
    for (int k = 0; k < NF; ++k)
        for (int j = 0; j < NC; ++j) R[k][j] = 0.0f;

    for (int r0 = 0; r0 < BP; r0 += CH) {
        // dots[j] = c_k . c_j for the next reflector k (c = this chunk's columns). Each pass
        // that applies reflector k to column j also accumulates column j's dot product with
        // the already-updated column k+1, so every column is streamed once per reflector.
        float dots[NC];
        const global float8 *c0 = (const global float8 *)(a + r0);
        for (int j = 0; j < NC; ++j) dots[j] = dot_chunk(c0, (const global float8 *)(a + j * BP + r0));
        for (int k = 0; k < NF; ++k) {
            global float8 *ck = (global float8 *)(a + k * BP + r0);
            const float rkk = R[k][k];
            const float nrm = sqrt(dots[k] + rkk * rkk);
            // Reflector of x = (R_kk, chunk column k); sign against cancellation (Golub & Van
            // Loan, Alg. 5.1.1), |v|^2 in the cancellation-free form 2 |x| (|x| + |x_0|).
            const float alpha = rkk > 0.0f ? -nrm : nrm;
            const float v0 = rkk - alpha;
            const float vn2 = 2.0f * nrm * (nrm + fabs(rkk));
            // A zero column gives the identity reflector (LAPACK's tau = 0) and R_kk = 0.
            const float tau = vn2 > 0.0f ? 2.0f / vn2 : 0.0f;
            R[k][k] = alpha;
            if (k + 1 < NC) {
                global float8 *cn = ck + BP / 8;  // column k+1: updated first, then the next v
                const float sn = (dots[k + 1] + v0 * R[k][k + 1]) * tau;
                R[k][k + 1] -= sn * v0;
                dots[k + 1] = update_dot(cn, ck, sn, cn);
                for (int j = k + 2; j < NC; ++j) {
                    global float8 *cj = (global float8 *)(a + j * BP + r0);
                    const float s = (dots[j] + v0 * R[k][j]) * tau;
                    R[k][j] -= s * v0;
                    dots[j] = update_dot(cj, ck, s, cn);
                }
            }
        }
    }

    float rdiag[NF];
    for (int k = 0; k < NF; ++k) rdiag[k] = R[k][k];

    // Singular to float precision: |R_kk| below 1e-5 of the largest diagonal entry.
    float dmax = 0.0f;
    for (int k = 0; k < NF; ++k) dmax = MAXF(dmax, fabs(rdiag[k]));
    int bad = 0;
    for (int k = 0; k < NF; ++k) {
        diag[b * NF + k] = fabs(rdiag[k]);
        if (!(fabs(rdiag[k]) > 1.0e-5f * dmax)) bad = 1;
    }

    float w[3][NF];
    for (int ch = 0; ch < 3; ++ch) {
        for (int k = NF - 1; k >= 0; --k) {
            float s = R[k][NF + ch];
            for (int j = k + 1; j < NF; ++j) s -= R[k][j] * w[ch][j];
            w[ch][k] = bad ? 0.0f : s / rdiag[k];
            if (!is_finite_bits(w[ch][k])) bad = 1;
        }
    }
    for (int ch = 0; ch < 3; ++ch)
        for (int k = 0; k < NF; ++k)
            weights[(b * 3 + ch) * NF + k] = bad ? 0.0f : w[ch][k];
    status[b] = bad;
}

// One work-item per image row, walking the row's blocks left to right so that every plane is
// streamed contiguously: for each pixel, the weighted sum of its block's noise-free,
// identically scaled features, clamped at 0. Blocks whose fit broke down, or a non-finite
// sum, fall back to the input colour (clamped like the fit's colour columns).
kernel void bmfr_weighted_sum(const global float *restrict illum,
                              const global float *restrict normal,
                              const global float *restrict position,
                              const global float *restrict depth,
                              const global float *restrict albedo,
                              const global float *restrict weights,
                              const global float *restrict minmax,
                              const global int *restrict status,
                              global float *restrict out,
                              const int ox, const int oy) {
    const int y = get_global_id(0);
    if (y >= H) return;
    const int rowbase = y * W;
    const int by = (y - oy) / BS;
    for (int bx = 0; bx < NBX; ++bx) {
        const int x0 = ox + bx * BS;
        if (x0 >= W || x0 + BS <= 0) continue;
        const int b = by * NBX + bx;
        const bool bad = status[b] != 0;
        float w[3][NF], lo[NF], sc[NF];
        for (int c = 0; c < NF; ++c) {
            for (int ch = 0; ch < 3; ++ch) w[ch][c] = weights[(b * 3 + ch) * NF + c];
            const bool scaled = (SCALED_MASK >> c) & 1;
            lo[c] = scaled ? minmax[(b * NF + c) * 2] : 0.0f;
            sc[c] = scaled ? scale_of(lo[c], minmax[(b * NF + c) * 2 + 1]) : 1.0f;
        }
        if (x0 >= 0 && x0 + BS <= W) {
            for (int q = 0; q < BS; q += 8) {
                const int i = rowbase + x0 + q;
#define LD_ROW(plane) VLD8((plane) + i)
                LOAD_GBUFFER8(LD_ROW)
#undef LD_ROW
                float8 f[NF];
                features8(f, nrm, pos, dep, alb);
                float8 s[3] = {0.0f, 0.0f, 0.0f};
                for (int c = 0; c < NF; ++c) {
                    const float8 fc = (f[c] - lo[c]) * sc[c];
                    for (int ch = 0; ch < 3; ++ch) s[ch] += w[ch][c] * fc;
                }
                for (int ch = 0; ch < 3; ++ch) {
                    const float8 in = MINF(VLD8(illum + ch * N + i), (float8)(COL_MAX));
                    const int8 fin = (as_int8(s[ch]) & 0x7f800000) != 0x7f800000;
                    const float8 r = MAXF(s[ch], (float8)(0.0f));
                    VST8(bad ? in : (fin ? r : in), out + ch * N + i);  // ?: on vectors: select by lane
                }
            }
        } else {
            const int xa = x0 < 0 ? -x0 : 0, xb = x0 + BS > W ? W - x0 : BS;
            for (int rx = xa; rx < xb; ++rx) {
                const int i = rowbase + x0 + rx;
                float f[NF];
                pixel_features(f, i, normal, position, depth, albedo);
                float s[3] = {0.0f, 0.0f, 0.0f};
                for (int c = 0; c < NF; ++c) {
                    const float fc = (f[c] - lo[c]) * sc[c];
                    for (int ch = 0; ch < 3; ++ch) s[ch] += w[ch][c] * fc;
                }
                for (int ch = 0; ch < 3; ++ch)
                    out[ch * N + i] = (bad || !is_finite_bits(s[ch])) ? MINF(illum[ch * N + i], COL_MAX)
                                                                      : MAXF(s[ch], 0.0f);
            }
        }
    }
}
