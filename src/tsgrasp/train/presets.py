"""Named training presets: model, data and optimisation settings that belong together.

``paper`` presets follow the paper (MinkUNet14A widths, 45 000 points per frame, batch as the original).
``cpu`` presets are what the shipped weights were trained with on a 2-core CPU in about an hour: a
narrower U-Net, a 3^D stem (see ``benchmarks/model.py`` for the 5 vs 3 stem timing), 12 000 points per frame
and a crop to the tabletop workspace, which doubles the share of points that lie on objects (~1 % → ~2 %
positives), and Adam at 1e-3 instead of the paper's 2.5e-4: the paper's rate is tuned for 100 GPU epochs,
an hour on a CPU is a few epochs. Their loss keeps the hardest quarter of the BCE terms, as Contact-GraspNet's
(chosen by experiment: +5-7 % AP over the paper's average of every term at the same budget,
``reports/loss-balance``); ``--bce-top-fraction 1`` trains with the paper's.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

from ..data.dataset import DatasetConfig
from ..model.heads import HeadConfig
from ..model.losses import LossConfig
from ..model.net import TSGraspConfig
from ..model.unet import UNetConfig

#: World-frame crop (x_min, y_min, z_min, x_max, y_max, z_max) around the 0.6 m support area, metres.
TABLETOP_WORKSPACE = (-0.4, -0.4, -0.02, 0.4, 0.4, 0.4)


@dataclass(frozen=True)
class Preset:
    """Everything a training run needs besides paths and budgets."""

    name: str
    model: object  # TSGraspConfig or a Contact-GraspNet config
    data: DatasetConfig = field(default_factory=DatasetConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    batch_size: int = 8
    lr: float = 2.5e-4
    lr_decay: float = 0.99
    epochs: int = 100


#: The CPU presets' loss: BCE over the hardest 25 % of points (hard-negative mining), ADD-S and width as the paper's.
HARD_BCE = LossConfig(bce_top_fraction=0.25)


def cpu_unet(D: int) -> UNetConfig:
    return UNetConfig(widths=(16, 32, 64, 64, 64, 48, 32, 32), init_dim=16, out_dim=64, stem_kernel=3, D=D)


def tsgrasp_cpu(frames: int) -> Preset:
    model = TSGraspConfig(frames=frames, unet=cpu_unet(4 if frames > 1 else 3), heads=HeadConfig(in_dim=64, hidden=64))
    data = DatasetConfig(frames=frames, points_per_frame=12000, workspace=TABLETOP_WORKSPACE)
    return Preset(f"tsgrasp-{frames}-cpu", model, data, HARD_BCE, batch_size=2 if frames > 1 else 8, lr=1e-3,
                  epochs=1000)


def tsgrasp_coarse_cpu(frames: int, level: int = 2) -> Preset:
    """Coarse temporal fusion (model.fusion) at encoder ``level``: the 1-frame CPU network per frame plus the
    fusion. Batches of 4 windows: the encoder sees 16 frames per step, the decoder and the loss the 4 newest."""
    base = tsgrasp_cpu(1)
    model = dataclasses.replace(base.model, frames=frames, fusion="coarse", fusion_level=level)
    data = dataclasses.replace(base.data, frames=frames)
    name = f"tsgrasp-{frames}-coarse-cpu" if level == 2 else f"tsgrasp-{frames}-coarse-l{level}-cpu"
    return Preset(name, model, data, base.loss, batch_size=4, lr=1e-3, epochs=1000)


def tsgrasp_paper(frames: int) -> Preset:
    model = TSGraspConfig(frames=frames, unet=UNetConfig(D=4))
    return Preset(f"tsgrasp-{frames}-paper", model, DatasetConfig(frames=frames), batch_size=10 if frames > 1 else 48)


def cgn_cpu() -> Preset:
    from ..model.cgn import CGNConfig

    data = DatasetConfig(frames=1, points_per_frame=12000, workspace=TABLETOP_WORKSPACE)
    loss = HARD_BCE  # CGN keeps the hardest 512 of 2048 BCE terms
    return Preset("cgn-cpu", CGNConfig.cpu(), data, loss, batch_size=4, lr=1e-3, epochs=1000)


def cgn_paper() -> Preset:
    from ..model.cgn import CGNConfig

    data = DatasetConfig(frames=1, points_per_frame=45000)
    # CGN trained with Adam 1e-3 and batch 3 (reference §3.5)
    return Preset("cgn-paper", CGNConfig(), data, LossConfig(bce_top_fraction=0.25), batch_size=3, lr=1e-3)


PRESETS: dict[str, Callable[[], Preset]] = {
    "tsgrasp-4-cpu": lambda: tsgrasp_cpu(4),
    "tsgrasp-2-cpu": lambda: tsgrasp_cpu(2),
    "tsgrasp-4-coarse-cpu": lambda: tsgrasp_coarse_cpu(4),
    "tsgrasp-4-coarse-l1-cpu": lambda: tsgrasp_coarse_cpu(4, level=1),
    "tsgrasp-4-coarse-l3-cpu": lambda: tsgrasp_coarse_cpu(4, level=3),
    "tsgrasp-1-cpu": lambda: tsgrasp_cpu(1),
    "tsgrasp-4-paper": lambda: tsgrasp_paper(4),
    "tsgrasp-1-paper": lambda: tsgrasp_paper(1),
    "cgn-cpu": cgn_cpu,
    "cgn-paper": cgn_paper,
}


PresetName = Literal["tsgrasp-4-cpu", "tsgrasp-2-cpu", "tsgrasp-4-coarse-cpu", "tsgrasp-4-coarse-l1-cpu",
                     "tsgrasp-4-coarse-l3-cpu", "tsgrasp-1-cpu", "tsgrasp-4-paper", "tsgrasp-1-paper", "cgn-cpu",
                     "cgn-paper"]
"""The names of ``PRESETS`` as a type, so ``tsgrasp train --help`` lists the choices (a test keeps them equal)."""


def get_preset(name: str) -> Preset:
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}")
    return PRESETS[name]()
