/* Test-only probes of the perturbations (pmc/perturb_*.h) and of the path-space functions of scene.h,
 * on one stored path x (tests/test_pmc_lens.py, tests/test_pmc_lens_new.py; host side: tests/pmc_probes.py). */
#include "scene.h"
#include "pmc/perturbations.h"
#include "pmc/path_class.h"

/* ---- the shared set-up of the proposal probes ------------------------------------------------------
 * Every proposal probe takes PROPOSAL_PROBE_PARAMS: n proposals (work item i: proposal i) from the stored
 * path x of n_v vertices at raster point (px, py), with the mixture over radii (radii, alpha_cdf, n_comp),
 * then its own arguments, the scratch paths (MAX_PATH_VERTICES per work item) and its output. */
#define PROPOSAL_PROBE_PARAMS uint seed, const __global PathVertex *x, float px, float py, int n_v, \
    const __global float *radii, const __global float *alpha_cdf, int n_comp, int n

/* ps set up for perturbation `kind` (one PERTURB_* bit) from x, as pmc_mutate sets it up; 0 (ps->kind =
 * PERTURB_NONE, ps->index = -1) when x's form does not fit it */
inline int probe_begin(const SceneData *s, int kind, const __global PathVertex *x, int n_v, PerturbState *ps) {
    ps->kind = perturb_select(x, n_v, kind, &ps->index);
    if (ps->kind == PERTURB_NONE) return 0;
    perturb_prepare(s, x, n_v, ps);
    return 1;
}

/* proposal i of a probe, drawn and made as pmc_mutate makes it (mutate.cl), through the perturbation
 * interface (pmc/perturbations.h): u.x picks the mixture component c, u.yz drive perturbation `kind`'s
 * proposal from x into y (the work item's path in scratch, its positions NaN until written). ps is set up
 * from x (ps.kind = PERTURB_NONE and ps.index = -1 when x's form does not fit `kind`: no proposal); ok = 1
 * when the proposal is possible, with its raster point (qx, qy), target value vy and T ratio t_ratio. */
typedef struct {
    float4 u;
    int c;
    __global PathVertex *y;
    PerturbState ps;
    int ok;
    float qx, qy, t_ratio;
    PathValue vy;
} ProbeProposal;

inline ProbeProposal probe_proposal(const SceneData *s, int kind, int i, PROPOSAL_PROBE_PARAMS,
                                    __global PathVertex *scratch) {
    ProbeProposal p;
    Rng r = rng_init(seed, RNG_PURPOSE_TEST, (ulong)i, 0u);
    p.u = rng_next4(&r);
    p.c = mixture_component(p.u.x, alpha_cdf, n_comp);
    p.y = scratch + (size_t)i * MAX_PATH_VERTICES;
    for (int j = 0; j < n_v; ++j) p.y[j].p = (float4)(NAN);
    p.ok = 0;
    p.qx = px; p.qy = py; p.t_ratio = 1.0f;
    if (!probe_begin(s, kind, x, n_v, &p.ps)) return p;
    uint rays = 0;
    p.ok = perturb_propose(s, x, n_v, &p.ps, p.u.yz, p.c, radii, alpha_cdf, n_comp, px, py, p.y, &p.qx, &p.qy, &p.vy,
                           &p.t_ratio, &rays);
    return p;
}

/* the arguments of PROPOSAL_PROBE_PARAMS, passed on */
#define PROPOSAL_PROBE_ARGS seed, x, px, py, n_v, radii, alpha_cdf, n_comp, n

/* n proposals from path x: out[i] = (dx, dy, T reported for that offset, f_y / f_x; -1 if impossible, -2 if f_x = 0) */
__kernel void probe_lens_proposals(SCENE_PARAMS, PROPOSAL_PROBE_PARAMS, __global PathVertex *scratch,
                                   __global float4 *out) {
    SceneData s = scene_bind(SCENE_ARGS);
    int i = get_global_id(0);
    if (i >= n) return;
    ProbeProposal p = probe_proposal(&s, PERTURB_LENS_VEACH, i, PROPOSAL_PROBE_ARGS, scratch);
    float2 off = lens_offset(p.u.yz, radii[p.c]);   /* the offset lens_veach_propose added */
    float T = lens_density(length(off), radii, alpha_cdf, n_comp);
    float ratio = -1.0f;
    if (p.ok) ratio = p.ps.vx.f > 0.0f ? p.vy.f / p.ps.vx.f : -2.0f;
    out[i] = (float4)(off, T, ratio);
}

/* move x by (dx, dy) into y, then y by (-dx, -dy) into z; out = (ok, max |z_j - x_j| over the prefix,
 * f_y / f_x * f_z / f_y - 1, l) */
__kernel void probe_lens_reverse(SCENE_PARAMS, const __global PathVertex *x, float px, float py, int n_v,
                                 float dx, float dy, __global PathVertex *y, __global PathVertex *z, __global float4 *out) {
    SceneData s = scene_bind(SCENE_ARGS);
    if (get_global_id(0) != 0) return;
    int l = lens_suitable(x, n_v);
    out[0] = (float4)(0.0f, 0.0f, 0.0f, (float)l);
    if (l < 0) return;
    uint rays = 0;
    float gy, gz;
    if (!lens_retrace(&s, x, n_v, l, px + dx, py + dy, y, &gy, &rays)) return;
    for (int j = l + 1; j < n_v; ++j) y[j] = x[j];
    if (!lens_retrace(&s, y, n_v, l, px, py, z, &gz, &rays)) { out[0].x = -1.0f; return; }
    float err = 0.0f;
    for (int j = 0; j <= l; ++j) err = fmax(err, length(z[j].p.xyz - x[j].p.xyz));
    PathVertex xn = x[l + 1];
    PathValue vx = lens_value(&s, x, x, l, n_v, edge_geometry(x[l].p.xyz, &xn));
    PathValue vy = lens_value(&s, y, x, l, n_v, gy);
    PathValue vz = lens_value(&s, z, x, l, n_v, gz);
    out[0] = (float4)(1.0f, err, (vy.f / vx.f) * (vz.f / vy.f) - 1.0f, (float)l);
}

/* caustics move of x by (theta, phi): out[0] = (ok, px', py', f_y), out[1] = (f_x, scale_x, scale_y, j1);
 * y receives the new prefix; then the reverse move back along x's old direction: out[2] = (ok, max
 * vertex distance to x, f_back / f_x - 1, 0) */
__kernel void probe_caustic(SCENE_PARAMS, const __global PathVertex *x, int n_v, float theta, float phi,
                            __global PathVertex *y, __global PathVertex *z, __global float4 *out) {
    SceneData s = scene_bind(SCENE_ARGS);
    if (get_global_id(0) != 0) return;
    int j1 = caustic_suitable(x, n_v);
    out[0] = (float4)(0.0f); out[1] = (float4)(0.0f, 0.0f, 0.0f, (float)j1); out[2] = (float4)(0.0f);
    if (j1 < 0) return;
    float3 cx, cy, cz;
    float fx = caustic_value(&s, x, x, j1, n_v, &cx);
    float sx = caustic_angle_scale(&s, x, x, j1);
    float3 w_old = caustic_chain_direction(x, j1);
    float3 w_new = perturb_direction(w_old, theta, phi);
    float px, py;
    uint rays = 0;
    if (!caustic_retrace(&s, x, j1, w_new, y, &px, &py, &rays)) return;
    for (int j = j1; j < n_v; ++j) y[j] = x[j];
    float fy = caustic_value(&s, y, x, j1, n_v, &cy);
    float sy = caustic_angle_scale(&s, y, x, j1);
    out[0] = (float4)(1.0f, px, py, fy);
    out[1] = (float4)(fx, sx, sy, (float)j1);
    float qx, qy;
    if (!caustic_retrace(&s, y, j1, w_old, z, &qx, &qy, &rays)) { out[2].x = -1.0f; return; }
    float err = 0.0f;
    for (int j = 0; j < j1; ++j) err = fmax(err, length(z[j].p.xyz - x[j].p.xyz));
    float fz = caustic_value(&s, z, x, j1, n_v, &cz);
    out[2] = (float4)(1.0f, err, fz / fx - 1.0f, 0.0f);
}

/* n caustics proposals from x (the mutation kernel's sampling): out[i] = (px', py', theta, ok) */
__kernel void probe_caustic_proposals(SCENE_PARAMS, PROPOSAL_PROBE_PARAMS, __global PathVertex *scratch,
                                      __global float4 *out) {
    SceneData s = scene_bind(SCENE_ARGS);
    int i = get_global_id(0);
    if (i >= n) return;
    ProbeProposal p = probe_proposal(&s, PERTURB_CAUSTIC_VEACH, i, PROPOSAL_PROBE_ARGS, scratch);
    if (p.ps.kind == PERTURB_NONE) { out[i] = (float4)(0.0f, 0.0f, 0.0f, -1.0f); return; }
    float theta = caustic_angle(p.ps.aux, p.u.y, radii[p.c]);   /* the angle caustic_veach_propose turned by */
    out[i] = (float4)(p.qx, p.qy, theta, p.ok ? 1.0f : 0.0f);
}

/* connect() and bounce() of scene.h on a stored path x (n_v vertices):
 * out[0] = connect(x1 -> x2) with x1's eye-side direction and x2's next direction (0 at the path end);
 * out[1] = (path_colour(x) * edge_geometry(x1, x2), 0) — for E D (D|L) paths the two must agree;
 * out[2 + i] for each specular vertex i: (bounce's direction . true direction to x_{i+1}, |throughput -
 * vertex colour|, 0, 1). */
__kernel void probe_connect_bounce(SCENE_PARAMS, const __global PathVertex *x, int n_v, __global float4 *out) {
    SceneData s = scene_bind(SCENE_ARGS);
    if (get_global_id(0) != 0) return;
    PathVertex a = x[1], b = x[2];
    float3 wa = normalize(x[0].p.xyz - a.p.xyz);
    float3 wb = n_v > 3 ? normalize(x[3].p.xyz - b.p.xyz) : (float3)(0.0f);
    out[0] = (float4)(connect(&s, &a, wa, &b, wb, TRANSPORT_RADIANCE), 0.0f);
    float3 c = path_colour(&s, x, x, n_v, n_v);
    out[1] = (float4)(c * edge_geometry(a.p.xyz, &b), 0.0f);
    for (int i = 1; i + 1 < n_v; ++i) {
        out[2 + i] = (float4)(0.0f);
        PathVertex v = x[i];
        if (!(v.flags & VTX_SPECULAR)) continue;
        float3 w_in = normalize(x[i - 1].p.xyz - v.p.xyz), w_out, tp;
        if (!bounce(&s, &v, w_in, TRANSPORT_RADIANCE, &w_out, &tp)) { out[2 + i] = (float4)(-2.0f, 0.0f, 0.0f, 1.0f); continue; }
        float3 truth = normalize(x[i + 1].p.xyz - v.p.xyz);
        float3 col = vertex_colour(&s, &v, x[i - 1].p.xyz, x[i + 1].p.xyz, 1);
        out[2 + i] = (float4)(dot(w_out, truth), length(tp - col), 0.0f, 1.0f);
    }
}

/* ---- the new lens perturbation (pmc/perturb_lens_new.h) ----------------------------------------- */
/* n proposals from path x as the mutation kernel draws them: out[2i] = (dx, dy, reported density, ok),
 * out[2i+1] = (raster point of the eye ray's first hit y1 re-projected by the camera (NaN if none), f_y / f_x, h) */
__kernel void probe_lens_new_proposals(SCENE_PARAMS, PROPOSAL_PROBE_PARAMS, __global PathVertex *scratch,
                                       __global float4 *out) {
    SceneData s = scene_bind(SCENE_ARGS);
    int i = get_global_id(0);
    if (i >= n) return;
    ProbeProposal p = probe_proposal(&s, PERTURB_LENS_NEW, i, PROPOSAL_PROBE_ARGS, scratch);
    out[2 * i] = (float4)(0.0f, 0.0f, 0.0f, -1.0f);
    out[2 * i + 1] = (float4)(NAN, NAN, -1.0f, (float)p.ps.index);
    if (p.ps.kind == PERTURB_NONE) return;
    float rx = NAN, ry = NAN, imp;
    float3 p1 = p.y[1].p.xyz;
    if (isfinite(p1.x) && !camera_project(s.camera, p1, &rx, &ry, &imp)) { rx = NAN; ry = NAN; }
    float dx = p.qx - px, dy = p.qy - py;
    out[2 * i] = (float4)(dx, dy, lens_new_density(sqrt(dx * dx + dy * dy), radii, alpha_cdf, n_comp), p.ok ? 1.0f : 0.0f);
    out[2 * i + 1] = (float4)(rx - px, ry - py, p.ok && p.ps.vx.f > 0.0f ? p.vy.f / p.ps.vx.f : -1.0f, (float)p.ps.index);
}

/* move x by (dx, dy) into y (full path), then y by (-dx, -dy) into z; out[0] = (ok, max |z_j - x_j| over
 * the whole path, f_y / f_x * f_z / f_y - 1, h) (ok = 2: y has C = 0), out[1] = (changed, max |y_j - x_j|, number of moved vertices, 0) */
__kernel void probe_lens_new_reverse(SCENE_PARAMS, const __global PathVertex *x, float px, float py, int n_v,
                                     float dx, float dy, __global PathVertex *y, __global PathVertex *z,
                                     __global float4 *out) {
    SceneData s = scene_bind(SCENE_ARGS);
    if (get_global_id(0) != 0) return;
    PerturbState ps;
    int movable = probe_begin(&s, PERTURB_LENS_NEW, x, n_v, &ps);
    out[0] = (float4)(0.0f, 0.0f, 0.0f, (float)ps.index);
    out[1] = (float4)(0.0f);
    if (!movable) return;
    uint rays = 0;
    float qx, qy, t;
    PathValue vy, vz;
    if (!lens_new_propose(&s, x, n_v, &ps, (float2)(0.0f), 0.0f, px + dx, py + dy, y, &qx, &qy, &vy, &t, &rays)) return;
    for (int j = ps.changed; j < n_v; ++j) y[j] = x[j];
    float moved = 0.0f, mv = 0.0f;
    for (int j = 0; j < n_v; ++j) { float e = length(y[j].p.xyz - x[j].p.xyz); mv = fmax(mv, e); if (e > 1e-6f) moved += 1.0f; }
    out[1] = (float4)((float)ps.changed, mv, moved, 0.0f);
    if (!(vy.f > 0.0f)) { out[0].x = 2.0f; return; }  /* a possible path with C = 0 (a = 0) */
    PerturbState py_s;
    if (!probe_begin(&s, PERTURB_LENS_NEW, y, n_v, &py_s) || py_s.index != ps.index) { out[0].x = -2.0f; return; }
    if (fabs(py_s.vx.f / vy.f - 1.0f) > 1e-3f) { out[0].x = -3.0f; out[0].z = py_s.vx.f / vy.f - 1.0f; return; }
    if (!lens_new_propose(&s, y, n_v, &py_s, (float2)(0.0f), 0.0f, px, py, z, &qx, &qy, &vz, &t, &rays)) { out[0].x = -1.0f; return; }
    for (int j = py_s.changed; j < n_v; ++j) z[j] = y[j];
    float err = 0.0f;
    for (int j = 0; j < n_v; ++j) err = fmax(err, length(z[j].p.xyz - x[j].p.xyz));
    out[0] = (float4)(1.0f, err, (vy.f / ps.vx.f) * (vz.f / vy.f) - 1.0f, (float)ps.index);
}

/* n proposals from path x (as probe_lens_new_proposals draws them), writing only what a density test of
 * the re-traced vertices needs: out[3i] = (dx, dy, ok, h), out[3i+1] = y[ka].p, out[3i+2] = y[kb].p
 * (NaN where the retrace stopped before writing them) */
__kernel void probe_lens_new_vertices(SCENE_PARAMS, PROPOSAL_PROBE_PARAMS, int ka, int kb,
                                      __global PathVertex *scratch, __global float4 *out) {
    SceneData s = scene_bind(SCENE_ARGS);
    int i = get_global_id(0);
    if (i >= n) return;
    ProbeProposal p = probe_proposal(&s, PERTURB_LENS_NEW, i, PROPOSAL_PROBE_ARGS, scratch);
    out[3 * i] = (float4)(0.0f, 0.0f, -1.0f, (float)p.ps.index);
    out[3 * i + 1] = out[3 * i + 2] = (float4)(NAN);
    if (p.ps.kind == PERTURB_NONE) return;
    out[3 * i] = (float4)(p.qx - px, p.qy - py, p.ok ? 1.0f : 0.0f, (float)p.ps.index);
    out[3 * i + 1] = p.y[ka].p;
    out[3 * i + 2] = p.y[kb].p;
}

/* ---- the path signature (pmc/path_class.h) ---------------------------------------------------------
 * fields[i] = (n vertices, x1 specular, specular vertices, interior emitter) -> path_signature (its
 * verdict bit PATH_SIG_CAUSTIC_CLASS is what the host's in_caustic_class reads) */
__kernel void probe_path_signature(const __global int4 *fields, __global int *out) {
    size_t i = get_global_id(0);
    int4 f = fields[i];
    out[i] = path_signature(f.x, f.y, f.z, f.w);
}
