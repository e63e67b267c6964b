"""The Franka Panda parallel-jaw gripper as ACRONYM and Contact-GraspNet model it.

Gripper frame (the Panda hand base): z is the approach direction (into the object), x is the baseline
(the direction the fingers close along), y = z × x. Finger-pad centres sit at ``(±w/2, 0, depth)``.
Constants come from Contact-GraspNet's ``panda_gripper_coords.yml`` and ``panda.npy`` (see
``shared/reference/contact_graspnet.md`` §1.5–1.6).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import _backend as B
from ._backend import Array

#: Distance from the hand base to the finger-pad centres along the approach axis, metres.
PANDA_DEPTH = 0.1034
#: Maximum opening between the finger pads, metres.
PANDA_MAX_WIDTH = 0.08

#: The 5 ADD-S control points (gripper frame): hand origin, then the two fingers' base and tip corners
#: of the convex hull. Finger-swapping (a 180° turn about z) maps the set onto ``SYMMETRIC_CONTROL_POINTS``.
CONTROL_POINTS = np.array(
    [
        [0.0, 0.0, 0.0],
        [0.052687433, -5.9955313e-05, 0.075273141],
        [-0.052687433, 5.9955313e-05, 0.075273141],
        [0.052687433, -5.9955313e-05, 0.10527314],
        [-0.052687433, 5.9955313e-05, 0.10527314],
    ]
)
SYMMETRIC_CONTROL_POINTS = CONTROL_POINTS[[0, 2, 1, 4, 3]]


@dataclass(frozen=True)
class PandaGripper:
    """Panda hand geometry used for grasp decoding, labels and collision checks."""

    depth: float = PANDA_DEPTH
    """Hand base → finger-pad centre along the approach axis, metres."""
    max_width: float = PANDA_MAX_WIDTH
    """Largest opening between the pads, metres."""
    finger_thickness: float = 0.018
    """Finger extent along the baseline (x), metres."""
    finger_breadth: float = 0.021
    """Finger extent along y, metres."""
    finger_base_z: float = 0.0584
    """Where the fingers leave the palm, metres along z."""
    finger_tip_z: float = 0.112204
    """Finger tips, metres along z."""
    palm_size: tuple[float, float, float] = (0.204, 0.063, 0.0584)
    """Palm box extents (x, y, z); the box spans z from 0 to its height."""

    def __post_init__(self) -> None:
        if not 0 < self.max_width < 0.5:
            raise ValueError(f"max_width must be in (0, 0.5) m, got {self.max_width}")
        if not self.finger_base_z < self.depth < self.finger_tip_z:
            raise ValueError(
                f"depth {self.depth} must lie between finger_base_z {self.finger_base_z} "
                f"and finger_tip_z {self.finger_tip_z}"
            )

    def finger_pads(self, width: float | Array) -> np.ndarray:
        """Finger-pad centres ``(..., 2, 3)`` in the gripper frame for opening ``width (...)``.

        Row 0 is the pad at ``-w/2`` (the contact the grasp was built from), row 1 the one at ``+w/2``.
        """
        w = np.asarray(width, dtype=float)[..., None]
        zeros = np.zeros_like(w)
        left = np.concatenate([-w / 2, zeros, zeros + self.depth], axis=-1)
        right = np.concatenate([w / 2, zeros, zeros + self.depth], axis=-1)
        return np.stack([left, right], axis=-2)

    def collision_boxes(self, width: float) -> tuple[np.ndarray, np.ndarray]:
        """Palm and two finger boxes for opening ``width``: centres ``(3, 3)`` and extents ``(3, 3)``.

        Boxes are axis-aligned in the gripper frame. The fingers sit just outside the opening, so an
        object that fits between the pads never collides with them.
        """
        if not 0 <= width <= self.max_width + 1e-9:
            raise ValueError(f"width must be in [0, {self.max_width}] m, got {width}")
        px, py, pz = self.palm_size
        finger_len = self.finger_tip_z - self.finger_base_z
        finger_x = width / 2 + self.finger_thickness / 2
        finger_z = self.finger_base_z + finger_len / 2
        centres = np.array([[0.0, 0.0, pz / 2], [-finger_x, 0.0, finger_z], [finger_x, 0.0, finger_z]])
        extents = np.array(
            [
                [px, py, pz],
                [self.finger_thickness, self.finger_breadth, finger_len],
                [self.finger_thickness, self.finger_breadth, finger_len],
            ]
        )
        return centres, extents

    def points_in_collision(self, T_frame_grasp: np.ndarray, width: float, points_frame: np.ndarray,
                            margin: float = 0.0) -> np.ndarray:
        """Which of ``points_frame (N, 3)`` fall inside the gripper boxes posed at ``T_frame_grasp (4, 4)``.

        Returns a boolean mask ``(N,)``. ``margin`` (metres) inflates every box.
        """
        R = T_frame_grasp[:3, :3]
        local = (points_frame - T_frame_grasp[:3, 3]) @ R
        centres, extents = self.collision_boxes(width)
        half = extents / 2 + margin
        inside = np.abs(local[:, None, :] - centres[None]) <= half[None]
        return inside.all(axis=-1).any(axis=-1)


def control_points(T_frame_grasp: Array, symmetric: bool = False) -> Array:
    """The 5 control points of grasps ``T_frame_grasp (..., 4, 4)`` in that frame: ``(..., 5, 3)``."""
    from .se3 import transform_points

    pts = SYMMETRIC_CONTROL_POINTS if symmetric else CONTROL_POINTS
    return transform_points(T_frame_grasp, B.asarray_like(pts, B.as_float(T_frame_grasp)))
