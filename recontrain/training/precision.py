"""bfloat16 autocast, where the device computes bfloat16 natively."""

from __future__ import annotations

import torch


def native_bfloat16(device: torch.device) -> bool:
    """CUDA, or a CPU whose oneDNN has bfloat16 kernels (AVX512-BF16 or AMX): there the PointConv nets train
    faster under bfloat16 autocast (docs/experiments.md, "bfloat16 autocast speed-up"); elsewhere it is
    emulated and slower."""
    if device.type == "cuda":
        return True
    try:
        return device.type == "cpu" and bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):  # a build without oneDNN
        return False


def autocast_for(device: torch.device, enabled: bool) -> torch.autocast:
    """The training steps' bfloat16 autocast (off unless enabled and native on this device)."""
    return torch.autocast(device.type, torch.bfloat16, enabled=enabled and native_bfloat16(device))
