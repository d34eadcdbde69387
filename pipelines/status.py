"""Stage status from the plan and the completion records alone (any machine, any time)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from pipelines.rundir import RunDir
from recongen.records import read_record


@dataclass
class StageStatus:
    shards: int
    done: int
    failed: int
    skipped: int
    pending: int
    samples: int
    elapsed: float
    """Seconds from the first shard's start to the last shard's end, over the records."""
    rate: float
    """Samples per second over `elapsed`."""

    def counts(self) -> dict[str, int]:
        d = asdict(self)
        return {k: d[k] for k in ("shards", "done", "failed", "skipped", "pending", "samples")}


def stage_status(run: RunDir, stage: str) -> StageStatus | None:
    """None when the stage has not been planned yet."""
    plan = run.read_plan(stage)
    if plan is None:
        return None
    counts = {"done": 0, "failed": 0, "skipped": 0}
    samples, first, last = 0, float("inf"), 0.0
    sd = run.stage_dir(stage)
    for i in range(len(plan)):
        rec = read_record(sd, i)
        if rec is None:
            continue
        counts[rec.state] += 1
        samples += rec.samples
        first, last = min(first, rec.started), max(last, rec.finished)
    elapsed = max(0.0, last - first) if last else 0.0
    pending = len(plan) - sum(counts.values())
    return StageStatus(
        len(plan),
        **counts,
        pending=pending,
        samples=samples,
        elapsed=elapsed,
        rate=samples / elapsed if elapsed > 0 else 0.0,
    )


def run_status(run: RunDir, stages: list[str]) -> dict[str, Any]:
    """{'stages': {name: counts}} for every planned stage among `stages`."""
    out = {}
    for name in stages:
        st = stage_status(run, name)
        if st is not None:
            out[name] = st
    return out


def problem_shards(run: RunDir, stage: str, states: tuple[str, ...]) -> list[tuple[int, str, str]]:
    """(shard, what it was about, reason) of every shard in one of `states`, e.g. skipped bad meshes."""
    plan = run.read_plan(stage) or []
    out = []
    for i in range(len(plan)):
        rec = read_record(run.stage_dir(stage), i)
        if rec is not None and rec.state in states:
            what = str(rec.details.get("mesh_id") or plan[i].get("mesh_id", ""))
            out.append((i, what, rec.error or ""))
    return out
