"""``BackgroundDetector``: a :class:`GraspDetector` on its own thread, for control loops faster than a push.

A robot's loop runs at 100 Hz or more and a camera at 30 Hz, while a push takes 0.2-0.4 s on a laptop CPU
(``benchmarks/stream.py``). Calling ``push`` in the loop would stall it for that long. Here ``submit`` hands a
frame over and returns at once, a worker thread pushes the newest frame it holds, and ``latest`` returns the most
recent grasps without waiting. A frame that is still waiting when a newer one arrives is dropped (counted in
``dropped``): grasps always come from the freshest frame the detector could reach, not from a queue that falls
further behind. A multi-frame model then fuses the frames it was given, e.g. every 8th camera frame at 30 Hz,
which spreads its window over a wider baseline. :class:`~tsgrasp.stream.process.ProcessDetector` does the same
in a process of its own (no shared interpreter lock or OpenMP pool with the caller's threads).

Errors: what can be checked at once (array shapes, the pose, the stamp, the intrinsics against the image) raises
in ``submit`` itself; what only the push finds raises from the next ``submit``, ``latest`` or ``wait`` after it
(once, with a note naming the frame's stamp; a ``submit`` that raises it has taken its own frame all the same),
and the detector goes on with the frames after it (a push that raises leaves the detector as it was).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..geometry import check_rigid
from .checks import check_depth_image, check_intrinsics, check_points, check_stamp
from .detector import GraspDetector, Grasps

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Submitted:
    """One frame handed over: ``kind`` "depth" (``data`` an image, ``K`` its intrinsics) or "points"."""

    kind: str
    data: np.ndarray
    K: np.ndarray | None
    T_world_cam: np.ndarray
    stamp: float


def push_submitted(detector: GraspDetector, frame: Submitted) -> tuple[Grasps | None, Exception | None]:
    """Push ``frame``; its grasps, or the error it raised (noted with the frame's stamp) to hand to the caller."""
    try:
        if frame.kind == "depth":
            return detector.push(frame.data, frame.K, frame.T_world_cam, frame.stamp), None
        return detector.push_points(frame.data, frame.T_world_cam, frame.stamp), None
    except Exception as err:  # handed to the caller's next call
        if hasattr(err, "add_note"):
            err.add_note(f"raised by the background push of the frame stamped {frame.stamp}")
        log.debug("background push of the frame stamped %s raised %r", frame.stamp, err)
        return None, err


class Handoff:
    """The caller's side of a background detector: checked hand-over, counters, latest result, errors, wait.

    Subclasses start the worker and implement :meth:`_send` (give the worker a frame, under the lock) and
    :meth:`_stop`; the worker reports each push with :meth:`_finish`."""

    def __init__(self, on_result: Callable[[Grasps], None] | None):
        self.on_result = on_result
        self.submitted = self.processed = self.dropped = 0
        """Frames handed over; pushed (including those that raised); replaced by a newer one before their push."""
        self._cond = threading.Condition()
        self._closed = False
        self._latest: Grasps | None = None
        self._error: BaseException | None = None

    def submit(self, depth: np.ndarray, K: np.ndarray, T_world_cam: np.ndarray, stamp: float) -> None:
        """Hand over a depth frame (as :meth:`GraspDetector.push` takes it); returns without waiting. The image
        is copied, so the caller may reuse its buffer."""
        depth = np.array(depth, copy=True)
        check_depth_image(depth)
        check_intrinsics(K, depth.shape[1], depth.shape[0])
        self._hand_over(Submitted("depth", depth, np.array(K, dtype=np.float64), *self._pose(T_world_cam, stamp)))

    def submit_points(self, points_cam: np.ndarray, T_world_cam: np.ndarray, stamp: float) -> None:
        """Hand over a camera-frame point cloud ``(P, 3)`` (as :meth:`GraspDetector.push_points`); returns at once."""
        points = np.array(points_cam, dtype=np.float32, copy=True)
        check_points(points)
        self._hand_over(Submitted("points", points, None, *self._pose(T_world_cam, stamp)))

    def latest(self) -> Grasps | None:
        """The grasps of the most recently pushed frame (None before the first); raises a push's error once."""
        with self._cond:
            self._raise_error()
            return self._latest

    def wait(self, timeout: float | None = None) -> Grasps | None:
        """Block until every frame submitted so far is pushed or dropped (or ``timeout`` seconds pass), then
        return :meth:`latest`."""
        with self._cond:
            self._cond.wait_for(lambda: self.processed + self.dropped == self.submitted or self._closed, timeout)
            self._raise_error()
            return self._latest

    def close(self, timeout: float | None = None) -> None:
        """Stop the worker after the push in flight; a frame still waiting is dropped. Idempotent."""
        with self._cond:
            if self._closed:
                return
            self._closed = True
            self._cond.notify_all()
        self._stop(timeout)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @staticmethod
    def _pose(T_world_cam: np.ndarray, stamp: float) -> tuple[np.ndarray, float]:
        T = np.array(T_world_cam, dtype=np.float64)
        check_rigid(T, "T_world_cam")
        return T, check_stamp(stamp)

    def _hand_over(self, frame: Submitted) -> None:
        """Give the worker ``frame``, then raise an earlier push's error if there is one (the frame is taken all
        the same, so a loop that catches the error loses no frame)."""
        with self._cond:
            if self._closed:
                raise RuntimeError(f"{type(self).__name__}.submit: the detector was closed")
            self._send(frame)
            self.submitted += 1
            self._raise_error()

    def _finish(self, result: Grasps | None, error: BaseException | None, dropped: int = 0) -> None:
        """A push is over: ``result`` or ``error``, and ``dropped`` frames the worker skipped before it."""
        with self._cond:
            if error is None:
                self._latest = result
            else:
                self._error = error
        if result is not None and self.on_result is not None:  # before the push counts as done: wait() covers it
            try:
                self.on_result(result)
            except Exception:  # the caller's callback must not stop the detector
                log.exception("%s: on_result raised", type(self).__name__)
        with self._cond:
            self.processed += 1
            self.dropped += dropped
            self._cond.notify_all()

    def _raise_error(self) -> None:
        """Raise (and forget) the error of a background push; the lock is held."""
        err, self._error = self._error, None
        if err is not None:
            raise err

    def _send(self, frame: Submitted) -> None:
        raise NotImplementedError

    def _stop(self, timeout: float | None) -> None:
        raise NotImplementedError


class BackgroundDetector(Handoff):
    """Runs ``detector`` on a worker thread over the newest submitted frame; see the module docstring.

    ``on_result(grasps)`` is called on the worker thread after each push, before :meth:`wait` returns (so it must
    not call :meth:`wait` itself: that push is not over until it returns). Use as a context manager, or call
    :meth:`close` when done (the worker is a daemon thread either way)."""

    def __init__(self, detector: GraspDetector, on_result: Callable[[Grasps], None] | None = None):
        if not isinstance(detector, GraspDetector):
            raise ValueError(f"detector: expected a GraspDetector, got {type(detector).__name__}")
        super().__init__(on_result)
        self.detector = detector
        self._pending: Submitted | None = None
        self._thread = threading.Thread(target=self._work, name="tsgrasp-detector", daemon=True)
        self._thread.start()

    def _send(self, frame: Submitted) -> None:
        if self._pending is not None:
            self.dropped += 1
        self._pending = frame
        self._cond.notify_all()

    def _stop(self, timeout: float | None) -> None:
        with self._cond:
            if self._pending is not None:
                self._pending = None
                self.dropped += 1
            self._cond.notify_all()
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout)

    def _work(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._pending is not None or self._closed)
                if self._closed:
                    return
                frame, self._pending = self._pending, None
            result = error = None
            try:
                result, error = push_submitted(self.detector, frame)
            finally:  # whatever happened, the push is over and wait() must see it
                self._finish(result, error)
