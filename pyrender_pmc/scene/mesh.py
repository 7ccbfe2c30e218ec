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
        if p.is_dir():
            raise ctx.error(f"mesh file '{name}' is a folder, not a mesh file", field)
        raise ctx.error(f"mesh file '{name}' not found (absolute path)", field)
    for folder in folders:
        cand = folder / p
        if cand.is_file():
            return cand
    dirs = [folder / p for folder in folders if (folder / p).is_dir()]
    if dirs:
        raise ctx.error(f"mesh file '{name}' is a folder, not a mesh file: {os.path.abspath(dirs[0])}", field)
    listing = "".join(f"\n  {os.path.abspath(f)}" for f in folders)
    raise ctx.error(f"mesh file '{name}' not found; searched:{listing}\n"
                    f"hint: set {ENV_VAR} to the folder that holds it (several folders: separate "
                    f"them with '{os.pathsep}'), pass assets=..., or add it to the scene's 'asset_paths'",
                    field)


def _format_problem(path: Path):
    """A reason when the file's bytes cannot be the format its suffix names (cheap header checks,
    before trimesh, whose errors on garbage are misleading), else None."""
    try:
        size = path.stat().st_size
        with open(path, "rb") as f:
            head = f.read(84)
    except OSError as e:
        return f"cannot open it ({e.strerror or e})"
    if size == 0:
        return "the file is empty"
    ext = path.suffix.lower()
    if ext == ".ply" and not head.startswith(b"ply"):
        return "not a PLY file (it does not start with 'ply')"
    if ext == ".stl":
        n = int.from_bytes(head[80:84], "little") if len(head) == 84 else -1
        if not (n >= 0 and size == 84 + 50 * n) and not head.lstrip().lower().startswith(b"solid"):
            return (f"neither a binary STL (its size {size} is not 84 + 50 x the {n} triangles its header "
                    "declares) nor an ASCII STL (it does not start with 'solid')")
    return None


def load_mesh(ctx: Ctx, path: Path, field: str, shape_label: str, smooth=None) -> Tris:
    """Load a mesh file as triangles. ``smooth``: None = use the file's vertex normals if it has
    them, True = file normals or (if none) area-weighted vertex normals, False = flat."""
    import trimesh  # imported lazily: ~0.5 s, only scenes with mesh files need it

    bad = _format_problem(path)
    if bad:
        raise ctx.error(f"cannot read mesh file '{path}' for shape {shape_label}: {bad}", field)
    try:
        loaded = trimesh.load(str(path), process=False)
    except ImportError as e:  # trimesh falls back to decoding unknown bytes as text with optional modules
        raise ctx.error(f"cannot read mesh file '{path}' for shape {shape_label}: not a valid "
                        f"{path.suffix or 'mesh'} file (trimesh could not parse it; {e})", field) from None
    except Exception as e:  # trimesh raises many types for bad/unsupported files
        raise ctx.error(f"cannot read mesh file '{path}' for shape {shape_label}: not a valid "
                        f"{path.suffix or 'mesh'} file ({type(e).__name__}: {e})", field) from None
    parts = list(_parts(trimesh, loaded))
    if not parts or sum(len(g.faces) for g, _ in parts) == 0:
        raise ctx.error(f"mesh file '{path}' (shape {shape_label}) contains no triangles", field)

    vs, fs, ns, uvs = [], [], [], []
    base = 0
    want_normals = smooth is not False
    for g, m in parts:
        v = np.asarray(g.vertices, dtype=np.float64)
        f = np.asarray(g.faces, dtype=np.int64)
        bad = ~np.isfinite(v).all(axis=1)
        if bad.any():
            first = int(np.flatnonzero(bad)[0])
            raise ctx.error(f"mesh file '{path}' (shape {shape_label}): {int(bad.sum())} vertices are not "
                            f"finite (NaN or inf), first: vertex {first} = {v[first].tolist()}", field)
        if len(f) and (f.min() < 0 or f.max() >= len(v)):
            raise ctx.error(f"mesh file '{path}' (shape {shape_label}): face index out of range", field)
        n = None
        if want_normals:
            n = _file_normals(g)
            if n is None and smooth:
                n = np.asarray(g.vertex_normals, dtype=np.float64)   # area/angle-weighted
        uv = getattr(getattr(g, "visual", None), "uv", None)
        uv = None if uv is None else np.asarray(uv, dtype=np.float64)
        if uv is not None and not (uv.ndim == 2 and uv.shape == (len(v), 2) and np.isfinite(uv).all()):
            uv = None
        if m is not None:                       # scene graph node transform
            v = v @ m[:3, :3].T + m[:3, 3]
            if n is not None:
                n = n @ np.linalg.inv(m[:3, :3])
            if np.linalg.det(m[:3, :3]) < 0:
                f = f[:, [0, 2, 1]]
        vs.append(v)
        fs.append(f + base)
        ns.append(n if n is not None and n.shape == v.shape else np.full_like(v, np.nan))
        uvs.append(uv if uv is not None else np.full((len(v), 2), np.nan))
        base += len(v)
    v, f = np.concatenate(vs), np.concatenate(fs)
    n = np.concatenate(ns)[f]
    uv = np.concatenate(uvs)[f]
    has_n = bool(np.isfinite(n).any())
    has_uv = bool(np.isfinite(uv).all())
    # triangles without shading normals get NaN rows here -> all-zero rows (flat) in the loader
    return Tris(v[f], n if has_n else None, uv if has_uv else None, source=os.path.abspath(path))


def _file_normals(g):
    """The vertex normals stored in the file, or None (trimesh keeps them in its cache)."""
    cache = getattr(g, "_cache", None)
    try:
        if cache is None or "vertex_normals" not in cache:
            return None
        n = np.asarray(g.vertex_normals, dtype=np.float64)
    except Exception:
        return None
    return n if n.shape == np.shape(g.vertices) else None


def _parts(trimesh, loaded):
    """(Trimesh, 4x4 transform or None) for every triangle geometry of a file: a single mesh, or
    every instance of a scene (GLB/glTF, multi-object OBJ), in the world frame of the file."""
    if isinstance(loaded, trimesh.Trimesh):
        yield loaded, None
        return
    if isinstance(loaded, trimesh.Scene):
        for node in loaded.graph.nodes_geometry:
            m, name = loaded.graph[node]
            g = loaded.geometry.get(name)
            if isinstance(g, trimesh.Trimesh) and len(g.faces):
                m = np.asarray(m, dtype=np.float64)
                yield g, (None if np.array_equal(m, np.eye(4)) else m)
