"""Benchmark: the BLAS-heavy hot paths other than the FEM squeeze (benchmarks/fem_squeeze.py), as ymlab runs them
(BLAS pinned to one thread) and with BLAS left at its default thread count, both while a second process keeps
another core busy: grasp sampling (50 grasps on the lemon) and the ν response of one lemon grasp (8 FEM solves
and the spline). Evaluation and training run in torch, on torch's own threads, and are not affected.

Prints one JSON line. Usage: python benchmarks/blas_threads.py [--repeats N]
"""
import argparse
import json
import os
import platform
import time

import numpy as np

import ymlab
from fem_squeeze import busy_core  # noqa: E402 - the same load as the FEM benchmark
from ymlab.grasps import GraspSamplerConfig, sample_grasps
from ymlab.simulation import SimObject, nu_response
from ymlab.threads import ENV


def median_seconds(fn, repeats):
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return round(float(np.median(times)), 4)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    surface = ymlab.make_object("lemon")
    obj = SimObject.from_name("lemon")
    grasp = sample_grasps(surface, "lemon", GraspSamplerConfig(n_grasps=1))[0]
    paths = {
        "grasp_sampling_50_lemon": lambda: sample_grasps(surface, "lemon", GraspSamplerConfig(n_grasps=50)),
        "nu_response_8_points": lambda: nu_response(obj, grasp, (0.2, 0.45), 8, cache_dir=None),
    }
    out = {}
    with busy_core():
        for name, fn in paths.items():
            os.environ[ENV] = "1"
            pinned = median_seconds(fn, a.repeats)
            os.environ[ENV] = "default"
            default = median_seconds(fn, a.repeats)
            out[name] = {"seconds_pinned_1_thread": pinned, "seconds_default_threads": default, "ratio": round(default / pinned, 2)}
    os.environ[ENV] = "1"
    print(json.dumps({"benchmark": "blas_threads", "other_core_busy": True, "paths": out,
                      "machine": f"{platform.machine()} {os.cpu_count()} cores, {platform.python_version()}"}))


if __name__ == "__main__":
    main()
