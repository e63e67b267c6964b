"""Inflate a trained single-frame (3-D) TSGrasp network into an N-frame (4-D) one, as I3D inflates image
networks into video networks.

The 4-D network starts exactly where the 1-frame network ends: on a window of N identical frames it
returns the single-frame outputs, so fine-tuning on real windows only has to learn what time adds.
Kernel offsets are lexicographic over ``(x, y, z, t)`` with ``t`` fastest (``sparse.kmap.kernel_offsets``),
so a 4-D offset index is ``3-D index * k + time tap``. Per layer kind:

- submanifold convolutions (odd k): the 3-D kernel on the time tap 0 (the centre), zeros elsewhere — each
  frame then sees only itself, as the 1-frame network did;
- stride-2 down-convolutions (k = 2): where the level still has several time slices, the 3-D kernel halved
  on both time taps — two identical frames merged into one coarse slice sum to the 3-D output; where time
  has already collapsed to one slice (from stride ``≥ N`` on), the 3-D kernel on tap 0 only;
- transposed convolutions (k = 2): the 3-D kernel copied to both time taps (each fine slice gets the
  coarse value);
- 1 × 1 convolutions, batch norms and heads: copied.
"""

from __future__ import annotations

import dataclasses
import math

import torch

from .. import sparse as sp
from .net import TSGraspNet


def inflate_kernel(w3: torch.Tensor, k: int, taps: str) -> torch.Tensor:
    """A 4-D kernel ``(k**4, c_in, c_out)`` from a 3-D one ``(k**3, c_in, c_out)``.

    ``taps``: ``"centre"`` (3-D kernel on time tap k // 2), ``"first"`` (on tap 0), ``"mean"`` (divided by k on
    every tap), ``"copy"`` (on every tap).
    """
    if w3.shape[0] != k**3:
        raise ValueError(f"expected a 3-D kernel with {k**3} offsets, got {tuple(w3.shape)}")
    w4 = w3.new_zeros(k**3, k, *w3.shape[1:])
    if taps == "centre":
        w4[:, k // 2] = w3
    elif taps == "first":
        w4[:, 0] = w3
    elif taps == "mean":
        w4[:] = (w3 / k)[:, None]
    elif taps == "copy":
        w4[:] = w3[:, None]
    else:
        raise ValueError(f"taps must be centre, first, mean or copy, got {taps!r}")
    return w4.reshape(k**4, *w3.shape[1:])


def time_slices(frames: int, level: int) -> int:
    """Distinct time coordinates at U-Net level ``level`` (stride ``2**level``) of an ``frames``-frame window."""
    return math.ceil(frames / 2**level)


def inflate(net1: TSGraspNet, frames: int = 4, time_taps: bool = True) -> TSGraspNet:
    """A ``frames``-frame TSGraspNet whose outputs on ``frames`` identical frames equal ``net1``'s on one
    (``time_taps=False``: its submanifold kernels never read another frame, see :func:`without_time_taps`)."""
    if net1.cfg.unet.D != 3 or net1.cfg.frames != 1:
        raise ValueError(f"inflate expects a single-frame (D = 3) network, got frames={net1.cfg.frames}, "
                         f"D={net1.cfg.unet.D}")
    if frames < 2:
        raise ValueError(f"frames must be >= 2, got {frames}")
    cfg = dataclasses.replace(net1.cfg, frames=frames, unet=dataclasses.replace(net1.cfg.unet, D=4,
                                                                                time_taps=time_taps))
    net4 = TSGraspNet(cfg)
    convs3 = dict(net1.named_modules())
    with torch.no_grad():
        for name, m4 in net4.named_modules():
            if not isinstance(m4, sp.Conv | sp.ConvTranspose):
                continue
            m3 = convs3[name]
            k = m3.kernel_size
            if k == 1:
                taps = "copy"
            elif isinstance(m4, sp.ConvTranspose):
                taps = "copy"
            elif m4.stride == 1:
                taps = "centre"
            else:  # down.i.conv: level i's input
                level = int(name.split(".")[2])
                taps = "mean" if time_slices(frames, level) > 1 else "first"
            m4.weight.copy_(inflate_kernel(m3.weight, k, taps))
        # the rest (biases, batch norms, heads) has the same shape in both networks
        skip = {f"{n}.weight" for n, m in net4.named_modules() if isinstance(m, sp.Conv | sp.ConvTranspose)}
        state4 = net4.state_dict()
        state4.update({k: v.clone() for k, v in net1.state_dict().items() if k not in skip})
        net4.load_state_dict(state4)
    return net4.train(net1.training)


def _rebuilt(net4: TSGraspNet, time_taps: bool) -> TSGraspNet:
    """``net4`` with ``UNetConfig.time_taps`` set, the same state dict and shipped-model attributes."""
    if net4.cfg.unet.D != 4:
        raise ValueError(f"expected a 4-D network (time taps), got D={net4.cfg.unet.D}")
    out = TSGraspNet(dataclasses.replace(net4.cfg, unet=dataclasses.replace(net4.cfg.unet, time_taps=time_taps)))
    out.load_state_dict(net4.state_dict())
    for attr in ("pretrained_name", "pretrained_record", "training_data", "training_views", "training_spacing"):
        if hasattr(net4, attr):
            setattr(out, attr, getattr(net4, attr))
    out.heads.temperature = net4.heads.temperature
    return out.train(net4.training)


def with_time_taps(net4: TSGraspNet) -> TSGraspNet:
    """A net without time taps rebuilt with kernels that read them (they start at zero: the same outputs),
    e.g. to fine-tune what other frames add at the finest levels."""
    if net4.cfg.unet.time_taps:
        raise ValueError("with_time_taps: the network already has time taps")
    return _rebuilt(net4, True)


def without_time_taps(net4: TSGraspNet) -> TSGraspNet:
    """``net4`` (4-D) with the time taps of its submanifold kernels dropped: the same weights, those taps zeroed,
    and kernel maps that never look them up (``UNetConfig.time_taps``), so each frame is convolved on its own
    and frames meet only in the strided convolutions. It computes exactly what ``net4`` computes with those
    taps zeroed, at about a third of the look-ups and products of the levels that hold several frames.

    An inflated net starts with these taps at zero; the shipped TSGrasp-4 kept them at 1-2 % of its other
    taps' RMS, and dropping them changed its validation AP by +0.0003; its noisy-trained twin had grown them to
    6-10 % and lost 15 % of its AP under the underwater-stereo model without them (``reports/time-taps``)."""
    out = _rebuilt(net4, False)
    with torch.no_grad():
        for m in out.modules():
            if isinstance(m, sp.Conv) and not m.time_taps:
                m.weight[sp.time_tap_mask(m.kernel_size)] = 0
    return out
