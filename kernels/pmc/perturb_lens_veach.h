/* Veach's lens perturbation (PERTURB_LENS_VEACH) for paths E S* D (D|L), behind the interface of
 * pmc/perturbations.h. A mutation that changes only the prefix x1..x_l leaves every factor after
 * x_{l+1} unchanged: the Metropolis-Hastings ratio needs only
 *   lum(prod_i c_i(y)) * G(y_l, x_{l+1})  /  (lum(prod_i c_i(x)) * G(x_l, x_{l+1}))
 * times T(y->x)/T(x->y) (= 1: the pixel offset is symmetric); the scalar geometric factors of the
 * unchanged edges cancel even though they are never computed. */
#ifndef PYRENDER_PMC_PERTURB_LENS_VEACH_H
#define PYRENDER_PMC_PERTURB_LENS_VEACH_H

#include "pmc/target.h"
#include "pmc/perturb_state.h"

/* raster offset of component with radius d: r log-uniform in [LENS_R1, d], angle uniform */
inline float2 lens_offset(float2 u, float d) {
    return polar_offset(LENS_R1 * exp(u.x * log(d / LENS_R1)), u.y);
}

/* the mixture's transition density per unit raster area of an offset of length r:
 * sum_c alpha_c [LENS_R1 <= r <= d_c] / (2 pi r^2 ln(d_c / LENS_R1)); it depends on r only, so
 * T(x -> y) = T(y -> x) */
inline float lens_density(float r, const __global float *radii, const __global float *alpha_cdf, int n_comp) {
    float t = 0.0f;
    for (int c = 0; c < n_comp; ++c) {
        float d = radii[c];
        if (r >= LENS_R1 && r <= d) t += mixture_alpha(alpha_cdf, c) / (2.0f * PI_F * r * r * log(d / LENS_R1));
    }
    return t;
}

/* index l of the first non-specular vertex from the eye if the path has the lens form
 * E S* D (D|L) (x_{l+1} exists and is not specular), else -1 */
inline int lens_suitable(const __global PathVertex *x, int n) {
    int l = 1;
    while (l < n && (x[l].flags & VTX_SPECULAR)) ++l;
    if (l + 1 >= n) return -1;
    if (x[l].flags & VTX_EMITTER && !(x[l].flags & VTX_DIFFUSE)) return -1;
    if (x[l + 1].flags & VTX_SPECULAR) return -1;
    return l;
}

/* Retrace the eye prefix of x (vertices 0..l, x_l = first non-specular) through raster point (px, py)
 * into y[0..l], with the same specular lobes, and connect y_l to x_{l+1} (visibility). Returns 0
 * when the proposal is impossible (off image, missed, vertex type changed, lobe impossible,
 * blocked). On success *geo = G(y_l, x_{l+1}) scalar part. */
inline int lens_retrace(const SceneData *s, const __global PathVertex *x, int n, int l, float px, float py,
                        __global PathVertex *y, float *geo, uint *rays) {
    float3 o, d;
    if (!retrace_camera_ray(s->camera, x, px, py, y, &o, &d)) return 0;
    for (int i = 1; i <= l; ++i) {
        SurfaceHit h;
        *rays += 1;
        if (!scene_intersect(s, o, d, FLT_BIG, &h)) return 0;
        PathVertex v = make_vertex(s, &h, -d);
        PathVertex xi = x[i];
        int want_spec = (xi.flags & VTX_SPECULAR) != 0;
        if (((v.flags & VTX_SPECULAR) != 0) != want_spec) return 0;
        if (i == l && s->materials[v.material].type == MAT_NULL_BSDF) return 0;
        if (want_spec) {
            v.flags |= (xi.flags & VTX_REFRACT);
            float3 w_out, tp;
            Material m = surface_material(s, v.material, v.prim, v.u, v.v);
            int lobe = (xi.flags & VTX_REFRACT) ? BSDF_LOBE_REFRACT : BSDF_LOBE_REFLECT;
            if (!specular_bounce(&m, -d, v.ns.xyz, v.ng.xyz, lobe, TRANSPORT_RADIANCE, &w_out, &tp)) return 0;
            o = offset_along(s, h.p, w_out);
            d = w_out;
        }
        y[i] = v;
    }
    PathVertex yl = y[l], xn = x[l + 1];
    *rays += 1;
    if (scene_occluded(s, yl.p.xyz, yl.ng.xyz, xn.p.xyz, xn.ng.xyz)) return 0;
    *geo = edge_geometry(yl.p.xyz, &xn);
    return *geo > 0.0f;
}

/* target value of a lens-form path whose vertices 0..l are in `prefix` and the rest in `x`:
 * colour = prod_i c_i, f = lum(colour) * G(x_l, x_{l+1}) (the factors that change) */

/* with the colour of the unchanged vertices l+2.. given (the mutation kernel caches it per member) */
inline PathValue lens_value_cached(const SceneData *s, const __global PathVertex *prefix, const __global PathVertex *x,
                                   int l, int n, float geo, float3 suffix) {
    PathValue r;
    r.colour = path_colour_range(s, prefix, x, l + 1, 1, min(l + 2, n), n) * suffix;
#ifdef PMC_TEST_DROP_EDGE_GEOMETRY
    geo = 1.0f;  /* deliberately wrong target, only for the test that shows the invariance check can fail */
#endif
    r.f = luminance(r.colour) * geo;
    return r;
}

inline PathValue lens_value(const SceneData *s, const __global PathVertex *prefix, const __global PathVertex *x,
                            int l, int n, float geo) {
    return lens_value_cached(s, prefix, x, l, n, geo, path_colour_range(s, x, x, 0, l + 2, n, n));
}

/* ---- the perturbation interface (pmc/perturbations.h) ---------------------------------------- */
inline void lens_veach_prepare(const SceneData *s, const __global PathVertex *x, int n, PerturbState *ps) {
    int l = ps->index;
    PathVertex xn = x[l + 1];
    ps->changed = l + 1;
    ps->suffix = path_colour_range(s, x, x, 0, l + 2, n, n);
    ps->vx = lens_value_cached(s, x, x, l, n, edge_geometry(x[l].p.xyz, &xn), ps->suffix);
}

inline int lens_veach_propose(const SceneData *s, const __global PathVertex *x, int n, const PerturbState *ps,
                              float2 u, float radius, float px0, float py0, __global PathVertex *y,
                              float *px, float *py, PathValue *vy, float *t_ratio, uint *rays) {
    float2 off = lens_offset(u, radius);
    *px = px0 + off.x;
    *py = py0 + off.y;
    *t_ratio = 1.0f;
    float geo;
    if (!lens_retrace(s, x, n, ps->index, *px, *py, y, &geo, rays)) return 0;
    *vy = lens_value_cached(s, y, x, ps->index, n, geo, ps->suffix);
    return 1;
}

inline void lens_veach_accepted(const SceneData *s, const __global PathVertex *x, int n, PerturbState *ps) {}

#endif
