"""Stage status from the plan and the completion records alone (any machine, any time)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

from pipelines.engine.rundir import RunDir
from recongen.store.records import ShardRecord, read_record, sha256_file, shard_path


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
    damaged: list[tuple[int, str]] = field(default_factory=list)
    """(shard, what is wrong) of shards recorded done whose file is missing or of another size than its
    record, or with `verify` of another checksum: not counted as done; `resume` makes them again."""

    def counts(self) -> dict[str, int]:
        d = asdict(self)
        out = {k: d[k] for k in ("shards", "done", "failed", "skipped", "pending", "samples")}
        return {**out, "damaged": len(self.damaged)}

    @property
    def complete(self) -> bool:
        """Every shard done or skipped (a stage that needs this one can start)."""
        return not (self.pending or self.failed or self.damaged)


def _damage(sd: Path, rec: ShardRecord, verify: bool) -> str:
    """What is wrong with a done shard's file ('' if nothing): by size, and with `verify` by checksum."""
    try:
        size = shard_path(sd, rec.shard).stat().st_size
    except FileNotFoundError:
        return "file missing"
    if size != rec.bytes:
        return f"{size} bytes where its record says {rec.bytes}"
    if verify and sha256_file(shard_path(sd, rec.shard)) != rec.sha256:
        return "checksum differs from its record"
    return ""


def stage_status(run: RunDir, stage: str, verify: bool = False) -> StageStatus | None:
    """None when the stage has not been planned yet. Done shards are checked by size (a stat each), and with
    `verify` by checksum too (reading every one)."""
    plan = run.read_plan(stage)
    if plan is None:
        return None
    counts = {"done": 0, "failed": 0, "skipped": 0}
    samples, first, last, damaged = 0, float("inf"), 0.0, []
    sd = run.stage_dir(stage)
    for i in range(len(plan)):
        rec = read_record(sd, i)
        if rec is None:
            continue
        if rec.state == "done" and (why := _damage(sd, rec, verify)):
            damaged.append((i, why))
            continue
        counts[rec.state] += 1
        samples += rec.samples
        first, last = min(first, rec.started), max(last, rec.finished)
    elapsed = max(0.0, last - first) if last else 0.0
    pending = len(plan) - sum(counts.values()) - len(damaged)
    return StageStatus(
        len(plan),
        **counts,
        pending=pending,
        samples=samples,
        elapsed=elapsed,
        rate=samples / elapsed if elapsed > 0 else 0.0,
        damaged=damaged,
    )


def run_status(run: RunDir, stages: list[str], verify: bool = False) -> dict[str, StageStatus]:
    """The status of every planned stage among `stages`."""
    out = {}
    for name in stages:
        st = stage_status(run, name, verify)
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
