"""Where the kernel sources and bundled scenes are, in a source tree, an editable install or a wheel.

In the repository they are the top-level ``kernels/`` and ``scenes/`` folders; a wheel ships them
inside the package as ``pyrender_pmc/kernels`` and ``pyrender_pmc/scenes`` (``package_dir`` in
setup.cfg). Both layouts are searched, package first.
"""
from __future__ import annotations

import os
from pathlib import Path

_PKG = Path(__file__).resolve().parent


def _find(name: str, marker: str) -> Path:
    for cand in (_PKG / name, _PKG.parent / name):
        if (cand / marker).exists():
            return cand
    raise FileNotFoundError(
        f"pyrender_pmc: cannot find the {name}/ folder (looked in {_PKG / name} and {_PKG.parent / name}); "
        "the installation is incomplete")


def kernel_dir() -> Path:
    return _find("kernels", "common/types.h")


def scene_dir() -> Path:
    return _find("scenes", "cornell-box/cornell-box.json")


SCENE_SUFFIXES = (".json", ".pbrt", ".gltf", ".glb")


def bundled_scenes() -> dict:
    """{name: main scene file} of the bundled scenes (``scenes/<name>/<name>.<json|pbrt|...>``)."""
    out = {}
    for d in sorted(p for p in scene_dir().iterdir() if p.is_dir()):
        for suf in SCENE_SUFFIXES:
            f = d / f"{d.name}{suf}"
            if f.is_file():
                out[d.name] = f
                break
    return out


def scene_assets(path) -> list:
    """The relative asset file names a bundled scene file refers to (JSON ``shapes[].file``; pbrt
    ``"string filename"`` of Shape and Texture directives), without loading any of them."""
    import json
    import re
    path = Path(path)
    if path.suffix == ".json":
        data = json.loads(path.read_text())
        return [s["file"] for s in data.get("shapes", []) if isinstance(s, dict) and "file" in s]
    if path.suffix == ".pbrt":
        names, directive = [], None
        for line in path.read_text().splitlines():
            line = line.split("#", 1)[0]
            m = re.match(r"\s*([A-Z][A-Za-z]+)\b", line)
            if m:
                directive = m.group(1)
            if directive in ("Shape", "Texture"):
                names += re.findall(r'"string filename"\s*\[\s*"([^"]+)"', line)
        return names
    return []


def missing_assets(path) -> list:
    """The asset files of ``path`` that the asset search path (PYRENDER_PMC_ASSETS, the scene folder,
    the cwd; scene/mesh.py) does not find."""
    from .scene.mesh import search_folders
    path = Path(path)
    folders = search_folders(None, (), path.parent)
    miss = []
    for name in scene_assets(path):
        p = Path(name).expanduser()
        if p.is_absolute() and p.is_file() or any((f / p).is_file() for f in folders):
            continue
        miss.append(name)
    return miss


def resolve_scene(name_or_path) -> Path:
    """A scene file path, or the name of a bundled scene (``dragon`` -> .../scenes/dragon/dragon.json)."""
    p = Path(name_or_path)
    if p.exists() or p.suffix or os.sep in str(name_or_path):
        return p
    scenes = bundled_scenes()
    if str(name_or_path) in scenes:
        return scenes[str(name_or_path)]
    return p
