import pytest
import torch

from tsgrasp import sparse as sp
from tsgrasp.model.unet import SparseUNet, UNetConfig


def tiny_unet() -> SparseUNet:
    torch.manual_seed(0)
    net = SparseUNet(UNetConfig(widths=(4, 6, 8, 8, 8, 6, 5, 4), init_dim=3, out_dim=6, stem_kernel=3))
    for m in net.modules():  # non-trivial running statistics, so eval-mode batch norm is not the identity
        if isinstance(m, torch.nn.BatchNorm1d):
            m.running_mean.uniform_(-0.5, 0.5)
            m.running_var.uniform_(0.5, 2.0)
    return net.eval()


def four_frame_window(points_per_frame: int = 1500) -> sp.SparseTensor:
    g = torch.Generator().manual_seed(1)
    frames = []
    for t in range(4):  # a wavy surface seen from slightly different positions
        xy = torch.rand(points_per_frame, 2, generator=g) * 0.3
        z = 0.03 * torch.sin(20 * xy[:, :1]) + 0.002 * t
        frames.append(torch.cat([xy + 0.004 * t, z], 1))
    frame = torch.arange(4).repeat_interleave(points_per_frame)
    return sp.voxelize(torch.cat(frames), frame=frame, voxel_size=0.01)


def test_forward_rows_equals_the_full_forward_at_the_newest_frame():
    net, x = tiny_unet(), four_frame_window()
    rows = (x.coords[:, -1] == 3).nonzero()[:, 0]
    with torch.no_grad():
        plan = net.plan_rows(net.encode(x), rows)
        assert plan[-1] is not None and len(plan[-1].in_rows) < len(x)  # the finest stage really is restricted
        torch.testing.assert_close(net.forward_rows(x, rows), net(x).feats[rows], atol=1e-5, rtol=1e-5)


def test_forward_rows_of_every_site_is_the_full_forward():
    net, x = tiny_unet(), four_frame_window(400)
    with torch.no_grad():
        torch.testing.assert_close(net.forward_rows(x, torch.arange(len(x))), net(x).feats, atol=1e-5, rtol=1e-5)


def test_forward_rows_refuses_training_mode():
    net, x = tiny_unet().train(), four_frame_window(200)
    with pytest.raises(RuntimeError, match="eval mode"):
        net.forward_rows(x, torch.arange(3))
