"""PointSDF's test IoU against its training budget, on a generated run's views (say, the quickstart's).

Trains PointSDF with the project's training loop (`train_network`, the run's `train.pointsdf` settings and
batch-norm re-estimation) into a scratch directory, and after every epoch scores the test views by the sign
of the learned SDF at the IoU metric's uniform points (the true mesh's padded box, `metrics.iou`). That skips
MISE and marching cubes, so it tracks the report's IoU at a fraction of the cost (0.171 against the report's
0.169 on the same model) and shows whether more epochs would reach a target.

    python benchmarks/pointsdf_budget.py --run runs/quickstart --epochs 12 [--points 30000]
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from pipelines.rundir import RunDir
from pipelines.train_job import train_and_val, train_settings
from recongen.catalog import read_catalog
from recongen.mesh_scene import MeshScene
from recontrain.datasets import split_of_meshes
from recontrain.evaluation import group_of, summarise, test_views
from recontrain.metrics import IOU_BOX, normalising_transform, occupancy_iou
from recontrain.reconstruct import PointSDFField, load_trained, true_mesh
from recontrain.training import train_network


def scorer(run: RunDir, per_object: int, points: int) -> tuple[list, list]:  # type: ignore[type-arg]
    """Per test view: its cloud, the metric's points mapped into the object frame, and the truth there."""
    catalog = {m.mesh_id: m for m in read_catalog(run.stage_dir("meshes"))}
    views, truth = test_views(run.stage_dir("views"), catalog, per_object), []
    for v in views:
        gt = true_mesh(v.mesh, v.mesh_to_object)
        t = normalising_transform(gt)
        box = np.random.default_rng(0).uniform(-IOU_BOX, IOU_BOX, (points, 3))
        x = (box - t[:3, 3]) / t[0, 0]  # the metric normalises both meshes alike; undo it for the queries
        truth.append((x, MeshScene(gt.vertices, gt.faces).inside(x)))
    return views, truth


def sign_iou(net: torch.nn.Module, views: list, truth: list) -> dict[str, float]:  # type: ignore[type-arg]
    """Mean IoU, views averaged per object first as in the report: overall and per collection."""
    rows = []
    for v, (x, inside) in zip(views, truth, strict=True):
        pred = PointSDFField(net, v.points, torch.device("cpu"))(x) <= 0
        rows.append({"model": "pointsdf", "mesh_id": v.mesh.mesh_id, "group": group_of(v.mesh.mesh_id),
                     "iou": occupancy_iou(pred, inside)})  # fmt: skip
    return {group: stats["iou"]["mean"] for group, stats in summarise(rows)["pointsdf"].items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--run", type=Path, required=True, help="a run with its meshes and views stages done")
    ap.add_argument("--epochs", type=int, default=12)
    ap.add_argument("--per-object", type=int, default=2, help="test views per object (quickstart: 2)")
    ap.add_argument("--points", type=int, default=30_000, help="IoU points per view (the metric: 100,000)")
    a = ap.parse_args()
    run = RunDir(a.run)
    cfg = run.load_config()
    s = dataclasses.replace(train_settings(cfg, "pointsdf"), epochs=a.epochs)
    sets = train_and_val(run, split_of_meshes(run.stage_dir("meshes")), cfg, "pointsdf")
    views, truth = scorer(run, a.per_object, a.points)
    print(f"{len(sets[0])} training views, {len(views)} test views; batch {s.batch_size}, lr {s.lr}")
    with tempfile.TemporaryDirectory() as scratch:
        models = Path(scratch)
        start = time.perf_counter()

        def report(metrics: dict) -> None:  # type: ignore[type-arg]
            net = load_trained("pointsdf", models, torch.device("cpu"))
            scores = sign_iou(net, views, truth)
            minutes = (time.perf_counter() - start) / 60
            groups = "  ".join(f"{k.rsplit('/', 1)[-1]} {v:.3f}" for k, v in scores.items())
            print(f"epoch {metrics['epoch'] + 1:3d}  step {metrics['step']:5d}  {minutes:5.1f} min  "
                  f"val {metrics['val_loss']:.4f}  test IoU of the best-val model: {groups}")  # fmt: skip

        train_network("pointsdf", *sets, models / "pointsdf", models, s, on_epoch=report)


if __name__ == "__main__":
    main()
