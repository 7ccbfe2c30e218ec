"""Table 1 of Lai et al. on this machine: PT, E, E+Lens, E+Reg, E+Lens+Reg on Box, Dragon and Room (issue 10).

    python benchmarks/table1.py                                  # equal work (the paper's), 3 seeds
    python benchmarks/table1.py --mode equal-time --seconds 8    # every method gets the same 8 s
    python benchmarks/table1.py --mode both --scale 2 --seeds 5 --out benchmarks/out/table1
    python benchmarks/table1.py --quick                          # the whole pipeline in ~2-3 min (not numbers)
    python benchmarks/report.py benchmarks/out/table1            # images, crops, rates, Err-vs-time plots

Methods (their exact options are printed with the table and recorded in the JSON):

* **PT**: ``method="pt"``.
* **E**: ``method="pmc-er-e"`` with Veach's lens + caustics perturbations and the stratified pool.
* **+Lens**: E with ``lens="new"`` (the paper's new lens perturbation).
* **+Reg**: E with ``regeneration="variance+caustics"``, ``n_variance``, ``n_caustics``.
* **+Lens+Reg**: both.

A method whose feature is not implemented yet (the library raises ``PyrenderPMCError("... not implemented")``)
gets the status ``not implemented`` in the table and the JSON; the table fills in once it lands.

Modes
-----
* ``equal-work`` (the paper's "similar number of initial PT paths"): every PMC method runs the same S outer
  iterations with the same stratified pool (``n_uniform`` positions per pixel per iteration; T = the inner
  steps until the pool is used up, or ``--T``) and the same ``spp_estimate`` pre-pass. **PT gets the same
  number of eye paths per pixel as E traces from the camera: spp = spp_estimate + S x n_uniform** (pre-pass
  + stratified seeds). +Reg's extra N_variance positions and N_caustics light subpaths per iteration are
  *not* given to PT: they are part of that method's cost and show in its Time, as in the paper, where
  +Reg's rows take ~10 % longer at the same (S, T). Time differs between methods; Eff = 1/(Time x Err)
  compares them.
* ``equal-time``: every method renders for the same ``--seconds`` (PMC: as many outer iterations as fit,
  plus the drain; PT: as many spp as fit). Not bitwise reproducible (S depends on the machine's speed):
  the JSON records the S and spp reached.

Time is ``result.stats["seconds"]["render"]`` (PMC: pre-pass + iterations + drain; PT: the sample loop; scene
upload, BVH and kernel builds excluded for both).

Metrics (pyrender_pmc.metrics): Err (perceptual, with one display scale per scene derived from its
reference), relMSE, the caustic crop's Err (the scene's ``benchmark.caustic_crop`` scaled to the benchmark
resolution), Eff = 1/(Time x Err). Eff ratios vs E and vs PT are computed **per seed** (seed i of the method
against seed i of E / PT) and reported as the median with the 5-95 % percentile interval of those per-seed
ratios (numpy linear interpolation; with 3 seeds that is close to the range).

References: the **whole-image** references of ``benchmarks/references`` and ``tests/references`` (for the box
``tests/references/cbox_pt_256``, 2048 spp at 256^2) whose ``scene`` is the scene file and whose resolution is
the benchmark resolution or an integer multiple of it (box-filtered down: mean of the k x k block, variance of
the mean / k^2); the one with the most samples per benchmark pixel wins. A window reference (record field
``window``, e.g. ``dragon_160_caustic_crop``: a crop of the image, whose record holds the whole image's
resolution) is never one of them (pyrender_pmc.reference.stored_references / load_whole_image_reference). A run whose Err is not at least 10x the reference's own expected noise
contribution (metrics.reference_noise_ok) is **refused**: its status says so and names the
make_reference.py command. ``--quick`` keeps such rows (status ``ok (reference noisy)``: pipeline, not
numbers) and, for a scene without a stored reference, renders a quick PT reference on the fly and says so.

Curves (Err versus time, for report.py): the first seed of each method is also rendered at the
``--curve-fractions`` of its budget (equal time: fractions of ``--seconds``; equal work: fractions of the work,
i.e. PT's spp and the PMC methods' S, or their n_uniform when S = 1); each point is an independent render
with the same seed at a smaller budget, plotted at its own measured Time.

Before a method's timed runs, one cheap warm-up render with the same kernels (1 spp / S = 1 with a 1-spp
pre-pass) pays the first launches' compilation; its seconds are recorded, not counted.

Outputs under ``--out`` (default benchmarks/out/table1): ``table1.json`` (every option, seed, device, date,
command, commit, per-seed values, the render kwargs of each run), ``table1.md``, ``images/MODE/SCENE/
METHOD_sSEED.exr|.png``, ``stats/MODE/SCENE/METHOD_sSEED.json`` (the full result.stats),
``references/SCENE.exr|.png`` (the reference as used), ``maps/...`` (β / seed-count maps when a method's stats
provide them). ``rerun(record)`` (or ``--rerun OUT --scene S --method M --seed N``) renders one recorded run
again from its recorded options.
"""
from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import shlex
import subprocess
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import pyrender_pmc as pp  # noqa: E402
from pyrender_pmc import metrics  # noqa: E402
from pyrender_pmc import reference as R  # noqa: E402
from pyrender_pmc.errors import PyrenderPMCError  # noqa: E402
from pyrender_pmc.integrators.pmc import PMCSettings  # noqa: E402
from pyrender_pmc.integrators.pmc.presets import PRESETS  # noqa: E402
from pyrender_pmc.integrators.pmc.settings import CAUSTIC_WEIGHTS, R_MODES  # noqa: E402

# ------------------------------------------------------------------------------------------ settings

SCENES = {
    "cornell-box": "scenes/cornell-box/cornell-box.json",
    "dragon": "scenes/dragon/dragon.json",
    "room": "scenes/room/room.pbrt",
}

DEFAULTS = PMCSettings()     # the pmc-er-e defaults (what a method does not set, it leaves to them)

METHODS = ("PT", "E", "+Lens", "+Reg", "+Lens+Reg", "Best")
SLUG = {"PT": "pt", "E": "e", "+Lens": "e_lens", "+Reg": "e_reg", "+Lens+Reg": "e_lens_reg", "Best": "best"}
# Variants of a method: "METHOD/V1/V2..." adds each suffix's options (issue 9's benchmark of the weight
# options: "+Reg/balance", "+Reg/paper", "+Reg/count", "+Reg/balance/count"), and "Best" is
# preset="best" (pyrender_pmc/integrators/pmc/presets.py: the most efficient unbiased configuration measured
# on the three scenes, beyond the paper; in the default --methods). The variants are not. A variant names a
# value of one option (variant_options): a caustic_weights or r_mode choice, capN / nocap (variance_cap N / 0),
# nuN (n_uniform N), direct (E D L paths also to the path tracer: pt_classes = the default's + "direct").
VARIANT_FORMS = CAUSTIC_WEIGHTS + R_MODES + ("capN", "nocap", "nuN", "direct")
# (since 2026-12-17 the defaults are r_mode="count" and variance_cap=4: "+Reg" is "+Reg/count/cap4", and the
# old default is "+Reg/quantum/nocap")
EXTRA_METHODS = ("+Reg/balance", "+Reg/paper", "+Reg/count", "+Reg/balance/count", "+Reg/paper/count", "+Reg/cap4",
                 "+Reg/count/cap4", "+Reg/quantum/nocap")


def variant_options(variant: str) -> dict:
    """The pmc options a /VARIANT suffix adds (see VARIANT_FORMS); ValueError for an unknown one."""
    if variant in CAUSTIC_WEIGHTS:
        return dict(caustic_weights=variant)
    if variant in R_MODES:
        return dict(r_mode=variant)
    if variant == "nocap":
        return dict(variance_cap=0)
    if variant == "direct":
        return dict(pt_classes=tuple(DEFAULTS.pt_classes) + ("direct",))
    for prefix, option in (("cap", "variance_cap"), ("nu", "n_uniform")):
        n = variant[len(prefix):]
        if variant.startswith(prefix) and n.isdigit() and int(n) > 0:
            return {option: int(n)}
    raise ValueError(f"unknown method variant {variant!r} (known: {', '.join(VARIANT_FORMS)})")


def method_slug(method: str) -> str:
    base, *variants = method.split("/")
    return "_".join([SLUG[base]] + variants)


def _method_choice(name: str) -> str:
    base, *variants = name.split("/")
    try:
        for v in variants:
            variant_options(v)
        ok = base in SLUG and not (variants and base in ("PT", "Best"))
    except ValueError:
        ok = False
    if not ok:
        raise argparse.ArgumentTypeError(f"unknown method {name!r}: one of {', '.join(METHODS)}, "
                                         f"optionally with /VARIANT suffixes ({', '.join(VARIANT_FORMS)})")
    return name

# The paper's settings (§4): population 5000, K = 20 mutations, 40 % eliminated, radii 5/10/50 px, 16 spp for
# Ẽ (and R_G2C). (S, T), N_variance, N_caustics per scene (Table 1): Box (1, 1225, 199200, 108000), Dragon
# (1, 2430, 779700, 30300), Room (8, 2350, 170400, 121200). The paper's image sizes are not given, so
# N_variance is scaled here as a fraction of the stratified pool (pixels x n_uniform) and N_caustics keeps
# the paper's per-scene N_caustics / N_variance ratio.
PAPER = {
    "cornell-box": dict(S=1, T=1225, n_variance=199200, n_caustics=108000),
    "dragon": dict(S=1, T=2430, n_variance=779700, n_caustics=30300),
    "room": dict(S=8, T=2350, n_variance=170400, n_caustics=121200),
}

# The settings every PMC method of the table states in its render kwargs (and the table prints): the paper's
# §4 values above, which are the settings' defaults (read from PMCSettings, never repeated here).
TABLE_SETTINGS = ("population", "mutations", "eliminate", "radii", "spp_estimate")
COMMON = {k: getattr(DEFAULTS, k) for k in TABLE_SETTINGS}

# Scaled to this machine (PoCL, 2 cores). What limits the defaults is the stored references, not time:
# cbox_pt_256 box-filtered to 128^2 holds 8192 spp and dragon_160 6160 spp, so a method's error must stay
# >= 10x the references' noise (metrics.reference_noise_ok), i.e. PT at most ~600-800 spp. Make better
# references (make_reference.py --resume) before raising --scale much.
# Per scene: benchmark resolution, quick resolution, equal-work (S, n_uniform), equal-time seconds,
# N_variance as a fraction of pixels x n_uniform.
SCALED = {
    "cornell-box": dict(resolution=(128, 128), quick_resolution=(32, 32), S=1, n_uniform=16, seconds=8.0,
                        variance_fraction=0.5),
    "dragon": dict(resolution=(160, 120), quick_resolution=(32, 24), S=1, n_uniform=16, seconds=8.0,
                   variance_fraction=0.5),
    "room": dict(resolution=(160, 90), quick_resolution=(32, 18), S=8, n_uniform=2, seconds=30.0,
                 variance_fraction=0.5),
}

QUICK = dict(population=500, seeds=2, seconds=1.5, S=1, n_uniform=2, curve_fractions=(0.5,),
             reference_spp=256)

STATUS_OK = "ok"
STATUS_NOT_IMPLEMENTED = "not implemented"


def _commit():
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True, text=True)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=REPO,
                               capture_output=True, text=True).stdout.strip()
        return out.stdout.strip() + ("+dirty" if dirty else "")
    except OSError:
        return ""


def jsonable(x):
    """result.stats etc. -> plain JSON (numpy scalars/arrays, tuples, non-finite floats as strings)."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else str(v)
    if isinstance(x, (np.bool_,)):
        return bool(x)
    if isinstance(x, (str, int, bool)) or x is None:
        return x
    return repr(x)


# ------------------------------------------------------------------------------------- method options

def scene_settings(scene_name: str, quick: bool, scale: float, overrides: dict) -> dict:
    """Every parameter of one scene's table (printed with it and recorded): the scene's scaled (or the quick)
    settings, with the command line's ``overrides`` (None: not given) winning."""
    sc = SCALED[scene_name]
    o = {k: v for k, v in overrides.items() if v is not None}
    res = tuple(o.get("resolution") or (sc["quick_resolution"] if quick else sc["resolution"]))
    S = o.get("S", QUICK["S"] if quick else sc["S"])
    n_uniform = o.get("n_uniform", QUICK["n_uniform"] if quick else max(1, int(round(sc["n_uniform"] * scale))))
    seconds = o.get("seconds", QUICK["seconds"] if quick else sc["seconds"] * scale)
    pop = o.get("population", QUICK["population"] if quick else COMMON["population"])
    pixels = res[0] * res[1]
    paper = PAPER[scene_name]
    n_var = o.get("n_variance", max(1, int(round(sc["variance_fraction"] * pixels * n_uniform))))
    n_caus = o.get("n_caustics", max(1, int(round(n_var * paper["n_caustics"] / paper["n_variance"]))))
    pmc = dict(COMMON, population=int(pop), n_uniform=int(n_uniform))
    return dict(resolution=list(res), pixels=pixels, S=int(S), T=o.get("T"), n_uniform=int(n_uniform),
                seconds=float(seconds), n_variance=int(n_var), n_caustics=int(n_caus), pmc=pmc,
                pt_spp_equal_work=int(pmc["spp_estimate"] + S * n_uniform), paper=paper,
                variance_fraction=sc["variance_fraction"])


def method_options(method: str, st: dict) -> dict:
    """pmc options of a method (empty for PT), without the mode's S / time."""
    base, *variants = method.split("/")
    if base == "PT":
        return {}
    if base == "Best":
        # the table's common settings (population, K, q, radii, pre-pass), then the preset's own options
        return {**{k: v for k, v in st["pmc"].items() if k not in PRESETS["best"]}, "preset": "best"}
    o = dict(st["pmc"])
    o["radii"] = tuple(o["radii"])
    if "Lens" in base:
        o["lens"] = "new"
    if "Reg" in base:
        o["regeneration"] = "variance+caustics"
        o["n_variance"] = st["n_variance"]
        o["n_caustics"] = st["n_caustics"]
    for v in variants:
        o.update(variant_options(v))
    return o


def render_kwargs(method: str, mode: str, st: dict, seed: int, fraction: float = 1.0) -> dict:
    """The exact keyword arguments of pyrender_pmc.render for one run (recorded in the JSON). ``fraction`` < 1:
    a curve point with that fraction of the budget (equal time: of --seconds; equal work: of the work, i.e.
    PT's spp, and the PMC methods' S when S > 1, else their n_uniform (and N_variance/N_caustics); the
    pre-pass stays)."""
    kw = dict(method="pt" if method == "PT" else "pmc-er-e", resolution=list(st["resolution"]), seed=int(seed))
    kw.update(method_options(method, st))
    if mode == "equal-time":
        kw["time"] = float(st["seconds"] * fraction)
    elif method == "PT":
        kw["spp"] = max(1, int(round(st["pt_spp_equal_work"] * fraction)))
    else:
        kw["S"] = st["S"]
        nu = kw.get("n_uniform", PRESETS["best"].get("n_uniform", st["n_uniform"]))
        if nu != st["n_uniform"]:
            # "Best" (its own n_uniform): as many pool positions as the other methods, S x n_uniform
            kw["S"] = max(1, int(round(st["S"] * st["n_uniform"] / nu)))
        if fraction != 1.0:
            if kw["S"] > 1:
                kw["S"] = max(1, int(round(kw["S"] * fraction)))
            else:
                kw["n_uniform"] = max(1, int(round(nu * fraction)))
                for k in ("n_variance", "n_caustics"):
                    if k in kw:
                        kw[k] = max(1, int(round(kw[k] * fraction)))
        if st["T"] is not None:
            kw["T"] = int(st["T"])
    return kw


def warmup_kwargs(kw: dict) -> dict:
    """A cheap render with the same kernels (first launches compile / page in: not part of any Time)."""
    w = dict(kw)
    w.pop("time", None)
    if w["method"] == "pt":
        w["spp"] = 1
    else:
        w.update(S=1, spp_estimate=1, n_uniform=1)
        w.pop("T", None)
        for k in ("n_variance", "n_caustics"):
            if k in w:
                w[k] = min(w[k], 16)
    return w


def probe_not_implemented(kw: dict):
    """The library's 'not implemented' error for these options, found without uploading a scene (the same
    checks PMCERE runs first: settings, perturbation mask, pools); None when none is raised. The render
    itself still catches the error if it comes from elsewhere."""
    if kw["method"] == "pt":
        return None
    from pyrender_pmc.integrators.pmc import PMCSettings
    from pyrender_pmc.integrators.pmc.perturbations import enabled_mask
    from pyrender_pmc.integrators.pmc.pools import make_pools
    opts = {k: v for k, v in kw.items() if k not in ("method", "resolution", "seed", "time", "spp")}
    try:
        s = PMCSettings.from_options(opts)
        enabled_mask(s)
        make_pools(s)
    except PyrenderPMCError as e:
        if "not implemented" in str(e):
            return str(e)
        raise
    return None


def do_render(scene, kw: dict, device=None):
    kw = dict(kw)
    if "radii" in kw:
        kw["radii"] = tuple(kw["radii"])
    kw["resolution"] = tuple(kw["resolution"])
    return pp.render(scene, device=device, **kw)


def rerun(record: dict, device=None, repo=REPO):
    """Render one recorded run again from the JSON record (scene file + render kwargs); returns the result."""
    scene = pp.load_scene(Path(repo) / record["scene_file"])
    return do_render(scene, record["render_kwargs"], device=device)


# ---------------------------------------------------------------------------------------- references

REFERENCE_FOLDERS = (REPO / "benchmarks" / "references", REPO / "tests" / "references")


def find_reference(scene_file: str, resolution, folders=REFERENCE_FOLDERS):
    """The best stored **whole-image** reference of ``scene_file`` at ``resolution`` (w, h) or an integer
    multiple of it (box-filtered down): (mean, variance, description dict), or None. Window references
    (record field 'window': a crop of the image, with the whole image's resolution in its record) are
    never candidates (reference.stored_references(whole_image=True)) and would be refused by the loader."""
    w, h = resolution
    best = None
    for cand in (c for d in folders for c in R.stored_references(d, scene_file, whole_image=True)):
        rw, rh = cand.resolution
        if rw % w or rh % h or rw // w != rh // h:
            continue
        k = rw // w
        per_pixel = cand.spp * k * k
        if best is None or per_pixel > best[2]:
            best = (cand, k, per_pixel)
    if best is None:
        return None
    cand, k, per_pixel = best
    ref = R.load_whole_image_reference(cand.stem)
    mean, var = ref.image, ref.variance
    if k > 1:
        mean, var = metrics.box_filter(mean, k), metrics.box_filter(var, k) / (k * k)
    desc = dict(kind="stored", path=str(Path(ref.path).resolve().relative_to(REPO)) if str(ref.path).startswith(
        str(REPO)) else str(ref.path), stored_resolution=[int(w * k), int(h * k)], box_filter=k, spp=cand.spp,
        samples_per_benchmark_pixel=per_pixel)
    return mean, var, desc


def quick_reference(scene, resolution, spp, device=None):
    """A PT reference rendered on the fly (quick mode only: pipeline, not numbers)."""
    seed = 1_000_000_007 % (2 ** 32)
    r = pp.render(scene, method="pt", spp=int(spp), resolution=tuple(resolution), seed=seed, device=device)
    desc = dict(kind="quick PT reference rendered on the fly (NOT a stored reference: pipeline test only)",
                spp=int(spp), seed=seed, seconds=r.stats["seconds"]["render"],
                samples_per_benchmark_pixel=int(spp))
    return r.image.astype(np.float64), r.variance.astype(np.float64), desc


def make_reference_command(scene_name, scene_file, resolution):
    w, h = resolution
    return (f"python benchmarks/make_reference.py {scene_file} --name {scene_name}_{w} --resolution {w}x{h} "
            f"--pixel-rse 0.005 --max-hours 8")


# -------------------------------------------------------------------------------------------- stats

def summarize_stats(stats: dict) -> dict:
    """The parts of result.stats the table and the report use (the full stats are saved per run)."""
    keys = ("method", "S", "T", "spp", "iteration_steps", "steps", "drain_steps", "perturbations", "path_classes",
            "pools", "unmovable_energy_share", "seconds", "seeds_traced", "chains", "mutations_tried",
            "mutations_accepted", "E_mean", "e_d", "exact", "rays")
    return jsonable({k: stats[k] for k in keys if k in stats})


def extract_maps(stats: dict):
    """HxW arrays in the stats that look like β maps / seed counts: stats['maps'] = {name: array}, or any
    2-D array-valued entry of stats['pools'][pool] (the +Reg pools' convention). {name: ndarray}."""
    out = {}
    maps = stats.get("maps")
    if isinstance(maps, dict):
        for k, v in maps.items():
            a = np.asarray(v)
            if a.ndim == 2 and a.size > 1:
                out[str(k)] = a
    pools = stats.get("pools")
    if isinstance(pools, dict):
        for pname, p in pools.items():
            if isinstance(p, dict):
                for k, v in p.items():
                    if isinstance(v, (np.ndarray, list)):
                        a = np.asarray(v)
                        if a.ndim == 2 and a.size > 1 and np.issubdtype(a.dtype, np.number):
                            out[f"{pname}.{k}"] = a
    return out


def strip_maps(stats: dict) -> dict:
    """stats without the big arrays (those go to maps/*.npy)."""
    s = dict(stats)
    s.pop("maps", None)
    if isinstance(s.get("pools"), dict):
        s["pools"] = {pn: ({k: v for k, v in p.items() if not (isinstance(v, (np.ndarray, list))
                                                             and np.ndim(v) == 2)} if isinstance(p, dict) else p)
                      for pn, p in s["pools"].items()}
    return s


def percentile_summary(vals):
    v = np.asarray([x for x in vals if x is not None and np.isfinite(x)], np.float64)
    if v.size == 0:
        return None
    return dict(median=float(np.median(v)), lo=float(np.percentile(v, 5)), hi=float(np.percentile(v, 95)),
                n=int(v.size))


# ------------------------------------------------------------------------------------------- running

def save_image(path_stem: Path, image, exposure: float):
    path_stem.parent.mkdir(parents=True, exist_ok=True)
    pp.write_image(path_stem.with_suffix(".exr"), image[..., :3])
    pp.write_image(path_stem.with_suffix(".png"), image[..., :3], exposure=exposure)


def evaluate(image, ref_mean, ref_var, s, crop):
    err = metrics.perceptual_error(image, ref_mean, display_scale=s)
    rel = metrics.rel_mse(image, ref_mean)
    cerr = metrics.perceptual_error(image, ref_mean, display_scale=s, crop=crop) if crop else None
    noise = metrics.reference_noise_err(ref_mean, ref_var, display_scale=s)
    cnoise = metrics.reference_noise_err(ref_mean, ref_var, display_scale=s, crop=crop) if crop else None
    ok, cok, msg = True, True, ""
    try:
        metrics.reference_noise_ok(ref_mean, ref_var, err, display_scale=s)
    except metrics.ReferenceNoiseError as e:
        ok, msg = False, str(e)
    except ValueError as e:       # err == 0 or non-finite
        ok, msg = False, str(e)
    if crop:
        try:
            metrics.reference_noise_ok(ref_mean, ref_var, cerr, display_scale=s, crop=crop)
        except (metrics.ReferenceNoiseError, ValueError) as e:
            cok = False
            msg = (msg + " | " if msg else "") + f"caustic crop: {e}"
    return dict(err=err, relmse=rel, caustic_err=cerr, ref_noise_err=noise, ref_noise_caustic_err=cnoise,
                ref_noise_ok=ok, ref_noise_caustic_ok=cok, ref_noise_message=msg)


@dataclass
class SceneJob:
    """One scene in one mode: what every run of it needs."""
    scene: object               # the loaded pyrender_pmc scene
    name: str                   # its key in SCENES
    mode: str                   # "equal-work" or "equal-time"
    st: dict                    # scene_settings(...)
    out: Path
    args: argparse.Namespace
    ref: tuple                  # (mean, variance, description, display scale, PNG exposure)
    log: Callable[[str], None]

    @property
    def scene_file(self) -> str:
        return SCENES[self.name]

    @property
    def crop(self):
        """The scene's caustic crop at the benchmark resolution (None when it names none)."""
        if self.scene.caustic_crop is None:
            return None
        return self.scene.caustic_crop_at(tuple(self.st["resolution"]))


def run_scene(job: SceneJob, seeds, methods):
    """All methods x seeds of one scene in one mode -> list of per-method rows."""
    return [run_method(job, method, seeds) for method in methods]


def probe_status(kw: dict):
    """(status, message) of a method's options before any render: ok, not implemented, or invalid."""
    try:
        ni = probe_not_implemented(kw)
    except PyrenderPMCError as e:
        return "error", f"invalid options: {e}"
    return (STATUS_NOT_IMPLEMENTED, ni) if ni else (STATUS_OK, "")


def warm_up(job: SceneJob, kw: dict) -> float:
    """Seconds of one cheap render with a method's kernels (not counted in any Time; its errors are left to
    the timed runs to report)."""
    t0 = time.perf_counter()
    try:
        do_render(job.scene, warmup_kwargs(kw), device=job.args.device)
    except Exception:  # noqa: BLE001 - the timed run reports it
        pass
    return time.perf_counter() - t0


def run_method(job: SceneJob, method: str, seeds) -> dict:
    """One method's row: probe, warm-up, one run per seed, the Err-versus-time curve, the reference check."""
    row = dict(scene=job.name, mode=job.mode, method=method, status=STATUS_OK, runs=[], curve=[], message="")
    kw0 = render_kwargs(method, job.mode, job.st, seeds[0])
    row["options"] = jsonable(kw0)
    row["status"], row["message"] = probe_status(kw0)
    if row["status"] == STATUS_NOT_IMPLEMENTED:
        job.log(f"  {method:10s} not implemented: {row['message']}")
    if row["status"] != STATUS_OK:
        return row
    row["warmup_seconds"] = warm_up(job, kw0)
    for seed in seeds:
        rec = run_one(job, method, render_kwargs(method, job.mode, job.st, seed), seed)
        if rec["status"] in (STATUS_NOT_IMPLEMENTED, "error"):
            row.update(status=rec["status"], message=rec["message"])
            break
        row["runs"].append(rec)
    if row["status"] == STATUS_OK and row["runs"]:
        row["curve"] = curve_points(job, method, seeds[0])
        judge_reference_noise(job, row)
    return row


def curve_points(job: SceneJob, method: str, seed: int) -> list:
    """Err versus time: the first seed again at each of --curve-fractions of the budget."""
    points = []
    for f in job.args.curve_fractions:
        kw = render_kwargs(method, job.mode, job.st, seed, fraction=f)
        rec = run_one(job, method, kw, seed, tag=f"_curve{f:g}")
        if rec["status"] == STATUS_OK:
            points.append(dict(fraction=f, time=rec["time"], err=rec["err"], caustic_err=rec["caustic_err"],
                               relmse=rec["relmse"], render_kwargs=rec["render_kwargs"]))
    return points


def judge_reference_noise(job: SceneJob, row: dict):
    """A row whose runs' Err is not >= 10x the reference's own noise is refused (naming the command that
    makes a better reference); with --quick or a reference made on the fly it is kept, marked as such."""
    noisy = [r for r in row["runs"] if not r["ref_noise_ok"]]
    if not noisy:
        return
    msg = noisy[0]["ref_noise_message"]
    ref_desc = job.ref[2]
    if ref_desc["kind"] != "stored" or job.args.quick:
        row.update(status="ok (reference noisy: pipeline test only)", message=msg)
        return
    cmd = make_reference_command(job.name, job.scene_file, job.st["resolution"])
    stem = Path(ref_desc.get("path", "")).with_suffix("")
    if stem.parent.name == "references" and stem.parent.parent.name == "benchmarks":
        more = (f"continue the stored one: `python benchmarks/make_reference.py {job.scene_file} "
                f"--name {stem.name} --resume --spp N`, or make a new one: `{cmd}`")
    else:
        more = f"make a benchmark reference: `{cmd}`"
    row.update(status="refused: reference too noisy", message=f"{msg} — {more}")


def render_or_status(job: SceneJob, kw: dict):
    """(result, None), or (None, {status, message}) when the render raised (the table goes on)."""
    try:
        return do_render(job.scene, kw, device=job.args.device), None
    except PyrenderPMCError as e:
        if "not implemented" in str(e):
            return None, dict(status=STATUS_NOT_IMPLEMENTED, message=str(e))
        job.log(traceback.format_exc())
        return None, dict(status="error", message=f"{type(e).__name__}: {e}")
    except Exception as e:  # noqa: BLE001 - recorded, the table goes on
        job.log(traceback.format_exc())
        return None, dict(status="error", message=f"{type(e).__name__}: {e}")


def save_run(job: SceneJob, stem: str, r) -> dict:
    """A run's image (EXR + PNG), its maps (.npy) and its stats (JSON) under OUT; their paths relative to OUT."""
    out = job.out
    img_stem = out / "images" / job.mode / job.name / stem
    save_image(img_stem, r.image, job.ref[4])
    map_files = {}
    for name, a in extract_maps(r.stats).items():
        p = out / "maps" / job.mode / job.name / f"{stem}_{name}.npy"
        p.parent.mkdir(parents=True, exist_ok=True)
        np.save(p, a)
        map_files[name] = str(p.relative_to(out))
    st_path = out / "stats" / job.mode / job.name / f"{stem}.json"
    st_path.parent.mkdir(parents=True, exist_ok=True)
    st_path.write_text(json.dumps(jsonable(strip_maps(r.stats)), indent=1))
    return dict(image=str(img_stem.with_suffix(".exr").relative_to(out)),
                png=str(img_stem.with_suffix(".png").relative_to(out)), stats_file=str(st_path.relative_to(out)),
                maps=map_files)


def run_one(job: SceneJob, method: str, kw: dict, seed: int, tag: str = "") -> dict:
    """One render with its files and errors: the run's record (status ok), or {status, message}."""
    ref_mean, ref_var, _, s, _ = job.ref
    t0 = time.perf_counter()
    r, failed = render_or_status(job, kw)
    if failed:
        return failed
    wall = time.perf_counter() - t0
    stats = r.stats
    secs = float(stats["seconds"]["render"])
    files = save_run(job, f"{method_slug(method)}_s{seed}{tag}", r)
    ev = evaluate(r.image, ref_mean, ref_var, s, job.crop)
    eff = metrics.efficiency(secs, ev["err"]) if ev["err"] > 0 and secs > 0 else None
    ceff = (metrics.efficiency(secs, ev["caustic_err"]) if ev["caustic_err"] and secs > 0 else None)
    rec = dict(status=STATUS_OK, seed=int(seed), scene_file=job.scene_file, render_kwargs=jsonable(kw), time=secs,
               wall_seconds=wall, eff=eff, caustic_eff=ceff, **files, stats=summarize_stats(stats), **ev)
    S = stats.get("S", "")
    job.log(f"  {method:10s} seed {seed}{tag:12s} {secs:7.2f} s  Err {ev['err']:.4g}  relMSE {ev['relmse']:.4g}  "
            f"crop Err {ev['caustic_err'] if ev['caustic_err'] is not None else float('nan'):.4g}  "
            f"{'S=' + str(S) if S != '' else 'spp=' + str(stats.get('spp'))}")
    return rec


def add_ratios(rows):
    """Per-seed Eff ratios vs E and vs PT (same scene and mode), median + 5-95 % interval."""
    by = {(r["scene"], r["mode"], r["method"]): r for r in rows}
    for r in rows:
        for col in ("err", "relmse", "caustic_err", "time", "eff", "caustic_eff"):
            r[col] = percentile_summary([x.get(col) for x in r["runs"]]) if r["runs"] else None
        for base in ("E", "PT"):
            for key, col in ((f"eff_ratio_vs_{base}", "eff"), (f"caustic_eff_ratio_vs_{base}", "caustic_eff")):
                b = by.get((r["scene"], r["mode"], base))
                r[key] = None
                if not b or not r["runs"] or not b["runs"] or not r["status"].startswith("ok") \
                        or not b["status"].startswith("ok"):
                    continue
                bs = {x["seed"]: x.get(col) for x in b["runs"]}
                ratios = [x[col] / bs[x["seed"]] for x in r["runs"]
                          if x.get(col) and bs.get(x["seed"])]
                r[key] = percentile_summary(ratios)
    return rows


# ------------------------------------------------------------------------------------------ markdown

def _fmt(v, f="{:.3g}"):
    return "—" if v is None else f.format(v)


def _ci(d, f="{:.3g}"):
    if not d:
        return "—"
    if d["n"] == 1:
        return f.format(d["median"])
    return f"{f.format(d['median'])} [{f.format(d['lo'])}, {f.format(d['hi'])}]"


def markdown(result: dict) -> str:
    """table1.md: the run's record, then per scene its settings and one table per mode."""
    L = _header_md(result["meta"])
    for sc in result["scenes"]:
        L += _scene_md(sc, result)
    return "\n".join(L) + "\n"


def _header_md(m: dict) -> list:
    return ["# Table 1 on this machine", "",
            f"* command: `{m['command']}`", f"* commit: {m['commit']}", f"* date: {m['date']} (load {m['load']})",
            f"* device: {m['device']}", f"* modes: {', '.join(m['modes'])}; seeds: {m['seeds']}"
            + ("; **--quick: pipeline test, not numbers**" if m["quick"] else ""), "",
            "Values are medians over the seeds with the 5–95 % interval of the per-seed values in brackets; Eff "
            "ratios are per-seed paired ratios (seed i against seed i of E / PT). Time: render seconds. "
            "Err: perceptual error (metrics.perceptual_error, display scale from the reference); Eff = "
            "1/(Time·Err). Iter (S, T): S outer iterations reached and T the inner steps of an iteration (smallest–"
            "largest over the seeds; the final drain's steps not counted); PT: its spp.", ""]


def _scene_md(sc: dict, result: dict) -> list:
    name = sc["scene"]
    L = [f"## {name}", ""]
    if sc.get("skipped"):
        return L + [f"**skipped**: {sc['skipped']}", ""]
    L += _settings_md(sc)
    for mode in result["meta"]["modes"]:
        rows = [r for r in result["rows"] if r["scene"] == name and r["mode"] == mode]
        if rows:
            L += _mode_table_md(name, mode, rows, sc["settings"])
    return L


def _settings_md(sc: dict) -> list:
    st, ref = sc["settings"], sc["reference"]
    return [f"* scene file: `{sc['scene_file']}`, resolution {st['resolution'][0]}x{st['resolution'][1]}, "
            f"caustic crop {sc['caustic_crop']}",
            f"* reference: {ref['kind']}" + (f" `{ref.get('path')}`" if ref.get("path") else "")
            + f", {ref.get('samples_per_benchmark_pixel')} samples per benchmark pixel"
            + (f" (box-filtered {ref['box_filter']}x from {ref['stored_resolution']})" if ref.get("box_filter", 1) > 1 else "")
            + f"; display scale s = {sc['display_scale']:.4g} cd/m² per unit",
            f"* PMC settings (all PMC methods): population {st['pmc']['population']}, {st['pmc']['mutations']} "
            f"mutations, {st['pmc']['eliminate']:.0%} eliminated, radii {'/'.join(f'{r:g}' for r in st['pmc']['radii'])} px, "
            f"{st['pmc']['spp_estimate']} spp for Ẽ, n_uniform {st['n_uniform']}; equal work: S = {st['S']}, "
            f"T = {st['T'] if st['T'] is not None else 'until the pool is used up'}, PT spp = "
            f"spp_estimate + S·n_uniform = {st['pt_spp_equal_work']}; equal time: {st['seconds']:g} s",
            f"* +Reg: N_variance = {st['n_variance']} ({st['variance_fraction']:g} × pixels × n_uniform), "
            f"N_caustics = {st['n_caustics']} (paper's N_caustics/N_variance ratio "
            f"{st['paper']['n_caustics']}/{st['paper']['n_variance']}); paper: (S, T) = "
            f"({st['paper']['S']}, {st['paper']['T']})", ""]


def _mode_table_md(name: str, mode: str, rows: list, st: dict) -> list:
    L = [f"### {name}, {mode}", "",
         "| Method | status | Iter (S, T) | N_variance | N_caustics | Time (s) | Err | relMSE | caustic-crop Err "
         "| Eff | Eff / E | Eff / PT | crop Eff / PT |",
         "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    L += [_row_md(r, st) for r in rows]
    L.append("")
    L += [f"* {r['method']}: {r['message']}" for r in rows if r["message"]]
    L.append("")
    return L


def _iter_cell(r: dict) -> str:
    """'spp N/M' for PT, 'S..., T_min–T_max' for a PMC method (over the seeds), '—' without runs."""
    if not r["runs"]:
        return "—"
    if r["method"] == "PT":
        return "spp " + "/".join(str(v) for v in sorted({x["stats"].get("spp") for x in r["runs"]}))
    sS = sorted({x["stats"].get("S") for x in r["runs"] if x["stats"].get("S") is not None})
    Ts = [max(x["stats"].get("iteration_steps") or [0]) for x in r["runs"]]
    return f"{'/'.join(map(str, sS))}, {min(Ts)}–{max(Ts)}" if Ts else "—"


def _row_md(r: dict, st: dict) -> str:
    reg = "Reg" in r["method"]
    ok = r["status"].startswith("ok")
    g = (lambda k: r.get(k) if ok else None)
    return (f"| {r['method']} | {r['status']} | {_iter_cell(r)} | {st['n_variance'] if reg else 0} | "
            f"{st['n_caustics'] if reg else 0} | {_ci(r.get('time'), '{:.2f}')} | {_ci(g('err'))} | "
            f"{_ci(g('relmse'))} | {_ci(g('caustic_err'))} | {_ci(g('eff'))} | "
            f"{_ci(g('eff_ratio_vs_E'))} | {_ci(g('eff_ratio_vs_PT'))} | "
            f"{_ci(g('caustic_eff_ratio_vs_PT'))} |")


# ---------------------------------------------------------------------------------------------- main

def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", nargs="+", default=list(SCENES), choices=list(SCENES))
    ap.add_argument("--methods", nargs="+", default=list(METHODS), type=_method_choice,
                    help=f"default: {' '.join(METHODS)}; also: {' '.join(EXTRA_METHODS)} (any METHOD/VARIANT...)")
    ap.add_argument("--mode", default="equal-work", choices=("equal-work", "equal-time", "both"))
    ap.add_argument("--seeds", type=int, default=None, help="number of seeds (default 3; --quick 2)")
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--scale", type=float, default=1.0, help="multiplies n_uniform (equal work) and the "
                    "equal-time seconds (N_variance/N_caustics follow n_uniform)")
    ap.add_argument("--seconds", type=float, default=None, help="equal-time budget (default per scene)")
    ap.add_argument("--S", type=int, default=None, help="equal-work outer iterations (default per scene)")
    ap.add_argument("--T", type=int, default=None, help="cap on inner steps per outer iteration (default: none)")
    ap.add_argument("--n-uniform", type=int, default=None)
    ap.add_argument("--population", type=int, default=None)
    ap.add_argument("--n-variance", type=int, default=None)
    ap.add_argument("--n-caustics", type=int, default=None)
    ap.add_argument("--resolution", default=None, help="WxH for every scene (default per scene)")
    ap.add_argument("--curve-fractions", type=float, nargs="*", default=None,
                    help="Err-vs-time points: budgets as fractions (default 0.125 0.25 0.5; --quick 0.5)")
    ap.add_argument("--quick", action="store_true", help="tiny resolution, short runs: the pipeline in minutes")
    ap.add_argument("--device", default=None)
    ap.add_argument("--out", default=str(REPO / "benchmarks" / "out" / "table1"))
    ap.add_argument("--rerun", default=None, metavar="OUT", help="render one recorded run of OUT/table1.json "
                    "again (with --scene-name, --method-name, --seed and --mode) and compare with its saved image")
    ap.add_argument("--scene-name", default=None)
    ap.add_argument("--method-name", default=None)
    ap.add_argument("--seed", type=int, default=None)
    a = ap.parse_args(argv)
    if a.seeds is None:
        a.seeds = QUICK["seeds"] if a.quick else 3
    if a.curve_fractions is None:
        a.curve_fractions = list(QUICK["curve_fractions"]) if a.quick else [0.125, 0.25, 0.5]
    return a


def do_rerun(a):
    out = Path(a.rerun)
    res = json.loads((out / "table1.json").read_text())
    for r in res["rows"]:
        if r["scene"] == a.scene_name and r["method"] == a.method_name and a.mode in ("both", r["mode"]):
            if r["mode"] == "equal-time":
                print("note: an equal-time run depends on the machine's speed (S / spp reached): expect a "
                      "different image")
            for run in r["runs"]:
                if a.seed is None or run["seed"] == a.seed:
                    again = rerun(run, device=a.device)
                    old = pp.read_image(out / run["image"])[..., :3]
                    d = float(np.abs(again.image[..., :3] - old).max())
                    scale = float(np.abs(old).mean())
                    print(f"{a.scene_name} {a.method_name} seed {run['seed']} ({r['mode']}): max |diff| {d:.3g} "
                          f"(image mean {scale:.3g})")
                    return 0
    print("no such run in the JSON", file=sys.stderr)
    return 1


def run_meta(a, argv, ctx) -> dict:
    """The run's record: command, commit, date, load, device, modes, seeds, arguments."""
    argv_used = sys.argv if argv is None else ["benchmarks/table1.py"] + list(argv)
    return dict(command="python " + " ".join(shlex.quote(x) for x in argv_used), commit=_commit(),
                date=f"{datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M:%S} UTC",
                load=f"{os.getloadavg()[0]:.1f}", device=ctx.info.label, cpu_count=os.cpu_count(),
                modes=["equal-work", "equal-time"] if a.mode == "both" else [a.mode],
                seeds=list(range(a.first_seed, a.first_seed + a.seeds)), quick=a.quick, scale=a.scale,
                args=jsonable(vars(a)), methods=list(a.methods), numpy=np.__version__)


def overrides_of(a) -> dict:
    """The scene settings given on the command line (None: the scene's own)."""
    return dict(S=a.S, T=a.T, n_uniform=a.n_uniform, population=a.population, n_variance=a.n_variance,
                n_caustics=a.n_caustics, seconds=a.seconds,
                resolution=tuple(int(v) for v in a.resolution.lower().split("x")) if a.resolution else None)


def scene_reference(scene_name, scene, st, a, log):
    """(mean, variance, description) of the scene's reference at the benchmark resolution and None, or None
    and why the scene is skipped. --quick renders a quick PT reference where none is stored."""
    scene_file = SCENES[scene_name]
    found = find_reference(scene_file, st["resolution"])
    if found is not None:
        return found, None
    if a.quick:
        log(f"  no stored reference for {scene_name} at {st['resolution']}: rendering a QUICK PT reference "
            f"on the fly ({QUICK['reference_spp']} spp) - pipeline test only")
        return quick_reference(scene, st["resolution"], QUICK["reference_spp"], a.device), None
    cmd = make_reference_command(scene_name, scene_file, st["resolution"])
    return None, (f"no reference for {scene_file} at {st['resolution'][0]}x{st['resolution'][1]} "
                  f"in benchmarks/references/ (or an integer multiple of it): make one with "
                  f"`{cmd}` (hours; references are never made automatically)")


def prepare_scene(scene_name, a, overrides, out: Path, log):
    """A scene's entry of the JSON (settings, reference, display scale, crop) and (scene, settings, ref) for
    its runs, or (entry, None) when it is skipped (its assets or its reference missing: entry['skipped'])."""
    scene_file = SCENES[scene_name]
    st = scene_settings(scene_name, a.quick, a.scale, overrides)
    entry = dict(scene=scene_name, scene_file=scene_file, settings=jsonable(st))
    log(f"\n== {scene_name} ({scene_file}) at {st['resolution'][0]}x{st['resolution'][1]}")
    try:
        scene = pp.load_scene(REPO / scene_file)
    except Exception as e:  # noqa: BLE001 - assets missing on this machine
        entry["skipped"] = (f"cannot load {scene_file} ({type(e).__name__}: {e}); its assets may be missing "
                            "on this machine (see the scene's README.md)")
        log(f"SKIPPED {scene_name}: {entry['skipped']}")
        return entry, None
    found, skipped = scene_reference(scene_name, scene, st, a, log)
    if skipped:
        entry["skipped"] = skipped
        log(f"SKIPPED {scene_name}: {entry['skipped']}")
        return entry, None
    ref_mean, ref_var, ref_desc = found
    s = metrics.display_scale_from_reference(ref_mean)
    exposure = float(-np.log2(max(np.percentile(metrics.luminance(ref_mean), 99), 1e-12)))
    save_image(out / "references" / scene_name, ref_mean, exposure)
    crop = scene.caustic_crop_at(tuple(st["resolution"])) if scene.caustic_crop is not None else None
    entry.update(reference=jsonable(ref_desc), display_scale=s, png_exposure=exposure,
                 caustic_crop=list(crop) if crop else None, reference_png=f"references/{scene_name}.png",
                 reference_exr=f"references/{scene_name}.exr")
    log(f"  reference: {ref_desc['kind']} {ref_desc.get('path', '')} ({ref_desc['samples_per_benchmark_pixel']} "
        f"samples/pixel); display scale {s:.4g}; caustic crop {crop}")
    log(f"  settings: {json.dumps(jsonable(st))}")
    return entry, (scene, st, (ref_mean, ref_var, ref_desc, s, exposure))


def write_outputs(out: Path, result: dict, log):
    (out / "table1.json").write_text(json.dumps(jsonable(result), indent=1))
    md = markdown(jsonable(result))
    (out / "table1.md").write_text(md)
    log("\n" + md)
    log(f"wrote {out / 'table1.json'} and {out / 'table1.md'} in {result['meta']['seconds_total']:.0f} s")


def main(argv=None):
    a = parse_args(argv)
    if a.rerun:
        return do_rerun(a)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "table1.log", "w") as log_f:
        def log(msg):
            print(msg, flush=True)
            log_f.write(msg + "\n")
            log_f.flush()

        meta = run_meta(a, argv, pp.get_context(a.device))
        log(f"device: {meta['device']}\ndate: {meta['date']}, load {meta['load']}\ncommand: {meta['command']}\n"
            f"commit: {meta['commit']}")
        if a.quick:
            log("--quick: tiny resolution and short runs: this tests the pipeline, the numbers mean nothing")
        result = dict(meta=meta, scenes=[], rows=[])
        t_all = time.perf_counter()
        overrides = overrides_of(a)
        for scene_name in a.scenes:
            entry, prepared = prepare_scene(scene_name, a, overrides, out, log)
            result["scenes"].append(entry)
            if prepared is None:
                continue
            scene, st, ref = prepared
            for mode in meta["modes"]:
                log(f"  -- {mode}")
                job = SceneJob(scene=scene, name=scene_name, mode=mode, st=st, out=out, args=a, ref=ref, log=log)
                result["rows"].extend(run_scene(job, meta["seeds"], a.methods))
        add_ratios(result["rows"])
        meta["seconds_total"] = time.perf_counter() - t_all
        write_outputs(out, result, log)
    return 1 if any(r["status"] == "error" for r in result["rows"]) else 0


if __name__ == "__main__":
    sys.exit(main())
