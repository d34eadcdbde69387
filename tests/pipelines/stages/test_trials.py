"""The trials stage's plan: which held-out objects it tries, and the synthesis settings its keys make."""

from __future__ import annotations

from pathlib import Path

import pytest

from pipelines.config.loader import load_pipeline
from pipelines.engine.rundir import RunDir
from pipelines.errors import ConfigError
from pipelines.jobs.generate import ExecOptions, generate
from pipelines.stages.trials import TrialsStage, plan_settings, trial_objects
from recongen.meshes.catalog import read_catalog


def test_trials_take_the_split_they_are_told(tmp_path: Path) -> None:
    sets = ['meshes.sources=[{kind="builtin", path="random_urdfs", limit=40}]']
    assert generate("quickstart", tmp_path / "run", sets, "meshes", ExecOptions(workers=2)).exit_code == 0
    run = RunDir(tmp_path / "run")
    split = {m.mesh_id: m.split for m in read_catalog(run.stage_dir("meshes"))}
    for which in ("val", "test"):
        ids = [s["mesh_id"] for s in trial_objects(run, 0, which)]
        assert ids and sorted(ids) == sorted(i for i, s in split.items() if s == which)
    cfg = load_pipeline("quickstart", [*sets, "trial.split=val", "trial.objects=2"])
    planned = TrialsStage().plan(cfg, run)
    assert len(planned) == 2 and all(split[s["mesh_id"]] == "val" for s in planned)
    assert all(s["trial"]["split"] == "val" for s in planned)  # frozen with the plan, as every trial key


def test_trial_keys_become_the_synthesis_settings() -> None:
    sets = ["trial.alpha=0.25", "trial.solve_beta=-1", "trial.max_seeds=3", "trial.solve_ftol=0.01",
            "trial.link_candidates=2", 'trial.seeds_together=["partial-view"]', "trial.sdf_lattice=12",
            "trial.exact_within=0.02"]  # fmt: skip
    s = plan_settings(load_pipeline("quickstart", sets))
    assert (s.alpha, s.solve_beta, s.beta, s.max_seeds) == (0.25, -1.0, -2.0, 3)  # acceptance keeps Eq. 4's
    assert (s.ftol, s.candidates, s.seeds_together) == (0.01, 2, ("partial-view",))
    assert (s.sdf_grid, s.exact_within) == (12, 0.02)
    with pytest.raises(ConfigError, match="sdf_lattice"):  # the rehearsal meshes the lattice: it needs one
        load_pipeline("quickstart", ["trial.sdf_lattice=0"])
    with pytest.raises(ConfigError, match="seeds_together"):  # the heuristic planner has no seeds to solve
        load_pipeline("quickstart", ['trial.seeds_together=["heuristic"]'])
    assert s.hull_slack is None  # the learned SDF uncarved unless asked
    carved = plan_settings(load_pipeline("quickstart", ["trial.carve_hull=true", "trial.hull_slack=0.004"]))
    assert carved.hull_slack == 0.004
