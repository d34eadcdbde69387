"""glibc's allocator set to keep freed memory: a freed tensor's pages serve the next one."""

import platform
import resource

import pytest
import torch

from recontrain.training.allocator import retain_freed_memory

glibc = pytest.mark.skipif(
    platform.system() != "Linux" or platform.libc_ver()[0] != "glibc", reason="glibc's mallopt"
)


@glibc
def test_freed_tensors_pages_are_reused() -> None:
    assert retain_freed_memory()
    assert retain_freed_memory()  # once per process: a second call changes nothing and says so
    for _ in range(3):  # 48 MB, above glibc's largest mmap threshold: the heap grows, in one or two rounds
        torch.ones(12_000_000).sum()
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(5):
        torch.ones(12_000_000).sum()
    # mapped afresh, each would fault in its 11,700 pages again
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before
    assert faults < 2_000
