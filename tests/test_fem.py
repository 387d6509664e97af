"""The FEM squeeze against closed forms and against itself."""
import math
from pathlib import Path

import numpy as np
import pytest

from ymlab.fem import (
    Material,
    linear_stiffness,
    neohookean_force_and_tangent,
    squeeze,
    uniaxial_neohookean_stress,
)
from ymlab.gripper import PadGeometry

BIG_PADS = PadGeometry(length_m=0.05, width_m=0.05, thickness_m=0.002)
L = 0.02  # cube side (m)


def cube_squeeze(mesh, strain, material, friction=0.0, n_steps=4, contact="node"):
    return squeeze(mesh, [0, 0, 0], [1, 0, 0], [0, 0, 1], strain * L, material, BIG_PADS, friction=friction, n_steps=n_steps, contact=contact)


def test_linear_cube_matches_hooke(cube_mesh):
    E, strain = 3.1e4, 0.01
    r = cube_squeeze(cube_mesh, strain, Material(E, 0.3))
    for k, step in enumerate(r.steps, start=1):
        expected = E * L * L * strain * k / len(r.steps)  # F = E A eps
        assert step.normal_force_n == pytest.approx([expected, expected], rel=1e-6)
    # recover E as in thesis Eq. 2.4: E = F y / (x dy)
    assert r.force_n * L / (L * L * strain * L) == pytest.approx(E, rel=1e-6)
    # lateral expansion by Poisson's ratio: u_y at y = +L/2 is nu * eps * L / 2
    top = np.isclose(cube_mesh.nodes[:, 1], L / 2)
    assert r.steps[-1].displacement_m[top, 1] == pytest.approx(0.3 * strain * L / 2, rel=1e-6)


@pytest.mark.parametrize("contact", ["node", "mortar"])
def test_neohookean_cube_matches_closed_form(cube_mesh, contact):
    mat = Material(5e4, 0.3, "neohookean")
    strain = 0.2
    r = cube_squeeze(cube_mesh, strain, mat, n_steps=4, contact=contact)
    for k, step in enumerate(r.steps, start=1):
        stretch = 1 - strain * k / len(r.steps)
        expected = -uniaxial_neohookean_stress(stretch, mat) * L * L
        assert step.normal_force_n == pytest.approx([expected, expected], rel=1e-4)
    # geometric nonlinearity is visible at 20 % strain: differs from the linear force by more than 1 %
    lin = cube_squeeze(cube_mesh, strain, Material(5e4, 0.3), n_steps=1).force_n
    assert abs(r.force_n / lin - 1) > 0.01


@pytest.mark.parametrize("model,friction", [("linear", 0.0), ("linear", 0.7), ("neohookean", 0.0), ("neohookean", 0.7)])
def test_force_proportional_to_E(cube_mesh, lemon_mesh, model, friction):
    if model == "linear":
        run = lambda E: squeeze(lemon_mesh, [0, 0, 0], [0, 1, 0], [0, 0, 1], 0.004, Material(E, 0.3, model), friction=friction)  # noqa: E731
    else:
        run = lambda E: cube_squeeze(cube_mesh, 0.1, Material(E, 0.3, model), friction=friction)  # noqa: E731
    a, b = run(2.3e4), run(2 * 2.3e4)
    c = run(7.3 * 2.3e4)
    assert b.force_n / (2 * a.force_n) == pytest.approx(1, abs=1e-9)
    assert c.force_n / (7.3 * a.force_n) == pytest.approx(1, abs=1e-9)
    scale = np.abs(a.steps[-1].displacement_m).max()
    assert np.abs(b.steps[-1].displacement_m - a.steps[-1].displacement_m).max() <= 1e-9 * scale
    assert np.abs(c.steps[-1].displacement_m - a.steps[-1].displacement_m).max() <= 1e-9 * scale


@pytest.mark.parametrize("friction", [0.0, 0.7, math.inf])
def test_free_object_in_equilibrium(lemon_mesh, friction):
    r = squeeze(lemon_mesh, [0.004, 0, 0.002], [0, 1, 0.1], [0, 0, 1], 0.005, Material(1e5, 0.3), friction=friction)
    for step in r.steps:
        f0, f1 = step.normal_force_n
        assert f0 > 0 and abs(f0 - f1) / f0 < 1e-6
        total = np.vstack(step.contact_forces_n).sum(axis=0)
        assert np.linalg.norm(total) < 1e-6 * f0
        assert step.rigid_reaction < 1e-8


def test_coulomb_cone_and_bonded_limit(cube_mesh, lemon_mesh):
    mu = 0.2
    r = cube_squeeze(cube_mesh, 0.02, Material(1e5, 0.45), friction=mu)
    slipping = 0
    for step in r.steps:
        for pad, (f, stick) in enumerate(zip(step.contact_forces_n, step.sticking)):
            n = np.array([1.0, 0, 0]) * (1 if pad == 0 else -1)
            fn = f @ n
            ft = np.linalg.norm(f - np.outer(fn, n), axis=1)
            assert (fn > 0).all()
            assert (ft <= mu * fn * (1 + 1e-8)).all()
            assert np.allclose(ft[~stick], mu * fn[~stick], rtol=1e-8)  # slipping nodes sit on the cone
            slipping += int((~stick).sum())
    assert slipping > 0  # the test exercises slip
    big = squeeze(lemon_mesh, [0, 0, 0], [0, 1, 0], [0, 0, 1], 0.004, Material(1e5, 0.3), friction=1e6)
    bonded = squeeze(lemon_mesh, [0, 0, 0], [0, 1, 0], [0, 0, 1], 0.004, Material(1e5, 0.3), friction=math.inf)
    assert big.force_n == pytest.approx(bonded.force_n, rel=1e-9)
    assert np.allclose(big.steps[-1].displacement_m, bonded.steps[-1].displacement_m, atol=1e-12)


def test_friction_stiffens_monotonically(cube_mesh):
    forces = [cube_squeeze(cube_mesh, 0.02, Material(1e5, 0.3), friction=mu).force_n for mu in (0.0, 0.1, 0.7, math.inf)]
    assert forces[0] == pytest.approx(1e5 * L * L * 0.02, rel=1e-6)
    assert all(a < b * (1 + 1e-12) for a, b in zip(forces, forces[1:]))
    assert forces[-1] > forces[0] * 1.05


def test_linear_in_squeeze_within_fixed_contact_set(cube_mesh):
    r = cube_squeeze(cube_mesh, 0.03, Material(1e5, 0.3), friction=0.0, n_steps=3)
    u1 = r.steps[0].displacement_m
    for k, step in enumerate(r.steps, start=1):
        assert np.allclose(step.displacement_m, k * u1, rtol=1e-9, atol=1e-15)


def test_stiffness_matches_scikit_fem(lemon_mesh):
    skfem = pytest.importorskip("skfem")
    from skfem.models.elasticity import lame_parameters, linear_elasticity

    mat = Material(2.5e5, 0.3)
    K = linear_stiffness(lemon_mesh, mat)
    m = skfem.MeshTet(lemon_mesh.nodes.T.copy(), lemon_mesh.tets.T.copy())
    basis = skfem.Basis(m, skfem.ElementVector(skfem.ElementTetP1()))
    K_ref = skfem.asm(linear_elasticity(*lame_parameters(mat.E_pa, mat.nu)), basis)
    # skfem orders DOFs component-major per node the same way (x, y, z per node) for ElementVector
    perm = basis.nodal_dofs.T.ravel()
    K_ref = K_ref[perm][:, perm]
    assert abs(K - K_ref).max() <= 1e-12 * abs(K_ref).max()


def test_rigid_motions_cost_nothing(lemon_mesh):
    mat = Material(1e5, 0.3)
    K = linear_stiffness(lemon_mesh, mat)
    x = lemon_mesh.nodes
    for w in np.eye(3):
        assert abs(K @ np.tile(w, len(x))).max() < 1e-9 * abs(K).max() * 1e-3
        rot = np.cross(w, x).ravel()
        assert abs(K @ rot).max() < 1e-9 * abs(K).max() * 1e-3
    # Neo-Hookean at zero displacement: zero force, tangent equals the linear stiffness
    f, Kt = neohookean_force_and_tangent(lemon_mesh, Material(1e5, 0.3, "neohookean"), np.zeros(3 * len(x)))
    assert abs(f).max() < 1e-12
    assert abs(Kt - K).max() <= 1e-9 * abs(K).max()


def test_neohookean_tangent_is_the_derivative_of_the_force(cube_mesh):
    mat = Material(1e5, 0.3, "neohookean")
    rng = np.random.default_rng(0)
    u = 2e-4 * rng.standard_normal(3 * cube_mesh.n_nodes)
    du = 1e-8 * rng.standard_normal(3 * cube_mesh.n_nodes)
    f0, K = neohookean_force_and_tangent(cube_mesh, mat, u)
    f1, _ = neohookean_force_and_tangent(cube_mesh, mat, u + du)
    f2, _ = neohookean_force_and_tangent(cube_mesh, mat, u - du)
    assert np.linalg.norm((f1 - f2) / 2 - K @ du) <= 1e-6 * np.linalg.norm(K @ du)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(material=(1e5, 0.3)), None),
        (dict(squeeze_m=0.06), "squeeze must be"),
        (dict(squeeze_m=-0.001), "squeeze must be"),
        (dict(center_m=[0.0, 0.0, 0.2]), "never touch"),
        (dict(approach=[0, 1, 0]), "parallel"),
        (dict(friction=-0.1), "friction"),
    ],
)
def test_bad_squeeze_input(lemon_mesh, kwargs, match):
    args = dict(center_m=[0, 0, 0], closing=[0, 1, 0], approach=[0, 0, 1], squeeze_m=0.004, material=Material(1e5, 0.3))
    args.update(kwargs)
    if match is None:
        with pytest.raises(TypeError, match="must be a ymlab.fem.Material"):
            squeeze(lemon_mesh, **args)
        return
    with pytest.raises(ValueError, match=match):
        squeeze(lemon_mesh, **args)


@pytest.mark.parametrize("E,nu,model,match", [
    (0.0, 0.3, "linear", "Young's modulus"), (-1e4, 0.3, "linear", "Young's modulus"), (math.nan, 0.3, "linear", "Young's modulus"),
    (1e5, 0.5, "linear", "Poisson's ratio"), (1e5, -1.0, "linear", "Poisson's ratio"), (1e5, math.nan, "linear", "Poisson's ratio"),
    (1e5, 0.3, "rubber", "unknown material model"),
])
def test_bad_material(E, nu, model, match):
    with pytest.raises(ValueError, match=match):
        Material(E, nu, model)


# ------------------------------------------------------------------ contact convergence (issue: notebook 08 stopped)
REGRESSION = Path(__file__).parent / "data" / "nu_active_set"


@pytest.fixture(scope="module")
def cycling_case():
    """The lemon mesh and grasp 10 of a fresh-clone run whose exact active set cycled at ν = nu_grid(...)[6]."""
    from ymlab.grasps import load_grasps
    from ymlab.meshes import TetMesh
    from ymlab.simulation import SimObject, nu_grid

    obj = SimObject("lemon", TetMesh.load(REGRESSION / "lemon_mesh.npz"))
    return obj, load_grasps(REGRESSION / "lemon_grasps.h5")[10], nu_grid((0.2, 0.45), 8)


def test_cycling_contact_case_converges_on_the_cone(cycling_case):
    from ymlab.simulation import SqueezeConfig, grasp_response

    obj, grasp, nus = cycling_case
    config = SqueezeConfig()
    r = grasp_response(obj, grasp, float(nus[6]), config, cache_dir=None)
    assert 0 < r.friction_band <= 1e-4
    # smooth in ν: between its neighbours on the grid, and close to their straight-line interpolation
    lo, hi = (grasp_response(obj, grasp, float(nus[k]), config, cache_dir=None) for k in (5, 7))
    f, f_lo, f_hi = (x.force_per_pa[-1].mean() for x in (r, lo, hi))
    assert f_lo < f < f_hi
    w = (nus[6] - nus[5]) / (nus[7] - nus[5])
    assert f == pytest.approx((1 - w) * f_lo + w * f_hi, rel=0.02)
    assert lo.friction_band == 0 and hi.friction_band == 0  # the exact path, untouched where it converges


def test_unconverged_contact_names_where(cycling_case, monkeypatch):
    import ymlab.fem
    from ymlab.fem import ContactConvergenceError
    from ymlab.simulation import SqueezeConfig, grasp_response

    monkeypatch.setattr(ymlab.fem, "CONTACT_BANDS", ())  # the exact iteration alone, on whole load steps: it cycles here
    monkeypatch.setattr(ymlab.fem, "MAX_STEP_HALVINGS", 0)
    obj, grasp, nus = cycling_case
    with pytest.raises(ContactConvergenceError, match=r"200 iterations \(object lemon, grasp 10, load_step 6/20, nu 0.4376") as info:
        grasp_response(obj, grasp, float(nus[6]), SqueezeConfig(), cache_dir=None)
    # the step's 200 iterations, then the near-pad retry's 200, which names itself
    assert info.value.iterations == 400 and "hint" in info.value.context and "near_pad_retry" in info.value.context


@pytest.mark.slow
def test_contact_stress_subset_converges(tmp_path):
    """The quick subset of benchmarks/contact_stress.py: 3 meshes × 2 grasps × ν × friction 0.7 and 0."""
    import json
    import subprocess
    import sys

    bench = Path(__file__).parent.parent / "benchmarks" / "contact_stress.py"
    out = subprocess.run([sys.executable, str(bench), "--quick", "--workers", "1", "--csv", str(tmp_path / "c.csv")],
                         capture_output=True, text=True, timeout=600)
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert out.returncode == 0 and result["failures"] == 0, result
    assert result["meshes"] == 9 and result["cases"] == result["converged"] + result["no_equilibrium_frictionless"] >= 60


def _one_sticking_node(mu=0.5):
    from ymlab.fem import NodeStatus, _ContactSet

    cs = _ContactSet(np.zeros((1, 3)), np.array([0]), np.eye(3), mu, 1.0)
    cs.status[:] = NodeStatus.STICK
    return cs


@pytest.mark.parametrize("excess, band, slips", [(1e-7, 0.0, True), (1e-7, 1e-6, False), (1e-5, 1e-6, True), (-1e-3, 0.0, False)])
def test_friction_update_slips_outside_the_banded_cone(excess, band, slips):
    """A sticking node whose tangential force exceeds μ f_n by ``excess`` (relative) slips unless the band covers it,
    and then slips against its tangential force."""
    from ymlab.fem import NodeStatus, _Linearised

    mu = 0.5
    cs = _one_sticking_node(mu)
    lam = np.array([2.0, mu * 2.0 * (1 + excess), 0.0])  # f_n = 2 N; f_t along the first tangent (the y axis)
    sys_ = _Linearised(np.array([0]), np.array([0]), np.array([False]), np.array([[1.0, 0, 0]]), np.zeros((3, 3)), np.zeros((3, 3)),
                       np.zeros(3), du=np.zeros((1, 3)), lam=lam, scale=2.0)
    new, new_dir = cs.status.copy(), cs.slip_dir.copy()
    ft = cs._friction_update(sys_, np.zeros((1, 3)), band, new, new_dir)
    assert ft[0] == pytest.approx([0, lam[1], 0])
    assert new[0] == (NodeStatus.SLIP if slips else NodeStatus.STICK)
    assert new_dir[0] == pytest.approx([0, -1, 0] if slips else [0, 0, 0])


def test_free_modes_are_the_rigid_motions_no_constraint_blocks():
    from ymlab.fem import _ContactSet

    X = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    cs = _ContactSet(X, np.array([0, 1, -1, -1]), np.eye(3), 0.0, 1.0)
    assert cs._free_modes(np.zeros((0, 12)), np.zeros((4, 3)), False).shape == (12, 6)
    G = np.zeros((2, 12))
    G[0, 0], G[1, 3] = 1.0, -1.0  # nodes 0 and 1 held along x: every rigid mode moves them alike, one is blocked
    Q = cs._free_modes(G, np.zeros((4, 3)), False)
    assert Q.shape == (12, 5) and np.abs(G @ Q).max() < 1e-12


def test_frictionless_contact_that_cycles_in_and_out_converges():
    """Found by benchmarks/contact_stress.py: the orange on gmsh's 6 mm mesh, thesis-sampler grasp 9, friction 0,
    cycled at load step 1 for 6 of the 9 ν; a band of 1e-8 on entering/leaving contact settles it."""
    import ymlab
    from ymlab.grasps import GraspSamplerConfig, sample_grasps
    from ymlab.meshes import gmsh_tetrahedralize
    from ymlab.simulation import SimObject, SqueezeConfig, grasp_response

    obj = SimObject("orange", gmsh_tetrahedralize(ymlab.make_object("orange"), 0.006))
    grasp = sample_grasps(ymlab.make_object("orange"), "orange", GraspSamplerConfig(n_grasps=10, mu=0.01, seed=0))[9]
    g = [grasp_response(obj, grasp, nu, SqueezeConfig(friction=0.0), cache_dir=None) for nu in (0.2, 0.3, 0.45)]
    f = [r.force_per_pa[-1].mean() for r in g]
    assert f[0] < f[1] < f[2] and all(r.friction_band <= 1e-4 for r in g)


def test_both_sparse_solvers_solve_the_stiffness_and_give_the_same_squeeze(lemon_mesh, monkeypatch):
    from ymlab.fem import _support_dofs, linear_stiffness, sparse_spd_solver

    K = linear_stiffness(lemon_mesh, Material(1e5, 0.3)).tocsr()
    free = np.setdiff1d(np.arange(K.shape[0]), _support_dofs(lemon_mesh.nodes))
    Kf = K[free][:, free]
    B = np.random.default_rng(0).normal(size=(len(free), 7))
    X = {b: sparse_spd_solver(Kf, b)(B) for b in ("cholmod", "superlu")}
    for x in X.values():
        assert np.abs(Kf @ x - B).max() < 1e-9 * np.abs(B).max()
    assert np.abs(X["cholmod"] - X["superlu"]).max() < 1e-9 * np.abs(X["superlu"]).max()
    with pytest.raises(ValueError, match="cholmod"):
        sparse_spd_solver(Kf, "lapack")
    forces = {}
    for b in ("cholmod", "superlu"):
        monkeypatch.setenv("YMLAB_SPARSE_SOLVER", b)
        r = squeeze(lemon_mesh, [0, 0, 0], [0, 1, 0], [1, 0, 0], 0.003, Material(1e5, 0.3), friction=0.7, n_steps=5)
        forces[b] = r.normal_forces_n
    assert forces["cholmod"] == pytest.approx(forces["superlu"], rel=1e-9)


def test_a_node_with_no_consistent_stick_slip_state_is_solved(monkeypatch):
    """tests/data/stick_slip_no_state: a load step where one node can neither stick nor slip consistently; the wide
    friction band, or else halving the load step, solves it, and both agree with a finer load path."""
    import ymlab.fem
    from ymlab.configs import SqueezeConfig
    from ymlab.fem import CONTACT_BANDS, ContactConvergenceError, Material, squeeze
    from ymlab.grasps import load_grasps
    from ymlab.meshes import TetMesh

    folder = Path(__file__).parent / "data" / "stick_slip_no_state"
    mesh, grasp = TetMesh.load(folder / "banana_mesh.npz"), load_grasps(folder / "banana_grasps.h5")[0]
    config = SqueezeConfig()

    def force(n_steps=config.fem_steps):
        r = squeeze(mesh, grasp.center_m, grasp.closing, grasp.approach, config.squeeze_m * config.fem_range, Material(1.0, 0.45),
                    config.gripper.pad, friction=config.friction, n_steps=n_steps)
        return r.force_n, max(s.friction_band for s in r.steps)

    f_default, band = force()
    assert band == CONTACT_BANDS[-1][0] == 1e-2  # the wide band was needed, and enough
    f_fine, _ = force(2 * config.fem_steps)
    assert f_default == pytest.approx(f_fine, rel=2e-3)
    monkeypatch.setattr(ymlab.fem, "CONTACT_BANDS", CONTACT_BANDS[:3])  # the bands of before
    f_halved, band = force()
    assert band < 1e-2 and f_halved == pytest.approx(f_fine, rel=2e-3)
    first = squeeze(mesh, grasp.center_m, grasp.closing, grasp.approach, config.squeeze_m * config.fem_range, Material(1.0, 0.45),
                    config.gripper.pad, friction=config.friction, n_steps=config.fem_steps).steps[0]
    assert first.halvings >= 1 and first.iterations > 600  # recorded: the split, and the failed attempts' work
    monkeypatch.setattr(ymlab.fem, "MAX_STEP_HALVINGS", 0)  # no remedy: the failure CI saw
    monkeypatch.setattr(ymlab.fem, "NEAR_PAD_MARGIN_R", 0.0)
    with pytest.raises(ContactConvergenceError, match=r"200 iterations.*load_step 1/20, nu 0.45, friction 0.7"):
        force()


@pytest.mark.slow
def test_two_contacts_with_no_equilibrium_are_solved_by_retaining_the_nodes_near_the_pads(monkeypatch):
    """tests/data/two_contacts_no_equilibrium: a capsule's side lies along the pads, so the first node touching
    each pad can sit at opposite ends of it, on a line oblique to the pads by more than the friction angle; no
    stick/slip state of those two nodes is in equilibrium, for any number of load steps. Retaining the nodes near
    the pads (``NEAR_PAD_MARGIN_R``) solves it: 10, 20 and 30 load steps agree to 0.05 %, and a smaller μ, which
    never needed the fallback, is unchanged by it and near."""
    import ymlab.fem
    from ymlab.configs import SqueezeConfig
    from ymlab.fem import ContactConvergenceError, Material, squeeze
    from ymlab.grasps import load_grasps
    from ymlab.meshes import TetMesh

    folder = Path(__file__).parent / "data" / "two_contacts_no_equilibrium"
    mesh, grasp = TetMesh.load(folder / "capsule_mesh.npz"), load_grasps(folder / "capsule_grasps.h5")[4]
    config = SqueezeConfig()

    def force(n_steps=config.fem_steps, friction=config.friction):
        return squeeze(mesh, grasp.center_m, grasp.closing, grasp.approach, config.squeeze_m * config.fem_range, Material(1.0, 0.3),
                       config.gripper.pad, friction=friction, n_steps=n_steps).force_n

    f = {n: force(n) for n in (10, 20, 30)}
    assert max(f.values()) / min(f.values()) - 1 < 5e-4
    f_half = force(friction=0.5)
    monkeypatch.setattr(ymlab.fem, "NEAR_PAD_MARGIN_R", 0.0)  # without the fallback
    assert force(friction=0.5) == f_half  # never needed it: the same path, to the last bit
    assert f_half == pytest.approx(f[20], rel=0.02)
    with pytest.raises(ContactConvergenceError, match=r"retained_nodes 5.*step_halvings 3, halved_load_step 1/20"):
        force()


def test_grasps_of_one_mesh_share_one_factorisation_and_give_the_same_forces(lemon_mesh, monkeypatch):
    """The supported stiffness depends on the mesh and the material only, so grasps of one object reuse one
    factorisation (``fem._supported_stiffness``): a squeeze on a cached factor equals, to the last bit, the same
    squeeze on a fresh one; another material or a changed mesh gets its own; the cache keeps at most
    ``FACTORISATION_CACHE_SIZE`` factors."""
    import ymlab.fem as fem

    grasps = [([0, 0, 0], [0, 1, 0], [0, 0, 1]), ([0.004, 0, 0.002], [0, 1, 0.1], [0, 0, 1])]
    fresh = []
    for g in grasps:
        fem._FACTORISATIONS.clear()
        fresh.append(squeeze(lemon_mesh, *g, 0.004, Material(1.0, 0.3)))
    fem._FACTORISATIONS.clear()
    calls = []
    real = fem.sparse_spd_solver
    monkeypatch.setattr(fem, "sparse_spd_solver", lambda A, backend=None: calls.append(A.shape) or real(A, backend))
    shared = [squeeze(lemon_mesh, *g, 0.004, Material(1.0, 0.3)) for g in grasps]
    assert len(calls) == 1  # one factorisation for both grasps
    for a, b in zip(fresh, shared):
        np.testing.assert_array_equal(a.normal_forces_n, b.normal_forces_n)
        np.testing.assert_array_equal(a.steps[-1].displacement_m, b.steps[-1].displacement_m)
    squeeze(lemon_mesh, *grasps[0], 0.004, Material(1.0, 0.45))
    moved = type(lemon_mesh)(lemon_mesh.nodes * 1.01, lemon_mesh.tets)
    squeeze(moved, *grasps[0], 0.004, Material(1.0, 0.3))
    assert len(calls) == 3  # another ν, another mesh: a factorisation each
    monkeypatch.setattr(fem, "FACTORISATION_CACHE_SIZE", 2)
    squeeze(lemon_mesh, *grasps[0], 0.004, Material(2.0, 0.3))
    assert len(fem._FACTORISATIONS) == 2


@pytest.mark.parametrize("friction", [0.0, 0.7])
def test_a_mirrored_object_under_the_mirrored_grasp_gives_the_same_force(lemon_mesh, friction):
    """Isotropic linear elasticity and Coulomb contact are invariant under reflection: the lemon mirrored in
    x = 0 (its tetrahedra re-ordered to keep their orientation), squeezed at the mirrored grasp, gives the same
    force and the mirrored displacements (what ``model.mirror_pairs`` relies on to keep its labels exact)."""
    from ymlab.meshes import TetMesh

    M = np.diag([-1.0, 1.0, 1.0])
    mirrored = TetMesh(lemon_mesh.nodes @ M, lemon_mesh.tets[:, [1, 0, 2, 3]])
    center, closing, approach = np.array([0.004, 0.0, 0.002]), np.array([0.0, 1.0, 0.1]), np.array([0.1, 0.0, 1.0])
    a = squeeze(lemon_mesh, center, closing, approach, 0.004, Material(1e5, 0.3), friction=friction)
    b = squeeze(mirrored, M @ center, M @ closing, M @ approach, 0.004, Material(1e5, 0.3), friction=friction)
    assert b.force_n == pytest.approx(a.force_n, rel=1e-9)
    scale = np.abs(a.steps[-1].displacement_m).max()
    assert np.abs(b.steps[-1].displacement_m - a.steps[-1].displacement_m @ M).max() <= 1e-9 * scale
    unmirrored = squeeze(mirrored, center, closing, approach, 0.004, Material(1e5, 0.3), friction=friction)
    assert abs(unmirrored.force_n / a.force_n - 1) > 5e-3  # the grasp matters: measured 2.3-2.5 % apart


def test_flexibility_between_retained_dofs_grows_consistently_and_gives_back_their_displacements(monkeypatch):
    from ymlab.fem import Material, _Flexibility, _supported_stiffness
    from ymlab.meshes import box_tet_mesh

    monkeypatch.setattr(_Flexibility, "BLOCK", 16)  # several blocks of right-hand sides per growth step

    mesh = box_tet_mesh([0.04, 0.03, 0.02], [6, 5, 4])
    supported = _supported_stiffness(mesh, Material(1e5, 0.3))
    support = np.unique(supported.s // 3)
    top = np.flatnonzero(np.isclose(mesh.nodes[:, 2], mesh.nodes[:, 2].max()))
    dofs = lambda nodes: (3 * np.unique(np.concatenate([support, nodes]))[:, None] + np.arange(3)).ravel()  # noqa: E731
    grown = _Flexibility(supported)
    for k in (5, 17, len(top)):  # retained nodes added in three steps, as contact spreads
        r = dofs(top[:k])
        S = grown.stiffness(r)
    assert grown.C.shape == (len(r) - 6, len(r) - 6) and np.allclose(grown.C, grown.C.T, rtol=1e-10, atol=1e-12 * np.abs(grown.C).max())  # m x m, not 3N x m
    assert np.allclose(S, _Flexibility(supported).stiffness(r), rtol=1e-9, atol=1e-9 * np.abs(S).max())  # the same as all at once
    rng = np.random.default_rng(0)
    U_r = rng.normal(size=(len(r), 2)) * 1e-4
    U = grown.fields(r, S, U_r)
    assert U.shape == (3 * mesh.n_nodes, 2)
    assert np.allclose(U[r], U_r, rtol=0, atol=1e-9 * np.abs(U_r).max())  # the field passes through the retained displacements
    free = np.setdiff1d(np.arange(3 * mesh.n_nodes), r)
    from ymlab.fem import linear_stiffness

    K = linear_stiffness(mesh, Material(1e5, 0.3))
    assert np.abs(K[free] @ U).max() < 1e-8 * np.abs(K[r] @ U).max()  # no load on the DOFs not retained


@pytest.mark.parametrize("friction", [0.0, 0.7])
def test_mortar_contact_on_a_whole_face_is_hooke_and_in_equilibrium(cube_mesh, lemon_mesh, friction):
    """With pads larger than the cube's faces, every mortar point's weighted gap closing is every face node's gap
    closing (the face's mass matrix is invertible): frictionless, the same squeeze as node contact, uniform
    compression F = E A ε; with friction, close to it; and on the lemon, equilibrium and the cone at every node."""
    E, strain = 3.1e4, 0.01
    r = cube_squeeze(cube_mesh, strain, Material(E, 0.3), friction=friction, n_steps=2, contact="mortar")
    node = cube_squeeze(cube_mesh, strain, Material(E, 0.3), friction=friction, n_steps=2)
    if friction == 0:
        assert r.force_n == pytest.approx(node.force_n, rel=1e-9) and r.force_n == pytest.approx(E * L * L * strain, rel=1e-9)
    else:  # the edge nodes slip; weighted points slip otherwise (measured 0.7 % apart)
        assert r.force_n == pytest.approx(node.force_n, rel=0.02) and r.force_n > E * L * L * strain
    lemon = squeeze(lemon_mesh, [0.004, 0, 0.002], [0, 1, 0.1], [0, 0, 1], 0.005, Material(1e5, 0.3), friction=friction, contact="mortar")
    for step in lemon.steps:
        f0, f1 = step.normal_force_n
        assert f0 > 0 and abs(f0 - f1) / f0 < 1e-6
        assert np.linalg.norm(np.vstack(step.contact_forces_n).sum(axis=0)) < 1e-6 * f0
        for pad, (f, stick) in enumerate(zip(step.contact_forces_n, step.sticking)):
            n = lemon.frame[0] * (1 if pad == 0 else -1)
            fn = f @ n
            assert (fn > -1e-9 * f0).all()  # each node's share of non-negative point forces
            assert (np.linalg.norm(f - np.outer(fn, n), axis=1) <= friction * fn * (1 + 1e-8) + 1e-12 * f0).all()


def test_mortar_points_integrate_the_pad_rectangle_cut_through_the_elements():
    """A 6 × 5 mm pad on a 20 mm cube's face of 5 mm elements: the mortar points' ∫ N_i dA add up to the pad's
    area, cut through the elements, and their first moment to the area times the pad's centre (∫ x dA = Σ_i x_i
    ∫ N_i dA on a flat face); each point is a weighted average (rows of P non-negative, summing to 1)."""
    from ymlab.fem import pad_contact_points
    from ymlab.gripper import grasp_frame
    from ymlab.meshes import box_tet_mesh

    mesh = box_tet_mesh((0.02, 0.02, 0.02), (4, 4, 4))
    frame = grasp_frame([1, 0, 0], [0, 0, 1])
    pads = PadGeometry(length_m=0.006, width_m=0.005)
    for centre in ([0, 0, 0], [0, 0.0013, -0.0021]):
        pts = pad_contact_points(mesh, centre, frame, pads, "mortar")
        for k in (0, 1):
            on = pts.pad == k
            assert pts.area_m2[on].sum() == pytest.approx(0.006 * 0.005, rel=1e-12)
            moment = pts.area_m2[on] @ (pts.P[np.flatnonzero(on)] @ mesh.nodes)
            assert moment[1:] == pytest.approx(0.006 * 0.005 * np.array(centre[1:]), abs=1e-15)
        P = pts.P.toarray()
        assert (P >= 0).all() and np.allclose(P.sum(axis=1), 1, atol=1e-12)
        nodes = pad_contact_points(mesh, centre, frame, pads, "node")
        assert len(pts) > len(nodes)  # the nodes whose elements the outline cuts
    with pytest.raises(ValueError, match="contact must be one of"):
        pad_contact_points(mesh, [0, 0, 0], frame, pads, "segment")


def test_mortar_force_grows_smoothly_with_the_pad_where_node_contact_steps():
    """A pad narrower than the cube's face, widened from 9 to 11 mm on 2.5 mm elements: with node contact the force
    takes two values (a row of nodes is in or out at 10 mm); with mortar contact it grows at every step, though not
    evenly (its weighted gaps still press the elements the outline cuts; the outline-following mesh is exact)."""
    from ymlab.meshes import box_tet_mesh

    mesh = box_tet_mesh((0.02, 0.02, 0.02), (8, 8, 8))
    widths = np.linspace(0.009, 0.011, 5)

    def force(w, contact):
        pads = PadGeometry(length_m=0.012, width_m=w)
        return squeeze(mesh, [0, 0, 0], [1, 0, 0], [0, 0, 1], 0.001, Material(1e5, 0.3), pads, friction=0.7, n_steps=2,
                       contact=contact).force_n

    node = np.array([force(w, "node") for w in widths])
    mortar = np.array([force(w, "mortar") for w in widths])
    assert len(np.unique(np.round(node / node[0], 9))) == 2
    assert (np.diff(mortar) > 1e-3 * mortar[0]).all()


def _pure_bending_m(x: np.ndarray, curvature_per_m: float, nu: float) -> np.ndarray:
    """Pure bending about y (σ_xx = E κ z, every other stress 0): u = (κxz, −νκyz, −κ(x² + ν(z² − y²))/2), m.
    Quadratic in x, and in equilibrium with no body force."""
    k = curvature_per_m
    return np.c_[k * x[:, 0] * x[:, 2], -nu * k * x[:, 1] * x[:, 2], -k / 2 * (x[:, 0] ** 2 + nu * (x[:, 2] ** 2 - x[:, 1] ** 2))]


def test_quadratic_mesh_adds_one_node_per_edge_and_keeps_the_surface(lemon_mesh):
    q = lemon_mesh.quadratic()
    assert q.order == 2 and q.tets.shape == (lemon_mesh.n_tets, 10) and q.n_nodes == lemon_mesh.n_nodes + len(q.edges)
    corners = lemon_mesh.nodes[q.tets[:, :4]]
    from ymlab.meshes import TET10_EDGES

    assert np.abs(q.nodes[q.tets[:, 4:]] - corners[:, TET10_EDGES].mean(axis=2)).max() < 1e-15  # edge nodes at the midpoints
    s = q.surface()
    assert s.is_watertight and s.volume == pytest.approx(lemon_mesh.surface().volume, rel=1e-12)
    assert len(q.surface_faces) == 4 * len(lemon_mesh.surface_faces)


def test_quadratic_stiffness_matches_scikit_fem(lemon_mesh):
    """Ten-node tetrahedra against scikit-fem's ElementTetP2 on the same mesh, DOFs matched by edge."""
    skfem = pytest.importorskip("skfem")
    from skfem.models.elasticity import lame_parameters, linear_elasticity

    mat = Material(2.5e5, 0.3)
    q = lemon_mesh.quadratic()
    K = linear_stiffness(q, mat)
    m = skfem.MeshTet(lemon_mesh.nodes.T.copy(), lemon_mesh.tets.T.copy())
    basis = skfem.Basis(m, skfem.ElementVector(skfem.ElementTetP2()))
    K_ref = skfem.asm(linear_elasticity(*lame_parameters(mat.E_pa, mat.nu)), basis)
    dofs = np.empty((q.n_nodes, 3), int)
    dofs[: lemon_mesh.n_nodes] = basis.nodal_dofs.T
    edges = np.sort(m.edges.T, axis=1)
    dofs[q.edge_nodes(edges[:, 0], edges[:, 1])] = basis.edge_dofs.T
    perm = dofs.ravel()
    assert abs(K - K_ref[perm][:, perm]).max() <= 1e-12 * abs(K_ref).max()


def test_quadratic_elements_are_exact_for_pure_bending_where_linear_ones_are_not(lemon_mesh):
    """The quadratic patch test: with every node on the pure-bending field, the interior nodes are in equilibrium
    (to rounding) on ten-node tetrahedra; linear ones on the same unstructured mesh leave a residual. Rigid
    motions cost nothing on both."""
    mat = Material(1e5, 0.3)
    residual = {}
    for mesh in (lemon_mesh, lemon_mesh.quadratic()):
        K = linear_stiffness(mesh, mat)
        x = mesh.nodes
        for w in np.eye(3):
            assert abs(K @ np.tile(w, len(x))).max() < 1e-12 * abs(K).max()
            assert abs(K @ np.cross(w, x).ravel()).max() < 1e-12 * abs(K).max()
        f = (K @ _pure_bending_m(x, 2.0, mat.nu).ravel()).reshape(-1, 3)
        interior = np.setdiff1d(np.arange(mesh.n_nodes), mesh.surface_nodes)
        residual[mesh.order] = np.abs(f[interior]).max() / np.abs(f).max()
    assert residual[2] < 1e-12 < 1e-3 < residual[1]


def test_quadratic_cube_matches_hooke(cube_mesh):
    E, strain = 3.1e4, 0.01
    q = cube_mesh.quadratic()
    r = cube_squeeze(q, strain, Material(E, 0.3), n_steps=1)
    assert r.force_n == pytest.approx(E * L * L * strain, rel=1e-9)
    top = np.isclose(q.nodes[:, 1], L / 2)
    assert top.sum() > (cube_mesh.nodes[:, 1] == L / 2).sum()  # edge nodes too
    assert r.steps[-1].displacement_m[top, 1] == pytest.approx(0.3 * strain * L / 2, rel=1e-6)


@pytest.mark.parametrize("model,contact", [("neohookean", "node"), ("linear", "mortar")])
def test_quadratic_mesh_refuses_what_it_does_not_support(cube_mesh, model, contact):
    with pytest.raises(ValueError, match="ten-node tetrahedra"):
        cube_squeeze(cube_mesh.quadratic(), 0.01, Material(1e5, 0.3, model), n_steps=1, contact=contact)
    from ymlab.meshes import QuadraticTetMesh

    with pytest.raises(TypeError, match="linear tetrahedra"):
        QuadraticTetMesh(cube_mesh.quadratic())


@pytest.mark.parametrize("friction", [pytest.param(0.1, marks=pytest.mark.slow), 0.0, math.inf])
def test_reduced_contact_system_gives_the_full_systems_solution(lemon_mesh, friction, monkeypatch):
    """Node contact solves its KKT system reduced to the DOFs no constraint fixes (``_solve_kkt_nodes``): the same
    squeeze as the full system (``REDUCED_KKT = False``, what mortar contact solves) to rounding, iteration for
    iteration, with sticking and slipping nodes (μ 0.1, on four- and ten-node tetrahedra), frictionless and bonded."""
    from ymlab.fem import _ContactSet

    for mesh in (lemon_mesh, lemon_mesh.quadratic()) if friction == 0.1 else (lemon_mesh,):
        results = {}
        for reduced in (False, True):
            monkeypatch.setattr(_ContactSet, "REDUCED_KKT", reduced)
            results[reduced] = squeeze(mesh, [0, 0, 0], [0, 1, 0], [1, 0, 0], 0.006, Material(1e5, 0.3), friction=friction, n_steps=6)
        full, reduced = results[False], results[True]
        assert [s.iterations for s in reduced.steps] == [s.iterations for s in full.steps]
        assert reduced.normal_forces_n == pytest.approx(full.normal_forces_n, rel=1e-10)
        u_full, u_reduced = full.steps[-1].displacement_m, reduced.steps[-1].displacement_m
        assert np.abs(u_reduced - u_full).max() < 1e-9 * np.abs(u_full).max()
        for a, b in zip(full.steps[-1].contact_forces_n, reduced.steps[-1].contact_forces_n):
            assert np.abs(a - b).max() < 1e-9 * np.abs(a).max()
        sticking = np.concatenate(full.steps[-1].sticking)
        if friction == 0.1:
            assert sticking.any() and not sticking.all()  # both kinds of contact row were in the reduced system
        for a, b in zip(full.steps, reduced.steps):
            assert [list(s) for s in a.sticking] == [list(s) for s in b.sticking]


def test_reduced_contact_system_in_the_neohookean_newton_steps(cube_mesh, monkeypatch):
    """The Neo-Hookean squeeze's Newton steps condense a new tangent each time: the reduced system gives the full
    one's squeeze there too (a cube between large pads at 10 % strain, sticking, slipping and frictionless)."""
    from ymlab.fem import _ContactSet

    for friction in (0.3, 0.0):
        forces, iters = {}, {}
        for reduced in (False, True):
            monkeypatch.setattr(_ContactSet, "REDUCED_KKT", reduced)
            r = cube_squeeze(cube_mesh, 0.1, Material(1e5, 0.3, "neohookean"), friction=friction, n_steps=3)
            forces[reduced], iters[reduced] = r.normal_forces_n, [s.iterations for s in r.steps]
        assert iters[True] == iters[False]
        assert forces[True] == pytest.approx(forces[False], rel=1e-10)


def test_a_box_squeezed_corner_to_corner_is_refused_where_friction_cannot_hold_it():
    """A 40 mm cube turned 30° about the approach axis: each pad first touches an edge, and the two edges lie on a
    line 15° off the closing axis, so a rigid cube would need Coulomb's μ ≥ tan 15° ≈ 0.27 at the edges to take the
    couple of the two normal forces. Frictionless (and at μ = 0.1) it turns out of the pads and the squeeze is
    refused; at μ = 0.3 both pads carry force at every load step (the FEM holds it at μ = 0.2 already: the edges
    indent and spread the contact, which a rigid cube cannot). Faces flush with the pads hold without friction."""
    from ymlab.meshes import box_tet_mesh

    mesh = box_tet_mesh((0.04, 0.04, 0.04), (8, 8, 8))
    turned = [math.cos(math.radians(30)), math.sin(math.radians(30)), 0.0]

    def squeezed(closing, mu):
        return squeeze(mesh, [0, 0, 0], closing, [0, 0, 1], 0.002, Material(1e5, 0.3), friction=mu)

    for mu in (0.0, 0.1):
        with pytest.raises(ValueError, match="cannot hold the object"):
            squeezed(turned, mu)
    held = squeezed(turned, 0.3)
    assert min(s.normal_force_n.min() for s in held.steps) > 0.05  # N: the first step's is 0.072 N
    flush = squeezed([1, 0, 0], 0.0)
    assert flush.force_n > held.force_n > 0.3 * flush.force_n  # the edges indent more easily than the faces (1.47 and 3.40 N)


def test_mean_rotation_is_exact_for_rigid_turns_and_blind_to_strain():
    """ω = (1/2V) ∫ curl u dV: a rigid turn plus a translation gives its ω back, a symmetric strain field none, on
    four- and ten-node tetrahedra; on ten-node ones also a quadratic field, u = (y², 0, 0), whose curl is −2y ẑ, so
    ω_z is minus the volume centroid's y. The box's nodes are jittered: on its axis-aligned faces u_x would be
    constant where ∂u_x/∂y is integrated, and the corners alone would give the right mean."""
    from ymlab.fem import mean_rotation
    from ymlab.meshes import box_tet_mesh

    rng = np.random.default_rng(3)
    box = box_tet_mesh((0.04, 0.03, 0.02), (4, 3, 2))
    linear = type(box)(box.nodes + [0.01, 0.02, 0.0] + np.random.default_rng(0).normal(scale=1.5e-3, size=box.nodes.shape), box.tets)
    assert np.all(linear.volumes > 0.2 * box.volumes.min())  # jittered, not folded
    omega, shift, strain = rng.normal(scale=0.05, size=3), rng.normal(scale=1e-3, size=3), rng.normal(scale=0.01, size=(3, 3))
    for mesh in (linear, linear.quadratic()):
        X = mesh.nodes
        assert mean_rotation(mesh, shift + np.cross(omega, X)) == pytest.approx(omega, abs=1e-15)
        assert np.abs(mean_rotation(mesh, X @ (strain + strain.T))).max() < 1e-13 * np.abs(strain).max()
    quadratic = linear.quadratic()
    u = np.zeros_like(quadratic.nodes)
    u[:, 0] = quadratic.nodes[:, 1] ** 2
    y_centroid = linear.volumes @ linear.nodes[linear.tets][:, :, 1].mean(axis=1) / linear.volumes.sum()
    assert mean_rotation(quadratic, u) == pytest.approx([0, 0, -y_centroid], abs=1e-15)  # ω_z = −½ ∂u_x/∂y = −y, averaged
    corners_only = mean_rotation(linear, u[: linear.n_nodes])  # the same field on four-node elements: not exact
    assert abs(corners_only[2] + y_centroid) > 1e-6
    with pytest.raises(ValueError, match="a displacement per node"):
        mean_rotation(linear, u)


def test_a_frictionless_box_turned_in_the_pads_turns_beyond_linear_kinematics():
    """A 40 mm cube turned 10° about the approach axis, squeezed by 2 mm: without friction the pads touch the
    tilted faces along one edge of their footprint and the cube turns (a rigid cube would need 2.4 mm of closure
    to turn flush, so it would carry no force). Linear kinematics turns it flush after a quarter of the squeeze
    (ω ≈ tan 10°) and then presses it: a force, but from a turn of 7° that it follows only to first order, which
    ``rotation_error_m`` measures (26 % of each pad's travel). With μ 0.7 it hardly turns; flush, it does not."""
    from ymlab.meshes import box_tet_mesh

    mesh = box_tet_mesh((0.04, 0.04, 0.04), (8, 8, 8))
    turned = [math.cos(math.radians(10)), math.sin(math.radians(10)), 0.0]

    def squeezed(closing, mu):
        return squeeze(mesh, [0, 0, 0], closing, [0, 0, 1], 0.002, Material(1e5, 0.3), friction=mu)

    free, held, flush = squeezed(turned, 0.0), squeezed(turned, 0.7), squeezed([1, 0, 0], 0.0)
    assert free.rotation_rad(4) == pytest.approx(math.tan(math.radians(10)), rel=0.05)  # measured: 0.173 at a quarter
    assert free.rotation_rad() > 0.1 and free.rotation_error_m() > 0.1 * 0.001  # measured: 0.123 rad, 0.26 of 1 mm
    assert held.rotation_rad() < 0.01 and held.rotation_error_m() < 0.01 * 0.001  # measured: 0.0063 rad, 0.0007
    assert flush.rotation_rad() < 1e-3  # measured: 2.5e-4 rad
