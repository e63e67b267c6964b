"""Tiny numpy/torch dispatch so every geometry function accepts either array type.

Functions here take and return the same array type they were given; dtype and device follow the input.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

Array = Any  # np.ndarray | torch.Tensor; kept loose because the functions below dispatch at run time


def is_torch(x: Array) -> bool:
    return isinstance(x, torch.Tensor)


def asarray_like(value: Array, like: Array) -> Array:
    """Convert ``value`` to the array type, dtype and device of ``like``."""
    if is_torch(like):
        return torch.as_tensor(value, dtype=like.dtype, device=like.device)
    return np.asarray(value, dtype=like.dtype if np.issubdtype(like.dtype, np.floating) else np.float64)


def as_float(x: Array) -> Array:
    """Floating array of ``x`` (integers become float64 in numpy, float32 in torch)."""
    if is_torch(x):
        return x if x.is_floating_point() else x.float()
    x = np.asarray(x)
    return x if np.issubdtype(x.dtype, np.floating) else x.astype(np.float64)


def cross(a: Array, b: Array) -> Array:
    if is_torch(a):
        # dim=-1 always: the original code's bare torch.cross picked the first size-3 axis (the time axis for T=3)
        a, b = torch.broadcast_tensors(a, b)
        return torch.linalg.cross(a, b, dim=-1)
    return np.cross(a, b, axis=-1)


def norm(x: Array, keepdims: bool = True) -> Array:
    if is_torch(x):
        return torch.linalg.norm(x, dim=-1, keepdim=keepdims)
    return np.linalg.norm(x, axis=-1, keepdims=keepdims)


def normalize(x: Array, eps: float = 1e-12) -> Array:
    n = norm(x)
    if is_torch(x):
        return x / n.clamp_min(eps)
    return x / np.maximum(n, eps)


def transpose(x: Array) -> Array:
    """Swap the last two axes."""
    return x.transpose(-1, -2) if is_torch(x) else np.swapaxes(x, -1, -2)


def stack(xs: list[Array], axis: int) -> Array:
    return torch.stack(xs, dim=axis) if is_torch(xs[0]) else np.stack(xs, axis=axis)




def eye4(batch_shape: tuple[int, ...], like: Array) -> Array:
    if is_torch(like):
        return torch.eye(4, dtype=like.dtype, device=like.device).expand(*batch_shape, 4, 4).clone()
    return np.broadcast_to(np.eye(4, dtype=like.dtype), (*batch_shape, 4, 4)).copy()


def det(x: Array) -> Array:
    return torch.linalg.det(x) if is_torch(x) else np.linalg.det(x)


def to_numpy(x: Array) -> np.ndarray:
    return x.detach().cpu().numpy() if is_torch(x) else np.asarray(x)


def broadcast_shapes(*shapes: tuple[int, ...]) -> tuple[int, ...]:
    return tuple(np.broadcast_shapes(*shapes))


def dot(a: Array, b: Array) -> Array:
    """Dot product over the last axis, keeping it (``(..., 1)``)."""
    return (a * b).sum(-1, keepdim=True) if is_torch(a) else (a * b).sum(-1, keepdims=True)


def where(cond: Array, x: Array, fill: float) -> Array:
    if is_torch(x):
        return torch.where(cond, x, torch.as_tensor(fill, dtype=x.dtype, device=x.device))
    return np.where(cond, x, fill)
