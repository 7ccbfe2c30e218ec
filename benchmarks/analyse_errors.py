"""Where a table1 run's error comes from (issue 10, item 7): per scene and method, from the images and
stats that ``benchmarks/table1.py`` wrote to OUT.

    python benchmarks/analyse_errors.py OUT [--mode equal-time]

Per run (median over seeds in the table): Err; the share of Err carried by the 10 and the 100 worst pixels
(a few bright pixels = heavy seeds or fireflies; a spread error = noise or blotches); the worst pixels'
value over the reference's; for the PMC methods the share of the seeded energy paid by the flush (seeds
not reached before the deadline, paid f R at their raster point: path-tracing noise at n_uniform spp), the
chains per started seed, and per path class the share of mutations and of the deposited energy with the
acceptance rate.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import pyrender_pmc as pp  # noqa: E402
from pyrender_pmc import metrics  # noqa: E402


def analyse_run(out: Path, run: dict, ref, s):
    img = np.asarray(pp.read_image(out / run["image"]))[..., :3]
    e = metrics.perceptual_error_map(img, ref, s)
    Y, Yr = metrics.luminance(img), metrics.luminance(ref)
    flat = np.sort(e.ravel())[::-1]
    tot = max(flat.sum(), 1e-300)
    worst = np.argsort(e.ravel())[::-1][:10]
    row = dict(err=float(e.mean()), top10=float(flat[:10].sum() / tot), top100=float(flat[:100].sum() / tot),
               worst_ratio=float(np.median(Y.ravel()[worst] / np.maximum(Yr.ravel()[worst], 1e-12))))
    st = json.loads((out / run["stats_file"]).read_text())
    if "path_classes" in st:
        seeded = st.get("energy_seeded", 0.0) + st.get("energy_flushed", 0.0)
        row["flushed_share"] = st.get("energy_flushed", 0.0) / max(seeded, 1e-300)
        row["chains_per_seed"] = st.get("chains", 0) / max(st.get("seeds_started", 0), 1)
        pc = st["path_classes"]
        mut = sum(c["mutations"] for c in pc.values()) or 1
        dep = sum(c["energy_deposited"] for c in pc.values()) or 1
        row["classes"] = {k: dict(mutations=c["mutations"] / mut, energy=c["energy_deposited"] / dep,
                                  accepted=c["accepted"] / max(c["mutations"], 1)) for k, c in pc.items()}
        row["S"] = st.get("S")
    return row


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("out")
    ap.add_argument("--mode", default="equal-time")
    a = ap.parse_args(argv)
    out = Path(a.out)
    res = json.loads((out / "table1.json").read_text())
    print(f"# Error analysis of {out} ({res['meta']['command']})\n")
    for entry in res["scenes"]:
        if entry.get("skipped"):
            continue
        ref = np.asarray(pp.read_image(out / entry["reference_exr"]))[..., :3]
        s = entry["display_scale"]
        print(f"## {entry['scene']}\n")
        print("| method | Err | top-10 px share | top-100 px share | worst px / ref | flushed energy | chains / seed "
              "| per class: mutations / energy / accepted |")
        print("|---|---|---|---|---|---|---|---|")
        for row in res["rows"]:
            if row["scene"] != entry["scene"] or row["mode"] != a.mode or not row["runs"]:
                continue
            rs = [analyse_run(out, r, ref, s) for r in row["runs"]]
            med = lambda k: float(np.median([r[k] for r in rs])) if k in rs[0] else None  # noqa: E731
            cls = ""
            if "classes" in rs[0]:
                names = sorted({k for r in rs for k in r["classes"]})
                parts = []
                for k in names:
                    v = [r["classes"].get(k, dict(mutations=0, energy=0, accepted=0)) for r in rs]
                    parts.append(f"{k} {np.median([x['mutations'] for x in v]):.0%} / "
                                 f"{np.median([x['energy'] for x in v]):.0%} / {np.median([x['accepted'] for x in v]):.0%}")
                cls = "; ".join(parts)
            fl = med("flushed_share")
            cps = med("chains_per_seed")
            print(f"| {row['method']} | {med('err'):.4g} | {med('top10'):.0%} | {med('top100'):.0%} | "
                  f"{med('worst_ratio'):.3g} | {'' if fl is None else f'{fl:.0%}'} | "
                  f"{'' if cps is None else f'{cps:.2f}'} | {cls} |")
        print()


if __name__ == "__main__":
    main()
