"""The VoxelCNN baseline (sizes from docs/reference.md#authors-code).

A 32^3 occupancy of the cloud in, the 32^3 occupancy logits of the completed shape out.
"""

from __future__ import annotations

import torch
from torch import nn

GRID = 32
INNER = 26  # the cloud is voxelised into the central 26^3 of the 32^3 grid


def voxelize(points: torch.Tensor) -> torch.Tensor:
    """[B, N, 3] object-frame clouds (in the unit box) -> [B, 1, 32, 32, 32] occupancy, [x, y, z] order."""
    b = points.shape[0]
    idx = ((points + 0.5) * INNER).floor().long().clamp(0, INNER - 1) + (GRID - INNER) // 2
    grid = torch.zeros(b, GRID**3, device=points.device)
    flat = (idx[..., 0] * GRID + idx[..., 1]) * GRID + idx[..., 2]
    grid.scatter_(1, flat, 1.0)
    return grid.reshape(b, 1, GRID, GRID, GRID)


def _conv(c_in: int, c_out: int, stride: int = 1, padding: int = 0) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv3d(c_in, c_out, 3, stride, padding), nn.BatchNorm3d(c_out), nn.ELU(inplace=True)
    )


class VoxelEncoder(nn.Module):
    """Convs 8 (valid), 16 (stride 2), 32 (valid), 64 (stride 2), BN + ELU; FC 256. Sizes 32-30-14-12-5."""

    def __init__(self, embedding: int = 256):
        super().__init__()
        self.convs = nn.Sequential(_conv(1, 8), _conv(8, 16, 2), _conv(16, 32), _conv(32, 64, 2))
        self.fc = nn.Sequential(
            nn.Linear(64 * 5**3, embedding), nn.BatchNorm1d(embedding), nn.ELU(inplace=True)
        )
        self.embedding_size = embedding

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        """Clouds [B, N, 3] -> [B, embedding] (voxelised here, so every encoder takes the same input)."""
        return self.fc(self.convs(voxelize(points)).flatten(1))


class VoxelCNN(nn.Module):
    """Decoder: FC 343 -> 7^3 -> conv 64 -> deconv 32 (s2) -> conv 16 -> deconv 8 (s2) -> pad -> conv 1."""

    def __init__(self, encoder: VoxelEncoder | None = None):
        super().__init__()
        self.encoder = encoder or VoxelEncoder()
        self.fc = nn.Sequential(nn.Linear(self.encoder.embedding_size, 343), nn.ELU(inplace=True))
        self.decoder = nn.Sequential(
            _conv(1, 64, padding=1),  # 7
            nn.ConvTranspose3d(64, 32, 4, 2, 1), nn.BatchNorm3d(32), nn.ELU(inplace=True),  # 14
            _conv(32, 16, padding=1),
            nn.ConvTranspose3d(16, 8, 4, 2, 1), nn.BatchNorm3d(8), nn.ELU(inplace=True),  # 28
            nn.ConstantPad3d(2, 0.0),  # 32
            nn.Conv3d(8, 1, 3, padding=1),
        )  # fmt: skip

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        """Clouds [B, N, 3] -> occupancy logits [B, 32, 32, 32] (sigmoid cross-entropy against the truth)."""
        h = self.fc(self.encoder(points)).reshape(-1, 1, 7, 7, 7)
        return self.decoder(h)[:, 0]
