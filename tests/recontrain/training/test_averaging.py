"""The weight average follows the weights at its decay, ramped in."""

from __future__ import annotations

import torch

from recontrain.training.averaging import WeightAverage


def test_weight_average_ramps_its_decay_then_follows_the_weights() -> None:
    net = torch.nn.Linear(2, 1)
    start = net.weight.detach().clone()
    avg = WeightAverage(net, decay=0.9)
    with torch.no_grad():
        net.weight.add_(1.0)
    avg.update(net)  # decay (1 + 1) / (10 + 1): mostly the new weights already
    assert torch.allclose(avg.net.weight, start * 2 / 11 + (start + 1) * 9 / 11)
    for _ in range(200):
        avg.update(net)
    assert torch.allclose(avg.net.weight, net.weight, atol=1e-6)
