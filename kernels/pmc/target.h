/* Stored light paths for PMC-ER-E: their MCMC target (shared by every perturbation).
 *
 * Measure and target. A path x = (x0 = camera, x1, ..., x_{n-1} = light), eye-first, whose first
 * non-specular vertex from the eye is x_l (x1..x_{l-1} specular), is parametrised by its raster
 * point u and the area of its later non-specular vertices; specular vertices are determined by
 * their neighbours. With respect to that measure the image is I_j = ∫_{u in pixel j} C(x) and
 *   C(x) = prod_{i=1}^{n-1} c_i  x  (scalar geometric factors of the edges after x_l),
 * where the vertex colours c_i are (radiance mode, wo toward x_{i-1}, wi toward x_{i+1})
 *   D vertex:  f_s(wo, wi) |wi . ns|            S vertex: the lobe's throughput (specular_bounce)
 *   light end: Le(x_{n-1} -> x_{n-2}),
 * and each edge between non-specular vertices after x_l adds |cos_g at its far end| / d^2
 * (specular chains add their generalised geometry factor). The camera edge and the specular prefix
 * add nothing: the camera weight is 1 per unit raster area, and the prefix Jacobian cancels against
 * the delta functions (Veach 1997, ch. 8 and 10).
 *
 * A mutation that changes only the prefix x1..x_l (the lens perturbation) leaves every factor after
 * x_{l+1} unchanged. The Metropolis-Hastings ratio therefore needs only
 *   lum(prod_i c_i(y)) * G(y_l, x_{l+1})  /  (lum(prod_i c_i(x)) * G(x_l, x_{l+1}))
 * times T(y->x)/T(x->y) (= 1: the pixel offset is symmetric); the scalar geometric factors of the
 * unchanged edges cancel even though they are never computed. path_colour() gives prod_i c_i.
 */
#ifndef PYRENDER_PMC_PMC_TARGET_H
#define PYRENDER_PMC_PMC_TARGET_H

#include "scene.h"
#include "pmc/constants.h"

#ifndef MAX_PATH_VERTICES
#define MAX_PATH_VERTICES 33
#endif

#define LENS_R1 0.1f   /* smallest perturbation radius, pixels (Veach / Mitsuba) */

typedef struct { float3 colour; float f; } PathValue;  /* colour = prod c_i, f = the target factors that change */

/* ---- the mixture over radii d_c (shared by the perturbations) ---------------------------------- */
/* component c with probability alpha_c (alpha_cdf inclusive, last entry 1) */
inline int mixture_component(float u, const __global float *alpha_cdf, int n_comp) {
    int c = 0;
    while (c < n_comp - 1 && u >= alpha_cdf[c]) ++c;
    return c;
}

/* alpha_c, the probability of component c, from the inclusive cumulative alpha_cdf (the densities'
 * sums over the components) */
inline float mixture_alpha(const __global float *alpha_cdf, int c) {
    return alpha_cdf[c] - (c > 0 ? alpha_cdf[c - 1] : 0.0f);
}

/* the raster offset of length r at angle 2 pi u_phi (the lens perturbations' offsets) */
inline float2 polar_offset(float r, float u_phi) {
    float phi = 2.0f * PI_F * u_phi;
    return (float2)(r * cos(phi), r * sin(phi));
}

/* colour c_i of vertex v between neighbours at p_prev and p_next (has_next = 0 for the light end) */
inline float3 vertex_colour(const SceneData *s, const PathVertex *v, float3 p_prev, float3 p_next, int has_next) {
    float3 p = v->p.xyz;
    float3 wo = normalize(p_prev - p);
    if (!has_next) {
        if (v->light < 0) return (float3)(0.0f);
        return light_emitted(s, v->light, wo);
    }
    float3 wi = normalize(p_next - p);
    Material m = surface_material(s, v->material, v->prim, v->u, v->v);
    if (v->flags & VTX_SPECULAR) {
        float3 w_out, tp;
        int lobe = (v->flags & VTX_REFRACT) ? BSDF_LOBE_REFRACT : BSDF_LOBE_REFLECT;
        if (!specular_bounce(&m, wo, v->ns.xyz, v->ng.xyz, lobe, TRANSPORT_RADIANCE, &w_out, &tp)) return (float3)(0.0f);
        return tp;
    }
    return bsdf_eval(&m, wo, wi, v->ns.xyz, v->ng.xyz, TRANSPORT_RADIANCE) * fabs(dot(wi, v->ns.xyz));
}

/* prod_{i=i0}^{i1-1} c_i over a path whose vertices 0..split-1 are in `a` and split..n-1 in `b` */
inline float3 path_colour_range(const SceneData *s, const __global PathVertex *a, const __global PathVertex *b,
                                int split, int i0, int i1, int n) {
    float3 c = (float3)(1.0f);
    for (int i = i0; i < i1; ++i) {
        const __global PathVertex *pi = i < split ? a + i : b + i;
        const __global PathVertex *pp = (i - 1) < split ? a + i - 1 : b + i - 1;
        PathVertex v = *pi;
        float3 pn = (float3)(0.0f);
        int has_next = i + 1 < n;
        if (has_next) pn = ((i + 1) < split ? a[i + 1] : b[i + 1]).p.xyz;
        c *= vertex_colour(s, &v, pp->p.xyz, pn, has_next);
        if (!(max3(c) > 0.0f)) return (float3)(0.0f);
    }
    return c;
}

/* prod_{i=1}^{n-1} c_i of the whole path */
inline float3 path_colour(const SceneData *s, const __global PathVertex *a, const __global PathVertex *b,
                          int split, int n) {
    return path_colour_range(s, a, b, split, 1, n, n);
}

/* |cos_g at b| / d^2 of the edge a -> b (the changed connection edge's scalar geometry; the
 * shading cosine at a is part of a's colour) */
inline float edge_geometry(float3 pa, const PathVertex *b) {
    float3 d = b->p.xyz - pa;
    float d2 = dot(d, d);
    return d2 > 0.0f ? fabs(dot(b->ng.xyz, d)) * rsqrt(d2) / d2 : 0.0f;
}

/* y[0] = x's camera vertex with the first segment leaving the eye in unit direction d (the camera vertex's
 * ns, integrators/path_ends.h) */
inline void retrace_camera_vertex(__global PathVertex *y, const __global PathVertex *x, float3 d) {
    PathVertex v0 = x[0];
    v0.ns = (float4)(d, 0.0f);
    y[0] = v0;
}

/* the start of a path re-traced from the eye through raster point (px, py): the eye *o, the ray's unit
 * direction *d and y[0]; 0 when the point is off the image */
inline int retrace_camera_ray(const __global Camera *cam, const __global PathVertex *x, float px, float py,
                              __global PathVertex *y, float3 *o, float3 *d) {
    if (!(px >= 0.0f && py >= 0.0f && px < (float)cam->width && py < (float)cam->height)) return 0;
    *o = cam->origin.xyz;
    *d = normalize(camera_direction(cam, px, py));
    retrace_camera_vertex(y, x, *d);
    return 1;
}

/* the camera's smallest angle per pixel (Mitsuba's radPerPixel) */
inline float rad_per_pixel(const __global Camera *c) {
    float fy = 2.0f * atan(c->tan_half_fov) / (float)c->height;
    float fx = 2.0f * atan(c->tan_half_fov * c->aspect) / (float)c->width;
    return fmin(fx, fy);
}

/* the direction at angle theta, azimuth phi, around unit w */
inline float3 perturb_direction(float3 w, float theta, float phi) {
    float3 t, b;
    make_basis(w, &t, &b);
    return normalize(cos(theta) * w + sin(theta) * (cos(phi) * t + sin(phi) * b));
}

#endif
