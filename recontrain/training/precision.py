"""bfloat16 autocast, where the device computes bfloat16 natively."""

from __future__ import annotations

import os
import platform

import torch

EMULATING_ISAS = frozenset(
    {"SSE41", "AVX", "AVX2", "AVX2_VNNI", "AVX2_VNNI_2", "AVX512_CORE", "AVX512_CORE_VNNI"}
)
"""oneDNN's `DNNL_MAX_CPU_ISA` caps below AVX512_CORE_BF16: under them oneDNN emulates bfloat16."""


def native_bfloat16(device: torch.device) -> bool:
    """CUDA, or a CPU with bfloat16 instructions that oneDNN may use (x86: AVX512-BF16 or AMX; ARM: BF16):
    there the PointConv nets train faster under bfloat16 autocast (docs/experiments.md, "bfloat16 autocast
    speed-up"). oneDNN also runs bfloat16 on AVX512 CPUs without them, emulated and slower than float32
    (docs/experiments.md, "bfloat16 where it is emulated")."""
    if device.type == "cuda":
        return True
    if device.type != "cpu":
        return False
    try:
        if not torch.ops.mkldnn._is_mkldnn_bf16_supported():
            return False
    except (AttributeError, RuntimeError):  # a build without oneDNN
        return False
    cap = os.environ.get("ONEDNN_MAX_CPU_ISA") or os.environ.get("DNNL_MAX_CPU_ISA") or ""
    if cap.upper() in EMULATING_ISAS:
        return False
    if platform.machine().lower() in ("x86_64", "amd64"):  # there oneDNN's check is AVX512 (BW, VL, DQ) alone
        return torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported()
    return True  # elsewhere (ARM) oneDNN's check is the BF16 extension itself


def autocast_for(device: torch.device, enabled: bool) -> torch.autocast:
    """The training steps' bfloat16 autocast (off unless enabled and native on this device)."""
    return torch.autocast(device.type, torch.bfloat16, enabled=enabled and native_bfloat16(device))
