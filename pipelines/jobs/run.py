"""The `run` job: generate every stage, train every model, evaluate and report, end to end; each part
resumes where it stopped, so running the same command again finishes an interrupted run."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipelines.config.loader import load_pipeline
from pipelines.engine.driver import Progress
from pipelines.engine.rundir import RunDir
from pipelines.jobs.evaluate import evaluate, report_is_current
from pipelines.jobs.generate import ExecOptions, JobResult, generate
from pipelines.jobs.train import train


def default_run_dir(pipeline: str | Path | None, overrides: list[str]) -> Path:
    """runs/<run.name> of the pipeline (quickstart when none is given)."""
    return Path("runs") / load_pipeline(pipeline, overrides).run.name


@dataclass
class RunResult:
    generation: JobResult
    report: Path | None
    """report.md, when generation finished and the models were trained and evaluated."""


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
    if report_is_current(run, run.load_config()):  # evaluated already, these models under this config
        return RunResult(result, run.root / "report" / "report.md")
    views = (lambda i, n: on_step("evaluate", i, n)) if on_step else None
    return RunResult(result, evaluate(None, root, "all", None, views))
