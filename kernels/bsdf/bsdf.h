/* BSDFs: sampling, evaluation and pdfs of the materials of common/types.h.
 *
 * Conventions (docs/bsdf.md has the formulas and sources):
 *  - all vectors are world space and unit length; wo points from the surface toward the previous
 *    vertex, wi toward the next one; ns is the shading normal, ng the geometric normal. They are
 *    NOT flipped by the caller.
 *  - the geometric side of wo is s = sign(dot(wo, ng)); the local frame uses n = s * ns.
 *    Reflection needs wi on the geometric side of wo, refraction the other side (no light leaks),
 *    and for the non-delta lobes both wo and wi in the upper shading hemisphere of n (this keeps
 *    diffuse and conductor reciprocal under shading normals).
 *  - bsdf_eval returns f (no cosine). In TRANSPORT_IMPORTANCE mode it returns the adjoint BSDF
 *    including Veach's shading-normal correction |wo.ns| |wi.ng| / (|wo.ng| |wi.ns|), so the caller
 *    always multiplies by |dot(wi, ns)|, in both modes.
 *  - MAT_DIFFUSE: two-sided Lambertian albedo / pi.
 *    MAT_MIRROR: two-sided ideal reflection about ns, throughput albedo.
 *    MAT_DIELECTRIC: smooth, outside where dot(wo, ng) > 0, eta = ior entering, 1 / ior leaving;
 *      reflect with probability F, refract with 1 - F (TIR: reflect with probability 1); tint albedo
 *      on both lobes; radiance mode scales refraction by 1 / eta^2 (eta of the side entered).
 *    MAT_CONDUCTOR: two-sided rough GGX, D G2 F / (4 |cos o| |cos i|), G2 height-correlated Smith,
 *      F exact conductor Fresnel at wo.m (eta, k); sampled by visible normals, pdf D_wo(m) / (4 wo.m).
 *      albedo is not used.
 *    MAT_NULL_BSDF: reflects nothing (sampling fails, f = pdf = 0), not a delta.
 */
#ifndef PYRENDER_PMC_BSDF_H
#define PYRENDER_PMC_BSDF_H

#include "common/types.h"
#include "common/math.h"
#include "common/sampling.h"

#define TRANSPORT_RADIANCE   0  /* camera paths */
#define TRANSPORT_IMPORTANCE 1  /* light paths (adjoint BSDF: no 1/eta^2 radiance scaling at refraction, shading-normal correction per Veach) */
#define BSDF_LOBE_REFLECT 0
#define BSDF_LOBE_REFRACT 1

typedef struct {
    float3 wi;
    float3 weight;          /* f * |dot(wi, ns)| / pdf ; for a delta lobe: the lobe's throughput divided by its selection probability */
    float  pdf_solid_angle; /* solid-angle pdf of wi; for delta lobes the discrete lobe-selection probability */
    int    lobe;            /* BSDF_LOBE_REFLECT or BSDF_LOBE_REFRACT */
    int    delta;           /* 1 when sampled from a Dirac delta lobe */
} BsdfSample;

/* ---- helpers ----------------------------------------------------------- */

inline float bsdf_side(float3 w, float3 ng) { return dot(w, ng) >= 0.0f ? 1.0f : -1.0f; }

inline float3 bsdf_reflect(float3 w, float3 n) { return 2.0f * dot(w, n) * n - w; }

/* Refraction of w (pointing away from the surface on the side of n, cos_i = dot(w, n) > 0) into
 * the other side, eta = n_t / n_i. False on total internal reflection. */
inline bool bsdf_refract(float3 w, float3 n, float eta, float3 *wt) {
    float cos_i = dot(w, n);
    float cos2_t = (cos_i * cos_i + (eta * eta - 1.0f)) / (eta * eta);
    if (cos2_t <= 0.0f) return false;
    float cos_t = sqrt(cos2_t);
    *wt = normalize(-w / eta + (cos_i / eta - cos_t) * n);
    return true;
}

/* Veach's adjoint shading-normal correction |wo.ns| |wi.ng| / (|wo.ng| |wi.ns|) (importance only). */
inline float bsdf_shading_correction(float3 wo, float3 wi, float3 ns, float3 ng, int mode) {
    if (mode != TRANSPORT_IMPORTANCE) return 1.0f;
    float den = fabs(dot(wo, ng)) * fabs(dot(wi, ns));
    if (den <= 0.0f) return 0.0f;
    return fabs(dot(wo, ns)) * fabs(dot(wi, ng)) / den;
}

bool bsdf_is_delta(const Material *m) {
    return m->type == MAT_MIRROR || m->type == MAT_DIELECTRIC;
}

/* ---- rough conductor (local frame helpers) ------------------------------ */

/* f (no cosine) of the GGX conductor for local wo, wi (both z > 0). */
inline float3 conductor_f_local(const Material *m, float3 wo_l, float3 wi_l) {
    float alpha = fmax(m->alpha, GGX_ALPHA_MIN);
    float3 h = wo_l + wi_l;
    float hl = length(h);
    if (hl <= 0.0f) return (float3)(0.0f);
    h /= hl;
    float D = ggx_D(h, alpha);
    float G = ggx_G2(wo_l, wi_l, alpha);
    float3 F = fresnel_conductor(dot(wo_l, h), m->eta.xyz, m->k.xyz);
    return m->albedo.xyz * F * (D * G / (4.0f * wo_l.z * wi_l.z));  /* albedo = the scene's tint (default 1) */
}

inline float conductor_pdf_local(const Material *m, float3 wo_l, float3 wi_l) {
    float alpha = fmax(m->alpha, GGX_ALPHA_MIN);
    float3 h = wo_l + wi_l;
    float hl = length(h);
    if (hl <= 0.0f) return 0.0f;
    h /= hl;
    float wh = dot(wo_l, h);
    if (wh <= 0.0f) return 0.0f;
    return ggx_pdf_vndf(wo_l, h, alpha) / (4.0f * wh);
}

/* Shared validity test of the non-delta reflection lobes: wi on wo's geometric side and both in the
 * upper shading hemisphere of n = s ns. Writes the oriented shading normal. */
inline bool bsdf_reflect_valid(float3 wo, float3 wi, float3 ns, float3 ng, float3 *n) {
    float s = bsdf_side(wo, ng);
    *n = s * ns;
    return dot(wo, ng) * s > 0.0f && dot(wi, ng) * s > 0.0f && dot(wo, *n) > 0.0f && dot(wi, *n) > 0.0f;
}

/* ---- evaluation --------------------------------------------------------- */

float3 bsdf_eval(const Material *m, float3 wo, float3 wi, float3 ns, float3 ng, int mode) {
    if (m->type != MAT_DIFFUSE && m->type != MAT_CONDUCTOR) return (float3)(0.0f);
    float3 n;
    if (!bsdf_reflect_valid(wo, wi, ns, ng, &n)) return (float3)(0.0f);
    float3 f;
    if (m->type == MAT_DIFFUSE) {
        f = m->albedo.xyz * INV_PI_F;
    } else {
        float3 t, b;
        make_basis(n, &t, &b);
        f = conductor_f_local(m, to_local(wo, n, t, b), to_local(wi, n, t, b));
    }
    return f * bsdf_shading_correction(wo, wi, ns, ng, mode);
}

float bsdf_pdf(const Material *m, float3 wo, float3 wi, float3 ns, float3 ng) {
    if (m->type != MAT_DIFFUSE && m->type != MAT_CONDUCTOR) return 0.0f;
    float3 n;
    if (!bsdf_reflect_valid(wo, wi, ns, ng, &n)) return 0.0f;
    if (m->type == MAT_DIFFUSE) return pdf_cosine_hemisphere(dot(wi, n));
    float3 t, b;
    make_basis(n, &t, &b);
    return conductor_pdf_local(m, to_local(wo, n, t, b), to_local(wi, n, t, b));
}

/* ---- delta lobes -------------------------------------------------------- */

/* Throughput of a given delta lobe, NOT divided by any selection probability:
 * mirror reflect: albedo; dielectric reflect: F albedo; refract: (1 - F) albedo (/ eta^2 in radiance
 * mode); times the shading-normal correction in importance mode. Also returns the probability with
 * which bsdf_sample picks this lobe (F, 1 - F or 1). */
inline bool specular_lobe(const Material *m, float3 wo, float3 ns, float3 ng, int lobe, int mode,
                          float3 *wi, float3 *throughput, float *select_pdf) {
    float s = bsdf_side(wo, ng);
    if (dot(wo, ng) == 0.0f) return false;
    float3 n = s * ns;
    float cos_o = dot(wo, n);
    if (cos_o <= 0.0f) return false;
    float3 w;
    float3 tp;
    float sel;
    if (m->type == MAT_MIRROR) {
        if (lobe != BSDF_LOBE_REFLECT) return false;
        w = normalize(bsdf_reflect(wo, n));
        tp = m->albedo.xyz;
        sel = 1.0f;
    } else if (m->type == MAT_DIELECTRIC) {
        float eta = s > 0.0f ? m->ior : 1.0f / m->ior;
        float F = fresnel_dielectric(cos_o, eta);
        if (lobe == BSDF_LOBE_REFLECT) {
            w = normalize(bsdf_reflect(wo, n));
            tp = m->albedo.xyz * F;
            sel = F;
        } else {
            if (F >= 1.0f) return false;
            if (!bsdf_refract(wo, n, eta, &w)) return false;
            float scale = (mode == TRANSPORT_RADIANCE) ? 1.0f / (eta * eta) : 1.0f;
            tp = m->albedo.xyz * ((1.0f - F) * scale);
            sel = 1.0f - F;
        }
    } else {
        return false;
    }
    float side_i = dot(w, ng) * s;
    if (lobe == BSDF_LOBE_REFLECT ? side_i <= 0.0f : side_i >= 0.0f) return false;
    *wi = w;
    *throughput = tp * bsdf_shading_correction(wo, w, ns, ng, mode);
    *select_pdf = sel;
    return true;
}

bool specular_bounce(const Material *m, float3 wo, float3 ns, float3 ng, int lobe, int mode,
                     float3 *wi, float3 *throughput) {
    float sel;
    return specular_lobe(m, wo, ns, ng, lobe, mode, wi, throughput, &sel);
}

/* ---- sampling ----------------------------------------------------------- */

bool bsdf_sample(const Material *m, float3 wo, float3 ns, float3 ng, float3 u, int mode, BsdfSample *s) {
    s->wi = (float3)(0.0f);
    s->weight = (float3)(0.0f);
    s->pdf_solid_angle = 0.0f;
    s->lobe = BSDF_LOBE_REFLECT;
    s->delta = 0;
    int type = m->type;
    if (type == MAT_MIRROR || type == MAT_DIELECTRIC) {
        int lobe = BSDF_LOBE_REFLECT;
        if (type == MAT_DIELECTRIC) {
            float side = bsdf_side(wo, ng);
            float eta = side > 0.0f ? m->ior : 1.0f / m->ior;
            float F = fresnel_dielectric(dot(wo, side * ns), eta);
            lobe = (u.x < F) ? BSDF_LOBE_REFLECT : BSDF_LOBE_REFRACT;
        }
        float3 wi, tp;
        float sel;
        if (!specular_lobe(m, wo, ns, ng, lobe, mode, &wi, &tp, &sel) || sel <= 0.0f) return false;
        s->wi = wi;
        s->weight = tp / sel;
        s->pdf_solid_angle = sel;
        s->lobe = lobe;
        s->delta = 1;
        return true;
    }
    if (type != MAT_DIFFUSE && type != MAT_CONDUCTOR) return false;
    float sd = bsdf_side(wo, ng);
    float3 n = sd * ns;
    if (dot(wo, ng) == 0.0f || dot(wo, n) <= 0.0f) return false;
    float3 t, b;
    make_basis(n, &t, &b);
    float3 wo_l = to_local(wo, n, t, b);
    float3 wi_l;
    if (type == MAT_DIFFUSE) {
        wi_l = sample_cosine_hemisphere(u.xy);
    } else {
        float alpha = fmax(m->alpha, GGX_ALPHA_MIN);
        float3 mh = sample_ggx_vndf(wo_l, alpha, u.xy);
        wi_l = bsdf_reflect(wo_l, mh);
    }
    if (wi_l.z <= 0.0f) return false;
    float3 wi = normalize(to_world(wi_l, n, t, b));
    /* f and pdf through the same code as bsdf_eval / bsdf_pdf, so they agree exactly */
    float pdf = bsdf_pdf(m, wo, wi, ns, ng);
    if (!(pdf > 0.0f)) return false;
    float3 f = bsdf_eval(m, wo, wi, ns, ng, mode);
    s->wi = wi;
    s->weight = f * (fabs(dot(wi, ns)) / pdf);
    s->pdf_solid_angle = pdf;
    s->lobe = BSDF_LOBE_REFLECT;
    s->delta = 0;
    return all_finite3(s->weight);
}

#endif
