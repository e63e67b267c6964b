import dataclasses

import numpy as np
import pytest
import torch

from tsgrasp.geometry import invert, transform_points
from tsgrasp.model import keyframe
from tsgrasp.model.inflate import inflate
from tsgrasp.model.keyframe import check_keyed, encode_keyed, predict_keyed, rotate_outputs
from tsgrasp.model.net import decode_grasps, predict_newest
from tsgrasp.stream import DetectorConfig, GraspDetector

from ..stream.test_detector import ALL, CAM, clip, tiny_model
from .test_inflate import cloud, single_frame_net


def keyed_net(frames: int = 4):
    return inflate(single_frame_net(), frames=frames, time_taps=False).eval()


def perturbed_keyed_net(frames: int = 4):
    net = keyed_net(frames)
    torch.manual_seed(3)
    with torch.no_grad():  # the inflated stem's time taps are zero anyway; make every other weight matter
        for p in net.parameters():
            p.add_(0.05 * torch.randn_like(p))
    return net


@pytest.mark.parametrize(("frames", "slots"), [(4, [3]), (4, [2, 3]), (4, [0, 1, 2, 3]),
                                               (4, [1, 3]), (4, [0, 2, 3]),  # a gap: a frame without points
                                               (2, [0, 1]), (3, [0, 1, 2]), (3, [1, 2])])
def test_keyed_frames_give_the_full_forward_of_the_window(frames, slots):
    """Each frame voxelized and stemmed on its own, assembled per push, equals the window's full forward."""
    net = perturbed_keyed_net(frames)
    clouds = [cloud(2500, seed=s) + 0.01 * s for s in slots]
    with torch.no_grad():
        out = predict_keyed(net, [encode_keyed(net, f) for f in clouds], slots)
        times = torch.cat([torch.full((len(f),), t) for f, t in zip(clouds, slots, strict=True)])
        full = net.forward_points(torch.cat(clouds), torch.zeros_like(times), times)  # the window's full forward
        if slots == list(range(frames - len(slots), frames)):  # no gap: also the stream's own reference
            _, poses, conf, width = predict_newest(net, clouds)
            got_poses, got_conf, got_width = decode_grasps(clouds[-1], out)
            torch.testing.assert_close(got_conf, conf, atol=1e-5, rtol=1e-4)
            torch.testing.assert_close(got_width, width)
            torch.testing.assert_close(got_poses, poses, atol=1e-4, rtol=1e-4)
    assert out.keys() == full.keys()
    for k in out:
        torch.testing.assert_close(out[k], full[k][-len(clouds[-1]):], atol=1e-4, rtol=1e-4)


def test_a_slice_is_made_once_and_reused_two_pushes_later(monkeypatch):
    """With a cache, a push makes only the slices it has not seen (its newest, once the window is full); the
    results equal those made without any cache."""
    net = perturbed_keyed_net()
    made = []
    real = keyframe.make_slice
    monkeypatch.setattr(keyframe, "make_slice", lambda n, members: made.append(members) or real(n, members))
    frames = [encode_keyed(net, cloud(800, seed=s) + 0.01 * s) for s in range(6)]
    cache: keyframe.SliceCache = {}
    with torch.no_grad():
        for i in range(len(frames)):
            window = frames[max(0, i - 3) : i + 1]
            slots = list(range(4 - len(window), 4))
            made.clear()
            got = predict_keyed(net, window, slots, cache=cache)
            if i >= 4:  # steady state: the newest pair only
                assert made == [(window[2], window[3])]
            assert len(cache) <= (3 if i >= 4 else 4)  # slices of window frames only: 3 pairs once it is full
            fresh = predict_keyed(net, [encode_keyed(net, cloud(800, seed=s) + 0.01 * s)
                                        for s in range(max(0, i - 3), i + 1)], slots)
            for k in fresh:
                torch.testing.assert_close(got[k], fresh[k], atol=1e-6, rtol=1e-5)


def test_keyed_slots_must_end_at_the_newest():
    net = keyed_net()
    f = encode_keyed(net, cloud(500, seed=0))
    with pytest.raises(ValueError, match="ending at 3"):
        predict_keyed(net, [f], [2])


def test_only_a_4d_net_without_time_taps_can_be_keyed():
    check_keyed(keyed_net())
    with pytest.raises(ValueError, match="without time taps.*time_taps=True"):
        check_keyed(inflate(single_frame_net(), frames=4, time_taps=True))
    with pytest.raises(ValueError, match="D=3"):
        check_keyed(single_frame_net())
    with pytest.raises(ValueError, match="keyframe_every must be .auto. or an int >= 1"):
        DetectorConfig(keyframe_every=0)
    with pytest.raises(ValueError, match="keyframe streaming needs"):
        GraspDetector(tiny_model(1), DetectorConfig(keyframe_every=4))


def test_auto_keys_exactly_the_nets_that_allow_it():
    """The default: keyed streaming (4 pushes a key) for a 4-D net without time taps, Eq. 5 for every other net."""
    assert DetectorConfig().keyframe_every == "auto"
    assert GraspDetector(keyed_net()).keyframe_every == 4
    for net in (inflate(single_frame_net(), frames=4, time_taps=True), single_frame_net(), tiny_model(4)):
        assert GraspDetector(net).keyframe_every == 1
    assert GraspDetector(keyed_net(), DetectorConfig(keyframe_every=1)).keyframe_every == 1
    with pytest.raises(ValueError, match="got True"):
        DetectorConfig(keyframe_every=True)


def test_the_default_stream_of_a_keyable_net_is_the_keyed_one():
    depths, poses = clip(6)
    auto, four = keyed_detector("auto"), keyed_detector(4)
    for i, (d, T) in enumerate(zip(depths, poses, strict=True)):
        a, b = auto.push(d, CAM.K, T, float(i)), four.push(d, CAM.K, T, float(i))
        np.testing.assert_array_equal(a.all_confidences, b.all_confidences)
        np.testing.assert_array_equal(a.poses_cam, b.poses_cam)
    assert auto._keys_made == 2  # pushes 0 and 4 re-keyed


def test_rotated_outputs_keep_their_frame_free_parts():
    out = {"logit": torch.randn(5), "baseline": torch.nn.functional.normalize(torch.randn(5, 3), dim=1),
           "approach": torch.nn.functional.normalize(torch.randn(5, 3), dim=1), "width": torch.rand(5)}
    R = np.eye(4)
    R[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    got = rotate_outputs(out, R)
    torch.testing.assert_close(got["baseline"][:, 0], -out["baseline"][:, 1])
    assert got["logit"] is out["logit"] and got["width"] is out["width"]


def keyed_detector(every: int | str) -> GraspDetector:
    every_grasp = dataclasses.replace(ALL, collision_check=False, fit_support=False)
    return GraspDetector(keyed_net(), DetectorConfig(selection=every_grasp, threads=1, max_points_per_frame=3000,
                                                     keyframe_every=every), keep_dense=True)


def test_a_keyed_stream_equals_the_window_expressed_in_its_keyframe():
    depths, poses = clip(6)
    plain, keyed = keyed_detector(1), keyed_detector(3)
    for i, (d, T) in enumerate(zip(depths, poses, strict=True)):
        a, b = plain.push(d, CAM.K, T, float(i)), keyed.push(d, CAM.K, T, float(i))
        key = poses[3 * (i // 3)]  # re-keyed at pushes 0 and 3: there the two formulations are one
        if i % 3 == 0:  # equal up to summation order (the pieces are added in another order)
            np.testing.assert_allclose(a.all_confidences, b.all_confidences, atol=1e-6)
            # grasps come sorted by confidence, and that order may swap near-ties: match them by contact point
            by_a, by_b = np.lexsort(a.contacts_cam.T), np.lexsort(b.contacts_cam.T)
            np.testing.assert_allclose(a.contacts_cam[by_a], b.contacts_cam[by_b])
            np.testing.assert_allclose(a.poses_world[by_a], b.poses_world[by_b], atol=1e-4)
            continue
        # the reference: the same window in the keyframe's camera through the plain forward, rotated back
        window = [f for f in keyed.window]
        T_K_world = invert(key)
        frames = [transform_points(torch.from_numpy(T_K_world @ f.T_world_cam).float(), f.points_cam)
                  for f in window]
        with torch.no_grad():
            _, poses_K, conf, _ = predict_newest(keyed.model, frames)
        np.testing.assert_allclose(b.all_confidences, conf.numpy(), atol=1e-5)
        newest = window[-1].points_cam.numpy()
        at = np.abs(b.contacts_cam[:, None, :] - newest[None]).sum(-1).argmin(1)  # each grasp's point
        expected = (invert(T) @ key) @ poses_K[torch.from_numpy(at)].double().numpy()
        assert len(b) > 10
        np.testing.assert_allclose(b.poses_cam, expected, atol=1e-4)
        assert not np.allclose(a.all_confidences, b.all_confidences)  # another frame: other voxels


@pytest.mark.parametrize("failing_at", [2, 4])  # a push in the keyframe, and the push that re-keys
def test_a_failed_keyed_push_rekeys_what_it_touched(monkeypatch, failing_at):
    from tsgrasp.stream import detector as detector_module

    depths, poses = clip(6)
    det, ref = keyed_detector(4), keyed_detector(4)
    for i in range(failing_at):
        det.push(depths[i], CAM.K, poses[i], float(i))
        ref.push(depths[i], CAM.K, poses[i], float(i))

    def failing(*args, **kwargs):
        raise RuntimeError("model failed on this frame")

    real = detector_module.predict_keyed
    monkeypatch.setattr(detector_module, "predict_keyed", failing)
    with pytest.raises(RuntimeError, match="model failed"):
        det.push(depths[failing_at], CAM.K, poses[failing_at], float(failing_at))
    monkeypatch.setattr(detector_module, "predict_keyed", real)
    for i in range(failing_at, 6):
        a, b = det.push(depths[i], CAM.K, poses[i], float(i)), ref.push(depths[i], CAM.K, poses[i], float(i))
        np.testing.assert_allclose(a.all_confidences, b.all_confidences, atol=1e-6)


def test_a_bf16_keyed_stream_matches_fp32_across_rekeys():
    """Only the network runs in bf16: older frames moved into a new keyframe's camera inside the autocast region
    were rounded by a bf16 matmul (~1 cm at 1.5 m) and changed voxels (|Δconf| 0.2 at the re-keying pushes)."""
    from ..stream.test_detector import BF16_CONF_TOL

    depths, poses = clip(5)
    every_grasp = dataclasses.replace(ALL, collision_check=False, fit_support=False)
    net, dense = keyed_net(), {}
    for p in ("fp32", "bf16"):
        det = GraspDetector(net, DetectorConfig(selection=every_grasp, threads=1, max_points_per_frame=2000,
                                                keyframe_every=2, precision=p), keep_dense=True)
        dense[p] = [det.push(d, CAM.K, T, float(i)).all_confidences
                    for i, (d, T) in enumerate(zip(depths, poses, strict=True))]
    diff = max(float(np.abs(a - b).max()) for a, b in zip(dense["fp32"], dense["bf16"], strict=True))
    assert 0 < diff < BF16_CONF_TOL
