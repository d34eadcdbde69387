"""The views' thread pool: every view filled once, by its own thread, whatever the pool's width."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from recongen.threads import MAX_THREADS, over_views, view_threads


@pytest.mark.parametrize(("views", "threads"), [(0, 2), (1, 4), (7, 1), (7, 2), (200, 3)])
def test_every_view_is_filled_once(views: int, threads: int) -> None:
    seen = np.zeros(views, dtype=int)
    owners: dict[int, set[int]] = {}

    def fill(s: slice) -> None:
        seen[s] += 1
        owners.setdefault(threading.get_ident(), set()).update(range(s.start, s.stop))

    over_views(fill, views, threads)
    assert (seen == 1).all()
    assert len(owners) <= max(1, min(threads, views))
    runs = [sorted(v) for v in owners.values()]  # each thread's views are one contiguous run
    assert all(r == list(range(r[0], r[-1] + 1)) for r in runs if r)


def test_an_error_in_any_slice_reaches_the_caller() -> None:
    def fill(s: slice) -> None:
        if s.start > 0:
            raise ValueError("bad view")

    with pytest.raises(ValueError, match="bad view"):
        over_views(fill, 10, 2)


def test_the_width_is_the_workers_share_of_the_cores(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    assert view_threads() == 1
    monkeypatch.setenv("OMP_NUM_THREADS", "64")
    assert view_threads() == MAX_THREADS
    monkeypatch.setenv("OMP_NUM_THREADS", "two")  # not a count: every core, up to the cap
    assert 1 <= view_threads() <= MAX_THREADS
