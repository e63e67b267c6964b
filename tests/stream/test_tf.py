"""The TF tree of a bag: lookups between connected frames, interpolation between samples."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from tsgrasp.stream.tf import TfTree


class Sample:
    """A geometry_msgs/TransformStamped look-alike: ``T`` is the child's pose in ``parent`` at ``stamp``."""

    def __init__(self, parent: str, child: str, T: np.ndarray, stamp: float):
        def ns(**kw):
            return type("N", (), kw)()

        q, p = Rotation.from_matrix(T[:3, :3]).as_quat(), T[:3, 3]
        self.header = ns(frame_id=parent, stamp=ns(sec=int(stamp), nanosec=round((stamp % 1) * 1e9)))
        self.child_frame_id = child
        self.transform = ns(rotation=ns(**dict(zip("xyzw", q, strict=True))),
                            translation=ns(**dict(zip("xyz", p, strict=True))))


def random_pose(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=seed).as_matrix()
    T[:3, 3] = rng.uniform(-1, 1, 3)
    return T


def test_slerp_between_turning_samples():
    tree = TfTree()
    a, b = np.eye(4), np.eye(4)
    b[:3, :3] = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    b[:3, 3] = [1.0, 2.0, 0.0]
    tree.add(Sample("world", "cam", a, 10.0))
    tree.add(Sample("world", "cam", b, 11.0))
    mid = tree.lookup("world", "cam", 10.5, 0.0)
    np.testing.assert_allclose(mid[:3, 3], [0.5, 1.0, 0.0])
    np.testing.assert_allclose(Rotation.from_matrix(mid[:3, :3]).as_euler("xyz", degrees=True), [0, 0, 45],
                               atol=1e-9)
    assert tree.lookup("world", "cam", 11.2, 0.1) is None
    np.testing.assert_allclose(tree.lookup("world", "cam", 11.05, 0.1), b)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10**6), st.sampled_from(["map", "base", "arm", "cam", "other"]),
       st.sampled_from(["map", "base", "arm", "cam", "other"]))
def test_lookups_compose_and_invert(seed, a, b):
    """map <- base <- arm <- cam and map <- other: T_a_b @ T_b_map equals T_a_map, T_b_a inverts T_a_b."""
    tree = TfTree()
    for i, (parent, child) in enumerate((("map", "base"), ("base", "arm"), ("arm", "cam"), ("map", "other"))):
        tree.add(Sample(parent, child, random_pose(seed + i), 0.0))
    T_a_b, T_b_a = tree.lookup(a, b, 0.0, 0.0), tree.lookup(b, a, 0.0, 0.0)
    np.testing.assert_allclose(T_a_b @ T_b_a, np.eye(4), atol=1e-9)
    np.testing.assert_allclose(T_a_b @ tree.lookup(b, "map", 0.0, 0.0), tree.lookup(a, "map", 0.0, 0.0), atol=1e-9)


def test_disconnected_trees_have_no_pose():
    tree = TfTree()
    tree.add(Sample("map", "cam", np.eye(4), 0.0))
    tree.add(Sample("odom", "base", np.eye(4), 0.0))
    assert tree.lookup("map", "base", 0.0, 0.0) is None
    assert "is not connected to world frame odom" in tree.explain("odom", "cam")
