"""A frozen encoder's embeddings, cached per cloud, give a fixed grasp net exactly the logits and losses of
running the encoder every step."""

from __future__ import annotations

from pathlib import Path

import torch
from torch.utils.data import DataLoader

from recontrain.data.datasets import GraspClouds, split_of_meshes
from recontrain.data.embedding_cache import WithEmbedding, with_cache
from recontrain.data.geometry_cache import WithGeometry
from recontrain.models.factory import build_network
from recontrain.models.grasp_net import GraspNet
from recontrain.models.pointconv import PointConvEncoder
from recontrain.training.losses import forward_of, loss_of


def test_cached_embeddings_are_the_frozen_encoders(tiny_run: Path) -> None:
    splits = split_of_meshes(tiny_run / "meshes")
    clouds = GraspClouds(tiny_run / "grasps", splits, "train")
    torch.manual_seed(0)
    fixed = GraspNet(PointConvEncoder(head="max"), fixed=True)
    fixed.set_statistics(*(torch.from_numpy(clouds.column(c)) for c in ("config", "extent", "label")))
    cpu = torch.device("cpu")
    cached = with_cache(clouds, fixed, cpu)
    assert isinstance(cached, WithEmbedding) and len(cached) == len(clouds)
    assert cached.embeddings.shape == (len(clouds), 256)
    fixed.train()  # the encoder stays in eval mode: frozen, its batch-norm statistics too
    plain, given = (
        next(iter(DataLoader(d, batch_size=4, collate_fn=GraspClouds.collate))) for d in (clouds, cached)
    )
    assert "embedding" not in plain and given["embedding"].shape == (4, 256)
    with torch.no_grad():
        a, b = (forward_of("grasp-pointsdf-fixed", fixed, batch) for batch in (given, plain))
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)
    loss = loss_of("grasp-pointsdf-fixed", fixed, given)
    grad = torch.autograd.grad(loss, list(fixed.head.parameters()))
    assert all(torch.isfinite(g).all() for g in grad)  # the head trains on the cached embeddings
    scratch = build_network("grasp-pointsdf-scratch", tiny_run / "models")
    assert isinstance(with_cache(clouds, scratch, cpu), WithGeometry)  # a trained encoder: geometry only
