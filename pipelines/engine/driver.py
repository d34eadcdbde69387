"""The driver: plans a stage, finds what is left, feeds an executor and owns the completion records."""

from __future__ import annotations

import contextlib
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from pipelines.config.schema import PipelineConfig
from pipelines.engine.executors import Executor
from pipelines.engine.rundir import RunDir
from pipelines.engine.seeds import shard_seed
from pipelines.engine.stage import ShardTask, Stage, progress_path, read_progress
from pipelines.engine.worker import ShardResult
from pipelines.errors import BadInput, StorageError, storage_errno, storage_faults
from recongen.store.records import ShardRecord, is_intact, read_record, remove_stale_partials, write_record

# Tasks in flight per worker: enough to hide IPC latency, few enough that Ctrl-C loses little queued work.
IN_FLIGHT_PER_WORKER = 4
POLL_SECONDS = 1.0  # how often the progress bar reads what shards in the making have reported


class Progress(Protocol):
    def begin(self, stage: str, total: int, completed: int, samples: int) -> None: ...
    def advance(self, result: ShardResult, completed: int, samples: int) -> None: ...
    def partial(self, samples: int) -> None:
        """Samples made so far, the shards in the making's included (between `advance`s)."""

    def note(self, text: str) -> None: ...
    def end(self) -> None: ...


class NoProgress:
    def begin(self, stage: str, total: int, completed: int, samples: int) -> None:
        pass

    def advance(self, result: ShardResult, completed: int, samples: int) -> None:
        pass

    def partial(self, samples: int) -> None:
        pass

    def note(self, text: str) -> None:
        pass

    def end(self) -> None:
        pass


@dataclass
class StageRun:
    """What one drive of a stage ended with, over the shards of its slice."""

    stage: str
    shards: int
    done: int = 0
    failed: int = 0
    skipped: int = 0
    samples: int = 0
    remade: int = 0


def parse_slice(text: str | None) -> tuple[int, int]:
    """'I/N' -> (I, N) with 0 <= I < N."""
    if not text:
        return (0, 1)
    try:
        i, n = (int(x) for x in text.split("/"))
    except ValueError:
        raise BadInput(f"--shard-slice {text!r}: expected I/N, e.g. 0/4") from None
    if n < 1 or not 0 <= i < n:
        raise BadInput(f"--shard-slice {text!r}: need 0 <= I < N")
    return (i, n)


def ensure_plan(run: RunDir, stage: Stage, cfg: PipelineConfig) -> list[dict[str, Any]]:
    """The stage's shard list: read if planned, else computed and written once."""
    plan = run.read_plan(stage.name)
    if plan is None:
        plan = stage.plan(cfg, run)
        run.write_plan(stage.name, cfg, plan)
    return plan


def _scan(run: RunDir, stage: str, indices: range, report: StageRun, progress: Progress) -> dict[int, int]:
    """Shards of the slice still to make, with their attempts so far; done ones are checksum-verified."""
    sd = run.stage_dir(stage)
    todo: dict[int, int] = {}
    for i in indices:
        rec = read_record(sd, i)
        if rec is None:
            todo[i] = 0
        elif rec.state == "done" and is_intact(sd, rec):
            report.done += 1
            report.samples += rec.samples
        elif rec.state == "skipped":
            report.skipped += 1
        else:
            if rec.state == "done":
                progress.note(f"{stage} shard {i}: file missing or checksum mismatch; making it again")
                report.remade += 1
                run.shard_path(stage, i).unlink(missing_ok=True)
            todo[i] = rec.attempts
    return todo


def _record(run: RunDir, stage: str, result: ShardResult, attempts: int) -> None:
    if result.state != "done":  # a file from an earlier attempt must not outlive a skip or failure
        run.shard_path(stage, result.index).unlink(missing_ok=True)
    rec = ShardRecord(
        shard=result.index,
        state=result.state,  # type: ignore[arg-type]
        samples=result.samples,
        sha256=result.sha256,
        bytes=result.bytes,
        attempts=attempts,
        error=result.error,
        traceback=result.traceback,
        started=result.started,
        finished=result.finished,
        seconds=round(result.finished - result.started, 6),
        worker=result.worker,
        details=result.details,
    )
    try:
        write_record(run.stage_dir(stage), rec)
    except OSError:
        # unrecorded, the shard is pending; its file must not stay behind to be taken for a done one
        with contextlib.suppress(OSError):
            run.shard_path(stage, result.index).unlink(missing_ok=True)
        raise


def _halt_summary(fault: StorageError, report: StageRun, pending: int) -> StorageError:
    """The one-line end of a stage stopped by a storage fault: the cause, the folder and what is left."""
    left = f"{report.failed} shard{'s' * (report.failed != 1)} failed"
    left += f", {pending} not made" if pending else ""
    return StorageError(fault.errno, fault.where, f"{left}; fix it and run the same command to resume")


def drive_stage(
    run: RunDir,
    stage: Stage,
    cfg: PipelineConfig,
    executor: Executor,
    shard_slice: tuple[int, int] = (0, 1),
    retries: int = 1,
    progress: Progress | None = None,
) -> StageRun:
    """Make every pending shard of the stage's slice; failed shards are retried up to `retries` times. A
    storage fault (a full disk, a read-only folder) stops the stage: nothing more is submitted, the shards in
    flight are recorded where a record can still be written, and StorageError says what happened, once."""
    progress = progress or NoProgress()
    sd = run.stage_dir(stage.name)
    with storage_faults(sd, "the stage could not be planned"):
        plan = ensure_plan(run, stage, cfg)
    indices = range(shard_slice[0], len(plan), shard_slice[1])
    report = StageRun(stage.name, len(indices))
    remove_stale_partials(sd)
    remove_stale_partials(run.logs_dir)
    for stale in sd.glob("shard-*.progress"):  # no shard of this stage is in the making yet
        with contextlib.suppress(OSError):
            stale.unlink()
    attempts = _scan(run, stage.name, indices, report, progress)
    queue = deque(sorted(attempts))
    tries_here = dict.fromkeys(attempts, 0)
    window = max(1, executor.workers * IN_FLIGHT_PER_WORKER)
    fault: StorageError | None = None
    progress.begin(stage.name, len(indices), report.done + report.skipped, report.samples)
    try:
        while (queue and fault is None) or executor.pending:
            while queue and fault is None and executor.pending < window:
                i = queue.popleft()
                attempts[i] += 1
                tries_here[i] += 1
                seed = shard_seed(cfg.run.seed, stage.name, i)
                executor.submit(ShardTask(stage.ref, str(run.root), i, seed, plan[i], attempts[i]))
            finished = executor.wait(timeout=POLL_SECONDS)
            if not finished:  # long shards: what those in the making have reported
                progress.partial(report.samples + sum(read_progress(sd, i) for i in executor.in_flight()))
            for result in finished:
                with contextlib.suppress(OSError):
                    progress_path(sd, result.index).unlink(missing_ok=True)
                try:
                    _record(run, stage.name, result, attempts[result.index])
                except OSError as err:
                    if storage_errno(err) is None:
                        raise
                    unrecorded = StorageError.of(err, sd)
                    fault = fault or unrecorded
                    report.failed += 1
                    progress.note(f"{stage.name} shard {result.index} not recorded: {unrecorded}")
                    continue
                if result.errno is not None:  # the worker hit a storage fault: no retry can help
                    fault = fault or StorageError(result.errno, Path(result.fault_dir or sd))
                    report.failed += 1
                    progress.note(f"{stage.name} shard {result.index} failed: {result.error}")
                elif result.state == "done":
                    report.done += 1
                    report.samples += result.samples
                elif result.state == "skipped":
                    report.skipped += 1
                elif tries_here[result.index] <= retries:
                    progress.note(f"{stage.name} shard {result.index} failed ({result.error}); retrying")
                    queue.append(result.index)
                    continue
                else:
                    report.failed += 1
                    progress.note(f"{stage.name} shard {result.index} failed: {result.error}")
                progress.advance(result, report.done + report.skipped + report.failed, report.samples)
    finally:
        progress.end()
    if fault is not None:
        raise _halt_summary(fault, report, len(queue))
    return report
