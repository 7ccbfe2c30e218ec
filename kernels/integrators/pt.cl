/* Unidirectional path tracer: next-event estimation to area lights with MIS (power heuristic)
 * against BSDF sampling, Russian roulette, box pixel filter of radius 0.5 px.
 *
 * Path length is counted in segments, the camera ray and the edge to the emitter included (the
 * same as Mitsuba 3's max_depth): an emitter hit after k segments or an NEE connection making the
 * k-th segment is kept iff k <= max_segments.
 * Russian roulette (as Mitsuba 3's path integrator): after the BSDF sample at the vertex that ends
 * segment k >= rr_start, continue with probability q = min(max(beta) * eta^2, 0.95) and divide beta
 * by q; eta is the product of relative IORs crossed, which cancels the 1/eta^2 radiance scaling.
 *
 * One work-item per pixel; each launch adds `spp` samples (sample indices sample_offset ...) to
 * film_sum / film_sum2 of its own pixel. The random stream of a sample is keyed by
 * (seed, purpose, path id = pixel + n_pixels * sample index, segment), independent of the launch.
 */
#include "integrators/camera_path.h"
#include "film.h"

#ifndef PT_COUNT_RAYS
#define PT_COUNT_RAYS 1
#endif

__kernel void pt_render(SCENE_PARAMS, uint seed, uint sample_offset, int spp,
                        int win_x0, int win_y0, int win_w, int win_h,
                        __global float4 *film_sum, __global float4 *film_sum2, __global uint *ray_count) {
    SceneData s = scene_bind(SCENE_ARGS);
    int width = camera->width, height = camera->height;
    /* one work-item per pixel of the window [win_x0, win_x0 + win_w) x [win_y0, win_y0 + win_h) (the whole
     * image, or a crop: a reference of the caustic alone); the film holds the window's pixels, row-major.
     * The random stream is indexed by the pixel's index in the whole image, so a window renders exactly
     * the samples the whole image would have there */
    int i = get_global_id(0);
    if (i >= win_w * win_h) return;
    int px = win_x0 + i % win_w, py = win_y0 + i / win_w;
    if (px < 0 || py < 0 || px >= width || py >= height) return;
    int pix = py * width + px;
    ulong npix = (ulong)width * (ulong)height;
    /* accumulate in sample order starting from the stored sums, so the float summation order (and
     * therefore the image, bitwise) does not depend on how samples are batched into launches */
    float4 sum = film_sum[i], sum2 = film_sum2[i];
    uint rays = 0;
    for (int k = 0; k < spp; ++k) {
        ulong path_id = (ulong)pix + npix * (ulong)(sample_offset + (uint)k);
        Rng rc = rng_init(seed, RNG_PURPOSE_CAMERA, path_id, 0u);
        float4 uc = rng_next4(&rc);
        float3 Lk = trace_camera_path(&s, (float)px + uc.x, (float)py + uc.y, seed, path_id, &rays, 0);
        if (!all_finite3(Lk)) { Lk = (float3)(0.0f); sum.w += 1.0f; }  /* counted in film_sum.w; the host reports it */
        sum.xyz += Lk;
        sum2.xyz += Lk * Lk;
    }
    film_sum[i] = sum;
    film_sum2[i] = sum2;
#if PT_COUNT_RAYS
    ray_count[i] += rays;
#endif
}
