/* The paper's new lens perturbation (PERTURB_LENS_NEW, Lai et al. 2007 §3.1, Fig. 1a) for every path
 * form, behind the interface of pmc/perturbations.h. Derivation: docs/lens-new.md.
 *
 * A new raster point u' uniform in the disk of radius d_c around u; the eye ray through u' is traced
 * through the old path's specular lobes to the first new non-specular vertex y_j, which is LINKED to
 * the old vertex x_{j+1}. If x_{j+1} is non-specular (or the light) the path is complete; if it is
 * specular it is HELD (same position), the path bounces through it with the new incoming direction
 * and the same lobe, and is traced through the following specular vertices to a new non-specular
 * vertex (or a new light point), which is linked again, and so on. Same length, same S/D signature.
 *
 * In coordinates (u, areas of the held vertices, areas of the unchanged vertices) the proposal is
 * symmetric (the mixture density sum_c alpha_c [r <= d_c] / (pi d_c^2) depends on |u' - u| only), and
 * the target's density in these coordinates is
 *   C'(x) = lum(prod_i c_i(x)) * prod_{links j} |cos_g(x_{j+1})| / |x_j - x_{j+1}|^2
 * (up to factors the move does not change): each re-traced chain's generalised geometry factor
 * cancels against the Jacobian dA(new end vertex) / dA(held specular vertex). Hence
 * a = min(1, C'(y) / C'(x)), T ratio 1.
 *
 * ps->index = h: the last vertex the move changes the colour of without moving it (the far end of
 * the last link, a held non-specular vertex or the light), or n when the last chain is re-traced to
 * a new light point. The move rewrites vertices 0 .. changed-1 (changed = h, or n), the colours of
 * vertices 1 .. h change, those after h are cached in ps->suffix.
 */
#ifndef PYRENDER_PMC_PERTURB_LENS_NEW_H
#define PYRENDER_PMC_PERTURB_LENS_NEW_H

#include "pmc/target.h"
#include "pmc/perturb_state.h"

/* raster offset uniform in the disk of radius d (density 1 / (pi d^2)) */
inline float2 lens_new_offset(float2 u, float d) {
    return polar_offset(d * sqrt(u.x), u.y);
}

/* the mixture's density per unit raster area of an offset of length r (depends on r only) */
inline float lens_new_density(float r, const __global float *radii, const __global float *alpha_cdf, int n_comp) {
    float t = 0.0f;
    for (int c = 0; c < n_comp; ++c) {
        float d = radii[c];
        if (r <= d) t += mixture_alpha(alpha_cdf, c) / (PI_F * d * d);
    }
    return t;
}

/* Walk the signature of x: the index h (see above), or -1 if the form cannot be moved (too short,
 * or the path does not end on an emitter). Links: every non-specular j < n-1 reached by the walk. */
inline int lens_new_suitable(const __global PathVertex *x, int n) {
    if (n < 2) return -1;
    if (x[n - 1].light < 0) return -1;
    int i = 1;
    for (;;) {
        while (i < n - 1 && (x[i].flags & VTX_SPECULAR)) ++i;
        if (i >= n - 1) return (x[n - 1].flags & VTX_SPECULAR) ? -1 : n;  /* traced to a new light point */
        /* i: a new non-specular vertex, linked to x_{i+1} */
        if (!(x[i + 1].flags & VTX_SPECULAR)) return i + 1;
        i += 2;  /* x_{i+1} held; trace on from it */
    }
}

/* prod over the links of |cos_g(far end)| / d^2 for a path whose vertices < split are in a, the rest in b */
inline float lens_new_links(const __global PathVertex *a, const __global PathVertex *b, int split, int n) {
    float g = 1.0f;
    int i = 1;
    for (;;) {
        while (i < n - 1 && ((i < split ? a[i] : b[i]).flags & VTX_SPECULAR)) ++i;
        if (i >= n - 1) return g;
        PathVertex far = (i + 1 < split) ? a[i + 1] : b[i + 1];
        float3 p = (i < split ? a[i] : b[i]).p.xyz;
#if defined(PMC_TEST_DROP_LINK_DISTANCE)
        g *= fabs(dot(far.ng.xyz, normalize(far.p.xyz - p)));  /* deliberately wrong (no 1/d^2), tests only */
#elif defined(PMC_TEST_DROP_LENS_NEW_JACOBIAN)
        /* deliberately wrong, tests only: the pitfall of reusing C's own factor (exact for planar mirrors:
         * |cos_g at the chain's end| / unfolded length^2) for a link into a held specular vertex, i.e.
         * C without the Jacobian dA(chain end) / dA(held vertex) */
        if (far.flags & VTX_SPECULAR) {
            float len = length(far.p.xyz - p);
            int k = i + 1;
            PathVertex cur = far, nxt;
            for (;;) {
                nxt = (k + 1 < split) ? a[k + 1] : b[k + 1];
                len += length(nxt.p.xyz - cur.p.xyz);
                if (!(nxt.flags & VTX_SPECULAR) || k + 1 >= n - 1) break;
                cur = nxt; ++k;
            }
            g *= fabs(dot(nxt.ng.xyz, normalize(nxt.p.xyz - cur.p.xyz))) / (len * len);
        } else {
            g *= edge_geometry(p, &far);
        }
#elif defined(PMC_TEST_LINK_TRANSMITTED_COSINE)
        /* deliberately wrong, tests only: at a held refracting vertex, the cosine of the transmitted side
         * (toward x_{i+2}) instead of the incident side (toward x_i) */
        if ((far.flags & VTX_SPECULAR) && (far.flags & VTX_REFRACT)) {
            PathVertex after = (i + 2 < split) ? a[i + 2] : b[i + 2];
            float3 dl = far.p.xyz - p;
            g *= fabs(dot(far.ng.xyz, normalize(after.p.xyz - far.p.xyz))) / dot(dl, dl);
        } else {
            g *= edge_geometry(p, &far);
        }
#else
        g *= edge_geometry(p, &far);
#endif
        if (!(far.flags & VTX_SPECULAR)) return g;
        i += 2;
    }
}

/* target value C' of a path whose vertices < split are in a, the rest in b (colours of 1 .. h from
 * the path, the rest given by suffix) */
inline PathValue lens_new_value(const SceneData *s, const __global PathVertex *a, const __global PathVertex *b,
                                int split, int h, int n, float3 suffix) {
    PathValue r;
    r.colour = path_colour_range(s, a, b, split, 1, min(h + 1, n), n) * suffix;
    r.f = luminance(r.colour) * lens_new_links(a, b, split, n);
    return r;
}

/* Retrace x through raster point (px, py) into y[0 .. changed-1] (held vertices copied). Returns 0
 * when impossible. y[1] is written as soon as the eye ray hits something (the density test reads it). */
inline int lens_new_retrace(const SceneData *s, const __global PathVertex *x, int n, int h, float px, float py,
                            __global PathVertex *y, uint *rays) {
    float3 o, d;
    if (!retrace_camera_ray(s->camera, x, px, py, y, &o, &d)) return 0;
    int i = 1;
    for (;;) {
        /* trace from (o, d) through the specular vertices to the next non-specular one (or the light) */
        for (;;) {
            SurfaceHit hit;
            *rays += 1;
            if (!scene_intersect(s, o, d, FLT_BIG, &hit)) return 0;
            PathVertex v = make_vertex(s, &hit, -d);
            PathVertex xi = x[i];
            y[i] = v;
            int want_spec = (xi.flags & VTX_SPECULAR) != 0;
            if (((v.flags & VTX_SPECULAR) != 0) != want_spec) return 0;
            if (i == n - 1) {
                if (v.light < 0) return 0;  /* the old path ended on an emitter */
                break;
            }
            if (!want_spec) {
                if (s->materials[v.material].type == MAT_NULL_BSDF) return 0;
                break;
            }
            v.flags |= (xi.flags & VTX_REFRACT);
            y[i] = v;
            float3 w_out, tp;
            if (!bounce(s, &v, -d, TRANSPORT_RADIANCE, &w_out, &tp)) return 0;
            o = offset_along(s, hit.p, w_out);
            d = w_out;
            ++i;
        }
        if (i == n - 1) return 1;  /* re-traced to a new light point */
        /* link the new non-specular y_i to the old x_{i+1} */
        PathVertex yi = y[i], xn = x[i + 1];
        *rays += 1;
        if (scene_occluded(s, yi.p.xyz, yi.ng.xyz, xn.p.xyz, xn.ng.xyz)) return 0;
        if (!(edge_geometry(yi.p.xyz, &xn) > 0.0f)) return 0;
        if (!(xn.flags & VTX_SPECULAR)) return 1;  /* i + 1 == h: complete */
        /* held specular x_{i+1}: bounce with the new incoming direction, same lobe, same side */
        float3 w_in = normalize(yi.p.xyz - xn.p.xyz);
        if ((dot(w_in, xn.ng.xyz) < 0.0f) != ((xn.flags & VTX_INSIDE) != 0)) return 0;
        float3 w_out, tp;
        if (!bounce(s, &xn, w_in, TRANSPORT_RADIANCE, &w_out, &tp)) return 0;
        y[i + 1] = xn;
        o = offset_along(s, xn.p.xyz, w_out);
        d = w_out;
        i += 2;
        if (i >= n) return 0;
    }
}

/* ---- the perturbation interface (pmc/perturbations.h) ---------------------------------------- */
inline void lens_new_prepare(const SceneData *s, const __global PathVertex *x, int n, PerturbState *ps) {
    int h = ps->index;
    ps->changed = min(h, n);
    ps->suffix = h < n ? path_colour_range(s, x, x, 0, h + 1, n, n) : (float3)(1.0f);
    ps->vx = lens_new_value(s, x, x, 0, h, n, ps->suffix);
}

inline int lens_new_propose(const SceneData *s, const __global PathVertex *x, int n, const PerturbState *ps,
                            float2 u, float radius, float px0, float py0, __global PathVertex *y,
                            float *px, float *py, PathValue *vy, float *t_ratio, uint *rays) {
    float2 off = lens_new_offset(u, radius);
    *px = px0 + off.x;
    *py = py0 + off.y;
    *t_ratio = 1.0f;
    if (!lens_new_retrace(s, x, n, ps->index, *px, *py, y, rays)) return 0;
    *vy = lens_new_value(s, y, x, ps->changed, ps->index, n, ps->suffix);
    return 1;
}

inline void lens_new_accepted(const SceneData *s, const __global PathVertex *x, int n, PerturbState *ps) {}

#endif
