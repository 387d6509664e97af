"""References the dataset's model did not make: Hertz's sphere, Richardson extrapolation over a refinement
sequence, and the refinement study of one grasp on meshes graded around its contacts (gmsh, not fTetWild).

Hertz (frictionless, δ ≪ R, per contact): with E* = E / (1 − ν²),

    F = 4/3 · E* · √R · δ^{3/2},    a = (3 F R / (4 E*))^{1/3},    p(r) = p₀ √(1 − r²/a²),

so the second moment of the contact pressure is ∫ r² p dA / F = 2 a² / 5. The contact radius a(F) is local and
stays Hertzian on a finite body. The force at a given approach does not: Hertz's δ counts the compliance of
half-spaces reaching to infinity, while a ball ends at its opposite pole, 2R behind each contact, so a ball
between two pads is *stiffer* than Hertz's estimate. To first order (Tatara's linear term; the derivation is in
:func:`finite_ball_force_ratio`) by 6.4 % at a total squeeze of 2δ = 0.6 mm of a 25 mm ball (δ/R = 0.012) and
3.1 % at 0.15 mm, for ν = 0.3. That is why the FEM is checked on a(F), and F(δ) is read against both.

Richardson: forces f₁, f₂, f₃ on meshes of sizes h, h/r, h/r² converging as f = f∞ + C hᵖ give the observed
order p = ln((f₁ − f₂)/(f₂ − f₃)) / ln r and f∞ = f₃ + (f₃ − f₂)/(rᵖ − 1). With the order known beforehand,
two levels suffice: f∞ ≈ f₂ + (f₂ − f₁)/(rᵖ − 1) (:func:`fixed_order_extrapolation`; studies/convergence measures the order
that outline-following meshes of the pads' grasps follow, :data:`EXTRAPOLATION_ORDER`).
"""
from __future__ import annotations

import hashlib
import math
import dataclasses
from dataclasses import dataclass

import numpy as np


def effective_modulus_pa(E_pa: float, nu: float) -> float:
    """E* = E / (1 − ν²) of an elastic body against a rigid flat (Pa)."""
    return E_pa / (1.0 - nu * nu)


def hertz_force_n(E_pa: float, nu: float, radius_m: float, approach_m: float) -> float:
    """Hertz's force (N) of a sphere of ``radius_m`` pressed by ``approach_m`` (m, one contact) on a rigid flat."""
    return 4.0 / 3.0 * effective_modulus_pa(E_pa, nu) * math.sqrt(radius_m) * approach_m ** 1.5


def hertz_two_contact_force_n(E_pa, nu, radius1_m, radius2_m, squeeze_m):
    """Hertz's force (N) on a body squeezed by ``squeeze_m`` (m, in all) between two rigid flats, its two contacts
    of radii R₁ and R₂ in series: δᵢ = (F / kᵢ)^(2/3) with kᵢ = 4/3 · E* · √Rᵢ and δ₁ + δ₂ = s, so
    F = (s / Σᵢ kᵢ^(−2/3))^(3/2). For R₁ = R₂ it is :func:`hertz_force_n` at s/2. Works on arrays."""
    k = lambda R: 4.0 / 3.0 * effective_modulus_pa(E_pa, nu) * np.sqrt(R)  # noqa: E731
    return (squeeze_m / (k(radius1_m) ** (-2 / 3) + k(radius2_m) ** (-2 / 3))) ** 1.5


def finite_ball_force_ratio(E_pa: float, nu: float, radius_m: float, approach_m: float) -> float:
    """F/F_Hertz of a ball of ``radius_m`` squeezed by ``approach_m`` (m) per contact (2 ``approach_m`` in all)
    between two frictionless rigid flats, to first order in the finite size (Tatara's linear term, Y. Tatara,
    J. Eng. Mater. Technol. 113:285, 1991).

    Derivation. A point load F on a half-space moves the axis at depth z by Boussinesq's
    u(z) = F (1+ν)(3−2ν) / (2π E z) (its far field; Hertz's δ_H(F) = (9F² / (16 E*² R))^{1/3} is the surface's
    approach to the point at infinity). In the ball each pole's load acts on a body that ends at the opposite pole,
    2R away, so the change in the pole-to-pole distance is, summed over the two loads,
    2δ = 2 [δ_H(F) − u(2R)] = 2 δ_H(F) − F (1+ν)(3−2ν) / (2π E R).
    (Taking the centre, depth R, as the reference point counts the correction twice: the other pole's load moves
    the centre back by the same u(R).) Solved for F at the given δ by bracketing. An estimate to first order in
    δ/R, not the exact elastic solution; it says how far from Hertz a converged FEM should lie."""
    from scipy.optimize import brentq

    c = (1 + nu) * (3 - 2 * nu) / (4 * math.pi * E_pa * radius_m)  # u(2R) / F, per contact (m/N)
    F_h = hertz_force_n(E_pa, nu, radius_m, approach_m)
    approach_of = lambda F: (9 * F * F / (16 * effective_modulus_pa(E_pa, nu) ** 2 * radius_m)) ** (1 / 3) - c * F  # noqa: E731
    return brentq(lambda F: approach_of(F) - approach_m, 1e-12 * F_h, 100 * F_h) / F_h


def hertz_contact_radius_m(E_pa: float, nu: float, radius_m: float, force_n: float) -> float:
    """Hertz's contact radius a = (3 F R / (4 E*))^{1/3} (m) for a force ``force_n`` (N)."""
    return (3.0 * force_n * radius_m / (4.0 * effective_modulus_pa(E_pa, nu))) ** (1.0 / 3.0)


def contact_radius_from_forces(points_m, forces_n, axis_point_m, axis) -> float:
    """Contact radius (m) of a Hertzian pressure from nodal contact forces: a = √(5/2 · Σ fᵢ rᵢ² / Σ fᵢ), rᵢ the
    distance of node i from the load axis (through ``axis_point_m`` along ``axis``), fᵢ its normal force."""
    x = np.asarray(points_m, float) - np.asarray(axis_point_m, float)
    n = np.asarray(axis, float) / np.linalg.norm(axis)
    r2 = (x * x).sum(axis=1) - (x @ n) ** 2
    f = np.abs(np.asarray(forces_n, float).reshape(len(x), -1) @ n) if np.ndim(forces_n) == 2 else np.abs(forces_n)
    return math.sqrt(2.5 * float((f * r2).sum()) / float(f.sum()))


def hertz_ball_squeeze(level: int = 0, approach_m: float = 0.3e-3, radius_m: float = 0.025, E_pa: float = 1e5, nu: float = 0.3,
                       order: int = 1):
    """Notebook 02's Hertz ball: gmsh's exact sphere of ``radius_m`` (every surface node on it), graded around both
    poles (2 mm within 1.5 √(R δ) of them, 6 mm far, grade 0.4; all scaled by 2^(−level/2)), squeezed by 2 ``approach_m``
    (δ per contact, m) in one step between two frictionless 40 × 40 mm pads along z; ``order`` 2 on ten-node
    tetrahedra (:func:`with_order`). Returns (mesh, :class:`ymlab.fem.SqueezeResult`)."""
    from .fem import Material, squeeze
    from .gripper import PadGeometry
    from .meshes import SizeField, gmsh_sphere

    field = SizeField(6e-3, [(0, 0, -radius_m), (0, 0, radius_m)], 2e-3, 1.5 * math.sqrt(radius_m * approach_m), 0.4).scaled(2 ** (-level / 2))
    mesh = with_order(gmsh_sphere(radius_m, field), order)
    return mesh, squeeze(mesh, [0, 0, 0], [0, 0, 1], [1, 0, 0], 2 * approach_m, Material(E_pa, nu), PadGeometry(0.04, 0.04, 0.002),
                         friction=0.0, n_steps=1)


@dataclass(frozen=True)
class Richardson:
    """What a refinement sequence says: the extrapolated value, the observed order, and whether the last three
    levels converge monotonically (same sign of change, shrinking)."""

    value: float
    order: float
    monotone: bool
    ratio: float

    def relative_error(self, f: float) -> float:
        """(f − f∞) / f∞ of a value on some mesh."""
        return (f - self.value) / self.value

    @property
    def reliable(self) -> bool:
        """Monotone with an observed order in [0.5, 4]: outside it the levels are not yet in the asymptotic range
        (an order near 0 extrapolates far beyond the data), and f∞ is not to be trusted."""
        return self.monotone and 0.5 <= self.order <= 4.0


def richardson(sizes_m, values) -> Richardson:
    """Richardson extrapolation from the three finest of ``values`` on meshes of ``sizes_m`` (a constant ratio
    between levels is assumed; the ratio used is the geometric mean of the last two). Raises ValueError for
    fewer than three levels; a non-monotone sequence gives ``monotone=False`` and the finest value."""
    h = np.asarray(sizes_m, float)
    f = np.asarray(values, float)
    if len(h) < 3 or len(h) != len(f):
        raise ValueError("Richardson extrapolation needs at least three levels, with a size for each value")
    order = np.argsort(-h)
    h, f = h[order][-3:], f[order][-3:]
    r = math.sqrt(h[0] / h[2])
    d1, d2 = f[0] - f[1], f[1] - f[2]
    monotone = bool(d1 * d2 > 0 and abs(d2) < abs(d1))
    if not monotone:
        return Richardson(float(f[2]), float("nan"), False, r)
    p = math.log(d1 / d2) / math.log(r)
    return Richardson(float(f[2] - d2 / (r ** p - 1.0)), float(p), True, r)


def observed_orders(sizes_m, values) -> list[float]:
    """The observed order p of every three consecutive levels of a refinement sequence (coarsest triple first; a
    constant ratio per triple as in :func:`richardson`), NaN for a triple that is not monotone. With four levels or
    more, orders that agree say the sequence is in its asymptotic range; orders that drift say it is not yet."""
    h = np.asarray(sizes_m, float)
    f = np.asarray(values, float)
    if len(h) != len(f):
        raise ValueError("observed_orders needs one size for each value")
    order = np.argsort(-h)
    h, f = h[order], f[order]
    return [richardson(h[k:k + 3], f[k:k + 3]).order for k in range(len(h) - 2)]


def monotone_sequence(values) -> bool:
    """Whether a sequence (coarsest first) converges monotonically over all its levels: every change of the same
    sign, each smaller than the one before."""
    d = np.diff(np.asarray(values, float))
    return bool(len(d) >= 1 and (np.all(d > 0) or np.all(d < 0)) and np.all(np.abs(d[1:]) < np.abs(d[:-1])))


#: The order p with which :func:`extrapolated_squeeze` extrapolates a squeeze from two outline-following meshes √2
#: apart (2 and 1.41 mm near the contacts by default): the p in 0.5–2.5 whose extrapolations, on the meshes
#: :func:`graded_mesh` makes, lie closest (median |g/g∞ − 1|) to the converged g∞ of the 18 reliable
#: four-level sequences (thesis objects and family members, 3 mm squeeze, node contact, linear material; section 5).
#: An empirical order, between the first order of the pads' edges and the second of smooth linear-tetrahedron
#: fields; chosen on the grasps it is scored on, so studies/convergence also scores it with p chosen on the other grasps
#: only (leave one grasp out, and one group of objects for the other).
EXTRAPOLATION_ORDER = 1.2

#: Where :data:`EXTRAPOLATION_ORDER` was measured: the coarser level's size near the contacts (m), the squeeze (m),
#: Poisson's ratio, the Coulomb friction, the material model and the contact.
EXTRAPOLATION_CONDITIONS = dict(size_near_m=2e-3, squeeze_m=3e-3, nu=0.3, friction=0.7, model="linear", contact="node")


def extrapolation_calibrated(**conditions) -> list:
    """The names of ``conditions`` (keys of :data:`EXTRAPOLATION_CONDITIONS`) that differ from those the order was
    measured at (numbers beyond 1e-9 relative): an empty list where :data:`EXTRAPOLATION_ORDER` applies as measured."""
    off = []
    for name, value in conditions.items():
        if name not in EXTRAPOLATION_CONDITIONS:
            raise ValueError(f"unknown condition {name!r}; known: {sorted(EXTRAPOLATION_CONDITIONS)}")
        ref = EXTRAPOLATION_CONDITIONS[name]
        same = value == ref if isinstance(ref, str) else math.isclose(float(value), ref, rel_tol=1e-9)
        if not same:
            off.append(name)
    return off


#: Orders searched by :func:`best_extrapolation_order`.
EXTRAPOLATION_ORDERS = tuple(np.round(np.arange(0.5, 2.5001, 0.05), 2))


def fixed_order_extrapolation(coarse, fine, ratio: float, order: float = EXTRAPOLATION_ORDER):
    """f∞ ≈ f_fine + (f_fine − f_coarse)/(rᵖ − 1): Richardson's extrapolation with the order p given, from values on
    two meshes whose sizes differ by ``ratio`` r = h_coarse / h_fine > 1 (arrays work element-wise)."""
    if not (np.isfinite(ratio) and ratio > 1):
        raise ValueError(f"ratio must be h_coarse / h_fine > 1, got {ratio}")
    if not (np.isfinite(order) and order > 0):
        raise ValueError(f"the order must be positive, got {order}")
    fine = np.asarray(fine, float)
    out = fine + (fine - np.asarray(coarse, float)) / (ratio ** order - 1.0)
    return float(out) if out.ndim == 0 else out


def predicted_next_level(g_inf, g_finest, ratio: float, order):
    """g on the next finer mesh (size / ``ratio``) if the error goes as C·hᵖ: g∞ + (g_finest − g∞)·r^−p, what a
    reference g∞ of order p predicts before that mesh is made (arrays and per-element orders work element-wise)."""
    return g_inf + (g_finest - g_inf) * ratio ** -np.asarray(order, float)


def best_extrapolation_order(coarse, fine, reference, ratio: float, orders=EXTRAPOLATION_ORDERS) -> float:
    """The order in ``orders`` whose :func:`fixed_order_extrapolation` of each grasp's (coarse, fine) values lies
    closest to its ``reference`` (e.g. a converged g∞): the smallest median |relative error|, the lowest such order on a tie."""
    coarse, fine, reference = (np.asarray(v, float) for v in (coarse, fine, reference))
    if not (coarse.shape == fine.shape == reference.shape and coarse.size):
        raise ValueError("best_extrapolation_order needs one coarse, fine and reference value per grasp, at least one grasp")
    if not (np.isfinite(coarse).all() and np.isfinite(fine).all() and np.isfinite(reference).all()):
        raise ValueError("best_extrapolation_order needs finite values (drop the grasps without a reference first)")
    scores = [np.median(np.abs(fixed_order_extrapolation(coarse, fine, ratio, p) / reference - 1)) for p in orders]
    return float(orders[int(np.argmin(scores))])


def held_out_extrapolation_errors(coarse, fine, reference, ratio: float, groups=None, orders=EXTRAPOLATION_ORDERS) -> np.ndarray:
    """Each grasp's relative error (g_extrapolated / reference − 1) when the order is chosen
    (:func:`best_extrapolation_order`) on the other grasps only: leave one grasp out, or with ``groups`` (a label
    per grasp), leave its whole group out, so no grasp's order was fitted to that grasp (or to its kind)."""
    coarse, fine, reference = (np.asarray(v, float) for v in (coarse, fine, reference))
    labels = np.arange(len(coarse)) if groups is None else np.asarray(groups)
    if len(labels) != len(coarse) or len(np.unique(labels)) < 2:
        raise ValueError("held-out errors need a label per grasp and at least two groups")
    out = np.empty(len(coarse))
    for label in np.unique(labels):
        test = labels == label
        p = best_extrapolation_order(coarse[~test], fine[~test], reference[~test], ratio, orders)
        out[test] = fixed_order_extrapolation(coarse[test], fine[test], ratio, p) / reference[test] - 1
    return out


def grasp_contacts_m(surface, grasp) -> np.ndarray:
    """(2, 3) the points where the grasp's closing axis leaves the surface on pad 0's side (−c) and pad 1's (+c)."""
    c = np.asarray(grasp.closing, float) / np.linalg.norm(grasp.closing)
    centre = np.asarray(grasp.center_m, float)
    out = []
    for sign in (-1.0, 1.0):
        hits, _, _ = surface.ray.intersects_location([centre], [sign * c])
        if not len(hits):
            raise ValueError(f"grasp {grasp.label}: its closing axis does not meet the surface on the {'-+'[sign > 0]}c side")
        out.append(hits[np.argmax((hits - centre) @ (sign * c))])
    return np.array(out)


def graded_mesh(surface, grasp, size_near_m: float, near_m: float | None = None, size_far_m: float | None = None, grade: float = 0.4,
                pads=None, conform: bool = False):
    """A gmsh mesh of ``surface`` graded around the contacts (:func:`grasp_contacts_m`) of ``grasp``, or of every
    grasp of a sequence (e.g. an object's :class:`ymlab.grasps.GraspSet`): ``size_near_m`` (m) within ``near_m`` of
    them (default: the pads' half-diagonal, so the whole footprint is fine), growing by ``grade`` per metre to
    ``size_far_m`` (default 3 × ``size_near_m``), without slivers (:func:`ymlab.meshes.gmsh_without_slivers`). What
    ``python -m ymlab squeeze --refine`` meshes with, and a dataset with ``contact_size_m`` (:class:`ymlab.dataset.DatasetConfig`).
    With ``conform`` (one grasp), the mesh follows the pads' outline (:func:`pad_conforming_mesh`)."""
    from .meshes import gmsh_without_slivers

    grasps = [grasp] if hasattr(grasp, "closing") else [grasp[i] for i in range(len(grasp))]
    field = grasp_size_field(surface, grasps, size_near_m, near_m, size_far_m, grade, pads)
    if conform:
        if len(grasps) != 1:
            raise ValueError("a mesh can follow the pads' outline of one grasp only")
        return pad_conforming_mesh(surface, grasps[0], field, pads)
    return gmsh_without_slivers(surface, field)


def points_size_field(points_m, size_near_m: float, near_m: float | None = None, size_far_m: float | None = None,
                      grade: float = 0.4, pads=None):
    """The :class:`ymlab.meshes.SizeField` graded away from ``points_m`` (m, n × 3): ``size_near_m`` (m) within
    ``near_m`` (m; default: the pads' half-diagonal, ½·√(L² + W²)) of the nearest point, growing by ``grade`` (m of
    size per m) to ``size_far_m`` (m; default 3 × ``size_near_m``)."""
    from .gripper import PadGeometry
    from .meshes import SizeField

    pads = pads or PadGeometry()
    near = pads.half_diagonal_m if near_m is None else near_m
    far = 3.0 * size_near_m if size_far_m is None else size_far_m
    return SizeField(far, tuple(map(tuple, np.reshape(points_m, (-1, 3)))), size_near_m, near, grade)


def grasp_size_field(surface, grasps, size_near_m: float, near_m: float | None = None, size_far_m: float | None = None,
                     grade: float = 0.4, pads=None):
    """The :class:`ymlab.meshes.SizeField` that :func:`graded_mesh` meshes with: :func:`points_size_field` around
    the contacts of ``grasps`` (one grasp or a list)."""
    grasps = [grasps] if hasattr(grasps, "closing") else list(grasps)
    if not grasps:
        raise ValueError("a size field around grasps needs at least one grasp")
    points = np.vstack([grasp_contacts_m(surface, g) for g in grasps])
    return points_size_field(points, size_near_m, near_m, size_far_m, grade, pads)


def pad_outline_planes(grasp, pads=None) -> list:
    """The four planes (normal, point; m) through the edges of a grasp's pads: ±L/2 along the approach a and ±W/2
    along b = c × a from the grasp's centre (:class:`ymlab.gripper.PadGeometry`)."""
    from .gripper import PadGeometry, grasp_frame

    pads = pads or PadGeometry()
    _, a, b = grasp_frame(grasp.closing, grasp.approach)
    centre = np.asarray(grasp.center_m, float)
    return [(n, centre + s * h * n) for n, h in ((a, pads.length_m / 2), (b, pads.width_m / 2)) for s in (1.0, -1.0)]


#: Dihedral angle (degrees) above which an edge of the surface bounds an outline-following mesh's patches
#: (:func:`pad_patches`), so that gmsh keeps it: the thesis's box has 90° edges, its curved objects none above
#: 12.2° (the banana), and the family's members none above 65° (its rounded boxes; 33° for the other kinds), so
#: their patches are those of the planes alone, as before the creases were kept.
CREASE_DEG = 70.0


def surface_has_creases(surface, crease_deg: float | None = CREASE_DEG) -> bool:
    """Whether any edge of ``surface`` is sharper than ``crease_deg`` (degrees): where it is not, :func:`pad_patches`
    gives the patches of the planes alone (the meshes made before creases were kept)."""
    from .meshes import has_creases

    return has_creases(surface, crease_deg)


def pad_patches(surface, grasp, pads=None, crease_deg: float | None = CREASE_DEG):
    """``surface`` cut along :func:`pad_outline_planes` and its patches (:func:`ymlab.meshes.cut_surface`), split
    also along the surface's edges sharper than ``crease_deg`` (degrees; None: the planes' patches alone, the
    recipe of references made before :data:`EXTRAPOLATION_VERSION` 3): what a mesh that follows the grasp's pads'
    outline is made from. Without the creases, gmsh chamfered the box's edges (an outline-following box mesh held
    1.1-1.6 % too little volume at 2 mm) and could not mesh some grasps ("overlapping facets")."""
    from .meshes import cut_surface

    return cut_surface(surface, pad_outline_planes(grasp, pads), crease_deg=crease_deg)


def pad_conforming_mesh(surface, grasp, size, pads=None):
    """A gmsh mesh of ``surface`` at ``size`` (m or :class:`ymlab.meshes.SizeField`) whose surface nodes follow the
    outline of the grasp's pads: meshed in the patches of :func:`pad_patches`, so the nodes inside a pad's
    footprint cover it to its edges and node contact resolves the footprint exactly, not to within an element."""
    from .meshes import gmsh_without_slivers

    cut, patches = pad_patches(surface, grasp, pads)
    return gmsh_without_slivers(cut, size, patches=patches)


@dataclass
class ExtrapolatedSqueeze:
    """A squeeze on two outline-following meshes √2 apart and the force extrapolated from them
    (:func:`extrapolated_squeeze`): ``force_n`` (N), each level's ``sizes_m`` near the contacts, ``forces_n``,
    ``n_tets`` and ``seconds`` (s, meshing and squeeze), the ``order`` used, the finer level's
    :class:`ymlab.fem.FEMSqueezeResult`, the flat tetrahedra left out of each level and each level's
    ``mesh_seconds`` (s, gmsh's meshing alone, part of ``seconds``). With three levels (``levels=3``) the force is
    Richardson's with the observed order (:func:`richardson`), ``order`` that order, and ``reliable`` False (with
    ``force_n`` the finest level's, not an extrapolation) where the levels do not converge monotonically at an order
    in [0.5, 4] (:attr:`Richardson.reliable`)."""

    force_n: float
    sizes_m: list
    forces_n: list
    n_tets: list
    seconds: list
    order: float
    finer: object
    flat_tets: list = dataclasses.field(default_factory=list)  # per level: flat tetrahedra left out (TetMesh.without_flat_tets)
    mesh_seconds: list = dataclasses.field(default_factory=list)  # per level: seconds of meshing, part of ``seconds``
    reliable: bool = True  # False: three levels that do not converge (force_n is then the finest level's)
    levels: list = dataclasses.field(default_factory=list)  # every level's FEMSqueezeResult, coarsest first (``finer`` is the last)


def gmsh_mesh_or_error(mesh_level, level):
    """``(mesh_level(level), "")``, or ``(None, message)`` where gmsh cannot mesh it: gmsh raises a bare Exception
    (e.g. "PLC Error: A segment and a facet intersect"); any other error is raised."""
    try:
        return mesh_level(level), ""
    except Exception as exc:
        if type(exc) is not Exception:
            raise
        return None, str(exc)


def extrapolated_squeeze(surface, grasp, squeeze_m: float, material, size_near_m: float = 2e-3, order: float = EXTRAPOLATION_ORDER,
                         ratio: float = math.sqrt(2.0), pads=None, crease_deg: float | None = CREASE_DEG, levels: int = 2,
                         **squeeze_kwargs) -> ExtrapolatedSqueeze:
    """Squeeze ``grasp`` by ``squeeze_m`` (m) on two meshes that follow the pads' outline (:func:`pad_patches`):
    :func:`graded_mesh`'s size field at ``size_near_m`` (m) near the contacts, and the same field scaled by 1 / ``ratio``
    everywhere (the grade too), meshed as :func:`refinement_study` meshes them (gmsh without the Netgen retry of
    :func:`ymlab.meshes.gmsh_without_slivers`, which moves g by about 2 % on some 2 mm meshes), and extrapolate the
    force with the fixed ``order`` (:func:`fixed_order_extrapolation`). The default order was measured (studies/convergence,
    section 5) at :data:`EXTRAPOLATION_CONDITIONS`: 2 and 1.41 mm, a 3 mm squeeze, ν = 0.3, friction 0.7, the linear
    material and node contact, on the thesis's objects and family members under the standard pads; elsewhere it is an assumption
    (:func:`extrapolation_calibrated` says which). ``squeeze_kwargs`` go to :func:`ymlab.fem.squeeze` (friction,
    n_steps, …). A level whose gmsh mesh has flat tetrahedra (:meth:`ymlab.meshes.TetMesh.flat_tets`, with which the
    stiffness matrix cannot be factorised) is solved without them, and ``flat_tets`` counts them per level; a
    ValueError where gmsh cannot mesh the cut surface. ``crease_deg``: :func:`pad_patches`'s (None: the recipe before
    :data:`EXTRAPOLATION_VERSION` 3). ``levels=3`` adds a third mesh, ``ratio`` finer again, and extrapolates with the
    order the three levels show instead of ``order``: for conditions the fixed order was not measured at. What
    ``python -m ymlab squeeze --refine SIZE --extrapolate`` runs (three levels where the conditions differ)."""
    import time

    from .fem import squeeze
    from .gripper import PadGeometry

    pads = pads or PadGeometry()
    if levels not in (2, 3):
        raise ValueError(f"levels must be 2 (the fixed order) or 3 (the observed order), got {levels}")
    if squeeze_kwargs.get("contact", "node") != "node":
        raise ValueError("the extrapolation's order was measured with node contact; squeeze with contact='node'")
    field = grasp_size_field(surface, [grasp], size_near_m, pads=pads)
    mesh_level = level_mesher(surface, grasp, pads, crease_deg=crease_deg)
    sizes, forces, tets, seconds, result = [], [], [], [], None
    flat, mesh_seconds, results = [], [], []
    for level in [field.scaled(ratio ** -k) if k else field for k in range(levels)]:
        t = time.perf_counter()
        mesh, error = gmsh_mesh_or_error(mesh_level, level)  # as refinement_study meshes: what the order was measured on
        mesh_seconds.append(time.perf_counter() - t)
        if error:
            raise ValueError(f"grasp {grasp.label}: gmsh could not mesh the surface cut along its pads' outline at "
                             f"{level.size_near_m:.3g} m ({error})")
        clean = mesh.without_flat_tets()  # else no factorisation (Netgen's optimiser crashes on these cut surfaces)
        flat.append(mesh.n_tets - clean.n_tets)
        mesh = clean
        size = level.size_near_m
        result = squeeze(mesh, squeeze_m=squeeze_m, material=material, pads=pads, **squeeze_kwargs, **grasp.squeeze_args())
        sizes.append(size), forces.append(result.force_n), tets.append(mesh.n_tets), seconds.append(time.perf_counter() - t)
        results.append(result)
    if levels == 3:
        r = richardson(sizes, forces)
        return ExtrapolatedSqueeze(r.value if r.reliable else forces[-1], sizes, forces, tets, seconds, r.order, result, flat, mesh_seconds,
                                   reliable=r.reliable, levels=results)
    return ExtrapolatedSqueeze(fixed_order_extrapolation(forces[0], forces[1], ratio, order), sizes, forces, tets, seconds, order, result, flat,
                                mesh_seconds, levels=results)


#: Changes where :func:`extrapolated_squeeze` gives another value for the same inputs, so that cached values are
#: made again: 3 since the patches of an outline-following mesh keep the surface's creases (:data:`CREASE_DEG`;
#: the box's values, see :func:`extrapolation_version`); 2 since its levels leave flat tetrahedra out (before, a mesh with one either failed to factorise or,
#: where the factorisation went through, was stiffened by it: a rectangle grasp of studies/grasp_from_depth by 4.7 % at 1.41 mm).
EXTRAPOLATION_VERSION = 3


def extrapolation_version(surface) -> int:
    """The :data:`EXTRAPOLATION_VERSION` that :func:`extrapolated_reference` keys ``surface``'s values with: 3 where
    it has creases (:func:`surface_has_creases`, whose patches 3 changed), else 2 (the same meshes as 2 made, so the
    values cached then stay valid)."""
    return EXTRAPOLATION_VERSION if surface_has_creases(surface) else 2


def extrapolated_reference(surface, grasp, squeeze, nu: float = 0.3, cache_dir="default") -> tuple[float, list]:
    """(g∞ (N/Pa), the flat tetrahedra left out of each level): the mean pad force per pascal of
    :func:`extrapolated_squeeze` at ``squeeze.squeeze_m`` with the squeeze's pads and friction, at Poisson's ratio
    ``nu``; cached under ``CACHE_ROOT/extrapolated`` (``cache_dir`` None: always solved, about 10-20 s)."""
    from .fem import Material
    from .meshes import surface_hash
    from .files import CACHE_ROOT, cached

    key = hashlib.sha256(surface_hash(surface).encode())
    for a in (grasp.center_m, grasp.closing, grasp.approach):
        key.update(np.ascontiguousarray(a, float).tobytes())
    key.update(repr((squeeze.squeeze_m, squeeze.gripper.pad, squeeze.friction, float(nu), EXTRAPOLATION_ORDER, extrapolation_version(surface))).encode())

    def make():
        e = extrapolated_squeeze(surface, grasp, squeeze.squeeze_m, Material(1.0, nu), pads=squeeze.gripper.pad, friction=squeeze.friction)
        return np.array([e.force_n, *e.flat_tets], float)

    cache = CACHE_ROOT / "extrapolated" if cache_dir == "default" else cache_dir
    v = cached(cache, key.hexdigest()[:24], make, lambda path: np.load(path)["g"], lambda v, path: np.savez(path, g=v))
    return float(v[0]), [int(k) for k in v[1:]]


def reference_or_failure(surface, grasp, squeeze, nu: float = 0.3, cache_dir="default") -> tuple[float, float, str]:
    """(g∞ (N/Pa), flat tetrahedra over the levels, "") of :func:`extrapolated_reference`, or (nan, nan, the reason)
    where the grasp has no converged value: its closing axis misses the surface (the size field is centred where it
    meets it), or gmsh cannot mesh the surface cut along the pads' outline."""
    try:
        g, flat = extrapolated_reference(surface, grasp, squeeze, nu, cache_dir)
    except ValueError as exc:
        return float("nan"), float("nan"), str(exc)
    return g, float(sum(flat)), ""


def converged_grasp_errors(surface, true_grasp, estimates: dict, squeeze, nu: float = 0.3, cache_dir="default") -> dict:
    """g∞ (N/Pa, :func:`reference_or_failure`) at the true grasp and at each of ``estimates`` ({name: Grasp}), and
    each estimate's error in E when F = E·g∞(true) is divided by g∞(estimate): 100·(g∞(true)/g∞(estimate) − 1) (%).
    Returns {"g_inf_true_n_per_pa", "g_inf_<name>_n_per_pa", "<name>_error_pct", "flat_tets_<name>" (over the
    levels), "failed"}: a grasp without a converged value gives NaN, its reason in "failed" ("true: …; <name>: …"; a
    reason's own "; " written ", ", so the parts split on "; ")."""
    if "true" in estimates:
        raise ValueError('converged_grasp_errors: "true" names the true grasp; give the estimates other names')
    g_true, _, fail_true = reference_or_failure(surface, true_grasp, squeeze, nu, cache_dir)
    row, failed = {"g_inf_true_n_per_pa": g_true}, [f"true: {fail_true.replace('; ', ', ')}"] if fail_true else []
    for name, grasp in estimates.items():
        g, flat, fail = reference_or_failure(surface, grasp, squeeze, nu, cache_dir)
        row.update({f"g_inf_{name}_n_per_pa": g, f"{name}_error_pct": 100 * (g_true / g - 1), f"flat_tets_{name}": flat})
        failed += [f"{name}: {fail.replace('; ', ', ')}"] if fail else []
    return {**row, "failed": "; ".join(failed)}


def extrapolated_force_per_pa(surface, grasp, squeeze, nu: float = 0.3, cache_dir="default") -> float:
    """g∞ (N/Pa) of :func:`extrapolated_reference`, cached the same way."""
    return extrapolated_reference(surface, grasp, squeeze, nu, cache_dir)[0]


@dataclass
class RefinementStudy:
    """g = F/E (N/Pa) of one grasp on a sequence of meshes graded around its contacts, finest last, and what the
    sequence says (:class:`Richardson`; None for fewer than three levels). ``rows``: one dict per level (scale,
    size_near_m, n_tets, g_n_per_pa, seconds, flat_tets)."""

    rows: list
    estimate: Richardson | None

    def sizes_and_values(self) -> tuple[list, list]:
        """The levels' sizes near the contacts (m) and their g (N/Pa), coarsest first."""
        return [r["size_near_m"] for r in self.rows], [r["g_n_per_pa"] for r in self.rows]

    def relative_error(self, g_n_per_pa: float) -> float:
        """(g − g∞)/g∞ of a force per pascal on another mesh (the dataset's, say); ValueError without an estimate
        (fewer than three levels)."""
        if self.estimate is None:
            raise ValueError("this study has fewer than three levels: no extrapolated value to compare with")
        return self.estimate.relative_error(g_n_per_pa)


def _check_order(order) -> int:
    if order not in (1, 2):
        raise ValueError(f"element order must be 1 (linear tetrahedra) or 2 (ten-node), got {order!r}")
    return order


def with_order(mesh, order: int):
    """``mesh`` (a :class:`ymlab.meshes.TetMesh`) with linear (``order`` 1) or ten-node (2) tetrahedra."""
    return mesh if _check_order(order) == 1 else mesh.quadratic()


def level_mesher(surface, grasp, pads=None, conform: bool = True, mesher=None, crease_deg: float | None = CREASE_DEG):
    """``mesh(level)``: the tetrahedral mesh of ``surface`` for a :class:`ymlab.meshes.SizeField` ``level``, by
    ``mesher(surface, size_field)`` (default gmsh, :func:`ymlab.meshes.gmsh_tetrahedralize`); with ``conform``, of the
    surface cut along the grasp's pads' outline (and its edges sharper than ``crease_deg``) and meshed in its patches
    (:func:`pad_patches`), cut once for all levels. What :func:`refinement_study` and :func:`extrapolated_squeeze`
    mesh each level with."""
    from .gripper import PadGeometry
    from .meshes import gmsh_tetrahedralize

    mesher = mesher or gmsh_tetrahedralize
    if not conform:
        return lambda level: mesher(surface, level)
    cut, patches = pad_patches(surface, grasp, pads or PadGeometry(), crease_deg)
    return lambda level: mesher(cut, level, patches=patches)


def flat_tet_counts(surface, grasp, base, scales, pads=None, conform: bool = True, rel_volume: float = 1e-9,
                    crease_deg: float | None = CREASE_DEG) -> list[dict]:
    """Meshing only, no squeeze: for each of ``scales``, the mesh that :func:`refinement_study` squeezes at that
    scale of ``base`` (re-centred on the grasp's contacts; with ``base`` = :func:`grasp_size_field`'s at scales 1 and
    1/√2, :func:`extrapolated_squeeze`'s two levels), as a row of scale, size_near_m (m), n_tets, flat_tets
    (:meth:`ymlab.meshes.TetMesh.flat_tets` at ``rel_volume``), the smallest volume over the median one, and
    ``error``: gmsh's message where it could not mesh the level (counts NaN). Tells whether a value made before
    flat tetrahedra were left out (``EXTRAPOLATION_VERSION`` 1) can have carried one: where every level has none,
    the code of today makes the same meshes and the same value (``crease_deg`` None: the patches such a value was
    made with, on a surface with creases)."""
    from .gripper import PadGeometry

    pads = pads or PadGeometry()
    mesh_level = level_mesher(surface, grasp, pads, conform, crease_deg=crease_deg)
    field = dataclasses.replace(base, points_m=tuple(map(tuple, grasp_contacts_m(surface, grasp))))
    rows = []
    for scale in scales:
        level = field.scaled(scale)
        row = dict(scale=float(scale), size_near_m=level.size_near_m, n_tets=np.nan, flat_tets=np.nan, min_over_median_volume=np.nan, error="")
        mesh, row["error"] = gmsh_mesh_or_error(mesh_level, level)
        if mesh is not None:
            v = mesh.volumes
            row.update(n_tets=mesh.n_tets, flat_tets=len(mesh.flat_tets(rel_volume)), min_over_median_volume=float(v.min() / np.median(v)))
        rows.append(row)
    return rows


def refinement_study(surface, grasp, squeeze_m: float, base, levels: int = 4, ratio: float = math.sqrt(2.0), nu: float = 0.3,
                     friction: float = 0.7, pads=None, mesher=None, progress=None, first_level: int = 0, contact: str = "node",
                     conform: bool = False, order: int = 1, crease_deg: float | None = CREASE_DEG) -> RefinementStudy:
    """Squeeze ``grasp`` by ``squeeze_m`` (m) on ``levels`` gmsh meshes of ``surface`` whose size field is ``base``
    (a :class:`ymlab.meshes.SizeField`, re-centred on the grasp's contacts) scaled by 1, 1/ratio, 1/ratio², …,
    and extrapolate g = F/E (N/Pa) from three levels or more; ``first_level`` skips the coarsest. ``mesher(surface, size_field)`` defaults to gmsh
    (:func:`ymlab.meshes.gmsh_tetrahedralize`); ``progress(row)`` is called after each level; ``contact``: "node" or
    "mortar" (:func:`ymlab.fem.pad_contact_points`); with ``conform`` every level follows the pads' outline (the surface
    cut along :func:`pad_outline_planes`, meshed in patches by ``mesher(surface, size_field, patches=…)``); ``order`` 2
    squeezes each level's ten-node tetrahedra (:meth:`ymlab.meshes.TetMesh.quadratic`, node contact only). Flat
    tetrahedra are left out of each level (:meth:`ymlab.meshes.TetMesh.without_flat_tets`; counted in ``flat_tets``).
    ``crease_deg``: :func:`pad_patches`'s with ``conform`` (None: the recipe of studies/convergence's committed run)."""
    import time

    from .fem import CONTACTS, Material, squeeze
    from .gripper import PadGeometry

    if contact not in CONTACTS:
        raise ValueError(f"contact must be one of {CONTACTS}, got {contact!r}")
    pads = pads or PadGeometry()
    mesh_level = level_mesher(surface, grasp, pads, conform, mesher, crease_deg)
    field = dataclasses.replace(base, points_m=tuple(map(tuple, grasp_contacts_m(surface, grasp))))
    E = 1e5
    rows = []
    if levels < 1:
        raise ValueError(f"a refinement study needs at least one level, got {levels}")
    for k in range(first_level, first_level + levels):
        scale = ratio ** -k
        level = field.scaled(scale)
        t = time.perf_counter()
        linear = mesh_level(level)
        clean = linear.without_flat_tets()
        flat = linear.n_tets - clean.n_tets
        mesh = with_order(clean, order)
        r = squeeze(mesh, squeeze_m=squeeze_m, material=Material(E, nu), pads=pads, friction=friction, contact=contact, **grasp.squeeze_args())
        rows.append(dict(scale=scale, size_near_m=level.size_near_m, n_tets=mesh.n_tets, g_n_per_pa=r.force_n / E,
                         seconds=time.perf_counter() - t, flat_tets=flat))
        if progress:
            progress(rows[-1])
    if len(rows) < 3:
        return RefinementStudy(rows, None)
    return RefinementStudy(rows, richardson([row["size_near_m"] for row in rows], [row["g_n_per_pa"] for row in rows]))


def mesh_bias_table(name: str, surface, mesh, grasps, squeeze_m: float, base, levels: int = 4, friction: float = 0.7,
                    neohookean: bool = False, progress=None, first_level: int = 0, contact: str = "node", conform: bool = False,
                    order: int = 1):
    """One row per grasp: g = F/E (N/Pa) on ``mesh`` (the dataset's, say) and on each level of
    :func:`refinement_study`, the extrapolation, and ``mesh / finest`` and ``mesh / extrapolated``: the factor by
    which ``mesh`` overstates the force (and a model-based estimate inverting with it understates E); ``seconds_mesh``: the squeeze on ``mesh``. With
    ``neohookean``, also g of the Neo-Hookean solid on ``mesh`` and ``neohookean_over_linear``: the linear model's
    own error at this squeeze (finite strain and rotation), on the same mesh. ``contact`` is the FEM's contact on
    every mesh ("node" or "mortar", :func:`ymlab.fem.pad_contact_points`); ``conform``: the levels follow the pads'
    outline (:func:`refinement_study`); ``order`` 2: ten-node tetrahedra on ``mesh`` and on every level (:func:`with_order`)."""
    import time

    import pandas as pd

    from .fem import Material, squeeze

    rows = []
    mesh = with_order(mesh, order)
    for grasp in grasps:
        t = time.perf_counter()
        on_mesh = squeeze(mesh, squeeze_m=squeeze_m, material=Material(1e5, 0.3), friction=friction, contact=contact,
                          **grasp.squeeze_args()).force_n / 1e5
        seconds_mesh = time.perf_counter() - t
        study = refinement_study(surface, grasp, squeeze_m, base, levels=levels, friction=friction, first_level=first_level, contact=contact,
                                 conform=conform, order=order)
        row = dict(object=name, grasp=grasp.index, g_mesh=on_mesh, n_tets_mesh=mesh.n_tets, seconds_mesh=seconds_mesh)
        for k, level in enumerate(study.rows, start=first_level):
            row[f"g_level{k}"] = level["g_n_per_pa"]
            row[f"n_tets_level{k}"] = level["n_tets"]
            row[f"seconds_level{k}"] = level["seconds"]
            row[f"flat_tets_level{k}"] = level["flat_tets"]
        row["mesh_over_finest"] = on_mesh / study.rows[-1]["g_n_per_pa"]
        if study.estimate is not None:
            est = study.estimate  # the extrapolated value only where the sequence is in its asymptotic range
            row.update(order=est.order, monotone=est.monotone, reliable=est.reliable,
                       g_extrapolated=est.value if est.reliable else float("nan"),
                       mesh_over_extrapolated=on_mesh / est.value if est.reliable else float("nan"))
        if len(study.rows) >= 4:  # the order of the triple before the finest, and monotone over every level
            sizes, values = study.sizes_and_values()
            row.update(order_previous=observed_orders(sizes, values)[-2], monotone_all=monotone_sequence(values))
        if neohookean:
            nh = squeeze(mesh, squeeze_m=squeeze_m, material=Material(1e5, 0.3, "neohookean"), friction=friction, contact=contact,
                         **grasp.squeeze_args())
            row.update(g_neohookean=nh.force_n / 1e5, neohookean_over_linear=nh.force_n / 1e5 / on_mesh)
        rows.append(row)
        if progress:
            progress(row)
    return pd.DataFrame(rows)


def sequence_columns(table, levels: int):
    """Add to a :func:`mesh_bias_table` (or :func:`mesh_bias_cases`) table, in place, what its sequences say against
    the best value of each grasp, ``best`` (g∞ where the extrapolation is reliable, else the finest of ``levels``):
    ``level{k}_over_best``, ``mesh_over_best``, ``last_step`` (the finest level over the one before, − 1) and
    ``finest_three_spread`` (max / min − 1 over the three finest: how much they still move). Returns the table."""
    g = [f"g_level{k}" for k in range(levels)]
    reliable = table.reliable.fillna(False).astype(bool) if "reliable" in table else False
    table["best"] = table.g_extrapolated.where(reliable, table[g[-1]]) if "g_extrapolated" in table else table[g[-1]]
    for k in range(levels):
        table[f"level{k}_over_best"] = table[g[k]] / table.best
    table["last_step"] = table[g[-1]] / table[g[-2]] - 1
    table["finest_three_spread"] = table[g[-3:]].max(axis=1) / table[g[-3:]].min(axis=1) - 1
    table["mesh_over_best"] = table.g_mesh / table.best
    return table


#: Part of every :class:`BiasCase` cache key: raise it when a change to the FEM or to the rows' columns should
#: make cached rows be measured again.
BIAS_CACHE_VERSION = 2  # 2: flat tetrahedra left out of every level; a surface with creases adds them to its key


@dataclass(frozen=True)
class BiasCase:
    """One grasp whose dataset mesh is checked against a refinement sequence: grasp ``index`` of those that
    ``sampler`` (:class:`ymlab.grasps.GraspSamplerConfig`) draws on the built-in object ``name`` (one of the four or
    a family member), and the ``mesher`` of the dataset mesh it is compared with (:func:`ymlab.meshes.object_mesh`)."""

    name: str
    mesher: str
    sampler: object
    index: int = 0

    def key(self, **settings) -> str:
        """A file name that changes with the case and with every setting of the study."""
        import hashlib
        import json

        from .objects import make_object

        if settings.get("conform") and surface_has_creases(make_object(self.name)):  # its patches keep them (CREASE_DEG)
            settings["creases_deg"] = CREASE_DEG
        text = json.dumps(dict(case=dataclasses.asdict(self), version=BIAS_CACHE_VERSION, **settings), sort_keys=True, default=repr)
        return f"{self.name}_{self.mesher}_{self.index}_{hashlib.sha256(text.encode()).hexdigest()[:12]}"


def thesis_and_family_cases(thesis_objects=("banana", "lemon", "orange", "rectangle"), thesis_grasps: int = 3,
                            family_members: int = 10, family_mu: float = 0.3, seed: int = 1) -> list[BiasCase]:
    """Notebook 20's grasps: the first ``thesis_grasps`` of the thesis's sampler (μ 0.01, ``seed``) on each of
    ``thesis_objects`` (fTetWild dataset meshes), then grasp 0 of a broad sampler (``family_mu``, ``seed``, the
    gripper's widest opening) on each of the family dataset's first ``family_members`` (gmsh)."""
    from .configs import SqueezeConfig
    from .configs import family_dataset_config, max_grasp_width_m
    from .grasps import GraspSamplerConfig

    thesis = GraspSamplerConfig(n_grasps=thesis_grasps, seed=seed)
    family = GraspSamplerConfig(n_grasps=1, mu=family_mu, seed=seed, max_width_m=max_grasp_width_m(SqueezeConfig()))
    members = list(family_dataset_config(family_members).objects) if family_members else []
    return ([BiasCase(name, "ftetwild", thesis, k) for name in thesis_objects for k in range(thesis_grasps)]
            + [BiasCase(name, "gmsh", family, 0) for name in members])


def _bias_case_row(case: BiasCase, squeeze_m: float, base, levels: int, friction: float, first_level: int, contact: str = "node",
                   conform: bool = False, order: int = 1) -> dict:
    """:func:`mesh_bias_table`'s row for one :class:`BiasCase`, with the case's mesher and sampler seed."""
    from .grasps import sample_grasps
    from .meshes import object_mesh
    from .objects import make_object
    from .threads import blas_threads

    with blas_threads():
        surface = make_object(case.name)
        grasps = sample_grasps(surface, case.name, case.sampler)
        if case.index >= len(grasps):
            raise ValueError(f"{case.name}: the sampler drew {len(grasps)} grasps, so there is no grasp {case.index}")
        table = mesh_bias_table(case.name, surface, object_mesh(case.name, mesher=case.mesher), [grasps[case.index]], squeeze_m, base,
                                levels=levels, friction=friction, first_level=first_level, contact=contact, conform=conform, order=order)
    row = table.iloc[0].to_dict()
    row.update(mesher=case.mesher, sampler_mu=case.sampler.mu, sampler_seed=case.sampler.seed, contact=contact, conform=conform,
               element_order=order)
    return {k: (v.item() if hasattr(v, "item") else v) for k, v in row.items()}


def mesh_bias_cases(cases, squeeze_m: float, base, levels: int = 4, friction: float = 0.7, first_level: int = 0, cache_dir=None,
                    workers: int = 1, progress: bool = True, contact: str = "node", conform: bool = False, order: int = 1):
    """:func:`mesh_bias_table` over many :class:`BiasCase` grasps, one row each in the order given, on ``workers``
    processes (one BLAS thread each). With ``cache_dir``, each row is written there as it finishes (JSON, keyed by
    the case and the study's settings) and read back on a later call, so an interrupted study loses at most the
    grasps in progress. A case that raises does not stop the others; the error names every failed case. A worker
    that is killed (out of memory, say) breaks the pool, and every case not yet finished is named as failed.
    ``contact``, ``conform`` and ``order``: as in :func:`mesh_bias_table`."""
    import json
    import multiprocessing as mp
    import os
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from pathlib import Path

    import pandas as pd
    from tqdm.auto import tqdm

    from .files import atomic_path
    from .threads import die_with_parent

    from .fem import CONTACTS

    cases = list(cases)
    if not cases:
        raise ValueError("mesh_bias_cases needs at least one case")
    if contact not in CONTACTS:
        raise ValueError(f"contact must be one of {CONTACTS}, got {contact!r}")
    _check_order(order)
    settings = dict(squeeze_m=squeeze_m, base=base, levels=levels, friction=friction, first_level=first_level)
    if contact != "node":  # node contact's rows on plain meshes keep the keys they were cached under
        settings["contact"] = contact
    if conform:
        settings["conform"] = True
    if order != 1:
        settings["order"] = order
    paths = [Path(cache_dir) / f"{c.key(**settings)}.json" if cache_dir else None for c in cases]
    rows = [json.loads(p.read_text()) if p is not None and p.exists() else None for p in paths]
    todo = [k for k, r in enumerate(rows) if r is None]
    if cache_dir:
        Path(cache_dir).mkdir(parents=True, exist_ok=True)
    bar = tqdm(total=len(cases), initial=len(cases) - len(todo), unit="grasp", desc="refinement studies", disable=not progress)

    def done(k, row):
        rows[k] = row
        if paths[k] is not None:
            with atomic_path(paths[k]) as tmp:
                Path(tmp).write_text(json.dumps(row))
        bar.update(1)

    args = (squeeze_m, base, levels, friction, first_level, contact, conform, order)
    failed = {}  # case label -> the error; the other cases still finish and are cached

    def attempt(k, get_row):
        try:
            done(k, get_row())
        except Exception as exc:  # noqa: BLE001 - reported below with the case's name
            failed[f"{cases[k].name} grasp {cases[k].index}"] = f"{type(exc).__name__}: {exc}"
            bar.write(f"{cases[k].name} grasp {cases[k].index} failed: {exc}")

    try:
        if workers > 1 and len(todo) > 1:
            ex = ProcessPoolExecutor(min(workers, len(todo)), mp_context=mp.get_context("spawn"), initializer=die_with_parent,
                                     initargs=(os.getpid(),))
            try:
                futures = {ex.submit(_bias_case_row, cases[k], *args): k for k in todo}
                for f in as_completed(futures):
                    attempt(futures[f], f.result)  # a worker killed (for memory, say) breaks the pool: every case left fails
            finally:
                ex.shutdown(wait=False, cancel_futures=True)  # an interrupt does not wait for the cases still queued
        else:
            for k in todo:
                attempt(k, lambda k=k: _bias_case_row(cases[k], *args))
    finally:
        bar.close()
    if failed:
        kept = f"the others are cached in {cache_dir}" if cache_dir else "the others' rows are not kept: pass cache_dir to keep them"
        raise RuntimeError(f"{len(failed)} of {len(cases)} refinement studies failed ({kept}): "
                           + "; ".join(f"{name}: {why}" for name, why in failed.items()))
    return pd.DataFrame(rows)
