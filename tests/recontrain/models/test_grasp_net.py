"""The grasp classifier: the classes weighed alike in its loss; the geometry-blind baseline sees no cloud."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from recontrain.models.factory import build_network
from recontrain.models.grasp_net import GraspNet


def test_balanced_loss_weighs_the_classes_alike() -> None:
    net = GraspNet(None)
    labels = torch.tensor([1.0, 0.0, 0.0, 0.0])
    net.set_statistics(torch.randn(4, 14), torch.rand(4, 3), labels)
    assert net.pos_weight.item() == 3.0  # three negatives per positive
    logits = torch.zeros(4)
    per = torch.nn.functional.binary_cross_entropy_with_logits(logits, labels, reduction="none")
    assert net.loss(logits, labels).item() == pytest.approx(
        ((per * torch.tensor([3.0, 1, 1, 1])).mean()).item()
    )


def test_the_geometry_blind_baseline_sees_no_cloud(tmp_path: Path) -> None:
    net = build_network("grasp-blind", tmp_path).eval()
    assert isinstance(net, GraspNet) and net.encoder is None and net.embedding_size == 0
    extent, config = torch.rand(5, 3), torch.randn(5, 14)
    a = net(torch.rand(5, 100, 3), extent, config)
    b = net(torch.rand(5, 100, 3) * 3, extent, config)  # other clouds of the same size
    assert torch.equal(a, b)
    assert not torch.equal(a, net(torch.rand(5, 100, 3), extent * 2, config))  # the size it does see
