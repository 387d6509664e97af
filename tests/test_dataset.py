"""Dataset generation: determinism across workers and interruptions, safety, the Dask path, loading."""
import dataclasses
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from ymlab.dataset import DatasetConfig, SqueezeDataset, dataset_checksum, generate, load_index, plan, split_indices, split_three
from ymlab.simulation import CameraConfig, SqueezeConfig
from ymlab.store import DatasetFolder, is_temporary

SMALL = DatasetConfig(
    objects=("lemon", "rectangle"),
    samples_per_object=6,
    grasps_per_object=2,
    squeeze=SqueezeConfig(camera=CameraConfig(width_px=96, height_px=96)),
    seed=5,
)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    folder = tmp_path_factory.mktemp("ds") / "one_worker"
    generate(folder, SMALL, workers=1, progress=False)
    return folder, dataset_checksum(folder)


def test_index_and_shards(reference):
    folder, _ = reference
    index = load_index(folder)
    assert len(index) == SMALL.n_samples and list(index["sample"]) == list(range(SMALL.n_samples))
    assert set(index.object) == set(SMALL.objects)
    lo, hi = SMALL.E_range_pa
    assert ((index.E_pa >= lo) & (index.E_pa < hi)).all()
    assert (index.distance_final_m < index.distance_initial_m).all()
    assert np.allclose(index.force_n, index.static_force_n, rtol=0.03)  # sensor noise of 0.02 N on small forces
    with DatasetFolder(folder).open_shard(index.shard[0]) as f:
        assert f["depth_initial"].dtype == np.uint16 and f["depth_initial"].shape[1:] == (96, 96)
        assert f["depth_initial"].compression == "gzip"
    per_sample = sum(p.stat().st_size for p in (folder / "shards").iterdir()) / len(index)
    assert per_sample < 200e3  # the 448² figure is measured by benchmarks/dataset_generation.py


@pytest.mark.slow
def test_two_workers_identical(reference, tmp_path):
    _, checksum = reference
    generate(tmp_path / "two", SMALL, workers=2, progress=False)
    assert dataset_checksum(tmp_path / "two") == checksum


@pytest.mark.slow
def test_interrupted_then_resumed_is_identical(reference, tmp_path):
    _, checksum = reference
    folder = tmp_path / "resumed"
    assert generate(folder, SMALL, workers=1, progress=False, max_shards=1) is None
    assert len(list((folder / "shards").glob("*.h5"))) == 1
    generate(folder, SMALL, workers=1, progress=False)
    assert dataset_checksum(folder) == checksum


@pytest.mark.slow
def test_killed_run_leaves_no_partial_shard_and_resumes(reference, tmp_path):
    _, checksum = reference
    folder = tmp_path / "killed"
    cmd = [sys.executable, "-m", "ymlab", "generate", str(folder), "--objects", "lemon", "rectangle", "--samples-per-object", "6",
           "--grasps-per-object", "2", "--image-size", "96", "--seed", "5", "--workers", "1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def written():
        return [p for p in (folder / "shards").glob("*.h5") if not is_temporary(p)] if (folder / "shards").exists() else []

    deadline = time.time() + 240
    while time.time() < deadline and not written():
        time.sleep(0.2)
    time.sleep(0.5)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    files = list((folder / "shards").iterdir())
    assert written(), "killed before the first shard was written"
    for p in files:  # under its real name a shard is complete; a write cut short has a temporary name
        if not is_temporary(p):
            assert DatasetFolder(folder).shard_attrs(p.name)["complete"]
    generate(folder, SMALL, workers=1, progress=False)
    assert dataset_checksum(folder) == checksum


def test_corrupt_and_foreign_files_are_named(reference, tmp_path):
    folder, _ = reference
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(folder, copy)
    shard = sorted((copy / "shards").glob("*.h5"))[0]
    data = shard.read_bytes()
    shard.write_bytes(data[: len(data) // 3])
    with pytest.raises(ValueError, match=shard.name):
        generate(copy, SMALL, workers=1, progress=False)
    assert len(shard.read_bytes()) == len(data) // 3  # nothing is deleted behind the user's back
    shard.write_bytes(data)
    (copy / "shards" / "notes.txt").write_text("hello")
    with pytest.raises(ValueError, match="notes.txt"):
        generate(copy, SMALL, workers=1, progress=False)
    (copy / "shards" / "notes.txt").unlink()
    with pytest.raises(ValueError, match="another configuration"):
        generate(copy, dataclasses.replace(SMALL, seed=6), workers=1, progress=False)
    other = tmp_path / "other"
    other.mkdir()
    (other / "photo.png").write_bytes(b"x")
    with pytest.raises(ValueError, match="not a ymlab dataset"):
        generate(other, SMALL, workers=1, progress=False)


@pytest.mark.slow
def test_dask_local_cluster_same_dataset(reference, tmp_path):
    distributed = pytest.importorskip("distributed")
    _, checksum = reference
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            generate(tmp_path / "dask", SMALL, client=client, progress=False)
    assert dataset_checksum(tmp_path / "dask") == checksum


def test_loader_and_splits(reference):
    folder, _ = reference
    ds = SqueezeDataset(folder)
    item = ds[3]
    assert item["depth_initial"].shape == (1, 96, 96) and item["depth_final"].dtype.is_floating_point
    assert 0.02 < float(item["depth_final"][item["depth_final"] > 0].median()) < 0.08
    index = load_index(folder)
    assert float(item["E_pa"]) == pytest.approx(index.E_pa[3], rel=1e-6)
    tr, va = split_indices(index, "sample", 0.25, seed=0)
    assert len(va) == 3 and len(set(tr) & set(va)) == 0 and len(tr) + len(va) == len(index)
    tr, va = split_indices(index, "grasp", 0.5, seed=0)
    keys = lambda rows: set(zip(index.object[rows], index.grasp_id[rows]))  # noqa: E731
    assert not keys(tr) & keys(va)
    tr, va = split_indices(index, "object", holdout_object="lemon")
    assert set(index.object[va]) == {"lemon"} and "lemon" not in set(index.object[tr])
    import torch

    batch = next(iter(torch.utils.data.DataLoader(SqueezeDataset(folder, rows=tr), batch_size=4, num_workers=2)))
    assert batch["depth_final"].shape == (4, 1, 96, 96)


def test_plan_and_config_errors():
    tasks = plan(DatasetConfig(samples_per_object=2500, grasps_per_object=50))
    assert len(tasks) == 200 and sum(len(t.samples) for t in tasks) == 10000
    assert sorted(i for t in tasks for i in t.samples) == list(range(10000))
    with pytest.raises(ValueError):
        DatasetConfig(objects=("apple",))
    with pytest.raises(ValueError):
        DatasetConfig(E_range_pa=(5e5, 2e4))
    with pytest.raises(ValueError):
        DatasetConfig(gravity_m_s2=9.81)
    assert DatasetConfig.from_json(SMALL.to_json()) == SMALL


def test_nu_dataset_draws_nu_without_changing_E(tiny_nu_dataset):
    from ymlab.analysis import fem_force_per_pa
    from ymlab.dataset import load_config, sample_parameters

    index = load_index(tiny_nu_dataset)
    config = load_config(tiny_nu_dataset)
    assert config.nu_range == (0.2, 0.45)
    assert ((index.nu >= 0.2) & (index.nu < 0.45)).all() and index.nu.std() > 0.03
    fixed = config.replace(nu_range=None)
    for i in range(len(index)):
        E, seed, nu = sample_parameters(config, i)
        assert (E, seed) == sample_parameters(fixed, i)[:2] and nu == index.nu[i]
    # g at the grid's end point ν = 0.45 is a direct solve; the samples' g at their own ν lie between those of 0.2 and 0.45
    g_lo, g_hi = fem_force_per_pa(tiny_nu_dataset, index, 0.2), fem_force_per_pa(tiny_nu_dataset, index, 0.45)
    g = index.static_force_n / index.E_pa
    assert (g_lo < g).all() and (g < g_hi).all()
    assert SqueezeDataset(tiny_nu_dataset)[0]["nu"] == pytest.approx(index.nu[0])


@pytest.mark.slow
def test_family_dataset_and_config_checks(tmp_path):
    config = DatasetConfig(objects=("ellipsoid-1", "tube-2"), samples_per_object=2, grasps_per_object=1, grasp_mu=0.1,
                           squeeze=SqueezeConfig(camera=CameraConfig(width_px=32, height_px=32)))
    index = generate(tmp_path / "fam", config, workers=1, progress=False)
    assert list(index.object) == ["ellipsoid-1", "ellipsoid-1", "tube-2", "tube-2"]
    ds = SqueezeDataset(tmp_path / "fam")
    assert [ds[i]["object"] for i in range(4)] == [0, 0, 1, 1]
    assert '"grasp_mu": 0.1' in config.to_json() and "grasp_mu" not in DatasetConfig().to_json()  # old datasets keep their hash
    tr, va = split_indices(index, "object", holdout_object=("tube-2",))
    assert set(index.object[va]) == {"tube-2"} and set(index.object[tr]) == {"ellipsoid-1"}
    with pytest.raises(ValueError, match="nothing to train"):
        split_indices(index, "object", holdout_object=("tube-2", "ellipsoid-1"))
    with pytest.raises(ValueError, match="family members"):
        DatasetConfig(objects=("lemon", "pear"))
    with pytest.raises(ValueError, match="nu_range"):
        DatasetConfig(nu_range=(0.3, 0.55))
    with pytest.raises(ValueError, match="repeat"):
        DatasetConfig(objects=("lemon", "lemon"))


@pytest.mark.slow
def test_failed_shard_is_named_others_kept_and_rerun_redoes_it(reference, tmp_path):
    """A shard that fails (here: a grasp moved 20 cm off the object, so its pads touch nothing) is named in
    the error; every other shard is written; after the grasp file is put back, a rerun redoes only that shard
    and gives the reference dataset."""
    from ymlab.dataset import ShardError
    from ymlab.grasps import load_grasps, save_grasps

    _, checksum = reference
    folder = tmp_path / "one_fails"
    assert generate(folder, SMALL, workers=1, progress=False, max_shards=0) is None  # prepare meshes and grasps only
    gpath = folder / "grasps" / "lemon.h5"
    good = load_grasps(gpath)
    bad = dataclasses.replace(good, center_m=good.center_m + np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.2]]))
    save_grasps(bad, gpath)
    with pytest.raises(ShardError, match=r"(?s)1 shard\(s\).*lemon_g001: ValueError: the pads never touch") as info:
        generate(folder, SMALL, workers=1, progress=False)
    assert set(info.value.failed) == {"lemon_g001"}
    written = sorted(p.name for p in (folder / "shards").glob("*.h5"))
    assert written == sorted(f"{t.name}.h5" for t in plan(SMALL) if t.name != "lemon_g001")
    before = {p: p.stat().st_mtime_ns for p in (folder / "shards").glob("*.h5")}
    save_grasps(good, gpath)
    generate(folder, SMALL, workers=1, progress=False)
    assert all(p.stat().st_mtime_ns == t for p, t in before.items())  # kept, not redone
    assert dataset_checksum(folder) == checksum


def test_generate_command_takes_its_defaults_from_the_config():
    from ymlab.__main__ import build_parser, generate_config

    parse = lambda *a: generate_config(build_parser().parse_args(["generate", "out", *a]))  # noqa: E731
    assert parse() == DatasetConfig()
    small = parse("--objects", "lemon", "rectangle", "--samples-per-object", "6", "--grasps-per-object", "2", "--image-size", "96", "--seed", "5")
    assert small == SMALL
    assert parse("--E-max", "1e5").E_range_pa == (DatasetConfig().E_range_pa[0], 1e5)
    assert parse("--nu-range", "0.2", "0.45", "--traces").replace(nu_range=None, store_traces=False) == DatasetConfig()
    far = parse("--camera-distance", "0.2", "--camera-fov", "20")
    assert (far.squeeze.camera.r_m, far.squeeze.camera.fovy_deg) == (0.2, 20.0) and far.replace(squeeze=DatasetConfig().squeeze) == DatasetConfig()
    assert parse("--mesher", "gmsh") == DatasetConfig(mesher="gmsh")
    assert parse("--drive-stiffness-sigma", "0.1").squeeze == SqueezeConfig(drive_stiffness_rel_sigma=0.1)


def test_workers_die_with_a_killed_parent(tmp_path):
    """kill -9 of `generate --workers 2` leaves no worker behind (they would go on writing shards)."""
    cmd = [sys.executable, "-m", "ymlab", "generate", str(tmp_path / "ds"), "--objects", "lemon", "rectangle", "--samples-per-object", "40",
           "--grasps-per-object", "4", "--image-size", "64", "--workers", "2"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def children(pid):
        out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout.split()
        return [int(p) for p in out]

    deadline = time.time() + 240
    workers = []
    while time.time() < deadline and len(workers) < 2:
        time.sleep(0.5)
        # the pool's workers: the parent's python children other than multiprocessing's resource tracker
        workers = [c for c in children(proc.pid) if "resource_tracker" not in open(f"/proc/{c}/cmdline").read()] if proc.poll() is None else []
    assert len(workers) >= 2, "the workers never started"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    deadline = time.time() + 30
    while time.time() < deadline and any(os.path.exists(f"/proc/{w}") and "zombie" not in _state(w) for w in workers):
        time.sleep(0.2)
    assert not [w for w in workers if os.path.exists(f"/proc/{w}") and "zombie" not in _state(w)]


def _state(pid):
    try:
        return open(f"/proc/{pid}/status").read().split("State:")[1].split("\n")[0].lower()
    except (OSError, IndexError):
        return "zombie"


def test_damaged_shard_of_the_same_size_is_caught_by_its_checksum(reference, tmp_path):
    """3 kB overwritten in the middle of a shard, size unchanged: resume, `verify` and training name the shard
    (before checksums, generate called the dataset complete and training died in HDF5's gzip filter)."""
    import shutil

    from ymlab.__main__ import main
    from ymlab.store import file_sha256
    from ymlab.training import preset, train

    folder, _ = reference
    recorded = DatasetFolder(folder).recorded_checksums()
    shards = sorted(p.name for p in (folder / "shards").glob("*.h5"))
    assert sorted(recorded) == shards and all(recorded[s] == file_sha256(folder / "shards" / s) for s in shards)
    assert main(["verify", str(folder)]) == 0
    copy = tmp_path / "damaged"
    shutil.copytree(folder, copy)
    shard = copy / "shards" / shards[1]
    data = bytearray(shard.read_bytes())
    mid = len(data) // 2
    data[mid:mid + 3000] = np.random.default_rng(0).integers(0, 256, 3000, dtype=np.uint8).tobytes()
    shard.write_bytes(bytes(data))
    with pytest.raises(ValueError, match=f"{shard.name}.*damaged shard"):
        generate(copy, SMALL, workers=1, progress=False)
    assert main(["verify", str(copy)]) == 2
    with pytest.raises(ValueError, match=f"{shard.name}.*damaged shard"):
        train(copy, preset("cpu", epochs=1, image_size=32), tmp_path / "run")
    assert not (tmp_path / "run").exists()


@pytest.mark.slow
def test_second_run_into_a_locked_folder_is_refused_and_a_stale_lock_replaced(reference, tmp_path):
    """While another process holds the folder (a running generate), a second generate is refused with the
    holder's PID and touches nothing; once that process is killed, its lock is stale and the run proceeds."""
    from ymlab.store import LOCK, FolderLocked

    _, checksum = reference
    folder = tmp_path / "locked"
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time\nfrom ymlab.store import DatasetFolder\n"
                               "held = DatasetFolder(sys.argv[1]).lock()\nheld.__enter__()\nprint('locked', flush=True)\ntime.sleep(120)", str(folder)],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(FolderLocked, match=f"PID {holder.pid}"):
            generate(folder, SMALL, workers=1, progress=False)
        assert [p.name for p in folder.iterdir()] == [LOCK]  # nothing written, nothing deleted
    finally:
        holder.kill()
        holder.wait()
    generate(folder, SMALL, workers=1, progress=False)
    assert dataset_checksum(folder) == checksum and not (folder / LOCK).exists()


def test_shards_made_on_another_mesh_are_refused(reference, tmp_path):
    """The folder's mesh of an object is remade (fTetWild's meshes differ between runs): the shards made on the
    old one are refused on resume instead of being mixed with new ones under the same configuration."""
    import shutil

    from ymlab.meshes import TetMesh

    folder, _ = reference
    copy = tmp_path / "remeshed"
    shutil.copytree(folder, copy)
    mesh = TetMesh.load(copy / "meshes" / "lemon.npz")
    (copy / "meshes" / "lemon.npz").unlink()
    TetMesh(mesh.nodes * 1.001, mesh.tets).save(copy / "meshes" / "lemon.npz")
    with pytest.raises(ValueError, match=r"lemon_g00\d\.h5: made on another mesh of lemon"):
        generate(copy, SMALL, workers=1, progress=False)


def test_mesh_files_need_names_of_their_own(tmp_path):
    for bad in ("lemon.obj", "tube-7.stl", ".hidden.obj", "a b.obj"):
        with pytest.raises(ValueError, match="rename the file"):
            DatasetConfig(objects=(str(tmp_path / bad),))
    assert DatasetConfig(objects=(str(tmp_path / "my_part-2.obj"), "lemon")).object_names == ("my_part-2", "lemon")


def test_three_way_splits_never_share_a_grasp_or_an_object():
    import pandas as pd

    objects, grasps, per = ("a", "b", "c", "d", "e"), 10, 8
    index = pd.DataFrame([{"sample": i, "object": o, "grasp_id": g} for i, (o, g, _) in
                          enumerate((o, g, k) for o in objects for g in range(grasps) for k in range(per))])
    key = lambda rows: set(zip(index.object[rows], index.grasp_id[rows]))  # noqa: E731
    for by in ("sample", "grasp"):
        tr, va, te = split_three(index, by, 0.2, seed=3)
        assert sorted(np.concatenate([tr, va, te])) == list(range(len(index)))
        assert len(va) == len(te) == round(0.2 * len(index))
        np.testing.assert_array_equal(va, split_indices(index, by, 0.2, seed=3)[1])  # validation as in the thesis protocol
        if by == "grasp":
            assert not (key(tr) & key(va)) and not (key(tr) & key(te)) and not (key(va) & key(te))
            assert len(key(va)) == len(key(te)) == 10
    tr, va, te = split_three(index, "object", 0.2, seed=3, holdout_object=("b", "e"))
    assert set(index.object[te]) == {"b", "e"} and not ({"b", "e"} & (set(index.object[tr]) | set(index.object[va])))
    assert not (key(tr) & key(va)) and len(key(va)) == round(0.2 * 30)
    assert sorted(np.concatenate([tr, va, te])) == list(range(len(index)))
    with pytest.raises(ValueError, match="val_fraction < 0.5"):
        split_three(index, "sample", 0.5)
    with pytest.raises(ValueError, match="leaves 0 for validation"):
        split_three(index.iloc[:8], "grasp", 0.2)  # one grasp: nothing to hold out
    with pytest.raises(ValueError, match="0 for training"):
        split_three(index[index.object.isin(["a", "b"]) & (index.grasp_id < 2)], "grasp", 0.45)  # 4 grasps: 2 + 2 + 0


def test_cross_validation_folds_test_and_validate_every_grasp_once_and_never_share_one():
    import pandas as pd

    from ymlab.dataset import split_folds
    from ymlab.training import preset, split_rows

    objects, per = {"a": 10, "b": 12, "c": 7}, 3  # grasps per object: not all divisible by the folds
    index = pd.DataFrame([{"sample": i, "object": o, "grasp_id": g} for i, (o, g, _) in
                          enumerate((o, g, k) for o, n in objects.items() for g in range(n) for k in range(per))])
    key = lambda rows: set(zip(index.object[rows], index.grasp_id[rows]))  # noqa: E731
    folds = [split_folds(index, "grasp", 5, k, seed=4) for k in range(5)]
    tests = [key(te) for _, _, te in folds]
    assert set().union(*tests) == key(np.arange(len(index))) and sum(len(t) for t in tests) == sum(objects.values())  # each grasp tested once
    for k, (tr, va, te) in enumerate(folds):
        assert sorted(np.concatenate([tr, va, te])) == list(range(len(index)))
        assert not (key(tr) & key(va)) and not (key(tr) & key(te)) and not (key(va) & key(te))
        assert key(va) == tests[(k + 1) % 5]  # validation is the next fold's test: every grasp validated once too
        for o, n in objects.items():  # dealt per object: each fold holds n/5 of each object's grasps, rounded
            assert {len([g for g in key(te) if g[0] == o])} <= {n // 5, -(-n // 5)}
    again = split_folds(index, "grasp", 5, 2, seed=4)
    assert all(np.array_equal(a, b) for a, b in zip(again, folds[2]))  # seeded
    assert any(not np.array_equal(a, b) for a, b in zip(split_folds(index, "grasp", 5, 2, seed=5), folds[2]))
    by_object = [split_folds(index, "object", 3, k) for k in range(3)]
    tested = [set(index.object[te]) for _, _, te in by_object]
    assert all(len(t) == 1 for t in tested) and set().union(*tested) == set(objects)  # each object the test set of one fold
    # the training configuration's folds are these, the same partition for every fold of one split seed
    cfg = preset("cpu", split="grasp", test_split=True, folds=5, fold=3, seed=7, split_seed=4)
    assert all(np.array_equal(a, b) for a, b in zip(split_rows(index, cfg), folds[3]))
    with pytest.raises(ValueError, match="n_folds must be"):
        split_folds(index, "grasp", 2, 0)
    with pytest.raises(ValueError, match="fold must be"):
        split_folds(index, "grasp", 5, 5)
    with pytest.raises(ValueError, match="cannot fill"):
        split_folds(index, "object", 4, 0)  # three objects
    with pytest.raises(ValueError, match="at least 3 per object"):
        split_folds(index[(index.object != "c") | (index.grasp_id < 2)], "grasp", 5, 0)  # c with 2 grasps: a fold would not train on it
    with pytest.raises(ValueError, match="fold must be"):
        preset("cpu", split="grasp", test_split=True, folds=5, fold=-1)
    with pytest.raises(ValueError, match="need test_split"):
        preset("cpu", split="grasp", folds=5)
    with pytest.raises(ValueError, match="needs folds"):
        preset("cpu", split="grasp", test_split=True, fold=2)


def test_fewer_training_grasps_are_nested_per_object_and_leave_validation_and_test_alone():
    import pandas as pd

    from ymlab.training import fewer_grasps, preset, split_rows

    objects, grasps, per = ("a", "b", "c"), 20, 3
    index = pd.DataFrame([{"sample": i, "object": o, "grasp_id": g} for i, (o, g, _) in
                          enumerate((o, g, k) for o in objects for g in range(grasps) for k in range(per))])
    key = lambda rows: set(zip(index.object[rows], index.grasp_id[rows]))  # noqa: E731
    full = split_rows(index, preset("cpu", split="grasp", val_fraction=0.2, test_split=True, seed=5))
    kept = {}
    for n in (1, 3, 6, 100):
        tr, va, te = split_rows(index, preset("cpu", split="grasp", val_fraction=0.2, test_split=True, seed=5, train_grasps_per_object=n))
        np.testing.assert_array_equal(va, full[1])
        np.testing.assert_array_equal(te, full[2])
        assert key(tr) <= key(full[0])
        per_object = pd.Series([o for o, _ in key(tr)]).value_counts()
        available = pd.Series([o for o, _ in key(full[0])]).value_counts()
        assert (per_object == np.minimum(n, available[per_object.index])).all() and set(per_object.index) == set(objects)
        assert len(tr) == per * len(key(tr))  # every sample of a kept grasp
        kept[n] = key(tr)
    assert kept[1] < kept[3] < kept[6] <= kept[100] == key(full[0])  # nested
    assert key(fewer_grasps(index, full[0], 3, seed=6)) != kept[3]  # another seed, another draw
    with pytest.raises(ValueError, match="train_grasps_per_object must be a positive whole number"):
        preset("cpu", train_grasps_per_object=0)


def test_fewer_training_objects_are_nested_and_leave_validation_and_test_alone():
    import pandas as pd

    from ymlab.training import fewer_objects, preset, split_rows

    index = pd.DataFrame([{"sample": i, "object": f"shape-{o}", "grasp_id": g} for i, (o, g) in enumerate((o, g) for o in range(40) for g in range(3))])
    cfg = lambda **kw: preset("cpu", split="object", val_fraction=0.1, test_split=True, seed=4, **kw)  # noqa: E731
    full = split_rows(index, cfg())
    kept = {}
    for n in (2, 8, 32, 100):
        tr, va, te = split_rows(index, cfg(train_objects=n))
        np.testing.assert_array_equal(va, full[1])
        np.testing.assert_array_equal(te, full[2])
        kept[n] = set(index.object[tr])
        assert len(kept[n]) == min(n, 32) and len(tr) == 3 * len(kept[n])  # every row of a kept object
    assert kept[2] < kept[8] < kept[32] == kept[100] == set(index.object[full[0]])  # nested
    assert set(index.object[fewer_objects(index, full[0], 8, seed=5)]) != kept[8]  # another seed, another draw
    with pytest.raises(ValueError, match="train_objects must be a positive whole number"):
        preset("cpu", train_objects=0)


def test_generate_on_a_users_mesh_file(tmp_path):
    """`generate --objects my_part.obj --scale 1e-3` makes a dataset of a user's mesh (in millimetres), named by
    its stem; without the scale the file is refused before anything is written."""
    import json

    import trimesh

    from ymlab.__main__ import main

    part = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    part.apply_scale([24.0, 20.0, 17.0])  # an ellipsoid, mm
    part.export(tmp_path / "my_part.obj")
    common = ["--objects", str(tmp_path / "my_part.obj"), "--samples-per-object", "2", "--grasps-per-object", "1",
              "--image-size", "64", "--workers", "1", "--grasp-mu", "0.3"]
    assert main(["generate", str(tmp_path / "mm"), *common]) == 2  # 48 mm read as 48 m
    assert not (tmp_path / "mm").exists()
    assert main(["generate", str(tmp_path / "ds"), *common, "--scale", "1e-3"]) == 0
    index = load_index(tmp_path / "ds")
    assert list(index.object.unique()) == ["my_part"] and len(index) == 2
    assert (index.force_n > 0).all() and (index.distance_final_m < index.distance_initial_m).all()
    folder = DatasetFolder(tmp_path / "ds")
    assert folder.config().object_scale == 1e-3 and folder.mesh_path("my_part").exists()
    assert np.ptp(folder.mesh("my_part").nodes[:, 0]) == pytest.approx(0.048, rel=0.02)
    meta = json.loads(folder.meta_path.read_text())
    assert meta["config"]["objects"] == [str((tmp_path / "my_part.obj").resolve())]


def test_family_dataset_config_names_every_kind_and_keeps_old_hashes():
    from ymlab.dataset import family_dataset_config
    from ymlab.objects import FAMILY_KINDS

    config = family_dataset_config(1000)
    assert len(config.objects) == len(set(config.objects)) == 1000 and config.n_samples == 10_000
    assert {o.split("-")[0] for o in config.objects} == set(FAMILY_KINDS)
    assert config.objects[:len(FAMILY_KINDS)] == tuple(f"{k}-0" for k in FAMILY_KINDS)
    assert (config.grasps_per_object, config.grasp_mu, config.mesher) == (5, 0.3, "gmsh")
    assert '"mesher": "gmsh"' in config.to_json() and "mesher" not in DatasetConfig().to_json()  # old datasets keep their hash
    assert DatasetConfig.from_json(config.to_json()) == config
    with pytest.raises(ValueError, match="mesher"):
        DatasetConfig(mesher="tetgen")
    with pytest.raises(ValueError, match="n_shapes"):
        family_dataset_config(0)


def test_object_split_without_a_holdout_draws_unseen_objects_for_validation_and_test():
    import pandas as pd

    index = pd.DataFrame([{"sample": i, "object": f"o{o}", "grasp_id": g} for i, (o, g) in enumerate((o, g) for o in range(50) for g in range(4))])
    tr, va, te = split_three(index, "object", 0.1, seed=1)
    parts = [set(index.object[r]) for r in (tr, va, te)]
    assert [len(p) for p in parts] == [40, 5, 5] and not (parts[0] & parts[1] or parts[0] & parts[2] or parts[1] & parts[2])
    assert sorted(np.concatenate([tr, va, te])) == list(range(len(index)))
    assert set(index.object[split_three(index, "object", 0.1, seed=2)[2]]) != parts[2]  # the seed draws the objects
    assert set(index.object[split_indices(index, "object", 0.1, seed=1)[1]]) == parts[1]  # validation as in the two-way split
    with pytest.raises(ValueError, match="val_fraction < 0.5"):
        split_three(index, "object", 0.5)
    with pytest.raises(ValueError, match="none for validation"):
        split_indices(index[index.object.isin(["o1", "o2", "o3", "o4"])], "object", 0.1)  # 4 objects x 0.1: none


@pytest.mark.slow
def test_a_contact_refined_dataset_keeps_the_grasps_and_samples_and_refines_the_mesh(reference, tmp_path):
    """``contact_size_m``: the grasps are sampled on the mesher's mesh as without it, then gmsh remeshes each object
    finer around every grasp's contacts; the samples' E and noise seeds are those of the dataset without it."""
    from ymlab.__main__ import build_parser, generate_config
    from ymlab.references import grasp_contacts_m
    from ymlab.objects import load_surface

    folder, _ = reference
    assert "contact_size_m" not in SMALL.to_json()  # old datasets keep their hash
    refined = SMALL.replace(contact_size_m=0.004)
    assert DatasetConfig.from_json(refined.to_json()) == refined
    assert generate_config(build_parser().parse_args(["generate", "out", "--contact-size", "0.002"])) == DatasetConfig(contact_size_m=0.002)
    for bad in (0.0, -1e-3, 0.05, float("nan")):
        with pytest.raises(ValueError, match="contact_size_m"):
            SMALL.replace(contact_size_m=bad)
    index = generate(tmp_path / "refined", refined, workers=1, progress=False)
    ref_index = load_index(folder)
    assert (index[["sample", "object", "grasp_id", "E_pa"]].to_numpy() == ref_index[["sample", "object", "grasp_id", "E_pa"]].to_numpy()).all()
    a, b = DatasetFolder(folder), DatasetFolder(tmp_path / "refined")
    for name in SMALL.objects:
        ga, gb = a.grasps(name), b.grasps(name)
        assert all(np.array_equal(getattr(ga, k), getattr(gb, k)) for k in ("center_m", "quaternion_wxyz", "p1_m", "p2_m"))
        coarse, fine = a.mesh(name), b.mesh(name)
        assert fine.min_dihedral_deg().min() > 5.0  # coarser away from the contacts (12 mm), so not more tets here
        contacts = np.vstack([grasp_contacts_m(load_surface(name), gb[i]) for i in range(len(gb))])
        fine_edge, coarse_edge = _median_edge_near_m(fine, contacts, 0.005), _median_edge_near_m(coarse, contacts, 0.005)
        assert fine_edge < 1.6 * 0.004 and fine_edge < coarse_edge  # about the size asked for, finer than the dataset's
    g_fine, g_coarse = index.static_force_n / index.E_pa, ref_index.static_force_n / ref_index.E_pa
    assert ((g_fine > 0) & (np.abs(np.log(g_fine / g_coarse)) < np.log(1.5))).all()  # the same squeezes, another mesh
    nodes = b.mesh("lemon").nodes.copy()
    b.grasps_path("lemon").unlink()  # a graded mesh whose grasps are gone is not kept under new grasps
    with pytest.raises(ValueError, match="graded around grasps"):
        generate(tmp_path / "refined", refined, workers=1, progress=False)
    b.mesh_path("lemon").unlink()  # both gone: both made again, the same (the shards, which record their hashes, are kept)
    again = generate(tmp_path / "refined", refined, workers=1, progress=False)
    assert np.array_equal(b.mesh("lemon").nodes, nodes) and again.equals(index)


def _median_edge_near_m(mesh, points_m, radius_m: float) -> float:
    """The median edge length (m) of the tetrahedra whose centroid lies within ``radius_m`` of one of the points."""
    e = mesh.nodes[mesh.tets[:, [0, 1, 2, 3, 0, 1]]] - mesh.nodes[mesh.tets[:, [1, 2, 3, 0, 2, 3]]]
    mid = mesh.nodes[mesh.tets].mean(axis=1)
    near = np.sqrt(((mid[:, None, :] - np.asarray(points_m)[None]) ** 2).sum(-1)).min(axis=1) < radius_m
    return float(np.median(np.linalg.norm(e, axis=2)[near]))


def test_configuration_hashes_of_the_full_runs_datasets_stay_the_same():
    """A dataset's folder and every training run record its configuration's hash, and a resumed ``generate`` or a
    reused run is checked against it: a field added to DatasetConfig must leave the hashes of existing
    configurations alone. Pinned: the hashes recorded in the full runs' ``config.json`` of 2026-12-15 (notebook 13's
    reference dataset, notebook 11's family, notebook 14's independent reference) and the default configuration's."""
    from ymlab.configs import CameraConfig, SqueezeConfig
    from ymlab.dataset import config_hash, family_dataset_config

    squeeze = SqueezeConfig(camera=CameraConfig(width_px=448, height_px=448))
    reference = DatasetConfig(samples_per_object=500, grasps_per_object=50, squeeze=squeeze)
    assert config_hash(reference) == "26a4d2d24b7e045e"
    assert config_hash(family_dataset_config(1000, 5, 10, grasp_mu=0.3, squeeze=squeeze)) == "155b27a3a18b38f4"
    assert config_hash(reference.replace(contact_size_m=0.002, nu_range=(0.25, 0.35), nu_grid_points=3)) == "0bd70c8750457d43"
    assert config_hash(DatasetConfig()) == "4c8b71d0f611eee3"
    assert config_hash(reference.replace(seed=1)) != config_hash(reference)  # the hash does see the configuration


@pytest.mark.slow
def test_extrapolated_labels_scale_each_grasps_forces_to_the_two_mesh_value(tmp_path):
    """``force_labels="extrapolated"``: each grasp's force curve is scaled by g∞ / g_mesh, g∞ the fixed-order
    extrapolation of two outline-following meshes; the samples, E and images are those of the mesh-labelled dataset.
    The rectangle: its structured mesh is the same in both datasets, so the two can be compared sample by sample."""
    from ymlab.__main__ import build_parser, generate_config
    from ymlab.dataset import force_label_table
    from ymlab.references import EXTRAPOLATION_ORDER, fixed_order_extrapolation
    from ymlab.simulation import SimObject, grasp_response

    one = DatasetConfig(objects=("rectangle",), samples_per_object=3, grasps_per_object=1,
                        squeeze=SqueezeConfig(camera=CameraConfig(width_px=64, height_px=64)), seed=3)
    labelled = one.replace(force_labels="extrapolated")
    assert "force_labels" not in one.to_json() and DatasetConfig.from_json(labelled.to_json()) == labelled
    assert generate_config(build_parser().parse_args(["generate", "out", "--force-labels", "extrapolated"])) == DatasetConfig(force_labels="extrapolated")
    with pytest.raises(ValueError, match="force_labels must be one of"):
        one.replace(force_labels="converged")
    with pytest.raises(ValueError, match="fixed nu"):
        labelled.replace(nu_range=(0.25, 0.35))
    plain = generate(tmp_path / "mesh", one, workers=1, progress=False)
    index = generate(tmp_path / "extrapolated", labelled, workers=1, progress=False)
    with pytest.raises(ValueError, match="only extrapolated labels"):
        force_label_table(tmp_path / "mesh")
    assert "label_over_mesh" not in plain and (index[["sample", "E_pa"]].to_numpy() == plain[["sample", "E_pa"]].to_numpy()).all()
    row = force_label_table(tmp_path / "extrapolated").iloc[0]
    store = DatasetFolder(tmp_path / "extrapolated")
    g_mesh = grasp_response(SimObject("rectangle", store.mesh("rectangle")), store.grasps("rectangle")[0], 0.3, one.squeeze, cache_dir=None)
    assert row.g_mesh_n_per_pa == pytest.approx(g_mesh.force_n(1.0, one.squeeze.squeeze_m).mean(), rel=1e-9)
    with store.open_shard(index.shard[0]) as f:
        coarse, fine = f.attrs["label_forces_n_per_pa"]
        assert list(f.attrs["label_sizes_m"]) == pytest.approx([2e-3, 2e-3 / np.sqrt(2)], rel=1e-9)
    assert row.g_label_n_per_pa == pytest.approx(fixed_order_extrapolation(coarse, fine, np.sqrt(2), EXTRAPOLATION_ORDER), rel=1e-12)
    assert row.label_over_mesh == pytest.approx(row.g_label_n_per_pa / row.g_mesh_n_per_pa, rel=1e-12)
    assert 0.8 < row.label_over_mesh < 1.25 and row.label_uncalibrated == ""  # notebook 05's full run: 0.87-1.21 over 50 rectangle grasps
    assert (index.label_over_mesh == row.label_over_mesh).all()
    ratio = (index.static_force_n / plain.static_force_n).to_numpy()
    # the whole curve is scaled; the squeeze reached moves a little with the force (the drives' compliance)
    assert np.abs(ratio / row.label_over_mesh - 1).max() < 0.03
    from ymlab.analysis import fem_force_per_pa

    g_labels = fem_force_per_pa(tmp_path / "extrapolated", index, 0.3)  # a model-based estimator sees the labels' physics
    assert g_labels == pytest.approx((index.static_force_n / index.E_pa).to_numpy(), rel=1e-9)
    assert fem_force_per_pa(tmp_path / "extrapolated", index, 0.3, mesh_only=True) == pytest.approx(g_labels / row.label_over_mesh, rel=1e-12)
    d_plain, d_label = DatasetFolder(tmp_path / "mesh").depth_pair_m(0, plain), store.depth_pair_m(0, index)
    assert np.array_equal(d_plain[0], d_label[0])  # the initial image: the same mesh before any force
    # the shard records the reference's version its labels were made with (the box has creases: version 3's)
    import h5py

    from ymlab.references import EXTRAPOLATION_VERSION

    assert row.label_version == EXTRAPOLATION_VERSION == 3
    with h5py.File(store.shard_path(index.shard[0]), "r+") as f:
        f.attrs["label_version"] = 2
    store.record_checksum(index.shard[0])  # as if made so: a valid shard of an older ymlab
    # a finished dataset is not relabelled, so nothing is mixed: resuming it is accepted (the check guards new shards)
    assert generate(tmp_path / "extrapolated", labelled, workers=1, progress=False) is not None
    assert force_label_table(tmp_path / "extrapolated").label_version.tolist() == [2]


@pytest.mark.slow
def test_resuming_is_refused_where_new_labels_would_sit_beside_labels_of_another_reference_version(tmp_path):
    """An extrapolated-label dataset stopped after one of a rectangle's two shards: resuming it adds a shard labelled
    with today's reference (version 3, the box's edges kept), so a shard made with another version is refused,
    counted and named; one without ``label_version`` is version 2 if it records its flat tetrahedra, else 1."""
    import h5py

    from ymlab.dataset import shard_label_version

    config = DatasetConfig(objects=("rectangle",), samples_per_object=2, grasps_per_object=2, force_labels="extrapolated",
                           squeeze=SqueezeConfig(camera=CameraConfig(width_px=32, height_px=32)), seed=5)
    folder = tmp_path / "stopped"
    assert generate(folder, config, workers=1, progress=False, max_shards=1) is None
    shard = next((folder / "shards").iterdir())
    for edit, version in (({"label_version": 2}, 2), ({"label_version": None}, 2), ({"label_flat_tets": None}, 1)):
        with h5py.File(shard, "r+") as f:
            for k, v in edit.items():
                if v is None:
                    del f.attrs[k]
                else:
                    f.attrs[k] = v
            assert shard_label_version(f.attrs) == version
        DatasetFolder(folder).record_checksum(shard.name)  # as if made so: a valid shard of an older ymlab
        with pytest.raises(ValueError, match=rf"1 of rectangle's shards \(e\.g\. {shard.name}\) have force labels made with the "
                                             rf"reference's extrapolation version {version},.* version 3"):
            generate(folder, config, workers=1, progress=False)
    with h5py.File(shard, "r+") as f:
        f.attrs["label_version"] = 3
    DatasetFolder(folder).record_checksum(shard.name)
    assert generate(folder, config, workers=1, progress=False, max_shards=0) is None  # today's version: accepted
    assert shard_label_version({"force_labels": "mesh"}) is None


def test_label_versions_by_surface_keyed_by_the_datasets_object_names(tmp_path):
    """A surface with creases (the box; a user's box mesh file, keyed by its stem) is labelled with version 3, a
    smooth one (the lemon) with version 2, whose values the crease change left as they were; a mesh file that is
    gone is named."""
    import trimesh

    from ymlab.dataset import label_versions

    trimesh.creation.box(extents=(40.0, 30.0, 20.0)).export(tmp_path / "my_box.obj")
    config = DatasetConfig(objects=(str(tmp_path / "my_box.obj"), "lemon"), object_scale=1e-3, force_labels="extrapolated")
    assert label_versions(config) == {"my_box": 3, "lemon": 2}
    assert label_versions(config, ["lemon"]) == {"lemon": 2}
    assert label_versions(config.replace(force_labels="mesh")) == {}
    (tmp_path / "my_box.obj").unlink()
    with pytest.raises(ValueError, match="my_box: its surface .*my_box.obj.* is needed"):
        label_versions(config)
