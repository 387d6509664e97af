"""Command line: ``python -m ymlab <command> …`` over the same functions the notebooks call."""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
from pathlib import Path


def _finite_or_none(x):
    """``x`` with every non-finite float (NaN, ±inf) made None, through dicts and lists: what JSON can hold."""
    if isinstance(x, dict):
        return {k: _finite_or_none(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite_or_none(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _print_json(obj) -> None:
    """One JSON line on stdout; never a bare NaN (not valid JSON): a value that is not finite is printed as null."""
    print(json.dumps(_finite_or_none(obj), allow_nan=False))


def _cmd_objects(args):
    from .objects import write_objects

    for name, path in write_objects(args.out).items():
        print(f"{name}: {path}")


def _mesh(args):
    from .meshes import mesh_for

    return mesh_for(args.object, args.scale, edge_length_r=args.edge_length_r)


def _cmd_mesh(args):
    mesh = _mesh(args)
    if args.out:
        mesh.save(args.out)
    _print_json((mesh.quality()))


def _vec(text: str):
    parts = [float(x) for x in text.split(",")]
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"expected three comma-separated numbers, got {text!r}")
    return parts


def _check_opening(result) -> None:
    """ValueError where the pads had to start wider apart than the gripper opens: the squeeze is not one it can make."""
    from .gripper import GripperGeometry

    opening = GripperGeometry().max_opening_m
    if result.initial_gap_m > opening:
        raise ValueError(f"the object is {result.initial_gap_m * 1e3:.1f} mm wide between the pads along --closing, wider than the gripper "
                         f"opens ({opening * 1e3:.1f} mm): no such squeeze; check --scale, or grasp it across a narrower part")


#: the squeeze, as a share of the object's width between the pads, beyond which a linear solid's force is warned about
LINEAR_STRAIN_LIMIT = 0.10


def _warn_if_strained(result, squeeze_m: float, model: str) -> None:
    """A warning on stderr where the linear model squeezes the object by more than :data:`LINEAR_STRAIN_LIMIT` of its
    width between the pads: small-strain elasticity then misstates the force by more than a few per cent (notebook
    01's Neo-Hookean comparison: 4 % stiffer at 5 %, 9 % at 10 %, 14 % at 15 % strain)."""
    share = squeeze_m / result.initial_gap_m if result.initial_gap_m > 0 else float("inf")
    if model == "linear" and share > LINEAR_STRAIN_LIMIT:
        print(f"warning: the squeeze is {share:.0%} of the object's {result.initial_gap_m * 1e3:.1f} mm between the pads, beyond the "
              f"{LINEAR_STRAIN_LIMIT:.0%} where the linear model's small strains hold: the force is not reliable; squeeze less, "
              "or --model neohookean", file=sys.stderr)


def _warn_if_turned(result, squeeze_m: float, tolerance: float = 0.02) -> None:
    """A warning on stderr where the object turns so far in the pads that the linear model's kinematics misplaces
    it by more than ``tolerance`` of each pad's travel (``FEMSqueezeResult.rotation_error_m``)."""
    error = result.rotation_error_m()
    if error > tolerance * squeeze_m / 2:
        remedies = "give the pads friction or a grasp that does not turn" + ("" if getattr(result.mesh, "order", 1) == 2 else ", or --model neohookean")
        print(f"warning: the object turns by {math.degrees(result.rotation_rad()):.1f} degrees in the pads, which linear kinematics "
              f"follows only to first order (it misplaces the object by up to {error * 1e3:.3g} mm, {error / (squeeze_m / 2):.0%} of each "
              f"pad's travel): the force is not reliable; {remedies}", file=sys.stderr)


#: What ``squeeze --refine 0.002 --extrapolate`` measured against the converged force (studies/convergence, five levels;
#: ``benchmarks/extrapolated_squeeze.py --cases notebook20``): said by its help and by the default mesh's note.
EXTRAPOLATE_SCORE = ("within 2 per cent of the converged for 17 of 22 grasps against the five-level reference of studies/convergence, "
                     "in about 9 s a grasp")


def _cmd_squeeze(args):
    from .fem import Material, squeeze

    if args.plain_mesh and args.refine is None:
        raise ValueError("--plain-mesh goes with --refine (the default fTetWild mesh never follows the pads' outline)")
    if args.extrapolate and (args.refine is None or args.plain_mesh or args.contact != "node"):
        raise ValueError("--extrapolate goes with --refine, on meshes that follow the pads' outline (no --plain-mesh), with node contact")
    if args.quadratic and (args.extrapolate or args.model != "linear" or args.contact != "node"):
        raise ValueError("--quadratic squeezes ten-node tetrahedra with --model linear and --contact node, without --extrapolate")
    if args.refine is None:
        mesh = _mesh(args)
        print(f"note: {args.object}: forces on this fTetWild mesh are not mesh-converged (on the thesis's objects its force per "
              f"pascal was 0.82-1.48 x the extrapolated one on the thesis dataset's 200 grasps); --refine 0.002 --extrapolate came {EXTRAPOLATE_SCORE}",
              file=sys.stderr)
    else:
        import numpy as np

        from .grasps import Grasp
        from .objects import load_surface
        from .references import graded_mesh

        if not 0 < args.refine < 0.05:
            raise ValueError(f"--refine must be an element size in (0, 0.05) m, got {args.refine}")
        if args.edge_length_r_given:
            raise ValueError("--refine meshes with gmsh around the grasp; --edge-length-r sets fTetWild's mesh: give one of them")
        grasp = Grasp(np.asarray(args.center, float), np.asarray(args.closing, float), np.asarray(args.approach, float))
        surface = load_surface(args.object, args.scale)
    friction = math.inf if args.friction == "bonded" else float(args.friction)
    if args.extrapolate:
        from .references import extrapolated_squeeze, extrapolation_calibrated

        flags = dict(size_near_m="--refine", squeeze_m="--squeeze", nu="--nu", friction="--friction", model="--model")
        off = extrapolation_calibrated(size_near_m=args.refine, squeeze_m=args.squeeze, nu=args.nu, friction=friction, model=args.model)
        if off:
            print(f"note: the extrapolation's fixed order was measured at --refine 0.002, --squeeze 0.003, --nu 0.3, --friction 0.7, "
                  f"--model linear; here {', '.join(flags[name] for name in off)} differ, so a third, finer mesh measures the order "
                  "instead (slower)", file=sys.stderr)
        e = extrapolated_squeeze(surface, grasp, args.squeeze, Material(args.E, args.nu, args.model), size_near_m=args.refine,
                                 friction=friction, n_steps=args.steps, levels=3 if off else 2)
        r = e.finer
        _check_opening(r)
        _warn_if_strained(r, args.squeeze, args.model)
        _warn_if_turned(r, args.squeeze)
        _print_json({"force_n": e.force_n if e.reliable else None, "levels": {"size_near_m": e.sizes_m, "force_n": e.forces_n, "n_tets": e.n_tets,
                                                                              "seconds": [round(t, 4) for t in e.seconds]},
                     "order": e.order, "calibrated": not off, "converged": e.reliable, "initial_gap_m": r.initial_gap_m,
                     "final_gap_m": r.steps[-1].gap_m, "rotation_rad": r.rotation_rad(), "seconds": round(sum(e.seconds), 4)})
        if not e.reliable:
            print(f"warning: the three levels' forces {', '.join(f'{f:.5g}' for f in e.forces_n)} N do not converge monotonically at an "
                  "order in [0.5, 4]: no converged force can be vouched for (force_n null); try a finer --refine", file=sys.stderr)
            return 3
        return
    if args.refine is not None:
        mesh = graded_mesh(surface, grasp, args.refine, conform=not args.plain_mesh)
    if args.quadratic:
        mesh = mesh.quadratic()
    r = squeeze(
        mesh, args.center, args.closing, args.approach, args.squeeze, Material(args.E, args.nu, args.model), friction=friction, n_steps=args.steps,
        contact=args.contact,
    )
    _check_opening(r)
    _warn_if_strained(r, args.squeeze, args.model)
    _warn_if_turned(r, args.squeeze)
    _print_json(
        (
            {
                "force_n": r.force_n,
                "pad_forces_n": r.steps[-1].normal_force_n.tolist(),
                "initial_gap_m": r.initial_gap_m,
                "final_gap_m": r.steps[-1].gap_m,
                "contact_nodes": [len(n) for n in r.steps[-1].contact_nodes],
                "n_tets": mesh.n_tets,
                "order": mesh.order,
                "rotation_rad": r.rotation_rad(),
                "seconds": round(r.seconds, 4),
            }
        )
    )


def _cmd_simulate(args):
    from .grasps import load_grasps
    from .objects import is_object_name, make_object
    from .simulation import SimObject, SqueezeConfig, simulate_sample

    grasps = load_grasps(args.grasps)
    if not 0 <= args.index < len(grasps):
        raise ValueError(f"{args.grasps}: grasp index {args.index} out of range (the file holds {len(grasps)})")
    if args.object is None:
        if not is_object_name(grasps.object_name):
            raise ValueError(f"{args.grasps}: grasps of {grasps.object_name!r}, not a built-in object; give its mesh with --object")
        grasps.check_surface(make_object(grasps.object_name), grasps.object_name)
        obj = SimObject.from_name(grasps.object_name)
    else:
        from .objects import load_surface

        grasps.check_surface(load_surface(args.object, args.scale), args.object)
        obj = SimObject(args.object, _mesh(args))
    r = simulate_sample(obj, grasps[args.index], args.E, args.nu, SqueezeConfig(squeeze_m=args.squeeze), render=not args.no_render)
    if args.out:
        import numpy as np

        np.savez_compressed(args.out, depth_initial_m=r.depth_initial_m, depth_final_m=r.depth_final_m, time_s=r.time_s,
                            force_raw_n=r.force_raw_n, force_filtered_n=r.force_filtered_n, distance_trace_m=r.distance_trace_m)
    _print_json(({"object": r.object_name, "E_pa": r.E_pa, "nu": r.nu, "force_n": r.force_n, "static_force_n": r.static_force_n,
                      "distance_initial_m": r.distance_initial_m, "distance_final_m": r.distance_final_m,
                      "seconds": {k: round(v, 4) for k, v in r.timing_s.items()}}))


def _cmd_grasps(args):
    from .grasps import GraspSamplerConfig, sample_grasps, save_grasps
    from .objects import load_surface, object_key

    surface = load_surface(args.object, args.scale)
    name = object_key(args.object)
    g = sample_grasps(surface, name, GraspSamplerConfig(n_grasps=args.n, mu=args.mu, seed=args.seed))
    out = Path(args.out or f"data/grasps/{name}.h5")
    save_grasps(g, out)
    _print_json(({"object": name, "grasps": len(g), "file": str(out), "tries": g.stats}))


def _given(**values) -> dict:
    """The options the user gave (argparse leaves the others None): the dataclasses' defaults stay the only ones."""
    return {k: v for k, v in values.items() if v is not None}


def generate_config(args):
    """The :class:`ymlab.dataset.DatasetConfig` of ``generate``'s options over the dataclasses' defaults."""
    import dataclasses

    from .dataset import DatasetConfig

    base = DatasetConfig()
    camera = base.squeeze.camera
    if args.image_size is not None:
        camera = dataclasses.replace(camera, width_px=args.image_size, height_px=args.image_size)
    camera = dataclasses.replace(camera, **_given(r_m=args.camera_distance, fovy_deg=args.camera_fov))
    squeeze = dataclasses.replace(base.squeeze, camera=camera, **_given(squeeze_m=args.squeeze, force_noise_n=args.noise,
                                                                                 drive_stiffness_rel_sigma=args.drive_stiffness_sigma))
    lo, hi = base.E_range_pa
    changes = _given(
        objects=tuple(_object_spec(o) for o in args.objects) if args.objects else None, samples_per_object=args.samples_per_object,
        grasps_per_object=args.grasps_per_object, E_distribution=args.E_distribution, nu=args.nu,
        nu_range=tuple(args.nu_range) if args.nu_range else None, grasp_mu=args.grasp_mu, seed=args.seed, mesher=args.mesher,
        contact_size_m=args.contact_size, force_labels=args.force_labels,
    )
    if args.E_min is not None or args.E_max is not None:
        changes["E_range_pa"] = (lo if args.E_min is None else args.E_min, hi if args.E_max is None else args.E_max)
    if args.traces:
        changes["store_traces"] = True
    if args.scale != 1.0:
        changes["object_scale"] = args.scale
    return base.replace(squeeze=squeeze, **changes)


def _object_spec(spec: str) -> str:
    """A built-in object's name as given; a mesh file as an absolute path (the dataset can be resumed anywhere)."""
    from .objects import is_mesh_file

    return str(Path(spec).resolve()) if is_mesh_file(spec) else spec


def _cmd_generate(args):
    from .dataset import generate

    config = generate_config(args)
    index = generate(args.out, config, workers=args.workers, scheduler=args.scheduler, max_shards=args.max_shards)
    if index is None:
        print(f"stopped after {args.max_shards} shards; run again to resume")
    else:
        _print_json(({"samples": len(index), "folder": str(args.out)}))


def _cmd_verify(args):
    from .store import DatasetFolder

    store = DatasetFolder(args.dataset)
    shards = sorted(store.index()["shard"].unique())
    checked = store.verify(shards)
    _print_json(({"folder": str(args.dataset), "shards": len(shards), "checked": checked, "ok": True}))
    if checked < len(shards):
        print(f"warning: {len(shards) - checked} shard(s) have no recorded checksum (written before checksums "
              "were kept); rerun generate on the folder to record them", file=sys.stderr)
        return 3


def _set_fields(pairs) -> dict:
    """{field: value} from ``--set FIELD=VALUE`` pairs, each value read as JSON where it parses (numbers, true/false,
    null, lists), else as a string."""
    out = {}
    for pair in pairs:
        name, sep, value = pair.partition("=")
        if not sep or not name:
            raise ValueError(f"--set: {pair!r} is not FIELD=VALUE")
        try:
            out[name] = json.loads(value)
        except ValueError:
            out[name] = value
    return out


def _cmd_train(args):
    from .training import preset, run_dir, train, train_config_from_json, train_config_with

    changes = {k: v for k, v in {"epochs": args.epochs, "image_size": args.image_size, "split": args.split, "holdout_object": args.holdout_object,
                                 "device": args.device, "seed": args.seed, "split_seed": args.split_seed, "force_noise_n": args.force_noise, "depth_noise_m": args.depth_noise,
                                 "depth_quantum_m": args.depth_quantum, "sensors": args.sensors,
                                 "augment_depth_noise_m": args.augment_depth_noise, "dropout": args.dropout, "folds": args.folds,
                                 "fold": args.fold, "val_fraction": args.val_fraction}.items() if v is not None}
    if args.augment_mirror:
        changes["augment_mirror"] = True
    if args.tactile:
        changes["tactile"] = True
    if args.flush_denormal:
        changes["flush_denormal"] = True
    if args.holdout_object and "," in args.holdout_object:
        changes["holdout_object"] = tuple(args.holdout_object.split(","))
    if args.predict_nu:
        changes["predict_nu"] = True
    if args.test_split or args.folds is not None:
        changes["test_split"] = True
    if args.folds is not None and args.split_seed is None:
        changes["split_seed"] = 0  # one partition for every fold, whatever --seed each fold trains with
    base = train_config_from_json(args.config) if args.config else preset(args.preset)
    config = train_config_with(base.replace(**changes), _set_fields(args.set or []))
    out = args.out or run_dir("data", args.preset, config.split, suffix=f"f{config.fold}of{config.folds}" if config.folds else "")
    r = train(args.dataset, config, out)
    _print_json({"out": str(out), "epochs": len(r.history), "best_epoch": r.best_epoch, "val_p95_pct": float(r.history.val_p95_pct.min()),
                 "seconds": round(r.seconds, 1)})


def _cmd_evaluate(args):
    from .analysis import accuracy_by, accuracy_summary
    from .sensors import sensor_noise
    from .training import evaluate, run_split_rows

    rows = run_split_rows(args.run, args.dataset, args.split)
    own = {k: v for k, v in (("force_sigma_n", args.force_noise), ("depth_sigma_m", args.depth_noise)) if v is not None}
    noise = sensor_noise(args.sensors, args.seed, **own)
    noise = noise if noise.touches_anything else None
    import warnings

    from .training import unfinished_message

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*training is unfinished", category=RuntimeWarning)  # said once, below
        p = evaluate(args.run, args.dataset, rows, noise=noise, split_name=args.split, mirror_average=args.mirror_average)
    unfinished = unfinished_message(args.run)
    if args.predictions:
        if Path(args.predictions).is_dir():
            raise ValueError(f"--predictions {args.predictions}: a folder; give the CSV file to write")
        Path(args.predictions).parent.mkdir(parents=True, exist_ok=True)
        p.to_csv(args.predictions, index=False, float_format="%.9g")
    by = {"by": args.by, "groups": accuracy_by(p, args.by)} if args.by else {}
    _print_json({"run": str(args.run), "dataset": str(args.dataset), "split": args.split, "mirror_average": args.mirror_average,
                 "training_finished": unfinished is None, **accuracy_summary(p), **by})
    if unfinished:
        print(f"warning: {unfinished}", file=sys.stderr)
        return 3  # the figures are printed, but not as a success


def _range(values, name):
    if len(values) not in (1, 2):
        raise ValueError(f"--{name}: one value (known) or two (a range LOW HIGH), got {len(values)}")
    return (values[0], values[-1])


def _estimate_physics(args, force):
    from .configs import Priors, SqueezeConfig
    from .estimate import read_depth, read_force
    from .objects import load_surface
    from .physics import estimate_from_surface

    priors = Priors(nu=_range(args.nu, "nu"), friction=_range(args.friction, "friction"), force_gain_sd=args.force_gain_sd,
                    force_offset_sd_n=args.force_offset_sd, distance_sd_m=args.distance_sd, camera_position_sd_m=args.camera_pose_sd[0],
                    camera_angle_sd_deg=args.camera_pose_sd[1])
    depth = read_depth(args.depth_initial, "depth_initial", args.depth_unit)
    sq = SqueezeConfig()
    camera = dataclasses.replace(sq.camera, width_px=depth.shape[1], height_px=depth.shape[0],
                                 **({"r_m": args.camera_distance} if args.camera_distance else {}),
                                 **({"fovy_deg": args.camera_fov} if args.camera_fov else {}))
    sq = dataclasses.replace(sq, camera=camera, **({"approach_gap_m": args.approach_gap} if args.approach_gap is not None else {}))
    pose = None
    if args.camera_pose:
        try:
            raw = json.loads(Path(args.camera_pose).read_text())
            pose = (raw["R"], raw["t"])
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise ValueError(f"--camera-pose: {args.camera_pose} is not a JSON file with \"R\" (3×3) and \"t\" (3, m): {exc}") from None
    surface = load_surface(args.surface, args.scale)
    F = read_force(force, args.rate)
    r = estimate_from_surface(surface, depth, F, args.distance_initial, args.distance, camera=camera, camera_pose=pose, squeeze=sq, priors=priors)
    return {**r.to_dict(), "surface": args.surface}


def _cmd_estimate(args):
    from .estimate import estimate

    force = args.force
    try:
        force = float(force)
    except ValueError:
        pass
    if args.surface and args.model:
        raise ValueError("estimate: give --surface (the physics route) or --model (a trained network), not both")
    if not (args.surface or args.model):
        raise ValueError("estimate: give --surface FILE (the object's surface: the physics route, no training needed) or --model FOLDER "
                         "(a network trained with `python -m ymlab train`)")
    if args.surface:
        r = _estimate_physics(args, force)
        _print_json(r)
        for w in r["warnings"]:
            print(f"warning: {w}", file=sys.stderr)
        return 3 if r["warnings"] else 0
    if not args.depth_final:
        raise ValueError("estimate: --model needs --depth-final too (the network reads the image pair)")
    r = estimate(args.model if len(args.model) > 1 else args.model[0], args.depth_initial, args.depth_final, force, args.distance,
                 args.distance_initial, rate_hz=args.rate, camera_r_m=args.camera_distance, camera_fovy_deg=args.camera_fov,
                 squeeze_m=args.squeeze, approach_gap_m=args.approach_gap, depth_unit_m=args.depth_unit, mirror_average=args.mirror_average,
                 tactile=args.tactile)
    _print_json((r))
    for w in r["warnings"]:
        print(f"warning: {w}", file=sys.stderr)
    return 3 if r["warnings"] else 0  # an estimate outside the training data is printed, but not as a success


def _cmd_notebooks(args):
    from .runner import ROOT, part_notebooks, run_notebooks, study_notebooks

    quick = args.quick or os.environ.get("QUICK", "") not in ("", "0")
    out = args.out or ("runs/quick" if quick else "runs/full")
    if args.study:
        only = study_notebooks(args.study)
        if not only:
            raise ValueError(f"studies/{args.study} has no notebooks; its README.md says how to run it")
    else:
        only = args.only if args.only else (None if args.part == "all" else part_notebooks(args.part))
    name = args.study or ("-".join(args.only) if args.only else args.part)
    chosen = f"--study {args.study}" if args.study else ("--only " + " ".join(args.only) if args.only else "--part " + args.part)
    what = f"python -m ymlab notebooks {chosen}{' --quick' if quick else ''}"
    # a full run records itself beside the figures it made (after every notebook); a quick run in its own folder
    where = Path(out) / "run_record.json" if quick else ROOT / "figures" / "00_runs" / f"{name}.json"
    summary = run_notebooks(out, quick=quick, only=only, record=(where, what))
    print(f"{sum(v['seconds'] for v in summary.values()):.0f} s of notebooks; recorded in {where}")


def build_parser() -> argparse.ArgumentParser:
    """The command line's parser: one sub-command per pipeline stage."""
    from .fem import CONTACTS

    ap = argparse.ArgumentParser(prog="python -m ymlab", description=__doc__)
    ap.add_argument("--debug", action="store_true", help="show the traceback of an error")
    sub = ap.add_subparsers(dest="command", required=True)

    p = sub.add_parser("objects", help="write the four synthetic objects as .obj files")
    p.add_argument("--out", default="data/objects")
    p.set_defaults(func=_cmd_objects)

    def object_args(p):
        p.add_argument("object", help="banana, lemon, orange, rectangle, a family member (e.g. tube-7), or a mesh file (.obj/.stl)")
        p.add_argument("--scale", type=float, default=1.0, help="multiply a file's coordinates to get metres")
        p.add_argument("--edge-length-r", type=float, default=None, help="fTetWild edge length / bbox diagonal")

    p = sub.add_parser("mesh", help="tetrahedralise an object and print its quality")
    object_args(p)
    p.add_argument("--out", help="save the mesh (.npz)")
    p.set_defaults(func=_cmd_mesh)

    p = sub.add_parser("squeeze", help="FEM squeeze of an object between the two pads")
    object_args(p)
    p.add_argument("--center", type=_vec, default=[0, 0, 0], help="grasp centre x,y,z (m)")
    p.add_argument("--closing", type=_vec, default=[0, 1, 0], help="closing direction x,y,z")
    p.add_argument("--approach", type=_vec, default=[0, 0, 1], help="approach direction x,y,z")
    p.add_argument("--squeeze", type=float, default=0.004, help="total squeeze (m)")
    p.add_argument("--E", type=float, default=1e5, help="Young's modulus (Pa)")
    p.add_argument("--nu", type=float, default=0.3, help="Poisson's ratio")
    p.add_argument("--model", default="linear", choices=["linear", "neohookean"])
    p.add_argument("--friction", default="0.7", help="Coulomb coefficient, or 'bonded'")
    p.add_argument("--steps", type=int, default=20, help="load steps")
    p.add_argument("--refine", type=float, default=None, metavar="SIZE_M",
                   help="mesh with gmsh, SIZE_M (m) under the pads' footprint, graded to 3 x SIZE_M: e.g. 0.0014 gives forces about 8 "
                        "per cent above the converged (studies/convergence), where the default fTetWild mesh gives 10-35 %%; "
                        "the mesh follows the pads' outline (studies/convergence) unless --plain-mesh")
    p.add_argument("--plain-mesh", action="store_true", help="with --refine: a graded mesh that ignores where the pads end")
    p.add_argument("--extrapolate", action="store_true",
                   help="with --refine: squeeze on two outline-following meshes, SIZE_M and SIZE_M/sqrt(2), and extrapolate the force "
                        "with the order measured at 0.002, a 0.003 squeeze, nu 0.3, friction 0.7, linear (there it came "
                        f"{EXTRAPOLATE_SCORE}; 19 of 22 against the fixed-order 0.71 + 0.5 mm pair); "
                        "under other conditions a third mesh, SIZE_M/2, and the order the three show (calibrated false; "
                        "force_n null and exit 3 where they do not converge); force_n is the extrapolated force, levels the meshes'")
    p.add_argument("--contact", default="node", choices=list(CONTACTS),
                   help="node: the surface nodes inside the pads' rectangle; mortar: weighted gaps over the exact rectangle")
    p.add_argument("--quadratic", action="store_true",
                   help="ten-node tetrahedra on the same mesh (linear model, node contact): curved contacts' forces come out a few "
                        "per cent below the converged where linear ones are 10-30 %% above, flat pads' up to 15 %% below; slower (README)")
    p.set_defaults(func=_cmd_squeeze)

    p = sub.add_parser("grasps", help="sample antipodal grasps on an object and write them to HDF5")
    p.add_argument("object", help="banana, lemon, orange, rectangle, a family member (e.g. tube-7), or a mesh file")
    p.add_argument("--scale", type=float, default=1.0)
    p.add_argument("-n", type=int, default=50, help="number of grasps")
    p.add_argument("--mu", type=float, default=0.01, help="the sampler's friction coefficient")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", help="grasp file (default data/grasps/<object>.h5)")
    p.set_defaults(func=_cmd_grasps)

    p = sub.add_parser("simulate", help="one squeeze sample in SAPIEN at a grasp from a grasp file")
    p.add_argument("grasps", help="grasp file (.h5) written by `grasps`")
    p.add_argument("--index", type=int, default=0, help="which grasp of the file")
    p.add_argument("--object", help="mesh file, when the grasps are not on one of the four objects")
    p.add_argument("--scale", type=float, default=1.0)
    p.add_argument("--edge-length-r", type=float, default=None)
    p.add_argument("--E", type=float, default=1e5, help="Young's modulus (Pa)")
    p.add_argument("--nu", type=float, default=0.3, help="Poisson's ratio")
    p.add_argument("--squeeze", type=float, default=0.003, help="squeeze (m)")
    p.add_argument("--no-render", action="store_true", help="PhysX only, no depth images")
    p.add_argument("--out", help="save images and traces (.npz)")
    p.set_defaults(func=_cmd_simulate)

    from .dataset import FORCE_LABELS, DatasetConfig
    from .configs import MESHERS
    from .objects import FAMILY_KINDS

    d = DatasetConfig()  # generate's defaults are the dataclass's: shown here, never written twice
    p = sub.add_parser("generate", help="generate (or resume) a dataset of squeeze samples")
    p.add_argument("out", help="dataset folder")
    p.add_argument("--scale", type=float, default=1.0, help="factor to metres of objects given as mesh files (1e-3: millimetres)")
    p.add_argument("--objects", nargs="+", help="mesh files (.obj, .stl, .ply, .off; they go by their stem), the thesis's objects and/or family members '<kind>-<seed>' "
                   f"(kind: {', '.join(FAMILY_KINDS)}); default {' '.join(d.objects)}")
    p.add_argument("--samples-per-object", type=int, help=f"default {d.samples_per_object}")
    p.add_argument("--grasps-per-object", type=int, help=f"default {d.grasps_per_object}")
    p.add_argument("--E-min", type=float, help=f"Pa; default {d.E_range_pa[0]:g}")
    p.add_argument("--E-max", type=float, help=f"Pa; default {d.E_range_pa[1]:g}")
    p.add_argument("--E-distribution", choices=["uniform", "loguniform"], help=f"default {d.E_distribution}")
    p.add_argument("--nu", type=float, help=f"Poisson's ratio; default {d.nu}")
    p.add_argument("--nu-range", type=float, nargs=2, metavar=("LOW", "HIGH"), help="draw ν uniformly per sample instead")
    p.add_argument("--grasp-mu", type=float, help=f"grasp sampler friction coefficient; default {d.grasp_mu} (the thesis's)")
    p.add_argument("--mesher", choices=MESHERS, help=f"mesher of curved objects; default {d.mesher} (gmsh: 10-20 x faster, finer)")
    p.add_argument("--contact-size", type=float, metavar="SIZE_M",
                   help="remesh each object with gmsh at this element size (m) around every grasp's contacts, after sampling the "
                        "grasps on the mesher's mesh: an independent, finer reference of the same grasps; default none")
    p.add_argument("--force-labels", choices=FORCE_LABELS,
                   help="extrapolated: scale each grasp's forces to the two-mesh extrapolation towards the converged mesh "
                        f"(squeeze --extrapolate; about 12 s per grasp, fixed --nu only); default {d.force_labels} (the dataset's mesh)")
    p.add_argument("--squeeze", type=float, help=f"m; default {d.squeeze.squeeze_m}")
    p.add_argument("--noise", type=float, help=f"force-sensor noise sigma (N); default {d.squeeze.force_noise_n}")
    p.add_argument("--drive-stiffness-sigma", type=float, metavar="REL_SIGMA",
                   help=f"relative sigma of the drives' stiffness, drawn per squeeze (0.1: +-10 %%); default {d.squeeze.drive_stiffness_rel_sigma}")
    p.add_argument("--image-size", type=int, help=f"depth image side (pixels); default {d.squeeze.camera.width_px}")
    p.add_argument("--camera-distance", type=float, help=f"m from the contact; default {d.squeeze.camera.r_m} (the thesis's; below a "
                   "D405's 7 cm minimum range: 0.15-0.3 m is what real cameras support)")
    p.add_argument("--camera-fov", type=float, help=f"vertical field of view (degrees); default {d.squeeze.camera.fovy_deg}")
    p.add_argument("--traces", action="store_true", help="also store force and distance traces")
    p.add_argument("--seed", type=int, help=f"default {d.seed}")
    p.add_argument("--workers", type=int, default=None, help="local processes (default: all cores)")
    p.add_argument("--scheduler", help="a Dask scheduler address, to run on a cluster instead")
    p.add_argument("--max-shards", type=int, default=None, help="stop after this many new shards")
    p.set_defaults(func=_cmd_generate)

    p = sub.add_parser("verify", help="check every shard of a dataset against the checksum recorded when it was written")
    p.add_argument("dataset", help="dataset folder written by `generate`")
    p.set_defaults(func=_cmd_verify)

    p = sub.add_parser("train", help="train the Siamese regressor on a dataset (resumable)")
    p.add_argument("dataset", help="dataset folder written by `generate`")
    p.add_argument("--preset", default="cpu", choices=["cpu", "thesis"])
    p.add_argument("--epochs", type=int)
    p.add_argument("--image-size", type=int)
    p.add_argument("--split", choices=["sample", "grasp", "object"])
    p.add_argument("--holdout-object", help="object(s) to hold out for --split object (comma-separated)")
    p.add_argument("--predict-nu", action="store_true", help="predict Poisson's ratio too")
    p.add_argument("--force-noise", type=float, help="training-time force noise sigma (N), at least the dataset's")
    p.add_argument("--depth-noise", type=float, help="training-time depth noise sigma (m)")
    p.add_argument("--depth-quantum", type=float, help="training-time depth step (m)")
    p.add_argument("--augment-depth-noise", type=float, metavar="SIGMA_M",
                   help="augmentation: depth noise sigma (m) on the network's input pixels, drawn afresh every epoch (training only)")
    p.add_argument("--augment-mirror", action="store_true", help="augmentation: flip each training image pair left-right and top-bottom at random (mirrored scenes)")
    p.add_argument("--tactile", action="store_true", help="give the network each pad's tactile gap map too (ymlab.tactile: an idealised gel sensor)")
    p.add_argument("--dropout", type=float, help="probability of zeroing each image feature while training (default 0)")
    p.add_argument("--flush-denormal", action="store_true", help="flush subnormal floats to zero while training (faster on a CPU where they arise, e.g. with weight decay)")
    p.add_argument("--device", help="cpu, cuda, or auto (default)")
    p.add_argument("--seed", type=int)
    p.add_argument("--split-seed", type=int, help="seed of the split where it differs from --seed (an ensemble's members on one split); default: --seed")
    p.add_argument("--sensors", help="a named training-time sensor model (ideal, robot, robot_close, d405, encoder: ymlab.sensors.SENSOR_PRESETS)")
    p.add_argument("--test-split", action="store_true", help="hold out a test set too (train/validation/test; see dataset.split_three)")
    p.add_argument("--folds", type=int, help="cross-validation by --split: this many folds, --fold the test one, the next validation (dataset.split_folds); "
                   "the partition is drawn with --split-seed (default 0 with --folds), the same for every fold")
    p.add_argument("--fold", type=int, help="with --folds: which fold (0 … folds-1) is the test set; default 0")
    p.add_argument("--val-fraction", type=float, help="share of the split's units (samples, grasps or objects) for validation, and with "
                   "--test-split as much again for test; default 0.2 (studies/new_grasps at full scale: 0.2; studies/new_shapes: 0.1, the 80/10/10 split of the objects never seen)")
    p.add_argument("--config", metavar="JSON", help="start from an earlier run's configuration (its config.json) instead of --preset: the "
                   "options above and --set change it; what reproduces a notebook's or study's run")
    p.add_argument("--set", action="append", metavar="FIELD=VALUE", help="any field of ymlab.training.TrainConfig (repeatable; the value read "
                   "as JSON where it parses), e.g. --set lr=5e-4 --set weight_decay=1e-3")
    p.add_argument("--out", help="training folder (default data/training/<preset>_<split>)")
    p.set_defaults(func=_cmd_train)

    p = sub.add_parser("evaluate", help="accuracy of a trained run on a dataset: Table 5.1 quantiles and within-factor shares")
    p.add_argument("run", help="training folder (data/training/<preset>_<split>)")
    p.add_argument("dataset", help="dataset folder; the run's own for --split train/validation/test")
    p.add_argument("--split", default="all", choices=["all", "train", "validation", "test"],
                   help="rows to evaluate (default all; test needs a run trained with a test split)")
    p.add_argument("--force-noise", type=float, help="test-time force noise sigma (N) added to the recorded forces")
    p.add_argument("--depth-noise", type=float, help="test-time depth noise sigma (m)")
    p.add_argument("--sensors", default="ideal", help="a named sensor model at test time (ideal, robot, robot_close, d405, encoder: ymlab.sensors.SENSOR_PRESETS)")
    p.add_argument("--seed", type=int, default=0, help="seed of the test-time noise")
    p.add_argument("--mirror-average", action="store_true", help="average each estimate over the four mirrored views of its image pair")
    p.add_argument("--by", choices=["object", "kind", "grasp"], help="also the same figures and the median signed error per object, "
                   "per kind (a family member's prefix) or per grasp, under \"groups\"")
    p.add_argument("--predictions", metavar="CSV", help="write every row's estimate (the predictions table) to this CSV")
    p.set_defaults(func=_cmd_evaluate)

    p = sub.add_parser("estimate", help="estimate E from your own measurements: from the object's surface (the physics route, with a "
                       "95 %% interval) or with a trained model")
    p.add_argument("--surface", help="the object's closed surface (.obj/.stl, or a built-in object's name): the physics route "
                   "(ymlab.physics.estimate_from_surface)")
    p.add_argument("--scale", type=float, default=1.0, help="with --surface: multiply the file's coordinates to get metres")
    p.add_argument("--model", nargs="+", help="instead of --surface: a training folder (data/training/<preset>_<split>), or several: an "
                   "ensemble (e.g. seeds), whose spread is reported as E_spread_rel")
    p.add_argument("--depth-initial", required=True, help="16-bit PNG (--depth-unit m per count) or .npy (m)")
    p.add_argument("--depth-final", help="16-bit PNG (--depth-unit m per count) or .npy (m); needed by --model")
    from .estimate import PNG_DEPTH_UNIT_M  # light: numpy and the force filter

    p.add_argument("--depth-unit", type=float, default=PNG_DEPTH_UNIT_M, help="m per count of the depth PNGs; default 0.001 (mm; 1e-4 keeps a "
                   "close-range camera's sub-millimetre depth)")
    p.add_argument("--force", required=True, help="N, or a CSV trace with a header: time_s (optional; else --rate), and force_n or pad0_n/pad1_n (N)")
    p.add_argument("--distance", type=float, required=True, help="final distance between the pads (m)")
    p.add_argument("--distance-initial", type=float, required=True, help="initial distance between the pads (m)")
    p.add_argument("--rate", type=float, help="sampling rate of a force CSV without a time_s column (Hz)")
    for flag, what in (("--camera-distance", "camera distance to the contact (m)"), ("--camera-fov", "camera vertical field of view (deg)"),
                       ("--squeeze", "commanded squeeze (m)"), ("--approach-gap", "pad-to-contact gap before the squeeze (m)")):
        p.add_argument(flag, type=float, help=f"the measurement's {what}: checked against the model's (optional)")
    p.add_argument("--mirror-average", action="store_true", help="average each model's estimate over the four mirrored views of the image pair "
                   "(for models trained with --augment-mirror)")
    p.add_argument("--tactile", help="for models trained with --tactile: a .npy of the two pads' gap maps before the squeeze (m), shape "
                   "(2, rows, columns) on ymlab.tactile's grid, NaN where the sensor sees nothing")
    from .configs import Priors

    d = Priors()
    p.add_argument("--camera-pose", help="with --surface: a JSON file {\"R\": 3×3, \"t\": [m, m, m]}, the camera's pose in grasp coordinates "
                   "from your hand-eye calibration (default: mounted as in the simulation, ymlab.physics.default_camera_pose)")
    p.add_argument("--nu", type=float, nargs="+", default=list(d.nu), metavar="NU", help="with --surface: Poisson's ratio, one value "
                   f"(known) or a range LOW HIGH (uniform); default {d.nu[0]} {d.nu[1]}")
    p.add_argument("--friction", type=float, nargs="+", default=list(d.friction), metavar="MU", help="with --surface: the pads' Coulomb "
                   f"friction, one value or a range LOW HIGH; default {d.friction[0]} {d.friction[1]}")
    p.add_argument("--force-gain-sd", type=float, default=d.force_gain_sd, help=f"with --surface: the force sensor's gain error σ (relative; default {d.force_gain_sd})")
    p.add_argument("--force-offset-sd", type=float, default=d.force_offset_sd_n, help=f"with --surface: its offset σ (N; default {d.force_offset_sd_n})")
    p.add_argument("--distance-sd", type=float, default=d.distance_sd_m, help=f"with --surface: the encoder's σ per reading (m; default {d.distance_sd_m})")
    p.add_argument("--camera-pose-sd", type=float, nargs=2, default=[d.camera_position_sd_m, d.camera_angle_sd_deg], metavar=("M", "DEG"),
                   help="with --surface: the hand-eye calibration's σ per axis, position (m) and angle (degrees); default 0 0 (known)")
    p.set_defaults(func=_cmd_estimate)

    p = sub.add_parser("notebooks", help="run the numbered notebooks in order with papermill")
    p.add_argument("--quick", action="store_true", help="small parameters (also: QUICK=1)")
    p.add_argument("--out", help="folder for the executed notebooks (default runs/full or runs/quick)")
    p.add_argument("--only", nargs="*", help="notebook stems or numbers to run")
    p.add_argument("--part", default="all", choices=["thesis", "beyond", "studies", "all"],
                   help="thesis: 01-07 (the thesis chapter by chapter); beyond: 08 and 27; studies: 09-26 (they read what 01-08 made); default all")
    p.add_argument("--study", help="one study's notebooks (a folder of studies/, e.g. convergence)")
    p.set_defaults(func=_cmd_notebooks)

    return ap


def main(argv=None):
    args = build_parser().parse_args(argv)
    args.edge_length_r_given = getattr(args, "edge_length_r", None) is not None
    if getattr(args, "edge_length_r", "unset") is None:
        from .meshes import DEFAULT_EDGE_LENGTH_R

        args.edge_length_r = DEFAULT_EDGE_LENGTH_R
    try:
        code = args.func(args)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 - every error is one line naming its input; --debug shows the traceback
        if args.debug:
            raise
        kind = "" if isinstance(exc, (ValueError, FileNotFoundError)) else f"{type(exc).__name__}: "
        print(f"error: {kind}{exc}".rstrip(), file=sys.stderr)
        return 2
    return code or 0


if __name__ == "__main__":
    sys.exit(main())
