"""The encoder's geometry stored beside the shards: the same items and the same training as in memory, reused
while its shard stays the same, made again when the shard changes."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np
import torch
from torch.utils.data import DataLoader

from recongen.store.records import read_record, write_record
from recontrain.data.datasets import GraspClouds, ViewsDataset, split_of_meshes
from recontrain.data.geometry_cache import WithGeometry, with_geometry
from recontrain.data.geometry_store import WithStoredGeometry, geometry_path
from recontrain.models.factory import build_network
from recontrain.training.loop import TrainSettings, train_network
from tests.conftest import copy_run


def test_stored_geometry_is_the_geometry_in_memory(tiny_run: Path, tmp_path: Path) -> None:
    run = copy_run(tiny_run, tmp_path / "run")
    splits = split_of_meshes(run / "meshes")
    cpu = torch.device("cpu")
    net = build_network("pointsdf", run / "models")
    for data in (
        ViewsDataset(run / "views", splits, "train", 32),
        GraspClouds(run / "grasps", splits, "val"),
    ):
        memory, disk = with_geometry(data, net, cpu, "memory"), with_geometry(data, net, cpu, "disk")
        assert isinstance(memory, WithGeometry) and isinstance(disk, WithStoredGeometry)
        for i in range(len(data)):
            for a, b in zip(memory[i]["geometry"], disk[i]["geometry"], strict=True):
                assert all(torch.equal(x, y) for x, y in zip(a, b, strict=True)), i
        # loader workers open their own handles to the geometry files
        batches = list(
            DataLoader(disk, batch_size=2, num_workers=2, collate_fn=getattr(data, "collate", None))
        )
        assert sum(len(b["points"]) for b in batches) == len(data)
    assert (
        with_geometry(ViewsDataset(run / "views", splits, "train", 32), net, cpu, "off").__class__
        is ViewsDataset
    )


def test_training_on_stored_geometry_matches_memory_and_resumes_on_it(tiny_run: Path, tmp_path: Path) -> None:
    run = copy_run(tiny_run, tmp_path / "run")
    splits = split_of_meshes(run / "meshes")
    views = [ViewsDataset(run / "views", splits, s, 32) for s in ("train", "val")]
    losses = {}
    for store in ("memory", "disk"):
        s = TrainSettings(epochs=1, batch_size=2, lr=1e-4, geometry=store)
        out = train_network("pointsdf", *views, tmp_path / store / "pointsdf", tmp_path / store, s)
        losses[store] = (out["train_loss"], out["val_loss"])
    assert losses["disk"] == losses["memory"]  # the same geometry, the same steps
    net = build_network("pointsdf", tmp_path)
    shard = views[0].source(0)[0]
    stored = geometry_path(shard, net.encoder)
    assert stored.is_file() and stored.parent.parent.name == "geometry"
    made = stored.stat().st_mtime_ns
    s = TrainSettings(epochs=2, batch_size=2, lr=1e-4, geometry="disk")
    train_network("pointsdf", *views, tmp_path / "disk" / "pointsdf", tmp_path / "disk", s)  # resumed
    lines = (tmp_path / "disk" / "pointsdf" / "metrics.jsonl").read_text().splitlines()
    assert [json.loads(x)["epoch"] for x in lines] == [0, 1]
    assert stored.stat().st_mtime_ns == made  # the resume read the geometry the first run stored

    # the shard made again (here: its record says other bytes): its geometry is computed again
    index = int(shard.stem.split("-")[1])
    record = read_record(run / "views", index)
    assert record is not None
    record.sha256 = "0" * 64
    write_record(run / "views", record)
    with h5py.File(stored, "r+") as f:
        f["layer0/density"][...] = 0.0  # what a stale file would hand out
    again = with_geometry(views[0], net, torch.device("cpu"), "disk")
    with h5py.File(stored, "r") as f:
        assert f.attrs["shard_sha256"] == "0" * 64 and np.all(f["layer0/density"][()] > 0)
    assert len(again) == len(views[0])
