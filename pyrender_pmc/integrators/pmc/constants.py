"""The constants of kernels/pmc/constants.h, read from the header (one source of truth), and the path
classes' names (the one list of them: the ``pt_classes`` option, the statistics and the tests use it)."""
from __future__ import annotations

import re

from ...resources import kernel_dir


def _read():
    text = (kernel_dir() / "pmc" / "constants.h").read_text()
    return {m.group(1): int(m.group(2), 0) for m in re.finditer(r"^#define\s+([A-Z_][A-Z0-9_]*)\s+(-?\w+)\b",
                                                                 text, re.M) if not m.group(1).startswith("PYRENDER")}


HEADER_DEFINES = _read()
globals().update(HEADER_DEFINES)

# name -> PATH_CLASS_* bit (docs/pmc.md, "Path classes"), in the order the statistics report them
PATH_CLASSES = {"emitter": HEADER_DEFINES["PATH_CLASS_EMITTER"], "direct": HEADER_DEFINES["PATH_CLASS_DIRECT"],
                "diffuse": HEADER_DEFINES["PATH_CLASS_DIFFUSE"], "caustic": HEADER_DEFINES["PATH_CLASS_CAUSTIC"],
                "glass": HEADER_DEFINES["PATH_CLASS_GLASS"]}
PATH_CLASS_NAMES = tuple(PATH_CLASSES)


def class_mask(names) -> int:
    """The PATH_CLASS_* bit mask of path-class names (e.g. the pt_classes option: the seed kernel's pt mask)."""
    m = 0
    for n in names:
        m |= PATH_CLASSES[n]
    return m
