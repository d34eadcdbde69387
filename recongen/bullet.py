"""pybullet, imported without the build-time banner its C code prints (on stderr), which is the CLI's."""

from __future__ import annotations

import ctypes
import os
import sys
from types import ModuleType


def _import_quietly() -> ModuleType:
    if "pybullet" in sys.modules:
        return sys.modules["pybullet"]
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.dup2(devnull, 2)
    try:
        import pybullet

        ctypes.CDLL(None).fflush(None)  # whatever C's stdio still buffers goes to /dev/null too
    finally:
        for fd, old in zip((1, 2), saved, strict=True):
            os.dup2(old, fd)
            os.close(old)
        os.close(devnull)
    return pybullet


pybullet = _import_quietly()
