"""The grasp-success classifier on either encoder (Lu et al. sizes).

[embedding + cloud size] -> 128 -> 64, config (14) -> 14 -> 8, concat -> 64 -> 32 -> 1 logit. `fixed` freezes
a trained encoder; `scratch` trains it with the grasp loss.
"""

from __future__ import annotations

import contextlib

import torch
from torch import nn

from recontrain.models.pointconv import LayerGeometry

CONFIG_SIZE = 14


def _fc(c_in: int, c_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(c_in, c_out), nn.ReLU(inplace=True))


class GraspNet(nn.Module):
    def __init__(self, encoder: nn.Module, fixed: bool = False):
        super().__init__()
        self.encoder, self.fixed = encoder, fixed
        if fixed:
            for p in self.encoder.parameters():
                p.requires_grad_(False)
        e = encoder.embedding_size  # type: ignore[attr-defined]
        self.cloud = nn.Sequential(_fc(e + 3, 128), _fc(128, 64))
        self.config = nn.Sequential(_fc(CONFIG_SIZE, 14), _fc(14, 8))
        self.head = nn.Sequential(_fc(64 + 8, 64), _fc(64, 32), nn.Linear(32, 1))
        # the training set's statistics, saved in the state dict so that a loaded model normalises alike
        self.register_buffer("config_mean", torch.zeros(CONFIG_SIZE))
        self.register_buffer("config_std", torch.ones(CONFIG_SIZE))
        self.register_buffer("extent_mean", torch.zeros(3))
        self.register_buffer("extent_std", torch.ones(3))

    def set_normalisation(self, configs: torch.Tensor, extents: torch.Tensor) -> None:
        """Standardise the inputs with the mean and std of the training configs [M, 14] and extents [M, 3]."""
        self.config_mean.copy_(configs.mean(0))
        self.config_std.copy_(configs.std(0).clamp_min(1e-6))  # constant joints (e.g. fixed preshapes)
        self.extent_mean.copy_(extents.mean(0))
        self.extent_std.copy_(extents.std(0).clamp_min(1e-6))

    def train(self, mode: bool = True) -> GraspNet:
        super().train(mode)
        if self.fixed:
            self.encoder.eval()  # a frozen encoder keeps its batch-norm statistics too
        return self

    def forward(
        self,
        points: torch.Tensor,
        extent: torch.Tensor,
        config: torch.Tensor,
        geometry: list[LayerGeometry] | None = None,
    ) -> torch.Tensor:
        """points [B, N, 3], extent [B, 3] (the cloud's size), config [B, 14] -> success logits [B];
        `geometry`: a PointConv encoder's precomputed `LayerGeometry` of the clouds, or None."""
        args = (points,) if geometry is None else (points, geometry)
        with torch.no_grad() if self.fixed else contextlib.nullcontext():
            emb = self.encoder(*args)
        return self.from_embedding(emb, extent, config)

    def from_embedding(self, emb: torch.Tensor, extent: torch.Tensor, config: torch.Tensor) -> torch.Tensor:
        """Logits from a cloud's embedding [B, E], computed once when many configs are scored on one cloud."""
        extent = (extent - self.extent_mean) / self.extent_std
        config = (config - self.config_mean) / self.config_std
        h = torch.cat([self.cloud(torch.cat([emb, extent], -1)), self.config(config)], -1)
        return self.head(h)[:, 0]
