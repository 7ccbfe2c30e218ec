"""Which importer reads a scene file, by its suffix.

The JSON scene format (docs/scene-format.md) is the scene layer's own (scene/loader.py). The other
formats are read by the importers of pyrender_pmc/interop, which depend on the scene layer (they build
their `Scene` with scene/builder.py), never the reverse: this table names each importer by module and
function, as a plugin entry point, and the module is imported on first use -- so loading a .json scene
imports no importer. A new format is a new importer module plus one entry here.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Callable


@dataclass(frozen=True)
class Importer:
    module: str                 # e.g. "pyrender_pmc.interop.pbrt"
    function: str               # called as function(path, assets=..., **options)
    options: tuple = ()         # the keyword arguments of load_scene it takes besides ``assets``

    def load(self) -> Callable:
        return getattr(importlib.import_module(self.module), self.function)


_GLTF = Importer("pyrender_pmc.interop.gltf", "load_gltf", ("camera",))
IMPORTERS = {
    ".pbrt": Importer("pyrender_pmc.interop.pbrt", "load_pbrt"),      # docs/formats.md
    ".gltf": _GLTF,
    ".glb": _GLTF,
}

# every suffix load_scene reads, the JSON format first
SCENE_SUFFIXES = (".json",) + tuple(IMPORTERS)
