"""Datasets over real (tiny) views and grasps shards: object-level splits, lazy handles, loader workers."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from recontrain.data.datasets import GraspClouds, GraspsDataset, ViewsDataset, split_of_meshes


@pytest.fixture
def run(tiny_run: Path) -> Path:
    return tiny_run


def test_views_rows_follow_the_object_split(run: Path) -> None:
    splits = split_of_meshes(run / "meshes")
    assert set(splits.values()) <= {"train", "val", "test"} and len(splits) == 6
    sets = {s: ViewsDataset(run / "views", splits, s, sdf_per_item=64) for s in ("train", "val", "test")}
    assert sum(len(d) for d in sets.values()) == 6 * 3
    for name, data in sets.items():
        for path, row in data.rows:
            import h5py

            with h5py.File(path) as f:
                assert splits[f["mesh_id"].asstr()[row]] == name  # no object in two splits
    item = sets["train"][0]
    assert (
        item["points"].shape == (128, 3) and item["queries"].shape == (64, 3) and item["sdf"].shape == (64,)
    )
    assert item["occupancy"].shape == (32, 32, 32) and 0 < item["occupancy"].mean() < 1


def test_first_rows_keeps_each_meshes_first_views(run: Path) -> None:
    splits = split_of_meshes(run / "meshes")
    full = ViewsDataset(run / "views", splits, "train", sdf_per_item=64)
    cut = ViewsDataset(run / "views", splits, "train", sdf_per_item=64).first_rows(2)
    assert cut.rows == [(path, row) for path, row in full.rows if row < 2]
    assert 0 < len(cut) < len(full) and {row for _, row in cut.rows} == {0, 1}
    assert torch.equal(cut[0]["points"], full[0]["points"])  # the same views, not copies of them


def test_sdf_points_are_redrawn_per_epoch(run: Path) -> None:
    splits = split_of_meshes(run / "meshes")
    data = ViewsDataset(run / "views", splits, "train", sdf_per_item=64)
    a = data[0]["queries"]
    data.epoch = 1
    assert not torch.equal(a, data[0]["queries"])
    data.epoch = 0
    assert torch.equal(a, data[0]["queries"])


def test_loaders_with_worker_processes(run: Path) -> None:
    splits = split_of_meshes(run / "meshes")
    views = ViewsDataset(run / "views", splits, "train", sdf_per_item=32)
    grasps = GraspsDataset(run / "grasps", splits, "train")
    for data in (views, grasps):
        data[0]  # handles opened in this process must not leak into the workers
        batches = list(DataLoader(data, batch_size=2, num_workers=2))
        assert sum(len(b["points"]) for b in batches) == len(data)
    assert grasps.configs().shape == (len(grasps), 14)
    labels = np.array([grasps[i]["label"].item() for i in range(len(grasps))])
    assert set(labels) <= {0.0, 1.0}


def test_grasp_clouds_group_each_clouds_attempts_in_row_order(run: Path) -> None:
    splits = split_of_meshes(run / "meshes")
    rows, clouds = (
        GraspsDataset(run / "grasps", splits, "train"),
        GraspClouds(run / "grasps", splits, "train"),
    )
    assert clouds.attempts() == len(rows) and len(clouds) < len(rows)  # several attempts on each cloud
    flat = [rows[k] for group in clouds.groups for k in group]
    for i in range(len(clouds)):
        item = clouds[i]
        members = [rows[k] for k in clouds.groups[i]]
        assert all(torch.equal(m["points"], item["points"]) for m in members)  # one cloud, its attempts
        assert torch.equal(torch.stack([m["config"] for m in members]), item["config"])
    batch = GraspClouds.collate([clouds[i] for i in range(len(clouds))])
    assert batch["points"].shape == (len(clouds), 128, 3) and batch["config"].shape == (len(rows), 14)
    assert torch.equal(batch["label"], torch.stack([f["label"] for f in flat]))
    assert torch.equal(torch.from_numpy(clouds.labels()), batch["label"])  # the order evaluation reads
    for k, f in enumerate(flat):  # each attempt points at its own cloud
        assert torch.equal(batch["points"][batch["cloud"][k]], f["points"])
    order = [clouds.rows[k] for group in clouds.groups for k in group]
    with_mesh = []
    for path, row in order:
        with h5py.File(path) as f:
            with_mesh.append(f["mesh_id"].asstr()[row])
    assert clouds.mesh_ids() == with_mesh and len(set(with_mesh)) > 1  # per attempt, as the logits come
