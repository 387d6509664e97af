"""Configurations every stage shares, light enough to import anywhere: the checks of Poisson's ratio, the
depth camera and the squeeze (SI units). ``ymlab.simulation`` still offers ``CameraConfig``, ``SqueezeConfig``,
``check_nu`` and ``check_nu_range`` (it imports them), ``ymlab.fem`` offers ``check_nu``; the dataset and training
modules import them from here, so loading a dataset for training pulls in neither the FEM nor SAPIEN.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .forces import DEFAULT_NOISE_N, ForceFilter
from .gripper import GripperGeometry


#: The meshers for curved objects (:func:`ymlab.meshes.object_mesh`): fTetWild (the default) or gmsh.
MESHERS = ("ftetwild", "gmsh")


def check_nu(nu, what: str = "Poisson's ratio") -> float:
    """ν as a float, if it lies in (−1, 1/2), where the isotropic linear solid is stable; else ValueError (NaN too)."""
    value = float(nu)
    if not -1.0 < value < 0.5:
        raise ValueError(f"{what} must lie in (-1, 0.5), got {nu}")
    return value


def check_nu_range(nu_range, what: str = "the ν range") -> tuple[float, float]:
    """(low, high) of a ν range with −1 < low < high < 1/2; else ValueError naming ``what``."""
    lo, hi = (float(v) for v in nu_range)
    if not -1.0 < lo < hi < 0.5:
        raise ValueError(f"{what} must satisfy -1 < low < high < 0.5, got {tuple(nu_range)}")
    return lo, hi


#: Default squeeze (m): 3 mm is under 9 % of the thinnest object (the banana's 35 mm), where the linear
#: model's geometric error stays at a few per cent (notebook 01), and the indentation still spans tens of
#: pixels in a 448² image taken from 5 cm.
DEFAULT_SQUEEZE_M = 0.003


@dataclass(frozen=True)
class CameraConfig:
    """Depth camera (thesis Table 4.1): ``r_m``, ``theta_deg``, ``phi_deg`` in the contact frame, pixels, optics.

    The contact frame has its origin at the contact point P1, z along the outward surface normal, x along the
    approach vector (made perpendicular to z) and y = z × x; the camera sits at
    r (sin θ cos φ, sin θ sin φ, cos θ) and looks at the origin, its image up along x.
    """

    r_m: float = 0.05
    theta_deg: float = 10.0
    phi_deg: float = 90.0
    width_px: int = 448
    height_px: int = 448
    fovy_deg: float = 45.0
    near_m: float = 0.005
    far_m: float = 1.0

    def __post_init__(self):
        for name in ("width_px", "height_px"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 8 <= v <= 4096:
                raise ValueError(f"camera {name} must be a whole number of pixels in [8, 4096], got {v!r}")
        if not (np.isfinite(self.r_m) and self.r_m > 0):
            raise ValueError(f"camera distance r_m must be positive (m), got {self.r_m}")
        if not all(np.isfinite(v) for v in (self.theta_deg, self.phi_deg)):
            raise ValueError(f"camera angles must be finite, got theta {self.theta_deg}, phi {self.phi_deg}")
        if not 0 < self.fovy_deg < 180:
            raise ValueError(f"camera fovy_deg must lie in (0, 180), got {self.fovy_deg}")
        if not 0 < self.near_m < self.far_m < np.inf:
            raise ValueError(f"camera clipping planes must satisfy 0 < near < far (m), got {self.near_m}, {self.far_m}")


@dataclass(frozen=True)
class SqueezeConfig:
    """Everything about one squeeze but the object, the grasp, E and ν (SI units)."""

    squeeze_m: float = DEFAULT_SQUEEZE_M
    approach_gap_m: float = 0.001  # pad-to-contact distance in the initial state
    pregrasp_gap_m: float = 0.004  # how much further open the fingers start
    close_speed_m_s: float = 0.05
    squeeze_speed_m_s: float = 0.02
    settle_s: float = 0.02
    hold_s: float = 0.3
    timestep_s: float = 1e-3
    drive_stiffness_n_m: float = 5e4
    drive_damping_n_s_m: float = 100.0
    drive_stiffness_rel_sigma: float = 0.0  # per-squeeze relative σ of both drives' stiffness (simulation.episode_drive_stiffness)
    finger_mass_kg: float = 0.05
    force_noise_n: float = DEFAULT_NOISE_N
    force_filter: ForceFilter = ForceFilter()
    friction: float = 0.7  # pads on the object (thesis Table 4.1: dynamic friction 0.7)
    fem_steps: int = 20
    fem_range: float = 1.5  # the FEM curve covers this multiple of the squeeze (drive overshoot)
    camera: CameraConfig = CameraConfig()
    gripper: GripperGeometry = GripperGeometry()

    def __post_init__(self):
        if not 0 < self.squeeze_m < 0.05:
            raise ValueError(f"squeeze must be in (0, 0.05) m, got {self.squeeze_m}")
        positive = ("close_speed_m_s", "squeeze_speed_m_s", "hold_s", "timestep_s", "drive_stiffness_n_m", "drive_damping_n_s_m",
                    "finger_mass_kg", "fem_range")
        for name in positive + ("approach_gap_m", "pregrasp_gap_m", "settle_s"):
            v = getattr(self, name)
            if not (np.isfinite(v) and (v > 0 if name in positive else v >= 0)):
                raise ValueError(f"{name} must be {'positive' if name in positive else 'non-negative'} and finite, got {v}")
        if not (np.isfinite(self.drive_stiffness_rel_sigma) and 0 <= self.drive_stiffness_rel_sigma < 1 / 3):
            raise ValueError(f"drive_stiffness_rel_sigma must lie in [0, 1/3) (a relative σ; draws are clipped at 3σ), got {self.drive_stiffness_rel_sigma}")
        if not (np.isfinite(self.force_noise_n) and self.force_noise_n >= 0):
            raise ValueError(f"force_noise_n must be a finite standard deviation >= 0 (N), got {self.force_noise_n}")
        if not self.friction >= 0:  # inf (bonded) allowed, NaN not
            raise ValueError(f"friction must be >= 0, got {self.friction}")
        if int(self.fem_steps) != self.fem_steps or self.fem_steps < 1:
            raise ValueError(f"fem_steps must be a positive whole number, got {self.fem_steps}")
        if self.timestep_s <= 0 or self.hold_s < self.force_filter.window_s:
            raise ValueError("timestep must be positive and the hold at least as long as the averaging window")

    def phase_steps(self) -> tuple[int, int, int, int]:
        """Physics steps of the four phases: close to the approach gap, settle, squeeze, hold."""
        dt = self.timestep_s
        return (max(1, int(np.ceil(self.pregrasp_gap_m / self.close_speed_m_s / dt))), int(np.ceil(self.settle_s / dt)),
                int(np.ceil((self.approach_gap_m + self.squeeze_m / 2) / self.squeeze_speed_m_s / dt)), int(np.ceil(self.hold_s / dt)))
