"""Point-cloud operations of PointNet++ in plain vectorised PyTorch (no compiled ops; CPU and CUDA alike):
farthest point sampling, ball query, grouping and 3-NN interpolation.

Conventions: point coordinates are channels-last ``(B, N, 3)``; per-point features are channels-first
``(B, C, N)`` (what ``Conv1d``/``Conv2d`` want). Index tensors are ``int64``.
"""

from __future__ import annotations

import logging

import torch
from torch import Tensor

logger = logging.getLogger(__name__)


BALL_QUERY_CHUNK_ELEMENTS = 1 << 22
"""Ball query processes centres in chunks so that one chunk's ``B × chunk × N`` distance matrix has at most
this many elements (4 194 304). Peak scratch memory is about 13 bytes per element (float distances,
int32 sort keys, a bool mask and a temporary), i.e. ~55 MB; at ``B = 1``, ``N = 20 000`` a chunk is 209 centres."""


# --------------------------------------------------------------------------------------------------------------
# Shape checks and small helpers
# --------------------------------------------------------------------------------------------------------------


def check_xyz(x: Tensor, name: str) -> None:
    if x.ndim != 3 or x.shape[-1] != 3:
        raise ValueError(f"{name}: expected shape (B, N, 3), got {tuple(x.shape)}")
    if not x.is_floating_point():
        raise ValueError(f"{name}: expected a floating-point tensor, got dtype {x.dtype}")


def check_features(f: Tensor, xyz: Tensor, channels: int, name: str) -> None:
    want = (xyz.shape[0], channels, xyz.shape[1])
    if tuple(f.shape) != want:
        raise ValueError(f"{name}: expected shape (B, C, N) = {want}, got {tuple(f.shape)}")


def square_distance(a: Tensor, b: Tensor) -> Tensor:
    """Squared Euclidean distances ``(B, S, N)`` between ``a (B, S, 3)`` and ``b (B, N, 3)``.

    Computed from coordinate differences (not ``|a|² + |b|² - 2 a·b``), so a point's distance to itself is
    exactly 0 and radius tests do not suffer cancellation.
    """
    d = (a[..., 0, None] - b[:, None, :, 0]).square_()
    for k in (1, 2):
        d.add_((a[..., k, None] - b[:, None, :, k]).square_())
    return d


def gather_points(points: Tensor, idx: Tensor) -> Tensor:
    """Pick rows of ``points (B, N, C)`` with ``idx (B, ...)`` → ``(B, ..., C)`` (differentiable in ``points``)."""
    B, _, C = points.shape
    flat = idx.reshape(B, -1, 1).expand(-1, -1, C)
    return points.gather(1, flat).reshape(*idx.shape, C)


def gather_features(features: Tensor, idx: Tensor) -> Tensor:
    """Pick columns of channels-first ``features (B, C, N)`` with ``idx (B, ...)`` → ``(B, C, ...)``."""
    B, C, _ = features.shape
    flat = idx.reshape(B, 1, -1).expand(-1, C, -1)
    return features.gather(2, flat).reshape(B, C, *idx.shape[1:])


# --------------------------------------------------------------------------------------------------------------
# Sampling and neighbourhoods
# --------------------------------------------------------------------------------------------------------------


@torch.no_grad()
def farthest_point_sample(xyz: Tensor, n_samples: int, generator: torch.Generator | None = None) -> Tensor:
    """Farthest point sampling: indices ``(B, n_samples)`` into ``xyz (B, N, 3)``.

    Each step picks, per batch element, the point farthest (largest squared distance) from all picks so far;
    ties go to the lowest index. The first pick is index 0, as in CGN's TF CUDA kernel, unless ``generator``
    is given, in which case each batch element starts at an index drawn from it. The loop over samples is
    inherent; every step is a few vectorised ops over the whole batch.

    Picks are distinct (already-picked points are excluded even when the remaining points coincide with
    them). If ``n_samples >= N`` all ``N`` points are returned in FPS order and the result is padded to
    ``n_samples`` by repeating that order cyclically (``idx[:, j] = idx[:, j % N]``).
    """
    check_xyz(xyz, "xyz")
    B, N, _ = xyz.shape
    if n_samples <= 0:
        raise ValueError(f"n_samples: expected a positive count, got {n_samples}")
    if N == 0:
        raise ValueError("xyz: expected at least one point, got N = 0")
    m = min(n_samples, N)
    pts = xyz.detach().transpose(1, 2).contiguous()  # (B, 3, N): contiguous coordinate planes are faster
    idx = torch.empty(B, m, dtype=torch.long, device=xyz.device)
    dist = torch.full((B, N), float("inf"), dtype=pts.dtype, device=xyz.device)
    if generator is None:
        far = torch.zeros(B, dtype=torch.long, device=xyz.device)
    else:
        far = torch.randint(N, (B,), generator=generator, device=generator.device).to(xyz.device)
    batch = torch.arange(B, device=xyz.device)
    d, diff = torch.empty_like(dist), torch.empty_like(pts)
    for i in range(m):
        idx[:, i] = far
        centre = pts.gather(2, far.view(B, 1, 1).expand(B, 3, 1))  # (B, 3, 1)
        torch.sub(pts, centre, out=diff).square_()
        torch.sum(diff, dim=1, out=d)
        torch.minimum(dist, d, out=dist)
        dist[batch, far] = -1.0  # never pick a point twice; stays -1 because min(-1, d >= 0) = -1
        far = dist.argmax(dim=-1)
    if m < n_samples:
        idx = idx[:, torch.arange(n_samples, device=xyz.device) % N]
    return idx


def _first_within(within: Tensor, d2: Tensor, n_samples: int) -> Tensor:
    """First ``n_samples`` indices (index order) where ``within (B, S, N)``; pad with the first; nearest if none."""
    N = within.shape[-1]
    k = min(n_samples, N)
    # Out-of-radius points get key N, so the k smallest keys are the first k in-radius indices, then N's.
    key = torch.where(within, torch.arange(N, dtype=torch.int32, device=within.device), N)
    idx = key.topk(k, dim=-1, largest=False, sorted=True).values.long()  # (B, S, k), ascending
    first = idx[..., :1].clone()
    empty = first == N
    if bool(empty.any()):
        first[empty] = d2[empty[..., 0]].argmin(dim=-1)
    idx = torch.where(idx == N, first, idx)
    if k < n_samples:
        idx = torch.cat([idx, first.expand(*idx.shape[:-1], n_samples - k)], dim=-1)
    return idx


@torch.no_grad()
def ball_query_multi(
    xyz: Tensor,
    centres: Tensor,
    radii: tuple[float, ...],
    n_samples: tuple[int, ...],
    chunk_size: int | None = None,
) -> list[Tensor]:
    """:func:`ball_query` at several scales at once, sharing each chunk's distance matrix.

    Returns one ``(B, S, n_samples[i])`` index tensor per ``radii[i]``.
    """
    check_xyz(xyz, "xyz")
    check_xyz(centres, "centres")
    if centres.shape[0] != xyz.shape[0]:
        raise ValueError(f"centres: expected batch size {xyz.shape[0]}, got {centres.shape[0]}")
    if len(radii) != len(n_samples):
        raise ValueError(f"expected one n_samples per radius, got {len(radii)} radii and {len(n_samples)} counts")
    if any(not r > 0 for r in radii) or any(k <= 0 for k in n_samples):
        raise ValueError(f"expected positive radii and counts, got radii={radii}, n_samples={n_samples}")
    B, N, _ = xyz.shape
    S = centres.shape[1]
    if N == 0:
        raise ValueError("xyz: expected at least one point, got N = 0")
    if chunk_size is None:
        chunk_size = max(1, BALL_QUERY_CHUNK_ELEMENTS // max(1, B * N))
    xyz, centres = xyz.detach(), centres.detach()
    parts: list[list[Tensor]] = [[] for _ in radii]
    for s0 in range(0, S, chunk_size):
        d2 = square_distance(centres[:, s0 : s0 + chunk_size], xyz)
        for part, r, k in zip(parts, radii, n_samples, strict=True):
            part.append(_first_within(d2 < r * r, d2, k))
    return [
        torch.cat(p, dim=1) if p else centres.new_zeros((B, 0, k), dtype=torch.long)
        for p, k in zip(parts, n_samples, strict=True)
    ]


def ball_query(xyz: Tensor, centres: Tensor, radius: float, n_samples: int, chunk_size: int | None = None) -> Tensor:
    """Neighbour indices ``(B, S, n_samples)`` into ``xyz (B, N, 3)`` around ``centres (B, S, 3)``.

    As CGN's TF kernel: the first ``n_samples`` points (in index order) with squared distance ``< radius²``;
    if fewer are found the rest of the row repeats the first one found. If none is within the radius (cannot
    happen when the centres are a subset of ``xyz``) the row is the nearest point. Centres are processed
    ``chunk_size`` at a time (default: :data:`BALL_QUERY_CHUNK_ELEMENTS` ``// (B·N)``) to bound memory.
    """
    return ball_query_multi(xyz, centres, (radius,), (n_samples,), chunk_size)[0]


def group(xyz: Tensor, centres: Tensor, idx: Tensor, features: Tensor | None = None) -> Tensor:
    """Group neighbourhoods: ``(B, C + 3, S, K)`` from ``idx (B, S, K)`` into ``xyz (B, N, 3)``.

    Channels are the neighbours' features ``(B, C, N)`` (if given) followed by their xyz relative to
    ``centres (B, S, 3)``, in that order as in CGN's ``sample_and_group``.
    """
    rel = gather_points(xyz, idx) - centres[:, :, None, :]  # (B, S, K, 3)
    rel = rel.permute(0, 3, 1, 2)
    if features is None:
        return rel
    return torch.cat([gather_features(features, idx), rel], dim=1)


def interpolate(xyz_to: Tensor, xyz_from: Tensor, features_from: Tensor, k: int = 3) -> Tensor:
    """Inverse-distance interpolation ``(B, C, N_to)`` of ``features_from (B, C, N_from)`` onto ``xyz_to``.

    Weights are ``1 / d²`` over the ``k`` nearest source points (TF ``three_nn`` returns squared distances),
    with ``d²`` clamped at 1e-10 (as TF) and the weights normalised to sum to 1; a target that coincides with a
    source point gets that point's features up to a relative ``1e-10 / d²`` leak from the other neighbours.
    With fewer than ``k`` sources all of them are used.
    """
    check_xyz(xyz_to, "xyz_to")
    check_xyz(xyz_from, "xyz_from")
    check_features(features_from, xyz_from, features_from.shape[1], "features_from")
    B, C, M = features_from.shape
    n_to = xyz_to.shape[1]
    if M == 1:
        return features_from.expand(B, C, n_to)
    with torch.no_grad():
        d2, idx = square_distance(xyz_to, xyz_from).topk(min(k, M), dim=-1, largest=False)
        w = 1.0 / d2.clamp_min(1e-10)
        w = w / w.sum(dim=-1, keepdim=True)  # (B, N_to, k)
    return (gather_features(features_from, idx) * w[:, None]).sum(dim=-1)
