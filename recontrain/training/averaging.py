"""An exponential moving average of a network's weights, validated and checkpointed in place of the last
weights where `train.<model>.ema` asks for it."""

from __future__ import annotations

import copy

import torch
from torch import nn


class WeightAverage:
    """An exponential moving average of a network's weights (Polyak averaging), the decay ramped up as
    (1 + t) / (10 + t) over the first steps so the average does not hold on to the initial weights.

    Why: over a few hundred steps the last weights of PointSDF swing from step to step, and so do the sign
    of its SDF at thin parts and its test IoU (docs/experiments.md, "EMA of the weights"). Batch-norm
    statistics are not averaged; they are re-estimated for the average.
    """

    def __init__(self, net: nn.Module, decay: float):
        self.decay, self.steps = decay, 0
        self.net = copy.deepcopy(net)  # requires_grad as the net's: batch-norm re-estimation goes by it

    @torch.no_grad()
    def update(self, net: nn.Module) -> None:
        self.steps += 1
        d = min(self.decay, (1 + self.steps) / (10 + self.steps))
        for avg, p in zip(self.net.parameters(), net.parameters(), strict=True):
            avg.lerp_(p.detach(), 1 - d)
