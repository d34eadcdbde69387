"""Hand-probe distances cached per attempt give a grasp net the logits of computing them every step, and
reach every net that has probes, Fixed or Scratch, and no other."""

from __future__ import annotations

from pathlib import Path

import torch
from torch.utils.data import DataLoader

from recontrain.data.datasets import GraspClouds, split_of_meshes
from recontrain.data.embedding_cache import with_cache
from recontrain.data.probe_cache import WithProbeDistances
from recontrain.models.grasp_net import GraspNet, probe_distances
from recontrain.models.pointconv import PointConvEncoder
from recontrain.training.losses import forward_of


def test_cached_probe_distances_are_those_computed_per_batch(tiny_run: Path) -> None:
    splits = split_of_meshes(tiny_run / "meshes")
    clouds = GraspClouds(tiny_run / "grasps", splits, "train")
    torch.manual_seed(0)
    net = GraspNet(PointConvEncoder(head="max"), fixed=False, probes=3, head="flat").eval()
    net.set_statistics(*(torch.from_numpy(clouds.column(c)) for c in ("config", "extent", "label")))
    cached = WithProbeDistances(clouds, net.probes)
    plain, given = (
        next(iter(DataLoader(d, batch_size=3, collate_fn=GraspClouds.collate))) for d in (clouds, cached)
    )
    assert "probe_distances" not in plain
    assert given["probe_distances"].shape == (len(given["config"]), 27)  # a row per attempt, concatenated
    assert (given["probe_distances"] >= 0).all() and given["probe_distances"].amin() < 0.05
    with torch.no_grad():
        a, b = (forward_of("grasp-pointsdf-scratch", net, batch) for batch in (given, plain))
    torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-5)
    # each attempt's own distances, in the batch's order of attempts
    c = plain["cloud"]
    own = probe_distances(plain["points"][c], plain["extent"][c], plain["config"], net.probes)
    torch.testing.assert_close(given["probe_distances"], own, rtol=1e-5, atol=1e-6)
    assert not torch.allclose(own[0], own[-1])  # the distances follow the attempt

    cpu = torch.device("cpu")
    fixed = GraspNet(PointConvEncoder(head="max"), fixed=True, probes=3, head="flat")
    both = with_cache(clouds, fixed, cpu)
    assert {"embedding", "probe_distances"} <= set(both[0])
    assert {"geometry", "probe_distances"} <= set(with_cache(clouds, net, cpu)[0])  # Scratch: both caches
    assert "probe_distances" not in with_cache(clouds, GraspNet(None, head="flat"), cpu)[0]
