import numpy as np
import pytest

from tsgrasp.geometry import PinholeCamera
from tsgrasp.stream import DetectorConfig
from tsgrasp.stream.checks import SPARSE_SLACK, check_intrinsics, dense_warning, depth_in_metres, sparse_warning

CAM = PinholeCamera.from_fov(64, 48, 45.0)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(workspace=(0.5, -0.5, 0.0, -0.5, 0.5, 0.4)), "x is not"),
        (dict(workspace=(0.0, 0.0, 0.1)), "six finite numbers"),
        (dict(workspace=(0, 0, 0, 1, 1, float("nan"))), "six finite numbers"),
        (dict(z_range=(2.0, 1.0)), r"0 <= min < max"),
        (dict(z_range=(-1.0, 1.0)), r"0 <= min < max"),
        (dict(depth_unit=0.0), "depth_unit: expected a positive"),
        (dict(depth_unit=float("inf")), "depth_unit: expected a positive"),
        (dict(max_range=-1.0), "max_range: expected a positive"),
    ],
)
def test_detector_config_is_validated_at_construction(kwargs, message):
    with pytest.raises(ValueError, match=message):
        DetectorConfig(**kwargs)


def test_good_config_passes():
    cfg = DetectorConfig(workspace=(-0.5, -0.5, -0.02, 0.5, 0.5, 0.4), z_range=(0.0, 3.0), depth_unit=1e-4)
    assert cfg.z_range == (0.0, 3.0)


@pytest.mark.parametrize(
    "K, message",
    [
        (CAM.K.T, "looks transposed"),
        (np.vstack([CAM.K[:2], [0, 0, 2.0]]), r"bottom row \[0.0, 0.0, 2.0\]"),
        (CAM.K + np.array([[0, 0, 0], [1.0, 0, 0], [0, 0, 0]]), r"K\[1, 0\] = 1"),
        (CAM.K * np.array([[-1, 1, 1], [1, 1, 1], [1, 1, 1]]), "positive focal lengths"),
        (CAM.K * np.array([[1, 1, 3], [1, 1, 1], [1, 1, 1]]), "mismatched sizes"),
        (CAM.K * np.array([[np.nan, 1, 1], [1, 1, 1], [1, 1, 1]]), "non-finite entries"),
        (CAM.K[:2], r"got shape \(2, 3\)"),
    ],
)
def test_malformed_intrinsics_raise(K, message):
    with pytest.raises(ValueError, match=message):
        check_intrinsics(K, CAM.width, CAM.height)


def test_intrinsics_for_another_resolution_warn_with_the_fix():
    K, warning = check_intrinsics(CAM.K, CAM.width, CAM.height)
    assert warning is None
    half = CAM.K.copy()
    half[:2] /= 2  # calibrated at 32x24, used on a 64x48 image
    _, warning = check_intrinsics(half, CAM.width, CAM.height)
    assert "is K for a 32x24 image" in warning and "Scale fx, fy, cx, cy" in warning


def test_float_millimetres_and_masks_raise():
    depth = np.full((48, 64), 0.8, np.float32)
    metres, warning = depth_in_metres(depth, 0.001, (0.05, 6.0))
    assert warning is None and metres.dtype == np.float32
    with pytest.raises(ValueError, match="divide it by 1000"):
        depth_in_metres(depth * 1000, 0.001, (0.05, 6.0))
    with pytest.raises(ValueError, match="boolean mask"):
        depth_in_metres(depth > 0, 0.001, (0.05, 6.0))
    with pytest.raises(ValueError, match="dtype complex"):
        depth_in_metres(depth.astype(np.complex64), 0.001, (0.05, 6.0))


def test_integer_depth_in_another_unit_warns_naming_the_unit():
    tenth_mm = np.full((48, 64), 8000, np.uint16)  # 0.8 m in 0.1 mm counts
    metres, warning = depth_in_metres(tenth_mm, 0.001, (0.05, 6.0))
    assert "depth_unit 0.0001 would put 100%" in warning
    metres, warning = depth_in_metres(tenth_mm, 1e-4, (0.05, 6.0))
    assert warning is None and np.allclose(metres, 0.8)
    assert depth_in_metres(np.zeros((4, 4), np.uint16), 0.001, (0.05, 6.0))[1] is None  # no returns: no guess


def test_8_bit_depth_is_refused_and_negative_depth_explained():
    """A uint8 picture of depth read as millimetres, or an OpenGL -z buffer, gave 0 grasps and no word."""
    for dtype in (np.uint8, np.int8):
        with pytest.raises(ValueError, match="8-bit images are normalised pictures of depth"):
            depth_in_metres(np.full((48, 64), 100, dtype), 0.001, (0.05, 6.0))
    for depth in (np.full((48, 64), -0.8, np.float32), np.full((48, 64), -800, np.int16)):
        metres, warning = depth_in_metres(depth, 0.001, (0.05, 6.0))
        assert "negate an OpenGL-style -z depth buffer" in warning and (metres < 0).all()
    mixed = np.full((48, 64), -0.8, np.float32)
    mixed[0, 0] = 0.8  # some positive depth: no guess
    assert depth_in_metres(mixed, 0.001, (0.05, 6.0))[1] is None
    assert depth_in_metres(np.full((4, 4), np.nan, np.float32), 0.001, (0.05, 6.0))[1] is None


def test_range_warning_names_the_frame_and_the_training_span():
    from tsgrasp.stream.checks import RANGE_SLACK, range_warning

    points = np.array([[0.0, 0.0, 0.4], [0.0, 0.1, 0.5], [0.1, 0.0, 0.45]])
    message = range_warning(points, (1.4, 2.6), "tsgrasp-1")
    assert "median 0.46 m" in message and "1.40-2.60 m" in message and "tsgrasp-1" in message
    assert range_warning(points, (0.3, 0.8), "m") is None
    assert range_warning(points, (0.46 * RANGE_SLACK * 0.99, 1.0), "m") is None  # inside the slack
    assert range_warning(points, None, "m") is None  # a record without views: no check
    assert range_warning(np.zeros((0, 3)), (1.4, 2.6), "m") is None


def test_frames_much_sparser_than_training_are_warned_and_others_are_not():
    trained = (0.0036, 0.0052)
    assert sparse_warning(0.0050, trained, "m") is None
    assert sparse_warning(0.0052 * SPARSE_SLACK * 0.99, trained, "m") is None
    assert sparse_warning(float("nan"), trained, "m") is None
    assert sparse_warning(0.0080, None, "m") is None  # a record without the measure
    message = sparse_warning(0.0080, trained, "tsgrasp-1")
    assert "8.0 mrad apart" in message and "3.6-5.2 mrad of tsgrasp-1's training frames" in message
    assert "--points-per-frame" in message and "-sparse models" in message


def test_frames_much_denser_than_training_are_warned_and_others_are_not():
    trained = (0.0065, 0.0102)  # tsgrasp-4-sparse's training frames (3 000 points each)
    assert dense_warning(0.0070, trained, "m") is None
    assert dense_warning(0.0065 / SPARSE_SLACK * 1.01, trained, "m") is None
    assert dense_warning(0.0200, trained, "m") is None  # sparser: sparse_warning's case, not this one
    assert dense_warning(float("nan"), trained, "m") is None and dense_warning(0.004, None, "m") is None
    message = dense_warning(0.0040, trained, "tsgrasp-4-sparse")
    assert "4.0 mrad apart" in message and "denser than the 6.5-10.2 mrad of tsgrasp-4-sparse's" in message
    assert "max_points_per_frame" in message
