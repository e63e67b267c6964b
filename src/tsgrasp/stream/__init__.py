"""Real-time streaming grasp detection: ``GraspDetector``, grasp selection, recorded-video I/O."""

from .clouds import PointClip, read_cloud, write_point_clip
from .detector import DetectorConfig, GraspDetector, Grasps
from .recording import Recording, read_recording, recording_from_dataset, write_recording
from .selection import SelectionConfig, select_grasps

__all__ = [
    "DetectorConfig",
    "GraspDetector",
    "Grasps",
    "PointClip",
    "Recording",
    "SelectionConfig",
    "read_cloud",
    "read_recording",
    "recording_from_dataset",
    "select_grasps",
    "write_point_clip",
    "write_recording",
]
