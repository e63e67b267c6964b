import numpy as np
import pytest
import torch

from tsgrasp.model.heads import GraspHeads, Head, HeadConfig, MaskDropout, heads_where_confident
from tsgrasp.model.inflate import inflate
from tsgrasp.model.net import TSGraspConfig, TSGraspNet, predict_newest, stamp_window
from tsgrasp.model.unet import UNetConfig

from .nets import randomise_batch_norms


def plain(head: Head, x: torch.Tensor) -> torch.Tensor:
    return torch.nn.Sequential.forward(head, x)


@pytest.mark.parametrize("dtype,tol", [(torch.float64, 1e-12), (torch.float32, 1e-5)])
def test_eval_head_equals_the_unfolded_layers(dtype, tol):
    torch.manual_seed(0)
    head = Head(24, 16, 10, 0.5).to(dtype)
    randomise_batch_norms(head)
    x = torch.randn(500, 24, dtype=dtype)
    head.eval()
    torch.testing.assert_close(head(x), plain(head, x), atol=tol, rtol=tol)
    assert plain(head, x).std() > 0.1


def test_training_head_is_the_plain_sequence_and_learns_through_the_fold():
    torch.manual_seed(1)
    head = Head(8, 8, 3, 0.0)
    x = torch.randn(64, 8)
    head.train()
    torch.testing.assert_close(head(x), plain(head, x), atol=0, rtol=0)
    head.eval()  # gradients of the folded eval path reach every parameter, as the plain path's do
    head(x).sum().backward()
    for name, p in head.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name


@pytest.mark.parametrize("p", [0.3, 0.5])
@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
def test_mask_dropout_drops_a_share_p_scales_the_rest_and_passes_the_same_mask_back(p, dtype):
    torch.manual_seed(0)
    x = (torch.rand(400, 500) + 0.5).to(dtype).requires_grad_()  # no zeros: a zero output means a drop
    drop = MaskDropout(p).train()
    y = drop(x)
    kept = y != 0
    assert abs(1 - kept.float().mean().item() - p) < 0.005  # 200 000 draws: ~5 standard errors
    torch.testing.assert_close(y[kept], (x.float() * (1 / (1 - p))).to(dtype)[kept], rtol=0, atol=0)
    g = torch.randn(400, 500).to(dtype)
    y.backward(g)
    torch.testing.assert_close(x.grad, torch.where(kept, g.float() * (1 / (1 - p)), 0).to(dtype), rtol=0, atol=0)
    drop.eval()
    assert drop(x) is x  # eval: the identity, as nn.Dropout's


def test_mask_dropout_follows_the_global_seed_and_is_plain_dropout_at_the_edges():
    x = torch.rand(50, 40) + 0.5
    drop = MaskDropout(0.4).train()
    torch.manual_seed(3)
    a = drop(x)
    torch.manual_seed(3)
    torch.testing.assert_close(drop(x), a, rtol=0, atol=0)
    torch.testing.assert_close(MaskDropout(0.0).train()(x), x, rtol=0, atol=0)


def test_grasp_heads_state_dict_keys_are_unchanged():
    keys = set(GraspHeads(HeadConfig(in_dim=16, hidden=16)).state_dict())
    assert {"conf.0.weight", "conf.2.running_var", "conf.4.bias", "width.4.weight"} <= keys


def small_net(D: int) -> TSGraspNet:
    torch.manual_seed(0)
    unet = UNetConfig(widths=(8, 12, 16, 16, 12, 12, 8, 8), init_dim=8, out_dim=16, stem_kernel=3, D=3)
    net = TSGraspNet(TSGraspConfig(frames=1, unet=unet, heads=HeadConfig(in_dim=16, hidden=16)))
    if D == 4:
        net = inflate(net, frames=4)
    randomise_batch_norms(net)
    return net.eval()


def cloud(n: int, seed: int) -> torch.Tensor:
    rng = np.random.default_rng(seed)
    # dense enough that many voxels (5 mm) hold several points, so per-voxel heads must fan out correctly
    pts = rng.uniform([-0.05, -0.05, 0.95], [0.05, 0.05, 1.0], (n, 3))
    return torch.from_numpy(pts.astype(np.float32))


@pytest.mark.parametrize("D", [3, 4])
def test_predict_newest_runs_heads_per_voxel_with_per_point_results(D):
    net = small_net(D)
    frames = [cloud(4000, seed) for seed in range(net.cfg.frames)]
    with torch.no_grad():
        pts, poses, conf, width = predict_newest(net, frames)
        points, t = stamp_window(frames, net.cfg.frames)
        full = net.forward_points(points, torch.zeros_like(t), t)
    newest = t == net.cfg.frames - 1
    x = net.voxelize(points, torch.zeros_like(t), t)
    assert x.cache.point_index[newest].unique().numel() < int(newest.sum())  # points do share voxels
    torch.testing.assert_close(pts, points[newest])
    torch.testing.assert_close(conf, torch.sigmoid(full["logit"][newest]), atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(width, full["width"][newest])
    assert conf.std() > 1e-3


@pytest.mark.parametrize("width_mode", ["binned", "regression"])
def test_geometry_heads_run_only_where_confident_and_equal_the_full_heads_there(width_mode):
    torch.manual_seed(0)
    heads = GraspHeads(HeadConfig(in_dim=8, hidden=8, width_mode=width_mode))
    randomise_batch_norms(heads)
    heads.eval()
    feats = torch.randn(500, 8)
    with torch.no_grad():
        full = heads(feats)
        part = heads_where_confident(heads, feats, 0.5)
        everything = heads_where_confident(heads, feats, None)
    kept = torch.sigmoid(full["logit"]) >= 0.5
    assert 0 < int(kept.sum()) < len(feats)  # the test separates the two kinds of rows
    assert part.keys() == full.keys() == everything.keys()
    torch.testing.assert_close(part["logit"], full["logit"])
    for k in full:
        torch.testing.assert_close(everything[k], full[k])
        if k != "logit":
            torch.testing.assert_close(part[k][kept], full[k][kept])
            assert torch.isnan(part[k][~kept]).all(), k


def test_predict_newest_with_min_conf_keeps_every_grasp_above_it():
    net = small_net(4)
    frames = [cloud(1500, seed) for seed in range(net.cfg.frames)]
    with torch.no_grad():
        pts, poses, conf, width = predict_newest(net, frames)
        threshold = float(conf.median())
        pts2, poses2, conf2, width2 = predict_newest(net, frames, min_conf=threshold)
    kept = conf >= threshold
    torch.testing.assert_close(conf2, conf)
    torch.testing.assert_close(poses2[kept], poses[kept])
    torch.testing.assert_close(width2[kept], width[kept])
    assert torch.isnan(poses2[~kept]).all() and torch.isnan(width2[~kept]).all()
