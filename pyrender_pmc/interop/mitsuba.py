"""Export a :class:`~pyrender_pmc.scene.types.Scene` to Mitsuba 3, the independent reference renderer.

``to_mitsuba_dict(scene)`` returns a dict for ``mitsuba.load_dict`` describing the same scene, camera,
film and integrator settings; :func:`render` loads and renders it and returns an HxWx3 float32 linear
image laid out like ours (row 0 at the top). See docs/mitsuba-reference.md for the feature mapping.

Mitsuba is optional (``pip install mitsuba``); importing this module does not import it.

Mapping, in short:

* camera: ``perspective``, ``fov_axis="y"``, ``to_world = look_at(origin, target, up)``. Mitsuba's
  look_at puts the camera's +x ("left") at ``up x forward``, and its image x runs along −x_camera, so
  the image's right is ``forward x up``: the same handedness as ours (checked by
  ``tests/test_peer_mitsuba.py::test_handedness``: the red wall is on the left). No mirroring needed.
  A left-handed camera (``CameraDesc.handedness == "left"``, pbrt imports: our image is mirrored) gets
  ``to_world = look_at(...) @ scale(-1, 1, 1)`` (checked on ``cornell-box-specular.pbrt`` by
  ``tests/test_peer_mitsuba_scenes.py``: red wall on the right in both).
* not exported (``NotImplementedError``): two-sided emitters (Mitsuba's ``area`` is one-sided) and
  textured materials.
* film: ``hdrfilm``, ``rgb``, float32, ``box`` reconstruction filter (Mitsuba's box has a fixed radius of
  0.5 px, the same as ours); sampler ``independent``; integrator ``path`` with
  ``max_depth = scene.max_segments``, ``rr_depth = scene.rr_start``, ``hide_emitters = False``.
* triangles are grouped by (material, emission) into ``mi.Mesh`` objects built in memory, three
  unshared vertices per triangle in our winding, so Mitsuba's face normal is (p1 − p0) x (p2 − p0) like
  ours and one-sided area emitters emit on the same side. Per-corner shading normals become vertex
  normals (a group with any non-zero normal gets vertex normals; its flat triangles get their
  geometric normal).
* BSDFs: diffuse → ``twosided(diffuse)``; mirror → ``twosided(conductor, material="none")`` with
  ``specular_reflectance`` = tint; dielectric → ``dielectric`` (``int_ior = ior``, ``ext_ior = 1``, tints
  on both lobes); conductor → ``twosided(roughconductor, ggx, alpha, eta, k)`` (NB: Mitsuba's GGX uses the
  separable Smith G, ours the height-correlated one: a small model difference at high alpha); null →
  ``diffuse`` with reflectance 0. Emission → ``area`` emitter with rgb radiance.
* spheres → Mitsuba ``sphere`` (center, radius).
"""
from __future__ import annotations

import numpy as np

from ..scene.types import (MAT_CONDUCTOR, MAT_DIELECTRIC, MAT_DIFFUSE, MAT_MIRROR, MAT_NULL_BSDF,
                           Scene)

DEFAULT_VARIANTS = ("llvm_ad_rgb", "scalar_rgb")


def available() -> bool:
    """True when mitsuba can be imported."""
    try:
        import mitsuba  # noqa: F401
        return True
    except Exception:
        return False


def set_variant(variant: str | None = None) -> str:
    """Select a Mitsuba variant (default: ``llvm_ad_rgb`` if it loads, else ``scalar_rgb``); returns it."""
    import mitsuba as mi
    if variant is not None:
        if mi.variant() != variant:
            mi.set_variant(variant)
        return variant
    cur = mi.variant()
    if cur in DEFAULT_VARIANTS:
        return cur
    err = None
    for v in DEFAULT_VARIANTS:
        try:
            mi.set_variant(v)
            return v
        except Exception as e:  # llvm variant without libLLVM
            err = e
    raise RuntimeError(f"no usable Mitsuba variant among {DEFAULT_VARIANTS}: {err}")


def _rgb(v):
    return {"type": "rgb", "value": [float(x) for x in v]}


def bsdf_dict(m) -> dict:
    """The Mitsuba BSDF dict for one of our MaterialDesc."""
    if m.type == MAT_DIFFUSE:
        return {"type": "twosided", "bsdf": {"type": "diffuse", "reflectance": _rgb(m.albedo)}}
    if m.type == MAT_MIRROR:
        return {"type": "twosided", "bsdf": {"type": "conductor", "material": "none",
                                             "specular_reflectance": _rgb(m.albedo)}}
    if m.type == MAT_DIELECTRIC:
        return {"type": "dielectric", "int_ior": float(m.ior), "ext_ior": 1.0,
                "specular_reflectance": _rgb(m.albedo), "specular_transmittance": _rgb(m.albedo)}
    if m.type == MAT_CONDUCTOR:
        return {"type": "twosided", "bsdf": {"type": "roughconductor", "distribution": "ggx",
                                             "alpha": float(m.alpha), "eta": _rgb(m.eta), "k": _rgb(m.k),
                                             "sample_visible": True}}
    if m.type == MAT_NULL_BSDF:
        return {"type": "diffuse", "reflectance": _rgb((0.0, 0.0, 0.0))}
    raise ValueError(f"material {m.name!r}: unknown type {m.type}")


def _mesh(mi, name, pos, nrm, bsdf, emission):
    """An in-memory mi.Mesh with unshared vertices (3 per triangle, our winding)."""
    t = pos.shape[0]
    has_n = bool(np.any(nrm != 0))
    props = mi.Properties()
    props["bsdf"] = mi.load_dict(bsdf)
    if emission is not None:
        props["emitter"] = mi.load_dict({"type": "area", "radiance": _rgb(emission)})
    mesh = mi.Mesh(name, 3 * t, t, props, has_vertex_normals=has_n, has_vertex_texcoords=False)
    params = mi.traverse(mesh)
    params["vertex_positions"] = mi.Float(np.ascontiguousarray(pos, np.float32).ravel())
    params["faces"] = mi.UInt32(np.arange(3 * t, dtype=np.uint32))
    if has_n:
        n = np.array(nrm, np.float32)
        ng = np.cross(pos[:, 1] - pos[:, 0], pos[:, 2] - pos[:, 0])
        ng /= np.maximum(np.linalg.norm(ng, axis=1, keepdims=True), 1e-30)
        flat = ~np.any(n.reshape(t, 9) != 0, axis=1)
        n[flat] = ng[flat, None, :]
        n /= np.maximum(np.linalg.norm(n, axis=2, keepdims=True), 1e-30)
        params["vertex_normals"] = mi.Float(n.ravel())
    params.update()
    return mesh


def to_mitsuba_dict(scene: Scene, resolution=None, spp: int = 64, seed: int = 0, variant=None) -> dict:
    """A ``mitsuba.load_dict`` description of ``scene`` (selects the Mitsuba variant, see set_variant)."""
    set_variant(variant)
    import mitsuba as mi
    cam = scene.camera
    w, h = resolution if resolution is not None else (cam.width, cam.height)
    if scene.tri_two_sided is not None and np.any(np.asarray(scene.tri_two_sided, bool)
                                                  & (np.asarray(scene.tri_emission).max(axis=1) > 0)):
        raise NotImplementedError("Mitsuba export: two-sided emitters (Scene.tri_two_sided) are not "
                                  "supported (Mitsuba's area emitter is one-sided)")
    if any(getattr(m, "texture", -1) >= 0 for m in scene.materials):
        raise NotImplementedError("Mitsuba export: textured materials (MaterialDesc.texture) are not "
                                  "supported")
    to_world = mi.ScalarTransform4f().look_at(
        origin=[float(x) for x in cam.origin], target=[float(x) for x in cam.target],
        up=[float(x) for x in cam.up])
    if getattr(cam, "handedness", "right") == "left":
        # our image is mirrored (image right = up x forward): flip the camera-space x axis
        to_world = to_world @ mi.ScalarTransform4f().scale([-1.0, 1.0, 1.0])
    elif getattr(cam, "handedness", "right") != "right":
        raise ValueError(f"camera handedness {cam.handedness!r}: expected 'right' or 'left'")
    d = {
        "type": "scene",
        "integrator": {"type": "path", "max_depth": int(scene.max_segments),
                       "rr_depth": int(scene.rr_start), "hide_emitters": False},
        "sensor": {
            "type": "perspective",
            "fov": float(cam.fov), "fov_axis": "y",
            "near_clip": 1e-3, "far_clip": 1e7,
            "to_world": to_world,
            "film": {"type": "hdrfilm", "width": int(w), "height": int(h), "pixel_format": "rgb",
                     "component_format": "float32", "rfilter": {"type": "box"}},
            "sampler": {"type": "independent", "sample_count": int(spp), "seed": int(seed)},
        },
    }
    bsdfs = [bsdf_dict(m) for m in scene.materials]
    pos = np.asarray(scene.positions, np.float32)
    nrm = np.asarray(scene.normals, np.float32)
    em = np.asarray(scene.tri_emission, np.float32)
    mat = np.asarray(scene.tri_material)
    groups: dict = {}
    for i in range(scene.n_triangles):
        e = tuple(float(x) for x in em[i]) if em[i].max() > 0 else None
        groups.setdefault((int(mat[i]), e), []).append(i)
    for gi, ((mi_, e), idx) in enumerate(groups.items()):
        idx = np.asarray(idx)
        name = f"mesh_{gi}_{scene.materials[mi_].name}" + ("_light" if e is not None else "")
        d[name] = _mesh(mi, name, pos[idx], nrm[idx], bsdfs[mi_], e)
    for si in range(scene.n_spheres):
        c = scene.spheres[si]
        d[f"sphere_{si}"] = {"type": "sphere", "center": [float(c[0]), float(c[1]), float(c[2])],
                             "radius": float(c[3]), "bsdf": bsdfs[int(scene.sphere_material[si])]}
    return d


def load(scene: Scene, resolution=None, spp: int = 64, seed: int = 0, variant=None):
    """The ``mi.Scene`` for ``scene``."""
    import mitsuba as mi
    return mi.load_dict(to_mitsuba_dict(scene, resolution=resolution, spp=spp, seed=seed, variant=variant))


def render(mscene, spp: int = 64, seed: int = 0) -> np.ndarray:
    """Render a loaded ``mi.Scene``: HxWx3 float32 linear RGB, row 0 at the top (like ours)."""
    import mitsuba as mi
    img = mi.render(mscene, spp=int(spp), seed=int(seed))
    return np.array(img, dtype=np.float32)[..., :3]
