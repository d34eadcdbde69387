"""PointConv (Wu et al., CVPR 2019) in plain PyTorch, with the density estimated over each neighbourhood.

Layers: farthest-point sampled centroids, K nearest neighbours, relative xyz concatenated to the features,
a shared MLP, inverse density from a Gaussian kernel over each point's own K neighbours (the public PyTorch
port sums over all N points: O(N^2) and slow), a density net, a weight net, and the efficient matmul form.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any, Literal, NamedTuple, get_args

import torch
from torch import nn

from recontrain.models.tall_linear import tall_linear


def farthest_point_sample(xyz: torch.Tensor, npoint: int) -> torch.Tensor:
    """[B, npoint] indices. Starts from the point farthest from the cloud's mean, so the result (and its
    order) depends on the set of points only, not on how they are ordered."""
    b, n, _ = xyz.shape
    dist = torch.full((b, n), float("inf"), device=xyz.device, dtype=xyz.dtype)
    idx = torch.empty(b, npoint, dtype=torch.long, device=xyz.device)
    far = ((xyz - xyz.mean(1, keepdim=True)) ** 2).sum(-1).argmax(-1)
    rows = torch.arange(b, device=xyz.device)
    for i in range(npoint):  # npoint steps, each vectorised over batch and points
        idx[:, i] = far
        d = ((xyz - xyz[rows, far][:, None]) ** 2).sum(-1)
        dist = torch.minimum(dist, d)
        far = dist.argmax(-1)
    return idx


def knn(query: torch.Tensor, xyz: torch.Tensor, k: int, last: torch.Tensor | None = None) -> torch.Tensor:
    """[B, S, k] indices of the k points of xyz [B, N, D] nearest each query [B, S, D]; points where `last`
    [B, N] is True rank after every other (a distance over 1e3: the clouds lie in boxes of side about 1)."""
    d = torch.cdist(query, xyz)
    if last is not None:
        d = d + last[:, None].to(d.dtype) * 1e3
    return d.topk(k, dim=-1, largest=False).indices


def gather(points: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """points [B, N, C] at idx [B, ...] -> [B, ..., C]."""
    b = points.shape[0]
    flat = idx.reshape(b, -1)
    out = torch.gather(points, 1, flat[..., None].expand(-1, -1, points.shape[-1]))
    return out.reshape(*idx.shape, points.shape[-1])


def group_density(rel: torch.Tensor, bandwidth: float) -> torch.Tensor:
    """[B, S, K] Gaussian kernel density of each member of a centroid's K-neighbourhood [B, S, K, 3], over
    that neighbourhood (bandwidth as a variance, as the public TF code has it): S K^2 kernels, not N^2."""
    d2 = torch.cdist(rel, rel) ** 2
    return (torch.exp(-d2 / (2 * bandwidth)) / math.sqrt(2 * math.pi * bandwidth)).mean(-1)


def full_density(xyz: torch.Tensor, bandwidth: float) -> torch.Tensor:
    """The same kernel summed over all N points (the public PyTorch port's O(N^2) way), for the benchmark."""
    d2 = torch.cdist(xyz, xyz) ** 2
    return (torch.exp(-d2 / (2 * bandwidth)) / math.sqrt(2 * math.pi * bandwidth)).mean(-1)


class PointwiseMLP(nn.Sequential):
    """Layers shared by every point of [..., C] (a 1x1 convolution's maths), run on the [N, C] rows: Linear,
    batch norm over all the points, ReLU. The channels stay last, so no permute between layers, and nn.Linear
    on [N, C] outruns a 1x1 Conv2d over [B, C, S, K] in float32 (docs/experiments.md, "Float32 training
    steps: the channels last, the embedding once per cloud")."""

    def __init__(self, channels: list[int], last: nn.Module | None = None):
        layers: list[nn.Module] = []
        for i, (c_in, c_out) in enumerate(itertools.pairwise(channels)):
            layers.append(nn.Linear(c_in, c_out))
            if last is None or i < len(channels) - 2:
                layers += [nn.BatchNorm1d(c_out), nn.ReLU(inplace=True)]
        super().__init__(*layers, *([last] if last is not None else []))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """[..., C_in] -> [..., C_out]."""
        h = x.reshape(-1, x.shape[-1])
        for layer in self:
            h = tall_linear(layer, h) if isinstance(layer, nn.Linear) else layer(h)
        return h.reshape(*x.shape[:-1], -1)

    def _load_from_state_dict(self, state_dict: dict, prefix: str, *args: Any, **kwargs: Any) -> None:
        # checkpoints written before these layers hold 1x1 Conv2d weights [C_out, C_in, 1, 1]: the same maths
        for key in [k for k in state_dict if k.startswith(prefix) and k.endswith(".weight")]:
            if state_dict[key].dim() == 4:
                state_dict[key] = state_dict[key].flatten(1)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)


@dataclass(frozen=True)
class LayerSpec:
    npoint: int
    bandwidth: float
    mlp: tuple[int, ...]
    k: int = 32


# The authors' encoder (docs/reference.md#authors-code): npoint, bandwidth, mlp; all K = 32.
POINTSDF_LAYERS = (
    LayerSpec(512, 0.05, (32, 32, 64)),
    LayerSpec(256, 0.1, (64, 64, 64)),
    LayerSpec(64, 0.2, (128, 128, 256)),
    LayerSpec(36, 0.4, (256, 256, 512)),
)


class LayerGeometry(NamedTuple):
    """What a layer derives from its input points alone, whatever its weights: computed once per cloud, it
    can be reused every epoch (`recontrain/data/geometry_cache.py`)."""

    centroids: torch.Tensor  # [B, S] farthest-point indices into the layer's input points
    neighbours: torch.Tensor  # [B, S, K] each centroid's K nearest input points
    density: torch.Tensor  # [B, S, K] the kernel density of each neighbour


class PointConvLayer(nn.Module):
    WEIGHT_CHANNELS = 16

    def __init__(self, spec: LayerSpec, in_channels: int, full_density: bool = False):
        super().__init__()
        self.spec, self.full_density = spec, full_density
        self.mlp = PointwiseMLP([in_channels + 3, *spec.mlp[:-1]])
        self.density_net = PointwiseMLP([1, 16, 1], last=nn.Sigmoid())
        self.weight_net = PointwiseMLP([3, 32, self.WEIGHT_CHANNELS])
        c = spec.mlp[-2] if len(spec.mlp) > 1 else in_channels + 3
        self.linear = nn.Linear(c * self.WEIGHT_CHANNELS, spec.mlp[-1])
        self.norm = nn.BatchNorm1d(spec.mlp[-1])

    @torch.no_grad()
    def geometry(self, xyz: torch.Tensor) -> LayerGeometry:
        s = self.spec
        centre_idx = farthest_point_sample(xyz, s.npoint)
        centroids = gather(xyz, centre_idx)
        idx = knn(centroids, xyz, s.k)
        if self.full_density:
            density = gather(full_density(xyz, s.bandwidth)[..., None], idx)[..., 0]
        else:
            density = group_density(gather(xyz, idx) - centroids[:, :, None], s.bandwidth)
        return LayerGeometry(centre_idx, idx, density)

    def forward(
        self, xyz: torch.Tensor, features: torch.Tensor, geometry: LayerGeometry | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """xyz [B, N, 3], features [B, N, C] -> centroids [B, S, 3], features [B, S, C_out]."""
        g = self.geometry(xyz) if geometry is None else geometry
        centroids = gather(xyz, g.centroids.long())
        idx = g.neighbours.long()
        rel = gather(xyz, idx) - centroids[:, :, None]  # [B, S, K, 3]
        grouped = self.mlp(torch.cat([rel, gather(features, idx)], dim=-1))  # [B, S, K, C]
        inverse = 1.0 / g.density  # [B, S, K]
        inverse = inverse / inverse.amax(-1, keepdim=True)  # normalised by the neighbourhood's max
        scale = self.density_net(inverse[..., None])  # [B, S, K, 1]
        weights = self.weight_net(rel)  # [B, S, K, W]
        # sum_k f[c, k] * scale[k] * w[m, k]: one matmul per centroid instead of a [C, W, K] tensor
        out = torch.matmul((grouped * scale).transpose(2, 3), weights)  # [B, S, C, W]
        out = self.linear(out.flatten(2))  # [B, S, C_out]
        out = torch.relu(self.norm(out.flatten(0, 1)).reshape(out.shape))
        return centroids, out


EncoderHead = Literal["flatten", "max"]


class PointConvEncoder(nn.Module):
    """Four PointConv layers, then the last layer's 36 x 512 features to a 256-d embedding (Dense, BN, ReLU).

    head "flatten" is the authors': the 36 feature vectors concatenated in farthest-point order. That order
    follows no geometry, so the Dense layer (4.7M weights) must learn from data which centroid is which, and
    a few hundred clouds do not teach it. head "max" takes the maximum over the 36 (PointNet++'s set
    abstraction), which no order changes, so there is no order to learn
    (docs/experiments.md, "PointSDF encoder head: flatten vs max").
    """

    def __init__(
        self,
        layers: tuple[LayerSpec, ...] = POINTSDF_LAYERS,
        embedding: int = 256,
        full_density: bool = False,
        head: EncoderHead = "flatten",
    ):
        super().__init__()
        if head not in get_args(EncoderHead):
            raise ValueError(f"encoder head {head!r}: one of {get_args(EncoderHead)}")
        mods, c = [], 3  # layer 1 takes xyz as features too
        for spec in layers:
            mods.append(PointConvLayer(spec, c, full_density))
            c = spec.mlp[-1]
        self.layers = nn.ModuleList(mods)
        self.pool = head
        width = layers[-1].npoint * c if head == "flatten" else c
        self.head = nn.Sequential(
            nn.Linear(width, embedding), nn.BatchNorm1d(embedding), nn.ReLU(inplace=True)
        )
        self.embedding_size = embedding

    @torch.no_grad()
    def geometry(self, points: torch.Tensor) -> list[LayerGeometry]:
        """Each layer's geometry of clouds [B, N, 3]: all that `forward` computes without weights."""
        out, xyz = [], points
        for layer in self.layers:
            out.append(g := layer.geometry(xyz))
            xyz = gather(xyz, g.centroids)
        return out

    def forward(self, points: torch.Tensor, geometry: list[LayerGeometry] | None = None) -> torch.Tensor:
        """points [B, N, 3] (object frame) -> [B, embedding]; `geometry` from `geometry(points)`, or None."""
        xyz, feats = points, points
        for i, layer in enumerate(self.layers):
            xyz, feats = layer(xyz, feats, None if geometry is None else geometry[i])
        return self.head(feats.flatten(1) if self.pool == "flatten" else feats.amax(1))
