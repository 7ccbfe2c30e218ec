"""Success statistics of the lens choices: Veach's lens + caustics perturbations (lens="veach") vs the paper's
new lens perturbation (lens="new", kernels/pmc/perturb_lens_new.h), per perturbation and per path class, and
the mutation rate.

    python benchmarks/bench_lens.py [--device D] [--seconds 20] [--scenes cornell-box dragon]
    python benchmarks/bench_lens.py --quick --scenes cornell-box dragon room   # tiny, one iteration: the script works

Each (scene, lens) pair renders pmc-er-e for about --seconds with the same seed and settings; the numbers are
the driver's own statistics (stats["perturbations"], stats["path_classes"]). valid = proposals that gave a
possible path; acc = sum of acceptance probabilities / proposals; disp = mean image-plane displacement of
accepted moves (a-weighted, pixels); mutations/s = proposals / seconds spent in the mutation kernel.
"""
import argparse
import datetime
import os
import time
from pathlib import Path

import pyrender_pmc as pp
from pyrender_pmc.integrators.pmc import PMCERE, PMCSettings
from pyrender_pmc.scene.device import DeviceScene

REPO = Path(__file__).resolve().parents[1]
# scene file, resolution, --quick resolution
SCENES = {"cornell-box": (REPO / "scenes/cornell-box/cornell-box.json", (128, 128), (32, 32)),
          "dragon": (REPO / "scenes/dragon/dragon.json", (160, 120), (32, 24)),
          "room": (REPO / "scenes/room/room.pbrt", (160, 90), (32, 18))}


def run(ds, lens, seconds, radii=None, population=5000):
    """One render's statistics: about ``seconds`` of pmc-er-e, or with seconds=None a fixed amount of work
    (one iteration; the quick form, whose output must not depend on the machine's load)."""
    extra = {"radii": tuple(radii)} if radii else {}
    extra.update({"S": 1} if seconds is None else {})
    p = PMCERE(ds, PMCSettings(population=population, mutations=20, lens=lens, **extra), seed=2)
    p.run(deadline=None if seconds is None else time.perf_counter() + seconds)
    return p.stats


def rows(stats):
    for name, d in stats["perturbations"].items():
        t = max(d["tried"], 1)
        yield f"perturbation {name}", d["tried"], d["valid"] / t, d["accepted"] / t, d["mean_displacement_px"]
    for name, d in stats["path_classes"].items():
        t = max(d["mutations"], 1)
        yield f"class {name}", d["mutations"], d["valid"] / t, d["accepted"] / t, d["mean_displacement_px"]


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default=None)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--scenes", nargs="*", default=["cornell-box", "dragon"], choices=list(SCENES))
    ap.add_argument("--new-radii", nargs="*", type=float, default=None,
                    help="radii for lens='new' only (default: the same as Veach's, the settings' default)")
    ap.add_argument("--quick", action="store_true", help="tiny images, population 500, one iteration per "
                    "lens (the script works; the numbers mean nothing)")
    a = ap.parse_args(argv)
    population = 500 if a.quick else 5000
    ctx = pp.get_context(a.device)
    print(f"device: {ctx.info.label}")
    print(f"date: {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC, load {os.getloadavg()[0]:.1f}")
    print(f"command: python benchmarks/bench_lens.py {'--quick' if a.quick else f'--seconds {a.seconds:g}'} --scenes {' '.join(a.scenes)}"
          + (f" --new-radii {' '.join(f'{r:g}' for r in a.new_radii)}" if a.new_radii else ""))
    for name in a.scenes:
        path, full_res, quick_res = SCENES[name]
        res = quick_res if a.quick else full_res
        if not path.exists():
            print(f"skip {name}: {path} missing")
            continue
        try:
            ds = DeviceScene(pp.load_scene(path), ctx, resolution=res)
        except pp.SceneError as e:
            print(f"skip {name}: {e}")
            continue
        PMCERE(ds, PMCSettings(population=500, mutations=4, S=1, T=1), seed=1).run()  # build the kernels
        print(f"\n### {name} {res[0]}x{res[1]}\n")
        print("| lens | row | proposals | valid | acc | disp px |")
        print("|---|---|---|---|---|---|")
        for lens in ("veach", "new"):
            st = run(ds, lens, None if a.quick else a.seconds, a.new_radii if lens == "new" else None, population)
            for r in rows(st):
                print(f"| {lens} | {r[0]} | {r[1]} | {r[2]:.1%} | {r[3]:.1%} | {r[4]:.2f} |")
            rate = st["mutations_tried"] / max(st["seconds"]["mutation"], 1e-9)
            print(f"| {lens} | **all**: mutations/s {rate:.3g}, not perturbable {st['not_perturbable']} "
                  f"({st['unmovable_mutation_share']:.1%} of proposals) | {st['mutations_tried']} | | "
                  f"{st['mutations_accepted'] / max(st['mutations_tried'], 1):.1%} | |")


if __name__ == "__main__":
    main()
