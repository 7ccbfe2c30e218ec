"""Importers and exporters.

* :func:`load_pbrt` — pbrt-v4 scene files (``interop/pbrt.py``, docs/formats.md)
* :func:`load_gltf` — glTF 2.0 ``.gltf``/``.glb`` (``interop/gltf.py``)
* :func:`to_mitsuba_dict` — a ``mitsuba.load_dict`` description of a Scene (``interop/mitsuba.py``,
  docs/mitsuba-reference.md); also :func:`choose_mitsuba_variant`, the probed variant choice

The names are resolved on first use, so importing this package imports neither trimesh nor mitsuba.
"""
from __future__ import annotations

import importlib

_NAMES = {
    "load_pbrt": ("pbrt", "load_pbrt"),
    "load_gltf": ("gltf", "load_gltf"),
    "to_mitsuba_dict": ("mitsuba", "to_mitsuba_dict"),
    "choose_mitsuba_variant": ("mitsuba", "choose_variant"),
}

__all__ = sorted(_NAMES)


def __getattr__(name):
    if name in _NAMES:
        mod, attr = _NAMES[name]
        value = getattr(importlib.import_module(f"{__name__}.{mod}"), attr)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_NAMES))
