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

Beyond white noise, :class:`SensorNoise` models what a robot's sensors add, each drawn once per
episode (sample) from its own seed stream:

- force sensor: a gain error (relative σ), an offset left after taring (N) and a linear drift from the start of
  the episode (N/s), which the extraction turns into drift × t_w with t_w = Σ wᵢ tᵢ its weighted time
  (:func:`extraction_time_s`); a quantisation step q, which with white noise of σ ≥ q/2 dithering it adds
  uniform error of variance q²/12 per sample, k·q/√12 after extraction (refused where the noise cannot dither);
- gripper: encoder noise and quantisation on both tip-distance readings;
- depth camera (active stereo): a noise σ(z) = c z² growing with depth (Grunnet-Jepsen et al., Intel
  RealSense white papers: δz = z² · subpixel / (f · baseline)); pixels nearer than the camera's minimum range
  and pixels within a few of a depth edge (object outline, or a jump of more than :data:`DEPTH_EDGE_JUMP_M`)
  read 0, as a stereo camera returns no depth there. :data:`D405_LIKE` gives a D405-like camera's levels.

The levels of :data:`ROBOT_SENSORS` are plausible orders of magnitude chosen for illustration, not a
datasheet; set them from your sensors' specifications.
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
FORCE_ERROR_STREAM = 13  # gain, offset, drift of sample i: [seed, FORCE_ERROR_STREAM, i]
DISTANCE_NOISE_STREAM = 17  # encoder noise of sample i's two readings: [seed, DISTANCE_NOISE_STREAM, i]
#: a depth step larger than this (m) between neighbouring pixels counts as an edge (no stereo match there)
DEPTH_EDGE_JUMP_M = 0.003


def tip_squeeze_m(distance_initial_m, distance_final_m, approach_gap_m: float):
    """The squeeze the gripper's tips measure (m): δ = d_initial − d_final − 2·approach gap, at least 1 µm."""
    return np.maximum(np.asarray(distance_initial_m, float) - np.asarray(distance_final_m, float) - 2 * approach_gap_m, 1e-6)


@dataclass(frozen=True)
class SensorNoise:
    """Noise and errors to apply to a dataset's measurements (SI units; see the module docstring).

    ``force_sigma_n``: the total white force noise σ per sample (N; None keeps the dataset's);
    ``depth_sigma_m``, ``depth_quantum_m``: white depth noise and step (m); the rest are 0 (ideal) by default:
    ``force_gain_sigma`` (relative), ``force_offset_sigma_n`` (N), ``force_drift_sigma_n_s`` (N/s),
    ``force_quantum_n`` (N), ``distance_sigma_m`` and ``distance_quantum_m`` (m, per reading),
    ``depth_sigma_z2_per_m`` (c of σ = c z², 1/m), ``depth_min_range_m`` (m), ``depth_edge_px`` (pixels)."""

    force_sigma_n: float | None = None
    depth_sigma_m: float = 0.0
    depth_quantum_m: float = 0.0
    seed: int = 0
    force_gain_sigma: float = 0.0
    force_offset_sigma_n: float = 0.0
    force_drift_sigma_n_s: float = 0.0
    force_quantum_n: float = 0.0
    distance_sigma_m: float = 0.0
    distance_quantum_m: float = 0.0
    depth_sigma_z2_per_m: float = 0.0
    depth_min_range_m: float = 0.0
    depth_edge_px: int = 0

    def __post_init__(self):
        if self.force_sigma_n is not None and not (np.isfinite(self.force_sigma_n) and self.force_sigma_n >= 0):
            raise ValueError(f"force noise must be a finite σ >= 0 N, got {self.force_sigma_n}")
        if not (0 <= self.depth_sigma_m < 0.01 and 0 <= self.depth_quantum_m < 0.01):
            raise ValueError(f"depth noise and quantum must lie in [0, 1 cm), got {self.depth_sigma_m}, {self.depth_quantum_m} m")
        limits = {"force_gain_sigma": 0.5, "force_offset_sigma_n": 100.0, "force_drift_sigma_n_s": 100.0, "force_quantum_n": 10.0,
                  "distance_sigma_m": 0.01, "distance_quantum_m": 0.01, "depth_sigma_z2_per_m": 1.0, "depth_min_range_m": 1.0}
        for name, hi in limits.items():
            v = getattr(self, name)
            if not (np.isfinite(v) and 0 <= v < hi):
                raise ValueError(f"{name} must lie in [0, {hi}), got {v}")
        if isinstance(self.depth_edge_px, bool) or not isinstance(self.depth_edge_px, (int, np.integer)) or not 0 <= self.depth_edge_px <= 20:
            raise ValueError(f"depth_edge_px must be a whole number in [0, 20], got {self.depth_edge_px!r}")

    @property
    def touches_depth(self) -> bool:
        return any(v > 0 for v in (self.depth_sigma_m, self.depth_quantum_m, self.depth_sigma_z2_per_m, self.depth_min_range_m, self.depth_edge_px))

    @property
    def touches_force(self) -> bool:
        return self.force_sigma_n is not None or any(v > 0 for v in (self.force_gain_sigma, self.force_offset_sigma_n,
                                                                         self.force_drift_sigma_n_s, self.force_quantum_n))

    @property
    def touches_distance(self) -> bool:
        return self.distance_sigma_m > 0 or self.distance_quantum_m > 0

    @property
    def touches_anything(self) -> bool:
        """Whether this model changes any measurement (force, depth or distance); False: the ideal sensors."""
        return self.touches_force or self.touches_depth or self.touches_distance


#: a D405-like active-stereo camera at 848 × 480: baseline 18 mm, 87° horizontal field of view, subpixel 0.08
#: (assumed), so c = 0.08 / (f · 0.018 m) with f = 424 / tan(43.5°) px; minimum range 70 mm at that resolution
#: (Intel's D405 data, as quoted on forum.digikey.com); 2 pixels lost at depth edges (assumed)
D405_LIKE = {"depth_sigma_z2_per_m": round(0.08 / (424 / np.tan(np.radians(43.5)) * 0.018), 5), "depth_min_range_m": 0.07, "depth_edge_px": 2,
             "depth_quantum_m": 1e-4}
#: plausible levels for a robot with a wrist or finger force sensor and a gripper encoder (assumed, for
#: illustration): 2 % gain error, 0.05 N offset after taring, 0.05 N/s drift, 0.01 N steps, 0.1 N white noise;
#: 0.05 mm encoder noise and 0.1 mm steps; the D405-like camera
ROBOT_SENSORS = {"force_sigma_n": 0.1, "force_gain_sigma": 0.02, "force_offset_sigma_n": 0.05, "force_drift_sigma_n_s": 0.05,
                 "force_quantum_n": 0.01, "distance_sigma_m": 5e-5, "distance_quantum_m": 1e-4, **D405_LIKE}
#: the gripper's encoder of :data:`ROBOT_SENSORS` alone (noise and step on both tip-distance readings)
ENCODER = {"distance_sigma_m": 5e-5, "distance_quantum_m": 1e-4}
#: :data:`ROBOT_SENSORS` without the camera's minimum range: for a camera nearer than a real one's 7 cm (the
#: thesis's 5 cm), which would otherwise see nothing
ROBOT_SENSORS_CLOSE = {k: v for k, v in ROBOT_SENSORS.items() if k != "depth_min_range_m"}
#: named sensor models (``TrainConfig.sensors``, ``--sensors``)
SENSOR_PRESETS = {"ideal": {}, "robot": ROBOT_SENSORS, "robot_close": ROBOT_SENSORS_CLOSE, "d405": D405_LIKE, "encoder": ENCODER}

#: the error sources of :data:`ROBOT_SENSORS`, each as the fields it sets (for :func:`error_sources`)
ERROR_SOURCES = {
    "force white noise": ("force_sigma_n",),
    "force gain": ("force_gain_sigma",),
    "force offset": ("force_offset_sigma_n",),
    "force drift": ("force_drift_sigma_n_s",),
    "force steps": ("force_quantum_n",),
    "encoder": ("distance_sigma_m", "distance_quantum_m"),
    "depth camera": ("depth_sigma_z2_per_m", "depth_min_range_m", "depth_edge_px", "depth_quantum_m"),
}


def error_sources(levels: dict = ROBOT_SENSORS, seed: int = 0, without: tuple = ()) -> dict[str, SensorNoise]:
    """One :class:`SensorNoise` per error source of :data:`ERROR_SOURCES` at ``levels``, each on its own, and
    ``"all together"``; fields named in ``without`` are left ideal everywhere (e.g. ``depth_min_range_m`` for a
    camera closer than a real one's minimum range)."""
    out = {}
    for name, fields in ERROR_SOURCES.items():
        own = {f: levels[f] for f in fields if f in levels and f not in without}
        if own:
            out[name] = SensorNoise(**own, seed=seed)
    out["all together"] = SensorNoise(**{k: v for k, v in levels.items() if k not in without}, seed=seed)
    return out


def sensor_noise(preset: str = "ideal", seed: int = 0, **overrides) -> SensorNoise:
    """The :class:`SensorNoise` of a named preset (:data:`SENSOR_PRESETS`), with ``overrides`` on top."""
    if preset not in SENSOR_PRESETS:
        raise ValueError(f"unknown sensor preset {preset!r}; choose one of {sorted(SENSOR_PRESETS)}")
    return SensorNoise(**{**SENSOR_PRESETS[preset], **overrides, "seed": seed})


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


def extraction_time_s(n_samples: int, rate_hz: float, filt: ForceFilter = ForceFilter()) -> float:
    """t_w = Σ wᵢ tᵢ (s, from the first sample): what a linear drift of 1 N/s since the start of the trace adds to
    the extracted force (the weights sum to 1, so an offset passes unchanged)."""
    w = extraction_weights(n_samples, rate_hz, filt)
    return float(w @ (np.arange(n_samples) / rate_hz))


def force_sensor_errors(force_n, samples, noise: SensorNoise, trace_samples: int, rate_hz: float, filt: ForceFilter = ForceFilter(),
                        white_sigma_n: float | None = None) -> np.ndarray:
    """Extracted forces (N) with the force sensor's gain, offset, drift and quantisation of ``noise`` (the white
    noise is already in ``force_n``, at σ = ``white_sigma_n``); sample i's errors from [seed, FORCE_ERROR_STREAM, i]."""
    F = np.asarray(force_n, float)
    q = noise.force_quantum_n
    if q > 0 and (white_sigma_n is None or white_sigma_n < q / 2):
        raise ValueError(f"a force step of {q} N is modelled as dithered noise, which needs white noise σ >= q/2 "
                         f"(here {white_sigma_n} N); add force noise or choose a smaller step")
    z = np.array([np.random.default_rng([noise.seed, FORCE_ERROR_STREAM, int(i)]).standard_normal(4) for i in np.atleast_1d(samples)]).reshape(-1, 4)
    t_w = extraction_time_s(trace_samples, rate_hz, filt) if noise.force_drift_sigma_n_s > 0 else 0.0
    k = extraction_noise_gain(trace_samples, rate_hz, filt) if q > 0 else 0.0
    return (F * (1 + noise.force_gain_sigma * z[:, 0]) + noise.force_offset_sigma_n * z[:, 1]
            + noise.force_drift_sigma_n_s * t_w * z[:, 2] + k * q / np.sqrt(12) * z[:, 3])


def measured_distances(distance_initial_m, distance_final_m, samples, noise: SensorNoise) -> tuple[np.ndarray, np.ndarray]:
    """The two tip-distance readings (m) with the encoder's noise and step; sample i's from [seed, DISTANCE_NOISE_STREAM, i]."""
    d = np.stack([np.asarray(distance_initial_m, float), np.asarray(distance_final_m, float)], 1)
    if noise.distance_sigma_m > 0:
        z = np.array([np.random.default_rng([noise.seed, DISTANCE_NOISE_STREAM, int(i)]).standard_normal(2) for i in np.atleast_1d(samples)]).reshape(-1, 2)
        d = d + noise.distance_sigma_m * z
    if noise.distance_quantum_m > 0:
        d = noise.distance_quantum_m * np.round(d / noise.distance_quantum_m)
    return d[:, 0], d[:, 1]


def depth_edges(depth_m: np.ndarray, width_px: int) -> np.ndarray:
    """Pixels within ``width_px`` of a depth edge: the outline between seen and unseen pixels, or a step of more
    than :data:`DEPTH_EDGE_JUMP_M` between neighbours."""
    from scipy.ndimage import binary_dilation

    d = np.asarray(depth_m, float)
    seen = d > 0
    edge = np.zeros_like(seen)
    for axis in (0, 1):
        a, b = [slice(None)] * 2, [slice(None)] * 2
        a[axis], b[axis] = slice(1, None), slice(None, -1)
        step = (seen[tuple(a)] != seen[tuple(b)]) | (seen[tuple(a)] & seen[tuple(b)] & (np.abs(d[tuple(a)] - d[tuple(b)]) > DEPTH_EDGE_JUMP_M))
        edge[tuple(a)] |= step
        edge[tuple(b)] |= step
    return binary_dilation(edge, iterations=max(width_px - 1, 0)) if width_px > 1 else edge if width_px == 1 else np.zeros_like(seen)


def camera_depth(depth_m: np.ndarray, noise: SensorNoise, rng: np.random.Generator) -> np.ndarray:
    """A depth image (m; 0: no depth) as the camera of ``noise`` reports it: pixels nearer than its minimum range
    and near depth edges read 0, then noise σ(z) = √(σ₀² + (c z²)²) and the depth step (:func:`noisy_depth`)."""
    d = np.asarray(depth_m, np.float32)
    lost = (d > 0) & (d < noise.depth_min_range_m)
    if noise.depth_edge_px:
        lost |= depth_edges(d, noise.depth_edge_px) & (d > 0)
    d = np.where(lost, np.float32(0), d)
    sigma = np.sqrt(noise.depth_sigma_m**2 + (noise.depth_sigma_z2_per_m * d.astype(float) ** 2) ** 2).astype(np.float32)
    return noisy_depth(d, sigma, noise.depth_quantum_m, rng)


def noisy_depth(depth_m: np.ndarray, sigma_m, quantum_m: float, rng: np.random.Generator) -> np.ndarray:
    """Depth images (m; 0 where nothing is seen) with Gaussian noise σ (a number, or one per pixel) on seen
    pixels, rounded to ``quantum_m``."""
    d = np.asarray(depth_m, np.float32)
    seen = d > 0
    sigma_m = np.asarray(sigma_m, np.float32)
    out = d + sigma_m * rng.standard_normal(d.shape, dtype=np.float32) if np.any(sigma_m > 0) else d.copy()
    if quantum_m > 0:
        out = np.float32(quantum_m) * np.round(out / np.float32(quantum_m))
    return np.where(seen, np.maximum(out, np.float32(1e-6)), np.float32(0))


def measured_forces(folder: str | Path, index, noise: SensorNoise) -> np.ndarray:
    """The index's extracted forces (N) as the force sensor of ``noise`` gives them: white noise at
    ``noise.force_sigma_n`` (:func:`forces_at_noise`; None: the dataset's), then gain, offset, drift and
    quantisation (:func:`force_sensor_errors`)."""
    from .store import DatasetFolder

    squeeze = DatasetFolder(folder).config().squeeze
    sigma = squeeze.force_noise_n if noise.force_sigma_n is None else noise.force_sigma_n
    F = forces_at_noise(folder, index, sigma, noise.seed) if noise.force_sigma_n is not None else index.force_n.to_numpy()
    F = force_sensor_errors(F, index["sample"].to_numpy(), noise, sum(squeeze.phase_steps()), 1.0 / squeeze.timestep_s, squeeze.force_filter, sigma)
    return np.maximum(F, 1e-6)


def forces_at_noise(folder: str | Path, index, sigma_n: float, seed: int = 0) -> np.ndarray:
    """The index's extracted forces (N) as a force sensor of white noise σ = ``sigma_n`` (N per sample, at least the
    dataset's) would have given them: :func:`ymlab.sensors.noisy_forces`, sample i's normal from [seed, FORCE_NOISE_STREAM, i]."""
    from .store import DatasetFolder

    config = DatasetFolder(folder).config()
    z = force_noise_normals(index["sample"].to_numpy(), seed)
    F = noisy_forces(index.force_n.to_numpy(), config.squeeze.force_noise_n, sigma_n, squeeze_noise_gain(config.squeeze), z)
    return np.maximum(F, 1e-6)  # a force sensor reads a squeeze as pushing, however noisy
