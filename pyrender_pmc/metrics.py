"""Image error metrics for the benchmarks (issue 10): the perceptual error Err, relMSE, efficiency.

    from pyrender_pmc import metrics
    ref = metrics.load_reference("benchmarks/references/cbox")           # mean, per-pixel variance, spp
    s = metrics.display_scale_from_reference(ref.image)                   # the SAME s for every method
    err = metrics.perceptual_error(result.image, ref.image, display_scale=s)
    metrics.reference_noise_ok(ref.image, ref.variance, err, display_scale=s)   # raises if ref noise dominates
    eff = metrics.efficiency(result.stats["seconds"]["render"], err)

**What this reconstructs, and what could not be checked.** Lai et al.'s Table 1 reports "Err" and
"Eff" under "the perceptually-based mean squared efficiency (P-Eff) metric defined in [13]" (Fan's PhD
thesis, UW-Madison 2006). The thesis body was **not reachable** (docs: /work/shared/notes/mcmc-background.md
§0 and §3.2), so the exact definition is unknown. This module implements the reconstruction the notes
recommend and the issue asks for:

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

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import PyrenderPMCError

LUMINANCE_WEIGHTS = (0.212671, 0.715160, 0.072169)   # Rec.709 / sRGB primaries, D65 (the project's luminance)
DISPLAY_WHITE = 100.0          # cd/m²: the display luminance the reference's percentile maps to
DISPLAY_PERCENTILE = 99.0      # which percentile of the reference luminance is "display white"
RELMSE_EPS = 0.01              # relMSE denominator offset (scene units squared)
NOISE_FRACTION = 0.10          # reference noise may add at most this fraction of the measured error
TVI_BRANCHES = ("photopic", "scotopic", "combined")


class ReferenceNoiseError(PyrenderPMCError, ValueError):
    """The reference's own noise would dominate the error being measured."""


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


# ------------------------------------------------------------------------------------------ helpers

def luminance(image) -> np.ndarray:
    """Y = 0.212671 R + 0.715160 G + 0.072169 B of an HxWx3 (or HxWxC, C >= 3) image, float64."""
    a = np.asarray(image, np.float64)
    if a.ndim != 3 or a.shape[2] < 3:
        raise ValueError(f"expected an HxWx3 image, got shape {a.shape}")
    return a[..., :3] @ np.asarray(LUMINANCE_WEIGHTS)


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

def luminance_variance_bound(variance) -> np.ndarray:
    """Upper bound of Var(Y) from per-channel variances: (Σ w_c σ_c)² (Cauchy–Schwarz; equality when the
    channels are fully correlated, e.g. a grey scene). The film keeps no RGB covariances."""
    v = np.asarray(variance, np.float64)
    if v.ndim != 3 or v.shape[2] < 3:
        raise ValueError(f"expected an HxWx3 variance image, got shape {v.shape}")
    if not np.isfinite(v[..., :3]).all() or (v[..., :3] < 0).any():
        raise ValueError("reference variance must be finite and >= 0 (a pmc-er-e result has none: NaN)")
    return (np.sqrt(v[..., :3]) @ np.asarray(LUMINANCE_WEIGHTS)) ** 2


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


# ------------------------------------------------------------------------------------- references

@dataclass
class Reference:
    image: np.ndarray           # HxWx3 float64 mean
    variance: np.ndarray        # HxWx3 float64 variance of the per-pixel mean
    spp: int
    meta: dict = field(default_factory=dict)
    path: str = ""

    @property
    def window(self):
        """(x0, y0, x1, y1) of a crop reference (its arrays are that window), None for a whole image."""
        w = self.meta.get("window")
        return tuple(int(v) for v in w) if w is not None else None


def pool_references(whole: Reference, crop: Reference) -> Reference:
    """A whole-image reference with a crop reference of the same scene and resolution pooled into the
    crop's window: per pixel there, mean = (N1 m1 + N2 m2) / (N1 + N2) and the variance of that mean from
    the pooled sums of squares — exactly the estimator of one run of N1 + N2 samples (the two use disjoint
    seeds, so their samples are independent). Elsewhere the whole image's values; ``spp`` stays the whole
    image's, meta["pooled_window"] / ["pooled_window_spp"] record the rest."""
    if crop.window is None or whole.window is not None:
        raise PyrenderPMCError(f"pool_references: {crop.path} must be a crop reference (meta 'window') and "
                               f"{whole.path} a whole-image one")
    from .reference import COMPATIBLE_KEYS
    for k in (k for k in COMPATIBLE_KEYS if k != "window"):   # the window is what differs
        if k in whole.meta and k in crop.meta and whole.meta[k] != crop.meta[k]:
            raise PyrenderPMCError(f"pool_references: field '{k}' of {crop.path} is {crop.meta[k]!r}, "
                                   f"{whole.path} has {whole.meta[k]!r}")
    seeds_w = {r.get("seed") for r in whole.meta.get("runs", [])} | {whole.meta.get("seed")}
    shared = seeds_w & {r.get("seed") for r in crop.meta.get("runs", [])} - {None}
    if shared:
        raise PyrenderPMCError(f"pool_references: {crop.path} and {whole.path} share seed(s) {sorted(shared)}: "
                               "their samples are the same, not independent")
    x0, y0, x1, y1 = crop.window
    img, var = np.array(whole.image, np.float64), np.array(whole.variance, np.float64)
    H, W = img.shape[:2]
    if list(crop.meta.get("resolution", [W, H])) != [W, H] or not (x1 <= W and y1 <= H):
        raise PyrenderPMCError(f"pool_references: {crop.path} is a window {crop.window} of a "
                               f"{crop.meta.get('resolution')} image, {whole.path} is {W}x{H}")
    n1, n2 = float(whole.spp), float(crop.spp)

    def sums(m, v, n):
        return n * m, n * (v * (n - 1) + m * m)
    s1, q1 = sums(img[y0:y1, x0:x1], var[y0:y1, x0:x1], n1)
    s2, q2 = sums(np.asarray(crop.image, np.float64), np.asarray(crop.variance, np.float64), n2)
    n = n1 + n2
    m = (s1 + s2) / n
    img[y0:y1, x0:x1] = m
    var[y0:y1, x0:x1] = np.maximum((q1 + q2) / n - m * m, 0.0) / (n - 1)
    meta = dict(whole.meta, pooled_window=list(crop.window), pooled_window_spp=int(n), pooled_with=crop.path)
    return Reference(img, var, whole.spp, meta, whole.path)


def load_reference(path) -> Reference:
    """Load a stored reference: ``NAME.npz`` (+ ``NAME.json``) written by benchmarks/make_reference.py
    (running sums: mean = sum/N, variance of the mean = (sum2/N − mean²)/(N − 1)), or the EXR pair
    ``NAME.exr`` + ``NAME_var.exr`` + ``NAME.json`` of tests/make_reference.py. ``path`` may be any of
    these files or NAME without a suffix (the .npz is preferred)."""
    p = Path(path)
    stem = p.with_suffix("") if p.suffix.lower() in (".npz", ".exr", ".json") else p
    if stem.name.endswith("_var") and p.suffix.lower() == ".exr":
        stem = stem.with_name(stem.name[:-4])
    meta_p = stem.with_suffix(".json")
    npz = stem.with_suffix(".npz")
    if npz.exists() and p.suffix.lower() != ".exr":
        from .reference import read_state
        st = read_state(stem)
        return Reference(st.mean(), st.variance(), st.spp, st.meta, str(npz))
    exr, var = stem.with_suffix(".exr"), stem.with_name(stem.name + "_var.exr")
    missing = [str(q) for q in (exr, var, meta_p) if not q.exists()]
    if missing:
        raise PyrenderPMCError(f"reference {path}: missing {', '.join(missing)} (make references with "
                               "benchmarks/make_reference.py; they are never generated automatically)")
    from .imageio import read_image
    try:
        meta = json.loads(meta_p.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise PyrenderPMCError(f"{meta_p}: cannot read the reference record: {e}") from None
    if "spp" not in meta:
        raise PyrenderPMCError(f"{meta_p}: field 'spp' is missing")
    img = read_image(exr)[..., :3].astype(np.float64)
    v = read_image(var)[..., :3].astype(np.float64)
    if img.shape != v.shape:
        raise PyrenderPMCError(f"{var}: size {v.shape[1]}x{v.shape[0]} differs from {exr} ({img.shape[1]}x{img.shape[0]})")
    return Reference(img, v, int(meta["spp"]), meta, str(exr))
