"""Benchmark: the BLAS-calling hot paths other than the squeeze, pinned against default threads.

Times the grasp sampler (20 grasps on the lemon) and the ν response (8 FEM solves on [0.2, 0.45] for one lemon
grasp) as ymlab runs them (BLAS pinned to ``$YMLAB_BLAS_THREADS`` = 1), on an idle machine and while a second
process keeps another core busy, then with BLAS at its default thread count (``YMLAB_BLAS_THREADS=default``)
under the same load. Results must not depend on the thread count (checked). ``benchmarks/fem_squeeze.py``
does the same for the squeeze. Prints one JSON line.
Usage: python benchmarks/blas_threads.py [--repeats N]
"""
import argparse
import json
import os
import platform
import time

import numpy as np

import ymlab
from ymlab.grasps import GraspSamplerConfig, sample_grasps
from ymlab.simulation import SimObject, SqueezeConfig, nu_response
from ymlab.threads import ENV, _controller

from _load import busy_core


def timed(fn, repeats, threads_env):
    os.environ[ENV] = threads_env
    times, out = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return out, times


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    surface, obj = ymlab.make_object("lemon"), SimObject.from_name("lemon")
    grasp = sample_grasps(surface, "lemon", GraspSamplerConfig(n_grasps=1, seed=0))[0]
    work = {
        "grasp_sampling_20_lemon": (
            lambda: sample_grasps(surface, "lemon", GraspSamplerConfig(n_grasps=20, seed=0)),
            lambda g: np.concatenate([g.center_m, g.p1_m, g.p2_m]).ravel(),
        ),
        "nu_response_8_lemon": (
            lambda: nu_response(obj, grasp, (0.2, 0.45), 8, SqueezeConfig(), cache_dir=None),
            lambda r: r.at(0.33).force_per_pa,
        ),
    }
    default_threads = max(i["num_threads"] for i in _controller().info() if i["user_api"] == "blas")
    result = {"benchmark": "blas_threads", "default_blas_threads": default_threads, "repeats": args.repeats}
    for name, (fn, key) in work.items():
        ref, pinned = timed(fn, args.repeats, "1")
        with busy_core():
            _, loaded = timed(fn, args.repeats, "1")
            other, default = timed(fn, args.repeats, "default")
        np.testing.assert_allclose(key(other), key(ref), rtol=1e-9, atol=1e-15)
        result[name] = {
            "seconds_median_pinned": round(float(np.median(pinned)), 3),
            "seconds_median_pinned_other_core_busy": round(float(np.median(loaded)), 3),
            "seconds_median_default_other_core_busy": round(float(np.median(default)), 3),
            "seconds_max_default_other_core_busy": round(max(default), 3),
            "slowdown_default_over_pinned_busy": round(float(np.median(default) / np.median(loaded)), 2),
        }
    os.environ[ENV] = "1"
    result["machine"] = f"{platform.machine()} {os.cpu_count()} cores, {platform.python_version()}"
    print(json.dumps(result))


if __name__ == "__main__":
    main()
