"""The data collection's labelling of an attempt from its executions."""

from __future__ import annotations

import numpy as np

from recongen.grasps.collect import MAX_REPLANS, _nudged_execution
from recongen.grasps.planner import PlannedGrasp
from recongen.grasps.sim import GraspOutcome


class _Scripted:
    """A simulator whose attempts end as scripted, in turn."""

    def __init__(self, outcomes: list[GraspOutcome]):
        self.outcomes, self.calls = outcomes, 0

    def attempt(self, position: np.ndarray, quat: np.ndarray, joints: np.ndarray) -> GraspOutcome:
        self.calls += 1
        return self.outcomes.pop(0)


PLAN = PlannedGrasp(np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(16), False, "side")
TABLE = GraspOutcome(False, 0.0, 0, "preshape penetrates the table")
LIFTED = GraspOutcome(True, 0.15, 3, "")


def test_a_nudge_into_the_table_is_drawn_again_rather_than_counted_as_a_drop() -> None:
    sim = _Scripted([TABLE, TABLE, LIFTED])
    assert _nudged_execution(sim, PLAN, (0.002, 0.02), np.random.default_rng(0)) == 1
    assert sim.calls == 3


def test_a_nudge_that_never_clears_the_table_counts_as_a_failure() -> None:
    sim = _Scripted([TABLE] * MAX_REPLANS)
    assert _nudged_execution(sim, PLAN, (0.002, 0.02), np.random.default_rng(0)) == 0
    assert sim.calls == MAX_REPLANS
