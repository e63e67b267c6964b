"""Clips written as ROS bags, for RViz, Foxglove or a ROS pipeline under test (``tsgrasp export --out clip.bag``
for ROS 1, ``--bag-format ros2`` for a ROS 2 bag directory; extra ``[ros]``).

A depth clip becomes ``/camera/depth/image_rect_raw`` (16UC1 millimetres, REP 118: finer depth units are rounded
to the millimetre), ``/camera/depth/camera_info`` and ``/tf`` (``world`` -> ``camera_optical`` at each frame's
stamp); a point clip ``/camera/depth/points`` (``PointCloud2``, x y z float32) and ``/tf``. ``tsgrasp stream``
reads them back (``stream.rosbag``). Written under a temporary name, then renamed.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from .clouds import PointClip
from .recording import Recording

CAMERA_FRAME, WORLD_FRAME = "camera_optical", "world"
DEPTH_TOPIC, INFO_TOPIC = "/camera/depth/image_rect_raw", "/camera/depth/camera_info"
CLOUD_TOPIC = "/camera/depth/points"


class BagWriter:
    """Messages of one typestore into a ROS 1 (``ros1``) or ROS 2 bag (sqlite3, or MCAP with ``mcap``), built with
    the same field names either way (ROS 1's upper-case ``CameraInfo`` arrays, its ``Header.seq``)."""

    def __init__(self, path: Path, ros1: bool, mcap: bool = False):
        from rosbags.typesys import Stores, get_typestore

        self.ros1 = ros1
        self.ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
        if ros1:  # noetic's store lacks tf2_msgs; a ROS 1 bag carries its definitions, so the reader needs none
            from rosbags.typesys import get_types_from_msg

            tf = get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage")
            self.ts.register(tf)
        if ros1:
            from rosbags.rosbag1 import Writer

            self.writer = Writer(path)
        else:
            from rosbags.rosbag2 import StoragePlugin, Writer

            self.writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP if mcap else StoragePlugin.SQLITE3)
        self.writer.open()
        self.conns = {}

    def t(self, name):
        return self.ts.types[name]

    def header(self, stamp: float, frame: str):
        sec = int(stamp)
        time = self.t("builtin_interfaces/msg/Time")(sec=sec, nanosec=round((stamp - sec) * 1e9))
        extra = {"seq": 0} if self.ros1 else {}
        return self.t("std_msgs/msg/Header")(stamp=time, frame_id=frame, **extra)

    def write(self, topic: str, msgtype: str, msg, stamp: float):
        if topic not in self.conns:
            self.conns[topic] = self.writer.add_connection(topic, msgtype, typestore=self.ts)
        raw = self.ts.serialize_ros1(msg, msgtype) if self.ros1 else self.ts.serialize_cdr(msg, msgtype)
        self.writer.write(self.conns[topic], int(stamp * 1e9), raw)

    def image(self, depth: np.ndarray, stamp: float, frame: str = "camera_optical", encoding="16UC1"):
        data = np.frombuffer(depth.tobytes(), np.uint8)
        h, w = depth.shape
        return self.t("sensor_msgs/msg/Image")(header=self.header(stamp, frame), height=h, width=w,
                                               encoding=encoding, is_bigendian=0, step=w * depth.itemsize, data=data)

    def info(self, K: np.ndarray, w: int, h: int, stamp: float, distortion=(0.0,) * 5):
        roi = self.t("sensor_msgs/msg/RegionOfInterest")(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
        P = np.zeros((3, 4))
        P[:, :3] = K
        arrays = dict(zip("dkrp", (np.array(distortion, float), K.reshape(-1).astype(float), np.eye(3).reshape(-1),
                                    P.reshape(-1)), strict=True))
        if self.ros1:
            arrays = {k.upper(): v for k, v in arrays.items()}
        return self.t("sensor_msgs/msg/CameraInfo")(header=self.header(stamp, "camera_optical"), height=h, width=w,
                                                    distortion_model="plumb_bob", binning_x=0, binning_y=0, roi=roi,
                                                    **arrays)

    def cloud(self, points: np.ndarray, stamp: float, frame: str = "camera_optical"):
        """An unorganised ``PointCloud2`` of ``(P, 3)`` float32 x, y, z."""
        pts = np.ascontiguousarray(points, dtype="<f4")
        field = self.t("sensor_msgs/msg/PointField")
        fields = [field(name=n, offset=4 * k, datatype=7, count=1) for k, n in enumerate("xyz")]
        return self.t("sensor_msgs/msg/PointCloud2")(
            header=self.header(stamp, frame), height=1, width=len(pts), fields=fields, is_bigendian=False,
            point_step=12, row_step=12 * len(pts), data=np.frombuffer(pts.tobytes(), np.uint8), is_dense=True)

    def tf(self, parent: str, child: str, T: np.ndarray, stamp: float):
        q = Rotation.from_matrix(T[:3, :3]).as_quat()
        vec = self.t("geometry_msgs/msg/Vector3")(x=T[0, 3], y=T[1, 3], z=T[2, 3])
        quat = self.t("geometry_msgs/msg/Quaternion")(x=q[0], y=q[1], z=q[2], w=q[3])
        ts = self.t("geometry_msgs/msg/TransformStamped")(
            header=self.header(stamp, parent), child_frame_id=child,
            transform=self.t("geometry_msgs/msg/Transform")(translation=vec, rotation=quat))
        return self.t("tf2_msgs/msg/TFMessage")(transforms=[ts])

    def close(self):
        self.writer.close()


def write_bag(rec: Recording | PointClip, path: Path, ros1: bool | None = None) -> Path:
    """``rec`` as a ROS bag at ``path``: ROS 1 where ``ros1`` (default: the name ends in ``.bag``), else a ROS 2
    bag directory. An existing ``path`` is refused (a bag is never overwritten)."""
    path = Path(path)
    ros1 = path.suffix == ".bag" if ros1 is None else ros1
    if path.exists():
        raise ValueError(f"{path} exists; expected a new name for the bag")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.partial")
    if tmp.is_dir():  # a killed earlier write
        shutil.rmtree(tmp)
    tmp.unlink(missing_ok=True)
    try:
        bag = BagWriter(tmp, ros1)
    except ImportError as err:
        raise ValueError(f"{path}: writing a ROS bag needs the rosbags package: pip install 'tsgrasp[ros]'") from err
    try:
        for i, (T, stamp) in enumerate(zip(rec.T_world_cams, rec.stamps, strict=True)):
            bag.write("/tf", "tf2_msgs/msg/TFMessage", bag.tf(WORLD_FRAME, CAMERA_FRAME, T, float(stamp)), stamp)
            if isinstance(rec, PointClip):
                bag.write(CLOUD_TOPIC, "sensor_msgs/msg/PointCloud2", bag.cloud(rec.points[i], float(stamp)), stamp)
                continue
            mm = np.round(rec.depth[i] * (rec.depth_unit / 1e-3))
            mm = np.where(mm <= np.iinfo(np.uint16).max, mm, 0).astype(np.uint16)  # beyond 65.5 m: no return
            h, w = mm.shape
            bag.write(DEPTH_TOPIC, "sensor_msgs/msg/Image", bag.image(mm, float(stamp)), stamp)
            bag.write(INFO_TOPIC, "sensor_msgs/msg/CameraInfo", bag.info(rec.K, w, h, float(stamp)), stamp)
    finally:
        bag.close()
    os.replace(tmp, path)
    return path
