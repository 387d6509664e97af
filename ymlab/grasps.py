"""Antipodal grasp sampling (thesis §4.1.1, Fig. 4.3) and grasp files in HDF5.

A grasp has two contacts P1, P2 on the surface, the closing vector c = (P2 − P1)/|P2 − P1| and an approach
vector a ⊥ c. It is *antipodal* within friction coefficient μ when c lies in the friction cone of the inward
normal at P1 and of the outward normal at P2: the angle between them is at most atan μ.

Sampling (Fig. 4.3): P1 is drawn on the surface with probability proportional to area; the closing vector is
drawn uniformly (in solid angle) inside P1's friction cone; a ray from P1 along c gives P2. For a non-convex
object (the banana) the ray may leave and re-enter the surface; P2 is then the **farthest** crossing, where the
outer finger, coming from outside along −c, touches first, and the grasp is rejected because its chord leaves
the object (the pads would squeeze two separate parts, and the centre would lie outside). Likewise P1 must be
where the inner finger touches first: nothing of the object may lie beyond P1 along −c. The grasp is kept when
c also lies in P2's cone and |P1P2| fits the gripper's opening. Then up to ``n2_max`` approach vectors are drawn
uniformly in the plane ⊥ c until the gripper's boxes (:class:`ymlab.gripper.GripperGeometry`) are free of the
object; failing that, a new closing vector for the same P1 (at most ``n1_max``), then a new P1.

Orientation convention: the unit quaternion [w, x, y, z] rotates the gripper's body axes into the object frame
with body x = closing c, body z = approach a and body y = a × c.
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from .gripper import GripperGeometry, base_rotation
from .meshes import surface_hash
from .objects import make_object
from .files import atomic_path
from .threads import limited_blas

FORMAT = "ymlab-grasps-1"


@dataclass(frozen=True)
class GraspSamplerConfig:
    """Parameters of the antipodal sampler. ``mu`` is the sampler's friction coefficient (thesis: 0.01)."""

    n_grasps: int = 50
    mu: float = 0.01
    n1_max: int = 10  # closing vectors tried per P1
    n2_max: int = 10  # approach vectors tried per closing vector
    max_p1: int = 5000  # P1 draws before giving up
    contact_clearance_m: float = 5e-4  # how far the surface may reach into a pad at its contact face
    point_spacing_m: float = 1e-3  # spacing of the surface points used for collision checks
    max_width_m: float | None = None  # widest grasp accepted (None: the gripper's maximum opening)
    seed: int = 0

    def __post_init__(self):
        if self.n_grasps < 1 or self.n1_max < 1 or self.n2_max < 1 or self.max_p1 < 1:
            raise ValueError("grasp counts and attempt limits must be positive")
        if not 0 <= self.mu < 1:
            raise ValueError(f"sampler friction coefficient must be in [0, 1), got {self.mu}")


@dataclass(frozen=True)
class Grasp:
    """One grasp on an object (m, object frame): its centre, the closing vector c (P1 → P2, the direction pad 0
    moves) and the approach a; the first contact P1 and its outward normal where known (the camera looks at
    them); its ``index`` in the set it came from, if any. ``GraspSet[i]`` gives grasp i."""

    center_m: np.ndarray
    closing: np.ndarray
    approach: np.ndarray
    contact_m: np.ndarray | None = None
    normal: np.ndarray | None = None
    index: int | None = None

    def squeeze_args(self) -> dict:
        """Keyword arguments ``center_m``, ``closing``, ``approach`` of :func:`ymlab.fem.squeeze`."""
        return {"center_m": self.center_m, "closing": self.closing, "approach": self.approach}

    @property
    def label(self) -> str:
        """How messages name the grasp: its index in its set, or its centre (m)."""
        if self.index is not None:
            return str(self.index)
        return "at centre " + np.array2string(np.asarray(self.center_m), precision=5, separator=",")


def grasp_image(grasp: Grasp, rotation, surface: trimesh.Trimesh | None = None, tol_m: float = 1e-6) -> Grasp:
    """The grasp carried by x → R x, an orthogonal map of the object's frame (``rotation`` R, 3 × 3). Where R maps
    the surface onto itself (checked with ``surface``: every vertex's image within ``tol_m`` of it, in m), the image
    squeezes the same elastic problem, so g = F/E is the same in exact arithmetic while a mesh made for it is another
    realisation: the difference is the mesh's own noise. The contact and normal are carried too."""
    R = np.asarray(rotation, float)
    if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-9):
        raise ValueError(f"grasp_image needs an orthogonal 3 × 3 matrix, got {np.array2string(R, precision=3)}")
    if surface is not None:
        _, dist, _ = trimesh.proximity.closest_point(surface, np.asarray(surface.vertices) @ R.T)
        if float(dist.max()) > tol_m:
            raise ValueError(f"the map does not carry the surface onto itself: a vertex lands {dist.max():.3g} m off it (tolerance {tol_m:g} m)")
    move = lambda v: None if v is None else R @ np.asarray(v, float)
    return Grasp(move(grasp.center_m), move(grasp.closing), move(grasp.approach), move(grasp.contact_m), move(grasp.normal), grasp.index)


def box_half_turn(axis) -> np.ndarray:
    """R = 2 e eᵀ − I: the half turn about the coordinate axis ``axis`` (0, 1, 2; or the one nearest a vector), a
    symmetry of any box or ellipsoid centred at the origin with its axes along the coordinates (the rectangle)."""
    k = int(np.argmax(np.abs(axis))) if np.ndim(axis) else int(axis)
    if not 0 <= k <= 2:
        raise ValueError(f"axis must be 0, 1, 2 or a 3-vector, got {axis!r}")
    e = np.eye(3)[k]
    return 2 * np.outer(e, e) - np.eye(3)


@dataclass
class GraspSet:
    """Grasps on one object (all in m, object frame). Arrays have one row per grasp."""

    object_name: str
    center_m: np.ndarray
    quaternion_wxyz: np.ndarray
    p1_m: np.ndarray
    p2_m: np.ndarray
    normal1: np.ndarray  # outward surface normal at P1
    normal2: np.ndarray  # outward surface normal at P2
    width_m: np.ndarray
    config: GraspSamplerConfig = field(default_factory=GraspSamplerConfig)
    gripper: GripperGeometry = field(default_factory=GripperGeometry)
    stats: dict = field(default_factory=dict)
    surface_hash: str = ""  # meshes.surface_hash of the surface the grasps were sampled on ("" if unknown)

    def check_surface(self, surface: trimesh.Trimesh, what: str = "the mesh") -> None:
        """Raise ValueError unless these grasps were sampled on ``surface`` (when the set records its surface)."""
        if self.surface_hash and surface_hash(surface) != self.surface_hash:
            raise ValueError(f"these grasps of {self.object_name!r} were sampled on another surface than {what}; "
                             "sample grasps on this mesh (python -m ymlab grasps)")

    def __len__(self):
        return len(self.center_m)

    def __getitem__(self, i: int) -> Grasp:
        """Grasp ``i`` (negative indices count from the end)."""
        n = len(self)
        if not -n <= int(i) < n:
            raise IndexError(f"grasp index {i} out of range: the {self.object_name} set holds {n} grasps")
        i = int(i) % n
        c, a = quaternion_to_axes(self.quaternion_wxyz[i : i + 1])
        return Grasp(self.center_m[i], c[0], a[0], self.p1_m[i], self.normal1[i], i)


def axes_to_quaternion(closing: np.ndarray, approach: np.ndarray) -> np.ndarray:
    """[w, x, y, z] of the rotation whose body axes are x = closing, z = approach, y = approach × closing."""
    c = np.atleast_2d(closing)
    a = np.atleast_2d(approach)
    R = base_rotation(c, a)  # columns are the body axes
    q = Rotation.from_matrix(R).as_quat()  # x, y, z, w
    q = np.concatenate([q[:, 3:], q[:, :3]], axis=1)
    return np.where(q[:, :1] < 0, -q, q)  # w >= 0


def quaternion_to_axes(q_wxyz: np.ndarray):
    """(closing, approach) unit vectors (n, 3) from quaternions [w, x, y, z] (n, 4)."""
    q = np.atleast_2d(q_wxyz)
    R = Rotation.from_quat(np.concatenate([q[:, 1:], q[:, :1]], axis=1)).as_matrix()
    return R[:, :, 0], R[:, :, 2]


def in_friction_cone(direction, axis, mu: float) -> np.ndarray:
    """Whether ``direction`` lies within the cone of half-angle atan(μ) around ``axis`` (any dimension, rows)."""
    d = np.atleast_2d(direction).astype(float)
    n = np.atleast_2d(axis).astype(float)
    cos = (d * n).sum(-1) / (np.linalg.norm(d, axis=-1) * np.linalg.norm(n, axis=-1))
    return cos >= np.cos(np.arctan(mu)) - 1e-12


def sample_in_cone(axis: np.ndarray, mu: float, rng: np.random.Generator) -> np.ndarray:
    """A unit vector uniform in solid angle inside the cone of half-angle atan(μ) around unit ``axis``."""
    cos_max = np.cos(np.arctan(mu))
    cos_t = 1 - rng.random() * (1 - cos_max)
    sin_t = np.sqrt(max(0.0, 1 - cos_t * cos_t))
    phi = 2 * np.pi * rng.random()
    e1, e2 = _perpendicular_basis(axis)
    return cos_t * axis + sin_t * (np.cos(phi) * e1 + np.sin(phi) * e2)


def _perpendicular_basis(v: np.ndarray):
    helper = np.array([1.0, 0, 0]) if abs(v[0]) < 0.9 else np.array([0, 1.0, 0])
    e1 = np.cross(v, helper)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(v, e1)


class AntipodalSampler:
    """The sampler of Fig. 4.3 on one closed surface (m)."""

    def __init__(self, surface: trimesh.Trimesh, gripper: GripperGeometry = GripperGeometry(), config: GraspSamplerConfig = GraspSamplerConfig(),
                 tet_mesh=None):
        if not surface.is_watertight:
            raise ValueError("grasp sampling needs a closed (watertight) surface")
        self.mesh = surface
        self.gripper = gripper
        self.config = config
        self.vertex_faces = np.asarray(surface.vertex_faces)
        self.ray = surface.ray  # Embree (embreex) where installed, else trimesh's own ray-triangle code
        rng = np.random.default_rng(12345)  # a fixed cloud: collision checks do not depend on the grasp seed
        n_pts = int(min(60000, max(2000, surface.area / config.point_spacing_m**2)))
        pts, _ = trimesh.sample.sample_surface(surface, n_pts, seed=rng)
        self.points = np.vstack([surface.vertices, pts])
        self.scale = float(np.linalg.norm(surface.extents))
        self.stats = {"p1": 0, "closing": 0, "not_antipodal": 0, "chord_leaves": 0, "width": 0, "approach": 0, "collision": 0}
        self.tet_mesh = tet_mesh  # if given, a grasp must also leave mesh nodes under both pads (node-based contact)
        if tet_mesh is not None:
            self.stats["pads_touch_no_node"] = 0

    def pads_touch_mesh(self, center, closing, approach) -> bool:
        """Whether the FEM mesh has a surface node within each pad's footprint for this grasp (else the FEM's
        node-based contact has nothing to push: fTetWild leaves large triangles on flat faces)."""
        from .fem import pad_footprint_nodes
        from .gripper import grasp_frame

        pad_of = pad_footprint_nodes(self.tet_mesh, center, grasp_frame(closing, approach), self.gripper.pad)
        return bool((pad_of == 0).any() and (pad_of == 1).any())

    def opposing_contact(self, p1: np.ndarray, c: np.ndarray):
        """(P2, face index, number of crossings beyond P1) for the ray from P1 along c; P2 is the farthest crossing."""
        eps = 1e-6 * self.scale
        loc, _, tri = self.ray.intersects_location([p1 + eps * c], [c], multiple_hits=True)
        if len(loc) == 0:
            return None, -1, 0
        t = (loc - p1) @ c
        keep = t > 2 * eps
        if not keep.any():
            return None, -1, 0
        loc, tri, t = loc[keep], tri[keep], t[keep]
        order = np.argsort(t)
        # merge duplicate hits on shared edges
        distinct = np.concatenate([[True], np.diff(t[order]) > 10 * eps])
        # Embree works in single precision and may report a far hit on a neighbouring triangle: intersect the
        # candidate triangles' planes in double precision and keep the one the point lies inside
        near = np.unique(tri[t >= t.max() - 10 * eps])
        around = self.vertex_faces[self.mesh.faces[near].ravel()].ravel()
        cand = np.unique(np.concatenate([near, around[around >= 0]]))
        tris = self.mesh.triangles[cand]
        n = self.mesh.face_normals[cand]
        t_hit = ((tris[:, 0] - p1) * n).sum(1) / (n @ c)
        pts = p1 + t_hit[:, None] * c
        bary = trimesh.triangles.points_to_barycentric(tris, pts)
        ahead = t_hit > 0
        k = int(np.argmax(np.where(ahead, bary.min(axis=1), -np.inf)))
        return pts[k], int(cand[k]), int(distinct.sum())

    def behind_p1(self, p1: np.ndarray, c: np.ndarray) -> bool:
        """Whether some of the object lies beyond P1 along −c (the inner finger would touch it first)."""
        eps = 1e-6 * self.scale
        loc, _, _ = self.ray.intersects_location([p1 - eps * c], [-c], multiple_hits=True)
        return bool(len(loc) and ((p1 - loc) @ c > 10 * eps).any())

    def collides(self, center: np.ndarray, c: np.ndarray, a: np.ndarray, width: float) -> bool:
        """Whether the gripper's boxes at this pose overlap the object."""
        b = np.cross(c, a)
        local = (self.points - center) @ np.stack([c, a, b]).T
        for _, bc, half in self.gripper.boxes(width, self.config.contact_clearance_m):
            if (np.abs(local - bc) <= half).all(axis=1).any():
                return True
        centres = np.array([center + bc @ np.stack([c, a, b]) for _, bc, _ in self.gripper.boxes(width)])
        return bool(self.mesh.contains(centres).any())

    def sample(self, object_name: str = "object") -> GraspSet:
        cfg = self.config
        rng = np.random.default_rng(cfg.seed)
        mesh = self.mesh
        face_p = mesh.area_faces / mesh.area_faces.sum()
        normals = mesh.face_normals
        rows = []
        while len(rows) < cfg.n_grasps:
            if self.stats["p1"] >= cfg.max_p1:
                raise RuntimeError(
                    f"{object_name}: found only {len(rows)} of {cfg.n_grasps} antipodal, collision-free grasps after "
                    f"{cfg.max_p1} contact points (opening {self.gripper.max_opening_m} m"
                    + (f", widest grasp {cfg.max_width_m} m" if cfg.max_width_m is not None else "") + f"); tries: {self.stats}"
                )
            self.stats["p1"] += 1
            f = rng.choice(len(face_p), p=face_p)
            r1, r2 = rng.random(2)
            if r1 + r2 > 1:
                r1, r2 = 1 - r1, 1 - r2
            tri = mesh.triangles[f]
            p1 = tri[0] + r1 * (tri[1] - tri[0]) + r2 * (tri[2] - tri[0])
            n1 = normals[f]
            found = self._grasp_at(p1, n1, rng)
            if found is not None:
                rows.append(found)
        arr = {k: np.array([r[k] for r in rows]) for k in rows[0]}
        return GraspSet(
            object_name=object_name,
            center_m=arr["center"],
            quaternion_wxyz=axes_to_quaternion(arr["closing"], arr["approach"]),
            p1_m=arr["p1"],
            p2_m=arr["p2"],
            normal1=arr["n1"],
            normal2=arr["n2"],
            width_m=arr["width"],
            config=cfg,
            gripper=self.gripper,
            stats=dict(self.stats),
            surface_hash=surface_hash(self.mesh),
        )

    def _grasp_at(self, p1, n1, rng):
        cfg, g = self.config, self.gripper
        for _ in range(cfg.n1_max):
            self.stats["closing"] += 1
            c = sample_in_cone(-n1, cfg.mu, rng)
            p2, f2, crossings = self.opposing_contact(p1, c)
            if p2 is None:
                self.stats["not_antipodal"] += 1
                continue
            n2 = self.mesh.face_normals[f2]
            if not in_friction_cone(c, n2, cfg.mu)[0]:
                self.stats["not_antipodal"] += 1
                continue
            if crossings != 1 or self.behind_p1(p1, c):
                self.stats["chord_leaves"] += 1
                continue
            width = float(np.linalg.norm(p2 - p1))
            if not g.min_opening_m <= width <= (g.max_opening_m if cfg.max_width_m is None else min(cfg.max_width_m, g.max_opening_m)):
                self.stats["width"] += 1
                continue
            center = 0.5 * (p1 + p2)
            e1, e2 = _perpendicular_basis(c)
            for _ in range(cfg.n2_max):
                self.stats["approach"] += 1
                beta = 2 * np.pi * rng.random()
                a = np.cos(beta) * e1 + np.sin(beta) * e2
                if self.collides(center, c, a, width):
                    self.stats["collision"] += 1
                    continue
                if self.tet_mesh is not None and not self.pads_touch_mesh(center, c, a):
                    self.stats["pads_touch_no_node"] += 1
                    continue
                return {"center": center, "closing": c, "approach": a, "p1": p1, "p2": p2, "n1": n1, "n2": n2, "width": width}
        return None


@limited_blas
def minimum_width_m(surface: trimesh.Trimesh, n_directions: int = 4000) -> float:
    """A lower bound (m) on the object's smallest width, the narrowest gap between two parallel planes that hold it.

    The width w(n) = max x·n − min x·n over the convex hull's vertices is evaluated along the hull's facet normals and
    ``n_directions`` Fibonacci directions on the sphere; w is Lipschitz in n with constant D (the hull's diameter, at
    most the bounding-box diagonal), so with θ the largest angle from any direction to the nearest sampled one,
    min w ≥ min over the samples − D·θ. θ is taken as √(4π/N), the spacing of N Fibonacci points (their covering
    radius measured over 10⁵ random directions at N = 4000: 0.76 of it), so the bound errs on the narrow side."""
    hull = surface.convex_hull
    pts = np.asarray(hull.vertices, float)
    k = np.arange(n_directions) + 0.5
    z = 1 - 2 * k / n_directions
    phi = np.pi * (1 + 5 ** 0.5) * k
    r = np.sqrt(1 - z * z)
    dirs = np.concatenate([np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1), np.asarray(hull.face_normals, float)])
    proj = pts @ dirs.T
    widths = proj.max(axis=0) - proj.min(axis=0)
    diameter = float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)))
    theta = np.sqrt(4 * np.pi / n_directions)
    return max(0.0, float(widths.min()) - diameter * theta)


def check_fits_gripper(surface: trimesh.Trimesh, max_width_m: float, name: str = "object") -> None:
    """ValueError, at once, where the object is wider in every direction than the widest grasp ``max_width_m`` (m):
    no grasp can hold it, and sampling would only find that out after every try."""
    w = minimum_width_m(surface)
    if w > max_width_m:
        raise ValueError(f"{name}: at least {w * 1e3:.1f} mm wide in every direction, but the gripper takes objects up to "
                         f"{max_width_m * 1e3:.1f} mm wide: no grasp can hold it (is --scale right?)")


def sample_grasps(
    surface: trimesh.Trimesh,
    object_name: str = "object",
    config: GraspSamplerConfig = GraspSamplerConfig(),
    gripper: GripperGeometry = GripperGeometry(),
    tet_mesh=None,
) -> GraspSet:
    """Sample ``config.n_grasps`` antipodal, collision-free grasps on a closed surface (see module docstring).

    Given the FEM's ``tet_mesh`` of the surface, a grasp must also leave a mesh node under each pad. An object too
    wide for the gripper in every direction is refused at once (:func:`check_fits_gripper`)."""
    check_fits_gripper(surface, gripper.max_opening_m if config.max_width_m is None else min(config.max_width_m, gripper.max_opening_m),
                       object_name)
    return AntipodalSampler(surface, gripper, config, tet_mesh).sample(object_name)


# --------------------------------------------------------------------------------------------- HDF5 files
_ARRAYS = {"center_m": 3, "quaternion_wxyz": 4, "p1_m": 3, "p2_m": 3, "normal1": 3, "normal2": 3, "width_m": None}


def save_grasps(grasps: GraspSet, path: str | Path) -> Path:
    """Write a grasp set to HDF5 (atomically: a temporary file, then a rename)."""
    import h5py

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as f:
        f.attrs["format"] = FORMAT
        f.attrs["object"] = grasps.object_name
        f.attrs["quaternion_convention"] = "[w, x, y, z]; body x = closing (P1 -> P2), body z = approach, body y = z cross x"
        f.attrs["units"] = "m"
        f.attrs["sampler"] = json.dumps(asdict(grasps.config))
        f.attrs["gripper"] = json.dumps(asdict(grasps.gripper))
        f.attrs["stats"] = json.dumps(grasps.stats)
        f.attrs["surface_hash"] = grasps.surface_hash
        for k in _ARRAYS:
            f.create_dataset(k, data=np.asarray(getattr(grasps, k), float))
    return path


def load_grasps(path: str | Path) -> GraspSet:
    """Read a grasp file written by :func:`save_grasps`; a clear error names a missing, truncated or foreign file."""
    import h5py

    from .gripper import PadGeometry

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such grasp file")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise ValueError(f"{path}: not a readable HDF5 file (truncated or not HDF5): {exc}") from exc
    with f:
        if f.attrs.get("format") != FORMAT:
            raise ValueError(f"{path}: not a ymlab grasp file (format attribute {f.attrs.get('format')!r}, expected {FORMAT!r})")
        try:
            data = {k: np.asarray(f[k][()], float) for k in _ARRAYS}
            sampler = json.loads(f.attrs["sampler"])
            gripper = json.loads(f.attrs["gripper"])
            stats = json.loads(f.attrs.get("stats", "{}"))
            name = str(f.attrs["object"])
            surface = str(f.attrs.get("surface_hash", ""))
        except (KeyError, OSError, ValueError) as exc:
            raise ValueError(f"{path}: grasp file is incomplete or damaged ({exc})") from exc
    n = len(data["center_m"])
    for k, cols in _ARRAYS.items():
        shape = (n,) if cols is None else (n, cols)
        if data[k].shape != shape:
            raise ValueError(f"{path}: dataset {k!r} has shape {data[k].shape}, expected {shape}")
    gripper["pad"] = PadGeometry(**gripper["pad"])
    return GraspSet(name, config=GraspSamplerConfig(**sampler), gripper=GripperGeometry(**gripper), stats=stats, surface_hash=surface, **data)


def antipodal_2d(polygon, mu: float, n_samples: int, seed: int = 0):
    """The sampler's first two steps on a 2-D polygon (thesis Fig. 4.1a), for illustration.

    ``polygon`` (k, 2) lists the vertices counter-clockwise. Returns P1 (n, 2), P2 (n, 2) and whether each
    closing vector lies in the friction cones at both contacts.
    """
    poly = np.asarray(polygon, float)
    rng = np.random.default_rng(seed)
    a, b = poly, np.roll(poly, -1, axis=0)
    edge = b - a
    length = np.linalg.norm(edge, axis=1)
    outward = np.stack([edge[:, 1], -edge[:, 0]], 1) / length[:, None]
    p1s, p2s, ok = [], [], []
    for _ in range(n_samples):
        e = rng.choice(len(poly), p=length / length.sum())
        p1 = a[e] + rng.random() * edge[e]
        theta = np.arctan(mu) * (2 * rng.random() - 1)
        n_in = -outward[e]
        c = np.array([np.cos(theta) * n_in[0] - np.sin(theta) * n_in[1], np.sin(theta) * n_in[0] + np.cos(theta) * n_in[1]])
        # ray p1 + t c against every edge a + s (b - a)
        M = np.stack([np.repeat(c[None], len(poly), 0), -edge], axis=2)
        rhs = a - p1
        det = np.linalg.det(M)
        good = np.abs(det) > 1e-12
        ts = np.full(len(poly), -np.inf)
        sol = np.linalg.solve(M[good], rhs[good][..., None])[..., 0]
        inside = (sol[:, 1] >= 0) & (sol[:, 1] <= 1) & (sol[:, 0] > 1e-9)
        ts[np.flatnonzero(good)[inside]] = sol[inside, 0]
        k = int(np.argmax(ts))
        p2 = p1 + ts[k] * c
        p1s.append(p1)
        p2s.append(p2)
        ok.append(bool(in_friction_cone(c, outward[k], mu)[0]))
    return np.array(p1s), np.array(p2s), np.array(ok)


def canonical_grasp(name: str, mesh: trimesh.Trimesh | None = None):
    """A reference :class:`ymlab.grasps.Grasp` (centre m, closing, approach) across the object's middle (the
    first chapters' example).

    The gripper comes from above (approach −z) and closes along y: across the banana's 3.5 cm thickness, the
    lemon's and orange's 5 and 7 cm, and the rectangle's 5 cm side.
    """
    mesh = make_object(name) if mesh is None else mesh
    v = mesh.vertices
    middle = v[np.abs(v[:, 0] - np.median(v[:, 0])) < 0.005] if name == "banana" else v
    centre = 0.5 * (middle.min(axis=0) + middle.max(axis=0))
    return Grasp(np.array(centre, dtype=float), np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, -1.0]))
