"""The thesis's chapter 5 analysis of a predictions table (split, object, grasp id, sample, E true, E predicted).

Error percentage = |E_pred − E_true| / E_true × 100. Table 5.1: the error percentage below which 68 %, 95 % and
99.7 % of samples fall; Tables 5.2–5.3: standard deviation and mean of the absolute error (Pa) and of the error
percentage on E ranges; the hypothesis of §1.6: the 95 % upper error bound lies below 5 %.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

LEVELS = (68.0, 95.0, 99.7)
E_BINS_PA = ((2e4, 5e4), (5e4, 2e5), (2e5, 5e5))

#: The thesis's numbers (Tables 5.1–5.3), for side-by-side tables.
THESIS_TABLE_5_1 = {"train": (1.056, 2.993, 6.954), "validation": (1.035, 3.017, 8.591)}
#: the thesis's headline: 95 % of validation errors below this (%)
THESIS_P95_PCT = THESIS_TABLE_5_1["validation"][1]
THESIS_TABLE_5_2 = {  # standard deviation of the error: Pa (%), per E range and overall
    "train": {"2e4-5e4": (735, 2.399), "5e4-2e5": (1327, 1.127), "2e5-5e5": (2026, 0.638), "overall": (1845, 1.123)},
    "validation": {"2e4-5e4": (647, 1.851), "5e4-2e5": (1211, 1.095), "2e5-5e5": (2073, 0.602), "overall": (1856, 1.011)},
}
THESIS_TABLE_5_3 = {  # mean of the error: Pa (%)
    "train": {"2e4-5e4": (895, 2.683), "5e4-2e5": (1512, 1.282), "2e5-5e5": (2380, 0.704), "overall": (2024, 1.006)},
    "validation": {"2e4-5e4": (839, 2.474), "5e4-2e5": (1474, 1.231), "2e5-5e5": (2456, 0.708), "overall": (2038, 0.987)},
}


def with_errors(predictions: pd.DataFrame) -> pd.DataFrame:
    """The predictions with ``abs_error_pa`` and ``error_pct`` columns; checks the table's layout."""
    need = {"split", "object", "E_true_pa", "E_pred_pa"}
    missing = need - set(predictions.columns)
    if missing:
        raise ValueError(f"predictions table lacks columns {sorted(missing)}")
    p = predictions.copy()
    if not (np.isfinite(p.E_true_pa) & (p.E_true_pa > 0)).all():
        raise ValueError("E_true_pa must be positive and finite")
    p["abs_error_pa"] = (p.E_pred_pa - p.E_true_pa).abs()
    p["error_pct"] = p.abs_error_pa / p.E_true_pa * 100
    return p


def error_quantiles(p: pd.DataFrame, levels=LEVELS, by=("split",)) -> pd.DataFrame:
    """Table 5.1: the error percentage below which each level (%) of the samples fall, per group."""
    rows = {}
    for key, g in p.groupby(list(by)):
        rows[key if len(by) > 1 else key[0]] = {f"{lv:g} %": float(np.percentile(g.error_pct, lv)) for lv in levels}
    return pd.DataFrame(rows).T


def quantiles(values, levels=LEVELS) -> dict:
    """{"68 %": q68, "95 %": q95, "99.7 %": q99.7} of a sample of errors (the levels of Table 5.1)."""
    v = np.asarray(values, float)
    if v.size == 0 or not np.isfinite(v).all():
        raise ValueError("need finite errors to take quantiles of")
    return {f"{lv:g} %": float(np.percentile(v, lv)) for lv in levels}


WITHIN_FACTORS = (1.1, 2.0, 10.0)


def within_factor(E_true_pa, E_pred_pa, factors=WITHIN_FACTORS) -> dict:
    """Share of estimates within a factor f of the truth, max(E_pred / E_true, E_true / E_pred) <= f, for each f
    (the measure of Burgess et al. 2024); a non-positive estimate is within no factor."""
    t, p = np.asarray(E_true_pa, float), np.asarray(E_pred_pa, float)
    ratio = np.where(p > 0, np.maximum(p / t, t / np.where(p > 0, p, 1.0)), np.inf)
    return {f"within x{f:g}": float(np.mean(ratio <= f)) for f in factors}


def accuracy_summary(predictions: pd.DataFrame) -> dict:
    """One row of numbers for a predictions table: samples, grasps, the Table 5.1 quantiles of the error (%)
    and the within-factor shares (:func:`within_factor`)."""
    p = with_errors(predictions)
    grasps = len(p.groupby(["object", "grasp_id"])) if "grasp_id" in p else None
    return {"samples": int(len(p)), "grasps": grasps, **{f"{k} (%)": v for k, v in quantiles(p.error_pct).items()},
            **within_factor(p.E_true_pa, p.E_pred_pa)}


#: the groupings of :func:`accuracy_by`
GROUPINGS = ("object", "kind", "grasp")


def object_kind(name: str) -> str:
    """The kind of an object: a family member's ``"<kind>-<seed>"`` prefix, else the object's own name."""
    head, sep, tail = str(name).rpartition("-")
    return head if sep and tail.isdigit() else str(name)


def accuracy_by(predictions: pd.DataFrame, by: str) -> dict:
    """:func:`accuracy_summary` and the median signed error (:func:`signed_error_summary`) per group of rows: per
    ``"object"``, per ``"kind"`` (:func:`object_kind`) or per ``"grasp"`` (``"<object>/<grasp_id>"``), in sorted order.
    The signed median shows a bias (an object read too soft or too stiff) that the absolute quantiles hide."""
    if by not in GROUPINGS:
        raise ValueError(f"by must be one of {GROUPINGS}, got {by!r}")
    p = with_errors(predictions)
    keys = {"object": p.object.astype(str), "kind": p.object.map(object_kind),
            "grasp": p.object.astype(str) + "/" + p.grasp_id.astype(int).astype(str) if "grasp_id" in p else None}[by]
    if keys is None:
        raise ValueError("grouping by grasp needs a grasp_id column")
    return {str(k): {**accuracy_summary(rows), "median signed (%)": signed_error_summary(rows)["median signed (%)"]}
            for k, rows in p.groupby(keys.to_numpy(), sort=True)}


def signed_error_summary(predictions: pd.DataFrame) -> dict:
    """The bias of a predictions table: the median of the signed error (E_pred − E_true)/E_true (%) and its 2.5 and
    97.5 % quantiles. Against a reference the model did not make, this says how far off E is in absolute terms,
    which the absolute-error quantiles of :func:`accuracy_summary` do not (a 20 % bias and a 20 % scatter read alike)."""
    p = with_errors(predictions)
    signed = ((p.E_pred_pa - p.E_true_pa) / p.E_true_pa * 100).to_numpy()
    lo, med, hi = np.percentile(signed, [2.5, 50.0, 97.5])
    return {"median signed (%)": float(med), "signed 2.5 % (%)": float(lo), "signed 97.5 % (%)": float(hi)}


def calibrate_by_object(train: pd.DataFrame, test: pd.DataFrame) -> pd.DataFrame:
    """``test``'s estimates divided, per object, by the median of E_pred/E_true over ``train``'s rows of that
    object: a per-object bias removed with factors fitted on training rows only (e.g. a model made on one mesh,
    calibrated against a finer reference on the training grasps). ValueError for an object ``train`` lacks."""
    ratio = (with_errors(train).E_pred_pa / train.E_true_pa).groupby(train.object).median()
    missing = sorted(set(test.object) - set(ratio.index))
    if missing:
        raise ValueError(f"no training rows to calibrate objects {missing}")
    out = test.copy()
    out["E_pred_pa"] = test.E_pred_pa / test.object.map(ratio).to_numpy()
    return out


ENSEMBLE_KEYS = ("split", "object", "grasp_id", "sample", "E_true_pa")


def _ensemble_log_estimates(members):
    """(members as a list, the key columns they share, their log E_pred stacked (members × rows)); ValueError for
    fewer than two members, members of other rows (:data:`ENSEMBLE_KEYS`) or a non-positive estimate."""
    members = list(members)
    if len(members) < 2:
        raise ValueError(f"an ensemble needs at least two members' predictions, got {len(members)}")
    first = members[0].reset_index(drop=True)
    keys = [k for k in ENSEMBLE_KEYS if k in first]
    for k, m in enumerate(members[1:], 1):
        if set(keys) - set(m.columns) or len(m) != len(first) or not (m[keys].reset_index(drop=True) == first[keys]).all().all():
            raise ValueError(f"ensemble member {k} holds other rows than member 0 (compare {keys}): members must be evaluated on the same rows")
    logE = np.log(np.stack([m.E_pred_pa.to_numpy(float) for m in members]))
    if not np.isfinite(logE).all():
        raise ValueError("an ensemble member has a non-positive or non-finite E_pred_pa")
    return members, keys, logE


def ensemble_predictions(members) -> pd.DataFrame:
    """One predictions table from several models' tables of the same rows (an ensemble, e.g. training seeds on one
    split): E_pred the geometric mean of the members' (as :func:`ymlab.estimate.estimate` combines an ensemble),
    ν_pred their mean where they predict it (all or none of them), ``E_spread_rel`` the standard deviation of
    their log E. The members must hold the same rows in the same order (:data:`ENSEMBLE_KEYS`); ValueError
    otherwise."""
    members, keys, logE = _ensemble_log_estimates(members)
    if len({"nu_pred" in m for m in members}) > 1:
        raise ValueError("an ensemble's members must all predict ν, or none of them")
    first = members[0].reset_index(drop=True)
    out = first[keys + [c for c in ("nu_true",) if c in first]].copy()
    out["E_pred_pa"] = np.exp(logE.mean(0))
    out["E_spread_rel"] = logE.std(0, ddof=1)
    if "nu_pred" in first:
        out["nu_pred"] = np.mean([m.nu_pred.to_numpy(float) for m in members], axis=0)
    return out


def member_error_correlation(members) -> float:
    """The mean over pairs of members of the Pearson correlation of their log errors log(E_pred / E_true) on the same
    rows: 1 when the members err alike (an ensemble cannot help), 0 when their errors are independent (an ensemble
    of n divides the error variance by n). ValueError for fewer than two members or other rows
    (:func:`ensemble_predictions`'s checks)."""
    members, _, logE = _ensemble_log_estimates(members)
    c = np.corrcoef(logE - np.log(members[0].E_true_pa.to_numpy(float)))  # the same rows, so the same truth
    return float(c[~np.eye(len(members), dtype=bool)].mean())


def seed_summary(runs: pd.DataFrame, by, columns=("95 % (%)",), spread=("95 % (%)", "validation 95 % (%)")) -> pd.DataFrame:
    """How a result of several seeds is reported: per group of ``by`` the number of seeds (rows), the mean of each
    of ``columns`` (``"<column> mean"``) and, for those of them also in ``spread``, the smallest and largest
    (``"<column> min"``, ``"<column> max"``)."""
    by = [by] if isinstance(by, str) else list(by)
    columns = [columns] if isinstance(columns, str) else list(columns)
    aggs = {"seeds": (columns[0], "size")}
    for c in columns:
        aggs[f"{c} mean"] = (c, "mean")
        if c in spread:
            aggs[f"{c} min"], aggs[f"{c} max"] = (c, "min"), (c, "max")
    return runs.groupby(by, sort=False).agg(**aggs).reset_index()


def by_kind_quantiles(tested: dict, sets, level: float = 95.0) -> pd.DataFrame:
    """The error quantile at ``level`` % per kind of shape or per object: for every (candidate, test set, seed) →
    predictions entry of ``tested`` (as :func:`ymlab.training.candidate_runs` returns it) whose test set is in
    ``sets``, one row per group of the object name before its first "-" (a family member "egg-0012" counts as
    "egg", a thesis object as itself), in order of appearance."""
    rows = []
    for (name, set_name, seed), p in tested.items():
        if set_name not in sets:
            continue
        for g, x in p.groupby(p.object.str.split("-").str[0], sort=False):
            rows.append({"candidate": name, "test set": set_name, "seed": seed, "kind or object": g, f"{level:g} % (%)": float(np.percentile(x.error_pct, level))})
    if not rows:
        raise ValueError(f"no predictions for the test sets {list(sets)}")
    return pd.DataFrame(rows)


def cross_validated_summary(options: dict, level: float = 95.0, bound_pct: float | None = None, n_boot: int = 2000, seed: int = 0) -> pd.DataFrame:
    """One row per option of a cross-validation (:func:`ymlab.dataset.split_folds`): ``options`` maps an option's
    name to its folds, each a {"validation": predictions, "test": predictions} dict. Every sample is tested in one
    fold and validated in one, so the quantiles pool the folds:

    - ``validation {level} % (%)``: over all folds' validation samples (what a choice among options may use);
    - :func:`accuracy_summary` of all folds' test samples, and ``test {level} % {object} (%)`` per object;
    - ``fold {level} % mean / min / max (%)``: the per-fold test quantiles' spread;
    - with ``bound_pct``, :func:`hypothesis_test`'s one-sided 95 % upper confidence limit of the pooled test
      quantile, resampling grasps, and whether it lies below ``bound_pct``.

    A choice among options by the pooled validation column is **not** a choice blind to test: the grasps validated
    in fold k are tested in fold k + 1, by a model that shares two thirds of its training folds. Use
    :func:`choose_per_fold` for a choice whose pooled test numbers no choice saw.

    ValueError for folds that test a sample twice, a fold whose validation and test share a sample, pooled
    validation samples other than the pooled test ones (folds missing or not a partition), or options tested on
    different samples."""
    rows, tested = [], None
    for name, folds in options.items():
        folds = list(folds)
        if not folds:
            raise ValueError(f"{name}: no folds")
        pooled = {k: with_errors(pd.concat([f[k] for f in folds], ignore_index=True)) for k in ("validation", "test")}
        keys = ["object", "grasp_id", "sample"] if "sample" in pooled["test"] else ["object", "grasp_id"]
        key_set = lambda p: set(map(tuple, p[keys].astype(str).to_numpy()))  # noqa: E731
        if pooled["test"].duplicated(keys).any():
            raise ValueError(f"{name}: a sample is tested in two folds; folds must partition the samples")
        if any(key_set(f["validation"]) & key_set(f["test"]) for f in folds):
            raise ValueError(f"{name}: a fold validates and tests the same sample")
        if pooled["validation"].duplicated(keys).any() or key_set(pooled["validation"]) != key_set(pooled["test"]):
            raise ValueError(f"{name}: the folds' validation samples are not their test samples once each; pass every fold of one partition")
        here = sorted(key_set(pooled["test"]))
        if tested is not None and here != tested:
            raise ValueError(f"{name}: tested on other samples than the options before it")
        tested = here
        per_fold = [float(np.percentile(with_errors(f["test"]).error_pct, level)) for f in folds]
        row = {"option": name, "folds": len(folds), f"validation {level:g} % (%)": float(np.percentile(pooled["validation"].error_pct, level)),
               **accuracy_summary(pooled["test"]), **signed_error_summary(pooled["test"]),
               f"fold {level:g} % mean (%)": float(np.mean(per_fold)), f"fold {level:g} % min (%)": min(per_fold),
               f"fold {level:g} % max (%)": max(per_fold),
               **{f"test {level:g} % {o} (%)": float(np.percentile(x.error_pct, level)) for o, x in pooled["test"].groupby("object", sort=False)}}
        if bound_pct is not None:
            h = hypothesis_test(pooled["test"].assign(split="test"), "test", bound_pct, level, n_boot, seed)
            row.update({f"upper confidence limit {level:g} % (%)": h["upper_confidence_limit_pct"], f"below {bound_pct:g} %": h["holds"]})
        rows.append(row)
    return pd.DataFrame(rows)


def choose_per_fold(options: dict, level: float = 95.0) -> tuple[list[dict], list[str]]:
    """A choice among options made inside each fold of a cross-validation: fold k takes the option with the lowest
    ``level`` % error on fold k's own validation samples, and keeps that option's predictions. Returns (the chosen
    predictions per fold, as :func:`cross_validated_summary` takes them; the option chosen in each fold). Pooled over
    the folds, the chosen predictions' test errors are on samples that no choice saw: fold k's test samples entered
    neither its training, nor its epoch, nor its choice. ValueError for options with different numbers of folds."""
    names = list(options)
    counts = {len(list(options[o])) for o in names}
    if not names or len(counts) != 1 or 0 in counts:
        raise ValueError(f"every option needs the same number of folds (at least one), got {sorted(counts)}")
    chosen, winners = [], []
    for k in range(counts.pop()):
        best = min(names, key=lambda o: float(np.percentile(with_errors(options[o][k]["validation"]).error_pct, level)))
        chosen.append(options[best][k])
        winners.append(best)
    return chosen, winners


def power_law_fit(n, error_pct, target_pct: float | None = None) -> dict:
    """Least-squares fit of a data-scaling curve in log-log: error ≈ a · n^(−α) (n training grasps, shapes or
    samples; error in %). Returns ``a``, ``alpha``, the residual scatter in log10 and, with ``target_pct``,
    ``n_at_target`` = (a / target)^(1/α), the n the fit predicts for that error (inf when α ≤ 0: no gain)."""
    n, e = np.asarray(n, float), np.asarray(error_pct, float)
    if len(n) < 2 or len(np.unique(n)) < 2 or (n <= 0).any() or (e <= 0).any() or not (np.isfinite(n).all() and np.isfinite(e).all()):
        raise ValueError("a power-law fit needs positive, finite errors at two or more different positive n")
    slope, intercept = np.polyfit(np.log(n), np.log(e), 1)
    resid = np.log10(e) - (intercept + slope * np.log(n)) / np.log(10)
    out = {"a": float(np.exp(intercept)), "alpha": float(-slope), "log10_scatter": float(np.sqrt(np.mean(resid ** 2)))}
    if target_pct is not None:
        out["target_pct"] = float(target_pct)
        out["n_at_target"] = float((out["a"] / target_pct) ** (1 / out["alpha"])) if out["alpha"] > 0 else float("inf")
    return out


def quantile_table(named: dict, thesis: dict | None = None) -> pd.DataFrame:
    """Table 5.1-style rows, one per experiment: ``named`` maps a label to a predictions table (its
    ``error_pct`` taken, see :func:`with_errors`); ``thesis`` maps labels to the thesis's (q68, q95, q99.7)."""
    rows = []
    for label, p in named.items():
        row = {"experiment": label, "samples": len(p), **{f"{k} (%)": v for k, v in quantiles(p.error_pct).items()}}
        for lv, t in zip(LEVELS, (thesis or {}).get(label, (np.nan,) * len(LEVELS))):
            row[f"thesis {lv:g} % (%)"] = t
        rows.append(row)
    return pd.DataFrame(rows)


def table_5_1(p: pd.DataFrame) -> pd.DataFrame:
    """Table 5.1 with the thesis's values beside ymlab's."""
    ours = error_quantiles(p)
    rows = []
    for split in ("train", "validation"):
        if split not in ours.index:
            continue
        for lv, thesis in zip(LEVELS, THESIS_TABLE_5_1[split]):
            rows.append({"split": split, "level": f"{lv:g} %", "ymlab (%)": ours.loc[split, f"{lv:g} %"], "thesis (%)": thesis})
    return pd.DataFrame(rows)


def _bin_label(lo, hi):
    return f"{lo:.0e}-{hi:.0e}".replace("+0", "").replace("e0", "e")


def range_statistics(p: pd.DataFrame, stat: str = "mean", bins=E_BINS_PA, by=("split",)) -> pd.DataFrame:
    """Tables 5.2 (``stat='std'``) and 5.3 (``'mean'``): absolute error (Pa) and error (%) per E range and overall,
    per group of ``by`` (the split; add ``"object"`` for the errors by shape)."""
    rows = []
    for key, g in p.groupby(list(by)):
        key = key if isinstance(key, tuple) else (key,)
        groups = [(_bin_label(lo, hi), g[(g.E_true_pa >= lo) & (g.E_true_pa < hi)]) for lo, hi in bins] + [("overall", g)]
        for label, sub in groups:
            f = getattr(sub[["abs_error_pa", "error_pct"]], stat)()
            rows.append({**dict(zip(by, key)), "E range (Pa)": label, "error (Pa)": float(f.abs_error_pa), "error (%)": float(f.error_pct), "samples": len(sub)})
    return pd.DataFrame(rows)


def range_statistics_with_thesis(p: pd.DataFrame, stat: str) -> pd.DataFrame:
    thesis = THESIS_TABLE_5_2 if stat == "std" else THESIS_TABLE_5_3
    t = range_statistics(p, stat)
    t["thesis (Pa)"] = [thesis.get(s, {}).get(r, (np.nan, np.nan))[0] for s, r in zip(t.split, t["E range (Pa)"])]
    t["thesis (%)"] = [thesis.get(s, {}).get(r, (np.nan, np.nan))[1] for s, r in zip(t.split, t["E range (Pa)"])]
    return t


def hypothesis_test(p: pd.DataFrame, split: str = "validation", bound_pct: float = 5.0, level: float = 95.0, n_boot: int = 2000, seed: int = 0,
                    cluster=("object", "grasp_id")) -> dict:
    """§1.6: is the 95 % upper error bound below 5 %? The quantile, with a one-sided 95 % bootstrap upper
    confidence limit; the hypothesis holds when that limit is below ``bound_pct``.

    The bootstrap resamples whole clusters (by default grasps: errors of one grasp are correlated, Fig. 5.3's
    streaks), so the limit is not made narrow by counting one grasp's samples as independent;
    ``cluster=None`` resamples samples (the thesis's reading). On synthetic errors with a per-grasp offset
    (40 grasps × 25 samples, tests/test_analysis.py) the limit over grasps covers the true 95 % quantile in
    78 % of experiments, the one over samples in 55 %: both fall short of a nominal 95 %, the first by less."""
    sub = p.loc[p.split == split]
    e = sub["error_pct"].to_numpy()
    if len(e) == 0:
        raise ValueError(f"no {split} samples")
    rng = np.random.default_rng(seed)
    if cluster is None:
        boots = np.percentile(rng.choice(e, size=(n_boot, len(e)), replace=True), level, axis=1)
        n_clusters = len(e)
    else:
        groups = [g.to_numpy() for _, g in sub.groupby(list(cluster))["error_pct"]]
        n_clusters = len(groups)
        boots = np.array([np.percentile(np.concatenate([groups[i] for i in rng.integers(0, n_clusters, n_clusters)]), level)
                          for _ in range(n_boot)])
    q = float(np.percentile(e, level))
    upper = float(np.percentile(boots, 95))
    return {"split": split, "quantile_pct": q, "upper_confidence_limit_pct": upper, "bound_pct": bound_pct, "holds": bool(upper < bound_pct),
            "samples": int(len(e)), "clusters": int(n_clusters), "resampled": "samples" if cluster is None else "+".join(cluster)}


def _misses_as_infinite(error_pct) -> np.ndarray:
    """|error| (%) per grasp, a missing value (NaN: no reference could be made) as infinite."""
    e = np.abs(np.asarray(error_pct, float))
    return np.where(np.isnan(e), np.inf, e)


def miss_aware_summary(error_pct, target_pct: float, level: float = 95.0) -> dict:
    """Per-grasp errors (%) where a grasp without a value (NaN: no reference could be made) counts as a miss, its
    error infinite: grasps, misses ("no reference"), the median, the ``level`` % quantile (``method="higher"``: the
    smallest error that ``level`` % of the grasps do not exceed), the largest |error| and how many are within
    ``target_pct``."""
    e = _misses_as_infinite(error_pct)
    if len(e) == 0:
        raise ValueError("a summary needs at least one grasp")
    return {"grasps": len(e), "no reference": int(np.isinf(e).sum()), "median abs error (%)": float(np.median(e)),
            f"{level:g} % (%)": float(np.percentile(e, level, method="higher")), "largest (%)": float(e.max()),
            f"within {target_pct:g} %": int((e <= target_pct).sum())}


def miss_aware_interval(error_pct, level: float = 95.0, confidence: float = 90.0, n_boot: int = 2000, seed: int = 0) -> tuple[float, float]:
    """A bootstrap interval over grasps of :func:`miss_aware_summary`'s ``level`` % quantile (misses infinite,
    ``method="higher"``): the grasps resampled ``n_boot`` times, the central ``confidence`` % of the resampled
    quantiles. What the quantile of this many grasps could have been on another draw of them (an upper end of inf:
    misses are frequent enough to decide it)."""
    e = _misses_as_infinite(error_pct)
    if len(e) == 0:
        raise ValueError("an interval needs at least one grasp")
    if not 0 < confidence < 100 or not 0 < level < 100:
        raise ValueError(f"level and confidence must lie in (0, 100) %, got {level} and {confidence}")
    rng = np.random.default_rng(seed)
    boots = np.percentile(e[rng.integers(0, len(e), (n_boot, len(e)))], level, axis=1, method="higher")
    tail = (100 - confidence) / 2
    return float(np.percentile(boots, tail, method="lower")), float(np.percentile(boots, 100 - tail, method="higher"))


def miss_aware_table(table: pd.DataFrame, columns: dict, target_pct: float, by: str = "object", level: float = 95.0) -> pd.DataFrame:
    """:func:`miss_aware_summary` of each estimator's per-grasp error column (``columns``: {estimator: column}) in
    every group of ``by`` and over all rows (group "all"): one row per (group, estimator)."""
    rows = [{by: group, "estimator": estimator, **miss_aware_summary(r[column], target_pct, level)}
            for group, r in [*table.groupby(by, observed=True), ("all", table)] for estimator, column in columns.items()]
    return pd.DataFrame(rows)


def to_markdown(df: pd.DataFrame, floatfmt: str = ".3f") -> str:
    """A pipe table (no extra dependency). A float that ``floatfmt`` would print as zero (a force per pascal, 1e-5
    N/Pa) is printed with four significant digits instead. A column of counts with gaps (pandas makes it float,
    whole numbers and NaN) is printed as whole numbers."""
    cols = list(df.columns)
    def is_count(col):
        x = col.dropna()
        return col.dtype.kind == "f" and 0 < len(x) < len(col) and bool((x == np.round(x)).all())

    counts = [is_count(df[c]) for c in cols]

    def fmt(v, count):
        if not isinstance(v, (float, np.floating)):
            return str(v)
        if count and np.isfinite(v):
            return str(int(v))
        text = f"{v:{floatfmt}}"
        return f"{v:.4g}" if np.isfinite(v) and v != 0 and float(text) == 0 else text
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join(" --- " for _ in cols) + "|"]
    lines += ["| " + " | ".join(fmt(v, n) for v, n in zip(row, counts)) + " |" for row in df.itertuples(index=False)]
    return "\n".join(lines)


def model_based_predictions(index: pd.DataFrame, force_n=None, g_per_pa=None) -> pd.DataFrame:
    """The model-based estimate (Frank et al. 2014, thesis §2.3) for every sample of a dataset index.

    With the object's mesh and the grasp known, one FEM solve at E = 1 Pa gives the force per pascal g(δ) at
    the measured squeeze, and E = F / g(δ) with F the same noisy, filtered force the network sees
    (``static_force_n / E_pa`` is that g at the sample's final squeeze, at the sample's true ν). Returns a
    predictions table. ``force_n`` replaces the recorded forces (e.g. with more sensor noise); ``g_per_pa``
    replaces g, e.g. by the FEM's at an assumed ν where the true one is unknown
    (:func:`fem_force_per_pa`).
    """
    F = index.force_n.to_numpy() if force_n is None else np.asarray(force_n, float)
    g = (index.static_force_n / index.E_pa).to_numpy() if g_per_pa is None else np.asarray(g_per_pa, float)
    if F.shape != (len(index),) or g.shape != (len(index),):
        raise ValueError("force_n and g_per_pa need one value per row of the index")
    return pd.DataFrame({"split": "all", "object": index.object, "grasp_id": index.grasp_id, "sample": index["sample"],
                         "E_true_pa": index.E_pa, "E_pred_pa": F / g, "nu_true": index["nu"] if "nu" in index else np.nan})


def mean_g_predictions(index: pd.DataFrame, train_rows, rows, split_name: str = "validation", train_index: pd.DataFrame | None = None) -> pd.DataFrame:
    """A baseline that knows the object but nothing of the grasp: E = F / ḡ, with ḡ the mean measured force per
    pascal (F / E) of the training samples of the same object, or of all training samples for an object never
    trained on. What a learned estimator must beat to have learned anything about the contact. The rows are
    labelled ``split_name`` (the part ``rows`` come from). ``train_rows`` index ``train_index`` where given (a
    model trained on one dataset, e.g. a shape family, tested on another), else ``index``."""
    source = index if train_index is None else train_index
    g = (source.force_n / source.E_pa).to_numpy()
    train_rows, rows = np.asarray(train_rows, int), np.asarray(rows, int)
    per_object = pd.Series(g[train_rows]).groupby(source.object.to_numpy()[train_rows]).mean()
    g_bar = index.object.iloc[rows].map(per_object).fillna(float(g[train_rows].mean())).to_numpy()
    return _g_predictions(index, rows, g_bar, np.log((index.force_n / index.E_pa).to_numpy()[rows]), split_name)


def principal_curvatures(points_m, normals, p_m, n, radius_m: float = 0.008, max_angle_deg: float = 60.0) -> tuple[float, float]:
    """(κ₁ ≥ κ₂) in 1/m, convex > 0, of a surface at point ``p_m`` with outward normal ``n``: the quadric
    h = A u² + B uv + C v² + D u + E v + F (h along n, u and v across it) fitted by least squares to the
    surface ``points_m`` within ``radius_m`` whose ``normals`` lie within ``max_angle_deg`` of n (so a box's
    other faces are left out); κ are the eigenvalues of −[[2A, B], [B, 2C]]. (NaN, NaN) with fewer than 6 points."""
    n = np.asarray(n, float) / np.linalg.norm(n)
    t1 = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(n, t1)
    d = np.asarray(points_m, float) - np.asarray(p_m, float)
    near = (np.einsum("ij,ij->i", d, d) <= radius_m ** 2) & (np.asarray(normals, float) @ n >= np.cos(np.radians(max_angle_deg)))
    if near.sum() < 6:
        return float("nan"), float("nan")
    u, v, h = d[near] @ t1, d[near] @ t2, d[near] @ n
    (A, B, C, *_), *_ = np.linalg.lstsq(np.stack([u * u, u * v, v * v, u, v, np.ones_like(u)], axis=1), h, rcond=None)
    k = np.linalg.eigvalsh(-np.array([[2 * A, B], [B, 2 * C]]))
    return float(k[1]), float(k[0])


#: The flattest curvature the geometry baseline uses (1/m): a flat face counts as a radius of 0.5 m.
FLAT_CURVATURE_PER_M = 2.0


def contact_geometry(folder: str | Path, index: pd.DataFrame, radius_m: float = 0.008, n_points: int = 40000, seed: int = 0) -> pd.DataFrame:
    """Per row of a dataset's index, the local geometry of its grasp's two contacts, from the FEM mesh's surface:
    the width (m; the initial tip distance less the approach gaps), the principal curvatures (1/m) at each
    contact (:func:`principal_curvatures` on ``n_points`` points sampled on the surface, seeded), each contact's
    Gaussian radius R = (κ₁κ₂)^(−1/2) with κ at least :data:`FLAT_CURVATURE_PER_M`, and Hertz's force per
    pascal of the two contacts in series at the sample's squeeze s (the pads flat and rigid;
    :func:`ymlab.references.hertz_two_contact_force_n`). Geometry only: no FEM solve, no image."""
    import trimesh

    from .references import hertz_two_contact_force_n
    from .store import DatasetFolder

    data = DatasetFolder(folder)
    gap = data.config().squeeze.approach_gap_m
    per_grasp = {}
    for name in sorted(set(index.object.astype(str))):
        surface = data.mesh(name).surface()
        points, faces = trimesh.sample.sample_surface(surface, n_points, seed=seed)
        normals = surface.face_normals[faces]
        grasps = data.grasps(name)
        for gid in sorted(set(index.grasp_id[index.object == name])):
            kappa = [principal_curvatures(points, normals, grasps.p1_m[gid], grasps.normal1[gid], radius_m),
                     principal_curvatures(points, normals, grasps.p2_m[gid], grasps.normal2[gid], radius_m)]
            per_grasp[(name, gid)] = [v for k in kappa for v in k]
            if not np.isfinite(per_grasp[(name, gid)]).all():
                raise ValueError(f"{name} grasp {gid}: fewer than 6 surface points within {radius_m} m of a contact; "
                                 "raise n_points or radius_m")
    k = np.array([per_grasp[(o, g)] for o, g in zip(index.object.astype(str), index.grasp_id)])
    kc = np.maximum(k, FLAT_CURVATURE_PER_M)
    R1, R2 = 1 / np.sqrt(kc[:, 0] * kc[:, 1]), 1 / np.sqrt(kc[:, 2] * kc[:, 3])
    s = np.maximum(index.distance_initial_m.to_numpy() - index.distance_final_m.to_numpy() - 2 * gap, 1e-9)
    nu = index["nu"].to_numpy() if "nu" in index else np.full(len(index), 0.3)
    g_hertz = hertz_two_contact_force_n(1.0, nu, R1, R2, s)  # per pascal
    return pd.DataFrame({"sample": index["sample"].to_numpy(), "width_m": index.distance_initial_m.to_numpy() - 2 * gap,
                         "kappa1_1_per_m": k[:, 0], "kappa2_1_per_m": k[:, 1], "kappa1_2_per_m": k[:, 2], "kappa2_2_per_m": k[:, 3],
                         "R1_m": R1, "R2_m": R2, "squeeze_m": s, "g_hertz_per_pa": g_hertz})


def _geometry_design(geom: pd.DataFrame, hertz_only: bool) -> np.ndarray:
    one = np.ones(len(geom))
    if hertz_only:
        return one[:, None]
    kc = np.maximum(geom[["kappa1_1_per_m", "kappa2_1_per_m", "kappa1_2_per_m", "kappa2_2_per_m"]].to_numpy(), FLAT_CURVATURE_PER_M)
    lr1, lr2 = np.log(geom.R1_m.to_numpy()), np.log(geom.R2_m.to_numpy())
    flat = (kc[:, 0] <= FLAT_CURVATURE_PER_M).astype(float) + (kc[:, 2] <= FLAT_CURVATURE_PER_M)  # contacts on a flat face
    return np.stack([one, np.log(geom.g_hertz_per_pa.to_numpy()), np.log(geom.width_m.to_numpy()), lr1 + lr2, np.abs(lr1 - lr2),
                     np.log(kc[:, 0] / kc[:, 1]) + np.log(kc[:, 2] / kc[:, 3]), flat], axis=1)


def _ridge_fit_predict(features_train, y, features_predict) -> np.ndarray:
    """y at ``features_predict`` from a linear fit to (``features_train``, ``y``): features standardised on the
    training rows (a constant one left at scale 1), a ridge penalty of one sample's weight on the slopes (negligible
    for hundreds of rows; it keeps a fit on a few grasps, or on features that barely vary, from extrapolating
    wildly), the intercept free. With no feature columns: the mean of y."""
    y = np.asarray(y, float)
    Xt, Xp = np.asarray(features_train, float), np.asarray(features_predict, float)
    if Xt.shape[1] == 0:
        return np.full(len(Xp), y.mean())
    mu, sd = Xt.mean(axis=0), Xt.std(axis=0)
    sd[sd == 0] = 1.0
    A = np.vstack([(Xt - mu) / sd, np.eye(Xt.shape[1])])
    coef = np.linalg.lstsq(A, np.concatenate([y - y.mean(), np.zeros(Xt.shape[1])]), rcond=None)[0]
    return y.mean() + (Xp - mu) / sd @ coef


def _g_predictions(index: pd.DataFrame, rows, g_per_pa, log_g_true, split_name: str) -> pd.DataFrame:
    """A predictions table of ``rows`` from an estimate of g (N/Pa) per row: E = F / g."""
    sub = index.iloc[rows]
    return pd.DataFrame({"split": split_name, "object": sub.object.to_numpy(), "grasp_id": sub.grasp_id.to_numpy(), "sample": sub["sample"].to_numpy(),
                         "E_true_pa": sub.E_pa.to_numpy(), "E_pred_pa": sub.force_n.to_numpy() / g_per_pa, "log_g_pred": np.log(g_per_pa),
                         "log_g_true": log_g_true})


def geometry_predictions(index: pd.DataFrame, geom: pd.DataFrame, train_rows, rows, split_name: str = "test", hertz_only: bool = False) -> pd.DataFrame:
    """The physics-feature baseline (in the spirit of Burgess et al. 2024): log g of a sample from its contacts'
    local geometry (:func:`contact_geometry`), fitted by least squares on the training rows' measured
    log(F/E) (standardised features, ridge penalty of one sample's weight), then E = F / g. ``hertz_only``: Hertz's g times one fitted factor; otherwise a linear model in
    log g_Hertz, log width, log R₁ + log R₂, |log R₁ − log R₂|, the contacts' log κ₁/κ₂ and how many of them
    are flat (where Hertz does not hold: a pad pressed on a face). Geometry from the
    mesh, not from images: an upper bound on what local geometry seen by a camera explains of g."""
    train_rows, rows = np.asarray(train_rows), np.asarray(rows)
    if not np.array_equal(geom["sample"].to_numpy(), index["sample"].to_numpy()):
        raise ValueError("geom must hold one row per row of the index, in its order (contact_geometry(folder, index))")
    log_g = np.log((index.force_n / index.E_pa).to_numpy())
    X = _geometry_design(geom, hertz_only)
    offset = np.log(geom.g_hertz_per_pa.to_numpy()) if hertz_only else np.zeros(len(geom))
    fitted = _ridge_fit_predict(X[train_rows, 1:], log_g[train_rows] - offset[train_rows], X[rows, 1:])
    return _g_predictions(index, rows, np.exp(fitted + offset[rows]), log_g[rows], split_name)


def contact_share_predictions(index: pd.DataFrame, share, train_rows, rows, split_name: str = "test", free_edge_m=None,
                              squeeze_m=None) -> pd.DataFrame:
    """A tactile-feature baseline for objects seen in training: per object, log g = β₀ + β₁ log s + β₂ log w fitted
    by least squares on the training rows' measured log(F/E), with s the pads' contact share
    (:func:`ymlab.tactile.contact_share`, one value per row of ``index``, in (0, 1]) and w the initial tip distance
    (m); then E = F / g. With ``free_edge_m`` (one length per row, :func:`ymlab.tactile.free_edge_m`) a term
    β₃ ℓ, ℓ the touched region's outline inside the pads' faces (m), for the compliance a free edge beside the
    pressed patch adds (the features are standardised, so ℓ's unit only rescales β₃). With ``squeeze_m`` (one
    measured squeeze δ > 0 per row, m: :func:`ymlab.sensors.tip_squeeze_m`) a term β₄ log δ: the force curve F ∝ δ^p,
    for squeezes that fall short of the commanded one by different amounts (stiffer objects load the drives more).
    The fit is :func:`geometry_predictions`' (standardised features, a ridge penalty of one sample's weight), per
    object. ValueError for an object of ``rows`` without training rows, a share outside (0, 1], a negative length or
    a squeeze that is not > 0."""
    train_rows, rows = np.asarray(train_rows), np.asarray(rows)
    share = np.asarray(share, float)
    if share.shape != (len(index),) or not ((share > 0) & (share <= 1)).all():
        raise ValueError("share must hold one contact share in (0, 1] per row of the index (a grasp whose pads touch nothing has no g)")
    obj = index.object.astype(str).to_numpy()
    log_g = np.log((index.force_n / index.E_pa).to_numpy())
    X = np.stack([np.log(share), np.log(index.distance_initial_m.to_numpy())], axis=1)
    if free_edge_m is not None:
        edge = np.asarray(free_edge_m, float)
        if edge.shape != (len(index),) or not (np.isfinite(edge) & (edge >= 0)).all():
            raise ValueError("free_edge_m must hold one finite length >= 0 (m) per row of the index")
        X = np.column_stack([X, edge])
    if squeeze_m is not None:
        squeeze = np.asarray(squeeze_m, float)
        if squeeze.shape != (len(index),) or not (np.isfinite(squeeze) & (squeeze > 0)).all():
            raise ValueError("squeeze_m must hold one measured squeeze > 0 (m) per row of the index")
        X = np.column_stack([X, np.log(squeeze)])
    g = np.full(len(rows), np.nan)
    for name in np.unique(obj[rows]):
        fit, here = train_rows[obj[train_rows] == name], obj[rows] == name
        if len(fit) == 0:
            raise ValueError(f"{name}: no training rows; this baseline is for objects seen in training")
        g[here] = np.exp(_ridge_fit_predict(X[fit], log_g[fit], X[rows[here]]))
    return _g_predictions(index, rows, g, log_g[rows], split_name)


def fem_force_per_pa(folder: str | Path, index, nu: float, squeeze_m=None, mesh_only: bool = False, grasps: dict | None = None) -> np.ndarray:
    """g: the FEM's mean pad force per pascal of E (N/Pa) at each row's final squeeze (or at ``squeeze_m``, one per
    row: e.g. the squeeze measured by an encoder), for Poisson's ratio ``nu``, from the dataset's own meshes and
    grasps (one FEM solve per grasp, cached): what a model-based estimator that assumes ``nu`` divides the force by.
    Where the dataset's forces carry extrapolated labels (``force_labels="extrapolated"``), each grasp's g is scaled
    by its ``label_over_mesh`` as its forces were (measured at the dataset's ν; at another ``nu`` an approximation),
    so that g is the labels' physics; ``mesh_only=True`` leaves it the mesh's. ``grasps`` ({(object, grasp_id): Grasp})
    squeezes those grasps instead of the dataset's, e.g. grasps estimated from the depth images
    (:func:`ymlab.pose.dataset_grasp_estimates`); the label factor then stays the dataset grasp's."""
    from .simulation import SimObject, grasp_response
    from .store import DatasetFolder

    store = DatasetFolder(folder)
    config = store.config()
    squeeze = index.squeeze_final_m.to_numpy() if squeeze_m is None else np.asarray(squeeze_m, float)
    if squeeze.shape != (len(index),):
        raise ValueError(f"squeeze_m needs one squeeze per row ({len(index)}), got shape {squeeze.shape}")
    g = np.full(len(index), np.nan)
    for name, rows in index.groupby("object").groups.items():
        obj = SimObject(name, store.mesh(name))
        own = store.grasps(name)
        sub = index.loc[rows]
        for gid, r in sub.groupby("grasp_id").groups.items():
            grasp = own[int(gid)] if grasps is None else grasps.get((str(name), int(gid)))
            if grasp is None:
                raise KeyError(f"grasps has no grasp for {name} grasp {gid}")
            resp = grasp_response(obj, grasp, nu, config.squeeze)
            pos = index.index.get_indexer(r)
            g[pos] = resp.force_n(1.0, squeeze[pos]).mean(axis=1)
    if config.force_labels == "extrapolated" and not mesh_only:
        from .dataset import force_label_table

        factor = force_label_table(folder).set_index(["object", "grasp_id"]).label_over_mesh
        g *= factor.reindex(pd.MultiIndex.from_arrays([index.object, index.grasp_id])).to_numpy()
    return g


def estimated_grasp_errors(folder: str | Path, index: pd.DataFrame, nu: float, grasps: dict, split: str = "test") -> pd.DataFrame:
    """Per sample: the model-based E = F / g with g the FEM's on the dataset's own mesh at ``grasps`` ({(object,
    grasp_id): Grasp}, e.g. estimated from the depth images; :func:`fem_force_per_pa`), and its error (%)."""
    return with_errors(model_based_predictions(index, g_per_pa=fem_force_per_pa(folder, index, nu, grasps=grasps)).assign(split=split))


def second_look_seeds(folder: str | Path, index: pd.DataFrame, seeds, retry, nu: float, surfaces: dict):
    """The grasps of ``index`` estimated from depth at each pose seed, by the first attempt alone
    (:func:`ymlab.pose.dataset_grasp_estimates`) and with ``retry``'s second look, scored on the dataset's own mesh
    (:func:`estimated_grasp_errors`). Returns (a table: per seed and estimator the 95 % |E error| (%) per object and
    over all samples, the mean attempts, the estimates whose axis misses ``surfaces``' object; then mean, min and max
    rows over the seeds; the retried estimates' per-grasp table with a ``seed`` column; {seed: (first attempts'
    grasps, the retried table, the retried grasps)})."""
    from .pose import PoseConfig, axis_meets_object, dataset_grasp_estimates

    objects = sorted(index.object.unique())
    rows, per_grasp, estimates = [], [], {}
    for seed in seeds:
        plain_table, plain = dataset_grasp_estimates(folder, index, PoseConfig(seed=seed))
        look_table, look = dataset_grasp_estimates(folder, index, PoseConfig(seed=seed), retry=retry)
        estimates[seed] = (plain, look_table, look)
        for name, est, table in (("first attempt", plain, plain_table), ("second look", look, look_table)):
            p = estimated_grasp_errors(folder, index, nu, est)
            e, obj = p.error_pct.abs().to_numpy(), p.object.to_numpy()
            rows.append({"seed": str(seed), "estimator": name, **{o: float(np.percentile(e[obj == o], 95)) for o in objects},
                         "all": float(np.percentile(e, 95)), "mean attempts": float(table.attempts.mean()) if "attempts" in table else 1.0,
                         "axis misses": int(sum(not axis_meets_object(surfaces[o], g) for (o, _), g in est.items()))})
        per_grasp.append(look_table.assign(seed=seed))
    table = pd.DataFrame(rows)
    cols = [*objects, "all", "mean attempts", "axis misses"]
    spread = pd.concat([table.groupby("estimator")[cols].agg(stat).reset_index().assign(seed=stat) for stat in ("mean", "min", "max")])
    return pd.concat([table, spread], ignore_index=True)[["seed", "estimator", *cols]], pd.concat(per_grasp, ignore_index=True), estimates


def second_look_references(folder: str | Path, ids: dict, surfaces: dict, first: dict, retried_table: pd.DataFrame, retried: dict, squeeze,
                           nu: float) -> pd.DataFrame:
    """Per grasp of ``ids`` ({object: grasp ids}), in that order: the second look's attempts, the attempt kept, the
    first and the kept costs (µm) and whether the kept axis meets the object (from ``retried_table``, the retried
    :func:`ymlab.pose.dataset_grasp_estimates`'s table), then :func:`ymlab.references.converged_grasp_errors` at the
    dataset's true grasp with the estimates ``first`` (the first attempt alone) and ``retried`` (the kept one) as
    "first" and "kept"."""
    from .references import converged_grasp_errors
    from .store import DatasetFolder

    store, kept = DatasetFolder(folder), retried_table.set_index(["object", "grasp_id"])
    if not kept.index.is_unique:
        raise ValueError("retried_table needs one row per (object, grasp_id)")
    rows = []
    for name, gids in ids.items():
        true_grasps = store.grasps(name)
        for gid in gids:
            k = kept.loc[(name, gid)]
            rows.append({"object": name, "grasp_id": gid, "attempts": int(k.attempts), "kept": int(k.kept), "first_cost_um": 1e6 * k.first_score_m,
                         "cost_um": 1e6 * k.score_m, "axis_meets_object": bool(k.axis_meets_object),
                         **converged_grasp_errors(surfaces[name], true_grasps[gid], {"first": first[(name, gid)], "kept": retried[(name, gid)]}, squeeze, nu)})
    return pd.DataFrame(rows)


def _grasp_power_law(key, r: pd.DataFrame, squeeze_m: float, nu, p: float | None = None) -> dict | None:
    """:func:`grasp_force_per_pa`'s fit for one grasp's rows ``r`` (``p`` given: the exponent held at it); None where
    the squeezes vary too little to read g at ``squeeze_m`` with the grasp's own exponent."""
    obj, gid = key
    y = np.log(r.static_force_n.to_numpy() / r.E_pa.to_numpy())
    ls, v = np.log(r.squeeze_final_m.to_numpy() / squeeze_m), r.nu.to_numpy()
    terms, names = [np.ones(len(r))], ["g"]
    varies = np.ptp(ls) > 1e-9
    if p is None and varies:
        if np.sign(ls.min()) == np.sign(ls.max()) and np.abs(ls).min() > MAX_SQUEEZE_EXTRAPOLATION * np.ptp(ls):
            return None
        terms.append(ls)
        names.append("p")
    elif p is None and abs(ls[0]) > 1e-6:
        raise ValueError(f"{obj} grasp {gid}: every sample reached the squeeze {r.squeeze_final_m.iloc[0]:.6g} m, so g at {squeeze_m:g} m is not known")
    if np.ptp(v) > 1e-9:
        if nu is None:
            raise ValueError(f"{obj} grasp {gid}: ν varies over its samples; give the ν to read g at")
        terms.append(v - nu)
        names.append("b")
        if len(r) > 4:
            terms.append((v - nu) ** 2)
            names.append("b2")
    elif nu is not None and abs(v[0] - nu) > 1e-9:
        raise ValueError(f"{obj} grasp {gid}: every sample has ν = {v[0]:g}, so g at ν = {nu:g} is not known")
    X = np.column_stack(terms)
    if len(r) < X.shape[1]:
        raise ValueError(f"{obj} grasp {gid}: {len(r)} sample(s) cannot fit {X.shape[1]} terms")
    target = y if p is None else y - p * ls
    coef, _, rank, _ = np.linalg.lstsq(X, target, rcond=None)
    if rank < X.shape[1]:
        raise ValueError(f"{obj} grasp {gid}: its squeezes and ν do not separate the {X.shape[1]} terms (rank {rank})")
    fit = dict(zip(names, coef))
    exponent = p if p is not None else fit.get("p", np.nan)
    return {"g_n_per_pa": float(np.exp(fit["g"])), "p": float(exponent), "b": float(fit.get("b", np.nan)),
            "p_from": "object" if p is not None else ("grasp" if "p" in fit else "none"),
            "max_residual": float(np.abs(target - X @ coef).max())}


#: :func:`grasp_force_per_pa` reads g at a squeeze at most this many times its samples' spread (in log s) beyond them
MAX_SQUEEZE_EXTRAPOLATION = 10.0


def grasp_force_per_pa(index: pd.DataFrame, squeeze_m: float, nu: float | None = None) -> pd.DataFrame:
    """Each grasp's force per pascal g = F/E (N/Pa) at the squeeze ``squeeze_m`` (m) and Poisson's ratio ``nu``, read
    off its samples' FEM forces (``static_force_n``: no filter, no sensor) at the squeezes s they reached: per grasp,
    least squares of log(F/E) = log g + p·log(s / squeeze_m) + b·(ν − nu) + b₂·(ν − nu)², the term in s only where s
    varies within the grasp, those in ν only where ν does (b₂ where the grasp has at least five samples). One row per
    (object, grasp_id): ``g_n_per_pa``, the exponent ``p`` and the slope ``b`` (NaN where not fitted), ``p_from``
    ("grasp"; "object": a grasp whose squeezes span too little to read g at ``squeeze_m`` within
    :data:`MAX_SQUEEZE_EXTRAPOLATION` × their spread takes the median exponent of its object's other grasps; "none":
    s does not vary), the fit's largest residual ``max_residual`` (in log g) and ``samples``. ValueError for a non-finite or non-positive E, force
    or squeeze; where a grasp's s (ν) does not vary and differs from ``squeeze_m`` (``nu``); where a grasp needs its
    object's exponent and no grasp of the object has one; where ν varies and ``nu`` is None; or
    where a grasp's samples cannot separate the terms (fewer samples than terms, or rank-deficient)."""
    need = {"object", "grasp_id", "E_pa", "static_force_n", "squeeze_final_m", "nu"} - set(index.columns)
    if need:
        raise ValueError(f"index lacks columns {sorted(need)}")
    if not (np.isfinite(squeeze_m) and squeeze_m > 0):
        raise ValueError(f"squeeze_m must be a squeeze > 0 (m), got {squeeze_m}")
    values = index[["E_pa", "static_force_n", "squeeze_final_m"]].to_numpy(float)
    if not (np.isfinite(values) & (values > 0)).all() or not np.isfinite(index.nu.to_numpy(float)).all():
        raise ValueError("E_pa, static_force_n and squeeze_final_m must be finite and > 0, and nu finite, on every row")
    groups = list(index.groupby(["object", "grasp_id"], sort=False))
    fits = {key: _grasp_power_law(key, r, squeeze_m, nu) for key, r in groups}
    own = pd.Series({key: f["p"] for key, f in fits.items() if f is not None and f["p_from"] == "grasp"}, dtype=float)
    borrow = own.groupby(level=0).median() if len(own) else pd.Series(dtype=float)  # each object's median exponent
    for (obj, gid), r in groups:  # a grasp whose squeezes barely differ takes its object's
        if fits[(obj, gid)] is None:
            if obj not in borrow:
                raise ValueError(f"{obj} grasp {gid}: its squeezes span too little to read g at {squeeze_m:g} m (beyond "
                                 f"{MAX_SQUEEZE_EXTRAPOLATION:g} × their spread), and no grasp of {obj} gives an exponent to borrow")
            fits[(obj, gid)] = _grasp_power_law((obj, gid), r, squeeze_m, nu, p=float(borrow[obj]))
    rows = [{"object": obj, "grasp_id": gid, **fits[(obj, gid)], "samples": len(r)} for (obj, gid), r in groups]
    return pd.DataFrame(rows).set_index(["object", "grasp_id"])


def reference_force_scale(index: pd.DataFrame, g_reference: pd.Series, g_labels: pd.Series) -> np.ndarray:
    """Per row of ``index``: c = g_ref / g of its grasp, ``g_labels`` the dataset's g per (object, grasp_id) at a
    squeeze and ν (:func:`grasp_force_per_pa`'s ``g_n_per_pa``), ``g_reference`` (N/Pa, same index; e.g. notebook
    05's g∞) at the same squeeze and ν. c·F is the force the reference physics gives at the row's squeeze, the
    dataset's own dependence on s and ν kept (one factor per grasp); NaN where the reference lacks the grasp.
    ValueError for a reference g that is not > 0."""
    g = pd.Series(g_labels, dtype=float)
    ref = pd.Series(g_reference, dtype=float)
    if not (np.isfinite(ref) & (ref > 0)).all():
        raise ValueError("g_reference must hold finite forces per pascal > 0 (N/Pa)")
    ratio = ref.reindex(g.index) / g
    return ratio.reindex(pd.MultiIndex.from_arrays([index.object, index.grasp_id])).to_numpy()


def rescaled_predictions(predictions: pd.DataFrame, scale_by_sample: pd.Series) -> pd.DataFrame:
    """The estimates of an estimator that reads g from anything but the force (E = F / ĝ), had the force been c·F:
    E_pred·c, c from ``scale_by_sample`` (indexed by sample id, e.g. :func:`reference_force_scale` by the index's
    ``sample``). Exact for the contact-share regression; for a network, which also reads log F, an approximation
    of :func:`ymlab.training.evaluate` with ``force_scale``. Columns computed from the old E (errors, log g) are
    dropped: take :func:`with_errors` again. ValueError for a sample without a factor."""
    c = pd.Series(scale_by_sample, dtype=float).reindex(predictions["sample"]).to_numpy()
    if not (np.isfinite(c) & (c > 0)).all():
        raise ValueError("every sample of the predictions needs a finite factor > 0")
    stale = [k for k in ("abs_error_pa", "error_pct", "log_g_pred", "log_g_true") if k in predictions]  # made for the old E
    return predictions.drop(columns=stale).assign(E_pred_pa=predictions.E_pred_pa.to_numpy() * c)


def model_based_with_sensors(folder: str | Path, index: pd.DataFrame, noise, nu: float | None = None) -> pd.DataFrame:
    """The model-based estimate E = F' / g(δ') of every row of ``index`` with the sensors of ``noise`` (a
    :class:`ymlab.sensors.SensorNoise`): F' the force sensor's reading (:func:`ymlab.sensors.measured_forces`),
    δ' = d₀' − d₁' − 2·gap the squeeze from the encoder's readings (:func:`ymlab.sensors.measured_distances`), g
    the dataset's FEM at δ' (:func:`fem_force_per_pa`) for Poisson's ratio ``nu``. Without encoder errors g is the
    sample's own (at the true squeeze); ``nu`` defaults to the dataset's one ν, and a dataset that draws ν per
    sample needs it given (then g is at that assumed ν in both cases). The images play no part."""
    from .sensors import measured_distances, measured_forces, tip_squeeze_m
    from .store import DatasetFolder

    gap = DatasetFolder(folder).config().squeeze.approach_gap_m
    nus = np.unique(index.nu.to_numpy())
    if nu is None and len(nus) > 1:
        raise ValueError("this dataset draws ν per sample: give the ν the model-based estimator assumes (nu=...)")
    F = measured_forces(folder, index, noise) if noise.touches_force else index.force_n.to_numpy()
    if noise.touches_distance or (nu is not None and not np.allclose(nus, nu, rtol=0, atol=1e-12)):
        d0, d1 = measured_distances(index.distance_initial_m.to_numpy(), index.distance_final_m.to_numpy(), index["sample"].to_numpy(), noise)
        g = fem_force_per_pa(folder, index, float(nus[0]) if nu is None else nu, squeeze_m=tip_squeeze_m(d0, d1, gap))
    else:
        g = (index.static_force_n / index.E_pa).to_numpy()
    return model_based_predictions(index, force_n=F, g_per_pa=g)
