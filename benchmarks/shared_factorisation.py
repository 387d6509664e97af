"""Benchmark: one mesh per object, fine wherever a pad can land, so that one factorisation serves every grasp
(an idea for the convergence target's ≤ 1 s per grasp). gmsh meshes each object once at ``--size-near`` (m) within the pads'
half-diagonal of points spread evenly over its surface (two per pad-diagonal squared of area; trimesh's
``sample_surface_even``, seed 0), graded at 0.4 to three times that; node contact, no outline-following (the mesh
is made before any grasp is known). Then notebook 20's grasps of that object (``--cases``: ``thesis``, the
default, its 3 per thesis object; ``notebook20``, all 22, as in ``extrapolated_squeeze.py``) are squeezed by 3 mm,
friction 0.7, ν = 0.3, one after the other on one core: an object's first squeeze factorises, its later ones
reuse the factor (``ymlab.fem``'s factorisation cache). Prints one JSON line: each mesh's size and meshing
seconds, each squeeze's seconds and g (N/Pa), and g against notebook 20's reference (``g_reference`` of
``figures/20_five_levels.csv``).
Usage: python benchmarks/shared_factorisation.py [--cases thesis|first|notebook20] [--size-near 1.41e-3]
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
    ap.add_argument("--objects", nargs="+", default=["banana", "lemon", "orange", "rectangle"], help="thesis objects")
    ap.add_argument("--cases", choices=["first", "thesis", "notebook20"], default="thesis")
    ap.add_argument("--size-near", type=float, default=1.41e-3, help="element size (m) wherever a pad can land")
    args = ap.parse_args()
    if not 5e-4 <= args.size_near <= 1e-2:
        ap.error(f"--size-near must be in [5e-4, 1e-2] m, got {args.size_near}")
    import trimesh

    from ymlab.fem import Material, squeeze
    from ymlab.gripper import PadGeometry
    from ymlab.grasps import sample_grasps
    from ymlab.meshes import gmsh_tetrahedralize
    from ymlab.objects import make_object
    from ymlab.references import points_size_field
    from ymlab.threads import blas_threads

    ref = notebook20_reference()
    pads = PadGeometry()
    near = pads.half_diagonal_m
    by_object = {}
    for name, sampler, index in notebook20_cases(args.cases, args.objects):
        by_object.setdefault(name, (sampler, []))[1].append(index)
    meshes, rows = [], []
    with blas_threads():
        for name, (sampler, indices) in by_object.items():
            surface = make_object(name)
            points, _ = trimesh.sample.sample_surface_even(surface, int(surface.area / near ** 2 * 2), seed=0)
            field = points_size_field(points, args.size_near, near_m=near, pads=pads)
            t = time.perf_counter()
            mesh = gmsh_tetrahedralize(surface, field).without_flat_tets()
            meshes.append(dict(object=name, points=len(points), n_tets=mesh.n_tets, n_nodes=len(mesh.nodes), mesh_seconds=round(time.perf_counter() - t, 2)))
            grasps = sample_grasps(surface, name, sampler)
            for k, index in enumerate(indices):
                t = time.perf_counter()
                r = squeeze(mesh, squeeze_m=0.003, material=Material(1e5, 0.3), pads=pads, friction=0.7, **grasps[index].squeeze_args())
                g = r.force_n / 1e5
                g_ref = ref.get((name, index))
                rows.append(dict(object=name, grasp=index, factorised=k == 0, seconds=round(time.perf_counter() - t, 2), g_n_per_pa=g,
                                 over_reference=g / g_ref if g_ref else None))
    errors = [abs(row["over_reference"] - 1) for row in rows if row["over_reference"] is not None]
    shared = [row["seconds"] for row in rows if not row["factorised"]]
    print(json.dumps(dict(benchmark="shared_factorisation", size_near_m=args.size_near, machine=f"{platform.machine()}, {mp.cpu_count()} cores",
                          meshes=meshes, rows=rows, seconds_median_factorising=statistics.median(row["seconds"] for row in rows if row["factorised"]),
                          seconds_median_shared=statistics.median(shared) if shared else None, scored=len(errors),
                          within_2pct=sum(e <= 0.02 for e in errors), median_abs_error=statistics.median(errors) if errors else None,
                          max_abs_error=max(errors) if errors else None)))


if __name__ == "__main__":
    main()
