import dataclasses

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from tsgrasp.geometry import transform_points
from tsgrasp.model.fusion import encode_frame, forward_window, from_single_frame, own_frames, predict_cached
from tsgrasp.model.net import TSGraspConfig, predict_newest
from tsgrasp.model.unet import UNetConfig
from tsgrasp.stream import DetectorConfig, GraspDetector
from tsgrasp.train.presets import get_preset
from tsgrasp.train.tasks import build_task, window_in_own_frames

from .test_inflate import single_frame_net


def poses(n: int, seed: int = 0, scale: float = 0.05) -> list[np.ndarray]:
    """``T_latest_i`` of a camera moving a little between frames; the newest is I."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n - 1):
        T = np.eye(4)
        T[:3, :3] = Rotation.from_rotvec(rng.normal(0, scale, 3)).as_matrix()
        T[:3, 3] = rng.normal(0, scale / 2, 3)
        out.append(T)
    return [*out, np.eye(4)]


def scene_window(n_frames: int = 4, seed: int = 0) -> list[torch.Tensor]:
    """Clouds of one box-shaped scene in the newest camera frame, each frame a different sample of it."""
    rng = np.random.default_rng(seed)
    pts = rng.uniform([-0.15, -0.15, 0.9], [0.15, 0.15, 1.0], (4000, 3)).astype(np.float32)
    return [torch.from_numpy(pts[rng.permutation(4000)[:3000]]) for _ in range(n_frames)]


def randomised(net):
    with torch.no_grad():
        for p in net.fusion.parameters():
            p.normal_(0.0, 0.3)
    return net.eval()


def test_a_fusion_net_from_a_single_frame_net_starts_at_its_outputs():
    net1 = single_frame_net()
    net4 = from_single_frame(net1, 4).eval()
    assert net4.cfg.coarse and net4.cfg.frames == 4 and net4.cfg.unet.D == 3
    window = scene_window()
    with torch.no_grad():
        _, poses1, conf1, w1 = predict_newest(net1, window[-1:])
        _, poses4, conf4, w4 = predict_newest(net4, window, poses=poses(4))
    torch.testing.assert_close(conf4, conf1, atol=0, rtol=0)
    torch.testing.assert_close(w4, w1, atol=0, rtol=0)
    torch.testing.assert_close(poses4, poses1, atol=0, rtol=0)
    assert conf1.std() > 1e-3  # outputs that are all equal would pass trivially


def test_older_frames_reach_the_newest_outputs_through_the_fusion():
    net = randomised(from_single_frame(single_frame_net(), 4))
    window = scene_window()
    with torch.no_grad():
        alone = predict_newest(net, window[-1:], poses=[np.eye(4)])[2]
        fused = predict_newest(net, window, poses=poses(4))[2]
        far = [w + 5.0 for w in window[:-1]] + window[-1:]  # older frames that share no cell with the newest
        apart = predict_newest(net, far, poses=poses(4))[2]
    assert (alone - fused).abs().max() > 1e-3
    torch.testing.assert_close(apart, alone, atol=1e-6, rtol=0)


def test_the_batched_training_forward_matches_per_window_prediction():
    net = randomised(from_single_frame(single_frame_net(), 4))
    windows = [scene_window(seed=s) for s in (0, 1)]
    Ts = [poses(4, seed=s) for s in (0, 1)]
    own = torch.stack([torch.stack(own_frames(w, T)) for w, T in zip(windows, Ts, strict=True)])
    with torch.no_grad():
        out = forward_window(net, own, torch.tensor(np.stack(Ts)))
        for b in range(2):
            codes, levels = [], None
            for f in own[b]:
                levels, code = encode_frame(net, f)
                codes.append(code)
            ref = predict_cached(net, levels, codes, torch.tensor(np.stack(Ts[b])))
            torch.testing.assert_close(out["logit"][b, 0], ref["logit"], atol=1e-5, rtol=1e-5)
            torch.testing.assert_close(out["width"][b, 0], ref["width"], atol=1e-6, rtol=1e-6)


def test_window_in_own_frames_inverts_the_newest_frame_transform():
    T_world = torch.tensor(np.stack([np.linalg.inv(T) for T in poses(3, seed=2)]))[None]  # T_world_i, newest I
    own = torch.rand(1, 3, 50, 3, dtype=torch.float64)
    newest = torch.stack([own[0, i] @ T_world[0, i, :3, :3].T + T_world[0, i, :3, 3] for i in range(3)])
    back, T_latest = window_in_own_frames(newest[None].float(), T_world.float())
    torch.testing.assert_close(back.double(), own, atol=1e-5, rtol=0)
    torch.testing.assert_close(T_latest[0, -1], torch.eye(4, dtype=torch.float64), atol=1e-6, rtol=0)


def test_streaming_reuses_each_frames_encoding_exactly():
    """Pushes must give what a fresh encoding of every window frame (in its own camera frame) gives."""
    net = randomised(from_single_frame(single_frame_net(), 4))
    det = GraspDetector(net, DetectorConfig(max_points_per_frame=2500, threads=1), keep_dense=True)
    base = scene_window(1)[0].numpy()
    T_world = [np.linalg.inv(T) for T in poses(6, seed=3, scale=0.03)]
    for k, T in enumerate(T_world):
        # the same world points seen from camera k
        res = det.push_points(transform_points(np.linalg.inv(T), base.astype(np.float64)), T, float(k))
        codes, levels = [], None
        with torch.no_grad():
            for f in det.window:
                levels, code = encode_frame(net, f.points_cam)
                codes.append(code)
            Tl = torch.tensor(np.stack([np.linalg.inv(det.window[-1].T_world_cam) @ f.T_world_cam
                                        for f in det.window]))
            ref = torch.sigmoid(predict_cached(net, levels, codes, Tl)["logit"])
        np.testing.assert_allclose(res.all_confidences, ref.numpy(), atol=1e-6, rtol=0)  # float rounding only
        assert res.frames_fused == min(k + 1, 4)


def test_config_checks_and_the_pose_free_forward_refuses():
    with pytest.raises(ValueError, match="unet.D = 3"):
        TSGraspConfig(frames=4, fusion="coarse", unet=UNetConfig(D=4))
    with pytest.raises(ValueError, match="fusion_level"):
        TSGraspConfig(frames=4, fusion="coarse", unet=UNetConfig(D=3), fusion_level=4)
    with pytest.raises(ValueError, match="fusion must be"):
        TSGraspConfig(fusion="late")
    net = from_single_frame(single_frame_net(), 4)
    with pytest.raises(ValueError, match="pose"):
        net(torch.zeros(1, 4, 10, 3))
    with pytest.raises(ValueError, match="T_latest_i"):
        predict_newest(net.eval(), scene_window())


def test_the_coarse_preset_trains_its_fusion():
    p = get_preset("tsgrasp-4-coarse-cpu")
    assert p.model.coarse and p.data.frames == 4
    small = dataclasses.replace(p.model, unet=single_frame_net().cfg.unet,
                                heads=single_frame_net().cfg.heads)
    torch.manual_seed(0)
    task = build_task(small, p.loss).train()
    window = scene_window()
    T_world = torch.tensor(np.stack([np.linalg.inv(T) for T in poses(4)]), dtype=torch.float32)
    points = torch.stack(window)  # the newest camera frame, as the data set gives them
    labels = (points[..., 0] > 0.1)
    batch = {"points": points[None], "point_valid": torch.ones_like(labels)[None], "labels": labels[None].float(),
             "grasp_index": torch.zeros_like(labels, dtype=torch.long)[None],
             "width": torch.full(labels.shape, 0.04)[None], "grasps": [torch.eye(4)[None]],
             "T_world_cams": T_world[None]}
    loss = task(batch)["total"]
    loss.backward()
    assert torch.isfinite(loss)
    assert task.net.fusion.mix[2].weight.grad.abs().sum() > 0  # the zero-initialised layer gets a gradient
    conf, lab = task.point_scores(batch)
    assert conf.shape == lab.shape == (3000,)  # the newest frame only


def test_coarse_prediction_with_min_conf_keeps_every_grasp_above_it():
    net = randomised(from_single_frame(single_frame_net(), 4))
    window = scene_window()
    with torch.no_grad():
        _, poses_all, conf, width = predict_newest(net, window, poses=poses(4))
        threshold = float(conf.median())
        _, poses_some, conf2, width2 = predict_newest(net, window, poses=poses(4), min_conf=threshold)
    kept = conf >= threshold
    torch.testing.assert_close(conf2, conf)
    torch.testing.assert_close(poses_some[kept], poses_all[kept])
    torch.testing.assert_close(width2[kept], width[kept])
    assert torch.isnan(width2[~kept]).all() and bool(kept.any())
