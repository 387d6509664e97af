"""The command line: every bad input is one line naming it, exit code 2, nothing written; --debug shows the traceback."""
import json
import math
import subprocess
import sys

import pytest
import trimesh

from ymlab.__main__ import main
from ymlab.dataset import DatasetConfig
from ymlab.simulation import CameraConfig, SqueezeConfig
from ymlab.training import TrainConfig


def cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "ymlab", *args], capture_output=True, text=True, cwd=cwd, timeout=300)


@pytest.mark.parametrize("args, match", [
    (("generate", "{tmp}/ds", "--image-size", "0"), "camera width_px must be a whole number of pixels"),
    (("generate", "{tmp}/ds", "--noise", "nan"), "force_noise_n must be a finite standard deviation"),
    (("generate", "{tmp}/ds", "--E-max", "nan"), "E range must satisfy"),
    (("generate", "{tmp}/ds", "--nu", "nan"), "Poisson's ratio must lie in"),
    (("squeeze", "rectangle", "--nu", "0.4999999"), None),
])
def test_bad_options_fail_in_one_line_and_write_nothing(tmp_path, args, match):
    r = cli(*(a.format(tmp=tmp_path) for a in args))
    lines = r.stderr.strip().splitlines()
    if match is None:  # whatever the cause, no traceback: one line naming it
        assert r.returncode in (0, 2) and not any("Traceback" in line for line in lines)
        return
    assert r.returncode == 2 and len(lines) == 1 and lines[0].startswith("error: ") and match in lines[0], r.stderr
    assert not (tmp_path / "ds").exists()  # the configuration is checked before anything is written


def test_debug_shows_the_traceback(tmp_path):
    r = cli("--debug", "generate", str(tmp_path / "ds"), "--image-size", "0")
    assert r.returncode != 0 and "Traceback" in r.stderr and "width_px" in r.stderr


@pytest.mark.parametrize("make, match", [
    (lambda: CameraConfig(width_px=0), "width_px"),
    (lambda: CameraConfig(fovy_deg=math.nan), "fovy_deg"),
    (lambda: CameraConfig(near_m=0.5, far_m=0.1), "near < far"),
    (lambda: SqueezeConfig(force_noise_n=math.nan), "force_noise_n"),
    (lambda: SqueezeConfig(timestep_s=math.nan), "timestep_s"),
    (lambda: SqueezeConfig(friction=math.nan), "friction"),
    (lambda: DatasetConfig(E_range_pa=(2e4, math.nan)), "E range"),
    (lambda: TrainConfig(lr=math.nan), "lr must be positive"),
    (lambda: TrainConfig(epochs=0), "epochs must be a positive whole number"),
    (lambda: TrainConfig(val_fraction=math.nan), "val_fraction"),
    (lambda: TrainConfig(force_noise_n=math.nan), "force noise"),
])
def test_configurations_refuse_nan_and_nonsense_when_made(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_grasps_record_their_surface_and_refuse_another(tmp_path):
    import trimesh

    import ymlab
    from ymlab.grasps import GraspSamplerConfig, load_grasps, sample_grasps, save_grasps

    box = ymlab.make_object("rectangle")
    path = save_grasps(sample_grasps(box, "rectangle", GraspSamplerConfig(n_grasps=2, seed=1)), tmp_path / "rect.h5")
    grasps = load_grasps(path)
    grasps.check_surface(box)  # the surface they were sampled on
    other = trimesh.creation.box(extents=(0.09, 0.05, 0.03))
    with pytest.raises(ValueError, match="sampled on another surface"):
        grasps.check_surface(other, "other.stl")
    other.export(tmp_path / "other.stl")
    r = cli("simulate", str(path), "--object", str(tmp_path / "other.stl"), "--no-render")
    assert r.returncode == 2 and "sampled on another surface than" in r.stderr, r.stderr


@pytest.mark.slow
def test_squeeze_refined_around_the_grasp_gives_a_lower_force_than_the_dataset_mesh(tmp_path):
    """The dataset's fTetWild mesh overstates the force (notebook 02); a gmsh mesh graded around the grasp's
    contacts, finer under the footprint, gives less, and a bad element size is one line."""
    import json

    args = ("squeeze", "orange", "--closing", "0,0,1", "--approach", "1,0,0", "--squeeze", "0.003")
    default_run, refined_run = cli(*args), cli(*args, "--refine", "0.0015")
    default, refined = json.loads(default_run.stdout), json.loads(refined_run.stdout)
    # the default mesh's force says on stderr that it is not converged and names the route that is; a refined one does not
    assert "not mesh-converged" in default_run.stderr and "--refine 0.002 --extrapolate" in default_run.stderr
    assert "not mesh-converged" not in refined_run.stderr
    assert refined["n_tets"] > default["n_tets"] and min(refined["contact_nodes"]) > 2 * max(default["contact_nodes"])
    assert 0.6 < refined["force_n"] / default["force_n"] < 0.95  # measured: 0.86
    # the refined mesh follows the pads' outline: a plain graded mesh's nodes stop short of it and press less
    plain = json.loads(cli(*args, "--refine", "0.0015", "--plain-mesh").stdout)
    assert 0.9 < plain["force_n"] / refined["force_n"] < 0.995  # measured: 0.974
    mortar = json.loads(cli(*args, "--refine", "0.0015", "--contact", "mortar").stdout)
    assert mortar["force_n"] == pytest.approx(refined["force_n"], rel=0.01)  # measured: 0.1 % apart
    alone = cli(*args, "--plain-mesh")
    assert alone.returncode == 2 and "--plain-mesh goes with --refine" in alone.stderr
    # off the order's calibration (--refine 0.003, not 0.002): three outline-following meshes, 3, 2.12 and 1.5 mm, and the
    # force extrapolated with the order they show, or none where they do not converge
    from ymlab.references import richardson

    run = cli(*args, "--refine", "0.003", "--extrapolate")
    ext = json.loads(run.stdout)
    assert not ext["calibrated"] and "here --refine differ" in run.stderr and "a third, finer mesh" in run.stderr  # measured at 0.002
    sizes, forces = ext["levels"]["size_near_m"], ext["levels"]["force_n"]
    assert sizes == pytest.approx([0.003, 0.003 / 2 ** 0.5, 0.0015]) and forces[0] > forces[1] > forces[2]  # converging from above
    three = richardson(sizes, forces)
    if three.reliable:
        assert run.returncode == 0 and ext["converged"] and ext["order"] == pytest.approx(three.order, rel=1e-9)
        assert ext["force_n"] == pytest.approx(three.value, rel=1e-12) and ext["force_n"] < forces[2]
        assert 0.85 < ext["force_n"] / refined["force_n"] < 0.99  # below the 1.5 mm graded mesh's force
    else:
        assert run.returncode == 3 and ext["force_n"] is None and "no converged force" in run.stderr
    for extra in ((), ("--refine", "0.003", "--plain-mesh"), ("--refine", "0.003", "--contact", "mortar")):
        bad = cli(*args, *extra, "--extrapolate")
        assert bad.returncode == 2 and "--extrapolate goes with --refine" in bad.stderr
    bad = cli(*args, "--refine", "0.2")
    assert bad.returncode == 2 and "--refine must be an element size" in bad.stderr
    both = cli(*args, "--refine", "0.0015", "--edge-length-r", "0.1")
    assert both.returncode == 2 and "give one of them" in both.stderr


@pytest.mark.slow
def test_squeeze_quadratic_lowers_the_force_on_the_same_mesh_towards_the_extrapolated():
    """--quadratic: ten-node tetrahedra on the same outline-following mesh press less than linear ones (the
    linear elements' excess stiffness), near the two-mesh extrapolation; other models and contacts are refused."""
    import json

    args = ("squeeze", "orange", "--closing", "0,0,1", "--approach", "1,0,0", "--squeeze", "0.003", "--refine", "0.003")
    linear = json.loads(cli(*args).stdout)
    quadratic = json.loads(cli(*args, "--quadratic").stdout)
    extrapolated = json.loads(cli(*args, "--extrapolate").stdout)
    assert (linear["order"], quadratic["order"]) == (1, 2) and quadratic["n_tets"] == linear["n_tets"]
    assert min(quadratic["contact_nodes"]) > 3 * max(linear["contact_nodes"])  # the edge nodes touch too (measured: 101 against 27)
    assert 0.8 < quadratic["force_n"] / linear["force_n"] < 0.95  # measured: 0.895
    assert quadratic["force_n"] == pytest.approx(extrapolated["force_n"], rel=0.1)  # measured: 1.052 x the extrapolated
    for extra in (("--model", "neohookean"), ("--contact", "mortar"), ("--extrapolate",)):
        bad = cli(*args, "--quadratic", *extra)
        assert bad.returncode == 2 and "--quadratic squeezes ten-node tetrahedra" in bad.stderr, bad.stderr


def test_squeeze_warns_where_the_object_turns_beyond_linear_kinematics():
    """The rectangle squeezed across its 5 cm side with the pads turned 10° about the approach, 2 mm: frictionless,
    it turns by about 5° (``rotation_rad`` in the JSON) and a warning on stderr says the force is not reliable;
    with the pads' friction 0.7, or flush, it barely turns and nothing is said."""
    import json

    args = ("squeeze", "rectangle", "--approach", "0,0,1", "--squeeze", "0.002")
    turned = ("--closing", f"{math.sin(math.radians(10))},{math.cos(math.radians(10))},0")
    free, held, flush = cli(*args, *turned, "--friction", "0"), cli(*args, *turned), cli(*args, "--closing", "0,1,0", "--friction", "0")
    assert free.returncode == held.returncode == flush.returncode == 0
    assert json.loads(free.stdout)["rotation_rad"] > 0.05 and "warning: the object turns by" in free.stderr  # measured: 0.086 rad
    for r in (held, flush):
        assert json.loads(r.stdout)["rotation_rad"] < 0.01 and "warning: the object turns by" not in r.stderr  # measured: 0.0023, 0.0007 rad


@pytest.mark.slow
def test_squeeze_extrapolate_measures_the_order_off_its_calibration_and_refuses_what_does_not_converge(tmp_path, capsys):
    """The 25 mm ball, frictionless, 0.6 mm in all: conditions the fixed order was not measured at. Two levels with
    that order once gave 0.977 x Hertz, 8 % below Tatara's first-order finite ball (1.064 x); three levels show an
    order far below the asymptotic range, so the command says no converged force can be vouched for."""
    from ymlab.references import finite_ball_force_ratio, hertz_force_n

    path = tmp_path / "ball.stl"
    trimesh.creation.icosphere(subdivisions=5, radius=0.025).export(path)
    code = main(["squeeze", str(path), "--friction", "0", "--squeeze", "0.0006", "--refine", "0.002", "--extrapolate", "--steps", "1",
                 "--center", "0,0,0", "--closing", "0,0,1", "--approach", "1,0,0"])
    out = capsys.readouterr()
    r = json.loads(out.out)
    ratios = [f / hertz_force_n(1e5, 0.3, 0.025, 0.0003) for f in r["levels"]["force_n"]]
    assert len(ratios) == 3 and r["calibrated"] is False and "a third, finer mesh" in out.err
    assert ratios[0] > ratios[1] > ratios[2] > finite_ball_force_ratio(1e5, 0.3, 0.025, 0.0003)  # from above, still far
    assert code == 3 and r["converged"] is False and r["force_n"] is None and not 0.5 <= r["order"] <= 4
