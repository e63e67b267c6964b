import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from tsgrasp.geometry import (
    check_rigid,
    compose,
    invert,
    latest_frame_transforms,
    make_transform,
    points_to_latest_frame,
    transform_points,
)

from .strategies import rigid_transforms


@given(rigid_transforms())
def test_inverse_round_trip(T):
    np.testing.assert_allclose(compose(T, invert(T)), np.eye(4), atol=1e-9)
    np.testing.assert_allclose(invert(invert(T)), T, atol=1e-9)


@given(rigid_transforms())
def test_rotation_is_orthonormal_with_det_one(T):
    R = T[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-9)
    check_rigid(T)


@given(rigid_transforms(), rigid_transforms())
def test_transform_points_matches_homogeneous_product(T_a_b, T_b_c):
    pts = np.random.default_rng(1).normal(size=(7, 3))
    homo = np.concatenate([pts, np.ones((7, 1))], axis=1)
    expected = (T_a_b @ T_b_c @ homo.T).T[:, :3]
    np.testing.assert_allclose(transform_points(compose(T_a_b, T_b_c), pts), expected, atol=1e-9)


def test_torch_and_numpy_agree_batched():
    rng = np.random.default_rng(0)
    from scipy.spatial.transform import Rotation

    R = Rotation.random(5, random_state=1).as_matrix()
    T = make_transform(R, rng.normal(size=(5, 3)))
    pts = rng.normal(size=(5, 11, 3))
    out_np = transform_points(invert(T), pts)
    out_t = transform_points(invert(torch.from_numpy(T)), torch.from_numpy(pts))
    assert isinstance(out_t, torch.Tensor)
    np.testing.assert_allclose(out_t.numpy(), out_np, atol=1e-12)


@pytest.mark.parametrize(
    "matrix, message",
    [
        (np.eye(3), "expected shape"),
        (np.diag([1.0, 1.0, 2.0, 1.0]), "orthonormal"),
        (np.diag([1.0, 1.0, -1.0, 1.0]), "det"),
        (np.full((4, 4), np.nan), "NaN"),
        (np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1.0]]), "bottom row"),
    ],
)
def test_check_rigid_rejects(matrix, message):
    with pytest.raises(ValueError, match=message):
        check_rigid(matrix)


def test_bad_point_shape_is_named():
    with pytest.raises(ValueError, match=r"points: expected shape \(\.\.\., 3\), got \(4, 2\)"):
        transform_points(np.eye(4), np.zeros((4, 2)))


@given(st.lists(rigid_transforms(), min_size=1, max_size=4))
def test_latest_frame_transform(poses):
    T_world_cams = np.stack(poses)
    T_latest = latest_frame_transforms(T_world_cams)
    np.testing.assert_allclose(T_latest[-1], np.eye(4), atol=1e-9)
    # a world point seen by every camera lands on the same latest-frame point
    p_world = np.array([[0.1, -0.2, 0.3]])
    p_cams = np.stack([transform_points(invert(T), p_world) for T in T_world_cams])
    fused = points_to_latest_frame(p_cams, T_world_cams)
    expected = transform_points(invert(T_world_cams[-1]), p_world)
    np.testing.assert_allclose(fused, np.broadcast_to(expected, fused.shape), atol=1e-9)
