"""``tsgrasp train``: Adam + exponential LR decay per epoch, seeded, resumable, single process or DDP.

Under ``torchrun`` (``WORLD_SIZE`` > 1) every rank trains on its own shard of each epoch's permutation
(NCCL on GPUs, gloo on CPU); rank 0 alone validates, logs and checkpoints. Exact resumption: the epoch
permutation comes from ``(seed, epoch)``, every example is seeded by its index, and the checkpoint carries
the optimizer, scheduler and torch RNG state, so a resumed run takes the same next step.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import logging
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import torch
from torch import nn

from ..atomic import atomic_path
from ..data.dataset import GraspDataset, collate
from ..eval.metrics import average_precision
from ..precision import Precision, check_precision, resolve_precision
from .checkpoint import latest_checkpoint, load_checkpoint, save_checkpoint
from .loading import EpochBatches, WaitClock, make_loader
from .presets import Preset, PresetName, get_preset
from .tasks import build_task, initialise_from
from .updates import scaled_time_taps, time_taps, warmed_up, warmup_factor

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TrainConfig:
    """Train a model from a preset on a generated data set."""

    data: Path = Path("data/synthetic")
    """Data set directory written by `tsgrasp generate`."""
    preset: PresetName = "tsgrasp-4-cpu"
    """Preset: model, data density, loss and schedule (the -cpu ones made the shipped weights)."""
    out: Path | None = None
    """Run directory (default: runs/<preset>)."""
    max_steps: int | None = None
    """Stop after this many optimizer steps."""
    max_minutes: float | None = None
    """Stop after this much wall time (checked between steps)."""
    epochs: int | None = None
    """Override the preset's epoch count."""
    batch_size: int | None = None
    """Override the preset's batch size (per process)."""
    lr: float | None = None
    """Override the preset's learning rate."""
    bce_top_fraction: float | None = None
    """Override the preset's share of hardest BCE terms kept (``LossConfig.bce_top_fraction``): Contact-GraspNet's
    preset keeps 0.25, TSGrasp's all (1.0); reports/loss-balance trains TSGrasp with CGN's."""
    adds_weight: float | None = None
    """Override the preset's ADD-S weight β (``LossConfig.adds_weight``, 10 in the paper)."""
    time_tap_lr_scale: float = 1.0
    """Multiply the update of a 4-D net's time taps (the submanifold kernel offsets reading another frame) by
    this factor (``train.updates``): an inflated net starts with those taps at zero, and at a fine-tune's rate
    they barely move. 1: every weight at ``lr`` (10 and 30 did not help the shipped recipe: reports/time-taps)."""
    # a plain bool, not bool | None: tyro gives a bool default True the --no-time-taps flag the docs name
    time_taps: bool = True
    """False (``--no-time-taps``, 4-D presets only): train kernels that read only their own frame at the finest
    levels (``UNetConfig.time_taps``; about half a streamed frame's cost; on clean depth the shipped TSGrasp-4 lost
    no validation AP without them, under the underwater-stereo model its noisy twin lost 15 %: reports/time-taps).
    True keeps the preset's kernels."""
    frame_dropout: float = 0.0
    """Leave each older frame of a training window out with this probability (4-D TSGrasp presets; the newest
    frame always stays, the kept ones keep their time index): the net learns windows with missing frames, as a
    stream that is filling or dropped frames gives it, and a dropped frame costs no compute. 0: every frame."""
    warmup_steps: int = 0
    """Ramp the learning rate linearly from lr / warmup_steps to lr over the first steps. For fine-tunes:
    a fresh Adam's first steps move every weight by ~lr whatever its gradient, which lowered the shipped
    TSGrasp-1's test AP from 0.409 to 0.378 within 50 steps at lr 1e-4 (reports/viewpoint)."""
    sensor: Literal["none", "structured-light", "underwater-stereo", "wrist-fingers", "random"] | None = None
    """Override the preset's sensor augmentation (``data.sensors``): ``random`` trains on clean,
    structured-light and underwater-stereo depth in equal shares (the noisy-sensor ablation); ``wrist-fingers``
    hides the gripper's fingers in every frame."""
    points_per_frame: int | None = None
    """Override the preset's points sampled per frame (``DatasetConfig.points_per_frame``; the CPU presets take
    12 000 inside the tabletop workspace): train for a sparser sensor or a tighter point budget than that
    (reports/density: a model scores much worse on frames sparser than it was trained on)."""
    checkpoint_every: int = 200
    """Steps between checkpoints (one is always written at the end)."""
    log_every: int = 10
    """Steps between CSV/TensorBoard rows."""
    val_examples: int = 24
    """Validation examples per epoch (0 disables validation)."""
    val_every: int = 1
    """Epochs between validations."""
    num_workers: int = 1
    """DataLoader worker processes per rank; they persist across epochs and prepare batches while the model
    steps (0: make each batch in the training process, between steps)."""
    prefetch_factor: int = 2
    """Batches each worker keeps ready ahead of the step."""
    seed: int = 0
    """Seed of initialisation, shuffling and dropout."""
    resume: bool = False
    """Continue from the run directory's latest checkpoint."""
    init_from: str | None = None
    """Start from a shipped model's weights (e.g. tsgrasp-1); a single-frame net is inflated to the preset's
    frames (``model.inflate``; for a coarse-fusion preset ``model.fusion.from_single_frame``), so a 4-frame
    fine-tune starts where the 1-frame model ends. Ignored when resuming from a checkpoint."""
    init_weights_dir: Path | None = None
    """Where init_from's weights are read (a directory of name.json + name.safetensors); None: the shipped ones."""
    device: str = "auto"
    """auto, cpu or cuda."""
    precision: Precision = "fp32"
    """fp32, bf16 or auto (tsgrasp.precision): bf16 is mixed precision, the network's products in bf16
    (autocast) with fp32 master weights, optimizer, sums, batch norm and losses. fp32 by default so that a
    run and its resumption use the same numerics whatever a probe measures."""

    def __post_init__(self) -> None:
        get_preset(self.preset)  # validates the name
        check_precision(self.precision, "TrainConfig.precision")
        for name in ("max_steps", "epochs", "batch_size"):
            v = getattr(self, name)
            if v is not None and v < 1:
                raise ValueError(f"{name} must be >= 1, got {v}")
        if not 0.0 <= self.frame_dropout < 1.0:
            raise ValueError(f"frame_dropout must be in [0, 1), got {self.frame_dropout}")
        if self.warmup_steps < 0:
            raise ValueError(f"warmup_steps must be >= 0, got {self.warmup_steps}")
        if not (math.isfinite(self.time_tap_lr_scale) and self.time_tap_lr_scale > 0):
            raise ValueError(f"time_tap_lr_scale must be a finite number > 0, got {self.time_tap_lr_scale}")
        if self.points_per_frame is not None and self.points_per_frame < 1:
            raise ValueError(f"points_per_frame must be >= 1, got {self.points_per_frame}")
        if self.checkpoint_every < 1 or self.log_every < 1 or self.val_every < 1:
            raise ValueError("checkpoint_every, log_every and val_every must be >= 1")
        if self.num_workers < 0 or self.prefetch_factor < 1:
            raise ValueError(f"need num_workers >= 0 and prefetch_factor >= 1, got {self.num_workers}, "
                             f"{self.prefetch_factor}")

    @property
    def run_dir(self) -> Path:
        return self.out if self.out is not None else Path("runs") / self.preset


@dataclass
class StepEvent:
    """What the trainer reports after each step (the CLI draws the progress bar from it)."""

    step: int
    total: int | None
    epoch: int
    losses: dict[str, float]
    val: dict[str, float] | None = None


def resolve_preset(cfg: TrainConfig) -> Preset:
    p = get_preset(cfg.preset)
    changes = {k: getattr(cfg, k) for k in ("epochs", "batch_size", "lr") if getattr(cfg, k) is not None}
    data = {k: getattr(cfg, k) for k in ("sensor", "points_per_frame") if getattr(cfg, k) is not None}
    if data:
        changes["data"] = dataclasses.replace(p.data, **data)  # DatasetConfig validates the values
    loss = {k: getattr(cfg, k) for k in ("bce_top_fraction", "adds_weight") if getattr(cfg, k) is not None}
    if loss:
        changes["loss"] = dataclasses.replace(p.loss, **loss)  # LossConfig validates the values
    if not cfg.time_taps:
        unet = getattr(p.model, "unet", None)
        if unet is None or unet.D != 4 or getattr(p.model, "coarse", False):
            raise ValueError(f"time_taps: only a 4-D TSGrasp preset has time taps, got preset {cfg.preset}")
        changes["model"] = dataclasses.replace(p.model, unet=dataclasses.replace(unet, time_taps=False))
    model = changes.get("model", p.model)
    if cfg.frame_dropout > 0 and (getattr(model, "frames", 1) < 2 or getattr(model, "coarse", True)):
        raise ValueError(f"frame_dropout: only a multi-frame 4-D TSGrasp preset has older frames to drop, got "
                         f"preset {cfg.preset}")
    return dataclasses.replace(p, **changes)


def setup_distributed(device: str) -> tuple[int, int, torch.device]:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    use_cuda = device == "cuda" or (device == "auto" and torch.cuda.is_available())
    if world > 1 and not torch.distributed.is_initialized():
        torch.distributed.init_process_group("nccl" if use_cuda else "gloo")
    if use_cuda:
        local = int(os.environ.get("LOCAL_RANK", "0"))
        torch.cuda.set_device(local)
        return rank, world, torch.device("cuda", local)
    return rank, world, torch.device("cpu")


def epoch_batches(n: int, batch: int, seed: int, epoch: int, rank: int, world: int) -> list[list[int]]:
    """This rank's batches of the epoch: a seeded permutation, split across ranks, incomplete batch dropped."""
    perm = np.random.default_rng([seed, epoch]).permutation(n)
    per_rank = n // world
    mine = perm[rank * per_rank : (rank + 1) * per_rank] if world > 1 else perm
    return [mine[i : i + batch].tolist() for i in range(0, len(mine) - batch + 1, batch)] or [mine.tolist()]


def to_device(batch: dict, device: torch.device) -> dict:
    return {k: [x.to(device) for x in v] if isinstance(v, list) else v.to(device) for k, v in batch.items()}


def config_record(cfg: TrainConfig, preset: Preset) -> dict:
    return json.loads(json.dumps({"train": dataclasses.asdict(cfg), "preset": dataclasses.asdict(preset),
                                  "model_type": type(preset.model).__name__}, default=str))


def check_run_dir(cfg: TrainConfig, preset: Preset) -> dict | None:
    """Refuse an --out that cannot take this run; returns the config record to write once the run's inputs
    have loaded (None when resuming a run that has one), so a refused run leaves no run directory behind."""
    run = cfg.run_dir
    if run.exists() and not run.is_dir():
        raise ValueError(f"--out {run}: exists and is a file; expected a run directory (new, or one to --resume)")
    record = config_record(cfg, preset)
    path = run / "config.json"
    if cfg.resume and path.exists():
        old = json.loads(path.read_text())
        if old["preset"] != record["preset"]:
            changed = sorted(k for k in {**old["preset"], **record["preset"]}
                             if old["preset"].get(k) != record["preset"].get(k))
            raise ValueError(f"{run} was trained with another preset/config (differs in: {', '.join(changed)}; "
                             f"was preset {old['preset'].get('name')!r}); resume refuses to mix them")
        return None
    if not cfg.resume and latest_checkpoint(run) is not None:
        raise ValueError(f"{run} already holds a run; pass --resume to continue it or --out for a new one")
    return record


def write_run_config(run: Path, record: dict | None) -> None:
    run.mkdir(parents=True, exist_ok=True)
    if record is not None:
        with atomic_path(run / "config.json") as tmp:
            tmp.write_text(json.dumps(record, indent=2))


@torch.no_grad()
def validate(task: nn.Module, ds: GraspDataset | None, n: int, batch_size: int, device: torch.device) -> dict:
    """Mean loss terms and point-level average precision on the first ``n`` validation examples."""
    if ds is None or n == 0 or len(ds) == 0:
        return {}
    task.eval()
    sums: dict[str, float] = {}
    confs, labels = [], []
    idx = list(range(min(n, len(ds))))
    for start in range(0, len(idx), batch_size):
        batch = to_device(collate([ds[i] for i in idx[start : start + batch_size]]), device)
        for k, v in task(batch).items():
            sums[k] = sums.get(k, 0.0) + float(v) * len(batch["points"])
        c, lab = task.point_scores(batch)
        confs.append(c.cpu().numpy())
        labels.append(lab.cpu().numpy())
    task.train()
    out = {f"val_{k}": v / len(idx) for k, v in sums.items()}
    out["val_ap"] = average_precision(np.concatenate(confs), np.concatenate(labels))
    return out


class RunLogger:
    """CSV files (``train.csv``, ``val.csv``) and TensorBoard (when installed), on rank 0 only."""

    def __init__(self, run_dir: Path) -> None:
        self.run_dir = run_dir
        self.fields: dict[str, list[str]] = {}
        self.tb = None
        try:
            from torch.utils.tensorboard import SummaryWriter

            self.tb = SummaryWriter(str(run_dir / "tb"))
        except ImportError:
            log.info("tensorboard not installed; logging CSV only")

    def log(self, kind: str, step: int, values: dict[str, float]) -> None:
        path = self.run_dir / f"{kind}.csv"
        row = {"step": step, "time": time.time(), **values}
        new_file = not path.exists()
        if kind not in self.fields:
            self.fields[kind] = list(row) if new_file else path.read_text().splitlines()[0].split(",")
        with path.open("a", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=self.fields[kind], extrasaction="ignore")
            if new_file:
                writer.writeheader()
            writer.writerow({k: row.get(k, "") for k in self.fields[kind]})
        if self.tb is not None:
            for k, v in values.items():
                if isinstance(v, float) and math.isfinite(v):
                    self.tb.add_scalar(f"{kind}/{k}", v, step)

    def close(self) -> None:
        if self.tb is not None:
            self.tb.close()


def resumed_wall_s(meta: dict) -> float:
    """Training wall time (s) up to a checkpoint: its ``wall_s``, or for checkpoints written before that field
    existed the last session's time its final save recorded (``extra.wall_s``; earlier sessions are lost)."""
    if "wall_s" in meta:
        return float(meta["wall_s"])
    return float(meta.get("extra", {}).get("wall_s", 0.0))


def train(cfg: TrainConfig, on_step: Callable[[StepEvent], None] | None = None) -> dict:
    """Run (or resume) training; returns a summary with the final validation metrics."""
    preset = resolve_preset(cfg)
    rank, world, device = setup_distributed(cfg.device)
    record = check_run_dir(cfg, preset) if rank == 0 else None
    torch.manual_seed(cfg.seed)
    train_ds = GraspDataset(cfg.data, "train", preset.data)
    # a broken val split is an error like a broken train split, never a silent "no validation"
    val_ds = GraspDataset(cfg.data, "val", dataclasses.replace(preset.data, seed=cfg.seed + 1))
    if len(train_ds) == 0:
        raise ValueError(f"{cfg.data} has no training examples")
    if len(val_ds) == 0 and cfg.val_examples > 0:
        log.warning("%s has no validation examples: training runs without validation (pass --val-examples 0 to "
                    "say so, or generate more scenes so some fall in the val split)", cfg.data)
    task = build_task(preset.model, preset.loss).to(device)
    task.dtype = resolve_precision(cfg.precision, device)
    if cfg.frame_dropout > 0:
        task.frame_dropout = cfg.frame_dropout
    model = nn.parallel.DistributedDataParallel(task, find_unused_parameters=True) if world > 1 else task
    optimizer = torch.optim.Adam(task.parameters(), lr=preset.lr)
    scheduler = torch.optim.lr_scheduler.ExponentialLR(optimizer, gamma=preset.lr_decay)
    step, epoch, wall_before = 0, 0, 0.0
    lineage = None
    resuming = cfg.resume and latest_checkpoint(cfg.run_dir) is not None
    if cfg.init_from is not None and not resuming:
        lineage = initialise_from(task, cfg.init_from, preset, cfg.init_weights_dir)
    if rank == 0:  # every input has loaded: only now does the run directory get its files
        write_run_config(cfg.run_dir, record)
        if lineage is not None:
            with atomic_path(cfg.run_dir / "init_record.json") as tmp:
                tmp.write_text(json.dumps({"init_from": cfg.init_from, "lineage": lineage}, indent=2))
    if cfg.resume and not resuming:
        log.warning("--resume: %s holds no checkpoint yet, so this starts a new run there (a typo in --out?)",
                    cfg.run_dir)
    if resuming:
        meta = load_checkpoint(cfg.run_dir, task, optimizer, scheduler)
        step, epoch, wall_before = meta["step"], meta["epoch"], resumed_wall_s(meta)
        log.info("resumed %s at step %d (epoch %d, %.1f min trained)", cfg.run_dir, step, epoch, wall_before / 60)
    logger = RunLogger(cfg.run_dir) if rank == 0 else None
    t_start = time.time()
    steps_per_epoch = len(epoch_batches(len(train_ds), preset.batch_size, cfg.seed, 0, rank, world))
    total = cfg.max_steps or preset.epochs * steps_per_epoch
    val: dict[str, float] = {}
    done = False
    # one loader for the run (train/loading.py): its workers persist and prefetch; each index carries its
    # epoch, since fresh orbits are seeded by epoch (so resuming renders the same views)
    sampler = EpochBatches(lambda e: epoch_batches(len(train_ds), preset.batch_size, cfg.seed, e, rank, world))
    loader = make_loader(train_ds, sampler, collate, cfg.num_workers, cfg.prefetch_factor, cfg.seed,
                         pin_memory=device.type == "cuda")
    clock = WaitClock()
    taps = time_taps(task) if cfg.time_tap_lr_scale != 1.0 else []
    if cfg.time_tap_lr_scale != 1.0 and not taps:
        log.warning("time_tap_lr_scale %g has no effect: %s has no 4-D submanifold convolutions",
                    cfg.time_tap_lr_scale, preset.name)
    while not done and epoch < preset.epochs:
        sampler.start(epoch, step - epoch * steps_per_epoch)  # first batch > 0 only when resuming mid-epoch
        for batch in clock.batches(loader):
            losses = model(to_device(batch, device))
            optimizer.zero_grad(set_to_none=True)
            losses["total"].backward()
            with warmed_up(optimizer, step, cfg.warmup_steps), scaled_time_taps(taps, cfg.time_tap_lr_scale):
                optimizer.step()
            step += 1
            clock.tick()
            values = {k: float(v.detach()) for k, v in losses.items()}
            if logger is not None and step % cfg.log_every == 0:
                lr = optimizer.param_groups[0]["lr"] * warmup_factor(step - 1, cfg.warmup_steps)
                logger.log("train", step, {**values, "lr": lr, "epoch": epoch,
                                           "data_s": clock.wait, "step_s": clock.step})
            if rank == 0 and step % cfg.checkpoint_every == 0:
                save_checkpoint(cfg.run_dir, step, epoch, task, optimizer, scheduler,
                                wall_s=wall_before + time.time() - t_start)
            if on_step is not None and rank == 0:
                on_step(StepEvent(step, total, epoch, values))
            out_of_time = cfg.max_minutes is not None and time.time() - t_start > 60 * cfg.max_minutes
            if (cfg.max_steps is not None and step >= cfg.max_steps) or out_of_time:
                done = True
                break
        else:
            epoch += 1
            scheduler.step()
            if rank == 0 and epoch % cfg.val_every == 0:
                val = validate(task, val_ds, cfg.val_examples, preset.batch_size, device)
                if logger is not None and val:
                    logger.log("val", step, {**val, "epoch": epoch})
                if on_step is not None and val:
                    on_step(StepEvent(step, total, epoch, {}, val))
            clock.restart()  # validation is not step time
    session_s = time.time() - t_start
    summary = {"steps": step, "epochs": epoch, "wall_s": wall_before + session_s, "session_wall_s": session_s,
               "world_size": world, "data_wait_share": clock.share}
    if rank == 0:
        val = validate(task, val_ds, cfg.val_examples, preset.batch_size, device)
        save_checkpoint(cfg.run_dir, step, epoch, task, optimizer, scheduler, extra={**summary, **val},
                        wall_s=summary["wall_s"])
        if logger is not None:
            if val:
                logger.log("val", step, {**val, "epoch": epoch})
            logger.close()
    if world > 1:
        torch.distributed.barrier()
    return {**summary, **val}
