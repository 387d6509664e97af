"""Force sensing and extraction (thesis §4.1.2): a noisy force-sensor model, Butterworth filtering, averaging.

The thesis's force is the average of the two pads' normal forces, each low-pass filtered (Butterworth) and then
averaged over a window during the hold, where gripper and object are static so filtering adds no error.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

#: Default sensor noise (N, standard deviation of white noise per sample at the physics rate). Fingertip
#: six-axis sensors of the size of these pads (e.g. ATI Nano17) resolve forces of a few mN; 0.02 N allows for
#: mounting, cabling and a 1 kHz bandwidth, and is some 1 % of the smallest squeeze force in the thesis's range.
DEFAULT_NOISE_N = 0.02


@dataclass(frozen=True)
class ForceFilter:
    """Butterworth low-pass (zero-phase) of ``order`` and ``cutoff_hz``, then a mean over ``window_s`` (s)."""

    order: int = 4
    cutoff_hz: float = 10.0
    window_s: float = 0.2

    def __post_init__(self):
        if self.order < 1 or self.cutoff_hz <= 0 or self.window_s <= 0:
            raise ValueError(f"bad force filter {self}")

    def window_samples(self, rate_hz: float) -> int:
        """Samples in the averaging window at ``rate_hz`` (Hz): round(window_s · rate)."""
        return int(round(self.window_s * rate_hz))


def add_sensor_noise(force_n: np.ndarray, sigma_n: float, rng: np.random.Generator) -> np.ndarray:
    """The force-sensor model: the true force plus white Gaussian noise of standard deviation ``sigma_n`` (N)."""
    if sigma_n < 0:
        raise ValueError("sensor noise must be >= 0")
    return force_n + sigma_n * rng.standard_normal(np.shape(force_n))


def butterworth_lowpass(trace: np.ndarray, rate_hz: float, order: int, cutoff_hz: float) -> np.ndarray:
    """Zero-phase Butterworth low-pass along axis 0 (``scipy.signal.butter`` + ``sosfiltfilt``)."""
    if not 0 < cutoff_hz < rate_hz / 2:
        raise ValueError(f"cutoff {cutoff_hz} Hz must lie below the Nyquist frequency {rate_hz / 2} Hz")
    sos = signal.butter(order, cutoff_hz, fs=rate_hz, output="sos")
    return signal.sosfiltfilt(sos, np.asarray(trace, float), axis=0)


@dataclass
class ExtractedForce:
    """Filtered traces (T, pads) in N, each pad's averaged force and their mean, the sample's force (N)."""

    filtered_n: np.ndarray
    per_pad_n: np.ndarray
    force_n: float


def extract_force(trace_n: np.ndarray, rate_hz: float, filt: ForceFilter = ForceFilter()) -> ExtractedForce:
    """The thesis's force: Butterworth-filter each pad's trace, average over the last ``filt.window_s`` of the
    trace, then average the pads. ``trace_n`` is (T,) or (T, pads)."""
    trace = np.asarray(trace_n, float)
    trace2 = trace[:, None] if trace.ndim == 1 else trace
    filtered = butterworth_lowpass(trace2, rate_hz, filt.order, filt.cutoff_hz)
    end = len(trace2)
    n = filt.window_samples(rate_hz)
    if n < 1 or n > end:
        raise ValueError(f"averaging window of {n} samples does not fit the {end} samples recorded")
    per_pad = filtered[end - n : end].mean(axis=0)
    return ExtractedForce(filtered if trace.ndim > 1 else filtered[:, 0], per_pad, float(per_pad.mean()))
