/* Stored light paths for PMC-ER-E: their MCMC target and Veach's lens perturbation.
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
#ifndef PYRENDER_PMC_PMC_PATH_H
#define PYRENDER_PMC_PMC_PATH_H

#include "scene.h"

#ifndef MAX_PATH_VERTICES
#define MAX_PATH_VERTICES 33
/* target value of a lens-form path whose vertices 0..l are in `prefix` and the rest in `x`:
 * colour = prod_i c_i, f = lum(colour) * G(x_l, x_{l+1}) (the factors that change) */
typedef struct { float3 colour; float f; } PathValue;

inline PathValue lens_value(const SceneData *s, const __global PathVertex *prefix, const __global PathVertex *x,
                            int l, int n, float geo) {
    PathValue r;
    r.colour = path_colour(s, prefix, x, l + 1, n);
#ifdef PMC_TEST_DROP_EDGE_GEOMETRY
    geo = 1.0f;  /* deliberately wrong target, only for the test that shows the invariance check can fail */
#endif
    r.f = luminance(r.colour) * geo;
    return r;
}

#endif

#define LENS_R1 0.1f   /* smallest lens-perturbation radius, pixels (Veach / Mitsuba) */

/* ---- the lens-perturbation mixture ------------------------------------------------------------- */
/* component c with probability alpha_c (alpha_cdf inclusive, last entry 1) */
inline int mixture_component(float u, const __global float *alpha_cdf, int n_comp) {
    int c = 0;
    while (c < n_comp - 1 && u >= alpha_cdf[c]) ++c;
    return c;
}

/* raster offset of component with radius d: r log-uniform in [LENS_R1, d], angle uniform */
inline float2 lens_offset(float2 u, float d) {
    float r = LENS_R1 * exp(u.x * log(d / LENS_R1));
    float phi = 2.0f * PI_F * u.y;
    return (float2)(r * cos(phi), r * sin(phi));
}

/* the mixture's transition density per unit raster area of an offset of length r:
 * sum_c alpha_c [LENS_R1 <= r <= d_c] / (2 pi r^2 ln(d_c / LENS_R1)); it depends on r only, so
 * T(x -> y) = T(y -> x) */
inline float lens_density(float r, const __global float *radii, const __global float *alpha_cdf, int n_comp) {
    float t = 0.0f, prev = 0.0f;
    for (int c = 0; c < n_comp; ++c) {
        float a = alpha_cdf[c] - prev;
        prev = alpha_cdf[c];
        float d = radii[c];
        if (r >= LENS_R1 && r <= d) t += a / (2.0f * PI_F * r * r * log(d / LENS_R1));
    }
    return t;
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

/* prod_{i=1}^{n-1} c_i over a path whose vertices 0..split-1 are in `a` and split..n-1 in `b` */
inline float3 path_colour(const SceneData *s, const __global PathVertex *a, const __global PathVertex *b,
                          int split, int n) {
    float3 c = (float3)(1.0f);
    for (int i = 1; i < n; ++i) {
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

/* |cos_g at b| / d^2 of the edge a -> b (the changed connection edge's scalar geometry; the
 * shading cosine at a is part of a's colour) */
inline float edge_geometry(float3 pa, const PathVertex *b) {
    float3 d = b->p.xyz - pa;
    float d2 = dot(d, d);
    return d2 > 0.0f ? fabs(dot(b->ng.xyz, d)) * rsqrt(d2) / d2 : 0.0f;
}

/* Retrace the eye prefix of x (vertices 0..l, x_l = first non-specular) through raster point (px, py)
 * into y[0..l], with the same specular lobes, and connect y_l to x_{l+1} (visibility). Returns 0
 * when the proposal is impossible (off image, missed, vertex type changed, lobe impossible,
 * blocked). On success *geo = G(y_l, x_{l+1}) scalar part. */
inline int lens_retrace(const SceneData *s, const __global PathVertex *x, int n, int l, float px, float py,
                        __global PathVertex *y, float *geo, uint *rays) {
    const __global Camera *cam = s->camera;
    if (!(px >= 0.0f && py >= 0.0f && px < (float)cam->width && py < (float)cam->height)) return 0;
    float3 o = cam->origin.xyz;
    float3 d = normalize(camera_direction(cam, px, py));
    PathVertex v0 = x[0];
    v0.ns = (float4)(d, 0.0f);
    y[0] = v0;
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
            o = offset_point(s, h.p, h.ng, w_out);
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
typedef struct { float3 colour; float f; } PathValue;

inline PathValue lens_value(const SceneData *s, const __global PathVertex *prefix, const __global PathVertex *x,
                            int l, int n, float geo) {
    PathValue r;
    r.colour = path_colour(s, prefix, x, l + 1, n);
#ifdef PMC_TEST_DROP_EDGE_GEOMETRY
    geo = 1.0f;  /* deliberately wrong target, only for the test that shows the invariance check can fail */
#endif
    r.f = luminance(r.colour) * geo;
    return r;
}

#endif
