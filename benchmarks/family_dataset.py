"""Benchmark: a shape-family dataset made for generalisation: 1,000 family members of all kinds x 5
grasps (broad sampler, mu = 0.3) x 2 E values = 10,000 samples, 448² depth images, gmsh meshes, 2 local workers,
from scratch. Prints one JSON line.
Target: <= 45 min wall on this 2-core machine; resumable (`generate` is, shard by shard).
Usage: python benchmarks/family_dataset.py [--shapes N] [--grasps-per-shape G] [--samples-per-shape S]
       [--mesher gmsh|ftetwild] [--workers W] [--folder DIR]   (a folder given is kept: it is the dataset)
"""
import argparse
import json
import os
import platform
import shutil
import time

from _load import fresh_folder, peak_worker_rss
from ymlab.configs import MESHERS
from ymlab.dataset import family_dataset_config, generate


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--shapes", type=int, default=1000)
    ap.add_argument("--grasps-per-shape", type=int, default=5)
    ap.add_argument("--samples-per-shape", type=int, default=10)
    ap.add_argument("--mesher", default="gmsh", choices=MESHERS)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--folder", default=None, help="where to write (default: a temporary folder, removed after)")
    args = ap.parse_args()
    folder, keep = fresh_folder(args.folder)
    config = family_dataset_config(args.shapes, args.grasps_per_shape, args.samples_per_shape, mesher=args.mesher)
    with peak_worker_rss() as peak:
        t0 = time.perf_counter()
        index = generate(folder, config, workers=args.workers, progress=False)
    wall = time.perf_counter() - t0
    # the meshes and grasps are all made before the first shard: the newest grasp file ends that phase
    prepared = max(p.stat().st_mtime for p in (folder / "grasps").iterdir()) - (folder / "dataset.json").stat().st_mtime
    size = sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())
    print(
        json.dumps(
            {
                "benchmark": "family_dataset",
                "shapes": args.shapes,
                "grasps": int(index.groupby(["object", "grasp_id"]).ngroups),
                "samples": len(index),
                "mesher": args.mesher,
                "workers": args.workers,
                "wall_seconds": round(wall, 1),
                "meshes_and_grasps_seconds": round(prepared, 1),
                "seconds_per_grasp_per_worker": round((wall - prepared) * args.workers / index.groupby(["object", "grasp_id"]).ngroups, 3),
                "target_wall_seconds": 2700,
                "peak_worker_rss_mb": round(peak["bytes"] / 2**20, 1),
                "disk_mb": round(size / 2**20, 1),
                "machine": f"{platform.machine()} {os.cpu_count()} cores, {platform.python_version()}",
            }
        )
    )
    if not keep:
        shutil.rmtree(folder.parent)


if __name__ == "__main__":
    main()
