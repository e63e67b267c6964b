import math

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from tsgrasp.geometry import PinholeCamera, depth_from_uint16, depth_to_uint16

cams = st.builds(
    PinholeCamera.from_fov, st.integers(8, 64), st.integers(8, 64), st.floats(20.0, 90.0)
)


@given(cams, st.floats(0.2, 3.0), st.integers(0, 2**32 - 1))
def test_depth_to_points_to_pixels_round_trip(cam, scale, seed):
    rng = np.random.default_rng(seed)
    depth = rng.uniform(0.1, 1.0, size=(cam.height, cam.width)) * scale
    pts, pix = cam.depth_to_points(depth, return_pixels=True)
    uv, z = cam.project(pts)
    np.testing.assert_allclose(uv, pix, atol=1e-6)
    np.testing.assert_allclose(z, depth[pix[:, 1], pix[:, 0]])


def test_invalid_depth_never_becomes_points():
    cam = PinholeCamera.from_fov(4, 3, 60.0)
    depth = np.full((3, 4), 1.0)
    depth[0, 0], depth[0, 1], depth[0, 2], depth[0, 3] = 0.0, np.nan, np.inf, -1.0
    depth[1, 0] = 5.0  # beyond z_max
    pts = cam.depth_to_points(depth, z_max=2.0)
    assert pts.shape == (7, 3)
    assert np.isfinite(pts).all() and (pts[:, 2] == 1.0).all()


def test_opencv_axes():
    cam = PinholeCamera(3, 3, 1.0, 1.0, 1.0, 1.0)
    depth = np.ones((3, 3))
    pts, pix = cam.depth_to_points(depth, return_pixels=True)
    right_bottom = pts[(pix[:, 0] == 2) & (pix[:, 1] == 2)][0]
    np.testing.assert_allclose(right_bottom, [1.0, 1.0, 1.0])  # x right, y down, z forward


def test_torch_depth_matches_numpy():
    cam = PinholeCamera.from_fov(16, 12, 45.0)
    depth = np.random.default_rng(0).uniform(0.5, 1.5, (12, 16)).astype(np.float32)
    depth[3, 4] = 0
    np.testing.assert_allclose(cam.depth_to_points(torch.from_numpy(depth)).numpy(),
                               cam.depth_to_points(depth), rtol=1e-6)


def test_fov_gives_expected_focal_length():
    cam = PinholeCamera.from_fov(300, 300, 30.0)
    assert cam.fy == pytest.approx(150 / math.tan(math.radians(15)))
    assert cam.K.shape == (3, 3)


def test_mismatched_depth_and_intrinsics_named():
    cam = PinholeCamera.from_fov(640, 480, 45.0)
    with pytest.raises(ValueError, match=r"expected shape \(H, W\) = \(480, 640\).*got \(300, 300\)"):
        cam.depth_to_points(np.ones((300, 300)))


def test_integer_depth_needs_a_unit():
    cam = PinholeCamera.from_fov(4, 4, 45.0)
    with pytest.raises(ValueError, match="uint16"):
        cam.depth_to_points(np.ones((4, 4), dtype=np.uint16))
    depth = np.array([[0.5, np.nan], [0.0, 6.5535]])
    counts = depth_to_uint16(depth, 1e-4)
    np.testing.assert_array_equal(counts, [[5000, 0], [0, 65535]])
    np.testing.assert_allclose(depth_from_uint16(counts, 1e-4), [[0.5, 0], [0, 6.5535]], rtol=1e-6)


@pytest.mark.parametrize("kwargs", [dict(width=0, height=4, fx=1, fy=1, cx=0, cy=0),
                                    dict(width=4, height=4, fx=-1, fy=1, cx=0, cy=0)])
def test_bad_intrinsics(kwargs):
    with pytest.raises(ValueError):
        PinholeCamera(**kwargs)


@given(st.floats(0.3, 5.0), st.integers(0, 2**31 - 1))
def test_angular_spacing_is_the_pixel_angle_of_a_full_frame_whatever_the_distance(distance, seed):
    """A wall seen face-on at any distance: every pixel kept gives about one pixel's angle (a little less: an
    off-axis pixel's neighbour is as far in metres, its range longer); keeping a quarter of them at random,
    about twice that (spacing goes as one over the square root of the density)."""
    from tsgrasp.geometry import angular_spacing

    cam = PinholeCamera.from_fov(120, 90, 45.0)
    points = cam.depth_to_points(np.full((90, 120), distance, dtype=np.float32))
    full = angular_spacing(points)
    assert 0.85 / cam.fx < full <= 1.001 / cam.fx
    rng = np.random.default_rng(seed)
    quarter = angular_spacing(points[rng.choice(len(points), len(points) // 4, replace=False)])
    assert 1.6 < quarter / full < 2.6


def test_angular_spacing_of_too_few_points_is_nan_and_a_bad_shape_is_named():
    from tsgrasp.geometry import angular_spacing

    assert math.isnan(angular_spacing(np.ones((4, 3))))
    with pytest.raises(ValueError, match=r"expected shape \(P, 3\), got \(4, 2\)"):
        angular_spacing(np.zeros((4, 2)))
