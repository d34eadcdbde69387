"""Grasp-head layouts on the geometry-blind inputs plus the hand probes, against gradient-boosted trees on the
same inputs, in one run: is the gap between the grasp nets and the trees the layout or the inputs?

Inputs, per attempt: the standardised grasp configuration (14) and cloud extent (3), and the 5^3 hand-probe
distances (`grasp_net.probe_distances`, scaled as the net scales them). No encoder: the embedding is left out
so that every row sees the same numbers.

- authors: the grasp net's branches (docs/reference.md#grasp-net): extent -> 128 -> 64, config -> 14 -> 8,
  probes -> 64 -> 32, concat -> 64 -> 32 -> 1.
- flat W: one MLP over the concatenated inputs, W -> W/2 -> 1, dropout 0.1.
- trees: scikit-learn's HistGradientBoostingClassifier, 300 rounds at 0.05.

With --embedding, the flat MLP also sees each attempt's cloud through the run's trained PointSDF encoder,
frozen (PointSDF-Fixed's input), in four forms: the whole 256-wide embedding; with dropout 0.5 on it; squeezed
through one 16-unit layer; and both (GraspNet's flat head). Does the embedding add to the probes, or does
the head learn the few training objects by heart?

Each net trains with Adam (lr 1e-3, batch 64, the classes weighed alike) for --epochs, keeping the epoch of
the best validation ROC-AUC; the test ROC-AUC is that epoch's, mean and range over --seeds, then its mean
on each collection's test objects (as the report splits them).

    python benchmarks/grasp_heads.py --run runs/quickstart [--seeds 3] [--epochs 60] [--embedding]
        [--train-meshes K]
"""

from __future__ import annotations

import recongen  # noqa: F401  (first: pins OpenBLAS's kernels before numpy loads)

# isort: split

import argparse
from collections.abc import Callable
from functools import partial
from pathlib import Path

import numpy as np
import torch
from sklearn.ensemble import HistGradientBoostingClassifier
from sklearn.metrics import roc_auc_score
from torch import nn

from recongen.store.shards import StageReader
from recontrain.data.datasets import split_of_meshes
from recontrain.evaluation.reconstruct import load_trained
from recontrain.models.grasp_net import attempts_probe_distances, probe_features


def inputs(
    run: Path, train_meshes: int | None = None
) -> tuple[torch.Tensor, torch.Tensor, dict[str, torch.Tensor]]:
    """Features [M, 142] (config, extent, probes), labels [M] and split masks of a run's grasp attempts;
    `train_meshes`: the attempts on that many training meshes (drawn at random, seed 0) are the train split,
    the others' are left out."""
    c = StageReader(run / "grasps").columns(["mesh_id", "config", "extent", "label", "points"])
    split_of = split_of_meshes(run / "meshes")
    if train_meshes is not None:
        train_ids = sorted({m for m in c["mesh_id"] if split_of[m] == "train"})
        kept = set(np.random.default_rng(0).permutation(train_ids)[:train_meshes])
        split_of = {m: s if s != "train" or m in kept else "unused" for m, s in split_of.items()}
    split = np.array([split_of[m] for m in c["mesh_id"]])
    masks = {s: torch.as_tensor(split == s) for s in ("train", "val", "test")}
    collection = np.array([m.rsplit("/", 1)[0] for m in c["mesh_id"]])
    for name in sorted(set(collection[split == "test"])):  # the test objects by collection, as the report
        masks[f"test {name}"] = masks["test"] & torch.as_tensor(collection == name)
    config, extent, points = (
        torch.as_tensor(c[k].astype(np.float32)) for k in ("config", "extent", "points")
    )
    near = attempts_probe_distances(points, extent, config, side=5)
    train = masks["train"]

    def standard(x: torch.Tensor) -> torch.Tensor:
        return (x - x[train].mean(0)) / x[train].std(0).clamp_min(1e-6)

    x = torch.cat([standard(config), standard(extent), probe_features(near)], 1)  # the net's probe inputs
    return x, torch.as_tensor(c["label"].astype(np.float32)), masks


def embeddings(run: Path) -> torch.Tensor:
    """[M, 256] the trained PointSDF encoder's embedding of each attempt's cloud, one pass a cloud."""
    points = StageReader(run / "grasps").columns(["points"])["points"].astype(np.float32)
    clouds, which = np.unique(points.reshape(len(points), -1), axis=0, return_inverse=True)
    net = load_trained("pointsdf", run / "models", torch.device("cpu"))
    clouds_t = torch.as_tensor(clouds).reshape(len(clouds), -1, 3)
    with torch.no_grad():
        parts = [net.encoder(clouds_t[a : a + 64]) for a in range(0, len(clouds_t), 64)]
    return torch.cat(parts)[torch.as_tensor(which.reshape(-1))]


def _fc(c_in: int, c_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(c_in, c_out), nn.ReLU())


class Authors(nn.Module):
    """The grasp net's branched head without an encoder, the probes in their own branch."""

    def __init__(self) -> None:
        super().__init__()
        self.config, self.size = (
            nn.Sequential(_fc(14, 14), _fc(14, 8)),
            nn.Sequential(_fc(3, 128), _fc(128, 64)),
        )
        self.hand = nn.Sequential(_fc(125, 64), _fc(64, 32))
        self.head = nn.Sequential(_fc(64 + 8 + 32, 64), _fc(64, 32), nn.Linear(32, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        parts = [self.size(x[:, 14:17]), self.config(x[:, :14]), self.hand(x[:, 17:142])]
        return self.head(torch.cat(parts, 1))[:, 0]


class Flat(nn.Module):
    """One MLP over all the inputs at once."""

    def __init__(self, width: int, inputs: int = 142) -> None:
        super().__init__()
        self.net = nn.Sequential(
            _fc(inputs, width), nn.Dropout(0.1), _fc(width, width // 2), nn.Linear(width // 2, 1)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x[:, :142])[:, 0]


class FlatWithEmbedding(nn.Module):
    """The flat 128 MLP, the embedding (the inputs' last columns) beside the 142 others, optionally
    through dropout and a narrow layer first."""

    def __init__(self, size: int, dropout: float, squeeze: int) -> None:
        super().__init__()
        layers: list[nn.Module] = [nn.Dropout(dropout)] + ([_fc(size, squeeze)] if squeeze else [])
        self.embedding = nn.Sequential(*layers)
        self.net = Flat(128, 142 + (squeeze or size)).net

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([x[:, :142], self.embedding(x[:, 142:])], 1))[:, 0]


def held_out_scores(
    y: torch.Tensor, out: torch.Tensor | np.ndarray, masks: dict[str, torch.Tensor]
) -> list[float]:
    """ROC-AUC on the test attempts, then on each collection's test attempts."""
    return [roc_auc_score(y[m], out[m.numpy()]) for s, m in masks.items() if s.startswith("test")]


def fit(
    make: Callable[[], nn.Module], x: torch.Tensor, y: torch.Tensor, masks: dict[str, torch.Tensor],
    epochs: int, seed: int,
) -> tuple[float, list[float]]:  # fmt: skip
    """(best val ROC-AUC, the test ROC-AUCs of `held_out_scores` at that epoch)."""
    torch.manual_seed(seed)
    net = make()
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    train = torch.nonzero(masks["train"])[:, 0]
    pos_weight = (1 - y[train].mean()) / y[train].mean()
    best: tuple[float, list[float]] = (-1.0, [])
    for _ in range(epochs):
        net.train()
        order = train[torch.randperm(len(train))]
        for i in range(0, len(order), 64):
            b = order[i : i + 64]
            loss = nn.functional.binary_cross_entropy_with_logits(net(x[b]), y[b], pos_weight=pos_weight)
            opt.zero_grad()
            loss.backward()
            opt.step()
        net.eval()
        with torch.no_grad():
            out = net(x)
        val = roc_auc_score(y[masks["val"]], out[masks["val"]])
        if val > best[0]:
            best = (val, held_out_scores(y, out, masks))
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--run", type=Path, required=True, help="a run with its grasps stage done")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--epochs", type=int, default=60)
    ap.add_argument(
        "--embedding", action="store_true", help="also the flat MLP beside the PointSDF embedding"
    )
    ap.add_argument("--train-meshes", type=int, default=None, help="train on the attempts of K meshes only")
    a = ap.parse_args()
    x, y, masks = inputs(a.run, a.train_meshes)
    counts = ", ".join(f"{s} {int(m.sum())}" for s, m in masks.items())
    print(f"attempts: {counts}; success {float(y.mean()):.2f}")
    trees = HistGradientBoostingClassifier(max_iter=300, learning_rate=0.05, random_state=0)
    trees.fit(x[masks["train"]].numpy(), y[masks["train"]].numpy())
    p = trees.predict_proba(x.numpy())[:, 1]
    parts = [s.removeprefix("test ") for s in masks if s.startswith("test ")]
    print(
        f"| layout | best val ROC-AUC | test ROC-AUC (range over {a.seeds} seeds) | "
        + " | ".join(parts)
        + " |"
    )
    print("|---|---|---|" + "---|" * len(parts))
    tests = held_out_scores(y, p, masks)
    print(f"| trees | {roc_auc_score(y[masks['val']], p[masks['val'].numpy()]):.3f} | {tests[0]:.3f} | "
          + " | ".join(f"{t:.3f}" for t in tests[1:]) + " |")  # fmt: skip
    layouts: dict[str, Callable[[], nn.Module]] = {
        "authors": Authors, "flat 128": lambda: Flat(128), "flat 256": lambda: Flat(256),
    }  # fmt: skip
    if a.embedding:
        emb = embeddings(a.run)
        x = torch.cat([x, emb], 1)  # the rows without it read only the first 142 columns
        forms = {
            "whole": (0.0, 0),
            "dropout 0.5": (0.5, 0),
            "-> 16": (0.0, 16),
            "dropout 0.5, -> 16": (0.5, 16),
        }
        for form, (dropout, squeeze) in forms.items():
            layouts[f"flat 128 + embedding, {form}"] = partial(
                FlatWithEmbedding, emb.shape[1], dropout, squeeze
            )
    for name, make in layouts.items():
        runs = [fit(make, x, y, masks, a.epochs, seed) for seed in range(a.seeds)]
        val, test = np.mean([r[0] for r in runs]), np.array([r[1] for r in runs])
        whole = f"{test[:, 0].mean():.3f} ({test[:, 0].min():.3f}-{test[:, 0].max():.3f})"
        rest = " | ".join(f"{t:.3f}" for t in test[:, 1:].mean(0))
        print(f"| {name} | {val:.3f} | {whole} | {rest} |", flush=True)


if __name__ == "__main__":
    main()
