"""Path-traced references: the resumable state (benchmarks/make_reference.py), loading, listing and pooling.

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
it must use seeds the whole-image reference has not used; :func:`pool_references` pools the two.

**A window reference is never a whole-image one.** Its record's ``resolution`` is the *whole image's*
(the window is a crop of it) and it usually holds far more spp, so a lookup by scene, resolution and spp
alone would pick it (issue 17: table1.py did, and compared a 32x24 image with a 9x7 reference). Hence:
every loaded :class:`Reference` / :class:`ReferenceState` states its ``window`` (None: the whole image),
a loaded pair whose arrays are not the size its record says (the window's, or the resolution's) is an
error, :func:`load_whole_image_reference` refuses a window reference (and :func:`load_window_reference`
a whole one), :func:`stored_references` lists the references of a folder from their records and
filters by ``whole_image``, and make_reference.py requires a window reference's name to say so.

Loading (``load_reference``) reads both formats: ``NAME.npz`` + ``NAME.json`` of make_reference.py, and
the EXR pair ``NAME.exr`` + ``NAME_var.exr`` + ``NAME.json`` of tests/make_reference.py.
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
from .perception import luminance, luminance_variance_bound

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

    @property
    def window(self):
        """(x0, y0, x1, y1) of a window reference (its arrays are that window), None for a whole image."""
        return _window(self.meta)


def new_state(width: int, height: int, meta: dict) -> ReferenceState:
    """An empty reference of a width x height image, or of the pixel window meta["window"] = [x0, y0, x1,
    y1] of it alone (a window reference: its arrays are the window's size; pool_references adds it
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


def image_mean_rse(st: ReferenceState) -> float:
    """Relative standard error of the whole image's mean luminance: sqrt(Σ_pixels Var(Y_p)) / Σ_p Y_p
    (pixels are independent; Var(Y) by the Cauchy–Schwarz bound of perception.luminance_variance_bound).
    inf before two samples."""
    if st.spp < 2:
        return float("inf")
    tot = float(luminance(st.mean()).sum())
    return float(np.sqrt(luminance_variance_bound(st.variance()).sum()) / tot) if tot > 0 else float("inf")


def pixel_median_rse(st: ReferenceState) -> float:
    """Median over pixels with Y > 0 of the per-pixel relative standard error sqrt(Var(Y_p)) / Y_p.
    inf before two samples. (Caveat: for rare high-value paths — caustics seen by a path tracer — the
    sample variance underestimates the true variance until those paths have been found often.)"""
    if st.spp < 2:
        return float("inf")
    Y = luminance(st.mean())
    ok = Y > 0
    if not ok.any():
        return float("inf")
    return float(np.median(np.sqrt(luminance_variance_bound(st.variance())[ok]) / Y[ok]))


# ------------------------------------------------------------------------------------------ files

def _stem(path) -> Path:
    """NAME of NAME, NAME.npz, NAME.json, NAME.exr or NAME_var.exr."""
    p = Path(path)
    stem = p.with_suffix("") if p.suffix.lower() in (".npz", ".exr", ".json") else p
    if stem.name.endswith("_var") and p.suffix.lower() == ".exr":
        stem = stem.with_name(stem.name[:-4])
    return stem


def _paths(path):
    stem = _stem(path)
    return stem, stem.with_suffix(".npz"), stem.with_suffix(".json")


def _read_record(meta_p: Path) -> dict:
    try:
        return json.loads(meta_p.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise PyrenderPMCError(f"{meta_p}: cannot read the reference record: {e}") from None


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
    meta = _read_record(meta_p)
    if meta.get("spp") != spp:
        raise PyrenderPMCError(f"{meta_p}: field 'spp' is {meta.get('spp')!r} but {npz} holds {spp} spp "
                               "(the pair is out of step)")
    if s.shape != s2.shape or s.ndim != 3 or s.shape[2] != 3:
        raise PyrenderPMCError(f"{npz}: arrays 'sum' {s.shape} and 'sum2' {s2.shape} must be HxWx3 alike")
    check_coverage(meta, s.shape, f"{npz} (record {meta_p})")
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


def _targets_met(st: ReferenceState, min_spp: int, image_rse, pixel_rse) -> bool:
    """Both given targets reached (False while below ``min_spp`` spp, or when no target is given)."""
    if st.spp < min_spp or (image_rse is None and pixel_rse is None):
        return False
    ok = True
    if image_rse is not None:
        ok &= image_mean_rse(st) <= image_rse
    if pixel_rse is not None:
        ok &= pixel_median_rse(st) <= pixel_rse
    return ok


def _add_chunk(st: ReferenceState, dscene, seed: int, first_sample: int, k: int):
    """k more samples of ``seed``'s sequence from sample ``first_sample`` (of the state's window) added to st."""
    from .integrators.path import PathTracer
    pt = PathTracer(dscene, seed=seed, first_sample=first_sample, window=st.window)
    pt.run(k)
    s, s2, nf, _rays = pt.read_moments()
    st.sum += s
    st.sum2 += s2
    st.spp += k
    st.nonfinite += nf


def render_run(st: ReferenceState, dscene, seed: int, spp=None, seconds=None, chunk: int = 16,
               target_image_rse=None, target_pixel_rse=None, min_spp: int = 16, progress=None,
               on_chunk=None, run_meta=None) -> ReferenceState:
    """Add one run (one new ``seed``) to ``st`` in chunks of ``chunk`` spp until ``spp`` more samples,
    ``seconds`` of rendering, or the targets (both, when both are given; only once the reference has
    ``min_spp``) are reached. ``on_chunk(st)`` is called after each chunk (the script saves there, so
    Ctrl-C loses at most one chunk); ``progress(k, st)`` after each chunk too. Returns ``st`` (updated)."""
    import time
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
        return _targets_met(st, min_spp, target_image_rse, target_pixel_rse)

    while True:
        if spp is not None and done >= spp:
            break
        if seconds is not None and time.perf_counter() - t0 >= seconds and done > 0:
            break
        if targets_met():
            break
        k = chunk if spp is None else min(chunk, spp - done)
        _add_chunk(st, dscene, seed, done, k)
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


# ------------------------------------------------------------------------------- what a reference covers

def _window(meta: dict):
    w = meta.get("window")
    return tuple(int(v) for v in w) if w is not None else None


def check_coverage(meta: dict, shape, label: str):
    """Raise unless arrays of ``shape`` (H, W, ...) are what the record ``meta`` says they cover: the
    window's size for a window reference (its ``resolution`` is the whole image's, the window inside it),
    the ``resolution`` for a whole-image one (when recorded)."""
    h, w = int(shape[0]), int(shape[1])
    res = meta.get("resolution")
    win = _window(meta)
    if win is not None:
        x0, y0, x1, y1 = win
        if (x1 - x0, y1 - y0) != (w, h):
            raise PyrenderPMCError(f"{label}: field 'window' {list(win)} is {x1 - x0}x{y1 - y0} pixels but the "
                                   f"arrays are {w}x{h}")
        if res is not None and not (0 <= x0 < x1 <= res[0] and 0 <= y0 < y1 <= res[1]):
            raise PyrenderPMCError(f"{label}: field 'window' {list(win)} is not inside field 'resolution' "
                                   f"{list(res)} (the whole image's)")
    elif res is not None and (int(res[0]), int(res[1])) != (w, h):
        raise PyrenderPMCError(f"{label}: field 'resolution' is {list(res)} but the arrays are {w}x{h}")


# ------------------------------------------------------------------------------------------ loading

@dataclass
class Reference:
    """A loaded reference: the mean image, the variance of the per-pixel mean, the spp and the record.
    A window reference's arrays are its ``window`` of the whole image (``image_resolution``)."""
    image: np.ndarray           # HxWx3 float64 mean (of the window, for a window reference)
    variance: np.ndarray        # HxWx3 float64 variance of the per-pixel mean
    spp: int
    meta: dict = field(default_factory=dict)
    path: str = ""

    @property
    def window(self):
        """(x0, y0, x1, y1) of a window reference (its arrays are that window), None for a whole image."""
        return _window(self.meta)

    @property
    def image_resolution(self):
        """(w, h) of the whole image: the record's ``resolution``, else (whole-image reference) the arrays'."""
        res = self.meta.get("resolution")
        if res is not None:
            return int(res[0]), int(res[1])
        if self.window is not None:
            raise PyrenderPMCError(f"{self.path}: a window reference without field 'resolution'")
        return int(self.image.shape[1]), int(self.image.shape[0])

    def covers(self) -> str:
        """'the whole WxH image' or 'window (x0, y0, x1, y1) of the WxH image' (for messages)."""
        w, h = self.image_resolution
        return f"the whole {w}x{h} image" if self.window is None else f"window {self.window} of the {w}x{h} image"


def _load_exr_pair(path, stem: Path) -> Reference:
    meta_p = stem.with_suffix(".json")
    exr, var = stem.with_suffix(".exr"), stem.with_name(stem.name + "_var.exr")
    missing = [str(q) for q in (exr, var, meta_p) if not q.exists()]
    if missing:
        raise PyrenderPMCError(f"reference {path}: missing {', '.join(missing)} (make references with "
                               "benchmarks/make_reference.py; they are never generated automatically)")
    from .imageio import read_image
    meta = _read_record(meta_p)
    if "spp" not in meta:
        raise PyrenderPMCError(f"{meta_p}: field 'spp' is missing")
    img = read_image(exr)[..., :3].astype(np.float64)
    v = read_image(var)[..., :3].astype(np.float64)
    if img.shape != v.shape:
        raise PyrenderPMCError(f"{var}: size {v.shape[1]}x{v.shape[0]} differs from {exr} ({img.shape[1]}x{img.shape[0]})")
    check_coverage(meta, img.shape, f"{exr} (record {meta_p})")
    return Reference(img, v, int(meta["spp"]), meta, str(exr))


def load_reference(path) -> Reference:
    """Load a stored reference of either kind — whole image or window; ``Reference.window`` says which —
    from ``NAME.npz`` (+ ``NAME.json``) written by benchmarks/make_reference.py (running sums: mean = sum/N,
    variance of the mean = (sum2/N − mean²)/(N − 1)), or the EXR pair ``NAME.exr`` + ``NAME_var.exr`` +
    ``NAME.json`` of tests/make_reference.py. ``path`` may be any of these files or NAME without a suffix
    (the .npz is preferred). Where a whole image is needed, use :func:`load_whole_image_reference`."""
    stem = _stem(path)
    npz = stem.with_suffix(".npz")
    if npz.exists() and Path(path).suffix.lower() != ".exr":
        st = read_state(stem)
        return Reference(st.mean(), st.variance(), st.spp, st.meta, str(npz))
    return _load_exr_pair(path, stem)


def load_whole_image_reference(path) -> Reference:
    """:func:`load_reference`, refusing a window reference (what a comparison with a whole image needs)."""
    ref = load_reference(path)
    if ref.window is not None:
        raise PyrenderPMCError(f"{ref.path}: a window reference (field 'window' {list(ref.window)} of the "
                               f"{ref.image_resolution[0]}x{ref.image_resolution[1]} image), not a whole-image "
                               "one; pool it into a whole-image reference with reference.pool_references")
    return ref


def load_window_reference(path) -> Reference:
    """:func:`load_reference`, refusing a whole-image reference."""
    ref = load_reference(path)
    if ref.window is None:
        raise PyrenderPMCError(f"{ref.path}: a whole-image reference (its record has no field 'window'), "
                               "not a window reference")
    return ref


# ------------------------------------------------------------------------------------------ listing

@dataclass(frozen=True)
class StoredReference:
    """What a stored reference's record says, without loading its arrays."""
    stem: Path                  # NAME without a suffix (load it with load_reference(stem))
    scene: str                  # the record's scene file
    resolution: tuple           # (w, h) of the whole image (a window reference's too)
    spp: int
    window: tuple | None        # (x0, y0, x1, y1), None for a whole-image reference


def stored_references(folder, scene_file=None, whole_image: bool | None = None) -> list:
    """The references in ``folder`` (records NAME.json with a ``resolution`` beside NAME.npz or NAME.exr),
    sorted by name: of ``scene_file`` only when given (matched by file name), whole-image ones only for
    ``whole_image=True``, window ones only for False, both for None."""
    out = []
    for js in sorted(Path(folder).glob("*.json")):
        try:
            meta = json.loads(js.read_text())
        except (OSError, json.JSONDecodeError):
            continue
        if not isinstance(meta, dict) or "resolution" not in meta:
            continue
        if not js.with_suffix(".npz").exists() and not js.with_suffix(".exr").exists():
            continue
        if scene_file is not None and Path(str(meta.get("scene", ""))).name != Path(scene_file).name:
            continue
        win = _window(meta)
        if whole_image is not None and (win is None) != whole_image:
            continue
        out.append(StoredReference(js.with_suffix(""), str(meta.get("scene", "")), tuple(meta["resolution"]),
                                   int(meta.get("spp", 0)), win))
    return out


# ------------------------------------------------------------------------------------------ pooling

def pool_references(whole: Reference, crop: Reference) -> Reference:
    """A whole-image reference with a window reference of the same scene and resolution pooled into the
    window: per pixel there, mean = (N1 m1 + N2 m2) / (N1 + N2) and the variance of that mean from the
    pooled sums of squares — exactly the estimator of one run of N1 + N2 samples (the two use disjoint
    seeds, so their samples are independent). Elsewhere the whole image's values; ``spp`` stays the whole
    image's, meta["pooled_window"] / ["pooled_window_spp"] record the rest."""
    if crop.window is None or whole.window is not None:
        raise PyrenderPMCError(f"pool_references: {crop.path} must be a crop reference (meta 'window') and "
                               f"{whole.path} a whole-image one")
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
