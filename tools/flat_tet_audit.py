"""Which of the values made before flat tetrahedra were left out (``references.EXTRAPOLATION_VERSION`` 1) could have
carried one: the meshes of notebook 05's extrapolated labels (200 grasps, two outline-following levels) and of
notebook 20's four-level studies (22 grasps: the outline-following and the plain levels, and section 5's four
levels on the package's size field, 4 to 1.41 mm, whose 2 and 1.41 mm pair chose the order and whose 4 and 2.83 mm
notebook 21 also meshes), made again with today's code and counted by ``TetMesh.flat_tets``, meshing
only (``references.flat_tet_counts``; gmsh is deterministic). One row per (notebook, grasp, level) to
``figures/flat_tet_audit.csv``, each row written as it is made (a rerun skips the rows there), and one JSON line.
Usage: python tools/flat_tet_audit.py [--only 05 20] [--workers 1]
"""
import argparse
import json
import math
import multiprocessing as mp
import platform
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "figures" / "flat_tet_audit.csv"
PAD_FIELD = "package"  # grasp_size_field's: 3 x near far, the pads' half-diagonal, grade 0.4 (notebook 20 section 5, 21, 05)


def _fields():
    """Notebook 20's base field and the package's (grasp_size_field's) at 2 mm, with points to be re-centred."""
    from ymlab.gripper import PadGeometry
    from ymlab.meshes import SizeField

    pads = PadGeometry()
    return {"20": SizeField(6e-3, (), 2e-3, 11e-3, 0.4), PAD_FIELD: SizeField(6e-3, (), 2e-3, 0.5 * math.hypot(pads.length_m, pads.width_m), 0.4)}


def notebook05_grasps():
    """Notebook 05's 200 grasps (its parameters: 50 per object, seed 0), sampled as the dataset samples them, on
    its fTetWild meshes: [(object, grasp_id, grasp)]."""
    from ymlab.dataset import DatasetConfig, DatasetFolder, _prepare

    config = DatasetConfig(samples_per_object=2500, grasps_per_object=50, seed=0, force_labels="extrapolated")
    folder = Path(tempfile.mkdtemp(prefix="ymlab_audit05_"))
    _prepare(folder, config)  # dataset.json, the meshes and the grasps: what generate makes before any shard
    return [(spec, k, g) for spec in config.objects for k, g in enumerate(DatasetFolder(folder).grasps(spec))]


def notebook20_grasps():
    """Notebook 20's 22 grasps (3 per thesis object by the thesis sampler, seed 1; the first grasp of the family's
    first 10 members, broad sampler): [(object, index, grasp)]."""
    from ymlab.configs import SqueezeConfig
    from ymlab.dataset import family_dataset_config, max_grasp_width_m
    from ymlab.grasps import GraspSamplerConfig, sample_grasps
    from ymlab.objects import make_object

    thesis = GraspSamplerConfig(n_grasps=3, seed=1)
    family = GraspSamplerConfig(n_grasps=1, mu=0.3, seed=1, max_width_m=max_grasp_width_m(SqueezeConfig()))
    cases = [(n, thesis, k) for n in ("banana", "lemon", "orange", "rectangle") for k in range(3)]
    cases += [(n, family, 0) for n in family_dataset_config(10).objects]
    return [(n, k, sample_grasps(make_object(n), n, s)[k]) for n, s, k in cases]


def jobs(only):
    """(notebook, what, object, grasp index, grasp, field name, scales, conform): cheapest first."""
    r = math.sqrt(2)
    out = []
    if "05" in only:
        out += [("05", "labels", n, k, g, PAD_FIELD, (1.0, 1 / r), True) for n, k, g in notebook05_grasps()]
    if "20" in only:
        g20 = notebook20_grasps()
        out += [("20", "section 5 (and 21): coarse", n, k, g, PAD_FIELD, (r ** 2, r), True) for n, k, g in g20]
        out += [("20", "section 5: the package's pair", n, k, g, PAD_FIELD, (1.0, 1 / r), True) for n, k, g in g20]  # the order's
        out += [("20", "outline-following", n, k, g, "20", tuple(r ** -j for j in range(4)), True) for n, k, g in g20]
        out += [("20", "plain", n, k, g, "20", tuple(r ** -j for j in range(4)), False) for n, k, g in g20]
    return out


def run_job(job):
    from ymlab.objects import make_object
    from ymlab.references import flat_tet_counts
    from ymlab.threads import blas_threads

    notebook, what, name, k, grasp, field, scales, conform = job
    t = time.perf_counter()
    with blas_threads():
        rows = flat_tet_counts(make_object(name), grasp, _fields()[field], scales, conform=conform, crease_deg=None)  # the recipe the values were made with
    return [dict(notebook=notebook, what=what, object=name, grasp=k, field=field, conform=conform, **row,
                 seconds=round(time.perf_counter() - t, 2)) for row in rows]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="+", default=["05", "20"], choices=["05", "20"])
    ap.add_argument("--workers", type=int, default=1)
    args = ap.parse_args()
    if args.workers < 1:
        ap.error(f"--workers must be at least 1, got {args.workers}")
    import pandas as pd

    done = pd.read_csv(OUT, keep_default_na=False) if OUT.exists() else None
    seen = set() if done is None else set(zip(done.notebook.astype(str).str.zfill(2), done.what, done.object, done.grasp.astype(int)))
    todo = [j for j in jobs(args.only) if (j[0], j[1], j[2], j[3]) not in seen]
    t0 = time.perf_counter()
    header = not OUT.exists()
    with mp.get_context("spawn").Pool(args.workers) as pool:
        for n, rows in enumerate(pool.imap_unordered(run_job, todo), 1):
            pd.DataFrame(rows).to_csv(OUT, mode="a", header=header, index=False)
            header = False
            print(f"{n}/{len(todo)} {rows[0]['notebook']} {rows[0]['what']} {rows[0]['object']} {rows[0]['grasp']}: "
                  f"flat {[r['flat_tets'] for r in rows]} {rows[0]['seconds']} s", flush=True)
    table = pd.read_csv(OUT, keep_default_na=False)
    flat = pd.to_numeric(table.flat_tets, errors="coerce")
    print(json.dumps(dict(audit="flat_tets", machine=f"{platform.machine()}, {mp.cpu_count()} cores", meshes=len(table),
                          failed=int((table.error != "").sum()), with_flat=int((flat > 0).sum()),
                          levels_with_flat=table[flat > 0][["notebook", "what", "object", "grasp", "size_near_m", "flat_tets"]].to_dict("records"),
                          seconds=round(time.perf_counter() - t0, 1))))


if __name__ == "__main__":
    main()
