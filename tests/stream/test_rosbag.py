"""ROS bags written with rosbags' own writers (ROS 1 and ROS 2, sqlite3 and MCAP), read back as clips."""

import io
import struct

import numpy as np
import pytest
from PIL import Image
from scipy.spatial.transform import Rotation

from tsgrasp.geometry import PinholeCamera, look_at
from tsgrasp.stream import PointClip, Recording, read_recording
from tsgrasp.stream.bagout import BagWriter
from tsgrasp.stream.rosbag import BagConfig, read_bag

rosbags = pytest.importorskip("rosbags")

T_WORLD_BASE = look_at([0.3, -0.2, 0.5], [0, 0, 0])  # a static link above the moving one
CLOUD_DTYPE = np.dtype([("x", "<f4"), ("intensity", "<f4"), ("y", "<f4"), ("z", "<f4")])  # a channel between


def make_rec(n: int = 4) -> Recording:
    cam = PinholeCamera.from_fov(32, 24, 45.0)
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.5, 2.0, (n, 24, 32)).astype(np.float32)
    depth[:, 0, 0] = 0
    poses = np.stack([look_at([1.0, 0.1 * i, 1.0], [0, 0, 0]) for i in range(n)])
    return Recording.from_metres(depth, cam.K, poses, stamps=100.0 + 0.1 * np.arange(n))


def write_bag(path, rec: Recording, ros1=False, mcap=False, tf_offset=0.0, compressed=False, clouds=False):
    """``rec`` as a bag: depth in mm on /camera/depth/image_rect_raw, /camera/depth/camera_info, a static
    world -> base link and base -> camera_optical on /tf, sampled ``tf_offset`` s after each frame."""
    bag = BagWriter(path, ros1, mcap)
    bag.write("/tf_static", "tf2_msgs/msg/TFMessage", bag.tf("world", "base", T_WORLD_BASE, 0.0), rec.stamps[0])
    T_base_cams = np.linalg.inv(T_WORLD_BASE) @ rec.T_world_cams
    h, w = rec.depth.shape[1:]
    for i, stamp in enumerate(rec.stamps):
        bag.write("/tf", "tf2_msgs/msg/TFMessage", bag.tf("base", "camera_optical", T_base_cams[i],
                                                          stamp + tf_offset), stamp)
        mm = np.round(rec.depth[i] * rec.depth_unit / 1e-3).astype(np.uint16)
        if clouds:
            bag.write("/camera/points", "sensor_msgs/msg/PointCloud2", cloud_msg(bag, rec, i), stamp)
        elif compressed:
            png = io.BytesIO()
            Image.fromarray(mm).save(png, format="PNG")
            data = np.frombuffer(struct.pack("<iff", 0, 0.0, 0.0) + png.getvalue(), np.uint8)
            msg = bag.t("sensor_msgs/msg/CompressedImage")(header=bag.header(stamp, "camera_optical"),
                                                            format="16UC1; compressedDepth png", data=data)
            bag.write("/camera/depth/image_rect_raw/compressedDepth", "sensor_msgs/msg/CompressedImage", msg, stamp)
        else:
            bag.write("/camera/depth/image_rect_raw", "sensor_msgs/msg/Image", bag.image(mm, stamp), stamp)
        bag.write("/camera/depth/camera_info", "sensor_msgs/msg/CameraInfo", bag.info(rec.K, w, h, stamp), stamp)
    bag.close()
    return path


def cloud_msg(bag: BagWriter, rec: Recording, i: int):
    """Frame ``i`` back-projected, x y z float32 and an intensity float32 between, organised with a NaN hole."""
    pts = PointClip.from_recording(Recording(rec.depth[i : i + 1], rec.K, rec.T_world_cams[i : i + 1],
                                             rec.stamps[i : i + 1], rec.depth_unit)).points[0]
    rec_dtype = CLOUD_DTYPE
    arr = np.zeros(len(pts) + 1, rec_dtype)
    arr["x"][:-1], arr["y"][:-1], arr["z"][:-1] = pts.T
    arr["x"][-1] = np.nan
    field = bag.t("sensor_msgs/msg/PointField")
    fields = [field(name=n, offset=rec_dtype.fields[n][1], datatype=7, count=1) for n in rec_dtype.names]
    return bag.t("sensor_msgs/msg/PointCloud2")(
        header=bag.header(float(rec.stamps[i]), "camera_optical"), height=1, width=len(arr), fields=fields,
        is_bigendian=False, point_step=rec_dtype.itemsize, row_step=rec_dtype.itemsize * len(arr),
        data=np.frombuffer(arr.tobytes(), np.uint8), is_dense=False)


def assert_same_clip(back: Recording, rec: Recording):
    np.testing.assert_allclose(back.depth * back.depth_unit, np.round(rec.depth * rec.depth_unit, 3), atol=1e-9)
    np.testing.assert_allclose(back.K, rec.K)
    np.testing.assert_allclose(back.T_world_cams, rec.T_world_cams, atol=1e-9)
    np.testing.assert_allclose(back.stamps, rec.stamps, atol=1e-6)


@pytest.mark.parametrize("kind", ["ros1", "ros2", "mcap", "compressed"])
def test_depth_bag_reads_as_the_clip(tmp_path, kind):
    rec = make_rec()
    path = tmp_path / ("clip.bag" if kind == "ros1" else "clip")
    write_bag(path, rec, ros1=kind == "ros1", mcap=kind == "mcap", compressed=kind == "compressed")
    back = read_recording(path)
    assert isinstance(back, Recording) and back.depth_unit == 1e-3
    assert_same_clip(back, rec)


def test_float_depth_bag_is_metres(tmp_path):
    rec = make_rec(2)
    bag = BagWriter(tmp_path / "clip", ros1=False)
    h, w = rec.depth.shape[1:]
    for i, stamp in enumerate(rec.stamps):
        metres = (rec.depth[i] * rec.depth_unit).astype(np.float32)
        bag.write("/depth", "sensor_msgs/msg/Image", bag.image(metres, stamp, encoding="32FC1"), stamp)
        bag.write("/camera_info", "sensor_msgs/msg/CameraInfo", bag.info(rec.K, w, h, stamp), stamp)
    bag.close()
    back = read_recording(tmp_path / "clip", BagConfig(world_frame="camera_optical"))
    assert back.from_float
    np.testing.assert_allclose(back.depth * back.depth_unit, rec.depth * rec.depth_unit, atol=1e-4)
    np.testing.assert_allclose(back.T_world_cams, np.broadcast_to(np.eye(4), (2, 4, 4)))


def test_poses_between_tf_samples_are_interpolated_and_outside_them_skipped(tmp_path):
    rec = make_rec(5)
    T = rec.T_world_cams.copy()
    T[:, :3, :3] = T[0, :3, :3]  # a camera sliding without turning: linear interpolation is exact
    T[:, :3, 3] = [0.2, 0.0, 1.0] + 0.05 * np.arange(5)[:, None]
    rec = Recording(rec.depth, rec.K, T, rec.stamps, rec.depth_unit)
    write_bag(tmp_path / "clip", rec, tf_offset=0.05)  # TF sampled half-way between frames
    back = read_recording(tmp_path / "clip", BagConfig(tf_tolerance=0.0))
    assert len(back) == 4  # the first frame comes before the first sample
    # frame i + 1 lies half-way between the samples taken for frames i and i + 1
    np.testing.assert_allclose(back.T_world_cams[:, :3, 3], (T[:-1, :3, 3] + T[1:, :3, 3]) / 2, atol=1e-9)
    np.testing.assert_allclose(back.T_world_cams[:, :3, :3], T[1:, :3, :3], atol=1e-9)
    assert len(read_recording(tmp_path / "clip", BagConfig(tf_tolerance=0.06))) == 5


def test_point_cloud_bag_is_a_point_clip(tmp_path):
    rec = make_rec(3)
    write_bag(tmp_path / "clip", rec, clouds=True)
    back = read_recording(tmp_path / "clip")
    want = PointClip.from_recording(rec)
    assert isinstance(back, PointClip) and len(back) == 3
    for got, exp in zip(back.points, want.points, strict=True):
        np.testing.assert_allclose(got, exp, atol=1e-6)  # the NaN point dropped, intensity ignored
    np.testing.assert_allclose(back.T_world_cams, rec.T_world_cams, atol=1e-9)


def test_every_and_max_frames(tmp_path):
    rec = make_rec(5)
    write_bag(tmp_path / "clip", rec)
    back = read_recording(tmp_path / "clip", BagConfig(every=2, max_frames=2))
    np.testing.assert_allclose(back.stamps, rec.stamps[[0, 2]], atol=1e-6)


def test_world_frame_below_the_root(tmp_path):
    rec = make_rec(2)
    write_bag(tmp_path / "clip", rec)
    back = read_recording(tmp_path / "clip", BagConfig(world_frame="base"))
    np.testing.assert_allclose(back.T_world_cams, np.linalg.inv(T_WORLD_BASE) @ rec.T_world_cams, atol=1e-9)


def test_bad_bags_are_named(tmp_path):
    rec = make_rec(2)
    write_bag(tmp_path / "clip", rec)
    with pytest.raises(ValueError, match=r"no topic /nope; the bag has /camera/depth/camera_info"):
        read_bag(tmp_path / "clip", BagConfig(topic="/nope"))
    with pytest.raises(ValueError, match=r"topic /tf is tf2_msgs/msg/TFMessage; expected sensor_msgs/msg/Image"):
        read_bag(tmp_path / "clip", BagConfig(topic="/tf"))
    with pytest.raises(ValueError, match=r"frame camera_optical \(chain camera_optical -> base -> world\) is not "
                                         r"connected to world frame map"):
        read_bag(tmp_path / "clip", BagConfig(world_frame="map"))
    db3, = (tmp_path / "clip").glob("*.db3")
    assert len(read_recording(db3)) == 2  # the storage file names its bag
    np.savez(tmp_path / "clip.npz", depth=rec.depth, K=rec.K, T_world_cams=rec.T_world_cams, stamps=rec.stamps)
    with pytest.raises(ValueError, match=r"--bag.\* options apply to ROS bags .*clip.npz is not one"):
        read_recording(tmp_path / "clip.npz", BagConfig(topic="/x"))


def test_two_depth_topics_ask_for_one(tmp_path):
    rec = make_rec(1)
    bag = BagWriter(tmp_path / "clip", ros1=False)
    mm = rec.depth[0]
    for topic in ("/left/depth", "/right/depth"):
        bag.write(topic, "sensor_msgs/msg/Image", bag.image(mm, 1.0), 1.0)
    bag.write("/rgb/image", "sensor_msgs/msg/Image", bag.image(mm, 1.0, encoding="rgb8"), 1.0)
    bag.close()
    with pytest.raises(ValueError, match=r"expected one depth image or PointCloud2 topic, found 2: /left/depth, "
                                         r"/right/depth; choose one with --bag.topic"):
        read_bag(tmp_path / "clip")
    with pytest.raises(ValueError, match=r"image encoding 'rgb8'; expected depth"):
        read_bag(tmp_path / "clip", BagConfig(topic="/rgb/image", world_frame="camera_optical"))
    with pytest.raises(ValueError, match=r"expected one CameraInfo topic for /left/depth, found 0"):
        read_bag(tmp_path / "clip", BagConfig(topic="/left/depth", world_frame="camera_optical"))
    with pytest.raises(ValueError, match=r"no /tf or /tf_static transforms \(for a camera that never moves set "
                                         r"--bag.world-frame camera_optical\)"):
        read_bag(tmp_path / "clip", BagConfig(topic="/left/depth"))


def test_config_is_checked():
    with pytest.raises(ValueError, match="every: expected a positive"):
        BagConfig(every=0)
    with pytest.raises(ValueError, match="tf_tolerance"):
        BagConfig(tf_tolerance=-1)


def test_compressed_float_depth_is_decoded_from_quantised_inverse_depth(tmp_path):
    rec = make_rec(2)
    bag = BagWriter(tmp_path / "clip", ros1=False)
    a, b = 30000.0, -5.0  # compressed_depth_image_transport stores q = a / depth + b in a 16-bit PNG
    h, w = rec.depth.shape[1:]
    for i, stamp in enumerate(rec.stamps):
        metres = rec.depth[i] * rec.depth_unit
        q = np.where(metres > 0, np.round(a / np.maximum(metres, 1e-6) + b), 0).astype(np.uint16)
        png = io.BytesIO()
        Image.fromarray(q).save(png, format="PNG")
        data = np.frombuffer(struct.pack("<iff", 0, a, b) + png.getvalue(), np.uint8)
        msg = bag.t("sensor_msgs/msg/CompressedImage")(header=bag.header(stamp, "cam"),
                                                        format="32FC1; compressedDepth png", data=data)
        bag.write("/depth/compressedDepth", "sensor_msgs/msg/CompressedImage", msg, stamp)
        bag.write("/camera_info", "sensor_msgs/msg/CameraInfo", bag.info(rec.K, w, h, stamp), stamp)
        rvl = bag.t("sensor_msgs/msg/CompressedImage")(header=bag.header(stamp, "cam"),
                                                        format="16UC1; compressedDepth rvl", data=data)
        bag.write("/other/compressedDepth", "sensor_msgs/msg/CompressedImage", rvl, stamp)
    bag.close()
    back = read_bag(tmp_path / "clip", BagConfig(topic="/depth/compressedDepth", world_frame="cam"))
    np.testing.assert_allclose(back.depth * back.depth_unit, rec.depth * rec.depth_unit, atol=2e-4)
    assert back.depth[0, 0, 0] == 0  # q = 0: no return
    with pytest.raises(ValueError, match=r"format '16UC1; compressedDepth rvl'; expected compressedDepth PNG"):
        read_bag(tmp_path / "clip", BagConfig(topic="/other/compressedDepth", world_frame="cam"))


def test_empty_frame_ids_need_the_camera_frame_and_sizes_must_agree(tmp_path):
    rec = make_rec(2)
    write_bag(tmp_path / "clip", rec)
    bag = BagWriter(tmp_path / "blank", ros1=False)
    for i, stamp in enumerate(rec.stamps):
        image = rec.depth[i] if i == 0 else rec.depth[i, :20]
        bag.write("/depth", "sensor_msgs/msg/Image", bag.image(image, stamp, frame=""), stamp)
    bag.close()
    with pytest.raises(ValueError, match="name no header.frame_id; set --bag.camera-frame"):
        read_bag(tmp_path / "blank")
    with pytest.raises(ValueError, match=r"images of sizes \[\(20, 32\), \(24, 32\)\]; expected one size"):
        read_bag(tmp_path / "blank", BagConfig(camera_frame="cam", world_frame="cam"))


def test_the_camera_info_nearest_the_depth_topic_is_used(tmp_path):
    rec = make_rec(1)
    h, w = rec.depth.shape[1:]
    colour_K = rec.K * [[2], [2], [1]]
    bag = BagWriter(tmp_path / "clip", ros1=False)  # a RealSense viewer's layout: two sensors, info beside image
    depth = "/device_0/sensor_0/Depth_0/image/data"
    bag.write(depth, "sensor_msgs/msg/Image", bag.image(rec.depth[0], 1.0), 1.0)
    for sensor, K, size in (("sensor_0/Depth_0", rec.K, (w, h)), ("sensor_1/Color_0", colour_K, (2 * w, 2 * h))):
        bag.write(f"/device_0/{sensor}/info/camera_info", "sensor_msgs/msg/CameraInfo", bag.info(K, *size, 1.0), 1.0)
    bag.close()
    back = read_bag(tmp_path / "clip", BagConfig(world_frame="camera_optical"))
    np.testing.assert_allclose(back.K, rec.K)


def test_a_clip_too_large_for_memory_is_refused_up_front():
    from tsgrasp.stream.recording import check_memory

    remedy = "keep fewer with --bag.every N or --bag.max-frames N"
    check_memory("bag: /depth", 600_000, 100, remedy, available=10**9)
    with pytest.raises(ValueError, match=r"bag: /depth: 10000 frames of 0.6 MB need ~12.0 GB, more than the 1.0 GB "
                                         r"free; keep fewer with --bag.every N or --bag.max-frames N"):
        check_memory("bag: /depth", 600_000, 10_000, remedy, available=10**9)


def test_frames_are_put_in_stamp_order_and_repeats_dropped(tmp_path):
    rec = make_rec(3)
    bag = BagWriter(tmp_path / "clip", ros1=False)
    h, w = rec.depth.shape[1:]
    for i in (1, 0, 2, 2):  # arrived out of order, the last one twice
        stamp = float(rec.stamps[i])
        bag.write("/depth", "sensor_msgs/msg/Image", bag.image(rec.depth[i], stamp), 200.0 + len(bag.conns))
        bag.write("/camera_info", "sensor_msgs/msg/CameraInfo", bag.info(rec.K, w, h, stamp), stamp)
    bag.close()
    back = read_bag(tmp_path / "clip", BagConfig(world_frame="camera_optical"))
    np.testing.assert_allclose(back.stamps, rec.stamps, atol=1e-6)
    np.testing.assert_array_equal(back.depth, rec.depth)


def test_a_cloud_in_a_body_frame_is_moved_into_the_optical_frame(tmp_path, caplog):
    """ROS's camera_link (x forward, z up) above camera_optical (z forward): clouds recorded in the link's frame."""
    rec = make_rec(2)
    T_link_optical = np.eye(4)
    T_link_optical[:3, :3] = Rotation.from_euler("xyz", [-90, 0, -90], degrees=True).as_matrix()
    T_link_optical[:3, 3] = [0.0, 0.015, 0.0]
    bag = BagWriter(tmp_path / "clip", ros1=False)
    bag.write("/tf_static", "tf2_msgs/msg/TFMessage", bag.tf("camera_link", "camera_optical", T_link_optical, 0.0),
              rec.stamps[0])
    T_world_links = rec.T_world_cams @ np.linalg.inv(T_link_optical)
    want = PointClip.from_recording(rec)
    for i, stamp in enumerate(rec.stamps):
        bag.write("/tf", "tf2_msgs/msg/TFMessage", bag.tf("world", "camera_link", T_world_links[i], stamp), stamp)
        msg = cloud_msg(bag, rec, i)
        pts = want.points[i] @ T_link_optical[:3, :3].T + T_link_optical[:3, 3]  # the cloud as the link sees it
        arr = np.frombuffer(bytes(msg.data), CLOUD_DTYPE).copy()
        arr["x"][:-1], arr["y"][:-1], arr["z"][:-1] = pts.T
        msg.data = np.frombuffer(arr.tobytes(), np.uint8)
        msg.header.frame_id = "camera_link"
        bag.write("/camera/points", "sensor_msgs/msg/PointCloud2", msg, stamp)
    bag.close()
    back = read_bag(tmp_path / "clip", BagConfig(camera_frame="camera_optical"))
    np.testing.assert_allclose(back.T_world_cams, rec.T_world_cams, atol=1e-9)
    with caplog.at_level("WARNING", logger="tsgrasp.stream.rosbag"):
        read_bag(tmp_path / "clip")  # in the link's own frame: x forward
    assert "expect an optical frame (x right, y down, z forward): set --bag.camera-frame" in caplog.text
    for got, exp in zip(back.points, want.points, strict=True):
        np.testing.assert_allclose(got, exp, atol=1e-5)


def pose_msg(bag: BagWriter, T: np.ndarray, stamp: float, parent: str = "world"):
    q = Rotation.from_matrix(T[:3, :3]).as_quat()
    pose = bag.t("geometry_msgs/msg/Pose")(position=bag.t("geometry_msgs/msg/Point")(x=T[0, 3], y=T[1, 3], z=T[2, 3]),
                                           orientation=bag.t("geometry_msgs/msg/Quaternion")(x=q[0], y=q[1], z=q[2],
                                                                                             w=q[3]))
    return pose, bag.header(stamp, parent)


def test_camera_poses_from_a_pose_topic(tmp_path):
    """Motion capture's PoseStamped of the camera, or an Odometry of a body TF connects to the camera."""
    rec = make_rec(3)
    h, w = rec.depth.shape[1:]
    bag = BagWriter(tmp_path / "clip", ros1=False)
    T_base_cam = look_at([0.05, 0.0, 0.1], [1.0, 0.0, 0.1])
    bag.write("/tf_static", "tf2_msgs/msg/TFMessage", bag.tf("base", "camera_optical", T_base_cam, 0.0), rec.stamps[0])
    vec = bag.t("geometry_msgs/msg/Vector3")
    for i, stamp in enumerate(rec.stamps):
        bag.write("/depth", "sensor_msgs/msg/Image", bag.image(rec.depth[i], stamp), stamp)
        bag.write("/camera_info", "sensor_msgs/msg/CameraInfo", bag.info(rec.K, w, h, stamp), stamp)
        pose, header = pose_msg(bag, rec.T_world_cams[i], stamp)
        bag.write("/mocap/camera", "geometry_msgs/msg/PoseStamped",
                  bag.t("geometry_msgs/msg/PoseStamped")(header=header, pose=pose), stamp)
        pose, header = pose_msg(bag, rec.T_world_cams[i] @ np.linalg.inv(T_base_cam), stamp, "odom")
        twist = bag.t("geometry_msgs/msg/Twist")(linear=vec(x=0.0, y=0.0, z=0.0), angular=vec(x=0.0, y=0.0, z=0.0))
        odom = bag.t("nav_msgs/msg/Odometry")(
            header=header, child_frame_id="base",
            pose=bag.t("geometry_msgs/msg/PoseWithCovariance")(pose=pose, covariance=np.zeros(36)),
            twist=bag.t("geometry_msgs/msg/TwistWithCovariance")(twist=twist, covariance=np.zeros(36)))
        bag.write("/odom", "nav_msgs/msg/Odometry", odom, stamp)
    bag.close()
    with pytest.raises(ValueError, match=r"--bag.pose-topic /mocap/camera: TF frame camera_optical has two parents, "
                                         r"base and world"):
        read_bag(tmp_path / "clip", BagConfig(pose_topic="/mocap/camera"))  # /tf_static places the camera too
    back = read_bag(tmp_path / "clip", BagConfig(pose_topic="/odom"))
    np.testing.assert_allclose(back.T_world_cams, rec.T_world_cams, atol=1e-9)  # odom -> base -> camera_optical
    with pytest.raises(ValueError, match=r"--bag.pose-topic /depth is sensor_msgs/msg/Image; expected one of "
                                         r"geometry_msgs/msg/PoseStamped"):
        read_bag(tmp_path / "clip", BagConfig(pose_topic="/depth"))


def test_a_pose_stamped_topic_alone_gives_the_poses(tmp_path):
    rec = make_rec(3)
    h, w = rec.depth.shape[1:]
    bag = BagWriter(tmp_path / "clip.bag", ros1=True)
    for i, stamp in enumerate(rec.stamps):
        bag.write("/depth", "sensor_msgs/msg/Image", bag.image(rec.depth[i], stamp), stamp)
        bag.write("/camera_info", "sensor_msgs/msg/CameraInfo", bag.info(rec.K, w, h, stamp), stamp)
        pose, header = pose_msg(bag, rec.T_world_cams[i], stamp + 0.05)  # mocap samples between the frames
        bag.write("/mocap/camera", "geometry_msgs/msg/PoseStamped",
                  bag.t("geometry_msgs/msg/PoseStamped")(header=header, pose=pose), stamp)
    bag.close()
    back = read_recording(tmp_path / "clip.bag", BagConfig(pose_topic="/mocap/camera", tf_tolerance=0.06))
    assert len(back) == 3
    np.testing.assert_allclose(back.T_world_cams[0], rec.T_world_cams[0], atol=1e-9)  # before the first: nearest


@pytest.mark.parametrize("name", ["clip.bag", "clip"])
def test_a_clip_written_as_a_bag_reads_back(tmp_path, name):
    from tsgrasp.stream.bagout import write_bag

    rec = make_rec()
    path = write_bag(rec, tmp_path / "out" / name)  # .bag: ROS 1; otherwise a ROS 2 bag directory
    assert path.is_file() == name.endswith(".bag") and not list((tmp_path / "out").glob(".*partial*"))
    assert_same_clip(read_recording(path), rec)
    clouds = PointClip.from_recording(rec)
    back = read_recording(write_bag(clouds, tmp_path / f"points-{name}"))
    for got, want in zip(back.points, clouds.points, strict=True):
        np.testing.assert_allclose(got, want, atol=1e-6)
    with pytest.raises(ValueError, match="exists; expected a new name for the bag"):
        write_bag(rec, path)
