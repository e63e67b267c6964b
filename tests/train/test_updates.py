import pytest
import torch

from tsgrasp.model.inflate import inflate
from tsgrasp.model.net import TSGraspConfig, TSGraspNet
from tsgrasp.model.unet import UNetConfig
from tsgrasp.sparse.kmap import kernel_offsets
from tsgrasp.train.updates import scaled_time_taps, time_taps

UNET = UNetConfig(widths=(4, 4, 4, 4, 4, 4, 4, 4), init_dim=4, out_dim=8, stem_kernel=3, D=3)


def nets():
    from tsgrasp.model.heads import HeadConfig

    net1 = TSGraspNet(TSGraspConfig(frames=1, unet=UNET, heads=HeadConfig(in_dim=8, hidden=8)))
    return net1, inflate(net1, 4)


def test_time_taps_are_the_offsets_reading_another_frame_of_every_4d_submanifold_kernel():
    net1, net4 = nets()
    assert time_taps(net1) == []
    taps = time_taps(net4)
    subm = [m for m in net4.modules() if getattr(m, "stride", None) == 1 and getattr(m, "kernel_size", 1) > 1]
    assert len(taps) == len(subm) > 0
    t = kernel_offsets(3, 4)[:, 3]
    for w, rows in taps:
        assert w.shape[0] == 81 and rows.tolist() == (t != 0).nonzero()[:, 0].tolist() and len(rows) == 54
        assert torch.all(w[rows] == 0)  # inflation leaves them at zero: what the scale is for


@pytest.mark.parametrize("opt", ["sgd", "adam"])
def test_the_time_taps_take_scale_times_the_optimizers_update_and_nothing_else_changes(opt):
    torch.manual_seed(0)
    w = torch.nn.Parameter(torch.randn(81, 2, 3))
    rows = (kernel_offsets(3, 4)[:, 3] != 0).nonzero()[:, 0]
    grad = torch.randn_like(w)

    def stepped(scale):
        p = torch.nn.Parameter(w.detach().clone())
        o = torch.optim.SGD([p], lr=0.1) if opt == "sgd" else torch.optim.Adam([p], lr=0.1)
        p.grad = grad.clone()
        with scaled_time_taps([(p, rows)], scale):
            o.step()
        return p.detach()

    plain, scaled = stepped(1.0), stepped(7.0)
    centre = torch.ones(81, dtype=torch.bool)
    centre[rows] = False
    assert torch.equal(scaled[centre], plain[centre])
    torch.testing.assert_close(scaled[rows] - w[rows], 7.0 * (plain[rows] - w[rows]))


@pytest.mark.parametrize("bad", [0.0, -2.0, float("nan"), float("inf")])
def test_the_time_tap_scale_must_be_a_positive_number(bad):
    from tsgrasp.train.trainer import TrainConfig

    with pytest.raises(ValueError, match="time_tap_lr_scale"):
        TrainConfig(preset="tsgrasp-4-cpu", time_tap_lr_scale=bad)
