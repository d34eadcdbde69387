"""Training of every model on the views and grasps datasets: Adam with the REFERENCE.md schedules, gradient
clipping, a checkpoint every epoch written atomically, the best-on-validation kept, resume from the latest
checkpoint, and one metrics.jsonl line per epoch."""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn
from torch.utils.data import DataLoader, Dataset

from recontrain.grasp_net import GraspNet
from recontrain.pointconv import PointConvEncoder
from recontrain.pointsdf import PointSDF
from recontrain.voxelcnn import VoxelCNN, VoxelEncoder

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
class TrainSettings:
    epochs: int
    batch_size: int
    lr: float
    grad_clip: float = 1.0
    workers: int = 0
    device: str = "auto"
    seed: int = 0


def pick_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def build_network(name: str, models_dir: Path) -> nn.Module:
    """A fresh network; `fixed` grasp nets get the trained encoder of their reconstruction model."""
    if name == "pointsdf":
        return PointSDF()
    if name == "voxelcnn":
        return VoxelCNN()
    encoder: nn.Module = PointConvEncoder() if "pointsdf" in name else VoxelEncoder()
    if name in ENCODER_OF:
        best = models_dir / ENCODER_OF[name] / "best.pt"
        if not best.is_file():
            raise FileNotFoundError(f"{name} needs a trained {ENCODER_OF[name]}: train it first")
        state = torch.load(best, map_location="cpu", weights_only=True)["model"]
        encoder.load_state_dict(
            {k[len("encoder.") :]: v for k, v in state.items() if k.startswith("encoder.")}
        )
    return GraspNet(encoder, fixed=name in ENCODER_OF)


def loss_of(name: str, net: nn.Module, batch: dict[str, torch.Tensor]) -> torch.Tensor:
    if name == "pointsdf":
        return F.mse_loss(net(batch["points"], batch["queries"]), batch["sdf"])
    if name == "voxelcnn":
        return F.binary_cross_entropy_with_logits(net(batch["points"]), batch["occupancy"])
    logits = net(batch["points"], batch["extent"], batch["config"])
    return F.binary_cross_entropy_with_logits(logits, batch["label"])


def _schedule(name: str, opt: torch.optim.Optimizer) -> torch.optim.lr_scheduler.LRScheduler:
    if name.startswith("grasp"):  # Lu et al.: lr / 10 at epoch 30, / 100 at 60
        return torch.optim.lr_scheduler.MultiStepLR(opt, milestones=[30, 60], gamma=0.1)
    return torch.optim.lr_scheduler.LambdaLR(opt, lambda _: 1.0)


def _save_atomic(obj: Any, path: Path) -> None:
    tmp = path.with_name(f"{path.name}.partial-{os.getpid()}")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def train_network(
    name: str,
    train_set: Dataset,
    val_set: Dataset,
    model_dir: Path,
    models_dir: Path,
    s: TrainSettings,
    on_epoch: Callable[[dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """Train (or resume) one network; returns the last epoch's metrics."""
    model_dir.mkdir(parents=True, exist_ok=True)
    device = pick_device(s.device)
    torch.manual_seed(s.seed)
    net = build_network(name, models_dir).to(device)
    opt = torch.optim.Adam([p for p in net.parameters() if p.requires_grad], lr=s.lr)
    sched = _schedule(name, opt)
    last, start, step, best = model_dir / "last.pt", 0, 0, float("inf")
    if last.is_file():  # running the same command again resumes
        ckpt = torch.load(last, map_location=device, weights_only=False)
        net.load_state_dict(ckpt["model"])
        opt.load_state_dict(ckpt["optimizer"])
        sched.load_state_dict(ckpt["scheduler"])
        start, step, best = ckpt["epoch"] + 1, ckpt["step"], ckpt["best_val"]
    (model_dir / "settings.json").write_text(json.dumps({"network": name, **asdict(s)}, indent=1))
    metrics: dict[str, Any] = {}
    for epoch in range(start, s.epochs):
        for data in (train_set, val_set):
            if hasattr(data, "epoch"):
                data.epoch = epoch  # new SDF points every epoch
        t0 = time.perf_counter()
        net.train()
        total, count = 0.0, 0
        loader = DataLoader(train_set, batch_size=s.batch_size, shuffle=True, num_workers=s.workers,
                            drop_last=len(train_set) > s.batch_size,
                            generator=torch.Generator().manual_seed(s.seed + epoch))  # fmt: skip
        for batch in loader:
            batch = {k: v.to(device) for k, v in batch.items()}
            opt.zero_grad()
            loss = loss_of(name, net, batch)
            loss.backward()
            nn.utils.clip_grad_norm_(net.parameters(), s.grad_clip)
            opt.step()
            total, count, step = (
                total + loss.item() * len(batch["points"]),
                count + len(batch["points"]),
                step + 1,
            )
        sched.step()
        val = evaluate_loss(name, net, val_set, s.batch_size, device)
        metrics = {"epoch": epoch, "step": step, "train_loss": total / max(count, 1), "val_loss": val,
                   "lr": opt.param_groups[0]["lr"], "seconds": time.perf_counter() - t0}  # fmt: skip
        with open(model_dir / "metrics.jsonl", "a") as f:
            f.write(json.dumps(metrics) + "\n")
        ckpt = {"model": net.state_dict(), "optimizer": opt.state_dict(), "scheduler": sched.state_dict(),
                "epoch": epoch, "step": step, "best_val": min(best, val)}  # fmt: skip
        if val < best:
            best = val
            _save_atomic(ckpt, model_dir / "best.pt")
        _save_atomic(ckpt, last)
        if on_epoch:
            on_epoch(metrics)
    return metrics


@torch.no_grad()
def evaluate_loss(name: str, net: nn.Module, data: Dataset, batch_size: int, device: torch.device) -> float:
    net.eval()
    total, count = 0.0, 0
    for batch in DataLoader(data, batch_size=batch_size):
        batch = {k: v.to(device) for k, v in batch.items()}
        total += loss_of(name, net, batch).item() * len(batch["points"])
        count += len(batch["points"])
    return total / max(count, 1)
