"""ROS bags as clips, read with the pure-Python ``rosbags`` package (extra ``[ros]``), no ROS installation:
ROS 1 ``.bag`` files and ROS 2 bags (the directory holding ``metadata.yaml``, sqlite3 or MCAP storage).

One topic gives the frames: a depth ``sensor_msgs/Image`` (``16UC1`` / ``mono16`` millimetres, REP 118, or
``32FC1`` metres), its ``compressedDepth`` ``sensor_msgs/CompressedImage`` (PNG), or a ``sensor_msgs/PointCloud2``
(x, y, z fields, in a camera frame with OpenCV axes, as a depth camera's optical frame has). A depth topic takes its
intrinsics from the ``sensor_msgs/CameraInfo`` beside it. Each frame's camera pose is looked up in ``/tf`` and
``/tf_static`` at the message's stamp, from its ``header.frame_id`` to the world frame (by default the root of the
tree that frame hangs from), interpolating moving links between their samples (linear translation, slerp);
frames whose stamp lies outside a moving link's samples are skipped, with a warning saying how many.
"""

from __future__ import annotations

import io
import logging
import struct
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from ..geometry import transform_points
from .clouds import PointClip
from .recording import Recording, build, build_from_metres, check_memory
from .tf import TfTree, ros_seconds

log = logging.getLogger(__name__)

IMAGE, COMPRESSED, CLOUD, INFO = (f"sensor_msgs/msg/{t}" for t in ("Image", "CompressedImage", "PointCloud2",
                                                                   "CameraInfo"))
TF = "tf2_msgs/msg/TFMessage"
POSE, TRANSFORM = "geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/TransformStamped"
ODOMETRY = "nav_msgs/msg/Odometry"
POSE_TYPES = (POSE, TRANSFORM, ODOMETRY)
DEPTH_ENCODINGS = {"16uc1": "u2", "mono16": "u2", "32fc1": "f4"}
FIELD_TYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}  # sensor_msgs/PointField
ROS_DEPTH_UNIT = 0.001  # REP 118: integer depth images are millimetres


@dataclass(frozen=True)
class BagConfig:
    """Which parts of a ROS bag make the clip (``tsgrasp stream BAG``); every default is found in the bag."""

    topic: str | None = None
    """The depth image (Image or compressedDepth CompressedImage) or PointCloud2 topic; default: the only one in the
    bag (Image topics count when their name says depth)."""
    info_topic: str | None = None
    """The CameraInfo topic of a depth topic; default: camera_info beside it, else the bag's only one."""
    world_frame: str | None = None
    """The TF frame the poses are in; default: the root of the tree holding the camera's frame. Give the camera's
    own frame for a camera that never moves (poses are then the identity, no TF needed)."""
    camera_frame: str | None = None
    """The camera's optical TF frame (x right, y down, z forward); default: the first message's header.frame_id.
    Depth images are taken to be in it (set it when a driver leaves frame_id empty or wrong); a PointCloud2 in
    another frame (a lidar's, a camera_link with x forward) is moved into it through TF."""
    every: int = 1
    """Keep every N-th message of the topic (a 30 Hz camera with --bag.every 3 gives 10 Hz)."""
    max_frames: int | None = None
    """Stop after this many frames."""
    tf_tolerance: float = 0.05
    """Seconds a frame's stamp may lie beyond a moving link's first or last TF sample (the nearest is used)."""
    pose_topic: str | None = None
    """Camera poses from a topic instead of (or beside) /tf, as motion capture or SLAM record them: a
    geometry_msgs/PoseStamped is the camera frame's pose in its header's frame_id; a nav_msgs/Odometry or a
    geometry_msgs/TransformStamped the pose of its child_frame_id (the camera's, or one TF connects to it)."""

    def __post_init__(self) -> None:
        if self.every < 1:
            raise ValueError(f"every: expected a positive message stride, got {self.every}")
        if self.max_frames is not None and self.max_frames < 1:
            raise ValueError(f"max_frames: expected a positive number of frames or None, got {self.max_frames}")
        if not 0 <= self.tf_tolerance < float("inf"):
            raise ValueError(f"tf_tolerance: expected seconds >= 0, got {self.tf_tolerance}")

    def is_default(self) -> bool:
        return self == BagConfig()


def is_bag(path: Path) -> bool:
    """A ROS 1 ``.bag`` file, a ROS 2 bag directory (``metadata.yaml``) or one of its storage files."""
    path = Path(path)
    if path.is_file():
        return path.suffix == ".bag" or (path.suffix in (".db3", ".mcap") and is_bag(path.parent))
    return path.is_dir() and (path / "metadata.yaml").is_file()


def read_bag(path: Path, cfg: BagConfig = BagConfig()) -> Recording | PointClip:
    """The clip ``cfg`` picks out of the bag at ``path``; errors name the bag, the topic and what was expected."""
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError as err:
        raise ValueError(f"{path}: reading a ROS bag needs the rosbags package: pip install 'tsgrasp[ros]'") from err
    path = Path(path)
    if path.suffix in (".db3", ".mcap"):  # a ROS 2 bag is its directory: metadata.yaml lists the storage files
        path = path.parent
    try:
        with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
            return read_open_bag(reader, path, cfg)
    except ValueError:
        raise
    except Exception as err:  # rosbags raises its own types for unreadable storage
        raise ValueError(f"{path}: not a readable ROS bag ({type(err).__name__}: {err})") from err


def read_open_bag(reader, path: Path, cfg: BagConfig) -> Recording | PointClip:
    topics = {c.topic: c.msgtype for c in reader.connections}
    topic = pick_topic(path, topics, cfg.topic)
    tf = TfTree.from_messages(m for _, _, m in messages_of(reader, [t for t, k in topics.items() if k == TF]))
    where = f"{path}: {topic}"
    clouds = topics[topic] == CLOUD
    frames, poses, stamps, seen, camera = [], [], [], 0, None
    for t_ns, msg in read_messages(reader, topic, cfg):
        seen += 1
        if camera is None:
            camera = cfg.camera_frame or msg.header.frame_id.lstrip("/")
            if cfg.pose_topic is not None:
                add_pose_topic(reader, path, topics, cfg.pose_topic, tf, camera)
            world = check_frames(path, topic, tf, camera, cfg.world_frame)
        stamp = message_stamp(msg, t_ns)
        T_world_cam = tf.lookup(world, camera, stamp, cfg.tf_tolerance)
        # decoded at once: a long bag's raw and decoded frames never coexist
        frame = None if T_world_cam is None else (cloud_in_camera(tf, msg, camera, stamp, cfg.tf_tolerance, where)
                                                  if clouds else decode_depth(msg, where))
        if frame is None:
            continue
        if not frames:
            check_memory(where, frame.nbytes, expected_frames(reader, topic, cfg),
                         "keep fewer with --bag.every N or --bag.max-frames N")
            if clouds:
                check_optical(where, frame, camera)
        frames.append(frame)
        poses.append(T_world_cam)
        stamps.append(stamp)
    if not seen:
        raise ValueError(f"{where} holds no messages")
    if not frames:
        raise ValueError(f"{path}: no message on {topic} has a camera pose: {tf.explain(world, camera)}")
    if len(frames) < seen:
        log.warning("%s: %d of %d messages on %s skipped: their stamps lie outside the TF samples from %s to %s",
                    path, seen - len(frames), seen, topic, camera, world)
    frames, poses, stamps = in_stamp_order(where, frames, poses, stamps)
    T_world_cams, stamp_array = np.stack(poses), np.array(stamps)
    if clouds:
        return PointClip(frames, T_world_cams, stamp_array)
    shapes = sorted({f.shape for f in frames})
    if len(shapes) > 1:
        raise ValueError(f"{where}: images of sizes {shapes}; expected one size for the whole clip")
    depth = np.stack(frames)
    K = camera_matrix(reader, path, topics, topic, cfg.info_topic, depth.shape[1:])
    if np.issubdtype(depth.dtype, np.floating):
        return build_from_metres(path, depth, K, T_world_cams, stamp_array)
    return build(path, depth, K, T_world_cams, stamp_array, ROS_DEPTH_UNIT)


def check_optical(where: str, points_cam: np.ndarray, camera: str) -> None:
    """Warn where a cloud does not lie in front of its frame's z axis, as a camera's points do in its optical frame."""
    if len(points_cam) and np.median(points_cam[:, 2]) < 0.05:
        log.warning("%s: the points lie around, not in front of, frame %s's z axis (median z %.2f m); the models "
                    "expect an optical frame (x right, y down, z forward): set --bag.camera-frame to it", where,
                    camera, float(np.median(points_cam[:, 2])))


def cloud_in_camera(tf: TfTree, msg, camera: str, stamp: float, tolerance: float, where: str) -> np.ndarray | None:
    """A PointCloud2's points in the camera's frame: moved there through TF where its header names another (a
    lidar's, a camera_link with x forward); None where TF cannot relate the two at ``stamp``."""
    frame = msg.header.frame_id.lstrip("/")
    if not frame or frame == camera:
        return cloud_points(msg, where)
    T_cam_cloud = tf.lookup(camera, frame, stamp, tolerance)
    if T_cam_cloud is None:
        return None
    return transform_points(T_cam_cloud, cloud_points(msg, where)).astype(np.float32)


def in_stamp_order(where: str, frames: list, poses: list, stamps: list) -> tuple[list, list, list]:
    """Frames by header stamp (a bag holds them in the order they arrived; a detector resets its window at a stamp
    that goes back), each stamp once (a repeated one is the same image recorded twice)."""
    order = np.argsort(stamps, kind="stable")
    keep = [i for k, i in enumerate(order) if k == 0 or stamps[i] > stamps[order[k - 1]]]
    if len(keep) < len(stamps):
        log.warning("%s: %d messages repeat an earlier header stamp; each stamp kept once", where,
                    len(stamps) - len(keep))
    if np.any(np.diff(stamps) < 0):
        log.info("%s: messages put in header-stamp order (the bag holds them as they arrived)", where)
    return [frames[i] for i in keep], [poses[i] for i in keep], [stamps[i] for i in keep]


def expected_frames(reader, topic: str, cfg: BagConfig) -> int:
    count = sum(c.msgcount for c in reader.connections if c.topic == topic)
    n = -(-count // cfg.every)
    return n if cfg.max_frames is None else min(n, cfg.max_frames)


def check_frames(path: Path, topic: str, tf: TfTree, camera: str, world: str | None) -> str:
    """The world frame the poses are taken in: ``world`` or the root of ``camera``'s tree."""
    if not camera:
        raise ValueError(f"{path}: messages on {topic} name no header.frame_id; set --bag.camera-frame")
    if world is None and camera not in tf.parent:  # no silent identity poses for a moving camera
        raise ValueError(f"{path}: no camera pose for {topic}: {tf.explain(camera, camera)}")
    return world or tf.root(camera)


def add_pose_topic(reader, path: Path, topics: dict[str, str], topic: str, tf: TfTree, camera: str) -> None:
    """The samples of a pose topic as links of ``tf`` (``BagConfig.pose_topic``)."""
    kind = topics.get(topic)
    if kind not in POSE_TYPES:
        raise ValueError(f"{path}: --bag.pose-topic {topic} is {kind or 'not in the bag'}; expected one of "
                         f"{', '.join(POSE_TYPES)}")
    try:
        for _, _, msg in messages_of(reader, [topic]):
            pose = msg.pose.pose if kind == ODOMETRY else msg.pose if kind == POSE else msg.transform
            p = pose.position if kind != TRANSFORM else pose.translation
            q = pose.orientation if kind != TRANSFORM else pose.rotation
            child = camera if kind == POSE else msg.child_frame_id.lstrip("/") or camera
            tf.add_sample(msg.header.frame_id.lstrip("/"), child, ros_seconds(msg.header.stamp), (q.x, q.y, q.z, q.w),
                          (p.x, p.y, p.z))
    except ValueError as err:  # the camera frame already has a parent in /tf
        raise ValueError(f"{path}: --bag.pose-topic {topic}: {err}; the pose topic and /tf both place that frame") \
            from err


def pick_topic(path: Path, topics: dict[str, str], topic: str | None) -> str:
    if topic is not None:
        if topic not in topics:
            raise ValueError(f"{path}: no topic {topic}; the bag has {describe(topics)}")
        if topics[topic] not in (IMAGE, COMPRESSED, CLOUD):
            raise ValueError(f"{path}: topic {topic} is {topics[topic]}; expected {IMAGE}, {COMPRESSED} "
                             f"(compressedDepth) or {CLOUD}")
        return topic
    found = [t for t, kind in topics.items() if kind == CLOUD or (kind == IMAGE and "depth" in t.lower())
             or (kind == COMPRESSED and "compresseddepth" in t.lower())]
    if len(found) == 1:
        return found[0]
    what = f"{len(found)}: {', '.join(sorted(found))}" if found else f"none; the bag has {describe(topics)}"
    raise ValueError(f"{path}: expected one depth image or PointCloud2 topic, found {what}; choose one with "
                     "--bag.topic")


def describe(topics: dict[str, str]) -> str:
    return ", ".join(f"{t} ({k})" for t, k in sorted(topics.items())) or "no topics"


def messages_of(reader, topics: Iterable[str]):
    """``(topic, receive time in ns, message)`` of ``topics`` in bag order."""
    conns = [c for c in reader.connections if c.topic in set(topics)]
    if not conns:
        return
    for conn, t_ns, raw in reader.messages(connections=conns):
        yield conn.topic, t_ns, reader.deserialize(raw, conn.msgtype)


def read_messages(reader, topic: str, cfg: BagConfig):
    """``(receive time in ns, message)`` of every ``cfg.every``-th message on ``topic``, up to ``cfg.max_frames``."""
    n = 0
    for i, (_, t_ns, msg) in enumerate(messages_of(reader, [topic])):
        if i % cfg.every:
            continue
        yield t_ns, msg
        n += 1
        if cfg.max_frames is not None and n >= cfg.max_frames:
            return


def message_stamp(msg, receive_ns: int) -> float:
    """The header's stamp in seconds; a driver that leaves it zero gets the time the bag received the message."""
    s = msg.header.stamp
    return ros_seconds(s) if (s.sec or s.nanosec) else 1e-9 * receive_ns


def decode_depth(msg, where: str) -> np.ndarray:
    """``(H, W)`` uint16 millimetres or float32 metres of an Image or compressedDepth CompressedImage."""
    if hasattr(msg, "format"):
        return decode_compressed_depth(msg, where)
    code = DEPTH_ENCODINGS.get(msg.encoding.lower())
    if code is None:
        raise ValueError(f"{where}: image encoding {msg.encoding!r}; expected depth, one of 16UC1, mono16, 32FC1")
    dtype = np.dtype(code).newbyteorder(">" if msg.is_bigendian else "<")
    data = np.asarray(msg.data, dtype=np.uint8)
    if msg.step < msg.width * dtype.itemsize or len(data) < msg.height * msg.step:
        raise ValueError(f"{where}: {msg.width}x{msg.height} {msg.encoding} image with step {msg.step} needs "
                         f"{msg.height * msg.step} bytes, got {len(data)}")
    rows = data[: msg.height * msg.step].reshape(msg.height, msg.step)[:, : msg.width * dtype.itemsize]
    return np.ascontiguousarray(rows).view(dtype).astype(dtype.newbyteorder("="))


def decode_compressed_depth(msg, where: str) -> np.ndarray:
    """compressed_depth_image_transport's layout: a 12-byte header (format, two quantisation parameters), then a
    16-bit PNG of millimetres (``16UC1``) or of quantised inverse depth (``32FC1``: depth = a / (q - b))."""
    fmt = msg.format.lower().replace(" ", "")
    if "compresseddepth" not in fmt or (fmt.split(";")[-1] not in ("compresseddepth", "compresseddepthpng")):
        raise ValueError(f"{where}: CompressedImage format {msg.format!r}; expected compressedDepth PNG "
                         "(e.g. '16UC1; compressedDepth png'), not a colour image or another codec")
    data = bytes(np.asarray(msg.data, dtype=np.uint8))
    try:
        png = np.asarray(Image.open(io.BytesIO(data[12:])))
    except Exception as err:
        raise ValueError(f"{where}: compressedDepth data is not a PNG after its 12-byte header ({err})") from err
    if fmt.startswith("16uc1") or fmt.startswith("mono16"):
        return png.astype(np.uint16)
    if not fmt.startswith("32fc1"):
        raise ValueError(f"{where}: compressedDepth of {msg.format.split(';')[0]!r}; expected 16UC1 or 32FC1")
    _, a, b = struct.unpack("<iff", data[:12])
    q = png.astype(np.float32)
    with np.errstate(divide="ignore"):
        return np.where(q > 0, a / (q - b), 0.0).astype(np.float32)


def cloud_points(msg, where: str) -> np.ndarray:
    """``(P, 3)`` float32 finite x, y, z of a PointCloud2, whatever other fields and padding it carries."""
    fields = {f.name: f for f in msg.fields}
    missing = [n for n in "xyz" if n not in fields]
    if missing:
        raise ValueError(f"{where}: PointCloud2 without field(s) {missing}; it has {sorted(fields)}")
    bad = [n for n in "xyz" if fields[n].datatype not in FIELD_TYPES]
    if bad:
        raise ValueError(f"{where}: PointCloud2 field(s) {bad} of unknown datatype")
    order = ">" if msg.is_bigendian else "<"
    dtype = np.dtype({"names": list("xyz"), "formats": [order + FIELD_TYPES[fields[n].datatype] for n in "xyz"],
                      "offsets": [fields[n].offset for n in "xyz"], "itemsize": msg.point_step})
    data = np.asarray(msg.data, dtype=np.uint8)
    if len(data) < msg.height * msg.row_step or msg.row_step < msg.width * msg.point_step:
        raise ValueError(f"{where}: PointCloud2 of {msg.width}x{msg.height} points, row_step {msg.row_step}, "
                         f"holds {len(data)} bytes")
    rows = data[: msg.height * msg.row_step].reshape(msg.height, msg.row_step)[:, : msg.width * msg.point_step]
    arr = np.ascontiguousarray(rows).view(dtype).reshape(-1)
    points = np.stack([arr[n] for n in "xyz"], axis=1).astype(np.float32)
    return points[np.isfinite(points).all(axis=1)]


def camera_matrix(reader, path: Path, topics: dict[str, str], topic: str, info_topic: str | None,
                  shape: tuple[int, int]) -> np.ndarray:
    """The one ``(3, 3)`` K of the depth topic's CameraInfo; a change of intrinsics or size is refused."""
    info_topic = info_topic or find_info_topic(path, topics, topic)
    if topics.get(info_topic) != INFO:
        raise ValueError(f"{path}: --bag.info-topic {info_topic} is {topics.get(info_topic, 'not in the bag')}; "
                         f"expected {INFO}")
    Ks = []
    for _, _, info in messages_of(reader, [info_topic]):
        if (info.height, info.width) != shape:
            raise ValueError(f"{path}: {info_topic} describes {info.width}x{info.height} images; {topic} holds "
                             f"{shape[1]}x{shape[0]}")
        ros2 = hasattr(info, "k")  # ROS 1 names CameraInfo's arrays in capitals
        Ks.append(np.asarray(info.k if ros2 else info.K, dtype=float).reshape(3, 3))
        distortion = np.asarray(info.d if ros2 else info.D, dtype=float)
        if np.any(distortion != 0) and len(Ks) == 1:
            log.warning("%s: %s lists lens distortion; tsgrasp uses the pinhole K alone, so stream a rectified "
                        "depth topic (image_rect)", path, info_topic)
    if not Ks:
        raise ValueError(f"{path}: {info_topic} holds no messages")
    if any(not np.allclose(k, Ks[0]) for k in Ks):
        raise ValueError(f"{path}: the intrinsics on {info_topic} change during the bag; expected one camera matrix")
    return Ks[0]


def find_info_topic(path: Path, topics: dict[str, str], topic: str) -> str:
    """The CameraInfo topic sharing the most leading name parts with ``topic`` (``/cam/depth/image_rect_raw`` ->
    ``/cam/depth/camera_info``; a RealSense viewer's ``/device_0/sensor_0/Depth_0/image/data`` ->
    ``…/Depth_0/info/camera_info``), or the bag's only one."""
    infos = sorted(t for t, kind in topics.items() if kind == INFO)
    parts = topic.strip("/").split("/")
    shared = {t: common_parts(parts, t.strip("/").split("/")) for t in infos}
    best = max(shared.values(), default=0)
    closest = [t for t, n in shared.items() if n == best]
    if len(closest) == 1 and (best > 0 or len(infos) == 1):
        return closest[0]
    raise ValueError(f"{path}: expected one CameraInfo topic for {topic}, found {len(infos)}"
                     f"{': ' + ', '.join(infos) if infos else ''}; choose one with --bag.info-topic")


def common_parts(a: list[str], b: list[str]) -> int:
    n = 0
    while n < min(len(a), len(b)) and a[n] == b[n]:
        n += 1
    return n
