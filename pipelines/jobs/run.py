"""The `run` job: generate every stage, train every model, evaluate, try the planners, and report, end to
end; each part resumes where it stopped, so running the same command again finishes an interrupted run."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipelines.config.loader import load_pipeline
from pipelines.engine.driver import Progress, StageRun
from pipelines.engine.rundir import RunDir
from pipelines.jobs.evaluate import evaluate, report_is_current
from pipelines.jobs.generate import ExecOptions, JobResult, generate
from pipelines.jobs.train import train
from pipelines.jobs.trial import trial


def default_run_dir(pipeline: str | Path | None, overrides: list[str]) -> Path:
    """runs/<run.name> of the pipeline (quickstart when none is given)."""
    return Path("runs") / load_pipeline(pipeline, overrides).run.name


@dataclass
class RunResult:
    generation: JobResult
    report: Path | None
    """report.md, when generation finished and the models were trained and evaluated."""
    trials: StageRun | None = None
    """The trials stage, run last (its failed objects make the run's exit 1)."""


def run_all(
    pipeline: str | Path | None,
    run_root: str | Path | None,
    overrides: list[str],
    opts: ExecOptions,
    progress: Progress | None = None,
    on_epoch: Callable[[str, dict[str, Any]], None] | None = None,
    on_step: Callable[[str, int, int], None] | None = None,
) -> RunResult:
    root = Path(run_root) if run_root is not None else default_run_dir(pipeline, overrides)
    result = generate(pipeline, root, overrides, None, opts, progress)
    if result.exit_code != 0:
        return RunResult(result, None)
    train(None, root, "all", None, on_epoch, on_step)
    run = RunDir(root)
    if not report_is_current(run, run.load_config()):  # evaluated already: these models, this config
        views = (lambda i, n: on_step("evaluate", i, n)) if on_step else None
        evaluate(None, root, "all", None, views)
    tried = trial(None, root, [], opts, progress)  # the trials add their section to the report
    return RunResult(result, tried.report or run.root / "report" / "report.md", tried.stage)
