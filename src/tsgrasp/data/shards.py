"""Shard files: HDF5, one group per scene, one subgroup per rendered trajectory.

``shard-NNNNN.h5``::

    attrs: format = "tsgrasp-shard", version = 1
    scene_000123/               attrs: index, split, scene_type (table | bin | pile)
        object_ids (K,) str, T_world_objs (K, 4, 4)
        grasps (W, 4, 4) T_world_grasp of positive, collision-free grasps; contacts (W, 2, 3); grasp_object (W,)
        bin/ (bin scenes)       attrs: inner (3,) length, width, height; wall; T_world_bin (4, 4)
        traj_0/                 attrs: trajectory (orbit | wrist)
            depth (T, H, W) uint16 in 0.1 mm (0 = no return); T_world_cams (T, 4, 4); K (3, 3)

Shards written before scene types existed have no ``scene_type`` or ``trajectory``: they are table scenes
seen along orbits, and read as such.

Depth is stored as integers of 0.1 mm, never float16 (whose step is 1 mm at 1 m and 2 mm past 2 m).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from ..atomic import atomic_path
from ..geometry import depth_from_uint16, depth_to_uint16
from .scenes import Scene

DEPTH_UNIT = 1e-4  # metres per count
FORMAT = "tsgrasp-shard"


@dataclass
class TrajectoryRecord:
    depth: np.ndarray  # (T, H, W) float metres
    T_world_cams: np.ndarray  # (T, 4, 4)
    K: np.ndarray  # (3, 3)
    kind: str = "orbit"  # how the camera moved (mix.TRAJECTORY_KINDS)


@dataclass
class SceneRecord:
    index: int
    split: str
    scene: Scene
    trajectories: list[TrajectoryRecord]


def write_shard(path: Path, records: list[SceneRecord]) -> None:
    """Write scenes to ``path`` under a temporary name, then rename: no partial shard looks complete."""
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as f:
        f.attrs["format"] = FORMAT
        f.attrs["version"] = 1
        for rec in records:
            g = f.create_group(f"scene_{rec.index:06d}")
            g.attrs["index"] = rec.index
            g.attrs["split"] = rec.split
            s = rec.scene
            g.attrs["scene_type"] = s.scene_type
            if s.bin is not None:
                b = g.create_group("bin")
                b.attrs["inner"], b.attrs["wall"], b.attrs["T_world_bin"] = s.bin.inner, s.bin.wall, s.bin.T_world_bin
            g["object_ids"] = np.array(s.object_ids, dtype=h5py.string_dtype())
            g["T_world_objs"] = s.T_world_objs.reshape(-1, 4, 4)
            g["grasps"] = s.grasps.astype(np.float32)
            g["contacts"] = s.contacts.astype(np.float32)
            g["grasp_object"] = s.grasp_object.astype(np.int32)
            for j, tr in enumerate(rec.trajectories):
                t = g.create_group(f"traj_{j}")
                t.attrs["trajectory"] = tr.kind
                t.create_dataset("depth", data=depth_to_uint16(tr.depth, DEPTH_UNIT), compression="gzip",
                                 compression_opts=1, chunks=(1, *tr.depth.shape[1:]))
                t["T_world_cams"] = tr.T_world_cams
                t["K"] = tr.K


def data_set_shards(root: Path) -> list[Path]:
    """The shard files of data set ``root``, sorted; a clear error where ``root`` is missing, holds none, or is
    the ``shards/`` folder itself."""
    root = Path(root)
    shards = sorted((root / "shards").glob("shard-*.h5"))
    if not shards:
        found = "no such directory" if not root.is_dir() else "no shards"
        hint = f" ({root} is a shards folder: pass its parent)" if root.name == "shards" else ""
        raise ValueError(f"{root}: expected a data set (shards/shard-*.h5, written by `tsgrasp generate --out "
                         f"{root}`), found {found}{hint}")
    return shards


REMAKE_SHARD = " (a generated shard can be deleted and remade by re-running `tsgrasp generate`)"


def open_h5(path: Path, what: str = f"a {FORMAT} file", remedy: str = REMAKE_SHARD) -> h5py.File:
    """``h5py.File(path, "r")``; a file h5py cannot open (not HDF5, truncated) raises ``ValueError`` naming it,
    with ``remedy`` (the default suits files tsgrasp generated) after the cause."""
    try:
        return h5py.File(path, "r")
    except OSError as err:
        raise ValueError(f"{path}: expected {what} (HDF5) but cannot open it ({err}); the file is corrupt or "
                         f"truncated{remedy}") from err


def list_examples(path: Path, split: str | None, with_tags: bool = False) -> list[tuple]:
    """``(scene key, trajectory key, n_frames)`` of every trajectory in a shard (optionally one split), plus
    its :func:`tags` with ``with_tags``."""
    out = []
    with open_h5(path) as f:
        if f.attrs.get("format") != FORMAT:
            raise ValueError(f"{path}: expected a {FORMAT} file, got format={f.attrs.get('format')!r}")
        try:
            for key in sorted(f):
                g = f[key]
                if split is not None and g.attrs["split"] != split:
                    continue
                for tkey in sorted(k for k in g if k.startswith("traj_")):
                    row = (key, tkey, int(g[tkey]["depth"].shape[0]))
                    out.append((*row, tags(g, tkey)) if with_tags else row)
        except (KeyError, OSError) as err:
            raise ValueError(f"{path}: expected scene groups with a split attribute and traj_*/depth datasets; "
                             f"reading {key} failed ({err})") from err
    return out


def tags(g: h5py.Group, traj_key: str) -> dict[str, str]:
    """What kind of example a trajectory of scene group ``g`` is: split, scene type and trajectory kind."""
    return {"split": str(g.attrs["split"]), "scene_type": str(g.attrs.get("scene_type", "table")),
            "trajectory": str(g[traj_key].attrs.get("trajectory", "orbit"))}


def read_bin(g: h5py.Group):
    """The bin of a scene group (``layouts.Bin``), or ``None`` for a scene without one."""
    if "bin" not in g:
        return None
    from .layouts import Bin

    a = g["bin"].attrs
    return Bin(np.asarray(a["inner"], dtype=np.float64), float(a["wall"]), np.asarray(a["T_world_bin"]))


def read_scene_objects(g: h5py.Group) -> dict:
    """A stored scene's ``object_ids`` (str) and ``T_world_objs (K, 4, 4)``, without any frame data."""
    return {"object_ids": [s.decode() if isinstance(s, bytes) else s for s in g["object_ids"][()]],
            "T_world_objs": np.asarray(g["T_world_objs"])}


def read_trajectory(f: h5py.File, scene_key: str, traj_key: str, frames: slice) -> dict[str, np.ndarray]:
    """One trajectory's frames and its scene's grasps, as float arrays in metres (plus its tags and bin)."""
    try:
        g = f[scene_key]
        t = g[traj_key]
        return {
            **tags(g, traj_key),
            "bin": read_bin(g),
            "depth": depth_from_uint16(t["depth"][frames], DEPTH_UNIT),
            "T_world_cams": np.asarray(t["T_world_cams"][frames], dtype=np.float64),
            "K": np.asarray(t["K"]),
            "grasps": np.asarray(g["grasps"], dtype=np.float64),
            "contacts": np.asarray(g["contacts"], dtype=np.float64),
            **read_scene_objects(g),
        }
    except (KeyError, OSError) as err:  # h5py: "filter returned failure", missing datasets
        raise ValueError(f"{f.filename}: cannot read {scene_key}/{traj_key} ({err}); the shard is corrupt or not "
                         f"a {FORMAT} file") from err
