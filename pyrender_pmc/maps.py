"""Per-pixel maps of a PMC-ER-E render (issue 9): ``RenderResult.stats["maps"]`` holds HxW arrays —

* ``beta``: the perceptual variance β = σ²/tvi(s_d I) the variance pool drew its last iteration's
  extra positions from (only with a variance pool, docs/regeneration.md);
* ``seed_counts``: seeds of all pools and iterations whose raster point lies in the pixel (eye positions
  and light seeds);
* ``caustic_seeds``: the caustics pool's kept light seeds per pixel (its yield; with a caustics pool).

:func:`save_maps` writes them next to an image as NAME_beta.exr / .png, NAME_seeds.exr / .png and
NAME_caustic_seeds.exr / .png: EXR linear (the values), PNG a heatmap normalised to the map's maximum.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

FILE_NAMES = {"beta": "beta", "seed_counts": "seeds", "caustic_seeds": "caustic_seeds"}

# a dark-blue -> purple -> orange -> yellow ramp (sRGB), linearly interpolated
_RAMP = np.array([[0.0, 0.0, 0.02], [0.25, 0.04, 0.45], [0.7, 0.15, 0.45], [0.98, 0.55, 0.1], [1.0, 1.0, 0.75]])


def heatmap(a: np.ndarray) -> np.ndarray:
    """HxW values -> HxWx3 linear RGB of the ramp at a / max(a) (all zero: the ramp's start)."""
    from .imageio import srgb_to_linear
    a = np.asarray(a, np.float64)
    m = float(np.nanmax(a)) if a.size else 0.0
    t = np.clip(np.nan_to_num(a / m if m > 0 else np.zeros_like(a)), 0.0, 1.0) * (len(_RAMP) - 1)
    i = np.minimum(np.floor(t).astype(int), len(_RAMP) - 2)
    f = (t - i)[..., None]
    srgb = _RAMP[i] * (1 - f) + _RAMP[i + 1] * f
    return srgb_to_linear(srgb).astype(np.float32)


def save_maps(maps: dict, base) -> list:
    """Write every map of ``maps`` ({name: HxW}) as BASE_<name>.exr (linear values) and .png (heatmap);
    BASE is the image's name without extension. Returns the paths written."""
    from .imageio import write_image
    base = Path(base)
    out = []
    for name, a in (maps or {}).items():
        a = np.asarray(a, np.float32)
        if a.ndim != 2:
            continue
        stem = f"{base.name}_{FILE_NAMES.get(name, name)}"
        out.append(write_image(base.with_name(stem + ".exr"), np.repeat(a[..., None], 3, axis=-1)))
        out.append(write_image(base.with_name(stem + ".png"), heatmap(a)))
    return out
