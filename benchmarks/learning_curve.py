"""PointSDF's test IoU against its training data: the run's recipe trained on the first k views of every
training mesh (the builtin preset: k = 1, 5, 20 give about 800, 4,000 and 16,000 views, every shape at each
point), each point with the same wall-clock budget.

Each point trains with the project's loop (`train_network`, the run's `train.pointsdf` settings, best epoch by
the run's `select_by`) into a scratch directory and stops after the last epoch that fits the budget, the
encoder's geometry cache computed before the clock starts. Validation uses the first 2 views of each
validation mesh. The test IoU is the sign IoU of the learned SDF at `--points` uniform points of each test
view (`selection.SignIoU`, which tracks the report's IoU without MISE; docs/experiments.md, "Sign IoU as a
stand-in for the report's IoU") on the first `--per-object` views of every test object, per collection.

Target (issue 20): the largest point reaches a held-out random_urdfs test IoU of 0.65 in at most 90 minutes.

    python benchmarks/learning_curve.py --run runs/builtin [--views-per-mesh 1 5 20] [--minutes 90]
        [--out points.json] [--plot curve.png]
    python benchmarks/learning_curve.py --merge k1.json k5.json k20.json --plot curve.png  # points run apart
"""

from __future__ import annotations

import recongen  # noqa: F401  (first: pins OpenBLAS's kernels before numpy loads)

# isort: split

import argparse
import contextlib
import dataclasses
import json
import tempfile
import time
from pathlib import Path
from typing import Any

import torch

from pipelines.config.schema import volume_of
from pipelines.engine.rundir import RunDir
from pipelines.jobs.train import train_and_val, train_settings, val_scorer
from recongen.meshes.catalog import read_catalog
from recontrain.data.datasets import split_of_meshes
from recontrain.evaluation.held_out import views_of_split
from recontrain.evaluation.reconstruct import load_trained
from recontrain.training.loop import train_network
from recontrain.training.selection import SignIoU

VAL_VIEWS_PER_MESH = 2


class BudgetSpent(Exception):
    """Raised after the last epoch that fits the budget: its checkpoints are on disk."""


def train_point(run: RunDir, k: int, minutes: float, scratch: Path) -> dict[str, Any]:
    """Train PointSDF on the first k views of each training mesh for `minutes`; its best epoch's model."""
    cfg = run.load_config()
    # the budget ends it; every epoch validated, as the curve's points
    s = dataclasses.replace(train_settings(cfg, "pointsdf"), epochs=100_000, validate_from=0)
    train_set, val_set = train_and_val(run, split_of_meshes(run.stage_dir("meshes")), cfg, "pointsdf")
    train_set.first_rows(k)
    val_set.first_rows(VAL_VIEWS_PER_MESH)
    score = val_scorer(run, cfg) if cfg.train.select_by == "val_iou" else None
    clock: dict[str, float] = {}
    epochs: list[dict[str, Any]] = []

    def on_step(i: int, n: int) -> None:
        clock.setdefault("start", time.perf_counter())  # the first step: the geometry cache is ready

    def on_epoch(metrics: dict[str, Any]) -> None:
        now = time.perf_counter()
        last = now - clock.get("epoch_end", clock["start"])
        clock["epoch_end"] = now
        epochs.append({**metrics, "wall_seconds": last})
        minutes_in, val_score = (now - clock["start"]) / 60, metrics.get("val_score", float("nan"))
        print(f"  k={k}: epoch {metrics['epoch'] + 1}, {minutes_in:.1f} min, val loss "
              f"{metrics['val_loss']:.4f}, val score {val_score:.3f}", flush=True)  # fmt: skip
        if now + last - clock["start"] > minutes * 60:
            raise BudgetSpent

    with contextlib.suppress(BudgetSpent):
        train_network(
            "pointsdf", train_set, val_set, scratch / "pointsdf", scratch, s, on_epoch, on_step, score
        )
    return {"views": len(train_set), "epochs": epochs, "minutes": (clock["epoch_end"] - clock["start"]) / 60}


def table(points: list[dict[str, Any]]) -> str:
    """The points as a markdown table, fewest views first."""
    groups = list(points[0]["test_iou"])
    lines = ["| views | epochs | minutes | test sign IoU: " + " / ".join(groups) + " |", "|---|---|---|---|"]
    for p in sorted(points, key=lambda p: p["views"]):
        ious = " / ".join(f"{p['test_iou'][g]:.3f}" for g in groups)
        lines.append(f"| {p['views']} | {len(p['epochs'])} | {p['minutes']:.1f} | {ious} |")
    return "\n".join(lines)


def plot(points: list[dict[str, Any]], path: Path) -> None:
    """Test IoU per collection against training views (log axis)."""
    import matplotlib

    matplotlib.use("Agg")  # files only
    import matplotlib.pyplot as plt

    points = sorted(points, key=lambda p: p["views"])
    views = [p["views"] for p in points]
    fig, ax = plt.subplots(figsize=(5, 3.5))
    for group in points[0]["test_iou"]:
        ax.plot(views, [p["test_iou"][group] for p in points], "o-", label=group)
    ax.axhline(0.65, color="grey", ls="--", lw=1, label="issue 20: random_urdfs 0.65")
    ax.set_xscale("log")
    ax.set(xlabel="training views", ylabel="test sign IoU", ylim=(0, 1))
    budget = points[0].get("budget_minutes")  # points saved before the budget was recorded have none
    ax.set_title(f"PointSDF, {budget:g} min of training a point" if budget else "PointSDF", fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--run", type=Path, help="a run with its meshes and views stages done")
    ap.add_argument("--views-per-mesh", type=int, nargs="+", default=[1, 5, 20])
    ap.add_argument("--minutes", type=float, default=90.0, help="training budget of each point")
    ap.add_argument("--per-object", type=int, default=2, help="test views per object")
    # 10,000 moved the quickstart's test score by at most 0.002 from 30,000 (docs/experiments.md, "Sign IoU
    # as a stand-in"); 100,000 at 222 test views took over 10 minutes a point here
    ap.add_argument(
        "--points", type=int, default=10_000, help="IoU points per test view (the metric: 100,000)"
    )
    ap.add_argument("--out", type=Path, help="write the points (trained or merged) as JSON here")
    ap.add_argument("--merge", type=Path, nargs="+", help="no training: the points of these --out files")
    ap.add_argument("--plot", type=Path, help="draw the curve into this PNG")
    a = ap.parse_args()
    if a.merge:
        points = [p for f in a.merge for p in json.loads(f.read_text())]
        if len({p.get("budget_minutes") for p in points}) > 1:
            raise SystemExit("error: the merged points were trained under different budgets")
    elif a.run:
        points = train_points(a)
    else:
        raise SystemExit("error: give --run (train the points) or --merge (saved points)")
    print("\n" + table(points))
    if a.out:  # merged points too: one file for the whole curve
        a.out.write_text(json.dumps(points, indent=1))
    if a.plot:
        plot(points, a.plot)


def train_points(a: argparse.Namespace) -> list[dict[str, Any]]:
    """Train and score each --views-per-mesh point."""
    run = RunDir(a.run)
    cfg = run.load_config()
    catalog = {m.mesh_id: m for m in read_catalog(run.stage_dir("meshes"))}
    test = SignIoU(
        views_of_split(run.stage_dir("views"), catalog, a.per_object), a.points, volume=volume_of(cfg)
    )
    threads = torch.get_num_threads()
    print(f"{len(test.views)} test views; {a.minutes:g} min of training a point; {threads} threads")
    points = []
    for k in a.views_per_mesh:
        with tempfile.TemporaryDirectory() as tmp:
            point = train_point(run, k, a.minutes, Path(tmp))
            net = load_trained("pointsdf", Path(tmp), torch.device("cpu"))
            point |= {"views_per_mesh": k, "budget_minutes": a.minutes, "test_points": a.points,
                      "test_iou": test.per_group(net, torch.device("cpu"))}  # fmt: skip
        points.append(point)
        groups = "  ".join(f"{g}: {v:.3f}" for g, v in point["test_iou"].items())
        print(f"k={k}: {point['views']} views, {len(point['epochs'])} epochs in {point['minutes']:.1f} min; "
              f"test IoU {groups}", flush=True)  # fmt: skip
    return points


if __name__ == "__main__":
    main()
