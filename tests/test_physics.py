"""The physics route (ymlab.physics): E from the object's surface and one squeeze, with a 95 % interval."""
import json

import numpy as np
import pandas as pd
import pytest

from ymlab.configs import Priors
from ymlab.physics import (DISCRETISATION_LOG_SD, REGISTRATION_LOG_ERROR_QUANTILES, _interpolated, _quantile_draws,
                           default_camera_pose)
from ymlab.runner import ROOT


def test_the_error_models_are_the_measured_ones():
    """The registration's error distribution and the discretisation's σ are what their studies recorded."""
    reg = pd.read_csv(ROOT / "figures" / "25_converged.csv").error_pct.dropna()
    q = np.array(REGISTRATION_LOG_ERROR_QUANTILES)
    assert np.allclose(q[:, 1], np.percentile(np.log1p(reg / 100), q[:, 0]), atol=5e-6)
    five = pd.read_csv(ROOT / "figures" / "20_five_levels.csv").default_over_reference_minus_1.dropna()
    assert len(five) == 22 and DISCRETISATION_LOG_SD == pytest.approx(five.std(), abs=5e-5)


def test_draws_follow_the_quantiles_and_the_interpolation_is_exact_on_a_quadratic():
    rng = np.random.default_rng(0)
    x = _quantile_draws(REGISTRATION_LOG_ERROR_QUANTILES, rng, 200_000)
    for pct, value in REGISTRATION_LOG_ERROR_QUANTILES[1:-1]:
        assert np.percentile(x, pct) == pytest.approx(value, abs=2e-3)
    f = _interpolated([0.25, 0.3, 0.45], [2 * 0.25**2 - 0.25, 2 * 0.3**2 - 0.3, 2 * 0.45**2 - 0.45])
    assert f(0.4) == pytest.approx(2 * 0.16 - 0.4, abs=1e-12)
    assert _interpolated([0.3, 0.3, 0.3], [0.0, 0.0, 0.0])(0.35) == 0.0  # a known value: no spread


def test_priors_refuse_what_they_cannot_mean():
    assert Priors(nu=[0.3, 0.3]).nu == (0.3, 0.3)  # a list is a range too
    for bad in ({"nu": (0.45, 0.25)}, {"nu": (0.2, 0.5)}, {"friction": (-0.1, 0.5)}, {"nu": 0.3}, {"force_gain_sd": -0.01},
                {"distance_sd_m": float("nan")}, {"camera_angle_sd_deg": 45.0}):
        with pytest.raises(ValueError, match="Priors"):
            Priors(**bad)


def test_the_default_camera_pose_is_the_simulations_for_a_grasp_whose_contact_faces_the_closing_axis():
    from ymlab.configs import CameraConfig
    from ymlab.grasps import Grasp
    from ymlab.pose import camera_in_grasp

    cam = CameraConfig()
    turned = Grasp(center_m=np.array([0.01, -0.02, 0.03]), closing=np.array([0, 1.0, 0]), approach=np.array([1.0, 0, 0]),
                   contact_m=np.array([0.01, -0.02 - 0.015, 0.03]), normal=np.array([0, -1.0, 0]))
    R, t = camera_in_grasp(turned, cam)  # in grasp coordinates the mounting does not depend on where the grasp is
    Rd, td = default_camera_pose(cam, 0.03)
    assert np.allclose(R, Rd, atol=1e-12) and np.allclose(t, td, atol=1e-12)


@pytest.fixture(scope="module")
def lemon_squeeze(tmp_path_factory):
    """One lemon squeeze labelled with the two-level extrapolated force (what the route computes), 128² images."""
    from ymlab.configs import CameraConfig, SqueezeConfig
    from ymlab.dataset import DatasetConfig, generate
    from ymlab.store import DatasetFolder

    folder = tmp_path_factory.mktemp("physics")
    cfg = DatasetConfig(objects=("lemon",), samples_per_object=1, grasps_per_object=1, seed=5, force_labels="extrapolated",
                        squeeze=SqueezeConfig(camera=CameraConfig(width_px=128, height_px=128)))
    index = generate(folder / "data", cfg, workers=1, progress=False)
    store = DatasetFolder(folder / "data")
    row = index.iloc[0]
    d0, _ = store.depth_pair_m(int(row["sample"]), index)
    np.save(folder / "d0.npy", d0)
    return folder, row, store.grasps("lemon")[int(row.grasp_id)], cfg


def test_the_command_line_estimates_E_within_its_interval(lemon_squeeze, capsys):
    """ν and μ known (the dataset's), the sensors the dataset's (ideal distances; its 0.02 N force noise is well inside
    the default 0.05 N offset σ): E within a few per cent of the truth, inside the 95 % interval, the interval about as
    wide as its budget says, and the grasp registered where the squeeze was."""
    from ymlab.__main__ import main
    from ymlab.pose import camera_in_grasp, grasp_pose_error

    folder, row, true_grasp, cfg = lemon_squeeze
    R, t = camera_in_grasp(true_grasp, cfg.squeeze.camera)
    (folder / "pose.json").write_text(json.dumps({"R": R.tolist(), "t": t.tolist()}))
    code = main(["estimate", "--surface", "lemon", "--depth-initial", str(folder / "d0.npy"), "--force", str(row.force_n),
                 "--distance", str(row.distance_final_m), "--distance-initial", str(row.distance_initial_m), "--camera-pose",
                 str(folder / "pose.json"), "--nu", "0.3", "--friction", "0.7", "--distance-sd", "0"])
    r = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert code == (3 if r["warnings"] else 0) and r["route"] == "physics"
    lo, hi = r["E_95_pa"]
    assert lo < row.E_pa < hi and abs(r["E_pa"] / row.E_pa - 1) < 0.06
    assert r["budget_95_pct"]["nu"] == 0 and r["budget_95_pct"]["friction"] == 0 and r["budget_95_pct"]["encoder"] == 0
    assert 2 < r["budget_95_pct"]["registration"] < 6 and 2 < r["budget_95_pct"]["discretisation"] < 4
    assert 4 < 50 * (hi - lo) / r["E_pa"] < 12  # the half-width: the sources added in quadrature, near enough
    from ymlab.grasps import Grasp

    g = Grasp(center_m=np.array(r["grasp"]["center_m"]), closing=np.array(r["grasp"]["closing"]), approach=np.array(r["grasp"]["approach"]))
    assert grasp_pose_error(g, true_grasp)["centre_error_m"] < 2e-3
    assert r["squeeze_m"] == pytest.approx(row.distance_initial_m - row.distance_final_m - 2 * cfg.squeeze.approach_gap_m, rel=1e-9)


def test_the_command_line_says_what_is_missing(lemon_squeeze, capsys):
    from ymlab.__main__ import main

    folder, row, _, _ = lemon_squeeze
    base = ["estimate", "--depth-initial", str(folder / "d0.npy"), "--force", "1.0", "--distance", "0.03", "--distance-initial", "0.035"]
    assert main(base) == 2
    assert "--surface FILE" in capsys.readouterr().err
    assert main(base + ["--surface", "lemon", "--model", str(folder)]) == 2
    assert "not both" in capsys.readouterr().err
    assert main(base + ["--surface", "lemon", "--nu", "0.2", "0.3", "0.4"]) == 2
    assert "one value (known) or two" in capsys.readouterr().err
    assert main(base + ["--surface", "lemon", "--camera-pose", str(folder / "d0.npy")]) == 2
    assert "--camera-pose" in capsys.readouterr().err
    assert main(["estimate", "--depth-initial", str(folder / "d0.npy"), "--force", "1.0", "--distance", "0.0349",
                 "--distance-initial", "0.035", "--surface", "lemon"]) == 2
    assert "at least 0.1 mm" in capsys.readouterr().err


@pytest.mark.slow
def test_a_cut_gmsh_cannot_mesh_is_cut_again_a_hair_off_and_said(lemon_squeeze, monkeypatch):
    """Where gmsh cannot mesh the surface cut along the pads' outline at the registered grasp (it happens on some
    users' meshes), the route cuts it again 0.2° off and says so. E moves by less than half the interval's half-width:
    3.7 % on this grasp, the two meshes' noise under a 0.2° turn, which the extrapolation amplifies (the coarse and
    the fine g moved 1.0 and 0.4 % in opposite directions); the registration's error model holds such noise, since it
    was measured the same way."""
    import ymlab.references as references
    from ymlab.configs import Priors
    from ymlab.physics import estimate_from_surface
    from ymlab.objects import make_object
    from ymlab.pose import camera_in_grasp

    folder, row, true_grasp, cfg = lemon_squeeze
    args = (make_object("lemon"), np.load(folder / "d0.npy"), row.force_n, row.distance_initial_m, row.distance_final_m)
    kw = dict(camera=cfg.squeeze.camera, camera_pose=camera_in_grasp(true_grasp, cfg.squeeze.camera), squeeze=cfg.squeeze,
              priors=Priors(nu=(0.3, 0.3), friction=(0.7, 0.7)))
    plain = estimate_from_surface(*args, **kw)
    real, calls = references.extrapolated_squeeze, []

    def first_cut_fails(*a, **k):
        calls.append(a[1])
        if len(calls) == 1:
            raise ValueError("grasp 0: gmsh could not mesh the surface cut along its pads' outline at 0.002 m (PLC Error)")
        return real(*a, **k)

    monkeypatch.setattr(references, "extrapolated_squeeze", first_cut_fails)
    again = estimate_from_surface(*args, **kw)
    assert len(calls) == 2 and any("cut 0.2° about the closing axis" in w for w in again.warnings)
    assert abs(again.E_pa / plain.E_pa - 1) < 0.25 * (plain.E_high_pa - plain.E_low_pa) / plain.E_pa


def test_the_priors_of_a_sensor_model_carry_its_steps():
    from ymlab.physics import priors_for_sensors
    from ymlab.sensors import ROBOT_SENSORS, SensorNoise

    p = priors_for_sensors(SensorNoise(**ROBOT_SENSORS), nu=(0.3, 0.3))
    assert p.force_gain_sd == 0.02 and p.nu == (0.3, 0.3) and p.friction == Priors().friction
    assert p.force_offset_sd_n == pytest.approx(np.hypot(0.05, 0.01 / np.sqrt(12)), rel=1e-12)
    assert p.distance_sd_m == pytest.approx(np.hypot(5e-5, 1e-4 / np.sqrt(12)), rel=1e-12)  # 0.058 mm: the steps count
