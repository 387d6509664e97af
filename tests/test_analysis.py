"""Chapter-5 statistics on predictions with known errors."""
import numpy as np
import pandas as pd
import pytest

from ymlab.analysis import accuracy_summary, error_quantiles, hypothesis_test, range_statistics, table_5_1, to_markdown, with_errors, within_factor

#: g read off a grasp's samples against the FEM at the squeeze: ν fixed; ν drawn on [0.2, 0.45], whose samples carry
#: the 4-point ν spline's error (up to 0.4 %, simulation.NuInterpolatedResponse); on notebook 14's dataset (ν on
#: [0.25, 0.35], 10 samples a grasp) 8 grasps agreed to 0.09 %
RTOL_READ_G = {"fixed ν": 5e-3, "ν drawn": 1e-2}


def make_predictions(rel_errors, E, split="validation", obj="lemon"):
    return pd.DataFrame({"split": split, "object": obj, "grasp_id": 0, "sample": np.arange(len(E)), "E_true_pa": E, "E_pred_pa": E * (1 + rel_errors)})


def test_quantiles_and_tables_on_known_errors():
    n = 1000
    E = np.linspace(2e4, 5e5, n, endpoint=False)
    rel = np.linspace(0, 0.1, n, endpoint=False) * np.where(np.arange(n) % 2, 1, -1)  # |error| uniform on [0, 10) %
    p = with_errors(pd.concat([make_predictions(rel, E), make_predictions(rel / 2, E, "train")]))
    q = error_quantiles(p)
    assert q.loc["validation", "95 %"] == pytest.approx(9.5, abs=0.02)
    assert q.loc["train", "68 %"] == pytest.approx(3.4, abs=0.02)
    t = table_5_1(p)
    assert list(t.columns) == ["split", "level", "ymlab (%)", "thesis (%)"] and len(t) == 6
    assert t.loc[(t.split == "validation") & (t.level == "95 %"), "thesis (%)"].item() == 3.017
    stats = range_statistics(p, "mean")
    overall = stats[(stats.split == "validation") & (stats["E range (Pa)"] == "overall")]
    assert overall["error (%)"].item() == pytest.approx(np.abs(rel).mean() * 100)
    assert overall["error (Pa)"].item() == pytest.approx(np.mean(np.abs(rel) * E))
    assert stats.samples[stats["E range (Pa)"] != "overall"].sum() == 2 * n
    per_object = range_statistics(pd.concat([p, p.assign(object="orange", error_pct=p.error_pct * 2)]), "mean", by=("split", "object"))
    assert set(per_object.object) == {"lemon", "orange"} and len(per_object) == 2 * 2 * 4
    md = to_markdown(t)
    assert md.count("\n") == 7 and md.startswith("| split |")


def test_hypothesis_test():
    E = np.full(500, 1e5)
    small = with_errors(make_predictions(np.random.default_rng(0).normal(0, 0.01, 500), E))
    large = with_errors(make_predictions(np.random.default_rng(0).normal(0, 0.05, 500), E))
    assert hypothesis_test(small)["holds"] and not hypothesis_test(large)["holds"]
    r = hypothesis_test(small)
    assert r["upper_confidence_limit_pct"] >= r["quantile_pct"]


def _grasp_correlated(rng, n_grasps=40, per_grasp=25):
    """Errors with a per-grasp offset (σ 2 %) much larger than the per-sample noise (σ 0.5 %)."""
    rel = np.repeat(rng.normal(0, 0.02, n_grasps), per_grasp) + rng.normal(0, 0.005, n_grasps * per_grasp)
    E = np.full(len(rel), 1e5)
    p = make_predictions(rel, E, split="test")
    p["grasp_id"] = np.repeat(np.arange(n_grasps), per_grasp)
    return with_errors(p)


def test_grasp_bootstrap_matches_the_spread_of_correlated_errors():
    """On errors correlated within grasps, the bootstrap over grasps gives the 95 % quantile the upper margin
    that 400 fresh draws of the whole experiment show (Monte Carlo), and its limit covers the population's q95
    far more often than a bootstrap over samples, which treats 25 samples of a grasp as independent."""
    qs = np.array([np.percentile(_grasp_correlated(np.random.default_rng(1000 + i)).error_pct, 95) for i in range(400)])
    truth = np.percentile(qs, 95) - np.median(qs)
    margin = lambda r: r["upper_confidence_limit_pct"] - r["quantile_pct"]  # noqa: E731
    by_grasp = [margin(hypothesis_test(_grasp_correlated(np.random.default_rng(200 + i)), "test", n_boot=500, seed=i)) for i in range(40)]
    by_sample = [margin(hypothesis_test(_grasp_correlated(np.random.default_rng(200 + i)), "test", n_boot=500, seed=i, cluster=None)) for i in range(40)]
    assert np.mean(by_grasp) == pytest.approx(truth, rel=0.3)
    assert np.mean(by_sample) < 0.4 * truth
    population_q95 = np.percentile(_grasp_correlated(np.random.default_rng(9), n_grasps=20000).error_pct, 95)
    cover = lambda **kw: np.mean([hypothesis_test(_grasp_correlated(np.random.default_rng(300 + i)), "test", n_boot=400, seed=i, **kw)  # noqa: E731
                                  ["upper_confidence_limit_pct"] >= population_q95 for i in range(60)])
    by_grasp_cover, by_sample_cover = cover(), cover(cluster=None)
    # nominal 95 %; with 40 grasps the percentile bootstrap still falls short (measured: 0.78 against 0.55)
    assert by_grasp_cover >= 0.7 and by_grasp_cover >= by_sample_cover + 0.15
    r = hypothesis_test(_grasp_correlated(np.random.default_rng(0)), "test")
    assert r["clusters"] == 40 and r["samples"] == 1000 and r["resampled"] == "object+grasp_id"


def test_within_factor_and_summary():
    E = np.full(10, 1e5)
    pred = E * np.array([1.0, 1.05, 1 / 1.05, 1.2, 0.6, 1.9, 2.5, 0.2, 11.0, -1.0])
    w = within_factor(E, pred)
    assert w == {"within x1.1": 0.3, "within x2": 0.6, "within x10": 0.8}
    s = accuracy_summary(make_predictions(pred / E - 1, E, split="test"))
    assert s["samples"] == 10 and s["grasps"] == 1 and s["within x2"] == 0.6
    assert s["95 % (%)"] == pytest.approx(np.percentile(np.abs(pred / E - 1) * 100, 95))


def test_bad_tables():
    with pytest.raises(ValueError, match="lacks columns"):
        with_errors(pd.DataFrame({"split": ["train"], "E_true_pa": [1.0]}))
    with pytest.raises(ValueError):
        with_errors(make_predictions(np.zeros(2), np.array([0.0, 1e5])))


def test_model_based_baseline_is_exact_without_noise():
    from ymlab.analysis import model_based_predictions

    E = np.array([3e4, 2e5, 4.5e5])
    g = np.array([3e-5, 2.5e-5, 3.5e-5])
    index = pd.DataFrame({"sample": [0, 1, 2], "object": "lemon", "grasp_id": [0, 1, 0], "E_pa": E, "static_force_n": E * g})
    exact = model_based_predictions(index.assign(force_n=E * g))
    assert np.allclose(exact.E_pred_pa, E, rtol=1e-12)
    noisy = with_errors(model_based_predictions(index.assign(force_n=E * g * 1.01)))
    assert np.allclose(noisy.error_pct, 1.0)
    g_wrong = g * 1.2  # e.g. the FEM at an assumed ν instead of the true one
    assumed = with_errors(model_based_predictions(index.assign(force_n=E * g), force_n=E * g * 1.2, g_per_pa=g_wrong))
    assert np.allclose(assumed.error_pct, 0.0, atol=1e-10)
    with pytest.raises(ValueError, match="one value per row"):
        model_based_predictions(index.assign(force_n=E * g), g_per_pa=g[:2])


def test_mean_g_baseline_and_quantile_rows():
    from ymlab.analysis import mean_g_predictions, quantile_table, quantiles

    g = np.array([1.0, 3.0, 2.0, 2.0, 5.0, 5.0]) * 1e-5
    index = pd.DataFrame({"sample": range(6), "object": ["lemon"] * 4 + ["orange"] * 2, "grasp_id": [0, 1, 2, 3, 0, 1], "E_pa": 1e5})
    index["force_n"] = index.E_pa * g
    p = mean_g_predictions(index, train_rows=[0, 1, 4], rows=[2, 3, 5])
    assert np.allclose(p.E_pred_pa, [1e5, 1e5, 1e5])  # lemon: mean of 1 and 3 is 2; orange: 5
    unseen = mean_g_predictions(index, train_rows=[0, 1], rows=[4], split_name="test")
    assert (p.split == "validation").all() and (unseen.split == "test").all()
    assert unseen.E_pred_pa.item() == pytest.approx(2.5e5)  # an object never trained on gets the overall mean g
    other = pd.DataFrame({"sample": [0, 1], "object": ["banana", "orange"], "grasp_id": [0, 0], "E_pa": 1e5, "force_n": [3.0, 4.0]})
    across = mean_g_predictions(other, train_rows=[0, 1, 4], rows=[0, 1], split_name="test", train_index=index)
    assert np.allclose(across.E_pred_pa, [3.0 / 3e-5, 4.0 / 5e-5])  # ḡ from the other dataset's training rows (banana: their mean)
    q = quantiles(np.arange(1001) / 10)
    assert q == {"68 %": pytest.approx(68.0), "95 %": pytest.approx(95.0), "99.7 %": pytest.approx(99.7)}
    t = quantile_table({"a": with_errors(p), "b": with_errors(unseen)}, thesis={"a": (1.0, 2.0, 3.0)})
    assert list(t.experiment) == ["a", "b"] and t["thesis 95 % (%)"].iloc[0] == 2.0 and np.isnan(t["thesis 95 % (%)"].iloc[1])
    with pytest.raises(ValueError):
        quantiles([])


def test_power_law_fit_recovers_a_known_curve_and_refuses_a_flat_one():
    from ymlab.analysis import power_law_fit

    rng = np.random.default_rng(0)
    n = np.repeat([15, 30, 60, 120, 240, 480], 3)
    e = 80.0 * n ** -0.5 * np.exp(rng.normal(0, 0.05, len(n)))  # 3 seeds per size, 5 % log scatter
    fit = power_law_fit(n, e, target_pct=5.0)
    assert fit["alpha"] == pytest.approx(0.5, abs=0.05) and fit["a"] == pytest.approx(80.0, rel=0.25)
    assert fit["n_at_target"] == pytest.approx((fit["a"] / 5.0) ** (1 / fit["alpha"]), rel=1e-12)
    assert 150 < fit["n_at_target"] < 400 and 0.01 < fit["log10_scatter"] < 0.04  # exact: 256; 0.05 / ln 10 = 0.022
    assert power_law_fit([10, 100], [7.0, 7.0], 5.0)["n_at_target"] == np.inf  # no gain with more data
    with pytest.raises(ValueError, match="two or more different"):
        power_law_fit([10, 10], [5.0, 4.0])
    with pytest.raises(ValueError, match="positive, finite"):
        power_law_fit([10, 20], [5.0, 0.0])


def test_equal_step_epochs():
    from ymlab.training import equal_step_epochs

    assert equal_step_epochs(40, 3840, 3840, 160) == 40
    assert equal_step_epochs(40, 960, 3840, 160) == 160  # a quarter of the data: four times the epochs
    assert equal_step_epochs(40, 1000, 3840, 160) == 154  # ⌈40 · 3.84⌉
    assert equal_step_epochs(40, 120, 3840, 160) == 160  # capped
    assert equal_step_epochs(40, 8000, 3840, 160) == 40  # never fewer than the preset's
    with pytest.raises(ValueError, match="equal_step_epochs needs"):
        equal_step_epochs(40, 0, 3840, 160)


def test_principal_curvatures_of_a_sphere_a_cylinder_and_a_box():
    import trimesh

    from ymlab.analysis import principal_curvatures

    def fitted(mesh, p, n, **kw):
        points, faces = trimesh.sample.sample_surface(mesh, 40000, seed=0)
        return principal_curvatures(points, mesh.face_normals[faces], p, n, **kw)

    k1, k2 = fitted(trimesh.creation.icosphere(4, radius=0.025), [0, 0, 0.025], [0, 0, 1], radius_m=0.004)
    assert k1 == pytest.approx(40.0, rel=0.03) and k2 == pytest.approx(40.0, rel=0.03)  # 1/R
    k1, k2 = fitted(trimesh.creation.cylinder(radius=0.02, height=0.1, sections=256), [0.02, 0, 0], [1, 0, 0], radius_m=0.004)
    assert k1 == pytest.approx(50.0, rel=0.03) and abs(k2) < 0.5  # across and along the axis
    box = trimesh.creation.box([0.08, 0.05, 0.03])
    assert np.allclose(fitted(box, [0.04, 0.02, 0.01], [1, 0, 0]), 0.0, atol=1e-6)  # near an edge: the other faces left out
    assert np.isnan(fitted(box, [0.04, 0.0, 0.0], [1, 0, 0], radius_m=1e-5)).all()  # too few points: unknown, not flat


def test_geometry_baseline_recovers_E_where_g_is_hertz_times_a_constant():
    import pandas as pd

    from ymlab.analysis import geometry_predictions, with_errors

    rng = np.random.default_rng(1)
    n = 60
    geom = pd.DataFrame({"sample": np.arange(n), "width_m": rng.uniform(0.03, 0.07, n), "R1_m": rng.uniform(0.02, 0.1, n),
                         "R2_m": rng.uniform(0.02, 0.1, n), "squeeze_m": np.full(n, 0.003), **{c: rng.uniform(5, 50, n) for c in
                         ("kappa1_1_per_m", "kappa2_1_per_m", "kappa1_2_per_m", "kappa2_2_per_m")}})
    geom["g_hertz_per_pa"] = (0.003 / (geom.R1_m ** (-1 / 3) + geom.R2_m ** (-1 / 3))) ** 1.5
    E = rng.uniform(2e4, 5e5, n)
    index = pd.DataFrame({"sample": np.arange(n), "object": "a", "grasp_id": np.arange(n), "E_pa": E, "force_n": 0.8 * geom.g_hertz_per_pa * E})
    tr, te = np.arange(40), np.arange(40, 60)
    exact = with_errors(geometry_predictions(index, geom, tr, te, hertz_only=True))
    assert exact.error_pct.max() < 1e-9 and np.allclose(exact.log_g_pred, exact.log_g_true)
    index["force_n"] *= np.exp(rng.normal(0, 0.1, n))  # g no longer Hertz's: the one-factor fit is off, the regression too
    noisy = with_errors(geometry_predictions(index, geom, tr, te, hertz_only=True))
    assert 3 < np.percentile(noisy.error_pct, 95) < 40
    with pytest.raises(ValueError, match="one row per row of the index"):
        geometry_predictions(index, geom.iloc[::-1], tr, te)


def test_seed_summary_reports_mean_and_range_over_seeds():
    from ymlab.analysis import seed_summary

    runs = pd.DataFrame({"split": ["a", "a", "a", "b"], "seed": [0, 1, 2, 0], "95 % (%)": [1.0, 2.0, 6.0, 4.0], "within x2": [0.5, 0.7, 0.9, 1.0]})
    s = seed_summary(runs, "split", ["95 % (%)", "within x2"]).set_index("split")
    assert s.loc["a", "seeds"] == 3 and s.loc["b", "seeds"] == 1
    assert (s.loc["a", "95 % (%) mean"], s.loc["a", "95 % (%) min"], s.loc["a", "95 % (%) max"]) == (3.0, 1.0, 6.0)
    assert s.loc["a", "within x2 mean"] == pytest.approx(0.7) and "within x2 min" not in s  # a range only for `spread`
    assert list(seed_summary(runs, "split", "within x2").columns) == ["split", "seeds", "within x2 mean"]  # one column by name


def test_by_kind_quantiles_groups_family_members_by_kind_and_keeps_only_the_sets_asked():
    from ymlab.analysis import by_kind_quantiles

    rng = np.random.default_rng(0)
    p = pd.DataFrame({"object": ["egg-0001"] * 100 + ["egg-0002"] * 100 + ["box-0003"] * 50, "error_pct": rng.uniform(0, 1, 250)})
    p.loc[p.object == "box-0003", "error_pct"] *= 10.0
    q = pd.DataFrame({"object": ["banana"] * 20, "error_pct": np.arange(20.0)})
    tested = {("a", "family", 0): p, ("a", "four", 0): q, ("a", "other", 0): q}
    out = by_kind_quantiles(tested, ["family", "four"]).set_index(["test set", "kind or object"])["95 % (%)"]
    assert set(out.index) == {("family", "egg"), ("family", "box"), ("four", "banana")}  # "other" left out, members pooled by kind
    assert out["family", "egg"] == pytest.approx(np.percentile(p.error_pct[:200], 95))
    assert out["family", "box"] == pytest.approx(np.percentile(p.error_pct[200:], 95)) and out["family", "box"] > 5
    assert out["four", "banana"] == pytest.approx(np.percentile(np.arange(20.0), 95))
    with pytest.raises(ValueError, match="no predictions"):
        by_kind_quantiles(tested, ["nothing"])


def test_signed_error_summary_and_calibration_by_object_remove_a_known_bias():
    from ymlab.analysis import calibrate_by_object, signed_error_summary

    rng = np.random.default_rng(0)
    n = 400
    obj = np.where(np.arange(n) % 2, "lemon", "orange")
    E = rng.uniform(2e4, 5e5, n)
    bias = np.where(obj == "lemon", 0.8, 1.1)  # a per-object factor, as a too-stiff or too-soft mesh gives
    scatter = np.exp(rng.normal(0, 0.02, n))
    p = pd.DataFrame({"split": "test", "object": obj, "grasp_id": 0, "E_true_pa": E, "E_pred_pa": E * bias * scatter})
    s = signed_error_summary(p[p.object == "lemon"])
    assert s["median signed (%)"] == pytest.approx(-20.0, abs=0.5)
    assert s["signed 2.5 % (%)"] < s["median signed (%)"] < s["signed 97.5 % (%)"]
    train, test = p.iloc[: n // 2], p.iloc[n // 2:].copy()
    test["E_pred_pa"] *= np.where(test.object == "lemon", 1.05, 0.97)  # test rows of their own bias: the factor is train's
    train_ratio = (train.E_pred_pa / train.E_true_pa).groupby(train.object).median()
    fixed = calibrate_by_object(train, test)
    assert np.allclose(fixed.E_pred_pa, test.E_pred_pa / test.object.map(train_ratio), rtol=1e-14, atol=0)
    assert set(fixed.columns) == set(test.columns) and (fixed.E_true_pa == test.E_true_pa).all()
    for name, left in (("lemon", 5.0), ("orange", -3.0)):  # what train's factor cannot know of is left
        assert signed_error_summary(fixed[fixed.object == name])["median signed (%)"] == pytest.approx(left, abs=0.6)
        assert signed_error_summary(test[test.object == name])["median signed (%)"] != pytest.approx(left, abs=5)
    ratio = (fixed.E_pred_pa / test.E_pred_pa).groupby(test.object).agg(["min", "max"])  # one factor per object
    assert np.allclose(ratio["min"], ratio["max"], rtol=1e-12)
    with pytest.raises(ValueError, match="orange"):
        calibrate_by_object(train[train.object == "lemon"], test)


def test_member_error_correlation_is_one_for_alike_members_and_near_zero_for_independent_ones():
    from ymlab.analysis import member_error_correlation

    rng = np.random.default_rng(0)
    base = pd.DataFrame({"split": "test", "object": "lemon", "grasp_id": np.arange(4000) // 10, "sample": np.arange(4000),
                         "E_true_pa": rng.uniform(2e4, 5e5, 4000)})
    shared = rng.normal(0, 0.1, 4000)
    alike = [base.assign(E_pred_pa=base.E_true_pa * np.exp(shared * k)) for k in (1.0, 2.0)]
    assert member_error_correlation(alike) == pytest.approx(1.0, abs=1e-12)
    own = [base.assign(E_pred_pa=base.E_true_pa * np.exp(rng.normal(0, 0.1, 4000))) for _ in range(3)]
    assert abs(member_error_correlation(own)) < 0.05
    half = [base.assign(E_pred_pa=base.E_true_pa * np.exp(shared + rng.normal(0, 0.1, 4000))) for _ in range(3)]
    assert member_error_correlation(half) == pytest.approx(0.5, abs=0.05)  # equal shared and own variance
    with pytest.raises(ValueError, match="at least two"):
        member_error_correlation(own[:1])


def test_cross_validated_summary_pools_the_folds_and_refuses_overlapping_or_unequal_folds():
    """Five folds of synthetic estimates with a per-grasp offset: the pooled test quantile is the quantile of all
    folds' test errors together (not the mean of the folds'), per object too; the per-fold spread brackets it; the
    grasp bootstrap's upper limit lies above the quantile; a sample tested twice, or options tested on other
    samples, are refused."""
    from ymlab.analysis import cross_validated_summary

    rng = np.random.default_rng(0)
    rows = [{"object": o, "grasp_id": g, "sample": f"{o}{g}-{k}", "E_true_pa": 1e5} for o in ("a", "b") for g in range(20) for k in range(6)]
    base = pd.DataFrame(rows)
    offset = dict(zip(zip(base.object, base.grasp_id), rng.normal(0, 0.05, len(base))))  # one error per grasp, correlated samples
    base["E_pred_pa"] = 1e5 * (1 + np.array([offset[k] for k in zip(base.object, base.grasp_id)]) + rng.normal(0, 0.01, len(base)))
    fold_of = base.grasp_id % 5

    def folds(p):
        return [{"test": p[fold_of == k].assign(split="test"), "validation": p[fold_of == (k + 1) % 5].assign(split="validation")} for k in range(5)]

    worse = base.assign(E_pred_pa=1e5 + 2 * (base.E_pred_pa - 1e5))
    t = cross_validated_summary({"model": folds(base), "worse": folds(worse)}, bound_pct=5.0).set_index("option")
    err = np.abs(base.E_pred_pa / 1e5 - 1) * 100
    assert t.loc["model", "95 % (%)"] == pytest.approx(np.percentile(err, 95)) and t.loc["model", "samples"] == len(base)
    assert t.loc["model", "validation 95 % (%)"] == pytest.approx(np.percentile(err, 95))  # every sample validated once too
    assert t.loc["model", "test 95 % a (%)"] == pytest.approx(np.percentile(err[base.object == "a"], 95))
    per_fold = [np.percentile(err[fold_of == k], 95) for k in range(5)]
    assert t.loc["model", "fold 95 % mean (%)"] == pytest.approx(np.mean(per_fold)) and t.loc["model", "fold 95 % min (%)"] == pytest.approx(min(per_fold))
    assert t.loc["model", "fold 95 % min (%)"] <= t.loc["model", "95 % (%)"] <= t.loc["model", "fold 95 % max (%)"]
    assert t.loc["worse", "95 % (%)"] == pytest.approx(2 * t.loc["model", "95 % (%)"], rel=0.05)
    h = hypothesis_test(with_errors(base.assign(split="test")), "test", 5.0, n_boot=2000, seed=0)  # the grasp bootstrap on all samples at once
    assert t.loc["model", "upper confidence limit 95 % (%)"] == pytest.approx(h["upper_confidence_limit_pct"], rel=1e-12)
    assert t.loc["model", "upper confidence limit 95 % (%)"] > t.loc["model", "95 % (%)"] and not t.loc["worse", "below 5 %"]
    twice = folds(base)
    twice[1]["test"] = pd.concat([twice[1]["test"], twice[0]["test"]])
    with pytest.raises(ValueError, match="tested in two folds"):
        cross_validated_summary({"model": twice})
    with pytest.raises(ValueError, match="not their test samples"):
        cross_validated_summary({"model": folds(base)[:3]})  # folds missing: what they validate is not what they test
    leaky = folds(base)
    leaky[2]["validation"] = leaky[2]["test"].assign(split="validation")
    with pytest.raises(ValueError, match="validates and tests the same sample"):
        cross_validated_summary({"model": leaky})
    with pytest.raises(ValueError, match="other samples"):
        cross_validated_summary({"model": folds(base), "fewer": [{k: f[k][f[k].object == "a"] for k in f} for f in folds(base)]})


def test_choose_per_fold_takes_each_folds_own_validation_and_never_its_test():
    """Two options, each better in some folds' validation: the choice follows validation fold by fold, and an option
    that is best on every test fold but worst on validation is never taken."""
    from ymlab.analysis import choose_per_fold

    def fold(val_err, test_err, k):
        rows = lambda e, split: pd.DataFrame({"split": split, "object": "a", "grasp_id": np.arange(10) + 10 * k, "sample": np.arange(10) + 10 * k,  # noqa: E731
                                              "E_true_pa": 1e5, "E_pred_pa": 1e5 * (1 + e * np.linspace(0.1, 1, 10))})
        return {"validation": rows(val_err, "validation"), "test": rows(test_err, "test")}

    options = {"steady": [fold(0.05, 0.05, k) for k in range(4)],
               "test-lucky": [fold(0.2, 0.0, k) for k in range(4)],
               "alternating": [fold(0.01 if k % 2 else 0.5, 0.1, k) for k in range(4)]}
    chosen, winners = choose_per_fold(options)
    assert winners == ["steady", "alternating", "steady", "alternating"]
    assert all(c is options[w][k] for k, (c, w) in enumerate(zip(chosen, winners)))
    with pytest.raises(ValueError, match="same number of folds"):
        choose_per_fold({"a": options["steady"], "b": options["steady"][:3]})


def _power_law_index(g0=2e-5, p=1.3, b=0.4, nu0=0.3, squeeze_m=0.003, seed=0):
    """Two grasps whose FEM forces follow log(F/E) = log g + p log(s/squeeze) + b (ν − ν0) exactly."""
    rng = np.random.default_rng(seed)
    n = 8
    E = rng.uniform(2e4, 5e5, 2 * n)
    s = squeeze_m * rng.uniform(0.85, 0.99, 2 * n)
    nu = rng.uniform(0.25, 0.35, 2 * n)
    g = np.repeat([g0, 1.5 * g0], n)
    F = E * g * (s / squeeze_m) ** p * np.exp(b * (nu - nu0))
    return pd.DataFrame({"object": "lemon", "grasp_id": np.repeat([0, 1], n), "sample": np.arange(2 * n), "E_pa": E, "static_force_n": F,
                         "force_n": F * 1.001, "squeeze_final_m": s, "nu": nu})


def test_grasp_force_per_pa_recovers_a_known_power_law_and_refuses_what_it_cannot_know():
    from ymlab.analysis import grasp_force_per_pa

    index = _power_law_index()
    g = grasp_force_per_pa(index, 0.003, 0.3)
    assert g.g_n_per_pa.to_numpy() == pytest.approx([2e-5, 3e-5], rel=1e-10)
    assert g.p.to_numpy() == pytest.approx([1.3, 1.3], rel=1e-8) and g.b.to_numpy() == pytest.approx([0.4, 0.4], rel=1e-8)
    assert (g.max_residual < 1e-10).all() and list(g.samples) == [8, 8]
    # read at another ν: g moves by exp(b Δν)
    assert grasp_force_per_pa(index, 0.003, 0.35).g_n_per_pa.to_numpy() == pytest.approx(np.array([2e-5, 3e-5]) * np.exp(0.4 * 0.05), rel=1e-10)
    with pytest.raises(ValueError, match="give the ν"):
        grasp_force_per_pa(index, 0.003)
    fixed = index.assign(nu=0.3, squeeze_final_m=0.0027)
    with pytest.raises(ValueError, match="is not known"):  # every sample at 2.7 mm: g at 3 mm cannot be read off
        grasp_force_per_pa(fixed, 0.003, 0.3)
    at = grasp_force_per_pa(fixed.assign(squeeze_final_m=0.003), 0.003)  # nothing varies, and it is the squeeze asked for: the mean
    assert np.isnan(at.p).all() and np.isnan(at.b).all()
    with pytest.raises(ValueError, match="ν = 0.3"):
        grasp_force_per_pa(fixed.assign(squeeze_final_m=0.003), 0.003, 0.25)
    with pytest.raises(ValueError, match="cannot fit"):
        grasp_force_per_pa(index.iloc[[0, 1, 8, 9]], 0.003, 0.3)  # two samples a grasp, three terms


def test_grasp_force_per_pa_borrows_its_objects_exponent_and_refuses_bad_rows():
    """A grasp whose samples all stop at nearly the same squeeze, far from the one asked for, cannot fit its own
    exponent: it takes its object's (the other grasps' median), which here is exact; with no grasp to borrow from,
    and for rows with a non-finite force or squeezes collinear with ν, ValueError."""
    from ymlab.analysis import grasp_force_per_pa

    index = _power_law_index()
    tight = index.copy()
    one = tight.grasp_id == 1
    s1 = 0.0027 * (1 + 1e-4 * np.arange(one.sum()))  # 10 % short, spread 0.07 %
    tight.loc[one, "static_force_n"] *= (s1 / tight.loc[one, "squeeze_final_m"].to_numpy()) ** 1.3
    tight.loc[one, "squeeze_final_m"] = s1
    g = grasp_force_per_pa(tight, 0.003, 0.3)
    assert list(g.p_from) == ["grasp", "object"] and g.p.to_numpy() == pytest.approx([1.3, 1.3], rel=1e-8)
    assert g.g_n_per_pa.to_numpy() == pytest.approx([2e-5, 3e-5], rel=1e-8)
    with pytest.raises(ValueError, match="no grasp of lemon gives an exponent"):
        grasp_force_per_pa(tight[one], 0.003, 0.3)
    with pytest.raises(ValueError, match="finite and > 0"):
        grasp_force_per_pa(index.assign(static_force_n=np.where(index["sample"] == 2, np.nan, index.static_force_n)), 0.003, 0.3)
    collinear = index.assign(nu=0.3 + 0.5 * np.log(index.squeeze_final_m / 0.003))  # ν a function of s: the terms are one
    with pytest.raises(ValueError, match="rank"):
        grasp_force_per_pa(collinear, 0.003, 0.3)


def test_reference_force_scale_and_rescaled_predictions():
    """c = g_ref / g per grasp, on rows in any order and of several objects; the predictions scaled by each sample's
    own factor (looked up by sample id, not by position), their old error columns dropped."""
    from ymlab.analysis import grasp_force_per_pa, reference_force_scale, rescaled_predictions, with_errors

    index = pd.concat([_power_law_index(), _power_law_index(g0=4e-5, seed=1).assign(object="orange", sample=lambda d: d["sample"] + 100)])
    index = index.sample(frac=1.0, random_state=0).reset_index(drop=True)  # grasps not contiguous
    ref = pd.Series([4e-5, 6e-5, 1e-5], index=pd.MultiIndex.from_tuples([("lemon", 0), ("orange", 1), ("orange", 0)], names=["object", "grasp_id"]))
    g = grasp_force_per_pa(index, 0.003, 0.3).g_n_per_pa
    c = reference_force_scale(index, ref, g)
    expect = {("lemon", 0): 2.0, ("lemon", 1): np.nan, ("orange", 0): 0.25, ("orange", 1): 1.0}
    want = np.array([expect[(o, g)] for o, g in zip(index.object, index.grasp_id)])
    assert np.isnan(c[np.isnan(want)]).all() and c[~np.isnan(want)] == pytest.approx(want[~np.isnan(want)], rel=1e-9)
    with pytest.raises(ValueError, match="> 0"):
        reference_force_scale(index, -ref, g)
    scale = pd.Series(c, index=index["sample"])
    p = with_errors(pd.DataFrame({"split": "test", "object": ["orange", "lemon"], "grasp_id": 0, "sample": [103, 1], "E_true_pa": [1e5, 2e5],
                                  "E_pred_pa": [1.1e5, 1.9e5]}))
    out = rescaled_predictions(p, scale)
    assert out.E_pred_pa.to_numpy() == pytest.approx([1.1e5 * 0.25, 1.9e5 * 2.0], rel=1e-10)
    assert "error_pct" not in out and with_errors(out).error_pct.to_numpy() == pytest.approx([72.5, 90.0], rel=1e-10)
    with pytest.raises(ValueError, match="needs a finite factor"):
        rescaled_predictions(p.assign(sample=[103, 9]), scale)  # sample 9 is lemon grasp 1's, which has no reference


def test_grasp_force_per_pa_agrees_with_the_fem_at_the_squeeze(tiny_dataset, tiny_nu_dataset):
    """g read off a grasp's samples (at the squeezes they reached, a few per cent short of 3 mm; and at their own ν)
    against the FEM solved at exactly 3 mm and ν = 0.3."""
    from ymlab.analysis import fem_force_per_pa, grasp_force_per_pa
    from ymlab.dataset import load_index

    for case, folder in (("fixed ν", tiny_dataset), ("ν drawn", tiny_nu_dataset)):
        index = load_index(folder)
        read = grasp_force_per_pa(index, 0.003, 0.3)
        fem = pd.Series(fem_force_per_pa(folder, index, 0.3, squeeze_m=np.full(len(index), 0.003)),
                        index=pd.MultiIndex.from_arrays([index.object, index.grasp_id])).groupby(level=[0, 1]).first()
        assert (index.squeeze_final_m < 0.00299).any()  # the samples fall short of 3 mm, so the exponent matters
        assert read.g_n_per_pa.to_numpy() == pytest.approx(fem.reindex(read.index).to_numpy(), rel=RTOL_READ_G[case])


def test_markdown_keeps_small_values_and_the_miss_aware_summary_counts_misses_as_infinite():
    from ymlab.analysis import miss_aware_summary

    md = to_markdown(pd.DataFrame({"g_n_per_pa": [1.8117e-5, 0.0, 2.5], "name": ["a", "b", "c"]}))
    assert "| 1.812e-05 | a |" in md and "| 0.000 | b |" in md and "| 2.500 | c |" in md  # a force per pascal is not printed as 0.000
    md = to_markdown(pd.DataFrame({"within 2%": [13.0, np.nan, 6.0], "share": [1.0, np.nan, 0.5]}))  # counts with a gap
    assert "| 13 | 1.000 |" in md and "| nan | nan |" in md and "| 6 | 0.500 |" in md
    s = miss_aware_summary([1.0, -2.0, 3.0, np.nan], target_pct=2.5)
    assert s["grasps"] == 4 and s["no reference"] == 1 and s["95 % (%)"] == np.inf and s["largest (%)"] == np.inf
    assert s["median abs error (%)"] == 2.5 and s["within 2.5 %"] == 2
    e = np.arange(1.0, 21.0)  # 20 grasps or fewer: 95 % 'higher' is the largest |error|
    assert miss_aware_summary(-e, 5.0)["95 % (%)"] == 20.0 and miss_aware_summary(e[:-1], 5.0)["95 % (%)"] == 19.0
    with pytest.raises(ValueError, match="at least one"):
        miss_aware_summary([], 5.0)


def test_the_miss_aware_interval_covers_the_quantile_and_a_table_summarises_every_group():
    from ymlab.analysis import miss_aware_interval, miss_aware_summary, miss_aware_table

    rng = np.random.default_rng(3)
    true_q = 1.959964  # the 95 % quantile of |N(0, 1)|
    small = [miss_aware_interval(rng.normal(size=80), seed=k, n_boot=500) for k in range(40)]
    covered = np.mean([lo <= true_q <= hi for lo, hi in small])
    assert covered >= 0.6  # a percentile bootstrap of an upper quantile undercovers, but not wildly at n = 80
    wide = np.median([hi - lo for lo, hi in small])
    big = miss_aware_interval(rng.normal(size=3000), n_boot=500)
    assert big[0] <= true_q <= big[1] and big[1] - big[0] < wide / 3  # narrower with more grasps (~1/sqrt(n))
    e = np.r_[np.arange(1.0, 17.0), [np.nan] * 4]  # 4 misses in 20: the 95 % level of 20 is the largest, a miss unless none is drawn (1.2 %)
    assert miss_aware_interval(e, n_boot=500) == (np.inf, np.inf)
    one_miss = np.r_[np.arange(1.0, 100.0), np.nan]  # 1 miss in 100: the 95 % level is the 5th largest, a miss only with 5 drawn
    lo, hi = miss_aware_interval(one_miss, n_boot=500)
    assert 90.0 <= lo <= 96.0 <= hi < np.inf
    assert miss_aware_interval(np.full(30, 2.5)) == (2.5, 2.5)
    with pytest.raises(ValueError, match="confidence"):
        miss_aware_interval([1.0], confidence=100)
    with pytest.raises(ValueError, match="level"):
        miss_aware_interval([1.0], level=0)
    table = pd.DataFrame({"object": pd.Categorical(["a", "a", "b"], categories=["a", "b", "c"]), "x": [1.0, -3.0, np.nan], "y": [0.5, 0.5, 2.0]})
    t = miss_aware_table(table, {"X": "x", "Y": "y"}, 2.0).set_index(["object", "estimator"])
    assert list(t.index) == [("a", "X"), ("a", "Y"), ("b", "X"), ("b", "Y"), ("all", "X"), ("all", "Y")]
    assert t.loc[("all", "X")].to_dict() == miss_aware_summary(table.x, 2.0) and t.loc[("a", "X"), "95 % (%)"] == 3.0
    assert t.loc[("b", "X"), "no reference"] == 1 and t.loc[("all", "Y"), "within 2 %"] == 3
