"""Training on real tiny shards: metrics per epoch, checkpoints, resume, a frozen encoder for `fixed`, the
normalisation stored with the model, a killed run resumed and a 2-rank DDP run on CPU."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from recontrain.data.datasets import GraspClouds, GraspsDataset, ViewsDataset, split_of_meshes
from recontrain.evaluation.reconstruct import load_trained
from recontrain.models.factory import Architecture, LayoutMismatch, build_network
from recontrain.models.voxelcnn import VoxelCNN
from recontrain.training.loop import TrainSettings, train_network
from tests.conftest import REPO, copy_run


def _metrics(model_dir: Path) -> list[dict]:  # type: ignore[type-arg]
    return [json.loads(x) for x in (model_dir / "metrics.jsonl").read_text().splitlines()]


def test_train_resume_and_fixed_encoder(tiny_run: Path, tmp_path: Path) -> None:
    splits = split_of_meshes(tiny_run / "meshes")
    views = [ViewsDataset(tiny_run / "views", splits, s, 32) for s in ("train", "val")]
    models = tmp_path / "models"
    s = TrainSettings(epochs=2, batch_size=2, lr=1e-4)
    train_network("pointsdf", views[0], views[1], models / "pointsdf", models, s)
    lines = _metrics(models / "pointsdf")
    assert [m["epoch"] for m in lines] == [0, 1] and all(m["val_loss"] > 0 for m in lines)
    assert (models / "pointsdf" / "best.pt").is_file() and (models / "pointsdf" / "last.pt").is_file()

    again = train_network(
        "pointsdf", views[0], views[1], models / "pointsdf", models, TrainSettings(3, 2, 1e-4)
    )
    lines = _metrics(models / "pointsdf")
    assert [m["epoch"] for m in lines] == [0, 1, 2]  # resumed: only the new epoch was trained
    assert again["step"] == 2 * lines[1]["step"] - lines[0]["step"]  # the step counter goes on

    grasps = [GraspsDataset(tiny_run / "grasps", splits, s) for s in ("train", "val")]
    train_network(
        "grasp-pointsdf-fixed", grasps[0], grasps[1], models / "fixed", models, TrainSettings(1, 4, 1e-3)
    )
    trained = torch.load(models / "pointsdf" / "best.pt", weights_only=False)["model"]
    fixed = torch.load(models / "fixed" / "last.pt", weights_only=False)["model"]
    for key, value in fixed.items():
        if key.startswith("encoder."):
            assert torch.equal(value, trained[key]), key  # frozen, batch-norm statistics included
    # the input statistics of the training set travel with the model
    configs = torch.from_numpy(grasps[0].configs())
    assert torch.allclose(fixed["config_mean"], configs.mean(0))
    assert torch.allclose(fixed["config_std"], configs.std(0).clamp_min(1e-6))
    net = build_network("grasp-pointsdf-fixed", models)
    net.load_state_dict(fixed)
    assert torch.equal(net.config_mean, fixed["config_mean"])

    # PointSDF trained on since: the fixed net's frozen copy is stale, and resuming it is refused
    best = torch.load(models / "pointsdf" / "best.pt", weights_only=False)
    best["model"]["encoder.head.0.weight"] += 0.01
    torch.save(best, models / "pointsdf" / "best.pt")
    with pytest.raises(LayoutMismatch, match="froze another pointsdf"):
        train_network(
            "grasp-pointsdf-fixed", grasps[0], grasps[1], models / "fixed", models, TrainSettings(2, 4, 1e-3)
        )


def test_a_resumed_run_draws_the_dropout_masks_of_an_uninterrupted_one(
    tiny_run: Path, tmp_path: Path
) -> None:
    splits = split_of_meshes(tiny_run / "meshes")
    clouds = [GraspClouds(tiny_run / "grasps", splits, s) for s in ("train", "val")]
    models = tmp_path / "models"

    def settings(epochs: int) -> TrainSettings:  # the flat head has dropout: the global generator matters
        return TrainSettings(epochs, 4, 1e-3, bn_batches=0, architecture=Architecture(grasp_head="flat"))

    train_network("grasp-blind", *clouds, models / "straight", models, settings(3))
    train_network("grasp-blind", *clouds, models / "resumed", models, settings(1))  # stopped after one
    train_network("grasp-blind", *clouds, models / "resumed", models, settings(3))
    straight, resumed = (
        torch.load(models / d / "last.pt", weights_only=False) for d in ("straight", "resumed")
    )
    assert straight["epoch"] == resumed["epoch"] == 2
    for key, value in straight["model"].items():
        assert torch.equal(value, resumed["model"][key]), key
    assert _metrics(models / "straight") == [
        {**m, "seconds": s["seconds"]}
        for m, s in zip(_metrics(models / "resumed"), _metrics(models / "straight"), strict=True)
    ]


def test_a_checkpoint_records_its_layout(tiny_run: Path, tmp_path: Path) -> None:
    splits = split_of_meshes(tiny_run / "meshes")
    views = [ViewsDataset(tiny_run / "views", splits, s, 32) for s in ("train", "val")]
    models = tmp_path / "models"
    arch = Architecture(encoder_head="max", query_dropout=0.0, local_neighbours=8)
    train_network(
        "pointsdf", *views, models / "pointsdf", models, TrainSettings(1, 2, 1e-4, architecture=arch)
    )
    net = load_trained("pointsdf", models, torch.device("cpu"))  # rebuilt from the checkpoint alone
    assert net.encoder.pool == "max" and net.encoder.head[0].in_features == 512
    assert not any(isinstance(m, torch.nn.Dropout) and m.p > 0 for m in net.modules())
    assert net.local is not None and net.local.k == 8
    # the fixed grasp net takes the trained encoder in its layout, whatever its own settings say
    fixed = build_network("grasp-pointsdf-fixed", models)
    assert fixed.encoder.pool == "max"
    assert torch.equal(fixed.encoder.head[0].weight, net.encoder.head[0].weight)
    assert build_network("grasp-pointsdf-scratch", models).encoder.pool == "flatten"
    with pytest.raises(LayoutMismatch, match="remove it to retrain"):  # resuming in another layout
        train_network("pointsdf", *views, models / "pointsdf", models, TrainSettings(2, 2, 1e-4))


def test_an_averaged_model_is_what_is_kept_and_resumed(tiny_run: Path, tmp_path: Path) -> None:
    splits = split_of_meshes(tiny_run / "meshes")
    views = [ViewsDataset(tiny_run / "views", splits, s, 32) for s in ("train", "val")]
    model_dir = tmp_path / "models" / "voxelcnn"
    train_network("voxelcnn", *views, model_dir, model_dir.parent, TrainSettings(1, 2, 1e-3, ema=0.9))
    ckpt = torch.load(model_dir / "last.pt", weights_only=False)
    assert ckpt["average_steps"] == ckpt["step"] > 0
    w = "encoder.convs.0.0.weight"
    assert not torch.equal(ckpt["model"][w], ckpt["train_model"][w])  # the average, not the last weights
    net = load_trained("voxelcnn", model_dir.parent, torch.device("cpu"))
    assert torch.equal(net.state_dict()[w], ckpt["model"][w])
    train_network("voxelcnn", *views, model_dir, model_dir.parent, TrainSettings(2, 2, 1e-3, ema=0.9))
    again = torch.load(model_dir / "last.pt", weights_only=False)
    assert again["epoch"] == 1 and again["average_steps"] == again["step"] == 2 * ckpt["step"]


def test_a_grasp_net_on_cloud_copies_resumes_as_if_never_stopped(tiny_run: Path, tmp_path: Path) -> None:
    splits = split_of_meshes(tiny_run / "meshes")
    clouds = [GraspClouds(tiny_run / "grasps", splits, s) for s in ("train", "val")]
    models = tmp_path / "models"

    def settings(epochs: int, copies: int) -> TrainSettings:
        return TrainSettings(epochs, 4, 1e-3, bn_batches=2, cloud_copies=copies)

    name = "grasp-voxelcnn-scratch"
    train_network(name, *clouds, models / "plain", models, settings(2, 1))
    train_network(name, *clouds, models / "straight", models, settings(2, 3))
    train_network(name, *clouds, models / "resumed", models, settings(1, 3))  # stopped after one
    train_network(name, *clouds, models / "resumed", models, settings(2, 3))
    plain, straight, resumed = (
        torch.load(models / d / "last.pt", weights_only=False)["model"]
        for d in ("plain", "straight", "resumed")
    )
    for key, value in straight.items():
        assert torch.equal(value, resumed[key]), key  # the same copies, the same draw of them each epoch
    w = "encoder.convs.0.0.weight"
    assert not torch.equal(plain[w], straight[w])  # the copies were trained on
    # an epoch is one copy of each cloud, not all of them: as many steps as without copies
    assert _metrics(models / "straight")[-1]["step"] == _metrics(models / "plain")[-1]["step"]


def test_an_ensemble_is_trained_loaded_and_resumed_whole(tiny_run: Path, tmp_path: Path) -> None:
    splits = split_of_meshes(tiny_run / "meshes")
    clouds = [GraspClouds(tiny_run / "grasps", splits, s) for s in ("train", "val")]
    models = tmp_path / "models"
    arch = Architecture(grasp_head="flat", grasp_members=2)
    name = "grasp-voxelcnn-scratch"
    train_network(name, *clouds, models / name, models, TrainSettings(1, 4, 1e-3, architecture=arch))
    first = torch.load(models / name / "last.pt", weights_only=False)["model"]
    net = load_trained(name, models, torch.device("cpu"))  # rebuilt from the checkpoint's layout
    assert net.members == 2 and torch.equal(net.state_dict()["extra.0.head.0.0.weight"],
                                            first["extra.0.head.0.0.weight"])  # fmt: skip
    train_network(name, *clouds, models / name, models, TrainSettings(2, 4, 1e-3, architecture=arch))
    again = torch.load(models / name / "last.pt", weights_only=False)["model"]
    assert not torch.equal(again["extra.0.head.0.0.weight"], first["extra.0.head.0.0.weight"])  # trained on
    with pytest.raises(LayoutMismatch, match="remove it to retrain"):  # one net asked of an ensemble's run
        train_network(name, *clouds, models / name, models,
                      TrainSettings(3, 4, 1e-3, architecture=Architecture(grasp_head="flat")))  # fmt: skip


def test_cosine_schedule_anneals_to_zero_over_the_epochs(tiny_run: Path, tmp_path: Path) -> None:
    splits = split_of_meshes(tiny_run / "meshes")
    views = [ViewsDataset(tiny_run / "views", splits, s, 32) for s in ("train", "val")]
    model_dir = tmp_path / "models" / "voxelcnn"
    train_network("voxelcnn", *views, model_dir, model_dir.parent, TrainSettings(3, 2, 1e-3, cosine=True))
    lrs = [m["lr"] for m in _metrics(model_dir)]  # the rate the next epoch trains at
    assert lrs == pytest.approx([1e-3 * 0.5 * (1 + math.cos(math.pi * e / 3)) for e in (1, 2, 3)], abs=1e-12)


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-c", "from cli import app; app()", *args]


def test_killed_training_resumes_from_its_last_checkpoint(tiny_run: Path, tmp_path: Path) -> None:
    run = copy_run(tiny_run, tmp_path / "run")
    model_dir = run / "models" / "pointsdf"
    cmd = _cli("train", "--run", str(run), "--model", "pointsdf", "--set", "train.pointsdf.epochs=5",
               "--set", "train.pointsdf.batch_size=2", "--set", "train.select_by=val_loss")  # fmt: skip
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 300
        while not (model_dir / "last.pt").is_file():
            assert proc.poll() is None and time.monotonic() < deadline, "training ended before a checkpoint"
            time.sleep(0.05)
        time.sleep(0.3)  # into the next epoch
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    before = _metrics(model_dir)
    ckpt_epoch = torch.load(model_dir / "last.pt", weights_only=False)["epoch"]
    assert 1 <= len(before) < 5, "the kill must land before the last epoch"
    assert [m["epoch"] for m in before] in ([*range(ckpt_epoch + 1)], [*range(ckpt_epoch + 2)])
    done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    after = _metrics(model_dir)
    assert [m["epoch"] for m in after] == [0, 1, 2, 3, 4]  # each epoch once: none lost, none trained twice
    assert after[: ckpt_epoch + 1] == before[: ckpt_epoch + 1]  # epochs checkpointed were not retrained
    per_epoch = after[0]["step"]
    assert [m["step"] for m in after] == [per_epoch * (e + 1) for e in range(5)]  # the counter goes on
    assert not list(model_dir.glob("*.partial*"))


def test_two_rank_ddp_on_cpu_writes_one_checkpoint(tiny_run: Path, tmp_path: Path) -> None:
    run = copy_run(tiny_run, tmp_path / "run")
    script = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2"]
    exe = str(Path(sys.executable).with_name("recon-grasp"))  # as the README has it: $(which recon-grasp)
    cli = [exe, "train", "--run-dir", str(run), "--model", "voxelcnn",
           "--set", "train.voxelcnn.epochs=2", "--set", "train.voxelcnn.batch_size=2"]  # fmt: skip
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    done = subprocess.run([*script, *cli], cwd=REPO, capture_output=True, text=True, timeout=600, env=env)
    assert done.returncode == 0, done.stderr[-3000:]
    model_dir = run / "models" / "voxelcnn"
    assert [m["epoch"] for m in _metrics(model_dir)] == [0, 1]  # rank 0 alone wrote the metrics
    assert sorted(p.name for p in model_dir.iterdir()) == [
        "best.pt",
        "last.pt",
        "metrics.jsonl",
        "settings.json",
    ]
    ckpt = torch.load(model_dir / "last.pt", weights_only=False)
    net = VoxelCNN()
    net.load_state_dict(ckpt["model"])  # a plain single-process model: no DDP `module.` prefixes
    net.eval()
    assert net(torch.rand(1, 128, 3) - 0.5).shape == (1, 32, 32, 32)


def test_best_checkpoint_by_score_and_the_score_survives_a_resume(tiny_run: Path, tmp_path: Path) -> None:
    splits = split_of_meshes(tiny_run / "meshes")
    views = [ViewsDataset(tiny_run / "views", splits, s, 32) for s in ("train", "val")]
    model_dir = tmp_path / "models" / "pointsdf"
    given = iter([0.2, 0.6, 0.4, 0.5, 0.7])  # the epochs' scores: best at epoch 1, then at epoch 4

    def score(net: torch.nn.Module, device: torch.device) -> float:
        assert not net.training  # scored as evaluated: dropout off, re-estimated statistics
        return next(given)

    train_network("pointsdf", *views, model_dir, model_dir.parent, TrainSettings(3, 2, 1e-4), score=score)
    assert [m["val_score"] for m in _metrics(model_dir)] == [0.2, 0.6, 0.4]
    assert torch.load(model_dir / "best.pt", weights_only=False)["epoch"] == 1  # whatever the val losses
    train_network("pointsdf", *views, model_dir, model_dir.parent, TrainSettings(4, 2, 1e-4), score=score)
    assert torch.load(model_dir / "best.pt", weights_only=False)["epoch"] == 1  # 0.5 < 0.6 kept from before
    train_network("pointsdf", *views, model_dir, model_dir.parent, TrainSettings(5, 2, 1e-4), score=score)
    assert torch.load(model_dir / "best.pt", weights_only=False)["epoch"] == 4


def test_epochs_before_validate_from_train_the_same_weights_unvalidated(
    tiny_run: Path, tmp_path: Path
) -> None:
    splits = split_of_meshes(tiny_run / "meshes")
    views = [ViewsDataset(tiny_run / "views", splits, s, 32) for s in ("train", "val")]
    models = tmp_path / "models"
    scored = []

    def score(net: torch.nn.Module, device: torch.device) -> float:
        scored.append(net)
        return 0.5

    # PointSDF's query branch has dropout: a validation's draw from the global generator would shift it
    for name, start in (("every", 0), ("second", 1), ("past", 10)):
        s = TrainSettings(3, 2, 1e-4, ema=0.9, validate_from=start)
        train_network("pointsdf", *views, models / name, models, s, score=score)
    assert len(scored) == 3 + 2 + 1  # every epoch; from the second; only the last, always validated
    every = _metrics(models / "every")
    for name, validated in (("second", [False, True, True]), ("past", [False, False, True])):
        lines = _metrics(models / name)
        assert ["val_loss" in m for m in lines] == validated and "val_score" in lines[2]
        assert lines[2]["val_loss"] == every[2]["val_loss"]
        kept = torch.load(models / name / "last.pt", weights_only=False)
        reference = torch.load(models / "every" / "last.pt", weights_only=False)
        for key in ("model", "train_model"):
            for k, value in reference[key].items():  # the last epoch's statistics re-estimated in all
                assert torch.equal(value, kept[key][k]), (name, key, k)
        assert torch.load(models / name / "best.pt", weights_only=False)["epoch"] == validated.index(True)
