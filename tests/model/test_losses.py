import numpy as np
import torch

from tsgrasp.geometry import grasp_from_contact
from tsgrasp.model.heads import WIDTH_BIN_EDGES, width_bin_values, width_to_bin
from tsgrasp.model.losses import adds_distance, grasp_losses


def random_grasps(n: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    p = torch.rand(n, 3, generator=g, dtype=torch.float64)
    b = torch.randn(n, 3, generator=g, dtype=torch.float64)
    a = torch.randn(n, 3, generator=g, dtype=torch.float64)
    w = torch.rand(n, generator=g, dtype=torch.float64) * 0.08
    return p, b, a, w


def test_adds_zero_for_perfect_prediction_and_finger_swap_invariant():
    p, b, a, w = random_grasps(20)
    T = grasp_from_contact(p, b, a, w)
    assert adds_distance(T, T).abs().max() < 1e-12
    # the same grasp seen from the other contact: baseline flipped, so the fingers swap sides
    T_other = grasp_from_contact(p + w[:, None] * T[:, :3, 0], -T[:, :3, 0], T[:, :3, 2], w)
    assert adds_distance(T_other, T).abs().max() < 1e-9
    assert (adds_distance(T + torch.eye(4, dtype=T.dtype) * 0, T.roll(1, 0)) > 0).all()


def test_decoded_grasps_reproduce_gt_from_their_own_parameters():
    p, b, a, w = random_grasps(10, seed=1)
    T_gt = grasp_from_contact(p, b, a, w)
    # feed the GT's own (a, b, w) back through decoding from its contact point
    T = grasp_from_contact(p, T_gt[:, :3, 0], T_gt[:, :3, 2], w)
    torch.testing.assert_close(T, T_gt)


def test_width_bins_round_trip():
    centres = width_bin_values()
    assert torch.equal(width_to_bin(centres[:-1]), torch.arange(9))
    assert int(width_to_bin(torch.tensor([0.0799]))) == 9
    assert np.isclose(float(centres[-1]), 0.075) and len(WIDTH_BIN_EDGES) == 11


def _batch_for(T_gt, p, labels):
    P = len(p)
    return {
        "labels": labels.view(1, 1, P),
        "grasp_index": torch.arange(P).view(1, 1, P),
        "width": torch.full((1, 1, P), 0.04, dtype=torch.float64),
        "grasps": [T_gt],
    }


def test_grasp_losses_are_minimal_for_a_perfect_prediction():
    p, b, a, _ = random_grasps(6, seed=2)
    w = torch.full((6,), 0.04, dtype=torch.float64)
    T_gt = grasp_from_contact(p, b, a, w)
    labels = torch.tensor([True, True, True, False, False, False])
    logit = torch.where(labels, 30.0, -30.0).double()
    out = {"logit": logit.view(1, 1, 6), "baseline": T_gt[:, :3, 0].view(1, 1, 6, 3),
           "approach": T_gt[:, :3, 2].view(1, 1, 6, 3), "width": w.view(1, 1, 6)}
    losses = grasp_losses(p.view(1, 1, 6, 3), out, _batch_for(T_gt, p, labels))
    assert float(losses["bce"]) < 1e-10 and float(losses["adds"]) < 1e-10 and float(losses["width"]) < 1e-12
    out["approach"] = -out["approach"]
    worse = grasp_losses(p.view(1, 1, 6, 3), out, _batch_for(T_gt, p, labels))
    assert float(worse["adds"]) > 0.05
