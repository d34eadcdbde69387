"""The training loop of every network on the views and grasps datasets: Adam with the papers' schedules
(docs/reference.md#authors-code, #grasp-net), gradient clipping, batch-norm statistics re-estimated before
each validation (every epoch, or from `validate_from`), a checkpoint every epoch written atomically, the
best-on-validation kept, resume from the latest checkpoint, and one metrics.jsonl line per epoch."""

from __future__ import annotations

import contextlib
import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.utils.data import DataLoader, Dataset, DistributedSampler, Subset

from recongen.store.records import remove_stale_partials, write_json_atomic
from recontrain.data.cloud_copies import WithCloudCopies
from recontrain.data.embedding_cache import with_cache
from recontrain.evaluation.classifiers import roc_auc
from recontrain.models.factory import (
    AUTHORS_ARCHITECTURE,
    ENCODER_OF,
    Architecture,
    LayoutMismatch,
    architecture_of,
    build_network,
    layout_of,
    same_state,
)
from recontrain.models.grasp_net import GraspNet
from recontrain.training import distributed
from recontrain.training.allocator import retain_freed_memory
from recontrain.training.averaging import WeightAverage
from recontrain.training.batch_norm import recalibrate_batch_norm
from recontrain.training.checkpoints import metrics_lines, save_checkpoint, write_metrics
from recontrain.training.losses import forward_of, loss_from, loss_of, to_device
from recontrain.training.precision import autocast_for
from recontrain.training.schedules import schedule_for


@dataclass(frozen=True)
class TrainSettings:
    epochs: int
    batch_size: int
    lr: float
    grad_clip: float = 1.0
    workers: int = 0
    device: str = "auto"
    seed: int = 0
    amp: bool = True
    """bfloat16 autocast where the device computes bfloat16 natively (`native_bfloat16`), else ignored."""
    bn_batches: int = 16
    """Training batches over which batch-norm statistics are re-estimated after each epoch; 0: off."""
    architecture: Architecture = AUTHORS_ARCHITECTURE
    """The layout of the network to build, recorded in its checkpoints."""
    cosine: bool = False
    """Anneal the learning rate along a half cosine to 0 over `epochs` instead of the papers' schedule."""
    ema: float = 0.0
    """> 0: the decay per step of an exponential moving average of the weights, which each epoch validates
    and checkpoints as the model (`WeightAverage`); 0: the last weights."""
    geometry: str = "auto"
    """Where the PointConv geometry of the clouds is cached: 'auto', 'memory', 'disk' or 'off'
    (`geometry_cache.with_geometry`)."""
    validate_from: int = 0
    """Epochs trained before the first validation (the batch-norm re-estimate, the loss and the score); the
    last epoch is always validated, and the weights are those of a run validating every epoch."""
    sdf_clamp: float = 0.0
    """> 0: PointSDF's loss is DeepSDF's clamped L1, |clamp(f, -d, d) - clamp(s, -d, d)| with d this, where a
    prediction beyond d on the wrong side of its label is not clamped (`loss_of`); 0: the authors' MSE."""
    cloud_copies: int = 1
    """> 1: a grasp net with an encoder trains on this many copies of each training cloud, the cloud itself
    and copies thinned to a share in [cloud_keep, 1] of its points and jittered by `cloud_jitter` metres, one
    drawn per cloud each epoch (`cloud_copies.WithCloudCopies`); 1: the clouds as seen."""
    cloud_keep: float = 0.5
    cloud_jitter: float = 0.002


def _normalise_from(net: nn.Module, data: Dataset) -> None:
    """A grasp net's input statistics and class weight, from its training attempts."""
    if isinstance(net, GraspNet) and hasattr(data, "column"):
        columns = (torch.from_numpy(data.column(c)) for c in ("config", "extent", "label"))
        net.set_statistics(*columns)


StepCallback = Callable[[int, int], None]
"""(steps done in this epoch, steps in the epoch), on rank 0."""
Scorer = Callable[[nn.Module, torch.device], float]
"""A validation score of the network as it is, higher better (`selection.SignIoU`), on rank 0."""


def train_network(
    name: str,
    train_set: Dataset,
    val_set: Dataset,
    model_dir: Path,
    models_dir: Path,
    s: TrainSettings,
    on_epoch: Callable[[dict[str, Any]], None] | None = None,
    on_step: StepCallback | None = None,
    score: Scorer | None = None,
) -> dict[str, Any]:
    """Train (or resume) one network; returns the last epoch's metrics. best.pt is the epoch of the lowest
    validation loss or, given `score`, of the highest score (`val_score` in the metrics). Under torchrun each
    rank trains on its part of every epoch (DDP) and rank 0 alone writes."""
    device = distributed.pick_device(s.device)
    if device.type == "cpu":
        retain_freed_memory()
    parallel = distributed.init(device)
    main = distributed.is_main()
    if main:
        model_dir.mkdir(parents=True, exist_ok=True)
        remove_stale_partials(model_dir)  # a checkpoint half written when a run was killed
    torch.manual_seed(s.seed)
    net = build_network(name, models_dir, s.architecture).to(device)
    opt = torch.optim.Adam([p for p in net.parameters() if p.requires_grad], lr=s.lr)
    sched = schedule_for(name, opt, s.epochs, s.cosine)
    last, start, step, best, best_score = model_dir / "last.pt", 0, 0, float("inf"), float("-inf")
    ckpt: dict[str, Any] = {}
    average = WeightAverage(net, s.ema) if s.ema > 0 else None
    if last.is_file():  # running the same command again resumes
        ckpt = torch.load(last, map_location=device, weights_only=False)
        if layout_of(name, was := architecture_of(ckpt)) != layout_of(name, s.architecture):
            raise LayoutMismatch(
                f"{model_dir} was trained as {was}, not {s.architecture}: remove it to retrain"
            )
        built = _encoder_state(net) if name in ENCODER_OF else None  # the reconstruction model's, now
        net.load_state_dict(ckpt.get("train_model", ckpt["model"]))
        if built is not None and not same_state(built, _encoder_state(net)):
            raise LayoutMismatch(
                f"{model_dir} froze another {ENCODER_OF[name]} than {models_dir / ENCODER_OF[name]}/best.pt "
                "(trained further since?): remove it to retrain"
            )
        if average:
            average.net.load_state_dict(ckpt["model"])
            average.steps = ckpt.get("average_steps", 0)
        opt.load_state_dict(ckpt["optimizer"])
        sched.load_state_dict(ckpt["scheduler"])
        start, step, best = ckpt["epoch"] + 1, ckpt["step"], ckpt["best_val"]
        best_score = ckpt.get("best_score", float("-inf"))
        lines = metrics_lines(model_dir / "metrics.jsonl", start)
        if start >= s.epochs and lines:  # trained already: nothing to cache, load or validate
            return json.loads(lines[-1])
    else:
        _normalise_from(net, train_set)
        if average:
            average.net.load_state_dict(net.state_dict())
    if s.cloud_copies > 1 and isinstance(net, GraspNet) and net.encoder is not None:
        train_set = WithCloudCopies(train_set, s.cloud_copies, s.cloud_keep, s.cloud_jitter, s.seed)
    train_set, val_set = (with_cache(d, net, device, s.geometry) for d in (train_set, val_set))
    if main:
        write_json_atomic(model_dir / "settings.json", {"network": name, **asdict(s)})
        # lines of epochs a resume trains again were written after the checkpoint it resumes from
        write_metrics(model_dir / "metrics.jsonl", metrics_lines(model_dir / "metrics.jsonl", start))
    model: nn.Module = net
    if parallel:
        if device.type == "cuda":
            net = nn.SyncBatchNorm.convert_sync_batchnorm(net)
            model = nn.parallel.DistributedDataParallel(net, device_ids=[device.index])
        else:
            model = nn.parallel.DistributedDataParallel(net)
    amp = autocast_for(device, s.amp)
    metrics: dict[str, Any] = {}
    restore_rng(ckpt)  # last, after the caches: the next epoch draws as it would have without the stop
    for epoch in range(start, s.epochs):
        if hasattr(train_set, "epoch"):
            train_set.epoch = epoch  # new SDF points every epoch; val keeps its draw, so epochs compare
        t0 = time.perf_counter()
        model.train()
        total, count = 0.0, 0
        loader = _train_loader(train_set, s, epoch)
        for i, batch in enumerate(loader):
            batch = to_device(batch, device)
            opt.zero_grad(set_to_none=True)
            with amp:
                loss = loss_of(name, model, batch, s.sdf_clamp)
            loss.backward()
            nn.utils.clip_grad_norm_(net.parameters(), s.grad_clip)
            opt.step()
            if average:
                average.update(net)
            n = _samples(batch)
            total, count, step = total + loss.item() * n, count + n, step + 1
            if on_step and main:
                on_step(i + 1, len(loader))
        sched.step()
        kept = average.net if average else net  # the weights this epoch validates and checkpoints
        total, count = distributed.sum_across([total, count], device)
        metrics = {"epoch": epoch, "step": step, "train_loss": total / max(count, 1),
                   "lr": opt.param_groups[0]["lr"]}  # fmt: skip
        val, better = float("inf"), False
        if epoch >= min(s.validate_from, s.epochs - 1):
            # only the kept weights are evaluated: training itself normalises by batch statistics
            recalibrate_batch_norm(name, kept, _train_loader(train_set, s, epoch), device, s.bn_batches, amp)
            distributed.average_batch_norm(kept)  # under DDP each rank saw its own batches
            val, val_auc = validate(name, kept, val_set, s.batch_size, device, amp, s.sdf_clamp)
            metrics["val_loss"], better = val, val < best
            if val_auc is not None:  # a grasp net: the epoch of the best validation ROC-AUC (early stopping)
                metrics["val_auc"] = val_auc
                better, best_score = val_auc > best_score, max(best_score, val_auc)
            elif score is not None and main:
                metrics["val_score"] = value = score(kept, device)
                better, best_score = value > best_score, max(best_score, value)
        else:
            _draw_as_validation()
        metrics["seconds"] = time.perf_counter() - t0  # the whole epoch, its validation and score included
        ckpt = {"model": kept.state_dict(), "architecture": asdict(s.architecture),
                "optimizer": opt.state_dict(), "scheduler": sched.state_dict(),
                "epoch": epoch, "step": step, "best_val": min(best, val),
                "best_score": best_score}  # fmt: skip
        if average:
            ckpt |= {"train_model": net.state_dict(), "average_steps": average.steps}
        ckpt |= rng_state(device)
        if main:  # the epoch's line first: a kill before last.pt is saved retrains the epoch and rewrites it
            lines = metrics_lines(model_dir / "metrics.jsonl")
            write_metrics(model_dir / "metrics.jsonl", [*lines, json.dumps(metrics)])
            if better:
                save_checkpoint(ckpt, model_dir / "best.pt")
            save_checkpoint(ckpt, last)
        best = min(best, val)
        distributed.barrier()  # the other ranks go on only once the checkpoint is on disk
        if on_epoch and main:
            on_epoch(metrics)
    return metrics


def _draw_as_validation() -> None:
    """The one draw from the global generator that `validate` makes (its DataLoader's base seed for workers).
    A skipped validation makes it too, so the dropout masks after it, and so the weights, do not depend on
    `TrainSettings.validate_from`."""
    torch.empty((), dtype=torch.int64).random_()


def _encoder_state(net: nn.Module) -> dict[str, torch.Tensor]:
    """A copy of a fixed grasp net's frozen encoder, batch-norm statistics included."""
    return {k: v.clone() for k, v in net.encoder.state_dict().items()}  # type: ignore[union-attr]


def rng_state(device: torch.device) -> dict[str, Any]:
    """The global generators' states as the next epoch starts: dropout draws from them, so a resumed run
    goes on with the masks the uninterrupted one would have drawn."""
    state: dict[str, Any] = {"rng": torch.get_rng_state()}
    if device.type == "cuda":
        state["cuda_rng"] = torch.cuda.get_rng_state(device)
    return state


def restore_rng(ckpt: dict[str, Any]) -> None:
    """Put back `rng_state`'s generators (a checkpoint from before them resumes from the seed)."""
    if "rng" in ckpt:
        torch.set_rng_state(ckpt["rng"].cpu())
    if "cuda_rng" in ckpt and torch.cuda.is_available():
        torch.cuda.set_rng_state(ckpt["cuda_rng"].cpu(), torch.cuda.current_device())


def _samples(batch: dict[str, Any]) -> int:
    """What a batch's mean loss is over: its attempts for a grasp net (clouds carry several), else items."""
    return len(batch["label"]) if "label" in batch else len(batch["points"])


def collate_of(data: Dataset) -> Any:
    """The dataset's own collate (`GraspClouds.collate` batches clouds with their attempts), else torch's."""
    return getattr(data, "collate", None)


def _train_loader(data: Dataset, s: TrainSettings, epoch: int) -> DataLoader:
    """Shuffled batches, a new order every epoch; under DDP each rank gets an equal part of the epoch. Of a
    dataset with copies of its clouds, an epoch takes the one copy of each that `epoch_items` draws."""
    kw: dict[str, Any] = {"num_workers": s.workers, "collate_fn": collate_of(data)}
    if hasattr(data, "epoch_items"):
        data = Subset(data, data.epoch_items(epoch))
    n = len(data)  # type: ignore[arg-type]
    # batch norm cannot take a batch of one
    kw["drop_last"] = drop_last = n > s.batch_size * distributed.world_size()
    if distributed.world_size() > 1:
        sampler = DistributedSampler(data, shuffle=True, seed=s.seed, drop_last=drop_last)
        sampler.set_epoch(epoch)
        # its own generator, as below: the workers' base seed drawn from the global one would move the
        # dropout masks with how often a run re-estimates its batch-norm statistics (`validate_from`)
        generator = torch.Generator().manual_seed(s.seed + epoch)
        return DataLoader(data, s.batch_size, sampler=sampler, generator=generator, **kw)
    return DataLoader(
        data, s.batch_size, shuffle=True, generator=torch.Generator().manual_seed(s.seed + epoch), **kw
    )


@torch.no_grad()
def validate(
    name: str,
    net: nn.Module,
    data: Dataset,
    batch_size: int,
    device: torch.device,
    amp: torch.autocast | None = None,
    sdf_clamp: float = 0.0,
) -> tuple[float, float | None]:
    """Mean loss over `data` (`loss_of`), and for a grasp net the ROC-AUC of its logits; under DDP each rank
    takes every world-th item and the sums (and the logits) are combined."""
    net.eval()
    part = Subset(data, range(distributed.rank(), len(data), distributed.world_size()))  # type: ignore[arg-type]
    total, count, logits, labels = 0.0, 0, [], []
    for batch in DataLoader(part, batch_size=batch_size, collate_fn=collate_of(data)):
        batch = to_device(batch, device)
        with amp or contextlib.nullcontext():
            out = forward_of(name, net, batch).float()  # one pass for both the loss and the ROC-AUC
            total += loss_from(name, net, out, batch, sdf_clamp).item() * _samples(batch)
            if name.startswith("grasp"):
                logits += out.cpu().tolist()
                labels += batch["label"].cpu().tolist()
        count += _samples(batch)
    total, count = distributed.sum_across([total, count], device)
    if not name.startswith("grasp"):
        return total / max(count, 1), None
    auc = roc_auc(np.array(distributed.gather_across(labels)), np.array(distributed.gather_across(logits)))
    return total / max(count, 1), auc if np.isfinite(auc) else 0.5
