"""Checkpoints without pickle: tensors in safetensors, everything else in JSON, written atomically.

``step-000100.safetensors`` holds ``model.*`` parameters/buffers, ``optim.<param>.<key>`` Adam state and
``rng.torch`` (the CPU generator state); ``step-000100.json`` the step, epoch, scheduler and optimizer
hyper-parameters, and numpy RNG state. ``latest.json`` names the newest complete pair; it is replaced
last, so a crash mid-save leaves the previous checkpoint as the one to resume from.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch
from safetensors.torch import save_file

from ..atomic import atomic_path, clean_stale_temps
from ..files import load_tensors, read_json_object, resolve_inside


def _atomic(path: Path, write) -> None:
    with atomic_path(path) as tmp:
        write(tmp)


def save_checkpoint(run_dir: Path, step: int, epoch: int, model: torch.nn.Module, optimizer: torch.optim.Optimizer,
                    scheduler, extra: dict | None = None, wall_s: float | None = None) -> Path:
    """Write the checkpoint for ``step`` and point ``latest.json`` at it. ``wall_s``: training wall time up to
    this step over every session of the run, so a resumed run's record (and model card) counts all of it."""
    ckpt_dir = Path(run_dir) / "checkpoints"
    ckpt_dir.mkdir(parents=True, exist_ok=True)
    name = f"step-{step:07d}"
    tensors = {f"model.{k}": v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    opt_state = optimizer.state_dict()
    for pid, state in opt_state["state"].items():
        for key, value in state.items():
            tensors[f"optim.{pid}.{key}"] = torch.as_tensor(value).detach().cpu().contiguous()
    tensors["rng.torch"] = torch.get_rng_state()
    _atomic(ckpt_dir / f"{name}.safetensors", lambda p: save_file(tensors, str(p)))
    meta = {
        "step": step,
        "epoch": epoch,
        "param_groups": opt_state["param_groups"],
        "scheduler": scheduler.state_dict(),
        "extra": extra or {},
    }
    if wall_s is not None:
        meta["wall_s"] = wall_s
    _atomic(ckpt_dir / f"{name}.json", lambda p: p.write_text(json.dumps(meta, indent=1)))
    _atomic(ckpt_dir / "latest.json", lambda p: p.write_text(json.dumps({"name": name, "step": step})))
    return ckpt_dir / f"{name}.safetensors"


def latest_checkpoint(run_dir: Path) -> str | None:
    """The checkpoint ``latest.json`` names, or None without one; a name leading outside the checkpoint
    directory or a malformed pointer raises ``ValueError`` naming ``latest.json``."""
    ckpt_dir = Path(run_dir) / "checkpoints"
    pointer = ckpt_dir / "latest.json"
    if not pointer.exists():
        return None
    name = read_json_object(pointer, 'a checkpoint pointer {"name": "step-NNNNNNN", "step": N}', ("name",))["name"]
    checkpoint_files(ckpt_dir, name, pointer)
    return name


def checkpoint_files(ckpt_dir: Path, name: str, source: Path | str) -> tuple[Path, Path]:
    """The ``.safetensors`` and ``.json`` of checkpoint ``name``, both inside ``ckpt_dir``."""
    if not isinstance(name, str):
        raise ValueError(f"{source}: expected a checkpoint name (a string), got {name!r}")
    return (resolve_inside(ckpt_dir, f"{name}.safetensors", source), resolve_inside(ckpt_dir, f"{name}.json", source))


def load_checkpoint(run_dir: Path, model: torch.nn.Module, optimizer: torch.optim.Optimizer,
                    scheduler, name: str | None = None) -> dict:
    """Restore model, optimizer, scheduler and torch RNG; returns the JSON metadata (step, epoch, extra)."""
    name = name or latest_checkpoint(run_dir)
    if name is None:
        raise FileNotFoundError(f"no checkpoint under {run_dir}/checkpoints to resume from")
    ckpt_dir = Path(run_dir) / "checkpoints"
    clean_stale_temps(ckpt_dir)  # a save killed mid-write left its temporary file
    tensor_path, meta_path = checkpoint_files(ckpt_dir, name, f"checkpoint name {name!r}")
    tensors = load_tensors(tensor_path)
    meta = read_json_object(meta_path, "checkpoint metadata (step, epoch, param_groups, scheduler)",
                            ("step", "epoch", "param_groups", "scheduler"))
    try:
        model.load_state_dict({k[6:]: v for k, v in tensors.items() if k.startswith("model.")})
    except RuntimeError as err:  # missing/unexpected keys or shapes: a checkpoint of another model
        raise ValueError(f"{tensor_path}: does not fit this model ({err})") from err
    state: dict[int, dict] = {}
    for k, v in tensors.items():
        if k.startswith("optim."):
            _, pid, key = k.split(".", 2)
            state.setdefault(int(pid), {})[key] = v
    optimizer.load_state_dict({"state": state, "param_groups": meta["param_groups"]})
    scheduler.load_state_dict(meta["scheduler"])
    if "rng.torch" not in tensors:
        raise ValueError(f"{tensor_path}: expected the torch RNG state (rng.torch); the checkpoint is incomplete")
    torch.set_rng_state(tensors["rng.torch"])
    return meta
