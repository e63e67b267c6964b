"""Point labels (paper Eq. 12): a point is positive within r of a contact of a positive scene grasp."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree


@dataclass
class PointLabels:
    """Per-point labels for ``(..., P)`` points."""

    positive: np.ndarray  # (..., P) bool
    grasp_index: np.ndarray  # (..., P) int64, the grasp owning the nearest contact; -1 on negative points
    width: np.ndarray  # (..., P) float32 contact width of that grasp, metres (0 where negative)


def label_points(points: np.ndarray, contacts: np.ndarray, radius: float = 0.005) -> PointLabels:
    """Label ``points (..., P, 3)`` against grasp contacts ``(W, 2, 3)`` in the same frame.

    A KD-tree over the 2W contacts answers each nearest-contact query; no P × W distance matrix is built.
    The nearest contact's grasp gives the index (used to match ADD-S targets) and the width label.
    """
    shape = points.shape[:-1]
    flat = points.reshape(-1, 3)
    if len(contacts) == 0 or len(flat) == 0:
        return PointLabels(np.zeros(shape, bool), np.full(shape, -1, np.int64), np.zeros(shape, np.float32))
    tree = cKDTree(contacts.reshape(-1, 3))
    # the bound lets far points stop searching early (2x faster); they come back with dist = inf
    dist, idx = tree.query(flat, k=1, distance_upper_bound=radius)
    positive = dist < radius
    grasp = np.where(positive, idx // 2, -1).astype(np.int64)
    widths = np.linalg.norm(contacts[:, 1] - contacts[:, 0], axis=-1).astype(np.float32)
    return PointLabels(
        positive.reshape(shape),
        grasp.reshape(shape),
        np.where(positive, widths[np.maximum(grasp, 0)], 0.0).astype(np.float32).reshape(shape),
    )
