"""The constants of kernels/pmc/constants.h, read from the header (one source of truth)."""
from __future__ import annotations

import re

from ...resources import kernel_dir


def _read():
    text = (kernel_dir() / "pmc" / "constants.h").read_text()
    return {m.group(1): int(m.group(2), 0) for m in re.finditer(r"^#define\s+([A-Z_][A-Z0-9_]*)\s+(-?\w+)\b",
                                                                 text, re.M) if not m.group(1).startswith("PYRENDER")}


C = _read()
globals().update(C)

PATH_CLASSES = {"emitter": C["PATH_CLASS_EMITTER"], "direct": C["PATH_CLASS_DIRECT"],
                "diffuse": C["PATH_CLASS_DIFFUSE"], "caustic": C["PATH_CLASS_CAUSTIC"],
                "glass": C["PATH_CLASS_GLASS"]}
PERTURBATIONS = {"lens": C["PERTURB_LENS_VEACH"], "caustic": C["PERTURB_CAUSTIC_VEACH"],
                 "lens_new": C["PERTURB_LENS_NEW"]}


def class_mask(names) -> int:
    m = 0
    for n in names:
        m |= PATH_CLASSES[n]
    return m


def class_name(value: int) -> str:
    for k, v in PATH_CLASSES.items():
        if v == value:
            return k
    return "none"
