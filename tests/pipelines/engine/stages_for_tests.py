"""Stages with controllable behaviour for engine tests: deterministic arrays, slowness, failures."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from pipelines.config.schema import PipelineConfig
from pipelines.engine.rundir import RunDir
from pipelines.engine.stage import ShardOutput, ShardSkipped, ShardTask, Stage, progress_reporter
from recongen.store.schema import STAGE_COLUMNS, Column
from recongen.store.shards import write_shard

STAGE_COLUMNS["toy"] = {"value": Column("float32", (8,)), "index": Column("int64")}


class ToyStage(Stage):
    """Shard i holds i % 3 + 1 rows of seeded random numbers; shards listed in `skip` are skipped."""

    name = "toy"
    ref = "tests.pipelines.engine.stages_for_tests:TOY"
    shards = 12
    delay = 0.0
    skip: tuple[int, ...] = ()
    fail_marker: str = ""
    """While this file exists, shard 0 raises (to test retries and resume of failed shards)."""
    row_delay = 0.0
    """Seconds per row, each row reported to the progress bar as it is made (a long shard, as a trial's)."""

    def plan(self, cfg: PipelineConfig, run: RunDir) -> list[dict[str, Any]]:
        # Everything a worker needs travels in the spec: spawned workers re-import this module fresh.
        return [
            {
                "rows": i % 3 + 1,
                "skip": i in self.skip,
                "delay": self.delay,
                "fail_marker": self.fail_marker,
                "row_delay": self.row_delay,
            }
            for i in range(self.shards)
        ]

    def run_shard(self, cfg: PipelineConfig, run: RunDir, task: ShardTask) -> ShardOutput:
        time.sleep(task.spec["delay"])
        if task.spec["skip"]:
            raise ShardSkipped("unusable input", {"mesh_id": f"toy/{task.index}"})
        marker = task.spec["fail_marker"]
        if task.index == 0 and marker and Path(marker).exists():
            raise RuntimeError("injected failure")
        rng = np.random.default_rng(task.seed)
        rows = task.spec["rows"]
        report = progress_reporter(run.stage_dir(self.name), task.index)
        for row in range(rows if task.spec.get("row_delay") else 0):
            time.sleep(task.spec["row_delay"])
            report(row + 1)
        columns = {"value": rng.random((rows, 8), dtype=np.float32), "index": np.full(rows, task.index)}
        attrs = {"shard_index": task.index, "seed": task.seed, "pipeline_hash": "test"}
        write_shard(run.shard_path(self.name, task.index), self.name, attrs, columns)
        return ShardOutput(rows)


TOY = ToyStage()
