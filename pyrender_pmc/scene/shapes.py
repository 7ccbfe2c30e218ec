"""Built-in shapes: quad, triangles, box (triangles) and sphere (analytic).

Builders return a ``Tris`` (float64 corner arrays, model space) that the loader transforms,
validates and concatenates. No per-triangle Python loops.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from .validate import Ctx, array, vector, number

QUAD_UV = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])


@dataclass
class Tris:
    positions: np.ndarray                  # (T, 3, 3) float64
    normals: Optional[np.ndarray] = None   # (T, 3, 3) shading normals, None = flat
    uvs: Optional[np.ndarray] = None       # (T, 3, 2)
    source: Optional[str] = None           # mesh file


def quad_triangles(v: np.ndarray) -> np.ndarray:
    """The two triangles (v0, v1, v2) and (v0, v2, v3); no reordering."""
    return np.stack([v[[0, 1, 2]], v[[0, 2, 3]]])


def build_quad(ctx: Ctx, spec: dict, field: str) -> Tris:
    verts = spec["vertices"]
    if not isinstance(verts, list) or len(verts) != 4:
        raise ctx.error(f"a quad has exactly 4 vertices [v0, v1, v2, v3], got {verts!r}", field + ".vertices")
    v = np.array([vector(ctx, p, f"{field}.vertices[{i}]") for i, p in enumerate(verts)])
    return Tris(quad_triangles(v), None, quad_triangles(QUAD_UV))


def build_triangles(ctx: Ctx, spec: dict, field: str) -> Tris:
    v = array(ctx, spec["vertices"], field + ".vertices", 3)
    idx = array(ctx, spec["indices"], field + ".indices", 3, kind="int")
    bad = (idx < 0) | (idx >= len(v))
    if bad.any():
        row = int(np.flatnonzero(bad.any(axis=1))[0])
        raise ctx.error(f"index out of range (there are {len(v)} vertices): {idx[row].tolist()}",
                        f"{field}.indices[{row}]")
    normals = None
    if "normals" in spec:
        n = array(ctx, spec["normals"], field + ".normals", 3)
        if len(n) != len(v):
            raise ctx.error(f"expected one normal per vertex ({len(v)}), got {len(n)}", field + ".normals")
        normals = n[idx]
    uvs = None
    if "uvs" in spec:
        uv = array(ctx, spec["uvs"], field + ".uvs", 2)
        if len(uv) != len(v):
            raise ctx.error(f"expected one uv per vertex ({len(v)}), got {len(uv)}", field + ".uvs")
        uvs = uv[idx]
    return Tris(v[idx], normals, uvs)


# Box faces as quads of corner ids; corner id bits: x = bit 0, y = bit 1, z = bit 2 (0 = min, 1 = max).
# Each quad is ordered so that (v1 - v0) x (v2 - v0) points out of the box.
_BOX_FACES = np.array([
    [0, 4, 6, 2],   # -x
    [1, 3, 7, 5],   # +x
    [0, 1, 5, 4],   # -y
    [2, 6, 7, 3],   # +y
    [0, 2, 3, 1],   # -z
    [4, 5, 7, 6],   # +z
])


def build_box(ctx: Ctx, spec: dict, field: str) -> Tris:
    lo = vector(ctx, spec["min"], field + ".min")
    hi = vector(ctx, spec["max"], field + ".max")
    if not np.all(hi > lo):
        raise ctx.error(f"'max' must be greater than 'min' in every coordinate (min {lo.tolist()}, "
                        f"max {hi.tolist()})", field + ".max")
    ids = np.arange(8)
    corners = np.stack([np.where(ids & 1, hi[0], lo[0]), np.where(ids & 2, hi[1], lo[1]),
                        np.where(ids & 4, hi[2], lo[2])], axis=1)
    quads = corners[_BOX_FACES]                                       # (6, 4, 3)
    tris = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]], axis=0)
    order = np.array([0, 6, 1, 7, 2, 8, 3, 9, 4, 10, 5, 11])          # keep each face's pair together
    uv = np.concatenate([np.broadcast_to(QUAD_UV[[0, 1, 2]], (6, 3, 2)),
                         np.broadcast_to(QUAD_UV[[0, 2, 3]], (6, 3, 2))], axis=0)
    return Tris(tris[order], None, uv[order].copy())


def build_sphere(ctx: Ctx, spec: dict, field: str):
    center = vector(ctx, spec["center"], field + ".center")
    radius = number(ctx, spec["radius"], field + ".radius", lo=0.0, lo_open=True)
    return center, radius


# type -> (builder, required keys, optional keys), common keys added by the loader
SHAPE_KEYS = {
    "quad": (("vertices",), ()),
    "triangles": (("vertices", "indices"), ("normals", "uvs")),
    "box": (("min", "max"), ()),
    "sphere": (("center", "radius"), ()),
    "mesh": (("file",), ("smooth",)),
}
COMMON_KEYS = ("type", "name", "material", "emission", "transform")
TRIANGLE_KEYS = ("flip_normals",)     # only on triangle shapes

BUILDERS = {"quad": build_quad, "triangles": build_triangles, "box": build_box}


def flip(t: Tris) -> Tris:
    """flip_normals: reverse the winding (corners 1 <-> 2) and negate the shading normals."""
    return Tris(t.positions[:, [0, 2, 1]],
                None if t.normals is None else -t.normals[:, [0, 2, 1]],
                None if t.uvs is None else t.uvs[:, [0, 2, 1]], t.source)
