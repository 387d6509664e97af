"""Benchmark: the two-level extrapolated squeeze (``references.extrapolated_squeeze``, ``python -m ymlab squeeze
--refine 0.002 --extrapolate``) of the first grasp per thesis object that notebook 20 refines (thesis sampler,
seed 1), 3 mm: seconds per grasp on one core, meshing both outline-following levels included, and the force per
pascal against notebook 20's converged g∞ (``figures/20_conforming.csv``, where its extrapolation is reliable).
Prints one JSON line. Issue 12's target: within 2 % of g∞ at ≤ 1 s median per grasp.
Usage: python benchmarks/extrapolated_squeeze.py [--size-near 2e-3] [--objects banana lemon orange rectangle]
"""
import argparse
import json
import multiprocessing as mp
import platform
import statistics
import time
from pathlib import Path


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size-near", type=float, default=2e-3, help="the coarser level's element size (m) near the contacts")
    ap.add_argument("--objects", nargs="+", default=["banana", "lemon", "orange", "rectangle"])
    args = ap.parse_args()
    if not 5e-4 <= args.size_near <= 1e-2:
        ap.error(f"--size-near must be in [5e-4, 1e-2] m, got {args.size_near}")
    import pandas as pd

    from ymlab.fem import Material
    from ymlab.grasps import GraspSamplerConfig, sample_grasps
    from ymlab.objects import make_object
    from ymlab.references import extrapolated_squeeze
    from ymlab.threads import blas_threads

    table = Path(__file__).resolve().parents[1] / "figures" / "20_conforming.csv"
    ref = pd.read_csv(table) if table.exists() else None
    rows = []
    with blas_threads():
        for name in args.objects:
            surface = make_object(name)
            grasp = sample_grasps(surface, name, GraspSamplerConfig(n_grasps=3, seed=1))[0]
            t = time.perf_counter()
            e = extrapolated_squeeze(surface, grasp, 0.003, Material(1e5, 0.3), size_near_m=args.size_near, friction=0.7)
            seconds = time.perf_counter() - t  # cutting the surface included
            g_inf = None
            if ref is not None:
                hit = ref[(ref.object == name) & (ref.grasp == 0) & ref.reliable.fillna(False).astype(bool)]
                g_inf = float(hit.g_extrapolated.iloc[0]) if len(hit) else None
            rows.append(dict(object=name, tets=e.n_tets, level_seconds=[round(s, 2) for s in e.seconds], seconds=round(seconds, 2),
                             g_n_per_pa=e.force_n / 1e5, finer_over_g_inf=e.forces_n[1] / 1e5 / g_inf if g_inf else None,
                             over_g_inf=e.force_n / 1e5 / g_inf if g_inf else None))
    errors = [abs(row["over_g_inf"] - 1) for row in rows if row["over_g_inf"] is not None]
    print(json.dumps(dict(benchmark="extrapolated_squeeze", size_near_m=args.size_near, order=e.order,
                          machine=f"{platform.machine()}, {mp.cpu_count()} cores", cases=rows,
                          seconds_median=statistics.median(row["seconds"] for row in rows), max_abs_error=max(errors) if errors else None)))


if __name__ == "__main__":
    main()
