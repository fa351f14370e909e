// Helpers shared by the denoisers' kernels. Device images are planar float32:
// channel c of an image with n pixels starts at c*n, each plane row-major.
//
// Speed on PoCL (CPU), measured at 1280x720: PoCL vectorises a work-group
// across work-items only through plain arithmetic, casts, bit operations and
// ?: selects. Builtins such as fmin/fmax/min/max/clamp/fabs/floor/rint/dot/
// mix/select/sqrt/vload3 become scalar calls, 5-30x slower than the macros
// below; loops with a run-time trip count or not unrolled also stop the
// vectoriser, and so do early returns. Hence the DB_* macros.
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

#define DB_MIN(a, b) ((a) < (b) ? (a) : (b))
#define DB_MAX(a, b) ((a) > (b) ? (a) : (b))
#define DB_CLAMP(v, lo, hi) DB_MIN(DB_MAX((v), (lo)), (hi))
#define DB_ABS(a) ((a) < 0.0f ? -(a) : (a))
// floor() for |v| < 2^31, as an int.
#define DB_FLOORI(v) ((int)(v) - ((v) < (float)(int)(v) ? 1 : 0))

// Kernels are built with -cl-fast-relaxed-math, which lets the compiler assume
// no NaN/Inf and fold isnan()/isinf() away; an exponent bit test survives it.
#define DB_NONFINITE(v) ((as_uint(v) & 0x7f800000u) == 0x7f800000u)
// The same on raw bits (uint loads vectorise where as_uint on loaded floats may not).
#define DB_BITS_NONFINITE(u) (((u) & 0x7f800000u) == 0x7f800000u)
#define DB_BITS_FINITE_OR_ZERO(u) (DB_BITS_NONFINITE(u) ? 0.0f : as_float(u))

// Smallest albedo divided by in demodulation; the same term multiplies in
// remodulation, so remodulate(demodulate(c)) == c. All-zero albedo (primary
// misses, pure emitters) uses 1: those pixels pass through.
// Largest radiance kept by sanitising (core/conventions.py RADIANCE_MAX, passed to every build by
// denoisers/cl.py): squares and 1024-term sums of demodulated values (<= DB_RADIANCE_MAX / eps) stay
// finite in float32.
#ifndef DB_RADIANCE_MAX
#error "DB_RADIANCE_MAX is defined by the build (denoisers/cl.py)"
#endif
#define DB_ALBEDO_TERM(a, eps) ((a) > (eps) ? (a) : (eps))
// Per-channel demodulation terms; an all-zero albedo (a miss) is not demodulated.
// One definition for demodulation and remodulation, so they stay exact inverses.
#define DB_DEMOD_TERMS(ar, ag, ab, eps, tr, tg, tb) \
    const int miss_ = ((ar) == 0.0f) & ((ag) == 0.0f) & ((ab) == 0.0f); \
    const float tr = miss_ ? 1.0f : DB_ALBEDO_TERM(ar, eps); \
    const float tg = miss_ ? 1.0f : DB_ALBEDO_TERM(ag, eps); \
    const float tb = miss_ ? 1.0f : DB_ALBEDO_TERM(ab, eps);

// Temporal reuse: one definition for the shared stages (stages.cl) and SVGF's own
// accumulation (svgf.cl).
// A previous-frame tap passes when it was a hit and is close in squared world position
// and squared normal distance (Koskela et al. 2019): e*, m* the differences.
#define DB_TAP_OK(pd, e0, e1, e2, m0, m1, m2, pos_limit, normal_limit) \
    (((pd) > 0.0f) & ((e0) * (e0) + (e1) * (e1) + (e2) * (e2) < (pos_limit)) & \
     ((m0) * (m0) + (m1) * (m1) + (m2) * (m2) < (normal_limit)))
// SVGF's depth test (Schied et al. 2017): |z_prev - z| <= depth_limit * (fwidth(z) + depth_eps).
// fwidth(z): per axis the smaller one-sided |z - z_nb| to a hit neighbour, so that the jump
// at a silhouette does not count; the larger of the two axes (Falcor's max(|ddx z|, |ddy z|)).
// zl..zd: the neighbours' depths, hl..hd: 1 where the neighbour exists.
#define DB_DZ_NONE 1e30f
#define DB_DZ_SIDE(z, zn, has) (((has) & ((zn) > 0.0f)) ? DB_ABS((z) - (zn)) : DB_DZ_NONE)
#define DB_DZ_AXIS(z, za, ha, zb, hb) DB_MIN(DB_DZ_SIDE(z, za, ha), DB_DZ_SIDE(z, zb, hb))
#define DB_DZ_OR_0(g) ((g) < DB_DZ_NONE ? (g) : 0.0f)
#define DB_DEPTH_TOLERANCE(z, zl, hl, zr, hr, zu, hu, zd, hd, depth_limit, depth_eps) \
    ((depth_limit) * (DB_MAX(DB_DZ_OR_0(DB_DZ_AXIS(z, zl, hl, zr, hr)), \
                             DB_DZ_OR_0(DB_DZ_AXIS(z, zu, hu, zd, hd))) + (depth_eps)))
#define DB_DEPTH_OK(zq, z, tol) (DB_ABS((zq) - (z)) <= (tol))
// History length: the sampled length rounded, 0 when no history was accepted.
#define DB_HISTORY_LENGTH(hl, ok) ((ok) ? (float)DB_FLOORI((hl) + 0.5f) : 0.0f)
// New-sample weight a = max(1/(n+1), alpha_min), declared as `a`. A rejected history gives
// exactly a = 1 by a select (vector division is rcp + Newton, not exact): no ghosting. The
// division stays outside the ?: (in an arm it becomes a branch).
#define DB_HISTORY_ALPHA(a, len, alpha_min) \
    const float a##_rcp = 1.0f / ((len) + 1.0f); \
    const float a = (len) > 0.0f ? DB_MAX(a##_rcp, (alpha_min)) : 1.0f;

#endif
