"""The PointConv encoder's geometry of a stage's clouds kept on disk, one file per shard beside it, for data
sets whose geometry does not fit in memory (`geometry_cache.CACHE_BYTES`).

`<stage>/geometry/<key>/shard-XXXXX.h5` holds, per encoder layer, the centroids and neighbours (uint16 where
they fit) and the densities (float32) of every row of `<stage>/shard-XXXXX.h5`. The key names the encoder's
layer specs, and each file records the sha256 of the shard it was computed from (its completion record's): a
shard made again or an encoder of another layout gets its geometry computed again, and every epoch and every
resume reuses it.
Files are written to a temporary name and renamed, so a killed computation leaves none half written.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import torch
from torch.utils.data import Dataset

from recongen.store.records import atomic_output, read_record, shard_index
from recontrain.data.wrapping import DatasetWrapper
from recontrain.models.pointconv import LayerGeometry, PointConvEncoder

GEOMETRY_DIR = "geometry"
CHUNK = 64  # clouds per batched geometry pass


def layout_key(encoder: PointConvEncoder) -> str:
    """12 hex digits naming what the geometry depends on: each layer's centroids, neighbours and bandwidth,
    and how its density is estimated."""
    text = repr(
        [(lay.spec.npoint, lay.spec.k, lay.spec.bandwidth, lay.full_density) for lay in encoder.layers]
    )
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def geometry_path(shard: Path, encoder: PointConvEncoder) -> Path:
    return shard.parent / GEOMETRY_DIR / layout_key(encoder) / shard.name


def _shard_sha(shard: Path) -> str:
    record = read_record(shard.parent, shard_index(shard))
    if record is None or record.sha256 is None:
        raise ValueError(f"{shard} has no completion record: only done shards have their geometry stored")
    return record.sha256


def ensure_geometry(shard: Path, encoder: PointConvEncoder, device: torch.device) -> Path:
    """The geometry file of `shard` for `encoder`, computed (all its rows) unless this shard's is there."""
    out, sha = geometry_path(shard, encoder), _shard_sha(shard)
    if out.is_file():
        try:
            with h5py.File(out, "r") as f:
                if f.attrs.get("shard_sha256") == sha:
                    return out
        except OSError:  # unreadable: made again below
            pass
    with h5py.File(shard, "r") as f:
        clouds = f["points"][()]
    layers = cloud_geometry(encoder, len(clouds), lambda i: torch.from_numpy(clouds[i]), device)
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(out) as tmp, h5py.File(tmp, "w") as f:
        f.attrs["shard_sha256"] = sha
        for j, layer in enumerate(layers):
            g = f.create_group(f"layer{j}")
            g["centroids"], g["neighbours"] = _indices(layer.centroids), _indices(layer.neighbours)
            g["density"] = layer.density.numpy()
    return out


def cloud_geometry(
    encoder: PointConvEncoder, n: int, cloud: Callable[[int], torch.Tensor], device: torch.device
) -> list[LayerGeometry]:
    """The encoder's geometry of clouds 0..n-1 (`cloud(i)` -> [N, 3]), in batches of CHUNK, one
    `LayerGeometry` per layer with every cloud's rows: int32 indices and float32 densities, on the CPU."""
    parts: list[list[LayerGeometry]] = []
    with torch.no_grad():
        for a in range(0, n, CHUNK):
            batch = torch.stack([cloud(i) for i in range(a, min(n, a + CHUNK))]).to(device)
            parts.append([_compact(g) for g in encoder.geometry(batch)])
    by_layer = zip(*parts, strict=True)  # chunks' geometry, layer by layer
    return [LayerGeometry(*(torch.cat(t) for t in zip(*layer, strict=True))) for layer in by_layer]


def _compact(g: LayerGeometry) -> LayerGeometry:
    return LayerGeometry(g.centroids.int().cpu(), g.neighbours.int().cpu(), g.density.float().cpu())


def _indices(t: torch.Tensor) -> np.ndarray:
    """Point indices as uint16 where they fit (clouds of up to 65,536 points): a third less on disk."""
    a = t.cpu().numpy()
    return a.astype(np.uint16) if a.size and a.max() < 2**16 else a.astype(np.int32)


class WithStoredGeometry(DatasetWrapper):
    """`data`'s items, each with the key "geometry" read from its shard's geometry file (computed first where
    missing). `data` must name each item's shard and row: `source(i) -> (shard path, row)`."""

    def __init__(self, data: Dataset, encoder: PointConvEncoder, device: torch.device):
        super().__init__(data)
        self.layers = len(encoder.layers)
        shards = dict.fromkeys(data.source(i)[0] for i in range(len(data)))  # type: ignore[arg-type, attr-defined]
        self.files = {shard: ensure_geometry(shard, encoder, device) for shard in shards}
        self._open: dict[Path, h5py.File] = {}
        self._pid = -1

    def _file(self, shard: Path) -> h5py.File:
        if self._pid != os.getpid():  # a new worker process: handles from the parent are not ours
            self._open, self._pid = {}, os.getpid()
        if shard not in self._open:
            self._open[shard] = h5py.File(self.files[shard], "r")
        return self._open[shard]

    def __getitem__(self, i: int) -> dict[str, Any]:
        shard, row = self.data.source(i)  # type: ignore[attr-defined]
        f = self._file(shard)
        geometry = []
        for j in range(self.layers):
            g = f[f"layer{j}"]  # indices back to the int32 the in-memory cache hands out
            centroids, neighbours = (
                torch.from_numpy(g[k][row].astype(np.int32)) for k in LayerGeometry._fields[:2]
            )
            geometry.append(LayerGeometry(centroids, neighbours, torch.from_numpy(g["density"][row])))
        return {**self.data[i], "geometry": geometry}
