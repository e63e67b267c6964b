"""Rigid transforms (SE(3)) as 4x4 homogeneous matrices, batched, for numpy and torch.

Naming: ``T_a_b`` maps points expressed in frame ``b`` into frame ``a``, so compositions cancel visibly:
``T_world_obj = T_world_cam @ T_cam_obj``. All functions broadcast over leading batch axes ``(...)``.
"""

from __future__ import annotations

import numpy as np

from . import _backend as B
from ._backend import Array


def check_shape(x: Array, tail: tuple[int, ...], name: str) -> None:
    """Raise ``ValueError`` unless ``x`` has trailing shape ``tail`` (``-1`` matches any size)."""
    shape = tuple(x.shape)
    ok = len(shape) >= len(tail) and all(
        t in (-1, s) for t, s in zip(tail, shape[len(shape) - len(tail) :], strict=True)
    )
    if not ok:
        want = "(..., " + ", ".join("N" if t == -1 else str(t) for t in tail) + ")"
        raise ValueError(f"{name}: expected shape {want}, got {shape}")


def make_transform(R: Array, t: Array) -> Array:
    """Build ``T (..., 4, 4)`` from rotation ``R (..., 3, 3)`` and translation ``t (..., 3)``."""
    check_shape(R, (3, 3), "R")
    check_shape(t, (3,), "t")
    batch = B.broadcast_shapes(tuple(R.shape[:-2]), tuple(t.shape[:-1]))
    T = B.eye4(batch, B.as_float(R))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    return T


def invert(T_a_b: Array) -> Array:
    """Inverse of a rigid transform: ``T_b_a (..., 4, 4)``, using R^T rather than a general inverse."""
    check_shape(T_a_b, (4, 4), "T")
    R = T_a_b[..., :3, :3]
    t = T_a_b[..., :3, 3:4]
    Rt = B.transpose(R)
    return make_transform(Rt, (-(Rt @ t))[..., 0])


def compose(T_a_b: Array, T_b_c: Array) -> Array:
    """``T_a_c = T_a_b @ T_b_c`` (broadcast over batch axes)."""
    check_shape(T_a_b, (4, 4), "T_a_b")
    check_shape(T_b_c, (4, 4), "T_b_c")
    return T_a_b @ T_b_c


def transform_points(T_a_b: Array, points_b: Array) -> Array:
    """Map points ``(..., N, 3)`` in frame b to frame a with ``T_a_b (..., 4, 4)``."""
    check_shape(T_a_b, (4, 4), "T")
    check_shape(points_b, (3,), "points")
    R = T_a_b[..., :3, :3]
    t = T_a_b[..., None, :3, 3]
    Rt = B.transpose(R)
    if not B.is_torch(Rt):
        Rt = np.ascontiguousarray(Rt)  # numpy's matmul takes a slow path on a transposed view
    return points_b @ Rt + t


def rotate_vectors(T_a_b: Array, vectors_b: Array) -> Array:
    """Rotate direction vectors ``(..., N, 3)`` (no translation) with ``T_a_b (..., 4, 4)``."""
    check_shape(T_a_b, (4, 4), "T")
    return vectors_b @ B.transpose(T_a_b[..., :3, :3])


def rigidity_error(T: Array) -> tuple[float, float, float]:
    """Worst ``|R^T R - I|``, worst ``|det R - 1|`` and worst ``|bottom row - [0 0 0 1]|`` over the batch."""
    T = B.as_float(T)
    R = T[..., :3, :3]
    eye = B.asarray_like([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]], R)
    ortho = abs(B.to_numpy(B.transpose(R) @ R - eye)).max(initial=0.0)
    det = abs(B.to_numpy(B.det(R)) - 1.0).max(initial=0.0)
    bottom = abs(B.to_numpy(T[..., 3, :]) - [0.0, 0.0, 0.0, 1.0]).max(initial=0.0)
    return float(ortho), float(det), float(bottom)


def check_rigid(T: Array, name: str = "T", atol: float = 1e-4) -> None:
    """Raise ``ValueError`` unless every matrix in ``T (..., 4, 4)`` is a finite rigid transform.

    The message names the offending property (shape, non-finite entries, non-orthonormal rotation,
    reflection, bad bottom row) and its size, so a wrong camera pose is caught where it enters.
    """
    check_shape(T, (4, 4), name)
    Tn = B.to_numpy(T).astype(float)
    if not (Tn == Tn).all() or abs(Tn).max(initial=0.0) == float("inf"):
        raise ValueError(f"{name}: expected a finite rigid transform, got NaN or inf entries")
    ortho, det, bottom = rigidity_error(Tn)
    if bottom > atol:
        raise ValueError(f"{name}: expected bottom row [0, 0, 0, 1], off by {bottom:.3g}")
    if ortho > atol:
        raise ValueError(f"{name}: expected an orthonormal rotation, |R^T R - I| = {ortho:.3g} > {atol}")
    if det > atol:
        raise ValueError(f"{name}: expected det(R) = +1 (no reflection), |det - 1| = {det:.3g}")


def latest_frame_transforms(T_world_cams: Array) -> Array:
    """Transforms ``T_latest_i (T, 4, 4)`` that move frame i's camera points into the newest camera frame.

    ``T_world_cams (T, 4, 4)`` are the per-frame camera poses in time order, the last being the newest
    (paper Eq. 5): ``T_latest_i = inv(T_world_latest) @ T_world_i``.
    """
    check_shape(T_world_cams, (4, 4), "T_world_cams")
    return compose(invert(T_world_cams[..., -1:, :, :]), T_world_cams)


def points_to_latest_frame(points_cam: Array, T_world_cams: Array) -> Array:
    """Express each frame's camera-frame points ``(T, P, 3)`` in the newest camera frame (Eq. 5)."""
    check_shape(points_cam, (-1, 3), "points_cam")
    if points_cam.shape[-3] != T_world_cams.shape[-3]:
        raise ValueError(
            f"points_cam has {points_cam.shape[-3]} frames but T_world_cams has {T_world_cams.shape[-3]}"
        )
    return transform_points(latest_frame_transforms(T_world_cams), points_cam)
