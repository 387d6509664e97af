"""Antipodal grasp sampling: the properties every grasp must have, determinism, files, and failure."""
import h5py
import numpy as np
import pytest
import trimesh

import ymlab
from ymlab.fem import Material, squeeze
from ymlab.gripper import GripperGeometry
from ymlab.grasps import (
    AntipodalSampler,
    GraspSamplerConfig,
    axes_to_quaternion,
    in_friction_cone,
    load_grasps,
    quaternion_to_axes,
    sample_grasps,
    sample_in_cone,
    save_grasps,
)

N = 12


@pytest.fixture(scope="module", params=ymlab.OBJECT_NAMES)
def grasp_set(request):
    name = request.param
    surface = ymlab.make_object(name)
    return name, surface, sample_grasps(surface, name, GraspSamplerConfig(n_grasps=N, seed=3))


def test_every_grasp_is_antipodal_collision_free_and_fits(grasp_set):
    name, surface, g = grasp_set
    assert len(g) == N
    c, a = quaternion_to_axes(g.quaternion_wxyz)
    mu = g.config.mu
    assert np.allclose(c, (g.p2_m - g.p1_m) / g.width_m[:, None], atol=1e-9)
    assert in_friction_cone(c, -g.normal1, mu).all()  # inward normal at P1
    assert in_friction_cone(c, g.normal2, mu).all()  # outward normal at P2
    assert np.allclose((c * a).sum(1), 0, atol=1e-9)
    assert ((g.width_m >= g.gripper.min_opening_m) & (g.width_m <= g.gripper.max_opening_m)).all()
    assert surface.contains(g.center_m).all()
    assert np.allclose(g.center_m, (g.p1_m + g.p2_m) / 2)
    # contacts lie on the surface: on the plane of a triangle that contains them
    for p in (g.p1_m, g.p2_m):
        for x in p:
            bary = trimesh.triangles.points_to_barycentric(surface.triangles, np.repeat(x[None], len(surface.faces), 0))
            plane = np.abs(((x - surface.triangles[:, 0]) * surface.face_normals).sum(1))
            assert plane[bary.min(axis=1) > -1e-9].min() < 1e-12
    # an independent collision check: dense surface points strictly inside any gripper box
    pts = np.vstack([surface.vertices, trimesh.sample.sample_surface(surface, 30000, seed=99)[0]])
    for i in range(len(g)):
        b = np.cross(c[i], a[i])
        local = (pts - g.center_m[i]) @ np.stack([c[i], a[i], b]).T
        for _, bc, half in g.gripper.boxes(g.width_m[i], g.config.contact_clearance_m):
            assert not (np.abs(local - bc) < half - 1e-4).all(axis=1).any()


def test_grasps_squeeze_in_the_fem(grasp_set):
    name, _, g = grasp_set
    mesh = ymlab.object_mesh(name)
    for i in range(3):
        r = squeeze(mesh, squeeze_m=0.003, material=Material(1e5, 0.3), friction=0.7, **g[i].squeeze_args())
        f0, f1 = r.steps[-1].normal_force_n
        assert f0 > 0 and abs(f0 - f1) < 1e-6 * f0


def test_same_seed_same_file_other_seed_other_grasps(tmp_path):
    lemon = ymlab.make_object("lemon")
    a = sample_grasps(lemon, "lemon", GraspSamplerConfig(n_grasps=5, seed=7))
    b = sample_grasps(lemon, "lemon", GraspSamplerConfig(n_grasps=5, seed=7))
    c = sample_grasps(lemon, "lemon", GraspSamplerConfig(n_grasps=5, seed=8))
    pa, pb = save_grasps(a, tmp_path / "a.h5"), save_grasps(b, tmp_path / "b.h5")
    with h5py.File(pa) as fa, h5py.File(pb) as fb:
        for k in fa:
            assert np.array_equal(fa[k][()], fb[k][()])
        assert dict(fa.attrs) == dict(fb.attrs)
    assert not np.allclose(a.center_m, c.center_m)
    back = load_grasps(pa)
    assert np.array_equal(back.quaternion_wxyz, a.quaternion_wxyz) and back.config == a.config and back.gripper == a.gripper


def test_quaternion_convention():
    rng = np.random.default_rng(0)
    c = rng.standard_normal((20, 3))
    c /= np.linalg.norm(c, axis=1, keepdims=True)
    a = np.cross(c, rng.standard_normal((20, 3)))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    q = axes_to_quaternion(c, a)
    assert np.allclose(np.linalg.norm(q, axis=1), 1) and (q[:, 0] >= 0).all()
    c2, a2 = quaternion_to_axes(q)
    assert np.allclose(c2, c) and np.allclose(a2, a)
    # identity: closing along x, approach along z
    assert np.allclose(axes_to_quaternion([1.0, 0, 0], [0, 0, 1.0]), [[1, 0, 0, 0]])


def test_friction_cone_sampling():
    rng = np.random.default_rng(1)
    axis = np.array([0.0, 0.6, 0.8])
    d = np.array([sample_in_cone(axis, 0.01, rng) for _ in range(2000)])
    angles = np.degrees(np.arccos(np.clip(d @ axis, -1, 1)))
    assert angles.max() <= np.degrees(np.arctan(0.01)) + 1e-9
    assert angles.max() > 0.9 * np.degrees(np.arctan(0.01))  # fills the cone
    assert in_friction_cone([1.0, 0.0], [1.0, 0.009], 0.01)[0] and not in_friction_cone([1.0, 0.0], [1.0, 0.011], 0.01)[0]


def test_banana_p2_is_the_outer_finger_contact():
    banana = ymlab.make_object("banana")
    s = AntipodalSampler(banana)
    # a ray along x through the banana's bent body crosses the surface several times
    z = float(banana.vertices[np.argmin(banana.vertices[:, 0]), 2])
    hits, _, _ = banana.ray.intersects_location([[-0.2, 0, z]], [[1.0, 0, 0]], multiple_hits=True)
    assert len(hits) >= 4  # enters, leaves across the bend, enters again, leaves
    p1 = hits[np.argmin(hits[:, 0])]
    p2, _, crossings = s.opposing_contact(p1, np.array([1.0, 0, 0]))
    assert p2[0] == pytest.approx(hits[:, 0].max(), abs=1e-6)  # the farthest crossing
    assert crossings >= 3  # so the sampler rejects this chord


def test_impossible_object_fails_cleanly():
    big = trimesh.creation.icosphere(3, radius=0.06)  # 12 cm across: wider than the 8.5 cm opening everywhere
    with pytest.raises(ValueError, match="ball: at least .* mm wide in every direction.*up to 85.0 mm"):  # at once, not after every try
        sample_grasps(big, "ball", GraspSamplerConfig(n_grasps=5, max_p1=300))
    narrow = GripperGeometry(max_opening_m=0.02)
    with pytest.raises(ValueError, match="lemon: at least"):
        sample_grasps(ymlab.make_object("lemon"), "lemon", GraspSamplerConfig(n_grasps=2, max_p1=200), narrow)


def test_bad_grasp_files(tmp_path):
    with pytest.raises(FileNotFoundError, match="missing.h5"):
        load_grasps(tmp_path / "missing.h5")
    good = save_grasps(sample_grasps(ymlab.make_object("orange"), "orange", GraspSamplerConfig(n_grasps=3)), tmp_path / "g.h5")
    data = good.read_bytes()
    cut = tmp_path / "cut.h5"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="cut.h5"):
        load_grasps(cut)
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["x"] = np.zeros(3)
    with pytest.raises(ValueError, match="other.h5.*not a ymlab grasp file"):
        load_grasps(other)
    wrong = tmp_path / "wrong.h5"
    wrong.write_bytes(data)
    with h5py.File(wrong, "a") as f:
        del f["width_m"]
        f["width_m"] = np.zeros(7)
    with pytest.raises(ValueError, match="wrong.h5.*width_m"):
        load_grasps(wrong)


def test_max_width_limits_the_grasps():
    from ymlab.grasps import GraspSamplerConfig, sample_grasps
    from ymlab.objects import make_object

    g = sample_grasps(make_object("rectangle"), "rectangle", GraspSamplerConfig(n_grasps=10, seed=3, max_width_m=0.06))
    assert g.width_m.max() <= 0.06 and g.width_m.min() > 0.025  # the 3 and 5 cm sides, never the 8 cm one
    with pytest.raises(ValueError, match="orange: at least .* wide in every direction.*up to 50.0 mm"):  # the orange is 6.4-7 cm across
        sample_grasps(make_object("orange"), "orange", GraspSamplerConfig(n_grasps=2, seed=3, max_width_m=0.05, max_p1=300))
    with pytest.raises(RuntimeError, match="found only 0 of 2.*widest grasp 0.028 m"):  # the lower bound (19 mm) lets the box through,
        sample_grasps(make_object("rectangle"), "rectangle", GraspSamplerConfig(n_grasps=2, seed=3, max_width_m=0.028, max_p1=100))  # the sampler refuses it


def test_command_line_takes_family_members(tmp_path):
    import json
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "ymlab", "grasps", "ellipsoid-2", "-n", "3", "--mu", "0.1", "--out", str(tmp_path / "e.h5")],
                         capture_output=True, text=True, check=True)
    r = json.loads(out.stdout.strip().splitlines()[-1])
    assert r["object"] == "ellipsoid-2" and r["grasps"] == 3 and (tmp_path / "e.h5").exists()


def test_grasp_set_items_are_grasps_in_the_gripper_frame(grasp_set):
    from ymlab.grasps import Grasp
    from ymlab.gripper import base_rotation

    grasp_set = grasp_set[2]
    g, last = grasp_set[1], grasp_set[-1]
    assert isinstance(g, Grasp) and g.index == 1 and last.index == len(grasp_set) - 1 and last.label == str(last.index)
    np.testing.assert_allclose(g.contact_m, grasp_set.p1_m[1])
    # P1 -> P2 is the closing vector; the base rotation has columns (c, a × c, a) and is a proper rotation
    d = grasp_set.p2_m[1] - grasp_set.p1_m[1]
    np.testing.assert_allclose(g.closing, d / np.linalg.norm(d), atol=1e-9)
    R = base_rotation(g.closing, g.approach)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0) and R[:, 0] @ g.closing == pytest.approx(1.0)
    assert set(g.squeeze_args()) == {"center_m", "closing", "approach"}
    with pytest.raises(IndexError, match=f"holds {len(grasp_set)} grasps"):
        grasp_set[len(grasp_set)]


def test_grasps_sampled_with_the_fem_mesh_leave_a_node_under_each_pad():
    """Regression: fTetWild's coarse flat face on superquadric-13 left one pad of grasp 2 over no node."""
    from pathlib import Path

    from ymlab.fem import pad_footprint_nodes
    from ymlab.gripper import grasp_frame
    from ymlab.meshes import TetMesh

    mesh = TetMesh.load(Path(__file__).parent / "data" / "pads_touch_no_node" / "superquadric-13.npz")
    surface = ymlab.make_object("superquadric-13")
    config = GraspSamplerConfig(n_grasps=10, mu=0.1, seed=40, max_width_m=0.081)

    def touching(gs):
        return [bool(min((p == 0).sum(), (p == 1).sum())) for p in
                (pad_footprint_nodes(mesh, g.center_m, grasp_frame(g.closing, g.approach)) for g in (gs[i] for i in range(len(gs))))]

    blind = sample_grasps(surface, "superquadric-13", config)
    assert touching(blind)[2] is False  # the grasp the dataset failed on
    checked = sample_grasps(surface, "superquadric-13", config, tet_mesh=mesh)
    assert all(touching(checked)) and checked.stats["pads_touch_no_node"] >= 1
    np.testing.assert_array_equal(checked.center_m[:2], blind.center_m[:2])  # the grasps before it are the same
    r = squeeze(mesh, squeeze_m=0.0045, material=Material(1.0, 0.3), friction=0.7, **checked[2].squeeze_args())
    assert r.force_n > 0
