"""Datasets over real (tiny) views and grasps shards: object-level splits, lazy handles, loader workers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh
from torch.utils.data import DataLoader

from pipelines.jobs import ExecOptions, generate
from recontrain.datasets import GraspsDataset, ViewsDataset, split_of_meshes
from tests.conftest import write_mesh


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("data")
    folder = root / "objs"
    for i in range(6):
        write_mesh(folder / f"box{i}.obj", trimesh.creation.box((0.04 + 0.01 * i, 0.05, 0.07)))
    sets = [
        f'meshes.sources=[{{kind="dir", path="{folder}"}}]',
        "meshes.split={train=0.5, val=0.25, test=0.25}",
        "views.views_per_mesh=3", "views.points_per_cloud=128", "views.sdf_points=300",
        "views.winding_grid=24", "grasps.grasps_per_mesh=4", "views.log_every=3",
    ]  # fmt: skip
    assert generate("quickstart", root / "run", sets, None, ExecOptions(workers=2)).exit_code == 0
    return root / "run"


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
