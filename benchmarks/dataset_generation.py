"""Benchmark: the thesis's dataset (10,000 samples: 4 objects x 2,500 over 50 grasps each, 448² depth images)
generated from scratch with 2 local workers. Prints one JSON line.
Targets: <= 15 min wall, <= 2 GB peak memory per worker, <= 2 GB on disk (<= 200 KB per sample).
Usage: python benchmarks/dataset_generation.py [--samples-per-object N] [--workers W] [--folder DIR]
"""
import argparse
import json
import os
import platform
import shutil
import time

from _load import fresh_folder, peak_worker_rss
from ymlab.dataset import DatasetConfig, generate


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples-per-object", type=int, default=2500)
    ap.add_argument("--grasps-per-object", type=int, default=50)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--folder", default=None, help="where to write (default: a temporary folder, removed after)")
    args = ap.parse_args()
    folder, keep = fresh_folder(args.folder)
    config = DatasetConfig(samples_per_object=args.samples_per_object, grasps_per_object=args.grasps_per_object)
    with peak_worker_rss() as peak:
        t0 = time.perf_counter()
        index = generate(folder, config, workers=args.workers, progress=False)
    wall = time.perf_counter() - t0
    size = sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())
    print(
        json.dumps(
            {
                "benchmark": "dataset_generation",
                "samples": len(index),
                "workers": args.workers,
                "wall_seconds": round(wall, 1),
                "seconds_per_sample_per_worker": round(wall * args.workers / len(index), 4),
                "target_wall_seconds": 900,
                "peak_worker_rss_mb": round(peak["bytes"] / 2**20, 1),
                "target_worker_rss_mb": 2048,
                "disk_mb": round(size / 2**20, 1),
                "kb_per_sample": round(size / len(index) / 1024, 1),
                "target_disk_mb": 2048,
                "machine": f"{platform.machine()} {os.cpu_count()} cores, {platform.python_version()}",
            }
        )
    )
    if not keep:
        shutil.rmtree(folder.parent)


if __name__ == "__main__":
    main()
