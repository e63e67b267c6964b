"""``ProcessDetector``: a :class:`GraspDetector` in a process of its own, with ``BackgroundDetector``'s API.

Why a process: the caller's control loop and the detector then share neither the interpreter lock nor GNU OpenMP's
thread pools. On the 2-core benchmark VM (``benchmarks/stream.py`` section 11,
``reports/background/loop-amd-2026-12-24.md``), with a 100 Hz Python loop on the main thread handing over a 30 Hz
camera's frames, a TSGrasp-1 push took 236 ms on a thread (573 ms when the loop kept half of each tick busy) and
199 ms in a process (244 ms); the keyed TSGrasp-4 430 / 733 ms against 333 / 434. On a thread the interpreter
lock and a second OpenMP pool (libgomp then cuts its spin-wait short) slow the sparse engine's thousands of small
steps. A process starts in a few seconds (it imports torch and builds its detector) and costs a copy of each frame
through a pipe.

The child is started with ``spawn`` (a fresh interpreter, as on macOS and Windows), so, as with any spawned
process, a script that makes one needs the ``if __name__ == "__main__":`` guard. The child builds its detector
from ``factory``, a picklable callable (a module-level function or a
``functools.partial`` of one, e.g. :func:`detector_in_process` below), so no model crosses the process boundary.
At most one frame is in the child at a time: a frame submitted while it pushes waits in this process, and a
newer one replaces it (counted in ``dropped``), so the child always gets the freshest frame the moment it is
free. (Letting frames queue in the pipe for the child to skip did not work: they reach it a few at a time, so it
pushed stale frames, 1-2.7 s behind, `benchmarks/stream.py` section 11.) Results and errors come back through a
second pipe; a reader thread records them, so ``latest``, ``wait`` and the counters behave as
``BackgroundDetector``'s.
"""

from __future__ import annotations

import builtins
import functools
import logging
import multiprocessing as mp
import threading
from collections.abc import Callable
from multiprocessing.connection import Connection

from .background import Handoff, Submitted, push_submitted
from .detector import DetectorConfig, GraspDetector, Grasps

log = logging.getLogger(__name__)

START_TIMEOUT_S = 120.0
"""How long the child may take to import torch and build its detector before the constructor gives up."""


def detector_in_process(model: str, cfg: DetectorConfig = DetectorConfig(), keep_dense: bool = False,
                        training_crop: bool = False, device: str = "cpu",
                        training_workspace: bool = True) -> Callable[[], GraspDetector]:
    """A picklable factory of a shipped model's detector on ``device`` ("cuda": the child owns the GPU; spawn
    is what CUDA needs in a child anyway), for :class:`ProcessDetector`."""
    from .run import detector_for

    return functools.partial(detector_for, model, cfg, keep_dense, training_crop, device, training_workspace)


def _serve(factory: Callable[[], GraspDetector], frames: Connection, results: Connection) -> None:
    """The child: build the detector, then push each frame that arrives until a None does."""
    try:
        detector = factory()
        if not isinstance(detector, GraspDetector):
            raise ValueError(f"factory: expected it to return a GraspDetector, got {type(detector).__name__}")
    except Exception as err:
        results.send(("failed", _as_text(err)))
        return
    results.send(("ready", None))
    while (frame := frames.recv()) is not None:
        result, error = push_submitted(detector, frame)
        results.send(("done", (result, _as_text(error))))


ErrorText = tuple[str, str, tuple[str, ...]]
"""An error as plain text for the pipe: its type's name, its message, its notes."""


def _as_text(err: BaseException | None) -> ErrorText | None:
    return None if err is None else (type(err).__name__, str(err), tuple(getattr(err, "__notes__", ())))


def _rebuilt(text: ErrorText | None) -> BaseException | None:
    """The error again on this side: a built-in exception of the same type (ValueError, OSError, ...), any other
    type as a RuntimeError naming it; only text crosses the pipe, never an object to reconstruct."""
    if text is None:
        return None
    name, message, notes = text
    kind = getattr(builtins, name, None)
    builtin = isinstance(kind, type) and issubclass(kind, Exception)
    err = kind(message) if builtin else RuntimeError(f"{name}: {message}")
    for note in notes:
        if hasattr(err, "add_note"):
            err.add_note(note)
    return err


class ProcessDetector(Handoff):
    """Runs the detector ``factory()`` builds in a child process over the newest submitted frame (module
    docstring). ``on_result(grasps)`` is called on a reader thread of this process, before :meth:`wait` returns
    (so, as for ``BackgroundDetector``, it must not call :meth:`wait`). Use as a context manager or call
    :meth:`close`; the child is a daemon process, ended with this one."""

    def __init__(self, factory: Callable[[], GraspDetector], on_result: Callable[[Grasps], None] | None = None,
                 start_timeout: float = START_TIMEOUT_S):
        super().__init__(on_result)
        ctx = mp.get_context("spawn")  # a fresh interpreter: no forked torch or OpenMP state
        frames_out, frames_in = ctx.Pipe(duplex=False)
        results_out, results_in = ctx.Pipe(duplex=False)
        self._proc = ctx.Process(target=_serve, args=(factory, frames_out, results_in), daemon=True,
                                 name="tsgrasp-detector")
        try:
            self._proc.start()
        except Exception as err:  # spawn must serialise the factory: a lambda or a local function cannot be
            raise ValueError(f"factory: expected a picklable callable (a module-level function or a functools.partial "
                             f"of one, e.g. detector_in_process(...)), got {factory!r} ({err})") from err
        frames_out.close()
        results_in.close()
        self._frames, self._results = frames_in, results_out
        self._pending: Submitted | None = None
        self._in_flight = False
        if not self._results.poll(start_timeout):
            self._proc.kill()
            raise RuntimeError(f"ProcessDetector: the detector process did not start in {start_timeout:g} s")
        try:
            kind, payload = self._results.recv()
        except EOFError:  # it died before saying anything: an import or memory failure in the child
            self._proc.join()
            raise RuntimeError(f"ProcessDetector: the detector process ended while starting (exit code "
                               f"{self._proc.exitcode})") from None
        if kind == "failed":
            self._proc.join()
            raise _rebuilt(payload)
        self._reader = threading.Thread(target=self._read, name="tsgrasp-detector-results", daemon=True)
        self._reader.start()

    def _send(self, frame: Submitted) -> None:
        if not self._proc.is_alive():
            raise RuntimeError(f"ProcessDetector: the detector process ended (exit code {self._proc.exitcode})")
        if not self._in_flight:
            self._frames.send(frame)
            self._in_flight = True
            return
        if self._pending is not None:
            self.dropped += 1
        self._pending = frame

    def _stop(self, timeout: float | None) -> None:
        with self._cond:  # under the lock: the reader sends frames under it too, and two writers would interleave
            if self._pending is not None:
                self._pending = None
                self.dropped += 1
            try:
                self._frames.send(None)
            except OSError:  # the child is gone already
                pass
        self._proc.join(timeout)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join()
        self._reader.join(timeout)
        with self._cond:  # a frame the child never finished
            self.dropped = self.submitted - self.processed
            self._cond.notify_all()

    def _read(self) -> None:
        while True:
            try:
                if not self._results.poll(0.5):
                    if self._proc.is_alive():
                        continue
                    self._lost()
                    return
                kind, (result, error) = self._results.recv()
                error = _rebuilt(error)
            except (EOFError, OSError):  # the child closed its end: it ended
                self._lost()
                return
            with self._cond:  # the child is free: give it the frame waiting here, before anything else
                frame, self._pending = self._pending, None
                self._in_flight = frame is not None and not self._closed
                if self._in_flight:
                    self._frames.send(frame)
            self._finish(result, error)

    def _lost(self) -> None:
        """The child died on its own (killed, out of memory, a crash in native code), or was closed: what it had
        is dropped, and unless closed on purpose the next call raises; the detector then counts as closed, so
        wait() cannot hang."""
        with self._cond:
            if not self._closed:
                self._error = RuntimeError(f"ProcessDetector: the detector process ended (exit code "
                                           f"{self._proc.exitcode}) with {self.submitted - self.processed} frames "
                                           "not pushed")
                self._closed = True
            self._pending = None
            self.dropped = self.submitted - self.processed
            self._cond.notify_all()
