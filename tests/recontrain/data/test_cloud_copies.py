"""Thinned and jittered copies of the training clouds keep every attempt and its label, are the same from
the same seed, give each epoch one copy of every cloud, and reach the caches a grasp net trains through."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from recontrain.data.cloud_copies import WithCloudCopies, thinned_copy
from recontrain.data.datasets import GraspClouds, split_of_meshes
from recontrain.data.embedding_cache import with_cache
from recontrain.data.geometry_cache import WithGeometry
from recontrain.data.probe_cache import WithProbeDistances
from recontrain.models.grasp_net import GraspNet
from recontrain.models.pointconv import PointConvEncoder


@pytest.fixture
def clouds(tiny_run: Path) -> GraspClouds:
    return GraspClouds(tiny_run / "grasps", split_of_meshes(tiny_run / "meshes"), "train")


def test_a_copy_thins_the_cloud_to_its_own_points_and_jitters_them_by_the_metres_asked() -> None:
    points = torch.rand(1000, 3) - 0.5
    extent = torch.tensor([0.2, 0.1, 0.05])  # metres: 1 m is 1 / (1.03 * 0.2) object-frame units
    g = torch.Generator().manual_seed(0)
    thinned = thinned_copy(points, extent, keep=0.5, jitter=0.0, generator=g)
    assert thinned.shape == points.shape
    source = torch.cdist(thinned, points).argmin(1)
    assert torch.equal(thinned, points[source])  # without jitter every point is one of the cloud's
    assert 1000 * 0.25 < len(source.unique()) < 1000 * 0.9  # some dropped, repeats in their place

    jittered, unjittered = (
        thinned_copy(points, extent, keep=1.0, jitter=j, generator=torch.Generator().manual_seed(0))
        for j in (0.002, 0.0)
    )
    step = (jittered - unjittered) * (1.03 * 0.2)  # back to metres
    assert abs(float(step.std()) - 0.002) < 2e-4 and abs(float(step.mean())) < 2e-4


def test_copies_keep_each_clouds_attempts_and_are_the_same_from_the_same_seed(clouds: GraspClouds) -> None:
    n = len(clouds)
    copies = WithCloudCopies(clouds, copies=3, keep=0.5, jitter=0.002, seed=7)
    assert len(copies) == 3 * n
    for i in (0, n - 1):
        first = clouds[i]
        assert torch.equal(copies[i]["points"], first["points"])  # copy 0: the cloud as seen
        for c in (1, 2):
            item = copies[c * n + i]
            assert torch.equal(item["config"], first["config"]) and torch.equal(item["label"], first["label"])
            assert item["points"].shape == first["points"].shape
            assert not torch.equal(item["points"], first["points"])
            assert torch.equal(copies.cloud(c * n + i), item["points"])  # what the caches read
            # every point near one of the cloud's: 1 cm (8 jitter deviations) in object-frame units
            near = torch.cdist(item["points"], first["points"]).amin(1)
            assert float(near.max()) < 0.01 / (1.03 * float(first["extent"].max()))
    again = WithCloudCopies(clouds, copies=3, keep=0.5, jitter=0.002, seed=7)
    other = WithCloudCopies(clouds, copies=3, keep=0.5, jitter=0.002, seed=8)
    assert all(torch.equal(a, b) for a, b in zip(copies.points, again.points, strict=True))
    assert not torch.equal(copies.points[0], other.points[0])
    with pytest.raises(ValueError, match="keep in"):
        WithCloudCopies(clouds, copies=2, keep=0.0, jitter=0.002, seed=7)


def test_copies_give_their_attempts_labels_and_meshes_in_item_order(clouds: GraspClouds) -> None:
    copies = WithCloudCopies(clouds, copies=3, keep=0.5, jitter=0.002, seed=0)
    items = [copies[i] for i in range(len(copies))]
    labels = torch.cat([item["label"] for item in items]).numpy()
    assert len(copies.labels()) == len(labels) == 3 * len(clouds.labels())
    assert (copies.labels() == labels).all()
    meshes = copies.mesh_ids()
    assert len(meshes) == len(labels) and meshes[: len(clouds.labels())] == clouds.mesh_ids()


def test_an_epoch_takes_one_copy_of_every_cloud_drawn_anew(clouds: GraspClouds) -> None:
    n = len(clouds)
    copies = WithCloudCopies(clouds, copies=4, keep=0.5, jitter=0.002, seed=0)
    epochs = [copies.epoch_items(e) for e in range(6)]
    for items in epochs:
        assert [i % n for i in items] == list(range(n))  # every cloud once, in order
        assert all(0 <= i < 4 * n for i in items)
    assert epochs[2] == copies.epoch_items(2)  # a resumed run draws as one that ran through
    assert len({tuple(e) for e in epochs}) > 1
    assert {i // n for e in epochs for i in e} == {0, 1, 2, 3}


def test_the_caches_are_computed_on_each_copy(clouds: GraspClouds) -> None:
    torch.manual_seed(0)
    net = GraspNet(PointConvEncoder(head="max"), fixed=False, probes=3, head="flat").eval()
    net.set_statistics(*(torch.from_numpy(clouds.column(c)) for c in ("config", "extent", "label")))
    n = len(clouds)
    copies = WithCloudCopies(clouds, copies=2, keep=0.5, jitter=0.002, seed=0)
    cached = with_cache(copies, net, torch.device("cpu"), "memory")
    assert isinstance(cached, WithGeometry) and isinstance(cached.data, WithProbeDistances)
    assert len(cached) == 2 * n and cached.epoch_items(0) == copies.epoch_items(0)
    probes = cached.data.distances
    assert not torch.equal(probes[0], probes[n])  # the probes see the copy's points, not the cloud's
    seen, copied = cached[0]["geometry"][0], cached[n]["geometry"][0]
    assert not torch.equal(seen.density, copied.density)
    # copies share their cloud's shard row, by which the geometry store would key them: computed per batch
    assert with_cache(copies, GraspNet(PointConvEncoder(head="max")), torch.device("cpu"), "disk") is copies
