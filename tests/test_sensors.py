"""Sensor noise after simulation: the extraction's noise gain, more force noise, depth noise and quantisation."""
import numpy as np
import pytest

from ymlab.forces import ForceFilter, extract_force
from ymlab.sensors import SensorNoise, extraction_noise_gain, extraction_weights, noisy_depth, noisy_forces, squeeze_noise_gain
from ymlab.simulation import SqueezeConfig


def test_extraction_is_the_weights_dot_the_trace():
    rng = np.random.default_rng(0)
    trace = rng.standard_normal((525, 2)) + np.linspace(0, 3, 525)[:, None]
    w = extraction_weights(525, 1000.0, ForceFilter())
    assert extract_force(trace, 1000.0).force_n == pytest.approx(float((w @ trace).mean()), rel=1e-12)
    assert w.sum() == pytest.approx(1.0, abs=1e-6)  # a constant force passes unchanged


def test_noise_gain_matches_monte_carlo():
    cfg = SqueezeConfig()
    n = sum(cfg.phase_steps())
    k = squeeze_noise_gain(cfg)
    assert k == pytest.approx(extraction_noise_gain(n, 1 / cfg.timestep_s, cfg.force_filter))
    rng = np.random.default_rng(1)
    draws = [extract_force(rng.standard_normal((n, 2)), 1000.0).force_n for _ in range(3000)]
    assert np.std(draws) == pytest.approx(k, rel=0.05)  # 3000 draws: the std's standard error is 1.3 %
    assert 0.01 < k < 0.2  # a 10 Hz low-pass and a 0.2 s mean shrink white noise at 1 kHz by an order of magnitude


def test_noisy_forces_adds_the_missing_variance_only():
    F = np.full(20000, 5.0)
    z = np.random.default_rng(2).standard_normal(F.shape)
    assert np.array_equal(noisy_forces(F, 0.02, 0.02, 0.05, z), F)
    more = noisy_forces(F, 0.6, 1.0, 0.05, z)
    assert np.std(more - F) == pytest.approx(0.05 * 0.8, rel=0.02)
    with pytest.raises(ValueError, match="less noisy"):
        noisy_forces(F, 0.02, 0.01, 0.05, z)
    with pytest.raises(ValueError, match="one standard normal"):
        noisy_forces(F, 0.02, 0.1, 0.05, z[:3])


def test_noisy_depth():
    d = np.zeros((200, 200), np.float32)
    d[50:150, 50:150] = 0.05
    out = noisy_depth(d, 1e-4, 0.0, np.random.default_rng(3))
    assert (out[d == 0] == 0).all()
    assert np.std(out[d > 0] - 0.05) == pytest.approx(1e-4, rel=0.05)
    q = noisy_depth(d + np.float32(3.3e-5) * (d > 0), 0.0, 1e-4, np.random.default_rng(3))
    seen = q[d > 0]
    assert np.allclose(seen / 1e-4, np.round(seen / 1e-4), atol=1e-3) and np.allclose(seen, 0.05, atol=5e-5)
    with pytest.raises(ValueError):
        SensorNoise(depth_sigma_m=0.5)
    with pytest.raises(ValueError):
        SensorNoise(force_sigma_n=-1.0)


def test_a_drift_reaches_the_extraction_at_its_weighted_time():
    """A linear drift d·t since the start of the trace adds d·t_w to the extracted force, t_w = Σ wᵢ tᵢ, which
    lies inside the hold window (the extraction averages its last 0.2 s)."""
    from ymlab.sensors import extraction_time_s

    cfg = SqueezeConfig()
    n, rate = sum(cfg.phase_steps()), 1 / cfg.timestep_s
    t = np.arange(n) / rate
    t_w = extraction_time_s(n, rate, cfg.force_filter)
    base = np.full((n, 2), 4.0)
    drift = 0.3  # N/s
    assert extract_force(base + drift * t[:, None], rate, cfg.force_filter).force_n == pytest.approx(4.0 + drift * t_w, rel=1e-9)
    assert t[-1] - cfg.force_filter.window_s - 0.05 < t_w < t[-1]


def test_force_steps_dithered_by_noise_add_the_uniform_variance():
    """A sensor that rounds the trace to steps q, with white noise σ ≥ q/2 before it: the extracted force's spread
    is k·√(σ² + q²/12) (Monte Carlo over 2000 traces); with σ < q/2 the model is refused."""
    from ymlab.sensors import force_sensor_errors

    cfg = SqueezeConfig()
    n, rate = sum(cfg.phase_steps()), 1 / cfg.timestep_s
    k = extraction_noise_gain(n, rate, cfg.force_filter)
    sigma, q = 0.05, 0.1
    rng = np.random.default_rng(3)
    draws = [extract_force(q * np.round((3.0 + sigma * rng.standard_normal((n, 2))) / q), rate, cfg.force_filter).force_n for _ in range(2000)]
    noise = SensorNoise(force_quantum_n=q)
    model = force_sensor_errors(np.full(20000, 3.0) + k * sigma * np.random.default_rng(4).standard_normal(20000), np.arange(20000), noise, n, rate,
                                cfg.force_filter, white_sigma_n=sigma)
    assert np.std(draws) == pytest.approx(k * np.sqrt(sigma**2 + q**2 / 12), rel=0.06)
    assert np.std(model) == pytest.approx(np.std(draws), rel=0.06) and np.mean(draws) == pytest.approx(3.0, abs=2e-3)
    with pytest.raises(ValueError, match="dithered"):
        force_sensor_errors([3.0], [0], noise, n, rate, cfg.force_filter, white_sigma_n=0.02)


def test_gain_offset_and_encoder_errors_are_per_episode_and_seeded():
    from ymlab.sensors import force_sensor_errors, measured_distances

    samples = np.arange(5000)
    F = np.full(len(samples), 5.0)
    gain = force_sensor_errors(F, samples, SensorNoise(force_gain_sigma=0.02, seed=1), 525, 1000.0)
    assert np.std(gain / F - 1) == pytest.approx(0.02, rel=0.05) and abs(np.mean(gain / F - 1)) < 0.002
    offset = force_sensor_errors(F, samples, SensorNoise(force_offset_sigma_n=0.05, seed=1), 525, 1000.0)
    assert np.std(offset - F) == pytest.approx(0.05, rel=0.05)
    # a sample's error depends on its index and the seed only, not on which rows are asked for
    again = force_sensor_errors(F[::-7], samples[::-7], SensorNoise(force_gain_sigma=0.02, seed=1), 525, 1000.0)
    np.testing.assert_array_equal(again, gain[::-7])
    assert not np.allclose(force_sensor_errors(F, samples, SensorNoise(force_gain_sigma=0.02, seed=2), 525, 1000.0), gain)
    d0, d1 = np.full(len(samples), 0.052), np.full(len(samples), 0.048)
    m0, m1 = measured_distances(d0, d1, samples, SensorNoise(distance_sigma_m=5e-5, distance_quantum_m=1e-4))
    assert np.allclose(m0 / 1e-4, np.round(m0 / 1e-4)) and np.allclose(m1 / 1e-4, np.round(m1 / 1e-4))
    assert np.std(m0 - d0) == pytest.approx(np.sqrt(5e-5**2 + 1e-4**2 / 12), rel=0.1)
    assert np.corrcoef(m0 - d0, m1 - d1)[0, 1] < 0.05  # the two readings' errors are independent


def test_stereo_camera_noise_range_and_edges():
    """σ grows as z² (a plane at 25 cm is 25 × noisier than one at 5 cm); pixels nearer than the minimum range
    read 0; a square seen against nothing loses a band of ``depth_edge_px`` along its outline."""
    from ymlab.sensors import D405_LIKE, camera_depth, depth_edges

    c = 0.01
    near, far = np.full((64, 64), 0.05, np.float32), np.full((64, 64), 0.25, np.float32)
    n = SensorNoise(depth_sigma_z2_per_m=c)
    s_near = np.std(camera_depth(near, n, np.random.default_rng(0)) - near)
    s_far = np.std(camera_depth(far, n, np.random.default_rng(0)) - far)
    assert s_near == pytest.approx(c * 0.05**2, rel=0.03) and s_far / s_near == pytest.approx(25.0, rel=0.03)
    assert not camera_depth(near, SensorNoise(depth_min_range_m=0.07), np.random.default_rng(0)).any()  # the thesis's 5 cm: no depth at all
    square = np.zeros((40, 40), np.float32)
    square[10:30, 10:30] = 0.2
    for px in (1, 2, 3):
        seen = camera_depth(square, SensorNoise(depth_edge_px=px), np.random.default_rng(0)) > 0
        assert seen.sum() == (20 - 2 * px) ** 2
    step = np.full((10, 10), 0.20, np.float32)
    step[:, 5:] = 0.21  # a 1 cm step is an edge; a 1 mm slope is not
    assert depth_edges(step, 1)[:, 4:6].all() and depth_edges(step, 1).sum() == 20
    step[:, 5:] = 0.201
    assert not depth_edges(step, 1).any()
    assert D405_LIKE["depth_sigma_z2_per_m"] == pytest.approx(0.0099, rel=0.02)
    with pytest.raises(ValueError, match="depth_edge_px"):
        SensorNoise(depth_edge_px=-1)


def test_error_sources_one_at_a_time_and_together():
    from ymlab.sensors import ROBOT_SENSORS, error_sources

    sources = error_sources(seed=4, without=("depth_min_range_m",))
    assert sources["force gain"].force_gain_sigma == ROBOT_SENSORS["force_gain_sigma"] and not sources["force gain"].touches_distance
    assert sources["encoder"].touches_distance and not sources["encoder"].touches_force and not sources["encoder"].touches_depth
    assert sources["depth camera"].depth_min_range_m == 0 and sources["depth camera"].depth_sigma_z2_per_m > 0
    together = sources["all together"]
    assert together.touches_force and together.touches_distance and together.touches_depth and together.seed == 4
    assert together.depth_min_range_m == 0 and together.force_gain_sigma == ROBOT_SENSORS["force_gain_sigma"]


def test_model_based_estimate_under_each_sensor(tiny_dataset):
    from ymlab.analysis import model_based_predictions, model_based_with_sensors, with_errors
    from ymlab.dataset import load_index
    from ymlab.sensors import SensorNoise

    index = load_index(tiny_dataset)
    ideal = with_errors(model_based_with_sensors(tiny_dataset, index, SensorNoise()))
    assert np.allclose(ideal.E_pred_pa, model_based_predictions(index).E_pred_pa, rtol=1e-12)
    # the encoder branch reads g from the FEM's response at the measured squeeze: with a vanishing encoder error it
    # must give the sample's own g back (the response curve, at the dataset's ν)
    tiny = model_based_with_sensors(tiny_dataset, index, SensorNoise(distance_sigma_m=1e-12, seed=1))
    assert np.allclose(tiny.E_pred_pa, ideal.E_pred_pa, rtol=1e-4)  # d0 - d1 - 2 gap matches the stored squeeze to ~1e-5
    # a gain error propagates one-to-one into E: E'/E_ideal = 1 + σ z per episode
    gain = model_based_with_sensors(tiny_dataset, index, SensorNoise(force_gain_sigma=0.05, seed=1))
    ratio = gain.E_pred_pa.to_numpy() / ideal.E_pred_pa.to_numpy()
    assert 0.01 < np.std(ratio) < 0.1 and np.abs(ratio - 1).max() < 0.25
    # encoder noise: g is read at the measured squeeze, so E moves, by about its share of the 3 mm squeeze
    enc = model_based_with_sensors(tiny_dataset, index, SensorNoise(distance_sigma_m=1e-4, seed=1))
    rel = enc.E_pred_pa.to_numpy() / ideal.E_pred_pa.to_numpy() - 1
    assert 0.01 < np.abs(rel).max() < 0.5 and np.std(rel) > 0.005
