"""The run lock: one driver per run, or per slice of it; refusals name the holder."""

from __future__ import annotations

import contextlib
import json
import os
import socket
import time
from pathlib import Path
from typing import Any

from pipelines.errors import LockHeld

WHOLE = ".lock"


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    # A killed child nobody has reaped yet is a zombie: it holds nothing.
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return True
    return state != "Z"


def lock_name(shard_slice: tuple[int, int] | None) -> str:
    if shard_slice is None or shard_slice[1] == 1:
        return WHOLE
    return f".lock.slice-{shard_slice[0]}-of-{shard_slice[1]}"


class RunLock:
    """An O_EXCL lock file in the run directory; a stale one (same host, dead pid) is taken over."""

    def __init__(self, root: Path, shard_slice: tuple[int, int] | None = None):
        self.root = root
        self.path = root / lock_name(shard_slice)
        self.info: dict[str, Any] = {
            "host": socket.gethostname(),
            "pid": os.getpid(),
            "started": time.strftime("%Y-%m-%d %H:%M:%S"),
            "slice": self.path.name,
        }
        self.note = ""

    def _holder(self, path: Path) -> dict[str, Any] | None:
        try:
            return json.loads(path.read_text())
        except (OSError, ValueError):
            return None

    def _is_stale(self, holder: dict[str, Any]) -> bool:
        return holder.get("host") == self.info["host"] and not pid_alive(int(holder.get("pid", -1)))

    def _refuse(self, path: Path, holder: dict[str, Any]) -> LockHeld:
        return LockHeld(
            f"run {self.root} is locked by pid {holder.get('pid')} on {holder.get('host')} "
            f"(since {holder.get('started')}, {path.name}); wait for it, "
            f"or delete {path} if that process is gone"
        )

    def _create(self) -> bool:
        try:
            fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            return False
        with os.fdopen(fd, "w") as f:
            json.dump(self.info, f)
        return True

    def acquire(self) -> RunLock:
        self.root.mkdir(parents=True, exist_ok=True)
        if not self._create():
            holder = self._holder(self.path) or {}
            if not self._is_stale(holder):
                raise self._refuse(self.path, holder)
            self.note = f"took over the stale lock of pid {holder.get('pid')} (no longer running)"
            self.path.unlink(missing_ok=True)
            if not self._create():
                raise self._refuse(self.path, self._holder(self.path) or {})
        self._check_conflicts()
        return self

    def _check_conflicts(self) -> None:
        """A whole-run driver excludes every slice driver and the reverse (created first, then checked)."""
        others = list(self.root.glob(".lock.slice-*")) if self.path.name == WHOLE else [self.root / WHOLE]
        for other in others:
            if other == self.path or not other.exists():
                continue
            holder = self._holder(other) or {}
            if holder and self._is_stale(holder):
                with contextlib.suppress(OSError):
                    other.unlink()
                continue
            self.release()
            raise self._refuse(other, holder)

    def release(self) -> None:
        holder = self._holder(self.path)
        if holder and holder.get("pid") == self.info["pid"] and holder.get("host") == self.info["host"]:
            self.path.unlink(missing_ok=True)

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()
