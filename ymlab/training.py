"""Training the Siamese regressor (thesis §4.2.3, Table 4.2) and evaluating it.

Defaults follow Table 4.2: batch 32, Adam, learning rate 1e-3, MSE, an 80/20 random split with a fixed seed.
Every epoch writes a checkpoint (atomically) from which an interrupted run resumes and ends where an
uninterrupted one ends; the model that is best on validation is kept; the loss history goes to CSV and the
predictions of the best model to a table (split, object, grasp id, sample, E true, E predicted) that the
results notebook reads. CUDA is used when present.

Presets:

- ``thesis``: ResNet50 at 448 × 448 with the thesis's head (E regressed directly), images read lazily from the
  shards; faithful, and meant for a GPU.
- ``cpu``: a small CNN on 64 × 64 images held in memory, with the physics-informed head (log E = log F − log g);
  trains on the 10,000-sample dataset on a 2-core CPU in minutes.

Sensor noise (:mod:`ymlab.sensors`) can be added at training time (``force_noise_n``, ``depth_noise_m``,
``depth_quantum_m``: one fixed realisation per sample, the same in every epoch) and at test time
(:func:`evaluate` with a :class:`~ymlab.sensors.SensorNoise`). ``predict_nu`` adds ν as a second output.
"""
from __future__ import annotations

import dataclasses
import json
import os
import time
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

if TYPE_CHECKING:
    import pandas as pd

from .configs import check_conventions
from .dataset import SqueezeDataset, check_folds, config_hash, load_index, split_folds, split_indices, split_three
from .sensors import DEPTH_NOISE_STREAM, SENSOR_PRESETS, camera_depth, measured_distances, measured_forces, sensor_noise
from .store import DEPTH_KEYS, DatasetFolder, atomic_path
from .model import (Normalizer, SiameseRegressor, augment_depth_images, check_dropout, loss_fn, mirror_average_output, mirror_pairs, predict_E,
                    predict_nu)
from .sensors import SensorNoise
from .tactile import TACTILE_CLIP_M, TACTILE_PIXEL_M, dataset_tactile_maps, tactile_shape


#: The seed stream of the training-time augmentation noise: epoch e of a run with seed s draws from [s, AUGMENT_STREAM, e].
AUGMENT_STREAM = 19


@dataclass(frozen=True)
class TrainConfig:
    """Training settings (Table 4.2 defaults). ``epochs`` counts passes over the training split."""

    backbone: str = "resnet50"
    head: str = "thesis"
    image_size: int = 448
    batch_size: int = 32
    lr: float = 1e-3
    lr_schedule: str = "constant"  # or "cosine"
    weight_decay: float = 0.0
    epochs: int = 362
    split: str = "sample"  # "sample" (thesis), "grasp" or "object"
    val_fraction: float = 0.2
    holdout_object: str | tuple | None = None  # one object's name or several (split "object")
    test_split: bool = False  # hold out a test set too (dataset.split_three); False: the thesis's train/validation
    folds: int | None = None  # cross-validation (dataset.split_folds): this many folds by ``split``, test = fold ``fold``, validation = the next; None: a split by ``val_fraction``. The partition is drawn with the split seed: give every fold the same ``split_seed`` where ``seed`` varies
    fold: int = 0  # which fold is the test set (with ``folds``)
    train_grasps_per_object: int | None = None  # train on this many of each object's training grasps (nested; None: all)
    train_objects: int | None = None  # train on this many of the training objects (nested; None: all), e.g. shapes of a family
    predict_nu: bool = False
    force_noise_n: float | None = None  # training-time force noise σ (N); None: the dataset's
    depth_noise_m: float = 0.0  # training-time depth noise σ (m)
    depth_quantum_m: float = 0.0  # training-time depth step (m)
    augment_depth_noise_m: float = 0.0  # augmentation: depth noise σ (m) on the network's input pixels, new every epoch, training only
    augment_mirror: bool = False  # augmentation: each training pair flipped left-right / top-bottom at random, tactile maps with it (model.mirror_pairs)
    dropout: float = 0.0  # probability of zeroing each image feature while training (model.SiameseRegressor)
    tactile: bool = False  # the pads' tactile gap maps (ymlab.tactile) as a third input, through the model's tactile branch
    flush_denormal: bool = False  # train with subnormal floats flushed to zero (torch.set_flush_denormal): faster on a CPU where subnormals arise (see train)
    sensors: str = "ideal"  # a named sensor model (sensors.SENSOR_PRESETS) under the three above
    preload: bool = False  # hold all (resized) images in memory
    num_workers: int = 0
    device: str = "auto"
    seed: int = 0
    split_seed: int | None = None  # the seed of the split (split_rows) where it differs from ``seed``, e.g. an ensemble's members on one split; None: ``seed``

    def __post_init__(self):
        for name in ("image_size", "batch_size", "epochs", "train_grasps_per_object", "train_objects"):
            v = getattr(self, name)
            if name in ("train_grasps_per_object", "train_objects") and v is None:
                continue
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"{name} must be a positive whole number, got {v!r}")
        if self.image_size < 8:  # as generate and estimate require of the images themselves
            raise ValueError(f"image_size must be at least 8 pixels a side, got {self.image_size}")
        if not (np.isfinite(self.lr) and self.lr > 0) or not (np.isfinite(self.weight_decay) and self.weight_decay >= 0):
            raise ValueError(f"lr must be positive and weight_decay >= 0, both finite; got {self.lr}, {self.weight_decay}")
        if not (np.isfinite(self.augment_depth_noise_m) and self.augment_depth_noise_m >= 0):
            raise ValueError(f"augment_depth_noise_m must be a finite σ >= 0 (m), got {self.augment_depth_noise_m}")
        check_dropout(self.dropout)
        for name in ("augment_mirror", "flush_denormal", "tactile"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"{name} must be True or False, got {getattr(self, name)!r}")
        if self.split_seed is not None and (isinstance(self.split_seed, bool) or not isinstance(self.split_seed, (int, np.integer)) or self.split_seed < 0):
            raise ValueError(f"split_seed must be None or a whole number >= 0, got {self.split_seed!r}")
        if self.split_seed is not None and self.split_seed == self.seed:  # the same split as None: one configuration, one checkpoint
            object.__setattr__(self, "split_seed", None)
        if not 0 <= self.val_fraction < 1:  # NaN fails too
            raise ValueError(f"val_fraction must lie in [0, 1), got {self.val_fraction}")
        if self.lr_schedule not in ("constant", "cosine"):
            raise ValueError(f"lr_schedule must be 'constant' or 'cosine', got {self.lr_schedule!r}")
        if self.split not in ("sample", "grasp", "object"):
            raise ValueError(f"split must be 'sample', 'grasp' or 'object', got {self.split!r}")
        if self.test_split and (self.split != "object" or self.holdout_object is None) and not 0 < self.val_fraction < 0.5:
            raise ValueError(f"test_split takes val_fraction of the data for validation and as much for test: it must lie in (0, 0.5), got {self.val_fraction}")
        if self.folds is not None:
            check_folds(self.folds, self.fold)
            if self.holdout_object is not None or not self.test_split:
                raise ValueError("folds make train, validation and test folds: they need test_split=True and no holdout_object")
        elif self.fold != 0:
            raise ValueError(f"fold {self.fold!r} needs folds (the number of folds)")
        self.noise  # validates the noise levels (SensorNoise)

    @property
    def split_seed_used(self) -> int:
        """The seed the split is drawn with: ``split_seed`` where set, else ``seed``."""
        return self.seed if self.split_seed is None else self.split_seed

    def replace(self, **changes) -> "TrainConfig":
        return dataclasses.replace(self, **changes)

    @property
    def noise(self) -> SensorNoise:
        """The training-time sensor model: the preset ``sensors``, with the fields set here on top."""
        if self.sensors not in SENSOR_PRESETS:
            raise ValueError(f"sensors must be one of {sorted(SENSOR_PRESETS)}, got {self.sensors!r}")
        own = {k: v for k, v in (("depth_sigma_m", self.depth_noise_m), ("depth_quantum_m", self.depth_quantum_m)) if v != 0.0}
        if self.force_noise_n is not None:
            own["force_sigma_n"] = self.force_noise_n
        return sensor_noise(self.sensors, self.seed, **own)


def train_config_from_json(source) -> TrainConfig:
    """The :class:`TrainConfig` in a JSON file: a training run's ``config.json`` (its ``"train"`` entry) or the
    configuration's fields alone. Unknown fields are refused by name; a tuple's JSON list comes back a tuple."""
    path = Path(source)
    try:
        raw = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"--config: {path} is not a readable JSON file ({exc})") from None
    fields = raw.get("train", raw) if isinstance(raw, dict) else None
    if not isinstance(fields, dict):
        raise ValueError(f"--config: {path} holds no training configuration (a run's config.json or TrainConfig's fields)")
    return train_config_with(TrainConfig(), fields, f"--config {path}")


def train_config_with(config: TrainConfig, changes: dict, what: str = "--set") -> TrainConfig:
    """``config`` with ``changes`` ({field: value}) applied, every field name checked against :class:`TrainConfig`'s
    and JSON lists made tuples (``holdout_object``)."""
    known = {f.name for f in dataclasses.fields(TrainConfig)}
    unknown = sorted(set(changes) - known)
    if unknown:
        raise ValueError(f"{what}: unknown training field(s) {unknown}; TrainConfig has {sorted(known)}")
    return config.replace(**{k: tuple(v) if isinstance(v, list) else v for k, v in changes.items()})


PRESETS = {
    "thesis": TrainConfig(),
    "cpu": TrainConfig(backbone="small", head="physics", image_size=64, epochs=40, lr=2e-3, lr_schedule="cosine", preload=True),
}


def preset(name: str, **changes) -> TrainConfig:
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}")
    return PRESETS[name].replace(**changes)


def _device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def _resize(depth: torch.Tensor, size: int) -> torch.Tensor:
    """Area-average (B, 1, H, W) depth to size², keeping 'nothing seen' (0) where most of a cell sees nothing."""
    if depth.shape[-1] == size:
        return depth
    seen = (depth > 0).float()
    num = torch.nn.functional.interpolate(depth, size=(size, size), mode="area")
    cov = torch.nn.functional.interpolate(seen, size=(size, size), mode="area")
    return torch.where(cov > 0.5, num / cov.clamp(min=1e-6), torch.zeros_like(num))


def _noisy_depth_block(block_m: np.ndarray, image_ids, noise: SensorNoise | None) -> np.ndarray:
    """Depth images (N, H, W) with the noise of ``noise``; image ``k`` of ``image_ids`` (2 × sample + 0 initial /
    1 final) from ``default_rng([seed, DEPTH_NOISE_STREAM, k])``."""
    if noise is None or not noise.touches_depth:
        return block_m
    return np.stack([camera_depth(d, noise, np.random.default_rng([noise.seed, DEPTH_NOISE_STREAM, int(i)])) for d, i in zip(block_m, image_ids)])


def _warn_if_camera_blind(noise: SensorNoise | None, camera_r_m: float) -> None:
    """A sensor model whose minimum range lies beyond the dataset's camera distance reads no depth at all."""
    if noise is not None and noise.depth_min_range_m >= camera_r_m:
        warnings.warn(f"the sensor model's minimum depth range {noise.depth_min_range_m} m lies beyond the dataset's camera distance "
                      f"{camera_r_m} m: every depth image reads 0 (make a dataset with generate --camera-distance)", RuntimeWarning, stacklevel=3)


class _Batches:
    """Batches of (images, scalars, E, F, ν) for given rows, from memory (preload) or lazily from the shards;
    with ``noise``, forces and images carry that sensor noise (sample i's from seeds [noise.seed, ·, i]); with
    ``force_scale`` (one factor per row) the recorded forces are multiplied by it."""

    def __init__(self, folder: Path, index, rows: np.ndarray, config: TrainConfig, norm: Normalizer, noise: SensorNoise | None = None,
                 force_scale=None):
        self.rows, self.config, self.norm, self.noise = rows, config, norm, noise
        samples = index["sample"].to_numpy()[rows]
        F = index.force_n.to_numpy()[rows]
        if noise is not None and noise.touches_force:
            F = measured_forces(folder, index.iloc[rows], noise)
        if force_scale is not None:
            F = F * force_scale
        d0, d1 = index.distance_initial_m.to_numpy()[rows], index.distance_final_m.to_numpy()[rows]
        if noise is not None and noise.touches_distance:
            d0, d1 = measured_distances(d0, d1, samples, noise)
        self.F = torch.tensor(F, dtype=torch.float32)
        self.E = torch.tensor(index.E_pa.to_numpy()[rows], dtype=torch.float32)
        self.nu = torch.tensor(index.nu.to_numpy()[rows], dtype=torch.float32)
        self.samples = samples
        self.scalars = norm.scalars(self.F, torch.tensor(d0, dtype=torch.float32), torch.tensor(d1, dtype=torch.float32))
        self.dataset = SqueezeDataset(folder, rows=rows)
        self.images = self._preload(folder, index, rows) if config.preload else None
        self.tactile = torch.from_numpy(dataset_tactile_maps(folder, index, rows)) if config.tactile else None

    def _preload(self, folder, index, rows):
        size = self.config.image_size
        out = torch.zeros((2, len(rows), 1, size, size), dtype=torch.float16)
        res = self.dataset.depth_resolution_m
        sub = index.iloc[rows].reset_index(drop=True)
        for shard, g in sub.groupby("shard"):
            depth = self.dataset.store.depth_m(shard, g.row.to_numpy(), res)
            for j, name in enumerate(DEPTH_KEYS):
                block = _noisy_depth_block(depth[name], g["sample"].to_numpy() * 2 + j, self.noise)
                out[j, torch.as_tensor(g.index.to_numpy().copy())] = self.norm.images(_resize(torch.from_numpy(block)[:, None], size)).half()
        return out

    def __len__(self):
        return len(self.rows)

    def batches(self, order: np.ndarray, batch_size: int):
        for start in range(0, len(order), batch_size):
            idx = order[start : start + batch_size]
            if self.images is not None:
                d0, d1 = self.images[0, idx].float(), self.images[1, idx].float()
            else:
                items = [self.dataset[int(i)] for i in idx]
                imgs = []
                for j, key in enumerate(("depth_initial", "depth_final")):
                    block = np.stack([it[key][0].numpy() for it in items])
                    block = _noisy_depth_block(block, self.samples[idx] * 2 + j, self.noise)
                    imgs.append(self.norm.images(_resize(torch.from_numpy(block)[:, None], self.config.image_size)))
                d0, d1 = imgs
            t = torch.as_tensor(idx)
            yield d0, d1, self.scalars[t], self.E[t], self.F[t], self.nu[t], (None if self.tactile is None else self.tactile[t]), idx


@dataclass
class TrainResult:
    """What :func:`train` produced: histories, predictions, the best epoch and where things were written."""

    history: object  # pandas DataFrame: epoch, train_loss, val_loss, val_p95_pct, seconds
    batch_losses: object  # pandas DataFrame: step, epoch, loss
    predictions: object  # pandas DataFrame
    best_epoch: int
    seconds: float
    out_dir: Path


def _atomic_save(obj, path: Path):
    with atomic_path(path) as tmp:
        torch.save(obj, tmp)


def _evaluate(model, norm, data: _Batches, device, batch_size=256, mirror_average: bool = False):
    """(E predictions (Pa), ν predictions or None, mean loss) over all rows of ``data``; with ``mirror_average`` the
    network's output averaged over the four mirrored views of each pair (:func:`ymlab.model.mirror_average_output`)."""
    model.eval()
    preds, nus, losses = np.zeros(len(data)), np.full(len(data), np.nan), []
    forward = (lambda *x: mirror_average_output(model, *x)) if mirror_average else model  # noqa: E731
    with torch.no_grad():
        for d0, d1, s, E, F, nu, tac, idx in data.batches(np.arange(len(data)), batch_size):
            out = forward(d0.to(device), d1.to(device), s.to(device), None if tac is None else tac.to(device)).cpu()
            losses.append(float(loss_fn(model, norm, out, E, F, nu)) * len(idx))
            preds[idx] = predict_E(model, norm, out, F).numpy()
            if model.predict_nu:
                nus[idx] = predict_nu(norm, out).numpy()
    return preds, (nus if model.predict_nu else None), sum(losses) / max(len(data), 1)


def _predictions_table(split_name: str, index, rows, E_pred, nu_pred) -> "pd.DataFrame":
    import pandas as pd

    t = pd.DataFrame({"split": split_name, "object": index.object.to_numpy()[rows], "grasp_id": index.grasp_id.to_numpy()[rows],
                      "sample": index["sample"].to_numpy()[rows], "E_true_pa": index.E_pa.to_numpy()[rows], "E_pred_pa": E_pred,
                      "nu_true": index.nu.to_numpy()[rows]})
    if nu_pred is not None:
        t["nu_pred"] = nu_pred
    return t


def _resume(ckpt: Path, config: TrainConfig, model, opt, sched, device):
    """(history, batch losses, best (val loss, epoch), next epoch): from ``ckpt`` when it exists (its model,
    optimiser and scheduler states loaded), else a fresh start. A checkpoint of another configuration is refused."""
    if not ckpt.exists():
        return [], [], (np.inf, -1), 0
    state = torch.load(ckpt, map_location=device, weights_only=False)
    made, asked = {**asdict(TrainConfig()), **state["config"]}, asdict(config)  # a field added since: its default
    differ = sorted(k for k in asked if made.get(k) != asked[k])
    if differ == ["epochs"] and config.lr_schedule == "constant" and config.epochs >= state["epoch"]:
        pass  # more (or as many) epochs at a constant rate: carrying on is exactly the longer run
    elif differ:
        what = "; ".join(f"{k} {made.get(k)!r} there, {asked[k]!r} here" for k in differ)
        why = (" (a cosine schedule's rate depends on the number of epochs, so a longer run is another run)"
               if differ == ["epochs"] and config.lr_schedule == "cosine" else "")
        if differ == ["epochs"] and config.epochs < state["epoch"]:
            why = f" (it has already trained {state['epoch']} epochs)"
        raise ValueError(f"{ckpt}: checkpoint of another training configuration ({what}){why}; choose another folder")
    model.load_state_dict(state["model"])
    opt.load_state_dict(state["optimizer"])
    if sched is not None:
        sched.load_state_dict(state["scheduler"])
    return state["history"], state["batch_losses"], tuple(state["best"]), state["epoch"]


def _save_checkpoint(ckpt: Path, model, opt, sched, next_epoch: int, history, batch_losses, best, config: TrainConfig) -> None:
    """Everything :func:`_resume` needs to carry on exactly where this epoch ended (written atomically)."""
    _atomic_save({"model": model.state_dict(), "optimizer": opt.state_dict(), "scheduler": sched.state_dict() if sched else None,
                  "epoch": next_epoch, "history": history, "batch_losses": batch_losses, "best": best, "config": asdict(config)}, ckpt)


def _train_epoch(model, opt, norm, data: "_Batches", epoch: int, config: TrainConfig, device) -> list[float]:
    """One pass over the training samples in the epoch's seeded order; returns each batch's loss. With
    ``config.augment_depth_noise_m``, both images of every sample get fresh depth noise, with
    ``config.augment_mirror`` random flips (both seeded by seed and epoch)."""
    model.train()
    order = torch.randperm(len(data), generator=torch.Generator().manual_seed(config.seed * 100003 + epoch)).numpy()
    augment = torch.Generator().manual_seed(int(np.random.SeedSequence([config.seed, AUGMENT_STREAM, epoch]).generate_state(1)[0]))
    losses = []
    for d0, d1, s, E, F, nu, tac, _ in data.batches(order, config.batch_size):
        d0, d1 = (augment_depth_images(d, config.augment_depth_noise_m, augment) for d in (d0, d1))
        if config.augment_mirror and tac is None:
            d0, d1 = mirror_pairs(d0, d1, augment)
        elif config.augment_mirror:
            d0, d1, tac = mirror_pairs(d0, d1, augment, tac)
        opt.zero_grad()
        out = model(d0.to(device), d1.to(device), s.to(device), None if tac is None else tac.to(device))
        loss = loss_fn(model, norm, out, E.to(device), F.to(device), nu.to(device))
        loss.backward()
        opt.step()
        losses.append(loss.item())
    return losses


def protocol_config(preset_name: str, split: str, seed: int, val_fraction: float, epochs: int | None = None, image_size: int | None = None,
                    **changes) -> TrainConfig:
    """A preset under the test protocol of studies/new_grasps and studies/sensors: train / validation / test by ``split``
    (``test_split=True``), ``seed`` and ``val_fraction``; ``epochs`` and ``image_size`` only where given (None:
    the preset's), then ``changes``."""
    sizes = {k: v for k, v in {"epochs": epochs, "image_size": image_size}.items() if v is not None}
    return preset(preset_name, **sizes, split=split, seed=seed, val_fraction=val_fraction, test_split=True, **changes)


def ensemble_members(config: TrainConfig, seed_offsets=(0, 100, 200)) -> list[TrainConfig]:
    """The configurations of an ensemble on ``config``'s split: one per offset, training with seed
    ``config.seed + offset`` on the split drawn with ``config``'s split seed (an offset of 0 is ``config`` itself, so
    an existing run is the first member). Members differ in their initial weights, batch order, augmentation draws
    and dropout masks only; their train, validation and test rows are the same (:func:`split_rows`). Refused for
    a configuration with training-time sensor noise, whose draws follow ``seed``: the members would see other
    noise draws of the same measurements, and their ensemble would average the noise away."""
    offsets = list(seed_offsets)
    if (not offsets or any(isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 0 for k in offsets)
            or len(set(offsets)) != len(offsets)):
        raise ValueError(f"seed_offsets must be distinct whole numbers >= 0, at least one; got {offsets}")
    if config.noise.touches_anything:
        raise ValueError("ensemble_members: a configuration with training-time sensor noise (sensors, force_noise_n, depth_noise_m, "
                         "depth_quantum_m) draws the noise of every split from its seed, so members would not share their measurements")
    return [config if k == 0 else config.replace(seed=config.seed + int(k), split_seed=config.split_seed_used) for k in offsets]


def equal_step_epochs(base_epochs: int, n_samples: int, n_reference: int, max_epochs: int) -> int:
    """Epochs that give a run on ``n_samples`` training samples about as many optimiser steps as ``base_epochs``
    on ``n_reference`` (so on a data-scaling curve a small training set is not also under-trained), at least
    ``base_epochs`` and at most ``max_epochs``: min(max, max(base, ⌈base · n_reference / n_samples⌉))."""
    if n_samples < 1 or n_reference < 1 or base_epochs < 1 or max_epochs < base_epochs:
        raise ValueError(f"equal_step_epochs needs positive sample counts and 1 <= base_epochs <= max_epochs; got {n_samples}, {n_reference}, {base_epochs}, {max_epochs}")
    return int(min(max_epochs, max(base_epochs, -(-base_epochs * n_reference // n_samples))))


def run_dir(data_dir: str | Path, preset_name: str, split: str = "sample", prefix: str = "", suffix: str = "") -> Path:
    """Where a training run lives: ``<data_dir>/training/[<prefix>_]<preset>_<split>[_<suffix>]``, so runs of
    different presets, splits or experiments never share a checkpoint."""
    return Path(data_dir) / "training" / "_".join(p for p in (prefix, preset_name, split, suffix) if p)


def split_rows(index, config: TrainConfig):
    """(train, validation, test rows) of a dataset's index for a training configuration (test empty unless
    ``config.test_split``): the one place a run's split is made, so ``evaluate`` can remake it. With
    ``train_grasps_per_object`` the training rows keep only that many grasps of each object
    (:func:`fewer_grasps`), with ``train_objects`` only that many of the training objects (:func:`fewer_objects`);
    validation and test are unchanged. With ``config.folds`` the three are fold ``config.fold``'s of a
    cross-validation (:func:`ymlab.dataset.split_folds`; ``val_fraction`` unused). All of them are drawn with ``config.split_seed`` where it is set, else
    with ``config.seed``."""
    seed = config.split_seed_used
    args = (index, config.split, config.val_fraction, seed, config.holdout_object)
    if config.folds is not None:
        tr, va, te = split_folds(index, config.split, config.folds, config.fold, seed)
    elif config.test_split:
        tr, va, te = split_three(*args)
    else:
        (tr, va), te = split_indices(*args), np.array([], int)
    if config.train_grasps_per_object is not None:
        tr = fewer_grasps(index, tr, config.train_grasps_per_object, seed)
    if config.train_objects is not None:
        tr = fewer_objects(index, tr, config.train_objects, seed)
    return tr, va, te


def fewer_objects(index, rows, n_objects: int, seed: int = 0) -> np.ndarray:
    """The ``rows`` of at most ``n_objects`` of the objects they hold (all rows of a kept object), the objects
    drawn in a seeded order: for one seed, fewer objects are a subset of more (a data-scaling curve in shapes)."""
    rows = np.asarray(rows, int)
    obj = index.object.astype(str).to_numpy()[rows]
    order = np.random.default_rng([seed, 104729]).permutation(np.array(sorted(set(obj))))  # a stream of its own
    return rows[np.isin(obj, order[:n_objects])]


def fewer_grasps(index, rows, grasps_per_object: int, seed: int = 0) -> np.ndarray:
    """The ``rows`` of at most ``grasps_per_object`` grasps of each object (all of an object's rows of a kept
    grasp), the grasps drawn in a seeded order: for one seed, fewer grasps are a subset of more (a nested
    data-scaling curve)."""
    rows = np.asarray(rows, int)
    obj = index.object.astype(str).to_numpy()[rows]
    gid = index.grasp_id.to_numpy()[rows]
    keep = np.zeros(len(rows), bool)
    rng = np.random.default_rng([seed, 7919])  # a stream of its own: the split's draws are unchanged
    for name in sorted(set(obj)):
        grasps = np.unique(gid[obj == name])
        chosen = rng.permutation(grasps)[:grasps_per_object]
        keep |= (obj == name) & np.isin(gid, chosen)
    return rows[keep]


def train(dataset_dir: str | Path, config: TrainConfig, out_dir: str | Path, progress: bool = True, stop_after_epochs: int | None = None) -> TrainResult:
    """Train on a dataset folder; resumes from ``out_dir/checkpoint.pt`` when it exists.

    ``stop_after_epochs`` ends the run early after that many epochs in this call (to test resuming). With
    ``config.flush_denormal`` the run flushes subnormal floats to zero while it trains, on the calling thread
    (``torch.set_flush_denormal`` sets a per-thread flag: torch's other intra-op threads keep them), and
    restores the thread's flag afterwards. Measured on this CPU with 2 threads
    (studies/new_shapes): with weight decay 1e-3 the small CNN's late epochs ran 3 x slower without it (8.2 against
    2.5 s an epoch of 2,000 family samples at epoch 33); studies/new_shapes' baseline ran 0-30 % faster with it and
    gave bit-identical predictions.
    """
    if config.flush_denormal:
        was = _flushes_denormals()
        torch.set_flush_denormal(True)
        try:
            return _train(dataset_dir, config, out_dir, progress, stop_after_epochs)
        finally:
            torch.set_flush_denormal(was)
    return _train(dataset_dir, config, out_dir, progress, stop_after_epochs)


def _flushes_denormals() -> bool:
    """Whether the calling thread flushes subnormal floats to zero (torch's flag is per thread)."""
    return (torch.tensor([1e-40], dtype=torch.float32) * 1.0).item() == 0.0


def _train(dataset_dir, config: TrainConfig, out_dir, progress: bool, stop_after_epochs: int | None) -> TrainResult:
    import pandas as pd
    from tqdm.auto import tqdm

    folder, out = Path(dataset_dir), Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out}: a file, not a training folder; choose another --out")
    t0 = time.perf_counter()
    torch.manual_seed(config.seed)
    device = _device(config.device)
    index = load_index(folder)
    DatasetFolder(folder).verify()  # a damaged shard is named here, not as an HDF5 error mid-epoch
    data_config = DatasetFolder(folder).config()
    tr, va, test_rows = split_rows(index, config)
    if len(tr) == 0:
        raise ValueError("the split leaves no training samples")
    if len(va) == 0:
        raise ValueError(f"the {config.split} split of {len(index)} samples ({index.grasp_id.nunique() if 'grasp_id' in index else '?'} grasp(s)) "
                         f"with val_fraction {config.val_fraction} leaves no validation samples: the best epoch would be chosen on "
                         "nothing; use a larger dataset or val_fraction")
    norm = Normalizer.fit(index.force_n[tr], index.distance_initial_m[tr], index.distance_final_m[tr], index.E_pa[tr],
                          data_config.squeeze.camera.r_m, data_config.squeeze.approach_gap_m, index.nu[tr])
    n = config.noise
    noise = n if n.touches_anything else None
    _warn_if_camera_blind(noise, data_config.squeeze.camera.r_m)
    train_data = _Batches(folder, index, tr, config, norm, noise)
    val_data = _Batches(folder, index, va, config, norm, noise)
    pad = data_config.squeeze.gripper.pad
    model = model_for(config, tactile_shape(pad) if config.tactile else None).to(device)
    opt = torch.optim.Adam(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=config.epochs) if config.lr_schedule == "cosine" else None
    ckpt = out / "checkpoint.pt"
    dataset = {"folder": str(folder), "config_hash": config_hash(data_config), "samples": len(index)}
    if ckpt.exists() and (out / "config.json").exists():  # carrying on: on the dataset it began on, or not at all
        before = read_run_json(out).get("dataset", {})
        if before.get("config_hash") not in (None, dataset["config_hash"]) or before.get("samples") not in (None, dataset["samples"]):
            raise ValueError(f"{out}: began training on another dataset ({before.get('folder')}, configuration {before.get('config_hash')}, "
                             f"{before.get('samples')} samples) than {folder} ({dataset['config_hash']}, {dataset['samples']}); choose another folder")
    history, batch_losses, best, start = _resume(ckpt, config, model, opt, sched, device)
    out.mkdir(parents=True, exist_ok=True)  # only once the inputs are checked: a failed start leaves no folder
    (out / RUN_CHECKSUMS).unlink(missing_ok=True)  # the files change from here on; recorded again when the run ends
    meta = {"train": asdict(config), "normalizer": norm.to_dict(), "dataset": dataset, "conventions": conventions(data_config)}
    if model.tactile is not None:  # what the tactile maps were made with: evaluate checks a dataset's pads against it
        meta.update(tactile_shape=list(model.tactile.shape), **_tactile_record(pad))
        if start > 0 and (out / "config.json").exists():  # a run made with other maps must not be carried on with these
            before = json.loads((out / "config.json").read_text())
            if any(k in before and before[k] != v for k, v in _tactile_record(pad).items()):
                raise ValueError(f"{out}: trained with other tactile maps ({ {k: before.get(k) for k in _tactile_record(pad)} }) than these "
                                 f"({_tactile_record(pad)}); choose another folder")
    (out / "config.json").write_text(json.dumps(meta, indent=2))
    bar = tqdm(range(start, config.epochs), disable=not progress, desc=f"train {config.backbone}/{config.head}", initial=start, total=config.epochs)
    done_here = 0
    for epoch in bar:
        te = time.perf_counter()
        ep_losses = _train_epoch(model, opt, norm, train_data, epoch, config, device)
        first_step = len(batch_losses)
        batch_losses.extend([(first_step + k, epoch, v) for k, v in enumerate(ep_losses)])
        if sched is not None:
            sched.step()
        val_pred, _, val_loss = _evaluate(model, norm, val_data, device)
        p95 = float(np.percentile(np.abs(val_pred / val_data.E.numpy() - 1) * 100, 95)) if len(va) else float("nan")
        history.append((epoch, float(np.mean(ep_losses)), val_loss, p95, time.perf_counter() - te))
        bar.set_postfix(train=f"{history[-1][1]:.3g}", val=f"{val_loss:.3g}", p95=f"{p95:.2f}%")
        if val_loss < best[0]:
            best = (val_loss, epoch)
            _atomic_save(model.state_dict(), out / "best.pt")
        _save_checkpoint(ckpt, model, opt, sched, epoch + 1, history, batch_losses, best, config)
        _write_progress(out, epoch + 1, config.epochs, finished=False)
        done_here += 1
        if stop_after_epochs is not None and done_here >= stop_after_epochs and epoch + 1 < config.epochs:
            break
    hist = pd.DataFrame(history, columns=["epoch", "train_loss", "val_loss", "val_p95_pct", "seconds"])
    batches = pd.DataFrame(batch_losses, columns=["step", "epoch", "loss"])
    hist.to_csv(out / "loss_history.csv", index=False)
    batches.to_csv(out / "batch_losses.csv", index=False)
    model.load_state_dict(torch.load(out / "best.pt", map_location=device))
    tables = []
    parts = [("train", train_data, tr), ("validation", val_data, va)]
    if len(test_rows):
        parts.append(("test", _Batches(folder, index, test_rows, config, norm, noise), test_rows))
    for split_name, data, rows in parts:
        pred, nus, _ = _evaluate(model, norm, data, device)
        tables.append(_predictions_table(split_name, index, rows, pred, nus))
    predictions = pd.concat(tables, ignore_index=True)
    predictions.to_csv(out / "predictions.csv", index=False, float_format="%.9g")
    _write_progress(out, len(history), config.epochs, finished=len(history) >= config.epochs)
    _write_run_checksums(out)
    return TrainResult(hist, batches, predictions, int(best[1]), time.perf_counter() - t0, out)


PROGRESS = "progress.json"
#: the SHA-256 of a finished run's ``config.json`` and ``best.pt``, written when training ends, checked on loading
RUN_CHECKSUMS = "run.sha256"
_RUN_FILES = ("config.json", "best.pt")


def read_run_json(out_dir: str | Path, name: str = "config.json") -> dict:
    """A training folder's JSON file, refused with the file's name where it is missing, not JSON or not an object."""
    path = Path(out_dir) / name
    if not path.is_file():
        raise FileNotFoundError(f"{path}: missing; {Path(out_dir)} is not a (finished) training folder")
    try:
        meta = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not valid JSON ({exc}); the run is damaged") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{path}: holds a {type(meta).__name__}, not the object a training run writes; the run is damaged")
    return meta


def _write_run_checksums(out: Path) -> None:
    """Record the SHA-256 of the finished run's files (:data:`RUN_CHECKSUMS`)."""
    from .files import file_sha256

    lines = "".join(f"{file_sha256(out / name)}  {name}\n" for name in _RUN_FILES if (out / name).is_file())
    tmp = out / f".{RUN_CHECKSUMS}.tmp"
    tmp.write_text(lines)
    os.replace(tmp, out / RUN_CHECKSUMS)


def check_run_files(out_dir: str | Path) -> None:
    """Raise ValueError naming a run file (``config.json``, ``best.pt``) whose bytes differ from those recorded when
    the training finished: an edited normaliser or weights would otherwise give a confident wrong E."""
    from .files import file_sha256

    out = Path(out_dir)
    path = out / RUN_CHECKSUMS
    if not path.is_file():
        return  # a run made before they were recorded, or one still training (flagged as unfinished)
    for line in path.read_text().splitlines():
        digest, _, name = line.partition("  ")
        if name in _RUN_FILES and (out / name).is_file() and file_sha256(out / name) != digest:
            raise ValueError(f"{out / name}: changed after the training finished (its SHA-256 differs from the one in {RUN_CHECKSUMS}); "
                             "the model's estimates cannot be trusted: train again, or restore the file")


def _write_progress(out: Path, epochs_done: int, epochs: int, finished: bool) -> None:
    """``progress.json``: the epochs a run has completed against those it was asked for, and whether it finished
    (its loss history and predictions written after the last epoch), written atomically after every epoch."""
    tmp = out / f".{PROGRESS}.tmp"
    tmp.write_text(json.dumps({"epochs_done": int(epochs_done), "epochs": int(epochs), "finished": bool(finished)}))
    os.replace(tmp, out / PROGRESS)


def run_status(out_dir: str | Path) -> dict:
    """``{"epochs_done", "epochs", "finished"}`` of a training folder: from ``progress.json``, or for a run made
    before it was written, from its loss history (no history: unfinished, epochs done unknown, None). A model of an
    unfinished run (killed, or stopped early) is its best epoch so far, chosen on too few epochs to be trusted."""
    out = Path(out_dir)
    epochs = read_run_json(out).get("train", {}).get("epochs") if (out / "config.json").is_file() else None
    if (out / PROGRESS).is_file():
        p = read_run_json(out, PROGRESS)
        return {"epochs_done": p["epochs_done"], "epochs": p["epochs"], "finished": bool(p["finished"])}
    if (out / "loss_history.csv").is_file() and (out / "predictions.csv").is_file():
        import pandas as pd

        done = len(pd.read_csv(out / "loss_history.csv"))
        return {"epochs_done": done, "epochs": epochs, "finished": epochs is not None and done >= epochs}
    return {"epochs_done": None, "epochs": epochs, "finished": False}


def unfinished_message(out_dir: str | Path) -> str | None:
    """A sentence saying a training run is unfinished (epoch reached against epochs asked), or None when it finished."""
    st = run_status(out_dir)
    if st["finished"]:
        return None
    done = f"an unknown number of its {st['epochs']} epochs" if st["epochs_done"] is None else f"{st['epochs_done']} of {st['epochs']} epochs"
    return (f"{out_dir}: its training is unfinished ({done}; no final loss history and predictions): "
            "its model is the best epoch so far; rerun train on the folder to finish it")


def conventions(data_config) -> dict:
    """What a measurement must match for a model trained on a dataset of this configuration: the camera
    (distance in m, angles in degrees, field of view, pixels), the squeeze and the approach gap (m), and the
    units of the inputs. Written into a run's ``config.json``; :func:`ymlab.estimate.estimate` checks them."""
    sq = data_config.squeeze
    cam = sq.camera
    return {"camera_r_m": cam.r_m, "camera_theta_deg": cam.theta_deg, "camera_phi_deg": cam.phi_deg, "camera_fovy_deg": cam.fovy_deg,
            "image_width_px": cam.width_px, "image_height_px": cam.height_px, "squeeze_m": sq.squeeze_m,
            "approach_gap_m": sq.approach_gap_m, "units": {"depth": "m", "force": "N", "distance": "m", "E": "Pa"}}


def run_conventions(out_dir: str | Path) -> dict:
    """The conventions of a training run (:func:`conventions`); for a run made before they were recorded, those
    of its dataset folder where it still exists, else only the camera distance and approach gap its normaliser
    holds."""
    meta = read_run_json(out_dir)
    if "conventions" in meta:
        return meta["conventions"]
    folder = Path(meta.get("dataset", {}).get("folder", ""))
    if (folder / "dataset.json").is_file():
        return conventions(DatasetFolder(folder).config())
    norm = meta["normalizer"]
    return {"camera_r_m": norm["camera_r_m"], "approach_gap_m": norm["approach_gap_m"]}


def run_config(out_dir: str | Path) -> TrainConfig:
    """The :class:`TrainConfig` a training run was made with (from its ``config.json``; no weights loaded)."""
    train_cfg = read_run_json(out_dir)["train"]
    if isinstance(train_cfg.get("holdout_object"), list):
        train_cfg["holdout_object"] = tuple(train_cfg["holdout_object"])
    return TrainConfig(**train_cfg)


def model_for(config: TrainConfig, tactile_maps_shape: tuple[int, int] | None = None) -> SiameseRegressor:
    """The untrained network of ``config``; with ``config.tactile`` its tactile branch takes maps of
    ``tactile_maps_shape`` (rows, columns; :func:`ymlab.tactile.tactile_shape` of the dataset's pads)."""
    if config.tactile != (tactile_maps_shape is not None):
        raise ValueError(f"a model with tactile={config.tactile} takes {'a' if config.tactile else 'no'} tactile maps' shape")
    return SiameseRegressor(config.backbone, config.head, config.image_size, predict_nu=config.predict_nu, dropout=config.dropout,
                            tactile_shape=None if tactile_maps_shape is None else tuple(tactile_maps_shape))


def _tactile_record(pad) -> dict:
    """What a tactile run's maps were made with (written to its ``config.json``): the pads (m), the pitch and the clip."""
    return {"tactile_pad_m": [pad.length_m, pad.width_m], "tactile_pixel_m": TACTILE_PIXEL_M, "tactile_clip_m": TACTILE_CLIP_M}


def load_model(out_dir: str | Path, device: str = "cpu"):
    """(model, normaliser, config) of a finished training run (its best model)."""
    out = Path(out_dir)
    check_run_files(out)
    meta = read_run_json(out)
    try:
        cfg = run_config(out)
        norm = Normalizer(**meta["normalizer"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{out / 'config.json'}: not the configuration a training run writes ({type(exc).__name__}: {exc}); "
                         "the run is damaged") from None
    shape = meta.get("tactile_shape")
    if cfg.tactile != (shape is not None):
        raise ValueError(f"{out}: config.json says tactile={cfg.tactile} but {'has no' if shape is None else 'has a'} tactile_shape; the run is damaged")
    model = model_for(cfg, shape)
    try:
        state = torch.load(out / "best.pt", map_location=device)
    except FileNotFoundError:
        raise FileNotFoundError(f"{out / 'best.pt'}: missing; {out} holds no trained model") from None
    except Exception as exc:  # noqa: BLE001 - torch raises EOFError, RuntimeError, UnpicklingError on a damaged file
        raise ValueError(f"{out / 'best.pt'}: not a readable model ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else 'empty or truncated'}); "
                         "the run is damaged: train again") from None
    try:
        model.load_state_dict(state)
    except RuntimeError as exc:
        raise ValueError(f"{out / 'best.pt'}: its weights do not fit the network config.json describes ({str(exc).splitlines()[0]}); "
                         "the run is damaged") from None
    model.eval()
    return model, norm, cfg


_VERIFIED: dict = {}


def verified(folder: str | Path) -> None:
    """:meth:`ymlab.store.DatasetFolder.verify` once per state of the folder in this process (its files' sizes and
    modification times): evaluating many models on one dataset hashes its shards once."""
    store = DatasetFolder(folder)
    files = [store.meta_path, store.index_path, store.checksums_path, *sorted((store.path / "shards").glob("*.h5"))]
    key = (str(store.path.resolve()), tuple((str(f), f.stat().st_size, f.stat().st_mtime_ns) for f in files if f.exists()))
    if key not in _VERIFIED:
        store.verify()
        _VERIFIED[key] = True


def evaluate(run_dir: str | Path, dataset_dir: str | Path, rows=None, noise: SensorNoise | None = None, split_name: str = "test",
             device: str = "auto", mirror_average: bool = False, force_scale=None):
    """Predictions (a table like ``predictions.csv``) of a finished run's best model on any dataset's rows
    (default: all), with sensor ``noise`` added at test time (None: the measurements as recorded); with
    ``mirror_average`` each estimate averages the four mirrored views of its pair
    (:func:`ymlab.model.mirror_average_output`). With ``force_scale`` (one factor c > 0 per row) the network is
    given the force c·F instead of the recorded F, everything else as recorded: the squeeze of the same images under
    another physics, e.g. c = g_reference / g_dataset (:func:`ymlab.analysis.reference_force_scale`); E true stays
    the row's. Not with a ``noise`` that touches the force (whose noise is made from the recorded traces)."""
    model, norm, cfg = load_model(run_dir, "cpu")
    folder = Path(dataset_dir)
    index = load_index(folder)
    verified(folder)  # a swapped or damaged shard is named here, as train names it
    data_config = DatasetFolder(folder).config()
    squeeze = data_config.squeeze
    if abs(squeeze.camera.r_m - norm.camera_r_m) > 1e-12 or abs(squeeze.approach_gap_m - norm.approach_gap_m) > 1e-12:
        raise ValueError(f"{folder}: camera distance or approach gap differ from those the model in {run_dir} was trained with")
    here = conventions(data_config)  # every convention estimate checks: the squeeze and the field of view too
    check_conventions(run_conventions(run_dir), {k: here[k] for k in ("camera_r_m", "camera_fovy_deg", "squeeze_m", "approach_gap_m")},
                      str(run_dir), what=f"{folder} (its images and forces mean something else there)")
    unfinished = unfinished_message(run_dir)
    if unfinished:
        warnings.warn(unfinished, RuntimeWarning, stacklevel=2)
    _warn_if_camera_blind(noise, squeeze.camera.r_m)
    if model.tactile is not None:
        meta = read_run_json(run_dir)
        here = _tactile_record(squeeze.gripper.pad)
        if not set(here) <= set(meta):
            raise ValueError(f"{run_dir}: a tactile run that predates recording its pads and maps; reload it once with train() to record them")
        made = {k: meta[k] for k in here}
        if not np.allclose(made["tactile_pad_m"], here["tactile_pad_m"], rtol=0, atol=1e-12) or any(made[k] != here[k] for k in here if k != "tactile_pad_m"):
            raise ValueError(f"{folder}: its pads or ymlab.tactile's pitch and clip ({here}) differ from those the tactile model in {run_dir} "
                             f"was trained with ({made})")
    rows = np.arange(len(index)) if rows is None else np.asarray(rows)
    if force_scale is not None:
        force_scale = np.asarray(force_scale, float)
        if force_scale.shape != rows.shape or not (np.isfinite(force_scale) & (force_scale > 0)).all():
            raise ValueError(f"force_scale needs one finite factor > 0 per row ({rows.shape[0]} rows), got {force_scale.shape[0]} values "
                             f"of which {int((~(np.isfinite(force_scale) & (force_scale > 0))).sum())} are not")
        if noise is not None and noise.touches_force:
            raise ValueError("force_scale with a noise that touches the force is not supported: the noise is made from the recorded traces")
    dev = _device(device)
    model.to(dev)
    data = _Batches(folder, index, rows, cfg, norm, noise, force_scale)
    pred, nus, _ = _evaluate(model, norm, data, dev, mirror_average=mirror_average)
    return _predictions_table(split_name, index, rows, pred, nus)


SPLIT_NAMES = ("train", "validation", "test")


def run_split_rows(run_dir: str | Path, dataset_dir: str | Path, split: str) -> np.ndarray:
    """Rows of ``split`` (train, validation, test; or "all") of a run's dataset, remade from the run's
    configuration; refused on a dataset other than the one the run was trained on (its configuration hash)."""
    index = load_index(dataset_dir)
    if split == "all":
        return np.arange(len(index))
    if split not in SPLIT_NAMES:
        raise ValueError(f"split must be one of {SPLIT_NAMES} or 'all', got {split!r}")
    meta = read_run_json(run_dir)
    recorded = meta.get("dataset", {}).get("config_hash")
    here = config_hash(DatasetFolder(dataset_dir).config())
    if recorded != here:
        why = "the run predates recording its dataset" if recorded is None else "it was trained on another dataset"
        raise ValueError(f"{dataset_dir}: cannot take the {split} split of {run_dir} here ({why}); use --split all")
    cfg = run_config(run_dir)
    rows = dict(zip(SPLIT_NAMES, split_rows(index, cfg)))[split]
    if len(rows) == 0:
        raise ValueError(f"{run_dir}: has no {split} split (trained with test_split={cfg.test_split})")
    return rows


def candidate_runs(folder: str | Path, candidates: dict, seeds, data_dir: str | Path, preset_name: str = "cpu", split: str = "object",
                   val_fraction: float = 0.1, epochs: int | None = None, image_size: int | None = None, test_sets: dict | None = None,
                   test_name: str = "family test shapes", **changes):
    """Train and score model candidates under the test protocol (:func:`protocol_config`): for each candidate
    ``name: (TrainConfig changes, mirrored views at test time, (run prefix, slug))`` and seed, the run in
    ``run_dir(data_dir, preset_name, split, prefix, f"{slug}_s{seed}")`` (trained, or resumed, on ``folder``), scored on
    its test part (``test_name``) and on every dataset folder of ``test_sets`` (name: folder, scored whole), with the
    mirrored views (:func:`ymlab.model.mirror_average_output`) where the candidate asks for them, on validation too.
    ``changes`` go to every candidate's configuration. Returns (one row per candidate, test set and seed: best
    epoch, training seconds, :func:`ymlab.analysis.accuracy_summary`, :func:`ymlab.analysis.signed_error_summary`
    and the run's validation 95 % error; and the scored predictions by (candidate, test set, seed)). What notebooks
    19 and 22 compare; the choice among the candidates is the caller's, on the validation column."""
    import pandas as pd

    from .analysis import accuracy_summary, signed_error_summary, with_errors

    index = load_index(folder)
    rows, tested = [], {}
    for name, (candidate_changes, views, (prefix, slug)) in candidates.items():
        for seed in seeds:
            cfg = protocol_config(preset_name, split, seed, val_fraction, epochs, image_size, **changes, **candidate_changes)
            r = train(folder, cfg, run_dir(data_dir, preset_name, split, prefix, f"{slug}_s{seed}"))
            tr, va, te = split_rows(index, cfg)
            if split == "object" and set(index.object.iloc[te]) & set(index.object.iloc[tr]):
                raise AssertionError(f"{name}, seed {seed}: a test object was trained on")
            if views:
                part = {s: with_errors(evaluate(r.out_dir, folder, rows=x, split_name=s, mirror_average=True)) for s, x in (("validation", va), ("test", te))}
            else:
                part = {s: with_errors(p) for s, p in r.predictions.groupby("split")}
            sets = {test_name: part["test"], **{k: with_errors(evaluate(r.out_dir, f, mirror_average=views)) for k, f in (test_sets or {}).items()}}
            for set_name, p in sets.items():
                tested[(name, set_name, seed)] = p
                rows.append({"candidate": name, "test set": set_name, "seed": seed, "best epoch": r.best_epoch, "training (s)": float(r.history.seconds.sum()),
                             **accuracy_summary(p), **signed_error_summary(p), "validation 95 % (%)": float(np.percentile(part["validation"].error_pct, 95))})
    return pd.DataFrame(rows), tested
