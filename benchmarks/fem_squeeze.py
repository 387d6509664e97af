"""Benchmark: quasi-static squeeze of the ~5k-tet lemon, 20 load steps, friction 0.7.

Times the squeeze as ymlab runs it (BLAS pinned to ``$YMLAB_BLAS_THREADS`` = 1 thread), on an idle machine and
while a second process keeps another core busy, and then with BLAS left at its default thread count
(``YMLAB_BLAS_THREADS=default``) under the same load: the gap is why ymlab pins (ymlab.threads).
Prints one JSON line. Target: <= 0.5 s per squeeze, <= 1 GB peak memory.
Usage: python benchmarks/fem_squeeze.py [--repeats N]
"""
import argparse
import json
import os
import platform
import resource
import time

import numpy as np

import ymlab.fem as fem
from ymlab.fem import Material, squeeze
from ymlab.meshes import tetrahedralize
from ymlab.objects import make_object
from ymlab.threads import ENV, _controller

from _load import busy_core


def timed(mesh, repeats, threads_env):
    os.environ[ENV] = threads_env
    times = []
    for _ in range(repeats):
        fem._FACTORISATIONS.clear()  # each repeat assembles and factorises, as a squeeze on a new mesh does
        t = time.perf_counter()
        r = squeeze(mesh, [0, 0, 0], [0, 1, 0], [0, 0, 1], 0.004, Material(1e5, 0.3), friction=0.7, n_steps=20)
        times.append(time.perf_counter() - t)
    return r, times


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    mesh = tetrahedralize(make_object("lemon"))
    default_threads = max(i["num_threads"] for i in _controller().info() if i["user_api"] == "blas")
    r, times = timed(mesh, args.repeats, "1")
    with busy_core():
        r_loaded, loaded = timed(mesh, args.repeats, "1")
        r_default, default = timed(mesh, args.repeats, "default")
    assert abs(r_default.force_n / r.force_n - 1) < 1e-9 and r_loaded.force_n == r.force_n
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
                "seconds_median_other_core_busy": round(float(np.median(loaded)), 4),
                "default_blas_threads": default_threads,
                "seconds_median_default_threads_other_core_busy": round(float(np.median(default)), 4),
                "seconds_max_default_threads_other_core_busy": round(max(default), 4),
                "machine": f"{platform.machine()} {os.cpu_count()} cores, {platform.python_version()}",
            }
        )
    )


if __name__ == "__main__":
    main()
