"""Several sequential solvers run side by side, each in its own thread, their evaluations answered in one
batch: a solver that asks for f(x) waits until every unfinished one has asked, then one call evaluates all
their x's together. Where an evaluation costs about the same for one x as for several (a network's weights
read once for a few query points), k solves then take little more than the longest of them instead of their
sum (docs/experiments.md, "Seeds solved together").

Which x's share a batch is fixed by the solvers alone (each round, every unfinished solver's next request, in
solver order), so a run repeats exactly.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from typing import TypeVar

import numpy as np

T = TypeVar("T")
R = TypeVar("R")

Evaluate = Callable[[np.ndarray], T]
"""One solver's view of the shared evaluation: x -> f(x), blocking until its batch is done."""


class LockstepFailed(RuntimeError):
    """A solver's evaluation was abandoned because another solver, or the batched evaluation, failed."""


def in_lockstep(
    jobs: Sequence[Callable[[Evaluate[T]], R]], batch: Callable[[np.ndarray], list[T]]
) -> list[R]:
    """Each job(evaluate) in its own thread, each evaluate(x) answered by `batch` ([k, n] rows -> k answers,
    in row order) over every unfinished job's request; the jobs' results in order. The first error of a job
    or of `batch` stops them all and is raised here."""
    cond = threading.Condition()
    asked: dict[int, np.ndarray] = {}
    answers: dict[int, T] = {}
    running = set(range(len(jobs)))
    failures: list[BaseException] = []
    results: list[R | None] = [None] * len(jobs)

    def evaluate_for(i: int) -> Evaluate[T]:
        def evaluate(x: np.ndarray) -> T:
            with cond:
                asked[i] = np.array(x, copy=True)  # the solver may reuse its buffer while it waits
                cond.notify_all()
                cond.wait_for(lambda: i in answers or bool(failures))
                if i not in answers:
                    raise LockstepFailed("another solve failed")
                return answers.pop(i)

        return evaluate

    def work(i: int) -> None:
        try:
            results[i] = jobs[i](evaluate_for(i))
        except BaseException as err:  # handed to the caller's thread below
            with cond:
                failures.append(err)
        finally:
            with cond:
                running.discard(i)
                cond.notify_all()

    threads = [threading.Thread(target=work, args=(i,), daemon=True) for i in range(len(jobs))]
    for t in threads:
        t.start()
    while True:
        with cond:
            cond.wait_for(lambda: bool(failures) or asked.keys() >= running)
            if failures or not running:
                break
            order = sorted(asked)
            rows = np.stack([asked.pop(i) for i in order])
        try:
            out = list(zip(order, batch(rows), strict=True))  # one answer a request, or a failure
        except BaseException as err:  # the waiting solvers must be released first
            with cond:
                failures.append(err)
                cond.notify_all()
            break
        with cond:
            answers.update(out)
            cond.notify_all()
    for t in threads:
        t.join()
    if failures:  # the cause, not a solver released because of it
        raise next((f for f in failures if not isinstance(f, LockstepFailed)), failures[0])
    return results  # type: ignore[return-value]
