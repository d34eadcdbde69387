"""PointSDF: f(o, x) = s, a cloud embedding and a query point to a signed distance in (-1, 1) (tanh).

Sizes of the authors' model (docs/reference.md#authors-code): query branch Dense 512 + 256 (ReLU, dropout
0.2); decoder on concat(embedding, query features): Dense 512, 512, 256, the 512-d input concatenated back
in, Dense 512 x 4, then Dense 1 and tanh; batch norm and ReLU after every hidden Dense of the decoder.

`local_neighbours` > 0 adds to the query branch's input what the cloud shows around each query (see
`LocalFeatures`); 0 is the authors' model, where a query reaches the cloud only through the embedding.
"""

from __future__ import annotations

import copy
import math

import torch
import torch.nn.functional as F
from torch import nn

from recontrain.models.pointconv import LayerGeometry, PointConvEncoder, gather, knn
from recontrain.models.tall_linear import tall_linear

LOCAL_WIDTH = 64
QUERY_CHUNK = 16_384  # queries per k-nearest search: bounds the [Q, N] distance matrix of a large batch


def _dense(c_in: int, c_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(c_in, c_out), nn.BatchNorm1d(c_out), nn.ReLU(inplace=True))


def linear_of_cat(linear: nn.Linear, parts: list[torch.Tensor]) -> torch.Tensor:
    """`linear(torch.cat(parts, -1))` for parts that broadcast against one another, part by part: a cloud's
    part [B, 1, C] then costs B rows of the matmul, not B x Q (docs/experiments.md, "Float32 training steps:
    the channels last, the embedding once per cloud")."""
    out, start = None, 0
    for part in parts:
        w = linear.weight[:, start : start + part.shape[-1]]
        start += part.shape[-1]
        out = F.linear(part, w, linear.bias) if out is None else out + F.linear(part, w)
    if start != linear.in_features:
        raise ValueError(f"parts of {start} channels for a Linear of {linear.in_features}")
    return out


def repeats(points: torch.Tensor) -> torch.Tensor:
    """[B, N] True at each copy of a point after its first: a view with fewer pixels than the cloud has
    points draws them with replacement (the authors' exactly 1000), so some points appear more than once."""
    key = points.double() @ torch.tensor([1.0, math.pi, math.e], dtype=torch.float64, device=points.device)
    order = key.argsort(dim=1)  # equal points are neighbours in this order
    ranked = gather(points, order)
    same = torch.zeros(points.shape[:2], dtype=torch.bool, device=points.device)
    same[:, 1:] = (ranked[:, 1:] == ranked[:, :-1]).all(-1)
    return torch.zeros_like(same).scatter(1, order, same)


class _Neighbourhood(nn.Module):
    """Offsets to k chosen cloud points and their distance, through a shared MLP, then a max over the k."""

    def __init__(self, k: int, width: int, dims: slice):
        super().__init__()
        self.k, self.dims = k, dims  # dims: the coordinates that pick the neighbours
        # Linear, ReLU, Linear, ReLU, then the max: `forward` applies them by hand, in an order with the same
        # values; the Sequential keeps the checkpoints' layout
        self.mlp = nn.Sequential(nn.Linear(4, width), nn.ReLU(), nn.Linear(width, width), nn.ReLU())

    def forward(self, points: torch.Tensor, queries: torch.Tensor, repeated: torch.Tensor) -> torch.Tensor:
        """points [B, N, 3], queries [B, Q, 3], repeated [B, N] (`repeats`) -> [B, Q, width]."""
        k, d = min(self.k, points.shape[1]), self.dims
        # copies rank after every distinct point, so the k are k distinct points wherever the cloud has them,
        # whatever a view's pixel count
        chunks = queries.split(QUERY_CHUNK, 1)
        idx = torch.cat([knn(q[..., d], points[..., d], k, last=repeated) for q in chunks], dim=1)
        rel = gather(points, idx) - queries[:, :, None]  # [B, Q, k, 3]: differentiable in the queries
        first, _, second, _ = self.mlp
        # in place on the Linear's own [B Q k, C] output: on a view of an N-D output autograd would copy the
        # whole base back (docs/experiments.md, "Training steps: freed memory kept, then reverted")
        x = torch.cat([rel, rel[..., d].norm(dim=-1, keepdim=True)], dim=-1)
        h = torch.relu_(tall_linear(first, x.flatten(0, 2)))
        h = tall_linear(second, h, bias=False).reshape(*rel.shape[:3], -1)
        # max_k relu(h_k + b) = relu(max_k h_k + b): the bias and the last ReLU on the [B, Q] maxima only,
        # and max's backward a scatter to the argmax (docs/experiments.md, "Local features: the last ReLU
        # after the max")
        return F.relu(h.max(2).values + second.bias)


class LocalFeatures(nn.Module):
    """What the cloud shows around each query, independent of the cloud's order and of repeated points: its
    k nearest distinct cloud points, and the k nearest its line of sight.

    The object frame keeps the camera's axes and the camera is 1.5 m away, so a line of sight is close to
    the z axis (within about 6 degrees across an object of 30 cm): the points nearest the query in x, y are
    the surface the camera saw in front of or behind it, and none near means outside the silhouette.

    Why: through the 256-d embedding alone the decoder learns the mean shape long before any cloud's.
    VoxelCNN has this locality for free, its grid lying on the cloud
    (docs/experiments.md, "PointSDF local features: local_neighbours").
    """

    def __init__(self, k: int, width: int = LOCAL_WIDTH):
        super().__init__()
        self.k, self.width = k, 2 * width
        self.near = _Neighbourhood(k, width, slice(0, 3))
        self.sight = _Neighbourhood(k, width, slice(0, 2))

    def forward(self, points: torch.Tensor, queries: torch.Tensor) -> torch.Tensor:
        """points [B, N, 3], queries [B, Q, 3] -> [B, Q, width]."""
        rep = repeats(points)
        return torch.cat([self.near(points, queries, rep), self.sight(points, queries, rep)], dim=-1)


class PointSDF(nn.Module):
    def __init__(
        self, encoder: PointConvEncoder | None = None, dropout: float = 0.2, local_neighbours: int = 0
    ):
        super().__init__()
        self.encoder = encoder or PointConvEncoder()
        e = self.encoder.embedding_size
        self.local = LocalFeatures(local_neighbours) if local_neighbours > 0 else None
        width = 3 + (self.local.width if self.local else 0)  # xyz, and what the cloud shows around it
        # ReLUs not in place: they act on a Linear's 3-D output (see `_Neighbourhood.forward`)
        self.query = nn.Sequential(
            nn.Linear(width, 512), nn.ReLU(), nn.Dropout(dropout),
            nn.Linear(512, 256), nn.ReLU(), nn.Dropout(dropout),
        )  # fmt: skip
        self.first = nn.Sequential(_dense(e + 256, 512), _dense(512, 512), _dense(512, 256))
        self.second = nn.Sequential(*[_dense(256 + e + 256 if i == 0 else 512, 512) for i in range(4)])
        self.out = nn.Linear(512, 1)

    def decode(self, embedding: torch.Tensor, points: torch.Tensor, queries: torch.Tensor) -> torch.Tensor:
        """embedding [B, E] of the clouds points [B, N, 3], queries [B, Q, 3] -> SDF [B, Q]."""
        b, q, _ = queries.shape
        x = torch.cat([queries, self.local(points, queries)], dim=-1) if self.local else queries
        feats, cloud = self.query(x), embedding[:, None]  # [B, Q, 256], [B, 1, E]
        # the layers that take the embedding take it once per cloud; as if concatenated to each query
        h = self.first[1:](self._dense_of_cat(self.first[0], [cloud, feats]))
        h = self.second[1:](self._dense_of_cat(self.second[0], [h.reshape(b, q, -1), cloud, feats]))
        return torch.tanh(self.out(h)).reshape(b, q)

    def for_planning(self) -> PointSDF:
        """A frozen copy in eval mode with each decoder batch norm folded into the Linear before it: the same
        SDF (to float rounding) at a few percent less per decode, for the planner's thousands of decodes of a
        few dozen points (docs/experiments.md, "Planning speed on the validation objects")."""
        out = copy.deepcopy(self).eval().requires_grad_(False)
        for block in [*out.first, *out.second]:
            linear, norm = block[0], block[1]
            scale = norm.weight / torch.sqrt(norm.running_var + norm.eps)
            linear.weight.mul_(scale[:, None])
            linear.bias.copy_((linear.bias - norm.running_mean) * scale + norm.bias)
            block[1] = nn.Identity()
        return out

    @staticmethod
    def _dense_of_cat(dense: nn.Sequential, parts: list[torch.Tensor]) -> torch.Tensor:
        """A `_dense` block on the concatenated parts [B, Q or 1, C_i] -> [B x Q, C_out]."""
        linear, norm, relu = dense
        y = linear_of_cat(linear, parts)
        return relu(norm(y.reshape(-1, y.shape[-1])))

    def forward(
        self, points: torch.Tensor, queries: torch.Tensor, geometry: list[LayerGeometry] | None = None
    ) -> torch.Tensor:
        return self.decode(self.encoder(points, geometry), points, queries)
