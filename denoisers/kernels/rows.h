// Row-segment kernels (stages.cl): work-item (gx, y) handles pixels
// [gx*seg, min(gx*seg + seg, W)) of row y in a plain loop; see stages.cl.
#ifndef DENOISEBENCH_ROWS_H
#define DENOISEBENCH_ROWS_H
#include "common.h"

#define LOAD3(p, i, n, a, b, c) { a = (p)[i]; b = (p)[(i) + (n)]; c = (p)[(i) + 2 * (n)]; }
#define STORE3(p, i, n, a, b, c) { (p)[i] = (a); (p)[(i) + (n)] = (b); (p)[(i) + 2 * (n)] = (c); }

#define ROW_BEGIN \
    const int y = get_global_id(1); \
    const int xbeg = get_global_id(0) * seg, xend = DB_MIN(xbeg + seg, W); \
    if (y >= H) return; \
    const int n = W * H;
// Forced: the cost model rejects the scalarised taps, which measured faster anyway.
#define ROW_LOOP _Pragma("clang loop vectorize(enable) vectorize_width(8)") \
    for (int x = xbeg, i = y * W + xbeg; x < xend; ++x, ++i)

#endif
