"""The idealised tactile sensor (ymlab.tactile): gap maps against analytic surfaces, a dataset's maps, the model's
tactile branch and training with it."""
import json

import numpy as np
import pytest
import torch
import trimesh

from ymlab.dataset import load_index
from ymlab.gripper import PadGeometry
from ymlab.model import MIRROR_FLIPS, SiameseRegressor, mirror_average_output, mirror_pairs, mirror_tactile
from ymlab.tactile import TACTILE_CLIP_M, dataset_tactile_maps, gap_maps, tactile_shape
from ymlab.training import evaluate, load_model, preset, train


def _grid(pad=PadGeometry()):
    rows, cols = tactile_shape(pad)
    a = (np.arange(rows) + 0.5) * pad.length_m / rows - pad.length_m / 2
    b = (np.arange(cols) + 0.5) * pad.width_m / cols - pad.width_m / 2
    return np.meshgrid(a, b, indexing="ij")


def test_a_sphere_gives_the_spherical_cap_under_both_pads():
    """Gap of a sphere of radius R at distance r from the axis: √(R² − r_min²) − √(R² − r²) (relative to the
    pixel nearest the axis), the same under both pads by symmetry; to within the faceting of a fine icosphere."""
    R = 0.025
    s = trimesh.creation.icosphere(subdivisions=5, radius=R)
    maps = gap_maps(s.vertices, s.faces, [0, 0, 0], [1, 0, 0], [0, 0, 1])
    assert maps.shape == (2, *tactile_shape()) == (2, 40, 20)
    A, B = _grid()
    r2 = A**2 + B**2
    exact = np.sqrt(R**2 - r2.min()) - np.sqrt(R**2 - r2)
    assert np.abs(maps - exact).max() < 1e-5  # m; the icosphere's sagitta is 2e-5 m at this subdivision
    assert maps.max() < TACTILE_CLIP_M  # the whole cap lies within the gel's depth


def test_a_box_face_reads_zero_a_tilt_its_slope_and_an_overhang_the_clip():
    box = trimesh.creation.box([0.03, 0.05, 0.08])
    # centred 35 mm up a face 80 mm tall: the pad (20 mm along the approach z) overhangs the top edge by 5 mm
    maps = gap_maps(box.vertices, box.faces, [0, 0, 0.035], [1, 0, 0], [0, 0, 1])
    off = maps >= TACTILE_CLIP_M
    assert off.mean(axis=(1, 2)) == pytest.approx([0.25, 0.25])
    assert np.abs(maps[~off]).max() < 1e-12  # the flat face touches everywhere else
    # the box turned by 5° about b (y): the face's gap grows along the approach as tan 5°
    t = np.radians(5.0)
    tilted = box.copy()
    tilted.apply_transform(trimesh.transformations.rotation_matrix(t, [0, 1, 0]))
    maps = gap_maps(tilted.vertices, tilted.faces, [0, 0, 0], [1, 0, 0], [0, 0, 1])
    A, _ = _grid()
    assert np.abs(maps[0] - np.tan(t) * (A - A.min())).max() < 1e-9
    assert np.abs(maps[1] - np.tan(t) * (A.max() - A)).max() < 1e-9  # the opposite face tilts the other way
    # columns run along b = c × a = −y here: a centre 3 mm from the +y edge leaves the first 4 columns (b < −3 mm) off the face
    maps = gap_maps(box.vertices, box.faces, [0, 0.022, 0], [1, 0, 0], [0, 0, 1])
    assert (maps[:, :, :4] >= TACTILE_CLIP_M).all() and np.abs(maps[:, :, 4:]).max() < 1e-12


def test_refusals():
    s = trimesh.creation.icosphere(subdivisions=2, radius=0.02)
    with pytest.raises(ValueError, match="sees the surface"):
        gap_maps(s.vertices, s.faces, [0, 0.2, 0], [1, 0, 0], [0, 0, 1])
    for bad in (0.0, -1e-3, float("nan")):
        with pytest.raises(ValueError, match="pitch"):
            tactile_shape(PadGeometry(), bad)
        with pytest.raises(ValueError, match="clip_m"):
            gap_maps(s.vertices, s.faces, [0, 0, 0], [1, 0, 0], [0, 0, 1], clip_m=bad)


def test_a_datasets_maps_are_the_grasps_gap_maps_shared_by_their_samples(tiny_dataset):
    from ymlab.store import DatasetFolder

    index = load_index(tiny_dataset)
    rows = np.arange(len(index))[::-1]  # any order
    maps = dataset_tactile_maps(tiny_dataset, index, rows)
    assert maps.shape == (len(rows), 2, 40, 20) and maps.dtype == np.float32
    assert 0 <= maps.min() and maps.max() <= 1 and (maps.min(axis=(2, 3)) == 0).all()  # each pad touches somewhere
    store = DatasetFolder(tiny_dataset)
    k = int(rows[3])
    obj, gid = index.object[k], int(index.grasp_id[k])
    grasp, surface = store.grasps(obj)[gid], store.mesh(obj).surface()
    by_hand = gap_maps(surface.vertices, surface.faces, grasp.center_m, grasp.closing, grasp.approach) / TACTILE_CLIP_M
    np.testing.assert_allclose(maps[3], by_hand, rtol=1e-6, atol=1e-7)
    same = np.flatnonzero((index.object.to_numpy()[rows] == obj) & (index.grasp_id.to_numpy()[rows] == gid))
    assert len(same) > 1 and all(np.array_equal(maps[j], maps[3]) for j in same)
    other = np.flatnonzero(index.object.to_numpy()[rows] != obj)[0]
    assert not np.allclose(maps[other], maps[3])
    twice = dataset_tactile_maps(tiny_dataset, index, [k, k, int(rows[other])])  # a repeated row gets its maps twice
    assert np.array_equal(twice[0], maps[3]) and np.array_equal(twice[1], maps[3]) and np.array_equal(twice[2], maps[other])


def test_the_tactile_branch_is_an_input_the_model_needs_and_uses():
    torch.manual_seed(0)
    m = SiameseRegressor("small", "physics", 32, tactile_shape=(40, 20)).eval()
    d0, d1, s = torch.randn(4, 1, 32, 32), torch.randn(4, 1, 32, 32), torch.randn(4, 3)
    tac = torch.rand(4, 2, 40, 20)
    with torch.no_grad():
        out = m(d0, d1, s, tac)
        assert out.shape == (4,)
        assert not torch.allclose(out, m(d0, d1, s, tac.flip(-1)))
        with pytest.raises(ValueError, match="takes the pads' tactile maps"):
            m(d0, d1, s)
        with pytest.raises(ValueError, match="no tactile branch"):
            SiameseRegressor("small", "physics", 32).eval()(d0, d1, s, tac)
        # the four mirrored views, each with its maps mirrored: a mirrored sample has the same average
        avg = mirror_average_output(m, d0, d1, s, tac)
        for dims in MIRROR_FLIPS:
            torch.testing.assert_close(mirror_average_output(m, d0.flip(dims), d1.flip(dims), s, mirror_tactile(tac, len(dims) == 1)), avg,
                                       rtol=1e-5, atol=1e-6)
        assert not torch.allclose(mirror_average_output(m, d0.flip(-1), d1.flip(-1), s, tac), avg)  # the maps left as they were
    assert any("tactile" in row[0] for row in m.layer_table())


def test_training_with_tactile_maps_records_them_and_evaluate_repeats_its_predictions(tiny_dataset, tmp_path):
    from ymlab.estimate import estimate

    cfg = preset("cpu", epochs=2, image_size=32, tactile=True)
    r = train(tiny_dataset, cfg, tmp_path / "run", progress=False)
    meta = json.loads((tmp_path / "run" / "config.json").read_text())
    assert meta["tactile_shape"] == [40, 20] and meta["train"]["tactile"] is True
    model, _, loaded = load_model(tmp_path / "run")
    assert model.tactile is not None and loaded.tactile
    p = r.predictions.set_index("sample")
    again = evaluate(tmp_path / "run", tiny_dataset).set_index("sample")
    np.testing.assert_allclose(again.E_pred_pa.to_numpy(), p.loc[again.index, "E_pred_pa"].to_numpy(), rtol=1e-4)
    # training feeds each row its grasp's maps, and the trained model's estimate depends on them
    from ymlab.training import _Batches

    model, norm, _ = load_model(tmp_path / "run")
    rows = np.arange(len(load_index(tiny_dataset)))
    d0, d1, s, _, _, _, tac, idx = next(_Batches(tiny_dataset, load_index(tiny_dataset), rows, cfg, norm).batches(rows, len(rows)))
    np.testing.assert_array_equal(tac.numpy(), dataset_tactile_maps(tiny_dataset, load_index(tiny_dataset), rows[idx]))
    with torch.no_grad():
        assert not torch.allclose(model(d0, d1, s, tac), model(d0, d1, s, torch.ones_like(tac)), rtol=1e-4)
    # a dataset whose pads (or ymlab.tactile's pitch) differ from the run's is refused
    import shutil

    shutil.copytree(tmp_path / "run", tmp_path / "other_pads")
    meta["tactile_pad_m"] = [0.0196, 0.0096]  # the same 40 x 20 grid at another pitch
    (tmp_path / "other_pads" / "config.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="pads"):
        evaluate(tmp_path / "other_pads", tiny_dataset)
    with pytest.raises(ValueError, match="other tactile maps"):  # nor is such a run carried on with these maps
        train(tiny_dataset, cfg, tmp_path / "other_pads", progress=False)
    from ymlab.dataset import SqueezeDataset

    index = load_index(tiny_dataset)
    item = SqueezeDataset(tiny_dataset)[0]
    # estimate on one squeeze: the tactile model needs the sample's gap maps (m) and then repeats evaluate's estimate
    args = (item["depth_initial"][0].numpy(), item["depth_final"][0].numpy(), float(index.force_n[0]), float(index.distance_final_m[0]),
            float(index.distance_initial_m[0]))
    with pytest.raises(ValueError, match="give them"):
        estimate(tmp_path / "run", *args)
    gaps_m = dataset_tactile_maps(tiny_dataset, index, [0])[0] * TACTILE_CLIP_M
    E = estimate(tmp_path / "run", *args, tactile=gaps_m)["E_pa"]
    assert E == pytest.approx(float(again.E_pred_pa[int(index["sample"][0])]), rel=1e-4)
    unseen = np.where(gaps_m >= TACTILE_CLIP_M, np.nan, gaps_m)  # NaN: nothing seen, read as the clip
    assert estimate(tmp_path / "run", *args, tactile=unseen)["E_pa"] == pytest.approx(E, rel=1e-6)
    for bad, why in ((gaps_m[:, :-1], "shape"), (-gaps_m - 1e-4, ">= 0"), (np.full_like(gaps_m, np.inf), "finite")):
        with pytest.raises(ValueError, match=why):
            estimate(tmp_path / "run", *args, tactile=bad)
    train(tiny_dataset, preset("cpu", epochs=1, image_size=32), tmp_path / "plain", progress=False)
    with pytest.raises(ValueError, match="without tactile maps"):
        estimate(tmp_path / "plain", *args, tactile=gaps_m)
    mirrored = evaluate(tmp_path / "run", tiny_dataset, rows=[0], split_name="one", mirror_average=True)  # the maps mirrored with the views
    assert estimate(tmp_path / "run", *args, tactile=gaps_m, mirror_average=True)["E_pa"] == pytest.approx(float(mirrored.E_pred_pa.iloc[0]), rel=1e-4)
    np.save(tmp_path / "gaps.npy", gaps_m)
    for name, x in (("d0.npy", args[0]), ("d1.npy", args[1])):
        np.save(tmp_path / name, x)
    main_args = ["estimate", "--model", str(tmp_path / "run"), "--depth-initial", str(tmp_path / "d0.npy"), "--depth-final", str(tmp_path / "d1.npy"),
                 "--force", str(args[2]), "--distance", str(args[3]), "--distance-initial", str(args[4]), "--tactile", str(tmp_path / "gaps.npy")]
    from ymlab.__main__ import main

    import contextlib
    import io

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(main_args) in (0, 3)  # 3: printed with a warning (a two-epoch model's g is out of its range)
    assert json.loads(out.getvalue().splitlines()[0])["E_pa"] == pytest.approx(E, rel=1e-6)
    assert main(["train", str(tiny_dataset), "--epochs", "1", "--image-size", "32", "--tactile", "--out", str(tmp_path / "cli")]) == 0
    meta = json.loads((tmp_path / "cli" / "config.json").read_text())
    assert meta["train"]["tactile"] is True and meta["tactile_shape"] == [40, 20]


def test_contact_share_counts_the_faces_within_the_gap():
    from ymlab.tactile import contact_share

    maps = np.ones((3, 2, 40, 20), np.float32)  # nothing within the gel's depth
    maps[1, 0, :20] = 0.0  # half of pad 0 touches: a quarter of both faces
    maps[2] = 0.4  # 1.2 mm everywhere
    assert contact_share(maps, 1e-3).tolist() == [0.0, 0.25, 0.0]
    assert contact_share(maps, 1.2e-3)[2] == 1.0  # at the gap's edge (float32 maps)
    for bad in (0.0, -1e-3, 4e-3, float("nan")):
        with pytest.raises(ValueError, match="gap_m"):
            contact_share(maps, bad)
    with pytest.raises(ValueError, match="shape"):
        contact_share(maps[:, 0], 1e-3)


def test_the_contact_share_regression_recovers_a_power_law_per_object():
    """g = c_o · s^a_o · w^b_o per object is fitted from the training rows and predicts the test rows' E to within
    the ridge's shrinkage (one sample's weight in 500: < 0.5 %); a noisy g is not; an object without training
    rows is refused."""
    import pandas as pd

    from ymlab.analysis import contact_share_predictions, with_errors

    rng = np.random.default_rng(0)
    n = 2000
    obj = np.repeat(["box", "ball"], n // 2)
    share, width = rng.uniform(0.2, 1.0, n), rng.uniform(0.03, 0.08, n)
    law = {"box": (2e-4, 0.8, -0.5), "ball": (5e-5, 0.3, 0.4)}
    g = np.array([law[o][0] * s ** law[o][1] * w ** law[o][2] for o, s, w in zip(obj, share, width)])
    E = rng.uniform(2e4, 5e5, n)
    index = pd.DataFrame({"sample": np.arange(n), "object": obj, "grasp_id": np.arange(n) % 1000, "E_pa": E, "force_n": E * g,
                          "distance_initial_m": width})
    tr, te = np.arange(0, n, 2), np.arange(1, n, 2)
    p = with_errors(contact_share_predictions(index, share, tr, te))
    assert p.error_pct.max() < 0.5 and list(p["sample"]) == list(te)
    noisy = index.assign(force_n=index.force_n * np.exp(rng.normal(0, 0.05, n)))
    assert with_errors(contact_share_predictions(noisy, share, tr, te)).error_pct.max() > 5.0
    with pytest.raises(ValueError, match="no training rows"):
        contact_share_predictions(index, share, tr[obj[tr] == "box"], te)
    with pytest.raises(ValueError, match="share"):
        contact_share_predictions(index, np.where(np.arange(n) == 3, 0.0, share), tr, te)


def test_the_free_edge_is_the_touched_outline_inside_the_faces_and_the_regression_learns_its_term():
    """free_edge_m: a pad wholly touching reads 0, a pad touched up to a straight edge across its width reads the
    width, a centred square patch its perimeter (each pad counted); the regression with the free-edge term
    recovers g = c · s^a · w^b · exp(k ℓ) where the share-and-width one cannot."""
    import pandas as pd

    from ymlab.analysis import contact_share_predictions, with_errors
    from ymlab.tactile import TACTILE_PIXEL_M, free_edge_m, tactile_shape

    rows, cols = tactile_shape()
    full = np.zeros((1, 2, rows, cols))
    half = np.ones((1, 2, rows, cols))
    half[:, 0, : rows // 2] = 0.0  # pad 0 touched on the half nearer its top: an edge across its width; pad 1 sees nothing
    patch = np.ones((1, 2, rows, cols))
    patch[:, 1, 10:16, 4:10] = 0.2  # a 6 × 6-pixel patch within the gap on pad 1
    edge = free_edge_m(np.concatenate([full, half, patch]), 1.5e-3)
    np.testing.assert_allclose(edge, [0.0, cols * TACTILE_PIXEL_M, 24 * TACTILE_PIXEL_M])
    with pytest.raises(ValueError, match="gap_m"):
        free_edge_m(full, 4e-3)
    rng = np.random.default_rng(1)
    n = 2000
    share, width, ell = rng.uniform(0.2, 1.0, n), rng.uniform(0.03, 0.08, n), rng.uniform(0.0, 0.04, n)
    g = 2e-4 * share ** 0.8 * width ** -0.5 * np.exp(-25.0 * ell)  # ℓ in m
    E = rng.uniform(2e4, 5e5, n)
    index = pd.DataFrame({"sample": np.arange(n), "object": "box", "grasp_id": np.arange(n), "E_pa": E, "force_n": E * g, "distance_initial_m": width})
    tr, te = np.arange(0, n, 2), np.arange(1, n, 2)
    assert with_errors(contact_share_predictions(index, share, tr, te, free_edge_m=ell)).error_pct.max() < 0.5
    assert with_errors(contact_share_predictions(index, share, tr, te)).error_pct.max() > 10.0
    with pytest.raises(ValueError, match="free_edge_m"):
        contact_share_predictions(index, share, tr, te, free_edge_m=-ell)


def test_the_regression_with_the_squeeze_term_follows_the_force_curve_within_a_grasp():
    """Samples of one grasp reach different squeezes δ (the drives give way under load): with F = E · g(s, w) · δ^p,
    the regression with the log δ term recovers E to within the ridge's shrinkage; without it the within-grasp
    spread of δ^p stays in its errors; a squeeze that is not > 0 is refused."""
    import pandas as pd

    from ymlab.analysis import contact_share_predictions, with_errors
    from ymlab.sensors import tip_squeeze_m

    rng = np.random.default_rng(2)
    n = 2000
    share, width = np.repeat(rng.uniform(0.2, 1.0, n // 10), 10), np.repeat(rng.uniform(0.03, 0.08, n // 10), 10)  # 10 samples per grasp
    E = rng.uniform(2e4, 5e5, n)
    delta = 3e-3 * (1 - 0.15 * (E - 2e4) / 4.8e5)  # stiffer samples fall further short of 3 mm
    g = 2e-4 * share ** 0.8 * width ** -0.5 * (delta / 3e-3) ** 1.4
    d0 = width
    index = pd.DataFrame({"sample": np.arange(n), "object": "ball", "grasp_id": np.arange(n) // 10, "E_pa": E, "force_n": E * g,
                          "distance_initial_m": d0, "distance_final_m": d0 - delta - 2e-3})
    squeeze = tip_squeeze_m(index.distance_initial_m, index.distance_final_m, 1e-3)
    np.testing.assert_allclose(squeeze, delta, rtol=1e-9)
    tr, te = np.flatnonzero(index.grasp_id % 2 == 0), np.flatnonzero(index.grasp_id % 2 == 1)  # by grasp
    assert with_errors(contact_share_predictions(index, share, tr, te, squeeze_m=squeeze)).error_pct.max() < 0.5
    assert with_errors(contact_share_predictions(index, share, tr, te)).error_pct.max() > 5.0
    with pytest.raises(ValueError, match="squeeze_m"):
        contact_share_predictions(index, share, tr, te, squeeze_m=np.where(np.arange(n) == 5, 0.0, squeeze))


def test_a_reflected_object_and_grasp_give_each_pad_its_map_with_the_columns_reversed():
    """What :func:`ymlab.model.mirror_tactile` relies on: under any reflection of the surface and the grasp, the grasp
    frame's b = c × a turns against the reflected b, so each pad sees its own map mirrored along the pad's width."""
    from ymlab.grasps import GraspSamplerConfig, sample_grasps
    from ymlab.objects import make_object

    surface = make_object("banana")
    grasps = sample_grasps(surface, "banana", GraspSamplerConfig(n_grasps=2, seed=1, mu=0.3))
    rng = np.random.default_rng(0)
    for k in range(len(grasps)):
        g = grasps[k]
        maps = gap_maps(surface.vertices, surface.faces, g.center_m, g.closing, g.approach)
        assert np.abs(maps - maps[:, :, ::-1]).max() > 1e-4  # not symmetric across the pad's width already
        for _ in range(2):
            n = rng.normal(size=3)
            n /= np.linalg.norm(n)
            R, p = np.eye(3) - 2 * np.outer(n, n), rng.normal(scale=0.01, size=3)  # a reflection through a plane through p
            mirrored = gap_maps((surface.vertices - p) @ R.T + p, surface.faces[:, ::-1], R @ (g.center_m - p) + p, R @ g.closing, R @ g.approach)
            assert np.abs(mirrored - maps[:, :, ::-1]).max() < 1e-12
            assert np.abs(mirrored - maps).max() > 1e-4 and np.abs(mirrored - maps[:, ::-1]).max() > 1e-4


def test_mirror_pairs_mirror_the_maps_with_their_images_and_train_a_tactile_model(tiny_dataset, tmp_path):
    d0, d1 = torch.rand(64, 1, 8, 8), torch.rand(64, 1, 8, 8)
    tac = torch.rand(64, 2, 40, 20)
    m0, m1 = mirror_pairs(d0, d1, torch.Generator().manual_seed(5))
    n0, n1, t = mirror_pairs(d0, d1, torch.Generator().manual_seed(5), tac)
    assert torch.equal(m0, n0) and torch.equal(m1, n1)  # the same draws with the maps
    kinds = set()
    for i in range(64):
        dims = next(dims for dims in MIRROR_FLIPS if torch.equal(n0[i], d0[i].flip(dims) if dims else d0[i]))
        kinds.add(dims)
        assert torch.equal(t[i], tac[i].flip(-1) if len(dims) == 1 else tac[i])
    assert kinds == set(MIRROR_FLIPS)
    r = train(tiny_dataset, preset("cpu", epochs=1, image_size=32, tactile=True, augment_mirror=True), tmp_path / "run", progress=False)
    p = evaluate(r.out_dir, tiny_dataset, mirror_average=True)
    assert len(p) and np.isfinite(p.E_pred_pa).all() and (p.E_pred_pa > 0).all()
