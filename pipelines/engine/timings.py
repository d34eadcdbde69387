"""Where a run's time went: the wall-clock seconds of each part of it (a generation stage, a model's
training, the evaluation, the trials), one line appended to logs/timings.jsonl each time a job runs that part.
A resumed part adds a line of its own, so the sums are the time the run took, the pauses between its
commands left out (and with `--shard-slice` drivers on several machines, a stage's sum is their machines'
time added up)."""

from __future__ import annotations

import json
import os
import time
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from datetime import UTC, datetime
from pathlib import Path

from pipelines.engine.rundir import RunDir

TIMINGS_FILE = "timings.jsonl"


def timings_path(run_root: Path) -> Path:
    return RunDir(run_root).logs_dir / TIMINGS_FILE


@contextmanager
def timed(run_root: Path, part: str) -> Iterator[None]:
    """Time the block and append its line, also when it stops on an error or Ctrl-C (`finished` false then):
    those seconds were spent too. A kill -9 loses only the block it cut short."""
    started, t0 = datetime.now(UTC), time.perf_counter()
    try:
        yield
    except BaseException:
        with suppress(OSError):  # the error on its way out is the one to report
            _append(run_root, part, started, time.perf_counter() - t0, finished=False)
        raise
    # a full disk here ends the job in one line as any other write does (`storage_faults`)
    _append(run_root, part, started, time.perf_counter() - t0, finished=True)


def _append(run_root: Path, part: str, started: datetime, seconds: float, finished: bool) -> None:
    """One short append (whole lines even from drivers sharing the run), on a line of its own after a line a
    kill cut short."""
    line = {"part": part, "seconds": round(seconds, 3), "started": started.isoformat(timespec="seconds"),
            "host": os.uname().nodename, "finished": finished}  # fmt: skip
    path = timings_path(run_root)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("a+b") as f:
        torn = False
        if f.seek(0, os.SEEK_END) > 0:
            f.seek(-1, os.SEEK_END)
            torn = f.read(1) != b"\n"
        f.write((("\n" if torn else "") + json.dumps(line) + "\n").encode())


def time_spent(run_root: Path) -> dict[str, float]:
    """Seconds per part, summed over the run's lines, in the order the parts first ran; a line cut short (a
    kill mid-write) is left out."""
    spent: dict[str, float] = {}
    try:
        lines = timings_path(run_root).read_text().splitlines()
    except OSError:  # none yet, or no logs folder to hold them
        return spent
    for text in lines:
        try:
            line = json.loads(text)
            part, seconds = str(line["part"]), float(line["seconds"])
        except (ValueError, KeyError, TypeError):
            continue
        spent[part] = spent.get(part, 0.0) + seconds
    return spent


def time_summary(spent: dict[str, float]) -> str:
    """'22.7 min: meshes 0.0, views 0.2, grasps 7.7, ...' (minutes), '' for a run with no lines."""
    if not spent:
        return ""
    parts = ", ".join(f"{part} {seconds / 60:.1f}" for part, seconds in spent.items())
    return f"{sum(spent.values()) / 60:.1f} min: {parts}"
