"""bfloat16 only where the device has it natively."""

from __future__ import annotations

import pytest
import torch

from recontrain.models.voxelcnn import VoxelCNN
from recontrain.training.losses import loss_of
from recontrain.training.precision import autocast_for, native_bfloat16


def test_bfloat16_autocast_only_where_native_and_losses_stay_float32(monkeypatch: pytest.MonkeyPatch) -> None:
    cpu = torch.device("cpu")
    layer = torch.nn.Linear(3, 2)
    x = torch.rand(4, 3)
    with autocast_for(cpu, enabled=False):
        assert layer(x).dtype == torch.float32
    with autocast_for(cpu, enabled=True):
        want = torch.bfloat16 if native_bfloat16(cpu) else torch.float32
        assert layer(x).dtype == want
        net = VoxelCNN()
        batch = {"points": torch.rand(2, 64, 3) - 0.5, "occupancy": torch.zeros(2, 32, 32, 32)}
        assert loss_of("voxelcnn", net, batch).dtype == torch.float32
    monkeypatch.setattr(torch.ops.mkldnn, "_is_mkldnn_bf16_supported", lambda: False)
    assert not native_bfloat16(cpu)  # an older CPU: `train.amp` is ignored, not emulated
    with autocast_for(cpu, enabled=True):
        assert layer(x).dtype == torch.float32
