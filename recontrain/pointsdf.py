"""PointSDF: f(o, x) = s, a cloud embedding and a query point to a signed distance in (-1, 1) (tanh).

Sizes of the authors' model (REFERENCE.md): query branch Dense 512 + 256 (ReLU, dropout 0.2); decoder on
concat(embedding, query features): Dense 512, 512, 256, the 512-d input concatenated back in, Dense 512 x 4,
then Dense 1 and tanh; batch norm and ReLU after every hidden Dense of the decoder.
"""

from __future__ import annotations

import torch
from torch import nn

from recontrain.pointconv import PointConvEncoder


def _dense(c_in: int, c_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(c_in, c_out), nn.BatchNorm1d(c_out), nn.ReLU(inplace=True))


class PointSDF(nn.Module):
    def __init__(self, encoder: PointConvEncoder | None = None, dropout: float = 0.2):
        super().__init__()
        self.encoder = encoder or PointConvEncoder()
        e = self.encoder.embedding_size
        self.query = nn.Sequential(
            nn.Linear(3, 512), nn.ReLU(inplace=True), nn.Dropout(dropout),
            nn.Linear(512, 256), nn.ReLU(inplace=True), nn.Dropout(dropout),
        )  # fmt: skip
        self.first = nn.Sequential(_dense(e + 256, 512), _dense(512, 512), _dense(512, 256))
        self.second = nn.Sequential(*[_dense(256 + e + 256 if i == 0 else 512, 512) for i in range(4)])
        self.out = nn.Linear(512, 1)

    def decode(self, embedding: torch.Tensor, queries: torch.Tensor) -> torch.Tensor:
        """embedding [B, E], queries [B, Q, 3] -> SDF [B, Q]."""
        b, q, _ = queries.shape
        z = torch.cat([embedding[:, None].expand(b, q, -1), self.query(queries)], dim=-1).reshape(b * q, -1)
        h = self.first(z)
        h = self.second(torch.cat([h, z], dim=-1))
        return torch.tanh(self.out(h)).reshape(b, q)

    def forward(self, points: torch.Tensor, queries: torch.Tensor) -> torch.Tensor:
        return self.decode(self.encoder(points), queries)
