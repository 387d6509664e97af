"""The grasp estimated from the initial depth image (ymlab.pose) on SAPIEN renders of the rectangle."""
import numpy as np
import pytest

from ymlab.configs import CameraConfig, SqueezeConfig
from ymlab.gripper import GripperGeometry
from ymlab.objects import make_object
from ymlab.pose import (PoseConfig, SurfaceModel, DepthObservation, camera_in_grasp, check_depth_image, depth_points_m, estimate_grasp,
                        grasp_hypotheses, on_gripper, pose_of, render_score)


def box_distance_m(x, extents=(0.08, 0.05, 0.03)):
    """Distance of points to the surface of an axis-aligned box centred at the origin (m)."""
    h = np.asarray(extents) / 2
    q = np.abs(x) - h
    outside = np.linalg.norm(np.maximum(q, 0), axis=1)
    inside = np.minimum(q.max(axis=1), 0)
    return np.abs(outside + inside)


@pytest.fixture(scope="module")
def box_dataset(tmp_path_factory):
    """Two grasps on the rectangle, one sample each, 128² images."""
    from ymlab.dataset import DatasetConfig, generate

    config = DatasetConfig(objects=("rectangle",), samples_per_object=2, grasps_per_object=2, seed=4,
                           squeeze=SqueezeConfig(camera=CameraConfig(width_px=128, height_px=128)))
    folder = tmp_path_factory.mktemp("pose") / "data"
    index = generate(folder, config, workers=1, progress=False)
    return folder, index


def first_view(folder, index, gid):
    from ymlab.store import DatasetFolder

    store = DatasetFolder(folder)
    r = index[index.grasp_id == gid].iloc[0]
    depth, _ = store.depth_pair_m(int(r["sample"]), index)
    return store, store.config(), store.grasps("rectangle")[gid], depth, float(r.distance_initial_m)


def test_depth_points_lie_on_the_box_at_the_true_pose(box_dataset):
    folder, index = box_dataset
    for gid in (0, 1):
        _, cfg, grasp, depth, d0 = first_view(folder, index, gid)
        cam = cfg.squeeze.camera
        R, t = camera_in_grasp(grasp, cam)
        y = depth_points_m(depth, cam) @ R.T + t
        grip = on_gripper(y, d0)
        assert 0.02 < grip.mean() < 0.9  # the pad and finger are in view, and so is the box
        Q, p = pose_of(grasp)
        x = y[~grip] @ Q.T + p
        assert np.percentile(box_distance_m(x), 99) < 1e-4  # within 0.1 mm: the rays' signs and focal length are SAPIEN's
        shifted = x + 2e-3 * Q[:, 0]  # the same points 2 mm along the closing axis: most leave the faces they lay on
        assert np.median(box_distance_m(shifted)) > 1e-3


def test_estimated_grasp_explains_the_image_as_well_as_the_true_one(box_dataset):
    folder, index = box_dataset
    surface = make_object("rectangle")
    model = SurfaceModel(surface)
    config = PoseConfig()
    for gid in (0, 1):
        _, cfg, grasp, depth, d0 = first_view(folder, index, gid)
        cam = cfg.squeeze.camera
        R, t = camera_in_grasp(grasp, cam)
        est = estimate_grasp(surface, depth, cam, R, t, d0, cfg.squeeze, config, model)
        c_true, c_est = pose_of(grasp)[0][:, 0], pose_of(est.grasp)[0][:, 0]
        assert abs(c_true @ c_est) > np.cos(np.radians(2))  # the same face pair, up to the box's mirror
        w = d0 - 2 * cfg.squeeze.approach_gap_m
        p1 = est.grasp.center_m - 0.5 * w * c_est
        assert box_distance_m(p1[None])[0] < 5e-4  # the contact lies on the box
        obs = DepthObservation(depth, cam, R, t, d0, GripperGeometry(), config)
        Q, p = pose_of(grasp)
        true_cost = render_score(model, obs, Q, p, config.polish_stride, config.cap_m)
        off_cost = min(render_score(model, obs, Q, p + 1e-3 * Q[:, k], config.polish_stride, config.cap_m) for k in (1, 2))
        assert true_cost < 2e-5 < off_cost  # the true pose explains the image; 1 mm off along the face does not
        assert est.score_m < 2e-5  # the estimate explains it better than a pose 1 mm off
        assert est.hypotheses > 100 and len(est.candidates) == config.n_refine


def test_estimates_are_cached_and_fem_takes_the_grasps(box_dataset, tmp_path):
    from ymlab.analysis import fem_force_per_pa
    from ymlab.pose import dataset_grasp_estimates
    from ymlab.store import DatasetFolder

    folder, index = box_dataset
    table, grasps = dataset_grasp_estimates(folder, index, cache_dir=tmp_path, progress=False)
    assert sorted(grasps) == [("rectangle", 0), ("rectangle", 1)] and len(table) == 2
    again, grasps2 = dataset_grasp_estimates(folder, index, cache_dir=tmp_path, progress=False)
    assert np.array_equal(table.seconds, again.seconds)  # read back, not estimated again
    for k in grasps:  # a grasp read back is the grasp made, bit for bit: a reference meshed at either is the same
        for attr in ("center_m", "closing", "approach", "contact_m", "normal"):
            assert np.array_equal(getattr(grasps[k], attr), getattr(grasps2[k], attr)), attr
        assert grasps2[k].index == k[1]
    cfg = DatasetFolder(folder).config()
    own = {("rectangle", g): DatasetFolder(folder).grasps("rectangle")[g] for g in (0, 1)}
    assert np.array_equal(fem_force_per_pa(folder, index, cfg.nu, grasps=own), fem_force_per_pa(folder, index, cfg.nu))
    g_est = fem_force_per_pa(folder, index, cfg.nu, grasps=grasps)
    assert np.isfinite(g_est).all() and (g_est > 0).all()
    assert not np.array_equal(g_est, fem_force_per_pa(folder, index, cfg.nu))  # the estimated grasps are the ones squeezed
    with pytest.raises(KeyError, match="grasp 1"):
        fem_force_per_pa(folder, index, cfg.nu, grasps={("rectangle", 0): own[("rectangle", 0)]})


def test_hypotheses_are_chords_of_the_measured_width():
    model = SurfaceModel(make_object("rectangle"))
    Q, p = grasp_hypotheses(model, 0.05, PoseConfig(n_contacts=30, rolls=6))
    assert len(Q) == 180
    assert np.allclose(np.abs(Q[:, 1, 0]), 1, atol=1e-9)  # closing along ±y: the 50 mm chord
    assert np.allclose(p[:, 1], 0, atol=1e-9)
    assert np.allclose(np.einsum("kij,kil->kjl", Q, Q), np.eye(3), atol=1e-9)  # rotations
    with pytest.raises(ValueError, match="no chord"):
        grasp_hypotheses(model, 0.2, PoseConfig(max_draws=2000))


def test_gripper_mask_and_input_checks():
    g = GripperGeometry()
    centres = np.array([c for _, c, _ in g.boxes(0.05)])
    assert on_gripper(centres, 0.05).all()
    assert not on_gripper(np.array([[0.0, 0.0, 0.0], [0.0, 0.2, 0.0]]), 0.05).any()  # between the pads; far away
    cam = CameraConfig(width_px=16, height_px=16)
    with pytest.raises(ValueError, match="camera's is"):
        check_depth_image(np.ones((8, 8)), cam)
    with pytest.raises(ValueError, match="non-negative"):
        check_depth_image(-np.ones((16, 16)), cam)
    with pytest.raises(ValueError, match="sees nothing"):
        check_depth_image(np.zeros((16, 16)), cam)
    with pytest.raises(ValueError, match="rolls"):
        PoseConfig(rolls=0)
    with pytest.raises(ValueError, match="n_polish <= n_refine"):
        PoseConfig(n_polish=5)


def test_retry_keeps_the_first_accepted_attempt_and_never_one_whose_axis_misses():
    from ymlab.grasps import Grasp
    from ymlab.pose import PoseEstimate, PoseRetry, axis_meets_object, estimate_grasp_retried

    box = make_object("rectangle")  # 80 x 50 x 30 mm, centred at the origin
    c, a = np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])
    inside = Grasp(center_m=np.zeros(3), closing=c, approach=a, contact_m=np.array([0, -0.025, 0]), normal=-c)
    beyond = Grasp(center_m=np.array([0.05, 0.0, 0.0]), closing=c, approach=a, contact_m=np.array([0.04, -0.025, 0]), normal=-c)  # past the 40 mm edge
    assert axis_meets_object(box, inside) and not axis_meets_object(box, beyond)

    def run(costs_grasps, retry):
        seeds = []

        def attempt(k, cfg):
            seeds.append(cfg.seed)
            cost, g = costs_grasps[k]
            return PoseEstimate(grasp=g, score_m=cost, icp_rms_m=0.0, hypotheses=1, seconds=0.0)

        kept, made = estimate_grasp_retried(box, None, None, None, None, 0.05, config=PoseConfig(seed=2), retry=retry, attempt=attempt)
        return kept, made, seeds

    retry = PoseRetry(above_m=1e-4, attempts=3, seed_step=1000)
    kept, made, seeds = run([(5e-5, inside)], retry)  # accepted at once: no second look
    assert len(made) == 1 and kept is made[0] and seeds == [2]
    kept, made, seeds = run([(3e-4, inside), (8e-5, inside), (1e-6, inside)], retry)  # the first accepted is kept
    assert len(made) == 2 and kept is made[1] and seeds == [2, 1002]
    kept, made, seeds = run([(1e-6, beyond), (5e-4, inside), (2e-4, inside)], retry)  # cheapest, but its axis misses
    assert len(made) == 3 and kept is made[2] and seeds == [2, 1002, 2002]
    kept, made, _ = run([(3e-4, beyond), (2e-4, beyond), (4e-4, beyond)], retry)  # none meets: the cheapest
    assert kept is made[1]
    with pytest.raises(ValueError, match="above_m"):
        PoseRetry(above_m=0.0)
    with pytest.raises(ValueError, match="attempts"):
        PoseRetry(attempts=0)
    assert PoseRetry(attempts=3.0).attempts == 3 and isinstance(PoseRetry(seed_step=10.0).seed_step, int)


def test_retried_estimates_start_from_the_plain_estimate_and_are_cached(box_dataset, tmp_path):
    from ymlab.pose import PoseRetry, dataset_grasp_estimates

    folder, index = box_dataset
    plain, _ = dataset_grasp_estimates(folder, index, cache_dir=tmp_path, progress=False)
    every = PoseRetry(above_m=1e-9, attempts=2)  # no image is explained to 1 nm: every grasp is looked at twice
    table, grasps = dataset_grasp_estimates(folder, index, cache_dir=tmp_path, progress=False, retry=every)
    assert (table.attempts == 2).all() and np.array_equal(table.first_score_m, plain.score_m)  # attempt 0 is the plain estimate, from the cache
    assert (table.score_m <= table.first_score_m).all() and table.axis_meets_object.all()
    assert len(list(tmp_path.glob("*.npz"))) == 4  # one cache entry per (image, attempt)
    second, _ = dataset_grasp_estimates(folder, index, PoseConfig(seed=every.seed_step), cache_dir=tmp_path / "fresh", progress=False)
    assert np.array_equal(table.score_m, np.minimum(plain.score_m, second.score_m))  # attempt 1 is the plain estimate at seed 1000, made afresh
    lenient, _ = dataset_grasp_estimates(folder, index, cache_dir=tmp_path, progress=False, retry=PoseRetry(above_m=1.0))
    assert (lenient.attempts == 1).all() and np.array_equal(lenient.score_m, plain.score_m)


def test_retry_replay_matches_the_policy():
    from ymlab.pose import PoseRetry

    r = PoseRetry(above_m=1e-4, attempts=3)
    assert r.kept([5e-5, 1e-6, 1e-6], [True, True, True]) == (0, 1)  # accepted at once: later attempts are never made
    assert r.kept([3e-4, 9e-5, 1e-6], [True, True, True]) == (1, 2)
    assert r.kept([1e-6, 5e-4, 2e-4], [False, True, True]) == (2, 3)
    assert r.kept([3e-4, 2e-4, 4e-4], [False, False, False]) == (1, 3)
    assert PoseRetry(above_m=1e-4, attempts=1).kept([3e-4, 1e-6], [True, True]) == (0, 1)  # only as many as allowed
    with pytest.raises(ValueError, match="one cost"):
        r.kept([], [])



def test_an_estimate_read_back_is_the_estimate_made(tmp_path):
    """The pose cache keeps the grasp's closing and approach vectors as made (a frame made from them can differ in the
    last bit, and a reference meshed at the two grasps can differ by per cent); an entry of the older format, with
    the frame only, is still read, as its frame's columns."""
    from ymlab.grasps import Grasp
    from ymlab.pose import PoseEstimate, _load_estimate, _save_estimate

    closing = np.array([0.6, 0.8, 1e-9]) * (1 + 3e-16)  # a hair off unit length, as a rotated frame's columns are
    approach = np.array([-0.8, 0.6, 2e-9])
    e = PoseEstimate(Grasp(np.array([1e-3, 2e-3, 3e-3]), closing, approach, contact_m=np.array([0.0, 1e-3, 0.0]), normal=np.array([0.0, -1.0, 0.0])),
                     score_m=5e-6, icp_rms_m=2e-4, hypotheses=4800, seconds=1.5, candidates=[(5e-6, None, None), (7e-6, None, None)])
    Q, _ = pose_of(e.grasp)
    assert not np.array_equal(Q[:, 0], closing)  # the frame alone would not give the grasp back
    _save_estimate(e, tmp_path / "new.npz")
    back = _load_estimate(tmp_path / "new.npz")
    for attr in ("center_m", "closing", "approach", "contact_m", "normal"):
        assert np.array_equal(getattr(back.grasp, attr), getattr(e.grasp, attr)), attr
    assert (back.score_m, back.hypotheses, [c[0] for c in back.candidates]) == (5e-6, 4800, [5e-6, 7e-6])
    with np.load(tmp_path / "new.npz") as f:
        old = {k: f[k] for k in f.files if k not in ("closing", "approach")}
    np.savez(tmp_path / "old.npz", **old)
    legacy = _load_estimate(tmp_path / "old.npz")
    assert np.array_equal(legacy.grasp.closing, Q[:, 0]) and np.array_equal(legacy.grasp.approach, Q[:, 1])
