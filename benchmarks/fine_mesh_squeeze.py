"""Benchmark: the dataset's 3 mm squeeze of one grasp per thesis object on a fine graded mesh (the references of
notebooks 02, 17 and 20): seconds and peak memory of each squeeze, each in a fresh process.

The mesh is gmsh's, graded to ``--size-near`` (m) within 11 mm of the grasp's contacts and 3 x that far away
(``references.graded_mesh``); the grasp is the first of the thesis sampler with seed 1 (notebook 02's first
reference grasp). Meshing is not timed, but the peak memory is the process's, meshing included. Prints one JSON
line. No target is set by an issue: the FEM keeps the flexibility only between the DOFs in contact
(``fem._Flexibility``), so its memory is about the contact DOFs squared plus the mesh times one block of
right-hand sides, not the mesh times the contact DOFs.
Usage: python benchmarks/fine_mesh_squeeze.py [--size-near 1e-3] [--objects banana lemon orange rectangle]
"""
import argparse
import json
import multiprocessing as mp
import platform
from concurrent.futures import ProcessPoolExecutor


def _one(name: str, size_near_m: float) -> dict:
    import resource
    import time

    from ymlab.fem import Material, squeeze
    from ymlab.grasps import GraspSamplerConfig, sample_grasps
    from ymlab.objects import make_object
    from ymlab.references import graded_mesh

    surface = make_object(name)
    grasp = sample_grasps(surface, name, GraspSamplerConfig(n_grasps=1, seed=1))[0]
    mesh = graded_mesh(surface, grasp, size_near_m, near_m=11e-3)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t = time.perf_counter()
    r = squeeze(mesh, squeeze_m=0.003, material=Material(1e5, 0.3), friction=0.7, **grasp.squeeze_args())
    seconds = time.perf_counter() - t
    return dict(object=name, tets=mesh.n_tets, nodes=mesh.n_nodes, g_n_per_pa=r.force_n / 1e5, seconds=round(seconds, 2),
                peak_rss_mb=round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1), rss_before_squeeze_mb=round(before / 1024, 1))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size-near", type=float, default=1e-3, help="element size (m) within 11 mm of the contacts")
    ap.add_argument("--objects", nargs="+", default=["banana", "lemon", "orange", "rectangle"])
    args = ap.parse_args()
    if not 2e-4 <= args.size_near <= 1e-2:
        ap.error(f"--size-near must be in [2e-4, 1e-2] m, got {args.size_near}")
    rows = []
    for name in args.objects:  # one fresh process per squeeze, so each peak is its own
        with ProcessPoolExecutor(1, mp_context=mp.get_context("spawn")) as ex:
            rows.append(ex.submit(_one, name, args.size_near).result())
    print(json.dumps(dict(benchmark="fine_mesh_squeeze", size_near_m=args.size_near, machine=f"{platform.machine()}, {mp.cpu_count()} cores",
                          cases=rows, seconds_max=max(r["seconds"] for r in rows), peak_rss_mb_max=max(r["peak_rss_mb"] for r in rows))))


if __name__ == "__main__":
    main()
