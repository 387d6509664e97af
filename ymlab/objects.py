"""The thesis's four synthetic objects (Fig. 3.3), a procedural family of shapes, and loading of a user's own mesh.

All lengths are in metres. Every object is a closed, watertight, outward-oriented triangle mesh
centred at the origin; sizes are fixed per shape, as in the thesis (section 3.3.2).
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import trimesh

#: The thesis's four shapes, in the order used throughout ymlab.
OBJECT_NAMES = ("banana", "lemon", "orange", "rectangle")

#: Bounding-box diagonal (m) outside of which a loaded mesh is taken to be in the wrong unit.
PLAUSIBLE_DIAGONAL_M = (0.005, 1.0)


def _closed_grid_mesh(rings: np.ndarray, tip_a: np.ndarray, tip_b: np.ndarray) -> trimesh.Trimesh:
    """Stitch rings of points (n_rings, n_around, 3) and two pole points into a closed surface."""
    n_rings, n_around, _ = rings.shape
    vertices = np.vstack([tip_a[None], rings.reshape(-1, 3), tip_b[None]])
    idx = lambda i, j: 1 + i * n_around + (j % n_around)  # noqa: E731
    faces = []
    for j in range(n_around):
        faces.append((0, idx(0, j + 1), idx(0, j)))
    for i in range(n_rings - 1):
        for j in range(n_around):
            a, b, c, d = idx(i, j), idx(i, j + 1), idx(i + 1, j + 1), idx(i + 1, j)
            faces += [(a, b, c), (a, c, d)]
    last = len(vertices) - 1
    for j in range(n_around):
        faces.append((last, idx(n_rings - 1, j), idx(n_rings - 1, j + 1)))
    mesh = trimesh.Trimesh(vertices, np.asarray(faces), process=True)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def _revolution(profile_r, half_length_m: float, n_rings: int = 48, n_around: int = 48) -> trimesh.Trimesh:
    """Surface of revolution about x: radius r(s) for s in (-1, 1), x = s * half_length."""
    s = -np.cos(np.linspace(0, np.pi, n_rings + 2)[1:-1])  # denser near the tips
    phi = np.linspace(0, 2 * np.pi, n_around, endpoint=False)
    r = profile_r(s)
    rings = np.stack(
        [np.repeat((s * half_length_m)[:, None], n_around, 1), r[:, None] * np.cos(phi), r[:, None] * np.sin(phi)],
        axis=-1,
    )
    return _closed_grid_mesh(rings, np.array([-half_length_m, 0, 0]), np.array([half_length_m, 0, 0]))


def orange() -> trimesh.Trimesh:
    """Slightly oblate sphere, 7.0 cm across and 6.4 cm tall (z)."""
    m = trimesh.creation.icosphere(subdivisions=4, radius=1.0)
    m.apply_scale([0.035, 0.035, 0.032])
    return m


def lemon() -> trimesh.Trimesh:
    """Prolate lemon, 7.0 cm long (x) and 5.0 cm across, with pointed ends.

    Radius profile r(s) = R (1 - s^2)^0.75 (1 + 0.35 s^2) for s = x / a in (-1, 1): the exponent above 1/2
    makes the ends pointed where an ellipsoid would be round; the second factor keeps the body full.
    """
    a, R = 0.035, 0.025
    g = lambda s: (1 - s**2) ** 0.75 * (1 + 0.35 * s**2)  # noqa: E731
    peak = g(np.linspace(-1, 1, 20001)).max()
    return _revolution(lambda s: R * g(s) / peak, a)


def _bent_tube(arc_length_m: float, span_rad: float, radius_m: float, taper: float, flatness: float = 1.0,
               n_rings: int = 64, n_around: int = 40) -> trimesh.Trimesh:
    """A tube along a circular arc of length ``arc_length_m`` bent by ``span_rad`` in the x-z plane, with cross
    sections of radii r(s) = ``radius_m`` (1 − s²)^``taper`` (normal direction) and ``flatness`` · r(s)
    (binormal) for arc parameter s in (−1, 1); closed at both tips, centred on its bounding box."""
    s = -np.cos(np.linspace(0, np.pi, n_rings + 2))
    span = max(span_rad, 1e-6)
    arc_r = arc_length_m / span
    theta = s * span / 2
    centre = np.stack([arc_r * np.sin(theta), np.zeros_like(theta), arc_r * (1 - np.cos(theta))], -1)
    tangent = np.stack([np.cos(theta), np.zeros_like(theta), np.sin(theta)], -1)
    normal = np.stack([-np.sin(theta), np.zeros_like(theta), np.cos(theta)], -1)
    binormal = np.cross(tangent, normal)
    radius = radius_m * np.clip(1 - s**2, 0, None) ** taper
    phi = np.linspace(0, 2 * np.pi, n_around, endpoint=False)
    rings = centre[1:-1, None, :] + radius[1:-1, None, None] * (
        np.cos(phi)[None, :, None] * normal[1:-1, None, :] + flatness * np.sin(phi)[None, :, None] * binormal[1:-1, None, :]
    )
    mesh = _closed_grid_mesh(rings, centre[0], centre[-1])
    mesh.apply_translation(-mesh.bounds.mean(axis=0))
    return mesh


def banana() -> trimesh.Trimesh:
    """Curved, tapered banana: 18 cm along its centre arc, 3.5 cm thick in the middle.

    The centre line is a circular arc of radius 0.15 m spanning 1.2 rad in the x-z plane; the
    cross-section is a circle of radius r(s) = 0.0175 (1 - s^2)^0.4 for arc parameter s in (-1, 1).
    """
    return _bent_tube(0.15 * 1.2, 1.2, 0.0175, 0.4)


def rectangle() -> trimesh.Trimesh:
    """Rectangular block 8 x 5 x 3 cm (x, y, z)."""
    return trimesh.creation.box(extents=(0.08, 0.05, 0.03))


_BUILDERS = {"banana": banana, "lemon": lemon, "orange": orange, "rectangle": rectangle}

# --------------------------------------------------------------------------------------------- shape family
#: Kinds of the procedural shape family; a family member is named ``"<kind>-<seed>"``, e.g. ``"tube-7"``.
#: New kinds are appended, so every member keeps its shape.
FAMILY_KINDS = ("ellipsoid", "superquadric", "tube", "egg", "capsule", "box", "blob")
#: The kinds of Part II's family (the first three).
FIRST_FAMILY_KINDS = FAMILY_KINDS[:3]
_FAMILY_NAME = re.compile(r"^(?P<kind>[a-z]+)-(?P<seed>\d{1,6})$")
#: Widest the two shorter axes of a family member may be (m): the fingers open to 8.5 cm and a squeeze starts
#: from grasps up to 8.1 cm wide (:func:`ymlab.dataset.max_grasp_width_m`), which leaves room for chords off the
#: shortest axes. Kinds whose parameters can exceed it are scaled down to it (:func:`family_shape`).
FAMILY_MAX_WIDTH_M = 0.07

#: Ranges (m, rad, or dimensionless) the family's parameters are drawn from, uniformly.
FAMILY_RANGES = {
    "ellipsoid": {"a_m": (0.025, 0.05), "b_m": (0.015, 0.035), "c_m": (0.015, 0.035)},
    "superquadric": {"a_m": (0.025, 0.045), "b_m": (0.015, 0.035), "c_m": (0.015, 0.03), "e1": (0.3, 1.0), "e2": (0.3, 1.0)},
    "tube": {"arc_length_m": (0.08, 0.18), "span_rad": (0.0, 1.5), "radius_m": (0.012, 0.025), "taper": (0.2, 0.6), "flatness": (0.7, 1.0)},
    # an egg or a pear: an ellipsoid whose radius grows by (1 + k u_x) towards +x (and shrinks towards -x)
    "egg": {"a_m": (0.025, 0.045), "b_m": (0.015, 0.027), "c_m": (0.015, 0.027), "k": (0.05, 0.35)},
    # a cylinder of length length_m with hemispherical caps, its cross-section flattened to flatness
    "capsule": {"length_m": (0.02, 0.1), "radius_m": (0.012, 0.03), "flatness": (0.6, 1.0)},
    # a rounded box (superquadric with small exponents), tapered by 1 + taper x/a and twisted by twist_rad x/a
    "box": {"a_m": (0.025, 0.045), "b_m": (0.012, 0.025), "c_m": (0.012, 0.025), "e": (0.15, 0.5), "taper": (-0.3, 0.3), "twist_rad": (0.0, 0.8)},
    # an ellipsoid with two smooth random bumps: r(u) = r_ell(u) (1 + amp (cos(f d1·u + p1) + cos(f d2·u + p2)) / 2)
    "blob": {"a_m": (0.025, 0.045), "b_m": (0.015, 0.03), "c_m": (0.015, 0.03), "amp": (0.05, 0.2), "freq": (1.5, 3.5),
             "t1": (0.0, np.pi), "f1": (0.0, 2 * np.pi), "t2": (0.0, np.pi), "f2": (0.0, 2 * np.pi), "p1": (0.0, 2 * np.pi), "p2": (0.0, 2 * np.pi)},
}


def family_name(kind: str, seed: int) -> str:
    """The name of the family member of ``kind`` drawn with ``seed``."""
    if kind not in FAMILY_KINDS:
        raise ValueError(f"unknown shape kind {kind!r}; choose one of {FAMILY_KINDS}")
    if not 0 <= int(seed) < 10**6:
        raise ValueError(f"family seeds run from 0 to 999999, got {seed}")
    return f"{kind}-{int(seed)}"


def family_names(n_per_kind: int, first_seed: int = 0, kinds=FAMILY_KINDS) -> list[str]:
    """``n_per_kind`` members of each of ``kinds`` (default all; Part II uses :data:`FIRST_FAMILY_KINDS`),
    seeds ``first_seed`` … (kinds interleaved)."""
    return [family_name(k, first_seed + i) for i in range(n_per_kind) for k in kinds]


def family_parameters(name: str) -> dict:
    """The kind and the parameters of a family member, drawn from ``default_rng([kind index, seed])``."""
    m = _FAMILY_NAME.match(name)
    if not m or m["kind"] not in FAMILY_KINDS:
        raise ValueError(f"{name!r} is not a family name ('<kind>-<seed>' with kind one of {FAMILY_KINDS})")
    kind, seed = m["kind"], int(m["seed"])
    rng = np.random.default_rng([FAMILY_KINDS.index(kind), seed])
    return {"kind": kind, **{k: float(lo + (hi - lo) * rng.random()) for k, (lo, hi) in FAMILY_RANGES[kind].items()}}


def _star_shaped(radius_of_direction, subdivisions: int = 4) -> trimesh.Trimesh:
    """A closed surface r(u)·u over the unit directions u of an icosphere (a star-shaped body about the origin)."""
    sphere = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
    u = sphere.vertices / np.linalg.norm(sphere.vertices, axis=1, keepdims=True)
    return trimesh.Trimesh(u * radius_of_direction(u)[:, None], sphere.faces, process=True)


def superquadric(a_m: float, b_m: float, c_m: float, e1: float = 1.0, e2: float = 1.0) -> trimesh.Trimesh:
    """The superellipsoid ((|x/a|^(2/e2) + |y/b|^(2/e2))^(e2/e1) + |z/c|^(2/e1) = 1 (m); e1 = e2 = 1 is the ellipsoid,
    small exponents approach a box with rounded edges. Its inside function f is homogeneous of degree 2/e1, so
    the surface along a unit direction u lies at r = f(u)^(−e1/2)."""
    def radius(u):
        x, y, z = np.abs(u).T
        f = ((x / a_m) ** (2 / e2) + (y / b_m) ** (2 / e2)) ** (e2 / e1) + (z / c_m) ** (2 / e1)
        return f ** (-e1 / 2)

    return _star_shaped(radius)


def _direction(theta: float, phi: float) -> np.ndarray:
    return np.array([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)])


def _ellipsoid_radius(u, a_m, b_m, c_m):
    x, y, z = u.T
    return ((x / a_m) ** 2 + (y / b_m) ** 2 + (z / c_m) ** 2) ** -0.5


def _fit_gripper(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """``mesh`` centred on its bounding box and, where its two shorter axes exceed :data:`FAMILY_MAX_WIDTH_M`,
    scaled down uniformly until they fit."""
    mesh.apply_translation(-mesh.bounds.mean(axis=0))
    width = np.sort(mesh.extents)[1]
    if width > FAMILY_MAX_WIDTH_M:
        mesh.apply_scale(FAMILY_MAX_WIDTH_M / width)
    return mesh


def family_shape(name: str) -> trimesh.Trimesh:
    """The closed surface (m) of a family member (see :data:`FAMILY_RANGES` for each kind)."""
    p = family_parameters(name)
    kind = p.pop("kind")
    if kind == "ellipsoid":
        return superquadric(p["a_m"], p["b_m"], p["c_m"])
    if kind == "superquadric":
        return superquadric(**p)
    if kind == "tube":
        return _bent_tube(**p)
    if kind == "egg":
        mesh = _star_shaped(lambda u: _ellipsoid_radius(u, p["a_m"], p["b_m"], p["c_m"]) * (1 + p["k"] * u[:, 0]))
    elif kind == "capsule":
        mesh = trimesh.creation.capsule(height=p["length_m"], radius=p["radius_m"], count=[32, 32])
        mesh.apply_scale([1.0, p["flatness"], 1.0])
    elif kind == "box":
        mesh = superquadric(p["a_m"], p["b_m"], p["c_m"], p["e"], p["e"])
        x, y, z = mesh.vertices.T
        s = x / p["a_m"]
        scale, angle = 1 + p["taper"] * s, p["twist_rad"] * s
        y, z = scale * y, scale * z
        mesh = trimesh.Trimesh(np.stack([x, np.cos(angle) * y - np.sin(angle) * z, np.sin(angle) * y + np.cos(angle) * z], 1), mesh.faces)
    else:  # blob
        d1, d2 = _direction(p["t1"], p["f1"]), _direction(p["t2"], p["f2"])
        mesh = _star_shaped(lambda u: _ellipsoid_radius(u, p["a_m"], p["b_m"], p["c_m"])
                            * (1 + p["amp"] * (np.cos(p["freq"] * u @ d1 + p["p1"]) + np.cos(p["freq"] * u @ d2 + p["p2"])) / 2))
    return _fit_gripper(mesh)


def is_object_name(name: str) -> bool:
    """Whether ``name`` names one of the thesis's objects or a family member."""
    if name in _BUILDERS:
        return True
    try:
        family_parameters(name)
        return True
    except ValueError:
        return False


#: suffixes of the mesh files an object may be given as (``load_object``)
MESH_SUFFIXES = (".obj", ".stl", ".ply", ".off")


def is_mesh_file(spec: str) -> bool:
    """Whether ``spec`` names a mesh file (by its suffix) rather than a built-in object."""
    return Path(str(spec)).suffix.lower() in MESH_SUFFIXES


def object_key(spec: str) -> str:
    """The name an object goes by in a dataset: a built-in object's name, or a mesh file's stem."""
    return Path(spec).stem if is_mesh_file(spec) else spec


def load_surface(spec: str, scale: float = 1.0) -> trimesh.Trimesh:
    """The closed surface (m) of a built-in object's name, or of a user's mesh file times ``scale``."""
    return make_object(spec) if is_object_name(spec) else load_object(spec, scale=scale)


def make_object(name: str) -> trimesh.Trimesh:
    """A synthetic object by name (one of the four, or a family member ``"<kind>-<seed>"``), in metres, centred."""
    if name in _BUILDERS:
        mesh = _BUILDERS[name]()
    elif is_object_name(name):
        mesh = family_shape(name)
    else:
        raise ValueError(f"unknown object {name!r}; choose one of {', '.join(OBJECT_NAMES)}, a family member "
                         f"'<kind>-<seed>' (kind: {', '.join(FAMILY_KINDS)}) or load a file")
    assert mesh.is_watertight and mesh.is_winding_consistent
    return mesh


def write_objects(folder: str | Path, names=OBJECT_NAMES) -> dict[str, Path]:
    """Write the synthetic objects as ``.obj`` files (the thesis's inputs); returns name -> path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = {}
    for name in names:
        paths[name] = folder / f"{name}.obj"
        make_object(name).export(paths[name])
    return paths


def load_object(path: str | Path, scale: float = 1.0) -> trimesh.Trimesh:
    """Load a user's closed surface mesh (.obj, .stl, .ply, .off) in metres (times ``scale``).

    Raises ValueError naming the file when it is not a triangle mesh, is empty, is not closed and cannot be
    repaired, or is of an absurd size (bounding-box diagonal outside 5 mm – 1 m, e.g. a mesh in millimetres:
    ``--scale 1e-3``, ``scale=1e-3``). ``scale`` must be a positive factor (a negative one would mirror the object).
    """
    path = Path(path)
    if isinstance(scale, bool) or not (isinstance(scale, (int, float, np.floating)) and np.isfinite(scale) and scale > 0):
        raise ValueError(f"{path}: the scale to metres (--scale, scale=) must be a positive finite factor, got {scale!r}")
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such mesh file")
    try:
        mesh = trimesh.load(path, force="mesh", process=False)  # unprocessed: processing drops NaN vertices, opening the surface
    except Exception as exc:  # trimesh raises many kinds
        raise ValueError(f"{path}: not a readable mesh ({exc})") from exc
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0 or len(mesh.vertices) == 0:
        raise ValueError(f"{path}: empty or not a triangle mesh")
    if not np.isfinite(mesh.vertices).all():
        bad = int((~np.isfinite(mesh.vertices).all(axis=1)).sum())
        raise ValueError(f"{path}: {bad} vertex/vertices contain NaN or infinity")
    mesh.process()
    bodies = mesh.body_count
    if bodies > 1:
        raise ValueError(f"{path}: {bodies} separate bodies; ymlab squeezes one object at a time: give each its own file")
    mesh.apply_scale(scale)
    if not mesh.is_watertight:
        mesh.merge_vertices()
        trimesh.repair.fill_holes(mesh)
        trimesh.repair.fix_winding(mesh)
        if not mesh.is_watertight:
            raise ValueError(f"{path}: the surface is not closed and could not be repaired (holes or non-manifold edges)")
    trimesh.repair.fix_normals(mesh)
    if mesh.volume <= 0:
        raise ValueError(f"{path}: the closed surface encloses no volume")
    diag = float(np.linalg.norm(mesh.extents))
    lo, hi = PLAUSIBLE_DIAGONAL_M
    if not lo <= diag <= hi:
        raise ValueError(
            f"{path}: bounding-box diagonal {diag:.4g} m is outside the plausible {lo}–{hi} m for a graspable object; "
            "is the mesh in another unit? give its factor to metres: --scale 1e-3 (scale=1e-3 from Python) for millimetres"
        )
    return mesh
