"""Synthetic grasp data: objects, grasp labels, scenes, rendering, sensor models, labels, shards, dataset."""

from .dataset import DatasetConfig, GraspDataset, collate
from .generate import GenerateConfig, generate
from .grasps import ObjectGrasps, read_acronym, sample_object_grasps, write_acronym
from .labels import label_points
from .sensors import StructuredLightSensor, UnderwaterStereoSensor, WristFingersSensor

__all__ = [
    "DatasetConfig",
    "GenerateConfig",
    "GraspDataset",
    "ObjectGrasps",
    "StructuredLightSensor",
    "UnderwaterStereoSensor",
    "WristFingersSensor",
    "collate",
    "generate",
    "label_points",
    "read_acronym",
    "sample_object_grasps",
    "write_acronym",
]
