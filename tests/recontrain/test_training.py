"""Training on real tiny shards: metrics per epoch, checkpoints, resume, and a frozen encoder for `fixed`."""

from __future__ import annotations

import json
from pathlib import Path

import torch

from recontrain.datasets import GraspsDataset, ViewsDataset, split_of_meshes
from recontrain.training import TrainSettings, train_network
from tests.recontrain.test_datasets import run  # noqa: F401 - the tiny run fixture


def test_train_resume_and_fixed_encoder(run: Path, tmp_path: Path) -> None:  # noqa: F811
    splits = split_of_meshes(run / "meshes")
    views = [ViewsDataset(run / "views", splits, s, 32) for s in ("train", "val")]
    models = tmp_path / "models"
    s = TrainSettings(epochs=2, batch_size=2, lr=1e-4)
    train_network("pointsdf", views[0], views[1], models / "pointsdf", models, s)
    lines = [json.loads(x) for x in (models / "pointsdf" / "metrics.jsonl").read_text().splitlines()]
    assert [m["epoch"] for m in lines] == [0, 1] and all(m["val_loss"] > 0 for m in lines)
    assert (models / "pointsdf" / "best.pt").is_file() and (models / "pointsdf" / "last.pt").is_file()

    again = train_network(
        "pointsdf", views[0], views[1], models / "pointsdf", models, TrainSettings(3, 2, 1e-4)
    )
    lines = [json.loads(x) for x in (models / "pointsdf" / "metrics.jsonl").read_text().splitlines()]
    assert [m["epoch"] for m in lines] == [0, 1, 2]  # resumed: only the new epoch was trained
    assert again["step"] == lines[1]["step"] + (
        lines[1]["step"] - lines[0]["step"]
    )  # the step counter goes on

    grasps = [GraspsDataset(run / "grasps", splits, s) for s in ("train", "val")]
    train_network(
        "grasp-pointsdf-fixed", grasps[0], grasps[1], models / "fixed", models, TrainSettings(1, 4, 1e-3)
    )
    trained = torch.load(models / "pointsdf" / "best.pt", weights_only=False)["model"]
    fixed = torch.load(models / "fixed" / "last.pt", weights_only=False)["model"]
    for key, value in fixed.items():
        if key.startswith("encoder."):
            assert torch.equal(value, trained[key]), key  # frozen, batch-norm statistics included
