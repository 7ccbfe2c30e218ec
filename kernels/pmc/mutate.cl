/* PMC-ER-E mutations with equal deposition (ERPT's expected-value rule, Cline et al. 2005).
 *
 * Every alive member makes K mutations of its current path x. A proposal y deposits a * q at y and
 * (1 - a) * q at x, q = e_d * multiplier * R (luminance; the rgb deposit is q times the path's colour
 * normalised to unit luminance), then moves to y with probability a.
 *
 * Kernel: a mixture over radii d_c (component c chosen with probability alpha_c, independently of
 * the path). Component c is Veach's lens perturbation with the radius log-uniform in [LENS_R1, d_c]
 * and the angle uniform: the offset density depends only on |u' - u|, so each component, and the
 * mixture, is symmetric and a = min(1, C(y) / C(x)) (pmc/path.h). Paths without the lens form
 * E S* D (D|L), proposals off the image, with a changed vertex type, an impossible lobe or a
 * blocked connection have a = 0.
 */
#include "scene.h"
#include "film.h"
#include "pmc/path.h"


inline void deposit(__global float4 *splat, const __global Camera *cam, float px, float py, float3 colour, float q) {
    float l = luminance(colour);
    if (q > 0.0f && l > 0.0f) splat_add(splat, cam->width, cam->height, px, py, colour * (q / l));
}

__kernel void pmc_mutate(SCENE_PARAMS, uint seed, int K, float e_d,
                         const __global float *radii, const __global float *alpha_cdf, int n_comp,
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
    int l = lens_suitable(x, n);
    st.applicable = l >= 0;
    float q = e_d * st.multiplier * H.R;
    ulong chain = ((ulong)st.chain_id_hi << 32) | (ulong)st.chain_id_lo;
    uint rays = 0;
    float geo_x = 0.0f;
    PathValue vx;
    if (l >= 0) {
        PathVertex xn = x[l + 1];
        geo_x = edge_geometry(x[l].p.xyz, &xn);
        vx = lens_value(&s, x, x, l, n, geo_x);
    } else {
        vx.colour = path_colour(&s, x, x, n, n);
        vx.f = luminance(vx.colour);
    }
    float pending = 0.0f;  /* (1 - a) q owed to the current path, flushed when it changes */
    for (int k = 0; k < K; ++k) {
        Rng r = rng_init(seed, RNG_PURPOSE_MUTATE, chain, (uint)(st.steps + k));
        float4 u = rng_next4(&r);
        int c = mixture_component(u.x, alpha_cdf, n_comp);
        float a = 0.0f;
        PathValue vy;
        float px = H.pixel_x, py = H.pixel_y;
        if (l >= 0) {
            float2 off = lens_offset(u.yz, radii[c]);
            px = H.pixel_x + off.x;
            py = H.pixel_y + off.y;
            float geo_y;
            if (lens_retrace(&s, x, n, l, px, py, y, &geo_y, &rays)) {
                vy = lens_value(&s, y, x, l, n, geo_y);
                if (vy.f > 0.0f && isfinite(vy.f)) a = vx.f > 0.0f ? fmin(1.0f, vy.f / vx.f) : 1.0f;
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
            for (int i = 0; i <= l; ++i) x[i] = y[i];
            H.pixel_x = px; H.pixel_y = py;
            vx = vy;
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
