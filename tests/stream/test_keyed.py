"""The detector's keyed streams (``tsgrasp.stream.keyed``): the default for keyable nets, equality to the window
expressed in the keyframe, failed pushes, bf16."""

import dataclasses

import numpy as np
import pytest
import torch

from tsgrasp.geometry import invert, transform_points
from tsgrasp.model.inflate import inflate
from tsgrasp.model.net import pad_window, predict_newest
from tsgrasp.stream import DetectorConfig, GraspDetector

from ..model.test_inflate import single_frame_net
from ..model.test_keyframe import keyed_net
from .test_detector import ALL, BF16_CONF_TOL, CAM, clip, tiny_model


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
    assert auto.keyed.keys_made == 2  # pushes 0 and 4 re-keyed


def keyed_detector(every: int | str, pad: bool = True) -> GraspDetector:
    every_grasp = dataclasses.replace(ALL, collision_check=False, fit_support=False)
    return GraspDetector(keyed_net(), DetectorConfig(selection=every_grasp, threads=1, max_points_per_frame=3000,
                                                     keyframe_every=every, pad_window=pad), keep_dense=True)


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
        frames = pad_window(frames, 4)  # pushes 1-2 fill the window (DetectorConfig.pad_window)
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
    from tsgrasp.stream import keyed as keyed_module

    depths, poses = clip(6)
    det, ref = keyed_detector(4), keyed_detector(4)
    for i in range(failing_at):
        det.push(depths[i], CAM.K, poses[i], float(i))
        ref.push(depths[i], CAM.K, poses[i], float(i))

    def failing(*args, **kwargs):
        raise RuntimeError("model failed on this frame")

    real = keyed_module.predict_keyed
    monkeypatch.setattr(keyed_module, "predict_keyed", failing)
    with pytest.raises(RuntimeError, match="model failed"):
        det.push(depths[failing_at], CAM.K, poses[failing_at], float(failing_at))
    monkeypatch.setattr(keyed_module, "predict_keyed", real)
    for i in range(failing_at, 6):
        a, b = det.push(depths[i], CAM.K, poses[i], float(i)), ref.push(depths[i], CAM.K, poses[i], float(i))
        np.testing.assert_allclose(a.all_confidences, b.all_confidences, atol=1e-6)


def test_a_bf16_keyed_stream_matches_fp32_across_rekeys():
    """Only the network runs in bf16: older frames moved into a new keyframe's camera inside the autocast region
    were rounded by a bf16 matmul (~1 cm at 1.5 m) and changed voxels (|Δconf| 0.2 at the re-keying pushes)."""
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


@pytest.mark.parametrize("how", ["reset", "backwards stamp"])
def test_a_keyed_stream_started_afresh_is_a_fresh_stream(how):
    """After ``reset()`` or a timestamp going backwards the stream re-keys on its next frame and nothing of the
    earlier keyframe (its grid, its slices) reaches the grasps: the same results as a new detector's."""
    depths, poses = clip(6)
    det, fresh = keyed_detector(4), keyed_detector(4)
    for i in range(3):
        det.push(depths[i], CAM.K, poses[i], 10.0 + i)
    if how == "reset":
        det.reset()
    fresh.rng.bit_generator.state = det.rng.bit_generator.state  # the same point subsamples from here on
    for i in range(3, 6):
        a = det.push(depths[i], CAM.K, poses[i], float(i))  # stamps 3.. are before 12: a backwards step
        b = fresh.push(depths[i], CAM.K, poses[i], float(i))
        assert a.window_reset == (how == "backwards stamp" and i == 3)
        np.testing.assert_array_equal(a.all_confidences, b.all_confidences)
        np.testing.assert_array_equal(a.poses_cam, b.poses_cam)


@pytest.mark.parametrize("every", [1, 4])
def test_a_filling_window_is_padded_with_its_oldest_frame_or_left_short(every):
    """Pushes 0-2 of a 4-frame stream: with ``pad_window`` (the default) the window holds its oldest frame in every
    empty older slot, Eq. 5 and keyed alike (the first keyframe is the first camera, so both see the same grid);
    without, the frames alone at the last slots."""
    depths, poses = clip(3)
    padded, short = keyed_detector(every), keyed_detector(every, pad=False)
    for i, (d, T) in enumerate(zip(depths, poses, strict=True)):
        a, b = padded.push(d, CAM.K, T, float(i)), short.push(d, CAM.K, T, float(i))
        key = poses[0] if every == 4 else T
        T_K_world = invert(key)
        frames = [transform_points(torch.from_numpy(T_K_world @ f.T_world_cam).float(), f.points_cam)
                  for f in padded.window]
        with torch.no_grad():
            with_pad = predict_newest(padded.model, pad_window(frames, 4))[2].numpy()
            alone = predict_newest(padded.model, frames)[2].numpy()
        np.testing.assert_allclose(a.all_confidences, with_pad, atol=1e-5)
        np.testing.assert_allclose(b.all_confidences, alone, atol=1e-5)
        assert a.frames_fused == b.frames_fused == i + 1  # the frames it had, not the slots filled
        assert not np.allclose(a.all_confidences, b.all_confidences)
