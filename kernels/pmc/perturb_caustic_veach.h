#ifndef PYRENDER_PMC_PERTURB_CAUSTIC_VEACH_H
#define PYRENDER_PMC_PERTURB_CAUSTIC_VEACH_H

#include "pmc/target.h"
#include "pmc/perturb_state.h"

/* ---- Veach's caustics perturbation -------------------------------------------------------------
 * Paths E D S+ (D|L): x1 non-specular, x2..x_{j} specular, x_{j1} (j1 = j + 1) non-specular. The
 * direction leaving x_{j1} toward the specular chain is perturbed by an angle theta (log-uniform in
 * [theta1_c, theta2_c], azimuth uniform), traced through the same lobes to a new x1', which is
 * connected to the eye (giving the new raster point u'). Only u (and the vertices x1..x_j it
 * determines) change.
 *
 * With respect to du the proposal density is p_omega(omega') |d omega' / du'|, and
 *   C(y) / |d omega'/du'| = lum(prod c_i(y)) |cos_g(x_{j1}) . omega'| (du'/dA(x1')) / |cos_g(x1') . w12'|  (*)
 * because C's generalised geometry factor of the chain x1' .. x_{j1} is |cos_g(x_{j1})|
 * (d omega'/dA(x1')) / |cos_g(x1') . w12'| (w12 toward x2; the shading cosine at x1 is in c_1), whose
 * d omega'/dA(x1') cancels (docs/pmc.md); du/dA(x1) is the pinhole's raster-per-area factor
 * W H |cos_g(x1) . w| / (A cos^3(theta_u) d^2). The angular density depends on theta only, but its
 * range scales with the path (theta2_c = d_c rad_per_pixel lengthE / lengthL, as in Mitsuba), so
 * T(y->x) / T(x->y) is the ratio of the range weights (the ln(theta2/theta1) = ln(d_c / LENS_R1)
 * normalisers do not depend on the path). */
inline int caustic_suitable(const __global PathVertex *x, int n) {
    if (n < 4) return -1;
    if (x[1].flags & VTX_SPECULAR) return -1;
    if (!(x[2].flags & VTX_SPECULAR)) return -1;
    int j1 = 3;
    while (j1 < n && (x[j1].flags & VTX_SPECULAR)) ++j1;
    return j1 < n ? j1 : -1;
}

/* angle scale of a caustic-form path: rad_per_pixel * lengthE / lengthL (eye edge over the
 * light-side chain x1 .. x_{j1}; vertices below j1 in `a`, x_{j1} in `x`); component c's range is
 * [LENS_R1, d_c] times this */
inline float caustic_angle_scale(const SceneData *s, const __global PathVertex *a, const __global PathVertex *x, int j1) {
    float le = length(a[1].p.xyz - a[0].p.xyz), ll = 0.0f;
    for (int i = 1; i < j1; ++i) ll += length((i + 1 < j1 ? a[i + 1] : x[i + 1]).p.xyz - a[i].p.xyz);
    return ll > 0.0f ? rad_per_pixel(s->camera) * le / ll : 0.0f;
}

/* the perturbation angle of component radius d_c for a path of angle scale `scale`: log-uniform in
 * [LENS_R1, d_c] x scale */
inline float caustic_angle(float scale, float u, float radius) {
    return scale * LENS_R1 * exp(u * log(radius / LENS_R1));
}

/* the unit direction the caustics perturbation turns: leaving x_{j1} toward the specular chain */
inline float3 caustic_chain_direction(const __global PathVertex *x, int j1) {
    return normalize(x[j1 - 1].p.xyz - x[j1].p.xyz);
}

/* sum_c alpha_c [theta in component c's range] / ln(d_c / LENS_R1): the path-dependent part of the
 * angular density (the common 1 / (2 pi theta sin theta) cancels in the acceptance ratio) */
inline float caustic_range_weight(float theta, float scale, const __global float *radii,
                                  const __global float *alpha_cdf, int n_comp) {
    float t = 0.0f;
    for (int c = 0; c < n_comp; ++c)
        if (theta >= LENS_R1 * scale && theta <= radii[c] * scale) t += mixture_alpha(alpha_cdf, c) / log(radii[c] / LENS_R1);
    return t;
}

/* the mixture's angular density per unit solid angle (reported for the tests) */
inline float caustic_density(float theta, float scale, const __global float *radii,
                             const __global float *alpha_cdf, int n_comp) {
    float st = sin(theta);
    return st > 0.0f ? caustic_range_weight(theta, scale, radii, alpha_cdf, n_comp) / (2.0f * PI_F * theta * st) : 0.0f;
}

/* (*) for a caustic-form path with vertices 0..j1-1 in `a` and the rest in `x` */
inline float caustic_value_cached(const SceneData *s, const __global PathVertex *a, const __global PathVertex *x,
                                  int j1, int n, float3 suffix, float3 *colour);

inline float caustic_value(const SceneData *s, const __global PathVertex *a, const __global PathVertex *x,
                           int j1, int n, float3 *colour) {
    return caustic_value_cached(s, a, x, j1, n, path_colour_range(s, x, x, 0, j1 + 1, n, n), colour);
}

/* with the colour of the unchanged vertices j1+1.. given (the mutation kernel caches it) */
inline float caustic_value_cached(const SceneData *s, const __global PathVertex *a, const __global PathVertex *x,
                                  int j1, int n, float3 suffix, float3 *colour) {
    *colour = path_colour_range(s, a, x, j1, 1, j1 + 1, n) * suffix;
    PathVertex x1 = a[1], x2 = a[2], xj = a[j1 - 1], xl = x[j1];
    float cos_l = fabs(dot(xl.ng.xyz, normalize(xj.p.xyz - xl.p.xyz)));
    /* C carries the shading cosine at x1 in its colour, the chain's generalised geometry factor the
     * geometric ones: |cos_g(x_{j1})| (d omega / dA(x1)) / |cos_g(x1)| toward x2 */
    float cos_1c = fabs(dot(x1.ng.xyz, normalize(x2.p.xyz - x1.p.xyz)));
    const __global Camera *c = s->camera;
    float3 d = x1.p.xyz - c->origin.xyz;
    float d2 = dot(d, d);
    float3 w = d * rsqrt(d2);
    float cos_u = dot(w, c->forward.xyz);
    float du_dA = (float)(c->width * c->height) * fabs(dot(x1.ng.xyz, w)) /
                  (c->image_plane_area * cos_u * cos_u * cos_u * d2);
#ifdef PMC_TEST_DROP_CAUSTIC_JACOBIAN
    du_dA = 1.0f;  /* deliberately wrong, only for the test that shows the invariance check can fail */
#endif
    return cos_1c > 0.0f ? luminance(*colour) * cos_l * du_dA / cos_1c : 0.0f;
}

/* Trace direction w_new from x_{j1} through the chain with the same lobes into y[2..j1-1], hit the
 * new non-specular y1 and connect it to the eye (y[0]); *px, *py = the new raster point. 0 when
 * impossible (vertex type or lobe changed, missed, off image, blocked). */
inline int caustic_retrace(const SceneData *s, const __global PathVertex *x, int j1, float3 w_new,
                           __global PathVertex *y, float *px, float *py, uint *rays) {
    PathVertex xl = x[j1];
    float3 o = offset_along(s, xl.p.xyz, w_new);
    float3 d = w_new;
    for (int i = j1 - 1; i >= 2; --i) {
        SurfaceHit h;
        *rays += 1;
        if (!scene_intersect(s, o, d, FLT_BIG, &h)) return 0;
        PathVertex xi = x[i];
        Material m = surface_material(s, h.material, h.prim, h.u, h.v);
        if (!(m.flags & MAT_FLAG_SPECULAR)) return 0;
        /* traced from the light side: reflection and refraction directions are symmetric, so the
         * lobe's outgoing direction for incoming -d is the eye-side direction */
        float3 w_out, tp;
        int lobe = (xi.flags & VTX_REFRACT) ? BSDF_LOBE_REFRACT : BSDF_LOBE_REFLECT;
        if (!specular_bounce(&m, -d, h.ns, h.ng, lobe, TRANSPORT_IMPORTANCE, &w_out, &tp)) return 0;
        PathVertex v = make_vertex(s, &h, w_out);  /* wo of the eye-first record: toward the eye side */
        v.flags |= (xi.flags & VTX_REFRACT);
        y[i] = v;
        o = offset_along(s, h.p, w_out);
        d = w_out;
    }
    SurfaceHit h1;
    *rays += 1;
    if (!scene_intersect(s, o, d, FLT_BIG, &h1)) return 0;
    Material m1 = surface_material(s, h1.material, h1.prim, h1.u, h1.v);
    if ((m1.flags & MAT_FLAG_SPECULAR) || m1.type == MAT_NULL_BSDF) return 0;
    const __global Camera *c = s->camera;
    float imp;
    if (!camera_project(c, h1.p, px, py, &imp)) return 0;
    float3 to_eye = normalize(c->origin.xyz - h1.p);
    y[1] = make_vertex(s, &h1, to_eye);
    *rays += 1;
    if (scene_occluded(s, h1.p, h1.ng, c->origin.xyz, -to_eye)) return 0;
    retrace_camera_vertex(y, x, -to_eye);
    return 1;
}

/* ---- the perturbation interface (pmc/perturbations.h); ps->aux = the current path's angle scale ---- */
inline void caustic_veach_prepare(const SceneData *s, const __global PathVertex *x, int n, PerturbState *ps) {
    int j1 = ps->index;
    ps->changed = j1;
    ps->suffix = path_colour_range(s, x, x, 0, j1 + 1, n, n);
    ps->vx.f = caustic_value_cached(s, x, x, j1, n, ps->suffix, &ps->vx.colour);
    ps->aux = caustic_angle_scale(s, x, x, j1);
}

inline int caustic_veach_propose(const SceneData *s, const __global PathVertex *x, int n, const PerturbState *ps,
                                 float2 u, int c, const __global float *radii, const __global float *alpha_cdf,
                                 int n_comp, __global PathVertex *y, float *px, float *py, PathValue *vy,
                                 float *t_ratio, uint *rays) {
    int j1 = ps->index;
    float scale_x = ps->aux;
    if (!(scale_x > 0.0f)) return 0;
    float theta = caustic_angle(scale_x, u.x, radii[c]);
    if (!(theta < PI_F)) return 0;
    float3 w_new = perturb_direction(caustic_chain_direction(x, j1), theta, 2.0f * PI_F * u.y);
    if (!caustic_retrace(s, x, j1, w_new, y, px, py, rays)) return 0;
    vy->f = caustic_value_cached(s, y, x, j1, n, ps->suffix, &vy->colour);
    float scale_y = caustic_angle_scale(s, y, x, j1);
    float t_xy = caustic_range_weight(theta, scale_x, radii, alpha_cdf, n_comp);
    float t_yx = caustic_range_weight(theta, scale_y, radii, alpha_cdf, n_comp);
    *t_ratio = t_xy > 0.0f ? t_yx / t_xy : 0.0f;
    return 1;
}

inline void caustic_veach_accepted(const SceneData *s, const __global PathVertex *x, int n, PerturbState *ps) {
    ps->aux = caustic_angle_scale(s, x, x, ps->index);
}

#endif
