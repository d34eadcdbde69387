"""The sign-IoU score that picks PointSDF's best epoch: 1 for the true inside, 0 for an empty prediction,
in between for half of it, on a tiny run's real validation views."""

from __future__ import annotations

from pathlib import Path
from typing import ClassVar

import numpy as np
import pytest
import torch
from torch import nn

from recongen.meshes.catalog import read_catalog
from recongen.meshes.scene import MeshScene
from recontrain.evaluation import held_out
from recontrain.evaluation.reconstruct import true_mesh
from recontrain.models.pointconv import LayerGeometry
from recontrain.training.selection import SignIoU


class ViewNamer(nn.Module):
    """Stands in for PointSDF's encoder: the embedding is the view's index, the geometry its points (as the
    densities), and the clouds it was asked the geometry of are counted."""

    layers: ClassVar[list[nn.Module]] = []

    def __init__(self, views: list):  # type: ignore[type-arg]
        super().__init__()
        self.views, self.geometries = views, 0

    def geometry(self, points: torch.Tensor) -> list[LayerGeometry]:
        self.geometries += len(points)
        b, n, _ = points.shape
        return [LayerGeometry(torch.zeros(b, n), torch.zeros(b, n, 1), points[..., 0])]

    def forward(self, points: torch.Tensor, geometry: list[LayerGeometry] | None = None) -> torch.Tensor:
        assert geometry is not None and torch.equal(geometry[0].density, points[..., 0])  # these points'
        i = next(i for i, v in enumerate(self.views) if np.allclose(v.points, points[0].numpy()))
        return torch.tensor([[float(i)]])


class Oracle(nn.Module):
    """Stands in for PointSDF: the embedding names the view, the decoder answers from its true mesh."""

    def __init__(self, views: list, mode: str, encoder: ViewNamer | None = None):  # type: ignore[type-arg]
        super().__init__()
        self.views, self.mode = views, mode
        self.encoder = encoder or ViewNamer(views)

    def decode(self, embedding: torch.Tensor, points: torch.Tensor, queries: torch.Tensor) -> torch.Tensor:
        v = self.views[int(embedding[0, 0])]
        gt = true_mesh(v.mesh, v.mesh_to_object)
        x = queries[0].numpy()
        inside = MeshScene(gt.vertices, gt.faces).inside(x)
        if self.mode == "half":
            inside &= x[:, 0] < np.median(x[inside, 0])  # half the inside points, split along x
        sdf = np.where(inside, -1.0, 1.0) if self.mode != "empty" else np.ones(len(x))
        return torch.as_tensor(sdf, dtype=torch.float32)[None]


def test_sign_iou_of_the_truth_of_nothing_and_of_half(tiny_run: Path) -> None:
    catalog = {m.mesh_id: m for m in read_catalog(tiny_run / "meshes")}
    views = held_out.views_of_split(tiny_run / "views", catalog, 2, split="val")
    assert views and all(catalog[v.mesh.mesh_id].split == "val" for v in views)
    score = SignIoU(views, points=4000)
    cpu = torch.device("cpu")
    assert score(Oracle(views, "truth"), cpu) == 1.0
    assert score(Oracle(views, "empty"), cpu) == 0.0
    assert score(Oracle(views, "half"), cpu) == pytest.approx(0.5, abs=0.02)
    assert set(score.per_group(Oracle(views, "truth"), cpu)) == {
        "all",
        views[0].mesh.mesh_id.rsplit("/", 1)[0],
    }


def test_sign_iou_finds_each_views_geometry_once_across_epochs(tiny_run: Path) -> None:
    catalog = {m.mesh_id: m for m in read_catalog(tiny_run / "meshes")}
    views = held_out.views_of_split(tiny_run / "views", catalog, 2, split="val")
    score, encoder = SignIoU(views, points=500), ViewNamer(views)
    cpu = torch.device("cpu")
    first = score(Oracle(views, "half", encoder), cpu)
    assert score(Oracle(views, "half", encoder), cpu) == first  # a later epoch's network, the same views
    assert encoder.geometries == len(views)
