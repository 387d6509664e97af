"""Geometry of the thin two-finger gripper shared by the FEM, the grasp sampler and the SAPIEN scene.

Frame of a grasp: ``closing`` c is the unit vector from contact P1 to contact P2 (the direction in which pad 0
moves), ``approach`` a is the unit direction in which the gripper approaches the object (perpendicular to c),
and b = c × a completes a right-handed frame. Each pad's contact face is a rectangle centred on the grasp
axis, ``length_m`` along a and ``width_m`` along b; ``thickness_m`` is along c.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PadGeometry:
    """A thin rigid finger pad (m). Defaults: 20 mm along the approach, 10 mm wide, 2 mm thick."""

    length_m: float = 0.020
    width_m: float = 0.010
    thickness_m: float = 0.002

    def __post_init__(self):
        if min(self.length_m, self.width_m, self.thickness_m) <= 0:
            raise ValueError(f"pad dimensions must be positive, got {self}")

    @property
    def half_diagonal_m(self) -> float:
        """Half the pad face's diagonal, ½·√(L² + W²) (m): how far the face reaches from its centre."""
        return 0.5 * float(np.hypot(self.length_m, self.width_m))


def base_rotation(closing, approach) -> np.ndarray:
    """The gripper base's rotation: columns (c, a × c, a), i.e. body x = closing, body z = approach.

    Works row-wise on stacks of vectors (n, 3) → (n, 3, 3)."""
    c, a = np.asarray(closing, float), np.asarray(approach, float)
    return np.stack([c, np.cross(a, c), a], axis=-1)


def grasp_frame(closing, approach) -> np.ndarray:
    """Rows (c, a, b): unit closing vector, approach made perpendicular to it, and b = c × a."""
    c = np.asarray(closing, float)
    a = np.asarray(approach, float)
    if c.shape != (3,) or a.shape != (3,) or not (np.isfinite(c).all() and np.isfinite(a).all()):
        raise ValueError("closing and approach must be finite 3-vectors")
    nc = np.linalg.norm(c)
    if nc == 0:
        raise ValueError("closing vector is zero")
    c = c / nc
    a = a - (a @ c) * c
    na = np.linalg.norm(a)
    if na < 1e-9:
        raise ValueError("approach vector is parallel to the closing vector")
    a = a / na
    return np.stack([c, a, np.cross(c, a)])


@dataclass(frozen=True)
class GripperGeometry:
    """The thin two-finger gripper (m): pads, fingers above them, and the body (palm) they slide in.

    In the grasp frame (c, a, b) with the origin at the grasp centre: pad k's contact face lies in the plane
    c·x = ∓width/2, the pad spans ``pad.length_m`` along a centred on the axis; each finger continues from the
    pad's top edge for ``finger_length_m`` against the approach (towards −a), with the pad's thickness and width;
    the body sits above the fingers, ``body_height_m`` along −a, spanning the full opening along c plus the
    fingers' thickness, ``body_depth_m`` along b. SAPIEN's gripper (the squeeze chapter) is built from the same boxes.
    """

    pad: PadGeometry = PadGeometry()
    finger_length_m: float = 0.045
    body_height_m: float = 0.03
    body_depth_m: float = 0.03
    max_opening_m: float = 0.085
    min_opening_m: float = 0.005

    def __post_init__(self):
        if min(self.finger_length_m, self.body_height_m, self.body_depth_m, self.max_opening_m) <= 0:
            raise ValueError("gripper dimensions must be positive")
        if not 0 <= self.min_opening_m < self.max_opening_m:
            raise ValueError("need 0 <= min_opening_m < max_opening_m")

    def finger_boxes(self, clearance_m: float = 0.0) -> list[tuple[str, np.ndarray, np.ndarray]]:
        """(name, centre, half-extents) of one finger's pad and finger in the finger's frame (m).

        The finger frame has its origin at the centre of the pad's contact face, x pointing away from the object
        (the finger opens along +x), z along the approach, y = z × x. ``clearance_m`` shaves that much off the
        pad's contact face (the tolerance for touching there).
        """
        p, t = self.pad, self.pad.thickness_m
        return [
            ("pad", np.array([clearance_m + (t - clearance_m) / 2, 0.0, 0.0]), np.array([(t - clearance_m) / 2, p.width_m / 2, p.length_m / 2])),
            ("finger", np.array([t / 2, 0.0, -p.length_m / 2 - self.finger_length_m / 2]), np.array([t / 2, p.width_m / 2, self.finger_length_m / 2])),
        ]

    def body_box(self) -> tuple[np.ndarray, np.ndarray]:
        """(centre, half-extents) of the body in the gripper's base frame (x = closing, z = approach, y = z × x)."""
        t = self.pad.thickness_m
        z = -self.pad.length_m / 2 - self.finger_length_m - self.body_height_m / 2
        return np.array([0.0, 0.0, z]), np.array([self.max_opening_m / 2 + t, self.body_depth_m / 2, self.body_height_m / 2])

    def boxes(self, width_m: float, clearance_m: float = 0.0) -> list[tuple[str, np.ndarray, np.ndarray]]:
        """(name, centre, half-extents) of every box in grasp-frame coordinates (c, a, b), fingers at ``width_m``.

        Base frame (x, y, z) = (c, a × c, a) = (c, −b, a); finger k's frame is the base frame turned to open
        along ∓c and moved to its contact face at ∓width/2.
        """
        out = []
        to_cab = lambda v: np.array([v[0], v[2], -v[1]])  # noqa: E731  base (x, y, z) -> (c, a, b)
        for k, sign in ((0, -1.0), (1, 1.0)):
            for name, centre, half in self.finger_boxes(clearance_m):
                base_centre = np.array([sign * (width_m / 2 + centre[0]), sign * centre[1], centre[2]])
                out.append((f"{name}{k}", to_cab(base_centre), np.abs(to_cab(half))))
        centre, half = self.body_box()
        out.append(("body", to_cab(centre), np.abs(to_cab(half))))
        return out

    def world_boxes(self, center_m, closing, approach, width_m: float) -> dict[str, np.ndarray]:
        """Corners (8, 3) of each box in object coordinates for a grasp at ``center_m`` with fingers at ``width_m``."""
        frame = grasp_frame(closing, approach)
        signs = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)
        return {name: np.asarray(center_m) + (bc + signs * half) @ frame for name, bc, half in self.boxes(width_m)}
