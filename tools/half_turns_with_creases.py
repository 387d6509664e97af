"""Notebook 24's section 4 (the box's half turns) with the reference whose meshes keep the box's edges
(``references.CREASE_DEG``, ``EXTRAPOLATION_VERSION`` 3): the same 50 true rectangle grasps and their half-turn
images, g∞ by ``extrapolated_reference`` (cached, so notebook 24 reads them back), against the committed
``figures/24_half_turns.csv`` (made before, on meshes that chamfered the edges). Needs notebook 24's dataset
(``data/dataset_24_grasps``). Writes ``figures/24_half_turns_with_creases.csv`` and prints one JSON line.
Usage: python tools/half_turns_with_creases.py
"""
import json
import time
from pathlib import Path

import numpy as np
import pandas as pd

from ymlab.dataset import DatasetConfig
from ymlab.configs import CameraConfig, SqueezeConfig
from ymlab.grasps import box_half_turn, grasp_image
from ymlab.objects import load_surface
from ymlab.references import extrapolated_reference
from ymlab.store import DatasetFolder
from ymlab.threads import blas_threads

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "figures" / "24_half_turns_with_creases.csv"
config = DatasetConfig(samples_per_object=50, grasps_per_object=50, squeeze=SqueezeConfig(camera=CameraConfig(width_px=448, height_px=448)))
store = DatasetFolder(ROOT / "data" / "dataset_24_grasps")  # made by notebook 24 (or 25)
surface, true_grasps = load_surface("rectangle", config.object_scale), store.grasps("rectangle")
old = pd.read_csv(ROOT / "figures" / "24_half_turns.csv").set_index("grasp_id")
rows = []
t0 = time.perf_counter()
with blas_threads():
    for gid in range(50):
        true = true_grasps[gid]
        image = grasp_image(true, box_half_turn(true.closing), surface)
        out = {"grasp_id": gid}
        for name, g in (("true", true), ("half_turn", image)):
            try:
                v, flat = extrapolated_reference(surface, g, config.squeeze, config.nu)
                out[f"g_{name}"], out[f"flat_{name}"], out[f"failed_{name}"] = v, sum(flat), ""
            except ValueError as exc:
                out[f"g_{name}"], out[f"flat_{name}"], out[f"failed_{name}"] = np.nan, np.nan, str(exc)[:120]
        out["disagreement_pct"] = 100 * (out["g_true"] / out["g_half_turn"] - 1)
        out["old_g_true"], out["old_g_half_turn"] = old.loc[gid, "g_inf_n_per_pa"], old.loc[gid, "g_inf_half_turn_n_per_pa"]
        out["old_disagreement_pct"] = old.loc[gid, "disagreement_pct"]
        out["true_new_over_old_pct"] = 100 * (out["g_true"] / out["old_g_true"] - 1)
        rows.append(out)
        print(gid, {k: (round(v, 3) if isinstance(v, float) else v) for k, v in out.items() if "pct" in k or "failed" in k}, round(time.perf_counter() - t0), flush=True)
t = pd.DataFrame(rows)
t.to_csv(OUT, index=False)
def s(v):
    v = v.dropna().abs()
    return dict(n=len(v), median=float(v.median()), p95=float(np.percentile(v, 95, method="higher")), max=float(v.max()), within2=int((v <= 2).sum()))
print(json.dumps(dict(new=s(t.disagreement_pct), old=s(t.old_disagreement_pct), true_moved=s(t.true_new_over_old_pct),
                      true_moved_median_signed=float(t.true_new_over_old_pct.median()), failed_new=int(t.g_half_turn.isna().sum() + t.g_true.isna().sum()),
                      seconds=round(time.perf_counter() - t0, 1))))
