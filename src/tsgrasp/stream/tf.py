"""A ROS TF tree read from a bag's ``/tf`` and ``/tf_static``: each child frame's parent and its pose there, fixed
or sampled over time, looked up between any two connected frames at a stamp (moving links interpolated: linear
translation, slerp)."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from scipy.spatial.transform import Rotation, Slerp


def ros_seconds(stamp) -> float:
    """A ``builtin_interfaces/Time`` (``sec``, ``nanosec``) in seconds."""
    return stamp.sec + 1e-9 * stamp.nanosec


class TfTree:
    """Every link of ``/tf`` and ``/tf_static``: a child frame's parent and its pose there, fixed or sampled."""

    def __init__(self) -> None:
        self.parent: dict[str, str] = {}
        self.samples: dict[str, list[tuple[float, np.ndarray, np.ndarray]]] = {}
        self.interp: dict[str, tuple[np.ndarray, Slerp | None, np.ndarray, Rotation]] = {}

    @classmethod
    def from_messages(cls, messages: Iterable) -> TfTree:
        tree = cls()
        for msg in messages:
            for t in msg.transforms:
                tree.add(t)
        return tree

    def add(self, t) -> None:
        """One ``geometry_msgs/TransformStamped``."""
        r, p = t.transform.rotation, t.transform.translation
        self.add_sample(t.header.frame_id.lstrip("/"), t.child_frame_id.lstrip("/"),
                        ros_seconds(t.header.stamp), (r.x, r.y, r.z, r.w), (p.x, p.y, p.z))

    def add_sample(self, parent: str, child: str, stamp: float, quat_xyzw, translation) -> None:
        """``child``'s pose in ``parent`` at ``stamp`` (seconds): a unit quaternion and a translation."""
        if self.parent.setdefault(child, parent) != parent:
            raise ValueError(f"TF frame {child} has two parents, {self.parent[child]} and {parent}")
        self.samples.setdefault(child, []).append((stamp, np.asarray(quat_xyzw, float), np.asarray(translation, float)))
        self.interp.pop(child, None)

    def chain(self, frame: str) -> list[str]:
        """``frame`` and its ancestors up to its root."""
        out = [frame]
        while out[-1] in self.parent and len(out) <= len(self.parent):
            out.append(self.parent[out[-1]])
        return out

    def root(self, frame: str) -> str:
        return self.chain(frame)[-1]

    def lookup(self, world: str, frame: str, stamp: float, tolerance: float) -> np.ndarray | None:
        """``T_world_frame`` at ``stamp``, or None where a moving link has no sample near enough."""
        if world == frame:
            return np.eye(4)
        up, down = self.chain(frame), self.chain(world)
        if up[-1] != down[-1]:
            return None
        T_root_frame, T_root_world = (self.to_root(c, stamp, tolerance) for c in (up, down))
        if T_root_frame is None or T_root_world is None:
            return None
        return np.linalg.inv(T_root_world) @ T_root_frame

    def to_root(self, chain: list[str], stamp: float, tolerance: float) -> np.ndarray | None:
        T = np.eye(4)
        for child in chain[:-1]:
            link = self.link(child, stamp, tolerance)
            if link is None:
                return None
            T = link @ T
        return T

    def link(self, child: str, stamp: float, tolerance: float) -> np.ndarray | None:
        """``T_parent_child`` at ``stamp``: a link sampled once (``/tf_static``, or a fixed link) holds always."""
        if child not in self.interp:
            samples = sorted(self.samples[child], key=lambda s: s[0])
            times = np.array([s[0] for s in samples])
            rots = Rotation.from_quat(np.stack([s[1] for s in samples]))
            slerp = Slerp(times, rots) if len(times) > 1 and np.all(np.diff(times) > 0) else None
            self.interp[child] = (times, slerp, np.stack([s[2] for s in samples]), rots)
        times, slerp, trans, rots = self.interp[child]
        if len(times) == 1:
            return pose(rots[0], trans[0])
        if stamp < times[0] - tolerance or stamp > times[-1] + tolerance:
            return None
        t = float(np.clip(stamp, times[0], times[-1]))
        if slerp is None:  # repeated stamps: the nearest sample
            i = int(np.argmin(np.abs(times - t)))
            return pose(rots[i], trans[i])
        position = np.array([np.interp(t, times, trans[:, k]) for k in range(3)])
        return pose(slerp([t])[0], position)

    def explain(self, world: str, frame: str) -> str:
        up, down = self.chain(frame), self.chain(world)
        still = f"for a camera that never moves set --bag.world-frame {frame}"
        if not self.parent:
            return f"the bag has no /tf or /tf_static transforms ({still})"
        if frame not in self.parent:
            return f"frame {frame} is in no /tf or /tf_static transform ({still})"
        if up[-1] != down[-1]:
            return f"frame {frame} (chain {' -> '.join(up)}) is not connected to world frame {world} in TF"
        return f"the TF samples from {frame} to {world} never cover the messages' stamps"


def pose(rotation: Rotation, translation: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rotation.as_matrix()
    T[:3, 3] = translation
    return T
