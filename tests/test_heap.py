import resource

import numpy as np

from tsgrasp import heap
from tsgrasp.stream import DetectorConfig


def faults_of_fresh_block(nbytes: int) -> int:
    """Minor page faults of allocating, writing and freeing one ``nbytes`` block."""
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    block = np.ones(nbytes // 8)
    del block
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before


def test_retained_heap_reuses_large_blocks_without_page_faults():
    nbytes = 64 << 20  # above glibc's 32 MB mmap threshold cap
    assert heap.retain_freed_memory() is True  # the test machines run glibc
    assert heap.retain_freed_memory() is True  # idempotent
    faults_of_fresh_block(nbytes)  # grows the heap once
    # with the default heap every such block is a fresh mmap and faults its pages in again: 16 384 of 4 kB, or
    # (measured here, with transparent huge pages) ~540; a retained block is reused as it is
    assert faults_of_fresh_block(nbytes) < nbytes // (2 << 20)


def test_detector_retains_by_default():
    assert DetectorConfig().retain_memory is True
