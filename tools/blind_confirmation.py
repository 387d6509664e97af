"""Notebook 26's blind test once more, on two fresh draws (sampler seeds 17 and 19) scored on the repaired reference.

Notebook 26's 4.48 % (second look, 160 fresh grasps, against converged meshes) was measured on a reference that was
repaired *after* its first blind scoring had been seen, so it is consistent with the 5 % target for grasps never seen but does not show
that it is met. This run asks the question again with nothing left to choose. Fixed before these grasps were made
(this file was committed before the run):

- grasps: ``DatasetConfig.seed`` 17 and 19, which no notebook uses, with notebook 26's counts (per draw 10 grasps
  per curved object and 50 rectangles, the first by id; 160 in all);
- estimator: notebook 26's, unchanged (notebook 25's second look: 100 µm, three attempts, pose seed 0); pose seed 0
  only, so section 1 (the dataset's mesh, precision) has one seed;
- reference: notebook 24's two-level g∞ on meshes that keep the box's edges (``references.CREASE_DEG``), as it
  stands at this commit;
- rule: the 95 % level of the 160 pooled errors of the second look, misses (no value at an estimate *or* at a true
  grasp) counted as infinite, ``method="higher"`` (the 8th largest); met if it is at most 5 %. Per draw, the first
  attempt alone, the 90 % bootstrap interval and the post-hoc table are reported beside it, not instead of it;
- whatever it gives, neither the estimator nor the reference is changed on these grasps; a defect found here is
  reported beside this result.

Writes notebook 26's tables and figure to ``figures/26_confirmation/`` (section 3 is skipped there: notebook 25's
table is not in that folder), and ``figures/26_confirmation/run.json`` (wall seconds, commit, machine). The datasets
go to ``data/dataset_26_blind_17`` and ``_19``, the executed notebook to ``data/26_confirmation``.
Usage: python tools/blind_confirmation.py   (about an hour on a 2-core machine)
"""
import json
import os
import platform
import subprocess
import time
from datetime import date

from ymlab.runner import ROOT, run_notebooks

SEEDS = [17, 19]
PARAMETERS = {"BLIND_SEEDS": SEEDS, "POSE_SEEDS": [0]}

if __name__ == "__main__":
    figures = ROOT / "figures" / "26_confirmation"
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()  # at the start
    t0 = time.perf_counter()
    run_notebooks(ROOT / "data" / "26_confirmation", only=["26"], figures_dir=figures, extra_parameters={"26_blind_test": PARAMETERS})
    record = {"what": "python tools/blind_confirmation.py: notebook 26 with " + json.dumps(PARAMETERS), "commit": commit,
              "date": date.today().isoformat(), "machine": f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}",
              "wall_seconds": round(time.perf_counter() - t0, 1)}
    (figures / "run.json").write_text(json.dumps(record, indent=2) + "\n")
    print(json.dumps(record))
