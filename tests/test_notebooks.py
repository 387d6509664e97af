"""Execute every numbered notebook with small parameters (papermill) and check what each one recorded."""
import json
import math
import os
import statistics
from pathlib import Path

import nbformat
import numpy as np
import pytest

from ymlab.runner import PARTS, QUICK_PARAMETERS, notebook_paths, run_notebooks

NARRATIVE = PARTS["thesis"] + PARTS["beyond"]


#: a folder the two test targets share (CI sets it), so that ``make test-studies`` reads the quick run of notebooks
#: 01-08 that ``make test`` made instead of making it again
SHARED_RUN = os.environ.get("YMLAB_TEST_RUN_DIR")


def _run_folder(tmp_path_factory):
    if SHARED_RUN:
        Path(SHARED_RUN).mkdir(parents=True, exist_ok=True)
        return Path(SHARED_RUN)
    return tmp_path_factory.mktemp("run")


@pytest.fixture(scope="module")
def narrative_run(tmp_path_factory):
    """The main narrative (Parts I and II, notebooks 01-08) at quick parameters: what ``make test`` runs."""
    out = _run_folder(tmp_path_factory)
    return run_notebooks(out, quick=True, only=list(NARRATIVE)), out


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    """Every notebook at quick parameters (the studies read what 01-08 made): ``make test-studies``. In a folder
    shared with ``make test`` whose summary holds all of 01-08, only the studies run, on that run's data."""
    out = _run_folder(tmp_path_factory)
    summary_file = out / "summary.json"
    done = json.loads(summary_file.read_text()) if summary_file.exists() else {}
    narrative = [p.stem for p in notebook_paths() if p.stem[:2] in NARRATIVE]
    if all(stem in done and (out / f"{stem}.ipynb").exists() for stem in narrative):
        studies = run_notebooks(out, quick=True, only=list(PARTS["studies"]))
        return {**{stem: done[stem] for stem in narrative}, **studies}, out
    return run_notebooks(out, quick=True), out


def test_committed_notebooks_are_clean():
    paths = notebook_paths()
    assert [p.stem[:2] for p in paths] == [f"{k:02d}" for k in range(1, len(paths) + 1)]
    for p in paths:
        nb = nbformat.read(p, as_version=4)
        code = [c for c in nb.cells if c.cell_type == "code"]
        assert all(not c.outputs and c.execution_count is None for c in code), f"{p.name} carries outputs"
        tagged = [c for c in nb.cells if "parameters" in c.metadata.get("tags", [])]
        assert len(tagged) == 1, f"{p.name} needs exactly one cell tagged 'parameters'"
        for name in QUICK_PARAMETERS.get(p.stem, {}):
            assert name in tagged[0].source, f"{p.name}: quick parameter {name} is not in its parameters cell"


def _ran_and_recorded(run, stems):
    summary, out = run
    assert set(summary) == set(stems)
    for stem, entry in summary.items():
        assert entry["results"], f"{stem} recorded nothing"
        assert (out / f"{stem}.ipynb").exists()


def test_the_narrative_ran_and_recorded(narrative_run):
    _ran_and_recorded(narrative_run, [p.stem for p in notebook_paths() if p.stem[:2] in NARRATIVE])


def test_parts_cover_every_notebook_once():
    numbers = [n for part in PARTS.values() for n in part]
    assert sorted(numbers) == [p.stem[:2] for p in notebook_paths()] and len(set(numbers)) == len(numbers)


@pytest.mark.studies
def test_every_notebook_ran_and_recorded(quick_run):
    _ran_and_recorded(quick_run, [p.stem for p in notebook_paths()])


def test_01_linear_elasticity(narrative_run):
    r = narrative_run[0]["01_linear_elasticity"]["results"]
    assert r["hooke_nu"] == pytest.approx(0.3, abs=1e-12)
    assert r["block_max_rel_error"] < 1e-6
    assert r["block_nu_recovered"] == pytest.approx(0.3, rel=1e-6)
    assert r["neohookean_vs_closed_form_max_rel"] < 1e-4
    assert all(v > 1 for v in r["neohookean_over_linear"].values())  # stiffening in compression
    assert 1.0 < r["friction_force_ratio_0.7"] < 1.5
    assert r["scaling_max_rel_deviation"] < 1e-9
    assert r["shape_max_deviation_m"] < 1e-12
    # deterministic values of the quick run (structured block meshes, no fTetWild): pinned, as recommenders does
    assert r["friction_force_ratio_0.7"] == pytest.approx(1.1254440988, rel=1e-6)
    assert r["neohookean_over_linear"] == pytest.approx({"0.05": 1.0409678425, "0.15": 1.1398010415}, rel=1e-6)


def test_02_objects_and_meshes(narrative_run):
    r = narrative_run[0]["02_objects_and_meshes"]["results"]
    assert set(r["extents_m"]) == {"banana", "lemon", "orange", "rectangle"}
    assert all(q["min_dihedral_deg"] > 5 and q["n_tets"] > 300 for q in r["quality"].values())
    params = QUICK_PARAMETERS["02_objects_and_meshes"]
    assert len(r["convergence"]) == len(params["EDGE_LENGTHS_R"]) * len(params["CONVERGENCE_OBJECTS"])  # none above MAX_TETS
    for row in r["convergence"]:
        assert row["n_tets"] > 300 and math.isfinite(row["relative_mean"]) and row["relative_mean"] > 0
    assert set(r["chosen_relative_to_finest"]) == set(params["CONVERGENCE_OBJECTS"])
    # Hertz's ball: a(F) within 5 % on every level, the force above Hertz's and falling with refinement
    hertz = r["hertz"]["rows"]
    assert len(hertz) == params["HERTZ_LEVELS"]
    assert all(abs(row["a_over_hertz"] - 1) < 0.05 for row in hertz)
    forces = [row["force_over_hertz"] for row in hertz]
    assert forces == sorted(forces, reverse=True) and forces[-1] > 1.0
    assert r["hertz"]["monotone"] and 1.0 < r["hertz"]["extrapolated_force_over_hertz"] < forces[-1]
    ref = r["reference_meshes"]
    assert len(ref) == params["REFERENCE_GRASPS"] * len(params["REFERENCE_OBJECTS"])
    for row in ref:
        g = [row[f"g_level{k}"] for k in range(3)]
        assert row["mesh_over_finest"] == pytest.approx(row["g_mesh"] / g[-1], rel=1e-12) and 0.5 < row["mesh_over_finest"] < 2
        assert row["n_tets_level0"] < row["n_tets_level1"] < row["n_tets_level2"]
        assert 1.0 < row["neohookean_over_linear"] < 1.2  # finite strain stiffens a 3 mm squeeze by a few per cent
    spread = r["reference_spread"]
    assert spread["per_object"]["all"]["count"] == params["REFERENCE_SPREAD_GRASPS"] * len(params["REFERENCE_OBJECTS"])
    assert 0 < spread["abs_error_95_pct"] < 50


def test_03_grasp_sampling(narrative_run, tmp_path):
    r = narrative_run[0]["03_grasp_sampling"]["results"]
    n = QUICK_PARAMETERS["03_grasp_sampling"]["N_GRASPS"]
    assert set(r["acceptance"]) == {"banana", "lemon", "orange", "rectangle"}
    for row in r["acceptance"].values():
        assert row["grasps"] == n and 0 < row["antipodal_rate"] <= 1 and 0 < row["collision_free_rate"] <= 1
    assert all(a <= r["half_angle_deg"] + 1e-9 for a in r["max_normal_angle_deg"].values())
    assert r["triangle_antipodal_counts"]["0.01"] == 0 and r["triangle_antipodal_counts"]["0.5"] > 0


def test_04_squeeze_simulation(narrative_run):
    r = narrative_run[0]["04_squeeze_simulation"]["results"]
    assert r["pad_mm"] == [20.0, 10.0, 2.0]
    for label in ("soft", "stiff"):
        run = r[label]
        assert abs(run["rel_to_static"]) < 5e-3
        assert run["distance_final_m"] < run["distance_initial_m"]
    assert r["stiff"]["distance_final_m"] > r["soft"]["distance_final_m"]  # the drives give more to the stiffer object
    assert r["stiff"]["force_n"] > r["soft"]["force_n"]
    assert 0.2 < r["depth_seen_fraction"] < 1.0


RECTANGLE_G_MESH = [1.4783453752383229e-05, 2.2413125877696454e-05]  # N/Pa, the quick run's two rectangle grasps


def test_05_dataset(narrative_run):
    r = narrative_run[0]["05_dataset"]["results"]
    p = QUICK_PARAMETERS["05_dataset"]
    assert r["samples"] == 4 * p["SAMPLES_PER_OBJECT"]
    lo, hi = r["E_range_pa"]
    assert 2e4 <= lo < hi < 5e5
    assert set(r["force_per_pa_by_object"]) == {"banana", "lemon", "orange", "rectangle"}
    assert 0 < r["kb_per_sample"] < 200
    assert r["within_grasp_rel_std"] < 0.05
    # pinned: E is drawn from the seed alone
    assert r["E_range_pa"] == pytest.approx([38653.30980680771, 449586.91557912255], rel=1e-12)
    # the thesis's labels, the dataset mesh's own forces: F/E of each object's samples spans its grasps' g on that mesh,
    # give or take the drives (a stiff object closes them less); the rectangle's structured mesh gives the same g every
    # run, so its span is pinned (fTetWild's meshes of the curved objects differ from run to run, so theirs are not)
    assert r["force_labels"] == "mesh" and "label_grasps" not in r
    span = r["force_per_pa_by_object"]["rectangle"]
    assert 0.9 * min(RECTANGLE_G_MESH) < span["min"] <= span["max"] < 1.05 * max(RECTANGLE_G_MESH)
    assert span["max"] / span["min"] > 1.3  # two grasps, two lines: the fan the images must explain


def test_06_training(narrative_run):
    """The run trained the asked epochs on notebook 05's samples split 80/20 (the thesis's random split), chose the
    epoch of lowest validation loss, and its recorded 95 % levels are those of its own predictions file."""
    import pandas as pd

    r = narrative_run[0]["06_training"]["results"]
    p5 = QUICK_PARAMETERS["05_dataset"]
    assert r["preset"] == "cpu" and r["epochs"] == QUICK_PARAMETERS["06_training"]["EPOCHS"] and 0 <= r["best_epoch"] < r["epochs"]
    pred = pd.read_csv(r["predictions_csv"])
    assert len(pred) == 4 * p5["SAMPLES_PER_OBJECT"] and set(pred.split) == {"train", "validation"}
    assert (pred.split == "validation").sum() == round(0.2 * len(pred))
    assert not set(pred[pred.split == "train"]["sample"]) & set(pred[pred.split == "validation"]["sample"])
    err = (pred.E_pred_pa / pred.E_true_pa - 1).abs().to_numpy() * 100
    for split in ("train", "validation"):
        assert r["p95_pct"][split] == pytest.approx(np.percentile(err[(pred.split == split).to_numpy()], 95), rel=1e-6)
    assert (pred.E_pred_pa > 0).all() and 2e4 <= pred.E_true_pa.min() and pred.E_true_pa.max() < 5e5


def test_07_results(narrative_run):
    """Tables 5.1-5.3 are notebook 06's predictions summarised (the same 95 % level, the samples of each E range
    adding up), beside the thesis's published values."""
    from ymlab.analysis import THESIS_TABLE_5_1

    r = narrative_run[0]["07_results"]["results"]
    r6 = narrative_run[0]["06_training"]["results"]
    t = r["table_5_1"]
    assert [(row["split"], row["level"]) for row in t] == [(s, lv) for s in ("train", "validation") for lv in ("68 %", "95 %", "99.7 %")]
    assert [row["thesis (%)"] for row in t] == [*THESIS_TABLE_5_1["train"], *THESIS_TABLE_5_1["validation"]]
    assert THESIS_TABLE_5_1["validation"][1] == 3.017  # the thesis's headline, Table 5.1
    for split in ("train", "validation"):
        ours = {row["level"]: row["ymlab (%)"] for row in t if row["split"] == split}
        assert ours["95 %"] == pytest.approx(r6["p95_pct"][split], rel=1e-6)  # the same run, read by another notebook
        assert ours["68 %"] <= ours["95 %"] <= ours["99.7 %"]
    for name in ("table_5_2", "table_5_3"):
        ranges = [(row["split"], row["E range (Pa)"]) for row in r[name]]
        assert ranges == [(s, e) for s in ("train", "validation") for e in ("2e4-5e4", "5e4-2e5", "2e5-5e5", "overall")]
        for split in ("train", "validation"):
            rows = {row["E range (Pa)"]: row["samples"] for row in r[name] if row["split"] == split}
            assert rows["2e4-5e4"] + rows["5e4-2e5"] + rows["2e5-5e5"] == rows["overall"] == r["samples"][split]
    h = r["hypothesis"]
    assert h["quantile_pct"] == pytest.approx(r6["p95_pct"]["validation"], rel=1e-6)  # §1.6 tests the validation 95 % level


def test_08_beyond(narrative_run):
    r = narrative_run[0]["08_beyond"]["results"]
    p = QUICK_PARAMETERS["08_beyond"]
    levels = ("68 % (%)", "95 % (%)", "99.7 % (%)")
    names = [row["experiment"] for row in r["splits"]]
    assert names == ["random split (thesis)", "by grasp"] + [f"leave out {o}" for o in ("banana", "lemon", "orange", "rectangle")]
    for row in r["splits"] + r["shapes"] + r["nu"]["E_table"]:
        q = [row[k] for k in levels]
        assert all(math.isfinite(v) and v >= 0 for v in q), row["experiment"]
    assert all(row["model-based 95 % (%)"] < 1.0 for row in r["splits"])  # the model-based estimator sees only the sensor noise
    assert len(r["shapes"]) == 6 and set(r["family_unseen_by_kind"]) <= {"ellipsoid", "superquadric", "tube"}
    known, assumed = r["nu"]["E_table"][1]["95 % (%)"], r["nu"]["E_table"][2]["95 % (%)"]
    assert known < 1.0 and assumed > known  # assuming ν = 0.3 costs accuracy when ν varies
    assert 0 < r["nu"]["lemon_max_shape_change_mm"] < 1.0  # ν changes the shape by less than a millimetre
    f = r["force_noise"]
    assert [row["force noise σ (N)"] for row in f] == p["FORCE_NOISE_N"]
    assert f[-1]["model-based 95 % (%)"] > f[0]["model-based 95 % (%)"]
    d = r["depth_noise"]
    assert len(d) == len(p["DEPTH_NOISE_M"]) + 1 and len({row["model-based 95 % (%)"] for row in d}) == 1
    for row in r["estimate_demo"]:
        assert row["E from .npy (Pa)"] == pytest.approx(row["E in the run's predictions (Pa)"], rel=1e-4)
        assert math.isfinite(row["E from PNG in mm, CLI (Pa)"])
    assert r["estimate_demo"][1]["ν estimated"] is not None
    assert all(math.isfinite(row["95 % of errors below (%)"]) for row in r["summary"])


@pytest.mark.studies
def test_09_generalisation(quick_run):
    r = quick_run[0]["09_generalisation"]["results"]
    p = QUICK_PARAMETERS["09_generalisation"]
    runs = r["runs"]
    assert [(row["split"], row["seed"]) for row in runs] == [(s, seed) for s in ("sample", "grasp") for seed in p["SEEDS"]]
    for row in runs:
        q = [row[k] for k in ("68 % (%)", "95 % (%)", "99.7 % (%)")]
        assert all(math.isfinite(v) and v >= 0 for v in q)
        assert 0 <= row["within x1.1"] <= row["within x2"] <= row["within x10"] <= 1
        assert row["test 95 % upper limit (%)"] >= row["95 % (%)"] - 1e-9
        assert row["model-based 95 % (%)"] < 1.0  # the sensor-noise floor (precision, its own FEM)
        assert row["samples"] > 0 and row["grasps"] > 0
    assert [row["split"] for row in r["summary"]] == ["sample", "grasp"] and all(row["seeds"] == len(p["SEEDS"]) for row in r["summary"])
    v = r["variety"]  # section 3: grasp variety and the scaling curve
    assert v["samples"] == 4 * p["VARIETY_SAMPLES_PER_OBJECT"] and v["grasp_mu"] == 0.3
    assert [(row["train grasps per object"], row["seed"]) for row in v["runs"]] == [(n, s) for s in p["SCALING_SEEDS"] for n in p["SCALING_GRASPS"]]
    for seed in p["SCALING_SEEDS"]:
        runs = [row for row in v["runs"] if row["seed"] == seed]
        assert [row["train grasps"] for row in runs] == sorted(row["train grasps"] for row in runs)  # nested: more or equal
        assert all(row["train grasps"] <= 4 * row["train grasps per object"] for row in runs)
        assert all(row["epochs"] <= p["SCALING_MAX_EPOCHS"] and row["samples"] == runs[0]["samples"] for row in runs)  # one test part
        assert all(math.isfinite(row["95 % (%)"]) and row["model-based 95 % (%)"] < 1.0 for row in runs)
    assert [row["train grasps per object"] for row in v["curve"]] == p["SCALING_GRASPS"]
    assert math.isfinite(v["power_law"]["alpha"]) and v["power_law"]["target_pct"] == 5.0
    assert 0 < v["thesis_dataset_by_grasp"]["train grasps per object"] <= 2  # the quick thesis dataset has 2 grasps per object
    gb = r["geometry_baseline"]  # section 4: the physics-feature baseline on the same test parts
    estimators = ["Hertz x one fitted factor", "geometry regression", "learned (sections 1 and 3)", "mean-g (object known)"]
    assert [(row["dataset"], row["estimator"]) for row in gb["summary"]] == [(d, e) for d in ("variety", "thesis") for e in estimators]
    assert all(math.isfinite(row["95 % (%)"]) and row["95 % (%)"] > 0 for row in gb["summary"])
    assert len(gb["runs"]) == len(estimators) * (len(p["SCALING_SEEDS"]) + len(p["SEEDS"]))
    o = r["objects"]  # section 5: one object held out as the test set
    assert [(row["held out"], row["estimator"]) for row in o["summary"]] == [
        (h, e) for h in p["OBJECT_HOLDOUTS"] for e in ("learned", "mean-g (training objects)", "geometry regression")]
    assert all(row["seeds"] == len(p["OBJECT_SEEDS"]) and math.isfinite(row["95 % (%) mean"]) for row in o["summary"])
    assert all(row["grasps"] == 2 for row in o["runs"])  # every grasp of the held-out object (the quick dataset: 2 per object)
    a = r["augmentation"]  # section 6: depth-noise augmentation on the largest variety runs
    sigmas = [0.0] + [s * 1e3 for s in p["AUGMENT_DEPTH_NOISE_M"]]
    assert [(row["augment σ (mm)"], row["seed"]) for row in a["runs"]] == [(s, seed) for s in sigmas for seed in p["AUGMENT_SEEDS"]]
    assert a["train_grasps_per_object"] == max(p["SCALING_GRASPS"]) and a["chosen_on_validation_sigma_mm"] in sigmas
    largest = {row["seed"]: row for row in v["runs"] if row["train grasps per object"] == max(p["SCALING_GRASPS"])}
    for row in a["runs"]:
        assert all(math.isfinite(row[k]) for k in ("95 % (%)", "validation 95 % (%)", "train 95 % (%)"))
        if row["augment σ (mm)"] == 0 and row["seed"] in largest:  # section 3's own run, reused: the same test errors
            assert row["95 % (%)"] == pytest.approx(largest[row["seed"]]["95 % (%)"], rel=1e-9)
            assert row["samples"] == largest[row["seed"]]["samples"]
    h = r["heads"]  # section 7: the thesis's head against the physics head, random split
    assert [(row["head"], row["seed"]) for row in h["runs"]] == [(hd, seed) for hd in ("thesis", "physics") for seed in p["HEAD_ABLATION_SEEDS"]]
    section_1 = {row["seed"]: row for row in r["runs"] if row["split"] == "sample"}
    for row in h["runs"]:
        assert math.isfinite(row["95 % (%)"]) and row["samples"] == section_1[row["seed"]]["samples"]  # the same test part
        if row["head"] == "physics":  # section 1's own run, reused
            assert row["95 % (%)"] == pytest.approx(section_1[row["seed"]]["95 % (%)"], rel=1e-9)


@pytest.mark.studies
def test_10_sensors(quick_run):
    r = quick_run[0]["10_sensors"]["results"]
    table = {(row["split"], row["source"]): row for row in r["error_sources"]}
    assert set(table) == {(s, src) for s in ("sample", "grasp") for src in r["sources"]}
    for split in ("sample", "grasp"):
        ideal, gain = table[(split, "none (ideal)")], table[(split, "force gain")]
        assert ideal["model-based 95 % (%)"] < 1.0  # the precision floor: its own FEM, ideal sensors
        # a 2 % gain error reaches E one-to-one: the 95 % level of |N(0, 2 %)| is 3.9 %
        assert 1.0 < gain["model-based 95 % (%)"] < 8.0
        assert table[(split, "encoder")]["model-based 95 % (%)"] > ideal["model-based 95 % (%)"]
        assert table[(split, "all together")]["model-based 95 % (%)"] > gain["model-based 95 % (%)"] * 0.8
        assert table[(split, "depth camera")]["model-based 95 % (%)"] == pytest.approx(ideal["model-based 95 % (%)"], rel=1e-9)
        assert all(math.isfinite(row["learned 95 % (%)"]) for row in r["error_sources"])
    assert 0 < r["depth_camera"]["lost_pixels"] < r["depth_camera"]["seen_pixels"]
    assert 0 < r["depth_camera"]["noise_std_mm"] < 0.5
    assert {(row["model"], row["test"]) for row in r["shortcut"]} == {
        (m, t) for m in ("trained ideal", "trained with encoder noise") for t in ("ideal distances", "encoder distances")}
    trained = r["trained_with_sensors"]
    assert {(row["split"], row["model"], row["test"]) for row in trained} == {
        (s, m, t) for s in ("sample", "grasp") for m in ("trained ideal", "trained with the sensors") for t in ("ideal sensors", "all together")}
    assert all(math.isfinite(row["95 % (%)"]) and 0 <= row["within x1.1"] <= 1 for row in trained)


@pytest.mark.studies
def test_11_shape_family(quick_run):
    r = quick_run[0]["11_shape_family"]["results"]
    p = QUICK_PARAMETERS["11_shape_family"]
    fam = r["family"]
    assert fam["shapes"] == p["FAMILY_SHAPES"] and fam["samples"] == p["FAMILY_SHAPES"] * p["FAMILY_SAMPLES"]
    assert fam["grasps"] == p["FAMILY_SHAPES"] * p["FAMILY_GRASPS"] and len(fam["kinds"]) == 7 and fam["g_p95_over_p5"] > 1
    assert {m: v["samples"] for m, v in r["four"].items()} == {m: 4 * p["THESIS_SAMPLES"] for m in ("gmsh", "ftetwild")}
    for obj in ("banana", "lemon", "orange", "rectangle"):  # two meshers of one object: forces of the same order, not the same
        g_gmsh, g_ft = r["four"]["gmsh"]["median_g_n_per_pa"][obj], r["four"]["ftetwild"]["median_g_n_per_pa"][obj]
        assert g_gmsh > 0 and 0.3 < g_ft / g_gmsh < 3
    sets = ["family test shapes", "thesis's four, gmsh mesh", "thesis's four, ftetwild mesh"]
    assert [(row["test set"], row["seed"]) for row in r["runs"]] == [(s, seed) for seed in p["SEEDS"] for s in sets]
    n_test = round(p["VAL_FRACTION"] * p["FAMILY_SHAPES"])
    for row in r["runs"]:
        q = [row[k] for k in ("68 % (%)", "95 % (%)", "99.7 % (%)")]
        assert all(math.isfinite(v) and v >= 0 for v in q)
        assert 0 <= row["within x1.1"] <= row["within x2"] <= row["within x10"] <= 1 and math.isfinite(row["mean-g 95 % (%)"])
        if row["test set"] == "family test shapes":
            assert row["samples"] == n_test * p["FAMILY_SAMPLES"] and row["upper limit (%)"] >= row["95 % (%)"] - 1e-9
            assert row["model-based 95 % (%)"] < 1.0  # the sensor-noise floor (precision, its own FEM)
        else:
            assert row["samples"] == 4 * p["THESIS_SAMPLES"]
    assert [row["test set"] for row in r["summary"]] == sets and all(row["seeds"] == len(p["SEEDS"]) for row in r["summary"])
    kinds = {row["group"] for row in r["by_group"] if row["test set"] == "family test shapes"}
    assert kinds and kinds <= set(fam["kinds"])
    assert {row["group"] for row in r["by_group"] if row["test set"] != "family test shapes"} == {"banana", "lemon", "orange", "rectangle"}
    s = r["scaling"]
    n_train = p["FAMILY_SHAPES"] - 2 * n_test
    assert [row["train shapes"] for row in s["curve"]] == [*p["SCALING_SHAPES"], n_train]
    full = {row["seed"]: row for row in r["runs"] if row["test set"] == "family test shapes"}
    for row in s["runs"]:
        assert math.isfinite(row["95 % (%)"]) and row["epochs"] <= max(p["SCALING_MAX_EPOCHS"], p["EPOCHS"])
        if row["train shapes"] == n_train:  # section 2's run, reused
            assert row["95 % (%)"] == pytest.approx(full[row["seed"]]["95 % (%)"], rel=1e-9)
    assert math.isfinite(s["power_law"]["alpha"]) and s["power_law"]["n_at_target"] > 0


@pytest.mark.studies
def test_12_model_selection(quick_run):
    r = quick_run[0]["12_model_selection"]["results"]
    p = QUICK_PARAMETERS["12_model_selection"]
    sel = r["selection"]
    names = [row["candidate"] for row in sel]  # the parameters' order (the results file sorts its keys)
    assert sorted(names) == sorted(r["candidates"]) and names[0] == "baseline"
    best = min(sel, key=lambda row: row["validation 95 % (%)"])
    assert r["chosen_on_one_seed"] == best["candidate"]  # chosen on validation, the only numbers section 1 has
    assert all(set(row) == {"candidate", "validation 95 % (%)", "train 95 % (%)", "best epoch", "epochs", "training (s)"} for row in sel)
    assert all(0 <= row["best epoch"] < row["epochs"] == p["EPOCHS"] and row["training (s)"] > 0 for row in sel)
    compared = list(dict.fromkeys(["baseline", r["chosen_on_one_seed"]]))
    sets = ["family test shapes", "thesis's four, gmsh mesh", "thesis's four, ftetwild mesh"]
    assert [(row["configuration"], row["seed"], row["test set"]) for row in r["runs"]] == [(c, s, t) for c in compared for s in p["SEEDS"] for t in sets]
    n_test = round(p["VAL_FRACTION"] * p["FAMILY_SHAPES"])
    for row in r["runs"]:
        q = [row[k] for k in ("68 % (%)", "95 % (%)", "99.7 % (%)")]
        assert all(math.isfinite(v) and v >= 0 for v in q)
        assert row["samples"] == (n_test * p["FAMILY_SAMPLES"] if row["test set"] == "family test shapes" else 4 * p["THESIS_SAMPLES"])
    seed0 = {row["configuration"]: row["validation 95 % (%)"] for row in r["runs"] if row["seed"] == r["selection_seed"] and row["test set"] == sets[0]}
    for c in compared:  # the runs of section 2 with the selection seed are section 1's
        assert seed0[c] == pytest.approx(next(row["validation 95 % (%)"] for row in sel if row["candidate"] == c), rel=1e-9)
    val = {row["configuration"]: row["validation 95 % (%) mean"] for row in r["summary"] if row["test set"] == sets[0]}
    assert r["confirmed"] == (val[r["chosen_on_one_seed"]] <= val["baseline"])
    assert all(row["seeds"] == len(p["SEEDS"]) for row in r["summary"])


@pytest.mark.studies
def test_13_drives_and_camera(quick_run):
    r = quick_run[0]["13_drives_and_camera"]["results"]
    p = QUICK_PARAMETERS["13_drives_and_camera"]
    assert r["samples"] == 4 * p["SAMPLES_PER_OBJECT"]
    v = r["variants"]
    assert v["reference"]["drive_stiffness_rel_sigma"] == 0 and v["drives"]["drive_stiffness_rel_sigma"] == 0.1
    assert v["far camera"]["camera_r_m"] == 0.2 and v["reference"]["camera_r_m"] == 0.05
    assert r["drives"]["stiffness_rel_std"] == pytest.approx(0.1, rel=0.1)
    seen = r["seen_pixel_share"]  # from 20 cm the object fills less of the picture, and the D405-like camera loses some of it
    assert seen["20 cm, 58°"] < seen["5 cm, 45° (thesis)"] and 0 < seen["20 cm, D405-like"] < seen["20 cm, 58°"]
    cases = ["reference", "drives ±10 %", "drives ±10 %, the reference's model", "camera at 20 cm, ideal depth", "camera at 20 cm, D405-like at test",
             "camera at 20 cm, D405-like in training and test", "reference: mean-g baseline", "reference: model-based (precision)",
             "drives ±10 %: mean-g baseline", "drives ±10 %: model-based (precision)"]
    assert [(row["split"], row["seed"], row["case"]) for row in r["runs"]] == [(s, seed, c) for s in ("sample", "grasp") for seed in p["SEEDS"] for c in cases]
    n_test = {row["split"]: row["samples"] for row in r["runs"] if row["case"] == "reference"}
    for row in r["runs"]:
        q = [row[k] for k in ("68 % (%)", "95 % (%)", "99.7 % (%)")]
        assert all(math.isfinite(x) and x >= 0 for x in q) and row["samples"] == n_test[row["split"]]
        if "model-based" in row["case"]:
            assert row["95 % (%)"] < 1.0  # it reads the closing reached: the drives cost it nothing (precision)
    mb = {(row["split"], row["case"]): row["95 % (%)"] for row in r["runs"] if "model-based" in row["case"]}
    for split in ("sample", "grasp"):
        assert mb[(split, "drives ±10 %: model-based (precision)")] == pytest.approx(mb[(split, "reference: model-based (precision)")], abs=0.05)
    assert all(row["seeds"] == len(p["SEEDS"]) for row in r["summary"])


@pytest.mark.studies
def test_14_independent_reference(quick_run):
    r = quick_run[0]["14_independent_reference"]["results"]
    p = QUICK_PARAMETERS["14_independent_reference"]
    assert r["samples"] == 4 * p["SAMPLES_PER_OBJECT"] and r["contact_size_m"] == p["CONTACT_SIZE_M"]
    assert all(m["independent_min_dihedral_deg"] > 5 and m["independent_tets"] != m["dataset_tets"] for m in r["meshes"].values())
    lo, hi = r["nu_range"]
    assert lo <= r["nu_drawn"][0] < r["nu_drawn"][1] < hi
    factors = {(row["factor"], row["object"]): row for row in r["force_factors"]}
    assert {o for _, o in factors} == {"banana", "lemon", "orange", "rectangle", "all"}
    for row in factors.values():
        assert 0 < row["min"] <= row["2.5 %"] <= row["median"] <= row["97.5 %"] <= row["max"]
    nu = factors[("ν (per sample)", "all")]
    assert 0.95 < nu["min"] and nu["max"] < 1.05  # ±0.05 in ν moves g by a few per cent at most
    assert factors[("mesh (per grasp)", "all")]["max"] - factors[("mesh (per grasp)", "all")]["min"] > 0.01  # another mesh: g differs
    cases = ["learned, its own dataset", "learned, independent reference", "learned, calibrated by object", "model-based, the dataset's model",
             "model-based, the dataset's model, calibrated by object", "model-based, independent mesh, ν assumed 0.3",
             "model-based, independent mesh and true ν (precision)"]
    assert [(row["split"], row["seed"], row["case"]) for row in r["runs"]] == [(s, seed, c) for s in ("sample", "grasp") for seed in p["SEEDS"] for c in cases]
    for row in r["runs"]:
        q = [row[k] for k in ("68 % (%)", "95 % (%)", "99.7 % (%)")]
        assert all(math.isfinite(x) and x >= 0 for x in q)
        assert row["signed 2.5 % (%)"] <= row["median signed (%)"] <= row["signed 97.5 % (%)"]
    by = {(row["split"], row["case"]): row for row in r["runs"]}
    dataset = factors[("dataset's model (per sample)", "all")]["median"]
    for split in ("sample", "grasp"):
        assert by[(split, "model-based, independent mesh and true ν (precision)")]["95 % (%)"] < 1.0  # the noise floor
        # the dataset's model overstates g by its factor, so it understates E by about 1/factor
        assert by[(split, "model-based, the dataset's model")]["median signed (%)"] == pytest.approx((1 / dataset - 1) * 100, abs=3.0)
    nh = r["neohookean"]
    assert [row["object"] for row in nh] == p["NEOHOOKEAN_OBJECTS"] and all(1.0 < row["neohookean_over_linear"] < 1.1 for row in nh)


@pytest.mark.studies
def test_15_new_grasps(quick_run):
    r = quick_run[0]["15_new_grasps"]["results"]
    p = QUICK_PARAMETERS["15_new_grasps"]
    sel = r["selection"]
    names = list(dict.fromkeys(row["candidate"] for row in sel))  # the parameters' order (the results' JSON sorts keys)
    assert set(names) == set(r["candidates"]) and "baseline" in names and r["samples"] == 4 * p["SAMPLES_PER_OBJECT"]
    assert [(row["candidate"], row["seed"]) for row in sel] == [(n, s) for n in names for s in p["SEEDS"]]
    mean_val = {n: sum(row["validation 95 % (%)"] for row in sel if row["candidate"] == n) / len(p["SEEDS"]) for n in names}
    assert r["chosen"] == min(mean_val, key=mean_val.get)  # chosen on validation only
    sets = {(row["candidate"], row["test set"]) for row in r["runs"]}
    assert sets == {(n, "test grasps") for n in names} | {(n, "test grasps, independent reference") for n in {"baseline", r["chosen"]}}
    for row in r["runs"]:
        q = [row[k] for k in ("68 % (%)", "95 % (%)", "99.7 % (%)")]
        assert all(math.isfinite(x) and x >= 0 for x in q)
        assert row["validation 95 % (%)"] == next(s["validation 95 % (%)"] for s in sel if (s["candidate"], s["seed"]) == (row["candidate"], row["seed"]))
    n_test = {row["samples"] for row in r["runs"]}
    assert len(n_test) == 1  # every candidate and the independent reference on the same test samples


@pytest.mark.studies
def test_16_ensembles(quick_run):
    r = quick_run[0]["16_ensembles"]["results"]
    p = QUICK_PARAMETERS["16_ensembles"]
    estimators = list(r["estimators"])
    assert len(estimators) == 4 and {tuple(v) for v in r["estimators"].values()} == {(1, False), (1, True), (2, False), (2, True)}
    sel = r["selection"]
    pooled = list(r["pooled"])  # every candidate's members of a question with several, in one ensemble
    assert {tuple(v) for v in r["pooled"].values()} == {(2 * 3, False), (2 * 3, True)}  # 2 members of the grasps' 3 candidates
    assert {(x["question"], x["candidate"], x["estimator"], x["split seed"]) for x in sel} == {
        (q, c, e, s) for q, cs in r["candidates"].items() for c in cs for e in estimators for s in p["SPLIT_SEEDS"]} | {
        ("grasps", "all candidates", e, s) for e in pooled for s in p["SPLIT_SEEDS"]}
    for q, (cand, est) in r["chosen"].items():  # chosen on the mean validation error only
        mean = {}
        for x in sel:
            if x["question"] == q:
                mean.setdefault((x["candidate"], x["estimator"]), []).append(x["validation 95 % (%)"])
        assert (cand, est) == min(mean, key=lambda k: sum(mean[k]) / len(mean[k]))
    members = r["members"]
    assert len(r["candidates"]["grasps"]) == 3 and len(r["candidates"]["shapes"]) == 1
    assert len(members) == sum(len(cs) for cs in r["candidates"].values()) * len(p["SPLIT_SEEDS"]) * len(p["SEED_OFFSETS"])
    assert {m["seed"] - m["split seed"] for m in members} == set(p["SEED_OFFSETS"])
    runs = r["runs"]
    for row in runs:
        q = [row[k] for k in ("68 % (%)", "95 % (%)", "99.7 % (%)")]
        assert all(math.isfinite(x) and x >= 0 for x in q)
        single, spread = row["estimator"].startswith("single"), row["median member spread (log E)"]
        assert (spread is None or math.isnan(spread)) == single  # a single model has no spread
        corr = row["member error correlation"]
        assert (corr is None or math.isnan(corr)) == single
        if not single:
            assert spread > 0 and -1 <= corr <= 1  # members with other seeds differ
    sets = {(row["question"], row["test set"]) for row in runs}
    assert sets == {("grasps", "test grasps"), ("grasps", "test grasps, independent reference"), ("shapes", "family test shapes"),
                    ("shapes", "thesis's four, gmsh mesh")}
    assert [(row["candidate"], row["estimator"]) for row in runs if row["test set"] == "test grasps, independent reference"] == \
        [tuple(r["chosen"]["grasps"])] * len(p["SPLIT_SEEDS"])
    for q, test_set in (("grasps", "test grasps"), ("shapes", "family test shapes")):
        n = {row["samples"] for row in runs if (row["question"], row["test set"]) == (q, test_set)}
        assert len(n) == 1  # every option on the same test samples
    # member 0 is notebook 15's and 12's run: "single" reproduces their numbers
    r15 = {(x["candidate"], x["seed"]): x["95 % (%)"] for x in quick_run[0]["15_new_grasps"]["results"]["runs"] if x["test set"] == "test grasps"}
    singles = [row for row in runs if row["estimator"] == "single" and row["test set"] == "test grasps"]
    assert {(row["candidate"], row["split seed"]) for row in singles} <= set(r15) and singles
    for row in singles:
        assert row["95 % (%)"] == pytest.approx(r15[(row["candidate"], row["split seed"])], rel=1e-6)
    r12 = quick_run[0]["12_model_selection"]["results"]
    mirror12 = next(x["validation 95 % (%)"] for x in r12["selection"] if x["candidate"] == "mirror")  # its selection seed's run
    mirror16 = next(x["validation 95 % (%)"] for x in sel if (x["question"], x["candidate"], x["estimator"], x["split seed"]) ==
                    ("shapes", "mirror", "single", r12["selection_seed"]))
    assert mirror16 == pytest.approx(mirror12, rel=1e-6)


@pytest.mark.studies
def test_17_family_meshes(quick_run):
    r = quick_run[0]["17_family_meshes"]["results"]
    p = QUICK_PARAMETERS["17_family_meshes"]
    rows = r["rows"]
    assert len(rows) == len(r["members"]) == 7 * p["MEMBERS_PER_KIND"]  # every kind, one grasp each
    assert {row["kind"] for row in rows} == {"ellipsoid", "superquadric", "tube", "egg", "capsule", "box", "blob"}
    levels = [f"g_level{k}" for k in range(p["LEVELS"])]
    for row in rows:
        g = [row[c] for c in levels]
        assert all(math.isfinite(x) and x > 0 for x in g + [row["g_mesh"]])
        tets = [row[f"n_tets_level{k}"] for k in range(p["LEVELS"])]
        assert tets == sorted(tets) and tets[-1] > 1.5 * tets[0]  # each level finer
        assert row["mesh_over_finest"] == pytest.approx(row["g_mesh"] / g[-1], rel=1e-12)
        assert 0.5 < row["mesh_over_finest"] < 2.0
    ratios = [row["mesh_over_finest"] for row in rows]
    assert r["mesh_over_finest"]["median"] == pytest.approx(statistics.median(ratios), rel=1e-12)


@pytest.mark.studies
def test_18_what_limits_new_grasps(quick_run):
    r = quick_run[0]["18_what_limits_new_grasps"]["results"]
    p = QUICK_PARAMETERS["18_what_limits_new_grasps"]
    conditions = r["conditions"]
    assert len(conditions) == 8 and {v[0] for v in conditions.values()} == {"dataset mesh", "finer mesh"}
    assert sum(bool(v[1].get("tactile")) for v in conditions.values()) == 4
    assert sum(bool(v[1].get("tactile") and v[1].get("augment_mirror")) for v in conditions.values()) == 2  # the maps mirrored with the images
    runs = r["runs"]
    assert {(x["model"], x["scored on"], x["seed"]) for x in runs} == {(m, s, seed) for m in conditions for s in ("own labels", "other labels")
                                                                      for seed in p["SEEDS"]}
    for x in runs:
        q = [x[k] for k in ("68 % (%)", "95 % (%)", "99.7 % (%)")]
        assert all(math.isfinite(v) and v >= 0 for v in q)
    assert len({x["samples"] for x in runs}) == 1  # every model, both label sets, on the same test samples
    # the dataset mesh's models are notebook 13's and 15's runs: "own labels" reproduces their test numbers
    r15 = {(x["candidate"], x["seed"]): x["95 % (%)"] for x in quick_run[0]["15_new_grasps"]["results"]["runs"] if x["test set"] == "test grasps"}
    r15_ref = {(x["candidate"], x["seed"]): x["95 % (%)"] for x in quick_run[0]["15_new_grasps"]["results"]["runs"]
               if x["test set"] == "test grasps, independent reference"}
    for x in runs:
        if x["model"] in ("dataset mesh", "dataset mesh, mirror"):
            cand = "baseline" if x["model"] == "dataset mesh" else "mirror"
            if x["scored on"] == "own labels":
                assert x["95 % (%)"] == pytest.approx(r15[(cand, x["seed"])], rel=1e-9)
            elif (cand, x["seed"]) in r15_ref:
                assert x["95 % (%)"] == pytest.approx(r15_ref[(cand, x["seed"])], rel=1e-4)
    spread = {x["object"]: x for x in r["g_spread"]}
    assert set(spread) == {"banana", "lemon", "orange", "rectangle"}
    for x in spread.values():
        assert all(x[f"std log g: {k}"] >= 0 for k in ("dataset mesh", "finer mesh", "mesh factor"))
    by_object = r["by_object"]
    tested = {x["object"] for x in by_object}  # the objects with test grasps (a small split may leave one out)
    assert tested <= set(spread) and {(x["model"], x["object"]) for x in by_object} == {(m, o) for m in conditions for o in tested}
    # section 3: the tactile-feature regression, alone and averaged with each network of its labels, chosen on validation
    combined = r["combined"]
    for labels in ("dataset mesh", "finer mesh"):
        rows = [x for x in combined if x["labels"] == labels]
        nets = [m for m, v in conditions.items() if v[0] == labels]
        assert {x["option"] for x in rows} == {"regression", *nets, *(f"{m} + regression" for m in nets)}
        assert r["chosen"][labels] == min(rows, key=lambda x: x["validation 95 % (%) mean"])["option"]
        assert [x["option"] for x in rows if x["chosen"]] == [r["chosen"][labels]]
        for x in rows:
            assert math.isfinite(x["95 % (%) mean"]) and x["95 % (%) mean"] >= 0
    own = {(x["model"], x["seed"]): x["95 % (%)"] for x in runs if x["scored on"] == "own labels"}
    for x in r["combined_runs"]:
        if x["option"] in conditions:  # a network alone: its test number from section 2
            assert x["95 % (%)"] == pytest.approx(own[(x["option"], x["seed"])], rel=1e-12)


def _check_candidate_runs(r, seeds, names):
    """Notebooks 19 and 22 (``training.candidate_runs``): every candidate, test set and seed scored, each test set on
    the same samples for every candidate, and the choice made on the family's validation errors only. Returns the runs."""
    candidates = r["candidates"]
    assert set(candidates) == names
    runs = r["runs"]
    sets = {"family test shapes", "thesis's four, gmsh mesh", "thesis's four, ftetwild mesh"}
    assert {(x["candidate"], x["test set"], x["seed"]) for x in runs} == {(c, s, seed) for c in candidates for s in sets for seed in seeds}
    for s in sets:
        assert len({x["samples"] for x in runs if x["test set"] == s}) == 1  # every candidate on the same test samples
    val = {}
    for x in runs:
        if x["test set"] == "family test shapes":
            val.setdefault(x["candidate"], []).append(x["validation 95 % (%)"])
    assert r["chosen"] == min(val, key=lambda c: sum(val[c]) / len(val[c]))  # chosen on validation only
    from ymlab.objects import FAMILY_KINDS, OBJECT_NAMES

    thesis = set(OBJECT_NAMES)
    groups = {x["kind or object"] for x in r["by_kind"]}
    assert thesis <= groups  # the thesis's four, every one tested
    assert groups - thesis and groups <= set(FAMILY_KINDS) | thesis
    assert {x["candidate"] for x in r["by_kind"]} == names
    assert all(x["seeds"] == len(seeds) for x in r["by_kind"] if x["kind or object"] in thesis)  # tested whole with every seed
    assert all(1 <= x["seeds"] <= len(seeds) for x in r["by_kind"])  # a kind is tested by the seeds whose test shapes hold one
    return runs


@pytest.mark.studies
def test_19_tactile_new_shapes(quick_run):
    r = quick_run[0]["19_tactile_new_shapes"]["results"]
    runs = _check_candidate_runs(r, QUICK_PARAMETERS["19_tactile_new_shapes"]["SEEDS"], {"baseline", "mirror", "mirror, mirrored views", "tactile maps"})
    for x in runs:
        q = [x[k] for k in ("68 % (%)", "95 % (%)", "99.7 % (%)")]
        assert all(math.isfinite(v) and v >= 0 for v in q)
    views = {(x["test set"], x["seed"]): x["95 % (%)"] for x in runs if x["candidate"] == "mirror, mirrored views"}
    plain = {(x["test set"], x["seed"]): x["95 % (%)"] for x in runs if x["candidate"] == "mirror"}
    assert views != plain  # the mirrored views change the estimates of the same runs
    # the baseline and the mirror are notebook 12's runs: where notebook 12 tested them, the numbers agree
    r12 = {(x["configuration"], x["test set"], x["seed"]): x["95 % (%)"] for x in quick_run[0]["12_model_selection"]["results"]["runs"]}
    shared = [(x, r12[(x["candidate"], x["test set"], x["seed"])]) for x in runs if (x["candidate"], x["test set"], x["seed"]) in r12]
    assert shared and all(x["95 % (%)"] == pytest.approx(v, rel=1e-6) for x, v in shared)


@pytest.mark.studies
def test_20_four_levels(quick_run):
    from ymlab.references import monotone_sequence, observed_orders

    r = quick_run[0]["20_four_levels"]["results"]
    p = QUICK_PARAMETERS["20_four_levels"]
    rows = r["rows"]
    assert len(rows) == r["grasps"] == len(p["THESIS_OBJECTS"]) * p["THESIS_GRASPS"] + p["FAMILY_MEMBERS"]
    assert [row["object"] for row in rows] == r["objects"] == ["lemon", "ellipsoid-0"]
    assert r["sizes_near_mm"] == pytest.approx([p["SIZE_NEAR_M"] * 1e3 * 2 ** (-k / 2) for k in range(p["LEVELS"])])
    for row in rows:
        g = [row[f"g_level{k}"] for k in range(p["LEVELS"])]
        assert all(math.isfinite(x) and x > 0 for x in g + [row["g_mesh"]])
        orders = observed_orders(r["sizes_near_mm"], g)
        assert row["monotone_all"] == monotone_sequence(g)
        assert row["order_previous"] == pytest.approx(orders[-2], nan_ok=True) and row["order"] == pytest.approx(orders[-1], nan_ok=True)
        best = row["g_extrapolated"] if row["reliable"] else g[-1]
        assert row["mesh_over_best"] == pytest.approx(row["g_mesh"] / best, rel=1e-12)
        assert row["last_step"] == pytest.approx(g[-1] / g[-2] - 1, rel=1e-12)
        assert row["finest_three_spread"] == pytest.approx(max(g[-3:]) / min(g[-3:]) - 1, rel=1e-12)
        if row["reliable"]:  # Richardson from the three finest: g∞ = g₃ + (g₃ − g₂) / (r^p − 1)
            assert best == pytest.approx(g[-1] + (g[-1] - g[-2]) / (math.sqrt(2) ** row["order"] - 1), rel=1e-9)
            assert 0.5 <= row["order"] <= 4
    assert r["monotone_all"] == sum(bool(row["monotone_all"]) for row in rows)
    assert r["reliable"] == sum(bool(row["reliable"]) for row in rows)
    assert set(r["mesh_over_best"]) == {"thesis", "family"}
    # the same study on meshes that follow the pads' outline: other meshes, the same grasps and dataset meshes
    conf = r["conforming"]
    assert [row["object"] for row in conf["rows"]] == r["objects"]
    for row, plain in zip(conf["rows"], rows):
        g = [row[f"g_level{k}"] for k in range(p["LEVELS"])]
        assert all(math.isfinite(x) and x > 0 for x in g) and row["g_mesh"] == pytest.approx(plain["g_mesh"], rel=1e-12)
        assert row["monotone_all"] == monotone_sequence(g)
    assert conf["reliable"] == sum(bool(row["reliable"]) for row in conf["rows"])
    scored = {row["mesh"]: row for row in r["against_conforming"]}
    n_ref = conf["reliable"]
    assert all(row[f"within {r['tolerance']:.0%}"].endswith(f"of {n_ref}") for name, row in scored.items()
               if "dataset" not in name and "Richardson" not in name)
    assert sum("mortar" in name for name in scored) == r["mortar_levels"] + 2  # its levels and the dataset's two groups
    # section 5: every level alone (the coarser ones added), then each consecutive pair with a fixed order
    from ymlab.references import EXTRAPOLATION_ORDER, EXTRAPOLATION_ORDERS

    two = r["two_levels"]
    assert two["grasps"] == conf["reliable"] and two["package_order"] == EXTRAPOLATION_ORDER
    ks = list(range(-p["COARSE_LEVELS"], p["LEVELS"]))
    singles = [row for row in two["rows"] if len(row["levels"]) == 1]
    pairs = [row for row in two["rows"] if len(row["levels"]) == 2]
    ok = [row for row in conf["rows"] if row["reliable"]]
    assert [row["levels"] for row in singles] == [[k] for k in ks] and len(singles) + len(pairs) == len(two["rows"])
    assert [row["levels"] for row in pairs] == ([[k, k + 1] for k in ks[:-1]] if len({c["object"] for c in ok}) >= 2 else [])
    assert all(row["order"] is None or math.isnan(row["order"]) for row in singles)
    assert all(row["order"] in EXTRAPOLATION_ORDERS for row in pairs)
    assert two["order_2mm_pair"] == (pairs[2]["order"] if pairs else None)  # the 2 + 1.41 mm pair at full scale: levels 0 and 1
    assert len(two["moved_between_meshes"]) == 2 and all(0 <= m["median"] < 0.05 for m in two["moved_between_meshes"].values())
    for row in two["rows"]:
        assert row["seconds median"] > 0 and 0 <= row["held-out within 2%"] <= two["grasps"]
        if len(row["levels"]) == 1 and ok and row["levels"][0] >= 2:  # section 3's levels (its 2 and 1.41 mm are meshed again)
            k = row["levels"][0]
            assert row["held-out median abs"] == pytest.approx(np.median([abs(c[f"g_level{k}"] / c["g_extrapolated"] - 1) for c in ok]))
    # section 6: the same four levels extrapolated from the finest pair with the package's order, recomputed here
    unc, top = r["reference_uncertainty"], p["LEVELS"] - 1

    def finest_pair_at(c, k, order):  # the fixed-order value of levels k - 1 and k
        return c[f"g_level{k}"] + (c[f"g_level{k}"] - c[f"g_level{k - 1}"]) / (math.sqrt(2) ** order - 1)

    def finest_pair(c, order):
        return finest_pair_at(c, top, order)

    own = [abs(c["g_extrapolated"] / finest_pair(c, EXTRAPOLATION_ORDER) - 1) for c in ok]
    assert unc["own_order_vs_fixed_order"]["n"] == len(own)
    if own:
        assert unc["own_order_vs_fixed_order"]["median abs"] == pytest.approx(np.median(own), rel=1e-9)
    for order, name in ((1.0, "fixed_order_moved_to_1.0"), (1.4, "fixed_order_moved_to_1.4")):
        moved = [abs(finest_pair(c, order) / finest_pair(c, EXTRAPOLATION_ORDER) - 1) for c in conf["rows"]]
        assert unc[name]["n"] == len(conf["rows"]) and unc[name]["max abs"] == pytest.approx(max(moved), rel=1e-9)
    # the default pair is scored on every grasp against the fixed-order value, on the reliable ones against g∞
    assert unc["default_against_fixed_order"]["n"] == len(conf["rows"]) and unc["default_against_own_order"]["n"] == len(ok)
    # section 7: a fifth level; the five-level reference (Richardson on the three finest) recomputed from the rows
    five, new = r["five_levels"], f"g_level{p['LEVELS']}"
    sizes5 = [p["SIZE_NEAR_M"] * 1e3 * 2 ** (-k / 2) for k in range(p["LEVELS"] + 1)]
    assert five["sizes_near_mm"] == pytest.approx(sizes5) and [row["object"] for row in five["rows"]] == r["objects"]
    closer = 0
    for row, c in zip(five["rows"], conf["rows"]):
        g = [c[f"g_level{k}"] for k in range(p["LEVELS"])] + [row[new]]
        assert math.isfinite(row[new]) and row[new] > 0 and row["monotone_five"] == monotone_sequence(g)
        assert row["order_five"] == pytest.approx(observed_orders(sizes5, g)[-1], nan_ok=True)
        fixed_new = g[-1] + (g[-1] - g[-2]) / (math.sqrt(2) ** EXTRAPOLATION_ORDER - 1)
        assert row["g_finest_pair_fixed_order_five"] == pytest.approx(fixed_new, rel=1e-12)
        if row["reliable_five"]:
            assert row["g_inf_five"] == pytest.approx(g[-1] + (g[-1] - g[-2]) / (math.sqrt(2) ** row["order_five"] - 1), rel=1e-9)
            assert row["fixed_over_five_minus_1"] == pytest.approx(finest_pair(c, EXTRAPOLATION_ORDER) / row["g_inf_five"] - 1, rel=1e-9, abs=1e-12)
        # the reference from here on: the five-level value where reliable, else the fixed order on the new finest pair
        assert row["g_reference"] == pytest.approx(row["g_inf_five"] if row["reliable_five"] else fixed_new, rel=1e-12)
        assert row["reference"] == ("five levels" if row["reliable_five"] else "finest pair, fixed order")
        default = (1 + row["default_over_fixed_five_minus_1"]) * fixed_new  # the same default pair, scored against both
        assert row["default_over_reference_minus_1"] == pytest.approx(default / row["g_reference"] - 1, rel=1e-9, abs=1e-12)
        # each reference's prediction of the new level, g∞ + (g₃ − g∞)·√2^−p, made before it
        fixed = finest_pair(c, EXTRAPOLATION_ORDER)
        pred_fixed = fixed + (g[-2] - fixed) * math.sqrt(2) ** -EXTRAPOLATION_ORDER
        assert row["new_over_predicted_fixed_minus_1"] == pytest.approx(g[-1] / pred_fixed - 1, rel=1e-9, abs=1e-12)
        if c["reliable"]:
            pred_own = c["g_extrapolated"] + (g[-2] - c["g_extrapolated"]) * math.sqrt(2) ** -c["order"]
            assert row["new_over_predicted_own_minus_1"] == pytest.approx(g[-1] / pred_own - 1, rel=1e-9, abs=1e-12)
            closer += abs(g[-1] / pred_fixed - 1) < abs(g[-1] / pred_own - 1)
    assert five["predicted_both_ways"] == len(ok) and five["closer_to_fixed_order_prediction"] == closer
    assert five["reliable"] == sum(bool(row["reliable_five"]) for row in five["rows"])
    assert five["default_against_five"]["n"] == five["reliable"] and five["default_against_fixed_order_five"]["n"] == len(conf["rows"])
    assert five["default_against_reference"]["n"] == len(conf["rows"]) and five["five_against_fixed_order_five"]["n"] == five["reliable"]
    # each level and each pair of the four (fixed order) against the reference, recomputed from the rows
    refs = [row["g_reference"] for row in five["rows"]]
    for k in range(p["LEVELS"] - 1):
        pair = [finest_pair_at(c, k + 1, EXTRAPOLATION_ORDER) / ref - 1 for c, ref in zip(conf["rows"], refs)]
        score = five["pairs_against_reference"][f"{sizes5[k]:.2f} + {sizes5[k + 1]:.2f} mm"]
        assert score["n"] == len(pair) and score["max abs"] == pytest.approx(max(map(abs, pair)), rel=1e-9)
        assert score["within 2%"] == sum(abs(e) <= 0.02 for e in pair)
    for k in range(p["LEVELS"]):
        level = [c[f"g_level{k}"] / ref - 1 for c, ref in zip(conf["rows"], refs)]
        assert five["levels_against_reference"][f"{sizes5[k]:.2f} mm"]["median abs"] == pytest.approx(np.median(np.abs(level)), rel=1e-9)


def test_20_package_order_is_the_one_the_committed_full_run_chose():
    """`ymlab.references.EXTRAPOLATION_ORDER` is the order notebook 20's committed full run chose for the 2 + 1.41 mm
    pair (figures/20_four_levels.json): changing one without the other fails here."""
    import json
    from pathlib import Path

    from ymlab.references import EXTRAPOLATION_ORDER

    full = json.loads((Path(__file__).parents[1] / "figures" / "20_four_levels.json").read_text())["two_levels"]
    assert full["grasps"] >= 15 and full["order_2mm_pair"] == EXTRAPOLATION_ORDER
    pair = next(row for row in full["rows"] if row["levels"] == [0, 1])
    assert pair["order"] == EXTRAPOLATION_ORDER and pair["held-out within 2%"] <= full["grasps"]


@pytest.mark.studies
def test_21_quadratic_elements(quick_run):
    """Ten-node tetrahedra against notebook 20's committed five-level reference: the ratios are g over that reference (read
    back here), the ball is bracketed by the two discretisations, and on every mesh the ten-node force is the lower
    and the closer to the reference."""
    from pathlib import Path

    import pandas as pd

    r = quick_run[0]["21_quadratic_elements"]["results"]
    p = QUICK_PARAMETERS["21_quadratic_elements"]
    assert r["grasps"] == len(r["rows"]) == len(p["THESIS_OBJECTS"]) * p["THESIS_GRASPS"] + p["FAMILY_MEMBERS"]
    assert r["objects"] == ["lemon"] and r["sizes_near_mm"] == pytest.approx([4.0, 2 * 2 ** 0.5])
    ref = pd.read_csv(Path(__file__).parents[1] / "figures" / "20_five_levels.csv").set_index(["object", "grasp"])
    for row in r["rows"]:  # notebook 20's rule: the five-level g∞ where reliable, else the finest pair with the fixed order
        best = ref.loc[(row["object"], row["grasp"])]
        g_ref = best.g_inf_five if best.reliable_five else best.g_finest_pair_fixed_order_five
        assert row["g_ref"] == pytest.approx(g_ref, rel=1e-12) and row["ref_reliable"]
        assert row["ref_kind"] == ("five levels" if best.reliable_five else "finest pair, fixed order")
        for mesh in ("mesh", "level-2", "level-1"):
            linear, quadratic = row[f"linear_{mesh}_over_ref"], row[f"quadratic_{mesh}_over_ref"]
            assert 0.5 < quadratic < linear < 2 and abs(quadratic - 1) < abs(linear - 1)
            assert row[f"bracket_{mesh}"] == (quadratic <= 1 <= linear)
        assert row["n_tets_linear"] == row["n_tets_quadratic"]  # gmsh's outline-following meshes are deterministic: the same tetrahedra
    hertz = r["hertz"]
    assert len(hertz["rows"]) == p["HERTZ_LEVELS"] and hertz["bracketed"]
    for row in hertz["rows"]:
        assert row["quadratic_over_hertz"] < hertz["linear_extrapolated_over_hertz"] < row["linear_over_hertz"]
        assert row["contact_nodes"] > 0 and row["n_nodes"] > row["n_tets"]
    assert r["reliable"] == sum(row["ref_reliable"] for row in r["rows"])


@pytest.mark.studies
def test_22_tactile_mirror(quick_run):
    r = quick_run[0]["22_tactile_mirror"]["results"]
    runs = _check_candidate_runs(r, QUICK_PARAMETERS["22_tactile_mirror"]["SEEDS"],
                                 {"tactile maps", "tactile maps, mirrored views", "tactile maps, mirror", "tactile maps, mirror, mirrored views"})
    # the plain tactile runs are notebook 19's (run before it here): the same numbers, and the comparison table says so
    r19 = {(x["candidate"], x["test set"], x["seed"]): x["95 % (%)"] for x in quick_run[0]["19_tactile_new_shapes"]["results"]["runs"]}
    plain = {(x["test set"], x["seed"]): x["95 % (%)"] for x in runs if x["candidate"] == "tactile maps"}
    assert plain and all(v == pytest.approx(r19[("tactile maps", *k)], rel=1e-9) for k, v in plain.items())
    assert len(r["against_19"]) == len(plain)
    assert all(x["95 % (%)"] == pytest.approx(x["notebook 19's 95 % (%)"], rel=1e-9) for x in r["against_19"])
    for trained in ("tactile maps", "tactile maps, mirror"):  # the mirrored views (maps mirrored with them) change the estimates
        views = {(x["test set"], x["seed"]): x["95 % (%)"] for x in runs if x["candidate"] == f"{trained}, mirrored views"}
        same = {(x["test set"], x["seed"]): x["95 % (%)"] for x in runs if x["candidate"] == trained}
        assert views != same
    mirror = {(x["test set"], x["seed"]): x["95 % (%)"] for x in runs if x["candidate"] == "tactile maps, mirror"}
    assert mirror != plain  # the mirror augmentation trains other models
    kinds19 = {(x["test set"], x["kind or object"]): x["95 % (%) mean"] for x in quick_run[0]["19_tactile_new_shapes"]["results"]["by_kind"]
               if x["candidate"] == "tactile maps"}
    kinds = {(x["test set"], x["kind or object"]): x["95 % (%) mean"] for x in r["by_kind"] if x["candidate"] == "tactile maps"}
    assert kinds.keys() == kinds19.keys() and all(v == pytest.approx(kinds19[k], rel=1e-9) for k, v in kinds.items())  # the same runs by kind


@pytest.mark.studies
def test_23_cross_validated_grasps(quick_run):
    summary_all = quick_run[0]
    r = summary_all["23_cross_validated_grasps"]["results"]
    folds = QUICK_PARAMETERS["23_cross_validated_grasps"]["FOLDS"]
    parts = r["fold_grasps"]
    assert sorted(parts) == [str(k) for k in range(folds)]
    every = {tuple(g) for k in parts for p in parts[k].values() for g in p}
    for k, v in parts.items():  # no grasp in two parts of a fold; validation is the next fold's test
        tr, va, te = ({tuple(g) for g in v[p]} for p in ("train", "validation", "test"))
        assert tr and va and te and not (tr & va) and not (tr & te) and not (va & te) and tr | va | te == every
        assert va == {tuple(g) for g in parts[str((int(k) + 1) % folds)]["test"]}
    tested = [tuple(g) for v in parts.values() for g in v["test"]]
    assert len(tested) == len(set(tested)) == len(every)  # every grasp tested exactly once
    nets = {x["model"] for x in r["fold_runs"]}
    assert len(nets) == 4 and sorted(x["fold"] for x in r["fold_runs"]) == sorted(list(range(folds)) * 4)
    summary, per_fold = r["summary"], r["per_fold"]
    regs = ("regression", "regression, free edge", "regression, free edge, squeeze")
    for labels in ("dataset mesh", "finer mesh"):
        rows = {x["option"]: x for x in summary if x["labels"] == labels}
        mine = sorted(m for m in nets if m.startswith(labels))
        options = {*regs, *mine, *(f"{m} + {g}" for m in mine for g in regs)}
        assert set(rows) == options | {"chosen in each fold", "chosen in each fold, without the squeeze term"}
        for x in rows.values():
            assert x["samples"] == r["samples"] and x["folds"] == folds  # pooled: every sample of the dataset tested once
            q = [x[k] for k in ("68 % (%)", "95 % (%)", "99.7 % (%)")]
            assert all(math.isfinite(v) and v >= 0 for v in q)
            assert x["upper confidence limit 95 % (%)"] >= x["95 % (%)"] * 0.999
            assert 0 <= x["within x1.1"] <= x["within x2"] <= x["within x10"] <= 1
        # the choice in fold k is the lowest validation error of fold k, and the chosen row's folds are those options' test folds
        table = {(x["option"], x["fold"]): x for x in per_fold if x["labels"] == labels}
        assert {o for o, _ in table} == options
        winners = r["winners"][labels]
        assert len(winners) == folds
        for k, w in enumerate(winners):
            assert table[(w, k)]["validation 95 % (%)"] == min(table[(o, k)]["validation 95 % (%)"] for o in options)  # ties: either
        blind = {o for o in options if "squeeze" not in o}  # the candidates fixed before the squeeze term was found
        for k, w in enumerate(r["winners_blind"][labels]):
            assert w in blind and table[(w, k)]["validation 95 % (%)"] == min(table[(o, k)]["validation 95 % (%)"] for o in blind)
        chosen = rows["chosen in each fold"]
        assert chosen["fold 95 % mean (%)"] == pytest.approx(statistics.mean(table[(w, k)]["test 95 % (%)"] for k, w in enumerate(winners)), rel=1e-9)
        assert chosen["fold 95 % max (%)"] == pytest.approx(max(table[(w, k)]["test 95 % (%)"] for k, w in enumerate(winners)), rel=1e-9)
    for name in nets:  # a network alone: its per-fold test 95 % in the options table are the runs' own
        runs = {x["fold"]: x["test 95 % (%)"] for x in r["fold_runs"] if x["model"] == name}
        labels = "dataset mesh" if name.startswith("dataset mesh") else "finer mesh"
        assert all(next(x for x in per_fold if (x["labels"], x["option"], x["fold"]) == (labels, name, k))["test 95 % (%)"] == pytest.approx(v, rel=1e-9)
                   for k, v in runs.items())
    against = r["labels_against_g_inf"]  # notebook 05 (extrapolated labels) runs before it: its g∞ for the grasps both have
    from ymlab.runner import ROOT

    if (ROOT / "figures" / "05_dataset_extrapolated_labels.json").exists():  # 05's extrapolated-label record (G_INF_RECORD)
        assert against is not None
    if against is not None:
        assert {x["labels"] for x in against} == {"dataset mesh", "finer mesh"}
        for x in against:
            assert x["grasps"] >= 1 and math.isfinite(x["median offset (%)"]) and x["spread: std of log (%)"] >= 0
            assert 0.5 < x["exponent p: median"] < 2.5 and 0 <= x["fit: largest residual (%)"] < 2  # F ∝ s^p over the squeezes reached
    ref = r["against_g_inf"]  # the same estimates against g∞ (section 6): every option, section 3's choice kept
    assert (ref is None) == (against is None)
    if ref is not None:
        for labels in ("dataset mesh", "finer mesh"):
            own = {x["option"] for x in summary if x["labels"] == labels}
            rows = {x["option"]: x for x in ref if x["labels"] == labels}
            model_based = [o for o in rows if o.startswith("model-based")]  # reported beside the options, not one of them
            assert len(model_based) == 1 and set(rows) - set(model_based) == own
            mine = {x["option"]: x for x in summary if x["labels"] == labels}
            for o, x in rows.items():
                assert 0 < x["samples"] <= r["samples"] and x["folds"] == folds
                if x["samples"] == r["samples"] and o in mine:  # every grasp has g∞: the own-labels column is section 3's number
                    assert x["95 % against own labels (%)"] == pytest.approx(mine[o]["95 % (%)"], rel=1e-9)
                assert all(math.isfinite(x[k]) and x[k] >= 0 for k in ("95 % (%)", "95 % against own labels (%)"))
        moved = r["force_input"]  # each network re-run with c·F on every fold's test rows
        assert sorted((x["model"], x["fold"]) for x in moved) == sorted((m, k) for m in nets for k in range(folds))
        assert all(0 <= x["median abs(exact / scaled − 1) (%)"] <= x["largest (%)"] < 50 for x in moved)
    floor = r["feature_floor"]  # the tactile features fitted to one exact g per grasp, same folds: each label set, and g∞ with 05's record
    assert {("dataset mesh", "dataset mesh"), ("finer mesh", "finer mesh")} <= {(x["features of"], x["g"]) for x in floor}  # g∞: where 3 grasps a object have it
    assert all(x["grasps"] >= 1 and 0 <= x["median (%)"] <= x["95 % of abs(g_fit / g − 1) below (%)"] for x in floor)
    rep = r["squeeze_replication"]  # the three regressions and the per-fold choice among them, on other grasps, per mesher
    assert {(x["mesher"], x["option"]) for x in rep} == {(m, o) for m in ("ftetwild", "gmsh") for o in (*regs, "chosen in each fold")}
    for x in rep:
        assert x["folds"] == folds and x["samples"] > 0 and math.isfinite(x["95 % (%)"]) and x["95 % (%)"] >= 0


@pytest.mark.studies
def test_24_grasp_from_depth(quick_run):
    r = quick_run[0]["24_grasp_from_depth"]["results"]
    params = QUICK_PARAMETERS["24_grasp_from_depth"]
    assert r["grasps"] == 4 * params["GRASPS_PER_OBJECT"] and r["samples"] == 4 * params["SAMPLES_PER_OBJECT"]
    poses = r["pose_summary"]  # one estimate per grasp, each object's
    assert sum(x["grasps"] for x in poses) == r["grasps"] and r["pose_seconds_median"] > 0
    assert all(0 <= x["axis_error_deg_median"] <= 90 and 0 <= x["centre_within_2mm"] <= 1 for x in poses)
    mesh = {(x["pose"], x["object"]): x for x in r["dataset_mesh"]}
    assert set(mesh) == {(p, o) for p in ("known", "estimated from depth") for o in ("banana", "lemon", "orange", "rectangle", "all")}
    assert all(x["95 %"] < 0.5 for (p, _), x in mesh.items() if p == "known")  # the pose known: the force noise's precision floor
    assert all(math.isfinite(x["95 %"]) and x["68 %"] <= x["95 %"] <= x["99.7 %"] for x in mesh.values())
    assert mesh[("estimated from depth", "all")]["95 %"] > mesh[("known", "all")]["95 %"]  # the estimated grasps were squeezed
    seeds = {x["seed"]: x for x in r["seeds"]}  # the estimator's seeds on the dataset's mesh, and their spread
    assert set(seeds) == {str(k) for k in params["POSE_SEEDS"]} | {"mean", "min", "max"}
    assert seeds[str(params["POSE_SEEDS"][0])]["all"] == pytest.approx(r["dataset_mesh_95_pct"], rel=1e-12)
    for o in ("banana", "lemon", "orange", "rectangle", "all"):
        runs = [seeds[str(k)][o] for k in params["POSE_SEEDS"]]
        assert seeds["min"][o] == min(runs) <= seeds["mean"][o] <= max(runs) == seeds["max"][o]
    ref = r["converged"]  # the true and the estimated grasp squeezed on converged meshes
    assert [(x["object"], x["grasp_id"]) for x in ref] == [(o, k) for o, n in params["REFERENCE_GRASPS"].items() for k in range(n)]
    for x in ref:
        assert not x["reference_failed"]  # this grasp's estimate meets the box
        assert x["g_inf_estimated_n_per_pa"] != x["g_inf_true_n_per_pa"]  # two squeezes, not one
        assert x["error_pct"] == pytest.approx(100 * (x["g_inf_true_n_per_pa"] / x["g_inf_estimated_n_per_pa"] - 1), rel=1e-12)
        assert abs(x["error_pct"]) < r["target_pct"]  # the box's pose from a 96² image: g within the target on converged meshes
        assert 0.8 < x["mesh_over_g_inf"] < 1.25
    assert r["converged_within_target"] == sum(abs(x["error_pct"]) <= r["target_pct"] for x in ref) and r["converged_no_reference"] == 0
    assert r["converged_with_flat_tets"] == sum(x["flat_tets_true"] + x["flat_tets_estimated"] > 0 for x in ref)
    half = r["half_turns"]  # the reference against itself: the box's half turn about the closing axis, meshed afresh
    assert [x["grasp_id"] for x in half] == list(range(params["HALF_TURN_GRASPS"])) and r["half_turn_failed"] == 0
    true_ref = {x["grasp_id"]: x for x in ref if x["object"] == "rectangle"}
    for x in half:
        assert x["g_inf_n_per_pa"] == true_ref[x["grasp_id"]]["g_inf_true_n_per_pa"] != x["g_inf_half_turn_n_per_pa"]  # one grasp, two meshes
        assert x["disagreement_pct"] == pytest.approx(100 * (x["g_inf_n_per_pa"] / x["g_inf_half_turn_n_per_pa"] - 1), rel=1e-12)
        assert abs(x["disagreement_pct"]) < 2  # the quick grasp's two mesh realisations: within the convergence target's 2 %
        assert x["estimate_error_pct"] == true_ref[x["grasp_id"]]["error_pct"]
    assert {x["measure"] for x in r["half_turn_summary"]} == {"reference: true vs half turn", "estimator: true vs estimated (section 3)"}
    summary = {x["object"]: x for x in r["converged_summary"]}
    assert summary["all"]["grasps"] == len(ref) and summary["all"]["95 % (%)"] == pytest.approx(r["converged_95_pct"])
    assert summary["all"]["95 % (%)"] <= summary["all"]["largest (%)"] == pytest.approx(max(abs(x["error_pct"]) for x in ref))


def _check_second_look_attempts(r, params, blind_seed=None):
    """Notebooks 25 and 26 (one draw of grasps, ``blind_seed``): every test grasp's attempts follow the policy, and the
    seeds' spread rows are theirs."""
    attempts = [x for x in r["test_attempts"] if blind_seed is None or x["blind_seed"] == blind_seed]
    assert len(attempts) == sum(params["REFERENCE_GRASPS"].values()) * len(params["POSE_SEEDS"])
    for x in attempts:
        assert 1 <= x["attempts"] <= params["ATTEMPTS"] and 0 <= x["kept"] < x["attempts"]
        if x["first_score_m"] > 1e-6 * r["threshold_um"]:  # a cost above the threshold is always looked at again
            assert x["attempts"] > 1
        if x["attempts"] == 1:  # and one looked at once was accepted: cheap enough, its axis on the object
            assert x["first_score_m"] <= 1e-6 * r["threshold_um"] and x["axis_meets_object"]
        if x["kept"] > 0:
            assert x["score_m"] != x["first_score_m"]
    seeds = {(x["seed"], x["estimator"]): x for x in r["seeds"] if blind_seed is None or x["blind_seed"] == blind_seed}
    assert len(seeds) == 2 * (len(params["POSE_SEEDS"]) + 3)
    for est in ("first attempt", "second look"):
        runs = [seeds[(str(s), est)]["all"] for s in params["POSE_SEEDS"]]
        assert seeds[("min", est)]["all"] == min(runs) <= seeds[("mean", est)]["all"] <= max(runs) == seeds[("max", est)]["all"]
        assert all(math.isfinite(v) and v >= 0 for v in runs)


@pytest.mark.studies
def test_25_second_look(quick_run):
    r = quick_run[0]["25_second_look"]["results"]
    params = QUICK_PARAMETERS["25_second_look"]
    n_test = sum(params["REFERENCE_GRASPS"].values())
    assert r["test_grasps"] == n_test and r["dev_grasps"] == 4 * params["DEV_GRASPS_PER_OBJECT"] and r["attempts"] == params["ATTEMPTS"]
    choice = {x["threshold_um"]: x for x in r["threshold_choice"]}  # chosen on the development grasps only
    assert set(choice) == {"none", *params["THRESHOLDS_UM"]} and r["threshold_um"] in params["THRESHOLDS_UM"]
    candidates = [x for k, x in choice.items() if k != "none"]
    lowest = min(x["95 % (%)"] for x in candidates)
    assert choice[r["threshold_um"]]["95 % (%)"] == lowest and choice[r["threshold_um"]]["chosen"]
    assert r["threshold_um"] == max(x["threshold_um"] for x in candidates if x["95 % (%)"] == lowest)  # ties: fewer second looks
    assert choice["none"]["mean attempts"] == 1 and all(1 <= x["mean attempts"] <= params["ATTEMPTS"] for x in candidates)
    assert all(c["mean attempts"] >= d["mean attempts"] for c, d in zip(candidates, candidates[1:]))  # a higher threshold, fewer looks
    _check_second_look_attempts(r, params)
    ref = r["converged"]
    assert [(x["object"], x["grasp_id"]) for x in ref] == [(o, k) for o, n in params["REFERENCE_GRASPS"].items() for k in range(n)]
    same = lambda a, b: np.array_equal([a], [b], equal_nan=True)  # noqa: E731  (a grasp without a reference is NaN in both)
    for x in ref:
        assert x["error_pct"] == pytest.approx(100 * (x["g_inf_true_n_per_pa"] / x["g_inf_kept_n_per_pa"] - 1), rel=1e-12, nan_ok=True)
        if x["kept"] == 0:  # not looked at again, or the first attempt kept: the same grasp, the same cached reference
            assert same(x["g_inf_kept_n_per_pa"], x["g_inf_first_n_per_pa"]) and same(x["error_pct"], x["first_error_pct"])
    summary = {(x["object"], x["estimator"]): x for x in r["converged_summary"]}
    assert summary[("all", "second look")]["95 % (%)"] == pytest.approx(r["converged_95_pct"])
    assert summary[("all", "first attempt")]["95 % (%)"] == pytest.approx(r["converged_95_pct_first_attempt"])
    assert summary[("all", "second look")]["grasps"] == len(ref) and r["converged_looked_at_again"] == sum(x["attempts"] > 1 for x in ref)
    quick24 = {(x["object"], x["grasp_id"]): x for x in quick_run[0]["24_grasp_from_depth"]["results"]["converged"]}
    for x in ref:  # notebook 24's estimate is the first attempt: the same converged values
        y = quick24[(x["object"], x["grasp_id"])]
        assert same(x["g_inf_true_n_per_pa"], y["g_inf_true_n_per_pa"]) and same(x["g_inf_first_n_per_pa"], y["g_inf_estimated_n_per_pa"])


@pytest.mark.studies
def test_26_blind_test(quick_run):
    r = quick_run[0]["26_blind_test"]["results"]
    params = QUICK_PARAMETERS["26_blind_test"]
    draws = params["BLIND_SEEDS"]
    n_draw = sum(params["REFERENCE_GRASPS"].values())
    assert len(draws) == 2 and r["test_grasps"] == {str(s): n_draw for s in draws} and r["attempts"] == params["ATTEMPTS"]
    assert not {0, 7} & set(r["blind_seeds"])  # neither notebook 24's test grasps nor notebook 25's development ones
    for s in draws:
        _check_second_look_attempts(r, params, blind_seed=s)
    ref = r["converged"]
    assert [(x["blind_seed"], x["object"], x["grasp_id"]) for x in ref] == [(s, o, k) for s in draws for o, n in params["REFERENCE_GRASPS"].items() for k in range(n)]
    same = lambda a, b: np.array_equal([a], [b], equal_nan=True)  # noqa: E731
    for x in ref:
        for est in ("first", "kept"):
            assert x[f"{est}_error_pct"] == pytest.approx(100 * (x["g_inf_true_n_per_pa"] / x[f"g_inf_{est}_n_per_pa"] - 1), rel=1e-12, nan_ok=True)
        if x["kept"] == 0:  # the first attempt kept: the same grasp bit for bit (made, or read back), the same reference
            assert same(x["g_inf_kept_n_per_pa"], x["g_inf_first_n_per_pa"])
    true_g = {s: [x["g_inf_true_n_per_pa"] for x in ref if x["blind_seed"] == s] for s in draws}
    quick24 = [x["g_inf_true_n_per_pa"] for x in quick_run[0]["24_grasp_from_depth"]["results"]["converged"]]
    assert not set(true_g[draws[0]]) & set(true_g[draws[1]]) and not set(quick24) & {*true_g[draws[0]], *true_g[draws[1]]}  # fresh grasps
    summary = {(x["draw"], x["object"], x["estimator"]): x for x in r["converged_summary"]}
    errors = np.abs(np.nan_to_num([x["kept_error_pct"] for x in ref], nan=np.inf))
    assert summary[("both", "all", "second look")]["95 % (%)"] == r["converged_95_pct"] == float(np.percentile(errors, 95, method="higher"))
    assert summary[("both", "all", "second look")]["grasps"] == 2 * n_draw
    for s in draws:
        e = np.abs(np.nan_to_num([x["kept_error_pct"] for x in ref if x["blind_seed"] == s], nan=np.inf))
        assert r["converged_95_pct_by_draw"][str(s)] == float(np.percentile(e, 95, method="higher"))
    assert r["converged_within_target"] == int((errors <= r["target_pct"]).sum())
    from ymlab.analysis import miss_aware_interval

    assert tuple(r["converged_95_pct_interval"]) == miss_aware_interval(errors, n_boot=params["N_BOOT"])
    beside = {(x["grasps_from"], x["estimator"]): x for x in r["beside_25"]}  # notebook 25 ran first in this run
    r25 = quick_run[0]["25_second_look"]["results"]
    assert beside[("notebook 25's test grasps", "second look")]["95 % (%)"] == pytest.approx(r25["converged_95_pct"])
    assert beside[("fresh grasps (blind), draw both", "first attempt")]["95 % (%)"] == pytest.approx(r["converged_95_pct_first_attempt"])
    scoreable = [x for x in ref if math.isfinite(x["g_inf_true_n_per_pa"])]  # post hoc: a failure at the true grasp left out
    assert r["scoreable_grasps"] == len(scoreable)
    if scoreable:
        e = np.abs(np.nan_to_num([x["kept_error_pct"] for x in scoreable], nan=np.inf))
        assert r["scoreable_95_pct"] == float(np.percentile(e, 95, method="higher"))
        assert tuple(r["scoreable_95_pct_interval"]) == miss_aware_interval(e, n_boot=params["N_BOOT"])
    by_grasp = {(x["blind_seed"], x["object"], x["grasp_id"]): x for x in ref}
    for f in r["reference_failures"]:  # each listed failure is a missing value where it says
        x = by_grasp[(f["blind_seed"], f["object"], f["grasp_id"])]
        assert math.isnan(x["g_inf_true_n_per_pa" if f["at"] == "true" else f"g_inf_{f['at']}_n_per_pa"])
    assert len({(f["blind_seed"], f["object"], f["grasp_id"]) for f in r["reference_failures"]}) == sum(bool(x["failed"]) for x in ref)


def test_27_estimate_a_real_object(narrative_run):
    """A mesh file of the notebook's own making, squeezed with a ν and μ the estimator is not told: E by the physics
    route within a few per cent, the truth inside both 95 % intervals, the robot's sensors widening the interval by
    what their sources cost, and the priors' ranges costing what they should."""
    r = narrative_run[0]["27_estimate_a_real_object"]["results"]
    assert r["object"]["watertight"] and r["object"]["extent_mm"] == pytest.approx([43.19, 43.19, 62.0], abs=0.05)
    E = r["ideal"]["E_true_pa"]
    for case in ("ideal", "robot"):
        lo, hi = r[case]["E_95_pa"]
        assert lo < E < hi and abs(r[case]["error_pct"]) < 8, case
    ideal, robot = r["ideal"]["budget_95_pct"], r["robot"]["budget_95_pct"]
    assert robot["encoder"] > ideal["encoder"]  # the encoder's steps on top of its noise
    assert 3 < ideal["nu"] < 10  # ν unknown on [0.25, 0.45]
    assert ideal["registration"] == robot["registration"] and ideal["discretisation"] == robot["discretisation"]  # their error models
    assert r["ideal"]["seconds"]["total"] < 60 and not r["ideal"]["warnings"]
    assert any("registration" in w for w in r["robot"]["warnings"])  # the stereo camera's noise raises the fit's cost
    assert set(r["largest_source"]) == {"the thesis's sensors", "a robot's"} and set(r["largest_source"].values()) <= set(ideal)
