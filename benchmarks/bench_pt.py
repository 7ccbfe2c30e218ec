"""Path-tracer throughput: ours (method="pt") against Mitsuba 3's `path` integrator, same scene, same run.

    python benchmarks/bench_pt.py [--spp 64] [--runs 5] [--res 256] [--variant llvm_ad_rgb] [--profile]
                                  [--device 0:0] [--kernels DIR ...]

Canonical Cornell box (scenes/cornell-box/cornell-box.json: max_segments 32, rr_start 5 = Mitsuba's
max_depth 32, rr_depth 5) at 256x256. Both renderers are warmed first (our kernels built and the BVH
cached; Mitsuba's JIT kernels traced and compiled by a first render), then each is timed over `--runs`
renders of `--spp` samples per pixel with different seeds; the median is reported.

Msamples/s = width x height x spp / seconds. "wall" is the whole render call (ours: scene upload +
launches + read-back; Mitsuba: mi.render incl. film development); "kernel" (ours only) is the time in
the path-tracing launches; "Ms/CPU-s" divides by the process CPU time (all threads), the fairer figure
on a machine shared with other jobs. Ratios ours/Mitsuba are given for wall, kernel and CPU time.

--profile adds a breakdown of our time: the same render at max_segments 1, 2, 3, 5, 32 (Mitsuba at the
same max_depth for comparison) and with ray counting compiled out (-D PT_COUNT_RAYS=0).

--device picks our OpenCL device (as render(device=...), e.g. "1:0" for the second PoCL platform).
--kernels DIR (repeatable) also times ours with the kernel tree DIR (a full, edited copy of kernels/)
in the same run, e.g. a proposed kernel change against the committed one; the load average is
printed before and after.
"""
from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import pyrender_pmc  # noqa: E402

SCENE = REPO / "scenes" / "cornell-box" / "cornell-box.json"


def cpu_name() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "CPU"


DEVICE = None   # --device


class kernel_tree:
    """Context manager: build our kernels from the kernel tree `root` (None: the committed kernels/)."""

    def __init__(self, root):
        self.root = Path(root).resolve() if root else None

    def __enter__(self):
        import pyrender_pmc.program as prog
        self._old = prog.kernel_dir
        if self.root is not None:
            prog.kernel_dir = lambda: self.root
        return self

    def __exit__(self, *exc):
        import pyrender_pmc.program as prog
        prog.kernel_dir = self._old


def bench_ours(scene, res, spp, runs, max_segments=None, defines=None):
    """(median wall s, median kernel s, rays per sample, device label)."""
    kw = dict(spp=spp, resolution=(res, res), max_segments=max_segments, device=DEVICE)
    if defines:
        return _bench_ours_defines(scene, res, spp, runs, max_segments, defines)
    pyrender_pmc.render(scene, seed=999, **dict(kw, spp=max(1, spp // 8)))   # warm: build + BVH cache
    walls, kerns, rays, cpus = [], [], [], []
    label = ""
    for k in range(runs):
        c0, t0 = time.process_time(), time.perf_counter()
        r = pyrender_pmc.render(scene, seed=k, **kw)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
        kerns.append(r.stats["seconds"]["kernels"])
        rays.append(r.stats["rays"] / r.stats["samples"])
        label = r.stats["device"]
    bench_ours.cpu_seconds = statistics.median(cpus)
    return statistics.median(walls), statistics.median(kerns), statistics.mean(rays), label


def _bench_ours_defines(scene, res, spp, runs, max_segments, defines):
    """Our path tracer with extra -D defines (measurement only: same kernel source)."""
    from pyrender_pmc.device import get_context
    from pyrender_pmc.integrators.path import PathTracer
    from pyrender_pmc.program import get_program
    ctx = get_context(DEVICE)
    from pyrender_pmc.scene.device import DeviceScene
    ds = DeviceScene(scene, ctx, resolution=(res, res), max_segments=max_segments)
    times = []
    for k in range(runs + 1):
        pt = PathTracer(ds, seed=k)
        pt.prg = get_program(ctx, "integrators/pt.cl", defines)
        pt.kernel = pt.prg.kernel("pt_render")
        left = spp
        t0 = time.perf_counter()
        while left > 0:      # launches of <= 8 spp, like render()'s batching
            n = min(8, left)
            pt.run(n)
            left -= n
        if k:                # the first is the warm-up (kernel build)
            times.append(time.perf_counter() - t0)
    med = statistics.median(times)
    return med, med, float("nan"), ctx.info.label


def bench_mitsuba(scene, res, spp, runs, variant, max_depth=None):
    """(median wall s, variant, device label) or None when Mitsuba is missing."""
    try:
        import mitsuba as mi
    except ImportError:
        return None
    from pyrender_pmc.interop import mitsuba as pm
    if max_depth is not None:
        import copy
        scene = copy.copy(scene)
        scene.max_segments = int(max_depth)
    ms = pm.load(scene, resolution=(res, res), spp=spp, variant=variant)
    pm.render(ms, spp=spp, seed=999)        # warm: JIT trace + compile
    walls, cpus = [], []
    for k in range(runs):
        c0, t0 = time.process_time(), time.perf_counter()
        pm.render(ms, spp=spp, seed=k)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    bench_mitsuba.cpu_seconds = statistics.median(cpus)
    try:
        import drjit as dr
        threads = dr.thread_count()
    except Exception:
        threads = os.cpu_count()
    label = f"Mitsuba {mi.__version__} {mi.variant()} on {cpu_name()} ({threads} threads)"
    return statistics.median(walls), mi.variant(), label


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--spp", type=int, default=64)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--res", type=int, default=256)
    ap.add_argument("--variant", default="llvm_ad_rgb")
    ap.add_argument("--profile", action="store_true")
    ap.add_argument("--device", default=None)
    ap.add_argument("--kernels", action="append", default=[], metavar="DIR")
    a = ap.parse_args(argv)
    global DEVICE
    DEVICE = a.device
    scene = pyrender_pmc.load_scene(SCENE)
    n = a.res * a.res * a.spp
    print(f"Cornell box {a.res}x{a.res}, {a.spp} spp, median of {a.runs} warm runs; "
          f"max_segments {scene.max_segments}, rr_start {scene.rr_start}; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    la0 = os.getloadavg()[0]
    wall, kern, rps, dev = bench_ours(scene, a.res, a.spp, a.runs)
    c_ours = bench_ours.cpu_seconds
    rows = [("ours pt", dev, wall, n / wall / 1e6, n / kern / 1e6, n / c_ours / 1e6, rps)]
    for i, root in enumerate(a.kernels):
        with kernel_tree(root):
            w_, k_, r_, _ = bench_ours(scene, a.res, a.spp, a.runs)
        rows.append((f"ours [k{i + 1}]", f"kernels from {root}", w_, n / w_ / 1e6, n / k_ / 1e6,
                     n / bench_ours.cpu_seconds / 1e6, r_))
    m = bench_mitsuba(scene, a.res, a.spp, a.runs, a.variant)
    if m is not None:
        c_mi = bench_mitsuba.cpu_seconds
        rows.append(("mitsuba path", m[2], m[0], n / m[0] / 1e6, float("nan"), n / c_mi / 1e6, float("nan")))
    print(f"load average {la0:.2f} (start) -> {os.getloadavg()[0]:.2f} (end)")
    print(f"{'renderer':<14} {'wall s':>7} {'Ms/s wall':>10} {'Ms/s kernel':>12} {'Ms/CPU-s':>9} {'rays/sample':>12}  device")
    for name, dv, w, r1, r2, r3, rp in rows:
        print(f"{name:<14} {w:7.3f} {r1:10.3f} {r2:12.3f} {r3:9.3f} {rp:12.3f}  {dv}")
    if m is not None:
        print(f"ratio ours/Mitsuba: wall {m[0] / wall:.3f}, kernel-only {m[0] / kern:.3f}, "
              f"per CPU-second {c_mi / c_ours:.3f}")
        for name, _, w_, r1, _, r3, _ in rows[1:-1]:
            print(f"ratio {name}/Mitsuba: wall {m[0] / w_:.3f}, per CPU-second {r3 / (n / c_mi / 1e6):.3f}")
    if a.profile:
        pspp = max(1, a.spp // 4)
        pn = a.res * a.res * pspp
        print(f"\nprofile ({pspp} spp, median of 3): Msamples/s by max_segments")
        print(f"{'max_seg':>7} {'ours Ms/s':>10} {'ours rays/s.':>13} {'ours Mrays/s':>13} {'mitsuba Ms/s':>13}")
        for ms_ in (1, 2, 3, 5, 32):
            w, k, rp, _ = bench_ours(scene, a.res, pspp, 3, max_segments=ms_)
            mm = bench_mitsuba(scene, a.res, pspp, 3, a.variant, max_depth=ms_)
            mt = pn / mm[0] / 1e6 if mm else float("nan")
            print(f"{ms_:7d} {pn / k / 1e6:10.3f} {rp:13.3f} {pn * rp / k / 1e6:13.3f} {mt:13.3f}")
        w, _, _, _ = bench_ours(scene, a.res, pspp, 3, defines={"PT_COUNT_RAYS": 0})
        w1, _, _, _ = bench_ours(scene, a.res, pspp, 3, defines={"PT_COUNT_RAYS": 1})
        print(f"PT_COUNT_RAYS=0: {pn / w / 1e6:.3f} Ms/s vs =1: {pn / w1 / 1e6:.3f} Ms/s (launch time only)")


if __name__ == "__main__":
    main()
