import pytest
import torch

from tsgrasp import threads


@pytest.mark.parametrize(("free", "cap", "want"), [(1.95, 2, 2), (1.8, 2, 2), (1.6, 2, 1), (1.0, 2, 1),
                                                   (0.0, 2, 1), (7.9, 4, 4), (3.0, 8, 3)])
def test_threads_for_free_cores(free, cap, want):
    assert threads.threads_for(free, cap) == want


def test_proc_files_are_parsed(tmp_path, monkeypatch):
    stat = tmp_path / "stat"
    stat.write_text("cpu  100 20 30 5000 7 1 2 40 0 0\ncpu0 50 10 15 2500 3 0 1 20 0 0\n")
    monkeypatch.setattr(threads.os, "sysconf", lambda name: 100)
    assert threads.machine_cpu_seconds(stat) == pytest.approx((100 + 20 + 30 + 1 + 2 + 40) / 100)
    load = tmp_path / "loadavg"
    load.write_text("1.50 1.20 0.90 3/245 12345\n")
    assert threads.runnable_others(load) == 2
    assert threads.machine_cpu_seconds(tmp_path / "missing") is None
    assert threads.runnable_others(tmp_path / "missing") is None


class FakeClock:
    """Wall time, machine CPU seconds and own CPU seconds that a test advances by hand."""

    def __init__(self, monkeypatch):
        self.wall = self.busy = self.own = 0.0
        monkeypatch.setattr(threads.time, "perf_counter", lambda: self.wall)
        monkeypatch.setattr(threads.time, "process_time", lambda: self.own)
        monkeypatch.setattr(threads, "machine_cpu_seconds", lambda: self.busy)
        monkeypatch.setattr(threads, "runnable_others", lambda: 0)

    def advance(self, wall: float, others: float, own: float) -> None:
        """``wall`` seconds pass while other processes keep ``others`` cores busy and this one ``own``."""
        self.wall += wall
        self.busy += wall * (others + own)
        self.own += wall * own


def test_auto_follows_the_other_processes_load(monkeypatch):
    clock = FakeClock(monkeypatch)
    policy = threads.ThreadPolicy("auto")
    policy.cores = 2
    assert policy.choose(2) == 2  # first estimate: nothing else runnable
    clock.advance(1.0, others=1.0, own=1.0)  # a competing CPU-bound process appears
    assert policy.choose(2) == 1
    clock.advance(0.1, others=0.0, own=1.0)  # too short to re-measure: keep the last estimate
    assert policy.choose(2) == 1
    clock.advance(1.0, others=0.05, own=1.9)  # it stopped; idle background remains
    assert policy.choose(2) == 2
    assert policy.choose(1) == 1  # never more than the caller's own setting


def test_applied_sets_and_restores_torch_threads(monkeypatch):
    FakeClock(monkeypatch)
    before = torch.get_num_threads()
    with threads.ThreadPolicy(1).applied() as n:
        assert n == 1 and torch.get_num_threads() == 1
    assert torch.get_num_threads() == before


@pytest.mark.parametrize("torch_threads", [1, 2])
def test_applied_caps_numpy_blas_threads_and_restores_them(monkeypatch, torch_threads):
    FakeClock(monkeypatch)
    monkeypatch.setattr(threads.torch, "set_num_threads", lambda n: None)  # the BLAS pool is what is tested
    pools = threads.blas_controller()
    before = [p["num_threads"] for p in pools.info()]
    with pools.limit(limits=2):  # a pool of 2 whatever the test machine's cores, so the cap must act
        # one BLAS thread whatever torch gets: its spinning workers would take a core from torch's threads
        with threads.ThreadPolicy(torch_threads).applied():
            assert [p["num_threads"] for p in pools.info()] == [1] * len(before)
        assert [p["num_threads"] for p in pools.info()] == [2] * len(before)
    assert [p["num_threads"] for p in pools.info()] == before
    assert before, "numpy's BLAS pool was not found: nothing here would be capped"


@pytest.mark.parametrize("bad", [0, -1, 1.5, "all", True])
def test_bad_thread_counts_are_named(bad):
    with pytest.raises(ValueError, match="threads: expected a positive int or 'auto'"):
        threads.ThreadPolicy(bad)
