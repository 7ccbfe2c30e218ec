/* The camera-path tracer shared by the path tracer (pt.cl) and the PMC seed kernel (pmc/seed.cl):
 * next-event estimation with MIS (power heuristic) against BSDF sampling, Russian roulette as in
 * Mitsuba 3, path length counted in segments (see pt.cl).
 *
 * Recording (for the MCMC population): with a PathRecorder the tracer stores every vertex of the
 * camera path eye-first (vertex 0 = camera) and treats each complete path it finds as a candidate:
 * every emission hit and every NEE connection, with energy e_k = its contribution to the estimate,
 * MIS weight included (so the candidates sum to the path tracer's estimate). One candidate is kept by
 * weighted reservoir sampling with P(k) = lum(e_k) / W, W = sum_k lum(e_k), and carries energy
 * e_k / P(k) (rgb; its luminance is W): E[e_k / P(k) · [x = x_k]] = e_k summed over k, so the kept
 * path with its energy is an unbiased weighted sample of the same integrand (pmc/seed_record.h, shared
 * with the light seeds of pmc/light_seed.cl; the path's ends and steps: path_ends.h, path_step.h).
 *
 * Split by path class: candidates whose class (pmc/path_class.h path_class_of, from the S/D signature) is in the
 * recorder's pt_mask are not offered to the reservoir; their energies are summed in pt_energy, to
 * be deposited as a path-tracing estimate. The reservoir then samples the remaining classes only.
 * Without `verts` the same choice is made (same random numbers) without storing the path: the PMC
 * driver traces a pool once for the energies and re-traces the seeds that get chains.
 */
#ifndef PYRENDER_PMC_CAMERA_PATH_H
#define PYRENDER_PMC_CAMERA_PATH_H

#include "scene.h"

#include "integrators/path_ends.h"
#include "integrators/path_step.h"
#include "pmc/constants.h"
#include "pmc/path_class.h"
#include "pmc/seed_record.h"

typedef struct {
    __global PathVertex *verts;  /* MAX_PATH_VERTICES slots of this path, or 0: choose without storing */
    int pt_mask;              /* PATH_CLASS_* bits estimated by path tracing: never candidates */
    float W;                     /* running sum of candidate luminance */
    float3 chosen_e;             /* energy of the kept candidate (rgb, before the 1/P(k) scaling) */
    int chosen_n;                /* its vertex count, camera vertex included */
    int chosen_nee;              /* 1: it ends with the NEE light vertex in light_vtx */
    int chosen_class;            /* PATH_CLASS_* of the kept candidate */
    float3 pt_energy;              /* summed energy of the candidates of the pt classes */
    PathVertex light_vtx;
    Rng rng;                     /* reservoir decisions */
    /* signature of the path so far */
    int nonspec;                 /* non-specular vertices among x1 .. x_seg */
    int v1_spec, v2_spec;
    int n_spec;                  /* specular vertices among x1 .. x_seg */
    int interior_emitter;        /* 1: some interior vertex lies on a light */
    int chosen_sig;              /* signature of the kept candidate (PATH_SIG_*: pmc/constants.h) */
} PathRecorder;

inline void recorder_begin(PathRecorder *rec, const __global Camera *cam, float3 d) {
    if (rec->verts) rec->verts[0] = camera_vertex(cam, d);
    rec->W = 0.0f;
    rec->chosen_e = (float3)(0.0f);
    rec->chosen_n = 0;
    rec->chosen_nee = 0;
    rec->chosen_class = 0;
    rec->pt_energy = (float3)(0.0f);
    rec->nonspec = 0;
    rec->v1_spec = 0;
    rec->v2_spec = 0;
    rec->n_spec = 0;
    rec->interior_emitter = 0;
    rec->chosen_sig = 0;
}

/* vertex seg of the camera path (wo toward the eye side); updates the signature */
inline void recorder_vertex(PathRecorder *rec, const SceneData *s, int seg, const SurfaceHit *h, float3 wo) {
    if (rec->verts) rec->verts[seg] = make_vertex(s, h, wo);
}

inline void recorder_interior(PathRecorder *rec, const SceneData *s, int seg, const SurfaceHit *h) {
    int spec = (s->materials[h->material].flags & MAT_FLAG_SPECULAR) != 0;
    if (seg == 1) rec->v1_spec = spec;
    if (seg == 2) rec->v2_spec = spec;
    if (!spec) rec->nonspec += 1;
    else rec->n_spec += 1;
    if (h->light >= 0) rec->interior_emitter = 1;
}

/* a complete path of n_vertices (its light end is vertex n_vertices - 1; the interior is
 * x1 .. x_{n-2}, whose signature the recorder holds when this is called) */
inline void recorder_candidate(PathRecorder *rec, float3 e, int n_vertices, int nee, const LightSample *ls) {
#ifdef PMC_TEST_SEED_NEE_SCALE
    if (nee) e *= PMC_TEST_SEED_NEE_SCALE;  /* deliberately wrong seed energy, only for the test that must catch it */
#endif
    float l = luminance(e);
    if (!reservoir_candidate(l)) return;
    int cls = path_class_of(rec->nonspec, n_vertices - 2, rec->v1_spec, rec->v2_spec);
    if (cls & rec->pt_mask) {   /* estimated by path tracing, never redistributed */
        rec->pt_energy += e;
        return;
    }
    if (reservoir_offer(&rec->W, l, &rec->rng)) {  /* keep with probability l / W (pmc/seed_record.h) */
        rec->chosen_e = e;
        rec->chosen_n = n_vertices;
        rec->chosen_nee = nee;
        rec->chosen_class = cls;
        rec->chosen_sig = path_signature(n_vertices, rec->v1_spec, rec->n_spec, rec->interior_emitter);
        if (nee) rec->light_vtx = emitter_vertex(ls);   /* the light end vertex */
    }
}

inline float power_heuristic(float a, float b) {
    float a2 = a * a, b2 = b * b;
    return (a2 + b2) > 0.0f ? a2 / (a2 + b2) : 0.0f;
}

/* One camera path through raster point (x, y); returns the radiance estimate (the sum of its
 * candidates). With a recorder (rec != 0) every vertex is stored and one complete path is chosen
 * among the candidates (each emission hit and each NEE connection) by luminance (see PathRecorder). */
inline float3 trace_camera_path(const SceneData *s, float x, float y, uint seed, ulong path_id, uint *rays,
                                PathRecorder *rec) {
    const __global Camera *cam = s->camera;
    float3 o = cam->origin.xyz;
    float3 d = normalize(camera_direction(cam, x, y));
    float3 L = (float3)(0.0f);
    float3 beta = (float3)(1.0f);
    float eta_scale = 1.0f;
    bool prev_delta = true;        /* the camera ray: emission is counted in full */
    float prev_pdf_sa = 0.0f;      /* solid-angle pdf of the BSDF sample that made this segment */
    float3 prev_p = o;
    if (rec) recorder_begin(rec, cam, d);
    for (int seg = 1; seg <= s->max_segments; ++seg) {
        SurfaceHit h;
        *rays += 1;
        if (!scene_intersect(s, o, d, FLT_BIG, &h)) break;
        float3 wo = -d;
        if (rec) recorder_vertex(rec, s, seg, &h, wo);  /* the emission candidate's interior is x1 .. x_{seg-1} */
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
                if (rec) recorder_candidate(rec, beta * Le * w, seg + 1, 0, 0);
            }
        }
        if (seg == s->max_segments) break;
        if (rec) recorder_interior(rec, s, seg, &h);   /* from here on x_seg is interior */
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
                            float3 e = beta * f * ls.radiance * (w / pdf_light_sa);
                            L += e;
                            if (rec) recorder_candidate(rec, e, seg + 2, 1, &ls);
                        }
                    }
                }
            }
        }
        /* continue by sampling the BSDF */
        BsdfSample bs;
        if (!continue_by_bsdf(m, wo, &h, (float3)(u0.w, u1.x, u1.y), TRANSPORT_RADIANCE, &bs)) break;
        beta *= bs.weight;
        if (rec && rec->verts) rec->verts[seg].flags |= sampled_lobe_flags(&bs);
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
            float p_continue;
            if (!roulette_continues(max3(beta) * eta_scale, u1.z, &p_continue)) break;
            beta /= p_continue;
        }
    }
    return L;
}


#endif
