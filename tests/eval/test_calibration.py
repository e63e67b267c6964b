import numpy as np
import pytest
import torch

from tsgrasp.eval.calibration import calibrate, ece_at, fit_temperature
from tsgrasp.eval.methods import Method


def test_fit_temperature_recovers_the_temperature_that_made_the_labels():
    g = torch.Generator().manual_seed(0)
    z = torch.randn(200_000, generator=g, dtype=torch.float64) * 4
    labels = torch.bernoulli(torch.sigmoid(z / 2.5), generator=g)
    t = fit_temperature(z, labels)
    assert abs(t - 2.5) < 0.08
    assert ece_at(z, labels, t) < 0.5 * ece_at(z, labels)


def test_fit_temperature_refuses_a_single_class():
    with pytest.raises(ValueError, match="both classes"):
        fit_temperature(torch.zeros(10), torch.zeros(10))


def test_calibrate_fits_from_raw_logits_and_leaves_the_model_as_it_was(tiny_dataset):
    from tsgrasp.data.dataset import DatasetConfig, GraspDataset

    from .test_report import tiny_loader

    ds = GraspDataset(tiny_dataset.out, None, DatasetConfig(frames=1, points_per_frame=800))
    model = tiny_loader("tsgrasp-1").eval()
    model.heads.temperature = 3.0
    rec = calibrate(Method("tsgrasp-1", model), ds, n=2)
    assert model.heads.temperature == 3.0
    assert 0.05 <= rec["temperature"] <= 20 and rec["points"] > 0
    assert 0 < rec["positives"] < rec["points"] and np.isfinite([rec["ece_before"], rec["ece_after"]]).all()
