"""The reconstruction volume: the object-frame cube where the views stage draws PointSDF's uniform SDF labels,
and so where the learned SDF is meaningful: meshes are extracted, slices drawn and collisions checked in it.

The object frame centres the visible cloud's box and scales its longest side to 1/1.03, so the cloud fills
about +-0.49; the unseen side lies behind it (+z, away from the camera). A sphere seen from the front, for
one, reaches z = 0.73. The default cube is therefore moved back, so that it holds the unseen side too
(docs/experiments.md, "Reconstruction volume").
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # torch only where a learned SDF is queried: configs load without it
    import torch


@dataclass(frozen=True)
class Volume:
    center: tuple[float, float, float] = (0.0, 0.0, 0.25)
    half: float = 0.8

    @property
    def lo(self) -> np.ndarray:
        return np.asarray(self.center) - self.half

    @property
    def hi(self) -> np.ndarray:
        return np.asarray(self.center) + self.half

    def uniform(self, rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
        """Points [*shape, 3] uniform in the cube."""
        return rng.uniform(self.lo, self.hi, (*shape, 3))

    def contains(self, points: np.ndarray) -> np.ndarray:
        """Which points [..., 3] lie in the cube (closed)."""
        return (np.abs(points - np.asarray(self.center)) <= self.half).all(-1)

    def distance(self, points: torch.Tensor) -> torch.Tensor:
        """Distance from points [..., 3] to the cube (0 inside)."""
        import torch

        c = torch.as_tensor(self.center, dtype=points.dtype, device=points.device)
        return torch.linalg.norm(torch.relu((points - c).abs() - self.half), dim=-1)


DEFAULT_VOLUME = Volume()
"""The views stage's default volume (frozen, so one instance serves as every default argument)."""
