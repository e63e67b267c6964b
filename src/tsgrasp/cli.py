"""The ``tsgrasp`` command line: one subcommand per dataclass config, built with tyro.

Each subcommand is a frozen config dataclass (its field docstrings become ``--help``) paired with a
function that runs it. Printing and progress bars live here, never in the library.

Only the chosen subcommand's config is imported (``COMMANDS`` names them as strings), so ``tsgrasp --help``
does not import torch. Bad input (``ValueError``, a file that cannot be read or written) is printed as one
line plus a hint and exits with status 2; ``--debug`` anywhere on the command line shows the traceback.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import importlib.util
import logging
import platform
import sys
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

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
from rich.table import Column, Table

import tsgrasp
from tsgrasp.heap import retain_freed_memory

if TYPE_CHECKING:  # annotations only: importing these at run time would pull torch into `tsgrasp --help`
    from tsgrasp.data.generate import GenerateConfig
    from tsgrasp.eval.evaluate import EvaluateConfig
    from tsgrasp.sim.audit import AuditConfig
    from tsgrasp.stream.export import ExportConfig
    from tsgrasp.stream.run import DemoConfig, StreamConfig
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

    from tsgrasp.precision import native_bf16
    from tsgrasp.versions import installed_version

    table = Table("item", "value", title=f"tsgrasp {tsgrasp.__version__}")
    native = native_bf16(torch.device("cpu"))
    for row in (("python", platform.python_version()), ("torch", torch.__version__), ("numpy", numpy.__version__),
                ("cuda", torch.cuda.get_device_name(0) if torch.cuda.is_available() else "not available"),
                ("cpu threads", str(torch.get_num_threads())),
                ("bf16", "native (precision=auto may pick it)" if native else "emulated (precision=auto keeps fp32)")):
        table.add_row(*row)
    if cfg.verbose:
        # mujoco and coacd first: the physics judge and bin / pile settling depend on their versions
        for mod, dist in (("mujoco", "mujoco"), ("coacd", "coacd"), ("trimesh", "trimesh"), ("embreex", "embreex"),
                          ("manifold3d", "manifold3d"), ("h5py", "h5py"), ("safetensors", "safetensors"),
                          ("spconv", "spconv"), ("rerun", "rerun-sdk"), ("rosbags", "rosbags")):
            table.add_row(mod, installed_version(mod, dist))
    console.print(table)
    console.print(shipped_models_table())


def shipped_models_table() -> Table:
    """The shipped models as their records describe them (README "Choosing a model" says which to use when)."""
    from tsgrasp.model.pretrained import available, summary

    table = Table(Column("model", no_wrap=True), "frames", Column("network", no_wrap=True), "trained on",
                  "minutes", "MB", title="shipped models (cards: src/tsgrasp/weights/<name>.md)")
    for name in available():
        s = summary(name)
        table.add_row(name, str(s["frames"]), s["network"], s["depth"], f"{s['minutes']:.1f}", f"{s['mb']:.1f}")
    return table


def progress_bar() -> Progress:
    return Progress(
        TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
        TimeRemainingColumn(), console=console,
    )


def run_generate(cfg: GenerateConfig) -> None:
    from tsgrasp.data.generate import write_preview

    generate_with_progress(cfg)
    console.print(f"data set ready in {cfg.out}")
    if cfg.preview:
        console.print(f"preview written to {write_preview(cfg.out)}")


def generate_with_progress(cfg: GenerateConfig) -> None:
    """Run generation with one progress bar per stage (objects, shards) and the per-stage time summary."""
    from tsgrasp.data.generate import generate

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


def print_latency(results) -> None:
    from tsgrasp.stream.run import latency_summary

    table = Table("stage", Column("median ms", justify="right"), Column("p95 ms", justify="right"),
                  title="latency per frame (warm-up frame excluded)")
    for stage, v in latency_summary(results).items():
        table.add_row(stage, f"{1000 * v['median']:.1f}", f"{1000 * v['p95']:.1f}")
    console.print(table)


def run_stream(cfg: StreamConfig) -> None:
    from tsgrasp.stream import run
    from tsgrasp.stream.process import detector_in_process
    from tsgrasp.stream.single import single_file_detector_config

    with console.status(f"reading {cfg.input}"):  # a long bag or sequence decodes for a while before streaming
        rec, unposed = run.read_stream_input(cfg)
    run.check_stream_outputs(cfg)  # before minutes of streaming, not after
    make = detector_in_process if cfg.realtime and cfg.in_process else run.detector_for  # the child builds its own
    dense = cfg.figure is not None  # the figure colours every point of the last frame by its confidence
    det_cfg = single_file_detector_config(cfg.detector) if unposed else cfg.detector
    detector = make(cfg.model, det_cfg, keep_dense=dense, training_crop=cfg.training_crop,
                    training_workspace=not unposed)
    if len(rec) == 1 and cfg.model.startswith("tsgrasp-4"):
        console.print(f"[yellow]one frame: {cfg.model} fuses a moving camera's 4; tsgrasp-1 is the model for one view")
    with progress_bar() as bar:
        task = bar.add_task(f"streaming {cfg.input.name}", total=len(rec))
        if cfg.realtime:
            results, summary = run.replay_at_rate(detector, rec, cfg.speed, lambda i: bar.update(task, completed=i + 1))
        else:
            previous: list = []

            def on_frame(i, res) -> None:
                bar.update(task, completed=i + 1)
                if previous:  # only the last frame's dense arrays are drawn: a long clip must not keep them all
                    previous[0].all_points_cam = previous[0].all_confidences = None
                previous[:] = [res]

            results = run.stream_recording(detector, rec, on_frame)
    run.save_stream(rec, results, cfg)
    console.print(f"{len(results)} frames, {sum(len(r) for r in results)} grasps written to {cfg.out}")
    if cfg.figure is not None:
        figure = run.draw_last_frame(rec, results[-1], cfg.figure, cfg.model)
        console.print(f"figure of the last frame written to {figure}")
    if cfg.realtime:
        delay = (f"; arrival to grasps median {1000 * summary['delay_median']:.0f} ms, p95 "
                 f"{1000 * summary['delay_p95']:.0f} ms" if "delay_median" in summary else "")
        console.print(f"real time x{cfg.speed:g}: {summary['pushed']} of {summary['submitted']} frames pushed, "
                      f"{summary['dropped']} dropped{delay}")
    print_latency(results)


def run_demo(cfg: DemoConfig) -> None:
    import numpy as np

    from tsgrasp.atomic import prepare_output
    from tsgrasp.stream import write_recording
    from tsgrasp.stream.run import demo_recording, detector_for, stream_recording
    from tsgrasp.viz import plot_detections, rerun_frame_logger

    for path in (cfg.out, cfg.rerun_file if cfg.viz == "rerun" else None):
        if path is not None:
            prepare_output(path)
    if cfg.viz == "rerun" and importlib.util.find_spec("rerun") is None:  # before the scene, not after
        raise ValueError("--viz rerun needs the optional extra: pip install 'tsgrasp[viz]' (rerun-sdk)")
    if cfg.save_recording is not None and cfg.save_recording.suffix != ".npz":
        from tsgrasp.stream.recording import check_clip_target

        check_clip_target(cfg.save_recording)
    with console.status("generating a cluttered scene and rendering an orbit"):
        rec, scene = demo_recording(cfg.scene)
    console.print(f"scene: {len(scene.object_ids)} objects, {len(scene.grasps)} ground-truth grasps, "
                  f"{len(rec)} frames of {rec.depth.shape[2]}x{rec.depth.shape[1]} depth")
    if cfg.save_recording is not None:
        console.print(f"clip written to {write_recording(rec, cfg.save_recording)}")
    detector = detector_for(cfg.model, cfg.detector, keep_dense=True)
    logger = rerun_frame_logger(cfg.rerun_file) if cfg.viz == "rerun" else None
    with progress_bar() as bar:
        task = bar.add_task(f"streaming through {cfg.model}", total=len(rec))

        def on_frame(i, res) -> None:
            bar.update(task, completed=i + 1)
            if logger is not None:
                logger(i, rec.depth[i].astype(np.float32) * rec.depth_unit, res)

        results = stream_recording(detector, rec, on_frame)
    last = results[-1]
    console.print(f"{len(rec)} frames, {sum(len(r) for r in results)} grasps in total; last frame: {len(last)} "
                  f"grasps, best confidence {last.confidences.max(initial=0):.3f}")
    print_latency(results)
    frames = rec.depth[-detector.frames :].astype(np.float32) * rec.depth_unit
    path = plot_detections(frames, last.all_points_cam, last.all_confidences, last.poses_cam, last.widths, cfg.out,
                           T_world_cam=rec.T_world_cams[-1],
                           title=f"{cfg.model}: newest frame coloured by confidence, top {min(40, len(last))} grasps")
    console.print(f"figure written to {path}")
    if logger is not None:
        console.print(f"rerun recording written to {cfg.rerun_file}")


def run_export(cfg: ExportConfig) -> None:
    from tsgrasp.stream.export import export_source, write_export

    with console.status(f"reading {cfg.data}"):
        rec = export_source(cfg)
    console.print(f"{len(rec)} frames written to {write_export(rec, cfg)}")


def run_evaluate(cfg: EvaluateConfig) -> None:
    from tsgrasp.atomic import removed_if_left_empty

    with removed_if_left_empty(cfg.out):
        evaluate_and_report(cfg)


def evaluate_and_report(cfg: EvaluateConfig) -> None:
    from tsgrasp.atomic import prepare_output
    from tsgrasp.eval.evaluate import load_methods, objects_generate_config, run_evaluation
    from tsgrasp.eval.report import summary_table, write_clutter_report, write_report
    from tsgrasp.eval.resume import clear_cache
    from tsgrasp.model.pretrained import load_pretrained

    prepare_output(cfg.out, directory=True)
    loader = None if cfg.weights_dir is None else functools.partial(load_pretrained, weights_dir=cfg.weights_dir)
    methods = load_methods(cfg.methods, loader=loader, precision=cfg.precision, threads=cfg.threads)
    if cfg.objects is not None:  # import the meshes and build the scenes with progress bars; evaluation reuses them
        console.print(f"building {cfg.scenes} scenes from the meshes in {cfg.objects}")
        generate_with_progress(objects_generate_config(cfg))
    results = None
    with progress_bar() as bar:
        tasks: dict[str, int] = {}
        for stage, done, total, res in run_evaluation(cfg, methods):
            if stage == "done":
                results = res
                break
            if stage not in tasks:
                tasks[stage] = bar.add_task(stage, total=total)
            bar.update(tasks[stage], completed=done)
    if results.get("protocol") == "clutter":
        path = write_clutter_report(results, cfg.out)
        table = Table("method", "grasp success rate", "objects cleared", "attempts",
                      title=f"clutter removal, {cfg.clutter.scenes} {cfg.clutter.scene_type} scenes")
        for name, r in results["clutter"].items():
            table.add_row(name, f"{100 * r['success_rate']:.1f} %", f"{r['percent_cleared']:.1f} %", str(r["attempts"]))
        console.print(table)
        console.print(f"report written to {path}")
        return
    path = write_report(results, cfg.out)
    clear_cache(cfg.out)  # the report holds what the kept frames were kept for
    columns, rows = summary_table(results)
    table = Table(*columns, title=f"{results['frames']} test frames")
    for row in rows:
        table.add_row(*row)
    console.print(table)
    console.print(f"report written to {path}")


def run_audit(cfg: AuditConfig) -> None:
    import json

    from tsgrasp.atomic import write_text_atomic
    from tsgrasp.sim.audit import audit_markdown
    from tsgrasp.sim.audit import run_audit as audit

    with progress_bar() as bar:
        task = bar.add_task("grasp trials (jobs)", total=None)
        result = audit(cfg, lambda stage, done, total: bar.update(task, completed=done, total=total))
    for where, title in (("alone", "objects alone on the table"), ("scenes", "in their scenes")):
        table = Table(title=f"label audit: {title}")
        for col in ("family", "positives", "physics success", "negatives", "physics success "):
            table.add_column(col, justify="right")
        for fam, r in result[where].items():
            table.add_row(fam, str(r["positives"]), f"{r['positive_success']:.2f}", str(r["negatives"]),
                          f"{r['negative_success']:.2f}")
        if result[where]:
            console.print(table)
    if cfg.out is not None:
        cfg.out.mkdir(parents=True, exist_ok=True)
        write_text_atomic(cfg.out / "audit.json", json.dumps(result, indent=1))
        write_text_atomic(cfg.out / "audit.md", audit_markdown(result))
        console.print(f"audit written to {cfg.out}")


# name → ("module:ConfigClass", runner, one-line description); the module is imported only when the
# command runs or prints its own --help, so `tsgrasp --help` stays fast (no torch).
COMMANDS: dict[str, tuple[str, Callable[[Any], Any], str]] = {
    "info": ("tsgrasp.cli:InfoConfig", run_info, "Show versions and devices."),
    "generate": ("tsgrasp.data.generate:GenerateConfig", run_generate,
                 "Generate a synthetic grasp data set of depth videos."),
    "train": ("tsgrasp.train.trainer:TrainConfig", run_train, "Train a model (single process, or DDP under torchrun)."),
    "stream": ("tsgrasp.stream.run:StreamConfig", run_stream,
               "Detect grasps frame by frame in a recorded depth video (or one cloud or depth image)."),
    "demo": ("tsgrasp.stream.run:DemoConfig", run_demo,
             "Generate a scene, stream it through a shipped model, draw the grasps."),
    "export": ("tsgrasp.stream.export:ExportConfig", run_export,
               "Export a generated trajectory as a recorded clip, or convert a recording (ROS bag, TUM, .npz)."),
    "evaluate": ("tsgrasp.eval.evaluate:EvaluateConfig", run_evaluate,
                 "Compare models on held-out scenes: curves, timing, consistency."),
    "audit": ("tsgrasp.sim.audit:AuditConfig", run_audit,
              "Execute a sample of a data set's grasp labels in physics (MuJoCo)."),
}

DESCRIPTION = (f"{tsgrasp.__doc__} Run `tsgrasp COMMAND --help` for a command's options; add --debug anywhere to "
               "see the full traceback of an error.")


def config_class(name: str) -> type:
    module, attr = COMMANDS[name][0].split(":")
    return getattr(importlib.import_module(module), attr)


def commands() -> dict[str, tuple[type, Callable[[Any], Any], str]]:
    """Subcommand name → (config class, runner, one-line description); imports every command's module."""
    return {name: (config_class(name), fn, desc) for name, (_, fn, desc) in COMMANDS.items()}


def print_overview(argv: list[str]) -> None:
    """tyro's top-level help (or its error for a missing or unknown command) from field-less stand-ins that
    carry each command's description, so listing the commands imports none of them."""
    stand_ins = {name: dataclasses.make_dataclass(name.title(), [], frozen=True) for name in COMMANDS}
    for name, cls in stand_ins.items():
        cls.__doc__ = COMMANDS[name][2]
    tyro.extras.subcommand_cli_from_dict(stand_ins, prog="tsgrasp", description=DESCRIPTION, args=argv)


def report_error(name: str, err: BaseException) -> None:
    """One line naming what went wrong, one with the way on; for user mistakes, not bugs."""
    message = " ".join(str(err).split()) or type(err).__name__
    print(f"tsgrasp {name}: error: {message}", file=sys.stderr)
    print(f"hint: `tsgrasp {name} --help` lists the options; add --debug to see the traceback", file=sys.stderr)


def main(argv: list[str] | None = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    argv = [a for a in argv if a != "--debug"]
    logging.basicConfig(level=logging.INFO, format="%(message)s", handlers=[RichHandler(console=console)])
    if not argv or argv[0] not in COMMANDS:
        print_overview(argv)  # prints help or a usage error, and exits
        return
    name, runner = argv[0], COMMANDS[argv[0]][1]
    try:
        cfg = tyro.cli(config_class(name), args=argv[1:], prog=f"tsgrasp {name}", description=COMMANDS[name][2])
        retain_freed_memory()  # every command repeats the same large allocations (tsgrasp.heap)
        runner(cfg)
    except BrokenPipeError:
        raise  # the reader went away (`| head`): nothing to explain
    except (ValueError, OSError) as err:  # bad input or an unusable file: the user's to fix, not a crash
        if debug:
            raise
        report_error(name, err)
        raise SystemExit(2) from None


if __name__ == "__main__":
    main()
