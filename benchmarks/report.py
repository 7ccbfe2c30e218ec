"""Report of a benchmarks/table1.py run: Markdown with PNGs (issue 10).

    python benchmarks/report.py benchmarks/out/table1            # writes OUT/report.md and OUT/report/*.png
    python benchmarks/report.py benchmarks/results/table1_equal_time_30s_3scenes.json \
        --out benchmarks/results/report_30s --no-figures         # the committed report, from the JSON alone

Reads OUT/table1.json (or a recorded RESULT.json with its RESULT.md) and the images / maps table1.py saved
beside it, and writes, per scene and mode (linking only the files that exist):

* the table (OUT/table1.md, verbatim);
* each method's image (first seed) beside the reference;
* the same caustic crop of every method side by side (the paper's Fig. 2), nearest-neighbour enlarged;
* β maps and seed counts where a method's stats provide them (table1.py saves 2-D arrays found in
  ``stats["maps"]`` or ``stats["pools"][pool]`` as maps/*.npy), else "not available for this method";
* acceptance and success rates per perturbation (accepted / tried, valid / tried, mean displacement, energy
  share) and per path class (accepted / mutations, chains, energy share), from result.stats;
* Err versus time of all methods: a table of the points, and one plot per scene and mode (log-log; the
  curve points and every seed's main run).

Plots need matplotlib (``pip install -e .[bench]``); without it the report says so and keeps the rest.
``--no-figures`` leaves them out on purpose: benchmarks/results keeps reports without figures (PNGs are not
committed), each made again from its committed JSON by the one command its header states.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import dataclass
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


@dataclass
class Sources:
    """Where a report reads and writes. ``base``: the table1 output folder the JSON's file paths (images,
    stats, maps) are relative to; ``dest``: the folder of report.md (figures go to dest/report/)."""
    json_path: Path
    table_md: Path
    base: Path
    dest: Path

    @classmethod
    def of(cls, src, dest=None) -> "Sources":
        """``src``: a table1 output folder (OUT/table1.json, OUT/table1.md) or a recorded JSON (RESULT.json
        beside RESULT.md, e.g. benchmarks/results/); ``dest`` defaults to the folder of the JSON."""
        src = Path(src)
        if src.suffix == ".json":
            js, md = src, src.with_suffix(".md")
        else:
            js, md = src / "table1.json", src / "table1.md"
        return cls(js, md, js.parent, Path(dest) if dest is not None else js.parent)

    def link(self, rel):
        """The path of base/``rel`` relative to dest (for a Markdown link) if that file exists, else None."""
        if not rel:
            return None
        p = self.base / rel
        return os.path.relpath(p, self.dest) if p.is_file() else None

    def figure(self, name: str) -> Path:
        figs = self.dest / "report"
        figs.mkdir(parents=True, exist_ok=True)
        return figs / name


def images_md(S: Sources, sc: dict, rows) -> list:
    """The reference and each method's first-seed image, those that exist."""
    L = ["### Images (first seed)", ""]
    ref = S.link(sc.get("reference_png"))
    runs = {r["method"]: S.link(r["runs"][0]["png"]) for r in rows if r["runs"]}
    if ref is None and not any(runs.values()):
        return L + [f"Not in `{_repo_rel(S.base)}`: the run's images were not kept (table1.py writes them under "
                    "its --out; re-run the command above to see them).", ""]
    cells = [f"![reference]({ref})" if ref else "(not kept)"]
    for r in rows:
        cells.append((f"![{r['method']}]({runs[r['method']]})" if runs[r["method"]] else "(not kept)")
                     if r["runs"] else r["status"])
    return L + ["| reference | " + " | ".join(r["method"] for r in rows) + " |", "|---" * (len(rows) + 1) + "|",
                "| " + " | ".join(cells) + " |", ""]


def crops_md(S: Sources, plt, sc: dict, rows, slug: str) -> list:
    if not sc.get("caustic_crop") or plt is None:
        return []
    L = ["### Caustic crops (the paper's Fig. 2)", ""]
    images = [sc["reference_exr"]] + [r["runs"][0]["image"] for r in rows if r["runs"]]
    if not all(S.link(f) for f in images):
        return L + ["Not available: the run's images are not in this folder.", ""]
    p = S.figure(f"{slug}_crops.png")
    crop_figure(plt, S.base, sc, rows, pp.read_image(S.base / sc["reference_exr"]), p)
    return L + [f"![crops]({os.path.relpath(p, S.dest)})", ""]


def maps_md(S: Sources, plt, name: str, rows, slug: str) -> list:
    L = ["### β maps and seed counts", ""]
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
            if S.link(f) is None:
                L.append(f"* {r['method']} {mname}: `{f}` (not in this folder)")
            elif plt is not None:
                p = S.figure(f"{slug}_{r['method'].replace('+', 'p')}_{mname}.png")
                map_figure(plt, np.load(S.base / f), p, f"{name} {r['method']}: {mname}")
                L.append(f"* {r['method']} {mname}: ![{mname}]({os.path.relpath(p, S.dest)})")
            else:
                L.append(f"* {r['method']} {mname}: `{S.link(f)}`")
    return L + [""]


def err_time_md(S: Sources, plt, name: str, mode: str, rows, slug: str) -> list:
    """Err versus time: the points as a table (from the JSON), and the plot when matplotlib is there."""
    L = ["### Err versus time", "", "First seed at several budgets (curve) and every seed's main run.", "",
         "| Method | run | Time (s) | Err | caustic-crop Err |", "|---|---|---|---|---|"]
    for r in rows:
        pts = [(f"curve {c['fraction']:g}", c) for c in r.get("curve", [])]
        pts += [(f"seed {x['seed']}", x) for x in r["runs"]]
        for label, c in pts:
            crop = "—" if c.get("caustic_err") is None else f"{c['caustic_err']:.4g}"
            L.append(f"| {r['method']} | {label} | {c['time']:.2f} | {c['err']:.4g} | {crop} |")
    L.append("")
    if plt is not None and any(r["runs"] for r in rows):
        p = S.figure(f"{slug}_err_time.png")
        err_time_figure(plt, rows, p, f"{name}, {mode}")
        L += [f"![Err vs time]({os.path.relpath(p, S.dest)})", ""]
    return L


def _repo_rel(p: Path) -> str:
    p = Path(p).resolve()
    return str(p.relative_to(REPO)) if p.is_relative_to(REPO) else str(p)


def intro_md(S: Sources, res: dict, plt, figures: bool) -> list:
    L = ["# Table 1 report", ""]
    if res["meta"].get("quick"):
        L += ["**--quick run: a pipeline test at tiny resolution; the numbers mean nothing.**", ""]
    cmd = ["python benchmarks/report.py", _repo_rel(S.json_path if S.json_path.name != "table1.json" else S.base)]
    if S.dest != S.base:
        cmd += ["--out", _repo_rel(S.dest)]
    if not figures:
        cmd.append("--no-figures")
    L += [f"Made by `{' '.join(cmd)}` from `{_repo_rel(S.json_path)}` (the run's record); it links only files "
          "that are there.", ""]
    if not figures:
        L += ["*Figures left out (--no-figures): the crop figures, map images and Err-versus-time plots.*", ""]
    elif plt is None:
        L += ["*matplotlib is not installed (`pip install -e .[bench]`): the crop figures, map images and "
              "Err-versus-time plots are left out.*", ""]
    return L


def table_md(S: Sources, res: dict) -> list:
    """The table: the run's own table1.md (RESULT.md) verbatim, else made again from the JSON."""
    if S.table_md.exists():
        text = S.table_md.read_text()
    else:
        sys.path.insert(0, str(REPO / "benchmarks"))
        from table1 import markdown
        text = markdown(res)
    return [text.replace("# Table 1 on this machine", "## The table", 1), ""]


def report(src, dest=None, figures: bool = True) -> Path:
    """Write DEST/report.md (and DEST/report/*.png) for a table1 run: ``src`` its output folder or its
    recorded JSON (see Sources.of). ``figures=False`` leaves the plots out (a report to commit: PNGs are
    not committed)."""
    S = Sources.of(src, dest)
    res = json.loads(S.json_path.read_text())
    plt = _plt() if figures else None
    L = intro_md(S, res, plt, figures) + table_md(S, res)
    for sc in res["scenes"]:
        name = sc["scene"]
        if sc.get("skipped"):
            L += [f"## {name}", "", f"skipped: {sc['skipped']}", ""]
            continue
        for mode in res["meta"]["modes"]:
            rows = sorted([r for r in res["rows"] if r["scene"] == name and r["mode"] == mode],
                          key=lambda r: METHOD_ORDER.index(r["method"]) if r["method"] in METHOD_ORDER else 99)
            if not rows:
                continue
            slug = f"{name}_{mode}"
            L += [f"## {name}, {mode}", ""] + images_md(S, sc, rows) + crops_md(S, plt, sc, rows, slug)
            L += maps_md(S, plt, name, rows, slug)
            L += ["### Acceptance and success rates", ""] + rates_tables(rows) + [""]
            L += err_time_md(S, plt, name, mode, rows, slug)
    S.dest.mkdir(parents=True, exist_ok=True)
    path = S.dest / "report.md"
    path.write_text("\n".join(L) + "\n")
    return path


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("src", nargs="?", default=str(REPO / "benchmarks" / "out" / "table1"),
                    help="table1.py's output folder, or a recorded table1 JSON such as "
                         "benchmarks/results/RESULT.json (default %(default)s)")
    ap.add_argument("--out", default=None, help="folder of report.md (default: the folder of the JSON)")
    ap.add_argument("--no-figures", action="store_true", help="no plots (a report to commit)")
    a = ap.parse_args(argv)
    p = report(Path(a.src), a.out, figures=not a.no_figures)
    print(f"wrote {p}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
