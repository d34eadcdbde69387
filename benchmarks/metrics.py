"""Scoring reconstructions against the truth on a trained run's test views: Table I's three metrics for
PointSDF's and VoxelCNN's mesh of each view, as `recon-grasp evaluate` scores them (the truth prepared once a
view, 64-point KD-tree leaves) against the naive way (the truth's inside mask, samples and tree made again
for every mesh, scipy's 16-point leaves), interleaved view by view, with the metrics checked equal.

The meshes are made first, outside the clock.

    python benchmarks/metrics.py --run runs/quickstart [--views 12]
"""

from __future__ import annotations

import recongen  # noqa: F401  (first: pins OpenBLAS's kernels before numpy loads)

# isort: split

import argparse
import time
from pathlib import Path

import torch

from pipelines.config.schema import volume_of
from pipelines.engine.rundir import RunDir
from pipelines.errors import ConfigError
from recongen.meshes.catalog import read_catalog
from recontrain.evaluation import metrics
from recontrain.evaluation.held_out import RECON_MODELS, views_of_split
from recontrain.evaluation.metrics import Truth, mesh_metrics
from recontrain.evaluation.reconstruct import load_trained, pointsdf_mesh, true_mesh, voxelcnn_mesh


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--run", type=Path, default=Path("runs/quickstart"))
    ap.add_argument("--views", type=int, default=12, help="test views to score (each by both models)")
    args = ap.parse_args()
    run = RunDir(args.run)
    if not (run.root / "models" / "pointsdf" / "best.pt").is_file():
        raise ConfigError(f"{run.root} has no trained PointSDF: run `recon-grasp run` first")
    cfg, cpu = run.load_config(), torch.device("cpu")
    catalog = {m.mesh_id: m for m in read_catalog(run.stage_dir("meshes"))}
    views = views_of_split(run.stage_dir("views"), catalog, cfg.evaluate.views_per_object)[: args.views]
    nets = {name: load_trained(name, run.root / "models", cpu) for name in RECON_MODELS}
    cases, volume = [], volume_of(cfg)
    for view in views:
        with torch.no_grad():
            pointsdf = pointsdf_mesh(nets["pointsdf"], view.points, cfg.evaluate.resolution, cpu, volume,
                                     cfg.evaluate.mise_start).mesh  # fmt: skip
            voxelcnn = voxelcnn_mesh(nets["voxelcnn"], view.points, cpu)
        cases.append((true_mesh(view.mesh, view.mesh_to_object), [pointsdf, voxelcnn]))
    seed, seconds, leaf = cfg.run.seed, {"once": 0.0, "naive": 0.0}, metrics.KD_LEAF
    for gt, meshes in cases:
        start = time.perf_counter()
        truth = Truth.of(gt, seed=seed)
        once = [mesh_metrics(m, truth) for m in meshes]
        seconds["once"] += time.perf_counter() - start
        metrics.KD_LEAF = 16  # scipy's default
        start = time.perf_counter()
        naive = [mesh_metrics(m, gt, seed=seed) for m in meshes]
        seconds["naive"] += time.perf_counter() - start
        metrics.KD_LEAF = leaf
        if once != naive:
            raise SystemExit(f"the two ways scored a view differently: {once} against {naive}")
    n = 2 * len(cases)
    print(f"{len(cases)} test views of {args.run}, {n} meshes: the truth once a view, {leaf}-point leaves "
          f"{seconds['once'] / n:.3f} s a mesh against {seconds['naive'] / n:.3f} s made for every mesh with "
          f"16-point leaves ({seconds['naive'] / seconds['once']:.2f}x); the same metrics")  # fmt: skip


if __name__ == "__main__":
    main()
