"""Batch-norm statistics re-estimated as plain averages."""

from __future__ import annotations

import torch

from recontrain.models.voxelcnn import VoxelCNN
from recontrain.training.batch_norm import recalibrate_batch_norm


def test_batch_norm_recalibration_averages_the_batches() -> None:
    torch.manual_seed(0)
    net = VoxelCNN()
    norms = [m for m in net.modules() if isinstance(m, torch.nn.modules.batchnorm._BatchNorm)]
    frozen, trained = norms[0], norms[1:]
    frozen.requires_grad_(False)
    frozen.running_mean.fill_(7.0)  # a frozen layer (a `fixed` net's encoder) keeps its statistics
    for m in trained:
        m.running_mean.fill_(5.0)  # stale
    seen: dict[int, list[torch.Tensor]] = {id(m): [] for m in trained}
    hooks = [m.register_forward_hook(lambda m, x, _: seen[id(m)].append(x[0].detach())) for m in trained]
    clouds = [{"points": torch.rand(64, 3) - 0.5} for _ in range(8)]
    loader = torch.utils.data.DataLoader(clouds, 4)
    used = recalibrate_batch_norm("voxelcnn", net, loader, torch.device("cpu"), 5)
    for h in hooks:
        h.remove()
    assert used == 2 and not net.training
    assert torch.all(frozen.running_mean == 7.0)
    for m in trained:
        inputs = torch.cat(seen[id(m)])  # [N, C, ...]: the mean over everything but the channel
        expected = inputs.transpose(0, 1).flatten(1).mean(1)
        assert torch.allclose(m.running_mean, expected, atol=1e-5)
        assert m.momentum == 0.1  # restored for the next epoch's training
