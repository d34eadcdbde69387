"""The cached geometry gives the encoder exactly what it computes itself, item by item."""

from __future__ import annotations

from pathlib import Path

import torch
from torch.utils.data import DataLoader

from recontrain.data.datasets import GraspsDataset, ViewsDataset, split_of_meshes
from recontrain.data.geometry_cache import WithGeometry, with_geometry
from recontrain.models.factory import build_network
from recontrain.models.pointconv import PointConvEncoder
from recontrain.models.voxelcnn import VoxelCNN
from recontrain.training.losses import loss_of, to_device


def test_the_encoder_with_given_geometry_is_the_encoder() -> None:
    torch.manual_seed(0)
    encoder = PointConvEncoder(head="max").eval()
    points = torch.rand(3, 1000, 3) - 0.5
    with torch.no_grad():
        assert torch.equal(encoder(points), encoder(points, encoder.geometry(points)))


def test_cached_items_give_the_same_losses(tiny_run: Path) -> None:
    splits = split_of_meshes(tiny_run / "meshes")
    views = ViewsDataset(tiny_run / "views", splits, "train", 32)
    torch.manual_seed(0)
    net = build_network("pointsdf", tiny_run / "models").eval()
    cached = with_geometry(views, net, torch.device("cpu"))
    assert isinstance(cached, WithGeometry) and len(cached) == len(views)
    cached.epoch = 3  # passes through to the views' SDF draw
    assert views.epoch == 3
    plain, given = (next(iter(DataLoader(d, batch_size=4))) for d in (views, cached))
    assert "geometry" not in plain
    with torch.no_grad():
        a = loss_of("pointsdf", net, plain)
        b = loss_of("pointsdf", net, to_device(given, torch.device("cpu")))
    torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-7)
    grasps = GraspsDataset(tiny_run / "grasps", splits, "train")
    cpu = torch.device("cpu")
    scratch = build_network("grasp-pointsdf-scratch", tiny_run)
    assert isinstance(with_geometry(grasps, scratch, cpu), WithGeometry)
    assert with_geometry(views, VoxelCNN(), cpu) is views  # no PointConv encoder, no cache
