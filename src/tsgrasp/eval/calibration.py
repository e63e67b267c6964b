"""Temperature scaling of grasp confidences (Guo et al. 2017): one scalar ``T`` per model, fitted on
validation data by minimising the binary cross-entropy of ``sigmoid(logit / T)``, shipped in the model
record (``calibration.temperature``) and applied by ``GraspHeads`` so that ``threshold=0.5`` means a
grasp is more likely good than not.

Only the validation split (held-out objects of the training set) is used: fitting on test scenes would
tune on them.
"""

from __future__ import annotations

import logging
import math

import numpy as np
import torch
from torch import Tensor

from ..data.dataset import GraspDataset, poses_of
from .methods import Method
from .metrics import calibration_counts, expected_calibration_error, labels_at
from .scoring import window_of

log = logging.getLogger(__name__)


def collect_logits(method: Method, ds: GraspDataset, n: int, seed: int = 0) -> tuple[Tensor, Tensor]:
    """Raw confidence logits ``(M,)`` and labels ``(M,)`` of ``method`` at its points on ``n`` evenly spaced
    examples of ``ds`` (the model's temperature is left out, so a refit starts from the network's logits)."""
    heads = method.model.heads
    saved, heads.temperature = heads.temperature, 1.0
    logits, labels = [], []
    try:
        for i in np.linspace(0, len(ds) - 1, min(n, len(ds))).round().astype(int):
            ex = ds[int(i)]
            pred = method.predict(window_of(ex), torch.Generator().manual_seed(seed + int(i)), poses_of(ex))
            conf = pred.grasp_conf.double().clamp(1e-12, 1 - 1e-12)
            logits.append(torch.log(conf) - torch.log1p(-conf))
            newest_labels = ex["labels"][-1][ex["point_valid"][-1]].numpy()
            if method.dense:
                labels.append(torch.from_numpy(newest_labels.astype(np.float64)))
            else:
                contacts = ex["contacts"].numpy()
                labels.append(torch.from_numpy(labels_at(pred.positions.numpy(), contacts).astype(np.float64)))
    finally:
        heads.temperature = saved
    return torch.cat(logits), torch.cat(labels)


def fit_temperature(logits: Tensor, labels: Tensor) -> float:
    """The ``T`` in [0.05, 20] minimising mean BCE of ``sigmoid(logits / T)`` (golden-section search on log T;
    the loss is convex in 1/T)."""
    if len(logits) == 0 or labels.min() == labels.max():
        raise ValueError(f"fit_temperature: expected logits of both classes, got {len(logits)} points with "
                         f"{int(labels.sum())} positives")
    x, y = logits.double(), labels.double()

    def nll(log_t: float) -> float:
        return float(torch.nn.functional.binary_cross_entropy_with_logits(x / math.exp(log_t), y))

    lo, hi = math.log(0.05), math.log(20.0)
    g = (math.sqrt(5) - 1) / 2
    a, b = hi - g * (hi - lo), lo + g * (hi - lo)
    fa, fb = nll(a), nll(b)
    for _ in range(60):
        if fa < fb:
            hi, b, fb = b, a, fa
            a = hi - g * (hi - lo)
            fa = nll(a)
        else:
            lo, a, fa = a, b, fb
            b = lo + g * (hi - lo)
            fb = nll(b)
    return math.exp((lo + hi) / 2)


def ece_at(logits: Tensor, labels: Tensor, temperature: float = 1.0) -> float:
    """Expected calibration error (10 bins) of ``sigmoid(logits / temperature)``."""
    conf = torch.sigmoid(logits.double() / temperature).numpy()
    return expected_calibration_error(calibration_counts(conf, labels.numpy()))


def calibrate(method: Method, ds: GraspDataset, n: int, seed: int = 0) -> dict:
    """Fit a temperature on ``n`` validation examples; returns the record shipped as ``calibration``."""
    logits, labels = collect_logits(method, ds, n, seed)
    t = fit_temperature(logits, labels)
    record = {"temperature": t, "fitted_on": f"{ds.split} split, {min(n, len(ds))} examples", "points": len(labels),
              "positives": int(labels.sum()), "ece_before": ece_at(logits, labels),
              "ece_after": ece_at(logits, labels, t)}
    log.info("%s: temperature %.3f (ECE %.4f -> %.4f)", method.name, t, record["ece_before"], record["ece_after"])
    return record
