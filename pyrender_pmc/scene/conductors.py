"""Conductors in RGB: the complex IOR (eta, k) of named metals and the conversions to and from the
reflectance at normal incidence. One table for the JSON presets (scene/loader.py) and pbrt's named
metal spectra (interop/pbrt.py); the reflectance conversion is shared by the pbrt and glTF importers.
"""
from __future__ import annotations

import numpy as np

# RGB complex IOR (eta, k) of common metals, as used by pbrt-v3 / Mitsuba RGB modes.
METAL_IOR = {
    "Au": ((0.143119, 0.374957, 1.44248), (3.98316, 2.38572, 1.60322)),
    "Ag": ((0.155265, 0.116723, 0.138342), (4.82835, 3.12225, 2.14696)),
    "Cu": ((0.200438, 0.924033, 1.10221), (3.91295, 2.45285, 2.14219)),
    "Al": ((1.65746, 0.880369, 0.521229), (9.22387, 6.26952, 4.837)),
    "CuZn": ((0.444, 0.527, 1.094), (3.695, 2.765, 1.829)),
}


def ior_from_reflectance(reflectance) -> tuple:
    """(eta, k) of the conductor whose normal-incidence Fresnel reflectance is ``reflectance`` (per
    channel, clamped to [0, 0.9999]): eta = 1, k = 2 sqrt(F0) / sqrt(1 - F0) (pbrt-v4's conversion of a
    conductor "reflectance")."""
    f0 = np.clip(np.asarray(reflectance, float), 0.0, 0.9999)
    return (1.0, 1.0, 1.0), tuple(float(x) for x in 2 * np.sqrt(f0) / np.sqrt(1 - f0))


def normal_incidence_reflectance(eta, k) -> tuple:
    """Conductor Fresnel reflectance F0 at normal incidence, per channel."""
    e, kk = np.asarray(eta, float), np.asarray(k, float)
    return tuple(float(x) for x in np.clip(((e - 1) ** 2 + kk ** 2) / ((e + 1) ** 2 + kk ** 2), 0, 1))
