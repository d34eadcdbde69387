"""Work shared with forked helper processes: results in order, each what this process would make, whatever a
helper does (finishes, raises, dies, or is stopped part way)."""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable, Iterator

import pytest

from recontrain.planning import forked
from recontrain.planning.forked import Helper, in_order


def _squares(job: tuple[int, int, int], check: Callable[[], None]) -> Iterator[tuple[int, int]]:
    """A helper's part of job (n, k, P): (i, i * i) for i = k, k + P, ... below n."""
    n, k, processes = job
    for i in range(k, n, processes):
        check()
        yield i, i * i


def _work(i: int) -> tuple[int, int]:
    return i, i * i


def test_the_helpers_results_come_in_order_and_from_their_process() -> None:
    helpers = [Helper(_squares) for _ in range(2)]
    try:
        shares = [h.start((7, k, 3)) for k, h in enumerate(helpers, start=1)]
        done_here: list[int] = []

        def here(i: int) -> tuple[int, int]:
            done_here.append(i)
            return _work(i)

        with contextlib.closing(in_order(here, 7, shares)) as results:
            assert list(results) == [_work(i) for i in range(7)]
        assert done_here == [0, 3, 6]  # the rest came from the helpers
        again = helpers[0].start((4, 1, 2))  # a second job on the same helper
        with contextlib.closing(in_order(_work, 4, [again])) as results:
            assert list(results) == [_work(i) for i in range(4)]
    finally:
        for h in helpers:
            h.close()


def _raising(job: tuple[int, int, int], check: Callable[[], None]) -> Iterator[tuple[int, int]]:
    k = job[1]
    yield k, k * k
    raise RuntimeError("a helper's failure")


def _dying(job: tuple[int, int, int], check: Callable[[], None]) -> Iterator[tuple[int, int]]:
    os._exit(3)
    yield 0, 0  # a generator, like every serve


def test_a_helper_that_raises_or_dies_leaves_its_part_to_this_process() -> None:
    for serve in (_raising, _dying):
        helper = Helper(serve)
        try:
            with contextlib.closing(in_order(_work, 8, [helper.start((8, 1, 2))])) as results:
                assert list(results) == [_work(i) for i in range(8)]
            if serve is _dying:
                assert not helper.alive and helper.pid is None  # reaped, its pipes closed
                with contextlib.closing(in_order(_work, 3, [helper.start((3, 1, 2))])) as results:
                    assert list(results) == [_work(i) for i in range(3)]
        finally:
            helper.close()


def _endless(job: str, check: Callable[[], None]) -> Iterator[str]:
    k = 0
    while True:
        check()
        yield f"{job} {k}"
        k += 1


def test_a_stopped_job_gives_nothing_to_the_next() -> None:
    helper = Helper(_endless)
    try:
        first = helper.start("first")
        assert first.next() == "first 0"
        first.stop()
        second = helper.start("second")
        assert [second.next(), second.next()] == ["second 0", "second 1"]
    finally:
        helper.close()


def _stuck(job: int, check: Callable[[], None]) -> Iterator[int]:
    time.sleep(60)  # as a helper blocked on a lock its fork copied held
    yield job


def test_a_stuck_helper_is_killed_and_its_part_done_here(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(forked, "WAIT_SECONDS", 0.5)
    helper = Helper(_stuck)
    pid = helper.pid
    assert pid is not None
    with contextlib.closing(in_order(_work, 4, [helper.start(1)])) as results:
        assert list(results) == [_work(i) for i in range(4)]
    assert helper.timed_out and not helper.alive
    with pytest.raises(ChildProcessError):  # killed and reaped already
        os.waitpid(pid, os.WNOHANG)
