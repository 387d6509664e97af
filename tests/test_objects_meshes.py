import numpy as np
import pytest
import trimesh

from ymlab.meshes import TetMesh, box_tet_mesh, ftetwild_cache_key, surface_hash, tetrahedralize
from ymlab.objects import OBJECT_NAMES, load_object, make_object, write_objects

EXPECTED_EXTENTS_M = {  # x, y, z in m
    "banana": (0.172, 0.035, 0.047),  # chord of the 18 cm arc, thickness, thickness plus the arc's rise
    "lemon": (0.070, 0.050, 0.050),
    "orange": (0.070, 0.070, 0.064),
    "rectangle": (0.080, 0.050, 0.030),
}


@pytest.mark.parametrize("name", OBJECT_NAMES)
def test_objects_are_closed_and_sized(name):
    m = make_object(name)
    assert m.is_watertight and m.is_winding_consistent and m.volume > 0
    assert m.extents == pytest.approx(EXPECTED_EXTENTS_M[name], abs=1.5e-3)
    assert np.allclose(m.bounds.mean(axis=0), 0, atol=1e-3)


def test_orange_is_oblate_and_lemon_pointed():
    o = make_object("orange").extents
    assert o[2] < o[0] * 0.95
    lemon = make_object("lemon")
    ell = trimesh.creation.icosphere(4)
    ell.apply_scale([0.035, 0.025, 0.025])
    assert lemon.volume < ell.volume  # pointed ends hold less than the ellipsoid of the same box


def test_write_and_load_roundtrip(tmp_path):
    paths = write_objects(tmp_path)
    for name, p in paths.items():
        m = load_object(p)
        assert m.volume == pytest.approx(make_object(name).volume, rel=1e-6)


def test_load_object_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="nothing.obj"):
        load_object(tmp_path / "nothing.obj")
    bad = tmp_path / "notes.obj"
    bad.write_text("this is not a mesh\n")
    with pytest.raises(ValueError, match="notes.obj"):
        load_object(bad)
    empty = tmp_path / "empty.stl"
    empty.write_bytes(b"")
    with pytest.raises(ValueError, match="empty.stl"):
        load_object(empty)
    sphere = trimesh.creation.icosphere(3, radius=0.03)
    keep = sphere.triangles_center[:, 2] < 0.01  # cut the cap off: a large open hole
    open_mesh = trimesh.Trimesh(sphere.vertices, sphere.faces[keep])
    p = tmp_path / "bowl.obj"
    open_mesh.export(p)
    with pytest.raises(ValueError, match="bowl.obj.*not closed"):
        load_object(p)
    mm = make_object("lemon")
    mm.apply_scale(1000.0)
    p = tmp_path / "lemon_mm.stl"
    mm.export(p)
    with pytest.raises(ValueError, match="lemon_mm.stl.*scale"):
        load_object(p)
    assert load_object(p, scale=1e-3).volume == pytest.approx(make_object("lemon").volume, rel=1e-6)


def test_box_mesh_exact():
    m = box_tet_mesh((0.03, 0.02, 0.01), (3, 2, 1))
    assert m.volumes.min() > 0
    assert m.volumes.sum() == pytest.approx(0.03 * 0.02 * 0.01, rel=1e-12)
    s = m.surface()
    assert s.is_watertight and s.volume == pytest.approx(0.03 * 0.02 * 0.01, rel=1e-12)
    assert m.quality()["min_dihedral_deg"] == pytest.approx(45.0)


def test_tetmesh_orients_and_validates():
    nodes = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
    m = TetMesh(nodes, [[0, 2, 1, 3]])  # negatively oriented in, positive out
    assert m.volumes[0] == pytest.approx(1 / 6)
    with pytest.raises(ValueError):
        TetMesh(nodes, [[0, 1, 2, 7]])
    with pytest.raises(ValueError):
        TetMesh(nodes[:, :2], [[0, 1, 2, 3]])


@pytest.mark.slow
def test_tetrahedralize_lemon_quality_and_cache(tmp_path):
    surf = make_object("lemon")
    m = tetrahedralize(surf, cache_dir=tmp_path)
    assert m.volumes.min() > 0
    assert m.volumes.sum() == pytest.approx(surf.volume, rel=0.02)
    q = m.quality()
    assert q["min_dihedral_deg"] > 5 and q["p01_dihedral_deg"] > 10
    assert 2000 < m.n_tets < 12000
    assert m.surface().is_watertight
    files = list(tmp_path.glob("*.npz"))
    assert len(files) == 1 and files[0].stem == ftetwild_cache_key(surf, edge_length_r=0.1)
    again = tetrahedralize(surf, cache_dir=tmp_path)
    assert np.array_equal(again.nodes, m.nodes) and np.array_equal(again.tets, m.tets)
    assert surface_hash(surf, edge_length_r=0.05) != surface_hash(surf, edge_length_r=0.1)
    files[0].write_bytes(b"garbage")  # a damaged entry is meshed again, with a warning naming it
    with pytest.warns(RuntimeWarning, match=f"{files[0].name}: damaged cache entry.*not a ymlab tetrahedral mesh"):
        remeshed = tetrahedralize(surf, cache_dir=tmp_path)
    assert remeshed.volumes.sum() == pytest.approx(surf.volume, rel=0.02)
    assert TetMesh.load(files[0]).n_nodes == remeshed.n_nodes  # and written back


def test_ftetwild_past_its_time_limit_is_stopped_and_started_again(monkeypatch):
    import trimesh

    from ymlab import meshes

    surf = trimesh.creation.icosphere(2, radius=0.02)
    with pytest.warns(RuntimeWarning, match=r"ran past 0.001 s") as record:
        with pytest.raises(RuntimeError, match="in each of 2 attempts"):
            meshes._ftetwild(surf, 0.1, 1e-3, 10.0, timeout_s=1e-3, attempts=2)
    messages = [str(w.message) for w in record if "ran past" in str(w.message)]
    assert messages == ["fTetWild ran past 0.001 s (attempt 1 of 2); starting it again", "fTetWild ran past 0.001 s (attempt 2 of 2); giving up"]
    with pytest.raises(ValueError, match="at least one attempt"):
        meshes._ftetwild(surf, 0.1, 1e-3, 10.0, timeout_s=10.0, attempts=0)
    monkeypatch.setenv("YMLAB_FTETWILD_TIMEOUT_S", "soon")
    with pytest.raises(ValueError, match="YMLAB_FTETWILD_TIMEOUT_S must be a positive number"):
        meshes.tetrahedralize(surf, cache_dir=None)
    monkeypatch.setenv("YMLAB_FTETWILD_TIMEOUT_S", "120")
    m = meshes.tetrahedralize(surf, cache_dir=None)  # in the child, within the limit
    assert m.volumes.min() > 0 and m.volumes.sum() == pytest.approx(surf.volume, rel=0.03)


@pytest.mark.slow
def test_ftetwild_gives_the_same_mesh_every_run_and_another_with_another_seed(monkeypatch):
    import shutil
    import sys

    import trimesh

    from ymlab import meshes

    if not sys.platform.startswith("linux") or not (shutil.which("cc") or shutil.which("gcc")):
        pytest.skip("seeding fTetWild needs Linux and a C compiler")
    assert meshes.seeded_random_device_library() is not None
    surf = trimesh.creation.icosphere(3, radius=0.02)
    first, second = (meshes.tetrahedralize(surf, edge_length_r=0.2, cache_dir=None) for _ in range(2))
    assert np.array_equal(first.nodes, second.nodes) and np.array_equal(first.tets, second.tets)
    monkeypatch.setattr(meshes, "FTETWILD_SEED", 1)  # the seed is what fixes the mesh: another one, another mesh
    other = meshes.tetrahedralize(surf, edge_length_r=0.2, cache_dir=None)
    assert other.volumes.sum() == pytest.approx(first.volumes.sum(), rel=1e-3)
    assert other.n_nodes != first.n_nodes or not np.array_equal(other.nodes, first.nodes)
    seeded = meshes.surface_hash(surf, edge_length_r=0.2, epsilon=1e-3, stop_quality=10.0, face_order_seed=1)
    assert meshes.ftetwild_cache_key(surf, 0.2) == seeded != meshes.surface_hash(surf, edge_length_r=0.2, epsilon=1e-3, stop_quality=10.0)
    monkeypatch.setattr(meshes, "_random_device_library", [meshes.CACHE_ROOT / "lib" / "absent.so"])  # a preload ld.so ignores
    with pytest.raises(RuntimeError, match="absent.so, was not loaded"):
        meshes.tetrahedralize(surf, edge_length_r=0.2, cache_dir=None)


def test_shape_family_members_are_reproducible_closed_and_graspable():
    from ymlab.objects import FAMILY_KINDS, family_names, family_parameters, is_object_name

    names = family_names(3)
    assert len(names) == 3 * len(FAMILY_KINDS) and all(is_object_name(n) for n in names)
    for n in names:
        a, b = make_object(n), make_object(n)
        assert np.array_equal(a.vertices, b.vertices)
        assert a.is_watertight and a.volume > 0
        ext = np.sort(a.extents)
        assert ext[1] <= 0.07 + 1e-9 and ext[0] >= 0.015  # the two shorter axes fit the 8.5 cm opening
    assert family_parameters("tube-1") != family_parameters("tube-2")
    for bad in ("tube", "cube-3", "tube-x", "banana-1"):
        assert not is_object_name(bad)
        with pytest.raises(ValueError, match="unknown object"):
            make_object(bad)


def test_superquadric_surface_satisfies_its_equation():
    from ymlab.objects import superquadric

    a, b, c, e1, e2 = 0.04, 0.03, 0.02, 0.5, 0.7
    v = np.abs(superquadric(a, b, c, e1, e2).vertices)
    f = ((v[:, 0] / a) ** (2 / e2) + (v[:, 1] / b) ** (2 / e2)) ** (e2 / e1) + (v[:, 2] / c) ** (2 / e1)
    assert np.allclose(f, 1.0, atol=1e-9)
    ell = superquadric(a, b, c)
    assert ell.volume == pytest.approx(4 / 3 * np.pi * a * b * c, rel=0.01)  # the polyhedron under-fills by < 1 %


@pytest.mark.slow
def test_the_family_has_a_thousand_closed_members_that_fit_the_gripper():
    from ymlab.objects import FAMILY_KINDS, FAMILY_MAX_WIDTH_M, family_names

    names = family_names(143)
    assert len(names) == 1001 and len(set(names)) == 1001 and len(FAMILY_KINDS) >= 7
    for n in names:
        m = make_object(n)  # asserts watertight and consistent winding
        ext = np.sort(m.extents)
        assert m.volume > 0 and ext[1] <= FAMILY_MAX_WIDTH_M + 1e-9 and ext[0] >= 0.015, n


@pytest.mark.parametrize("name", ["egg-0", "capsule-0", "box-0", "blob-0"])
def test_new_family_kinds_mesh_grasp_and_squeeze(name):
    """Each kind added for generalisation meshes with fTetWild, takes antipodal grasps with a node under each pad
    (sampler μ = 0.3) and squeezes to a positive force that scales with E."""
    from ymlab.dataset import max_grasp_width_m
    from ymlab.fem import Material, squeeze
    from ymlab.grasps import GraspSamplerConfig, sample_grasps
    from ymlab.meshes import object_mesh
    from ymlab.simulation import SqueezeConfig

    mesh = object_mesh(name, cache_dir=None)
    assert mesh.volumes.sum() == pytest.approx(make_object(name).volume, rel=0.03)
    grasps = sample_grasps(make_object(name), name, GraspSamplerConfig(n_grasps=2, mu=0.3, seed=0, max_width_m=max_grasp_width_m(SqueezeConfig())),
                           tet_mesh=mesh)
    g = grasps[0]
    r1 = squeeze(mesh, **g.squeeze_args(), squeeze_m=0.003, material=Material(1e5, 0.3), friction=0.7, n_steps=10)
    r2 = squeeze(mesh, **g.squeeze_args(), squeeze_m=0.003, material=Material(2e5, 0.3), friction=0.7, n_steps=10)
    assert r1.force_n > 0 and r2.force_n / r1.force_n == pytest.approx(2.0, rel=1e-9)


def test_gmsh_object_mesh_is_deterministic_fills_the_surface_and_removes_slivers():
    """gmsh's dataset mesh (``mesher="gmsh"``): the same on every call, its volume that of the surface to 1 % on a
    smooth member (egg-0), and on a surface where gmsh's own optimiser leaves a sliver (capsule-100: below 1°) the
    Netgen pass lifts the smallest dihedral angle above :data:`MIN_DIHEDRAL_DEG`. (gmsh remeshes a reparametrised
    surface, which loses volume on some capsules: 0.88 of capsule-100's; see the README.)"""
    from ymlab.meshes import GMSH_EDGE_LENGTH_R, MIN_DIHEDRAL_DEG, gmsh_object_mesh, gmsh_tetrahedralize, mesh_for, object_mesh

    surface = make_object("capsule-100")
    plain = gmsh_tetrahedralize(surface, GMSH_EDGE_LENGTH_R * float(np.linalg.norm(surface.extents)))
    assert plain.min_dihedral_deg().min() < MIN_DIHEDRAL_DEG  # the case the fallback exists for
    mesh = gmsh_object_mesh(surface)
    assert mesh.min_dihedral_deg().min() >= MIN_DIHEDRAL_DEG
    assert gmsh_object_mesh(make_object("egg-0")).volumes.sum() == pytest.approx(make_object("egg-0").volume, rel=0.01)
    again = mesh_for("capsule-100", mesher="gmsh")
    np.testing.assert_array_equal(again.nodes, mesh.nodes)
    np.testing.assert_array_equal(again.tets, mesh.tets)
    box = mesh_for("rectangle", mesher="gmsh")  # structured, at gmsh's edge length
    assert box.volumes.sum() == pytest.approx(make_object("rectangle").volume, rel=1e-12) and box.n_nodes > object_mesh("rectangle").n_nodes
    with pytest.raises(ValueError, match="unknown mesher"):
        mesh_for("lemon", mesher="tetgen")
    with pytest.raises(ValueError, match="edge_length_r"):
        gmsh_object_mesh(surface, 0.0)


def test_a_flat_tetrahedron_is_found_and_left_out():
    """A tetrahedron on four coplanar nodes (on the top face of a structured box) has no volume: it alone is flat,
    and the mesh without it is the box's own, node for node; a mesh of flat tetrahedra only is refused."""
    box = box_tet_mesh((0.02, 0.02, 0.01), (2, 2, 1))
    quad = np.flatnonzero(np.isclose(box.nodes[:, 2], 0.005))[:4]  # four nodes of the top face
    with_flat = TetMesh(box.nodes, np.vstack([box.tets, quad]))
    assert with_flat.flat_tets().tolist() == [len(box.tets)] and len(box.flat_tets()) == 0
    clean = with_flat.without_flat_tets()
    assert np.array_equal(clean.tets, box.tets) and np.array_equal(clean.nodes, box.nodes)
    assert box.without_flat_tets() is box
    with pytest.raises(ValueError, match="every tetrahedron"):
        TetMesh(box.nodes, np.array([quad])).without_flat_tets()
    with pytest.raises(ValueError, match="rel_volume"):
        box.flat_tets(0.0)
