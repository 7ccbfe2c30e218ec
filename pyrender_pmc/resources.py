"""Where the kernel sources and bundled scenes are, in a source tree, an editable install or a wheel.

In the repository they are the top-level ``kernels/`` and ``scenes/`` folders; a wheel ships them
inside the package as ``pyrender_pmc/kernels`` and ``pyrender_pmc/scenes`` (``package_dir`` in
setup.cfg). Both layouts are searched, package first.
"""
from __future__ import annotations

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
