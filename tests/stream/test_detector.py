import logging

import numpy as np
import pytest
import torch

from tsgrasp.geometry import PinholeCamera, check_rigid, invert, look_at, transform_points
from tsgrasp.model.heads import HeadConfig
from tsgrasp.model.net import TSGraspConfig, TSGraspNet
from tsgrasp.model.unet import UNetConfig
from tsgrasp.stream import DetectorConfig, GraspDetector, SelectionConfig

CAM = PinholeCamera.from_fov(64, 48, 45.0)
ALL = SelectionConfig(threshold=0.0, top_k=None, max_grasps=10_000)


def tiny_model(frames: int) -> TSGraspNet:
    torch.manual_seed(0)
    unet = UNetConfig(widths=(8,) * 8, init_dim=8, out_dim=16, stem_kernel=3, D=4 if frames > 1 else 3)
    return TSGraspNet(TSGraspConfig(frames=frames, unet=unet, heads=HeadConfig(in_dim=16, hidden=16))).eval()


def scene_depth(T_world_cam: np.ndarray) -> np.ndarray:
    """Analytic depth of the plane z = 0 with a box-shaped bump, seen from ``T_world_cam``."""
    rays = CAM.pixel_rays().reshape(-1, 3)
    R, t = T_world_cam[:3, :3], T_world_cam[:3, 3]
    d_world = rays @ R.T
    s = -t[2] / d_world[:, 2]
    hit = t + s[:, None] * d_world
    bump = (np.abs(hit[:, 0]) < 0.05) & (np.abs(hit[:, 1]) < 0.05)
    s = np.where(bump, (0.04 - t[2]) / d_world[:, 2], s)
    return np.where(s > 0, s, 0).reshape(CAM.height, CAM.width).astype(np.float32)


def clip(n: int = 5):
    poses = [look_at([0.6 * np.cos(a), 0.6 * np.sin(a), 0.5], [0, 0, 0]) for a in np.linspace(0, 0.3, n)]
    return [scene_depth(T) for T in poses], poses


def run(detector: GraspDetector, depths, poses):
    return [detector.push(d, CAM.K, T, float(i)) for i, (d, T) in enumerate(zip(depths, poses, strict=True))]


def test_stream_equals_offline_windows():
    model = tiny_model(4)
    depths, poses = clip()
    # one thread on both sides: threads="auto" would pick the count from the machine's load, and a different
    # count sums in another order (seen once as a 4e-4 difference on a loaded machine)
    det = GraspDetector(model, DetectorConfig(selection=ALL, threads=1), keep_dense=True)
    results = run(det, depths, poses)
    # offline: the last full window, fused by hand, through the plain batched forward
    pts = [CAM.depth_to_points(d, 0.05, 6.0) for d in depths[-4:]]
    T_latest = invert(poses[-1])
    fused = [transform_points(T_latest @ T, p.astype(np.float64)) for p, T in zip(pts, poses[-4:], strict=True)]
    points = torch.from_numpy(np.concatenate(fused)).float()
    frame = torch.cat([torch.full((len(p),), t) for t, p in enumerate(pts)])
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with torch.no_grad():
            out = model.forward_points(points, torch.zeros_like(frame), frame)
    finally:
        torch.set_num_threads(threads)
    offline = torch.sigmoid(out["logit"][frame == 3]).numpy()
    dense = results[-1].all_confidences
    np.testing.assert_allclose(np.sort(dense), np.sort(offline), atol=1e-5)


def test_fusion_is_real_for_four_frames_and_absent_for_one():
    depths, poses = clip()
    for frames, should_change in ((4, True), (1, False)):
        outs = []
        for perturb in (False, True):
            det = GraspDetector(tiny_model(frames), DetectorConfig(selection=ALL), keep_dense=True)
            d = [x.copy() for x in depths]
            if perturb:
                d[-3] = d[-3] * 0.97  # an older frame of the window
            outs.append(run(det, d, poses)[-1].all_confidences)
        changed = outs[0].shape != outs[1].shape or not np.allclose(outs[0], outs[1], atol=1e-6)
        assert changed == should_change


def test_the_detector_reports_the_table_it_checked_against():
    depths, poses = clip()
    det = GraspDetector(tiny_model(1), DetectorConfig(selection=SelectionConfig(threshold=0.0)))
    res = run(det, depths, poses)[-1]
    np.testing.assert_allclose(res.support_plane_world, [0, 0, 1, 0], atol=1e-3)  # the clip's plane z = 0
    known = GraspDetector(tiny_model(1), DetectorConfig(selection=SelectionConfig(threshold=0.0, support_z=0.02)))
    np.testing.assert_allclose(run(known, depths, poses)[-1].support_plane_world, [0, 0, 1, -0.02], atol=1e-9)
    off = GraspDetector(tiny_model(1), DetectorConfig(selection=SelectionConfig(threshold=0.0, fit_support=False)))
    assert run(off, depths, poses)[-1].support_plane_world is None


def test_output_poses_are_rigid_and_world_equals_cam():
    # an untrained net's grasps point anywhere and its widths (read at a quantile of a near-uniform width
    # distribution) open wide: without the table and hand checks 50 of them are kept
    sel = SelectionConfig(threshold=0.0, max_grasps=50, fit_support=False, collision_check=False)
    res = run(GraspDetector(tiny_model(4), DetectorConfig(selection=sel)), *clip())[-1]
    assert len(res) == 50
    check_rigid(res.poses_cam)
    np.testing.assert_allclose(res.poses_world, clip()[1][-1] @ res.poses_cam, atol=1e-9)
    assert set(res.timings) >= {"points", "voxelize", "backbone", "heads", "selection"}
    assert (np.diff(res.confidences) <= 1e-7).all()  # most confident first


def test_invalid_pixels_are_ignored_and_all_invalid_gives_empty():
    det = GraspDetector(tiny_model(4), DetectorConfig(selection=ALL), keep_dense=True)
    depths, poses = clip(1)
    d = depths[0].copy()
    d[:10] = np.nan
    d[10:20] = np.inf
    d[20:25] = 0
    res = det.push(d, CAM.K, poses[0], 0.0)
    assert np.isfinite(res.all_points_cam).all() and len(res.all_points_cam) == np.isfinite(d[25:]).sum()
    empty = det.push(np.zeros_like(d), CAM.K, poses[0], 1.0)
    assert len(empty) == 0 and empty.poses_cam.shape == (0, 4, 4)


def test_uint16_millimetres_match_float_metres():
    depths, poses = clip(1)
    a = GraspDetector(tiny_model(1), DetectorConfig(selection=ALL), keep_dense=True)
    b = GraspDetector(tiny_model(1), DetectorConfig(selection=ALL), keep_dense=True)
    mm = np.round(depths[0] * 1000).astype(np.uint16)
    ra = a.push(mm.astype(np.float32) / 1000, CAM.K, poses[0], 0.0)
    rb = b.push(mm, CAM.K, poses[0], 0.0)
    np.testing.assert_allclose(ra.all_confidences, rb.all_confidences, atol=1e-6)


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda d, K, T: (d[:, :10], K, T), "principal point"),
        (lambda d, K, T: (d[None], K, T), r"expected an \(H, W\) image"),
        (lambda d, K, T: (d, K[:2], T), r"K: expected a finite \(3, 3\)"),
        (lambda d, K, T: (d, K, T @ np.diag([2.0, 1, 1, 1])), "orthonormal"),
        (lambda d, K, T: (d, K, np.full((4, 4), np.nan)), "NaN"),
        (lambda d, K, T: (d, K, T[:3]), r"T_world_cam: expected shape \(4, 4\)"),
    ],
)
def test_bad_input_is_named(make, message):
    det = GraspDetector(tiny_model(4))
    depths, poses = clip(1)
    with pytest.raises(ValueError, match=message):
        det.push(*make(depths[0], CAM.K, poses[0]), 0.0)


def test_backwards_timestamp_resets_the_window(caplog):
    det = GraspDetector(tiny_model(4))
    depths, poses = clip(3)
    run(det, depths, poses)
    with caplog.at_level(logging.WARNING):
        res = det.push(depths[0], CAM.K, poses[0], 0.5)
    assert res.window_reset and res.frames_fused == 1 and "window reset" in caplog.text


def test_frame_size_change_mid_stream():
    """Documented recovery: frames are fused as points, so a new resolution with its own K just works."""
    det = GraspDetector(tiny_model(4), DetectorConfig(selection=ALL))
    depths, poses = clip(2)
    det.push(depths[0], CAM.K, poses[0], 0.0)
    small = depths[1][::2, ::2]
    K2 = CAM.K.copy()
    K2[:2] /= 2
    res = det.push(small, K2, poses[1], 1.0)
    assert res.frames_fused == 2
    with pytest.raises(ValueError, match="mismatched"):
        det.push(small, CAM.K * np.array([[1, 1, 3], [1, 1, 3], [1, 1, 1]]), poses[1], 2.0)


def test_the_default_hand_check_drops_grasps_into_the_cloud():
    from tsgrasp.stream.selection import collides

    depths, poses = clip(1)
    sel = SelectionConfig(threshold=0.0, max_grasps=40)  # the hand check is on by default
    free = GraspDetector(tiny_model(1), DetectorConfig(selection=SelectionConfig(threshold=0.0, max_grasps=40,
                                                                                 collision_check=False)))
    checked = GraspDetector(tiny_model(1), DetectorConfig(selection=sel), keep_dense=True)
    kept, unchecked = checked.push(depths[0], CAM.K, poses[0], 0.0), free.push(depths[0], CAM.K, poses[0], 0.0)
    assert len(kept) <= len(unchecked)
    cloud = kept.all_points_cam.astype(np.float32)
    assert not collides(kept.poses_cam, kept.widths, cloud, sel).any()


def window_state(det: GraspDetector):
    return [(f.stamp, f.points_cam.clone()) for f in det.window], det.rng.bit_generator.state


def test_a_failed_push_leaves_the_detector_as_it_was(monkeypatch):
    from tsgrasp.stream import detector as detector_module

    depths, poses = clip(4)
    det = GraspDetector(tiny_model(4), DetectorConfig(selection=ALL, max_points_per_frame=500), keep_dense=True)
    ref = GraspDetector(tiny_model(4), DetectorConfig(selection=ALL, max_points_per_frame=500), keep_dense=True)
    run(det, depths[:2], poses[:2])
    run(ref, depths[:2], poses[:2])
    before = window_state(det)
    real = detector_module.predict_newest

    def failing(*args, **kwargs):
        raise RuntimeError("model failed on this frame")

    monkeypatch.setattr(detector_module, "predict_newest", failing)
    with pytest.raises(RuntimeError, match="model failed"):
        det.push(depths[2], CAM.K, poses[2], 2.0)
    with pytest.raises(ValueError, match="orthonormal"):  # a rejected pose after a backwards stamp: no reset kept
        det.push(depths[2], CAM.K, poses[2] @ np.diag([2.0, 1, 1, 1]), 0.5)
    after = window_state(det)
    assert [s for s, _ in after[0]] == [s for s, _ in before[0]] == [0.0, 1.0] and after[1] == before[1]
    assert all(torch.equal(a, b) for (_, a), (_, b) in zip(after[0], before[0], strict=True))
    monkeypatch.setattr(detector_module, "predict_newest", real)
    a = det.push(depths[2], CAM.K, poses[2], 2.0)
    b = ref.push(depths[2], CAM.K, poses[2], 2.0)
    assert a.frames_fused == 3
    np.testing.assert_array_equal(a.all_confidences, b.all_confidences)


def test_far_points_are_dropped_and_counted_not_fatal():
    """One point at 1e17 m overflowed the voxel key and stayed in the window, failing every later frame."""
    depths, poses = clip(3)
    det = GraspDetector(tiny_model(4), DetectorConfig(selection=ALL), keep_dense=True)
    ref = GraspDetector(tiny_model(4), DetectorConfig(selection=ALL), keep_dense=True)
    pts = [CAM.depth_to_points(d, 0.05, 6.0) for d in depths]
    bad = pts[1].copy()
    bad[0] = [0.0, 0.0, 1e17]
    det.push_points(pts[0], poses[0], 0.0)
    res = det.push_points(bad, poses[1], 1.0)
    assert res.dropped_far == 1 and len(res.all_points_cam) == len(bad) - 1
    ref.push_points(pts[0], poses[0], 0.0)
    ref.push_points(bad[1:], poses[1], 1.0)
    clean, expected = det.push_points(pts[2], poses[2], 2.0), ref.push_points(pts[2], poses[2], 2.0)
    assert clean.dropped_far == 0
    np.testing.assert_array_equal(clean.all_confidences, expected.all_confidences)
    # a camera that jumped 1 km: the older frames lie beyond max_range of the newest one and are dropped
    far_pose = poses[2].copy()
    far_pose[0, 3] += 1000.0
    jumped = det.push_points(pts[2], far_pose, 3.0)
    assert jumped.dropped_far == len(pts[0]) + len(bad) - 1 + len(pts[2]) and len(jumped.all_points_cam)


def test_concurrent_pushes_are_serialised(monkeypatch):
    """Two threads on one detector: without the lock the window deque was mutated while being iterated."""
    import threading
    import time

    from tsgrasp.stream import detector as detector_module

    real = detector_module.transform_points

    def slow(*args, **kwargs):  # widen the window between reading the deque and using it
        time.sleep(0.002)
        return real(*args, **kwargs)

    monkeypatch.setattr(detector_module, "transform_points", slow)
    depths, poses = clip(2)
    det = GraspDetector(tiny_model(4), DetectorConfig(selection=ALL, max_points_per_frame=100))
    errors, stamps = [], []

    def worker(offset: int) -> None:
        try:
            for i in range(5):
                stamp = 10.0 * i + offset + 1
                res = det.push(depths[offset], CAM.K, poses[offset], stamp)
                stamps.append((stamp, res.stamp))
        except Exception as err:  # noqa: BLE001 - collected and asserted below
            errors.append(err)

    threads = [threading.Thread(target=worker, args=(k,)) for k in (0, 1)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    assert len(stamps) == 10 and all(sent == got for sent, got in stamps)


def test_contact_graspnet_frame_outside_its_range_gives_the_empty_result():
    from tests.model.test_cgn import tiny_cgn

    model = tiny_cgn()
    det = GraspDetector(model, DetectorConfig(selection=ALL))
    depths, poses = clip(1)
    far = np.full_like(depths[0], model.cfg.z_range[1] + 1.0)  # inside the detector's z_range, beyond CGN's
    res = det.push(far, CAM.K, poses[0], 0.0)
    assert len(res) == 0 and res.poses_cam.shape == (0, 4, 4)


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda d, K: (d > 0, K), "boolean mask"),
        (lambda d, K: (d * 1000, K), "divide it by 1000"),
        (lambda d, K: (d, K.T), "transposed"),
        (lambda d, K: (d, np.vstack([K[:2], [0, 0, 2.0]])), "bottom row"),
    ],
)
def test_units_and_calibration_are_checked(make, message):
    depths, poses = clip(1)
    with pytest.raises(ValueError, match=message):
        GraspDetector(tiny_model(1)).push(*make(depths[0], CAM.K), poses[0], 0.0)


def test_wrong_unit_or_resolution_is_warned_once(caplog):
    depths, poses = clip(3)
    det = GraspDetector(tiny_model(1))
    tenth_mm = np.round(depths[0] * 1e4).astype(np.uint16)  # read as millimetres it lies beyond z_range
    with caplog.at_level(logging.WARNING):
        det.push(tenth_mm, CAM.K, poses[0], 0.0)
        det.push(tenth_mm, CAM.K, poses[0], 1.0)
    assert caplog.text.count("depth_unit 0.0001 would put") == 1
    half = CAM.K.copy()
    half[:2] /= 2
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        det.push(depths[0], half, poses[0], 2.0)
    assert "is K for a 32x24 image" in caplog.text


def test_views_outside_the_training_range_are_warned_once(caplog):
    depths, poses = clip(3)  # the clip's camera is ~0.78 m from the scene
    model = tiny_model(1)
    model.pretrained_name = "far-model"
    model.training_views = (1.5, 2.5)
    det = GraspDetector(model)
    with caplog.at_level(logging.WARNING):
        for i in range(3):
            det.push(depths[i], CAM.K, poses[i], float(i))
    assert caplog.text.count("outside the 1.50-2.50 m that far-model's training views had") == 1
    model.training_views = (0.6, 1.0)  # these views: no warning
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        run(GraspDetector(model), depths, poses)
    assert "training views" not in caplog.text


def test_frames_sparser_than_training_are_warned_once_on_the_first_push(caplog):
    from tsgrasp.geometry import angular_spacing

    depths, poses = clip(3)
    spacing = angular_spacing(CAM.depth_to_points(depths[0]))
    model = tiny_model(1)
    model.pretrained_name = "dense-model"
    model.training_spacing = (spacing / 3, spacing / 2)  # trained on frames twice as dense as these
    with caplog.at_level(logging.WARNING):
        run(GraspDetector(model), depths, poses)
    assert caplog.text.count("sparser than the") == 1 and "dense-model's training frames" in caplog.text
    det = GraspDetector(model)
    with caplog.at_level(logging.WARNING):  # a first frame too small to measure leaves the check to the next
        nearly_empty = np.zeros_like(depths[0])
        nearly_empty[0, :3] = depths[0][0, :3]
        det.push(nearly_empty, CAM.K, poses[0], 0.0)
        det.push(depths[1], CAM.K, poses[1], 1.0)
    assert caplog.text.count("sparser than the") == 2
    model.training_spacing = (spacing / 2, spacing)  # these frames are as dense as training's: no warning
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        run(GraspDetector(model), depths, poses)
    assert "sparser than the" not in caplog.text and "denser than the" not in caplog.text
    model.training_spacing = (spacing * 2, spacing * 3)  # trained on frames half as dense (a *-sparse model)
    with caplog.at_level(logging.WARNING):
        run(GraspDetector(model), depths, poses)
    assert caplog.text.count("denser than the") == 1 and "sparser than the" not in caplog.text


# ---- precision and threads -----------------------------------------------------------------------------------

BF16_CONF_TOL = 0.02
"""Largest |conf(bf16) - conf(fp32)| accepted on the shipped models (measured on this clip: 0.004 TSGrasp-4,
0.004 TSGrasp-1, 0.001 CGN)."""


@pytest.mark.parametrize("name", ["tsgrasp-4", "tsgrasp-1", "contact-graspnet"])
def test_bf16_confidences_match_fp32(name):
    from tsgrasp.model.pretrained import load_pretrained

    model = load_pretrained(name)
    depths, poses = clip(4)
    dense = {}
    for p in ("fp32", "bf16"):
        torch.manual_seed(0)  # CGN resamples its input with the global generator
        det = GraspDetector(model, DetectorConfig(selection=ALL, precision=p), keep_dense=True)
        assert det.dtype == {"fp32": torch.float32, "bf16": torch.bfloat16}[p]
        dense[p] = [r.all_confidences for r in run(det, depths, poses)]
    diff = max(float(np.abs(a - b).max()) for a, b in zip(dense["fp32"], dense["bf16"], strict=True))
    assert 0 < diff < BF16_CONF_TOL


def test_auto_precision_falls_back_to_fp32_where_bf16_is_not_native(monkeypatch):
    import tsgrasp.precision

    monkeypatch.setattr(tsgrasp.precision, "_faster", {})
    monkeypatch.setattr(tsgrasp.precision, "native_bf16", lambda device: False)
    assert GraspDetector(tiny_model(1), DetectorConfig(precision="auto")).dtype == torch.float32
    monkeypatch.setattr(tsgrasp.precision, "native_bf16", lambda device: True)
    # as if the detector's pushes measured bf16 faster
    monkeypatch.setattr(tsgrasp.precision, "workload_measures_faster", lambda device, workload: True)
    assert GraspDetector(tiny_model(1), DetectorConfig(precision="auto")).dtype == torch.bfloat16


def test_auto_precision_times_the_detectors_own_pushes(monkeypatch, timed_auto):
    """The decision is the faster synthetic push of this model and settings, timed once per process and key."""
    pushed = []
    real_push = GraspDetector.push_points
    monkeypatch.setattr(GraspDetector, "push_points", lambda self, *a: pushed.append(self.dtype) or real_push(self, *a))
    model = tiny_model(2)
    det = GraspDetector(model, DetectorConfig(precision="auto"))
    # one window filled per precision (1 frame), then a warm-up and three timed pushes each, alternating
    assert pushed.count(torch.float32) == pushed.count(torch.bfloat16) == 5
    key, = timed_auto._faster
    assert key.startswith("cpu:TSGraspNet:") and det.dtype == (torch.bfloat16 if timed_auto._faster[key]
                                                                else torch.float32)
    pushed.clear()
    assert GraspDetector(model, DetectorConfig(precision="auto")).dtype == det.dtype and not pushed  # cached
    GraspDetector(model, DetectorConfig(precision="auto", max_points_per_frame=500))
    assert len(timed_auto._faster) == 2 and pushed  # other settings: timed again


def test_pushes_run_with_the_thread_policy_and_restore_torch_threads(monkeypatch):
    before = torch.get_num_threads()
    det = GraspDetector(tiny_model(1), DetectorConfig(threads=1))
    seen = []
    real = det.predict_window
    monkeypatch.setattr(det, "predict_window", lambda timings: seen.append(torch.get_num_threads()) or real(timings))
    depths, poses = clip(2)
    run(det, depths, poses)
    assert seen == [1, 1] and torch.get_num_threads() == before


@pytest.mark.parametrize(("field", "value", "message"), [("precision", "fp16", "DetectorConfig.precision: expected"),
                                                         ("threads", 0, "threads: expected a positive int or 'auto'")])
def test_bad_precision_or_threads_are_named(field, value, message):
    with pytest.raises(ValueError, match=message):
        DetectorConfig(**{field: value})


def test_collision_check_matches_a_per_grasp_check_and_the_full_opening_sweeps_more():
    from tsgrasp.data.grasps import gripper_collides
    from tsgrasp.geometry import PandaGripper
    from tsgrasp.stream.selection import collides

    rng = np.random.default_rng(0)
    gripper = PandaGripper()
    # a table of points at z = 0 and grasps pointing down (approach +z of the hand = -z of the world) at heights
    # from inside the table to well above it
    xy = rng.uniform(-0.2, 0.2, (3000, 2))
    cloud = np.c_[xy, np.zeros(len(xy))]
    flip = np.diag([1.0, -1.0, -1.0])
    poses = np.tile(np.eye(4), (60, 1, 1))
    poses[:, :3, :3] = flip
    poses[:, :3, 3] = np.c_[rng.uniform(-0.05, 0.05, (60, 2)), rng.uniform(0.0, 0.2, 60)]
    widths = rng.choice([0.01, 0.03, 0.05, 0.07], 60)
    cfg = SelectionConfig(collision_check=True, collision_opening="predicted")
    got = collides(poses, widths, cloud, cfg, gripper)
    openings = np.minimum(np.ceil((widths + 0.005) * 1000) / 1000, gripper.max_width)
    want = [gripper_collides(p[None], cloud, gripper, 0.0, w)[0] for p, w in zip(poses, openings, strict=True)]
    np.testing.assert_array_equal(got, want)
    assert got.any() and not got.all()  # some hands reach into the table, some stay above it
    full = collides(poses, widths, cloud, SelectionConfig(collision_check=True, collision_opening="max"), gripper)
    assert (full >= got).all()
    with pytest.raises(ValueError, match="collision_opening must be 'predicted' or 'max', got 'wide'"):
        SelectionConfig(collision_opening="wide")


@pytest.mark.parametrize("stamp", [None, "0.1", np.datetime64("2026-12-18T12:00"), float("nan"), [0.0]])
def test_a_stamp_that_is_not_seconds_is_refused_by_name(stamp):
    depths, poses = clip(1)
    det = GraspDetector(tiny_model(1), DetectorConfig(selection=ALL))
    with pytest.raises(ValueError, match="stamp: expected a finite time in seconds"):
        det.push(depths[0], CAM.K, poses[0], stamp)
    assert len(det.window) == 0
    assert det.push(depths[0], CAM.K, poses[0], np.float32(0.5)).stamp == 0.5


def test_frames_emptied_by_range_or_workspace_are_warned_once_with_the_likely_cause(caplog):
    """A frame in millimetres, or a pose in another world frame, gave 0 grasps and no word of why."""
    depths, poses = clip(3)
    points = CAM.depth_to_points(depths[0], 0.05, 6.0)
    det = GraspDetector(tiny_model(1), DetectorConfig(selection=ALL))
    with caplog.at_level(logging.WARNING, logger="tsgrasp.stream.detector"):
        for i in range(3):
            assert len(det.push_points(points * 1000, poses[0], float(i))) == 0
    far = [r.message for r in caplog.records if "beyond max_range" in r.message]
    assert len(far) == 1 and "metres" in far[0]
    caplog.clear()
    box = DetectorConfig(selection=ALL, workspace=(-0.3, -0.3, -0.05, 0.3, 0.3, 0.3))
    det = GraspDetector(tiny_model(1), box)
    shifted = poses[0].copy()
    shifted[:3, 3] += [1.0, 0.3, 0.75]  # a robot-base world frame
    with caplog.at_level(logging.WARNING, logger="tsgrasp.stream.detector"):
        assert len(det.push(depths[0], CAM.K, shifted, 0.0)) == 0
        assert len(det.push(depths[0], CAM.K, shifted, 1.0)) == 0
        assert len(det.push(depths[0], CAM.K, poses[0], 2.0)) > 0  # the true pose: its points are in the box
    outside = [r.message for r in caplog.records if "removed all" in r.message]
    assert len(outside) == 1 and "T_world_cam" in outside[0] and "workspace" in outside[0]


@pytest.mark.parametrize("frames", [1, 4])
def test_geometry_heads_below_the_threshold_are_skipped_without_changing_the_grasps(monkeypatch, frames):
    model = tiny_model(frames)
    depths, poses = clip()
    with torch.no_grad():  # a threshold inside the confidences' spread, so that some rows are skipped
        probe = run(GraspDetector(model, DetectorConfig(selection=ALL, threads=1), keep_dense=True), depths, poses)
    threshold = float(np.median(probe[-1].all_confidences))
    # no hand or table check: this untrained net's hands would all be dropped, leaving nothing to compare
    sel = SelectionConfig(threshold=threshold, top_k=None, max_grasps=10_000, collision_check=False, fit_support=False)
    cfg = DetectorConfig(selection=sel, threads=1)
    skipped = run(GraspDetector(model, cfg), depths, poses)
    monkeypatch.setattr(GraspDetector, "min_conf", property(lambda self: None))  # every row's geometry
    full = run(GraspDetector(model, cfg), depths, poses)
    assert len(skipped[-1].confidences) > 0
    for a, b in zip(skipped, full, strict=True):
        np.testing.assert_array_equal(a.confidences, b.confidences)
        np.testing.assert_allclose(a.poses_cam, b.poses_cam, atol=1e-6)
        np.testing.assert_array_equal(a.widths, b.widths)


def test_the_precision_probe_leaves_the_global_random_state_and_the_results_alone(timed_auto):
    """A detector whose auto precision was timed streams exactly as one given that precision (CGN draws its
    resampling from torch's global generator, which the probe's pushes must not advance)."""
    from tsgrasp.model.pretrained import load_pretrained

    model = load_pretrained("contact-graspnet")
    depths, poses = clip(2)
    torch.manual_seed(0)
    before = torch.random.get_rng_state()
    auto = GraspDetector(model, DetectorConfig(selection=ALL, precision="auto", threads=1), keep_dense=True)
    assert torch.equal(torch.random.get_rng_state(), before)
    got = [r.all_confidences for r in run(auto, depths, poses)]
    torch.manual_seed(0)
    name = "bf16" if auto.dtype == torch.bfloat16 else "fp32"
    want = [r.all_confidences for r in run(GraspDetector(model, DetectorConfig(selection=ALL, precision=name,
                                                                               threads=1), keep_dense=True),
                                           depths, poses)]
    for a, b in zip(got, want, strict=True):  # the same resampled points (another draw differs everywhere)
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-7)
