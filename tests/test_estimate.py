"""Estimating E from measurements: the same answer as the training run's predictions, and clear errors."""
import numpy as np
import pandas as pd
import pytest
from PIL import Image

from ymlab.dataset import load_index
from ymlab.estimate import estimate
from ymlab.store import DatasetFolder
from ymlab.training import preset, train


@pytest.fixture(scope="module")
def trained(tiny_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("model") / "cpu"
    train(tiny_dataset, preset("cpu", epochs=1, image_size=32), out, progress=False)
    return out


@pytest.fixture(scope="module")
def measurement(tiny_dataset, tmp_path_factory):
    folder = tmp_path_factory.mktemp("meas")
    index = load_index(tiny_dataset)
    row = index.iloc[5]
    d0, d1 = DatasetFolder(tiny_dataset).depth_pair_m(int(row["sample"]), index)
    np.save(folder / "d0.npy", d0)
    np.save(folder / "d1.npy", d1)
    for name, d in (("d0.png", d0), ("d1.png", d1)):
        Image.fromarray(np.round(d * 1000).astype(np.uint16)).save(folder / name)
    t = np.arange(600) / 1000.0
    rng = np.random.default_rng(0)
    trace = pd.DataFrame({"time_s": t, "pad0_n": row.force_n + 0.02 * rng.standard_normal(600), "pad1_n": row.force_n + 0.02 * rng.standard_normal(600)})
    trace.to_csv(folder / "force.csv", index=False)
    return folder, row


def test_estimate_matches_the_model_on_a_dataset_sample(trained, measurement):
    folder, row = measurement
    pred = pd.read_csv(trained / "predictions.csv").set_index("sample").loc[int(row["sample"]), "E_pred_pa"]
    r = estimate(trained, folder / "d0.npy", folder / "d1.npy", row.force_n, row.distance_final_m, row.distance_initial_m)
    assert r["E_pa"] == pytest.approx(pred, rel=1e-5)
    from_png = estimate(trained, folder / "d0.png", folder / "d1.png", row.force_n, row.distance_final_m, row.distance_initial_m)
    assert np.isfinite(from_png["E_pa"]) and from_png["E_pa"] > 0  # 1 mm steps of a PNG are coarser than the dataset's
    from_trace = estimate(trained, folder / "d0.npy", folder / "d1.npy", folder / "force.csv", row.distance_final_m, row.distance_initial_m)
    assert from_trace["force_n"] == pytest.approx(row.force_n, rel=5e-3)


def test_png_round_trip_at_the_camera_noise(trained, tiny_dataset, measurement, tmp_path):
    """A depth image as the D405-like camera gives it (noise σ = c·z², 0.1 mm steps; no minimum range, the tiny
    dataset's camera is at 5 cm) survives a 16-bit PNG at 0.1 mm per count exactly, and the estimate with it;
    a PNG in millimetres rounds the depth by ten times the camera's noise."""
    from ymlab.__main__ import main
    from ymlab.estimate import read_depth, save_depth_png
    from ymlab.sensors import camera_depth, sensor_noise

    folder, row = measurement
    noise = sensor_noise("robot_close", 0)
    rng = np.random.default_rng(3)
    d0, d1 = (camera_depth(np.load(folder / f"{k}.npy"), noise, rng) for k in ("d0", "d1"))
    seen = d0 > 0
    sigma = noise.depth_sigma_z2_per_m * float(np.median(d0[seen])) ** 2
    assert 1e-5 < sigma < 5e-5  # 0.025 mm at the thesis's 5 cm
    for name, d in (("c0", d0), ("c1", d1)):
        save_depth_png(d, tmp_path / f"{name}.png", unit_m=1e-4)
        save_depth_png(d, tmp_path / f"{name}_mm.png")
    back = read_depth(tmp_path / "c0.png", unit_m=1e-4)
    assert np.abs(back - d0).max() < 1e-7  # the camera's own 0.1 mm steps: nothing lost
    mm = read_depth(tmp_path / "c0_mm.png")
    assert np.sqrt(np.mean((mm[seen] - d0[seen]) ** 2)) > 5 * sigma  # 1 mm rounding: ~0.29 mm RMS
    args = (row.force_n, row.distance_final_m, row.distance_initial_m)
    direct = estimate(trained, d0, d1, *args)["E_pa"]
    assert estimate(trained, tmp_path / "c0.png", tmp_path / "c1.png", *args, depth_unit_m=1e-4)["E_pa"] == pytest.approx(direct, rel=1e-6)
    assert main(["estimate", "--model", str(trained), "--depth-initial", str(tmp_path / "c0.png"), "--depth-final", str(tmp_path / "c1.png"),
                 "--force", str(row.force_n), "--distance", str(row.distance_final_m), "--distance-initial", str(row.distance_initial_m),
                 "--depth-unit", "1e-4"]) in (0, 3)
    with pytest.raises(ValueError, match="PNG depth unit must lie in"):
        read_depth(tmp_path / "c0.png", unit_m=0.0)
    with pytest.raises(ValueError, match="under 6.5535 m"):
        save_depth_png(np.full((8, 8), 7.0), tmp_path / "far.png", unit_m=1e-4)


def test_estimate_errors_name_the_input(trained, measurement, tmp_path):
    folder, row = measurement
    args = dict(depth_initial=folder / "d0.npy", depth_final=folder / "d1.npy", force=row.force_n,
                distance_final_m=row.distance_final_m, distance_initial_m=row.distance_initial_m)

    def fails(match, exc=ValueError, **change):
        with pytest.raises(exc, match=match):
            estimate(trained, **{**args, **change})

    fails("depth_initial", FileNotFoundError, depth_initial=tmp_path / "nothing.npy")
    np.save(tmp_path / "mm.npy", np.load(folder / "d0.npy") * 1000)
    fails("depth_initial.*wrong unit", depth_initial=tmp_path / "mm.npy")
    bad = np.load(folder / "d1.npy")
    bad[3, 3] = np.nan
    np.save(tmp_path / "nan.npy", bad)
    fails("depth_final.*NaN", depth_final=tmp_path / "nan.npy")
    np.save(tmp_path / "small.npy", np.load(folder / "d1.npy")[:20])
    fails("depth_final.*shape", depth_final=tmp_path / "small.npy")
    fails("force", force=-1.0)
    fails("distance", distance_final_m=row.distance_initial_m + 0.001)
    fails("distance_initial", distance_initial_m=5.0)
    with pytest.raises(FileNotFoundError, match="model"):
        estimate(tmp_path, **args)


def test_force_csv_is_read_by_its_column_names_never_guessed(tmp_path):
    from ymlab.estimate import read_force

    rng = np.random.default_rng(1)
    n, rate = 600, 1000.0
    pads = {"pad0_n": 4.0 + 0.02 * rng.standard_normal(n), "pad1_n": 6.0 + 0.02 * rng.standard_normal(n)}

    def write(name, columns):
        pd.DataFrame(columns).to_csv(tmp_path / name, index=False)
        return tmp_path / name

    t = {"time_s": np.arange(n) / rate}
    a = read_force(write("a.csv", {**t, **pads}))
    b = read_force(write("b.csv", {**t, "pad1_n": pads["pad1_n"], "pad0_n": pads["pad0_n"]}))  # the pads' order
    assert a == b == pytest.approx(5.0, rel=2e-3)
    assert read_force(write("c.csv", pads), rate_hz=rate) == pytest.approx(a, rel=1e-12)
    assert read_force(write("d.csv", {"force_n": (pads["pad0_n"] + pads["pad1_n"]) / 2}), rate_hz=rate) == pytest.approx(a, rel=1e-12)
    for name, columns, kwargs, match in [
        ("e.csv", {"bottom": pads["pad0_n"], "top": pads["pad1_n"]}, {"rate_hz": rate}, "unknown: \\['bottom', 'top'\\]"),
        ("f.csv", pads, {}, "no time_s column; give the sampling rate"),
        ("g.csv", {"time_s": np.zeros(n), **pads}, {}, "time_s must increase strictly"),
        ("h.csv", {"time_s": np.sort(rng.uniform(0, 0.6, n)), **pads}, {}, "not uniformly sampled"),
        ("i.csv", {**t, **pads}, {"rate_hz": 500.0}, "time_s gives 1000 Hz but the rate given is 500 Hz"),
        ("j.csv", {"force_n": pads["pad0_n"], **pads}, {"rate_hz": rate}, "either force_n or pad0_n/pad1_n"),
    ]:
        with pytest.raises(ValueError, match=match):
            read_force(write(name, columns), **kwargs)


def test_estimate_flags_inputs_outside_the_training_data(trained, measurement, tmp_path):
    import subprocess
    import sys

    folder, row = measurement
    args = dict(depth_initial=folder / "d0.npy", depth_final=folder / "d1.npy", distance_final_m=row.distance_final_m,
                distance_initial_m=row.distance_initial_m)
    from ymlab.training import load_model

    assert estimate(trained, force=row.force_n, **args)["warnings"] == []
    norm = load_model(trained)[1]
    strong = float(np.exp(norm.log_force_mean + 6 * norm.log_force_std))  # 6 training σ above the mean (log scale)
    assert strong < 1000  # still a plausible force: the flag is about the training data, not physics
    far = estimate(trained, force=strong, **args)
    assert len(far["warnings"]) == 1 and far["warnings"][0].startswith("force") and "extrapolates" in far["warnings"][0]
    cmd = [sys.executable, "-m", "ymlab", "estimate", "--model", str(trained), "--depth-initial", str(folder / "d0.npy"),
           "--depth-final", str(folder / "d1.npy"), "--distance", str(row.distance_final_m), "--distance-initial", str(row.distance_initial_m)]
    r = subprocess.run(cmd + ["--force", str(strong)], capture_output=True, text=True)
    assert r.returncode == 3 and r.stderr.startswith("warning: force") and json_line(r.stdout)["warnings"]
    wide = np.zeros((32, 256))
    wide[:, :] = np.load(folder / "d0.npy")[:32, :1].mean() or 0.05
    np.save(tmp_path / "wide.npy", wide)
    with pytest.raises(ValueError, match="32×256 image.*never squashed"):
        estimate(trained, force=row.force_n, **{**args, "depth_initial": tmp_path / "wide.npy", "depth_final": tmp_path / "wide.npy"})


def json_line(stdout):
    import json

    return json.loads(stdout.strip().splitlines()[-1])


def test_estimate_checks_declared_conventions_and_flags_what_training_never_saw(trained, measurement, tmp_path):
    from ymlab.store import DatasetFolder as Folder
    from ymlab.training import load_model, run_conventions

    folder, row = measurement
    args = dict(depth_initial=folder / "d0.npy", depth_final=folder / "d1.npy", force=row.force_n, distance_final_m=row.distance_final_m,
                distance_initial_m=row.distance_initial_m)
    conv = run_conventions(trained)
    import json

    data_cfg = Folder(json.loads((trained / "config.json").read_text())["dataset"]["folder"]).config()
    assert conv["camera_r_m"] == data_cfg.squeeze.camera.r_m and conv["squeeze_m"] == data_cfg.squeeze.squeeze_m
    assert conv["camera_fovy_deg"] == data_cfg.squeeze.camera.fovy_deg and conv["units"]["depth"] == "m"
    ok = estimate(trained, camera_r_m=conv["camera_r_m"], camera_fovy_deg=conv["camera_fovy_deg"], squeeze_m=conv["squeeze_m"],
                  approach_gap_m=conv["approach_gap_m"], **args)
    assert ok["warnings"] == [] and ok["out_of_distribution"] is False and ok["conventions"] == conv
    with pytest.raises(ValueError, match=r"camera distance \(m\) 0.25 where .* was trained at 0.05"):
        estimate(trained, camera_r_m=0.25, **args)
    with pytest.raises(ValueError, match=r"field of view.*; squeeze \(m\) 0.006"):
        estimate(trained, camera_fovy_deg=60.0, squeeze_m=0.006, **args)
    # a squeeze twice the dataset's (distances of a different protocol) is flagged, not refused
    norm = load_model(trained)[1]
    wider = estimate(trained, **{**args, "distance_initial_m": row.distance_initial_m + conv["squeeze_m"]})
    assert wider["out_of_distribution"] and any(w.startswith("squeeze") for w in wider["warnings"])
    assert norm.log_squeeze_std < 0.2
    # an image that sees almost nothing, or sees it from 20 cm, is flagged
    d0 = np.load(folder / "d0.npy")
    empty = np.zeros_like(d0)
    empty[0, 0] = 0.05
    np.save(tmp_path / "empty.npy", empty)
    blind = estimate(trained, **{**args, "depth_initial": tmp_path / "empty.npy"})
    assert any("hardly in view" in w for w in blind["warnings"])
    np.save(tmp_path / "far.npy", np.where(d0 > 0, d0 + 0.15, 0.0))
    assert any("median depth" in w for w in estimate(trained, **{**args, "depth_initial": tmp_path / "far.npy"})["warnings"])


def test_an_ensemble_reports_its_spread(tiny_dataset, trained, measurement, tmp_path):
    folder, row = measurement
    other = tmp_path / "cpu_seed1"
    train(tiny_dataset, preset("cpu", epochs=1, image_size=32, seed=1), other, progress=False)
    args = dict(depth_initial=folder / "d0.npy", depth_final=folder / "d1.npy", force=row.force_n, distance_final_m=row.distance_final_m,
                distance_initial_m=row.distance_initial_m)
    one, two = estimate(trained, **args)["E_pa"], estimate(other, **args)["E_pa"]
    both = estimate([trained, other], **args)
    assert both["E_members_pa"] == pytest.approx([one, two], rel=1e-6)
    assert both["E_pa"] == pytest.approx(np.sqrt(one * two), rel=1e-6)
    assert both["E_spread_rel"] == pytest.approx(abs(np.log(one / two)) / np.sqrt(2), rel=1e-6) and both["E_spread_rel"] > 0
    with pytest.raises(ValueError, match="at least one"):
        estimate([], **args)
