"""The SAPIEN squeeze: scene, coupling with the FEM, drive compliance, the depth camera."""
import numpy as np
import pytest

import ymlab
from ymlab.grasps import GraspSamplerConfig, sample_grasps
from ymlab.grasps import Grasp
from ymlab.simulation import SimObject, SqueezeConfig, SqueezeSimulator, grasp_response


@pytest.fixture(scope="module")
def lemon_setup():
    obj = SimObject.from_name("lemon")
    gs = sample_grasps(ymlab.make_object("lemon"), "lemon", GraspSamplerConfig(n_grasps=1, seed=0))
    grasp = gs[0]
    return obj, grasp, grasp_response(obj, grasp, 0.3, SqueezeConfig(), cache_dir=None)


@pytest.fixture(scope="module")
def headless():
    return SqueezeSimulator(SqueezeConfig(), render=False)


def test_headless_squeeze_matches_fem_and_closes(lemon_setup, headless):
    obj, grasp, resp = lemon_setup
    r = headless.run(obj, grasp, 1e5, 0.3, response=resp)
    assert r.depth_initial_m is None and r.depth_final_m is None
    assert r.distance_final_m < r.distance_initial_m
    assert r.squeeze_final_m > 0.5 * SqueezeConfig().squeeze_m
    assert r.force_n == pytest.approx(r.static_force_n, rel=5e-3)
    # and the static force is the FEM's own force at that squeeze, solved directly
    direct = ymlab.fem.squeeze(obj.mesh, grasp.center_m, grasp.closing, grasp.approach, r.squeeze_final_m, ymlab.Material(1e5, 0.3), friction=0.7)
    assert r.static_force_n == pytest.approx(direct.force_n, rel=2e-3)


def test_stiffer_object_closes_the_gripper_less(lemon_setup, headless):
    obj, grasp, resp = lemon_setup
    soft = headless.run(obj, grasp, 2e4, 0.3, response=resp)
    stiff = headless.run(obj, grasp, 5e5, 0.3, response=resp)
    assert stiff.distance_final_m > soft.distance_final_m + 1e-5
    assert stiff.force_n > 10 * soft.force_n


def test_same_seed_same_sample(lemon_setup, headless):
    obj, grasp, resp = lemon_setup
    a = headless.run(obj, grasp, 1e5, 0.3, response=resp, seed=4)
    b = headless.run(obj, grasp, 1e5, 0.3, response=resp, seed=4)
    c = headless.run(obj, grasp, 1e5, 0.3, response=resp, seed=5)
    assert np.array_equal(a.force_raw_n, b.force_raw_n) and a.force_n == b.force_n
    assert not np.array_equal(a.force_raw_n, c.force_raw_n)


def test_bad_inputs(lemon_setup, headless):
    obj, grasp, resp = lemon_setup
    with pytest.raises(ValueError, match="Young"):
        headless.run(obj, grasp, -1.0, 0.3, response=resp)
    with pytest.raises(ValueError, match="Poisson"):
        headless.run(obj, grasp, 1e5, 0.5, response=resp)
    with pytest.raises(ValueError, match="squeeze"):
        SqueezeConfig(squeeze_m=0.2)
    far = Grasp(grasp.center_m + np.array([0, 0, 0.2]), grasp.closing, grasp.approach, grasp.contact_m, grasp.normal)
    with pytest.raises(ValueError, match="never touch"):
        grasp_response(obj, far, 0.3, SqueezeConfig(), cache_dir=None)


def test_response_scales_and_interpolates(lemon_setup):
    _, _, resp = lemon_setup
    s = resp.squeeze_m[5]
    assert resp.force_n(3e4, s)[0] == pytest.approx(3e4 * resp.force_per_pa[5], rel=1e-12)
    assert (resp.force_n(1e5, -1e-3) == 0).all()
    mid = 0.5 * (resp.squeeze_m[5] + resp.squeeze_m[6])
    assert np.allclose(resp.surface_displacement(mid), 0.5 * (resp.surface_displacement_m[5] + resp.surface_displacement_m[6]))


@pytest.fixture(scope="module")
def rendering():
    from ymlab import vulkan

    if vulkan.configure() == "none":
        pytest.fail("no Vulkan device for SAPIEN: run `python -m ymlab.vulkan setup` (make setup does)")
    return SqueezeSimulator(SqueezeConfig(), render=True)


def test_depth_of_a_box_at_known_distance(rendering):
    sapien = rendering.sapien
    b = rendering.scene.create_actor_builder()
    b.add_box_visual(half_size=[0.01, 0.05, 0.05])
    box = b.build_kinematic(name="target")
    box.set_pose(sapien.Pose([0.06, 0.0, 0.0]))  # its near face at x = 0.05 m
    rendering.look(np.zeros(3), np.eye(3))  # camera at the origin looking along +x
    depth = rendering.depth()
    h, w = depth.shape
    assert depth[h // 2, w // 2] == pytest.approx(0.05, abs=5e-4)
    assert np.abs(depth[h // 4 : 3 * h // 4, w // 4 : 3 * w // 4] - 0.05).max() < 5e-4
    rendering.scene.remove_entity(box)


def test_rendered_squeeze_shows_contact(lemon_setup, rendering):
    obj, grasp, resp = lemon_setup
    r = rendering.run(obj, grasp, 1e5, 0.3, response=resp)
    c = SqueezeConfig().camera
    for d in (r.depth_initial_m, r.depth_final_m):
        assert d.shape == (c.height_px, c.width_px) and d.dtype == np.float32
        seen = d[d > 0]
        assert 0.2 < seen.size / d.size < 1.0
        assert 0.03 < np.median(seen) < 0.07  # the object and the pad, about 5 cm away
    both = (r.depth_initial_m > 0) & (r.depth_final_m > 0)
    change = np.abs(r.depth_final_m - r.depth_initial_m)[both]
    assert change.max() > 1e-3  # the pad moved and the surface around it is pressed in


def test_scene_has_no_gravity(headless):
    import sapien

    assert np.allclose(sapien.physx.get_scene_config().gravity, 0.0)
    # without contact the fingers hold their targets: nothing pulls them
    q = np.array([0.03, 0.02], np.float32)
    headless.gripper.set_qpos(q)
    headless.gripper.set_qvel(np.zeros(2, np.float32))
    for j, target in zip(headless.joints, q):
        j.set_drive_target(float(target))
    for _ in range(200):
        headless.scene.step()
    assert np.allclose(headless.gripper.get_qpos(), q, atol=1e-6)


def test_nu_interpolated_response_matches_direct_solves(lemon_mesh):
    from ymlab.grasps import GraspSamplerConfig, sample_grasps
    from ymlab.objects import make_object
    from ymlab.simulation import SimObject, grasp_response, nu_grid, nu_response

    grid = nu_grid((0.2, 0.45), 8)
    assert grid[0] == pytest.approx(0.2) and grid[-1] == pytest.approx(0.45) and np.all(np.diff(grid) > 0)
    obj = SimObject("lemon", lemon_mesh)
    grasp = sample_grasps(make_object("lemon"), "lemon", GraspSamplerConfig(n_grasps=1, seed=4))[0]
    cfg = SqueezeConfig()
    interp = nu_response(obj, grasp, (0.2, 0.45), 8, cfg, cache_dir=None)
    at_grid = interp.at(float(grid[3]))
    direct_grid = grasp_response(obj, grasp, float(grid[3]), cfg, cache_dir=None)
    assert np.allclose(at_grid.force_per_pa, direct_grid.force_per_pa, rtol=1e-12, atol=0)
    for nu in (0.27, 0.41):
        direct = grasp_response(obj, grasp, nu, cfg, cache_dir=None)
        r = interp.at(nu)
        assert np.abs(r.force_per_pa[1:] / direct.force_per_pa[1:] - 1).max() < 3e-3
        assert np.abs(r.surface_displacement_m - direct.surface_displacement_m).max() < 0.02 * np.abs(direct.surface_displacement_m).max()
    lo, hi = (grasp_response(obj, grasp, v, cfg, cache_dir=None).force_per_pa[-1].mean() for v in (0.2, 0.45))
    assert 1.1 < hi / lo < 1.4  # a less compressible object pushes back harder: ν matters to F by tens of per cent
    with pytest.raises(ValueError, match="outside"):
        interp.at(0.1)
    with pytest.raises(ValueError):
        nu_grid((0.3, 0.6), 4)


def test_drive_plan_phases_without_sapien():
    from ymlab.simulation import drive_plan

    cfg = SqueezeConfig()
    q_c = np.array([0.025, 0.027])  # each pad's first contact, m from the grasp centre
    plan = drive_plan(q_c, cfg)
    n_close, n_settle, n_squeeze, n_hold = cfg.phase_steps()
    t = plan.targets_m
    assert t.shape == (n_close + n_settle + n_squeeze + n_hold, 2)
    np.testing.assert_allclose(t[0], q_c + cfg.approach_gap_m + cfg.pregrasp_gap_m)
    np.testing.assert_allclose(t[n_close - 1 : n_close + n_settle], np.tile(q_c + cfg.approach_gap_m, (n_settle + 1, 1)))
    np.testing.assert_allclose(t[-n_hold:], np.tile(q_c - cfg.squeeze_m / 2, (n_hold, 1)))
    assert (np.diff(t, axis=0) <= 1e-15).all()  # the fingers only ever close
    # the squeeze phase closes each finger uniformly by approach gap + squeeze / 2, at the configured speed to 1 %
    steps = -np.diff(t[n_close + n_settle : n_close + n_settle + n_squeeze], axis=0)
    np.testing.assert_allclose(steps, (cfg.approach_gap_m + cfg.squeeze_m / 2) / (n_squeeze - 1), rtol=1e-9)
    assert steps.max() == pytest.approx(cfg.squeeze_speed_m_s * cfg.timestep_s, rel=0.01)
    assert plan.initial_index == n_close + n_settle - 1
    with pytest.raises(ValueError, match="wider than the gripper"):
        drive_plan(np.array([0.045, 0.03]), cfg)
    with pytest.raises(ValueError, match="past the grasp centre"):
        drive_plan(np.array([0.001, 0.03]), cfg)


def test_drive_stiffness_drawn_per_squeeze_sets_the_drives_compliance(lemon_setup, headless):
    """With ``drive_stiffness_rel_sigma`` each squeeze's drives have k = k0 (1 + σ z) from the sample's seed, and
    the tip distance follows that k: at rest the fingers lag their targets by about 2F/k (0.91-0.94 of it as
    measured with SAPIEN's drives), so the distance no longer encodes F alone."""
    from ymlab.dataset import DatasetConfig
    from ymlab.simulation import drive_plan, episode_drive_stiffness

    obj, grasp, resp = lemon_setup
    cfg = SqueezeConfig(drive_stiffness_rel_sigma=0.1)
    ks = np.array([episode_drive_stiffness(cfg, s) for s in range(400)])
    assert ks.std() / 5e4 == pytest.approx(0.1, rel=0.15) and ks.min() >= 5e4 * 0.7 and ks.max() <= 5e4 * 1.3
    assert episode_drive_stiffness(cfg, 7) == episode_drive_stiffness(cfg, 7) and episode_drive_stiffness(SqueezeConfig(), 7) == 5e4
    sim = SqueezeSimulator(cfg, render=False)
    target = drive_plan(resp.contact_offsets_m, cfg).targets_m[-1].sum()
    soft_drive, stiff_drive = int(np.argmin(ks[:50])), int(np.argmax(ks[:50]))
    lags, ratio = {}, {}
    for seed in (soft_drive, stiff_drive):
        r = sim.run(obj, grasp, 3e5, 0.3, response=resp, seed=seed)
        assert r.drive_stiffness_n_m == pytest.approx(ks[seed])
        lags[seed] = r.distance_final_m - target
        ratio[seed] = lags[seed] * r.drive_stiffness_n_m / (2 * r.force_n)
    assert all(0.8 < v < 1.2 for v in ratio.values())
    assert lags[soft_drive] / lags[stiff_drive] - 1 > 0.7 * (ks[stiff_drive] / ks[soft_drive] - 1)  # the k ratio is 1.52 here
    ideal = headless.run(obj, grasp, 3e5, 0.3, response=resp, seed=soft_drive)  # σ = 0: the nominal drives, as before
    assert ideal.drive_stiffness_n_m == 5e4 and ideal.distance_final_m != pytest.approx(target + lags[soft_drive], rel=1e-4)
    assert "drive_stiffness_rel_sigma" not in DatasetConfig().to_json()  # old datasets keep their hash
    varied = DatasetConfig(squeeze=cfg)
    assert DatasetConfig.from_json(varied.to_json()) == varied
    for bad in (-0.1, 0.4, float("nan")):
        with pytest.raises(ValueError, match="drive_stiffness_rel_sigma"):
            SqueezeConfig(drive_stiffness_rel_sigma=bad)
