"""The PointConv encoder's geometry of every cloud of a dataset, computed once and handed out with its items.

Farthest points, neighbourhoods and kernel densities depend on a cloud alone, not on the weights, and a
dataset's clouds stay the same from epoch to epoch, so recomputing them every step repeats a large part of
the encoder's forward pass for nothing (`benchmarks/train.py` times the step both ways; docs/experiments.md,
"Encoder geometry cached per cloud").
"""

from __future__ import annotations

from typing import Any

import torch
from torch.utils.data import Dataset

from recontrain.data.geometry_store import WithStoredGeometry, cloud_geometry
from recontrain.data.wrapping import DatasetWrapper
from recontrain.models.pointconv import LayerGeometry, PointConvEncoder

CACHE_BYTES = 2 << 30
"""A dataset whose geometry would take more memory than this is left to compute it per batch."""


def geometry_bytes(encoder: PointConvEncoder) -> int:
    """Bytes of one cloud's geometry as cached: int32 indices and float32 densities."""
    return sum(layer.spec.npoint * (4 + 8 * layer.spec.k) for layer in encoder.layers)


class WithGeometry(DatasetWrapper):
    """`data`'s items (which must have a `cloud(i)`), each with the key "geometry": the encoder's
    `LayerGeometry` of its cloud, one per layer."""

    def __init__(self, data: Dataset, encoder: PointConvEncoder, device: torch.device):
        super().__init__(data)
        self.layers = cloud_geometry(encoder, len(data), data.cloud, device)  # type: ignore[arg-type, attr-defined]

    def __getitem__(self, i: int) -> dict[str, Any]:
        return {**self.data[i], "geometry": [LayerGeometry(*(t[i] for t in g)) for g in self.layers]}


def with_geometry(data: Dataset, net: torch.nn.Module, device: torch.device, store: str = "auto") -> Dataset:
    """`data` with its geometry cached where `net` has a PointConv encoder and `data` its clouds: in memory
    ("memory"; "auto" where it fits CACHE_BYTES), or in files beside the shards ("disk"; "auto" where it does
    not: `geometry_store`); "off", or a dataset that is neither: `data` itself, the geometry computed per
    batch."""
    encoder = getattr(net, "encoder", None)
    usable = isinstance(encoder, PointConvEncoder) and hasattr(data, "cloud") and len(data) > 0  # type: ignore[arg-type]
    if store == "off" or not usable:
        return data
    fits = len(data) * geometry_bytes(encoder) <= CACHE_BYTES  # type: ignore[arg-type]
    if store == "memory" or (store == "auto" and fits):
        return WithGeometry(data, encoder, device)
    # copies of a cloud (`cloud_copies`) share its shard row, by which the store would key them
    in_shards = hasattr(data, "source") and getattr(data, "copies", 1) == 1
    return WithStoredGeometry(data, encoder, device) if in_shards else data
