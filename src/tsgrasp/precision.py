"""Numeric precision of inference and training: ``"fp32"``, ``"bf16"`` or ``"auto"``.

``bf16`` runs the model inside a ``torch.autocast`` region: the sparse convolutions' gathers and products
(:mod:`tsgrasp.sparse.conv`), the point MLPs and the heads' linear layers multiply in bfloat16, while the
weights stay fp32 (the master copy an optimizer updates), sums over kernel offsets, batch norm, the heads'
outputs, grasp geometry and losses stay fp32. ``auto`` picks bf16 only where the device multiplies bf16
natively (CPU: AVX512-BF16 or AMX; CUDA: ``torch.cuda.is_bf16_supported``) *and* a one-off measurement in
this process shows bf16 faster than fp32: of the caller's own work where it passes a :class:`Workload` (the
detector times its pushes, ``stream.probe``), else of a generic sparse convolution; the decision is cached per
device type and workload. A generic convolution can mislead: on a 2-core AMD EPYC with AVX512-BF16 the probe
convolution ran faster in bf16 while whole TSGrasp pushes ran slower. On a
CPU without native bf16 the products are emulated and several times slower than fp32, so ``auto`` never
picks it there and an explicit ``bf16`` logs a warning.
"""

from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import torch

log = logging.getLogger(__name__)

Precision = Literal["auto", "fp32", "bf16"]
PRECISIONS = ("auto", "fp32", "bf16")
DTYPES = {"fp32": torch.float32, "bf16": torch.bfloat16}
CPU_BF16_FLAGS = ("amx_bf16", "avx512_bf16")
MARGIN = 0.25
"""bf16 must beat fp32 by this fraction in the probe: a tie must not flip the choice from one process to the next
with the machine's load, and a synthetic push misjudges a real stream. On a 2-core AVX512-BF16 EPYC (no AMX) the
whole-stream bf16 / fp32 ratio was 0.89-1.38 across the shipped models while probes read bf16 9-13 % faster for
models whose streams then ran 1.18-1.38x slower in it (reports/measurements.md, 2026-12-25); a miss costs more
than the 11 % the one model that gained would have saved. Where bf16 pays (AMX, GPUs) it pays several-fold."""
_faster: dict[str, bool] = {}
measured: dict[str, tuple[float, float]] = {}
"""Seconds fp32, bf16 of each workload ``auto`` timed in this process, by its cache key (for benchmarks)."""


def check_precision(value: object, name: str = "precision") -> None:
    """Raise ``ValueError`` unless ``value`` is one of :data:`PRECISIONS`."""
    if value not in PRECISIONS:
        raise ValueError(f"{name}: expected one of {PRECISIONS}, got {value!r}")


def cpu_flags(path: Path = Path("/proc/cpuinfo")) -> set[str] | None:
    """The CPU feature flags the kernel reports (Linux), or None where there is no such file."""
    try:
        text = path.read_text()
    except OSError:
        return None
    for line in text.splitlines():
        if line.startswith("flags"):
            return set(line.split(":", 1)[1].split())
    return set()


def native_bf16(device: torch.device) -> bool:
    """Whether ``device`` multiplies bf16 in hardware."""
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    if device.type != "cpu":
        return False
    flags = cpu_flags()
    if flags is not None:
        return any(f in flags for f in CPU_BF16_FLAGS)
    probe = getattr(torch.cpu, "_is_avx512_bf16_supported", None)  # non-Linux: ask torch's own CPU probe
    return bool(probe is not None and probe())


def probe_input(device: torch.device, channels: int = 32) -> tuple[torch.Tensor, torch.Tensor, object]:
    """A streaming-like convolution input: a wavy 0.4 m surface seen in 4 frames, each shifted by a voxel
    (~26k voxels, ~20 neighbours per voxel like the streaming window's finest level), and 3^4 weights."""
    from . import sparse

    g = torch.Generator().manual_seed(0)
    u = torch.rand(4, 9000, 2, generator=g) * 0.4 + torch.arange(4)[:, None, None] * 0.005
    z = 0.02 * torch.sin(40 * u[..., :1]) + 0.01 * torch.cos(30 * u[..., 1:])
    frame = torch.arange(4).repeat_interleave(9000)
    x = sparse.voxelize(torch.cat([u, z], -1).reshape(-1, 3).to(device), None, frame.to(device), 0.005)
    feats = torch.randn(len(x), channels, generator=g).to(device)
    weight = torch.randn(81, channels, channels, generator=g).to(device) * 0.05
    return feats, weight, x.cache


def time_convs(feats: torch.Tensor, weight: torch.Tensor, cache, reps: int = 3) -> dict[torch.dtype, float]:
    """Best-of-``reps`` seconds of the convolution in fp32 and in bf16, alternating (so that a change in the
    machine's load hits both), each on a freshly built map as in a streaming push."""
    from .sparse import kmap, sparse_conv

    best = {torch.float32: float("inf"), torch.bfloat16: float("inf")}
    for rep in range(reps + 1):  # the first round warms the allocator and the look-up tables
        for dtype in best:
            km = kmap.build_submanifold_map(cache, 3)
            if feats.device.type == "cuda":
                torch.cuda.synchronize()
            t0 = time.perf_counter()
            with autocast(dtype, feats.device):
                sparse_conv(feats, weight, km)
            if feats.device.type == "cuda":
                torch.cuda.synchronize()
            if rep:
                best[dtype] = min(best[dtype], time.perf_counter() - t0)
    return best


def bf16_measures_faster(device: torch.device) -> bool:
    """One bf16 vs fp32 convolution timing (~0.3 s on a 2-core CPU), cached per device type for the process."""
    if device.type not in _faster:
        with torch.no_grad():
            t = time_convs(*probe_input(device))
        fp32, bf16 = t[torch.float32], t[torch.bfloat16]
        _faster[device.type] = bf16 < (1 - MARGIN) * fp32
        log.info("precision auto on %s: 3^4 conv probe fp32 %.1f ms, bf16 %.1f ms -> %s", device.type,
                 1e3 * fp32, 1e3 * bf16, "bf16" if _faster[device.type] else "fp32")
    return _faster[device.type]


def resolve_precision(precision: str, device: torch.device | str, workload: Workload | None = None) -> torch.dtype:
    """``torch.float32`` or ``torch.bfloat16`` for a :data:`PRECISIONS` value on ``device``; ``auto`` times
    ``workload`` (the caller's own work, e.g. a detector's push) where given, else the generic probe convolution."""
    check_precision(precision)
    device = torch.device(device)
    if precision == "auto":
        if not native_bf16(device):
            return torch.float32
        faster = bf16_measures_faster(device) if workload is None else workload_measures_faster(device, workload)
        return torch.bfloat16 if faster else torch.float32
    if precision == "bf16" and not native_bf16(device):
        log.warning("precision bf16 on %s without native bf16: products are emulated (slower than fp32)", device)
    return DTYPES[precision]


@dataclass(frozen=True)
class Workload:
    """The work ``auto`` should time: ``make(dtype)`` prepares it (untimed) and returns a callable that runs it
    once; decisions are cached per ``key`` (e.g. the model and settings) and device type for the process."""

    key: str
    make: Callable[[torch.dtype], Callable[[], object]]
    reps: int = 2


def workload_measures_faster(device: torch.device, workload: Workload) -> bool:
    """Best-of-``reps`` seconds of the workload in fp32 and bf16, alternating after one warm-up run each."""
    key = f"{device.type}:{workload.key}"
    if key not in _faster:
        # the caller's random state is left as it was (Contact-GraspNet resamples with torch's global generator)
        with torch.random.fork_rng(devices=[device] if device.type == "cuda" else []):
            runs = {dtype: workload.make(dtype) for dtype in (torch.float32, torch.bfloat16)}
            best = {dtype: float("inf") for dtype in runs}
            for rep in range(workload.reps + 1):
                for dtype, run in runs.items():
                    t0 = time.perf_counter()
                    run()
                    if rep:
                        best[dtype] = min(best[dtype], time.perf_counter() - t0)
        fp32, bf16 = best[torch.float32], best[torch.bfloat16]
        _faster[key] = bf16 < (1 - MARGIN) * fp32
        measured[key] = (fp32, bf16)
        log.info("precision auto for %s on %s: fp32 %.1f ms, bf16 %.1f ms -> %s", workload.key, device.type,
                 1e3 * fp32, 1e3 * bf16, "bf16" if _faster[key] else "fp32")
    return _faster[key]


def autocast(dtype: torch.dtype, device: torch.device | str) -> contextlib.AbstractContextManager:
    """The autocast region of ``dtype`` on ``device`` (a no-op for fp32)."""
    if dtype == torch.float32:
        return contextlib.nullcontext()
    return torch.autocast(torch.device(device).type, dtype=dtype)
