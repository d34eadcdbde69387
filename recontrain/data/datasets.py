"""Datasets over the done shards of the views and grasps stages, split by the catalog's object-level split.

Each DataLoader worker opens its own h5py handles (HDF5 handles must not cross a fork), lazily, on first use.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import torch
from torch.utils.data import Dataset, default_collate

from recongen.meshes.catalog import read_catalog
from recongen.store.records import done_shard_paths
from recongen.store.schema import STAGE_COLUMNS
from recongen.store.shards import ShardFile


def split_of_meshes(meshes_dir: Path | str) -> dict[str, str]:
    """mesh_id -> 'train' | 'val' | 'test', from the catalog."""
    return {m.mesh_id: m.split for m in read_catalog(meshes_dir)}


class _ShardRows(Dataset):
    """Rows of a stage's done shards whose mesh is in `split` (and that are valid, where the stage says)."""

    def __init__(self, stage_dir: Path | str, splits: dict[str, str], split: str):
        self.rows: list[tuple[Path, int]] = []
        for path in done_shard_paths(Path(stage_dir)):
            with ShardFile(path) as shard:  # also refuses unknown schema versions
                ids = shard["mesh_id"]
                keep = np.array([splits.get(str(i)) == split for i in ids])
                if "valid" in shard.keys():  # noqa: SIM118 - ShardFile is not a dict
                    keep &= shard["valid"].astype(bool)
            self.rows += [(path, int(r)) for r in np.nonzero(keep)[0]]
        self._files: dict[Path, h5py.File] = {}
        self._pid = -1

    def __len__(self) -> int:
        return len(self.rows)

    def _file(self, path: Path) -> h5py.File:
        if self._pid != os.getpid():  # a new worker process: handles from the parent are not ours
            self._files, self._pid = {}, os.getpid()
        if path not in self._files:
            self._files[path] = h5py.File(path, "r")
        return self._files[path]

    def source(self, i: int) -> tuple[Path, int]:
        """The shard and row of item i."""
        return self.rows[i]

    def first_rows(self, k: int) -> _ShardRows:
        """Cut to the rows before k of every shard (a mesh's first k views or attempts); returns self."""
        self.rows = [(path, row) for path, row in self.rows if row < k]
        return self

    def cloud(self, i: int) -> torch.Tensor:
        """Row i's cloud [P, 3] alone."""
        path, row = self.rows[i]
        return torch.from_numpy(self._file(path)["points"][row])


class ViewsDataset(_ShardRows):
    """(points [P, 3], queries [S, 3], sdf [S], occupancy [32, 32, 32]) per view; S SDF points drawn at random
    from the view's labels on every access (the authors draw 64-256 per view per step)."""

    def __init__(
        self, stage_dir: Path | str, splits: dict[str, str], split: str, sdf_per_item: int, seed: int = 0
    ):
        super().__init__(stage_dir, splits, split)
        self.sdf_per_item, self.seed, self.epoch = sdf_per_item, seed, 0

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        path, row = self.rows[i]
        f = self._file(path)
        n = f["sdf"].shape[1]
        rng = np.random.default_rng((self.seed, self.epoch, i))
        pick = np.sort(rng.choice(n, min(self.sdf_per_item, n), replace=False))
        occ = np.unpackbits(f["occupancy"][row]).reshape(32, 32, 32)
        return {
            "points": torch.from_numpy(f["points"][row]),
            "queries": torch.from_numpy(f["sdf_points"][row][pick]),
            "sdf": torch.from_numpy(f["sdf"][row][pick]),
            "occupancy": torch.from_numpy(occ.astype(np.float32)),
        }


class GraspsDataset(_ShardRows):
    """(points [P, 3], extent [3], config [14], label) per grasp attempt."""

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        path, row = self.rows[i]
        f = self._file(path)
        return {
            "points": torch.from_numpy(f["points"][row]),
            "extent": torch.from_numpy(f["extent"][row]),
            "config": torch.from_numpy(f["config"][row]),
            "label": torch.tensor(float(f["label"][row])),
        }

    def column(self, name: str) -> np.ndarray:
        """One column (`config`, `extent`, `label`) for every row of the split, read without the clouds:
        for the prior and the normalisation statistics."""
        by_file: dict[Path, list[int]] = {}
        for path, row in self.rows:
            by_file.setdefault(path, []).append(row)
        parts = [self._file(path)[name][rows] for path, rows in by_file.items()]  # rows ascend per file
        if parts:
            return np.concatenate(parts)
        col = STAGE_COLUMNS["grasps"][name]
        return np.zeros((0, *col.shape), dtype=col.dtype)

    def configs(self) -> np.ndarray:
        """All configs of the split [M, 14]."""
        return self.column("config")


ATTEMPT_KEYS = ("config", "label", "probe_distances")
"""A `GraspClouds` item's keys with a row per attempt, which `collate` concatenates (the rest it stacks)."""


class GraspClouds(GraspsDataset):
    """The attempts of a split grouped by the cloud they were planned from: item i is one cloud with all its
    attempts (points [P, 3], extent [3], config [A, 14], label [A]). A batch of clouds then costs one encoder
    pass per cloud however many attempts each has (`collate`); `cloud(i)` and `column(name)` serve the
    geometry and embedding caches and the normalisation statistics. Attempts keep the order of the rows."""

    def __init__(self, stage_dir: Path | str, splits: dict[str, str], split: str):
        super().__init__(stage_dir, splits, split)
        keys: dict[tuple[Path, str, bytes], list[int]] = {}
        poses: dict[Path, tuple[np.ndarray, np.ndarray]] = {}
        for k, (path, row) in enumerate(self.rows):
            if path not in poses:
                f = self._file(path)
                poses[path] = (f["placement"].asstr()[()], f["object_pose"][()])
            placement, pose = poses[path][0][row], poses[path][1][row]
            # one observation of the object (a resting pose, a camera): one cloud
            keys.setdefault((path, str(placement), pose.tobytes()), []).append(k)
        self.groups = list(keys.values())
        self.items = self._read_items()

    def _read_items(self) -> list[dict[str, torch.Tensor]]:
        """Every cloud's item, read once: a cloud with its attempts is a few kilobytes, and each epoch of a
        30-epoch net would otherwise read them all again from HDF5, which cost a Fixed net as much as its
        head's training (docs/experiments.md, "Grasp nets: inputs read and probed once")."""
        columns: dict[Path, dict[str, np.ndarray]] = {}
        for path in dict.fromkeys(p for p, _ in self.rows):  # a shard's columns whole: it holds one mesh
            f = self._file(path)
            columns[path] = {k: f[k][()] for k in ("points", "extent", "config", "label")}
        items = []
        for group in self.groups:
            path, first = self.rows[group[0]]
            c, index = columns[path], [self.rows[k][1] for k in group]
            items.append({
                "points": torch.from_numpy(c["points"][first].copy()),  # not a view: the shard's rows go
                "extent": torch.from_numpy(c["extent"][first]),
                "config": torch.from_numpy(c["config"][index]),
                "label": torch.from_numpy(c["label"][index].astype(np.float32)),
            })  # fmt: skip
        return items

    def __len__(self) -> int:
        return len(self.groups)

    def attempts(self) -> int:
        return len(self.rows)

    def mesh_ids(self) -> list[str]:
        """Each attempt's mesh, in the order batches of the clouds in turn give them."""
        out = []
        for group in self.groups:
            path, row = self.rows[group[0]]
            out += [self._file(path)["mesh_id"].asstr()[row]] * len(group)  # a cloud sees one mesh
        return out

    def source(self, i: int) -> tuple[Path, int]:
        return self.rows[self.groups[i][0]]  # the cloud's first attempt: they share one cloud

    def cloud(self, i: int) -> torch.Tensor:
        return self.items[i]["points"]

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        return dict(self.items[i])  # a new dict: wrappers add keys to it; `collate` copies the tensors

    def labels(self) -> np.ndarray:
        """Every attempt's label in item order (the order `collate` concatenates them in)."""
        return np.concatenate([it["label"].numpy() for it in self.items] or [np.zeros(0, np.float32)])

    @staticmethod
    def collate(items: list[dict[str, Any]]) -> dict[str, Any]:
        """Clouds stacked [C, ...], attempts concatenated [M, ...], and `cloud` [M]: each attempt's cloud."""
        out: dict[str, Any] = {}
        for key in items[0]:
            if key in ATTEMPT_KEYS:
                out[key] = torch.cat([it[key] for it in items])
            elif key == "geometry":
                out[key] = default_collate([it[key] for it in items])
            else:
                out[key] = torch.stack([it[key] for it in items])
        counts = torch.tensor([len(it["label"]) for it in items])
        out["cloud"] = torch.repeat_interleave(torch.arange(len(items)), counts)
        return out
