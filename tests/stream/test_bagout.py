"""A stream's grasps written into a ROS bag beside its clip (stream.bagout), read back with rosbags' own reader."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tsgrasp.geometry import PinholeCamera, look_at
from tsgrasp.stream import Recording, read_recording
from tsgrasp.stream.bagout import GRASPS_TOPIC, MARKERS_TOPIC, SCORES_TOPIC, write_bag
from tsgrasp.stream.detector import Grasps

rosbags = pytest.importorskip("rosbags")


def make_rec(n: int = 3) -> Recording:
    cam = PinholeCamera.from_fov(32, 24, 45.0)
    depth = np.random.default_rng(0).uniform(0.5, 2.0, (n, 24, 32)).astype(np.float32)
    poses = np.stack([look_at([1.0, 0.1 * i, 1.0], [0, 0, 0]) for i in range(n)])
    return Recording.from_metres(depth, cam.K, poses, stamps=50.0 + 0.1 * np.arange(n))


def make_grasps(stamp: float, m: int, seed: int) -> Grasps:
    rng = np.random.default_rng(seed)
    poses = np.repeat(np.eye(4)[None], m, 0)
    poses[:, :3, :3] = Rotation.random(m, random_state=seed).as_matrix()
    poses[:, :3, 3] = rng.uniform(-0.3, 0.3, (m, 3))
    return Grasps(poses_cam=poses, poses_world=poses, widths=rng.uniform(0.01, 0.08, m),
                  confidences=np.sort(rng.uniform(0.5, 1.0, m))[::-1], contacts_cam=poses[:, :3, 3], stamp=stamp,
                  frames_fused=1, timings={})


def read_topics(path) -> dict[str, list]:
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    out: dict[str, list] = {}
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        for conn, t_ns, raw in reader.messages():
            out.setdefault(conn.topic, []).append((t_ns, reader.deserialize(raw, conn.msgtype)))
    return out


def pose_matrix(pose) -> np.ndarray:
    T = np.eye(4)
    q = pose.orientation
    T[:3, :3] = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
    T[:3, 3] = pose.position.x, pose.position.y, pose.position.z
    return T


@pytest.mark.parametrize("name", ["grasps.bag", "grasps"])
def test_grasps_play_back_beside_their_frames(tmp_path, name):
    rec = make_rec()
    # as a real-time replay leaves it: frame 1 never pushed, frame 2 pushed with nothing above the threshold
    results = [make_grasps(float(rec.stamps[0]), 4, 0), make_grasps(float(rec.stamps[2]), 0, 2)]
    path = write_bag(rec, tmp_path / name, grasps=results)
    topics = read_topics(path)
    stamps_ns = [int(s * 1e9) for s in rec.stamps]
    for topic in (GRASPS_TOPIC, SCORES_TOPIC, MARKERS_TOPIC):
        assert [t for t, _ in topics[topic]] == [stamps_ns[0], stamps_ns[2]], topic

    (_, poses), (_, none) = topics[GRASPS_TOPIC]
    assert poses.header.frame_id == "world" and len(poses.poses) == 4 and len(none.poses) == 0
    np.testing.assert_allclose([pose_matrix(p) for p in poses.poses], results[0].poses_world, atol=1e-6)

    (_, scores), (_, empty) = topics[SCORES_TOPIC]
    assert [(d.label, d.size) for d in scores.layout.dim] == [("grasp", 4), ("width_confidence", 2)]
    rows = np.asarray(scores.data).reshape(4, 2)
    np.testing.assert_allclose(rows, np.stack([results[0].widths, results[0].confidences], -1), rtol=1e-6)
    assert len(empty.data) == 0

    (_, drawn), (_, cleared) = topics[MARKERS_TOPIC]
    clear, lines = drawn.markers
    assert clear.action == clear.DELETEALL and lines.type == lines.LINE_LIST and lines.action == lines.ADD
    assert len(lines.points) == len(lines.colors) == 4 * 8  # four segments per fork, two ends each
    tips = np.array([[p.x, p.y, p.z] for p in lines.points]).reshape(4, 8, 3)[:, 7]  # the second finger's tip
    T, w = results[0].poses_world, results[0].widths
    want = np.einsum("mij,mj->mi", T[:, :3, :3], np.stack([w / 2, 0 * w, 0 * w + 0.1034], -1)) + T[:, :3, 3]
    np.testing.assert_allclose(tips, want, atol=1e-6)
    greens = np.array([c.g for c in lines.colors]).reshape(4, 8)
    assert np.all(np.diff(greens[:, 0]) <= 1e-9)  # viridis: less green as confidence falls (sorted descending)
    assert [m.action for m in cleared.markers] == [clear.DELETEALL]

    back = read_recording(path)  # the grasp topics do not confuse the clip's reader
    np.testing.assert_allclose(back.T_world_cams, rec.T_world_cams, atol=1e-9)
    assert len(back) == len(rec)


def test_grasps_of_another_clip_are_refused(tmp_path):
    rec = make_rec()
    with pytest.raises(ValueError, match="match no frame of the clip"):
        write_bag(rec, tmp_path / "g.bag", grasps=[make_grasps(7.0, 2, 0)])
    assert not list(tmp_path.iterdir())
