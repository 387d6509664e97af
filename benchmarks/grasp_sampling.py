"""Benchmark: 50 antipodal, collision-free grasps on each of the four objects, one thread.

Prints one JSON line. Target: <= 10 s per object on one core.
"""
import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"

import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

import ymlab  # noqa: E402
from ymlab.grasps import GraspSamplerConfig, sample_grasps  # noqa: E402


def main():
    seconds, tries = {}, {}
    for name in ymlab.OBJECT_NAMES:
        surface = ymlab.make_object(name)
        t = time.perf_counter()
        g = sample_grasps(surface, name, GraspSamplerConfig(n_grasps=50, seed=0))
        seconds[name] = round(time.perf_counter() - t, 3)
        tries[name] = g.stats["closing"]
    print(
        json.dumps(
            {
                "benchmark": "grasp_sampling",
                "grasps_per_object": 50,
                "seconds_per_object": seconds,
                "seconds_max": max(seconds.values()),
                "target_seconds_per_object": 10.0,
                "closing_vectors_tried": tries,
                "threads": 1,
                "machine": f"{platform.machine()} {os.cpu_count()} cores, {platform.python_version()}",
            }
        )
    )


if __name__ == "__main__":
    main()
