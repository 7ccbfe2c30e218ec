/* Films.
 *  - The per-pixel film: sum and sum of squares of the per-sample estimates, per channel, plus (in
 *    sum.w) the count of non-finite samples, dropped as zero (pt.cl; the host knows the sample count). Each pixel is written by exactly one work-item per launch, so the same seed gives a
 *    bitwise-equal image on the same device.
 *  - The splat film: deposits at arbitrary pixels (light tracing, energy redistribution) by float
 *    atomic add (kernels/common/atomics.h). Concurrent adds land in an unspecified order, so images
 *    from the same seed are equal up to the order of float summation, not bitwise.
 * Layout of both: float4 per pixel, row-major, row 0 at the top; per-pixel film .w: non-finite sample
 * count (sum), unused (sum2); splat film .w unused.
 */
#ifndef PYRENDER_PMC_FILM_H
#define PYRENDER_PMC_FILM_H

#include "common/atomics.h"

/* the row-major index of the pixel that holds raster point (x, y) of a width x height film, -1 outside it */
inline int raster_pixel(int width, int height, float x, float y) {
    int ix = (int)floor(x), iy = (int)floor(y);
    if (ix < 0 || iy < 0 || ix >= width || iy >= height) return -1;
    return iy * width + ix;
}

inline void splat_add(__global float4 *splat, int width, int height, float x, float y, float3 v) {
    int pix = raster_pixel(width, height, x, y);
    if (pix < 0) return;
    volatile __global float *p = (volatile __global float *)&splat[pix];
    atomic_add_float(p + 0, v.x);
    atomic_add_float(p + 1, v.y);
    atomic_add_float(p + 2, v.z);
}

#endif
