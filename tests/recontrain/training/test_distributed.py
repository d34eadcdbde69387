"""Multi-process helpers on a 2-rank gloo group in this machine's processes."""

from __future__ import annotations

from pathlib import Path

import torch
import torch.distributed as dist
import torch.multiprocessing as mp
from torch import nn

from recontrain.training.distributed import average_batch_norm


def _rank(rank: int, init: str, out: str) -> None:
    dist.init_process_group("gloo", init_method=init, rank=rank, world_size=2)
    try:
        net = nn.Sequential(nn.Linear(3, 4), nn.BatchNorm1d(4))
        net[1].running_mean.fill_(float(rank))  # as if each rank had re-estimated them on its own batches
        net[1].running_var.fill_(1.0 + 2 * rank)
        average_batch_norm(net)
        torch.save({k: v for k, v in net.state_dict().items() if "running" in k}, f"{out}.{rank}")
    finally:
        dist.destroy_process_group()


def test_ranks_end_with_the_average_of_their_batch_norm_statistics(tmp_path: Path) -> None:
    init = f"file://{tmp_path / 'rendezvous'}"
    mp.spawn(_rank, args=(init, str(tmp_path / "stats")), nprocs=2, join=True)
    for rank in (0, 1):
        stats = torch.load(tmp_path / f"stats.{rank}")
        assert torch.equal(stats["1.running_mean"], torch.full((4,), 0.5))
        assert torch.equal(stats["1.running_var"], torch.full((4,), 2.0))


def test_alone_the_statistics_are_left_as_they_are() -> None:
    net = nn.BatchNorm1d(4)
    net.running_mean.fill_(3.0)
    average_batch_norm(net)
    assert torch.equal(net.running_mean, torch.full((4,), 3.0))
