"""Benchmark: quasi-static squeeze of the ~5k-tet lemon, 20 load steps, friction 0.7, on one core.

Prints one JSON line. Target (issue 2): <= 0.5 s per squeeze, <= 1 GB peak memory.
Usage: python benchmarks/fem_squeeze.py [--repeats N]
"""
import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import resource  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from ymlab.fem import Material, squeeze  # noqa: E402
from ymlab.meshes import tetrahedralize  # noqa: E402
from ymlab.objects import make_object  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    mesh = tetrahedralize(make_object("lemon"))
    times = []
    for _ in range(args.repeats):
        t = time.perf_counter()
        r = squeeze(mesh, [0, 0, 0], [0, 1, 0], [0, 0, 1], 0.004, Material(1e5, 0.3), friction=0.7, n_steps=20)
        times.append(time.perf_counter() - t)
    print(
        json.dumps(
            {
                "benchmark": "fem_squeeze_lemon",
                "n_tets": mesh.n_tets,
                "n_nodes": mesh.n_nodes,
                "load_steps": 20,
                "friction": 0.7,
                "squeeze_m": 0.004,
                "force_n": round(r.force_n, 6),
                "seconds_median": round(float(np.median(times)), 4),
                "seconds_min": round(min(times), 4),
                "target_seconds": 0.5,
                "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
                "target_rss_mb": 1024,
                "threads": 1,
                "machine": f"{platform.machine()} {os.cpu_count()} cores, {platform.python_version()}",
            }
        )
    )


if __name__ == "__main__":
    main()
