"""Shipped weights: ``load_pretrained("tsgrasp-4")`` and the export step that makes them from a run.

Each model is ``weights/<name>.safetensors`` (fp16 tensors, cast back to fp32 on load) plus
``weights/<name>.json`` (the model config and the training record) and a model card ``weights/<name>.md``.
No pickle anywhere: configs round-trip through JSON and typed dataclass reconstruction.
"""

from __future__ import annotations

import dataclasses
import json
import types
import typing
from pathlib import Path

import torch
from safetensors.torch import save_file
from torch import nn

from ..atomic import atomic_path
from ..files import load_tensors, read_json_object, resolve_inside
from .cgn import CGNConfig, ContactGraspNet
from .net import TSGraspConfig, TSGraspNet

WEIGHTS_DIR = Path(__file__).resolve().parents[1] / "weights"
MODEL_TYPES = {"TSGraspConfig": (TSGraspConfig, TSGraspNet), "CGNConfig": (CGNConfig, ContactGraspNet)}


def config_from_dict(cls: type, data: dict):
    """Rebuild a (nested, frozen) dataclass from ``dataclasses.asdict`` output, converting lists to tuples."""
    if not isinstance(data, dict):
        raise ValueError(f"{cls.__name__}: expected a JSON object of its fields, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(data) - set(names))
    if unknown:  # a renamed or misspelt field would otherwise silently fall back to its default
        raise ValueError(f"{cls.__name__}: unknown keys {unknown}; expected some of {names}")
    kwargs = {name: _convert(hints[name], data[name]) for name in names if name in data}
    try:
        return cls(**kwargs)
    except TypeError as err:
        raise ValueError(f"{cls.__name__}: {err}") from err


def _convert(tp, value):
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp) and isinstance(value, dict):
        return config_from_dict(tp, value)
    if origin in (typing.Union, types.UnionType):
        for arg in typing.get_args(tp):
            if value is None and arg is type(None):
                return None
            if arg is not type(None):
                return _convert(arg, value)
    if origin is tuple and isinstance(value, list):
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v) for v in value)
        return tuple(_convert(a, v) for a, v in zip(args, value, strict=True)) if args else tuple(value)
    return value


def available(weights_dir: Path | None = None) -> list[str]:
    """Names of the shipped models (or of the models exported to ``weights_dir``)."""
    return sorted(p.stem for p in Path(weights_dir or WEIGHTS_DIR).glob("*.safetensors"))


def read_views(meta: dict, meta_path: Path) -> tuple[float, float] | None:
    """The span ``(lo, hi)`` of the training frames' median point ranges, metres, from a record's ``views``
    (absent in records written before it was measured: no range check then)."""
    if meta.get("views") is None:
        return None
    return view_span(meta, "median_range_m", "metres", meta_path)


def read_spacing(meta: dict, meta_path: Path) -> tuple[float, float] | None:
    """The span ``(lo, hi)`` of the training frames' angular point spacing, radians, from a record's
    ``views.angular_spacing_rad`` (absent in records written before it was measured: no density check then)."""
    views = meta.get("views")
    if not isinstance(views, dict) or views.get("angular_spacing_rad") is None:
        return None
    return view_span(meta, "angular_spacing_rad", "radians", meta_path)


def view_span(meta: dict, key: str, unit: str, meta_path: Path) -> tuple[float, float]:
    """``views[key]`` of a record, checked to be ``[lo, hi]`` with ``0 < lo <= hi``."""
    views = meta.get("views")
    span = views.get(key) if isinstance(views, dict) else None
    if not (isinstance(span, list) and len(span) == 2 and all(isinstance(v, int | float) for v in span)
            and 0 < span[0] <= span[1]):
        raise ValueError(f"{meta_path}: views.{key}: expected [lo, hi] {unit} with 0 < lo <= hi, got {span!r}")
    return float(span[0]), float(span[1])


SENSOR_WORDS = {"none": "clean", "random": "noisy mix"}
"""How ``summary`` names the depth a record's last stage trained on (``DatasetConfig.sensor``; "random": clean or one
of the noisy sensor models per example)."""


def summary(name: str, weights_dir: Path | None = None) -> dict:
    """What a shipped model's record says of it, without loading its weights: ``frames``, ``network`` (its
    backbone in a few words), ``depth`` (what its last training stage saw), ``minutes`` (its whole lineage's
    training wall time, the cards' "total training budget"), ``points_per_frame`` and ``mb`` (the weight file's
    size)."""
    root = Path(weights_dir or WEIGHTS_DIR)
    path = resolve_inside(root, f"{name}.json", "model name")
    meta = read_json_object(path, "a model record")
    stages = [*meta.get("lineage", []), meta]
    model, data = meta.get("model_config") or {}, meta.get("data_config") or {}
    sensor = str(data.get("sensor", "none"))
    return {
        "frames": int(model.get("frames", 1)),
        "network": network_words(meta.get("model_type"), model),
        "depth": SENSOR_WORDS.get(sensor, sensor),
        "minutes": sum(float(st["training"]["wall_s"]) for st in stages) / 60,
        "points_per_frame": data.get("points_per_frame"),
        "mb": (root / f"{name}.safetensors").stat().st_size / 1e6,
    }


def network_words(model_type: str | None, model: dict) -> str:
    """A record's backbone in a word or two: PointNet++ (Contact-GraspNet), a 3-D or 4-D sparse U-Net, coarse
    fusion (``model.fusion``)."""
    if model_type == "CGNConfig":
        return "PointNet++"
    if model.get("fusion") == "coarse":
        return "coarse fusion"
    return f"{(model.get('unet') or {}).get('D', 4)}-D U-Net"


def training_workspace(name: str) -> tuple[float, ...] | None:
    """The world-frame crop box ``(x, y, z minima, then maxima)`` a shipped model was trained in, from its record
    alone (no weights loaded); None where it was trained uncropped."""
    meta = json.loads(resolve_inside(WEIGHTS_DIR, f"{name}.json", "model name").read_text())
    box = (meta.get("data_config") or {}).get("workspace")
    return tuple(float(v) for v in box) if box else None


def load_pretrained(name: str = "tsgrasp-4", device: str | torch.device = "cpu",
                    weights_dir: Path | None = None, width_decode: str | None = None,
                    width_quantile: float | None = None) -> nn.Module:
    """A shipped model in eval mode, one of :func:`available`: ``"tsgrasp-4"``, ``"tsgrasp-1"``,
    ``"contact-graspnet"``, ``"tsgrasp-4-coarse"``, ``"tsgrasp-4-noisy"`` / ``"tsgrasp-1-noisy"`` /
    ``"contact-graspnet-noisy"`` (trained on noisy depth, for stereo and underwater cameras), or
    ``"tsgrasp-4-sparse"`` / ``"tsgrasp-1-sparse"`` / ``"contact-graspnet-sparse"`` (trained on 3 000 points per
    frame, for sensors that give a few thousand points on the table).

    ``width_decode`` / ``width_quantile`` override the record's width read-out (``HeadConfig``; shipped:
    ``"quantile"`` at 0.8), e.g. ``width_decode="upper"`` for the most likely bin's upper edge."""
    root = Path(weights_dir) if weights_dir is not None else WEIGHTS_DIR
    meta_path = resolve_inside(root, f"{name}.json", "model name")
    if not root.is_dir():
        raise ValueError(f"weights_dir {root}: does not exist or is not a directory; expected a directory of "
                         "exported models (NAME.json + NAME.safetensors, written by "
                         "tsgrasp.model.pretrained.export_pretrained or scripts/export_shipped.py)")
    if not meta_path.exists():
        where = "no shipped model" if root == WEIGHTS_DIR else f"{root} holds no model"
        hint = "" if root == WEIGHTS_DIR or available(root) else (
            " (a training run directory is not one: export it with scripts/export_shipped.py --run NAME=RUN_DIR "
            "--weights-dir DIR)")
        raise ValueError(f"{where} {name!r} (expected {meta_path.name}); available: {available(root)}{hint}")
    meta = read_json_object(meta_path, "a model record with model_type and model_config",
                            ("model_type", "model_config"))
    if meta["model_type"] not in MODEL_TYPES:
        raise ValueError(f"{meta_path}: model_type {meta['model_type']!r} is not one of {sorted(MODEL_TYPES)}")
    cfg_cls, model_cls = MODEL_TYPES[meta["model_type"]]
    try:
        model = model_cls(config_from_dict(cfg_cls, meta["model_config"]))
    except ValueError as err:
        raise ValueError(f"{meta_path}: model_config: {err}") from err
    weights = meta_path.with_suffix(".safetensors")
    stored = load_tensors(weights)
    state = {k: v.float() if v.is_floating_point() else v for k, v in stored.items()}
    try:
        model.load_state_dict(state)
    except RuntimeError as err:  # missing / unexpected / mis-shaped tensors
        raise ValueError(f"{weights}: does not match the model described by {meta_path.name} ({err})") from err
    model.pretrained_name = name
    model.pretrained_record = meta  # its training record and lineage, for a run that starts from it
    model.heads.temperature = read_temperature(meta, meta_path)
    if width_decode is not None or width_quantile is not None:
        set_width_readout(model, width_decode, width_quantile)
    model.training_data = meta.get("data_config", {})  # points per frame and crop the weights were trained on
    model.training_views = read_views(meta, meta_path)
    model.training_spacing = read_spacing(meta, meta_path)
    return model.to(device).eval()


def set_width_readout(model: nn.Module, decode: str | None = None, quantile: float | None = None) -> None:
    """Change a grasp network's width read-out (``GraspHeads.set_width_readout``) and keep its config in step,
    so a record written from it, or a comparison with a preset, sees the read-out it actually uses."""
    model.heads.set_width_readout(decode, quantile)
    if hasattr(model.cfg, "heads"):
        model.cfg = dataclasses.replace(model.cfg, heads=model.heads.cfg)


def read_temperature(meta: dict, path: Path) -> float:
    """The confidence temperature of a model record (1 when it has none)."""
    cal = meta.get("calibration", {})
    t = cal.get("temperature", 1.0) if isinstance(cal, dict) else cal
    if not isinstance(t, int | float) or not 0.05 <= t <= 20:
        raise ValueError(f"{path}: calibration.temperature must be a number in [0.05, 20], got {t!r}")
    return float(t)


def export_pretrained(run_dir: Path, name: str, card: str, record: dict, weights_dir: Path | None = None,
                      checkpoint: str | None = None) -> Path:
    """Copy a run's latest weights (or those of ``checkpoint``, e.g. ``"step-0000600"``: the network inside the
    task wrapper) to ``weights/<name>.*`` in fp16."""
    from ..train.checkpoint import latest_checkpoint

    ckpt = checkpoint or latest_checkpoint(run_dir)
    if ckpt is None or not (Path(run_dir) / "checkpoints" / f"{ckpt}.safetensors").exists():
        raise ValueError(f"no checkpoint {ckpt} in {run_dir}" if ckpt else f"no checkpoint in {run_dir}")
    tensors = load_tensors(Path(run_dir) / "checkpoints" / f"{ckpt}.safetensors")
    prefix = "model.net."
    state = {k[len(prefix):]: v for k, v in tensors.items() if k.startswith(prefix)}
    run_cfg = json.loads((Path(run_dir) / "config.json").read_text())
    meta = {"name": name, "model_type": run_cfg["model_type"], "model_config": run_cfg["preset"]["model"],
            "data_config": run_cfg["preset"]["data"], "preset": run_cfg["preset"]["name"], **record}
    return write_record(name, state, meta, card, weights_dir)


def write_record(name: str, state: dict, meta: dict, card: str, weights_dir: Path | None = None) -> Path:
    """Write a model record ``<name>.safetensors`` (floating tensors in fp16) / ``.json`` / ``.md`` into
    ``weights_dir`` (default: the shipped weights), each file atomically."""
    root = Path(weights_dir) if weights_dir is not None else WEIGHTS_DIR
    root.mkdir(parents=True, exist_ok=True)
    state = {k: (v.half() if v.is_floating_point() else v).contiguous() for k, v in state.items()}
    for suffix, write in ((".safetensors", lambda p: save_file(state, str(p))),
                          (".json", lambda p: p.write_text(json.dumps(meta, indent=2))),
                          (".md", lambda p: p.write_text(card))):
        # 0o644: safetensors creates its file owner-only; weights ship world-readable
        with atomic_path(root / f"{name}{suffix}", mode=0o644) as tmp:
            write(tmp)
    return root / f"{name}.safetensors"
