"""Search for the most efficient unbiased pmc-er-e configuration at equal time (issue 10, item 7): every
candidate and PT rendered with the same time budget and seeds, Err / relMSE / crop Err against the stored
references, medians of per-seed Eff ratios vs PT. A shortlist for ``preset="best"``
(pyrender_pmc/integrators/pmc/presets.py), which is then settled by the three-scene table1 runs (the
highest geometric mean of Eff/PT over box, dragon and room; benchmarks/RESULTS.md "preset best": the
2-seed box pick of this search lost there).

    python benchmarks/search_preset.py --scenes cornell-box dragon --seconds 30 --seeds 2 --out /tmp/search
    python benchmarks/search_preset.py --quick --out /tmp/q     # table1's quick sizes, 0.3 s, 1 seed, 3
                                                                # candidates (PT, E, one +Reg): the script works
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

import pyrender_pmc as pp  # noqa: E402
from pyrender_pmc import metrics  # noqa: E402
import table1 as T  # noqa: E402

NON_CAUSTIC = ("emitter", "direct", "diffuse")
CANDIDATES = {
    "PT": None,
    "E": {},
    "E nu4": dict(n_uniform=4),
    "E split": dict(pt_classes=NON_CAUSTIC),
    "E split nu4": dict(pt_classes=NON_CAUSTIC, n_uniform=4),
    "Lens nu4": dict(n_uniform=4, lens="new"),
    "Lens split nu4": dict(pt_classes=NON_CAUSTIC, n_uniform=4, lens="new"),
    "Lens direct nu4": dict(pt_classes=("emitter", "direct"), n_uniform=4, lens="new"),
    "Lens direct nu2": dict(pt_classes=("emitter", "direct"), n_uniform=2, lens="new"),
    "Lens direct nu8": dict(pt_classes=("emitter", "direct"), n_uniform=8, lens="new"),
    "E direct nu4": dict(pt_classes=("emitter", "direct"), n_uniform=4),
    "E nu4 K5": dict(n_uniform=4, mutations=5),
    "Lens nu4 K5": dict(n_uniform=4, mutations=5, lens="new"),
    "Lens direct nu4 K5": dict(pt_classes=("emitter", "direct"), n_uniform=4, mutations=5, lens="new"),
    "LensReg direct nu4": dict(pt_classes=("emitter", "direct"), n_uniform=4, lens="new",
                               regeneration="variance+caustics", caustic_weights="balance"),
}
QUICK_CANDIDATES = ("PT", "E", "LensReg direct nu4")     # --quick: PT, the default, the regeneration branch


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", nargs="+", default=["cornell-box", "dragon"], choices=list(T.SCENES))
    ap.add_argument("--candidates", nargs="+", default=None, choices=list(CANDIDATES),
                    help="default: all (--quick: %s)" % ", ".join(QUICK_CANDIDATES))
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--out", default="/tmp/search_preset")
    ap.add_argument("--quick", action="store_true", help="table1's --quick resolutions, 0.3 s, 1 seed, the "
                    "QUICK_CANDIDATES (the script works; the numbers mean nothing)")
    a = ap.parse_args(argv)
    if a.candidates is None:
        a.candidates = list(QUICK_CANDIDATES if a.quick else CANDIDATES)
    if a.quick:
        a.seconds, a.seeds = 0.3, 1
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    results = dict(meta=dict(command="python " + " ".join(sys.argv), commit=T._commit(), load=os.getloadavg()[0],
                             device=pp.get_context().info.label, date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())),
                   rows=[])
    for scene_name in a.scenes:
        st = T.scene_settings(scene_name, a.quick, 1.0, dict(seconds=a.seconds))
        scene = pp.load_scene(REPO / T.SCENES[scene_name])
        ref_mean, ref_var, ref_desc = T.find_reference(T.SCENES[scene_name], st["resolution"])
        s = metrics.display_scale_from_reference(ref_mean)
        crop = scene.caustic_crop_at(tuple(st["resolution"]))
        base = dict(st["pmc"])
        n_pix = st["pixels"]
        for name in a.candidates:
            opts = CANDIDATES[name]
            for seed in range(a.seeds):
                if opts is None:
                    kw = dict(method="pt")
                else:
                    kw = dict(method="pmc-er-e", **base)
                    kw.update(opts)
                    if kw.get("regeneration", "stratified") != "stratified":
                        nu = kw.get("n_uniform", st["n_uniform"])
                        kw.setdefault("n_variance", int(0.5 * n_pix * nu))
                        kw.setdefault("n_caustics", int(kw["n_variance"] * st["paper"]["n_caustics"] / st["paper"]["n_variance"]))
                kw.update(resolution=tuple(st["resolution"]), seed=seed, time=a.seconds)
                if "radii" in kw:
                    kw["radii"] = tuple(kw["radii"])
                if seed == 0:   # warm-up (kernel builds)
                    w = T.warmup_kwargs(dict(kw, resolution=list(kw["resolution"])))
                    T.do_render(scene, w)
                r = pp.render(scene, **kw)
                ev = T.evaluate(r.image, ref_mean, ref_var, s, crop)
                secs = float(r.stats["seconds"]["render"])
                row = dict(scene=scene_name, candidate=name, seed=seed, time=secs, err=ev["err"], relmse=ev["relmse"],
                           caustic_err=ev["caustic_err"], S=r.stats.get("S", r.stats.get("spp")),
                           options={k: (list(v) if isinstance(v, tuple) else v) for k, v in kw.items()})
                print(f"{scene_name:12s} {name:20s} seed {seed} {secs:6.1f} s Err {ev['err']:.4g} relMSE {ev['relmse']:.4g} "
                      f"crop {ev['caustic_err']:.4g} S/spp {row['S']}", flush=True)
                results["rows"].append(row)
                (out / "search.json").write_text(json.dumps(T.jsonable(results), indent=1))
    # summary: per scene and candidate, median Err / crop Err and per-seed Eff ratio vs PT
    lines = ["| scene | candidate | Err | relMSE | crop Err | Eff / PT | crop Eff / PT |", "|---|---|---|---|---|---|---|"]
    for scene_name in a.scenes:
        pt = {r["seed"]: r for r in results["rows"] if r["scene"] == scene_name and r["candidate"] == "PT"}
        for name in a.candidates:
            rs = [r for r in results["rows"] if r["scene"] == scene_name and r["candidate"] == name]
            if not rs:
                continue
            ratio = [pt[r["seed"]]["err"] * pt[r["seed"]]["time"] / (r["err"] * r["time"]) for r in rs if r["seed"] in pt]
            cratio = [pt[r["seed"]]["caustic_err"] * pt[r["seed"]]["time"] / (r["caustic_err"] * r["time"])
                      for r in rs if r["seed"] in pt]
            med = lambda v: float(np.median(v)) if v else float("nan")  # noqa: E731
            lines.append(f"| {scene_name} | {name} | {med([r['err'] for r in rs]):.4g} | {med([r['relmse'] for r in rs]):.4g} | "
                         f"{med([r['caustic_err'] for r in rs]):.4g} | {med(ratio):.3g} | {med(cratio):.3g} |")
    md = "\n".join(lines)
    (out / "search.md").write_text(md + "\n")
    print(md)


if __name__ == "__main__":
    main()
