"""Batch-norm statistics re-estimated with a network's current weights."""

from __future__ import annotations

import contextlib
import itertools

import torch
from torch import nn
from torch.utils.data import DataLoader

from recontrain.training.losses import forward_of, to_device


@torch.no_grad()
def recalibrate_batch_norm(
    name: str,
    net: nn.Module,
    loader: DataLoader,
    device: torch.device,
    batches: int,
    amp: torch.autocast | None = None,
) -> int:
    """Re-estimate the running statistics of the trainable batch-norm layers as plain averages over `batches`
    training batches, with the weights as they now are and dropout off. Over a few hundred steps the running
    averages trail fast-moving weights, far enough to empty PointSDF's meshes
    (docs/experiments.md, "Batch-norm recalibration after each epoch"). A frozen encoder keeps its
    statistics. Returns the batches used."""
    norms = [m for m in net.modules() if isinstance(m, nn.modules.batchnorm._BatchNorm)]
    norms = [m for m in norms if any(p.requires_grad for p in m.parameters())]
    if not norms or batches <= 0:
        return 0
    net.eval()  # dropout off; only the layers being re-estimated use batch statistics
    momenta = [m.momentum for m in norms]
    for m in norms:
        m.reset_running_stats()
        m.momentum = None  # None: a cumulative average over the batches
        m.train()
    used = 0
    for batch in itertools.islice(loader, batches):
        with amp or contextlib.nullcontext():
            forward_of(name, net, to_device(batch, device))
        used += 1
    for m, momentum in zip(norms, momenta, strict=True):
        m.momentum = momentum
    net.eval()
    return used
