
import numpy as np
import pytest
import torch

from tsgrasp.model import keyframe
from tsgrasp.model.inflate import inflate
from tsgrasp.model.keyframe import check_keyed, encode_keyed, predict_keyed, rotate_outputs
from tsgrasp.model.net import decode_grasps, predict_newest
from tsgrasp.stream import DetectorConfig, GraspDetector

from ..stream.test_detector import tiny_model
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


def test_rotated_outputs_keep_their_frame_free_parts():
    out = {"logit": torch.randn(5), "baseline": torch.nn.functional.normalize(torch.randn(5, 3), dim=1),
           "approach": torch.nn.functional.normalize(torch.randn(5, 3), dim=1), "width": torch.rand(5)}
    R = np.eye(4)
    R[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    got = rotate_outputs(out, R)
    torch.testing.assert_close(got["baseline"][:, 0], -out["baseline"][:, 1])
    assert got["logit"] is out["logit"] and got["width"] is out["width"]
