"""Dataset generation at the thesis's scale (§4.2.2, Table 4.1) and loading for training.

A dataset folder (its layout: :mod:`ymlab.store`, which alone reads and writes it) holds the configuration,
the meshes and grasps every worker uses, one HDF5 shard per (object, grasp) and an index of the samples.

Sample ``i``'s randomness (its E, its sensor noise) comes from ``numpy.random.default_rng([seed, i])``, so the
dataset is the same whatever the number of workers and however often it was interrupted. Each shard is written
to a temporary name and renamed when complete, so a killed run leaves no partial shard; rerunning resumes,
skipping the shards that exist. Work runs on local processes, or on a Dask cluster given a ``dask.distributed``
client or a scheduler address.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .configs import FORCE_LABELS, DatasetConfig, config_hash, family_dataset_config, max_grasp_width_m  # noqa: F401 - offered here too
from .objects import is_mesh_file, object_key
from .store import FORMAT, LOCK, SCALARS, SHARD_FORMAT, DatasetFolder, DiskFull, atomic_path, file_sha256, is_temporary
from .threads import die_with_parent


def sample_parameters(config: DatasetConfig, i: int) -> tuple[float, int, float]:
    """(E in Pa, noise seed, ν) of sample ``i``, from ``default_rng([seed, i])`` alone (ν drawn last, so that
    E and the noise do not depend on whether ν is drawn)."""
    rng = np.random.default_rng([config.seed, i])
    lo, hi = config.E_range_pa
    u = rng.random()
    E = lo + u * (hi - lo) if config.E_distribution == "uniform" else float(np.exp(np.log(lo) + u * (np.log(hi) - np.log(lo))))
    noise_seed = int(rng.integers(2**31))
    nu = config.nu if config.nu_range is None else float(config.nu_range[0] + rng.random() * (config.nu_range[1] - config.nu_range[0]))
    return float(E), noise_seed, nu


@dataclass(frozen=True)
class ShardTask:
    """The samples of one (object, grasp): global sample indices."""

    object_name: str
    grasp_id: int
    samples: tuple

    @property
    def name(self) -> str:
        return f"{self.object_name}_g{self.grasp_id:03d}"


def plan(config: DatasetConfig) -> list[ShardTask]:
    """Shards: sample j of an object uses grasp j mod grasps_per_object."""
    tasks = []
    for o, name in enumerate(config.object_names):
        first = o * config.samples_per_object
        for g in range(config.grasps_per_object):
            idx = tuple(range(first + g, first + config.samples_per_object, config.grasps_per_object))
            if idx:
                tasks.append(ShardTask(name, g, idx))
    return tasks


def content_hashes(store: DatasetFolder, object_name: str, mesh=None, grasps=None) -> dict:
    """SHA-256 (full 64 hex; shards made before kept its first 24, which :func:`_check_shard` still accepts) of the
    arrays of the dataset's mesh of an object and of each of its grasps:
    ``{"mesh_sha256": str, "grasp_sha256": [str per grasp]}``. A shard records its mesh's and its grasp's, so a
    shard made on another mesh or grasp (one remade after the folder's copy was removed with another mesher, seed or version) is refused rather than mixed in."""
    mesh = store.mesh(object_name) if mesh is None else mesh
    grasps = store.grasps(object_name) if grasps is None else grasps
    hm = hashlib.sha256()
    for a in (mesh.nodes, mesh.tets):
        hm.update(np.ascontiguousarray(a).tobytes())
    per_grasp = []
    for i in range(len(grasps)):
        hg = hashlib.sha256()
        for a in (grasps.center_m, grasps.quaternion_wxyz, grasps.p1_m, grasps.p2_m):
            hg.update(np.ascontiguousarray(a[i], float).tobytes())
        per_grasp.append(hg.hexdigest())
    return {"mesh_sha256": hm.hexdigest(), "grasp_sha256": per_grasp}


def _shard_hashes(hashes: dict, grasp_id: int) -> dict:
    """The content hashes a shard of grasp ``grasp_id`` records (see :func:`content_hashes`)."""
    return {"mesh_sha256": hashes["mesh_sha256"], "grasp_sha256": hashes["grasp_sha256"][grasp_id]}


# --------------------------------------------------------------------------------------------- workers
_WORKER: dict = {}


def _worker_state(folder: Path, config: DatasetConfig):
    """Per process: one simulator, and the dataset's meshes and grasps (loaded once)."""
    from .simulation import SimObject, SqueezeSimulator

    store = DatasetFolder(folder)
    files = [p for n in config.object_names for p in (store.mesh_path(n), store.grasps_path(n))]
    stamp = tuple((st.st_mtime_ns, st.st_size) for st in (p.stat() for p in files))  # a replaced file is reloaded
    key = (str(folder), config_hash(config), stamp)
    if _WORKER.get("key") != key:
        _WORKER.clear()
        _WORKER["sim"] = SqueezeSimulator(config.squeeze, render=True)
        _WORKER["objects"] = {n: SimObject(n, store.mesh(n)) for n in config.object_names}
        _WORKER["grasps"] = {n: store.grasps(n) for n in config.object_names}
        _WORKER["hashes"] = {n: content_hashes(store, n, _WORKER["objects"][n].mesh, _WORKER["grasps"][n]) for n in config.object_names}
        _WORKER["specs"] = dict(zip(config.object_names, config.objects))
        _WORKER["key"] = key  # last: a state that failed to load is made again by the next shard
    return _WORKER


def run_shard(folder: str, config_json: str, task: ShardTask) -> dict:
    """Simulate one shard's samples and write the shard atomically; returns a summary (picklable).

    BLAS runs on one thread here: its results can differ in the last bits with the thread count, and the
    dataset must not depend on where it was made (a local process, the main process, a Dask worker).
    """
    from .threads import blas_threads

    with blas_threads(1):  # always 1, whatever $YMLAB_BLAS_THREADS says: the data must not depend on it
        return _run_shard(folder, config_json, task)


def _run_shard(folder: str, config_json: str, task: ShardTask) -> dict:
    from .simulation import grasp_response, nu_response

    folder = Path(folder)
    config = DatasetConfig.from_json(config_json)
    t0 = time.perf_counter()
    state = _worker_state(folder, config)
    sim, obj = state["sim"], state["objects"][task.object_name]
    grasp = state["grasps"][task.object_name][task.grasp_id]
    if config.nu_range is None:
        response = grasp_response(obj, grasp, config.nu, config.squeeze, cache_dir=None)
        response_at = lambda nu: response  # noqa: E731
    else:
        response = nu_response(obj, grasp, config.nu_range, config.nu_grid_points, config.squeeze, cache_dir=None)
        response_at = response.at
    labels = {}
    if config.force_labels == "extrapolated":
        from .objects import load_surface

        surface = load_surface(state["specs"][task.object_name], config.object_scale)
        response, labels = extrapolated_labels(surface, grasp, response, config)
        response_at = lambda nu: response  # noqa: E731
    rows = {k: [] for k in SCALARS}
    pads, depth0, depth1, traces = [], [], [], []
    res = config.depth_resolution_m
    for i in task.samples:
        E, noise_seed, nu = sample_parameters(config, i)
        r = sim.run(obj, grasp, E, nu, response=response_at(nu), seed=noise_seed)
        for k, v in (("sample", i), ("E_pa", E), ("nu", nu), ("force_n", r.force_n), ("static_force_n", r.static_force_n),
                     ("distance_initial_m", r.distance_initial_m), ("distance_final_m", r.distance_final_m), ("squeeze_final_m", r.squeeze_final_m)):
            rows[k].append(v)
        pads.append(r.force_per_pad_n)
        depth0.append(np.clip(np.round(r.depth_initial_m / res), 0, 65535).astype(np.uint16))
        depth1.append(np.clip(np.round(r.depth_final_m / res), 0, 65535).astype(np.uint16))
        if config.store_traces:
            traces.append(np.stack([r.force_raw_n[:, 0], r.force_raw_n[:, 1], r.distance_trace_m], axis=1))
    attrs = {"config_hash": config_hash(config), "object": task.object_name, "grasp_id": task.grasp_id, "depth_resolution_m": res,
             **_shard_hashes(state["hashes"][task.object_name], task.grasp_id), **labels}
    path = DatasetFolder(folder).write_shard(task.name, attrs, rows, pads, np.stack(depth0), np.stack(depth1), traces or None)
    return {"shard": task.name, "samples": len(task.samples), "seconds": time.perf_counter() - t0, "precompute_s": response.seconds,
            "sha256": file_sha256(path)}


def extrapolated_labels(surface, grasp, response, config: DatasetConfig):
    """``response`` (the FEM's on the dataset's mesh at E = 1 Pa) with its force curve scaled by c = g∞ / g_mesh,
    where g_mesh (N/Pa) is its mean pad force at the squeeze ``config.squeeze.squeeze_m`` and g∞ the two-mesh
    extrapolation of :func:`ymlab.references.extrapolated_squeeze` on ``surface`` at the dataset's ν, friction and
    pads; so that F = E·g∞ at the squeeze. The displacements (and so the depth images) stay the mesh's. Returns the
    scaled response and the shard attributes that record it (g_mesh_n_per_pa, g_label_n_per_pa, label_over_mesh,
    the two meshes' sizes, forces, tets and flat tetrahedra left out, and the conditions outside the order's calibration)."""
    from .fem import Material
    from .references import extrapolated_squeeze, extrapolation_calibrated, extrapolation_version

    sq = config.squeeze
    ext = extrapolated_squeeze(surface, grasp, sq.squeeze_m, Material(1.0, config.nu), pads=sq.gripper.pad, friction=sq.friction)
    g_mesh = float(response.force_n(1.0, sq.squeeze_m).mean())
    if not (np.isfinite(ext.force_n) and ext.force_n > 0 and g_mesh > 0):
        raise ValueError(f"{grasp.label}: no positive force to label with (mesh {g_mesh:.4g} N/Pa, extrapolated {ext.force_n:.4g} N/Pa)")
    factor = ext.force_n / g_mesh
    scaled = dataclasses.replace(response, force_per_pa=response.force_per_pa * factor, seconds=response.seconds + sum(ext.seconds))
    off = extrapolation_calibrated(squeeze_m=sq.squeeze_m, nu=config.nu, friction=sq.friction)
    attrs = {"force_labels": "extrapolated", "g_mesh_n_per_pa": g_mesh, "g_label_n_per_pa": float(ext.force_n), "label_over_mesh": factor,
             "label_sizes_m": np.asarray(ext.sizes_m, float), "label_forces_n_per_pa": np.asarray(ext.forces_n, float),
             "label_n_tets": np.asarray(ext.n_tets, np.int64), "label_flat_tets": np.asarray(ext.flat_tets, np.int64), "label_order": float(ext.order),
             "label_uncalibrated": ",".join(off), "label_version": extrapolation_version(surface)}
    return scaled, attrs


def label_versions(config: DatasetConfig, objects=None) -> dict:
    """{object: the extrapolation version (:func:`ymlab.references.extrapolation_version`) its labels are made with
    now}, for ``objects`` (default: all) of a dataset with ``force_labels="extrapolated"``; {} otherwise. Reads each
    object's surface (a user's mesh file must still be where the configuration says). A shard records its own
    (:func:`shard_label_version`), so that resuming a dataset after the reference's meshes changed is refused rather
    than mixing labels made both ways."""
    if config.force_labels != "extrapolated":
        return {}
    from .objects import load_surface
    from .references import extrapolation_version

    specs = dict(zip(config.object_names, config.objects))
    versions = {}
    for name in config.object_names if objects is None else objects:
        try:
            surface = load_surface(specs[name], config.object_scale)
        except (OSError, ValueError) as exc:
            raise ValueError(f"{name}: its surface ({specs[name]}) is needed to label its missing shards and to check the "
                             f"labels of those made: {exc}") from exc
        versions[name] = extrapolation_version(surface)
    return versions


def shard_label_version(attrs) -> int | None:
    """The extrapolation version a shard's extrapolated labels were made with: its ``label_version``; a shard made
    before that was recorded is version 2 where it records the flat tetrahedra left out (``label_flat_tets``, counted
    since version 2), else 1. None for a shard with the mesh's labels."""
    if attrs.get("force_labels") != "extrapolated":
        return None
    if "label_version" in attrs:
        return int(attrs["label_version"])
    return 2 if "label_flat_tets" in attrs else 1


# --------------------------------------------------------------------------------------------- driver

def _check_shard(path: Path, config: DatasetConfig, task: ShardTask, hashes: dict | None = None) -> int | None:
    """Raise ValueError naming ``path`` unless it is a complete shard of this dataset for ``task`` (made on the
    folder's mesh and grasps, when ``hashes`` of :func:`content_hashes` are given and the shard records them);
    returns its labels' extrapolation version (:func:`shard_label_version`)."""
    try:
        with DatasetFolder(path.parent.parent).open_shard(path.name) as f:
            ok = f.attrs.get("format") == SHARD_FORMAT and bool(f.attrs.get("complete", False))
            if not ok:
                raise ValueError(f"{path}: not a complete ymlab shard")
            if f.attrs.get("config_hash") != config_hash(config):
                raise ValueError(f"{path}: shard of a dataset made with another configuration")
            for key, value in (_shard_hashes(hashes, task.grasp_id) if hashes else {}).items():
                stored = str(f.attrs[key]) if key in f.attrs else None
                if stored is not None and stored != value and not (len(stored) == 24 and value.startswith(stored)):
                    what, where = ("mesh", "meshes") if key == "mesh_sha256" else (f"grasp {task.grasp_id}", "grasps")
                    raise ValueError(f"{path}: made on another {what} of {task.object_name} than the folder's "
                                     f"{where}/ copy (was it removed and remade?); the dataset cannot mix them")
            samples = f["sample"][()]
            if tuple(samples) != task.samples:
                raise ValueError(f"{path}: holds samples {samples[:3]}… but this dataset expects {task.samples[:3]}…")
            for k in ("depth_initial", "depth_final"):
                if f[k].shape[0] != len(samples):
                    raise ValueError(f"{path}: dataset {k!r} has {f[k].shape[0]} images for {len(samples)} samples")
            return shard_label_version(f.attrs)
    except OSError as exc:
        raise ValueError(f"{path}: corrupt or truncated shard ({exc}); move it away to regenerate it") from exc


def config_differences(made, asked, limit: int = 4) -> str:
    """The fields (dotted through nested dataclasses) in which two configurations differ, with both values:
    ``"samples_per_object 12 there, 24 here; squeeze.squeeze_m 0.003 there, 0.005 here"``."""
    def flat(x, prefix=""):
        out = {}
        for k, v in (dataclasses.asdict(x) if dataclasses.is_dataclass(x) else x).items():
            if isinstance(v, dict):
                out.update(flat(v, f"{prefix}{k}."))
            else:
                out[f"{prefix}{k}"] = v
        return out

    a, b = flat(made), flat(asked)
    diff = [f"{k} {a.get(k)!r} there, {b.get(k)!r} here" for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
    return "; ".join(diff[:limit]) + (f"; and {len(diff) - limit} more" if len(diff) > limit else "") if diff else "no field differs"


def _prepare(folder: Path, config: DatasetConfig, workers: int = 1) -> None:
    """Write dataset.json, the meshes and the grasps (or check the ones already there), on ``workers`` processes."""
    folder.mkdir(parents=True, exist_ok=True)
    store = DatasetFolder(folder)
    meta = store.meta_path
    if meta.exists():
        existing = store.meta()
        if existing.get("format") != FORMAT:
            raise ValueError(f"{meta}: not a ymlab dataset (format {existing.get('format')!r})")
        made = DatasetConfig.from_json(json.dumps(existing["config"]))
        if made != config:
            raise ValueError(f"{folder}: holds a dataset made with another configuration ({config_differences(made, config)}); "
                             "choose another folder")
    else:
        for p in folder.iterdir():
            if p.name == LOCK:
                continue
            raise ValueError(f"{folder}: not empty and not a ymlab dataset (found {p.name})")
        from .objects import load_surface

        from .grasps import check_fits_gripper

        for spec in config.objects:  # a missing, broken or too wide mesh file is refused before anything is written
            if is_mesh_file(spec):
                check_fits_gripper(load_surface(spec, config.object_scale), max_grasp_width_m(config.squeeze), spec)
        store.write_meta(config)
    for sub in ("meshes", "grasps", "shards"):
        (folder / sub).mkdir(exist_ok=True)
    args = [(str(folder), config.to_json(), o, spec) for o, spec in enumerate(config.objects)]
    if workers > 1 and len(args) > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"), initializer=die_with_parent, initargs=(os.getpid(),)) as ex:
            list(ex.map(_prepare_object, *zip(*args)))
    else:
        for a in args:
            _prepare_object(*a)


def _prepare_object(folder: str, config_json: str, o: int, spec: str) -> None:
    """The mesh and the grasps of object ``o`` of the dataset (a built-in name or a mesh file ``spec``), made, or
    checked when they exist. A mesh file is read only here: the folder keeps its own mesh."""
    from .grasps import GraspSamplerConfig, sample_grasps, save_grasps
    from .meshes import mesh_for
    from .objects import load_surface

    store, config = DatasetFolder(folder), DatasetConfig.from_json(config_json)
    name = object_key(spec)
    mpath, gpath = store.mesh_path(name), store.grasps_path(name)
    sampler = GraspSamplerConfig(n_grasps=config.grasps_per_object, mu=config.grasp_mu, seed=config.seed * 1000 + o,
                                 max_width_m=max_grasp_width_m(config.squeeze))
    sample = lambda mesh: save_grasps(sample_grasps(load_surface(spec, config.object_scale), name, sampler, config.squeeze.gripper,  # noqa: E731
                                                    tet_mesh=mesh), gpath)
    if config.contact_size_m is None:  # the mesher's mesh, written first; the grasps sampled on the mesh written
        if not mpath.exists():
            with atomic_path(mpath) as tmp:
                mesh_for(spec, config.object_scale, mesher=config.mesher).save(tmp)
        if not gpath.exists():
            sample(store.mesh(name))
    else:  # the grasps sampled on the mesher's mesh (as without contact_size_m), then the mesh graded around them
        if not gpath.exists():
            if mpath.exists():
                raise ValueError(f"{mpath}: a mesh graded around grasps that {gpath} no longer holds; remove the mesh too, "
                                 "and both are made again")
            sample(mesh_for(spec, config.object_scale, mesher=config.mesher))
        if not mpath.exists():
            from .references import graded_mesh

            mesh = graded_mesh(load_surface(spec, config.object_scale), store.grasps(name), config.contact_size_m, pads=config.squeeze.gripper.pad)
            with atomic_path(mpath) as tmp:
                mesh.save(tmp)
    if len(store.grasps(name)) != config.grasps_per_object:
        raise ValueError(f"{gpath}: holds a different number of grasps than the configuration asks for")


def _pending(folder: Path, config: DatasetConfig, tasks: list[ShardTask]) -> list[ShardTask]:
    """The tasks whose shard is missing; every shard present is checked (structure, configuration, mesh and
    grasps, checksum) and a valid one without a recorded checksum gets one. Where an object of an extrapolated-label
    dataset has shards both made and missing, those made must carry the labels' version of today (else ValueError:
    the new ones would be labelled otherwise)."""
    store = DatasetFolder(folder)
    shards = folder / "shards"
    hashes = {n: content_hashes(store, n) for n in config.object_names}
    recorded = store.recorded_checksums()
    expected = {t.name + ".h5": t for t in tasks}
    for p in sorted(shards.iterdir()):
        if is_temporary(p):
            p.unlink()  # a temporary file of an interrupted run
            continue
        if p.name not in expected:
            raise ValueError(f"{p}: a file that does not belong to this dataset")
    todo, made = [], {}  # made: object -> {label version: [shard names]}
    for name, task in expected.items():
        path = shards / name
        if path.exists():
            version = _check_shard(path, config, task, hashes[task.object_name])
            made.setdefault(task.object_name, {}).setdefault(version, []).append(name)
            if not store.check_checksum(name, recorded):  # written by a worker whose parent died before recording it,
                store.check_shard_arrays(name)  # or its checksum removed: its own digest first, so damage is not recorded
                store.record_checksum(name)
        else:
            todo.append(task)
    mixed = sorted({t.object_name for t in todo} & set(made))  # only there would new labels sit beside old ones
    for obj, current in label_versions(config, mixed).items():
        other = {v: names for v, names in made[obj].items() if v != current}
        if other:
            n = sum(len(names) for names in other.values())
            first = next(iter(other.values()))[0]
            raise ValueError(f"{folder / 'shards'}: {n} of {obj}'s shards (e.g. {first}) have force labels made with the reference's "
                             f"extrapolation version {'/'.join(map(str, sorted(other)))}, and its missing shards would be labelled with "
                             f"version {current}; the dataset cannot mix them: move {obj}'s shards (shards/{obj}_g*.h5) away to relabel "
                             "them all, or choose another folder")
    return todo


def _run_shards(folder: Path, config_json: str, todo: list, n_local: int, client, scheduler, collect) -> None:
    """Run ``todo``'s shards on a Dask cluster (``client``, or one connected at ``scheduler``), on ``n_local``
    spawned processes, or here (one); ``collect(task, result)`` is called as each finishes, ``result()`` giving its
    summary or raising its error."""
    if client is not None or scheduler is not None:
        from distributed import Client, as_completed

        own = client is None
        client = client or Client(scheduler)
        try:
            futures = client.map(run_shard, [str(folder.resolve())] * len(todo), [config_json] * len(todo), todo, pure=False)
            task_of = {f.key: t for f, t in zip(futures, todo)}
            for fut in as_completed(futures):
                collect(task_of[fut.key], fut.result)
        finally:
            if own:
                client.close()
    elif n_local == 1:
        for t in todo:
            collect(t, lambda t=t: run_shard(str(folder), config_json, t))
    else:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        with ProcessPoolExecutor(n_local, mp_context=mp.get_context("spawn"), initializer=die_with_parent, initargs=(os.getpid(),)) as ex:
            futures = {ex.submit(run_shard, str(folder), config_json, t): t for t in todo}
            for fut in as_completed(futures):
                collect(futures[fut], fut.result)


class ShardError(RuntimeError):
    """Some shards of a dataset failed; ``failed`` maps each shard's name to its error. The other shards
    were written, so rerunning ``generate`` redoes only the failed ones."""

    def __init__(self, folder, failed: dict):
        self.folder, self.failed = Path(folder), dict(failed)
        lines = "\n".join(f"  {name}: {err}" for name, err in sorted(self.failed.items()))
        super().__init__(f"{len(self.failed)} shard(s) of {self.folder} failed; the others are written and kept, "
                         f"and a rerun of generate redoes only these:\n{lines}")


def generate(
    folder: str | Path,
    config: DatasetConfig = DatasetConfig(),
    workers: int | None = None,
    client=None,
    scheduler: str | None = None,
    progress: bool = True,
    max_shards: int | None = None,
):
    """Generate (or resume) a dataset in ``folder``; returns the index table (pandas).

    ``workers`` local processes (default: all cores); or a ``dask.distributed`` ``client``, or a
    ``scheduler`` address to connect one. ``max_shards`` stops after that many new shards (for tests of
    resuming). One run at a time per folder (``.lock``); every shard's checksum is recorded as it is written.
    """
    folder = Path(folder)
    created = not folder.exists()
    try:
        with DatasetFolder(folder).lock():
            return _generate(folder, config, workers, client, scheduler, progress, max_shards)
    except BaseException:
        if created and folder.is_dir() and not any(folder.iterdir()):
            folder.rmdir()  # a run that fails before writing anything leaves no folder behind
        raise


def _generate(folder: Path, config: DatasetConfig, workers, client, scheduler, progress, max_shards):
    from tqdm.auto import tqdm

    n_local = workers or os.cpu_count() or 1
    _prepare(folder, config, 1 if (client is not None or scheduler is not None) else n_local)
    store = DatasetFolder(folder)
    tasks = plan(config)
    todo = _pending(folder, config, tasks)
    done_samples = config.n_samples - sum(len(t.samples) for t in todo)
    remaining = len(todo)
    if max_shards is not None:
        todo = todo[:max_shards]
    bar = tqdm(total=config.n_samples, initial=done_samples, unit="sample", disable=not progress, desc=f"dataset {folder.name}", smoothing=0.1)
    config_json = config.to_json()
    failed: dict[str, str] = {}  # shard name -> the error, for every shard that failed; the others still finish

    def collect(task, get_summary):
        try:
            summary = get_summary()
            store.record_checksum(task.name, summary["sha256"])
            bar.update(summary["samples"])
        except Exception as exc:  # noqa: BLE001 - reported below with the shard's name
            failed[task.name] = f"{type(exc).__name__}: {exc}"
            bar.write(f"shard {task.name} failed: {failed[task.name]}")

    try:
        if todo:
            _run_shards(folder, config_json, todo, n_local, client, scheduler, collect)
    finally:
        bar.close()
    if failed:
        full = sorted(name for name, err in failed.items() if err.startswith("DiskFull: "))
        if full:  # one line: the disk, the free and the needed space (the other shards are kept, and a rerun resumes)
            first = failed[full[0]][len("DiskFull: "):]
            raise DiskFull(f"{first.removesuffix('; free some space and run again')}; {len(full)} shard(s) not written, "
                           f"{len(failed) - len(full)} other failure(s): free some space and rerun generate, which resumes")
        raise ShardError(folder, failed)
    if len(todo) < remaining:
        return None  # stopped early (max_shards): no index yet
    return write_index(folder, config)


def write_index(folder: Path, config: DatasetConfig):
    """Rebuild ``index.csv`` from the shards (one row per sample, sorted by sample index)."""
    import pandas as pd

    store = DatasetFolder(folder)
    rows = []
    for t in plan(config):
        d = store.shard_scalars(t.name)
        extra = {}
        if config.force_labels == "extrapolated":  # the column only where labels were moved: older indexes keep their checksums
            with store.open_shard(t.name) as f:
                extra = {"label_over_mesh": float(f.attrs["label_over_mesh"])}
        for r in range(len(d["sample"])):
            rows.append({"sample": int(d["sample"][r]), "object": t.object_name, "grasp_id": t.grasp_id, **{k: float(d[k][r]) for k in SCALARS[1:]},
                         **extra, "shard": f"{t.name}.h5", "row": r})
    index = pd.DataFrame(rows).sort_values("sample").reset_index(drop=True)
    store.write_index(index)
    return index


def force_label_table(folder: str | Path):
    """One row per grasp of a dataset made with ``force_labels="extrapolated"``: object, grasp_id, g on the dataset's
    mesh and the label's g (N/Pa, at the configured squeeze), their ratio, the two label meshes' tets, the flat
    tetrahedra left out of them, the conditions outside the extrapolation order's calibration and the reference's
    extrapolation version (see :func:`extrapolated_labels`)."""
    import pandas as pd

    store = DatasetFolder(folder)
    config = store.config()
    if config.force_labels != "extrapolated":
        raise ValueError(f"{folder}: labelled with force_labels={config.force_labels!r}; only extrapolated labels have a table")
    rows = []
    for t in plan(config):
        with store.open_shard(t.name) as f:
            a = f.attrs
            rows.append({"object": t.object_name, "grasp_id": t.grasp_id, "g_mesh_n_per_pa": float(a["g_mesh_n_per_pa"]),
                         "g_label_n_per_pa": float(a["g_label_n_per_pa"]), "label_over_mesh": float(a["label_over_mesh"]),
                         "label_n_tets": [int(n) for n in a["label_n_tets"]],
                         "label_flat_tets": [int(n) for n in a["label_flat_tets"]] if "label_flat_tets" in a else None,  # None: made before they were counted
                         "label_uncalibrated": str(a["label_uncalibrated"]),
                         "label_version": shard_label_version(a)})
    return pd.DataFrame(rows)


def load_index(folder: str | Path):
    """The index table of a finished dataset."""
    return DatasetFolder(folder).index()


def dataset_checksum(folder: str | Path) -> str:
    """SHA-256 over the index's values and every shard's arrays (independent of file layout and timing)."""
    store = DatasetFolder(folder)
    h = hashlib.sha256()
    index = store.index()
    h.update(index.to_csv(index=False, float_format="%.17g").encode())
    for shard in sorted(index.shard.unique()):
        arrays = store.shard_arrays(shard)
        for k in sorted(arrays):
            h.update(k.encode())
            h.update(np.ascontiguousarray(arrays[k]).tobytes())
    return h.hexdigest()


def load_config(folder: str | Path) -> DatasetConfig:
    """The :class:`DatasetConfig` a dataset folder was made with."""
    return DatasetFolder(folder).config()


# --------------------------------------------------------------------------------------------- loading
def split_indices(index, by: str = "sample", val_fraction: float = 0.2, seed: int = 0, holdout_object=None):
    """(train rows, validation rows) of an index table, the thesis's two-way protocol: a random split of
    samples (the thesis's), of grasps (validation grasps never seen in training), or of objects
    (``holdout_object``, a name or several, held out; None: ``val_fraction`` of the objects at random). See :func:`split_three` for train/validation/test."""
    tr, va, _ = _split(index, by, val_fraction, seed, holdout_object, test=False)
    return tr, va


def split_three(index, by: str = "sample", val_fraction: float = 0.2, seed: int = 0, holdout_object=None):
    """(train, validation, test rows) of an index table: validation chooses the model, test reports it.

    - ``by="sample"``: ``val_fraction`` of the samples for validation and as many again for test;
    - ``by="grasp"``: the same fractions of the (object, grasp) pairs, so no grasp lies in two parts;
    - ``by="object"``: the held-out objects (``holdout_object``) are the test set; validation is
      ``val_fraction`` of the other objects' grasps (unseen grasps of seen objects), so no object of the
      test set, and no grasp of validation, is trained on;
    - ``by="object"`` without ``holdout_object`` (many objects, e.g. a shape family): ``val_fraction`` of the
      objects, drawn at random, for validation and as many again for test, so both see objects never trained on.

    The validation rows of ``by`` sample and grasp are those of :func:`split_indices` with the same seed.
    """
    if (by != "object" or holdout_object is None) and not 0 < val_fraction < 0.5:
        raise ValueError(f"a three-way split needs 0 < val_fraction < 0.5 (as many test as validation rows), got {val_fraction}")
    return _split(index, by, val_fraction, seed, holdout_object, test=True)


def check_folds(n_folds, fold) -> None:
    """ValueError unless ``n_folds`` is a whole number >= 3 (train, validation and test folds) and ``fold`` one of
    0 … ``n_folds`` − 1."""
    if isinstance(n_folds, bool) or not isinstance(n_folds, (int, np.integer)) or n_folds < 3:
        raise ValueError(f"n_folds must be a whole number >= 3 (train, validation and test folds), got {n_folds!r}")
    if isinstance(fold, bool) or not isinstance(fold, (int, np.integer)) or not 0 <= fold < n_folds:
        raise ValueError(f"fold must be a whole number in [0, {n_folds}), got {fold!r}")


def split_folds(index, by: str = "grasp", n_folds: int = 5, fold: int = 0, seed: int = 0):
    """(train, validation, test rows) of fold ``fold`` of a ``n_folds``-fold cross-validation: the groups (grasps,
    objects or samples, by ``by``) are dealt at random into ``n_folds`` folds; fold ``fold`` is the test set and fold
    ``fold + 1`` (mod ``n_folds``) validation, the rest train. Over ``fold = 0 … n_folds − 1`` every group is tested
    exactly once and validated exactly once, so a test quantile can pool all of them.

    By grasp the folds are dealt per object (each object's grasps in a seeded order, dealt in turn, the turn carried
    from one object to the next), so every fold holds about 1/``n_folds`` of each object's grasps; an object with
    fewer than 3 grasps is refused (some fold would not train on it). ``seed`` draws the folds: only the same seed for
    every ``fold`` makes them one partition."""
    check_folds(n_folds, fold)
    rng = np.random.default_rng([seed, 611953])  # a stream of its own: split_three's draws are unchanged
    n = len(index)
    if by == "sample":
        keys, strata = np.arange(n).astype(str), np.zeros(n, int)
    elif by == "grasp":
        keys, strata = _grasp_keys(index), index.object.astype(str).to_numpy()
    elif by == "object":
        keys = index.object.astype(str).to_numpy()
        strata = np.zeros(n, int)
    else:
        raise ValueError(f"split by 'sample', 'grasp' or 'object', not {by!r}")
    fold_of, turn = {}, 0
    for stratum in sorted(set(strata.tolist())):
        groups = np.array(sorted(set(keys[strata == stratum].tolist())))
        if by == "grasp" and len(groups) < 3:
            raise ValueError(f"{stratum}: {len(groups)} grasp(s); a fold by grasp needs at least 3 per object, so that each fold trains on it")
        for j, g in enumerate(rng.permutation(groups)):
            fold_of[g] = (turn + j) % n_folds
        turn = (turn + len(groups)) % n_folds
    if len(set(fold_of.values())) < n_folds:
        raise ValueError(f"{len(fold_of)} {by}s cannot fill {n_folds} folds; choose fewer folds")
    f = np.array([fold_of[k] for k in keys])
    is_test, is_val = f == fold, f == (fold + 1) % n_folds
    return np.flatnonzero(~(is_test | is_val)), np.flatnonzero(is_val), np.flatnonzero(is_test)


def _grasp_keys(index):
    return (index.object.astype(str) + "/" + index.grasp_id.astype(str)).to_numpy()


def grasp_count(index, rows=None) -> int:
    """How many distinct (object, grasp) pairs the ``rows`` of an index table hold (default: all rows)."""
    keys = _grasp_keys(index)
    return int(len(np.unique(keys if rows is None else keys[np.asarray(rows, int)])))


def _split_groups(keys, fraction: float, rng, test: bool):
    """Boolean (validation, test) masks over rows grouped by ``keys``: a random ``fraction`` of the groups for
    validation, the next ``fraction`` for test (``test``)."""
    groups = np.array(sorted(set(keys)))
    perm = rng.permutation(groups)
    k = int(round(fraction * len(groups)))
    if test and not 1 <= k < len(groups) - k:
        raise ValueError(f"a split of {len(groups)} groups with fraction {fraction} leaves {k} for validation and test each and "
                         f"{len(groups) - 2 * k} for training; choose another fraction")
    val, tst = set(perm[:k]), set(perm[k:2 * k] if test else ())
    return np.isin(keys, list(val)), np.isin(keys, list(tst))


def _split(index, by, val_fraction, seed, holdout_object, test: bool):
    rng = np.random.default_rng(seed)
    n = len(index)
    if by == "sample":
        perm = rng.permutation(n)
        k = int(round(val_fraction * n))
        if test and not 1 <= k < n - k:
            raise ValueError(f"a three-way split of {n} samples with val_fraction {val_fraction} leaves {k} for validation and "
                             f"test each and {n - 2 * k} for training; choose another fraction")
        te = perm[k:2 * k] if test else perm[:0]
        return np.sort(perm[2 * k if test else k:]), np.sort(perm[:k]), np.sort(te)
    if by == "grasp":
        is_val, is_test = _split_groups(_grasp_keys(index), val_fraction, rng, test)
    elif by == "object" and holdout_object is None:  # random objects, as many for validation as for test
        is_val, is_test = _split_groups(index.object.astype(str).to_numpy(), val_fraction, rng, test)
        if not is_val.any():
            raise ValueError(f"val_fraction {val_fraction} of {index.object.nunique()} objects leaves none for validation; "
                             "choose a larger fraction or name the objects to hold out")
    elif by == "object":
        held = [holdout_object] if isinstance(holdout_object, str) else list(holdout_object or [])
        present = set(index.object)
        if not held or any(h not in present for h in held):
            raise ValueError(f"holdout_object must name objects among {sorted(present)}, got {holdout_object!r}")
        is_out = index.object.isin(held).to_numpy()
        if is_out.all():
            raise ValueError("holding out every object leaves nothing to train on")
        if not test:
            return np.flatnonzero(~is_out), np.flatnonzero(is_out), np.array([], int)
        is_val = np.zeros(n, bool)
        keys = _grasp_keys(index)[~is_out]
        is_val[~is_out] = _split_groups(keys, val_fraction, rng, False)[0]
        if not 0 < is_val.sum() < len(keys):
            raise ValueError(f"val_fraction {val_fraction} of the {len(set(keys))} grasps of the objects not held out leaves "
                             "no validation or no training grasp; choose another fraction")
        is_test = is_out
    else:
        raise ValueError(f"split by 'sample', 'grasp' or 'object', not {by!r}")
    is_train = ~(is_val | is_test)
    return np.flatnonzero(is_train), np.flatnonzero(is_val), np.flatnonzero(is_test)


class SqueezeDataset:
    """A ``torch.utils.data.Dataset`` over a dataset folder, reading images lazily from the HDF5 shards.

    Item: dict with ``depth_initial``, ``depth_final`` (1, H, W) float32 in m (0: nothing seen), ``force_n``,
    ``distance_initial_m``, ``distance_final_m``, ``E_pa``, ``nu`` (float32 scalars), ``object`` (index into the
    dataset's objects, :attr:`objects`), ``grasp_id`` and ``sample``.
    """

    def __init__(self, folder: str | Path, rows=None):
        self.folder = Path(folder)
        self.index = load_index(self.folder)
        self.rows = np.arange(len(self.index)) if rows is None else np.asarray(rows)
        self._files: dict = {}
        self._pid = None
        self.store = DatasetFolder(self.folder)
        config = self.store.config()
        self.depth_resolution_m = float(config.depth_resolution_m)
        self.objects = config.object_names

    def __len__(self):
        return len(self.rows)

    def _file(self, shard):
        if self._pid != os.getpid():  # a DataLoader worker: open files afresh in each process
            self._files, self._pid = {}, os.getpid()
        if shard not in self._files:
            self._files[shard] = self.store.open_shard(shard)
        return self._files[shard]

    def __getitem__(self, k):
        import torch

        r = self.index.iloc[int(self.rows[k])]
        f = self._file(r["shard"])
        row = int(r["row"])
        res = self.depth_resolution_m
        with self.store.naming_errors(r["shard"]):
            d0, d1 = f["depth_initial"][row], f["depth_final"][row]
        item = {
            "depth_initial": torch.from_numpy(d0.astype(np.float32) * res)[None],
            "depth_final": torch.from_numpy(d1.astype(np.float32) * res)[None],
            "force_n": torch.tensor(r["force_n"], dtype=torch.float32),
            "distance_initial_m": torch.tensor(r["distance_initial_m"], dtype=torch.float32),
            "distance_final_m": torch.tensor(r["distance_final_m"], dtype=torch.float32),
            "E_pa": torch.tensor(r["E_pa"], dtype=torch.float32),
            "nu": torch.tensor(r["nu"], dtype=torch.float32),
            "object": self.objects.index(r["object"]),
            "grasp_id": int(r["grasp_id"]),
            "sample": int(r["sample"]),
        }
        return item
