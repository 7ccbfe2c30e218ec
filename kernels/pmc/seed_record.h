/* What the seed tracers share (the eye seeds of camera_path.h / seed.cl, the light seeds of
 * light_seed.cl): the choice of one complete path among a traced path's candidates by weighted
 * reservoir sampling, the energy the kept one carries, and the header of a recorded seed.
 *
 * Candidates of luminance l_k > 0 are offered in turn; the k-th replaces the kept one with probability
 * l_k / W_k (W_k the running sum), so the last kept is candidate k with P(k) = l_k / W, W = sum_k l_k,
 * and carries energy e_k / P(k) (rgb, luminance W).
 */
#ifndef PYRENDER_PMC_PMC_SEED_RECORD_H
#define PYRENDER_PMC_PMC_SEED_RECORD_H

#include "scene.h"
#include "pmc/constants.h"

/* 1: a candidate of luminance l can be offered (positive and finite) */
inline int reservoir_candidate(float l) { return l > 0.0f && isfinite(l); }

/* offer a candidate of luminance l: adds l to the running sum *W; 1 when it becomes the kept one */
inline int reservoir_offer(float *W, float l, Rng *rng) {
    *W += l;
    return rng_next4(rng).x * *W < l;
}

/* the energy of the kept candidate e over its selection probability, e * W / lum(e) */
inline float3 reservoir_energy(float3 e, float W) { return e * (W / luminance(e)); }

/* the header of a recorded seed (ok = 0: no path; its slot holds nothing) */
inline PathHeader seed_header(int ok, int pool, float R, float2 pos, float3 f, float W, int n_vertices,
                              int path_class) {
    PathHeader h;
    h.pixel_x = pos.x; h.pixel_y = pos.y;
    h.pool = pool; h.R = R; h.pad1 = 0;
    if (ok) {
        h.f = (float4)(f, W);
        h.energy = W;
        h.n_vertices = n_vertices;
        h.path_class = path_class;
    } else {
        h.f = (float4)(0.0f);
        h.energy = 0.0f;
        h.n_vertices = 0;
        h.path_class = 0;
    }
    return h;
}

#endif
