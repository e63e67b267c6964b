"""Clips written as ROS bags, for RViz, Foxglove or a ROS pipeline under test (``tsgrasp export --out clip.bag``
for ROS 1, ``--ros2-bag`` for a ROS 2 bag directory; extra ``[ros]``).

A depth clip becomes ``/camera/depth/image_rect_raw`` (16UC1 millimetres, REP 118: finer depth units are rounded
to the millimetre), ``/camera/depth/camera_info`` and ``/tf`` (``world`` -> ``camera_optical`` at each frame's
stamp); a point clip ``/camera/depth/points`` (``PointCloud2``, x y z float32) and ``/tf``. ``tsgrasp stream``
reads them back (``stream.rosbag``). Written under a temporary name, then renamed.

With the grasps of a stream (``tsgrasp stream CLIP --out grasps.bag``), each pushed frame's stamp also carries,
in the ``world`` frame: ``/tsgrasp/grasps`` (``geometry_msgs/PoseArray``, the gripper frames of
``geometry.gripper``: z approach, x closing, most confident first), ``/tsgrasp/grasp_scores``
(``std_msgs/Float32MultiArray``, one ``[width_m, confidence]`` row per pose) and ``/tsgrasp/grasp_markers``
(``visualization_msgs/MarkerArray``: a delete-all, then the grasps as Panda wireframes coloured by confidence,
viridis from 0 to 1), so the clip and what the model made of it play back together.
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
GRASPS_TOPIC, SCORES_TOPIC, MARKERS_TOPIC = "/tsgrasp/grasps", "/tsgrasp/grasp_scores", "/tsgrasp/grasp_markers"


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

    def quaternion(self, R: np.ndarray):
        q = Rotation.from_matrix(R).as_quat()
        return self.t("geometry_msgs/msg/Quaternion")(x=q[0], y=q[1], z=q[2], w=q[3])

    def tf(self, parent: str, child: str, T: np.ndarray, stamp: float):
        vec = self.t("geometry_msgs/msg/Vector3")(x=T[0, 3], y=T[1, 3], z=T[2, 3])
        ts = self.t("geometry_msgs/msg/TransformStamped")(
            header=self.header(stamp, parent), child_frame_id=child,
            transform=self.t("geometry_msgs/msg/Transform")(translation=vec, rotation=self.quaternion(T[:3, :3])))
        return self.t("tf2_msgs/msg/TFMessage")(transforms=[ts])

    def pose(self, T: np.ndarray):
        point = self.t("geometry_msgs/msg/Point")(x=T[0, 3], y=T[1, 3], z=T[2, 3])
        return self.t("geometry_msgs/msg/Pose")(position=point, orientation=self.quaternion(T[:3, :3]))

    def pose_array(self, T_frame_grasps: np.ndarray, stamp: float, frame: str):
        """``(M, 4, 4)`` poses as one ``PoseArray``."""
        return self.t("geometry_msgs/msg/PoseArray")(header=self.header(stamp, frame),
                                                     poses=[self.pose(T) for T in T_frame_grasps])

    def rows(self, values: np.ndarray, labels: tuple[str, str]):
        """An ``(M, K)`` array as a ``Float32MultiArray`` (row-major, its two dimensions named ``labels``)."""
        m, k = values.shape
        dim = self.t("std_msgs/msg/MultiArrayDimension")
        layout = self.t("std_msgs/msg/MultiArrayLayout")(
            dim=[dim(label=labels[0], size=m, stride=m * k), dim(label=labels[1], size=k, stride=k)], data_offset=0)
        return self.t("std_msgs/msg/Float32MultiArray")(layout=layout, data=values.astype(np.float32).reshape(-1))

    def grasp_markers(self, T_frame_grasps: np.ndarray, widths: np.ndarray, confidences: np.ndarray, stamp: float,
                      frame: str):
        """A delete-all, then (with any grasps) one ``LINE_LIST`` of Panda wireframes coloured by confidence."""
        from matplotlib import colormaps

        from ..viz import gripper_wireframe

        Marker, rgba = self.t("visualization_msgs/msg/Marker"), self.t("std_msgs/msg/ColorRGBA")
        vec3 = self.t("geometry_msgs/msg/Vector3")

        def marker(action: int, kind: int, points=(), colors=()):
            extra = {} if self.ros1 else dict(  # ROS 2's textures and mesh files, unused
                texture_resource="", uv_coordinates=[],
                texture=self.t("sensor_msgs/msg/CompressedImage")(header=self.header(stamp, frame), format="",
                                                                  data=np.zeros(0, np.uint8)),
                mesh_file=self.t("visualization_msgs/msg/MeshFile")(filename="", data=np.zeros(0, np.uint8)))
            return Marker(header=self.header(stamp, frame), ns="tsgrasp", id=0, type=kind, action=action,
                          pose=self.pose(np.eye(4)), scale=vec3(x=0.002, y=0.0, z=0.0),
                          color=rgba(r=1.0, g=1.0, b=1.0, a=1.0), lifetime=self.t("builtin_interfaces/msg/Duration")(
                              sec=0, nanosec=0), frame_locked=False, points=list(points), colors=list(colors),
                          text="", mesh_resource="", mesh_use_embedded_materials=False, **extra)

        markers = [marker(Marker.DELETEALL, Marker.LINE_LIST)]
        if len(T_frame_grasps):
            ends = gripper_wireframe(T_frame_grasps, widths).reshape(len(T_frame_grasps), -1, 3)
            shades = colormaps["viridis"](np.clip(confidences, 0, 1))
            point = self.t("geometry_msgs/msg/Point")
            markers.append(marker(Marker.ADD, Marker.LINE_LIST,
                                  [point(x=p[0], y=p[1], z=p[2]) for p in ends.reshape(-1, 3)],
                                  [rgba(r=c[0], g=c[1], b=c[2], a=1.0) for c in shades for _ in range(ends.shape[1])]))
        return self.t("visualization_msgs/msg/MarkerArray")(markers=markers)

    def grasps(self, res, stamp: float) -> None:
        """One push's :class:`~tsgrasp.stream.detector.Grasps` on the three grasp topics, in the world frame."""
        self.write(GRASPS_TOPIC, "geometry_msgs/msg/PoseArray", self.pose_array(res.poses_world, stamp, WORLD_FRAME),
                   stamp)
        scores = np.stack([np.asarray(res.widths, float), np.asarray(res.confidences, float)], -1).reshape(-1, 2)
        self.write(SCORES_TOPIC, "std_msgs/msg/Float32MultiArray", self.rows(scores, ("grasp", "width_confidence")),
                   stamp)
        self.write(MARKERS_TOPIC, "visualization_msgs/msg/MarkerArray",
                   self.grasp_markers(res.poses_world, res.widths, res.confidences, stamp, WORLD_FRAME), stamp)

    def close(self):
        self.writer.close()


def check_new_bag(path: Path) -> Path:
    """Refuse an existing bag name before any work (a bag is never overwritten). Raises ``ValueError``."""
    if Path(path).exists():
        raise ValueError(f"{path} exists; expected a new name for the bag")
    return Path(path)


def write_bag(rec: Recording | PointClip, path: Path, ros1: bool | None = None, grasps: list | None = None) -> Path:
    """``rec`` as a ROS bag at ``path``: ROS 1 where ``ros1`` (default: the name ends in ``.bag``), else a ROS 2
    bag directory; with ``grasps`` (a stream's :class:`~tsgrasp.stream.detector.Grasps`, matched to frames by
    stamp: a real-time replay pushes only some) each pushed frame's grasps beside it. An existing ``path`` is
    refused (a bag is never overwritten)."""
    path = check_new_bag(path)
    ros1 = path.suffix == ".bag" if ros1 is None else ros1
    by_stamp = {float(r.stamp): r for r in grasps or ()}
    unmatched = set(by_stamp) - {float(s) for s in rec.stamps}
    if unmatched:
        raise ValueError(f"grasps at stamps {sorted(unmatched)[:3]} match no frame of the clip; expected the grasps "
                         "of a stream of this clip")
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
            if float(stamp) in by_stamp:
                bag.grasps(by_stamp[float(stamp)], float(stamp))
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
