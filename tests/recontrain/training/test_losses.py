"""The training losses."""

from __future__ import annotations

import pytest
import torch

from recontrain.training.losses import loss_of


class _Fixed(torch.nn.Module):
    """A 'network' that outputs given SDFs, whatever the cloud and queries."""

    def __init__(self, sdf: torch.Tensor):
        super().__init__()
        self.sdf = torch.nn.Parameter(sdf.clone())

    def forward(self, points: torch.Tensor, queries: torch.Tensor, geometry: object = None) -> torch.Tensor:
        return self.sdf


def test_clamped_l1_ignores_errors_beyond_the_clamp_and_weighs_near_points_alike() -> None:
    out = torch.tensor([[0.30, 0.50, 0.01, -0.02, 0.30]])
    label = torch.tensor([[0.60, 0.20, -0.01, -0.02, -0.05]])
    batch = {"points": torch.zeros(1, 5, 3), "queries": torch.zeros(1, 5, 3), "sdf": label}
    net = _Fixed(out)
    assert loss_of("pointsdf", net, batch).item() == pytest.approx(((out - label) ** 2).mean().item())
    # both far points lie beyond 0.1 on their label's side: no loss; the near pair differs by 0.02; a
    # prediction beyond the clamp on the wrong side counts in full and is pulled back
    loss = loss_of("pointsdf", net, batch, sdf_clamp=0.1)
    assert loss.item() == pytest.approx((0.02 + 0.35) / 5)
    loss.backward()
    assert net.sdf.grad is not None
    assert net.sdf.grad[0, :2].abs().max() == 0
    assert net.sdf.grad[0, 2] == pytest.approx(0.2) and net.sdf.grad[0, 4] == pytest.approx(0.2)
