"""Sensor noise applied after simulation: more force noise, and depth-camera noise with quantisation.

The force the estimators see is the extraction of :mod:`ymlab.forces` (zero-phase Butterworth, mean over the
hold window, pads averaged), a linear map of the trace. White noise of standard deviation σ per sample at the
physics rate therefore reaches the extracted force as Gaussian noise of standard deviation k·σ, with the gain
k = ‖w‖₂ / √pads of the extraction's weights w (:func:`extraction_noise_gain`). A dataset recorded with
σ₀ becomes one with σ ≥ σ₀ by adding independent noise of standard deviation k·√(σ² − σ₀²) to its forces: the
same in distribution as simulating at σ, without simulating again.

A consumer depth camera (e.g. an active-stereo camera at its minimum range) reports depth with a noise of the
order of 0.1 mm at 5 cm and in integer steps of its depth unit (commonly 0.1 mm or 1 mm). :func:`noisy_depth`
adds Gaussian noise of ``depth_sigma_m`` to every pixel that sees the object, then rounds to
``depth_quantum_m``; pixels that see nothing stay 0.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .forces import ForceFilter, butterworth_lowpass

#: Seed streams of the noise added after simulation, so that test-time noise never repeats the dataset's own
#: (``default_rng([seed, i])``) or another kind's: force noise of sample i comes from [seed, FORCE_NOISE_STREAM, i],
#: depth noise of its image j (0 initial, 1 final) from [seed, DEPTH_NOISE_STREAM, 2 i + j].
FORCE_NOISE_STREAM = 7
DEPTH_NOISE_STREAM = 11


@dataclass(frozen=True)
class SensorNoise:
    """Noise to apply to a dataset's measurements (SI units). ``force_sigma_n``: the total white force noise σ
    per sample (N; None keeps the dataset's); ``depth_sigma_m``, ``depth_quantum_m``: depth noise and step (m)."""

    force_sigma_n: float | None = None
    depth_sigma_m: float = 0.0
    depth_quantum_m: float = 0.0
    seed: int = 0

    def __post_init__(self):
        if self.force_sigma_n is not None and not (np.isfinite(self.force_sigma_n) and self.force_sigma_n >= 0):
            raise ValueError(f"force noise must be a finite σ >= 0 N, got {self.force_sigma_n}")
        if not (0 <= self.depth_sigma_m < 0.01 and 0 <= self.depth_quantum_m < 0.01):
            raise ValueError(f"depth noise and quantum must lie in [0, 1 cm), got {self.depth_sigma_m}, {self.depth_quantum_m} m")

    @property
    def touches_depth(self) -> bool:
        return self.depth_sigma_m > 0 or self.depth_quantum_m > 0


def extraction_weights(n_samples: int, rate_hz: float, filt: ForceFilter = ForceFilter()) -> np.ndarray:
    """The weights w (n_samples,) with extracted force = w · trace for one pad: the filter is linear, so w is the
    extraction applied to each unit impulse."""
    filtered = butterworth_lowpass(np.eye(n_samples), rate_hz, filt.order, filt.cutoff_hz)
    n = filt.window_samples(rate_hz)
    return filtered[n_samples - n :].mean(axis=0)


def extraction_noise_gain(n_samples: int, rate_hz: float, filt: ForceFilter = ForceFilter(), pads: int = 2) -> float:
    """k: the standard deviation of the extracted force per newton of white noise on each pad's trace."""
    return float(np.linalg.norm(extraction_weights(n_samples, rate_hz, filt)) / np.sqrt(pads))


def squeeze_noise_gain(squeeze) -> float:
    """k of :func:`extraction_noise_gain` for the trace length of a :class:`ymlab.simulation.SqueezeConfig`."""
    return extraction_noise_gain(sum(squeeze.phase_steps()), 1.0 / squeeze.timestep_s, squeeze.force_filter)


def force_noise_normals(samples, seed: int) -> np.ndarray:
    """One standard normal per sample index, sample i's from ``default_rng([seed, FORCE_NOISE_STREAM, i])``
    (split-independent)."""
    return np.array([np.random.default_rng([seed, FORCE_NOISE_STREAM, int(i)]).standard_normal() for i in np.atleast_1d(samples)])


def noisy_forces(force_n, recorded_sigma_n: float, sigma_n: float, gain: float, z) -> np.ndarray:
    """Extracted forces recorded at noise σ₀ made into forces at σ ≥ σ₀: F + k·√(σ² − σ₀²)·z for standard normals
    ``z`` (one per force), independent of the recorded noise."""
    if sigma_n < recorded_sigma_n - 1e-15:
        raise ValueError(f"the dataset was recorded with force noise σ = {recorded_sigma_n} N; it cannot be made less noisy ({sigma_n} N)")
    z = np.asarray(z, float)
    if z.shape != np.shape(force_n):
        raise ValueError("need one standard normal per force")
    return np.asarray(force_n, float) + gain * np.sqrt(max(sigma_n**2 - recorded_sigma_n**2, 0.0)) * z


def noisy_depth(depth_m: np.ndarray, sigma_m: float, quantum_m: float, rng: np.random.Generator) -> np.ndarray:
    """Depth images (m; 0 where nothing is seen) with Gaussian noise σ on seen pixels, rounded to ``quantum_m``."""
    d = np.asarray(depth_m, np.float32)
    seen = d > 0
    out = d + np.float32(sigma_m) * rng.standard_normal(d.shape, dtype=np.float32) if sigma_m > 0 else d.copy()
    if quantum_m > 0:
        out = np.float32(quantum_m) * np.round(out / np.float32(quantum_m))
    return np.where(seen, np.maximum(out, np.float32(1e-6)), np.float32(0))


def forces_at_noise(folder: str | Path, index, sigma_n: float, seed: int = 0) -> np.ndarray:
    """The index's extracted forces (N) as a force sensor of white noise σ = ``sigma_n`` (N per sample, at least the
    dataset's) would have given them: :func:`ymlab.sensors.noisy_forces`, sample i's normal from [seed, FORCE_NOISE_STREAM, i]."""
    from .store import DatasetFolder

    config = DatasetFolder(folder).config()
    z = force_noise_normals(index["sample"].to_numpy(), seed)
    F = noisy_forces(index.force_n.to_numpy(), config.squeeze.force_noise_n, sigma_n, squeeze_noise_gain(config.squeeze), z)
    return np.maximum(F, 1e-6)  # a force sensor reads a squeeze as pushing, however noisy
