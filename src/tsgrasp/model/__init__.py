"""Networks: the TSGrasp 4-D sparse U-Net with grasp heads, its losses, and the Contact-GraspNet baseline."""

from .heads import GraspHeads, HeadConfig
from .losses import LossConfig, adds_distance, grasp_losses
from .net import TSGraspConfig, TSGraspNet, decode_grasps
from .unet import SparseUNet, UNetConfig

__all__ = [
    "GraspHeads",
    "HeadConfig",
    "LossConfig",
    "SparseUNet",
    "TSGraspConfig",
    "TSGraspNet",
    "UNetConfig",
    "adds_distance",
    "decode_grasps",
    "grasp_losses",
]
