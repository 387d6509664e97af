"""Notebook 20's order 1.2 with the reference's meshes keeping the box's edges (``references.CREASE_DEG``), without
rerunning the notebook (its studies' cache version changed with the flat-tetrahedron fix, so a rerun makes all 22
grasps' four-level studies again, about 3 h here). Made again here, with the notebook's settings: the three box
grasps' four-level outline-following studies (section 3: g∞ and whether it is reliable), and every grasp's 2 and
1.41 mm outline-following levels on the package's size field (section 5: the pair the order is chosen on). The other
grasps' g∞ are read from the committed ``figures/20_conforming.csv`` (their meshes had no flat tetrahedra and no
creases: ``tools/flat_tet_audit.py``). Writes ``figures/20_order_with_creases.json`` and prints it as one JSON line:
the box's g∞ against the committed ones, the order ``best_extrapolation_order`` chooses on the 2 / 1.41 mm pair with
them, and how far g∞ at that order lies from the package's. Usage: python tools/order_with_creases.py
"""
import json
import time
from pathlib import Path

import numpy as np
import pandas as pd

from ymlab.gripper import PadGeometry
from ymlab.meshes import SizeField
from ymlab.references import (EXTRAPOLATION_ORDER, best_extrapolation_order, fixed_order_extrapolation, held_out_extrapolation_errors,
                              mesh_bias_cases, sequence_columns, thesis_and_family_cases)

ROOT = Path(__file__).resolve().parents[1]
CACHE = ROOT / "data" / "20_four_levels"  # the notebook's: a later rerun reads these back
S = dict(squeeze_m=0.003, friction=0.7, workers=2, cache_dir=CACHE, conform=True)  # notebook 20's parameters
if __name__ == "__main__":
    t0 = time.perf_counter()
    cases = thesis_and_family_cases()  # notebook 20's 22 grasps at its full-scale parameters
    box = [c for c in cases if c.name == "rectangle"]
    field = SizeField(6e-3, (), 2e-3, 11e-3, 0.4)
    pads = PadGeometry()
    package = SizeField(3 * 2e-3, (), 2e-3, 0.5 * np.hypot(pads.length_m, pads.width_m), 0.4)
    new_box = sequence_columns(mesh_bias_cases(box, base=field, levels=4, **S), 4)
    pair = mesh_bias_cases(cases, base=package, levels=2, **S)  # levels 0 and 1: 2 and 1.41 mm
    old = pd.read_csv(ROOT / "figures" / "20_conforming.csv")
    assert list(old.object) == [c.name for c in cases] and list(old.grasp) == [c.index for c in cases]
    ref, ok = old.g_extrapolated.to_numpy().copy(), old.reliable.fillna(False).astype(bool).to_numpy().copy()
    is_box = (old.object == "rectangle").to_numpy()
    ref[is_box], ok[is_box] = new_box.g_extrapolated.to_numpy(), new_box.reliable.fillna(False).astype(bool).to_numpy()
    c, f, objects = pair.g_level0.to_numpy()[ok], pair.g_level1.to_numpy()[ok], old.object.to_numpy()[ok]
    order = best_extrapolation_order(c, f, ref[ok], np.sqrt(2))
    held = np.abs(held_out_extrapolation_errors(c, f, ref[ok], np.sqrt(2), objects))
    fixed = np.abs(fixed_order_extrapolation(c, f, np.sqrt(2), EXTRAPOLATION_ORDER) / ref[ok] - 1)
    g_new = fixed_order_extrapolation(c, f, np.sqrt(2), order)
    out = {
        "box_g_inf_new_over_committed": (new_box.g_extrapolated.to_numpy() / old.g_extrapolated.to_numpy()[is_box]).tolist(),
        "box_reliable": new_box.reliable.tolist(), "box_order": new_box.order.tolist(),
        "box_levels_new_over_committed": [(new_box[f"g_level{k}"].to_numpy() / old[f"g_level{k}"].to_numpy()[is_box]).tolist() for k in range(4)],
        "grasps_reliable": int(ok.sum()), "order_2mm_pair": order, "package_order": EXTRAPOLATION_ORDER,
        "held_out_median_abs": float(np.median(held)), "held_out_within_2pct": int((held <= 0.02).sum()),
        "order_1p2_median_abs": float(np.median(fixed)), "order_1p2_within_2pct": int((fixed <= 0.02).sum()),
        "order_new_over_1p2_median_abs": float(np.median(np.abs(g_new / fixed_order_extrapolation(c, f, np.sqrt(2), EXTRAPOLATION_ORDER) - 1))),
        "order_new_over_1p2_max_abs": float(np.max(np.abs(g_new / fixed_order_extrapolation(c, f, np.sqrt(2), EXTRAPOLATION_ORDER) - 1))),
        "seconds": round(time.perf_counter() - t0, 1)}
    (ROOT / "figures" / "20_order_with_creases.json").write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out))
