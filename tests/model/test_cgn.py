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


def training_batch(empty: list[bool], P: int = 600) -> dict:
    """A (B, 1, P) training batch; an example marked empty has no valid point in its newest frame."""
    g = torch.Generator().manual_seed(2)
    B = len(empty)
    points = torch.rand(B, 1, P, 3, generator=g) * torch.tensor([0.3, 0.3, 0.1]) + torch.tensor([0, 0, 1.5])
    valid = torch.ones(B, 1, P, dtype=torch.bool)
    valid[torch.tensor(empty)] = False
    labels = torch.zeros(B, 1, P, dtype=torch.bool)
    labels[:, :, :50] = True
    grasps = [torch.eye(4)[None].repeat(2, 1, 1) for _ in range(B)]
    return {"points": points, "point_valid": valid, "labels": labels,
            "grasp_index": torch.zeros(B, 1, P, dtype=torch.long), "width": torch.full((B, 1, P), 0.04),
            "grasps": grasps}


def test_training_skips_examples_with_an_empty_newest_frame():
    from tsgrasp.model.cgn import CGNTask
    from tsgrasp.model.losses import LossConfig

    task = CGNTask(tiny_cgn().cfg, LossConfig())
    points, labels = task.gather_inputs(training_batch([False, True, False]))
    assert points.shape == (2, 512, 3) and labels["labels"].shape == (2, 512) and len(labels["grasps"]) == 2
    losses = task(training_batch([False, True]))
    assert torch.isfinite(losses["total"]) and losses["total"] > 0
    nothing = task(training_batch([True, True]))  # a batch with nothing to learn from: zero, not a crash
    assert float(nothing["total"].detach()) == 0.0
    nothing["total"].backward()
    assert all(p.grad is not None and not p.grad.any() for p in task.parameters() if p.requires_grad)
    conf, lab = task.point_scores(training_batch([True]))
    assert conf.shape == lab.shape == (0,)
