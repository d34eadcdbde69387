"""What a stage is: a plan (the list of shard specs, written once) and a function that makes one shard."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any

from pipelines.config.schema import PipelineConfig
from pipelines.engine.rundir import RunDir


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
