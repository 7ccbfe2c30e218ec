"""Path-tracer throughput: ours (method="pt") against Mitsuba 3's `path` integrator, same scene, same run.

    python benchmarks/bench_pt.py [--spp 64] [--runs 5] [--res 256] [--variant llvm_ad_rgb] [--profile]
                                  [--device 0:0] [--kernels DIR ...]
    python benchmarks/bench_pt.py --quick        # 16x16, 2 spp, 1 run: the script works (numbers mean nothing)

Mitsuba's variant: --variant, else the first of llvm_ad_rgb, scalar_rgb that renders here
(pyrender_pmc.interop.mitsuba.choose_variant); without Mitsuba, or without a variant that renders, its
rows are left out and the reason printed.

Canonical Cornell box (scenes/cornell-box/cornell-box.json: max_segments 32, rr_start 5 = Mitsuba's
max_depth 32, rr_depth 5) at 256x256. Both renderers are warmed first (our kernels built and the BVH
cached; Mitsuba's JIT kernels traced and compiled by a first render), then each is timed over `--runs`
renders of `--spp` samples per pixel with different seeds, the renderers interleaved round-robin
(run k of each, then run k + 1) so a change of load on a shared machine hits all alike; the median is
reported.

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


def usable_mitsuba(variant):
    """(variant, None) of a Mitsuba variant that renders here (``variant``, or the first usable default), or
    (None, why) when Mitsuba is missing or no such variant renders."""
    try:
        import mitsuba  # noqa: F401
    except ImportError:
        return None, "mitsuba is not installed (pip install mitsuba)"
    from pyrender_pmc.interop import mitsuba as pm
    v, why = pm.choose_variant(variant)
    return (v, None) if v is not None else (None, why)


def bench_mitsuba(scene, res, spp, runs, variant, max_depth=None):
    """(median wall s, variant, device label) or None when Mitsuba is missing or cannot render here."""
    variant, _ = usable_mitsuba(variant)
    if variant is None:
        return None
    import mitsuba as mi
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


def ours_runner(scene, res, spp, root=None):
    """One warm render of ours per call (kernels from `root`): returns (wall s, CPU s, kernel s, rays/sample, label)."""
    kw = dict(spp=spp, resolution=(res, res), device=DEVICE)
    with kernel_tree(root):
        pyrender_pmc.render(scene, seed=999, **dict(kw, spp=max(1, spp // 8)))   # warm: build + BVH cache

    def run(seed):
        with kernel_tree(root):
            c0, t0 = time.process_time(), time.perf_counter()
            r = pyrender_pmc.render(scene, seed=seed, **kw)
            w, c = time.perf_counter() - t0, time.process_time() - c0
        return w, c, r.stats["seconds"]["kernels"], r.stats["rays"] / r.stats["samples"], r.stats["device"]
    return run


def mitsuba_runner(scene, res, spp, variant):
    """One warm Mitsuba render per call, or None when Mitsuba cannot render here (usable_mitsuba says why)."""
    variant, _ = usable_mitsuba(variant)
    if variant is None:
        return None
    import mitsuba as mi
    from pyrender_pmc.interop import mitsuba as pm
    ms = pm.load(scene, resolution=(res, res), spp=spp, variant=variant)
    pm.render(ms, spp=spp, seed=999)        # warm: JIT trace + compile
    try:
        import drjit as dr
        threads = dr.thread_count()
    except Exception:
        threads = os.cpu_count()
    label = f"Mitsuba {mi.__version__} {mi.variant()} on {cpu_name()} ({threads} threads)"

    def run(seed):
        c0, t0 = time.process_time(), time.perf_counter()
        pm.render(ms, spp=spp, seed=seed)
        w, c = time.perf_counter() - t0, time.process_time() - c0
        return w, c, float("nan"), float("nan"), label
    return run


def interleaved(runners, runs):
    """Time the runners round-robin (run k of every renderer, then run k + 1, ...) so that a change of
    the machine's load hits all of them alike; per runner the medians of wall, CPU and kernel seconds."""
    res = {name: [] for name, _ in runners}
    for k in range(runs):
        for name, run in runners:
            res[name].append(run(k))
    out = {}
    for name, rs in res.items():
        out[name] = (statistics.median(r[0] for r in rs), statistics.median(r[1] for r in rs),
                     statistics.median(r[2] for r in rs), statistics.mean(r[3] for r in rs), rs[-1][4])
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--spp", type=int, default=64)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--res", type=int, default=256)
    ap.add_argument("--variant", default=None, help="Mitsuba variant (default: the first of llvm_ad_rgb, "
                    "scalar_rgb that renders here)")
    ap.add_argument("--profile", action="store_true")
    ap.add_argument("--device", default=None)
    ap.add_argument("--kernels", action="append", default=[], metavar="DIR")
    ap.add_argument("--quick", action="store_true", help="16x16, 2 spp, 1 run: the script works, not numbers")
    a = ap.parse_args(argv)
    if a.quick:
        a.res, a.spp, a.runs = 16, 2, 1
    global DEVICE
    DEVICE = a.device
    scene = pyrender_pmc.load_scene(SCENE)
    n = a.res * a.res * a.spp
    print(f"Cornell box {a.res}x{a.res}, {a.spp} spp, median of {a.runs} warm runs; "
          f"max_segments {scene.max_segments}, rr_start {scene.rr_start}; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    la0 = os.getloadavg()[0]
    runners = [("ours pt", ours_runner(scene, a.res, a.spp))]
    for i, root in enumerate(a.kernels):
        runners.append((f"ours [k{i + 1}]", ours_runner(scene, a.res, a.spp, root)))
    mrun = mitsuba_runner(scene, a.res, a.spp, a.variant)
    if mrun is not None:
        runners.append(("mitsuba path", mrun))
    else:
        print(f"Mitsuba left out: {usable_mitsuba(a.variant)[1]}")
    med = interleaved(runners, a.runs)
    print(f"load average {la0:.2f} (start) -> {os.getloadavg()[0]:.2f} (end); runs interleaved round-robin")
    print(f"{'renderer':<14} {'wall s':>7} {'Ms/s wall':>10} {'Ms/s kernel':>12} {'Ms/CPU-s':>9} {'rays/sample':>12}  device")
    for i, (name, _) in enumerate(runners):
        w, c, k, rp, dv = med[name]
        if name.startswith("ours [k"):
            dv = f"kernels from {a.kernels[int(name[7:-1]) - 1]}"
        print(f"{name:<14} {w:7.3f} {n / w / 1e6:10.3f} {n / k / 1e6:12.3f} {n / c / 1e6:9.3f} {rp:12.3f}  {dv}")
    if mrun is not None:
        mw, mc = med["mitsuba path"][:2]
        for name, _ in runners[:-1]:
            w, c, k = med[name][:3]
            print(f"ratio {name}/Mitsuba: wall {mw / w:.3f}, kernel-only {mw / k:.3f}, per CPU-second {mc / c:.3f}")
    if a.profile:
        pspp = max(1, a.spp // 4)
        pn = a.res * a.res * pspp
        print(f"\nprofile ({pspp} spp, median of 3): Msamples/s by max_segments")
        extra = "".join(f" {f'[k{i + 1}] Ms/s':>12}" for i in range(len(a.kernels)))
        print(f"{'max_seg':>7} {'ours Ms/s':>10} {'ours rays/s.':>13} {'ours Mrays/s':>13}{extra} {'mitsuba Ms/s':>13}")
        for ms_ in (1, 2, 3, 5, 32):
            w, k, rp, _ = bench_ours(scene, a.res, pspp, 3, max_segments=ms_)
            ks = ""
            for root in a.kernels:
                with kernel_tree(root):
                    _, kk, _, _ = bench_ours(scene, a.res, pspp, 3, max_segments=ms_)
                ks += f" {pn / kk / 1e6:12.3f}"
            mm = bench_mitsuba(scene, a.res, pspp, 3, a.variant, max_depth=ms_)
            mt = pn / mm[0] / 1e6 if mm else float("nan")
            print(f"{ms_:7d} {pn / k / 1e6:10.3f} {rp:13.3f} {pn * rp / k / 1e6:13.3f}{ks} {mt:13.3f}")
        w, _, _, _ = bench_ours(scene, a.res, pspp, 3, defines={"PT_COUNT_RAYS": 0})
        w1, _, _, _ = bench_ours(scene, a.res, pspp, 3, defines={"PT_COUNT_RAYS": 1})
        print(f"PT_COUNT_RAYS=0: {pn / w / 1e6:.3f} Ms/s vs =1: {pn / w1 / 1e6:.3f} Ms/s (launch time only)")


if __name__ == "__main__":
    main()
