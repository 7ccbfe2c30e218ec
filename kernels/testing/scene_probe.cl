/* Test-only probes of the scene device functions (light sampling, camera mapping, connect). */
#include "scene.h"

/* n light samples: out[i] = (p.xyz, pdf_area), idx[i] = light index */
__kernel void probe_sample_light(SCENE_PARAMS, uint seed, int n, __global float4 *out, __global int *idx) {
    SceneData s = scene_bind(SCENE_ARGS);
    int i = get_global_id(0);
    if (i >= n) return;
    Rng r = rng_init(seed, RNG_PURPOSE_TEST, (ulong)i, 0u);
    float4 u = rng_next4(&r);
    LightSample ls;
    if (sample_light(&s, u.xyz, &ls)) {
        out[i] = (float4)(ls.p, ls.pdf_area);
        idx[i] = ls.light;
        if (fabs(light_pdf_area(&s, ls.light) - ls.pdf_area) > 1e-6f * ls.pdf_area) idx[i] = -2;
    } else {
        out[i] = (float4)(0.0f);
        idx[i] = -1;
    }
}

/* raster (x, y) -> camera_direction -> a point at distance t -> camera_project: (x', y', importance, ok) */
__kernel void probe_camera_roundtrip(SCENE_PARAMS, const __global float4 *xyt, int n, __global float4 *out) {
    SceneData s = scene_bind(SCENE_ARGS);
    int i = get_global_id(0);
    if (i >= n) return;
    float4 q = xyt[i];
    float3 d = normalize(camera_direction(s.camera, q.x, q.y));
    float3 p = s.camera->origin.xyz + q.z * d;
    float x, y, imp;
    bool ok = camera_project(s.camera, p, &x, &y, &imp);
    out[i] = (float4)(x, y, imp, ok ? 1.0f : 0.0f);
}
