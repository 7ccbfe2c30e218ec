/* Test-only probes of the lens perturbation (pmc/path.h) on a path stored in slot 0. */
#include "scene.h"
#include "pmc/perturbations.h"

/* n proposals from path x: out[i] = (dx, dy, T reported for that offset, accepted-ratio f_y/f_x or -1 if impossible) */
__kernel void probe_lens_proposals(SCENE_PARAMS, uint seed, const __global PathVertex *x, float px, float py, int n_v,
                                   const __global float *radii, const __global float *alpha_cdf, int n_comp, int n,
                                   __global PathVertex *scratch, __global float4 *out) {
    SceneData s = scene_bind(SCENE_ARGS);
    int i = get_global_id(0);
    if (i >= n) return;
    Rng r = rng_init(seed, RNG_PURPOSE_TEST, (ulong)i, 0u);
    float4 u = rng_next4(&r);
    int c = mixture_component(u.x, alpha_cdf, n_comp);
    float2 off = lens_offset(u.yz, radii[c]);
    float T = lens_density(length(off), radii, alpha_cdf, n_comp);
    int l = lens_suitable(x, n_v);
    float ratio = -1.0f;
    uint rays = 0;
    __global PathVertex *y = scratch + (size_t)i * MAX_PATH_VERTICES;
    float geo_y;
    if (l >= 0 && lens_retrace(&s, x, n_v, l, px + off.x, py + off.y, y, &geo_y, &rays)) {
        PathVertex xn = x[l + 1];
        PathValue vx = lens_value(&s, x, x, l, n_v, edge_geometry(x[l].p.xyz, &xn));
        PathValue vy = lens_value(&s, y, x, l, n_v, geo_y);
        ratio = vx.f > 0.0f ? vy.f / vx.f : -2.0f;
    }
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
    float3 w_old = normalize(x[j1 - 1].p.xyz - x[j1].p.xyz);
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
__kernel void probe_caustic_proposals(SCENE_PARAMS, uint seed, const __global PathVertex *x, int n_v,
                                      const __global float *radii, const __global float *alpha_cdf, int n_comp,
                                      int n, __global PathVertex *scratch, __global float4 *out) {
    SceneData s = scene_bind(SCENE_ARGS);
    int i = get_global_id(0);
    if (i >= n) return;
    Rng r = rng_init(seed, RNG_PURPOSE_TEST, (ulong)i, 0u);
    float4 u = rng_next4(&r);
    int j1 = caustic_suitable(x, n_v);
    out[i] = (float4)(0.0f, 0.0f, 0.0f, -1.0f);
    if (j1 < 0) return;
    int c = mixture_component(u.x, alpha_cdf, n_comp);
    float scale = caustic_angle_scale(&s, x, x, j1);
    float theta = scale * LENS_R1 * exp(u.y * log(radii[c] / LENS_R1));
    float3 w_old = normalize(x[j1 - 1].p.xyz - x[j1].p.xyz);
    float3 w_new = perturb_direction(w_old, theta, 2.0f * PI_F * u.z);
    __global PathVertex *y = scratch + (size_t)i * MAX_PATH_VERTICES;
    float px, py;
    uint rays = 0;
    int ok = caustic_retrace(&s, x, j1, w_new, y, &px, &py, &rays);
    out[i] = (float4)(px, py, theta, ok ? 1.0f : 0.0f);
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
__kernel void probe_lens_new_proposals(SCENE_PARAMS, uint seed, const __global PathVertex *x, float px, float py,
                                       int n_v, const __global float *radii, const __global float *alpha_cdf,
                                       int n_comp, int n, __global PathVertex *scratch, __global float4 *out) {
    SceneData s = scene_bind(SCENE_ARGS);
    int i = get_global_id(0);
    if (i >= n) return;
    Rng r = rng_init(seed, RNG_PURPOSE_TEST, (ulong)i, 0u);
    float4 u = rng_next4(&r);
    int c = mixture_component(u.x, alpha_cdf, n_comp);
    __global PathVertex *y = scratch + (size_t)i * MAX_PATH_VERTICES;
    y[1].p = (float4)(NAN);
    PerturbState ps;
    ps.index = lens_new_suitable(x, n_v);
    out[2 * i] = (float4)(0.0f, 0.0f, 0.0f, -1.0f);
    out[2 * i + 1] = (float4)(NAN, NAN, -1.0f, (float)ps.index);
    if (ps.index < 0) return;
    lens_new_prepare(&s, x, n_v, &ps);
    float qx, qy, t_ratio;
    PathValue vy;
    uint rays = 0;
    int ok = lens_new_propose(&s, x, n_v, &ps, u.yz, radii[c], px, py, y, &qx, &qy, &vy, &t_ratio, &rays);
    float rx = NAN, ry = NAN, imp;
    float3 p1 = y[1].p.xyz;
    if (isfinite(p1.x) && !camera_project(s.camera, p1, &rx, &ry, &imp)) { rx = NAN; ry = NAN; }
    float dx = qx - px, dy = qy - py;
    out[2 * i] = (float4)(dx, dy, lens_new_density(sqrt(dx * dx + dy * dy), radii, alpha_cdf, n_comp), ok ? 1.0f : 0.0f);
    out[2 * i + 1] = (float4)(rx - px, ry - py, ok && ps.vx.f > 0.0f ? vy.f / ps.vx.f : -1.0f, (float)ps.index);
}

/* move x by (dx, dy) into y (full path), then y by (-dx, -dy) into z; out[0] = (ok, max |z_j - x_j| over
 * the whole path, f_y / f_x * f_z / f_y - 1, h) (ok = 2: y has C = 0), out[1] = (changed, max |y_j - x_j|, number of moved vertices, 0) */
__kernel void probe_lens_new_reverse(SCENE_PARAMS, const __global PathVertex *x, float px, float py, int n_v,
                                     float dx, float dy, __global PathVertex *y, __global PathVertex *z,
                                     __global float4 *out) {
    SceneData s = scene_bind(SCENE_ARGS);
    if (get_global_id(0) != 0) return;
    PerturbState ps;
    ps.index = lens_new_suitable(x, n_v);
    out[0] = (float4)(0.0f, 0.0f, 0.0f, (float)ps.index);
    out[1] = (float4)(0.0f);
    if (ps.index < 0) return;
    lens_new_prepare(&s, x, n_v, &ps);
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
    py_s.index = lens_new_suitable(y, n_v);
    if (py_s.index != ps.index) { out[0].x = -2.0f; return; }
    lens_new_prepare(&s, y, n_v, &py_s);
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
__kernel void probe_lens_new_vertices(SCENE_PARAMS, uint seed, const __global PathVertex *x, float px, float py,
                                      int n_v, const __global float *radii, const __global float *alpha_cdf,
                                      int n_comp, int n, int ka, int kb, __global PathVertex *scratch,
                                      __global float4 *out) {
    SceneData s = scene_bind(SCENE_ARGS);
    int i = get_global_id(0);
    if (i >= n) return;
    Rng r = rng_init(seed, RNG_PURPOSE_TEST, (ulong)i, 0u);
    float4 u = rng_next4(&r);
    int c = mixture_component(u.x, alpha_cdf, n_comp);
    __global PathVertex *y = scratch + (size_t)i * MAX_PATH_VERTICES;
    for (int j = 0; j < n_v; ++j) y[j].p = (float4)(NAN);
    PerturbState ps;
    ps.index = lens_new_suitable(x, n_v);
    out[3 * i] = (float4)(0.0f, 0.0f, -1.0f, (float)ps.index);
    out[3 * i + 1] = out[3 * i + 2] = (float4)(NAN);
    if (ps.index < 0) return;
    lens_new_prepare(&s, x, n_v, &ps);
    float qx, qy, t_ratio;
    PathValue vy;
    uint rays = 0;
    int ok = lens_new_propose(&s, x, n_v, &ps, u.yz, radii[c], px, py, y, &qx, &qy, &vy, &t_ratio, &rays);
    out[3 * i] = (float4)(qx - px, qy - py, ok ? 1.0f : 0.0f, (float)ps.index);
    out[3 * i + 1] = y[ka].p;
    out[3 * i + 2] = y[kb].p;
}
