"""Closest-hit ray throughput of the OpenCL BVH vs Embree (embreex) on the same rays.

    python benchmarks/bench_rays.py [--size 1024] [--random 1048576] [--repeat 5] [--stats] [--hot]
                                    [--meshes 100k,1m]
    python benchmarks/bench_rays.py --quick      # meshes from 5000 dragon faces, 64x64 + 4096 rays, 1 repeat

Coherent primary rays: a pinhole camera framing the mesh, size x size pixels. Incoherent rays: origins
uniform in the bounding box, directions uniform on the sphere. Warm timings (kernel built, BVH and rays
uploaded, one warm-up launch), median of --repeat launches; the OpenCL time is the kernel launch to
completion, the Embree time one ``scene.run(o, d, output=1)`` call (embreex traces on one thread, PoCL on
all cores). "Mrays/CPU-s" divides by the process CPU seconds instead (all threads), a per-core rate that
other jobs on a shared machine disturb much less than the wall-clock rate. --stats adds node visits and triangle
packets tested per ray (a -D BVH_STATS build).
"""
from __future__ import annotations

import argparse
import os

import numpy as np

from common import device_label, median_time, meshes, stamp, table

from pyrender_pmc.accel.bvh import build_bvh
from pyrender_pmc.accel.raycast import RayCaster
from pyrender_pmc.device import get_context


def primary_rays(pos, size):
    P = pos.reshape(-1, 3).astype(np.float64)
    lo, hi = P.min(0), P.max(0)
    c = 0.5 * (lo + hi)
    r = 0.5 * np.linalg.norm(hi - lo)
    fwd = -np.array([0.35, 0.25, 1.0])
    fwd /= np.linalg.norm(fwd)
    tan = np.tan(np.radians(20))
    eye = c - fwd * (r / np.sin(np.radians(20)))
    right = np.cross(fwd, [0, 1, 0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    x = (np.arange(size) + 0.5) / size * 2 - 1
    X, Y = np.meshgrid(x, -x)
    d = fwd + tan * (X[..., None] * right + Y[..., None] * up)
    d = d.reshape(-1, 3)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = np.broadcast_to(eye, d.shape)
    return o.astype(np.float32), d.astype(np.float32)


def random_rays(pos, n, seed=0):
    P = pos.reshape(-1, 3)
    lo, hi = P.min(0), P.max(0)
    rng = np.random.default_rng(seed)
    o = lo + rng.random((n, 3)) * (hi - lo)
    d = rng.standard_normal((n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return o.astype(np.float32), d.astype(np.float32)


def embree_scene(pos):
    from embreex import rtcore_scene as rtcs
    from embreex.mesh_construction import TriangleMesh
    sc = rtcs.EmbreeScene()
    TriangleMesh(sc, pos)
    return sc


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=int, default=1024)
    ap.add_argument("--random", type=int, default=1 << 20)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--stats", action="store_true")
    ap.add_argument("--meshes", default="100k,1m")
    ap.add_argument("--hot", action="store_true",
                    help="profile aid: every ray repeated 64 times in a row (data hot in cache), to split "
                         "the time into compute and memory stalls")
    ap.add_argument("--quick", action="store_true", help="small stand-in meshes, 64x64 primary and 4096 random "
                    "rays, one repeat (the script works; the numbers mean nothing)")
    args = ap.parse_args(argv)
    if args.quick:
        args.size, args.random, args.repeat = 64, 4096, 1
    ctx = get_context()
    try:
        import embreex  # noqa: F401
        have_embree = True
    except ImportError:
        have_embree = False
        print("embreex not installed (pip install embreex): Embree columns skipped")
    rows, prof = [], []
    for name, pos in meshes(tuple(args.meshes.split(",")), quick=args.quick):
        bvh = build_bvh(pos, cache_dir=False)
        rc = RayCaster(ctx, bvh)
        sc = embree_scene(pos) if have_embree else None
        for kind, (o, d) in (("primary", primary_rays(pos, args.size)), ("random", random_rays(pos, args.random))):
            if args.hot:
                kind += " x64 hot"
                o, d = np.repeat(o[::64], 64, 0), np.repeat(d[::64], 64, 0)
            n = o.shape[0]
            batch = rc.upload(o, d)
            t_cl, c_cl = median_time(lambda: rc.launch(batch), args.repeat, cpu=True)
            _, _, _, prim = rc.fetch(batch)
            row = [name, f"{pos.shape[0]:,}", kind, f"{n:,}", f"{(prim >= 0).mean():.3f}", f"{n / t_cl / 1e6:.2f}"]
            if sc is not None:
                t_em, c_em = median_time(lambda: sc.run(o, d, output=1), args.repeat, cpu=True)
                res = sc.run(o, d, output=1)
                agree = np.mean(res["primID"] == prim)
                row += [f"{n / t_em / 1e6:.2f}", f"{t_em / t_cl:.2f}x", f"{n / c_cl / 1e6:.2f}",
                        f"{n / c_em / 1e6:.2f}", f"{c_em / c_cl:.2f}x", f"{agree:.5f}"]
            rows.append(row)
            if args.stats:
                rs = RayCaster(ctx, bvh, stats=True)
                b2 = rs.upload(o, d)
                rs.launch(b2)
                _, s = rs.fetch(b2)
                prof.append([name, kind, f"{s[:, 0].mean():.1f}", f"{s[:, 1].mean():.1f}",
                             f"{4 * s[:, 1].mean():.1f}", int(s[:, 0].max()), int(s[:, 1].max())])
    print(f"# closest-hit rays, {stamp()}, OpenCL: {device_label(ctx)}, {os.cpu_count()} CPUs, "
          f"load average {os.getloadavg()[0]:.1f}")
    hdr = ["mesh", "triangles", "rays", "n", "hit frac", "OpenCL Mrays/s"]
    if have_embree:
        hdr += ["embreex Mrays/s", "OpenCL / embreex", "OpenCL Mrays/CPU-s", "embreex Mrays/CPU-s",
                "per-CPU-s ratio", "same prim"]
    print(table(rows, hdr))
    if prof:
        print()
        print(table(prof, ["mesh", "rays", "nodes/ray", "packets/ray", "tri tests/ray", "max nodes",
                           "max packets"]))


if __name__ == "__main__":
    main()
