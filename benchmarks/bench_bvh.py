"""BVH build time (cache disabled) for the 100k dragon and a ~1M-triangle mesh.

    python benchmarks/bench_bvh.py [--repeat N]
    python benchmarks/bench_bvh.py --quick       # both meshes made from 5000 dragon faces, 1 build each
"""
from __future__ import annotations

import argparse
import os
import time

from common import meshes, stamp, table

from pyrender_pmc.accel.bvh import build_bvh


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="small stand-in meshes, one build (the script works)")
    args = ap.parse_args(argv)
    if args.quick:
        args.repeat = 1
    rows = []
    for name, pos in meshes(quick=args.quick):
        ts, cs = [], []
        for _ in range(args.repeat):
            c0 = time.process_time()
            b = build_bvh(pos, cache_dir=False)
            cs.append(time.process_time() - c0)
            ts.append(b.build_seconds)
        ts.sort()
        cs.sort()
        rows.append([name, f"{pos.shape[0]:,}", f"{ts[len(ts) // 2]:.2f}", f"{min(ts):.2f}",
                     f"{cs[len(cs) // 2]:.2f}", b.n_nodes,
                     b.n_packets, f"{pos.shape[0] / b.n_packets:.2f}", b.depth, b.stack_need])
    print(f"# BVH build, numpy binned SAH -> BVH4, cache disabled, {stamp()}, {os.cpu_count()} CPUs, "
          f"load average {os.getloadavg()[0]:.1f}")
    print(table(rows, ["mesh", "triangles", "median s", "min s", "CPU s (median)", "nodes", "packets", "tris/packet",
                       "depth", "stack need"]))


if __name__ == "__main__":
    main()
