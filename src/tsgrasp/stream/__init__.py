"""Real-time streaming grasp detection: ``GraspDetector`` (and ``BackgroundDetector``, the same on its own thread),
grasp selection, recorded-video I/O."""

from .background import BackgroundDetector
from .clouds import PointClip, read_cloud, write_point_clip
from .detector import DetectorConfig, GraspDetector, Grasps
from .process import ProcessDetector, detector_in_process
from .recording import Recording, read_recording, recording_from_dataset, write_recording
from .rosbag import BagConfig, read_bag
from .selection import SelectionConfig, select_grasps
from .single import level_on_table, read_single

__all__ = [
    "BackgroundDetector",
    "BagConfig",
    "DetectorConfig",
    "GraspDetector",
    "Grasps",
    "PointClip",
    "ProcessDetector",
    "Recording",
    "SelectionConfig",
    "detector_in_process",
    "level_on_table",
    "read_bag",
    "read_cloud",
    "read_recording",
    "read_single",
    "recording_from_dataset",
    "select_grasps",
    "write_point_clip",
    "write_recording",
]
