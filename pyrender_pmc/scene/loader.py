"""The JSON scene format (docs/scene-format.md): a file or a dict -> `Scene`.

    scene = load_scene("scenes/cornell-box/cornell-box.json")
    scene = load_scene({"camera": {...}, "materials": {...}, "shapes": [...]})

Every invalid input raises SceneError naming the file ("<dict>" for a dict) and the field.
Nothing is cached: each call reads the files again.

``load_scene`` also takes the files of the other formats: a .pbrt, .gltf or .glb path goes to the
importer that scene/formats.py names for its suffix. The JSON format, like the importers, builds its
Scene with scene/builder.py.
"""
from __future__ import annotations

import json
import os
import warnings
from pathlib import Path

import numpy as np

from ..errors import SceneError
from .builder import SceneBuilder
from .conductors import METAL_IOR
from .formats import IMPORTERS, SCENE_SUFFIXES
from .types import (CameraDesc, MaterialDesc, Scene, MAT_CONDUCTOR, MAT_DIELECTRIC, MAT_DIFFUSE, MAT_MIRROR,
                    MAT_NULL_BSDF)
from .validate import Ctx, check_keys, number, integer, boolean, string, vector, color
from . import shapes as _shapes
from . import mesh as _mesh
from .transform import parse_transform, apply_to_triangles, apply_points, similarity_scale

TOP_KEYS = ("camera", "materials", "shapes", "integrator", "asset_paths", "description", "benchmark")
BENCHMARK_KEYS = ("caustic_crop",)
CAMERA_KEYS = ("origin", "target", "up", "fov", "resolution")
INTEGRATOR_KEYS = ("max_segments", "rr_start")

# Named interior/exterior IORs (the Mitsuba 3 table).
IOR_PRESETS = {
    "vacuum": 1.0, "helium": 1.000036, "hydrogen": 1.000132, "air": 1.000277,
    "carbon dioxide": 1.00045, "water": 1.3330, "acetone": 1.36, "ethanol": 1.361,
    "carbon tetrachloride": 1.461, "glycerol": 1.4729, "benzene": 1.501, "silicone oil": 1.52045,
    "bromine": 1.661, "water ice": 1.31, "fused quartz": 1.458, "pyrex": 1.470,
    "acrylic glass": 1.49, "polypropylene": 1.49, "bk7": 1.5046, "sodium chloride": 1.544,
    "amber": 1.55, "pet": 1.5750, "diamond": 2.419,
}

# The conductor presets of the JSON format (docs/scene-format.md): (eta, k) from the metal table.
CONDUCTOR_PRESETS = {name: METAL_IOR[name] for name in ("Au", "Ag", "Cu", "Al")}

MATERIAL_KEYS = {
    "diffuse": (("reflectance",), ()),
    "mirror": ((), ("reflectance",)),
    "dielectric": ((), ("int_ior", "ext_ior", "tint")),
    "conductor": ((), ("roughness", "alpha", "eta", "k", "material", "tint")),
    "null": ((), ()),
}


# --------------------------------------------------------------------------------------------- input

def _no_duplicates(pairs):
    d = {}
    for k, v in pairs:
        if k in d:
            raise ValueError(f"duplicate key '{k}'")
        d[k] = v
    return d


def _read_json(path: Path, label: str) -> dict:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SceneError("scene file not found", file=label) from None
    except (OSError, UnicodeDecodeError) as e:
        raise SceneError(f"cannot read scene file: {e}", file=label) from None
    try:
        return json.loads(text, object_pairs_hook=_no_duplicates)
    except json.JSONDecodeError as e:
        raise SceneError(f"invalid JSON at line {e.lineno}, column {e.colno}: {e.msg}", file=label) from None
    except ValueError as e:      # duplicate key
        raise SceneError(f"invalid scene: {e} (a repeated key would silently override the first)",
                         file=label) from None


def load_scene(path_or_dict, assets=None, *, camera=None) -> Scene:
    """Load a scene description (a .json path or a dict of the same structure), or import a pbrt-v4
    (.pbrt) or glTF 2.0 (.gltf/.glb) file (docs/formats.md; ``camera``: which glTF camera, default the
    first).

    assets: a folder or a list of folders searched for mesh files after $PYRENDER_PMC_ASSETS and
    before the scene's own 'asset_paths' (see docs/scene-format.md, "Asset search path").
    """
    if isinstance(path_or_dict, dict):
        data, label, scene_dir, source = path_or_dict, "<dict>", Path.cwd(), None
    elif isinstance(path_or_dict, (str, os.PathLike)):
        path = Path(path_or_dict)
        ext = path.suffix.lower()
        if path.is_dir():
            found = sorted(p.name for p in path.iterdir() if p.suffix.lower() in SCENE_SUFFIXES)
            raise SceneError(f"is a folder, not a scene file ({_suffix_list()} file"
                             + (f"; this folder has: {', '.join(found[:5])}" if found else "") + ")",
                             file=str(path_or_dict))
        if ext in IMPORTERS:
            importer = IMPORTERS[ext]
            options = {"camera": camera}            # the keyword arguments an importer may take
            scene = importer.load()(path, assets=assets, **{k: options[k] for k in importer.options})
            return _benchmark_sidecar(scene, path)
        label = str(path_or_dict)
        data = _read_json(path, label)
        scene_dir, source = path.parent if str(path.parent) else Path("."), str(path)
    else:
        raise TypeError(f"load_scene: expected a path or a dict, got {type(path_or_dict).__name__}")
    return _build(Ctx(label), data, scene_dir, source, assets)


def _suffix_list() -> str:
    """The suffixes load_scene reads, in words: 'a .json, .pbrt, .gltf or .glb'."""
    return "a " + ", ".join(SCENE_SUFFIXES[:-1]) + " or " + SCENE_SUFFIXES[-1]


def sidecar_path(path) -> Path:
    """``room.pbrt`` -> ``room.benchmark.json`` beside it: the benchmark settings of an imported scene."""
    path = Path(path)
    return path.with_name(path.stem + ".benchmark.json")


def _benchmark_sidecar(scene: Scene, path: Path) -> Scene:
    side = sidecar_path(path)
    if side.exists():
        label = str(side)
        data = _read_json(side, label)
        ctx = Ctx(label)
        check_keys(ctx, data, "", ("benchmark", "description"), required=("benchmark",))
        scene.caustic_crop = _benchmark(ctx, data["benchmark"], scene.camera)
    return scene


# ------------------------------------------------------------------------------------------- parts

def _benchmark(ctx: Ctx, b, camera: CameraDesc):
    """'benchmark': {"caustic_crop": [x0, y0, x1, y1]} -> the crop tuple (or None)."""
    check_keys(ctx, b, "benchmark", BENCHMARK_KEYS)
    if "caustic_crop" not in b:
        return None
    c = b["caustic_crop"]
    f = "benchmark.caustic_crop"
    if not isinstance(c, list) or len(c) != 4:
        raise ctx.error(f"expected [x0, y0, x1, y1] (pixels), got {c!r}", f)
    x0, y0, x1, y1 = (integer(ctx, v, f"{f}[{i}]") for i, v in enumerate(c))
    w, h = camera.width, camera.height
    if not (0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h):
        raise ctx.error(f"rectangle {c} is empty or outside the {w}x{h} image (need 0 <= x0 < x1 <= {w}, "
                        f"0 <= y0 < y1 <= {h}; the end is exclusive)", f)
    return (x0, y0, x1, y1)


def _camera(ctx: Ctx, c) -> CameraDesc:
    check_keys(ctx, c, "camera", CAMERA_KEYS, required=("origin", "target", "fov", "resolution"))
    origin = vector(ctx, c["origin"], "camera.origin")
    target = vector(ctx, c["target"], "camera.target")
    up = vector(ctx, c["up"], "camera.up") if "up" in c else np.array([0.0, 1.0, 0.0])
    fov = number(ctx, c["fov"], "camera.fov", lo=0.0, hi=180.0, lo_open=True, hi_open=True)
    res = c["resolution"]
    if not isinstance(res, list) or len(res) != 2:
        raise ctx.error(f"expected [width, height], got {res!r}", "camera.resolution")
    w = integer(ctx, res[0], "camera.resolution[0]")
    h = integer(ctx, res[1], "camera.resolution[1]")
    if w <= 0 or h <= 0:
        raise ctx.error(f"image size must be positive, got {w}x{h}", "camera.resolution")
    fwd = target - origin
    if np.linalg.norm(fwd) == 0:
        raise ctx.error("target equals origin: the view direction is undefined", "camera.target")
    if np.linalg.norm(up) == 0 or np.linalg.norm(np.cross(fwd, up)) <= 1e-9 * np.linalg.norm(fwd) * np.linalg.norm(up):
        raise ctx.error("'up' is zero or parallel to the view direction (target - origin)", "camera.up")
    return CameraDesc(origin=origin, target=target, up=up, fov=fov, width=w, height=h)


def _ior(ctx: Ctx, x, field: str) -> float:
    if isinstance(x, str):
        if x.lower() not in IOR_PRESETS:
            raise ctx.error(f"unknown IOR name '{x}' (known: {', '.join(IOR_PRESETS)})", field)
        return IOR_PRESETS[x.lower()]
    return number(ctx, x, field, lo=0.0, lo_open=True)


def _material(ctx: Ctx, name, m) -> MaterialDesc:
    f = f"materials.{name}"
    if not isinstance(m, dict):
        raise ctx.error(f"expected an object with a 'type', got {m!r}", f)
    if "type" not in m:
        raise ctx.error(f"required field is missing (one of: {', '.join(MATERIAL_KEYS)})", f + ".type")
    t = m["type"]
    if t not in MATERIAL_KEYS:
        raise ctx.error(f"unknown material type {t!r} (known: {', '.join(MATERIAL_KEYS)})", f + ".type")
    req, opt = MATERIAL_KEYS[t]
    check_keys(ctx, m, f, ("type",) + req + opt, required=req)
    if t == "diffuse":
        return MaterialDesc(name, MAT_DIFFUSE, albedo=color(ctx, m["reflectance"], f + ".reflectance", 0.0, 1.0))
    if t == "mirror":
        alb = color(ctx, m["reflectance"], f + ".reflectance", 0.0, 1.0) if "reflectance" in m else (1.0, 1.0, 1.0)
        return MaterialDesc(name, MAT_MIRROR, albedo=alb)
    if t == "null":
        return MaterialDesc(name, MAT_NULL_BSDF)
    tint = color(ctx, m["tint"], f + ".tint", 0.0, 1.0) if "tint" in m else (1.0, 1.0, 1.0)
    if t == "dielectric":
        return _dielectric(ctx, name, m, f, tint)
    return _conductor(ctx, name, m, f, tint)


def _dielectric(ctx: Ctx, name, m, f: str, tint) -> MaterialDesc:
    """A smooth dielectric: ior = int_ior / ext_ior (numbers or IOR_PRESETS names)."""
    int_ior = _ior(ctx, m["int_ior"], f + ".int_ior") if "int_ior" in m else 1.5
    ext_ior = _ior(ctx, m["ext_ior"], f + ".ext_ior") if "ext_ior" in m else 1.0
    if int_ior == ext_ior:
        raise ctx.error(f"int_ior equals ext_ior ({int_ior:g}): the interface would be invisible",
                        f + ".int_ior")
    return MaterialDesc(name, MAT_DIELECTRIC, albedo=tint, ior=int_ior / ext_ior)


def _conductor(ctx: Ctx, name, m, f: str, tint) -> MaterialDesc:
    """A GGX conductor: exactly one of 'roughness' (alpha = roughness^2) or 'alpha'; the complex IOR
    from a preset ('material') or from 'eta' and 'k'."""
    if ("roughness" in m) == ("alpha" in m):
        raise ctx.error("give exactly one of 'roughness' (alpha = roughness^2) or 'alpha' (GGX alpha)",
                        f + (".alpha" if "alpha" in m else ".roughness"))
    if "roughness" in m:
        r = number(ctx, m["roughness"], f + ".roughness", lo=0.0, hi=1.0, lo_open=True)
        alpha = r * r
    else:
        alpha = number(ctx, m["alpha"], f + ".alpha", lo=0.0, hi=1.0, lo_open=True)
    if "material" in m:
        if "eta" in m or "k" in m:
            raise ctx.error("give either 'material' (a preset) or 'eta' and 'k', not both", f + ".material")
        preset = m["material"]
        preset = {k.lower(): k for k in CONDUCTOR_PRESETS}.get(preset.lower(), preset) \
            if isinstance(preset, str) else preset
        if preset not in CONDUCTOR_PRESETS:
            raise ctx.error(f"unknown conductor preset {preset!r} (known: {', '.join(CONDUCTOR_PRESETS)})",
                            f + ".material")
        eta, k = CONDUCTOR_PRESETS[preset]
    else:
        for key in ("eta", "k"):
            if key not in m:
                raise ctx.error("required field is missing (or give 'material': one of "
                                f"{', '.join(CONDUCTOR_PRESETS)})", f"{f}.{key}")
        eta = color(ctx, m["eta"], f + ".eta", lo=0.0)
        k = color(ctx, m["k"], f + ".k", lo=0.0)
        if min(eta) <= 0:
            raise ctx.error(f"eta must be > 0, got {list(eta)}", f + ".eta")
    return MaterialDesc(name, MAT_CONDUCTOR, albedo=tint, alpha=alpha, eta=tuple(eta), k=tuple(k))


def _integrator(ctx: Ctx, d):
    check_keys(ctx, d, "integrator", INTEGRATOR_KEYS)
    max_seg = integer(ctx, d.get("max_segments", 32), "integrator.max_segments", lo=1)
    rr = integer(ctx, d.get("rr_start", 5), "integrator.rr_start", lo=0)
    return max_seg, rr


# ------------------------------------------------------------------------------------------- scene

def _build(ctx: Ctx, data, scene_dir: Path, source, assets) -> Scene:
    """A validated scene description -> `Scene`: the camera and settings, the materials, then the shapes
    in order, through the scene builder."""
    check_keys(ctx, data, "", TOP_KEYS, required=("camera", "materials", "shapes"))
    if "description" in data and not isinstance(data["description"], str):
        raise ctx.error("expected a string", "description")
    camera = _camera(ctx, data["camera"])
    max_seg, rr = _integrator(ctx, data.get("integrator", {}))
    caustic_crop = _benchmark(ctx, data["benchmark"], camera) if "benchmark" in data else None

    builder = SceneBuilder()
    for m in _materials(ctx, data["materials"]):
        builder.add_material(m)
    mat_index = {m.name: i for i, m in enumerate(builder.materials)}
    folders = _mesh.search_folders(assets, _asset_dirs(ctx, data.get("asset_paths", []), scene_dir), scene_dir)

    shape_list = data["shapes"]
    if not isinstance(shape_list, list) or not shape_list:
        raise ctx.error("expected a non-empty list of shapes", "shapes")
    scene_warnings, names = [], set()
    for i, s in enumerate(shape_list):
        msg = _add_shape(ctx, builder, i, s, mat_index, folders, names)
        if msg:
            warnings.warn(msg, UserWarning, stacklevel=3)
            scene_warnings.append(msg)

    if not builder.has_light:
        raise ctx.error("scene has no light: give at least one triangle shape (quad, mesh, ...) an "
                        "'emission' with positive radiance", "shapes")
    return builder.build(camera, max_segments=max_seg, rr_start=rr, source=source, warnings=scene_warnings,
                         caustic_crop=caustic_crop)


def _materials(ctx: Ctx, mats) -> list:
    """'materials': {name: material} -> [MaterialDesc] in the file's order."""
    if not isinstance(mats, dict) or not mats:
        raise ctx.error("expected a non-empty object {name: material}", "materials")
    return [_material(ctx, name, m) for name, m in mats.items()]


def _asset_dirs(ctx: Ctx, asset_paths, scene_dir: Path) -> list:
    """'asset_paths': folders relative to the scene file's folder."""
    if not isinstance(asset_paths, list):
        raise ctx.error(f"expected a list of folders, got {asset_paths!r}", "asset_paths")
    return [scene_dir / Path(string(ctx, a, f"asset_paths[{i}]")).expanduser() for i, a in enumerate(asset_paths)]


def _shape_kind(ctx: Ctx, s, f: str) -> str:
    """Check a shape entry's 'type' and its keys; returns the type."""
    if not isinstance(s, dict):
        raise ctx.error(f"expected an object with a 'type', got {s!r}", f)
    kind = s.get("type")
    if kind is None:
        raise ctx.error(f"required field is missing (one of: {', '.join(_shapes.SHAPE_KEYS)})", f + ".type")
    if kind not in _shapes.SHAPE_KEYS:
        raise ctx.error(f"unknown shape type {kind!r} (known: {', '.join(_shapes.SHAPE_KEYS)})", f + ".type")
    req, opt = _shapes.SHAPE_KEYS[kind]
    extra = () if kind == "sphere" else _shapes.TRIANGLE_KEYS
    check_keys(ctx, s, f, _shapes.COMMON_KEYS + req + opt + extra, required=("material",) + req)
    return kind


def _add_shape(ctx: Ctx, builder: SceneBuilder, i: int, s, mat_index: dict, folders, names: set):
    """Add 'shapes[i]' to the builder; returns the warning about its dropped triangles, or None."""
    f = f"shapes[{i}]"
    kind = _shape_kind(ctx, s, f)
    name = string(ctx, s["name"], f + ".name") if "name" in s else f"{kind}_{i}"
    if name in names:
        raise ctx.error(f"duplicate shape name '{name}'", f + ".name")
    names.add(name)
    shape_ctx = ctx.for_shape(name)
    mname = s["material"]
    if not isinstance(mname, str) or mname not in mat_index:
        raise ctx.error(f"unknown material {mname!r} (known: {', '.join(mat_index)})", f + ".material")
    emission = color(shape_ctx, s["emission"], f + ".emission", lo=0.0) if "emission" in s else (0.0, 0.0, 0.0)
    xf = parse_transform(shape_ctx, s["transform"], f + ".transform") if "transform" in s else None
    if kind == "sphere":
        if "emission" in s:
            raise ctx.error("emission on an analytic sphere is not supported (area lights are "
                            "triangles: use a 'mesh' sphere, or a 'quad')", f + ".emission")
        center, radius = _sphere(ctx, shape_ctx, s, f, xf)
        builder.add_sphere(center, radius, mat_index[mname], name=name)
        return None
    label = f"'{name}' ({f})"
    tris = _triangles(ctx, shape_ctx, s, f, kind, folders, label)
    p, n, uv = tris.positions, tris.normals, tris.uvs
    if xf is not None:
        p, n, uv = apply_to_triangles(xf, p, n, uv)
    p32 = p.astype(np.float32)
    if not np.isfinite(p32).all():
        raise ctx.error(f"shape {label}: vertices overflow float32 after the transform", f)
    dropped = builder.add_triangles(p32, n, uv, mat_index[mname], name=name, kind=kind, emission=emission,
                                    source=tris.source)
    if not dropped:
        return None
    return (f"{ctx.file}: shape {label}: dropped {dropped} degenerate (zero-area) triangle"
            f"{'s' if dropped != 1 else ''} of {len(p32)}")


def _sphere(ctx: Ctx, shape_ctx: Ctx, s, f: str, xf):
    """An analytic sphere's world-space (centre, radius); its transform must be a similarity."""
    center, radius = _shapes.build_sphere(shape_ctx, s, f)
    if xf is None:
        return center, radius
    sc = similarity_scale(xf)
    if sc is None:
        raise ctx.error("an analytic sphere only supports translate, rotate and uniform "
                        "scale (this transform shears or scales non-uniformly)", f + ".transform")
    return apply_points(xf, center), radius * sc


def _triangles(ctx: Ctx, shape_ctx: Ctx, s, f: str, kind: str, folders, label: str) -> _shapes.Tris:
    """A triangle shape's triangles in object space: a mesh file or a built-in shape, flipped if asked."""
    if kind == "mesh":
        fname = string(ctx, s["file"], f + ".file")
        smooth = boolean(ctx, s["smooth"], f + ".smooth") if "smooth" in s else None
        fpath = _mesh.resolve(ctx, fname, folders, f + ".file")
        tris = _mesh.load_mesh(ctx, fpath, f + ".file", label, smooth)
    else:
        tris = _shapes.BUILDERS[kind](shape_ctx, s, f)
    if "flip_normals" in s and boolean(ctx, s["flip_normals"], f + ".flip_normals"):
        tris = _shapes.flip(tris)
    return tris
