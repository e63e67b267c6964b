"""The ``tsgrasp`` command line: one subcommand per dataclass config, built with tyro.

Each subcommand is a frozen config dataclass (its field docstrings become ``--help``) paired with a
function that runs it. Printing and progress bars live here, never in the library.
"""

from __future__ import annotations

import logging
import platform
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import tyro
from rich.console import Console
from rich.logging import RichHandler
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table

import tsgrasp
from tsgrasp.data.generate import GenerateConfig
from tsgrasp.train.trainer import TrainConfig

console = Console()


@dataclass(frozen=True)
class InfoConfig:
    """Print the versions, devices and thread counts tsgrasp will run with."""

    verbose: bool = False
    """Also list every optional dependency and whether it imports."""


def run_info(cfg: InfoConfig) -> None:
    import numpy
    import torch

    table = Table(title=f"tsgrasp {tsgrasp.__version__}")
    table.add_column("item")
    table.add_column("value")
    table.add_row("python", platform.python_version())
    table.add_row("torch", torch.__version__)
    table.add_row("numpy", numpy.__version__)
    table.add_row("cuda", torch.cuda.get_device_name(0) if torch.cuda.is_available() else "not available")
    table.add_row("cpu threads", str(torch.get_num_threads()))
    if cfg.verbose:
        for mod in ("trimesh", "embreex", "manifold3d", "h5py", "safetensors", "spconv", "rerun"):
            try:
                m = __import__(mod)
                table.add_row(mod, getattr(m, "__version__", "installed"))
            except ImportError:
                table.add_row(mod, "missing")
    console.print(table)


def progress_bar() -> Progress:
    return Progress(
        TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
        TimeRemainingColumn(), console=console,
    )


def run_generate(cfg: GenerateConfig) -> None:
    from tsgrasp.data.generate import generate, write_preview

    totals: dict[str, float] = {}
    with progress_bar() as bar:
        tasks: dict[str, int] = {}
        for p in generate(cfg):
            if p.stage not in tasks:
                tasks[p.stage] = bar.add_task(p.stage, total=p.total or None)
            bar.update(tasks[p.stage], completed=p.done)
            if p.skipped:
                console.print(f"resuming: {p.done} of {p.total} {p.stage} already on disk")
            for k, v in p.timings.items():
                totals[k] = totals.get(k, 0.0) + v
    if totals:
        console.print("time per stage (s, summed over workers): "
                      + ", ".join(f"{k} {v:.1f}" for k, v in totals.items()))
    console.print(f"data set ready in {cfg.out}")
    if cfg.preview:
        console.print(f"preview written to {write_preview(cfg.out)}")


def run_train(cfg: TrainConfig) -> None:
    from tsgrasp.train.trainer import train

    with progress_bar() as bar:
        task = bar.add_task(f"train {cfg.preset}", total=cfg.max_steps)

        def on_step(ev) -> None:
            if ev.val:
                bar.console.print(f"epoch {ev.epoch}: " + ", ".join(f"{k} {v:.4f}" for k, v in ev.val.items()))
                return
            bar.update(task, completed=ev.step, total=ev.total,
                       description=f"train {cfg.preset} loss {ev.losses['total']:.4f}")

        summary = train(cfg, on_step)
    console.print("done: " + ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}"
                                       for k, v in summary.items()))
    console.print(f"run directory: {cfg.run_dir}")


def commands() -> dict[str, tuple[type, Callable[[Any], Any], str]]:
    """Subcommand name → (config class, runner, one-line description)."""
    return {
        "info": (InfoConfig, run_info, "Show versions and devices."),
        "generate": (GenerateConfig, run_generate, "Generate a synthetic grasp data set of depth videos."),
        "train": (TrainConfig, run_train, "Train a model (single process, or DDP under torchrun)."),
    }


def main(argv: list[str] | None = None) -> None:
    logging.basicConfig(level=logging.INFO, format="%(message)s", handlers=[RichHandler(console=console)])
    table = commands()
    cfg = tyro.extras.subcommand_cli_from_dict(
        {name: cls for name, (cls, _, _) in table.items()},
        prog="tsgrasp",
        description=tsgrasp.__doc__,
        args=argv,
    )
    runner = {cls: fn for cls, fn, _ in table.values()}[type(cfg)]
    runner(cfg)


if __name__ == "__main__":
    main()
