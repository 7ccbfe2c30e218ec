/* Sampling routines, GGX microfacet distribution and Fresnel terms.
 *
 * Local frames have z along the (shading) normal. Formulas and sources: docs/bsdf.md.
 *  - cosine hemisphere: Shirley-Chiu concentric disk map + Malley's method;
 *  - uniform triangle: Heitz 2019, "A low-distortion map between triangle and square";
 *  - GGX: Trowbridge-Reitz / Walter et al. 2007; visible normals: Heitz 2018, "Sampling the GGX
 *    distribution of visible normals" (JCGT 7(4)); Smith Lambda of Heitz 2014;
 *  - Fresnel: exact unpolarised dielectric (pbrt-v4 FrDielectric) and conductor (pbrt-v3
 *    FrConductor closed form of the complex Fresnel equations).
 */
#ifndef PYRENDER_PMC_SAMPLING_H
#define PYRENDER_PMC_SAMPLING_H

#include "common/math.h"

/* ---- disk / hemisphere ------------------------------------------------ */

/* Shirley-Chiu concentric map of [0,1)^2 onto the unit disk (area preserving). */
inline float2 sample_concentric_disk(float2 u) {
    float2 o = 2.0f * u - (float2)(1.0f, 1.0f);
    if (o.x == 0.0f && o.y == 0.0f) return (float2)(0.0f, 0.0f);
    float r, theta;
    if (fabs(o.x) > fabs(o.y)) {
        r = o.x;
        theta = (PI_F / 4.0f) * (o.y / o.x);
    } else {
        r = o.y;
        theta = (PI_F / 2.0f) - (PI_F / 4.0f) * (o.x / o.y);
    }
    return r * (float2)(cos(theta), sin(theta));
}

/* Cosine-weighted direction on the upper (z >= 0) hemisphere of the local frame. */
inline float3 sample_cosine_hemisphere(float2 u) {
    float2 d = sample_concentric_disk(u);
    float z = safe_sqrt(1.0f - d.x * d.x - d.y * d.y);
    return (float3)(d.x, d.y, z);
}

/* Its solid-angle pdf: max(cos_theta, 0) / pi. */
inline float pdf_cosine_hemisphere(float cos_theta) { return fmax(cos_theta, 0.0f) * INV_PI_F; }

/* ---- triangle --------------------------------------------------------- */

/* Uniform barycentrics (b1, b2) on a triangle: the point is (1 - b1 - b2) p0 + b1 p1 + b2 p2
 * (the (u, v) convention of Moller-Trumbore). Heitz 2019 low-distortion map; pdf = 1 / area. */
inline float2 sample_uniform_triangle(float2 u) {
    float b1, b2;
    if (u.y > u.x) {
        b1 = 0.5f * u.x;
        b2 = u.y - b1;
    } else {
        b2 = 0.5f * u.y;
        b1 = u.x - b2;
    }
    return (float2)(b1, b2);
}

/* ---- GGX (isotropic Trowbridge-Reitz) ---------------------------------- */

#define GGX_ALPHA_MIN 1.0e-4f

/* Normal distribution D(m) (normalised: integral of D(m) cos(theta_m) dm over the hemisphere = 1).
 * m_local unit, 0 below the horizon. */
inline float ggx_D(float3 m_local, float alpha) {
    float cz = m_local.z;
    if (cz <= 0.0f) return 0.0f;
    float a2 = alpha * alpha;
    float t = cz * cz * (a2 - 1.0f) + 1.0f;  /* = cos^2 (a^2 + tan^2) */
    return a2 / (PI_F * t * t);
}

/* Smith Lambda for the GGX distribution: (-1 + sqrt(1 + alpha^2 tan^2 theta)) / 2. */
inline float ggx_lambda(float3 w_local, float alpha) {
    float z2 = w_local.z * w_local.z;
    if (z2 <= 0.0f) return FLT_BIG;
    float s2 = fmax(w_local.x * w_local.x + w_local.y * w_local.y, 0.0f);
    float a2t2 = alpha * alpha * s2 / z2;
    return 0.5f * (sqrt(1.0f + a2t2) - 1.0f);
}

/* Smith masking G1(w) = 1 / (1 + Lambda(w)) (the sign test chi+(w.m / w.n) is the caller's). */
inline float ggx_G1(float3 w_local, float alpha) { return 1.0f / (1.0f + ggx_lambda(w_local, alpha)); }

/* Height-correlated Smith masking-shadowing G2(wo, wi) = 1 / (1 + Lambda(wo) + Lambda(wi)). */
inline float ggx_G2(float3 wo_local, float3 wi_local, float alpha) {
    return 1.0f / (1.0f + ggx_lambda(wo_local, alpha) + ggx_lambda(wi_local, alpha));
}

/* Visible normal m ~ D_wo(m) = G1(wo) max(0, wo.m) D(m) / wo.z (Heitz 2018, isotropic case).
 * wo_local must lie in the upper hemisphere (wo_local.z > 0). */
inline float3 sample_ggx_vndf(float3 wo_local, float alpha, float2 u) {
    float3 vh = normalize((float3)(alpha * wo_local.x, alpha * wo_local.y, wo_local.z));
    float lensq = vh.x * vh.x + vh.y * vh.y;
    float3 t1 = lensq > 0.0f ? (float3)(-vh.y, vh.x, 0.0f) * rsqrt(lensq) : (float3)(1.0f, 0.0f, 0.0f);
    float3 t2 = cross(vh, t1);
    float r = sqrt(u.x);
    float phi = 2.0f * PI_F * u.y;
    float p1 = r * cos(phi);
    float p2 = r * sin(phi);
    float s = 0.5f * (1.0f + vh.z);
    p2 = (1.0f - s) * safe_sqrt(1.0f - p1 * p1) + s * p2;
    float3 nh = p1 * t1 + p2 * t2 + safe_sqrt(1.0f - p1 * p1 - p2 * p2) * vh;
    return normalize((float3)(alpha * nh.x, alpha * nh.y, fmax(1.0e-7f, nh.z)));
}

/* Density of sample_ggx_vndf's m, per unit solid angle of m: G1(wo) max(0, wo.m) D(m) / wo.z. */
inline float ggx_pdf_vndf(float3 wo_local, float3 m_local, float alpha) {
    if (wo_local.z <= 0.0f) return 0.0f;
    float wm = dot(wo_local, m_local);
    if (wm <= 0.0f) return 0.0f;
    return ggx_G1(wo_local, alpha) * wm * ggx_D(m_local, alpha) / wo_local.z;
}

/* ---- Fresnel ---------------------------------------------------------- */

/* Exact unpolarised Fresnel reflectance of a smooth dielectric interface. cos_i is measured
 * against the normal on the incident side when positive; eta = n_t / n_i for that side (pbrt-v4
 * convention: a negative cos_i means incidence from the other side, and eta is inverted).
 * Total internal reflection returns 1. */
inline float fresnel_dielectric(float cos_i, float eta) {
    cos_i = clamp(cos_i, -1.0f, 1.0f);
    if (cos_i < 0.0f) {
        eta = 1.0f / eta;
        cos_i = -cos_i;
    }
    /* cos_t^2 = 1 - (1 - cos_i^2) / eta^2, written without the cancellation at grazing angles */
    float cos2_t = (cos_i * cos_i + (eta * eta - 1.0f)) / (eta * eta);
    if (cos2_t <= 0.0f) return 1.0f;
    float cos_t = sqrt(cos2_t);
    float r_parl = (eta * cos_i - cos_t) / (eta * cos_i + cos_t);
    float r_perp = (cos_i - eta * cos_t) / (cos_i + eta * cos_t);
    return 0.5f * (r_parl * r_parl + r_perp * r_perp);
}

/* Exact unpolarised Fresnel reflectance of a conductor with complex IOR eta + i k (relative to the
 * outside medium), per channel. |cos_i| is used (conductors are two-sided). */
inline float3 fresnel_conductor(float cos_i, float3 eta, float3 k) {
    float c = clamp(fabs(cos_i), 0.0f, 1.0f);
    float c2 = c * c;
    float s2 = 1.0f - c2;
    float3 eta2 = eta * eta, k2 = k * k;
    float3 t0 = eta2 - k2 - (float3)(s2);
    float3 a2b2 = sqrt(fmax(t0 * t0 + 4.0f * eta2 * k2, (float3)(0.0f)));
    float3 t1 = a2b2 + (float3)(c2);
    float3 a = sqrt(fmax(0.5f * (a2b2 + t0), (float3)(0.0f)));
    float3 t2 = 2.0f * c * a;
    float3 rs = (t1 - t2) / fmax(t1 + t2, (float3)(1.0e-30f));
    float3 t3 = c2 * a2b2 + (float3)(s2 * s2);
    float3 t4 = t2 * s2;
    /* t3 + t4 = 0 only at normal incidence with a2b2 = 0, where rp = rs */
    float3 rp_ratio = select((t3 - t4) / (t3 + t4), (float3)(1.0f), isequal(t3 + t4, (float3)(0.0f)));
    float3 rp = rs * rp_ratio;
    return clamp(0.5f * (rp + rs), (float3)(0.0f), (float3)(1.0f));
}

#endif
