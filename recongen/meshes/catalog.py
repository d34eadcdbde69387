"""The catalog: which meshes exist, and the stable object-level train/val/test split."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from recongen.store.shards import ShardFile, StageReader


def _uniform_of(key: str) -> float:
    """A number in [0, 1) from a hash of `key`: the same on every machine and in every run."""
    return int.from_bytes(hashlib.sha256(key.encode()).digest()[:8], "big") / 2.0**64


def split_of(mesh_id: str, train: float, val: float) -> str:
    """A mesh's split from a hash of its id alone, so adding meshes never moves existing ones."""
    u = _uniform_of(mesh_id)
    if u < train:
        return "train"
    return "val" if u < train + val else "test"


def resize_of(mesh_id: str, lo: float, hi: float) -> float:
    """A mesh's resize factor, log-uniform in [lo, hi], from a hash of its id alone (not of its split's
    hash: the size is independent of the split), so the same mesh has the same size in every run."""
    return float(np.exp(np.log(lo) + _uniform_of(f"resize:{mesh_id}") * (np.log(hi) - np.log(lo))))


@dataclass(frozen=True)
class CatalogMesh:
    """A catalog row with its canonical mesh (centred, longest side 1; `scale` metres per unit)."""

    mesh_id: str
    source: str
    split: str
    mesh_file: str
    file_to_canonical: np.ndarray
    scale: float
    extents: np.ndarray
    volume: float
    watertight: bool
    vertices: np.ndarray
    faces: np.ndarray


def read_catalog(meshes_dir: Path | str) -> list[CatalogMesh]:
    """Every mesh of the done shards of a meshes stage directory, in shard order."""
    return [mesh for path in StageReader(meshes_dir).paths for mesh in read_catalog_shard(path)]


def read_catalog_shard(path: Path | str) -> list[CatalogMesh]:
    """The meshes of one meshes-stage shard."""
    out = []
    with ShardFile(path) as shard:
        cols = {k: shard[k] for k in shard.keys()}  # noqa: SIM118 - ShardFile is not a dict
        for i in range(len(cols["mesh_id"])):
            v0, nv = int(cols["vertex_start"][i]), int(cols["vertex_count"][i])
            f0, nf = int(cols["face_start"][i]), int(cols["face_count"][i])
            out.append(
                CatalogMesh(
                    mesh_id=str(cols["mesh_id"][i]),
                    source=str(cols["source"][i]),
                    split=str(cols["split"][i]),
                    mesh_file=str(cols["mesh_file"][i]),
                    file_to_canonical=cols["file_to_canonical"][i],
                    scale=float(cols["scale"][i]),
                    extents=cols["extents"][i],
                    volume=float(cols["volume"][i]),
                    watertight=bool(cols["watertight"][i]),
                    vertices=cols["vertices"][v0 : v0 + nv],
                    faces=cols["faces"][f0 : f0 + nf],
                )
            )
    return out
