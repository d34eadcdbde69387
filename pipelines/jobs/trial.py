"""The `trial` job: both planners tried in pybullet on the run's held-out objects (one resumable shard per
object), then the trials' section of report/ (cf. Fig. 7)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipelines.config.loader import with_overrides
from pipelines.config.schema import PipelineConfig, TrialConfig
from pipelines.engine.driver import Progress, StageRun, drive_stage
from pipelines.engine.executors import make_executor
from pipelines.engine.lock import RunLock
from pipelines.engine.rundir import RunDir
from pipelines.engine.timings import timed
from pipelines.errors import BadInput, storage_faults
from pipelines.jobs.evaluate import existing_figures, previous_report, run_info
from pipelines.jobs.generate import ExecOptions
from pipelines.jobs.train import check_pipeline, models_fingerprint, require_models, require_stage
from pipelines.stages.trials import PLANNER_MODELS, TRIALS
from recontrain.evaluation.report import write_report
from recontrain.planning.trial_report import summarise_trials, trial_columns, trials_figure


@dataclass
class TrialResult:
    stage: StageRun
    report: Path | None
    """report.md, or None when no trial shard is done."""


def _check_planned(run: RunDir, settings: dict[str, Any], models: str) -> None:
    """A planned trials stage continues only with the settings and models it was planned with."""
    planned = run.read_plan(TRIALS.name)
    if not planned:
        return
    was, defaults = planned[0], dataclasses.asdict(TrialConfig())
    # a key the plan lacks is newer than it: the trials were made as its default makes them
    changed = [f"trial.{k}" for k in settings if was["trial"].get(k, defaults.get(k)) != settings[k]]
    if was.get("models") != models:
        changed.append("the trained models")
    if changed:
        raise BadInput(
            f"the trials of {run.root} were made with other {', '.join(changed)}; "
            f"remove {run.stage_dir(TRIALS.name)} to try again"
        )


def trial(
    pipeline: str | Path | None,
    run_root: str | Path,
    overrides: list[str] | None = None,
    opts: ExecOptions | None = None,
    progress: Progress | None = None,
) -> TrialResult:
    """Make every pending trial shard, then write the trials' part of the report."""
    run = RunDir(run_root)
    if not run.exists():
        raise BadInput(f"{run.root} is not a recon-grasp run (no pipeline.toml)")
    cfg = with_overrides(check_pipeline(run, pipeline, ("trial",)), overrides or [], ("trial",))
    opts = opts or ExecOptions()
    require_stage(run, "grasps", "the grasp trials")
    require_models(run, PLANNER_MODELS, "the grasp trials")
    models = models_fingerprint(run, PLANNER_MODELS)
    _check_planned(run, dataclasses.asdict(cfg.trial), models)
    executor = make_executor(opts.executor, opts.workers, opts.ray_address)
    try:
        with storage_faults(run.root), RunLock(run.root):
            if run.read_plan(TRIALS.name) is None:
                specs = [{**s, "models": models} for s in TRIALS.plan(cfg, run)]
                if not specs:
                    raise BadInput("the run has no test-split objects to try")
                run.write_plan(TRIALS.name, cfg, specs)
            with timed(run.root, TRIALS.name):
                stage = drive_stage(run, TRIALS, cfg, executor, (0, 1), opts.retries, progress)
                return TrialResult(stage, _report(run, cfg))
    finally:
        executor.shutdown()


def _report(run: RunDir, cfg: PipelineConfig) -> Path | None:
    """The trials' section (and figure) added to report/, keeping what `evaluate` wrote there."""
    columns = trial_columns(run.stage_dir(TRIALS.name))
    if not len(columns["success"]):
        return None
    summary = summarise_trials(columns)
    out = run.root / "report"
    out.mkdir(parents=True, exist_ok=True)
    trials_figure(summary, out / "trials.png")
    previous = previous_report(out)
    recon, grasps = previous.get("reconstruction"), previous.get("grasps")
    info = previous.get("run") or run_info(cfg)
    figures = existing_figures(out, bool(recon), bool(grasps), trials=True)
    return write_report(out, info, recon, grasps, figures, summary)
