"""Benchmark: one estimate by the physics route (``python -m ymlab estimate --surface``; ``ymlab.physics``) on one
core: seconds per stage (registration, the two-level FEM, the sensitivity solves), for the first estimate on an object
and for a second squeeze of the same object in the same process (its surface model kept). Squeezes: two grasps of the
lemon made by ``ymlab.dataset.generate`` (128² images, extrapolated labels, seed 5), the priors' defaults (ν and μ
unknown: five extra solves). Prints one JSON line. The target: at most 15 s per estimate.
Usage: python benchmarks/physics_estimate.py
"""
import json
import tempfile
import time
from pathlib import Path


def main():
    from ymlab.configs import CameraConfig, DatasetConfig, SqueezeConfig
    from ymlab.dataset import generate
    from ymlab.objects import make_object
    from ymlab.physics import estimate_from_surface
    from ymlab.pose import camera_in_grasp
    from ymlab.runner import git_commit, machine_description
    from ymlab.store import DatasetFolder
    from ymlab.threads import blas_threads

    cfg = DatasetConfig(objects=("lemon",), samples_per_object=2, grasps_per_object=2, seed=5, force_labels="extrapolated",
                        squeeze=SqueezeConfig(camera=CameraConfig(width_px=128, height_px=128)))
    with tempfile.TemporaryDirectory() as tmp, blas_threads():
        folder = Path(tmp) / "data"
        index = generate(folder, cfg, workers=1, progress=False)
        store = DatasetFolder(folder)
        surface = make_object("lemon")
        runs = []
        for _, row in index.sort_values("grasp_id").iterrows():
            depth, _ = store.depth_pair_m(int(row["sample"]), index)
            pose = camera_in_grasp(store.grasps("lemon")[int(row.grasp_id)], cfg.squeeze.camera)
            t = time.perf_counter()
            e = estimate_from_surface(surface, depth, float(row.force_n), float(row.distance_initial_m), float(row.distance_final_m),
                                      camera=cfg.squeeze.camera, camera_pose=pose, squeeze=cfg.squeeze)
            runs.append({"seconds": round(time.perf_counter() - t, 2), "stages_s": e.seconds, "E_over_true": round(e.E_pa / float(row.E_pa), 4),
                         "inside_95": bool(e.E_low_pa <= row.E_pa <= e.E_high_pa)})
    print(json.dumps({"benchmark": "physics_estimate", "first_estimate_s": runs[0]["seconds"], "second_estimate_s": runs[1]["seconds"],
                      "runs": runs, "target_s": 15, "commit": git_commit(), "machine": machine_description()}))


if __name__ == "__main__":
    main()
