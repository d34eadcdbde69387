"""Each network's forward pass on a collated batch and its training loss."""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F
from torch import nn


def forward_of(
    name: str, net: nn.Module, batch: dict[str, torch.Tensor], per_member: bool = False
) -> torch.Tensor:
    """The network's output on a batch: SDFs, occupancy logits or grasp logits (`per_member`: an ensemble
    grasp net's logits of each member, [M, members])."""
    geometry = batch.get("geometry")  # `geometry_cache.WithGeometry`'s, where the data has it
    if name == "pointsdf":
        return net(batch["points"], batch["queries"], geometry)
    if name == "voxelcnn":
        return net(batch["points"])
    # grasp nets: clouds and the attempts on them (`GraspClouds.collate`), with the frozen embeddings and the
    # probe distances where cached
    return net(batch["points"], batch["extent"], batch["config"], geometry, batch.get("cloud"),
               batch.get("embedding"), batch.get("probe_distances"), per_member=per_member)  # fmt: skip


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
    whose labels are 10-30 times the near-surface ones, outweigh the points that decide it
    (docs/experiments.md, "sdf_clamp 0.1 in the quickstart")."""
    # an ensemble learns as its members would apart: each member's logits in the loss, not their mean
    ensemble = name.startswith("grasp") and getattr(net, "module", net).members > 1
    out = forward_of(name, net, batch, ensemble).float()  # the loss in float32 under bfloat16 autocast
    return loss_from(name, net, out, batch, sdf_clamp)


def loss_from(
    name: str, net: nn.Module, out: torch.Tensor, batch: dict[str, torch.Tensor], sdf_clamp: float = 0.0
) -> torch.Tensor:
    """`loss_of` from the network's output on the batch, for a caller that needs the output too."""
    if name == "pointsdf" and sdf_clamp > 0:
        label = batch["sdf"].clamp(-sdf_clamp, sdf_clamp)
        # no loss where both lie beyond the clamp on one side; elsewhere the prediction itself is not clamped,
        # so one beyond the clamp on the wrong side still has a gradient (clamping it too stalled training)
        beyond = (label.abs() >= sdf_clamp) & (out * label.sign() >= sdf_clamp)
        return torch.where(beyond, 0.0, (out - label).abs()).mean()
    if name == "pointsdf":
        return F.mse_loss(out, batch["sdf"])
    if name == "voxelcnn":
        return F.binary_cross_entropy_with_logits(out, batch["occupancy"])
    return getattr(net, "module", net).loss(out, batch["label"])  # the classes weighed alike
