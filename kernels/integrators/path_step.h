/* One step of a subpath, shared by the eye tracer (camera_path.h), the caustics pool's light tracer
 * (pmc/light_seed.cl) and every tracer that extends paths from either end: the BSDF sample that continues
 * the path, the flag its lobe leaves on the stored vertex, and Russian roulette. */
#ifndef PYRENDER_PMC_PATH_STEP_H
#define PYRENDER_PMC_PATH_STEP_H

#include "scene.h"

/* the BSDF sample at hit h that continues the path (wo: back along the arriving ray; mode:
 * TRANSPORT_RADIANCE from the eye, TRANSPORT_IMPORTANCE from a light); 0 ends the path: no sample, or a
 * zero or non-finite weight */
inline int continue_by_bsdf(const Material *m, float3 wo, const SurfaceHit *h, float3 u, int mode, BsdfSample *bs) {
    if (!bsdf_sample(m, wo, h->ns, h->ng, u, mode, bs)) return 0;
    return max3(bs->weight) > 0.0f && all_finite3(bs->weight);
}

/* the flag the sampled lobe leaves on the stored vertex: VTX_REFRACT for a delta refraction (the lobe a
 * re-trace must take again), else none */
inline int sampled_lobe_flags(const BsdfSample *bs) {
    return (bs->delta && bs->lobe == BSDF_LOBE_REFRACT) ? VTX_REFRACT : 0;
}

/* Russian roulette on the throughput measure m: continue with probability *p_continue = min(m, 0.95)
 * (u uniform); a surviving path divides its throughput by *p_continue */
inline int roulette_continues(float m, float u, float *p_continue) {
    *p_continue = fmin(m, 0.95f);
    return u < *p_continue;
}

#endif
