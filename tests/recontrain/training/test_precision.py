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


def test_bfloat16_is_not_native_where_onednn_would_emulate_it(monkeypatch: pytest.MonkeyPatch) -> None:
    cpu = torch.device("cpu")
    monkeypatch.setattr(torch.ops.mkldnn, "_is_mkldnn_bf16_supported", lambda: True)  # any AVX512 CPU
    monkeypatch.setattr("platform.machine", lambda: "x86_64")
    monkeypatch.delenv("DNNL_MAX_CPU_ISA", raising=False)
    monkeypatch.delenv("ONEDNN_MAX_CPU_ISA", raising=False)
    for avx512_bf16, amx in ((True, False), (False, True), (False, False)):
        monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda v=avx512_bf16: v)
        monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda v=amx: v)
        assert native_bfloat16(cpu) == (avx512_bf16 or amx)  # AVX512 alone: emulated, slower than float32
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: True)
    monkeypatch.setenv("DNNL_MAX_CPU_ISA", "avx512_core")  # oneDNN held below its bfloat16 kernels
    assert not native_bfloat16(cpu)
    monkeypatch.setenv("DNNL_MAX_CPU_ISA", "AVX512_CORE_AMX")
    assert native_bfloat16(cpu)
    monkeypatch.setattr("platform.machine", lambda: "aarch64")  # there oneDNN checks the BF16 extension
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: False)
    assert native_bfloat16(cpu)
