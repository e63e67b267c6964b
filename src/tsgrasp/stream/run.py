"""Running a detector over a whole recording, latency summaries, the self-contained demo scene, and the
configs of ``tsgrasp stream``, ``demo`` and ``export`` (the CLI imports them only for the command it runs).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import tyro

from ..atomic import atomic_path, check_figure_path, check_suffix, prepare_output, write_text_atomic
from ..data.sensors import SensorName
from ..geometry import OrbitConfig, sample_orbit
from .background import BackgroundDetector
from .checks import check_pixel_intrinsics
from .clouds import PointClip
from .detector import DetectorConfig, GraspDetector, Grasps
from .recording import Recording
from .rosbag import BagConfig
from .tum import TumConfig

log = logging.getLogger(__name__)


def stream_recording(detector: GraspDetector, rec: Recording | PointClip,
                     on_frame: Callable[[int, Grasps], None] | None = None) -> list[Grasps]:
    """Push every frame of ``rec`` (depth frames, or point clouds) through ``detector``; one result per frame."""
    push = detector.push_points if isinstance(rec, PointClip) else detector.push
    results = []
    for i, frame in enumerate(rec.frames()):
        try:
            res = push(*frame)
        except ValueError as err:  # a bad pose or stamp deep in a clip: say which frame
            raise ValueError(f"frame {i} of {len(rec)}: {err}") from err
        results.append(res)
        if on_frame is not None:
            on_frame(i, res)
    return results


def replay_at_rate(detector: GraspDetector | Callable[[], GraspDetector], rec: Recording | PointClip,
                   speed: float = 1.0, on_frame: Callable[[int], None] | None = None
                   ) -> tuple[list[Grasps], dict[str, float]]:
    """Hand ``rec``'s frames to a :class:`BackgroundDetector` (or, given a picklable factory of the detector
    instead, a :class:`~tsgrasp.stream.process.ProcessDetector`) at the pace of their stamps (``speed`` times as
    fast), as a live camera would, so the frames the detector cannot keep up with are dropped.

    Returns the results of the frames that were pushed, in order, and a summary: frames submitted / pushed /
    dropped, and the median and 95th-percentile delay from a frame's arrival to its grasps (seconds; the wait
    behind the push in flight included). ``on_frame(i)`` is called after frame ``i`` is handed over.
    """
    if not speed > 0:
        raise ValueError(f"speed: expected a positive replay rate, got {speed}")
    arrived: dict[float, float] = {}
    results: list[Grasps] = []
    delays: list[float] = []

    def collect(res: Grasps) -> None:
        delays.append(time.perf_counter() - arrived[res.stamp])
        results.append(res)

    points = isinstance(rec, PointClip)
    if isinstance(detector, GraspDetector):
        background = BackgroundDetector(detector, on_result=collect)
    else:
        from .process import ProcessDetector

        background = ProcessDetector(detector, on_result=collect)
    with background as bg:
        submit = bg.submit_points if points else bg.submit
        t0 = first = None
        for i, frame in enumerate(rec.frames()):
            stamp = float(frame[-1])
            if t0 is None:
                t0, first = time.perf_counter(), stamp
            time.sleep(max(0.0, (stamp - first) / speed - (time.perf_counter() - t0)))
            arrived[stamp] = time.perf_counter()
            try:
                submit(*frame)
            except ValueError as err:
                if any("background push" in n for n in getattr(err, "__notes__", ())):
                    raise  # an earlier frame's push: its note names that frame's stamp
                raise ValueError(f"frame {i} of {len(rec)}: {err}") from err
            if on_frame is not None:
                on_frame(i)
        bg.wait()
        summary = {"submitted": bg.submitted, "pushed": bg.processed, "dropped": bg.dropped}
    if delays:
        summary.update(delay_median=float(np.median(delays)), delay_p95=float(np.percentile(delays, 95)))
    return results, summary


def latency_summary(results: list[Grasps], warmup: int = 1) -> dict[str, dict[str, float]]:
    """Median and 95th percentile per stage (seconds), first ``warmup`` frames excluded when possible."""
    rows = results[warmup:] if len(results) > warmup else results
    stages = sorted({k for r in rows for k in r.timings})
    out = {}
    for s in stages + ["total"]:
        v = np.array([sum(r.timings.values()) if s == "total" else r.timings.get(s, 0.0) for r in rows])
        out[s] = {"median": float(np.median(v)), "p95": float(np.percentile(v, 95))}
    return out


def save_results(results: list[Grasps], path: Path) -> Path:
    """All frames' grasps in one file: a ``.json`` name gets :func:`results_json`'s per-frame lists, any other
    name one ``.npz`` of ragged per-frame arrays concatenated with a ``frame`` index, and per frame its stamp
    and the table plane it was checked against (``support_planes_world (F, 4)``, NaN where none).

    Parent directories are created (callers that stream for minutes check the path first with
    ``tsgrasp.atomic.prepare_output``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".json":
        write_text_atomic(path, json.dumps(results_json(results)))
        return path
    frame = np.concatenate([np.full(len(r), i) for i, r in enumerate(results)]) if results else np.zeros(0)
    def cat(attr: str, shape: tuple[int, ...]) -> np.ndarray:
        parts = [getattr(r, attr) for r in results]
        return np.concatenate(parts) if parts else np.zeros((0, *shape))
    # through a file object: np.savez appends ".npz" to a bare name, which the rename would then miss
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, frame=frame.astype(np.int64),
                            **{attr: cat(attr, shape) for attr, _, shape in GRASP_FIELDS},
                            stamps=np.array([r.stamp for r in results]),
                            support_planes_world=np.array([np.full(4, np.nan) if r.support_plane_world is None
                                                           else r.support_plane_world for r in results]).reshape(-1, 4))
    return path


GRASP_FIELDS = (("poses_cam", "pose_cam", (4, 4)), ("poses_world", "pose_world", (4, 4)), ("widths", "width", ()),
                ("confidences", "confidence", ()), ("contacts_cam", "contact_cam", (3,)))
"""Per-grasp arrays of :class:`Grasps` as saved: the attribute (the ``.npz`` key), its JSON key, one grasp's shape."""

JSON_FORMAT = "tsgrasp-grasps/1"


def results_json(results: list[Grasps]) -> dict:
    """The grasps as plain JSON for tools that read no ``.npz`` (a ROS node, a web viewer, another language):
    ``{"format", "frames": [{"stamp", "support_plane_world" ([n, d] or null), "grasps": [{"pose_cam",
    "pose_world" (row-major 4 x 4 lists), "width" (m), "confidence", "contact_cam"}]}]}``, most confident first."""
    def frame_entry(r: Grasps) -> dict:
        plane = None if r.support_plane_world is None else np.asarray(r.support_plane_world, float).tolist()
        columns = {key: np.asarray(getattr(r, attr), float).tolist() for attr, key, _ in GRASP_FIELDS}
        grasps = [dict(zip(columns, row, strict=True)) for row in zip(*columns.values(), strict=True)]
        return {"stamp": float(r.stamp), "support_plane_world": plane, "grasps": grasps}

    return {"format": JSON_FORMAT, "frames": [frame_entry(r) for r in results]}


def read_stream_input(cfg: StreamConfig) -> tuple[Recording | PointClip, bool]:
    """The clip ``cfg.input`` names with ``--depth-unit`` applied, and whether it has no world pose (a lone file,
    ``stream.single``, that was not levelled on a table). Raises ``ValueError`` for options the input cannot take."""
    from .recording import read_recording
    from .single import is_single_file, level_clip, read_single

    single = is_single_file(cfg.input)
    if cfg.intrinsics is not None and not single:
        raise ValueError(f"--intrinsics: they describe a lone depth image given as the input; {cfg.input} is a clip "
                         "(its intrinsics are its own)")
    rec = read_single(cfg.input, cfg.intrinsics, cfg.depth_unit) if single else read_recording(
        cfg.input, cfg.bag, cfg.tum)
    if cfg.depth_unit is not None and isinstance(rec, PointClip):
        raise ValueError(f"--depth-unit: {cfg.input} is a point-cloud clip (points in metres), it has no depth unit")
    if cfg.depth_unit is not None and rec.from_float:
        raise ValueError(f"--depth-unit: {cfg.input} holds float depth, read as metres; the unit applies to "
                         "integer depth only (convert a float image in another unit to metres first)")
    if cfg.depth_unit is not None and not single:
        rec = dataclasses.replace(rec, depth_unit=cfg.depth_unit)
    if single and cfg.level:
        from ..model.pretrained import training_workspace

        box = cfg.detector.workspace or (training_workspace(cfg.model) if cfg.training_crop else None)
        rec, levelled = level_clip(rec, box)
        return rec, not levelled
    return rec, single


def check_stream_outputs(cfg: StreamConfig) -> None:
    """Refuse what :func:`save_stream` and the figure could not write, before any frame is streamed: an existing
    bag (never overwritten), an unwritable folder. Raises ``ValueError``."""
    if cfg.bag_out:
        from .bagout import check_new_bag

        check_new_bag(cfg.out)
    for path in (cfg.out, cfg.figure):
        if path is not None:
            prepare_output(path)


def save_stream(rec: Recording | PointClip, results: list[Grasps], cfg: StreamConfig) -> Path:
    """A stream's grasps where ``cfg.out`` says: a ROS bag of the clip with them (``stream.bagout``), else
    :func:`save_results`' ``.npz`` or ``.json``."""
    if cfg.bag_out:
        from .bagout import write_bag

        return write_bag(rec, cfg.out, ros1=not cfg.ros2_bag, grasps=results)
    return save_results(results, cfg.out)


@dataclass(frozen=True)
class DemoSceneConfig:
    """The demo's generated scene: a small procedural library, one cluttered table, an orbit."""

    n_objects: int = 12
    """Procedural objects to draw the scene from."""
    frames: int = 8
    """Frames of the camera orbit."""
    seed: int = 0
    """Seed of objects, scene, orbit and noise."""
    yaw_step_deg: float = 2.0
    """Azimuth step per frame, degrees (a steady sweep, so the window sees the scene from several views)."""
    orbit: OrbitConfig = field(default_factory=OrbitConfig)
    sensor: SensorName = "none"
    """Depth-sensor model applied to the rendered frames (tsgrasp.data.sensors); try underwater-stereo with
    --model tsgrasp-4-noisy, the model trained on noisy depth."""


def demo_recording(cfg: DemoSceneConfig = DemoSceneConfig()) -> tuple[Recording, object]:
    """Generate a cluttered scene and render an orbit around it; returns the recording and the scene."""
    from ..data.grasps import GraspSamplerConfig, sample_object_grasps
    from ..data.objects import make_procedural
    from ..data.render import RenderConfig, render_trajectory
    from ..data.scenes import LibraryObject, SceneConfig, build_scene, compute_stable_poses, scene_mesh

    lib = []
    for i in range(cfg.n_objects):
        oid, mesh = make_procedural(i, 1000 + cfg.seed)
        grasps = sample_object_grasps(mesh, np.random.default_rng([cfg.seed, i]), GraspSamplerConfig(n_candidates=500))
        lib.append(LibraryObject(oid, mesh, grasps, *compute_stable_poses(mesh)))
    rng = np.random.default_rng(cfg.seed)
    scene = build_scene(lib, rng, SceneConfig())
    poses = sample_orbit(cfg.frames, rng, cfg.orbit)
    # replace the random yaw step by a steady sweep: same distance/elevation, θ_i = θ0 + i·step
    from ..geometry import orbit_pose

    d = float(np.linalg.norm(poses[0, :3, 3] - np.asarray(cfg.orbit.target)))
    elev = float(np.arcsin((poses[0, 2, 3] - cfg.orbit.target[2]) / d))
    theta0 = float(np.arctan2(poses[0, 1, 3], poses[0, 0, 3]))
    step = np.radians(cfg.yaw_step_deg)
    poses = np.stack([orbit_pose(np.asarray(cfg.orbit.target), d, elev, theta0 + i * step) for i in range(cfg.frames)])
    render = RenderConfig()
    depth = render_trajectory(scene_mesh(scene), poses, rng, render)
    if cfg.sensor != "none":
        from ..data.sensors import SENSORS

        sensor = SENSORS[cfg.sensor]()
        depth = np.stack([sensor.apply(d, rng) for d in depth])
    return Recording.from_metres(depth, render.camera.K, poses), scene


def detector_for(model_name: str, cfg: DetectorConfig, keep_dense: bool = False,
                 training_crop: bool = True, device: str = "cpu", training_workspace: bool = True) -> GraspDetector:
    """A detector around a shipped model on ``device``. With ``training_crop`` the points per frame and (with
    ``training_workspace``) the world-frame workspace default to what the model was trained on (the generator's
    table: top at z = 0, centred on the origin) unless ``cfg`` sets a workspace; point density changes the voxel
    features, so it matters."""
    from ..model.pretrained import load_pretrained

    model = load_pretrained(model_name).to(device)
    if training_crop:
        cfg = training_crop_config(model, cfg, training_workspace)
    return GraspDetector(model, cfg, keep_dense=keep_dense)


def training_crop_config(model, cfg: DetectorConfig, training_workspace: bool = True) -> DetectorConfig:
    """``cfg`` with the points per frame and (with ``training_workspace``, unless ``cfg`` sets a workspace) the
    world-frame workspace a shipped ``model`` was trained on; ``cfg`` itself for a model without that record."""
    data = getattr(model, "training_data", {}) or {}
    if not data:
        return cfg
    trained = data.get("workspace") and training_workspace and cfg.workspace is None
    ws = tuple(data["workspace"]) if trained else cfg.workspace
    return dataclasses.replace(cfg, workspace=ws, max_points_per_frame=data["points_per_frame"])


ModelName = Literal["tsgrasp-4", "tsgrasp-4-coarse", "tsgrasp-1", "contact-graspnet", "tsgrasp-4-noisy",
                    "tsgrasp-1-noisy", "contact-graspnet-noisy", "tsgrasp-4-sparse", "tsgrasp-1-sparse",
                    "contact-graspnet-sparse"]


@dataclass(frozen=True)
class StreamConfig:
    """Run streaming grasp detection over a recorded depth video and save the grasps."""

    input: tyro.conf.Positional[Path]
    """A recording: a directory with cameras.json + 16-bit PNGs, or an .npz (see tsgrasp.stream.recording), a
    directory with cameras.json + per-frame point clouds, PLY / PCD / .npy (tsgrasp.stream.clouds), or a ROS bag
    (ROS 1 .bag, ROS 2 bag directory; --bag.* picks topic and frames, tsgrasp.stream.rosbag) or a TUM RGB-D sequence
    (depth.txt + groundtruth.txt; --tum.*, tsgrasp.stream.tum), or one frame: a lone PLY / PCD / .npy cloud, or a
    lone depth image with --intrinsics (tsgrasp.stream.single)."""
    out: Path = Path("grasps.npz")
    """Where to write every frame's grasps: ``.npz`` arrays, per-frame lists of poses, widths and confidences
    for a name ending in ``.json``, or for one ending in ``.bag`` a ROS 1 bag of the clip with the grasps as
    PoseArray, scores and RViz markers (stream.bagout; --ros2-bag for a ROS 2 bag directory). Parent directories
    are created; checked before streaming."""
    ros2_bag: bool = False
    """Write --out as a ROS 2 bag directory: the clip (depth, camera info, /tf or clouds) and each pushed frame's
    grasps, for Foxglove, RViz 2 or ``ros2 bag play``."""
    model: ModelName = "tsgrasp-4"
    """Shipped model."""
    training_crop: bool = True
    """Use the model's training points-per-frame and tabletop workspace (world frame with the table top at z = 0,
    centred on the origin, as generated clips have). Turn off for your own world frames and set
    --detector.workspace instead."""
    depth_unit: float | None = None
    """Metres per depth count, overriding the clip's own depth_unit (cameras.json / .npz), e.g. when that is
    wrong. The clip's unit is used otherwise; --detector.depth-unit does not apply to clips."""
    realtime: bool = False
    """Replay the clip at the pace of its stamps through a background detector, as a live camera would: frames
    arriving while a push is still running are dropped, and the .npz holds the frames that were pushed (its
    stamps say which). The summary adds the share dropped and the delay from a frame's arrival to its grasps."""
    speed: float = 1.0
    """With --realtime: replay this many times as fast as the stamps say (2: a camera at twice the clip's rate)."""
    in_process: bool = False
    """With --realtime: run the detector in a process of its own (stream.ProcessDetector) instead of a thread,
    as a control loop would that must not share the interpreter with it."""
    level: bool = True
    """A lone file (no pose): put its world on the table plane fitted to its points (z up, origin where the optical
    axis meets it), as the shipped models' training world is, so their tabletop workspace and table check apply.
    --no-level keeps the camera's frame (no workspace, the table looked for at any tilt)."""
    intrinsics: tuple[float, float, float, float] | None = None
    """fx fy cx cy (pixels) of a lone depth image given as the input (16-bit PNG counts of --depth-unit, default
    millimetres, or float metres in a TIFF / .npy); its camera frame is the world frame."""
    figure: Path | None = None
    """Also draw the last frame: its points coloured by confidence and its most confident grasps in the world
    frame, beside the window's depth images (PNG, PDF, SVG or JPEG by the name's suffix; checked before
    streaming), to see at a glance whether poses and units are right."""
    bag: BagConfig = BagConfig()
    tum: TumConfig = TumConfig()
    detector: DetectorConfig = DetectorConfig()

    def __post_init__(self) -> None:
        if self.figure is not None:
            check_figure_path(self.figure)
        if self.depth_unit is not None and not 0 < self.depth_unit < float("inf"):
            raise ValueError(f"depth_unit: expected positive metres per count, got {self.depth_unit}")
        check_pixel_intrinsics(self.intrinsics)
        if not 0 < self.speed < float("inf"):
            raise ValueError(f"speed: expected a positive replay rate, got {self.speed}")
        if self.ros2_bag:
            check_suffix(self.out, ("",), "a directory name for the ROS 2 bag (a name ending in .bag without "
                         "--ros2-bag writes a ROS 1 bag)")
            return
        # a bare name gets an .npz too (save_results); `--out grasps.csv` would hold one under another format's name
        check_suffix(self.out, ("", ".npz", ".json", ".bag"),
                     "a file name ending in .npz (arrays), .json (per-frame lists) or .bag (a ROS 1 bag)")

    @property
    def bag_out(self) -> bool:
        """Whether --out is a ROS bag (of the clip and its grasps) rather than grasps alone."""
        return self.ros2_bag or self.out.suffix.lower() == ".bag"


@dataclass(frozen=True)
class DemoConfig:
    """Generate a cluttered scene and a camera orbit, stream it through a shipped model, draw the grasps."""

    out: Path = Path("demo.png")
    """Figure to write."""
    model: ModelName = "tsgrasp-4"
    """Shipped model."""
    save_recording: Path | None = None
    """Also write the generated clip (directory or .npz) for `tsgrasp stream`."""
    viz: Literal["none", "rerun"] = "none"
    """rerun: log depth, points coloured by confidence and grasps to a rerun viewer / .rrd file."""
    rerun_file: Path = Path("demo.rrd")
    """Where --viz rerun saves its recording."""
    scene: DemoSceneConfig = DemoSceneConfig()
    detector: DetectorConfig = DetectorConfig()

    def __post_init__(self) -> None:
        check_figure_path(self.out)


def draw_last_frame(rec: Recording | PointClip, last: Grasps, figure: Path, model: str) -> Path:
    """``tsgrasp stream --figure``: the last frame's points and grasps, beside the depth images it fused (none for
    a point-cloud clip)."""
    from ..viz import plot_detections

    n = last.frames_fused
    depth = np.zeros((0, 1, 1)) if isinstance(rec, PointClip) else rec.depth[-n:].astype(np.float32) * rec.depth_unit
    return plot_detections(depth, last.all_points_cam, last.all_confidences, last.poses_cam, last.widths, figure,
                           T_world_cam=rec.T_world_cams[-1],
                           title=f"{model}: last frame coloured by confidence, top {min(40, len(last))} grasps")
