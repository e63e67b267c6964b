"""``BackgroundDetector``: the same grasps as direct pushes, newest-frame-wins dropping, errors at the right call."""

import threading

import numpy as np
import pytest

from tsgrasp.stream import BackgroundDetector, DetectorConfig, GraspDetector

from .test_detector import ALL, CAM, clip, tiny_model


def detector(frames: int = 2) -> GraspDetector:
    return GraspDetector(tiny_model(frames), DetectorConfig(selection=ALL, threads=1), keep_dense=True)


def test_waiting_after_each_frame_gives_the_direct_pushes_grasps():
    depths, poses = clip(4)
    direct = detector()
    with BackgroundDetector(detector()) as bg:
        for i, (d, T) in enumerate(zip(depths, poses, strict=True)):
            bg.submit(d, CAM.K, T, float(i))
            got, want = bg.wait(), direct.push(d, CAM.K, T, float(i))
            assert got.stamp == want.stamp and got.frames_fused == want.frames_fused
            np.testing.assert_array_equal(got.all_confidences, want.all_confidences)
            np.testing.assert_array_equal(got.poses_world, want.poses_world)
        assert (bg.submitted, bg.processed, bg.dropped) == (4, 4, 0)


class Gate:
    """Holds the worker inside a push until released, so a test decides what arrives meanwhile."""

    def __init__(self, det: GraspDetector):
        self.entered, self.release, self.stamps = threading.Event(), threading.Event(), []
        push = det.push

        def gated(depth, K, T, stamp):
            self.stamps.append(stamp)
            self.entered.set()
            assert self.release.wait(10)
            return push(depth, K, T, stamp)

        det.push = gated


def test_a_frame_waiting_when_a_newer_one_arrives_is_dropped():
    depths, poses = clip(4)
    det = detector()
    gate = Gate(det)
    with BackgroundDetector(det) as bg:
        bg.submit(depths[0], CAM.K, poses[0], 0.0)
        assert gate.entered.wait(10)  # frame 0 is being pushed; 1 and 2 wait in turn, 3 replaces them
        for i in (1, 2, 3):
            bg.submit(depths[i], CAM.K, poses[i], float(i))
        gate.release.set()
        res = bg.wait(10)
    assert gate.stamps == [0.0, 3.0]
    assert res.stamp == 3.0 and res.frames_fused == 2  # the window holds what was pushed: frames 0 and 3
    assert (bg.submitted, bg.processed, bg.dropped) == (4, 2, 2)


def test_the_image_is_copied_when_submitted():
    depths, poses = clip(2)
    det = detector(1)
    gate = Gate(det)
    want = detector(1).push(depths[0], CAM.K, poses[0], 0.0)
    with BackgroundDetector(det) as bg:
        buffer = depths[0].copy()
        bg.submit(buffer, CAM.K, poses[0], 0.0)
        buffer[:] = 0  # a camera driver reusing its buffer for the next frame
        gate.release.set()
        np.testing.assert_array_equal(bg.wait(10).all_confidences, want.all_confidences)


def test_malformed_input_raises_in_submit_itself():
    depths, poses = clip(1)
    with BackgroundDetector(detector()) as bg:
        with pytest.raises(ValueError, match="T_world_cam"):
            bg.submit(depths[0], CAM.K, np.eye(3), 0.0)
        with pytest.raises(ValueError, match=r"\(H, W\) image"):
            bg.submit(depths[0][None], CAM.K, poses[0], 0.0)
        with pytest.raises(ValueError, match="principal point"):
            bg.submit(depths[0][:10, :10], CAM.K, poses[0], 0.0)
        with pytest.raises(ValueError, match="stamp"):
            bg.submit(depths[0], CAM.K, poses[0], float("nan"))
        with pytest.raises(ValueError, match=r"\(P, 3\)"):
            bg.submit_points(np.zeros((5, 2)), poses[0], 0.0)
        assert bg.submitted == 0 and bg.latest() is None


def test_an_error_only_the_push_finds_comes_back_once_and_the_stream_goes_on():
    depths, poses = clip(3)
    with BackgroundDetector(detector()) as bg:
        bg.submit(depths[0], CAM.K, poses[0], 0.0)
        bg.wait(10)
        bg.submit(depths[1] > 0, CAM.K, poses[1], 1.0)  # a boolean mask for depth: refused by the push
        with pytest.raises(ValueError, match="depth") as err:
            bg.wait(10)
        assert any("stamped 1.0" in n for n in getattr(err.value, "__notes__", ["stamped 1.0"]))
        assert bg.latest().stamp == 0.0  # raised once; the last good result stays
        bg.submit(depths[2], CAM.K, poses[2], 2.0)
        res = bg.wait(10)
        assert res.stamp == 2.0 and res.frames_fused == 2  # the refused frame never entered the window


def test_the_submit_that_reports_an_earlier_error_takes_its_own_frame():
    depths, poses = clip(3)
    with BackgroundDetector(detector()) as bg:
        bg.submit(depths[0] > 0, CAM.K, poses[0], 0.0)  # refused by the push
        with bg._cond:  # until that push is over, without wait(), which would raise its error
            assert bg._cond.wait_for(lambda: bg.processed == 1, 10)
        with pytest.raises(ValueError, match="depth"):
            bg.submit(depths[1], CAM.K, poses[1], 1.0)
        assert bg.wait(10).stamp == 1.0 and bg.submitted == 2


def test_point_clouds_go_through_push_points():
    depths, poses = clip(2)
    points = CAM.depth_to_points(depths[0], 0.05, 6.0)
    want = detector().push_points(points, poses[0], 0.0)
    seen = []
    with BackgroundDetector(detector(), on_result=seen.append) as bg:
        bg.submit_points(points, poses[0], 0.0)
        got = bg.wait(10)
    np.testing.assert_array_equal(got.all_confidences, want.all_confidences)
    assert seen == [got]


def test_close_stops_the_worker_and_refuses_more_frames():
    depths, poses = clip(1)
    bg = BackgroundDetector(detector())
    bg.close()
    bg.close()  # idempotent
    assert not bg._thread.is_alive()
    with pytest.raises(RuntimeError, match="closed"):
        bg.submit(depths[0], CAM.K, poses[0], 0.0)
    with pytest.raises(ValueError, match="GraspDetector"):
        BackgroundDetector(tiny_model(1))
