import numpy as np
import pytest
import torch

from tsgrasp.model.heads import HeadConfig
from tsgrasp.model.inflate import inflate, inflate_kernel, time_slices, without_time_taps
from tsgrasp.model.net import TSGraspConfig, TSGraspNet, predict_newest
from tsgrasp.model.unet import UNetConfig

from .nets import randomise_batch_norms


def single_frame_net() -> TSGraspNet:
    torch.manual_seed(0)
    unet = UNetConfig(widths=(8, 12, 16, 16, 12, 12, 8, 8), init_dim=8, out_dim=16, stem_kernel=3, D=3)
    net = TSGraspNet(TSGraspConfig(frames=1, unet=unet, heads=HeadConfig(in_dim=16, hidden=16)))
    randomise_batch_norms(net)
    return net.eval()


def cloud(n: int = 3000, seed: int = 0) -> torch.Tensor:
    rng = np.random.default_rng(seed)
    pts = rng.uniform([-0.15, -0.15, 0.9], [0.15, 0.15, 1.1], (n, 3))
    return torch.from_numpy(pts.astype(np.float32))


@pytest.mark.parametrize("restrict", [True, False])
def test_four_identical_frames_give_the_single_frame_outputs(restrict):
    net1 = single_frame_net()
    net4 = inflate(net1, frames=4).eval()
    assert net4.cfg.frames == 4 and net4.cfg.unet.D == 4
    frame = cloud()
    with torch.no_grad():
        p1, poses1, conf1, w1 = predict_newest(net1, [frame])
        p4, poses4, conf4, w4 = predict_newest(net4, [frame] * 4, restrict=restrict)
    torch.testing.assert_close(p4, p1)
    torch.testing.assert_close(conf4, conf1, atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(w4, w1, atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(poses4, poses1, atol=1e-4, rtol=1e-4)
    assert conf1.std() > 1e-3  # a net whose outputs are all equal would pass trivially


def test_different_frames_change_the_inflated_outputs():
    net4 = inflate(single_frame_net(), frames=4).eval()
    frame = cloud()
    moved = [cloud(seed=k) for k in range(1, 4)] + [frame]
    with torch.no_grad():
        same = predict_newest(net4, [frame] * 4)[2]
        other = predict_newest(net4, moved)[2]
    # the down-convolutions mix frames, so what older frames show reaches the newest frame's outputs
    assert (same - other).abs().max() > 1e-4


def test_inflate_kernel_layout_and_time_slices():
    w3 = torch.arange(27 * 2, dtype=torch.float32).reshape(27, 1, 2)
    w4 = inflate_kernel(w3, 3, "centre").reshape(27, 3, 1, 2)
    torch.testing.assert_close(w4[:, 1], w3)
    assert w4[:, 0].abs().sum() == 0 and w4[:, 2].abs().sum() == 0
    m = inflate_kernel(w3[:8], 2, "mean").reshape(8, 2, 1, 2)
    torch.testing.assert_close(m.sum(1), w3[:8])
    assert [time_slices(4, level) for level in range(5)] == [4, 2, 1, 1, 1]
    with pytest.raises(ValueError, match="single-frame"):
        inflate(inflate(single_frame_net()))


def test_training_can_start_from_an_inflated_shipped_model(monkeypatch):
    import dataclasses

    import tsgrasp.model.pretrained as pretrained
    from tsgrasp.model.losses import LossConfig
    from tsgrasp.train.presets import Preset
    from tsgrasp.train.tasks import build_task, initialise_from

    net1 = single_frame_net()
    monkeypatch.setattr(pretrained, "load_pretrained", lambda name, weights_dir=None: net1)
    cfg4 = dataclasses.replace(net1.cfg, frames=4, unet=dataclasses.replace(net1.cfg.unet, D=4))
    task = build_task(cfg4, LossConfig())
    initialise_from(task, "tsgrasp-1", Preset("tiny-4", cfg4))
    frame = cloud()
    with torch.no_grad():
        expected = predict_newest(net1, [frame])[2]
        got = predict_newest(task.net.eval(), [frame] * 4)[2]
    torch.testing.assert_close(got, expected, atol=1e-5, rtol=1e-4)
    wider = dataclasses.replace(cfg4, unet=dataclasses.replace(cfg4.unet, init_dim=12))
    with pytest.raises(ValueError, match="differs from preset"):
        initialise_from(build_task(wider, LossConfig()), "tsgrasp-1", Preset("wider", wider))


def test_a_record_with_another_width_read_out_still_starts_a_run(monkeypatch):
    import dataclasses

    import tsgrasp.model.pretrained as pretrained
    from tsgrasp.model.losses import LossConfig
    from tsgrasp.train.presets import Preset
    from tsgrasp.train.tasks import build_task, initialise_from

    net1 = single_frame_net()
    old = dataclasses.replace(net1.cfg, heads=dataclasses.replace(net1.cfg.heads, width_decode="upper"))
    exported = TSGraspNet(old)  # as exported before the preset's read-out changed
    exported.load_state_dict(net1.state_dict())
    monkeypatch.setattr(pretrained, "load_pretrained", lambda name, weights_dir=None: exported)
    preset = dataclasses.replace(net1.cfg, heads=dataclasses.replace(net1.cfg.heads, width_decode="quantile"))
    task = build_task(preset, LossConfig())
    initialise_from(task, "old-record", Preset("tiny-1", preset))
    assert task.net.heads.cfg.width_decode == "quantile"
    for k, v in net1.state_dict().items():
        torch.testing.assert_close(task.net.state_dict()[k], v)


def test_a_run_started_from_a_shipped_model_records_its_lineage(monkeypatch, tmp_path):

    import tsgrasp.model.pretrained as pretrained
    from tsgrasp.model.losses import LossConfig
    from tsgrasp.train.presets import Preset
    from tsgrasp.train.tasks import build_task, initialise_from

    net1 = single_frame_net()
    monkeypatch.setattr(pretrained, "load_pretrained", lambda name, weights_dir=None: net1)
    earlier = {"name": "base", "preset": "p0", "training": {"wall_s": 60.0}}
    net1.pretrained_record = {"preset": "p1", "training": {"wall_s": 120.0, "steps": 7}, "lineage": [earlier]}
    lineage = initialise_from(build_task(net1.cfg, LossConfig()), "tsgrasp-1", Preset("tiny-1", net1.cfg),
                              weights_dir=tmp_path)
    assert lineage == [earlier, {"name": "tsgrasp-1", "preset": "p1", "training": {"wall_s": 120.0, "steps": 7}}]


@pytest.mark.parametrize("restrict", [True, False])
def test_without_time_taps_computes_the_net_with_its_time_taps_zeroed(restrict):
    from tsgrasp.sparse import kernel_offsets
    from tsgrasp.train.updates import time_taps

    net4 = inflate(single_frame_net(), frames=4).eval()
    torch.manual_seed(1)
    with torch.no_grad():  # time taps a trained net has grown (an inflated one starts them at zero)
        for w, rows in time_taps(net4):
            w[rows] = 0.3 * w.std() * torch.randn_like(w[rows])
    fast = without_time_taps(net4).eval()
    assert not fast.cfg.unet.time_taps and fast.backbone.stem.conv.time_taps is False
    zeroed = TSGraspNet(net4.cfg)
    zeroed.load_state_dict(fast.state_dict())
    zeroed.eval()
    assert all((w[rows] == 0).all() for w, rows in time_taps(zeroed))
    frames = [cloud(seed=k) for k in range(4)]
    with torch.no_grad():
        want = predict_newest(zeroed, frames, restrict=restrict)
        got = predict_newest(fast, frames, restrict=restrict)
        full = predict_newest(net4, frames, restrict=restrict)[2]
    torch.testing.assert_close(got[0], want[0])
    torch.testing.assert_close(got[2], want[2], atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(got[3], want[3], atol=1e-5, rtol=1e-4)
    assert (full - got[2]).abs().max() > 1e-4  # the taps it drops did something
    assert kernel_offsets(3, 4).shape[0] == fast.backbone.stem.conv.weight.shape[0]  # same state dict layout
    with pytest.raises(ValueError, match="4-D"):
        without_time_taps(single_frame_net())
    with pytest.raises(ValueError, match="D=4"):
        UNetConfig(D=3, time_taps=False)


def test_with_time_taps_restores_kernels_that_read_them_at_zero_and_init_from_converts(monkeypatch):
    import dataclasses

    import tsgrasp.model.pretrained as pretrained
    from tsgrasp.model.inflate import with_time_taps
    from tsgrasp.model.losses import LossConfig
    from tsgrasp.train.presets import Preset
    from tsgrasp.train.tasks import build_task, initialise_from

    fast = without_time_taps(inflate(single_frame_net(), frames=4)).eval()
    full = with_time_taps(fast).eval()
    assert full.cfg.unet.time_taps and full.heads.temperature == fast.heads.temperature
    frames = [cloud(seed=k) for k in range(4)]
    with torch.no_grad():
        torch.testing.assert_close(predict_newest(full, frames)[2], predict_newest(fast, frames)[2],
                                   atol=1e-5, rtol=1e-4)
    with pytest.raises(ValueError, match="already has time taps"):
        with_time_taps(full)
    # a shipped record without time taps starts a preset that has them (and the other way round)
    for record, wanted in ((fast, True), (full, False)):
        monkeypatch.setattr(pretrained, "load_pretrained", lambda name, weights_dir=None, net=record: net)
        cfg = dataclasses.replace(record.cfg, unet=dataclasses.replace(record.cfg.unet, time_taps=wanted))
        task = build_task(cfg, LossConfig())
        initialise_from(task, "tsgrasp-4", Preset("tiny-4", cfg))
        assert task.net.cfg.unet.time_taps is wanted
        with torch.no_grad():
            torch.testing.assert_close(predict_newest(task.net.eval(), frames)[2], predict_newest(fast, frames)[2],
                                       atol=1e-5, rtol=1e-4)
