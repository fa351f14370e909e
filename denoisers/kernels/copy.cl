// The roofline's reference (harness/bench.py): a plain copy, one work-item per
// chunk in a loop vectorised as the shared stages' row loops are.
__kernel void copy(const int chunk, __global const float* restrict src, __global float* restrict dst) {
    const int beg = get_global_id(0) * chunk;
#pragma clang loop vectorize(enable) vectorize_width(8)
    for (int i = beg; i < beg + chunk; ++i) dst[i] = src[i];
}
