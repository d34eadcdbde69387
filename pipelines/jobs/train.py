"""The `train` job: datasets from the run's shards, models in dependency order, checkpoints under models/."""

from __future__ import annotations

import contextlib
import hashlib
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipelines.config.loader import changed_keys, load_pipeline, with_overrides
from pipelines.config.schema import PipelineConfig, volume_of
from pipelines.engine.lock import RunLock
from pipelines.engine.rundir import RunDir
from pipelines.engine.status import stage_status
from pipelines.engine.timings import timed
from pipelines.errors import BadInput, storage_faults
from recongen.meshes.catalog import read_catalog
from recongen.store.records import write_json_atomic
from recontrain.data.datasets import GraspClouds, GraspsDataset, ViewsDataset, split_of_meshes
from recontrain.evaluation.held_out import views_of_split
from recontrain.models.factory import ENCODER_OF, NETWORKS, Architecture, LayoutMismatch, build_network
from recontrain.models.prior import fit_prior
from recontrain.training.calibration import calibrate_checkpoint
from recontrain.training.distributed import is_main, pick_device
from recontrain.training.loop import TrainSettings, train_network
from recontrain.training.selection import SignIoU

MODELS = (*NETWORKS, "prior")
ORDER = ("pointsdf", "voxelcnn", "grasp-pointsdf-scratch", "grasp-pointsdf-fixed", "grasp-voxelcnn-scratch",
         "grasp-voxelcnn-fixed", "grasp-blind", "prior")  # fmt: skip
"""`all` trains in this order: a fixed grasp net needs its reconstruction model first."""


def _stage_of(model: str) -> str:
    return "views" if model in ("pointsdf", "voxelcnn") else "grasps"


def require_stage(run: RunDir, stage: str, purpose: str) -> None:
    """Refuse, naming the command to run, when a stage is not finished."""
    st = stage_status(run, stage)
    if st is None or st.done == 0 or not st.complete:
        raise BadInput(
            f"{purpose} needs the {stage} stage: "
            f"run `recon-grasp generate PIPELINE --run {run.root} --stage {stage}`"
        )


def model_file(run: RunDir, name: str) -> Path:
    """The file a trained model is used from: best.pt, or the prior's prior.npz."""
    return run.root / "models" / name / ("prior.npz" if name == "prior" else "best.pt")


def models_fingerprint(run: RunDir, names: tuple[str, ...]) -> str:
    """A digest of the models' files: results made with other models are not to be mixed in or reused."""
    h = hashlib.sha256()
    for name in names:
        h.update(model_file(run, name).read_bytes())
    return h.hexdigest()[:16]


def require_models(run: RunDir, names: tuple[str, ...], purpose: str) -> None:
    """Refuse, naming the command to run, when a trained model (or the prior) is missing."""
    missing = [n for n in names if not model_file(run, n).is_file()]
    if missing:
        raise BadInput(
            f"{purpose} needs trained {', '.join(missing)}: "
            f"run `recon-grasp train --run {run.root} --model all`"
        )


def check_pipeline(run: RunDir, pipeline: str | Path | None, sections: tuple[str, ...]) -> PipelineConfig:
    """The run's config, or the given pipeline file's where it differs from the run's in `sections` only
    (training or evaluation settings may change; the data keys are frozen with the shards)."""
    cfg = run.load_config()
    if pipeline is None:
        return cfg
    given = load_pipeline(pipeline)
    data_changed = [k for k in changed_keys(cfg, given) if k.split(".")[0] not in sections]
    if data_changed:
        raise BadInput(f"{pipeline} differs from the run's data config ({', '.join(data_changed)})")
    return given


def train_settings(cfg: PipelineConfig, model: str) -> TrainSettings:
    """The run config's training settings of one network."""
    m = getattr(cfg.train, model.replace("-", "_"))
    t = cfg.train
    arch = Architecture(t.encoder_head, t.query_dropout, t.local_neighbours, t.hand_probes, t.grasp_head,
                        tuple(t.probe_centre), m.members)  # fmt: skip
    return TrainSettings(m.epochs, m.batch_size, m.lr, workers=t.loader_workers, device=t.device,
                         seed=cfg.run.seed, amp=t.amp, bn_batches=t.bn_recalibration_batches,
                         architecture=arch, cosine=m.lr_schedule == "cosine", ema=m.ema,
                         sdf_clamp=t.sdf_clamp, geometry=t.geometry_cache,
                         validate_from=m.validate_from, cloud_copies=m.cloud_copies,
                         cloud_keep=t.cloud_keep, cloud_jitter=t.cloud_jitter)  # fmt: skip


def _train_prior(run: RunDir, splits: dict[str, str], cfg: PipelineConfig) -> dict[str, Any]:
    grasps = GraspsDataset(run.stage_dir("grasps"), splits, "train")
    configs = grasps.configs()
    if len(configs) < 10:
        raise BadInput(f"the prior needs training grasps; the run has {len(configs)}")
    try:
        gmm = fit_prior(configs, seed=cfg.run.seed)
    except ValueError as err:  # scikit-learn's "ill-defined empirical covariance": say it in one line
        why = str(err).split(" (")[0]
        raise BadInput(f"the grasp prior could not be fitted to {len(configs)} grasps: {why}") from None
    top = grasps.column("top_grasp").astype(bool)
    member = gmm.predict(configs)
    top_share = [top[member == k].mean() if (member == k).any() else 1.0 for k in range(len(gmm.weights_))]
    out = run.root / "models" / "prior"
    out.mkdir(parents=True, exist_ok=True)
    np.savez(out / "prior.npz", weights=gmm.weights_, means=gmm.means_, covariances=gmm.covariances_,
             side_component=int(np.argmin(top_share)))  # synthesis seeds from the side grasps  # fmt: skip
    metrics = {"train_log_likelihood": float(gmm.score(configs)), "samples": len(configs)}
    write_json_atomic(out / "metrics.json", metrics)
    return metrics


def train_and_val(
    run: RunDir, splits: dict[str, str], cfg: PipelineConfig, name: str
) -> list[ViewsDataset] | list[GraspClouds]:
    """A network's training and validation sets from its stage's shards."""
    stage = run.stage_dir(_stage_of(name))
    if _stage_of(name) == "views":
        n = cfg.train.sdf_points_per_view
        return [ViewsDataset(stage, splits, s, n, cfg.run.seed) for s in ("train", "val")]
    return [GraspClouds(stage, splits, s) for s in ("train", "val")]


def val_scorer(run: RunDir, cfg: PipelineConfig) -> SignIoU | None:
    """PointSDF's sign IoU on the first views of each validation object (None on rank > 0: it never
    writes)."""
    if not is_main():
        return None
    catalog = {m.mesh_id: m for m in read_catalog(run.stage_dir("meshes"))}
    views = views_of_split(run.stage_dir("views"), catalog, cfg.train.val_iou_views, split="val")
    if not views:
        raise BadInput(
            "train.select_by = 'val_iou' needs valid views of validation objects; the run has none"
        )
    return SignIoU(views, volume=volume_of(cfg))


def train(
    pipeline: str | Path | None,
    run_root: str | Path,
    model: str,
    overrides: list[str] | None = None,
    on_epoch: Callable[[str, dict[str, Any]], None] | None = None,
    on_step: Callable[[str, int, int], None] | None = None,
) -> dict[str, dict[str, Any]]:
    """Train one model or `all`; running it again resumes each from its last checkpoint. Under torchrun,
    rank 0 holds the run's lock and writes; every rank trains its part."""
    run = RunDir(run_root)
    cfg = with_overrides(check_pipeline(run, pipeline, ("train", "evaluate")), overrides or [], ("train",))
    if model != "all" and model not in MODELS:
        raise BadInput(f"unknown model {model!r}; one of {', '.join(MODELS)} or all")
    names = list(ORDER) if model == "all" else [model]
    for name in names:
        require_stage(run, _stage_of(name), f"training {name}")
        needs = ENCODER_OF.get(name)
        if needs and needs not in names and not (run.root / "models" / needs / "best.pt").is_file():
            raise BadInput(f"{name} freezes a trained {needs}: run `recon-grasp train --run {run.root} "
                           f"--model {needs}` first")  # fmt: skip
    results: dict[str, dict[str, Any]] = {}
    with storage_faults(run.root / "models"), RunLock(run.root) if is_main() else contextlib.nullcontext():
        splits = split_of_meshes(run.stage_dir("meshes"))
        for name in names:
            with timed(run.root, name) if is_main() else contextlib.nullcontext():
                if (metrics := _train_one(run, cfg, splits, name, on_epoch, on_step)) is not None:
                    results[name] = metrics
    return results


def _train_one(
    run: RunDir,
    cfg: PipelineConfig,
    splits: dict[str, str],
    name: str,
    on_epoch: Callable[[str, dict[str, Any]], None] | None,
    on_step: Callable[[str, int, int], None] | None,
) -> dict[str, Any] | None:
    """Train (or resume) one model, and calibrate a grasp net; its last metrics (None: the prior on another
    rank than the main one)."""
    if name == "prior":  # a few seconds of scikit-learn: not worth splitting
        return _train_prior(run, splits, cfg) if is_main() else None
    sets = train_and_val(run, splits, cfg, name)
    if not len(sets[0]) or not len(sets[1]):
        raise BadInput(f"{name}: the {_stage_of(name)} stage has no train or no val samples")
    models = run.root / "models"
    epoch_cb = (lambda m: on_epoch(name, m)) if on_epoch else None
    step_cb = (lambda i, n: on_step(name, i, n)) if on_step else None
    score = val_scorer(run, cfg) if name == "pointsdf" and cfg.train.select_by == "val_iou" else None
    s = train_settings(cfg, name)
    try:
        metrics = train_network(name, *sets, models / name, models, s, epoch_cb, step_cb, score)
    except LayoutMismatch as err:
        raise BadInput(str(err)) from None
    if name.startswith("grasp") and is_main():
        metrics |= _calibrated(name, models, sets[1], s)
    return metrics


def _calibrated(name: str, models: Path, val_set: GraspClouds, s: TrainSettings) -> dict[str, float]:
    """Calibrate a grasp net's best.pt on the validation split, unless it is calibrated already."""
    best = models / name / "best.pt"
    ckpt = torch.load(best, map_location="cpu", weights_only=False)
    done = ckpt.get("calibration")
    if done is None:
        device = pick_device(s.device)
        net = build_network(name, models, s.architecture).to(device)
        done = asdict(calibrate_checkpoint(name, best, net, val_set, device, ckpt))
        write_json_atomic(models / name / "calibration.json", done)
    return {f"calibration_{k}": v for k, v in done.items()}
