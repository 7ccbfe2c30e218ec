/* PMC-ER-E seeds: camera paths traced through given raster positions (the regeneration pools).
 *
 * pmc_seed: records one complete path per position into the given slots (camera_path.h explains the
 *   candidate choice): header f = e_k / P(k) (rgb energy), energy = lum(f) = W.
 * pmc_seed_deposit: the same paths' full path-tracing estimates splatted at their own pixels (used
 *   for pool positions left when the render ends: each was owed its expected energy; see docs/pmc.md).
 */
#include "integrators/camera_path.h"
#include "film.h"
#include "pmc/path.h"

__kernel void pmc_seed(SCENE_PARAMS, uint seed, ulong id_offset, const __global float2 *positions,
                       const __global int *slots, int n, __global PathVertex *verts, __global PathHeader *hdr,
                       __global uint *ray_count) {
    SceneData s = scene_bind(SCENE_ARGS);
    int i = get_global_id(0);
    if (i >= n) return;
    int slot = slots[i];
    float2 pos = positions[i];
    ulong path_id = id_offset + (ulong)i;
    PathRecorder rec;
    rec.verts = verts + (size_t)slot * MAX_PATH_VERTICES;
    rec.rng = rng_init(seed, RNG_PURPOSE_SEED, path_id, 0u);
    uint rays = 0;
    trace_camera_path(&s, pos.x, pos.y, seed, path_id, &rays, &rec);
    PathHeader h;
    h.pixel_x = pos.x; h.pixel_y = pos.y;
    h.pool = 0; h.R = 1.0f; h.pad0 = 0; h.pad1 = 0;
    if (rec.chosen_n > 0 && rec.W > 0.0f && isfinite(rec.W)) {
        if (rec.chosen_nee) rec.verts[rec.chosen_n - 1] = rec.light_vtx;
        float3 f = rec.chosen_e * (rec.W / luminance(rec.chosen_e));
        h.f = (float4)(f, rec.W);
        h.energy = rec.W;
        h.n_vertices = rec.chosen_n;
    } else {
        h.f = (float4)(0.0f);
        h.energy = 0.0f;
        h.n_vertices = 0;
    }
    hdr[slot] = h;
    ray_count[slot] += rays;
}

__kernel void pmc_seed_deposit(SCENE_PARAMS, uint seed, ulong id_offset, const __global float2 *positions,
                               int n, float scale, __global float4 *splat) {
    SceneData s = scene_bind(SCENE_ARGS);
    int i = get_global_id(0);
    if (i >= n) return;
    float2 pos = positions[i];
    uint rays = 0;
    float3 L = trace_camera_path(&s, pos.x, pos.y, seed, id_offset + (ulong)i, &rays, 0);
    if (all_finite3(L)) splat_add(splat, camera->width, camera->height, pos.x, pos.y, L * scale);
}

/* copy whole paths (vertices and header) src[slot] -> dst[slot] for the listed slots */
__kernel void pmc_copy_paths(const __global PathVertex *src_v, const __global PathHeader *src_h,
                             __global PathVertex *dst_v, __global PathHeader *dst_h,
                             const __global int *slots, int n) {
    int i = get_global_id(0);
    if (i >= n) return;
    int slot = slots[i];
    PathHeader h = src_h[slot];
    dst_h[slot] = h;
    size_t base = (size_t)slot * MAX_PATH_VERTICES;
    for (int j = 0; j < h.n_vertices; ++j) dst_v[base + j] = src_v[base + j];
}
