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
