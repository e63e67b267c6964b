"""One persistent, prefetching loader for a whole run, and the share of step time spent waiting for data."""

import csv
import os

import pytest
import torch
from torch.utils.data import Dataset

from tsgrasp.train import loading
from tsgrasp.train.loading import EpochBatches, WaitClock, make_loader


class Recorder(Dataset):
    """Items say which epoch they were made for and by which process."""

    def __init__(self) -> None:
        self.epoch = -1

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return 6

    def __getitem__(self, i: int) -> torch.Tensor:
        return torch.tensor([self.epoch, i, os.getpid()])


def batches_of(epoch: int) -> list[list[int]]:
    order = [(i + epoch) % 6 for i in range(6)]  # a different order every epoch
    return [order[k : k + 2] for k in range(0, 6, 2)]


def collate(items):
    return torch.stack(items)


@pytest.mark.parametrize("workers", [0, 2])
def test_every_epoch_gets_its_own_items_from_the_same_workers(workers):
    sampler = EpochBatches(batches_of)
    loader = make_loader(Recorder(), sampler, collate, num_workers=workers, prefetch_factor=2, seed=0)
    pids = set()
    for epoch in range(3):
        sampler.start(epoch)
        got = [b for b in loader]
        assert [b[:, 1].tolist() for b in got] == batches_of(epoch)
        assert all((b[:, 0] == epoch).all() for b in got)  # fresh orbits of the right epoch
        pids |= {int(p) for b in got for p in b[:, 2]}
    assert len(pids) == max(workers, 1)  # workers persist: 2 processes for 3 epochs, not 6
    assert (os.getpid() in pids) == (workers == 0)


def test_a_resumed_epoch_starts_at_its_batch():
    sampler = EpochBatches(batches_of)
    sampler.start(1, first=2)
    assert list(sampler) == [[(1, k) for k in batches_of(1)[2]]] and len(sampler) == 1


def test_wait_clock_shares_waiting_against_step_time(monkeypatch):
    now = [0.0]
    monkeypatch.setattr(loading.time, "perf_counter", lambda: now[0])

    class Slow:
        def __iter__(self):
            for k in range(3):
                now[0] += 0.5 if k == 0 else 0.1  # the first batch waits on the workers' start
                yield k

    clock = WaitClock()
    for _ in clock.batches(Slow()):
        now[0] += 0.9  # the step itself
        clock.tick()
    assert clock.total == pytest.approx(1.4 + 1.0 + 1.0)
    assert clock.share == pytest.approx(0.7 / 3.4)
    now[0] += 5.0  # validation
    clock.restart()
    assert clock.total == pytest.approx(3.4)


def test_the_trainer_logs_its_data_wait(tmp_path, monkeypatch):
    from tsgrasp.data.generate import generate
    from tsgrasp.train import presets
    from tsgrasp.train.trainer import TrainConfig, train

    from ..conftest import tiny_config
    from .test_trainer import tiny_preset

    data = tiny_config(tmp_path / "data", scenes=2, split_fractions=(1.0, 0.0, 0.0))
    for _ in generate(data):
        pass
    monkeypatch.setitem(presets.PRESETS, "tiny", tiny_preset)
    summary = train(TrainConfig(data=data.out, preset="tiny", out=tmp_path / "run", max_steps=3, log_every=1,
                                val_examples=0, num_workers=1))
    assert 0 <= summary["data_wait_share"] < 1
    rows = list(csv.DictReader((tmp_path / "run" / "train.csv").open()))
    assert len(rows) == 3 and all(0 <= float(r["data_s"]) <= float(r["step_s"]) for r in rows)
    with pytest.raises(ValueError, match="prefetch_factor >= 1"):
        TrainConfig(prefetch_factor=0)
