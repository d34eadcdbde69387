"""The learning rate by epoch: the papers' schedules, or a cosine."""

from __future__ import annotations

import math

import torch


def schedule_for(
    name: str, opt: torch.optim.Optimizer, epochs: int, cosine: bool
) -> torch.optim.lr_scheduler.LRScheduler:
    """The learning rate by epoch: the papers' (constant for the reconstruction nets, Lu et al.'s steps for
    the grasp nets), or with `cosine` a half cosine from lr down to 0 over the run's epochs."""
    if cosine:
        return torch.optim.lr_scheduler.LambdaLR(opt, lambda e: 0.5 * (1 + math.cos(math.pi * e / epochs)))
    if name.startswith("grasp"):  # Lu et al.: lr / 10 at epoch 30, / 100 at 60
        return torch.optim.lr_scheduler.MultiStepLR(opt, milestones=[30, 60], gamma=0.1)
    return torch.optim.lr_scheduler.LambdaLR(opt, lambda _: 1.0)
