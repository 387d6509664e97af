"""Force extraction on traces with known answers."""
import numpy as np
import pytest

from ymlab.forces import ForceFilter, add_sensor_noise, butterworth_lowpass, extract_force


def test_level_in_white_noise_within_0p2_percent():
    rate, level = 1000.0, 2.0
    t = np.arange(600) / rate
    true = np.where(t < 0.2, level * t / 0.2, level)  # a ramp, then a hold
    traces = np.stack([true, true], axis=1)
    for seed in range(20):
        noisy = add_sensor_noise(traces, 0.02, np.random.default_rng(seed))
        ext = extract_force(noisy, rate, ForceFilter(order=4, cutoff_hz=10, window_s=0.2))
        assert ext.force_n == pytest.approx(level, rel=2e-3)


def test_butterworth_passes_dc_and_removes_high_frequencies():
    rate = 1000.0
    t = np.arange(2000) / rate
    x = 1.0 + 0.5 * np.sin(2 * np.pi * 200 * t)
    y = butterworth_lowpass(x, rate, order=4, cutoff_hz=10)
    assert np.abs(y[200:-200] - 1.0).max() < 1e-3  # 200 Hz is attenuated by (200/10)^8 (twice: zero phase)
    slow = np.sin(2 * np.pi * 1.0 * t)
    assert np.abs(butterworth_lowpass(slow, rate, 4, 10)[200:-200] - slow[200:-200]).max() < 1e-3
    with pytest.raises(ValueError, match="Nyquist"):
        butterworth_lowpass(x, rate, 4, 600)


def test_extraction_errors():
    with pytest.raises(ValueError):
        ForceFilter(order=0)
    with pytest.raises(ValueError, match="window"):
        extract_force(np.ones(50), 1000.0, ForceFilter(window_s=0.2))
    with pytest.raises(ValueError):
        add_sensor_noise(np.ones(3), -1.0, np.random.default_rng(0))
