"""Solvers in lockstep: each gets the answers it would get alone, every round's requests are answered in one
batch, and a failure anywhere stops them all without a hang."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from recontrain.planning.lockstep import in_lockstep


def _halving(start: float, steps: int) -> Callable[[Callable[[np.ndarray], float]], list[float]]:
    """A solver that asks for f at `steps` points, each from the last answer."""

    def job(evaluate: Callable[[np.ndarray], float]) -> list[float]:
        x, seen = start, []
        for _ in range(steps):
            x = evaluate(np.array([x]))
            seen.append(x)
        return seen

    return job


def test_each_solver_gets_its_own_answers_and_each_round_is_one_batch() -> None:
    sizes: list[int] = []

    def batch(rows: np.ndarray) -> list[float]:
        sizes.append(len(rows))
        return [float(r[0]) / 2 for r in rows]

    steps = [3, 1, 2]
    got = in_lockstep([_halving(8.0 * (i + 1), n) for i, n in enumerate(steps)], batch)
    alone = [[8.0 * (i + 1) / 2 ** (k + 1) for k in range(n)] for i, n in enumerate(steps)]
    assert got == alone
    assert sizes == [3, 2, 1]  # every unfinished solver in each round, none twice


def test_a_failing_solver_stops_the_others_and_its_error_is_raised() -> None:
    def broken(evaluate: Callable[[np.ndarray], float]) -> list[float]:
        evaluate(np.zeros(1))
        raise ValueError("solver broke")

    with pytest.raises(ValueError, match="solver broke"):
        in_lockstep([_halving(1.0, 50), broken], lambda rows: [0.0] * len(rows))


def test_a_failing_batch_releases_every_waiting_solver() -> None:
    def batch(rows: np.ndarray) -> list[float]:
        raise RuntimeError("network failed")

    with pytest.raises(RuntimeError, match="network failed"):
        in_lockstep([_halving(1.0, 3), _halving(2.0, 3)], batch)


def test_a_batch_answering_too_few_requests_is_an_error_not_a_hang() -> None:
    with pytest.raises(ValueError):
        in_lockstep([_halving(1.0, 3), _halving(2.0, 3)], lambda rows: [0.0])
