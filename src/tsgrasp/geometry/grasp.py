"""Grasp poses from contact points and back (paper Eqs. 1–3).

A grasp is a gripper pose ``T_frame_grasp (4, 4)`` plus an opening width. Its rotation columns are
``[b, a × b, a]``: x is the baseline ``b`` (from the contact across the gap to the other finger), z the
approach ``a``. The translation is the hand base:

    t = p + (w/2)·b − d·a,   d = 0.1034 m (Panda finger-pad depth)

The paper prints ``+ d·a`` in Eq. 2, but the pads sit ``d`` *ahead* of the hand base along the approach,
so reaching the contact ``p`` from the base means going back by ``d``: its own code and Contact-GraspNet
use ``− d·a``, and so do we. With this sign one pad lands on ``p`` and the other on ``p + w·b``.
"""

from __future__ import annotations

from . import _backend as B
from ._backend import Array
from .gripper import PANDA_DEPTH
from .se3 import check_shape


def orthonormalize(baseline: Array, approach: Array) -> tuple[Array, Array]:
    """Gram–Schmidt: unit ``b`` and unit ``a ⟂ b`` from raw directions ``(..., 3)``.

    ``b`` is primary (the network's baseline head is the better-conditioned one); ``a`` loses its
    component along ``b``.
    """
    b = B.normalize(baseline)
    return b, B.normalize(approach - B.dot(approach, b) * b)


def grasp_rotation(baseline: Array, approach: Array) -> Array:
    """Rotation ``(..., 3, 3)`` with columns ``[b, a × b, a]`` after Gram–Schmidt of the inputs."""
    b, a = orthonormalize(baseline, approach)
    return B.stack([b, B.cross(a, b), a], axis=-1)


def grasp_from_contact(contact: Array, baseline: Array, approach: Array, width: Array,
                       depth: float = PANDA_DEPTH) -> Array:
    """Grasp poses ``T_frame_grasp (..., 4, 4)`` from a contact ``p (..., 3)``, raw directions
    ``b, a (..., 3)`` and opening ``w (...)``, all in the same frame (paper Eqs. 1–3, with ``− d·a``).
    """
    for x, name in ((contact, "contact"), (baseline, "baseline"), (approach, "approach")):
        check_shape(x, (3,), name)
    R = grasp_rotation(baseline, approach)
    b, a = R[..., :, 0], R[..., :, 2]
    w = width[..., None]
    t = contact + w / 2 * b - depth * a
    T = B.eye4(tuple(R.shape[:-2]), R)
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    return T


def contacts_from_grasp(T_frame_grasp: Array, width: Array, depth: float = PANDA_DEPTH) -> Array:
    """The two finger-pad contacts ``(..., 2, 3)`` of grasps ``(..., 4, 4)`` with openings ``(...)``.

    Row 0 is the contact a grasp was built from (``p``), row 1 the opposite one (``p + w·b``).
    """
    check_shape(T_frame_grasp, (4, 4), "T_frame_grasp")
    b = T_frame_grasp[..., :3, 0]
    a = T_frame_grasp[..., :3, 2]
    centre = T_frame_grasp[..., :3, 3] + depth * a
    half = width[..., None] / 2 * b
    return B.stack([centre - half, centre + half], axis=-2)
