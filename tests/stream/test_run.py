import numpy as np
import pytest

from tsgrasp.stream import DetectorConfig, GraspDetector, Recording, read_recording, write_recording
from tsgrasp.stream.run import replay_at_rate, save_results, stream_recording

from .test_detector import ALL, CAM, clip, tiny_model


def test_a_clip_streams_in_its_own_depth_unit(tmp_path):
    """`tsgrasp stream` read 0.1 mm clips as millimetres (10x too far: no grasps)."""
    depths, poses = clip(3)
    mm = np.round(np.stack(depths), 3)  # exact in both units
    results = {}
    for unit in (1e-3, 1e-4):
        rec = read_recording(write_recording(Recording.from_metres(mm, CAM.K, np.stack(poses), depth_unit=unit),
                                             tmp_path / f"clip-{unit}"))
        det = GraspDetector(tiny_model(4), DetectorConfig(selection=ALL), keep_dense=True)  # depth_unit 1e-3
        results[unit] = stream_recording(det, rec)
    for a, b in zip(results[1e-3], results[1e-4], strict=True):
        assert len(a.all_points_cam) == len(b.all_points_cam) > 0
        np.testing.assert_allclose(a.all_points_cam, b.all_points_cam, atol=1e-5)


def test_save_results_creates_parent_directories(tmp_path):
    depths, poses = clip(1)
    det = GraspDetector(tiny_model(1), DetectorConfig(selection=ALL))
    res = [det.push(depths[0], CAM.K, poses[0], 0.0)]
    path = save_results(res, tmp_path / "no" / "such" / "dir" / "g.npz")
    assert len(np.load(path)["stamps"]) == 1
    np.testing.assert_allclose(np.load(path)["support_planes_world"], [[0, 0, 1, 0]], atol=1e-3)  # the clip's table
    assert np.load(save_results([], tmp_path / "empty.npz"))["support_planes_world"].shape == (0, 4)


def test_save_results_writes_exactly_the_name_given_and_leaves_no_temp_file(tmp_path):
    """np.savez appends .npz to a bare name, so `--out grasps` streamed the whole clip, then failed on the rename."""
    for name in ("grasps", "grasps.h5"):
        assert save_results([], tmp_path / name) == tmp_path / name
        assert np.load(tmp_path / name)["frame"].shape == (0,)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["grasps", "grasps.h5"]


def test_json_results_hold_the_same_grasps_as_the_npz(tmp_path):
    import json

    depths, poses = clip(2)
    det = GraspDetector(tiny_model(1), DetectorConfig(selection=ALL))
    res = [det.push(d, CAM.K, T, 0.1 * i) for i, (d, T) in enumerate(zip(depths, poses, strict=True))]
    assert sum(len(r) for r in res) > 0
    arrays = np.load(save_results(res, tmp_path / "g.npz"))
    doc = json.loads(save_results(res, tmp_path / "g.JSON").read_text())
    assert doc["format"] == "tsgrasp-grasps/1" and len(doc["frames"]) == 2
    assert [f["stamp"] for f in doc["frames"]] == pytest.approx(arrays["stamps"])
    grasps = [(i, g) for i, f in enumerate(doc["frames"]) for g in f["grasps"]]
    np.testing.assert_array_equal([i for i, _ in grasps], arrays["frame"])
    for key, field in (("pose_world", "poses_world"), ("pose_cam", "poses_cam"), ("width", "widths"),
                       ("confidence", "confidences"), ("contact_cam", "contacts_cam")):
        np.testing.assert_allclose(np.array([g[key] for _, g in grasps]), arrays[field], rtol=1e-6)
    np.testing.assert_allclose([f["support_plane_world"] for f in doc["frames"]], arrays["support_planes_world"])
    assert json.loads(save_results([], tmp_path / "none.json").read_text())["frames"] == []


def test_the_demo_scene_goes_through_the_sensor_model_it_names():
    from tsgrasp.stream.run import DemoSceneConfig, demo_recording

    small = DemoSceneConfig(n_objects=2, frames=2)
    clean, _ = demo_recording(small)
    noisy, _ = demo_recording(DemoSceneConfig(n_objects=2, frames=2, sensor="underwater-stereo"))
    again, _ = demo_recording(DemoSceneConfig(n_objects=2, frames=2, sensor="underwater-stereo"))
    assert noisy.depth.shape == clean.depth.shape
    np.testing.assert_array_equal(noisy.depth, again.depth)  # seeded: a demo is reproducible
    both = (clean.depth > 0) & (noisy.depth > 0)
    assert both.any()
    # stereo noise at the demo's 1.5-2.5 m orbit is 1-3 cm: far above the 1 mm depth unit
    assert np.median(np.abs(noisy.depth[both].astype(float) - clean.depth[both])) * clean.depth_unit > 0.003


def test_a_bad_frame_deep_in_a_clip_is_named():
    depths, poses = clip(3)
    bad = poses[2].copy()
    bad[:3, :3] *= 2.0  # not a rotation
    rec = Recording.from_metres(np.stack(depths), CAM.K, np.stack([poses[0], poses[1], bad]))
    det = GraspDetector(tiny_model(1), DetectorConfig(selection=ALL))
    with pytest.raises(ValueError, match="frame 2 of 3: T_world_cam"):
        stream_recording(det, rec)


def test_a_slow_clip_replayed_in_real_time_is_pushed_whole_and_as_streamed():
    depths, poses = clip(3)
    # a second between frames: a tiny model's push takes milliseconds, so none arrives while two others wait
    rec = Recording.from_metres(np.stack(depths), CAM.K, np.stack(poses), stamps=[0.0, 1.0, 2.0])
    det = GraspDetector(tiny_model(2), DetectorConfig(selection=ALL, threads=1), keep_dense=True)
    want = stream_recording(GraspDetector(tiny_model(2), DetectorConfig(selection=ALL, threads=1), keep_dense=True),
                            rec)
    got, summary = replay_at_rate(det, rec, speed=1.0)
    assert (summary["submitted"], summary["pushed"], summary["dropped"]) == (3, 3, 0)
    assert 0 < summary["delay_median"] <= summary["delay_p95"]
    for a, b in zip(got, want, strict=True):
        np.testing.assert_array_equal(a.all_confidences, b.all_confidences)


def test_a_camera_faster_than_the_detector_drops_frames_but_keeps_the_last():
    depths, poses = clip(8)
    rec = Recording.from_metres(np.stack(depths), CAM.K, np.stack(poses), stamps=np.arange(8) * 1e-3)
    det = GraspDetector(tiny_model(2), DetectorConfig(selection=ALL, threads=1))
    got, summary = replay_at_rate(det, rec, speed=1.0)
    assert summary["dropped"] > 0 and summary["pushed"] + summary["dropped"] == summary["submitted"] == 8
    assert len(got) == summary["pushed"] and got[-1].stamp == rec.stamps[-1]
    assert all(a.stamp < b.stamp for a, b in zip(got, got[1:], strict=False))
    with pytest.raises(ValueError, match="speed"):
        replay_at_rate(det, rec, speed=0.0)


def test_a_bad_frame_in_a_real_time_replay_is_named():
    depths, poses = clip(3)
    bad = poses[2].copy()
    bad[:3, :3] *= 2.0  # not a rotation: refused when submitted
    rec = Recording.from_metres(np.stack(depths), CAM.K, np.stack([poses[0], poses[1], bad]), stamps=[0, 1e-3, 2e-3])
    det = GraspDetector(tiny_model(1), DetectorConfig(selection=ALL, threads=1))
    with pytest.raises(ValueError, match="frame 2 of 3: T_world_cam"):
        replay_at_rate(det, rec)
