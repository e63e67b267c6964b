import torch

from tsgrasp.model.cgn import CGNConfig, ContactGraspNet, resample, select_grasps_cgn
from tsgrasp.model.heads import HeadConfig
from tsgrasp.model.pointnet2 import PointNet2MSGConfig


def tiny_cgn() -> ContactGraspNet:
    torch.manual_seed(0)
    bb = PointNet2MSGConfig(num_points=512, n_centres=(128, 32), radii=((0.02, 0.04), (0.04, 0.08)),
                            n_samples=((8, 16), (8, 16)), sa_mlps=(((8, 16), (8, 16)), ((16, 16), (16, 16))),
                            global_mlp=(32,), fp_mlps=((32,), (16,)))
    return ContactGraspNet(CGNConfig(backbone=bb, heads=HeadConfig(in_dim=16, hidden=16))).eval()


def test_predict_returns_rigid_camera_frame_grasps_at_input_points():
    pts = torch.rand(3000, 3) * torch.tensor([0.4, 0.4, 0.1]) + torch.tensor([0, 0, 1.5])
    pts[:100, 2] = 5.0  # beyond the z range: never used
    out = tiny_cgn().predict(pts, torch.Generator().manual_seed(0))
    assert out["poses"].shape == (128, 4, 4) and out["conf"].shape == (128,)
    assert (out["points"][:, 2] < 3.0).all()
    d = torch.cdist(out["points"], pts, compute_mode="donot_use_mm_for_euclid_dist").min(1).values
    assert d.max() < 1e-5  # predictions sit on observed points (camera frame, mean added back)
    R = out["poses"][:, :3, :3]
    torch.testing.assert_close(R.transpose(1, 2) @ R, torch.eye(3).expand(128, 3, 3), atol=1e-5, rtol=0)


def test_cgn_selection_rule():
    g = torch.Generator().manual_seed(1)
    points = torch.rand(1000, 3, generator=g)
    conf = torch.rand(1000, generator=g)
    idx = select_grasps_cgn(points, conf)
    assert len(idx) == 200 and len(set(idx.tolist())) == 200
    assert (conf[idx[:150]] > 0.23).all() and (conf[idx] > 0.19).all()
    few = select_grasps_cgn(points, torch.full((1000,), 0.1))
    assert len(few) == 0


def test_resample_pads_small_clouds():
    idx = resample(torch.zeros(10, 3), 25, torch.Generator().manual_seed(0))
    assert len(idx) == 25 and set(range(10)) <= set(idx.tolist())
