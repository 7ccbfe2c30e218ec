"""Image error metrics for the benchmarks (issue 10): the perceptual error Err, relMSE, efficiency.

    from pyrender_pmc import metrics, reference
    ref = reference.load_whole_image_reference("benchmarks/references/cbox")   # mean, variance, spp
    s = metrics.display_scale_from_reference(ref.image)                   # the SAME s for every method
    err = metrics.perceptual_error(result.image, ref.image, display_scale=s)
    metrics.reference_noise_ok(ref.image, ref.variance, err, display_scale=s)   # raises if ref noise dominates
    eff = metrics.efficiency(result.stats["seconds"]["render"], err)

**What this reconstructs, and what could not be checked.** Lai et al.'s Table 1 reports "Err" and
"Eff" under "the perceptually-based mean squared efficiency (P-Eff) metric defined in [13]" (Fan's PhD
thesis, UW-Madison 2006). The thesis body was **not reachable** (the project's background notes,
mcmc-background.md §0 and §3.2, kept outside this repository), so the exact definition is unknown.
This module implements the reconstruction the notes recommend and the issue asks for:

    Err  = mean over pixels of ( s·(Y − Y_ref) / tvi(s·Y_ref) )²        (perceptual_error)
    Eff  = 1 / (Time × Err)                                             (efficiency)

with Y the Rec.709/sRGB luminance (weights 0.212671, 0.715160, 0.072169, the project's `luminance`),
tvi Ferwerda et al.'s threshold-versus-intensity function and s an explicit display scale from scene
units to cd/m². The paper's own β weighting (§3, "σ²/tvi(I)") also uses tvi on pixel radiance. The
identity Eff = 1/(Time × Err) holds for 10 of the 12 rows of Table 1 to the printed precision; the
Room +Lens and Room +Lens+Reg rows do not (tests/test_metrics.py quotes the numbers).

Conventions
-----------
* Images are HxWx3 (extra channels are ignored), linear, in scene units. Row 0 is the top.
* ``crop`` = (x0, y0, x1, y1): the half-open pixel rectangle columns [x0, x1), rows [y0, y1), in the
  image's own pixels. Every metric takes it; the mean is then over the crop's pixels only. The display
  scale is **not** re-derived from the crop: pass the full-image s (the default derives it from the
  whole reference, before cropping), so a crop's Err is comparable with the full image's.
* ``tvi`` takes and returns cd/m².

Display scale s (why the default)
---------------------------------
tvi needs absolute luminance, while renderer radiance has arbitrary units, so s must be chosen; Err
depends on it except where tvi is Weber-like (log10 L ≥ 1.9, where tvi ∝ L and the ratio is scale-free).
The default, :func:`display_scale_from_reference`, maps the **99th percentile** of the reference's
luminance to **100 cd/m²**, i.e. the image is shown on a 100 cd/m² display with an exposure that
clips 1 % of the pixels. Reasons: (1) Hoberock's contemporaneous tvi metric (notes §3.2, gotham
``imgstat.cpp``) scales display-referred images by ``displayMax = 100`` cd/m², i.e. display white =
100 cd/m²; our images are scene-referred, and "white" has to come from the image; (2) the mean is
dominated by small visible emitters (the Cornell box's light is ~100x the walls) and the maximum by a
single firefly, while a high percentile is robust to both; (3) the scale is derived from the
reference only, so both images (and every method) are scored with the same s. Pass ``display_scale=``
to fix a constant instead (recorded with the results).

Where the rest lives
--------------------
Luminance and tvi (with the choice of the photopic branch) are pyrender_pmc.perception, the package's
bottom layer; loading and pooling stored references is pyrender_pmc.reference. ``metrics.luminance``,
``metrics.tvi``, ``metrics.LUMINANCE_WEIGHTS``, ``metrics.load_reference``, ``metrics.pool_references``
and ``metrics.Reference`` are the same objects, re-exported for the callers that import them from here.
"""
from __future__ import annotations

import numpy as np

from .errors import PyrenderPMCError
from .perception import (LUMINANCE_WEIGHTS, TVI_BRANCHES, luminance, luminance_variance_bound,  # noqa: F401
                         tvi, tvi_combined, tvi_photopic, tvi_scotopic)
from .reference import Reference, load_reference, pool_references  # noqa: F401  (re-exported, see above)

DISPLAY_WHITE = 100.0          # cd/m²: the display luminance the reference's percentile maps to
DISPLAY_PERCENTILE = 99.0      # which percentile of the reference luminance is "display white"
RELMSE_EPS = 0.01              # relMSE denominator offset (scene units squared)
NOISE_FRACTION = 0.10          # reference noise may add at most this fraction of the measured error


class ReferenceNoiseError(PyrenderPMCError, ValueError):
    """The reference's own noise would dominate the error being measured."""


# ------------------------------------------------------------------------------------------ helpers

def box_filter(a: np.ndarray, k: int) -> np.ndarray:
    """Average k x k pixel blocks: an HxW(xC) image to (H // k)x(W // k)(xC) (a variance of the mean goes to
    ``box_filter(v, k) / k²``: independent pixels)."""
    h, w = a.shape[0] // k, a.shape[1] // k
    return a[:h * k, :w * k].reshape(h, k, w, k, -1).mean(axis=(1, 3))


def _check_crop(crop, shape, what="crop"):
    if crop is None:
        return None
    try:
        x0, y0, x1, y1 = (int(v) for v in crop)
    except (TypeError, ValueError):
        raise ValueError(f"{what}: expected (x0, y0, x1, y1), got {crop!r}") from None
    if [x0, y0, x1, y1] != [v for v in crop]:
        raise ValueError(f"{what}: pixel coordinates must be integers, got {crop!r}")
    h, w = shape[:2]
    if not (0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h):
        raise ValueError(f"{what} {tuple(crop)} is empty or outside the {w}x{h} image "
                         f"(need 0 <= x0 < x1 <= {w}, 0 <= y0 < y1 <= {h})")
    return x0, y0, x1, y1


def apply_crop(a, crop):
    """a[y0:y1, x0:x1] for crop = (x0, y0, x1, y1) (validated against a's size); a itself for None."""
    c = _check_crop(crop, np.shape(a))
    if c is None:
        return a
    x0, y0, x1, y1 = c
    return a[y0:y1, x0:x1]


def scale_crop(crop, from_resolution, to_resolution):
    """A crop given at ``from_resolution`` (w, h) mapped to ``to_resolution``: x scales by w'/w, y by
    h'/h, rounded outward (floor of the start, ceil of the end) so the crop never loses scene area."""
    x0, y0, x1, y1 = crop
    (w, h), (w2, h2) = from_resolution, to_resolution
    fx, fy = w2 / w, h2 / h
    return (int(np.floor(x0 * fx + 1e-9)), int(np.floor(y0 * fy + 1e-9)),
            min(w2, int(np.ceil(x1 * fx - 1e-9))), min(h2, int(np.ceil(y1 * fy - 1e-9))))


def _pair(image, reference):
    img, ref = np.asarray(image, np.float64), np.asarray(reference, np.float64)
    if img.ndim != 3 or img.shape[2] < 3 or ref.ndim != 3 or ref.shape[2] < 3:
        raise ValueError(f"expected HxWx3 images, got {img.shape} and reference {ref.shape}")
    if img.shape[:2] != ref.shape[:2]:
        raise ValueError(f"image is {img.shape[1]}x{img.shape[0]} but the reference is "
                         f"{ref.shape[1]}x{ref.shape[0]}")
    for name, a in (("image", img), ("reference", ref)):
        bad = int(np.count_nonzero(~np.isfinite(a[..., :3])))
        if bad:
            raise ValueError(f"{name} has {bad} non-finite (NaN/inf) values: the error would be meaningless")
    return img[..., :3], ref[..., :3]


def display_scale_from_reference(reference, white: float = DISPLAY_WHITE,
                                 percentile: float = DISPLAY_PERCENTILE) -> float:
    """s (cd/m² per scene unit) that maps the ``percentile``-th percentile of the reference's luminance
    (over the whole image) to ``white`` cd/m² (defaults: 99th -> 100 cd/m²; see the module docstring)."""
    Y = luminance(reference)
    if not np.isfinite(Y).all():
        raise ValueError("reference has non-finite luminance: cannot derive a display scale")
    v = float(np.percentile(Y, percentile))
    if not v > 0:
        raise ValueError(f"the {percentile:g}th percentile of the reference luminance is {v:g}: "
                         "cannot derive a display scale (give display_scale= explicitly)")
    return float(white) / v


def _scale(reference, display_scale):
    s = display_scale_from_reference(reference) if display_scale is None else float(display_scale)
    if not (np.isfinite(s) and s > 0):
        raise ValueError(f"display_scale must be a positive number, got {display_scale!r}")
    return s


# ------------------------------------------------------------------------------------------ metrics

def perceptual_error_map(image, reference, display_scale=None, branch: str = "photopic") -> np.ndarray:
    """Per-pixel (s·(Y − Y_ref) / tvi(s·Y_ref))², HxW."""
    img, ref = _pair(image, reference)
    s = _scale(ref, display_scale)
    Y, Yr = luminance(img), luminance(ref)
    return (s * (Y - Yr) / tvi(s * Yr, branch)) ** 2


def perceptual_error(image, reference, display_scale=None, crop=None, branch: str = "photopic") -> float:
    """Err = mean over the pixels (of ``crop``, if given) of (s·(Y − Y_ref) / tvi(s·Y_ref))².
    ``display_scale`` s: cd/m² per scene unit; None = :func:`display_scale_from_reference` of the
    **whole** reference (also when a crop is given)."""
    img, ref = _pair(image, reference)
    _check_crop(crop, img.shape)
    s = _scale(ref, display_scale)
    return float(np.mean(apply_crop(perceptual_error_map(img, ref, s, branch), crop)))


def rel_mse(image, reference, crop=None, eps: float = RELMSE_EPS) -> float:
    """relMSE = mean over pixels **and the three channels** of (I − R)² / (R² + eps), eps = 0.01 (scene
    units); i.e. the per-channel relMSEs averaged."""
    img, ref = _pair(image, reference)
    img, ref = apply_crop(img, crop), apply_crop(ref, crop)
    return float(np.mean((img - ref) ** 2 / (ref ** 2 + eps)))


def efficiency(seconds: float, err: float) -> float:
    """Eff = 1 / (Time × Err) (Time in seconds)."""
    seconds, err = float(seconds), float(err)
    if not (seconds > 0 and np.isfinite(seconds)):
        raise ValueError(f"efficiency: time must be positive, got {seconds!r}")
    if not (err > 0 and np.isfinite(err)):
        raise ValueError(f"efficiency: error must be positive and finite, got {err!r}")
    return 1.0 / (seconds * err)


# ------------------------------------------------------------------------------ reference noise check

def reference_noise_err(reference, variance, metric: str = "err", display_scale=None, crop=None,
                        branch: str = "photopic", eps: float = RELMSE_EPS) -> float:
    """The expected contribution of the reference's own noise to the measured error.

    If R̂ = R + n with E[n] = 0, Var(n) = ``variance`` (the variance of the reference's per-pixel mean),
    independent of the tested image I, then E[(I − R̂)²] = E[(I − R)²] + Var(n): the reference adds
    mean(s²·Var(Y_ref) / tvi(s·Y_ref)²) to Err (``metric="err"``; Var(Y) by the Cauchy–Schwarz bound,
    tvi at the reference's estimate as in the metric) and mean(Var / (R² + eps)) to relMSE
    (``metric="relmse"``)."""
    ref = np.asarray(reference, np.float64)
    if ref.ndim != 3 or ref.shape[2] < 3 or np.shape(variance)[:2] != ref.shape[:2]:
        raise ValueError(f"reference {ref.shape} and variance {np.shape(variance)} must be HxWx3 of the same size")
    _check_crop(crop, ref.shape)
    if metric == "err":
        s = _scale(ref, display_scale)
        vY = luminance_variance_bound(variance)
        m = s * s * vY / tvi(s * luminance(ref), branch) ** 2
    elif metric == "relmse":
        luminance_variance_bound(variance)      # validation only
        m = np.asarray(variance, np.float64)[..., :3] / (ref[..., :3] ** 2 + eps)
    else:
        raise ValueError(f"unknown metric {metric!r} (known: err, relmse)")
    return float(np.mean(apply_crop(m, crop)))


def reference_noise_ok(reference, variance, method_err: float, fraction: float = NOISE_FRACTION,
                       metric: str = "err", display_scale=None, crop=None, branch: str = "photopic") -> bool:
    """Refuse a reference whose own noise would dominate the measured error.

    Raises :class:`ReferenceNoiseError` unless reference_noise_err(...) < ``fraction`` × ``method_err``
    (default 10 %: the measured error is then inflated by at most ~10 % by the reference, and the
    Eff ratios between methods are pulled towards 1 by at most that much). Use the same
    ``display_scale``, ``crop``, ``branch`` as for the measured error. Returns True when it passes."""
    method_err = float(method_err)
    if not (method_err > 0 and np.isfinite(method_err)):
        raise ValueError(f"method_err must be positive and finite, got {method_err!r}")
    noise = reference_noise_err(reference, variance, metric=metric, display_scale=display_scale,
                                crop=crop, branch=branch)
    if not noise < fraction * method_err:
        where = f" in crop {tuple(crop)}" if crop is not None else ""
        raise ReferenceNoiseError(
            f"reference too noisy{where}: its own noise adds an expected {metric} of {noise:.4g}, "
            f"{noise / method_err:.1%} of the measured {method_err:.4g} (limit {fraction:.0%}); render the "
            f"reference about {noise / (fraction * method_err):.1f}x longer (its noise falls as 1/spp) with "
            "benchmarks/make_reference.py --resume")
    return True
