"""The grasp-success classifier on either encoder, or on none (sizes: docs/reference.md#grasp-net).

[embedding + cloud size] -> 128 -> 64, config (14) -> 14 -> 8, concat -> 64 -> 32 -> 1 logit. `fixed` freezes
a trained encoder; `scratch` trains it with the grasp loss; without an encoder the net sees the grasp
configuration and the cloud's extent alone: the geometry-blind baseline that shows what the cloud adds.

The net carries what training learnt about its data beside its weights, as buffers: the input statistics,
the positive-class weight of its loss, and the Platt scaling and decision threshold fitted on the
validation split after training (`calibrate`), so a loaded model's probabilities mean what they say.
"""

from __future__ import annotations

import contextlib

import torch
import torch.nn.functional as F
from torch import nn

from recontrain.models.pointconv import LayerGeometry

CONFIG_SIZE = 14


def _fc(c_in: int, c_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(c_in, c_out), nn.ReLU(inplace=True))


class GraspNet(nn.Module):
    def __init__(self, encoder: nn.Module | None, fixed: bool = False):
        super().__init__()
        self.encoder, self.fixed = encoder, fixed and encoder is not None
        if self.fixed:
            for p in self.encoder.parameters():  # type: ignore[union-attr]
                p.requires_grad_(False)
        e = 0 if encoder is None else encoder.embedding_size
        self.cloud = nn.Sequential(_fc(e + 3, 128), _fc(128, 64))
        self.config = nn.Sequential(_fc(CONFIG_SIZE, 14), _fc(14, 8))
        self.head = nn.Sequential(_fc(64 + 8, 64), _fc(64, 32), nn.Linear(32, 1))
        self.register_buffer("config_mean", torch.zeros(CONFIG_SIZE))
        self.register_buffer("config_std", torch.ones(CONFIG_SIZE))
        self.register_buffer("extent_mean", torch.zeros(3))
        self.register_buffer("extent_std", torch.ones(3))
        self.register_buffer("pos_weight", torch.ones(()))
        """Negatives per positive in the training attempts: the loss weighs the classes alike."""
        self.register_buffer("platt", torch.tensor([1.0, 0.0]))
        """(a, b): the probability of success is sigmoid(a * logit + b), fitted on the validation split."""
        self.register_buffer("threshold", torch.tensor(0.5))
        """The calibrated probability above which the validation attempts' F1 was highest."""

    def set_statistics(self, configs: torch.Tensor, extents: torch.Tensor, labels: torch.Tensor) -> None:
        """Standardise the inputs by the training configs [M, 14] and extents [M, 3]; balance the classes of
        the training labels [M]."""
        self.config_mean.copy_(configs.mean(0))
        self.config_std.copy_(configs.std(0).clamp_min(1e-6))  # constant joints (e.g. fixed preshapes)
        self.extent_mean.copy_(extents.mean(0))
        self.extent_std.copy_(extents.std(0).clamp_min(1e-6))
        positives = labels.float().sum().clamp_min(1.0)
        self.pos_weight.copy_((len(labels) - positives).clamp_min(1.0) / positives)

    def train(self, mode: bool = True) -> GraspNet:
        super().train(mode)
        if self.fixed:
            self.encoder.eval()  # type: ignore[union-attr]  # a frozen encoder keeps its batch-norm statistics
        return self

    @property
    def embedding_size(self) -> int:
        return 0 if self.encoder is None else int(self.encoder.embedding_size)  # type: ignore[arg-type]

    def embed(self, points: torch.Tensor, geometry: list[LayerGeometry] | None = None) -> torch.Tensor:
        """[C, E] embeddings of clouds [C, N, 3] (E = 0 without an encoder)."""
        if self.encoder is None:
            return points.new_zeros(len(points), 0)
        args = (points,) if geometry is None else (points, geometry)
        with torch.no_grad() if self.fixed else contextlib.nullcontext():
            return self.encoder(*args)

    def forward(
        self,
        points: torch.Tensor,
        extent: torch.Tensor,
        config: torch.Tensor,
        geometry: list[LayerGeometry] | None = None,
        cloud: torch.Tensor | None = None,
        embedding: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Clouds points [C, N, 3] and extents [C, 3] (their size), attempts config [M, 14] -> success logits
        [M]; `cloud` [M] names each attempt's cloud (None: one attempt per cloud, M = C); `geometry`: a
        PointConv encoder's `LayerGeometry` of the clouds, or None; `embedding` [C, E]: the clouds' frozen
        embeddings, computed once (`data.embedding_cache`), in place of the encoder."""
        emb = self.embed(points, geometry) if embedding is None else embedding
        return self.from_embedding(emb, extent, config, cloud)

    def from_embedding(
        self, emb: torch.Tensor, extent: torch.Tensor, config: torch.Tensor, cloud: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Logits from clouds' embeddings [C, E], computed once when many configs are scored on one cloud."""
        if cloud is not None:
            emb, extent = emb[cloud], extent[cloud]
        extent = (extent - self.extent_mean) / self.extent_std
        config = (config - self.config_mean) / self.config_std
        h = torch.cat([self.cloud(torch.cat([emb, extent], -1)), self.config(config)], -1)
        return self.head(h)[:, 0]

    def calibrated(self, logits: torch.Tensor) -> torch.Tensor:
        """The Platt-scaled logit: its sigmoid is the probability of success."""
        return self.platt[0] * logits + self.platt[1]

    def loss(self, logits: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
        """Binary cross-entropy with the classes weighed alike (`pos_weight`)."""
        return F.binary_cross_entropy_with_logits(logits, labels, pos_weight=self.pos_weight)
