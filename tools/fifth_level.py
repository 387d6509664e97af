"""A fifth refinement level (0.5 mm at the contacts) for notebook 20's grasps, those whose two extrapolations of
the same four levels disagree most first (section 6): Richardson with the grasp's own observed order against the finest pair
with the package's fixed order. Each predicts g on the next level before it is made, g₄ = g∞ + (g₃ − g∞)·r^−p
(r = √2), so the new level says which one the sequence follows. The grasps are chosen by a rule fixed here before
any fifth level exists: the ``N_GRASPS`` largest |own / fixed − 1| in the committed ``figures/20_conforming.csv``
(the first run, 2026-12-24, took 4). Extended 2026-12-24 to all 22 grasps, in the same order, the grasp without a
reliable four-level g∞ (orange 2) last, so that a five-level reference (own order on the finest triple 1, 0.71 and
0.5 mm) can replace the four-level one; run it in steps (``N_GRASPS`` = 6, 8, …, 22), each of which rewrites the
outputs with every grasp done so far.

The level is notebook 20's outline-following mesh on its size field scaled once more (``first_level=4``), squeezed
as the other levels (3 mm, friction 0.7), cached in ``data/20_four_levels`` (a rerun reads it back). Writes
``figures/20_fifth_level.csv`` and ``.json`` and prints the JSON as one line: per grasp the measured g₄, both
predictions, the orders of the new finest triple (1, 0.71, 0.5 mm), the five-level g∞, and each four-level
reference against it; notebook 20's default pair (2 + 1.41 mm, order 1.2, from ``figures/20_reference_uncertainty.csv``)
against the five-level g∞ and the new finest pair with the fixed order; and a ``summary`` of those scores.
Notebook 20's section 7 reads the same levels back from the cache. Usage: python tools/fifth_level.py [N_GRASPS]
(9-31 min per grasp here, two at a time, about 14 GB)
"""
import json
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

from ymlab.meshes import SizeField
from ymlab.references import (EXTRAPOLATION_ORDER, fixed_order_extrapolation, mesh_bias_cases, predicted_next_level, richardson,
                              thesis_and_family_cases)

ROOT = Path(__file__).resolve().parents[1]
CACHE = ROOT / "data" / "20_four_levels"  # the notebook's
R = np.sqrt(2)
SIZES_MM = 2.0 * R ** -np.arange(5)  # notebook 20's levels 0-3 and the fifth


def chosen(conf: pd.DataFrame, n: int) -> pd.DataFrame:
    """The first ``n`` grasps: the reliable ones, those whose own-order g∞ and fixed-order finest-pair value disagree
    most first, then those without a reliable four-level g∞ (no disagreement to rank them by)."""
    ok = conf.reliable.fillna(False).astype(bool)
    fixed = fixed_order_extrapolation(conf.g_level2, conf.g_level3, R, EXTRAPOLATION_ORDER)
    conf = conf.assign(g_fixed=fixed, disagreement=(conf.g_extrapolated / fixed - 1).where(ok))
    order = list(conf[ok].disagreement.abs().sort_values(ascending=False).index) + list(conf.index[~ok])
    return conf.reindex(order[:n])


if __name__ == "__main__":
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 4
    t0 = time.perf_counter()
    conf = pd.read_csv(ROOT / "figures" / "20_conforming.csv")
    cases = thesis_and_family_cases()  # notebook 20's 22 grasps at its full-scale parameters
    assert list(conf.object) == [c.name for c in cases] and list(conf.grasp) == [c.index for c in cases]
    pick = chosen(conf, n)
    print("chosen before the fifth level is made:", list(zip(pick.object, pick.grasp, pick.disagreement.round(4))), flush=True)
    field = SizeField(6e-3, (), 2e-3, 11e-3, 0.4)  # notebook 20's
    fifth = mesh_bias_cases([cases[k] for k in pick.index], squeeze_m=0.003, base=field, levels=1, first_level=4, friction=0.7,
                            cache_dir=CACHE, workers=2, conform=True)
    rows = []
    for (_, c), (_, f) in zip(pick.iterrows(), fifth.iterrows()):
        g = [c[f"g_level{k}"] for k in range(4)] + [f["g_level4"]]
        five = richardson(SIZES_MM[2:] * 1e-3, g[2:])
        rows.append(dict(object=c.object, grasp=int(c.grasp), n_tets_level4=int(f["n_tets_level4"]), seconds_level4=f["seconds_level4"],
                         g_level3=g[3], g_level4=g[4], last_step=g[4] / g[3] - 1,
                         own_order=c.order, g_inf_own=c.g_extrapolated, g_inf_fixed=c.g_fixed,
                         predicted_own=predicted_next_level(c.g_extrapolated, g[3], R, c.order),
                         predicted_fixed=predicted_next_level(c.g_fixed, g[3], R, EXTRAPOLATION_ORDER),
                         order_new=five.order, reliable_new=five.reliable, g_inf_five=five.value if five.reliable else np.nan,
                         g_fixed_new=fixed_order_extrapolation(g[3], g[4], R, EXTRAPOLATION_ORDER)))
    t = pd.DataFrame(rows)
    t["measured_over_predicted_own"] = t.g_level4 / t.predicted_own
    t["measured_over_predicted_fixed"] = t.g_level4 / t.predicted_fixed
    t["own_over_five"] = t.g_inf_own / t.g_inf_five
    t["fixed_over_five"] = t.g_inf_fixed / t.g_inf_five
    t["fixed_over_fixed_new"] = t.g_inf_fixed / t.g_fixed_new
    # the default (2 + 1.41 mm on the package's field, order 1.2: notebook 20 section 5), from section 6's record
    unc = pd.read_csv(ROOT / "figures" / "20_reference_uncertainty.csv").set_index(["object", "grasp"])
    unc = unc.reindex(list(zip(t.object, t.grasp)))
    t["g_default"] = (unc.g_finest_pair_fixed_order * (1 + unc.default_over_fixed_minus_1)).to_numpy()
    t["default_over_five"] = t.g_default / t.g_inf_five
    t["default_over_fixed_new"] = t.g_default / t.g_fixed_new
    t.to_csv(ROOT / "figures" / "20_fifth_level.csv", index=False)

    def score(ratio):
        err = (ratio - 1).abs().dropna()
        return {"n": int(err.size), "within_2pct": int((err <= 0.02).sum()), "median_abs": float(err.median()), "max_abs": float(err.max())}

    summary = {"grasps_done": len(t), "five_level_reliable": int(t.reliable_new.astype(bool).sum()),
               "against_five_level": {k: score(t[f"{k}_over_five"]) for k in ("default", "own", "fixed")},
               "default_against_fixed_order_finest_pair": score(t.default_over_fixed_new)}
    out = {"summary": summary, "grasps": t.to_dict(orient="records"), "package_order": EXTRAPOLATION_ORDER,
           "sizes_near_mm": SIZES_MM.tolist(), "seconds": round(time.perf_counter() - t0, 1)}
    (ROOT / "figures" / "20_fifth_level.json").write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out))
