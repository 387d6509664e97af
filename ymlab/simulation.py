"""One squeeze sample (thesis §4.1.2, §4.2.2): SAPIEN gripper, scene and depth camera; ymlab FEM for the object.

SAPIEN 3.0.3 has rigid bodies and articulations but no soft bodies in its Python API, so the soft object's
mechanics come from :mod:`ymlab.fem` and everything else from SAPIEN:

- the gripper is an articulation built in code (:class:`ymlab.gripper.GripperGeometry`): a base fixed at the
  grasp pose and two prismatic fingers with PD drives, thin pads at their tips;
- each physics step the FEM's contact reaction at the current gap acts on the finger links, so the distance
  read from SAPIEN includes the drives' compliance and the force trace the gripper's dynamics;
- the object is rendered from the FEM's deformed surface; a depth camera at local spherical coordinates
  (r, θ, φ) of a frame at the contact point takes the initial and the final depth image.

Speed comes from the physics of :mod:`ymlab.fem`: for the linear material the response of one grasp is one
force-versus-squeeze curve at E = 1 Pa (forces scale with E) and the displacement fields at the load steps
(linear in the squeeze within a contact set, so interpolation between steps is exact). It is solved once per
(object, grasp, ν) — :func:`grasp_response`, cached on disk — and reused for every E.

Sequence: the fingers start open, close until each pad is ``approach_gap_m`` from its contact (the initial
state), squeeze until the drives' targets are ``squeeze_m`` closer, and hold for ``hold_s``; the final state is
the end of the hold.
"""
from __future__ import annotations

import hashlib
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .configs import CameraConfig, SqueezeConfig, check_nu, check_nu_range
from .fem import ContactConvergenceError, Material
from .fem import squeeze as fem_squeeze
from .forces import add_sensor_noise, extract_force
from .grasps import Grasp
from .gripper import base_rotation, grasp_frame
from .meshes import DEFAULT_CACHE, TetMesh
from .files import cached
from .threads import limited_blas

RESPONSE_CACHE = DEFAULT_CACHE.parent / "responses"

@dataclass
class SimObject:
    """An object to squeeze: its name, closed surface and tetrahedral mesh (m)."""

    name: str
    mesh: TetMesh

    @classmethod
    def from_name(cls, name: str) -> "SimObject":
        from .meshes import object_mesh

        return cls(name, object_mesh(name))


# --------------------------------------------------------------------------------------------- FEM response
@dataclass
class GraspResponse:
    """The FEM's answer for one (object, grasp, ν) at E = 1 Pa, for every squeeze up to ``squeeze_m[-1]``.

    ``force_per_pa[k, p]`` is pad p's normal force (N per Pa of E) at squeeze ``squeeze_m[k]`` (m), and
    ``surface_displacement_m[k]`` the displacement of the surface nodes ``surface_nodes``; ``contact_offsets_m``
    are the distances from the grasp centre to each pad's first contact along ∓c.
    """

    squeeze_m: np.ndarray
    force_per_pa: np.ndarray
    surface_nodes: np.ndarray
    surface_displacement_m: np.ndarray
    contact_offsets_m: np.ndarray
    seconds: float = 0.0
    max_step_iterations: int = 0  # the most contact iterations any load step took
    friction_band: float = 0.0  # the widest stick/slip band a load step needed (0: exact; see ymlab.fem)

    def force_n(self, E_pa: float, squeeze_m) -> np.ndarray:
        """Each pad's force (N) at squeeze(s) ``squeeze_m``: E times the interpolated curve; 0 without contact."""
        s = np.atleast_1d(np.asarray(squeeze_m, float))
        k = np.clip(np.searchsorted(self.squeeze_m, s) - 1, 0, len(self.squeeze_m) - 2)
        s0, s1 = self.squeeze_m[k], self.squeeze_m[k + 1]
        w = ((s - s0) / (s1 - s0))[:, None]
        f = (1 - w) * self.force_per_pa[k] + w * self.force_per_pa[k + 1]  # extrapolates the last segment
        f[s <= 0] = 0.0
        return E_pa * f

    def surface_displacement(self, squeeze_m: float) -> np.ndarray:
        """Displacement of the surface nodes at a squeeze (interpolated between load steps; 0 without contact)."""
        if squeeze_m <= 0:
            return np.zeros_like(self.surface_displacement_m[0])
        k = int(np.clip(np.searchsorted(self.squeeze_m, squeeze_m) - 1, 0, len(self.squeeze_m) - 2))
        w = (squeeze_m - self.squeeze_m[k]) / (self.squeeze_m[k + 1] - self.squeeze_m[k])
        return (1 - w) * self.surface_displacement_m[k] + w * self.surface_displacement_m[k + 1]

    def save(self, path: Path) -> None:
        """Write to ``path`` (.npz); callers make it atomic (:func:`ymlab.store.cached`)."""
        np.savez_compressed(path, **{k: v for k, v in asdict(self).items()})

    @classmethod
    def load(cls, path: Path) -> "GraspResponse":
        with np.load(path) as f:
            return cls(**{k: (f[k] if f[k].ndim else float(f[k])) for k in f.files})


def _response_key(obj: SimObject, grasp: Grasp, nu: float, config: SqueezeConfig) -> str:
    h = hashlib.sha256()
    for a in (obj.mesh.nodes, obj.mesh.tets, grasp.center_m, grasp.closing, grasp.approach):
        h.update(np.ascontiguousarray(a, float).tobytes())
    h.update(repr((nu, config.friction, config.squeeze_m * config.fem_range, config.fem_steps, config.gripper.pad)).encode())
    return h.hexdigest()[:24]


def grasp_response(obj: SimObject, grasp: Grasp, nu: float = 0.3, config: SqueezeConfig = SqueezeConfig(), cache_dir=RESPONSE_CACHE) -> GraspResponse:
    """Solve the FEM once at E = 1 Pa for this (object, grasp, ν) (cached under ``cache_dir`` unless None)."""
    return cached(cache_dir, _response_key(obj, grasp, nu, config), lambda: _solve_response(obj, grasp, nu, config),
                  GraspResponse.load, GraspResponse.save)


def _solve_response(obj: SimObject, grasp: Grasp, nu: float, config: SqueezeConfig) -> GraspResponse:
    t0 = time.perf_counter()
    try:
        r = fem_squeeze(
            obj.mesh, grasp.center_m, grasp.closing, grasp.approach, config.squeeze_m * config.fem_range, Material(1.0, nu),
            config.gripper.pad, friction=config.friction, n_steps=config.fem_steps,
        )
    except ContactConvergenceError as exc:
        exc.context = {"object": obj.name, "grasp": grasp.label, **exc.context}
        raise
    surf = obj.mesh.surface_nodes
    c = r.frame[0]
    h0, h1 = r.initial_pad_positions_m
    offsets = np.array([float(grasp.center_m @ c - h0), float(h1 - grasp.center_m @ c)])
    resp = GraspResponse(
        squeeze_m=np.concatenate([[0.0], r.initial_gap_m - r.gaps_m]),
        force_per_pa=np.vstack([[0.0, 0.0], r.normal_forces_n]),
        surface_nodes=surf,
        surface_displacement_m=np.stack([np.zeros((len(surf), 3))] + [s.displacement_m[surf] for s in r.steps]),
        contact_offsets_m=offsets,
        seconds=time.perf_counter() - t0,
        max_step_iterations=max(st.iterations for st in r.steps),
        friction_band=max(st.friction_band for st in r.steps),
    )
    return resp


def nu_grid(nu_range: tuple, points: int) -> np.ndarray:
    """Chebyshev–Lobatto points on [ν_low, ν_high]: the Poisson's ratios at which :class:`NuInterpolatedResponse`
    solves the FEM (clustered at the ends, where a polynomial interpolant's error would otherwise peak)."""
    lo, hi = nu_range
    check_nu_range(nu_range)
    if points < 2:
        raise ValueError("a ν grid needs at least 2 points")
    return lo + (hi - lo) * (1 - np.cos(np.linspace(0, np.pi, points))) / 2


class NuInterpolatedResponse:
    """A grasp's response at any ν in a range, from FEM solves at the points of :func:`nu_grid`.

    For fixed geometry the FEM's forces and displacements are smooth in ν away from ν = 1/2 (the stiffness is
    λ(ν)·K_λ + μ(ν)·K_μ with λ, μ rational in ν) except where the contact set changes, so a cubic spline through
    the grid points interpolates them; with eight points on [0.2, 0.45] it matches direct solves to 0.4 % in
    force and 0.12 mm in displacement (``benchmarks/nu_response.py``, 20 grasps), the error coming from contact
    nodes that switch between grid points. The squeeze
    grid is the same at every ν (the FEM steps the gap uniformly), so the interpolation is pointwise.
    """

    def __init__(self, responses: list[GraspResponse], nus):
        from scipy.interpolate import CubicSpline, interp1d

        self.nus = np.asarray(nus, float)
        if len(responses) != len(self.nus) or len(self.nus) < 2:
            raise ValueError("need one response per grid point, at least 2")
        first = responses[0]
        for r in responses[1:]:
            if not np.allclose(r.squeeze_m, first.squeeze_m, rtol=0, atol=1e-12) or not np.array_equal(r.surface_nodes, first.surface_nodes):
                raise ValueError("responses at different ν must share the squeeze steps and the surface nodes")
        forces = np.stack([r.force_per_pa for r in responses])
        disp = np.stack([r.surface_displacement_m for r in responses])
        if len(self.nus) > 2:
            spline = lambda y: CubicSpline(self.nus, y, axis=0, bc_type="natural")  # noqa: E731
        else:  # two points: linear
            spline = lambda y: interp1d(self.nus, y, axis=0)  # noqa: E731
        self._force, self._disp = spline(forces), spline(disp)
        self.first = first
        self.seconds = float(sum(r.seconds for r in responses))

    def at(self, nu: float) -> GraspResponse:
        """The interpolated response at ``nu`` (within the grid's range)."""
        if not self.nus[0] - 1e-12 <= nu <= self.nus[-1] + 1e-12:
            raise ValueError(f"ν = {nu} lies outside the interpolation range [{self.nus[0]}, {self.nus[-1]}]")
        f = self.first
        return GraspResponse(f.squeeze_m, np.asarray(self._force(nu)), f.surface_nodes, np.asarray(self._disp(nu)), f.contact_offsets_m, 0.0)


@limited_blas
def nu_response(obj: SimObject, grasp: Grasp, nu_range: tuple, points: int = 8, config: SqueezeConfig = SqueezeConfig(),
                cache_dir=RESPONSE_CACHE) -> NuInterpolatedResponse:
    """FEM solves at the :func:`nu_grid` points of ``nu_range`` for one grasp, as an interpolating response."""
    nus = nu_grid(nu_range, points)
    return NuInterpolatedResponse([grasp_response(obj, grasp, float(v), config, cache_dir) for v in nus], nus)


# --------------------------------------------------------------------------------------------- results
@dataclass
class SqueezeResult:
    """One sample: depth images (H, W) in m (0 where nothing is seen), traces at the physics rate, forces in N.

    ``force_n`` is the extracted force (mean of both pads' filtered normal forces over the averaging window);
    ``static_force_n`` the FEM's force at the final distance, for reference; distances are between the pad faces.
    """

    object_name: str
    E_pa: float
    nu: float
    depth_initial_m: np.ndarray | None
    depth_final_m: np.ndarray | None
    time_s: np.ndarray
    distance_trace_m: np.ndarray
    force_raw_n: np.ndarray
    force_filtered_n: np.ndarray
    force_n: float
    force_per_pad_n: np.ndarray  # each pad's extracted force (N); force_n is their mean
    static_force_n: float
    distance_initial_m: float
    distance_final_m: float
    squeeze_final_m: float
    drive_stiffness_n_m: float  # the drives' stiffness in this squeeze (episode_drive_stiffness)
    timing_s: dict = field(default_factory=dict)


# --------------------------------------------------------------------------------------------- SAPIEN
def _pose(position, rotation: np.ndarray):
    import sapien
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(rotation).as_quat()  # x, y, z, w
    return sapien.Pose(np.asarray(position, np.float32), [q[3], q[0], q[1], q[2]])


def contact_frame(grasp: Grasp) -> np.ndarray:
    """Rows (x, y, z) of the contact frame: z the outward normal at P1, x the approach made ⊥ z, y = z × x."""
    z = np.asarray(grasp.normal, float) / np.linalg.norm(grasp.normal)
    x = np.asarray(grasp.approach, float) - (grasp.approach @ z) * z
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z])


#: The seed stream of a squeeze's drive stiffness: the episode of sample seed s draws from [s, DRIVE_STREAM].
DRIVE_STREAM = 23


def episode_drive_stiffness(config: SqueezeConfig, seed: int) -> float:
    """The drives' stiffness (N/m) in the squeeze of seed ``seed``: k = k₀ (1 + σ z), z ~ N(0, 1) clipped to ±3,
    from its own seed stream (the force noise's draws are unchanged); k₀ when σ =
    ``config.drive_stiffness_rel_sigma`` is 0. Both fingers share it: a gripper's drives, calibrated together,
    are off by the same factor in one episode. With k unknown, the tip distance d ≈ target + 2F/k no longer
    encodes the force exactly."""
    sigma = config.drive_stiffness_rel_sigma
    if sigma == 0:
        return float(config.drive_stiffness_n_m)
    z = float(np.clip(np.random.default_rng([int(seed), DRIVE_STREAM]).standard_normal(), -3, 3))
    return float(config.drive_stiffness_n_m * (1 + sigma * z))


def camera_pose(grasp: Grasp, cam: CameraConfig):
    """(position (3,), rotation (3, 3)) of the camera; SAPIEN cameras look along +x with +z up."""
    fx, fy, fz = contact_frame(grasp)
    th, ph = np.radians(cam.theta_deg), np.radians(cam.phi_deg)
    pos = grasp.contact_m + cam.r_m * (np.sin(th) * np.cos(ph) * fx + np.sin(th) * np.sin(ph) * fy + np.cos(th) * fz)
    forward = grasp.contact_m - pos
    forward /= np.linalg.norm(forward)
    left = np.cross(fx, forward)
    left /= np.linalg.norm(left)
    up = np.cross(forward, left)
    return pos, np.stack([forward, left, up], axis=1)


@dataclass(frozen=True)
class DrivePlan:
    """The fingers' drive targets at every physics step (joint positions, m from the grasp centre) and the step
    at which the initial distance and depth image are taken (the last settle step)."""

    targets_m: np.ndarray  # (n_steps, 2)
    open_m: np.ndarray  # (2,) where the fingers start
    initial_index: int


def drive_plan(contact_offsets_m, config: SqueezeConfig) -> DrivePlan:
    """The four phases of a squeeze as drive targets, from each pad's first-contact offset q_c (m):

    close from q_open = min(q_c + approach gap + pre-grasp gap, half the opening) to q_c + approach gap, settle
    there, squeeze to q_c − squeeze/2 at the squeeze speed, hold. Raises ValueError for a grasp wider than the
    gripper opens, or a squeeze that would close a finger past the grasp centre."""
    q_contact = np.asarray(contact_offsets_m, float)
    half_open = config.gripper.max_opening_m / 2
    if (q_contact + config.approach_gap_m > half_open).any():
        raise ValueError("the grasp is wider than the gripper can open")
    if (q_contact - config.squeeze_m / 2 <= 0).any():
        raise ValueError(f"a squeeze of {config.squeeze_m} m would close a finger past the grasp centre")
    q_open = np.minimum(q_contact + config.approach_gap_m + config.pregrasp_gap_m, half_open)
    q_initial = q_contact + config.approach_gap_m
    q_final = q_contact - config.squeeze_m / 2
    n_close, n_settle, n_squeeze, n_hold = config.phase_steps()
    targets = np.concatenate([
        q_open + np.linspace(0, 1, n_close)[:, None] * (q_initial - q_open),
        np.repeat(q_initial[None], n_settle, 0),
        q_initial + np.linspace(0, 1, n_squeeze)[:, None] * (q_final - q_initial),
        np.repeat(q_final[None], n_hold, 0),
    ])
    return DrivePlan(targets, q_open, n_close + n_settle - 1)


class SqueezeSimulator:
    """A SAPIEN scene with the gripper (and, when ``render``, a depth camera), reused across samples."""

    def __init__(self, config: SqueezeConfig = SqueezeConfig(), render: bool = True):
        if render:
            from .vulkan import configure

            configure()
        import sapien

        self.sapien = sapien
        self.config = config
        self.render = render
        sapien.physx.set_scene_config(gravity=np.zeros(3, np.float32))  # thesis Table 4.1: gravity 0
        if render:
            sapien.render.set_camera_shader_dir("minimal")
            self.scene = sapien.Scene()
            self.scene.set_ambient_light([0.6, 0.6, 0.6])
        else:
            self.scene = sapien.Scene([sapien.physx.PhysxCpuSystem()])
        self.scene.set_timestep(config.timestep_s)
        self._build_gripper()
        self.camera = None
        self._object_entity = None
        if render:
            c = config.camera
            self.camera = self.scene.add_camera("depth", c.width_px, c.height_px, np.radians(c.fovy_deg), c.near_m, c.far_m)

    def _build_gripper(self):
        sapien, cfg = self.sapien, self.config
        g = cfg.gripper
        ab = self.scene.create_articulation_builder()
        base = ab.create_link_builder()
        base.set_name("base")
        centre, half = g.body_box()
        if self.render:  # a PhysX-only scene has no renderer: no visuals
            base.add_box_visual(sapien.Pose(centre), half, material=[0.3, 0.3, 0.3, 1])
        base.set_mass_and_inertia(1.0, sapien.Pose(), [1e-3, 1e-3, 1e-3])
        self.links = []
        for k, yaw in ((0, np.pi), (1, 0.0)):
            link = ab.create_link_builder(base)
            link.set_name(f"finger{k}")
            for name, c, h in g.finger_boxes() if self.render else []:
                link.add_box_visual(sapien.Pose(c), h, material=[0.8, 0.8, 0.85, 1] if name == "pad" else [0.5, 0.5, 0.55, 1])
            m = cfg.finger_mass_kg
            link.set_mass_and_inertia(m, sapien.Pose(), [m * 1e-4] * 3)
            link.set_joint_name(f"finger{k}_joint")
            rot = sapien.Pose(q=[np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)])
            link.set_joint_properties("prismatic", [[0.0, g.max_opening_m / 2]], rot, sapien.Pose())
            self.links.append(link)
        self.gripper = ab.build(fix_root_link=True)
        self.gripper.set_name("gripper")
        self.joints = [j for j in self.gripper.get_active_joints()]
        self._set_drive_stiffness(cfg.drive_stiffness_n_m)
        self.finger_links = [lk for lk in self.gripper.get_links() if lk.name.startswith("finger")]

    def _set_drive_stiffness(self, stiffness_n_m: float) -> None:
        for j in self.joints:
            j.set_drive_properties(float(stiffness_n_m), self.config.drive_damping_n_s_m, force_limit=1e4, mode="force")
        self.drive_stiffness_n_m = float(stiffness_n_m)

    def _show_object(self, obj: SimObject, displacement: np.ndarray | None):
        """Replace the object's render body by its surface displaced by ``displacement`` (surface nodes)."""
        sapien = self.sapien
        import trimesh

        if self._object_entity is not None:
            self.scene.remove_entity(self._object_entity)
        faces = obj.mesh.surface_faces
        nodes = np.unique(faces)
        remap = np.full(obj.mesh.n_nodes, -1)
        remap[nodes] = np.arange(len(nodes))
        v = obj.mesh.nodes[nodes] + (0 if displacement is None else displacement)
        tri = remap[faces]
        normals = trimesh.Trimesh(v, tri, process=False).vertex_normals
        mat = sapien.render.RenderMaterial(base_color=[0.9, 0.8, 0.2, 1.0])
        shape = sapien.render.RenderShapeTriangleMesh(
            v.astype(np.float32), tri.astype(np.uint32), normals.astype(np.float32), np.zeros((len(v), 2), np.float32), mat
        )
        body = sapien.render.RenderBodyComponent()
        body.attach(shape)
        entity = sapien.Entity()
        entity.add_component(body)
        entity.set_name(obj.name)
        self.scene.add_entity(entity)
        self._object_entity = entity

    def depth(self) -> np.ndarray:
        """The camera's depth image (m, float32): distance along the optical axis, 0 where nothing is seen."""
        c = self.config.camera
        self.scene.update_render()
        self.camera.take_picture()
        d = self.camera.get_picture("GbufferDepth")
        d = d[..., 0] if d.ndim == 3 else d
        z = c.near_m * c.far_m / (c.far_m - d * (c.far_m - c.near_m))
        return np.where(d >= 1.0, 0.0, z).astype(np.float32)

    def color(self) -> np.ndarray:
        """The camera's colour picture (H, W, 3) in [0, 1]."""
        self.scene.update_render()
        self.camera.take_picture()
        return np.clip(self.camera.get_picture("Color")[..., :3], 0, 1)

    def show(self, obj: SimObject, grasp: Grasp, response: GraspResponse, squeeze_m: float, pad_distance_m: float | None = None):
        """Pose gripper and object for a picture: the object deformed by ``squeeze_m``, the pads at their contacts."""
        frame = grasp_frame(grasp.closing, grasp.approach)
        c, a = frame[0], frame[1]
        self.gripper.set_root_pose(_pose(grasp.center_m, base_rotation(c, a)))
        q = response.contact_offsets_m - squeeze_m / 2 if pad_distance_m is None else np.full(2, pad_distance_m / 2)
        self.gripper.set_qpos(q.astype(np.float32))
        self._show_object(obj, response.surface_displacement(squeeze_m))

    def look(self, position, rotation):
        self.camera.entity.set_pose(_pose(position, rotation))

    def run(self, obj: SimObject, grasp: Grasp, E_pa: float, nu: float = 0.3, response: GraspResponse | None = None, seed: int = 0) -> SqueezeResult:
        """Squeeze ``obj`` at ``grasp`` with Young's modulus ``E_pa`` (Pa) and Poisson's ratio ``nu``."""
        cfg = self.config
        if not (np.isfinite(E_pa) and E_pa > 0):
            raise ValueError(f"Young's modulus must be positive and finite, got {E_pa} Pa")
        check_nu(nu)
        t_start = time.perf_counter()
        resp = response or grasp_response(obj, grasp, nu, cfg)
        t_fem = time.perf_counter() - t_start
        plan = drive_plan(resp.contact_offsets_m, cfg)
        k_drive = episode_drive_stiffness(cfg, seed)
        if k_drive != self.drive_stiffness_n_m:
            self._set_drive_stiffness(k_drive)
        rng = np.random.default_rng(seed)
        frame = grasp_frame(grasp.closing, grasp.approach)
        c, a = frame[0], frame[1]
        self.gripper.set_root_pose(_pose(grasp.center_m, base_rotation(c, a)))
        self.gripper.set_qpos(plan.open_m.astype(np.float32))
        self.gripper.set_qvel(np.zeros(2, np.float32))
        dt = cfg.timestep_s
        targets, initial_index = plan.targets_m, plan.initial_index
        n = len(targets)
        width = resp.contact_offsets_m.sum()
        forces = np.zeros((n, 2))
        dist = np.zeros(n)
        outward = [-c, c]
        links = self.finger_links
        depth_initial = None
        t_render = 0.0
        t0 = time.perf_counter()
        for i in range(n):
            q = self.gripper.get_qpos()
            dist[i] = q[0] + q[1]
            f = resp.force_n(E_pa, width - dist[i])[0]
            forces[i] = f
            for k in (0, 1):
                links[k].add_force_torque((f[k] * outward[k]).astype(np.float32), np.zeros(3, np.float32))
                self.joints[k].set_drive_target(float(targets[i, k]))
            self.scene.step()
            if i == initial_index and self.render:
                tr = time.perf_counter()
                self._show_object(obj, resp.surface_displacement(width - dist[i]))
                self.look(*camera_pose(grasp, cfg.camera))
                depth_initial = self.depth()
                t_render += time.perf_counter() - tr
        t_physics = time.perf_counter() - t0 - t_render
        raw = add_sensor_noise(forces, cfg.force_noise_n, rng)
        rate = 1.0 / dt
        ext = extract_force(raw, rate, cfg.force_filter)
        window = cfg.force_filter.window_samples(rate)
        d_final = float(dist[-window:].mean())
        s_final = float(width - d_final)
        depth_final = None
        if self.render:
            tr = time.perf_counter()
            self._show_object(obj, resp.surface_displacement(width - dist[-1]))
            self.look(*camera_pose(grasp, cfg.camera))
            depth_final = self.depth()
            t_render += time.perf_counter() - tr
        return SqueezeResult(
            object_name=obj.name,
            E_pa=float(E_pa),
            nu=float(nu),
            depth_initial_m=depth_initial,
            depth_final_m=depth_final,
            time_s=np.arange(n) * dt,
            distance_trace_m=dist,
            force_raw_n=raw,
            force_filtered_n=ext.filtered_n,
            force_n=ext.force_n,
            force_per_pad_n=ext.per_pad_n,
            static_force_n=float(resp.force_n(E_pa, s_final)[0].mean()),
            distance_initial_m=float(dist[initial_index]),
            distance_final_m=d_final,
            squeeze_final_m=s_final,
            drive_stiffness_n_m=k_drive,
            timing_s={"fem": t_fem, "physics": t_physics, "render": t_render, "total": time.perf_counter() - t_start},
        )


_SIMULATORS: dict = {}


def simulate_sample(obj, grasp: Grasp, E_pa: float, nu: float = 0.3, config: SqueezeConfig = SqueezeConfig(), render: bool = True, seed: int = 0) -> SqueezeResult:
    """One sample: squeeze ``obj`` (a name or :class:`SimObject`) at ``grasp`` with E (Pa) and ν.

    Checks the inputs before simulating; the FEM response of the grasp is computed once and cached.
    """
    if isinstance(obj, str):
        obj = SimObject.from_name(obj)
    key = (config, render)
    if key not in _SIMULATORS:
        _SIMULATORS[key] = SqueezeSimulator(config, render)
    return _SIMULATORS[key].run(obj, grasp, E_pa, nu, seed=seed)
