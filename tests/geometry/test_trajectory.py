import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tsgrasp.geometry import OrbitConfig, check_rigid, invert, look_at, sample_orbit, transform_points


@given(st.integers(0, 2**32 - 1), st.integers(1, 6))
def test_orbit_looks_at_target_from_distance(seed, n):
    cfg = OrbitConfig(target=(0.1, -0.2, 0.05))
    poses = sample_orbit(n, np.random.default_rng(seed), cfg)
    assert poses.shape == (n, 4, 4)
    dists = np.linalg.norm(poses[:, :3, 3] - cfg.target, axis=1)
    assert np.all((dists >= 1.5) & (dists <= 2.5))
    np.testing.assert_allclose(dists, dists[0])  # distance is constant along a trajectory
    for T in poses:
        check_rigid(T)
        target_cam = transform_points(invert(T), np.array([cfg.target]))[0]
        np.testing.assert_allclose(target_cam[:2], 0.0, atol=1e-9)  # on the optical axis
        assert target_cam[2] == pytest.approx(dists[0])
        elevation = math.degrees(math.asin((T[2, 3] - cfg.target[2]) / dists[0]))
        assert 20.0 - 1e-9 <= elevation <= 90.0 + 1e-9
        assert T[2, 1] <= 1e-9  # image y (down) never points up in the world


def test_yaw_steps_are_exactly_equal():
    poses = sample_orbit(5, np.random.default_rng(7), OrbitConfig(yaw_step_std_deg=10.0))
    yaw = np.unwrap(np.arctan2(poses[:, 1, 3], poses[:, 0, 3]))
    steps = np.diff(yaw)
    np.testing.assert_allclose(steps, steps[0], atol=1e-12)


def test_seeded_and_single_frame():
    a = sample_orbit(4, np.random.default_rng(1))
    b = sample_orbit(4, np.random.default_rng(1))
    np.testing.assert_array_equal(a, b)
    assert sample_orbit(1, np.random.default_rng(1)).shape == (1, 4, 4)


def test_look_at():
    T = look_at([0, 0, 2.0], [0, 0, 0], up=[0, 1.0, 0])
    check_rigid(T)
    np.testing.assert_allclose(transform_points(invert(T), np.zeros((1, 3))), [[0, 0, 2.0]], atol=1e-12)
    with pytest.raises(ValueError, match="parallel"):
        look_at([0, 0, 2.0], [0, 0, 0])


def test_bad_config():
    with pytest.raises(ValueError, match="distance_range"):
        OrbitConfig(distance_range=(2.0, 1.0))


@given(st.integers(0, 2**32 - 1), st.integers(2, 6))
def test_wrist_camera_approaches_its_target(seed, n):
    from tsgrasp.geometry import ApproachConfig, sample_approach

    cfg = ApproachConfig()
    target = np.array([0.05, -0.1, 0.04])
    poses = sample_approach(n, np.random.default_rng(seed), target, cfg)
    assert poses.shape == (n, 4, 4)
    dists = np.linalg.norm(poses[:, :3, 3] - target, axis=1)
    shake = 4 * cfg.shake  # the sideways shake moves the camera a little off its sphere
    assert 0.5 - shake <= dists[0] <= 0.8 + shake and 0.3 - shake <= dists[-1] <= 0.5 + shake
    assert np.all(np.diff(dists) <= 2 * shake)  # closing in, never backing off beyond the shake
    for T in poses:
        check_rigid(T)
        target_cam = transform_points(invert(T), target[None])[0]
        # the target stays near the optical axis: pointing error of a few degrees, plus the shake
        off_axis = math.degrees(math.atan2(np.linalg.norm(target_cam[:2]), target_cam[2]))
        assert target_cam[2] > 0 and off_axis < 4 * cfg.pointing_std_deg + math.degrees(shake / 0.3)


def test_wrist_config_is_checked():
    from tsgrasp.geometry import ApproachConfig

    with pytest.raises(ValueError, match="the camera approaches"):
        ApproachConfig(start_distance_range=(0.3, 0.4), end_distance_range=(0.3, 0.6))
    with pytest.raises(ValueError, match="fov_y_deg"):
        ApproachConfig(fov_y_deg=200)
