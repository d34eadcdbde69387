"""The `evaluate` job: reconstruction and grasp evaluations on the run's test split, written as report/."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from pipelines.config.loader import config_hash, with_overrides
from pipelines.config.schema import PipelineConfig, volume_of
from pipelines.engine.lock import RunLock
from pipelines.engine.rundir import RunDir
from pipelines.engine.timings import timed
from pipelines.errors import BadInput, storage_faults
from pipelines.jobs.train import check_pipeline, models_fingerprint, require_models, require_stage
from recongen.meshes.catalog import CatalogMesh, read_catalog
from recongen.store.records import write_bytes_atomic
from recontrain.data.datasets import GraspClouds
from recontrain.evaluation.figures import calibration_figure, f1_figure, gallery_figure, slice_figure
from recontrain.evaluation.held_out import (
    GRASP_MODELS,
    RECON_MODELS,
    evaluate_grasps,
    evaluate_reconstruction,
    summarise,
    views_of_split,
)
from recontrain.evaluation.reconstruct import PointSDFField, load_trained, sdf_slice
from recontrain.evaluation.report import write_report, write_rows
from recontrain.training.allocator import retain_freed_memory
from recontrain.training.distributed import pick_device

WHAT = ("recon", "grasp", "all")


def report_is_current(run: RunDir, cfg: PipelineConfig) -> bool:
    """Whether report/ holds both evaluations, each of the models there are now, under this config: then
    `run` keeps it rather than evaluating again."""
    previous = previous_report(run.root / "report")
    info = previous.get("run", {})
    if not (previous.get("reconstruction") and previous.get("grasps")):
        return False
    try:
        h = config_hash(cfg)
        now = {
            "recon_models": models_fingerprint(run, RECON_MODELS),
            "grasp_models": models_fingerprint(run, GRASP_MODELS),
            "recon_pipeline_hash": h,
            "grasp_pipeline_hash": h,
        }
    except FileNotFoundError:
        return False
    return all(info.get(k) == v for k, v in now.items())


def evaluate(
    pipeline: str | Path | None,
    run_root: str | Path,
    what: str = "all",
    overrides: list[str] | None = None,
    on_view: Callable[[int, int], None] | None = None,
) -> Path:
    """Evaluate the trained models on the test split and write report/; returns report.md's path."""
    if what not in WHAT:
        raise BadInput(f"--what {what!r}: one of {', '.join(WHAT)}")
    run = RunDir(run_root)
    cfg = with_overrides(check_pipeline(run, pipeline, ("evaluate",)), overrides or [], ("evaluate",))
    recon, grasp = what in ("recon", "all"), what in ("grasp", "all")
    if recon:
        require_stage(run, "views", "the reconstruction evaluation")
        require_models(run, RECON_MODELS, "the reconstruction evaluation")
    if grasp:
        require_stage(run, "grasps", "the grasp evaluation")
        require_models(run, GRASP_MODELS, "the grasp evaluation")
    out = run.root / "report"
    with storage_faults(run.root / "report"), RunLock(run.root), timed(run.root, "evaluate"):
        previous = previous_report(out)
        device = pick_device(cfg.train.device)
        if device.type == "cpu":
            retain_freed_memory()  # MISE's decodes of 65,536 queries: pages reused, not faulted in again
        catalog = {m.mesh_id: m for m in read_catalog(run.stage_dir("meshes"))}
        info = run_info(cfg)
        summary, grasps = previous.get("reconstruction"), previous.get("grasps")
        for part, names, now in (("recon", RECON_MODELS, recon), ("grasp", GRASP_MODELS, grasp)):
            # what each part was made with, models and config, for `report_is_current`
            keys = (f"{part}_models", f"{part}_pipeline_hash")
            if now:
                info.update(zip(keys, (models_fingerprint(run, names), info["pipeline_hash"]), strict=True))
            else:
                info.update({k: previous.get("run", {}).get(k) for k in keys})
        out.mkdir(parents=True, exist_ok=True)
        if recon:
            summary = _reconstruction(run, cfg, catalog, device, out, info, on_view)
        elif summary:
            info.update({k: previous["run"][k] for k in ("test_objects", "test_views", "resolution")})
        if grasp:
            splits = {mesh_id: m.split for mesh_id, m in catalog.items()}  # the catalog is read already
            data = GraspClouds(run.stage_dir("grasps"), splits, "test")
            if not len(data):
                raise BadInput("the grasps stage has no test-split attempts to evaluate")
            grasps = evaluate_grasps(data, run.root / "models", device)
        if grasps:
            f1_figure(grasps, out / "f1.png")
            calibration_figure(grasps, out / "calibration.png")
        trials = previous.get("trials")
        figures = existing_figures(out, bool(summary), bool(grasps), bool(trials))
        return write_report(out, info, summary, grasps, figures, trials)


def _reconstruction(
    run: RunDir,
    cfg: PipelineConfig,
    catalog: dict[str, CatalogMesh],
    device: torch.device,
    out: Path,
    info: dict[str, Any],
    on_view: Callable[[int, int], None] | None,
) -> dict[str, Any]:
    """Table I's evaluation: every test view reconstructed by both models, the CSV, gallery and slices."""
    views = views_of_split(run.stage_dir("views"), catalog, cfg.evaluate.views_per_object)
    if not views:
        raise BadInput("the views stage has no valid views of test-split objects to evaluate")
    nets = {name: load_trained(name, run.root / "models", device) for name in RECON_MODELS}
    volume = volume_of(cfg)
    e = cfg.evaluate
    res = evaluate_reconstruction(
        views, nets, e.resolution, device, cfg.run.seed, on_view, volume, e.mise_start
    )
    write_rows(res.rows, out / "reconstruction.csv")
    info.update({"test_objects": len({v.mesh.mesh_id for v in views}), "test_views": len(views)})
    shown = list(dict.fromkeys(e.view.mesh.mesh_id for e in res.examples))[: cfg.evaluate.gallery_objects]
    examples = [e for e in res.examples if e.view.mesh.mesh_id in shown]
    truths = {e.view.mesh.mesh_id: e.truth for e in examples}
    meshes = out / "meshes"
    meshes.mkdir(exist_ok=True)
    for e in examples:  # exported for a viewer: <object>_<model>.ply beside the truth
        stem = e.view.mesh.mesh_id.replace("/", "_")
        if e.mesh is not None:
            write_bytes_atomic(meshes / f"{stem}_{e.model}.ply", e.mesh.export(file_type="ply"))
        write_bytes_atomic(meshes / f"{stem}_truth.ply", truths[e.view.mesh.mesh_id].export(file_type="ply"))
    gallery_figure(examples, truths, out / "gallery.png")
    slices = {
        e.view.mesh.mesh_id: sdf_slice(
            PointSDFField(nets["pointsdf"], e.view.points, device), e.truth, volume=volume
        )
        for e in examples
        if e.model == "pointsdf"
    }
    slice_figure(slices, out / "sdf_slices.png")
    return summarise(res.rows)


FIGURES = {
    "gallery.png": "Test objects: input cloud, PointSDF (MISE), VoxelCNN and the true mesh (cf. Fig. 3)",
    "sdf_slices.png": "PointSDF's SDF on the plane y = 0 of the object frame; black: its zero level, white "
    "dashed: the true surface",
    "f1.png": "F1 of the grasp classifiers and the geometry-blind baseline (cf. Fig. 4)",
    "calibration.png": "Calibration of the grasp classifiers on the test attempts",
    "trials.png": "Success rate of the planners per held-out object and camera placement (cf. Fig. 7)",
}


def existing_figures(out: Path, recon: bool, grasp: bool, trials: bool = False) -> list[tuple[str, str]]:
    """The report's figures for the parts it has, those on disk."""
    wanted = (["gallery.png", "sdf_slices.png"] if recon else []) + (
        ["f1.png", "calibration.png"] if grasp else []
    )
    wanted += ["trials.png"] if trials else []
    return [(f, FIGURES[f]) for f in wanted if (out / f).is_file()]


def run_info(cfg: PipelineConfig) -> dict[str, Any]:
    """The report's header facts; the test counts are filled in by the reconstruction evaluation."""
    return {"name": cfg.run.name, "pipeline_hash": config_hash(cfg), "seed": cfg.run.seed,
            "resolution": cfg.evaluate.resolution, "test_objects": 0, "test_views": 0}  # fmt: skip


def previous_report(out: Path) -> dict[str, Any]:
    """The last report's numbers, so `--what grasp` keeps the reconstruction part and vice versa."""
    try:
        return json.loads((out / "metrics.json").read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return {}
