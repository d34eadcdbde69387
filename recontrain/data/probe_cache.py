"""The hand-probe distances of every attempt of a grasp dataset, computed once.

A grasp net's probes (`grasp_net.probe_distances`) depend on the attempt's cloud and configuration alone,
and in training both are data: recomputed every batch they cost a Fixed net more time than its whole head
did (docs/experiments.md, "Grasp nets: inputs read and probed once"). Computed here outside autocast, they
are in float32 as in the evaluation and the planner, where the nets meet them again.
"""

from __future__ import annotations

from typing import Any

import torch
from torch.utils.data import Dataset

from recontrain.data.wrapping import DatasetWrapper
from recontrain.models.grasp_net import probe_distances


class WithProbeDistances(DatasetWrapper):
    """`data`'s grasp-cloud items (points [P, 3], extent [3], config [A, 14]), each with the key
    "probe_distances" [A, K]: metres from each of the K palm-frame `lattice` points of each attempt to the
    cloud's nearest point."""

    def __init__(self, data: Dataset, lattice: torch.Tensor):
        super().__init__(data)
        self.distances = []
        lattice = lattice.cpu()  # the items' tensors are on the CPU; `to_device` moves the batches
        with torch.no_grad():
            for i in range(len(data)):  # type: ignore[arg-type]
                item = data[i]
                attempts = len(item["config"])
                points = item["points"].expand(attempts, *item["points"].shape)
                extent = item["extent"].expand(attempts, 3)
                self.distances.append(probe_distances(points, extent, item["config"], lattice))

    def __getitem__(self, i: int) -> dict[str, Any]:
        return {**self.data[i], "probe_distances": self.distances[i]}
