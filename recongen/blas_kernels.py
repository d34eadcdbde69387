"""One set of OpenBLAS kernels on every x86-64 CPU with AVX2: the heuristic planner's hand poses come from
OpenBLAS's products, and the closing hand's contacts turn their last bits into other grasp labels, so a seed
makes the same data only where OpenBLAS runs the same kernels (docs/reference.md, "blas-kernels"). Imports
nothing that loads numpy: it must run before numpy does."""

from __future__ import annotations

import os
import platform
import sys
import warnings

PINNED_CORE = "Haswell"
"""The AVX2 + FMA kernels: the oldest that every x86-64 CPU since 2013 (Intel) and 2017 (AMD) runs."""


def has_avx2_fma() -> bool:
    """Whether the CPU lists AVX2 and FMA, which the Haswell kernels need (Linux: /proc/cpuinfo; else no)."""
    try:
        with open("/proc/cpuinfo") as info:
            for line in info:
                if line.startswith("flags"):
                    flags = set(line.split(":", 1)[1].split())
                    return {"avx2", "fma"} <= flags
    except OSError:
        pass
    return False


def pin_blas_kernels() -> str | None:
    """Set OPENBLAS_CORETYPE to Haswell unless the user set it, the CPU cannot run those kernels, or numpy
    (and so OpenBLAS) is loaded already, which is warned about; returns the core type now asked for."""
    if "OPENBLAS_CORETYPE" in os.environ:
        return os.environ["OPENBLAS_CORETYPE"]
    if platform.machine().lower() not in ("x86_64", "amd64") or not has_avx2_fma():
        return None
    if "numpy" in sys.modules:
        warnings.warn(
            "numpy was imported before recon-grasp: OpenBLAS kept this CPU's own kernels, so grasp labels "
            f"may differ from another CPU's; set OPENBLAS_CORETYPE={PINNED_CORE} before starting Python",
            RuntimeWarning,
            stacklevel=2,
        )
        return None
    os.environ["OPENBLAS_CORETYPE"] = PINNED_CORE  # inherited by every worker process, spawned or forked
    return PINNED_CORE
