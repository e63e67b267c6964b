"""Geometry of grasps, cameras and trajectories (numpy and torch, batched).

Frames are named ``T_a_b`` (maps frame-b points into frame a). Units are metres and radians unless a
name says otherwise (``fov_y_deg``).
"""

from .camera import PinholeCamera, angular_spacing, depth_from_uint16, depth_to_uint16
from .grasp import contacts_from_grasp, grasp_from_contact, grasp_rotation, orthonormalize
from .gripper import (
    CONTROL_POINTS,
    PANDA_DEPTH,
    PANDA_MAX_WIDTH,
    SYMMETRIC_CONTROL_POINTS,
    PandaGripper,
    control_points,
)
from .se3 import (
    check_rigid,
    check_shape,
    compose,
    invert,
    latest_frame_transforms,
    make_transform,
    points_to_latest_frame,
    rotate_vectors,
    transform_points,
)
from .trajectory import ApproachConfig, OrbitConfig, look_at, orbit_pose, sample_approach, sample_orbit

__all__ = [
    "CONTROL_POINTS",
    "PANDA_DEPTH",
    "PANDA_MAX_WIDTH",
    "SYMMETRIC_CONTROL_POINTS",
    "ApproachConfig",
    "OrbitConfig",
    "PandaGripper",
    "PinholeCamera",
    "angular_spacing",
    "check_rigid",
    "check_shape",
    "compose",
    "contacts_from_grasp",
    "control_points",
    "depth_from_uint16",
    "depth_to_uint16",
    "grasp_from_contact",
    "grasp_rotation",
    "invert",
    "latest_frame_transforms",
    "look_at",
    "make_transform",
    "orbit_pose",
    "orthonormalize",
    "points_to_latest_frame",
    "rotate_vectors",
    "sample_approach",
    "sample_orbit",
    "transform_points",
]
