"""PMC-ER-E mutation throughput: mutations/s and rays/s of the mutation kernel against the path tracer's
rays/s on the same scene and device (target: mutation rays/s >= 0.7x path-tracer rays/s).

    python benchmarks/bench_pmc.py [--device D] [--repeats 5]
    python benchmarks/bench_pmc.py --quick      # tiny images, population 500, 1 repeat: the script works

Both warm (kernels built, one untimed warm-up); median of the repeats. Rays counted by the kernels
(closest-hit and shadow rays alike).
"""
import argparse
import datetime
import os
import time
from pathlib import Path

import numpy as np

import pyrender_pmc as pp
from pyrender_pmc.integrators.path import PathTracer
from pyrender_pmc.integrators.pmc import PMCERE, PMCSettings
from pyrender_pmc.scene.device import DeviceScene

REPO = Path(__file__).resolve().parents[1]
# (name, scene file, resolution, --quick resolution)
SCENES = [("cornell-box", REPO / "scenes/cornell-box/cornell-box.json", (128, 128), (32, 32)),
          ("dragon", REPO / "scenes/dragon/dragon.json", (160, 120), (32, 24))]


def bench_pt(ds, spp, repeats):
    pt = PathTracer(ds, seed=1)
    pt.run(1)  # warm-up
    out = []
    for _ in range(repeats):
        r0 = pt.read()[3]
        dt = pt.run(spp)
        out.append(((pt.read()[3] - r0) / dt, spp * ds.width * ds.height / dt))
    return np.median(np.array(out), axis=0)


def bench_mutations(ds, settings, steps, repeats):
    """mutation rays/s, mutations/s and rays per mutation of the driver's inner steps (seeding excluded)"""
    p = PMCERE(ds, settings, seed=2)
    p.estimate_mean_energy()
    p.start_iteration()
    p.step()  # warm-up
    res = []
    for _ in range(repeats):
        rays_dt, muts, secs = 0, 0, 0.0
        for _ in range(steps):
            if p.iteration_exhausted():
                p.start_iteration()
            p.regenerate()
            r0 = p.rays()
            t0 = time.perf_counter()
            before = p.stats["mutations_tried"]
            p.mutate()
            secs += time.perf_counter() - t0
            rays_dt += p.rays() - r0
            muts += p.stats["mutations_tried"] - before
            p.roulette()
        res.append((rays_dt / secs, muts / secs, rays_dt / max(muts, 1)))
    p.finish_stats()
    st = p.stats
    kinds = {k: (st[f"{k}_accepted"] / max(st[f"{k}_tried"], 1), st[f"{k}_tried"]) for k in ("lens", "caustic")}
    return np.median(np.array(res), axis=0), kinds, st["not_perturbable"] / max(st["mutations_tried"], 1)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default=None)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="tiny images, population 500, one repeat of one step "
                    "(the script works; the numbers mean nothing)")
    a = ap.parse_args(argv)
    population, pt_spp, steps = (500, 1, 1) if a.quick else (5000, 4, 3)
    if a.quick:
        a.repeats = 1
    ctx = pp.get_context(a.device)
    print(f"device: {ctx.info.label}")
    print(f"date: {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC, load {os.getloadavg()[0]:.1f}")
    print("| scene | resolution | PT Mrays/s | PT Msamples/s | mutation Mrays/s | Mmutations/s | rays/mutation | ratio (target 0.7) | lens acc | caustic acc | not perturbable |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name, path, full_res, quick_res in SCENES:
        res = quick_res if a.quick else full_res
        if not path.exists():
            continue
        try:
            sc = pp.load_scene(path)
        except pp.SceneError as e:
            print(f"skip {name}: {e}")
            continue
        ds = DeviceScene(sc, ctx, resolution=res)
        pt_rays, pt_samples = bench_pt(ds, spp=pt_spp, repeats=a.repeats)
        (m_rays, m_rate, rpm), kinds, np_frac = bench_mutations(
            ds, PMCSettings(population=population, mutations=20, n_uniform=16), steps=steps, repeats=a.repeats)
        ratio = m_rays / pt_rays
        print(f"| {name} | {res[0]}x{res[1]} | {pt_rays / 1e6:.2f} | {pt_samples / 1e6:.3f} | {m_rays / 1e6:.2f} | "
              f"{m_rate / 1e6:.3f} | {rpm:.2f} | {ratio:.2f}x ({'met' if ratio >= 0.7 else 'NOT met'}) | "
              f"{kinds['lens'][0]:.0%} of {kinds['lens'][1]} | {kinds['caustic'][0]:.0%} of {kinds['caustic'][1]} | "
              f"{np_frac:.0%} |")


if __name__ == "__main__":
    main()
