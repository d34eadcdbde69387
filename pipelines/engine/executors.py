"""Executors: where shards run. The driver submits tasks and collects results; workers only write files."""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
import time
from abc import ABC, abstractmethod
from collections import deque
from typing import Any

from pipelines.engine.stage import ShardTask
from pipelines.engine.worker import ShardResult, execute_shard, init_worker
from pipelines.errors import BadInput


def _lost(task: ShardTask, why: str) -> ShardResult:
    now = time.time()
    return ShardResult(index=task.index, state="failed", error=why, started=now, finished=now)


class Executor(ABC):
    workers: int = 1

    @abstractmethod
    def submit(self, task: ShardTask) -> None: ...

    @abstractmethod
    def wait(self, timeout: float | None = None) -> list[ShardResult]:
        """Block until at least one submitted task has finished, or `timeout` seconds (then [] when none
        has); return every finished one."""

    @property
    @abstractmethod
    def pending(self) -> int: ...

    @abstractmethod
    def in_flight(self) -> list[int]:
        """Indices of the submitted shards not yet returned by `wait`."""

    @abstractmethod
    def shutdown(self) -> None: ...


class InlineExecutor(Executor):
    """Shards made one at a time in the driver's own process (`--workers 0`): for a debugger or a profiler,
    and for stages too small to be worth starting worker processes."""

    def __init__(self) -> None:
        self._tasks: deque[ShardTask] = deque()

    def submit(self, task: ShardTask) -> None:
        self._tasks.append(task)

    def wait(self, timeout: float | None = None) -> list[ShardResult]:
        return [
            execute_shard(self._tasks.popleft())
        ]  # in this process: each shard finishes before this returns

    @property
    def pending(self) -> int:
        return len(self._tasks)

    def in_flight(self) -> list[int]:
        return [t.index for t in self._tasks]

    def shutdown(self) -> None:
        self._tasks.clear()


class LocalExecutor(Executor):
    """A process pool on this machine (spawned processes: no state shared with the driver)."""

    def __init__(self, workers: int | None = None):
        self.workers = workers or os.cpu_count() or 1
        self._pool: cf.ProcessPoolExecutor | None = None  # started by the first shard: a resume with
        self._futures: dict[cf.Future[ShardResult], ShardTask] = {}  # nothing left to make starts none

    def _new_pool(self) -> cf.ProcessPoolExecutor:
        return cf.ProcessPoolExecutor(
            max_workers=self.workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=init_worker,
            initargs=(max(1, (os.cpu_count() or 1) // self.workers),),
        )

    def submit(self, task: ShardTask) -> None:
        self._pool = self._pool or self._new_pool()
        self._futures[self._pool.submit(execute_shard, task)] = task

    def wait(self, timeout: float | None = None) -> list[ShardResult]:
        finished, _ = cf.wait(self._futures, timeout=timeout, return_when=cf.FIRST_COMPLETED)
        results, broken = [], False
        for fut in finished:
            task = self._futures.pop(fut)
            try:
                results.append(fut.result())
            except cf.process.BrokenProcessPool:
                broken = True
                results.append(_lost(task, "worker process died (crash or out of memory)"))
        if broken:  # a dead worker breaks the whole pool: fail its other tasks too, start a new pool
            for task in self._futures.values():
                results.append(_lost(task, "worker pool restarted after a worker died"))
            self._futures.clear()
            if self._pool is not None:
                self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None
        return results

    @property
    def pending(self) -> int:
        return len(self._futures)

    def in_flight(self) -> list[int]:
        return [t.index for t in self._futures.values()]

    def shutdown(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)


class RayExecutor(Executor):
    """Ray tasks on a cluster (or a local Ray), for machines that share the run directory."""

    def __init__(self, address: str | None = None, workers: int | None = None):
        try:
            import ray
        except ImportError:
            raise BadInput("--executor ray needs Ray: pip install 'recon-grasp[ray]'") from None
        self._ray = ray
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {"address": address} if address else {"num_cpus": workers}
            ray.init(log_to_driver=False, include_dashboard=False, **kwargs)
        self.workers = int(ray.cluster_resources().get("CPU", 1))
        self._remote = ray.remote(execute_shard)
        self._refs: dict[Any, ShardTask] = {}

    def submit(self, task: ShardTask) -> None:
        self._refs[self._remote.remote(task)] = task

    def wait(self, timeout: float | None = None) -> list[ShardResult]:
        ready, _ = self._ray.wait(list(self._refs), num_returns=1, timeout=timeout)
        results = []
        for ref in ready:
            task = self._refs.pop(ref)
            try:
                results.append(self._ray.get(ref))
            except Exception as err:  # worker or node lost: the shard is failed and retried
                results.append(_lost(task, f"ray task lost: {type(err).__name__}"))
        return results

    @property
    def pending(self) -> int:
        return len(self._refs)

    def in_flight(self) -> list[int]:
        return [t.index for t in self._refs.values()]

    def shutdown(self) -> None:
        for ref in self._refs:
            self._ray.cancel(ref, force=True)
        self._refs.clear()


def make_executor(kind: str, workers: int | None, ray_address: str | None) -> Executor:
    if kind == "local":
        return InlineExecutor() if workers == 0 else LocalExecutor(workers)
    if kind == "ray":
        return RayExecutor(ray_address, workers)
    raise BadInput(f"unknown executor {kind!r}; use 'local' or 'ray'")
