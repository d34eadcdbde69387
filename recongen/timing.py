"""Seconds per named step of a shard, for its completion record and the benchmarks' breakdowns."""

from __future__ import annotations

import time


class StepTimer:
    """Seconds spent per named step, for the shard record and the benchmark's breakdown."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}
        self._last = time.perf_counter()

    def lap(self, step: str) -> None:
        now = time.perf_counter()
        self.seconds[step] = self.seconds.get(step, 0.0) + now - self._last
        self._last = now
