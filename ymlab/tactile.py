"""An idealised tactile sensor on each pad: the gap between the pad's face and the object before the squeeze.

A gel-based tactile sensor (GelSight-like, as in Burgess et al. 2024) pressed onto an object images the
object's height map wherever the object reaches into the gel. The idealisation here: each pad's face is such a
sensor; it reports, on a grid over the face, the gap (m) between the face and the undeformed surface at the
moment the pad first touches, clipped at ``clip_m`` (the gel's depth, beyond which it sees nothing). It ignores
the gel's own mechanics and noise, and the object's deformation under the pad.

The grid lies in the grasp frame (c, a, b) of :func:`ymlab.gripper.grasp_frame`: rows along the approach a
(the pad's length), columns along b (its width), pixel centres at the same (a, b) for both pads, so pixel
(i, j) of pad 0 (at −c) faces pixel (i, j) of pad 1 (at +c). For pad 0 the surface is sampled by rays along
+c, for pad 1 along −c (a z-buffer of the surface projected onto the pad's plane): with s(a, b) the first
crossing's coordinate along c, gap₀ = s − min s and gap₁ = max s − s over the face, so the first touch has
gap 0. Where a ray misses the object the gap reads ``clip_m``.

:func:`gap_maps` is the geometry; :func:`dataset_tactile_maps` gives the maps of a dataset's rows (from its
meshes and grasps), normalised to [0, 1] as the network's input.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .gripper import PadGeometry, grasp_frame

#: the gel's depth (m): gaps beyond it read as this
TACTILE_CLIP_M = 3e-3
#: the grid's pixel pitch on the pad's face (m): 0.5 mm gives 40 × 20 pixels on the default 20 × 10 mm pad
TACTILE_PIXEL_M = 5e-4


def tactile_shape(pad: PadGeometry = PadGeometry(), pixel_m: float = TACTILE_PIXEL_M) -> tuple[int, int]:
    """(rows along the pad's length, columns along its width) of the grid: ⌈length / pitch⌉ × ⌈width / pitch⌉."""
    if not (np.isfinite(pixel_m) and pixel_m > 0):
        raise ValueError(f"the tactile pixel pitch must be a positive length (m), got {pixel_m}")
    return int(np.ceil(pad.length_m / pixel_m - 1e-9)), int(np.ceil(pad.width_m / pixel_m - 1e-9))


def _first_crossings(vertices_cab: np.ndarray, faces: np.ndarray, pa: np.ndarray, pb: np.ndarray):
    """For each point (pa, pb) of the (a, b) plane: the smallest and the largest c at which the line along c
    through it crosses the triangles (NaN where it crosses none). ``vertices_cab`` holds the vertices' (c, a, b)."""
    lo, hi = np.full(pa.shape, np.inf), np.full(pa.shape, -np.inf)
    tri = vertices_cab[faces]  # (T, 3 corners, 3)
    a_lo, a_hi = tri[:, :, 1].min(1), tri[:, :, 1].max(1)
    b_lo, b_hi = tri[:, :, 2].min(1), tri[:, :, 2].max(1)
    near = (a_hi >= pa.min()) & (a_lo <= pa.max()) & (b_hi >= pb.min()) & (b_lo <= pb.max())
    for t in tri[near]:
        (c0, a0, b0), (c1, a1, b1), (c2, a2, b2) = t
        det = (a1 - a0) * (b2 - b0) - (a2 - a0) * (b1 - b0)
        if abs(det) < 1e-18:  # seen edge-on: no area to cross
            continue
        w1 = ((pa - a0) * (b2 - b0) - (a2 - a0) * (pb - b0)) / det
        w2 = ((a1 - a0) * (pb - b0) - (pa - a0) * (b1 - b0)) / det
        w0 = 1 - w1 - w2
        inside = (w0 >= -1e-12) & (w1 >= -1e-12) & (w2 >= -1e-12)
        c = w0 * c0 + w1 * c1 + w2 * c2
        lo = np.where(inside, np.minimum(lo, c), lo)
        hi = np.where(inside, np.maximum(hi, c), hi)
    hit = np.isfinite(lo)
    return np.where(hit, lo, np.nan), np.where(hit, hi, np.nan)


def gap_maps(vertices_m, faces, center_m, closing, approach, pad: PadGeometry = PadGeometry(), pixel_m: float = TACTILE_PIXEL_M,
             clip_m: float = TACTILE_CLIP_M) -> np.ndarray:
    """The two pads' gap maps (2, rows, columns) in m, each in [0, ``clip_m``] (see the module docstring), for a
    closed triangle surface (``vertices_m`` (n, 3), ``faces`` (m, 3)) and a grasp (centre in m, closing and
    approach vectors, object frame). ValueError where a pad's face sees no surface at all."""
    if not (np.isfinite(clip_m) and clip_m > 0):
        raise ValueError(f"clip_m must be a positive depth (m), got {clip_m}")
    frame = grasp_frame(closing, approach)
    rel = np.asarray(vertices_m, float) - np.asarray(center_m, float)
    rows, cols = tactile_shape(pad, pixel_m)
    a = (np.arange(rows) + 0.5) * (pad.length_m / rows) - pad.length_m / 2
    b = (np.arange(cols) + 0.5) * (pad.width_m / cols) - pad.width_m / 2
    pa, pb = np.meshgrid(a, b, indexing="ij")
    lo, hi = _first_crossings(rel @ frame.T, np.asarray(faces), pa, pb)
    if np.isnan(lo).all():
        raise ValueError("gap_maps: neither pad's face sees the surface (is the grasp centre on the object?)")
    gaps = np.stack([lo - np.nanmin(lo), np.nanmax(hi) - hi])
    return np.clip(np.where(np.isnan(gaps), clip_m, gaps), 0.0, clip_m)


def dataset_tactile_maps(folder: str | Path, index, rows, pixel_m: float = TACTILE_PIXEL_M, clip_m: float = TACTILE_CLIP_M) -> np.ndarray:
    """The tactile input of a dataset's ``rows`` (N, 2, rows, columns): :func:`gap_maps` / ``clip_m`` (0: touching,
    1: the gel sees nothing), from the surfaces of the folder's meshes (the undeformed meshes its FEM used) and its
    grasps, computed once per (object, grasp) and shared by that grasp's samples. ``rows`` are positions in
    ``index``."""
    from .store import DatasetFolder

    store = DatasetFolder(folder)
    pad = store.config().squeeze.gripper.pad
    sub = index.iloc[np.asarray(rows)].reset_index(drop=True)  # labels = positions in rows (a row may repeat)
    out = np.zeros((len(sub), 2, *tactile_shape(pad, pixel_m)), np.float32)
    for obj, g in sub.groupby("object", sort=False):
        surface, grasps = store.mesh(obj).surface(), store.grasps(obj)
        for gid, gg in g.groupby("grasp_id", sort=False):
            grasp = grasps[int(gid)]
            try:
                maps = gap_maps(surface.vertices, surface.faces, grasp.center_m, grasp.closing, grasp.approach, pad, pixel_m, clip_m)
            except ValueError as e:
                raise ValueError(f"{folder}: {obj} grasp {gid}: {e}") from e
            out[gg.index.to_numpy()] = normalised_maps(maps, clip_m)
    return out


def normalised_maps(maps_m, clip_m: float = TACTILE_CLIP_M, shape: tuple[int, int] | None = None) -> np.ndarray:
    """The network's tactile input from two gap maps in m (2, rows, columns; pad 0, the one at −c that closes
    along c, first): gap / ``clip_m`` in [0, 1], a gap beyond the clip or NaN (the gel sees nothing there) read as
    1. ValueError for another shape than ``shape`` (where given) or a negative or infinite gap."""
    maps = np.asarray(maps_m, float)
    if maps.ndim != 3 or maps.shape[0] != 2 or (shape is not None and maps.shape[1:] != tuple(shape)):
        want = f"(2, {shape[0]}, {shape[1]})" if shape is not None else "(2, rows, columns)"
        raise ValueError(f"tactile: gap maps of shape {maps.shape}; the model takes {want}: pad 0's and pad 1's gaps (m) on the "
                         f"grid of ymlab.tactile ({TACTILE_PIXEL_M} m pixels, rows along the pad's length)")
    seen = ~np.isnan(maps)
    if np.isinf(maps).any() or (maps[seen] < 0).any():
        raise ValueError("tactile: gaps must be finite and >= 0 m (NaN where the sensor sees nothing)")
    return (np.minimum(np.where(seen, maps, clip_m), clip_m) / clip_m).astype(np.float32)


def contact_share(maps, gap_m: float, clip_m: float = TACTILE_CLIP_M) -> np.ndarray:
    """Per row of normalised maps (N, 2, rows, columns) as :func:`dataset_tactile_maps` gives them: the share of the
    pads' faces (both pads together) where the gap is at most ``gap_m`` (m), i.e. what the pads would touch if the
    object did not deform. ``gap_m`` must lie in (0, ``clip_m``]."""
    return _touched(maps, gap_m, clip_m).mean(axis=(1, 2, 3))


def _touched(maps, gap_m: float, clip_m: float) -> np.ndarray:
    """Boolean (N, 2, rows, columns): where normalised maps show a gap of at most ``gap_m`` (m)."""
    if not (np.isfinite(gap_m) and 0 < gap_m <= clip_m):
        raise ValueError(f"gap_m must lie in (0, {clip_m}] m (the maps are clipped there), got {gap_m}")
    maps = np.asarray(maps)
    if maps.ndim != 4 or maps.shape[1] != 2:
        raise ValueError(f"maps must be (N, 2 pads, rows, columns), got shape {maps.shape}")
    return maps <= gap_m / clip_m + 1e-7


def free_edge_m(maps, gap_m: float, clip_m: float = TACTILE_CLIP_M, pixel_m: float = TACTILE_PIXEL_M) -> np.ndarray:
    """Per row of normalised maps (N, 2, rows, columns): the length (m) of the touched region's outline that lies
    inside the pads' faces, both pads summed, the touched region being where the gap is at most ``gap_m`` (m) as in
    :func:`contact_share`. It counts the sides between a touched and an untouched pixel (× ``pixel_m``, the maps'
    pitch: :data:`TACTILE_PIXEL_M` for maps made with the default), so an outline at an angle θ to the grid reads
    |cos θ| + |sin θ| times its length (up to √2 ×).

    What it measures: a pad that overhangs an object's edge touches a region bounded by that edge inside the face
    (a free surface beside the pressed patch), where a pad wholly on a face touches all of it and reads 0; on a
    curved object it is the pressed patch's perimeter."""
    if not (np.isfinite(pixel_m) and pixel_m > 0):
        raise ValueError(f"the tactile pixel pitch must be a positive length (m), got {pixel_m}")
    touched = _touched(maps, gap_m, clip_m)
    sides = (touched[:, :, 1:, :] != touched[:, :, :-1, :]).sum(axis=(1, 2, 3)) + (touched[:, :, :, 1:] != touched[:, :, :, :-1]).sum(axis=(1, 2, 3))
    return sides * pixel_m
