"""The run lock: one driver per run, or per slice of it; refusals name the holder.

Each driver holds an flock on its lock file for its lifetime. The kernel (or the NFS server) drops it when the
process ends, however it ends (kill -9, a lost node), so there is no stale lock to detect or break. The file
keeps the holder's host and pid, to name in a refusal. A whole-run driver excludes every slice driver; two
slice drivers exclude each other when their slices share a shard (I = I' mod gcd(N, N')).
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import math
import os
import re
import socket
import time
from pathlib import Path
from typing import Any

from pipelines.errors import BadInput, LockHeld

WHOLE = ".lock"
SLICE_RE = re.compile(r"^\.lock\.slice-(\d+)-of-(\d+)$")


def lock_name(shard_slice: tuple[int, int] | None) -> str:
    if shard_slice is None or shard_slice[1] == 1:
        return WHOLE
    return f".lock.slice-{shard_slice[0]}-of-{shard_slice[1]}"


def _slice_of(name: str) -> tuple[int, int] | None:
    """(I, N) of a lock file name; None for the whole-run lock."""
    m = SLICE_RE.match(name)
    return (int(m.group(1)), int(m.group(2))) if m else None


def overlaps(a: tuple[int, int] | None, b: tuple[int, int] | None) -> bool:
    """Whether two slices (None = the whole stage) share a shard index."""
    if a is None or b is None:
        return True
    return (a[0] - b[0]) % math.gcd(a[1], b[1]) == 0


def _try_flock(path: Path, create: bool = True) -> int | None:
    """An fd holding an exclusive flock on `path`, or None when another holder has it (or, unless `create`,
    when there is no such file). A refused driver removes its lock file (`RunLock.acquire`), maybe while we
    open it: a lock on a file no longer at `path` excludes nobody, so we take the one that is there now."""
    while True:
        try:
            fd = os.open(path, os.O_RDWR | (os.O_CREAT if create else 0), 0o644)
        except FileNotFoundError:
            if create:
                raise
            return None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            return None
        except BaseException:
            os.close(fd)
            raise
        try:
            if os.stat(path).st_ino == os.fstat(fd).st_ino:
                return fd
        except FileNotFoundError:
            pass
        os.close(fd)


class RunLock:
    def __init__(self, root: Path, shard_slice: tuple[int, int] | None = None):
        self.root = root
        self.path = root / lock_name(shard_slice)
        self.info: dict[str, Any] = {
            "host": socket.gethostname(),
            "pid": os.getpid(),
            "slice": self.path.name,
        }
        self._fd: int | None = None

    def _refuse(self, path: Path) -> LockHeld:
        try:
            holder = json.loads(path.read_text())
        except (OSError, ValueError):
            holder = {}
        return LockHeld(
            f"run {self.root} is locked by pid {holder.get('pid', '?')} on {holder.get('host', '?')} "
            f"(since {holder.get('started', '?')}, {path.name}); wait for it to finish or stop it"
        )

    def acquire(self) -> RunLock:
        try:
            self.root.mkdir(parents=True, exist_ok=True)
        except (FileExistsError, NotADirectoryError) as err:  # a file or a broken link on the run's path
            where = err.filename
            raise BadInput(f"cannot make the run folder {self.root}: {where} is not a folder") from None
        created = not self.path.exists()
        fd = _try_flock(self.path)
        if fd is None:
            raise self._refuse(self.path)
        self._fd = fd
        try:
            info = {**self.info, "started": time.strftime("%Y-%m-%d %H:%M:%S")}
            os.ftruncate(fd, 0)
            os.pwrite(fd, json.dumps(info).encode(), 0)
            self._check_conflicts()
        except BaseException:
            self.release(remove=created)  # a refused slice driver leaves no lock file of its own behind
            raise
        return self

    def _check_conflicts(self) -> None:
        """Held first, checked second: two overlapping drivers starting together both back off."""
        mine = _slice_of(self.path.name)
        for other in self.root.glob(".lock*"):
            if other.name == self.path.name or not (other.name == WHOLE or SLICE_RE.match(other.name)):
                continue
            if not overlaps(mine, _slice_of(other.name)):
                continue
            probe = _try_flock(other, create=False)
            if probe is None:
                if other.exists():
                    raise self._refuse(other)
                continue  # removed since the glob: its driver let go
            fcntl.flock(probe, fcntl.LOCK_UN)
            os.close(probe)

    def release(self, remove: bool = False) -> None:
        """Let go of the lock; `remove` also deletes the file, while it is still held (see `_try_flock`)."""
        if self._fd is not None:
            if remove:
                with contextlib.suppress(OSError):
                    self.path.unlink()
            with contextlib.suppress(OSError):
                fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()
