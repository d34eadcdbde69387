"""The worker side: compute one shard and write its file. Completion records are the driver's job."""

from __future__ import annotations

import ctypes
import importlib
import os
import signal
import socket
import time
import traceback
from dataclasses import dataclass, field
from functools import cache
from typing import Any

from pipelines.config.schema import PipelineConfig
from pipelines.engine.rundir import RunDir
from pipelines.engine.stage import ShardSkipped, ShardTask, Stage
from pipelines.errors import StorageError, storage_errno
from recongen.store.records import sha256_file
from recontrain.training.allocator import retain_freed_memory

PR_SET_PDEATHSIG = 1
# The thread pools of the libraries a shard runs in: OpenMP (Open3D), BLAS, and libigl's own.
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "IGL_NUM_THREADS")


@dataclass
class ShardResult:
    index: int
    state: str
    samples: int = 0
    sha256: str | None = None
    bytes: int = 0
    error: str | None = None
    traceback: str | None = None
    started: float = 0.0
    finished: float = 0.0
    worker: str = ""
    details: dict[str, Any] = field(default_factory=dict)
    errno: int | None = None
    """Set when the shard failed for a storage fault (`errors.STORAGE_ERRNOS`): no retry will help."""
    fault_dir: str = ""
    """The folder of that fault."""


def die_with_parent() -> None:
    """Pool initializer: a worker whose driver is killed (kill -9, lost node) dies too, mid-shard or not."""
    parent = os.getppid()
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):
        return
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(1)


def init_worker(threads: int) -> None:
    """Pool initializer: die with the driver, and give each library `threads` threads unless the user set
    them. Read when the libraries load, which is after this: a pool of n workers on c cores then runs c
    threads, not n * c (the quickstart's views stage: 42.8 -> 46-48 views/s, docs/experiments.md)."""
    die_with_parent()
    retain_freed_memory()  # the trials' planning decodes: pages reused, not faulted in again
    for name in THREAD_VARIABLES:
        os.environ.setdefault(name, str(threads))


@cache
def load_stage(ref: str) -> Stage:
    module, attr = ref.split(":")
    return getattr(importlib.import_module(module), attr)


@cache
def load_run_config(run_root: str) -> PipelineConfig:
    return RunDir(run_root).load_config()


def execute_shard(task: ShardTask) -> ShardResult:
    """Run one shard in this process; every outcome, errors included, comes back as a ShardResult."""
    started = time.time()
    worker = f"{socket.gethostname()}:{os.getpid()}"
    result = ShardResult(index=task.index, state="failed", started=started, worker=worker)
    run = RunDir(task.run_root)
    where = run.root
    try:
        stage = load_stage(task.stage_ref)
        where = run.stage_dir(stage.name)
        out = stage.run_shard(load_run_config(task.run_root), run, task)
        path = run.shard_path(stage.name, task.index)
        result.state, result.samples, result.details = "done", out.samples, out.details
        result.sha256, result.bytes = sha256_file(path), path.stat().st_size
    except ShardSkipped as skip:
        result.state, result.error, result.details = "skipped", str(skip), skip.details
    except Exception as err:
        result.errno = storage_errno(err)
        if result.errno is not None:  # one line, whatever the library said (HDF5's message spans lines)
            fault = StorageError.of(err, where)  # type: ignore[arg-type]
            result.error, result.fault_dir = str(fault), str(fault.where)
        else:
            result.error = f"{type(err).__name__}: {err}".splitlines()[0]
        result.traceback = traceback.format_exc()
    result.finished = time.time()
    return result
