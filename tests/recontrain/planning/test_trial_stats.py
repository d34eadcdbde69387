from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import binomtest

from recontrain.planning.trial_report import paired_table, summarise_trials, trials_table
from recontrain.planning.trial_stats import mcnemar_exact_p, paired_comparison, wilson_interval


def test_wilson_interval_matches_the_textbook_values() -> None:
    # Agresti & Coull (1998)'s worked cases: 5 of 10 and 0 of 10
    assert wilson_interval(5, 10) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    assert wilson_interval(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    assert wilson_interval(0, 0) == (0.0, 1.0)


@pytest.mark.parametrize(("only_a", "only_b"), [(15, 22), (3, 10), (0, 6), (7, 7)])
def test_mcnemar_p_is_the_exact_binomial_test_of_the_discordant_scenes(only_a: int, only_b: int) -> None:
    expected = binomtest(only_a, only_a + only_b, 0.5).pvalue
    assert mcnemar_exact_p(only_a, only_b) == pytest.approx(expected)
    assert mcnemar_exact_p(only_b, only_a) == pytest.approx(expected)
    assert mcnemar_exact_p(0, 0) == 1.0


def _trials(rows: list[tuple[str, int, str, str, bool]]) -> dict[str, np.ndarray]:
    """Trial columns from (object, orientation, camera, method, success) rows."""
    n = len(rows)
    mesh, orientation, placement, method, success = (np.array(v) for v in zip(*rows, strict=True))
    return {"mesh_id": mesh, "orientation": orientation, "placement": placement, "method": method,
            "success": success, "accepted": np.ones(n, bool), "probability": np.full(n, 0.7),
            "planning_seconds": np.ones(n), "penetrates": np.zeros(n, bool),
            "penetration_depth": np.zeros(n), "path_collides": np.zeros(n, bool)}  # fmt: skip


def test_planners_are_compared_on_the_scenes_both_tried() -> None:
    rows = []
    for k, (a, b) in enumerate([(1, 1), (1, 0), (1, 0), (1, 0), (0, 1), (0, 0)]):
        rows += [
            (f"obj{k}", 0, "high", "reconstruction", bool(a)),
            (f"obj{k}", 0, "high", "partial-view", bool(b)),
        ]
    rows.append(("obj9", 1, "low", "reconstruction", False))  # a scene the other planner never saw
    p = paired_comparison(_trials(rows), "reconstruction", "partial-view")
    assert (p["scenes"], p["both"], p["only_a"], p["only_b"]) == (6, 1, 3, 1)
    assert p["difference"] == pytest.approx(2 / 6)
    assert p["difference_low"] < p["difference"] < p["difference_high"]
    assert p["p_value"] == pytest.approx(binomtest(3, 4, 0.5).pvalue)


def test_the_same_object_in_another_orientation_or_camera_is_another_scene() -> None:
    rows = [("obj", o, cam, m, s) for o in (0, 1) for cam in ("high", "low")
            for m, s in (("reconstruction", True), ("partial-view", False))]  # fmt: skip
    p = paired_comparison(_trials(rows), "reconstruction", "partial-view")
    assert (p["scenes"], p["only_a"]) == (4, 4)


def test_the_report_gives_each_planners_interval_and_each_pair() -> None:
    methods = ("reconstruction", "partial-view", "heuristic")
    rows = [(f"obj{k}", 0, "high", m, bool((k + i) % 2)) for k in range(8) for i, m in enumerate(methods)]
    summary = summarise_trials(_trials(rows))
    r = summary["reconstruction"]["all"]
    assert (r["success_low"], r["success_high"]) == pytest.approx(wilson_interval(r["successes"], 8))
    assert list(summary["reconstruction"]["paired"]) == ["partial-view", "heuristic"]
    assert list(summary["heuristic"]["paired"]) == []
    table = paired_table(summary).splitlines()
    assert len(table) == 2 + 3  # header, rule, one row per two planners
    assert table[2].startswith("| Reconstruction-Grasping against Partial-View-Grasping | 8 | 0 | 4 | 4 |")


def test_the_report_counts_the_plans_that_lifted_the_reconstruction_in_rehearsal() -> None:
    rows = [(f"obj{k}", 0, "high", m, m == "partial-view" or k < 3)
            for m in ("reconstruction", "partial-view") for k in range(6)]  # fmt: skip
    trials = _trials(rows)
    said = ["", "", "object not lifted", "", "off: no reconstructed surface above the table",
            "only 1 finger(s) touching"]  # fmt: skip
    trials["rehearsal"] = np.array([*said, *["off"] * 6], dtype=object)
    summary = summarise_trials(trials)
    r = summary["reconstruction"]["all"]
    assert r["rehearsed_rate"] == pytest.approx(5 / 6) and r["rehearsal_lifted_rate"] == pytest.approx(3 / 5)
    assert r["success_if_lifted"] == pytest.approx(2 / 3) and r["success_if_dropped"] == pytest.approx(1 / 2)
    assert "rehearsed_rate" not in summary["partial-view"]["all"]  # nothing rehearsed: nothing said
    rows_all = [line for line in trials_table(summary).splitlines() if "| all |" in line]
    assert "| 60% |" in rows_all[0] and "| 100% | - |" in rows_all[1]
