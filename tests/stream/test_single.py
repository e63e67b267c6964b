"""A lone point cloud or depth image as a one-frame clip (stream.single), and its table found at any tilt."""

import numpy as np
import pytest
import torch
from PIL import Image

from tsgrasp.geometry import PinholeCamera, look_at
from tsgrasp.stream import PointClip, Recording, read_recording
from tsgrasp.stream.checks import check_pixel_intrinsics
from tsgrasp.stream.clouds import write_ply
from tsgrasp.stream.detector import DetectorConfig
from tsgrasp.stream.selection import SelectionConfig, support_plane
from tsgrasp.stream.single import (
    level_clip,
    level_on_table,
    most_inside_yaw,
    read_single,
    single_file_detector_config,
    yaw_about_z,
)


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
            check_pixel_intrinsics(bad)


def tilted_table(tilt_deg: float, boxes: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A table's points (and with ``boxes`` two boxes' tops and sides on it) seen by a camera 0.8 m from the
    origin, pitched ``tilt_deg`` from looking straight down at it; also the table's normal in the camera frame
    and ``T_world_cam``."""
    eye = [0.3 * np.sin(np.radians(tilt_deg)), -np.sin(np.radians(tilt_deg)), np.cos(np.radians(tilt_deg))]
    T_world_cam = look_at(np.array(eye) * 0.8 / np.linalg.norm(eye), [0, 0, 0])
    rng = np.random.default_rng(2)
    world = [np.c_[rng.uniform(-0.4, 0.4, (3000, 2)), np.zeros(3000)]]
    if boxes:
        for centre in ([0.1, 0.05], [-0.12, -0.1]):
            top = np.c_[rng.uniform(-0.04, 0.04, (300, 2)) + centre, np.full(300, 0.1)]
            side = np.c_[rng.uniform(-0.04, 0.04, 300) + centre[0], np.full(300, centre[1] - 0.04),
                         rng.uniform(0, 0.1, 300)]
            world += [top, side]
    world = np.concatenate(world)
    T_cam_world = np.linalg.inv(T_world_cam)
    return world @ T_cam_world[:3, :3].T + T_cam_world[:3, 3], T_cam_world[:3, 2], T_world_cam


def test_without_a_pose_the_table_is_found_at_any_tilt():
    cloud, normal, _ = tilted_table(55.0)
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


@pytest.mark.parametrize("tilt_deg", [5.0, 35.0, 60.0])
def test_a_lone_frame_is_levelled_on_its_table(tilt_deg):
    cloud, _, T_true = tilted_table(tilt_deg, boxes=True)
    T = level_on_table(cloud)
    np.testing.assert_allclose(T[2, :3], T_true[2, :3], atol=1e-3)  # up in the camera frame, as the true world's
    assert abs(T[2, 3] - T_true[2, 3]) < 1e-3  # the camera's height above the table
    tops = (T[:3, :3] @ cloud.T).T + T[:3, 3]
    assert abs(np.percentile(tops[:, 2], 99) - 0.1) < 2e-3  # the box tops stand 0.1 m up
    assert np.linalg.norm(np.linalg.inv(T)[:3, 3] - [0, 0, np.linalg.norm(T_true[:3, 3])]) < 1e-3  # axis meets at 0
    clip, levelled = level_clip(PointClip([cloud.astype(np.float32)], np.eye(4)[None], np.zeros(1)))
    assert levelled and np.allclose(clip.T_world_cams[0], T)


def test_a_frame_without_a_table_stays_in_the_camera_frame():
    sphere = np.random.default_rng(3).normal(size=(2000, 3))
    sphere = 0.1 * sphere / np.linalg.norm(sphere, axis=1, keepdims=True) + [0, 0, 1]
    clip = PointClip([sphere.astype(np.float32)], np.eye(4)[None], np.zeros(1))
    assert level_on_table(sphere) is None
    back, levelled = level_clip(clip)
    assert not levelled and back is clip


def test_the_crop_box_is_turned_onto_the_table():
    rng = np.random.default_rng(4)
    table = rng.uniform(-0.42, 0.42, (5000, 2))  # a table just larger than the 0.8 m box, turned 30 degrees
    c, s = np.cos(np.radians(30)), np.sin(np.radians(30))
    xy = table @ np.array([[c, s], [-s, c]])
    box = (-0.4, -0.4, -0.02, 0.4, 0.4, 0.4)
    angle = np.degrees(most_inside_yaw(xy, box))
    assert min(abs(angle - 30) % 90, 90 - abs(angle - 30) % 90) <= 3
    turned = (yaw_about_z(np.radians(angle))[:2, :2] @ xy.T).T
    assert np.mean(np.all(np.abs(turned) <= 0.4, axis=1)) > 0.85  # (0.8 / 0.84)^2 = 0.91 of the table inside
    assert np.mean(np.all(np.abs(xy) <= 0.4, axis=1)) < 0.8  # unturned, the corners hang over
    cloud, _, T_true = tilted_table(35.0, boxes=True)
    T = level_on_table(cloud, box)
    np.testing.assert_allclose(T[2], level_on_table(cloud)[2], atol=1e-9)  # turning keeps up and the height
