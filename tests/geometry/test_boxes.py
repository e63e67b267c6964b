"""Oriented-box overlap against a linear-programming oracle, the batched obstacle test, and the axis-aligned
crop test."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.optimize import linprog

from tsgrasp.geometry.boxes import boxes_hit, boxes_overlap, in_box

from .strategies import rigid_transforms

EPS = 1e-6


def half_spaces(T: np.ndarray, extents: np.ndarray, grow: float) -> tuple[np.ndarray, np.ndarray]:
    """``A x <= b`` of a box: ``|R^T (x - c)| <= extents / 2 + grow``."""
    R, c, h = T[:3, :3], T[:3, 3], extents / 2 + grow
    return np.vstack([R.T, -R.T]), np.concatenate([h + R.T @ c, h - R.T @ c])


def lp_overlap(T_a, e_a, T_b, e_b, grow_a: float = 0.0) -> bool:
    """The oracle: does some point satisfy both boxes' inequalities (a feasibility LP)?"""
    A1, b1 = half_spaces(T_a, e_a, grow_a)
    A2, b2 = half_spaces(T_b, e_b, 0.0)
    res = linprog(np.zeros(3), A_ub=np.vstack([A1, A2]), b_ub=np.concatenate([b1, b2]), bounds=[(None, None)] * 3)
    return res.status == 0


extents = arrays(np.float64, 3, elements=st.floats(0.01, 2.0))


@given(rigid_transforms(), extents, rigid_transforms(), extents)
def test_overlap_agrees_with_the_lp_oracle(T_a, e_a, T_b, e_b):
    # compared a hair apart on either side, so that boxes that just touch cannot flip the answer
    if boxes_overlap(T_a, e_a, T_b, e_b, margin=-EPS):
        assert lp_overlap(T_a, e_a, T_b, e_b)
    if lp_overlap(T_a, e_a, T_b, e_b, grow_a=-EPS):
        assert boxes_overlap(T_a, e_a, T_b, e_b)


def test_edge_on_edge_is_separated_only_by_a_cross_axis():
    # unit cubes turned 45 degrees, a about y and b about z: a's edge along y faces b's edge along z across x,
    # which is the cross product of those edges and none of the six face normals
    c = s = np.sqrt(0.5)
    T_a, T_b = np.eye(4), np.eye(4)
    T_a[:3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    T_b[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    for gap, want in ((0.05, False), (-0.05, True)):
        T_b[:3, 3] = [np.sqrt(2) + gap, 0, 0]  # each edge reaches sqrt(2) / 2 from its centre along x
        assert bool(boxes_overlap(T_a, np.ones(3), T_b, np.ones(3))) == want
        assert lp_overlap(T_a, np.ones(3), T_b, np.ones(3)) == want
    # the face normals alone would call the separated pair overlapping: the cross axes are what separates it
    T_b[:3, 3] = [np.sqrt(2) + 0.05, 0, 0]
    d = T_b[:3, 3] - T_a[:3, 3]
    for n in [*T_a[:3, :3].T, *T_b[:3, :3].T]:
        reach = 0.5 * (np.abs(T_a[:3, :3].T @ n).sum() + np.abs(T_b[:3, :3].T @ n).sum())
        assert abs(d @ n) < reach


def test_boxes_hit_flags_poses_whose_any_box_touches_an_obstacle():
    wall = (np.eye(4), np.array([1.0, 0.01, 1.0]))  # a thin wall in the plane y = 0
    poses = np.tile(np.eye(4), (3, 2, 1, 1))
    poses[0, :, 1, 3] = [0.2, 0.3]  # both boxes clear of the wall
    poses[1, :, 1, 3] = [0.2, 0.02]  # the second box pokes into it
    poses[2, :, 1, 3] = [-0.3, 0.2]
    extents = np.array([[0.1, 0.1, 0.1], [0.1, 0.05, 0.1]])
    np.testing.assert_array_equal(boxes_hit(poses, extents, [wall]), [False, True, False])
    np.testing.assert_array_equal(boxes_hit(poses, extents, [wall], margin=0.2), [True, True, True])
    with pytest.raises(ValueError, match=r"expected shape \(M, K, 4, 4\)"):
        boxes_hit(np.eye(4), extents, [wall])


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_in_box_is_the_broadcast_comparison_faces_included(seed):
    rng = np.random.default_rng(seed)
    lo = rng.uniform(-1, 0, 3)
    box = (*lo, *(lo + rng.uniform(0, 1, 3)))
    points = rng.uniform(-1.2, 1.2, (500, 3))
    points[:50] = np.where(rng.random((50, 3)) < 0.5, box[:3], box[3:])  # corners: on the faces exactly
    want = ((points >= np.asarray(box[:3])) & (points <= np.asarray(box[3:]))).all(axis=1)
    np.testing.assert_array_equal(in_box(points, box), want)
    assert want[:50].all()


def test_in_box_compares_in_the_dtype_of_an_array_box_and_in_float64_otherwise():
    points = np.array([[0.1, 0.0, 0.0]], dtype=np.float32)  # float32(0.1) lies above float64 0.1
    assert in_box(points, np.array([0, 0, 0, 0.1, 1, 1], dtype=np.float32))[0]  # the same float32 bound: a face
    assert not in_box(points, (0, 0, 0, 0.1, 1, 1))[0]
