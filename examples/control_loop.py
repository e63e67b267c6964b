"""A control loop that never waits for the grasp detector: the pattern the README's "In a control loop" describes.

A simulated 30 Hz depth camera (a generated tabletop orbit, ``tsgrasp.stream.run.demo_recording``) feeds a shipped
model running in a process of its own (``ProcessDetector``; ``--thread`` for a ``BackgroundDetector``) while a
100 Hz loop reads the newest grasps and prints, once a second, how old they are and where the best one is.
Replace ``Camera`` with your driver and the print with your controller.

    python examples/control_loop.py [--model tsgrasp-4] [--seconds 5] [--thread] [--device cuda]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from tsgrasp.stream import BackgroundDetector, DetectorConfig, ProcessDetector, detector_in_process
from tsgrasp.stream.run import DemoSceneConfig, demo_recording, detector_for


class Camera:
    """A stand-in for a depth camera driver: the frames of a generated orbit, one per 1 / ``hz`` seconds."""

    def __init__(self, hz: float = 30.0, frames: int = 60):
        rec, _ = demo_recording(DemoSceneConfig(frames=frames, yaw_step_deg=0.5))
        self.frames, self.hz, self.t0, self.sent = list(rec.frames()), hz, time.perf_counter(), 0

    def read(self):
        """The next frame ``(depth, K, T_world_cam, stamp)`` once it is due, else None."""
        now = time.perf_counter()
        if (now - self.t0) * self.hz < self.sent:
            return None
        depth, K, T, _ = self.frames[self.sent % len(self.frames)]
        self.sent += 1
        return depth, K, T, now


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="tsgrasp-4")
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--thread", action="store_true", help="a BackgroundDetector instead of a ProcessDetector")
    ap.add_argument("--device", default="cpu", help="where the model runs: cpu or cuda")
    args = ap.parse_args()
    cfg = DetectorConfig()  # the generated table's workspace and density come from training_crop below
    if args.thread:
        detector = BackgroundDetector(detector_for(args.model, cfg, training_crop=True, device=args.device))
    else:
        detector = ProcessDetector(detector_in_process(args.model, cfg, training_crop=True, device=args.device))
    camera = Camera()
    with detector:
        t0 = last_report = time.perf_counter()
        while (now := time.perf_counter()) - t0 < args.seconds:  # the 100 Hz control loop
            frame = camera.read()
            if frame is not None:
                detector.submit(*frame)
            grasps = detector.latest()
            if grasps is not None and now - last_report >= 1.0:
                last_report = now
                where = np.round(grasps.poses_world[0][:3, 3], 3) if len(grasps) else "none"
                print(f"t={now - t0:4.1f} s: grasps {1e3 * (now - grasps.stamp):4.0f} ms old, {len(grasps)} of them, "
                      f"best at {where}; frames handed over {detector.submitted}, pushed {detector.processed}")
            time.sleep(max(0.0, 0.01 - (time.perf_counter() - now)))
    print(f"done: {detector.processed} of {detector.submitted} frames pushed, {detector.dropped} dropped")


if __name__ == "__main__":  # needed: the ProcessDetector's child is spawned and imports this module
    main()
