"""``tsgrasp export``: a generated trajectory written as a recorded clip (PNG directory, ``.npz``, PLY point clip
or ROS bag) for ``tsgrasp stream``, or any recording it reads converted into another of those forms."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from .clouds import PointClip
from .recording import Recording
from .rosbag import BagConfig
from .tum import TumConfig


@dataclass(frozen=True)
class ExportConfig:
    """Export a generated trajectory as a recorded clip (PNG directory or .npz; --points: PLY point clouds) for
    `tsgrasp stream`, or convert a recording (a ROS bag, an .npz, a float-depth clip) into one."""

    data: Path
    """Data set directory from `tsgrasp generate`, or any recording `tsgrasp stream` reads (clip directory, .npz,
    ROS bag, TUM RGB-D sequence: --bag.* / --tum.* as there) to write in another form."""
    out: Path
    """Output: a directory name, or a file ending in .npz."""
    index: int = 0
    """Which trajectory of the split (data sets only)."""
    split: Literal["train", "val", "test"] = "test"
    """Split the trajectory is taken from (data sets only)."""
    points: bool = False
    """Write a point-cloud clip instead (``points/*.ply`` in each camera's frame, metres), as a stereo or lidar
    pipeline would deliver it; `tsgrasp stream` reads both kinds."""
    ros2_bag: bool = False
    """Write a ROS 2 bag directory at --out (stream.bagout; an --out ending in .bag writes a ROS 1 bag): depth in
    millimetres, camera info and /tf, or with --points the clouds as PointCloud2."""
    bag: BagConfig = BagConfig()
    tum: TumConfig = TumConfig()

    def __post_init__(self) -> None:
        if self.points and self.out.suffix == ".npz":
            raise ValueError(f"--out {self.out}: a point-cloud clip is a directory of PLY files; drop the .npz")
        if self.ros2_bag and self.out.suffix in (".bag", ".npz"):
            raise ValueError(f"--out {self.out}: a ROS 2 bag is a directory; name it without {self.out.suffix} (a name "
                             "ending in .bag without --ros2-bag writes a ROS 1 bag)")


def write_export(rec: Recording | PointClip, cfg: ExportConfig) -> Path:
    """``rec`` in the form ``cfg`` asks for: a ROS bag (``--ros2-bag`` or a ``.bag`` name, ``stream.bagout``), a
    point clip (``--points``) or a depth clip (PNG directory or ``.npz``)."""
    from .bagout import write_bag
    from .clouds import write_point_clip
    from .recording import write_recording

    if cfg.points and not isinstance(rec, PointClip):
        rec = PointClip.from_recording(rec)
    if cfg.ros2_bag or cfg.out.suffix == ".bag":
        return write_bag(rec, cfg.out, ros1=not cfg.ros2_bag)
    return write_point_clip(rec, cfg.out) if cfg.points else write_recording(rec, cfg.out)


def export_source(cfg: ExportConfig) -> Recording | PointClip:
    """The trajectory or recording ``cfg.data`` names, as the clip to write."""
    from .recording import read_recording, recording_from_dataset

    if (cfg.data / "meta.json").is_file() and (cfg.data / "shards").is_dir():
        if not (cfg.bag.is_default() and cfg.tum.is_default()):
            raise ValueError(f"--bag.* / --tum.* options apply to ROS bags / TUM sequences; {cfg.data} is a generated "
                             "data set")
        return recording_from_dataset(cfg.data, cfg.index, cfg.split)
    marks = ("meta.json", "cameras.json", "metadata.yaml", "depth.txt")
    if cfg.data.is_dir() and not any((cfg.data / f).is_file() for f in marks):
        raise ValueError(f"--data {cfg.data}: expected a data set (meta.json and shards/ from `tsgrasp generate`) or a "
                         "recording (cameras.json, a ROS 2 bag's metadata.yaml, a TUM sequence's depth.txt); it holds "
                         "none of them")
    if (cfg.index, cfg.split) != (0, "test"):
        raise ValueError(f"--index / --split choose a trajectory of a generated data set; {cfg.data} is a recording")
    rec = read_recording(cfg.data, cfg.bag, cfg.tum)
    if isinstance(rec, PointClip) and not cfg.points:
        raise ValueError(f"{cfg.data} is a point-cloud clip; it has no depth images to write (add --points)")
    return rec
