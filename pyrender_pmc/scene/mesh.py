"""Mesh files (OBJ, PLY, GLB/glTF, OFF, STL through trimesh) and the asset search path."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .shapes import Tris
from .validate import Ctx

ENV_VAR = "PYRENDER_PMC_ASSETS"


def search_folders(assets=None, asset_paths=(), scene_dir: Path = None) -> list:
    """The folders a relative mesh path is looked up in, in order:
    $PYRENDER_PMC_ASSETS (os.pathsep-separated), the ``assets=`` argument, the scene's
    ``asset_paths`` (already resolved against the scene folder), the scene folder, the cwd."""
    folders = []
    env = os.environ.get(ENV_VAR, "")
    folders += [Path(p) for p in env.split(os.pathsep) if p.strip()]
    if assets is not None:
        if isinstance(assets, (str, os.PathLike)):
            assets = [assets]
        folders += [Path(p) for p in assets]
    folders += [Path(p) for p in asset_paths]
    if scene_dir is not None:
        folders.append(Path(scene_dir))
    folders.append(Path.cwd())
    out, seen = [], set()
    for f in folders:
        key = os.path.normcase(os.path.abspath(f))
        if key not in seen:
            seen.add(key)
            out.append(f)
    return out


def resolve(ctx: Ctx, name: str, folders: list, field: str) -> Path:
    p = Path(name).expanduser()
    if p.is_absolute():
        if p.is_file():
            return p
        raise ctx.error(f"mesh file '{name}' not found (absolute path)", field)
    for folder in folders:
        cand = folder / p
        if cand.is_file():
            return cand
    listing = "".join(f"\n  {os.path.abspath(f)}" for f in folders)
    raise ctx.error(f"mesh file '{name}' not found; searched:{listing}\n"
                    f"hint: set {ENV_VAR} to the folder that holds it (several folders: separate "
                    f"them with '{os.pathsep}'), pass assets=..., or add it to the scene's 'asset_paths'",
                    field)


def load_mesh(ctx: Ctx, path: Path, field: str, shape_label: str, smooth=None) -> Tris:
    """Load a mesh file as triangles. ``smooth``: None = use the file's vertex normals if it has
    them, True = file normals or (if none) area-weighted vertex normals, False = flat."""
    import trimesh  # imported lazily: ~0.5 s, only scenes with mesh files need it

    try:
        mesh = trimesh.load(str(path), force="mesh", process=False)
    except Exception as e:  # trimesh raises many types for bad/unsupported files
        raise ctx.error(f"cannot read mesh file '{path}' for shape {shape_label}: "
                        f"{type(e).__name__}: {e}", field) from None
    if isinstance(mesh, trimesh.Scene):   # force="mesh" of an empty scene
        mesh = trimesh.util.concatenate(list(mesh.dump())) if mesh.geometry else None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ctx.error(f"mesh file '{path}' (shape {shape_label}) contains no triangles", field)

    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    bad = ~np.isfinite(v).all(axis=1)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise ctx.error(f"mesh file '{path}' (shape {shape_label}): {int(bad.sum())} vertices are not "
                        f"finite (NaN or inf), first: vertex {first} = {v[first].tolist()}", field)
    if f.min() < 0 or f.max() >= len(v):
        raise ctx.error(f"mesh file '{path}' (shape {shape_label}): face index out of range", field)

    normals = None
    has_file_normals = "vertex_normals" in getattr(mesh, "_cache", {})
    if smooth is None:
        smooth = has_file_normals
    if smooth:
        vn = np.asarray(mesh.vertex_normals, dtype=np.float64)   # computed when the file has none
        if vn.shape == v.shape:
            normals = vn[f]
    uvs = None
    uv = getattr(getattr(mesh, "visual", None), "uv", None)
    if uv is not None:
        uv = np.asarray(uv, dtype=np.float64)
        if uv.ndim == 2 and uv.shape == (len(v), 2) and np.isfinite(uv).all():
            uvs = uv[f]
    return Tris(v[f], normals, uvs, source=str(path))
