/* The ends of a path, shared by the eye tracer (camera_path.h), the caustics pool's light tracer
 * (pmc/light_seed.cl) and every tracer that builds paths from either end: the camera vertex x0, an
 * emitter vertex (a light sample as a path's light end, or a light subpath's first vertex y0) and the
 * first direction of a light subpath, and the connection of a surface point to the camera (raster
 * point, geometry, visibility, and the light subpath connected to the camera stored eye-first).
 *
 * Stored-path conventions (types.h PathVertex): the camera vertex's ns holds the unit direction from
 * the eye toward x1; an emitter vertex carries the light's geometric normal as ns and ng and the flags
 * VTX_EMITTER | VTX_DIFFUSE (a light's own BSDF is never used there).
 */
#ifndef PYRENDER_PMC_PATH_ENDS_H
#define PYRENDER_PMC_PATH_ENDS_H

#include "scene.h"

/* ---- the camera end ------------------------------------------------------------------------------ */
/* the camera vertex x0 of a path whose first segment leaves the eye in unit direction d */
inline PathVertex camera_vertex(const __global Camera *cam, float3 d) {
    PathVertex v;
    v.p = cam->origin; v.p.w = 1.0f;
    v.ng = (float4)(cam->forward.xyz, 0.0f);
    v.ns = (float4)(d, 0.0f);
    v.u = 0.0f; v.v = 0.0f; v.prim = -1; v.material = -1; v.flags = VTX_CAMERA; v.light = -1;
    v.pad0 = 0; v.pad1 = 0;
    return v;
}

/* a surface point p as the camera sees it: its raster point (px, py), the camera's importance `imp`
 * there (camera_project), the unit direction w from p to the eye, the squared distance d2 and the
 * cosine |w . forward| at the camera */
typedef struct {
    float px, py, imp;
    float3 w;
    float d2, cos_cam;
} CameraConnection;

/* 0 when p projects outside the image (no shadow ray: see camera_visible) */
inline int connect_to_camera(const __global Camera *cam, float3 p, CameraConnection *c) {
    if (!camera_project(cam, p, &c->px, &c->py, &c->imp)) return 0;
    float3 dc = cam->origin.xyz - p;
    c->d2 = dot(dc, dc);
    c->w = dc * rsqrt(c->d2);
    c->cos_cam = fabs(dot(c->w, cam->forward.xyz));
    return 1;
}

/* the connection's visibility: one shadow ray from p (geometric normal ng) to the eye */
inline int camera_visible(const SceneData *s, float3 p, float3 ng, const CameraConnection *c) {
    return !scene_occluded(s, p, ng, s->camera->origin.xyz, -c->w);
}

/* the light subpath y_0..y_k connected to the camera from y_k (unit direction wcam toward the eye),
 * stored eye-first: (camera, y_k, ..., y_0), k + 2 vertices. x1 = y_k gets its VTX_INSIDE flag from the
 * eye side and loses VTX_REFRACT (the connection is not a sampled lobe). Returns the number of
 * non-specular interior vertices (for path_class_of). */
inline int store_camera_connection(__global PathVertex *out, const __global Camera *cam, const PathVertex *y,
                                   int k, float3 wcam) {
    int nv = k + 2;
    out[0] = camera_vertex(cam, -wcam);
    PathVertex x1 = y[k];
    x1.flags &= ~(VTX_INSIDE | VTX_REFRACT);
    if (dot(wcam, x1.ng.xyz) < 0.0f) x1.flags |= VTX_INSIDE;
    out[1] = x1;
    int nonspec = 1;
    for (int m = 2; m < nv; ++m) {
        out[m] = y[k + 1 - m];
        if (m < nv - 1 && !(y[k + 1 - m].flags & VTX_SPECULAR)) nonspec += 1;
    }
    return nonspec;
}

/* ---- the light end ------------------------------------------------------------------------------- */
/* the emitter vertex of a light sample */
inline PathVertex emitter_vertex(const LightSample *ls) {
    PathVertex v;
    v.p = (float4)(ls->p, 1.0f);
    v.ng = (float4)(ls->n, 0.0f);
    v.ns = (float4)(ls->n, 0.0f);
    v.u = ls->b.x; v.v = ls->b.y;
    v.prim = ls->prim; v.material = ls->material; v.light = ls->light;
    v.flags = VTX_EMITTER | VTX_DIFFUSE;
    v.pad0 = 0; v.pad1 = 0;
    return v;
}

/* the first direction *d of a light subpath from the light sample: cosine-weighted about the emitting
 * side's normal, either side with probability 1/2 (u_side < 0.5: the back) when the light is two-sided.
 * Returns the subpath's throughput Le cos / (pdf_area pdf_dir), 0 where that pdf vanishes. */
inline float3 sample_emission(const LightSample *ls, float u_side, float2 u_dir, float3 *d) {
    float3 nl = ls->n;
    float side_pdf = 1.0f;
    if (ls->two_sided) { side_pdf = 0.5f; if (u_side < 0.5f) nl = -nl; }
    float3 t, b;
    make_basis(nl, &t, &b);
    float3 dl = sample_cosine_hemisphere(u_dir);
    *d = normalize(to_world(dl, nl, t, b));
    float cos0 = dl.z;
    float pdf_dir = pdf_cosine_hemisphere(cos0) * side_pdf;
    return (cos0 > 0.0f && pdf_dir > 0.0f) ? ls->radiance * (cos0 / (ls->pdf_area * pdf_dir)) : (float3)(0.0f);
}

#endif
