"""Benchmark: the per-grasp FEM precompute and one squeeze sample (SAPIEN squeeze and hold, two 448² depth
renders), one thread. Prints one JSON line. Targets: precompute <= 1 s, one sample <= 0.25 s.
"""
import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"

import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

import ymlab  # noqa: E402
import ymlab.vulkan  # noqa: E402
from ymlab.grasps import GraspSamplerConfig, sample_grasps  # noqa: E402
from ymlab.simulation import SimObject, SqueezeConfig, SqueezeSimulator, grasp_response  # noqa: E402


def main():
    config = SqueezeConfig()
    sim = SqueezeSimulator(config, render=True)
    pre, sample, first, shared = {}, {}, {}, {}
    for name in ymlab.OBJECT_NAMES:
        obj = SimObject.from_name(name)
        gs = sample_grasps(ymlab.make_object(name), name, GraspSamplerConfig(n_grasps=5, seed=0))
        grasps = [gs[i] for i in range(len(gs))]
        responses, seconds = [], []
        for g in grasps:  # the first grasp assembles and factorises the stiffness; the others share it (ymlab.fem)
            t = time.perf_counter()
            responses.append(grasp_response(obj, g, 0.3, config, cache_dir=None))
            seconds.append(time.perf_counter() - t)
        pre[name] = float(np.mean(seconds))
        first[name], shared[name] = seconds[0], float(np.mean(seconds[1:]))
        sim.run(obj, grasps[0], 1e5, 0.3, response=responses[0])  # warm-up (shader compilation)
        times = []
        for i, E in enumerate(np.linspace(2e4, 5e5, 10)):
            t = time.perf_counter()
            sim.run(obj, grasps[i % len(grasps)], E, 0.3, response=responses[i % len(grasps)], seed=i)
            times.append(time.perf_counter() - t)
        sample[name] = float(np.median(times))
    print(
        json.dumps(
            {
                "benchmark": "squeeze_sample",
                "precompute_seconds_per_grasp": {k: round(v, 3) for k, v in pre.items()},
                "precompute_seconds_first_grasp": {k: round(v, 3) for k, v in first.items()},
                "precompute_seconds_other_grasps": {k: round(v, 3) for k, v in shared.items()},
                "sample_seconds_median": {k: round(v, 4) for k, v in sample.items()},
                "target_precompute_seconds": 1.0,
                "target_sample_seconds": 0.25,
                "image_px": [config.camera.width_px, config.camera.height_px],
                "physics_steps": int(round((config.pregrasp_gap_m / config.close_speed_m_s + config.settle_s + (config.approach_gap_m + config.squeeze_m / 2) / config.squeeze_speed_m_s + config.hold_s) / config.timestep_s)),
                "threads": 1,
                "renderer": ymlab.vulkan.state(),
                "machine": f"{platform.machine()} {os.cpu_count()} cores, {platform.python_version()}",
            }
        )
    )


if __name__ == "__main__":
    main()
