"""Datasets over the done shards of the views and grasps stages, split by the catalog's object-level split.

Each DataLoader worker opens its own h5py handles (HDF5 handles must not cross a fork), lazily, on first use.
"""

from __future__ import annotations

import os
from pathlib import Path

import h5py
import numpy as np
import torch
from torch.utils.data import Dataset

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
