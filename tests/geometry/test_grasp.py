import numpy as np
import torch
from hypothesis import given
from hypothesis import strategies as st

from tsgrasp.geometry import (
    CONTROL_POINTS,
    PANDA_DEPTH,
    SYMMETRIC_CONTROL_POINTS,
    PandaGripper,
    check_rigid,
    contacts_from_grasp,
    control_points,
    grasp_from_contact,
    transform_points,
)

from .strategies import orthogonal_pairs, unit_vectors

widths = st.floats(0.0, 0.08)


@given(orthogonal_pairs(), unit_vectors(), widths)
def test_pads_land_on_p_and_p_plus_wb(pair, p, w):
    b, a = pair
    T = grasp_from_contact(p, b, a, np.asarray(w))
    check_rigid(T)
    pads = transform_points(T, PandaGripper().finger_pads(w))
    b_unit = T[:3, 0]
    np.testing.assert_allclose(pads[0], p, atol=1e-9)
    np.testing.assert_allclose(pads[1], p + w * b_unit, atol=1e-9)
    np.testing.assert_allclose(contacts_from_grasp(T, np.asarray(w)), pads, atol=1e-9)


@given(orthogonal_pairs())
def test_rotation_columns_are_b_axb_a(pair):
    b, a = pair
    T = grasp_from_contact(np.zeros(3), b, a, np.asarray(0.04))
    R = T[:3, :3]
    np.testing.assert_allclose(R[:, 0], b, atol=1e-9)
    assert abs(R[:, 2] @ b) < 1e-9
    np.testing.assert_allclose(R[:, 1], np.cross(R[:, 2], R[:, 0]), atol=1e-9)


def test_hand_base_sits_behind_the_contact_along_approach():
    """The sign the paper got wrong: t = p + (w/2)b − d·a puts the hand base d behind the pads."""
    p = np.array([0.0, 0.0, 1.0])
    T = grasp_from_contact(p, np.array([1.0, 0, 0]), np.array([0, 0, 1.0]), np.asarray(0.06))
    np.testing.assert_allclose(T[:3, 3], [0.03, 0.0, 1.0 - PANDA_DEPTH])
    # the control-point hull (z up to 0.105) reaches just past the pads, never behind the base
    cps = control_points(T)
    assert cps[:, 2].max() > p[2] and cps[0, 2] < p[2]


def test_control_point_sets_are_finger_swaps():
    rot_z_pi = np.diag([-1.0, -1.0, 1.0])
    np.testing.assert_allclose(CONTROL_POINTS @ rot_z_pi.T, SYMMETRIC_CONTROL_POINTS, atol=1e-12)


def test_torch_batched_matches_numpy():
    rng = np.random.default_rng(3)
    p, b, a = rng.normal(size=(3, 2, 5, 3))
    w = rng.uniform(0, 0.08, size=(2, 5))
    T_np = grasp_from_contact(p, b, a, w)
    T_t = grasp_from_contact(*(torch.from_numpy(x) for x in (p, b, a, w)))
    np.testing.assert_allclose(T_t.numpy(), T_np, atol=1e-12)
    assert T_np.shape == (2, 5, 4, 4)


def test_gripper_boxes_clear_an_object_between_the_pads():
    g = PandaGripper()
    T = np.eye(4)
    between = np.array([[0.0, 0.0, PANDA_DEPTH], [0.035, 0.0, PANDA_DEPTH]])
    assert not g.points_in_collision(T, 0.08, between).any()
    assert g.points_in_collision(T, 0.02, np.array([[0.015, 0.0, PANDA_DEPTH]])).all()  # inside a finger
    assert g.points_in_collision(T, 0.08, np.array([[0.0, 0.0, 0.02]])).all()  # palm
