"""The thesis's Siamese regressor (§4.1.3, §4.2.3, Fig. 4.8–4.9), with a choice of backbone and head.

Two depth images (initial, final) pass through one backbone with shared weights; the two feature vectors are
concatenated with the force and the gripper distances, and fully connected layers regress the output.

Inputs are normalised by :class:`Normalizer` (statistics of the training split):

- depth d (m) → (d − r) / 0.01 with r the camera distance (0.05 m); pixels that see nothing → +3;
- force F and squeeze δ = d_initial − d_final − 2·approach gap → standardised log F and log δ; the final
  distance → standardised.

Heads:

- ``"thesis"``: the network outputs standardised E directly (MSE on it), as in the thesis.
- ``"physics"``: in this simulation F = E · g(object, grasp, ν, squeeze) exactly, so the network outputs
  standardised log g from images and distances and predicts log E = log F − log g. It has to recognise the
  grasp, not learn a multiplication.

With ``predict_nu`` the network has a second output, standardised ν (thesis §6.2), trained with the same
weight in the loss. With ``dropout`` p > 0, each image feature is zeroed with probability p while training
(the scalars never are); it adds no weights, so a model's parameters do not depend on it.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from .sensors import tip_squeeze_m

BACKBONES = ("resnet50", "resnet18", "small")
HEADS = ("thesis", "physics")
BACKGROUND = 3.0
DEPTH_SCALE_M = 0.01  # one unit of a normalised depth image (m)


@dataclass
class Normalizer:
    """Means and standard deviations of the network's scalar inputs and targets (training split)."""

    camera_r_m: float
    approach_gap_m: float
    log_force_mean: float
    log_force_std: float
    log_squeeze_mean: float
    log_squeeze_std: float
    distance_mean_m: float
    distance_std_m: float
    E_mean_pa: float
    E_std_pa: float
    log_g_mean: float
    log_g_std: float
    nu_mean: float = 0.3
    nu_std: float = 1.0

    @classmethod
    def fit(cls, force_n, distance_initial_m, distance_final_m, E_pa, camera_r_m: float, approach_gap_m: float, nu=None) -> "Normalizer":
        F, d0, d1, E = (np.asarray(x, float) for x in (force_n, distance_initial_m, distance_final_m, E_pa))
        nu = np.full(1, 0.3) if nu is None else np.asarray(nu, float)
        for name, x in (("force", F), ("distance_initial", d0), ("distance_final", d1), ("E", E), ("nu", nu)):
            if len(x) == 0 or not np.isfinite(x).all() or (name in ("force", "E") and (x <= 0).any()):
                raise ValueError(f"training data: {name} holds NaN, infinite{' or non-positive' if name in ('force', 'E') else ''} "
                                 f"values ({int((~np.isfinite(x)).sum())} not finite of {len(x)}); regenerate the dataset")
        s = tip_squeeze_m(d0, d1, approach_gap_m)
        logg = np.log(F / E)
        sd = lambda x: float(max(np.std(x), 1e-12))  # noqa: E731
        return cls(camera_r_m, approach_gap_m, float(np.log(F).mean()), sd(np.log(F)), float(np.log(s).mean()), sd(np.log(s)),
                   float(d1.mean()), sd(d1), float(E.mean()), sd(E), float(logg.mean()), sd(logg), float(nu.mean()), max(sd(nu), 1e-3))

    def images(self, depth: torch.Tensor) -> torch.Tensor:
        """Depth (m; 0: nothing seen) → network input: (depth − camera distance) / :data:`DEPTH_SCALE_M`, or
        :data:`BACKGROUND` where nothing is seen."""
        return torch.where(depth > 0, (depth - self.camera_r_m) / DEPTH_SCALE_M, torch.full_like(depth, BACKGROUND))

    def scalars(self, force_n, distance_initial_m, distance_final_m) -> torch.Tensor:
        s = torch.clamp(distance_initial_m - distance_final_m - 2 * self.approach_gap_m, min=1e-6)
        return torch.stack(
            [
                (torch.log(force_n) - self.log_force_mean) / self.log_force_std,
                (torch.log(s) - self.log_squeeze_mean) / self.log_squeeze_std,
                (distance_final_m - self.distance_mean_m) / self.distance_std_m,
            ],
            dim=1,
        )

    def to_dict(self) -> dict:
        return asdict(self)


def augment_depth_images(images: torch.Tensor, sigma_m: float, generator: torch.Generator) -> torch.Tensor:
    """Normalised depth images (:meth:`Normalizer.images`) with Gaussian noise of σ = ``sigma_m`` (m) added to every
    seen pixel (background untouched), drawn from ``generator``: a training-time augmentation."""
    if sigma_m <= 0:
        return images
    noise = torch.randn(images.shape, generator=generator, dtype=images.dtype) * (sigma_m / DEPTH_SCALE_M)
    return torch.where(images == BACKGROUND, images, images + noise)


#: The four mirrored views of an image pair, as flipped image dimensions: as recorded, left-right, top-bottom, both
#: (the flips :func:`mirror_pairs` draws from).
MIRROR_FLIPS = ((), (-1,), (-2,), (-2, -1))


def mirror_tactile(tactile: torch.Tensor, reflected) -> torch.Tensor:
    """The pads' tactile maps (B, 2, rows, columns; :mod:`ymlab.tactile`) of the mirrored scene: under any reflection
    of the object and the grasp (closing c and approach a reflected with it), the grasp frame's third axis b = c × a
    turns against the reflected b, so a point at (c, a, b) coordinates (γ, α, β) lies at (γ, α, −β) in the mirrored
    grasp's frame: each pad keeps its map with its columns (along b) reversed. ``reflected`` (bool, or a (B,) mask):
    the view is a reflection, as an image flipped along one of its two axes is; flipped along both it is a rotation
    by 180°, whose maps are the same. ``tests/test_tactile.py`` checks this on :func:`ymlab.tactile.gap_maps` of
    reflected surfaces."""
    if isinstance(reflected, bool):
        return tactile.flip(-1) if reflected else tactile
    return torch.where(reflected.view(-1, 1, 1, 1), tactile.flip(-1), tactile)


def mirror_average_output(model: nn.Module, depth_initial: torch.Tensor, depth_final: torch.Tensor, scalars: torch.Tensor, tactile=None) -> torch.Tensor:
    """The network's output averaged over the four mirrored views of each pair (:data:`MIRROR_FLIPS`), the same flips
    for both images, and for a model with tactile maps those maps mirrored with them (:func:`mirror_tactile`): a
    test-time use of the mirror symmetry of :func:`mirror_pairs` (each view has the same label).

    For the physics head the output is standardised log g, so the estimate is E = F / exp(mean log g), the
    geometric mean of the four views' E; for the thesis head the mean of their E. The model must be in ``eval()``
    mode (in training mode batch normalisation would mix the views' statistics): ValueError otherwise."""
    if model.training:
        raise ValueError("mirror_average_output: put the model in eval() mode first")
    views = []
    for dims in MIRROR_FLIPS:
        tac = None if tactile is None else mirror_tactile(tactile, len(dims) == 1)
        views.append(model(*(d.flip(dims) if dims else d for d in (depth_initial, depth_final)), scalars, tac))
    return torch.stack(views).mean(0)


def check_dropout(p: float) -> None:
    """Raise ValueError unless ``p`` is a dropout probability in [0, 1) (NaN fails too)."""
    if not 0 <= p < 1:
        raise ValueError(f"dropout must lie in [0, 1), got {p}")


def mirror_pairs(depth_initial: torch.Tensor, depth_final: torch.Tensor, generator: torch.Generator, tactile: torch.Tensor | None = None):
    """Both images (B, 1, H, W) of each sample flipped left-right with probability 1/2 and, independently,
    top-bottom with probability 1/2 (the same flips for a sample's initial and final image), drawn from
    ``generator``: a training-time augmentation. With ``tactile`` (B, 2, rows, columns) the pads' maps of each
    sample are mirrored with its images (:func:`mirror_tactile`: columns reversed where exactly one flip was drawn)
    and returned third; the draws are the same with or without them.

    A flipped image pair is the view of the mirrored scene: the object and the grasp reflected through a plane
    that contains the camera (the left-right flip mirrors the camera's side, φ → −φ; the top-bottom flip the
    approach direction, whose reflection plane holds the camera and the contact normal). An isotropic linear
    body's response is invariant under reflection, so the mirrored scene has the same force, distances and g:
    the label stays exact while the shape is new (``tests/test_fem.py`` checks the invariance on the FEM; no
    test renders the mirrored scene). The flipped view does not follow the dataset's camera rule: in the
    mirrored contact frame the camera sits at φ = −90°, or its image's up runs along −approach (both flips
    together: a 180° roll), and the gripper is assumed mirror-symmetric across its width.
    """
    b = depth_initial.shape[0]
    flips = torch.rand((b, 2), generator=generator) < 0.5
    out = []
    for d in (depth_initial, depth_final):
        d = torch.where(flips[:, 0].view(b, 1, 1, 1), d.flip(-1), d)
        out.append(torch.where(flips[:, 1].view(b, 1, 1, 1), d.flip(-2), d))
    if tactile is None:
        return out[0], out[1]
    return out[0], out[1], mirror_tactile(tactile, flips[:, 0] ^ flips[:, 1])


class SmallCNN(nn.Module):
    """Four stride-2 convolutions (16–128 channels) with batch norm, then a linear layer to ``features``."""

    def __init__(self, image_size: int, features: int = 256):
        super().__init__()
        layers, c = [], 1
        for out in (16, 32, 64, 128):
            layers += [nn.Conv2d(c, out, 3, stride=2, padding=1, bias=False), nn.BatchNorm2d(out), nn.ReLU(inplace=True)]
            c = out
        self.conv = nn.Sequential(*layers)
        side = image_size
        for _ in range(4):
            side = (side + 1) // 2
        self.fc = nn.Sequential(nn.Flatten(), nn.Linear(128 * side * side, features), nn.ReLU(inplace=True))
        self.out_features = features

    def forward(self, x):
        return self.fc(self.conv(x))


class TactileCNN(nn.Module):
    """The tactile branch: the two pads' gap maps (B, 2, rows, columns) (:mod:`ymlab.tactile`) → three stride-2
    convolutions (16–64 channels) with batch norm → a linear layer to ``features``."""

    def __init__(self, shape: tuple[int, int], features: int = 64):
        super().__init__()
        layers, c = [], 2
        for out in (16, 32, 64):
            layers += [nn.Conv2d(c, out, 3, stride=2, padding=1, bias=False), nn.BatchNorm2d(out), nn.ReLU(inplace=True)]
            c = out
        self.conv = nn.Sequential(*layers)
        h, w = shape
        for _ in range(3):
            h, w = (h + 1) // 2, (w + 1) // 2
        self.fc = nn.Sequential(nn.Flatten(), nn.Linear(64 * h * w, features), nn.ReLU(inplace=True))
        self.shape, self.out_features = tuple(shape), features

    def forward(self, x):
        return self.fc(self.conv(x))


def make_backbone(name: str, image_size: int) -> nn.Module:
    """A feature extractor for one-channel depth images; torchvision ResNets are built with ``weights=None``."""
    if name == "small":
        return SmallCNN(image_size)
    if name not in BACKBONES:
        raise ValueError(f"unknown backbone {name!r}; choose one of {BACKBONES}")
    import torchvision

    net = getattr(torchvision.models, name)(weights=None)
    net.conv1 = nn.Conv2d(1, 64, kernel_size=7, stride=2, padding=3, bias=False)  # one depth channel
    net.out_features = net.fc.in_features
    net.fc = nn.Identity()
    return net


class SiameseRegressor(nn.Module):
    """Shared backbone on (initial, final) depth images ⊕ [log F, log δ, d_final] → FC layers → one output."""

    def __init__(self, backbone: str = "resnet50", head: str = "thesis", image_size: int = 448, hidden: int = 256, predict_nu: bool = False,
                 dropout: float = 0.0, tactile_shape: tuple[int, int] | None = None):
        super().__init__()
        if head not in HEADS:
            raise ValueError(f"unknown head {head!r}; choose one of {HEADS}")
        check_dropout(dropout)
        self.backbone_name, self.head, self.image_size, self.predict_nu, self.dropout = backbone, head, image_size, predict_nu, float(dropout)
        self.backbone = make_backbone(backbone, image_size)
        self.tactile = None if tactile_shape is None else TactileCNN(tactile_shape)  # the pads' gap maps, where the model takes them
        n = self.backbone.out_features
        extra = 0 if self.tactile is None else self.tactile.out_features
        self.regressor = nn.Sequential(
            nn.Linear(2 * n + 3 + extra, hidden), nn.ReLU(inplace=True), nn.Linear(hidden, hidden // 2), nn.ReLU(inplace=True), nn.Linear(hidden // 2, 2 if predict_nu else 1)
        )

    def forward(self, depth_initial, depth_final, scalars, tactile=None):
        """Normalised images (B, 1, H, W) and scalars (B, 3), and for a model with a tactile branch the pads' gap
        maps (B, 2, rows, columns) → the head's normalised output (B,), or (B, 2) with standardised ν second when
        the model predicts ν."""
        if (tactile is None) != (self.tactile is None):
            raise ValueError("this model takes the pads' tactile maps (ymlab.tactile): pass them" if tactile is None
                             else "this model has no tactile branch: it takes no tactile maps")
        b = depth_initial.shape[0]
        feats = nn.functional.dropout(self.backbone(torch.cat([depth_initial, depth_final], dim=0)), self.dropout, self.training)
        parts = [feats[:b], feats[b:], scalars] + ([] if tactile is None else [self.tactile(tactile)])
        z = torch.cat(parts, dim=1)
        out = self.regressor(z)
        return out if self.predict_nu else out[:, 0]

    def layer_table(self) -> list[tuple[str, str, int]]:
        """(name, output shape for one sample, parameters) of the main blocks, for Fig. 4.9."""
        rows = []
        x = torch.zeros(1, 1, self.image_size, self.image_size)
        was = self.training
        self.eval()
        with torch.no_grad():
            if self.backbone_name == "small":
                for layer in self.backbone.conv:
                    x = layer(x)
                    if isinstance(layer, nn.ReLU):
                        rows.append((f"conv block {len(rows) + 1}", str(tuple(x.shape[1:])), 0))
                x = self.backbone.fc(x)
                rows.append(("features (per image)", str(tuple(x.shape[1:])), sum(p.numel() for p in self.backbone.parameters())))
            else:
                net = self.backbone
                x = net.maxpool(net.relu(net.bn1(net.conv1(x))))
                rows.append(("stem: conv 7x7/2, max pool", str(tuple(x.shape[1:])), 0))
                for k in range(1, 5):
                    x = getattr(net, f"layer{k}")(x)
                    rows.append((f"residual stage {k}", str(tuple(x.shape[1:])), sum(p.numel() for p in getattr(net, f"layer{k}").parameters())))
                x = torch.flatten(net.avgpool(x), 1)
                rows.append(("global average pool (per image)", str(tuple(x.shape[1:])), sum(p.numel() for p in net.parameters())))
        if self.tactile is not None:
            rows.append(("tactile branch: the pads' gap maps", f"({self.tactile.out_features},)", sum(p.numel() for p in self.tactile.parameters())))
        extra = 0 if self.tactile is None else self.tactile.out_features
        rows.append(("concatenate: 2 x features + [log F, log squeeze, distance]" + (" + tactile" if extra else ""),
                     f"({2 * self.backbone.out_features + 3 + extra},)", 0))
        for layer in self.regressor:
            if isinstance(layer, nn.Linear):
                rows.append(("fully connected", f"({layer.out_features},)", sum(p.numel() for p in layer.parameters())))
        self.train(was)
        return rows


def predict_E(model: SiameseRegressor, norm: Normalizer, output: torch.Tensor, force_n: torch.Tensor) -> torch.Tensor:
    """E (Pa) from the network's output: the thesis head de-standardises E; the physics head uses E = F / g."""
    output = output[:, 0] if output.ndim == 2 else output
    if model.head == "thesis":
        return output * norm.E_std_pa + norm.E_mean_pa
    log_g = output * norm.log_g_std + norm.log_g_mean
    return torch.exp(torch.log(force_n) - log_g)


def loss_fn(model: SiameseRegressor, norm: Normalizer, output, E_pa, force_n, nu=None) -> torch.Tensor:
    """MSE of the head's target: standardised E (thesis) or standardised log g (physics: the error of log E);
    plus the MSE of standardised ν when the model predicts it (``nu`` then required)."""
    out_E = output[:, 0] if output.ndim == 2 else output
    if model.head == "thesis":
        loss = torch.mean((out_E - (E_pa - norm.E_mean_pa) / norm.E_std_pa) ** 2)
    else:
        target = (torch.log(force_n / E_pa) - norm.log_g_mean) / norm.log_g_std
        loss = torch.mean((out_E - target) ** 2)
    if output.ndim == 2:
        if nu is None:
            raise ValueError("a model that predicts ν needs the true ν for its loss")
        loss = loss + torch.mean((output[:, 1] - (nu - norm.nu_mean) / norm.nu_std) ** 2)
    return loss


def predict_nu(norm: Normalizer, output: torch.Tensor) -> torch.Tensor | None:
    """ν from the second output of a model that predicts it (None otherwise)."""
    return output[:, 1] * norm.nu_std + norm.nu_mean if output.ndim == 2 else None
