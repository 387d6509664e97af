"""Blind test of the physics route (``python -m ymlab estimate --surface``): accuracy and the 95 % interval's coverage,
one row per condition a robot has, on squeezes drawn after the method was fixed.

    .venv/bin/python studies/physics_route/coverage.py [--quick] [--workers 2]

The rule, fixed before any of these squeezes was made (README.md): 30 blind squeezes, 5 new grasps on each of the
thesis's four objects and one grasp on each of 10 family members never used elsewhere (seeds from 7100), each with
its own ν uniform on [0.25, 0.45] and pad friction μ uniform on [0.3, 1.0]; the forces labelled by the two-level
extrapolation (``force_labels="extrapolated"``). Per condition: the share of true E inside the 95 % interval
(target 93-97 %), the median interval half-width, and |E / E_true − 1| at the median and 95 % levels.

Writes ``results/estimates.csv`` (one row per squeeze and condition), ``results/coverage.csv`` and ``.md``, and
``results/run.json`` (commit, machine, seconds). Each squeeze's estimates are kept under
``data/studies/physics_route/`` as they are made, so a rerun resumes.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT))

from ymlab.configs import CameraConfig, DatasetConfig, Priors, SqueezeConfig  # noqa: E402

THESIS_OBJECTS = ("banana", "lemon", "orange", "rectangle")
GRASPS_PER_THESIS_OBJECT = 5
FAMILY = ("ellipsoid-7101", "ellipsoid-7102", "ellipsoid-7103", "superquadric-7101", "superquadric-7102", "superquadric-7103",
          "tube-7101", "tube-7102", "tube-7103", "egg-7101")
BLIND_SEED = 7100  # dataset seeds 7100-7104 (thesis objects), 7100 (family members)
QUICK = ({"object": "lemon", "seed": 7000}, {"object": "rectangle", "seed": 7000})  # development squeezes, not in the blind set
NU_PRIOR, MU_PRIOR = (0.25, 0.45), (0.3, 1.0)
DRAW_SEED = 20261225
IMAGE_PX = 128
HAND_EYE = (1e-3, 0.5)  # the hand-eye calibration's σ per axis: m, degrees
CONDITIONS = ("1 idealised", "2 D405-like depth", "3 hand-eye error 1 mm, 0.5°", "4 ν, μ unknown", "5 robot force and encoder",
              "6 all at once")


def cases(quick: bool = False) -> list[dict]:
    """The blind squeezes: object, dataset seed, ν and μ (drawn from the committed seed)."""
    rng = np.random.default_rng(DRAW_SEED + int(quick))
    out = [dict(c) for c in QUICK] if quick else [{"object": o, "seed": BLIND_SEED + k} for o in THESIS_OBJECTS for k in range(GRASPS_PER_THESIS_OBJECT)]
    out += [] if quick else [{"object": o, "seed": BLIND_SEED} for o in FAMILY]
    for c in out:
        c["nu"], c["friction"] = float(rng.uniform(*NU_PRIOR)), float(rng.uniform(*MU_PRIOR))
    return out


def case_config(c: dict) -> DatasetConfig:
    squeeze = SqueezeConfig(friction=c["friction"], camera=CameraConfig(width_px=IMAGE_PX, height_px=IMAGE_PX))
    return DatasetConfig(objects=(c["object"],), samples_per_object=1, grasps_per_object=1, seed=c["seed"], nu=c["nu"],
                         force_labels="extrapolated", squeeze=squeeze)


def _turned(R, t, rng, sd_m, sd_deg):
    from ymlab.pose import _rotation

    return _rotation(rng.normal(0, np.radians(sd_deg), 3)) @ R, t + rng.normal(0, sd_m, 3)


def run_case(c: dict, data: Path) -> list[dict]:
    """Every condition's estimate for one blind squeeze (read back where made before)."""
    from ymlab.dataset import generate
    from ymlab.objects import load_surface
    from ymlab.physics import estimate_from_surface, priors_for_sensors
    from ymlab.pose import camera_in_grasp
    from ymlab.sensors import D405_LIKE, ROBOT_SENSORS_CLOSE, SensorNoise, camera_depth, measured_distances, measured_forces
    from ymlab.store import DatasetFolder

    name = f"{c['object']}_{c['seed']}"
    done = data / f"{name}.json"
    if done.exists():
        return json.loads(done.read_text())
    cfg = case_config(c)
    folder = data / name
    index = generate(folder, cfg, workers=1, progress=False)
    store = DatasetFolder(folder)
    row = index.iloc[0]
    depth, _ = store.depth_pair_m(int(row["sample"]), index)
    true = store.grasps(cfg.object_names[0])[int(row.grasp_id)]
    cam, sq = cfg.squeeze.camera, cfg.squeeze
    R, t = camera_in_grasp(true, cam)
    surface = load_surface(c["object"])
    rng = np.random.default_rng([DRAW_SEED, c["seed"], len(c["object"])])
    d405 = camera_depth(depth, SensorNoise(**{k: v for k, v in D405_LIKE.items() if k != "depth_min_range_m"}), rng)
    robot = SensorNoise(**{k: v for k, v in ROBOT_SENSORS_CLOSE.items() if not k.startswith("depth")}, seed=c["seed"])
    F_robot = float(measured_forces(folder, index, robot)[0])
    d0_robot, d1_robot = (float(x[0]) for x in measured_distances(index.distance_initial_m, index.distance_final_m, index["sample"], robot))
    pose_off = _turned(R, t, rng, *HAND_EYE)
    known = Priors(nu=(c["nu"], c["nu"]), friction=(c["friction"], c["friction"]), force_gain_sd=0.0, force_offset_sd_n=0.0, distance_sd_m=0.0)
    ideal = (depth, float(row.force_n), float(row.distance_initial_m), float(row.distance_final_m), (R, t))
    settings = {
        CONDITIONS[0]: (ideal, known),
        CONDITIONS[1]: ((d405, *ideal[1:]), known),
        CONDITIONS[2]: ((*ideal[:4], pose_off), dataclasses.replace(known, camera_position_sd_m=HAND_EYE[0], camera_angle_sd_deg=HAND_EYE[1])),
        CONDITIONS[3]: (ideal, dataclasses.replace(known, nu=NU_PRIOR, friction=MU_PRIOR)),
        CONDITIONS[4]: ((depth, F_robot, d0_robot, d1_robot, (R, t)), priors_for_sensors(robot, nu=known.nu, friction=known.friction)),
        CONDITIONS[5]: ((d405, F_robot, d0_robot, d1_robot, pose_off),
                        priors_for_sensors(robot, nu=NU_PRIOR, friction=MU_PRIOR, camera_position_sd_m=HAND_EYE[0], camera_angle_sd_deg=HAND_EYE[1])),
    }
    rows = []
    for condition, ((d, F, d0, d1, pose), priors) in settings.items():
        t0 = time.perf_counter()
        base = {"object": cfg.object_names[0], "seed": c["seed"], "kind": "thesis" if c["object"] in THESIS_OBJECTS else c["object"].split("-")[0],
                "nu_true": c["nu"], "friction_true": c["friction"], "condition": condition, "E_true_pa": float(row.E_pa)}
        try:
            e = estimate_from_surface(surface, d, F, d0, d1, camera=cam, camera_pose=pose, squeeze=sq, priors=priors)
        except (ValueError, RuntimeError) as exc:
            rows.append({**base, "failed": str(exc)[:300], "seconds": time.perf_counter() - t0})
            continue
        rows.append({**base, "E_pa": e.E_pa, "E_low_pa": e.E_low_pa, "E_high_pa": e.E_high_pa, "fit_cost_um": e.fit_cost_m * 1e6,
                     "attempts": e.attempts, "warnings": " | ".join(e.warnings), "seconds": time.perf_counter() - t0, "failed": "",
                     **{f"budget {k} (%)": v for k, v in e.budget.items()}})
    done.write_text(json.dumps(rows))
    return rows


def summary(est: pd.DataFrame) -> pd.DataFrame:
    """Per condition: squeezes, failures, coverage of the 95 % interval, median half-width, error quantiles."""
    out = []
    for condition, x in est.groupby("condition", sort=True):
        ok = x[x.failed.fillna("") == ""]
        err = (ok.E_pa / ok.E_true_pa - 1).abs() * 100
        inside = (ok.E_low_pa <= ok.E_true_pa) & (ok.E_true_pa <= ok.E_high_pa)
        out.append({"condition": condition, "squeezes": len(x), "failed": int(len(x) - len(ok)), "inside 95 % interval (%)": 100 * inside.mean(),
                    "median half-width (%)": float((50 * (ok.E_high_pa - ok.E_low_pa) / ok.E_pa).median()),
                    "median |error| (%)": float(err.median()), "95 % of |error| below (%)": float(np.percentile(err, 95)),
                    "largest |error| (%)": float(err.max()), "median seconds": float(ok.seconds.median())})
    return pd.DataFrame(out)


def main(argv=None):
    from multiprocessing import get_context

    from ymlab.analysis import to_markdown
    from ymlab.runner import git_commit, machine_description

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="two development squeezes, not blind (a check that it runs); results to data/ only")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    data = ROOT / "data" / "studies" / ("physics_route_quick" if args.quick else "physics_route")
    data.mkdir(parents=True, exist_ok=True)
    todo = cases(args.quick)
    t0 = time.perf_counter()
    from tqdm.auto import tqdm

    rows = []
    with get_context("spawn").Pool(args.workers) as pool:
        for r in tqdm(pool.imap_unordered(_run, [(c, data) for c in todo]), total=len(todo), desc="blind squeezes", unit="squeeze"):
            rows += r
    est = pd.DataFrame(rows).sort_values(["condition", "object", "seed"]).reset_index(drop=True)
    table = summary(est)
    results = data if args.quick else HERE / "results"
    results.mkdir(exist_ok=True)
    est.to_csv(results / "estimates.csv", index=False)
    table.to_csv(results / "coverage.csv", index=False)
    (results / "coverage.md").write_text(to_markdown(table.round(2)) + "\n")
    (results / "run.json").write_text(json.dumps({"what": "studies/physics_route/coverage.py" + (" --quick" if args.quick else ""),
                                                 "commit": git_commit(), "machine": machine_description(), "workers": args.workers,
                                                 "wall_seconds": round(time.perf_counter() - t0, 1), "squeezes": len(todo)}, indent=2) + "\n")
    print(to_markdown(table.round(2)))


def _run(arg):
    return run_case(*arg)


if __name__ == "__main__":
    main()
