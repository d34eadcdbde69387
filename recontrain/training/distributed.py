"""Multi-process training under torchrun (DDP): the rank from torchrun's environment, the process group, and
helpers so that rank 0 alone writes while every rank sees the same sums."""

from __future__ import annotations

import os

import torch
import torch.distributed as dist
from torch import nn


def world_size() -> int:
    return int(os.environ.get("WORLD_SIZE", "1"))


def rank() -> int:
    return int(os.environ.get("RANK", "0"))


def is_main() -> bool:
    """Whether this process writes checkpoints, metrics and logs (rank 0, or the only process)."""
    return rank() == 0


def pick_device(name: str) -> torch.device:
    """'auto' is CUDA when present; under torchrun each rank takes the GPU of its LOCAL_RANK."""
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    device = torch.device(name)
    if device.type == "cuda" and device.index is None and world_size() > 1:
        device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))
    return device


def init(device: torch.device) -> bool:
    """Join torchrun's process group (NCCL on GPUs, gloo on CPUs); False when running as one process."""
    if world_size() <= 1:
        return False
    if not dist.is_initialized():
        if device.type == "cuda":
            torch.cuda.set_device(device)
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    return True


def barrier() -> None:
    if dist.is_initialized():
        dist.barrier()


def sum_across(values: list[float], device: torch.device) -> list[float]:
    """Element-wise sums over all ranks (the values themselves when running alone)."""
    if not dist.is_initialized():
        return values
    t = torch.tensor(values, dtype=torch.float64, device=device)
    dist.all_reduce(t)
    return t.tolist()


def gather_across(values: list[float]) -> list[float]:
    """Every rank's values concatenated in rank order (the values themselves when running alone)."""
    if not dist.is_initialized():
        return values
    parts: list[list[float]] = [[] for _ in range(dist.get_world_size())]
    dist.all_gather_object(parts, values)
    return [v for part in parts for v in part]


def average_batch_norm(net: nn.Module) -> None:
    """Every batch norm's running mean and variance averaged over the ranks (nothing when running alone):
    each rank re-estimates them on its own part of the batches (`recalibrate_batch_norm`), and validation
    and the checkpoint need one model. Equal counts of batches a rank make the average the statistics of
    all of them, as one process would estimate them."""
    if not dist.is_initialized():
        return
    for m in net.modules():
        if isinstance(m, nn.modules.batchnorm._BatchNorm) and m.running_mean is not None:
            for buffer in (m.running_mean, m.running_var):
                dist.all_reduce(buffer)
                buffer /= dist.get_world_size()
