"""Pure-PyTorch PointNet++ MSG backbone configured as Contact-GraspNet (CGN) configures it.

The point operations live in :mod:`.point_ops` (no compiled ops, so the module runs unchanged on CPU and
CUDA; same channels-last / channels-first conventions).

The configuration follows the original TensorFlow CGN (``config.yaml`` / ``get_model`` with
``asymmetric_model: true``), not the public PyTorch port: three MSG set-abstraction levels
(2048 / 512 / 128 centroids), one group-all level, then feature propagation l4→l3→l2→l1 with MLPs
``[256, 256]``, ``[256, 128]``, ``[128, 128, 128]`` in that order, giving a 128-d feature at each of the
2048 first-level points, where CGN makes its predictions.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, fields

import torch
from torch import Tensor, nn

from .point_ops import (
    ball_query_multi,
    check_features,
    check_xyz,
    farthest_point_sample,
    gather_points,
    group,
    interpolate,
)

logger = logging.getLogger(__name__)

__all__ = ["FeaturePropagation", "PointNet2MSG", "PointNet2MSGConfig", "SetAbstractionAll", "SetAbstractionMSG",
           "farthest_point_sample"]


# --------------------------------------------------------------------------------------------------------------
# Modules
# --------------------------------------------------------------------------------------------------------------


def _shared_mlp(in_channels: int, widths: tuple[int, ...], dim: int) -> nn.Sequential:
    """1x1 conv + BN + ReLU per width (``dim`` 1 or 2); conv bias is redundant before BN and omitted."""
    conv, bn = (nn.Conv1d, nn.BatchNorm1d) if dim == 1 else (nn.Conv2d, nn.BatchNorm2d)
    layers: list[nn.Module] = []
    for w in widths:
        layers += [conv(in_channels, w, 1, bias=False), bn(w), nn.ReLU(inplace=True)]
        in_channels = w
    return nn.Sequential(*layers)


class SetAbstractionMSG(nn.Module):
    """Multi-scale-grouping set abstraction: FPS to ``n_centres``, then per scale ball query → group → MLP → max.

    ``forward(xyz (B, N, 3), features (B, in_channels, N) | None) -> (centres (B, S, 3), (B, out_channels, S))``
    with ``out_channels = sum(mlp[-1] for mlp in mlps)`` (scales concatenated in order).
    """

    def __init__(
        self,
        n_centres: int,
        radii: tuple[float, ...],
        n_samples: tuple[int, ...],
        mlps: tuple[tuple[int, ...], ...],
        in_channels: int = 0,
    ) -> None:
        super().__init__()
        if not len(radii) == len(n_samples) == len(mlps) > 0:
            raise ValueError(
                f"expected as many radii, n_samples and mlps (>= 1), got {len(radii)}, {len(n_samples)}, {len(mlps)}"
            )
        self.n_centres = n_centres
        self.radii = tuple(radii)
        self.n_samples = tuple(n_samples)
        self.in_channels = in_channels
        self.mlps = nn.ModuleList(_shared_mlp(in_channels + 3, tuple(m), dim=2) for m in mlps)
        self.out_channels = sum(m[-1] for m in mlps)

    def forward(self, xyz: Tensor, features: Tensor | None = None) -> tuple[Tensor, Tensor]:
        check_xyz(xyz, "xyz")
        if self.in_channels:
            if features is None:
                raise ValueError(f"features: expected shape (B, {self.in_channels}, N), got None")
            check_features(features, xyz, self.in_channels, "features")
        elif features is not None:
            raise ValueError(f"features: expected None (in_channels = 0), got shape {tuple(features.shape)}")
        centres = gather_points(xyz, farthest_point_sample(xyz, self.n_centres))
        neighbours = ball_query_multi(xyz, centres, self.radii, self.n_samples)
        out = [
            mlp(group(xyz, centres, idx, features)).amax(dim=-1) for mlp, idx in zip(self.mlps, neighbours, strict=True)
        ]
        return centres, torch.cat(out, dim=1)


class SetAbstractionAll(nn.Module):
    """Group-all set abstraction: all points (absolute xyz, then features) → MLP → max → one global feature.

    ``forward(xyz (B, N, 3), features (B, in_channels, N)) -> (zeros (B, 1, 3), (B, mlp[-1], 1))``; the single
    output point sits at the origin, as in CGN's ``sample_and_group_all``.
    """

    def __init__(self, mlp: tuple[int, ...], in_channels: int) -> None:
        super().__init__()
        self.in_channels = in_channels
        self.mlp = _shared_mlp(in_channels + 3, tuple(mlp), dim=2)
        self.out_channels = mlp[-1]

    def forward(self, xyz: Tensor, features: Tensor | None = None) -> tuple[Tensor, Tensor]:
        check_xyz(xyz, "xyz")
        grouped = xyz.transpose(1, 2)
        if self.in_channels:
            if features is None:
                raise ValueError(f"features: expected shape (B, {self.in_channels}, N), got None")
            check_features(features, xyz, self.in_channels, "features")
            grouped = torch.cat([grouped, features], dim=1)
        out = self.mlp(grouped[:, :, None, :]).amax(dim=-1)  # (B, C, 1)
        return xyz.new_zeros(xyz.shape[0], 1, 3), out


class FeaturePropagation(nn.Module):
    """3-NN inverse-distance interpolation from a coarse level, concatenated with skip features, then an MLP.

    ``forward(xyz_fine (B, N, 3), xyz_coarse (B, M, 3), skip (B, skip_channels, N) | None,
    coarse (B, coarse_channels, M)) -> (B, mlp[-1], N)``. Channel order: interpolated, then skip (as TF).
    """

    def __init__(self, coarse_channels: int, skip_channels: int, mlp: tuple[int, ...]) -> None:
        super().__init__()
        self.coarse_channels = coarse_channels
        self.skip_channels = skip_channels
        self.mlp = _shared_mlp(coarse_channels + skip_channels, tuple(mlp), dim=1)
        self.out_channels = mlp[-1]

    def forward(self, xyz_fine: Tensor, xyz_coarse: Tensor, skip: Tensor | None, coarse: Tensor) -> Tensor:
        check_features(coarse, xyz_coarse, self.coarse_channels, "coarse")
        x = interpolate(xyz_fine, xyz_coarse, coarse)
        if self.skip_channels:
            if skip is None:
                raise ValueError(f"skip: expected shape (B, {self.skip_channels}, N), got None")
            check_features(skip, xyz_fine, self.skip_channels, "skip")
            x = torch.cat([x, skip], dim=1)
        return self.mlp(x)


# --------------------------------------------------------------------------------------------------------------
# Configuration and backbone
# --------------------------------------------------------------------------------------------------------------


def _tuplify(x):
    return tuple(_tuplify(v) for v in x) if isinstance(x, list | tuple) else x


@dataclass(frozen=True)
class PointNet2MSGConfig:
    """PointNet++ MSG backbone configuration; the defaults are Contact-GraspNet's (TF ``config.yaml``).

    Level ``i`` (``i = 0..L-1``) is an MSG set abstraction with ``n_centres[i]`` FPS centroids and, per scale,
    ``radii[i][j]``, ``n_samples[i][j]`` and MLP ``sa_mlps[i][j]``; then a group-all level with ``global_mlp``;
    then ``L`` feature-propagation MLPs ``fp_mlps``, coarsest first (global → level L-1, ..., level 1 → level 0).
    """

    num_points: int = 20_000
    """Input points per cloud (CGN resamples every cloud to this many; the backbone accepts any N)."""
    n_centres: tuple[int, ...] = (2048, 512, 128)
    """FPS centroids per MSG level; the first is the number of output (prediction) points."""
    radii: tuple[tuple[float, ...], ...] = ((0.02, 0.04, 0.08), (0.04, 0.08, 0.16), (0.08, 0.16, 0.32))
    """Ball-query radii per level and scale, metres."""
    n_samples: tuple[tuple[int, ...], ...] = ((32, 64, 128), (64, 64, 128), (64, 64, 128))
    """Neighbours per ball, per level and scale."""
    sa_mlps: tuple[tuple[tuple[int, ...], ...], ...] = (
        ((32, 32, 64), (64, 64, 128), (64, 96, 128)),
        ((64, 64, 128), (128, 128, 256), (128, 128, 256)),
        ((64, 64, 128), (128, 128, 256), (128, 128, 256)),
    )
    """Shared-MLP widths per level and scale."""
    global_mlp: tuple[int, ...] = (256, 512, 1024)
    """Group-all MLP widths."""
    fp_mlps: tuple[tuple[int, ...], ...] = ((256, 256), (256, 128), (128, 128, 128))
    """Feature-propagation MLP widths, coarsest first (TF ``pointnet_fp_modules[0..2]``, in that order)."""
    in_channels: int = 0
    """Extra per-point input features besides xyz (CGN: 0, xyz only)."""

    def __post_init__(self) -> None:
        for f in fields(self):
            object.__setattr__(self, f.name, _tuplify(getattr(self, f.name)))
        L = len(self.n_centres)
        if L == 0:
            raise ValueError("n_centres: expected at least one level, got none")
        for name in ("radii", "n_samples", "sa_mlps", "fp_mlps"):
            if len(getattr(self, name)) != L:
                raise ValueError(f"{name}: expected {L} levels (one per n_centres), got {len(getattr(self, name))}")
        if self.num_points <= 0:
            raise ValueError(f"num_points: expected a positive count, got {self.num_points}")
        if any(n <= 0 for n in self.n_centres) or list(self.n_centres) != sorted(self.n_centres, reverse=True):
            raise ValueError(f"n_centres: expected positive, non-increasing counts, got {self.n_centres}")
        if self.n_centres[0] > self.num_points:
            raise ValueError(f"n_centres[0]: expected <= num_points = {self.num_points}, got {self.n_centres[0]}")
        for i, (r, k, m) in enumerate(zip(self.radii, self.n_samples, self.sa_mlps, strict=True)):
            if not len(r) == len(k) == len(m) > 0:
                raise ValueError(
                    f"level {i}: expected as many radii, n_samples and mlps (>= 1), got {len(r)}, {len(k)}, {len(m)}"
                )
            if any(not x > 0 for x in r) or any(x <= 0 for x in k):
                raise ValueError(f"level {i}: expected positive radii and n_samples, got {r} and {k}")
        widths = [self.global_mlp, *self.fp_mlps, *(m for level in self.sa_mlps for m in level)]
        if any(len(w) == 0 or any(c <= 0 for c in w) for w in widths):
            raise ValueError(f"MLP widths: expected non-empty lists of positive widths, got {widths}")
        if self.in_channels < 0:
            raise ValueError(f"in_channels: expected >= 0, got {self.in_channels}")

    @classmethod
    def contact_graspnet(cls) -> PointNet2MSGConfig:
        """Contact-GraspNet's configuration (the defaults): 20 000 points in, 2048 × 128-d features out."""
        return cls()

    @classmethod
    def cpu(cls) -> PointNet2MSGConfig:
        """A CPU-sized variant: 2048 points in, 512 / 128 / 32 centroids, halved nsamples and SA widths.

        Radii are CGN's (same metric scale); the output is 512 × 128-d, so CGN's heads fit unchanged.
        """
        return cls(
            num_points=2048,
            n_centres=(512, 128, 32),
            n_samples=((16, 32, 64), (32, 32, 64), (32, 32, 64)),
            sa_mlps=(
                ((16, 16, 32), (32, 32, 64), (32, 48, 64)),
                ((32, 32, 64), (64, 64, 128), (64, 64, 128)),
                ((32, 32, 64), (64, 64, 128), (64, 64, 128)),
            ),
            global_mlp=(128, 256, 512),
            fp_mlps=((256, 128), (128, 128), (128, 128, 128)),
        )

    @property
    def out_channels(self) -> int:
        """Channels of the per-point output feature (``fp_mlps[-1][-1]``; 128 for CGN)."""
        return self.fp_mlps[-1][-1]


class PointNet2MSG(nn.Module):
    """PointNet++ MSG encoder-decoder returning features at the first-level FPS points, as CGN predicts there.

    ``forward(xyz (B, N, 3), features (B, in_channels, N) | None = None)
    -> (xyz_out (B, n_centres[0], 3), feats (B, out_channels, n_centres[0]))``. For CGN's configuration that is
    ``(B, 2048, 3)`` and ``(B, 128, 2048)``; ``xyz_out[:, j]`` is the point whose feature is ``feats[:, :, j]``.
    """

    def __init__(self, cfg: PointNet2MSGConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg = cfg or PointNet2MSGConfig()
        self.sa = nn.ModuleList()
        channels = [cfg.in_channels]
        for n, r, k, m in zip(cfg.n_centres, cfg.radii, cfg.n_samples, cfg.sa_mlps, strict=True):
            self.sa.append(SetAbstractionMSG(n, r, k, m, in_channels=channels[-1]))
            channels.append(self.sa[-1].out_channels)
        self.sa_all = SetAbstractionAll(cfg.global_mlp, in_channels=channels[-1])
        self.fp = nn.ModuleList()
        coarse = self.sa_all.out_channels
        for level, mlp in zip(range(len(cfg.n_centres), 0, -1), cfg.fp_mlps, strict=True):
            self.fp.append(FeaturePropagation(coarse, channels[level], mlp))
            coarse = self.fp[-1].out_channels
        self.out_channels = cfg.out_channels
        logger.debug(
            "PointNet2MSG: %d parameters, out %d channels", sum(p.numel() for p in self.parameters()), self.out_channels
        )

    def forward(self, xyz: Tensor, features: Tensor | None = None) -> tuple[Tensor, Tensor]:
        check_xyz(xyz, "xyz")
        xyzs, feats = [xyz], [features]
        for sa in self.sa:
            x, f = sa(xyzs[-1], feats[-1])
            xyzs.append(x)
            feats.append(f)
        g_xyz, g = self.sa_all(xyzs[-1], feats[-1])
        for fp, level in zip(self.fp, range(len(self.sa), 0, -1), strict=True):
            g = fp(xyzs[level], g_xyz, feats[level], g)
            g_xyz = xyzs[level]
        return xyzs[1], g
