"""References the dataset's model did not make: Hertz's sphere on a graded exact-sphere mesh, Richardson
extrapolation, the graded size field and the contacts of a grasp."""
import math

import numpy as np
import pytest
import trimesh

from ymlab.fem import Material, squeeze
from ymlab.grasps import Grasp
from ymlab.meshes import SizeField, gmsh_sphere
from ymlab.references import (
    contact_radius_from_forces,
    finite_ball_force_ratio,
    grasp_contacts_m,
    hertz_ball_squeeze,
    hertz_contact_radius_m,
    hertz_force_n,
    richardson,
)

R, E, NU = 0.025, 1e5, 0.3


def test_richardson_recovers_a_known_limit_and_order():
    h = np.array([2e-3, 2e-3 / math.sqrt(2), 1e-3, 1e-3 / math.sqrt(2)])
    f = 2.0 + 0.5e3 * h ** 1.5
    est = richardson(h, f)
    assert est.monotone and est.order == pytest.approx(1.5, rel=1e-9) and est.value == pytest.approx(2.0, rel=1e-12)
    assert est.relative_error(f[0]) == pytest.approx((f[0] - 2.0) / 2.0, rel=1e-9)
    assert est.reliable and not richardson(h, [1.0, 0.9, 0.81, 0.8]).reliable  # an order of 6.6: not yet asymptotic
    wobbly = richardson(h, [1.0, 0.9, 0.95, 0.93])  # the change flips sign: no extrapolation, the finest value
    assert not wobbly.monotone and wobbly.value == 0.93 and math.isnan(wobbly.order)
    assert not richardson(h, [1.0, 0.99, 0.97, 0.9]).monotone  # the change grows: not converging yet
    with pytest.raises(ValueError, match="three levels"):
        richardson(h[:2], f[:2])


def test_a_fixed_order_extrapolates_two_levels_and_held_out_orders_are_chosen_without_the_grasp():
    from ymlab.references import best_extrapolation_order, fixed_order_extrapolation, held_out_extrapolation_errors

    r = math.sqrt(2)
    h = 2e-3
    assert fixed_order_extrapolation(2 + 3e2 * h ** 1.3, 2 + 3e2 * (h / r) ** 1.3, r, 1.3) == pytest.approx(2.0, rel=1e-12)
    # twelve grasps converging with order 1.3, different limits and constants: the order is recovered, in and out of sample
    rng = np.random.default_rng(0)
    limit, C = rng.uniform(1, 3, 12), rng.uniform(50, 500, 12)
    coarse, fine = limit + C * h ** 1.3, limit + C * (h / r) ** 1.3
    assert best_extrapolation_order(coarse, fine, limit, r) == pytest.approx(1.3)
    assert np.abs(held_out_extrapolation_errors(coarse, fine, limit, r)).max() < 1e-12
    # one grasp of another order: left out, its order is the others' (1.3), so its error is what 1.3 gives it
    C2 = 0.1 * limit[0] / h ** 2  # 10 % above its limit on the coarse level
    coarse[0], fine[0] = limit[0] + C2 * h ** 2, limit[0] + C2 * (h / r) ** 2
    err = held_out_extrapolation_errors(coarse, fine, limit, r)
    assert err[0] == pytest.approx(fixed_order_extrapolation(coarse[0], fine[0], r, 1.3) / limit[0] - 1, rel=1e-9) and err[0] < -0.01
    groups = ["a"] * 6 + ["b"] * 6
    assert np.abs(held_out_extrapolation_errors(coarse, fine, limit, r, groups)[6:]).max() < 1e-12  # group b is all order 1.3
    # two grasps of order 1 (small constants) and two of order 2 (large): left out, an order-2 grasp gets the others'
    # best order, 1 (two exact, one off: median 0); had it been in the fit, order 2 would have won (errors b/2 < a/2)
    lim, h2 = np.ones(4), h / r
    C4, p4 = np.array([0.5, 0.5, 3e4, 3e4]), np.array([1.0, 1.0, 2.0, 2.0])
    c4, f4 = lim + C4 * h ** p4, lim + C4 * h2 ** p4
    assert best_extrapolation_order(c4, f4, lim, r) == 2.0  # all four in the fit
    err = held_out_extrapolation_errors(c4, f4, lim, r)
    assert err[3] == pytest.approx(fixed_order_extrapolation(c4[3], f4[3], r, 1.0) - 1, rel=1e-12) and abs(err[3]) > 0.05
    with pytest.raises(ValueError, match="finite"):
        best_extrapolation_order(c4, f4, [1, 1, np.nan, 1], r)
    with pytest.raises(ValueError, match="ratio"):
        fixed_order_extrapolation(1.0, 0.9, 1.0)
    with pytest.raises(ValueError, match="order"):
        fixed_order_extrapolation(1.0, 0.9, r, 0.0)
    with pytest.raises(ValueError, match="two groups"):
        held_out_extrapolation_errors(coarse, fine, limit, r, ["a"] * 12)


@pytest.mark.slow
def test_two_level_extrapolations_of_a_ball_agree_from_one_pair_of_meshes_to_the_next():
    """A shape notebook 20 did not calibrate the order on: a ball of radius 25 mm squeezed 3 mm by the standard
    pads, whose 10 mm width cuts the contact patch, on outline-following meshes at 2, 1.41 and 1 mm. The force
    falls by 3.6 % and 1.6 % per level; the fixed-order extrapolations from the first and the last pair lie below
    the 1 mm level by 6 % and 3 % and agree within 5 % (measured 3.0 %; 0.6 % on the meshes gmsh made before
    their curves were fixed by `patch_curves`: how much one mesh realisation moves a two-level extrapolation).
    This checks consistency, not accuracy: refined to 0.5 mm (README, notebook 20's section), the ball's g∞ lies
    3.3 % above the first pair's value, outside the convergence target's 2 %."""
    from ymlab.references import fixed_order_extrapolation, refinement_study

    ball = trimesh.creation.icosphere(subdivisions=4, radius=R)
    grasp = Grasp(np.array([0.0013, -0.0007, 0.0]), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]))
    base = SizeField(6e-3, (), 2e-3, 0.5 * math.hypot(0.020, 0.010), 0.4)  # what graded_mesh(ball, grasp, 2e-3) grades with
    _, g = refinement_study(ball, grasp, 3e-3, base, levels=3, conform=True).sizes_and_values()
    assert g[0] > g[1] > g[2] and g[0] / g[2] - 1 > 0.04
    first, last = (fixed_order_extrapolation(g[k], g[k + 1], math.sqrt(2)) for k in range(2))
    assert abs(first / last - 1) < 0.05 and max(first, last) < g[2] * 0.985


def test_size_field_grades_from_its_points_and_scales_everywhere():
    field = SizeField(6e-3, [(0, 0, 0)], 1e-3, 2e-3, 0.5)
    assert field((0, 0, 1e-3)) == 1e-3 and field((0, 0, 4e-3)) == pytest.approx(2e-3) and field((0, 0, 1.0)) == 6e-3
    half = field.scaled(0.5)
    for x in [(0, 0, 1e-3), (0, 3e-3, 3e-3), (0.01, 0, 0), (0, 0, 1.0)]:
        assert half(x) == pytest.approx(0.5 * field(x))
    assert SizeField(4e-3)((1, 2, 3)) == 4e-3
    with pytest.raises(ValueError, match="size_near <= size_far"):
        SizeField(1e-3, [(0, 0, 0)], 2e-3)
    # the plain-float field gmsh calls is the formula as numpy computes it, to the last bit (the meshes stay the same)
    rng = np.random.default_rng(3)
    two = SizeField(6e-3, rng.normal(scale=0.02, size=(2, 3)), 1.5e-3, 11e-3, 0.4)
    for x in rng.normal(scale=0.03, size=(500, 3)):
        d = np.sqrt(((np.asarray(two.points_m) - x) ** 2).sum(axis=1)).min()
        assert two(x) == min(6e-3, 1.5e-3 + 0.4 * max(0.0, d - 11e-3))


@pytest.fixture(scope="module")
def hertz_squeezes():
    """A 25 mm ball between two large frictionless pads, 0.6 mm in total (δ = 0.3 mm per contact, a ≈ 2.7 mm),
    on exact-sphere meshes graded around the poles, refined by √2 twice."""
    delta = 0.3e-3
    return delta, [hertz_ball_squeeze(k, delta, R, E, NU) for k in range(3)]


def test_ball_mesh_is_the_exact_sphere_and_graded():
    mesh = gmsh_sphere(R, SizeField(6e-3, [(0, 0, R)], 1e-3, 2e-3, 0.4))
    r = np.linalg.norm(mesh.nodes[mesh.surface_nodes], axis=1)
    assert np.abs(r - R).max() < 1e-9 * R
    assert mesh.volumes.sum() == pytest.approx(4 / 3 * math.pi * R ** 3, rel=0.02)  # chords inside the sphere
    edges = np.linalg.norm(mesh.nodes[mesh.tets[:, 0]] - mesh.nodes[mesh.tets[:, 1]], axis=1)
    near = np.linalg.norm(mesh.nodes[mesh.tets[:, 0]] - (0, 0, R), axis=1) < 2e-3
    far = mesh.nodes[mesh.tets[:, 0], 2] < -0.01
    assert np.median(edges[near]) < 1.6e-3 < 4e-3 < np.median(edges[far])


def test_hertz_contact_radius_and_the_force_converging_from_above(hertz_squeezes):
    """Hertz's a(F) is local (a finite ball leaves it Hertzian), so it is checked within 5 % on every level
    (measured: 1-4 %). The force falls monotonically with refinement and stays above Hertz's: a finite ball is
    stiffer than Hertz's half-spaces (6.4 % to first order at this squeeze, Tatara's linear term), and linear
    tetrahedra are stiff."""
    delta, runs = hertz_squeezes
    ratios = []
    for mesh, r in runs:
        step = r.steps[-1]
        assert step.normal_force_n[0] == pytest.approx(step.normal_force_n[1], rel=1e-6)
        for k in range(2):
            a = contact_radius_from_forces(mesh.nodes[step.contact_nodes[k]], step.contact_forces_n[k], [0, 0, 0], [0, 0, 1])
            assert a == pytest.approx(hertz_contact_radius_m(E, NU, R, step.normal_force_n[k]), rel=0.05)
        ratios.append(r.force_n / hertz_force_n(E, NU, R, delta))
    assert ratios[0] > ratios[1] > ratios[2] > 1.0
    est = richardson([2e-3 * 2 ** (-k / 2) for k in range(3)], ratios)
    assert est.monotone and 1.0 < est.order < 3.0
    # Tatara's linear term (J. Eng. Mater. Technol. 113:285, 1991) for a 25 mm ball, ν = 0.3: 6.4 % stiffer than
    # Hertz at 0.6 mm total squeeze, 3.1 % at 0.15 mm (not the 13.9 % and 6.4 % of a reference point at the centre)
    assert finite_ball_force_ratio(E, NU, R, delta) == pytest.approx(1.064, abs=0.001)
    assert finite_ball_force_ratio(E, NU, R, 0.075e-3) == pytest.approx(1.031, abs=0.001)
    # to leading order F/F_H − 1 = (3/2) u(2R) F_H / δ, which grows as √δ
    small = [finite_ball_force_ratio(E, NU, R, d) - 1 for d in (1e-7, 4e-7)]
    assert small[1] / small[0] == pytest.approx(2.0, rel=0.01)
    u = (1 + NU) * (3 - 2 * NU) / (4 * math.pi * E * R) * hertz_force_n(E, NU, R, 1e-7) / 1e-7
    assert small[0] == pytest.approx(1.5 * u, rel=0.01)
    assert finite_ball_force_ratio(E, NU, R, 1e-9) == pytest.approx(1.0, abs=0.005)  # Hertz in the limit δ/R → 0


def test_grasp_contacts_are_where_the_axis_leaves_the_surface():
    ball = trimesh.creation.icosphere(subdivisions=3, radius=R)
    p = grasp_contacts_m(ball, Grasp(np.zeros(3), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0])))
    assert p[0] == pytest.approx([0, 0, -R], abs=1e-9) and p[1] == pytest.approx([0, 0, R], abs=1e-9)
    with pytest.raises(ValueError, match="does not meet"):
        grasp_contacts_m(ball, Grasp(np.array([0.1, 0, 0]), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0])))


def test_hertz_two_contacts_in_series_reduce_to_one_contact_at_half_the_squeeze():
    from ymlab.references import hertz_force_n, hertz_two_contact_force_n

    assert hertz_two_contact_force_n(1e5, 0.3, 0.025, 0.025, 6e-4) == pytest.approx(hertz_force_n(1e5, 0.3, 0.025, 3e-4), rel=1e-12)
    R2 = np.array([0.01, 0.025, 1.0])  # a flatter second contact is stiffer: it takes less of the squeeze
    F = hertz_two_contact_force_n(1e5, 0.3, 0.025, R2, 6e-4)
    assert np.all(np.diff(F) > 0) and F[0] < hertz_force_n(1e5, 0.3, 0.025, 3e-4) < F[2]


def test_observed_orders_agree_in_the_asymptotic_range_and_drift_before_it():
    from ymlab.references import monotone_sequence, observed_orders

    h = 2e-3 * 2 ** (-np.arange(5) / 2)
    assert observed_orders(h, 2.0 + 0.5e3 * h ** 1.5) == pytest.approx([1.5, 1.5, 1.5], rel=1e-9)
    assert observed_orders(h[::-1], (2.0 + 0.5e3 * h ** 1.5)[::-1]) == pytest.approx([1.5] * 3, rel=1e-9)  # any order of levels
    mixed = observed_orders(h, 2.0 + 10.0 * h + 4e4 * h ** 2)  # the h² term dominates at first: p falls from near 2 towards 1
    assert all(1.0 < p < 2.0 for p in mixed) and mixed == sorted(mixed, reverse=True)
    assert monotone_sequence(2.0 + 0.5e3 * h ** 1.5) and monotone_sequence([1.0, 0.8, 0.7, 0.66])
    wobbly = [1.0, 0.9, 0.95, 0.93, 0.92]
    orders = observed_orders(h, wobbly)
    assert math.isnan(orders[0]) and math.isnan(orders[1]) and orders[2] == pytest.approx(math.log(2) / math.log(math.sqrt(2)))
    assert not monotone_sequence(wobbly) and not monotone_sequence([1.0, 0.99, 0.97]) and not monotone_sequence([1.0])
    with pytest.raises(ValueError, match="one size for each value"):
        observed_orders(h[:3], [1.0, 0.9])


def test_mesh_bias_cases_measure_each_grasp_once_and_resume_from_the_cache(tmp_path, monkeypatch):
    import ymlab.references as references
    from ymlab.grasps import GraspSamplerConfig
    from ymlab.meshes import object_mesh
    from ymlab.references import BiasCase, mesh_bias_cases, observed_orders

    case = BiasCase("lemon", "ftetwild", GraspSamplerConfig(n_grasps=1, seed=1), 0)
    field = SizeField(16e-3, (), 8e-3, 11e-3, 0.4)
    table = mesh_bias_cases([case], 0.003, field, levels=4, cache_dir=tmp_path, progress=False)
    row = table.iloc[0]
    g = [row[f"g_level{k}"] for k in range(4)]
    tets = [row[f"n_tets_level{k}"] for k in range(4)]
    assert all(x > 0 for x in g) and tets == sorted(tets) and tets[-1] > 3 * tets[0]
    assert row.n_tets_mesh == object_mesh("lemon").n_tets and row.mesher == "ftetwild"
    assert row.mesh_over_finest == pytest.approx(row.g_mesh / g[-1], rel=1e-12)
    sizes = [8e-3 * 2 ** (-k / 2) for k in range(4)]
    expected = observed_orders(sizes, g)
    assert (math.isnan(row.order_previous) and math.isnan(expected[0])) or row.order_previous == pytest.approx(expected[0], rel=1e-9)
    # the observed order of the finest triple, not the elements' polynomial degree (element_order)
    assert (math.isnan(row.order) and math.isnan(expected[1])) or row.order == pytest.approx(expected[1], rel=1e-9)
    assert row.element_order == 1
    assert len(list(tmp_path.glob("lemon_ftetwild_0_*.json"))) == 1

    def refuse(*args):
        raise AssertionError("a cached grasp was measured again")

    monkeypatch.setattr(references, "_bias_case_row", refuse)
    again = mesh_bias_cases([case], 0.003, field, levels=4, cache_dir=tmp_path, progress=False)
    assert again.equals(table)
    with pytest.raises(RuntimeError, match="measured again"):  # another setting is another study: not read from the cache
        mesh_bias_cases([case], 0.003, field, levels=4, friction=0.5, cache_dir=tmp_path, progress=False)
    monkeypatch.undo()
    real = references._bias_case_row
    monkeypatch.setattr(references, "_bias_case_row", lambda c, *a: refuse() if c == case else real(c, *a))  # the good one is read back
    bad = BiasCase("lemon", "ftetwild", GraspSamplerConfig(n_grasps=1, seed=1), 3)
    with pytest.raises(RuntimeError, match="1 of 2 refinement studies failed.*lemon grasp 3: ValueError: .*no grasp 3"):
        mesh_bias_cases([case, bad], 0.003, field, levels=4, cache_dir=tmp_path, progress=False)
    with pytest.raises(ValueError, match="at least one case"):
        mesh_bias_cases([], 0.003, field)


def test_a_mesh_that_follows_the_pads_outline_covers_the_footprint_to_its_edges():
    """A ball of radius 25 mm cut along the four planes through a grasp's pad edges: still closed, with the same
    area and volume and no face across a plane; the curves between its patches (`patch_curves`) run along edges
    between their two patches, from corner to corner, and gmsh meshes them the same way twice. gmsh's mesh in those patches has footprint nodes reaching the pad's
    edges (10 and 5 mm from the centre, to 1 nm); a plain graded mesh's stop short. On the outline-following mesh,
    node contact and mortar contact (which integrates over the exact rectangle) agree within 1 % (measured 0.6 %);
    on the plain mesh, node contact's shrunk footprint sets them 3 % apart."""
    from ymlab.fem import pad_footprint_nodes
    from ymlab.gripper import grasp_frame
    from ymlab.meshes import cut_surface, patch_curves
    from ymlab.references import graded_mesh, pad_outline_planes

    ball = trimesh.creation.icosphere(subdivisions=4, radius=R)
    grasp = Grasp(np.array([0.0013, -0.0007, 0.0]), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]))
    planes = pad_outline_planes(grasp)
    cut, patches = cut_surface(ball, planes)
    assert cut.is_watertight and len(cut.faces) > len(ball.faces) and len(patches) == len(cut.faces)
    assert cut.area == pytest.approx(ball.area, rel=1e-12) and cut.volume == pytest.approx(ball.volume, rel=1e-12)
    for n, o in planes:
        d = (cut.vertices[cut.faces] - o) @ n
        assert not ((d.max(axis=1) > 1e-12) & (d.min(axis=1) < -1e-12)).any()  # no face crosses the plane
    # the curves between the patches: chains of edges between their two patches, ending at corners
    corners, curves = patch_curves(cut.faces, patches)
    edge_faces = {}
    for f, face in enumerate(cut.faces):
        for u, v in ((face[0], face[1]), (face[1], face[2]), (face[2], face[0])):
            edge_faces.setdefault((min(u, v), max(u, v)), []).append(patches[f])
    between = {e for e, p in edge_faces.items() if p[0] != p[1]}
    on_curves = [(min(u, v), max(u, v)) for _, c in curves for u, v in zip(c[:-1], c[1:])]
    assert len(on_curves) == len(set(on_curves)) and set(on_curves) == between  # every edge between patches on exactly one curve
    for pair, chain in curves:
        assert chain[0] < chain[-1] and chain[0] in corners and chain[-1] in corners
        assert all(tuple(sorted(edge_faces[(min(u, v), max(u, v))])) == pair for u, v in zip(chain[:-1], chain[1:]))
    frame = grasp_frame(grasp.closing, grasp.approach)
    g, reach = {}, {}
    for conform in (False, True):
        mesh = graded_mesh(ball, grasp, 3e-3, conform=conform)
        if conform:  # gmsh meshes the curves as given: the same mesh on every run
            again = graded_mesh(ball, grasp, 3e-3, conform=True)
            assert np.array_equal(mesh.nodes, again.nodes) and np.array_equal(mesh.tets, again.tets)
        rel = mesh.nodes[pad_footprint_nodes(mesh, grasp.center_m, frame) == 0] - grasp.center_m
        reach[conform] = np.abs(rel @ frame[1:].T).max(axis=0)
        for contact in ("node", "mortar"):
            g[conform, contact] = squeeze(mesh, squeeze_m=3e-3, material=Material(E, NU), contact=contact, **grasp.squeeze_args()).force_n / E
    assert reach[True] == pytest.approx([0.010, 0.005], abs=1e-9)
    assert (reach[False] < np.array([0.010, 0.005]) - 1e-5).all()
    assert abs(g[True, "node"] / g[True, "mortar"] - 1) < 0.01
    assert abs(g[False, "node"] / g[False, "mortar"] - 1) > 2 * abs(g[True, "node"] / g[True, "mortar"] - 1)


def test_ten_node_tetrahedra_approach_the_extrapolated_hertz_force_from_below(hertz_squeezes):
    """An independent discretisation of the same ball: ten-node tetrahedra on the coarsest mesh lie below the
    force that Richardson extrapolates from the linear levels, which lie above it, so the two bracket it; and the
    quadratic coarse mesh is closer to it than the linear one (measured: 9 % against 18 % on 2 mm elements)."""
    delta, runs = hertz_squeezes
    hertz = hertz_force_n(E, NU, R, delta)
    linear = [r.force_n / hertz for _, r in runs]
    limit = richardson([2e-3 * 2 ** (-k / 2) for k in range(3)], linear).value
    mesh, run = hertz_ball_squeeze(0, delta, R, E, NU, order=2)
    assert mesh.order == 2 and mesh.linear.n_tets == runs[0][0].n_tets  # the same tetrahedra, ten nodes each
    quadratic = run.force_n / hertz
    assert quadratic < limit < linear[-1]
    assert abs(quadratic / limit - 1) < 0.6 * abs(linear[0] / limit - 1)


def test_a_grasp_carried_by_a_symmetry_of_the_mesh_squeezes_the_same_problem():
    """The structured box mesh is its own point reflection (x → −x maps each hexahedron's 0-6 Kuhn diagonal onto
    itself), so an off-centre, tilted grasp and its image under −I give the same frictionless force to rounding
    (with friction 0.7 the stick-slip solve's tangent basis, not reflected, moves it by 1e-5), where 1 mm off moves
    it by 6 %; the half turn
    about the closing axis carries the box onto itself too (its contacts the original's, turned), a quarter turn of
    the non-square box does not, and neither does a matrix that is not orthogonal."""
    from scipy.spatial.transform import Rotation

    from ymlab.grasps import box_half_turn, grasp_image
    from ymlab.gripper import PadGeometry
    from ymlab.meshes import box_tet_mesh

    extents = np.array([0.04, 0.03, 0.02])
    mesh = box_tet_mesh(extents, (8, 6, 4))
    c = np.array([1.0, 0.02, -0.01]) / np.linalg.norm([1.0, 0.02, -0.01])
    a = np.cross(c, [0.3, 1.0, 0.4])
    grasp = Grasp(np.array([0.0, 0.004, -0.002]), c, a / np.linalg.norm(a))
    pads = PadGeometry(length_m=0.012, width_m=0.006)

    def force(g, friction=0.0):
        return squeeze(mesh, squeeze_m=0.001, material=Material(1e5, 0.3), pads=pads, friction=friction, n_steps=2, **g.squeeze_args()).force_n

    image = grasp_image(grasp, -np.eye(3))
    assert np.allclose(image.center_m, -grasp.center_m) and np.allclose(image.approach, -grasp.approach)
    f, f_image = force(grasp), force(image)
    assert f > 0 and f_image == pytest.approx(f, rel=1e-12)
    assert abs(force(Grasp(grasp.center_m + [0, 1e-3, 0], c, grasp.approach), 0.7) / force(grasp, 0.7) - 1) > 0.03
    R = Rotation.from_rotvec([0.3, -0.2, 0.5]).as_matrix()  # any orthogonal map carries every vector of the grasp
    moved = grasp_image(Grasp(grasp.center_m, c, grasp.approach, np.ones(3), -c, 7), R)
    assert np.allclose([moved.center_m, moved.closing, moved.approach, moved.contact_m, moved.normal], [R @ v for v in (grasp.center_m, c, grasp.approach, np.ones(3), -c)])
    assert moved.index == 7
    box = trimesh.creation.box(extents)
    turned = grasp_image(grasp, box_half_turn(grasp.closing), box)
    assert np.allclose(grasp_contacts_m(box, turned), grasp_contacts_m(box, grasp) @ box_half_turn(0).T, atol=1e-9)
    assert np.allclose(box_half_turn(2) @ box_half_turn(2), np.eye(3)) and np.allclose(box_half_turn([0.1, -0.9, 0.2]), np.diag([-1, 1, -1]))
    quarter = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    with pytest.raises(ValueError, match="does not carry the surface onto itself"):
        grasp_image(grasp, quarter, box)
    with pytest.raises(ValueError, match="orthogonal"):
        grasp_image(grasp, 2 * np.eye(3))
    with pytest.raises(ValueError, match="axis"):
        box_half_turn(3)


#: Notebook 24's rectangle grasp 36 as estimated from its depth image, and the true grasp.
RECTANGLE_36_ESTIMATED = Grasp(np.array([0.004660604749613112, 1.8892572356090673e-06, -0.005797961228643224]),
                               np.array([-0.001901908763143833, -0.9999532795646487, 0.009477416892808945]),
                               np.array([0.14939550665875853, 0.009086948950082269, 0.9887357634620847]))
RECTANGLE_36_TRUE = Grasp(np.array([0.00511401082399505, 0.0, -0.005809293393148301]),
                          np.array([0.0018685728040175875, 0.9999524285415847, 0.0095733530940426]),
                          np.array([-0.15017228674661465, -0.009184210423288, 0.988617183024953]))


def test_a_flat_tetrahedron_in_a_reference_mesh_is_left_out_instead_of_failing_the_factorisation(monkeypatch):
    """Notebook 24's rectangle grasp 36 as estimated from its depth image: gmsh's 2 mm outline-following mesh has a
    tetrahedron flat to round-off, on which the stiffness factorisation fails ("not positive definite"); without it
    the squeeze solves, within 1.5 % of the same mesh recipe at the true grasp, 0.45 mm and 1° away. The recipe is
    notebook 24's, the patches of the outline's planes alone (``crease_deg=None``: before the box's edges bounded them)."""
    from ymlab.meshes import gmsh_tetrahedralize
    from ymlab.objects import load_surface
    from ymlab.references import grasp_size_field, pad_patches

    monkeypatch.setenv("YMLAB_SPARSE_SOLVER", "cholmod")  # the Cholesky factorisation is what refuses it (SuperLU's LU would not)
    box = load_surface("rectangle", 1.0)
    estimated, true = RECTANGLE_36_ESTIMATED, RECTANGLE_36_TRUE

    def coarse_mesh(grasp):
        cut, patches = pad_patches(box, grasp, crease_deg=None)
        return gmsh_tetrahedralize(cut, grasp_size_field(box, [grasp], 2e-3), patches=patches)

    def force(mesh, grasp):
        return squeeze(mesh, squeeze_m=0.003, material=Material(1.0, 0.3), friction=0.7, **grasp.squeeze_args()).force_n

    mesh = coarse_mesh(estimated)
    assert len(mesh.flat_tets()) >= 1 and mesh.volumes[mesh.flat_tets()].max() < 1e-12 * np.median(mesh.volumes)
    with pytest.raises(ValueError, match="positive definite"):
        force(mesh, estimated)
    true_mesh = coarse_mesh(true)
    assert len(true_mesh.flat_tets()) == 0
    assert force(mesh.without_flat_tets(), estimated) == pytest.approx(force(true_mesh, true), rel=0.015)


def test_the_extrapolated_reference_is_the_two_level_squeeze_cached_with_its_flat_tetrahedra(tmp_path, monkeypatch):
    """extrapolated_reference gives extrapolated_squeeze's force per pascal bit for bit with each level's count of
    flat tetrahedra left out, and reads it back from its cache instead of squeezing again; extrapolated_force_per_pa
    is its g∞."""
    import ymlab.references as references
    from ymlab.configs import SqueezeConfig

    ball = trimesh.creation.icosphere(subdivisions=3, radius=R)
    grasp = Grasp(np.array([0.0013, -0.0007, 0.0]), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]))
    sq = SqueezeConfig()
    g, flat = references.extrapolated_reference(ball, grasp, sq, 0.3, cache_dir=tmp_path)
    direct = references.extrapolated_squeeze(ball, grasp, sq.squeeze_m, Material(1.0, 0.3), pads=sq.gripper.pad, friction=sq.friction)
    assert g == direct.force_n and flat == direct.flat_tets and len(flat) == 2 and g > 0
    monkeypatch.setattr(references, "extrapolated_squeeze", lambda *a, **k: pytest.fail("squeezed again instead of read back"))
    assert references.extrapolated_reference(ball, grasp, sq, 0.3, cache_dir=tmp_path) == (g, flat)
    assert references.extrapolated_force_per_pa(ball, grasp, sq, 0.3, cache_dir=tmp_path) == g
    assert len(list(tmp_path.glob("*.npz"))) == 1


def test_a_refinement_study_solves_each_level_without_its_flat_tetrahedra():
    """A level with a flat tetrahedron (on four coplanar nodes of the box's top face) gives the clean box's g bit for
    bit, and its row counts the tetrahedron left out."""
    from ymlab.meshes import TetMesh, box_tet_mesh
    from ymlab.references import refinement_study

    extents = (0.04, 0.03, 0.02)
    box = box_tet_mesh(extents, (8, 6, 4))
    quad = np.flatnonzero(np.isclose(box.nodes[:, 2], 0.01))[:4]
    with_flat = TetMesh(box.nodes, np.vstack([box.tets, quad]))
    grasp = Grasp(np.zeros(3), np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]))
    base = SizeField(6e-3, (), 2e-3, 0.011, 0.4)
    study = refinement_study(trimesh.creation.box(extents), grasp, 1e-3, base, levels=1, mesher=lambda surface, level: with_flat)
    clean = squeeze(box, squeeze_m=1e-3, material=Material(1e5, 0.3), friction=0.7, **grasp.squeeze_args()).force_n / 1e5
    assert study.rows[0]["flat_tets"] == 1 and study.rows[0]["n_tets"] == box.n_tets
    assert study.rows[0]["g_n_per_pa"] == clean > 0


def test_converged_grasp_errors_scores_each_estimate_and_gives_a_miss_its_reason(tmp_path, monkeypatch):
    """The same grasp as an estimate errs by exactly 0 (one cached reference); an estimate whose axis misses the
    ball has no converged value: NaN, and its reason under its name."""
    from ymlab.configs import SqueezeConfig
    from ymlab.references import converged_grasp_errors, extrapolated_reference

    ball = trimesh.creation.icosphere(subdivisions=3, radius=R)
    true = Grasp(np.array([0.0013, -0.0007, 0.0]), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]))
    off = Grasp(np.array([0.0, 2.0 * R, 0.0]), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]))  # the axis passes beside the ball
    sq = SqueezeConfig()
    row = converged_grasp_errors(ball, true, {"same": true, "off": off}, sq, 0.3, cache_dir=tmp_path)
    g, flat = extrapolated_reference(ball, true, sq, 0.3, cache_dir=tmp_path)
    assert row["g_inf_true_n_per_pa"] == row["g_inf_same_n_per_pa"] == g > 0 and row["same_error_pct"] == 0.0
    assert row["flat_tets_same"] == sum(flat)
    assert np.isnan(row["g_inf_off_n_per_pa"]) and np.isnan(row["off_error_pct"]) and row["failed"].startswith("off: ")
    assert "true" not in row["failed"] and "same" not in row["failed"]
    assert len(list(tmp_path.glob("*.npz"))) == 1
    with pytest.raises(ValueError, match="true"):
        converged_grasp_errors(ball, true, {"true": off}, sq, 0.3, cache_dir=tmp_path)
    import ymlab.references as references  # a reason with its own "; " (the FEM's hold message had one) stays one part

    monkeypatch.setattr(references, "reference_or_failure", lambda *a, **k: (float("nan"), float("nan"), "it slid; use more friction"))
    failed = converged_grasp_errors(ball, true, {"off": off}, sq, 0.3, cache_dir=tmp_path)["failed"]
    assert failed.split("; ") == ["true: it slid, use more friction", "off: it slid, use more friction"]


def test_flat_tet_counts_mesh_what_the_studies_squeeze_and_find_the_flat_tetrahedron_of_notebook_24s_grasp_36():
    """Meshing only: each row's mesh is the one refinement_study squeezes at that scale (the same number of
    tetrahedra, on the ball at 4 mm, outline-following and plain), and at notebook 24's estimated rectangle grasp
    36 (the factorisation test above, its recipe: ``crease_deg=None``) the 2 mm outline-following level has the flat
    tetrahedron, where the true grasp's has none; a flat tetrahedron is smaller than 1e-9 of the median volume, a
    sound mesh's smallest is not."""
    from ymlab.objects import load_surface
    from ymlab.references import flat_tet_counts, grasp_size_field, refinement_study

    ball = trimesh.creation.icosphere(subdivisions=3, radius=R)
    grasp = Grasp(np.array([0.0013, -0.0007, 0.0]), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]))
    base = SizeField(8e-3, (), 4e-3, 0.011, 0.4)
    for conform in (True, False):
        (row,) = flat_tet_counts(ball, grasp, base, [1.0], conform=conform)
        study = refinement_study(ball, grasp, 1e-3, base, levels=1, conform=conform)
        assert row["n_tets"] == study.rows[0]["n_tets"] > 1000 and row["flat_tets"] == study.rows[0]["flat_tets"] == 0
        assert row["error"] == "" and row["size_near_m"] == 4e-3
    box = load_surface("rectangle", 1.0)
    estimated, true = RECTANGLE_36_ESTIMATED, RECTANGLE_36_TRUE
    (bad,), (good,) = (flat_tet_counts(box, g, grasp_size_field(box, [g], 2e-3), [1.0], crease_deg=None) for g in (estimated, true))
    assert bad["flat_tets"] >= 1 and bad["min_over_median_volume"] < 1e-9
    assert good["flat_tets"] == 0 and good["min_over_median_volume"] > 1e-6


def test_outline_following_box_meshes_keep_the_edges_and_mesh_an_edge_grasp_that_failed_without_them():
    """Notebook 26's rectangle grasp 38 of draw 13 (a grasp at a vertical edge of the 80 x 50 x 30 mm box): with
    the patches of the pads' outline planes alone, gmsh cannot mesh the cut surface at 2 mm ("overlapping facets")
    and, where it can (grasp 17 of draw 11 at 2 mm, measured), chamfers the box's edges (1.2 % of the volume lost at
    2 mm); with the box's 90° edges bounding the patches (CREASE_DEG), both levels mesh and hold the box's volume to
    1e-9. The curved objects have no crease, so their patches (and meshes, and cached references) are the planes'."""
    from ymlab.meshes import cut_surface, gmsh_tetrahedralize
    from ymlab.objects import load_surface, make_object
    from ymlab.references import (CREASE_DEG, EXTRAPOLATION_VERSION, extrapolation_version, grasp_size_field, pad_outline_planes, pad_patches,
                                  surface_has_creases)

    box = load_surface("rectangle", 1.0)
    grasp = Grasp(np.array([0.03438836475491663, -0.02493389002335314, 0.0]),
                  np.array([0.0009368895636489016, 0.0033343901285740607, -0.9999940020222201]),
                  np.array([0.6767386165242072, 0.7362168863261038, 0.0030888821924417442]))
    field = grasp_size_field(box, [grasp], 2e-3)
    cut, planes_only = pad_patches(box, grasp, crease_deg=None)
    with pytest.raises(Exception, match="overlapping facets|intersect"):
        gmsh_tetrahedralize(cut, field, patches=planes_only)
    cut, patches = pad_patches(box, grasp)
    assert patches.max() + 1 > planes_only.max() + 1
    for level in (field, field.scaled(2 ** -0.5)):
        mesh = gmsh_tetrahedralize(cut, level, patches=patches)
        assert mesh.volumes.sum() == pytest.approx(box.volume, rel=1e-9) and len(mesh.flat_tets()) == 0
    assert surface_has_creases(box) and extrapolation_version(box) == 3
    for name in ("banana", "lemon", "orange"):
        s = make_object(name)
        assert not surface_has_creases(s) and extrapolation_version(s) == 2
        c1, p1 = pad_patches(s, Grasp(np.zeros(3), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0])))
        c0, p0 = cut_surface(s, pad_outline_planes(Grasp(np.zeros(3), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]))))
        assert (p1 == p0).all() and np.array_equal(c1.vertices, c0.vertices)
    with pytest.raises(ValueError, match="crease_deg"):
        cut_surface(box, [], crease_deg=0.0)
    for name in ("box-0", "box-1", "box-2", "box-3"):  # the family's rounded boxes stay below the threshold
        assert not surface_has_creases(make_object(name)) and extrapolation_version(make_object(name)) == 2
    # another threshold makes other meshes of the box under the same cache key: change both together
    assert (CREASE_DEG, EXTRAPOLATION_VERSION) == (70.0, 3), "a new CREASE_DEG needs a new EXTRAPOLATION_VERSION"


def test_a_tilted_pad_touching_at_one_corner_node_in_the_first_load_step_does_not_fail_the_squeeze():
    """Notebook 26's rectangle grasp 24 of draw 11: its closing axis is 0.56° off the box's faces, so at the first
    of 20 load steps one pad of the 2 mm outline-following mesh carries no force (it touches at one corner node);
    from the second step on both hold. The squeeze is not refused for that first step (it was, as "cannot hold
    the object", until the check started at the first step that holds), and its g lies within 3 % of the same level
    meshed without the box's edges (where the first step held; measured 1.5 %)."""
    from ymlab.objects import load_surface
    from ymlab.references import grasp_size_field, level_mesher

    box = load_surface("rectangle", 1.0)
    grasp = Grasp(np.array([0.0035038130845163606, -0.016050304651362465, 0.0]),
                  np.array([-0.006709146653621989, -0.007179309046013216, -0.9999517212709833]),
                  np.array([0.1878288809910179, 0.9821665971767511, -0.008311850329727144]))
    field = grasp_size_field(box, [grasp], 2e-3)
    g = {}
    for crease in (None, 70.0):
        mesh = level_mesher(box, grasp, crease_deg=crease)(field).without_flat_tets()
        r = squeeze(mesh, squeeze_m=0.003, material=Material(1e5, 0.3), friction=0.7, **grasp.squeeze_args())
        g[crease] = r.force_n / 1e5
        first, rest = r.steps[0].normal_force_n.min(), min(s.normal_force_n.min() for s in r.steps[1:])
        assert rest > 0.05 and (first < 1e-9 if crease else first > 1e-3)
    assert g[70.0] == pytest.approx(g[None], rel=0.03)


def test_gmsh_mesh_or_error_turns_only_gmshs_bare_exception_into_a_message():
    from ymlab.references import gmsh_mesh_or_error

    def mesher(kind):
        def mesh_level(level):
            if kind is None:
                return ("mesh at", level)
            raise kind("PLC Error: A segment and a facet intersect")
        return mesh_level

    assert gmsh_mesh_or_error(mesher(None), 2e-3) == (("mesh at", 2e-3), "")
    assert gmsh_mesh_or_error(mesher(Exception), 2e-3) == (None, "PLC Error: A segment and a facet intersect")
    with pytest.raises(RuntimeError):  # a bug of ours is not a mesh that gmsh refused
        gmsh_mesh_or_error(mesher(RuntimeError), 2e-3)
