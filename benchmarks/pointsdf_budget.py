"""PointSDF's test IoU against its training budget, on a generated run's views (say, the quickstart's).

Trains PointSDF with the project's training loop (`train_network`, the run's `train.pointsdf` settings and
batch-norm re-estimation) into a scratch directory, and after every epoch scores views by the sign of the
learned SDF at the IoU metric's uniform points (`selection.SignIoU`): that epoch's model on the validation and
test views, and the best epoch's model (by `--select`) on the test views. That skips MISE and marching
cubes, so it tracks the report's IoU at a fraction of the cost
(docs/experiments.md, "Sign IoU as a stand-in for the report's IoU"), shows whether more epochs would
reach a target, and whether the validation score picks good epochs.

    python benchmarks/pointsdf_budget.py --run runs/quickstart --epochs 12 [--select val_iou] [--points N]
"""

from __future__ import annotations

import recongen  # noqa: F401  (first: pins OpenBLAS's kernels before numpy loads)

# isort: split

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

import torch

from pipelines.config.schema import volume_of
from pipelines.engine.rundir import RunDir
from pipelines.jobs.train import train_and_val, train_settings
from recongen.meshes.catalog import read_catalog
from recontrain.data.datasets import split_of_meshes
from recontrain.evaluation.held_out import views_of_split
from recontrain.evaluation.reconstruct import load_trained
from recontrain.training.loop import train_network
from recontrain.training.selection import SignIoU


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--run", type=Path, required=True, help="a run with its meshes and views stages done")
    ap.add_argument("--epochs", type=int, default=12)
    ap.add_argument("--per-object", type=int, default=2, help="test views per object (quickstart: 2)")
    ap.add_argument("--points", type=int, default=10_000, help="IoU points per view (the metric: 100,000)")
    ap.add_argument("--select", choices=("val_loss", "val_iou"), help="best epoch by (default: the run's)")
    a = ap.parse_args()
    run = RunDir(a.run)
    cfg = run.load_config()
    a.select = a.select or cfg.train.select_by
    s = dataclasses.replace(train_settings(cfg, "pointsdf"), epochs=a.epochs, validate_from=0)  # every epoch
    sets = train_and_val(run, split_of_meshes(run.stage_dir("meshes")), cfg, "pointsdf")
    catalog = {m.mesh_id: m for m in read_catalog(run.stage_dir("meshes"))}
    views = run.stage_dir("views")
    volume = volume_of(cfg)
    test = SignIoU(views_of_split(views, catalog, a.per_object), a.points, volume=volume)
    val_views = views_of_split(views, catalog, cfg.train.val_iou_views, split="val")
    val = SignIoU(val_views, a.points, volume=volume)
    print(f"{len(sets[0])} training views, {len(test.views)} test views, {len(val.views)} val views scored; "
          f"batch {s.batch_size}, lr {s.lr}, best epoch by {a.select}")  # fmt: skip
    with tempfile.TemporaryDirectory() as scratch:
        models = Path(scratch)
        start = time.perf_counter()

        def report(metrics: dict) -> None:  # type: ignore[type-arg]
            cpu = torch.device("cpu")
            epoch_net = load_trained("pointsdf", models, cpu, checkpoint="last.pt")
            own = test.per_group(epoch_net, cpu)
            own_test = own.get("all", 0.0)
            own_val = metrics["val_score"] if "val_score" in metrics else val(epoch_net, cpu)  # scored once
            best_epoch = torch.load(models / "pointsdf" / "best.pt", weights_only=False)["epoch"]
            scores = (
                own
                if best_epoch == metrics["epoch"]
                else test.per_group(load_trained("pointsdf", models, cpu), cpu)
            )
            minutes = (time.perf_counter() - start) / 60
            groups = "  ".join(f"{k.rsplit('/', 1)[-1]} {v:.3f}" for k, v in scores.items())
            print(f"epoch {metrics['epoch'] + 1:3d}  step {metrics['step']:5d}  {minutes:5.1f} min  "
                  f"this epoch: val loss {metrics['val_loss']:.4f}, val IoU {own_val:.3f}, test IoU "
                  f"{own_test:.3f}  |  best epoch's model, test IoU: {groups}")  # fmt: skip

        score = val if a.select == "val_iou" else None
        train_network("pointsdf", *sets, models / "pointsdf", models, s, on_epoch=report, score=score)


if __name__ == "__main__":
    main()
