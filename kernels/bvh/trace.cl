/* Ray-casting kernels over the BVH, for the tests and benchmarks (the integrators call
 * bvh_closest_hit / bvh_any_hit from their own kernels).
 *   ray_o[i] = (origin, tmin), ray_d[i] = (direction, tmax)
 *   trace_closest: hit_out[i] = (t, u, v, as_float(prim)); prim = -1 and t = tmax on a miss
 *   trace_any:     occluded[i] = 1 if any hit with tmin < t < tmax, else 0
 * With -D BVH_STATS, trace_closest_stats / trace_any_stats also write (node visits, packets tested)
 * per ray to stats[i]. */
#include "bvh/traverse.h"

__kernel void trace_closest(BVH_PARAMS, const __global float4 *ray_o, const __global float4 *ray_d,
                            __global float4 *hit_out, int n) {
    int i = get_global_id(0);
    if (i >= n) return;
    float4 o = ray_o[i], d = ray_d[i];
    TriHit h;
    bvh_closest_hit(BVH_ARGS, o.xyz, d.xyz, o.w, d.w, &h);
    hit_out[i] = (float4)(h.t, h.u, h.v, as_float(h.prim));
}

__kernel void trace_any(BVH_PARAMS, const __global float4 *ray_o, const __global float4 *ray_d,
                        __global int *occluded, int n) {
    int i = get_global_id(0);
    if (i >= n) return;
    float4 o = ray_o[i], d = ray_d[i];
    occluded[i] = bvh_any_hit(BVH_ARGS, o.xyz, d.xyz, o.w, d.w) ? 1 : 0;
}

#ifdef BVH_STATS
__kernel void trace_closest_stats(BVH_PARAMS, const __global float4 *ray_o, const __global float4 *ray_d,
                                  __global float4 *hit_out, __global int2 *stats, int n) {
    int i = get_global_id(0);
    if (i >= n) return;
    float4 o = ray_o[i], d = ray_d[i];
    TriHit h;
    BvhStats st = {0, 0};
    bvh_closest_hit_stats(BVH_ARGS, o.xyz, d.xyz, o.w, d.w, &h, &st);
    hit_out[i] = (float4)(h.t, h.u, h.v, as_float(h.prim));
    stats[i] = (int2)(st.nodes, st.packets);
}

__kernel void trace_any_stats(BVH_PARAMS, const __global float4 *ray_o, const __global float4 *ray_d,
                              __global int *occluded, __global int2 *stats, int n) {
    int i = get_global_id(0);
    if (i >= n) return;
    float4 o = ray_o[i], d = ray_d[i];
    BvhStats st = {0, 0};
    occluded[i] = bvh_any_hit_stats(BVH_ARGS, o.xyz, d.xyz, o.w, d.w, &st) ? 1 : 0;
    stats[i] = (int2)(st.nodes, st.packets);
}
#endif
