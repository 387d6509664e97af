"""Quasi-static FEM squeeze of a free soft object between two rigid, thin, finite pads.

Material: homogeneous isotropic linear elasticity on linear tetrahedra (the thesis's material), or the
compressible Neo-Hookean solid W = μ/2 (I₁ − 3 − 2 ln J) + λ/2 (ln J)² at finite strain.

Contact: the pads' faces are planes perpendicular to the closing vector c, limited to a rectangle around the
grasp axis (:class:`ymlab.gripper.PadGeometry`, footprint taken in the reference configuration). Pad 0 sits at
h₀ and pushes along +c, pad 1 at h₁ pushes along −c; under displacement control each moves by half the squeeze
over ``n_steps`` load steps. Non-penetration n·(X + u) ≥ n·h is exact (primal–dual active set with Lagrange
multipliers; no penalty). Coulomb friction with coefficient μ: a contact node sticks to the pad (its tangential
displacement over the step is zero) while |f_t| ≤ μ f_n, and slips with f_t = −μ f_n s along its slip
direction s otherwise; ``friction=math.inf`` gives bonded pads. The object is otherwise free (gravity 0):
rigid motions that no active constraint blocks are removed by constraints that carry no force.

Where the contact patch reaches a pad's edge (a 10 mm pad on a curved object under a few mm), the force follows
the footprint: node contact presses the surface nodes inside the rectangle, so its footprint stops short of the
edges by up to an element unless the mesh has nodes on the outline (:func:`ymlab.references.pad_conforming_mesh`).
``contact="mortar"`` imposes instead one weighted gap per node over the exact rectangle (:func:`pad_contact_points`).

For the linear model the stiffness is condensed onto the nodes that come into contact, as they come, using
columns of the flexibility of a statically determinate (3-2-1) support from one sparse factorisation: the contact
iterations and all load steps reuse it. The Neo-Hookean model condenses its tangent onto a band of candidate
nodes at every Newton iteration.

Physics worth knowing (and tested): with gravity 0, displacement control and an energy proportional to E,
the displacement field does not depend on E and every force is proportional to E; within a fixed contact set
the linear solution is linear in the squeeze.
"""
from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .configs import check_nu
from .gripper import PadGeometry, grasp_frame
from .meshes import TetMesh
from .threads import limited_blas

MODELS = ("linear", "neohookean")


@dataclass(frozen=True)
class Material:
    """Isotropic elastic material: Young's modulus ``E_pa`` (Pa), Poisson's ratio ``nu``, ``model``."""

    E_pa: float
    nu: float = 0.3
    model: str = "linear"

    def __post_init__(self):
        if not (np.isfinite(self.E_pa) and self.E_pa > 0):
            raise ValueError(f"Young's modulus must be positive and finite, got E = {self.E_pa} Pa")
        check_nu(self.nu)
        if self.model not in MODELS:
            raise ValueError(f"unknown material model {self.model!r}; choose one of {MODELS}")

    @property
    def lame(self) -> tuple[float, float]:
        """Lamé parameters (λ, μ) in Pa: μ = E / 2(1+ν), λ = Eν / (1+ν)(1−2ν)."""
        E, nu = self.E_pa, self.nu
        return E * nu / ((1 + nu) * (1 - 2 * nu)), E / (2 * (1 + nu))


# --------------------------------------------------------------------------------------------- Hooke's law
def hooke_strain(stress: np.ndarray, E_pa: float, nu: float) -> np.ndarray:
    """Strain of an isotropic solid (thesis Eq. 2.2): ε = [(1 + ν) σ − ν tr(σ) I] / E, stress in Pa."""
    stress = np.asarray(stress, float)
    return ((1 + nu) * stress - nu * np.trace(stress) * np.eye(3)) / E_pa


def hooke_stress(strain: np.ndarray, E_pa: float, nu: float) -> np.ndarray:
    """Stress (Pa) of an isotropic solid: σ = λ tr(ε) I + 2 μ ε, the inverse of :func:`hooke_strain`."""
    lam, mu = Material(E_pa, nu).lame
    strain = np.asarray(strain, float)
    return lam * np.trace(strain) * np.eye(3) + 2 * mu * strain


def block_young_modulus(force_n: float, length_m: float, area_m2: float, shortening_m: float) -> float:
    """Young's modulus (Pa) from a block compression (thesis Eq. 2.4 in 3-D): E = F y / (A Δy)."""
    return force_n * length_m / (area_m2 * shortening_m)


# --------------------------------------------------------------------------------------------- assembly
def shape_gradients(mesh: TetMesh) -> np.ndarray:
    """Gradients ∇N_a (M, 4, 3) of the four linear shape functions of every tetrahedron (1/m)."""
    x = mesh.nodes[mesh.tets]
    Dm = np.transpose(x[:, 1:] - x[:, :1], (0, 2, 1))  # columns x_a - x_0
    inv = np.linalg.inv(Dm)  # rows are ∇N_1..∇N_3
    return np.concatenate([-inv.sum(axis=1, keepdims=True), inv], axis=1)


#: The four-point rule on a tetrahedron, exact for polynomials of degree 2: barycentric coordinates (4, 4) of its
#: points, weight 1/4 of the volume each.
TET_GAUSS_4 = np.full((4, 4), 0.1381966011250105) + np.eye(4) * (0.5854101966249685 - 0.1381966011250105)


def quadratic_shape_gradients(G: np.ndarray, barycentric) -> np.ndarray:
    """Gradients ∇N_a (M, 10, 3) of a ten-node tetrahedron's shape functions (1/m) at the point with barycentric
    coordinates L (4,): ∇N_i = (4 L_i − 1) ∇L_i at a corner, ∇N_ij = 4 (L_i ∇L_j + L_j ∇L_i) at an edge
    (:class:`ymlab.meshes.QuadraticTetMesh`), from the corners' linear gradients G = ∇L (M, 4, 3), constant on a
    tetrahedron (:func:`shape_gradients` of the corner mesh)."""
    from .meshes import TET10_EDGES

    L = np.asarray(barycentric, float)
    i, j = TET10_EDGES[:, 0], TET10_EDGES[:, 1]
    corner = (4 * L[None, :, None] - 1) * G
    edge = 4 * (L[i][None, :, None] * G[:, j] + L[j][None, :, None] * G[:, i])
    return np.concatenate([corner, edge], axis=1)


def _scatter(mesh: TetMesh, Ke: np.ndarray) -> sp.csr_matrix:
    """Assemble element matrices (M, k, 3, k, 3) of k-node elements into a sparse (3N, 3N) matrix."""
    k = mesh.tets.shape[1]
    dofs = (3 * mesh.tets[:, :, None] + np.arange(3)).reshape(-1, 3 * k)
    rows = np.repeat(dofs, 3 * k, axis=1).ravel()
    cols = np.tile(dofs, (1, 3 * k)).ravel()
    n = 3 * mesh.n_nodes
    return sp.csr_matrix((Ke.reshape(-1), (rows, cols)), shape=(n, n))


def _elasticity_integrand(G: np.ndarray, lam: float, mu: float) -> np.ndarray:
    """λ ∂_i N_a ∂_j N_b + μ ∂_j N_a ∂_i N_b + μ δ_ij ∇N_a·∇N_b (M, k, 3, k, 3) from gradients G (M, k, 3)."""
    Ke = lam * np.einsum("eai,ebj->eaibj", G, G) + mu * np.einsum("eaj,ebi->eaibj", G, G)
    Ke += mu * np.einsum("eak,ebk,ij->eaibj", G, G, np.eye(3))
    return Ke


def linear_stiffness(mesh, material: Material) -> sp.csr_matrix:
    """Stiffness of linear elasticity: K_aibj = Σ_e ∫ (λ ∂_i N_a ∂_j N_b + μ ∂_j N_a ∂_i N_b + μ δ_ij ∇N_a·∇N_b) dV.

    Linear tetrahedra (a :class:`TetMesh`): the integrand is constant, times the volume V. Ten-node tetrahedra
    (:class:`ymlab.meshes.QuadraticTetMesh`): it is quadratic, integrated exactly by :data:`TET_GAUSS_4`."""
    lam, mu = material.lame
    V = mesh.volumes[:, None, None, None, None]
    if mesh.order == 1:
        return _scatter(mesh, V * _elasticity_integrand(shape_gradients(mesh), lam, mu))
    G = shape_gradients(mesh.linear)
    Ke = np.zeros((mesh.n_tets, 10, 3, 10, 3))
    for L in TET_GAUSS_4:
        Ke += _elasticity_integrand(quadratic_shape_gradients(G, L), lam, mu)
    Ke *= V / 4
    return _scatter(mesh, Ke)


def neohookean_force_and_tangent(mesh: TetMesh, material: Material, u: np.ndarray, G=None):
    """Internal force f (3N,) in N and tangent stiffness K (3N, 3N) of the compressible Neo-Hookean solid.

    P = μ (F − F⁻ᵀ) + λ ln J F⁻ᵀ,  f_ai = Σ_e V P_iJ ∂_J N_a,
    A_iJkL = μ δ_ik δ_JL + (μ − λ ln J) F⁻ᵀ_iL F⁻ᵀ_kJ + λ F⁻ᵀ_iJ F⁻ᵀ_kL.
    """
    lam, mu = material.lame
    G = shape_gradients(mesh) if G is None else G
    ue = u.reshape(-1, 3)[mesh.tets]  # (M, 4, 3)
    F = np.eye(3) + np.einsum("eai,eaJ->eiJ", ue, G)
    J = np.linalg.det(F)
    if (J <= 0).any():
        raise RuntimeError(f"{int((J <= 0).sum())} elements inverted (J <= 0): squeeze too large for the mesh")
    Finv_T = np.transpose(np.linalg.inv(F), (0, 2, 1))
    lnJ = np.log(J)[:, None, None]
    P = mu * (F - Finv_T) + lam * lnJ * Finv_T
    V = mesh.volumes
    fe = V[:, None, None] * np.einsum("eiJ,eaJ->eai", P, G)
    f = np.zeros(3 * mesh.n_nodes)
    np.add.at(f, (3 * mesh.tets[:, :, None] + np.arange(3)).ravel(), fe.ravel())
    A = mu * np.einsum("ik,JL->iJkL", np.eye(3), np.eye(3))[None]
    A = A + (mu - lam * lnJ[..., None, None]) * np.einsum("eiL,ekJ->eiJkL", Finv_T, Finv_T)
    A = A + lam * np.einsum("eiJ,ekL->eiJkL", Finv_T, Finv_T)
    Ke = V[:, None, None, None, None] * np.einsum("eiJkL,eaJ,ebL->eaibk", A, G, G)
    return f, _scatter(mesh, Ke)


def uniaxial_neohookean_stress(stretch: float, material: Material) -> float:
    """First Piola stress P₁₁ (Pa) of the Neo-Hookean solid in uniaxial stress at axial stretch ``stretch``.

    Deformation F = diag(λ₁, λ_t, λ_t) with the lateral stretch λ_t from the traction-free condition
    μ (λ_t − 1/λ_t) + λ ln(λ₁ λ_t²) / λ_t = 0 (solved by Brent's method).
    """
    from scipy.optimize import brentq

    lam, mu = material.lame
    lateral = lambda t: mu * (t - 1 / t) + lam * math.log(stretch * t * t) / t  # noqa: E731
    lt = brentq(lateral, 1e-3, 1e3, xtol=1e-15, rtol=1e-15)
    J = stretch * lt * lt
    return mu * (stretch - 1 / stretch) + lam * math.log(J) / stretch


# --------------------------------------------------------------------------------------------- results
@dataclass
class SqueezeStep:
    """State at the end of one load step. Forces in N, lengths in m.

    ``normal_force_n[k]`` is the magnitude of pad k's normal force on the object and ``tangential_force_n[k]``
    the vector sum of its tangential (friction) forces; ``contact_nodes[k]`` are the node indices touching pad
    k, ``contact_forces_n[k]`` their force vectors on the object and ``sticking[k]`` whether each sticks. With
    mortar contact they are the nodes that share the forces of pad k's contact points (some just outside the
    rectangle), and a node sticks unless a slipping point moves it.
    """

    gap_m: float
    pad_positions_m: np.ndarray
    normal_force_n: np.ndarray
    tangential_force_n: np.ndarray
    displacement_m: np.ndarray
    contact_nodes: list
    contact_forces_n: list
    sticking: list
    rigid_reaction: float = 0.0
    iterations: int = 0
    friction_band: float = 0.0  # stick/slip switching band the contact solve needed (0: exact; see _ContactSet.solve)
    halvings: int = 0  # how often the load step was split in halves (MAX_STEP_HALVINGS at most; linear elasticity)


@dataclass
class FEMSqueezeResult:
    """A quasi-static squeeze: the inputs and one :class:`SqueezeStep` per load step."""

    mesh: TetMesh
    material: Material
    pads: PadGeometry
    center_m: np.ndarray
    frame: np.ndarray  # rows: closing c, approach a, b
    friction: float
    squeeze_m: float
    initial_gap_m: float
    steps: list = field(default_factory=list)
    initial_pad_positions_m: np.ndarray = field(default_factory=lambda: np.zeros(2))  # h0, h1 along c
    seconds: float = 0.0

    @property
    def gaps_m(self) -> np.ndarray:
        """Distance between the pad faces after each step (m)."""
        return np.array([s.gap_m for s in self.steps])

    @property
    def normal_forces_n(self) -> np.ndarray:
        """(n_steps, 2) normal force of each pad (N)."""
        return np.array([s.normal_force_n for s in self.steps])

    @property
    def force_n(self) -> float:
        """Mean of the two pads' normal forces at the final step (N), as the thesis reports it."""
        return float(self.steps[-1].normal_force_n.mean())

    def deformed_surface(self, step: int = -1):
        """The deformed boundary (trimesh) at a load step."""
        return self.mesh.surface(self.steps[step].displacement_m)

    def rotation_rad(self, step: int = -1) -> float:
        """How far the object turns in the pads by a load step: |ω| (rad) of :func:`mean_rotation` (for the
        Neo-Hookean model, whose displacements are finite, the skew part of the mean gradient: about sin θ)."""
        return float(np.linalg.norm(mean_rotation(self.mesh, self.steps[step].displacement_m)))

    def rotation_error_m(self, step: int = -1) -> float:
        """An upper estimate of how far the linear model's kinematics misplaces the object under its turn:
        ω² R / 2 (m), R the largest distance of a node from the volume centroid. Linear kinematics follows a
        rotation ω only to first order: u = ω × x moves a point R from the axis off its circle by about ω² R / 2.
        The Neo-Hookean model's kinematics is exact (0 here)."""
        if self.material.model != "linear":
            return 0.0
        corners = self.mesh.nodes[self.mesh.tets[:, :4]].mean(axis=1)
        centroid = self.mesh.volumes @ corners / self.mesh.volumes.sum()
        radius = float(np.linalg.norm(self.mesh.nodes - centroid, axis=1).max())
        return 0.5 * self.rotation_rad(step) ** 2 * radius


def mean_rotation(mesh, displacement_m) -> np.ndarray:
    """The volume average of the infinitesimal rotation of a displacement field u (m, (N, 3) or 3N) on a four- or
    ten-node tetrahedral mesh: ω = (1/2V) ∫ curl u dV (rad, a 3-vector), the body's rigid turn. Exact for both
    orders, from ∫ ∇u dV = Σ_a u_a ⊗ ∫ ∇N_a dV per element: V ∇L_a at a four-node element's corner a; 0 at a
    ten-node element's corner and V (∇L_i + ∇L_j) at its edge node ij (L: barycentric coordinates)."""
    from .meshes import TET10_EDGES

    u = np.asarray(displacement_m, float).reshape(-1, 3)
    if len(u) != mesh.n_nodes:
        raise ValueError(f"a displacement per node is needed: {len(u)} for {mesh.n_nodes} nodes")
    corners = mesh.tets[:, :4]
    grad = shape_gradients(getattr(mesh, "linear", mesh))  # (M, 4, 3): ∇L_0 … ∇L_3 of the corner tetrahedra
    vol = mesh.volumes
    if mesh.tets.shape[1] == 4:
        H = np.einsum("m,map,maq->pq", vol, u[corners], grad)
    else:
        edge_grad = grad[:, TET10_EDGES[:, 0]] + grad[:, TET10_EDGES[:, 1]]  # (M, 6, 3)
        H = np.einsum("m,map,maq->pq", vol, u[mesh.tets[:, 4:]], edge_grad)
    H /= vol.sum()  # mean ∂u_p/∂x_q
    return 0.5 * np.array([H[2, 1] - H[1, 2], H[0, 2] - H[2, 0], H[1, 0] - H[0, 1]])


# --------------------------------------------------------------------------------------------- contact
CONTACT_BANDS = ((1e-8, 1e-8), (1e-6, 1e-6), (1e-4, 1e-4), (1e-2, 1e-4))
"""Relative switching bands (stick/slip, in/out of contact) tried, in order, when the exact active set cycles.

The last widens the friction cone alone to 1 %: at ν near 1/2 and μ = 0.7 a node can find no consistent state
within a load step (sticking it lies 0.6 % outside the cone; slipping, its slip reverses), a known gap in the
existence of incremental solutions of quasi-static Coulomb contact. Where that band fails too, a linear
squeeze splits the load step in halves (:data:`MAX_STEP_HALVINGS`; the Neo-Hookean path does not)."""


MAX_STEP_HALVINGS = 3
"""How often a linear squeeze's load step whose contact iteration fails (every band of :data:`CONTACT_BANDS`) is
split in halves, each solved in turn; after that, :class:`ContactConvergenceError`. Friction makes the result
depend slightly on the path, so a split step can differ from an unsplit one by the size of a load step's slip."""

#: Where a linear squeeze's load step fails even when halved, it retains every node within this fraction of the
#: squeeze of a pad and solves the step again (once per squeeze). With one node touching each pad, on a line
#: oblique to the pads by more than the friction angle (a capsule's side lying along the pads), no stick/slip
#: state is in equilibrium: the body turns onto nodes the solve did not retain. Retaining nodes changes no
#: solution (the condensation is exact and a retained node is free until it touches), only whether the iteration
#: can find it. 0: never.
NEAR_PAD_MARGIN_R = 0.5


class ContactConvergenceError(RuntimeError):
    """The contact active set did not converge; ``iterations`` is the count spent, ``context`` where it failed."""

    def __init__(self, message: str, iterations: int = 0, context: dict | None = None):
        super().__init__(message)
        self.iterations = iterations
        self.context = dict(context or {})

    def __str__(self):
        base = super().__str__()
        if not self.context:
            return base
        where = ", ".join(f"{k} {v}" for k, v in self.context.items())
        return f"{base} ({where})"


def _rigid_modes(y: np.ndarray) -> np.ndarray:
    """Six rigid-body modes (3n, 6) of points y (n, 3): translations, then rotations scaled by 1/size."""
    centre = y.mean(axis=0)
    size = max(np.ptp(y, axis=0).max(), 1e-12)
    R = np.zeros((len(y), 3, 6))
    for k in range(3):
        R[:, k, k] = 1.0
        e = np.zeros(3)
        e[k] = 1.0
        R[:, :, 3 + k] = np.cross(e, y - centre) / size
    return R.reshape(-1, 6)


class NodeStatus(IntEnum):
    """Contact state of a retained node."""

    FREE = 0
    STICK = 1
    SLIP = 2


@dataclass
class _Linearised:
    """One iteration's constraint system: active contact points, their rows and the solution of the KKT system."""

    act: np.ndarray  # active point indices
    stick: np.ndarray  # active points that stick (anchored tangentially)
    slip: np.ndarray  # mask over ``act``: slipping
    nrm: np.ndarray  # (len(act), 3) pad normals of the active nodes
    G: np.ndarray  # (m, 3n) constraint rows: normal gaps, then two tangents per sticking node
    F: np.ndarray  # (m, 3n) directions of the constraint forces (slip nodes: n − μ s)
    target: np.ndarray  # (m,) the constraint values to reach (m)
    du: np.ndarray | None = None  # (n, 3) the displacement increment (m)
    lam: np.ndarray | None = None  # (m,) multipliers: normal forces, then sticking tangential forces (N)
    scale: float = 1.0  # force scale of this system, for relative tolerances (N)


class _ContactSet:
    """Active-set state of the retained contact points and the solver of one linearised contact problem.

    A contact point p moves with the retained nodes j as u_p = Σ_j P[p, j] u_j (rows of P sum to 1): with node
    contact P is the identity; with mortar contact row p is node p's weighted average over the pad
    (:func:`pad_contact_points`). Its constraint force acts on the nodes as P[p, j] times the point's force."""

    def __init__(self, X, pad_of, frame, friction, length_scale, P=None):
        self.X = X  # (n, 3) reference positions of retained nodes
        self.P = np.eye(len(X)) if P is None else np.asarray(P, float)  # (points, n) interpolation weights
        self.Xp = self.P @ X  # (points, 3) reference positions of the contact points
        self.pad_of = pad_of  # per point: -1: cannot touch, 0 / 1: may touch that pad
        c = frame[0]
        self.normals = np.stack([c, -c])
        self.tangents = frame[1:]
        self.mu = friction
        n = len(pad_of)
        self.status = np.zeros(n, int)  # NodeStatus of every retained point
        self.slip_dir = np.zeros((n, 3))
        self.anchor = np.zeros((n, 3))
        self.tol_gap = 1e-12 * length_scale
        self.force = np.zeros((n, 3))
        self.lam_n = np.zeros(n)
        self.slip_w = np.zeros(n)  # |tangential slip| of the last iterate (m)
        self.length_scale = length_scale
        self.rigid_reaction = 0.0
        self.band = 0.0
        self._rotated = None  # (S, signs, S in the nodes' bases) of the last reduced KKT solve

    def start_step(self, u):
        self.anchor = self.P @ u

    def snapshot(self) -> dict:
        """The active-set state, to :meth:`restore` after a failed solve."""
        return {k: np.copy(getattr(self, k)) for k in self._STATE}

    def restore(self, snap: dict) -> None:
        """Back to ``snap``; points retained since it was taken stay retained, inactive, with their anchors."""
        n0 = len(snap["status"])
        for k, v in snap.items():
            if not np.ndim(v):
                setattr(self, k, float(v))
                continue
            now = getattr(self, k)
            tail = now[n0:] if k == "anchor" else np.zeros_like(now[n0:])
            setattr(self, k, np.concatenate([v, tail]))  # a copy: the snapshot stays as it was

    def add(self, X, P, pad_of, u):
        """Retain more nodes (reference positions X) and points (rows P over all retained nodes, new ones last),
        inactive and anchored where the nodes' displacement ``u`` (all retained nodes) puts them."""
        k = len(pad_of)
        self.X = np.vstack([self.X, X])
        self.P = np.vstack([np.hstack([self.P, np.zeros((len(self.P), len(X)))]), P])
        self.Xp = np.vstack([self.Xp, P @ self.X])
        self.pad_of = np.concatenate([self.pad_of, pad_of])
        self.status = np.concatenate([self.status, np.zeros(k, int)])
        self.slip_dir = np.vstack([self.slip_dir, np.zeros((k, 3))])
        self.anchor = np.vstack([self.anchor, P @ u])
        self.force = np.vstack([self.force, np.zeros((k, 3))])
        self.lam_n = np.concatenate([self.lam_n, np.zeros(k)])
        self.slip_w = np.concatenate([self.slip_w, np.zeros(k)])

    def gaps(self, u, pad_offsets):
        """Signed gap of every retained point to its pad (m) for the nodes' displacement u (n, 3); +inf where it
        cannot touch."""
        y = self.Xp + self.P @ u
        g = np.full(len(y), np.inf)
        for k in (0, 1):
            sel = self.pad_of == k
            g[sel] = y[sel] @ self.normals[k] - pad_offsets[k]
        return g

    def node_forces(self, points) -> np.ndarray:
        """(n, 3) the forces of ``points`` (indices or a mask) on the retained nodes (N)."""
        return self.P[points].T @ self.force[points]

    @property
    def has_friction_law(self) -> bool:
        """Finite, positive μ: nodes can both stick and slip (0: no tangential force; inf: bonded)."""
        return bool(np.isfinite(self.mu) and self.mu > 0)

    _STATE = ("status", "slip_dir", "anchor", "force", "lam_n", "slip_w", "rigid_reaction")

    #: Node contact solves the KKT system reduced to the DOFs no constraint fixes (:meth:`_solve_kkt_nodes`, the
    #: same solution to rounding; 5.8 → 0.8 s on a 1.41 mm rectangle squeeze); False: the full system, as mortar
    #: contact always does.
    REDUCED_KKT = True

    def solve(self, S, r, u, pad_offsets, current_modes=False, max_iter=200):
        """Solve S du − Fᵀλ − Q μ = r with active gaps closed, sticking nodes anchored, free modes fixed.

        ``pad_offsets[k]`` is n_k · (a point of pad k's face) (m). Returns du (n, 3) and the number of iterations.

        The exact active-set iteration runs first. A node whose stick force lies on the friction cone (its
        slip w → 0) can make it cycle between stick and slip, the slip direction's Newton update diverging as
        |w| → 0; a node with both gap and force ≈ 0 can cycle in and out of contact. Then the iteration
        restarts from the same state with switching bands, for the pairs in :data:`CONTACT_BANDS`: a sticking
        node slips only once |f_t| > μ f_n (1 + band_t), a node is released only under a tension above band_n ×
        the force scale and enters only past a penetration of band_n × the object's size. The accepted solution
        violates the cone, or the contact conditions, by at most that relative amount, at the nodes that sit
        on the boundary. ``self.band`` records the stick/slip band used (0: exact). Raises
        :class:`ContactConvergenceError` if every band fails.
        """
        saved = self.snapshot()
        bands = CONTACT_BANDS
        total = 0
        for band_t, band_n in ((0.0, 0.0), *bands):
            self.restore(saved)
            try:
                du, it = self._iterate(S, r, u, pad_offsets, current_modes, max_iter, band_t, band_n)
            except ContactConvergenceError as exc:
                total += exc.iterations
                continue
            self.band = band_t
            return du, total + it
        tried = f", nor with switching bands (stick/slip, normal) {', '.join(f'({t:g}, {n:g})' for t, n in bands)}" if bands else ""
        raise ContactConvergenceError(f"contact active set did not converge in {max_iter} iterations{tried}", total)

    def _iterate(self, S, r, u, pad_offsets, current_modes, max_iter, band_t, band_n):
        """The active-set iteration with stick/slip switching band ``band_t`` and normal band ``band_n`` (0: exact)."""
        seen = {}
        for it in range(1, max_iter + 1):
            sys_ = self._linearise(u, pad_offsets)
            Q = self._free_modes(sys_.G, u, current_modes)
            self._solve_kkt(sys_, S, r, u, Q)
            new, new_dir, new_anchor = self._normal_update(sys_, u, pad_offsets, band_n)
            ft = self._friction_update(sys_, u, band_t, new, new_dir)
            new, new_dir = self._settle(sys_, new, new_dir, new_anchor, seen)
            changed = (new != self.status).any() or np.abs(new_dir - self.slip_dir).max(initial=0) > 1e-9
            self.slip_w[(new == NodeStatus.SLIP) & (self.status != NodeStatus.SLIP)] = 0.0
            self.status, self.slip_dir = new, new_dir
            lam_n = sys_.lam[: len(sys_.act)]
            self.lam_n[:] = 0.0
            self.lam_n[sys_.act] = lam_n
            if not changed:
                self.force = np.zeros((len(self.pad_of), 3))
                self.force[sys_.act] = lam_n[:, None] * sys_.nrm + ft
                return sys_.du, it
        raise ContactConvergenceError(f"contact active set did not converge in {max_iter} iterations", max_iter)

    def _linearise(self, u, pad_offsets) -> _Linearised:
        """Constraint rows of the active set: each active point's gap closed, each sticking point anchored."""
        n = len(self.X)
        act = np.flatnonzero(self.status > NodeStatus.FREE)
        g = self.gaps(u, pad_offsets) if len(act) == 0 else None
        if len(act) == 0 and (g <= self.tol_gap).any():
            # start from the points closest to each pad (none while no point touches: mortar's first steps)
            for k in (0, 1):
                sel = np.flatnonzero(self.pad_of == k)
                if len(sel):
                    self.status[sel[np.argmin(g[sel])]] = NodeStatus.STICK
            act = np.flatnonzero(self.status > NodeStatus.FREE)
        stick = act[self.status[act] == NodeStatus.STICK] if self.mu > 0 else act[:0]
        nrm = self.normals[self.pad_of[act]]
        m = len(act) + 2 * len(stick)
        G = np.zeros((m, 3 * n))
        F = np.zeros((m, 3 * n))
        target = np.zeros(m)
        rows = np.arange(len(act))
        W = self.P[act]
        G[rows] = (W[:, :, None] * nrm[:, None, :]).reshape(len(act), 3 * n)
        fdir = nrm.copy()
        slip = self.status[act] == NodeStatus.SLIP
        fdir[slip] -= self.mu * self.slip_dir[act[slip]]
        F[rows] = (W[:, :, None] * fdir[:, None, :]).reshape(len(act), 3 * n)
        y = self.Xp + self.P @ u
        target[rows] = -((y[act] * nrm).sum(1) - pad_offsets[self.pad_of[act]])
        Ws = self.P[stick]
        for t_i, t in enumerate(self.tangents):
            r_t = len(act) + 2 * np.arange(len(stick)) + t_i
            G[r_t] = (Ws[:, :, None] * t).reshape(len(stick), 3 * n)
            F[r_t] = G[r_t]
            target[r_t] = (self.anchor[stick] - Ws @ u) @ t
        return _Linearised(act, stick, slip, nrm, G, F, target)

    def _free_modes(self, G, u, current_modes) -> np.ndarray:
        """Rigid modes (3n, q) that no constraint blocks: fixed by multipliers that carry no force."""
        R = _rigid_modes(self.X + u if current_modes else self.X)
        _, sv, vt = np.linalg.svd(G @ R, full_matrices=False)
        if len(sv) < 6:
            vt = np.linalg.svd(np.vstack([G @ R, np.zeros((6 - len(sv), 6))]))[2]
            sv = np.concatenate([sv, np.zeros(6 - len(sv))])
        rank = int((sv > 1e-8 * max(sv.max(initial=0), 1.0)).sum())
        return R @ vt[rank:].T

    def _solve_kkt(self, sys_: _Linearised, S, r, u, Q) -> None:
        """Solve [[S + K_slip, −Fᵀ, −Q], [G, 0, 0], [Qᵀ, 0, 0]] [du, λ, μ] = [r − K_slip w, target, 0] into ``sys_``.

        K_slip is the consistent linearisation of f_t = −μ f_n w/|w| across each slipping node's direction.
        """
        n, m, q = len(self.X), len(sys_.target), Q.shape[1]
        act = sys_.act
        node_of = self._point_nodes() if self.REDUCED_KKT else None
        if node_of is not None:
            return self._solve_kkt_nodes(sys_, S, r, u, Q, node_of)
        A = np.zeros((3 * n + m + q, 3 * n + m + q))
        A[: 3 * n, : 3 * n] = S
        rhs = r.copy()
        if np.isfinite(self.mu):
            for dofs, K, term in self._slip_terms(sys_, u):
                A[np.ix_(dofs, dofs)] += K
                rhs[dofs] -= term
        A[: 3 * n, 3 * n : 3 * n + m] = -sys_.F.T
        A[: 3 * n, 3 * n + m :] = -Q
        A[3 * n : 3 * n + m, : 3 * n] = sys_.G
        A[3 * n + m :, : 3 * n] = Q.T
        b = np.concatenate([rhs, sys_.target, np.zeros(q)])
        try:
            with warnings.catch_warnings():
                # a first contact pair can leave a rolling mode barely blocked; later iterations resolve it
                warnings.simplefilter("ignore", scipy.linalg.LinAlgWarning)
                sol = scipy.linalg.solve(A, b, check_finite=False)
        except scipy.linalg.LinAlgError as exc:
            raise RuntimeError("singular contact system: the contact set cannot hold the object") from exc
        sys_.du = sol[: 3 * n].reshape(n, 3)
        sys_.lam = sol[3 * n : 3 * n + m]
        lam_n = sys_.lam[: len(act)]
        sys_.scale = max(np.abs(lam_n).max(initial=0), np.abs(r).max(initial=0), np.abs(S).max() * np.abs(sys_.target).max(initial=0), 1e-300)
        self.rigid_reaction = float(np.abs(sol[3 * n + m :]).max(initial=0) / sys_.scale)

    def _slip_terms(self, sys_: _Linearised, u):
        """K_slip, the linearisation of f_t = −μ f_n w/|w| across each slipping point's direction: per slipping
        point (the DOFs of its nodes, its block of K_slip, and the block's term K_slip w to take from the right-hand side)."""
        P_t = self.tangents.T @ self.tangents
        for j in sys_.act[sys_.slip]:
            s_j = self.slip_dir[j]
            k = self.mu * max(self.lam_n[j], 0.0) / max(self.slip_w[j], 1e-9 * self.length_scale)
            Pk = k * (P_t - np.outer(s_j, s_j))
            nodes = np.flatnonzero(self.P[j])
            w = self.P[j, nodes]
            dofs = (3 * nodes[:, None] + np.arange(3)).ravel()
            yield dofs, np.kron(np.outer(w, w), Pk), np.kron(w, Pk @ (w @ u[nodes] - self.anchor[j]))

    def _point_nodes(self) -> np.ndarray | None:
        """The retained node of each contact point where every point is one node (node contact: each row of P a
        unit row, no node shared), else None (mortar contact)."""
        P = self.P
        cols = np.argmax(P, axis=1)
        if P.shape[0] and not (np.array_equal(P[np.arange(len(P)), cols], np.ones(len(P))) and np.count_nonzero(P) == len(P)
                               and len(np.unique(cols)) == len(cols)):
            return None
        return cols

    def _solve_kkt_nodes(self, sys_: _Linearised, S, r, u, Q, node_of) -> None:
        """:meth:`_solve_kkt` where each contact point is a node: the same system, reduced to the DOFs no
        constraint fixes. In each retained node's basis (e₁ its pad's normal, c where it has none, e₂ and e₃ the
        tangents) the rows G pick DOFs p (a normal per active node, both tangents of a sticking one), so ũ_p is the
        target, the p rows of the equilibrium give λ = D⁻¹(S̃_pf ũ_f + S̃_pp ũ_p − Q̃_p μ − r̃_p) (D the force directions'
        normal parts: 1, or n·(n − μ s) for a slipping node), and the rest is
        [[S̃_ff − B D⁻¹ S̃_pf, B D⁻¹ Q̃_p − Q̃_f], [Q̃_fᵀ, 0]] [ũ_f, μ] = [r̃_f − S̃_fp ũ_p + B D⁻¹ (S̃_pp ũ_p − r̃_p), −Q̃_pᵀ ũ_p],
        B the slipping forces' tangential parts on f: of size (free DOFs + q) instead of 3n + m + q."""
        n, m, q = len(self.X), len(sys_.target), Q.shape[1]
        act, stick = sys_.act, sys_.stick
        # per node: columns (±c, t₁, t₂), the sign that of its pad's normal (+ where it touches none)
        basis = np.vstack([self.normals[0], self.tangents]).T  # (3, 3)
        sign = np.ones(n)
        on = self.pad_of >= 0
        sign[node_of[on]] = np.where(self.pad_of[on] == 0, 1.0, -1.0)
        flip = np.ones((n, 3))
        flip[:, 0] = sign
        flip = flip.ravel()

        def to_basis(V):  # Tᵀ V for V (3n, k)
            return (basis.T @ V.reshape(n, 3, -1)).reshape(3 * n, -1) * flip[:, None]

        cached = self._rotated
        if cached is not None and cached[0] is S and np.array_equal(cached[1], flip):
            St = cached[2]
        else:
            St = to_basis(to_basis(S).T).T  # Tᵀ S T
            # a read-only S is linear elasticity's, shared until more nodes are retained (_Flexibility.stiffness):
            # keep its rotation; a Newton step's S (Neo-Hookean) is new each time, and keeping it would only hold memory
            self._rotated = None if S.flags.writeable else (S, flip, St)
        rhs = r.copy()
        if np.isfinite(self.mu) and sys_.slip.any():
            St = St.copy()
            for dofs, K, term in self._slip_terms(sys_, u):  # one node's 3 DOFs each
                T = basis * flip[dofs]
                St[np.ix_(dofs, dofs)] += T.T @ K @ T
                rhs[dofs] -= term
        rt = to_basis(rhs[:, None])[:, 0]
        Qt = to_basis(Q)
        p = np.concatenate([3 * node_of[act], (3 * node_of[stick][:, None] + np.array([1, 2])).ravel()])
        free = np.ones(3 * n, bool)
        free[p] = False
        f = np.flatnonzero(free)
        # the force directions in the basis: normal part d on p, tangential parts on the slipping nodes' f DOFs
        d = np.ones(m)
        B = np.zeros((len(f), m))
        rows = np.flatnonzero(sys_.slip)
        if rows.size:
            fdir = self.normals[self.pad_of[act[rows]]] - self.mu * self.slip_dir[act[rows]]
            comp = fdir @ basis
            comp[:, 0] *= np.where(self.pad_of[act[rows]] == 0, 1.0, -1.0)
            d[rows] = comp[:, 0]
            at = np.searchsorted(f, 3 * node_of[act[rows]][:, None] + np.array([1, 2]))
            B[at[:, 0], rows], B[at[:, 1], rows] = comp[:, 1], comp[:, 2]
        u_p = sys_.target
        BD = B / d
        S_pf, S_pp = St[np.ix_(p, f)], St[np.ix_(p, p)]
        Q_p, Q_f = Qt[p], Qt[f]
        nf = len(f)
        A = np.zeros((nf + q, nf + q))
        A[:nf, :nf] = St[np.ix_(f, f)] - BD @ S_pf
        A[:nf, nf:] = BD @ Q_p - Q_f
        A[nf:, :nf] = Q_f.T
        b = np.concatenate([rt[f] - St[np.ix_(f, p)] @ u_p + BD @ (S_pp @ u_p - rt[p]), -Q_p.T @ u_p])
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", scipy.linalg.LinAlgWarning)
                sol = scipy.linalg.solve(A, b, check_finite=False) if len(b) else b
        except scipy.linalg.LinAlgError as exc:
            raise RuntimeError("singular contact system: the contact set cannot hold the object") from exc
        ut = np.zeros(3 * n)
        ut[f], ut[p] = sol[:nf], u_p
        mu_q = sol[nf:]
        lam = (S_pf @ sol[:nf] + S_pp @ u_p - Q_p @ mu_q - rt[p]) / d
        sys_.du = np.einsum("ak,ik->ia", basis, (ut * flip).reshape(n, 3))
        sys_.lam = lam
        lam_n = lam[: len(act)]
        sys_.scale = max(np.abs(lam_n).max(initial=0), np.abs(r).max(initial=0), np.abs(S).max() * np.abs(sys_.target).max(initial=0), 1e-300)
        self.rigid_reaction = float(np.abs(mu_q).max(initial=0) / sys_.scale)

    def _normal_update(self, sys_: _Linearised, u, pad_offsets, band: float = 0.0):
        """Proposed status: release nodes in tension, add penetrating ones (anchored where they land); with a
        ``band``, a node is released only under a tension above ``band`` × the force scale and enters only past a
        penetration of ``band`` × the object's size (a degenerate contact, force and gap both ≈ 0, can cycle)."""
        new = self.status.copy()
        new_dir = self.slip_dir.copy()
        lam_n = sys_.lam[: len(sys_.act)]
        new[sys_.act[lam_n < -(1e-10 + band) * sys_.scale]] = NodeStatus.FREE
        g_new = self.gaps(u + sys_.du, pad_offsets)
        entering = np.flatnonzero((self.status == NodeStatus.FREE) & (g_new < -(self.tol_gap + band * self.length_scale)))
        new[entering] = NodeStatus.STICK
        # a point touching down mid-step sticks where it lands (not where it was at the start of the step)
        new_anchor = self.anchor.copy()
        new_anchor[entering] = self.P[entering] @ (u + sys_.du)
        return new, new_dir, new_anchor

    def _friction_update(self, sys_: _Linearised, u, band, new, new_dir) -> np.ndarray:
        """Stick → slip outside the cone (widened by ``band``), slip → stick on a reversal, slip directions
        from the actual slip; updates ``new``/``new_dir`` in place and returns the active nodes' tangential forces."""
        act, slip, du = sys_.act, sys_.slip, sys_.du
        ft = np.zeros((len(act), 3))
        if not self.mu > 0:
            return ft
        lam_n = sys_.lam[: len(act)]
        ft_stick = sys_.lam[len(act) :].reshape(-1, 2) @ self.tangents
        ft[self.status[act] == NodeStatus.STICK] = ft_stick
        ft[slip] = -self.mu * lam_n[slip, None] * self.slip_dir[act[slip]]
        if not np.isfinite(self.mu):
            return ft
        si = np.flatnonzero(self.status[act] == NodeStatus.STICK)
        mag = np.linalg.norm(ft_stick, axis=1)
        over = (mag > self.mu * lam_n[si] * (1 + 1e-10 + band) + 1e-12 * sys_.scale) & (lam_n[si] > 0)
        j = act[si[over]]
        new[j] = np.where(new[j] > NodeStatus.FREE, NodeStatus.SLIP, NodeStatus.FREE)
        new_dir[j] = -ft_stick[over] / mag[over, None]
        # slipping nodes: slip must go along s; update s from the actual slip
        sj = act[slip]
        w = (self.P[sj] @ (u + du) - self.anchor[sj]) @ self.tangents.T @ self.tangents
        reversed_ = (w * self.slip_dir[sj]).sum(1) < 0
        new[sj[reversed_]] = np.where(new[sj[reversed_]] > NodeStatus.FREE, NodeStatus.STICK, NodeStatus.FREE)
        wn = np.linalg.norm(w, axis=1)
        redirect = ~reversed_ & (wn > 1e-14 * max(wn.max(initial=0), 1e-300))
        new_dir[sj[redirect]] = w[redirect] / wn[redirect, None]
        self.slip_w[sj] = wn
        return ft

    def _settle(self, sys_: _Linearised, new, new_dir, new_anchor, seen: dict):
        """Normal changes first, friction changes only once the contact set is settled; where a state repeats
        (an active-set cycle), change one node at a time. Returns the status and slip directions to take."""
        in_old, in_new = self.status > NodeStatus.FREE, new > NodeStatus.FREE
        normal = np.flatnonzero(in_old != in_new)
        if normal.size:
            keep = np.flatnonzero(in_old == in_new)
            new[keep], new_dir[keep] = self.status[keep], self.slip_dir[keep]
            self.anchor[normal] = new_anchor[normal]
            new[normal] = np.where(in_new[normal], np.maximum(new[normal], NodeStatus.STICK), NodeStatus.FREE)
        key = new.tobytes()
        seen[key] = seen.get(key, 0) + 1
        if seen[key] > 2:
            diff = np.flatnonzero(new != self.status)
            if diff.size > 1:
                rest = diff[1:]
                new[rest], new_dir[rest] = self.status[rest], self.slip_dir[rest]
        return new, new_dir


# --------------------------------------------------------------------------------------------- squeeze
@limited_blas
def squeeze(
    mesh: TetMesh,
    center_m,
    closing,
    approach,
    squeeze_m: float,
    material: Material,
    pads: PadGeometry = PadGeometry(),
    friction: float = 0.7,
    n_steps: int = 20,
    newton_tol: float = 1e-10,
    contact: str = "node",
) -> FEMSqueezeResult:
    """Quasi-static squeeze of ``mesh`` between two pads closing along ``closing`` by ``squeeze_m`` (m) in total.

    The pads start touching the object (gap 0 at the outermost contact point of each pad) and each
    moves by ``squeeze_m / 2`` in ``n_steps`` equal load steps. ``friction`` is Coulomb's μ (0: frictionless,
    ``math.inf``: bonded). ``contact`` is how non-penetration is imposed (:data:`CONTACTS`, :func:`pad_contact_points`):
    "node" at the surface nodes inside the pad's footprint, "mortar" as the gap's weighted averages over the
    pad's exact rectangle. Raises TypeError if ``material`` is not a :class:`Material`, ValueError for a squeeze
    past the object's width, pads that touch nothing, a bad frame or a grasp that cannot hold the object (a pad
    without force at a load step after the first that held: steps before it, as a tilted pad touching at one
    corner node, do not count), and
    :class:`ContactConvergenceError` (naming the load step) if the contact iteration does not converge. A grasp that
    holds may still turn the object: the linear model follows a turn only to first order, and
    :meth:`FEMSqueezeResult.rotation_error_m` says by how much it misplaces the object (frictionless, a box
    turned 10° in the pads turns 7° and is misplaced by a quarter of each pad's travel; with μ 0.7 it hardly turns). BLAS runs on ``$YMLAB_BLAS_THREADS`` threads (1 by default; :mod:`ymlab.threads`).
    """
    t0 = time.perf_counter()
    if not isinstance(material, Material):
        raise TypeError("material must be a ymlab.fem.Material")
    if getattr(mesh, "order", 1) == 2 and (material.model != "linear" or contact != "node"):
        raise ValueError("ten-node tetrahedra (TetMesh.quadratic()) squeeze with the linear material and node contact only; "
                         f"got model {material.model!r} and contact {contact!r}")
    if not (friction >= 0):
        raise ValueError(f"friction coefficient must be >= 0, got {friction}")
    if int(n_steps) < 1:
        raise ValueError("n_steps must be at least 1")
    frame = grasp_frame(closing, approach)
    c, a, b = frame
    center = np.asarray(center_m, float)
    if center.shape != (3,) or not np.isfinite(center).all():
        raise ValueError("center_m must be a finite 3-vector (m)")

    points = pad_contact_points(mesh, center, frame, pads, contact)
    if not ((points.pad == 0).any() and (points.pad == 1).any()):
        raise ValueError("the pads never touch the object: no contact point lies within a pad's footprint on both sides "
                         f"({int((points.pad == 0).sum())} and {int((points.pad == 1).sum())} contact points); the mesh is too coarse "
                         "there, or the grasp misses the object")
    h0, h1 = points.first_touch_m
    heights = points.P @ mesh.nodes @ c
    reach = float(heights[points.pad == 0].min() - h0 + h1 - heights[points.pad == 1].max())  # the pads' travel before both touch a point (m)
    width = h1 - h0
    if not (np.isfinite(squeeze_m) and 0 < squeeze_m < width):
        raise ValueError(f"squeeze must be in (0, {width:.4g}) m (the object's width between the pads), got {squeeze_m}")
    if squeeze_m <= reach:
        raise ValueError(f"the pads must close by more than {reach:.3g} m before both touch a {contact} contact point, got {squeeze_m}")

    problem = _SqueezeProblem(mesh, material, frame, friction, points, h0, h1, float(squeeze_m), int(n_steps), newton_tol)
    steps = problem.run_linear() if material.model == "linear" else problem.run_neohookean()
    f_ref = material.E_pa * squeeze_m * min(pads.length_m, pads.width_m)
    held = [s.normal_force_n.min() > 1e-6 * f_ref for s in steps]
    if any(held):  # held from the first step that holds to the last: the first steps may end with a pad carrying no
        held = held[held.index(True):]  # force (mortar: no point touching; node: a tilted pad on one corner node)
    if not all(held):
        raise ValueError(
            "the grasp cannot hold the object: it turns or slides out of the pads with (almost) no force "
            f"(friction {friction}); use an antipodal grasp or more friction"
        )
    result = FEMSqueezeResult(mesh, material, pads, center, frame, float(friction), float(squeeze_m), width, steps, np.array([h0, h1]))
    result.seconds = time.perf_counter() - t0
    return result


#: Nodes this close (m) outside a pad's outline count as inside it: those of a mesh made to follow the outline
#: (:func:`ymlab.references.graded_mesh` with ``conform``) lie on it up to rounding.
FOOTPRINT_TOL_M = 1e-9


def pad_footprint_nodes(mesh: TetMesh, center_m, frame: np.ndarray, pads: PadGeometry = PadGeometry()) -> np.ndarray:
    """For every node: 0 or 1 if it is a surface node within pad 0's or pad 1's footprint (the side of the grasp
    centre along −c or +c), else −1. ``frame`` has rows (c, a, b) (:func:`ymlab.gripper.grasp_frame`). Node-based
    contact needs at least one node on each side."""
    c, a, b = frame
    rel = mesh.nodes - np.asarray(center_m, float)
    surf = np.zeros(mesh.n_nodes, bool)
    surf[mesh.surface_nodes] = True
    tol = FOOTPRINT_TOL_M  # a node on the outline (a mesh made to follow it) is inside
    inside = surf & (np.abs(rel @ a) <= pads.length_m / 2 + tol) & (np.abs(rel @ b) <= pads.width_m / 2 + tol)
    side = rel @ c
    pad_of_node = np.full(mesh.n_nodes, -1)
    pad_of_node[inside & (side < 0)] = 0
    pad_of_node[inside & (side > 0)] = 1
    return pad_of_node


CONTACTS = ("node", "mortar")
"""How :func:`squeeze` imposes non-penetration (:func:`pad_contact_points`)."""


@dataclass
class ContactPoints:
    """The points of a surface that may touch each pad: u_p = Σ_j P[p, j] u_j over the mesh's nodes (rows of P
    sum to 1). ``first_touch_m``: where each pad first touches a point along c (pad 0's lowest, pad 1's highest c · x, m);
    ``area_m2``: mortar points' ∫ N_i dA over the pad (m², on the pad's plane; None for node contact)."""

    P: sp.csr_matrix  # (points, N)
    pad: np.ndarray  # (points,) 0 or 1
    first_touch_m: tuple
    area_m2: np.ndarray | None = None

    def __len__(self) -> int:
        return self.P.shape[0]

    def nodes(self, points) -> np.ndarray:
        """The nodes (sorted) that ``points`` (indices) move with."""
        return np.unique(self.P[points].indices)


def pad_contact_points(mesh: TetMesh, center_m, frame: np.ndarray, pads: PadGeometry = PadGeometry(),
                       contact: str = "node") -> ContactPoints:
    """The contact points of a grasp (rows (c, a, b) of ``frame``; :class:`ContactPoints`).

    "node": the surface nodes within each pad's rectangle (:func:`pad_footprint_nodes`). Which nodes fall inside
    changes in steps with the mesh, so the contact's footprint is the pad's only to within an element, and where
    the patch reaches the pad's edge g moves with it (7 % per mm of pad width on the lemon).

    "mortar": one point per surface node i whose shape function N_i overlaps a pad, the weighted average
    P[i, j] = M_ij / Σ_j M_ij with M_ij = ∫ N_i N_j dA over the surface facing the pad, clipped to the pad's exact
    rectangle (projected on the pad's plane). Its gap is the average gap weighted by N_i over the pad, so the
    footprint is the pad's rectangle, cut through the elements (the mortar method's weak non-penetration). The
    pads start where they touch the (piecewise flat) surface within the rectangle, as with node contact; the
    points' averages lie behind that by O(h²/R) for elements of size h on a radius R (about 0.1 mm on the
    dataset's 5 mm meshes), so the first load steps may end before any point touches. Where the outline grazes an
    element, its node keeps a row however small the overlap (down to 1e-9 of the largest), so the force can still
    step, by far less than node contact's (0.4 % against 20 % on 5 mm elements of a cube).
    """
    if contact not in CONTACTS:
        raise ValueError(f"contact must be one of {CONTACTS}, got {contact!r}")
    if contact == "node":
        c, X = frame[0], mesh.nodes
        pad_of_node = pad_footprint_nodes(mesh, center_m, frame, pads)
        nodes = np.flatnonzero(pad_of_node >= 0)
        P = sp.csr_matrix((np.ones(len(nodes)), (np.arange(len(nodes)), nodes)), shape=(len(nodes), mesh.n_nodes))
        return ContactPoints(P, pad_of_node[nodes], _first_touch(P @ X @ c, pad_of_node[nodes]))
    return _mortar_points(mesh, center_m, frame, pads)


def _first_touch(height_m: np.ndarray, pad: np.ndarray) -> tuple:
    """Where each pad first touches the surface at heights ``height_m`` = c · x (m) of points on it: pad 0's lowest,
    pad 1's highest (±inf: none)."""
    return (float(height_m[pad == 0].min(initial=np.inf)), float(height_m[pad == 1].max(initial=-np.inf)))


def _clip_rectangle(poly: np.ndarray, bary: np.ndarray, half: tuple) -> tuple[np.ndarray, np.ndarray]:
    """Sutherland–Hodgman: polygon ``poly`` (k, 2) with its vertices' barycentric weights ``bary`` (k, 3), clipped to
    |x| ≤ half[0], |y| ≤ half[1]."""
    for axis in (0, 1):
        for sign in (1.0, -1.0):
            if not len(poly):
                break
            d = half[axis] - sign * poly[:, axis]  # ≥ 0 inside
            out_p, out_b = [], []
            for i in range(len(poly)):
                j = (i + 1) % len(poly)
                if d[i] >= 0:
                    out_p.append(poly[i])
                    out_b.append(bary[i])
                if (d[i] >= 0) != (d[j] >= 0):
                    t = d[i] / (d[i] - d[j])
                    out_p.append(poly[i] + t * (poly[j] - poly[i]))
                    out_b.append(bary[i] + t * (bary[j] - bary[i]))
            poly, bary = np.array(out_p).reshape(-1, 2), np.array(out_b).reshape(-1, 3)
    return poly, bary


def _cross2(u, v):
    """The z component of u × v for 2-vectors (stacked on the last axis)."""
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def _mortar_points(mesh: TetMesh, center_m, frame: np.ndarray, pads: PadGeometry) -> ContactPoints:
    """:func:`pad_contact_points`'s "mortar" points. ∫ f g dA of linear f, g over a triangle of area A with vertex
    values fₖ, gₖ is A/12 (Σ fₖ gₖ + Σ fₖ Σ gₖ); a triangle cut by the pad's outline is split into a fan."""
    c, a, b = frame
    rel = mesh.nodes - np.asarray(center_m, float)
    st = np.stack([rel @ a, rel @ b], axis=1)  # coordinates in the pad's plane (m)
    half = (pads.length_m / 2, pads.width_m / 2)
    faces = mesh.surface_faces
    x = mesh.nodes[faces]
    normal = np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0])
    side = rel[faces].mean(axis=1) @ c
    rows, pad_rows, areas, heights, height_pad = [], [], [], [], []
    for k, outward in ((0, -c), (1, c)):
        sel = np.flatnonzero((normal @ outward > 0) & ((side < 0) if k == 0 else (side > 0)))
        f = faces[sel]
        q = st[f]  # (m, 3, 2)
        lo, hi = q.min(axis=1), q.max(axis=1)
        touching = np.all(hi >= -np.array(half), axis=1) & np.all(lo <= np.array(half), axis=1)
        inside = np.all(np.abs(q) <= np.array(half), axis=(1, 2))
        M = {}
        top = []  # c · x of the clipped surface's vertices: where the pad first touches it
        area = 0.5 * np.abs(_cross2(q[:, 1] - q[:, 0], q[:, 2] - q[:, 0]))
        whole = np.array([[2.0, 1, 1], [1, 2, 1], [1, 1, 2]]) / 12
        for t in np.flatnonzero(inside):
            M[t] = area[t] * whole
            top.append(rel[f[t]] @ c)
        for t in np.flatnonzero(touching & ~inside):
            poly, bary = _clip_rectangle(q[t], np.eye(3), half)
            if len(poly) < 3:
                continue
            Mt = np.zeros((3, 3))
            for i in range(1, len(poly) - 1):
                B = bary[[0, i, i + 1]]
                A = 0.5 * abs(_cross2(poly[i] - poly[0], poly[i + 1] - poly[0]))
                s_ = B.sum(axis=0)
                Mt += A / 12 * (B.T @ B + np.outer(s_, s_))
            if Mt.sum() > 0:
                M[t] = Mt
                top.append(bary @ (rel[f[t]] @ c))
        if not M:
            continue
        ts = np.array(list(M))
        blocks = np.array([M[t] for t in ts])  # (m, 3, 3)
        r = np.repeat(f[ts], 3, axis=1).ravel()
        cc = np.tile(f[ts], (1, 3)).ravel()
        Mk = sp.csr_matrix((blocks.ravel(), (r, cc)), shape=(mesh.n_nodes, mesh.n_nodes))
        total = np.asarray(Mk.sum(axis=1)).ravel()
        keep = np.flatnonzero(total > 1e-9 * total.max())
        Pk = sp.diags(1.0 / total[keep]) @ Mk[keep]
        rows.append(Pk.tocsr())
        pad_rows.append(np.full(len(keep), k))
        areas.append(total[keep])
        heights.append(np.concatenate(top))
        height_pad.append(np.full(len(heights[-1]), k))
    P = sp.vstack(rows).tocsr() if rows else sp.csr_matrix((0, mesh.n_nodes))
    P.sort_indices()
    cat = lambda parts, dtype: np.concatenate(parts) if parts else np.zeros(0, dtype)  # noqa: E731
    first = _first_touch(cat(heights, float) + float(np.asarray(center_m, float) @ c), cat(height_pad, int))
    return ContactPoints(P, cat(pad_rows, int), first, cat(areas, float))


def _support_dofs(X: np.ndarray) -> np.ndarray:
    """Six statically determinate support DOFs (3-2-1 rule) on three far-apart, non-collinear nodes.

    Of the nine ways to pick two axes at the second node and one at the third, the best conditioned is used.
    """
    A = int(np.argmax(X[:, 0]))
    B = int(np.argmax(np.linalg.norm(X - X[A], axis=1)))
    C = int(np.argmax(np.linalg.norm(np.cross(X - X[A], X[B] - X[A]), axis=1)))
    R = _rigid_modes(X[[A, B, C]])
    best, best_cond = None, np.inf
    for drop in range(3):
        for kc in range(3):
            rows = [0, 1, 2] + [3 + i for i in range(3) if i != drop] + [6 + kc]
            cond = np.linalg.cond(R[rows])
            if cond < best_cond:
                best, best_cond = rows, cond
    nodes = np.array([A, B, C])
    return np.array([3 * nodes[r // 3] + r % 3 for r in best])


def sparse_spd_solver(A: sp.spmatrix, backend: str | None = None):
    """A function X = A⁻¹ B (B: (n,) or (n, k)) for a sparse symmetric positive definite A, factorised once.

    ``backend`` "cholmod": a supernodal sparse Cholesky (CHOLMOD, from the PyPI package ``cholespy``), whose
    many-right-hand-side solves are 8-10 × faster than SuperLU's here (``benchmarks/fem_squeeze.py``);
    "superlu": scipy's LU (COLAMD ordering). Default: ``$YMLAB_SPARSE_SOLVER`` if set, else CHOLMOD where
    ``cholespy`` imports, else SuperLU. Both give the same solution to rounding (tested)."""
    import os

    backend = backend or os.environ.get("YMLAB_SPARSE_SOLVER") or ("cholmod" if _has_cholespy() else "superlu")
    if backend == "superlu":
        lu = spla.splu(sp.csc_matrix(A), permc_spec="COLAMD")
        return lu.solve
    if backend != "cholmod":
        raise ValueError(f"sparse solver must be 'cholmod' or 'superlu', got {backend!r}")
    from cholespy import CholeskySolverD, MatrixType

    C = sp.coo_matrix(A)
    n = A.shape[0]
    chol = CholeskySolverD(n, C.row.astype(np.int32), C.col.astype(np.int32), C.data.astype(np.float64), MatrixType.COO)

    def solve(B):
        B = np.ascontiguousarray(B, dtype=np.float64)
        X = np.zeros_like(B)
        chol.solve(B, X)
        return X

    return solve


def _has_cholespy() -> bool:
    import importlib.util

    return importlib.util.find_spec("cholespy") is not None


@dataclass
class _SupportedStiffness:
    """The stiffness K of a (mesh, material) with the six support DOFs s of the 3-2-1 support removed,
    factorised: ``solve`` gives K_f⁻¹ B on the free DOFs; ``R`` the rigid modes (3N, 6)."""

    n: int
    s: np.ndarray
    free_dofs: np.ndarray
    solve: object
    R: np.ndarray


#: Factorisations kept per process (least recently used out first): grasps of one object share one, since K
#: depends on the mesh and the material only; 16 holds a ν grid of 8 (``DatasetConfig.nu_grid_points``) of two
#: objects. Each holds a sparse Cholesky factor (a few MB at 3k nodes).
FACTORISATION_CACHE_SIZE = 16
_FACTORISATIONS: dict = {}


def _supported_stiffness(mesh: TetMesh, material: Material) -> _SupportedStiffness:
    """:class:`_SupportedStiffness` of ``mesh`` and ``material``, assembled and factorised once per content of
    the mesh's arrays, material, solver backend and BLAS threads (an LRU cache of
    :data:`FACTORISATION_CACHE_SIZE`): the same factor, so the same results to the last bit, as a fresh
    factorisation."""
    import hashlib
    import os

    digest = hashlib.blake2b(np.ascontiguousarray(mesh.nodes, np.float64).tobytes(), digest_size=16)
    digest.update(np.ascontiguousarray(mesh.tets, np.int64).tobytes())
    digest.update(repr((mesh.nodes.shape, mesh.tets.shape)).encode())
    key = (digest.hexdigest(), material, os.environ.get("YMLAB_SPARSE_SOLVER"), os.environ.get("YMLAB_BLAS_THREADS"))
    hit = _FACTORISATIONS.pop(key, None)
    if hit is None:
        K = linear_stiffness(mesh, material)
        n = K.shape[0]
        s = _support_dofs(mesh.nodes)
        free = np.ones(n, bool)
        free[s] = False
        free_dofs = np.flatnonzero(free)
        R = _rigid_modes(mesh.nodes)
        for a in (s, free_dofs, R):
            a.setflags(write=False)  # shared by every squeeze of this (mesh, material)
        hit = _SupportedStiffness(n, s, free_dofs, sparse_spd_solver(K.tocsr()[free_dofs][:, free_dofs]), R)
    _FACTORISATIONS[key] = hit  # most recent last
    while len(_FACTORISATIONS) > FACTORISATION_CACHE_SIZE:
        _FACTORISATIONS.pop(next(iter(_FACTORISATIONS)))
    return hit


class _Flexibility:
    """The flexibility C = K_f⁻¹ of the 3-2-1-supported stiffness between the retained DOFs, computed on demand.

    For retained nodes r (containing the supports) the stiffness condensed onto r is S = Lᵀ C_ff⁻¹ L, where
    L removes the rigid motion fixing the six support DOFs s (L u = u_f − R_f R_s⁻¹ u_s) and f = r \\ s.
    Only C between retained DOFs is kept (m × m for m of them, symmetric: the block between earlier and newer
    DOFs comes from the newer columns), not the full columns (3N × m). The columns are solved for in blocks of
    at most :attr:`BLOCK` right-hand sides, fewer on large meshes (:attr:`BLOCK_BYTES` per dense block), so
    the memory is about m² plus 3N × the block, not 3N × m.
    """

    BLOCK = 256
    BLOCK_BYTES = 2 ** 27

    def __init__(self, supported: _SupportedStiffness):
        self.s, self.free_dofs, self.solve, self.R, self.n = supported.s, supported.free_dofs, supported.solve, supported.R, supported.n
        self.dofs = np.zeros(0, np.int64)  # the DOFs whose flexibility is known, in the order of C's rows
        self.C = np.zeros((0, 0))
        self.col_of = {}
        self._last = None  # (r_dofs, S) of the last stiffness

    def _columns(self, dofs, rows):
        """C[rows][:, dofs] from K_f⁻¹ applied to unit vectors at ``dofs``, in blocks (both free DOFs)."""
        out = np.empty((len(rows), len(dofs)))
        at = np.searchsorted(self.free_dofs, rows)
        block = int(np.clip(self.BLOCK_BYTES // (8 * len(self.free_dofs)), 16, self.BLOCK))
        for a in range(0, len(dofs), block):
            part = dofs[a:a + block]
            E = np.zeros((len(self.free_dofs), len(part)))
            E[np.searchsorted(self.free_dofs, part), np.arange(len(part))] = 1.0
            out[:, a:a + len(part)] = self.solve(E)[at]
        return out

    def ensure(self, dofs):
        support = set(self.s.tolist())
        new = np.array([d for d in dict.fromkeys(int(d) for d in dofs) if d not in self.col_of and d not in support], np.int64)
        if not len(new):
            return
        m0 = len(self.dofs)
        dofs_all = np.concatenate([self.dofs, new])
        C = np.empty((len(dofs_all), len(dofs_all)))
        C[:m0, :m0] = self.C
        C[:, m0:] = self._columns(new, dofs_all)
        C[m0:, :m0] = C[:m0, m0:].T
        for k, d in enumerate(new.tolist()):
            self.col_of[d] = m0 + k
        self.dofs, self.C = dofs_all, C

    def stiffness(self, r_dofs: np.ndarray):
        """S (len(r), len(r)) on retained DOFs r (which contain the six support DOFs); the last one is kept, since
        a load step asks again for the same r until more nodes come into contact."""
        if self._last is not None and np.array_equal(self._last[0], r_dofs):
            return self._last[1]
        self.ensure(r_dofs)
        is_s = np.isin(r_dofs, self.s)
        f = r_dofs[~is_s]
        ci = np.array([self.col_of[d] for d in f])
        Cff = self.C[np.ix_(ci, ci)]
        Rs_inv = np.linalg.inv(self.R[self.s])
        L = np.zeros((len(f), len(r_dofs)))
        L[:, np.flatnonzero(~is_s)] = np.eye(len(f))
        s_pos = [int(np.flatnonzero(r_dofs == d)[0]) for d in self.s]
        L[:, s_pos] = -self.R[f] @ Rs_inv
        S = L.T @ scipy.linalg.solve(Cff, L, assume_a="pos")
        S = 0.5 * (S + S.T)
        S.setflags(write=False)  # shared by the calls that ask for the same r
        self._last = (np.array(r_dofs), S)
        return S

    def fields(self, r_dofs: np.ndarray, S: np.ndarray, U_r: np.ndarray) -> np.ndarray:
        """Full displacement fields (3N, k) from retained displacements U_r (len(r), k): no load elsewhere, so
        u = K_f⁻¹ P on the free DOFs (one solve, P = S U_r the retained DOFs' nodal forces) plus the rigid motion
        that puts the supports where U_r has them."""
        P = S @ U_r  # nodal forces on the retained DOFs
        is_s = np.isin(r_dofs, self.s)
        f = r_dofs[~is_s]
        s_pos = [int(np.flatnonzero(r_dofs == d)[0]) for d in self.s]
        q = np.linalg.solve(self.R[self.s], U_r[s_pos])
        B = np.zeros((len(self.free_dofs), U_r.shape[1]))
        B[np.searchsorted(self.free_dofs, f)] = P[~is_s]
        U = np.zeros((self.n, U_r.shape[1]))
        U[self.free_dofs] = self.solve(B)
        return U + self.R @ q


class _SqueezeProblem:
    def __init__(self, mesh, material, frame, friction, points: ContactPoints, h0, h1, squeeze_m, n_steps, newton_tol):
        self.mesh, self.material, self.frame, self.friction = mesh, material, frame, friction
        self.points, self.h0, self.h1, self.squeeze_m, self.n_steps = points, h0, h1, squeeze_m, n_steps
        self.Xp = points.P @ mesh.nodes  # (points, 3) reference positions of the contact points
        self.newton_tol = newton_tol
        self.size = float(np.ptp(mesh.nodes, axis=0).max())
        self.c = frame[0]

    def point_gaps(self, U, points, p0, p1):
        """Gaps (m) of ``points`` (indices) to their pads for the nodes' displacement U (N, 3)."""
        y = self.Xp[points] + self.points.P[points] @ U
        return np.where(self.points.pad[points] == 0, y @ self.c - p0, p1 - y @ self.c)

    def local_weights(self, points, retained) -> np.ndarray:
        """Dense rows of P for ``points`` over the ``retained`` nodes (which contain every node they move with)."""
        return self.points.P[points][:, retained].toarray()

    def retain(self, contact, retained, is_ret, points, U):
        """Add ``points`` and the nodes they move with to the contact set (anchored where U puts them); returns the
        retained nodes."""
        nodes = self.points.nodes(points)
        new = nodes[~is_ret[nodes]]
        retained = np.concatenate([retained, new])
        is_ret[new] = True
        contact.add(self.mesh.nodes[new], self.local_weights(points, retained), self.points.pad[points], U[retained])
        return retained

    def pad_positions(self, k):
        """Positions (m) of the two pad faces along c after load step k."""
        t = k / self.n_steps
        p0, p1 = self.h0 + t * self.squeeze_m / 2, self.h1 - t * self.squeeze_m / 2
        return p0, p1

    def penetrating(self, U, p0, p1, exclude, margin=0.0):
        """Contact points (not in the mask ``exclude``) closer to a pad than ``margin`` (m) for displacement U (N, 3).

        Returns an empty array unless some point penetrates; then every point within the margin is returned.
        """
        cand = np.flatnonzero(~exclude)
        gap = self.point_gaps(U, cand, p0, p1)
        if not (gap < -1e-9 * self.size).any():
            return cand[:0]
        return cand[gap < max(margin, -1e-9 * self.size)]

    def near_pads(self, U, p0, p1, exclude, margin):
        """Contact points (not in the mask ``exclude``) within ``margin`` (m) of their pad for displacement U (N, 3)."""
        cand = np.flatnonzero(~exclude)
        return cand[self.point_gaps(U, cand, p0, p1) < margin]

    def run_linear(self):
        """Linear elasticity: one factorisation; nodes are retained (condensed onto) as they come into contact."""
        mesh = self.mesh
        flex = _Flexibility(_supported_stiffness(mesh, self.material))
        support_nodes = np.unique(flex.s // 3)
        start = []
        for pad, sign in ((0, 1), (1, -1)):
            sel = np.flatnonzero(self.points.pad == pad)
            start.append(sel[np.argmin(sign * (self.Xp[sel] @ self.c))])
        retained = np.unique(np.concatenate([support_nodes, self.points.nodes(start)]))
        is_ret = np.zeros(mesh.n_nodes, bool)
        is_ret[retained] = True
        # the points that move with retained nodes alone (the start points among them), in the order of their nodes
        held = np.asarray(self.points.P[:, ~is_ret].sum(axis=1)).ravel() == 0
        first = np.flatnonzero(held)
        first = first[np.argsort(self.points.P[first].indices[self.points.P[first].indptr[:-1]], kind="stable")]
        in_set = np.zeros(len(self.points), bool)
        in_set[first] = True
        contact = _ContactSet(mesh.nodes[retained], self.points.pad[first], self.frame, self.friction, self.size,
                              P=self.local_weights(first, retained))

        def solve_to(k, U_prev):
            # from U_prev (the state at the start) to the pads' positions at load level k
            nonlocal retained
            p0, p1 = self.pad_positions(k)
            pad_offsets = np.array([p0, -p1])  # n_k · (a point of pad k's face), m
            contact.start_step(U_prev[retained])
            iters, band = 0, 0.0
            while True:
                r_dofs = (3 * retained[:, None] + np.arange(3)).ravel()
                S = flex.stiffness(r_dofs)
                u_r = U_prev[retained].ravel()
                try:
                    du, it = self.contact_solve(contact, k, S, -S @ u_r, U_prev[retained], pad_offsets)
                except ContactConvergenceError as exc:
                    exc.iterations += iters  # this load step's work so far
                    raise
                iters += it
                band = max(band, contact.band)
                U = flex.fields(r_dofs, S, (u_r + du.ravel())[:, None])[:, 0].reshape(-1, 3)
                missed = self.penetrating(U, p0, p1, in_set, margin=self.squeeze_m / self.n_steps)
                if not missed.size:
                    return U, iters, band
                retained = self.retain(contact, retained, is_ret, missed, U_prev)
                in_set[missed] = True

        def advance(k0, k1, U_prev, halvings=0):
            # solve_to(k1); where the contact iteration fails, the two halves of [k0, k1] in turn.
            # Returns U, the iterations (failed attempts included), the widest band and the deepest halving.
            snap = contact.snapshot()
            try:
                U, iters, band = solve_to(k1, U_prev)
                return U, iters, band, halvings
            except ContactConvergenceError as exc:
                if halvings >= MAX_STEP_HALVINGS:
                    if halvings:
                        exc.context["step_halvings"] = halvings
                    raise
                contact.restore(snap)
                failed = exc.iterations
            mid = (k0 + k1) / 2
            it0 = 0
            try:
                U_mid, it0, band0, h0 = advance(k0, mid, U_prev, halvings + 1)
                U, it1, band1, h1 = advance(mid, k1, U_mid, halvings + 1)
            except ContactConvergenceError as exc:
                exc.iterations += failed + it0  # the work of this level's failed attempt and of a first half solved
                raise
            return U, failed + it0 + it1, max(band0, band1), max(h0, h1)

        U = np.zeros((mesh.n_nodes, 3))
        steps = []
        widened = False
        for k in range(1, self.n_steps + 1):
            snap = contact.snapshot()
            try:
                U_k, iters, band, halvings = advance(k - 1, k, U)
            except ContactConvergenceError as exc:
                if "step_halvings" in exc.context:
                    exc.context["halved_load_step"] = f"{k}/{self.n_steps}"
                near = self.near_pads(U, *self.pad_positions(k), in_set, NEAR_PAD_MARGIN_R * self.squeeze_m) if NEAR_PAD_MARGIN_R > 0 else []
                if widened or not len(near):
                    raise
                # the last resort (NEAR_PAD_MARGIN_R): retain the points near the pads, free until they touch,
                # and solve this load step again from its start
                widened = True
                contact.restore(snap)
                retained = self.retain(contact, retained, is_ret, near, U)
                in_set[near] = True
                try:
                    U_k, iters, band, halvings = advance(k - 1, k, U)
                except ContactConvergenceError as again:
                    again.context.update({"near_pad_retry": f"{len(near)} nodes retained", "halved_load_step": f"{k}/{self.n_steps}"})
                    again.iterations += exc.iterations
                    raise again from exc
                iters += exc.iterations
            U = U_k
            steps.append(self.record(contact, retained, U, *self.pad_positions(k), iters, band, halvings))
        return steps

    def run_neohookean(self):
        """Finite strain: Newton iterations; the tangent is condensed onto a band of candidate nodes each time."""
        band = 1.5 * self.squeeze_m + 1e-6 * self.size
        near = self.point_gaps(np.zeros_like(self.mesh.nodes), np.arange(len(self.points)), self.h0, self.h1) <= band
        while True:
            steps, missed = self._neohookean_pass(near)
            if not missed.size:
                return steps
            near[missed] = True  # a point outside the band touched: retain it and solve again

    def _neohookean_pass(self, near):
        """One pass with the contact points ``near`` (mask); returns the steps and the other points that touched."""
        mesh = self.mesh
        pts = np.flatnonzero(near)
        retained = np.union1d(self.points.nodes(pts), np.unique(_support_dofs(mesh.nodes) // 3))
        is_ret = np.zeros(mesh.n_nodes, bool)
        is_ret[retained] = True
        c_dofs = (3 * retained[:, None] + np.arange(3)).ravel()
        i_dofs = (3 * np.flatnonzero(~is_ret)[:, None] + np.arange(3)).ravel()
        contact = _ContactSet(mesh.nodes[retained], self.points.pad[pts], self.frame, self.friction, self.size,
                              P=self.local_weights(pts, retained))
        G = shape_gradients(mesh)
        u = np.zeros(3 * mesh.n_nodes)
        steps = []
        for k in range(1, self.n_steps + 1):
            p0, p1 = self.pad_positions(k)
            pad_offsets = np.array([p0, -p1])  # n_k · (a point of pad k's face), m
            contact.start_step(u[c_dofs].reshape(-1, 3))
            iters, band = 0, 0.0
            for _ in range(50):
                f_int, K = neohookean_force_and_tangent(mesh, self.material, u, G)
                S, Xc, lu = _condense(K, c_dofs, i_dofs)
                R = -f_int
                r_c = R[c_dofs] - Xc.T @ R[i_dofs]
                du_c, it = self.contact_solve(contact, k, S, r_c, u[c_dofs].reshape(-1, 3), pad_offsets, current_modes=True)
                iters += it
                band = max(band, contact.band)
                du = np.empty_like(u)
                du[c_dofs] = du_c.ravel()
                du[i_dofs] = lu.solve(R[i_dofs]) - Xc @ du_c.ravel()
                u += du
                if np.abs(du).max() < self.newton_tol * self.size:
                    break
            else:
                raise RuntimeError(f"Newton iteration did not converge at load step {k}")
            U = u.reshape(-1, 3)
            missed = self.penetrating(U, p0, p1, near)
            if missed.size:
                return steps, missed
            steps.append(self.record(contact, retained, U.copy(), p0, p1, iters, band))
        return steps, np.array([], int)

    def contact_solve(self, contact, step, *args, **kwargs):
        """``contact.solve`` with the load step, the material and the friction named in a failure."""
        try:
            return contact.solve(*args, **kwargs)
        except ContactConvergenceError as exc:
            exc.context.update(load_step=f"{step:g}/{self.n_steps}", nu=self.material.nu, friction=self.friction,
                               squeeze_m=self.squeeze_m, retained_nodes=len(contact.X))
            exc.context.setdefault("hint", "try another n_steps (load steps), a finer or another mesh, or friction 0")
            raise

    def record(self, contact, retained, U, p0, p1, iters, band=0.0, halvings=0) -> SqueezeStep:
        nodes_k, forces_k, stick_k, fn, ft = [], [], [], np.zeros(2), np.zeros((2, 3))
        for pad in (0, 1):
            sel = (contact.status > 0) & (contact.pad_of == pad)
            touching = np.flatnonzero(np.abs(contact.P[sel]).sum(axis=0) > 0)  # retained nodes, in their order
            f = contact.node_forces(sel)[touching]
            nodes_k.append(retained[touching])
            forces_k.append(f)
            slipping = np.abs(contact.P[sel & (contact.status == NodeStatus.SLIP)]).sum(axis=0) > 0
            stick_k.append(~slipping[touching])
            normal = contact.normals[pad]
            fn[pad] = float((f @ normal).sum())
            ft[pad] = (f - np.outer(f @ normal, normal)).sum(axis=0)
        return SqueezeStep(
            gap_m=p1 - p0,
            pad_positions_m=np.array([p0, p1]),
            normal_force_n=fn,
            tangential_force_n=ft,
            displacement_m=U,
            contact_nodes=nodes_k,
            contact_forces_n=forces_k,
            sticking=stick_k,
            rigid_reaction=contact.rigid_reaction,
            iterations=iters,
            friction_band=band,
            halvings=halvings,
        )


def _condense(K: sp.spmatrix, c_dofs: np.ndarray, i_dofs: np.ndarray):
    """Schur complement S = K_cc − K_ci K_ii⁻¹ K_ic, with X = K_ii⁻¹ K_ic and the factorisation of K_ii."""
    K = K.tocsr()
    Kii = K[i_dofs][:, i_dofs].tocsc()
    Kic = K[i_dofs][:, c_dofs].toarray()
    lu = spla.splu(Kii, permc_spec="MMD_ATA")
    X = lu.solve(Kic)
    S = K[c_dofs][:, c_dofs].toarray() - Kic.T @ X
    return 0.5 * (S + S.T), X, lu
