"""Storage faults injected at the k-th write of this process: an OSError raised inside the real call."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

WRITE_FLAGS = os.O_WRONLY | os.O_RDWR


class FaultInjector:
    """An audit hook (`sys.addaudithook`) that counts the writes under a folder, opens for writing, renames
    and mkdirs, and makes the k-th one raise OSError(code), as the kernel would on a full disk (ENOSPC) or a
    folder the job may not write (EACCES). The hook runs inside the audited call, so the code under test
    meets the fault where it would meet a real one. Python cannot remove an audit hook, so one instance is
    installed per process and armed or disarmed."""

    _installed: FaultInjector | None = None

    def __init__(self) -> None:
        self.root: str | None = None
        self.at, self.code, self.count = 0, 0, 0
        self.fired: tuple[str, str] | None = None

    @classmethod
    def installed(cls) -> FaultInjector:
        if cls._installed is None:
            cls._installed = cls()
            sys.addaudithook(cls._installed)
        return cls._installed

    def arm(self, root: Path, at: int = 0, code: int = 0) -> None:
        """Count writes under `root`; the `at`-th raises OSError(code) (0: count only)."""
        self.root, self.at, self.code, self.count, self.fired = str(root), at, code, 0, None

    def disarm(self) -> int:
        """Stop, returning how many writes were counted."""
        self.root = None
        return self.count

    def __call__(self, event: str, args: tuple[Any, ...]) -> None:
        if self.root is None:
            return
        if event == "open":
            path, flags = args[0], args[2]
            if not isinstance(flags, int) or not flags & WRITE_FLAGS:
                return
        elif event == "os.rename":
            path = args[0]
        elif event == "os.mkdir":
            path = args[0]
            if os.path.exists(path):
                return  # the kernel answers EEXIST first, which mkdir(exist_ok=True) expects
        else:
            return
        if not isinstance(path, str | os.PathLike) or not os.fspath(path).startswith(self.root):
            return
        self.count += 1
        if self.count == self.at:
            self.fired = (event, os.fspath(path))
            raise OSError(self.code, os.strerror(self.code), os.fspath(path))
