"""Copies of a grasp dataset's training clouds, thinned and jittered, one of them drawn for each cloud every
epoch: a grasp net then meets each object's attempts on other samplings of the same surface, not on the one
cloud it could learn by heart.

A copy keeps a share of the cloud's points drawn uniformly from [keep, 1], refills the cloud to its size by
repeating the kept ones at random, and moves each point by Gaussian noise of `jitter` metres. Neither moves
the object or the hand, so every attempt keeps its label. The copies are made once, from the run's seed: the
caches over them (probe distances, embeddings, PointConv geometry) are computed once as for the clouds
themselves, and a resumed run trains on the same copies (docs/experiments.md, "Training clouds thinned and
jittered").
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from recontrain.data.wrapping import DatasetWrapper


def thinned_copy(
    points: torch.Tensor, extent: torch.Tensor, keep: float, jitter: float, generator: torch.Generator
) -> torch.Tensor:
    """One copy of an object-frame cloud [P, 3] whose extent [3] is in metres: a uniform share in [keep, 1] of
    its points kept, refilled to P by repeats, each point then moved by N(0, jitter metres) per axis."""
    n = len(points)
    share = keep + (1.0 - keep) * float(torch.rand((), generator=generator))
    kept = torch.randperm(n, generator=generator)[: max(1, int(n * share))]
    picked = kept[torch.randint(len(kept), (n,), generator=generator)]
    scale = 1.0 / (1.03 * float(extent.max()))  # object-frame units per metre (`grasp_net.probe_points`)
    noise = torch.randn(points.shape, generator=generator) * (jitter * scale)
    return (points[picked] + noise.to(points.dtype)).contiguous()


class WithCloudCopies(DatasetWrapper):
    """`data`'s cloud items (`GraspClouds`: points [P, 3], extent [3] and the attempts on the cloud), each
    `copies` times: item c * N + i is copy c of cloud i, copy 0 the cloud itself. `epoch_items(epoch)` draws
    one copy of every cloud for an epoch."""

    def __init__(self, data: Dataset, copies: int, keep: float, jitter: float, seed: int):
        super().__init__(data)
        if copies < 1 or not 0.0 < keep <= 1.0 or jitter < 0.0:
            raise ValueError(f"cloud copies: copies >= 1, keep in (0, 1], jitter >= 0; got {copies}, {keep}, "
                             f"{jitter}")  # fmt: skip
        self.clouds, self.copies, self.seed = len(data), copies, seed  # type: ignore[arg-type]
        generator = torch.Generator().manual_seed(seed)
        self.points = [
            thinned_copy(data.cloud(i), data[i]["extent"], keep, jitter, generator)  # type: ignore[attr-defined]
            for _ in range(1, copies)
            for i in range(self.clouds)
        ]

    def __len__(self) -> int:
        return self.clouds * self.copies

    def cloud(self, i: int) -> torch.Tensor:
        copy, index = divmod(i, self.clouds)
        return self.data.cloud(index) if copy == 0 else self.points[i - self.clouds]  # type: ignore[attr-defined, no-any-return]

    def __getitem__(self, i: int) -> dict[str, Any]:
        item = self.data[i % self.clouds]
        return item if i < self.clouds else {**item, "points": self.points[i - self.clouds]}

    def labels(self) -> np.ndarray:
        """Every attempt's label in item order: the clouds' labels once for each copy."""
        return np.tile(self.data.labels(), self.copies)  # type: ignore[attr-defined]

    def mesh_ids(self) -> list[str]:
        """Each attempt's mesh in item order, as `labels`."""
        return list(self.data.mesh_ids()) * self.copies  # type: ignore[attr-defined]

    def epoch_items(self, epoch: int) -> list[int]:
        """One copy of each cloud, drawn anew each epoch from the seed: [N] item indices in cloud order."""
        rng = np.random.default_rng([self.seed, epoch])
        return (rng.integers(self.copies, size=self.clouds) * self.clouds + np.arange(self.clouds)).tolist()
