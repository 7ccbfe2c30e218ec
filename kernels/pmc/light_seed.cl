/* PMC-ER-E caustics pool: light subpaths traced from the lights, connected to the camera (issue 9).
 *
 * pmc_light_seed, one light subpath per work item (path id ids[i]):
 *   y0: a light chosen by power and a point on it (sample_light), a cosine-weighted direction about its
 *   normal (either side with probability 1/2 when two-sided); then BSDF sampling in importance mode with
 *   Russian roulette (from rr_start, on the BSDF throughput), at most max_segments - 1 bounces so that a
 *   camera connection has at most MAX_PATH_VERTICES vertices (the eye tracer's maximum). Every
 *   non-specular, non-light hit y_k is connected to the camera; the connection is a candidate when the
 *   eye-first path x = (camera, y_k, y_{k-1}, ..., y_0) is a caustics path: at least CAUSTIC_MIN_VERTICES vertices
 *   (pmc/constants.h: the paper's "over 4"), at least one specular vertex, x1 = y_k non-specular (the paper's criterion:
 *   in_caustic_class() of pmc/path_class.h, the test the eye seeds' signatures are read with).
 *   Candidate energy (pixel-average radiance at its raster point, times `scale` = N_uniform / N_L):
 *     c_k = scale * N_pixels * beta_k f_s(y_k: y_{k-1} -> camera) |cos_s| * We * |cos_cam| / d^2.
 *   One candidate is kept by reservoir sampling, P(k) = lum(c_k) / W, and carries f = c_k / P(k)
 *   (luminance W = sum lum(c_k)): E[sum over the N_L seeds of f [raster in pixel j]] = N_uniform I_C(j).
 * mode SEED_MODE_ENERGY: writes (f, W), the raster point and the candidate count.
 * mode SEED_MODE_RECORD: the same path (same random numbers) stored eye-first in the slot, in the
 *   conventions of camera_path.h (camera vertex ns = unit direction to x1; wo of x_m toward x_{m-1};
 *   VTX_REFRACT where the refracted lobe was sampled; the light end vertex an emitter_vertex): the
 *   camera vertex, the emitter vertex, the emission direction and the camera connection are the shared
 *   ones of integrators/path_ends.h, the reservoir and the header those of pmc/seed_record.h.
 * balance != 0 (caustic_weights="balance"), ENERGY mode: the kept path is also stored eye-first into
 *   `scratch` (MAX_PATH_VERTICES per work item) and w_out[i] = the light technique's balance weight w_L of it
 *   (pmc/technique_pdf.h, the same function of the stored path as the eye seeds' w_E).
 */
#include "integrators/camera_path.h"
#include "integrators/path_ends.h"
#include "integrators/path_step.h"
#include "pmc/constants.h"
#include "pmc/path_class.h"
#include "pmc/seed_record.h"
#include "pmc/technique_pdf.h"

__kernel void pmc_light_seed(SCENE_PARAMS, uint rng_seed, int mode, const __global ulong *ids,
                             const __global float *R, const __global int *slots, int n, float scale,
                             __global float4 *energy_out, __global float2 *pos_out, __global int *cand_out,
                             __global PathVertex *verts, __global PathHeader *hdr, __global uint *ray_acc,
                             int balance, float nE, float nL, __global float *w_out, __global PathVertex *scratch) {
    SceneData s = scene_bind(SCENE_ARGS);
    int i = get_global_id(0);
    if (i >= n) return;
    const __global Camera *cam = s.camera;
    ulong path_id = ids[i];
    uint rays = 0;
    PathVertex y[MAX_PATH_VERTICES];
    Rng rl = rng_init(rng_seed, RNG_PURPOSE_LIGHT, path_id, 0u);
    Rng rres = rng_init(rng_seed, RNG_PURPOSE_SEED, path_id, 1u);
    float4 u0 = rng_next4(&rl);
    float W = 0.0f;
    float3 chosen_e = (float3)(0.0f);
    int chosen_k = -1, n_cand = 0;
    float2 chosen_pos = (float2)(-1.0f);
    float3 chosen_wcam = (float3)(0.0f);
    LightSample ls;
    if (s.n_lights > 0 && sample_light(&s, u0.xyz, &ls)) {
        y[0] = emitter_vertex(&ls);
        float4 u1 = rng_next4(&rl);
        float3 d;
        /* beta: Le cos / (pdf_area pdf_dir), times the BSDF weights so far */
        float3 beta = sample_emission(&ls, u0.w, u1.xy, &d);
        float3 tp = (float3)(1.0f);
        float3 o = offset_point(&s, ls.p, ls.n, d);
        int n_spec = 0;
        int max_k = min(s.max_segments - 1, MAX_PATH_VERTICES - 2);
        for (int k = 1; k <= max_k && max3(beta) > 0.0f; ++k) {
            SurfaceHit h;
            rays += 1;
            if (!scene_intersect(&s, o, d, FLT_BIG, &h)) break;
            float3 wo = -d;   /* toward y_{k-1} */
            y[k] = make_vertex(&s, &h, wo);   /* INSIDE fixed below once the eye-side direction is known */
            if (h.light >= 0) break;          /* a light is the end of a light path (no emission on it) */
            Material mat = surface_material(&s, h.material, h.prim, h.u, h.v);
            const Material *m = &mat;
            if (m->type == MAT_NULL_BSDF) break;
            bool spec = (s.materials[h.material].flags & MAT_FLAG_SPECULAR) != 0;
            if (!spec && in_caustic_class(k + 2, 0, n_spec, 0)) {   /* x1 = y_k; a light ends the path */
                CameraConnection cc;
                if (connect_to_camera(cam, h.p, &cc)) {
                    float3 wc = cc.w;
                    float3 f = bsdf_eval(m, wo, wc, h.ns, h.ng, TRANSPORT_IMPORTANCE) * fabs(dot(wc, h.ns));
                    if (max3(f) > 0.0f) {
                        rays += 1;
                        if (camera_visible(&s, h.p, h.ng, &cc)) {
                            float3 c = beta * f * (scale * (float)(cam->width * cam->height) * cc.imp * cc.cos_cam / cc.d2);
                            float l = luminance(c);
                            if (reservoir_candidate(l)) {
                                n_cand += 1;
                                if (reservoir_offer(&W, l, &rres)) {
                                    chosen_e = c; chosen_k = k; chosen_pos = (float2)(cc.px, cc.py); chosen_wcam = wc;
                                }
                            }
                        }
                    }
                }
            }
            if (k == max_k) break;
            Rng r = rng_init(rng_seed, RNG_PURPOSE_BSDF, path_id, (uint)k);
            float4 ub = rng_next4(&r);
            BsdfSample bs;
            if (!continue_by_bsdf(m, wo, &h, ub.xyz, TRANSPORT_IMPORTANCE, &bs)) break;
            /* y_k's eye-side direction is the one just sampled */
            y[k].flags &= ~VTX_INSIDE;
            if (dot(bs.wi, h.ng) < 0.0f) y[k].flags |= VTX_INSIDE;
            y[k].flags |= sampled_lobe_flags(&bs);
            if (spec) n_spec += 1;
            beta *= bs.weight;
            tp *= bs.weight;
            o = offset_point(&s, h.p, h.ng, bs.wi);
            d = bs.wi;
            if (k >= s.rr_start) {
                float p_continue;
                if (!roulette_continues(max3(tp), ub.w, &p_continue)) break;
                beta /= p_continue;
                tp /= p_continue;
            }
        }
    }
    int ok = chosen_k > 0 && W > 0.0f && isfinite(W);
    float3 f = ok ? reservoir_energy(chosen_e, W) : (float3)(0.0f);
    if (mode == SEED_MODE_ENERGY) {
        energy_out[i] = (float4)(f, ok ? W : 0.0f);
        pos_out[i] = chosen_pos;
        cand_out[i] = n_cand;
        if (balance) {
            float wL = 1.0f;
            if (ok) {
                __global PathVertex *x = scratch + (size_t)i * MAX_PATH_VERTICES;
                store_camera_connection(x, cam, y, chosen_k, chosen_wcam);
                wL = technique_weight(&s, x, chosen_k + 2, nE, nL, 1);
            }
            w_out[i] = wL;
        }
    } else {
        int nv = chosen_k + 2, cls = 0;
        if (ok) {
            __global PathVertex *out = verts + (size_t)slots[i] * MAX_PATH_VERTICES;
            int nonspec = store_camera_connection(out, cam, y, chosen_k, chosen_wcam);
            int v2_spec = (y[chosen_k - 1].flags & VTX_SPECULAR) != 0;
            cls = path_class_of(nonspec, nv - 2, 0, v2_spec);
        }
        hdr[slots[i]] = seed_header(ok, POOL_CAUSTICS, R[i], chosen_pos, f, W, nv, cls);
    }
    atomic_add(&ray_acc[i & 63], rays);
}
