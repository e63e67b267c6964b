"""``ProcessDetector``: the detector in a child process, with ``BackgroundDetector``'s behaviour."""

import numpy as np
import pytest

from tsgrasp.stream import DetectorConfig, GraspDetector, ProcessDetector, detector_in_process

from .test_detector import ALL, CAM, clip, tiny_model


def tiny_detector() -> GraspDetector:
    """Module-level, so the child can import it: the factory crosses the process boundary by name."""
    # fp32 pinned: the tests' fp32-when-auto patch does not reach the spawned child, which on a bf16 CPU may pick bf16
    return GraspDetector(tiny_model(2), DetectorConfig(selection=ALL, threads=1, precision="fp32"), keep_dense=True)


def not_a_detector():
    return tiny_model(2)


def test_the_child_gives_the_direct_pushes_grasps_reports_errors_and_drops():
    depths, poses = clip(4)
    direct = tiny_detector()
    with ProcessDetector(tiny_detector) as pd:
        for i in (0, 1):
            pd.submit(depths[i], CAM.K, poses[i], float(i))
            got, want = pd.wait(60), direct.push(depths[i], CAM.K, poses[i], float(i))
            assert got.stamp == want.stamp and got.frames_fused == want.frames_fused
            np.testing.assert_array_equal(got.all_confidences, want.all_confidences)
            np.testing.assert_array_equal(got.poses_world, want.poses_world)
        pd.submit(depths[2] > 0, CAM.K, poses[2], 2.0)  # a boolean mask for depth: refused by the push
        with pytest.raises(ValueError, match="depth"):
            pd.wait(60)
        assert pd.latest().stamp == 1.0
        for k in range(20):  # far faster than pushes: all but the newest waiting frame are dropped
            pd.submit(depths[3], CAM.K, poses[3], 3.0 + k)
        res = pd.wait(60)
        assert res.stamp == 22.0
        assert pd.submitted == 23 and pd.processed + pd.dropped == 23 and pd.dropped > 0
    with pytest.raises(RuntimeError, match="closed"):
        pd.submit(depths[0], CAM.K, poses[0], 30.0)
    pd.close()  # idempotent


def test_a_factory_that_fails_raises_in_the_constructor():
    with pytest.raises(ValueError, match="GraspDetector"):
        ProcessDetector(not_a_detector)
    with pytest.raises(ValueError, match="picklable"):
        ProcessDetector(lambda: tiny_detector())


def test_a_child_that_dies_is_reported_and_wait_does_not_hang():
    depths, poses = clip(1)
    pd = ProcessDetector(tiny_detector)
    pd._proc.kill()
    pd._proc.join()
    with pytest.raises(RuntimeError, match="process ended"):
        for _ in range(50):  # the reader notices within its 0.5 s poll
            pd.wait(1)
            pd.submit(depths[0], CAM.K, poses[0], 0.0)
    pd.close()


def test_a_shipped_models_factory_is_picklable():
    import pickle

    factory = detector_in_process("tsgrasp-1", DetectorConfig(threads=1))
    assert isinstance(pickle.loads(pickle.dumps(factory))(), GraspDetector)


def test_errors_cross_the_pipe_as_text_and_come_back_as_built_in_types():
    from tsgrasp.stream.process import _as_text, _rebuilt

    err = ValueError("depth: expected metres")
    err.add_note("raised by the background push of the frame stamped 1.0")
    back = _rebuilt(_as_text(err))
    assert type(back) is ValueError and str(back) == str(err) and back.__notes__ == err.__notes__

    class Custom(Exception):
        pass

    custom = _rebuilt(_as_text(Custom("x")))
    assert isinstance(custom, RuntimeError) and "Custom: x" in str(custom)
    assert _rebuilt(_as_text(None)) is None
