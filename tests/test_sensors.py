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
