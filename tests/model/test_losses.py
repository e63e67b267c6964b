import numpy as np
import pytest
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


def test_upper_edge_decoding_never_opens_narrower_than_a_width_of_its_bin():
    w = torch.linspace(0.0, 0.0799, 2000)
    upper = width_bin_values("upper")
    assert (upper[width_to_bin(w)] >= w).all()
    # the centre read-out is what issue 13 measured: a 7.8 mm object in bin 0 opened to 4 mm
    assert float(width_bin_values("centre")[int(width_to_bin(torch.tensor([0.0078])))]) < 0.0078
    assert np.isclose(float(upper[-1]), 0.08)


def test_heads_read_widths_with_their_configured_decoding():
    from tsgrasp.model.heads import GraspHeads, HeadConfig

    torch.manual_seed(0)
    feats = torch.randn(50, 8)
    heads = {d: GraspHeads(HeadConfig(in_dim=8, hidden=8, width_decode=d)).eval() for d in ("upper", "centre")}
    heads["centre"].load_state_dict(heads["upper"].state_dict())
    out = {d: h(feats) for d, h in heads.items()}
    k = out["upper"]["width_logits"].argmax(-1)
    assert torch.equal(out["upper"]["width"], width_bin_values("upper")[k])
    assert torch.equal(out["centre"]["width"], width_bin_values("centre")[k])
    with pytest.raises(ValueError, match="width_decode"):
        HeadConfig(width_decode="mean")


def test_quantile_decoding_opens_to_the_bin_reaching_the_quantile():
    from tsgrasp.model.heads import GraspHeads, HeadConfig, quantile_bin

    # a row whose bins hold 0.5, 0.3, 0.2: the most likely bin is 0, the cumulative 0.8 is reached at bin 1
    logits = torch.log(torch.tensor([[0.5, 0.3, 0.2] + [1e-9] * 7]))
    assert quantile_bin(logits, 0.5).item() == 0
    assert quantile_bin(logits, 0.8).item() == 1
    assert quantile_bin(logits, 0.9).item() == 2
    torch.manual_seed(0)
    feats = torch.randn(200, 8)
    upper = GraspHeads(HeadConfig(in_dim=8, hidden=8, width_decode="upper")).eval()
    wide = GraspHeads(HeadConfig(in_dim=8, hidden=8, width_decode="quantile", width_quantile=0.95)).eval()
    wide.load_state_dict(upper.state_dict())
    a, b = upper(feats), wide(feats)
    # brute force: the smallest k whose cumulative probability reaches q, read as k's upper edge
    p = torch.softmax(b["width_logits"].double(), -1).cumsum(-1)
    k = torch.tensor([int(next((j for j in range(10) if p[i, j] >= 0.95), 9)) for i in range(len(p))])
    assert torch.equal(b["width"], width_bin_values("upper")[k])
    assert torch.equal(a["width_logits"], b["width_logits"])
    # above q = 0.9 the quantile bin is never before the most likely one: the mass before the mode would be
    # >= q, so one of those <= 9 bins would hold >= q / 9 > 1 - q >= the mode's own probability
    assert (b["width"] >= a["width"]).all()
    with pytest.raises(ValueError, match="width_quantile"):
        HeadConfig(width_decode="quantile", width_quantile=1.0)
