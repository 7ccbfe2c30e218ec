"""Make a stored high-spp reference with our own path tracer. Run by hand, never by the tests:

    python tests/make_reference.py --spp 2048           # writes tests/references/cbox_pt_256*.exr

The reference stores the mean image and the per-pixel variance of the mean (from the film's second
moment), plus a JSON record of how it was made. Tests fail (they do not skip or regenerate) when a
reference is missing.

This makes the fixed test reference (one seed, an EXR pair). Benchmark references — resumable, merged over
seeds, stopped at a target standard error — are made with benchmarks/make_reference.py; both formats load
with pyrender_pmc.reference.load_reference.
"""
import argparse
import datetime
import json
import subprocess
from pathlib import Path

import pyrender_pmc as pp

HERE = Path(__file__).resolve().parent
REPO = HERE.parent


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scene", default=str(REPO / "scenes/cornell-box/cornell-box.json"))
    ap.add_argument("--name", default="cbox_pt_256")
    ap.add_argument("--spp", type=int, default=2048)
    ap.add_argument("--seed", type=int, default=1000003)
    ap.add_argument("--resolution", default=None)
    a = ap.parse_args()
    res = tuple(int(x) for x in a.resolution.split("x")) if a.resolution else None
    r = pp.render(a.scene, spp=a.spp, seed=a.seed, resolution=res, progress=True)
    out = HERE / "references"
    out.mkdir(exist_ok=True)
    pp.write_image(out / f"{a.name}.exr", r.image)
    pp.write_image(out / f"{a.name}_var.exr", r.variance)
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True, text=True).stdout.strip()
    except OSError:
        commit = ""
    meta = {"scene": str(Path(a.scene).relative_to(REPO)) if a.scene.startswith(str(REPO)) else a.scene,
            "spp": a.spp, "seed": a.seed, "resolution": r.stats["resolution"], "device": r.stats["device"],
            "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "commit": commit, "seconds": r.stats["seconds"]["render"],
            "nonfinite_samples": r.stats["nonfinite_samples"]}
    (out / f"{a.name}.json").write_text(json.dumps(meta, indent=2) + "\n")
    print(json.dumps(meta, indent=2))


if __name__ == "__main__":
    main()
