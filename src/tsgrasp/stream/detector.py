"""``GraspDetector``: the API a control loop calls — push a depth frame and its pose, get grasps back.

Per push the detector keeps a sliding window of the model's N frames, expresses them in the newest camera
frame (``T_latest_i = inv(T_world_latest) @ T_world_i``, Eq. 5), gives them integer time indices so the 4-D
convolutions fuse them (newest = N − 1; a window that is still filling repeats its oldest frame in the empty
older slots, ``DetectorConfig.pad_window``, or with it off uses N − k … N − 1), predicts on the newest frame's
points and selects grasps. A 4-D net without time taps (the shipped ``tsgrasp-4``) is streamed
in a keyframe camera's frame instead by default (``DetectorConfig.keyframe_every``, ``tsgrasp.model.keyframe``),
so that each frame's finest work is done once (``keyed.py``); ``keyframe_every=1`` gives Eq. 5 for it too.
Invalid depth (0, NaN, inf) is ignored; bad poses, mismatched
or malformed intrinsics, wrong shapes, boolean masks and float depth in millimetres raise ``ValueError``
naming what was expected (``checks.py``); a timestamp going backwards resets the window (logged, and flagged
in the result). Points farther than ``max_range`` from the newest camera are dropped before voxelizing and
counted in ``Grasps.dropped_far``. A push that raises leaves the detector exactly as it was, and ``push`` /
``push_points`` / ``reset`` may be called from several threads (a lock serialises them).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import torch

from ..geometry import PinholeCamera, angular_spacing, check_rigid, compose, invert, transform_points
from ..geometry.boxes import in_box
from ..geometry.plane import plane_to_world
from ..heap import retain_freed_memory
from ..model.cgn import ContactGraspNet
from ..model.fusion import FrameCode, encode_frame, predict_cached
from ..model.keyframe import AUTO_KEYFRAME_EVERY, KeyedFrame, check_keyed, keyable
from ..model.net import TSGraspNet, decode_grasps, pad_window, predict_newest
from ..precision import Precision, autocast, check_precision, resolve_precision
from ..threads import ThreadPolicy
from .checks import (
    all_far_warning,
    all_outside_warning,
    check_box,
    check_depth_image,
    check_intrinsics,
    check_points,
    check_positive,
    check_range,
    check_stamp,
    dense_warning,
    depth_in_metres,
    range_warning,
    sparse_warning,
)
from .keyed import KeyedStream
from .probe import precision_workload
from .selection import SelectionConfig, select_on_support, support_plane

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class DetectorConfig:
    """Streaming settings."""

    max_points_per_frame: int = 45000
    """Random subset of each frame's valid points (the training density)."""
    workspace: tuple[float, float, float, float, float, float] | None = None
    """World-frame box (x/y/z minima, then maxima) to crop each frame to; None keeps everything."""
    z_range: tuple[float, float] = (0.05, 6.0)
    """Valid camera depth, metres."""
    depth_unit: float = 0.001
    """Metres per count of integer (uint16) depth images: millimetres by default."""
    max_range: float = 20.0
    """Points farther than this from the newest camera (metres) are dropped before voxelizing and counted in
    Grasps.dropped_far: no grasp is that far, and such coordinates would overflow the voxel keys."""
    selection: SelectionConfig = field(default_factory=SelectionConfig)
    seed: int = 0
    """Seed of the per-frame point subsampling."""
    precision: Precision = "auto"
    """auto, fp32 or bf16 (tsgrasp.precision): bf16 multiplies in bfloat16 with fp32 sums, batch norm and
    grasp geometry; auto picks bf16 only where the device has native bf16 and this model's push, timed once per
    process on a synthetic window (stream.probe, ~1-3 s), runs faster in it."""
    threads: int | Literal["auto"] = "auto"
    """Torch threads per push: a count, or auto: the cores other processes leave free (tsgrasp.threads),
    re-checked every 0.5 s, at most torch's own setting. Oversubscribed OpenMP threads cost seconds per frame."""
    retain_memory: bool = True
    """Keep freed large blocks in the process heap (tsgrasp.heap) so that each push reuses the memory of the
    last instead of page-faulting it in again; per process, and the heap stays at its peak size."""
    keyframe_every: int | Literal["auto"] = "auto"
    """1: every push expresses the window in the newest camera frame (the paper's Eq. 5). k > 1 (4-D nets
    without time taps, e.g. the shipped tsgrasp-4): in the frame of a keyframe camera kept for k pushes, so
    each frame is voxelized and passed through the stem once and each pair of frames through the first strided
    level once (tsgrasp.model.keyframe); every k-th push re-keys. auto: 4 where the net allows it, 1 otherwise.
    4 keeps the shipped tsgrasp-4's AP (scripts/keyframe_accuracy.py) at a lower median and p95 per push than 1
    (benchmarks/stream.py, reports/keyframe)."""
    pad_window: bool = True
    """While the window fills (a stream's first N - 1 pushes, and after a reset), repeat its oldest frame in the
    empty older slots, as if the camera had stood still before the stream began (4-D nets; coarse fusion fuses
    the frames it has). The shipped tsgrasp-4 scores 0.96-0.97x / 0.99-1.00x TSGrasp-1's AP so on one / two frames
    against 0.90-0.92x / 0.95x on the short window, tsgrasp-4-noisy under underwater-stereo noise 1.17x / 1.40x its
    short-window AP (reports/frame-dropout); a padded push costs a full window's work.
    False: the short window, at times N - k .. N - 1."""

    def __post_init__(self) -> None:
        check_precision(self.precision, "DetectorConfig.precision")
        ThreadPolicy(self.threads)  # validates the value
        if self.max_points_per_frame < 1:
            raise ValueError(f"max_points_per_frame must be >= 1, got {self.max_points_per_frame}")
        check_box(self.workspace, "DetectorConfig.workspace")
        check_range(self.z_range, "DetectorConfig.z_range")
        check_positive(self.depth_unit, "DetectorConfig.depth_unit", "metres per count")
        check_positive(self.max_range, "DetectorConfig.max_range", "metres")
        if self.keyframe_every != "auto" and (isinstance(self.keyframe_every, bool)
                                             or not isinstance(self.keyframe_every, int) or self.keyframe_every < 1):
            raise ValueError(f"DetectorConfig.keyframe_every must be 'auto' or an int >= 1 (pushes a keyframe is "
                             f"kept), got {self.keyframe_every!r}")


@dataclass
class Grasps:
    """Grasps for the newest frame (``M`` of them, most confident first)."""

    poses_cam: np.ndarray  # (M, 4, 4) T_cam_grasp
    poses_world: np.ndarray  # (M, 4, 4) T_world_grasp
    widths: np.ndarray  # (M,) metres
    confidences: np.ndarray  # (M,)
    contacts_cam: np.ndarray  # (M, 3) the contact point each grasp was predicted at
    stamp: float
    frames_fused: int
    timings: dict[str, float]  # seconds per stage
    window_reset: bool = False
    dropped_far: int = 0  # window points beyond DetectorConfig.max_range from the newest camera, not voxelized
    all_points_cam: np.ndarray | None = None  # (P, 3) newest-frame points the model saw
    all_confidences: np.ndarray | None = None  # (P,)
    support_plane_world: np.ndarray | None = None
    """The table top the grasps were checked against, ``(4,)`` ``[n, d]`` with ``n · x + d`` the height of a
    world point above it (``SelectionConfig.fit_support`` or ``support_z``), e.g. for the robot's own
    collision scene; None where no support was checked."""

    def __len__(self) -> int:
        return len(self.widths)


@dataclass
class _Frame:
    points_cam: torch.Tensor
    T_world_cam: np.ndarray
    stamp: float
    code: FrameCode | None = None
    """A coarse-fusion model's encoding of this frame (model.fusion), made when it was the newest and reused
    by the pushes after; None for other models and for frames that had no points."""
    keyed: KeyedFrame | None = None
    """With ``DetectorConfig.keyframe_every > 1``: this frame's voxels and stem output in the keyframe's grid."""
    keyed_under: int = -1
    """The keyframe (``KeyedStream.key[0]``) that ``keyed`` was made in."""
    keyed_dropped: int = 0
    """Points left out of ``keyed``: beyond ``DetectorConfig.max_range`` of the keyframe camera."""


class GraspDetector:
    """Streaming grasp detection with a TSGrasp (N-frame) or Contact-GraspNet (1-frame) model."""

    def __init__(self, model: torch.nn.Module, cfg: DetectorConfig = DetectorConfig(), keep_dense: bool = False):
        if not isinstance(model, TSGraspNet | ContactGraspNet):
            raise ValueError(f"model must be a TSGraspNet or ContactGraspNet, got {type(model).__name__}")
        self.model = model.eval()
        self.cfg = cfg
        self.frames = model.cfg.frames
        self.window: deque[_Frame] = deque(maxlen=self.frames)
        self.keep_dense = keep_dense
        self.rng = np.random.default_rng(cfg.seed)
        self.device = next(model.parameters()).device
        self.threads = ThreadPolicy(cfg.threads)
        if cfg.retain_memory:
            retain_freed_memory()
        with self.threads.applied():  # the precision probe runs with the threads pushes will get
            self.dtype = resolve_precision(cfg.precision, self.device, precision_workload(model, cfg))
        # one push at a time: the window, the RNG and the result must all belong to the same frame
        self._lock = threading.RLock()
        self._warned: set[str] = set()
        self._density_checked = False
        self._dropped_window = 0
        every = cfg.keyframe_every
        if every == "auto":
            every = AUTO_KEYFRAME_EVERY if keyable(model) else 1
        elif every > 1:
            check_keyed(model)
        self.keyed = KeyedStream(model, every, cfg.max_range)

    @property
    def keyframe_every(self) -> int:
        """Pushes a keyframe is kept: ``cfg.keyframe_every`` with auto resolved for this model."""
        return self.keyed.every

    @property
    def min_conf(self) -> float:
        """Where the geometry heads run (``predict_newest(min_conf=...)``): no grasp below the selection
        threshold is returned, so its pose is never needed."""
        return self.cfg.selection.threshold

    def reset(self) -> None:
        """Forget the window (e.g. after the camera was moved without tracking)."""
        with self._lock:
            self.window.clear()
            self.keyed.reset()

    @contextmanager
    def _transaction(self) -> Iterator[None]:
        """Hold the lock; if the body raises, put the window and the subsampling RNG back as they were."""
        with self._lock:
            window, rng_state, key = list(self.window), self.rng.bit_generator.state, self.keyed.key
            try:
                yield
            except BaseException:
                self.window.clear()
                self.window.extend(window)
                self.rng.bit_generator.state = rng_state
                self.keyed.key = key  # frames keyed during the failed push carry another id: they are keyed again
                raise

    def _warn_key(self, key: str, message: Callable[[], str]) -> None:
        """Log ``message()`` the first time ``key`` is warned by this detector (its numbers vary per frame)."""
        if key not in self._warned:
            self._warned.add(key)
            log.warning("%s", message())

    def _check_density(self, points: np.ndarray) -> None:
        """Once per detector, on the first frame with points: is what the network gets (after the crop and the
        subsampling) much sparser or denser than the model's training frames? (A nearest-neighbour tree of the
        frame, ~20 ms at 45 000 points: too much for every push, and a sensor's density does not change from frame
        to frame.)"""
        trained = getattr(self.model, "training_spacing", None)
        if self._density_checked or trained is None:
            return
        spacing = angular_spacing(points)
        if math.isnan(spacing):  # too few points to measure: the next frame is checked instead
            return
        self._density_checked = True
        name = getattr(self.model, "pretrained_name", "the model")
        self._warn_once(sparse_warning(spacing, trained, name) or dense_warning(spacing, trained, name))

    def _warn_once(self, message: str | None) -> None:
        if message is not None and message not in self._warned:
            self._warned.add(message)
            log.warning("%s", message)

    # -- input ------------------------------------------------------------------------------------------

    def depth_to_points(self, depth: np.ndarray, K: np.ndarray) -> np.ndarray:
        """Camera-frame points of a depth image; K, dtype and unit are checked (``checks.py``)."""
        depth = np.asarray(depth)
        check_depth_image(depth)
        h, w = depth.shape
        K, k_warning = check_intrinsics(K, w, h)
        metres, unit_warning = depth_in_metres(depth, self.cfg.depth_unit, self.cfg.z_range)
        self._warn_once(k_warning)
        self._warn_once(unit_warning)
        cam = PinholeCamera.from_matrix(K, w, h)
        return cam.depth_to_points(metres, *self.cfg.z_range)

    def push(self, depth: np.ndarray, K: np.ndarray, T_world_cam: np.ndarray, stamp: float) -> Grasps:
        """Add a depth frame (float metres, or integer counts of ``depth_unit``) and return its grasps.

        Thread-safe: concurrent pushes are serialised and each result belongs to its own frame. A push that
        raises leaves the detector exactly as it was before the call.
        """
        with self._transaction():
            t0 = time.perf_counter()
            points = self.depth_to_points(depth, K)
            return self._push(points, T_world_cam, stamp, t0)

    def push_points(self, points_cam: np.ndarray, T_world_cam: np.ndarray, stamp: float) -> Grasps:
        """Add a camera-frame point cloud ``(P, 3)`` (non-finite rows are dropped) and return its grasps.

        Thread-safe and all-or-nothing like :meth:`push`.
        """
        with self._transaction():
            t0 = time.perf_counter()
            points = np.asarray(points_cam, dtype=np.float32)
            check_points(points)
            return self._push(points[np.isfinite(points).all(1)], T_world_cam, stamp, t0)

    def _push(self, points: np.ndarray, T_world_cam: np.ndarray, stamp: float, t0: float) -> Grasps:
        T_world_cam = np.asarray(T_world_cam, dtype=np.float64)
        if T_world_cam.shape != (4, 4):
            raise ValueError(f"T_world_cam: expected shape (4, 4), got {T_world_cam.shape}")
        check_rigid(T_world_cam, "T_world_cam")
        stamp = check_stamp(stamp)
        reset = False
        if self.window and stamp <= self.window[-1].stamp:
            log.warning("timestamp %.6f is not after the previous %.6f: window reset", stamp, self.window[-1].stamp)
            self.window.clear()
            reset = True
        far = np.einsum("ij,ij->i", points, points) > self.cfg.max_range**2  # a norm costs 2.5x as much
        if far.any():
            log.debug("dropped %d points beyond max_range %.1f m", int(far.sum()), self.cfg.max_range)
            if far.all():  # once per detector: a unit mistake repeats on every frame
                self._warn_key("all-far", lambda: all_far_warning(points, self.cfg.max_range))
            points = points[~far]
        if self.cfg.workspace is not None and len(points):
            world = transform_points(T_world_cam, points.astype(np.float64))
            inside = in_box(world, self.cfg.workspace)
            if not inside.any():
                self._warn_key("all-outside", lambda: all_outside_warning(world, self.cfg.workspace))
            points = points[inside]
        if "range" not in self._warned:  # once per detector, whatever the median of the offending frame
            message = range_warning(points, getattr(self.model, "training_views", None),
                                    getattr(self.model, "pretrained_name", "the model"))
            if message is not None:
                self._warned.add("range")
                log.warning("%s", message)
        if len(points) > self.cfg.max_points_per_frame:
            points = points[self.rng.choice(len(points), self.cfg.max_points_per_frame, replace=False)]
        self._check_density(points)
        self.window.append(_Frame(torch.from_numpy(np.ascontiguousarray(points, dtype=np.float32)), T_world_cam,
                                  float(stamp)))
        timings = {"points": time.perf_counter() - t0}
        self._dropped_window = 0
        with self.threads.applied():
            result = self.predict_window(timings)
        result.window_reset = reset
        result.dropped_far = int(far.sum()) + self._dropped_window
        return result

    # -- prediction -------------------------------------------------------------------------------------

    def window_in_newest_frame(self) -> list[torch.Tensor]:
        """Every window frame's points expressed in the newest camera frame (Eq. 5), oldest first."""
        T_latest_world = invert(self.window[-1].T_world_cam)
        return [transform_points(torch.from_numpy(compose(T_latest_world, f.T_world_cam)).float(), f.points_cam)
                for f in self.window]

    def window_within_range(self) -> tuple[list[torch.Tensor], int]:
        """The window in the newest camera frame without older frames' points beyond ``max_range`` (the
        camera moved that far), and how many were dropped; the newest frame was cut to range when pushed."""
        frames = self.window_in_newest_frame()
        kept = [f[f.norm(dim=1) <= self.cfg.max_range] for f in frames[:-1]] + frames[-1:]
        return kept, sum(len(f) - len(k) for f, k in zip(frames, kept, strict=True))

    @torch.no_grad()
    def predict_window(self, timings: dict[str, float]) -> Grasps:
        newest = self.window[-1]
        if len(newest.points_cam) == 0:
            return self.empty(newest, timings)
        t = time.perf_counter()
        if isinstance(self.model, ContactGraspNet):
            lo, hi = self.model.cfg.z_range
            z = newest.points_cam[:, 2]
            if not bool(((z > lo) & (z < hi)).any()):  # nothing CGN would look at: the documented empty result
                return self.empty(newest, timings)
            # select=False: we select below
            out = self.model.predict(newest.points_cam.to(self.device), select=False, dtype=self.dtype)
            timings["model"] = time.perf_counter() - t
            positions, poses, conf, widths = out["points"], out["poses"], out["conf"], out["width"]
        else:
            positions, poses, conf, widths = self.run_tsgrasp(timings)
        t = time.perf_counter()
        positions, poses, conf, widths = (x.cpu() for x in (positions, poses, conf, widths))
        plane = support_plane(newest.points_cam, self.cfg.selection, newest.T_world_cam)
        idx = select_on_support(positions, conf, poses, widths, newest.points_cam, self.cfg.selection, plane)
        timings["selection"] = time.perf_counter() - t
        poses_cam = poses[idx].double().numpy()
        res = Grasps(poses_cam, newest.T_world_cam @ poses_cam, widths[idx].numpy(), conf[idx].numpy(),
                     positions[idx].numpy(), newest.stamp, len(self.window), timings,
                     support_plane_world=None if plane is None else plane_to_world(plane, newest.T_world_cam))
        if self.keep_dense:
            res.all_points_cam, res.all_confidences = positions.numpy(), conf.numpy()
        return res

    def run_tsgrasp(self, timings: dict[str, float]):
        if self.model.cfg.coarse:
            return self.run_coarse(timings)
        if self.keyframe_every > 1:
            return self.run_keyed(timings)
        window, self._dropped_window = self.window_within_range()
        frames = [f.to(self.device) for f in window]
        if self.cfg.pad_window:
            frames = pad_window(frames, self.frames)
        return predict_newest(self.model, frames, timings, dtype=self.dtype, min_conf=self.min_conf)

    def run_coarse(self, timings: dict[str, float]):
        """A coarse-fusion push: encode the newest frame once, keep its code on the frame, fuse it with the
        codes the older frames left (moved by ``T_latest_i``), decode the newest frame only."""
        t0 = time.perf_counter()
        newest = self.window[-1]
        T_latest_world = invert(newest.T_world_cam)
        first = self.frames - len(self.window)
        with autocast(self.dtype, self.device):
            levels, newest.code = encode_frame(self.model, newest.points_cam.to(self.device))
            t1 = time.perf_counter()
            kept = [(first + j, f) for j, f in enumerate(self.window) if f.code is not None]
            T = torch.stack([torch.from_numpy(compose(T_latest_world, f.T_world_cam)) for _, f in kept])
            out = predict_cached(self.model, levels, [f.code for _, f in kept], T, [s for s, _ in kept],
                                 self.cfg.max_range, self.min_conf)
        pts = newest.points_cam.to(self.device)
        poses, conf, width = decode_grasps(pts, out)
        timings.update(encode=t1 - t0, fuse_decode=time.perf_counter() - t1)
        return pts, poses, conf, width

    def run_keyed(self, timings: dict[str, float]):
        """A keyframe push (``stream.keyed``)."""
        *out, self._dropped_window = self.keyed.run(self.window, self.frames, timings, self.dtype, self.device,
                                                    self.min_conf, pad=self.cfg.pad_window)
        return out

    def empty(self, frame: _Frame, timings: dict[str, float]) -> Grasps:
        z4, z = np.zeros((0, 4, 4)), np.zeros(0)
        return Grasps(z4, z4, z, z, np.zeros((0, 3)), frame.stamp, len(self.window), timings)
