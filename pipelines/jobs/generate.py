"""Jobs the CLI starts: generate (create or continue a run) and resume (from the run directory alone)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from pipelines.config.loader import load_pipeline
from pipelines.config.schema import PipelineConfig
from pipelines.engine.driver import Progress, StageRun, drive_stage, parse_slice
from pipelines.engine.executors import make_executor
from pipelines.engine.lock import RunLock
from pipelines.engine.rundir import RunDir
from pipelines.engine.stage import Stage
from pipelines.engine.status import stage_status
from pipelines.engine.timings import timed
from pipelines.errors import BadInput, storage_faults
from pipelines.stages import select_stages

EXIT_OK, EXIT_FAILED_SHARDS, EXIT_BAD_INPUT, EXIT_INTERRUPTED, EXIT_TERMINATED = 0, 1, 2, 130, 143


@dataclass
class ExecOptions:
    workers: int | None = None
    """Local worker processes (default: all cores; 0: shards are made in the driver's process)."""
    executor: str = "local"
    ray_address: str | None = None
    shard_slice: str | None = None
    retries: int = 1


@dataclass
class JobResult:
    run: RunDir
    stages: list[StageRun] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    blocked: bool = False
    """A stage could not start because an earlier one is unfinished (failed shards, or other slices)."""

    @property
    def exit_code(self) -> int:
        return EXIT_FAILED_SHARDS if self.blocked or any(s.failed for s in self.stages) else EXIT_OK


def _unfinished_requirements(run: RunDir, stage: Stage) -> str:
    """'' when every stage this one needs is complete, else what is missing, for the user."""
    if run.read_plan(stage.name) is not None:
        return ""
    missing = []
    for name in stage.requires:
        st = stage_status(run, name)
        if st is None:
            missing.append(f"{name} (not generated: run --stage {name})")
        elif not st.complete:
            missing.append(f"{name} ({st.pending + len(st.damaged)} shards pending, {st.failed} failed)")
    return ", ".join(missing)


def _drive(
    run: RunDir, cfg: PipelineConfig, stage: str | None, opts: ExecOptions, progress: Progress | None
) -> JobResult:
    """Validate everything, then lock the run, freeze the config if new, and drive the stages in order."""
    stages = select_stages(stage)
    shard_slice = parse_slice(opts.shard_slice)
    if opts.retries < 0:
        raise BadInput("--retries must be >= 0")
    if opts.workers is not None and opts.workers < 0:
        raise BadInput("--workers must be >= 0 (0: in this process)")
    for s in stages:
        if run.read_plan(s.name) is None:  # a planned stage needs nothing but the run directory
            s.check(cfg)
    if run.exists():
        run.check_same_config(cfg)
    result = JobResult(run)
    executor = make_executor(opts.executor, opts.workers, opts.ray_address)
    try:
        with storage_faults(run.root), RunLock(run.root, shard_slice):
            if run.exists():  # again under the lock: another driver may have created the run meanwhile
                run.check_same_config(cfg)
            else:
                run.freeze_config(cfg)
            for s in stages:
                waiting = _unfinished_requirements(run, s)
                if waiting:
                    result.notes.append(f"{s.name} waits for {waiting}; run again when it is complete")
                    result.blocked = True
                    break
                with timed(run.root, s.name):
                    result.stages.append(
                        drive_stage(run, s, cfg, executor, shard_slice, opts.retries, progress)
                    )
    finally:
        executor.shutdown()
    return result


def generate(
    pipeline: str | Path | None,
    run_root: str | Path,
    overrides: list[str],
    stage: str | None = None,
    opts: ExecOptions | None = None,
    progress: Progress | None = None,
) -> JobResult:
    """Create the run (or continue it, refusing a changed config) and make the requested stages."""
    cfg = load_pipeline(pipeline, overrides)
    return _drive(RunDir(run_root), cfg, stage, opts or ExecOptions(), progress)


def resume(
    run_root: str | Path, opts: ExecOptions | None = None, progress: Progress | None = None
) -> JobResult:
    """Continue every generation stage of a run from its frozen config alone."""
    run = RunDir(run_root)
    return _drive(run, run.load_config(), None, opts or ExecOptions(), progress)
