/* The two techniques' densities of a caustics path, for caustic_weights="balance" (issue 9; derivation
 * in docs/regeneration.md, "Balance weights").
 *
 * A stored eye-first path x = (x0 = camera, x1, ..., x_{n-1} = light) of the caustic class (x1
 * non-specular, >= 1 specular vertex). Write z_0 = x0, z_1 = x1, ..., z_m = x_{n-1} for its non-specular
 * vertices (camera and light included) and G_a for the (generalised, through the specular chain between
 * them) geometry term of z_a and z_{a+1}. Both techniques sample the specular vertices by their delta
 * lobes, so in the area measure of z_1..z_m:
 *   eye:   p_E = pA_E(z_1) * prod_{a=1}^{m-1} p⊥_E(z_a -> z_{a+1}) G_a * prod(lobe choices, eye direction)
 *   light: p_L = pA(z_m) * prod_{a=2}^{m} p⊥_L(z_a -> z_{a-1}) G_{a-1} * prod(lobe choices, light direction)
 * with p⊥ = solid-angle pdf / |cos_g| (projected solid angle at the sampling vertex, geometric normal),
 * pA_E(z_1) = N_pixels We(x0 -> x1) cos_cam |cos_g(x1)| / d^2 the density of x1 for a raster point
 * uniform in its pixel, pA(z_m) = pmf(light) / area, p⊥_L(z_m) = side / pi (cosine emission). The
 * G_a appear once in each and cancel in the ratio (for non-specular vertices in the same medium; a
 * refraction index ratio between them is neglected, which changes only the variance), so only the
 * "reduced" products without G are computed.
 * The eye tracer produces z_m also by next-event estimation when z_{m-1} = x_{n-2} (non-specular)
 * connects to the light directly; its power-heuristic pair (BSDF p_b, NEE p_n = pA(z_m) / G_{m-1}, both in
 * projected solid angle at x_{n-2}) has the variance-equivalent density (p_b^2 + p_n^2)^2 / (p_b^3 + p_n^3)
 * (= p_b when NEE is impossible, 2p for two equal techniques). With a specular x_{n-2} only the BSDF hit
 * produces z_m. Russian roulette is left out of both densities (as pbrt's BDPT does): any function
 * w_E(x) with w_E + w_L = 1 keeps the estimate unbiased, since both sides evaluate this same function of
 * the stored path; the densities only decide how good the weights are.
 *
 * Weights, N_E eye positions per pixel and N_L light paths per iteration:
 *   w_E = N_E p_E / (N_E p_E + N_L p_L),  w_L = N_L p_L / (N_E p_E + N_L p_L)
 * (w_E = 1 where both vanish: such a path has no light-tracer density).
 */
#ifndef PYRENDER_PMC_PMC_TECHNIQUE_PDF_H
#define PYRENDER_PMC_PMC_TECHNIQUE_PDF_H

#include "scene.h"
#include "integrators/path_ends.h"
#include "pmc/constants.h"

typedef struct { float pE, pL; } TechniquePdfs;

/* reduced densities (no G_a) of the stored path x of n vertices; from_light only selects a planted
 * error for the test that must catch it (PMC_TEST_PL_DROP_COSINE: the light side forgets the 1/cos of
 * its emission pdf) */
inline TechniquePdfs technique_pdfs(const SceneData *s, const __global PathVertex *x, int n, int from_light) {
    TechniquePdfs r;
    r.pE = 0.0f; r.pL = 0.0f;
    if (n < 3) return r;
    PathVertex xl = x[n - 1];
    if (xl.light < 0) return r;
    const __global Camera *cam = s->camera;
    /* eye: the raster point, uniform in its pixel, as a density of x1 */
    CameraConnection cc;
    if (!connect_to_camera(cam, x[1].p.xyz, &cc)) return r;
    float pE = (float)(cam->width * cam->height) * cc.imp * cc.cos_cam * fabs(dot(cc.w, x[1].ng.xyz)) / cc.d2;
    /* light: the point and the cosine-weighted emission toward x_{n-2} */
    const __global EmissiveTri *L = &s->lights[xl.light];
    float pA_light = light_pdf_area(s, xl.light);
    float3 wl = normalize(x[n - 2].p.xyz - xl.p.xyz);
    float cl = dot(wl, L->n.xyz);
    if (!(cl > 0.0f || (L->two_sided && cl < 0.0f))) return r;
    float pL = pA_light * (L->two_sided ? 0.5f : 1.0f) * INV_PI_F;
#ifdef PMC_TEST_PL_DROP_COSINE
    if (from_light) pL *= fabs(cl);   /* deliberately wrong, only for the test that must catch it */
#endif
    for (int i = 1; i <= n - 2; ++i) {
        PathVertex v = x[i];
        float3 p = v.p.xyz, ns = v.ns.xyz, ng = v.ng.xyz;
        float3 wprev = normalize(x[i - 1].p.xyz - p);   /* toward the eye side */
        float3 wnext = normalize(x[i + 1].p.xyz - p);   /* toward the light side */
        Material m = surface_material(s, v.material, v.prim, v.u, v.v);
        if (v.flags & VTX_SPECULAR) {
            int lobe = (v.flags & VTX_REFRACT) ? BSDF_LOBE_REFRACT : BSDF_LOBE_REFLECT;
            float3 wt, tp;
            float sel;
            if (!specular_lobe(&m, wprev, ns, ng, lobe, TRANSPORT_RADIANCE, &wt, &tp, &sel)) sel = 0.0f;
            pE *= sel;
            if (!specular_lobe(&m, wnext, ns, ng, lobe, TRANSPORT_IMPORTANCE, &wt, &tp, &sel)) sel = 0.0f;
            pL *= sel;
            continue;
        }
        float cn = fabs(dot(wnext, ng)), cp = fabs(dot(wprev, ng));
        float pb = cn > 0.0f ? bsdf_pdf(&m, wprev, wnext, ns, ng) / cn : 0.0f;
        if (i == n - 2) {
            /* the last edge is direct: next-event estimation also produces x_{n-1} */
            float3 dl = xl.p.xyz - p;
            float G = cn * fabs(cl) / dot(dl, dl);
            float pn = G > 0.0f ? pA_light / G : 0.0f;
            float a2 = pb * pb, b2 = pn * pn;
            float den = pb * a2 + pn * b2;
            pb = den > 0.0f ? (a2 + b2) * (a2 + b2) / den : 0.0f;
        }
        pE *= pb;
        if (i >= 2) pL *= cp > 0.0f ? bsdf_pdf(&m, wnext, wprev, ns, ng) / cp : 0.0f;
    }
    r.pE = pE;
    r.pL = pL;
    return r;
}

/* the balance weight of one technique (from_light: the light tracer's w_L, else the eye's w_E) */
inline float technique_weight(const SceneData *s, const __global PathVertex *x, int n, float nE, float nL,
                              int from_light) {
    TechniquePdfs t = technique_pdfs(s, x, n, from_light);
    float a = nE * t.pE, b = nL * t.pL;
    float den = a + b;
    if (!(den > 0.0f) || !isfinite(den)) return from_light ? 0.0f : 1.0f;
    return from_light ? b / den : a / den;
}

#endif
