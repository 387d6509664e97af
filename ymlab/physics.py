"""E of a known object from one squeeze by the physics route, with a 95 % interval.

The object's surface is known (a CAD model or a scan), the squeeze was measured: the initial depth image, the
filtered pad force F (N), the tips' distances d₀ and d₁ (m). The route:

1. **Registration.** The surface is registered to the initial depth image (:func:`ymlab.pose.estimate_grasp_retried`:
   hypotheses, render and compare, ICP, a second look where the fit is poor), which gives the grasp on the object.
2. **Physics.** The FEM squeezes that grasp by the measured tip squeeze δ = d₀ − d₁ − 2·gap on two meshes that follow
   the pads' outline, extrapolated towards the converged mesh (:func:`ymlab.references.extrapolated_squeeze`): the
   force per pascal g (N/Pa) of a linear material, so E = F / g.
3. **Uncertainty.** log E = log F − log g, every source of error drawn (Monte Carlo, :attr:`PhysicsEstimate.samples`
   draws) and the interval read off the draws' 2.5 and 97.5 % quantiles:

   - Poisson's ratio ν and Coulomb's μ, uniform over :class:`Priors`' ranges: log g(ν) and log g(μ) interpolated
     (quadratic through three points) from solves on the coarser mesh at the ranges' ends, taken as separable;
   - the discretisation of g: normal in log g with σ = :data:`DISCRETISATION_LOG_SD`, the spread of the two-level
     value against five-level converged references;
   - the registration: drawn from :data:`REGISTRATION_LOG_ERROR_QUANTILES`, the measured error in log E of the
     registered grasp against the true one on development grasps with ideal depth and a known camera pose; with a
     hand-eye calibration error (``Priors.camera_position_sd_m``, ``camera_angle_sd_deg``) also normal with the spread
     of log g over :data:`CAMERA_POSE_DRAWS` grasps moved by draws of that error (coarser mesh);
   - the force sensor's gain (relative σ) and offset (N), and the encoder's noise per reading (m), which moves δ and so
     g by the force curve's local exponent p = d log F / d log δ.

   ``budget`` gives each source's 95 % half-width alone (per cent of E), so the largest is plain to see.

Not covered: a surface that is not the object (a scan's error), a nonlinear material beyond ~10 % strain (warned),
depth noise beyond what the registration's development grasps had (ideal depth; the route warns where the fit cost
is high). Where gmsh cannot mesh the surface cut along the pads' outline at the registered grasp, the cut is made again
0.2° off (:data:`CUT_PERTURBATIONS_DEG`) and the result says so. Time on one core: registration a few seconds, the
two-level FEM about 9 s, each sensitivity solve about 1 s (``benchmarks/physics_estimate.py``). A second squeeze of
the same object costs as much as the first: its grasp, and so its meshes, are new (the surface's registration
samples take about 0.1 s, so keeping them would save nothing worth keeping).
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from .configs import CameraConfig, Priors, SqueezeConfig
from .grasps import Grasp
from .sensors import SensorNoise, tip_squeeze_m
from .pose import PoseConfig, PoseRetry, axis_meets_object, camera_in_grasp, estimate_grasp_retried, grasp_of, pose_of

#: log(E_registered / E_true) = log(g_true / g_registered) on 79 development grasps (the thesis's four objects, ideal depth, the camera pose known,
#: the second look of :class:`ymlab.pose.PoseRetry`), g from the two-level FEM at both grasps, so that the
#: discretisation cancels: (quantile in per cent, value). From ``figures/25_converged.csv`` (column ``error_pct``);
#: ``tests/test_physics.py`` ties the two together.
REGISTRATION_LOG_ERROR_QUANTILES = (
    (0, -0.08242), (1, -0.04339), (2.5, -0.0243), (5, -0.01869), (10, -0.01485), (16, -0.01155), (25, -0.00616), (50, 0.00292),
    (75, 0.01461), (84, 0.01874), (90, 0.02214), (95, 0.03893), (97.5, 0.04594), (99, 0.05638), (100, 0.05781),
)

#: σ of log(g_two-level / g_converged) (the two-level default, 2 and 1.41 mm, against five-level references) over 22
#: grasps of the thesis's objects and family members at the 3 mm squeeze; ``figures/20_five_levels.csv`` (column
#: ``default_over_reference_minus_1``), tied to it by ``tests/test_physics.py``.
DISCRETISATION_LOG_SD = 0.0156

#: grasps moved by draws of the hand-eye calibration's error, solved on the coarser mesh, where that error is given
CAMERA_POSE_DRAWS = 3

#: turns (degrees, about the closing axis) of the grasp at which the outline-following meshes are cut again where gmsh
#: cannot mesh the cut at the registered grasp (with a 0.05 mm shift along the approach per retry): far below the
#: registration's own error, so the force is that grasp's
CUT_PERTURBATIONS_DEG = (0.0, 0.2, -0.3)


@dataclass
class PhysicsEstimate:
    """What :func:`estimate_from_surface` found (SI units). ``E_pa`` is the draws' median and (``E_low_pa``,
    ``E_high_pa``) their 95 % interval; ``g_n_per_pa`` the force per pascal at the registered grasp, the measured
    squeeze ``squeeze_m`` and the priors' central ν and μ (``nu``, ``friction``); ``budget`` each source's 95 %
    half-width alone (per cent of E); ``grasp`` the registered grasp (object frame), ``fit_cost_m`` its
    render-and-compare cost and ``fit_rms_m`` the depth points' RMS distance to the surface; ``seconds`` per stage."""

    E_pa: float
    E_low_pa: float
    E_high_pa: float
    force_n: float
    squeeze_m: float
    g_n_per_pa: float
    nu: float
    friction: float
    grasp: Grasp
    fit_cost_m: float
    fit_rms_m: float
    attempts: int
    budget: dict
    warnings: list
    seconds: dict
    levels_g_n_per_pa: list = field(default_factory=list)
    samples: int = 0

    def to_dict(self) -> dict:
        """The JSON line of ``python -m ymlab estimate --surface``."""
        g = self.grasp
        return {"route": "physics", "E_pa": self.E_pa, "E_95_pa": [self.E_low_pa, self.E_high_pa], "force_n": self.force_n,
                "squeeze_m": self.squeeze_m, "g_n_per_pa": self.g_n_per_pa, "levels_g_n_per_pa": self.levels_g_n_per_pa,
                "nu": self.nu, "friction": self.friction,
                "grasp": {"center_m": [float(x) for x in g.center_m], "closing": [float(x) for x in g.closing],
                          "approach": [float(x) for x in g.approach]},
                "fit_cost_m": self.fit_cost_m, "fit_rms_m": self.fit_rms_m, "attempts": self.attempts,
                "budget_95_pct": self.budget, "seconds": self.seconds, "warnings": self.warnings,
                "out_of_distribution": bool(self.warnings)}


def default_camera_pose(camera: CameraConfig, width_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(R, t): the camera's pose in grasp coordinates (:func:`ymlab.pose.camera_in_grasp`) where it is mounted as in the
    simulation: placed by ``camera`` about the first contact, at ``width_m`` / 2 from the grasp centre along −c, whose
    outward normal is −c. A robot gives its own hand-eye calibration instead."""
    grasp = Grasp(center_m=np.zeros(3), closing=np.array([1.0, 0, 0]), approach=np.array([0, 0, 1.0]),
                  contact_m=np.array([-0.5 * width_m, 0, 0]), normal=np.array([-1.0, 0, 0]))
    return camera_in_grasp(grasp, camera)


def _interpolated(x_points, y_points):
    """A function through the points (x, y), quadratic through three distinct x, linear through two, constant for one."""
    xs, ys = np.asarray(x_points, float), np.asarray(y_points, float)
    _, keep = np.unique(xs, return_index=True)
    xs, ys = xs[keep], ys[keep]
    coef = np.polyfit(xs, ys, len(xs) - 1)
    return lambda x: np.polyval(coef, x)


def _quantile_draws(quantiles, rng, n):
    """n draws from the distribution whose (per cent, value) quantiles are given (inverse CDF, piecewise linear)."""
    q = np.array(quantiles, float)
    return np.interp(rng.uniform(0, 100, n), q[:, 0], q[:, 1])


def _moved_grasp(grasp: Grasp, surface, width_m: float, rotation_rad: np.ndarray, shift_m: np.ndarray) -> Grasp:
    """The grasp turned by ``rotation_rad`` (a rotation vector, grasp coordinates) about its centre and shifted by
    ``shift_m`` (grasp coordinates): where a camera pose off by that much would register it."""
    from .pose import _rotation

    Q, p = pose_of(grasp)
    return grasp_of(Q @ _rotation(np.asarray(rotation_rad, float)), p + Q @ np.asarray(shift_m, float), width_m, surface)


def _squeeze_with_recut(surface, grasp, width_m, squeeze_m, material, size_near_m, pads, friction, n_steps):
    """(:func:`ymlab.references.extrapolated_squeeze` at ``grasp``, the grasp it was made at, "" or the message saying
    so): where gmsh cannot mesh the surface cut along the pads' outline, the grasp is turned by the next of
    :data:`CUT_PERTURBATIONS_DEG` about its closing axis and shifted 0.05 mm per retry along its approach, and cut again."""
    from .references import extrapolated_squeeze

    for k, turn_deg in enumerate(CUT_PERTURBATIONS_DEG):
        at = grasp if k == 0 else _moved_grasp(grasp, surface, width_m, np.radians([turn_deg, 0, 0]), np.array([0, 5e-5 * k, 0]))
        try:
            e = extrapolated_squeeze(surface, at, squeeze_m, material, size_near_m=size_near_m, pads=pads, friction=friction, n_steps=n_steps)
        except ValueError as exc:
            if "gmsh could not mesh" not in str(exc) or k == len(CUT_PERTURBATIONS_DEG) - 1:
                raise
            continue
        said = "" if k == 0 else (f"fem: gmsh could not mesh the surface cut at the registered grasp; it was cut {turn_deg}° about the "
                                  f"closing axis and {5e-2 * k:.2f} mm along the approach off it instead")
        return e, at, said


def priors_for_sensors(noise: SensorNoise, **changes) -> Priors:
    """The priors that say what a sensor model's errors are (:class:`ymlab.sensors.SensorNoise`): its force gain σ, its
    offset σ with its step's (q/√12), the encoder's σ with its step's; ``changes`` set the other fields (ν, μ, …)."""
    return Priors(force_gain_sd=noise.force_gain_sigma, force_offset_sd_n=float(np.hypot(noise.force_offset_sigma_n, noise.force_quantum_n / np.sqrt(12))),
                  distance_sd_m=float(np.hypot(noise.distance_sigma_m, noise.distance_quantum_m / np.sqrt(12))), **changes)


def _solve_g(mesh, grasp, squeeze_m, nu, friction, pads, n_steps):
    """The mean pad force per pascal (N/Pa) of ``mesh`` squeezed by ``squeeze_m`` at ``grasp``."""
    from .fem import Material, squeeze

    return float(squeeze(mesh, squeeze_m=squeeze_m, material=Material(1.0, nu), pads=pads, friction=friction, n_steps=n_steps,
                         **grasp.squeeze_args()).force_n)


def estimate_from_surface(surface, depth_initial_m, force_n: float, distance_initial_m: float, distance_final_m: float,
                          camera: CameraConfig | None = None, camera_pose=None, squeeze: SqueezeConfig = SqueezeConfig(),
                          priors: Priors = Priors(), pose: PoseConfig = PoseConfig(), retry: PoseRetry = PoseRetry(),
                          size_near_m: float = 2e-3, n_steps: int = 20, samples: int = 20000, seed: int = 0) -> PhysicsEstimate:
    """E (Pa) with a 95 % interval by the physics route (the module docstring): ``surface`` the object's closed
    surface (trimesh, m), ``depth_initial_m`` the depth image before the squeeze (m, 0 where nothing is seen), ``force_n``
    the filtered pad force (N, :func:`ymlab.estimate.read_force`), the tips' distances before and after (m).
    ``camera``: the depth camera (default the simulation's, at the image's size); ``camera_pose``: (R, t), the camera's
    pose in grasp coordinates from the robot's hand-eye calibration (default :func:`default_camera_pose`).
    ``squeeze``: the gripper, pads and approach gap; ``size_near_m``: the coarser mesh's size at the contacts (m);
    ``n_steps``: the FEM's load steps; ``samples``, ``seed``: the Monte Carlo draws."""
    from .fem import Material
    from .references import grasp_size_field, level_mesher

    t_start = time.perf_counter()
    seconds, warnings = {}, []
    depth = np.asarray(depth_initial_m, float)
    if depth.ndim != 2:
        raise ValueError(f"depth_initial: a 2-D image (m) is needed, got shape {depth.shape}")
    F = float(force_n)
    if not (np.isfinite(F) and F > 0):
        raise ValueError(f"force: a positive force (N) is needed, got {force_n}")
    d0, d1 = float(distance_initial_m), float(distance_final_m)
    if not (np.isfinite(d0) and np.isfinite(d1) and 0 < d1 < d0):
        raise ValueError(f"distance: the final tip distance {d1} m must be positive and below the initial {d0} m")
    delta = float(tip_squeeze_m(d0, d1, squeeze.approach_gap_m))
    if delta < 1e-4:
        raise ValueError(f"distance: the tips closed by {d0 - d1:.3g} m, which leaves a squeeze of {d0 - d1 - 2 * squeeze.approach_gap_m:.3g} m after the "
                         f"approach gaps (2 × {squeeze.approach_gap_m} m); the physics route needs at least 0.1 mm")
    width = d0 - 2 * squeeze.approach_gap_m
    camera = camera or dataclasses.replace(squeeze.camera, width_px=depth.shape[1], height_px=depth.shape[0])
    if (camera.height_px, camera.width_px) != depth.shape:
        raise ValueError(f"depth_initial: shape {depth.shape} differs from the camera's {camera.height_px}×{camera.width_px} pixels")
    R, t = default_camera_pose(camera, width) if camera_pose is None else (np.asarray(camera_pose[0], float), np.asarray(camera_pose[1], float))
    if R.shape != (3, 3) or t.shape != (3,) or not np.allclose(R.T @ R, np.eye(3), atol=1e-6):
        raise ValueError("camera_pose: (R, t) with R a 3×3 rotation and t a 3-vector (m) in grasp coordinates")
    if delta / width > 0.1:
        warnings.append(f"squeeze: {delta * 1e3:.2f} mm of a {width * 1e3:.1f} mm wide object ({delta / width:.0%}) is beyond the "
                        "linear material's ~10 % strain; E is that of a linear material")

    # 1. registration
    t0 = time.perf_counter()
    est, made = estimate_grasp_retried(surface, depth, camera, R, t, d0, squeeze, pose, retry)
    grasp = est.grasp
    seconds["registration"] = time.perf_counter() - t0
    meets = axis_meets_object(surface, grasp)
    if not meets:
        raise ValueError("registration: the registered grasp's closing axis misses the surface on every attempt; is the surface the "
                         "object in the image, and the camera pose right?")
    if est.score_m > retry.above_m:
        warnings.append(f"registration: the surface fits the image at a cost of {est.score_m * 1e6:.0f} µm per pixel after "
                        f"{len(made)} attempts, above the {retry.above_m * 1e6:.0f} µm the registration's error was measured at; "
                        "the interval does not cover a wrong pose")

    # 2. physics at the priors' central values (the extrapolation's order was measured at ν 0.3, μ 0.7, where inside)
    nu_c = float(np.clip(0.3, *priors.nu))
    mu_c = float(np.clip(0.7, *priors.friction))
    t0 = time.perf_counter()
    pads = squeeze.gripper.pad
    e, grasp, recut = _squeeze_with_recut(surface, grasp, width, delta, Material(1.0, nu_c), size_near_m, pads, mu_c, n_steps)
    if recut:
        warnings.append(recut)
    g = float(e.force_n)
    seconds["fem"] = time.perf_counter() - t0
    if not (np.isfinite(g) and g > 0):
        raise ValueError(f"fem: the squeeze gave no force at the registered grasp (g = {g} N/Pa)")
    if any(e.flat_tets):
        warnings.append(f"fem: {sum(e.flat_tets)} flat tetrahedra left out of the meshes")
    forces = e.finer.normal_forces_n.mean(axis=1)
    travel = np.arange(1, len(forces) + 1) / len(forces)
    p = float(np.log(forces[-1] / forces[-2]) / np.log(travel[-1] / travel[-2])) if len(forces) > 1 and forces[-2] > 0 else 1.0

    # 3. sensitivities on the coarser mesh
    t0 = time.perf_counter()
    coarse_mesh = e.levels[0].mesh
    g_coarse = float(e.forces_n[0])
    nus = sorted({priors.nu[0], nu_c, priors.nu[1]})
    mus = sorted({priors.friction[0], mu_c, priors.friction[1]})
    log_g_nu = [np.log(g_coarse) if v == nu_c else np.log(_solve_g(coarse_mesh, grasp, delta, v, mu_c, pads, n_steps)) for v in nus]
    log_g_mu = [np.log(g_coarse) if v == mu_c else np.log(_solve_g(coarse_mesh, grasp, delta, nu_c, v, pads, n_steps)) for v in mus]
    s_nu = _interpolated(nus, np.array(log_g_nu) - np.log(g_coarse))
    s_mu = _interpolated(mus, np.array(log_g_mu) - np.log(g_coarse))
    camera_sd = 0.0
    if priors.camera_position_sd_m > 0 or priors.camera_angle_sd_deg > 0:
        rng = np.random.default_rng(seed + 1)
        field_ = grasp_size_field(surface, [grasp], size_near_m, pads=pads)
        moved_log = []
        for _ in range(CAMERA_POSE_DRAWS):
            moved = _moved_grasp(grasp, surface, width, rng.normal(0, np.radians(priors.camera_angle_sd_deg), 3),
                                 rng.normal(0, priors.camera_position_sd_m, 3))
            if not axis_meets_object(surface, moved):
                warnings.append("camera pose: a draw of the hand-eye error moves the grasp off the object; the interval is a lower bound")
                continue
            mesh = level_mesher(surface, moved, pads)(field_).without_flat_tets()
            moved_log.append(np.log(_solve_g(mesh, moved, delta, nu_c, mu_c, pads, n_steps) / g_coarse))
        camera_sd = float(np.sqrt(np.mean(np.square(moved_log)))) if moved_log else 0.0
    seconds["sensitivities"] = time.perf_counter() - t0

    # 4. Monte Carlo in log E
    rng = np.random.default_rng(seed)
    n = int(samples)
    terms = {
        "nu": -s_nu(rng.uniform(*priors.nu, n)),
        "friction": -s_mu(rng.uniform(*priors.friction, n)),
        "discretisation": rng.normal(0, DISCRETISATION_LOG_SD, n),
        "registration": -_quantile_draws(REGISTRATION_LOG_ERROR_QUANTILES, rng, n),
        "camera_pose": rng.normal(0, camera_sd, n),
        "encoder": -p * rng.normal(0, np.sqrt(2) * priors.distance_sd_m, n) / delta,
    }
    F_true = (F - rng.normal(0, priors.force_offset_sd_n, n)) / (1 + rng.normal(0, priors.force_gain_sd, n))
    if (F_true <= 0).any():
        warnings.append(f"force: {F} N is within the force sensor's offset σ ({priors.force_offset_sd_n} N) of zero")
    terms["force"] = np.log(np.maximum(F_true, 1e-12 * F) / F)
    logE = np.log(F / g) + sum(terms.values())
    lo, mid, hi = np.exp(np.percentile(logE, [2.5, 50, 97.5]))
    budget = {k: float(50 * (np.exp(np.percentile(v, 97.5)) - np.exp(np.percentile(v, 2.5)))) for k, v in terms.items()}
    seconds["total"] = time.perf_counter() - t_start
    return PhysicsEstimate(E_pa=float(mid), E_low_pa=float(lo), E_high_pa=float(hi), force_n=F, squeeze_m=float(delta), g_n_per_pa=g,
                           nu=nu_c, friction=mu_c, grasp=grasp, fit_cost_m=float(est.score_m), fit_rms_m=float(est.icp_rms_m),
                           attempts=len(made), budget=budget, warnings=warnings, seconds={k: round(v, 2) for k, v in seconds.items()},
                           levels_g_n_per_pa=[float(x) for x in e.forces_n], samples=n)
