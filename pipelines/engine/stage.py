"""What a stage is: a plan (the list of shard specs, written once) and a function that makes one shard."""

from __future__ import annotations

import contextlib
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pipelines.config.schema import PipelineConfig
from pipelines.engine.rundir import RunDir
from recongen.store.records import write_bytes_atomic


class ShardSkipped(Exception):
    """The shard's input cannot be used (e.g. a bad mesh): skipped with the reason, never retried."""

    def __init__(self, reason: str, details: dict[str, Any] | None = None):
        super().__init__(reason)
        self.details = details or {}


@dataclass(frozen=True)
class ShardTask:
    stage_ref: str
    """'module:attribute' of the Stage object, so any worker process or machine can import it."""
    run_root: str
    index: int
    seed: int
    spec: dict[str, Any]
    attempt: int = 1


def shard_attrs(cfg: PipelineConfig, task: ShardTask) -> dict[str, Any]:
    """The attributes every shard carries (DESIGN's schema), and the catalog shard of a per-mesh stage's."""
    from pipelines.config.loader import config_hash  # the loader is heavier than the schema: when writing

    attrs = {"shard_index": task.index, "seed": task.seed, "pipeline_hash": config_hash(cfg)}
    if "mesh_shard" in task.spec:
        attrs["mesh_shard"] = task.spec["mesh_shard"]
    return attrs


def progress_path(stage_dir: Path, index: int) -> Path:
    """Where a shard in the making says how far it has come, for the driver's progress bar."""
    return stage_dir / f"shard-{index:05d}.progress"


def progress_reporter(stage_dir: Path, index: int) -> Callable[[int], None]:
    """A callback for a long shard's science: called with the samples made so far, it records them where the
    driver looks while the shard runs (a tiny file, replaced whole; losing one is harmless)."""

    def report(samples: int) -> None:
        with contextlib.suppress(OSError):
            write_bytes_atomic(progress_path(stage_dir, index), str(samples).encode())

    return report


def read_progress(stage_dir: Path, index: int) -> int:
    """Samples a shard in the making has reported (0 before it reports, or once it is recorded)."""
    try:
        return int(progress_path(stage_dir, index).read_text())
    except (OSError, ValueError):
        return 0


@dataclass
class ShardOutput:
    samples: int
    details: dict[str, Any] = field(default_factory=dict)


class Stage(ABC):
    """A generation stage. Subclasses are instantiated once at module level and referenced by `ref`."""

    name: str = ""
    ref: str = ""
    requires: tuple[str, ...] = ()
    """Stages that must be complete (nothing pending or failed) before this one is planned."""

    def check(self, cfg: PipelineConfig) -> None:  # noqa: B027 - optional hook
        """Validate the inputs the config names, before anything is written; raise BadInput."""

    @abstractmethod
    def plan(self, cfg: PipelineConfig, run: RunDir) -> list[dict[str, Any]]:
        """The JSON shard specs of this stage, one per shard, deterministic for a config."""

    @abstractmethod
    def run_shard(self, cfg: PipelineConfig, run: RunDir, task: ShardTask) -> ShardOutput:
        """Make shard `task.index`: write run.shard_path(...) atomically; raise ShardSkipped for bad input."""
