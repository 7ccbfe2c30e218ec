/* Probe kernels for the statistical tests of common/sampling.h, common/rng.h and bsdf/bsdf.h
 * (tests/test_sampling.py, tests/test_bsdf.py, tests/test_rng.py). float3 values travel as float4. */
#include "common/types.h"
#include "common/math.h"
#include "common/rng.h"
#include "common/sampling.h"
#include "bsdf/bsdf.h"

/* ---- rng ---- */

__kernel void philox_kat(__global const uint4 *ctr, __global const uint2 *key, __global uint4 *out) {
    size_t i = get_global_id(0);
    out[i] = philox4x32_10(ctr[i], key[i]);
}

/* n_calls consecutive rng_next4 outputs of stream (seed, purpose, path_base + gid, step) */
__kernel void rng_stream(uint seed, uint purpose, ulong path_base, uint step, int n_calls,
                         __global float4 *out) {
    size_t i = get_global_id(0);
    Rng r = rng_init(seed, purpose, path_base + (ulong)i, step);
    for (int c = 0; c < n_calls; ++c) out[i * (size_t)n_calls + c] = rng_next4(&r);
}

/* ---- sampling routines ---- */

__kernel void cosine_samples(uint seed, __global float4 *out) {
    size_t i = get_global_id(0);
    Rng r = rng_init(seed, RNG_PURPOSE_TEST, (ulong)i, 0u);
    float4 u = rng_next4(&r);
    float3 w = sample_cosine_hemisphere(u.xy);
    out[i] = (float4)(w, pdf_cosine_hemisphere(w.z));
}

__kernel void triangle_samples(uint seed, __global float2 *out) {
    size_t i = get_global_id(0);
    Rng r = rng_init(seed, RNG_PURPOSE_TEST, (ulong)i, 0u);
    float4 u = rng_next4(&r);
    out[i] = sample_uniform_triangle(u.xy);
}

/* visible-normal samples m for a local wo; out.w = ggx_pdf_vndf(wo, m) */
__kernel void vndf_samples(uint seed, float4 wo, float alpha, __global float4 *out) {
    size_t i = get_global_id(0);
    Rng r = rng_init(seed, RNG_PURPOSE_TEST, (ulong)i, 0u);
    float4 u = rng_next4(&r);
    float3 m = sample_ggx_vndf(wo.xyz, alpha, u.xy);
    out[i] = (float4)(m, ggx_pdf_vndf(wo.xyz, m, alpha));
}

/* out[i] = (D(m), G1(m as a direction), Lambda, pdf_vndf(wo, m)) */
__kernel void ggx_terms(__global const float4 *m, float4 wo, float alpha, __global float4 *out) {
    size_t i = get_global_id(0);
    float3 v = m[i].xyz;
    out[i] = (float4)(ggx_D(v, alpha), ggx_G1(v, alpha), ggx_lambda(v, alpha), ggx_pdf_vndf(wo.xyz, v, alpha));
}

__kernel void fresnel_probe(__global const float *cos_i, float eta_d, float4 eta, float4 k, __global float4 *out) {
    size_t i = get_global_id(0);
    float3 fc = fresnel_conductor(cos_i[i], eta.xyz, k.xyz);
    out[i] = (float4)(fc, fresnel_dielectric(cos_i[i], eta_d));
}

/* ---- bsdf ---- */

/* frame[0] = wo, frame[1] = ns, frame[2] = ng. Per sample 16 floats:
 * wi.xyz, pdf, weight.xyz, ok, lobe, delta, bsdf_pdf(wi), bsdf_eval(wi).xyz, is_delta, 0 */
__kernel void bsdf_samples(__global const Material *mats, int mat, __global const float4 *frame, int mode,
                           uint seed, uint step, __global float *out) {
    size_t i = get_global_id(0);
    Material mat_copy = mats[mat];  /* the BSDF API takes private copies (textures override albedo) */
    const Material *m = &mat_copy;
    Rng r = rng_init(seed, RNG_PURPOSE_BSDF, (ulong)i, step);
    float4 u = rng_next4(&r);
    float3 wo = frame[0].xyz, ns = frame[1].xyz, ng = frame[2].xyz;
    BsdfSample s;
    bool ok = bsdf_sample(m, wo, ns, ng, u.xyz, mode, &s);
    __global float *o = out + 16 * i;
    o[0] = s.wi.x; o[1] = s.wi.y; o[2] = s.wi.z; o[3] = s.pdf_solid_angle;
    o[4] = s.weight.x; o[5] = s.weight.y; o[6] = s.weight.z; o[7] = ok ? 1.0f : 0.0f;
    o[8] = (float)s.lobe; o[9] = (float)s.delta;
    float p = 0.0f;
    float3 f = (float3)(0.0f);
    if (ok) {
        p = bsdf_pdf(m, wo, s.wi, ns, ng);
        f = bsdf_eval(m, wo, s.wi, ns, ng, mode);
    }
    o[10] = p; o[11] = f.x; o[12] = f.y; o[13] = f.z;
    o[14] = bsdf_is_delta(m) ? 1.0f : 0.0f; o[15] = 0.0f;
}

/* per-item wo, wi with a shared ns, ng: out[i] = (bsdf_eval.xyz, bsdf_pdf) */
__kernel void bsdf_eval_pdf(__global const Material *mats, int mat, __global const float4 *wo,
                            __global const float4 *wi, float4 ns, float4 ng, int mode, __global float4 *out) {
    size_t i = get_global_id(0);
    Material mat_copy = mats[mat];  /* the BSDF API takes private copies (textures override albedo) */
    const Material *m = &mat_copy;
    float3 f = bsdf_eval(m, wo[i].xyz, wi[i].xyz, ns.xyz, ng.xyz, mode);
    float p = bsdf_pdf(m, wo[i].xyz, wi[i].xyz, ns.xyz, ng.xyz);
    out[i] = (float4)(f, p);
}

/* per-item wo, ns, ng: out[2i] = (wi, ok), out[2i+1] = (throughput, 0) */
__kernel void specular_probe(__global const Material *mats, int mat, __global const float4 *wo,
                             __global const float4 *ns, __global const float4 *ng, int lobe, int mode,
                             __global float4 *out) {
    size_t i = get_global_id(0);
    float3 wi = (float3)(0.0f), tp = (float3)(0.0f);
    Material m = mats[mat];
    bool ok = specular_bounce(&m, wo[i].xyz, ns[i].xyz, ng[i].xyz, lobe, mode, &wi, &tp);
    out[2 * i] = (float4)(wi, ok ? 1.0f : 0.0f);
    out[2 * i + 1] = (float4)(tp, 0.0f);
}
