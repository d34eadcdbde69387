"""A frozen encoder's embedding of every cloud of a dataset, computed once: a `fixed` grasp net then trains
as cheaply as the small MLP it is. The encoder is frozen and in eval mode, so the embedding of a cloud is the
same at every step; computing it per batch only cost time."""

from __future__ import annotations

from typing import Any

import torch
from torch.utils.data import Dataset

from recontrain.data.geometry_cache import with_geometry
from recontrain.data.probe_cache import WithProbeDistances
from recontrain.data.wrapping import DatasetWrapper
from recontrain.models.grasp_net import GraspNet

CHUNK = 32  # clouds per embedding pass


class WithEmbedding(DatasetWrapper):
    """`data`'s items (which must have a `cloud(i)`), each with the key "embedding": the frozen encoder's
    embedding [E] of its cloud."""

    def __init__(self, data: Dataset, net: GraspNet, device: torch.device):
        super().__init__(data)
        n = len(data)  # type: ignore[arg-type]
        was = net.training
        net.eval()
        parts = []
        with torch.no_grad():
            for a in range(0, n, CHUNK):
                clouds = torch.stack([data.cloud(i) for i in range(a, min(n, a + CHUNK))]).to(device)  # type: ignore[attr-defined]
                parts.append(net.embed(clouds).float().cpu())
        net.train(was)
        self.embeddings = torch.cat(parts) if parts else torch.zeros(0, net.embedding_size)

    def __getitem__(self, i: int) -> dict[str, Any]:
        return {**self.data[i], "embedding": self.embeddings[i]}


def with_cache(data: Dataset, net: torch.nn.Module, device: torch.device, geometry: str = "auto") -> Dataset:
    """`data` with what stays fixed over training computed once: a grasp net's hand-probe distances
    (`probe_cache`), and a frozen grasp net's cloud embeddings or a PointConv encoder's geometry of each cloud
    (`geometry_cache`, where `geometry` says); `data` itself where none applies."""
    # `collate`: items of clouds with their attempts (`GraspClouds`), what the probe cache takes
    if isinstance(net, GraspNet) and len(net.probes) and hasattr(data, "collate") and len(data):  # type: ignore[arg-type]
        data = WithProbeDistances(data, net.probes)
    if isinstance(net, GraspNet) and net.fixed and hasattr(data, "cloud") and len(data):  # type: ignore[arg-type]
        return WithEmbedding(data, net, device)
    return with_geometry(data, net, device, geometry)
