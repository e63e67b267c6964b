import dataclasses

import pytest
import torch

from tsgrasp.model.point_ops import (
    farthest_point_sample,
    gather_points,
)
from tsgrasp.model.pointnet2 import (
    FeaturePropagation,
    PointNet2MSG,
    PointNet2MSGConfig,
    SetAbstractionAll,
    SetAbstractionMSG,
)


def test_feature_propagation_shapes_and_single_source_broadcast():
    fp = FeaturePropagation(coarse_channels=6, skip_channels=4, mlp=(8, 5))
    fine, coarse = torch.rand(2, 40, 3), torch.rand(2, 1, 3)
    out = fp(fine, coarse, torch.rand(2, 4, 40), torch.rand(2, 6, 1))
    assert out.shape == (2, 5, 40)
    with pytest.raises(ValueError, match="coarse"):
        fp(fine, coarse, torch.rand(2, 4, 40), torch.rand(2, 7, 1))


# ------------------------------------------------------------------------------------------ modules, config


def test_set_abstraction_shapes():
    sa = SetAbstractionMSG(16, (0.2, 0.4), (8, 16), ((8, 16), (8, 12)), in_channels=2)
    xyz = torch.rand(2, 100, 3)
    centres, feats = sa(xyz, torch.rand(2, 2, 100))
    assert centres.shape == (2, 16, 3) and feats.shape == (2, 28, 16)
    with pytest.raises(ValueError, match="features"):
        sa(xyz)
    glob = SetAbstractionAll((8, 32), in_channels=28)
    origin, g = glob(centres, feats)
    assert origin.shape == (2, 1, 3) and bool((origin == 0).all()) and g.shape == (2, 32, 1)


def test_cgn_config_wiring_follows_the_tf_original():
    cfg = PointNet2MSGConfig.contact_graspnet()
    assert cfg == PointNet2MSGConfig()
    assert (cfg.num_points, cfg.n_centres, cfg.out_channels) == (20_000, (2048, 512, 128), 128)
    m = PointNet2MSG(cfg)
    assert [sa.out_channels for sa in m.sa] == [320, 640, 640] and m.sa_all.out_channels == 1024
    # FP order: [256, 256] for l4->l3, [256, 128] for l3->l2, [128, 128, 128] for l2->l1 (not the port's reverse).
    fp_in = [fp.mlp[0].in_channels for fp in m.fp]
    assert fp_in == [1024 + 640, 256 + 640, 128 + 320]
    assert [fp.out_channels for fp in m.fp] == [256, 128, 128]
    assert m.sa[0].mlps[0][0].in_channels == 3  # xyz only at SA1
    assert m.out_channels == 128


def test_config_validates_and_is_frozen():
    cfg = PointNet2MSGConfig.cpu()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.num_points = 10  # type: ignore[misc]
    with pytest.raises(ValueError, match="n_centres"):
        PointNet2MSGConfig(n_centres=(128, 512, 2048))
    with pytest.raises(ValueError, match="fp_mlps"):
        PointNet2MSGConfig(fp_mlps=((256, 256),))
    with pytest.raises(ValueError, match="level 1"):
        PointNet2MSGConfig(n_samples=((32, 64, 128), (64, 64), (64, 64, 128)))
    with pytest.raises(ValueError, match="num_points"):
        PointNet2MSGConfig(num_points=1000)
    listy = PointNet2MSGConfig(global_mlp=[256, 512, 1024])  # type: ignore[arg-type]
    assert listy.global_mlp == (256, 512, 1024) and hash(listy)


def test_cpu_backbone_forward_backward_shapes_and_gradients():
    torch.manual_seed(0)
    cfg = PointNet2MSGConfig.cpu()
    m = PointNet2MSG(cfg)
    xyz = torch.rand(2, 2048, 3) * 0.3
    out_xyz, feats = m(xyz)
    assert out_xyz.shape == (2, cfg.n_centres[0], 3)
    assert feats.shape == (2, cfg.out_channels, cfg.n_centres[0])
    assert bool(torch.isfinite(feats).all())
    # the output points are the first-level FPS points of the input
    torch.testing.assert_close(out_xyz, gather_points(xyz, farthest_point_sample(xyz, cfg.n_centres[0])))
    feats.square().mean().backward()
    first = m.sa[0].mlps[0][0].weight.grad
    assert first is not None and float(first.abs().sum()) > 0
    assert all(p.grad is not None for p in m.parameters())
    with pytest.raises(ValueError, match=r"\(B, N, 3\)"):
        m(xyz[0])


def test_cgn_backbone_eval_forward_at_full_size():
    m = PointNet2MSG().eval()
    with torch.no_grad():
        out_xyz, feats = m(torch.rand(1, 20_000, 3))
    assert out_xyz.shape == (1, 2048, 3) and feats.shape == (1, 128, 2048)
