"""Report of a benchmarks/table1.py run: Markdown with PNGs (issue 10).

    python benchmarks/report.py benchmarks/out/table1            # writes OUT/report.md and OUT/report/*.png

Reads OUT/table1.json and the images / stats / maps table1.py saved there and writes, per scene and mode:

* the table (OUT/table1.md, verbatim);
* each method's image (first seed) beside the reference;
* the same caustic crop of every method side by side (the paper's Fig. 2), nearest-neighbour enlarged;
* β maps and seed counts where a method's stats provide them (table1.py saves 2-D arrays found in
  ``stats["maps"]`` or ``stats["pools"][pool]`` as maps/*.npy), else "not available for this method";
* acceptance and success rates per perturbation (accepted / tried, valid / tried, mean displacement, energy
  share) and per path class (accepted / mutations, chains, energy share), from result.stats;
* Err versus time of all methods, one plot per scene and mode (log-log; the curve points and every seed's
  main run).

Plots need matplotlib (``pip install -e .[bench]``); without it the report says so and keeps the rest.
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

METHOD_ORDER = ("PT", "E", "+Lens", "+Reg", "+Lens+Reg", "Best")


def _plt():
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        return plt
    except ImportError:
        return None


def _rel(p: Path, base: Path) -> str:
    return str(Path(p).relative_to(base)) if str(p).startswith(str(base)) else str(p)


def tonemap(img, exposure):
    return np.clip(pp.imageio.linear_to_srgb(np.asarray(img[..., :3], np.float64) * 2.0 ** exposure), 0, 1)


def crop_figure(plt, out: Path, scene: dict, rows, ref, path: Path, zoom=8):
    """Fig. 2: the caustic crop of the reference and every method, side by side."""
    x0, y0, x1, y1 = scene["caustic_crop"]
    panels = [("reference", ref)]
    for r in rows:
        if r["runs"]:
            panels.append((r["method"], pp.read_image(out / r["runs"][0]["image"])))
    fig, axes = plt.subplots(1, len(panels), figsize=(2.2 * len(panels), 2.4), squeeze=False)
    for ax, (name, img) in zip(axes[0], panels):
        ax.imshow(tonemap(img[y0:y1, x0:x1], scene["png_exposure"]), interpolation="nearest")
        ax.set_title(name, fontsize=9)
        ax.axis("off")
    fig.suptitle(f"{scene['scene']}: caustic crop {tuple(scene['caustic_crop'])}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def err_time_figure(plt, rows, path: Path, title: str):
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.6))
    for r in rows:
        if not r["runs"]:
            continue
        pts = sorted([(c["time"], c["err"], c.get("caustic_err")) for c in r.get("curve", [])]
                     + [(x["time"], x["err"], x.get("caustic_err")) for x in r["runs"] if x["seed"] == r["runs"][0]["seed"]])
        t = [p[0] for p in pts]
        l0, = ax[0].loglog(t, [p[1] for p in pts], "o-", label=r["method"])
        ax[0].loglog([x["time"] for x in r["runs"]], [x["err"] for x in r["runs"]], "x", color=l0.get_color())
        if all(p[2] is not None for p in pts):
            l1, = ax[1].loglog(t, [p[2] for p in pts], "o-", label=r["method"])
            ax[1].loglog([x["time"] for x in r["runs"]], [x["caustic_err"] for x in r["runs"]], "x",
                         color=l1.get_color())
    for a, what in zip(ax, ("Err (whole image)", "Err (caustic crop)")):
        a.set_xlabel("render time (s)")
        a.set_ylabel(what)
        a.grid(True, which="both", alpha=0.3)
        a.legend(fontsize=8)
    fig.suptitle(title + " (o-: first seed at several budgets; x: every seed's main run)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def map_figure(plt, arr, path: Path, title: str):
    fig, ax = plt.subplots(figsize=(4, 3.2))
    im = ax.imshow(arr, interpolation="nearest")
    fig.colorbar(im, ax=ax)
    ax.set_title(title, fontsize=8)
    ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _pct(a, b):
    return f"{a / b:.1%}" if b else "—"


def rates_tables(rows):
    L = ["Per perturbation (first seed): success = valid proposals / tried, acceptance = Σ a / tried "
         "(expected acceptance of the Metropolis step), energy = share of the deposited energy.", "",
         "| Method | perturbation | tried | success | acceptance | mean displacement (px) | energy share |",
         "|---|---|---|---|---|---|---|"]
    for r in rows:
        if not r["runs"] or r["method"] == "PT":
            continue
        per = r["runs"][0]["stats"].get("perturbations", {})
        tot = sum(d.get("energy_deposited", 0.0) for d in per.values()) or 0.0
        for name, d in per.items():
            L.append(f"| {r['method']} | {name} | {d['tried']} | {_pct(d['valid'], d['tried'])} | "
                     f"{_pct(d['accepted'], d['tried'])} | {d['mean_displacement_px']:.3g} | "
                     f"{_pct(d['energy_deposited'], tot)} |")
    L += ["", "Per path class (first seed): acceptance = Σ a / mutations.", "",
          "| Method | path class | chains | mutations | acceptance | energy share |", "|---|---|---|---|---|---|"]
    for r in rows:
        if not r["runs"] or r["method"] == "PT":
            continue
        pc = r["runs"][0]["stats"].get("path_classes", {})
        tot = sum(d.get("energy_deposited", 0.0) for d in pc.values()) or 0.0
        for name, d in pc.items():
            L.append(f"| {r['method']} | {name} | {d['chains']} | {d['mutations']} | "
                     f"{_pct(d['accepted'], d['mutations'])} | {_pct(d['energy_deposited'], tot)} |")
    return L


def report(out: Path) -> Path:
    out = Path(out)
    res = json.loads((out / "table1.json").read_text())
    figs = out / "report"
    figs.mkdir(exist_ok=True)
    plt = _plt()
    L = ["# Table 1 report", ""]
    if res["meta"].get("quick"):
        L += ["**--quick run: a pipeline test at tiny resolution; the numbers mean nothing.**", ""]
    if plt is None:
        L += ["*matplotlib is not installed (`pip install -e .[bench]`): the crop figures, map images and "
              "Err-versus-time plots are left out.*", ""]
    table = out / "table1.md"
    if table.exists():
        L += [table.read_text().replace("# Table 1 on this machine", "## The table", 1), ""]
    for sc in res["scenes"]:
        name = sc["scene"]
        if sc.get("skipped"):
            L += [f"## {name}", "", f"skipped: {sc['skipped']}", ""]
            continue
        ref = pp.read_image(out / sc["reference_exr"])
        for mode in res["meta"]["modes"]:
            rows = sorted([r for r in res["rows"] if r["scene"] == name and r["mode"] == mode],
                          key=lambda r: METHOD_ORDER.index(r["method"]) if r["method"] in METHOD_ORDER else 99)
            if not rows:
                continue
            slug = f"{name}_{mode}"
            L += [f"## {name}, {mode}", "", "### Images (first seed)", "",
                  "| reference | " + " | ".join(r["method"] for r in rows) + " |",
                  "|---" * (len(rows) + 1) + "|"]
            cells = [f"![reference]({sc['reference_png']})"]
            for r in rows:
                cells.append(f"![{r['method']}]({r['runs'][0]['png']})" if r["runs"] else r["status"])
            L += ["| " + " | ".join(cells) + " |", ""]
            if sc.get("caustic_crop") and plt is not None:
                p = figs / f"{slug}_crops.png"
                crop_figure(plt, out, sc, rows, ref, p)
                L += ["### Caustic crops (the paper's Fig. 2)", "", f"![crops]({_rel(p, out)})", ""]
            L += ["### β maps and seed counts", ""]
            for r in rows:
                if r["method"] == "PT":
                    continue
                maps = r["runs"][0].get("maps", {}) if r["runs"] else {}
                if not maps:
                    L.append(f"* {r['method']}: not available for this method"
                             + (f" ({r['status']})" if not r["status"].startswith("ok") else
                                " (its stats hold no β / seed-count map)"))
                    continue
                for mname, f in maps.items():
                    if plt is not None:
                        p = figs / f"{slug}_{r['method'].replace('+', 'p')}_{mname}.png"
                        map_figure(plt, np.load(out / f), p, f"{name} {r['method']}: {mname}")
                        L.append(f"* {r['method']} {mname}: ![{mname}]({_rel(p, out)})")
                    else:
                        L.append(f"* {r['method']} {mname}: `{f}`")
            L += ["", "### Acceptance and success rates", ""] + rates_tables(rows) + [""]
            if plt is not None:
                p = figs / f"{slug}_err_time.png"
                err_time_figure(plt, rows, p, f"{name}, {mode}")
                L += ["### Err versus time", "", f"![Err vs time]({_rel(p, out)})", ""]
    path = out / "report.md"
    path.write_text("\n".join(L) + "\n")
    return path


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", nargs="?", default=str(REPO / "benchmarks" / "out" / "table1"),
                    help="table1.py's output folder (default %(default)s)")
    a = ap.parse_args(argv)
    p = report(Path(a.out))
    print(f"wrote {p}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
