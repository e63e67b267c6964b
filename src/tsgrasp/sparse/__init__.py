"""4-D (and 3-D) sparse convolution in pure PyTorch: coordinate hashing, kernel maps, gather-matmul-scatter.

Coordinates are int64 rows ``[batch, x, y, z, t]`` in units of the tensor's own level (a stride-2 level holds
``floor(c / 2)``); see :mod:`tsgrasp.sparse.tensor` and :mod:`tsgrasp.sparse.kmap` for the conventions
(kernel-offset order, the anchor of even kernels, strided output sites).
"""

from .conv import apply_kernel_map, conv, conv_transpose, sparse_conv
from .kmap import KernelMap, build_strided_map, build_submanifold_map, downsample, kernel_offsets, time_tap_mask
from .nn import BatchNorm, Conv, ConvTranspose, Dropout, ReLU, cat, global_pool
from .tensor import SparseTensor, check_unique
from .voxelize import slice, voxelize

__all__ = [
    "BatchNorm",
    "Conv",
    "ConvTranspose",
    "Dropout",
    "KernelMap",
    "ReLU",
    "SparseTensor",
    "apply_kernel_map",
    "build_strided_map",
    "build_submanifold_map",
    "cat",
    "check_unique",
    "conv",
    "conv_transpose",
    "downsample",
    "global_pool",
    "kernel_offsets",
    "time_tap_mask",
    "slice",
    "sparse_conv",
    "voxelize",
]
