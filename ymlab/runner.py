"""Run the numbered notebooks in order with papermill, writing executed copies to a run folder.

The main narrative is ``notebooks/`` (Part I the thesis, Part II beyond it); the studies behind Part II are
``studies/<topic>/``, each notebook numbered in one sequence with the narrative's and run in its own folder.

Each notebook has a cell tagged ``parameters`` with full-scale defaults; :data:`QUICK_PARAMETERS` holds the
small values that the tests and ``QUICK=1`` use. Every notebook writes what it measured to
``<figures_dir>/<notebook stem>.json``, which is what the tests assert on.
"""
from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = ROOT / "notebooks"
STUDIES = ROOT / "studies"

#: Small parameters per notebook (by file stem) for a run of a few minutes.
QUICK_PARAMETERS: dict[str, dict] = {
    "01_linear_elasticity": {"BLOCK_DIVISIONS": 3, "E_VALUES_PA": [2e4, 1e5, 5e5], "NH_STRAINS": [0.05, 0.15]},
    "02_objects_and_meshes": {"EDGE_LENGTHS_R": [0.2, 0.14, 0.1], "CONVERGENCE_OBJECTS": ["lemon"], "CONVERGENCE_GRASPS": 2,
                              "HERTZ_LEVELS": 3, "REFERENCE_OBJECTS": ["lemon"], "REFERENCE_GRASPS": 1, "REFERENCE_SIZE_NEAR_M": 4e-3,
                              "REFERENCE_SIZE_FAR_M": 8e-3, "REFERENCE_SPREAD_GRASPS": 2},
    "03_grasp_sampling": {"N_GRASPS": 6},
    "05_dataset": {"SAMPLES_PER_OBJECT": 4, "GRASPS_PER_OBJECT": 2, "IMAGE_SIZE": 96, "WORKERS": 1},
    "06_training": {"EPOCHS": 2, "IMAGE_SIZE": 32},
    "08_beyond": {  # EPOCHS and IMAGE_SIZE as in 06, whose run 08 reuses
        "EPOCHS": 2, "IMAGE_SIZE": 32, "LOO_EPOCHS": 1, "FAMILY_PER_KIND": 2, "FAMILY_HELDOUT_PER_KIND": 1, "FAMILY_GRASPS": 1,
        "FAMILY_SAMPLES_PER_OBJECT": 3, "NU_GRASPS": 1, "NU_SAMPLES_PER_OBJECT": 3, "NU_GRID_POINTS": 3, "FORCE_NOISE_N": [0.02, 1.0],
        "DEPTH_NOISE_M": [0.0, 5e-4], "WORKERS": 1,
    },
    "09_generalisation": {"EPOCHS": 2, "IMAGE_SIZE": 32, "SEEDS": [0, 1], "N_BOOT": 200, "VARIETY_GRASPS_PER_OBJECT": 6,
                          "VARIETY_SAMPLES_PER_OBJECT": 12, "VARIETY_VAL_FRACTION": 0.2, "SCALING_GRASPS": [1, 3], "SCALING_SEEDS": [0],
                          "SCALING_MAX_EPOCHS": 3, "OBJECT_HOLDOUTS": ["lemon"],
                          "OBJECT_SEEDS": [0], "OBJECT_EPOCHS": 1, "AUGMENT_DEPTH_NOISE_M": [5e-4], "AUGMENT_SEEDS": [0],
                          "HEAD_ABLATION_SEEDS": [0], "WORKERS": 1},
    "10_sensors": {"EPOCHS": 2, "IMAGE_SIZE": 32},  # as in 09, whose seed-0 runs 10 reuses
    "11_shape_family": {"EPOCHS": 2, "IMAGE_SIZE": 32, "CAMERA_PX": 96, "FAMILY_SHAPES": 14, "FAMILY_GRASPS": 2, "FAMILY_SAMPLES": 4,
                        "VAL_FRACTION": 0.15, "SEEDS": [0], "N_BOOT": 200, "SCALING_SHAPES": [3], "SCALING_SEEDS": [0],
                        "SCALING_MAX_EPOCHS": 3, "THESIS_GRASPS": 2, "THESIS_SAMPLES": 2, "WORKERS": 1},
    "12_model_selection": {"EPOCHS": 2, "IMAGE_SIZE": 32, "CAMERA_PX": 96, "FAMILY_SHAPES": 14, "FAMILY_GRASPS": 2, "FAMILY_SAMPLES": 4,
                           "VAL_FRACTION": 0.15, "SEEDS": [0, 1], "THESIS_GRASPS": 2, "THESIS_SAMPLES": 2, "WORKERS": 1},  # 11's datasets
    "13_drives_and_camera": {"EPOCHS": 2, "IMAGE_SIZE": 32, "CAMERA_PX": 96, "GRASPS_PER_OBJECT": 5, "SAMPLES_PER_OBJECT": 15, "SEEDS": [0],
                             "VAL_FRACTION": 0.2, "WORKERS": 1},
    "14_independent_reference": {"EPOCHS": 2, "IMAGE_SIZE": 32, "CAMERA_PX": 96, "GRASPS_PER_OBJECT": 5, "SAMPLES_PER_OBJECT": 15,
                                 "SEEDS": [0], "VAL_FRACTION": 0.2, "CONTACT_SIZE_M": 0.004, "NU_GRID_POINTS": 2, "NEOHOOKEAN_OBJECTS": ["lemon"],
                                 "WORKERS": 1},  # 13's datasets and runs
    "15_new_grasps": {"EPOCHS": 2, "IMAGE_SIZE": 32, "CAMERA_PX": 96, "GRASPS_PER_OBJECT": 5, "SAMPLES_PER_OBJECT": 15, "SEEDS": [0],
                      "VAL_FRACTION": 0.2, "CONTACT_SIZE_M": 0.004, "NU_GRID_POINTS": 2, "WORKERS": 1},  # 13's and 14's datasets
    "16_ensembles": {"EPOCHS": 2, "IMAGE_SIZE": 32, "CAMERA_PX": 96, "SPLIT_SEEDS": [0], "SEED_OFFSETS": [0, 100], "GRASPS_PER_OBJECT": 5,
                     "SAMPLES_PER_OBJECT": 15, "GRASP_VAL_FRACTION": 0.2, "CONTACT_SIZE_M": 0.004, "NU_GRID_POINTS": 2, "FAMILY_SHAPES": 14,
                     "FAMILY_GRASPS": 2, "FAMILY_SAMPLES": 4, "SHAPE_VAL_FRACTION": 0.15, "THESIS_GRASPS": 2, "THESIS_SAMPLES": 2,
                     "WORKERS": 1},  # 12's, 13's, 14's and 15's datasets and runs
    "18_what_limits_new_grasps": {"EPOCHS": 2, "IMAGE_SIZE": 32, "CAMERA_PX": 96, "GRASPS_PER_OBJECT": 5, "SAMPLES_PER_OBJECT": 15, "SEEDS": [0],
                                  "VAL_FRACTION": 0.2, "CONTACT_SIZE_M": 0.004, "NU_GRID_POINTS": 2, "WORKERS": 1},  # 13's, 14's and 15's datasets and runs
    "23_cross_validated_grasps": {"EPOCHS": 2, "IMAGE_SIZE": 32, "CAMERA_PX": 96, "GRASPS_PER_OBJECT": 5, "SAMPLES_PER_OBJECT": 15, "FOLDS": 3,
                                  "CONTACT_SIZE_M": 0.004, "NU_GRID_POINTS": 2, "N_BOOT": 200, "WORKERS": 1,  # 18's datasets
                                  "REPLICATION_PREFIX": "dataset_23_four_", "REPLICATION_GRASPS": 3, "REPLICATION_SAMPLES": 6},
    "24_grasp_from_depth": {"CAMERA_PX": 96, "GRASPS_PER_OBJECT": 2, "SAMPLES_PER_OBJECT": 2, "REFERENCE_GRASPS": {"rectangle": 1}, "POSE_SEEDS": [0, 1], "HALF_TURN_GRASPS": 1,
                            "WORKERS": 1},
    "25_second_look": {"CAMERA_PX": 96, "GRASPS_PER_OBJECT": 2, "SAMPLES_PER_OBJECT": 2, "DEV_GRASPS_PER_OBJECT": 1, "DEV_SAMPLES_PER_OBJECT": 1,
                       "REFERENCE_GRASPS": {"rectangle": 1}, "POSE_SEEDS": [0, 1], "ATTEMPTS": 2, "THRESHOLDS_UM": [100, 1000], "WORKERS": 1},  # 24's datasets
    "26_blind_test": {"CAMERA_PX": 96, "GRASPS_PER_OBJECT": 2, "SAMPLES_PER_OBJECT": 2, "BLIND_SEEDS": [11, 13],
                      "REFERENCE_GRASPS": {"lemon": 1, "rectangle": 1}, "POSE_SEEDS": [0, 1], "ATTEMPTS": 2, "N_BOOT": 200, "WORKERS": 1},
    "19_tactile_new_shapes": {"EPOCHS": 2, "IMAGE_SIZE": 32, "CAMERA_PX": 96, "FAMILY_SHAPES": 14, "FAMILY_GRASPS": 2, "FAMILY_SAMPLES": 4,
                              "VAL_FRACTION": 0.15, "SEEDS": [0, 1], "THESIS_GRASPS": 2, "THESIS_SAMPLES": 2, "WORKERS": 1},  # 11's datasets, 12's runs
    "17_family_meshes": {"CAMERA_PX": 96, "FAMILY_SHAPES": 14, "FAMILY_GRASPS": 2, "FAMILY_SAMPLES": 4, "MEMBERS_PER_KIND": 1, "LEVELS": 3,
                         "SIZE_NEAR_M": 4e-3, "SIZE_FAR_M": 8e-3, "WORKERS": 1},  # 11's family dataset
    "20_four_levels": {"THESIS_OBJECTS": ["lemon"], "THESIS_GRASPS": 1, "FAMILY_MEMBERS": 1, "LEVELS": 4, "SIZE_NEAR_M": 5e-3,
                       "SIZE_FAR_M": 10e-3, "WORKERS": 1, "COARSE_LEVELS": 1},
    "21_quadratic_elements": {"THESIS_OBJECTS": ["lemon"], "THESIS_GRASPS": 1, "FAMILY_MEMBERS": 0, "HERTZ_LEVELS": 1, "WORKERS": 1},
    "22_tactile_mirror": {"EPOCHS": 2, "IMAGE_SIZE": 32, "CAMERA_PX": 96, "FAMILY_SHAPES": 14, "FAMILY_GRASPS": 2, "FAMILY_SAMPLES": 4,
                          "VAL_FRACTION": 0.15, "SEEDS": [0, 1], "THESIS_GRASPS": 2, "THESIS_SAMPLES": 2, "WORKERS": 1},  # 19's datasets and runs
}


def _ipc_kernel_manager(folder: Path):
    """A Jupyter kernel manager class that talks to the kernel over local IPC sockets in ``folder`` instead of
    TCP on localhost: nothing listens on a port, and the kernel does not warn, once per notebook, that its TCP
    traffic is unencrypted."""
    from jupyter_client.manager import KernelManager

    class IPCKernelManager(KernelManager):
        def __init__(self, **kwargs):
            kwargs.setdefault("transport", "ipc")
            kwargs.setdefault("ip", str(folder / "kernel"))
            super().__init__(**kwargs)

    return IPCKernelManager


def _parameters_source(path: Path) -> str:
    """The source of a notebook's cell tagged ``parameters``."""
    cells = json.loads(path.read_text())["cells"]
    return "".join("".join(c["source"]) for c in cells if "parameters" in c.get("metadata", {}).get("tags", []))


def notebook_paths() -> list[Path]:
    """The numbered notebooks, the narrative's and the studies', in order of their numbers."""
    found = [*NOTEBOOKS.glob("[0-9][0-9]_*.ipynb"), *STUDIES.glob("*/[0-9][0-9]_*.ipynb")]
    stems = [p.stem for p in found]
    if len(set(stems)) != len(stems):
        raise RuntimeError(f"two notebooks share a name: {sorted(s for s in stems if stems.count(s) > 1)}")
    return sorted(found, key=lambda p: p.stem)


#: The notebooks by part, by number: Part I the thesis chapter by chapter (``make reproduce``), Part II beyond it
#: (``make beyond``), and the studies behind Part II (``make studies``), which read the data Parts I and II make.
PARTS: dict[str, tuple[str, ...]] = {
    "thesis": tuple(f"{k:02d}" for k in range(1, 8)),
    "beyond": ("08", "27"),
    "studies": tuple(f"{k:02d}" for k in range(9, 27)),  # 27, estimating E of a real object, is Part II's
}


def study_names() -> list[str]:
    """The studies: the folders of ``studies/`` (each has a README.md of findings and a LOG.md of its history)."""
    return sorted(p.name for p in STUDIES.iterdir() if p.is_dir() and (p / "README.md").exists())


def study_notebooks(name: str) -> list[str]:
    """The numbers of one study's notebooks, in order (none for a study run by a script: its README says how)."""
    if name not in study_names():
        raise ValueError(f"unknown study {name!r}; the studies are {', '.join(study_names())}")
    return sorted(p.stem[:2] for p in (STUDIES / name).glob("[0-9][0-9]_*.ipynb"))


def part_notebooks(part: str) -> list[str]:
    """The numbers of a part's notebooks (``"thesis"``, ``"beyond"``, ``"studies"``, or ``"all"``), in order."""
    if part == "all":
        return [p.stem[:2] for p in notebook_paths()]
    if part not in PARTS:
        raise ValueError(f"part must be one of {sorted(PARTS)} or 'all', got {part!r}")
    return list(PARTS[part])


def run_notebooks(
    out_dir: str | Path,
    quick: bool = False,
    figures_dir: str | Path | None = None,
    only: list[str] | None = None,
    extra_parameters: dict[str, dict] | None = None,
    record: tuple | None = None,
) -> dict[str, dict]:
    """Execute the notebooks in order; returns {stem: {"seconds": …, "results": <the notebook's JSON>}}.

    ``record``: (path, what) of a run record (:func:`write_run_record`), written after every notebook, and with the
    notebook that failed where one does, so that a run cut short keeps the times of what it finished.

    ``figures_dir`` is where the notebooks write figures and result files (default: ``figures/`` for a full
    run, ``<out_dir>/figures`` for a quick one, so that quick runs never overwrite the committed figures).
    """
    import papermill

    out_dir = Path(out_dir).resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    figures = Path(figures_dir).resolve() if figures_dir else (out_dir / "figures" if quick else ROOT / "figures")
    figures.mkdir(parents=True, exist_ok=True)
    # quick runs use their own data folder; they share the mesh and FEM caches (ymlab.store.CACHE_ROOT), which
    # hold only what can be recomputed
    data = out_dir / "data" if quick else ROOT / "data"
    summary = {}
    started = time.perf_counter()
    sockets = tempfile.TemporaryDirectory(prefix="ymlab-kernel-")
    for path in notebook_paths():
        if only and path.stem not in only and path.stem[:2] not in only:
            continue
        params = dict(QUICK_PARAMETERS.get(path.stem, {})) if quick else {}
        params.update((extra_parameters or {}).get(path.stem, {}))
        params["FIGURES_DIR"] = str(figures)
        if "DATA_DIR" in _parameters_source(path):
            params["DATA_DIR"] = str(data)
        t0 = time.perf_counter()
        try:
            papermill.execute_notebook(
                str(path), str(out_dir / path.name), parameters=params, cwd=str(path.parent), progress_bar=False, kernel_name="python3",
                kernel_manager_class=_ipc_kernel_manager(Path(sockets.name)),
            )
        except BaseException:
            if record:
                write_run_record(*record, summary, time.perf_counter() - started, failed=path.stem)
            raise
        seconds = time.perf_counter() - t0
        result_file = figures / f"{path.stem}.json"
        results = json.loads(result_file.read_text()) if result_file.exists() else {}
        summary[path.stem] = {"seconds": round(seconds, 1), "results": results}
        print(f"{path.name}: {seconds:.1f} s", flush=True)
        if record:
            write_run_record(*record, summary, time.perf_counter() - started)
    sockets.cleanup()
    summary_file = out_dir / "summary.json"
    previous = json.loads(summary_file.read_text()) if summary_file.exists() else {}
    summary_file.write_text(json.dumps({**previous, **summary}, indent=2))  # a partial rerun keeps the other entries
    return summary


def machine_description() -> str:
    """This machine in words: architecture, cores, memory, GPU (from ``nvidia-smi``, if there is one), OS, Python."""
    import os
    import platform
    import shutil
    import subprocess

    try:
        memory_gb = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    except (ValueError, OSError, AttributeError):
        memory_gb = float("nan")
    gpu = "no GPU"
    if shutil.which("nvidia-smi"):
        out = subprocess.run(["nvidia-smi", "--query-gpu=name", "--format=csv,noheader"], capture_output=True, text=True)
        gpu = out.stdout.strip().replace("\n", ", ") or gpu
    osname = platform.freedesktop_os_release().get("PRETTY_NAME", platform.system()) if hasattr(platform, "freedesktop_os_release") else platform.system()
    return f"{platform.machine()}, {os.cpu_count()} cores, {memory_gb:.0f} GB, {gpu}, {osname}, Python {platform.python_version()}"


def git_commit(root: str | Path = ROOT) -> str:
    """The checkout's commit (12 hex digits), with ``+changes`` where tracked files other than the run outputs in
    ``figures/`` differ from it; ``unknown`` outside git."""
    import subprocess

    try:
        head = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], cwd=root, capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", ".", ":(exclude)figures"], cwd=root,
                               capture_output=True, text=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("+changes" if dirty else "")


def write_run_record(path: str | Path, what: str, summary: dict[str, dict], wall_seconds: float, failed: str | None = None) -> Path:
    """Record a run of notebooks as the run saw it: what was run, the commit, the machine, the date, each finished
    notebook's seconds (wall) and the notebook that failed, if one did. Written by ``python -m ymlab notebooks``
    (after every notebook), never by hand."""
    import datetime

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    record = {"what": what, "commit": git_commit(), "machine": machine_description(),
              "finished_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
              "wall_seconds": round(wall_seconds, 1), "notebook_seconds": {k: v["seconds"] for k, v in summary.items()},
              "failed": failed}
    path.write_text(json.dumps(record, indent=2) + "\n")
    return path


def save_table(df, figures_dir: str | Path, name: str):
    """Write a table to ``<figures_dir>/<name>.csv`` and ``.md`` (a pipe table); returns it."""
    from .analysis import to_markdown

    figures_dir = Path(figures_dir)
    figures_dir.mkdir(parents=True, exist_ok=True)
    df.to_csv(figures_dir / f"{name}.csv", index=False)
    (figures_dir / f"{name}.md").write_text(to_markdown(df) + "\n")
    return df


def save_results(figures_dir: str | Path, name: str, results: dict) -> Path:
    """Write a notebook's measured values to ``<figures_dir>/<name>.json`` (what the tests read)."""
    import numpy as np

    def plain(x):
        if isinstance(x, dict):
            return {str(k): plain(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [plain(v) for v in x]
        if isinstance(x, np.ndarray):
            return plain(x.tolist())
        if isinstance(x, np.generic):
            return x.item()
        return x

    path = Path(figures_dir) / f"{name}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(plain(results), indent=2, sort_keys=True))
    return path
