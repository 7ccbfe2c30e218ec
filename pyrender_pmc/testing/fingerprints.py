"""Fingerprints of a fixed set of renders: the proof that a restructure changed no image (issue 17).

Each configuration is rendered at a tiny size and reduced to a fingerprint: the image's per-channel sums
and sums of squares (float64), its 4x4-block means, and the integer statistics the run is decided by
(seeds traced, chains, mutations tried). tests/test_fingerprints.py renders them again and compares with
tests/references/fingerprints.json, recorded before the restructure by

    python -m pyrender_pmc.testing.fingerprints --record tests/references/fingerprints.json

Images are reproducible only up to the order of the device's float atomic adds (tests/test_pmc.py), so
the float parts are compared with a relative tolerance (``RTOL``), the integer parts exactly.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
BOX = REPO / "scenes" / "cornell-box" / "cornell-box.json"
DRAGON = REPO / "scenes" / "dragon" / "dragon.json"
RTOL = 2e-4      # float atomics: the order of the deposits' adds (and float32 rounding of the film)

_PMC = dict(method="pmc-er-e", population=256, mutations=4, S=2)
# name -> (scene, render keyword arguments); resolution and seed fixed per configuration
CONFIGS = {
    "pt_box": (BOX, dict(method="pt", spp=8, resolution=(32, 32), seed=3)),
    "pt_dragon": (DRAGON, dict(method="pt", spp=4, resolution=(32, 24), seed=4)),
    "E_box": (BOX, dict(_PMC, resolution=(24, 24), seed=5)),
    "E_lens_only": (BOX, dict(_PMC, resolution=(24, 24), seed=6, perturbations=("lens",))),
    "E_all_paths": (BOX, dict(_PMC, resolution=(24, 24), seed=7, pt_classes=())),
    "E_acceptance_pilot": (BOX, dict(_PMC, resolution=(24, 24), seed=8, elimination="acceptance",
                                     adapt_alpha="pilot")),
    "E_T_cap": (BOX, dict(_PMC, resolution=(24, 24), seed=9, T=3)),
    "E_time_S_fixed": (BOX, dict(_PMC, resolution=(24, 24), seed=10, time=600.0)),
    "lens_new_box": (BOX, dict(_PMC, resolution=(24, 24), seed=11, lens="new")),
    "variance": (BOX, dict(_PMC, resolution=(24, 24), seed=12, regeneration="variance", n_variance=1024)),
    "variance_nocap_quantum": (BOX, dict(_PMC, resolution=(24, 24), seed=13, regeneration="variance",
                                         n_variance=1024, variance_cap=0, r_mode="quantum")),
    "caustics_constant": (BOX, dict(_PMC, resolution=(24, 24), seed=14, regeneration="caustics",
                                    n_caustics=2048)),
    "caustics_paper_quantum": (BOX, dict(_PMC, resolution=(24, 24), seed=15, regeneration="caustics",
                                         n_caustics=2048, caustic_weights="paper", r_mode="quantum")),
    "var_caustics_balance": (BOX, dict(_PMC, resolution=(24, 24), seed=16, regeneration="variance+caustics",
                                       n_variance=1024, n_caustics=2048, caustic_weights="balance")),
    "var_caustics_lens_new": (BOX, dict(_PMC, resolution=(24, 24), seed=17, regeneration="variance+caustics",
                                        n_variance=1024, n_caustics=2048, lens="new")),
    "preset_best": (BOX, dict(_PMC, resolution=(24, 24), seed=18, preset="best")),
    "dragon_caustics_lens_new": (DRAGON, dict(_PMC, resolution=(32, 24), seed=19, regeneration="caustics",
                                              n_caustics=2048, lens="new")),
}
INT_STATS = ("spp", "samples", "seeds_traced", "seeds_started", "seeds_flushed", "chains", "mutations_tried",
             "S")


def fingerprint(image: np.ndarray, stats: dict) -> dict:
    img = np.asarray(image, np.float64)
    H, W = img.shape[:2]
    h4, w4 = H // 4 * 4, W // 4 * 4
    blocks = img[:h4, :w4].reshape(h4 // 4, 4, w4 // 4, 4, 3).mean(axis=(1, 3))
    return {"sum": img.sum(axis=(0, 1)).tolist(), "sum2": (img * img).sum(axis=(0, 1)).tolist(),
            "blocks": blocks.tolist(), "ints": {k: int(stats[k]) for k in INT_STATS if k in stats}}


def render_config(name: str) -> dict:
    import pyrender_pmc as pp
    scene, kw = CONFIGS[name]
    r = pp.render(pp.load_scene(scene), **kw)
    return fingerprint(r.image, r.stats)


def compare(got: dict, want: dict, rtol: float = RTOL) -> list:
    """The differences between two fingerprints (empty: the same image)."""
    bad = []
    if got["ints"] != want["ints"]:
        bad.append(f"integer stats {got['ints']} != {want['ints']}")
    for key in ("sum", "sum2", "blocks"):
        g, w = np.asarray(got[key]), np.asarray(want[key])
        scale = np.abs(np.asarray(want["sum"])).max() / max(np.asarray(want["blocks"]).size / 3, 1) \
            if key == "blocks" else np.abs(w).max()
        err = np.abs(g - w).max() / max(scale, 1e-30)
        if g.shape != w.shape or err > rtol:
            bad.append(f"{key}: largest difference {err:.2e} of its scale (tolerance {rtol:g})")
    return bad


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--record", type=Path, help="write the fingerprints of every configuration to this file")
    ap.add_argument("--check", type=Path, help="compare every configuration with this file")
    ap.add_argument("configs", nargs="*", default=list(CONFIGS))
    a = ap.parse_args(argv)
    out = {name: render_config(name) for name in a.configs}
    if a.record:
        a.record.write_text(json.dumps(out, indent=1) + "\n")
    if a.check:
        want = json.loads(a.check.read_text())
        fails = {n: compare(out[n], want[n]) for n in out}
        for n, bad in fails.items():
            print(f"{n}: {'same' if not bad else '; '.join(bad)}")
        return 1 if any(fails.values()) else 0
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
