/* PMC-ER-E mutations with equal deposition (ERPT's expected-value rule, Cline et al. 2005).
 *
 * Every alive member makes K mutations of its current path x. A proposal y deposits a * quantum at y and
 * (1 - a) * quantum at x, quantum = e_d * multiplier * R (luminance; the rgb deposit is quantum times the path's colour
 * normalised to unit luminance), then moves to y with probability a. The perturbation that proposes y
 * is chosen by x's form (pmc/perturbations.h); its mixture component c by alpha, independently of the
 * path; a = min(1, f(y) T(y->x) / (f(x) T(x->y))) with f the factors of the target that the
 * perturbation changes (pmc/target.h). Impossible proposals have a = 0.
 *
 * Planted defects (tests only, each shown to be caught): PMC_TEST_QUANTUM_SCALE multiplies every
 * quantum, PMC_TEST_CAUSTIC_QUANTUM_SCALE the quantum of caustic-class paths only,
 * PMC_TEST_SWAP_DEPOSIT deposits (1 - a) quantum at y and a quantum at x (which gives C convolved with T: too
 * smooth a change for the tests to see on smooth targets), PMC_TEST_DROP_REJECTED never deposits the
 * (1 - a) quantum share at x.
 */
#include "scene.h"
#include "film.h"
#include "pmc/perturbations.h"

inline void deposit(__global float4 *splat, const __global Camera *cam, float px, float py, float3 colour, float quantum) {
    float l = luminance(colour);
    if (quantum > 0.0f && l > 0.0f) splat_add(splat, cam->width, cam->height, px, py, colour * (quantum / l));
}

__kernel void pmc_mutate(SCENE_PARAMS, uint rng_seed, int K, float e_d,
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
    PerturbState ps;
    ps.kind = perturb_select(x, n, enabled, &ps.index);
    perturb_prepare(&s, x, n, &ps);
    st.perturbation = ps.kind;
    st.path_class = H.path_class;
    float quantum = e_d * st.multiplier * H.R;
#ifdef PMC_TEST_QUANTUM_SCALE
    quantum *= PMC_TEST_QUANTUM_SCALE;
#endif
#ifdef PMC_TEST_CAUSTIC_QUANTUM_SCALE
    if (H.path_class == PATH_CLASS_CAUSTIC) quantum *= PMC_TEST_CAUSTIC_QUANTUM_SCALE;
#endif
    ulong chain = ((ulong)st.chain_id_hi << 32) | (ulong)st.chain_id_lo;
    uint rays = 0;
    float pending = 0.0f;  /* (1 - a) quantum owed to the current path, flushed when it changes */
    for (int k = 0; k < K; ++k) {
        Rng r = rng_init(rng_seed, RNG_PURPOSE_MUTATE, chain, (uint)(st.steps + k));
        float4 u = rng_next4(&r);
        int c = mixture_component(u.x, alpha_cdf, n_comp);
        float a = 0.0f;
        PathValue vy;
        float px, py, t_ratio = 1.0f;
        int valid = ps.kind != PERTURB_NONE &&
                    perturb_propose(&s, x, n, &ps, u.yz, c, radii, alpha_cdf, n_comp, H.pixel_x, H.pixel_y,
                                    y, &px, &py, &vy, &t_ratio, &rays);
        if (valid) {
            float ratio = ps.vx.f > 0.0f ? (vy.f * t_ratio) / ps.vx.f : 1.0f;
            if (vy.f > 0.0f && isfinite(ratio)) a = fmin(1.0f, ratio);
        }
        float4 cs = comp_stats[slot * n_comp + c];
        cs.x += 1.0f;
        cs.y += a;
        float a_dep = a;   /* the share of quantum deposited at y */
#ifdef PMC_TEST_SWAP_DEPOSIT
        a_dep = (valid && vy.f > 0.0f) ? 1.0f - a : 0.0f;  /* deliberately wrong: (1 - a) quantum at y, a quantum at x */
#endif
        if (a_dep > 0.0f) deposit(splat, camera, px, py, vy.colour, a_dep * quantum);
        if (a > 0.0f) {
            if ((int)floor(px) != (int)floor(H.pixel_x) || (int)floor(py) != (int)floor(H.pixel_y)) {
                cs.z += a * quantum;
                st.stats.z += a * quantum;
            }
            float dx = px - H.pixel_x, dy = py - H.pixel_y;
            st.stats2.x += a * sqrt(dx * dx + dy * dy);
        }
        comp_stats[slot * n_comp + c] = cs;
#ifndef PMC_TEST_DROP_REJECTED
        pending += (1.0f - a_dep) * quantum;
#endif
        st.stats.w += valid ? 1.0f : 0.0f;
        if (u.w < a) {
            deposit(splat, camera, H.pixel_x, H.pixel_y, ps.vx.colour, pending);
            pending = 0.0f;
            for (int i = 0; i < ps.changed; ++i) x[i] = y[i];
            H.pixel_x = px; H.pixel_y = py;
            ps.vx = vy;
            perturb_accepted(&s, x, n, &ps);
        }
        st.stats.y += a;
        st.stats.x += 1.0f;
    }
    deposit(splat, camera, H.pixel_x, H.pixel_y, ps.vx.colour, pending);
    H.f = (float4)(ps.vx.colour, ps.vx.f);
    hdr[slot] = H;
    st.steps += K;
    st.deposited += (float)K * quantum;
    members[slot] = st;
    ray_count[slot] += rays;
}
