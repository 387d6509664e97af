"""Benchmark: the per-grasp FEM precompute when ν is drawn per sample (solves on an 8-point Chebyshev grid of
[0.2, 0.45], cubic-spline interpolated), and the interpolation's error against direct solves at 5 off-grid ν,
one thread, 5 grasps per thesis object. Prints one JSON line.
"""
import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"

import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

import ymlab  # noqa: E402
from ymlab.grasps import GraspSamplerConfig, sample_grasps  # noqa: E402
from ymlab.simulation import SimObject, SqueezeConfig, grasp_response, nu_response  # noqa: E402

NU_RANGE, POINTS, CHECK = (0.2, 0.45), 8, (0.22, 0.27, 0.33, 0.38, 0.44)


def main():
    config = SqueezeConfig()
    seconds, force_err, disp_err, g_ratio = {}, {}, {}, {}
    for name in ymlab.OBJECT_NAMES:
        obj = SimObject.from_name(name)
        gs = sample_grasps(ymlab.make_object(name), name, GraspSamplerConfig(n_grasps=5, seed=0))
        times, fe, de, ratio = [], [], [], []
        for i in range(len(gs)):
            g = gs[i]
            t = time.perf_counter()
            interp = nu_response(obj, g, NU_RANGE, POINTS, config, cache_dir=None)
            times.append(time.perf_counter() - t)
            ratio.append(float(interp.at(NU_RANGE[1]).force_per_pa[-1].mean() / interp.at(NU_RANGE[0]).force_per_pa[-1].mean()))
            for nu in CHECK:
                direct, r = grasp_response(obj, g, nu, config, cache_dir=None), interp.at(nu)
                fe.append(float(np.abs(r.force_per_pa[1:] / direct.force_per_pa[1:] - 1).max()))
                de.append(float(np.abs(r.surface_displacement_m - direct.surface_displacement_m).max() * 1e3))
        seconds[name], force_err[name], disp_err[name], g_ratio[name] = float(np.median(times)), max(fe), max(de), float(np.mean(ratio))
    print(json.dumps({
        "benchmark": "nu_response", "nu_range": NU_RANGE, "grid_points": POINTS,
        "precompute_seconds_per_grasp": {k: round(v, 3) for k, v in seconds.items()},
        "max_force_rel_error": {k: float(f"{v:.3g}") for k, v in force_err.items()},
        "max_displacement_error_mm": {k: round(v, 4) for k, v in disp_err.items()},
        "force_ratio_nu_high_over_low": {k: round(v, 4) for k, v in g_ratio.items()},
        "threads": 1, "machine": f"{platform.machine()}, {os.cpu_count()} cores",
    }))


if __name__ == "__main__":
    main()
