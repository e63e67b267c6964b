"""Helpers shared by the model tests."""

import torch


def randomise_batch_norms(net: torch.nn.Module) -> None:
    """Non-trivial statistics and affine parameters, so a test sees them copied, folded or used."""
    for m in net.modules():
        if isinstance(m, torch.nn.BatchNorm1d):
            m.running_mean.uniform_(-0.5, 0.5)
            m.running_var.uniform_(0.3, 3.0)
            m.weight.data.uniform_(0.5, 1.5)
            m.bias.data.uniform_(-0.3, 0.3)
