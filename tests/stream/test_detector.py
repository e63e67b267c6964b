import logging

import numpy as np
import pytest
import torch

from tsgrasp.geometry import PinholeCamera, check_rigid, invert, look_at, transform_points
from tsgrasp.model.heads import HeadConfig
from tsgrasp.model.net import TSGraspConfig, TSGraspNet
from tsgrasp.model.unet import UNetConfig
from tsgrasp.stream import DetectorConfig, GraspDetector, SelectionConfig

CAM = PinholeCamera.from_fov(64, 48, 45.0)
ALL = SelectionConfig(threshold=0.0, top_k=None, max_grasps=10_000)


def tiny_model(frames: int) -> TSGraspNet:
    torch.manual_seed(0)
    unet = UNetConfig(widths=(8,) * 8, init_dim=8, out_dim=16, stem_kernel=3, D=4 if frames > 1 else 3)
    return TSGraspNet(TSGraspConfig(frames=frames, unet=unet, heads=HeadConfig(in_dim=16, hidden=16))).eval()


def scene_depth(T_world_cam: np.ndarray) -> np.ndarray:
    """Analytic depth of the plane z = 0 with a box-shaped bump, seen from ``T_world_cam``."""
    rays = CAM.pixel_rays().reshape(-1, 3)
    R, t = T_world_cam[:3, :3], T_world_cam[:3, 3]
    d_world = rays @ R.T
    s = -t[2] / d_world[:, 2]
    hit = t + s[:, None] * d_world
    bump = (np.abs(hit[:, 0]) < 0.05) & (np.abs(hit[:, 1]) < 0.05)
    s = np.where(bump, (0.04 - t[2]) / d_world[:, 2], s)
    return np.where(s > 0, s, 0).reshape(CAM.height, CAM.width).astype(np.float32)


def clip(n: int = 5):
    poses = [look_at([0.6 * np.cos(a), 0.6 * np.sin(a), 0.5], [0, 0, 0]) for a in np.linspace(0, 0.3, n)]
    return [scene_depth(T) for T in poses], poses


def run(detector: GraspDetector, depths, poses):
    return [detector.push(d, CAM.K, T, float(i)) for i, (d, T) in enumerate(zip(depths, poses, strict=True))]


def test_stream_equals_offline_windows():
    model = tiny_model(4)
    depths, poses = clip()
    det = GraspDetector(model, DetectorConfig(selection=ALL), keep_dense=True)
    results = run(det, depths, poses)
    # offline: the last full window, fused by hand, through the plain batched forward
    pts = [CAM.depth_to_points(d, 0.05, 6.0) for d in depths[-4:]]
    T_latest = invert(poses[-1])
    fused = [transform_points(T_latest @ T, p.astype(np.float64)) for p, T in zip(pts, poses[-4:], strict=True)]
    points = torch.from_numpy(np.concatenate(fused)).float()
    frame = torch.cat([torch.full((len(p),), t) for t, p in enumerate(pts)])
    with torch.no_grad():
        out = model.forward_points(points, torch.zeros_like(frame), frame)
    offline = torch.sigmoid(out["logit"][frame == 3]).numpy()
    dense = results[-1].all_confidences
    np.testing.assert_allclose(np.sort(dense), np.sort(offline), atol=1e-5)


def test_fusion_is_real_for_four_frames_and_absent_for_one():
    depths, poses = clip()
    for frames, should_change in ((4, True), (1, False)):
        outs = []
        for perturb in (False, True):
            det = GraspDetector(tiny_model(frames), DetectorConfig(selection=ALL), keep_dense=True)
            d = [x.copy() for x in depths]
            if perturb:
                d[-3] = d[-3] * 0.97  # an older frame of the window
            outs.append(run(det, d, poses)[-1].all_confidences)
        changed = outs[0].shape != outs[1].shape or not np.allclose(outs[0], outs[1], atol=1e-6)
        assert changed == should_change


def test_output_poses_are_rigid_and_world_equals_cam():
    det = GraspDetector(tiny_model(4), DetectorConfig(selection=SelectionConfig(threshold=0.0, max_grasps=50)))
    res = run(det, *clip())[-1]
    assert len(res) == 50
    check_rigid(res.poses_cam)
    np.testing.assert_allclose(res.poses_world, clip()[1][-1] @ res.poses_cam, atol=1e-9)
    assert set(res.timings) >= {"points", "voxelize", "backbone", "heads", "selection"}
    assert (np.diff(res.confidences) <= 1e-7).all()  # most confident first


def test_invalid_pixels_are_ignored_and_all_invalid_gives_empty():
    det = GraspDetector(tiny_model(4), DetectorConfig(selection=ALL), keep_dense=True)
    depths, poses = clip(1)
    d = depths[0].copy()
    d[:10] = np.nan
    d[10:20] = np.inf
    d[20:25] = 0
    res = det.push(d, CAM.K, poses[0], 0.0)
    assert np.isfinite(res.all_points_cam).all() and len(res.all_points_cam) == np.isfinite(d[25:]).sum()
    empty = det.push(np.zeros_like(d), CAM.K, poses[0], 1.0)
    assert len(empty) == 0 and empty.poses_cam.shape == (0, 4, 4)


def test_uint16_millimetres_match_float_metres():
    depths, poses = clip(1)
    a = GraspDetector(tiny_model(1), DetectorConfig(selection=ALL), keep_dense=True)
    b = GraspDetector(tiny_model(1), DetectorConfig(selection=ALL), keep_dense=True)
    mm = np.round(depths[0] * 1000).astype(np.uint16)
    ra = a.push(mm.astype(np.float32) / 1000, CAM.K, poses[0], 0.0)
    rb = b.push(mm, CAM.K, poses[0], 0.0)
    np.testing.assert_allclose(ra.all_confidences, rb.all_confidences, atol=1e-6)


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda d, K, T: (d[:, :10], K, T), "principal point"),
        (lambda d, K, T: (d[None], K, T), r"expected an \(H, W\) image"),
        (lambda d, K, T: (d, K[:2], T), r"K: expected a finite \(3, 3\)"),
        (lambda d, K, T: (d, K, T @ np.diag([2.0, 1, 1, 1])), "orthonormal"),
        (lambda d, K, T: (d, K, np.full((4, 4), np.nan)), "NaN"),
        (lambda d, K, T: (d, K, T[:3]), r"T_world_cam: expected shape \(4, 4\)"),
    ],
)
def test_bad_input_is_named(make, message):
    det = GraspDetector(tiny_model(4))
    depths, poses = clip(1)
    with pytest.raises(ValueError, match=message):
        det.push(*make(depths[0], CAM.K, poses[0]), 0.0)


def test_backwards_timestamp_resets_the_window(caplog):
    det = GraspDetector(tiny_model(4))
    depths, poses = clip(3)
    run(det, depths, poses)
    with caplog.at_level(logging.WARNING):
        res = det.push(depths[0], CAM.K, poses[0], 0.5)
    assert res.window_reset and res.frames_fused == 1 and "window reset" in caplog.text


def test_frame_size_change_mid_stream():
    """Documented recovery: frames are fused as points, so a new resolution with its own K just works."""
    det = GraspDetector(tiny_model(4), DetectorConfig(selection=ALL))
    depths, poses = clip(2)
    det.push(depths[0], CAM.K, poses[0], 0.0)
    small = depths[1][::2, ::2]
    K2 = CAM.K.copy()
    K2[:2] /= 2
    res = det.push(small, K2, poses[1], 1.0)
    assert res.frames_fused == 2
    with pytest.raises(ValueError, match="mismatched"):
        det.push(small, CAM.K * np.array([[1, 1, 3], [1, 1, 3], [1, 1, 1]]), poses[1], 2.0)


def test_collision_check_drops_grasps_into_the_cloud():
    depths, poses = clip(1)
    sel = SelectionConfig(threshold=0.0, max_grasps=40, collision_check=True)
    free = GraspDetector(tiny_model(1), DetectorConfig(selection=SelectionConfig(threshold=0.0, max_grasps=40)))
    checked = GraspDetector(tiny_model(1), DetectorConfig(selection=sel))
    assert len(checked.push(depths[0], CAM.K, poses[0], 0.0)) <= len(free.push(depths[0], CAM.K, poses[0], 0.0))
