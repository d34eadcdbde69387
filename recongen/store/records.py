"""Shard files and their completion records: the on-disk protocol every stage shares.

A shard is written to a private temporary name, flushed, fsynced and renamed into place; only then is its
completion record written (temporary file + rename). A shard counts as done only when its record says so and
the file's checksum matches the record.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

State = Literal["done", "failed", "skipped"]


@dataclass
class ShardRecord:
    shard: int
    state: State
    samples: int = 0
    sha256: str | None = None
    bytes: int = 0
    attempts: int = 1
    error: str | None = None
    traceback: str | None = None
    started: float = 0.0
    finished: float = 0.0
    seconds: float = 0.0
    worker: str = ""
    details: dict[str, Any] = field(default_factory=dict)


def shard_path(stage_dir: Path, index: int) -> Path:
    return stage_dir / f"shard-{index:05d}.h5"


def shard_index(path: Path) -> int:
    """The index of a shard from its file name (`shard_path`'s inverse)."""
    name = path.stem
    if not name.startswith("shard-") or not name[6:].isdigit():
        raise ValueError(f"{path} is not a shard file (shard-NNNNN.h5)")
    return int(name[6:])


def record_path(stage_dir: Path, index: int) -> Path:
    return stage_dir / f"shard-{index:05d}.json"


def partial_path(final: Path) -> Path:
    """A temporary name private to this process, so two writers of one shard never share a file."""
    return final.with_name(f"{final.name}.partial-{os.uname().nodename}-{os.getpid()}")


def pid_alive(pid: int) -> bool:
    """Whether a process of this host is running (a zombie counts as gone)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return True


def remove_stale_partials(folder: Path) -> None:
    """Remove the temporary files (`partial_path`) that this host's dead processes left in `folder`, as a
    kill -9 mid-write does; a live writer's stay."""
    host = os.uname().nodename
    for p in folder.glob("*.partial-*"):
        h, _, pid = p.name.rsplit(".partial-", 1)[1].rpartition("-")
        if h == host and pid.isdigit() and not pid_alive(int(pid)):
            with contextlib.suppress(OSError):
                p.unlink()


def fsync_path(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def commit_file(partial: Path, final: Path) -> None:
    """Make a fully written temporary file the shard: fsync it, then rename it into place atomically."""
    fsync_path(partial)
    os.replace(partial, final)


@contextlib.contextmanager
def atomic_output(path: Path, durable: bool = True) -> Iterator[Path]:
    """A private temporary name to write `path` under; renamed into place (fsynced first when `durable`) if
    the block succeeds, removed if it raises (a full disk leaves no partial file behind)."""
    tmp = partial_path(path)
    try:
        yield tmp
        if durable:
            commit_file(tmp, path)
        else:
            os.replace(tmp, path)
    finally:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)


def write_bytes_atomic(path: Path, data: bytes, durable: bool = False) -> None:
    with atomic_output(path, durable) as tmp:
        tmp.write_bytes(data)


def write_json_atomic(path: Path, obj: Any) -> None:
    write_bytes_atomic(path, json.dumps(obj, indent=1, sort_keys=True).encode())


def write_record(stage_dir: Path, record: ShardRecord) -> None:
    write_json_atomic(record_path(stage_dir, record.shard), dataclasses.asdict(record))


def read_record(stage_dir: Path, index: int) -> ShardRecord | None:
    """The shard's record, or None when it has none (or an unreadable one, which counts as none)."""
    try:
        raw = json.loads(record_path(stage_dir, index).read_text())
        return ShardRecord(**raw)
    except (OSError, ValueError, TypeError):
        return None


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            h.update(chunk)
    return h.hexdigest()


def is_intact(stage_dir: Path, record: ShardRecord, full: bool = True) -> bool:
    """Whether a done record's file is there and unaltered (full: by checksum; else by size)."""
    path = shard_path(stage_dir, record.shard)
    try:
        if path.stat().st_size != record.bytes:
            return False
    except OSError:
        return False
    return not full or sha256_file(path) == record.sha256


def record_indices(stage_dir: Path) -> list[int]:
    """Indices of every shard with a record file, in order."""
    out = []
    for p in stage_dir.glob("shard-*.json"):
        with contextlib.suppress(ValueError):
            out.append(int(p.stem.split("-", 1)[1]))
    return sorted(out)


def done_shard_paths(stage_dir: Path) -> list[Path]:
    """Files of the stage's done shards (size-checked; the driver verifies checksums on resume)."""
    paths = []
    for i in record_indices(stage_dir):
        rec = read_record(stage_dir, i)
        if rec is not None and rec.state == "done" and is_intact(stage_dir, rec, full=False):
            paths.append(shard_path(stage_dir, i))
    return paths
