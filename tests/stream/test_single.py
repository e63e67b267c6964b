"""A lone point cloud or depth image as a one-frame clip (stream.single), and its table found at any tilt."""

import numpy as np
import pytest
import torch
from PIL import Image

from tsgrasp.geometry import PinholeCamera, look_at
from tsgrasp.stream import PointClip, Recording, read_recording
from tsgrasp.stream.clouds import write_ply
from tsgrasp.stream.detector import DetectorConfig
from tsgrasp.stream.selection import SelectionConfig, support_plane
from tsgrasp.stream.single import check_intrinsics, read_single, single_file_detector_config


def test_a_lone_cloud_is_one_frame_in_its_own_camera_frame(tmp_path):
    points = np.random.default_rng(0).uniform(-0.2, 0.2, (500, 3)).astype(np.float32) + [0, 0, 1]
    write_ply(tmp_path / "scene.ply", points)
    np.save(tmp_path / "scene.npy", points)
    for name in ("scene.ply", "scene.npy"):
        clip = read_recording(tmp_path / name)
        assert isinstance(clip, PointClip) and len(clip) == 1
        np.testing.assert_allclose(clip.points[0], points, atol=1e-6)
        np.testing.assert_array_equal(clip.T_world_cams[0], np.eye(4))
    np.save(tmp_path / "empty.npy", np.full((4, 3), np.nan, np.float32))
    with pytest.raises(ValueError, match="empty.npy: expected a point cloud with at least one finite point"):
        read_single(tmp_path / "empty.npy")


def test_a_lone_depth_image_needs_and_takes_its_intrinsics(tmp_path):
    cam = PinholeCamera.from_fov(40, 30, 50.0)
    mm = np.random.default_rng(1).integers(400, 1500, (30, 40)).astype(np.uint16)
    Image.fromarray(mm).save(tmp_path / "depth.png")
    intrinsics = (cam.K[0, 0], cam.K[1, 1], cam.K[0, 2], cam.K[1, 2])
    with pytest.raises(ValueError, match=r"depth.png: a lone depth image needs .*--intrinsics FX FY CX CY"):
        read_recording(tmp_path / "depth.png")
    rec = read_single(tmp_path / "depth.png", intrinsics)
    assert isinstance(rec, Recording) and len(rec) == 1 and rec.depth_unit == 0.001
    np.testing.assert_allclose(rec.K, cam.K)
    np.testing.assert_array_equal(rec.depth[0], mm)
    assert read_single(tmp_path / "depth.png", intrinsics, depth_unit=0.0001).depth_unit == 0.0001
    np.save(tmp_path / "metres.npy", mm.astype(np.float32) / 1000)  # float .npy with intrinsics: metres
    metres = read_single(tmp_path / "metres.npy", intrinsics)
    np.testing.assert_allclose(metres.depth[0] * metres.depth_unit, mm / 1000, atol=1e-6)
    with pytest.raises(ValueError, match=r"metres.npy: looks like depth .* give --intrinsics"):
        read_single(tmp_path / "metres.npy")  # (30, 40) without intrinsics is no (P, 3) cloud
    with pytest.raises(ValueError, match="--intrinsics describe a depth image"):
        write_ply(tmp_path / "c.ply", np.ones((3, 3), np.float32))
        read_single(tmp_path / "c.ply", intrinsics)
    for bad in ((0.0, 1.0, 2.0, 3.0), (1.0, 1.0, np.nan, 3.0)):
        with pytest.raises(ValueError, match="expected positive focal lengths"):
            check_intrinsics(bad)


def tilted_table(tilt_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """A table's points seen by a camera pitched ``tilt_deg`` from looking straight down, and the table's
    normal in the camera frame."""
    eye = [0.0, -np.sin(np.radians(tilt_deg)), np.cos(np.radians(tilt_deg))]
    T_world_cam = look_at(np.array(eye) * 0.8, [0, 0, 0])
    rng = np.random.default_rng(2)
    table = np.c_[rng.uniform(-0.4, 0.4, (3000, 2)), np.zeros(3000)]
    T_cam_world = np.linalg.inv(T_world_cam)
    return table @ T_cam_world[:3, :3].T + T_cam_world[:3, 3], T_cam_world[:3, 2]


def test_without_a_pose_the_table_is_found_at_any_tilt():
    cloud, normal = tilted_table(55.0)
    identity = np.eye(4)  # a lone file: its world is its camera's frame, so its "up" is the optical axis
    assert support_plane(torch.from_numpy(cloud), SelectionConfig(), identity) is None  # 55° > the 20° allowed
    plane = support_plane(torch.from_numpy(cloud), SelectionConfig(support_up="any"), identity)
    assert plane is not None and abs(abs(plane[:3] @ normal) - 1) < 1e-3
    with pytest.raises(ValueError, match="support_up must be"):
        SelectionConfig(support_up="down")


def test_a_lone_files_detector_keeps_the_density_but_not_the_tabletop_workspace():
    from tsgrasp.stream.run import detector_for

    cfg = single_file_detector_config(DetectorConfig())
    assert cfg.selection.support_up == "any"
    lone = detector_for("tsgrasp-1", cfg, training_workspace=False)
    clip = detector_for("tsgrasp-1", DetectorConfig())
    assert lone.cfg.workspace is None and clip.cfg.workspace is not None
    assert lone.cfg.max_points_per_frame == clip.cfg.max_points_per_frame == 12000
