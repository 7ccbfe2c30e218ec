/* The perturbation interface of pmc_mutate (mutate.cl).
 *
 * Every perturbation P lives in its own header kernels/pmc/perturb_<name>.h and provides
 *   int  P_suitable(x, n)                       -> anchor index, or -1 if the path's form does not fit
 *   void P_prepare(s, x, n, ps)                 -> ps->changed, ps->suffix, ps->vx (and ps->aux)
 *   int  P_propose(s, x, n, ps, u, ..., y, &px, &py, &vy, &t_ratio, &rays)
 *        -> 0 if the proposal is impossible; else y (vertices 0..ps->changed-1), its raster point,
 *           its target value vy (the same factors as ps->vx) and t_ratio = T(y->x) / T(x->y)
 *   void P_accepted(s, x, n, ps)                -> refresh ps->aux after x := y
 * and one PERTURB_* bit in pmc/constants.h. Which perturbation moves a path is decided by its form
 * alone, in the fixed order below, among the `enabled` bits: the forms each perturbation accepts are
 * disjoint within one enabled set and every perturbation keeps its form, so the selection
 * probability is 1 at x and at y and cancels from the acceptance ratio. Adding a perturbation: a
 * header, a bit, and one line in each function here (and its name in
 * pyrender_pmc/integrators/pmc/perturbations.py).
 */
#ifndef PYRENDER_PMC_PERTURBATIONS_H
#define PYRENDER_PMC_PERTURBATIONS_H

#include "pmc/perturb_state.h"
#include "pmc/perturb_lens_veach.h"
#include "pmc/perturb_caustic_veach.h"
#include "pmc/perturb_lens_new.h"

inline int perturb_select(const __global PathVertex *x, int n, int enabled, int *index) {
    int k;
    if ((enabled & PERTURB_LENS_VEACH) && (k = lens_suitable(x, n)) >= 0) { *index = k; return PERTURB_LENS_VEACH; }
    if ((enabled & PERTURB_CAUSTIC_VEACH) && (k = caustic_suitable(x, n)) >= 0) { *index = k; return PERTURB_CAUSTIC_VEACH; }
    if ((enabled & PERTURB_LENS_NEW) && (k = lens_new_suitable(x, n)) >= 0) { *index = k; return PERTURB_LENS_NEW; }
    *index = -1;
    return PERTURB_NONE;
}

inline void perturb_prepare(const SceneData *s, const __global PathVertex *x, int n, PerturbState *ps) {
    ps->aux = 0.0f;
    ps->changed = 0;
    ps->suffix = (float3)(1.0f);
    switch (ps->kind) {
    case PERTURB_LENS_VEACH: lens_veach_prepare(s, x, n, ps); break;
    case PERTURB_CAUSTIC_VEACH: caustic_veach_prepare(s, x, n, ps); break;
    case PERTURB_LENS_NEW: lens_new_prepare(s, x, n, ps); break;
    default:
        ps->vx.colour = path_colour(s, x, x, n, n);
        ps->vx.f = luminance(ps->vx.colour);
    }
}

/* u: two uniform numbers for the proposal; c: the mixture component (radius radii[c]) */
inline int perturb_propose(const SceneData *s, const __global PathVertex *x, int n, const PerturbState *ps,
                           float2 u, int c, const __global float *radii, const __global float *alpha_cdf, int n_comp,
                           float px0, float py0, __global PathVertex *y, float *px, float *py, PathValue *vy,
                           float *t_ratio, uint *rays) {
    *px = px0; *py = py0;
    switch (ps->kind) {
    case PERTURB_LENS_VEACH:
        return lens_veach_propose(s, x, n, ps, u, radii[c], px0, py0, y, px, py, vy, t_ratio, rays);
    case PERTURB_CAUSTIC_VEACH:
        return caustic_veach_propose(s, x, n, ps, u, c, radii, alpha_cdf, n_comp, y, px, py, vy, t_ratio, rays);
    case PERTURB_LENS_NEW:
        return lens_new_propose(s, x, n, ps, u, radii[c], px0, py0, y, px, py, vy, t_ratio, rays);
    default:
        return 0;
    }
}

inline void perturb_accepted(const SceneData *s, const __global PathVertex *x, int n, PerturbState *ps) {
    switch (ps->kind) {
    case PERTURB_LENS_VEACH: lens_veach_accepted(s, x, n, ps); break;
    case PERTURB_CAUSTIC_VEACH: caustic_veach_accepted(s, x, n, ps); break;
    case PERTURB_LENS_NEW: lens_new_accepted(s, x, n, ps); break;
    default: break;
    }
}

#endif
