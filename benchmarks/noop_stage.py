"""A stage whose shards do no work (each writes an empty file), to measure the engine's own bookkeeping."""

from __future__ import annotations

from typing import Any

from pipelines.config.schema import PipelineConfig
from pipelines.engine.rundir import RunDir
from pipelines.engine.stage import ShardOutput, ShardTask, Stage
from recongen.store.records import commit_file, partial_path


class NoopStage(Stage):
    name = "noop"
    ref = "noop_stage:NOOP"
    shards = 10_000

    def plan(self, cfg: PipelineConfig, run: RunDir) -> list[dict[str, Any]]:
        return [{} for _ in range(self.shards)]

    def run_shard(self, cfg: PipelineConfig, run: RunDir, task: ShardTask) -> ShardOutput:
        final = run.shard_path(self.name, task.index)
        tmp = partial_path(final)
        tmp.write_bytes(b"")
        commit_file(tmp, final)
        return ShardOutput(samples=1)


NOOP = NoopStage()
