"""Shape transforms: a list of operations applied in order, composed into one 4x4 affine matrix.

``[{"translate": t}, {"rotate": {"axis": a, "angle": deg}}]`` first translates, then rotates
(M = R @ T, points are column vectors: p' = M p).

Normals are transformed with the inverse transpose of the linear part and renormalised.
A transform with a negative determinant (a mirror) would flip the winding-defined geometric normal
(v1 - v0) x (v2 - v0) to the other side of the surface; ``apply_to_triangles`` therefore swaps the
corners 1 and 2 of every triangle, so that the geometric normal stays on the same side of the
surface (outward stays outward, a light keeps emitting on its side).
"""
from __future__ import annotations

import math

import numpy as np

from .validate import Ctx, check_keys, number, vector, is_number

OPS = ("translate", "scale", "rotate", "matrix")


def translate(t) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = t
    return m


def scale(s) -> np.ndarray:
    m = np.eye(4)
    m[0, 0], m[1, 1], m[2, 2] = np.broadcast_to(np.asarray(s, dtype=np.float64), (3,))
    return m


def rotate(axis, angle_deg: float) -> np.ndarray:
    """Right-handed rotation by angle_deg degrees about axis (Rodrigues)."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    th = math.radians(angle_deg)
    c, s = math.cos(th), math.sin(th)
    x, y, z = a
    k = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
    r = c * np.eye(3) + s * k + (1 - c) * np.outer(a, a)
    m = np.eye(4)
    m[:3, :3] = r
    return m


def parse_transform(ctx: Ctx, spec, field: str) -> np.ndarray:
    """Parse the "transform" list of a shape into a 4x4 float64 matrix."""
    if isinstance(spec, dict):
        spec = [spec]          # a single operation is accepted without the list
    if not isinstance(spec, list):
        raise ctx.error("expected a list of operations like [{\"translate\": [x, y, z]}, "
                        "{\"scale\": s}, {\"rotate\": {\"axis\": [x, y, z], \"angle\": deg}}, "
                        "{\"matrix\": 4x4 row-major}]", field)
    m = np.eye(4)
    for i, op in enumerate(spec):
        f = f"{field}[{i}]"
        if not isinstance(op, dict) or len(op) != 1:
            raise ctx.error(f"each operation is an object with exactly one key out of {', '.join(OPS)}, "
                            f"got {op!r}", f)
        (key, val), = op.items()
        f = f"{f}.{key}"
        if key == "translate":
            step = translate(vector(ctx, val, f))
        elif key == "scale":
            if is_number(val):
                s = number(ctx, val, f)
                step = scale([s, s, s])
            else:
                step = scale(vector(ctx, val, f))
            if abs(np.linalg.det(step)) == 0.0:
                raise ctx.error("scale factors must be non-zero", f)
        elif key == "rotate":
            check_keys(ctx, val, f, ("axis", "angle"), required=("axis", "angle"))
            axis = vector(ctx, val["axis"], f + ".axis")
            if np.linalg.norm(axis) == 0.0:
                raise ctx.error("rotation axis must not be zero", f + ".axis")
            step = rotate(axis, number(ctx, val["angle"], f + ".angle"))
        elif key == "matrix":
            step = _matrix(ctx, val, f)
        else:
            raise ctx.error(f"unknown transform operation '{key}' (allowed: {', '.join(OPS)})", f)
        m = step @ m
    det = np.linalg.det(m[:3, :3])
    scale_ = max(np.abs(m[:3, :3]).max(), 1e-300)
    if not np.isfinite(det) or abs(det) <= 1e-12 * scale_ ** 3:
        raise ctx.error(f"the transform is singular (determinant {det:g})", field)
    return m


def _matrix(ctx: Ctx, val, f: str) -> np.ndarray:
    rows = val
    if isinstance(val, list) and len(val) == 16 and all(not isinstance(v, list) for v in val):
        rows = [val[i:i + 4] for i in range(0, 16, 4)]
    if not isinstance(rows, list) or len(rows) != 4:
        raise ctx.error("expected a 4x4 matrix, row-major: [[m00, m01, m02, m03], ..., [0, 0, 0, 1]] "
                        "(or 16 numbers)", f)
    m = np.array([vector(ctx, r, f"{f}[{i}]", n=4) for i, r in enumerate(rows)])
    if not np.allclose(m[3], [0, 0, 0, 1], atol=1e-9):
        raise ctx.error(f"the last row must be [0, 0, 0, 1] (affine transforms only), got {m[3].tolist()}", f)
    m[3] = [0, 0, 0, 1]
    return m


def is_identity(m: np.ndarray) -> bool:
    return bool(np.array_equal(m, np.eye(4)))


def apply_points(m: np.ndarray, p: np.ndarray) -> np.ndarray:
    """p: (..., 3) float64."""
    return p @ m[:3, :3].T + m[:3, 3]


def apply_normals(m: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Inverse transpose of the linear part, renormalised; zero rows stay zero."""
    nt = n @ np.linalg.inv(m[:3, :3])        # == (inv(A).T @ n.T).T
    length = np.linalg.norm(nt, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(length > 0, nt / np.where(length > 0, length, 1.0), 0.0)
    return out


def apply_to_triangles(m: np.ndarray, positions, normals=None, uvs=None):
    """Transform (T, 3, 3) corner positions (and (T, 3, 3) shading normals); keep the geometric
    normal on the same side of the surface when det < 0 by swapping corners 1 and 2."""
    if is_identity(m):
        return positions, normals, uvs
    positions = apply_points(m, positions)
    if normals is not None:
        normals = apply_normals(m, normals)
    if np.linalg.det(m[:3, :3]) < 0:
        positions = positions[:, [0, 2, 1]]
        if normals is not None:
            normals = normals[:, [0, 2, 1]]
        if uvs is not None:
            uvs = uvs[:, [0, 2, 1]]
    return positions, normals, uvs


def similarity_scale(m: np.ndarray):
    """If the linear part is a rotation times a uniform scale (possibly a mirror), return the scale
    factor, else None."""
    a = m[:3, :3]
    g = a.T @ a
    s2 = np.trace(g) / 3.0
    if s2 <= 0 or not np.allclose(g, s2 * np.eye(3), rtol=0, atol=1e-9 * s2):
        return None
    return math.sqrt(s2)
