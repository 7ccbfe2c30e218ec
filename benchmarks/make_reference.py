"""Render (or continue) a scene's reference image with our path tracer. Run by hand, on purpose; the
benchmarks and tests never (re)generate references.

    python benchmarks/make_reference.py scenes/cornell-box/cornell-box.json --name cbox \\
        --pixel-rse 0.01 --max-hours 8                       # stop at 1 % median per-pixel rel. std error
    python benchmarks/make_reference.py scenes/cornell-box/cornell-box.json --name cbox --resume --spp 4096
                                                             # continue it: a new seed, merged

Writes ``benchmarks/references/NAME.npz`` (float64 running sum / sum of squares per pixel and channel,
and spp: the resumable state), ``NAME.json`` (scene, scene sha256, resolution, every run's seed, spp,
seconds, device, date, command, commit; the noise figures below), and ``NAME.exr`` / ``NAME_var.exr``
(mean, variance of the mean) for viewing. Load with ``pyrender_pmc.reference.load_reference``.

Stopping (whichever comes first; targets are checked after every chunk once ``--min-spp`` is reached):

* ``--spp N``: N more samples per pixel in this run;
* ``--max-hours H`` / ``--seconds S``: a time cap for this run;
* ``--image-rse E``: relative standard error of the whole image's mean luminance <= E;
* ``--pixel-rse E``: median over pixels of the per-pixel relative standard error of the luminance <= E.
  (Both given: both must hold.) The per-pixel variance underestimates rare, bright paths (a path
  tracer's caustics) until they are sampled often: judge a caustic scene's reference with
  ``metrics.reference_noise_ok`` against the error you measure, in the caustic crop too.

``--window x0,y0,x1,y1`` / ``--caustic-crop`` render that pixel window alone (a window reference, e.g. the
caustic to 0.1 % while the whole image stays at 1 %): its record holds the window (and the whole image's
resolution), its NAME must say so (contain "crop" or "window": a listing of the folder cannot be misread);
give it seeds the whole-image reference of the same scene has not used (``--seed``), then pool the two with
``reference.pool_references`` (the tests do: tests/test_agreement_cv.py). Whole-image lookups never take
a window reference (reference.load_whole_image_reference, reference.stored_references).

``--resume`` adds a run with a new seed (default: one more than the largest used) to an existing
reference; without it an existing NAME is an error. The scene file, resolution and path-length settings
must match the stored ones (the scene file's sha256 is compared). Ctrl-C saves what was rendered
(the state is written after every chunk).

tests/make_reference.py makes the fixed test reference of tests/references (an EXR pair, one seed);
this script is for the benchmark references.
"""
from __future__ import annotations

import argparse
import shlex
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import pyrender_pmc as pp  # noqa: E402
from pyrender_pmc import reference as R  # noqa: E402
from pyrender_pmc.errors import PyrenderPMCError  # noqa: E402

WINDOW_NAME_WORDS = ("crop", "window")     # a window reference's name contains one of these


def _commit():
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True, text=True).stdout.strip()
    except OSError:
        return ""


def _rel(p: Path) -> str:
    p = p.resolve()
    try:
        return str(p.relative_to(REPO))
    except ValueError:
        return str(p)


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scene", help="scene file (.json, .pbrt, .gltf)")
    ap.add_argument("--name", required=True, help="reference name (files NAME.npz/.json/.exr/_var.exr)")
    ap.add_argument("--out", default=str(REPO / "benchmarks" / "references"), help="folder (default %(default)s)")
    ap.add_argument("--resume", action="store_true", help="continue an existing reference with a new seed")
    ap.add_argument("--seed", type=int, default=None, help="this run's seed (default 1 for a new reference, "
                    "else one more than the largest used)")
    ap.add_argument("--resolution", default=None, help="WxH (default: the scene's)")
    win = ap.add_mutually_exclusive_group()
    win.add_argument("--window", default=None, help="x0,y0,x1,y1: render this pixel window alone (a crop "
                     "reference; pool it with the whole image's by reference.pool_references)")
    win.add_argument("--caustic-crop", action="store_true", help="the window is the scene's "
                     "benchmark.caustic_crop at this resolution")
    ap.add_argument("--spp", type=int, default=None)
    ap.add_argument("--seconds", type=float, default=None)
    ap.add_argument("--max-hours", type=float, default=None)
    ap.add_argument("--image-rse", type=float, default=None)
    ap.add_argument("--pixel-rse", type=float, default=None)
    ap.add_argument("--min-spp", type=int, default=16, help="no target stop below this many spp (default 16)")
    ap.add_argument("--chunk", type=int, default=16, help="spp per device film read-back and save (default 16)")
    ap.add_argument("--device", default=None)
    ap.add_argument("--no-progress", action="store_true")
    return ap.parse_args(argv)


def stop_seconds(a):
    """This run's time cap in seconds (--seconds, --max-hours: the smaller), or None; SystemExit without any
    stop, or for a window reference whose name does not say so."""
    secs = a.seconds
    if a.max_hours is not None:
        secs = min(secs, a.max_hours * 3600) if secs is not None else a.max_hours * 3600
    if a.spp is None and secs is None and a.image_rse is None and a.pixel_rse is None:
        raise SystemExit("give a stop: --spp, --seconds/--max-hours, --image-rse or --pixel-rse")
    if (a.window or a.caustic_crop) and not any(w in a.name for w in WINDOW_NAME_WORDS):
        raise SystemExit(f"--name {a.name!r}: a window reference's name must say it is one (contain "
                         f"{' or '.join(map(repr, WINDOW_NAME_WORDS))}, e.g. {a.name}_caustic_crop)")
    return secs


def record_of(a, scene_path: Path, scene, ds) -> dict:
    """The reference's record: scene, its sha256, the whole image's resolution, the path-length settings, and
    the window of a window reference."""
    meta = {"scene": _rel(scene_path), "scene_sha256": R.scene_digest(scene_path),
            "resolution": [ds.width, ds.height], "max_segments": scene.max_segments, "rr_start": scene.rr_start,
            "method": "pt"}
    if a.caustic_crop:
        if scene.caustic_crop is None:
            raise SystemExit(f"--caustic-crop: {scene_path} names no benchmark.caustic_crop")
        meta["window"] = list(scene.caustic_crop_at((ds.width, ds.height)))
    elif a.window:
        from pyrender_pmc.integrators.path import check_window
        try:
            meta["window"] = list(check_window([int(v) for v in a.window.split(",")], ds.width, ds.height))
        except ValueError:
            raise SystemExit(f"--window {a.window!r}: expected four integers x0,y0,x1,y1")
    return meta


def open_state(a, stem: Path, meta: dict, ds):
    """(state, seed): the stored reference to continue (--resume; its record must match ``meta``) or a new
    one, and this run's seed (--seed, else one more than the largest used, 1 for a new reference)."""
    if stem.with_suffix(".npz").exists():
        if not a.resume:
            raise SystemExit(f"{stem.with_suffix('.npz')} exists: pass --resume to continue it (a new seed), "
                             "or choose another --name")
        st = R.read_state(stem)
        R.check_compatible(st, meta, str(stem.with_suffix(".json")))
        return st, a.seed if a.seed is not None else max(st.seeds() or [0]) + 1
    if a.resume:
        raise SystemExit(f"--resume: {stem.with_suffix('.npz')} does not exist")
    return R.new_state(ds.width, ds.height, meta), a.seed if a.seed is not None else 1


def progress_bar(a):
    """(tqdm bar or None, progress(k, state) for render_run)."""
    bar = None
    if not a.no_progress:
        from tqdm import tqdm
        bar = tqdm(total=a.spp, unit="spp", desc=a.name)

    def progress(k, s):
        if bar is not None:
            bar.set_postfix_str(f"total {s.spp} spp, image rse {R.image_mean_rse(s):.2e}, "
                                f"pixel median rse {R.pixel_median_rse(s):.2e}", refresh=False)
            bar.update(k)
    return bar, progress


def main(argv=None):
    a = parse_args(argv)
    secs = stop_seconds(a)
    scene_path = Path(a.scene)
    scene = pp.load_scene(scene_path)
    res = tuple(int(x) for x in a.resolution.lower().split("x")) if a.resolution else None
    from pyrender_pmc.device import get_context
    from pyrender_pmc.scene.device import DeviceScene
    ctx = get_context(a.device)
    ds = DeviceScene(scene, ctx, resolution=res)
    stem = Path(a.out) / a.name
    st, seed = open_state(a, stem, record_of(a, scene_path, scene, ds), ds)
    run_meta = {"device": ctx.info.label, "commit": _commit(),
                "command": " ".join(shlex.quote(x) for x in [sys.executable, *sys.argv])}
    bar, progress = progress_bar(a)
    try:
        R.render_run(st, ds, seed, spp=a.spp, seconds=secs, chunk=a.chunk, target_image_rse=a.image_rse,
                     target_pixel_rse=a.pixel_rse, min_spp=a.min_spp, progress=progress,
                     on_chunk=lambda s: R.write_state(stem, s, images=False), run_meta=run_meta)
    except KeyboardInterrupt:
        st.meta["stopped_by"] = "interrupted"
        print("\ninterrupted: saving what was rendered", file=sys.stderr)
    finally:
        if bar is not None:
            bar.close()
    if st.spp == 0:
        raise SystemExit("nothing rendered")
    st.meta["targets"] = {"image_rse": a.image_rse, "pixel_rse": a.pixel_rse, "min_spp": a.min_spp}
    R.write_state(stem, st)
    print(f"{stem}.npz: {st.spp} spp ({len(st.seeds())} run(s), seeds {st.seeds()}), image-mean rse "
          f"{R.image_mean_rse(st):.3e}, pixel median rse {R.pixel_median_rse(st):.3e}, stopped by "
          f"{st.meta.get('stopped_by')}")


if __name__ == "__main__":
    try:
        main()
    except PyrenderPMCError as e:
        raise SystemExit(f"error: {e}")
