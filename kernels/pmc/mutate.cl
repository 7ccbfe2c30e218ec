/* PMC-ER-E mutations with equal deposition (ERPT's expected-value rule, Cline et al. 2005).
 *
 * Every alive member makes K mutations of its current path x. A proposal y deposits a * q at y and
 * (1 - a) * q at x, q = e_d * multiplier * R (luminance; the rgb deposit is q times the path's colour
 * normalised to unit luminance), then moves to y with probability a.
 *
 * Kernels: Veach's lens perturbation for paths E S* D (D|L) and his caustics perturbation for paths
 * E D S+ (D|L) (pmc/path.h), each a mixture over radii d_c (component c chosen with probability
 * alpha_c, independently of the path). Lens: the offset radius is log-uniform in [LENS_R1, d_c],
 * the angle uniform; the density depends only on |u' - u|, so a = min(1, C(y) / C(x)). Caustics:
 * the angle range is scaled to move the image point by about d_c pixels; the acceptance carries
 * the Jacobian (*) of pmc/path.h and the ratio of the path-dependent angular ranges. Paths of
 * neither form, proposals off the image, with a changed vertex type, an impossible lobe or a
 * blocked connection have a = 0.
 */
#include "scene.h"
#include "film.h"
#include "pmc/path.h"


inline void deposit(__global float4 *splat, const __global Camera *cam, float px, float py, float3 colour, float q) {
    float l = luminance(colour);
    if (q > 0.0f && l > 0.0f) splat_add(splat, cam->width, cam->height, px, py, colour * (q / l));
}

#define PERTURB_LENS 1
#define PERTURB_CAUSTIC 2

__kernel void pmc_mutate(SCENE_PARAMS, uint seed, int K, float e_d,
                         const __global float *radii, const __global float *alpha_cdf, int n_comp, int enabled,
                         __global PathVertex *verts, __global PathHeader *hdr, __global MemberState *members,
                         __global PathVertex *prop, __global float4 *comp_stats,
                         __global float4 *splat, __global uint *ray_count, int n_members) {
    SceneData s = scene_bind(SCENE_ARGS);
    int slot = get_global_id(0);
    if (slot >= n_members) return;
    MemberState st = members[slot];
    if (!st.alive) return;
    __global PathVertex *x = verts + (size_t)slot * MAX_PATH_VERTICES;
    __global PathVertex *y = prop + (size_t)slot * MAX_PATH_VERTICES;
    PathHeader H = hdr[slot];
    int n = H.n_vertices;
    /* the path's form decides the kernel (the two forms are disjoint and each perturbation keeps
     * its form, so the selection probability is the same at x and y and cancels) */
    int l = (enabled & PERTURB_LENS) ? lens_suitable(x, n) : -1;
    int j1 = (l < 0 && (enabled & PERTURB_CAUSTIC)) ? caustic_suitable(x, n) : -1;
    int kind = l >= 0 ? PERTURB_LENS : (j1 >= 0 ? PERTURB_CAUSTIC : 0);
    st.applicable = kind;
    float q = e_d * st.multiplier * H.R;
    ulong chain = ((ulong)st.chain_id_hi << 32) | (ulong)st.chain_id_lo;
    uint rays = 0;
    PathValue vx;
    float scale_x = 0.0f;
    /* colour of the vertices no proposal changes (lens: l+2.., caustics: j1+1..), computed once */
    float3 suffix = (float3)(1.0f);
    if (kind == PERTURB_LENS) {
        PathVertex xn = x[l + 1];
        suffix = path_colour_range(&s, x, x, 0, l + 2, n, n);
        vx = lens_value_cached(&s, x, x, l, n, edge_geometry(x[l].p.xyz, &xn), suffix);
    } else if (kind == PERTURB_CAUSTIC) {
        suffix = path_colour_range(&s, x, x, 0, j1 + 1, n, n);
        vx.f = caustic_value_cached(&s, x, x, j1, n, suffix, &vx.colour);
        scale_x = caustic_angle_scale(&s, x, x, j1);
    } else {
        vx.colour = path_colour(&s, x, x, n, n);
        vx.f = luminance(vx.colour);
    }
    int changed = kind == PERTURB_LENS ? l + 1 : j1;  /* vertices 0..changed-1 are replaced */
    float pending = 0.0f;  /* (1 - a) q owed to the current path, flushed when it changes */
    for (int k = 0; k < K; ++k) {
        Rng r = rng_init(seed, RNG_PURPOSE_MUTATE, chain, (uint)(st.steps + k));
        float4 u = rng_next4(&r);
        int c = mixture_component(u.x, alpha_cdf, n_comp);
        float a = 0.0f;
        PathValue vy;
        float px = H.pixel_x, py = H.pixel_y;
        if (kind == PERTURB_LENS) {
            float2 off = lens_offset(u.yz, radii[c]);
            px = H.pixel_x + off.x;
            py = H.pixel_y + off.y;
            float geo_y;
            if (lens_retrace(&s, x, n, l, px, py, y, &geo_y, &rays)) {
                vy = lens_value_cached(&s, y, x, l, n, geo_y, suffix);
                if (vy.f > 0.0f && isfinite(vy.f)) a = vx.f > 0.0f ? fmin(1.0f, vy.f / vx.f) : 1.0f;
            }
        } else if (kind == PERTURB_CAUSTIC && scale_x > 0.0f) {
            float theta = scale_x * LENS_R1 * exp(u.y * log(radii[c] / LENS_R1));
            float3 w_old = normalize(x[j1 - 1].p.xyz - x[j1].p.xyz);
            float3 w_new = perturb_direction(w_old, theta, 2.0f * PI_F * u.z);
            if (theta < PI_F && caustic_retrace(&s, x, j1, w_new, y, &px, &py, &rays)) {
                vy.f = caustic_value_cached(&s, y, x, j1, n, suffix, &vy.colour);
                float scale_y = caustic_angle_scale(&s, y, x, j1);
                float t_xy = caustic_range_weight(theta, scale_x, radii, alpha_cdf, n_comp);
                float t_yx = caustic_range_weight(theta, scale_y, radii, alpha_cdf, n_comp);
                float ratio = vx.f > 0.0f ? (vy.f * t_yx) / (vx.f * t_xy) : 1.0f;
                if (vy.f > 0.0f && isfinite(ratio)) a = fmin(1.0f, ratio);
            }
        }
        float4 cs = comp_stats[slot * n_comp + c];
        cs.x += 1.0f;
        cs.y += a;
        if (a > 0.0f) {
            deposit(splat, camera, px, py, vy.colour, a * q);
            if ((int)floor(px) != (int)floor(H.pixel_x) || (int)floor(py) != (int)floor(H.pixel_y)) cs.z += a * q;
        }
        comp_stats[slot * n_comp + c] = cs;
        pending += (1.0f - a) * q;
        if (u.w < a) {
            deposit(splat, camera, H.pixel_x, H.pixel_y, vx.colour, pending);
            pending = 0.0f;
            for (int i = 0; i < changed; ++i) x[i] = y[i];
            H.pixel_x = px; H.pixel_y = py;
            vx = vy;
            if (kind == PERTURB_CAUSTIC) scale_x = caustic_angle_scale(&s, x, x, j1);
            st.stats.y += 1.0f;
        }
        st.stats.x += 1.0f;
    }
    deposit(splat, camera, H.pixel_x, H.pixel_y, vx.colour, pending);
    H.f = (float4)(vx.colour, vx.f);
    hdr[slot] = H;
    st.steps += K;
    st.deposited += (float)K * q;
    members[slot] = st;
    ray_count[slot] += rays;
}

/* Deposit energy[slot] (luminance) at each listed member's current path (the end-of-render
 * truncation: the expected remainder of its schedule, decided independently of the path). */
__kernel void pmc_deposit_remainder(SCENE_PARAMS, const __global PathVertex *verts, const __global PathHeader *hdr,
                                    const __global int *slots, const __global float *energy, int n,
                                    __global float4 *splat) {
    SceneData s = scene_bind(SCENE_ARGS);
    int i = get_global_id(0);
    if (i >= n) return;
    int slot = slots[i];
    const __global PathVertex *x = verts + (size_t)slot * MAX_PATH_VERTICES;
    PathHeader H = hdr[slot];
    float3 colour = path_colour(&s, x, x, H.n_vertices, H.n_vertices);
    deposit(splat, camera, H.pixel_x, H.pixel_y, colour, energy[i]);
}
