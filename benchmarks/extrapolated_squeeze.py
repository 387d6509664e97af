"""Benchmark: the two-level extrapolated squeeze (``references.extrapolated_squeeze``, ``python -m ymlab squeeze
--refine 0.002 --extrapolate``), 3 mm, on one core, meshing both outline-following levels included: seconds per
grasp, split into gmsh's meshing and the rest (the FEM squeeze), and the force per pascal against notebook 20's
reference (``g_reference`` of ``figures/20_five_levels.csv``: the five-level Richardson value, 1 to 0.5 mm, where
reliable, else the fixed order on the 0.71 + 0.5 mm pair). ``--cases first`` (default): the first grasp per thesis
object that notebook 20 refines (thesis sampler, seed 1); ``--cases notebook20``: all 22 of its grasps (3 per thesis
object and the first grasp of the family's first 10 members, broad sampler). Prints one JSON line. The convergence
target: within 2 % of the converged value at ≤ 1 s median per grasp.
Usage: python benchmarks/extrapolated_squeeze.py [--size-near 2e-3] [--cases first|notebook20] [--n-steps 20]
                                                 [--objects banana lemon orange rectangle]
"""
import argparse
import json
import multiprocessing as mp
import platform
import statistics
import time

from _load import notebook20_cases, notebook20_reference


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size-near", type=float, default=2e-3, help="the coarser level's element size (m) near the contacts")
    ap.add_argument("--objects", nargs="+", default=["banana", "lemon", "orange", "rectangle"], help="thesis objects")
    ap.add_argument("--cases", choices=["first", "notebook20"], default="first")
    ap.add_argument("--n-steps", type=int, default=None, help="load steps per squeeze (default: extrapolated_squeeze's)")
    args = ap.parse_args()
    if not 5e-4 <= args.size_near <= 1e-2:
        ap.error(f"--size-near must be in [5e-4, 1e-2] m, got {args.size_near}")
    if args.n_steps is not None and args.n_steps < 1:
        ap.error(f"--n-steps must be at least 1, got {args.n_steps}")

    from ymlab.fem import Material
    from ymlab.grasps import sample_grasps
    from ymlab.objects import make_object
    from ymlab.references import extrapolated_squeeze
    from ymlab.threads import blas_threads

    ref = notebook20_reference()
    steps = {} if args.n_steps is None else {"n_steps": args.n_steps}
    rows = []
    with blas_threads():
        for name, sampler, index in notebook20_cases(args.cases, args.objects):
            surface = make_object(name)
            grasp = sample_grasps(surface, name, sampler)[index]
            t = time.perf_counter()
            e = extrapolated_squeeze(surface, grasp, 0.003, Material(1e5, 0.3), size_near_m=args.size_near, friction=0.7, **steps)
            seconds = time.perf_counter() - t  # cutting the surface included
            g_ref = ref.get((name, index))
            rows.append(dict(object=name, grasp=index, tets=e.n_tets, level_seconds=[round(s, 2) for s in e.seconds], seconds=round(seconds, 2),
                             mesh_seconds=round(sum(e.mesh_seconds), 2), g_n_per_pa=e.force_n / 1e5,
                             finer_over_reference=e.forces_n[1] / 1e5 / g_ref if g_ref else None,
                             over_reference=e.force_n / 1e5 / g_ref if g_ref else None))
    errors = [abs(row["over_reference"] - 1) for row in rows if row["over_reference"] is not None]
    print(json.dumps(dict(benchmark="extrapolated_squeeze", cases=args.cases, size_near_m=args.size_near, order=e.order,
                          n_steps=args.n_steps, machine=f"{platform.machine()}, {mp.cpu_count()} cores", rows=rows,
                          seconds_median=statistics.median(row["seconds"] for row in rows), seconds_max=max(row["seconds"] for row in rows),
                          mesh_seconds_median=statistics.median(row["mesh_seconds"] for row in rows),
                          squeeze_seconds_median=statistics.median(row["seconds"] - row["mesh_seconds"] for row in rows),
                          scored=len(errors), within_2pct=sum(e <= 0.02 for e in errors),
                          median_abs_error=statistics.median(errors) if errors else None, max_abs_error=max(errors) if errors else None)))


if __name__ == "__main__":
    main()
