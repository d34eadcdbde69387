"""Threads for the whole-image numpy steps of a mesh's views: numpy releases the GIL in its loops, so runs of
views filled at once use the cores that Open3D's and libigl's kernels use (docs/experiments.md, "The views
stage's numpy steps: fewer passes, the window test on two threads")."""

from __future__ import annotations

import itertools
import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

MAX_THREADS = 4  # a cap, not a tuned value: on 2 cores 4 threads ran slower than 2 (docs/experiments.md)


def view_threads() -> int:
    """The pool's width: the worker's share of the cores (OMP_NUM_THREADS, set per worker), else all."""
    share = os.environ.get("OMP_NUM_THREADS", "")
    cores = int(share) if share.isdigit() and int(share) > 0 else len(os.sched_getaffinity(0))
    return max(1, min(MAX_THREADS, cores))


def over_views(fill: Callable[[slice], None], views: int, threads: int | None = None) -> None:
    """`fill(s)` for `threads` contiguous slices `s` of range(views) at once; each fills only its own views,
    so the result is the same at any thread count. An exception in any slice is raised here."""
    threads = min(threads or view_threads(), views)
    if threads <= 1:
        fill(slice(0, views))
        return
    bounds = [views * k // threads for k in range(threads + 1)]
    with ThreadPoolExecutor(threads) as pool:
        for done in [pool.submit(fill, slice(a, b)) for a, b in itertools.pairwise(bounds)]:
            done.result()
