"""Exact overlap of oriented boxes (separating-axis test), batched, for solid fixtures such as a bin's walls.

Two convex boxes are disjoint exactly when their projections are disjoint on one of 15 axes: the 3 face
normals of each and the 9 cross products of an edge of one with an edge of the other. A fixture made of boxes
is then checked exactly; a point sample of its surface (what a scene's grasp filter uses for the objects) can
let a finger through a wall between two samples. Bins were checked with 8 000 surface points (~9 mm apart)
until 2026-12-22: on 10 generated bin scenes (MuJoCo 4.2 settling) that kept 150 grasps, the exact test 141,
and one of the nine had a finger 2 mm or more inside a wall (a bin test failed on it under MuJoCo 4.2).
"""

from __future__ import annotations

import numpy as np

PARALLEL_EPS = 1e-9
"""Cross products shorter than this are dropped (parallel edges): the face normals already separate there."""


def boxes_overlap(T_a: np.ndarray, extents_a: np.ndarray, T_b: np.ndarray, extents_b: np.ndarray,
                  margin: float = 0.0) -> np.ndarray:
    """Whether box ``a`` and box ``b`` share a point, broadcast over leading axes.

    ``T_a, T_b (..., 4, 4)``: box frames (centre and axes) in one common frame; ``extents (..., 3)``: full side
    lengths. ``margin`` grows every box of ``a`` by that much on each side (negative: shrinks), so touching
    faces count as overlapping at ``margin >= 0``.
    """
    T_a, T_b = np.asarray(T_a, dtype=float), np.asarray(T_b, dtype=float)
    half_a = np.asarray(extents_a, dtype=float) / 2 + margin
    half_b = np.asarray(extents_b, dtype=float) / 2
    Ra, Rb = T_a[..., :3, :3], T_b[..., :3, :3]  # columns: box axes
    d = T_b[..., :3, 3] - T_a[..., :3, 3]
    Ra, Rb = np.broadcast_arrays(Ra, Rb)  # the axes are concatenated below; d broadcasts in the products
    cross = np.cross(Ra[..., :, :, None], Rb[..., :, None, :], axisa=-3, axisb=-3, axisc=-3)  # (..., 3, 3, 3)
    axes = np.concatenate([Ra, Rb, cross.reshape(*cross.shape[:-2], 9)], axis=-1)  # (..., 3, 15)
    norm = np.linalg.norm(axes, axis=-2)
    usable = norm > PARALLEL_EPS
    gap = np.abs(np.einsum("...i,...ik->...k", d, axes))
    reach_a = np.einsum("...j,...jk->...k", half_a, np.abs(np.einsum("...ij,...ik->...jk", Ra, axes)))
    reach_b = np.einsum("...j,...jk->...k", half_b, np.abs(np.einsum("...ij,...ik->...jk", Rb, axes)))
    separated = usable & (gap > reach_a + reach_b + 1e-12 * norm)
    return ~separated.any(axis=-1)


def boxes_hit(T_frame_boxes: np.ndarray, extents: np.ndarray, obstacles: list[tuple[np.ndarray, np.ndarray]],
              margin: float = 0.0) -> np.ndarray:
    """Whether each pose's set of boxes overlaps any obstacle box: ``(M,)`` bool.

    ``T_frame_boxes (M, K, 4, 4)``: each pose's ``K`` boxes (e.g. a gripper's palm and fingers) in the
    obstacles' frame, ``extents (K, 3)``; ``obstacles``: ``(T_frame_box (4, 4), extents (3,))`` pairs.
    """
    T = np.asarray(T_frame_boxes, dtype=float)
    if T.ndim != 4 or T.shape[-2:] != (4, 4):
        raise ValueError(f"T_frame_boxes: expected shape (M, K, 4, 4), got {T.shape}")
    out = np.zeros(T.shape[0], dtype=bool)
    for T_obs, ext_obs in obstacles:
        out |= boxes_overlap(T, extents, np.asarray(T_obs)[None, None], np.asarray(ext_obs)[None, None],
                             margin).any(axis=1)
    return out


def in_box(points: np.ndarray, box) -> np.ndarray:
    """``(N,)``: whether each of ``points (N, 3)`` lies in the axis-aligned ``box`` (x/y/z minima, then maxima;
    compared in its own dtype where it is an array, else in float64), faces included. Compared one coordinate
    column at a time: broadcasting ``(N, 3)`` against the bounds and reducing rows of three took 4x as long
    (1.7 ms on a 55 000-point frame)."""
    box = box if isinstance(box, np.ndarray) else np.asarray(box, dtype=np.float64)
    inside = (points[:, 0] >= box[0]) & (points[:, 0] <= box[3])
    for axis in (1, 2):
        inside &= points[:, axis] >= box[axis]
        inside &= points[:, axis] <= box[axis + 3]
    return inside
