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

/* the camera's smallest angle per pixel (Mitsuba's radPerPixel) */
inline float rad_per_pixel(const __global Camera *c) {
    float fy = 2.0f * atan(c->tan_half_fov) / (float)c->height;
    float fx = 2.0f * atan(c->tan_half_fov * c->aspect) / (float)c->width;
    return fmin(fx, fy);
}

/* angle scale of a caustic-form path: rad_per_pixel * lengthE / lengthL (eye edge over the
 * light-side chain x1 .. x_{j1}; vertices below j1 in `a`, x_{j1} in `x`); component c's range is
 * [LENS_R1, d_c] times this */
inline float caustic_angle_scale(const SceneData *s, const __global PathVertex *a, const __global PathVertex *x, int j1) {
    float le = length(a[1].p.xyz - a[0].p.xyz), ll = 0.0f;
    for (int i = 1; i < j1; ++i) ll += length((i + 1 < j1 ? a[i + 1] : x[i + 1]).p.xyz - a[i].p.xyz);
    return ll > 0.0f ? rad_per_pixel(s->camera) * le / ll : 0.0f;
}

/* sum_c alpha_c [theta in component c's range] / ln(d_c / LENS_R1): the path-dependent part of the
 * angular density (the common 1 / (2 pi theta sin theta) cancels in the acceptance ratio) */
inline float caustic_range_weight(float theta, float scale, const __global float *radii,
                                  const __global float *alpha_cdf, int n_comp) {
    float t = 0.0f, prev = 0.0f;
    for (int c = 0; c < n_comp; ++c) {
        float a = alpha_cdf[c] - prev;
        prev = alpha_cdf[c];
        if (theta >= LENS_R1 * scale && theta <= radii[c] * scale) t += a / log(radii[c] / LENS_R1);
    }
    return t;
}

/* the mixture's angular density per unit solid angle (reported for the tests) */
inline float caustic_density(float theta, float scale, const __global float *radii,
                             const __global float *alpha_cdf, int n_comp) {
    float st = sin(theta);
    return st > 0.0f ? caustic_range_weight(theta, scale, radii, alpha_cdf, n_comp) / (2.0f * PI_F * theta * st) : 0.0f;
}

/* the direction at angle theta, azimuth phi, around unit w */
inline float3 perturb_direction(float3 w, float theta, float phi) {
    float3 t, b;
    make_basis(w, &t, &b);
    return normalize(cos(theta) * w + sin(theta) * (cos(phi) * t + sin(phi) * b));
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
    PathVertex v0 = x[0];
    v0.ns = (float4)(-to_eye, 0.0f);
    y[0] = v0;
    return 1;
}

/* target value of a lens-form path whose vertices 0..l are in `prefix` and the rest in `x`:
 * colour = prod_i c_i, f = lum(colour) * G(x_l, x_{l+1}) (the factors that change) */
typedef struct { float3 colour; float f; } PathValue;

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

#endif
