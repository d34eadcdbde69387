"""What training writes per epoch: the checkpoints and metrics.jsonl, each atomically."""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import torch

from recongen.store.records import write_bytes_atomic


def save_checkpoint(obj: Any, path: Path) -> None:
    """A checkpoint, serialised in memory and written by Python: on a full disk torch's own writer raises a
    RuntimeError without the errno; this way it is an OSError naming the file, and the old file stays."""
    buffer = io.BytesIO()
    torch.save(obj, buffer)
    write_bytes_atomic(path, buffer.getbuffer(), durable=True)


def metrics_lines(path: Path, before: int | None = None) -> list[str]:
    """metrics.jsonl's lines, those of epochs below `before` if given."""
    if not path.is_file():
        return []
    lines = [x for x in path.read_text().splitlines() if x]
    return lines if before is None else [x for x in lines if json.loads(x)["epoch"] < before]


def write_metrics(path: Path, lines: list[str]) -> None:
    """The whole file rewritten atomically: a fault mid-write cannot leave a torn line (a few KiB)."""
    write_bytes_atomic(path, "".join(x + "\n" for x in lines).encode())
