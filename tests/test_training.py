"""The Siamese regressor and its training: shapes, overfitting, resuming, determinism, predictions."""
import numpy as np
import pandas as pd
import pytest
import torch

from ymlab.dataset import load_index
from ymlab.model import Normalizer, SiameseRegressor, loss_fn, predict_E
from ymlab.training import TrainConfig, evaluate, load_model, preset, train

@pytest.mark.parametrize("backbone,size", [("small", 64), ("resnet18", 64), ("resnet50", 64)])
def test_shapes_and_dtypes(backbone, size):
    m = SiameseRegressor(backbone, "thesis", size)
    x = torch.randn(3, 1, size, size)
    out = m(x, x, torch.randn(3, 3))
    assert out.shape == (3,) and out.dtype == torch.float32
    assert m.backbone_name == backbone
    rows = m.layer_table()
    assert rows[-1][1] == "(1,)"
    with pytest.raises(ValueError):
        SiameseRegressor("vgg", "thesis", size)


def test_physics_head_predicts_E_from_F_and_g():
    norm = Normalizer.fit([1.0, 2.0, 4.0], [0.052, 0.052, 0.052], [0.047, 0.047, 0.0471], [1e5, 2e5, 4e5], 0.05, 0.001)
    m = SiameseRegressor("small", "physics", 32)
    F, E = torch.tensor([2.0, 5.0]), torch.tensor([2e5, 3e5])
    exact = (torch.log(F / E) - norm.log_g_mean) / norm.log_g_std
    assert torch.allclose(predict_E(m, norm, exact, F), E, rtol=1e-5)
    assert float(loss_fn(m, norm, exact, E, F)) < 1e-10


@pytest.mark.slow
def test_overfits_a_tiny_batch():
    torch.manual_seed(0)
    m = SiameseRegressor("small", "thesis", 32)
    x0, x1, s = torch.randn(8, 1, 32, 32), torch.randn(8, 1, 32, 32), torch.randn(8, 3)
    y = torch.randn(8)
    opt = torch.optim.Adam(m.parameters(), lr=1e-3)
    first = None
    for _ in range(300):
        opt.zero_grad()
        loss = torch.mean((m(x0, x1, s) - y) ** 2)
        loss.backward()
        opt.step()
        first = first if first is not None else float(loss)
    assert float(loss) < 1e-3 * first


def test_resumed_run_ends_where_an_uninterrupted_run_ends(tiny_dataset, tmp_path):
    cfg = preset("cpu", epochs=3, image_size=32)
    full = train(tiny_dataset, cfg, tmp_path / "full", progress=False)
    part = train(tiny_dataset, cfg, tmp_path / "part", progress=False, stop_after_epochs=1)
    assert len(part.history) == 1
    resumed = train(tiny_dataset, cfg, tmp_path / "part", progress=False)
    a = torch.load(tmp_path / "full" / "checkpoint.pt", weights_only=False)["model"]
    b = torch.load(tmp_path / "part" / "checkpoint.pt", weights_only=False)["model"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    pd.testing.assert_frame_equal(full.history.drop(columns="seconds"), resumed.history.drop(columns="seconds"))
    pd.testing.assert_frame_equal(full.predictions, resumed.predictions)


def test_deterministic_for_a_seed_and_writes_its_tables(tiny_dataset, tmp_path):
    cfg = TrainConfig(backbone="small", head="thesis", image_size=32, epochs=2, preload=False)
    a = train(tiny_dataset, cfg, tmp_path / "a", progress=False)
    b = train(tiny_dataset, cfg, tmp_path / "b", progress=False)
    pd.testing.assert_frame_equal(a.predictions, b.predictions)
    p = pd.read_csv(tmp_path / "a" / "predictions.csv")
    assert list(p.columns) == ["split", "object", "grasp_id", "sample", "E_true_pa", "E_pred_pa", "nu_true"]
    n = len(load_index(tiny_dataset))
    assert set(p.split) == {"train", "validation"} and len(p) == n
    assert (p.split == "validation").sum() == round(0.2 * n)
    assert np.isfinite(p.E_pred_pa).all()
    h = pd.read_csv(tmp_path / "a" / "loss_history.csv")
    assert list(h.epoch) == [0, 1]
    model, norm, cfg2 = load_model(tmp_path / "a")
    assert cfg2 == cfg and isinstance(norm, Normalizer)


def test_other_splits_and_errors(tiny_dataset, tmp_path):
    r = train(tiny_dataset, preset("cpu", epochs=1, image_size=32, split="object", holdout_object="orange"), tmp_path / "obj", progress=False)
    assert set(r.predictions[r.predictions.split == "validation"].object) == {"orange"}
    with pytest.raises(ValueError):
        preset("gpu-monster")
    with pytest.raises(ValueError, match="another training configuration"):
        train(tiny_dataset, preset("cpu", epochs=2, image_size=32, split="object", holdout_object="orange"), tmp_path / "obj", progress=False)


def test_nu_model_and_test_time_noise(tiny_nu_dataset, tmp_path):
    from ymlab.sensors import SensorNoise
    from ymlab.training import evaluate

    r = train(tiny_nu_dataset, preset("cpu", epochs=2, image_size=32, predict_nu=True), tmp_path / "nu", progress=False)
    p = r.predictions
    assert {"nu_true", "nu_pred"} <= set(p.columns) and np.isfinite(p.nu_pred).all()
    as_recorded = evaluate(tmp_path / "nu", tiny_nu_dataset)
    same_sigma = evaluate(tmp_path / "nu", tiny_nu_dataset, noise=SensorNoise(force_sigma_n=0.02))  # the dataset's σ: nothing added
    np.testing.assert_allclose(as_recorded.E_pred_pa, same_sigma.E_pred_pa, rtol=1e-6)
    train_rows = p[p.split == "train"].sort_values("sample")
    np.testing.assert_allclose(as_recorded.set_index("sample").loc[train_rows["sample"], "E_pred_pa"], train_rows.E_pred_pa, rtol=1e-5)
    noisy_F = evaluate(tmp_path / "nu", tiny_nu_dataset, noise=SensorNoise(force_sigma_n=2.0))
    noisy_d = evaluate(tmp_path / "nu", tiny_nu_dataset, noise=SensorNoise(depth_sigma_m=5e-4, depth_quantum_m=1e-4))
    assert not np.allclose(noisy_F.E_pred_pa, as_recorded.E_pred_pa, rtol=1e-4)
    assert not np.allclose(noisy_d.nu_pred, as_recorded.nu_pred, rtol=1e-6)
    again = evaluate(tmp_path / "nu", tiny_nu_dataset, noise=SensorNoise(depth_sigma_m=5e-4, depth_quantum_m=1e-4))
    pd.testing.assert_frame_equal(noisy_d, again)  # seeded
    with pytest.raises(ValueError, match="less noisy"):
        evaluate(tmp_path / "nu", tiny_nu_dataset, noise=SensorNoise(force_sigma_n=0.001))


def test_training_with_sensor_noise_is_seeded_and_differs(tiny_dataset, tmp_path):
    cfg = preset("cpu", epochs=1, image_size=32, depth_noise_m=3e-4, depth_quantum_m=1e-4, force_noise_n=0.5)
    a = train(tiny_dataset, cfg, tmp_path / "a", progress=False)
    b = train(tiny_dataset, cfg, tmp_path / "b", progress=False)
    clean = train(tiny_dataset, preset("cpu", epochs=1, image_size=32), tmp_path / "c", progress=False)
    pd.testing.assert_frame_equal(a.predictions, b.predictions)
    assert not np.allclose(a.predictions.E_pred_pa, clean.predictions.E_pred_pa, rtol=1e-4)
    with pytest.raises(ValueError, match="needs the true"):
        m = SiameseRegressor("small", "physics", 32, predict_nu=True)
        out = m(torch.zeros(2, 1, 32, 32), torch.zeros(2, 1, 32, 32), torch.zeros(2, 3))
        norm = Normalizer.fit([1.0, 2.0], [0.05, 0.05], [0.045, 0.045], [1e5, 2e5], 0.05, 0.001)
        loss_fn(m, norm, out, torch.tensor([1e5, 2e5]), torch.tensor([1.0, 2.0]))


def test_a_start_that_fails_leaves_no_run_folder(tiny_dataset, tmp_path):
    with pytest.raises(ValueError, match="holdout_object must name objects among"):
        train(tiny_dataset, preset("cpu", split="object", holdout_object="banana", epochs=1, image_size=32), tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()


def test_a_test_split_run_reports_test_rows_and_evaluate_remakes_them(tiny_dataset, tiny_nu_dataset, tmp_path, capsys):
    """With ``test_split`` the run keeps a third part no choice was made on: its grasps are neither trained on
    nor used to pick the best epoch; `evaluate --split test` remakes exactly those rows and reports them."""
    import json

    from ymlab.__main__ import main

    cfg = preset("cpu", epochs=2, image_size=32, split="grasp", val_fraction=0.25, test_split=True)
    r = train(tiny_dataset, cfg, tmp_path / "run", progress=False)
    p = r.predictions
    assert set(p.split) == {"train", "validation", "test"}
    grasps = {s: set(zip(g.object, g.grasp_id)) for s, g in p.groupby("split")}
    assert len(grasps["test"]) == len(grasps["validation"]) == 1 and len(grasps["train"]) == 2
    assert not (grasps["test"] & grasps["train"]) and not (grasps["test"] & grasps["validation"])
    assert main(["evaluate", str(tmp_path / "run"), str(tiny_dataset), "--split", "test"]) == 0
    out = json.loads(capsys.readouterr().out)
    test = p[p.split == "test"]
    assert out["samples"] == len(test) and out["grasps"] == 1
    err = np.abs(test.E_pred_pa / test.E_true_pa - 1) * 100
    assert out["95 % (%)"] == pytest.approx(np.percentile(err, 95), rel=1e-4)
    assert main(["evaluate", str(tmp_path / "run"), str(tiny_nu_dataset), "--split", "test"]) == 2  # another dataset
    assert "another dataset" in capsys.readouterr().err
    assert main(["evaluate", str(tmp_path / "run"), str(tiny_nu_dataset)]) == 0  # all rows of any dataset
    two_way = train(tiny_dataset, preset("cpu", epochs=1, image_size=32), tmp_path / "two", progress=False)
    assert set(two_way.predictions.split) == {"train", "validation"}
    assert main(["evaluate", str(tmp_path / "two"), str(tiny_dataset), "--split", "test"]) == 2
    assert "no test split" in capsys.readouterr().err
    # a cross-validation fold from the command line: its test rows are split_folds', and evaluate remakes them
    from ymlab.dataset import load_index, split_folds
    from ymlab.training import run_config

    assert main(["train", str(tiny_dataset), "--epochs", "1", "--image-size", "32", "--split", "sample", "--folds", "3", "--fold", "1",
                 "--seed", "4", "--out", str(tmp_path / "cv")]) == 0
    capsys.readouterr()
    cv = run_config(tmp_path / "cv")
    assert (cv.folds, cv.fold, cv.test_split, cv.seed, cv.split_seed_used) == (3, 1, True, 4, 0)  # one partition whatever the seed
    assert main(["evaluate", str(tmp_path / "cv"), str(tiny_dataset), "--split", "test"]) == 0
    assert json.loads(capsys.readouterr().out)["samples"] == len(split_folds(load_index(tiny_dataset), "sample", 3, 1, seed=0)[2]) > 0
    assert main(["train", str(tiny_dataset), "--epochs", "1", "--split", "grasp", "--folds", "3", "--out", str(tmp_path / "cv2")]) == 2
    assert "at least 3 per object" in capsys.readouterr().err  # two grasps per object here


def test_robot_sensors_at_train_and_test_time(tiny_dataset, tmp_path):
    """`sensors="robot"` trains on forces with gain, offset, drift and steps, encoder noise on the distances and a
    D405-like camera (whose 7 cm minimum range blanks the thesis's 5 cm images); seeded, and different from the
    ideal run. At test time a distance-only error changes the estimates: the model reads the distances."""
    from ymlab.sensors import SensorNoise, sensor_noise
    from ymlab.training import evaluate

    cfg = preset("cpu", epochs=1, image_size=32, sensors="robot")
    with pytest.warns(RuntimeWarning, match="every depth image reads 0"):  # the thesis's camera at 5 cm is too near for it
        a = train(tiny_dataset, cfg, tmp_path / "a", progress=False)
    with pytest.warns(RuntimeWarning, match="minimum depth range"):
        b = train(tiny_dataset, cfg, tmp_path / "b", progress=False)
    ideal = train(tiny_dataset, preset("cpu", epochs=1, image_size=32), tmp_path / "ideal", progress=False)
    pd.testing.assert_frame_equal(a.predictions, b.predictions)
    assert not np.allclose(a.predictions.E_pred_pa, ideal.predictions.E_pred_pa, rtol=1e-4)
    assert cfg.noise == sensor_noise("robot", 0) and cfg.noise.depth_min_range_m == 0.07
    clean = evaluate(tmp_path / "ideal", tiny_dataset)
    encoder = evaluate(tmp_path / "ideal", tiny_dataset, noise=SensorNoise(distance_sigma_m=5e-4))
    assert not np.allclose(encoder.E_pred_pa, clean.E_pred_pa, rtol=1e-5)
    with pytest.raises(ValueError, match="sensors must be one of"):
        preset("cpu", sensors="lab-grade")
    with pytest.raises(ValueError, match=r"must lie in \(0, 0.5\)"):
        preset("cpu", test_split=True, val_fraction=0.5)


def test_evaluate_with_scaled_forces(tiny_dataset, tmp_path):
    """`evaluate(force_scale=c)` gives the network c·F for the same images: c = 1 repeats the predictions, another c
    moves them (a physics head divides the force by its g), and factors that are not one positive number per row,
    or a force noise beside them, are refused."""
    from ymlab.dataset import load_index
    from ymlab.sensors import SensorNoise
    from ymlab.training import evaluate

    train(tiny_dataset, preset("cpu", epochs=1, image_size=32), tmp_path / "run", progress=False)
    n = len(load_index(tiny_dataset))
    plain = evaluate(tmp_path / "run", tiny_dataset)
    pd.testing.assert_frame_equal(evaluate(tmp_path / "run", tiny_dataset, force_scale=np.ones(n)), plain)
    rows = np.arange(0, n, 2)
    moved = evaluate(tmp_path / "run", tiny_dataset, rows=rows, force_scale=np.full(len(rows), 1.25))
    assert list(moved["sample"]) == list(plain["sample"].iloc[rows]) and not np.allclose(moved.E_pred_pa, plain.E_pred_pa.iloc[rows], rtol=1e-3)
    c = np.linspace(0.8, 1.25, len(rows))  # each row its own factor: the same estimates whatever order the rows come in
    ahead = evaluate(tmp_path / "run", tiny_dataset, rows=rows, force_scale=c).set_index("sample").E_pred_pa
    behind = evaluate(tmp_path / "run", tiny_dataset, rows=rows[::-1], force_scale=c[::-1]).set_index("sample").E_pred_pa
    np.testing.assert_allclose(behind.reindex(ahead.index).to_numpy(), ahead.to_numpy(), rtol=1e-5)
    for bad in (np.ones(n - 1), np.r_[np.ones(n - 1), 0.0], np.r_[np.ones(n - 1), np.nan]):
        with pytest.raises(ValueError, match="one finite factor > 0 per row"):
            evaluate(tmp_path / "run", tiny_dataset, force_scale=bad)
    with pytest.raises(ValueError, match="touches the force"):
        evaluate(tmp_path / "run", tiny_dataset, noise=SensorNoise(force_gain_sigma=0.05), force_scale=np.ones(n))


def test_run_dirs_differ_by_preset_split_and_experiment(tmp_path):
    from ymlab.training import run_dir

    assert run_dir(tmp_path, "cpu", "sample") == tmp_path / "training" / "cpu_sample"  # notebook 06's run, reused by 07 and 08
    names = {run_dir(tmp_path, p, s, pre, suf).name for p in ("cpu", "thesis") for s in ("sample", "grasp") for pre in ("", "09") for suf in ("", "s1")}
    assert len(names) == 16


def test_training_and_the_dataset_load_neither_the_fem_nor_sapien():
    import subprocess
    import sys

    code = ("import sys, ymlab.training, ymlab.dataset, ymlab; "
            "print(sorted(m for m in ('ymlab.fem', 'ymlab.simulation', 'ymlab.meshes', 'sapien') if m in sys.modules)); "
            "ymlab.Material; print('ymlab.fem' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split("\n")
    assert out[0] == "[]"
    assert out[1] == "True"  # the package's top-level names still work, loaded on first use


def test_protocol_config_is_the_preset_under_the_test_protocol():
    from ymlab.training import protocol_config

    c = protocol_config("cpu", "grasp", 2, 0.2, epochs=3, sensors="encoder")
    assert c == preset("cpu", epochs=3, split="grasp", seed=2, val_fraction=0.2, test_split=True, sensors="encoder")
    assert protocol_config("cpu", "sample", 0, 0.2).epochs == preset("cpu").epochs  # None keeps the preset's


def test_depth_augmentation_is_fresh_each_epoch_seeded_and_training_only(tiny_dataset, tmp_path):
    """``augment_depth_noise_m`` adds σ (m) of noise to the seen pixels of every training image, drawn afresh each
    epoch from the run's seed; validation and test see the images as recorded."""
    from ymlab.model import BACKGROUND, DEPTH_SCALE_M, augment_depth_images

    images = torch.full((4, 1, 16, 16), BACKGROUND)
    images[:, :, 4:12, 4:12] = 0.5
    out = augment_depth_images(images, 2e-4, torch.Generator().manual_seed(0))
    seen = images != BACKGROUND
    assert torch.equal(out[~seen], images[~seen])  # background untouched
    assert (out[seen] - images[seen]).std().item() * DEPTH_SCALE_M == pytest.approx(2e-4, rel=0.1)
    assert not torch.equal(out, augment_depth_images(images, 2e-4, torch.Generator().manual_seed(1)))
    with pytest.raises(ValueError, match="augment_depth_noise_m"):
        TrainConfig(augment_depth_noise_m=-1e-4)
    cfg = preset("cpu", epochs=2, image_size=32, augment_depth_noise_m=5e-4)
    a = train(tiny_dataset, cfg, tmp_path / "a", progress=False)
    b = train(tiny_dataset, cfg, tmp_path / "b", progress=False)
    clean = train(tiny_dataset, preset("cpu", epochs=2, image_size=32), tmp_path / "c", progress=False)
    pd.testing.assert_frame_equal(a.predictions, b.predictions)  # seeded
    assert not np.allclose(a.history.train_loss, clean.history.train_loss, rtol=1e-4)  # the training saw other images
    again = evaluate(tmp_path / "a", tiny_dataset, rows=None, split_name="validation")
    val = a.predictions[a.predictions.split == "validation"]
    mine = again.set_index("sample").loc[val["sample"]]
    np.testing.assert_allclose(mine.E_pred_pa.to_numpy(), val.E_pred_pa.to_numpy(), rtol=1e-5)  # evaluated on clean images
    import json

    from ymlab.__main__ import main

    assert main(["train", str(tiny_dataset), "--epochs", "1", "--image-size", "32", "--augment-depth-noise", "3e-4", "--out", str(tmp_path / "cli")]) == 0
    assert json.loads((tmp_path / "cli" / "config.json").read_text())["train"]["augment_depth_noise_m"] == 3e-4


def test_mirror_augmentation_flips_both_images_of_a_sample_alike_seeded(tiny_dataset, tmp_path):
    """``mirror_pairs`` flips a sample's initial and final image by the same one of the four flips, each about
    a quarter of the time, from the generator's seed; ``augment_mirror`` uses it in training only."""
    from ymlab.model import mirror_pairs

    g = torch.Generator().manual_seed(0)
    d0 = torch.randn(400, 1, 6, 5)
    d1 = d0 + 10.0
    m0, m1 = mirror_pairs(d0, d1, g)
    torch.testing.assert_close(m1, m0 + 10.0)  # the same flip for both images of a sample
    kinds = []
    for k in range(len(d0)):
        flips = {(h, v): d0[k].flip(-1) if h else d0[k] for h in (0, 1) for v in (0, 1)}
        flips = {key: (im.flip(-2) if key[1] else im) for key, im in flips.items()}
        match = [key for key, im in flips.items() if torch.equal(im, m0[k])]
        assert len(match) == 1
        kinds.append(match[0])
    counts = pd.Series(kinds).value_counts()
    assert len(counts) == 4 and counts.min() > 70  # each flip about 100 of 400 times
    a0, _ = mirror_pairs(d0, d1, torch.Generator().manual_seed(0))
    torch.testing.assert_close(a0, m0)
    b0, _ = mirror_pairs(d0, d1, torch.Generator().manual_seed(1))
    assert not torch.equal(b0, m0)
    with pytest.raises(ValueError, match="augment_mirror"):
        TrainConfig(augment_mirror="yes")
    cfg = preset("cpu", epochs=2, image_size=32, augment_mirror=True)
    a = train(tiny_dataset, cfg, tmp_path / "a", progress=False)
    clean = train(tiny_dataset, preset("cpu", epochs=2, image_size=32), tmp_path / "c", progress=False)
    assert not np.allclose(a.history.train_loss, clean.history.train_loss, rtol=1e-4)  # the training saw flipped images
    again = evaluate(tmp_path / "a", tiny_dataset, rows=None, split_name="validation")
    val = a.predictions[a.predictions.split == "validation"]
    np.testing.assert_allclose(again.set_index("sample").loc[val["sample"]].E_pred_pa.to_numpy(), val.E_pred_pa.to_numpy(), rtol=1e-5)


def test_dropout_acts_on_image_features_in_training_only_and_adds_no_weights(tiny_dataset, tmp_path):
    """Dropout p zeroes image features while training (two passes differ), never in evaluation (they agree), and
    leaves the parameters as they are, so a model with dropout loads where one without does."""
    from ymlab.model import SiameseRegressor

    torch.manual_seed(0)
    plain, dropped = SiameseRegressor("small", "physics", 32), SiameseRegressor("small", "physics", 32, dropout=0.5)
    assert plain.state_dict().keys() == dropped.state_dict().keys()
    dropped.load_state_dict(plain.state_dict())
    x0, x1, s = torch.randn(8, 1, 32, 32), torch.randn(8, 1, 32, 32), torch.randn(8, 3)
    dropped.eval(), plain.eval()
    torch.testing.assert_close(dropped(x0, x1, s), plain(x0, x1, s))
    dropped.train()
    assert not torch.equal(dropped(x0, x1, s), dropped(x0, x1, s))
    for bad in (-0.1, 1.0, float("nan")):
        with pytest.raises(ValueError, match="dropout"):
            TrainConfig(dropout=bad)
        with pytest.raises(ValueError, match="dropout"):
            SiameseRegressor("small", "physics", 32, dropout=bad)
    import json

    from ymlab.__main__ import main

    assert main(["train", str(tiny_dataset), "--epochs", "1", "--image-size", "32", "--dropout", "0.3", "--augment-mirror", "--out", str(tmp_path / "cli")]) == 0
    saved = json.loads((tmp_path / "cli" / "config.json").read_text())["train"]
    assert saved["dropout"] == 0.3 and saved["augment_mirror"] is True


def test_flush_denormal_trains_reproducibly_and_leaves_the_flag_as_it_was(tiny_dataset, tmp_path):
    """``flush_denormal`` runs are seeded like any other, and the calling thread's flush-to-zero is as it was
    afterwards (a subnormal float survives arithmetic when it was off, not when it was on), also when the run
    fails; while the run trains, the thread flushes."""
    from ymlab import training

    tiny = torch.tensor([1e-40], dtype=torch.float32)
    cfg = preset("cpu", epochs=2, image_size=32, flush_denormal=True)
    seen = []
    real = training._train

    def spy(*args):
        seen.append(training._flushes_denormals())
        return real(*args)

    training._train = spy
    try:
        train(tiny_dataset, cfg, tmp_path / "spy", progress=False)
        train(tiny_dataset, cfg.replace(flush_denormal=False), tmp_path / "spy_off", progress=False)
        torch.set_flush_denormal(True)
        train(tiny_dataset, cfg, tmp_path / "spy_on", progress=False)
        assert training._flushes_denormals()  # on before, on after
    finally:
        torch.set_flush_denormal(False)
        training._train = real
    assert seen == [True, False, True]
    a = train(tiny_dataset, cfg, tmp_path / "a", progress=False)
    assert (tiny * 1.0).item() > 0
    b = train(tiny_dataset, cfg, tmp_path / "b", progress=False)
    pd.testing.assert_frame_equal(a.predictions, b.predictions)
    assert np.isfinite(a.predictions.E_pred_pa).all()
    with pytest.raises(ValueError):
        train(tiny_dataset, cfg.replace(holdout_object="no such object", split="object"), tmp_path / "c", progress=False)
    assert (tiny * 1.0).item() > 0
    with pytest.raises(ValueError, match="flush_denormal"):
        TrainConfig(flush_denormal=1)
    import json

    from ymlab.__main__ import main

    assert main(["train", str(tiny_dataset), "--epochs", "1", "--image-size", "32", "--flush-denormal", "--out", str(tmp_path / "cli")]) == 0
    assert json.loads((tmp_path / "cli" / "config.json").read_text())["train"]["flush_denormal"] is True


def test_mirror_average_is_the_mean_over_the_four_views_and_invariant_under_a_flip(tiny_dataset, tmp_path, capsys):
    """``mirror_average_output`` averages the network over the four mirrored views of a pair; a flipped pair then
    gives the same estimate (the group average is flip-invariant), which the plain network does not; ``evaluate``
    and ``estimate`` use it on request, and a model whose views differ gets another estimate with it."""
    from ymlab.estimate import estimate
    from ymlab.model import MIRROR_FLIPS, mirror_average_output

    torch.manual_seed(0)
    m = SiameseRegressor("small", "physics", 32).eval()
    d0, d1, s = torch.randn(5, 1, 32, 32), torch.randn(5, 1, 32, 32), torch.randn(5, 3)
    with torch.no_grad():
        avg = mirror_average_output(m, d0, d1, s)
        by_hand = (m(d0, d1, s) + m(d0.flip(-1), d1.flip(-1), s) + m(d0.flip(-2), d1.flip(-2), s) + m(d0.flip(-1, -2), d1.flip(-1, -2), s)) / 4
        torch.testing.assert_close(avg, by_hand)
        with pytest.raises(ValueError, match="eval"):
            mirror_average_output(m.train(), d0, d1, s)
        m.eval()
        for dims in MIRROR_FLIPS[1:]:
            torch.testing.assert_close(mirror_average_output(m, d0.flip(dims), d1.flip(dims), s), avg, rtol=1e-5, atol=1e-6)
            assert not torch.allclose(m(d0.flip(dims), d1.flip(dims), s), m(d0, d1, s), rtol=1e-4)
    train(tiny_dataset, preset("cpu", epochs=2, image_size=32), tmp_path / "run", progress=False)
    plain = evaluate(tmp_path / "run", tiny_dataset)
    mirrored = evaluate(tmp_path / "run", tiny_dataset, mirror_average=True)
    assert (plain[["object", "grasp_id", "sample"]].to_numpy() == mirrored[["object", "grasp_id", "sample"]].to_numpy()).all()
    assert not np.allclose(plain.E_pred_pa, mirrored.E_pred_pa, rtol=1e-5)
    import json

    from ymlab.__main__ import main
    from ymlab.dataset import SqueezeDataset

    assert main(["evaluate", str(tmp_path / "run"), str(tiny_dataset), "--mirror-average"]) == 0
    out = json.loads(capsys.readouterr().out)
    err = np.abs(mirrored.E_pred_pa / mirrored.E_true_pa - 1) * 100
    assert out["mirror_average"] is True and out["95 % (%)"] == pytest.approx(np.percentile(err, 95), rel=1e-4)
    index = load_index(tiny_dataset)
    item = SqueezeDataset(tiny_dataset)[0]
    args = (item["depth_initial"][0].numpy(), item["depth_final"][0].numpy(), float(index.force_n[0]), float(index.distance_final_m[0]),
            float(index.distance_initial_m[0]))
    for k, how in ((False, plain), (True, mirrored)):
        E = estimate(tmp_path / "run", *args, mirror_average=k)["E_pa"]
        assert E == pytest.approx(float(how.set_index("sample").E_pred_pa[int(index["sample"][0])]), rel=1e-4)


def test_ensemble_members_share_the_split_and_differ_in_seed(tiny_dataset, tmp_path):
    """Members of ``ensemble_members`` train on the same rows (the split of the first member's seed) with other
    seeds, so their predictions differ; ``ensemble_predictions`` combines them as the geometric mean and refuses
    members of other rows. ``split_seed`` alone moves the split."""
    from ymlab.analysis import ensemble_predictions
    from ymlab.training import ensemble_members, split_rows

    index = load_index(tiny_dataset)
    cfg = preset("cpu", epochs=2, image_size=32, split="grasp", val_fraction=0.25, test_split=True, seed=1)
    members = ensemble_members(cfg, (0, 100))
    assert members[0] == cfg and members[1].seed == 101 and members[1].split_seed == 1
    parts = [split_rows(index, m) for m in members]
    assert all(np.array_equal(a, b) for a, b in zip(*parts))
    moved = [split_rows(index, cfg.replace(split_seed=s))[0] for s in range(6)]  # some split seed moves the training grasps
    assert any(set(m) != set(parts[0][0]) for m in moved)
    assert np.array_equal(split_rows(index, cfg.replace(seed=7, split_seed=1))[2], parts[0][2])
    fewer = cfg.replace(val_fraction=0.2, train_grasps_per_object=1)  # the nested subset follows the split seed too
    picks = [split_rows(index, m)[0] for m in ensemble_members(fewer, (0, 1, 2, 3))]
    assert all(np.array_equal(picks[0], x) for x in picks[1:])
    assert any(not np.array_equal(split_rows(index, fewer.replace(seed=s))[0], picks[0]) for s in (2, 3, 4))  # ... which differs by seed
    assert cfg.replace(split_seed=1) == cfg and cfg.replace(split_seed=1).split_seed is None  # the same split: one configuration
    for bad in ((), (0, 0), (-1,), (0, 1.5), (0, True), "0"):
        with pytest.raises(ValueError, match="seed_offsets"):
            ensemble_members(cfg, bad)
    with pytest.raises(ValueError, match="sensor noise"):
        ensemble_members(cfg.replace(depth_noise_m=1e-4))
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="split_seed"):
            cfg.replace(split_seed=bad)
    runs = [train(tiny_dataset, m, tmp_path / f"m{k}", progress=False).predictions for k, m in enumerate(members)]
    assert not np.allclose(runs[0].E_pred_pa, runs[1].E_pred_pa, rtol=1e-4)
    e = ensemble_predictions(runs)
    np.testing.assert_allclose(e.E_pred_pa, np.sqrt(runs[0].E_pred_pa * runs[1].E_pred_pa), rtol=1e-12)
    np.testing.assert_allclose(e.E_spread_rel, np.abs(np.log(runs[0].E_pred_pa / runs[1].E_pred_pa)) / np.sqrt(2), rtol=1e-9)
    assert list(e.columns[:5]) == ["split", "object", "grasp_id", "sample", "E_true_pa"]
    with pytest.raises(ValueError, match="other rows"):
        ensemble_predictions([runs[0], runs[1].iloc[::-1]])
    with pytest.raises(ValueError, match="at least two"):
        ensemble_predictions(runs[:1])
    with pytest.raises(ValueError, match="predict ν"):
        ensemble_predictions([runs[0], runs[1].assign(nu_pred=0.3)])
    import json

    from ymlab.__main__ import main

    assert main(["train", str(tiny_dataset), "--epochs", "1", "--image-size", "32", "--seed", "5", "--split-seed", "1",
                 "--out", str(tmp_path / "cli")]) == 0
    assert json.loads((tmp_path / "cli" / "config.json").read_text())["train"]["split_seed"] == 1
