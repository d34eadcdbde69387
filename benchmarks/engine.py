"""Engine bookkeeping: a stage of 10,000 shards that do no work, through the local executor.

Target (issue 2): under 20 s on a 2-core machine, i.e. finishing a shard is O(1) - one record file written
atomically - and never a rewrite of a growing manifest. Also times the resume scan of the finished stage
(every record read and every checksum verified), and a naive baseline that rewrites one manifest of all
records after each shard, as a single JSON file would.

    python benchmarks/engine.py [--shards 10000] [--workers 2]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from noop_stage import NOOP

from pipelines.config.schema import PipelineConfig
from pipelines.engine.driver import drive_stage
from pipelines.engine.executors import LocalExecutor
from pipelines.engine.rundir import RunDir


def naive_manifest(shards: int, folder: Path) -> float:
    """Baseline: one manifest JSON rewritten after every finished shard (O(n) per shard, O(n^2) total)."""
    manifest = folder / "manifest.json"
    records: list[dict[str, object]] = []
    start = time.perf_counter()
    for i in range(shards):
        records.append({"shard": i, "state": "done", "samples": 1, "sha256": "0" * 64})
        tmp = manifest.with_suffix(".tmp")
        tmp.write_text(json.dumps(records))
        tmp.replace(manifest)
    return time.perf_counter() - start


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--shards", type=int, default=10_000)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    NOOP.shards = args.shards
    cfg = PipelineConfig()
    with tempfile.TemporaryDirectory() as tmp:
        run = RunDir(Path(tmp) / "run")
        run.freeze_config(cfg)
        executor = LocalExecutor(args.workers)
        start = time.perf_counter()
        report = drive_stage(run, NOOP, cfg, executor, retries=0)
        first = time.perf_counter() - start
        start = time.perf_counter()
        again = drive_stage(run, NOOP, cfg, executor, retries=0)
        rescan = time.perf_counter() - start
        executor.shutdown()
        assert report.done == args.shards and again.done == args.shards
        naive = naive_manifest(args.shards, Path(tmp))
    print(f"stage of {args.shards} no-op shards, {args.workers} local workers:")
    print(f"  engine, whole stage:          {first:7.2f} s  ({args.shards / first:,.0f} shards/s)")
    print(f"  engine, resume scan (verify): {rescan:7.2f} s")
    print(f"  naive manifest rewrite alone: {naive:7.2f} s  (bookkeeping only, no shard work)")
    print(f"  target: whole stage < 20 s -> {'PASS' if first < 20 else 'FAIL'}")


if __name__ == "__main__":
    main()
