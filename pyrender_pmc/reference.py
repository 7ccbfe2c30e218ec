"""Resumable path-traced references (benchmarks/make_reference.py; loaded by metrics.load_reference).

A reference is stored as ``NAME.npz`` — per pixel and channel the float64 running **sum** and **sum of
squares** of the per-sample radiance estimates, and the sample count ``spp`` — plus ``NAME.json`` (the
record: scene, its sha256, resolution, path-length settings, every run's seed, sample range, spp,
seconds, device, date, command and commit) and, for viewing, ``NAME.exr`` (mean) / ``NAME_var.exr``
(variance of the mean). Runs merge by adding sums: with N = Σ N_i, mean = Σ sum_i / N is exactly the
estimator of one run of N samples, and var(mean) = (Σ sum2_i / N − mean²) / (N − 1).

Every run uses a **new seed** (never one already in the record: the same seed would repeat the same
samples, which are then not independent); within a run the film is read back every chunk and its
seed's sample index continues (``PathTracer(first_sample=...)``), so chunking changes nothing but the
float32 rounding of the device film within one chunk.

A reference may cover a pixel window alone (``meta["window"] = [x0, y0, x1, y1]``, make_reference.py
``--window``/``--caustic-crop``): the caustic crop rendered to a far smaller error than the whole image
can afford. Its samples are those a whole-image run of the same seed has there (PathTracer's window), so
it must use seeds the whole-image reference has not used; ``metrics.pool_references`` pools the two.
"""
from __future__ import annotations

import datetime
import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import PyrenderPMCError

FORMAT = "pyrender_pmc reference v1"
# what two runs must share to be merged ("window": both of the whole image, or of the same crop)
COMPATIBLE_KEYS = ("scene_sha256", "resolution", "max_segments", "rr_start", "window")


@dataclass
class ReferenceState:
    sum: np.ndarray             # HxWx3 float64, Σ samples
    sum2: np.ndarray            # HxWx3 float64, Σ samples²
    spp: int = 0
    nonfinite: int = 0
    meta: dict = field(default_factory=dict)

    def mean(self) -> np.ndarray:
        return self.sum / max(self.spp, 1)

    def variance(self) -> np.ndarray:
        """Variance of the per-pixel mean: (sum2/N − mean²)/(N − 1) (clamped at 0)."""
        n = max(self.spp, 1)
        m = self.sum / n
        return np.maximum(self.sum2 / n - m * m, 0.0) / max(n - 1, 1)

    def seeds(self):
        return [r["seed"] for r in self.meta.get("runs", [])]


def new_state(width: int, height: int, meta: dict) -> ReferenceState:
    """An empty reference of a width x height image, or of the pixel window meta["window"] = [x0, y0, x1,
    y1] of it alone (a crop reference: its arrays are the window's size; metrics.pool_references adds it
    to a whole-image reference of the same scene)."""
    if meta.get("window") is not None:
        from .integrators.path import check_window
        x0, y0, x1, y1 = check_window(meta["window"], width, height)
        width, height = x1 - x0, y1 - y0
    z = np.zeros((height, width, 3), np.float64)
    m = dict(meta)
    m.setdefault("format", FORMAT)
    m.setdefault("runs", [])
    return ReferenceState(z.copy(), z.copy(), 0, 0, m)


def merge(a: ReferenceState, b: ReferenceState) -> ReferenceState:
    """Combine two independent references of the same scene and resolution (distinct seeds)."""
    if a.sum.shape != b.sum.shape:
        raise PyrenderPMCError(f"cannot merge references of different sizes {a.sum.shape} and {b.sum.shape}")
    for k in COMPATIBLE_KEYS:
        if a.meta.get(k) != b.meta.get(k) and (k == "window" or (k in a.meta and k in b.meta)):
            raise PyrenderPMCError(f"cannot merge references: field '{k}' differs ({a.meta[k]!r} vs {b.meta[k]!r})")
    common = set(a.seeds()) & set(b.seeds())
    if common:
        raise PyrenderPMCError(f"cannot merge references that share seed(s) {sorted(common)}: "
                               "their samples would not be independent")
    meta = dict(a.meta)
    meta["runs"] = list(a.meta.get("runs", [])) + list(b.meta.get("runs", []))
    out = ReferenceState(a.sum + b.sum, a.sum2 + b.sum2, a.spp + b.spp, a.nonfinite + b.nonfinite, meta)
    out.meta.update(summary(out))
    return out


def summary(st: ReferenceState) -> dict:
    """spp and the two noise figures the stopping rule uses (also written to the record)."""
    return {"spp": int(st.spp), "nonfinite_samples": int(st.nonfinite),
            "image_mean_rel_std_error": image_mean_rse(st), "pixel_median_rel_std_error": pixel_median_rse(st)}


def _lum(a):
    from .metrics import LUMINANCE_WEIGHTS
    return a @ np.asarray(LUMINANCE_WEIGHTS)


def image_mean_rse(st: ReferenceState) -> float:
    """Relative standard error of the whole image's mean luminance: sqrt(Σ_pixels Var(Y_p)) / Σ_p Y_p
    (pixels are independent; Var(Y) by the Cauchy–Schwarz bound of metrics.luminance_variance_bound).
    inf before two samples."""
    from .metrics import luminance_variance_bound
    if st.spp < 2:
        return float("inf")
    tot = float(_lum(st.mean()).sum())
    return float(np.sqrt(luminance_variance_bound(st.variance()).sum()) / tot) if tot > 0 else float("inf")


def pixel_median_rse(st: ReferenceState) -> float:
    """Median over pixels with Y > 0 of the per-pixel relative standard error sqrt(Var(Y_p)) / Y_p.
    inf before two samples. (Caveat: for rare high-value paths — caustics seen by a path tracer — the
    sample variance underestimates the true variance until those paths have been found often.)"""
    from .metrics import luminance_variance_bound
    if st.spp < 2:
        return float("inf")
    Y = _lum(st.mean())
    ok = Y > 0
    if not ok.any():
        return float("inf")
    return float(np.median(np.sqrt(luminance_variance_bound(st.variance())[ok]) / Y[ok]))


# ------------------------------------------------------------------------------------------ files

def _paths(stem):
    stem = Path(stem)
    if stem.suffix.lower() in (".npz", ".json", ".exr"):
        stem = stem.with_suffix("")
    return stem, stem.with_suffix(".npz"), stem.with_suffix(".json")


def read_state(stem) -> ReferenceState:
    stem, npz, meta_p = _paths(stem)
    if not npz.exists():
        raise PyrenderPMCError(f"reference {npz} does not exist (make it with benchmarks/make_reference.py)")
    if not meta_p.exists():
        raise PyrenderPMCError(f"reference record {meta_p} is missing (it belongs with {npz})")
    try:
        with np.load(npz) as z:
            s, s2, spp, nf = z["sum"], z["sum2"], int(z["spp"]), int(z["nonfinite"])
    except (OSError, KeyError, ValueError) as e:
        raise PyrenderPMCError(f"{npz}: not a reference file ({e})") from None
    try:
        meta = json.loads(meta_p.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise PyrenderPMCError(f"{meta_p}: cannot read the reference record: {e}") from None
    if meta.get("spp") != spp:
        raise PyrenderPMCError(f"{meta_p}: field 'spp' is {meta.get('spp')!r} but {npz} holds {spp} spp "
                               "(the pair is out of step)")
    if s.shape != s2.shape or s.ndim != 3 or s.shape[2] != 3:
        raise PyrenderPMCError(f"{npz}: arrays 'sum' {s.shape} and 'sum2' {s2.shape} must be HxWx3 alike")
    return ReferenceState(s.astype(np.float64), s2.astype(np.float64), spp, nf, meta)


def write_state(stem, st: ReferenceState, images: bool = True):
    """Write NAME.npz and NAME.json (each through a temporary file and a rename, so an interrupted write
    leaves the previous pair), and NAME.exr / NAME_var.exr for viewing."""
    stem, npz, meta_p = _paths(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    st.meta.update(summary(st))
    tmp = npz.with_name(npz.name + ".tmp.npz")
    np.savez(tmp, sum=st.sum, sum2=st.sum2, spp=np.int64(st.spp), nonfinite=np.int64(st.nonfinite))
    tmpj = meta_p.with_name(meta_p.name + ".tmp")
    tmpj.write_text(json.dumps(st.meta, indent=2) + "\n")
    os.replace(tmp, npz)
    os.replace(tmpj, meta_p)
    if images:
        from .imageio import write_image
        write_image(stem.with_suffix(".exr"), st.mean().astype(np.float32))
        write_image(stem.with_name(stem.name + "_var.exr"), st.variance().astype(np.float32))
    return npz


def scene_digest(path) -> str | None:
    """sha256 of the scene file's bytes (meshes and textures are not hashed), None for a dict."""
    if path is None:
        return None
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def check_compatible(st: ReferenceState, meta: dict, label: str):
    """Raise unless a new run described by ``meta`` may be merged into the stored ``st``."""
    for k in COMPATIBLE_KEYS:
        if st.meta.get(k) != meta.get(k):
            raise PyrenderPMCError(f"{label}: field '{k}' of the stored reference is {st.meta.get(k)!r}, this "
                                   f"run has {meta.get(k)!r}: it is a different reference (use another --name, "
                                   "or delete the old one on purpose)")


def render_run(st: ReferenceState, dscene, seed: int, spp=None, seconds=None, chunk: int = 16,
               target_image_rse=None, target_pixel_rse=None, min_spp: int = 16, progress=None,
               on_chunk=None, run_meta=None) -> ReferenceState:
    """Add one run (one new ``seed``) to ``st`` in chunks of ``chunk`` spp until ``spp`` more samples,
    ``seconds`` of rendering, or the targets (both, when both are given; only once the reference has
    ``min_spp``) are reached. ``on_chunk(st)`` is called after each chunk (the script saves there, so
    Ctrl-C loses at most one chunk); ``progress(k, st)`` after each chunk too. Returns ``st`` (updated)."""
    import time
    from .integrators.path import PathTracer
    if seed in st.seeds():
        raise PyrenderPMCError(f"seed {seed} was already used by this reference (runs: {st.seeds()}): "
                               "a repeated seed repeats the same samples")
    if spp is None and seconds is None and target_image_rse is None and target_pixel_rse is None:
        raise PyrenderPMCError("give a stop: spp, seconds, or a target relative standard error")
    run = dict(run_meta or {})
    run.update({"seed": int(seed), "first_sample": 0, "spp": 0, "seconds": 0.0,
                "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")})
    st.meta.setdefault("runs", []).append(run)
    t0 = time.perf_counter()
    done = 0

    def targets_met():
        if st.spp < min_spp or (target_image_rse is None and target_pixel_rse is None):
            return False
        ok = True
        if target_image_rse is not None:
            ok &= image_mean_rse(st) <= target_image_rse
        if target_pixel_rse is not None:
            ok &= pixel_median_rse(st) <= target_pixel_rse
        return ok

    while True:
        if spp is not None and done >= spp:
            break
        if seconds is not None and time.perf_counter() - t0 >= seconds and done > 0:
            break
        if targets_met():
            break
        k = chunk if spp is None else min(chunk, spp - done)
        pt = PathTracer(dscene, seed=seed, first_sample=done, window=st.meta.get("window"))
        pt.run(k)
        s, s2, nf, _rays = pt.read_moments()
        st.sum += s
        st.sum2 += s2
        st.spp += k
        st.nonfinite += nf
        done += k
        run["spp"] = done
        run["seconds"] = time.perf_counter() - t0
        st.meta.update(summary(st))
        if progress is not None:
            progress(k, st)
        if on_chunk is not None:
            on_chunk(st)
    run["stopped_by"] = st.meta["stopped_by"] = ("spp" if spp is not None and done >= spp else
                                                 "targets" if targets_met() else "seconds")
    return st
