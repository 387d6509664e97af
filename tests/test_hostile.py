"""What a careless or hostile user does to a dataset, a training run and the command line: every case here once
gave a confident answer or a crash, and must now be refused in one line that names what is wrong."""
import json
import shutil

import numpy as np
import pandas as pd
import pytest
import trimesh

from ymlab.__main__ import main
from ymlab.dataset import DatasetConfig, config_differences, generate, load_index
from ymlab.estimate import estimate, read_depth, read_force
from ymlab.grasps import GraspSamplerConfig, check_fits_gripper, minimum_width_m, sample_grasps
from ymlab.objects import load_object
from ymlab.simulation import CameraConfig, SqueezeConfig
from ymlab.store import DatasetFolder, DiskFull, arrays_sha256
from ymlab.training import evaluate, preset, run_status, train


@pytest.fixture(scope="module")
def run(tiny_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("hostile") / "cpu"
    train(tiny_dataset, preset("cpu", epochs=1, image_size=32), out, progress=False)
    return out


@pytest.fixture
def copy_of(tmp_path):
    def copy(folder):
        dst = tmp_path / folder.name
        shutil.copytree(folder, dst)
        return dst

    return copy


def _measurement(folder, tmp_path, row=3):
    index = load_index(folder)
    d0, d1 = DatasetFolder(folder).depth_pair_m(int(index.iloc[row]["sample"]), index)
    np.save(tmp_path / "d0.npy", d0)
    np.save(tmp_path / "d1.npy", d1)
    r = index.iloc[row]
    return dict(depth_initial=tmp_path / "d0.npy", depth_final=tmp_path / "d1.npy", force=float(r.force_n),
                distance_final_m=float(r.distance_final_m), distance_initial_m=float(r.distance_initial_m))


# ------------------------------------------------------------------------------------------ the index
def test_an_edited_index_is_refused_by_verify_by_reading_and_by_train(tiny_dataset, copy_of, tmp_path, capsys):
    folder = copy_of(tiny_dataset)
    assert main(["verify", str(folder)]) == 0
    index = pd.read_csv(folder / "index.csv")
    index.loc[4, "E_pa"] /= 10  # one label made ten times smaller
    index.to_csv(folder / "index.csv", index=False, float_format="%.17g")
    capsys.readouterr()
    assert main(["verify", str(folder)]) == 2
    err = capsys.readouterr().err
    assert "index.csv: edited after it was written" in err and err.count("\n") == 1
    with pytest.raises(ValueError, match="edited after it was written"):
        load_index(folder)
    with pytest.raises(ValueError, match="edited after it was written"):
        train(folder, preset("cpu", epochs=1, image_size=32), tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()


def test_an_edited_index_without_its_checksum_is_caught_against_the_shards(tiny_dataset, copy_of, capsys):
    """A folder whose index was written before it had a checksum (or whose checksum line was removed): every row is
    compared with the shard's own values."""
    folder = copy_of(tiny_dataset)
    sums = (folder / "checksums.sha256").read_text().splitlines()
    (folder / "checksums.sha256").write_text("".join(line + "\n" for line in sums if not line.endswith("  index.csv")))
    index = pd.read_csv(folder / "index.csv")
    sample = int(index.loc[7, "sample"])
    index.loc[7, "force_n"] *= 1.5
    index.to_csv(folder / "index.csv", index=False, float_format="%.17g")
    assert main(["verify", str(folder)]) == 2
    err = capsys.readouterr().err
    assert f"sample {sample}'s force_n" in err and "rebuilds it from the shards" in err


def test_generate_rebuilds_an_edited_index_from_the_shards(tiny_dataset, copy_of):
    folder = copy_of(tiny_dataset)
    before = (folder / "index.csv").read_bytes()
    index = pd.read_csv(folder / "index.csv")
    index.loc[0, "E_pa"] = 1.0
    index.to_csv(folder / "index.csv", index=False, float_format="%.17g")
    generate(folder, DatasetFolder(folder).config(), workers=1, progress=False)
    assert (folder / "index.csv").read_bytes() == before
    assert DatasetFolder(folder).verify() > 0


# ------------------------------------------------------------------------------------------ checksums
def test_a_damaged_shard_is_not_recorded_when_its_checksum_is_gone(tiny_dataset, copy_of):
    """Deleting checksums.sha256 and resuming once recorded a tampered shard's hash; the shard's own digest of its
    arrays now names it first."""
    import h5py

    folder = copy_of(tiny_dataset)
    shard = sorted((folder / "shards").glob("*.h5"))[0]
    with h5py.File(shard, "r+") as f:
        assert f.attrs["arrays_sha256"] == arrays_sha256({k: f[k][()] for k in f.keys()})
        f["E_pa"][0] = f["E_pa"][0] * 2
    (folder / "checksums.sha256").unlink()
    with pytest.raises(ValueError, match=f"{shard.name}: damaged shard .*arrays' SHA-256"):
        generate(folder, DatasetFolder(folder).config(), workers=1, progress=False)
    assert not (folder / "checksums.sha256").exists() or shard.name not in (folder / "checksums.sha256").read_text()


def test_shards_record_the_full_digests_of_their_mesh_and_grasp(tiny_dataset):
    attrs = DatasetFolder(tiny_dataset).shard_attrs(sorted((tiny_dataset / "shards").glob("*.h5"))[0].name)
    assert len(attrs["mesh_sha256"]) == 64 and len(attrs["grasp_sha256"]) == 64


# ------------------------------------------------------------------------------------------ evaluate's conventions
@pytest.mark.parametrize("squeeze, fov, name", [(0.005, 45.0, "squeeze"), (0.003, 60.0, "field of view")])
def test_evaluate_refuses_a_dataset_of_another_squeeze_or_field_of_view(tiny_dataset, run, tmp_path, squeeze, fov, name, capsys):
    folder = tmp_path / "other"
    base = DatasetFolder(tiny_dataset).config().squeeze
    camera = CameraConfig(width_px=64, height_px=64, fovy_deg=fov)
    generate(folder, DatasetConfig(objects=("lemon",), samples_per_object=2, grasps_per_object=1, seed=4,
                                   squeeze=SqueezeConfig(squeeze_m=squeeze, camera=camera)), workers=1, progress=False)
    assert DatasetFolder(folder).config().squeeze.camera.r_m == base.camera.r_m  # the camera distance is the model's
    with pytest.raises(ValueError, match=name):
        evaluate(run, folder)
    assert main(["evaluate", str(run), str(folder)]) == 2
    assert name in capsys.readouterr().err


# ------------------------------------------------------------------------------------------ unfinished training
def test_a_model_of_an_unfinished_training_is_never_in_distribution(tiny_dataset, run, tmp_path, capsys):
    stopped = tmp_path / "stopped"
    train(tiny_dataset, preset("cpu", epochs=2, image_size=32), stopped, progress=False, stop_after_epochs=1)
    assert run_status(stopped) == {"epochs_done": 1, "epochs": 2, "finished": False}
    assert run_status(run) == {"epochs_done": 1, "epochs": 1, "finished": True}
    killed = tmp_path / "killed"  # killed after its first best.pt: no progress file, no history, no predictions
    killed.mkdir()
    for name in ("best.pt", "config.json"):
        shutil.copy(run / name, killed / name)
    assert run_status(killed)["finished"] is False
    m = _measurement(tiny_dataset, tmp_path)
    for folder, said in ((stopped, "1 of 2 epochs"), (killed, "an unknown number of its 1 epochs")):
        r = estimate(folder, **m)
        assert r["out_of_distribution"] and any("training is unfinished" in w and said in w for w in r["warnings"])
        with pytest.warns(RuntimeWarning, match="training is unfinished"):
            evaluate(folder, tiny_dataset)
        capsys.readouterr()
        assert main(["evaluate", str(folder), str(tiny_dataset)]) == 3
        out = capsys.readouterr()
        assert json.loads(out.out)["training_finished"] is False and "unfinished" in out.err
    assert not estimate(run, **m)["warnings"] or all("unfinished" not in w for w in estimate(run, **m)["warnings"])


def test_training_resumes_to_more_epochs_at_a_constant_rate_and_names_what_differs_otherwise(tiny_dataset, tmp_path):
    cfg = preset("cpu", epochs=1, image_size=32, lr_schedule="constant")
    out = tmp_path / "run"
    train(tiny_dataset, cfg, out, progress=False)
    r = train(tiny_dataset, cfg.replace(epochs=2), out, progress=False)  # 1 → 2 epochs: carried on, not refused
    assert len(r.history) == 2 and run_status(out)["finished"]
    with pytest.raises(ValueError, match=r"another training configuration \(lr 0.002 there, 0.001 here\)"):
        train(tiny_dataset, cfg.replace(epochs=2, lr=1e-3), out, progress=False)
    cosine = tmp_path / "cosine"
    train(tiny_dataset, preset("cpu", epochs=1, image_size=32), cosine, progress=False)
    with pytest.raises(ValueError, match="epochs 1 there, 2 here.*cosine schedule"):
        train(tiny_dataset, preset("cpu", epochs=2, image_size=32), cosine, progress=False)


# ------------------------------------------------------------------------------------------ no validation data
def test_training_without_validation_samples_is_refused_and_no_result_holds_a_bare_nan(tmp_path, capsys):
    folder = tmp_path / "two"
    generate(folder, DatasetConfig(objects=("lemon",), samples_per_object=2, grasps_per_object=1,
                                   squeeze=SqueezeConfig(camera=CameraConfig(width_px=32, height_px=32)), seed=5), workers=1, progress=False)
    with pytest.raises(ValueError, match="leaves no validation samples"):
        train(folder, preset("cpu", epochs=1, image_size=32), tmp_path / "run", progress=False)
    assert main(["train", str(folder), "--epochs", "1", "--image-size", "32", "--out", str(tmp_path / "cli")]) == 2
    assert "no validation samples" in capsys.readouterr().err and not (tmp_path / "cli").exists()


def test_json_lines_never_hold_a_bare_nan(capsys):
    from ymlab.__main__ import _print_json

    _print_json({"a": float("nan"), "b": [1.0, float("inf")], "c": {"d": np.float64("nan")}})
    assert json.loads(capsys.readouterr().out) == {"a": None, "b": [1.0, None], "c": {"d": None}}


# ------------------------------------------------------------------------------------------ a full disk
def test_a_full_disk_ends_generate_in_one_line_and_resumes(tmp_path, monkeypatch, capsys):
    import shutil as sh

    real = sh.disk_usage
    monkeypatch.setattr("shutil.disk_usage", lambda p: real(p)._replace(free=(1 << 20) + 100_000))  # 1.1 MB left
    folder = tmp_path / "full"
    args = ["generate", str(folder), "--objects", "lemon", "--samples-per-object", "2", "--grasps-per-object", "1", "--image-size", "256",
            "--workers", "1"]
    assert main(args) == 2
    err = capsys.readouterr().err
    last = err.rstrip("\n").split("\n")[-1]  # after the progress bar: the error, in one line
    assert err.count("error:") == 1 and last.split("\r")[-1].startswith("error: ")
    assert "the disk is full" in last and "MB free" in last and "rerun generate" in last
    assert not list((folder / "shards").glob("*.h5"))
    monkeypatch.setattr("shutil.disk_usage", real)
    assert main(args) == 0  # with space again, the same run resumes


def test_disk_full_is_a_one_line_value_error():
    assert issubclass(DiskFull, ValueError)


# ------------------------------------------------------------------------------------------ too big for the gripper
def test_an_object_too_wide_for_the_gripper_is_refused_at_once(tmp_path, capsys):
    ball = trimesh.creation.icosphere(subdivisions=3, radius=0.06)  # 12 cm: the gripper opens 8.5 cm
    path = tmp_path / "ball.stl"
    ball.export(path)
    # a lower bound on the width (12 cm in every direction), short of it by at most the diameter times the sampling angle
    assert 0.105 <= minimum_width_m(ball) <= 0.12  # the icosphere is a little under 12 cm across its facets
    box = trimesh.creation.box((0.03, 0.05, 0.07))  # narrowest across its 3 cm side, a hull facet's normal
    assert minimum_width_m(box) <= 0.03 + 1e-12 and minimum_width_m(box) >= 0.03 - float(np.linalg.norm(box.extents)) * (4 * np.pi / 4000) ** 0.5
    with pytest.raises(ValueError, match="wide in every direction.*no grasp can hold it"):
        sample_grasps(ball, "ball", GraspSamplerConfig(n_grasps=2))
    assert main(["grasps", str(path), "-n", "2", "--out", str(tmp_path / "g.h5")]) == 2
    assert not (tmp_path / "g.h5").exists()
    folder = tmp_path / "data"
    assert main(["generate", str(folder), "--objects", str(path), "--samples-per-object", "2", "--grasps-per-object", "1"]) == 2
    assert "no grasp can hold it" in capsys.readouterr().err
    assert not folder.exists()  # nothing left behind: the folder can take another configuration
    check_fits_gripper(trimesh.creation.icosphere(subdivisions=3, radius=0.03), 0.08)  # a 6 cm ball fits


def test_squeeze_refuses_a_gap_wider_than_the_gripper_opens(tmp_path, capsys):
    path = tmp_path / "ball.stl"
    trimesh.creation.icosphere(subdivisions=2, radius=0.06).export(path)
    assert main(["squeeze", str(path), "--steps", "1", "--edge-length-r", "0.1"]) == 2
    assert "wider than the gripper opens" in capsys.readouterr().err


# ------------------------------------------------------------------------------------------ messages that name what is wrong
def test_depth_images_are_refused_with_the_reason(tmp_path):
    with pytest.raises(ValueError, match="7×7 depth image; it must be at least 8 pixels a side"):
        read_depth(np.full((7, 7), 0.1))
    d = np.full((16, 16), 0.1)
    d[3, 3] = -0.1
    with pytest.raises(ValueError, match="1 negative depths"):
        read_depth(d)


def test_force_traces_are_refused_with_the_reason(tmp_path):
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    with pytest.raises(ValueError, match="empty.csv is empty"):
        read_force(empty)
    ms = tmp_path / "ms.csv"  # time in milliseconds: a 1 kHz trace read as 1 Hz
    t = np.arange(200) * 1.0
    ms.write_text("time_s,force_n\n" + "".join(f"{a},{1.0}\n" for a in t))
    with pytest.raises(ValueError, match="ms.csv is sampled at 1 Hz.*in seconds \\(not milliseconds\\)"):
        read_force(ms)


def test_estimate_names_the_tactile_option_and_refuses_the_same_model_twice(tiny_dataset, run, tmp_path):
    m = _measurement(tiny_dataset, tmp_path)
    with pytest.raises(FileNotFoundError, match="tactile: no such file"):
        estimate(run, **m, tactile=tmp_path / "missing.npy")
    np.save(tmp_path / "obj.npy", np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(ValueError, match="tactile: .*obj.npy is not a plain .npy"):
        estimate(run, **m, tactile=tmp_path / "obj.npy")
    with pytest.raises(ValueError, match="the same training folder is given twice"):
        estimate([run, run], **m)
    same = estimate(run, **{**m, "depth_final": m["depth_initial"]})
    assert any("identical to depth_initial" in w for w in same["warnings"]) and same["out_of_distribution"]


def test_verify_names_a_missing_folder(tmp_path, capsys):
    assert main(["verify", str(tmp_path / "nowhere")]) == 2
    assert "no such dataset folder" in capsys.readouterr().err


def test_a_changed_dataset_configuration_names_the_field(tiny_dataset):
    config = DatasetFolder(tiny_dataset).config()
    other = config.replace(samples_per_object=13, squeeze=config.squeeze.__class__(**{**config.squeeze.__dict__, "squeeze_m": 0.005}))
    said = config_differences(config, other)
    assert "samples_per_object 12 there, 13 here" in said and "squeeze.squeeze_m 0.003 there, 0.005 here" in said
    with pytest.raises(ValueError, match="another configuration \\(samples_per_object 12 there, 13 here"):
        generate(tiny_dataset, config.replace(samples_per_object=13), workers=1, progress=False)


@pytest.mark.parametrize("size", [1, 7])
def test_train_refuses_images_under_8_pixels(size):
    with pytest.raises(ValueError, match="at least 8 pixels"):
        preset("cpu", image_size=size)


def test_mesh_files_a_nan_vertex_a_negative_scale_and_a_unit_are_named(tmp_path):
    box = trimesh.creation.box((0.03, 0.03, 0.03))
    path = tmp_path / "box.obj"
    box.export(path)
    with pytest.raises(ValueError, match="scale to metres .* positive finite factor, got -0.001"):
        load_object(path, scale=-1e-3)
    text = path.read_text().splitlines()
    first_v = next(i for i, line in enumerate(text) if line.startswith("v "))
    text[first_v] = "v nan 0 0"
    bad = tmp_path / "nan.obj"
    bad.write_text("\n".join(text) + "\n")
    with pytest.raises(ValueError, match="1 vertex/vertices contain NaN"):
        load_object(bad)
    mm = tmp_path / "mm.obj"
    trimesh.creation.box((30.0, 30.0, 30.0)).export(mm)
    with pytest.raises(ValueError, match="--scale 1e-3"):
        load_object(mm)


def test_a_mesh_file_stem_in_another_script_is_accepted(tmp_path):
    path = tmp_path / "kürbis.stl"
    trimesh.creation.icosphere(subdivisions=2, radius=0.02).export(path)
    assert DatasetConfig(objects=(str(path),)).object_names == ("kürbis",)


def test_a_surface_too_fine_for_ftetwild_is_refused_at_once_with_the_remedy():
    from ymlab.meshes import MAX_FTETWILD_FACES, tetrahedralize

    ball = trimesh.creation.icosphere(subdivisions=7, radius=0.03)  # 327,680 triangles
    assert len(ball.faces) > MAX_FTETWILD_FACES
    with pytest.raises(ValueError, match="327,680 triangles.*simplify it below 100,000"):
        tetrahedralize(ball, cache_dir=None)


# ------------------------------------------------------------------------------------------ a second hostile run
def test_a_training_is_not_carried_on_with_another_dataset(tiny_dataset, tmp_path):
    other = tmp_path / "other"
    generate(other, DatasetConfig(objects=("lemon",), samples_per_object=6, grasps_per_object=2,
                                  squeeze=SqueezeConfig(camera=CameraConfig(width_px=64, height_px=64)), seed=9), workers=1, progress=False)
    out = tmp_path / "run"
    train(tiny_dataset, preset("cpu", epochs=2, image_size=32), out, progress=False, stop_after_epochs=1)
    with pytest.raises(ValueError, match="began training on another dataset"):
        train(other, preset("cpu", epochs=2, image_size=32), out, progress=False)
    assert run_status(out)["epochs_done"] == 1


def test_a_hand_edited_dataset_json_is_refused_against_its_shards(tiny_dataset, copy_of, run, tmp_path, capsys):
    folder = copy_of(tiny_dataset)
    meta = json.loads((folder / "dataset.json").read_text())
    meta["config"]["E_range_pa"] = [1e4, 1e6]  # still a valid configuration, but not the one the shards were made with
    (folder / "dataset.json").write_text(json.dumps(meta))
    assert main(["verify", str(folder)]) == 2
    assert "is not the one" in capsys.readouterr().err
    with pytest.raises(ValueError, match="was dataset.json edited"):
        train(folder, preset("cpu", epochs=1, image_size=32), tmp_path / "t", progress=False)
    (folder / "dataset.json").write_text("{")
    assert main(["verify", str(folder)]) == 2 and "dataset.json: not valid JSON" in capsys.readouterr().err


def test_evaluate_refuses_a_shard_swapped_in_from_another_dataset(tiny_dataset, copy_of, run, tmp_path):
    folder = copy_of(tiny_dataset)
    shard = sorted((folder / "shards").glob("*.h5"))[0]
    data = bytearray(shard.read_bytes())
    data[-100] ^= 0xFF  # any other bytes under the shard's name
    shard.write_bytes(bytes(data))
    with pytest.raises(ValueError, match=f"{shard.name}: damaged shard"):
        evaluate(run, folder)


def test_an_edited_or_damaged_run_is_refused_naming_the_file(tiny_dataset, run, tmp_path):
    m = _measurement(tiny_dataset, tmp_path)
    edited = tmp_path / "edited"
    shutil.copytree(run, edited)
    meta = json.loads((edited / "config.json").read_text())
    meta["normalizer"]["log_g_mean"] += 1.0
    (edited / "config.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="config.json: changed after the training finished"):
        estimate(edited, **m)
    broken = tmp_path / "broken"
    shutil.copytree(run, broken)
    (broken / "run.sha256").unlink()  # as a run made before its files were recorded
    (broken / "config.json").write_text("{")
    with pytest.raises(ValueError, match="config.json: not valid JSON"):
        evaluate(broken, tiny_dataset)
    shutil.copy(run / "config.json", broken / "config.json")
    (broken / "best.pt").write_bytes(b"")
    with pytest.raises(ValueError, match="best.pt: not a readable model"):
        estimate(broken, **m)


def test_more_grasps_than_samples_is_refused():
    with pytest.raises(ValueError, match="2 grasp\\(s\\) per object would get no sample"):
        DatasetConfig(samples_per_object=1, grasps_per_object=3)


def test_force_csvs_with_a_bom_opposite_pads_or_too_few_rows(tmp_path):
    t = np.arange(400) / 1000.0
    bom = tmp_path / "bom.csv"
    bom.write_text("\ufefftime_s,force_n\n" + "".join(f"{a},2.0\n" for a in t), encoding="utf-8")
    assert read_force(bom) == pytest.approx(2.0, rel=1e-6)
    signs = tmp_path / "signs.csv"
    signs.write_text("time_s,pad0_n,pad1_n\n" + "".join(f"{a},2.0,-2.0\n" for a in t))
    with pytest.raises(ValueError, match="opposite signs"):
        read_force(signs)
    short = tmp_path / "short.csv"
    short.write_text("time_s,force_n\n" + "".join(f"{a},2.0\n" for a in t[:30]))
    with pytest.raises(ValueError, match="force: .*short.csv: averaging window"):
        read_force(short)


def test_a_mesh_of_two_bodies_and_an_output_that_is_a_file(tmp_path, tiny_dataset):
    two = trimesh.util.concatenate([trimesh.creation.icosphere(radius=0.02), trimesh.creation.icosphere(radius=0.02).apply_translation((0.1, 0, 0))])
    two.export(tmp_path / "two.obj")
    with pytest.raises(ValueError, match="2 separate bodies"):
        load_object(tmp_path / "two.obj")
    (tmp_path / "afile").write_text("x")
    with pytest.raises(ValueError, match="a file, not a training folder"):
        train(tiny_dataset, preset("cpu", epochs=1, image_size=32), tmp_path / "afile", progress=False)


def test_squeeze_warns_beyond_small_strain(capsys):
    assert main(["squeeze", "rectangle", "--squeeze", "0.012", "--steps", "2", "--friction", "0"]) == 0
    assert "beyond the 10% where the linear model's small strains hold" in capsys.readouterr().err
    assert main(["squeeze", "rectangle", "--squeeze", "0.002", "--steps", "2", "--friction", "0"]) == 0
    assert "small strains" not in capsys.readouterr().err
