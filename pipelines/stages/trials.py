"""The `trials` stage: one shard per held-out object, both planners tried in pybullet (Sec. V-C). Run by
`recon-grasp trial` once the models are trained, not by `generate`."""

from __future__ import annotations

import dataclasses
import itertools
from functools import cache, partial
from pathlib import Path
from typing import Any

import numpy as np

from pipelines.config.loader import build
from pipelines.config.schema import PipelineConfig, TrialConfig, volume_of
from pipelines.engine.rundir import RunDir
from pipelines.engine.stage import ShardOutput, ShardSkipped, ShardTask, Stage, progress_reporter, shard_attrs
from pipelines.stages.grasps import graspable_mesh
from pipelines.stages.views import plan_per_mesh, view_settings
from recongen.grasps.settings import ObjectLoadError, PhysicsSettings, PlannerSettings
from recongen.meshes.catalog import read_catalog_shard
from recongen.store.mcap_log import McapLog
from recongen.store.shards import write_shard

PLANNER_MODELS = ("pointsdf", "grasp-pointsdf-fixed", "grasp-pointsdf-scratch", "prior")


def trial_objects(run: RunDir, objects: int, split: str = "test") -> list[dict[str, Any]]:
    """The split's meshes, taken in turn from each collection (so a few cover every one); all if 0."""
    groups: dict[str, list[dict[str, Any]]] = {}
    for spec in plan_per_mesh(run):
        (mesh,) = read_catalog_shard(run.shard_path("meshes", spec["mesh_shard"]))
        if mesh.split == split:  # a collection: the mesh id less its last part, as the report groups
            groups.setdefault(mesh.mesh_id.rsplit("/", 1)[0], []).append(spec)
    turns = itertools.zip_longest(*groups.values())
    ordered = [s for turn in turns for s in turn if s is not None]
    return ordered[:objects] if objects else ordered


@cache
def _planners(
    models: str, stamp: tuple[float, ...], heuristic: PlannerSettings, physics: PhysicsSettings
) -> Any:
    """The run's planners, loaded once per worker process (and again if a model file changes)."""
    from recontrain.planning.planners import Planners

    return Planners.of_run(Path(models), heuristic, physics)


def planners_of(run: RunDir, cfg: PipelineConfig) -> Any:
    """The run's planners; the heuristic one with the settings that collected its grasps."""
    models = run.root / "models"
    files = [models / n / ("prior.npz" if n == "prior" else "best.pt") for n in PLANNER_MODELS]
    return _planners(
        str(models), tuple(f.stat().st_mtime for f in files), cfg.grasps.planner, cfg.grasps.physics
    )


def plan_settings(cfg: PipelineConfig, trial: TrialConfig | None = None) -> Any:
    """The synthesis settings of the run (its reconstruction volume) and of its trial settings."""
    from recontrain.planning.synthesis import PlanSettings

    t = trial or cfg.trial
    return PlanSettings(max_seeds=t.max_seeds, volume=volume_of(cfg), seed_grasps=t.seed_grasps,
                        alpha=t.alpha, solve_beta=t.solve_beta, rehearse=t.rehearse, ftol=t.solve_ftol,
                        candidates=t.link_candidates, seeds_together=tuple(t.seeds_together),
                        processes=t.plan_processes,
                        sdf_grid=t.sdf_lattice, exact_within=t.exact_within,
                        rehearsal_hold=t.rehearsal_hold, rehearsals=t.rehearsals,
                        rehearsal_shift=tuple(t.rehearsal_shift),
                        hull_slack=t.hull_slack if t.carve_hull else None)  # fmt: skip


class TrialsStage(Stage):
    name = "trials"
    ref = "pipelines.stages.trials:TRIALS"
    requires = ("grasps",)

    def plan(self, cfg: PipelineConfig, run: RunDir) -> list[dict[str, Any]]:
        settings = dataclasses.asdict(cfg.trial)  # frozen with the plan: every shard is tried alike
        return [{**s, "trial": settings} for s in trial_objects(run, cfg.trial.objects, cfg.trial.split)]

    def run_shard(self, cfg: PipelineConfig, run: RunDir, task: ShardTask) -> ShardOutput:
        from recongen.grasps.sim import GraspSim  # pybullet only in the workers that simulate
        from recontrain.planning.trials import TrialSettings, run_trials

        mesh = graspable_mesh(cfg, run, task)
        trial: TrialConfig = build(TrialConfig, task.spec["trial"])
        settings = TrialSettings(
            view_settings(cfg),
            cfg.grasps.physics,
            trial.orientations,
            tuple(trial.placements),
            tuple(trial.methods),
            trial.path_steps,
            plan_settings(cfg, trial),
        )
        planners = planners_of(run, cfg)
        report = progress_reporter(run.stage_dir(self.name), task.index)  # each trial moves the bar
        with McapLog(run.log_path(self.name, task.index)) as log:
            new_sim = partial(GraspSim, cfg.grasps.physics, "arm")  # a world for each trial
            try:
                rows = run_trials(mesh, settings, planners, new_sim, task.seed, log, report)
            except ObjectLoadError as err:
                raise ShardSkipped(str(err), {"mesh_id": mesh.mesh_id}) from None
            if not rows:
                raise ShardSkipped("the cameras saw nothing of the object", {"mesh_id": mesh.mesh_id})
            success = np.array(rows["success"])
            log.log(f"{mesh.mesh_id}: {success.sum()} of {len(success)} trials lifted the object", t_ns=0)
        attrs = {
            **shard_attrs(cfg, task),
            **{f"trial_{k}": str(v) for k, v in task.spec["trial"].items()},
            **cfg.grasps.physics.attrs(),
        }
        write_shard(run.shard_path(self.name, task.index), self.name, attrs, rows)
        return ShardOutput(len(success), {"mesh_id": mesh.mesh_id, "successes": int(success.sum())})


TRIALS = TrialsStage()
