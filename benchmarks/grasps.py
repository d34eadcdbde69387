"""The grasps stage: attempts per second on this machine in floating and arm mode, and the success rate and
class balance over the quickstart meshes, per source.

Target (issue 4): >= 10 attempts/s in floating mode; a success rate between 20% and 80%.

    python benchmarks/grasps.py [--workers 2]
"""

from __future__ import annotations

import recongen  # noqa: F401  (first: pins OpenBLAS's kernels before numpy loads)

# isort: split

import argparse
import collections
import tempfile
import time
from pathlib import Path

import numpy as np

from pipelines.jobs.generate import ExecOptions, generate
from recongen.store.shards import StageReader


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for mode in ("floating", "arm"):
            run = Path(tmp) / mode
            sets = [f"grasps.mode={mode}"]
            generate("quickstart", run, sets, "meshes", ExecOptions(workers=args.workers))
            start = time.perf_counter()
            result = generate("quickstart", run, sets, "grasps", ExecOptions(workers=args.workers))
            seconds = time.perf_counter() - start
            attempts = result.stages[-1].samples
            reader = StageReader(run / "grasps")
            labels, ids, failures = reader.column("label"), reader.column("mesh_id"), reader.column("failure")
            top = reader.column("top_grasp")
            print(
                f"{mode}: {attempts} attempts in {seconds:.1f} s = {attempts / seconds:.1f} attempts/s "
                f"({args.workers} workers, {result.stages[-1].done} meshes)"
            )
            rates = f"top {labels[top].mean():.1%}, side {labels[~top].mean():.1%}"
            print(f"  success {labels.mean():.1%} ({rates})")
            for source in sorted({i.split("/")[0] + "/" + i.split("/")[1] for i in ids}):
                mask = np.array([i.startswith(source + "/") for i in ids])
                print(f"  {source}: {labels[mask].mean():.1%} of {mask.sum()}")
            print("  failures:", dict(collections.Counter(f for f in failures if f).most_common(4)))
            if mode == "floating":
                ok = attempts / seconds >= 10 and 0.2 <= labels.mean() <= 0.8
                print(f"  targets (>= 10 attempts/s, 20-80% success): {'PASS' if ok else 'FAIL'}")


if __name__ == "__main__":
    main()
