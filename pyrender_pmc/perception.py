"""What a viewer sees of a pixel's radiance: its luminance Y and Ferwerda's threshold-versus-intensity.

The bottom layer of the package's image measures (it imports nothing of pyrender_pmc): the perceptual
error of pyrender_pmc.metrics, the noise figures of pyrender_pmc.reference and the perceptual-variance
pool (integrators/pmc/pools/variance.py: β = σ² / tvi(s_d I)) all use these.

* ``luminance``: Y = 0.212671 R + 0.715160 G + 0.072169 B (Rec.709 / sRGB primaries, D65:
  ``LUMINANCE_WEIGHTS``), the project's one luminance.
* ``luminance_variance_bound``: Var(Y) bounded from per-channel variances (the film keeps no RGB
  covariances).
* ``tvi``: Ferwerda et al. 1996's threshold ΔL_t(L); takes and returns cd/m².

tvi branch (why photopic by default)
------------------------------------
Ferwerda 1996 gives a cone (photopic) and a rod (scotopic) threshold curve. A viewer looking at a
display whose white is 100 cd/m² is light-adapted: the cones' curve applies; a display's black level
(~0.1–1 cd/m²) sits at the photopic floor 10^−0.72 = 0.19 cd/m². The scotopic curve would weight
errors in dark pixels up to (0.19/0.0014)² ≈ 2e4 times more, i.e. score noise the viewer cannot see.
``branch="combined"`` gives Hoberock's single curve (the lower envelope of both, switching at
log10 L = −0.0184), ``"scotopic"`` the rod curve alone. The notes' *mesopic* factor (rpkCpp,
k = (0.8 − log10 L_wa)/3.3 between −2.5 and 0.8) blends the two tone-mapping scale factors of
Ferwerda's operator; it is not a threshold and is not used here.
"""
from __future__ import annotations

import numpy as np

LUMINANCE_WEIGHTS = (0.212671, 0.715160, 0.072169)   # Rec.709 / sRGB primaries, D65 (the project's luminance)
TVI_BRANCHES = ("photopic", "scotopic", "combined")


# ------------------------------------------------------------------------------------------ luminance

def luminance(image) -> np.ndarray:
    """Y = 0.212671 R + 0.715160 G + 0.072169 B of an HxWx3 (or HxWxC, C >= 3) image, float64."""
    a = np.asarray(image, np.float64)
    if a.ndim != 3 or a.shape[2] < 3:
        raise ValueError(f"expected an HxWx3 image, got shape {a.shape}")
    return a[..., :3] @ np.asarray(LUMINANCE_WEIGHTS)


def luminance_variance_bound(variance) -> np.ndarray:
    """Upper bound of Var(Y) from per-channel variances: (Σ w_c σ_c)² (Cauchy–Schwarz; equality when the
    channels are fully correlated, e.g. a grey scene). The film keeps no RGB covariances."""
    v = np.asarray(variance, np.float64)
    if v.ndim != 3 or v.shape[2] < 3:
        raise ValueError(f"expected an HxWx3 variance image, got shape {v.shape}")
    if not np.isfinite(v[..., :3]).all() or (v[..., :3] < 0).any():
        raise ValueError("reference variance must be finite and >= 0 (a pmc-er-e result has none: NaN)")
    return (np.sqrt(v[..., :3]) @ np.asarray(LUMINANCE_WEIGHTS)) ** 2


# ----------------------------------------------------------------------------------------------- tvi

def _log10(L):
    L = np.asarray(L, np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.log10(np.where(L > 0, L, 0.0))     # L <= 0 -> -inf: the floor branch


def tvi_photopic(L):
    """Ferwerda et al. 1996 cone threshold ΔL_t (cd/m²) at adaptation luminance L (cd/m²):

        log10 ΔL_t = −0.72                                 if log10 L <= −2.6
                   = (0.249·log10 L + 0.65)^2.7 − 0.72     if −2.6 < log10 L < 1.9
                   = log10 L − 1.255                       if log10 L >= 1.9

    (as in HDR_Toolbox TpFerwerda.m, rpkCpp FerwerdaToneMap.cpp, gotham thresholdVersusIntensity.inl).
    The published fit is continuous at the breakpoints only to the precision of its coefficients:
    at −2.6 the middle branch gives (0.0026)^2.7 − 0.72 = −0.71999990, at 1.9 it gives
    1.1231^2.7 − 0.72 = 0.64810 against 1.9 − 1.255 = 0.645 (a step of 0.0031 decades, 0.7 %).
    """
    t = _log10(L)
    mid = np.power(np.clip(0.249 * t + 0.65, 0.0, None), 2.7) - 0.72
    r = np.where(t <= -2.6, -0.72, np.where(t >= 1.9, t - 1.255, mid))
    return np.power(10.0, r)


def tvi_scotopic(L):
    """Ferwerda et al. 1996 rod threshold ΔL_t (scotopic cd/m²):

        log10 ΔL_t = −2.86                                 if log10 L <= −3.94
                   = (0.405·log10 L + 1.6)^2.18 − 2.86     if −3.94 < log10 L < −1.44
                   = log10 L − 0.395                       if log10 L >= −1.44

    Breakpoints: at −3.94 the middle branch gives (0.0043)^2.18 − 2.86 = −2.8599934; at −1.44 it gives
    1.0168^2.18 − 2.86 = −1.82301 against −1.44 − 0.395 = −1.835 (a step of 0.0120 decades, 2.8 %).
    """
    t = _log10(L)
    mid = np.power(np.clip(0.405 * t + 1.6, 0.0, None), 2.18) - 2.86
    r = np.where(t <= -3.94, -2.86, np.where(t >= -1.44, t - 0.395, mid))
    return np.power(10.0, r)


def tvi_combined(L):
    """Hoberock's single curve (gotham): scotopic below log10 L = −0.0184, photopic above; −0.0184 is
    where log10 L − 0.395 = (0.249·log10 L + 0.65)^2.7 − 0.72. It equals min(photopic, scotopic)."""
    t = _log10(L)
    return np.where(t < -0.0184, tvi_scotopic(L), tvi_photopic(L))


def tvi(L, branch: str = "photopic"):
    """Threshold-versus-intensity ΔL_t(L) in cd/m² for luminance L in cd/m² (array or scalar).
    ``branch``: "photopic" (default, see the module docstring), "scotopic" or "combined"."""
    if branch == "photopic":
        out = tvi_photopic(L)
    elif branch == "scotopic":
        out = tvi_scotopic(L)
    elif branch == "combined":
        out = tvi_combined(L)
    else:
        raise ValueError(f"tvi: unknown branch {branch!r} (known: {', '.join(TVI_BRANCHES)})")
    return out if np.ndim(out) else float(out)
