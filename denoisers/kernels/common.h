// Helpers shared by the denoisers' kernels. Device images are planar float32:
// channel c of an image with n pixels starts at c*n, each plane row-major.
//
// Speed on PoCL (CPU), measured at 1280x720: PoCL vectorises a work-group
// across work-items only through plain arithmetic, casts, bit operations and
// ?: selects. Builtins such as fmin/fmax/min/max/clamp/fabs/floor/rint/dot/
// mix/select/sqrt/vload3 become scalar calls, 5-30x slower than the macros
// below; loops with a run-time trip count or not unrolled also stop the
// vectoriser, and so do early returns (DB_GUARD compiles away when the range
// is exact). Hence the DB_* macros.
// Kernels with data-dependent loads (gathers) stay scalar under the
// work-group vectoriser; one work-item per row looping over x with
// `#pragma clang loop vectorize(enable) vectorize_width(8)` vectorises them
// (2-4x faster; see ROW_LOOP in stages.cl).
#ifndef DENOISEBENCH_COMMON_H
#define DENOISEBENCH_COMMON_H

// Clang extensions used on the hot paths: under-aligned vector typedefs, ext_vector_type and
// always_inline (PoCL and most vendor compilers are clang-based). Any other OpenCL 1.2 compiler,
// or a build with DB_PORTABLE=1 (DENOISEBENCH_CL_PORTABLE=1), gets vloadN/vstoreN and plain inline.
#ifndef DB_PORTABLE
#define DB_PORTABLE 0
#endif
#if defined(__clang__) && !DB_PORTABLE
#define DB_CLANG_EXT 1
#else
#define DB_CLANG_EXT 0
#endif
#define DB_CAT_(a, b) a##b
#define DB_CAT(a, b) DB_CAT_(a, b)

#ifndef DB_EXACT
#define DB_EXACT 0
#endif
// Launches with global size == image size need no bounds test.
#if DB_EXACT
#define DB_GUARD(x, y, W, H)
#else
#define DB_GUARD(x, y, W, H) if ((x) >= (W) || (y) >= (H)) return;
#endif

#define DB_MIN(a, b) ((a) < (b) ? (a) : (b))
#define DB_MAX(a, b) ((a) > (b) ? (a) : (b))
#define DB_CLAMP(v, lo, hi) DB_MIN(DB_MAX((v), (lo)), (hi))
#define DB_ABS(a) ((a) < 0.0f ? -(a) : (a))
// floor() for |v| < 2^31, as an int.
#define DB_FLOORI(v) ((int)(v) - ((v) < (float)(int)(v) ? 1 : 0))

// Kernels are built with -cl-fast-relaxed-math, which lets the compiler assume
// no NaN/Inf and fold isnan()/isinf() away; an exponent bit test survives it.
#define DB_NONFINITE(v) ((as_uint(v) & 0x7f800000u) == 0x7f800000u)
#define DB_FINITE_OR_ZERO(v) (DB_NONFINITE(v) ? 0.0f : (v))
// The same on raw bits (uint loads vectorise where as_uint on loaded floats may not).
#define DB_BITS_NONFINITE(u) (((u) & 0x7f800000u) == 0x7f800000u)
#define DB_BITS_FINITE_OR_ZERO(u) (DB_BITS_NONFINITE(u) ? 0.0f : as_float(u))

// Smallest albedo divided by in demodulation; the same term multiplies in
// remodulation, so remodulate(demodulate(c)) == c. All-zero albedo (primary
// misses, pure emitters) uses 1: those pixels pass through.
// Largest radiance kept by sanitising: squares and 1024-term sums of demodulated values
// (<= DB_RADIANCE_MAX / eps) stay finite in float32.
#define DB_RADIANCE_MAX 1e12f
// "No neighbour" in the one-sided depth differences of SVGF's depth test.
#define DB_DZ_NONE 1e30f
#define DB_ALBEDO_TERM(a, eps) ((a) > (eps) ? (a) : (eps))
// Per-channel demodulation terms; an all-zero albedo (a miss) is not demodulated.
// One definition for demodulation and remodulation, so they stay exact inverses.
#define DB_DEMOD_TERMS(ar, ag, ab, eps, tr, tg, tb) \
    const int miss_ = ((ar) == 0.0f) & ((ag) == 0.0f) & ((ab) == 0.0f); \
    const float tr = miss_ ? 1.0f : DB_ALBEDO_TERM(ar, eps); \
    const float tg = miss_ ? 1.0f : DB_ALBEDO_TERM(ag, eps); \
    const float tb = miss_ ? 1.0f : DB_ALBEDO_TERM(ab, eps);

#endif
