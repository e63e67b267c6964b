"""Training data loading: persistent prefetching workers, and the share of each step spent waiting for data.

A ``DataLoader`` made anew every epoch starts its worker processes anew (seconds each, every epoch, while
the trainer waits). Here one loader lives for the whole run: the batch sampler is told the epoch (and, when
resuming, the first batch) before each pass, and every index it yields carries its epoch, so a worker's copy
of the dataset renders the fresh trajectories of the right epoch (``GraspDataset.set_epoch``) without being
restarted. ``num_workers`` processes keep ``prefetch_factor`` batches each ready ahead of the step.

``WaitClock`` measures what matters: the seconds a step spends blocked on the next batch, against the
step's whole time. With no workers that share is the full cost of making the examples.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator

import torch
from torch.utils.data import DataLoader, Dataset, Sampler


class EpochBatches(Sampler[list[tuple[int, int]]]):
    """Batches of one epoch at a time, from ``batches_of(epoch)``, as ``(epoch, index)`` pairs."""

    def __init__(self, batches_of: Callable[[int], list[list[int]]]) -> None:
        self.batches_of = batches_of
        self.epoch, self.first = 0, 0

    def start(self, epoch: int, first: int = 0) -> None:
        """The next pass yields ``epoch``'s batches from batch ``first`` on (a resumed run's offset)."""
        self.epoch, self.first = int(epoch), max(int(first), 0)

    def __iter__(self) -> Iterator[list[tuple[int, int]]]:
        for batch in self.batches_of(self.epoch)[self.first :]:
            yield [(self.epoch, i) for i in batch]

    def __len__(self) -> int:
        return max(len(self.batches_of(self.epoch)) - self.first, 0)


class EpochDataset(Dataset):
    """``dataset[(epoch, i)]``: item ``i`` of ``epoch`` (the wrapped dataset's ``set_epoch``, then ``[i]``)."""

    def __init__(self, dataset: Dataset) -> None:
        self.dataset = dataset

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, key: tuple[int, int]):
        epoch, i = key
        if hasattr(self.dataset, "set_epoch"):
            self.dataset.set_epoch(epoch)
        return self.dataset[i]


def make_loader(dataset: Dataset, sampler: EpochBatches, collate_fn: Callable, num_workers: int,
                prefetch_factor: int, seed: int, pin_memory: bool = False) -> DataLoader:
    """One loader for the whole run; its workers persist across epochs and prefetch ahead of the steps.

    The private generator keeps the loader from drawing the global RNG (a resumed run's dropout masks must
    match the uninterrupted run's)."""
    workers = num_workers > 0
    return DataLoader(EpochDataset(dataset), batch_sampler=sampler, collate_fn=collate_fn, num_workers=num_workers,
                      prefetch_factor=prefetch_factor if workers else None, persistent_workers=workers,
                      pin_memory=pin_memory, generator=torch.Generator().manual_seed(seed))


class WaitClock:
    """Seconds spent waiting for batches, and per step: ``wait`` (last batch) and ``step`` (since the last)."""

    def __init__(self) -> None:
        self.total_wait = self.total = 0.0
        self.wait = self.step = 0.0
        self._mark = time.perf_counter()

    def batches(self, loader: DataLoader) -> Iterator:
        """Iterate ``loader``, timing each wait for the next batch."""
        it = iter(loader)
        while True:
            t0 = time.perf_counter()
            try:
                batch = next(it)
            except StopIteration:
                return
            self.wait = time.perf_counter() - t0
            yield batch

    def tick(self) -> None:
        """A step ended: account it (its wait and its whole time since the previous tick)."""
        now = time.perf_counter()
        self.step = now - self._mark
        self._mark = now
        self.total += self.step
        self.total_wait += self.wait

    def restart(self) -> None:
        """Do not count the time since the last tick (validation, checkpoints) as step time."""
        self._mark = time.perf_counter()

    @property
    def share(self) -> float:
        """Fraction of the steps' time spent waiting for data."""
        return self.total_wait / self.total if self.total > 0 else 0.0
