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
#include "scene.h"
#include "film.h"

#ifndef PT_COUNT_RAYS
#define PT_COUNT_RAYS 1
#endif

inline float power_heuristic(float a, float b) {
    float a2 = a * a, b2 = b * b;
    return (a2 + b2) > 0.0f ? a2 / (a2 + b2) : 0.0f;
}

/* one camera path through raster point (x, y); returns the radiance estimate */
inline float3 trace_camera_path(const SceneData *s, float x, float y, uint seed, ulong path_id, uint *rays) {
    const __global Camera *cam = s->camera;
    float3 o = cam->origin.xyz;
    float3 d = normalize(camera_direction(cam, x, y));
    float3 L = (float3)(0.0f);
    float3 beta = (float3)(1.0f);
    float eta_scale = 1.0f;
    bool prev_delta = true;        /* the camera ray: emission is counted in full */
    float prev_pdf_sa = 0.0f;      /* solid-angle pdf of the BSDF sample that made this segment */
    float3 prev_p = o;
    for (int seg = 1; seg <= s->max_segments; ++seg) {
        SurfaceHit h;
        *rays += 1;
        if (!scene_intersect(s, o, d, FLT_BIG, &h)) break;
        float3 wo = -d;
        /* emission (one-sided) */
        if (h.light >= 0) {
            float3 Le = light_emitted(s, h.light, wo);
            if (max3(Le) > 0.0f) {
                float w = 1.0f;
                if (!prev_delta) {
                    float3 dd = h.p - prev_p;
                    float dist2 = dot(dd, dd);
                    float cos_l = fabs(dot(h.ng, wo));
                    float pdf_light_sa = light_pdf_area(s, h.light) * dist2 / fmax(cos_l, 1e-20f);
                    w = power_heuristic(prev_pdf_sa, pdf_light_sa);
                }
                L += beta * Le * w;
            }
        }
        if (seg == s->max_segments) break;
        Material mat = surface_material(s, h.material, h.prim, h.u, h.v);
        const Material *m = &mat;
        if (m->type == MAT_NULL_BSDF) break;
        Rng r = rng_init(seed, RNG_PURPOSE_BSDF, path_id, (uint)seg);
        float4 u0 = rng_next4(&r);
        float4 u1 = rng_next4(&r);
        bool delta = bsdf_is_delta(m);
        /* next-event estimation */
        if (!delta && s->n_lights > 0) {
            LightSample ls;
            if (sample_light(s, (float3)(u0.x, u0.y, u0.z), &ls)) {
                float3 dl = ls.p - h.p;
                float dist2 = dot(dl, dl);
                float dist = sqrt(dist2);
                float3 wi = dl / dist;
                float cos_l = light_cosine(&ls, -wi);
                if (cos_l > 0.0f) {
                    float3 f = bsdf_eval(m, wo, wi, h.ns, h.ng, TRANSPORT_RADIANCE) * fabs(dot(wi, h.ns));
                    if (max3(f) > 0.0f) {
                        *rays += 1;
                        if (!scene_occluded(s, h.p, h.ng, ls.p, ls.n)) {
                            float pdf_light_sa = ls.pdf_area * dist2 / cos_l;
                            float pdf_bsdf = bsdf_pdf(m, wo, wi, h.ns, h.ng);
                            float w = power_heuristic(pdf_light_sa, pdf_bsdf);
                            L += beta * f * ls.radiance * (w / pdf_light_sa);
                        }
                    }
                }
            }
        }
        /* continue by sampling the BSDF */
        BsdfSample bs;
        if (!bsdf_sample(m, wo, h.ns, h.ng, (float3)(u0.w, u1.x, u1.y), TRANSPORT_RADIANCE, &bs)) break;
        if (!(max3(bs.weight) > 0.0f) || !all_finite3(bs.weight)) break;
        beta *= bs.weight;
        if (bs.lobe == BSDF_LOBE_REFRACT) {
            float eta = m->ior;
            eta_scale *= (dot(wo, h.ng) > 0.0f) ? eta * eta : 1.0f / (eta * eta);
        }
        prev_delta = bs.delta != 0;
        prev_pdf_sa = bs.pdf_solid_angle;
        prev_p = h.p;
        o = offset_point(s, h.p, h.ng, bs.wi);
        d = bs.wi;
        if (seg >= s->rr_start) {
            float q = fmin(max3(beta) * eta_scale, 0.95f);
            if (!(u1.z < q)) break;
            beta /= q;
        }
    }
    return L;
}

__kernel void pt_render(SCENE_PARAMS, uint seed, uint sample_offset, int spp,
                        __global float4 *film_sum, __global float4 *film_sum2, __global uint *ray_count) {
    SceneData s = scene_bind(SCENE_ARGS);
    int width = camera->width, height = camera->height;
    int pix = get_global_id(0);
    if (pix >= width * height) return;
    int px = pix % width, py = pix / width;
    ulong npix = (ulong)width * (ulong)height;
    /* accumulate in sample order starting from the stored sums, so the float summation order (and
     * therefore the image, bitwise) does not depend on how samples are batched into launches */
    float4 sum = film_sum[pix], sum2 = film_sum2[pix];
    uint rays = 0;
    for (int k = 0; k < spp; ++k) {
        ulong path_id = (ulong)pix + npix * (ulong)(sample_offset + (uint)k);
        Rng rc = rng_init(seed, RNG_PURPOSE_CAMERA, path_id, 0u);
        float4 uc = rng_next4(&rc);
        float3 Lk = trace_camera_path(&s, (float)px + uc.x, (float)py + uc.y, seed, path_id, &rays);
        if (!all_finite3(Lk)) { Lk = (float3)(0.0f); sum.w += 1.0f; }  /* counted in film_sum.w; the host reports it */
        sum.xyz += Lk;
        sum2.xyz += Lk * Lk;
    }
    film_sum[pix] = sum;
    film_sum2[pix] = sum2;
#if PT_COUNT_RAYS
    ray_count[pix] += rays;
#endif
}
