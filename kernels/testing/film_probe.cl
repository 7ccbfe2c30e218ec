/* Test-only: splat n records (x, y, value) into a splat film with float atomics. */
#include "film.h"

__kernel void splat_records(__global float4 *splat, int width, int height,
                            const __global float4 *records /* x, y, value, unused */, int n) {
    int i = get_global_id(0);
    if (i >= n) return;
    float4 r = records[i];
    splat_add(splat, width, height, r.x, r.y, (float3)(r.z, 2.0f * r.z, -r.z));
}
