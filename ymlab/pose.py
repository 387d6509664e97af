"""Where the pads sit on a known object, read off the initial depth image: the grasp estimated, not handed over.

A robot that has met an object before knows its surface, but not where its fingers closed on it this time. What it
does know: its camera's pose relative to its gripper (hand-eye calibration), the distance d₀ between its tips
before the squeeze, the gap it leaves at first touch (``SqueezeConfig.approach_gap_m``), and the initial depth
image. This module registers the object's surface to that image, which gives the grasp in the object's frame; the
FEM at the estimated grasp then gives g = F/E and E = F/g (:func:`ymlab.analysis.fem_force_per_pa` with
``grasps=``): the model-based estimator without the pose known.

Coordinates. *Grasp coordinates* are (c, a, b) with the origin at the grasp centre (``gripper.grasp_frame``): the
gripper's boxes are axis-aligned there (``GripperGeometry.boxes``). A pose (Q, p) maps grasp coordinates y to the
object's frame, x = Q y + p; Q's columns are the grasp's closing, approach and c × a, p its centre. The camera frame
is SAPIEN's (x forward along the optical axis, y left, z up); a depth pixel is the distance along x.

The method, per image (seconds on one core):
1. Hypotheses from the object alone: first contacts P1 drawn on its surface, the closing direction −n₁, the far
   side of the chord P2 by ray casting, kept where |P2 − P1| matches the measured width w = d₀ − 2·gap; each taken
   at ``rolls`` turns about the closing axis. The pads then touch at (∓w/2, 0, 0) in grasp coordinates.
2. Each hypothesis is scored by how far a subsample of the depth points (the gripper's own pixels removed) lies
   from the surface; the best are re-scored by *render and compare*: the surface ray-cast from the camera at a
   coarse grid of the image's own pixels, each pixel's depth against the observed one (capped; a pixel seen in one
   and empty in the other costs the cap, so the silhouette counts, not only the points).
3. The best few are refined by point-to-plane ICP, with the two contact points held on the surface, and the best of
   those polished on the render-and-compare score (Nelder–Mead over the six pose parameters); the lowest score wins.

Symmetric objects have several equally good poses (the box's, the orange's), which give nearly the same g, so the pose
error is not what to read: the force per pascal at the estimated grasp against the true one is (studies/grasp_from_depth). The
polish does not hold the contacts on the surface, and :func:`estimate_grasp` does not check that the final closing axis
meets the object: a corner grasp can end with its axis just beyond the edge (studies/grasp_from_depth, rectangle grasps 8 and 49).

A second look (:class:`PoseRetry`, :func:`estimate_grasp_retried`; studies/grasp_from_depth): an estimate whose cost is high or whose
closing axis misses the object is one the robot can see has failed, so the estimate is made again from fresh draws (another
seed), and the best accepted attempt is kept. The first attempt is :func:`estimate_grasp` unchanged.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
import trimesh

from .configs import CameraConfig, SqueezeConfig
from .gripper import GripperGeometry, grasp_frame
from .grasps import Grasp


@dataclass(frozen=True)
class PoseConfig:
    """Settings of :func:`estimate_grasp` (lengths in m). Chosen on development grasps (seed 7), not on a reported set."""

    n_contacts: int = 200  # hypotheses' first contacts with a matching width...
    max_draws: int = 20000  # ...drawn from at most this many surface points
    width_tol_m: float = 2e-3  # |P2 − P1| − w accepted
    rolls: int = 24  # turns about the closing axis per first contact
    n_score_points: int = 200  # depth points that score the hypotheses
    n_render: int = 30  # hypotheses re-scored by render and compare...
    n_refine: int = 4  # ...and refined by ICP...
    n_polish: int = 2  # ...and the best of those polished
    n_points: int = 3000  # depth points in the ICP
    icp_iterations: int = 30
    trim_m: float = 2e-3  # ICP: correspondences further than this are left out
    contact_weight: float = 0.2  # ICP: the two contact points' share of the total weight
    render_stride: int = 7  # render and compare on every 7th pixel of each row and column...
    polish_stride: int = 6  # ...and on every 6th in the final polish
    cap_m: float = 3e-3  # a pixel's cost at most (and that of one seen in only one image)
    polish_iterations: int = 100
    surface_spacing_m: float = 5e-4  # spacing of the surface samples the points are matched to
    gripper_margin_m: float = 5e-4  # depth points this close to the gripper's boxes are the gripper's
    seed: int = 0

    def __post_init__(self):
        counts = ("n_contacts", "max_draws", "rolls", "n_score_points", "n_render", "n_refine", "n_points", "icp_iterations",
                  "render_stride", "polish_stride", "polish_iterations")
        for name in counts:
            v = getattr(self, name)
            if isinstance(v, bool) or int(v) != v or v < 1:
                raise ValueError(f"PoseConfig.{name} must be a positive whole number, got {v!r}")
        for name in ("width_tol_m", "trim_m", "cap_m", "surface_spacing_m"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"PoseConfig.{name} must be positive (m), got {getattr(self, name)}")
        if not 0 <= self.contact_weight < 1:
            raise ValueError(f"PoseConfig.contact_weight must lie in [0, 1), got {self.contact_weight}")
        if isinstance(self.n_polish, bool) or int(self.n_polish) != self.n_polish or self.n_polish < 0:
            raise ValueError(f"PoseConfig.n_polish must be a whole number >= 0, got {self.n_polish!r}")
        if not self.n_polish <= self.n_refine <= self.n_render:
            raise ValueError("PoseConfig needs n_polish <= n_refine <= n_render")


@dataclass
class PoseEstimate:
    """The estimated grasp (object frame, m) and how well the surface explains the image."""

    grasp: Grasp
    score_m: float  # render-and-compare cost: mean |Δ depth| per pixel, capped (m)
    icp_rms_m: float  # RMS distance of the kept depth points to their nearest surface sample (m), after the refinement
    hypotheses: int  # (first contact, roll) pairs tried
    seconds: float
    candidates: list = field(default_factory=list)  # (score, Q, p) of every refined candidate


@dataclass(frozen=True)
class PoseRetry:
    """When an estimate is made again (:func:`estimate_grasp_retried`). An attempt is *accepted* when its
    render-and-compare cost is at most ``above_m`` (m) and its closing axis meets the object on both sides; otherwise
    the next attempt is :func:`estimate_grasp` with ``PoseConfig.seed + k·seed_step`` (fresh surface samples and
    hypotheses), up to ``attempts`` in all. The first accepted attempt is kept, or, when none is, the cheapest whose axis
    meets the object (the cheapest of all when none does). Chosen on development grasps (seed 7, studies/grasp_from_depth)."""

    above_m: float = 1e-4
    attempts: int = 3
    seed_step: int = 1000  # far from the seeds a study compares (0, 1, 2), so no attempt repeats another seed's first

    def __post_init__(self):
        if not (np.isfinite(self.above_m) and self.above_m > 0):
            raise ValueError(f"PoseRetry.above_m must be a positive cost (m), got {self.above_m}")
        for name in ("attempts", "seed_step"):
            v = getattr(self, name)
            if isinstance(v, bool) or int(v) != v or v < 1:
                raise ValueError(f"PoseRetry.{name} must be a positive whole number, got {v!r}")
            object.__setattr__(self, name, int(v))  # 3.0 is 3: a count and a seed step stay whole numbers

    def accepts(self, score_m, meets):
        """Whether an attempt of this cost (m) and axis check is accepted (elementwise on arrays)."""
        return np.logical_and(meets, np.asarray(score_m) <= self.above_m)

    def kept(self, scores_m, meets) -> tuple[int, int]:
        """(the attempt kept, the attempts made) when attempts with these costs (m) and axis checks come in order:
        the first accepted, else the cheapest whose axis meets the object, else the cheapest. Replays the policy on
        attempts made in advance (studies/grasp_from_depth compares thresholds this way)."""
        scores, meets = np.asarray(scores_m, float), np.asarray(meets, bool)
        if len(scores) == 0 or len(scores) != len(meets):
            raise ValueError("PoseRetry.kept needs one cost and one axis check per attempt")
        scores, meets = scores[: self.attempts], meets[: self.attempts]
        ok = self.accepts(scores, meets)
        if ok.any():
            k = int(np.argmax(ok))
            return k, k + 1
        pool = np.flatnonzero(meets) if meets.any() else np.arange(len(scores))
        return int(pool[np.argmin(scores[pool])]), len(scores)

    def config(self, config: "PoseConfig", attempt: int) -> "PoseConfig":
        """The settings of attempt ``attempt`` (0: ``config`` itself)."""
        return config if attempt == 0 else dataclasses.replace(config, seed=config.seed + attempt * self.seed_step)


def axis_meets_object(surface: trimesh.Trimesh, grasp: Grasp) -> bool:
    """Whether the grasp's closing axis, from its centre, leaves the surface on both pads' sides
    (:func:`ymlab.references.grasp_contacts_m`): a grasp whose axis misses the object is not one a squeeze can make."""
    from .references import grasp_contacts_m

    try:
        grasp_contacts_m(surface, grasp)
    except ValueError:
        return False
    return True


def camera_rays(camera: CameraConfig) -> np.ndarray:
    """(H, W, 3) rays in the camera frame scaled to unit depth: the pixel (row i, column j) at depth z sees
    z·ray[i, j]. Square pixels, focal length f = (H/2) / tan(fovy/2) in pixels, the principal point at the centre."""
    f = 0.5 * camera.height_px / np.tan(np.radians(camera.fovy_deg) / 2)
    u = np.arange(camera.width_px) + 0.5 - camera.width_px / 2
    v = np.arange(camera.height_px) + 0.5 - camera.height_px / 2
    U, V = np.meshgrid(u, v)
    return np.stack([np.ones_like(U), -U / f, -V / f], axis=-1)


def check_depth_image(depth_m, camera: CameraConfig) -> np.ndarray:
    """The depth image (m) as a float array of the camera's shape, finite and non-negative (0: nothing seen)."""
    d = np.asarray(depth_m, float)
    if d.shape != (camera.height_px, camera.width_px):
        raise ValueError(f"the depth image is {d.shape}, the camera's is {(camera.height_px, camera.width_px)}")
    if not np.isfinite(d).all() or (d < 0).any():
        raise ValueError("the depth image must be finite and non-negative (m; 0 where nothing is seen)")
    if not (d > 0).any():
        raise ValueError("the depth image sees nothing")
    return d


def depth_points_m(depth_m, camera: CameraConfig) -> np.ndarray:
    """(n, 3) points (m, camera frame) of the pixels that see something."""
    d = check_depth_image(depth_m, camera)
    seen = d > 0
    return camera_rays(camera)[seen] * d[seen][:, None]


def camera_in_grasp(grasp: Grasp, camera: CameraConfig) -> tuple[np.ndarray, np.ndarray]:
    """(R, t): the camera's pose in grasp coordinates, a camera-frame point q being R q + t there. A robot knows it
    from its hand-eye calibration; here it is read off the simulation's placement (``simulation.camera_pose``)."""
    from .simulation import camera_pose

    pos, rot = camera_pose(grasp, camera)
    F = grasp_frame(grasp.closing, grasp.approach)
    return F @ rot, F @ (np.asarray(pos, float) - grasp.center_m)


def on_gripper(points_g: np.ndarray, width_m: float, gripper: GripperGeometry = GripperGeometry(), margin_m: float = 5e-4) -> np.ndarray:
    """Whether each point (grasp coordinates, m) lies within ``margin_m`` of the gripper's boxes, fingers at ``width_m``."""
    hit = np.zeros(len(points_g), bool)
    for _, centre, half in gripper.boxes(width_m):
        hit |= (np.abs(points_g - centre) <= half + margin_m).all(axis=1)
    return hit


def pose_of(grasp: Grasp) -> tuple[np.ndarray, np.ndarray]:
    """(Q, p) of a grasp: Q's columns its closing, approach and c × a, p its centre."""
    return grasp_frame(grasp.closing, grasp.approach).T, np.asarray(grasp.center_m, float)


def grasp_of(Q: np.ndarray, p: np.ndarray, width_m: float, surface: trimesh.Trimesh, index: int | None = None) -> Grasp:
    """The grasp of pose (Q, p) whose pads touch at (∓w/2, 0, 0): P1 and its normal taken from the surface point
    nearest to p − (w/2)·c."""
    c, a = Q[:, 0], Q[:, 1]
    p1 = p - 0.5 * width_m * c
    near, _, tri = trimesh.proximity.closest_point(surface, p1[None])
    return Grasp(center_m=np.asarray(p, float), closing=c, approach=a, contact_m=near[0], normal=surface.face_normals[tri[0]], index=index)


def _rotation(w: np.ndarray) -> np.ndarray:
    """exp([w]×), Rodrigues."""
    th = float(np.linalg.norm(w))
    if th < 1e-15:
        return np.eye(3)
    k = w / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K


class SurfaceModel:
    """A known object's surface prepared for registration: dense samples with their normals in a k-d tree, and
    ray casting for rendering and chords."""

    def __init__(self, surface: trimesh.Trimesh, spacing_m: float = 5e-4, seed: int = 0):
        from scipy.spatial import cKDTree

        if not surface.is_watertight:
            raise ValueError("pose estimation needs a closed (watertight) surface")
        self.surface = surface
        n = int(np.clip(surface.area / spacing_m**2, 5000, 400000))
        pts, faces = trimesh.sample.sample_surface(surface, n, seed=np.random.default_rng(seed))
        self.points, self.normals = np.asarray(pts), surface.face_normals[faces]
        self.tree = cKDTree(self.points)
        self.ray = surface.ray
        self.scale = float(np.linalg.norm(surface.extents))

    def nearest(self, x: np.ndarray, upper_m: float = np.inf):
        """(distance, sample index) of each point's nearest surface sample (index len(points) beyond ``upper_m``)."""
        return self.tree.query(x, distance_upper_bound=upper_m)

    def render_depth(self, origin: np.ndarray, forward: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """Depth along ``forward`` of the first surface hit of each ray from ``origin`` (0 where none)."""
        d = directions / np.linalg.norm(directions, axis=1, keepdims=True)
        loc, ray_idx, _ = self.ray.intersects_location(np.repeat(origin[None], len(d), 0), d, multiple_hits=False)
        z = np.zeros(len(d))
        if len(loc):
            z[ray_idx] = (loc - origin) @ forward
        return z

    def chords(self, p1: np.ndarray, c: np.ndarray):
        """(P2, valid) for rays from each P1 along c: P2 the farthest crossing, valid where the ray crosses the
        surface exactly once beyond P1 (the chord stays inside)."""
        eps = 1e-6 * self.scale
        loc, ray_idx, _ = self.ray.intersects_location(p1 + eps * c, c, multiple_hits=True)
        p2 = np.full_like(p1, np.nan)
        valid = np.zeros(len(p1), bool)
        if len(loc) == 0:
            return p2, valid
        t = ((loc - p1[ray_idx]) * c[ray_idx]).sum(1)
        keep = t > 2 * eps
        loc, ray_idx, t = loc[keep], ray_idx[keep], t[keep]
        order = np.lexsort((t, ray_idx))
        loc, ray_idx, t = loc[order], ray_idx[order], t[order]
        new = np.concatenate([[True], (np.diff(ray_idx) != 0) | (np.diff(t) > 10 * eps)])
        crossings = np.bincount(ray_idx[new], minlength=len(p1))
        last = np.concatenate([np.diff(ray_idx) != 0, [True]])
        p2[ray_idx[last]] = loc[last]
        valid = crossings == 1
        return p2, valid


class DepthObservation:
    """The depth image as the registration sees it: its object points in grasp coordinates and its coarse grids."""

    def __init__(self, depth_m, camera: CameraConfig, R_gc, t_gc, width_m: float, gripper: GripperGeometry, config: PoseConfig):
        d = check_depth_image(depth_m, camera)
        self.rays = camera_rays(camera)
        self.R, self.t = np.asarray(R_gc, float), np.asarray(t_gc, float)
        pts_g = (self.rays * d[..., None]) @ self.R.T + self.t  # (H, W, 3) grasp coordinates
        self.gripper_px = (d > 0) & on_gripper(pts_g.reshape(-1, 3), width_m, gripper, config.gripper_margin_m).reshape(d.shape)
        obj = (d > 0) & ~self.gripper_px
        if obj.sum() < 50:
            raise ValueError(f"the depth image shows only {int(obj.sum())} pixels of the object beside the gripper")
        self.points_g = pts_g[obj]
        self.depth = d
        self.grids = {}

    def grid(self, stride: int):
        """(rays (k, 3) camera frame, observed depth (k,), gripper (k,)) on every ``stride``-th pixel."""
        if stride not in self.grids:
            s = slice(stride // 2, None, stride)
            self.grids[stride] = (self.rays[s, s].reshape(-1, 3), self.depth[s, s].ravel(), self.gripper_px[s, s].ravel())
        return self.grids[stride]


def render_score(model: SurfaceModel, obs: DepthObservation, Q: np.ndarray, p: np.ndarray, stride: int, cap_m: float) -> float:
    """Mean per-pixel |z_model − z_observed| (capped at ``cap_m``; a pixel seen in one image only costs the cap) over
    the pixels on a ``stride`` grid that either sees, the gripper's pixels left out: render and compare."""
    rays, z_obs, grip = obs.grid(stride)
    R_oc = Q @ obs.R  # camera axes in the object frame
    origin = Q @ obs.t + p
    z = model.render_depth(origin, R_oc[:, 0], rays @ R_oc.T)
    use = ~grip & ((z > 0) | (z_obs > 0))
    cost = np.where((z > 0) & (z_obs > 0), np.minimum(np.abs(z - z_obs), cap_m), cap_m)
    return float(cost[use].mean()) if use.any() else cap_m


def grasp_hypotheses(model: SurfaceModel, width_m: float, config: PoseConfig = PoseConfig()):
    """(Q (k, 3, 3), p (k, 3)) of hypotheses: first contacts P1 drawn over the surface (area-weighted), the closing
    direction −n₁, the chord's far end P2 where it is |P2 − P1| = w ± tol, each at ``rolls`` turns about c."""
    surface, rng = model.surface, np.random.default_rng(config.seed)
    centres, closings, drawn = [], [], 0
    while sum(len(c) for c in centres) < config.n_contacts and drawn < config.max_draws:
        n = min(2000, config.max_draws - drawn)
        drawn += n
        pts, faces = trimesh.sample.sample_surface(surface, n, seed=rng)
        c = -surface.face_normals[faces]
        p2, valid = model.chords(np.asarray(pts), c)
        w = np.linalg.norm(p2 - pts, axis=1)
        ok = valid & (np.abs(np.nan_to_num(w, nan=np.inf) - width_m) <= config.width_tol_m)
        centres.append(0.5 * (pts[ok] + p2[ok]))
        closings.append(c[ok])
    centres, closings = np.concatenate(centres)[: config.n_contacts], np.concatenate(closings)[: config.n_contacts]
    if len(centres) == 0:
        raise ValueError(f"no chord of this object is {width_m * 1e3:.1f} ± {config.width_tol_m * 1e3:.1f} mm wide along a surface normal: "
                         "is it the right object, or the tip distance in m?")
    e1 = np.cross(closings, np.where(np.abs(closings[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]]))
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(closings, e1)
    beta = 2 * np.pi * np.arange(config.rolls) / config.rolls
    a = np.cos(beta)[None, :, None] * e1[:, None] + np.sin(beta)[None, :, None] * e2[:, None]  # (k, rolls, 3)
    c = np.broadcast_to(closings[:, None], a.shape)
    Q = np.stack([c, a, np.cross(c, a)], axis=-1).reshape(-1, 3, 3)
    p = np.broadcast_to(centres[:, None], a.shape).reshape(-1, 3)
    return Q, p


def _icp(model: SurfaceModel, y: np.ndarray, Q: np.ndarray, p: np.ndarray, width_m: float, config: PoseConfig):
    """Point-to-plane ICP of grasp-coordinate points y onto the surface, the contact points (∓w/2, 0, 0) held on it
    with ``contact_weight`` of the total weight. Returns (Q, p, RMS distance of the kept points)."""
    contacts = np.array([[-width_m / 2, 0, 0], [width_m / 2, 0, 0]])
    ys = np.vstack([y, contacts])
    w = np.ones(len(ys))
    rms = np.inf
    for _ in range(config.icp_iterations):
        x = ys @ Q.T + p
        dist, k = model.nearest(x)
        keep = dist <= config.trim_m
        keep[-2:] = True
        if keep[:-2].sum() < 20:
            break
        w[:-2] = 1.0
        w[-2:] = config.contact_weight / (1 - config.contact_weight) * keep[:-2].sum() / 2
        q, n = model.points[k[keep]], model.normals[k[keep]]
        xk, wk = x[keep], w[keep]
        centre = p
        r = ((xk - q) * n).sum(1)
        J = np.hstack([np.cross(xk - centre, n), n])
        A = (J * wk[:, None]).T @ J + 1e-12 * np.eye(6)
        step = -np.linalg.solve(A, (J * wk[:, None]).T @ r)
        R = _rotation(step[:3])
        Q, p = R @ Q, p + step[3:]
        rms = float(np.sqrt(np.mean(r[:-2] ** 2)))
        if np.linalg.norm(step[:3]) < 1e-6 and np.linalg.norm(step[3:]) < 1e-7:
            break
    U, _, Vt = np.linalg.svd(Q)
    return U @ Vt, p, rms


def _polish(model, obs, Q, p, config: PoseConfig):
    """Nelder–Mead on the render-and-compare score over a rotation vector (rad) and a translation (m) about (Q, p)."""
    from scipy.optimize import minimize

    scale = np.array([0.02, 0.02, 0.02, 1e-3, 1e-3, 1e-3])  # 1.1° and 1 mm per unit

    def pose(z):
        return _rotation(z[:3] * scale[:3]) @ Q, p + z[3:] * scale[3:]

    def cost(z):
        return render_score(model, obs, *pose(z), config.polish_stride, config.cap_m)

    res = minimize(cost, np.zeros(6), method="Nelder-Mead", options={"maxfev": config.polish_iterations, "initial_simplex": np.vstack([np.zeros(6), np.eye(6)]),
                                                                    "xatol": 1e-2, "fatol": 1e-7})
    Qn, pn = pose(res.x)
    return Qn, pn, float(res.fun)


def estimate_grasp(surface, depth_m, camera: CameraConfig, R_gc, t_gc, distance_initial_m: float, squeeze: SqueezeConfig = SqueezeConfig(),
                   config: PoseConfig = PoseConfig(), model: SurfaceModel | None = None) -> PoseEstimate:
    """The grasp on a known object's ``surface`` (m) from the initial depth image (m, the camera's shape), the
    camera's pose in grasp coordinates (R_gc, t_gc: :func:`camera_in_grasp`) and the tips' initial distance d₀ (m).
    ``model``: a :class:`SurfaceModel` of the surface to reuse across images (made with ``config``'s spacing and seed,
    as it would be made here). See the module docstring."""
    import time

    t0 = time.perf_counter()
    width = float(distance_initial_m) - 2 * squeeze.approach_gap_m
    if not (np.isfinite(width) and width > 0):
        raise ValueError(f"the initial tip distance {distance_initial_m} m leaves no object between gaps of {squeeze.approach_gap_m} m")
    model = SurfaceModel(surface, config.surface_spacing_m, config.seed) if model is None else model
    obs = DepthObservation(depth_m, camera, R_gc, t_gc, distance_initial_m, squeeze.gripper, config)
    rng = np.random.default_rng(config.seed)
    y = obs.points_g
    y_score = y[rng.choice(len(y), min(config.n_score_points, len(y)), replace=False)]
    y_icp = y[rng.choice(len(y), min(config.n_points, len(y)), replace=False)]
    Q, p = grasp_hypotheses(model, width, config)
    x = np.einsum("kij,sj->ksi", Q, y_score) + p[:, None]
    dist, _ = model.nearest(x.reshape(-1, 3), upper_m=config.cap_m)
    coarse = np.minimum(dist, config.cap_m).reshape(len(Q), -1).mean(1)
    best = np.argsort(coarse)[: config.n_render]
    rendered = [render_score(model, obs, Q[k], p[k], config.render_stride, config.cap_m) for k in best]
    candidates = []
    for k in best[np.argsort(rendered)[: config.n_refine]]:
        Qi, pi, _ = _icp(model, y_icp, Q[k], p[k], width, config)
        candidates.append((render_score(model, obs, Qi, pi, config.polish_stride, config.cap_m), Qi, pi))
    candidates.sort(key=lambda c: c[0])
    for i, (_, Qi, pi) in enumerate(candidates[: config.n_polish]):
        Qi, pi, score = _polish(model, obs, Qi, pi, config)
        candidates[i] = (score, Qi, pi)
    score, Qb, pb = min(candidates, key=lambda c: c[0])
    x = y_icp @ Qb.T + pb
    dist, _ = model.nearest(x)
    rms = float(np.sqrt(np.mean(dist[dist <= config.trim_m] ** 2))) if (dist <= config.trim_m).any() else np.inf
    return PoseEstimate(grasp=grasp_of(Qb, pb, width, surface), score_m=score, icp_rms_m=rms, hypotheses=len(Q),
                        seconds=time.perf_counter() - t0, candidates=candidates)


def estimate_grasp_retried(surface, depth_m, camera: CameraConfig, R_gc, t_gc, distance_initial_m: float, squeeze: SqueezeConfig = SqueezeConfig(),
                           config: PoseConfig = PoseConfig(), retry: PoseRetry = PoseRetry(), model: SurfaceModel | None = None,
                           attempt=None) -> tuple[PoseEstimate, list[PoseEstimate]]:
    """:func:`estimate_grasp` with a second look (:class:`PoseRetry`): (the estimate kept, every attempt made, in order).
    ``attempt(k, config_k)``, when given, makes attempt k instead (e.g. read from a cache); by default it is
    :func:`estimate_grasp` with ``retry.config(config, k)``."""
    if attempt is None:  # model serves the first attempt; each later one samples the surface with its own seed
        attempt = lambda k, cfg: estimate_grasp(surface, depth_m, camera, R_gc, t_gc, distance_initial_m, squeeze, cfg, model if k == 0 else None)  # noqa: E731
    made, meets = [], []
    while len(made) < retry.attempts and not (made and retry.accepts(made[-1].score_m, meets[-1])):
        made.append(attempt(len(made), retry.config(config, len(made))))
        meets.append(axis_meets_object(surface, made[-1].grasp))
    kept, n = retry.kept([e.score_m for e in made], meets)
    assert n == len(made)
    return made[kept], made


def grasp_pose_error(estimated: Grasp, true: Grasp) -> dict:
    """How far the estimated grasp lies from the true one, blind to the gripper's own symmetry (its pads swapped:
    c → −c about the approach): the centres' distance (m), the angle between the closing lines and between the
    approach vectors (degrees). Symmetric objects can be off by one of their symmetries and still exact in g."""
    Qe, pe = pose_of(estimated)
    Qt, pt = pose_of(true)
    deg = lambda cos: float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))  # noqa: E731
    return {"centre_error_m": float(np.linalg.norm(pe - pt)), "axis_error_deg": deg(abs(Qe[:, 0] @ Qt[:, 0])),
            "approach_error_deg": deg(Qe[:, 1] @ Qt[:, 1])}


def _pose_key(surface, depth, camera, R, t, d0, squeeze, config) -> str:
    import hashlib

    from .meshes import surface_hash

    h = hashlib.sha256(surface_hash(surface).encode())
    for a in (depth, R, t, [d0]):
        h.update(np.ascontiguousarray(a, float).tobytes())
    h.update(repr((camera, squeeze.approach_gap_m, squeeze.gripper, config)).encode())
    return h.hexdigest()[:24]


def _save_estimate(e: PoseEstimate, path) -> None:
    Q, p = pose_of(e.grasp)
    np.savez(path, Q=Q, p=p, closing=e.grasp.closing, approach=e.grasp.approach, contact=e.grasp.contact_m, normal=e.grasp.normal,
             score=e.score_m, rms=e.icp_rms_m, hypotheses=e.hypotheses, seconds=e.seconds, candidate_scores=np.array([c[0] for c in e.candidates]))


def _load_estimate(path) -> PoseEstimate:
    """The estimate as :func:`_save_estimate` wrote it: its grasp's closing and approach as made, bit for bit (an
    entry written before they were stored gives its frame's columns, which can differ in the last bit)."""
    with np.load(path) as f:
        closing, approach = (f["closing"], f["approach"]) if "closing" in f else (f["Q"][:, 0], f["Q"][:, 1])
        g = Grasp(center_m=f["p"], closing=closing, approach=approach, contact_m=f["contact"], normal=f["normal"])
        return PoseEstimate(g, float(f["score"]), float(f["rms"]), int(f["hypotheses"]), float(f["seconds"]),
                            [(float(s), None, None) for s in f["candidate_scores"]])


def dataset_grasp_estimates(folder, index, config: PoseConfig = PoseConfig(), cache_dir="default", progress: bool = True,
                            retry: PoseRetry | None = None):
    """The grasp of every (object, grasp_id) in ``index`` estimated from its first sample's initial depth image and
    initial tip distance (with ideal depth all of a grasp's samples start from the same image), on the object's own
    surface (``objects.load_surface``: the analytic or the user's surface, not the dataset's FEM mesh the images were
    rendered from). Cached per image and attempt unless ``cache_dir`` is None. With ``retry``, each estimate is
    :func:`estimate_grasp_retried`'s (its first attempt is the estimate without it, read from the same cache entry).
    Returns (table, grasps): one row per grasp (object, grasp_id, sample, score_m, icp_rms_m, hypotheses, seconds and
    :func:`grasp_pose_error`'s columns against the dataset's grasp; with ``retry`` also ``attempts`` made, ``kept``
    (the attempt kept, from 0), ``first_score_m`` and ``axis_meets_object``, and seconds summed over the attempts),
    and {(object, grasp_id): the estimated Grasp}."""
    import pandas as pd
    from tqdm.auto import tqdm

    from .objects import load_surface, object_key
    from .store import CACHE_ROOT, DatasetFolder, cached

    store = DatasetFolder(folder)
    cfg = store.config()
    sq, cam = cfg.squeeze, cfg.squeeze.camera
    cache = CACHE_ROOT / "poses" if cache_dir == "default" else cache_dir  # one entry per (image, camera, d0, surface, settings)
    first = index.sort_values("sample").groupby(["object", "grasp_id"], observed=True, sort=True).head(1)
    rows, grasps, models, later_models = [], {}, {}, {}
    for _, r in tqdm(list(first.iterrows()), desc="grasps from depth", unit="grasp", disable=not progress):
        name, gid = str(r.object), int(r.grasp_id)
        spec = next(o for o in cfg.objects if object_key(o) == name)
        if name not in models:
            surface = load_surface(spec, cfg.object_scale)
            models[name] = (surface, SurfaceModel(surface, config.surface_spacing_m, config.seed), store.grasps(name))
        surface, model, true_grasps = models[name]
        true = true_grasps[gid]
        depth, _ = store.depth_pair_m(int(r["sample"]), index)
        R, t = camera_in_grasp(true, cam)
        d0 = float(r.distance_initial_m)

        def model_for(k, cfg_k, name=name, surface=surface, model=model):
            """Attempt 0's model is the object's; a later attempt's samples the surface with its own seed, as
            estimate_grasp would without one (made once per object and seed)."""
            if k == 0:
                return model
            if (name, cfg_k.seed) not in later_models:
                later_models[(name, cfg_k.seed)] = SurfaceModel(surface, cfg_k.surface_spacing_m, cfg_k.seed)
            return later_models[(name, cfg_k.seed)]

        def attempt(k, cfg_k):
            return cached(cache, _pose_key(surface, depth, cam, R, t, d0, sq, cfg_k),
                          lambda: estimate_grasp(surface, depth, cam, R, t, d0, sq, cfg_k, model_for(k, cfg_k)), _load_estimate, _save_estimate)

        if retry is None:
            est, made = attempt(0, config), None
        else:
            est, made = estimate_grasp_retried(surface, depth, cam, R, t, d0, sq, config, retry, model, attempt=attempt)
        grasps[(name, gid)] = dataclasses.replace(est.grasp, index=gid)
        extra = {} if made is None else {"attempts": len(made), "kept": next(k for k, e in enumerate(made) if e is est), "first_score_m": made[0].score_m,
                                         "axis_meets_object": axis_meets_object(surface, est.grasp)}
        rows.append({"object": name, "grasp_id": gid, "sample": int(r["sample"]), "score_m": est.score_m, "icp_rms_m": est.icp_rms_m,
                     "hypotheses": est.hypotheses, "seconds": float(sum(e.seconds for e in (made or [est]))), **extra,
                     **grasp_pose_error(est.grasp, true)})
    return pd.DataFrame(rows), grasps
