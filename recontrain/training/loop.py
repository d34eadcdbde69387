"""Training of every model on the views and grasps datasets: Adam with the REFERENCE.md schedules, gradient
clipping, batch-norm statistics re-estimated after each epoch, a checkpoint every epoch written atomically,
the best-on-validation kept, resume from the latest checkpoint, and one metrics.jsonl line per epoch."""

from __future__ import annotations

import contextlib
import copy
import io
import itertools
import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn
from torch.utils.data import DataLoader, Dataset, DistributedSampler, Subset

from recongen.store.records import write_bytes_atomic, write_json_atomic
from recontrain.data.geometry_cache import with_geometry
from recontrain.models.grasp_net import GraspNet
from recontrain.models.pointconv import EncoderHead, PointConvEncoder
from recontrain.models.pointsdf import PointSDF
from recontrain.models.voxelcnn import VoxelCNN, VoxelEncoder
from recontrain.training import distributed

NETWORKS = (
    "pointsdf",
    "voxelcnn",
    "grasp-pointsdf-scratch",
    "grasp-pointsdf-fixed",
    "grasp-voxelcnn-scratch",
    "grasp-voxelcnn-fixed",
)
ENCODER_OF = {"grasp-pointsdf-fixed": "pointsdf", "grasp-voxelcnn-fixed": "voxelcnn"}
"""The reconstruction model whose trained encoder a `fixed` grasp net loads and freezes."""


@dataclass(frozen=True)
class Architecture:
    """Choices in the networks' layout that a checkpoint records, so that it can be rebuilt to load."""

    encoder_head: EncoderHead = "flatten"
    """How the PointConv encoder pools its last 36 centroids ('flatten': the authors'; `PointConvEncoder`)."""
    query_dropout: float = 0.2
    """Dropout in PointSDF's query branch (the authors: 0.2)."""
    local_neighbours: int = 0
    """Cloud points nearest each query that PointSDF's query branch sees (0: the authors', none)."""


AUTHORS_ARCHITECTURE = Architecture()


class LayoutMismatch(ValueError):
    """A checkpoint to resume from was trained in another layout than the one asked for."""


def _layout(name: str, arch: Architecture) -> tuple[Any, ...]:
    """The parts of `arch` that shape network `name` (a fixed net's encoder comes from its checkpoint)."""
    if name == "pointsdf":
        return arch.encoder_head, arch.query_dropout, arch.local_neighbours
    return (arch.encoder_head,) if name == "grasp-pointsdf-scratch" else ()


def architecture_of(checkpoint: dict[str, Any]) -> Architecture:
    """The layout a checkpoint was trained with (the authors' for one saved before layouts were recorded)."""
    return Architecture(**checkpoint.get("architecture", {}))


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
    sdf_clamp: float = 0.0
    """> 0: PointSDF's loss is DeepSDF's clamped L1, |clamp(f, -d, d) - clamp(s, -d, d)| with d this, where a
    prediction beyond d on the wrong side of its label is not clamped (`loss_of`); 0: the authors' MSE."""


class WeightAverage:
    """An exponential moving average of a network's weights (Polyak averaging), the decay ramped up as
    (1 + t) / (10 + t) over the first steps so the average does not hold on to the initial weights.

    Why: over a few hundred steps the last weights of PointSDF swing from step to step, and so does the
    sign of its SDF at thin parts: between checkpoints 100 steps apart the quickstart's test IoU went 0.30,
    0.24, 0.40, 0.26. Batch-norm statistics are not averaged; they are re-estimated for the average.
    """

    def __init__(self, net: nn.Module, decay: float):
        self.decay, self.steps = decay, 0
        self.net = copy.deepcopy(net)  # requires_grad as the net's: batch-norm re-estimation goes by it

    @torch.no_grad()
    def update(self, net: nn.Module) -> None:
        self.steps += 1
        d = min(self.decay, (1 + self.steps) / (10 + self.steps))
        for avg, p in zip(self.net.parameters(), net.parameters(), strict=True):
            avg.lerp_(p.detach(), 1 - d)


def native_bfloat16(device: torch.device) -> bool:
    """CUDA, or a CPU whose oneDNN has bfloat16 kernels (AVX512-BF16 or AMX): there training steps of the
    PointConv nets measured 1.4-1.7x faster under bfloat16 autocast (benchmarks/train.py); elsewhere it is
    emulated and slower."""
    if device.type == "cuda":
        return True
    try:
        return device.type == "cpu" and bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):  # a build without oneDNN
        return False


def autocast_for(device: torch.device, enabled: bool) -> torch.autocast:
    """The training steps' bfloat16 autocast (off unless enabled and native on this device)."""
    return torch.autocast(device.type, torch.bfloat16, enabled=enabled and native_bfloat16(device))


def build_network(name: str, models_dir: Path, arch: Architecture = AUTHORS_ARCHITECTURE) -> nn.Module:
    """A fresh network; `fixed` grasp nets get the trained encoder of their reconstruction model (in that
    model's layout, whatever `arch` says)."""
    if name == "pointsdf":
        return PointSDF(PointConvEncoder(head=arch.encoder_head), arch.query_dropout, arch.local_neighbours)
    if name == "voxelcnn":
        return VoxelCNN()
    checkpoint: dict[str, Any] = {}
    if name in ENCODER_OF:
        best = models_dir / ENCODER_OF[name] / "best.pt"
        if not best.is_file():
            raise FileNotFoundError(f"{name} needs a trained {ENCODER_OF[name]}: train it first")
        checkpoint = torch.load(best, map_location="cpu", weights_only=True)
        arch = architecture_of(checkpoint)
    encoder: nn.Module = PointConvEncoder(head=arch.encoder_head) if "pointsdf" in name else VoxelEncoder()
    if checkpoint:
        state = checkpoint["model"]
        encoder.load_state_dict(
            {k[len("encoder.") :]: v for k, v in state.items() if k.startswith("encoder.")}
        )
    return GraspNet(encoder, fixed=name in ENCODER_OF)


def forward_of(name: str, net: nn.Module, batch: dict[str, torch.Tensor]) -> torch.Tensor:
    """The network's output on a batch: SDFs, occupancy logits or grasp logits."""
    geometry = batch.get("geometry")  # `geometry_cache.WithGeometry`'s, where the data has it
    if name == "pointsdf":
        return net(batch["points"], batch["queries"], geometry)
    if name == "voxelcnn":
        return net(batch["points"])
    return net(batch["points"], batch["extent"], batch["config"], geometry)


def to_device(batch: dict[str, Any], device: torch.device) -> dict[str, Any]:
    """A collated batch on `device`: its tensors, and those in its lists and named tuples (the geometry)."""

    def move(x: Any) -> Any:
        if isinstance(x, torch.Tensor):
            return x.to(device, non_blocking=True)
        if isinstance(x, tuple) and hasattr(x, "_fields"):
            return type(x)(*(move(v) for v in x))
        return type(x)(move(v) for v in x) if isinstance(x, list | tuple) else x

    return {k: move(v) for k, v in batch.items()}


def loss_of(
    name: str, net: nn.Module, batch: dict[str, torch.Tensor], sdf_clamp: float = 0.0
) -> torch.Tensor:
    """The training loss of a batch; PointSDF's is the authors' MSE, or with `sdf_clamp` > 0 DeepSDF's clamped
    L1, |clamp(f) - clamp(s)|: the SDF's sign is what the meshes take, and under MSE the far uniform points,
    whose labels are 10-30 times the near-surface ones, outweigh the points that decide it. In the quickstart
    it took PointSDF's test IoU from 0.48 to 0.50."""
    out = forward_of(name, net, batch).float()  # the loss in float32 under bfloat16 autocast
    if name == "pointsdf" and sdf_clamp > 0:
        label = batch["sdf"].clamp(-sdf_clamp, sdf_clamp)
        # no loss where both lie beyond the clamp on one side; elsewhere the prediction itself is not clamped,
        # so one beyond the clamp on the wrong side still has a gradient (clamping it too stalled training)
        beyond = (label.abs() >= sdf_clamp) & (out * label.sign() >= sdf_clamp)
        return torch.where(beyond, 0.0, (out - label).abs()).mean()
    if name == "pointsdf":
        return F.mse_loss(out, batch["sdf"])
    return F.binary_cross_entropy_with_logits(out, batch["occupancy" if name == "voxelcnn" else "label"])


@torch.no_grad()
def recalibrate_batch_norm(
    name: str,
    net: nn.Module,
    loader: DataLoader,
    device: torch.device,
    batches: int,
    amp: torch.autocast | None = None,
) -> int:
    """Re-estimate the running statistics of the trainable batch-norm layers as plain averages over `batches`
    training batches, with the weights as they now are and dropout off. Over a few hundred steps the running
    averages trail fast-moving weights: in one quickstart-sized run the stale statistics alone left PointSDF's
    test meshes empty. A frozen encoder keeps its statistics. Returns the batches used."""
    norms = [m for m in net.modules() if isinstance(m, nn.modules.batchnorm._BatchNorm)]
    norms = [m for m in norms if any(p.requires_grad for p in m.parameters())]
    if not norms or batches <= 0:
        return 0
    net.eval()  # dropout off; only the layers being re-estimated use batch statistics
    momenta = [m.momentum for m in norms]
    for m in norms:
        m.reset_running_stats()
        m.momentum = None  # None: a cumulative average over the batches
        m.train()
    used = 0
    for batch in itertools.islice(loader, batches):
        with amp or contextlib.nullcontext():
            forward_of(name, net, to_device(batch, device))
        used += 1
    for m, momentum in zip(norms, momenta, strict=True):
        m.momentum = momentum
    net.eval()
    return used


def _schedule(
    name: str, opt: torch.optim.Optimizer, s: TrainSettings
) -> torch.optim.lr_scheduler.LRScheduler:
    """The learning rate by epoch: the papers' (constant for the reconstruction nets, Lu et al.'s steps for
    the grasp nets), or with `cosine` a half cosine from lr down to 0 over the run's epochs."""
    if s.cosine:
        return torch.optim.lr_scheduler.LambdaLR(opt, lambda e: 0.5 * (1 + math.cos(math.pi * e / s.epochs)))
    if name.startswith("grasp"):  # Lu et al.: lr / 10 at epoch 30, / 100 at 60
        return torch.optim.lr_scheduler.MultiStepLR(opt, milestones=[30, 60], gamma=0.1)
    return torch.optim.lr_scheduler.LambdaLR(opt, lambda _: 1.0)


def _save_atomic(obj: Any, path: Path) -> None:
    """A checkpoint, serialised in memory and written by Python: on a full disk torch's own writer raises a
    RuntimeError without the errno; this way it is an OSError naming the file, and the old file stays."""
    buffer = io.BytesIO()
    torch.save(obj, buffer)
    write_bytes_atomic(path, buffer.getbuffer(), durable=True)


def _metrics_lines(path: Path, before: int | None = None) -> list[str]:
    """metrics.jsonl's lines, those of epochs below `before` if given."""
    if not path.is_file():
        return []
    lines = [x for x in path.read_text().splitlines() if x]
    return lines if before is None else [x for x in lines if json.loads(x)["epoch"] < before]


def _write_metrics(path: Path, lines: list[str]) -> None:
    """The whole file rewritten atomically: a fault mid-write cannot leave a torn line (a few KiB)."""
    write_bytes_atomic(path, "".join(x + "\n" for x in lines).encode())


def _normalise_from(net: nn.Module, data: Dataset) -> None:
    if isinstance(net, GraspNet) and hasattr(data, "column"):
        configs, extents = data.column("config"), data.column("extent")
        net.set_normalisation(torch.from_numpy(configs), torch.from_numpy(extents))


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
    parallel = distributed.init(device)
    main = distributed.is_main()
    if main:
        model_dir.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(s.seed)
    net = build_network(name, models_dir, s.architecture).to(device)
    opt = torch.optim.Adam([p for p in net.parameters() if p.requires_grad], lr=s.lr)
    sched = _schedule(name, opt, s)
    last, start, step, best, best_score = model_dir / "last.pt", 0, 0, float("inf"), float("-inf")
    average = WeightAverage(net, s.ema) if s.ema > 0 else None
    if last.is_file():  # running the same command again resumes
        ckpt = torch.load(last, map_location=device, weights_only=False)
        if _layout(name, was := architecture_of(ckpt)) != _layout(name, s.architecture):
            raise LayoutMismatch(
                f"{model_dir} was trained as {was}, not {s.architecture}: remove it to retrain"
            )
        net.load_state_dict(ckpt.get("train_model", ckpt["model"]))
        if average:
            average.net.load_state_dict(ckpt["model"])
            average.steps = ckpt.get("average_steps", 0)
        opt.load_state_dict(ckpt["optimizer"])
        sched.load_state_dict(ckpt["scheduler"])
        start, step, best = ckpt["epoch"] + 1, ckpt["step"], ckpt["best_val"]
        best_score = ckpt.get("best_score", float("-inf"))
        lines = _metrics_lines(model_dir / "metrics.jsonl", start)
        if start >= s.epochs and lines:  # trained already: nothing to cache, load or validate
            return json.loads(lines[-1])
    else:
        _normalise_from(net, train_set)
        if average:
            average.net.load_state_dict(net.state_dict())
    train_set, val_set = (with_geometry(d, net, device) for d in (train_set, val_set))
    if main:
        write_json_atomic(model_dir / "settings.json", {"network": name, **asdict(s)})
        # lines of epochs a resume trains again were written after the checkpoint it resumes from
        _write_metrics(model_dir / "metrics.jsonl", _metrics_lines(model_dir / "metrics.jsonl", start))
    model: nn.Module = net
    if parallel:
        if device.type == "cuda":
            net = nn.SyncBatchNorm.convert_sync_batchnorm(net)
            model = nn.parallel.DistributedDataParallel(net, device_ids=[device.index])
        else:
            model = nn.parallel.DistributedDataParallel(net)
    amp = autocast_for(device, s.amp)
    metrics: dict[str, Any] = {}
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
            n = len(batch["points"])
            total, count, step = total + loss.item() * n, count + n, step + 1
            if on_step and main:
                on_step(i + 1, len(loader))
        sched.step()
        kept = average.net if average else net  # the weights this epoch validates and checkpoints
        # only the kept weights are evaluated: training itself normalises by batch statistics
        recalibrate_batch_norm(name, kept, _train_loader(train_set, s, epoch), device, s.bn_batches, amp)
        total, count = distributed.sum_across([total, count], device)
        val = evaluate_loss(name, kept, val_set, s.batch_size, device, amp, s.sdf_clamp)
        metrics = {"epoch": epoch, "step": step, "train_loss": total / max(count, 1), "val_loss": val,
                   "lr": opt.param_groups[0]["lr"], "seconds": time.perf_counter() - t0}  # fmt: skip
        better = val < best
        if score is not None and main:
            metrics["val_score"] = value = score(kept, device)
            better, best_score = value > best_score, max(best_score, value)
        ckpt = {"model": kept.state_dict(), "architecture": asdict(s.architecture),
                "optimizer": opt.state_dict(), "scheduler": sched.state_dict(),
                "epoch": epoch, "step": step, "best_val": min(best, val),
                "best_score": best_score}  # fmt: skip
        if average:
            ckpt |= {"train_model": net.state_dict(), "average_steps": average.steps}
        if main:  # the epoch's line first: a kill before last.pt is saved retrains the epoch and rewrites it
            lines = _metrics_lines(model_dir / "metrics.jsonl")
            _write_metrics(model_dir / "metrics.jsonl", [*lines, json.dumps(metrics)])
            if better:
                _save_atomic(ckpt, model_dir / "best.pt")
            _save_atomic(ckpt, last)
        best = min(best, val)
        distributed.barrier()  # the other ranks go on only once the checkpoint is on disk
        if on_epoch and main:
            on_epoch(metrics)
    return metrics


def _train_loader(data: Dataset, s: TrainSettings, epoch: int) -> DataLoader:
    """Shuffled batches, a new order every epoch; under DDP each rank gets an equal part of the epoch."""
    n = len(data)  # type: ignore[arg-type]
    drop_last = n > s.batch_size * distributed.world_size()  # batch norm cannot take a batch of one
    if distributed.world_size() > 1:
        sampler = DistributedSampler(data, shuffle=True, seed=s.seed, drop_last=drop_last)
        sampler.set_epoch(epoch)
        return DataLoader(data, s.batch_size, sampler=sampler, num_workers=s.workers, drop_last=drop_last)
    return DataLoader(data, s.batch_size, shuffle=True, num_workers=s.workers, drop_last=drop_last,
                      generator=torch.Generator().manual_seed(s.seed + epoch))  # fmt: skip


@torch.no_grad()
def evaluate_loss(
    name: str,
    net: nn.Module,
    data: Dataset,
    batch_size: int,
    device: torch.device,
    amp: torch.autocast | None = None,
    sdf_clamp: float = 0.0,
) -> float:
    """Mean loss over `data` (`loss_of`); under DDP each rank takes every world-th item and the sums are
    combined."""
    net.eval()
    part = Subset(data, range(distributed.rank(), len(data), distributed.world_size()))  # type: ignore[arg-type]
    total, count = 0.0, 0
    for batch in DataLoader(part, batch_size=batch_size):
        batch = to_device(batch, device)
        with amp or contextlib.nullcontext():
            total += loss_of(name, net, batch, sdf_clamp).float().item() * len(batch["points"])
        count += len(batch["points"])
    total, count = distributed.sum_across([total, count], device)
    return total / max(count, 1)
