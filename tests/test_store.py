"""The dataset folder's one owner, atomic writes, the cache policy and the cache's location."""
import os
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from ymlab.store import DatasetFolder, atomic_path, is_temporary, read_cache_entry


def test_atomic_path_renames_on_success_and_cleans_up_on_failure(tmp_path):
    target = tmp_path / "table.csv"
    with atomic_path(target) as tmp:
        assert is_temporary(tmp) and tmp.parent == tmp_path and tmp.suffix == ".csv"
        tmp.write_text("a\n1\n")
    assert target.read_text() == "a\n1\n"
    with pytest.raises(RuntimeError, match="disk full"):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("disk full")
    assert target.read_text() == "a\n1\n" and sorted(p.name for p in tmp_path.iterdir()) == ["table.csv"]


def test_damaged_cache_entry_is_recomputed_with_a_warning(tmp_path):
    from ymlab.meshes import ftetwild_cache_key, tetrahedralize

    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.02)
    first = tetrahedralize(sphere, edge_length_r=0.3, cache_dir=tmp_path)
    entry = tmp_path / f"{ftetwild_cache_key(sphere, edge_length_r=0.3)}.npz"
    assert entry.exists()
    entry.write_bytes(b"not a mesh")
    with pytest.warns(RuntimeWarning, match="damaged cache entry"):
        again = tetrahedralize(sphere, edge_length_r=0.3, cache_dir=tmp_path)
    assert again.volumes.sum() == pytest.approx(first.volumes.sum(), rel=0.02)
    assert read_cache_entry(tmp_path / "absent.npz", np.load) is None


def test_cache_root_moves_with_YMLAB_CACHE(tmp_path):
    code = "import ymlab.meshes, ymlab.simulation, ymlab.store as s; print(s.CACHE_ROOT, ymlab.meshes.DEFAULT_CACHE, ymlab.simulation.RESPONSE_CACHE)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**os.environ, "YMLAB_CACHE": str(tmp_path / "c")}).stdout.split()
    assert out == [str(tmp_path / "c"), str(tmp_path / "c" / "tetmesh"), str(tmp_path / "c" / "responses")]


def test_dataset_folder_reads_what_generate_wrote(tiny_dataset):
    store = DatasetFolder(tiny_dataset)
    config, index = store.config(), store.index()
    assert len(index) == config.n_samples and config.objects == ("lemon", "orange")
    row = index.iloc[3]
    d0, d1 = store.depth_pair_m(int(row["sample"]), index)
    raw = store.shard_arrays(row.shard)
    assert d0.dtype == np.float32 and d0.shape == (64, 64)
    np.testing.assert_array_equal(d1, raw["depth_final"][int(row.row)].astype(np.float32) * np.float32(config.depth_resolution_m))
    assert 0.03 < np.median(d0[d0 > 0]) < 0.07  # the camera is 5 cm from the contact
    assert store.shard_scalars(row.shard)["sample"].tolist() == index[index.shard == row.shard]["sample"].tolist()


def test_dataset_folder_names_what_is_wrong(tmp_path, tiny_dataset):
    with pytest.raises(FileNotFoundError, match="dataset.json: not a ymlab dataset folder"):
        DatasetFolder(tmp_path).config()
    with pytest.raises(FileNotFoundError, match="index.csv: no index"):
        DatasetFolder(tmp_path).index()
    (tmp_path / "shards").mkdir()
    (tmp_path / "shards" / "lemon_g000.h5").write_bytes(b"\x89HDF\r\n" + b"0" * 100)
    with pytest.raises(ValueError, match=r"lemon_g000.h5: corrupt or truncated shard"):
        DatasetFolder(tmp_path).shard_arrays("lemon_g000")


def test_lock_refuses_a_file_and_is_released_with_its_holder(tmp_path):
    from ymlab.store import LOCK, FolderLocked

    (tmp_path / "f").write_text("x")
    with pytest.raises(ValueError, match="is a file, not a dataset folder"):
        with DatasetFolder(tmp_path / "f").lock():
            pass
    folder = DatasetFolder(tmp_path / "ds")
    with folder.lock():
        assert (tmp_path / "ds" / LOCK).read_text().split()[0] == str(os.getpid())
        with pytest.raises(FolderLocked, match=f"PID {os.getpid()}"):  # a second holder, even in this process
            with folder.lock():
                pass
    assert not (tmp_path / "ds" / LOCK).exists()
    (tmp_path / "ds" / LOCK).write_text("999999999 elsewhere")  # a file left by a killed run holds no lock
    with folder.lock():
        pass
