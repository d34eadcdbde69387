"""The trial job's guard on a planned trials stage: other settings are refused, a newer key at its default is
not (the trials were made as that default makes them)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import pytest

from pipelines.config.schema import TrialConfig
from pipelines.errors import BadInput
from pipelines.jobs.trial import _check_planned


class _PlannedRun:
    """The part of a RunDir the guard reads: a trials plan made with `trial` settings."""

    def __init__(self, trial: dict[str, Any]):
        self.root = Path("runs/r")
        self.plan = [{"trial": trial, "models": "m"}]

    def read_plan(self, stage: str) -> list[dict[str, Any]]:
        return self.plan

    def stage_dir(self, stage: str) -> Path:
        return self.root / stage


def test_trials_planned_before_a_key_existed_continue_while_it_keeps_its_default() -> None:
    now = dataclasses.asdict(TrialConfig())
    before = {k: v for k, v in now.items() if k != "rehearsals"}  # planned before the key was added
    _check_planned(_PlannedRun(before), now, "m")  # type: ignore[arg-type]
    with pytest.raises(BadInput, match=r"trial\.rehearsals"):
        _check_planned(_PlannedRun(before), {**now, "rehearsals": 3}, "m")  # type: ignore[arg-type]
    with pytest.raises(BadInput, match=r"trial\.orientations"):
        _check_planned(_PlannedRun(now), {**now, "orientations": 5}, "m")  # type: ignore[arg-type]
    with pytest.raises(BadInput, match="the trained models"):
        _check_planned(_PlannedRun(now), now, "other")  # type: ignore[arg-type]
