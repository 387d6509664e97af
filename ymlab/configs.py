"""Configurations every stage shares, light enough to import anywhere: the checks of Poisson's ratio, the
depth camera and the squeeze (SI units). ``ymlab.simulation`` still offers ``CameraConfig``, ``SqueezeConfig``,
``check_nu`` and ``check_nu_range`` (it imports them), ``ymlab.fem`` offers ``check_nu``; the dataset and training
modules import them from here, so loading a dataset for training pulls in neither the FEM nor SAPIEN.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import re
from dataclasses import asdict, dataclass

import numpy as np

from .forces import DEFAULT_NOISE_N, ForceFilter
from .gripper import GripperGeometry, PadGeometry
from .objects import FAMILY_KINDS, OBJECT_NAMES, family_names, is_mesh_file, is_object_name, object_key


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
#: model's geometric error stays at a few per cent (the linear-elasticity chapter), and the indentation still spans tens of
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


# --------------------------------------------------------------------------------------------- datasets
#: What a dataset's forces can be labelled with (:attr:`DatasetConfig.force_labels`).
FORCE_LABELS = ("mesh", "extrapolated")


@dataclass(frozen=True)
class DatasetConfig:
    """What to generate. Defaults: the thesis's Table 4.1 (2,500 samples per object over 50 grasps each)."""

    objects: tuple = OBJECT_NAMES
    samples_per_object: int = 2500
    grasps_per_object: int = 50
    E_range_pa: tuple = (2e4, 5e5)  # uniform on [low, high)
    E_distribution: str = "uniform"  # or "loguniform"
    nu: float = 0.3
    nu_range: tuple | None = None  # draw ν uniformly on [low, high) per sample instead (thesis §6.2)
    nu_grid_points: int = 8  # FEM solves per grasp on that range, interpolated (simulation.NuInterpolatedResponse)
    grasp_mu: float = 0.01  # the grasp sampler's friction coefficient (thesis: 0.01, which admits symmetry lines only)
    density_kg_m3: float = 1000.0  # recorded for completeness: a quasi-static squeeze at gravity 0 does not see it
    gravity_m_s2: float = 0.0
    squeeze: SqueezeConfig = SqueezeConfig()
    depth_resolution_m: float = 1e-5  # depth images stored as uint16 in this unit (0.01 mm; 0.655 m at most)
    store_traces: bool = False
    seed: int = 0
    object_scale: float = 1.0  # factor to metres of the objects given as mesh files (e.g. 1e-3 for millimetres)
    mesher: str = "ftetwild"  # or "gmsh": 10-20 x faster meshing at finer elements (meshes.gmsh_object_mesh)
    # An independent, finer mesh (m): the grasps are sampled on the mesher's mesh as without it (so they are the
    # same dataset's grasps), then each object is remeshed by gmsh with this element size within the pads'
    # half-diagonal of every grasp's contacts, growing to 3 x (references.graded_mesh). None: the mesher's mesh.
    contact_size_m: float | None = None
    # The forces' labels: "mesh", the FEM on the dataset's mesh (the thesis's); "extrapolated", each grasp's force
    # curve scaled so that g = F/E at the squeeze is the two-mesh extrapolation towards the converged mesh
    # (references.extrapolated_squeeze: outline-following gmsh meshes at 2 and 1.41 mm, order 1.2; about 12 s per
    # grasp on one core). The depth images stay the dataset mesh's. Fixed ν only.
    force_labels: str = "mesh"

    def __post_init__(self):
        if not self.objects or any(not (is_object_name(o) or is_mesh_file(o)) for o in self.objects):
            bad = [o for o in self.objects if not (is_object_name(o) or is_mesh_file(o))]
            raise ValueError(f"objects must be among {OBJECT_NAMES}, family members '<kind>-<seed>' or mesh files "
                             f"(.obj, .stl, .ply, .off), got {bad or 'none'}")
        for o in self.objects:
            if is_mesh_file(o) and (is_object_name(object_key(o)) or not re.fullmatch(r"[^\W_][\w-]*", object_key(o))):
                raise ValueError(f"{o}: a mesh file goes by its stem in the dataset, and {object_key(o)!r} is a built-in object's name "
                                 "or holds characters other than letters (any script's), digits, '_' and '-' (after the first); rename the file")
        if len(set(self.object_names)) != len(self.objects):
            raise ValueError(f"objects must not repeat (mesh files go by their stem): {self.objects}")
        if self.force_labels not in FORCE_LABELS:
            raise ValueError(f"force_labels must be one of {FORCE_LABELS}, got {self.force_labels!r}")
        if self.force_labels == "extrapolated" and self.nu_range is not None:
            raise ValueError("force_labels='extrapolated' takes a fixed nu: the extrapolation is made at one Poisson's ratio, "
                             "not on the nu grid of nu_range")
        if self.mesher not in MESHERS:
            raise ValueError(f"mesher must be one of {MESHERS}, got {self.mesher!r}")
        if self.contact_size_m is not None and not (np.isfinite(self.contact_size_m) and 0 < self.contact_size_m < 0.05):
            raise ValueError(f"contact_size_m must be an element size in (0, 0.05) m, or None, got {self.contact_size_m}")
        if not (np.isfinite(self.object_scale) and self.object_scale > 0):
            raise ValueError(f"object_scale must be positive and finite, got {self.object_scale}")
        if self.nu_range is not None:
            check_nu_range(self.nu_range, "nu_range")
            if self.nu_grid_points < 2:
                raise ValueError("nu_grid_points must be at least 2")
        else:
            check_nu(self.nu)
        if self.samples_per_object < 1 or self.grasps_per_object < 1:
            raise ValueError("samples_per_object and grasps_per_object must be positive")
        if self.samples_per_object < self.grasps_per_object:  # sample j takes grasp j mod grasps_per_object
            raise ValueError(f"samples_per_object {self.samples_per_object} < grasps_per_object {self.grasps_per_object}: "
                             f"{self.grasps_per_object - self.samples_per_object} grasp(s) per object would get no sample; "
                             "ask for at most as many grasps as samples")
        lo, hi = self.E_range_pa
        if not 0 < lo < hi:
            raise ValueError(f"E range must satisfy 0 < low < high, got {self.E_range_pa}")
        if self.E_distribution not in ("uniform", "loguniform"):
            raise ValueError("E_distribution must be 'uniform' or 'loguniform'")
        if self.gravity_m_s2 != 0.0:
            raise ValueError("the quasi-static FEM squeeze models gravity 0 only (thesis Table 4.1)")

    @property
    def n_samples(self) -> int:
        return len(self.objects) * self.samples_per_object

    @property
    def object_names(self) -> tuple:
        """The names the objects go by in the dataset (shards, index, meshes/): a mesh file's stem."""
        return tuple(object_key(o) for o in self.objects)

    def to_json(self) -> str:
        """JSON of the configuration; options added after format 1 are left out at their defaults, so datasets
        made before they existed keep their hash."""
        d = asdict(self)
        _drop_defaults(d, _LATER_OPTIONS)
        _drop_defaults(d["squeeze"], _LATER_SQUEEZE_OPTIONS)
        return json.dumps(d, sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> "DatasetConfig":
        d = json.loads(text)
        sq = d.pop("squeeze")
        sq["camera"] = CameraConfig(**sq["camera"])
        sq["force_filter"] = ForceFilter(**sq["force_filter"])
        grip = sq["gripper"]
        grip["pad"] = PadGeometry(**grip["pad"])
        sq["gripper"] = GripperGeometry(**grip)
        d["squeeze"] = SqueezeConfig(**sq)
        d["objects"] = tuple(d["objects"])
        d["E_range_pa"] = tuple(d["E_range_pa"])
        if d.get("nu_range") is not None:
            d["nu_range"] = tuple(d["nu_range"])
        return cls(**d)

    def replace(self, **changes) -> "DatasetConfig":
        return dataclasses.replace(self, **changes)


_LATER_OPTIONS = {"nu_range": None, "nu_grid_points": 8, "grasp_mu": 0.01, "object_scale": 1.0, "mesher": "ftetwild",
                 "contact_size_m": None, "force_labels": "mesh"}
_LATER_SQUEEZE_OPTIONS = {"drive_stiffness_rel_sigma": 0.0}  # the same for SqueezeConfig's fields


def _drop_defaults(d: dict, later: dict) -> None:
    """Remove from ``d`` the options of ``later`` that are at their defaults (in place)."""
    for k, default in later.items():
        if d[k] == default:
            del d[k]


def config_hash(config: DatasetConfig) -> str:
    """16 hex digits of SHA-256 over the configuration's JSON: names a dataset's configuration (every shard and
    every training run records it), not its content (see :func:`ymlab.dataset.dataset_checksum`)."""
    return hashlib.sha256(config.to_json().encode()).hexdigest()[:16]


def family_dataset_config(n_shapes: int, grasps_per_shape: int = 5, samples_per_shape: int = 10, grasp_mu: float = 0.3,
                          mesher: str = "gmsh", **changes) -> DatasetConfig:
    """Many shapes, few grasps, few E (for objects never seen): ``n_shapes`` family members of every kind, kinds interleaved
    (``ellipsoid-0``, ``superquadric-0``, …, ``blob-0``, ``ellipsoid-1``, …), ``grasps_per_shape`` grasps each from
    a broad sampler (``grasp_mu``) and ``samples_per_shape`` samples (E values) spread over them. Force is E·g, so
    what a model must learn is g, which varies with the shape and the grasp, not with E. Other fields: ``changes``."""
    if n_shapes < 1:
        raise ValueError(f"n_shapes must be positive, got {n_shapes}")
    names = tuple(family_names(-(-n_shapes // len(FAMILY_KINDS)))[:n_shapes])
    return DatasetConfig(objects=names, samples_per_object=samples_per_shape, grasps_per_object=grasps_per_shape,
                         grasp_mu=grasp_mu, mesher=mesher, **changes)


def max_grasp_width_m(squeeze: SqueezeConfig) -> float:
    """The widest grasp a squeeze can start from: each pad must stop ``approach_gap_m`` short of its contact
    with the fingers at most fully open, less 1 mm per side for contacts off the grasp's centre."""
    return squeeze.gripper.max_opening_m - 2 * squeeze.approach_gap_m - 0.002


# --------------------------------------------------------------------------------------------- conventions
#: relative tolerance within which a declared convention (camera distance, field of view, squeeze, gap) must match
CONVENTION_TOLERANCE = 0.02
_DECLARED = {"camera_r_m": "camera distance (m)", "camera_fovy_deg": "camera vertical field of view (deg)", "squeeze_m": "squeeze (m)",
             "approach_gap_m": "approach gap (m)"}


def check_conventions(model_conventions: dict, declared: dict, model: str = "the model", what: str = "measurement") -> None:
    """ValueError naming every declared convention of a measurement (``camera_r_m``, ``camera_fovy_deg``,
    ``squeeze_m``, ``approach_gap_m``; None: not declared) that differs from the model's by more than
    :data:`CONVENTION_TOLERANCE` (relative). A model trained at one camera distance or squeeze measures nothing at
    another: the depth images and the force mean something else there."""
    bad = []
    for key, value in declared.items():
        if value is None:
            continue
        if key not in _DECLARED:
            raise ValueError(f"unknown convention {key!r}; choose from {sorted(_DECLARED)}")
        ref = model_conventions.get(key)
        if ref is None:
            continue  # a run made before the conventions were recorded does not know it
        if not (np.isfinite(float(value)) and abs(float(value) - ref) <= CONVENTION_TOLERANCE * abs(ref)):
            bad.append(f"{_DECLARED[key]} {value} where {model} was trained at {ref}")
    if bad:
        raise ValueError(f"{what}: " + "; ".join(bad))


@dataclass(frozen=True)
class Priors:
    """What the physics route does not know, and how well the robot's sensors are known (SI units).

    ``nu`` and ``friction``: ranges (low, high) of Poisson's ratio and of the pads' Coulomb friction, uniform (a range
    of one value: known). ``force_gain_sd`` (relative σ) and ``force_offset_sd_n`` (N): the force sensor's calibration;
    ``distance_sd_m``: the encoder's noise per tip-distance reading (m); ``camera_position_sd_m`` (m per axis) and
    ``camera_angle_sd_deg`` (degrees per axis): the hand-eye calibration's error. The defaults: soft solids' ν
    (0.25-0.45), friction of rubber pads on most objects (0.3-1.0), and the robot sensor levels of
    :data:`ymlab.sensors.ROBOT_SENSORS` (2 % gain, 0.05 N offset, 0.05 mm encoder noise); the camera pose known."""

    nu: tuple = (0.25, 0.45)
    friction: tuple = (0.3, 1.0)
    force_gain_sd: float = 0.02
    force_offset_sd_n: float = 0.05
    distance_sd_m: float = 5e-5
    camera_position_sd_m: float = 0.0
    camera_angle_sd_deg: float = 0.0

    def __post_init__(self):
        for name, lo_ok, hi_ok in (("nu", 0.0, 0.499), ("friction", 0.0, 10.0)):
            v = getattr(self, name)
            try:
                lo, hi = (float(x) for x in v)
            except (TypeError, ValueError):
                raise ValueError(f"Priors.{name} must be a range (low, high), got {v!r}") from None
            if not (lo_ok <= lo <= hi <= hi_ok):
                raise ValueError(f"Priors.{name} must satisfy {lo_ok} <= low <= high <= {hi_ok}, got ({lo}, {hi})")
            object.__setattr__(self, name, (lo, hi))
        for name in ("force_gain_sd", "force_offset_sd_n", "distance_sd_m", "camera_position_sd_m", "camera_angle_sd_deg"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"Priors.{name} must be a finite σ >= 0, got {v}")
        if self.force_gain_sd >= 0.5 or self.camera_angle_sd_deg > 20 or self.camera_position_sd_m > 0.02:
            raise ValueError("Priors: a force gain σ under 50 %, a camera pose σ under 2 cm and 20° are what the route can linearise")
