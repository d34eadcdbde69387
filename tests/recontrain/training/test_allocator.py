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
    # 48 MB, above glibc's largest mmap threshold. The heap grows for a few rounds, as small blocks settle in
    # the freed space (2-5 rounds here, with 1 or 2 threads), then every round reuses pages already there
    rounds = []
    for _ in range(12):
        before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        torch.ones(12_000_000).sum()
        rounds.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
    # mapped afresh, each round would fault in its 11,700 pages again
    assert sum(rounds[-4:]) < 2_000, rounds
