"""Estimating E from your own measurements with a trained model.

Inputs: the initial and final depth images (a 16-bit PNG, in millimetres unless told otherwise, a ``.npy`` in metres, or an array in
metres; 0 where nothing is seen), the squeeze force (a number in N, or a CSV trace of one or two pads' normal
forces, then filtered as in the simulation), and the distances between the pads at the initial and the final
state (m). Everything is checked first; an error names the input it is about.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .configs import CONVENTION_TOLERANCE, check_conventions  # noqa: F401 - part of estimate's interface
from .forces import ForceFilter, extract_force

PLAUSIBLE_DEPTH_M = (0.005, 2.0)
PLAUSIBLE_FORCE_N = (1e-4, 1e3)
PLAUSIBLE_DISTANCE_M = (1e-3, 0.5)


#: The depth unit of a 16-bit PNG unless told otherwise (m per count): 1 mm, as many depth cameras write. At close
#: range a camera's noise is finer than that (the D405-like model's is 0.025 mm at 5 cm; its step 0.1 mm): write
#: and read such images with ``unit_m=1e-4`` (``--depth-unit 1e-4``), or a .npy in metres.
PNG_DEPTH_UNIT_M = 1e-3


def _check_depth_unit(unit_m: float, name: str = "depth") -> None:
    if not (np.isfinite(unit_m) and 0 < unit_m <= 0.01):
        raise ValueError(f"{name}: the PNG depth unit must lie in (0, 0.01] m per count, got {unit_m}")


def read_depth(source, name: str = "depth", unit_m: float = PNG_DEPTH_UNIT_M) -> np.ndarray:
    """Depth (H, W) float32 in m from a 16-bit PNG (``unit_m`` metres per count), a .npy (m) or an array (m)."""
    _check_depth_unit(unit_m, name)
    if isinstance(source, (str, Path)):
        path = Path(source)
        if not path.is_file():
            raise FileNotFoundError(f"{name}: no such file {path}")
        if path.suffix.lower() == ".png":
            from PIL import Image

            with Image.open(path) as im:
                if im.mode not in ("I;16", "I;16B", "I;16L", "I"):
                    raise ValueError(f"{name}: {path} is a {im.mode} PNG; a depth PNG must be 16-bit ({unit_m:g} m per count)")
                d = np.asarray(im, dtype=np.float64) * unit_m
        elif path.suffix.lower() == ".npy":
            d = np.load(path).astype(np.float64)
        else:
            raise ValueError(f"{name}: {path} must be a 16-bit .png or a .npy (m)")
    else:
        d = np.asarray(source, dtype=np.float64)
    if d.ndim == 3 and d.shape[-1] == 1:
        d = d[..., 0]
    if d.ndim != 2:
        raise ValueError(f"{name}: expected a 2-D depth image, got shape {d.shape}")
    if min(d.shape) < 8:
        raise ValueError(f"{name}: a {d.shape[0]}×{d.shape[1]} depth image; it must be at least 8 pixels a side")
    if not np.isfinite(d).all():
        raise ValueError(f"{name}: contains NaN or infinite values (use 0 for pixels that see nothing)")
    if (d < 0).any():
        raise ValueError(f"{name}: {int((d < 0).sum())} negative depths (down to {d.min():.4g} m); depth is the distance from the camera "
                         "(m), 0 where nothing is seen")
    seen = d[d > 0]
    if seen.size == 0:
        raise ValueError(f"{name}: sees nothing (all zero)")
    lo, hi = PLAUSIBLE_DEPTH_M
    if seen.min() < lo or seen.max() > hi:
        raise ValueError(f"{name}: depths {seen.min():.4g}–{seen.max():.4g} m lie outside the plausible {lo}–{hi} m; wrong unit?")
    return d.astype(np.float32)


def save_depth_png(depth_m: np.ndarray, path, unit_m: float = PNG_DEPTH_UNIT_M) -> Path:
    """Write a depth image (m; 0 where nothing is seen) as a 16-bit PNG of ``unit_m`` metres per count (default
    1 mm, the format of many consumer depth cameras), rounded to that unit; :func:`read_depth` reads it back."""
    from PIL import Image

    _check_depth_unit(unit_m, "save_depth_png")
    d = np.asarray(depth_m, float)
    if d.ndim != 2 or not np.isfinite(d).all() or (d < 0).any() or d.max() / unit_m > 65535:
        raise ValueError(f"a depth image must be a finite, non-negative 2-D array under {65535 * unit_m:g} m ({unit_m:g} m per count)")
    path = Path(path)
    Image.fromarray(np.round(d / unit_m).astype(np.uint16)).save(path)
    return path


#: Columns a force CSV may have (header row required): ``time_s`` (s, optional), and either ``force_n`` (the
#: force, N) or one or both of ``pad0_n``/``pad1_n`` (each pad's normal force, N), in any order.
FORCE_CSV_COLUMNS = ("time_s", "force_n", "pad0_n", "pad1_n")


def read_force_trace(path, rate_hz: float | None = None, name: str = "force") -> tuple[np.ndarray, float]:
    """(trace (T, pads) in N, sampling rate in Hz) of a force CSV with the columns of :data:`FORCE_CSV_COLUMNS`.

    The rate comes from a ``time_s`` column (uniform, strictly increasing) or from ``rate_hz``; given both, they
    must agree to 1 %. Nothing is guessed: a file with other columns, no rate, or a ragged time column is refused
    with the reason."""
    import warnings as _warnings

    path = Path(path)
    try:
        if not path.read_text(errors="replace").strip():
            raise ValueError(f"{name}: {path} is empty; a force CSV has a header and at least 10 rows")
        import io

        text = path.read_text(encoding="utf-8-sig", errors="replace")  # a spreadsheet's byte-order mark is not part of a name
        with _warnings.catch_warnings():
            _warnings.simplefilter("ignore")  # numpy's warnings about empty or ragged input: the checks below say what is wrong
            table = np.genfromtxt(io.StringIO(text), delimiter=",", names=True, deletechars="", autostrip=True)
    except ValueError as exc:
        if str(exc).startswith(f"{name}:"):
            raise
        first = " ".join(str(exc).split("\n")[:2]).strip()  # numpy lists every ragged line: the first says enough
        raise ValueError(f"{name}: {path} is not a readable CSV ({first}…)") from None
    except Exception as exc:
        raise ValueError(f"{name}: {path} is not a readable CSV ({exc})") from exc
    cols = list(table.dtype.names or [])
    unknown = [c for c in cols if c not in FORCE_CSV_COLUMNS]
    if not cols or unknown:
        raise ValueError(f"{name}: {path} has columns {cols}; a force CSV has a header with {FORCE_CSV_COLUMNS[0]} (optional) "
                         f"and force_n, or pad0_n and/or pad1_n (N){f'; unknown: {unknown}' if unknown else ''}")
    forces = [c for c in ("force_n", "pad0_n", "pad1_n") if c in cols]
    if not forces or ("force_n" in forces and len(forces) > 1):
        raise ValueError(f"{name}: {path} needs either force_n or pad0_n/pad1_n, not {forces or 'no force column'}")
    if table.ndim != 1 or len(table) < 10:
        raise ValueError(f"{name}: {path} needs at least 10 rows below its header")
    data = np.column_stack([table[c] for c in forces]).astype(float)
    if not np.isfinite(data).all():
        raise ValueError(f"{name}: {path} contains NaN, empty or non-numeric cells")
    if "time_s" in cols:
        t = np.asarray(table["time_s"], float)
        dt = np.diff(t)
        if not (np.isfinite(t).all() and (dt > 0).all()):
            raise ValueError(f"{name}: {path}: time_s must increase strictly from row to row")
        step = float(np.median(dt))
        if np.abs(dt - step).max() > 0.01 * step:
            raise ValueError(f"{name}: {path}: time_s is not uniformly sampled (steps {dt.min():.3g}–{dt.max():.3g} s); resample it")
        from_time = 1.0 / step
        if rate_hz is not None and abs(rate_hz / from_time - 1) > 0.01:
            raise ValueError(f"{name}: {path}: time_s gives {from_time:.6g} Hz but the rate given is {rate_hz:.6g} Hz")
        rate_hz = from_time
    if rate_hz is None:
        raise ValueError(f"{name}: {path} has no time_s column; give the sampling rate (rate_hz / --rate)")
    if not (np.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"{name}: the sampling rate must be positive, got {rate_hz} Hz")
    return data, float(rate_hz)


def read_force(source, rate_hz: float | None = None, filt: ForceFilter = ForceFilter(), name: str = "force") -> float:
    """The squeeze force (N): a number, or a CSV trace (:func:`read_force_trace`) filtered and averaged as in the
    simulation."""
    if isinstance(source, (int, float, np.floating)) and not isinstance(source, bool):
        f = float(source)
    else:
        path = Path(source)
        if not path.is_file():
            try:
                f = float(str(source))
            except ValueError:
                raise FileNotFoundError(f"{name}: no such file {path}") from None
        else:
            data, rate = read_force_trace(path, rate_hz, name)
            if not filt.cutoff_hz < rate / 2:
                unit = "; is time_s in seconds (not milliseconds)?" if rate < 2 * filt.cutoff_hz and rate * 1000 >= 2 * filt.cutoff_hz else ""
                raise ValueError(f"{name}: {path} is sampled at {rate:.6g} Hz, too slowly for the force filter's {filt.cutoff_hz:g} Hz "
                                 f"cutoff (it needs more than {2 * filt.cutoff_hz:g} Hz){unit}")
            if data.shape[1] == 2 and np.median(data[:, 0]) * np.median(data[:, 1]) < 0:
                raise ValueError(f"{name}: {path}: pad0_n and pad1_n have opposite signs (medians {np.median(data[:, 0]):.4g} and "
                                 f"{np.median(data[:, 1]):.4g} N); give each pad's normal force as a positive compression")
            try:
                f = extract_force(data, rate, filt).force_n
            except ValueError as exc:
                raise ValueError(f"{name}: {path}: {exc} ({len(data)} rows at {rate:.6g} Hz: the filter averages the last "
                                 f"{filt.window_s:g} s)") from None
    lo, hi = PLAUSIBLE_FORCE_N
    if not (np.isfinite(f) and lo <= f <= hi):
        raise ValueError(f"{name}: {f} N lies outside the plausible {lo}–{hi} N")
    return f


def _check_distance(d, name):
    lo, hi = PLAUSIBLE_DISTANCE_M
    d = float(d)
    if not (np.isfinite(d) and lo <= d <= hi):
        raise ValueError(f"{name}: {d} m lies outside the plausible {lo}–{hi} m between the pads")
    return d


def depth_warnings(depth_m: np.ndarray, camera_r_m: float, name: str = "depth_initial") -> list[str]:
    """Warnings for a depth image unlike the camera's view in training: almost nothing seen (< 1 % of the
    pixels), or the median seen depth off the camera distance by more than a factor of two (the camera looks
    at the contact from ``camera_r_m``)."""
    seen = depth_m[depth_m > 0]
    if seen.size < 0.01 * depth_m.size:
        return [f"{name}: only {seen.size} of {depth_m.size} pixels hold a depth; the object is hardly in view"]
    median = float(np.median(seen))
    if not 0.5 * camera_r_m <= median <= 2.0 * camera_r_m:
        return [f"{name}: the median depth {median:.4g} m is far from the {camera_r_m:.4g} m the camera was at in training"]
    return []


def _camera_pixels(model_dir) -> str:
    """``"448²"``: the camera's image size of a training run's dataset, from its conventions (``"square"`` unknown)."""
    from .training import run_conventions

    conv = run_conventions(model_dir)
    w, h = conv.get("image_width_px"), conv.get("image_height_px")
    return f"{w}²" if w and w == h else (f"{w}×{h}" if w and h else "square")


def _read_tactile(source) -> np.ndarray:
    """The pads' tactile gap maps (m) from an array or a ``.npy`` file, refused with the option's name where the file
    is missing or not a plain numeric array."""
    if isinstance(source, (str, Path)):
        path = Path(source)
        if not path.is_file():
            raise FileNotFoundError(f"tactile: no such file {path}")
        try:
            maps = np.load(path, allow_pickle=False)
        except Exception as exc:  # noqa: BLE001 - object arrays, pickles, other formats
            raise ValueError(f"tactile: {path} is not a plain .npy array of gap maps in m ({type(exc).__name__}: {exc})") from None
    else:
        maps = np.asarray(source)
    if maps.dtype.kind not in "fiu":
        raise ValueError(f"tactile: expected numbers (gap maps in m), got an array of dtype {maps.dtype}")
    return maps.astype(float)


def estimate(model_dir, depth_initial, depth_final, force, distance_final_m: float, distance_initial_m: float, rate_hz: float | None = None,
             camera_r_m: float | None = None, camera_fovy_deg: float | None = None, squeeze_m: float | None = None,
             approach_gap_m: float | None = None, depth_unit_m: float = PNG_DEPTH_UNIT_M, mirror_average: bool = False, tactile=None) -> dict:
    """E (Pa) from one squeeze with the best model of a training folder (``data/training/<preset>_<split>``), or
    with several (an ensemble, e.g. the seeds of one configuration): then E is their geometric mean and
    ``E_spread_rel`` the standard deviation of their log E, a lower bound on the uncertainty. ν too where the
    models predict it (else ``"nu": None``). Depth PNGs are read at ``depth_unit_m`` metres per count. With
    ``mirror_average`` each model's output is averaged over the four mirrored views of the image pair
    (:func:`ymlab.model.mirror_average_output`; meant for models trained with the mirror augmentation).
    ``tactile``: for models trained with the pads' tactile maps (``TrainConfig.tactile``), the two pads' gap maps
    in m before the squeeze (an array or a ``.npy`` file of shape (2, rows, columns), on :mod:`ymlab.tactile`'s
    grid; NaN where the sensor sees nothing); refused for other models.

    Declare the measurement's conventions (``camera_r_m``, ``camera_fovy_deg``, ``squeeze_m``,
    ``approach_gap_m``) to have them checked against the model's (:func:`check_conventions`); the result lists the
    model's under ``"conventions"``. ``"warnings"`` (and ``"out_of_distribution": True``) flag inputs unlike the
    training data: force, final distance or squeeze far from the training's (:func:`out_of_training_range`), an
    implied g = F/E (the model's reading of the contact) unlike any training grasp's, a depth image unlike the
    camera's (:func:`depth_warnings`), identical initial and final images, and a model whose training is
    unfinished (:func:`ymlab.training.run_status`: killed or stopped before its last epoch). The same training
    folder given twice is refused (an ensemble of one whose spread would read 0)."""
    import torch

    from .model import mirror_average_output, predict_E, predict_nu
    from .tactile import normalised_maps
    from .training import _resize, load_model, run_conventions, unfinished_message

    dirs = [Path(model_dir)] if isinstance(model_dir, (str, Path)) else [Path(d) for d in model_dir]
    if not dirs:
        raise ValueError("model: give at least one training folder")
    for d in dirs:
        if not (d / "best.pt").is_file() or not (d / "config.json").is_file():
            raise FileNotFoundError(f"model: {d} holds no trained model (best.pt and config.json)")
    d0 = read_depth(depth_initial, "depth_initial", depth_unit_m)
    d1 = read_depth(depth_final, "depth_final", depth_unit_m)
    if d0.shape != d1.shape:
        raise ValueError(f"depth_final: shape {d1.shape} differs from depth_initial's {d0.shape}")
    if d0.shape[0] != d0.shape[1]:
        raise ValueError(f"depth_initial: a {d0.shape[0]}×{d0.shape[1]} image; the model reads square images (its camera's "
                         f"{_camera_pixels(dirs[0])} in training): crop or pad it square, it is never squashed")
    F = read_force(force, rate_hz)
    dist1 = _check_distance(distance_final_m, "distance")
    dist0 = _check_distance(distance_initial_m, "distance_initial")
    if dist1 >= dist0:
        raise ValueError(f"distance: the final distance {dist1} m must be smaller than the initial {dist0} m")
    declared = {"camera_r_m": camera_r_m, "camera_fovy_deg": camera_fovy_deg, "squeeze_m": squeeze_m, "approach_gap_m": approach_gap_m}
    conv = run_conventions(dirs[0])
    for d in dirs:
        other = run_conventions(d)
        if any(abs(other.get(k, v) - v) > 1e-12 for k, v in conv.items() if isinstance(v, (int, float))):
            raise ValueError(f"model: {d} was trained with other conventions than {dirs[0]}; an ensemble needs one camera and squeeze")
        check_conventions(other, declared, str(d))
    Es, nus, warnings = [], [], []
    for d in dirs:  # a model of a killed or stopped training is its best epoch so far: never "in distribution"
        unfinished = unfinished_message(d)
        if unfinished:
            warnings.append(f"model: {unfinished}")
    if len(set(d.resolve() for d in dirs)) < len(dirs):
        raise ValueError("model: the same training folder is given twice; an ensemble's members must be different runs "
                         "(its spread would be understated)")
    maps = None if tactile is None else _read_tactile(tactile)
    if np.array_equal(d0, d1):
        warnings.append("depth_final: identical to depth_initial, so the squeeze deformed nothing the camera sees (the same image twice?)")
    for d in dirs:
        model, norm, cfg = load_model(d)
        if (model.tactile is None) != (maps is None):
            raise ValueError(f"model: {d} was trained with the pads' tactile maps (TrainConfig.tactile): give them (tactile, --tactile)"
                             if maps is None else f"tactile: {d} was trained without tactile maps; leave them out")
        tac = None if maps is None else torch.from_numpy(normalised_maps(maps, shape=model.tactile.shape))[None]
        imgs = [norm.images(_resize(torch.from_numpy(x)[None, None], cfg.image_size)) for x in (d0, d1)]
        Ft = torch.tensor([F], dtype=torch.float32)
        scal = norm.scalars(Ft, torch.tensor([dist0], dtype=torch.float32), torch.tensor([dist1], dtype=torch.float32))
        with torch.no_grad():
            out = mirror_average_output(model, imgs[0], imgs[1], scal, tac) if mirror_average else model(imgs[0], imgs[1], scal, tac)
        nu = predict_nu(norm, out)
        E = float(predict_E(model, norm, out, Ft)[0])
        if not (np.isfinite(E) and E > 0) or (nu is not None and not np.isfinite(float(nu[0]))):
            raise ValueError(f"model: {d} returned a non-finite estimate (E = {E} Pa); was it trained on a dataset with NaN in it?")
        Es.append(E)
        nus.append(None if nu is None else float(nu[0]))
        for w in out_of_training_range(norm, F, dist1, dist0, implied_g_n_per_pa=F / E):
            if w not in warnings:
                warnings.append(w)
    for image, name in ((d0, "depth_initial"), (d1, "depth_final")):
        warnings.extend(depth_warnings(image, conv["camera_r_m"], name))
    if len({nu is None for nu in nus}) > 1:
        raise ValueError("model: an ensemble's members must all predict ν, or none of them")
    logE = np.log(Es)
    result = {"E_pa": float(np.exp(logE.mean())), "nu": None if nus[0] is None else float(np.mean(nus)), "force_n": F,
              "model": str(dirs[0]) if len(dirs) == 1 else [str(d) for d in dirs], "conventions": conv, "warnings": warnings,
              "out_of_distribution": bool(warnings)}
    if len(dirs) > 1:
        result.update(E_members_pa=Es, E_spread_rel=float(logE.std(ddof=1)))
    return result


#: how many training standard deviations an input may lie from the training mean before it is flagged
OUT_OF_RANGE_SIGMAS = 4.0


def out_of_training_range(norm, force_n: float, distance_final_m: float, distance_initial_m: float | None = None,
                          implied_g_n_per_pa: float | None = None) -> list[str]:
    """Warnings for inputs the model never saw the like of, more than :data:`OUT_OF_RANGE_SIGMAS` training standard
    deviations from the training mean: the force (log scale), the final distance, the squeeze s = d₀ − d₁ − 2·gap
    (log scale; the dataset squeezes by one fixed distance, so its spread is small), and the implied force per
    pascal g = F/E (log scale): the model's own reading of the contact, so a g unlike any training grasp's says the
    model saw something it does not know, or misread it. An estimate there is an extrapolation, not a
    measurement."""
    checks = [("force", (np.log(force_n) - norm.log_force_mean) / norm.log_force_std, f"{force_n:.4g} N"),
              ("distance", (distance_final_m - norm.distance_mean_m) / norm.distance_std_m, f"{distance_final_m:.4g} m")]
    if distance_initial_m is not None:
        s = max(distance_initial_m - distance_final_m - 2 * norm.approach_gap_m, 1e-9)
        checks.append(("squeeze", (np.log(s) - norm.log_squeeze_mean) / norm.log_squeeze_std, f"{s:.4g} m"))
    if implied_g_n_per_pa is not None:
        checks.append(("implied g = F/E", (np.log(implied_g_n_per_pa) - norm.log_g_mean) / norm.log_g_std, f"{implied_g_n_per_pa:.4g} N/Pa"))
    out = []
    for label, z, value in checks:
        if abs(z) > OUT_OF_RANGE_SIGMAS:
            out.append(f"{label} {value} lies {abs(z):.1f} standard deviations from the training data's; the estimate extrapolates")
    return out
